"""Motion priors on the pose manifold: ``p(x_{t+1} | x_t)`` over bone directions.

Every prior follows :class:`MotionPrior` (:mod:`priors.base`): ``fit`` on consecutive
pose pairs, ``sample`` next poses, ``log_prob`` of a step; kinetrack's derive from
:class:`BasePrior`, which declares what the tracker reads of them (``order``,
``factor_bones``, ``manifold_``).  The public names below are imported when first used
(``from priors import FactoredGFMM``), so that ``import priors.manifold`` does not
compile the mixtures' loops:

* :class:`BoneSpheres` (:mod:`priors.manifold`): the pose manifold;
* :class:`GeodesicMixture` (:mod:`priors.gfmm`): EM with minimum message length on a
  Riemannian manifold;
* :class:`GFMMPrior` (:mod:`priors.kinematic`), :class:`FactoredGFMM`
  (:mod:`priors.factored`), :class:`GaussianDiffusion`, :class:`LocalDiffusion`
  (:mod:`priors.diffusion`), :class:`MomentumPrior` (:mod:`priors.momentum`),
  :class:`TangentGMMPrior` (:mod:`priors.tangent_gmm`): the priors;
* :func:`load_prior`, :func:`save_prior` (:mod:`priors.persist`): model files;
* :func:`register`, :func:`prior_class` (:mod:`priors.registry`): the class of each kind
  of model file.
"""
from __future__ import annotations

__all__ = ["MotionPrior", "BasePrior", "BoneSpheres", "GeodesicMixture", "GFMMPrior", "FactoredGFMM",
           "GaussianDiffusion", "LocalDiffusion", "MomentumPrior", "TangentGMMPrior", "load_prior", "save_prior",
           "register", "prior_class"]


def __getattr__(name: str):
    if name in ("MotionPrior", "BasePrior"):
        import priors.base as module
    elif name == "BoneSpheres":
        import priors.manifold as module
    elif name == "GeodesicMixture":
        import priors.gfmm as module
    elif name == "GFMMPrior":
        import priors.kinematic as module
    elif name == "FactoredGFMM":
        import priors.factored as module
    elif name in ("GaussianDiffusion", "LocalDiffusion"):
        import priors.diffusion as module
    elif name == "MomentumPrior":
        import priors.momentum as module
    elif name == "TangentGMMPrior":
        import priors.tangent_gmm as module
    elif name in ("load_prior", "save_prior"):
        import priors.persist as module
    elif name in ("register", "prior_class"):
        import priors.registry as module
    else:
        raise AttributeError(f"module 'priors' has no attribute {name!r}")
    return getattr(module, name)


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
