"""Gaussian diffusion baselines on the pose manifold.

The classic motion model of a particle filter is a random walk: ``x_{t+1} = exp_{x_t}(v)``
with ``v ~ N(0, Sigma)`` in the tangent frame at ``x_t``.  Two variants, as in Simo-Serra
et al. (MVA 2015, Sec. 5):

* :class:`GaussianDiffusion` — one sigma for every coordinate (``Sigma = sigma^2 I``);
* :class:`LocalDiffusion` — one sigma per bone (both coordinates of a bone share it).

Both are fitted by maximum likelihood on the training velocities ``v = log_x(x_next)``:
the zero-mean Gaussian MLE ``sigma^2 = mean(v_j^2)`` over the coordinates ``j`` a sigma
covers.  ``log_prob`` is the density of ``v`` in the reduced tangent coordinates
(radians per frame), the convention of :mod:`priors.base`.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from priors.base import (BasePrior, ProductOfFactors, check_pairs, checked_inflation, manifold_from_state,
                         manifold_state, resolve_manifold)
from priors.manifold import BoneSpheres
from priors.persist import check_record
from priors.registry import register

__all__ = ["GaussianDiffusion", "LocalDiffusion"]

_LOG_2PI = np.log(2.0 * np.pi)
FORMAT_VERSION = 1


class _Diffusion(ProductOfFactors, BasePrior):
    """Zero-mean Gaussian velocity with one sigma per group of coordinates."""

    per_bone = False
    kind = "diffusion"

    def __init__(self, manifold: BoneSpheres | None = None, min_sigma: float = 1e-6,
                 inflation: float = 1.0) -> None:
        self.manifold = manifold
        self.min_sigma = min_sigma
        self.inflation = inflation

    def _sigma(self) -> np.ndarray:
        """The sigmas in use: the fitted ones times ``sqrt(inflation)``."""
        return self.sigma_ * np.sqrt(checked_inflation(self.inflation))

    def _groups(self, m: BoneSpheres) -> np.ndarray:
        if self.per_bone:
            _, inv = np.unique(m.coordinate_bones, return_inverse=True)
            return inv
        return np.zeros(m.dim, dtype=int)

    def fit(self, poses: np.ndarray, next_poses: np.ndarray) -> "_Diffusion":
        """Maximum-likelihood sigma(s) from consecutive pose pairs ``(M, B, 3)``."""
        poses, next_poses = check_pairs(None, poses, next_poses)
        m = resolve_manifold(self.manifold, poses)
        check_pairs(m, poses, next_poses)
        v = m.log(next_poses, poses)                       # (M, D) rad/frame
        g = self._groups(m)
        ms = np.bincount(g, weights=np.mean(v * v, axis=0)) / np.bincount(g)
        self.manifold_ = m
        self.group_sigma_ = np.maximum(np.sqrt(ms), self.min_sigma)
        self.sigma_ = self.group_sigma_[g]                 # (D,) per coordinate
        self.n_samples_ = poses.shape[0]
        return self

    def _check_fitted(self) -> None:
        if not hasattr(self, "sigma_"):
            raise ValueError(f"{type(self).__name__} is not fitted; call fit first")

    def sample(self, poses: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Next poses ``exp_x(v)``, ``v ~ N(0, diag(sigma^2))``: ``(N, B, 3) -> (N, B, 3)``."""
        self._check_fitted()
        poses = self.manifold_.check_points(poses)
        v = rng.standard_normal(poses.shape[:-2] + (self.manifold_.dim,)) * self._sigma()
        return self.manifold_.exp(v, poses)

    def log_prob(self, poses: np.ndarray, next_poses: np.ndarray) -> np.ndarray:
        """Log density of ``v = log_x(next)`` in reduced tangent coordinates, ``(N,)``."""
        return self.log_prob_parts(poses, next_poses)[:, 0]

    def log_prob_parts(self, poses: np.ndarray, next_poses: np.ndarray, bones=None) -> np.ndarray:
        """The coordinates of ``bones`` only (all for ``None``): ``(N, 1)`` (local form,
        :mod:`priors.base`)."""
        self._check_fitted()
        poses, next_poses = check_pairs(self.manifold_, poses, next_poses)
        m = self.manifold_
        cols = m.coordinates_of(bones)
        v = m.log(next_poses, poses) if bones is None else m.log_of(next_poses, poses, bones)
        sigma = self._sigma()[cols]
        z = v / sigma
        out = -0.5 * np.sum(z * z, axis=-1) - np.sum(np.log(sigma)) - 0.5 * cols.size * _LOG_2PI
        return out[:, None]

    def factor_bones(self, bones) -> np.ndarray:
        """The bones the factors of ``bones`` read (their coordinates' bones, with ties)."""
        self._check_fitted()
        return self.manifold_.bones_of(bones)

    def score(self, poses: np.ndarray, next_poses: np.ndarray) -> float:
        """Mean log-likelihood per frame."""
        return float(np.mean(self.log_prob(poses, next_poses)))

    def to_record(self) -> tuple[dict, dict[str, np.ndarray]]:
        """The fitted sigmas and manifold, as ``(metadata, arrays)``
        (:meth:`priors.base.BasePrior.to_record`)."""
        self._check_fitted()
        meta = {"kind": self.record_kind, "format_version": FORMAT_VERSION,
                "bones": list(self.manifold_.names), "n_train": int(self.n_samples_),
                "inflation": checked_inflation(self.inflation)}
        return meta, {"sigma": self.sigma_, **manifold_state(self.manifold_)}

    @classmethod
    def from_record(cls, metadata: dict, arrays: dict[str, np.ndarray],
                    bones: Sequence[str] | None = None) -> "_Diffusion":
        """The prior of a :meth:`to_record` record; refuses another kind, version or
        skeleton (:meth:`priors.base.BasePrior.from_record`)."""
        check_record(metadata, cls.record_kind, FORMAT_VERSION, bones)
        prior = cls(inflation=metadata.get("inflation", 1.0))
        try:
            prior.manifold_ = manifold_from_state(arrays, metadata["bones"])
            sigma = np.asarray(arrays["sigma"], float)
        except KeyError as exc:
            raise ValueError(f"corrupt {cls.record_kind} model (missing {exc})") from exc
        if sigma.shape != (prior.manifold_.dim,) or not np.all(sigma > 0):
            raise ValueError(f"corrupt {cls.record_kind} model (bad sigma)")
        prior.sigma_ = sigma
        g = prior._groups(prior.manifold_)
        prior.group_sigma_ = np.bincount(g, weights=sigma) / np.bincount(g)
        prior.n_samples_ = metadata.get("n_train", 0)
        return prior


@register("diffusion")
class GaussianDiffusion(_Diffusion):
    """Random walk with one sigma for all bones (radians per frame).

    Parameters
    ----------
    manifold : BoneSpheres or callable or None
        The pose manifold, or a function building it from the training poses
        (e.g. ``tracker.body.fitted_pose_manifold``); ``None``: every bone on S^2.
    min_sigma : float
        Lower bound on the fitted sigma.
    inflation : float
        Variance multiplier used by ``sample`` and ``log_prob`` (sigma times
        ``sqrt(inflation)``); 1 is the maximum-likelihood fit.  See
        :func:`priors.base.checked_inflation`.

    Attributes
    ----------
    sigma_ : ndarray, shape (D,)
        Fitted standard deviation of every velocity coordinate (all equal).
    group_sigma_ : ndarray, shape (1,)
    manifold_ : BoneSpheres
    """

    per_bone = False


@register("local")
class LocalDiffusion(_Diffusion):
    """Random walk with one sigma per bone (radians per frame).

    Parameters and attributes as :class:`GaussianDiffusion`; ``group_sigma_`` has one
    entry per modelled bone (bones without coordinates of their own are skipped).
    """

    per_bone = True
    kind = "local"
