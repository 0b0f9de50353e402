"""One camera: the root by PnP, a first pose by search, and a PnP root proposal.

With one calibrated view nothing can be triangulated, so the pieces the multi-view
pipeline builds from triangulations (:mod:`tracker.filter.initialise`,
:mod:`tracker.filter.root_proposal`) are built here from perspective-n-point fits of a body
skeleton to the detections.

**The root by PnP** (:func:`pnp_fit`, :func:`pnp_root`, :func:`pnp_fit_many`).  Given
body-frame joints ``X_b`` (a pose's bone directions at the skeleton's lengths, pelvis at
the origin) and their detections in one camera, the body -> camera pose ``(R_p, t_p)`` is
started by OpenCV with the camera's ``K`` and ``dist`` (so the lens distortion is
handled): ``SOLVEPNP_ITERATIVE`` from a guess (``useExtrinsicGuess``), else
``solvePnPRansac`` (minimal AP3P sets; a wild detection ruins a global solver's start)
or, without a RANSAC threshold, ``SOLVEPNP_SQPNP`` (``SOLVEPNP_EPNP`` if that fails).  It
is then refined by a weighted, robust Levenberg-Marquardt on the reprojection error
(:func:`_refine`, vectorised over many skeletons; the rotation updated as ``Exp(delta)
R``, so no rotation-vector singularity near pi; OpenCV's model without skew, ours with
it).  The loss is least squares, Huber, or Cauchy ``c^2/2 log(1 + (e/c)^2)``, whose
influence falls off so that a detector's outlier hundreds of pixels off counts for
nearly nothing.  The world root follows from ``X_c = R_c X_w + t_c``:
``X_w = R_c^T (R_p X_b + t_p - t_c)``, so ``R = R_c^T R_p``, ``t = R_c^T (t_p - t_c)``.
Fewer than four weighted points, a failed solve, or a fit that puts a joint behind the
camera give ``None``.

**What one view measures.**  Across the viewing ray the hip centre is fixed to a few
pixels' worth (at 9 m and 1150 px focal length, 5 px is 4 cm); along it only through the
body's size in the image, which noise and a pose that is slightly off both change: with
5 px detections, PnP of the *true* pose puts the hip centre 20-30 cm off along the ray
in a single frame (measured on cmu_131: 28 cm RMS), and a pose 4-6 cm off a joint
(the library's nearest to a procedural walk) biases it by 7-23 cm.

**First pose by search** (:func:`initialise_monocular`).  A library of body-frame poses
(:func:`candidate_library`: the rest pose and every sixth frame of the procedural walk,
run, jump, wave, circles and turn of one subject of :mod:`tracker.data.synthetic`, with their
left-right mirror images; 241 poses) is fitted by robust PnP to each of the first
``frames`` frames' detections, and each fit scored by its Cauchy loss (an RMS error in
pixels, :func:`_cauchy_score`).  The first pose is the best candidate of the first frame
(of the mean score over ``score_frames`` frames); the translation at frame 0 is the
intercept of a Theil-Sen line through every frame's best root
(:func:`tracker.filter.initialise._theil_sen`), which averages the depth of eight frames, and
the first velocity the line's slope across the camera ray (along it the slope is noise:
measured on cmu_131 with the monocular scenario's detections, 56 mm a frame off in the
median, 183 at worst, against 11 and 18 across the ray only and 11 and 12 at rest; on
procedural walks already under way, 21 / 39 across the ray against 43 / 45 at rest).
One view does not say which way a limb points along the ray, so the pose is only as good
as the library's nearest one, a start for the filter to correct.

**PnP root proposal** (:class:`PnPRootProposal`).  The monocular counterpart of
:class:`tracker.filter.root_proposal.DetectionRootProposal`: the same mixture of the root model
and a Gaussian around an observed root, the same ``p / q`` correction, but the observed
root of a particle is the PnP fit of the particle's own skeleton (its drawn bone
directions at the track's lengths) to the frame's detections, and the Gaussian is
anisotropic: ``sigma_depth`` along the camera ray through the observed hip centre,
``sigma_lateral`` across it.

**Measured: this does not make one view trackable.**  cmu_131/131_01, the monocular
scenario (5 px, 5 % dropout, 2 % outliers), 150 frames, local diffusion and root model
fitted on cmu_05 + cmu_07, 100 particles, partitioned, ten sweeps of moves, the default
skeleton at the true height; seeds 0-3.  Across the ray the hip centre stays within 2-5
cm (median) whatever the setting; along it the track drifts by decimetres to metres
(median 0.1-2.7 m; MPJPE 0.5-3.0 m, root-aligned 0.13-0.27 m), with or without this
proposal (weight 0.5 or 0) and from the true or the searched first pose, with no
consistent ordering between the settings.  The particles' own PnP roots stay within a
metre or two of the person while the estimate runs off: a root the model cannot reach
in a frame (its sigma is 4 mm a frame) gets ``p / q`` near zero, so the proposal cannot
pull a drifted track back, and one frame's depth (decimetres off) is too weak a pull.

**One camera through the pipeline.**  :func:`tracker.pipeline.track_detections` (and
``kinetrack track`` / ``compare`` with one camera) starts from this search with
``velocity="ray"``: a person walking along the ray is otherwise started at rest along it
and falls behind at the walking speed (a procedural walk: 0.75 m in 15 frames); the
slope of :data:`DEPTH_FRAMES` frames' depths starts it within a few millimetres a frame.
That holds the first half second (``tests/test_monocular.py``: within 0.3 m along the
ray over 16 frames), not 150 frames: ``benchmarks/monocular.py`` still measures
decimetres to metres of drift along the ray and root-aligned MPJPE of 145-267 mm.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from typing import NamedTuple

import numpy as np

from observations.camera import NEAR_M
from tracker.body import N_BONES, N_JOINTS, REST_DIRECTIONS, compose, decompose
from tracker.filter.records import InitialState
from tracker.filter.initialise import START_FRAMES, Initialisation, _theil_sen
from tracker.filter.root import ConstantVelocityRoot
from tracker.filter.root_proposal import DetectionRootProposal

__all__ = ["LOSSES", "MIN_POINTS", "PnPFit", "PnPFits", "pnp_fit", "pnp_fit_many", "pnp_root", "candidate_library",
           "mirror_poses", "LIBRARY_ACTIONS", "DEPTH_FRAMES", "MonocularInitialisation", "initialise_monocular", "PnPRootProposal"]

#: Frames whose best roots give the first velocity along the camera ray
#: (:func:`initialise_monocular` with ``velocity="ray"``): the slope of 30 frames' depths,
#: each decimetres off, is a few millimetres a frame off.
DEPTH_FRAMES = 30

#: Fewest weighted points of a PnP fit (OpenCV's general solvers need four).
MIN_POINTS = 4

#: The losses of the refinement: least squares, Huber, Cauchy.
LOSSES = (None, "huber", "cauchy")

#: Body-frame bone permutation of a left-right mirror image (left <-> right bones).
_MIRROR_BONES = np.array([3, 4, 5, 0, 1, 2, 6, 7, 11, 12, 13, 8, 9, 10])


def _camera(rig_or_camera, index: int = 0):
    """The camera ``index`` of a rig, or the camera itself."""
    if hasattr(rig_or_camera, "K") and hasattr(rig_or_camera, "R"):
        return rig_or_camera
    return rig_or_camera[index]


# -- PnP ---------------------------------------------------------------------------------------
class PnPFit(NamedTuple):
    """A body -> world root fitted by :func:`pnp_fit`."""

    rotation: np.ndarray      # (3, 3) body frame -> world
    translation: np.ndarray   # (3,) hip centre, world, metres
    residual_px: np.ndarray   # (J,) reprojection error of every point with a detection (NaN elsewhere)


class PnPFits(NamedTuple):
    """Many roots fitted by :func:`pnp_fit_many`; rows where ``ok`` is False are NaN."""

    rotation: np.ndarray      # (N, 3, 3)
    translation: np.ndarray   # (N, 3)
    residual_px: np.ndarray   # (N, J)
    ok: np.ndarray            # (N,) bool


def _pixels(cam, xc: np.ndarray, jacobian: bool = False):
    """Pixels ``(..., 2)`` of camera-frame points ``(..., 3)`` (the model of
    :mod:`observations.camera`, vectorised); with ``jacobian`` also ``d pixel / d Xc``
    ``(..., 2, 3)``."""
    K, (k1, k2, p1, p2, k3) = cam.K, cam.dist
    z = np.maximum(xc[..., 2], NEAR_M)
    x, y = xc[..., 0] / z, xc[..., 1] / z
    r2 = x * x + y * y
    rad = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * rad + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * rad + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    uv = np.stack([K[0, 0] * xd + K[0, 1] * yd + K[0, 2], K[1, 1] * yd + K[1, 2]], axis=-1)
    if not jacobian:
        return uv
    drad = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)
    dxx = rad + 2.0 * x * x * drad + 2.0 * p1 * y + 6.0 * p2 * x
    dxy = 2.0 * x * y * drad + 2.0 * p1 * x + 2.0 * p2 * y
    dyy = rad + 2.0 * y * y * drad + 6.0 * p1 * y + 2.0 * p2 * x
    dist = np.stack([np.stack([dxx, dxy], -1), np.stack([dxy, dyy], -1)], -2)      # d(xd, yd) / d(x, y)
    # d pixel / d (x, y) = K_2x2 dist; d (x, y) / d Xc = [[1, 0, -x], [0, 1, -y]] / z
    a = K[0, 0] * dist[..., 0, :] + K[0, 1] * dist[..., 1, :]                   # (..., 2)
    b = K[1, 1] * dist[..., 1, :]
    pix = np.stack([a, b], axis=-2) / z[..., None, None]                         # (..., 2, 2)
    third = -(pix[..., 0] * x[..., None] + pix[..., 1] * y[..., None])           # (..., 2)
    return uv, np.concatenate([pix, third[..., None]], axis=-1)


def _hat(v: np.ndarray) -> np.ndarray:
    """Skew matrices ``(..., 3, 3)`` of vectors ``(..., 3)``: ``hat(v) x = v x x``."""
    z = np.zeros(v.shape[:-1])
    return np.stack([np.stack([z, -v[..., 2], v[..., 1]], -1),
                     np.stack([v[..., 2], z, -v[..., 0]], -1),
                     np.stack([-v[..., 1], v[..., 0], z], -1)], axis=-2)


def _exp(v: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(N, 3, 3)`` of rotation vectors ``(N, 3)`` (Rodrigues)."""
    th = np.linalg.norm(v, axis=-1)[:, None, None]
    k = _hat(v)
    small = th < 1e-8
    a = np.where(small, 1.0, np.sin(th) / np.where(small, 1.0, th))
    b = np.where(small, 0.5, (1.0 - np.cos(th)) / np.where(small, 1.0, th * th))
    return np.eye(3) + a * k + b * (k @ k)


