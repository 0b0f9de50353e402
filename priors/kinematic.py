"""The kinematic prior of Simo-Serra, Torras and Moreno-Noguer (MVA 2015).

A geodesic finite mixture (:class:`priors.gfmm.GeodesicMixture`) is fitted on the joint
manifold of poses and velocities,

    M = P x R^D,   a point (x, u),   u = s * log_x(x_next),

where ``P`` is the pose manifold (:class:`priors.manifold.BoneSpheres`, ``D`` reduced
coordinates), ``log_x(x_next)`` is expressed in the tangent frame at ``x``, and ``s`` is
the velocity scale (30 in the paper) that puts velocities on the scale of poses.  Each
component ``k`` is a Gaussian in the tangent space at its mean ``(mu_x, mu_u)``; its
tangent coordinates are ``l_k(x) = log_{mu_x}(x)`` for the pose and ``u - mu_u`` for the
velocity, with covariance blocks ``S_xx, S_ux, S_uu``.

**Conditional prior** (MVA 2015, Sec. 4.2).  Conditioning every component on the pose
gives, in closed form, a new mixture over the velocity:

    p(u | x) = sum_k pi_k(x) N(u; mu_u + A_k l_k(x), C_k),
    pi_k(x) ∝ alpha_k N(l_k(x); 0, S_xx),
    A_k = S_ux S_xx^-1,   C_k = S_uu - S_ux S_xx^-1 S_xu.

``A_k``, the Cholesky factor of ``C_k`` and the precision factors are computed once at
fit time, so conditioning costs O(K) and a sample O(1) after that.  The next pose is
``exp_x(u / s)``.

**Density convention.**  :meth:`GFMMPrior.log_prob` is the density of the *unscaled*
velocity ``v = u / s`` in reduced tangent coordinates (radians per frame), the
convention of :mod:`priors.base`: ``log p(v | x) = log p(u | x) + D log s``.
"""
from __future__ import annotations

import time
from typing import Callable, Sequence

import numpy as np

from priors.base import (BasePrior, check_pairs, checked_inflation, manifold_from_state, manifold_state,
                         resolve_manifold)
from priors.conditional import ConditionalGaussians
from priors.pruned import BoneBlockConditional, PoseMarginal, is_bone_block
from priors.manifold import BoneSpheres, Euclidean, ProductManifold
from priors.persist import check_record
from priors.registry import register

__all__ = ["GFMMPrior", "ConditionalMixture", "GivenPoses", "FORMAT_VERSION"]

FORMAT_VERSION = 1
_LOG_2PI = np.log(2.0 * np.pi)


def _scaled_log(m: BoneSpheres, x: np.ndarray, y: np.ndarray, scale: float) -> np.ndarray:
    """``scale * log_x(y)`` (``x (N | 1, B, 3)``, ``y (N, B, 3)``) by the compiled loop,
    cut-locus rows by :meth:`BoneSpheres.log`."""
    from priors.kernels import log_poses

    u = log_poses(np.ascontiguousarray(x, dtype=float), np.ascontiguousarray(y, dtype=float), float(scale),
                  np.ascontiguousarray(m.reference), np.ascontiguousarray(m.basis_ref), m.source.astype(np.int64))
    bad = np.flatnonzero(np.isnan(u).any(axis=1))
    if bad.size:
        xb = x if x.shape[0] == 1 else x[bad]
        u[bad] = scale * m.log(y[bad], np.broadcast_to(xb, y[bad].shape))
    return u


