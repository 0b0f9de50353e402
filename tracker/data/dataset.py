"""Training data for the priors: recordings -> pose pairs on the manifold.

Every recording is resampled to the working frame rate, decomposed by the body model
(:func:`tracker.body.decompose`), and split into consecutive pairs ``(x_t, x_{t+1})`` of
bone directions.  A recording is either real (``tracker.data.io``) or procedural
(:mod:`tracker.data.synthetic`); the priors never see which.

**Implausible steps.**  Motion capture has glitches (the right hip of ``cmu_05/05_05``
flips by 180 degrees for a few frames).  A pair in which some bone turns faster than
``max_bone_speed`` radians per second is dropped, and the count is reported in
:class:`PairSet` so a caller can say how many were dropped.  The default, 40 rad/s, is
above the fastest limb motion of the shared corpus outside its known glitches.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Sequence as Seq

import numpy as np

from priors.manifold import sphere_dist
from tracker import body

__all__ = ["PairSet", "TripleSet", "Prepared", "prepare", "pose_pairs", "pose_triples", "select_subjects"]


@dataclass
class Prepared:
    """One recording at the working rate, decomposed."""

    name: str
    subject: str
    action: str
    fps: float
    positions: np.ndarray      # (T, 15, 3)
    rotation: np.ndarray       # (T, 3, 3)
    translation: np.ndarray    # (T, 3)
    directions: np.ndarray     # (T, 14, 3)
    lengths: np.ndarray        # (14,) per-subject (median)


@dataclass
class PairSet:
    """Consecutive pose pairs from several recordings."""

    poses: np.ndarray          # (M, 14, 3)
    next_poses: np.ndarray     # (M, 14, 3)
    sequence: np.ndarray       # (M,) index of the recording each pair comes from
    n_dropped: int             # pairs dropped as implausible steps


def prepare(seq, fps: float | None = 30.0) -> Prepared:
    """Resample a recording to ``fps`` (``None``: keep its rate) and decompose it."""
    if fps is not None and abs(float(fps) - seq.fps) > 1e-9:
        from tracker.data.io import resample

        seq = resample(seq, fps)
    what = seq.source or seq.name
    dec = body.decompose(seq.positions, what)
    return Prepared(seq.name, seq.subject, seq.action, seq.fps, seq.positions,
                    dec.rotation, dec.translation, dec.directions, body.subject_lengths(dec.lengths))


def pose_pairs(prepared: Iterable[Prepared], max_bone_speed: float = 40.0) -> PairSet:
    """Consecutive pose pairs of prepared recordings, implausible steps dropped.

    Parameters
    ----------
    prepared : iterable of Prepared
    max_bone_speed : float
        Radians per second; a pair where any bone turns faster is dropped.

    Raises
    ------
    ValueError
        If no pair remains (every recording shorter than two frames).
    """
    (x, y), idx, dropped = _windows(prepared, 2, max_bone_speed, "pairs")
    return PairSet(x, y, idx, dropped)


@dataclass
class TripleSet:
    """Consecutive pose triples ``x_{t-1}, x_t, x_{t+1}`` from several recordings."""

    previous_poses: np.ndarray  # (M, 14, 3)
    poses: np.ndarray           # (M, 14, 3)
    next_poses: np.ndarray      # (M, 14, 3)
    sequence: np.ndarray        # (M,)
    n_dropped: int              # triples dropped as implausible steps


def pose_triples(prepared: Iterable[Prepared], max_bone_speed: float = 40.0) -> TripleSet:
    """Consecutive pose triples, for second-order priors; a triple is dropped when either
    of its steps is implausible (see :func:`pose_pairs`).

    Raises
    ------
    ValueError
        If no triple remains (every recording shorter than three frames).
    """
    (p, x, y), idx, dropped = _windows(prepared, 3, max_bone_speed, "triples")
    return TripleSet(p, x, y, idx, dropped)


def _windows(prepared: Iterable[Prepared], length: int, max_bone_speed: float, what: str):
    """Every run of ``length`` consecutive frames whose steps are all plausible (no bone
    faster than ``max_bone_speed`` radians per second), over all recordings.

    Returns the ``length`` arrays of bone directions (the runs' first frames, their second
    frames, ...), each ``(M, B, 3)``, the recording index of each run, and how many runs
    were dropped; ``ValueError`` if none remains.
    """
    frames: list[list[np.ndarray]] = [[] for _ in range(length)]
    idx, dropped = [], 0
    for i, p in enumerate(prepared):
        d = p.directions
        n = len(d) - length + 1
        if n < 1:
            continue
        step_ok = sphere_dist(d[:-1], d[1:]).max(axis=1) * p.fps <= max_bone_speed
        ok = np.logical_and.reduce([step_ok[j:j + n] for j in range(length - 1)])
        dropped += int((~ok).sum())
        for j in range(length):
            frames[j].append(d[j:j + n][ok])
        idx.append(np.full(int(ok.sum()), i))
    if sum(len(a) for a in frames[0]) == 0:
        count = {2: "two", 3: "three"}.get(length, str(length))
        raise ValueError(f"no pose {what}: every recording has fewer than {count} usable frames")
    return [np.concatenate(f) for f in frames], np.concatenate(idx), dropped


def select_subjects(sequences: Seq, subjects: Seq[str] | None, what: str = "subjects") -> list:
    """The sequences of the given subjects (all when ``subjects`` is None).

    Raises ``ValueError`` naming subjects that have no sequence.
    """
    if subjects is None:
        return list(sequences)
    have = {s.subject for s in sequences}
    missing = [s for s in subjects if s not in have]
    if missing:
        raise ValueError(f"{what}: no recordings of {missing}; available: {sorted(have)}")
    keep = set(subjects)
    return [s for s in sequences if s.subject in keep]
