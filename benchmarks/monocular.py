"""One camera: the track's absolute and root-aligned error and its depth along the camera ray.

    nice -n 5 python benchmarks/monocular.py [--frames 150] [--seeds 0,1]
        [--subjects cmu_131,hdm05_bk] [--priors recommended,limbs]
        [--root-proposals none,laplace,laplace-all,pnp] [--preset recommended]
        [--floors none,y=0,y=0:ankles,y=0:tilt] [--smooth forward-backward]
        [--skeletons height,true]

Fits the priors (through :func:`benchmarks.presets._fitted`, its cache) and the root model
(:func:`tracker.pipeline.fit_root_model`) on the training subjects of
``benchmarks/presets.py`` (cmu_05, cmu_07, cmu_55, cmu_64, cmu_87, hdm05_bd, hdm05_dg),
then tracks the first ``--frames`` frames of the first recording of each held-out subject
from the ``monocular`` scenario's detections (one camera, 5 px, 5 % dropout, 2 %
outliers; :func:`tracker.pipeline.track_prepared`, the path of ``kinetrack track``), the
root tracked from the detections, once per seed, prior and root proposal.  The filter is
the ``--preset``'s (``recommended`` by default; :data:`tracker.presets.PRESETS`); the
priors are the per-bone diffusion (``local``, inflation 2) and the limb prior (``limbs``,
its own tail and width).  The skeleton is the default adult one scaled to the
subject's height (:func:`tracker.filter.initialise.default_lengths` of
:func:`tracker.filter.initialise.skeleton_height` of the recording's skeleton), not its
true bone lengths; the first pose and root come from the pose-library search and PnP of
:func:`tracker.filter.monocular.initialise_monocular`.

Root proposals (``--root-proposals``; :data:`tracker.pipeline.ROOT_PROPOSALS`): ``none``
(the root model alone), ``laplace`` (the Laplace proposal on the torso keypoints),
``laplace-all`` (on every keypoint), ``pnp`` (the PnP proposal).

Floors (``--floors``): ``none``, or the recordings' floor ``y=0`` with both densities of
:class:`observations.floor.FloorModel` (``y=0``) or one (``y=0:ankles``, ``y=0:tilt``),
fitted on the training subjects (:meth:`observations.floor.FloorModel.fit`).

Skeletons (``--skeletons``): ``height`` (the default adult's at the subject's height, as
above) or ``true`` (the recording's own bone lengths, as ``kinetrack track --skeleton``
gives a person's).

``--smooth`` also smooths each track offline (``forward-backward`` or ``rts``, as
``kinetrack track --smooth``) and adds its MPJPE and root-aligned MPJPE to the row.

Prints one row per recording, seed, prior, proposal and floor: MPJPE, root-aligned MPJPE
(:func:`tracker.metrics.mpjpe`), the pelvis's error along the camera ray (mean of its
absolute value over the frames, and at the last frame, signed: positive is further
away) and across it (mean norm), and frames per CPU second (``time.process_time`` over
the whole track, initialisation included); then the means per prior and proposal.  Runs
on one core (``NUMBA_NUM_THREADS``, ``OMP_NUM_THREADS``, ``OPENBLAS_NUM_THREADS`` set to 1
unless set).
"""
from __future__ import annotations

import argparse
import os

for _var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import copy  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402

from _common import held_out_fold  # noqa: E402


def depth_errors(estimates: np.ndarray, truth: np.ndarray, camera_position: np.ndarray) -> tuple[np.ndarray,
                                                                                                  np.ndarray]:
    """The pelvis's error along the camera ray (signed, metres, positive further from the
    camera) and across it (norm), per frame ``(T,)`` each."""
    err = estimates[:, 0] - truth[:, 0]
    ray = truth[:, 0] - camera_position
    ray /= np.linalg.norm(ray, axis=-1, keepdims=True)
    along = np.sum(err * ray, axis=-1)
    return along, np.linalg.norm(err - along[:, None] * ray, axis=-1)


