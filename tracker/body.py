"""The 15-joint body model: joints, bones, the body frame, and the pose manifold.

Joints (index: name)::

     0 pelvis     (the hip centre: midpoint of the two hip joints)
     1 lhip      2 lknee      3 lankle
     4 rhip      5 rknee      6 rankle
     7 neck      8 head
     9 lshoulder 10 lelbow    11 lwrist
    12 rshoulder 13 relbow    14 rwrist

Bone ``i`` (14 of them) joins joint ``BONE_PARENTS[i]`` to joint ``BONE_CHILDREN[i] = i + 1``:
lhip, lthigh, lshin, rhip, rthigh, rshin, spine (pelvis -> neck), head (neck -> head),
lclavicle, lupperarm, lforearm, rclavicle, rupperarm, rforearm.

**Body frame** (Simo-Serra et al., MVA 2015, Sec. 3.1).  Origin at the hip centre; the
first axis is the unit normal of the hips-neck plane, ``n = (lhip - rhip) x (neck -
pelvis)``, which points forward; the second axis is along hip centre -> neck (up the
spine); the third is ``first x second`` (to the body's right).  The root rotation ``R``
holds these axes as columns in world coordinates, so ``world = R @ body + t``.

**What the frame leaves free.**  In the body frame the spine is ``(0, 1, 0)`` for every
pose: it carries no degrees of freedom.  The hip bones lie in the hips-neck plane (their
first coordinate is 0), so the left hip lives on a great circle (S^1); and because the
pelvis is the midpoint of the hips, the right hip is the antipode of the left one.  The
other 11 bones are free on S^2.  The modelled manifold is therefore

    S^1 x (S^2)^11,   of dimension 1 + 22 = 23,

against the paper's SO(3)/SO(2)^12 x SO(2)^2 (dimension 26), whose skeleton keeps the two
hips apart and has one more free spine bone.  A velocity lives in the 23-dimensional
tangent space, so the joint pose x velocity manifold of the prior has dimension 46.

**Bone lengths.**  A recorded skeleton is rigid bone by bone, but two of our bones span
several Acclaim segments: the spine (lower back, upper back, thorax) and the head bone
(lower and upper neck).  Their lengths change by millimetres to centimetres with bending,
so :func:`decompose` returns lengths per frame, ``(T, 14)``, which makes ``compose``
its exact inverse; :func:`subject_lengths` gives the per-subject constant ``(14,)`` (the
median) that a tracker uses.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from priors.manifold import BoneSpheres, normalize, reference_from_data, tangent_basis

JOINTS: tuple[str, ...] = (
    "pelvis",
    "lhip", "lknee", "lankle",
    "rhip", "rknee", "rankle",
    "neck", "head",
    "lshoulder", "lelbow", "lwrist",
    "rshoulder", "relbow", "rwrist",
)
N_JOINTS = len(JOINTS)
JOINT_INDEX = {name: i for i, name in enumerate(JOINTS)}
PARENTS: tuple[int, ...] = (-1, 0, 1, 2, 0, 4, 5, 0, 7, 7, 9, 10, 7, 12, 13)

BONES: tuple[str, ...] = (
    "lhip", "lthigh", "lshin",
    "rhip", "rthigh", "rshin",
    "spine", "head",
    "lclavicle", "lupperarm", "lforearm",
    "rclavicle", "rupperarm", "rforearm",
)
N_BONES = len(BONES)
BONE_INDEX = {name: i for i, name in enumerate(BONES)}
BONE_CHILDREN = np.arange(1, N_JOINTS)
BONE_PARENTS = np.asarray(PARENTS[1:])
#: Standing heights (metres) taken as a person's: ``--height``, and a given skeleton's.
PERSON_HEIGHT_M = (0.5, 2.6)

LEFT_RIGHT_JOINTS: tuple[tuple[int, int], ...] = ((1, 4), (2, 5), (3, 6), (9, 12), (10, 13), (11, 14))

#: Stages of partitioned sampling, outward from the root.  The first holds the bones that
#: fix the joints the limbs hang from (hips and spine: with the root they place the
#: pelvis, hips and neck); each later stage holds the bones one step further out.  Given
#: the earlier stages, every bone of a stage moves a joint no other bone of the stage
#: moves (its child), so each is scored by its own keypoints and resampled on its own.
PARTITION_STAGES: tuple[tuple[str, ...], ...] = (
    ("lhip", "rhip", "spine"),
    ("head", "lclavicle", "rclavicle", "lthigh", "rthigh"),
    ("lupperarm", "rupperarm", "lshin", "rshin"),
    ("lforearm", "rforearm"),
)


#: Groups of bones that move together: the hips, each leg, the head, each arm with its
#: clavicle.  The spine has no coordinates of its own (the body frame fixes it) and is in
#: none.  :class:`priors.factored.FactoredGFMM` fits one geodesic mixture per group, which
#: keeps the coupling of a limb's bones (an elbow bends with the shoulder's swing) that a
#: product over single bones cannot hold.
LIMBS: tuple[tuple[str, ...], ...] = (
    ("lhip", "rhip"),
    ("lthigh", "lshin"),
    ("rthigh", "rshin"),
    ("head",),
    ("lclavicle", "lupperarm", "lforearm"),
    ("rclavicle", "rupperarm", "rforearm"),
)


def limb_groups() -> list[list[int]]:
    """:data:`LIMBS` as bone indices, for :class:`priors.factored.FactoredGFMM`'s ``groups``."""
    return [[BONE_INDEX[b] for b in limb] for limb in LIMBS]


