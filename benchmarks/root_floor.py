"""How well the detections place the pelvis causally: the floor under a tracked root.

    python benchmarks/root_floor.py [--test cmu_131 hdm05_bk] [--frames 150] [--seeds 2]
        [--scenario multiview] [--sigma-acc 1 2 4 8] [--no-tracker]

For the first recording of each ``--test`` subject and seeds ``0 .. --seeds - 1``, the
detections :func:`tracker.pipeline.track_prepared` simulates (the same rig, detector and
random stream) are triangulated (RANSAC, :func:`tracker.baseline.triangulation.run_baseline`)
and the pelvis (the hip midpoint) is placed

- per frame, as triangulated (``raw``);
- causally, by the baseline's constant-velocity Kalman filter with its default
  acceleration noise and with each ``--sigma-acc`` (m/s^2), and with the tracker's root
  model's own (its per-axis translation noise, metres per frame, times fps^2; the root
  model is fitted on the benchmarks' training subjects, :data:`TRAIN`);
- offline, by the RTS smoother (``rts``);
- by the tracker itself (the ``recommended`` preset, its prior fitted on :data:`TRAIN`;
  skipped with ``--no-tracker``).

Prints the mean pelvis error (mm) of each, per recording and seed, then their means.  A
causal filter trades lag against noise: if no acceleration noise brings the pelvis much
below the default's error, the detections and a constant-velocity model do not place
the root better causally, whatever the sampler.
"""
from __future__ import annotations

import argparse
import copy
import os
import warnings

for _var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

from _common import corpus_root  # noqa: E402

TRAIN = ("cmu_05", "cmu_07", "cmu_55", "cmu_64", "cmu_87", "hdm05_bd", "hdm05_dg")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--test", nargs="+", default=["cmu_131", "hdm05_bk"])
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--scenario", default="multiview")
    ap.add_argument("--sigma-acc", type=float, nargs="+", default=[1.0, 2.0, 4.0, 8.0])
    ap.add_argument("--no-tracker", action="store_true", help="leave out the tracker's own pelvis")
    a = ap.parse_args()
    from tracker import presets
    from tracker.baseline.triangulation import run_baseline
    from tracker.body import JOINT_INDEX
    from tracker.data.dataset import prepare, select_subjects
    from tracker.data.io import load_corpus
    from tracker.data.simulation import SCENARIOS, simulated_detections
    from tracker.pipeline import fit_root_model, track_prepared

    if a.scenario not in SCENARIOS or SCENARIOS[a.scenario].cameras < 2:
        raise SystemExit(f"--scenario: one of {', '.join(k for k, v in SCENARIOS.items() if v.cameras > 1)}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")              # truncated last frames are reported by the loader
        seqs = load_corpus(corpus_root())
    train = [prepare(s, 30.0) for s in select_subjects(seqs, TRAIN)]
    root_model = fit_root_model(train)
    model_acc = float(np.mean(root_model.sigma_translation_)) * 30.0 ** 2
    prior = None
    if not a.no_tracker:
        preset = presets.get("recommended")
        print("fitting the recommended prior on the training subjects", flush=True)
        prior = presets.fit_prior(preset.prior, train, fps=30.0)
        presets.set_width(prior, preset.tail, preset.inflation)
    pelvis = JOINT_INDEX["pelvis"]
    columns = ["raw", "kalman (default)"] + [f"kalman {s:g}" for s in a.sigma_acc]
    columns += [f"kalman {model_acc:.2f} (root model)", "rts"] + ([] if prior is None else ["tracker"])
    print(f"pelvis error (mm), {a.scenario}, {a.frames} frames; acceleration noise in m/s^2")
    print("| recording | seed | " + " | ".join(columns) + " |")
    print("|---|---:|" + "---:|" * len(columns))
    rows = []
    for subject in a.test:
        rec = next((s for s in seqs if s.subject == subject), None)
        if rec is None:
            raise SystemExit(f"--test {subject}: no such subject in the corpus")
        test = prepare(rec, 30.0)
        for seed in range(a.seeds):
            prep, kp, rig, noise = simulated_detections(test, SCENARIOS[a.scenario], seed, a.frames)
            truth = prep.positions[:a.frames, pelvis]

            def err(joints):
                return 1e3 * float(np.linalg.norm(joints[:, pelvis] - truth, axis=-1).mean())

            row = [err(run_baseline(kp, rig, noise.sigma_px, 30.0, "ransac").joints),
                   err(run_baseline(kp, rig, noise.sigma_px, 30.0, "ransac+kalman").joints)]
            row += [err(run_baseline(kp, rig, noise.sigma_px, 30.0, "ransac+kalman", sigma_acc=s).joints)
                    for s in a.sigma_acc + [model_acc]]
            row.append(err(run_baseline(kp, rig, noise.sigma_px, 30.0, "ransac+rts").joints))
            if prior is not None:
                p = presets.get("recommended")
                res, _ = track_prepared(test, copy.deepcopy(prior), SCENARIOS[a.scenario], p.n_particles, seed=seed,
                                        root_model=root_model, max_frames=a.frames, proposal=p.proposal,
                                        moves=p.moves)
                row.append(err(res.estimates))
            rows.append(row)
            print(f"| {test.name} | {seed} | " + " | ".join(f"{v:.1f}" for v in row) + " |", flush=True)
    print("| mean | | " + " | ".join(f"{v:.1f}" for v in np.mean(rows, axis=0)) + " |")


if __name__ == "__main__":
    main()
