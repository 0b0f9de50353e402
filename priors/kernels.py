"""Compiled inner loops of the GFMM prior (numba).

The pose marginal of a geodesic mixture needs, for every point, component and bone, a
sphere logarithm; a particle filter needs that for every particle at every frame.  As
numpy array work each step of that computation is a pass over a ``(N, K, B)`` array, so
the time goes to memory traffic and to gathering component parameters for candidate
sets.  The loops here run once over points and, per point, only over the components that
the bound of :class:`priors.pruned.PoseMarginal` leaves in play, keeping everything in
registers: the same arithmetic as the numpy forms they replace, and the same results to
rounding (tests compare them).

The fit of a geodesic mixture (:mod:`priors.gfmm`) has loops of its own over all pairs of
points and components: the sphere log map (:func:`log_pairs`), the Euclidean one
(:func:`diff_pairs`), and the second moments and Mahalanobis distances of small
covariance blocks (:func:`block_moments`, :func:`block_mahalanobis`); they are serial.

Loops marked ``parallel`` split the points over numba's threads (``NUMBA_NUM_THREADS``,
by default one per core).  Every point is computed on its own from inputs drawn before
the loop, so results do not depend on the thread count.  Each is also compiled serial,
and calls with fewer than :data:`SERIAL_BELOW` points run on the calling thread: waking
the threads for a hundred particles costs more than the loop, and when the other cores
are busy (parallel experiments, other jobs) every parallel region waits for a time slice
of each thread (a factored prior's density of 100 particles took 27 ms that way against
7 ms serial, with one core busy elsewhere).  Compiled code is cached beside
the module (``cache=True``); the first call in a fresh checkout compiles (seconds).

Conventions shared by the kernels (all arrays C-contiguous ``float64`` / ``int64``):

* ``x (N, B, 3)`` points (unit bone directions).
* ``ab (nb,)`` the bones with reduced coordinates ("active" bones), in order;
  ``bstart (nb + 1,)`` the first reduced coordinate of each (a bone has one or two).
* ``mu (K, nb, 3)`` component pose means at the active bones; ``e (K, D, 3)`` the frame
  axis of each reduced coordinate at the component mean.
* Block matrices with blocks of at most 2x2 (per bone) in *pair form*: ``M v`` is
  ``diag * v + off * v[swap]`` (see :func:`priors.pruned._pair_form`).

Candidate selection (:func:`_candidates`) is the certificate of
:class:`~priors.pruned.PoseMarginal` applied in one scan instead of fixed widths: the
component of largest upper bound is evaluated exactly, then every component whose bound
is within ``margin`` of the best exact log-weight found so far.  A component skipped at
any point of the scan has ``a_k <= bound_k < best - margin``, and ``best`` only grows,
so the mass left out is below ``K exp(-margin)`` relative to the largest weight.
"""
from __future__ import annotations

import functools
import math
import types

import numpy as np
from numba import njit, prange

__all__ = ["pose_bounds", "pose_log_weights", "sample_block", "log_prob_block", "pose_terms", "log_prob_terms",
           "sample_one_pose", "exp_poses", "log_poses", "log_pairs", "diff_pairs", "block_moments",
           "block_mahalanobis", "logsumexp_rows"]

_LOG_2PI = math.log(2.0 * math.pi)

#: Calls of a parallel kernel with fewer points than this run its serial build.
SERIAL_BELOW = 256


def _parallel(f):
    """Compile ``f`` with ``parallel=True`` and without; the returned function calls the
    serial build when its first argument has fewer than :data:`SERIAL_BELOW` rows.

    The serial build is compiled from a copy of ``f`` under another name, so the two
    builds have their own entries in numba's on-disk cache.
    """
    par = njit(cache=True, parallel=True)(f)
    g = types.FunctionType(f.__code__, f.__globals__, f.__name__ + "_serial", f.__defaults__, f.__closure__)
    g.__qualname__ = f.__qualname__ + "_serial"
    ser = njit(cache=True)(g)

    @functools.wraps(f)
    def call(*args):
        return (ser if args[0].shape[0] < SERIAL_BELOW else par)(*args)

    call.parallel, call.serial = par, ser
    return call


def _ratio_series(n_terms: int) -> tuple[float, ...]:
    """Coefficients of ``theta / sin(theta)`` in powers of ``s = (1 - cos(theta)) / 2``.

    With ``c = cos(theta) = 1 - 2 s``: ``theta / sin(theta) = (asin(sqrt s) / sqrt s)
    (1 - s)^(-1/2)``, the product of ``sum C(2n, n) s^n / (4^n (2n + 1))`` and
    ``sum C(2n, n) s^n / 4^n``.  Every coefficient lies in (0, pi/2], so ``N`` terms err
    by less than ``2 s^N`` for ``s <= 1/2``.
    """
    from fractions import Fraction
    from math import comb

    b = [Fraction(comb(2 * n, n), 4 ** n * (2 * n + 1)) for n in range(n_terms)]
    c = [Fraction(comb(2 * n, n), 4 ** n) for n in range(n_terms)]
    return tuple(float(sum(b[i] * c[n - i] for i in range(n + 1))) for n in range(n_terms))


