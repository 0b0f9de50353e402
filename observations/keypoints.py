"""Detector-like 2D keypoints from 3D joints, and the robust likelihood of a pose given them.

**Simulated detections** (:func:`simulate`).  The true joints are projected through every
camera of a rig; then, per camera, frame and joint, independently and in this order:

1. *left/right swap* -- with probability ``swap_rate``, drawn separately for the legs
   (hip, knee, ankle) and for the arms (shoulder, elbow, wrist) of each camera and frame,
   the two legs (or the two arms) exchange their labels: the classic failure of a 2D
   detector on a person seen from behind or side-on;
2. *pixel noise* -- isotropic Gaussian, per-axis standard deviation ``sigma_px[j]`` (by
   default proportional to COCO's keypoint sigmas, :data:`observations.coco.SIGMAS_15`);
3. *outlier* -- with probability ``outlier_rate`` the detection is replaced by a point
   drawn uniformly over the image;
4. *dropout* -- with probability ``dropout_rate`` the detection is missing.

A keypoint is visible only when its source joint projects inside the image (in front of
the camera, see :mod:`observations.camera`), it was not dropped, and the final detection
lies inside the image.  Invisible keypoints hold NaN pixels.

**Likelihood** (:class:`KeypointLikelihood`).  For predicted joints ``X`` and detections
``d_cj`` the log-likelihood is a robust per-keypoint mixture of a Gaussian and a uniform
outlier density over the image (area ``A_c``)::

    log p(d | X) = (1 / T) sum_{c, j visible} w_cj log( (1 - eps) N(d_cj; pi_c(X_j), sigma_j^2 I)
                                                        + eps / A_c )

with ``N`` the 2D isotropic normal density (``1 / (2 pi sigma^2) exp(-|r|^2 / (2 sigma^2))``),
``w_cj`` the detection confidence (1 without one) and ``T`` a temperature: ``T > 1``
flattens the likelihood, ``p^(1/T)``, as the layers of an annealed particle filter need.
A joint with no image in camera ``c`` (behind it) meets only the uniform term.  Each term
lies between ``log(eps / A_c)`` and ``log((1 - eps) / (2 pi sigma_j^2) + eps / A_c)``, so
one wild detection moves the total by at most the difference, whatever the pose.
Detections with NaN or infinite pixels, or NaN confidence, count as not visible; a frame
with nothing visible gives 0 for every pose (a constant: the weights stay as they are).
"""
from __future__ import annotations

import io
import json
import struct
import zipfile
import zlib
from pathlib import Path
from typing import Sequence

import numpy as np

from .camera import CameraRig
from .coco import LEFT_RIGHT_PAIRS, MAX_FRAMES, MAX_PIXELS, N_JOINTS, SIGMAS_15, parse_error, read_coco_json

__all__ = [
    "DEFAULT_SCALE_PX",
    "DetectorNoise",
    "KeypointLikelihood",
    "Keypoints2D",
    "coco_sigma_px",
    "simulate",
]

#: Person scale (pixels) that turns COCO sigmas into pixel noise by default: about 3 to 5 px
#: for limbs and hips, 1.75 px for the head.
DEFAULT_SCALE_PX = 50.0

#: Particles per block in the likelihood (the scratch planes of a block fit in cache).
_CHUNK = 2048

#: Joints of the two limb pairs a swap exchanges: legs, arms (left indices, right indices).
_LIMBS = tuple(tuple(zip(*LEFT_RIGHT_PAIRS[k : k + 3])) for k in (0, 3))


def coco_sigma_px(scale_px: float = DEFAULT_SCALE_PX) -> np.ndarray:
    """Per-joint pixel noise ``(15,)``: COCO's sigmas times a person scale in pixels."""
    if not np.isfinite(scale_px) or scale_px <= 0:
        raise ValueError(f"scale_px: must be positive, got {scale_px}")
    return SIGMAS_15 * float(scale_px)


