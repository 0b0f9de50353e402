"""The :class:`Sequence` every reader returns, and :func:`describe` for summaries.

A sequence is a recording brought to the body model of :mod:`tracker.body`: joint
positions ``(T, 15, 3)`` in metres, Y up, in the model's joint order, with joint 0 at the
hip centre (the midpoint of the two hip joints), plus the frame rate and where it came
from.  Readers validate on construction, so a ``Sequence`` never holds NaN, infinite,
absurdly large (beyond :data:`MAX_POSITION_M`) or empty data: the error names the file and
the first bad frame.

**Bounds of the readers.**  No capture has a joint angle beyond :data:`MAX_ANGLE_DEG`
degrees or a length or position beyond :data:`MAX_FILE_LENGTH` file units (100 m in
millimetres); such values come from damaged files and would overflow the kinematics, so the
mocap readers refuse them, naming the file and the line.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tracker import body

__all__ = ["MAX_ANGLE_DEG", "MAX_FILE_LENGTH", "MAX_POSITION_M", "Sequence", "describe"]

#: Largest joint angle (degrees, either sign) a mocap reader accepts.
MAX_ANGLE_DEG = 1e4
#: Largest length or position (file units, either sign) a mocap reader accepts.
MAX_FILE_LENGTH = 1e5
#: Largest joint coordinate (metres, either sign) a :class:`Sequence` accepts.
MAX_POSITION_M = 1e5


@dataclass(eq=False)
class Sequence:
    """Joint positions of one recording in the 15-joint body model.

    Parameters
    ----------
    positions : ndarray, shape (T, 15, 3)
        Metres, Y up, joint order :data:`tracker.body.JOINTS`.  Joint 0 is (re)set to the
        hip centre on construction (:func:`tracker.body.recentre_pelvis`).
    fps : float
        Frames per second, > 0.
    subject, action, name : str
        Who, doing what, and a short name for the recording (usually the file stem).
    source : str
        The file it was read from ("" when built in memory); error messages name it.
    issues : str
        Known problems of the recording (from a corpus index, or noted by the reader,
        e.g. a dropped truncated last frame); "" when none are known.  Frames are never
        dropped silently because of them: the text is there for the caller to act on.

    Raises
    ------
    ValueError
        Wrong shape, no frames, NaN or infinite coordinates, coordinates beyond
        :data:`MAX_POSITION_M` metres, a zero-length bone (naming the source and the first
        bad frame), or a frame rate that is not a positive finite number.
    """

    positions: np.ndarray
    fps: float
    subject: str = ""
    action: str = ""
    name: str = ""
    source: str = ""
    issues: str = ""
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        what = self.source or self.name or "sequence"
        p = body.check_positions(self.positions, what)
        far = (np.abs(p) > MAX_POSITION_M).any(axis=(1, 2))
        if far.any():
            f = int(np.flatnonzero(far)[0])
            raise ValueError(f"{what}: frame {f} has coordinates beyond {MAX_POSITION_M:g} m "
                             f"({int(far.sum())} such frames in all)")
        p = body.recentre_pelvis(p)
        lengths = np.linalg.norm(p[:, body.BONE_CHILDREN] - p[:, body.BONE_PARENTS], axis=-1)
        zero = lengths < 1e-6
        if zero.any():
            f, b = (int(i[0]) for i in np.nonzero(zero))
            raise ValueError(f"{what}: frame {f}: bone '{body.BONES[b]}' has zero length "
                             f"({int(zero.any(axis=1).sum())} such frames in all)")
        self.positions = p
        try:
            fps = float(self.fps)
        except (TypeError, ValueError):
            raise ValueError(f"{what}: fps must be a number, got {self.fps!r}") from None
        if not np.isfinite(fps) or fps <= 0:
            raise ValueError(f"{what}: fps must be positive and finite, got {self.fps!r}")
        self.fps = fps
        self.subject, self.action, self.name = str(self.subject), str(self.action), str(self.name)
        self.source, self.issues = str(self.source), str(self.issues)

    @property
    def n_frames(self) -> int:
        """Number of frames ``T``."""
        return int(self.positions.shape[0])

    @property
    def duration(self) -> float:
        """Length in seconds, ``T / fps`` (each frame covers ``1 / fps``)."""
        return self.n_frames / self.fps

    @property
    def times(self) -> np.ndarray:
        """Frame times in seconds, ``(T,)``, starting at 0."""
        return np.arange(self.n_frames) / self.fps

    def bone_lengths(self) -> np.ndarray:
        """Per-subject bone lengths ``(14,)`` in metres (median over frames)."""
        return body.subject_lengths(body.decompose(self.positions, self.source or self.name).lengths)

    def __repr__(self) -> str:
        return (f"Sequence(name={self.name!r}, subject={self.subject!r}, action={self.action!r}, "
                f"frames={self.n_frames}, fps={self.fps:g}, source={self.source!r})")


def describe(seq: Sequence) -> dict[str, Any]:
    """A summary of a sequence for people and the command line.

    Returns
    -------
    dict
        ``name``, ``subject``, ``action``, ``source``, ``frames``, ``fps``, ``duration``
        (seconds), ``bone_lengths`` (bone name -> metres, median over frames),
        ``bone_length_range`` (bone name -> max - min over frames, metres; non-zero only for
        bones spanning several segments of the source skeleton), ``manifold_dim`` (the
        dimension of the pose manifold, :func:`tracker.body.pose_manifold`) and ``issues``.
    """
    lengths = body.decompose(seq.positions, seq.source or seq.name).lengths
    med = body.subject_lengths(lengths)
    spread = lengths.max(axis=0) - lengths.min(axis=0)
    return {
        "name": seq.name,
        "subject": seq.subject,
        "action": seq.action,
        "source": seq.source,
        "frames": seq.n_frames,
        "fps": seq.fps,
        "duration": seq.duration,
        "bone_lengths": {b: float(v) for b, v in zip(body.BONES, med)},
        "bone_length_range": {b: float(v) for b, v in zip(body.BONES, spread)},
        "manifold_dim": int(body.pose_manifold().dim),
        "issues": seq.issues,
    }
