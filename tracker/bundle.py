"""Offline: the skeleton fitted to every frame's detections at once.

A bundle adjustment of the body, the last stage of ``--smooth bundle``
(:func:`tracker.pipeline.track_detections`).  The unknowns are the joints ``X (T, 15, 3)``
of every frame (the pelvis the midpoint of the hips, as in :mod:`tracker.body`, so 14
free joints a frame) and the subject's bone lengths ``L (14,)``.  The fit minimises::

    E(X, L) = - sum_{c,t,j} w_ctj log((1 - eps) N(d_ctj; pi_c(X_tj), sigma_j^2 I) + eps / A_c)
              - sum_{t,j} log p_j(Y_{t+1,j} - 2 Y_tj + Y_{t-1,j})
              + sum_{t,b} (|X_t,child(b) - X_t,parent(b)| - L_b)^2 / (2 s_b^2)

- the first sum is the tracker's own robust keypoint term
  (:class:`observations.keypoints.KeypointLikelihood`: its ``sigma_px``, outlier rate and
  image areas, ``w`` the detection confidence);
- ``Y`` is what moves (:func:`moving`): the pelvis, and every other joint relative to its
  parent, so a whole-body acceleration is scored once, at the pelvis, and not again at
  every joint; ``p_j`` is the density of ``Y_j``'s second differences, an isotropic
  two-part Gaussian scale mixture (:class:`MotionPrior`): accelerations in motion capture
  are heavy-tailed (their RMS is 3 to 8 times their median absolute value), so one
  Gaussian would either flatten a kick or let the detections' noise through;
- the last sum holds every bone at one length over the whole take, to ``s_b``
  (:attr:`MotionPrior.length_sd`; the spine, which spans several segments, bends by
  centimetres).

**Minimisation.**  Expectation-maximisation over the two mixtures: at the current ``X``
each keypoint's inlier responsibility and each second difference's expected precision
are computed, and the quadratic problem they weight is taken one Levenberg-Marquardt
step (its sparse normal equations solved directly: the second differences couple three
frames, the lengths every frame).  A step is kept only when ``E`` itself decreases, so
``E`` never rises; the fit stops when it falls by less than ``tol`` (relative) or after
``max_iter`` steps.  The projection's 2 x 3 Jacobians are central differences (the
cameras' distortion included); everything else is analytic.

**Choices.**  Two parts, relative to the parents, were chosen on cmu_135, a subject no
density was fitted on and not one of the held-out subjects of ``docs/results/tracking.md``
(``python benchmarks/bundle.py --absolute --components 1 2 3``; six recordings, three
scenarios, started from RANSAC + RTS at 24.0 mm): 14.1 mm against 15.6 with the joints'
own accelerations, 16.4 with one part, 15.0 with three.

The fit is a local one: it refines the track it starts from, so a left-right swap that
track made stays made.  :func:`tracker.pipeline.track_detections` starts it from the
forward-backward smoother's track (:func:`tracker.pipeline.forward_backward`), the
``"ransac+bundle"`` baseline (:mod:`tracker.baseline.triangulation`) from the RTS
smoother's; on cmu_135 the first ends at a lower ``E`` every time and 0.4 mm further
from the truth on average (14.5 against 14.1 mm).  It needs two cameras or more: with
one, even with the bone lengths held, the energy's minimum moves the body towards the
camera, limbs turned along the rays, where the same image motion is a smaller motion
(``docs/results/tracking.md``, "Offline, one camera").  The spread reported with it is the
starting track's (the fit's own marginal variances would need the inverse of its normal
matrix).  Memory grows linearly with the frames, about 0.15 MB a frame
(:data:`tracker.resources.BUNDLE_BYTES`, checked before a track starts), so a track
longer than :data:`tracker.resources.BUNDLE_WINDOW` frames (a minute at 30 Hz) is fitted
in overlapping windows (:func:`bundle_adjust`'s ``window``): on 135_02 (1,300 frames,
multiview and occluded) windows of 1,800, 600 and 300 frames end within 0.03 mm of one
fit of all frames (``python benchmarks/bundle.py --components 2 --recordings 1 --frames 0
--scenarios multiview,occluded --windows 0 1800 600 300``).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np
import scipy.sparse as sp
from scipy.linalg import solveh_banded
from scipy.special import logsumexp

from priors.gfmm import one_blas_thread
from tracker.resources import BUNDLE_WINDOW, WINDOW_OVERLAP
from tracker.body import BONE_CHILDREN, BONE_PARENTS, JOINT_INDEX, N_BONES, N_JOINTS

__all__ = ["MotionPrior", "BundleResult", "bundle_adjust", "DEFAULT_MOTION", "MIN_LENGTH_SD"]

#: Smallest bone-length spread (metres) of :meth:`MotionPrior.fit`: mocap bones are rigid,
#: but a detector's keypoint is not a joint centre, so a length is held to 5 mm, not to 0.
MIN_LENGTH_SD = 0.005

_PELVIS, _LHIP, _RHIP = JOINT_INDEX["pelvis"], JOINT_INDEX["lhip"], JOINT_INDEX["rhip"]
_FREE = np.array([j for j in range(N_JOINTS) if j != _PELVIS])       # the 14 free joints
_FD_STEP_M = 1e-5
_PARENT = np.array([0, *BONE_PARENTS])          # each joint's parent (the pelvis its own)


def moving(X: np.ndarray, relative: bool) -> np.ndarray:
    """What :class:`MotionPrior` scores the second differences of: the joints ``(..., 15,
    3)``, or with ``relative`` each joint less its parent (the pelvis as it is)."""
    if not relative:
        return X
    out = X - X[..., _PARENT, :]
    out[..., 0, :] = X[..., 0, :]
    return out


@dataclass(frozen=True)
class MotionPrior:
    """Densities of the fit (module docstring): per joint, an isotropic Gaussian scale
    mixture of ``K`` parts of its acceleration (relative to its parent's, with
    ``relative``: :func:`moving`), and per bone the spread of its length over a take.

    Attributes
    ----------
    weights : (15, K)
        Each joint's mixture weights (rows sum to 1).
    sigma_acc : (15, K)
        Each part's per-axis standard deviation of the acceleration, m/s^2; at ``fps``
        the second difference's is ``sigma_acc / fps^2`` (the densities are taken as the
        same at every rate).
    length_sd : (14,)
        Each bone length's standard deviation within a take, metres.
    relative : bool
        Whether the accelerations are relative to the parents' (the pelvis's its own).
    """

    weights: np.ndarray
    sigma_acc: np.ndarray
    length_sd: np.ndarray
    relative: bool = True

    def __post_init__(self):
        w = np.array(self.weights, float)
        s = np.array(self.sigma_acc, float)
        sd = np.array(self.length_sd, float)
        if w.ndim != 2 or w.shape[0] != N_JOINTS or s.shape != w.shape or sd.shape != (N_BONES,):
            raise ValueError(f"MotionPrior: expected weights and sigma_acc ({N_JOINTS}, K) and length_sd "
                             f"({N_BONES},), got {w.shape}, {s.shape}, {sd.shape}")
        if not (np.isfinite(w).all() and (w > 0).all() and np.allclose(w.sum(1), 1.0, atol=1e-6)):
            raise ValueError("MotionPrior: each joint's weights must be positive and sum to 1")
        if not (np.isfinite(s).all() and (s > 0).all() and np.isfinite(sd).all() and (sd > 0).all()):
            raise ValueError("MotionPrior: sigma_acc and length_sd must be positive")
        for name, value in (("weights", w), ("sigma_acc", s), ("length_sd", sd)):
            value.setflags(write=False)
            object.__setattr__(self, name, value)

    @classmethod
    def fit(cls, recordings: Sequence, n_components: int = 2, min_length_sd: float = MIN_LENGTH_SD,
            n_iter: int = 200, relative: bool = True) -> "MotionPrior":
        """Fit on recordings (``positions (T, 15, 3)`` and ``fps`` each, e.g.
        :class:`tracker.data.dataset.Prepared`), every recording weighted by its frames:
        each joint's mixture of ``n_components`` parts by EM on its second differences
        times ``fps^2`` (at most ``n_iter`` iterations, until no weight moves by 1e-6 and
        no scale by a relative 1e-6), each bone's spread the standard deviation of its
        length about its median in each take (at least ``min_length_sd``)."""
        if int(n_components) < 1 or int(n_iter) < 1:
            raise ValueError(f"MotionPrior.fit: n_components and n_iter must be at least 1, got {n_components}, "
                             f"{n_iter}")
        acc, dev = [], []
        for r in recordings:
            p = np.asarray(r.positions, float)
            if p.ndim != 3 or p.shape[1:] != (N_JOINTS, 3) or len(p) < 3:
                raise ValueError(f"{getattr(r, 'name', 'recording')}: expected positions (T >= 3, 15, 3), "
                                 f"got {p.shape}")
            acc.append(np.diff(moving(p, relative), 2, axis=0) * float(r.fps) ** 2)
            length = np.linalg.norm(p[:, BONE_CHILDREN] - p[:, BONE_PARENTS], axis=-1)
            dev.append(length - np.median(length, axis=0))
        if not acc:
            raise ValueError("MotionPrior.fit: no recordings")
        a = np.concatenate(acc)                                     # (N, 15, 3)
        sq = (a * a).sum(-1)                                        # (N, 15)
        # start: parts from the median's scale to twice the RMS's
        lo, hi = np.sqrt(np.median(sq, 0) / 3.0), 2.0 * np.sqrt(sq.mean(0) / 3.0)
        if n_components == 1:
            return cls(np.ones((N_JOINTS, 1)), np.sqrt(sq.mean(0) / 3.0)[:, None],
                       np.maximum(np.concatenate(dev).std(0), float(min_length_sd)), relative)
        s = lo[:, None] * (hi / lo)[:, None] ** np.linspace(0.0, 1.0, n_components)
        w = np.full((N_JOINTS, n_components), 1.0 / n_components)
        for _ in range(n_iter):
            log_r = np.log(w) - 3.0 * np.log(s) - 0.5 * sq[..., None] / s ** 2     # (N, 15, K)
            r = np.exp(log_r - logsumexp(log_r, axis=-1, keepdims=True))
            n = r.sum(0)
            w_new = n / n.sum(-1, keepdims=True)
            s_new = np.sqrt((r * sq[..., None]).sum(0) / (3.0 * n))
            done = max(np.abs(w_new - w).max(), np.abs(s_new / s - 1.0).max()) < 1e-6
            w, s = w_new, s_new
            if done:
                break
        sd = np.maximum(np.concatenate(dev).std(0), float(min_length_sd))
        return cls(w, s, sd, relative)

    def _log_parts(self, second_difference: np.ndarray, fps: float) -> tuple[np.ndarray, np.ndarray]:
        """Each part's log weight times density at ``second_difference (..., 15, 3)``,
        ``(..., 15, K)``, and the parts' scales in metres per frame^2, ``(15, K)``."""
        s = self.sigma_acc / float(fps) ** 2
        sq = (np.asarray(second_difference, float) ** 2).sum(-1)[..., None]
        return np.log(self.weights) - 3.0 * np.log(s) - 1.5 * np.log(2 * np.pi) - 0.5 * sq / s ** 2, s

    def log_density(self, second_difference: np.ndarray, fps: float) -> np.ndarray:
        """Log density of second differences ``(..., 15, 3)`` (metres per frame^2) at ``fps``, ``(..., 15)``."""
        return logsumexp(self._log_parts(second_difference, fps)[0], axis=-1)

    def precision(self, second_difference: np.ndarray, fps: float) -> np.ndarray:
        """The EM weights: each second difference's expected precision under its parts'
        responsibilities, ``(..., 15)`` (per frame^-4, metres^-2)."""
        log_p, s = self._log_parts(second_difference, fps)
        r = np.exp(log_p - logsumexp(log_p, axis=-1, keepdims=True))
        return (r / s ** 2).sum(-1)


