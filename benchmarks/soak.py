"""Soak run: a comparison killed at random points, then resumed, gives the numbers of one
that was never interrupted.

``kinetrack compare --preset paper --jobs J`` (the bootstrap filter: short runs) runs into one folder; at a random moment the whole process
group gets ``SIGKILL``, ``SIGTERM`` or ``SIGINT`` (Ctrl-C), chosen at random; the same
command is started again; after ``--kills`` interruptions it runs to the end.  A second
folder holds the same comparison run once without interruption.  The script prints every
interruption (signal, when, exit status, finished runs on disk) and whether the two
``results.json`` agree: every run's numbers except its speed (``fps``, a timing), and
every cell's mean and spread.

    python benchmarks/soak.py [--kills 5] [--jobs 2] [--seed 0] [--out DIR] [--data DIR --train S.. --test S..]

Without ``--data`` the comparison runs on the built-in procedural motions (about a minute
on two cores); the seed fixes the kill times and signals.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

SIGNALS = {"SIGKILL": signal.SIGKILL, "SIGTERM": signal.SIGTERM, "SIGINT": signal.SIGINT}


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)      # as in a terminal, even from a background shell


def compare_command(args, out: Path) -> list[str]:
    cmd = [sys.executable, "-m", "tracker.app.cli", "compare", "--preset", "paper", "--train", *args.train, "--test", *args.test,
           "--priors", args.priors, "--particles", args.particles, "--seeds", str(args.seeds),
           "--frames", str(args.frames), "--scenarios", args.scenarios, "--jobs", str(args.jobs),
           "--out", str(out)]
    if args.data:
        cmd += ["--data", args.data]
    if args.max_test:
        cmd += ["--max-test", str(args.max_test)]
    return cmd


def start(cmd: list[str], log: Path) -> subprocess.Popen:
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=open(log, "ab"), start_new_session=True,
                            preexec_fn=_default_sigint)


def finished_runs(out: Path) -> int:
    folder = out / "runs"
    return sum(1 for p in folder.glob("*.json") if p.name != "context.json") if folder.is_dir() else 0


def numbers(path: Path) -> tuple[list[dict], dict]:
    record = json.loads(path.read_text())
    runs = [{k: v for k, v in r.items() if k != "fps"} for r in record["runs"]]
    cells = {(sc, prior, n): (c["mean"], c["std"], c.get("complete", True))
             for sc, priors in record["summary"].items() for prior, by_n in priors.items()
             for n, c in by_n.items()}
    return runs, cells


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--kills", type=int, default=5)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--seed", type=int, default=0, help="seed of the kill times and signals")
    p.add_argument("--out", default=None, help="folder for both comparisons (default: a temporary one)")
    p.add_argument("--data", default=None)
    p.add_argument("--train", nargs="+", default=["synth_00", "synth_01"])
    p.add_argument("--test", nargs="+", default=["synth_02", "synth_03"])
    p.add_argument("--priors", default="diffusion,local")
    p.add_argument("--particles", default="50,100")
    p.add_argument("--scenarios", default="multiview,occluded")
    p.add_argument("--seeds", type=int, default=2)
    p.add_argument("--frames", type=int, default=60)
    p.add_argument("--max-test", type=int, default=2)
    p.add_argument("--wait", type=float, nargs=2, default=[3.0, 12.0],
                   help="each kill comes this many seconds after the start, uniformly (default 3 12)")
    args = p.parse_args()
    rng = np.random.default_rng(args.seed)
    root = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="kinetrack-soak-"))
    reference, soak = root / "reference", root / "soak"
    for d in (reference, soak):
        if d.exists():
            sys.exit(f"{d} exists: give an empty --out")
    root.mkdir(parents=True, exist_ok=True)
    env_note = f"{os.cpu_count()} cores"

    t0 = time.perf_counter()
    rc = subprocess.run(compare_command(args, reference), stdout=subprocess.DEVNULL,
                        stderr=open(root / "reference.log", "ab")).returncode
    ref_secs = time.perf_counter() - t0
    if rc != 0:
        sys.exit(f"the uninterrupted comparison failed (exit {rc}); see {root / 'reference.log'}")
    total = finished_runs(reference)
    print(f"uninterrupted: {total} runs in {ref_secs:.0f} s ({env_note}, --jobs {args.jobs})")

    print("| attempt | signal | after (s) | exit status | runs on disk |")
    print("|---:|---|---:|---:|---:|")
    attempt, kills = 0, 0
    t_soak = time.perf_counter()
    while kills < args.kills:
        attempt += 1
        proc = start(compare_command(args, soak), root / "soak.log")
        wait = float(rng.uniform(*args.wait))
        name = str(rng.choice(list(SIGNALS)))
        try:
            proc.wait(timeout=wait)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, SIGNALS[name])
            proc.wait()
            kills += 1
            print(f"| {attempt} | {name} | {wait:.1f} | {proc.returncode} | {finished_runs(soak)} / {total} |")
            continue
        print(f"| {attempt} | (ended before the kill) | {wait:.1f} | {proc.returncode} | {finished_runs(soak)} / {total} |")
        if finished_runs(soak) >= total:
            break
    attempt += 1
    rc = subprocess.run(compare_command(args, soak), stdout=subprocess.DEVNULL,
                        stderr=open(root / "soak.log", "ab")).returncode
    print(f"| {attempt} | (resumed to the end) | - | {rc} | {finished_runs(soak)} / {total} |")
    soak_secs = time.perf_counter() - t_soak

    ref_runs, ref_cells = numbers(reference / "results.json")
    got_runs, got_cells = numbers(soak / "results.json")
    same_runs = ref_runs == got_runs
    same_cells = ref_cells == got_cells
    partial = json.loads((soak / "results.json").read_text())["partial"]
    print(f"\n{kills} interruptions; the resumed comparison took {soak_secs:.0f} s of wall time in all "
          f"(uninterrupted: {ref_secs:.0f} s)")
    print(f"runs identical (every number but fps): {same_runs} ({len(got_runs)} rows against {len(ref_runs)})")
    print(f"cells identical (mean, spread, complete): {same_cells} ({len(got_cells)} cells)")
    print(f"final results marked partial: {partial}")
    print(f"folders: {reference}, {soak}")
    return 0 if (same_runs and same_cells and not partial and rc == 0) else 1


if __name__ == "__main__":
    sys.exit(main())
