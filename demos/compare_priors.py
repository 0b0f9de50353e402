"""Motion priors compared on held-out recordings: a table and a plot.

    python demos/compare_priors.py                                  # built-in motions
    python demos/compare_priors.py --data /work/shared/data/mocap --frames 150 --particles 50,100

Fits every prior of ``--priors`` on all subjects but the held-out one
(:func:`tracker.presets.fit_prior`; a tail and width for the priors that take them, as
``--tail`` and ``--inflation`` of the command line), then tracks the held-out
recordings from detections simulated in ``--scenario`` with each prior and each particle
count (:func:`tracker.app.tracking.run_grid`), beside the triangulation baseline on the same
detections (RANSAC + Kalman filter).  Writes ``results.md``, ``results.json`` and
``mpjpe_vs_particles.png`` to ``--out`` and prints the table.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

from _common import add_data_options, recordings


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_data_options(ap)
    ap.add_argument("--priors", default="diffusion,local,limbs",
                    help="comma list of prior names (default diffusion,local,limbs)")
    ap.add_argument("--particles", default="50", help="comma list of particle counts (default 50)")
    ap.add_argument("--frames", type=int, default=60, help="frames tracked per recording (default 60)")
    ap.add_argument("--moves", type=int, default=3, help="Metropolis-Hastings sweeps per frame (default 3)")
    ap.add_argument("--proposal", default="partitioned", help="bootstrap or partitioned (default)")
    ap.add_argument("--scenario", default="multiview", help="multiview (default), occluded or twoview")
    ap.add_argument("--tail", type=float, default=0.1, help="heavy tail of the priors that have one (default 0.1)")
    ap.add_argument("--inflation", type=float, default=2.0, help="every prior's width (default 2)")
    ap.add_argument("--max-test", type=int, default=1, help="held-out recordings tracked (default 1)")
    ap.add_argument("--out", default="compare-priors", help="output folder (default compare-priors/)")
    args = ap.parse_args(argv)

    from tracker import presets
    from tracker.data.simulation import SCENARIOS
    from tracker.app.tracking import expected_runs, markdown_table, run_baselines, run_grid, write_outputs
    from tracker.pipeline import fit_root_model

    t0 = time.perf_counter()
    names = [n for n in args.priors.split(",") if n]
    particles = [int(n) for n in args.particles.split(",") if n]
    if args.scenario not in SCENARIOS or SCENARIOS[args.scenario].cameras < 2:
        raise SystemExit(f"--scenario {args.scenario}: choose from multiview, occluded, twoview")
    train, test = recordings(args)
    test = test[:args.max_test]
    print(f"{len(train)} training recordings; held out: {', '.join(p.name for p in test)}", flush=True)
    priors = {}
    for name in names:
        tail = args.tail if name.removesuffix(presets.MOMENTUM) in presets.TAILED else None
        t = time.perf_counter()
        priors[name] = presets.fit_prior(name, train, fps=args.fps, seed=args.seed, tail=tail,
                                         inflation=args.inflation)
        print(f"  fitted {name} in {time.perf_counter() - t:.1f} s", flush=True)
    root_model = fit_root_model(train)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = run_baselines(test, [args.scenario], 1, ["ransac+kalman"], args.frames, args.seed)
    rows += run_grid(priors, test, [args.scenario], particles, seeds=1, root_model=root_model,
                     max_frames=args.frames, proposal=args.proposal, moves=args.moves, first_seed=args.seed)
    config = {"data": args.data or "synthetic", "tests": [p.name for p in test], "frames": args.frames,
              "scenario": args.scenario, "proposal": args.proposal, "moves": args.moves, "tail": args.tail,
              "inflation": args.inflation, "seed": args.seed}
    expected = expected_runs(names, test, [args.scenario], particles, 1, baselines=["ransac+kalman"])
    summary = write_outputs(rows, out, config, expected)
    print(f"\nMPJPE (mm), {args.scenario}, tracked from the detections alone:\n")
    print(markdown_table(summary))
    print(f"\nwrote {out / 'results.md'}, {out / 'results.json'}, {out / 'mpjpe_vs_particles.png'} "
          f"in {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
