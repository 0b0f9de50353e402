"""Robust, confidence-weighted multi-view triangulation of body joints.

Given the 2D keypoints of one person in the calibrated cameras of a rig (one frame
``(C, J, 2)`` or a sequence ``(C, T, J, 2)``), :func:`triangulate` estimates every joint
of every frame at once: the work is vectorised over frames and joints, and the only
Python loops run over cameras and camera pairs.

**Method.**  For every point (a joint in a frame):

1. *Undistortion.*  Each detection is mapped to undistorted normalised image coordinates
   ``(x, y) = (Xc_x, Xc_y) / Xc_z`` with ``cv2.undistortPoints`` (iterated to
   convergence; the skew of ``K`` is removed first, as OpenCV ignores it), see
   :func:`undistort_normalised`.  A detection counts only when it is marked visible, its
   pixels are finite and its confidence (if given) is positive and not NaN.
2. *Hypotheses.*  For every camera pair ``(a, b)`` that sees the point, the two-view
   DLT candidate: the linear least-squares solution of the 4 x 4 homogeneous system
   ``[x P3 - P1; y P3 - P2]`` of both cameras (``P = [R | t]``), the right singular
   vector of its smallest singular value (``np.linalg.svd`` batched over all points).
3. *Scoring.*  Each candidate is projected into every camera (through the full
   distortion model, :meth:`CameraRig.project`).  A camera is an *inlier* when it sees
   the point, the candidate has an image in it (in front of the camera, inside the
   distortion's valid region) and the reprojection error is below ``threshold_px``.  A
   candidate that lies behind (or has no image in) either camera of its own pair is
   rejected, and inliers are by construction cameras the candidate lies in front of.
   The candidate with the most inlier cameras wins; ties go to the lowest sum of inlier
   reprojection errors.  Fewer than ``min_views`` inliers: no estimate (NaN).
4. *Refit.*  Confidence-weighted DLT over all inlier cameras: the two rows of camera
   ``c`` are multiplied by its confidence ``w_c`` (1 without confidences) and the
   ``2 n x 4`` system is solved by SVD.  Should the refit be worse (in the weighted
   pixel cost below) than the winning candidate, or have no image in some inlier, the
   candidate is kept instead.
5. *Refinement* (``refine=True``).  A few batched, damped Gauss-Newton
   (Levenberg-Marquardt) steps minimising the weighted pixel reprojection error
   ``sum_c w_c |pi_c(X) - uv_c|^2`` over the inliers, with analytic Jacobians through
   the projection and the OpenCV distortion model; a step is kept only where it lowers
   the cost.  Noise-free detections are recovered to well below a micrometre even
   through distorted cameras.

The inlier set is that of step 3; :attr:`Triangulation.error_px` is the mean
(unweighted) pixel reprojection error of the final point over it.  A point with no
estimate has no inliers (``n_views`` 0, ``error_px`` NaN).  A plain all-camera DLT is
``triangulate(..., threshold_px=np.inf, refine=False)`` (every camera that sees the point
is then an inlier of every candidate).

:func:`reprojection_error` gives the pixel distance between given 3D points and the
detections of every camera, for example to detect a lost track.
"""
from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

import cv2
import numpy as np

from .camera import NEAR_M, Camera, CameraRig

__all__ = ["Triangulation", "reprojection_error", "triangulate", "undistort_normalised"]

#: Maximum number of Gauss-Newton (Levenberg-Marquardt) steps of the refinement.
GN_STEPS = 10
#: Refinement stops once no point moves by more than this (metres) in a step.
GN_TOL_M = 1e-8
#: Iteration limit and pixel tolerance of OpenCV's iterative undistortion.
_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-10)
#: Homogeneous DLT solutions with ``|w| <`` this times ``|X|`` are points at infinity.
_W_EPS = 1e-12


