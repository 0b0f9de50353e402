"""Second-order motion priors: damped constant velocity, with a first-order fallback.

Every prior of :mod:`priors.base` is first order, ``p(x_{t+1} | x_t)``: it knows where the
body is, not where it is going.  Motion at 30 Hz is smooth (the lag-one correlation of
the tangent velocity coordinates of the shared corpus is 0.64 to 0.90), so the last step
predicts the next one.  :class:`MomentumPrior` adds that to any first-order prior:

    p(v_t | x_t, tau_t) = (1 - e) p_res(v_t - A tau_t | x_t) + e p_first(v_t | x_t),

with ``v_t = log_{x_t}(x_{t+1})`` the velocity of :mod:`priors.base`,
``tau_t = -log_{x_t}(x_{t-1})`` the last step seen from ``x_t`` (for motion along a
geodesic at constant speed it equals ``v_t``), ``A`` a diagonal damping, ``p_res`` a copy
of the base prior fitted on the residual steps ``x_t -> exp_{x_t}(v_t - A tau_t)`` and
``p_first`` a copy fitted on the plain steps (the first-order prior itself).

The second component is what makes the prior safe inside a particle filter.  A particle's
``tau`` is its own last sampled step, noise included, and the residual of smooth motion
is narrow, so a particle that picked a wrong velocity would keep it: the track drifts.
With weight ``e`` a step forgets the velocity and is drawn from the first-order prior,
which is as wide as the motion itself.  Choices where nothing prescribes one:

* ``A`` is fitted per tangent coordinate by least squares, ``a_i = sum v_i tau_i /
  sum tau_i^2``, clipped to ``[0, 1]`` (no extrapolation beyond constant velocity);
* ``e`` defaults to 0.25.  The maximum-likelihood weight of the two fitted components on
  the training triples (``reset="fit"``: EM over the weight alone, the components fitted
  once on all triples) is only 0.02 to 0.05 on the shared corpus, because true velocities
  persist; a particle's velocity is noisier than a true one and needs to be forgotten
  more often.  On three held-out subjects the log-likelihood at 0.25 is within 0.23 nats
  per frame of the fitted weight's; tracking two held-out subjects (100 particles,
  partitioned, multiview and occluded, local diffusion, scikit-learn and per-bone GFMM
  bases) changes by -1.2 to +3.6 mm, better in five of the six cells; and on the
  procedural walk of the demo the fitted weight lets a 50-particle bootstrap filter
  drift (34.4 mm against 22.3 at 0.25);
* a shift by ``A tau`` in tangent coordinates has unit Jacobian, so both terms are
  densities of ``v`` in the convention of :mod:`priors.base` and their mixture is one;
* with no previous pose (a track's first step) ``tau = 0``.

``inflation`` widens both velocity distributions (see :func:`priors.base.checked_inflation`);
the mean step ``A tau`` is not scaled.
"""
from __future__ import annotations

import copy
from typing import Sequence

import numpy as np

from priors.base import (BasePrior, check_pairs, checked_inflation, log_prob_parts, manifold_from_state,
                         manifold_state, resolve_manifold)
from priors.persist import check_record, pack, unpack
from priors.registry import register

__all__ = ["MomentumPrior", "fit_damping", "fit_mixing_weight"]