def _rho(e: np.ndarray, loss: str | None, c: float) -> tuple[np.ndarray, np.ndarray]:
    """A robust loss of residual norms ``e`` and its IRLS weights ``rho'(e) / e``."""
    if loss is None:
        return 0.5 * e * e, np.ones_like(e)
    if loss == "huber":
        small = e <= c
        return np.where(small, 0.5 * e * e, c * e - 0.5 * c * c), np.where(small, 1.0, c / np.maximum(e, 1e-300))
    if loss == "cauchy":
        z = (e / c) ** 2
        return 0.5 * c * c * np.log1p(z), 1.0 / (1.0 + z)
    raise ValueError(f"unknown PnP loss {loss!r}; choose from {list(LOSSES)}")


def _refine(cam, obj, img, w, rot, trans, loss, scale, iterations: int = 50, tol: float = 1e-8):
    """Weighted, robust Levenberg-Marquardt on the reprojection error of many camera-frame
    poses at once.

    ``obj (N, J, 3)`` body points, ``img (J, 2)`` pixels, ``w (J,)`` weights (0: unused),
    ``rot (N, 3, 3)``, ``trans (N, 3)`` body -> camera starts.  The update is ``Xc ->
    Exp(delta) Xc + dt`` (a rigid motion in the camera frame: ``R -> Exp(delta) R``,
    ``t -> Exp(delta) t + dt``) with the Gauss-Newton matrix of the IRLS weights, one
    damping factor per pose; a pose stops where its cost falls by less than ``tol`` of
    itself.  Returns the refined ``rot, trans`` and every pose's cost (inf where a
    weighted point is behind the camera).
    """
    img = np.where(np.isfinite(img), img, 0.0)

    def cost(r, t):
        xc = np.matmul(obj, r.transpose(0, 2, 1)) + t[:, None]
        behind = np.any((xc[..., 2] <= NEAR_M) & (w > 0), axis=-1)
        e = np.linalg.norm(_pixels(cam, xc) - img, axis=-1)
        return np.where(behind, np.inf, np.sum(w * _rho(e, loss, scale)[0], axis=-1)), xc

    n = len(obj)
    lam = np.full(n, 1e-3)
    cur, xc = cost(rot, trans)
    active = np.isfinite(cur)
    for _ in range(iterations):
        if not active.any():
            break
        uv, jx = _pixels(cam, xc, jacobian=True)                      # (N, J, 2), (N, J, 2, 3)
        r = uv - img
        ww = w * _rho(np.linalg.norm(r, axis=-1), loss, scale)[1]      # (N, J)
        jac = np.concatenate([-jx @ _hat(xc), jx], axis=-1).reshape(n, -1, 6)   # (N, 2J, 6)
        jw = (jac * np.repeat(ww, 2, axis=-1)[..., None]).transpose(0, 2, 1)
        h = np.matmul(jw, jac)
        g = np.matmul(jw, r.reshape(n, -1, 1))[..., 0]
        damp = lam[:, None, None] * (np.eye(6) * (np.diagonal(h, axis1=1, axis2=2)[:, None, :] + 1e-9))
        step = -np.linalg.solve(h + damp, g[..., None])[..., 0]
        step[~active] = 0.0
        dr = _exp(step[:, :3])
        r_new = dr @ rot
        t_new = np.einsum("nab,nb->na", dr, trans) + step[:, 3:]
        new, xc_new = cost(r_new, t_new)
        better = active & (new <= cur)
        with np.errstate(invalid="ignore"):
            conv = better & ((cur - new <= tol * np.maximum(cur, 1e-300)) | (np.abs(step).max(axis=-1) < 1e-10))
        rot = np.where(better[:, None, None], r_new, rot)
        trans = np.where(better[:, None], t_new, trans)
        xc = np.where(better[:, None, None], xc_new, xc)
        cur = np.where(better, new, cur)
        lam = np.where(better, np.maximum(lam / 10.0, 1e-12), lam * 10.0)
        active &= ~conv & (lam < 1e12)
    return rot, trans, cur


