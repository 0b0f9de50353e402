"""Geodesic finite mixture models: EM with the minimum-message-length criterion on a manifold.

**Model** (Simo-Serra, Torras, Moreno-Noguer, BMVC 2014).  On a Riemannian manifold
``M`` of dimension ``D`` with known exponential and logarithm maps, a mixture of ``K``
components has the density

    p(x) = sum_k alpha_k N(log_{mu_k}(x); 0, Sigma_k),

where ``mu_k`` is a point of ``M``, ``log_{mu_k}(x)`` are the coordinates of the tangent
vector at ``mu_k`` pointing to ``x`` (in the manifold's orthonormal frame at ``mu_k``), and
``Sigma_k`` is a ``D x D`` covariance in those coordinates.  Every component is a
zero-mean Gaussian in its own tangent space.  As in the papers there is **no Jacobian of
the exponential map**: ``p`` is a density over tangent coordinates, not a density with
respect to the Riemannian volume of ``M`` (the two agree to first order near the means).

**Fitting** (Figueiredo and Jain, PAMI 2002, adapted to the manifold as in the paper).
EM runs from ``K0 = max_components`` components.  The weight update is the MML one,

    alpha_k ∝ max(0, n_k - N_p / 2),     n_k = sum_n r_nk,

so a component supported by fewer than ``N_p / 2`` effective points (``N_p`` free
parameters per component) is annihilated, together with its responsibilities.  The mean
moves by one weighted Karcher step from the previous mean towards the weighted Frechet
mean on ``M`` (``mean_max_iter`` steps at most); the covariance is the weighted second
moment of the tangent vectors at the new mean (structured, optionally shrunk, floored).
When EM has converged at ``K`` components the message length

    L = N_p/2 sum_k log(N alpha_k / 12) + K/2 log(N/12) + K (N_p + 1)/2 - log-lik

(Figueiredo and Jain, eq. 15) is recorded, the weakest component is removed, and EM runs
again.  The model of lowest ``L`` is kept (ties go to the smaller model); the search
stops at ``min_components`` or after ``n_stall`` removals without a lower ``L``.  EM in
the rounds of the search stops at the tolerance ``search_tol``; the model kept is then
run on to ``tol`` and returned.

**Cost.**  Every EM iteration works on all pairs of points and components at once,
without a Python loop over either: one all-pairs log map gives the tangent vectors
``log_{mu_k}(x_n)`` of every point at every new mean (compiled for spheres,
:func:`priors.kernels.log_pairs`); from them one batched product per covariance
structure class gives every component's second moments, and, with the new covariances,
batched products give every density, the posterior and the gradient of the next Karcher
step.  Three choices cut what only confirms the model chosen (measured in
``docs/results/speed.md``): one Karcher step per M-step (a generalised EM with the same
fixed points, since the step vanishes exactly at the Frechet mean), the looser
``search_tol`` in the rounds of the search (their message lengths only rank the
candidates; the one kept is converged at ``tol``), and the stall rule ``n_stall``.

**Where this differs from the authors' Matlab code** (see the project's reference
notes).  Densities, responsibilities and the log-likelihood are evaluated in the log
domain from Cholesky factors of the precisions (no ``inv``/``det``, no ``realmin``
offsets).  ``N_p`` counts the free parameters of the chosen structure (a block of size
``b`` has ``b (b + 1) / 2``).  Updates are blockwise (all components per iteration), and
the responsibility columns of annihilated components are dropped with them.  Shrinkage
uses the component's effective count ``n_k``.  The convergence test is on the mean
log-likelihood per point, relative above one nat and absolute below (it does not stall
when the log-likelihood is near zero).  The mean takes one Karcher step per M-step, where
the authors iterate it to convergence; the rounds of the search stop at a looser
tolerance than the model returned.  Samples come from every component, in random order.
"""
from __future__ import annotations

import contextlib
import sys
import time
import warnings
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from priors.kernels import block_mahalanobis, block_moments
from priors.manifold import BoneSpheres, ProductManifold

__all__ = ["GeodesicMixture", "ConvergenceWarning", "NotFittedError", "one_blas_thread"]

_LOG_2PI = float(np.log(2.0 * np.pi))
#: Bound on ``K * n * max(ambient_dim, dim)`` per chunk of points of the all-pairs log
#: map (float64 elements, 2 MB): the passes over one chunk's tangent vectors (second
#: moments, densities, gradients) then run from cache (limb prior, 24k pairs: 11% faster
#: than at 16 MB).
_CHUNK_ELEMENTS = 2**18
#: The fit keeps the tangent vectors of every point at every component mean when they
#: are at most this many float64 elements, ``K N D`` (128 MB); above, each EM iteration
#: computes them twice, for the second moments and for the densities.
_KEEP_ELEMENTS = 2**24
#: Largest ``|project(x) - x|`` accepted for a point "on the manifold".
_ON_MANIFOLD_ATOL = 1e-5

_COVARIANCES = ("full", "diag", "block")
_SHRINKAGES = (None, "oas", "ledoit_wolf")
_INITS = ("kmeans++", "random")


class ConvergenceWarning(UserWarning):
    """EM stopped at ``max_iter`` iterations before the convergence test passed."""


class NotFittedError(ValueError, AttributeError):
    """A fitted attribute was used before :meth:`GeodesicMixture.fit`."""


