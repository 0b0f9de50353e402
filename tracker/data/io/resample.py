"""Resampling a sequence to a working frame rate on the pose manifold.

The positions are split by :func:`tracker.body.decompose` into root rotation, root
translation, bone directions and bone lengths.  At each new time ``s`` between recorded
frames ``i`` and ``i + 1`` (``u = s fps - i``):

* bone directions follow the great circle: ``slerp(d_i, d_{i+1}, u)``
  (:func:`priors.manifold.slerp`), so they stay unit vectors, the hip bones stay on their
  circle and the spine stays on its axis;
* the root rotation follows the geodesic of SO(3) (``scipy.spatial.transform.Slerp``);
* root translation and bone lengths are interpolated linearly;

and :func:`tracker.body.compose` puts the joints back together.  New frames sit at
``k / new_fps`` for every ``k`` with ``k / new_fps <= (T - 1) / fps``, so when the new
rate divides the old one (120 -> 30 Hz) they are recorded frames, reproduced to rounding.
"""
from __future__ import annotations

import dataclasses

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from priors.manifold import slerp
from tracker import body
from tracker.data.io.sequence import Sequence

__all__ = ["resample", "WORKING_FPS"]

WORKING_FPS = 30.0


def resample(seq: Sequence, fps: float = WORKING_FPS) -> Sequence:
    """Resample ``seq`` to ``fps`` frames per second (see the module notes).

    Parameters
    ----------
    seq : Sequence
    fps : float
        The new rate, > 0; default 30 Hz.

    Returns
    -------
    Sequence
        A new sequence; ``meta["resampled_from"]`` records the original rate.
    """
    fps = float(fps)
    if not (fps > 0 and np.isfinite(fps)):
        raise ValueError(f"fps must be positive and finite, got {fps!r}")
    T = seq.n_frames
    # tiny tolerance so that k / fps landing on the last frame is not lost to rounding
    n = int(np.floor((T - 1) * fps / seq.fps + 1e-9)) + 1
    s = np.arange(n) * (seq.fps / fps)          # new times in units of old frames
    i = np.minimum(np.floor(s + 1e-9).astype(int), T - 1)
    u = np.clip(s - i, 0.0, 1.0)
    u[np.abs(u) < 1e-9] = 0.0
    j = np.minimum(i + 1, T - 1)
    R, t, d, L = body.decompose(seq.positions, seq.source or seq.name)
    dirs = slerp(d[i], d[j], u[:, None])
    lengths = (1 - u)[:, None] * L[i] + u[:, None] * L[j]
    trans = (1 - u)[:, None] * t[i] + u[:, None] * t[j]
    if T > 1:
        rot = Slerp(np.arange(T, dtype=float), Rotation.from_matrix(R))(np.minimum(s, T - 1))
        rot = rot.as_matrix()
        exact = u == 0.0
        rot[exact] = R[i[exact]]                 # recorded frames are kept bit for bit
    else:
        rot = R.copy()
    dirs[u == 0.0] = d[i[u == 0.0]]
    positions = body.compose(rot, trans, dirs, lengths)
    meta = dict(seq.meta)
    meta["resampled_from"] = seq.fps
    return dataclasses.replace(seq, positions=positions, fps=fps, meta=meta)
