"""Figures for the motion priors: held-out log-likelihood, speed, fit time and memory.

    python benchmarks/priors.py                    # everything (about half an hour)
    python benchmarks/priors.py --only loglik      # leave-one-subject-out folds
    python benchmarks/priors.py --only loglik --products --train SUBJ ... --folds SUBJ ...
                                                   # + per-bone and per-limb products, given subjects
    python benchmarks/priors.py --only speed       # sampling, propagation, scoring
    python benchmarks/priors.py --only fit         # fit time and peak memory against N

Reads the shared corpus (``../shared/data/mocap`` or ``$KINETRACK_DATA``) at 30 Hz.

* **loglik** — train on every shared subject but one, test on the one left out, for
  several held-out subjects: mean log-likelihood per frame of global diffusion, local
  diffusion, the GFMM prior, and scikit-learn ``GaussianMixture`` on one tangent plane
  per bone (:class:`priors.tangent_gmm.TangentGMMPrior`; per-bone blocks with K = 20,
  and one full-covariance mixture with K = 50).  Needs the ``bench`` extra.  With
  ``--products``, also the products of geodesic mixtures the tracker compares
  (:class:`priors.factored.FactoredGFMM`: one per bone, one per limb, with the settings
  of ``kinetrack compare``) and scikit-learn's mixtures per limb; ``--train`` fits every
  fold on the subjects named instead of on all the others.
* **speed** — next poses per second from one conditioned pose (with the rate of drawing
  the standard normals alone, the bound), particle propagation with every particle
  conditioned on its own pose (K >= 100), and ``log_prob`` evaluations per second; for
  a model with the density defaults and one with the tracking commands' settings, both
  forced to 100 components.
* **fit** — fit time and peak resident memory of the GFMM on 5k, 10k, 20k and 40k pairs
  (each in a fresh process, so the memory figure is the fit's own); 40k pairs need the
  60 Hz corpus.

On this machine ``OPENBLAS_CORETYPE`` is set and slows numpy; this script leaves it
alone unless ``--fast-blas`` is given, which re-executes itself without it (and says so).
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from _common import corpus_root, reexec_without_coretype


def load(fps: float):
    from tracker.data.dataset import prepare
    from tracker.data.io import load_corpus

    seqs = load_corpus(corpus_root())
    return [prepare(s, fps) for s in seqs]


def pairs_of(prepared, subjects, include=True):
    from tracker.data.dataset import pose_pairs

    return pose_pairs([p for p in prepared if (p.subject in subjects) == include])


def fit_gfmm(pairs, seed=0, **kw):
    from priors.kinematic import GFMMPrior
    from tracker import body

    return GFMMPrior(body.fitted_pose_manifold, random_state=seed, **kw).fit(pairs.poses, pairs.next_poses)


def bench_loglik(args) -> dict:
    from priors.diffusion import GaussianDiffusion, LocalDiffusion
    from priors.tangent_gmm import TangentGMMPrior
    from tracker import body
    from tracker.loglik import score_prior

    prepared = load(30.0)
    subjects = sorted({p.subject for p in prepared})
    folds = args.folds or ["cmu_131", "hdm05_bd", "cmu_05"]
    unknown = sorted(set(args.train or []) - set(subjects))
    if unknown:
        raise SystemExit(f"--train: no subject {', '.join(unknown)} in the corpus")
    out = {}
    for held in folds:
        if held not in subjects:
            print(f"skip {held}: not in the corpus", flush=True)
            continue
        if args.train:
            if held in args.train:
                raise SystemExit(f"{held} is held out and in --train")
            tr = pairs_of(prepared, args.train)
        else:
            tr = pairs_of(prepared, [held], include=False)
        te = pairs_of(prepared, [held])
        print(f"\n== held out {held}: {len(tr.poses)} train pairs, {len(te.poses)} test pairs", flush=True)
        row = {}
        from priors.kinematic import GFMMPrior

        priors = {
            "global diffusion": lambda: GaussianDiffusion(body.fitted_pose_manifold),
            "local diffusion": lambda: LocalDiffusion(body.fitted_pose_manifold),
            "gfmm (block)": lambda: GFMMPrior(body.fitted_pose_manifold, max_components=args.max_components,
                                              random_state=0),
            "sklearn bone K=20": lambda: TangentGMMPrior(body.fitted_pose_manifold, 20, "bone"),
        }
        if args.products:
            from priors.factored import FactoredGFMM
            from tracker.presets import FACTORED_PARAMS, LIMB_PARAMS

            priors["gfmm per bone"] = lambda: FactoredGFMM(body.fitted_pose_manifold, random_state=0,
                                                           **FACTORED_PARAMS)
            priors["gfmm per limb"] = lambda: FactoredGFMM(body.fitted_pose_manifold, random_state=0,
                                                           **LIMB_PARAMS)
            priors["sklearn limb K=20"] = lambda: TangentGMMPrior(body.fitted_pose_manifold, 20,
                                                                  body.limb_groups())
        if held in args.full_folds:
            # one fold shows what full covariances do on held-out subjects
            priors["sklearn full K=50"] = lambda: TangentGMMPrior(body.fitted_pose_manifold, 50, "full")
        for name, make in priors.items():
            t0 = time.perf_counter()
            p = make().fit(tr.poses, tr.next_poses)
            secs = time.perf_counter() - t0
            trn, tst = float(np.mean(score_prior(p, tr))), float(np.mean(score_prior(p, te)))
            k = getattr(p, "n_components_", None)
            row[name] = {"train": trn, "test": tst, "k": k, "seconds": secs}
            print(f"  {name:<20} train {trn:8.2f}  test {tst:8.2f}  K {k if k else '-':>4}  fit {secs:6.1f} s",
                  flush=True)
        g = row["global diffusion"]["test"]
        for name in ["gfmm (block)"] + (["gfmm per bone", "gfmm per limb"] if args.products else []):
            t = row[name]["test"]
            print(f"  {name}: {t - g:+.2f} nats/frame over global diffusion, "
                  f"{t - row['local diffusion']['test']:+.2f} over local, "
                  f"{t - row['sklearn bone K=20']['test']:+.2f} over sklearn bone K=20", flush=True)
        out[held] = row
    return out


def _rate(fn, n_items: int, repeat: int = 5) -> float:
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return n_items / best


def bench_speed(args) -> dict:
    prepared = load(30.0)
    pairs = pairs_of(prepared, [], include=False)
    rng = np.random.default_rng(0)
    sub = rng.choice(len(pairs.poses), min(8000, len(pairs.poses)), replace=False)
    from tracker.data.dataset import PairSet

    ps = PairSet(pairs.poses[sub], pairs.next_poses[sub], pairs.sequence[sub], 0)
    print(f"compiled loops: {_threads()} threads (NUMBA_NUM_THREADS); the one-pose sampler is serial")
    out = {"threads": _threads()}
    # the density default, and the sharper model the tracking commands fit
    for name, kw in (("density default (Ledoit-Wolf, floor 1e-2)", {}),
                     ("tracking default (no shrinkage, floor 1e-6)", {"shrinkage": None, "reg_covar": 1e-6})):
        t0 = time.perf_counter()
        prior = fit_gfmm(ps, max_components=120,
                         mixture_params={"min_components": 100, "max_iter": 30, "n_stall": 1}, **kw)
        print(f"\n-- {name}: K = {prior.n_components_} components, fitted on {len(sub)} pairs "
              f"in {time.perf_counter() - t0:.0f} s", flush=True)
        out[name] = _speed_of(prior, pairs, rng)
    return out


def _speed_of(prior, pairs, rng) -> dict:
    pose = pairs.poses[123]
    cm = prior.condition(pose)
    n = 1_000_000
    r_sample = _rate(lambda: cm.sample(n, rng), n, 3)
    r_normal = _rate(lambda: rng.standard_normal((n, prior.manifold_.dim)), n, 3)
    print(f"one conditioned pose: {r_sample:,.0f} next poses/s; standard normals alone "
          f"{r_normal:,.0f} draws of {prior.manifold_.dim}/s (bound); ratio {r_sample / r_normal:.2f}")
    t0 = time.perf_counter()
    for _ in range(20):
        prior.condition(pose)
    cond_ms = (time.perf_counter() - t0) / 20 * 1e3
    print(f"conditioning on one pose: {cond_ms:.2f} ms (K = {prior.n_components_})")
    parts = pairs.poses[rng.choice(len(pairs.poses), 1000)]
    nxt = prior.sample(parts, rng)
    r_prop = _rate(lambda: prior.sample(parts, rng), 1000, 10)
    r_score = _rate(lambda: prior.log_prob(parts, nxt), 1000, 10)
    r_pruned = _rate(lambda: prior.log_prob(parts, nxt, prune=True), 1000, 10)
    many = cm.sample(100_000, rng)
    r_score1 = _rate(lambda: cm.log_prob(many), len(many), 5)
    print(f"propagation, each of 1,000 particles on its own pose: {1000 / r_prop * 1e3:.2f} ms "
          f"per 1,000 ({r_prop:,.0f} particles/s)")
    print(f"scoring, each pair on its own pose (GFMMPrior.log_prob): {r_score:,.0f} log_prob evaluations/s "
          f"(every component), {r_pruned:,.0f}/s (prune=True)")
    print(f"scoring next poses of one conditioned pose (ConditionalMixture.log_prob, all {prior.n_components_} "
          f"components): {r_score1:,.0f} log_prob evaluations/s")
    return dict(n_components=prior.n_components_, sample_per_s=r_sample, normals_per_s=r_normal,
                conditioning_ms=cond_ms, propagate_ms_per_1000=1000 / r_prop * 1e3, log_prob_per_s=r_score,
                log_prob_pruned_per_s=r_pruned, one_pose_log_prob_per_s=r_score1)


def _threads() -> int:
    import numba

    return int(numba.get_num_threads())


def _fit_one(n: int, fps: float) -> None:
    """Child process: fit on n pairs, print JSON with seconds and peak RSS."""
    prepared = load(fps)
    pairs = pairs_of(prepared, [], include=False)
    if n > len(pairs.poses):
        print(json.dumps({"n": n, "error": f"only {len(pairs.poses)} pairs at {fps} Hz"}))
        return
    from tracker.data.dataset import PairSet

    idx = np.random.default_rng(0).choice(len(pairs.poses), n, replace=False)
    ps = PairSet(pairs.poses[idx], pairs.next_poses[idx], pairs.sequence[idx], 0)
    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.perf_counter()
    prior = fit_gfmm(ps)
    secs = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(json.dumps({"n": n, "fps": fps, "seconds": secs, "peak_rss_mb": peak / 1024,
                      "rss_before_fit_mb": base / 1024, "k": prior.n_components_}))


def bench_fit(args) -> list:
    out = []
    for n in args.sizes:
        fps = 30.0 if n <= 20000 else 60.0
        cmd = [sys.executable, __file__, "--fit-one", str(n), "--fit-fps", str(fps)]
        res = subprocess.run(cmd, capture_output=True, text=True, env=os.environ.copy())
        line = (res.stdout.strip().splitlines() or ["{}"])[-1]
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            rec = {"n": n, "error": res.stderr[-500:]}
        out.append(rec)
        if "error" in rec:
            print(f"N = {n:>6}: {rec['error']}", flush=True)
        else:
            print(f"N = {n:>6} ({fps:g} Hz): fit {rec['seconds']:7.1f} s, peak RSS {rec['peak_rss_mb']:7.0f} MB "
                  f"(before fit {rec['rss_before_fit_mb']:.0f} MB), K = {rec['k']}", flush=True)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", choices=["loglik", "speed", "fit"], action="append")
    ap.add_argument("--folds", nargs="+", default=None)
    ap.add_argument("--full-folds", nargs="*", default=["cmu_131"],
                    help="folds that also fit scikit-learn's full-covariance K=50 mixture (slow)")
    ap.add_argument("--max-components", type=int, default=40)
    ap.add_argument("--products", action="store_true",
                    help="loglik: also the per-bone and per-limb products of geodesic mixtures, "
                         "and scikit-learn's mixtures per limb")
    ap.add_argument("--train", nargs="+", default=None,
                    help="loglik: fit every fold on these subjects (default: all but the held-out one)")
    ap.add_argument("--sizes", type=int, nargs="+", default=[5000, 10000, 20000, 40000])
    ap.add_argument("--json", default=None)
    ap.add_argument("--fast-blas", action="store_true", help="re-run without OPENBLAS_CORETYPE")
    ap.add_argument("--fit-one", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--fit-fps", type=float, default=30.0, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.fit_one is not None:
        _fit_one(args.fit_one, args.fit_fps)
        return
    if args.fast_blas:
        reexec_without_coretype(__file__)
    corpus_root()
    parts = args.only or ["loglik", "speed", "fit"]
    results = {}
    if "speed" in parts:
        print("== speed", flush=True)
        results["speed"] = bench_speed(args)
    if "fit" in parts:
        print("\n== fit time and peak memory", flush=True)
        results["fit"] = bench_fit(args)
    if "loglik" in parts:
        print("\n== held-out log-likelihood per frame (30 Hz)", flush=True)
        results["loglik"] = bench_loglik(args)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2, default=float))


if __name__ == "__main__":
    main()