def _sigma_array(sigma_px, n_joints: int | None, what: str = "sigma_px") -> np.ndarray:
    sigma = np.array(coco_sigma_px() if sigma_px is None else sigma_px, dtype=float)
    if sigma.ndim == 0:
        sigma = np.full(n_joints or 1, float(sigma))
    if sigma.ndim != 1 or (n_joints is not None and sigma.shape != (n_joints,)):
        raise ValueError(f"{what}: expected a scalar or shape ({n_joints},), got shape {sigma.shape}")
    if not np.all(np.isfinite(sigma)) or np.any(sigma <= 0):
        raise ValueError(f"{what}: every sigma must be positive and finite, got {sigma}")
    return sigma


def _rate(value, what: str, upper_open: bool = False) -> float:
    value = float(value)
    if not (0.0 <= value < 1.0 if upper_open else 0.0 <= value <= 1.0):
        raise ValueError(f"{what}: must be a probability in [0, 1{')' if upper_open else ']'}, got {value}")
    return value


class DetectorNoise:
    """How a 2D detector errs (see the module docstring for the order of the effects).

    Parameters
    ----------
    sigma_px : float or array_like of shape (15,), optional
        Per-axis pixel noise per joint; default :func:`coco_sigma_px` ``(50 px)``.
    dropout_rate : float
        Probability that a keypoint is missing.
    outlier_rate : float
        Probability that a detection lands uniformly anywhere in the image.
    swap_rate : float
        Probability, per limb pair (legs, arms), of a left/right swap.
    """

    def __init__(
        self,
        sigma_px=None,
        dropout_rate: float = 0.05,
        outlier_rate: float = 0.02,
        swap_rate: float = 0.02,
    ):
        self.sigma_px = _sigma_array(sigma_px, N_JOINTS)
        self.dropout_rate = _rate(dropout_rate, "dropout_rate")
        self.outlier_rate = _rate(outlier_rate, "outlier_rate")
        self.swap_rate = _rate(swap_rate, "swap_rate")

    def to_dict(self) -> dict:
        return {
            "sigma_px": self.sigma_px.tolist(),
            "dropout_rate": self.dropout_rate,
            "outlier_rate": self.outlier_rate,
            "swap_rate": self.swap_rate,
        }

    @classmethod
    def from_dict(cls, data: dict) -> "DetectorNoise":
        return cls(**data)

    def __eq__(self, other) -> bool:
        if not isinstance(other, DetectorNoise):
            return NotImplemented
        return self.to_dict() == other.to_dict()

    def __repr__(self) -> str:
        return (
            f"DetectorNoise(sigma_px={np.round(self.sigma_px, 2).tolist()}, dropout_rate={self.dropout_rate}, "
            f"outlier_rate={self.outlier_rate}, swap_rate={self.swap_rate})"
        )


