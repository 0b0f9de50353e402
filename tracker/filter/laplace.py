"""A locally optimal (Laplace) proposal for the root translation, its density in the weights.

Given a particle's next rotation ``R`` and bone directions ``x`` (drawn first: the
rotation by the root model, the directions by the prior), its joints are ``t + o_j``
with offsets ``o_j = compose(R, 0, x, lengths)_j``, so the part of the target that
depends on the next translation ``t`` alone is

    pi(t) ∝ p(t | t_{t-1}, v_{t-1}) p(z | t + o),

the root model's translation density (a two-width mixture, :mod:`tracker.filter.root`)
times the keypoint likelihood (:class:`observations.keypoints.KeypointLikelihood`).  In
multiview ``pi`` has one sharp peak.  :meth:`LaplaceRootProposal.fit` finds it for every
particle at once by Gauss-Newton on the reprojection residuals: each step linearises
every keypoint's projection (forward differences of the rig's own projection,
:meth:`observations.camera.CameraRig.project`, so lens distortion is in), weights
keypoint ``(c, j)`` by ``w_cj gamma_cj / sigma_j^2`` where ``gamma_cj`` is the posterior
probability that the detection is an inlier of the likelihood's Gaussian-plus-uniform
mixture at the current ``t`` (the likelihood's own robust weight, iteratively
reweighted), adds the root model's precision (its narrow and wide components weighted
by their responsibilities at the current ``t``), and solves the 3 x 3 normal equations.

At the optimum the likelihood is replaced by its Gauss-Newton quadratic, ``exp(-t^T H t
/ 2 + b^T t)``.  Times the root model's two-width Gaussian mixture, that is exactly a
mixture of two Gaussians, one per width, each of precision ``H + P_k`` (``P_k`` the
component's precision), weighted by the component's share times its evidence under
the quadratic; that mixture (its precisions divided by ``inflation^2``) is the Laplace
approximation ``q_L(t | R, x, z)`` (:class:`LaplaceFit`).  A single Gaussian at the
mode would sit between the two on a frame where the body accelerates (the mode moves
from the narrow to the wide component as the detections pull away from the model's
prediction); the mixture keeps both.  Without a tail it is one Gaussian.

**The mixture.**  The translation is drawn from

    q(t | R, x, z) = alpha q_L(t | R, x, z) + (1 - alpha) p(t | t_{t-1}, v_{t-1}),

the rotation vector ``omega`` from the root model in both components.  The model's share
``1 - alpha`` keeps the importance ratio below ``1 / (1 - alpha)`` wherever ``q_L`` is
too narrow or misplaced (a pose whose limbs are wrong, a frame of outliers), and keeps
the heavy tail of the root model covered: a sudden acceleration the model allows is
still proposed.  The correction is the log of

    p(t, omega | r_{t-1}) / q(t, omega | r_{t-1}, x, z) = p(t | r_{t-1}) / q(t | ...),

the rotation's density cancelling since both components draw it from the model
(:meth:`LaplaceRootProposal.propose` returns it per particle, the mixture density for
every particle, whichever component drew it).  The likelihood is then applied as
usual by the proposal it is used in (:class:`tracker.filter.proposals.DetectionDrivenProposal`,
inside the partitioned or annealed ones), so the filter stays a proper importance
sampler of the model's posterior.

**Choices.**  ``alpha`` is 0.8 by default: most particles start at the peak, one in five
from the model.  The fit uses, by default, the keypoints of the partitioned proposal's
torso stage (pelvis, hips and neck; :data:`TORSO_JOINTS`), the keypoints the torso stage
weights by: those depend on the root and the trunk only, while a limb freshly drawn from
the prior, not yet resampled, would pull the translation towards its own error.  With
that choice ``q_L`` is close to the torso stage's own target, so its weights depend on
little more than the particle's rotation and trunk.  Three Gauss-Newton steps from the
model's predicted translation reach the peak to a small fraction of a millimetre (the
cost is four projections of the fitted joints per step, small beside the moves).  ``inflation``
is 1: the Laplace approximation is already conditional on the particle's pose, so its
width is the posterior's own; wider is safe, only less efficient.  Where no fitted
keypoint is seen in a frame, or for a particle whose fit failed (a non-finite optimum,
a Hessian that is not positive definite), the model alone draws the translation and
the correction is zero.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tracker.body import JOINT_INDEX, N_JOINTS, compose
from tracker.filter.root import ConstantVelocityRoot, RootState, gaussian_logpdf

__all__ = ["LaplaceRootProposal", "LaplaceFit", "TORSO_JOINTS", "ROOT_PROPOSALS"]

#: The keypoints the Laplace fit uses by default: those the partitioned proposal's torso
#: stage weights by (pelvis, hips and neck).
TORSO_JOINTS = np.array([JOINT_INDEX[j] for j in ("pelvis", "lhip", "rhip", "neck")])

#: The named root proposals :class:`tracker.filter.particle.ParticleFilter` builds itself.
ROOT_PROPOSALS = ("laplace",)


def _gaussian_logpdf_precision(x: np.ndarray, chol: np.ndarray) -> np.ndarray:
    """Log-density of ``N(0, (L L^T)^{-1})`` at ``x (N, 3)``, with ``chol = L (N, 3, 3)``
    the lower Cholesky factor of the precision."""
    y = np.einsum("nji,nj->ni", chol, x)                     # L^T x
    logdet = np.sum(np.log(np.diagonal(chol, axis1=1, axis2=2)), axis=1)
    return -0.5 * np.sum(y * y, axis=1) + logdet - 1.5 * np.log(2.0 * np.pi)


class LaplaceRootProposal:
    """Mixture of the root model and the Laplace approximation of the root translation's
    conditional posterior (module docstring).

    Parameters
    ----------
    likelihood : KeypointLikelihood
        The filter's keypoint likelihood: its rig, ``sigma_px`` and ``outlier_rate`` make
        the residuals and their robust weights.
    root_model : ConstantVelocityRoot
        Fitted root dynamics; its translation density is the fit's prior and enters the
        weights.
    weight : float
        ``alpha``, the share of translations drawn from the Laplace approximation, in [0, 1).
    joints : array of int, "torso" or "all"
        The keypoints the fit uses (default :data:`TORSO_JOINTS`).
    iterations : int
        Gauss-Newton steps (at least 1); the Hessian is evaluated once more at the end.
    inflation : float
        Standard-deviation multiplier of ``q_L`` (at least 1 is sensible).
    step_m : float
        Forward-difference step of the projection's Jacobian (metres).
    max_step_m : float
        Largest Gauss-Newton step (metres); a longer one is shortened to it.
    """

    def __init__(self, likelihood, root_model: ConstantVelocityRoot, weight: float = 0.8, joints="torso",
                 iterations: int = 3, inflation: float = 1.0, step_m: float = 1e-4,
                 max_step_m: float = 0.25) -> None:
        if not 0.0 <= float(weight) < 1.0:
            raise ValueError(f"Laplace root proposal weight must be in [0, 1), got {weight}")
        if int(iterations) < 1:
            raise ValueError(f"Laplace root proposal iterations must be at least 1, got {iterations}")
        for name, v in (("inflation", inflation), ("step_m", step_m), ("max_step_m", max_step_m)):
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"Laplace root proposal {name} must be positive, got {v}")
        for name in ("rig", "sigma_px", "outlier_rate"):
            if not hasattr(likelihood, name):
                raise ValueError(f"the Laplace root proposal needs a keypoint likelihood with {name} "
                                 "(observations.keypoints.KeypointLikelihood)")
        root_model._check()
        if isinstance(joints, str):
            if joints not in ("torso", "all"):
                raise ValueError(f"joints must be 'torso', 'all' or joint indices, got {joints!r}")
            joints = TORSO_JOINTS if joints == "torso" else np.arange(N_JOINTS)
        joints = np.unique(np.asarray(joints, dtype=int))
        if joints.size == 0 or joints.min() < 0 or joints.max() >= N_JOINTS:
            raise ValueError(f"joints must be indices in [0, {N_JOINTS}), got {joints}")
        self.likelihood = likelihood
        self.rig = likelihood.rig
        self.root_model = root_model
        self.weight = float(weight)
        self.joints = joints
        self.iterations = int(iterations)
        self.inflation = float(inflation)
        self.step_m = float(step_m)
        self.max_step_m = float(max_step_m)
        sigma = np.broadcast_to(np.asarray(likelihood.sigma_px, float), (N_JOINTS,))[joints]
        eps = float(likelihood.outlier_rate)
        self._precision_px = 1.0 / sigma ** 2                                     # (J,)
        # log((1 - eps) N(r)) - log(eps / A_c) = gap_cj - |r|^2 / (2 sigma_j^2)
        log_norm = np.log1p(-eps) - np.log(2.0 * np.pi * sigma ** 2)
        log_floor = np.log(eps) - np.log(np.asarray(self.rig.image_areas, float))
        self._gap = log_norm[None, :] - log_floor[:, None]                        # (C, J)

    # -- the detections -------------------------------------------------------------
    def keypoint_weights(self, uv, visible, confidence=None) -> tuple[np.ndarray, np.ndarray]:
        """The fitted keypoints ``(C, J, 2)`` (zeros where unseen) and their weights
        ``w_cj`` ``(C, J)``, as the likelihood counts them: visible and finite, times the
        confidence (NaN counting as 0)."""
        uv = np.asarray(uv, float)[:, self.joints]
        w = (np.asarray(visible, bool)[:, self.joints] & np.isfinite(uv).all(axis=-1)).astype(float)
        if confidence is not None:
            w *= np.nan_to_num(np.asarray(confidence, float)[:, self.joints], nan=0.0)
        return np.where(w[..., None] > 0, uv, 0.0), w

    # -- the fit ----------------------------------------------------------------------
    def _prior_precision(self, x: np.ndarray) -> np.ndarray:
        """The root model's translation precision ``(N, 3)`` per axis at offsets ``x (N, 3)``
        from its mean: its narrow and wide components weighted by their responsibilities."""
        rm = self.root_model
        s = rm.sigma_translation_
        if rm.tail_weight == 0.0:
            return np.broadcast_to(1.0 / s ** 2, x.shape).copy()
        narrow = np.log1p(-rm.tail_weight) + gaussian_logpdf(x, s)
        wide = np.log(rm.tail_weight) + gaussian_logpdf(x, rm.tail_scale * s)
        rho = 1.0 / (1.0 + np.exp(np.clip(narrow - wide, -700, 700)))             # wide's share
        return ((1.0 - rho)[:, None] / s ** 2) + (rho[:, None] / (rm.tail_scale * s) ** 2)

    def _linearise(self, t: np.ndarray, offsets: np.ndarray, obs: np.ndarray,
                   w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Gauss-Newton Hessian ``(N, 3, 3)`` and gradient ``(N, 3)`` of the negative
        log-likelihood at translations ``t (N, 3)``, the inlier weights taken at ``t``."""
        h = self.step_m
        base = t[:, None, :] + offsets                                           # (N, J, 3)
        pts = np.stack([base, base + [h, 0.0, 0.0], base + [0.0, h, 0.0], base + [0.0, 0.0, h]])
        uvp, valid = self.rig.project(pts, return_mask=True)                    # (C, 4, N, J, 2)
        ok = valid.all(axis=1)                                                   # (C, N, J)
        uv0 = np.where(ok[..., None], uvp[:, 0], 0.0)
        jac = np.where(ok[:, None, ..., None], (uvp[:, 1:] - uvp[:, :1]) / h, 0.0)  # (C, 3, N, J, 2)
        r = uv0 - obs[:, None]                                                   # (C, N, J, 2)
        r2 = np.sum(r * r, axis=-1)
        logit = self._gap[:, None, :] - 0.5 * r2 * self._precision_px
        gamma = 1.0 / (1.0 + np.exp(-np.clip(logit, -700, 700)))                # inlier responsibility
        wt = np.where(ok, w[:, None, :] * gamma * self._precision_px, 0.0)      # (C, N, J)
        hess = np.einsum("cnj,canjd,cbnjd->nab", wt, jac, jac)
        grad = np.einsum("cnj,canjd,cnjd->na", wt, jac, r)
        return hess, grad

    def fit(self, state: RootState, rotation: np.ndarray, directions: np.ndarray, lengths: np.ndarray,
            uv, visible, confidence=None) -> LaplaceFit:
        """The Laplace approximation of every particle's translation posterior.

        Parameters
        ----------
        state : RootState
            The roots of the frame before (the root model's mean translation is
            ``state.translation + state.velocity``).
        rotation : ndarray, shape (N, 3, 3)
            The particles' next rotations.
        directions : ndarray, shape (N, 14, 3)
            Their next bone directions.
        lengths : ndarray, shape (14,)
        uv, visible, confidence
            One frame's detections, ``(C, 15, 2)``, ``(C, 15)``, ``(C, 15)`` or None.

        Returns
        -------
        LaplaceFit
        """
        obs, w = self.keypoint_weights(uv, visible, confidence)
        offsets = compose(rotation, np.zeros(3), directions, lengths)[:, self.joints]
        mu = state.translation + state.velocity
        t = mu.copy()
        for it in range(self.iterations + 1):
            hess, grad = self._linearise(t, offsets, obs, w)
            if it == self.iterations:
                break
            prec = self._prior_precision(t - mu)
            a = hess.copy()
            a[:, [0, 1, 2], [0, 1, 2]] += prec
            with np.errstate(all="ignore"):
                step = -np.linalg.solve(a, (grad + prec * (t - mu))[..., None])[..., 0]
            step = np.where(np.isfinite(step), step, 0.0)
            size = np.linalg.norm(step, axis=1, keepdims=True)
            t = t + step * np.minimum(1.0, self.max_step_m / np.maximum(size, 1e-300))
        # the likelihood at t, as a Gaussian in information form: exp(-x^T H x / 2 + b^T x)
        b = np.einsum("nab,nb->na", hess, t) - grad
        rm = self.root_model
        scales = (1.0, rm.tail_scale) if rm.tail_weight > 0 else (1.0,)
        shares = (1.0 - rm.tail_weight, rm.tail_weight) if rm.tail_weight > 0 else (1.0,)
        means, precisions, log_mix = [], [], []
        for scale, share in zip(scales, shares):
            p = 1.0 / (scale * rm.sigma_translation_) ** 2                        # (3,)
            a = hess.copy()
            a[:, [0, 1, 2], [0, 1, 2]] += p
            eta = b + p * mu
            with np.errstate(all="ignore"):
                m = np.linalg.solve(a, eta[..., None])[..., 0]
                sign, logdet = np.linalg.slogdet(a)
            # log of share * integral N(x; mu, P^{-1}) exp(-x^T H x / 2 + b^T x) dx, up to a
            # constant common to the components
            log_z = (np.log(share) + 0.5 * np.sum(np.log(p)) - 0.5 * np.sum(p * mu * mu, axis=1)
                     + 0.5 * np.sum(eta * m, axis=1) - 0.5 * np.where(sign > 0, logdet, np.nan))
            means.append(m)
            precisions.append(a / self.inflation ** 2)
            log_mix.append(log_z)
        means, precisions, log_mix = np.stack(means, 1), np.stack(precisions, 1), np.stack(log_mix, 1)
        with np.errstate(all="ignore"):
            log_mix = log_mix - np.logaddexp.reduce(log_mix, axis=1, keepdims=True)
        ok = (np.isfinite(t).all(axis=1) & np.isfinite(means).all(axis=(1, 2))
              & np.isfinite(precisions).all(axis=(1, 2, 3)) & np.isfinite(log_mix).all(axis=1))
        safe = np.where(ok[:, None, None, None], precisions, np.eye(3))
        ok &= np.all(np.linalg.eigvalsh(safe) > 0, axis=(1, 2))
        return LaplaceFit(t, means, precisions, log_mix, ok)

    # -- densities and draws ----------------------------------------------------------
    def translation_log_prior(self, state: RootState, translation: np.ndarray) -> np.ndarray:
        """The root model's log-density of the next translations ``(N, 3)``, ``(N,)``."""
        rm = self.root_model
        return rm._mixture_logpdf(translation - state.translation - state.velocity, rm.sigma_translation_)

    def translation_log_q(self, state: RootState, translation: np.ndarray, fit: "LaplaceFit") -> np.ndarray:
        """The mixture's log-density ``log q(t)`` of the translations ``(N, 3)`` (the
        model's alone where ``fit.ok`` is false)."""
        log_p = self.translation_log_prior(state, translation)
        log_l = fit.log_pdf(translation)
        mixed = np.logaddexp(np.log(self.weight) + log_l, np.log1p(-self.weight) + log_p)
        return np.where(fit.ok, mixed, log_p)

    def propose(self, state: RootState, rng: np.random.Generator, uv, visible, confidence,
                directions: np.ndarray, lengths: np.ndarray) -> tuple[RootState, np.ndarray, bool]:
        """Draw every particle's next root and the log of ``p / q`` for its weight.

        The same call as :meth:`tracker.filter.root_proposal.DetectionRootProposal.propose`:
        ``directions (N, 14, 3)`` are the particles' bone directions of this frame
        (already drawn), ``lengths (14,)`` the skeleton.  The root model draws every
        particle's root; then, with probability ``alpha``, a particle's translation is
        redrawn from ``q_L`` given its drawn rotation and directions.  Returns the new
        roots, the corrections ``log p(t) - log q(t)`` ``(N,)`` and whether the
        detections were used (with no fitted keypoint seen: the model's draw and zeros).
        """
        n = state.translation.shape[0]
        model = self.root_model.sample(state, rng)
        if self.weight == 0.0 or not np.any(self.keypoint_weights(uv, visible, confidence)[1] > 0):
            return model, np.zeros(n), False
        fit = self.fit(state, model.rotation, directions, lengths, uv, visible, confidence)
        draw = fit.sample(rng)
        near = fit.ok & (rng.random(n) < self.weight)
        trans = np.where(near[:, None], draw, model.translation)
        new = RootState(model.rotation, trans, model.omega, trans - state.translation, state.without_previous())
        log_p = self.translation_log_prior(state, trans)
        log_q = self.translation_log_q(state, trans, fit)
        return new, np.where(fit.ok, log_p - log_q, 0.0), True


