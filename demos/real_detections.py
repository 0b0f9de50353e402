"""A user's path: detection files and a rig in, a track out, no ground truth.

    python demos/real_detections.py
    python demos/real_detections.py --data /work/shared/data/mocap --frames 150

First a held-out recording is turned into what a user's own pipeline writes
(:func:`tracker.data.simulation.write_simulation`): one COCO-17 keypoint file per camera, the
rig (``rig.toml``, Anipose / Pose2Sim form) and, for the check at the end only,
``truth.npz``.  Then those files are tracked as a user's would be: the rig is read, the
detections are read from the folder (matched to the rig's cameras by name), and the
tracker, which has neither the recording nor its skeleton, finds the skeleton, the first
pose and the root from the detections (:class:`tracker.api.Tracker`).  The track is
written as ``track.npz`` (every per-frame array, :class:`tracker.estimates.TrackEstimates`),
``track.csv`` and ``track.bvh`` (Blender).  Last, and apart from the tracking, the track
is scored against ``truth.npz``.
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
    ap.add_argument("--frames", type=int, default=90, help="frames simulated and tracked (default 90)")
    ap.add_argument("--scenario", default="occluded", help="multiview, occluded (default) or twoview")
    ap.add_argument("--out", default="real-detections", help="output folder (default real-detections/)")
    args = ap.parse_args(argv)

    import numpy as np

    from observations import CameraRig, Keypoints2D
    from tracker import Tracker, load_sequence
    from tracker.metrics import mpjpe
    from tracker.data.simulation import write_simulation
    from tracker.data.simulation import SCENARIOS

    t0 = time.perf_counter()
    if args.scenario not in SCENARIOS or SCENARIOS[args.scenario].cameras < 2:
        raise SystemExit(f"--scenario {args.scenario}: choose from multiview, occluded, twoview")
    preset = preset_of(args)
    train, test = recordings(args)
    out = Path(args.out)
    detections = out / "detections"
    rec = first_walk(test)
    written = write_simulation(rec, SCENARIOS[args.scenario], args.seed, detections, args.frames)
    rig_file, truth_file = out / "rig.toml", out / "truth.npz"
    written["rig.toml"].replace(rig_file)
    written["truth.npz"].replace(truth_file)
    written["rig.json"].unlink()
    print(f"{rec.name}, {args.scenario}: wrote {len(list(detections.glob('*.json')))} COCO files to {detections}/, "
          f"{rig_file}, {truth_file}", flush=True)

    # -- the user's side: files in, a track out -------------------------------------
    rig = CameraRig.load(rig_file)
    keypoints = Keypoints2D.load(detections)
    tracker = Tracker(rig, preset=preset, noise_px=SCENARIOS[args.scenario].noise_px, fps=args.fps,
                      seed=args.seed).fit(train)
    result = tracker.track(keypoints)
    paths = [result.save(out / "track.npz"), result.save(out / "track.csv"), result.write_bvh(out / "track.bvh")]
    print(result.summary())
    print(f"skeleton found (bone lengths, m): {np.round(result.result.lengths, 3).tolist()}")
    print(f"wrote {', '.join(map(str, paths))}")

    # -- the check, apart from the tracking -----------------------------------------
    truth = load_sequence(truth_file).positions[:result.n_frames]
    print(f"against {truth_file} (never seen by the tracker): MPJPE {mpjpe(result.joints, truth):.1f} mm, "
          f"done in {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
