"""Held-out log-likelihood of the geodesic-mixture priors over several fit seeds: the
check that a change to the fit returns the same models to within EM noise.

The protocol of ``benchmarks/priors.py --only loglik --products``: for each held-out
subject, train on every other shared subject at 30 Hz and score the held-out one (mean
log-likelihood per frame of ``p(x_{t+1} | x_t)``, :func:`tracker.loglik.score_prior`);
the whole-body GFMM with ``max_components=40``, the per-bone and per-limb products with
the settings of ``kinetrack compare`` (``tracker.presets.FACTORED_PARAMS``,
``LIMB_PARAMS``).  One JSON line per fit (fold, kind, seed, K, train and test nats per
frame, the whole-body GFMM's final message length, CPU and wall seconds), then the mean
over seeds per fold and kind.

    python benchmarks/loglik_seeds.py                                  # cmu_131, hdm05_bd; seeds 0 1 2
    python benchmarks/loglik_seeds.py --folds cmu_131 --kinds limbs --seeds 0
"""
from __future__ import annotations

import argparse
import json
import time
import warnings
from collections import defaultdict

import numpy as np

from _common import corpus_root


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--folds", nargs="+", default=["cmu_131", "hdm05_bd"], help="held-out subjects")
    ap.add_argument("--kinds", nargs="+", default=["gfmm", "limbs", "bone"], choices=["gfmm", "limbs", "bone"])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    a = ap.parse_args()
    from priors.factored import FactoredGFMM
    from priors.kinematic import GFMMPrior
    from tracker import body
    from tracker.data.dataset import pose_pairs, prepare
    from tracker.data.io import load_corpus
    from tracker.loglik import score_prior
    from tracker.presets import FACTORED_PARAMS, LIMB_PARAMS

    make = {"gfmm": lambda s: GFMMPrior(body.fitted_pose_manifold, max_components=40, random_state=s),
            "bone": lambda s: FactoredGFMM(body.fitted_pose_manifold, random_state=s, **FACTORED_PARAMS),
            "limbs": lambda s: FactoredGFMM(body.fitted_pose_manifold, random_state=s, **LIMB_PARAMS)}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # truncated last frames are reported by the loader
        prep = [prepare(s, 30.0) for s in load_corpus(corpus_root())]
    tests = defaultdict(list)
    for seed in a.seeds:
        for held in a.folds:
            tr = pose_pairs([p for p in prep if p.subject != held])
            te = pose_pairs([p for p in prep if p.subject == held])
            for kind in a.kinds:
                c, t = time.process_time(), time.perf_counter()
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")  # EM's convergence notes
                    pr = make[kind](seed).fit(tr.poses, tr.next_poses)
                cpu, wall = time.process_time() - c, time.perf_counter() - t
                test = float(np.mean(score_prior(pr, te)))
                tests[held, kind].append(test)
                mixture = getattr(pr, "mixture_", None)      # the whole-body GFMM's: its MML objective
                extra = {} if mixture is None else {"message_length": round(float(mixture.message_length_), 1)}
                print(json.dumps({"fold": held, "kind": kind, "seed": seed, "K": pr.n_components_,
                                  "train": round(float(np.mean(score_prior(pr, tr))), 3), "test": round(test, 3),
                                  **extra, "cpu": round(cpu, 1), "wall": round(wall, 1)}), flush=True)
    print(f"{'fold':<10} {'kind':<6} {'seeds':>5} {'test mean':>10} {'spread':>7}")
    for (held, kind), v in tests.items():
        print(f"{held:<10} {kind:<6} {len(v):>5} {np.mean(v):>10.2f} {np.ptp(v):>7.2f}")


if __name__ == "__main__":
    main()
