"""Where a track starts, from the detections alone: the skeleton, the first pose, the root.

**Multi-view.**  The detections of a window of frames are triangulated robustly
(:func:`observations.triangulation.triangulate`: RANSAC over camera pairs, then a
confidence-weighted refit).  The pelvis is the midpoint of the triangulated hips (the
body model's convention), whatever a detector says of it.

- Wrong triangulations are dropped first: a joint all of whose bones are more than 40 %
  off their median length over the window (:func:`tracker.baseline.triangulation.bone_gate`).
- Bone lengths: for each bone the median of its triangulated length over the frames
  where both of its joints were triangulated (:func:`skeleton_from_points`); the median
  is what a few wrong triangulations do not move.
- First pose and root: each joint's robust line (Theil-Sen) through its triangulations
  of the first :data:`START_FRAMES` frames, taken at frame 0 (:func:`first_pose`), split
  into root and bone directions by :func:`tracker.body.decompose` (the lengths of that
  one pose are dropped: the track's skeleton is the median one).
- A causal start (:func:`initialise_causal`, a live stream's, :class:`tracker.api.Tracker`)
  reads the first :data:`START_FRAMES` frames only, or as many more as it takes (up to
  :data:`START_LIMIT`) for every bone to be triangulated once; the skeleton is then
  measured as the frames come (:class:`tracker.causal_skeleton.CausalSkeleton`).
- The root's first velocity: the slope of the hip centre's line (:func:`first_velocity`).
  A root model fitted on real motion changes the velocity by a few millimetres a frame,
  so a person already walking (40 mm a frame) would never be caught by a track that
  starts at rest.  The first turn rate is zero: the body frame's turn between frames,
  read off the short and noisy hip line, is noise (measured in the occluded scenario:
  0.3 to 0.4 rad a frame where the body turned 0.02).

**Monocular.**  One view gives no triangulation: the skeleton is the default adult one
scaled to a height (:func:`default_lengths`), and the first pose has to come from the
prior and the image (not built here).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tracker.body import (BONE_CHILDREN, BONE_PARENTS, BONES, JOINT_INDEX, JOINTS, N_BONES, PERSON_HEIGHT_M,
                          decompose)
from tracker.baseline.lengths import bone_gate, detection_threshold_px
from tracker.filter.records import InitialState

__all__ = ["START_FRAMES", "START_LIMIT", "initialise_causal", "first_velocity", "Initialisation",
           "skeleton_from_points", "first_pose", "initialise_multiview", "DEFAULT_LENGTHS", "DEFAULT_HEIGHT",
           "default_lengths", "skeleton_height", "detection_threshold_px"]

#: Bone lengths (metres, :data:`tracker.body.BONES` order) of the default adult skeleton:
#: the mean over the CMU and HDM05 subjects of ``../shared/data/mocap`` of each subject's
#: median lengths, made left-right symmetric (standing height
#: :data:`DEFAULT_HEIGHT`, about 1.65 m).
DEFAULT_LENGTHS = np.array([
    0.0841, 0.4017, 0.4269,
    0.0841, 0.4017, 0.4269,
    0.4661, 0.1892,
    0.2072, 0.2809, 0.1822,
    0.2072, 0.2809, 0.1822,
])

#: Height above the floor of the ankle joint plus the crown above the head joint (metres),
#: added to the chain shin + thigh + spine + head to give a standing height.
HEIGHT_OFFSET = 0.17


def skeleton_height(lengths: np.ndarray) -> float:
    """Standing height (metres) of a skeleton: shin + thigh + spine + head bones plus
    :data:`HEIGHT_OFFSET` (ankle above the floor, crown above the head joint)."""
    ln = np.asarray(lengths, float)
    return float(ln[BONES.index("lshin")] + ln[BONES.index("lthigh")] + ln[BONES.index("spine")]
                 + ln[BONES.index("head")] + HEIGHT_OFFSET)


DEFAULT_HEIGHT = skeleton_height(DEFAULT_LENGTHS)


def default_lengths(height: float | None = None) -> np.ndarray:
    """The default adult skeleton (:data:`DEFAULT_LENGTHS`) scaled so that its
    :func:`skeleton_height` is ``height`` metres.

    Raises ``ValueError`` for a height that is not a person's (outside 0.5 to 2.6 m).
    """
    if height is None:
        return DEFAULT_LENGTHS.copy()
    h = float(height)
    lo, hi = PERSON_HEIGHT_M
    if not (np.isfinite(h) and lo <= h <= hi):
        raise ValueError(f"--height: {height} m is not a person's height (expected {lo} to {hi} m)")
    # the bones scale, the ankle's height and the crown above the head joint do not
    return DEFAULT_LENGTHS * ((h - HEIGHT_OFFSET) / (DEFAULT_HEIGHT - HEIGHT_OFFSET))


@dataclass
class Initialisation:
    """The start of a track: the initial state, the skeleton and the points it came from.

    Attributes
    ----------
    state : InitialState
    lengths : (14,) bone lengths in metres
    points : (T, 15, 3) triangulated joints of the window (NaN where not triangulated)
    """

    state: InitialState
    lengths: np.ndarray
    points: np.ndarray


def _with_pelvis(points: np.ndarray) -> np.ndarray:
    p = np.array(points, dtype=float)
    p[..., JOINT_INDEX["pelvis"], :] = 0.5 * (p[..., JOINT_INDEX["lhip"], :] + p[..., JOINT_INDEX["rhip"], :])
    return p


def skeleton_from_points(points: np.ndarray) -> np.ndarray:
    """Bone lengths ``(14,)``: the median over frames of each bone's length in ``points
    (T, 15, 3)`` (the pelvis made the hip midpoint), over the frames where both of its
    joints are finite.

    Raises ``ValueError`` naming the bones never seen whole.
    """
    p = _with_pelvis(points)
    vec = p[:, BONE_CHILDREN] - p[:, BONE_PARENTS]
    ln = np.linalg.norm(vec, axis=-1)                       # (T, 14), NaN where a joint is
    seen = np.isfinite(ln) & (ln > 0)
    missing = [BONES[b] for b in range(N_BONES) if not seen[:, b].any()]
    if missing:
        raise ValueError(f"cannot measure the skeleton: bone(s) {', '.join(missing)} never triangulated "
                         "(both joints seen by at least two cameras in one frame)")
    return np.nanmedian(np.where(seen, ln, np.nan), axis=0)


#: Frames whose triangulations start the track (:func:`first_pose`, :func:`first_velocity`).
START_FRAMES = 8
#: A causal start waits at most this many frames for every bone to be triangulated
#: (:func:`initialise_causal`, :class:`tracker.api.Tracker`).
START_LIMIT = 10 * START_FRAMES


def _theil_sen(t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Theil-Sen line ``y ~ a + b t`` (``y (M, 3)``): the median of the pairwise slopes and
    of the intercepts it leaves; a third of the points may be wrong without moving it."""
    i, j = np.triu_indices(len(t), 1)
    b = np.median((y[j] - y[i]) / (t[j] - t[i])[:, None], axis=0)
    return np.median(y - b * t[:, None], axis=0), b


