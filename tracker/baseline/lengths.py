"""Bone lengths from triangulated joints: the bone gate, the reference lengths, and the
lengths measured as frames come.

A triangulation that is wrong (an outlier two views agree on, a left-right swap) breaks
the lengths of its bones.  :func:`bone_gate` drops a joint all of whose measured bones
are more than :data:`BONE_TOLERANCE` off their reference length, each bone's median over
its first :data:`BONE_WINDOW` measurements (:func:`reference_lengths`), and
:class:`CausalLengths` measures the lengths that way frame by frame.  Used by the
baseline (:mod:`tracker.baseline.triangulation`), the tracker's start
(:mod:`tracker.filter.initialise`) and a causal skeleton
(:mod:`tracker.causal_skeleton`).
"""
from __future__ import annotations

import numpy as np

from observations.camera import CameraRig
from observations.triangulation import triangulate
from tracker.baseline.smoothing import positive
from tracker.body import BONE_CHILDREN, BONE_PARENTS, JOINT_INDEX, N_JOINTS

__all__ = ["BONE_TOLERANCE", "BONE_WINDOW", "detection_threshold_px", "reference_lengths", "CausalLengths",
           "bone_gate"]

#: Relative bone-length tolerance of the gate (step 2 of :mod:`tracker.baseline.triangulation`).
BONE_TOLERANCE = 0.4
#: Measured lengths per bone whose median is the gate's reference length.
BONE_WINDOW = 30


def detection_threshold_px(sigma_px) -> np.ndarray:
    """Reprojection threshold of a triangulation's inliers: 4 detector sigmas per joint,
    at least 10 px."""
    return np.maximum(4.0 * np.asarray(sigma_px, float), 10.0)


def _sigma15(sigma_px) -> np.ndarray:
    s = np.asarray(sigma_px, dtype=float)
    if s.ndim > 1 or (s.ndim == 1 and s.shape != (N_JOINTS,)):
        raise ValueError(f"sigma_px: expected a number or {N_JOINTS} per-joint values, got shape {s.shape}")
    s = np.broadcast_to(s, (N_JOINTS,)).copy()
    if not (np.isfinite(s).all() and (s > 0).all()):
        raise ValueError(f"sigma_px: detector noise must be positive pixels, got {s}")
    return s


def _check_rig(rig) -> CameraRig:
    if not isinstance(rig, CameraRig):
        raise ValueError(f"rig: expected a CameraRig, got {type(rig).__name__}")
    if len(rig) < 2:
        raise ValueError(f"triangulation needs at least two cameras; the rig has {len(rig)}")
    return rig


def _bone_window(window) -> int:
    if isinstance(window, bool) or not isinstance(window, (int, np.integer)) or window < 1:
        raise ValueError(f"bone_window: expected a positive integer, got {window!r}")
    return int(window)


def reference_lengths(points: np.ndarray, window: int = BONE_WINDOW) -> np.ndarray:
    """Each bone's reference length, ``(14,)`` metres: the median of its first ``window``
    measured lengths in ``points (T, 15, 3)`` (frames where both of its joints are finite;
    NaN for a bone never measured).  Needs no future beyond those first measurements."""
    window = _bone_window(window)
    p = np.asarray(points, dtype=float)
    length = np.linalg.norm(p[:, BONE_CHILDREN] - p[:, BONE_PARENTS], axis=-1)   # (T, 14)
    measured = np.isfinite(length)
    ref = np.full(length.shape[1], np.nan)
    for b in range(length.shape[1]):
        seen = length[measured[:, b], b]
        if seen.size:
            ref[b] = np.median(seen[:window])
    return ref


