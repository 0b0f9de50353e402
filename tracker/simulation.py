"""Simulated detections written as a user's files: a rig, COCO-17 JSON per camera, the truth.

:func:`write_simulation` makes from a recording exactly what :func:`tracker.tracking.track_prepared`
simulates (the same centring, rig, detector and random stream for a seed) and writes it in
the formats a user's own pipeline produces, so the real-input path
(``kinetrack track --keypoints DIR --rig DIR/rig.toml --truth DIR/truth.npz``) can be run
and scored end to end:

- ``rig.json`` (kinetrack's) and ``rig.toml`` (Anipose / Pose2Sim form), metres;
- ``<camera>.json``: COCO-17 keypoint results, one per camera, image ids = frame numbers,
  keypoint confidence 1 where detected;
- ``truth.npz``: ``joints (T, 15, 3)`` in metres in the rig's frame at the detections'
  frame rate (also readable as a recording: ``positions``, ``fps``, ``metadata``).

COCO-17 has no pelvis or neck: a reader rebuilds them from the hips and shoulders, so
those two joints come back as the midpoints of the detected hips and shoulders, not as
the simulated pelvis and neck detections.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from tracker.body import JOINTS
from tracker.dataset import Prepared

__all__ = ["write_simulation"]


def write_simulation(prep: Prepared, scenario, seed: int, out_dir, frames: int | None = None) -> dict[str, Path]:
    """Simulate ``scenario``'s detections of ``prep`` with ``seed`` and write them to
    ``out_dir`` (module docstring).  Returns the written paths by role."""
    from observations.coco import write_coco_json
    from tracker.io import npz
    from observations.atomic import atomic_save_npz
    from tracker.tracking import simulated_detections

    t = len(prep.positions) if frames is None else min(int(frames), len(prep.positions))
    if t < 2:
        raise ValueError(f"--frames: at least 2 frames to simulate, got {t}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    prep, kp, rig, _ = simulated_detections(prep, scenario, seed, t)
    truth = prep.positions[:t]
    paths = {"rig.json": rig.save(out / "rig.json"), "rig.toml": rig.save(out / "rig.toml")}
    for c, name in enumerate(rig.names):
        conf = kp.visible[c].astype(float)
        paths[f"{name}.json"] = write_coco_json(out / f"{name}.json", kp.uv[c], kp.visible[c], conf)
    meta = {"format": npz.FORMAT, "version": npz.VERSION, "joints": list(JOINTS),
            "subject": prep.subject, "action": prep.action, "name": prep.name, "source": "",
            "issues": "", "meta": {"scenario": scenario.name, "seed": int(seed)}}
    paths["truth.npz"] = atomic_save_npz(out / "truth.npz", joints=truth, positions=truth,
                                         fps=np.float64(prep.fps), metadata=np.array(json.dumps(meta)))
    return paths
