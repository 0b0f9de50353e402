"""Particle filter for 3D pose tracking with a pluggable motion prior.

A particle is a root pose (rotation, translation and their velocities, see
:mod:`tracker.filter.root`) plus one direction per bone in the body frame, with the
directions of the frames before (:class:`tracker.filter.state.ParticleState`).  The
filter is a model and an algorithm.  The model (:class:`tracker.filter.model.PoseModel`)
is the motion prior ``p(x_t | x_{t-1} [, x_{t-2}])`` (``prior.sample``; a second-order
prior, ``prior.order == 2`` such as :class:`priors.momentum.MomentumPrior`, also gets
each particle's directions of the frame before, starting at rest), the root model
``p(r_t | r_{t-1})`` (or the true root, given), the body model that places the joints
``(N, 15, 3)``, and the keypoint likelihood ``l_i = log p(z_t | joints_i)``.  Every frame
the algorithm

1. proposes and weights the particles (:mod:`tracker.filter.proposals`): the bootstrap
   proposal draws from the model and weights by the likelihood, ``log w_i += l_i``, the
   log-evidence increment being ``log sum_i W_i exp(l_i)`` with the normalised previous
   weights ``W``; the root may be drawn near the root seen in the detections with ``p /
   q`` in the weights (``root_proposal``), the frame refined by annealing layers
   (``anneal_layers``), or the body weighted and resampled group by group outward from
   the torso (``proposal="partitioned"``);
2. takes the estimate, the weighted mean of the particles' joints (and the best particle);
3. resamples when the effective sample size ``1 / sum W_i^2`` falls below
   ``ess_threshold * N`` (systematic by default, :mod:`tracker.filter.resampling`;
   the partitioned proposal ends every frame resampled);
4. with ``moves > 0``, rejuvenates every particle by Metropolis-Hastings sweeps that
   leave its target invariant (resample-move, :mod:`tracker.filter.moves`); the estimate
   is then the weighted mean of the moved particles;
5. with a ``reseeder``, re-seeds part of the cloud from the detections when the track is
   lost (:mod:`tracker.filter.recovery`).

The bootstrap filter's proposal is the prior, which is exactly what makes the prior
matter; with moves the prior acts beyond proposing, as every move is accepted by
likelihood times prior density.

**Stepping.**  :meth:`ParticleFilter.start` makes the state of a track before its first
frame (:class:`FilterState`) and :meth:`ParticleFilter.step` tracks one more frame with
it, returning that frame's :class:`FrameRecord`; :meth:`ParticleFilter.run` is exactly
that loop over a sequence, so a stream of frames tracked one by one gives the numbers of
a run over the same frames.

**Degenerate frames.**  If every new log-weight is zero, NaN or -inf (every detection
missing or absurd), the frame keeps the previous weights, the estimate carries the
particles forward, and the frame is marked degenerate; no NaN ever reaches an estimate
(a non-finite one is replaced by the previous frame's).
"""
from __future__ import annotations

import time
from typing import Callable

import numpy as np

from priors.manifold import assume_valid
from tracker.body import BodyModel
from tracker.filter import resampling
from tracker.filter.model import Frame, Likelihood, PoseModel
from tracker.filter.moves import ResampleMove
from tracker.filter.proposals import (PROPOSALS, AnnealedProposal, BootstrapProposal, DetectionDrivenProposal,
                                      PartitionedProposal, Proposal)
from tracker.filter.records import FilterState, FrameRecord, InitialState, ParticleHistory, TrackResult
from tracker.filter.recovery import reseed
from tracker.filter.root import ConstantVelocityRoot, RootState
from tracker.filter.state import ParticleState

__all__ = ["ParticleFilter", "TrackResult", "InitialState", "ParticleHistory", "FilterState", "FrameRecord",
           "PROPOSALS"]