@dataclass
class Triangulation:
    """Triangulated joints and what they rest on.

    Attributes
    ----------
    points : ndarray, shape (..., J, 3)
        Metres, world frame; NaN where there is no estimate.
    inliers : ndarray of bool, shape (C, ..., J)
        The cameras each point was estimated from (all False where it is NaN).
    n_views : ndarray of int, shape (..., J)
        Number of inlier cameras (0 where the point is NaN).
    error_px : ndarray, shape (..., J)
        Mean pixel reprojection error of the point over its inliers (NaN where none).
    """

    points: np.ndarray
    inliers: np.ndarray
    n_views: np.ndarray
    error_px: np.ndarray

    @property
    def valid(self) -> np.ndarray:
        """``(..., J)`` bool: where the point was estimated (finite)."""
        return np.isfinite(self.points).all(axis=-1)


# -- undistortion ---------------------------------------------------------------------


def undistort_normalised(camera: Camera, uv) -> np.ndarray:
    """Pixels -> undistorted normalised image coordinates of one camera.

    Parameters
    ----------
    camera : Camera
    uv : array_like, shape (..., 2)
        Pixel coordinates; any leading shape.  NaN or infinite rows stay NaN.

    Returns
    -------
    ndarray, shape (..., 2)
        ``(Xc_x / Xc_z, Xc_y / Xc_z)`` of the rays through the pixels, undistorted with
        ``cv2.undistortPoints`` iterated to convergence (OpenCV ignores skew, so it is
        removed from the pixels first: ``u - s (v - cy) / fy``).
    """
    if not isinstance(camera, Camera):
        raise ValueError(f"camera: expected a Camera, got {type(camera).__name__}")
    uv = np.asarray(uv, dtype=float)
    if uv.ndim < 1 or uv.shape[-1] != 2:
        raise ValueError(f"uv: expected shape (..., 2), got {uv.shape}")
    flat = uv.reshape(-1, 2)
    finite = np.isfinite(flat).all(axis=1)
    out = np.full(flat.shape, np.nan)
    if finite.any():
        K = camera.K
        pts = flat[finite].copy()
        if K[0, 1] != 0.0:
            pts[:, 0] -= K[0, 1] * (pts[:, 1] - K[1, 2]) / K[1, 1]
        K0 = K.copy()
        K0[0, 1] = 0.0
        src = np.ascontiguousarray(pts.reshape(-1, 1, 2))
        if hasattr(cv2, "undistortPointsIter"):  # OpenCV 4
            dst = cv2.undistortPointsIter(src, K0, camera.dist, None, None, _UNDISTORT_CRITERIA)
        else:  # OpenCV 5: undistortPoints takes the criteria
            dst = cv2.undistortPoints(src, K0, camera.dist, criteria=_UNDISTORT_CRITERIA)
        out[finite] = dst.reshape(-1, 2)
    return out.reshape(uv.shape)


# -- checks ---------------------------------------------------------------------------


def _check_rig(rig) -> CameraRig:
    if not isinstance(rig, CameraRig):
        raise ValueError(f"rig: expected a CameraRig, got {type(rig).__name__}")
    return rig


def _check_visible(visible, shape: tuple[int, ...]) -> np.ndarray:
    visible = np.asarray(visible)
    if visible.shape != shape:
        raise ValueError(f"visible: expected shape {shape}, got {visible.shape}")
    if visible.dtype != bool:
        if not np.issubdtype(visible.dtype, np.integer) or not np.isin(visible, (0, 1)).all():
            raise ValueError(f"visible: expected booleans, got dtype {visible.dtype}")
        visible = visible.astype(bool)
    return visible


