"""A product of kinematic priors over groups of bones.

The GFMM prior of the paper is one mixture over the whole body: every component is a
whole-body configuration and its velocity field.  Recorded subjects differ in style, so
a held-out subject's *combination* of bone states often matches no component well.
:class:`FactoredGFMM` instead fits an independent geodesic mixture
(:class:`priors.kinematic.GFMMPrior`, pose x velocity of the group's bones) per group of
bones, and models

    p(x_{t+1} | x_t) = prod_g p_g(x_{t+1}[g] | x_t[g]).

Groups of one bone each (``"bone"``) give the geodesic counterpart of per-bone
tangent-plane mixtures; a list of bone lists (limbs) keeps the coupling inside a limb.
Bones with no coordinates of their own (fixed by the body frame) keep their direction;
bones tied to another stay in the group of the bone they are tied to.  ``log_prob`` is
the sum of the groups' densities, which is the density over the whole body's reduced
tangent coordinates (the groups partition them), the convention of :mod:`priors.base`.

*Heavy tail.*  With ``tail_weight = w > 0`` every group's factor is a mixture of its
conditional at the prior's width and at ``tail_inflation`` times it
(:class:`priors.base.HeavyTail`).
"""
from __future__ import annotations

import time
import warnings
from typing import Callable, Sequence

import numpy as np

from priors.base import (BasePrior, HeavyTail, ProductOfFactors, check_pairs, checked_groups, checked_inflation,
                         manifold_from_state, manifold_state, resolve_manifold)
from priors.gfmm import ConvergenceWarning
from priors.kinematic import GFMMPrior
from priors.manifold import BoneSpheres
from priors.persist import check_record
from priors.registry import register

__all__ = ["FactoredGFMM", "GivenFactors", "bone_groups"]

FORMAT_VERSION = 1