def first_pose(points: np.ndarray, frames: int = START_FRAMES) -> np.ndarray:
    """Joints ``(15, 3)`` at frame 0 from triangulated ``points (T, 15, 3)`` (NaN where
    missing): for each joint, a robust line (Theil-Sen) through its triangulations in the
    first ``frames`` frames, taken at frame 0; a joint seen once there, that one value; a
    joint not seen there, its first later triangulation.  A line through several frames
    sheds the noise of one frame's triangulation and the rare wrong one, and a joint that
    is missing at frame 0 comes from the frames around it.  The pelvis is the hip midpoint.

    Raises ``ValueError`` naming the joints never triangulated.
    """
    p = np.asarray(points, float)
    ok = np.isfinite(p).all(axis=-1)                        # (T, 15)
    ok[:, JOINT_INDEX["pelvis"]] = True                      # made from the hips below
    missing = [JOINTS[j] for j in range(len(JOINTS)) if not ok[:, j].any()]
    if missing:
        raise ValueError(f"cannot find a first pose: joint(s) {', '.join(missing)} never triangulated")
    pose = np.zeros((len(JOINTS), 3))
    for j in range(len(JOINTS)):
        if j == JOINT_INDEX["pelvis"]:
            continue
        t = np.flatnonzero(ok[:frames, j])
        if t.size >= 2:
            pose[j] = _theil_sen(t.astype(float), p[t, j])[0]
        else:
            pose[j] = p[np.argmax(ok[:, j]), j]              # the first frame that has it
    return _with_pelvis(pose[None])[0]


