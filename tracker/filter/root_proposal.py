"""A root proposal built from the detections, with its density in the weights.

The root (hip centre and body-frame orientation) carries the whole body: a root a few
centimetres off moves every keypoint, and a constant-velocity model alone drifts away
from the person within a few seconds.  The detections say where the torso is, so the
root is proposed from them as well as from the model:

    q(r_t | r_{t-1}, z_t) = alpha q_z(r_t | r_{t-1}, z_t) + (1 - alpha) p(r_t | r_{t-1}),

where ``p`` is the root model (:class:`tracker.filter.root.ConstantVelocityRoot`) and ``q_z`` a
Gaussian around the root that fits the particle's own skeleton to the frame's
triangulated torso: the joints :data:`FIT_JOINTS` (hips, neck, head, shoulders) are
triangulated from the detections (:func:`observations.triangulation.triangulate`, RANSAC
over camera pairs, so a wrong detection in one view does not move them), and the
rotation and translation that carry the particle's body-frame joints onto them in the
least-squares sense (Kabsch's SVD solution, one per particle) is its observed root.
Fitting six joints of the particle's own pose, not the three that define the body frame,
gives an orientation several times steadier than the body frame of the triangulated
hips and neck, whose hip line is short and noisy.  Both densities are over the same two
variables, the next translation and the next per-frame rotation vector ``omega`` (the
next rotation is ``Exp(omega) R_{t-1}``), so the importance weight of a particle is
multiplied by

    p(r_t | r_{t-1}) / q(r_t | r_{t-1}, x_t, z_t)

(:meth:`DetectionRootProposal.propose` returns its log), and the filter stays a proper
importance sampler of the model's posterior: the data decide where root hypotheses are
tried, the model and the likelihood how much each one counts.  The model's share
``1 - alpha`` keeps the ratio bounded by ``1 / (1 - alpha)`` even where ``q_z`` is far off.
The bone directions ``x_t`` are drawn first (by the prior), so conditioning ``q_z`` on
them is allowed.

Where fewer than three of the joints (or no hip) can be triangulated in a frame, ``q``
is the model alone and the correction is zero.

**Choices.**  ``q_z`` is isotropic: ``sigma_translation`` metres per world axis around the
fitted hip centre and ``sigma_rotation`` radians per axis of the rotation vector around
the fitted orientation (defaults 2 cm and 0.1 rad, about the error of the fit with 5 px
detections at 6 m; wider is safe, only less efficient).  With one camera there is no
triangulation; :meth:`observe` then returns ``None`` and the model alone proposes the
root.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from tracker.body import JOINT_INDEX, N_JOINTS, compose
from tracker.filter.root import ConstantVelocityRoot, RootState, gaussian_logpdf, rotvec_between

__all__ = ["DetectionRootProposal", "FIT_JOINTS", "kabsch"]

#: The joints a particle's skeleton is fitted to: hips, neck, head and shoulders (the
#: joints that hang from the root by at most one bone besides the spine).
FIT_JOINTS = np.array([JOINT_INDEX[j] for j in ("lhip", "rhip", "neck", "head", "lshoulder", "rshoulder")])


def kabsch(local: np.ndarray, target: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotations ``(N, 3, 3)`` and translations ``(N, 3)`` minimising
    ``sum_j w_j |R local_nj + t - target_j|^2`` for every ``n`` (Kabsch 1976).

    ``local (N, J, 3)``, ``target (J, 3)``, ``weights (J,)`` non-negative, not all zero.
    The rotation is proper (determinant +1).
    """
    w = np.asarray(weights, float) / np.sum(weights)
    cl = np.einsum("j,njd->nd", w, local)
    ct = w @ target
    h = np.einsum("j,nja,jb->nab", w, local - cl[:, None], target - ct)      # (N, 3, 3)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(np.einsum("nab,nbc->nac", u, vt)))
    fix = np.ones(h.shape[:-1])
    fix[:, -1] = np.where(d == 0, 1.0, d)
    rot = np.einsum("nba,nb,ncb->nac", vt, fix, u)                         # V diag U^T
    return rot, ct - np.einsum("nab,nb->na", rot, cl)


