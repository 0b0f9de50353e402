"""A live stream through the Python API, frame by frame, on recordings no training touched.

    python benchmarks/live_track.py [--test cmu_131 hdm05_bk] [--recordings 1] [--seeds 2]
        [--frames 150] [--scenarios multiview,occluded,twoview] [--preset recommended]
        [--smooth none window window:2]

What a user with a live rig gets: for the first ``--recordings`` recordings of each
``--test`` subject, each scenario and seeds ``0 .. --seeds - 1``, the detections every
command simulates are handed one frame at a time to :meth:`tracker.api.Tracker.step`
(the preset with each ``--smooth``; ``none``: the filter alone), with the scenario's
detector noise and outlier rate and the prior that ships with kinetrack
(:mod:`priors.pretrained`, CMU subjects without cmu_131).  As the causal rows of
``kinetrack compare``, nothing here reads a later frame: the track starts from the first
eight frames' triangulations (:data:`tracker.api.START_FRAMES`) and measures the skeleton
as the frames come (:class:`tracker.causal_skeleton.CausalSkeleton`).  Beside them the causal triangulation rows on the
same detections (``ransac+kalman``, ``ransac+window``).  Prints MPJPE (mm) per run, then
the means and each tracker setting's frames per CPU second.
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

BASELINES = ("ransac+kalman", "ransac+window")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_run_options(ap, test=("cmu_131", "hdm05_bk"), recordings=1, seeds=2)
    ap.add_argument("--preset", default="recommended")
    ap.add_argument("--smooth", nargs="+", default=["none", "window", "window:2"])
    a = ap.parse_args()
    from tracker import Tracker, presets
    from tracker.baseline.triangulation import run_baseline
    from tracker.data.io import load_corpus
    from tracker.data.simulation import SCENARIOS
    from tracker.metrics import mpjpe

    scenarios = multi_camera_scenarios(a.scenarios)
    smooths = [None if s == "none" else s for s in a.smooth]
    try:
        for s in smooths:
            presets.get(a.preset).replace(smooth=s)
    except ValueError as exc:
        raise SystemExit(str(exc)) from None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")              # truncated last frames are reported by the loader
        seqs = load_corpus(corpus_root())
    columns = [f"{a.preset}{f' --smooth {s}' if s else ''}" for s in smooths] + list(BASELINES)
    print(f"MPJPE (mm), {a.frames} frames streamed one at a time through Tracker.step")
    print("| scenario | recording | seed | " + " | ".join(columns) + " |")
    print("|---|---|---:|" + "---:|" * len(columns))
    rows, cpu, frames = [], np.zeros(len(smooths)), 0
    for sc, test, seed, kp, rig, noise, truth in simulated_runs(seqs, a.test, a.recordings, scenarios, a.seeds,
                                                                a.frames or None):
        scenario = SCENARIOS[sc]
        row = []
        for i, s in enumerate(smooths):
            tracker = Tracker.from_preset(a.preset, rig=rig, smooth=s, noise_px=scenario.noise_px,
                                          outlier_rate=scenario.outlier_rate, seed=seed, verbose=0)
            t0 = time.process_time()
            for k in range(kp.n_frames):
                tracker.step(kp.frame(k))
            track = tracker.result()
            cpu[i] += time.process_time() - t0
            row.append(mpjpe(track.joints, truth[: track.n_frames]))
        row += [mpjpe(run_baseline(kp, rig, noise.sigma_px, 30.0, m, outlier_rate=scenario.outlier_rate).joints,
                      truth) for m in BASELINES]
        frames += kp.n_frames
        rows.append((sc, row))
        print(f"| {sc} | {test.name} | {seed} | " + " | ".join(f"{v:.1f}" for v in row) + " |", flush=True)
    for sc in scenarios:
        mean = np.mean([row for name, row in rows if name == sc], axis=0)
        print(f"| {sc}, mean | | | " + " | ".join(f"{v:.2f}" for v in mean) + " |")
    print("| frames / CPU s | | | " + " | ".join(f"{frames / c:.1f}" for c in cpu) + " | - | - |")


if __name__ == "__main__":
    main()