def _check_points(obj, img, weights):
    obj = np.asarray(obj, float)
    if obj.ndim == 2:
        obj = obj[None]
    if obj.ndim != 3 or obj.shape[-1] != 3:
        raise ValueError(f"pnp: object points must have shape (J, 3) or (N, J, 3), got {obj.shape}")
    img = np.asarray(img, float)
    if img.shape != (obj.shape[1], 2):
        raise ValueError(f"pnp: image points must have shape ({obj.shape[1]}, 2), got {img.shape}")
    w = np.ones(obj.shape[1]) if weights is None else np.asarray(weights, float).reshape(-1)
    if w.shape[0] != obj.shape[1]:
        raise ValueError(f"pnp: {w.shape[0]} weights for {obj.shape[1]} points")
    ok = np.isfinite(w) & (w > 0) & np.isfinite(img).all(axis=1) & np.isfinite(obj).all(axis=-1).all(axis=0)
    return obj, img, np.where(ok, w, 0.0)


def pnp_fit_many(camera, object_points, image_points, weights=None, guess=None, *, loss: str | None = None,
                 scale_px: float = 10.0, ransac_px: float | None = None,
                 min_points: int = MIN_POINTS) -> PnPFits | None:
    """:func:`pnp_fit` of many skeletons ``(N, J, 3)`` against one frame's detections
    ``(J, 2)``: one OpenCV start per skeleton, one vectorised refinement for them all.

    ``guess`` is ``(rotation (3, 3) or (N, 3, 3), translation (3,) or (N, 3))``, body ->
    world.  Returns :class:`PnPFits`, or None with fewer than ``min_points`` weighted
    points.
    """
    import cv2

    if loss not in LOSSES:
        raise ValueError(f"unknown PnP loss {loss!r}; choose from {list(LOSSES)}")
    cam = _camera(camera)
    obj, img, w = _check_points(object_points, image_points, weights)
    n = len(obj)
    need = max(int(min_points), MIN_POINTS)
    used = w > 0
    if used.sum() < need:
        return None
    K, dist = np.asarray(cam.K, np.float64), np.asarray(cam.dist, np.float64)
    i_used = np.ascontiguousarray(img[used], np.float64)
    rot = np.full((n, 3, 3), np.nan)
    trans = np.full((n, 3), np.nan)
    if guess is not None:
        g_rot = np.broadcast_to(np.asarray(guess[0], float), (n, 3, 3))
        g_t = np.broadcast_to(np.asarray(guess[1], float), (n, 3))
    for k in range(n):
        o = np.ascontiguousarray(obj[k][used], np.float64)
        try:
            if guess is not None:
                rv0 = cv2.Rodrigues(cam.R @ g_rot[k])[0]
                tv0 = (cam.R @ g_t[k] + cam.t).reshape(3, 1)
                ok, rv, tv = cv2.solvePnP(o, i_used, K, dist, rv0, tv0, True, cv2.SOLVEPNP_ITERATIVE)
            elif ransac_px is not None:
                ok, rv, tv, inl = cv2.solvePnPRansac(o, i_used, K, dist, iterationsCount=100,
                                                     reprojectionError=float(ransac_px), confidence=0.999,
                                                     flags=cv2.SOLVEPNP_AP3P)
                ok = bool(ok) and inl is not None and len(inl) >= need
            else:
                ok, rv, tv = cv2.solvePnP(o, i_used, K, dist, flags=cv2.SOLVEPNP_SQPNP)
                if not ok or not (np.all(np.isfinite(rv)) and np.all(np.isfinite(tv))):
                    ok, rv, tv = cv2.solvePnP(o, i_used, K, dist, flags=cv2.SOLVEPNP_EPNP)
        except cv2.error:
            continue
        if ok and np.all(np.isfinite(rv)) and np.all(np.isfinite(tv)):
            rot[k], trans[k] = cv2.Rodrigues(rv)[0], tv.reshape(3)
    good = np.isfinite(trans).all(axis=-1)
    if good.any():
        rot[good], trans[good], cost = _refine(cam, obj[good], img, w, rot[good], trans[good], loss, scale_px)
        good[np.flatnonzero(good)[~np.isfinite(cost)]] = False
    # every joint of the body must be in front of the camera, not only the detected ones
    xc = np.matmul(obj, np.nan_to_num(rot).transpose(0, 2, 1)) + np.nan_to_num(trans)[:, None]
    good &= np.all(xc[..., 2] > NEAR_M, axis=-1)
    res = np.full(obj.shape[:2], np.nan)
    seen = np.isfinite(img).all(axis=1)
    if good.any():
        res[np.ix_(good, seen)] = np.linalg.norm(_pixels(cam, xc[good][:, seen]) - img[seen], axis=-1)
    rot[~good], trans[~good] = np.nan, np.nan
    world_rot = np.einsum("ba,nbc->nac", cam.R, rot)
    world_t = np.einsum("ba,nb->na", cam.R, trans - cam.t)
    return PnPFits(world_rot, world_t, res, good)


