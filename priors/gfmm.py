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
is the weighted Frechet (Karcher) mean on ``M``, started at the previous mean; the
covariance is the weighted second moment of the tangent vectors at the new mean
(structured, optionally shrunk, floored).  When EM has converged at ``K`` components the
message length

    L = N_p/2 sum_k log(N alpha_k / 12) + K/2 log(N/12) + K (N_p + 1)/2 - log-lik

(Figueiredo and Jain, eq. 15) is recorded, the weakest component is removed, and EM runs
again.  The model of lowest ``L`` is returned (ties go to the smaller model); the search
stops at ``min_components`` or after ``n_stall`` removals without a lower ``L``.

**Where this differs from the authors' Matlab code** (see the project's reference
notes).  Densities, responsibilities and the log-likelihood are evaluated in the log
domain from Cholesky factors of the precisions (no ``inv``/``det``, no ``realmin``
offsets).  ``N_p`` counts the free parameters of the chosen structure (a block of size
``b`` has ``b (b + 1) / 2``).  Updates are blockwise (all components per iteration), and
the responsibility columns of annihilated components are dropped with them.  Shrinkage
uses the component's effective count ``n_k``.  The convergence test is on the mean
log-likelihood per point, relative above one nat and absolute below (it does not stall
when the log-likelihood is near zero).  Samples come from every component, in random order.
"""
from __future__ import annotations

import sys
import time
import warnings
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from scipy.special import logsumexp

from priors.manifold import BoneSpheres, ProductManifold

__all__ = ["GeodesicMixture", "ConvergenceWarning", "NotFittedError"]

_LOG_2PI = float(np.log(2.0 * np.pi))
#: Bound on ``K * n * max(ambient_dim, dim)`` per E-step chunk (float64 elements).
_CHUNK_ELEMENTS = 2**21
#: In the mean and covariance updates a component drops the points whose responsibility
#: is at most ``_SUPPORT_MASS * n_k / N``; together they carry at most this fraction of
#: its mass, so the update is exact to that relative precision and costs ``O(n_k)``.
_SUPPORT_MASS = 1e-8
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
        else:
            vg = np.moveaxis(v[..., idx], 2, 1)  # (K, G, n, s)
            y = np.matmul(vg, p)
            out += np.einsum("kgns,kgns->kn", y, y)
    return out


def _second_moments(v: np.ndarray, w: np.ndarray, st: _Structure) -> tuple[list[np.ndarray], float]:
    """Structured ``sum_n w_n v_n v_n^T`` for one component, and ``sum_n w_n |P(v_n v_n^T)|_F^2``.

    ``v`` (m, D), ``w`` (m,).  Returns blocks ``(G, s, s)`` per class and the weighted sum of
    squared Frobenius norms of the structured outer products (needed by Ledoit-Wolf).
    """
    blocks, fourth = [], 0.0
    for idx in st.classes:
        vg = v[:, idx]                                    # (m, G, s)
        if idx.shape[1] == 1:
            sq = vg[..., 0] ** 2                          # (m, G)
            blocks.append((w @ sq)[:, None, None])
            fourth += float(w @ np.sum(sq * sq, axis=1))
        else:
            vt = np.moveaxis(vg, 0, 1)                    # (G, m, s)
            blocks.append(np.matmul(np.swapaxes(vt * w[None, :, None], 1, 2), vt))
            nrm2 = np.sum(vg * vg, axis=2)                # (m, G)
            fourth += float(w @ np.sum(nrm2 * nrm2, axis=1))
    return blocks, fourth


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
        Stop after this many removal rounds in a row without a lower message length.
    mean_tol, mean_max_iter : float, int
        Tolerance (radians of a step) and iteration cap of the Frechet mean in each M-step.
    init : {"kmeans++", "random"} or ndarray, shape (K0, ambient_dim)
        Initial means: k-means++ seeding with geodesic distances, distinct random data
        points, or given points.
    random_state : int, numpy.random.Generator or None
        Source of all randomness of the fit (a Generator is used, and advanced, as is).
    verbose : int
        ``1``: one line per removal round on stderr (components, log-likelihood, message
        length, iterations, seconds); ``2``: also one line per EM iteration.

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

    The M-step of a component uses only its *support*, the points whose responsibility
    exceeds ``1e-8 n_k / N`` (together the others carry at most ``1e-8`` of its mass), so
    its Frechet mean and covariance cost ``O(n_k)`` rather than ``O(N)``.  The tangent
    vectors of the support at the new mean also give the new log densities of those
    points; the E-step recomputes all ``N x K`` densities only every
    ``_full_e_every`` (10) iterations, before accepting convergence, and at the end of
    every round.  The log-likelihoods reported, compared and stored are exact.

    The covariance is the weighted second moment of ``log_{mu_k}(x_n)`` without
    subtracting its weighted mean: it is the maximum-likelihood covariance of a
    zero-mean tangent Gaussian at ``mu_k``, and at the Frechet mean that weighted tangent
    mean vanishes anyway.

    Initial covariances: each point is assigned to its nearest initial mean; a
    component's covariance is the structured second moment of its cell at its mean,
    blended as ``(n_c S_c + D S_0) / (n_c + D)`` with ``S_0`` the diagonal of the data's
    tangent second moment at its Frechet mean scaled by ``K0^(-2/D)`` (a cell's share of
    the volume), so small cells start with a sensible, positive-definite covariance.
    """

    #: Iterations between full E-steps (support-only density updates in between).
    _full_e_every: int = 10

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
        mean_tol: float = 1e-9,
        mean_max_iter: int = 30,
        init: str | np.ndarray = "kmeans++",
        random_state: int | np.random.Generator | None = None,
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
        for name in ("reg_covar", "tol", "mean_tol"):
            v = getattr(self, name)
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
    def _log_gauss(self, X: np.ndarray, means: np.ndarray, prec: Sequence[np.ndarray],
                   logdet: np.ndarray, st: _Structure) -> np.ndarray:
        """``log N(log_{mu_k}(x_n); 0, Sigma_k)`` for every point and component: (N, K).

        Chunked over points so that the tangent vectors of one chunk, ``(K, n, D)``, stay
        within :data:`_CHUNK_ELEMENTS`.
        """
        m = _as_flat(self.manifold)
        n, k, d = X.shape[0], means.shape[0], st.dim
        step = max(1, _CHUNK_ELEMENTS // (k * max(d, X.shape[1])))
        out = np.empty((n, k))
        const = logdet - 0.5 * d * _LOG_2PI
        for s in range(0, n, step):
            v = m.log(X[None, s:s + step], means[:, None])        # (K, n, D)
            out[s:s + step] = (const[:, None] - 0.5 * _mahalanobis(v, prec, st)).T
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
        return logsumexp(self._weighted(X), axis=1)

    def score(self, X) -> float:
        """Mean log density per point (nats)."""
        return float(np.mean(self.score_samples(X)))

    def predict_proba(self, X) -> np.ndarray:
        """Responsibilities ``p(k | x)``, shape (N, K)."""
        lw = self._weighted(X)
        return np.exp(lw - logsumexp(lw, axis=1, keepdims=True))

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

    def _full_log_dens(self, X, p: _Params) -> np.ndarray:
        return self._log_gauss(X, p.means, p.prec, p.logdet, self._st)

    @staticmethod
    def _posterior(logd: np.ndarray, weights: np.ndarray) -> tuple[float, np.ndarray]:
        """Log-likelihood and responsibilities from log component densities (N, K)."""
        lw = logd + np.log(weights)
        norm = logsumexp(lw, axis=1)
        return float(norm.sum()), np.exp(lw - norm[:, None])

    def _component_update(self, X, r, mean, nk):
        """Frechet mean and structured second moment of one component from its support."""
        m, n = _as_flat(self.manifold), X.shape[0]
        sup = np.flatnonzero(r > _SUPPORT_MASS * nk / n)
        xs, ws = X[sup], r[sup]
        mu = m.mean(xs, ws[None], mean[None], self.mean_tol, self.mean_max_iter)[0]
        v = m.log(xs, mu[None])                                    # (m, D)
        blocks, fourth = _second_moments(v, ws, self._st)
        return mu, blocks, fourth, sup, v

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

    def _m_step(self, X, resp, p: _Params) -> tuple[_Params, np.ndarray, list]:
        """One M-step from responsibilities (N, K).

        Returns the new parameters, the indices of the kept components, and for every
        kept component ``(support, log densities of the support at the new parameters)``
        (``None`` for a component without responsibility).
        """
        nk = resp.sum(axis=0)
        w, kill = self._mml_weights(nk, p.weights)
        keep = np.arange(nk.size) if kill is None else np.delete(np.arange(nk.size), kill)
        w, nk = w[keep], nk[keep]
        means = p.means[keep].copy()
        per_class = [[] for _ in self._st.classes]
        fourth = np.zeros(keep.size)
        empty = nk <= 0  # no responsibility left at all: the component keeps its parameters
        tangent = []
        for j, k in enumerate(keep):
            if empty[j]:
                blocks = [np.zeros_like(b[k]) for b in p.cov]
                tangent.append(None)
            else:
                means[j], blocks, fourth[j], sup, v = self._component_update(X, resp[:, k], p.means[k], nk[j])
                tangent.append((sup, v))
            for c, b in enumerate(blocks):
                per_class[c].append(b)
        cov = self._covariances([np.stack(b) for b in per_class], fourth, np.where(empty, 1.0, nk))
        for c, b in enumerate(cov):
            b[empty] = p.cov[c][keep[empty]]
        new = self._make_params(w / w.sum(), means, cov)
        const = new.logdet - 0.5 * self._st.dim * _LOG_2PI
        support = []
        for j, t in enumerate(tangent):
            if t is None:
                support.append(None)
                continue
            sup, v = t
            maha = _mahalanobis(v[None], [q[j:j + 1] for q in new.prec], self._st)[0]
            support.append((sup, const[j] - 0.5 * maha))
        return new, keep, support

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

    def _em(self, X, p: _Params, logd: np.ndarray, rnd: int):
        """EM at the current components until convergence or ``max_iter``.

        ``logd`` (N, K) holds the exact log component densities of ``p``.  Between full
        E-steps only the densities of every component's support (the points its M-step
        used, see :data:`_SUPPORT_MASS`) are refreshed; they come for free from the
        M-step's tangent vectors.  The entries outside the supports carry responsibilities
        below ``1e-8 n_k / N`` and are recomputed by a full E-step every
        :attr:`_full_e_every` iterations, before convergence is accepted, and at the end
        of the round, so the log-likelihood returned (and tested) is exact.

        Returns the parameters, their exact log densities, the log-likelihood, the
        number of iterations and whether the convergence test passed.
        """
        n = X.shape[0]

        def small(a, b):
            return abs(a - b) / n <= self.tol * max(1.0, abs(a) / n)

        ll, resp = self._posterior(logd, p.weights)
        prev, exact, since_full = ll, True, 0
        converged, it = False, 0
        for it in range(1, self.max_iter + 1):
            p, keep, support = self._m_step(X, resp, p)
            killed = keep.size < logd.shape[1]
            logd = logd[:, keep]
            since_full += 1
            if since_full >= self._full_e_every:
                logd, exact, since_full = self._full_log_dens(X, p), True, 0
            else:
                for j, su in enumerate(support):
                    if su is not None:
                        logd[su[0], j] = su[1]
                exact = False
            ll, resp = self._posterior(logd, p.weights)
            if self.verbose >= 2:
                print(f"[GeodesicMixture]   round {rnd} iter {it}: {p.weights.size} components, "
                      f"mean log-lik {ll / n:.6f}{'' if exact else ' (support update)'}", file=sys.stderr)
            if not killed and small(ll, prev):
                if not exact:  # accept only on exact densities
                    logd, exact, since_full = self._full_log_dens(X, p), True, 0
                    ll, resp = self._posterior(logd, p.weights)
                if small(ll, prev):
                    converged = True
                    break
            prev = ll
        if not exact:
            logd = self._full_log_dens(X, p)
            ll, _ = self._posterior(logd, p.weights)
        return p, logd, ll, it, converged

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

        t0 = time.perf_counter()
        p = self._initialize(X, k0, rng)
        logd = self._full_log_dens(X, p)
        self.history_ = []
        best, best_l, stall, total_iter = None, np.inf, 0, 0
        rnd = 0
        while True:
            rnd += 1
            p, logd, ll, it, conv = self._em(X, p, logd, rnd)
            total_iter += it
            length = self._message_length(p.weights, ll, n)
            t1 = time.perf_counter()
            self.history_.append({"n_components": int(p.weights.size), "log_likelihood": ll,
                                  "message_length": length, "n_iter": it, "converged": conv,
                                  "seconds": t1 - t0})
            if self.verbose:
                print(f"[GeodesicMixture] round {rnd}: {p.weights.size} components, log-lik {ll:.4f}, "
                      f"message length {length:.4f}, {it} iterations{'' if conv else ' (not converged)'}, "
                      f"{t1 - t0:.2f} s", file=sys.stderr)
            t0 = t1
            if best is None or length <= best_l:
                best, best_l, best_ll, best_conv = p, length, ll, conv
                stall = 0
            else:
                stall += 1
            if p.weights.size <= self.min_components or stall >= self.n_stall:
                break
            # remove the weakest component; the others' densities are unchanged
            keep = np.delete(np.arange(p.weights.size), int(np.argmin(p.weights)))
            p, logd = p.take(keep), logd[:, keep]

        self._set_fitted(best)
        self.message_length_ = best_l
        self.log_likelihood_ = best_ll
        self.converged_ = best_conv
        self.n_iter_ = total_iter
        self.n_features_in_ = int(self.manifold.ambient_dim)
        if not best_conv:
            warnings.warn(
                f"EM did not converge within max_iter={self.max_iter} iterations in the round of "
                f"the returned model ({best.weights.size} components); increase max_iter or tol",
                ConvergenceWarning, stacklevel=2)
        return self