class ParticleFilter:
    """Particle filter over root pose and bone directions (module docstring).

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
        Annealing layers per frame (0: none; :class:`tracker.filter.proposals.AnnealedProposal`).
    anneal_target : float
        ESS/N each layer aims for.
    anneal_decay : float
        Factor by which the re-diffusion noise shrinks per layer.
    anneal_sigma : float
        Re-diffusion noise of the bone directions at the first layer (radians); also the
        first step of the bone moves.
    root_model : ConstantVelocityRoot or None
        Root dynamics; required unless the true root is given to :meth:`run`.
    proposal : {"bootstrap", "partitioned"}
        Weight whole particles, or each group of bones by its own keypoints
        (:class:`tracker.filter.proposals.PartitionedProposal`).  ``"partitioned"`` needs a
        likelihood with ``per_keypoint`` and does not combine with annealing.
    moves : int
        Metropolis-Hastings sweeps per frame after the weighting and resampling
        (resample-move, :class:`tracker.filter.moves.ResampleMove`); 0: none.  Needs a
        prior with ``log_prob`` and a likelihood with ``per_keypoint``.
    move_acceptance : float
        Acceptance rate the random-walk step of every move is adapted to, frame by frame
        (the bone steps start at ``anneal_sigma``).
    root_proposal : DetectionRootProposal, LaplaceRootProposal, "laplace" or None
        Draws the next root from a mixture of ``root_model`` and the root observed in the
        detections (:mod:`tracker.filter.root_proposal`), or of ``root_model`` and the
        Laplace approximation of each particle's translation posterior
        (:mod:`tracker.filter.laplace`; ``"laplace"``: its defaults, with the filter's
        likelihood and root model), with ``p / q`` in the weights
        (:class:`tracker.filter.proposals.DetectionDrivenProposal`); None: the root model
        alone proposes.  Its root model is the filter's.
    reseeder : DetectionReseeder or None
        Watches for a lost track and re-seeds part of the particles from the frame's
        triangulated pose (:mod:`tracker.filter.recovery`); frames marked ``reseeded``.

    Attributes
    ----------
    model : PoseModel
        Prior, likelihood, body and root model.
    proposer : Proposal
        The proposal object that proposes and weights every frame.
    mover : ResampleMove or None
        The moves (None without).
    """

    def __init__(
        self,
        prior,
        likelihood: Likelihood,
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
        model = PoseModel(prior, likelihood, body, root_model)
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
            if not model.has_keypoint_terms:
                raise ValueError("the partitioned proposal needs a likelihood with per_keypoint "
                                 "(joints, uv, visible, confidence) -> (N, C, J)")
        if int(moves) < 0:
            raise ValueError(f"moves must be >= 0, got {moves}")
        if not 0.0 < move_acceptance < 1.0:
            raise ValueError(f"move_acceptance must be in (0, 1), got {move_acceptance}")
        if int(moves) > 0:
            if not model.has_density:
                raise ValueError("moves need a fitted prior with log_prob and manifold_")
            if not model.has_keypoint_terms:
                raise ValueError("moves need a likelihood with per_keypoint "
                                 "(joints, uv, visible, confidence) -> (N, C, J)")
        if isinstance(root_proposal, str):
            root_proposal = _named_root_proposal(root_proposal, likelihood, root_model)
        if root_proposal is not None:
            if root_model is None:
                model.root_model = root_proposal.root_model
            elif root_proposal.root_model is not root_model:
                raise ValueError("the root proposal must use the filter's root model")
        self.model = model
        self.n_particles = int(n_particles)
        self.resampling = resampling
        self.ess_threshold = ess_threshold
        self.anneal_layers = int(anneal_layers)
        self.anneal_target = anneal_target
        self.anneal_decay = anneal_decay
        self.anneal_sigma = anneal_sigma
        self.proposal = proposal
        self.moves = int(moves)
        self.move_acceptance = float(move_acceptance)
        self.root_proposal = root_proposal
        self.reseeder = reseeder
        self.proposer: Proposal = self._make_proposal()
        self.mover = ResampleMove(model, self.moves, self.move_acceptance) if self.moves else None

    def _make_proposal(self) -> Proposal:
        """The proposal object of the settings: bootstrap or detection-driven draws,
        annealed or partitioned weighting."""
        base = (BootstrapProposal(self.model) if self.root_proposal is None
                else DetectionDrivenProposal(self.model, self.root_proposal))
        if self.proposal == "partitioned":
            return PartitionedProposal(base, self.resampling)
        if self.anneal_layers > 0:
            return AnnealedProposal(base, self.anneal_layers, self.anneal_target, self.anneal_decay,
                                    self.anneal_sigma, self.resampling)
        return base

    # -- the model's parts ------------------------------------------------------------
    @property
    def prior(self):
        """The motion prior."""
        return self.model.prior

    @property
    def likelihood(self):
        """The keypoint likelihood."""
        return self.model.likelihood

    @property
    def body(self) -> BodyModel:
        """The body model (bone lengths)."""
        return self.model.body

    @property
    def root_model(self) -> ConstantVelocityRoot | None:
        """The root model (the root proposal's when only it was given)."""
        return self.model.root_model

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
        particles = ParticleState.at_rest(root, dirs)
        if init_noise > 0:
            spread = self.model.jitter(particles, rng, init_noise, 1.0)
            particles = ParticleState.at_rest(spread.root, spread.directions)
        steps = root_step = None
        if self.moves:
            self.mover.prepare()
            steps = np.full(len(self.mover.blocks), self.anneal_sigma)
            root_step = np.array([1.0, 1.0, 5.0])
        history = ParticleHistory.empty(int(n_frames), n, dirs.shape[1]) if keep_history else None
        return FilterState(rng=rng, particles=particles, logw=np.full(n, -np.log(n)), steps=steps,
                           root_step=root_step, history=history)

    def step(
        self,
        state: FilterState,
        uv: np.ndarray,
        visible: np.ndarray,
        confidence: np.ndarray | None = None,
        root: tuple[np.ndarray, np.ndarray] | None = None,
        skeleton=None,
    ) -> FrameRecord:
        """Track one more frame: propose and weight, resample, move, re-seed (module docstring).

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
        skeleton : CausalSkeleton, optional
            Bone lengths measured as the frames come (:class:`tracker.causal_skeleton.CausalSkeleton`):
            the frame is shown to it and tracked with the lengths it gives
            (:meth:`set_lengths`), and its estimate handed back.  None: the body model's
            lengths as they are.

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
        if skeleton is not None:
            self.set_lengths(skeleton.see(uv, vis, confidence))
        k, n, rng = state.frame, self.n_particles, state.rng
        given = None if root is None else RootState.repeat(np.asarray(root[0], float), np.asarray(root[1], float), n)
        frame = Frame(uv, vis, confidence, k, given)
        weighting = self.proposer.propose(state.particles, state.logw, frame, rng)
        particles, logw = weighting.particles, weighting.log_weights
        estimate, best = weighting.estimate, weighting.best
        if not np.all(np.isfinite(estimate)):
            estimate = state.prev_est if state.prev_est is not None else weighting.joints[0]
        resampled = weighting.resampled
        if not resampled and weighting.ess < self.ess_threshold * n:
            particles = particles.take(resampling.resample(weighting.weights, rng, self.resampling))
            logw = np.full(n, -np.log(n))
            resampled = True
        acceptance = None
        moved = self.moves > 0 and k > 0
        if moved:
            with assume_valid():            # every direction here is made unit length by the filter
                particles, joints, ll, acceptance = self.mover.move(particles, frame, rng, state.steps,
                                                                    state.root_step, fixed_root=given is not None)
            w, _ = resampling.normalise_log_weights(logw)
            estimate = np.einsum("n,njd->jd", w, joints)
            post = np.where(np.isfinite(ll), logw + ll, -np.inf)
            best = joints[int(np.argmax(post))]
            cloud, cloud_weights = joints, w
        elif weighting.resampled:          # a per-group estimate: the spread of the resampled cloud
            cloud, cloud_weights = self.model.joints(particles), np.full(n, 1.0 / n)
        else:
            cloud, cloud_weights = weighting.joints, weighting.weights
        spread = _spread(cloud, cloud_weights, estimate)
        reseeded, reprojection = False, float("nan")
        if self.reseeder is not None:
            lost = self.reseeder.lost(estimate, uv, vis, confidence)
            reprojection = self.reseeder.last_error_px
            pose = self.reseeder.pose(estimate, uv, vis, confidence) if lost else None
            if pose is not None:
                particles = reseed(particles, pose, self.reseeder.fraction, rng)
                logw = np.full(n, -np.log(n))
                reseeded = True
        if state.history is not None:    # the state after the frame (resampled, moved) and its weights
            final = joints if moved else self.model.joints(particles)
            state.history.record(k, particles, final, resampling.normalise_log_weights(logw)[0])
        state.particles, state.logw = particles, logw
        state.n_resamples += int(resampled)
        state.prev_est = estimate
        state.frame = k + 1
        if skeleton is not None:
            skeleton.tracked(estimate)
        return FrameRecord(frame=k, estimate=estimate, best=best, ess=weighting.ess,
                           log_evidence=weighting.log_evidence, degenerate=weighting.degenerate, spread=spread,
                           acceptance=acceptance, root_observed=bool(weighting.observed), reseeded=reseeded,
                           reprojection_px=reprojection, resampled=bool(resampled), particles=weighting.joints,
                           weights=weighting.weights, seconds=time.perf_counter() - t0,
                           lengths=self.body.lengths.copy())

    def result(self, state: FilterState, records: list[FrameRecord]) -> TrackResult:
        """The :class:`TrackResult` of a track's frames (``records``, in order, the
        returns of :meth:`step` on ``state``)."""
        n_frames = len(records)
        out = dict(
            estimates=np.empty((n_frames, 15, 3)), best=np.empty((n_frames, 15, 3)),
            ess=np.empty(n_frames), log_evidence=np.zeros(n_frames),
            degenerate=np.zeros(n_frames, dtype=bool), seconds=np.empty(n_frames),
            acceptance=np.full((n_frames, len(self.mover.blocks) if self.moves else 0), np.nan),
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
        frame_lengths = np.array([self.body.lengths if r.lengths is None else r.lengths for r in records], float)
        return TrackResult(n_resamples=state.n_resamples, n_particles=self.n_particles, history=state.history,
                           lengths=self.body.lengths.copy(), frame_lengths=frame_lengths.reshape(n_frames, -1),
                           **out)

    def set_lengths(self, lengths) -> None:
        """Track the next frames with these bone lengths ``(14,)``, metres (the body model's
        and the reseeder's): a skeleton measured as the frames come."""
        lengths = np.array(lengths, float)
        if lengths.shape != self.body.lengths.shape or not (np.isfinite(lengths).all() and (lengths > 0).all()):
            raise ValueError(f"set_lengths: expected {self.body.lengths.shape[0]} positive bone lengths, "
                             f"got {lengths!r}")
        self.body.lengths = lengths
        if self.reseeder is not None:
            self.reseeder.lengths = lengths.copy()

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
        skeleton=None,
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
        skeleton : CausalSkeleton, optional
            Bone lengths measured as the frames come, handed to :meth:`step` with every
            frame.  None: the body model's lengths throughout.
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
                          root=None if root_truth is None else (rt_rot[k], rt_trans[k]), skeleton=skeleton)
            if log is not None:
                log(k, estimate=r.estimate, particles=r.particles, weights=r.weights, ess=r.ess,
                    log_evidence=r.log_evidence, truth=None if truth is None else truth[k])
            r.particles = r.weights = None         # every frame's cloud is not kept
            r.seconds = time.perf_counter() - t0
            records.append(r)
            if progress is not None:
                progress(k + 1, n_frames)
        return self.result(state, records)


def _named_root_proposal(name: str, likelihood, root_model: ConstantVelocityRoot | None):
    """The root proposal of a name (:data:`tracker.filter.laplace.ROOT_PROPOSALS`) with its
    defaults, on the filter's likelihood and root model."""
    from tracker.filter.laplace import ROOT_PROPOSALS, LaplaceRootProposal

    if name not in ROOT_PROPOSALS:
        raise ValueError(f"unknown root proposal {name!r}; choose from {list(ROOT_PROPOSALS)}")
    if root_model is None:
        raise ValueError(f"the {name!r} root proposal needs a root_model")
    return LaplaceRootProposal(likelihood, root_model)


def _spread(joints: np.ndarray, weights: np.ndarray, estimate: np.ndarray) -> np.ndarray:
    """Per-joint spread ``(15,)``: ``sqrt(sum_i w_i |x_ij - estimate_j|^2)`` (metres)."""
    d = joints - estimate[None]
    s = np.einsum("n,nj->j", weights, np.einsum("njd,njd->nj", d, d))
    return np.sqrt(np.where(np.isfinite(s), s, np.nan))


def resampling_schemes() -> dict:
    """The registered resampling schemes (name -> function)."""
    return resampling.SCHEMES
