"""The interface every motion prior implements, and the checks they share.

A motion prior is a conditional density over the next pose given the current one,
``p(x_{t+1} | x_t)``, on the pose manifold (one unit sphere per bone, see
:mod:`priors.manifold`).  Every prior expresses it through the velocity

    v_t = log_{x_t}(x_{t+1}),

in the *reduced tangent coordinates* of the pose manifold at ``x_t`` (radians per frame,
one coordinate per degree of freedom).  ``log_prob`` is always the density of ``v`` with
respect to Lebesgue measure in those coordinates.  Tangent frames are orthonormal, so the
value does not depend on a prior's choice of frame reference, and numbers from different
priors are directly comparable (a prior that rescales velocities internally adds the
Jacobian of that scaling).

*Declared capabilities.*  Every kinetrack prior derives from :class:`BasePrior`, which
declares what the tracker reads of a prior, so that no reader has to probe for it:

* ``order``: 1 for a first-order prior; a *second-order* prior,
  ``p(x_{t+1} | x_t, x_{t-1})``, has ``order = 2`` and takes the poses of the frame
  before as a keyword, ``sample(poses, rng, previous=...)`` and ``log_prob(poses,
  next_poses, previous=...)`` (:class:`priors.momentum.MomentumPrior`); its ``fit``
  takes pose triples.  The particle filter keeps every particle's previous directions
  for it;
* ``factor_bones``: ``None``, or the method of the local form below that says which
  bones the factors of some bones read;
* ``manifold_``: the fitted prior's pose manifold, ``None`` before ``fit`` or ``load``.

*Local evaluation.*  A prior whose density is a product of factors over groups of bones
(diffusion, per-bone mixtures), or a mixture of a few such products (momentum on one),
may also offer

    log_prob_parts(poses, next_poses, bones=None[, previous=...]) -> (N, C)
    combine_parts(parts) -> (N,)

``parts[:, c]`` is the sum of component ``c``'s log-factors that involve any of ``bones``
(all of them for ``None``), so ``combine_parts(log_prob_parts(x, y))`` is
``log_prob(x, y)``, and for ``y'`` equal to ``y`` but at ``bones``,
``log_prob(x, y') = combine_parts(P - log_prob_parts(x, y, bones) + log_prob_parts(x, y',
bones))`` with ``P = log_prob_parts(x, y)``.  A sampler that changes one bone at a time
(the particle filter's moves) then evaluates one factor instead of the body.  Such a
prior may also say which bones those factors read, ``factor_bones(bones)`` (a set closed
under the manifold's ties), so that a prior built on it computes only those; a prior that
does not say leaves ``factor_bones`` ``None``.
:func:`log_prob_parts` and :func:`combine_parts` give every prior that form, a prior
without it being one factor over all bones.

*Records.*  A prior's fitted state is a record, ``to_record() -> (metadata, arrays)``,
and its class rebuilds it, ``from_record(metadata, arrays, bones=None)``; the class is
registered under the record's ``kind`` (:func:`priors.registry.register`), and
:mod:`priors.persist` writes and reads records as model files.
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable, ClassVar, Protocol, Sequence, runtime_checkable

import numpy as np

from priors.manifold import BoneSpheres, reference_from_data, tangent_basis
from priors.persist import read_prior, save_arrays

__all__ = ["MotionPrior", "BasePrior", "check_pairs", "checked_inflation", "check_frame_rate", "fitted_frame_rate", "checked_groups", "default_manifold",
           "resolve_manifold",
           "manifold_state", "manifold_from_state", "log_prob_parts", "combine_parts", "has_parts",
           "ProductOfFactors", "HeavyTail"]


@runtime_checkable
class MotionPrior(Protocol):
    """What the tracker needs of a prior over the next pose.

    kinetrack's priors derive from :class:`BasePrior`, which also declares ``order``,
    ``factor_bones`` and ``manifold_`` (module docstring).
    """

    def fit(self, poses: np.ndarray, next_poses: np.ndarray) -> "MotionPrior":
        """Learn from consecutive pose pairs ``(M, B, 3)``, ``(M, B, 3)``."""

    def sample(self, poses: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """One next pose per current pose: ``(N, B, 3) -> (N, B, 3)``."""

    def log_prob(self, poses: np.ndarray, next_poses: np.ndarray) -> np.ndarray:
        """``log p(v | x)`` of ``v = log_x(next)`` in reduced tangent coordinates, ``(N,)``."""


class BasePrior:
    """The base every kinetrack prior shares: its declared capabilities, and its model
    files through records (module docstring).

    A subclass implements ``fit``, ``sample`` and ``log_prob`` (:class:`MotionPrior`),
    :meth:`to_record` and :meth:`from_record`, and is registered under its record's kind
    (:func:`priors.registry.register`).  It overrides a capability it has.

    Attributes
    ----------
    order : int
        1: ``p(x_{t+1} | x_t)``; 2: ``p(x_{t+1} | x_t, x_{t-1})``, whose ``fit`` takes
        pose triples and whose ``sample`` and ``log_prob`` take ``previous=``.
    factor_bones : callable or None
        ``None``, or ``factor_bones(bones) -> ndarray of int``: the bones the factors of
        ``bones`` read, for a prior with the local form (``log_prob_parts`` and
        ``combine_parts``).  The priors that are products over groups of bones define it
        as a method.
    manifold_ : BoneSpheres or None
        The pose manifold of the fitted prior; ``None`` before ``fit`` or ``load``.
    given : callable or None
        ``None``, or ``given(poses)``: the prior with the past fixed, whose ``log_prob``
        (and ``log_prob_parts``) give the same values to the digit with what depends on the
        past alone computed once (:meth:`priors.kinematic.GFMMPrior.given`,
        :meth:`priors.factored.FactoredGFMM.given`).  The filter's moves use it.
    factor_groups : callable or None
        ``None``, or ``factor_groups(bones)``: the factors the local form's parts of
        ``bones`` sum (:meth:`priors.factored.FactoredGFMM.factor_groups`).
    provenance_ : dict or None
        What a loaded prior was fitted on (its file's provenance record); ``None`` for a
        prior fitted in memory or a file without one.
    record_kind : str or None
        The ``kind`` of its records, set by :func:`priors.registry.register`.
    """

    order: ClassVar[int] = 1
    factor_bones: Callable[[Sequence[int]], np.ndarray] | None = None
    manifold_: BoneSpheres | None = None
    given: Callable | None = None
    factor_groups: Callable | None = None
    provenance_: dict | None = None
    record_kind: ClassVar[str | None] = None

    def to_record(self) -> tuple[dict, dict[str, np.ndarray]]:
        """The fitted state: JSON-ready metadata (``kind``, ``format_version``, ``bones``
        and the prior's own fields) and the arrays.

        Returns
        -------
        metadata : dict
        arrays : dict of str to ndarray
        """
        raise NotImplementedError(f"{type(self).__name__} has no record")

    @classmethod
    def from_record(cls, metadata: dict, arrays: dict[str, np.ndarray],
                    bones: Sequence[str] | None = None) -> "BasePrior":
        """The prior of a record made by :meth:`to_record`.

        Parameters
        ----------
        metadata : dict
        arrays : dict of str to ndarray
        bones : sequence of str, optional
            The skeleton's bone names, checked when given.

        Returns
        -------
        BasePrior

        Raises
        ------
        ValueError
            A record of another kind, format version or skeleton, or a corrupt one.
        """
        raise NotImplementedError(f"{cls.__name__} has no record")

    def save(self, path: str | Path) -> Path:
        """Write the fitted prior's record to ``path`` (``.npz`` with a JSON metadata
        record), atomically (:func:`priors.persist.save_arrays`); returns the path."""
        meta, arrays = self.to_record()
        return save_arrays(path, meta, arrays)

    @classmethod
    def load(cls, path: str | Path, bones: Sequence[str] | None = None) -> "BasePrior":
        """Read a prior written by :meth:`save`; refuses another kind, version or
        skeleton, naming the file (:func:`priors.persist.read_prior`)."""
        return read_prior(path, bones, cls)


def fitted_frame_rate(prior) -> float | None:
    """The frame rate (frames/s) a prior was fitted at, or ``None`` when it does not say
    (a diffusion prior, or a mixture fitted without ``fps``); a prior that holds others
    (``first_``, ``residual_``: the second-order prior) answers for them."""
    rate = getattr(prior, "fps", None)
    if rate is None:
        for part in (getattr(prior, "first_", None), getattr(prior, "residual_", None)):
            rate = None if part is None else getattr(part, "fps", None)
            if rate is not None:
                break
    return None if rate is None else float(rate)


def check_frame_rate(prior, fps: float | None, what: str = "prior", option: str = "fps") -> None:
    """Refuse to track at ``fps`` with a prior fitted at another rate: its velocities are
    per frame, so at another rate every step is mis-scaled (a 60 fps model at 30 fps
    expects half the motion).  ``ValueError`` naming ``what``, both rates and the fix;
    nothing when either rate is unknown."""
    rate = fitted_frame_rate(prior)
    if rate is None or fps is None or abs(rate - float(fps)) <= 1e-6 * max(rate, 1.0):
        return
    raise ValueError(f"{what}: fitted at {rate:g} frames/s, but the tracking runs at {float(fps):g} "
                     f"({option}); refit it at {float(fps):g} (kinetrack fit --fps {float(fps):g}) or track at "
                     f"{rate:g} frames/s")


def checked_inflation(value) -> float:
    """A prior's ``inflation`` (variance multiplier of its velocity distribution) as a
    float; ``ValueError`` unless it is a positive finite number.

    Every prior takes one: ``1`` is the fitted density, ``f > 1`` widens the velocity
    distribution by ``sqrt(f)`` in every direction (a diffusion's sigma, the conditional
    covariances of a mixture), in both ``sample`` and ``log_prob``.
    """
    try:
        f = float(value)
    except (TypeError, ValueError):
        f = float("nan")
    if not (np.isfinite(f) and f > 0):
        raise ValueError(f"inflation must be a positive number, got {value!r}")
    return f


def default_manifold(poses: np.ndarray) -> BoneSpheres:
    """All bones free on S^2, frame references at the data's mean directions."""
    ref = reference_from_data(np.asarray(poses, float))
    b = ref.shape[0]
    return BoneSpheres(ref, tangent_basis(ref), np.eye(2 * b))


def resolve_manifold(manifold, poses: np.ndarray) -> BoneSpheres:
    """A prior's ``manifold`` parameter: a :class:`BoneSpheres`, a callable building one
    from the training poses, or ``None`` for :func:`default_manifold`."""
    if manifold is None:
        return default_manifold(poses)
    if isinstance(manifold, BoneSpheres):
        return manifold
    if callable(manifold):
        return manifold(poses)
    raise ValueError(f"manifold must be a BoneSpheres, a callable or None, got {type(manifold)!r}")


def check_pairs(manifold: BoneSpheres | None, poses, next_poses, what: str = "poses"):
    """Validate current/next pose arrays of the same shape ``(N, B, 3)``.

    Raises ``ValueError`` for different shapes, a shape that does not match the
    manifold's skeleton, NaN/inf, or bone vectors that are not unit length.
    """
    poses = np.asarray(poses, dtype=float)
    next_poses = np.asarray(next_poses, dtype=float)
    if poses.shape != next_poses.shape:
        raise ValueError(f"{what} and next_{what} differ in shape: {poses.shape} vs {next_poses.shape}")
    if poses.ndim != 3 or poses.shape[-1] != 3:
        raise ValueError(f"{what} must have shape (N, B, 3), got {poses.shape}")
    if poses.shape[0] == 0:
        raise ValueError(f"{what}: no samples")
    if manifold is not None:
        manifold.check_points(poses, what)
        manifold.check_points(next_poses, "next_" + what)
    else:
        for name, arr in ((what, poses), ("next_" + what, next_poses)):
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"{name} contain NaN or infinite values")
            err = np.abs(np.linalg.norm(arr, axis=-1) - 1).max()
            if err > 1e-6:
                raise ValueError(f"{name} must hold unit bone directions (largest |norm - 1| = {err:.3g})")
    return poses, next_poses


