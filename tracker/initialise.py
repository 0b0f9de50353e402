"""Where a track starts, from the detections alone: the skeleton, the first pose, the root.

**Multi-view.**  The detections of a window of frames are triangulated robustly
(:func:`observations.triangulation.triangulate`: RANSAC over camera pairs, then a
confidence-weighted refit).  The pelvis is the midpoint of the triangulated hips (the
body model's convention), whatever a detector says of it.

- Wrong triangulations are dropped first: a joint all of whose bones are more than 40 %
  off their median length over the window (:func:`tracker.baseline.bone_gate`).
- Bone lengths: for each bone the median of its triangulated length over the frames
  where both of its joints were triangulated (:func:`skeleton_from_points`); the median
  is what a few wrong triangulations do not move.
- First pose and root: the first frame's triangulated joints, each joint missing there
  taken from the nearest frame of the window where it was triangulated; the pose is then
  split into root and bone directions by :func:`tracker.body.decompose` (the lengths of
  that one frame are dropped: the track's skeleton is the median one).
- The root's first velocities: the slope of a straight line fitted (least squares) to
  the hip centre over the first :data:`VELOCITY_FRAMES` frames where it was
  triangulated, and likewise of the body frame's rotation vectors relative to the first
  frame.  A root model fitted on real motion changes the velocity by a few millimetres
  a frame, so a person already walking (40 mm a frame) would never be caught by a
  track that starts at rest; a line through several frames averages the triangulation
  noise that one difference would carry.

**Monocular.**  One view gives no triangulation: the skeleton is the default adult one
scaled to a height (:func:`default_lengths`), and the first pose has to come from the
prior and the image (not built here).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tracker.body import BONE_CHILDREN, BONE_PARENTS, BONES, JOINT_INDEX, JOINTS, N_BONES, decompose
from tracker.filter import InitialState

__all__ = ["VELOCITY_FRAMES", "first_velocities", "Initialisation", "skeleton_from_points", "first_pose", "initialise_multiview",
           "DEFAULT_LENGTHS", "DEFAULT_HEIGHT", "default_lengths", "skeleton_height", "detection_threshold_px"]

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
    if not (np.isfinite(h) and 0.5 <= h <= 2.6):
        raise ValueError(f"--height: {height} m is not a person's height (expected 0.5 to 2.6 m)")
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


def first_pose(points: np.ndarray) -> np.ndarray:
    """Joints ``(15, 3)`` of the first frame of ``points (T, 15, 3)``, each joint missing
    there taken from the nearest frame where it is finite; the pelvis is the hip midpoint.

    Raises ``ValueError`` naming the joints never triangulated.
    """
    p = np.asarray(points, float)
    ok = np.isfinite(p).all(axis=-1)                        # (T, 15)
    ok[:, JOINT_INDEX["pelvis"]] = True                      # made from the hips below
    missing = [JOINTS[j] for j in range(len(JOINTS)) if not ok[:, j].any()]
    if missing:
        raise ValueError(f"cannot find a first pose: joint(s) {', '.join(missing)} never triangulated")
    first = np.argmax(ok, axis=0)                            # nearest to frame 0: the first seen
    pose = p[first, np.arange(len(JOINTS))]
    return _with_pelvis(pose[None])[0]


#: Frames over which the first root velocities are fitted.
VELOCITY_FRAMES = 8


def first_velocities(points: np.ndarray, frames: int = VELOCITY_FRAMES) -> tuple[np.ndarray, np.ndarray]:
    """``(velocity (3,), omega (3,))`` per frame of the root at frame 0 (module docstring)
    from triangulated joints ``(T, 15, 3)`` (NaN where missing); zeros where fewer than
    two frames of the first ``frames`` have the hips and the neck."""
    from tracker.body import body_frame
    from tracker.root import rotvec_between

    p = _with_pelvis(np.asarray(points, float)[:frames])
    torso = [JOINT_INDEX["lhip"], JOINT_INDEX["rhip"], JOINT_INDEX["neck"]]
    ok = np.isfinite(p[:, torso]).all(axis=(1, 2))
    if ok.sum() < 2:
        return np.zeros(3), np.zeros(3)
    t = np.flatnonzero(ok).astype(float)
    try:
        rot, trans = body_frame(p[ok])
    except ValueError:
        return np.zeros(3), np.zeros(3)
    w = rotvec_between(np.broadcast_to(rot[0], rot.shape), rot)         # relative to the first seen
    tc = t - t.mean()
    den = float(np.sum(tc * tc))
    return tc @ (trans - trans.mean(axis=0)) / den, tc @ (w - w.mean(axis=0)) / den


def detection_threshold_px(sigma_px) -> np.ndarray:
    """Reprojection threshold of a triangulation's inliers: 4 detector sigmas per joint,
    at least 10 px."""
    return np.maximum(4.0 * np.asarray(sigma_px, float), 10.0)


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
    from tracker.baseline import bone_gate

    points = _with_pelvis(tri.points)
    # wrong triangulations (an outlier agreed on by two views, a left-right swap) break
    # their bones' lengths: drop them before they measure the skeleton or start the pose
    drop = bone_gate(points, window=len(points))
    points[drop] = np.nan
    points = _with_pelvis(points)
    lengths = skeleton_from_points(points)
    pose = first_pose(points)
    rot, trans, dirs, _ = decompose(pose[None], "the first triangulated pose")
    velocity, omega = first_velocities(points)
    state = InitialState(rot[0], trans[0], dirs[0], velocity, omega)
    return Initialisation(state, lengths, points)