#: :meth:`MotionPrior.fit` on every recording of the training subjects of
#: ``../shared/data/mocap`` at 30 Hz (cmu_05 cmu_07 cmu_55 cmu_64 cmu_87 hdm05_bd hdm05_dg;
#: ``python benchmarks/bundle.py --defaults`` prints it).
DEFAULT_MOTION = MotionPrior(
    weights=np.array([
        [0.6877, 0.3123], [0.6452, 0.3548], [0.7533, 0.2467], [0.6902, 0.3098], [0.6452, 0.3548],
        [0.7855, 0.2145], [0.7109, 0.2891], [0.7993, 0.2007], [0.7722, 0.2278], [0.7649, 0.2351],
        [0.6981, 0.3019], [0.6883, 0.3117], [0.7513, 0.2487], [0.6745, 0.3255], [0.6572, 0.3428],
    ]),
    sigma_acc=np.array([
        [1.059, 5.438], [0.1643, 1.406], [1.839, 18], [1.738, 20.49], [0.1643, 1.406],
        [2.272, 20.35], [2.055, 19.22], [0.9961, 4.48], [0.566, 2.648], [0.5046, 3.191],
        [1.164, 7.607], [0.896, 7.092], [0.4641, 2.964], [1.187, 7.316], [0.8394, 6.635],
    ]),
    length_sd=np.array([0.005, 0.005, 0.005, 0.005, 0.005, 0.005, 0.02516, 0.005, 0.005, 0.005, 0.005, 0.005,
                        0.005, 0.005]),
    relative=True,
)


