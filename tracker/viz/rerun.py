"""Rerun recordings (``.rrd``) of a tracking run, for offline inspection.

A recording holds, on the ``frame`` timeline (sequence numbers, one per tracked frame):

``world``                         world frame: metres, Y up (``RIGHT_HAND_Y_UP``), static
``world/truth``                   true skeleton: joints (``Points3D``) and bones (``LineStrips3D``)
``world/estimate``                estimated skeleton, same layout
``world/particles``               joints of the ``max_particles`` heaviest particles, coloured
                                  by weight (viridis: dark = light weight, yellow = heaviest)
``world/cameras/cam{i}``          static camera pose (``Transform3D``) and intrinsics
                                  (``Pinhole``); its children live in that camera's image
``world/cameras/cam{i}/keypoints``  observed (visible) 2D detections, pixels
``world/cameras/cam{i}/estimate``   the estimate projected into the image: joints and bones
``metrics/ess``, ``metrics/mpjpe_mm``, ``metrics/log_evidence``   time series (``Scalars``)

and a default blueprint: a 3D view of ``world``, one 2D view per camera and a time-series
view of ``metrics``.

**Cameras.**  Any object with ``K (3, 3)``, ``R (3, 3)``, ``t (3,)`` and ``size (w, h)``
(pixels) works, e.g. :class:`observations.camera.Camera`.  ``R, t`` map world to camera
coordinates in the OpenCV convention, ``x_cam = R x_world + t``, with the camera looking
down +Z, X right and Y down in the image; so the camera entity's pose is the inverse
(``world_from_camera``: rotation ``R^T``, translation ``-R^T t``, the camera centre) and
the pinhole's ``camera_xyz`` is ``RDF`` (right, down, forward).  Lens distortion is not
drawn: 2D points are logged in pixels as given.

**Reading a recording back** (the tests do this): ``rerun.chunk.RrdReader(path).stream()``
yields chunks; ``chunk.entity_path`` is ``"/world/truth"`` etc. and
``chunk.to_record_batch()`` has a ``frame`` column and e.g. ``Points3D:positions``
(float32).  One entity can span several chunks.  The file is complete only after
:meth:`RerunLogger.close` (or the end of a ``with`` block).

Written against rerun-sdk 0.41.0 (``pyproject.toml`` pins it; the API moves between
releases).  ``rerun FILE.rrd`` opens the viewer at the last frame.  Without a display,
``rerun FILE.rrd --headless --window-size 1000x700 --screenshot-to OUT.png`` renders the
default layout (needs a Vulkan driver, e.g. Debian's ``mesa-vulkan-drivers``; with
Mesa 22.3's software rasteriser the default 1920x1080 window fails, a smaller one works).
"""
from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from tracker import metrics
from tracker.body import N_JOINTS, PARENTS
from tracker.paths import check_writable

#: Bones as (parent, child) joint pairs, from the body model's parent table.
SKELETON_EDGES: tuple[tuple[int, int], ...] = tuple(
    (p, j) for j, p in enumerate(PARENTS) if p >= 0
)

TRUTH_COLOUR = (60, 200, 80)
ESTIMATE_COLOUR = (255, 140, 20)
KEYPOINT_COLOUR = (40, 160, 255)
JOINT_RADIUS_M = 0.02
BONE_RADIUS_M = 0.008
PARTICLE_RADIUS_M = 0.006
KEYPOINT_RADIUS_PX = 4.0
BONE_RADIUS_PX = 1.5


def _array(value: Any, shape: tuple[int | None, ...], what: str, dtype=float) -> np.ndarray:
    """``value`` as an array of the given shape (``None`` = any length), else ValueError."""
    a = np.asarray(value, dtype=dtype)
    if a.ndim != len(shape) or any(s is not None and s != n for s, n in zip(shape, a.shape)):
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{what} must have shape {want}, got {a.shape}")
    return a


def _camera_arrays(cam: Any, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[int, int]]:
    try:
        K, R, t, size = cam.K, cam.R, cam.t, cam.size
    except AttributeError as exc:
        raise ValueError(f"cameras[{i}] needs attributes K, R, t and size: {exc}") from None
    K = _array(K, (3, 3), f"cameras[{i}].K")
    R = _array(R, (3, 3), f"cameras[{i}].R")
    t = _array(np.reshape(t, -1), (3,), f"cameras[{i}].t")
    w, h = (int(s) for s in size)
    if w <= 0 or h <= 0:
        raise ValueError(f"cameras[{i}].size must be positive (width, height), got {size!r}")
    return K, R, t, (w, h)


