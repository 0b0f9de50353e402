"""Closed-form conditioning of a Gaussian mixture on part of its coordinates.

For a mixture over ``(l, u)`` with components ``N([l; u]; [0; mu_u], [[S_xx, S_xu],
[S_ux, S_uu]])`` and weights ``alpha_k``, the conditional of ``u`` given ``l`` is again a
mixture (Bishop, PRML Sec. 2.3.1):

    p(u | l) = sum_k pi_k N(u; mu_u + A_k l_k, C_k),
    pi_k ∝ alpha_k N(l_k; 0, S_xx),   A_k = S_ux S_xx^-1,   C_k = S_uu - A_k S_xu,

where ``l_k`` are the conditioning coordinates *seen from component k* (the log map at
the component's pose mean for a geodesic mixture; ``l - mean_x`` in a flat space).  All
matrices are computed once, from Cholesky factors; evaluating a density then needs only
triangular products (precision factors), never an inverse or a determinant.
"""
from __future__ import annotations

import numpy as np

from priors.kernels import logsumexp_rows

__all__ = ["ConditionalGaussians"]

_LOG_2PI = np.log(2.0 * np.pi)


def _precision_factor(L: np.ndarray) -> np.ndarray:
    """``inv(L).T`` for stacked lower Cholesky factors: ``P`` with ``P P^T = (L L^T)^-1``."""
    eye = np.broadcast_to(np.eye(L.shape[-1]), L.shape)
    return np.swapaxes(np.linalg.solve(L, eye), -1, -2)


def _logdet(P: np.ndarray) -> np.ndarray:
    return np.sum(np.log(np.diagonal(P, axis1=-2, axis2=-1)), axis=-1)


class ConditionalGaussians:
    """Per-component conditioning of a Gaussian mixture, precomputed.

    Parameters
    ----------
    weights : ndarray, shape (K,)
    mean_u : ndarray, shape (K, Du)
        Means of the conditioned coordinates.
    covariances : ndarray, shape (K, Dx + Du, Dx + Du)
        Joint covariances, conditioning coordinates first.
    dx : int
        Number of conditioning coordinates.

    Attributes
    ----------
    gain : (K, Du, Dx) ``A_k``
    chol : (K, Du, Du) lower Cholesky factors of ``C_k``
    """

    def __init__(self, weights: np.ndarray, mean_u: np.ndarray, covariances: np.ndarray, dx: int) -> None:
        cov = np.asarray(covariances, float)
        sxx, sux, suu = cov[:, :dx, :dx], cov[:, dx:, :dx], cov[:, dx:, dx:]
        lxx = np.linalg.cholesky(sxx)
        at = np.linalg.solve(np.swapaxes(lxx, -1, -2), np.linalg.solve(lxx, np.swapaxes(sux, -1, -2)))
        self.gain = np.swapaxes(at, -1, -2)
        c = suu - self.gain @ np.swapaxes(sux, -1, -2)
        self.chol = np.linalg.cholesky(0.5 * (c + np.swapaxes(c, -1, -2)))
        self.prec_x = _precision_factor(lxx)
        self.prec_c = _precision_factor(self.chol)
        self.logdet_x = _logdet(self.prec_x)
        self.logdet_c = _logdet(self.prec_c)
        self.log_weights = np.log(np.asarray(weights, float))
        self.mean_u = np.asarray(mean_u, float)
        self.dx = dx
        self.du = self.mean_u.shape[1]

    @property
    def n_components(self) -> int:
        return self.mean_u.shape[0]

    def log_resp(self, l: np.ndarray) -> np.ndarray:
        """``log pi_k`` given conditioning coordinates ``l (K, N, Dx)``: ``(N, K)``."""
        w = l @ self.prec_x
        logp = np.ascontiguousarray((-0.5 * np.sum(w * w, axis=-1) + (self.logdet_x + self.log_weights)[:, None]).T)
        return logp - logsumexp_rows(logp)[:, None]

    def means(self, l: np.ndarray) -> np.ndarray:
        """Conditional means ``mu_u + A_k l_k``: ``(K, N, Du)``."""
        return self.mean_u[:, None] + l @ np.swapaxes(self.gain, -1, -2)

    def sample(self, l: np.ndarray, rng: np.random.Generator, inflation: float = 1.0) -> np.ndarray:
        """One ``u`` per point, from its own conditional mixture: ``(N, Du)``.

        ``inflation`` multiplies every conditional covariance ``C_k``.
        """
        n = l.shape[1]
        cdf = np.cumsum(np.exp(self.log_resp(l)), axis=1)
        k = (rng.random(n)[:, None] * cdf[:, -1:] > cdf).sum(axis=1)
        k = np.minimum(k, self.n_components - 1)
        ln = l[k, np.arange(n)]
        z = rng.standard_normal((n, self.du))
        return (self.mean_u[k] + np.einsum("nij,nj->ni", self.gain[k], ln)
                + np.sqrt(inflation) * np.einsum("nij,nj->ni", self.chol[k], z))

    def log_prob(self, u: np.ndarray, l: np.ndarray, inflation: float = 1.0) -> np.ndarray:
        """``log p(u | l)`` for ``u (N, Du)`` and ``l (K, N, Dx)``: ``(N,)``, with every
        ``C_k`` multiplied by ``inflation``."""
        return self.log_prob_widths(u, l, (inflation,))[0]

    def log_prob_widths(self, u: np.ndarray, l: np.ndarray, inflations) -> np.ndarray:
        """:meth:`log_prob` at several inflations at once, ``(len(inflations), N)``: the
        responsibilities, means and Mahalanobis terms are computed once."""
        r = u[None] - self.means(l)
        w = r @ self.prec_c
        maha = np.sum(w * w, axis=-1).T                                 # (N, K)
        resp = self.log_resp(l)
        out = np.empty((len(inflations), u.shape[0]))
        for i, f in enumerate(inflations):
            logdet = self.logdet_c - 0.5 * self.du * (np.log(f) + _LOG_2PI)
            out[i] = logsumexp_rows((-0.5 / f) * maha + logdet + resp)
        return out

    def for_point(self, l: np.ndarray, scale: float = 1.0, inflation: float = 1.0):
        """Weights, means, Cholesky and precision factors of ``p(u / scale | l)`` for one
        point ``l (K, Dx)``: the velocity ``v = u / scale``, every ``C_k`` multiplied by
        ``inflation``."""
        logpi = self.log_resp(l[:, None])[0]
        means = (self.mean_u + np.einsum("kij,kj->ki", self.gain, l)) / scale
        f = scale / np.sqrt(inflation)
        return (logpi, means, self.chol / f, self.prec_c * f, self.logdet_c + self.du * np.log(f))
