"""Particle filter for 3D pose tracking with a pluggable motion prior.

A particle is a root pose (rotation, translation and their velocities, see
:mod:`tracker.filter.root`) plus one direction per bone in the body frame.  Every frame

1. the motion prior draws next bone directions, ``x_{t+1} ~ p(. | x_t)``
   (``prior.sample``; a second-order prior, ``prior.order == 2`` such as
   :class:`priors.momentum.MomentumPrior`, also gets each particle's directions of the
   frame before, ``x_{t+1} ~ p(. | x_t, x_{t-1})``, starting at rest), and the root model
   moves the root (or the true root is used);
2. forward kinematics gives the joints ``(N, 15, 3)``;
3. the observation model scores them: ``l_i = log p(z_t | joints_i)``;
4. the log-weights are updated, ``log w_i += l_i``; the log-evidence increment is
   ``log sum_i W_i exp(l_i)`` with the normalised previous weights ``W``;
5. the estimate is the weighted mean of the particles' joints (and the best particle);
6. when the effective sample size ``1 / sum W_i^2`` falls below ``ess_threshold * N``,
   the particles are resampled (systematic by default, :mod:`tracker.filter.resampling`).

This is the bootstrap filter: the prior is the proposal, which is exactly what makes the
prior matter.  With ``anneal_layers > 0`` each frame is refined by annealing layers
(Deutscher, Blake and Reid, CVPR 2000): layer ``m`` weights the particles by
``exp(beta_m l)`` with ``beta_m`` found by bisection so that ESS/N hits
``anneal_target``, resamples, and re-diffuses the particles with noise that shrinks by
``anneal_decay`` per layer; the last weighting uses ``beta = 1``.  Annealing trades the
filter's probabilistic meaning (its log-evidence is then only a score) for accuracy.

**Partitioned sampling** (``proposal="partitioned"``; MacCormick and Isard, ECCV 2000).
A bootstrap filter weights whole bodies, so a particle with a good left arm and a bad
right leg is lost with its bad leg: with 4 cameras about 2 of 1,000 particles keep real
weight.  The likelihood is a sum of per-keypoint terms, and a keypoint depends only on
the bones on its path from the root, so the body is searched outward in stages
(:data:`tracker.body.PARTITION_STAGES`).  Each frame the prior proposes whole poses as
before; then

1. the torso stage (hips and spine, with the root) weights the particles by the pelvis,
   hip and neck keypoints, times the previous weights, and resamples whole particles;
2. every later stage holds bones one step further out (clavicles, thighs and head; then
   upper arms and shins; then forearms).  Each bone of a stage is weighted by the keypoint
   of its child joint alone and resampled on its own: the bone, with the bones below it,
   is copied from the selected particle, hanging from the receiving particle's joint.

A prior that is a product over bones (diffusion, per-bone mixtures) proposes each bone
independently given its own direction, so recombining bones keeps its proposals exact
and the stages are sequential importance resampling over the skeleton tree; a
whole-body mixture loses the coupling between bones within one frame (not across
frames: it conditions on the whole recombined pose).  The estimate of each joint is the
weighted mean under its stage's weights, the best particle the combination of each
group's best; the reported ESS is the mean over the groups of each group's ESS, the
log-evidence increment the sum of the groups' (exact under that factorisation).  Every
frame ends resampled.

**Moves** (``moves > 0``; resample-move, Gilks and Berzuini 2001).  Resampling copies
the few particles the likelihood keeps, so after it the cloud holds a handful of
distinct poses.  After the frame's weighting and resampling, every particle's bone
directions are moved by Metropolis-Hastings sweeps that leave its target, likelihood
times prior given the particle's own past, invariant (:meth:`ParticleFilter._move`):
the weights stay valid and the copies spread over the posterior.  This is where a prior
acts beyond proposing: every move is accepted by likelihood *times prior density*.  The
estimate is then the weighted mean of the moved particles.

**Stepping.**  :meth:`ParticleFilter.start` makes the state of a track before its first
frame (:class:`FilterState`) and :meth:`ParticleFilter.step` tracks one more frame with
it, returning that frame's :class:`FrameRecord`; :meth:`ParticleFilter.run` is exactly
that loop over a sequence, so a stream of frames tracked one by one gives the numbers of
a run over the same frames.

**Degenerate frames.**  If every new log-weight is zero, NaN or -inf (every detection
missing or absurd), the frame keeps the previous weights, the estimate carries the
particles forward, and the frame is marked degenerate; no NaN ever reaches an estimate.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Protocol

import numpy as np
from scipy.special import logsumexp

from priors.manifold import assume_valid
from tracker.body import SUBTREE_JOINTS, BodyModel, partition_stages
from tracker.filter.root import ConstantVelocityRoot, RootState, rotvec_between
from tracker.filter import resampling

__all__ = ["ParticleFilter", "TrackResult", "InitialState", "ParticleHistory", "FilterState", "FrameRecord",
           "PROPOSALS"]

PROPOSALS = ("bootstrap", "partitioned")


class Likelihood(Protocol):
    def log_likelihood(self, joints, uv, visible, confidence=None, temperature: float = 1.0) -> np.ndarray: ...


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
        from tracker.filter.root import rotvec_between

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
    lengths : (14,) the bone lengths tracked with (metres)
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
        z = np.zeros
        return cls(z((n_frames, n, 3, 3)), z((n_frames, n, 3)), z((n_frames, n, 3)), z((n_frames, n, 3)),
                   z((n_frames, n, n_bones, 3)), z((n_frames, n, n_bones, 3)), z((n_frames, n, 15, 3)),
                   z((n_frames, n)))

    def record(self, k: int, root: RootState, dirs, previous, joints, weights) -> None:
        self.rotation[k], self.translation[k] = root.rotation, root.translation
        self.omega[k], self.velocity[k] = root.omega, root.velocity
        self.directions[k], self.previous[k], self.joints[k], self.weights[k] = dirs, previous, joints, weights


@dataclass(eq=False)
class FilterState:
    """A running track: what :meth:`ParticleFilter.step` needs of the frames before.

    Made by :meth:`ParticleFilter.start` and advanced in place by every step.

    Attributes
    ----------
    rng : numpy.random.Generator
        The track's random stream.
    root : RootState
        Every particle's root.
    dirs : (N, 14, 3)
        Every particle's bone directions.
    last : (N, 14, 6)
        The directions of the two frames before, side by side (a second-order prior's
        memory; the first frame repeats the initial directions).
    logw : (N,)
        Normalised log-weights.
    steps : (M,) or None
        The random-walk step of each of the ``M`` bone moves of a sweep
        (:meth:`ParticleFilter._move_blocks`; radians), adapted frame by frame.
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
    root: RootState
    dirs: np.ndarray
    last: np.ndarray
    logw: np.ndarray
    steps: np.ndarray | None = None
    root_step: np.ndarray | None = None
    history: "ParticleHistory | None" = None
    frame: int = 0
    n_resamples: int = 0
    prev_est: np.ndarray | None = None