def _check_inputs(rig, uv, visible, confidence, threshold_px, min_views):
    rig = _check_rig(rig)
    uv = np.asarray(uv, dtype=float)
    if uv.ndim not in (3, 4) or uv.shape[-1] != 2:
        raise ValueError(f"uv: expected shape (C, J, 2) or (C, T, J, 2), got {uv.shape}")
    C = uv.shape[0]
    if len(rig) != C:
        raise ValueError(f"rig: has {len(rig)} cameras but uv has {C} (uv.shape = {uv.shape})")
    shape = uv.shape[:-1]
    J = shape[-1]
    visible = _check_visible(visible, shape)
    usable = visible & np.isfinite(uv).all(axis=-1)
    if confidence is None:
        weight = usable.astype(float)
    else:
        confidence = np.asarray(confidence, dtype=float)
        if confidence.shape != shape:
            raise ValueError(f"confidence: expected shape {shape}, got {confidence.shape}")
        with np.errstate(invalid="ignore"):
            bad = (confidence < 0.0) | (confidence > 1.0)
        if bad.any():
            raise ValueError(
                f"confidence: values must lie in [0, 1] (NaN: not visible), got {confidence[bad].ravel()[:3]}"
            )
        usable &= confidence > 0.0  # NaN compares False
        weight = np.where(usable, confidence, 0.0)
    thr = np.asarray(threshold_px, dtype=float)
    if thr.ndim == 0:
        thr = np.full(J, float(thr))
    if thr.shape != (J,):
        raise ValueError(f"threshold_px: expected a scalar or shape ({J},), got shape {thr.shape}")
    if np.isnan(thr).any() or (thr <= 0).any():
        raise ValueError(f"threshold_px: must be positive and not NaN, got {thr}")
    integer = isinstance(min_views, (int, np.integer)) and not isinstance(min_views, bool)
    if not integer or not 2 <= min_views <= max(C, 2):
        raise ValueError(
            f"min_views: expected an integer between 2 and the number of cameras ({C}), got {min_views!r}"
        )
    return rig, uv, usable, weight, thr, int(min_views)


# -- projection with Jacobian -----------------------------------------------------------


class _Params:
    """The cameras' parameters as ``(C, 1)`` columns for the batched projection."""

    def __init__(self, rig: CameraRig):
        self.R = np.stack([c.R for c in rig])  # (C, 3, 3)
        self.t = np.stack([c.t for c in rig])  # (C, 3)
        self.P = np.concatenate([self.R, self.t[:, :, None]], axis=2)  # (C, 3, 4)
        K = np.stack([c.K for c in rig])
        d = np.stack([c.dist for c in rig])
        col = lambda a: np.asarray(a, dtype=float)[:, None]  # noqa: E731
        self.fx, self.fy, self.s = col(K[:, 0, 0]), col(K[:, 1, 1]), col(K[:, 0, 1])
        self.cx, self.cy = col(K[:, 0, 2]), col(K[:, 1, 2])
        self.k1, self.k2, self.p1, self.p2, self.k3 = (col(d[:, i]) for i in range(5))
        self.r2_max = col([c.r2_max for c in rig])


def _project_jac(par: _Params, X: np.ndarray, jacobian: bool = True):
    """Pixels ``(C, n, 2)``, valid ``(C, n)`` and Jacobians ``(C, n, 2, 3)`` of points ``(n, 3)``.

    The same model as :mod:`observations.camera` (OpenCV's five coefficients and skew);
    pixels are garbage (finite) where not valid.
    """
    X0, X1, X2 = X[:, 0], X[:, 1], X[:, 2]
    R, t = par.R, par.t
    # Broadcast products rather than a BLAS product (whose threads stall on busy cores).
    xc, yc, z = (
        R[:, k, 0:1] * X0 + R[:, k, 1:2] * X1 + R[:, k, 2:3] * X2 + t[:, k : k + 1] for k in range(3)
    )
    valid = z > NEAR_M
    iz = 1.0 / np.maximum(z, NEAR_M)
    x = xc * iz
    y = yc * iz
    x2, y2, xy = x * x, y * y, x * y
    r2 = x2 + y2
    valid &= r2 < par.r2_max
    radial = 1.0 + r2 * (par.k1 + r2 * (par.k2 + r2 * par.k3))
    xd = x * radial + 2.0 * par.p1 * xy + par.p2 * (r2 + 2.0 * x2)
    yd = y * radial + par.p1 * (r2 + 2.0 * y2) + 2.0 * par.p2 * xy
    uv = np.stack([par.fx * xd + par.s * yd + par.cx, par.fy * yd + par.cy], axis=-1)
    if not jacobian:
        return uv, valid, None
    dradial = par.k1 + r2 * (2.0 * par.k2 + 3.0 * r2 * par.k3)  # d radial / d r2
    dxd_dx = radial + 2.0 * x2 * dradial + 2.0 * par.p1 * y + 6.0 * par.p2 * x
    dxd_dy = 2.0 * xy * dradial + 2.0 * par.p1 * x + 2.0 * par.p2 * y
    dyd_dx = dxd_dy
    dyd_dy = radial + 2.0 * y2 * dradial + 6.0 * par.p1 * y + 2.0 * par.p2 * x
    # d (x, y) / d X = (R[0] - x R[2], R[1] - y R[2]) / z, each (C, n, 3).
    R0, R1, R2 = (par.R[:, None, k, :] for k in range(3))
    Mx = (R0 - x[..., None] * R2) * iz[..., None]
    My = (R1 - y[..., None] * R2) * iz[..., None]
    # d pixel / d (x, y) through the distortion and the intrinsics.
    du = (par.fx * dxd_dx + par.s * dyd_dx)[..., None] * Mx
    du += (par.fx * dxd_dy + par.s * dyd_dy)[..., None] * My
    dv = (par.fy * dyd_dx)[..., None] * Mx + (par.fy * dyd_dy)[..., None] * My
    J = np.stack([du, dv], axis=-2)
    return uv, valid, J


