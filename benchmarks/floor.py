"""The floor's densities, fitted on the training recordings.

    python benchmarks/floor.py [--fps 30] [--components 3]

Fits :meth:`observations.floor.FloorModel.fit` (the ankle-height and trunk-tilt mixtures)
on every frame of the training subjects of ``benchmarks/presets.py``, each subject
weighted equally (the recordings' floor is ``y = 0``), and prints both mixtures (the
values of :data:`observations.floor.DEFAULT_ANKLE_HEIGHT` and ``DEFAULT_TRUNK_TILT``),
the quantiles of the ankle heights per subject, and each subject's mean log-density.
"""
from __future__ import annotations

import argparse
import warnings

import numpy as np

from _common import held_out_fold


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--components", type=int, default=3)
    ap.add_argument("--subjects", default="cmu_131,hdm05_bk", help="held-out subjects")
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    from presets import TRAIN

    from observations.floor import ANKLES, Floor, FloorModel

    _, train, tests = held_out_fold(args.subjects, TRAIN, args.fps)
    floor = Floor.parse("y=0")
    fitted = FloorModel.fit([p.positions for p in train], floor, groups=[p.subject for p in train],
                            n_components=args.components)
    model, tilt = fitted.ankle_height, fitted.trunk_tilt
    print(f"{len(train)} training recordings, {2 * sum(len(p.positions) for p in train)} ankle heights: {model!r}")
    print(f"trunk tilt: {tilt!r}")
    print("DEFAULT_TRUNK_TILT =", {k: [round(x, 4) for x in v] for k, v in tilt.to_dict().items()})
    print("DEFAULT_ANKLE_HEIGHT =", {k: [round(x, 4) for x in v] for k, v in model.to_dict().items()})
    print()
    print("| subject | ankle height 5 / 25 / 50 / 95 % (mm) | mean log-density |")
    print("|---|---|---:|")
    by = {}
    for p in list(train) + list(tests):
        by.setdefault(p.subject, []).append(floor.heights(p.positions[:, ANKLES]).ravel())
    for subject, hs in by.items():
        x = np.concatenate(hs)
        q = np.percentile(x, [5, 25, 50, 95]) * 1e3
        print(f"| {subject}{' (held out)' if subject in args.subjects.split(',') else ''} | "
              f"{' / '.join(f'{v:.0f}' for v in q)} | {model.log_density(x).mean():.2f} |")


if __name__ == "__main__":
    main()
