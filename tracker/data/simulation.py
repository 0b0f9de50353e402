"""Simulated detections: the scenarios, the detections a seed gives in one, and those
detections written as a user's files (a rig, COCO-17 JSON per camera, the truth).

A *scenario* says what the cameras see:

============  =======  ==========  =======  ========  =====  ==========================
name          cameras  noise (px)  dropout  outliers  swaps  meaning
============  =======  ==========  =======  ========  =====  ==========================
multiview     4        5           0.05     0.02      0.00   a calibrated studio
monocular     1        5           0.05     0.02      0.00   one view: depth is ambiguous
occluded      4        8           0.30     0.10      0.03   heavy occlusion and clutter
twoview       2        5           0.05     0.02      0.00   two of the studio's cameras,
                                                           90 degrees apart
============  =======  ==========  =======  ========  =====  ==========================

"noise" is the mean per-axis pixel noise; per joint it follows the proportions of COCO's
keypoint sigmas (hips the loosest, the head the tightest).

**Capture volume.**  Simulated detections come from the rig
:meth:`observations.camera.CameraRig.covering` (``n`` cameras placed so that a person
anywhere within 3 m of the centre is seen whole), and a recording is first shifted
horizontally so that the middle of its tracked root path is the centre of the volume.
The shift moves nothing a pose prior sees.

:func:`write_simulation` makes from a recording exactly what :func:`tracker.pipeline.track_prepared`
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
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from observations.camera import CameraRig
from observations.keypoints import DetectorNoise, coco_sigma_px, simulate
from tracker.body import JOINTS
from tracker.data.dataset import Prepared

__all__ = ["Scenario", "SCENARIOS", "detector_noise", "capture_rig", "centred", "simulated_detections",
           "write_simulation"]


@dataclass(frozen=True)
class Scenario:
    """Camera count and detector errors of a tracking setting."""

    name: str
    cameras: int = 4
    noise_px: float = 5.0
    dropout: float = 0.05
    outlier_rate: float = 0.02
    swap_rate: float = 0.0
    ring: int | None = None     # the cameras are the first ``cameras`` of a ring of this many


SCENARIOS = {
    "multiview": Scenario("multiview", 4, 5.0, 0.05, 0.02, 0.0),
    "monocular": Scenario("monocular", 1, 5.0, 0.05, 0.02, 0.0),
    "occluded": Scenario("occluded", 4, 8.0, 0.30, 0.10, 0.03),
    "twoview": Scenario("twoview", 2, 5.0, 0.05, 0.02, 0.0, ring=4),
}


def detector_noise(sc: Scenario) -> DetectorNoise:
    """COCO-shaped per-joint noise whose mean is ``sc.noise_px``."""
    base = coco_sigma_px()
    return DetectorNoise(base * (sc.noise_px / base.mean()), sc.dropout, sc.outlier_rate, sc.swap_rate)


_RIGS: dict[tuple[int, int], CameraRig] = {}


def capture_rig(n_cameras: int, ring: int | None = None) -> CameraRig:
    """The simulation rig with ``n_cameras`` covering a 3 m capture volume (cached): the
    first ``n_cameras`` of a ring of ``ring`` (default ``n_cameras``) placed by
    :meth:`observations.camera.CameraRig.covering`."""
    ring = n_cameras if ring is None else int(ring)
    if n_cameras < 1 or ring < n_cameras:
        raise ValueError(f"cameras must be between 1 and the ring's {ring}, got {n_cameras}")
    if (n_cameras, ring) not in _RIGS:
        full = CameraRig.covering(3.0, n=ring, min_views=min(2, ring))
        _RIGS[n_cameras, ring] = full if ring == n_cameras else CameraRig(list(full)[:n_cameras])
    return _RIGS[n_cameras, ring]


def centred(prep: Prepared, n_frames: int | None = None) -> Prepared:
    """The recording shifted horizontally (x, z) so that the middle of the range of its
    root path over the first ``n_frames`` frames is the origin."""
    t = prep.translation[:n_frames]
    shift = np.zeros(3)
    shift[[0, 2]] = 0.5 * (t[:, [0, 2]].min(axis=0) + t[:, [0, 2]].max(axis=0))
    return replace(prep, positions=prep.positions - shift, translation=prep.translation - shift)


def simulated_detections(prep: Prepared, scenario: Scenario, seed: int = 0, max_frames: int | None = None):
    """The detections a seed gives in a scenario, as every command simulates them.

    The recording is cut to ``max_frames``, centred (:func:`centred`) and seen by
    ``capture_rig(scenario.cameras, scenario.ring)`` through ``detector_noise(scenario)``
    with the generator of the first child of ``numpy.random.SeedSequence(seed).spawn(2)``
    (the filter draws from the second): the tracker, the triangulation baseline and
    ``kinetrack simulate`` see the same detections for the same seed.

    Returns
    -------
    prep : Prepared, centred
    keypoints : Keypoints2D
    rig : CameraRig
    noise : DetectorNoise
    """
    t = prep.positions.shape[0] if max_frames is None else min(max_frames, prep.positions.shape[0])
    if t < 2:
        raise ValueError(f"{prep.name}: a sequence to track needs at least 2 frames, got {t}")
    prep = centred(prep, t)
    obs_seq, _ = np.random.SeedSequence(seed).spawn(2)
    rig = capture_rig(scenario.cameras, scenario.ring)
    noise = detector_noise(scenario)
    keypoints = simulate(prep.positions[:t], rig, noise, np.random.default_rng(obs_seq))
    return prep, keypoints, rig, noise


def write_simulation(prep: Prepared, scenario, seed: int, out_dir, frames: int | None = None) -> dict[str, Path]:
    """Simulate ``scenario``'s detections of ``prep`` with ``seed`` and write them to
    ``out_dir`` (module docstring).  Returns the written paths by role."""
    from observations.coco import write_coco_json
    from tracker.data.io import npz
    from observations.atomic import atomic_save_npz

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
