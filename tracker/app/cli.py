"""The ``kinetrack`` command line.

    kinetrack data info PATH...              summary of recordings
    kinetrack data convert IN OUT            to .npz or .bvh
    kinetrack fit --prior gfmm --out M.npz   fit and save one prior
    kinetrack loglik --train S.. --test S..  the paper's log-likelihood table
    kinetrack track SEQUENCE --prior ...     track one recording against 2D keypoints
    kinetrack compare --train .. --test ..   every prior x particle count x scenario
    kinetrack demo                           the whole pipeline on built-in motions

Commands that learn from recordings read ``--data DIR`` (an ASF/AMC corpus with
``index.csv``, or any folder of supported files); without it they use the built-in
procedural motions of :mod:`tracker.data.synthetic`.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from tracker.argtypes import integer, integers, real, reals
from tracker.body import limb_groups
from tracker.filter.particle import PROPOSALS
from tracker.paths import check_writable

__all__ = ["main"]


def _err(msg: str) -> None:
    print(f"kinetrack: error: {msg}", file=sys.stderr)


def _info(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _check_writable(path: str | None, what: str) -> Path | None:
    """Fail before any work if an optional output ``path`` cannot be written."""
    return None if path is None else check_writable(path, what)


def load_recordings(data: str | None, subjects=None, fps: float = 30.0, seconds: float = 8.0,
                    progress: bool = True):
    """Recordings from ``data`` (a corpus folder), or the built-in procedural corpus."""
    if data is None:
        from tracker.data.synthetic import make_corpus

        _info("no --data: the built-in procedural motions (synth_00 ... synth_05), not real motion capture")
        seqs = make_corpus(seconds=seconds, fps=fps)
    else:
        from tracker.data.io import load_corpus

        root = Path(data)
        if not root.exists():
            raise FileNotFoundError(f"--data {data}: no such directory")
        seqs = load_corpus(root, subjects=None, progress=progress)
    from tracker.data.dataset import select_subjects

    return select_subjects(seqs, subjects)


def _prepared(seqs, fps, progress=True):
    from tracker.data.dataset import prepare
    from tracker.progress import progress as bar

    return [prepare(s, fps) for s in (bar(seqs, "preparing", unit="recording") if progress and len(seqs) > 20
                                      else seqs)]


# -- data ---------------------------------------------------------------------------
def cmd_data_info(args) -> int:
    from tracker.data.io import describe, load_sequence

    for path in args.paths:
        seq = load_sequence(path, fps=args.fps)
        d = describe(seq)
        if args.json:
            print(json.dumps(d, indent=2))
            continue
        print(f"{path}")
        print(f"  name {d['name']}  subject {d['subject'] or '-'}  action {d['action'] or '-'}")
        print(f"  frames {d['frames']}  fps {d['fps']:g}  duration {d['duration']:.2f} s")
        print(f"  pose manifold: S^1 x (S^2)^11, dimension {d['manifold_dim']} "
              f"(pose x velocity: {2 * d['manifold_dim']})")
        print("  bone lengths (m, median; range over frames):")
        for b, v in d["bone_lengths"].items():
            print(f"    {b:<10} {v:.4f}  ({d['bone_length_range'][b] * 1000:.1f} mm)")
        if d.get("issues"):
            print(f"  known issues: {d['issues']}")
    return 0


def cmd_data_convert(args) -> int:
    from tracker.data.io import convert

    out = convert(args.input, args.output, fps=args.fps)
    print(f"wrote {out}")
    return 0


# -- priors -------------------------------------------------------------------------
def _describe_provenance(prov: dict | None) -> str:
    if not prov:
        return "no provenance recorded"
    return (f"{prov.get('prior')} fitted on {len(prov.get('subjects', []))} CMU subjects, "
            f"{prov.get('pairs')} pose pairs at {prov.get('fps'):g} frames/s, kinetrack {prov.get('kinetrack')}")


def _fit_pretrained(args) -> int:
    """``kinetrack fit --pretrained``: every shipped prior (priors.pretrained), rebuilt
    from the CMU subjects of ``--data``."""
    import platform
    from importlib.metadata import PackageNotFoundError, version

    from priors.persist import save_prior
    from priors.pretrained import FPS, HELD_OUT, SHIPPED
    from tracker.data.dataset import pose_pairs

    if args.data is None:
        raise ValueError("--pretrained: give --data DIR, a mocap corpus with CMU subjects (cmu_*)")
    if args.prior is not None or args.fps != FPS or args.out is not None:
        raise ValueError(f"--pretrained fixes the priors ({', '.join(SHIPPED)}), the frame rate ({FPS:g}) and "
                         "the files (priors/data/); leave out --prior, --fps and --out")
    outs = {name: _check_writable(str(path), "--pretrained") for name, path in SHIPPED.items()}
    seqs = [s for s in load_recordings(args.data, None, args.fps)
            if s.subject.startswith("cmu_") and s.subject not in HELD_OUT]
    if not seqs:
        raise ValueError(f"--data {args.data}: no CMU recordings (subjects cmu_*) outside {list(HELD_OUT)}")
    subjects = sorted({s.subject for s in seqs})
    _info(f"fitting the shipped priors on {len(seqs)} recordings of {len(subjects)} CMU subjects "
          f"({', '.join(subjects)}; held out: {', '.join(HELD_OUT)})")
    prepared = _prepared(seqs, args.fps)
    try:
        kt = version("kinetrack")
    except PackageNotFoundError:
        kt = "unknown"
    for name, out in outs.items():
        prior = _fit_named_prior(name, prepared, args)
        prov = {"prior": name, "fps": args.fps, "subjects": subjects, "held_out": list(HELD_OUT),
                "recordings": [s.name for s in seqs], "pairs": int(len(pose_pairs(prepared).poses)),
                "seed": args.seed, "data": "CMU motion capture (mocap.cs.cmu.edu; free to use)",
                "kinetrack": kt, "python": platform.python_version(),
                "command": "kinetrack fit --pretrained --data DIR"}
        save_prior(prior, out, provenance=prov)
        print(f"wrote {out} ({_describe_provenance(prov)})")
    return 0


def cmd_fit(args) -> int:
    from tracker.loglik import MOMENTUM

    if args.pretrained:
        return _fit_pretrained(args)
    if args.prior is None or args.out is None:
        raise ValueError("fit needs --prior NAME and --out MODEL.npz (or --pretrained)")
    if args.prior.removesuffix(MOMENTUM) not in SAVABLE_PRIORS:
        raise ValueError(f"--prior: cannot fit and save {args.prior!r}; choose from {SAVABLE_PRIORS}, "
                         f"each optionally with {MOMENTUM!r} (a second-order prior)")
    out = _check_writable(args.out, "--out")
    if out.suffix != ".npz":
        raise ValueError("--out must end in .npz")
    seqs = load_recordings(args.data, args.subjects, args.fps)
    _info(f"{len(seqs)} recordings")
    prior = _fit_named_prior(args.prior, _prepared(seqs, args.fps), args)
    prior.save(out)
    k = getattr(getattr(prior, "first_", prior), "n_components_", None)
    print(f"wrote {out}" + (f" ({k} components)" if k else ""))
    return 0


def cmd_loglik(args) -> int:
    from tracker.loglik import format_table, loglik_table

    json_out = _check_writable(args.json, "--json")
    overlap = set(args.train) & set(args.test)
    if overlap:
        raise ValueError(f"subjects {sorted(overlap)} are in both --train and --test")
    seqs = load_recordings(args.data, list(args.train) + list(args.test), args.fps)
    train = _prepared([s for s in seqs if s.subject in set(args.train)], args.fps)
    test = _prepared([s for s in seqs if s.subject in set(args.test)], args.fps)
    rows, _, info = loglik_table(train, test, kinds=args.priors, verbose=1, log=_info, **_gfmm_options(args))
    print(format_table(rows))
    if info["dropped_train"] or info["dropped_test"]:
        print(f"\nimplausible steps dropped: {info['dropped_train']} train, {info['dropped_test']} test")
    if json_out:
        from observations.atomic import atomic_write_text
        from tracker.app.runstore import dumps_json

        atomic_write_text(json_out, dumps_json({"rows": [r.as_dict() for r in rows], **info,
                                                "train": args.train, "test": args.test, "fps": args.fps}) + "\n")
        print(f"wrote {json_out}")
    return 0


# -- tracking -----------------------------------------------------------------------
# The priors by name and their tracking settings live in tracker.presets, the one source
# for the command line, the Python API and the benchmarks.
from tracker.presets import (FACTORED_PARAMS, LIMB_PARAMS, PRIOR_CHOICES, SAVABLE_PRIORS,  # noqa: E402
                             TAILED, TRACKING_REG_COVAR, _TAIL_OWNERS)

TRACKING_COMMANDS = ("track", "compare", "demo")


def _named_prior(kind, args):
    """An unfitted prior by name (``sklearn``: the tangent-plane baseline; ``factored``:
    one geodesic mixture per bone, see :data:`FACTORED_PARAMS`; ``limbs``: one per limb,
    :data:`LIMB_PARAMS`; ``sklearn-limbs``: the baseline with one mixture per limb)."""
    from tracker import body
    from tracker.loglik import make_prior

    if kind in ("factored", "limbs"):
        from priors.factored import FactoredGFMM

        params = dict(FACTORED_PARAMS if kind == "factored" else LIMB_PARAMS)
        if args.max_components is not None:
            params["max_components"] = args.max_components        # per group
        return FactoredGFMM(body.fitted_pose_manifold, random_state=args.seed, fps=args.fps, **params)
    if kind in ("sklearn", "sklearn-limbs"):
        from priors.tangent_gmm import TangentGMMPrior

        return TangentGMMPrior(body.fitted_pose_manifold, n_components=20,
                               structure="bone" if kind == "sklearn" else limb_groups(),
                               random_state=args.seed, fps=args.fps)
    return make_prior(kind, **_gfmm_options(args), verbose=1 if kind == "gfmm" else 0)


def _check_prior_name(name: str, what: str) -> None:
    """A prior name: one of :data:`PRIOR_CHOICES`, optionally with ``+momentum``."""
    from tracker.loglik import MOMENTUM

    if name.removesuffix(MOMENTUM) not in PRIOR_CHOICES:
        raise ValueError(f"{what}: unknown prior {name!r}; choose from {PRIOR_CHOICES}, "
                         f"each optionally with {MOMENTUM!r} (a second-order prior)")


def _fit_named_prior(kind, train, args, log=_info):
    """Fit a prior by name on prepared recordings: on their pose pairs, or, for a name
    ending in ``+momentum``, as a :class:`priors.momentum.MomentumPrior` on their pose
    triples with the named prior as its base (:func:`tracker.loglik.fit_named`)."""
    from tracker.data.dataset import pose_pairs, pose_triples
    from tracker.loglik import MOMENTUM, fit_named

    if kind.endswith(MOMENTUM):
        data = pose_triples(train)
        what = f"{kind.removesuffix(MOMENTUM)} with momentum on {len(data.poses)} pose triples"
    else:
        data = pose_pairs(train)
        what = f"{kind} on {len(data.poses)} pose pairs"
    log(f"fitting {what}" + (f" ({data.n_dropped} implausible steps dropped)" if data.n_dropped else ""))
    return fit_named(kind, data, lambda name: _named_prior(name, args), args.momentum_reset)


def _inflate(priors, args) -> None:
    """Set ``--inflation`` (when given) on every prior, and ``--tail`` on every prior
    with a heavy tail (the products of mixtures, alone or as both components of momentum)."""
    from priors.base import checked_inflation

    priors = list(priors)
    if getattr(args, "inflation", None) is not None:
        f = checked_inflation(args.inflation)
        for p in priors:
            p.inflation = f
    w = getattr(args, "tail", None)
    if w is not None:
        applied = False
        for p in priors:
            for part in (p, getattr(p, "residual_", None), getattr(p, "first_", None)):
                if hasattr(part, "tail_weight"):
                    part.tail_weight = w
                    applied = True
        if not applied:           # a model file of another kind: say so rather than ignore it
            raise ValueError(f"--tail: {_TAIL_OWNERS}, and no prior here is one")


def _check_tail(args, names) -> None:
    """``--tail``: a weight in [0, 1), for a list of priors holding a per-bone mixture (a
    model file counts: its kind is known once loaded)."""
    w = getattr(args, "tail", None)
    if w is None:
        return
    if not 0.0 <= w < 1.0:
        raise ValueError(f"--tail must be in [0, 1), got {w}")
    from tracker.loglik import MOMENTUM

    if not any(n.removesuffix(MOMENTUM) in TAILED or n.endswith(".npz") for n in names):
        raise ValueError(f"--tail: {_TAIL_OWNERS}, not {', '.join(names)}")


def _gfmm_options(args) -> dict:
    """GFMM settings from the command line; tracking commands default to the sharper prior."""
    tracking = args.command in TRACKING_COMMANDS
    reg = args.reg_covar if args.reg_covar is not None else (TRACKING_REG_COVAR if tracking else None)
    k0 = args.max_components if args.max_components is not None else (None if tracking else "default")
    opts = dict(fps=args.fps, subsample=args.subsample, max_components=k0, covariance=args.covariance,
                seed=args.seed, reg_covar=reg)
    if tracking:
        opts["shrinkage"] = None      # the sharper prior: no shrinkage either
    return opts


def _progress_bar(label: str, unit: str = "run"):
    """One bar on stderr for a long loop (:func:`tracker.progress.progress_bar`)."""
    from tracker.progress import progress_bar

    return progress_bar(label, unit)


def _scenario_from_args(args):
    from tracker.data.simulation import Scenario

    return Scenario("custom", args.cameras, args.noise_px, args.dropout, args.outlier_rate, args.swap_rate)


def _track_inputs(args):
    """The detections and rig of ``--keypoints`` / ``--rig``, checked before any work."""
    from observations.camera import CameraRig
    from observations.detections import load_detections

    if not (args.keypoints and args.rig):
        raise ValueError("--keypoints and --rig go together")
    rig = CameraRig.load(args.rig, translation_scale=args.rig_scale)
    keypoints = load_detections(args.keypoints, camera_names=rig.names)
    if args.frames is not None:
        conf = keypoints.confidence
        keypoints = type(keypoints)(keypoints.uv[:, :args.frames], keypoints.visible[:, :args.frames],
                                    None if conf is None else conf[:, :args.frames],
                                    keypoints.settings, keypoints.camera_names)
    return rig, keypoints


def _write_track(args, res, fps: float, meta: dict) -> list[Path]:
    """``--estimates`` (.npz or .csv), ``--bvh`` and ``--trc`` of a finished track (its
    smoothed track with ``--smooth``)."""
    from tracker.estimates import TrackEstimates

    if not (args.estimates or args.bvh or args.trc):
        return []
    smoothed = res.smoothed is not None         # the offline track replaces the causal one
    est = TrackEstimates.from_result(res, fps, dict(meta, smoothed=args.smooth) if smoothed else meta,
                                     smoothed=smoothed)
    written = []
    if args.estimates:
        written.append(est.save(args.estimates))
    if args.bvh:
        written.append(est.write_bvh(args.bvh))
    if args.trc:
        written.append(est.write_trc(args.trc))
    return written


def cmd_track(args) -> int:
    """Track a person: from ``--keypoints`` and ``--rig`` (the recording, ``--truth``, only
    scores), or from detections simulated from a recording (``sequence``), which then
    only scores too, unless ``--oracle-root`` hands its root to the filter."""
    from observations.keypoints import DetectorNoise, KeypointLikelihood, coco_sigma_px
    from tracker import body
    from tracker.data.dataset import prepare
    from tracker.data.io import load_sequence
    from tracker.pipeline import track_detections
    from tracker.pipeline import fit_root_model, run_summary, track_prepared

    from tracker import presets

    given_prior = args.prior
    preset = presets.resolve(args.preset, particles=args.particles, proposal=args.proposal, moves=args.moves,
                             anneal=args.anneal, tail=args.tail, inflation=args.inflation, smooth=args.smooth,
                             prior=args.prior)
    args.particles, args.proposal, args.moves = preset.n_particles, preset.proposal, preset.moves
    args.anneal, args.smooth, args.tail, args.inflation = preset.anneal, preset.smooth, preset.tail, preset.inflation
    args.prior = preset.prior
    _info(f"settings: preset {preset.summary()}")
    _check_tail(args, [args.prior])
    real = bool(args.keypoints or args.rig)
    if real and args.sequence:
        raise ValueError("give a recording to simulate detections from, or --keypoints and --rig, not both "
                         "(a recording to score real detections against is --truth)")
    if not real and not args.sequence:
        raise ValueError("nothing to track: give --keypoints DETS --rig RIG, or a recording to simulate from")
    if args.truth and not real:
        raise ValueError("--truth scores real detections (--keypoints); a simulated recording is its own truth")
    if args.oracle_root and real and not args.truth:
        raise ValueError("--oracle-root needs the true root: a recording (--truth) beside --keypoints")
    outputs = {name: _check_writable(getattr(args, name), f"--{name}")
               for name in ("rrd", "json", "estimates", "bvh", "trc")}
    if outputs["estimates"] is not None and outputs["estimates"].suffix.lower() not in (".npz", ".csv"):
        raise ValueError(f"--estimates {args.estimates}: expected a .npz or .csv file")
    rig = keypoints = None
    if real:
        rig, keypoints = _track_inputs(args)
    from tracker.resources import check_memory

    check_memory(args.particles, len(rig) if real else args.cameras, "--particles",
                 n_frames=keypoints.n_frames if real else (args.frames or 0), keep_history=args.smooth == "particles")
    if not args.oracle_root and (len(rig) if real else args.cameras) < 2:
        raise ValueError("one camera: tracking one camera's detections alone is not built yet (the skeleton "
                         "and first pose come from two views or more); add --oracle-root for the prior-only "
                         "ablation")
    truth_path = args.truth or args.sequence
    prep = prepare(load_sequence(truth_path, fps=args.seq_fps), args.fps) if truth_path else None
    from priors import pretrained as shipped

    pretrained = given_prior is None and not args.data and not args.train and shipped.path(args.prior) is not None
    model_file = pretrained or args.prior.endswith(".npz")
    if not model_file:
        _check_prior_name(args.prior, "--prior")
    train = None
    if not model_file or args.train or args.data:
        seqs = load_recordings(args.data, args.train, args.fps)
        if args.train is None and prep is not None and prep.subject:
            seqs = [s for s in seqs if s.subject != prep.subject]
        if not seqs:
            raise ValueError("no training recordings left (all belong to the tracked subject)")
        train = _prepared(seqs, args.fps)
    if model_file:
        from priors.base import check_frame_rate
        from priors.persist import load_prior

        if pretrained:
            prior = shipped.load_pretrained(args.prior, bones=body.BONES)
            _info(f"prior: the shipped pretrained prior ({_describe_provenance(prior.provenance_)}); "
                  "--prior or --data chooses another")
            check_frame_rate(prior, args.fps, f"the shipped prior {shipped.SHIPPED[args.prior].name}", "--fps")
        else:
            prior = load_prior(args.prior, bones=body.BONES)
            check_frame_rate(prior, args.fps, f"--prior {args.prior}", "--fps")
    else:
        prior = _fit_named_prior(args.prior, train, args)
    _inflate([prior], args)
    root_model = fit_root_model(train) if train else None
    bar = _progress_bar("tracking " + (prep.name if prep is not None else Path(args.keypoints).name), "frame")
    settings = dict(n_particles=args.particles, proposal=args.proposal, moves=args.moves,
                    anneal_layers=args.anneal, rrd=outputs["rrd"], log_particles=args.log_particles, progress=bar,
                    smooth=args.smooth)
    scenario = _scenario_from_args(args)
    res = None
    if real:
        noise = DetectorNoise(coco_sigma_px() * (args.noise_px / coco_sigma_px().mean()))
        likelihood = KeypointLikelihood(rig, noise.sigma_px, max(args.outlier_rate, 0.01))
        truth = None
        if prep is not None:
            if len(prep.positions) < keypoints.n_frames:
                raise ValueError(f"--truth {args.truth}: {len(prep.positions)} frames at {args.fps:g} fps, "
                                 f"the detections {keypoints.n_frames}")
            truth = prep.positions[:keypoints.n_frames]
        if args.oracle_root:
            _, summary = track_prepared(prep, prior, scenario, args.particles, seed=args.seed, oracle_root=True,
                                        max_frames=keypoints.n_frames, rig=rig, keypoints=keypoints,
                                        rrd=outputs["rrd"], log_particles=args.log_particles,
                                        proposal=args.proposal, moves=args.moves, progress=bar)
        else:
            res = track_detections(keypoints, rig, prior, likelihood=likelihood, sigma_px=noise.sigma_px,
                                   root_model=root_model, seed=args.seed, fps=args.fps, truth=truth,
                                   **settings).result
            summary = run_summary(res, truth, False, args.moves)
        name = Path(args.keypoints).name
    else:
        n_frames = len(prep.positions) if args.frames is None else min(args.frames, len(prep.positions))
        if n_frames < 2:
            raise ValueError(f"{args.sequence}: a sequence to track needs at least 2 frames, has {n_frames}")
        res, summary = track_prepared(prep, prior, scenario, args.particles, seed=args.seed,
                                      oracle_root=args.oracle_root, root_model=root_model,
                                      anneal_layers=args.anneal, max_frames=n_frames, rrd=outputs["rrd"],
                                      log_particles=args.log_particles, progress=bar, proposal=args.proposal,
                                      moves=args.moves, smooth=args.smooth)
        name = prep.name
    how = "oracle root (the prior-only ablation)" if args.oracle_root else "root tracked from the detections"
    label = f"{args.prior} (shipped)" if pretrained else args.prior
    print(f"{name}: {summary['frames']} frames, {args.particles} particles, prior {label}, {how}")
    if "mpjpe_mm" in summary:
        print(f"  MPJPE {summary['mpjpe_mm']:.1f} mm (root-aligned {summary['mpjpe_root_aligned_mm']:.1f} mm)")
    if "smoothed_mpjpe_mm" in summary:
        print(f"  smoothed ({args.smooth}): MPJPE {summary['smoothed_mpjpe_mm']:.1f} mm "
              f"(root-aligned {summary['smoothed_mpjpe_root_aligned_mm']:.1f} mm)")
    per = " per group of bones" if args.proposal == "partitioned" else ""
    print(f"  ESS{per} mean {summary['ess_mean']:.1f} (min {summary['ess_min']:.1f}), "
          f"{summary['n_resamples']} resamples, {summary['degenerate_frames']} degenerate frames")
    if args.moves:
        print(f"  moves: {args.moves} sweeps per frame, acceptance {summary['move_acceptance']:.2f}")
    print(f"  speed {summary['fps']:.1f} frames/s")
    if not args.oracle_root:
        meta = {"prior": label, "preset": preset.name, "particles": args.particles, "seed": args.seed,
                "source": args.keypoints or args.sequence}
        for path in _write_track(args, res, args.fps, meta):
            print(f"wrote {path}")
    elif args.estimates or args.bvh or args.trc:
        _info("--estimates, --bvh and --trc are written for tracked roots only, not with --oracle-root")
    if outputs["rrd"]:
        print(f"wrote {outputs['rrd']}")
    if outputs["json"]:
        from observations.atomic import atomic_write_text
        from tracker.app.runstore import dumps_json

        atomic_write_text(outputs["json"], dumps_json({"sequence": args.sequence, "keypoints": args.keypoints,
                                                       "prior": label, "preset": preset.settings(),
                                                       "particles": args.particles,
                                                       "seed": args.seed, **summary}) + "\n")
        print(f"wrote {outputs['json']}")
    return _lost_track_status(summary)


#: A track whose frames are more than this fraction degenerate (no particle explained the
#: detections at all) is reported as failed: exit status 1, after its outputs are written.
DEGENERATE_FAILURE = 0.5


def _lost_track_status(summary: dict) -> int:
    """0, or 1 with one line on stderr when most frames of a track were degenerate (a
    wrong rig, detections of another person or another scale): the numbers written are
    then not a track of the person, and a script must not take them for one."""
    bad, frames = summary["degenerate_frames"], summary["frames"]
    if bad > DEGENERATE_FAILURE * frames:
        _err(f"{bad} of {frames} frames were degenerate (no particle explained the detections): the track "
             "failed; check that the rig and the detections belong together (camera names, units: --rig-scale)")
        return 1
    if bad:
        _info(f"warning: {bad} of {frames} frames were degenerate")
    return 0


def cmd_simulate(args) -> int:
    """Detections simulated from a recording, written as a user's files (tracker.data.simulation)."""
    from tracker.data.dataset import prepare
    from tracker.data.io import load_sequence
    from tracker.data.simulation import write_simulation
    from tracker.data.simulation import SCENARIOS

    if args.scenario not in SCENARIOS:
        raise ValueError(f"--scenario: unknown scenario {args.scenario!r}; choose from {sorted(SCENARIOS)}")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {args.out}: exists and is not a folder")
    prep = prepare(load_sequence(args.sequence, fps=args.seq_fps), args.fps)
    paths = write_simulation(prep, SCENARIOS[args.scenario], args.seed, out, args.frames)
    print(f"{prep.name}: {args.scenario}, seed {args.seed}: wrote {', '.join(sorted(paths))} to {out}/")
    print(f"track them with: kinetrack track --keypoints {out} --rig {out / 'rig.toml'} "
          f"--truth {out / 'truth.npz'} --prior MODEL")
    return 0


