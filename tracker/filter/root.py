"""Motion model of the root (hip centre position and body-frame orientation).

The pose priors model bone directions in the body frame; the body frame itself moves by
a constant-velocity model with Gaussian noise, the same for every pose prior so that a
comparison isolates the pose prior:

    t_{k+1} = t_k + (t_k - t_{k-1}) + e_t,            e_t ~ N(0, diag(sigma_t^2)),
    R_{k+1} = Exp(w_k + e_w) R_k,  w_k = Log(R_k R_{k-1}^T),   e_w ~ N(0, sigma_w^2 I),

with ``Exp``/``Log`` the rotation-vector maps of SO(3) (world axes).  ``sigma_t``
(metres per frame, per world axis) and ``sigma_w`` (radians per frame) are the
maximum-likelihood standard deviations of the constant-velocity residuals on training
recordings at the working frame rate.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = ["RootState", "ConstantVelocityRoot", "rotvec_between", "gaussian_logpdf", "TRACKING_TAIL"]

#: The heavy tail (``tail_weight``) of the root models the tracker fits and uses by
#: default: one frame in ten may accelerate up to eight times the fitted noise, so that
#: a track that starts off (a noisy first triangulation) or falls behind a turn can
#: catch up.  Measured on cmu_131, 150 frames, limb GFMM, 100 particles, ten sweeps of
#: moves, seeds 0 and 1: multiview 26.1 / 26.4 mm without, 24.5 / 25.5 with; occluded
#: 60.5 / 81.0 without (the second drifts off), 51.4 / 54.7 with.  It costs where the
#: particles are few and the motion smooth: a procedural walk, local diffusion, 60
#: particles, three sweeps, seeds 0-2: 31.4 / 33.6 / 29.1 without, 34.0 / 43.7 / 42.6 with.
TRACKING_TAIL = 0.1


@dataclass
class RootState:
    """Root of every particle: rotation ``(N, 3, 3)``, translation ``(N, 3)`` (metres) and
    their per-frame velocities ``omega (N, 3)`` (rotation vector, radians per frame) and
    ``velocity (N, 3)`` (metres per frame).

    ``previous`` is the state one frame before (with no ``previous`` of its own), kept by
    :meth:`ConstantVelocityRoot.sample` so that the transition density of a moved root can
    be evaluated (:meth:`ConstantVelocityRoot.log_transition`); :meth:`take` selects it
    with the particles.
    """

    rotation: np.ndarray
    translation: np.ndarray
    omega: np.ndarray
    velocity: np.ndarray
    previous: "RootState | None" = None

    def take(self, idx: np.ndarray) -> "RootState":
        prev = None if self.previous is None else self.previous.take(idx)
        return RootState(self.rotation[idx], self.translation[idx], self.omega[idx], self.velocity[idx], prev)

    def without_previous(self) -> "RootState":
        return RootState(self.rotation, self.translation, self.omega, self.velocity)

    @classmethod
    def repeat(cls, rotation, translation, n, omega=None, velocity=None) -> "RootState":
        z = np.zeros(3)
        return cls(
            np.repeat(np.asarray(rotation, float)[None], n, axis=0),
            np.repeat(np.asarray(translation, float)[None], n, axis=0),
            np.repeat(np.asarray(z if omega is None else omega, float)[None], n, axis=0),
            np.repeat(np.asarray(z if velocity is None else velocity, float)[None], n, axis=0),
        )


def rotvec_between(r_prev: np.ndarray, r_next: np.ndarray) -> np.ndarray:
    """Rotation vectors of ``r_next r_prev^T`` for stacked matrices ``(T, 3, 3)``."""
    rel = np.einsum("tij,tkj->tik", r_next, r_prev)
    return Rotation.from_matrix(rel).as_rotvec()


def gaussian_logpdf(x: np.ndarray, sigma) -> np.ndarray:
    """Log-density of independent zero-mean Gaussians, summed over the last axis.

    ``x (..., d)``; ``sigma`` a scalar or ``(d,)``.
    """
    sigma = np.broadcast_to(np.asarray(sigma, float), x.shape[-1:])
    z = x / sigma
    return -0.5 * np.sum(z * z, axis=-1) - np.sum(np.log(sigma)) - 0.5 * x.shape[-1] * np.log(2 * np.pi)


class ConstantVelocityRoot:
    """Constant-velocity root model with noise fitted on training recordings.

    Parameters
    ----------
    sigma_translation : float or array of 3, optional
        Metres per frame; overrides the fitted value.
    sigma_rotation : float, optional
        Radians per frame; overrides the fitted value.
    min_sigma : float
        Lower bound of the fitted values.
    tail_weight : float
        Weight in [0, 1) of a wide component: the translation noise and, independently,
        the rotation noise are each a mixture ``(1 - w) N(0, sigma^2) + w N(0, (s
        sigma)^2)`` with ``s = tail_scale``.  The fitted Gaussian is the motion of most
        frames; people also start, stop and turn faster than it allows, and a tracker
        whose model has no room for that lags behind and then loses the person.  The
        tail gives such frames a density, so root hypotheses drawn from the detections
        (:mod:`tracker.filter.root_proposal`) keep real weight when the body accelerates.
    tail_scale : float
        Standard-deviation multiplier of the wide component (> 1).

    Attributes
    ----------
    sigma_translation_ : ndarray, shape (3,)
    sigma_rotation_ : float
    """

    def __init__(self, sigma_translation=None, sigma_rotation=None, min_sigma: float = 1e-4,
                 tail_weight: float = 0.0, tail_scale: float = 8.0):
        if not 0.0 <= float(tail_weight) < 1.0:
            raise ValueError(f"root model tail_weight must be in [0, 1), got {tail_weight}")
        if not (np.isfinite(tail_scale) and tail_scale > 1.0):
            raise ValueError(f"root model tail_scale must be above 1, got {tail_scale}")
        self.sigma_translation = sigma_translation
        self.sigma_rotation = sigma_rotation
        self.min_sigma = min_sigma
        self.tail_weight = float(tail_weight)
        self.tail_scale = float(tail_scale)
        if sigma_translation is not None and sigma_rotation is not None:
            self.sigma_translation_ = np.broadcast_to(np.asarray(sigma_translation, float), (3,)).copy()
            self.sigma_rotation_ = float(sigma_rotation)

    def fit(self, roots: Iterable[tuple[np.ndarray, np.ndarray]]) -> "ConstantVelocityRoot":
        """Fit on ``(rotation (T,3,3), translation (T,3))`` pairs, one per recording.

        Recordings shorter than three frames carry no acceleration and are skipped.
        """
        acc_t, acc_w = [], []
        for rot, trans in roots:
            rot, trans = np.asarray(rot, float), np.asarray(trans, float)
            if len(trans) < 3:
                continue
            acc_t.append(np.diff(trans, n=2, axis=0))
            w = rotvec_between(rot[:-1], rot[1:])
            acc_w.append(np.diff(w, axis=0))
        if not acc_t:
            raise ValueError("root model: no recording with at least 3 frames to fit on")
        at = np.concatenate(acc_t)
        aw = np.concatenate(acc_w)
        st = np.sqrt(np.mean(at * at, axis=0))
        sw = np.sqrt(np.mean(aw * aw))
        self.sigma_translation_ = np.maximum(
            st if self.sigma_translation is None else np.broadcast_to(self.sigma_translation, (3,)), self.min_sigma)
        self.sigma_rotation_ = max(sw if self.sigma_rotation is None else float(self.sigma_rotation), self.min_sigma)
        return self

    def _check(self) -> None:
        if not hasattr(self, "sigma_translation_"):
            raise ValueError("root model is not fitted; call fit or give both sigmas")

    def _widths(self, rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Per-particle noise multipliers ``(N, 1)`` of translation and rotation: 1, or
        ``tail_scale`` with probability ``tail_weight`` (drawn only with a tail)."""
        if self.tail_weight == 0.0:
            return np.ones((n, 1)), np.ones((n, 1))
        wide = rng.random((2, n, 1)) < self.tail_weight
        return np.where(wide[0], self.tail_scale, 1.0), np.where(wide[1], self.tail_scale, 1.0)

    def _mixture_logpdf(self, x: np.ndarray, sigma) -> np.ndarray:
        narrow = gaussian_logpdf(x, sigma)
        if self.tail_weight == 0.0:
            return narrow
        wide = gaussian_logpdf(x, self.tail_scale * np.asarray(sigma, float))
        return np.logaddexp(np.log1p(-self.tail_weight) + narrow, np.log(self.tail_weight) + wide)

    def sample(self, state: RootState, rng: np.random.Generator, scale: float = 1.0) -> RootState:
        """Propagate every particle's root one frame; ``scale`` multiplies the noise."""
        self._check()
        n = state.translation.shape[0]
        wt, ww = self._widths(rng, n)
        vel = state.velocity + scale * wt * self.sigma_translation_ * rng.standard_normal((n, 3))
        om = state.omega + scale * ww * self.sigma_rotation_ * rng.standard_normal((n, 3))
        rot = Rotation.from_rotvec(om).as_matrix() @ state.rotation
        return RootState(rot, state.translation + vel, om, vel, state.without_previous())

    def log_transition(self, state: RootState, new: RootState) -> np.ndarray:
        """Log-density of ``new`` given ``state`` under the model, per particle ``(N,)``.

        The model's random variables are the next translation and the next per-frame
        rotation vector ``omega`` (the next rotation is ``Exp(omega) R``, the next
        velocity ``t_next - t``), so this is the density of ``(new.translation,
        new.omega)`` (Lebesgue measure on both): ``N(t_next; t + v, sigma_t^2)
        N(omega_next; omega, sigma_w^2 I)`` (each factor a two-width mixture with a
        ``tail_weight``).  A proposal that draws the same two variables
        (:class:`tracker.filter.root_proposal.DetectionRootProposal`) divides by its own density
        in the same coordinates, so no Jacobian enters the importance weights.
        """
        self._check()
        dt = new.translation - state.translation - state.velocity
        dw = new.omega - state.omega
        return self._mixture_logpdf(dt, self.sigma_translation_) + self._mixture_logpdf(dw, self.sigma_rotation_)

    def jitter(self, state: RootState, rng: np.random.Generator, scale: float) -> RootState:
        """Perturb positions and orientations without touching velocities (annealing)."""
        self._check()
        n = state.translation.shape[0]
        dt = scale * self.sigma_translation_ * rng.standard_normal((n, 3))
        dw = scale * self.sigma_rotation_ * rng.standard_normal((n, 3))
        rot = Rotation.from_rotvec(dw).as_matrix() @ state.rotation
        return RootState(rot, state.translation + dt, state.omega + dw, state.velocity + dt, state.previous)