@dataclass(eq=False)
class LaplaceFit:
    """The Laplace approximation ``q_L`` of every particle's translation posterior.

    Under the likelihood linearised at the Gauss-Newton optimum, the posterior of the
    root model's two-width mixture prior is a mixture of two Gaussians, one per width
    (one without a tail), each weighted by its evidence; ``q_L`` is that mixture.

    Attributes
    ----------
    point : ndarray, shape (N, 3)
        The Gauss-Newton optimum of ``log p(z | t) + log p(t | r_{t-1})``.
    means : ndarray, shape (N, K, 3)
        The components' means (``K`` 2 with a tail, else 1).
    precisions : ndarray, shape (N, K, 3, 3)
        Their precisions (divided by ``inflation^2``).
    log_mix : ndarray, shape (N, K)
        Their normalised log-weights.
    ok : ndarray of bool, shape (N,)
        Everything finite and every precision positive definite; elsewhere the other
        fields are meaningless.
    """

    point: np.ndarray
    means: np.ndarray
    precisions: np.ndarray
    log_mix: np.ndarray
    ok: np.ndarray

    def _chol(self) -> np.ndarray:
        safe = np.where(self.ok[:, None, None, None], self.precisions, np.eye(3))
        return np.linalg.cholesky(safe)                                             # (N, K, 3, 3)

    def log_pdf(self, x: np.ndarray) -> np.ndarray:
        """``log q_L(x)`` of translations ``x (N, 3)``, one per particle ``(N,)``."""
        chol = self._chol()
        k = self.means.shape[1]
        comp = np.stack([_gaussian_logpdf_precision(x - self.means[:, i], chol[:, i]) for i in range(k)], 1)
        mix = np.where(self.ok[:, None], self.log_mix, -np.log(k))
        return np.logaddexp.reduce(mix + comp, axis=1)

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        """One draw of ``q_L`` per particle, ``(N, 3)``: a component by its weight, then
        ``m + L^{-T} z`` (covariance ``(L L^T)^{-1}``)."""
        n, k = self.log_mix.shape
        u = rng.random(n)
        z = rng.standard_normal((n, 3))
        mix = np.where(self.ok[:, None], np.exp(self.log_mix), 1.0 / k)
        comp = np.minimum(np.sum(u[:, None] > np.cumsum(mix, axis=1)[:, :-1], axis=1), k - 1)
        rows = np.arange(n)
        chol = self._chol()[rows, comp]
        return self.means[rows, comp] + np.linalg.solve(np.swapaxes(chol, 1, 2), z[..., None])[..., 0]