#: Options of ``compare`` that only choose which runs to make (the cells of the grid, the
#: schedule, the output): every other option is a setting all runs share, and a
#: comparison resumes in an ``--out`` only when those are the same (tracker.app.runstore).
GRID_OPTIONS = frozenset({"command", "func", "out", "jobs", "scheduler", "priors", "particles", "scenarios", "seeds",
                          "first_seed", "test", "max_test", "validate", "max_validate", "tune_inflation",
                          "tune_particles", "tune_seeds", "baselines"})


def _open_store(args, out_dir: Path):
    """The comparison's :class:`tracker.app.runstore.RunStore` in ``out_dir`` (created, or
    reopened to resume when its shared settings are these)."""
    from tracker.app.runstore import RunStore

    context = {k: v for k, v in sorted(vars(args).items()) if k not in GRID_OPTIONS}
    return RunStore.open(out_dir, context)


def _run_comparison(priors, tests, args, out_dir: Path, config: dict, inflation: dict | None = None,
                    extra=(), store=None, client=None) -> dict:
    """Run the grid, saving the tables after every run; ``extra`` rows (the baselines)
    come first.  Interrupted, it writes the finished runs as partial results (cells
    marked) and re-raises: ``main`` exits 130, and with a ``store`` the same command
    resumes."""
    from tracker.app.tracking import expected_runs, run_grid, write_outputs

    rows: list[dict] = list(extra)
    expected = expected_runs(list(priors), tests, args.scenarios, args.particles, args.seeds,
                             args.oracle_root, args.smooth, [r["prior"] for r in extra])
    total = int(sum(expected.values()))
    bar = _progress_bar("tracking")

    failed: list[dict] = []

    def on_result(row, done, n_runs):
        rows.append(row)
        bar(done, n_runs)
        write_outputs(rows, out_dir, config, expected, partial=len(rows) < total, failed=failed)

    try:
        run_grid(priors, tests, args.scenarios, args.particles, args.seeds, oracle_root=args.oracle_root,
                 root_model=config.get("_root_model"), max_frames=args.frames, anneal_layers=args.anneal,
                 proposal=args.proposal, jobs=args.jobs, on_result=on_result, inflation=inflation,
                 moves=args.moves, first_seed=args.first_seed, smooth=args.smooth, store=store,
                 client=client, failed=failed)
    except KeyboardInterrupt:
        config.pop("_root_model", None)
        write_outputs(rows, out_dir, config, expected, partial=True, failed=failed)
        resume = " (the same command resumes it)" if store is not None else ""
        _info(f"interrupted: {len(rows)} of {total} rows finished, written to {out_dir / 'results.json'} "
              f"as partial results{resume}")
        raise
    config.pop("_root_model", None)
    summary = write_outputs(rows, out_dir, config, expected, failed=failed)
    for f in failed:
        k = f["key"]
        _err(f"run failed: {k['prior']}, {k['sequence']}, {k['scenario']}, {k['particles']} particles, seed "
             f"{k['seed']}: {f['reason']}")
    if failed:
        raise RunsFailed(f"{len(failed)} runs failed and are missing from the results (marked partial); "
                         "the same command runs them again")
    return summary


