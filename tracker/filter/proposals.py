"""How a particle filter proposes and weights one frame's particles.

Every proposal has one method, ``propose(particles, log_weights, frame, rng)``: it draws
the frame's particles from the previous ones (:class:`tracker.filter.state.ParticleState`,
with their normalised log-weights) and weights them by the frame's detections, returning
a :class:`Weighting`: the weighted particles, their new log-weights (including ``p / q``
where the proposal is not the model's transition), the frame's estimate, ESS and
log-evidence increment.  The filter (:class:`tracker.filter.particle.ParticleFilter`)
then resamples when the ESS is low, moves (:mod:`tracker.filter.moves`) and re-seeds.

**Bootstrap** (:class:`BootstrapProposal`).  The model's transition is the proposal: the
prior draws the next bone directions, ``x_t ~ p(. | x_{t-1} [, x_{t-2}])``, the root model
the next root (or the given root is used), and the weight is the likelihood,
``log w_i += l_i`` with ``l_i = log p(z_t | joints_i)``.  The log-evidence increment is
``log sum_i W_i exp(l_i)`` with the normalised previous weights ``W``, the estimate the
weighted mean of the particles' joints.  At the first frame the initial particles are
weighted as they are.

**Detection-driven root** (:class:`DetectionDrivenProposal`).  As the bootstrap, but the
root is drawn from a mixture of the root model and a Gaussian around the root the
detections show (:class:`tracker.filter.root_proposal.DetectionRootProposal`, or its
one-camera counterpart :class:`tracker.filter.monocular.PnPRootProposal`), or the
translation from a mixture of the root model and the Laplace approximation of each
particle's translation posterior (:class:`tracker.filter.laplace.LaplaceRootProposal`), and the
weights are multiplied by ``p / q``: ``log w_i += l_i + log p(r_i | r_{t-1}) - log q(r_i |
r_{t-1}, x_i, z_t)``.  The log-evidence increment is ``log sum_i W_i (p_i / q_i)
exp(l_i)``.

**Annealed** (:class:`AnnealedProposal`; Deutscher, Blake and Reid, CVPR 2000).  After
the draw of its base (bootstrap or detection-driven) every frame is refined by annealing
layers: layer ``m`` weights the particles by ``exp(beta_m l)`` (times the root's ``p / q``
at the first layer), with ``beta_m`` found by bisection so that ESS/N hits ``target``
(:func:`anneal_beta`), resamples, and re-diffuses them with noise that shrinks by
``decay`` per layer; the last weighting uses ``beta = 1`` from equal weights.  Annealing
trades the filter's probabilistic meaning (its log-evidence is then only a score) for
accuracy.

**Partitioned** (:class:`PartitionedProposal`; MacCormick and Isard, ECCV 2000).  A
bootstrap filter weights whole bodies, so a particle with a good left arm and a bad
right leg is lost with its bad leg.  The likelihood is a sum of per-keypoint terms, and a
keypoint depends only on the bones on its path from the root, so the body is searched
outward in stages (:data:`tracker.body.PARTITION_STAGES`).  After the base's draw,

1. the torso stage (hips and spine, with the root) weights the particles by the pelvis,
   hip and neck keypoints, times the previous weights (and the root's ``p / q``), and
   resamples whole particles;
2. every later stage holds bones one step further out (clavicles, thighs and head; then
   upper arms and shins; then forearms).  Each bone of a stage is weighted by the keypoint
   of its child joint alone and resampled on its own: the bone, with the bones below it
   and their past, is copied from the selected particle, hanging from the receiving
   particle's joint.

A prior that is a product over bones (diffusion, per-bone mixtures) proposes each bone
independently given its own direction, so recombining bones keeps its proposals exact
and the stages are sequential importance resampling over the skeleton tree; a whole-body
mixture loses the coupling between bones within one frame (not across frames: it
conditions on the whole recombined pose).  The estimate of each joint is the weighted
mean under its stage's weights, the best particle the combination of each group's best;
the reported ESS is the mean over the groups of each group's ESS, the log-evidence
increment the sum of the groups' (exact under that factorisation).  Every frame ends
resampled.

**Degenerate frames.**  If every new log-weight is zero, NaN or -inf (every detection
missing or absurd), the weights of the frame before are kept, the estimate is the
particles' mean under them, and the frame is marked degenerate.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from scipy.special import logsumexp

from tracker.filter import resampling
from tracker.filter.model import Frame, PoseModel
from tracker.filter.state import ParticleState

__all__ = ["PROPOSALS", "Proposal", "Proposed", "Weighting", "BootstrapProposal", "DetectionDrivenProposal",
           "AnnealedProposal", "PartitionedProposal", "importance_weighting", "anneal_beta"]

#: The proposals a :class:`tracker.filter.particle.ParticleFilter` is named to use
#: (annealing and the detection-driven root are settings of their own).
PROPOSALS = ("bootstrap", "partitioned")


@dataclass(eq=False)
class Proposed:
    """A frame's drawn particles, before any weighting.

    Attributes
    ----------
    particles : ParticleState
    correction : ndarray, shape (N,)
        ``log p / q`` of each draw: zero where the model's transition drew it.
    observed : bool
        The draw looked at a root seen in the frame's detections.
    """

    particles: ParticleState
    correction: np.ndarray
    observed: bool = False


@dataclass(eq=False)
class Weighting:
    """A frame's particles weighted by its detections.

    Attributes
    ----------
    particles : ParticleState
        The weighted particles (the partitioned stages' resampled ones).
    log_weights : ndarray, shape (N,)
        Their normalised log-weights, ``p / q`` included (the previous ones on a
        degenerate frame; equal after the partitioned stages).
    joints : ndarray, shape (N, 15, 3)
        The scored particles' joints: the cloud the estimate is the mean of.
    weights : ndarray, shape (N,)
        Their normalised whole-body weights.
    estimate : ndarray, shape (15, 3)
        The weighted-mean joints.
    best : ndarray, shape (15, 3)
        The joints of the highest-weight particle (partitioned: of each group's best).
    ess : float
        Effective sample size of ``weights`` (partitioned: the mean over the groups).
    log_evidence : float
        The frame's log-evidence increment (0 on a degenerate frame).
    degenerate : bool
        No weight was usable: the previous ones were kept.
    resampled : bool
        The proposal ended with equally weighted, resampled particles (partitioned); the
        estimate is then per group, not the mean of one whole-body cloud.
    observed : bool
        The root was drawn on a root seen in the detections.
    """

    particles: ParticleState
    log_weights: np.ndarray
    joints: np.ndarray
    weights: np.ndarray
    estimate: np.ndarray
    best: np.ndarray
    ess: float
    log_evidence: float
    degenerate: bool
    resampled: bool = False
    observed: bool = False


class Proposal(Protocol):
    """What the filter asks of a proposal (module docstring)."""

    def propose(self, particles: ParticleState, log_weights: np.ndarray, frame: Frame,
                rng: np.random.Generator) -> Weighting: ...


def importance_weighting(proposed: Proposed, joints: np.ndarray, ll: np.ndarray,
                         log_weights: np.ndarray) -> Weighting:
    """Whole-body importance weights of drawn particles.

    Parameters
    ----------
    proposed : Proposed
        The drawn particles and their ``log p / q``.
    joints : ndarray, shape (N, 15, 3)
        Their joints.
    ll : ndarray, shape (N,)
        Their log-likelihoods.
    log_weights : ndarray, shape (N,)
        The normalised log-weights they were drawn from.

    Returns
    -------
    Weighting
        New log-weights ``log_weights + correction + ll``, normalised: the log of the
        normalised weights themselves, not of their exponentials, so a particle far
        below the best (its weight underflowing to 0) keeps its true log-weight and
        cannot take the weight back at a later frame that favours it.  On a degenerate
        frame the previous log-weights, the estimate under ``log_weights + correction``.
    """
    base = log_weights + proposed.correction
    new = base + ll
    degenerate = resampling.is_degenerate(new)
    log_ev = 0.0
    if degenerate:
        w, _ = resampling.normalise_log_weights(base)
    else:
        log_ev = float(logsumexp(new) - logsumexp(log_weights))
        w, log_norm = resampling.normalise_log_weights(new)
        log_weights = np.where(np.isnan(new), -np.inf, new) - log_norm
    est = np.einsum("n,njd->jd", w, joints)
    return Weighting(particles=proposed.particles, log_weights=log_weights, joints=joints, weights=w, estimate=est,
                     best=joints[int(np.argmax(w))], ess=1.0 / float(np.sum(w * w)), log_evidence=log_ev,
                     degenerate=degenerate, observed=proposed.observed)


class BootstrapProposal:
    """The model's transition as the proposal, the likelihood as the weight (module docstring).

    Parameters
    ----------
    model : PoseModel
    """

    def __init__(self, model: PoseModel) -> None:
        self.model = model

    def draw(self, particles: ParticleState, frame: Frame, rng: np.random.Generator) -> Proposed:
        """The frame's particles: the prior's next bone directions (after the first frame),
        on the given root or the next root (:meth:`draw_root`)."""
        n = particles.n
        if frame.index > 0:
            particles = self.model.advance(particles, rng)
        if frame.root is not None:
            return Proposed(particles.with_root(frame.root), np.zeros(n))
        if frame.index == 0:
            return Proposed(particles, np.zeros(n))
        return self.draw_root(particles, frame, rng)

    def draw_root(self, particles: ParticleState, frame: Frame, rng: np.random.Generator) -> Proposed:
        """The next root of every particle from the root model (kept without one)."""
        if self.model.root_model is not None:
            particles = particles.with_root(self.model.sample_root(particles.root, rng))
        return Proposed(particles, np.zeros(particles.n))

    def propose(self, particles: ParticleState, log_weights: np.ndarray, frame: Frame,
                rng: np.random.Generator) -> Weighting:
        """Draw (:meth:`draw`) and weight by the whole-body likelihood (:func:`importance_weighting`)."""
        proposed = self.draw(particles, frame, rng)
        joints, ll = self.model.score(proposed.particles, frame)
        return importance_weighting(proposed, joints, ll, log_weights)


class DetectionDrivenProposal(BootstrapProposal):
    """The bootstrap proposal with the root drawn near the root seen in the detections,
    ``p / q`` in the weights (module docstring).

    Parameters
    ----------
    model : PoseModel
    root_proposal : DetectionRootProposal or LaplaceRootProposal
        ``propose(root, rng, uv, visible, confidence, directions, lengths) -> (root, log p/q,
        observed)``; its root model is the model's.
    """

    def __init__(self, model: PoseModel, root_proposal) -> None:
        super().__init__(model)
        self.root_proposal = root_proposal

    def draw_root(self, particles: ParticleState, frame: Frame, rng: np.random.Generator) -> Proposed:
        """Every particle's next root from the mixture, given its bone directions just drawn."""
        root, correction, observed = self.root_proposal.propose(
            particles.root, rng, frame.uv, frame.visible, frame.confidence, particles.directions,
            self.model.body.lengths)
        return Proposed(particles.with_root(root), correction, bool(observed))


def anneal_beta(ll: np.ndarray, target: float) -> float:
    """Largest ``beta`` in (0, 1] with ESS(beta * ll) / N >= target (bisection, 30 halvings)."""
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


class AnnealedProposal:
    """A base proposal's draw refined by annealing layers (module docstring).

    Parameters
    ----------
    base : BootstrapProposal
        What draws the frame's particles (bootstrap or detection-driven).
    layers : int
        Annealing layers per frame.
    target : float
        ESS/N each layer aims for.
    decay : float
        Factor by which the re-diffusion noise shrinks per layer.
    sigma : float
        Re-diffusion noise of the bone directions at the first layer (radians); the root
        is re-diffused by the root model's noise times the same shrinking factor.
    scheme : str
        Resampling scheme (:data:`tracker.filter.resampling.SCHEMES`).
    """

    def __init__(self, base: BootstrapProposal, layers: int, target: float = 0.5, decay: float = 0.5,
                 sigma: float = 0.02, scheme: str = "systematic") -> None:
        self.base, self.model = base, base.model
        self.layers, self.target, self.decay, self.sigma, self.scheme = int(layers), target, decay, sigma, scheme

    def propose(self, particles: ParticleState, log_weights: np.ndarray, frame: Frame,
                rng: np.random.Generator) -> Weighting:
        """Draw, anneal, and weight the last layer's particles by the likelihood.

        A layer stops the annealing when no log-likelihood is finite, or when (after the
        first) its ``beta`` reaches 1.  A given root (``frame.root``) replaces the root
        after every re-diffusion.
        """
        proposed = self.base.draw(particles, frame, rng)
        p, correction = proposed.particles, proposed.correction
        n = p.n
        joints, ll = self.model.score(p, frame)
        for layer in range(self.layers):
            if not np.any(np.isfinite(ll)):
                break
            beta = anneal_beta(np.where(np.isfinite(ll), ll, -np.inf), self.target)
            if beta >= 1.0 and layer > 0:
                break
            w, _ = resampling.normalise_log_weights(beta * ll + correction)
            correction = np.zeros(n)
            p = p.take(resampling.resample(w, rng, self.scheme))
            shrink = self.decay ** layer
            p = self.model.jitter(p, rng, self.sigma * shrink, shrink)
            if frame.root is not None:
                p = p.with_root(frame.root)
            log_weights = np.full(n, -np.log(n))
            joints, ll = self.model.score(p, frame)
        return importance_weighting(Proposed(p, correction, proposed.observed), joints, ll, log_weights)


class PartitionedProposal:
    """A base proposal's draw weighted and resampled stage by stage (module docstring).

    Parameters
    ----------
    base : BootstrapProposal
        What draws the frame's particles (bootstrap or detection-driven); its ``p / q``
        enters the torso stage, the stage that resamples whole particles.
    scheme : str
        Resampling scheme (:data:`tracker.filter.resampling.SCHEMES`).
    """

    def __init__(self, base: BootstrapProposal, scheme: str = "systematic") -> None:
        self.base, self.model, self.scheme = base, base.model, scheme

    def propose(self, particles: ParticleState, log_weights: np.ndarray, frame: Frame,
                rng: np.random.Generator) -> Weighting:
        """Draw, then weight and resample the groups of bones outward from the torso.

        Returns a :class:`Weighting` with ``resampled`` set, equal log-weights, and the
        torso stage's scored ``joints`` with their whole-body ``weights`` (for a log).
        """
        model = self.model
        proposed = self.base.draw(particles, frame, rng)
        p = proposed.particles
        n = p.n
        uniform = np.full(n, -np.log(n))
        base = log_weights + proposed.correction
        est = np.empty((model.body.lengths.size + 1, 3))
        best_dirs = np.empty(p.directions.shape[1:])
        group_ess, log_ev, seen = [], 0.0, False
        for k, stage in enumerate(model.stages):
            if k == 0:
                joints = model.joints(p)
                terms = model.keypoint_terms(joints, frame)
                whole = base + terms.sum(axis=1)
                whole = base if resampling.is_degenerate(whole) else whole
                scored = joints, resampling.normalise_log_weights(whole)[0]
            elif k > 1:  # the first stage moved whole particles: the second's scores stay valid
                joints = model.joints(p)
                js = np.concatenate([j for _, _, j in stage])
                terms[:, js] = model.keypoint_terms(joints, frame, select=js)
            prev = base if k == 0 else uniform
            norm = log_weights if k == 0 else uniform    # the previous weights the evidence is relative to
            moved = p.copy() if k else p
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
                best_dirs[bones] = p.directions[best, bones]
                # equal scores (nothing seen, or identical particles) select nothing
                idx = resampling.resample(w, rng, self.scheme) if np.ptp(w) > 0 else np.arange(n)
                if k == 0:
                    best_root = p.root.take([best])
                    p = p.take(idx)
                    joints, terms = joints[idx], terms[idx]
                else:
                    moved.copy_bones(bones, p, idx)
            if k:
                p = moved
        best = model.body.joints(best_root.rotation, best_root.translation, best_dirs[None])[0]
        return Weighting(particles=p, log_weights=uniform, joints=scored[0], weights=scored[1], estimate=est,
                         best=best, ess=float(np.mean(group_ess)) if group_ess else 0.0,
                         log_evidence=log_ev if seen else 0.0, degenerate=not seen, resampled=True,
                         observed=proposed.observed)
