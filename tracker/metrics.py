"""Mean per-joint position error (MPJPE).

For estimated and true joint positions ``x_hat_{t,j}``, ``x_{t,j}`` (metres), the error of
joint ``j`` in frame ``t`` is the Euclidean distance ``e_{t,j} = ||x_hat_{t,j} - x_{t,j}||``;
MPJPE is its mean over frames and joints, reported in millimetres (Ionescu et al.,
Human3.6M, TPAMI 2014, Sec. 5).  :func:`per_frame_error` averages over joints,
:func:`per_joint_error` over frames, so ``mpjpe = mean(per_frame_error) =
mean(per_joint_error)``.

**Root-aligned** errors subtract joint 0 (the pelvis, i.e. the hip centre) from both
poses in every frame before measuring, so they score the pose alone and ignore a global
translation; the root joint's own error is then 0 and still counts in the mean over
joints (the usual protocol).
"""
from __future__ import annotations

import numpy as np

#: Metres to millimetres.
MM_PER_M = 1000.0


def _check_pair(estimate: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Validate two ``(T, J, 3)`` arrays of the same shape; return them as floats."""
    out = []
    for what, a in (("estimate", estimate), ("truth", truth)):
        a = np.asarray(a, dtype=float)
        if a.ndim != 3 or a.shape[2] != 3:
            raise ValueError(f"{what} must have shape (T, J, 3), got {a.shape}")
        if a.shape[0] == 0 or a.shape[1] == 0:
            raise ValueError(f"{what} is empty: shape {a.shape}")
        bad = ~np.isfinite(a).all(axis=2)
        if bad.any():
            t, j = (int(i) for i in np.argwhere(bad)[0])
            raise ValueError(f"{what}: frame {t}, joint {j} has NaN or infinite coordinates "
                             f"({int(bad.sum())} bad joint positions in all)")
        out.append(a)
    if out[0].shape != out[1].shape:
        raise ValueError(f"estimate and truth shapes differ: {out[0].shape} vs {out[1].shape}")
    return out[0], out[1]


def root_align(positions: np.ndarray) -> np.ndarray:
    """Positions relative to joint 0 in every frame, ``(T, J, 3)`` -> ``(T, J, 3)``."""
    p = np.asarray(positions, dtype=float)
    return p - p[:, :1, :]


def joint_errors(estimate: np.ndarray, truth: np.ndarray, root_aligned: bool = False) -> np.ndarray:
    """Euclidean error of every joint in every frame, in millimetres.

    Parameters
    ----------
    estimate, truth : (T, J, 3) arrays
        Joint positions in metres.
    root_aligned : bool
        Subtract joint 0 (the pelvis) from both poses first.

    Returns
    -------
    errors : (T, J) array, millimetres

    Raises
    ------
    ValueError
        For a shape mismatch, an empty array, or a NaN/inf coordinate (naming the frame
        and joint).
    """
    est, tru = _check_pair(estimate, truth)
    if root_aligned:
        est, tru = root_align(est), root_align(tru)
    return MM_PER_M * np.linalg.norm(est - tru, axis=2)


def mpjpe(estimate: np.ndarray, truth: np.ndarray, root_aligned: bool = False) -> float:
    """Mean per-joint position error over all frames and joints, in millimetres.

    Parameters as :func:`joint_errors`.
    """
    return float(joint_errors(estimate, truth, root_aligned).mean())


def per_joint_error(
    estimate: np.ndarray, truth: np.ndarray, root_aligned: bool = False
) -> np.ndarray:
    """Mean error of each joint over the frames, ``(J,)`` millimetres.

    Parameters as :func:`joint_errors`.
    """
    return joint_errors(estimate, truth, root_aligned).mean(axis=0)


def per_frame_error(
    estimate: np.ndarray, truth: np.ndarray, root_aligned: bool = False
) -> np.ndarray:
    """Mean error over the joints of each frame, ``(T,)`` millimetres.

    Parameters as :func:`joint_errors`.
    """
    return joint_errors(estimate, truth, root_aligned).mean(axis=1)


def root_aligned_mpjpe(estimate: np.ndarray, truth: np.ndarray) -> float:
    """:func:`mpjpe` with ``root_aligned=True``."""
    return mpjpe(estimate, truth, root_aligned=True)