def checked_groups(m: BoneSpheres, groups, what: str = "groups") -> list[list[int]]:
    """Groups of bones of a product prior, as sorted lists of bone indices.

    ``ValueError`` (naming ``what``) unless every bone with coordinates of ``m`` is in
    exactly one group and every group holds one: the groups' coordinates then partition
    the body's reduced tangent coordinates."""
    groups = [sorted(map(int, g)) for g in groups]
    flat = [b for g in groups for b in g]
    if len(flat) != len(set(flat)):
        raise ValueError(f"{what}: a bone appears in more than one group")
    owned = set(np.unique(m.coordinate_bones).tolist())
    missing = sorted(owned - set(flat))
    if missing:
        raise ValueError(f"{what}: bones {missing} with coordinates are in no group")
    if any(not owned.intersection(g) for g in groups):
        raise ValueError(f"{what}: every group must hold a bone with coordinates")
    return groups


def manifold_state(m: BoneSpheres) -> dict[str, np.ndarray]:
    """Arrays that describe a :class:`BoneSpheres`, for saving."""
    return {"manifold_reference": m.reference, "manifold_basis": m.basis_ref,
            "manifold_coords": m.coords}


def manifold_from_state(arrays, names) -> BoneSpheres:
    """Inverse of :func:`manifold_state`."""
    return BoneSpheres(np.asarray(arrays["manifold_reference"]), np.asarray(arrays["manifold_basis"]),
                       np.asarray(arrays["manifold_coords"]), names=tuple(names))