class RunsFailed(RuntimeError):
    """Some runs of a comparison were lost with their workers twice (exit status 1)."""


def _first_per_subject(prepared, limit):
    """At most ``limit`` recordings per subject (all when ``limit`` is None), in order."""
    if limit is None:
        return list(prepared)
    per: dict[str, int] = {}
    kept = []
    for p in prepared:
        per[p.subject] = per.get(p.subject, 0) + 1
        if per[p.subject] <= limit:
            kept.append(p)
    return kept


def _tune(priors, validation, grid, args, config, store=None, client=None) -> dict:
    """Choose each prior's inflation per scenario on the validation recordings; record the
    choice and the validation errors in ``config``."""
    from tracker.app.tracking import tune_inflation

    _info(f"choosing each prior's inflation from {grid} on {len(validation)} validation recordings "
          f"({args.tune_particles} particles, {args.tune_seeds} seed{'s' * (args.tune_seeds > 1)})")
    bar = _progress_bar("validation")
    total = len(grid) * len(priors) * len(args.scenarios) * len(validation) * args.tune_seeds
    done = [0]

    def tick(row, _done, _total):
        done[0] += 1
        bar(done[0], total)

    chosen, errors = tune_inflation(priors, validation, args.scenarios, grid, args.tune_particles,
                                  seeds=args.tune_seeds, oracle_root=args.oracle_root, root_model=config.get("_root_model"),
                                  max_frames=args.frames, anneal_layers=args.anneal, proposal=args.proposal,
                                  moves=args.moves, jobs=args.jobs, on_result=tick, store=store,
                                  client=client)
    config["inflation"] = {k: {sc: chosen[(k, sc)] for sc in args.scenarios} for k in priors}
    config["validation"] = {
        "recordings": [v.name for v in validation], "particles": args.tune_particles,
        "seeds": args.tune_seeds, "grid": grid,
        "mpjpe_mm": {k: {sc: {str(f): e for f, e in errors[(k, sc)].items()} for sc in args.scenarios}
                     for k in priors},
    }
    for k in priors:
        _info(f"  {k}: inflation " + ", ".join(f"{sc} {chosen[(k, sc)]:g}" for sc in args.scenarios))
    return chosen