@dataclass
class BundleResult:
    """What :func:`bundle_adjust` found.

    Attributes
    ----------
    joints : (T, 15, 3) metres, the pelvis the hips' midpoint
    lengths : (14,) metres, the fitted bone lengths
    energy : list of float, ``E`` after each kept step (the first the start's)
    iterations : int, steps taken
    inlier : (C, T, 15) each keypoint's inlier responsibility at the end (0 where not seen)
    """

    joints: np.ndarray
    lengths: np.ndarray
    energy: list = field(default_factory=list)
    iterations: int = 0
    inlier: np.ndarray | None = None


class _Problem:
    """The terms of ``E`` and their sparse Jacobian for one set of detections."""

    def __init__(self, likelihood, uv, visible, confidence, fps, motion: MotionPrior):
        rig = likelihood.rig
        self.rig, self.fps, self.motion = rig, float(fps), motion
        self.C, self.T = uv.shape[:2]
        self.uv = np.where(visible[..., None], uv, 0.0)
        w = visible.astype(float)
        if confidence is not None:
            w = w * np.nan_to_num(np.asarray(confidence, float), nan=0.0)
        self.w = w                                                            # (C, T, J)
        sigma = np.broadcast_to(np.asarray(likelihood.sigma_px, float), (N_JOINTS,))
        eps = float(likelihood.outlier_rate)
        self.inv_sigma = 1.0 / sigma
        self.log_in = np.log1p(-eps) - np.log(2 * np.pi * sigma ** 2)           # (J,)
        self.log_out = np.log(eps) - np.log(rig.image_areas)                   # (C,)
        self.length_sd = motion.length_sd
        self.n_free = 3 * len(_FREE) * self.T
        self._structure()

    # -- variables -------------------------------------------------------------------
    def joints(self, x: np.ndarray) -> np.ndarray:
        X = np.empty((self.T, N_JOINTS, 3))
        X[:, _FREE] = x[: self.n_free].reshape(self.T, len(_FREE), 3)
        X[:, _PELVIS] = 0.5 * (X[:, _LHIP] + X[:, _RHIP])
        return X

    @staticmethod
    def pack(X: np.ndarray, lengths: np.ndarray) -> np.ndarray:
        return np.concatenate([X[:, _FREE].ravel(), lengths])

    def _structure(self) -> None:
        """Column of every (frame, joint, axis) of the full joints, the pelvis mapped to
        both hips at half weight: ``cols (T, 15, 3, 2)``, ``coef (15, 2)``."""
        T = self.T
        col = np.full((T, N_JOINTS, 3, 2), -1)
        free = np.arange(self.n_free).reshape(T, len(_FREE), 3)
        first, second = col[..., 0], col[..., 1]                    # views
        first[:, _FREE] = free
        second[:, _FREE] = free                                     # a duplicate of weight 0
        first[:, _PELVIS] = free[:, list(_FREE).index(_LHIP)]
        second[:, _PELVIS] = free[:, list(_FREE).index(_RHIP)]
        coef = np.zeros((N_JOINTS, 2))
        coef[_FREE, 0] = 1.0
        coef[_PELVIS] = 0.5
        self.col, self.coef = col, coef

    # -- terms -----------------------------------------------------------------------
    def _project(self, X):
        uv, valid = self.rig.project(X, return_mask=True)                  # (C, T, J, 2)
        return np.where(valid[..., None], uv, 0.0), valid

    def energy(self, x: np.ndarray) -> float:
        X = self.joints(x)
        return self._reprojection_energy(X) + self._motion_energy(X) + self._length_energy(X, x[self.n_free:])

    def _keypoint_terms(self, X):
        uv, valid = self._project(X)
        d2 = ((uv - self.uv) ** 2).sum(-1) * self.inv_sigma ** 2                # (C, T, J)
        log_in = self.log_in - 0.5 * d2
        log_in = np.where(valid, log_in, -np.inf)
        log_out = np.broadcast_to(self.log_out[:, None, None], log_in.shape)
        return uv, valid, log_in, log_out

    def _reprojection_energy(self, X) -> float:
        _, _, log_in, log_out = self._keypoint_terms(X)
        return -float((self.w * np.logaddexp(log_in, log_out)).sum())

    def _motion_energy(self, X) -> float:
        if self.T < 3:
            return 0.0
        return -float(self.motion.log_density(np.diff(moving(X, self.motion.relative), 2, axis=0), self.fps).sum())

    def _length_energy(self, X, lengths) -> float:
        length = np.linalg.norm(X[:, BONE_CHILDREN] - X[:, BONE_PARENTS], axis=-1)
        return float((0.5 * ((length - lengths) / self.length_sd) ** 2).sum())

    def inlier(self, X) -> np.ndarray:
        _, _, log_in, log_out = self._keypoint_terms(X)
        return np.where(self.w > 0, np.exp(log_in - np.logaddexp(log_in, log_out)), 0.0)

    def linearise(self, x: np.ndarray) -> tuple[np.ndarray, sp.csr_matrix]:
        """The weighted residuals of the EM surrogate at ``x`` and their Jacobian."""
        X = self.joints(x)
        lengths = x[self.n_free:]
        rows, cols, vals, res = [], [], [], []
        n = 0

        def add(r, jt, jvals):
            """Residuals ``r (R,)`` with Jacobian entries on full-joint cells ``jt (R, k, 3)``
            (indices into (T, 15)) of values ``jvals (R, k, 3)``."""
            nonlocal n
            R, k = jvals.shape[:2]
            rr = np.broadcast_to((n + np.arange(R))[:, None, None, None], (R, k, 3, 2))
            t, j = np.divmod(jt, N_JOINTS)
            cc = self.col[t, j]                                              # (R, k, 3, 2)
            vv = jvals[..., None] * self.coef[j][:, :, None, :]
            keep = vv != 0
            rows.append(rr[keep]), cols.append(cc[keep]), vals.append(vv[keep]), res.append(r)
            n += R

        # keypoints: sqrt(w gamma) (pi(X) - d) / sigma, two rows each
        uv, valid, log_in, log_out = self._keypoint_terms(X)
        gamma = np.exp(log_in - np.logaddexp(log_in, log_out))
        q = np.sqrt(np.where(valid, self.w * gamma, 0.0)) * self.inv_sigma       # (C, T, J)
        used = q > 0
        Jp = self._pixel_jacobians(X)                                        # (C, T, J, 2, 3)
        c_i, t_i, j_i = np.nonzero(used)
        qq = q[used][:, None]
        r = (qq * (uv[used] - self.uv[used])).ravel()                        # (2K,)
        jac = (qq[:, :, None] * Jp[used]).reshape(-1, 1, 3)                  # (2K, 1, 3)
        cell = np.repeat(t_i * N_JOINTS + j_i, 2)[:, None]
        add(r, cell, jac)

        # motion: sqrt(lambda) (Y_{t+1} - 2 Y_t + Y_{t-1}), Y = moving(X), three rows per (t, j)
        if self.T > 2:
            d = np.diff(moving(X, self.motion.relative), 2, axis=0)          # (T-2, J, 3)
            lam = np.sqrt(self.motion.precision(d, self.fps))                # (T-2, J)
            r = (lam[..., None] * d).ravel()
            t = np.arange(1, self.T - 1)[:, None, None]
            j = np.arange(N_JOINTS)[None, :, None]
            parent = _PARENT[None, :, None] if self.motion.relative else j
            sign = np.where(np.arange(N_JOINTS) > 0, -1.0, 0.0) if self.motion.relative else np.zeros(N_JOINTS)
            cells = np.concatenate([(t + s) * N_JOINTS + who for s in (-1, 0, 1) for who in (j, parent)], -1)
            cells = np.repeat(cells.reshape(-1, 6), 3, axis=0)               # (rows, 3 frames x 2 joints)
            axis = np.tile(np.eye(3), ((self.T - 2) * N_JOINTS, 1))          # (rows, 3)
            lam_r = np.repeat(lam.ravel(), 3)[:, None]
            sign_r = np.tile(np.repeat(sign, 3), self.T - 2)[:, None]
            jac = np.stack([lam_r * axis * c * f for c in (1.0, -2.0, 1.0) for f in (1.0, sign_r)], 1)
            add(r, cells, jac)

        # lengths: (|X_c - X_p| - L_b) / s_b, one row per (t, b), and -1 / s_b on L_b
        v = X[:, BONE_CHILDREN] - X[:, BONE_PARENTS]                         # (T, B, 3)
        length = np.linalg.norm(v, axis=-1)
        u = v / np.maximum(length, 1e-9)[..., None] / self.length_sd[:, None]
        r = ((length - lengths) / self.length_sd).ravel()
        t = np.arange(self.T)[:, None]
        cells = np.stack([t * N_JOINTS + BONE_CHILDREN, t * N_JOINTS + BONE_PARENTS], -1).reshape(-1, 2)
        start = n
        add(r, cells, np.stack([u, -u], 2).reshape(-1, 2, 3))
        rows.append(start + np.arange(r.size))
        cols.append(self.n_free + np.tile(np.arange(N_BONES), self.T))
        vals.append(np.tile(-1.0 / self.length_sd, self.T))

        J = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                          shape=(n, self.n_free + N_BONES))
        return np.concatenate(res), J

    def _pixel_jacobians(self, X) -> np.ndarray:
        cols = []
        for k in range(3):
            d = np.zeros(3)
            d[k] = _FD_STEP_M
            cols.append((self._project(X + d)[0] - self._project(X - d)[0]) / (2 * _FD_STEP_M))
        return np.stack(cols, axis=-1)