def descendants(bone: int) -> np.ndarray:
    """The bone and every bone below it in the skeleton tree (indices, sorted)."""
    out, frontier = {bone}, [bone]
    while frontier:
        child = BONE_CHILDREN[frontier.pop()]
        below = [int(b) for b in np.flatnonzero(BONE_PARENTS == child)]
        out.update(below)
        frontier.extend(below)
    return np.array(sorted(out))


#: The joints at or below each bone's child joint: what moves with the bone (indices).
SUBTREE_JOINTS: tuple[np.ndarray, ...] = tuple(BONE_CHILDREN[descendants(b)] for b in range(N_BONES))


def partition_stages() -> list[list[tuple[str, np.ndarray, np.ndarray]]]:
    """:data:`PARTITION_STAGES` as ``(name, moved bones, scored joints)`` per group.

    The first stage is one group that moves whole particles and is scored on the pelvis
    (which the root places) and the children of its bones.  Every later group is one
    bone, scored on its child joint, and moves the bone with everything below it.
    """
    first = [BONE_INDEX[b] for b in PARTITION_STAGES[0]]
    stages = [[("torso", np.arange(N_BONES), np.concatenate([[0], BONE_CHILDREN[first]]))]]
    for names in PARTITION_STAGES[1:]:
        stages.append([(b, descendants(BONE_INDEX[b]), BONE_CHILDREN[[BONE_INDEX[b]]]) for b in names])
    return stages


#: Kind of every bone in the body frame: "s2" free, "s1" on a great circle, "fixed", "tied".
BONE_KINDS: tuple[str, ...] = tuple(
    {"lhip": "s1", "rhip": "tied", "spine": "fixed"}.get(b, "s2") for b in BONES
)
#: Normal of the great circle of the S^1 bones (the body frame's first axis).
PLANE_NORMAL = np.array([1.0, 0.0, 0.0])
SPINE_AXIS = np.array([0.0, 1.0, 0.0])

#: A neutral standing pose in the body frame (first axis forward, second up, third right),
#: the default tangent-frame reference before a prior has seen data.
REST_DIRECTIONS = normalize(np.array([
    [0.0, -0.05, -1.0],   # lhip (left is -third axis)
    [0.0, -1.0, 0.0],     # lthigh
    [0.0, -1.0, 0.0],     # lshin
    [0.0, 0.05, 1.0],     # rhip
    [0.0, -1.0, 0.0],     # rthigh
    [0.0, -1.0, 0.0],     # rshin
    [0.0, 1.0, 0.0],      # spine
    [0.1, 1.0, 0.0],      # head
    [0.0, 0.2, -1.0],     # lclavicle
    [0.0, -1.0, -0.2],    # lupperarm
    [0.3, -1.0, 0.0],     # lforearm
    [0.0, 0.2, 1.0],      # rclavicle
    [0.0, -1.0, 0.2],     # rupperarm
    [0.3, -1.0, 0.0],     # rforearm
]))