def cmd_compare(args) -> int:
    from tracker.app.schedulers import check_scheduler, open_scheduler
    from tracker.data.simulation import SCENARIOS

    check_scheduler(args.scheduler)
    for k in args.priors:
        _check_prior_name(k, "--priors")
    _check_tail(args, args.priors)
    for sc in args.scenarios:
        if sc not in SCENARIOS:
            raise ValueError(f"--scenarios: unknown scenario {sc!r}; choose from {sorted(SCENARIOS)}")
        if SCENARIOS[sc].cameras < 2 and not args.oracle_root:
            raise ValueError(f"--scenarios {sc}: tracking one camera's detections alone is not built yet "
                             "(the first pose needs two views); add --oracle-root for the prior-only ablation")
    overlap = set(args.train) & set(args.test)
    if overlap:
        raise ValueError(f"subjects {sorted(overlap)} are in both --train and --test")
    from tracker.resources import check_memory

    check_memory(max(args.particles), max(SCENARIOS[sc].cameras for sc in args.scenarios), "--particles",
                 n_frames=args.frames, keep_history=args.smooth == "particles", copies=args.jobs)
    validate = list(args.validate or [])
    grid = args.tune_inflation
    if (grid is None) != (not validate):
        raise ValueError("--tune-inflation and --validate go together")
    if grid is not None:
        from priors.base import checked_inflation

        if args.inflation is not None:
            raise ValueError("--inflation and --tune-inflation exclude each other")
        if not grid:
            raise ValueError("--tune-inflation: give at least one value")
        grid = [checked_inflation(f) for f in grid]
        clash = set(validate) & (set(args.train) | set(args.test))
        if clash:
            raise ValueError(f"--validate subjects {sorted(clash)} are also in --train or --test")
    out_dir = Path(args.out)
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"--out {args.out}: exists and is not a folder")
    out_dir.mkdir(parents=True, exist_ok=True)
    _check_writable(str(out_dir / "results.json"), "--out")
    store = _open_store(args, out_dir)
    if len(store):
        _info(f"resuming in {out_dir}: {len(store)} finished runs there are kept, not run again")
    with open_scheduler(args.scheduler, args.jobs) as client:
        if client is not None:
            _info(f"runs on Dask: {args.scheduler} ({len(client.scheduler_info()['workers'])} workers)")
        return _compare(args, out_dir, validate, grid, store, client)


