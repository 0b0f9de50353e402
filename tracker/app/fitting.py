"""Recordings and priors for the ``kinetrack`` commands: the recordings of ``--data``
(or the built-in procedural motions), and the priors by name fitted on them, with their
tail and width.

The tracking commands (``track``, ``compare``, ``demo``) fit the sharper whole-body GFMM
(``tracking=True``: :data:`tracker.presets.TRACKING_REG_COVAR`, no shrinkage); ``fit`` and
``loglik`` the one of best held-out density.  The priors by name and their settings are
those of :mod:`tracker.presets`.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

from tracker import presets
from tracker.app.console import info

__all__ = ["takes_tail", "load_recordings", "prepared", "named_prior", "fit_named_prior", "inflate", "check_tail",
           "describe_provenance"]


def load_recordings(data: str | None, subjects: Iterable[str] | None = None, fps: float = 30.0,
                    seconds: float = 8.0, progress: bool = True) -> list:
    """Recordings of ``subjects`` (all when ``None``) from the corpus folder ``data``, or
    from the built-in procedural corpus (``seconds`` per recording) when ``data`` is ``None``.

    Raises
    ------
    FileNotFoundError
        ``data`` does not exist.
    """
    if data is None:
        from tracker.data.synthetic import make_corpus

        info("no --data: the built-in procedural motions (synth_00 ... synth_05), not real motion capture")
        seqs = make_corpus(seconds=seconds, fps=fps)
    else:
        from tracker.data.io import load_corpus

        root = Path(data)
        if not root.exists():
            raise FileNotFoundError(f"--data {data}: no such directory")
        seqs = load_corpus(root, subjects=None, progress=progress)
    from tracker.data.dataset import select_subjects

    return select_subjects(seqs, subjects)


def prepared(seqs: Sequence, fps: float, progress: bool = True) -> list:
    """The recordings prepared at ``fps`` (:func:`tracker.data.dataset.prepare`), with a
    progress bar for more than 20."""
    from tracker.data.dataset import prepare
    from tracker.progress import progress as bar

    return [prepare(s, fps) for s in (bar(seqs, "preparing", unit="recording") if progress and len(seqs) > 20
                                      else seqs)]


def named_prior(kind: str, fit: Any, tracking: bool = True):
    """An unfitted first-order prior by name.

    Parameters
    ----------
    kind : str
        ``diffusion``, ``local`` or ``gfmm`` (:func:`tracker.loglik.make_prior`);
        ``factored`` or ``limbs`` (one geodesic mixture per bone or per limb,
        :data:`tracker.presets.FACTORED_PARAMS`, :data:`tracker.presets.LIMB_PARAMS`);
        ``sklearn`` or ``sklearn-limbs`` (the tangent-plane baseline per bone or limb).
    fit : FitOptions or argparse.Namespace
        ``fps``, ``seed``, ``max_components``, ``subsample``, ``covariance``,
        ``reg_covar`` (:class:`tracker.app.options.FitOptions`).
    tracking : bool
        The tracking commands' GFMM (:meth:`tracker.app.options.FitOptions.gfmm_options`).
    """
    from tracker import body
    from tracker.app.options import FitOptions
    from tracker.loglik import make_prior

    if not isinstance(fit, FitOptions):
        fit = FitOptions.from_args(fit)
    if kind in ("factored", "limbs"):
        from priors.factored import FactoredGFMM

        params = dict(presets.FACTORED_PARAMS if kind == "factored" else presets.LIMB_PARAMS)
        if fit.max_components is not None:
            params["max_components"] = fit.max_components        # per group
        return FactoredGFMM(body.fitted_pose_manifold, random_state=fit.seed, fps=fit.fps, **params)
    if kind in ("sklearn", "sklearn-limbs"):
        from priors.tangent_gmm import TangentGMMPrior

        return TangentGMMPrior(body.fitted_pose_manifold, n_components=20,
                               structure="bone" if kind == "sklearn" else body.limb_groups(),
                               random_state=fit.seed, fps=fit.fps)
    return make_prior(kind, **fit.gfmm_options(tracking), verbose=1 if kind == "gfmm" else 0)


def fit_named_prior(kind: str, train: Sequence, fit: Any, log: Callable[[str], None] = info, *,
                    reset: float | str = 0.25, tracking: bool = True):
    """A prior by name fitted on prepared recordings.

    On their pose pairs, or, for a name ending in ``+momentum``, as a
    :class:`priors.momentum.MomentumPrior` with first-order weight ``reset`` on their pose
    triples, the named prior its base (:func:`tracker.loglik.fit_named`); ``fit`` and
    ``tracking`` as :func:`named_prior`.  ``log`` reports what is fitted on how much.
    """
    from tracker.data.dataset import pose_pairs, pose_triples
    from tracker.loglik import MOMENTUM, fit_named

    if kind.endswith(MOMENTUM):
        data = pose_triples(train)
        what = f"{kind.removesuffix(MOMENTUM)} with momentum on {len(data.poses)} pose triples"
    else:
        data = pose_pairs(train)
        what = f"{kind} on {len(data.poses)} pose pairs"
    log(f"fitting {what}" + (f" ({data.n_dropped} implausible steps dropped)" if data.n_dropped else ""))
    return fit_named(kind, data, lambda name: named_prior(name, fit, tracking), reset)


def inflate(priors: Iterable, width: Any) -> None:
    """Set the inflation of ``width`` (when not ``None``) on every prior, and its tail on
    every part of them with a heavy tail (the products of mixtures, alone or as both
    components of momentum).

    Parameters
    ----------
    priors : iterable of priors
    width : Preset, PriorOptions or argparse.Namespace
        Its ``tail`` and ``inflation``.

    Raises
    ------
    ValueError
        A tail and no prior holding one (a model file of another kind).
    """
    from priors.base import checked_inflation

    priors = list(priors)
    if getattr(width, "inflation", None) is not None:
        f = checked_inflation(width.inflation)
        for p in priors:
            p.inflation = f
    w = getattr(width, "tail", None)
    if w is not None:
        if not any(takes_tail(p) for p in priors):
            raise ValueError(f"--tail: {presets._TAIL_OWNERS}, and no prior here is one")
        for p in priors:
            for part in _tail_parts(p):
                part.tail_weight = w


def _tail_parts(prior) -> list:
    """The prior and the parts of a second-order one that hold a heavy tail."""
    return [part for part in (prior, getattr(prior, "residual_", None), getattr(prior, "first_", None))
            if hasattr(part, "tail_weight")]


def takes_tail(prior) -> bool:
    """Whether ``prior`` (or a part of a second-order one) has a heavy tail to set."""
    return bool(_tail_parts(prior))


def check_tail(tail: float | None, kinds: Sequence[str]) -> None:
    """``--tail``: a weight in [0, 1), for priors of which one at least holds a per-bone
    mixture (a model file counts: its kind is known once loaded).

    Raises
    ------
    ValueError
        Otherwise, naming the option.
    """
    if tail is None:
        return
    if not 0.0 <= tail < 1.0:
        raise ValueError(f"--tail must be in [0, 1), got {tail}")
    if not any(k.removesuffix(presets.MOMENTUM) in presets.TAILED or k.endswith(".npz") for k in kinds):
        raise ValueError(f"--tail: {presets._TAIL_OWNERS}, not {', '.join(kinds)}")


def describe_provenance(prov: dict | None) -> str:
    """One line: what a shipped prior was fitted on (its provenance)."""
    if not prov:
        return "no provenance recorded"
    return (f"{prov.get('prior')} fitted on {len(prov.get('subjects', []))} CMU subjects, "
            f"{prov.get('pairs')} pose pairs at {prov.get('fps'):g} frames/s, kinetrack {prov.get('kinetrack')}")