class Keypoints2D:
    """2D keypoints of one person in every camera of a rig over a sequence.

    Parameters
    ----------
    uv : array_like, shape (C, T, J, 2)
        Pixels; the value of an invisible keypoint is irrelevant (NaN by convention).
        Keypoints with non-finite pixels are made invisible here (infinite pixels become
        NaN); pixels beyond :data:`observations.coco.MAX_PIXELS` (either sign, visible or
        not) are refused.
    visible : array_like of bool, shape (C, T, J)
        Which keypoints were detected.
    confidence : array_like, shape (C, T, J), optional
        Detection confidence in [0, 1] (real detections); ``None`` for simulated ones.
        NaN makes a keypoint invisible; an infinite confidence is refused.
    settings : dict, optional
        JSON-ready description of what made them (noise settings, source files).
    camera_names : sequence of str, optional
        One name per camera (the rig's).
    outlier, swapped : array_like of bool, shape (C, T, J), optional
        Ground truth of a simulation: which detections are outliers, which carry the
        other side's label.
    """

    def __init__(
        self,
        uv,
        visible,
        confidence=None,
        settings: dict | None = None,
        camera_names: Sequence[str] | None = None,
        outlier=None,
        swapped=None,
    ):
        uv = _real_array(uv, "uv")
        if uv.ndim != 4 or uv.shape[-1] != 2:
            raise ValueError(f"uv: expected shape (C, T, J, 2), got {uv.shape}")
        far = np.abs(uv) > MAX_PIXELS
        far &= np.isfinite(uv)
        if far.any():
            c, t, j, a = (int(i[0]) for i in np.nonzero(far))
            raise ValueError(
                f"uv: {uv[c, t, j, a]:g} px (camera {c}, frame {t}, joint {j}) is beyond {MAX_PIXELS:g} px"
            )
        if np.isinf(uv).any():
            uv = np.where(np.isinf(uv), np.nan, uv)
        shape = uv.shape[:3]
        visible = np.asarray(visible)
        if visible.shape != shape:
            raise ValueError(f"visible: expected shape {shape}, got {visible.shape}")
        if visible.dtype != bool:
            raise ValueError(f"visible: expected booleans, got dtype {visible.dtype}")
        self.uv = uv
        self.visible = visible & np.isfinite(uv).all(axis=-1)
        self.confidence = None
        if confidence is not None:
            confidence = _real_array(confidence, "confidence")
            if confidence.shape != shape:
                raise ValueError(f"confidence: expected shape {shape}, got {confidence.shape}")
            if np.isinf(confidence).any():
                c, t, j = (int(i[0]) for i in np.nonzero(np.isinf(confidence)))
                raise ValueError(f"confidence: infinite value (camera {c}, frame {t}, joint {j})")
            self.visible &= ~np.isnan(confidence)
            self.confidence = confidence
        for name, arr in (("outlier", outlier), ("swapped", swapped)):
            if arr is not None:
                arr = np.asarray(arr)
                if arr.shape != shape or arr.dtype != bool:
                    raise ValueError(f"{name}: expected booleans of shape {shape}, got {arr.dtype} {arr.shape}")
            setattr(self, name, arr)
        self.settings = dict(settings or {})
        if camera_names is not None:
            camera_names = tuple(str(n) for n in camera_names)
            if len(camera_names) != shape[0]:
                raise ValueError(f"camera_names: expected {shape[0]} names, got {len(camera_names)}")
        self.camera_names = camera_names

    @property
    def n_cameras(self) -> int:
        return self.uv.shape[0]

    @property
    def n_frames(self) -> int:
        return self.uv.shape[1]

    @property
    def n_joints(self) -> int:
        return self.uv.shape[2]

    def __len__(self) -> int:
        return self.n_frames

    def frame(self, t: int) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """``(uv (C, J, 2), visible (C, J), confidence (C, J) or None)`` of frame ``t``."""
        if not -self.n_frames <= t < self.n_frames:
            raise ValueError(f"frame {t} out of range: {self.n_frames} frames")
        conf = None if self.confidence is None else self.confidence[:, t]
        return self.uv[:, t], self.visible[:, t], conf

    def __repr__(self) -> str:
        return (
            f"Keypoints2D({self.n_cameras} cameras, {self.n_frames} frames, {self.n_joints} joints, "
            f"{self.visible.mean():.1%} visible)"
        )

    # -- files --------------------------------------------------------------------------
    def save(self, path) -> Path:
        """Write an ``.npz`` (compressed; exact round trip through :meth:`load`)."""
        path = Path(path)
        arrays = {"uv": self.uv, "visible": self.visible, "settings": np.array(json.dumps(self.settings))}
        for name in ("confidence", "outlier", "swapped"):
            if getattr(self, name) is not None:
                arrays[name] = getattr(self, name)
        if self.camera_names is not None:
            arrays["camera_names"] = np.array(self.camera_names)
        with open(path, "wb") as fh:
            np.savez_compressed(fh, **arrays)
        return path

    @classmethod
    def load(cls, path) -> "Keypoints2D":
        """Read a file written by :meth:`save`; errors name the file and the array.

        Besides the checks of the constructor, a file whose ``uv`` holds infinite pixels is
        refused (:meth:`save` writes NaN for them), and so is a damaged archive (``ValueError``
        naming the file, never an error of the zip or numpy layers).
        """
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"keypoint file not found: {path}")
        arrays = _read_npz(path)
        for key in ("uv", "visible"):
            if key not in arrays:
                raise ValueError(f"{path}: missing array {key!r}")
        uv = arrays["uv"]
        if uv.dtype.kind == "f" and np.isinf(uv).any():
            raise ValueError(f"{path}: array 'uv' holds infinite pixels (NaN marks a missed keypoint)")
        try:
            settings = json.loads(str(arrays["settings"])) if "settings" in arrays else {}
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path}: array 'settings' is not valid JSON ({exc.msg})") from exc
        except (ValueError, RecursionError) as exc:  # e.g. an integer of more than 4300 digits
            raise ValueError(f"{path}: array 'settings' is not valid JSON ({parse_error(exc)})") from exc
        if not isinstance(settings, dict):
            raise ValueError(f"{path}: array 'settings' is not a JSON object")
        names = arrays.get("camera_names")
        if names is not None and names.ndim != 1:
            raise ValueError(f"{path}: array 'camera_names': expected one name per camera, got shape {names.shape}")
        try:
            return cls(
                arrays["uv"],
                arrays["visible"],
                arrays.get("confidence"),
                settings,
                None if names is None else names.tolist(),
                arrays.get("outlier"),
                arrays.get("swapped"),
            )
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from exc

    @classmethod
    def from_coco(
        cls,
        paths: Sequence,
        *,
        first_frame: int | None = None,
        n_frames: int | None = None,
        min_confidence: float = 0.0,
        camera_names: Sequence[str] | None = None,
    ) -> "Keypoints2D":
        """Import real detections: one COCO-17 keypoint JSON per camera, in rig order.

        Layouts, the 17 -> 15 mapping and the choice of person are described in
        :mod:`observations.coco`.  Frame ``t`` of the result is image/frame id
        ``first_frame + t`` (default: the smallest id in any file): the ids are frame
        numbers, and an id without a detection (a gap) is a frame where nothing is seen.
        ``n_frames`` defaults to reach the largest id, and detections outside
        ``[first_frame, first_frame + n_frames)`` are left out.  Since the frames of the
        gaps are allocated, a default range longer than ``10 * ids + 1000`` frames (``ids``
        the number of distinct ids) is refused, naming the files holding the first and last
        id, and so is any range longer than :data:`observations.coco.MAX_FRAMES`: ids 0 and
        10**12 are an error, not 218 TiB (:func:`observations.detections.load_detections`
        maps such ids one by one).  Frames a camera has no detection for are invisible
        there.  The files must be in the order of the rig's cameras.
        """
        paths = [Path(p) for p in paths]
        if not paths:
            raise ValueError("paths: expected one keypoint file per camera")
        per_camera = [read_coco_json(p, min_confidence) for p in paths]
        ids = np.concatenate([f for f, _, _ in per_camera])
        if ids.size == 0 and (first_frame is None or n_frames is None):
            raise ValueError(f"no detections in {', '.join(map(str, paths))}")
        start = int(ids.min()) if first_frame is None else int(first_frame)
        count = int(ids.max()) - start + 1 if n_frames is None else int(n_frames)
        if count <= 0:
            raise ValueError(f"n_frames: no frames from first_frame={start} (got {count})")
        distinct = np.unique(ids).size
        limit = MAX_FRAMES if n_frames is not None else min(MAX_FRAMES, 10 * distinct + 1000)
        if count > limit:
            low, high = (min(ids.tolist()), max(ids.tolist())) if ids.size else (start, start)
            holders = [p for p, (f, _, _) in zip(paths, per_camera) if f.size and f[0] == low][:1]
            holders += [p for p, (f, _, _) in zip(paths, per_camera) if f.size and f[-1] == high][:1]
            named = ", ".join(dict.fromkeys(map(str, holders or paths)))
            raise ValueError(
                f"{named}: frames {start} to {start + count - 1} are {count} frames for {distinct} "
                f"distinct ids, more than {limit}; observations.detections.load_detections maps "
                "sparse ids one by one"
            )
        C = len(paths)
        uv = np.full((C, count, N_JOINTS, 2), np.nan)
        conf = np.zeros((C, count, N_JOINTS))
        for c, (frames, uv_c, conf_c) in enumerate(per_camera):
            t = frames - start
            keep = (t >= 0) & (t < count)
            uv[c, t[keep]] = uv_c[keep]
            conf[c, t[keep]] = conf_c[keep]
        visible = conf > min_confidence
        visible &= np.isfinite(uv).all(axis=-1)
        uv[~visible] = np.nan
        settings = {
            "source": "coco",
            "files": [str(p) for p in paths],
            "first_frame": start,
            "min_confidence": float(min_confidence),
        }
        names = camera_names if camera_names is not None else [p.stem for p in paths]
        return cls(uv, visible, conf, settings, names)


