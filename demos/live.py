"""The step API on a live stream: one frame of detections in, that frame's estimate out.

    python demos/live.py                       # the realtime preset, as fast as it goes
    python demos/live.py --pace 30             # frames arrive at 30 frames/s, as from cameras
    python demos/live.py --data /work/shared/data/mocap --frames 300
    python demos/live.py --smooth window       # each frame refined as it comes (window:2: 2 frames late)

A held-out recording's detections are simulated for four cameras and handed over one
frame at a time, as a capture loop would, to :meth:`tracker.api.Tracker.step`.  The
track starts once the first frames are in (their triangulations give the skeleton and
the first pose, see :mod:`tracker.api`); from then on every call returns its own
frame's estimate (with ``--smooth window:LAG``, the estimate of the frame ``LAG``
before).  Prints one line every ``--every`` frames (the hip centre, the
spread of the cloud, the ESS and the frame's latency) and, at the end, the latency and
the error of the whole stream; a slow frame is one the tracker took longer for than
the stream's frame interval.
"""
from __future__ import annotations

import argparse
import time

from _common import add_data_options, add_preset_options, first_walk, preset_of, recordings


def camera_stream(keypoints, pace: float | None):
    """Frames ``(uv, visible, confidence)`` one at a time, at ``pace`` frames/s (as fast as
    asked for without one)."""
    start = time.perf_counter()
    for k in range(keypoints.n_frames):
        if pace:
            wait = start + k / pace - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
        yield keypoints.frame(k)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_data_options(ap)
    add_preset_options(ap, "realtime")
    ap.add_argument("--frames", type=int, default=120, help="frames streamed (default 120)")
    ap.add_argument("--pace", type=float, default=None, help="frames per second the stream delivers (default: "
                                                            "as fast as the tracker takes them)")
    ap.add_argument("--every", type=int, default=15, help="print every N-th frame (default 15)")
    args = ap.parse_args(argv)

    import numpy as np

    from tracker import Tracker
    from tracker.metrics import mpjpe
    from tracker.data.simulation import SCENARIOS, simulated_detections

    preset = preset_of(args)
    train, test = recordings(args)
    rec = first_walk(test)
    prep, keypoints, rig, _ = simulated_detections(rec, SCENARIOS["multiview"], args.seed, args.frames)
    tracker = Tracker(rig, preset=preset, fps=args.fps, seed=args.seed).fit(train)
    print(f"{rec.name}: {keypoints.n_frames} frames from {len(rig)} cameras; {preset.summary()}", flush=True)

    latency, estimates, start = [], {}, None
    for k, frame in enumerate(camera_stream(keypoints, args.pace)):
        t0 = time.perf_counter()
        est = tracker.step(frame)
        latency.append(time.perf_counter() - t0)
        if start is None and tracker.started:
            start = k                                     # the call that started the track
        if est is None:
            print(f"frame {k:4d}: starting ({k + 1} frames in)")
            continue
        estimates[est.frame] = est.joints
        if est.frame % args.every == 0 or k == keypoints.n_frames - 1:
            hip = np.round(est.joints[0], 2).tolist()
            print(f"frame {est.frame:4d}: hip centre {hip} m, spread {1e3 * np.mean(est.spread):5.1f} mm, "
                  f"ESS {est.ess:5.1f}, {1e3 * latency[-1]:5.1f} ms")
    track = tracker.result(truth=prep.positions)          # every frame, the start's included
    lat = np.array(latency[start + 1:]) * 1e3
    interval = 1e3 / (args.pace or args.fps)
    print(f"\n{len(estimates)} frames estimated as they came, {track.n_frames} in the track")
    print(f"the start: {1e3 * latency[start]:.0f} ms (the first {start + 1} frames tracked at once)")
    if lat.size:
        print(f"every frame after it: median {np.median(lat):.1f} ms, 95th percentile {np.percentile(lat, 95):.1f} "
              f"ms; {int(np.sum(lat > interval))} of {lat.size} slower than the {interval:.0f} ms between frames")
    print(f"MPJPE of the stream {mpjpe(track.joints, prep.positions[:track.n_frames]):.1f} mm")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