#: Prior name -> (kind, tail, inflation) where it is not the kind's own defaults.
WIDTHS = {"local": ("local", None, 2.0)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--seeds", default="0,1")
    ap.add_argument("--subjects", default="cmu_131,hdm05_bk", help="held-out subjects (first recording of each)")
    ap.add_argument("--priors", default="local,limbs", help="prior names (default local,limbs)")
    ap.add_argument("--root-proposals", default="none,laplace,laplace-all,pnp")
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--preset", default="recommended", help="the filter's preset (default recommended)")
    ap.add_argument("--floors", default="none",
                    help="floors to compare: none, AXIS=HEIGHT (both densities), AXIS=HEIGHT:ankles or "
                         "AXIS=HEIGHT:tilt (one of them); e.g. none,y=0 (default none)")
    ap.add_argument("--skeletons", default="height", help="height, true or both (default height)")
    ap.add_argument("--smooth", default=None, choices=["rts", "forward-backward"],
                    help="also smooth each track offline and score that")
    args = ap.parse_args()
    warnings.simplefilter("ignore")

    from presets import TRAIN, _fitted

    from tracker import presets
    from tracker.data.simulation import SCENARIOS, simulated_detections
    from tracker.filter.initialise import default_lengths, skeleton_height
    from tracker.metrics import mpjpe
    from tracker.pipeline import fit_root_model, track_prepared

    _, train, tests = held_out_fold(args.subjects, TRAIN, args.fps)
    rec = presets.get(args.preset)
    priors = {}
    for name in args.priors.split(","):
        kind, tail, inflation = WIDTHS.get(name, (name, None, None))
        prior = _fitted(kind, train, args.fps, list(TRAIN))
        presets.set_width(prior, tail, inflation)
        priors[name] = prior
    proposals = [None if p in ("none", "") else p for p in args.root_proposals.split(",")]
    skeletons = args.skeletons.split(",")
    if not set(skeletons) <= {"height", "true"}:
        raise SystemExit(f"--skeletons: expected height and/or true, got {args.skeletons!r}")
    specs = [None if f in ("none", "") else f for f in args.floors.split(",")]
    floors = [None] * len(specs)
    if any(specs):
        from observations.floor import Floor, FloorModel

        fitted = FloorModel.fit([p.positions for p in train], groups=[p.subject for p in train])
        print(f"the floor's densities (training subjects, weighted equally): {fitted.ankle_height!r}, "
              f"{fitted.trunk_tilt!r}")
        for k, spec in enumerate(specs):
            if spec is not None:
                plane, _, part = spec.partition(":")
                floors[k] = FloorModel(Floor.parse(plane), part in ("", "ankles") and fitted.ankle_height,
                                       part in ("", "tilt") and fitted.trunk_tilt)
    root_model = fit_root_model(train)
    seeds = [int(s) for s in args.seeds.split(",")]
    sc = SCENARIOS["monocular"]
    print(f"train {', '.join(TRAIN)}; test {', '.join(f'{p.name} ({p.subject})' for p in tests)}; "
          f"{args.frames} frames; seeds {seeds}; monocular scenario; {rec.n_particles} particles, {rec.proposal}, "
          f"{rec.moves} sweeps of moves; NUMBA_NUM_THREADS={os.environ['NUMBA_NUM_THREADS']}", flush=True)
    for prep in tests:
        h = skeleton_height(prep.lengths)
        print(f"  {prep.name}: skeleton the default one at the subject's height {h:.3f} m "
              f"(bone lengths {1e3 * np.mean(np.abs(default_lengths(h) - prep.lengths)):.0f} mm off the true "
              "ones on average)", flush=True)
    print()
    smoothed = f" | {args.smooth} MPJPE (mm) | {args.smooth} root-aligned (mm)" if args.smooth else ""
    print("| recording | seed | prior | root proposal | MPJPE (mm) | root-aligned (mm) | depth mean abs (mm) "
          f"| depth last (mm) | lateral (mm) | frames/CPU s{smoothed} |")
    print("|---|---:|---|---|---:|---:|---:|---:|---:|---:|" + "---:|---:|" * bool(args.smooth))
    rows = []
    for prep in tests:
        height = skeleton_height(prep.lengths)
        for seed in seeds:
            p, kp, rig, _ = simulated_detections(prep, sc, seed, args.frames)
            truth = p.positions[:kp.n_frames]
            for pname, prior0 in priors.items():
                for proposal, (spec, floor), skeleton in [(q, f, k) for q in proposals for f in zip(specs, floors)
                                                          for k in skeletons]:
                    prior = copy.deepcopy(prior0)
                    c0 = time.process_time()
                    given = dict(lengths=prep.lengths) if skeleton == "true" else dict(height=height)
                    res, s = track_prepared(prep, prior, sc, rec.n_particles, seed=seed, root_model=root_model,
                                            max_frames=args.frames, proposal=rec.proposal, moves=rec.moves,
                                            root_proposal=proposal, floor=floor, smooth=args.smooth, **given)
                    cpu = time.process_time() - c0
                    along, across = depth_errors(res.estimates, truth, rig[0].position)
                    label = ((proposal or "none") + ("" if floor is None else f", floor {spec}")
                             + (", true skeleton" if skeleton == "true" else ""))
                    row = (p.name, seed, pname, label, mpjpe(res.estimates, truth),
                           mpjpe(res.estimates, truth, root_aligned=True), 1e3 * np.mean(np.abs(along)),
                           1e3 * along[-1], 1e3 * np.mean(across), s["frames"] / cpu)
                    if args.smooth:
                        row += (mpjpe(res.smoothed, truth), mpjpe(res.smoothed, truth, root_aligned=True))
                    rows.append(row)
                    print("| {} | {} | {} | {} | {:.1f} | {:.1f} | {:.0f} | {:+.0f} | {:.0f} | {:.1f} |".format(*row[:10])
                          + "".join(f" {v:.1f} |" for v in row[10:]), flush=True)
    print()
    print("| prior | root proposal | MPJPE (mm) | root-aligned (mm) | worst root-aligned (mm) | depth mean abs (mm) "
          f"| lateral (mm) | frames/CPU s{smoothed} |")
    print("|---|---|---:|---:|---:|---:|---:|---:|" + "---:|---:|" * bool(args.smooth))
    for pname in priors:
        for label in dict.fromkeys(r[3] for r in rows):
            sel = np.array([r[4:] for r in rows if r[2] == pname and r[3] == label])
            print(f"| {pname} | {label} | {sel[:, 0].mean():.1f} | {sel[:, 1].mean():.1f} | "
                  f"{sel[:, 1].max():.1f} | {sel[:, 2].mean():.0f} | {sel[:, 4].mean():.0f} | {sel[:, 5].mean():.1f} |"
                  + "".join(f" {v:.1f} |" for v in sel[:, 6:].mean(0)))


if __name__ == "__main__":
    main()
