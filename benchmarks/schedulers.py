"""The same comparison (``--preset paper``: the bootstrap filter) with ``--jobs J`` and with ``--scheduler dask`` (a LocalCluster of J
workers): wall time of each, and whether ``results.json`` holds the same numbers (every
run's figures but its speed, ``fps``).

    python benchmarks/schedulers.py [--jobs 2] [--data DIR --train S.. --test S..] [--frames 150]

Without ``--data`` it compares on the built-in procedural motions.  The two commands run
one after the other on the same machine, so a busy machine slows both.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--data", default=None)
    p.add_argument("--train", nargs="+", default=["synth_00", "synth_01"])
    p.add_argument("--test", nargs="+", default=["synth_02", "synth_03"])
    p.add_argument("--priors", default="diffusion,local")
    p.add_argument("--particles", default="100,200")
    p.add_argument("--scenarios", default="multiview,occluded")
    p.add_argument("--seeds", type=int, default=2)
    p.add_argument("--frames", type=int, default=150)
    p.add_argument("--max-test", type=int, default=2)
    args = p.parse_args()
    root = Path(tempfile.mkdtemp(prefix="kinetrack-schedulers-"))
    base = [sys.executable, "-m", "tracker.app.cli", "compare", "--preset", "paper", "--train", *args.train, "--test", *args.test,
            "--priors", args.priors, "--particles", args.particles, "--seeds", str(args.seeds),
            "--frames", str(args.frames), "--scenarios", args.scenarios, "--jobs", str(args.jobs),
            "--max-test", str(args.max_test)] + (["--data", args.data] if args.data else [])
    runs, secs = {}, {}
    for name, extra in (("jobs", []), ("dask", ["--scheduler", "dask"])):
        out = root / name
        t0 = time.perf_counter()
        rc = subprocess.run(base + extra + ["--out", str(out)], stdout=subprocess.DEVNULL,
                            stderr=open(root / f"{name}.log", "wb")).returncode
        secs[name] = time.perf_counter() - t0
        if rc != 0:
            sys.exit(f"{name}: exit {rc}; see {root / (name + '.log')}")
        record = json.loads((out / "results.json").read_text())
        runs[name] = [{k: v for k, v in r.items() if k != "fps"} for r in record["runs"]]
    print(f"| scheduler | wall time (s) | runs |\n|---|---:|---:|")
    print(f"| --jobs {args.jobs} | {secs['jobs']:.1f} | {len(runs['jobs'])} |")
    print(f"| --scheduler dask ({args.jobs} workers) | {secs['dask']:.1f} | {len(runs['dask'])} |")
    print(f"\nDask / --jobs wall time: {secs['dask'] / secs['jobs']:.2f}")
    print(f"same numbers: {runs['dask'] == runs['jobs']}")
    return 0 if runs["dask"] == runs["jobs"] else 1


if __name__ == "__main__":
    sys.exit(main())
