"""Geometry of the pose manifold: unit spheres, their tangent frames, and products.

A pose is the direction of every bone, one point on the unit sphere S^2 per bone.  On
S^2 the Riemannian exponential and logarithm have closed forms: for a base point ``x``
and a tangent vector ``v`` (``v . x = 0``),

    exp_x(v) = cos|v| x + sin|v| v / |v|,
    log_x(y) = theta (y - cos(theta) x) / sin(theta),   theta = d(x, y) = angle(x, y).

Both are evaluated with the careful numerics geomstats uses: the angle comes from
``atan2(|x cross y|, x . y)`` (accurate near 0 and near pi, no ``arccos`` of a rounded dot
product), and ``sin(t)/t`` and ``t/sin(t)`` switch to their Taylor series near 0.

**Antipode.**  ``log_x(-x)`` has no unique answer (every direction is a geodesic).  We
define it: the result has length pi and points along ``x cross a`` normalised, where
``a`` is the coordinate axis least aligned with ``x``.  It is deterministic and finite;
``dist`` is pi there.

**Tangent frames.**  A density over tangent vectors needs coordinates, so every bone
carries a *reference direction* ``r`` and an orthonormal basis ``(e1, e2)`` of the tangent
plane at ``r``.  The frame at any other point ``x`` is that basis carried by parallel
transport along the shortest geodesic from ``r`` to ``x`` (equivalently, rotated by the
minimal rotation taking ``r`` to ``x``):

    P u = u - (x . u) / (1 + r . x) (r + x).

It is smooth everywhere but at ``x = -r``, so the reference is chosen where the data are
(the normalised Euclidean mean of the training directions, see :func:`reference_from_data`)
and the frame's antipode is never visited; :meth:`BoneSpheres.check_frames` raises a
``ValueError`` for points closer than a tolerance to it.  A frame is an isometry of the
tangent plane, so densities do not depend on which reference is chosen.

**Bones with fewer degrees of freedom.**  Some bones are confined by the body frame: a
bone in the body's sagittal plane lives on a great circle (S^1), a bone along a body axis
is fixed, and a bone can be tied to another (the right hip is the antipode of the left
one).  :class:`BoneSpheres` therefore maps between the *full* layout ``(..., B, 2)`` (two
frame coordinates per bone) and the *reduced* coordinates ``(..., D)`` of the manifold
actually modelled, through a linear map ``full = reduced @ basis``.  A great-circle bone
uses the frame whose second axis is the circle's normal, so only its first coordinate is
kept.

**Products.**  :class:`ProductManifold` joins factors (for example poses and Euclidean
velocity coordinates) over flat point vectors, the representation a generic mixture model
works on.
"""
from __future__ import annotations

import contextlib
import contextvars
from dataclasses import dataclass, field
from typing import Iterator, Protocol, Sequence

import numpy as np

__all__ = [
    "sphere_exp",
    "sphere_log",
    "sphere_dist",
    "parallel_transport",
    "slerp",
    "normalize",
    "tangent_basis",
    "reference_from_data",
    "frechet_mean",
    "Manifold",
    "BoneSpheres",
    "Euclidean",
    "ProductManifold",
    "assume_valid",
]

_TAYLOR = 1e-4  # below this angle (radians) sin(t)/t and t/sin(t) use their series

_ASSUME_VALID = contextvars.ContextVar("kinetrack_assume_valid", default=False)


@contextlib.contextmanager
def assume_valid() -> Iterator[None]:
    """Within this context, :meth:`BoneSpheres.check_points` checks shapes only, not the
    values (NaN, unit length), like scikit-learn's ``config_context(assume_finite=True)``.

    For callers that produce the poses themselves, in loops where the per-call check
    would cost more than the work (the particle filter's moves call a prior's density a
    few hundred times per frame on directions it made unit length itself).  A shape
    error still raises.
    """
    token = _ASSUME_VALID.set(True)
    try:
        yield
    finally:
        _ASSUME_VALID.reset(token)


def normalize(v: np.ndarray, axis: int = -1) -> np.ndarray:
    """Return ``v`` scaled to unit length along ``axis`` (zero vectors stay zero)."""
    n = np.linalg.norm(v, axis=axis, keepdims=True) if axis != -1 or v.shape[-1] != 3 else _norm3(v)[..., None]
    return v / np.where(n > 0, n, 1.0)


