"""Rerun recordings (``.rrd``) of a tracking run, for offline inspection.

A recording holds, on the ``frame`` timeline (sequence numbers, one per tracked frame):

``world``                         world frame: metres, Y up (``RIGHT_HAND_Y_UP``), static
``world/truth``                   true skeleton: joints (``Points3D``) and bones (``LineStrips3D``)
``world/truth/tag``               a "truth" label floating above it
``world/estimate``                estimated skeleton, same layout, and ``world/estimate/tag``
``world/particles``               joints of the ``max_particles`` heaviest particles, sized and
                                  coloured by normalised weight (see below)
``world/particles/skeletons``     the :data:`PARTICLE_SKELETONS` heaviest of them as faint
                                  skeletons (thin, dim bones)
``world/cameras/cam{i}``          static camera pose (``Transform3D``) and intrinsics
                                  (``Pinhole``, drawn as a frustum); its children live in that
                                  camera's image, pixels:
``world/cameras/cam{i}/keypoints``  observed (visible) 2D detections
``world/cameras/cam{i}/estimate``   the estimate projected into the image: joints and bones
``world/cameras/cam{i}/truth``      the true skeleton projected, when a truth is given
                                    (without one there is no truth entity at all)
``world/cameras/cam{i}/image_border``  static: the image's outline
``world/cameras/cam{i}/legend``     static: the names of the colours drawn in the image,
                                    in those colours, along the top of its view
``metrics/<name>``                time series (``Scalars``), one entity each: ``ess``
                                  (particles), ``log_evidence`` (nats), ``mpjpe_mm`` (when a
                                  truth is given), and any other scalar the caller logs
``flags/reseeded``, ``flags/degenerate``   a marker at 1 on each flagged frame (when the
                                  caller passes the flags: :meth:`RerunLogger.log_flags`)

Colours: estimate orange (:data:`ESTIMATE_COLOUR`), truth green (:data:`TRUTH_COLOUR`),
detections blue (:data:`KEYPOINT_COLOUR`), the same in the 3D and the camera views.

**Blueprint.**  When the logger closes it sends the layout of :mod:`tracker.viz.rerun_layout`
(one blueprint in the file): the 3D scene, its eye aimed at the space the skeleton occupied,
beside one 2D view per camera showing the region of the image the person occupied, above one
time-series view per quantity, each titled with its unit (the ESS axis spans the particle
count), and one view of the frame flags if a frame was flagged.  The layout is built at the
end because only then is it known which series exist and where the person was.

**Particles.**  Only the ``max_particles`` heaviest are logged each frame (the count is the
``--log-particles`` option; 0 logs none).  Each particle's 15 joints share its normalised
weight ``level = w / w_max`` (over the particles shown): its colour is viridis at
``PARTICLE_COLOUR_FLOOR + (1 - PARTICLE_COLOUR_FLOOR) * level`` (blue = light, yellow =
heaviest; the floor keeps light particles visible on the dark background) and its radius
``PARTICLE_RADIUS_M * sqrt(level)``, at least ``PARTICLE_MIN_RADIUS_M``, so that the drawn area
follows the weight.  Rerun draws points opaque (an alpha channel only darkens them), so size,
not transparency, separates heavy from light.

**Cameras.**  Any object with ``K (3, 3)``, ``R (3, 3)``, ``t (3,)`` and ``size (w, h)``
(pixels) works, e.g. :class:`observations.camera.Camera`.  ``R, t`` map world to camera
coordinates in the OpenCV convention, ``x_cam = R x_world + t``, with the camera looking
down +Z, X right and Y down in the image; so the camera entity's pose is the inverse
(``world_from_camera``: rotation ``R^T``, translation ``-R^T t``, the camera centre) and
the pinhole's ``camera_xyz`` is ``RDF`` (right, down, forward).  Skeletons are projected
through the camera's own ``project`` method when it has one (lens distortion included),
else through ``K [R | t]``; joints behind a camera are left out.

**Reading a recording back** (the tests do this): ``rerun.chunk.RrdReader(path).stream()``
yields chunks; ``chunk.entity_path`` is ``"/world/truth"`` etc. and
``chunk.to_record_batch()`` has a ``frame`` column and e.g. ``Points3D:positions``
(float32).  One entity can span several chunks.  ``RrdReader(path).blueprints()`` is the
layout's store; its ``/view/<id>`` entities carry ``ViewBlueprint:display_name``,
``:class_identifier`` and ``:space_origin``.  The file is complete only after
:meth:`RerunLogger.close` (or the end of a ``with`` block).

Written against rerun-sdk 0.41.0 (``pyproject.toml`` pins it; the API moves between
releases).  ``rerun FILE.rrd`` opens the viewer at the last frame.  Without a display,
``rerun FILE.rrd --headless --window-size 1000x700 --screenshot-to OUT.png`` renders the
layout (needs a Vulkan driver, e.g. Debian's ``mesa-vulkan-drivers``; with Mesa 22.3's
software rasteriser the default 1920x1080 window fails, a smaller one works).  The headless
viewer can take its picture before it has loaded a recording of a megabyte or more (views
empty, a loading indicator in their corner); run it again.
"""
from __future__ import annotations

