"""Baseline: a Euclidean Gaussian mixture on one tangent plane per bone (scikit-learn).

What a practitioner would try first instead of a geodesic mixture: log-map every pose
to a single tangent plane per bone, at the bone's Frechet mean, fit
:class:`sklearn.mixture.GaussianMixture` on ``[y, s v]`` (pose coordinates, scaled
velocity), and condition it on the pose exactly as the GFMM prior does
(:class:`priors.conditional.ConditionalGaussians`).  With ``structure="bone"`` every
bone gets its own mixture over its pose and velocity coordinates and the conditional is
the product of the bones' conditionals (the per-bone block model); a list of bone lists
(limbs, :data:`tracker.body.LIMBS`) one mixture per group of bones; ``"full"`` one
mixture over all coordinates.

scikit-learn is an optional dependency (the ``bench`` extra); only this module needs it.
``log_prob`` follows the convention of :mod:`priors.base` (density of the unscaled
velocity, Jacobian of the scaling included).  ``tail_weight`` gives every group's factor
the same heavy tail as the per-bone GFMM's (:class:`priors.base.HeavyTail`), so the two
can be compared with and without one.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from priors.base import (BasePrior, HeavyTail, ProductOfFactors, check_pairs, checked_groups, checked_inflation,
                         manifold_from_state, manifold_state, resolve_manifold)
from priors.conditional import ConditionalGaussians
from priors.manifold import BoneSpheres, frechet_mean
from priors.persist import check_record
from priors.registry import register

__all__ = ["TangentGMMPrior"]

FORMAT_VERSION = 1


@register("sklearn")
class TangentGMMPrior(HeavyTail, ProductOfFactors, BasePrior):
    """Conditional tangent-plane Gaussian mixture (scikit-learn), a benchmark baseline.

    Parameters
    ----------
    manifold : BoneSpheres or callable or None
        The pose manifold (its frames give the velocity coordinates).
    n_components : int
    structure : "bone", "full" or sequence of sequences of int
        One mixture per bone, one over every coordinate, or one per group of bones (every
        bone with coordinates in exactly one group).
    velocity_scale : float
    reg_covar : float
        scikit-learn's covariance regulariser (added to the diagonal).
    random_state : int or None
    inflation : float
        Variance multiplier of the conditional velocity distributions (see
        :func:`priors.base.checked_inflation`).
    tail_weight : float
        Weight ``w`` in ``[0, 1)`` of every group's wide component
        (:class:`priors.base.HeavyTail`); 0: none.  Used by ``sample`` and ``log_prob``.
    tail_inflation : float
        ``W >= 1``: the wide component's variance over the prior's own.
    fps : float or None
        Frame rate of the training pairs; stored with the model, and a track at another
        rate is refused (:func:`priors.base.check_frame_rate`).
    """

    kind = "sklearn"

    def __init__(self, manifold=None, n_components: int = 20, structure: str = "bone",
                 velocity_scale: float = 30.0, reg_covar: float = 1e-4, random_state=0,
                 inflation: float = 1.0, tail_weight: float = 0.0, tail_inflation: float = 16.0,
                 fps: float | None = None) -> None:
        self.manifold = manifold
        self.n_components = n_components
        self.structure = structure
        self.velocity_scale = velocity_scale
        self.reg_covar = reg_covar
        self.random_state = random_state
        self.inflation = inflation
        self.tail_weight = tail_weight
        self.tail_inflation = tail_inflation
        self.fps = fps

    def _groups(self, m: BoneSpheres) -> list[np.ndarray]:
        if self.structure == "full":
            return [np.arange(m.dim)]
        if self.structure == "bone":
            return [np.flatnonzero(m.coordinate_bones == b) for b in np.unique(m.coordinate_bones)]
        if isinstance(self.structure, str):
            raise ValueError(f"structure must be 'bone', 'full' or a list of bone lists, "
                             f"got {self.structure!r}")
        groups = checked_groups(m, self.structure, "structure")
        return [np.flatnonzero(np.isin(m.coordinate_bones, g)) for g in groups]

    def fit(self, poses: np.ndarray, next_poses: np.ndarray) -> "TangentGMMPrior":
        try:
            from sklearn.mixture import GaussianMixture
        except ImportError as exc:  # pragma: no cover - depends on the environment
            raise ImportError("TangentGMMPrior needs scikit-learn: pip install 'kinetrack[bench]'") from exc
        poses, next_poses = check_pairs(None, poses, next_poses)
        m = resolve_manifold(self.manifold, poses)
        check_pairs(m, poses, next_poses)
        mean = frechet_mean(poses, tol=1e-10)[0]                       # (B, 3)
        # coordinates of the pose in the frame at the bone mean: a manifold whose
        # reference is the mean has the same reduced layout
        self.plane_ = BoneSpheres(mean, m.frames(mean), m.coords, names=m.names)
        y = self.plane_.log(poses, np.broadcast_to(mean, poses.shape))
        u = self.velocity_scale * m.log(next_poses, poses)
        self.manifold_, self.mean_ = m, mean
        mixtures = []
        for g in self._groups(m):
            gm = GaussianMixture(min(self.n_components, len(y)), covariance_type="full",
                                 reg_covar=self.reg_covar, random_state=self.random_state)
            gm.fit(np.hstack([y[:, g], u[:, g]]))
            mixtures.append((gm.weights_, gm.means_, gm.covariances_))
        self._set_mixtures(m, mean, self._groups(m), mixtures)
        return self

    def _set_mixtures(self, m: BoneSpheres, mean: np.ndarray, groups, mixtures) -> None:
        """The fitted state from each group's joint mixture ``(weights, means, covariances)``
        over ``[y, s v]`` (what :meth:`fit` found, or :meth:`load` read)."""
        self.manifold_, self.mean_ = m, mean
        self.plane_ = BoneSpheres(mean, m.frames(mean), m.coords, names=m.names)
        self.groups_ = [np.asarray(g, dtype=int) for g in groups]
        self.mixtures_ = [tuple(np.asarray(a, dtype=float) for a in mix) for mix in mixtures]
        self.parts_ = []
        for g, (w, mu, cov) in zip(self.groups_, self.mixtures_):
            d = len(g)
            self.parts_.append((mu[:, :d], ConditionalGaussians(w, mu[:, d:], cov, d)))

    # -- persistence --------------------------------------------------------------
    def to_record(self) -> tuple[dict, dict[str, np.ndarray]]:
        """The fitted mixtures, as ``(metadata, arrays)``: per group ``i`` its coordinates
        and joint mixture, ``g<i>_coords``, ``g<i>_weights``, ``g<i>_means``,
        ``g<i>_covariances`` (:meth:`priors.base.BasePrior.to_record`)."""
        if not hasattr(self, "parts_"):
            raise ValueError("this TangentGMMPrior is not fitted yet; call fit first")
        structure = self.structure if isinstance(self.structure, str) else [list(map(int, g)) for g in self.structure]
        meta = {"kind": self.record_kind, "format_version": FORMAT_VERSION, "bones": list(self.manifold_.names),
                "fps": self.fps, "velocity_scale": float(self.velocity_scale), "structure": structure,
                "n_components": int(self.n_components), "reg_covar": float(self.reg_covar),
                "inflation": checked_inflation(self.inflation), "tail_weight": float(self.tail_weight),
                "tail_inflation": float(self.tail_inflation), "n_groups": len(self.groups_)}
        arrays = {"mean": self.mean_, **manifold_state(self.manifold_)}
        for i, (g, (w, mu, cov)) in enumerate(zip(self.groups_, self.mixtures_)):
            arrays.update({f"g{i}_coords": g, f"g{i}_weights": w, f"g{i}_means": mu, f"g{i}_covariances": cov})
        return meta, arrays

    @classmethod
    def from_record(cls, metadata: dict, arrays: dict[str, np.ndarray],
                    bones: Sequence[str] | None = None) -> "TangentGMMPrior":
        """The prior of a :meth:`to_record` record; refuses another kind, version or
        skeleton (:meth:`priors.base.BasePrior.from_record`)."""
        check_record(metadata, cls.record_kind, FORMAT_VERSION, bones)
        try:
            prior = cls(n_components=metadata["n_components"], structure=metadata["structure"],
                        velocity_scale=metadata["velocity_scale"], reg_covar=metadata["reg_covar"],
                        inflation=metadata["inflation"], tail_weight=metadata["tail_weight"],
                        tail_inflation=metadata["tail_inflation"], fps=metadata.get("fps"))
            m = manifold_from_state(arrays, metadata["bones"])
            n = int(metadata["n_groups"])
            groups = [arrays[f"g{i}_coords"] for i in range(n)]
            mixtures = [(arrays[f"g{i}_weights"], arrays[f"g{i}_means"], arrays[f"g{i}_covariances"])
                        for i in range(n)]
            prior._set_mixtures(m, np.asarray(arrays["mean"], float), groups, mixtures)
        except (KeyError, IndexError, ValueError, TypeError, np.linalg.LinAlgError) as exc:
            raise ValueError(f"corrupt {cls.record_kind} model ({exc})") from exc
        return prior

    def _coords(self, poses):
        y = self.plane_.log(poses, np.broadcast_to(self.mean_, poses.shape))
        return [(g, y[None, :, g] - mx[:, None]) for g, (mx, _) in zip(self.groups_, self.parts_)]

    def sample(self, poses: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        poses = self.manifold_.check_points(poses)
        f, w, wide = self._widths()
        u = np.empty((poses.shape[0], self.manifold_.dim))
        for (g, l), (_, cond) in zip(self._coords(poses), self.parts_):
            u[:, g] = cond.sample(l, rng, f)
            far = self._tail_rows(len(poses), w, rng)
            if far.size:
                u[np.ix_(far, g)] = cond.sample(l[:, far], rng, wide)
        return self.manifold_.exp(u / self.velocity_scale, poses)

    def log_prob(self, poses: np.ndarray, next_poses: np.ndarray) -> np.ndarray:
        return self.log_prob_parts(poses, next_poses)[:, 0]

    def log_prob_parts(self, poses: np.ndarray, next_poses: np.ndarray, bones=None) -> np.ndarray:
        """The groups holding a coordinate of ``bones`` only (all for ``None``): ``(N, 1)``
        (local form, :mod:`priors.base`)."""
        poses, next_poses = check_pairs(self.manifold_, poses, next_poses)
        f, w, wide = self._widths()
        m, cb = self.manifold_, self.manifold_.coordinate_bones
        if bones is None:
            use = list(range(len(self.groups_)))
            cols = np.arange(m.dim)
            u = self.velocity_scale * m.log(next_poses, poses)
            y = self.plane_.log(poses, np.broadcast_to(self.mean_, poses.shape))
        else:                    # the coordinates of the groups holding one of bones, and no others
            use = self._groups_holding(bones)
            if not use:
                return np.zeros((poses.shape[0], 1))
            touched = np.unique(cb[np.concatenate([self.groups_[i] for i in use])])
            cols = m.coordinates_of(touched)
            u = self.velocity_scale * m.log_of(next_poses, poses, touched)
            y = self.plane_.log_of(poses, np.broadcast_to(self.mean_, poses.shape), touched)
        out = np.full(poses.shape[0], sum(len(self.groups_[i]) for i in use) * np.log(self.velocity_scale))
        for i in use:
            g, (mx, cond) = self.groups_[i], self.parts_[i]
            at = np.searchsorted(cols, g)
            v, l = u[:, at], y[None, :, at] - mx[:, None]
            out += self._tailed(lambda fs: cond.log_prob_widths(v, l, fs), f, w, wide)
        return out[:, None]

    def score(self, poses: np.ndarray, next_poses: np.ndarray) -> float:
        """Mean ``log p(v | x)`` per pair."""
        return float(np.mean(self.log_prob(poses, next_poses)))

    def _groups_holding(self, bones) -> list[int]:
        """Indices of the groups holding a coordinate of ``bones``."""
        m = self.manifold_
        wanted = np.zeros(m.n_bones, dtype=bool)
        wanted[np.asarray(bones, dtype=int)] = True
        return [i for i, g in enumerate(self.groups_) if wanted[m.coordinate_bones[g]].any()]

    def factor_bones(self, bones) -> np.ndarray:
        """The bones the groups holding a coordinate of ``bones`` read (with ties)."""
        m = self.manifold_
        touched = [m.coordinate_bones[self.groups_[i]] for i in self._groups_holding(bones)]
        return m.bones_of(np.unique(np.concatenate(touched))) if touched else np.zeros(0, dtype=int)

    @property
    def n_components_(self) -> int:
        return int(sum(c.n_components for _, c in self.parts_))