class Decomposition(NamedTuple):
    """Output of :func:`decompose`; unpacks as ``R, t, directions, lengths``."""

    rotation: np.ndarray     # (T, 3, 3) body axes as columns, world coordinates
    translation: np.ndarray  # (T, 3) hip centre in metres
    directions: np.ndarray   # (T, 14, 3) unit bone directions in the body frame
    lengths: np.ndarray      # (T, 14) bone lengths in metres, per frame


def check_positions(positions: np.ndarray, what: str = "positions") -> np.ndarray:
    """Validate joint positions ``(T, 15, 3)``; return them as a float array.

    Raises ``ValueError`` naming the first bad frame for NaN/inf values, and for a wrong
    shape or an empty sequence.
    """
    p = np.asarray(positions, dtype=float)
    if p.ndim != 3 or p.shape[1:] != (N_JOINTS, 3):
        raise ValueError(f"{what} must have shape (T, {N_JOINTS}, 3), got {p.shape}")
    if p.shape[0] == 0:
        raise ValueError(f"{what}: the sequence is empty (0 frames)")
    bad = ~np.isfinite(p).all(axis=(1, 2))
    if bad.any():
        f = int(np.flatnonzero(bad)[0])
        raise ValueError(f"{what}: frame {f} has NaN or infinite coordinates "
                         f"({int(bad.sum())} bad frames in all)")
    return p


def hip_centre(positions: np.ndarray) -> np.ndarray:
    """Midpoint of the hip joints, ``(..., 3)``."""
    p = np.asarray(positions, dtype=float)
    return 0.5 * (p[..., JOINT_INDEX["lhip"], :] + p[..., JOINT_INDEX["rhip"], :])


def recentre_pelvis(positions: np.ndarray) -> np.ndarray:
    """Return a copy with the pelvis joint moved to the hip centre.

    Sources whose root joint is not the hip midpoint (the Acclaim root sits a few
    centimetres above and behind the hip line) are brought to the model's convention.
    """
    p = np.array(positions, dtype=float)
    p[..., 0, :] = hip_centre(p)
    return p


def body_frame(positions: np.ndarray, what: str = "positions") -> tuple[np.ndarray, np.ndarray]:
    """Root rotation ``(..., 3, 3)`` and translation ``(..., 3)`` of the body frame.

    Raises ``ValueError`` if the hips coincide or the hip line is parallel to the spine
    in some frame (the hips-neck plane is then undefined).
    """
    p = np.asarray(positions, dtype=float)
    o = hip_centre(p)
    up = p[..., JOINT_INDEX["neck"], :] - o
    side = p[..., JOINT_INDEX["lhip"], :] - p[..., JOINT_INDEX["rhip"], :]
    fwd = np.cross(side, up)
    nu = np.linalg.norm(up, axis=-1)
    nf = np.linalg.norm(fwd, axis=-1)
    scale = np.linalg.norm(side, axis=-1) * nu
    bad = (nu < 1e-9) | (nf <= 1e-9 * np.maximum(scale, 1e-300))
    if np.any(bad):
        f = int(np.flatnonzero(bad.reshape(-1))[0])
        raise ValueError(f"{what}: frame {f} has no body frame (hips coincide, neck at "
                         "the hip centre, or hip line parallel to the spine)")
    y = up / nu[..., None]
    x = fwd / nf[..., None]
    z = np.cross(x, y)
    return np.stack([x, y, z], axis=-1), o