def _cost(par: _Params, X: np.ndarray, obs: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Weighted squared pixel error ``(n,)`` (inf where a weighted camera has no image)."""
    uv, valid, _ = _project_jac(par, X, jacobian=False)
    r2 = ((uv - obs) ** 2).sum(-1)
    active = w > 0
    cost = np.where(active, w * np.where(active, r2, 0.0), 0.0).sum(0)
    cost[(active & ~valid).any(0) | ~np.isfinite(X).all(-1)] = np.inf
    return cost


def _refine(par: _Params, X: np.ndarray, obs: np.ndarray, w: np.ndarray, steps: int = GN_STEPS) -> np.ndarray:
    """Levenberg-Marquardt on the weighted pixel error; ``X (n, 3)``, ``obs (C, n, 2)``, ``w (C, n)``."""
    X = X.copy()
    n = X.shape[0]
    obs = np.where(w[..., None] > 0, obs, 0.0)
    cost = _cost(par, X, obs, w)
    lam = np.full(n, 1e-6)
    active = np.isfinite(cost)
    for _ in range(steps):
        if not active.any():
            break
        idx = np.flatnonzero(active)
        Xa, oa, wa = X[idx], obs[:, idx], w[:, idx]
        uv, _, J = _project_jac(par, Xa)
        r = np.where(wa[..., None] > 0, uv - oa, 0.0)  # (C, m, 2)
        Jw = J * wa[:, :, None, None]
        H = np.empty((idx.size, 3, 3))
        for i in range(3):
            for j in range(i, 3):
                H[:, i, j] = H[:, j, i] = (Jw[..., i] * J[..., j]).sum(axis=(0, 2))
        g = (Jw * r[..., None]).sum(axis=(0, 2))
        diag = H[:, [0, 1, 2], [0, 1, 2]]
        damping = lam[idx, None] * diag + 1e-12 * diag.sum(-1, keepdims=True) + 1e-300
        Hd = H + damping[:, :, None] * np.eye(3)
        delta = np.linalg.solve(Hd, -g[..., None])[..., 0]
        Xn = Xa + delta
        cn = _cost(par, Xn, oa, wa)
        better = cn <= cost[idx]
        X[idx[better]] = Xn[better]
        cost[idx[better]] = cn[better]
        lam[idx] = np.where(better, np.maximum(lam[idx] * 0.1, 1e-12), lam[idx] * 10.0)
        moved = np.abs(delta).max(-1)
        done = (moved < GN_TOL_M) | (lam[idx] > 1e8)
        active[idx[done]] = False
    return X


# -- DLT --------------------------------------------------------------------------------


def _dlt_rows(P: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """DLT rows ``(n, 2, 4)`` of one camera ``P (3, 4)`` for normalised points ``(n, 2)``."""
    return np.stack([xy[:, 0:1] * P[2] - P[0], xy[:, 1:2] * P[2] - P[1]], axis=1)


def _solve_homogeneous(A: np.ndarray) -> np.ndarray:
    """Least-squares null vectors of ``A (n, m, 4)`` dehomogenised to ``(n, 3)`` (NaN at infinity)."""
    if A.shape[0] == 0:
        return np.empty((0, 3))
    # Balance the columns (the translation column is metres, the others are unitless).
    scale = np.sqrt((A**2).sum(axis=1)) + 1e-300  # (n, 4) column norms per point
    _, _, vh = np.linalg.svd(A / scale[:, None, :], full_matrices=False)
    h = vh[:, -1, :] / scale
    w = h[:, 3:4]
    with np.errstate(divide="ignore", invalid="ignore"):
        X = h[:, :3] / w
    far = np.abs(w[:, 0]) <= _W_EPS * np.abs(h[:, :3]).max(-1)
    X[far | ~np.isfinite(X).all(-1)] = np.nan
    return X


# -- triangulation ----------------------------------------------------------------------


def triangulate(
    rig: CameraRig,
    uv,
    visible,
    confidence=None,
    *,
    threshold_px=15.0,
    min_views: int = 2,
    refine: bool = True,
) -> Triangulation:
    """Robust multi-view triangulation of keypoints (method in the module docstring).

    Parameters
    ----------
    rig : CameraRig
        The ``C`` calibrated cameras, in the order of ``uv``'s first axis.
    uv : array_like, shape (C, J, 2) or (C, T, J, 2)
        Detections in pixels, one frame or a sequence.
    visible : array_like of bool, shape (C, J) or (C, T, J)
        Which detections exist; non-finite pixels count as not visible.
    confidence : array_like, shape of ``visible``, optional
        Detection weights in [0, 1] (default 1); 0 or NaN count as not visible.
    threshold_px : float or array_like of shape (J,)
        A camera is an inlier for a point when its reprojection error (pixels) is below
        this (per joint if an array); positive, ``inf`` accepts every camera.
    min_views : int
        Fewest inlier cameras for an estimate (at least 2).
    refine : bool
        Whether to polish the DLT refit with Gauss-Newton on the pixel error.

    Returns
    -------
    Triangulation
        ``points (T, J, 3)``, ``inliers (C, T, J)``, ``n_views (T, J)``, ``error_px (T, J)``
        for a sequence; without the ``T`` axis for one frame.

    Raises
    ------
    ValueError
        For inputs of the wrong shape (naming the argument), a rig with another number of
        cameras than ``uv``, confidences outside [0, 1], NaN or non-positive thresholds.
    """
    rig, uv, usable, weight, thr, min_views = _check_inputs(
        rig, uv, visible, confidence, threshold_px, min_views
    )
    C = uv.shape[0]
    lead = uv.shape[1:-2]
    J = uv.shape[-2]
    n = int(np.prod(lead, dtype=int)) * J
    obs = uv.reshape(C, n, 2)
    usable = usable.reshape(C, n)
    weight = weight.reshape(C, n)
    thr_n = np.tile(thr, n // J if J else 0)
    par = _Params(rig)

    xy = np.stack(
        [undistort_normalised(cam, np.where(usable[c, :, None], obs[c], np.nan)) for c, cam in enumerate(rig)]
    )

    # Hypotheses from camera pairs: keep the best per point.
    best_count = np.full(n, -1)
    best_sum = np.full(n, np.inf)
    best_X = np.full((n, 3), np.nan)
    best_inl = np.zeros((C, n), dtype=bool)
    for a, b in combinations(range(C), 2):
        idx = np.flatnonzero(usable[a] & usable[b])
        if idx.size == 0:
            continue
        A = np.concatenate([_dlt_rows(par.P[a], xy[a, idx]), _dlt_rows(par.P[b], xy[b, idx])], axis=1)
        X = _solve_homogeneous(A)
        ok = np.isfinite(X).all(-1)
        proj, valid, _ = _project_jac(par, np.where(ok[:, None], X, 0.0), jacobian=False)
        err = np.sqrt(((proj - obs[:, idx]) ** 2).sum(-1))  # (C, m), NaN where unseen
        with np.errstate(invalid="ignore"):
            inl = usable[:, idx] & valid & (err < thr_n[idx]) & ok
        count = inl.sum(0)
        total = np.where(inl, err, 0.0).sum(0)
        front = ok & valid[a] & valid[b]
        count = np.where(front, count, -1)
        win = (count > best_count[idx]) | ((count == best_count[idx]) & (total < best_sum[idx]))
        win &= front
        sel = idx[win]
        best_count[sel] = count[win]
        best_sum[sel] = total[win]
        best_X[sel] = X[win]
        best_inl[:, sel] = inl[:, win]

    good = np.flatnonzero(best_count >= min_views)
    points = np.full((n, 3), np.nan)
    inliers = np.zeros((C, n), dtype=bool)
    if good.size:
        inl = best_inl[:, good]
        w = np.where(inl, weight[:, good], 0.0)  # (C, g)
        rows = np.stack([_dlt_rows(par.P[c], np.where(inl[c, :, None], xy[c, good], 0.0)) for c in range(C)])
        A = (rows * w[:, :, None, None]).transpose(1, 0, 2, 3).reshape(good.size, 2 * C, 4)
        X = _solve_homogeneous(A)
        cand = best_X[good]
        o = obs[:, good]
        finite = np.isfinite(X).all(-1)
        o_inl = np.where(inl[..., None], o, 0.0)
        refit_cost = _cost(par, np.where(finite[:, None], X, 0.0), o_inl, w)
        use_refit = finite & (refit_cost <= _cost(par, cand, o_inl, w))
        X = np.where(use_refit[:, None], X, cand)
        if refine:
            X = _refine(par, X, o, w)
        points[good] = X
        inliers[:, good] = inl

    n_views = inliers.sum(0)
    proj = rig.project(points)  # (C, n, 2)
    err = np.sqrt(((proj - obs) ** 2).sum(-1))
    with np.errstate(invalid="ignore"):
        error_px = np.where(inliers, err, 0.0).sum(0) / np.where(n_views > 0, n_views, np.nan)

    return Triangulation(
        points=points.reshape(lead + (J, 3)),
        inliers=inliers.reshape((C,) + lead + (J,)),
        n_views=n_views.reshape(lead + (J,)),
        error_px=error_px.reshape(lead + (J,)),
    )


def reprojection_error(rig: CameraRig, points, uv, visible) -> np.ndarray:
    """Pixel distance between the images of ``points`` and the detections ``uv``.

    Parameters
    ----------
    rig : CameraRig
        ``C`` cameras.
    points : array_like, shape (..., J, 3)
        World points in metres (NaN allowed).
    uv : array_like, shape (C, ..., J, 2)
        Detections in pixels.
    visible : array_like of bool, shape (C, ..., J)

    Returns
    -------
    ndarray, shape (C, ..., J)
        Euclidean pixel distances; NaN where the detection is not visible (or not finite),
        the point is NaN, or it has no image in the camera.
    """
    rig = _check_rig(rig)
    points = np.asarray(points, dtype=float)
    if points.ndim < 2 or points.shape[-1] != 3:
        raise ValueError(f"points: expected shape (..., J, 3), got {points.shape}")
    uv = np.asarray(uv, dtype=float)
    C = len(rig)
    expected = (C,) + points.shape[:-1] + (2,)
    if uv.ndim >= 1 and uv.shape[0] != C and uv.shape[1:] == expected[1:]:
        raise ValueError(f"rig: has {C} cameras but uv has {uv.shape[0]} (uv.shape = {uv.shape})")
    if uv.shape != expected:
        raise ValueError(f"uv: expected shape {expected} for points of shape {points.shape}, got {uv.shape}")
    visible = _check_visible(visible, expected[:-1])
    proj = rig.project(points)
    err = np.sqrt(((proj - uv) ** 2).sum(-1))
    err[~visible] = np.nan
    return err