_VIRIDIS: np.ndarray | None = None


def viridis(x: np.ndarray) -> np.ndarray:
    """RGB ``uint8`` colours ``(..., 3)`` of values in ``[0, 1]`` on matplotlib's viridis
    (its 256-entry table, nearest entry)."""
    global _VIRIDIS
    if _VIRIDIS is None:
        from matplotlib import colormaps

        _VIRIDIS = (255 * colormaps["viridis"](np.arange(256))[:, :3] + 0.5).astype(np.uint8)
    level = np.clip(np.asarray(x, dtype=float), 0.0, 1.0)
    return _VIRIDIS[np.rint(255 * level).astype(np.intp)]


def _pack_rgba(rgb: np.ndarray) -> np.ndarray:
    """Opaque RGB ``uint8 (..., 3)`` -> Rerun's packed ``0xRRGGBBAA`` ``uint32 (...)``."""
    c = rgb.astype(np.uint32)
    return (c[..., 0] << 24) | (c[..., 1] << 16) | (c[..., 2] << 8) | np.uint32(255)


def top_particles(weights: np.ndarray | None, n_particles: int, k: int) -> np.ndarray:
    """Indices of the ``k`` heaviest particles, heaviest first (the first ``k`` if no
    weights are given)."""
    k = min(k, n_particles)
    if weights is None:
        return np.arange(k)
    if k == 0:
        return np.zeros(0, dtype=np.intp)
    if k < n_particles:
        idx = np.argpartition(-weights, k - 1)[:k]
    else:
        idx = np.arange(n_particles)
    return idx[np.argsort(-weights[idx], kind="stable")]