_RATIO = _ratio_series(21)          # s < 0.15: truncation below 2 * 0.15^21 = 1e-17
_RATIO_S = 0.1
_HALF_S = 0.5


@njit(cache=True, inline="always")
def _ratio(c: float) -> float:
    """``theta / sin(theta)`` of ``c = cos(theta)``.

    With ``s = (1 - c) / 2``: below ``s = 0.1`` (``theta`` under 37 degrees) the series
    :data:`_RATIO`; up to ``s = 0.5`` (90 degrees) the half angle, ``theta / sin(theta)
    = r(theta / 2) / cos(theta / 2)`` with ``cos(theta / 2) = sqrt(1 - s)``, which brings
    the series' argument below 0.15; both in Estrin's scheme (short dependency chains),
    relative error near 1e-16.  Above, ``acos(c) / sqrt(1 - c^2)``.
    """
    if c > 1.0:
        c = 1.0
    elif c < -1.0:
        c = -1.0
    s = 0.5 * (1.0 - c)
    if s >= _HALF_S:
        return math.acos(c) / math.sqrt(max((1.0 - c) * (1.0 + c), 1e-300))
    scale = 1.0
    if s >= _RATIO_S:
        h = math.sqrt(1.0 - s)
        s = 0.5 * (1.0 - h)
        scale = 1.0 / h
    a = _RATIO
    s2 = s * s
    s4 = s2 * s2
    s8 = s4 * s4
    q0 = (a[0] + a[1] * s) + (a[2] + a[3] * s) * s2
    q1 = (a[4] + a[5] * s) + (a[6] + a[7] * s) * s2
    q2 = (a[8] + a[9] * s) + (a[10] + a[11] * s) * s2
    q3 = (a[12] + a[13] * s) + (a[14] + a[15] * s) * s2
    q4 = (a[16] + a[17] * s) + (a[18] + a[19] * s) * s2
    return scale * ((q0 + q1 * s4) + (q2 + q3 * s4) * s8 + (q4 + a[20] * s4) * (s8 * s8))


@njit(cache=True, inline="always")
def _exact_into(k, xn, mu, e, ab, bstart, pd, po, l):
    """Exact ``log_{mu_k}(x)`` of one point into ``l`` (reduced coordinates), and its
    Mahalanobis distance ``|l P_k|^2`` (precision factor in transposed pair form), bone
    by bone: a bone's one or two coordinates and its block of ``P_k`` together."""
    q = 0.0
    for i in range(ab.shape[0]):
        b = ab[i]
        x0, x1, x2 = xn[b, 0], xn[b, 1], xn[b, 2]
        rr = _ratio(mu[k, i, 0] * x0 + mu[k, i, 1] * x1 + mu[k, i, 2] * x2)
        j0 = bstart[i]
        l0 = rr * (e[k, j0, 0] * x0 + e[k, j0, 1] * x1 + e[k, j0, 2] * x2)
        l[j0] = l0
        if bstart[i + 1] - j0 == 2:
            j1 = j0 + 1
            l1 = rr * (e[k, j1, 0] * x0 + e[k, j1, 1] * x1 + e[k, j1, 2] * x2)
            l[j1] = l1
            w0 = pd[k, j0] * l0 + po[k, j0] * l1
            w1 = pd[k, j1] * l1 + po[k, j1] * l0
            q += w0 * w0 + w1 * w1
        else:
            w0 = pd[k, j0] * l0
            q += w0 * w0
    return q


@njit(cache=True, inline="always")
def _sq_pair(k, v, diag, off, swap):
    """``|M_k v|^2`` for a pair-form ``M``."""
    s = 0.0
    for j in range(v.shape[0]):
        w = diag[k, j] * v[j] + off[k, j] * v[swap[j]]
        s += w * w
    return s