@dataclass(eq=False)
class FrameRecord:
    """What :meth:`ParticleFilter.step` says of one frame.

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
    seconds: float = 0.0


class ParticleFilter:
    """Bootstrap particle filter (optionally annealed) over root pose and bone directions.

    Parameters
    ----------
    prior : MotionPrior
        Fitted prior over the next bone directions (``sample``).
    likelihood : object
        ``log_likelihood(joints (N,15,3), uv (C,15,2), visible (C,15), confidence=None,
        temperature=1.0) -> (N,)``, e.g. :class:`observations.keypoints.KeypointLikelihood`.
    body : BodyModel
        The tracked subject's bone lengths.
    n_particles : int
    resampling : str
        A scheme of :data:`tracker.filter.resampling.SCHEMES`.
    ess_threshold : float
        Resample when ESS < ``ess_threshold * n_particles``.
    anneal_layers : int
        Annealing layers per frame (0: plain bootstrap filter).
    anneal_target : float
        ESS/N each layer aims for.
    anneal_decay : float
        Factor by which the re-diffusion noise shrinks per layer.
    anneal_sigma : float
        Re-diffusion noise of the bone directions at the first layer (radians).
    root_model : ConstantVelocityRoot or None
        Root dynamics; required unless the true root is given to :meth:`run`.
    proposal : {"bootstrap", "partitioned"}
        Weight whole particles, or each group of bones by its own keypoints (module
        docstring).  ``"partitioned"`` needs a likelihood with ``per_keypoint`` and does
        not combine with annealing.
    moves : int
        Metropolis-Hastings sweeps per frame after the weighting and resampling
        (resample-move, see :meth:`_move`); 0: none.  Needs a prior with ``log_prob``
        and a likelihood with ``per_keypoint``.
    move_acceptance : float
        Acceptance rate the random-walk step of every bone is adapted to, frame by frame
        (the steps start at ``anneal_sigma``).
    root_proposal : DetectionRootProposal or None
        Draws the next root from a mixture of ``root_model`` and the root observed in the
        detections (:mod:`tracker.filter.root_proposal`), with ``p / q`` in the weights; None:
        the root model alone proposes.  Its root model is the filter's.
    reseeder : DetectionReseeder or None
        Watches for a lost track and re-seeds part of the particles from the frame's
        triangulated pose (:mod:`tracker.filter.recovery`); frames marked ``reseeded``.
    """

    def __init__(
        self,
        prior,
        likelihood,
        body: BodyModel,
        n_particles: int = 500,
        resampling: str = "systematic",
        ess_threshold: float = 0.5,
        anneal_layers: int = 0,
        anneal_target: float = 0.5,
        anneal_decay: float = 0.5,
        anneal_sigma: float = 0.02,
        root_model: ConstantVelocityRoot | None = None,
        proposal: str = "bootstrap",
        moves: int = 0,
        move_acceptance: float = 0.3,
        root_proposal=None,
        reseeder=None,
    ) -> None:
        if int(n_particles) < 1:
            raise ValueError(f"n_particles must be at least 1, got {n_particles}")
        from tracker.resources import check_memory

        check_memory(n_particles, len(getattr(likelihood, "rig", None) or ()) or 4)
        if resampling not in resampling_schemes():
            raise ValueError(f"unknown resampling scheme {resampling!r}; "
                             f"choose from {sorted(resampling_schemes())}")
        if not 0.0 <= ess_threshold <= 1.0:
            raise ValueError(f"ess_threshold must be in [0, 1], got {ess_threshold}")
        if int(anneal_layers) < 0:
            raise ValueError(f"anneal_layers must be >= 0, got {anneal_layers}")
        if proposal not in PROPOSALS:
            raise ValueError(f"unknown proposal {proposal!r}; choose from {list(PROPOSALS)}")
        if proposal == "partitioned":
            if int(anneal_layers) > 0:
                raise ValueError("the partitioned proposal does not combine with annealing layers")
            if not callable(getattr(likelihood, "per_keypoint", None)):
                raise ValueError("the partitioned proposal needs a likelihood with per_keypoint "
                                 "(joints, uv, visible, confidence) -> (N, C, J)")
        if int(moves) < 0:
            raise ValueError(f"moves must be >= 0, got {moves}")
        if not 0.0 < move_acceptance < 1.0:
            raise ValueError(f"move_acceptance must be in (0, 1), got {move_acceptance}")
        if int(moves) > 0:
            if not callable(getattr(prior, "log_prob", None)) or getattr(prior, "manifold_", None) is None:
                raise ValueError("moves need a fitted prior with log_prob and manifold_")
            if not callable(getattr(likelihood, "per_keypoint", None)):
                raise ValueError("moves need a likelihood with per_keypoint "
                                 "(joints, uv, visible, confidence) -> (N, C, J)")
        self.prior = prior
        self.likelihood = likelihood
        self.body = body
        self.n_particles = int(n_particles)
        self.resampling = resampling
        self.ess_threshold = ess_threshold
        self.anneal_layers = int(anneal_layers)
        self.anneal_target = anneal_target
        self.anneal_decay = anneal_decay
        self.anneal_sigma = anneal_sigma
        self.root_model = root_model
        self.proposal = proposal
        self.moves = int(moves)
        self.move_acceptance = float(move_acceptance)
        if root_proposal is not None:
            if root_model is None:
                root_model = root_proposal.root_model
            elif root_proposal.root_model is not root_model:
                raise ValueError("the root proposal must use the filter's root model")
            self.root_model = root_model
        self.root_proposal = root_proposal
        self.reseeder = reseeder
        self._stages = partition_stages()
        from tracker.body import JOINT_INDEX

        #: the joints a swivel of the body frame moves: the hips and the legs
        self._swivel_joints = np.array([JOINT_INDEX[j] for j in
                                        ("lhip", "lknee", "lankle", "rhip", "rknee", "rankle")])

    # -- pieces -------------------------------------------------------------------
    def _score(self, root: RootState, dirs, uv, vis, conf, temperature=1.0):
        joints = self.body.joints(root.rotation, root.translation, dirs)
        ll = self.likelihood.log_likelihood(joints, uv, vis, confidence=conf, temperature=temperature)
        return joints, np.asarray(ll, dtype=float)

    def _jitter(self, root: RootState, dirs, rng, bone_sigma: float, root_scale: float):
        """Gaussian noise of ``bone_sigma`` radians per tangent coordinate on the bones and
        ``root_scale`` times the root model's noise on the root."""
        m = getattr(self.prior, "manifold_", None)
        if m is not None and bone_sigma > 0:
            dirs = m.exp(bone_sigma * rng.standard_normal((dirs.shape[0], m.dim)), dirs)
        if self.root_model is not None and root_scale > 0:
            root = self.root_model.jitter(root, rng, root_scale)
        return root, dirs

    @staticmethod
    def _beta(ll: np.ndarray, target: float) -> float:
        """Largest ``beta`` in (0, 1] with ESS(beta * ll) / N >= target (bisection)."""
        n = ll.size

        def ess(b):
            return resampling.effective_sample_size(b * ll) / n

        if ess(1.0) >= target:
            return 1.0
        lo, hi = 0.0, 1.0
        for _ in range(30):
            mid = 0.5 * (lo + hi)
            if ess(mid) >= target:
                lo = mid
            else:
                hi = mid
        return max(lo, 1e-12)

    def _bootstrap(self, root: RootState, dirs, last, logw, uv, vis, conf, rng, fixed_root, prev_est,
                   corr=None):
        """One frame of whole-body weighting, after any annealing layers; resampling when
        the ESS falls below the threshold.

        ``fixed_root`` (the true root, or None) replaces the root after every re-diffusion;
        ``prev_est`` stands in for an estimate that is not finite; ``last`` holds every
        particle's bone directions of the two frames before, ``(N, B, 6)``, and is
        resampled with it (an
        annealing layer's re-diffusion moves ``dirs`` only, so it counts as part of the
        step).  ``corr`` (``(N,)`` or None) is the log ``p / q`` of a root proposal
        (:mod:`tracker.filter.root_proposal`): it multiplies the weights, and the log-evidence
        increment is ``log sum_i W_i (p_i / q_i) l_i`` with the normalised previous weights
        ``W``.  Returns ``root``, ``dirs``, ``last``, ``logw`` and a dict like
        :meth:`_partitioned`'s, whose ``joints`` and ``weights`` are the scored particles
        before resampling.
        """
        n = len(dirs)
        corr = np.zeros(n) if corr is None else corr
        joints, ll = self._score(root, dirs, uv, vis, conf)
        for layer in range(self.anneal_layers):
            if not np.any(np.isfinite(ll)):
                break
            beta = self._beta(np.where(np.isfinite(ll), ll, -np.inf), self.anneal_target)
            if beta >= 1.0 and layer > 0:
                break
            w, _ = resampling.normalise_log_weights(beta * ll + corr)
            corr = np.zeros(n)
            idx = resampling.resample(w, rng, self.resampling)
            root, dirs, last = root.take(idx), dirs[idx], last[idx]
            shrink = self.anneal_decay ** layer
            root, dirs = self._jitter(root, dirs, rng, self.anneal_sigma * shrink, shrink)
            if fixed_root is not None:
                root = fixed_root
            logw = np.full(n, -np.log(n))
            joints, ll = self._score(root, dirs, uv, vis, conf)
        base = logw + corr
        new = base + ll
        degenerate = resampling.is_degenerate(new)
        log_ev = 0.0
        if degenerate:
            w, _ = resampling.normalise_log_weights(base)
        else:
            log_ev = float(logsumexp(new) - logsumexp(logw))
            w, log_norm = resampling.normalise_log_weights(new)
            # the normalised log-weights themselves, not log(w): a particle far below the
            # best (w underflowing to 0) keeps its true log-weight and cannot take the
            # weight back at a later frame that favours it
            logw = np.where(np.isnan(new), -np.inf, new) - log_norm
        est = np.einsum("n,njd->jd", w, joints)
        if not np.all(np.isfinite(est)):
            est = prev_est if prev_est is not None else joints[0]
        ess = 1.0 / float(np.sum(w * w))
        f = dict(estimate=est, best=joints[int(np.argmax(w))], ess=ess, log_evidence=log_ev,
                 degenerate=degenerate, joints=joints, weights=w, resampled=ess < self.ess_threshold * n)
        if f["resampled"]:
            idx = resampling.resample(w, rng, self.resampling)
            root, dirs, last = root.take(idx), dirs[idx], last[idx]
            logw = np.full(n, -np.log(n))
        return root, dirs, last, logw, f

    def _partitioned(self, root: RootState, dirs, last, logw, uv, vis, conf, rng, corr=None):
        """One frame of partitioned weighting and resampling (module docstring).

        ``last`` holds every particle's bone directions of the two frames before,
        ``(N, B, 6)``; they move with the particle's bones.  ``corr`` is a root
        proposal's log ``p / q`` (as in :meth:`_bootstrap`): it enters the torso stage,
        the stage that resamples whole particles.  Returns the resampled
        ``root``, ``dirs`` and ``last``, and a dict with ``estimate``, ``best``, ``ess``,
        ``log_evidence``, ``degenerate``, and the proposals ``joints`` with their
        whole-body ``weights`` (for logging).
        """
        n = len(dirs)
        uniform = np.full(n, -np.log(n))
        base = logw if corr is None else logw + corr
        est = np.empty((self.body.lengths.size + 1, 3))
        best_dirs = np.empty(dirs.shape[1:])
        group_ess, log_ev, seen = [], 0.0, False
        for k, stage in enumerate(self._stages):
            if k == 0:
                joints = self.body.joints(root.rotation, root.translation, dirs)
                terms = self.likelihood.per_keypoint(joints, uv, vis, confidence=conf).sum(axis=1)
                whole = base + terms.sum(axis=1)
                whole = base if resampling.is_degenerate(whole) else whole
                proposals = joints, resampling.normalise_log_weights(whole)[0]
            elif k > 1:  # the first stage moved whole particles: the second's scores stay valid
                joints = self.body.joints(root.rotation, root.translation, dirs)
                js = np.concatenate([j for _, _, j in stage])
                terms[:, js] = self.likelihood.per_keypoint(joints, uv, vis, confidence=conf,
                                                            select=js).sum(axis=1)
            prev = base if k == 0 else uniform
            norm = logw if k == 0 else uniform    # the previous weights the evidence is relative to
            moved, moved_last = (dirs.copy(), last.copy()) if k else (dirs, last)
            for _, bones, js in stage:
                part = terms[:, js].sum(axis=1)
                new = prev + part
                usable = not resampling.is_degenerate(new)
                seen |= usable and bool(np.any(part != 0))
                if usable:
                    log_ev += float(logsumexp(new) - logsumexp(norm))
                    w, _ = resampling.normalise_log_weights(new)
                    group_ess.append(1.0 / float(np.sum(w * w)))
                else:                         # a NaN or -inf everywhere: keep the weights
                    w, _ = resampling.normalise_log_weights(prev)
                est[js] = np.einsum("n,njd->jd", w, joints[:, js])
                best = int(np.argmax(w))
                best_dirs[bones] = dirs[best, bones]
                # equal scores (nothing seen, or identical particles) select nothing
                idx = resampling.resample(w, rng, self.resampling) if np.ptp(w) > 0 else np.arange(n)
                if k == 0:
                    best_root = root.take([best])
                    root, dirs, last = root.take(idx), dirs[idx], last[idx]
                    joints, terms = joints[idx], terms[idx]
                else:
                    moved[:, bones] = dirs[idx[:, None], bones]
                    moved_last[:, bones] = last[idx[:, None], bones]
            if k:
                dirs, last = moved, moved_last
        best = self.body.joints(best_root.rotation, best_root.translation, best_dirs[None])[0]
        return root, dirs, last, dict(
            estimate=est, best=best, ess=float(np.mean(group_ess)) if group_ess else 0.0,
            log_evidence=log_ev if seen else 0.0, degenerate=not seen,
            joints=proposals[0], weights=proposals[1], resampled=True)

    def _move_blocks(self) -> list[tuple]:
        """``(bones, coordinates, joints, sub-manifold)`` of every move: one bone with
        coordinates (with the bones tied to it), its reduced coordinates, the joints it
        displaces, and the product of its bones alone (whose coordinates are those)."""
        from priors.factored import bone_groups

        m = self.prior.manifold_
        blocks = []
        for bones in bone_groups(m):
            js = np.unique(np.concatenate([SUBTREE_JOINTS[b] for b in bones]))
            blocks.append((np.asarray(bones), m.coordinates_of(bones), js, m.sub_product(bones)))
        return blocks

    def _own_factors(self, blocks: list[tuple]) -> bool:
        """Whether every move's prior factors read no bone another move changes, so that
        each move's factors can be kept from move to move instead of recomputed."""
        from priors.base import has_parts

        span = getattr(self.prior, "factor_bones", None)
        if not (has_parts(self.prior) and callable(span)):
            return False
        for i, (bones, *_) in enumerate(blocks):
            others = [b for j, (b, *_) in enumerate(blocks) if j != i]
            if others and np.intersect1d(np.asarray(span(bones), dtype=int), np.concatenate(others)).size:
                return False
        return True

    def _prepare_moves(self) -> None:
        """The moves' blocks (:meth:`_move_blocks`) and whether their factors are their own."""
        self._blocks = self._move_blocks()
        self._own = self._own_factors(self._blocks)

    def _prior_parts(self, dirs, last, bones=None) -> np.ndarray:
        """The prior's factors of ``dirs`` that involve ``bones`` (:func:`priors.base.log_prob_parts`)."""
        from priors.base import log_prob_parts

        return log_prob_parts(self.prior, last[..., :3], dirs, bones, previous=last[..., 3:])

    def _move(self, root: RootState, dirs, last, uv, vis, conf, rng, steps, fixed_root=False):
        """Metropolis-Hastings moves of the bone directions (resample-move; Gilks and
        Berzuini, JRSS B 2001).

        Particle ``i``'s directions ``x`` are moved by a kernel that leaves
        ``p(z_t | x) p(x | x_{t-1}^i [, x_{t-2}^i])`` invariant, the target the filter's
        weights already stand for, so the weights stay as they are and the particles
        spread over the posterior instead of sitting on the few values resampling copied.
        One sweep moves every bone with coordinates in turn (outward from the torso): a
        random walk ``exp_x(s_b e)``, ``e`` standard normal on the bone's reduced
        coordinates (symmetric: the sphere's exp map of an isotropic tangent Gaussian),
        accepted with probability ``min(1, ratio)`` of likelihood times prior.  Only the
        keypoints below the bone change, so only those are rescored, and a prior with the
        local form of :mod:`priors.base` (a product over bones, or momentum on one) only
        evaluates the bone's factors at the candidate (its factors at the current
        directions are kept from move to move when no other move's bones enter them,
        else recomputed); any other prior is evaluated whole, so the kernel is exact for
        every prior.  The directions are the filter's own, so the prior does not
        re-validate them (:func:`priors.manifold.assume_valid`).  A tracked root (not
        ``fixed_root``, with a root model) is moved first in every sweep
        (:meth:`_move_root`); a given root stays fixed.
        ``steps`` (one per move, radians; :attr:`anneal_sigma` at the first frame) is
        adapted in place after the frame towards :attr:`move_acceptance`, multiplied by
        ``exp(rate - target)``: the kernel is fixed within a frame and chosen from
        earlier frames only.

        Returns the moved ``root`` and ``dirs``, their joints, their whole-body
        log-likelihoods and the acceptance rate of every bone's move.
        """
        n = len(dirs)
        joints = self.body.joints(root.rotation, root.translation, dirs)
        terms = self.likelihood.per_keypoint(joints, uv, vis, confidence=conf).sum(axis=1)   # (N, J)
        from priors.base import combine_parts, has_parts

        local = has_parts(self.prior)
        parts = self._prior_parts(dirs, last)
        lp = combine_parts(self.prior, parts)
        dirs = dirs.copy()
        accepted = np.zeros(len(self._blocks))
        move_root = self.root_model is not None and root.previous is not None and not fixed_root
        root_accepted = np.zeros(3)
        with assume_valid():            # every direction here is made unit length by the filter
            own = [self._prior_parts(dirs, last, b) for b, *_ in self._blocks] if self._own else None
            for _ in range(self.moves):
                if move_root:
                    for part in (0, 1):
                        root, joints, terms, ok = self._move_root(root, joints, terms, uv, vis, conf, rng, part)
                        root_accepted[part] += np.mean(ok)
                    root, dirs, joints, terms, lp, parts, ok = self._move_swivel(
                        root, dirs, last, joints, terms, lp, parts, uv, vis, conf, rng)
                    root_accepted[2] += np.mean(ok)
                    if own and ok.any():
                        for i, (b, *_) in enumerate(self._blocks):
                            own[i][ok] = self._prior_parts(dirs[ok], last[ok], b)
                for i, (bones, cols, js, sub) in enumerate(self._blocks):
                    cand = dirs.copy()
                    cand[:, bones] = sub.exp(steps[i] * rng.standard_normal((n, cols.size)), dirs[:, bones])
                    cj = self.body.moved_joints(root.rotation, joints, dirs, cand, bones)
                    ct = self.likelihood.per_keypoint(cj, uv, vis, confidence=conf, select=js).sum(axis=1)
                    if local:
                        new = self._prior_parts(cand, last, bones)
                        cparts = parts - (own[i] if own else self._prior_parts(dirs, last, bones)) + new
                    else:
                        cparts = self._prior_parts(cand, last)
                    clp = combine_parts(self.prior, cparts)
                    log_a = np.nan_to_num(ct.sum(axis=1) - terms[:, js].sum(axis=1) + clp - lp, nan=-np.inf)
                    ok = np.log(rng.random(n)) < log_a
                    dirs[ok], joints[ok], lp[ok], parts[ok] = cand[ok], cj[ok], clp[ok], cparts[ok]
                    terms[np.ix_(ok, js)] = ct[ok]
                    if own:
                        own[i][ok] = new[ok]
                    accepted[i] += np.mean(ok)
        rate = accepted / self.moves
        steps *= np.exp(rate - self.move_acceptance)
        np.clip(steps, 1e-4, 0.5, out=steps)
        if move_root:
            self._root_step *= np.exp(root_accepted / self.moves - self.move_acceptance)
            np.clip(self._root_step, 1e-2, 1e2, out=self._root_step)
        return root, dirs, joints, terms.sum(axis=1), rate

    def _move_swivel(self, root: RootState, dirs, last, joints, terms, lp, parts, uv, vis, conf, rng):
        """One Metropolis-Hastings move that turns every particle's body frame about its
        spine and turns its bones back, so that only the hips swing.

        The body frame is fixed by the hips and the neck; the hips are the loosest
        keypoints, so the turn of the frame about the spine is the least certain part of
        the root, and a frame turned by ``theta`` with every bone direction turned back by
        ``-theta`` (all but the hips and the spine, which the frame fixes) leaves every
        joint in place but the hips and the legs hanging from them.  The plain root move
        turns the whole body and is refused by the limbs' keypoints; this one moves along
        the ridge of the likelihood, where the prior (the limbs' directions in the body
        frame and their velocities) decides.  ``theta ~ N(0, s^2)``, ``s =
        _root_step[2] * sigma_rotation`` of the root model.  The map is its own inverse at
        ``-theta`` and preserves the measure of the bone directions (rotations of each
        sphere) and the Haar measure of the rotation; in the rotation-vector coordinates
        ``omega`` of the root model the Jacobian is ``h(omega) / h(omega')`` with the Haar
        density ``h(w) = 2 (1 - cos|w|) / |w|^2``, which enters the acceptance.
        """
        from tracker.body import BONE_INDEX

        n = len(dirs)
        rm, prev = self.root_model, root.previous
        theta = self._root_step[2] * rm.sigma_rotation_ * rng.standard_normal(n)
        c, s_ = np.cos(theta), np.sin(theta)
        turn = np.zeros((n, 3, 3))
        turn[:, 0, 0], turn[:, 0, 2], turn[:, 1, 1], turn[:, 2, 0], turn[:, 2, 2] = c, s_, 1.0, -s_, c
        rot = np.einsum("nij,njk->nik", root.rotation, turn)               # R' = R Ry(theta)
        om = rotvec_between(prev.rotation, rot)
        cand = RootState(rot, root.translation, om, root.velocity, prev)
        keep = [BONE_INDEX["lhip"], BONE_INDEX["rhip"], BONE_INDEX["spine"]]
        cdirs = np.einsum("nji,nbj->nbi", turn, dirs)                      # Ry(theta)^T d
        cdirs[:, keep] = dirs[:, keep]
        cj = self.body.joints(rot, root.translation, cdirs)
        js = self._swivel_joints
        ct = self.likelihood.per_keypoint(cj, uv, vis, confidence=conf, select=js).sum(axis=1)
        from priors.base import combine_parts

        cparts = self._prior_parts(cdirs, last)
        clp = combine_parts(self.prior, cparts)

        def log_haar(w):
            a = np.linalg.norm(w, axis=-1)
            return np.log(np.where(a > 1e-8, 2.0 * (1.0 - np.cos(a)) / np.maximum(a, 1e-8) ** 2, 1.0))

        log_a = (ct.sum(axis=1) - terms[:, js].sum(axis=1) + clp - lp + rm.log_transition(prev, cand)
                 - rm.log_transition(prev, root) + log_haar(root.omega) - log_haar(om))
        ok = np.log(rng.random(n)) < np.nan_to_num(log_a, nan=-np.inf)
        new = RootState(np.where(ok[:, None, None], rot, root.rotation), root.translation,
                        np.where(ok[:, None], om, root.omega), root.velocity, prev)
        dirs = np.where(ok[:, None, None], cdirs, dirs)
        joints = np.where(ok[:, None, None], cj, joints)
        terms = terms.copy()
        terms[np.ix_(ok, js)] = ct[ok]
        return (new, dirs, joints, terms, np.where(ok, clp, lp), np.where(ok[:, None], cparts, parts), ok)

    def _move_root(self, root: RootState, joints, terms, uv, vis, conf, rng, part: int):
        """One Metropolis-Hastings move of every particle's root, the bone directions kept.

        A random walk on one of the root model's own variables (``part`` 0: the
        translation; 1: the per-frame rotation vector ``omega``, the rotation being
        ``Exp(omega) R_{t-1}``; the velocity follows as ``t - t_{t-1}``), of
        ``_root_step[part]`` times the model's noise, accepted by the whole-body
        likelihood times the root model's transition density
        (:meth:`tracker.filter.root.ConstantVelocityRoot.log_transition`) from the particle's
        own previous root: the target the weights stand for is left invariant.  The two
        parts are moved in turn with steps adapted on their own (a translation and a
        turn of the body are constrained by the keypoints very differently).  Every
        keypoint depends on the root, so all are rescored.  Returns the moved root,
        joints, per-keypoint terms and the accepted mask.
        """
        from scipy.spatial.transform import Rotation

        n = len(joints)
        rm, prev = self.root_model, root.previous
        s = self._root_step[part]
        if part == 0:
            dt, om = s * rm.sigma_translation_ * rng.standard_normal((n, 3)), root.omega
        else:
            dt, om = np.zeros((n, 3)), root.omega + s * rm.sigma_rotation_ * rng.standard_normal((n, 3))
        rot = Rotation.from_rotvec(om).as_matrix() @ prev.rotation
        cand = RootState(rot, root.translation + dt, om, root.velocity + dt, prev)
        # joints move rigidly with the root: x' = R' R^T (x - t) + t'
        rel = np.einsum("nij,nkj->nik", rot, root.rotation)
        cj = np.einsum("nij,nkj->nki", rel, joints - root.translation[:, None]) + cand.translation[:, None]
        ct = self.likelihood.per_keypoint(cj, uv, vis, confidence=conf).sum(axis=1)
        log_a = (ct.sum(axis=1) - terms.sum(axis=1) + rm.log_transition(prev, cand)
                 - rm.log_transition(prev, root))
        ok = np.log(rng.random(n)) < np.nan_to_num(log_a, nan=-np.inf)
        new = RootState(np.where(ok[:, None, None], cand.rotation, root.rotation),
                        np.where(ok[:, None], cand.translation, root.translation),
                        np.where(ok[:, None], cand.omega, root.omega),
                        np.where(ok[:, None], cand.velocity, root.velocity), prev)
        joints = np.where(ok[:, None, None], cj, joints)
        terms = np.where(ok[:, None], ct, terms)
        return new, joints, terms, ok

    def _reseed(self, root: RootState, dirs, last, pose, rng):
        """A share of the particles (``reseeder.fraction``, drawn at random) replaced by
        ``pose`` (rotation, translation, directions) with the cloud's mean velocities, at
        rest for a second-order prior (:mod:`tracker.filter.recovery`)."""
        n = len(dirs)
        m = max(1, int(round(self.reseeder.fraction * n)))
        idx = rng.choice(n, size=m, replace=False)
        rot, trans, d = pose
        root = RootState(root.rotation.copy(), root.translation.copy(), root.omega.copy(), root.velocity.copy(),
                         root.previous)
        root.rotation[idx], root.translation[idx] = rot, trans
        root.omega[idx], root.velocity[idx] = root.omega.mean(axis=0), root.velocity.mean(axis=0)
        dirs, last = dirs.copy(), last.copy()
        dirs[idx] = d
        last[idx] = np.concatenate([d, d], axis=-1)
        return root, dirs, last

    # -- the run ------------------------------------------------------------------
    def start(
        self,
        init: InitialState,
        rng: np.random.Generator,
        init_noise: float = 0.0,
        keep_history: bool = False,
        n_frames: int | None = None,
    ) -> FilterState:
        """The state of a track before its first frame, for :meth:`step`.

        Parameters
        ----------
        init : InitialState
            State at frame 0.
        rng : numpy.random.Generator
            The track's random stream; :meth:`step` draws from the same one.
        init_noise : float
            Spread of the initial particles (as in :meth:`run`).
        keep_history : bool
            Keep every frame's final particles in ``state.history``; needs ``n_frames``.
        n_frames : int, optional
            Frames the track will have (only for ``keep_history``).
        """
        if keep_history and (n_frames is None or int(n_frames) < 1):
            raise ValueError("keep_history: the particle history needs n_frames, the length of the track")
        n = self.n_particles
        root = RootState.repeat(init.rotation, init.translation, n, init.omega, init.velocity)
        dirs = np.repeat(np.asarray(init.directions, float)[None], n, axis=0)
        if init_noise > 0:
            root, dirs = self._jitter(root, dirs, rng, init_noise, 1.0)
        # the directions of the two frames before, side by side: a second-order prior starts at rest
        last = np.concatenate([dirs, dirs], axis=-1)
        steps = root_step = None
        if self.moves:
            self._prepare_moves()
            steps = np.full(len(self._blocks), self.anneal_sigma)
            root_step = np.array([1.0, 1.0, 5.0])
        history = ParticleHistory.empty(int(n_frames), n, dirs.shape[1]) if keep_history else None
        return FilterState(rng=rng, root=root, dirs=dirs, last=last, logw=np.full(n, -np.log(n)), steps=steps,
                           root_step=root_step, history=history)

    def step(
        self,
        state: FilterState,
        uv: np.ndarray,
        visible: np.ndarray,
        confidence: np.ndarray | None = None,
        root: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> FrameRecord:
        """Track one more frame: propagate, weight, resample, move (module docstring).

        ``state`` (from :meth:`start`) is advanced in place; :meth:`run` is :meth:`start`
        and one call of this per frame, so stepping gives the same numbers as a run.

        Parameters
        ----------
        state : FilterState
        uv : (C, 15, 2)
            The frame's keypoints in pixels.
        visible : (C, 15) bool
        confidence : (C, 15), optional
        root : (rotation (3, 3), translation (3,)), optional
            The true root of this frame ("known root"; :meth:`run`'s ``root_truth``).

        Returns
        -------
        FrameRecord
            The frame's estimate, spread, ESS, log-evidence increment and flags.
        """
        uv = np.asarray(uv, dtype=float)
        vis = np.asarray(visible, dtype=bool)
        if uv.ndim != 3 or uv.shape[1:] != (15, 2) or vis.shape != uv.shape[:2]:
            raise ValueError(f"a frame's keypoints must be uv (C, 15, 2) with visible (C, 15); got "
                             f"{uv.shape} and {vis.shape}")
        if root is None and self.root_model is None:
            raise ValueError("give a root_model to the filter, or the true root (root_truth)")
        if state.history is not None and state.frame >= len(state.history.weights):
            raise ValueError(f"the particle history was started for {len(state.history.weights)} frames")
        t0 = time.perf_counter()
        k, n, rng = state.frame, self.n_particles, state.rng
        dirs, last, logw = state.dirs, state.last, state.logw
        root_state = state.root
        c = confidence
        if k > 0:
            new = (self.prior.sample(dirs, rng, previous=last[..., :3]) if getattr(self.prior, "order", 1) == 2
                   else self.prior.sample(dirs, rng))
            last, dirs = np.concatenate([dirs, last[..., :3]], axis=-1), new
        corr = None
        root_observed = False
        if root is not None:
            root_state = RootState.repeat(np.asarray(root[0], float), np.asarray(root[1], float), n)
        elif k > 0 and self.root_proposal is not None:
            root_state, corr, root_observed = self.root_proposal.propose(
                root_state, rng, uv, vis, c, dirs, self.body.lengths)
        elif k > 0 and self.root_model is not None:
            root_state = self.root_model.sample(root_state, rng)
        if self.proposal == "partitioned":
            root_state, dirs, last, f = self._partitioned(root_state, dirs, last, logw, uv, vis, c, rng, corr)
            logw = np.full(n, -np.log(n))
        else:
            fixed = root_state if root is not None else None
            root_state, dirs, last, logw, f = self._bootstrap(root_state, dirs, last, logw, uv, vis, c, rng, fixed,
                                                              state.prev_est, corr)
        acceptance = None
        if self.moves and k > 0:
            self._root_step = state.root_step        # adapted in place by the moves
            root_state, dirs, joints, ll, acceptance = self._move(
                root_state, dirs, last, uv, vis, c, rng, state.steps, fixed_root=root is not None)
            w, _ = resampling.normalise_log_weights(logw)
            f["estimate"] = np.einsum("n,njd->jd", w, joints)
            post = np.where(np.isfinite(ll), logw + ll, -np.inf)
            f["best"] = joints[int(np.argmax(post))]
        if self.moves and k > 0:
            cloud, cw = joints, w
        elif self.proposal == "partitioned":
            cloud, cw = self.body.joints(root_state.rotation, root_state.translation, dirs), np.full(n, 1.0 / n)
        else:
            cloud, cw = f["joints"], f["weights"]
        spread = _spread(cloud, cw, f["estimate"])
        reseeded, reprojection = False, float("nan")
        if self.reseeder is not None:
            lost = self.reseeder.lost(f["estimate"], uv, vis)
            reprojection = self.reseeder.last_error_px
            pose = self.reseeder.pose(f["estimate"], uv, vis, c) if lost else None
            if pose is not None:
                root_state, dirs, last = self._reseed(root_state, dirs, last, pose, rng)
                logw = np.full(n, -np.log(n))
                reseeded = True
        if state.history is not None:    # the state after the frame (resampled, moved) and its weights
            final = (joints if self.moves and k > 0
                     else self.body.joints(root_state.rotation, root_state.translation, dirs))
            state.history.record(k, root_state, dirs, last[..., :3], final,
                                 resampling.normalise_log_weights(logw)[0])
        state.root, state.dirs, state.last, state.logw = root_state, dirs, last, logw
        state.n_resamples += int(f["resampled"])
        state.prev_est = f["estimate"]
        state.frame = k + 1
        return FrameRecord(frame=k, estimate=f["estimate"], best=f["best"], ess=f["ess"],
                           log_evidence=f["log_evidence"], degenerate=f["degenerate"], spread=spread,
                           acceptance=acceptance, root_observed=bool(root_observed), reseeded=reseeded,
                           reprojection_px=reprojection, resampled=bool(f["resampled"]),
                           particles=f["joints"], weights=f["weights"], seconds=time.perf_counter() - t0)

    def result(self, state: FilterState, records: list[FrameRecord]) -> TrackResult:
        """The :class:`TrackResult` of a track's frames (``records``, in order, the
        returns of :meth:`step` on ``state``)."""
        n_frames = len(records)
        out = dict(
            estimates=np.empty((n_frames, 15, 3)), best=np.empty((n_frames, 15, 3)),
            ess=np.empty(n_frames), log_evidence=np.zeros(n_frames),
            degenerate=np.zeros(n_frames, dtype=bool), seconds=np.empty(n_frames),
            acceptance=np.full((n_frames, len(self._blocks) if self.moves else 0), np.nan),
            root_observed=np.zeros(n_frames, dtype=bool), spread=np.empty((n_frames, 15)),
            reseeded=np.zeros(n_frames, dtype=bool), reprojection_px=np.full(n_frames, np.nan),
        )
        for k, r in enumerate(records):
            out["estimates"][k], out["best"][k], out["spread"][k] = r.estimate, r.best, r.spread
            out["ess"][k], out["log_evidence"][k], out["degenerate"][k] = r.ess, r.log_evidence, r.degenerate
            out["seconds"][k], out["root_observed"][k], out["reseeded"][k] = r.seconds, r.root_observed, r.reseeded
            out["reprojection_px"][k] = r.reprojection_px
            if r.acceptance is not None:
                out["acceptance"][k] = r.acceptance
        return TrackResult(n_resamples=state.n_resamples, n_particles=self.n_particles, history=state.history,
                           lengths=self.body.lengths.copy(), **out)

    def run(
        self,
        keypoints,
        init: InitialState,
        rng: np.random.Generator,
        log: Callable | None = None,
        init_noise: float = 0.0,
        root_truth: tuple[np.ndarray, np.ndarray] | None = None,
        truth: np.ndarray | None = None,
        progress: Callable[[int, int], None] | None = None,
        keep_history: bool = False,
    ) -> TrackResult:
        """Track a sequence of 2D keypoints: :meth:`start`, then :meth:`step` on every frame.

        Parameters
        ----------
        keypoints : Keypoints2D-like
            ``uv (C, T, 15, 2)``, ``visible (C, T, 15)``, optional ``confidence (C, T, 15)``.
        init : InitialState
            State at frame 0.
        rng : numpy.random.Generator
        log : callable, optional
            ``log(frame, estimate=..., particles=..., weights=..., ess=..., log_evidence=...)``
            after every frame (e.g. a :class:`tracker.viz.rerun.RerunLogger` adapter).
        init_noise : float
            Spread of the initial particles: radians per tangent coordinate on the bones,
            and one step of the root model's noise on the root when it is nonzero.
        root_truth : (rotation (T,3,3), translation (T,3)), optional
            Use the true root every frame ("known root"): a pure pose-prior comparison.
        truth : (T, 15, 3), optional
            Passed through to ``log`` only.
        progress : callable, optional
            ``progress(frame, n_frames)``.
        keep_history : bool
            Keep every frame's final particles (``TrackResult.history``, a
            :class:`ParticleHistory`) for a smoother (:mod:`tracker.filter.smoother`).
        """
        uv = np.asarray(keypoints.uv, dtype=float)
        vis = np.asarray(keypoints.visible, dtype=bool)
        conf = getattr(keypoints, "confidence", None)
        if uv.ndim != 4 or uv.shape[2:] != (15, 2) or vis.shape != uv.shape[:3]:
            raise ValueError(f"keypoints must be uv (C, T, 15, 2) with visible (C, T, 15); got "
                             f"{uv.shape} and {vis.shape}")
        n_frames = uv.shape[1]
        if n_frames < 2:
            raise ValueError(f"a sequence to track needs at least 2 frames, got {n_frames}")
        if root_truth is None and self.root_model is None:
            raise ValueError("give a root_model to the filter, or the true root (root_truth)")
        if root_truth is not None:
            rt_rot, rt_trans = (np.asarray(a, float) for a in root_truth)
            if len(rt_rot) < n_frames or len(rt_trans) < n_frames:
                raise ValueError("root_truth has fewer frames than the keypoints")
        state = self.start(init, rng, init_noise=init_noise, keep_history=keep_history, n_frames=n_frames)
        records = []
        for k in range(n_frames):
            t0 = time.perf_counter()
            r = self.step(state, uv[:, k], vis[:, k], None if conf is None else conf[:, k],
                          root=None if root_truth is None else (rt_rot[k], rt_trans[k]))
            if log is not None:
                log(k, estimate=r.estimate, particles=r.particles, weights=r.weights, ess=r.ess,
                    log_evidence=r.log_evidence, truth=None if truth is None else truth[k])
            r.particles = r.weights = None         # every frame's cloud is not kept
            r.seconds = time.perf_counter() - t0
            records.append(r)
            if progress is not None:
                progress(k + 1, n_frames)
        return self.result(state, records)


def _spread(joints: np.ndarray, weights: np.ndarray, estimate: np.ndarray) -> np.ndarray:
    """Per-joint spread ``(15,)``: ``sqrt(sum_i w_i |x_ij - estimate_j|^2)`` (metres)."""
    d = joints - estimate[None]
    s = np.einsum("n,nj->j", weights, np.einsum("njd,njd->nj", d, d))
    return np.sqrt(np.where(np.isfinite(s), s, np.nan))


def resampling_schemes() -> dict:
    """The registered resampling schemes (name -> function)."""
    return resampling.SCHEMES