def _real_array(value, what: str) -> np.ndarray:
    """``value`` as a float array; non-numeric data (text, complex numbers) refused."""
    arr = np.asarray(value)
    if arr.dtype.kind not in "biuf":
        raise ValueError(f"{what}: expected real numbers, got dtype {arr.dtype}")
    return arr.astype(float, copy=False)


#: What a damaged ``.npz`` raises in the zip and numpy layers.
_NPZ_ERRORS = (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError, KeyError, RuntimeError,
               NotImplementedError, struct.error, OverflowError, SyntaxError, TypeError)


def _read_npz(path: Path) -> dict[str, np.ndarray]:
    """The arrays of an ``.npz`` (no pickles); a damaged archive is a ``ValueError`` naming the file.

    Every member is decompressed before numpy parses it, and an array whose header claims
    more data than the member holds is refused before anything is allocated for it.
    """
    arrays = {}
    try:
        with zipfile.ZipFile(path) as archive:
            for info in archive.infolist():
                name = info.filename[:-4] if info.filename.endswith(".npy") else info.filename
                with archive.open(info) as member:
                    data = member.read()
                buffer = io.BytesIO(data)
                version = np.lib.format.read_magic(buffer)
                if version == (1, 0):
                    shape, _, dtype = np.lib.format.read_array_header_1_0(buffer)
                elif version == (2, 0):
                    shape, _, dtype = np.lib.format.read_array_header_2_0(buffer)
                else:
                    raise ValueError(f"array {name!r}: unsupported .npy version {version}")
                if dtype.hasobject:
                    raise ValueError(f"array {name!r}: holds Python objects")
                if int(np.prod(shape, dtype=object)) * dtype.itemsize > len(data) - buffer.tell():
                    raise ValueError(f"array {name!r}: truncated (its header claims more data than it holds)")
                buffer.seek(0)
                arrays[name] = np.lib.format.read_array(buffer, allow_pickle=False)
    except _NPZ_ERRORS as exc:
        raise ValueError(f"{path}: not a keypoint .npz file ({exc})") from None
    return arrays