def _compare(args, out_dir: Path, validate, grid, store, client) -> int:
    """The work of :func:`cmd_compare`, its settings checked."""
    from tracker.data.simulation import SCENARIOS
    from tracker.pipeline import fit_root_model
    from tracker.app.tracking import markdown_table

    seqs = load_recordings(args.data, list(args.train) + list(args.test) + validate, args.fps)
    train = _prepared([s for s in seqs if s.subject in set(args.train)], args.fps)
    tests = _first_per_subject(_prepared([s for s in seqs if s.subject in set(args.test)], args.fps),
                               args.max_test)
    validation = _first_per_subject(_prepared([s for s in seqs if s.subject in set(validate)], args.fps),
                                    args.max_test if args.max_validate is None else args.max_validate
                                    ) if validate else []
    priors = {k: _fit_named_prior(k, train, args) for k in args.priors}
    _inflate(priors.values(), args)
    config = {"data": args.data or "synthetic", "train": args.train, "test": args.test,
              "tests": [t.name for t in tests], "fps": args.fps, "frames": args.frames,
              "oracle_root": args.oracle_root, "baselines": args.baselines, "seeds": args.seeds, "first_seed": args.first_seed, "anneal": args.anneal,
              "proposal": args.proposal, "moves": args.moves, "tail": args.tail,
              "inflation": 1.0 if args.inflation is None else args.inflation,
              "scenarios": {s: SCENARIOS[s].__dict__ for s in args.scenarios},
              "n_components": {k: getattr(getattr(p, "first_", p), "n_components_", None)
                               for k, p in priors.items()},
              "momentum_reset": {k: p.reset_ for k, p in priors.items() if hasattr(p, "reset_")}}
    if not args.oracle_root:
        config["_root_model"] = fit_root_model(train)
    chosen = None
    if grid is not None:
        chosen = _tune(priors, validation, grid, args, config, store, client)
    baseline_rows = []
    if args.baselines:
        from tracker.app.tracking import run_baselines

        baseline_rows = run_baselines(tests, args.scenarios, args.seeds, args.baselines, args.frames,
                                      args.first_seed)
    summary = _run_comparison(priors, tests, args, out_dir, config, inflation=chosen, extra=baseline_rows,
                              store=store, client=client)
    print(markdown_table(summary))
    print(f"wrote {out_dir / 'results.json'}, {out_dir / 'results.md'}, {out_dir / 'mpjpe_vs_particles.png'}")
    return 0