import contextlib
import datetime
import os
import secrets
from pathlib import Path
from typing import Any, Iterable, Iterator, Sequence

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from tracker import metrics
from tracker.body import N_JOINTS, PARENTS
from tracker.paths import check_writable
from tracker.viz import rerun_layout as layout

#: Bones as (parent, child) joint pairs, from the body model's parent table.
SKELETON_EDGES: tuple[tuple[int, int], ...] = tuple(
    (p, j) for j, p in enumerate(PARENTS) if p >= 0
)

TRUTH_COLOUR = (60, 200, 80)
ESTIMATE_COLOUR = (255, 140, 20)
KEYPOINT_COLOUR = (40, 160, 255)
#: Skeleton joints and bones in the 3D view, metres (the truth's a little thinner, so that
#: the estimate drawn over it stays visible where they coincide).
JOINT_RADIUS_M = 0.02
BONE_RADIUS_M = 0.008
TRUTH_JOINT_RADIUS_M = 0.016
TRUTH_BONE_RADIUS_M = 0.006
#: Radius of the heaviest particle's joints, metres; lighter ones shrink as sqrt(weight).
PARTICLE_RADIUS_M = 0.014
#: The heaviest particles also drawn as faint skeletons, their bones' radius (metres) and
#: colour.
PARTICLE_SKELETONS = 5
PARTICLE_BONE_RADIUS_M = 0.002
PARTICLE_BONE_COLOUR = (110, 120, 170)
#: The smallest particle joint drawn, metres.
PARTICLE_MIN_RADIUS_M = 0.004
#: Where on viridis the lightest particle sits (0 = its dark end, invisible on black).
PARTICLE_COLOUR_FLOOR = 0.25
#: Height of the "estimate" and "truth" tags above the skeleton's highest joint, metres.
TAG_HEIGHTS_M = {"estimate": 0.18, "truth": 0.32}
KEYPOINT_RADIUS_PX = 4.0
TRUTH_RADIUS_PX = 3.0
BONE_RADIUS_PX = 1.5
#: Outline of each camera's image in its view.
BORDER_COLOUR = (90, 90, 90)
SKELETON_COLOURS = {"truth": TRUTH_COLOUR, "estimate": ESTIMATE_COLOUR}
#: 2D drawing order: the truth below the estimate below the detections.
DRAW_ORDER = {"border": 0.0, "truth": 10.0, "estimate": 20.0, "keypoints": 30.0,
              "legend": 40.0}
#: Batching of the file sink: chunks close at this period (or 2 MiB), so that a recording
#: is a few large chunks rather than hundreds, and the viewer loads it at once.
FLUSH_TICK = datetime.timedelta(seconds=5)


def _array(value: Any, shape: tuple[int | None, ...], what: str, dtype: Any = float) -> np.ndarray:
    """``value`` as an array of the given shape (``None`` = any length), else ValueError."""
    a = np.asarray(value, dtype=dtype)
    if a.ndim != len(shape) or any(s is not None and s != n for s, n in zip(shape, a.shape)):
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{what} must have shape {want}, got {a.shape}")
    return a


