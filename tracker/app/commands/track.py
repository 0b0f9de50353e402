"""``kinetrack track``: track one person, from 2D detections (``--keypoints``, ``--rig``)
or from detections simulated from a recording, with a preset's settings
(:mod:`tracker.presets`) and the single options given over them."""
from __future__ import annotations

import argparse
from pathlib import Path

from tracker import presets
from tracker.app.console import check_writable, error, info, progress_bar
from tracker.app.fitting import (check_tail, describe_provenance, fit_named_prior, inflate, load_recordings, prepared,
                                 takes_tail)
from tracker.app.options import (DetectionOptions, FilterOptions, FitOptions, OutputOptions, PriorOptions,
                                 RecordingOptions, SubjectOptions)

__all__ = ["add_parser", "run", "lost_track_status", "write_track", "DEGENERATE_FAILURE"]

#: A track whose frames are more than this fraction degenerate (no particle explained the
#: detections at all) is reported as failed: exit status 1, after its outputs are written.
DEGENERATE_FAILURE = 0.5


def _read_model_file(prior: str):
    """The prior in the model file ``prior`` names, read once before the settings are
    printed (so that they can say whether its kind takes the preset's tail); ``None`` for
    a prior name, or a file that cannot be read, which the load that follows refuses with
    its own message."""
    if not prior.endswith(".npz") or not Path(prior).is_file():
        return None
    from priors.persist import load_prior
    from tracker import body

    try:
        return load_prior(prior, bones=body.BONES)
    except (ValueError, OSError):
        return None


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``track`` on an ``argparse`` sub-parser set."""
    p = subparsers.add_parser("track", help="track a person from 2D detections (--keypoints, --rig), or from "
                                            "detections simulated from a recording")
    p.add_argument("sequence", nargs="?", default=None,
                   help="a recording (.amc, .bvh, .cdf, .npz) to simulate detections from; it only scores the "
                        "track (without --oracle-root)")
    FitOptions.add_to(p)
    PriorOptions.add_to(p, "prior", "tail", "inflation", "momentum_reset")
    SubjectOptions.add_to(p, "train")
    FilterOptions.add_to(p)
    DetectionOptions.add_to(p, "keypoints", "rig", "rig_scale", "truth", "cameras", "noise_px", "dropout",
                            "outlier_rate", "swap_rate", "height", "skeleton", "floor")
    RecordingOptions.add_to(p)
    OutputOptions.add_to(p, "estimates", "bvh", "trc", "rrd", "log_particles", "json")
    p.set_defaults(func=run)
    return p


def _track_inputs(det: DetectionOptions, frames: int | None):
    """The rig and detections of ``--keypoints`` / ``--rig`` (the first ``frames``)."""
    from observations.camera import CameraRig
    from observations.detections import load_detections

    if not (det.keypoints and det.rig):
        raise ValueError("--keypoints and --rig go together")
    rig = CameraRig.load(det.rig, translation_scale=det.rig_scale)
    keypoints = load_detections(det.keypoints, camera_names=rig.names)
    if frames is not None:
        conf = keypoints.confidence
        keypoints = type(keypoints)(keypoints.uv[:, :frames], keypoints.visible[:, :frames],
                                    None if conf is None else conf[:, :frames],
                                    keypoints.settings, keypoints.camera_names)
    return rig, keypoints


def write_track(outs: OutputOptions, smooth: str | None, res, fps: float, meta: dict) -> list[Path]:
    """``--estimates`` (.npz or .csv), ``--bvh`` and ``--trc`` of a finished track (its
    smoothed track when it was smoothed offline); the paths written."""
    from tracker.estimates import TrackEstimates

    if not (outs.estimates or outs.bvh or outs.trc):
        return []
    smoothed = res.smoothed is not None         # the offline track replaces the causal one
    est = TrackEstimates.from_result(res, fps, dict(meta, smoothed=smooth) if smoothed else meta,
                                     smoothed=smoothed)
    written = []
    if outs.estimates:
        written.append(est.save(outs.estimates))
    if outs.bvh:
        written.append(est.write_bvh(outs.bvh))
    if outs.trc:
        written.append(est.write_trc(outs.trc))
    return written


def lost_track_status(summary: dict) -> int:
    """0, or 1 with one line on stderr when most frames of a track were degenerate (a
    wrong rig, detections of another person or another scale): the numbers written are
    then not a track of the person, and a script must not take them for one."""
    bad, frames = summary["degenerate_frames"], summary["frames"]
    if bad > DEGENERATE_FAILURE * frames:
        error(f"{bad} of {frames} frames were degenerate (no particle explained the detections): the track "
              "failed; check that the rig and the detections belong together (camera names, units: --rig-scale)")
        return 1
    if bad:
        info(f"warning: {bad} of {frames} frames were degenerate")
    return 0


def run(args: argparse.Namespace) -> int:
    """Track a person: from ``--keypoints`` and ``--rig`` (the recording, ``--truth``, only
    scores), or from detections simulated from a recording (``sequence``), which then
    only scores too, unless ``--oracle-root`` hands its root to the filter.

    Returns
    -------
    int
        0, or 1 for a lost track (:func:`lost_track_status`).

    Raises
    ------
    ValueError, FileNotFoundError
        Contradictory or bad inputs, before any work where the options show them.
    """
    from observations.keypoints import DetectorNoise, KeypointLikelihood, coco_sigma_px
    from tracker import body
    from tracker.data.dataset import prepare
    from tracker.data.io import load_sequence
    from tracker.pipeline import fit_root_model, run_summary, track_detections, track_prepared
    from tracker.presets import check_prior_name

    fit, width, flt = FitOptions.from_args(args), PriorOptions.from_args(args), FilterOptions.from_args(args)
    det, rec, outs = DetectionOptions.from_args(args), RecordingOptions.from_args(args), OutputOptions.from_args(args)
    train_subjects = SubjectOptions.from_args(args).train
    preset = flt.resolve(width)
    loaded = _read_model_file(preset.prior)
    dropped = width.tail is None and preset.tail is not None and loaded is not None and not takes_tail(loaded)
    if dropped:           # the preset's tail, not asked for, and a model file of a kind without one
        preset = preset.replace(tail=None)
    n, oracle = preset.n_particles, flt.oracle_root
    info(f"settings: preset {preset.summary()}"
         + (f" (the preset's tail is not used: {preset.prior} has no heavy tail)" if dropped else ""))
    check_tail(preset.tail, [preset.prior])
    real = bool(det.keypoints or det.rig)
    if real and args.sequence:
        raise ValueError("give a recording to simulate detections from, or --keypoints and --rig, not both "
                         "(a recording to score real detections against is --truth)")
    if not real and not args.sequence:
        raise ValueError("nothing to track: give --keypoints DETS --rig RIG, or a recording to simulate from")
    if det.truth and not real:
        raise ValueError("--truth scores real detections (--keypoints); a simulated recording is its own truth")
    if oracle and real and not det.truth:
        raise ValueError("--oracle-root needs the true root: a recording (--truth) beside --keypoints")
    outputs = {name: check_writable(getattr(outs, name), f"--{name}")
               for name in ("rrd", "json", "estimates", "bvh", "trc")}
    if outputs["estimates"] is not None and outputs["estimates"].suffix.lower() not in (".npz", ".csv"):
        raise ValueError(f"--estimates {outs.estimates}: expected a .npz or .csv file")
    rig = keypoints = None
    if real:
        rig, keypoints = _track_inputs(det, rec.frames)
    from tracker.resources import check_memory

    cameras = len(rig) if real else det.cameras
    check_memory(n, cameras, "--particles", n_frames=keypoints.n_frames if real else (rec.frames or 0),
                 keep_history=preset.smooth == "particles", bundle=preset.smooth == "bundle")
    if det.height is not None and (cameras >= 2 or oracle):
        raise ValueError("--height sets the skeleton of a one-camera track; with two cameras or more (or "
                         "--oracle-root) the skeleton is measured, not given")
    lengths = None
    if det.skeleton is not None:
        if det.height is not None:
            raise ValueError("--skeleton gives the bone lengths, --height scales the default ones: not both")
        if oracle:
            raise ValueError("--skeleton gives the bone lengths; --oracle-root hands the true ones in")
        from tracker.skeleton import load_lengths

        lengths = load_lengths(det.skeleton)
    if det.floor is not None and oracle:
        raise ValueError("--floor shapes the tracked root; --oracle-root hands the true one in")
    from tracker.pipeline import check_smoother

    check_smoother(preset.smooth, cameras, "the rig" if real else f"--cameras {cameras}")
    if not oracle and cameras < 2:
        from tracker.filter.initialise import DEFAULT_HEIGHT, skeleton_height
        from tracker.pipeline import MONOCULAR_ROOT_PROPOSAL

        height = DEFAULT_HEIGHT if det.height is None else det.height
        info((f"one camera: the skeleton of {det.skeleton} (standing {skeleton_height(lengths):.2f} m)"
              if lengths is not None else f"one camera: the default adult skeleton at {height:.2f} m"
              + (" (the default height; --height or --skeleton gives the person's)" if det.height is None else ""))
             + ", the first pose searched over a pose library and placed by PnP, root proposal "
             + (MONOCULAR_ROOT_PROPOSAL or "the root model alone")
             + "; one view does not hold the depth: measured, the track drifts by decimetres to metres "
             "along the camera ray over 150 frames (docs/results/tracking.md)")
        if det.floor is not None:
            info("--floor with one camera: measured, the floor made one camera's track worse, not better "
                 "(163.7 against 137.7 mm root-aligned; docs/results/tracking.md, 'The floor')")
    truth_path = det.truth or args.sequence
    prep = prepare(load_sequence(truth_path, fps=rec.seq_fps), fit.fps) if truth_path else None
    from priors import pretrained as shipped

    pretrained = (width.prior is None and not fit.data and not train_subjects
                  and shipped.path(preset.prior) is not None)
    model_file = pretrained or preset.prior.endswith(".npz")
    if not model_file:
        check_prior_name(preset.prior, "--prior")
    train = None
    if not model_file or train_subjects or fit.data:
        seqs = load_recordings(fit.data, train_subjects, fit.fps)
        if train_subjects is None and prep is not None and prep.subject:
            seqs = [s for s in seqs if s.subject != prep.subject]
        if not seqs:
            raise ValueError("no training recordings left (all belong to the tracked subject)")
        train = prepared(seqs, fit.fps)
    if model_file:
        from priors.base import check_frame_rate
        from priors.persist import load_prior

        if pretrained:
            prior = shipped.load_pretrained(preset.prior, bones=body.BONES)
            info(f"prior: the shipped pretrained prior ({describe_provenance(prior.provenance_)}); "
                 "--prior or --data chooses another")
            check_frame_rate(prior, fit.fps, f"the shipped prior {shipped.SHIPPED[preset.prior].name}", "--fps")
        else:
            prior = loaded if loaded is not None else load_prior(preset.prior, bones=body.BONES)
            check_frame_rate(prior, fit.fps, f"--prior {preset.prior}", "--fps")
    else:
        prior = fit_named_prior(preset.prior, train, fit, reset=width.momentum_reset)
    inflate([prior], preset)
    root_model = fit_root_model(train) if train else None
    bar = progress_bar("tracking " + (prep.name if prep is not None else Path(det.keypoints).name), "frame")
    scenario = det.custom_scenario()
    res = None
    if real:
        noise = DetectorNoise(coco_sigma_px() * (det.noise_px / coco_sigma_px().mean()))
        likelihood = KeypointLikelihood(rig, noise.sigma_px, max(det.outlier_rate, 0.01))
        truth = None
        if prep is not None:
            if len(prep.positions) < keypoints.n_frames:
                raise ValueError(f"--truth {det.truth}: {len(prep.positions)} frames at {fit.fps:g} fps, "
                                 f"the detections {keypoints.n_frames}")
            truth = prep.positions[:keypoints.n_frames]
        if oracle:
            _, summary = track_prepared(prep, prior, scenario, n, seed=fit.seed, oracle_root=True,
                                        max_frames=keypoints.n_frames, rig=rig, keypoints=keypoints,
                                        rrd=outputs["rrd"], log_particles=outs.log_particles,
                                        proposal=preset.proposal, moves=preset.moves, progress=bar)
        else:
            res = track_detections(keypoints, rig, prior, likelihood=likelihood, sigma_px=noise.sigma_px,
                                   root_model=root_model, seed=fit.seed, fps=fit.fps, truth=truth,
                                   rrd=outputs["rrd"], log_particles=outs.log_particles, progress=bar,
                                   height=det.height, lengths=lengths, floor=det.floor,
                                   **preset.filter_options()).result
            summary = run_summary(res, truth, False, preset.moves)
        name = Path(det.keypoints).name
    else:
        n_frames = len(prep.positions) if rec.frames is None else min(rec.frames, len(prep.positions))
        if n_frames < 2:
            raise ValueError(f"{args.sequence}: a sequence to track needs at least 2 frames, has {n_frames}")
        res, summary = track_prepared(prep, prior, scenario, n, seed=fit.seed, oracle_root=oracle,
                                      root_model=root_model, anneal_layers=preset.anneal, max_frames=n_frames,
                                      rrd=outputs["rrd"], log_particles=outs.log_particles, progress=bar,
                                      proposal=preset.proposal, moves=preset.moves, smooth=preset.smooth,
                                      height=det.height, lengths=lengths, floor=det.floor)
        name = prep.name
    how = "oracle root (the prior-only ablation)" if oracle else "root tracked from the detections"
    label = f"{preset.prior} (shipped)" if pretrained else preset.prior
    print(f"{name}: {summary['frames']} frames, {n} particles, prior {label}, {how}")
    if "mpjpe_mm" in summary:
        print(f"  MPJPE {summary['mpjpe_mm']:.1f} mm (root-aligned {summary['mpjpe_root_aligned_mm']:.1f} mm)")
    if "smoothed_mpjpe_mm" in summary:
        print(f"  {presets.smoothed_word(preset.smooth)} ({preset.smooth}): MPJPE {summary['smoothed_mpjpe_mm']:.1f} "
              f"mm (root-aligned {summary['smoothed_mpjpe_root_aligned_mm']:.1f} mm)")
    per = " per group of bones" if preset.proposal == "partitioned" else ""
    print(f"  ESS{per} mean {summary['ess_mean']:.1f} (min {summary['ess_min']:.1f}), "
          f"{summary['n_resamples']} resamples, {summary['degenerate_frames']} degenerate frames")
    if preset.moves:
        print(f"  moves: {preset.moves} sweeps per frame, acceptance {summary['move_acceptance']:.2f}")
    print(f"  speed {summary['fps']:.1f} frames/s")
    if not oracle:
        meta = {"prior": label, "preset": preset.name, "particles": n, "seed": fit.seed,
                "source": det.keypoints or args.sequence}
        for path in write_track(outs, preset.smooth, res, fit.fps, meta):
            print(f"wrote {path}")
    elif outs.estimates or outs.bvh or outs.trc:
        info("--estimates, --bvh and --trc are written for tracked roots only, not with --oracle-root")
    if outputs["rrd"]:
        print(f"wrote {outputs['rrd']}")
    if outputs["json"]:
        from observations.atomic import atomic_write_text
        from tracker.app.runstore import dumps_json

        atomic_write_text(outputs["json"], dumps_json({"sequence": args.sequence, "keypoints": det.keypoints,
                                                       "prior": label, "preset": preset.settings(),
                                                       "particles": n, "seed": fit.seed, **summary}) + "\n")
        print(f"wrote {outputs['json']}")
    return lost_track_status(summary)
