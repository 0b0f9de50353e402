"""Calibrated pinhole cameras with lens distortion, and rigs of them.

Conventions (OpenCV's).  A camera maps a world point ``X`` (metres) to camera
coordinates ``Xc = R X + t`` (``R`` a rotation, world -> camera); the camera looks along
its ``+z`` axis, ``+x`` is image right and ``+y`` image down.  The normalised image point
``(x, y) = (Xc_x, Xc_y) / Xc_z`` is distorted with OpenCV's five-coefficient model
``dist = (k1, k2, p1, p2, k3)``::

    r^2 = x^2 + y^2,     radial = 1 + k1 r^2 + k2 r^4 + k3 r^6
    x'  = x radial + 2 p1 x y + p2 (r^2 + 2 x^2)
    y'  = y radial + p1 (r^2 + 2 y^2) + 2 p2 x y

and mapped to pixels by the intrinsics ``K = [[fx, s, cx], [0, fy, cy], [0, 0, 1]]``:
``u = fx x' + s y' + cx``, ``v = fy y' + cy`` (OpenCV's ``projectPoints`` has no skew ``s``;
with ``s = 0`` the two agree to rounding).  Pixel coordinates are continuous, the image is
``[0, width) x [0, height)``.

**Where a projection is meaningful.**  A point with ``Xc_z <= NEAR_M`` (behind or on the
camera) has no image.  Nor has a point whose normalised radius lies past the first turning
point of the radial map ``r -> r (1 + k1 r^2 + k2 r^4 + k3 r^6)``: beyond it the polynomial
folds back and would place a point far outside the field of view inside the image.  Both
cases are reported by the *valid* mask of :meth:`Camera.project` and their pixels are NaN.

**World.**  The data are in metres with **Y up** (Acclaim), the ground is ``y = 0``.
:meth:`CameraRig.default` builds a Human3.6M-like rig around the origin.

**What a camera may be.**  Parameters that no real camera has are refused on construction,
with the camera's name and the field, since they would make every projection degenerate or
overflow: non-finite values, a translation beyond :data:`MAX_TRANSLATION_M` (the camera
centre that far from the world origin; a rig in millimetres read as metres is the usual
cause), intrinsics or an image side beyond :data:`observations.coco.MAX_PIXELS` pixels,
focal lengths that are not positive, distortion coefficients beyond
:data:`MAX_DISTORTION`, and an ``R`` that is not a rotation.
"""
from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace
from typing import Iterable, Iterator, Sequence

import numpy as np

from .coco import MAX_PIXELS
from .rig_io import (MAX_TRANSLATION_M, CameraParameters, centre_distance, opencv_cameras, read_json_rig,
                     rig_format, toml_cameras, write_rig)

__all__ = ["Camera", "CameraRig", "MAX_DISTORTION", "MAX_TRANSLATION_M", "NEAR_M"]

#: Points closer to the camera plane than this (metres, along the optical axis) have no image.
NEAR_M = 1e-3
# MAX_TRANSLATION_M, the largest |t| in metres, is observations.rig_io's: its readers apply it too.
#: Largest absolute distortion coefficient.
MAX_DISTORTION = 1e4
#: Largest squared normalised radius a projection can meet (89.99994 degrees off axis).
_FOLD_RANGE = 1e12
_ROTATION_TOL = 1e-6
RIG_FORMAT = "kinetrack-camera-rig"
RIG_VERSION = 1


def _as_float_array(value, shape: tuple[int, ...], what: str) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError, OverflowError) as exc:  # OverflowError: an integer beyond floats
        shown = repr(value)
        shown = shown if len(shown) <= 60 else shown[:57] + "..."
        raise ValueError(f"{what}: expected numbers of shape {shape}, got {shown}") from exc
    if arr.shape != shape:
        raise ValueError(f"{what}: expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{what}: contains NaN or infinite values")
    return arr


