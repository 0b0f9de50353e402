"""Rotation helpers shared by the readers (vectorised over frames)."""
from __future__ import annotations

import numpy as np


def axis_rotations(axis: str, angles: np.ndarray) -> np.ndarray:
    """Rotations about a coordinate axis ``'x' | 'y' | 'z'``: ``(..., 3, 3)``, radians."""
    c, s = np.cos(angles), np.sin(angles)
    out = np.zeros(np.shape(angles) + (3, 3))
    i = "xyz".index(axis)
    j, k = (i + 1) % 3, (i + 2) % 3
    out[..., i, i] = 1.0
    out[..., j, j] = c
    out[..., k, k] = c
    out[..., k, j] = s
    out[..., j, k] = -s
    return out


def rotate_columns(m: np.ndarray, axis: str, theta: np.ndarray) -> None:
    """In place: ``m <- m @ R_axis(theta)`` for stacked ``m (T, 3, 3)`` and ``theta (T,)``."""
    i = "xyz".index(axis)
    j, k = (i + 1) % 3, (i + 2) % 3
    c, s = np.cos(theta)[:, None], np.sin(theta)[:, None]
    mj, mk = m[:, :, j].copy(), m[:, :, k]
    m[:, :, j] = mj * c + mk * s
    m[:, :, k] = mk * c - mj * s


def euler(angles: np.ndarray, axes: str) -> np.ndarray:
    """Product of axis rotations applied in the order of ``axes`` (the first one first).

    ``angles`` has shape ``(..., len(axes))`` in radians; returns ``(..., 3, 3)`` equal to
    ``R_{axes[-1]} ... R_{axes[0]}``.
    """
    angles = np.asarray(angles, dtype=float)
    out = np.broadcast_to(np.eye(3), angles.shape[:-1] + (3, 3)).copy()
    for i, a in enumerate(axes):
        out = np.einsum("...ij,...jk->...ik", axis_rotations(a, angles[..., i]), out)
    return out


def minimal_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """A rotation taking unit vectors ``a`` to ``b``: ``(..., 3, 3)``.

    The least-angle rotation when ``a . b >= -0.5``; closer to the antipode, where that
    one is ill-conditioned, the product of two least-angle rotations through a unit
    vector orthogonal to ``a``.  Either way exact to rounding.
    """
    a, b = np.broadcast_arrays(np.asarray(a, float), np.asarray(b, float))
    c = np.sum(a * b, axis=-1)
    far = c < -0.5
    out = _direct(a, b)
    if np.any(far):
        af, bf = a[far], b[far]
        e = np.eye(3)[np.argmin(np.abs(af), axis=-1)]
        m = np.cross(af, e)
        m /= np.linalg.norm(m, axis=-1, keepdims=True)
        out[far] = np.einsum("...ij,...jk->...ik", _direct(m, bf), _direct(af, m))
    return out


def _direct(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``I + [v]x + [v]x^2 / (1 + c)`` with ``v = a x b``, ``c = a . b`` (``c > -1``)."""
    v = np.cross(a, b)
    c = np.sum(a * b, axis=-1)
    k = np.zeros(a.shape[:-1] + (3, 3))
    k[..., 0, 1], k[..., 0, 2] = -v[..., 2], v[..., 1]
    k[..., 1, 0], k[..., 1, 2] = v[..., 2], -v[..., 0]
    k[..., 2, 0], k[..., 2, 1] = -v[..., 1], v[..., 0]
    kk = np.einsum("...ij,...jk->...ik", k, k)
    return np.eye(3) + k + kk / (1.0 + c)[..., None, None]
