"""Tracking figures: frames per second, where the time goes, and particle efficiency.

    python benchmarks/tracking.py [--particles 1000] [--frames 150] [--components 100] [--momentum] [--moves 2]

Fits a GFMM prior with at least ``--components`` components on the shared corpus (all
subjects but ``--test-subject``, 30 Hz; the tracking commands' settings: no shrinkage,
covariance floor 1e-6), then tracks the first ``--frames`` frames of
one held-out recording with 4 cameras (5 px noise, the ``multiview`` scenario), the true
root given:

* **speed** — frames per second of the whole filter, and milliseconds per frame of each
  stage (prior sampling, forward kinematics, likelihood, resampling) measured on their own;
  with ``--momentum`` also of the second-order prior on that GFMM
  (:class:`priors.momentum.MomentumPrior`, both components fitted with the same settings
  on the same pairs' triples);
* **efficiency** — ESS/N after weighting and MPJPE of the plain bootstrap filter, of
  the annealed filter with 1, 2 and 3 layers, and of partitioned sampling (ESS per group
  of bones, see :mod:`tracker.filter.particle`), for global diffusion and the GFMM; with
  ``--moves M`` also of both proposals followed by ``M`` Metropolis-Hastings sweeps
  (resample-move), with their acceptance rates.

``--fast-blas`` re-runs the script with ``OPENBLAS_CORETYPE`` unset (it says so); the
default leaves the environment as it is.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from _common import corpus_root, reexec_without_coretype


def best_ms(fn, repeat=20) -> float:
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--particles", type=int, default=1000)
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--components", type=int, default=100)
    ap.add_argument("--train-pairs", type=int, default=8000)
    ap.add_argument("--test-subject", default="cmu_131")
    ap.add_argument("--momentum", action="store_true", help="also time the second-order GFMM")
    ap.add_argument("--moves", type=int, default=0,
                    help="also measure both proposals with this many Metropolis-Hastings sweeps per frame")
    ap.add_argument("--fast-blas", action="store_true")
    args = ap.parse_args()
    if args.fast_blas:
        reexec_without_coretype(__file__)
    corpus_root()

    from priors.diffusion import GaussianDiffusion
    from priors.kinematic import GFMMPrior
    from tracker import body
    from tracker.filter import resampling
    from tracker.data.dataset import PairSet, pose_pairs, prepare
    from tracker.data.io import load_corpus
    from tracker.data.simulation import SCENARIOS, capture_rig, centred, detector_noise
    from tracker.pipeline import track_prepared
    from observations.keypoints import KeypointLikelihood, simulate

    seqs = load_corpus(corpus_root())
    prepared = [prepare(s, 30.0) for s in seqs]
    train = [p for p in prepared if p.subject != args.test_subject]
    test = next(p for p in prepared if p.subject == args.test_subject)
    pairs = pose_pairs(train)
    rng = np.random.default_rng(0)
    idx = rng.choice(len(pairs.poses), min(args.train_pairs, len(pairs.poses)), replace=False)
    sub = PairSet(pairs.poses[idx], pairs.next_poses[idx], pairs.sequence[idx], 0)
    t0 = time.perf_counter()

    def forced_gfmm():
        # the settings the tracking commands fit with (no shrinkage, floor 1e-6), forced to K components
        return GFMMPrior(body.fitted_pose_manifold, max_components=args.components + 20, random_state=0,
                         shrinkage=None, reg_covar=1e-6,
                         mixture_params={"min_components": args.components, "n_stall": 1})

    gfmm = forced_gfmm().fit(sub.poses, sub.next_poses)
    print(f"GFMM: K = {gfmm.n_components_} components on {len(idx)} pairs, fitted in "
          f"{time.perf_counter() - t0:.0f} s", flush=True)
    momentum = None
    if args.momentum:
        from priors.momentum import MomentumPrior
        from tracker.data.dataset import pose_triples

        triples = pose_triples(train)
        keep = np.random.default_rng(0).choice(len(triples.poses), min(args.train_pairs, len(triples.poses)),
                                               replace=False)
        t0 = time.perf_counter()
        momentum = MomentumPrior(forced_gfmm()).fit(triples.poses[keep], triples.next_poses[keep],
                                                    triples.previous_poses[keep])
        print(f"second-order GFMM: K = {momentum.residual_.n_components_} (residual) and "
              f"{momentum.first_.n_components_} (first order) on {len(keep)} triples, fitted in "
              f"{time.perf_counter() - t0:.0f} s", flush=True)
    diffusion = GaussianDiffusion(body.fitted_pose_manifold).fit(pairs.poses, pairs.next_poses)

    sc = SCENARIOS["multiview"]
    n = args.particles
    print(f"\n== speed: {test.name}, {args.frames} frames, {n} particles, 4 cameras, GFMM K = {gfmm.n_components_}")
    for name, prior in (("", gfmm), ("second order, ", momentum)):
        if prior is None:
            continue
        for proposal in ("bootstrap", "partitioned"):
            _, s = track_prepared(test, prior, sc, n, seed=0, max_frames=args.frames, proposal=proposal)
            print(f"  whole filter, {name}{proposal:<11}: {s['fps']:.1f} frames/s (MPJPE {s['mpjpe_mm']:.1f} mm)")
    prep = centred(test, args.frames)
    rig = capture_rig(4)
    noise = detector_noise(sc)
    kp = simulate(prep.positions[: args.frames], rig, noise, np.random.default_rng(1))
    lik = KeypointLikelihood.from_noise(rig, noise)
    model = body.BodyModel(prep.lengths)
    dirs = np.repeat(prep.directions[:1], n, axis=0)
    dirs = gfmm.sample(dirs, rng)
    rot = np.repeat(prep.rotation[:1], n, axis=0)
    tr = np.repeat(prep.translation[:1], n, axis=0)
    joints = model.joints(rot, tr, dirs)
    w = np.full(n, 1.0 / n)
    stages = {
        "prior sample (GFMM)": lambda: gfmm.sample(dirs, rng),
        "prior sample (diffusion)": lambda: diffusion.sample(dirs, rng),
        "forward kinematics": lambda: model.joints(rot, tr, dirs),
        "likelihood": lambda: lik.log_likelihood(joints, kp.uv[:, 1], kp.visible[:, 1]),
        "systematic resampling": lambda: resampling.resample(w, rng, "systematic"),
    }
    if momentum is not None:
        before = np.repeat(prep.directions[:1], n, axis=0)
        stages["prior sample (second-order GFMM)"] = lambda: momentum.sample(dirs, rng, previous=before)
    for name, fn in stages.items():
        print(f"  {name:<33} {best_ms(fn):7.2f} ms per frame")

    print(f"\n== particle efficiency: ESS/N after weighting and MPJPE, {n} particles, 4 cameras, 5 px")
    for name, prior in (("global diffusion", diffusion), ("gfmm", gfmm)):
        runs = [(f"anneal {layers}", {"anneal_layers": layers}) for layers in (0, 1, 2, 3)]
        runs.append(("partitioned", {"proposal": "partitioned"}))
        if args.moves:
            runs += [(f"{proposal} + {args.moves} moves", {"proposal": proposal, "moves": args.moves})
                     for proposal in ("bootstrap", "partitioned")]
        for what, kw in runs:
            _, s = track_prepared(test, prior, sc, n, seed=0, max_frames=args.frames, **kw)
            acc = f", acceptance {s['move_acceptance']:.2f}" if "move_acceptance" in s else ""
            print(f"  {name:<17} {what:<23}: ESS/N mean {s['ess_mean'] / n:.4f} "
                  f"(ESS {s['ess_mean']:.1f}), MPJPE {s['mpjpe_mm']:6.1f} mm, {s['fps']:6.1f} frames/s{acc}",
                  flush=True)


if __name__ == "__main__":
    main()
