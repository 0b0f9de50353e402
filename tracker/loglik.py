"""Fitting priors by name and scoring them: the paper's log-likelihood table.

Simo-Serra et al. (MVA 2015, Table 2) compare priors by the mean log-likelihood per frame
of held-out motion, ``mean_t log p(x_{t+1} | x_t)``, with every density over the same
velocity coordinates (see :mod:`priors.base`).  :func:`loglik_table` reproduces that
protocol on any recordings.  A kind ending in ``+momentum`` is the second-order prior
(:class:`priors.momentum.MomentumPrior`, default fallback weight) on the named prior,
scored as ``log p(x_{t+1} | x_t, x_{t-1})``; with one in the table every prior is fitted
and scored on the steps of pose triples (each recording's first step left out), so the
columns stay comparable.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable, Sequence as Seq

import numpy as np

from priors.diffusion import GaussianDiffusion, LocalDiffusion
from priors.kinematic import GFMMPrior
from tracker import body
from tracker.data.dataset import PairSet, Prepared, TripleSet, pose_pairs, pose_triples

__all__ = ["PRIOR_KINDS", "MOMENTUM", "make_prior", "fit_named", "score_prior", "loglik_table",
           "format_table"]

PRIOR_KINDS = ("diffusion", "local", "gfmm")
MOMENTUM = "+momentum"
METHOD_NAMES = {"diffusion": "Global diffusion", "local": "Local diffusion", "gfmm": "GFMM prior"}


def make_prior(kind: str, fps: float | None = None, subsample: float = 1.0,
               max_components: int | None | str = "default", covariance: str = "block",
               seed: int | None = 0, verbose: int = 0, **gfmm_params):
    """An unfitted prior of the given kind on the body model's pose manifold.

    ``max_components="default"`` keeps :class:`GFMMPrior`'s default start; ``None``
    asks for the mixture's data-size default; ``reg_covar=None`` keeps the default floor.
    """
    if kind == "diffusion":
        return GaussianDiffusion(body.fitted_pose_manifold)
    if kind == "local":
        return LocalDiffusion(body.fitted_pose_manifold)
    if kind == "gfmm":
        if max_components != "default":
            gfmm_params["max_components"] = max_components
        if "reg_covar" in gfmm_params and gfmm_params["reg_covar"] is None:
            del gfmm_params["reg_covar"]
        return GFMMPrior(body.fitted_pose_manifold,
                         covariance=covariance, subsample=subsample, fps=fps,
                         random_state=seed, verbose=verbose, **gfmm_params)
    raise ValueError(f"unknown prior {kind!r}; choose from {PRIOR_KINDS}")


def fit_named(kind: str, data: PairSet | TripleSet, make_base: Callable, reset: float | str = 0.25):
    """Fit the prior named ``kind`` on ``data``: ``make_base(kind)`` on its pairs, or, for a
    name ending in :data:`MOMENTUM`, a :class:`priors.momentum.MomentumPrior` with fallback
    weight ``reset`` on ``make_base(base name)``, fitted on its triples."""
    base = kind.removesuffix(MOMENTUM)
    if base == kind:
        return make_base(kind).fit(data.poses, data.next_poses)
    from priors.momentum import MomentumPrior

    return MomentumPrior(make_base(base), reset=reset).fit(data.poses, data.next_poses, data.previous_poses)


def score_prior(prior, pairs: PairSet | TripleSet, chunk: int = 4000) -> np.ndarray:
    """``log p(x_{t+1} | x_t)`` of every pair, in chunks to bound memory: ``(M,)``; a
    second-order prior (``order == 2``) scores triples, ``log p(x_{t+1} | x_t, x_{t-1})``."""
    second = getattr(prior, "order", 1) == 2
    if second and not hasattr(pairs, "previous_poses"):
        raise ValueError("a second-order prior scores pose triples, not pairs")
    out = np.empty(len(pairs.poses))
    for i in range(0, len(out), chunk):
        s = slice(i, i + chunk)
        extra = {"previous": pairs.previous_poses[s]} if second else {}
        out[s] = prior.log_prob(pairs.poses[s], pairs.next_poses[s], **extra)
    return out


@dataclass
class TableRow:
    method: str
    kind: str
    n_train: int
    n_test: int
    train_loglik: float
    test_loglik: float
    n_clusters: int | None
    fit_seconds: float

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def loglik_table(
    train: Seq[Prepared],
    test: Seq[Prepared],
    kinds: Seq[str] = PRIOR_KINDS,
    fps: float | None = None,
    subsample: float = 1.0,
    max_components: int | None | str = "default",
    covariance: str = "block",
    seed: int | None = 0,
    verbose: int = 0,
    log: Callable[[str], None] | None = None,
    **gfmm_params,
) -> tuple[list[TableRow], dict, dict]:
    """Fit every prior on ``train`` and score it on ``train`` and ``test``.

    Returns
    -------
    rows : list of TableRow
    priors : dict
        The fitted priors by kind.
    info : dict
        ``dropped_train`` and ``dropped_test``: pairs dropped as implausible steps.
    """
    for kind in kinds:                       # every name before any work
        if kind.removesuffix(MOMENTUM) not in PRIOR_KINDS:
            raise ValueError(f"unknown prior {kind!r}; choose from {PRIOR_KINDS}, each optionally "
                             f"with {MOMENTUM!r}")
    second = any(k.endswith(MOMENTUM) for k in kinds)
    tr, te = (pose_triples(train), pose_triples(test)) if second else (pose_pairs(train), pose_pairs(test))
    rows, priors = [], {}
    params = dict(fps=fps, subsample=subsample, max_components=max_components, covariance=covariance,
                  seed=seed, verbose=verbose, **gfmm_params)
    for kind in kinds:
        base = kind.removesuffix(MOMENTUM)
        if log:
            log(f"fitting {METHOD_NAMES.get(base, base)}{' with momentum' if base != kind else ''} "
                f"on {len(tr.poses)} {'triples' if second else 'pairs'}")
        t0 = time.perf_counter()
        prior = fit_named(kind, tr, lambda name: make_prior(name, **params))
        secs = time.perf_counter() - t0
        priors[kind] = prior
        n_train = getattr(prior, "n_train_", len(tr.poses))
        rows.append(TableRow(
            method=METHOD_NAMES.get(base, base) + (" + momentum" if base != kind else ""), kind=kind,
            n_train=int(n_train), n_test=len(te.poses),
            train_loglik=float(np.mean(score_prior(prior, tr))),
            test_loglik=float(np.mean(score_prior(prior, te))),
            n_clusters=getattr(getattr(prior, "first_", prior), "n_components_", None), fit_seconds=secs,
        ))
    return rows, priors, {"dropped_train": tr.n_dropped, "dropped_test": te.n_dropped}


def format_table(rows: Seq[TableRow]) -> str:
    """Rows as a markdown table like Table 2 of the paper."""
    head = ("| Method | Training samples | Test samples | Train log-lik/frame | Test log-lik/frame "
            "| Clusters | Fit time (s) |")
    sep = "|---|---:|---:|---:|---:|---:|---:|"
    lines = [head, sep]
    for r in rows:
        k = "-" if r.n_clusters is None else str(r.n_clusters)
        lines.append(f"| {r.method} | {r.n_train} | {r.n_test} | {r.train_loglik:.2f} | "
                     f"{r.test_loglik:.2f} | {k} | {r.fit_seconds:.1f} |")
    return "\n".join(lines)