def decompose(positions: np.ndarray, what: str = "positions") -> Decomposition:
    """Split joint positions into root pose, bone directions and bone lengths.

    Parameters
    ----------
    positions : ndarray, shape (T, 15, 3)
        Joint positions in metres; joint 0 must be the hip centre (see
        :func:`recentre_pelvis`).
    what : str
        Name of the data, for error messages.

    Returns
    -------
    Decomposition
        ``rotation (T, 3, 3)``, ``translation (T, 3)``, ``directions (T, 14, 3)`` in the
        body frame, ``lengths (T, 14)`` in metres.

    Raises
    ------
    ValueError
        Wrong shape, empty, NaN/inf, pelvis away from the hip centre, a zero-length bone,
        or a frame without a body frame; the message names the first bad frame.
    """
    p = check_positions(positions, what)
    off = np.linalg.norm(p[:, 0] - hip_centre(p), axis=-1)
    scale = np.linalg.norm(p[:, JOINT_INDEX["lhip"]] - p[:, JOINT_INDEX["rhip"]], axis=-1)
    bad = off > 1e-6 * np.maximum(scale, 1e-3)
    if bad.any():
        f = int(np.flatnonzero(bad)[0])
        raise ValueError(f"{what}: frame {f}: the pelvis is {off[f] * 1000:.3g} mm from the "
                         "hip centre; call tracker.body.recentre_pelvis first")
    vec = p[:, BONE_CHILDREN] - p[:, BONE_PARENTS]
    lengths = np.linalg.norm(vec, axis=-1)
    zero = lengths < 1e-6
    if zero.any():
        f, b = (int(i[0]) for i in np.nonzero(zero))
        raise ValueError(f"{what}: frame {f}: bone '{BONES[b]}' has zero length")
    R, t = body_frame(p, what)
    dirs = np.einsum("tji,tbj->tbi", R, vec / lengths[..., None])
    # the frame fixes these exactly; remove rounding so they sit on the manifold
    dirs[:, BONE_INDEX["spine"]] = SPINE_AXIS
    lh = dirs[:, BONE_INDEX["lhip"]]
    lh[:, 0] = 0.0
    dirs[:, BONE_INDEX["lhip"]] = normalize(lh)
    dirs[:, BONE_INDEX["rhip"]] = -dirs[:, BONE_INDEX["lhip"]]
    return Decomposition(R, t, dirs, lengths)


def compose(
    rotation: np.ndarray,
    translation: np.ndarray,
    directions: np.ndarray,
    lengths: np.ndarray,
) -> np.ndarray:
    """Forward kinematics: joint positions from root pose, bone directions and lengths.

    Parameters
    ----------
    rotation : ndarray, shape (..., 3, 3)
    translation : ndarray, shape (..., 3)
    directions : ndarray, shape (..., 14, 3)
        Unit bone directions in the body frame.
    lengths : ndarray, shape (14,) or (..., 14)
        Metres.

    Returns
    -------
    ndarray, shape (..., 15, 3)
        Joint positions in metres; the pelvis is the hip centre.
    """
    directions = np.asarray(directions, dtype=float)
    lengths = np.asarray(lengths, dtype=float)
    local = directions * lengths[..., None]                       # (..., 14, 3) body frame
    world = np.einsum("...ij,...bj->...bi", rotation, local)
    out = np.empty(directions.shape[:-2] + (N_JOINTS, 3))
    out[..., 0, :] = translation
    # parents precede children in joint order, so one pass accumulates the chain
    for b, (par, child) in enumerate(zip(BONE_PARENTS, BONE_CHILDREN)):
        out[..., child, :] = out[..., par, :] + world[..., b, :]
    return out


def subject_lengths(lengths: np.ndarray) -> np.ndarray:
    """Per-subject bone lengths ``(14,)``: the median over frames of ``(T, 14)`` lengths."""
    lengths = np.asarray(lengths, dtype=float)
    return np.median(lengths.reshape(-1, N_BONES), axis=0)


