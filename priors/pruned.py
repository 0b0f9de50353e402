"""Fast, exact pose-marginal weights for a geodesic mixture with per-bone pose blocks.

Conditioning a geodesic mixture on a pose ``x`` needs, for every component ``k``, the
log map ``l_k = log_{mu_k}(x)`` and its Mahalanobis distance ``M_k = |l_k P_k|^2``
(``P_k`` the precision factor of the pose block ``S_xx``).  Done naively that is a sphere
logarithm (an ``atan2``) for every particle x component x bone, which dominates a
particle filter's time.  Two facts make it cheap without approximation:

* In the frame ``E_k`` at ``mu_k`` the log map of a bone is its *tangent projection*
  ``y = E_k^T x`` stretched by ``r(c) = theta / sin(theta)``, ``c = mu . x``
  (``y`` is orthogonal to ``mu``, so ``|y| = sin(theta)``).  ``y`` is linear in ``x``.
* When ``S_xx`` is block-diagonal by bone (per-bone blocks or a diagonal covariance),
  ``M_k = sum_b r(c_kb)^2 |y_kb P_kb|^2`` and ``r >= 1``, so the tangent-projection
  distance ``Mt_k = sum_b |y_kb P_kb|^2 <= M_k``.  ``|y_kb P_kb|^2 = x_b^T Q_kb x_b`` is a
  quadratic form in the bone direction, ``Q_kb = E_kb P_kb P_kb^T E_kb^T`` (3 x 3,
  precomputed).  With ``r^2 >= 1 + 2 (1 - c) / 3`` the bound
  ``sum_b (5/3 - 2/3 c_kb) x_b^T Q_kb x_b`` is a cubic in each bone's direction, so the
  bounds of all points and components come from one product of every point's degree-2
  and degree-3 monomials with every component's coefficients.

So the exact log-weights ``a_k = log alpha_k + log det P_k - M_k / 2`` are bounded above
by ``at_k`` from ``Mt``.  Per point, the component of largest ``at`` is evaluated exactly,
then every component whose bound lies within ``margin = log K + 21`` nats of the best
exact ``a`` found so far (:mod:`priors.kernels`, compiled).  Every component left out has
``a_k <= at_k`` more than ``margin`` below the best, so together they weigh less than
``e^-21 < 1e-9`` of it: log-weights are exact to 1e-9.  On a 100-component model fitted
to the shared corpus about a quarter of the components need the exact evaluation.
"""
from __future__ import annotations

import numpy as np

from priors.manifold import BoneSpheres

__all__ = ["PoseMarginal", "is_bone_block"]


_PAIRS = ([0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2])
_TRIPLES = [(0, 0, 0), (1, 1, 1), (2, 2, 2), (0, 0, 1), (0, 0, 2), (0, 1, 1),
            (1, 1, 2), (0, 2, 2), (1, 2, 2), (0, 1, 2)]