# Reductions over a last axis of length 3 are slow in numpy (a strided inner loop per
# element); the sphere primitives below spell the three terms out.
def _dot3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def _norm3(a: np.ndarray) -> np.ndarray:
    return np.sqrt(_dot3(a, a))


def _sinc(t: np.ndarray) -> np.ndarray:
    """``sin(t) / t`` with its Taylor branch near 0."""
    small = t < _TAYLOR
    safe = np.where(small, 1.0, t)
    return np.where(small, 1.0 - t * t / 6.0, np.sin(safe) / safe)


def _least_aligned_axis(x: np.ndarray) -> np.ndarray:
    """The coordinate axis with the smallest ``|x_i|`` (ties: the first)."""
    idx = np.argmin(np.abs(x), axis=-1)
    return np.eye(3)[idx]


def sphere_exp(x: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Exponential map on S^2.

    Parameters
    ----------
    x : ndarray, shape (..., 3)
        Base points, unit vectors.
    v : ndarray, shape (..., 3)
        Tangent vectors at ``x`` (radians); broadcast against ``x``.

    Returns
    -------
    ndarray, shape (..., 3)
        ``exp_x(v)``, renormalised to unit length.
    """
    t = _norm3(v)[..., None]
    y = np.cos(t) * x + _sinc(t) * v
    return y / _norm3(y)[..., None]


def sphere_log(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Logarithm map on S^2: the tangent vector at ``x`` pointing to ``y``.

    Parameters
    ----------
    x, y : ndarray, shape (..., 3)
        Unit vectors; broadcast against each other.

    Returns
    -------
    ndarray, shape (..., 3)
        ``log_x(y)``, of length ``d(x, y)`` radians.  At the antipode ``y = -x`` it has
        length pi along a fixed direction (see the module notes).
    """
    x, y = np.broadcast_arrays(x, y)
    c = _dot3(x, y)[..., None]
    u = y - c * x
    s = _norm3(u)[..., None]
    theta = np.arctan2(s, c)
    # theta / sin(theta) = 1 / sinc(theta); for theta -> pi the ratio blows up, which is
    # the antipode case handled below.
    scale = 1.0 / _sinc(theta)
    out = scale * u
    anti = (s[..., 0] < 1e-12) & (c[..., 0] < 0)
    if np.any(anti):
        xa = x[anti]
        d = normalize(np.cross(xa, _least_aligned_axis(xa)))
        out = out.copy()
        out[anti] = np.pi * d
    return out


def sphere_dist(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Geodesic distance on S^2 in radians, shape ``broadcast(x, y).shape[:-1]``."""
    c = _dot3(x, y)
    s = _norm3(np.cross(x, y))
    return np.arctan2(s, c)


def parallel_transport(u: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Carry ``u`` in T_a S^2 to T_b S^2 along the shortest geodesic from ``a`` to ``b``.

    ``P u = u - (b . u) / (1 + a . b) (a + b)``, which is the minimal rotation taking ``a``
    to ``b`` applied to ``u``.  Undefined at ``b = -a``; the denominator is clipped there so
    the result stays finite (callers check with :meth:`BoneSpheres.check_frames`).
    """
    denom = np.maximum(1.0 + _dot3(a, b), 1e-12)[..., None]
    return u - (_dot3(b, u)[..., None] / denom) * (a + b)


def slerp(x: np.ndarray, y: np.ndarray, t: np.ndarray | float) -> np.ndarray:
    """Geodesic interpolation ``exp_x(t log_x(y))``; ``t`` broadcasts as ``(..., 1)``."""
    t = np.asarray(t, dtype=float)
    return sphere_exp(x, t[..., None] * sphere_log(x, y) if t.ndim else t * sphere_log(x, y))


def tangent_basis(r: np.ndarray, normal: np.ndarray | None = None) -> np.ndarray:
    """An orthonormal basis ``(e1, e2)`` of the tangent plane at each ``r``.

    Parameters
    ----------
    r : ndarray, shape (..., 3)
        Unit vectors.
    normal : ndarray, shape (..., 3), optional
        For a bone on a great circle: the circle's unit normal (orthogonal to ``r``).  Then
        ``e1 = normal x r`` runs along the circle and ``e2 = normal``.  Without it, ``e1``
        is built from the coordinate axis least aligned with ``r``.

    Returns
    -------
    ndarray, shape (..., 2, 3)
    """
    if normal is None:
        e1 = normalize(np.cross(_least_aligned_axis(r), r))
    else:
        e1 = normalize(np.cross(normal, r))
    e2 = np.cross(r, e1)
    return np.stack([e1, e2], axis=-2)


def reference_from_data(directions: np.ndarray, min_norm: float = 0.2) -> np.ndarray:
    """Per-bone reference directions: the normalised Euclidean mean of the data.

    Parameters
    ----------
    directions : ndarray, shape (M, B, 3)
    min_norm : float
        If the mean resultant length of a bone is below this, its directions are spread
        over the whole sphere and no reference keeps the frame's antipode away: raise.

    Returns
    -------
    ndarray, shape (B, 3)
    """
    m = np.mean(directions, axis=0)
    n = np.linalg.norm(m, axis=-1)
    bad = np.flatnonzero(n < min_norm)
    if bad.size:
        raise ValueError(
            f"bones {bad.tolist()} have directions spread over the whole sphere (mean "
            f"resultant length {n[bad].round(3).tolist()} < {min_norm}); no tangent-frame "
            "reference avoids them"
        )
    return m / n[:, None]


def frechet_mean(
    points: np.ndarray,
    weights: np.ndarray | None = None,
    init: np.ndarray | None = None,
    tol: float = 1e-10,
    max_iter: int = 100,
    chunk: int = 2_000_000,
) -> tuple[np.ndarray, int]:
    """Weighted Frechet (Karcher) mean of points on products of spheres.

    Gradient descent ``m <- exp_m(sum_n w_n log_m(x_n) / sum_n w_n)`` (Karcher 1977),
    independently for every sphere factor and every set of weights, until the largest
    step is below ``tol`` radians or ``max_iter`` iterations.

    Parameters
    ----------
    points : ndarray, shape (N, B, 3)
    weights : ndarray, shape (K, N) or (N,), optional
        Non-negative; one mean is computed per row.  Default: equal weights.
    init : ndarray, shape (K, B, 3) or (B, 3), optional
        Starting points.  Default: the normalised Euclidean weighted mean.
    tol : float
        Step size (radians) at which to stop.
    max_iter : int
        Iteration cap.
    chunk : int
        Bound on ``K * N * B`` per array operation, to cap memory.

    Returns
    -------
    mean : ndarray, shape (K, B, 3) (or (B, 3) for 1-d ``weights``)
    n_iter : int
        Iterations used (``max_iter`` if the tolerance was not reached).
    """
    points = np.asarray(points, dtype=float)
    n, b, _ = points.shape
    one = weights is None or np.ndim(weights) == 1
    w = np.ones((1, n)) if weights is None else np.atleast_2d(np.asarray(weights, float))
    k = w.shape[0]
    wsum = w.sum(axis=1)
    wn = w / np.where(wsum > 0, wsum, 1.0)[:, None]
    if init is None:
        m = normalize(np.einsum("kn,nbd->kbd", wn, points))
        # a zero Euclidean mean (perfectly spread data) gets any data point instead
        zero = np.linalg.norm(np.einsum("kn,nbd->kbd", wn, points), axis=-1) < 1e-12
        m[zero] = points[0][np.nonzero(zero)[1]]
    else:
        m = np.broadcast_to(normalize(np.asarray(init, float)), (k, b, 3)).copy()
    # log_m(x) = theta / sin(theta) (x - c m) with c = x . m, so the weighted sum of logs is
    # sum_n a_n x_n - (sum_n a_n c_n) m with a_n = w_n theta_n / sin(theta_n): two matrix
    # products per bone and a few elementwise operations on (B, N, K).
    pt = np.ascontiguousarray(points.transpose(1, 0, 2))                     # (B, N, 3)
    step = max(1, chunk // max(1, n * b))
    it = 0
    active = np.ones(k, dtype=bool)
    for it in range(1, max_iter + 1):
        idx = np.flatnonzero(active)
        moves = np.zeros(k)
        for s in range(0, idx.size, step):
            sel = idx[s : s + step]
            ms = m[sel]                                                      # (k', B, 3)
            c = np.clip(np.matmul(pt, ms.transpose(1, 2, 0)), -1.0, 1.0)      # (B, N, k')
            sn = np.sqrt(np.maximum(1.0 - c * c, 0.0))
            # theta / sin(theta), with sin(theta) = sqrt(1 - c^2) (its rounding cancels in the ratio)
            ratio = np.arctan2(sn, c) / np.where(sn > 1e-12, sn, 1.0)
            a = wn[sel].T[None] * np.where(sn > 1e-12, ratio, 1.0)          # (B, N, k')
            anti = (sn < 1e-12) & (c < 0)
            if np.any(anti):  # antipodal points: added below with sphere_log's convention
                a[anti] = 0.0
            g = np.matmul(np.swapaxes(a, 1, 2), pt)                          # (B, k', 3)
            g = g.transpose(1, 0, 2) - np.sum(a * c, axis=1).T[..., None] * ms
            if np.any(anti):
                bi, ni, ki = np.nonzero(anti)
                np.add.at(g, (ki, bi), wn[sel][ki, ni, None] * sphere_log(ms[ki, bi], points[ni, bi]))
            g -= np.sum(g * ms, axis=-1, keepdims=True) * ms                 # tangent at m
            m[sel] = sphere_exp(ms, g)
            moves[sel] = np.linalg.norm(g, axis=-1).max(axis=-1)
        active &= moves >= tol
        if not active.any():
            break
    return (m[0] if one else m), it


class Manifold(Protocol):
    """What a geodesic mixture needs of the space it lives on.

    Points are flat vectors ``(..., ambient_dim)``; tangent vectors are coordinates
    ``(..., dim)`` in an orthonormal frame at the base point.
    """

    dim: int
    ambient_dim: int

    def log(self, x: np.ndarray, base: np.ndarray) -> np.ndarray: ...

    def exp(self, v: np.ndarray, base: np.ndarray) -> np.ndarray: ...

    def dist(self, x: np.ndarray, y: np.ndarray) -> np.ndarray: ...

    def mean(
        self, x: np.ndarray, weights: np.ndarray, init: np.ndarray, tol: float, max_iter: int
    ) -> np.ndarray: ...

    def project(self, x: np.ndarray) -> np.ndarray: ...


@dataclass
class BoneSpheres:
    """A product of unit spheres, one per bone, with tangent frames and reduced coordinates.

    Parameters
    ----------
    reference : ndarray, shape (B, 3)
        Reference direction of each bone's frame (unit vectors).
    basis_ref : ndarray, shape (B, 2, 3)
        Orthonormal tangent basis at each reference (see :func:`tangent_basis`).
    coords : ndarray, shape (D, 2B)
        Linear map from reduced to full coordinates, ``full = reduced @ coords`` with
        ``full`` flattened to ``(..., 2B)`` as ``(bone, axis)``.  Each row holds a 1 at the
        coordinate it represents; a tied coordinate repeats a row's entry (with a sign).
    names : sequence of str, optional
        Bone names, for messages.

    Notes
    -----
    Points are ``(..., B, 3)``.  The reduced coordinate ``j`` of a tangent vector ``V`` in
    full layout is ``V.reshape(2B)[source[j]]`` where ``source[j]`` is the first nonzero
    column of row ``j``.
    """

    reference: np.ndarray
    basis_ref: np.ndarray
    coords: np.ndarray
    names: Sequence[str] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        self.reference = normalize(np.asarray(self.reference, dtype=float))
        self.basis_ref = np.asarray(self.basis_ref, dtype=float)
        self.coords = np.asarray(self.coords, dtype=float)
        b = self.reference.shape[0]
        if self.reference.shape != (b, 3) or self.basis_ref.shape != (b, 2, 3):
            raise ValueError("reference must be (B, 3) and basis_ref (B, 2, 3)")
        if self.coords.ndim != 2 or self.coords.shape[1] != 2 * b:
            raise ValueError(f"coords must be (D, {2 * b})")
        self.source = np.argmax(self.coords != 0, axis=1)
        if not self.names:
            self.names = tuple(f"bone{i}" for i in range(b))

    # -- sizes ------------------------------------------------------------------
    @property
    def n_bones(self) -> int:
        return self.reference.shape[0]

    @property
    def dim(self) -> int:
        return self.coords.shape[0]

    @property
    def ambient_dim(self) -> int:
        return 3 * self.n_bones

    @property
    def coordinate_bones(self) -> np.ndarray:
        """Bone index of each reduced coordinate, shape (D,)."""
        return self.source // 2

    def subset(self, bones: Sequence[int]) -> "BoneSpheres":
        """The product over ``bones`` only (their frames, coordinates and ties).

        Raises ``ValueError`` if a coordinate of the subset is tied to a bone outside it.
        """
        bones = np.asarray(sorted(bones), dtype=int)
        cols = np.r_[[2 * b for b in bones], [2 * b + 1 for b in bones]]
        cols = np.sort(cols)
        rows = np.flatnonzero(np.isin(self.source // 2, bones))
        outside = np.setdiff1d(np.arange(2 * self.n_bones), cols)
        if np.any(self.coords[np.ix_(rows, outside)] != 0):
            raise ValueError(f"bones {bones.tolist()} share a tied coordinate with bones outside them")
        return BoneSpheres(self.reference[bones], self.basis_ref[bones], self.coords[np.ix_(rows, cols)],
                           names=tuple(self.names[b] for b in bones))

    # -- frames -----------------------------------------------------------------
    def frames(self, x: np.ndarray) -> np.ndarray:
        """Tangent basis at ``x`` (..., B, 3): shape (..., B, 2, 3)."""
        r = self.reference
        return parallel_transport(self.basis_ref, r[:, None, :], x[..., None, :])

    def check_frames(self, x: np.ndarray, tol: float = 1e-3, what: str = "poses") -> None:
        """Raise ``ValueError`` if any point is within ``tol`` radians of its frame's antipode."""
        c = np.einsum("...bd,bd->...b", x, self.reference)
        near = c < -np.cos(tol)
        if np.any(near):
            bones = sorted({self.names[i] for i in np.nonzero(near)[-1]})
            raise ValueError(
                f"{what}: bones {bones} point opposite to their tangent-frame reference, "
                "where the frame is undefined; refit the reference on data that covers them"
            )

    # -- coordinates ------------------------------------------------------------
    def coords_entries(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The nonzero entries of :attr:`coords` as ``(rows, cols, vals)`` (reduced
        coordinate, full column ``2 b + axis``, value): the sparse form the compiled
        exponential maps of :mod:`priors.kernels` take."""
        rows, cols = np.nonzero(self.coords)
        return rows.astype(np.int64), cols.astype(np.int64), self.coords[rows, cols]

    def to_full(self, v: np.ndarray) -> np.ndarray:
        """Reduced coordinates (..., D) -> full layout (..., B, 2)."""
        return (v @ self.coords).reshape(*v.shape[:-1], self.n_bones, 2)

    def to_reduced(self, full: np.ndarray) -> np.ndarray:
        """Full layout (..., B, 2) -> reduced coordinates (..., D)."""
        return full.reshape(*full.shape[:-2], 2 * self.n_bones)[..., self.source]

    def tangent_to_coords(self, u: np.ndarray, base: np.ndarray) -> np.ndarray:
        """Ambient tangent vectors (..., B, 3) at ``base`` -> reduced coordinates (..., D)."""
        return self.to_reduced(np.einsum("...bkd,...bd->...bk", self.frames(base), u))

    def coords_to_tangent(self, v: np.ndarray, base: np.ndarray) -> np.ndarray:
        """Reduced coordinates (..., D) -> ambient tangent vectors (..., B, 3) at ``base``."""
        return np.einsum("...bk,...bkd->...bd", self.to_full(v), self.frames(base))

    # -- geometry (points (..., B, 3)) ------------------------------------------
    def log(self, x: np.ndarray, base: np.ndarray) -> np.ndarray:
        """``log_base(x)`` in reduced coordinates of the frame at ``base``: (..., D).

        Computed from the projections of ``x`` on ``base`` and on the frame at ``base``
        (``c = x . base``, ``t = (x . e1, x . e2)``, ``|t| = sin theta``), with the frame
        evaluated at ``base`` as given, before broadcasting: for ``x`` (1, N, B, 3) and
        ``base`` (K, 1, B, 3) the frames cost O(K B), not O(K N B).  Same values as
        ``tangent_to_coords(sphere_log(base, x), base)``, including the antipode.
        """
        x = np.asarray(x, dtype=float)
        base = np.asarray(base, dtype=float)
        if x.ndim == 4 and base.ndim == 4 and x.shape[0] == 1 and base.shape[1] == 1:
            return self._log_pairs(x[0], base[:, 0])
        a = np.concatenate([base[..., None, :], self.frames(base)], axis=-2)   # (..., B, 3, 3)
        p = np.matmul(a, x[..., None])[..., 0]                                 # (..., B, 3)
        c, t = p[..., 0], p[..., 1:]
        s = np.sqrt(t[..., 0] ** 2 + t[..., 1] ** 2)
        full = t / _sinc(np.arctan2(s, c))[..., None]
        anti = (s < 1e-12) & (c < 0)
        if np.any(anti):
            bb = np.broadcast_to(base, anti.shape + (3,))[anti]                # (m, 3)
            fb = np.broadcast_to(a[..., 1:, :], anti.shape + (2, 3))[anti]     # (m, 2, 3)
            d = normalize(np.cross(bb, _least_aligned_axis(bb)))
            full = full.copy()
            full[anti] = np.pi * np.einsum("mkd,md->mk", fb, d)
        return self.to_reduced(full)

    def _log_pairs(self, x: np.ndarray, base: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """:meth:`log` of all pairs of points ``x`` (N, B, 3) and base points ``base``
        (K, B, 3): (K, N, D), into ``out`` if given, by the compiled loop
        :func:`priors.kernels.log_pairs` (one pass, no ``(K, N, B, 3)`` temporaries); the
        pairs at a bone's antipode, NaN there, are redone here with the numpy form."""
        from priors.kernels import log_pairs

        if "_active_bones" not in self.__dict__:
            self._active_bones = np.unique(self.source // 2).astype(np.int64)
        x, base = np.ascontiguousarray(x), np.ascontiguousarray(base)
        if out is None:
            out = np.empty((base.shape[0], x.shape[0], self.dim))
        if log_pairs(x, base, np.ascontiguousarray(self.frames(base)), self._active_bones,
                     self.source.astype(np.int64), out):
            k, i = np.nonzero(np.isnan(out).any(axis=-1))
            out[k, i] = self.log(x[i], base[k])
        return out

    def coordinates_of(self, bones) -> np.ndarray:
        """The reduced coordinates whose bone is in ``bones`` (all for ``None``): indices into (D,)."""
        if bones is None:
            return np.arange(self.dim)
        chosen = np.zeros(self.n_bones, dtype=bool)
        chosen[np.asarray(bones, dtype=int)] = True
        return np.flatnonzero(chosen[self.coordinate_bones])

    def bones_of(self, bones) -> np.ndarray:
        """The bones the coordinates of ``bones`` involve, with every bone tied to them:
        the smallest set closed under ties whose product holds those coordinates (sorted,
        read-only; cached per set of coordinates, as samplers ask for it at every move)."""
        rows = self.coordinates_of(bones)
        cache = self.__dict__.setdefault("_bones_of_cache", {})
        key = tuple(rows.tolist())
        if key not in cache:
            sb = np.unique(np.flatnonzero(np.any(self.coords[rows] != 0, axis=0)) // 2)
            while True:
                sub_rows = np.flatnonzero(np.isin(self.source // 2, sb))
                grown = np.union1d(sb, np.flatnonzero(np.any(self.coords[sub_rows] != 0, axis=0)) // 2)
                if grown.size == sb.size:
                    break
                sb = grown
            sb = sb.astype(int)
            sb.setflags(write=False)
            cache[key] = sb
        return cache[key]

    def sub_product(self, bones) -> "BoneSpheres":
        """:meth:`subset` of ``bones`` (closed under ties), cached: its coordinates are
        ``coordinates_of(bones)``, in order."""
        cache = self.__dict__.setdefault("_sub_cache", {})
        key = tuple(int(b) for b in bones)
        if key not in cache:
            cache[key] = self.subset(key)
        return cache[key]

    def log_of(self, x: np.ndarray, base: np.ndarray, bones) -> np.ndarray:
        """The coordinates :meth:`coordinates_of` ``(bones)`` of ``log_base(x)``: (..., d).

        Equal to ``log(x, base)[..., coordinates_of(bones)]`` but computed on the bones
        those coordinates involve only (:meth:`bones_of`), through a cached sub-product:
        a sampler that changes one bone at a time pays for one bone.
        """
        rows = self.coordinates_of(bones)
        if rows.size == 0:
            return np.zeros(np.broadcast_shapes(np.shape(x), np.shape(base))[:-2] + (0,))
        sb = self.bones_of(bones)
        pick = np.searchsorted(self.coordinates_of(sb), rows)
        x, base = np.asarray(x, float), np.asarray(base, float)
        return self.sub_product(sb).log(x[..., sb, :], base[..., sb, :])[..., pick]

    def exp(self, v: np.ndarray, base: np.ndarray) -> np.ndarray:
        """``exp_base(v)`` for reduced coordinates ``v`` (..., D): points (..., B, 3)."""
        return sphere_exp(base, self.coords_to_tangent(v, base))

    def dist(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Product geodesic distance ``sqrt(sum_b d_b^2)`` over modelled bones."""
        d = sphere_dist(x, y)
        w = np.zeros(self.n_bones)
        w[np.unique(self.coordinate_bones)] = 1.0
        return np.sqrt(np.sum(w * d * d, axis=-1))

    def mean(
        self,
        x: np.ndarray,
        weights: np.ndarray | None = None,
        init: np.ndarray | None = None,
        tol: float = 1e-10,
        max_iter: int = 100,
    ) -> np.ndarray:
        """Weighted Frechet mean, see :func:`frechet_mean`."""
        return frechet_mean(x, weights, init, tol, max_iter)[0]

    def project(self, x: np.ndarray) -> np.ndarray:
        """Nearest points on the manifold: unit bones, ties and fixed bones restored.

        Bones without a reduced coordinate of their own keep their position along their
        frame (fixed bones snap to the reference); tied bones follow their source.
        """
        x = normalize(np.asarray(x, dtype=float))
        v = self.log(x, np.broadcast_to(self.reference, x.shape))
        return self.exp(v, np.broadcast_to(self.reference, x.shape))

    def check_points(self, x: np.ndarray, what: str = "poses", atol: float = 1e-6) -> np.ndarray:
        """Validate an array of poses; return it as float ``(..., B, 3)``.

        Raises ``ValueError`` naming the problem for a wrong shape, NaN or infinite
        entries, or bone vectors that are not unit length within ``atol``; only for the
        shape within :func:`assume_valid`.
        """
        x = np.asarray(x, dtype=float)
        if x.ndim < 2 or x.shape[-2:] != (self.n_bones, 3):
            raise ValueError(f"{what} must have shape (..., {self.n_bones}, 3), got {x.shape}")
        if _ASSUME_VALID.get():
            return x
        norms = _norm3(x)                      # NaN or inf in any coordinate shows here
        if not np.all(np.isfinite(norms)):
            raise ValueError(f"{what} contain NaN or infinite values")
        err = np.abs(norms - 1.0)
        if err.size and err.max() > atol:
            raise ValueError(
                f"{what} must hold unit bone directions (largest |norm - 1| = {err.max():.3g})"
            )
        return x


@dataclass
class Euclidean:
    """R^d with the identity frame; ``log(x, base) = x - base``."""

    dim: int

    @property
    def ambient_dim(self) -> int:
        return self.dim

    def log(self, x: np.ndarray, base: np.ndarray) -> np.ndarray:
        return x - base

    def exp(self, v: np.ndarray, base: np.ndarray) -> np.ndarray:
        return base + v

    def dist(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return np.linalg.norm(x - y, axis=-1)

    def mean(self, x, weights=None, init=None, tol=0.0, max_iter=0):
        x = np.asarray(x, dtype=float)
        if weights is None:
            return x.mean(axis=0)
        w = np.asarray(weights, dtype=float)
        if w.ndim == 1:
            return w @ x / w.sum()
        s = w.sum(axis=1, keepdims=True)
        return (w @ x) / np.where(s > 0, s, 1.0)

    def project(self, x: np.ndarray) -> np.ndarray:
        return np.asarray(x, dtype=float)


class ProductManifold:
    """Product of manifolds over flat point vectors.

    A point is the concatenation of its factors' points, each flattened: for a
    :class:`BoneSpheres` factor the ``(B, 3)`` pose becomes ``3B`` numbers.  Tangent
    coordinates are the concatenation of the factors' coordinates, so a covariance over
    the product can be block-structured by factor.

    Parameters
    ----------
    factors : sequence
        Objects with ``dim``, ``ambient_dim``, ``log``, ``exp``, ``dist``, ``mean`` and
        ``project`` (:class:`BoneSpheres`, :class:`Euclidean`).
    """

    def __init__(self, factors: Sequence) -> None:
        self.factors = list(factors)
        self.dims = [f.dim for f in self.factors]
        self.ambient_dims = [f.ambient_dim for f in self.factors]
        self.dim = int(sum(self.dims))
        self.ambient_dim = int(sum(self.ambient_dims))
        self._a = np.cumsum([0] + self.ambient_dims)
        self._d = np.cumsum([0] + self.dims)

    def _shape(self, f, flat: np.ndarray) -> np.ndarray:
        if isinstance(f, BoneSpheres):
            return flat.reshape(*flat.shape[:-1], f.n_bones, 3)
        return flat

    def split(self, x: np.ndarray) -> list[np.ndarray]:
        """Flat points (..., ambient_dim) -> each factor's points in its own shape."""
        return [self._shape(f, x[..., a:b]) for f, a, b in zip(self.factors, self._a, self._a[1:])]

    def join(self, parts: Sequence[np.ndarray]) -> np.ndarray:
        """Inverse of :meth:`split`."""
        flat = [p.reshape(*p.shape[:-2], -1) if isinstance(f, BoneSpheres) else p
                for f, p in zip(self.factors, parts)]
        return np.concatenate(flat, axis=-1)

    def split_tangent(self, v: np.ndarray) -> list[np.ndarray]:
        return [v[..., a:b] for a, b in zip(self._d, self._d[1:])]

    def log(self, x: np.ndarray, base: np.ndarray) -> np.ndarray:
        """Every factor's log, concatenated.  For all pairs of points ``x`` (1, N, A) and
        base points ``base`` (K, 1, A) every factor writes its coordinates straight into
        the ``(K, N, D)`` result."""
        x, base = np.asarray(x, dtype=float), np.asarray(base, dtype=float)
        if len(self.factors) > 1 and x.ndim == 3 and base.ndim == 3 and x.shape[0] == 1 and base.shape[1] == 1:
            out = np.empty((base.shape[0], x.shape[1], self.dim))
            for f, xi, bi, a, b in zip(self.factors, self.split(x), self.split(base), self._d, self._d[1:]):
                if isinstance(f, BoneSpheres):
                    f._log_pairs(xi[0], bi[:, 0], out=out[..., a:b])
                elif isinstance(f, Euclidean):
                    from priors.kernels import diff_pairs

                    diff_pairs(np.ascontiguousarray(xi[0]), np.ascontiguousarray(bi[:, 0]), out[..., a:b])
                else:
                    out[..., a:b] = f.log(xi, bi)
            return out
        parts = [f.log(xi, bi) for f, xi, bi in zip(self.factors, self.split(x), self.split(base))]
        return parts[0] if len(parts) == 1 else np.concatenate(parts, axis=-1)

    def exp(self, v: np.ndarray, base: np.ndarray) -> np.ndarray:
        return self.join(
            [f.exp(vi, bi) for f, vi, bi in zip(self.factors, self.split_tangent(v), self.split(base))]
        )

    def dist(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        d2 = sum(f.dist(a, b) ** 2 for f, a, b in zip(self.factors, self.split(x), self.split(y)))
        return np.sqrt(d2)

    def mean(self, x, weights=None, init=None, tol=1e-10, max_iter=100):
        parts = self.split(x)
        inits = self.split(init) if init is not None else [None] * len(parts)
        return self.join(
            [f.mean(p, weights, i, tol, max_iter) for f, p, i in zip(self.factors, parts, inits)]
        )

    def project(self, x: np.ndarray) -> np.ndarray:
        return self.join([f.project(p) for f, p in zip(self.factors, self.split(x))])
