"""The causal skeleton fit's window and steps, on recordings no fit saw.

    python benchmarks/window_fit.py [--test cmu_135] [--recordings 6] [--frames 150]
        [--seeds 1] [--scenarios multiview,occluded,twoview] [--windows 5 10 20]
        [--iters 3 5 10] [--lags 0]

For the first ``--recordings`` recordings of each ``--test`` subject and seeds
``0 .. --seeds - 1``, the detections every command simulates are triangulated and
Kalman-filtered (:func:`tracker.baseline.triangulation.run_baseline`, ``ransac+kalman``),
and that causal track is refined by :func:`tracker.window_fit.window_fit` with every
window of ``--windows`` frames, at most each ``--iters`` steps a frame and each lag of
``--lags`` frames (0: causal), the bones held at the median of each bone's length over
the Kalman track's first 30 frames (the window and steps were chosen so; ``ransac+window``
now holds the lengths measured as the frames come, :mod:`tracker.causal_skeleton`, which
take 0.1 mm off in multiview and 0.6 occluded on cmu_135).  Prints MPJPE (mm)
per recording, scenario and seed, then the means and each setting's frames per CPU
second.  The default test subject, cmu_135, is neither a training subject nor one of the
held-out subjects of ``docs/results/tracking.md``: it is where the window is chosen.
"""
from __future__ import annotations

import argparse
import os
import time
import warnings

for _var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

from _common import add_run_options, corpus_root, multi_camera_scenarios, simulated_runs  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_run_options(ap)
    ap.add_argument("--windows", type=int, nargs="+", default=[5, 10, 20])
    ap.add_argument("--iters", type=int, nargs="+", default=[3, 5, 10])
    ap.add_argument("--lags", type=int, nargs="+", default=[0], help="frames each estimate waits for (0: causal)")
    a = ap.parse_args()
    from observations.keypoints import KeypointLikelihood
    from tracker.baseline.triangulation import reference_lengths, run_baseline
    from tracker.data.io import load_corpus
    from tracker.window_fit import window_fit

    scenarios = multi_camera_scenarios(a.scenarios)
    if min(a.windows) < 1 or min(a.iters) < 1 or min(a.lags) < 0 or max(a.lags) >= min(a.windows):
        raise SystemExit(f"--windows and --iters: each must be at least 1, --lags from 0 to the shortest window "
                         f"less 1; got {a.windows}, {a.iters}, {a.lags}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")              # truncated last frames are reported by the loader
        seqs = load_corpus(corpus_root())
    settings = [(w, k, lag) for w in a.windows for k in a.iters for lag in a.lags]
    columns = ["ransac+kalman", *(f"window {w}, {k} steps{f', lag {lag}' * bool(lag)}" for w, k, lag in settings)]
    print(f"MPJPE (mm), {a.frames} frames; the causal fit started from ransac+kalman")
    print("| scenario | recording | seed | " + " | ".join(columns) + " |")
    print("|---|---|---:|" + "---:|" * len(columns))
    rows, cpu = [], np.zeros(len(settings))
    frames = 0
    for sc, test, seed, kp, rig, noise, truth in simulated_runs(seqs, a.test, a.recordings, scenarios, a.seeds,
                                                                a.frames or None):
        lik = KeypointLikelihood.from_noise(rig, noise)
        res = run_baseline(kp, rig, noise.sigma_px, 30.0, "ransac+kalman")
        lengths = reference_lengths(res.joints)
        row = [res.joints]
        for i, (w, k, lag) in enumerate(settings):
            t0 = time.process_time()
            row.append(window_fit(res.joints, kp, lik, 30.0, lengths, window=w, max_iter=k, lag=lag))
            cpu[i] += time.process_time() - t0
        frames += kp.n_frames
        err = [1e3 * float(np.linalg.norm(x - truth, axis=-1).mean()) for x in row]
        rows.append(err)
        print(f"| {sc} | {test.name} | {seed} | " + " | ".join(f"{v:.1f}" for v in err) + " |", flush=True)
    print("| mean | | | " + " | ".join(f"{v:.2f}" for v in np.mean(rows, axis=0)) + " |")
    print("| frames / CPU s | | | - | " + " | ".join(f"{frames / c:.0f}" for c in cpu) + " |")


if __name__ == "__main__":
    main()
