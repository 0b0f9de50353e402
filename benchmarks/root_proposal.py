"""The Laplace root proposal against the recommended preset and RANSAC + Kalman.

    nice -n 5 python benchmarks/root_proposal.py [--frames 150] [--seeds 0,1]
        [--scenarios multiview,occluded,twoview] [--subjects cmu_131,hdm05_bk]
        [--variant NAME:field=value,...] [--variants-only]

Fits ``--prior`` (default the per-bone diffusion, ``local``; inflation 2; through
:func:`benchmarks.presets._fitted`, its cache) and the root model
(:func:`tracker.pipeline.fit_root_model`) on the training subjects of
``benchmarks/presets.py`` (cmu_05, cmu_07, cmu_55, cmu_64, cmu_87, hdm05_bd, hdm05_dg),
then tracks the first ``--frames`` frames of the first recording of each held-out subject
from detections simulated in each scenario (:func:`tracker.pipeline.track_prepared`, the
root tracked from the detections), once per seed and configuration:

- ``recommended``: the preset (:data:`tracker.presets.PRESETS`);
- ``laplace``: the same with ``root_proposal="laplace"``
  (:class:`tracker.filter.laplace.LaplaceRootProposal`, its defaults);
- any ``--variant NAME:field=value,...`` (fields ``n_particles``, ``moves``,
  ``root_proposal``), e.g. ``laplace-95:n_particles=95,root_proposal=laplace`` for a
  comparison at equal CPU time (``--variants-only``: those alone, with the baseline);
- ``kalman``: RANSAC triangulation + a Kalman filter
  (:func:`tracker.baseline.triangulation.run_baseline`, ``"ransac+kalman"``) on the same
  detections.

Prints one row per recording, scenario, seed and configuration: MPJPE, the pelvis
(root) error, frames per CPU second (``time.process_time`` over the whole track,
initialisation included), and a summary per scenario and configuration (means over
recordings and seeds, and the ratio of each MPJPE to RANSAC + Kalman's).  Runs on one
core (``NUMBA_NUM_THREADS``, ``OMP_NUM_THREADS``, ``OPENBLAS_NUM_THREADS`` set to 1 unless
set).
"""
from __future__ import annotations

import argparse
import os

for _var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import copy  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402

from _common import held_out_fold  # noqa: E402


def _config(text: str) -> tuple[str, dict]:
    """``NAME:field=value,...`` -> ``(NAME, settings over the recommended preset's)``."""
    name, _, spec = text.partition(":")
    out: dict = {}
    for item in filter(None, spec.split(",")):
        key, _, value = item.partition("=")
        if key in ("n_particles", "moves"):
            out[key] = int(value)
        elif key == "root_proposal":
            out[key] = None if value in ("", "none", "None") else value
        else:
            raise SystemExit(f"--variant {text}: unknown field {key!r} (n_particles, moves, root_proposal)")
    return name, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--seeds", default="0,1")
    ap.add_argument("--scenarios", default="multiview,occluded,twoview")
    ap.add_argument("--subjects", default="cmu_131,hdm05_bk", help="held-out subjects (first recording of each)")
    ap.add_argument("--variant", action="append", default=[], help="NAME:field=value,... (repeatable)")
    ap.add_argument("--variants-only", action="store_true",
                    help="track only the --variant configurations (and RANSAC + Kalman)")
    ap.add_argument("--prior", default="local", help="the prior (default local; a tailed one gets tail 0.1)")
    ap.add_argument("--fps", type=float, default=30.0)
    args = ap.parse_args()
    warnings.simplefilter("ignore")

    from presets import TRAIN, _fitted

    from tracker import presets
    from tracker.baseline.triangulation import run_baseline
    from tracker.data.simulation import SCENARIOS, simulated_detections
    from tracker.metrics import mpjpe
    from tracker.pipeline import fit_root_model, track_prepared

    _, train, tests = held_out_fold(args.subjects, TRAIN, args.fps)
    rec = presets.get("recommended")
    base = dict(n_particles=rec.n_particles, moves=rec.moves, root_proposal=None)
    configs = ([] if args.variants_only else
               [("recommended", dict(base)), ("laplace", dict(base, root_proposal="laplace"))])
    for v in args.variant:
        name, changes = _config(v)
        configs.append((name, dict(base, **changes)))
    prior0 = _fitted(args.prior, train, args.fps, list(TRAIN))
    presets.set_width(prior0, 0.1 if args.prior in presets.TAILED else None, 2.0)
    root_model = fit_root_model(train)
    seeds = [int(s) for s in args.seeds.split(",")]
    print(f"train {', '.join(TRAIN)}; test {', '.join(f'{p.name} ({p.subject})' for p in tests)}; "
          f"{args.frames} frames; seeds {seeds}; prior {args.prior} (inflation 2), partitioned; "
          f"NUMBA_NUM_THREADS={os.environ['NUMBA_NUM_THREADS']}", flush=True)
    print()
    print("| recording | scenario | seed | configuration | MPJPE (mm) | pelvis (mm) | frames/CPU s |")
    print("|---|---|---:|---|---:|---:|---:|")
    rows = []
    for sc_name in args.scenarios.split(","):
        sc = SCENARIOS[sc_name]
        for prep in tests:
            for seed in seeds:
                p, kp, rig, noise = simulated_detections(prep, sc, seed, args.frames)
                truth = p.positions[:kp.n_frames]
                c0 = time.process_time()
                base_joints = run_baseline(kp, rig, noise.sigma_px, p.fps, "ransac+kalman").joints
                cpu = time.process_time() - c0
                out = [("kalman", mpjpe(base_joints, truth), mpjpe(base_joints[:, :1], truth[:, :1]),
                        kp.n_frames / cpu)]
                for name, cfg in configs:
                    prior = copy.deepcopy(prior0)
                    c0 = time.process_time()
                    res, s = track_prepared(prep, prior, sc, cfg["n_particles"], seed=seed, root_model=root_model,
                                            max_frames=args.frames, proposal=rec.proposal, moves=cfg["moves"],
                                            root_proposal=cfg["root_proposal"])
                    cpu = time.process_time() - c0
                    out.append((name, s["mpjpe_mm"], mpjpe(res.estimates[:, :1], truth[:, :1]), s["frames"] / cpu))
                for name, err, pelvis, fps in out:
                    rows.append((sc_name, p.name, seed, name, err, pelvis, fps))
                    print(f"| {p.name} | {sc_name} | {seed} | {name} | {err:.1f} | {pelvis:.1f} | {fps:.1f} |",
                          flush=True)
    print()
    print("| scenario | configuration | MPJPE (mm) | pelvis (mm) | frames/CPU s | MPJPE / Kalman's |")
    print("|---|---|---:|---:|---:|---:|")
    names = ["kalman"] + [n for n, _ in configs]
    for sc_name in args.scenarios.split(","):
        kal = np.array([r[4] for r in rows if r[0] == sc_name and r[3] == "kalman"])
        for name in names:
            sel = [r for r in rows if r[0] == sc_name and r[3] == name]
            err = np.array([r[4] for r in sel])
            print(f"| {sc_name} | {name} | {err.mean():.1f} | {np.mean([r[5] for r in sel]):.1f} | "
                  f"{np.mean([r[6] for r in sel]):.1f} | {np.mean(err / kal):.2f} |")


if __name__ == "__main__":
    main()
