"""``kinetrack demo``: the whole pipeline on built-in motions (or ``--data``): fit the
three priors, score them on a held-out subject, track one of its recordings with each,
and write a table, a plot and a Rerun recording, with a preset's filter
(:mod:`tracker.presets`) and the single options given over it."""
from __future__ import annotations

import argparse
from pathlib import Path

from tracker.app.commands.compare import Plan, grid_preset, run_comparison
from tracker.app.console import check_writable, info
from tracker.app.fitting import inflate, load_recordings, prepared
from tracker.app.options import FilterOptions, FitOptions, GridOptions, OutputOptions, PriorOptions, RecordingOptions

__all__ = ["add_parser", "run"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``demo`` on an ``argparse`` sub-parser set."""
    p = subparsers.add_parser("demo", help="the whole pipeline on built-in motions (or --data)")
    FitOptions.add_to(p)
    PriorOptions.add_to(p, "inflation")
    FilterOptions.add_to(p, "preset", "proposal", "moves", "anneal")
    GridOptions.add_to(p, "particles", particles=(50, 100, 200))
    RecordingOptions.add_to(p, "frames", frames=150)
    OutputOptions.add_to(p, "out", out="kinetrack-demo")
    p.add_argument("--test-subject", default=None,
                   help="the subject held out, scored and tracked (default: the last subject)")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Run the demo into ``--out``; 0.

    Raises
    ------
    ValueError
        Fewer than two subjects, an unknown ``--test-subject``, bad settings.
    """
    import time

    from tracker.app.tracking import markdown_table
    from tracker.data.simulation import SCENARIOS
    from tracker.loglik import PRIOR_KINDS, format_table, loglik_table
    from tracker.pipeline import track_prepared

    t0 = time.perf_counter()
    fit, width, flt = FitOptions.from_args(args), PriorOptions.from_args(args), FilterOptions.from_args(args)
    particles, frames = GridOptions.from_args(args).particles, RecordingOptions.from_args(args).frames
    preset = grid_preset(flt, width, PRIOR_KINDS, smooth=None)
    info(f"settings: preset {preset.grid_summary(PRIOR_KINDS, particles)}")
    out_dir = Path(OutputOptions.from_args(args).out)
    out_dir.mkdir(parents=True, exist_ok=True)
    check_writable(str(out_dir / "results.json"), "--out")
    seqs = load_recordings(fit.data, None, fit.fps)
    subjects = sorted({s.subject for s in seqs})
    if len(subjects) < 2:
        raise ValueError("the demo needs recordings of at least two subjects")
    test_subject = args.test_subject or subjects[-1]
    if test_subject not in subjects:
        raise ValueError(f"--test-subject {test_subject!r}: not among {subjects}")
    info(f"{len(seqs)} recordings of {len(subjects)} subjects ({'real: ' + fit.data if fit.data else 'procedural'}); "
         f"held out: {test_subject}")
    train = prepared([s for s in seqs if s.subject != test_subject], fit.fps)
    held = prepared([s for s in seqs if s.subject == test_subject], fit.fps)
    rows, priors, _ = loglik_table(train, held, kinds=PRIOR_KINDS, verbose=1, log=info,
                                   **fit.gfmm_options(tracking=True))
    table = format_table(rows)
    print("Held-out log-likelihood per frame (higher is better):\n" + table + "\n")
    inflate(priors.values(), preset)
    (out_dir / "loglik.md").write_text(table + "\n")
    order = {"walk": 0, "run": 1, "turn": 2}
    test = sorted(held, key=lambda p: order.get(p.action, 9))[0]
    plan = Plan(["multiview"], particles, 1, 0, frames, True, 1, preset)
    summary = run_comparison(priors, [test], plan, out_dir,
                             {"data": fit.data or "synthetic", "test": test.name, "frames": frames,
                              "preset": preset.name, "proposal": preset.proposal, "moves": preset.moves,
                              "scenario": SCENARIOS["multiview"].__dict__})
    print(f"Tracking {test.name} ({frames} frames, 4 cameras, oracle root: the prior-only "
          "ablation), MPJPE in mm:\n"
          + markdown_table(summary) + "\n")
    rrd = out_dir / "gfmm_tracking.rrd"
    n_rrd = max(particles)
    _, s = track_prepared(test, priors["gfmm"], SCENARIOS["multiview"], n_rrd, seed=fit.seed,
                          oracle_root=True, max_frames=frames, rrd=rrd, log_particles=100, proposal=preset.proposal,
                          moves=preset.moves)
    print(f"GFMM with {n_rrd} particles: MPJPE {s['mpjpe_mm']:.1f} mm, {s['fps']:.0f} frames/s")
    _from_detections(test, priors["gfmm"], fit.seed, particles, preset.moves, frames, out_dir)
    print(f"wrote {out_dir}/: loglik.md, results.md, results.json, mpjpe_vs_particles.png, {rrd.name}, "
          "detections.md")
    print(f"open the recording with: rerun {rrd}")
    print(f"done in {time.perf_counter() - t0:.0f} s")
    return 0


def _from_detections(test, prior, seed: int, particles, moves: int, frames: int | None, out_dir: Path) -> None:
    """The demo's honest part: the same detections tracked with nothing handed in (root,
    first pose and skeleton from the detections, partitioned with at least ten sweeps of
    moves), against the triangulation baseline a user would run instead; ``detections.md``."""
    from observations.keypoints import KeypointLikelihood
    from tracker.baseline.triangulation import run_baseline
    from tracker.data.simulation import SCENARIOS, simulated_detections
    from tracker.metrics import mpjpe
    from tracker.pipeline import track_prepared
    from tracker.window_fit import window_fit

    sc = SCENARIOS["multiview"]
    n, moves = min(100, max(particles)), max(moves, 10)
    res, s = track_prepared(test, prior, sc, n, seed=seed, max_frames=frames, proposal="partitioned",
                            moves=moves, smooth="rts")
    p, kp, rig, noise = simulated_detections(test, sc, seed, frames)
    truth = p.positions[:kp.n_frames]
    likelihood = KeypointLikelihood.from_noise(rig, noise)                   # the tracker's
    refined = window_fit(res.estimates, kp, likelihood, p.fps, res.lengths)
    rows = [(f"GFMM, {n} particles, partitioned, {moves} sweeps of moves", s["mpjpe_mm"]),
            ("  the same, refined as each frame comes (window, causal)", mpjpe(refined, truth)),
            ("  the same, smoothed offline (rts)", s["smoothed_mpjpe_mm"])]
    eps = likelihood.outlier_rate
    rows += [(m, mpjpe(run_baseline(kp, rig, noise.sigma_px, p.fps, m, outlier_rate=eps).joints, truth))
             for m in ("ransac", "ransac+kalman", "ransac+window", "ransac+rts", "ransac+bundle")]
    table = "| tracked from the detections alone | MPJPE (mm) |\n|---|---:|\n" + "\n".join(
        f"| {name} | {err:.1f} |" for name, err in rows)
    print(f"Tracking {test.name} from the detections alone (no root, pose or skeleton handed in):\n{table}\n")
    (out_dir / "detections.md").write_text(table + "\n")