def has_parts(prior) -> bool:
    """Whether ``prior`` evaluates its factors locally (module docstring)."""
    return callable(getattr(prior, "log_prob_parts", None)) and callable(getattr(prior, "combine_parts", None))


def log_prob_parts(prior, poses, next_poses, bones=None, previous=None) -> np.ndarray:
    """``prior.log_prob_parts`` where it exists, else the whole density as one part:
    ``(N, C)`` (module docstring)."""
    second = getattr(prior, "order", 1) == 2
    if has_parts(prior):
        if second:
            return np.asarray(prior.log_prob_parts(poses, next_poses, bones, previous=previous), float)
        return np.asarray(prior.log_prob_parts(poses, next_poses, bones), float)
    if second:
        return np.asarray(prior.log_prob(poses, next_poses, previous=previous), float)[:, None]
    return np.asarray(prior.log_prob(poses, next_poses), float)[:, None]


def combine_parts(prior, parts: np.ndarray) -> np.ndarray:
    """``prior.combine_parts`` where it exists, else the one part: ``(N,)``."""
    return np.asarray(prior.combine_parts(parts), float) if has_parts(prior) else parts[:, 0]


class ProductOfFactors:
    """Mixin of priors whose density is one product of factors over bones: the local
    form's ``combine_parts`` is the single column (their ``log_prob_parts`` returns
    ``(N, 1)``)."""

    @staticmethod
    def combine_parts(parts: np.ndarray) -> np.ndarray:
        return parts[:, 0]


