"""``kinetrack simulate SEQUENCE --out DIR``: a simulated rig's detections of a recording,
written as a user's files (:func:`tracker.data.simulation.write_simulation`)."""
from __future__ import annotations

import argparse
from pathlib import Path

from tracker.app.options import REQUIRED, DetectionOptions, FitOptions, OutputOptions, RecordingOptions

__all__ = ["add_parser", "run"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``simulate`` on an ``argparse`` sub-parser set."""
    p = subparsers.add_parser("simulate", help="simulate a rig's detections of a recording, written as COCO "
                                               "JSON per camera, rig.json, rig.toml and truth.npz")
    p.add_argument("sequence", help="a recording (.amc, .bvh, .cdf, .npz)")
    DetectionOptions.add_to(p, "scenario")
    FitOptions.add_to(p, "seed", "fps")
    RecordingOptions.add_to(p)
    OutputOptions.add_to(p, "out", out=REQUIRED)
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Write the detections, the rig and the truth into ``--out``; 0.

    Raises
    ------
    ValueError
        An unknown scenario, or an ``--out`` that is a file.
    """
    from tracker.data.dataset import prepare
    from tracker.data.io import load_sequence
    from tracker.data.simulation import SCENARIOS, write_simulation

    scenario = DetectionOptions.from_args(args).scenario
    fit, rec = FitOptions.from_args(args), RecordingOptions.from_args(args)
    if scenario not in SCENARIOS:
        raise ValueError(f"--scenario: unknown scenario {scenario!r}; choose from {sorted(SCENARIOS)}")
    where = OutputOptions.from_args(args).out
    out = Path(where)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {where}: exists and is not a folder")
    prep = prepare(load_sequence(args.sequence, fps=rec.seq_fps), fit.fps)
    paths = write_simulation(prep, SCENARIOS[scenario], fit.seed, out, rec.frames)
    print(f"{prep.name}: {scenario}, seed {fit.seed}: wrote {', '.join(sorted(paths))} to {out}/")
    print(f"track them with: kinetrack track --keypoints {out} --rig {out / 'rig.toml'} "
          f"--truth {out / 'truth.npz'}   (the shipped prior; --prior chooses another)")
    return 0