def _fold_radius2(dist: np.ndarray) -> float:
    """Squared normalised radius of the first turning point of the radial distortion map.

    ``d/dr [r (1 + k1 r^2 + k2 r^4 + k3 r^6)] = 1 + 3 k1 s + 5 k2 s^2 + 7 k3 s^3`` with
    ``s = r^2``; its smallest positive root (``inf`` if none) bounds the valid region.
    """
    k1, k2, _, _, k3 = dist
    coeffs = np.array([7.0 * k3, 5.0 * k2, 3.0 * k1, 1.0])
    # Leading terms below 1e-9 over the whole range of squared radii that can occur are
    # dropped: their roots lie beyond it, and a denormal leading coefficient would
    # overflow the companion matrix of np.roots.
    while coeffs.size > 1 and abs(coeffs[0]) * _FOLD_RANGE ** (coeffs.size - 1) < 1e-9:
        coeffs = coeffs[1:]
    if coeffs.size <= 1:
        return np.inf
    roots = np.roots(coeffs)
    real = roots[np.abs(roots.imag) <= 1e-12 * np.maximum(1.0, np.abs(roots.real))].real
    positive = real[real > 0]
    return float(positive.min()) if positive.size else np.inf


class _Stack:
    """Parameters of ``C`` cameras laid out for the batched projection, in one dtype.

    ``A`` stacks the rows of every camera's ``R`` axis-major (row ``a C + c`` is row ``a``
    of camera ``c``), so ``A X + b`` gives the camera x, y, z planes.  :meth:`columns`
    shapes every parameter as ``(C, 1, ...)`` (``(3C, 1, ...)`` for ``A`` and ``b``) to
    broadcast against planes ``(C,) + S``.
    """

    def __init__(self, cameras: Sequence["Camera"], dtype=float):
        dtype = np.dtype(dtype)
        self.C = C = len(cameras)
        self.dtype = dtype
        K = np.stack([c.K for c in cameras])
        d = np.stack([c.dist for c in cameras])
        R = np.stack([c.R for c in cameras])
        r2_max = np.array([c.r2_max for c in cameras])
        A = R.transpose(1, 0, 2).reshape(3 * C, 3)
        self._base = {
            "A0": A[:, 0], "A1": A[:, 1], "A2": A[:, 2],
            "b": np.stack([c.t for c in cameras]).T.reshape(3 * C),
            "fx": K[:, 0, 0], "fy": K[:, 1, 1], "s": K[:, 0, 1], "cx": K[:, 0, 2], "cy": K[:, 1, 2],
            "k1": d[:, 0], "k2": d[:, 1], "p1": d[:, 2], "p2": d[:, 3], "k3": d[:, 4],
            "two_p1": 2.0 * d[:, 2], "two_p2": 2.0 * d[:, 3], "r2_max": r2_max,
        }
        self.bounded = bool(np.isfinite(r2_max).any())
        self.skewed = bool(np.any(K[:, 0, 1] != 0.0))
        self.near = dtype.type(NEAR_M)
        self._columns: dict[int, SimpleNamespace] = {}

    def columns(self, ndim: int) -> SimpleNamespace:
        if ndim not in self._columns:
            shape = (-1,) + (1,) * ndim
            self._columns[ndim] = SimpleNamespace(
                **{k: v.astype(self.dtype).reshape(shape) for k, v in self._base.items()}
            )
        return self._columns[ndim]


class _Work:
    """Scratch planes for :func:`_project_inplace` (reused across calls of one shape)."""

    def __init__(self, C: int, shape: tuple[int, ...], dtype):
        self.shape = tuple(shape)
        self.xyz = np.empty((3 * C,) + self.shape, dtype=dtype)
        self.t = np.empty((4, C) + self.shape, dtype=dtype)
        self.valid = np.empty((C,) + self.shape, dtype=bool)
        self.flag = np.empty((C,) + self.shape, dtype=bool)