def cmd_demo(args) -> int:
    """Fit the three priors on built-in motions (or ``--data``), track a held-out
    recording with each, and write a table, a plot and a Rerun recording."""
    import time as _time

    from tracker.loglik import format_table, loglik_table
    from tracker.data.simulation import SCENARIOS
    from tracker.app.tracking import markdown_table
    from tracker.pipeline import track_prepared

    t0 = _time.perf_counter()
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    _check_writable(str(out_dir / "results.json"), "--out")
    seqs = load_recordings(args.data, None, args.fps)
    subjects = sorted({s.subject for s in seqs})
    if len(subjects) < 2:
        raise ValueError("the demo needs recordings of at least two subjects")
    test_subject = args.test_subject or subjects[-1]
    if test_subject not in subjects:
        raise ValueError(f"--test-subject {test_subject!r}: not among {subjects}")
    _info(f"{len(seqs)} recordings of {len(subjects)} subjects ({'real: ' + args.data if args.data else 'procedural'}); "
          f"held out: {test_subject}")
    train = _prepared([s for s in seqs if s.subject != test_subject], args.fps)
    held = _prepared([s for s in seqs if s.subject == test_subject], args.fps)
    rows, priors, info = loglik_table(train, held, verbose=1, log=_info, **_gfmm_options(args))
    table = format_table(rows)
    print("Held-out log-likelihood per frame (higher is better):\n" + table + "\n")
    _inflate(priors.values(), args)
    (out_dir / "loglik.md").write_text(table + "\n")
    order = {"walk": 0, "run": 1, "turn": 2}
    test = sorted(held, key=lambda p: order.get(p.action, 9))[0]
    args.scenarios, args.seeds, args.first_seed, args.oracle_root, args.jobs = ["multiview"], 1, 0, True, 1
    args.smooth = None
    summary = _run_comparison(priors, [test], args, out_dir,
                              {"data": args.data or "synthetic", "test": test.name, "frames": args.frames,
                               "proposal": args.proposal, "moves": args.moves,
                               "scenario": SCENARIOS["multiview"].__dict__})
    print(f"Tracking {test.name} ({args.frames} frames, 4 cameras, oracle root: the prior-only "
          "ablation), MPJPE in mm:\n"
          + markdown_table(summary) + "\n")
    rrd = out_dir / "gfmm_tracking.rrd"
    n_rrd = max(args.particles)
    _, s = track_prepared(test, priors["gfmm"], SCENARIOS["multiview"], n_rrd, seed=args.seed,
                          oracle_root=True, max_frames=args.frames, rrd=rrd, log_particles=100, proposal=args.proposal,
                          moves=args.moves)
    print(f"GFMM with {n_rrd} particles: MPJPE {s['mpjpe_mm']:.1f} mm, {s['fps']:.0f} frames/s")
    _demo_from_detections(test, priors["gfmm"], args, out_dir)
    print(f"wrote {out_dir}/: loglik.md, results.md, results.json, mpjpe_vs_particles.png, {rrd.name}, "
          "detections.md")
    print(f"open the recording with: rerun {rrd}")
    print(f"done in {_time.perf_counter() - t0:.0f} s")
    return 0


def _demo_from_detections(test, prior, args, out_dir: Path) -> None:
    """The demo's honest part: the same detections tracked with nothing handed in (root,
    first pose and skeleton from the detections, partitioned with moves), against the
    triangulation baseline a user would run instead; ``detections.md``."""
    from tracker.baseline.triangulation import run_baseline
    from tracker.metrics import mpjpe
    from tracker.data.simulation import SCENARIOS, simulated_detections
    from tracker.pipeline import track_prepared

    sc = SCENARIOS["multiview"]
    n, moves = min(100, max(args.particles)), max(args.moves, 10)
    _, s = track_prepared(test, prior, sc, n, seed=args.seed, max_frames=args.frames, proposal="partitioned",
                          moves=moves, smooth="rts")
    p, kp, rig, noise = simulated_detections(test, sc, args.seed, args.frames)
    truth = p.positions[:kp.n_frames]
    rows = [(f"GFMM, {n} particles, partitioned, {moves} sweeps of moves", s["mpjpe_mm"]),
            ("  the same, smoothed offline (rts)", s["smoothed_mpjpe_mm"])]
    rows += [(m, mpjpe(run_baseline(kp, rig, noise.sigma_px, p.fps, m).joints, truth))
             for m in ("ransac", "ransac+kalman", "ransac+rts")]
    table = "| tracked from the detections alone | MPJPE (mm) |\n|---|---:|\n" + "\n".join(
        f"| {name} | {err:.1f} |" for name, err in rows)
    print(f"Tracking {test.name} from the detections alone (no root, pose or skeleton handed in):\n{table}\n")
    (out_dir / "detections.md").write_text(table + "\n")


# -- parser -------------------------------------------------------------------------
def _csv(kind):
    def parse(text):
        return [kind(x) for x in text.split(",") if x]
    return parse


def _baselines(text):
    from tracker.baseline.triangulation import BASELINE_METHODS

    names = [x for x in text.split(",") if x]
    if names == ["triangulation"]:
        return list(BASELINE_METHODS)
    bad = [x for x in names if x not in BASELINE_METHODS]
    if bad:
        raise argparse.ArgumentTypeError(f"unknown baseline(s) {bad}; choose 'triangulation' or from "
                                         f"{list(BASELINE_METHODS)}")
    return names