def fit_damping(v: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Least-squares damping per coordinate, ``sum v tau / sum tau^2`` clipped to [0, 1]."""
    den = np.sum(tau * tau, axis=0)
    a = np.divide(np.sum(v * tau, axis=0), den, out=np.zeros(v.shape[1]), where=den > 0)
    return np.clip(a, 0.0, 1.0)


def fit_mixing_weight(log_a: np.ndarray, log_b: np.ndarray, n_iter: int = 200,
                      tol: float = 1e-8) -> float:
    """Maximum-likelihood weight ``e`` of ``(1 - e) a + e b`` given both components'
    log densities at the same points (EM over the weight alone)."""
    log_a, log_b = np.asarray(log_a, float), np.asarray(log_b, float)
    if log_a.shape != log_b.shape or log_a.ndim != 1 or log_a.size == 0:
        raise ValueError("log densities must be two non-empty 1-D arrays of the same length")
    if not (np.all(np.isfinite(log_a)) and np.all(np.isfinite(log_b))):
        raise ValueError("log densities must be finite")
    d = log_b - log_a
    e = 0.5
    for _ in range(n_iter):
        # responsibility of b: e b / ((1 - e) a + e b) = sigmoid(d + logit e)
        r = 0.5 * (1.0 + np.tanh(0.5 * (d + np.log(e) - np.log1p(-e))))
        new = float(np.clip(r.mean(), 1e-6, 1 - 1e-6))
        if abs(new - e) < tol:
            return new
        e = new
    return e


FORMAT_VERSION = 1
_COMPONENTS = ("residual", "first")


@register("momentum")
class MomentumPrior(BasePrior):
    """Damped constant velocity with a first-order fallback (module docstring).

    Parameters
    ----------
    base : first-order prior
        An unfitted prior with ``fit(poses, next_poses)``, ``sample`` and ``log_prob``
        (any of :mod:`priors`).  Two copies are fitted, the object passed is left as it is.
    reset : float or "fit"
        Weight ``e`` of the first-order component: a number in ``[0, 1]`` (0: pure
        momentum, 1: the first-order prior alone), or ``"fit"`` for the maximum-likelihood
        weight on the training triples.
    inflation : float
        Variance multiplier of both velocity distributions.

    Attributes
    ----------
    manifold_ : BoneSpheres
    damping_ : ndarray, shape (D,)
        ``A``, per tangent coordinate.
    reset_ : float
        ``e`` in use.
    residual_ : the copy of ``base`` fitted on the residual steps.
    first_ : the copy of ``base`` fitted on the plain steps.
    """

    order = 2

    def __init__(self, base, reset: float | str = 0.25, inflation: float = 1.0) -> None:
        self.base = base
        self.reset = reset
        self.inflation = inflation

    @property
    def kind(self) -> str:
        return f"{getattr(self.base, 'kind', type(self.base).__name__)}+momentum"

    def _tau(self, poses: np.ndarray, previous: np.ndarray | None, sub=None) -> np.ndarray:
        """``-log_x(previous)``; zeros without a previous pose.  With ``sub = (product,
        bones)``: on those bones only, in the product's coordinates."""
        m, bones = (self.manifold_, slice(None)) if sub is None else sub
        if previous is None:
            return np.zeros((poses.shape[0], m.dim))
        previous = np.asarray(previous, dtype=float)
        if previous.shape != poses.shape:
            raise ValueError(f"previous poses must have the shape of the poses {poses.shape}, "
                             f"got {previous.shape}")
        m.check_points(previous[:, bones], "previous poses")
        return -m.log(previous[:, bones], poses[:, bones])

    def _factor_bones(self, bones) -> np.ndarray | None:
        """The bones both components' factors of ``bones`` read, or None for all of them
        (no ``bones``, or a base prior that does not say)."""
        if bones is None:
            return None
        spans = [getattr(c, "factor_bones", None) for c in (self.residual_, self.first_)]
        if not all(callable(f) for f in spans):
            return None
        return np.union1d(*(np.asarray(f(bones), dtype=int) for f in spans)).astype(int)

    def factor_bones(self, bones) -> np.ndarray:
        """The bones the factors of ``bones`` read (every bone when the base prior does
        not say): the local form's span, :mod:`priors.base`."""
        self._check_fitted()
        span = self._factor_bones(bones)
        return np.arange(self.manifold_.n_bones) if span is None else span

    def _residual_poses(self, poses, next_poses, previous, span: np.ndarray | None = None) -> np.ndarray:
        """``exp_x(v - A tau)``, the poses the residual prior scores.  With ``span``, on
        those bones only (the others keep ``next_poses``, for factors that do not read them)."""
        m = self.manifold_
        if span is None:
            return m.exp(m.log(next_poses, poses) - self.damping_ * self._tau(poses, previous), poses)
        moved = next_poses.copy()
        if span.size:
            sub, x = m.sub_product(span), poses[:, span]
            tau = self._tau(poses, previous, sub=(sub, span))
            moved[:, span] = sub.exp(sub.log(next_poses[:, span], x) - self.damping_[m.coordinates_of(span)] * tau, x)
        return moved

    def _copy_base(self, m):
        base = copy.deepcopy(self.base)
        if hasattr(base, "manifold"):
            base.manifold = m
        return base

    def fit(self, poses: np.ndarray, next_poses: np.ndarray, previous_poses: np.ndarray) -> "MomentumPrior":
        """Fit on pose triples ``x_{t-1}, x_t, x_{t+1}``, each ``(M, B, 3)``.

        ``poses`` are the ``x_t`` (the order of the first two arguments is that of every
        prior's ``fit``), ``previous_poses`` the ``x_{t-1}``.
        """
        if previous_poses is None:
            raise ValueError("MomentumPrior.fit needs previous_poses (pose triples)")
        if not (self.reset == "fit" or (isinstance(self.reset, (int, float)) and 0.0 <= float(self.reset) <= 1.0)):
            raise ValueError(f"reset must be 'fit' or a number in [0, 1], got {self.reset!r}")
        poses, next_poses = check_pairs(None, poses, next_poses)
        m = resolve_manifold(getattr(self.base, "manifold", None), poses)
        check_pairs(m, poses, next_poses)
        self.manifold_ = m
        v = m.log(next_poses, poses)
        tau = self._tau(poses, previous_poses)
        self.damping_ = fit_damping(v, tau)
        residual_poses = m.exp(v - self.damping_ * tau, poses)
        self.residual_ = self._copy_base(m).fit(poses, residual_poses)
        self.first_ = self._copy_base(m).fit(poses, next_poses)
        if self.reset == "fit":
            self.reset_ = fit_mixing_weight(*self.component_log_probs(poses, next_poses, previous_poses,
                                                                      inflation=1.0))
        else:
            self.reset_ = float(self.reset)
        self.n_samples_ = poses.shape[0]
        return self

    def _set_inflation(self) -> None:
        f = checked_inflation(self.inflation)
        self.residual_.inflation = f
        self.first_.inflation = f

    def _check_fitted(self) -> None:
        if not hasattr(self, "first_"):
            raise ValueError("MomentumPrior is not fitted; call fit first")
        self._set_inflation()

    def sample(self, poses: np.ndarray, rng: np.random.Generator, previous: np.ndarray | None = None) -> np.ndarray:
        """Next poses: ``exp_x(A tau + r)`` with ``r`` from the residual prior, or with
        probability ``e`` a step of the first-order prior; ``(N, B, 3) -> (N, B, 3)``."""
        self._check_fitted()
        poses = self.manifold_.check_points(poses)
        tau = self._tau(poses, previous)
        reset = rng.random(poses.shape[0]) < self.reset_
        out = np.empty_like(poses)
        keep = ~reset
        if keep.any():
            x = poses[keep]
            steps = getattr(self.residual_, "sample_steps", None)     # skips an exp and a log
            r = steps(x, rng) if steps is not None else self.manifold_.log(self.residual_.sample(x, rng), x)
            out[keep] = self.manifold_.exp(self.damping_ * tau[keep] + r, x)
        if reset.any():
            out[reset] = self.first_.sample(poses[reset], rng)
        return out

    def component_log_probs(self, poses: np.ndarray, next_poses: np.ndarray, previous: np.ndarray | None = None,
                            inflation: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The two components' log densities of ``v``: momentum (the residual prior at
        ``v - A tau``) and first order, each ``(N,)``; at ``inflation`` when given, else
        at the prior's own."""
        self._check_fitted()
        if inflation is not None:
            self.residual_.inflation = self.first_.inflation = checked_inflation(inflation)
        try:
            poses, next_poses = check_pairs(self.manifold_, poses, next_poses)
            moved = self._residual_poses(poses, next_poses, previous)
            return self.residual_.log_prob(poses, moved), self.first_.log_prob(poses, next_poses)
        finally:
            self._set_inflation()

    def log_prob_parts(self, poses: np.ndarray, next_poses: np.ndarray, bones=None,
                       previous: np.ndarray | None = None) -> np.ndarray:
        """The two components' factors that involve ``bones``: ``(N, 2)``, momentum then
        first order (local form, :mod:`priors.base`; a base prior without it counts as
        one factor over every bone).  The residual step ``v - A tau`` of a bone depends
        on that bone alone (``A`` is diagonal), so the factors are the base prior's."""
        self._check_fitted()
        poses, next_poses = check_pairs(self.manifold_, poses, next_poses)
        moved = self._residual_poses(poses, next_poses, previous, self._factor_bones(bones))
        parts = [log_prob_parts(self.residual_, poses, moved, bones),
                 log_prob_parts(self.first_, poses, next_poses, bones)]
        if any(p.shape[1] != 1 for p in parts):
            raise ValueError("MomentumPrior.log_prob_parts needs a base prior with one-column parts")
        return np.concatenate(parts, axis=1)

    def combine_parts(self, parts: np.ndarray) -> np.ndarray:
        """``log p`` from the two components' totals ``(N, 2)``: ``(N,)``."""
        return self._mix(parts[:, 0], parts[:, 1])

    def log_prob(self, poses: np.ndarray, next_poses: np.ndarray, previous: np.ndarray | None = None) -> np.ndarray:
        """``log p(v | x, tau)`` in reduced tangent coordinates, ``(N,)``."""
        return self._mix(*self.component_log_probs(poses, next_poses, previous))

    def _mix(self, lm: np.ndarray, lf: np.ndarray) -> np.ndarray:
        e = self.reset_
        if e <= 0:
            return lm
        if e >= 1:
            return lf
        return np.logaddexp(lm + np.log1p(-e), lf + np.log(e))

    # -- persistence --------------------------------------------------------------
    def to_record(self) -> tuple[dict, dict[str, np.ndarray]]:
        """The damping, the fallback weight and both fitted components, as ``(metadata,
        arrays)``: each component's record (:func:`priors.persist.pack`, so the base must
        be a prior that can be saved) is the metadata's ``residual`` or ``first`` entry,
        and its arrays are prefixed ``residual.`` or ``first.``."""
        self._check_fitted()
        meta = {"kind": self.record_kind, "format_version": FORMAT_VERSION, "bones": list(self.manifold_.names),
                "base_kind": getattr(self.first_, "kind", type(self.first_).__name__),
                "reset": float(self.reset_), "inflation": checked_inflation(self.inflation),
                "n_train": int(getattr(self, "n_samples_", 0))}
        arrays = {"damping": self.damping_, **manifold_state(self.manifold_)}
        for name in _COMPONENTS:
            part_meta, part_arrays = pack(getattr(self, name + "_"))
            meta[name] = part_meta
            arrays.update({f"{name}.{k}": v for k, v in part_arrays.items()})
        return meta, arrays

    @classmethod
    def from_record(cls, metadata: dict, arrays: dict[str, np.ndarray],
                    bones: Sequence[str] | None = None) -> "MomentumPrior":
        """The prior of a :meth:`to_record` record, each component built by the class of
        its own record's kind (:func:`priors.persist.unpack`); refuses another kind,
        version or skeleton (:meth:`priors.base.BasePrior.from_record`)."""
        check_record(metadata, cls.record_kind, FORMAT_VERSION, bones)
        try:
            parts = {name: unpack(metadata[name], {k[len(name) + 1:]: v for k, v in arrays.items()
                                                   if k.startswith(name + ".")}, metadata["bones"])
                     for name in _COMPONENTS}
            m = manifold_from_state(arrays, metadata["bones"])
            damping = np.asarray(arrays["damping"], float)
            reset = float(metadata["reset"])
        except (KeyError, TypeError) as exc:
            raise ValueError(f"corrupt momentum model (missing {exc})") from exc
        except ValueError as exc:
            raise ValueError(f"corrupt momentum model ({exc})") from exc
        if damping.shape != (m.dim,) or not np.all((damping >= 0) & (damping <= 1)) or not 0 <= reset <= 1:
            raise ValueError("corrupt momentum model (bad damping or fallback weight)")
        prior = cls(parts["first"], reset=reset, inflation=metadata.get("inflation", 1.0))
        prior.manifold_, prior.damping_, prior.reset_ = m, damping, reset
        prior.residual_, prior.first_ = parts["residual"], parts["first"]
        prior.n_samples_ = metadata.get("n_train", 0)
        return prior