def pnp_fit(camera, object_points, image_points, weights=None, guess=None, *, loss: str | None = None,
            scale_px: float = 10.0, ransac_px: float | None = None, min_points: int = MIN_POINTS) -> PnPFit | None:
    """The world root that best carries body-frame points onto their detections.

    Parameters
    ----------
    camera : Camera (or a rig: its first camera)
    object_points : (J, 3) body-frame points (e.g. ``compose(I, 0, directions, lengths)``)
    image_points : (J, 2) pixels; non-finite ones are unused
    weights : (J,) non-negative weights (detection confidences) or a visible mask;
        default all ones
    guess : (rotation (3, 3), translation (3,)) body -> world, optional
        Start of ``SOLVEPNP_ITERATIVE`` with ``useExtrinsicGuess``.
    loss : {None, "huber", "cauchy"}
        Of the refinement: least squares, or robust with scale ``scale_px``.
    scale_px : float
        Pixels at which a robust loss turns away from the square.
    ransac_px : float, optional
        Without a guess: start from ``solvePnPRansac`` with this inlier threshold
        (else from ``SOLVEPNP_SQPNP``).  With outliers in the detections, give both this
        and a robust loss.
    min_points : int
        Fewest points with weight (at least 4), also of RANSAC's inliers.

    Returns
    -------
    PnPFit or None
        None with fewer than ``min_points`` weighted points, a failed solve, or a fit
        that puts a joint behind the camera.
    """
    obj = np.asarray(object_points, float)
    if obj.ndim != 2:
        raise ValueError(f"pnp: object points must have shape (J, 3), got {obj.shape}")
    out = pnp_fit_many(camera, obj, image_points, weights, guess, loss=loss, scale_px=scale_px,
                       ransac_px=ransac_px, min_points=min_points)
    if out is None or not out.ok[0]:
        return None
    return PnPFit(out.rotation[0], out.translation[0], out.residual_px[0])