def _solve(A: sp.spmatrix, b: np.ndarray, n: int, fit_lengths: bool = True) -> np.ndarray:
    """``A^-1 b`` for the damped normal matrix: its joints' block ``A[:n, :n]`` is banded
    (frames in order, the second differences reach two frames), the last rows and columns
    are the lengths'; a banded Cholesky of the block and the lengths' Schur complement
    (a few milliseconds where a general sparse LU takes a second).  Without
    ``fit_lengths`` the lengths are held: their step is 0 and the block alone is solved."""
    A = A.tocsr()
    block = A[:n, :n].tocoo()
    upper = block.row <= block.col
    u = int(np.max(block.col[upper] - block.row[upper]))
    ab = np.zeros((u + 1, n))
    ab[u + block.row[upper] - block.col[upper], block.col[upper]] = block.data[upper]
    if not fit_lengths:
        return np.concatenate([solveh_banded(ab, b[:n]), np.zeros(len(b) - n)])
    B = A[:n, n:].toarray()
    D = A[n:, n:].toarray()
    Z = solveh_banded(ab, np.column_stack([b[:n], B]))
    y = np.linalg.solve(D - B.T @ Z[:, 1:], b[n:] - B.T @ Z[:, 0])
    return np.concatenate([Z[:, 0] - Z[:, 1:] @ y, y])