def _reset(text):
    """``--momentum-reset``: ``"fit"`` or a number in [0, 1]; ``ValueError`` otherwise."""
    if text == "fit":
        return text
    try:
        value = float(text)
    except (TypeError, ValueError):
        value = float("nan")
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"--momentum-reset must be 'fit' or a number in [0, 1], got {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="kinetrack", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)

    data = sub.add_parser("data", help="inspect and convert recordings")
    dsub = data.add_subparsers(dest="data_command", required=True)
    info = dsub.add_parser("info", help="frames, fps, duration, subject, bone lengths")
    info.add_argument("paths", nargs="+")
    info.add_argument("--fps", type=real(0, lo_open=True), default=None, help="frame rate of AMC files without an index")
    info.add_argument("--json", action="store_true", help="print JSON")
    info.set_defaults(func=cmd_data_info)
    conv = dsub.add_parser("convert", help="convert a recording to .npz or .bvh")
    conv.add_argument("input")
    conv.add_argument("output")
    conv.add_argument("--fps", type=real(0, lo_open=True), default=None,
                      help="frame rate of an AMC without an index")
    conv.set_defaults(func=cmd_data_convert)

    def common_fit(q):
        q.add_argument("--data", default=None, help="corpus folder (default: built-in procedural motions)")
        q.add_argument("--fps", type=real(0, lo_open=True), default=30.0, help="working frame rate (default 30)")
        q.add_argument("--subsample", type=real(0, 1, lo_open=True), default=1.0, help="fraction of pairs the GFMM is fitted on")
        q.add_argument("--max-components", type=integer(1), default=None,
                       help="components the GFMM's minimum-message-length search starts from (default: the "
                            "prior's own)")
        q.add_argument("--covariance", choices=["block", "full", "diag"], default="block")
        q.add_argument("--seed", type=integer(0), default=0, help="seed of the fits and the tracking (default 0)")
        q.add_argument("--reg-covar", type=real(0, lo_open=True), default=None,
                       help="GFMM covariance floor (default: 1e-2 for fit/loglik, the best held-out "
                            "density; 1e-6 for track/compare/demo, the best tracking)")

    fit = sub.add_parser("fit", help="fit one prior and save it")
    common_fit(fit)
    fit.add_argument("--subjects", nargs="+", default=None)
    fit.add_argument("--pretrained", action="store_true",
                     help="rebuild the shipped prior (priors.pretrained): the recommended prior on the CMU "
                          "subjects of --data at 30 frames/s, written to --out or into the package")
    fit.add_argument("--prior", default=None,
                     help="gfmm, diffusion, local, factored (per bone) or limbs (per limb), each "
                          "optionally with +momentum (the second-order prior on it, fitted on pose "
                          "triples)")
    fit.add_argument("--momentum-reset", default="0.25",
                     help="for NAME+momentum: the weight of the first-order component, in [0, 1] or 'fit'")
    fit.add_argument("--out", default=None, help="the model file to write (.npz)")
    fit.set_defaults(func=cmd_fit)

    ll = sub.add_parser("loglik", help="held-out log-likelihood of every prior (paper Table 2)")
    common_fit(ll)
    ll.add_argument("--train", nargs="+", required=True)
    ll.add_argument("--test", nargs="+", required=True)
    ll.add_argument("--priors", type=_csv(str), default=["diffusion", "local", "gfmm"],
                    help="diffusion, local, gfmm, each optionally with +momentum (second order; "
                         "then every prior is scored on the steps of pose triples)")
    ll.add_argument("--json", default=None)
    ll.set_defaults(func=cmd_loglik)

    def common_track(q):
        q.add_argument("--anneal", type=integer(0), default=0, help="annealing layers per frame")
        q.add_argument("--proposal", choices=list(PROPOSALS), default="bootstrap",
                       help="bootstrap: weight whole bodies; partitioned: weight and resample each "
                            "bone by its own keypoints, outward from the torso")
        q.add_argument("--moves", type=integer(0), default=0,
                       help="Metropolis-Hastings sweeps over the bones per frame after resampling "
                            "(resample-move: particles spread over the posterior; see "
                            "tracker.filter.particle.ParticleFilter._move); default 0")
        q.add_argument("--inflation", type=real(0, lo_open=True), default=None,
                       help="variance multiplier of every prior's velocity distribution (default: 1, "
                            "the fitted priors; a saved model keeps its own)")
        q.add_argument("--tail", type=real(0, 1, hi_open=True), default=None,
                       help="weight in [0, 1) of a wide component (16 times the variance) in every "
                            "factor of the products of mixtures (factored, limbs, sklearn, "
                            "sklearn-limbs, also with +momentum): lost limbs come back "
                            "(priors.base.HeavyTail); other priors are unchanged")
        q.add_argument("--momentum-reset", default="0.25",
                       help="for priors named NAME+momentum: the weight of the first-order "
                            "component, a number in [0, 1] or 'fit' (default 0.25, see "
                            "priors.momentum)")
        q.add_argument("--smooth", choices=["rts", "particles"], default=None,
                       help="also smooth offline: rts (Rauch-Tung-Striebel over the filter's estimates) or "
                            "particles (the marginal particle smoother with the prior's transition density); "
                            "track writes the smoothed track to --estimates, --bvh and --trc")
        q.add_argument("--oracle-root", action="store_true",
                       help="ABLATION: hand the true root, first pose and skeleton to the filter "
                            "every frame (isolates the pose prior; not a tracking result)")

    tr = sub.add_parser("track", help="track a person from 2D detections (--keypoints, --rig), or from "
                                      "detections simulated from a recording")
    common_fit(tr)
    common_track(tr)
    tr.add_argument("sequence", nargs="?", default=None,
                    help="a recording (.amc, .bvh, .cdf, .npz) to simulate detections from; it only scores "
                         "the track (without --oracle-root)")
    tr.add_argument("--prior", default=None,
                    help="MODEL.npz, or diffusion|local|gfmm|factored|limbs|sklearn|sklearn-limbs to "
                         "fit now; NAME+momentum fits the second-order prior on NAME (priors.momentum); "
                         "default: the shipped pretrained prior (priors.pretrained)")
    tr.add_argument("--train", nargs="+", default=None,
                    help="training subjects when fitting now (default: all but the tracked subject)")
    tr.add_argument("--seq-fps", type=real(0, lo_open=True), default=None, help="frame rate of an AMC without an index")
    tr.add_argument("--preset", default="recommended",
                    help="a named setting of prior, particles, proposal and moves (tracker.presets: "
                         "recommended, realtime, paper; default recommended); single flags override it")
    tr.add_argument("--particles", type=integer(1), default=None, help="particles (default: the preset's)")
    tr.set_defaults(proposal=None, moves=None, anneal=None)          # None: the preset's
    tr.add_argument("--cameras", type=integer(1, 64), default=4, help="simulated cameras (default 4)")
    tr.add_argument("--noise-px", type=real(0, 1000, lo_open=True), default=5.0, help="detector noise, mean pixels (default 5)")
    tr.add_argument("--dropout", type=real(0, 1, hi_open=True), default=0.1, help="simulated missed detections (default 0.1)")
    tr.add_argument("--outlier-rate", type=real(0, 1, hi_open=True), default=0.05,
                    help="detections that are wrong (simulated, and the likelihood's; default 0.05)")
    tr.add_argument("--swap-rate", type=real(0, 1), default=0.0, help="simulated left-right swaps (default 0)")
    tr.add_argument("--frames", type=integer(2), default=None, help="track only the first N frames")
    tr.add_argument("--keypoints", default=None,
                    help="detections: a folder with one COCO JSON or OpenPose folder per camera (named as the "
                         "rig's cameras), one COCO file, or a Keypoints2D .npz")
    tr.add_argument("--rig", default=None, help="the cameras of --keypoints: .json, .toml (Anipose, "
                                                "Pose2Sim), .yaml/.yml/.xml (OpenCV)")
    tr.add_argument("--rig-scale", type=real(0, lo_open=True), default=1.0,
                    help="metres per translation unit of a TOML or OpenCV rig (0.001 for an Anipose rig in mm)")
    tr.add_argument("--truth", default=None, help="a recording in the rig's frame that scores --keypoints' track")
    tr.add_argument("--estimates", default=None, help="write per-frame joints, spread, root, ESS (.npz or .csv)")
    tr.add_argument("--bvh", default=None, help="write the track as BVH (opens in Blender)")
    tr.add_argument("--trc", default=None, help="write the track as OpenSim TRC")
    tr.add_argument("--rrd", default=None, help="write a Rerun recording")
    tr.add_argument("--log-particles", type=integer(0), default=100, help="particles drawn per frame in --rrd")
    tr.add_argument("--json", default=None, help="write the run's summary as JSON")
    tr.set_defaults(func=cmd_track)

    sim = sub.add_parser("simulate", help="simulate a rig's detections of a recording, written as COCO "
                                          "JSON per camera, rig.json, rig.toml and truth.npz")
    sim.add_argument("sequence", help="a recording (.amc, .bvh, .cdf, .npz)")
    sim.add_argument("--scenario", default="multiview", help="multiview, occluded, twoview or monocular")
    sim.add_argument("--seed", type=integer(0), default=0, help="the detections' seed (as in track and compare)")
    sim.add_argument("--frames", type=integer(2), default=None, help="the first N frames (default all)")
    sim.add_argument("--fps", type=real(0, lo_open=True), default=30.0, help="frame rate of the detections (default 30)")
    sim.add_argument("--seq-fps", type=real(0, lo_open=True), default=None, help="frame rate of an AMC without an index")
    sim.add_argument("--out", required=True, help="folder to write into")
    sim.set_defaults(func=cmd_simulate)

    cmp_ = sub.add_parser("compare", help="priors x particle counts x scenarios x seeds")
    common_fit(cmp_)
    common_track(cmp_)
    cmp_.add_argument("--train", nargs="+", required=True)
    cmp_.add_argument("--test", nargs="+", required=True)
    cmp_.add_argument("--priors", type=_csv(str), default=["diffusion", "local", "gfmm"])
    cmp_.add_argument("--particles", type=integers(1), default=[50, 100, 200, 500, 1000])
    cmp_.add_argument("--scenarios", type=_csv(str), default=["multiview", "occluded", "twoview"],
                      help="multiview, occluded, twoview, monocular (monocular: with --oracle-root only)")
    cmp_.add_argument("--seeds", type=integer(1), default=3, help="tracking seeds per setting (default 3)")
    cmp_.add_argument("--baselines", type=_baselines, default=[],
                      help="'triangulation' (RANSAC, +Kalman, +RTS, +Savitzky-Golay) or a comma list of "
                           "ransac, ransac+kalman, ransac+rts, ransac+savgol: rows beside the priors, on the "
                           "same detections")
    cmp_.add_argument("--first-seed", type=integer(0), default=0,
                      help="tracking seeds are FIRST_SEED ... FIRST_SEED + SEEDS - 1 (default 0): "
                           "more seeds for a finished comparison without repeating its runs")
    cmp_.add_argument("--frames", type=integer(2), default=150, help="frames tracked per test recording")
    cmp_.add_argument("--max-test", type=integer(1), default=None,
                      help="at most this many recordings of each test (and, by default, validation) subject")
    cmp_.add_argument("--max-validate", type=integer(1), default=None,
                      help="at most this many recordings of each validation subject (default: --max-test)")
    cmp_.add_argument("--jobs", type=integer(1), default=1,
                      help="runs at once, one process each (default 1); with --scheduler dask, the workers")
    cmp_.add_argument("--scheduler", default=None,
                      help="run the grid on Dask: 'dask' (a LocalCluster of --jobs workers here) or "
                           "tcp://HOST:PORT (a running cluster's scheduler); needs kinetrack[dask]")
    cmp_.add_argument("--validate", nargs="+", default=None,
                      help="subjects (in neither --train nor --test) to choose each prior's inflation on")
    cmp_.add_argument("--tune-inflation", type=reals(0, lo_open=True), default=None,
                      help="inflation values to choose from per prior and scenario, e.g. 1,2,4,8")
    cmp_.add_argument("--tune-particles", type=integer(1), default=200,
                      help="particles of the validation runs (default 200)")
    cmp_.add_argument("--tune-seeds", type=integer(1), default=1,
                      help="seeds of the validation runs, their errors averaged (default 1)")
    cmp_.add_argument("--out", required=True)
    cmp_.set_defaults(func=cmd_compare)

    from tracker.app import triangulate as app_triangulate

    app_triangulate.add_parser(sub)

    demo = sub.add_parser("demo", help="the whole pipeline on built-in motions (or --data)")
    common_fit(demo)
    demo.add_argument("--out", default="kinetrack-demo")
    demo.add_argument("--test-subject", default=None)
    demo.add_argument("--particles", type=integers(1), default=[50, 200, 500],
                      help="particle counts of the comparison (default 50,200,500)")
    demo.add_argument("--frames", type=integer(2), default=150, help="frames tracked (default 150)")
    demo.add_argument("--anneal", type=integer(0), default=0, help="annealing layers per frame (default 0)")
    demo.add_argument("--proposal", choices=list(PROPOSALS), default="bootstrap",
                      help="bootstrap or partitioned (see kinetrack track --help)")
    demo.add_argument("--inflation", type=real(0, lo_open=True), default=None,
                      help="variance multiplier of every prior's velocity distribution (default 1)")
    demo.add_argument("--moves", type=integer(0), default=0,
                      help="Metropolis-Hastings sweeps per frame (see kinetrack track --help)")
    demo.set_defaults(func=cmd_demo)

    return p


def main(argv=None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:               # --help, or a bad option (argparse printed why)
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    try:
        if getattr(args, "inflation", None) is not None:
            from priors.base import checked_inflation

            checked_inflation(args.inflation)          # before any work
        if getattr(args, "momentum_reset", None) is not None:
            args.momentum_reset = _reset(args.momentum_reset)          # before any work
        if getattr(args, "proposal", None) == "partitioned" and (getattr(args, "anneal", 0) or 0) > 0:
            raise ValueError("--proposal partitioned does not combine with --anneal")
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError, ImportError) as exc:
        _err(str(exc))
        return 2
    except RunsFailed as exc:
        _err(str(exc))
        return 1
    except OSError as exc:        # a write that failed after the checks (a disk filled meanwhile)
        _err(str(exc))            # the writers name their file (observations.atomic)
        return 1
    except KeyboardInterrupt:
        _err("interrupted")
        return 130


if __name__ == "__main__":
    sys.exit(main())
