"""What a particle filter starts from, keeps between frames and reports.

:class:`InitialState` is where a track starts; :class:`FilterState` the running track
that :meth:`tracker.filter.particle.ParticleFilter.step` advances; :class:`FrameRecord`
what one step says of its frame; :class:`TrackResult` a whole track, per frame; and
:class:`ParticleHistory` every frame's final particles, for a smoother
(:mod:`tracker.filter.smoother`).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from tracker.filter.root import rotvec_between
from tracker.filter.state import ParticleState

__all__ = ["InitialState", "TrackResult", "ParticleHistory", "FilterState", "FrameRecord"]


@dataclass
class InitialState:
    """Where the particles start: a root pose, bone directions and root velocities."""

    rotation: np.ndarray            # (3, 3)
    translation: np.ndarray         # (3,) metres
    directions: np.ndarray          # (14, 3)
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))   # metres per frame
    omega: np.ndarray = field(default_factory=lambda: np.zeros(3))      # radians per frame

    @classmethod
    def from_decomposition(cls, rotation, translation, directions, frame: int = 0) -> "InitialState":
        """The state at ``frame`` of a decomposed recording, velocities from the next frame."""
        r, t, d = np.asarray(rotation), np.asarray(translation), np.asarray(directions)
        j = min(frame + 1, len(t) - 1)
        vel = (t[j] - t[frame]) if j > frame else np.zeros(3)
        om = rotvec_between(r[frame:frame + 1], r[j:j + 1])[0] if j > frame else np.zeros(3)
        return cls(r[frame], t[frame], d[frame], vel, om)


@dataclass
class TrackResult:
    """What a run of the filter produced; arrays are per frame.

    Attributes
    ----------
    estimates : (T, 15, 3) weighted-mean joints, metres
    best : (T, 15, 3) joints of the highest-weight particle
    ess : (T,) effective sample size after weighting (before any resampling); with the
        partitioned proposal, the mean over the groups of bones of each group's
    log_evidence : (T,) per-frame log-evidence increments
    degenerate : (T,) bool, frames whose weights were unusable
    seconds : (T,) wall time per frame
    n_resamples : int
    n_particles : int
    acceptance : (T, moves) acceptance rate of every bone's move per frame (NaN at frame
        0, which is not moved; no columns without moves)
    root_observed : (T,) bool, frames whose root proposal drew on a root seen in the
        detections (:mod:`tracker.filter.root_proposal`)
    spread : (T, 15) metres, each joint's spread in the particle cloud the estimate is the
        mean of: the square root of the weighted mean squared distance to the estimate
    history : ParticleHistory or None
        Every frame's final particles (``run(..., keep_history=True)``)
    reseeded : (T,) bool, frames after which part of the cloud was re-seeded from the
        detections (a lost track; :mod:`tracker.filter.recovery`)
    reprojection_px : (T,) median reprojection error of the estimate (pixels; NaN without a
        reseeder or with too few detections)
    smoothed, smoothed_spread : (T, 15, 3) and (T, 15), or None: the offline estimate of a
        smoother (:func:`tracker.filter.smoother.smooth_marginal`) and its spread
    lengths : (14,) the bone lengths tracked with (metres; the last frame's)
    frame_lengths : (T, 14) the bone lengths each frame was tracked with (metres): the
        same in every frame unless the skeleton was measured as the frames came
        (:meth:`tracker.filter.particle.ParticleFilter.run`'s ``skeleton``)
    """

    estimates: np.ndarray
    best: np.ndarray
    ess: np.ndarray
    log_evidence: np.ndarray
    degenerate: np.ndarray
    seconds: np.ndarray
    n_resamples: int
    n_particles: int
    acceptance: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    root_observed: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    spread: np.ndarray = field(default_factory=lambda: np.zeros((0, 15)))
    history: "ParticleHistory | None" = None
    reseeded: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    reprojection_px: np.ndarray = field(default_factory=lambda: np.zeros(0))
    smoothed: np.ndarray | None = None
    smoothed_spread: np.ndarray | None = None
    lengths: np.ndarray | None = None
    frame_lengths: np.ndarray | None = None

    @property
    def fps(self) -> float:
        """Frames per second of the run (excluding the first, unpropagated frame)."""
        s = self.seconds[1:] if len(self.seconds) > 1 else self.seconds
        return float(len(s) / max(np.sum(s), 1e-12))


@dataclass
class ParticleHistory:
    """The particles at the end of every frame, the cloud the frame's estimate is the
    mean of, for a smoother: roots (rotation, translation, omega, velocity), bone
    directions and those of the frame before, joints and normalised weights."""

    rotation: np.ndarray        # (T, N, 3, 3)
    translation: np.ndarray     # (T, N, 3)
    omega: np.ndarray           # (T, N, 3)
    velocity: np.ndarray        # (T, N, 3)
    directions: np.ndarray      # (T, N, 14, 3)
    previous: np.ndarray        # (T, N, 14, 3)
    joints: np.ndarray          # (T, N, 15, 3)
    weights: np.ndarray         # (T, N)

    @classmethod
    def empty(cls, n_frames: int, n: int, n_bones: int) -> "ParticleHistory":
        """A history of ``n_frames`` frames of ``n`` particles, zeros."""
        z = np.zeros
        return cls(z((n_frames, n, 3, 3)), z((n_frames, n, 3)), z((n_frames, n, 3)), z((n_frames, n, 3)),
                   z((n_frames, n, n_bones, 3)), z((n_frames, n, n_bones, 3)), z((n_frames, n, 15, 3)),
                   z((n_frames, n)))

    def record(self, k: int, particles: ParticleState, joints: np.ndarray, weights: np.ndarray) -> None:
        """Keep frame ``k``'s particles, their joints ``(N, 15, 3)`` and normalised weights ``(N,)``."""
        root = particles.root
        self.rotation[k], self.translation[k] = root.rotation, root.translation
        self.omega[k], self.velocity[k] = root.omega, root.velocity
        self.directions[k], self.previous[k] = particles.directions, particles.previous
        self.joints[k], self.weights[k] = joints, weights


@dataclass(eq=False)
class FilterState:
    """A running track: what :meth:`tracker.filter.particle.ParticleFilter.step` needs of
    the frames before.

    Made by :meth:`tracker.filter.particle.ParticleFilter.start` and advanced in place by
    every step.

    Attributes
    ----------
    rng : numpy.random.Generator
        The track's random stream.
    particles : ParticleState
        Every particle's root, bone directions and their past (a second-order prior's
        memory; the first frame repeats the initial directions).
    logw : (N,)
        Normalised log-weights.
    steps : (M,) or None
        The random-walk step of each of the ``M`` bone moves of a sweep
        (:class:`tracker.filter.moves.ResampleMove`; radians), adapted frame by frame.
    root_step : (3,) or None
        The root moves' steps in units of the root model's noise (translation, rotation,
        swivel), adapted frame by frame.
    history : ParticleHistory or None
        Every frame's final particles, when kept.
    frame : int
        Frames tracked so far: the index of the next frame.
    n_resamples : int
        Frames whose weighting resampled.
    prev_est : (15, 3) or None
        The estimate of the frame before (stands in for a non-finite one).
    """

    rng: np.random.Generator
    particles: ParticleState
    logw: np.ndarray
    steps: np.ndarray | None = None
    root_step: np.ndarray | None = None
    history: "ParticleHistory | None" = None
    frame: int = 0
    n_resamples: int = 0
    prev_est: np.ndarray | None = None


@dataclass(eq=False)
class FrameRecord:
    """What :meth:`tracker.filter.particle.ParticleFilter.step` says of one frame.

    Attributes
    ----------
    frame : int
        The frame's index in the track (from 0).
    estimate : (15, 3)
        Weighted-mean joints, metres.
    best : (15, 3)
        Joints of the highest-weight particle.
    ess : float
        Effective sample size after weighting (partitioned: the mean over the groups).
    log_evidence : float
        The frame's log-evidence increment.
    degenerate : bool
        The frame's weights were unusable (the particles were carried forward).
    spread : (15,)
        Each joint's spread in the cloud the estimate is the mean of, metres.
    acceptance : (M,) or None
        Acceptance rate of each bone move (None at frame 0 and without moves).
    root_observed : bool
        The root proposal drew on a root seen in the detections.
    reseeded : bool
        Part of the cloud was re-seeded from the detections after this frame.
    reprojection_px : float
        Median reprojection error of the estimate (NaN without a reseeder).
    resampled : bool
        The weighting resampled.
    particles : (N, 15, 3) or None
        The scored proposals' joints (for a log; :meth:`ParticleFilter.run` drops them).
    weights : (N,) or None
        Their normalised whole-body weights.
    seconds : float
        Wall time of the step.
    lengths : (14,) or None
        The bone lengths the frame was tracked with, metres.
    """

    frame: int
    estimate: np.ndarray
    best: np.ndarray
    ess: float
    log_evidence: float
    degenerate: bool
    spread: np.ndarray
    acceptance: np.ndarray | None = None
    root_observed: bool = False
    reseeded: bool = False
    reprojection_px: float = float("nan")
    resampled: bool = False
    particles: np.ndarray | None = None
    weights: np.ndarray | None = None
    lengths: np.ndarray | None = None
    seconds: float = 0.0