class ConditionalMixture:
    """``p(v | x)`` for one pose ``x``: a mixture of Gaussians over the velocity.

    Produced by :meth:`GFMMPrior.condition`.  Velocities are unscaled reduced tangent
    coordinates at ``x`` (radians per frame).

    Attributes
    ----------
    pose : ndarray, shape (B, 3)
    weights : ndarray, shape (K,)
        ``pi_k(x)``.
    means : ndarray, shape (K, D)
    covariances_cholesky : ndarray, shape (K, D, D)
        Lower Cholesky factors of the component covariances.
    """

    def __init__(self, manifold: BoneSpheres, pose, log_weights, means, chol, prec, logdet):
        self.manifold = manifold
        self.pose = pose
        self.log_weights = log_weights
        self.weights = np.exp(log_weights)
        self.means = means
        self.covariances_cholesky = chol
        self._prec = prec
        self._logdet = logdet
        self._tangent = manifold.frames(pose)         # (B, 2, 3), fixed for this pose
        self._cdf = np.cumsum(self.weights)
        self._cdf /= self._cdf[-1]
        self._kernel_args = None
        self._score_args = None

    def sample_velocities(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """Draw ``n`` velocities ``(n, D)``, i.i.d. and in random order."""
        k = np.searchsorted(self._cdf, rng.random(n), side="right")
        k = np.minimum(k, len(self._cdf) - 1)
        z = rng.standard_normal((n, self.means.shape[1]))
        order = np.argsort(k, kind="stable")
        ks = k[order]
        bounds = np.flatnonzero(np.diff(ks)) + 1
        out = np.empty_like(z)
        for lo, hi in zip(np.r_[0, bounds], np.r_[bounds, n]):
            c = ks[lo]
            idx = order[lo:hi]
            out[idx] = z[idx] @ self.covariances_cholesky[c].T + self.means[c]
        return out

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """Draw ``n`` next poses ``(n, B, 3)``.

        The same draws as ``exp_x(sample_velocities(n, rng))``, in one compiled loop
        (:func:`priors.kernels.sample_one_pose`).
        """
        from priors.kernels import sample_one_pose

        unif = rng.random(n)
        z = rng.standard_normal((n, self.means.shape[1]))
        if self._kernel_args is None:
            chol = self.covariances_cholesky
            r, c = np.nonzero(np.any(chol != 0.0, axis=0))            # row-major: CSR order
            lptr = np.searchsorted(r, np.arange(chol.shape[1] + 1)).astype(np.int64)
            self._kernel_args = (lptr, c.astype(np.int64), np.ascontiguousarray(chol[:, r, c]),
                                 self.pose, np.ascontiguousarray(self._tangent), *self.manifold.coords_entries())
        lptr, lcol, lval, *rest = self._kernel_args
        return sample_one_pose(self._cdf, unif, z, np.ascontiguousarray(self.means), lptr, lcol, lval, *rest)

    def log_prob_velocities(self, v: np.ndarray, chunk: int = 8192) -> np.ndarray:
        """Log density of velocities ``(n, D)``: ``(n,)``.

        Every component's exponent is a quadratic in ``v``,
        ``-(v' L v - 2 b' v + m' L m) / 2`` with ``L = P P'`` (``P`` the precision factor,
        ``b = L m``), so the exponents of all components come from one matrix product of
        the velocities' monomials (only those on the pattern of ``L``: a bone-block model
        has 34 of the 276) with per-component coefficients, then a log-sum-exp per row.
        The expansion loses about ``1e-16 |v' L v|`` to cancellation: below 1e-9 nats
        for velocities within a few hundred standard deviations of a component.
        """
        from priors.kernels import logsumexp_rows

        v = np.asarray(v, dtype=float)
        if self._score_args is None:
            lam = self._prec @ np.swapaxes(self._prec, -1, -2)           # (K, D, D)
            i, j = np.nonzero(np.triu(np.any(lam != 0.0, axis=0)))
            quad = -0.5 * lam[:, i, j] * np.where(i == j, 1.0, 2.0)       # (K, F)
            self._score_args = (lam, i, j, quad)
        lam, i, j, quad = self._score_args
        b = np.einsum("kij,kj->ki", lam, self.means)                      # (K, D)
        const = (self.log_weights + self._logdet - 0.5 * v.shape[1] * _LOG_2PI
                 - 0.5 * np.einsum("ki,ki->k", self.means, b))
        coef = np.ascontiguousarray(np.concatenate([quad, b], axis=1).T)  # (F + D, K)
        out = np.empty(v.shape[0])
        for lo in range(0, v.shape[0], chunk):
            vc = v[lo:lo + chunk]
            feats = np.concatenate([vc[:, i] * vc[:, j], vc], axis=1)
            out[lo:lo + chunk] = logsumexp_rows(feats @ coef + const)
        return out

    def log_prob(self, next_poses: np.ndarray) -> np.ndarray:
        """Log density of ``v = log_x(next)`` for next poses ``(n, B, 3)``: ``(n,)``."""
        nxt = np.ascontiguousarray(self.manifold.check_points(next_poses, "next_poses"))
        m = self.manifold
        return self.log_prob_velocities(_scaled_log(m, self.pose[None], nxt, 1.0))


class GivenPoses:
    """``log p(v | x)`` of a :class:`GFMMPrior` for fixed poses ``x (N, B, 3)`` and any
    next poses: :meth:`GFMMPrior.given`.

    What depends on the poses alone is computed once: for a per-bone block model the
    components in play, their pose log-weights and log-map coordinates
    (:meth:`priors.pruned.BoneBlockConditional.pose_terms`, one per ``prune``); else the
    pose seen from every component, its responsibilities and conditional means, and the
    tangent frames at the poses.  :meth:`log_prob_widths` then gives
    :meth:`GFMMPrior.log_prob_widths` of the same poses to the digit (the same arithmetic
    in the same order) at the cost of the velocity part alone, for a sampler that moves
    the next poses of fixed current ones (the particle filter's moves).

    Parameters
    ----------
    prior : GFMMPrior
        Fitted.
    poses : ndarray, shape (N, B, 3)
    """

    def __init__(self, prior: "GFMMPrior", poses: np.ndarray) -> None:
        prior._check_fitted()
        self.prior = prior
        self.poses = prior.manifold_.check_points(poses)
        self._terms: dict[bool, tuple] = {}
        self._dense = None

    def _pose_terms(self, prune: bool) -> tuple:
        if prune not in self._terms:
            self._terms[prune] = self.prior._fast.pose_terms(self.poses, prune=prune)
        return self._terms[prune]

    def _dense_terms(self) -> tuple:
        """``(means, resp, axes)``: the conditional means ``(K, N, Du)`` and log
        responsibilities ``(N, K)`` of the poses, and each bone's base point and tangent
        frame at the poses, ``(N, B, 3, 3)`` (:meth:`priors.manifold.BoneSpheres.log`)."""
        if self._dense is None:
            p, x = self.prior, self.poses
            m = p.manifold_
            l = p._pose_coords(x)
            axes = np.concatenate([x[..., None, :], m.frames(x)], axis=-2)
            self._dense = (p._cond.means(l), p._cond.log_resp(l), axes)
        return self._dense

    def _log(self, next_poses: np.ndarray) -> np.ndarray:
        """``log_x(next)`` in reduced coordinates, as :meth:`priors.manifold.BoneSpheres.log`
        computes it, with the frames at the poses kept."""
        from priors.manifold import _sinc

        axes = self._dense_terms()[2]
        q = np.matmul(axes, next_poses[..., None])[..., 0]
        c, t = q[..., 0], q[..., 1:]
        s = np.sqrt(t[..., 0] ** 2 + t[..., 1] ** 2)
        if np.any((s < 1e-12) & (c < 0)):               # an antipode: the manifold's own form
            return self.prior.manifold_.log(next_poses, self.poses)
        full = t / _sinc(np.arctan2(s, c))[..., None]
        return self.prior.manifold_.to_reduced(full)

    def log_prob(self, next_poses: np.ndarray, prune: bool = False) -> np.ndarray:
        """:meth:`GFMMPrior.log_prob` of the poses and ``next_poses (N, B, 3)``: ``(N,)``."""
        return self.log_prob_widths(next_poses, (self.prior.inflation,), prune)[0]

    def log_prob_widths(self, next_poses: np.ndarray, inflations, prune: bool = False) -> np.ndarray:
        """:meth:`GFMMPrior.log_prob_widths` of the poses and ``next_poses (N, B, 3)``:
        ``(len(inflations), N)``."""
        from priors.kernels import logsumexp_rows

        p = self.prior
        next_poses = p.manifold_.check_points(next_poses, "next_poses")
        if next_poses.shape != self.poses.shape:
            raise ValueError(f"poses and next_poses differ in shape: {self.poses.shape} vs {next_poses.shape}")
        inflations = [checked_inflation(f) for f in inflations]
        s = p.velocity_scale
        if p._fast is not None:
            u = _scaled_log(p.manifold_, self.poses, next_poses, s)
            terms = self._pose_terms(bool(prune))
            lp = np.stack([p._fast.log_prob_given(u, terms, f) for f in inflations])
        else:
            cond = p._cond
            means, resp, _ = self._dense_terms()
            u = s * self._log(next_poses)                                     # (N, D)
            # ConditionalGaussians.log_prob_widths with the pose part kept
            r = u[None] - means
            w = r @ cond.prec_c
            maha = np.sum(w * w, axis=-1).T                                 # (N, K)
            lp = np.empty((len(inflations), u.shape[0]))
            for i, f in enumerate(inflations):
                logdet = cond.logdet_c - 0.5 * cond.du * (np.log(f) + _LOG_2PI)
                lp[i] = logsumexp_rows((-0.5 / f) * maha + logdet + resp)
        return lp + p.manifold_.dim * np.log(s)


@register("gfmm")
class GFMMPrior(BasePrior):
    """Kinematic prior: a geodesic mixture on pose x velocity, conditioned on the pose.

    Parameters
    ----------
    manifold : BoneSpheres or callable or None
        The pose manifold, or a function building it from the training poses (the tracker
        passes ``tracker.body.fitted_pose_manifold``); ``None``: every bone free on S^2
        with frame references at the mean directions.
    velocity_scale : float
        ``s``: velocities are multiplied by it before fitting (30 in the paper).
    max_components : int or None
        Components at the start of the MML search (``None``: the mixture's default,
        ``min(50, N // (5 N_p))``).  Default 40: the message length still falls at the
        start of the search on the shared corpus, so a larger start helps.
    covariance : {"block", "full", "diag"}
        Covariance structure of the joint Gaussians.
    groups : {"bone"} or sequence of sequences of int
        For ``"block"``: which bones share a block.  ``"bone"``: one block per bone with
        its pose and velocity coordinates; a list of bone-index lists (e.g. limbs) joins
        bones into larger blocks.
    shrinkage : {None, "oas", "ledoit_wolf"}
        Shrinkage of every component's covariance towards a scaled identity, with the
        component's effective count.  Default ``"ledoit_wolf"``, chosen on two subjects
        outside the benchmark's folds (train on all others, test on the one, 30 Hz):
        held-out log-likelihood per frame on cmu_135 / hdm05_bk was 51.45 / 53.53 with
        none, 53.55 / 52.15 with OAS and 52.04 / 53.74 with Ledoit-Wolf (the only
        choice ahead of scikit-learn's per-bone mixtures, 51.44 / 52.24, on both).
    reg_covar : float
        Covariance floor added to the diagonal, in the mixture's coordinates (radians
        for poses, ``s`` x radians per frame for velocities).  The default, 1e-2, is
        what held-out subjects need: on the shared corpus (train on all subjects but
        cmu_131, test on it, 30 Hz) the held-out log-likelihood per frame was 45.0 at
        1e-6, 46.3 at 1e-3, 47.5 at 1e-2 and 46.4 at 1e-1; the floor keeps components
        from fitting one subject's style.
    subsample : float in (0, 1]
        Fraction of the training pairs used, drawn at random with ``random_state``
        (the paper fits on 15%).
    fps : float or None
        Frame rate of the training data; stored with the model.
    random_state : int, Generator or None
        Seeds the subsample and the mixture's fit; default 0, so a fit is reproducible
        as every other part is (``None`` draws fresh entropy).
    verbose : int
    inflation : float
        Variance multiplier of the conditional velocity distribution: every ``C_k``
        becomes ``inflation * C_k`` in :meth:`sample`, :meth:`log_prob` and
        :meth:`condition` (weights and means unchanged).  1 is the fitted model, the
        best density of held-out motion.  A bootstrap particle filter, whose particles
        are off the true pose and whose likelihood keeps few of them, tracks better
        with a wider proposal (see :mod:`tracker.app.tracking`).  Can be changed after
        fitting; it is saved with the model.
    mixture_params : dict, optional
        Further keyword arguments for :class:`~priors.gfmm.GeodesicMixture`.  By default
        each M-step takes one Karcher step from the previous mean
        (``mean_max_iter=1``): a generalised EM that reaches the same held-out likelihood
        as iterating the mean to convergence, at less than half the fit time (measured
        on 3,000 real pairs: 43.5 vs 43.4 nats per frame, 12 s vs 29 s).  A seed can
        reach another optimum of the MML search than with more steps (cmu_131 held out,
        seed 14: 47.01 nats per frame with one step, 47.79 with three or thirty), but over
        twenty seeds the mean is within 0.1 of a fit that iterates each mean to
        convergence (docs/results/speed.md).

    Attributes
    ----------
    mixture_ : GeodesicMixture
        The joint model.
    manifold_ : BoneSpheres
    n_components_ : int
    n_train_ : int
        Pairs used in the fit (after subsampling).
    fit_seconds_ : float
    """

    def __init__(
        self,
        manifold: BoneSpheres | Callable | None = None,
        velocity_scale: float = 30.0,
        max_components: int | None = 40,
        covariance: str = "block",
        groups: str | Sequence[Sequence[int]] = "bone",
        shrinkage: str | None = "ledoit_wolf",
        reg_covar: float = 1e-2,
        subsample: float = 1.0,
        fps: float | None = None,
        random_state=0,
        verbose: int = 0,
        inflation: float = 1.0,
        mixture_params: dict | None = None,
    ) -> None:
        self.manifold = manifold
        self.velocity_scale = velocity_scale
        self.max_components = max_components
        self.covariance = covariance
        self.groups = groups
        self.shrinkage = shrinkage
        self.reg_covar = reg_covar
        self.subsample = subsample
        self.fps = fps
        self.random_state = random_state
        self.verbose = verbose
        self.inflation = inflation
        self.mixture_params = mixture_params

    # -- fitting ------------------------------------------------------------------
    def _coordinate_groups(self, m: BoneSpheres) -> list[np.ndarray] | None:
        if self.covariance != "block":
            return None
        bones = m.coordinate_bones
        if isinstance(self.groups, str):
            if self.groups != "bone":
                raise ValueError(f"groups must be 'bone' or a list of bone lists, got {self.groups!r}")
            sets = [[b] for b in np.unique(bones)]
        else:
            sets = [list(g) for g in self.groups]
            flat = sorted(b for g in sets for b in g)
            if flat != sorted(set(flat)):
                raise ValueError("groups: a bone appears in more than one group")
            missing = sorted(set(np.unique(bones)) - set(flat))
            if missing:
                raise ValueError(f"groups: bones {missing} with coordinates are in no group")
        out = []
        for g in sets:
            idx = np.flatnonzero(np.isin(bones, g))
            if idx.size:
                out.append(np.concatenate([idx, idx + m.dim]))
        return out

    def fit(self, poses: np.ndarray, next_poses: np.ndarray) -> "GFMMPrior":
        """Fit the joint mixture on consecutive pose pairs.

        Parameters
        ----------
        poses, next_poses : ndarray, shape (M, B, 3)
            Unit bone directions at ``t`` and ``t + 1``.
        """
        from priors.gfmm import GeodesicMixture

        if not (0.0 < float(self.subsample) <= 1.0):
            raise ValueError(f"subsample must be in (0, 1], got {self.subsample}")
        if not (np.isfinite(self.velocity_scale) and self.velocity_scale > 0):
            raise ValueError(f"velocity_scale must be positive, got {self.velocity_scale}")
        poses, next_poses = check_pairs(None, poses, next_poses)
        rng = np.random.default_rng(self.random_state)
        if self.subsample < 1.0:
            n = max(1, int(round(self.subsample * poses.shape[0])))
            keep = np.sort(rng.choice(poses.shape[0], n, replace=False))
            poses, next_poses = poses[keep], next_poses[keep]
        m = resolve_manifold(self.manifold, poses)
        check_pairs(m, poses, next_poses)
        m.check_frames(poses)
        t0 = time.perf_counter()
        u = self.velocity_scale * m.log(next_poses, poses)
        joint = ProductManifold([m, Euclidean(m.dim)])
        X = joint.join([poses, u])
        mix = GeodesicMixture(
            joint,
            max_components=self.max_components,
            covariance=self.covariance,
            groups=self._coordinate_groups(m),
            shrinkage=self.shrinkage,
            reg_covar=self.reg_covar,
            random_state=rng,
            verbose=self.verbose,
            **{"mean_max_iter": 1, **(self.mixture_params or {})},
        )
        mix.fit(X)
        self.fit_seconds_ = time.perf_counter() - t0
        self.manifold_ = m
        self.mixture_ = mix
        self.n_train_ = poses.shape[0]
        self._set_components(mix.weights_, mix.means_, mix.covariances_)
        return self

    def _set_components(self, weights, means, covariances) -> None:
        m = self.manifold_
        joint = ProductManifold([m, Euclidean(m.dim)])
        mu_x, mu_u = joint.split(np.asarray(means, float))
        self.weights_ = np.asarray(weights, float)
        self.means_ = np.asarray(means, float)
        self.covariances_ = np.asarray(covariances, float)
        self.n_components_ = len(self.weights_)
        self._mu_x = mu_x
        self._frames = m.frames(mu_x)                               # (K, B, 2, 3)
        self._cond = ConditionalGaussians(self.weights_, mu_u, self.covariances_, m.dim)
        self._fast = None
        if is_bone_block(self.covariances_, np.r_[m.coordinate_bones, m.coordinate_bones]) and \
                np.max(np.bincount(m.coordinate_bones)) <= 2:
            marg = PoseMarginal(m, self._cond.log_weights, mu_x, self._frames, self._cond.prec_x,
                                self._cond.logdet_x)
            self._fast = BoneBlockConditional(marg, self._cond)
            self._exp_args = (np.ascontiguousarray(m.reference), np.ascontiguousarray(m.basis_ref),
                              *m.coords_entries())

    def _check_fitted(self) -> None:
        if not hasattr(self, "_cond"):
            raise ValueError("GFMMPrior is not fitted; call fit or load first")

    def _inflation(self) -> float:
        return checked_inflation(self.inflation)

    # -- conditioning -------------------------------------------------------------
    def _pose_coords(self, poses: np.ndarray) -> np.ndarray:
        """``l_k(x)`` for poses ``(N, B, 3)``: ``(K, N, D)``."""
        return self.manifold_.log(poses[None], self._mu_x[:, None])

    def condition(self, pose: np.ndarray) -> ConditionalMixture:
        """The conditional mixture ``p(v | x)`` for one pose ``(B, 3)``."""
        self._check_fitted()
        pose = self.manifold_.check_points(np.asarray(pose, float)[None], "pose")[0]
        l = self._pose_coords(pose[None])[:, 0]                       # (K, D)
        return ConditionalMixture(self.manifold_, pose,
                                  *self._cond.for_point(l, self.velocity_scale, self._inflation()))

    def sample(self, poses: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """One next pose per current pose, each drawn from ``p(. | x_n)``.

        Parameters
        ----------
        poses : ndarray, shape (N, B, 3)
        rng : numpy.random.Generator

        Returns
        -------
        ndarray, shape (N, B, 3)
        """
        poses, u = self._draw(poses, rng)
        if self._fast is not None:
            from priors.kernels import exp_poses

            return exp_poses(poses, u, float(self.velocity_scale), *self._exp_args)
        return self.manifold_.exp(u / self.velocity_scale, poses)

    def sample_steps(self, poses: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """One velocity per current pose, ``v ~ p(v | x_n)`` in reduced tangent
        coordinates (radians per frame), ``(N, D)``: :meth:`sample` without the exp map,
        and with the same draws (``sample`` is ``exp_x(sample_steps)`` for the same ``rng``
        state)."""
        return self._draw(poses, rng)[1] / self.velocity_scale

    def _draw(self, poses: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """The checked poses and one scaled velocity draw per pose, ``(N, D)``: the draw
        that :meth:`sample` and :meth:`sample_steps` share."""
        self._check_fitted()
        poses = self.manifold_.check_points(poses)
        infl = self._inflation()
        if self._fast is not None:
            poses = np.ascontiguousarray(poses)
            return poses, self._fast.sample(poses, rng, infl)
        return poses, self._cond.sample(self._pose_coords(poses), rng, infl)

    def log_prob(self, poses: np.ndarray, next_poses: np.ndarray, prune: bool = False) -> np.ndarray:
        """``log p(v | x)`` of ``v = log_x(next)`` (radians per frame), ``(N,)``.

        Includes the Jacobian ``D log s`` of the velocity scaling, so values compare
        directly with the diffusion priors'.

        ``prune=True`` (per-bone block models) leaves out the components whose pose
        weight :class:`priors.pruned.PoseMarginal` certifies below 1e-9 of the total,
        several times faster.  That is the full density to 1e-9 except at velocities
        that every kept component finds far less likely than a left-out one does
        (log-densities some 50 nats or more below the mode), where it is lower.  The
        default evaluates every component.
        """
        return self.log_prob_widths(poses, next_poses, (self.inflation,), prune)[0]

    def log_prob_widths(self, poses: np.ndarray, next_poses: np.ndarray, inflations,
                        prune: bool = False) -> np.ndarray:
        """:meth:`log_prob` at each of ``inflations`` instead of the prior's own,
        ``(len(inflations), N)``: the velocities and the poses seen from every component
        are computed once for all of them."""
        self._check_fitted()
        poses, next_poses = check_pairs(self.manifold_, poses, next_poses)
        inflations = [checked_inflation(f) for f in inflations]
        s = self.velocity_scale
        if self._fast is not None:
            u = _scaled_log(self.manifold_, poses, next_poses, s)
            lp = np.stack([self._fast.log_prob(u, poses, f, prune=prune) for f in inflations])
        else:
            u = s * self.manifold_.log(next_poses, poses)                 # (N, D)
            lp = self._cond.log_prob_widths(u, self._pose_coords(poses), inflations)
        return lp + self.manifold_.dim * np.log(s)

    def given(self, poses: np.ndarray) -> GivenPoses:
        """The density of next poses given fixed ``poses (N, B, 3)``, with what depends
        on the poses alone computed once: ``given(x).log_prob_widths(y, fs)`` is
        :meth:`log_prob_widths` ``(x, y, fs)`` to the digit (:class:`GivenPoses`)."""
        return GivenPoses(self, poses)

    def score(self, poses: np.ndarray, next_poses: np.ndarray) -> float:
        """Mean log-likelihood per frame."""
        return float(np.mean(self.log_prob(poses, next_poses)))

    # -- persistence --------------------------------------------------------------
    def _metadata(self) -> dict:
        """The metadata of :meth:`to_record` (also each group's in
        :class:`priors.factored.FactoredGFMM`)."""
        return {
            "kind": self.record_kind,
            "format_version": FORMAT_VERSION,
            "bones": list(self.manifold_.names),
            "fps": self.fps,
            "velocity_scale": float(self.velocity_scale),
            "covariance": self.covariance,
            "groups": self.groups if isinstance(self.groups, str) else [list(map(int, g)) for g in self.groups],
            "n_components": int(self.n_components_),
            "inflation": float(self._inflation()),
            "n_train": int(getattr(self, "n_train_", 0)),
        }

    def to_record(self) -> tuple[dict, dict[str, np.ndarray]]:
        """The fitted mixture and manifold, as ``(metadata, arrays)``
        (:meth:`priors.base.BasePrior.to_record`)."""
        self._check_fitted()
        return self._metadata(), {
            "weights": self.weights_, "means": self.means_, "covariances": self.covariances_,
            **manifold_state(self.manifold_),
        }

    @classmethod
    def from_record(cls, metadata: dict, arrays: dict[str, np.ndarray],
                    bones: Sequence[str] | None = None) -> "GFMMPrior":
        """The prior of a :meth:`to_record` record.

        Raises ``ValueError`` for a record of another format version, another kind of
        prior, or (when ``bones`` is given) another skeleton, and for a corrupt one.
        """
        check_record(metadata, cls.record_kind, FORMAT_VERSION, bones)
        try:
            prior = cls(velocity_scale=metadata["velocity_scale"], covariance=metadata["covariance"],
                        groups=metadata.get("groups", "bone"), fps=metadata.get("fps"),
                        inflation=metadata.get("inflation", 1.0))
            prior.manifold_ = manifold_from_state(arrays, metadata["bones"])
        except KeyError as exc:
            raise ValueError(f"corrupt GFMM model (missing {exc})") from exc
        prior.n_train_ = metadata.get("n_train", 0)
        try:
            prior._set_components(arrays["weights"], arrays["means"], arrays["covariances"])
        except (KeyError, IndexError, ValueError, np.linalg.LinAlgError) as exc:
            raise ValueError(f"corrupt GFMM model ({exc})") from exc
        return prior