def _swap_permutation(draws: np.ndarray) -> np.ndarray:
    """Joint index maps ``(..., J)`` from per-limb swap draws ``(..., 2)`` (legs, arms)."""
    perm = np.broadcast_to(np.arange(N_JOINTS), draws.shape[:-1] + (N_JOINTS,)).copy()
    for k, (left, right) in enumerate(_LIMBS):
        swap = draws[..., k : k + 1]
        perm[..., list(left)] = np.where(swap, right, left)
        perm[..., list(right)] = np.where(swap, left, right)
    return perm


def simulate(
    positions, rig: CameraRig, noise: DetectorNoise | None = None, rng: np.random.Generator | None = None
) -> Keypoints2D:
    """Detector-like keypoints of a 3D joint sequence in every camera of ``rig``.

    Parameters
    ----------
    positions : array_like, shape (T, 15, 3)
        True joints in metres (world frame of the rig).
    rig : CameraRig
    noise : DetectorNoise, optional
        Default ``DetectorNoise()``.
    rng : numpy.random.Generator
        Source of every random draw (required: results are reproducible from its seed).

    Returns
    -------
    Keypoints2D
        ``uv (C, T, 15, 2)``, ``visible (C, T, 15)``, the ground-truth ``outlier`` and
        ``swapped`` masks, and ``settings = {"source": "simulate", "noise": ...}``.
    """
    if not isinstance(rng, np.random.Generator):
        raise ValueError("rng: expected a numpy.random.Generator (e.g. np.random.default_rng(0))")
    noise = DetectorNoise() if noise is None else noise
    positions = np.asarray(positions, dtype=float)
    if positions.ndim != 3 or positions.shape[1:] != (N_JOINTS, 3):
        raise ValueError(f"positions: expected shape (T, {N_JOINTS}, 3), got {positions.shape}")
    if not np.all(np.isfinite(positions)):
        bad = np.flatnonzero(~np.isfinite(positions).all(axis=(1, 2)))
        raise ValueError(f"positions: NaN or infinite values in frame(s) {bad[:10].tolist()}")
    C, T, J = len(rig), positions.shape[0], N_JOINTS

    true_uv, valid = rig.project(positions, return_mask=True)  # (C, T, J, 2), (C, T, J)
    seen = valid & rig.in_image(true_uv)

    perm = _swap_permutation(rng.random((C, T, len(_LIMBS))) < noise.swap_rate)
    uv = np.take_along_axis(true_uv, perm[..., None], axis=2)
    seen = np.take_along_axis(seen, perm, axis=2)
    swapped = perm != np.arange(J)

    uv = uv + rng.standard_normal((C, T, J, 2)) * noise.sigma_px[:, None]

    outlier = (rng.random((C, T, J)) < noise.outlier_rate) & seen
    anywhere = rng.random((C, T, J, 2)) * rig.sizes[:, None, None, :]
    uv = np.where(outlier[..., None], anywhere, uv)

    dropped = rng.random((C, T, J)) < noise.dropout_rate
    visible = seen & ~dropped & rig.in_image(uv)
    uv[~visible] = np.nan
    settings = {"source": "simulate", "noise": noise.to_dict()}
    return Keypoints2D(uv, visible, None, settings, rig.names, outlier & visible, swapped & visible)


