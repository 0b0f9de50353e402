"""The classical baseline on the tracker's test settings: MPJPE of triangulation + smoothing.

    python benchmarks/baseline.py [--test cmu_131 hdm05_bk] [--frames 150] [--seeds 2]
        [--scenarios multiview,occluded,twoview,monocular] [--bone-tolerance 0.4]
        [--train cmu_05 cmu_07 cmu_55 cmu_64 cmu_87 hdm05_bd hdm05_dg] [--fps 30] [--json OUT]

For the first recording of each ``--test`` subject (index order, as ``kinetrack compare
--max-test 1``), every scenario and seeds ``0 .. --seeds - 1``, the first ``--frames``
frames are centred and seen by the simulated detector exactly as
:func:`tracker.pipeline.track_prepared` does (:func:`tracker.baseline.triangulation.simulated_detections`:
the same rig, detector noise and random stream), so a row here and the tracker's run of
the same recording, scenario and seed score the same detections.  Each method of
:data:`tracker.baseline.triangulation.BASELINE_METHODS` estimates the joints; the table gives the MPJPE
(mm) against the centred recording, then per scenario the mean over recordings, as mean
± std over seeds (the tracker's :func:`tracker.app.tracking.summarise` convention).

``sigma_acc`` of the Kalman methods is fitted (:meth:`ConstantVelocityNoise.fit`) on the
joints of every recording of the ``--train`` subjects at ``--fps``; ``sigma_meas`` is the
baseline's default (the median linearised uncertainty of the triangulations).
``twoview`` is :data:`tracker.data.simulation.SCENARIOS`'s (two cameras of the 4-camera ring,
90 degrees apart, 5 px); where that table has none it is built here as
``Scenario("twoview", 2, 5.0, 0.05, 0.02, 0.0)`` (``capture_rig(2)``: two cameras facing
each other across the volume, a much worse triangulation geometry).  ``monocular`` is
skipped: one camera cannot triangulate.
"""
from __future__ import annotations

import argparse
import json
import time
import warnings

import numpy as np

from _common import corpus_root

TRAIN = ["cmu_05", "cmu_07", "cmu_55", "cmu_64", "cmu_87", "hdm05_bd", "hdm05_dg"]
TEST = ["cmu_131", "hdm05_bk"]


def scenarios(names):
    from tracker.data.simulation import SCENARIOS, Scenario

    table = dict(SCENARIOS)
    table.setdefault("twoview", Scenario("twoview", 2, 5.0, 0.05, 0.02, 0.0))
    unknown = [n for n in names if n not in table]
    if unknown:
        raise SystemExit(f"unknown scenario(s) {unknown}; choose from {sorted(table)}")
    return [table[n] for n in names]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--train", nargs="+", default=TRAIN)
    ap.add_argument("--test", nargs="+", default=TEST)
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--scenarios", default="multiview,occluded,twoview,monocular")
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--bone-tolerance", type=float, default=None,
                    help="the bone gate's tolerance (default tracker.baseline.triangulation.BONE_TOLERANCE; 0: no gate)")
    ap.add_argument("--json", default=None, help="also write every row to this JSON file")
    args = ap.parse_args()
    overlap = set(args.train) & set(args.test)
    if overlap:
        raise SystemExit(f"subjects {sorted(overlap)} are in both --train and --test")
    scs = scenarios([s for s in args.scenarios.split(",") if s])

    from tracker.baseline.triangulation import BASELINE_METHODS, BONE_TOLERANCE, run_baseline, simulated_detections
    from tracker.data.dataset import prepare
    from tracker.data.io import load_corpus
    from tracker.metrics import mpjpe
    from tracker.baseline.smoothing import ConstantVelocityNoise

    tol = BONE_TOLERANCE if args.bone_tolerance is None else (args.bone_tolerance or None)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")          # the truncated last frame of a training file
        seqs = load_corpus(corpus_root(), list(args.train) + list(args.test))
    train = [prepare(s, args.fps) for s in seqs if s.subject in set(args.train)]
    sigma_acc = ConstantVelocityNoise.fit([p.positions for p in train], args.fps, 1.0).sigma_acc
    tests = []
    for subject in args.test:
        first = next((s for s in seqs if s.subject == subject), None)
        if first is None:
            raise SystemExit(f"no recording of test subject {subject}")
        tests.append(prepare(first, args.fps))
    print(f"sigma_acc {sigma_acc:.2f} m/s^2, fitted on {len(train)} recordings of {' '.join(args.train)} "
          f"at {args.fps:g} Hz; bone gate {tol if tol else 'off'}; {args.frames} frames, seeds 0-{args.seeds - 1}")

    short = {m: m.replace("ransac+", "+") for m in BASELINE_METHODS}
    head = "| scenario | recording | seed | " + " | ".join(short[m] for m in BASELINE_METHODS) + " |"
    print("\nMPJPE (mm)\n\n" + head + "\n|---|---|---:|" + "---:|" * len(BASELINE_METHODS), flush=True)
    rows = []
    t0 = time.perf_counter()
    for sc in scs:
        if sc.cameras < 2:
            print(f"| {sc.name} | (skipped: {sc.cameras} camera, nothing to triangulate) | | "
                  + " | ".join("-" for _ in BASELINE_METHODS) + " |")
            continue
        for prep in tests:
            for seed in range(args.seeds):
                truth, kp, rig, sigma_px = simulated_detections(prep, sc, seed, args.frames)
                row = {"scenario": sc.name, "sequence": prep.name, "subject": prep.subject, "seed": seed,
                       "frames": int(truth.shape[0])}
                for m in BASELINE_METHODS:
                    res = run_baseline(kp, rig, sigma_px, prep.fps, m, bone_tolerance=tol, sigma_acc=sigma_acc)
                    row[m] = mpjpe(res.joints, truth)
                    row[m + " root-aligned"] = mpjpe(res.joints, truth, root_aligned=True)
                row.update(sigma_meas_mm=1000 * res.noise.sigma_meas,
                           triangulated=float(res.triangulated.mean()), gated=float(res.gated.mean()))
                rows.append(row)
                print(f"| {sc.name} | {prep.name} | {seed} | "
                      + " | ".join(f"{row[m]:.1f}" for m in BASELINE_METHODS) + " |", flush=True)

    print("\nmean over recordings, mean ± std over seeds (mm)\n")
    print("| scenario | " + " | ".join(short[m] for m in BASELINE_METHODS) + " | sigma_meas (mm) | triangulated | gated |")
    print("|---|" + "---:|" * (len(BASELINE_METHODS) + 3))
    for sc in scs:
        sel = [r for r in rows if r["scenario"] == sc.name]
        if not sel:
            continue
        cells = []
        for m in BASELINE_METHODS:
            per_seed = np.array([np.mean([r[m] for r in sel if r["seed"] == s]) for s in range(args.seeds)])
            std = per_seed.std(ddof=1) if len(per_seed) > 1 else 0.0
            cells.append(f"{per_seed.mean():.1f} ± {std:.1f}")
        print(f"| {sc.name} | " + " | ".join(cells)
              + f" | {np.mean([r['sigma_meas_mm'] for r in sel]):.1f} | {np.mean([r['triangulated'] for r in sel]):.1%}"
              f" | {np.mean([r['gated'] for r in sel]):.1%} |")
    print(f"\n{len(rows)} runs in {time.perf_counter() - t0:.1f} s")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"config": {**vars(args), "sigma_acc": sigma_acc, "bone_tolerance_used": tol},
                       "runs": rows}, fh, indent=2)
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