def _camera_arrays(cam: Any, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[int, int]]:
    """``K, R, t, (width, height)`` of a camera-like object, checked."""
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


def particle_style(weights: np.ndarray | None, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Colour and radius of each of ``n`` particles shown, from their weights.

    Parameters
    ----------
    weights : (n,) array, optional
        Their weights, any non-negative scale; ``None`` or all zero draws every particle
        as the heaviest.
    n : int
        How many particles are shown.

    Returns
    -------
    rgb : (n, 3) uint8 array
        Viridis at ``PARTICLE_COLOUR_FLOOR + (1 - PARTICLE_COLOUR_FLOOR) * w / w_max``.
    radii : (n,) array
        ``PARTICLE_RADIUS_M * sqrt(w / w_max)``, at least ``PARTICLE_MIN_RADIUS_M``, metres.
    """
    if weights is not None and n and float(np.max(weights)) > 0:
        level = np.asarray(weights, dtype=float) / float(np.max(weights))
    else:
        level = np.ones(n)
    rgb = viridis(PARTICLE_COLOUR_FLOOR + (1.0 - PARTICLE_COLOUR_FLOOR) * level)
    radii = np.maximum(PARTICLE_RADIUS_M * np.sqrt(level), PARTICLE_MIN_RADIUS_M)
    return rgb, radii


#: Colour of a detection of confidence 0, on the way to the full detection colour at 1.
LOW_CONFIDENCE_COLOUR = (40, 40, 90)


def confidence_colours(confidence: np.ndarray) -> np.ndarray:
    """Packed RGBA colours ``(..., )`` of detections with ``confidence`` in ``[0, 1]``: a
    straight blend from :data:`LOW_CONFIDENCE_COLOUR` (0) to the detections' colour (1);
    non-finite confidences count as 0."""
    c = np.clip(np.nan_to_num(np.asarray(confidence, float), nan=0.0), 0.0, 1.0)[..., None]
    rgb = (1.0 - c) * np.asarray(LOW_CONFIDENCE_COLOUR, float) + c * np.asarray(KEYPOINT_COLOUR, float)
    return _pack_rgba(np.round(rgb).astype(np.uint8))


def _boxes(uv: np.ndarray) -> np.ndarray:
    """Each camera's box ``(C, 2, 2)`` (lo, hi) of its finite points ``uv (C, J, 2)``;
    NaN for a camera without one."""
    out = np.full((uv.shape[0], 2, 2), np.nan)
    for i, pts in enumerate(uv):
        pts = pts[np.isfinite(pts).all(axis=1)]
        if len(pts):
            out[i] = pts.min(axis=0), pts.max(axis=0)
    return out


def project_points(cam: Any, K: np.ndarray, R: np.ndarray, t: np.ndarray,
                   joints: np.ndarray) -> np.ndarray:
    """World points ``(J, 3)`` -> pixels ``(J, 2)``, NaN for those behind the camera.

    Parameters
    ----------
    cam : camera-like
        Its ``project`` method is used when it has one (lens distortion included).
    K, R, t : arrays
        Its intrinsics and world -> camera pose (OpenCV), for the pinhole projection
        ``K [R | t]`` otherwise, and for the depth test.
    joints : (J, 3) array
        Metres.

    Returns
    -------
    (J, 2) array
    """
    xc = joints @ R.T + t
    if callable(getattr(cam, "project", None)):
        uv = np.array(cam.project(joints), dtype=float).reshape(len(joints), 2)
    else:
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = (xc[:, :2] / xc[:, 2:]) @ K[:2, :2].T + K[:2, 2]
    uv[~(xc[:, 2] > 0)] = np.nan
    return uv


class RerunLogger:
    """Write a tracking run to a Rerun ``.rrd`` file.

    Parameters
    ----------
    path : str or Path
        Output file; its directory must exist and be writable.
    cameras : sequence of camera-like, optional
        Objects with ``K (3, 3)``, ``R (3, 3)``, ``t (3,)`` (world -> camera, OpenCV) and
        ``size (width, height)``, optionally ``name`` and ``project``.  Logged once,
        statically; needed to log anything in the camera views.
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

    Use as a context manager, or call :meth:`close` to finish the file (and send the
    layout, :meth:`blueprint`).  The instance is also a callable matching
    ``ParticleFilter.run(..., log=)``: see :meth:`__call__`.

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
        # what the layout needs, gathered while logging (see blueprint())
        self._series: dict[str, list[float]] = {}      # name -> [min, max] logged
        self._flags: dict[str, bool] = {}              # name -> ever raised
        self._n_particles: int | None = None
        self._frame_span: tuple[int, int] | None = None  # first and last frame logged
        self._bounds: dict[str, list[np.ndarray]] = {"estimate": [], "truth": []}
        self._drawn_2d: set[str] = set()                  # what the camera views show
        self._styled: set[str] = set()
        # per frame, each camera's box (lo, hi) of the skeletons drawn / the detections
        self._image_boxes: dict[str, list[np.ndarray]] = {"skeletons": [], "keypoints": []}
        check_writable(self.path)

        # the recording streams into a temporary file beside the target, renamed onto it
        # when the logger closes normally: an interrupted run leaves any earlier file whole
        self._partial = self.path.with_name(f".{self.path.name}.{secrets.token_hex(4)}.tmp")
        self._rec = rr.RecordingStream(application_id,
                                       batcher_config=rr.ChunkBatcherConfig(flush_tick=FLUSH_TICK))
        self._rec.save(str(self._partial))
        self._closed = False
        with self._strictness():
            self._log_static()

    def _log_static(self) -> None:
        """World axes, cameras, and the colours and sizes that never change (logged once,
        so that each frame carries only positions)."""
        self._log("world", rr.ViewCoordinates.RIGHT_HAND_Y_UP, static=True)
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
            self._log(f"{cam}/image_border",
                      rr.Boxes2D(mins=[0.0, 0.0], sizes=[size], colors=BORDER_COLOUR,
                                 radii=-1.0, draw_order=DRAW_ORDER["border"]),
                      static=True)
            self._log(f"{cam}/keypoints",
                      rr.Points2D.from_fields(colors=KEYPOINT_COLOUR, radii=KEYPOINT_RADIUS_PX,
                                              draw_order=DRAW_ORDER["keypoints"]),
                      static=True)

    def _style(self, what: str) -> None:
        """The static colours and sizes of skeleton ``what`` (``"truth"``, ``"estimate"``)
        in the 3D and the camera views, logged when it first appears (so that a recording
        without a truth has no truth entities at all)."""
        if what in self._styled:
            return
        self._styled.add(what)
        colour = SKELETON_COLOURS[what]
        joint, bone = ((TRUTH_JOINT_RADIUS_M, TRUTH_BONE_RADIUS_M) if what == "truth"
                       else (JOINT_RADIUS_M, BONE_RADIUS_M))
        self._log(f"world/{what}",
                  rr.Points3D.from_fields(colors=colour, radii=joint),
                  rr.LineStrips3D.from_fields(colors=colour, radii=bone),
                  static=True)
        self._log(f"world/{what}/tag",
                  rr.Points3D.from_fields(colors=colour, radii=0.25 * joint, labels=what,
                                          show_labels=True),
                  static=True)
        radius = TRUTH_RADIUS_PX if what == "truth" else KEYPOINT_RADIUS_PX
        for i in range(len(self._cams)):
            self._log(f"{self.camera_path(i)}/{what}",
                      rr.Points2D.from_fields(colors=colour, radii=radius,
                                              draw_order=DRAW_ORDER[what]),
                      rr.LineStrips2D.from_fields(colors=colour, radii=BONE_RADIUS_PX,
                                                  draw_order=DRAW_ORDER[what]),
                      static=True)

    def _log_legends(self) -> None:
        """Each camera view's legend: the names of the colours drawn in it, in those
        colours, along the top of the region the view shows."""
        entries = [(name, colour) for what, name, colour in (
            ("estimate", "estimate", ESTIMATE_COLOUR), ("truth", "truth", TRUTH_COLOUR),
            ("keypoints", "detections", KEYPOINT_COLOUR)) if what in self._drawn_2d]
        if not entries:
            return
        for i in range(len(self._cams)):
            x_range, y_range = self.image_region(i)
            self._log(f"{self.camera_path(i)}/legend",
                      rr.Points2D(layout.legend_positions(x_range, y_range, len(entries)),
                                  colors=[c for _, c in entries], radii=-1.0,
                                  labels=[n for n, _ in entries], show_labels=True,
                                  draw_order=DRAW_ORDER["legend"]),
                      static=True)

    @contextlib.contextmanager
    def _strictness(self) -> Iterator[None]:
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

    def camera_name(self, i: int) -> str:
        """Display name of camera ``i``: its ``name`` attribute, else ``cam{i}``."""
        return str(getattr(self.cameras[i], "name", None) or f"cam{i}")

    def framing(self) -> layout.Framing | None:
        """Where the 3D view's eye starts: aimed at the space the estimate (else the truth)
        occupied over the frames logged so far (the 5th to 95th percentiles of each frame's
        bounds, so that a few wild frames do not widen it), from between the first two
        cameras (:func:`tracker.viz.rerun_layout.frame_scene`); ``None`` before any skeleton.
        """
        boxes = self._bounds["estimate"] or self._bounds["truth"]
        if not boxes:
            return None
        b = np.stack(boxes)                                  # (T, 2, 3): per-frame lo, hi
        lo, hi = np.percentile(b[:, 0], 5, axis=0), np.percentile(b[:, 1], 95, axis=0)
        centres = [-R.T @ t for _, R, t, _ in self._cams]
        return layout.frame_scene(lo, hi, centres)

    def image_region(self, i: int) -> tuple[list[float], list[float]]:
        """The region of camera ``i``'s image its view shows, ``(x_range, y_range)`` pixels:
        the space the projected skeletons (else the detections) occupied over the frames
        logged so far (5th to 95th percentiles of each frame's box), padded, with a row on
        top for the legend (:func:`tracker.viz.rerun_layout.frame_image`); the whole image
        before anything was drawn."""
        size = self._cams[i][3]
        for key in ("skeletons", "keypoints"):
            boxes = [b[i] for b in self._image_boxes[key] if np.isfinite(b[i]).all()]
            if boxes:
                b = np.stack(boxes)
                return layout.frame_image(np.percentile(b[:, 0], 5, axis=0),
                                          np.percentile(b[:, 1], 95, axis=0), size)
        return layout.frame_image(None, None, size)

    def blueprint(self) -> rrb.Blueprint:
        """The layout of what has been logged so far (sent into the file on :meth:`close`).

        A 3D view of ``world`` framed on the person (:meth:`framing`), one 2D view per
        camera titled with its name, and one time-series view per scalar logged (plus one
        for the frame flags when a frame was flagged), each titled with its unit; see
        :func:`tracker.viz.rerun_layout.build_blueprint`.
        """
        cams = [(self.camera_name(i), self.camera_path(i), self.image_region(i))
                for i in range(len(self._cams))]
        return layout.build_blueprint(
            cams, list(self._series), [f for f, raised in self._flags.items() if raised],
            n_particles=self._n_particles, framing=self.framing(),
            ranges={k: (v[0], v[1]) for k, v in self._series.items()},
            frames=self._frame_span,
        )

    # -- logging ----------------------------------------------------------------------
    def _log(self, path: str, *archetypes: Any, static: bool = False) -> None:
        if self._closed:
            raise ValueError(f"{self.path}: the recording is closed")
        self._rec.log(path, *archetypes, static=static, strict=self.strict)

    def _set_frame(self, frame: int) -> None:
        if int(frame) != frame or frame < 0:
            raise ValueError(f"frame must be a non-negative integer, got {frame!r}")
        self._rec.set_time("frame", sequence=int(frame))
        lo, hi = self._frame_span or (int(frame), int(frame))
        self._frame_span = (min(lo, int(frame)), max(hi, int(frame)))
        if self.fps is not None:
            self._rec.set_time("time", duration=float(frame) / self.fps)

    def _bones(self, joints: np.ndarray) -> np.ndarray:
        """Bone segments ``(B, 2, D)`` of joints ``(J, D)``."""
        return joints[self.skeleton_edges]

    def _skeleton3d(self, what: str, joints: np.ndarray) -> None:
        """A skeleton in the 3D view, its tag above it; its bounds kept for the framing."""
        self._style(what)
        self._log(f"world/{what}", rr.Points3D.from_fields(positions=joints),
                  rr.LineStrips3D.from_fields(strips=self._bones(joints)))
        ok = np.isfinite(joints).all(axis=1)
        tag = np.zeros((0, 3))
        if ok.any():
            j = joints[ok]
            tag = j.mean(axis=0)[None]
            tag[0, 1] = j[:, 1].max() + TAG_HEIGHTS_M[what]
            self._bounds[what].append(np.stack([j.min(axis=0), j.max(axis=0)]))
        self._log(f"world/{what}/tag", rr.Points3D.from_fields(positions=tag))

    def _skeleton2d(self, what: str, uv: np.ndarray) -> None:
        """Projected skeletons ``uv (C, 15, 2)`` in each camera view (NaN joints, and bones
        touching one, are left out)."""
        self._style(what)
        for i in range(uv.shape[0]):
            ok = np.isfinite(uv[i]).all(axis=-1)
            bones = self._bones(uv[i])[ok[self.skeleton_edges].all(axis=1)]
            self._log(f"{self.camera_path(i)}/{what}",
                      rr.Points2D.from_fields(positions=uv[i][ok]),
                      rr.LineStrips2D.from_fields(strips=bones))

    def _project(self, joints: np.ndarray) -> np.ndarray:
        """``joints (15, 3)`` projected into every camera, ``(C, 15, 2)``."""
        return np.stack([project_points(cam, K, R, t, joints)
                         for cam, (K, R, t, _) in zip(self.cameras, self._cams)])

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
        truth_projected: np.ndarray | None = None,
        confidence: np.ndarray | None = None,
    ) -> None:
        """Log one frame's skeletons, particle cloud and 2D keypoints.

        Parameters
        ----------
        frame : int
            Frame index on the ``frame`` timeline.
        truth, estimate : (15, 3) arrays, optional
            Joint positions, metres.  With cameras, each is also drawn projected into every
            camera view (:func:`project_points`) unless its projection is given.
        particles : (N, 15, 3) array, optional
            Particle joints, metres; the ``max_particles`` heaviest are logged.
        weights : (N,) array, optional
            Particle weights (any non-negative scale; normalised here).  Without them
            the first ``max_particles`` particles are logged alike.
        keypoints : (C, 15, 2) array, optional
            Observed detections, pixels, one row per camera (needs ``cameras``).
        visible : (C, 15) bool array, optional
            Which detections exist; default: those with finite pixels.
        projected : (C, 15, 2) array, optional
            The estimate projected into each camera, pixels (NaN joints are skipped).
        truth_projected : (C, 15, 2) array, optional
            The truth projected into each camera, pixels (NaN joints are skipped).
        confidence : (C, 15) array, optional
            The detections' confidences in ``[0, 1]``: each keypoint's colour runs from
            dark (0) to the full detection colour (1) (:func:`confidence_colours`).

        Raises
        ------
        ValueError
            For a wrong shape, negative or non-finite weights, or 2D points whose camera
            count differs from ``cameras``.
        """
        self._set_frame(frame)
        with self._strictness():
            self._log_frame(truth, estimate, particles, weights, keypoints, visible, projected,
                            truth_projected, confidence)

    def _log_frame(self, truth: np.ndarray | None, estimate: np.ndarray | None,
                   particles: np.ndarray | None, weights: np.ndarray | None,
                   keypoints: np.ndarray | None, visible: np.ndarray | None,
                   projected: np.ndarray | None, truth_projected: np.ndarray | None,
                   confidence: np.ndarray | None = None) -> None:
        images = {}
        for what, joints, given, name in (("truth", truth, truth_projected, "truth_projected"),
                                          ("estimate", estimate, projected, "projected")):
            if joints is not None:
                joints = _array(joints, (N_JOINTS, 3), what)
                self._skeleton3d(what, joints)
            if given is not None:
                images[what] = self._image_points(given, name)
            elif joints is not None and self._cams:
                images[what] = self._project(joints)
        if particles is not None:
            particles = _array(particles, (None, N_JOINTS, 3), "particles")
            self._n_particles = max(self._n_particles or 0, particles.shape[0])
            if self.max_particles > 0:
                self._log_particles(particles, weights)
        if keypoints is not None:
            uv = self._image_points(keypoints, "keypoints")
            vis = np.isfinite(uv).all(axis=-1)
            if visible is not None:
                vis &= _array(visible, uv.shape[:2], "visible", dtype=bool)
            colours = (None if confidence is None
                       else confidence_colours(_array(confidence, uv.shape[:2], "confidence")))
            for i in range(uv.shape[0]):
                self._log(f"{self.camera_path(i)}/keypoints",
                          rr.Points2D.from_fields(positions=uv[i][vis[i]],
                                                  colors=None if colours is None else colours[i][vis[i]]))
            self._image_boxes["keypoints"].append(_boxes(np.where(vis[..., None], uv, np.nan)))
            self._drawn_2d.add("keypoints")
        for what, uv in images.items():
            self._skeleton2d(what, uv)
        if images:
            self._image_boxes["skeletons"].append(_boxes(np.concatenate(list(images.values()),
                                                                        axis=1)))
        self._drawn_2d.update(images)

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
        rgb, radii = particle_style(None if w is None else w[idx], len(idx))
        self._log("world/particles",
                  rr.Points3D.from_fields(positions=p[idx].reshape(-1, 3),
                                          colors=np.repeat(_pack_rgba(rgb), N_JOINTS),
                                          radii=np.repeat(radii, N_JOINTS)))
        heavy = p[idx[:PARTICLE_SKELETONS]]                 # idx is heaviest first
        bones = heavy[:, self.skeleton_edges].reshape(-1, 2, 3)
        self._log("world/particles/skeletons",
                  rr.LineStrips3D(bones, colors=PARTICLE_BONE_COLOUR, radii=PARTICLE_BONE_RADIUS_M))

    def log_scalars(self, frame: int, **values: float | None) -> None:
        """Log time series under ``metrics/<name>``, e.g. ``ess=``, ``mpjpe_mm=``,
        ``log_evidence=``; each gets its own view in the layout, titled with its unit
        (:func:`tracker.viz.rerun_layout.series_spec`).  ``None`` and non-finite values
        (a degenerate frame's log-evidence, say) are skipped."""
        self._set_frame(frame)
        with self._strictness():
            for name, value in values.items():
                if value is None:
                    continue
                v = float(value)
                if not np.isfinite(v):
                    continue
                if name not in self._series:
                    spec = layout.series_spec(name)
                    self._log(f"metrics/{name}",
                              rr.SeriesLines(colors=spec.colour, names=spec.label, widths=1.5),
                              static=True)
                    self._series[name] = [v, v]
                span = self._series[name]
                span[0], span[1] = min(span[0], v), max(span[1], v)
                self._log(f"metrics/{name}", rr.Scalars(v))

    def log_flags(self, frame: int, **flags: bool | None) -> None:
        """Mark the frame with flags, e.g. ``reseeded=True``, ``degenerate=False``: a
        marker at 1 under ``flags/<name>`` on each frame a flag is raised (``None`` and
        false flags log nothing).  The layout shows them in one view once one is raised."""
        self._set_frame(frame)
        with self._strictness():
            for name, raised in flags.items():
                if raised is None:
                    continue
                if name not in self._flags:
                    spec = layout.flag_spec(name)
                    self._log(f"flags/{name}",
                              rr.SeriesPoints(colors=spec.colour, markers=spec.marker,
                                              names=spec.title, marker_sizes=5.0),
                              static=True)
                    self._flags[name] = False
                if raised:
                    self._flags[name] = True
                    self._log(f"flags/{name}", rr.Scalars(1.0))

    def set_keypoints(self, uv: np.ndarray, visible: np.ndarray | None = None,
                      confidence: np.ndarray | None = None) -> None:
        """Store a whole sequence's detections ``uv (C, T, 15, 2)``, ``visible (C, T, 15)``
        and, optionally, the detector's ``confidence (C, T, 15)`` in ``[0, 1]``, so that
        :meth:`__call__` logs frame ``k``'s keypoints with it (coloured by confidence)."""
        n = len(self._cams)
        if n == 0:
            raise ValueError("uv: give the cameras to RerunLogger to log 2D points")
        uv = _array(uv, (n, None, N_JOINTS, 2), "uv")
        vis = (np.isfinite(uv).all(axis=-1) if visible is None
               else _array(visible, uv.shape[:3], "visible", dtype=bool))
        conf = (np.ones(uv.shape[:3]) if confidence is None
                else np.clip(np.nan_to_num(_array(confidence, uv.shape[:3], "confidence"), nan=0.0), 0.0, 1.0))
        self._keypoints = (uv, vis, conf)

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
        degenerate: bool | None = None,
        reseeded: bool | None = None,
        **scalars: float | None,
    ) -> None:
        """Per-frame callback for ``ParticleFilter.run(..., log=logger)``.

        Logs :meth:`log_frame` (with the keypoints given to :meth:`set_keypoints`, and the
        estimate and the truth projected into the cameras), :meth:`log_scalars` with
        ``ess`` (in particles; the layout's ESS axis spans the particle count, the length of
        ``particles``, even when ``max_particles`` is 0), ``log_evidence``, any other keyword and, when ``truth`` is given,
        the frame's ``mpjpe_mm``; and :meth:`log_flags` with ``degenerate`` and
        ``reseeded`` when they are given.
        """
        keypoints = visible = confidence = None
        if self._keypoints is not None:
            keypoints, visible, confidence = (a[:, frame] for a in self._keypoints)
        self.log_frame(frame, truth=truth, estimate=estimate, particles=particles,
                       weights=weights, keypoints=keypoints, visible=visible, confidence=confidence)
        if truth is not None and estimate is not None:
            scalars.setdefault("mpjpe_mm", metrics.mpjpe(np.asarray(estimate)[None],
                                                         np.asarray(truth)[None]))
        self.log_scalars(frame, ess=ess, log_evidence=log_evidence, **scalars)
        if degenerate is not None or reseeded is not None:
            self.log_flags(frame, degenerate=degenerate, reseeded=reseeded)

    # -- lifetime ---------------------------------------------------------------------
    def close(self, keep: bool = True) -> None:
        """Send the layout (:meth:`blueprint`), flush and disconnect, then move the
        finished recording onto the path (``keep``) or drop it (``keep=False``: an
        interrupted run leaves the path as it was).  Idempotent."""
        if self._closed:
            return
        try:
            if keep:
                with self._strictness():
                    self._log_legends()
                self._rec.send_blueprint(self.blueprint(), make_active=True, make_default=True)
        finally:  # the data is written out even if the layout could not be built
            self._closed = True
            self._rec.flush()
            self._rec.disconnect()
            if keep:
                try:
                    os.replace(self._partial, self.path)
                except OSError as exc:
                    raise OSError(exc.errno, f"{self.path}: {exc.strerror}") from exc
            else:
                self._partial.unlink(missing_ok=True)

    def __enter__(self) -> "RerunLogger":
        return self

    def __exit__(self, exc_type: type[BaseException] | None, *exc: object) -> None:
        self.close(keep=exc_type is None)

    def __del__(self) -> None:  # a forgotten close() still completes the file
        try:
            self.close()
        except Exception:
            pass