@njit(cache=True, inline="always")
def _monomials_into(xn, ab, mono):
    """A point's degree-2 and degree-3 monomials per active bone into ``mono (16 nb,)``
    (the order of :func:`priors.pruned._cubic_coefficients`)."""
    for i in range(ab.shape[0]):
        b = ab[i]
        x0, x1, x2 = xn[b, 0], xn[b, 1], xn[b, 2]
        m00, m11, m22 = x0 * x0, x1 * x1, x2 * x2
        m01, m02, m12 = x0 * x1, x0 * x2, x1 * x2
        o = 16 * i
        mono[o + 0] = m00
        mono[o + 1] = m11
        mono[o + 2] = m22
        mono[o + 3] = m01
        mono[o + 4] = m02
        mono[o + 5] = m12
        mono[o + 6] = m00 * x0
        mono[o + 7] = m11 * x1
        mono[o + 8] = m22 * x2
        mono[o + 9] = m00 * x1
        mono[o + 10] = m00 * x2
        mono[o + 11] = m11 * x0
        mono[o + 12] = m11 * x2
        mono[o + 13] = m22 * x0
        mono[o + 14] = m22 * x1
        mono[o + 15] = m01 * x2


_GROUP = 4          # points whose bounds are computed together (one pass over the coefficients)


@njit(cache=True, inline="always")
def _bounds_into(x, i0, p, ab, coef, base, mono, bnd):
    """Upper bounds of every component's log-weight at points ``x[i0:i0 + p]`` (``p <=
    4``) into ``bnd[:p]`` (``bnd (4, K)``, ``mono (4, 16 nb)`` scratch).

    ``coef (16 nb, K)`` are the bound's coefficients; four points share each pass over
    them, so a row is read once for four products.
    """
    kk = bnd.shape[1]
    nm = coef.shape[0]
    for q in range(p):
        _monomials_into(x[i0 + q], ab, mono[q])
        for k in range(kk):
            bnd[q, k] = 0.0
    if p == 4:
        a0, a1, a2, a3 = bnd[0], bnd[1], bnd[2], bnd[3]
        for m in range(nm):
            v0, v1, v2, v3 = mono[0, m], mono[1, m], mono[2, m], mono[3, m]
            row = coef[m]
            for k in range(kk):
                c = row[k]
                a0[k] += v0 * c
                a1[k] += v1 * c
                a2[k] += v2 * c
                a3[k] += v3 * c
    else:
        for q in range(p):
            aq = bnd[q]
            for m in range(nm):
                v = mono[q, m]
                row = coef[m]
                for k in range(kk):
                    aq[k] += v * row[k]
    for q in range(p):
        for k in range(kk):
            # widened by a hair so that rounding cannot make it smaller than the exact value
            bnd[q, k] = base[k] - 0.5 * bnd[q, k] * (1.0 - 1e-12) - 1e-9


@njit(cache=True)
def pose_bounds(x, coef, base, ab):
    """:func:`_bounds_into` for every point: ``(N, K)``."""
    n, kk = x.shape[0], base.shape[0]
    out = np.empty((n, kk))
    mono = np.empty((_GROUP, coef.shape[0]))
    bnd = np.empty((_GROUP, kk))
    for i0 in range(0, n, _GROUP):
        p = min(_GROUP, n - i0)
        _bounds_into(x, i0, p, ab, coef, base, mono, bnd)
        out[i0:i0 + p] = bnd[:p]
    return out


@njit(cache=True, inline="always")
def _candidates(xn, bnd, margin, base, mu, e, ab, bstart, pd, po, cand, a, ls):
    """Exact log-weights of the components a point's bound leaves in play.

    Fills ``cand[:m]``, ``a[:m]`` and ``ls[:m]`` (the log-map coordinates) and returns
    ``m`` and the largest ``a``; ``bnd (K,)`` are the point's bounds.
    """
    kk = bnd.shape[0]
    kmax = 0
    for k in range(1, kk):
        if bnd[k] > bnd[kmax]:
            kmax = k
    best = base[kmax] - 0.5 * _exact_into(kmax, xn, mu, e, ab, bstart, pd, po, ls[0])
    cand[0] = kmax
    a[0] = best
    m = 1
    for k in range(kk):
        if k == kmax or bnd[k] < best - margin:
            continue
        ak = base[k] - 0.5 * _exact_into(k, xn, mu, e, ab, bstart, pd, po, ls[m])
        cand[m] = k
        a[m] = ak
        m += 1
        if ak > best:
            best = ak
    return m, best


@njit(cache=True, inline="always")
def _scratch(kk, d, nm):
    """Per-thread work space of :func:`_candidates` and :func:`_bounds_into`: candidate
    indices, log-weights, log-map coordinates, monomials and bounds."""
    return (np.empty(kk, np.int64), np.empty(kk), np.empty((kk, d)), np.empty((_GROUP, nm)),
            np.empty((_GROUP, kk)))


@njit(cache=True, inline="always")
def _lse(a, m):
    """``log sum exp`` of ``a[:m]``."""
    top = -np.inf
    for t in range(m):
        if a[t] > top:
            top = a[t]
    s = 0.0
    for t in range(m):
        s += math.exp(a[t] - top)
    return top + math.log(s)


