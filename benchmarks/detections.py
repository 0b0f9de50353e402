"""Tracking from detections alone: frames per second on one core against accuracy.

    python benchmarks/detections.py --prior limbs.npz [--moves 0,3,5,10] [--particles 50,100]
        [--scenario multiview] [--test cmu_131/131_01.amc] [--frames 150] [--seeds 0,1]

Tracks one held-out recording's simulated detections (``tracker.data.simulation.simulated_detections``)
with nothing handed in (``tracker.pipeline.track_detections``: partitioned sampling, the
root tracked), for every particle count and number of Metropolis-Hastings sweeps, with
numba on one thread, and prints frames per second (the filter alone, the first frame
left out) and MPJPE, beside RANSAC + Kalman on the same detections.  A saved prior is
given with ``--prior`` (``kinetrack fit --prior limbs --out limbs.npz``); its
``--tail`` and ``--inflation`` are set as on the command line.
"""
from __future__ import annotations

import argparse
import warnings

import numpy as np

from _common import corpus_root


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--prior", required=True, help="a saved prior (.npz)")
    ap.add_argument("--tail", type=float, default=0.1)
    ap.add_argument("--inflation", type=float, default=2.0)
    ap.add_argument("--moves", default="0,3,5,10")
    ap.add_argument("--particles", default="100")
    ap.add_argument("--scenario", default="multiview")
    ap.add_argument("--test", default="cmu_131/131_01.amc", help="a recording under the corpus folder")
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--seeds", default="0,1")
    args = ap.parse_args()
    root = corpus_root()

    import numba

    from observations.keypoints import KeypointLikelihood
    from priors.persist import load_prior
    from tracker import body
    from tracker.baseline.triangulation import run_baseline
    from tracker.data.dataset import prepare
    from tracker.data.io import load_sequence
    from tracker.metrics import mpjpe
    from tracker.pipeline import track_detections
    from tracker.data.simulation import SCENARIOS, simulated_detections

    numba.set_num_threads(1)
    warnings.simplefilter("ignore")
    prior = load_prior(args.prior, bones=body.BONES)
    if hasattr(prior, "tail_weight"):
        prior.tail_weight = args.tail
    prior.inflation = args.inflation
    prep = prepare(load_sequence(root / args.test), 30.0)
    sc = SCENARIOS[args.scenario]
    seeds = [int(s) for s in args.seeds.split(",")]
    print(f"{prep.name}, {args.scenario}, {args.frames} frames, seeds {seeds}, prior {args.prior} "
          f"(tail {args.tail}, inflation {args.inflation}), numba on one thread")
    print("| particles | moves | frames/s | MPJPE (mm) |\n|---:|---:|---:|---:|")
    dets = [simulated_detections(prep, sc, s, args.frames) for s in seeds]
    for n in (int(x) for x in args.particles.split(",")):
        for m in (int(x) for x in args.moves.split(",")):
            fps, err = [], []
            for seed, (p, kp, rig, noise) in zip(seeds, dets):
                out = track_detections(kp, rig, prior, likelihood=KeypointLikelihood.from_noise(rig, noise),
                                       sigma_px=noise.sigma_px, n_particles=n, seed=np.random.SeedSequence(seed).spawn(2)[1],
                                       proposal="partitioned", moves=m, fps=p.fps)
                fps.append(out.result.fps)
                err.append(mpjpe(out.result.estimates, p.positions[:kp.n_frames]))
            print(f"| {n} | {m} | {np.mean(fps):.1f} | {np.mean(err):.1f} |")
    kal = [mpjpe(run_baseline(kp, rig, noise.sigma_px, p.fps, "ransac+kalman").joints, p.positions[:kp.n_frames])
           for p, kp, rig, noise in dets]
    print(f"| RANSAC + Kalman | - | - | {np.mean(kal):.1f} |")


if __name__ == "__main__":
    main()