class HeavyTail:
    """Mixin of per-group mixture priors with a heavy tail in every group's factor.

    With ``tail_weight = w > 0`` every group's conditional becomes a mixture of two widths,

        p_g(v | x) = (1 - w) p_g(v | x; F) + w p_g(v | x; F W),

    ``F`` the prior's ``inflation`` and ``W`` its ``tail_inflation``: the fitted density
    almost everywhere, and a wider one for the rare step far from it.  A tracker whose
    particles have all lost a limb (heavy occlusion, a run of outliers) gets it back within
    a few frames instead of at the fitted velocities' pace, while the other bones keep the
    sharp prior: the mixture is per group, so the density stays a product of factors (the
    local form of the module docstring).  ``w = 0`` is the plain product.  The class sets
    ``tail_weight`` and ``tail_inflation`` in its ``__init__``.
    """

    def _widths(self) -> tuple[float, float, float]:
        """``(F, w, F W)``: the prior's inflation, the tail's weight and the wide
        component's inflation, each checked."""
        w = float(self.tail_weight)
        if not 0.0 <= w < 1.0:
            raise ValueError(f"tail_weight must be in [0, 1), got {self.tail_weight!r}")
        wide = float(self.tail_inflation)
        if not (np.isfinite(wide) and wide >= 1.0):
            raise ValueError(f"tail_inflation must be a finite number >= 1, got {self.tail_inflation!r}")
        f = checked_inflation(self.inflation)
        return f, w, f * wide

    @staticmethod
    def _tail_rows(n: int, w: float, rng: np.random.Generator) -> np.ndarray:
        """Indices of the ``n`` poses whose group is drawn from the wide component, each
        with probability ``w`` (none, and no draw from ``rng``, for ``w = 0``)."""
        return np.flatnonzero(rng.random(n) < w) if w > 0 else np.zeros(0, dtype=int)

    @staticmethod
    def _tailed(widths, f: float, w: float, wide: float) -> np.ndarray:
        """A group's log-density from ``widths(inflations)`` (its log-densities at those
        inflations, one row each): at ``F`` alone for ``w = 0``, else the mixture of ``F``
        and ``F W`` at weight ``w``."""
        if w == 0:
            return widths((f,))[0]
        narrow, broad = widths((f, wide))
        return np.logaddexp(narrow + np.log1p(-w), broad + np.log(w))