class RerunLogger:
    """Write a tracking run to a Rerun ``.rrd`` file.

    Parameters
    ----------
    path : str or Path
        Output file; its directory must exist and be writable.
    cameras : sequence of camera-like, optional
        Objects with ``K (3, 3)``, ``R (3, 3)``, ``t (3,)`` (world -> camera, OpenCV) and
        ``size (width, height)``.  Logged once, statically; needed to log keypoints.
    skeleton_edges : sequence of (int, int), optional
        Bones as joint pairs; default :data:`SKELETON_EDGES` (from ``body.PARENTS``).
    max_particles : int
        At most this many particles (the heaviest) are logged per frame; 0 logs none.
    application_id : str
        Rerun application id.
    strict : bool
        Raise on malformed data instead of Rerun's default warn-and-drop (tests use it).
    fps : float, optional
        If given, frames are also placed on a ``time`` timeline (seconds).
    image_plane_distance : float
        Depth (metres) at which the 3D view draws each camera's image plane.

    Use as a context manager, or call :meth:`close` to finish the file.  The instance is
    also a callable matching ``ParticleFilter.run(..., log=)``: see :meth:`__call__`.

    Examples
    --------
    >>> with RerunLogger("run.rrd", cameras=rig) as log:            # doctest: +SKIP
    ...     for k in range(T):
    ...         log.log_frame(k, truth=truth[k], estimate=est[k], particles=p[k], weights=w[k])
    ...         log.log_scalars(k, ess=ess[k], mpjpe_mm=err[k])
    """

    def __init__(
        self,
        path: str | os.PathLike,
        cameras: Sequence[Any] | None = None,
        skeleton_edges: Iterable[tuple[int, int]] | None = None,
        max_particles: int = 100,
        application_id: str = "kinetrack",
        strict: bool = False,
        fps: float | None = None,
        image_plane_distance: float = 0.3,
    ) -> None:
        self._closed = True
        self.path = Path(path)
        self.cameras = list(cameras) if cameras is not None else []
        edges = SKELETON_EDGES if skeleton_edges is None else tuple(skeleton_edges)
        self.skeleton_edges = np.asarray(edges, dtype=np.intp).reshape(-1, 2)
        if self.skeleton_edges.size and not (
            (self.skeleton_edges >= 0) & (self.skeleton_edges < N_JOINTS)
        ).all():
            raise ValueError(f"skeleton_edges must join joints 0..{N_JOINTS - 1}")
        if int(max_particles) != max_particles or max_particles < 0:
            raise ValueError(f"max_particles must be a non-negative integer, got {max_particles!r}")
        self.max_particles = int(max_particles)
        self.application_id = application_id
        self.strict = bool(strict)
        if fps is not None and not fps > 0:
            raise ValueError(f"fps must be positive, got {fps!r}")
        self.fps = fps
        self.image_plane_distance = float(image_plane_distance)
        self._cams = [_camera_arrays(c, i) for i, c in enumerate(self.cameras)]
        self._keypoints: tuple[np.ndarray, np.ndarray] | None = None
        check_writable(self.path)

        # the recording streams into a temporary file beside the target, renamed onto it
        # when the logger closes normally: an interrupted run leaves any earlier file whole
        import secrets

        self._partial = self.path.with_name(f".{self.path.name}.{secrets.token_hex(4)}.tmp")
        self._rec = rr.RecordingStream(application_id)
        self._rec.save(str(self._partial), default_blueprint=self.blueprint())
        self._closed = False
        with self._strictness():
            self._log_static()

    def _log_static(self) -> None:
        """World axes, cameras, and the colours and sizes that never change (logged once,
        so that each frame carries only positions)."""
        self._log("world", rr.ViewCoordinates.RIGHT_HAND_Y_UP, static=True)
        for path, colour in (("world/truth", TRUTH_COLOUR), ("world/estimate", ESTIMATE_COLOUR)):
            self._log(path,
                      rr.Points3D.from_fields(colors=colour, radii=JOINT_RADIUS_M),
                      rr.LineStrips3D.from_fields(colors=colour, radii=BONE_RADIUS_M),
                      static=True)
        self._log("world/particles", rr.Points3D.from_fields(radii=PARTICLE_RADIUS_M),
                  static=True)
        for i, (K, R, t, size) in enumerate(self._cams):
            cam = self.camera_path(i)
            self._log(
                cam,
                rr.Transform3D(translation=-R.T @ t, mat3x3=R.T),
                rr.Pinhole(image_from_camera=K, resolution=size,
                           camera_xyz=rr.ViewCoordinates.RDF,
                           image_plane_distance=self.image_plane_distance),
                static=True,
            )
            self._log(f"{cam}/keypoints",
                      rr.Points2D.from_fields(colors=KEYPOINT_COLOUR, radii=KEYPOINT_RADIUS_PX),
                      static=True)
            self._log(f"{cam}/estimate",
                      rr.Points2D.from_fields(colors=ESTIMATE_COLOUR, radii=KEYPOINT_RADIUS_PX),
                      rr.LineStrips2D.from_fields(colors=ESTIMATE_COLOUR, radii=BONE_RADIUS_PX),
                      static=True)

    @contextlib.contextmanager
    def _strictness(self):
        """Rerun validates archetypes when they are built, under its global strict flag:
        raise it while this logger builds them (when ``strict``), then restore it."""
        if not self.strict:
            yield
            return
        before = rr.strict_mode()
        rr.set_strict_mode(True)
        try:
            yield
        finally:
            rr.set_strict_mode(before)

    # -- layout -----------------------------------------------------------------------
    @staticmethod
    def camera_path(i: int) -> str:
        """Entity path of camera ``i``."""
        return f"world/cameras/cam{i}"

    def blueprint(self) -> rrb.Blueprint:
        """The default layout: 3D world, one 2D view per camera, metrics over time."""
        views_2d = [
            rrb.Spatial2DView(origin=self.camera_path(i),
                              name=str(getattr(cam, "name", None) or f"cam{i}"))
            for i, cam in enumerate(self.cameras)
        ]
        world = rrb.Spatial3DView(origin="world", name="world")
        metrics = rrb.TimeSeriesView(origin="metrics", name="metrics")
        if views_2d:
            top = rrb.Horizontal(world, rrb.Grid(*views_2d), column_shares=[3, 2])
        else:
            top = world
        # "following" opens the recording at its last frame (also what a headless
        # screenshot shows); press play or drag the time cursor to replay it.
        return rrb.Blueprint(rrb.Vertical(top, metrics, row_shares=[3, 1]),
                             rrb.TimePanel(timeline="frame", play_state="following",
                                           state="collapsed"),
                             collapse_panels=True)

    # -- logging ----------------------------------------------------------------------
    def _log(self, path: str, *archetypes: Any, static: bool = False) -> None:
        if self._closed:
            raise ValueError(f"{self.path}: the recording is closed")
        self._rec.log(path, *archetypes, static=static, strict=self.strict)

    def _set_frame(self, frame: int) -> None:
        if int(frame) != frame or frame < 0:
            raise ValueError(f"frame must be a non-negative integer, got {frame!r}")
        self._rec.set_time("frame", sequence=int(frame))
        if self.fps is not None:
            self._rec.set_time("time", duration=float(frame) / self.fps)

    def _bones(self, joints: np.ndarray) -> np.ndarray:
        """Bone segments ``(B, 2, D)`` of joints ``(J, D)``."""
        return joints[self.skeleton_edges]

    def _skeleton3d(self, path: str, joints: np.ndarray) -> None:
        self._log(path, rr.Points3D.from_fields(positions=joints),
                  rr.LineStrips3D.from_fields(strips=self._bones(joints)))

    def log_frame(
        self,
        frame: int,
        truth: np.ndarray | None = None,
        estimate: np.ndarray | None = None,
        particles: np.ndarray | None = None,
        weights: np.ndarray | None = None,
        keypoints: np.ndarray | None = None,
        visible: np.ndarray | None = None,
        projected: np.ndarray | None = None,
    ) -> None:
        """Log one frame's skeletons, particle cloud and 2D keypoints.

        Parameters
        ----------
        frame : int
            Frame index on the ``frame`` timeline.
        truth, estimate : (15, 3) arrays, optional
            Joint positions, metres.
        particles : (N, 15, 3) array, optional
            Particle joints, metres; the ``max_particles`` heaviest are logged.
        weights : (N,) array, optional
            Particle weights (any non-negative scale; normalised here).  Without them
            the first ``max_particles`` particles are logged in one colour.
        keypoints : (C, 15, 2) array, optional
            Observed detections, pixels, one row per camera (needs ``cameras``).
        visible : (C, 15) bool array, optional
            Which detections exist; default: those with finite pixels.
        projected : (C, 15, 2) array, optional
            The estimate projected into each camera, pixels (NaN joints are skipped).

        Raises
        ------
        ValueError
            For a wrong shape, negative or non-finite weights, or keypoints whose camera
            count differs from ``cameras``.
        """
        self._set_frame(frame)
        with self._strictness():
            self._log_frame(truth, estimate, particles, weights, keypoints, visible, projected)

    def _log_frame(self, truth, estimate, particles, weights, keypoints, visible, projected):
        if truth is not None:
            self._skeleton3d("world/truth", _array(truth, (N_JOINTS, 3), "truth"))
        if estimate is not None:
            self._skeleton3d("world/estimate", _array(estimate, (N_JOINTS, 3), "estimate"))
        if particles is not None and self.max_particles > 0:
            self._log_particles(particles, weights)
        if keypoints is not None:
            uv = self._image_points(keypoints, "keypoints")
            vis = np.isfinite(uv).all(axis=-1)
            if visible is not None:
                vis &= _array(visible, uv.shape[:2], "visible", dtype=bool)
            for i in range(uv.shape[0]):
                self._log(f"{self.camera_path(i)}/keypoints",
                          rr.Points2D.from_fields(positions=uv[i][vis[i]]))
        if projected is not None:
            proj = self._image_points(projected, "projected")
            for i in range(proj.shape[0]):
                ok = np.isfinite(proj[i]).all(axis=-1)
                bones = self._bones(proj[i])[ok[self.skeleton_edges].all(axis=1)]
                self._log(f"{self.camera_path(i)}/estimate",
                          rr.Points2D.from_fields(positions=proj[i][ok]),
                          rr.LineStrips2D.from_fields(strips=bones))

    def _image_points(self, uv: np.ndarray, what: str) -> np.ndarray:
        n = len(self._cams)
        if n == 0:
            raise ValueError(f"{what}: give the cameras to RerunLogger to log 2D points")
        return _array(uv, (n, N_JOINTS, 2), what)

    def _log_particles(self, particles: np.ndarray, weights: np.ndarray | None) -> None:
        p = _array(particles, (None, N_JOINTS, 3), "particles")
        n = p.shape[0]
        if weights is not None:
            w = _array(weights, (n,), "weights")
            if not np.isfinite(w).all() or (w < 0).any():
                raise ValueError("weights must be finite and non-negative")
        else:
            w = None
        idx = top_particles(w, n, self.max_particles)
        shown = p[idx].reshape(-1, 3)
        if w is not None and w[idx].max(initial=0.0) > 0:
            level = w[idx] / w[idx].max()
        else:
            level = np.ones(len(idx))
        colours = np.repeat(_pack_rgba(viridis(level)), N_JOINTS)
        self._log("world/particles", rr.Points3D.from_fields(positions=shown, colors=colours))

    def log_scalars(self, frame: int, **values: float | None) -> None:
        """Log time series under ``metrics/<name>``, e.g. ``ess=``, ``mpjpe_mm=``,
        ``log_evidence=``.  ``None`` and non-finite values (a degenerate frame's
        log-evidence, say) are skipped."""
        self._set_frame(frame)
        with self._strictness():
            for name, value in values.items():
                if value is None:
                    continue
                v = float(value)
                if np.isfinite(v):
                    self._log(f"metrics/{name}", rr.Scalars(v))

    def set_keypoints(self, uv: np.ndarray, visible: np.ndarray | None = None) -> None:
        """Store a whole sequence's detections ``uv (C, T, 15, 2)``, ``visible (C, T, 15)``
        so that :meth:`__call__` logs frame ``k``'s keypoints with it."""
        n = len(self._cams)
        if n == 0:
            raise ValueError("uv: give the cameras to RerunLogger to log 2D points")
        uv = _array(uv, (n, None, N_JOINTS, 2), "uv")
        vis = (np.isfinite(uv).all(axis=-1) if visible is None
               else _array(visible, uv.shape[:3], "visible", dtype=bool))
        self._keypoints = (uv, vis)

    def __call__(
        self,
        frame: int,
        *,
        estimate: np.ndarray | None = None,
        particles: np.ndarray | None = None,
        weights: np.ndarray | None = None,
        ess: float | None = None,
        log_evidence: float | None = None,
        truth: np.ndarray | None = None,
        **scalars: float | None,
    ) -> None:
        """Per-frame callback for ``ParticleFilter.run(..., log=logger)``.

        Logs :meth:`log_frame` (with the keypoints given to :meth:`set_keypoints`, and the
        estimate projected through cameras that have a ``project`` method) and
        :meth:`log_scalars` with ``ess``, ``log_evidence`` and, when ``truth`` is given,
        the frame's ``mpjpe_mm``.
        """
        keypoints = visible = projected = None
        if self._keypoints is not None:
            keypoints, visible = (a[:, frame] for a in self._keypoints)
        if estimate is not None and self._cams and all(hasattr(c, "project") for c in self.cameras):
            est = _array(estimate, (N_JOINTS, 3), "estimate")
            projected = np.stack([np.asarray(c.project(est), dtype=float) for c in self.cameras])
        self.log_frame(frame, truth=truth, estimate=estimate, particles=particles,
                       weights=weights, keypoints=keypoints, visible=visible,
                       projected=projected)
        if truth is not None and estimate is not None:
            scalars.setdefault("mpjpe_mm", metrics.mpjpe(np.asarray(estimate)[None],
                                                         np.asarray(truth)[None]))
        self.log_scalars(frame, ess=ess, log_evidence=log_evidence, **scalars)

    # -- lifetime ---------------------------------------------------------------------
    def close(self, keep: bool = True) -> None:
        """Flush and disconnect, then move the finished recording onto the path (``keep``)
        or drop it (``keep=False``: an interrupted run leaves the path as it was).
        Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._rec.flush()
        self._rec.disconnect()
        import os

        if keep:
            try:
                os.replace(self._partial, self.path)
            except OSError as exc:
                raise OSError(exc.errno, f"{self.path}: {exc.strerror}") from exc
        else:
            self._partial.unlink(missing_ok=True)

    def __enter__(self) -> "RerunLogger":
        return self

    def __exit__(self, exc_type, *exc: object) -> None:
        self.close(keep=exc_type is None)

    def __del__(self) -> None:  # a forgotten close() still completes the file
        try:
            self.close()
        except Exception:
            pass
