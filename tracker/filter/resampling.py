"""Resampling schemes for the particle filter, and log-weight bookkeeping.

A resampling step replaces a weighted particle set ``{(x_i, w_i)}``, ``sum w = 1``, by an
unweighted one ``{x_{a_k}}``: it draws ancestor indices ``a_1 .. a_n`` such that the number
of copies ``c_i = #{k : a_k = i}`` of particle ``i`` has expectation ``E[c_i] = n w_i``
(unbiasedness).  The schemes differ in the variance of ``c_i`` (Douc, Cappe & Moulines,
"Comparison of resampling schemes for particle filtering", ISPA 2005):

* **multinomial**: ``n`` independent draws from the categorical distribution ``w``
  (inverse CDF at ``n`` i.i.d. uniforms).  The reference scheme, highest variance.
* **stratified**: one uniform in each stratum ``[k/n, (k+1)/n)``:
  ``u_k = (k + U_k) / n`` with i.i.d. ``U_k ~ U[0, 1)``.
* **systematic**: the same grid with one shared offset: ``u_k = (k + U) / n``.  Cheapest
  and usually lowest variance; the default.
* **residual** (Liu & Chen, JASA 1998): ``floor(n w_i)`` deterministic copies of each
  particle, then the ``R = n - sum_i floor(n w_i)`` remaining draws multinomially from the
  *residual* weights ``r_i = (n w_i - floor(n w_i)) / R``.  Then
  ``E[c_i] = floor(n w_i) + R r_i = n w_i``.  (filterpy 2.0.0 uses ``w_i - floor(n w_i)``
  as the residual, which is negative wherever a copy was taken, and is biased.)

For the grid-based schemes an index is the first ``j`` with ``cumsum(w)[j] > u``
(``searchsorted(..., side="right")``), so a zero-weight particle is never selected.
Indices are capped at the last particle of positive weight: rounding can leave
``cumsum(w)[-1]`` a few ulps below 1, or make a position ``(k + u) / n`` exactly 1, and
the gap belongs to that particle.

Every scheme is a plain function ``scheme(weights, rng, n=None) -> indices (n,)`` and is
registered by name in :data:`SCHEMES`; all randomness comes from the ``Generator`` passed
in.  The functions taking explicit uniforms (:func:`systematic_from_uniform`,
:func:`stratified_from_uniforms`, :func:`multinomial_from_uniforms`) are the deterministic
cores, exposed so that tests can feed the same uniforms to a reference implementation.

**Log-weights.**  The filter keeps unnormalised log-weights ``l_i``.
:func:`normalise_log_weights` returns ``w_i = exp(l_i - L)`` with ``L = logsumexp(l)``
(the log of the total unnormalised weight, whose increment is the log-evidence of a
frame), and :func:`effective_sample_size` returns ``ESS = 1 / sum w_i^2 =
exp(2 logsumexp(l) - logsumexp(2 l))``, both without overflow.  A NaN log-weight counts as
a zero weight (``-inf``).  A set is *degenerate* when no log-weight is finite (every
weight zero, NaN or ``-inf``, e.g. when every detection of a frame is missing): there is
nothing to normalise, :func:`is_degenerate` detects it and :func:`normalise_log_weights`
raises :class:`DegenerateWeightsError`; the filter is expected to check first, keep its
previous weights and mark the frame.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

Scheme = Callable[..., np.ndarray]

#: Tolerance on ``|sum(weights) - 1|`` accepted by the schemes.
SUM_TOLERANCE = 1e-8


class DegenerateWeightsError(ValueError):
    """Every log-weight is ``-inf`` or NaN: the weights cannot be normalised."""


# --------------------------------------------------------------------------------------
# log-weights


def _clean_log_weights(log_weights: np.ndarray) -> np.ndarray:
    """Return float log-weights ``(N,)`` with NaN replaced by ``-inf``; reject ``+inf``."""
    lw = np.asarray(log_weights, dtype=float)
    if lw.ndim != 1 or lw.size == 0:
        raise ValueError(f"log_weights must have shape (N,) with N >= 1, got {lw.shape}")
    if np.isposinf(lw).any():
        i = int(np.flatnonzero(np.isposinf(lw))[0])
        raise ValueError(f"log_weights[{i}] is +inf: a log-likelihood must be finite or -inf")
    nan = np.isnan(lw)
    if nan.any():
        lw = np.where(nan, -np.inf, lw)
    return lw


def is_degenerate(log_weights: np.ndarray) -> bool:
    """Whether no log-weight is finite (every weight zero, NaN or ``-inf``).

    Parameters
    ----------
    log_weights : (N,) array
        Unnormalised log-weights.  ``+inf`` raises ``ValueError``.
    """
    return not np.isfinite(_clean_log_weights(log_weights)).any()


def normalise_log_weights(log_weights: np.ndarray) -> tuple[np.ndarray, float]:
    """Normalised weights and the log of the total weight.

    Parameters
    ----------
    log_weights : (N,) array
        Unnormalised log-weights; NaN counts as ``-inf`` (zero weight).

    Returns
    -------
    weights : (N,) array
        ``exp(l - logsumexp(l))``, non-negative, summing to 1.
    log_norm : float
        ``logsumexp(l)``.  With incremental weights ``l_i = log p(y_t | x_i)`` and
        normalised previous weights, this is the log-evidence ``log p(y_t | y_{<t})``.

    Raises
    ------
    DegenerateWeightsError
        If no log-weight is finite (check with :func:`is_degenerate` first).
    ValueError
        For a wrong shape or a ``+inf`` entry.
    """
    lw = _clean_log_weights(log_weights)
    m = lw.max()
    if not np.isfinite(m):
        raise DegenerateWeightsError(
            f"all {lw.size} log-weights are -inf or NaN: nothing to normalise"
        )
    w = np.exp(lw - m)
    s = w.sum()
    w /= s
    return w, float(m + np.log(s))


def effective_sample_size(log_weights: np.ndarray) -> float:
    """Effective sample size ``1 / sum_i w_i^2`` of unnormalised log-weights.

    Computed as ``exp(2 logsumexp(l) - logsumexp(2 l))``: in ``[1, N]``; ``N`` for equal
    weights, 1 when one particle holds all the weight.  Returns ``0.0`` for a degenerate
    set (see :func:`is_degenerate`).

    Parameters
    ----------
    log_weights : (N,) array
        Unnormalised log-weights; NaN counts as ``-inf``.
    """
    lw = _clean_log_weights(log_weights)
    m = lw.max()
    if not np.isfinite(m):
        return 0.0
    e = np.exp(lw - m)
    # (sum e)^2 / sum e^2, e in [0, 1] with max 1: no overflow, no catastrophic underflow.
    return float(e.sum() ** 2 / np.dot(e, e))


# --------------------------------------------------------------------------------------
# deterministic cores


def _check_weights(weights: np.ndarray) -> np.ndarray:
    w = np.asarray(weights, dtype=float)
    if w.ndim != 1 or w.size == 0:
        raise ValueError(f"weights must have shape (N,) with N >= 1, got {w.shape}")
    if not np.isfinite(w).all() or (w < 0).any():
        raise ValueError("weights must be finite and non-negative")
    s = w.sum()
    if abs(s - 1.0) > SUM_TOLERANCE:
        raise ValueError(f"weights must sum to 1 (got {s!r}); normalise them first")
    return w


def _invert(w: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """First index ``j`` with ``cumsum(w)[j] > u`` for each position ``u``, capped at the
    last positive weight (see the module docstring)."""
    idx = np.searchsorted(np.cumsum(w), positions, side="right")
    return np.minimum(idx, np.flatnonzero(w)[-1]).astype(np.intp, copy=False)


def _n_draws(w: np.ndarray, n: int | None) -> int:
    if n is None:
        return w.size
    if int(n) != n or n < 0:
        raise ValueError(f"n must be a non-negative integer, got {n!r}")
    return int(n)


def systematic_from_uniform(weights: np.ndarray, u0: float, n: int | None = None) -> np.ndarray:
    """Systematic resampling at positions ``(k + u0) / n``, ``k = 0 .. n-1``.

    Parameters
    ----------
    weights : (N,) array, normalised
    u0 : float in [0, 1)
        The shared offset.
    n : int, optional
        Number of indices to draw (default ``N``).

    Returns
    -------
    indices : (n,) int array, non-decreasing
    """
    w = _check_weights(weights)
    n = _n_draws(w, n)
    if not 0.0 <= u0 < 1.0:
        raise ValueError(f"u0 must lie in [0, 1), got {u0!r}")
    return _invert(w, (np.arange(n) + u0) / n)


def stratified_from_uniforms(weights: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Stratified resampling at positions ``(k + u[k]) / n``, ``n = len(u)``.

    Parameters
    ----------
    weights : (N,) array, normalised
    u : (n,) array of uniforms in [0, 1)

    Returns
    -------
    indices : (n,) int array, non-decreasing
    """
    w = _check_weights(weights)
    u = _check_uniforms(u)
    return _invert(w, (np.arange(u.size) + u) / u.size)


