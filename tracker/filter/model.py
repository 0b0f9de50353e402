"""The state-space model a particle filter samples: prior, likelihood, body and root.

:class:`PoseModel` is the model of :mod:`tracker.filter.particle`, apart from any way of
sampling it: the motion prior over the next bone directions, ``p(x_t | x_{t-1}
[, x_{t-2}])``; the root model, ``p(r_t | r_{t-1})``
(:class:`tracker.filter.root.ConstantVelocityRoot`); the body model that places the joints
of a root and bone directions (:class:`tracker.body.BodyModel`); and the keypoint
likelihood ``p(z_t | joints)`` (e.g. :class:`observations.keypoints.KeypointLikelihood`),
whole-body or as per-keypoint terms.  The proposals (:mod:`tracker.filter.proposals`) and
the moves (:mod:`tracker.filter.moves`) ask it for draws and log-densities of
:class:`tracker.filter.state.ParticleState` particles.

**What a prior declares.**  The algorithms need three facts about a prior, read here
and nowhere else: ``prior.order`` (1, or 2 for a second-order prior such as
:class:`priors.momentum.MomentumPrior`, which is given the directions of the frame
before), ``prior.factor_bones`` (None, or the bones the factors of a group of bones
read, :mod:`priors.base`) and ``prior.manifold_`` (the pose manifold; None before a fit).
A prior that does not declare one of them (a stand-in written for a test, a prior of
an older release) is read with the defaults of a first-order prior: order 1, no
``factor_bones``, no manifold (:func:`declared`).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np

from priors.base import combine_parts, has_parts, log_prob_parts
from tracker.body import BodyModel, partition_stages
from tracker.filter.root import ConstantVelocityRoot, RootState
from tracker.filter.state import ParticleState

__all__ = ["Frame", "Likelihood", "PoseModel", "declared", "DECLARED_DEFAULTS"]

#: What a prior that does not declare an attribute is read as: a first-order prior,
#: without the local form's ``factor_bones``, without a manifold, and without the forms
#: with the past fixed (``given``) or the factors' groups (``factor_groups``)
#: (:class:`priors.base.BasePrior` declares them all).
DECLARED_DEFAULTS = {"order": 1, "factor_bones": None, "manifold_": None, "given": None, "factor_groups": None}


def declared(prior, name: str):
    """The attribute ``name`` a prior declares (``order``, ``factor_bones``, ``manifold_``),
    or its default (:data:`DECLARED_DEFAULTS`) where the prior does not declare it.

    Parameters
    ----------
    prior : object
    name : str
        A key of :data:`DECLARED_DEFAULTS`.
    """
    return getattr(prior, name, DECLARED_DEFAULTS[name])


class Likelihood(Protocol):
    """What the filter needs of an observation model (``per_keypoint`` only for the
    partitioned proposal and the moves)."""

    def log_likelihood(self, joints, uv, visible, confidence=None, temperature: float = 1.0) -> np.ndarray: ...


@dataclass(frozen=True, eq=False)
class Frame:
    """One frame of detections, as the proposals and moves read it.

    Attributes
    ----------
    uv : ndarray, shape (C, 15, 2)
        Keypoints in pixels.
    visible : ndarray of bool, shape (C, 15)
    confidence : ndarray, shape (C, 15), or None
    index : int
        The frame's index in the track (from 0); the first frame is weighted, not
        propagated.
    root : RootState or None
        The given root of every particle (the known-root ablation), or None: the root is
        tracked.
    """

    uv: np.ndarray
    visible: np.ndarray
    confidence: np.ndarray | None = None
    index: int = 0
    root: RootState | None = None


class PoseModel:
    """Motion prior, keypoint likelihood, body model and root model (module docstring).

    Parameters
    ----------
    prior : MotionPrior
        Fitted prior over the next bone directions (``sample``; ``log_prob`` for moves).
    likelihood : Likelihood
    body : BodyModel
    root_model : ConstantVelocityRoot or None
        None: the root is given every frame.
    """

    def __init__(self, prior, likelihood, body: BodyModel, root_model: ConstantVelocityRoot | None = None) -> None:
        self.prior = prior
        self.likelihood = likelihood
        self.body = body
        self.root_model = root_model
        #: The groups of the partitioned proposal: ``(name, moved bones, scored joints)``
        #: per group, stage by stage (:func:`tracker.body.partition_stages`).
        self.stages = partition_stages()

    # -- what the prior and the likelihood declare ---------------------------------------
    @property
    def order(self) -> int:
        """The prior's order: 2 conditions on the directions of the frame before too."""
        return int(declared(self.prior, "order"))

    @property
    def factor_bones(self):
        """The prior's ``factor_bones(bones)`` (the bones its factors of ``bones`` read), or None."""
        return declared(self.prior, "factor_bones")

    @property
    def manifold(self):
        """The prior's pose manifold (:class:`priors.manifold.BoneSpheres`), or None."""
        return declared(self.prior, "manifold_")

    @property
    def local(self) -> bool:
        """Whether the prior evaluates its factors of a few bones alone (:func:`priors.base.has_parts`)."""
        return has_parts(self.prior)

    @property
    def has_density(self) -> bool:
        """Whether the prior has a transition density (``log_prob``) on a manifold."""
        return callable(getattr(self.prior, "log_prob", None)) and self.manifold is not None

    @property
    def has_keypoint_terms(self) -> bool:
        """Whether the likelihood gives per-keypoint terms (``per_keypoint``)."""
        return callable(getattr(self.likelihood, "per_keypoint", None))

    # -- draws ----------------------------------------------------------------------------
    def advance(self, particles: ParticleState, rng: np.random.Generator) -> ParticleState:
        """Draw every particle's next bone directions from the prior, ``x_{t+1} ~ p(. |
        x_t [, x_{t-1}])``, and shift its past; the root is left as it is."""
        d = particles.directions
        new = (self.prior.sample(d, rng, previous=particles.previous) if self.order == 2
               else self.prior.sample(d, rng))
        return particles.advanced(new)

    def sample_root(self, root: RootState, rng: np.random.Generator) -> RootState:
        """Draw every particle's next root from the root model."""
        return self.root_model.sample(root, rng)

    def jitter(self, particles: ParticleState, rng: np.random.Generator, bone_sigma: float,
               root_scale: float) -> ParticleState:
        """Gaussian noise of ``bone_sigma`` radians per tangent coordinate on the bones
        (with a manifold) and ``root_scale`` times the root model's noise on the root
        (with a root model); the past is kept."""
        root, dirs = particles.root, particles.directions
        m = self.manifold
        if m is not None and bone_sigma > 0:
            dirs = m.exp(bone_sigma * rng.standard_normal((dirs.shape[0], m.dim)), dirs)
        if self.root_model is not None and root_scale > 0:
            root = self.root_model.jitter(root, rng, root_scale)
        return ParticleState(root, dirs, particles.previous, particles.before)

    # -- joints and likelihood ------------------------------------------------------------
    def joints(self, particles: ParticleState) -> np.ndarray:
        """Every particle's joints, ``(N, 15, 3)``."""
        root = particles.root
        return self.body.joints(root.rotation, root.translation, particles.directions)

    def score(self, particles: ParticleState, frame: Frame, temperature: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """Joints ``(N, 15, 3)`` and whole-body log-likelihoods ``log p(z_t | x_i)``, ``(N,)``."""
        joints = self.joints(particles)
        ll = self.likelihood.log_likelihood(joints, frame.uv, frame.visible, confidence=frame.confidence,
                                            temperature=temperature)
        return joints, np.asarray(ll, dtype=float)

    def keypoint_terms(self, joints: np.ndarray, frame: Frame, select=None) -> np.ndarray:
        """The likelihood's terms of every keypoint, summed over the cameras: ``(N, 15)``,
        or ``(N, len(select))`` for the joints ``select`` alone.  A sum of columns is the
        log-likelihood of those keypoints; the partitioned stages weight by a group's
        columns, the moves rescore the columns a move changes."""
        if select is None:
            terms = self.likelihood.per_keypoint(joints, frame.uv, frame.visible, confidence=frame.confidence)
        else:
            terms = self.likelihood.per_keypoint(joints, frame.uv, frame.visible, confidence=frame.confidence,
                                                 select=select)
        return terms.sum(axis=1)

    # -- transition densities -------------------------------------------------------------
    def transition_parts(self, directions: np.ndarray, previous: np.ndarray, before: np.ndarray,
                         bones=None) -> np.ndarray:
        """The prior's log-factors of ``directions`` given ``previous`` (and ``before`` for a
        second-order prior) that involve ``bones`` (all for None), ``(N, C)``
        (:func:`priors.base.log_prob_parts`)."""
        return log_prob_parts(self.prior, previous, directions, bones, previous=before)

    def given_parts(self, previous: np.ndarray, before: np.ndarray) -> Callable[..., np.ndarray]:
        """:meth:`transition_parts` with the past fixed: a function ``(directions,
        bones=None) -> (N, C)`` of the same values to the digit, for ``directions`` of
        the same particles (all ``N`` rows).

        A first-order prior with ``given(poses)`` (:meth:`priors.kinematic.GFMMPrior.given`,
        :meth:`priors.factored.FactoredGFMM.given`) computes what depends on the past
        alone once, here; any other prior is evaluated as :meth:`transition_parts` does.
        """
        make = declared(self.prior, "given")
        if not callable(make) or self.order != 1:
            return lambda directions, bones=None: self.transition_parts(directions, previous, before, bones)
        given = make(previous)
        if self.local:
            return lambda directions, bones=None: np.asarray(given.log_prob_parts(directions, bones), float)
        return lambda directions, bones=None: np.asarray(given.log_prob(directions), float)[:, None]

    @property
    def factor_groups(self):
        """The prior's ``factor_groups(bones)`` (the factors :meth:`transition_parts` of
        ``bones`` sums, :meth:`priors.factored.FactoredGFMM.factor_groups`), or None."""
        f = declared(self.prior, "factor_groups")
        return f if self.local and callable(f) else None

    def particle_parts(self, particles: ParticleState, bones=None) -> np.ndarray:
        """:meth:`transition_parts` of the particles' own directions and past."""
        return self.transition_parts(particles.directions, particles.previous, particles.before, bones)

    def combine(self, parts: np.ndarray) -> np.ndarray:
        """The prior's log-density ``log p(x_t | x_{t-1} [, x_{t-2}])`` from its factors, ``(N,)``."""
        return combine_parts(self.prior, parts)

    def log_root_transition(self, previous: RootState, root: RootState) -> np.ndarray:
        """``log p(r_t | r_{t-1})`` of the root model, ``(N,)``."""
        return self.root_model.log_transition(previous, root)