def _project_inplace(
    st: _Stack, X: np.ndarray, Y: np.ndarray, Z: np.ndarray, w: _Work
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The one projection implementation: world coordinates -> ``u, v, valid``.

    ``X, Y, Z`` hold the world coordinates of the points, any common shape ``S`` (views
    are fine); the results have shape ``(C,) + S`` and live in the planes of ``w`` (which
    the next call overwrites), in ``st.dtype``; pixels are finite garbage where not valid.
    Every step writes with ``out=``: fresh temporaries of this size cost a page fault per
    page.  The world -> camera transform is done by broadcasting rather than a BLAS
    product, whose threads stall badly when the other cores are busy.
    """
    C = st.C
    p = st.columns(X.ndim)
    xyz = np.multiply(p.A0, X, out=w.xyz)
    tmp = w.t.reshape((4 * C,) + w.shape)[: 3 * C]
    xyz += np.multiply(p.A1, Y, out=tmp)
    xyz += np.multiply(p.A2, Z, out=tmp)
    xyz += p.b
    x, y, z = xyz[:C], xyz[C : 2 * C], xyz[2 * C :]
    t1, t2, t3, t4 = w.t
    valid = np.greater(z, st.near, out=w.valid)
    np.maximum(z, st.near, out=z)
    np.reciprocal(z, out=z)
    x *= z  # normalised image coordinates
    y *= z
    np.multiply(x, x, out=t1)  # x^2
    np.multiply(y, y, out=t2)  # y^2
    np.multiply(x, y, out=t4)  # x y
    r2 = np.add(t1, t2, out=z)
    if st.bounded:
        valid &= np.less(r2, p.r2_max, out=w.flag)
    radial = np.multiply(r2, p.k3, out=t3)
    radial += p.k2
    radial *= r2
    radial += p.k1
    radial *= r2
    radial += 1.0
    t1 *= 2.0
    t1 += r2
    t1 *= p.p2  # p2 (r^2 + 2 x^2)
    t2 *= 2.0
    t2 += r2
    t2 *= p.p1  # p1 (r^2 + 2 y^2)
    x *= radial
    x += t1
    y *= radial
    y += t2
    np.multiply(t4, p.two_p1, out=t1)
    x += t1
    np.multiply(t4, p.two_p2, out=t2)
    y += t2  # (x, y) now distorted
    if st.skewed:
        np.multiply(y, p.s, out=t1)
        x *= p.fx
        x += t1
    else:
        x *= p.fx
    x += p.cx
    y *= p.fy
    y += p.cy
    return x, y, valid


class Camera:
    """A calibrated pinhole camera with OpenCV distortion.

    Parameters
    ----------
    K : array_like, shape (3, 3)
        Intrinsics in pixels, ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]`` with ``fx, fy > 0``;
        no entry beyond :data:`observations.coco.MAX_PIXELS`.
    R : array_like, shape (3, 3)
        World -> camera rotation (orthonormal, determinant +1, to 1e-6).
    t : array_like, shape (3,)
        World -> camera translation in metres (``Xc = R X + t``), ``|t|`` at most
        :data:`MAX_TRANSLATION_M`.
    dist : array_like, shape (5,), optional
        OpenCV distortion ``(k1, k2, p1, p2, k3)``, each at most :data:`MAX_DISTORTION`;
        zeros by default.
    size : (int, int)
        Image ``(width, height)`` in pixels, at most :data:`observations.coco.MAX_PIXELS`.
    name : str, optional
        A label (used in files and logs).
    """

    def __init__(self, K, R, t, dist=None, size: Sequence[int] = (1000, 1000), name: str = "camera"):
        label = f"camera {name!r}"
        K = _as_float_array(K, (3, 3), f"{label}: K")
        if K[1, 0] != 0.0 or K[2, 0] != 0.0 or K[2, 1] != 0.0 or K[2, 2] != 1.0:
            raise ValueError(
                f"{label}: K must have the form [[fx, s, cx], [0, fy, cy], [0, 0, 1]], got {K.tolist()}"
            )
        if K[0, 0] <= 0.0 or K[1, 1] <= 0.0:
            raise ValueError(f"{label}: K focal lengths must be positive, got fx={K[0, 0]}, fy={K[1, 1]}")
        for key, value in (("fx", K[0, 0]), ("fy", K[1, 1]), ("s", K[0, 1]), ("cx", K[0, 2]), ("cy", K[1, 2])):
            if abs(value) > MAX_PIXELS:
                raise ValueError(f"{label}: K: {key} = {value:g} px is beyond {MAX_PIXELS:g} px")
        R = _as_float_array(R, (3, 3), f"{label}: R")
        big = float(np.abs(R).max())
        if big > 1.0 + _ROTATION_TOL:  # before R R^T, which could overflow
            raise ValueError(f"{label}: R is not a rotation (an entry of magnitude {big:.6g})")
        err = float(np.abs(R @ R.T - np.eye(3)).max())
        det = float(np.linalg.det(R))
        if err > _ROTATION_TOL or det <= 0.0:
            raise ValueError(
                f"{label}: R is not a rotation (max |R R^T - I| = {err:.3g}, det = {det:.6g})"
            )
        t = _as_float_array(t, (3,), f"{label}: t")
        reach = centre_distance(t)
        if reach > MAX_TRANSLATION_M:
            raise ValueError(
                f"{label}: t: the camera is {reach:g} m from the world origin, beyond {MAX_TRANSLATION_M:g} m"
            )
        dist = np.zeros(5) if dist is None else _as_float_array(dist, (5,), f"{label}: dist")
        if np.abs(dist).max() > MAX_DISTORTION:
            raise ValueError(
                f"{label}: dist: coefficient {dist[np.argmax(np.abs(dist))]:g} is beyond {MAX_DISTORTION:g}"
            )
        try:
            width, height = (int(s) for s in size)
            if (width, height) != tuple(size):
                raise ValueError
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{label}: size must be two integers (width, height), got {size!r}") from exc
        if not (0 < width <= MAX_PIXELS and 0 < height <= MAX_PIXELS):
            raise ValueError(f"{label}: size must be positive and at most {MAX_PIXELS:g} pixels, got {size!r}")
        for arr in (K, R, t, dist):
            arr.setflags(write=False)  # a camera is immutable: rigs cache its parameters
        self.K = K
        self.R = R
        self.t = t
        self.dist = dist
        self.size = (width, height)
        self.name = str(name)
        self.r2_max = _fold_radius2(dist)

    # -- construction -------------------------------------------------------------------
    @classmethod
    def look_at(
        cls,
        position,
        target,
        focal_px: float,
        size: Sequence[int] = (1000, 1000),
        *,
        up=(0.0, 1.0, 0.0),
        dist=None,
        principal_point=None,
        name: str = "camera",
    ) -> "Camera":
        """A camera at ``position`` (metres) looking at ``target``, image up along ``up``.

        The principal point defaults to the image centre ``(width / 2, height / 2)``.
        Raises ``ValueError`` when the viewing direction is parallel to ``up``.
        """
        position = _as_float_array(position, (3,), "position")
        target = _as_float_array(target, (3,), "target")
        up = _as_float_array(up, (3,), "up")
        forward = target - position
        norm = np.linalg.norm(forward)
        if norm == 0.0:
            raise ValueError("look_at: position and target coincide")
        forward /= norm
        right = np.cross(forward, up)
        rnorm = np.linalg.norm(right)
        if rnorm < 1e-9 * max(1.0, np.linalg.norm(up)):
            raise ValueError("look_at: the viewing direction is parallel to 'up'")
        right /= rnorm
        down = np.cross(forward, right)
        R = np.stack([right, down, forward])
        width, height = size
        cx, cy = (width / 2.0, height / 2.0) if principal_point is None else principal_point
        K = np.array([[focal_px, 0.0, cx], [0.0, focal_px, cy], [0.0, 0.0, 1.0]])
        return cls(K, R, -R @ position, dist=dist, size=size, name=name)

    # -- properties ---------------------------------------------------------------------
    @property
    def position(self) -> np.ndarray:
        """Camera centre in world coordinates, metres, shape (3,)."""
        return -self.R.T @ self.t

    @property
    def image_area(self) -> float:
        """Image area in square pixels."""
        return float(self.size[0] * self.size[1])

    def _stack(self) -> _Stack:
        if not hasattr(self, "_stack_cache"):
            self._stack_cache = _Stack([self])
        return self._stack_cache

    # -- projection ---------------------------------------------------------------------
    def to_camera(self, points) -> np.ndarray:
        """World points ``(..., 3)`` -> camera coordinates ``(..., 3)``, metres."""
        points = np.asarray(points, dtype=float)
        return points @ self.R.T + self.t

    def project(self, points, return_mask: bool = False):
        """Project world points ``(..., 3)`` (metres) to pixels ``(..., 2)``.

        Points without a meaningful image (behind the camera, or past the fold of the
        distortion polynomial; see the module docstring) get NaN pixels.  With
        ``return_mask=True`` also returns that *valid* mask ``(...)`` (it does not test
        whether the pixel lies inside the image: see :meth:`in_image`).
        """
        points = np.asarray(points, dtype=float)
        if points.shape[-1:] != (3,):
            raise ValueError(f"points: expected shape (..., 3), got {points.shape}")
        X, Y, Z = np.moveaxis(points, -1, 0)
        u, v, valid = _project_inplace(self._stack(), X, Y, Z, _Work(1, X.shape, float))
        uv = np.stack([u[0], v[0]], axis=-1)
        valid = valid[0]
        uv[~valid] = np.nan
        return (uv, valid) if return_mask else uv

    def in_image(self, uv) -> np.ndarray:
        """Whether pixels ``(..., 2)`` lie in ``[0, width) x [0, height)`` (NaN: False)."""
        uv = np.asarray(uv, dtype=float)
        width, height = self.size
        with np.errstate(invalid="ignore"):
            return (uv[..., 0] >= 0) & (uv[..., 0] < width) & (uv[..., 1] >= 0) & (uv[..., 1] < height)

    def opencv(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(rvec, tvec, K, dist)`` for ``cv2.projectPoints`` (which ignores skew)."""
        import cv2

        rvec, _ = cv2.Rodrigues(self.R)
        return rvec.reshape(3), self.t.copy(), self.K.copy(), self.dist.copy()

    # -- serialisation ------------------------------------------------------------------
    def to_dict(self) -> dict:
        """A JSON-ready description (exact: floats are written with ``repr`` precision)."""
        return {
            "name": self.name,
            "size": list(self.size),
            "K": self.K.tolist(),
            "R": self.R.tolist(),
            "t": self.t.tolist(),
            "dist": self.dist.tolist(),
        }

    @classmethod
    def from_dict(cls, data: dict, where: str = "camera") -> "Camera":
        """Inverse of :meth:`to_dict`; errors name ``where`` and the field."""
        if not isinstance(data, dict):
            raise ValueError(f"{where}: expected an object, got {type(data).__name__}")
        missing = [k for k in ("size", "K", "R", "t") if k not in data]
        if missing:
            raise ValueError(f"{where}: missing field(s) {', '.join(missing)}")
        fields = {}
        for key, shape in (("K", (3, 3)), ("R", (3, 3)), ("t", (3,)), ("dist", (5,))):
            if key in data:
                fields[key] = _as_float_array(data[key], shape, f"{where}.{key}")
        size = data["size"]
        if (
            not isinstance(size, (list, tuple))
            or len(size) != 2
            or not all(isinstance(s, int) and not isinstance(s, bool) and s > 0 for s in size)
        ):
            raise ValueError(f"{where}.size: expected two positive integers [width, height], got {size!r}")
        name = data.get("name", where)
        if not isinstance(name, str):
            raise ValueError(f"{where}.name: expected a string, got {name!r}")
        try:
            return cls(fields["K"], fields["R"], fields["t"], fields.get("dist"), tuple(size), name)
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from exc

    @classmethod
    def from_parameters(cls, parameters: CameraParameters) -> "Camera":
        """The camera of a rig file's parameters (:mod:`observations.rig_io`); an error
        names the file and the camera (``parameters.where``).

        Parameters
        ----------
        parameters : CameraParameters

        Returns
        -------
        Camera

        Raises
        ------
        ValueError
            Parameters no camera has (see the class).
        """
        p = parameters
        try:
            return cls(p.K, p.R, p.t, p.dist, p.size, p.name)
        except ValueError as exc:
            raise ValueError(f"{p.where}: {exc}") from exc

    def __eq__(self, other) -> bool:
        if not isinstance(other, Camera):
            return NotImplemented
        return self.to_dict() == other.to_dict()

    def __repr__(self) -> str:
        pos = ", ".join(f"{c:.3f}" for c in self.position)
        return (
            f"Camera(name={self.name!r}, size={self.size}, f=({self.K[0, 0]:.1f}, {self.K[1, 1]:.1f}) px, "
            f"position=({pos}) m)"
        )