@_parallel
def pose_log_weights(x, coef, margin, base, mu, e, ab, bstart, pd, po, swap):
    """Normalised ``log pi_k(x)`` of every point, ``-inf`` where pruned: ``(N, K)``."""
    n, kk = x.shape[0], base.shape[0]
    d = e.shape[1]
    out = np.full((n, kk), -np.inf)
    nch = max(1, min(n, 64))
    for ch in prange(nch):
        cand, a, ls, mono, bnd = _scratch(kk, d, coef.shape[0])
        lo, hi = ch * n // nch, (ch + 1) * n // nch
        for i0 in range(lo, hi, _GROUP):
            p = min(_GROUP, hi - i0)
            _bounds_into(x, i0, p, ab, coef, base, mono, bnd)
            for q in range(p):
                i = i0 + q
                m, best = _candidates(x[i], bnd[q], margin, base, mu, e, ab, bstart, pd, po, cand, a, ls)
                lse = _lse(a, m)
                for t in range(m):
                    out[i, cand[t]] = a[t] - lse
    return out


@_parallel
def sample_block(x, coef, unif, z, margin, base, mu, e, ab, bstart, pd, po, swap,
                 mean_u, gd, go, cd, co):
    """One ``u`` per point from its conditional mixture: ``(N, D)``.

    ``unif (N,)`` picks the component (inverse CDF over the candidates in scan order),
    ``z (N, D)`` are standard normals; ``u = mean_u[k] + A_k l_k + L_k z`` with the gain
    ``(gd, go)`` and the conditional Cholesky factor ``(cd, co)`` in pair form.
    """
    n, kk = x.shape[0], base.shape[0]
    d = e.shape[1]
    out = np.empty((n, d))
    nch = max(1, min(n, 64))
    for ch in prange(nch):
        cand, a, ls, mono, bnd = _scratch(kk, d, coef.shape[0])
        lo, hi = ch * n // nch, (ch + 1) * n // nch
        for i0 in range(lo, hi, _GROUP):
            p = min(_GROUP, hi - i0)
            _bounds_into(x, i0, p, ab, coef, base, mono, bnd)
            for q in range(p):
                i = i0 + q
                m, best = _candidates(x[i], bnd[q], margin, base, mu, e, ab, bstart, pd, po, cand, a, ls)
                s = 0.0
                for t in range(m):
                    a[t] = math.exp(a[t] - best)
                    s += a[t]
                target = unif[i] * s
                t = 0
                acc = a[0]
                while acc <= target and t < m - 1:
                    t += 1
                    acc += a[t]
                k = cand[t]
                l = ls[t]
                for j in range(d):
                    sj = swap[j]
                    out[i, j] = (mean_u[k, j] + gd[k, j] * l[j] + go[k, j] * l[sj]
                                 + cd[k, j] * z[i, j] + co[k, j] * z[i, sj])
    return out


@njit(cache=True, inline="always")
def _mixture_term(k, ui, l, mean_u, gd, go, qd, qo, swap, res):
    """``-|(u - mean_u - A_k l) P_k|^2 / 2`` for one component."""
    for j in range(ui.shape[0]):
        sj = swap[j]
        res[j] = ui[j] - mean_u[k, j] - gd[k, j] * l[j] - go[k, j] * l[sj]
    return -0.5 * _sq_pair(k, res, qd, qo, swap)


@_parallel
def log_prob_block(x, u, coef, margin, base, mu, e, ab, bstart, pd, po, swap,
                   mean_u, gd, go, qd, qo, logdet_c):
    """``log p(u | x)`` per point over the components the pose bound keeps: ``(N,)``.

    ``(qd, qo)`` is the conditional precision factor in transposed pair form
    (``w = r P``), ``logdet_c`` its log-determinant.  The left-out components weigh
    less than ``e^-21`` of the kept ones, so this is the full mixture's density to
    1e-9 relative except at velocities that every kept component finds far less
    likely than a left-out one does (see :meth:`priors.kinematic.GFMMPrior.log_prob`).
    ``margin = inf`` keeps every component: the exact density.
    """
    n, kk = x.shape[0], base.shape[0]
    d = e.shape[1]
    out = np.empty(n)
    nch = max(1, min(n, 64))
    half = 0.5 * d * _LOG_2PI
    for ch in prange(nch):
        cand, a, ls, mono, bnd = _scratch(kk, d, coef.shape[0])
        res = np.empty(d)
        lo, hi = ch * n // nch, (ch + 1) * n // nch
        for i0 in range(lo, hi, _GROUP):
            p = min(_GROUP, hi - i0)
            _bounds_into(x, i0, p, ab, coef, base, mono, bnd)
            for q in range(p):
                i = i0 + q
                ui = u[i]
                m, best = _candidates(x[i], bnd[q], margin, base, mu, e, ab, bstart, pd, po, cand, a, ls)
                lse_pose = _lse(a, m)
                for t in range(m):
                    k = cand[t]
                    a[t] = a[t] - lse_pose + _mixture_term(k, ui, ls[t], mean_u, gd, go, qd, qo, swap, res) \
                        + logdet_c[k] - half
                out[i] = _lse(a, m)
    return out


