"""Held-out log-likelihood of second-order priors against their first-order bases.

    python benchmarks/second_order.py                 # three leave-one-subject-out folds
    python benchmarks/second_order.py --folds cmu_131 --priors local,sklearn

Reads the shared corpus (``../shared/data/mocap`` or ``$KINETRACK_DATA``) at 30 Hz.  For
each fold it trains on every other subject's pose triples and scores the held-out
subject's triples with

* the first-order prior, ``log p(x_{t+1} | x_t)`` (the
  :class:`priors.momentum.MomentumPrior`'s own first-order component: the base prior
  fitted on the same steps);
* the second-order prior, ``log p(x_{t+1} | x_t, x_{t-1})``, at its default fallback
  weight (0.25) and at the maximum-likelihood weight on the training triples.

Every number is a density of the same velocity coordinates on the same triples, so the
columns compare directly (nats per frame, higher is better).
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np

from _common import corpus_root


def _make(kind: str):
    from priors.kinematic import GFMMPrior
    from priors.diffusion import LocalDiffusion
    from priors.tangent_gmm import TangentGMMPrior
    from tracker import body

    if kind == "local":
        return LocalDiffusion(body.fitted_pose_manifold)
    if kind == "sklearn":
        return TangentGMMPrior(body.fitted_pose_manifold, 20, "bone", random_state=0)
    if kind == "gfmm":
        return GFMMPrior(body.fitted_pose_manifold, random_state=0)
    raise ValueError(f"unknown prior {kind!r}")


NAMES = {"local": "local diffusion", "sklearn": "scikit-learn per-bone K=20", "gfmm": "GFMM (block)"}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--folds", nargs="+", default=["cmu_131", "hdm05_bd", "cmu_05"])
    ap.add_argument("--priors", default="local,sklearn,gfmm")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()

    from priors.momentum import MomentumPrior, fit_mixing_weight
    from tracker.data.dataset import pose_triples, prepare
    from tracker.data.io import load_corpus

    prepared = [prepare(s, 30.0) for s in load_corpus(corpus_root())]
    subjects = {p.subject for p in prepared}
    out = {}
    for held in args.folds:
        if held not in subjects:
            print(f"skip {held}: not in the corpus", flush=True)
            continue
        tr = pose_triples([p for p in prepared if p.subject != held])
        te = pose_triples([p for p in prepared if p.subject == held])
        print(f"\n== held out {held}: {len(tr.poses)} train triples, {len(te.poses)} test triples", flush=True)
        print(f"  {'prior':<28} {'first order':>11} {'momentum e=0.25':>16} {'fitted e':>9} {'momentum fitted e':>18}"
              f" {'damping':>12} {'fit':>7}", flush=True)
        row = {}
        for kind in args.priors.split(","):
            t0 = time.perf_counter()
            p = MomentumPrior(_make(kind)).fit(tr.poses, tr.next_poses, tr.previous_poses)
            secs = time.perf_counter() - t0
            lm, lf = p.component_log_probs(te.poses, te.next_poses, te.previous_poses)
            e_fit = fit_mixing_weight(*p.component_log_probs(tr.poses, tr.next_poses, tr.previous_poses))
            mix = {e: float(np.mean(np.logaddexp(lm + np.log1p(-e), lf + np.log(e)))) for e in (0.25, e_fit)}
            row[kind] = {"first_order": float(np.mean(lf)), "momentum_default": mix[0.25],
                         "reset_fitted": e_fit, "momentum_fitted": mix[e_fit],
                         "damping_min": float(p.damping_.min()), "damping_max": float(p.damping_.max()),
                         "fit_seconds": secs}
            print(f"  {NAMES[kind]:<28} {np.mean(lf):11.2f} {mix[0.25]:16.2f} {e_fit:9.3f} {mix[e_fit]:18.2f}"
                  f" {p.damping_.min():5.2f}-{p.damping_.max():4.2f} {secs:6.0f}s", flush=True)
        out[held] = row
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