def _cubic_coefficients(q: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """Coefficients of ``x^T Q x`` (6) and ``(x^T Q x)(mu . x)`` (10) on the monomials
    ``x0^2, x1^2, x2^2, x0 x1, x0 x2, x1 x2`` and then those of :data:`_TRIPLES` (the order
    of :func:`priors.kernels._bound_into`).

    ``q (..., 3, 3)`` symmetric, ``mu (..., 3)``; returns ``(..., 16)``.
    """
    c2 = q[..., _PAIRS[0], _PAIRS[1]] * np.array([1.0, 1.0, 1.0, 2.0, 2.0, 2.0])
    t = q[..., :, :, None] * mu[..., None, None, :]                      # T_ijl = Q_ij mu_l
    c3 = np.zeros(q.shape[:-2] + (10,))
    index = {tuple(sorted(tr)): n for n, tr in enumerate(_TRIPLES)}
    for i in range(3):
        for j in range(3):
            for l in range(3):
                c3[..., index[tuple(sorted((i, j, l)))]] += t[..., i, j, l]
    return np.concatenate([c2, c3], axis=-1)


def is_bone_block(covariances: np.ndarray, bones: np.ndarray) -> bool:
    """True if every pose block ``S_xx`` (first ``D`` coordinates) is block-diagonal by bone."""
    d = len(bones)
    same = bones[:, None] == bones[None, :]
    return bool(np.all(covariances[:, :d, :d][:, ~same] == 0.0))


class PoseMarginal:
    """Log-weights ``log pi_k(x)`` of a mixture's pose marginal, pruned but exact.

    Parameters
    ----------
    manifold : BoneSpheres
    log_weights : (K,) log alpha_k
    mu_x : (K, B, 3) component pose means
    frames : (K, B, 2, 3) tangent frames at the means
    prec_x : (K, D, D) precision factors of ``S_xx`` (``M = |l P|^2``)
    logdet_x : (K,) ``log det P``
    margin : float, optional
        Nats below the best exact log-weight that every left-out component must be;
        default ``log K + 21`` (left-out mass below 1e-9 relative).
    """

    def __init__(self, manifold: BoneSpheres, log_weights, mu_x, frames, prec_x, logdet_x,
                 margin: float | None = None) -> None:
        m = manifold
        k, b = mu_x.shape[:2]
        d = m.dim
        bones = m.coordinate_bones
        axes = m.source % 2
        if not np.all(np.diff(bones) >= 0):
            raise ValueError("reduced coordinates must be grouped by bone")
        active = np.unique(bones)                              # bones with coordinates
        starts = np.flatnonzero(np.r_[True, bones[1:] != bones[:-1]])
        ends = np.r_[starts[1:], d]
        # G_k: (D, 3B) rows E_k[bone_j, axis_j] at columns of bone_j
        g = np.zeros((k, d, b, 3))
        g[:, np.arange(d), bones, :] = frames[:, bones, axes, :]
        g = g.reshape(k, d, 3 * b)
        h = np.einsum("kjc,kje->kce", g, prec_x).reshape(k, b, 3, d)   # (K, B, 3, D)
        # per active bone: Q_kb = H_kb H_kb^T over the bone's own columns of P
        q = np.stack([np.einsum("kie,kje->kij", h[:, bb, :, s0:e0], h[:, bb, :, s0:e0])
                      for bb, s0, e0 in zip(active, starts, ends)], axis=1)    # (K, nb, 3, 3)
        # the bound sum_b (1 + 2 (1 - c_kb) / 3) Mt_kb = sum_b (5/3 Mt_kb - 2/3 c_kb Mt_kb),
        # a polynomial in each bone's direction: one product of monomials and coefficients
        cub = _cubic_coefficients(q, mu_x[:, active])                                   # (K, nb, 16)
        cub[..., :6] *= 5.0 / 3.0
        cub[..., 6:] *= -2.0 / 3.0
        self.bound_coef = np.ascontiguousarray(cub.reshape(k, -1).T)                   # (nb*16, K)
        self.base = np.asarray(log_weights, float) + np.asarray(logdet_x, float)   # (K,)
        self.d = d
        self.margin = float(np.log(k) + 21.0) if margin is None else float(margin)
        # the compiled loops' layout (see priors.kernels)
        self.swap = _partners(starts, d)
        self.bones = active.astype(np.int64)
        self.mu_k = np.ascontiguousarray(mu_x[:, active])                      # (K, nb, 3)
        self.e_k = np.ascontiguousarray(frames[:, bones, axes, :])             # (K, D, 3)
        self.bstart = np.r_[starts, d].astype(np.int64)
        self.prec_pair = _pair_form(prec_x, self.swap, transpose=True)

    def bound(self, x: np.ndarray) -> np.ndarray:
        """Upper bounds of the unnormalised log-weights ``a_k(x)``: ``(N, K)``."""
        from priors.kernels import pose_bounds

        return pose_bounds(np.ascontiguousarray(x, dtype=float), self.bound_coef, self.base, self.bones)

    def model_args(self) -> tuple:
        """The model's arguments of the :mod:`priors.kernels` loops, after the points."""
        return (self.bound_coef, self.margin, self.base, self.mu_k, self.e_k, self.bones, self.bstart,
                self.prec_pair[0], self.prec_pair[1], self.swap)

    def log_weights(self, x: np.ndarray) -> np.ndarray:
        """Normalised ``log pi_k(x)`` of points ``(N, B, 3)``: ``(N, K)``, ``-inf`` for the
        components the bound certifies negligible."""
        from priors.kernels import pose_log_weights

        return pose_log_weights(np.ascontiguousarray(x, dtype=float), *self.model_args())


def _partners(starts: np.ndarray, d: int) -> np.ndarray:
    """Each coordinate's partner in its bone (itself for a bone with one coordinate)."""
    swap = np.arange(d)
    for s, e in zip(starts, np.r_[starts[1:], d]):
        if e - s > 2:
            raise ValueError("the pruned conditional needs at most two coordinates per bone")
        if e - s == 2:
            swap[s], swap[s + 1] = s + 1, s
    return swap


def _pair_form(mats: np.ndarray, swap: np.ndarray, transpose: bool = False):
    """A matrix with blocks of at most 2x2 as ``(diag, off)``: ``M v = diag * v + off * v[swap]``
    (column vectors), or ``v M = ...`` with ``transpose``."""
    j = np.arange(mats.shape[-1])
    diag = mats[:, j, j]
    off = mats[:, swap, j] if transpose else mats[:, j, swap]
    off = np.where(swap == j, 0.0, off)
    return np.ascontiguousarray(diag), np.ascontiguousarray(off)


class BoneBlockConditional:
    """``p(u | x)`` of a geodesic mixture whose covariances are block-diagonal by bone.

    Every block couples a bone's pose coordinates with its own velocity coordinates, so
    the gain ``A_k``, the conditional Cholesky factor and its precision factor are
    block-diagonal with blocks of at most 2x2, stored as a diagonal and the entry of each
    coordinate's partner in its bone (``M v = diag * v + off * v[swap]``).  Together with
    the pruned pose weights of :class:`PoseMarginal` this makes sampling and scoring of a
    batch of points cost O(N (T + D)) array work.

    Parameters
    ----------
    marginal : PoseMarginal
    cond : priors.conditional.ConditionalGaussians
        The dense per-component quantities (gain, Cholesky, precision factors).
    """

    def __init__(self, marginal: PoseMarginal, cond) -> None:
        self.marg = marginal
        swap = marginal.swap
        self.mean_u = np.ascontiguousarray(cond.mean_u)
        self.gain = _pair_form(cond.gain, swap)
        self.chol = _pair_form(cond.chol, swap)
        self.prec = _pair_form(cond.prec_c, swap, transpose=True)
        self.logdet_c = np.ascontiguousarray(cond.logdet_c)
        self.du = marginal.d

    def sample(self, x: np.ndarray, rng: np.random.Generator, inflation: float = 1.0) -> np.ndarray:
        """One ``u`` per pose ``x (N, B, 3)``: ``(N, D)``; ``inflation`` multiplies every
        conditional covariance."""
        from priors.kernels import sample_block

        n = x.shape[0]
        unif = rng.random(n)
        z = rng.standard_normal((n, self.du))
        coef, *rest = self.marg.model_args()
        r = np.sqrt(inflation)
        chol = self.chol if inflation == 1.0 else (self.chol[0] * r, self.chol[1] * r)
        return sample_block(np.ascontiguousarray(x, dtype=float), coef, unif, z, *rest,
                            self.mean_u, *self.gain, *chol)

    def log_prob(self, u: np.ndarray, x: np.ndarray, inflation: float = 1.0, prune: bool = True) -> np.ndarray:
        """``log p(u | x)`` for ``u (N, D)``, ``x (N, B, 3)``: ``(N,)``.

        With ``prune`` only the components of non-negligible pose weight (see
        :func:`priors.kernels.log_prob_block`), else every component.
        """
        from priors.kernels import log_prob_block

        r = np.sqrt(inflation)
        prec = self.prec if inflation == 1.0 else (self.prec[0] / r, self.prec[1] / r)
        coef, margin, *rest = self.marg.model_args()
        return log_prob_block(np.ascontiguousarray(x, dtype=float), np.ascontiguousarray(u, dtype=float),
                              coef, margin if prune else np.inf, *rest,
                              self.mean_u, *self.gain, *prec, self.logdet_c - self.du * np.log(r))

    def pose_terms(self, x: np.ndarray, prune: bool = True) -> tuple:
        """The part of :meth:`log_prob` that depends on the poses ``x (N, B, 3)`` alone
        (:func:`priors.kernels.pose_terms`): for :meth:`log_prob_given` of any velocities
        at the same poses."""
        from priors.kernels import pose_terms

        coef, margin, *rest = self.marg.model_args()
        return pose_terms(np.ascontiguousarray(x, dtype=float), coef, margin if prune else np.inf, *rest)

    def log_prob_given(self, u: np.ndarray, terms: tuple, inflation: float = 1.0) -> np.ndarray:
        """:meth:`log_prob` of ``u (N, D)`` at the poses of ``terms`` (:meth:`pose_terms`,
        with the same ``prune``): ``(N,)``, the same values to the digit."""
        from priors.kernels import log_prob_terms

        r = np.sqrt(inflation)
        prec = self.prec if inflation == 1.0 else (self.prec[0] / r, self.prec[1] / r)
        return log_prob_terms(np.ascontiguousarray(u, dtype=float), *terms, self.mean_u, *self.gain, *prec,
                              self.logdet_c - self.du * np.log(r), self.marg.swap)