#: Residuals are clipped to this many pixels before squaring (no float32 overflow).
RESIDUAL_CLIP_PX = 1e6


class KeypointLikelihood:
    """Robust likelihood of 3D joints given 2D detections (module docstring, equation).

    Parameters
    ----------
    rig : CameraRig
        The calibrated cameras the detections come from.
    sigma_px : float or array_like of shape (J,), optional
        Per-axis pixel standard deviation of a detection per joint; default
        :func:`coco_sigma_px` (15 joints).
    outlier_rate : float
        Mixture weight ``eps`` of the uniform outlier term, in (0, 1).
    dtype : {"float32", "float64"}
        Precision of the projection and the per-keypoint terms.  Single precision is
        about twice as fast; its error (below 1e-4 px, about 1e-4 nats in a sum over 60
        keypoints) is far below the detection noise.

    Notes
    -----
    The projection runs in scratch buffers kept between calls of one particle count, so
    one instance must not be shared by concurrent threads.
    """

    def __init__(self, rig: CameraRig, sigma_px=None, outlier_rate: float = 0.05, dtype="float32"):
        if not isinstance(rig, CameraRig):
            raise ValueError(f"rig: expected a CameraRig, got {type(rig).__name__}")
        eps = float(outlier_rate)
        if not 0.0 < eps < 1.0:
            raise ValueError(f"outlier_rate: must be in (0, 1) (the mixture needs its outlier term), got {eps}")
        dt = np.dtype(dtype)
        if dt not in (np.dtype(np.float32), np.dtype(np.float64)):
            raise ValueError(f"dtype: expected float32 or float64, got {dtype!r}")
        self.rig = rig
        self.chunk = _CHUNK
        self.sigma_px = _sigma_array(sigma_px, None)
        self.outlier_rate = eps
        self.dtype = dt
        # log((1 - eps) N) = log_norm_j - d^2 half_prec_j;  uniform term: log_floor_c.
        self._log_norm = np.log1p(-eps) - np.log(2.0 * np.pi * self.sigma_px**2)  # (J,)
        self._half_prec = 0.5 / self.sigma_px**2  # (J,)
        self._log_floor = np.log(eps) - np.log(rig.image_areas)  # (C,)
        # Shapes (1, J, 1) and (C, J, 1) for the (C, J, N) layout of the hot path.
        self._neg_half_prec = (-self._half_prec).astype(dt)[None, :, None]
        self._gap = (self._log_norm[None, :] - self._log_floor[:, None]).astype(dt)[:, :, None]

    @classmethod
    def from_noise(
        cls, rig: CameraRig, noise: DetectorNoise, min_outlier_rate: float = 0.01, dtype="float32"
    ) -> "KeypointLikelihood":
        """The likelihood matched to a simulated detector.

        Swapped limbs look like outliers to a per-keypoint model, so the mixture weight is
        ``outlier_rate + swap_rate`` (at least ``min_outlier_rate``, at most 0.5).
        """
        eps = float(np.clip(noise.outlier_rate + noise.swap_rate, min_outlier_rate, 0.5))
        return cls(rig, noise.sigma_px, eps, dtype)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Smallest and largest possible value of one keypoint's term, each ``(C, J)``."""
        low = np.repeat(self._log_floor[:, None], self.sigma_px.size, axis=1)
        high = np.logaddexp(self._log_norm[None, :], self._log_floor[:, None])
        return low, high

    def _check(self, joints, uv, visible, confidence):
        joints = np.asarray(joints, dtype=float)
        if joints.ndim != 3 or joints.shape[-1] != 3:
            raise ValueError(f"joints: expected shape (N, J, 3), got {joints.shape}")
        J = joints.shape[1]
        if self.sigma_px.size not in (1, J):
            raise ValueError(f"joints: {J} joints but sigma_px has {self.sigma_px.size} entries")
        if not np.isfinite(joints).all():
            raise ValueError("joints: NaN or infinite joint positions")
        C = len(self.rig)
        uv = np.asarray(uv, dtype=float)
        if uv.shape != (C, J, 2):
            raise ValueError(f"uv: expected shape ({C}, {J}, 2) for a {C}-camera rig, got {uv.shape}")
        visible = np.asarray(visible)
        if visible.shape != (C, J):
            raise ValueError(f"visible: expected shape ({C}, {J}), got {visible.shape}")
        finite = np.isfinite(uv).all(axis=-1)
        weight = (visible.astype(bool) & finite).astype(float)
        if confidence is not None:
            confidence = np.asarray(confidence, dtype=float)
            if confidence.shape != (C, J):
                raise ValueError(f"confidence: expected shape ({C}, {J}), got {confidence.shape}")
            if np.any(confidence < 0) or np.any(np.isinf(confidence)):
                raise ValueError("confidence: must be finite and non-negative (NaN counts as 0)")
            weight *= np.nan_to_num(confidence, nan=0.0)
        uv = np.where(finite[..., None], uv, 0.0)
        return joints, uv, weight

    def _softplus_terms(self, joints: np.ndarray, uv: np.ndarray, select=None) -> np.ndarray:
        """``log(1 + (1 - eps) N A / eps)`` of every camera, joint and pose, ``(C, J, N)``.

        Adding ``log(eps / A_c)`` gives the keypoint's term.  The exponent is at most
        ``log((1 - eps) A / (2 pi sigma^2 eps))``, far from overflow for any sensible
        sigma; ``log(1 + x)`` instead of ``log1p`` loses only ``x < 1e-7`` (single
        precision), where the term is zero to that accuracy anyway.
        """
        N, J = joints.shape[:2]
        C = len(self.rig)
        # Contiguous (3, J, N): planes are then (C, J, N), particles innermost.
        X, Y, Z = np.ascontiguousarray(joints.transpose(2, 1, 0), dtype=self.dtype)
        u, v, valid = self.rig._project_planes(X, Y, Z, reuse=True)
        obs = uv.astype(self.dtype)
        u -= obs[:, :, 0, None]
        v -= obs[:, :, 1, None]
        # a pose projected near a camera's plane lands ~1e20 px away, whose square
        # overflows single precision; any residual beyond 1e6 px has the same term (the
        # keypoint's Gaussian is zero there to every digit), so clip before squaring
        np.clip(u, -RESIDUAL_CLIP_PX, RESIDUAL_CLIP_PX, out=u)
        np.clip(v, -RESIDUAL_CLIP_PX, RESIDUAL_CLIP_PX, out=v)
        u *= u
        v *= v
        u += v  # squared residual, pixels^2
        if select is None or self.sigma_px.size == 1:
            u *= self._neg_half_prec
            u += self._gap
        else:                       # joints and uv hold only the selected joints
            u *= self._neg_half_prec[:, select]
            u += self._gap[:, select]
        np.exp(u, out=u)
        u *= valid  # no image: only the uniform term
        u += 1.0
        np.log(u, out=u)
        return u

    def per_keypoint(self, joints, uv, visible, confidence=None, select=None) -> np.ndarray:
        """The weighted terms ``w_cj log(...)`` of every pose, ``(N, C, J)`` (0 where unseen).

        ``select`` (joint indices) computes only those joints' terms: ``(N, C, len(select))``,
        equal to the full result's columns (a partitioned filter scores a few joints at a
        time).
        """
        joints, uv, weight = self._check(joints, uv, visible, confidence)
        if select is not None:
            select = np.asarray(select, dtype=int)
            joints, uv, weight = joints[:, select], uv[:, select], weight[:, select]
        terms = self._softplus_terms(joints, uv, select).astype(float) + self._log_floor[:, None, None]
        return (terms * weight[:, :, None]).transpose(2, 0, 1)

    def log_likelihood(self, joints, uv, visible, confidence=None, temperature: float = 1.0) -> np.ndarray:
        """Log-likelihood of each pose given one frame of detections.

        Parameters
        ----------
        joints : array_like, shape (N, J, 3)
            Candidate poses (particles), metres, world frame.
        uv : array_like, shape (C, J, 2)
            Detections in pixels, one row per camera of the rig; NaN/inf: not visible.
        visible : array_like of bool, shape (C, J)
        confidence : array_like, shape (C, J), optional
            Per-detection weight in [0, 1]; NaN counts as 0.
        temperature : float
            ``T > 0``; the result is divided by it.

        Returns
        -------
        ndarray, shape (N,)
            Finite for finite joints; identically 0 when nothing is visible.
        """
        if not np.isfinite(temperature) or temperature <= 0:
            raise ValueError(f"temperature: must be positive and finite, got {temperature}")
        joints, uv, weight = self._check(joints, uv, visible, confidence)
        if not weight.any():
            return np.zeros(joints.shape[0])
        C, J = weight.shape
        w = weight.reshape(C * J).astype(self.dtype)
        out = np.empty(joints.shape[0])
        # Blocks of particles keep the scratch planes in cache (several times faster for
        # 10,000 particles); einsum's own loop, not BLAS, whose threads stall when the
        # other cores are busy.
        for start in range(0, joints.shape[0], self.chunk):
            block = slice(start, start + self.chunk)
            terms = self._softplus_terms(joints[block], uv).reshape(C * J, -1)
            out[block] = np.einsum("k,kn->n", w, terms)
        out += float((weight * self._log_floor[:, None]).sum())
        if temperature != 1.0:
            out /= temperature
        return out
