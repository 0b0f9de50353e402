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
by ``at_k`` from ``Mt``.  For each point the ``T`` components of largest ``at`` get their
exact ``a``; every other component has ``a_k <= at_k <= at_(T)``.  If ``at_(T)`` lies more
than ``margin = log K + 21`` nats below the best exact ``a``, the components left out
weigh less than ``e^-21 < 1e-9`` of it together: log-densities are exact to 1e-9.
Points the bound cannot certify are evaluated exactly on four times as many candidates,
and failing that on every component.
"""
from __future__ import annotations

import numpy as np
from scipy.special import logsumexp

from priors.manifold import BoneSpheres

__all__ = ["PoseMarginal", "is_bone_block"]


def _ratio(c: np.ndarray) -> np.ndarray:
    """``theta / sin(theta)`` as a function of ``c = cos(theta)``.

    ``arccos(c) / sqrt(1 - c^2)``, and for ``t = 1 - c < 1e-4`` its series
    ``1 + t/3 + 2t^2/15 + 8t^3/105`` (truncation error below 1e-17).  Rounding of ``c``
    moves the result by at most about 1e-12 relative.
    """
    c = np.clip(c, -1.0, 1.0)
    t = 1.0 - c
    small = t < 1e-4
    s = np.sqrt(np.maximum(t * (1.0 + c), 1e-300))
    exact = np.arccos(c) / s
    return np.where(small, 1.0 + t * (1.0 / 3.0 + t * (2.0 / 15.0 + t * (8.0 / 105.0))), exact)


_PAIRS = ([0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2])
_TRIPLES = [(0, 0, 0), (1, 1, 1), (2, 2, 2), (0, 0, 1), (0, 0, 2), (0, 1, 1),
            (1, 1, 2), (0, 2, 2), (1, 2, 2), (0, 1, 2)]


def _monomials(xb: np.ndarray) -> np.ndarray:
    """Degree-2 and degree-3 monomials of unit vectors ``(..., 3) -> (..., 16)``."""
    x0, x1, x2 = xb[..., 0], xb[..., 1], xb[..., 2]
    m2 = [x0 * x0, x1 * x1, x2 * x2, x0 * x1, x0 * x2, x1 * x2]
    m3 = [m2[0] * x0, m2[1] * x1, m2[2] * x2, m2[0] * x1, m2[0] * x2, m2[1] * x0,
          m2[1] * x2, m2[2] * x0, m2[2] * x1, m2[3] * x2]
    return np.stack(m2 + m3, axis=-1)


def _cubic_coefficients(q: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """Coefficients of ``x^T Q x`` (6) and ``(x^T Q x)(mu . x)`` (10) in :func:`_monomials`.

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
    top : int
        Components evaluated exactly per point before the bound is checked.
    margin : float, optional
        Nats below the best exact log-weight that every left-out component must be;
        default ``log K + 21`` (left-out mass below 1e-9 relative).
    """

    def __init__(self, manifold: BoneSpheres, log_weights, mu_x, frames, prec_x, logdet_x,
                 top: int = 16, margin: float | None = None) -> None:
        m = manifold
        self.m = m
        k, b = mu_x.shape[:2]
        d = m.dim
        bones = m.coordinate_bones
        axes = m.source % 2
        self.bones = np.unique(bones)                          # active bones
        self.starts = np.flatnonzero(np.r_[True, bones[1:] != bones[:-1]])
        if not np.all(np.diff(bones) >= 0):
            raise ValueError("reduced coordinates must be grouped by bone")
        # G_k: (D, 3B) rows E_k[bone_j, axis_j] at columns of bone_j
        g = np.zeros((k, d, b, 3))
        g[:, np.arange(d), bones, :] = frames[:, bones, axes, :]
        g = g.reshape(k, d, 3 * b)
        self.g = g                                             # (K, D, 3B)
        h = np.einsum("kjc,kje->kce", g, prec_x).reshape(k, b, 3, d)   # (K, B, 3, D)
        # per active bone: Q_kb = H_kb H_kb^T over the bone's own columns of P
        starts = np.flatnonzero(np.r_[True, bones[1:] != bones[:-1]])
        ends = np.r_[starts[1:], d]
        q = np.stack([np.einsum("kie,kje->kij", h[:, bb, :, s0:e0], h[:, bb, :, s0:e0])
                      for bb, s0, e0 in zip(np.unique(bones), starts, ends)], axis=1)  # (K, nb, 3, 3)
        iu = ([0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2])
        six = q[..., iu[0], iu[1]] * np.array([1.0, 1.0, 1.0, 2.0, 2.0, 2.0])          # (K, nb, 6)
        self.six = np.ascontiguousarray(six)                                           # (K, nb, 6)
        # the bound sum_b (1 + 2 (1 - c_kb) / 3) Mt_kb = sum_b (5/3 Mt_kb - 2/3 c_kb Mt_kb),
        # a polynomial in each bone's direction: one product of monomials and coefficients
        cub = _cubic_coefficients(q, mu_x[:, np.unique(bones)])                         # (K, nb, 16)
        cub[..., :6] *= 5.0 / 3.0
        cub[..., 6:] *= -2.0 / 3.0
        self.bound_coef = np.ascontiguousarray(cub.reshape(k, -1).T)                   # (nb*16, K)
        self.mu_x = mu_x
        self.base = np.asarray(log_weights) + np.asarray(logdet_x)   # (K,)
        self.prec_x = prec_x
        self.k, self.d, self.nb = k, d, b
        self.top = min(int(top), k)
        self.margin = float(np.log(k) + 21.0) if margin is None else float(margin)


    def _exact(self, cand: np.ndarray, x: np.ndarray, mono: np.ndarray):
        """Exact log-weights ``(n, T)`` and cosines ``(n, T, nb)`` of candidate components."""
        six = self.six[cand]                                            # (n, T, nb, 6)
        mt = np.einsum("ntbm,nbm->ntb", six, mono[..., :6])
        cc = self._cos(x, cand)
        return self.base[cand] - 0.5 * np.sum(_ratio(cc) ** 2 * mt, axis=-1), cc

    def _select(self, bound, x, mono, width):
        """Exact log-weights of the ``width`` components of largest ``bound``, and whether
        the bound certifies that the others are negligible."""
        part = np.argpartition(-bound, width, axis=1)
        cand = part[:, :width]
        rest = np.take_along_axis(bound, part[:, width:width + 1], axis=1)[:, 0]
        a, cc = self._exact(cand, x, mono)
        return cand, a, cc, rest <= a.max(axis=1) - self.margin

    def log_weights(self, x: np.ndarray, need_coords: bool = False):
        """Exact ``log pi_k(x)`` on candidate sets, in groups of points.

        Parameters
        ----------
        x : (N, B, 3) poses
        need_coords : bool
            Also return the exact log-map coordinates of the candidates.

        Returns
        -------
        list of (idx, cand, logpi, coords)
            ``idx`` the points of the group; ``cand (n, T)`` component indices (``T`` =
            ``top``, ``4 top`` or all ``K``: the fewest the bound certifies);
            ``logpi (n, T)`` normalised log weights; ``coords (n, T, D)`` exact
            ``log_{mu_k}(x)`` of the candidates if ``need_coords``, else None.
        """
        n = x.shape[0]
        mono = _monomials(x[:, self.bones])                           # (N, nb, 16)
        # (theta / sin theta)^2 >= 1 + 2 t / 3 with t = 1 - c: an upper bound of every a_k
        mt = mono.reshape(n, -1) @ self.bound_coef
        bound = self.base - 0.5 * mt * (1.0 - 1e-12) - 1e-9
        groups = []
        left = np.arange(n)
        for width in (self.top, 4 * self.top):
            if width >= self.k or left.size == 0:
                break
            cand, a, cc, ok = self._select(bound[left], x[left], mono[left], width)
            if ok.any():
                idx = left[ok]
                ag = a[ok]
                logpi = ag - logsumexp(ag, axis=1, keepdims=True)
                coords = self._coords(x[idx], cand[ok], cc[ok]) if need_coords else None
                groups.append((idx, cand[ok], logpi, coords))
            left = left[~ok]
        if left.size:
            groups.append(self._all(left, x[left], mono[left], need_coords))
        return groups

    def _all(self, idx: np.ndarray, x: np.ndarray, mono: np.ndarray, need_coords: bool):
        """No pruning: every component for the points ``x`` (``idx`` their indices)."""
        n = x.shape[0]
        cand = np.broadcast_to(np.arange(self.k), (n, self.k)).copy()
        a, c = self._exact(cand, x, mono)
        logpi = a - logsumexp(a, axis=1, keepdims=True)
        return idx, cand, logpi, (self._coords(x, cand, c) if need_coords else None)

    def _cos(self, x: np.ndarray, cand: np.ndarray) -> np.ndarray:
        """``mu_kb . x_b`` for candidate components and active bones: (N, T, nb)."""
        return np.einsum("ntbd,nbd->ntb", self.mu_x[cand][:, :, self.bones], x[:, self.bones])

    def _coords(self, x: np.ndarray, cand: np.ndarray, c: np.ndarray) -> np.ndarray:
        """Exact ``log_{mu_k}(x)`` for candidate components: (N, T, D)."""
        y = np.einsum("ntjc,nc->ntj", self.g[cand], x.reshape(x.shape[0], -1))
        r = _ratio(c)                                                   # (N, T, nb)
        reps = np.diff(np.r_[self.starts, self.d])
        return y * np.repeat(r, reps, axis=-1)


def _pair_form(mats: np.ndarray, swap: np.ndarray, transpose: bool = False):
    """A matrix with blocks of at most 2x2 as ``(diag, off)``: ``M v = diag * v + off * v[swap]``
    (column vectors), or ``v M = ...`` with ``transpose``."""
    j = np.arange(mats.shape[-1])
    diag = mats[:, j, j]
    off = mats[:, swap, j] if transpose else mats[:, j, swap]
    off = np.where(swap == j, 0.0, off)
    return diag, off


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
        d = marginal.d
        swap = np.arange(d)
        for s, e in zip(marginal.starts, np.r_[marginal.starts[1:], d]):
            if e - s > 2:
                raise ValueError("BoneBlockConditional needs at most two coordinates per bone")
            if e - s == 2:
                swap[s], swap[s + 1] = s + 1, s
        self.swap = swap
        self.mean_u = cond.mean_u
        self.gain = _pair_form(cond.gain, swap)
        self.chol = _pair_form(cond.chol, swap)
        self.prec = _pair_form(cond.prec_c, swap, transpose=True)
        self.logdet_c = cond.logdet_c
        self.du = d

    def _apply(self, form, k, v):
        diag, off = form
        return diag[k] * v + off[k] * v[..., self.swap]

    def sample(self, x: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """One ``u`` per pose ``x (N, B, 3)``: ``(N, D)``."""
        n = x.shape[0]
        k = np.empty(n, dtype=np.intp)
        unif = rng.random(n)
        for idx, cand, logpi, _ in self.marg.log_weights(x):
            cdf = np.cumsum(np.exp(logpi), axis=1)
            t = (unif[idx, None] * cdf[:, -1:] > cdf).sum(axis=1)
            k[idx] = cand[np.arange(len(idx)), np.minimum(t, cand.shape[1] - 1)]
        c = self.marg._cos(x, k[:, None])
        l = self.marg._coords(x, k[:, None], c)[:, 0]                   # (N, D)
        z = rng.standard_normal((n, self.du))
        return self.mean_u[k] + self._apply(self.gain, k, l) + self._apply(self.chol, k, z)

    def log_prob(self, u: np.ndarray, x: np.ndarray) -> np.ndarray:
        """``log p(u | x)`` for ``u (N, D)``, ``x (N, B, 3)``: ``(N,)``."""
        out = np.empty(x.shape[0])
        for idx, cand, logpi, l in self.marg.log_weights(x, need_coords=True):
            r = u[idx, None] - self.mean_u[cand] - self._apply(self.gain, cand, l)
            w = self._apply(self.prec, cand, r)
            logn = -0.5 * np.sum(w * w, axis=-1) + self.logdet_c[cand] - 0.5 * self.du * np.log(2 * np.pi)
            out[idx] = logsumexp(logn + logpi, axis=1)
        return out
