"""The skeleton fit's motion density, and how many parts it needs, on recordings no fit saw.

    python benchmarks/bundle.py --defaults
    python benchmarks/bundle.py [--test cmu_135] [--recordings 6] [--frames 150] [--seeds 1]
        [--scenarios multiview,occluded,twoview] [--components 1 2 3] [--scales 1]
        [--windows 0]

``--defaults`` fits :class:`tracker.bundle.MotionPrior` on every recording of the
training subjects (:data:`TRAIN`, at 30 Hz) and prints it as
:data:`tracker.bundle.DEFAULT_MOTION` is written.

Otherwise, for the first ``--recordings`` recordings of each ``--test`` subject and seeds
``0 .. --seeds - 1``, the detections every command simulates are triangulated and
RTS-smoothed (:func:`tracker.baseline.triangulation.run_baseline`, ``ransac+rts``) and
that track is refined by :func:`tracker.bundle.bundle_adjust` with a motion density of
each ``--components`` parts fitted on :data:`TRAIN`, its scales times each ``--scales``
(1: as fitted), in windows of each ``--windows`` frames (0: all frames at once; windows
share :data:`tracker.resources.WINDOW_OVERLAP` frames).  ``--frames 0`` takes whole
recordings.  Prints MPJPE (mm) per recording,
scenario and seed, then the means.  The default test subject, cmu_135, is neither a
training subject nor one of the held-out subjects of ``docs/results/tracking.md``: it is
where the number of parts is chosen.
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import time
import warnings

for _var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

from _common import add_run_options, corpus_root, multi_camera_scenarios, simulated_runs  # noqa: E402

TRAIN = ("cmu_05", "cmu_07", "cmu_55", "cmu_64", "cmu_87", "hdm05_bd", "hdm05_dg")


def _rows(a: np.ndarray) -> str:
    return "".join("        [" + ", ".join(f"{v:.4g}" for v in row) + "],\n" for row in a)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--defaults", action="store_true", help="print the motion density fitted on the training subjects")
    add_run_options(ap)
    ap.add_argument("--components", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--scales", type=float, nargs="+", default=[1.0],
                    help="each density's scales times these (default 1: as fitted)")
    ap.add_argument("--windows", type=int, nargs="+", default=[0],
                    help="fit in windows of these many frames (default 0: all at once)")
    ap.add_argument("--absolute", action="store_true",
                    help="also each density of the joints' own accelerations (not relative to their parents')")
    a = ap.parse_args()
    from observations.keypoints import KeypointLikelihood
    from tracker.baseline.triangulation import run_baseline
    from tracker.bundle import MotionPrior, bundle_adjust
    from tracker.data.dataset import prepare, select_subjects
    from tracker.data.io import load_corpus
    from tracker.resources import WINDOW_OVERLAP

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")              # truncated last frames are reported by the loader
        seqs = load_corpus(corpus_root())
    train = [prepare(s, 30.0) for s in select_subjects(seqs, TRAIN)]
    if a.defaults:
        m = MotionPrior.fit(train)
        print("DEFAULT_MOTION = MotionPrior(\n    weights=np.array([\n" + _rows(m.weights) + "    ]),\n"
              "    sigma_acc=np.array([\n" + _rows(m.sigma_acc) + "    ]),\n"
              "    length_sd=np.array([" + ", ".join(f"{v:.4g}" for v in m.length_sd) + "]),\n"
              f"    relative={m.relative},\n)")
        return
    scenarios = multi_camera_scenarios(a.scenarios)
    if min(a.scales) <= 0:
        raise SystemExit(f"--scales: must be positive, got {a.scales}")
    fitted = {(rel, k): MotionPrior.fit(train, n_components=k, relative=rel)
              for rel in ([False, True] if a.absolute else [True]) for k in a.components}
    overlap = WINDOW_OVERLAP
    if any(w and w <= overlap for w in a.windows):
        raise SystemExit(f"--windows: each must be 0 or more than the {overlap} frames windows share, got {a.windows}")
    motions = {(f"bundle, {k} part{'s' * (k > 1)}{', absolute' * (not rel)}{f' x{f:g}' * (f != 1)}"
                f"{f', windows of {w}' * bool(w)}"): (dataclasses.replace(m, sigma_acc=m.sigma_acc * f), w)
               for (rel, k), m in fitted.items() for f in a.scales for w in a.windows}
    columns = ["ransac+rts", *motions]
    print(f"MPJPE (mm), {a.frames or 'all'} frames; the bundle fit started from ransac+rts")
    print("| scenario | recording | seed | " + " | ".join(columns) + " | seconds |")
    print("|---|---|---:|" + "---:|" * (len(columns) + 1))
    rows = []
    for sc, test, seed, kp, rig, noise, truth in simulated_runs(seqs, a.test, a.recordings, scenarios, a.seeds,
                                                                a.frames or None):
        lik = KeypointLikelihood.from_noise(rig, noise)
        start = run_baseline(kp, rig, noise.sigma_px, 30.0, "ransac+rts").joints
        row, t0 = [start], time.process_time()
        row += [bundle_adjust(start, kp, lik, 30.0, motion=m, window=w or None, overlap=overlap).joints
                for m, w in motions.values()]
        cpu = (time.process_time() - t0) / len(motions)
        err = [1e3 * float(np.linalg.norm(x - truth, axis=-1).mean()) for x in row]
        rows.append(err)
        print(f"| {sc} | {test.name} | {seed} | " + " | ".join(f"{v:.1f}" for v in err) + f" | {cpu:.1f} |",
              flush=True)
    print("| mean | | | " + " | ".join(f"{v:.2f}" for v in np.mean(rows, axis=0)) + " | |")


if __name__ == "__main__":
    main()