def bundle_adjust(start: np.ndarray, keypoints, likelihood, fps: float, lengths: np.ndarray | None = None,
                  motion: MotionPrior | None = None, max_iter: int = 50, tol: float = 1e-7,
                  progress: Callable[[int, int], None] | None = None, window: int | None = BUNDLE_WINDOW,
                  overlap: int = WINDOW_OVERLAP) -> BundleResult:
    """Fit the skeleton to every frame's detections (module docstring).

    Parameters
    ----------
    start : (T, 15, 3)
        The track to refine (metres); its pelvis is replaced by the hips' midpoint.
    keypoints : Keypoints2D-like
        ``uv (C, T, 15, 2)``, ``visible (C, T, 15)`` and optional ``confidence``.
    likelihood : KeypointLikelihood
        The detections' model (``rig``, ``sigma_px``, ``outlier_rate``), two cameras or more.
    fps : float
        Frame rate of the detections, Hz.
    lengths : (14,), optional
        Starting bone lengths; default the median of the start's.
    motion : MotionPrior, optional
        Default :data:`DEFAULT_MOTION`.
    max_iter, tol
        At most ``max_iter`` Levenberg-Marquardt steps; stop when a kept step lowers ``E``
        by less than ``tol * |E|``.
    progress : callable(k, n), optional
        Called after each step with ``n = max_iter``, and at the end with ``k = n`` the
        steps taken (as :func:`tracker.progress.progress_bar` draws it); over windows,
        the steps of every window so far against ``max_iter`` for each.
    window, overlap
        A track longer than ``window`` frames is fitted in windows of that many frames,
        each sharing ``overlap`` frames with the next, so that memory stays that of one
        window (:data:`tracker.resources.BUNDLE_BYTES` a frame); ``window=None`` fits
        all frames at once, however many.  The first window fits
        the bone lengths; the others hold them, so the bones keep one length over the
        whole track.  In a shared stretch the two windows' joints are blended, the
        earlier's weight falling linearly from 1 to 0 across it.  ``energy`` is then
        each window's list in turn, ``iterations`` their sum.

    Raises
    ------
    ValueError
        Fewer than two cameras, or shapes that do not match.
    """
    motion = DEFAULT_MOTION if motion is None else motion
    rig = likelihood.rig
    if len(rig) < 2:
        raise ValueError("--smooth bundle fits the skeleton to the detections of two cameras or more; "
                         f"the rig has {len(rig)}")
    start = np.asarray(start, float)
    uv = np.asarray(keypoints.uv, float)
    visible = np.asarray(keypoints.visible, bool)
    if uv.shape[:1] != (len(rig),) or uv.shape[2:] != (N_JOINTS, 2) or start.shape != (uv.shape[1], N_JOINTS, 3):
        raise ValueError(f"bundle_adjust: start {start.shape} and keypoints {uv.shape} do not match a rig of "
                         f"{len(rig)} cameras")
    if not np.isfinite(start).all():
        raise ValueError("bundle_adjust: the start track is not finite")
    X0 = start.copy()
    X0[:, _PELVIS] = 0.5 * (X0[:, _LHIP] + X0[:, _RHIP])
    if lengths is None:
        lengths = np.median(np.linalg.norm(X0[:, BONE_CHILDREN] - X0[:, BONE_PARENTS], axis=-1), axis=0)
    T = len(X0)
    window, overlap = (max(T, int(overlap)) + 1 if window is None else int(window)), int(overlap)
    if window < 3 or not 0 < overlap < window:
        raise ValueError(f"bundle_adjust: window must be at least 3 frames and overlap between 1 and "
                         f"window - 1, got window {window}, overlap {overlap}")
    confidence = getattr(keypoints, "confidence", None)
    lengths = np.asarray(lengths, float)
    starts = list(range(0, max(T - overlap, 1), window - overlap)) if T > window else [0]
    out = BundleResult(X0.copy(), lengths)
    done = 0

    def tick(k: int, n: int) -> None:
        if progress is not None and k < n:
            progress(done + k, max_iter * len(starts))

    with one_blas_thread():                 # the banded Cholesky: threads stall when the cores are busy
        for i, a in enumerate(starts):
            b = min(a + window, T)
            part = slice(a, b)
            problem = _Problem(likelihood, uv[:, part], visible[:, part],
                               None if confidence is None else np.asarray(confidence)[:, part], fps, motion)
            fit = _minimise(problem, problem.pack(X0[part], out.lengths), max_iter, tol, tick, fit_lengths=i == 0)
            out.lengths = fit.lengths
            if i == 0:
                out.joints[part], out.inlier = fit.joints, fit.inlier
            else:
                o = overlap                                      # every later window is longer than that
                fade = np.linspace(1.0, 0.0, o + 2)[1:-1, None, None]          # the earlier window's weight
                out.joints[a:a + o] = fade * out.joints[a:a + o] + (1.0 - fade) * fit.joints[:o]
                out.joints[a + o:b] = fit.joints[o:]
                out.inlier = np.concatenate([out.inlier[:, :a + o], fit.inlier[:, o:]], axis=1)
            out.energy += fit.energy
            out.iterations += fit.iterations
            done += fit.iterations
    if progress is not None:
        progress(done, done)                                          # done: the bar closes
    return out