def first_velocity(points: np.ndarray, frames: int = START_FRAMES) -> np.ndarray:
    """The hip centre's velocity per frame at the start, ``(3,)``: the Theil-Sen slope of
    its triangulations over the first ``frames`` frames (zeros with fewer than two)."""
    p = _with_pelvis(np.asarray(points, float)[:frames])[:, JOINT_INDEX["pelvis"]]
    t = np.flatnonzero(np.isfinite(p).all(axis=-1))
    return _theil_sen(t.astype(float), p[t])[1] if t.size >= 2 else np.zeros(3)


def initialise_multiview(keypoints, rig, sigma_px, window: int | None = None) -> Initialisation:
    """Skeleton, first pose and root from the detections of the first ``window`` frames
    (all of them by default), by robust triangulation (module docstring).

    Parameters
    ----------
    keypoints : Keypoints2D-like
        ``uv (C, T, 15, 2)``, ``visible (C, T, 15)``, optional ``confidence``.
    rig : CameraRig
        At least two cameras.
    sigma_px : float or (15,)
        Detector noise; sets the inlier threshold (:func:`detection_threshold_px`).
    window : int, optional
        Frames used for the skeleton and the first pose.
    """
    from observations.triangulation import triangulate

    if len(rig) < 2:
        raise ValueError("initialising from triangulation needs at least two cameras; with one, "
                         "give the skeleton (--height or a skeleton file)")
    t = keypoints.uv.shape[1] if window is None else max(1, min(int(window), keypoints.uv.shape[1]))
    conf = getattr(keypoints, "confidence", None)
    tri = triangulate(rig, keypoints.uv[:, :t], keypoints.visible[:, :t],
                      None if conf is None else conf[:, :t],
                      threshold_px=detection_threshold_px(np.broadcast_to(sigma_px, (len(JOINTS),))))

    points = _with_pelvis(tri.points)
    # wrong triangulations (an outlier agreed on by two views, a left-right swap) break
    # their bones' lengths: drop them before they measure the skeleton or start the pose
    drop = bone_gate(points, window=len(points))
    points[drop] = np.nan
    points = _with_pelvis(points)
    lengths = skeleton_from_points(points)
    pose = first_pose(points)
    rot, trans, dirs, _ = decompose(pose[None], "the first triangulated pose")
    state = InitialState(rot[0], trans[0], dirs[0], first_velocity(points))
    return Initialisation(state, lengths, points)


def initialise_causal(keypoints, rig, sigma_px) -> Initialisation:
    """The start a stream can make (module docstring): :func:`initialise_multiview` of the
    first :data:`START_FRAMES` frames, or of the first ``n`` for the least ``n`` up to
    :data:`START_LIMIT` with every bone triangulated, as :class:`tracker.api.Tracker`
    waits for them.  ``ValueError`` when no ``n`` will do."""
    T = keypoints.uv.shape[1]
    last = None
    for n in range(min(START_FRAMES, T), min(START_LIMIT, T) + 1):
        try:
            return initialise_multiview(keypoints, rig, sigma_px, window=n)
        except ValueError as exc:
            last = exc
    raise ValueError(f"no start in the first {min(START_LIMIT, T)} frames: {last}")