class CameraRig:
    """Several calibrated cameras observing one scene.

    Parameters
    ----------
    cameras : iterable of Camera
        At least one camera; names must be unique.
    """

    def __init__(self, cameras: Iterable[Camera]):
        cameras = list(cameras)
        if not cameras:
            raise ValueError("cameras: a rig needs at least one camera")
        for i, cam in enumerate(cameras):
            if not isinstance(cam, Camera):
                raise ValueError(f"cameras[{i}]: expected a Camera, got {type(cam).__name__}")
        names = [c.name for c in cameras]
        if len(set(names)) != len(names):
            raise ValueError(f"cameras: names must be unique, got {names}")
        self.cameras: tuple[Camera, ...] = tuple(cameras)
        self._stacks = {np.dtype(float): _Stack(self.cameras)}
        self._work: dict = {}
        self.sizes = np.array([c.size for c in cameras], dtype=float)  # (C, 2)
        self.image_areas = self.sizes.prod(axis=1)  # (C,)

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["_work"] = {}  # scratch planes are not worth pickling (rigs go to worker processes)
        return state

    # -- container ----------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.cameras)

    def __iter__(self) -> Iterator[Camera]:
        return iter(self.cameras)

    def __getitem__(self, i: int) -> Camera:
        return self.cameras[i]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.cameras)

    def __eq__(self, other) -> bool:
        if not isinstance(other, CameraRig):
            return NotImplemented
        return self.cameras == other.cameras

    def __repr__(self) -> str:
        return f"CameraRig({len(self)} cameras: {', '.join(self.names)})"

    # -- construction -------------------------------------------------------------------
    @classmethod
    def default(
        cls,
        n: int = 4,
        *,
        radius: float = 4.5,
        height: float = 1.5,
        target=(0.0, 1.0, 0.0),
        focal_px: float = 1150.0,
        size: Sequence[int] = (1000, 1000),
        distortion: bool = True,
    ) -> "CameraRig":
        """``n`` cameras on a circle, like the Human3.6M rig.

        Camera ``k`` sits at azimuth ``45 + 360 k / n`` degrees (about the vertical y axis,
        measured from +z towards +x), ``radius`` metres from the vertical through the
        origin and ``height`` metres above the ground, looking at ``target``; 1000 x 1000 px,
        focal ``focal_px``, principal point at the image centre.  With ``distortion`` each
        camera gets a small barrel distortion of Human3.6M's magnitude (``k1`` near -0.2:
        about 3 % radial at the middle of an image edge, 4-5 % in the corners) that differs
        slightly from camera to camera; the map stays monotone over the whole image.

        Coverage: with the defaults (4.5 m, 1150 px) a standing person (a cylinder of
        0.4 m radius, 1.9 m tall) is fully inside all four images within 1.25 m of the
        origin, inside at least three at 1.5 m, and from 1.75 m out to 3 m in only one
        image at some positions (the nearest camera is too close to see the whole body,
        and the person leaves the field of view of others).  The shared recordings roam
        up to 3 m from the origin; in about 1 % of their frames (up to a third of one
        circling recording) this rig sees the whole body in fewer than two images.  For
        them use :meth:`covering` (``covering(3.0)``: every frame in at least two).
        """
        if not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"n: expected a positive integer, got {n!r}")
        if radius <= 0:
            raise ValueError(f"radius: must be positive, got {radius}")
        cams = []
        for k in range(n):
            azimuth = np.pi / 4 + 2 * np.pi * k / n
            position = (radius * np.sin(azimuth), height, radius * np.cos(azimuth))
            if distortion:
                # Deterministic small spread between cameras, of real-lens magnitude.
                phase = 2 * np.pi * k / max(n, 1)
                dist = (
                    -0.20 + 0.01 * np.sin(phase),
                    0.22 + 0.02 * np.cos(phase),
                    -0.0010 + 0.0005 * np.cos(phase),
                    -0.0015 + 0.0005 * np.sin(phase),
                    -0.002,
                )
            else:
                dist = None
            cams.append(Camera.look_at(position, target, focal_px, size, dist=dist, name=f"cam{k}"))
        return cls(cams)

    @classmethod
    def covering(
        cls,
        volume_radius: float = 3.0,
        n: int = 4,
        *,
        min_views: int = 2,
        body_height: float = 1.9,
        body_radius: float = 0.4,
        start_radius: float = 4.5,
        step: float = 0.25,
        max_radius: float = 30.0,
        **kwargs,
    ) -> "CameraRig":
        """The :meth:`default` rig pushed back until it covers a capture volume.

        Returns the smallest camera distance (from ``start_radius`` in steps of ``step``
        metres) for which a standing person, modelled as a cylinder of ``body_radius`` and
        ``body_height`` metres on the ground, is fully inside the image of at least
        ``min_views`` cameras wherever its axis stands within ``volume_radius`` metres of
        the origin.  For 4 cameras, 1150 px, the default distortion and a 3 m volume this is
        6.25 m.  Other keyword
        arguments go to :meth:`default`.
        """
        if volume_radius < 0:
            raise ValueError(f"volume_radius: must be non-negative, got {volume_radius}")
        if not 1 <= min_views <= n:
            raise ValueError(f"min_views: must be between 1 and n={n}, got {min_views}")
        rings = np.linspace(0.0, volume_radius, max(2, int(np.ceil(volume_radius / 0.25)) + 1))
        az = np.linspace(0.0, 2 * np.pi, 72, endpoint=False)
        centres = np.stack(
            [np.outer(rings, np.sin(az)), np.zeros((rings.size, az.size)), np.outer(rings, np.cos(az))], axis=-1
        ).reshape(-1, 1, 3)
        phi = np.linspace(0.0, 2 * np.pi, 8, endpoint=False)
        ring = np.stack([body_radius * np.sin(phi), np.zeros_like(phi), body_radius * np.cos(phi)], axis=-1)
        body = np.concatenate([ring, ring + [0.0, body_height, 0.0], [[0, 0, 0], [0, body_height, 0]]])
        points = centres + body  # (P, B, 3)
        radius = start_radius
        while radius <= max_radius:
            rig = cls.default(n, radius=radius, **kwargs)
            if (rig.count_views(points).min()) >= min_views:
                return rig
            radius += step
        raise ValueError(
            f"covering: no camera distance up to {max_radius} m covers a {volume_radius} m volume "
            f"with {min_views} of {n} views"
        )

    # -- projection ---------------------------------------------------------------------
    def _project_planes(self, X: np.ndarray, Y: np.ndarray, Z: np.ndarray, reuse: bool = False):
        """World coordinates ``X, Y, Z`` (shape ``S``) -> ``u, v, valid``, each ``(C,) + S``.

        The batched hot path, in ``X.dtype``.  With ``reuse`` the results live in scratch
        buffers that the next call of the same shape overwrites.
        """
        dtype = X.dtype
        if dtype not in self._stacks:
            self._stacks[dtype] = _Stack(self.cameras, dtype)
        key = (X.shape, dtype)
        if not reuse:
            work = _Work(len(self), X.shape, dtype)
        else:
            if key not in self._work:
                # a tracker needs a chunk shape and a remainder, a partitioned one a few joint subsets
                while len(self._work) >= 4:
                    self._work.pop(next(iter(self._work)))
                self._work[key] = _Work(len(self), X.shape, dtype)
            work = self._work[key]
        return _project_inplace(self._stacks[dtype], X, Y, Z, work)

    def project(self, points, return_mask: bool = False):
        """Project world points ``(..., 3)`` (e.g. joints ``(N, J, 3)``) into every camera.

        Returns pixels ``(C, ..., 2)`` (NaN where not valid) and, with
        ``return_mask=True``, the valid mask ``(C, ...)`` (see :meth:`Camera.project`).
        """
        points = np.asarray(points, dtype=float)
        if points.shape[-1:] != (3,):
            raise ValueError(f"points: expected shape (..., 3), got {points.shape}")
        u, v, valid = self._project_planes(*np.moveaxis(points, -1, 0))
        uv = np.stack([u, v], axis=-1)
        uv[~valid] = np.nan
        return (uv, valid) if return_mask else uv

    def in_image(self, uv) -> np.ndarray:
        """Whether pixels ``(C, ..., 2)`` lie inside each camera's image (NaN: False)."""
        uv = np.asarray(uv, dtype=float)
        if uv.shape[:1] != (len(self),) or uv.shape[-1:] != (2,):
            raise ValueError(f"uv: expected shape ({len(self)}, ..., 2), got {uv.shape}")
        size = self.sizes.reshape((len(self),) + (1,) * (uv.ndim - 2) + (2,))
        with np.errstate(invalid="ignore"):
            return ((uv >= 0) & (uv < size)).all(axis=-1)

    def count_views(self, points) -> np.ndarray:
        """For point sets ``(..., P, 3)``: in how many cameras all ``P`` points are seen, ``(...)``."""
        uv, valid = self.project(points, return_mask=True)
        seen = (valid & self.in_image(uv)).all(axis=-1)
        return seen.sum(axis=0)

    # -- serialisation ------------------------------------------------------------------
    def to_dict(self) -> dict:
        return {
            "format": RIG_FORMAT,
            "version": RIG_VERSION,
            "units": {"translation": "metres", "intrinsics": "pixels"},
            "convention": (
                "OpenCV: Xc = R X + t (world -> camera); dist = [k1, k2, p1, p2, k3]; size = [width, height]"
            ),
            "cameras": [c.to_dict() for c in self.cameras],
        }

    @classmethod
    def from_dict(cls, data: dict, where: str = "rig") -> "CameraRig":
        if not isinstance(data, dict):
            raise ValueError(f"{where}: expected a JSON object, got {type(data).__name__}")
        if data.get("format", RIG_FORMAT) != RIG_FORMAT:
            raise ValueError(f"{where}.format: expected {RIG_FORMAT!r}, got {data.get('format')!r}")
        if data.get("version", RIG_VERSION) != RIG_VERSION:
            raise ValueError(f"{where}.version: unsupported version {data.get('version')!r}")
        cams = data.get("cameras")
        if not isinstance(cams, list) or not cams:
            raise ValueError(f"{where}.cameras: expected a non-empty list of cameras")
        cameras = [Camera.from_dict(c, f"{where}.cameras[{i}]") for i, c in enumerate(cams)]
        try:
            return cls(cameras)
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from exc

    @classmethod
    def from_parameters(cls, cameras: Iterable[CameraParameters], where: str = "rig") -> "CameraRig":
        """The rig of a rig file's cameras (:mod:`observations.rig_io`), each built as it
        comes (:meth:`Camera.from_parameters`).

        Parameters
        ----------
        cameras : iterable of CameraParameters
        where : str
            The file, the prefix of a message about the rig as a whole (duplicate names).

        Returns
        -------
        CameraRig

        Raises
        ------
        ValueError
            Naming the file, and the camera and field where there is one.
        """
        built = [Camera.from_parameters(p) for p in cameras]
        try:
            return cls(built)
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from exc

    def save(self, path) -> Path:
        """Write the rig in the format of ``path``'s suffix, atomically; returns the path.

        ``.json``: kinetrack's human-readable JSON (exact round trip through :meth:`load`);
        ``.toml``: Anipose / Pose2Sim calibration; ``.yaml``, ``.yml``, ``.xml``: OpenCV
        FileStorage.  See :mod:`observations.rig_formats`.
        """
        return write_rig(self, path)

    @classmethod
    def load(cls, path, *, translation_scale: float = 1.0) -> "CameraRig":
        """Read a rig, the format chosen by the suffix (as :meth:`save`); errors name the file and field.

        ``translation_scale`` (metres per file unit, e.g. ``0.001`` for millimetres)
        scales the translations of TOML and OpenCV files; see
        :func:`observations.rig_formats.read_rig`.
        """
        path = Path(path)
        fmt = rig_format(path)
        if fmt == "json":
            return cls.from_dict(read_json_rig(path, translation_scale), where=str(path))
        read = toml_cameras if fmt == "toml" else opencv_cameras
        return cls.from_parameters(read(path, translation_scale=translation_scale), where=str(path))