def _minimise(problem: _Problem, x: np.ndarray, max_iter: int, tol: float, progress,
              fit_lengths: bool = True) -> BundleResult:
    """The Levenberg-Marquardt loop of :func:`bundle_adjust` from the packed start ``x``."""
    E = problem.energy(x)
    out = BundleResult(problem.joints(x), x[problem.n_free:].copy(), [E])
    damping = 1e-3
    for k in range(max_iter):
        r, J = problem.linearise(x)
        H = (J.T @ J).tocsc()
        g = J.T @ r
        diag = H.diagonal()
        kept = False
        for _ in range(12):
            A = H + sp.diags(damping * np.maximum(diag, 1e-12) + 1e-12)
            step = _solve(A, -g, problem.n_free, fit_lengths)
            x_new = x + step
            E_new = problem.energy(x_new)
            if np.isfinite(E_new) and E_new < E:
                kept = True
                damping = max(damping / 3.0, 1e-9)
                break
            damping *= 4.0
        out.iterations = k + 1
        if progress is not None:
            progress(k + 1, max_iter)
        if not kept:
            break
        drop = E - E_new
        x, E = x_new, E_new
        out.energy.append(E)
        if drop < tol * abs(E):
            break
    out.joints = problem.joints(x)
    out.lengths = x[problem.n_free:].copy()
    out.inlier = problem.inlier(out.joints)
    return out