class DetectionRootProposal:
    """Mixture of the root model and a Gaussian around the triangulated torso.

    Parameters
    ----------
    rig : CameraRig
        The cameras of the detections.
    root_model : ConstantVelocityRoot
        Fitted root dynamics; its density enters the weights.
    weight : float
        ``alpha``, the share of particles drawn around the observed root, in [0, 1).
    sigma_translation : float
        Metres per world axis of ``q_z`` around the observed hip centre.
    sigma_rotation : float
        Radians per axis of ``q_z`` around the observed orientation.
    threshold_px : float or array of 15
        Reprojection threshold of the triangulation's inliers (pixels).
    """

    def __init__(
        self,
        rig,
        root_model: ConstantVelocityRoot,
        weight: float = 0.5,
        sigma_translation: float = 0.02,
        sigma_rotation: float = 0.1,
        threshold_px=15.0,
    ) -> None:
        if not 0.0 <= float(weight) < 1.0:
            raise ValueError(f"root proposal weight must be in [0, 1), got {weight}")
        for name, v in (("sigma_translation", sigma_translation), ("sigma_rotation", sigma_rotation)):
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"root proposal {name} must be positive, got {v}")
        root_model._check()
        self.rig = rig
        self.root_model = root_model
        self.weight = float(weight)
        self.sigma_translation = float(sigma_translation)
        self.sigma_rotation = float(sigma_rotation)
        thr = np.broadcast_to(np.asarray(threshold_px, float), (N_JOINTS,))
        self._threshold = thr[FIT_JOINTS]

    def observe(self, uv, visible, confidence=None) -> tuple[np.ndarray, np.ndarray] | None:
        """The fitted joints of one frame: ``(points (J, 3), weights (J,))`` over
        :data:`FIT_JOINTS` (weight 0 where a joint is not triangulated), or ``None`` where
        fewer than three of them, or neither hip, are triangulated."""
        if len(self.rig) < 2:
            return None
        from observations.triangulation import triangulate

        conf = None if confidence is None else np.asarray(confidence, float)[:, FIT_JOINTS]
        tri = triangulate(self.rig, np.asarray(uv, float)[:, FIT_JOINTS],
                          np.asarray(visible, bool)[:, FIT_JOINTS], conf, threshold_px=self._threshold)
        ok = tri.valid
        if ok.sum() < 3 or not ok[:2].any():
            return None
        return np.where(ok[:, None], tri.points, 0.0), ok.astype(float)

    def observed_roots(self, uv, visible, confidence, directions: np.ndarray, lengths: np.ndarray):
        """Every particle's observed root, ``(rotation (N, 3, 3), translation (N, 3), ok
        (N,))``: its skeleton (``directions`` at ``lengths``) fitted by Kabsch to the
        frame's triangulated :data:`FIT_JOINTS`; ``None`` where they are not seen."""
        seen = self.observe(uv, visible, confidence)
        if seen is None:
            return None
        target, w = seen
        local = compose(np.eye(3), np.zeros(3), directions, lengths)[:, FIT_JOINTS]
        r_obs, t_obs = kabsch(local, target, w)
        return r_obs, t_obs, np.ones(len(directions), bool)

    def translation_noise(self, rng: np.random.Generator, t_obs: np.ndarray) -> np.ndarray:
        """Draws of ``q_z``'s translation noise around ``t_obs (K, 3)``: isotropic."""
        return self.sigma_translation * rng.standard_normal(t_obs.shape)

    def translation_logpdf(self, x: np.ndarray, t_obs: np.ndarray) -> np.ndarray:
        """``q_z``'s log-density of the translation offsets ``x (N, 3)`` from ``t_obs``."""
        return gaussian_logpdf(x, self.sigma_translation)

    def propose(self, state: RootState, rng: np.random.Generator, uv, visible, confidence,
                directions: np.ndarray, lengths: np.ndarray) -> tuple[RootState, np.ndarray, bool]:
        """Draw every particle's next root and the log of ``p / q`` for its weight.

        ``directions (N, 14, 3)`` are the particles' bone directions of this frame (already
        drawn), ``lengths (14,)`` the skeleton.  Returns the new roots, the log weight
        corrections ``(N,)`` and whether the root was observed in this frame (with no
        observation: the model's draw and zeros).  A particle without an observed root
        (``observed_roots``' ``ok`` false) is drawn from the model with a zero correction.
        Subclasses change how roots are observed and the shape of ``q_z``'s translation
        (:meth:`observed_roots`, :meth:`translation_noise`, :meth:`translation_logpdf`).
        """
        n = state.translation.shape[0]
        model = self.root_model.sample(state, rng)
        seen = self.observed_roots(uv, visible, confidence, directions, lengths) if self.weight > 0 else None
        if seen is None or not seen[2].any():
            return model, np.zeros(n), False
        r_obs, t_obs, ok = seen
        r_obs = np.where(ok[:, None, None], r_obs, state.rotation)      # placeholders where no fit
        t_obs = np.where(ok[:, None], t_obs, state.translation)
        w_obs = rotvec_between(state.rotation, r_obs)                  # (N, 3)
        sw = self.sigma_rotation
        near = ok & (rng.random(n) < self.weight)
        trans = model.translation.copy()
        omega = model.omega.copy()
        k = int(near.sum())
        trans[near] = t_obs[near] + self.translation_noise(rng, t_obs[near])
        omega[near] = w_obs[near] + sw * rng.standard_normal((k, 3))
        rot = model.rotation.copy()
        rot[near] = Rotation.from_rotvec(omega[near]).as_matrix() @ state.rotation[near]
        new = RootState(rot, trans, omega, trans - state.translation, state.without_previous())
        log_p = self.root_model.log_transition(state, new)
        log_qz = self.translation_logpdf(trans - t_obs, t_obs) + gaussian_logpdf(omega - w_obs, sw)
        log_q = np.logaddexp(np.log(self.weight) + log_qz, np.log1p(-self.weight) + log_p)
        return new, np.where(ok, log_p - log_q, 0.0), True