def pnp_root(camera, object_points, image_points, weights=None, guess=None, **kwargs):
    """``(rotation (3, 3) body -> world, translation (3,))`` of :func:`pnp_fit` (same
    arguments), or None."""
    fit = pnp_fit(camera, object_points, image_points, weights, guess, **kwargs)
    return None if fit is None else (fit.rotation, fit.translation)


# -- the candidate poses ---------------------------------------------------------------------
def mirror_poses(directions: np.ndarray) -> np.ndarray:
    """Left-right mirror images ``(..., 14, 3)`` of body-frame poses: the left and right
    bones swap and the third (rightward) axis changes sign."""
    d = np.asarray(directions, float)[..., _MIRROR_BONES, :].copy()
    d[..., 2] *= -1.0
    return d


#: The procedural actions of the default library and the subject performing them.
LIBRARY_ACTIONS = ("walk", "run", "jump", "wave", "circles", "turn")
LIBRARY_SUBJECT = 0


@lru_cache(maxsize=4)
def _library(seconds: float, step: int, mirror: bool) -> np.ndarray:
    from tracker.data.synthetic import generate_motion, make_subject

    subject = make_subject(LIBRARY_SUBJECT)
    poses = [REST_DIRECTIONS[None]]
    for a in LIBRARY_ACTIONS:
        poses.append(generate_motion(subject, a, seconds, 30.0).directions[::step])
    d = np.concatenate(poses)
    if mirror:
        d = np.concatenate([d, mirror_poses(d[1:])])
    d.setflags(write=False)
    return d


def candidate_library(seconds: float = 4.0, step: int = 6, mirror: bool = True) -> np.ndarray:
    """The default candidate first poses ``(K, 14, 3)`` of :func:`initialise_monocular`.

    :data:`tracker.body.REST_DIRECTIONS`, then every ``step``-th frame of ``seconds`` of
    each of :data:`LIBRARY_ACTIONS` performed by ``tracker.data.synthetic.make_subject(0)`` at
    30 frames/s, then (``mirror``) the left-right mirror images of those frames.  The
    defaults give 1 + 6 x 20 x 2 = 241 poses.  A prior's mean pose
    (``prior.manifold_.reference`` of a fitted prior) or poses of real recordings can be
    added: ``np.concatenate([candidate_library(), extra])``.
    """
    return _library(float(seconds), int(step), bool(mirror))


# -- the monocular initialisation ------------------------------------------------------------
@dataclass
class MonocularInitialisation(Initialisation):
    """:class:`tracker.filter.initialise.Initialisation` of one view.

    ``points`` is all NaN (nothing is triangulated from one view); the search's results
    are in the extra attributes.

    Attributes
    ----------
    candidate : index of the first pose in the candidates
    score_px : (K,) every candidate's score in the first frame(s) (:func:`_cauchy_score`;
        inf where its fit failed)
    start_frame : the first frame with enough detections (where the pose was searched)
    fitted : (frames, 15, 3) every frame's best candidate placed by its root (NaN where
        no candidate fitted)
    """

    candidate: int = -1
    score_px: np.ndarray = field(default_factory=lambda: np.zeros(0))
    start_frame: int = 0
    fitted: np.ndarray = field(default_factory=lambda: np.zeros((0, N_JOINTS, 3)))


