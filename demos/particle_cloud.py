"""One held-out recording tracked, written as a Rerun recording with the particle cloud.

    python demos/particle_cloud.py && rerun particle-cloud/cloud.rrd
    python demos/particle_cloud.py --data /work/shared/data/mocap --frames 150 --particles 100

The preset's prior (``--prior`` for another) and the root model are fitted on every
subject but the held-out one (:meth:`tracker.api.Tracker.fit`); the held-out
recording's detections are simulated for four cameras and tracked from them alone
(:meth:`tracker.api.Tracker.track`).  The recording holds the true and the estimated
skeletons, the particle cloud of every frame (joints coloured by weight), every camera
with its detections and the projected estimate, and time series of ESS, per-frame
MPJPE and log-evidence.  On a machine without a screen, render a picture with
``rerun cloud.rrd --headless --window-size 1000x700 --screenshot-to cloud.png``.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

from _common import add_data_options, add_preset_options, first_walk, preset_of, recordings


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_data_options(ap)
    add_preset_options(ap, "recommended")
    ap.add_argument("--frames", type=int, default=90, help="frames tracked (default 90)")
    ap.add_argument("--log-particles", type=int, default=100, help="particles drawn per frame (default 100)")
    ap.add_argument("--scenario", default="multiview", help="multiview (default), occluded or twoview")
    ap.add_argument("--out", default="particle-cloud", help="output folder (default particle-cloud/)")
    args = ap.parse_args(argv)

    from tracker import Tracker
    from tracker.data.simulation import SCENARIOS, simulated_detections

    t0 = time.perf_counter()
    preset = preset_of(args)
    train, test = recordings(args)
    rec = first_walk(test)
    prep, keypoints, rig, noise = simulated_detections(rec, SCENARIOS[args.scenario], args.seed, args.frames)
    tracker = Tracker(rig, preset=preset, noise_px=SCENARIOS[args.scenario].noise_px,
                      outlier_rate=SCENARIOS[args.scenario].outlier_rate, fps=args.fps, seed=args.seed,
                      log_particles=args.log_particles).fit(train)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rrd = out / "cloud.rrd"
    result = tracker.track(keypoints, truth=prep.positions, rrd=rrd)
    print(f"{rec.name}, {args.scenario}:\n{result.summary()}")
    print(f"wrote {rrd} in {time.perf_counter() - t0:.0f} s; open it with: rerun {rrd}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