# ---------------------------------------------------------------------------------------
# covariance structure
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Structure:
    """Which entries of a ``D x D`` covariance are free.

    The covariance is block-diagonal up to a permutation: blocks are index sets that
    partition ``range(D)``.  "full" is one block of size ``D``, "diag" is ``D`` blocks of
    size 1.  Blocks of equal size are stacked into one index array ``(G, s)`` so every
    operation is a batched matrix operation over ``(K, G)``.
    """

    dim: int
    classes: tuple[np.ndarray, ...]  # each (G, s), sorted rows

    @property
    def n_cov_params(self) -> int:
        return int(sum(idx.shape[0] * idx.shape[1] * (idx.shape[1] + 1) // 2 for idx in self.classes))

    @property
    def mask(self) -> np.ndarray:
        m = np.zeros((self.dim, self.dim), dtype=bool)
        for idx in self.classes:
            m[idx[:, :, None], idx[:, None, :]] = True
        return m

    def gather(self, a: np.ndarray) -> list[np.ndarray]:
        """Dense ``(..., D, D)`` -> blocks, one ``(..., G, s, s)`` per class."""
        return [a[..., idx[:, :, None], idx[:, None, :]] for idx in self.classes]

    def scatter(self, blocks: Sequence[np.ndarray]) -> np.ndarray:
        """Blocks -> dense ``(..., D, D)`` with zeros off the structure."""
        lead = blocks[0].shape[:-3]
        out = np.zeros((*lead, self.dim, self.dim))
        for idx, b in zip(self.classes, blocks):
            out[..., idx[:, :, None], idx[:, None, :]] = b
        return out

    def is_identity_block(self, c: int) -> bool:
        idx = self.classes[c]
        return idx.shape[0] == 1 and np.array_equal(idx[0], np.arange(self.dim))

def _make_structure(covariance: str, groups, dim: int) -> _Structure:
    if covariance not in _COVARIANCES:
        raise ValueError(f"covariance must be one of {_COVARIANCES}, got {covariance!r}")
    if covariance != "block":
        if groups is not None:
            raise ValueError(f"groups is only used with covariance='block', not {covariance!r}")
        if covariance == "full":
            return _Structure(dim, (np.arange(dim)[None],))
        return _Structure(dim, (np.arange(dim)[:, None],))
    if groups is None:
        raise ValueError("covariance='block' needs groups: a list of index arrays partitioning range(dim)")
    gs = []
    for i, g in enumerate(groups):
        a = np.asarray(g)
        if a.ndim != 1 or a.size == 0:
            raise ValueError(f"groups[{i}] must be a non-empty 1-d array of indices, got shape {a.shape}")
        if not (np.issubdtype(a.dtype, np.integer) or (np.issubdtype(a.dtype, np.floating)
                                                       and np.all(a == np.round(a)))):
            raise ValueError(f"groups[{i}] must hold integer indices, got dtype {a.dtype}")
        a = np.sort(a.astype(np.int64))
        if a[0] < 0 or a[-1] >= dim:
            raise ValueError(f"groups[{i}] has indices outside range({dim}): {a.tolist()}")
        gs.append(a)
    allidx = np.concatenate(gs) if gs else np.zeros(0, np.int64)
    counts = np.bincount(allidx, minlength=dim)
    if np.any(counts > 1):
        raise ValueError(f"groups are not a partition: indices {np.flatnonzero(counts > 1).tolist()} "
                         "appear in more than one group")
    if np.any(counts == 0):
        raise ValueError(f"groups are not a partition of range({dim}): indices "
                         f"{np.flatnonzero(counts == 0).tolist()} are in no group")
    sizes = sorted({g.size for g in gs})
    return _Structure(dim, tuple(np.stack([g for g in gs if g.size == s]) for s in sizes))


def _mahalanobis(v: np.ndarray, prec: Sequence[np.ndarray], st: _Structure) -> np.ndarray:
    """``|v_kn^T P_k|^2`` for tangent vectors ``v`` (K, n, D) and precision factors: (K, n)."""
    out = np.zeros(v.shape[:2])
    for c, (idx, p) in enumerate(zip(st.classes, prec)):
        if idx.shape[1] == 1:  # diagonal entries: elementwise
            y = v[..., idx[:, 0]] * p[:, None, :, 0, 0]
            out += np.einsum("kng,kng->kn", y, y)
        elif st.is_identity_block(c):  # full covariance: one batched GEMM
            y = np.matmul(v, p[:, 0])
            out += np.einsum("knd,knd->kn", y, y)
        else:  # blocks: a compiled loop over (K, n, G)
            out += block_mahalanobis(np.ascontiguousarray(v, dtype=float), np.ascontiguousarray(p, dtype=float),
                                     np.ascontiguousarray(idx, dtype=np.int64))
    return out


def _batched_second_moments(v: np.ndarray, r: np.ndarray, st: _Structure,
                            fourth: bool = True) -> tuple[list[np.ndarray], np.ndarray]:
    """Structured ``S_k = sum_n r_kn v_kn v_kn^T`` of every component at once, and
    ``F_k = sum_n r_kn |P(v_kn v_kn^T)|_F^2``.

    ``v`` (K, n, D) tangent vectors of every point at every component mean, ``r`` (K, n)
    weights.  Returns blocks ``(K, G, s, s)`` per structure class and ``F`` (K,) (zeros
    unless ``fourth``: only Ledoit-Wolf shrinkage needs it; for a block ``|v_g v_g^T|_F^2
    = |v_g|^4``).  One contraction per class: diagonal entries one batched
    matrix-vector product, a full covariance one batched GEMM ``(V * r)^T V``, other
    blocks one compiled pass (:func:`priors.kernels.block_moments`).
    """
    blocks, f = [], np.zeros(v.shape[0])
    for c, idx in enumerate(st.classes):
        if idx.shape[1] == 1:
            sq = v[..., idx[:, 0]] ** 2                                  # (K, n, G)
            blocks.append(np.matmul(r[:, None, :], sq)[:, 0, :, None, None])
            if fourth:
                f += np.einsum("kn,kn->k", r, np.sum(sq * sq, axis=2))
        elif st.is_identity_block(c):
            blocks.append(np.matmul(np.swapaxes(v * r[..., None], 1, 2), v)[:, None])
            if fourth:
                nrm2 = np.einsum("knd,knd->kn", v, v)
                f += np.einsum("kn,kn->k", r, nrm2 * nrm2)
        else:
            b, f4 = block_moments(np.ascontiguousarray(v, dtype=float), np.ascontiguousarray(r, dtype=float),
                                  np.ascontiguousarray(idx, dtype=np.int64), fourth)
            blocks.append(b)
            f += f4
    return blocks, f


def _second_moments(v: np.ndarray, w: np.ndarray, st: _Structure) -> tuple[list[np.ndarray], float]:
    """:func:`_batched_second_moments` of one component: ``v`` (m, D), ``w`` (m,); blocks
    ``(G, s, s)`` per class and the float ``sum_n w_n |P(v_n v_n^T)|_F^2``."""
    blocks, fourth = _batched_second_moments(v[None], w[None], st)
    return [b[0] for b in blocks], float(fourth[0])


def _log_normalise(lw: np.ndarray, axis: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """``log sum_k exp(lw_k)`` along ``axis`` of a 2-d ``lw`` and the normalised ``exp``.

    A max shift per point, then one ``exp`` pass serves both (scipy's ``logsumexp``
    computes the exponentials, and the responsibilities would need them again).  Terms
    more than ~745 nats below a point's largest underflow to zero, far below the last bit
    of the sum.
    """
    top = lw.max(axis=axis, keepdims=True)
    top = np.where(np.isfinite(top), top, 0.0)     # a point at -inf everywhere stays -inf
    e = np.exp(lw - top)
    tot = e.sum(axis=axis, keepdims=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.squeeze(top + np.log(tot), axis=axis), e / tot


def _block_trace(blocks: Sequence[np.ndarray]) -> np.ndarray:
    """Trace of structured matrices given as blocks ``(K, G, s, s)``: (K,)."""
    return sum(np.trace(b, axis1=-2, axis2=-1).sum(axis=-1) for b in blocks)


def _block_frob2(blocks: Sequence[np.ndarray]) -> np.ndarray:
    return sum(np.sum(b * b, axis=(-3, -2, -1)) for b in blocks)


def _add_diagonal(blocks: Sequence[np.ndarray], value: np.ndarray) -> list[np.ndarray]:
    """``B + value_k I`` for blocks (K, G, s, s) and ``value`` (K,)."""
    out = []
    for b in blocks:
        eye = np.eye(b.shape[-1])
        out.append(b + value[:, None, None, None] * eye)
    return out


def _shrink(blocks: list[np.ndarray], fourth: np.ndarray, nk: np.ndarray, method: str | None,
            dim: int) -> list[np.ndarray]:
    """Shrink structured second moments ``S_k`` toward ``(tr S_k / D) I``.

    ``Sigma = (1 - rho) S + rho (tr S / D) I`` with ``rho`` from

    * OAS (Chen, Wiesel, Eldar, Hero 2010, eq. 23), with ``n = n_k``:
      ``rho = min(1, ((1 - 2/D) tr(S^2) + tr(S)^2) / ((n + 1 - 2/D)(tr(S^2) - tr(S)^2 / D)))``;
    * Ledoit-Wolf (2004), weighted with the responsibilities and ``n = n_k``:
      ``rho = min(1, b^2 / d^2)``, ``d^2 = |S - mu I|_F^2``,
      ``b^2 = (sum_n r_n |P(v_n v_n^T)|_F^2 / n_k - |S|_F^2) / n_k`` (clipped to ``[0, d^2]``).

    ``tr(S^2)`` and the norms are those of the structured estimate (zeros off-block).
    """
    if method is None:
        return blocks
    tr = _block_trace(blocks)
    f2 = _block_frob2(blocks)
    mu = tr / dim
    if method == "oas":
        num = (1.0 - 2.0 / dim) * f2 + tr * tr
        den = (nk + 1.0 - 2.0 / dim) * (f2 - tr * tr / dim)
        with np.errstate(divide="ignore", invalid="ignore"):
            rho = np.where(den > 0, np.minimum(1.0, num / np.where(den > 0, den, 1.0)), 1.0)
    else:
        d2 = np.maximum(f2 - dim * mu * mu, 0.0)
        b2 = np.clip((fourth / nk - f2) / nk, 0.0, d2)
        rho = np.where(d2 > 0, b2 / np.where(d2 > 0, d2, 1.0), 0.0)
    out = [(1.0 - rho)[:, None, None, None] * b for b in blocks]
    return _add_diagonal(out, rho * mu)


# ---------------------------------------------------------------------------------------
# parameters of a mixture during the fit
# ---------------------------------------------------------------------------------------
@dataclass
class _Params:
    weights: np.ndarray           # (K,)
    means: np.ndarray             # (K, A)
    cov: list[np.ndarray]         # per structure class (K, G, s, s)
    prec: list[np.ndarray]        # per class (K, G, s, s): upper P with P P^T = Sigma^-1
    logdet: np.ndarray            # (K,) sum log diag P = -1/2 log det Sigma

    def take(self, keep: np.ndarray) -> "_Params":
        w = self.weights[keep]
        return _Params(w / w.sum(), self.means[keep], [c[keep] for c in self.cov],
                       [p[keep] for p in self.prec], self.logdet[keep])


def _precision_factors(cov: Sequence[np.ndarray]) -> tuple[list[np.ndarray], np.ndarray]:
    """Upper factors ``P = L^-T`` of the precisions from covariance blocks, and ``sum log diag P``."""
    prec, logdet = [], 0.0
    for b in cov:
        try:
            chol = np.linalg.cholesky(b)
        except np.linalg.LinAlgError:
            bad = sorted({int(k) for k in np.nonzero(~np.all(np.isfinite(b), axis=(-2, -1))
                                                     | (np.linalg.eigvalsh(b)[..., 0] <= 0))[0]})
            raise ValueError(
                f"the covariance of components {bad} is not positive definite; increase reg_covar"
            ) from None
        # L^-1 by a batched LAPACK solve (scipy's batched solve_triangular loops in Python)
        eye = np.broadcast_to(np.eye(b.shape[-1]), b.shape)
        p = np.swapaxes(np.linalg.solve(chol, eye), -1, -2)
        p = np.triu(p)  # exact zeros below the diagonal (the solve leaves rounding there)
        prec.append(p)
        logdet = logdet + np.sum(np.log(np.diagonal(p, axis1=-2, axis2=-1)), axis=(-2, -1))
    return prec, np.asarray(logdet)


def one_blas_thread():
    """A context in which BLAS runs on one thread (through ``threadpoolctl``, when it is
    installed; it comes with scikit-learn).

    The fit's products are tall and thin (``n x D`` tangent vectors times ``D x D``
    factors, chunk by chunk), where BLAS threads gain little; OpenBLAS starts them above
    a size (here from ``D = 12``), and with another job on the cores they spin: the
    Mahalanobis product of 14 components, 8,738 points, ``D = 12`` took 115 ms of CPU
    time with two threads against 3.5 ms with one, and the wall time was worse too.
    """
    global _CONTROLLER
    if _CONTROLLER is None:
        try:
            from threadpoolctl import ThreadpoolController
        except ImportError:  # pragma: no cover - depends on the environment
            return contextlib.nullcontext()
        _CONTROLLER = ThreadpoolController()     # finds the libraries once: a scan per call costs ms
    return _CONTROLLER.limit(limits=1, user_api="blas")


#: The process's BLAS libraries as :func:`one_blas_thread` found them on its first call.
_CONTROLLER = None


def _as_flat(manifold):
    """A bare :class:`BoneSpheres` takes points ``(..., B, 3)``; wrap it to work on flat vectors."""
    if isinstance(manifold, BoneSpheres):
        return ProductManifold([manifold])
    return manifold


# ---------------------------------------------------------------------------------------
# the estimator
# ---------------------------------------------------------------------------------------
class GeodesicMixture:
    """Finite mixture of tangent-space Gaussians on a manifold, fitted by EM with MML.

    Parameters
    ----------
    manifold : Manifold
        The space of the data (:class:`priors.manifold.ProductManifold`,
        :class:`~priors.manifold.BoneSpheres`, :class:`~priors.manifold.Euclidean`, or any
        object with ``dim``, ``ambient_dim``, ``log``, ``exp``, ``dist``, ``mean``,
        ``project``).  Points are flat vectors ``(N, manifold.ambient_dim)``; a bare
        ``BoneSpheres`` is used through a one-factor ``ProductManifold`` for that.
    max_components : int, optional
        Components at the start (``K0``).  Default ``min(50, max(1, N // (5 N_p)))``
        (at least ``min_components``), so every initial component has about ``5 N_p`` points.
    min_components : int
        The removal rounds stop at this many components; annihilation never goes below it.
    covariance : {"full", "diag", "block"}
        Structure of every ``Sigma_k`` in tangent coordinates.
    groups : sequence of int arrays, optional
        For ``"block"``: index sets partitioning ``range(manifold.dim)``; ``Sigma_k`` is
        block-diagonal over them (zeros between groups).
    shrinkage : {None, "oas", "ledoit_wolf"}
        Shrink every covariance toward ``(trace / D) I`` with the OAS or Ledoit-Wolf
        intensity computed with the component's effective count ``n_k = sum_n r_nk``.
    reg_covar : float
        Absolute floor added to the diagonal of every covariance after shrinkage, in
        squared tangent units (rad^2 for sphere coordinates), as in scikit-learn.  It keeps
        every covariance positive definite.
    tol : float
        EM at a given ``K`` has converged when the mean log-likelihood per point changes by
        at most ``tol * max(1, |mean log-lik|)`` between iterations (no annihilation in
        between): relative above one nat per point, absolute below.
    max_iter : int
        EM iterations (M-step + E-step) per removal round.
    n_stall : int
        Stop after this many removal rounds in a row without a lower message length (the
        authors' ``stopiterations``): the rounds after the best model only confirm it.
    search_tol : float or None
        The convergence tolerance (as ``tol``) of EM in the rounds of the search, the
        first and every removal round; the model of lowest message length is then run on
        to ``tol``, within its round's ``max_iter`` iterations (its round's record of
        :attr:`history_` holds the result).  The search's message lengths only rank the
        candidates, and what a round stopped early leaves undone the next removal round
        continues.  ``None``: every round runs to ``tol``.
    mean_tol, mean_max_iter : float, int
        Tolerance (radians of a step) and cap of the Karcher steps of the mean in each
        M-step.  Default one step from the previous mean: a generalised EM whose fixed
        points are those of the exact M-step (the step vanishes at the weighted Frechet
        mean).  The first step comes from the E-step's tangent vectors; every further
        one costs an all-pairs log map.
    init : {"kmeans++", "random"} or ndarray, shape (K0, ambient_dim)
        Initial means: k-means++ seeding with geodesic distances, distinct random data
        points, or given points.
    random_state : int, numpy.random.Generator or None
        Source of all randomness of the fit (a Generator is used, and advanced, as is).
        Default 0: a fit is reproducible unless asked otherwise; ``None`` draws fresh
        entropy.
    verbose : int
        ``1``: one line per removal round on stderr (components, log-likelihood, message
        length, iterations, seconds); ``2``: also one line per EM iteration, and one for
        the EM of the model chosen on to ``tol``.

    Attributes
    ----------
    weights_ : ndarray, shape (K,)
    means_ : ndarray, shape (K, ambient_dim)
    covariances_ : ndarray, shape (K, D, D)
        Dense, with zeros off the structure.
    precisions_cholesky_ : ndarray, shape (K, D, D)
        Upper-triangular ``P_k`` with ``P_k P_k^T = Sigma_k^-1`` (zeros off the structure).
    n_components_ : int
    message_length_ : float
        ``L`` of the returned model (nats).
    log_likelihood_ : float
        Total log-likelihood of the training data under the returned model (nats).
    history_ : list of dict
        One record per removal round: ``n_components``, ``log_likelihood``,
        ``message_length``, ``n_iter``, ``converged``, ``seconds`` (wall time of the round;
        the first includes the initialisation).
    converged_ : bool
        Whether EM converged in the round of the returned model.
    n_iter_ : int
        EM iterations over all rounds.
    n_features_in_ : int
        ``ambient_dim``.

    Notes
    -----
    Updates are blockwise (every component in one M-step), but at most one component
    (the weakest of those at or below ``N_p / 2``) is annihilated per iteration; the
    others below the threshold keep their previous weight until new responsibilities
    have been computed.  Annihilating all of them at once, as a plain block update
    would, kills many components at the start that would survive once a neighbour's
    points are redistributed (on real pose data: 36 of 50 in the first iteration).

    One iteration, every component at once: the M-step takes the Karcher step of every
    mean from the gradients ``g_k = sum_n r_nk log_{mu_k}(x_n)`` that the E-step summed,
    maps every point to every new mean (``K x N`` tangent vectors, chunked over points;
    kept in memory up to :data:`_KEEP_ELEMENTS`, else computed again by the E-step) and
    sums the structured second moments; the E-step evaluates every density from those
    tangent vectors and the new precision factors.  Every E-step is exact, so the
    log-likelihoods reported, compared and stored are exact.  BLAS runs on one thread
    during the fit (:func:`one_blas_thread`).

    The covariance is the weighted second moment of ``log_{mu_k}(x_n)`` without
    subtracting its weighted mean: it is the maximum-likelihood covariance of a
    zero-mean tangent Gaussian at ``mu_k``, and at the Frechet mean that weighted tangent
    mean vanishes anyway.

    Initial covariances: each point is assigned to its nearest initial mean; a
    component's covariance is the structured second moment of its cell at its mean,
    blended as ``(n_c S_c + D S_0) / (n_c + D)`` with ``S_0`` the diagonal of the data's
    tangent second moment at its Frechet mean (``mean_max_iter`` Karcher steps from the
    first initial mean) scaled by ``K0^(-2/D)`` (a cell's share of the volume), so small
    cells start with a sensible, positive-definite covariance.
    """

    def __init__(
        self,
        manifold,
        max_components: int | None = None,
        min_components: int = 1,
        covariance: str = "full",
        groups: Sequence[np.ndarray] | None = None,
        shrinkage: str | None = None,
        reg_covar: float = 1e-6,
        tol: float = 1e-6,
        max_iter: int = 300,
        n_stall: int = 5,
        search_tol: float | None = 1e-3,
        mean_tol: float = 1e-9,
        mean_max_iter: int = 1,
        init: str | np.ndarray = "kmeans++",
        random_state: int | np.random.Generator | None = 0,
        verbose: int = 0,
    ) -> None:
        self.manifold = manifold
        self.max_components = max_components
        self.min_components = min_components
        self.covariance = covariance
        self.groups = groups
        self.shrinkage = shrinkage
        self.reg_covar = reg_covar
        self.tol = tol
        self.max_iter = max_iter
        self.n_stall = n_stall
        self.search_tol = search_tol
        self.mean_tol = mean_tol
        self.mean_max_iter = mean_max_iter
        self.init = init
        self.random_state = random_state
        self.verbose = verbose

    # -- structure and validation -----------------------------------------------------
    @property
    def _structure(self) -> _Structure:
        return _make_structure(self.covariance, self.groups, int(self.manifold.dim))

    def n_parameters_per_component(self) -> int:
        """Free parameters of one component, ``N_p``: ``D`` for the mean (the manifold's
        dimension) plus the free covariance entries (``D (D + 1) / 2`` full, ``D``
        diagonal, ``sum_b s_b (s_b + 1) / 2`` for blocks of sizes ``s_b``)."""
        return int(self.manifold.dim) + self._structure.n_cov_params

    def _check_params(self) -> None:
        def _int(name, lo):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < lo:
                raise ValueError(f"{name} must be an integer >= {lo}, got {v!r}")

        _int("min_components", 1)
        _int("max_iter", 1)
        _int("n_stall", 1)
        _int("mean_max_iter", 1)
        if self.max_components is not None:
            _int("max_components", 1)
            if self.max_components < self.min_components:
                raise ValueError(f"max_components={self.max_components} is below "
                                 f"min_components={self.min_components}")
        if self.shrinkage not in _SHRINKAGES:
            raise ValueError(f"shrinkage must be one of {_SHRINKAGES}, got {self.shrinkage!r}")
        for name in ("reg_covar", "tol", "mean_tol", "search_tol"):
            v = getattr(self, name)
            if name == "search_tol" and v is None:
                continue
            if not (np.isscalar(v) and np.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
        if isinstance(self.init, str) and self.init not in _INITS:
            raise ValueError(f"init must be one of {_INITS} or an array of means, got {self.init!r}")
        self._structure  # validates covariance and groups

    def _check_X(self, X, what: str = "X") -> np.ndarray:
        X = np.asarray(X, dtype=float)
        a = int(self.manifold.ambient_dim)
        if X.ndim != 2 or X.shape[1] != a:
            raise ValueError(f"{what} must have shape (N, {a}) (flat points, ambient_dim={a}), got {X.shape}")
        if not np.all(np.isfinite(X)):
            bad = np.flatnonzero(~np.all(np.isfinite(X), axis=1))
            raise ValueError(f"{what} contains NaN or infinite values (rows {bad[:10].tolist()}"
                             f"{' ...' if bad.size > 10 else ''})")
        if X.shape[0]:
            off = np.max(np.abs(_as_flat(self.manifold).project(X) - X), axis=1)
            bad = np.flatnonzero(off > _ON_MANIFOLD_ATOL)
            if bad.size:
                raise ValueError(f"{what}: rows {bad[:10].tolist()}{' ...' if bad.size > 10 else ''} "
                                 f"are not on the manifold (largest |project(x) - x| = {off.max():.3g})")
        return X

    def _check_fitted(self) -> None:
        if not hasattr(self, "precisions_cholesky_"):
            raise NotFittedError("this GeodesicMixture is not fitted yet; call fit first")

    # -- densities --------------------------------------------------------------------
    def _tangents(self, X: np.ndarray, means: np.ndarray):
        """``log_{mu_k}(x_n)`` of every point at every mean, chunk by chunk: pairs
        ``(slice of points, (K, n, D))``, each chunk within :data:`_CHUNK_ELEMENTS`."""
        m = _as_flat(self.manifold)
        n, k = X.shape[0], means.shape[0]
        step = max(1, _CHUNK_ELEMENTS // (k * max(int(self.manifold.dim), X.shape[1])))
        for s in range(0, n, step):
            v = m.log(X[None, s:s + step], means[:, None])                  # (K, n, D)
            yield slice(s, s + step), np.ascontiguousarray(v, dtype=float)

    def _log_gauss(self, X: np.ndarray, means: np.ndarray, prec: Sequence[np.ndarray],
                   logdet: np.ndarray, st: _Structure) -> np.ndarray:
        """``log N(log_{mu_k}(x_n); 0, Sigma_k)`` for every point and component: (N, K)."""
        out = np.empty((X.shape[0], means.shape[0]))
        const = logdet - 0.5 * st.dim * _LOG_2PI
        for sl, v in self._tangents(X, means):
            out[sl] = (const[:, None] - 0.5 * _mahalanobis(v, prec, st)).T
        return out

    def _fitted_arrays(self):
        """Means, precision-factor blocks, ``sum log diag P`` and the structure, from the
        public fitted attributes (so a model whose attributes were set by hand scores too)."""
        self._check_fitted()
        st = self._structure
        prec = st.gather(np.asarray(self.precisions_cholesky_, float))
        logdet = sum(np.sum(np.log(np.diagonal(p, axis1=-2, axis2=-1)), axis=(-2, -1)) for p in prec)
        return np.asarray(self.means_, float), prec, np.asarray(logdet), st

    def log_component_densities(self, X) -> np.ndarray:
        """``log N(log_{mu_k}(x); 0, Sigma_k)`` without the weights, shape (N, K).

        A density over tangent coordinates (no exponential-map Jacobian, see the module notes).
        """
        means, prec, logdet, st = self._fitted_arrays()
        return self._log_gauss(self._check_X(X), means, prec, logdet, st)

    def _weighted(self, X):
        return self.log_component_densities(X) + np.log(self.weights_)

    def score_samples(self, X) -> np.ndarray:
        """Log density ``log sum_k alpha_k N(log_{mu_k}(x); 0, Sigma_k)`` of every point, (N,)."""
        return _log_normalise(self._weighted(X))[0]

    def score(self, X) -> float:
        """Mean log density per point (nats)."""
        return float(np.mean(self.score_samples(X)))

    def predict_proba(self, X) -> np.ndarray:
        """Responsibilities ``p(k | x)``, shape (N, K)."""
        return _log_normalise(self._weighted(X))[1]

    def predict(self, X) -> np.ndarray:
        """Most responsible component of every point, shape (N,)."""
        return np.argmax(self._weighted(X), axis=1)

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """Draw ``n`` points, shape (n, ambient_dim), in random order.

        A component ``k ~ Categorical(alpha)`` per point, ``v ~ N(0, Sigma_k)`` in the
        tangent frame at ``mu_k``, and ``x = exp_{mu_k}(v)``.
        """
        self._check_fitted()
        if not isinstance(n, (int, np.integer)) or isinstance(n, bool) or n < 0:
            raise ValueError(f"n must be a non-negative integer, got {n!r}")
        rng = np.random.default_rng(rng)
        m = _as_flat(self.manifold)
        w = np.asarray(self.weights_, float)
        chol = np.linalg.cholesky(np.asarray(self.covariances_, float))
        labels = rng.choice(w.size, size=n, p=w / w.sum())
        z = rng.standard_normal((n, chol.shape[-1]))
        out = np.empty((n, int(self.manifold.ambient_dim)))
        for k in range(w.size):
            idx = np.flatnonzero(labels == k)
            if idx.size:
                out[idx] = m.exp(z[idx] @ chol[k].T, self.means_[k][None])
        return out

    # -- fitting ----------------------------------------------------------------------
    def _set_fitted(self, p: _Params) -> None:
        self.weights_ = p.weights.copy()
        self.means_ = p.means.copy()
        self.covariances_ = self._st.scatter(p.cov)
        self.precisions_cholesky_ = self._st.scatter(p.prec)
        self.n_components_ = int(p.weights.size)

    def _make_params(self, weights, means, cov) -> _Params:
        prec, logdet = _precision_factors(cov)
        return _Params(weights, means, cov, prec, logdet)

    def _e_step(self, X, p: _Params, tangents=None) -> tuple[float, np.ndarray, np.ndarray]:
        """Exact E-step: log-likelihood, responsibilities ``r`` (K, N) (component-major, as
        the M-step reads them) and the unnormalised Karcher gradients ``g_k = sum_n r_kn
        log_{mu_k}(x_n)`` (K, D).

        ``tangents``: the chunks of :meth:`_tangents` at ``p.means`` if the M-step kept
        them (else they are computed here).  Per chunk, every component at once: the
        Mahalanobis distances (:func:`_mahalanobis`), the posterior of the chunk's points
        (:func:`_log_normalise`), and their share of every gradient in one batched
        matrix-vector product; so the next M-step's first Karcher step needs no log map
        of its own.
        """
        n, k = X.shape[0], p.weights.size
        resp, grad, ll = np.empty((k, n)), np.zeros((k, self._st.dim)), 0.0
        const = (p.logdet - 0.5 * self._st.dim * _LOG_2PI + np.log(p.weights))[:, None]
        for sl, v in (self._tangents(X, p.means) if tangents is None else tangents):
            norm, r = _log_normalise(const - 0.5 * _mahalanobis(v, p.prec, self._st), axis=0)
            resp[:, sl] = r
            ll += float(norm.sum())
            grad += np.matmul(r[:, None, :], v)[:, 0]
        return ll, resp, grad

    def _covariances(self, blocks, fourth, nk) -> list[np.ndarray]:
        """Second moments -> covariances: divide by ``n_k``, shrink, floor."""
        s = [b / nk[:, None, None, None] for b in blocks]
        s = _shrink(s, fourth, nk, self.shrinkage, self._st.dim)
        return _add_diagonal(s, np.full(nk.size, float(self.reg_covar)))

    def _mml_weights(self, nk: np.ndarray, old: np.ndarray) -> tuple[np.ndarray, int | None]:
        """MML weights ``alpha_k ∝ max(0, n_k - N_p/2)`` with at most one annihilation.

        Returns the new (unnormalised) weights and the index of the component to remove,
        if any.  Of the components at or below ``N_p / 2`` only the weakest is removed in
        one iteration; the others keep their previous weight until the next E-step has
        handed them the points of the removed one (as in the component-wise CEM^2 of
        Figueiredo and Jain, where every annihilation is followed by new
        responsibilities).  Nothing is removed at ``max(1, min_components)`` components.
        """
        c = nk - 0.5 * self._n_p
        above = c > 0
        w = np.where(above, c / c[above].sum() if above.any() else 1.0, old)
        waiting = np.flatnonzero(~above)
        kill = None
        if waiting.size and nk.size > max(1, self.min_components):
            kill = int(waiting[np.argmin(nk[waiting])])
        return w, kill

    def _m_step(self, X, resp, grad, p: _Params) -> tuple[_Params, np.ndarray, list | None]:
        """One M-step of every component at once, from responsibilities (K, N) and the
        Karcher gradients of the E-step (K, D).

        Means: one Karcher step ``mu_k <- exp_{mu_k}(g_k / n_k)`` from the previous means
        (then up to ``mean_max_iter - 1`` more, all components together, by the
        manifold's ``mean``).  Covariances: the structured second moments of the tangent
        vectors of every point at every new mean, one contraction per structure class
        (:func:`_batched_second_moments`).  Returns the new parameters, the indices of the
        kept components, and those tangent vectors (chunks of :meth:`_tangents`) when they
        fit in :data:`_KEEP_ELEMENTS`, for the E-step (``None`` otherwise).
        """
        nk = resp.sum(axis=1)
        w, kill = self._mml_weights(nk, p.weights)
        keep = np.arange(nk.size) if kill is None else np.delete(np.arange(nk.size), kill)
        w, nk = w[keep], nk[keep]
        r = resp if kill is None else resp[keep]
        empty = nk <= 0  # no responsibility left at all: the component keeps its parameters
        safe = np.where(empty, 1.0, nk)
        m = _as_flat(self.manifold)
        means = m.exp(grad[keep] / safe[:, None], p.means[keep])
        if self.mean_max_iter > 1:
            means = m.mean(X, r, means, self.mean_tol, self.mean_max_iter - 1)
        means[empty] = p.means[keep[empty]]
        lw = self.shrinkage == "ledoit_wolf"
        blocks, fourth = None, 0.0
        kept = [] if keep.size * X.shape[0] * self._st.dim <= _KEEP_ELEMENTS else None
        for sl, v in self._tangents(X, means):
            b, f = _batched_second_moments(v, r[:, sl], self._st, fourth=lw)
            blocks = b if blocks is None else [a + c for a, c in zip(blocks, b)]
            fourth = fourth + f
            if kept is not None:
                kept.append((sl, v))
        cov = self._covariances(blocks, fourth, safe)
        for c, b in enumerate(cov):
            b[empty] = p.cov[c][keep[empty]]
        return self._make_params(w / w.sum(), means, cov), keep, kept

    def _record(self, p: _Params, ll: float, it: int, conv: bool, n: int, t0: float, what: str,
                into: dict | None = None, show: bool | None = None) -> float:
        """Append the record of a round to :attr:`history_` (or update ``into``, adding the
        iterations and seconds), print it if ``show`` (default: if verbose); returns the
        time it was taken."""
        t1 = time.perf_counter()
        rec = {"n_components": int(p.weights.size), "log_likelihood": ll,
               "message_length": self._message_length(p.weights, ll, n), "n_iter": it,
               "converged": conv, "seconds": t1 - t0}
        if into is None:
            self.history_.append(rec)
        else:
            rec["n_iter"] += into["n_iter"]
            rec["seconds"] += into["seconds"]
            into.update(rec)
        if self.verbose if show is None else show:
            print(f"[GeodesicMixture] {what}: {p.weights.size} components, log-lik {ll:.4f}, "
                  f"message length {rec['message_length']:.4f}, {it} iterations"
                  f"{'' if conv else ' (not converged)'}, {t1 - t0:.2f} s", file=sys.stderr)
        return t1

    def _message_length(self, weights: np.ndarray, loglik: float, n: int) -> float:
        k, n_p = weights.size, self._n_p
        return float(0.5 * n_p * np.sum(np.log(n * weights / 12.0)) + 0.5 * k * np.log(n / 12.0)
                     + 0.5 * k * (n_p + 1) - loglik)

    def _initial_means(self, X, k0: int, rng) -> np.ndarray:
        m, n = _as_flat(self.manifold), X.shape[0]
        if not isinstance(self.init, str):
            mu = np.asarray(self.init, dtype=float)
            return self._check_X(mu, "init")
        if self.init == "random":
            return X[rng.choice(n, size=k0, replace=False)].copy()
        # k-means++ (Arthur and Vassilvitskii 2007) with squared geodesic distances
        idx = [int(rng.integers(n))]
        d2 = m.dist(X, X[idx[0]][None]) ** 2
        for _ in range(1, k0):
            tot = d2.sum()
            if tot > 0:
                c = int(rng.choice(n, p=d2 / tot))
            else:  # every point coincides with a seed: any unused point
                c = int(rng.choice(np.setdiff1d(np.arange(n), idx)))
            idx.append(c)
            d2 = np.minimum(d2, m.dist(X, X[c][None]) ** 2)
        return X[idx].copy()

    def _initialize(self, X, k0: int, rng) -> _Params:
        m, st, n = _as_flat(self.manifold), self._st, X.shape[0]
        means = self._initial_means(X, k0, rng)
        k0 = means.shape[0]
        d = st.dim
        # nearest initial mean of every point
        labels = np.empty(n, dtype=np.int64)
        step = max(1, _CHUNK_ELEMENTS // (k0 * X.shape[1]))
        for s in range(0, n, step):
            labels[s:s + step] = np.argmin(m.dist(X[None, s:s + step], means[:, None]), axis=0)
        # global scale: diagonal tangent second moment at the Frechet mean of all data
        # (as far as mean_max_iter Karcher steps from the first mean take it)
        mu0 = m.mean(X, np.ones((1, n)), means[:1], self.mean_tol, self.mean_max_iter)
        g = np.mean(m.log(X, mu0) ** 2, axis=0) * k0 ** (-2.0 / d)
        g = np.maximum(g, 1e-6 * float(np.mean(g)))  # no zero variance from a flat coordinate
        prior = st.gather(np.diag(g)[None])
        per_class = [[] for _ in st.classes]
        counts = np.bincount(labels, minlength=k0).astype(float)
        for k in range(k0):
            idx = np.flatnonzero(labels == k)
            v = m.log(X[idx], means[k][None]) if idx.size else np.zeros((0, d))
            blocks, _ = _second_moments(v, np.ones(idx.size), st)
            for c, b in enumerate(blocks):
                per_class[c].append((b + d * prior[c][0]) / (counts[k] + d))
        cov = _add_diagonal([np.stack(b) for b in per_class], np.full(k0, float(self.reg_covar)))
        return self._make_params(np.full(k0, 1.0 / k0), means, cov)

    def _em(self, X, p: _Params, state, rnd: int, tol: float, max_iter: int):
        """EM at the current components until convergence at ``tol`` or ``max_iter``
        iterations.

        ``state``: the E-step of ``p`` (:meth:`_e_step`).  Every iteration is an M-step
        (:meth:`_m_step`) and an exact E-step, so the log-likelihood tested and returned
        is exact.  Returns the parameters, their kept tangent vectors (or ``None``), the
        log-likelihood, the number of iterations and whether the convergence test passed.
        """
        n = X.shape[0]

        def small(a, b):
            return abs(a - b) / n <= tol * max(1.0, abs(a) / n)

        ll, resp, grad = state
        prev, converged, it, tangents = ll, False, 0, None
        for it in range(1, max_iter + 1):
            tangents = None  # spent: freed before the M-step maps the points again
            p, keep, tangents = self._m_step(X, resp, grad, p)
            killed = keep.size < resp.shape[0]
            ll, resp, grad = self._e_step(X, p, tangents)
            if self.verbose >= 2:
                print(f"[GeodesicMixture]   round {rnd} iter {it}: {p.weights.size} components, "
                      f"mean log-lik {ll / n:.6f}", file=sys.stderr)
            if not killed and small(ll, prev):
                converged = True
                break
            prev = ll
        return p, tangents, ll, it, converged

    def fit(self, X) -> "GeodesicMixture":
        """Fit the mixture to points ``X`` (N, ambient_dim); returns ``self``.

        Raises ``ValueError`` for a bad shape, NaN/inf, points off the manifold, fewer
        points than the ``N_p`` parameters of one component, or bad hyper-parameters.
        Warns with :class:`ConvergenceWarning` if EM hit ``max_iter`` in the round of the
        returned model (which is still returned).
        """
        self._check_params()
        X = self._check_X(X)
        self._st = self._structure
        self._n_p = self.n_parameters_per_component()
        n = X.shape[0]
        if n < self._n_p:
            raise ValueError(f"X has {n} points, fewer than the {self._n_p} free parameters of one "
                             f"component (covariance={self.covariance!r}, dim={self.manifold.dim})")
        if isinstance(self.init, str):
            k0 = self.max_components
            if k0 is None:
                k0 = max(self.min_components, min(50, max(1, n // (5 * self._n_p))))
            if k0 > n:
                raise ValueError(f"max_components={k0} exceeds the number of points {n}")
        else:
            k0 = np.asarray(self.init).shape[0] if np.ndim(self.init) == 2 else 0
            if not (max(1, self.min_components) <= k0 <= n):
                raise ValueError(f"init must be an array (K0, {self.manifold.ambient_dim}) with "
                                 f"min_components <= K0 <= N, got shape {np.shape(self.init)}")
        rng = np.random.default_rng(self.random_state)

        with one_blas_thread():
            self._search(X, k0, rng)
        if not self.converged_:
            warnings.warn(
                f"EM did not converge within max_iter={self.max_iter} iterations in the round of "
                f"the returned model ({self.n_components_} components); increase max_iter or tol",
                ConvergenceWarning, stacklevel=2)
        return self

    def _search(self, X, k0: int, rng) -> None:
        """EM from ``k0`` components, the removal rounds, the model chosen run on to
        ``tol``; sets the fitted attributes."""
        n = X.shape[0]
        t0 = time.perf_counter()
        p = self._initialize(X, k0, rng)
        state = self._e_step(X, p)
        self.history_ = []
        search_tol = self.tol if self.search_tol is None else max(self.tol, self.search_tol)
        best, best_l, stall, total_iter = None, np.inf, 0, 0
        rnd = 0
        while True:
            rnd += 1
            p, tangents, ll, it, conv = self._em(X, p, state, rnd, search_tol, self.max_iter)
            total_iter += it
            t0 = self._record(p, ll, it, conv, n, t0, f"round {rnd}")
            length = self.history_[-1]["message_length"]
            if best is None or length <= best_l:
                best, best_l, best_ll, best_conv, best_round = p, length, ll, conv, rnd
                stall = 0
            else:
                stall += 1
            if p.weights.size <= self.min_components or stall >= self.n_stall:
                break
            # remove the weakest component; the others' tangent vectors are unchanged
            keep = np.delete(np.arange(p.weights.size), int(np.argmin(p.weights)))
            p = p.take(keep)
            if tangents is not None:
                for i, (sl, v) in enumerate(tangents):  # chunk by chunk: one copy at a time
                    tangents[i] = (sl, v[keep])
            state, tangents = self._e_step(X, p, tangents), None
        state = tangents = None
        if search_tol > self.tol:
            # the model chosen stopped at the search's tolerance: EM on to tol, within the
            # round's max_iter iterations
            rec = self.history_[best_round - 1]
            best, _, best_ll, it, best_conv = self._em(X, best, self._e_step(X, best), best_round,
                                                       self.tol, self.max_iter - rec["n_iter"])
            total_iter += it
            self._record(best, best_ll, it, best_conv, n, t0, f"round {best_round} to tol", rec,
                         self.verbose >= 2)
            best_l = rec["message_length"]

        self._set_fitted(best)
        self.message_length_ = best_l
        self.log_likelihood_ = best_ll
        self.converged_ = best_conv
        self.n_iter_ = total_iter
        self.n_features_in_ = int(self.manifold.ambient_dim)