@_parallel
def pose_terms(x, coef, margin, base, mu, e, ab, bstart, pd, po, swap):
    """The pose part of :func:`log_prob_block`, which does not depend on the velocity.

    Per point, the components the pose bound keeps in the order :func:`log_prob_block`
    scans them, their normalised pose log-weights ``log pi_k(x)`` and their log-map
    coordinates ``l_k(x)``: ``cand (N, K)`` (the first ``count[i]`` entries of row
    ``i``), ``logw (N, K)``, ``coords (N, K, D)`` and ``count (N,)``.  With them
    :func:`log_prob_terms` gives :func:`log_prob_block`'s values to the digit for any
    velocities at the same points (a sampler that moves the velocity and keeps the pose
    computes this once).
    """
    n, kk = x.shape[0], base.shape[0]
    d = e.shape[1]
    cands = np.zeros((n, kk), np.int64)
    logw = np.full((n, kk), -np.inf)
    coords = np.zeros((n, kk, d))
    count = np.zeros(n, np.int64)
    nch = max(1, min(n, 64))
    for ch in prange(nch):
        cand, a, ls, mono, bnd = _scratch(kk, d, coef.shape[0])
        lo, hi = ch * n // nch, (ch + 1) * n // nch
        for i0 in range(lo, hi, _GROUP):
            p = min(_GROUP, hi - i0)
            _bounds_into(x, i0, p, ab, coef, base, mono, bnd)
            for q in range(p):
                i = i0 + q
                m, best = _candidates(x[i], bnd[q], margin, base, mu, e, ab, bstart, pd, po, cand, a, ls)
                lse_pose = _lse(a, m)
                count[i] = m
                for t in range(m):
                    cands[i, t] = cand[t]
                    logw[i, t] = a[t] - lse_pose
                    for j in range(d):
                        coords[i, t, j] = ls[t, j]
    return cands, logw, coords, count