def multinomial_from_uniforms(weights: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Inverse-CDF draws: index ``k`` is the category of ``u[k]``.

    Parameters
    ----------
    weights : (N,) array, normalised
    u : (n,) array of uniforms in [0, 1)

    Returns
    -------
    indices : (n,) int array, in the order of ``u``
    """
    w = _check_weights(weights)
    u = _check_uniforms(u)
    return _invert(w, u)


def _check_uniforms(u: np.ndarray) -> np.ndarray:
    u = np.asarray(u, dtype=float)
    if u.ndim != 1:
        raise ValueError(f"uniforms must have shape (n,), got {u.shape}")
    if u.size and not ((u >= 0.0) & (u < 1.0)).all():
        raise ValueError("uniforms must lie in [0, 1)")
    return u


def residual_copies(weights: np.ndarray, n: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Deterministic part of residual resampling.

    Parameters
    ----------
    weights : (N,) array, normalised
    n : int, optional
        Number of indices the full scheme draws (default ``N``).

    Returns
    -------
    copies : (N,) int array
        ``floor(n w_i)``.
    residual : (N,) array
        ``n w_i - floor(n w_i)``, unnormalised; sums to ``n - copies.sum()``.
    """
    w = _check_weights(weights)
    n = _n_draws(w, n)
    nw = n * w
    copies = np.floor(nw).astype(np.intp)
    # Rounding may give sum(copies) = n + 1 when n w_i are all near integers.
    excess = int(copies.sum()) - n
    if excess > 0:
        copies[np.argsort(nw - copies)[:excess]] -= 1
    residual = np.clip(nw - copies, 0.0, None)
    return copies, residual


# --------------------------------------------------------------------------------------
# schemes


def systematic(weights: np.ndarray, rng: np.random.Generator, n: int | None = None) -> np.ndarray:
    """Systematic resampling: one uniform offset shared by ``n`` equally spaced positions.

    Parameters
    ----------
    weights : (N,) array, normalised
    rng : numpy.random.Generator
    n : int, optional
        Number of indices (default ``N``).

    Returns
    -------
    indices : (n,) int array
    """
    return systematic_from_uniform(weights, float(rng.random()), n)


def stratified(weights: np.ndarray, rng: np.random.Generator, n: int | None = None) -> np.ndarray:
    """Stratified resampling: one uniform in each of ``n`` equal strata of ``[0, 1)``.

    Parameters and return value as :func:`systematic`.
    """
    w = np.asarray(weights)
    return stratified_from_uniforms(weights, rng.random(_n_draws(w.reshape(-1), n)))


def multinomial(weights: np.ndarray, rng: np.random.Generator, n: int | None = None) -> np.ndarray:
    """Multinomial resampling: ``n`` i.i.d. draws from the categorical distribution.

    Parameters and return value as :func:`systematic`.
    """
    w = np.asarray(weights)
    return multinomial_from_uniforms(weights, rng.random(_n_draws(w.reshape(-1), n)))


def residual(weights: np.ndarray, rng: np.random.Generator, n: int | None = None) -> np.ndarray:
    """Residual resampling: ``floor(n w_i)`` copies, then multinomial on the residuals.

    The ``R = n - sum floor(n w_i)`` remaining indices are drawn i.i.d. from
    ``(n w_i - floor(n w_i)) / R``, so ``E[copies_i] = n w_i`` exactly.

    Parameters and return value as :func:`systematic`; the deterministic copies come
    first, in index order.
    """
    copies, res = residual_copies(weights, n)
    fixed = np.repeat(np.arange(copies.size), copies)
    rest = _n_draws(res, n) - fixed.size
    if rest == 0:
        return fixed
    extra = multinomial_from_uniforms(res / res.sum(), rng.random(rest))
    return np.concatenate([fixed, extra])


#: Resampling schemes by name.
SCHEMES: dict[str, Scheme] = {
    "systematic": systematic,
    "stratified": stratified,
    "multinomial": multinomial,
    "residual": residual,
}


def resample(
    weights: np.ndarray,
    rng: np.random.Generator,
    scheme: str = "systematic",
    n: int | None = None,
) -> np.ndarray:
    """Draw ancestor indices with a registered scheme.

    Parameters
    ----------
    weights : (N,) array, normalised
    rng : numpy.random.Generator
    scheme : str
        A key of :data:`SCHEMES`.
    n : int, optional
        Number of indices (default ``N``).

    Returns
    -------
    indices : (n,) int array
    """
    try:
        fn = SCHEMES[scheme]
    except KeyError:
        raise ValueError(
            f"unknown resampling scheme {scheme!r}; choose one of {sorted(SCHEMES)}"
        ) from None
    return fn(weights, rng, n)