def _detections(keypoints, camera: int, frame: int) -> tuple[np.ndarray, np.ndarray]:
    """``uv (15, 2)`` and weights ``(15,)`` (visible times confidence) of one frame."""
    uv = np.asarray(keypoints.uv[camera, frame], float)
    w = np.asarray(keypoints.visible[camera, frame], bool).astype(float)
    conf = getattr(keypoints, "confidence", None)
    if conf is not None:
        w = w * np.nan_to_num(np.asarray(conf[camera, frame], float), nan=0.0)
    w[~np.isfinite(uv).all(axis=1)] = 0.0
    return uv, w


def _cauchy_score(residual: np.ndarray, w: np.ndarray, scale: float) -> np.ndarray:
    """``scale * sqrt(mean_w log(1 + (e / scale)^2))`` per row of ``residual (..., J)``:
    about the RMS of errors below the scale, a slowly growing penalty of larger ones (an
    outlier adds a bounded amount); inf for a row with no finite weighted residual."""
    ok = (w > 0) & np.isfinite(residual)
    loss = np.where(ok, np.log1p((np.where(ok, residual, 0.0) / scale) ** 2), 0.0)
    tot = np.sum(np.where(ok, w, 0.0), axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = scale * np.sqrt(np.sum(w * loss, axis=-1) / tot)
    return np.where(tot > 0, out, np.inf)


def initialise_monocular(keypoints, rig, lengths, candidates=None, frames: int = START_FRAMES, *, camera: int = 0,
                         scale_px: float = 10.0, ransac_px: float | None = 30.0, min_points: int = 6,
                         score_frames: int = 1, velocity: str = "lateral",
                         depth_frames: int = DEPTH_FRAMES) -> MonocularInitialisation:
    """First pose and root of a track from one camera's detections (module docstring).

    Parameters
    ----------
    keypoints : Keypoints2D-like
        ``uv (C, T, 15, 2)``, ``visible (C, T, 15)``, optional ``confidence``.
    rig : CameraRig (or a Camera)
    lengths : (14,) the skeleton (e.g. :func:`tracker.filter.initialise.default_lengths` of a height)
    candidates : (K, 14, 3), optional
        Body-frame poses to choose from; default :func:`candidate_library`.
    frames : int
        Frames whose best roots give the translation at frame 0 and the first velocity.
    camera : int
        The camera of ``rig`` (and of the keypoints) to use.
    scale_px : float
        Scale of the Cauchy loss of the fits and of the score.
    ransac_px : float or None
        RANSAC inlier threshold of the fits' start (:func:`pnp_fit`); it must allow for
        a candidate's pose being only near the person's.
    min_points : int
        Fewest detections of a frame used.
    score_frames : int
        The first pose is the candidate of least mean score over this many frames from
        the first usable one, each fitted on its own.
    velocity : {"lateral", "ray", "full", "none"}
        The first velocity: the Theil-Sen slope of the first frames' roots across the
        camera ray (its component along the ray dropped: one frame's depth is decimetres
        off, and the slope of eight of them tens of millimetres a frame); ``"ray"``, that
        slope across the ray plus, along it, the slope of the best roots of the first
        ``depth_frames`` frames (a procedural walk under way, 5 px: 41 mm a frame against
        the true 37, where the lateral start says 0); the whole slope of ``frames``; or
        none (at rest).
    depth_frames : int
        Frames whose best roots give the velocity along the ray (``velocity="ray"``).

    Raises ``ValueError`` when no frame has ``min_points`` detections, or no candidate
    fits the first of them.
    """
    if velocity not in ("lateral", "ray", "full", "none"):
        raise ValueError(f"velocity must be 'lateral', 'ray', 'full' or 'none', got {velocity!r}")
    cam = _camera(rig, camera)
    lengths = np.asarray(lengths, float)
    if lengths.shape != (N_BONES,):
        raise ValueError(f"lengths must have shape ({N_BONES},), got {lengths.shape}")
    cand = candidate_library() if candidates is None else np.asarray(candidates, float)
    if cand.ndim == 2:
        cand = cand[None]
    if cand.ndim != 3 or cand.shape[1:] != (N_BONES, 3) or len(cand) == 0:
        raise ValueError(f"candidates must have shape (K, {N_BONES}, 3), got {cand.shape}")
    need = max(int(min_points), MIN_POINTS)
    counts = (np.asarray(keypoints.visible[camera], bool) & np.isfinite(keypoints.uv[camera]).all(axis=-1)).sum(-1)
    usable = np.flatnonzero(counts >= need)
    if usable.size == 0:
        raise ValueError(f"no frame has {need} detections in camera {camera}: cannot place the body")
    start = int(usable[0])
    window = max(int(frames), start + 1)
    long = max(window, start + int(depth_frames)) if velocity == "ray" else window
    local = compose(np.eye(3), np.zeros(3), cand, lengths)          # (K, 15, 3)
    fits, scores = {}, {}
    for f in usable[usable < max(long, start + int(score_frames))]:
        uv, w = _detections(keypoints, camera, int(f))
        fit = pnp_fit_many(cam, local, uv, w, loss="cauchy", scale_px=scale_px, ransac_px=ransac_px,
                           min_points=need)
        if fit is not None and fit.ok.any():
            fits[int(f)] = fit
            scores[int(f)] = np.where(fit.ok, _cauchy_score(fit.residual_px, w, scale_px), np.inf)
    if start not in fits:
        raise ValueError("no candidate pose could be fitted to the first frame's detections")
    rots = np.full((window, 3, 3), np.nan)
    trans = np.full((window, 3), np.nan)
    poses = np.full((window, N_BONES, 3), np.nan)
    for f, fit in fits.items():
        if f < window:
            k = int(np.argmin(scores[f]))
            rots[f], trans[f], poses[f] = fit.rotation[k], fit.translation[k], cand[k]
    score = np.mean([scores[f] for f in range(start, start + max(int(score_frames), 1)) if f in scores], axis=0)
    best = int(np.argmin(score))
    rots[start], trans[start], poses[start] = fits[start].rotation[best], fits[start].translation[best], cand[best]
    ok = np.flatnonzero(np.isfinite(trans).all(axis=1))
    t0, vel = _theil_sen(ok.astype(float), trans[ok]) if ok.size >= 2 else (trans[start], np.zeros(3))
    # decompose puts the directions exactly on the body model's manifold (spine, hips)
    r0, _, d0, _ = decompose(compose(rots[start], t0, poses[start], lengths)[None], "the searched first pose")
    fitted = np.full((window, N_JOINTS, 3), np.nan)
    fitted[ok] = compose(rots[ok], trans[ok], poses[ok], lengths)
    if velocity in ("lateral", "ray"):
        ray = (t0 - cam.position) / np.linalg.norm(t0 - cam.position)
        vel = vel - (vel @ ray) * ray
        if velocity == "ray":
            best = {f: fit.translation[int(np.argmin(scores[f]))] for f, fit in fits.items()}
            fr = np.array(sorted(f for f in best if np.isfinite(best[f]).all()), float)
            if fr.size >= 2:
                vel = vel + (_theil_sen(fr, np.array([best[int(f)] for f in fr]))[1] @ ray) * ray
    elif velocity == "none":
        vel = np.zeros(3)
    state = InitialState(r0[0], np.asarray(t0, float), d0[0], np.asarray(vel, float))
    return MonocularInitialisation(state, lengths.copy(), np.full((window, N_JOINTS, 3), np.nan),
                                   candidate=best, score_px=score, start_frame=start, fitted=fitted)


# -- the PnP root proposal -------------------------------------------------------------------
class PnPRootProposal(DetectionRootProposal):
    """Mixture of the root model and an anisotropic Gaussian around a PnP-fitted root.

    The monocular counterpart of :class:`tracker.filter.root_proposal.DetectionRootProposal`
    (same ``propose`` signature, ``weight`` and ``root_model``; see that module for the
    mixture and the ``p / q`` correction).  A particle's observed root is the robust PnP
    fit (:func:`pnp_fit_many`, Cauchy loss) of its own skeleton, its bone directions of
    the frame at the track's lengths, to the frame's detections in one camera, started
    from the fit of the particles' mean pose (itself started by RANSAC).  The translation
    is drawn around it with covariance

        Sigma = sigma_lateral^2 I + (sigma_depth^2 - sigma_lateral^2) d d^T,

    ``d`` the unit camera ray through the observed hip centre; the rotation vector with
    ``sigma_rotation`` per axis around the observed orientation, as in the multi-view
    proposal.  ``q_z`` depends on the particle only through its own directions and the
    detections, so the mixture density, and ``p / q``, stay exact per particle; a
    particle whose fit fails is proposed by the model alone (correction 0).

    Parameters
    ----------
    rig : CameraRig (the camera ``camera`` of it is used)
    root_model : ConstantVelocityRoot
    weight : float
        ``alpha``, in [0, 1).
    sigma_lateral, sigma_depth : float
        Metres across and along the camera ray.
    sigma_rotation : float
        Radians per axis.
    camera : int
    scale_px : float
        Scale of the Cauchy loss of the fits.
    ransac_px : float or None
        RANSAC inlier threshold of the mean pose's fit.
    min_points : int
        Fewest detections of a frame for a fit; with fewer the model alone proposes.
    per_particle : bool
        Fit every distinct particle pose (one vectorised refinement).  False: the fit of
        the mean pose is every particle's observed root.
    """

    def __init__(self, rig, root_model: ConstantVelocityRoot, weight: float = 0.5, sigma_lateral: float = 0.03,
                 sigma_depth: float = 0.15, sigma_rotation: float = 0.1, camera: int = 0, scale_px: float = 10.0,
                 ransac_px: float | None = 30.0, min_points: int = 6, per_particle: bool = True) -> None:
        super().__init__(rig, root_model, weight=weight, sigma_translation=sigma_lateral,
                         sigma_rotation=sigma_rotation)
        if not (np.isfinite(sigma_depth) and sigma_depth > 0):
            raise ValueError(f"root proposal sigma_depth must be positive, got {sigma_depth}")
        self.camera_index = int(camera)
        self.camera = _camera(rig, self.camera_index)
        self.sigma_lateral = float(sigma_lateral)
        self.sigma_depth = float(sigma_depth)
        self.scale_px = float(scale_px)
        self.ransac_px = ransac_px
        self.min_points = max(int(min_points), MIN_POINTS)
        self.per_particle = bool(per_particle)

    # -- the observation ------------------------------------------------------------------
    def observe(self, uv, visible, confidence=None) -> tuple[np.ndarray, np.ndarray] | None:
        """The camera's detections of one frame, ``(uv (15, 2), weights (15,))``, or None
        with fewer than ``min_points`` of them.  ``uv (C, 15, 2)``, ``visible (C, 15)``,
        ``confidence (C, 15)`` or None (the weights are the confidences)."""
        c = self.camera_index
        p = np.asarray(uv, float)[c]
        w = np.asarray(visible, bool)[c].astype(float)
        if confidence is not None:
            w = w * np.nan_to_num(np.asarray(confidence, float)[c], nan=0.0)
        w[~np.isfinite(p).all(axis=1)] = 0.0
        if np.count_nonzero(w > 0) < self.min_points:
            return None
        return p, w

    def observed_roots(self, uv, visible, confidence, directions: np.ndarray, lengths: np.ndarray):
        """Every particle's observed root, ``(rotation (N, 3, 3), translation (N, 3),
        ok (N,))`` (``ok`` False where its fit failed), or None when the frame gives none."""
        seen = self.observe(uv, visible, confidence)
        if seen is None:
            return None
        p, w = seen
        dirs = np.asarray(directions, float)
        n = dirs.shape[0]
        mean = dirs.mean(axis=0)
        norm = np.linalg.norm(mean, axis=-1, keepdims=True)
        mean = np.where(norm > 1e-6, mean / np.maximum(norm, 1e-12), dirs[0])
        base = pnp_fit(self.camera, compose(np.eye(3), np.zeros(3), mean, lengths), p, w, loss="cauchy",
                       scale_px=self.scale_px, ransac_px=self.ransac_px, min_points=self.min_points)
        if base is None:
            return None
        if not self.per_particle:
            return (np.repeat(base.rotation[None], n, axis=0), np.repeat(base.translation[None], n, axis=0),
                    np.ones(n, dtype=bool))
        uniq, inv = np.unique(dirs.reshape(n, -1), axis=0, return_inverse=True)
        local = compose(np.eye(3), np.zeros(3), uniq.reshape(-1, N_BONES, 3), lengths)
        fits = pnp_fit_many(self.camera, local, p, w, (base.rotation, base.translation), loss="cauchy",
                            scale_px=self.scale_px, min_points=self.min_points)
        inv = inv.reshape(-1)
        return fits.rotation[inv], fits.translation[inv], fits.ok[inv]

    # -- the anisotropic translation Gaussian ----------------------------------------------
    def ray(self, points: np.ndarray) -> np.ndarray:
        """Unit camera rays ``(N, 3)`` through world points ``(N, 3)``."""
        d = np.asarray(points, float) - self.camera.position
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    def translation_noise(self, rng: np.random.Generator, t_obs: np.ndarray) -> np.ndarray:
        """Draws ``(N, 3)`` of ``N(0, Sigma(t_obs))`` (class docstring): ``sl z + (sd - sl)
        (z . d) d`` with ``z`` standard normal."""
        d = self.ray(t_obs)
        z = rng.standard_normal(d.shape)
        sl, sd = self.sigma_lateral, self.sigma_depth
        return sl * z + (sd - sl) * np.sum(z * d, axis=-1, keepdims=True) * d

    def translation_logpdf(self, x: np.ndarray, t_obs: np.ndarray) -> np.ndarray:
        """``log N(x; 0, Sigma(t_obs))`` per row ``(N,)``: with ``a = x . d``,
        ``-(|x|^2 - a^2) / (2 sl^2) - a^2 / (2 sd^2) - 2 log sl - log sd - 3/2 log 2 pi``."""
        d = self.ray(t_obs)
        x = np.asarray(x, float)
        a = np.sum(x * d, axis=-1)
        sl, sd = self.sigma_lateral, self.sigma_depth
        return (-0.5 * (np.sum(x * x, axis=-1) - a * a) / sl ** 2 - 0.5 * a * a / sd ** 2
                - 2.0 * np.log(sl) - np.log(sd) - 1.5 * np.log(2.0 * np.pi))