@_parallel
def log_prob_terms(u, cands, logw, coords, count, mean_u, gd, go, qd, qo, logdet_c, swap):
    """:func:`log_prob_block` from the pose part :func:`pose_terms` of the same points:
    ``log p(u | x)`` per point, ``(N,)``, the same arithmetic in the same order."""
    n, d = u.shape
    out = np.empty(n)
    half = 0.5 * d * _LOG_2PI
    nch = max(1, min(n, 64))
    for ch in prange(nch):
        a = np.empty(cands.shape[1])
        res = np.empty(d)
        for i in range(ch * n // nch, (ch + 1) * n // nch):
            ui = u[i]
            m = count[i]
            for t in range(m):
                k = cands[i, t]
                a[t] = logw[i, t] + _mixture_term(k, ui, coords[i, t], mean_u, gd, go, qd, qo, swap, res) \
                    + logdet_c[k] - half
            out[i] = _lse(a, m)
    return out


@njit(cache=True)
def sample_one_pose(cdf, unif, z, means, lptr, lcol, lval, pose, frames, rows, cols, vals):
    """Next poses ``(n, B, 3)`` from one conditioned pose.

    Parameters
    ----------
    cdf : (K,) cumulative component weights (last entry 1)
    unif : (n,) uniforms picking the components; z : (n, D) standard normals
    means : (K, D) velocity means
    lptr, lcol, lval : the components' lower Cholesky factors in compressed rows over
        their common sparsity pattern: row ``j`` holds ``lval[k, p]`` at columns
        ``lcol[p]`` for ``p`` in ``lptr[j]:lptr[j + 1]`` (a bone-block factor keeps about
        a sixth of a dense one's entries)
    pose : (B, 3) the conditioning pose; frames : (B, 2, 3) its tangent frames
    rows, cols, vals : the nonzero entries of the manifold's ``coords`` matrix (reduced
        coordinate, full column ``2 b + axis``, value)

    Serial (one core).  The exponential map per bone uses Taylor series of ``cos`` and
    ``sin(t)/t`` below ``t = 0.2`` (truncation error below 1e-17).
    """
    n, d = z.shape
    kk = cdf.shape[0]
    nbones = pose.shape[0]
    out = np.empty((n, nbones, 3))
    v = np.empty(d)
    full = np.empty(2 * nbones)
    top = 1
    while top < kk:
        top <<= 1
    for i in range(n):
        # first k with cdf[k] > q: a branch-free binary search over power-of-two steps
        q = unif[i]
        k = 0
        step = top
        while step > 0:
            if k + step < kk:
                k += step * (cdf[k + step - 1] <= q)
            step >>= 1
        k = min(k, kk - 1)
        for j in range(d):
            acc = means[k, j]
            for p in range(lptr[j], lptr[j + 1]):
                acc += lval[k, p] * z[i, lcol[p]]
            v[j] = acc
        for c in range(2 * nbones):
            full[c] = 0.0
        for t in range(rows.shape[0]):
            full[cols[t]] += vals[t] * v[rows[t]]
        for b in range(nbones):
            f0 = full[2 * b]
            f1 = full[2 * b + 1]
            _exp_bone(pose[b], f0 * frames[b, 0, 0] + f1 * frames[b, 1, 0],
                      f0 * frames[b, 0, 1] + f1 * frames[b, 1, 1],
                      f0 * frames[b, 0, 2] + f1 * frames[b, 1, 2], out[i, b])
    return out


@njit(cache=True, inline="always")
def _exp_bone(xb, t0, t1, t2, out):
    """``exp_x(t)`` on S^2 for one bone, renormalised, into ``out`` (3,)."""
    th2 = t0 * t0 + t1 * t1 + t2 * t2
    if th2 < 0.04:
        # Taylor series to theta^10; below theta = 0.2 the next terms are under 1e-17
        cs = 1.0 - th2 * (1.0 / 2.0 - th2 * (1.0 / 24.0 - th2 * (1.0 / 720.0 - th2 * (
            1.0 / 40320.0 - th2 * (1.0 / 3628800.0)))))
        sc = 1.0 - th2 * (1.0 / 6.0 - th2 * (1.0 / 120.0 - th2 * (1.0 / 5040.0 - th2 * (
            1.0 / 362880.0 - th2 * (1.0 / 39916800.0)))))
    else:
        th = math.sqrt(th2)
        cs = math.cos(th)
        sc = math.sin(th) / th
    y0 = cs * xb[0] + sc * t0
    y1 = cs * xb[1] + sc * t1
    y2 = cs * xb[2] + sc * t2
    nrm = 1.0 / math.sqrt(y0 * y0 + y1 * y1 + y2 * y2)
    out[0] = y0 * nrm
    out[1] = y1 * nrm
    out[2] = y2 * nrm


@_parallel
def exp_poses(x, v, scale, reference, basis, rows, cols, vals):
    """``exp_x(v / scale)`` for points ``x (N, B, 3)`` and reduced coordinates ``v (N, D)``.

    The frame at each bone is the reference basis carried to ``x`` by
    :func:`priors.manifold.parallel_transport`, as in :meth:`BoneSpheres.exp`; ``rows,
    cols, vals`` are the nonzero entries of the manifold's ``coords`` matrix.
    """
    n, nb = x.shape[0], x.shape[1]
    out = np.empty_like(x)
    inv = 1.0 / scale
    for i in prange(n):
        full = np.zeros(2 * nb)
        for t in range(rows.shape[0]):
            full[cols[t]] += vals[t] * v[i, rows[t]]
        for b in range(nb):
            xb = x[i, b]
            f0 = full[2 * b] * inv
            f1 = full[2 * b + 1] * inv
            w0 = f0 * basis[b, 0, 0] + f1 * basis[b, 1, 0]
            w1 = f0 * basis[b, 0, 1] + f1 * basis[b, 1, 1]
            w2 = f0 * basis[b, 0, 2] + f1 * basis[b, 1, 2]
            den = max(1.0 + reference[b, 0] * xb[0] + reference[b, 1] * xb[1] + reference[b, 2] * xb[2], 1e-12)
            q = (xb[0] * w0 + xb[1] * w1 + xb[2] * w2) / den
            _exp_bone(xb, w0 - q * (reference[b, 0] + xb[0]), w1 - q * (reference[b, 1] + xb[1]),
                      w2 - q * (reference[b, 2] + xb[2]), out[i, b])
    return out


def _asin_series(n_terms: int) -> tuple[float, ...]:
    """Coefficients of ``asin(s) / s`` in powers of ``s^2``: ``C(2n, n) / (4^n (2n + 1))``."""
    from math import comb

    return tuple(comb(2 * n, n) / (4 ** n * (2 * n + 1)) for n in range(n_terms))


_ASIN = _asin_series(9)             # s < 0.1: the next term is below 1e-19


@_parallel
def log_poses(x, y, scale, reference, basis, src):
    """``scale * log_x(y)`` in reduced coordinates: ``(N, D)``.

    ``x`` is ``(N, B, 3)`` or one point ``(1, B, 3)`` for every ``y (N, B, 3)``; the frame
    at each bone is the reference basis carried to ``x`` (as :meth:`BoneSpheres.log`),
    ``src (D,)`` the full column ``2 b + axis`` of each reduced coordinate.  With ``t`` the
    projection of ``y`` on the frame and ``s = |t|``, the coordinates are ``t theta / s``,
    ``theta = atan2(s, x . y)``; below ``s = 0.1`` (and ``x . y > 0``) ``theta / s =
    asin(s) / s`` by its series.  A row whose bone points exactly opposite to its base
    (the log map's cut locus) is NaN; callers redo those rows with
    :meth:`BoneSpheres.log`, which picks a direction there.
    """
    n, nb = y.shape[0], y.shape[1]
    d = src.shape[0]
    one = x.shape[0] == 1
    out = np.empty((n, d))
    nch = max(1, min(n, 64))
    for ch in prange(nch):
        full = np.empty(2 * nb)
        for i in range(ch * n // nch, (ch + 1) * n // nch):
            xi = x[0] if one else x[i]
            for b in range(nb):
                xb = xi[b]
                yb = y[i, b]
                den = max(1.0 + reference[b, 0] * xb[0] + reference[b, 1] * xb[1] + reference[b, 2] * xb[2],
                          1e-12)
                c = xb[0] * yb[0] + xb[1] * yb[1] + xb[2] * yb[2]
                ry = reference[b, 0] * yb[0] + reference[b, 1] * yb[1] + reference[b, 2] * yb[2]
                g = (ry + c) / den
                e0 = basis[b, 0]
                e1 = basis[b, 1]
                # (e - (x . e) / (1 + r . x) (r + x)) . y
                t0 = (e0[0] * yb[0] + e0[1] * yb[1] + e0[2] * yb[2]) - (e0[0] * xb[0] + e0[1] * xb[1] + e0[2] * xb[2]) * g
                t1 = (e1[0] * yb[0] + e1[1] * yb[1] + e1[2] * yb[2]) - (e1[0] * xb[0] + e1[1] * xb[1] + e1[2] * xb[2]) * g
                s2 = t0 * t0 + t1 * t1
                if s2 < 0.01 and c > 0.0:
                    a = _ASIN
                    f = a[8]
                    for q in range(7, -1, -1):
                        f = f * s2 + a[q]
                elif s2 < 1e-24 and c < 0.0:
                    f = np.nan
                else:
                    sq = math.sqrt(s2)
                    f = math.atan2(sq, c) / sq
                full[2 * b] = t0 * f * scale
                full[2 * b + 1] = t1 * f * scale
            for j in range(d):
                out[i, j] = full[src[j]]
    return out


@njit(cache=True)
def log_pairs(x, base, frames, ab, src, out):
    """``log_{base_k}(x_n)`` in reduced coordinates for every point and every base point,
    written into ``out (K, N, D)`` (which may be a slice of a wider array): the all-pairs
    form of :meth:`priors.manifold.BoneSpheres.log`.

    ``x (N, B, 3)`` points, ``base (K, B, 3)`` base points, ``frames (K, B, 2, 3)`` the
    tangent frames at the base points, ``ab`` the bones with reduced coordinates and
    ``src (D,)`` the full column ``2 b + axis`` of each reduced coordinate.  With
    ``c = base . x = cos theta`` and ``t`` the projection of ``x`` on the frame (``|t| =
    sin theta``), the coordinates are ``t theta / sin theta``: :func:`_ratio` of ``c`` up
    to 90 degrees, and beyond, with ``phi = pi - theta``, ``theta / sin theta = pi / |t| -
    phi / sin phi`` (``_ratio(-c)``), so no pair needs an inverse trigonometric function
    below 90 degrees and none needs ``atan2`` (the loop's cost: 40 ms against 70 with
    ``atan2`` for 30 means and 20,000 points on (S^2)^3).  A pair whose bone points
    exactly opposite to its base is NaN; the result counts them, and the caller redoes
    those with the numpy form, which picks a direction there.

    Serial: a mixture's fit calls it a few times per EM iteration, hundreds of times in
    all, and with another job on the other core every parallel region waits for both
    threads (the (S^2)^3 benchmark of ``benchmarks/gfmm_fit.py --peer`` took 17.8 s of
    CPU time and 45 s wall with two threads against 8.3 s and 14 s with this loop).
    """
    n, nb = x.shape[0], x.shape[1]
    kk, d = base.shape[0], src.shape[0]
    anti = 0
    full = np.zeros(2 * nb)
    for k in range(kk):
        for i in range(n):
            for q in range(ab.shape[0]):
                b = ab[q]
                x0, x1, x2 = x[i, b, 0], x[i, b, 1], x[i, b, 2]
                c = base[k, b, 0] * x0 + base[k, b, 1] * x1 + base[k, b, 2] * x2
                t0 = frames[k, b, 0, 0] * x0 + frames[k, b, 0, 1] * x1 + frames[k, b, 0, 2] * x2
                t1 = frames[k, b, 1, 0] * x0 + frames[k, b, 1, 1] * x1 + frames[k, b, 1, 2] * x2
                if c >= 0.0:
                    f = _ratio(c)
                else:
                    s2 = t0 * t0 + t1 * t1
                    if s2 < 1e-24:
                        f = np.nan
                        anti += 1
                    else:
                        f = math.pi / math.sqrt(s2) - _ratio(-c)
                full[2 * b] = t0 * f
                full[2 * b + 1] = t1 * f
            for j in range(d):
                out[k, i, j] = full[src[j]]
    return anti


@njit(cache=True)
def diff_pairs(x, base, out):
    """``x_n - base_k`` for points ``x (N, d)`` and base points ``base (K, d)`` into ``out
    (K, N, d)`` (which may be a slice of a wider array): the all-pairs log map of a
    Euclidean factor, without numpy's loop of ``d``-element rows into a strided output
    (for ``d = 6`` three times slower)."""
    for k in range(base.shape[0]):
        for i in range(x.shape[0]):
            for j in range(x.shape[1]):
                out[k, i, j] = x[i, j] - base[k, j]


# -- a geodesic mixture's EM over tangent vectors ``v (K, N, D)``, ``log_{mu_k}(x_n)`` -------
# Blocks of one covariance structure class: ``idx (G, s)``, the coordinates of each of
# ``G`` blocks of size ``s``.  numpy's batched products over ``(K, G)`` with ``s`` of 2 to
# 4 spend their time gathering and copying (a whole-body pose x velocity model, 40
# components, 5,000 points, 11 blocks of 4: 112 ms for the second moments and 128 ms for
# the Mahalanobis distances against 32 and 24 ms here); a full covariance stays a BLAS
# product in :mod:`priors.gfmm`.  Serial, as :func:`log_pairs`.


@njit(cache=True)
def block_moments(v, r, idx, fourth):
    """``S[k, g] = sum_n r[k, n] v_kng v_kng^T`` with ``v_kng = v[k, n, idx[g]]``: ``(K, G,
    s, s)``, and ``F[k] = sum_n r[k, n] sum_g |v_kng|^4`` (zeros unless ``fourth``).
    Points of zero weight are skipped."""
    kk, n = v.shape[0], v.shape[1]
    gg, sb = idx.shape
    out = np.zeros((kk, gg, sb, sb))
    f4 = np.zeros(kk)
    acc = np.empty((gg, sb, sb))
    vb = np.empty(sb)
    for k in range(kk):
        acc[:] = 0.0
        f = 0.0
        for i in range(n):
            w = r[k, i]
            if w == 0.0:
                continue
            t = 0.0
            for g in range(gg):
                nrm = 0.0
                for a in range(sb):
                    x = v[k, i, idx[g, a]]
                    vb[a] = x
                    nrm += x * x
                t += nrm * nrm
                for a in range(sb):
                    wa = w * vb[a]
                    for c in range(a, sb):
                        acc[g, a, c] += wa * vb[c]
            f += w * t
        for g in range(gg):
            for a in range(sb):
                for c in range(a, sb):
                    out[k, g, a, c] = acc[g, a, c]
                    out[k, g, c, a] = acc[g, a, c]
        if fourth:
            f4[k] = f
    return out, f4


@njit(cache=True)
def block_mahalanobis(v, prec, idx):
    """``sum_g |v_kng P_kg|^2`` for upper-triangular factors ``prec (K, G, s, s)``:
    ``(K, N)``."""
    kk, n = v.shape[0], v.shape[1]
    gg, sb = idx.shape
    out = np.empty((kk, n))
    vb = np.empty(sb)
    for k in range(kk):
        for i in range(n):
            m = 0.0
            for g in range(gg):
                for a in range(sb):
                    vb[a] = v[k, i, idx[g, a]]
                for c in range(sb):
                    y = 0.0
                    for a in range(c + 1):
                        y += vb[a] * prec[k, g, a, c]
                    m += y * y
            out[k, i] = m
    return out


@_parallel
def logsumexp_rows(a):
    """``log sum_k exp(a[i, k])`` per row of ``a (n, K)``: ``(n,)``; NaN for a row
    holding a NaN."""
    n, kk = a.shape
    out = np.empty(n)
    for i in prange(n):
        top = -np.inf
        for k in range(kk):
            v = a[i, k]
            if v != v:                       # NaN: the row's sum is NaN
                top = v
                break
            if v > top:
                top = v
        if top != top:
            out[i] = np.nan
            continue
        if top == -np.inf:
            out[i] = -np.inf
            continue
        s = 0.0
        for k in range(kk):
            g = a[i, k] - top
            if g > -50.0:                    # below, a term is under 2e-22 of the sum
                s += math.exp(g)
        out[i] = top + math.log(s)
    return out