class CausalLengths:
    """Bone lengths measured from the triangulations as frames come: the frames'
    triangulations so far through the bone gate (:func:`bone_gate`, whose reference is
    the median of each bone's first ``window`` measurements), the pelvis the hips'
    midpoint, then :func:`reference_lengths` (each bone's median over its first
    ``window`` gated lengths).  The lengths a causal skeleton starts with, until it is
    first fitted (:class:`tracker.causal_skeleton.CausalSkeleton`).  In the occluded
    scenario the gate takes the lengths' mean error from 17 to 21 mm to 12 to 17 (the
    held-out recordings, seeds 0 and 1, 150 frames).

    Parameters
    ----------
    rig : CameraRig
        Two cameras or more.
    sigma_px : float or (15,)
        Detector noise, pixels (the inlier threshold, :func:`detection_threshold_px`).
    window : int
        Measurements per bone (default :data:`BONE_WINDOW`); frames are triangulated
        until every bone has that many gated ones (:attr:`complete`).
    """

    def __init__(self, rig: CameraRig, sigma_px, window: int = BONE_WINDOW):
        self.rig = _check_rig(rig)
        self.threshold = detection_threshold_px(_sigma15(sigma_px))
        self.window = _bone_window(window)
        self._points: list[np.ndarray] = []
        self._lengths = np.full(len(BONE_CHILDREN), np.nan)
        self.complete = False
        """Every bone has its ``window`` gated measurements: later frames change nothing."""

    def add(self, uv, visible, confidence=None) -> None:
        """Triangulate one frame (``uv (C, 15, 2)``, ``visible (C, 15)``) into the
        measurements, unless :attr:`complete`."""
        if self.complete:
            return
        self._points.append(triangulate(self.rig, uv, visible, confidence, threshold_px=self.threshold,
                                        min_views=2).points)
        points, _ = _gated(np.stack(self._points), BONE_TOLERANCE, self.window)
        self._lengths = reference_lengths(points, self.window)
        seen = np.isfinite(np.linalg.norm(points[:, BONE_CHILDREN] - points[:, BONE_PARENTS], axis=-1)).sum(0)
        self.complete = bool((seen >= self.window).all())

    def lengths(self, fallback) -> np.ndarray:
        """The lengths so far, ``(14,)`` metres; ``fallback``'s for a bone not measured yet."""
        return np.where(np.isfinite(self._lengths), self._lengths, np.asarray(fallback, float))


def bone_gate(points: np.ndarray, tolerance: float = BONE_TOLERANCE, window: int = BONE_WINDOW) -> np.ndarray:
    """Joints to drop, ``(T, 15)`` bool: those whose measured bones all break their length.

    Parameters
    ----------
    points : ndarray, shape (T, 15, 3)
        Triangulated joints, NaN where none.
    tolerance : float
        Relative: a bone is consistent when ``|length - reference| <= tolerance * reference``.
    window : int
        The reference length of a bone is the median of its first ``window`` measured
        lengths (frames where both of its joints are finite).

    Returns
    -------
    ndarray of bool, shape (T, 15)
        True where a joint has at least one measured bone and none consistent.
    """
    tolerance = positive(tolerance, "bone_tolerance")
    p = np.asarray(points, dtype=float)
    length = np.linalg.norm(p[:, BONE_CHILDREN] - p[:, BONE_PARENTS], axis=-1)   # (T, 14)
    measured = np.isfinite(length)
    ref = reference_lengths(p, window)
    with np.errstate(invalid="ignore"):
        good = np.abs(length - ref) <= tolerance * ref                            # NaN: False
    any_measured = np.zeros(p.shape[:2], bool)
    any_good = np.zeros(p.shape[:2], bool)
    for b, (a, c) in enumerate(zip(BONE_PARENTS, BONE_CHILDREN)):
        for j in (a, c):
            any_measured[:, j] |= measured[:, b]
            any_good[:, j] |= good[:, b]
    return any_measured & ~any_good


def _gated(points: np.ndarray, tolerance: float | None, window: int) -> tuple[np.ndarray, np.ndarray]:
    """Triangulations ``(T, 15, 3)`` as the baseline uses them, and the joints the bone
    gate dropped ``(T, 15)``: the detector's pelvis left out, the gate applied (``None``:
    none), then the pelvis the hips' midpoint."""
    p = np.array(points, dtype=float)
    p[:, JOINT_INDEX["pelvis"]] = np.nan
    dropped = np.zeros(p.shape[:2], bool) if tolerance is None else bone_gate(p, tolerance, window)
    p[dropped] = np.nan
    return _hip_midpoint(p), dropped


def _hip_midpoint(points: np.ndarray) -> np.ndarray:
    p = np.array(points, dtype=float)
    p[:, JOINT_INDEX["pelvis"]] = 0.5 * (p[:, JOINT_INDEX["lhip"]] + p[:, JOINT_INDEX["rhip"]])
    return p