def pose_manifold(reference: np.ndarray | None = None) -> BoneSpheres:
    """The pose manifold S^1 x (S^2)^11 of the body model, with tangent frames.

    Parameters
    ----------
    reference : ndarray, shape (14, 3), optional
        Per-bone frame references; default :data:`REST_DIRECTIONS`.  They are made
        consistent with the body frame: the spine reference is the spine axis, the left
        hip's is projected on the hips-neck plane, the right hip's is its antipode.

    Returns
    -------
    BoneSpheres
        Reduced coordinates: the left hip's coordinate along its circle (the right hip
        repeats it), and two coordinates for each free bone; 23 in all.
    """
    ref = np.array(REST_DIRECTIONS if reference is None else reference, dtype=float)
    if ref.shape != (N_BONES, 3) or not np.all(np.isfinite(ref)):
        raise ValueError(f"reference must be a finite ({N_BONES}, 3) array, got {ref.shape}")
    ref = normalize(ref)
    li, ri, si = BONE_INDEX["lhip"], BONE_INDEX["rhip"], BONE_INDEX["spine"]
    ref[si] = SPINE_AXIS
    lh = ref[li].copy()
    lh[0] = 0.0
    if np.linalg.norm(lh) < 1e-6:
        lh = np.array([0.0, 0.0, -1.0])
    ref[li] = normalize(lh)
    ref[ri] = -ref[li]
    basis = tangent_basis(ref)
    basis[li] = tangent_basis(ref[li], PLANE_NORMAL)
    basis[ri] = tangent_basis(ref[ri], PLANE_NORMAL)
    rows = []
    for b, kind in enumerate(BONE_KINDS):
        if kind == "s1":
            row = np.zeros(2 * N_BONES)
            row[2 * b] = 1.0
            row[2 * ri] = 1.0  # the right hip turns with the left (see module notes)
            rows.append(row)
        elif kind == "s2":
            for k in range(2):
                row = np.zeros(2 * N_BONES)
                row[2 * b + k] = 1.0
                rows.append(row)
    return BoneSpheres(ref, basis, np.array(rows), names=BONES)


def fitted_pose_manifold(directions: np.ndarray) -> BoneSpheres:
    """:func:`pose_manifold` with references from data (:func:`reference_from_data`)."""
    d = np.asarray(directions, dtype=float).reshape(-1, N_BONES, 3)
    return pose_manifold(reference_from_data(d))


class BodyModel:
    """A subject's skeleton: bone lengths and the forward kinematics over them.

    Parameters
    ----------
    lengths : ndarray, shape (14,)
        Bone lengths in metres (e.g. :func:`subject_lengths` of a recording).
    """

    def __init__(self, lengths: np.ndarray) -> None:
        lengths = np.asarray(lengths, dtype=float)
        if lengths.shape != (N_BONES,) or not np.all(np.isfinite(lengths)) or np.any(lengths <= 0):
            raise ValueError(f"bone lengths must be {N_BONES} positive finite numbers, got {lengths!r}")
        self.lengths = lengths

    @classmethod
    def from_positions(cls, positions: np.ndarray, what: str = "positions") -> "BodyModel":
        """The skeleton of a recording ``(T, 15, 3)`` (median bone lengths)."""
        return cls(subject_lengths(decompose(positions, what).lengths))

    def joints(self, rotation: np.ndarray, translation: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """Joint positions ``(..., 15, 3)`` for root poses and bone directions."""
        return compose(rotation, translation, directions, self.lengths)

    def moved_joints(self, rotation: np.ndarray, joints: np.ndarray, old: np.ndarray, new: np.ndarray,
                     bones) -> np.ndarray:
        """``joints`` after the directions of ``bones`` change from ``old`` to ``new`` (the
        others unchanged): each bone's child joint and every joint below it shift by
        ``R l_b (new_b - old_b)``.  The same positions as :meth:`joints` of the new
        directions (to rounding), at the cost of the joints that move."""
        out = np.array(joints, dtype=float, copy=True)
        for b in bones:
            b = int(b)
            step = self.lengths[..., b, None] * (new[..., b, :] - old[..., b, :])
            shift = np.einsum("...ij,...j->...i", rotation, step)
            out[..., SUBTREE_JOINTS[b], :] += shift[..., None, :]
        return out