def bone_groups(m: BoneSpheres) -> list[list[int]]:
    """One group per bone with coordinates, each with the bones tied to it."""
    groups = []
    for b in np.unique(m.coordinate_bones):
        rows = np.flatnonzero(m.coordinate_bones == b)
        cols = np.flatnonzero(np.any(m.coords[rows] != 0, axis=0))
        groups.append(sorted(set((cols // 2).tolist())))
    return groups


@register("factored")
class FactoredGFMM(HeavyTail, ProductOfFactors, BasePrior):
    """Independent GFMM priors over groups of bones, multiplied.

    Parameters
    ----------
    manifold : BoneSpheres or callable or None
        The whole body's pose manifold (or a function building it from the poses).
    groups : "bone" or sequence of sequences of int
        Bone groups; ``"bone"``: :func:`bone_groups`.  Every bone with coordinates must
        be in exactly one group, together with the bones tied to it.
    max_components : int or None
        Components at the start of each group's MML search.
    subsample, fps, random_state, verbose, velocity_scale, reg_covar, covariance, shrinkage, inflation
        As :class:`priors.kinematic.GFMMPrior`, for every group.
    tail_weight : float
        Weight ``w`` in ``[0, 1)`` of every group's wide component
        (:class:`priors.base.HeavyTail`); 0: none.  Used by ``sample`` and ``log_prob``, not by ``fit``.
    tail_inflation : float
        ``W >= 1``: the wide component's variance over the prior's own.
    tol : float or None
        Convergence tolerance of every group's EM (:class:`priors.gfmm.GeodesicMixture`'s
        ``tol``: the change of the log-likelihood per point, relative above one nat);
        ``None``: the mixture's default (1e-6).  Most of a group's EM iterations are
        spent taking the model the search chose from ``search_tol`` on to ``tol``
        (``history_``: 120-210 of about 160-260 per group on the whole corpus), so a
        looser ``tol`` cuts the fit most; ``docs/results/speed.md`` measures what it costs
        in held-out log-likelihood.
    """

    kind = "factored"

    def __init__(self, manifold: BoneSpheres | Callable | None = None, groups="bone",
                 max_components: int | None = 20, velocity_scale: float = 30.0,
                 covariance: str = "full", reg_covar: float = 1e-4, shrinkage: str | None = "ledoit_wolf",
                 subsample: float = 1.0,
                 fps: float | None = None, random_state=0, verbose: int = 0, inflation: float = 1.0,
                 tail_weight: float = 0.0, tail_inflation: float = 16.0, tol: float | None = None) -> None:
        self.manifold = manifold
        self.tol = tol
        self.groups = groups
        self.max_components = max_components
        self.velocity_scale = velocity_scale
        self.covariance = covariance
        self.reg_covar = reg_covar
        self.shrinkage = shrinkage
        self.subsample = subsample
        self.fps = fps
        self.random_state = random_state
        self.verbose = verbose
        self.inflation = inflation
        self.tail_weight = tail_weight
        self.tail_inflation = tail_inflation

    def _groups(self, m: BoneSpheres) -> list[list[int]]:
        if isinstance(self.groups, str):
            if self.groups != "bone":
                raise ValueError(f"groups must be 'bone' or a list of bone lists, "
                                 f"got {self.groups!r}")
            return bone_groups(m)
        return checked_groups(m, self.groups)

    def fit(self, poses: np.ndarray, next_poses: np.ndarray) -> "FactoredGFMM":
        """Fit one GFMM prior per group on consecutive pose pairs ``(M, B, 3)``.

        Warns once with :class:`priors.gfmm.ConvergenceWarning`, naming the groups, when
        EM hit its iteration limit in some groups (instead of once per group)."""
        poses, next_poses = check_pairs(None, poses, next_poses)
        m = resolve_manifold(self.manifold, poses)
        check_pairs(m, poses, next_poses)
        t0 = time.perf_counter()
        ss = np.random.SeedSequence(self.random_state if isinstance(self.random_state, int) else None)
        self.parts_ = []
        unconverged = []
        groups = self._groups(m)
        for g, seed in zip(groups, ss.spawn(len(groups))):
            sub = m.subset(g)
            prior = GFMMPrior(sub, velocity_scale=self.velocity_scale, max_components=self.max_components,
                              covariance=self.covariance, reg_covar=self.reg_covar, shrinkage=self.shrinkage,
                              subsample=self.subsample, fps=self.fps, random_state=np.random.default_rng(seed),
                              verbose=self.verbose, **({} if self.tol is None else {"mixture_params": {"tol": self.tol}}))
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                self.parts_.append((g, prior.fit(poses[:, g], next_poses[:, g])))
            for w in caught:
                if issubclass(w.category, ConvergenceWarning):
                    unconverged.append("+".join(m.names[b] for b in g))
                else:
                    warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
        if unconverged:
            warnings.warn(f"EM did not converge within its iteration limit in the round of the returned "
                          f"model for {len(unconverged)} of {len(self.parts_)} groups "
                          f"({', '.join(unconverged)})", ConvergenceWarning, stacklevel=2)
        self.manifold_ = m
        self.n_train_ = self.parts_[0][1].n_train_
        self.fit_seconds_ = time.perf_counter() - t0
        return self

    @property
    def n_components_(self) -> int:
        """Components summed over groups."""
        return int(sum(p.n_components_ for _, p in self.parts_))

    def _check_fitted(self) -> None:
        if not hasattr(self, "parts_"):
            raise ValueError("FactoredGFMM is not fitted; call fit or load first")

    def sample(self, poses: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """One next pose per pose ``(N, B, 3)``, every group from its own conditional
        (with the tail, each group of each pose from the wide component with probability
        ``tail_weight``)."""
        self._check_fitted()
        poses = self.manifold_.check_points(poses)
        f, w, wide = self._widths()
        out = poses.copy()
        for g, prior in self.parts_:
            prior.inflation = f
            out[:, g] = prior.sample(poses[:, g], rng)
            far = self._tail_rows(len(poses), w, rng)
            if far.size:
                prior.inflation = wide
                out[np.ix_(far, g)] = prior.sample(poses[np.ix_(far, g)], rng)
                prior.inflation = f
        return out

    def log_prob(self, poses: np.ndarray, next_poses: np.ndarray) -> np.ndarray:
        """``log p(v | x)`` (radians per frame), the sum over groups: ``(N,)``."""
        return self.log_prob_parts(poses, next_poses)[:, 0]

    def log_prob_parts(self, poses: np.ndarray, next_poses: np.ndarray, bones=None) -> np.ndarray:
        """The groups holding any of ``bones`` only (all for ``None``): ``(N, 1)`` (local
        form, :mod:`priors.base`)."""
        self._check_fitted()
        poses, next_poses = check_pairs(self.manifold_, poses, next_poses)
        f, w, wide = self._widths()
        wanted = None if bones is None else set(np.asarray(bones, dtype=int).tolist())
        out = np.zeros(poses.shape[0])
        for g, prior in self.parts_:
            if wanted is None or wanted.intersection(g):
                x, y = poses[:, g], next_poses[:, g]
                out += self._tailed(lambda fs: prior.log_prob_widths(x, y, fs), f, w, wide)
        return out[:, None]

    def given(self, poses: np.ndarray) -> "GivenFactors":
        """The factors of next poses given fixed ``poses (N, B, 3)``, every group's pose
        part computed once (:class:`GivenFactors`): ``given(x).log_prob_parts(y, bones)``
        is :meth:`log_prob_parts` ``(x, y, bones)`` to the digit."""
        self._check_fitted()
        return GivenFactors(self, poses)

    def factor_groups(self, bones) -> tuple[int, ...]:
        """The indices of the groups holding any of ``bones``, in order: the factors
        :meth:`log_prob_parts` of ``bones`` sums, from zero in this order, so two sets of
        bones with the same groups have the same parts, sets with no group in common share
        no factor, and the parts of all bones are the running sum of every group's."""
        self._check_fitted()
        wanted = set(np.asarray(bones, dtype=int).tolist())
        return tuple(i for i, (g, _) in enumerate(self.parts_) if wanted.intersection(g))

    def factor_bones(self, bones) -> np.ndarray:
        """The bones of the groups holding any of ``bones``."""
        self._check_fitted()
        wanted = set(np.asarray(bones, dtype=int).tolist())
        return np.array(sorted({b for g, _ in self.parts_ if wanted.intersection(g) for b in g}), dtype=int)

    def score(self, poses: np.ndarray, next_poses: np.ndarray) -> float:
        return float(np.mean(self.log_prob(poses, next_poses)))

    def to_record(self) -> tuple[dict, dict[str, np.ndarray]]:
        """Every group's mixture, as ``(metadata, arrays)``: the groups' metadata in
        ``parts``, their arrays as ``g<i>_weights``, ``g<i>_means``, ``g<i>_covariances``
        (:meth:`priors.base.BasePrior.to_record`)."""
        self._check_fitted()
        self._widths()
        arrays = dict(manifold_state(self.manifold_))
        parts = []
        for i, (g, prior) in enumerate(self.parts_):
            parts.append({**prior._metadata(), "group": g})
            for name, a in (("weights", prior.weights_), ("means", prior.means_),
                            ("covariances", prior.covariances_)):
                arrays[f"g{i}_{name}"] = a
        meta = {"kind": self.record_kind, "format_version": FORMAT_VERSION, "bones": list(self.manifold_.names),
                "fps": self.fps, "parts": parts, "inflation": checked_inflation(self.inflation),
                "tail_weight": float(self.tail_weight), "tail_inflation": float(self.tail_inflation)}
        return meta, arrays

    @classmethod
    def from_record(cls, metadata: dict, arrays: dict[str, np.ndarray],
                    bones: Sequence[str] | None = None) -> "FactoredGFMM":
        """The prior of a :meth:`to_record` record; refuses another kind, version or
        skeleton (:meth:`priors.base.BasePrior.from_record`)."""
        check_record(metadata, cls.record_kind, FORMAT_VERSION, bones)
        try:
            prior = cls(groups=[p["group"] for p in metadata["parts"]], fps=metadata.get("fps"),
                        inflation=metadata.get("inflation", 1.0), tail_weight=metadata.get("tail_weight", 0.0),
                        tail_inflation=metadata.get("tail_inflation", 16.0))
            m = manifold_from_state(arrays, metadata["bones"])
            prior.parts_ = []
            for i, p in enumerate(metadata["parts"]):
                part = GFMMPrior(velocity_scale=p["velocity_scale"], covariance=p["covariance"], fps=p.get("fps"),
                                 inflation=p.get("inflation", 1.0))
                part.manifold_ = m.subset(p["group"])
                part.n_train_ = p.get("n_train", 0)
                part._set_components(arrays[f"g{i}_weights"], arrays[f"g{i}_means"], arrays[f"g{i}_covariances"])
                prior.parts_.append((list(p["group"]), part))
            prior.n_train_ = prior.parts_[0][1].n_train_
        except (KeyError, IndexError, TypeError, ValueError, np.linalg.LinAlgError) as exc:
            raise ValueError(f"corrupt factored GFMM model ({exc})") from exc
        prior.manifold_ = m
        return prior


class GivenFactors:
    """:meth:`FactoredGFMM.log_prob_parts` for fixed poses ``x (N, B, 3)`` and any next
    poses: every group's :class:`priors.kinematic.GivenPoses`, made when the group is first
    evaluated, keeps what depends on the poses alone, so a factor costs its velocity part
    (the particle filter's moves evaluate the moved group's factor many times per frame
    at the same previous directions).

    Parameters
    ----------
    prior : FactoredGFMM
        Fitted.
    poses : ndarray, shape (N, B, 3)
    """

    def __init__(self, prior: FactoredGFMM, poses: np.ndarray) -> None:
        self.prior = prior
        self.poses = prior.manifold_.check_points(poses)
        self._given: dict[int, object] = {}

    def _group(self, i: int):
        if i not in self._given:
            g, part = self.prior.parts_[i]
            self._given[i] = part.given(self.poses[:, g])
        return self._given[i]

    def log_prob(self, next_poses: np.ndarray) -> np.ndarray:
        """:meth:`FactoredGFMM.log_prob` of the poses and ``next_poses``: ``(N,)``."""
        return self.log_prob_parts(next_poses)[:, 0]

    def log_prob_parts(self, next_poses: np.ndarray, bones=None) -> np.ndarray:
        """:meth:`FactoredGFMM.log_prob_parts` of the poses and ``next_poses (N, B, 3)``:
        ``(N, 1)``."""
        p = self.prior
        next_poses = p.manifold_.check_points(next_poses, "next_poses")
        if next_poses.shape != self.poses.shape:
            raise ValueError(f"poses and next_poses differ in shape: {self.poses.shape} vs {next_poses.shape}")
        f, w, wide = p._widths()
        wanted = None if bones is None else set(np.asarray(bones, dtype=int).tolist())
        out = np.zeros(self.poses.shape[0])
        for i, (g, _) in enumerate(p.parts_):
            if wanted is None or wanted.intersection(g):
                given, y = self._group(i), next_poses[:, g]
                out += p._tailed(lambda fs: given.log_prob_widths(y, fs), f, w, wide)
        return out[:, None]
