"""Speed and accuracy of the moves with the limb prior, against another checkout.

    nice -n 5 python benchmarks/moves_speed.py --before /tmp/kt_moves_before [--frames 150] [--seeds 2]

Tracks the first ``--frames`` frames of 131_01 (cmu_131) from detections simulated in the
``multiview`` scenario with 100 particles and the partitioned proposal, as
``benchmarks/presets.py`` does (priors fitted on cmu_05, cmu_07, cmu_55, cmu_64, cmu_87,
hdm05_bd and hdm05_dg, kept in ``$KINETRACK_CACHE/benchmark-priors``): the limb prior
(tail 0.1) with 5, 8 and 10 sweeps of moves, and the recommended preset's local
diffusion (inflation 2) with 8.  Every track runs in a process of its own on one core
(``NUMBA_NUM_THREADS=1``), the code of this checkout and, with ``--before PATH``, that of
the checkout at ``PATH`` (e.g. ``git worktree add /tmp/kt_moves_before HEAD`` before a
change) in turn, seed by seed, so both see the same load.  Prints one row per setting:
MPJPE and frames per second of the child's CPU time (``time.process_time``), for each
checkout, the speed-up, and whether the two tracks' estimates are equal to the digit.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

for _var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent

#: ``(label, prior, tail, inflation, sweeps)`` of every row.
SETTINGS = [
    ("limbs, 5 sweeps", "limbs", 0.1, None, 5),
    ("limbs, 8 sweeps", "limbs", 0.1, None, 8),
    ("limbs, 10 sweeps", "limbs", 0.1, None, 10),
    ("local (recommended), 8 sweeps", "local", None, 2.0, 8),
]


def _worker(args) -> None:
    """One track in this process; prints a JSON line (MPJPE, CPU seconds, frames, digest)."""
    import copy
    import hashlib
    import importlib.util
    import time

    import numpy as np

    sys.path.insert(0, str(HERE))
    from _common import corpus_root

    spec = importlib.util.spec_from_file_location("bench_presets", HERE / "presets.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    sys.path.insert(0, args.tree)                     # the checkout measured, ahead of this one
    from tracker import presets
    from tracker.data.dataset import prepare, select_subjects
    from tracker.data.io import load_corpus
    from tracker.data.simulation import SCENARIOS
    from tracker.pipeline import fit_root_model, track_prepared

    seqs = load_corpus(corpus_root())
    train = [prepare(s, 30.0) for s in select_subjects(seqs, list(bench.TRAIN))]
    test = next(prepare(s, 30.0) for s in seqs if s.name == "131_01")
    root_model = fit_root_model(train)
    prior = copy.deepcopy(bench._fitted(args.prior, train, 30.0, list(bench.TRAIN)))
    presets.set_width(prior, args.tail, args.inflation)
    track_prepared(test, prior, SCENARIOS["multiview"], 100, seed=args.seed, root_model=root_model, max_frames=3,
                   proposal="partitioned", moves=args.sweeps)               # compiles the kernels
    c0 = time.process_time()
    res, s = track_prepared(test, prior, SCENARIOS["multiview"], 100, seed=args.seed, root_model=root_model,
                            max_frames=args.frames, proposal="partitioned", moves=args.sweeps)
    cpu = time.process_time() - c0
    digest = hashlib.sha256(np.ascontiguousarray(res.estimates).tobytes()).hexdigest()
    print(json.dumps({"mpjpe": s["mpjpe_mm"], "cpu": cpu, "frames": s["frames"], "digest": digest,
                      "code": str(Path(presets.__file__).resolve().parents[1])}))


def _run(tree: Path, label: str, prior: str, tail, inflation, sweeps: int, seed: int, frames: int) -> dict:
    """One track by :func:`_worker` in a child process with the code of ``tree``."""
    sys.path.insert(0, str(HERE))
    from _common import corpus_root

    env = dict(os.environ, PYTHONPATH=str(tree) + os.pathsep + os.environ.get("PYTHONPATH", ""),
               KINETRACK_DATA=str(corpus_root()))
    cmd = [sys.executable, str(HERE / "moves_speed.py"), "--worker", "--tree", str(tree), "--prior", prior,
           "--sweeps", str(sweeps),
           "--seed", str(seed), "--frames", str(frames)]
    cmd += ["--tail", str(tail)] if tail is not None else []
    cmd += ["--inflation", str(inflation)] if inflation is not None else []
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=str(tree))
    if out.returncode:
        raise SystemExit(f"{label} ({tree}): {out.stderr[-2000:]}")
    row = json.loads(out.stdout.strip().splitlines()[-1])
    if Path(row["code"]) != tree.resolve():
        raise SystemExit(f"{label}: ran the code of {row['code']}, not {tree}")
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--seeds", type=int, default=2, help="seeds 0 .. SEEDS-1 (default 2)")
    ap.add_argument("--before", type=Path, default=None, help="a checkout to compare with (its code is run as is)")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--tree", default=str(ROOT), help=argparse.SUPPRESS)
    ap.add_argument("--prior", default="limbs", help=argparse.SUPPRESS)
    ap.add_argument("--tail", type=float, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--inflation", type=float, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--sweeps", type=int, default=8, help=argparse.SUPPRESS)
    ap.add_argument("--seed", type=int, default=0, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        _worker(args)
        return
    trees = ([("before", args.before)] if args.before is not None else []) + [("after", ROOT)]
    print(f"131_01 multiview, {args.frames} frames, 100 particles, partitioned, seeds 0-{args.seeds - 1}, "
          f"NUMBA_NUM_THREADS={os.environ['NUMBA_NUM_THREADS']}; " + ", ".join(f"{n}: {t}" for n, t in trees),
          flush=True)
    rows = []
    for label, prior, tail, inflation, sweeps in SETTINGS:
        got = {name: [] for name, _ in trees}
        for seed in range(args.seeds):
            for name, tree in trees:
                got[name].append(_run(tree, label, prior, tail, inflation, sweeps, seed, args.frames))
        stats = {}
        for name, runs in got.items():
            stats[name] = (sum(r["mpjpe"] for r in runs) / len(runs),
                           sum(r["frames"] for r in runs) / sum(r["cpu"] for r in runs))
        same = None if args.before is None else all(a["digest"] == b["digest"]
                                                    for a, b in zip(got["before"], got["after"]))
        rows.append((label, stats, same))
        print(f"  {label}: " + ", ".join(f"{n} {m:.2f} mm {f:.2f} frames/s" for n, (m, f) in stats.items()),
              flush=True)
    print()
    if args.before is None:
        print("| setting | MPJPE (mm) | frames/s (CPU) |")
        print("|---|---:|---:|")
        for label, st, _ in rows:
            print(f"| {label} | {st['after'][0]:.2f} | {st['after'][1]:.2f} |")
        return
    print("| setting | MPJPE before (mm) | MPJPE after (mm) | frames/s before | frames/s after | speed-up "
          "| estimates equal |")
    print("|---|---:|---:|---:|---:|---:|---|")
    for label, st, same in rows:
        (mb, fb), (ma, fa) = st["before"], st["after"]
        print(f"| {label} | {mb:.2f} | {ma:.2f} | {fb:.2f} | {fa:.2f} | {fa / fb:.2f}x | {'yes' if same else 'NO'} |")


if __name__ == "__main__":
    main()
