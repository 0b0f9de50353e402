"""``kinetrack compare --train S.. --test S.. --out DIR``: every prior x particle count x
scenario x seed (:func:`tracker.app.tracking.run_grid`), resumable in ``--out``
(:class:`tracker.app.runstore.RunStore`), with a preset's filter (:mod:`tracker.presets`)
and the single options given over it."""
from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from tracker.app.console import check_writable, error, info, progress_bar
from tracker.app.fitting import check_tail, fit_named_prior, inflate, load_recordings, prepared
from tracker.app.options import (REQUIRED, DetectionOptions, FilterOptions, FitOptions, GridOptions, OutputOptions,
                                 PriorOptions, RecordingOptions, SchedulerOptions, SubjectOptions)
from tracker.presets import MOMENTUM, TAILED, Preset

__all__ = ["add_parser", "run", "GRID_OPTIONS", "RunsFailed", "Plan", "grid_preset", "run_comparison"]

#: Options of ``compare`` that only choose which runs to make (the cells of the grid, the
#: schedule, the output): every other option is a setting all runs share, and a
#: comparison resumes in an ``--out`` only when those are the same (tracker.app.runstore).
GRID_OPTIONS = frozenset({"command", "func", "out", "jobs", "scheduler", "priors", "particles", "scenarios", "seeds",
                          "first_seed", "test", "max_test", "validate", "max_validate", "tune_inflation",
                          "tune_particles", "tune_seeds", "baselines"})


class RunsFailed(RuntimeError):
    """Some runs of a comparison were lost with their workers twice (exit status 1)."""


@dataclass(frozen=True)
class Plan:
    """The runs of a comparison: the cells of its grid and the filter they share.

    Parameters
    ----------
    scenarios : sequence of str
        Scenarios (:data:`tracker.data.simulation.SCENARIOS`).
    particles : sequence of int
        Particle counts.
    seeds : int
        Tracking seeds per cell, from ``first_seed``.
    first_seed : int
        The first tracking seed.
    frames : int or None
        Frames tracked per recording (``None``: all).
    oracle_root : bool
        The prior-only ablation (the true root handed to the filter).
    jobs : int
        Runs at once.
    preset : Preset
        The filter: proposal, moves, annealing, offline smoothing.
    floor : str or None
        ``--floor`` of every tracked run.
    """

    scenarios: Sequence[str]
    particles: Sequence[int]
    seeds: int
    first_seed: int
    frames: int | None
    oracle_root: bool
    jobs: int
    preset: Preset
    floor: str | None = None


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``compare`` on an ``argparse`` sub-parser set."""
    p = subparsers.add_parser("compare", help="priors x particle counts x scenarios x seeds")
    FitOptions.add_to(p)
    PriorOptions.add_to(p, "priors", "tail", "inflation", "momentum_reset")
    SubjectOptions.add_to(p, "train", "test", train=REQUIRED, test=REQUIRED)
    FilterOptions.add_to(p, "preset", "proposal", "moves", "anneal", "smooth", "oracle_root")
    DetectionOptions.add_to(p, "scenarios", "floor")
    GridOptions.add_to(p)
    RecordingOptions.add_to(p, "frames", frames=150)
    SchedulerOptions.add_to(p)
    OutputOptions.add_to(p, "out", out=REQUIRED)
    p.set_defaults(func=run)
    return p


def grid_preset(flt: FilterOptions, width: PriorOptions, priors: Sequence[str], **fixed) -> Preset:
    """The preset of a grid of ``priors``, the single options given over it: its tail
    for those priors that take one (dropped when none does), its width and filter;
    ``fixed`` as :meth:`tracker.app.options.FilterOptions.resolve`."""
    tailed = [k for k in priors if k.removesuffix(MOMENTUM) in TAILED]
    return flt.resolve(width, name=(tailed or list(priors) or [None])[0], **fixed)


def run(args: argparse.Namespace) -> int:
    """Run the comparison into ``--out``; 0.

    Raises
    ------
    ValueError
        Bad or contradictory settings, before any work; another comparison's ``--out``.
    RunsFailed
        Runs lost with their workers twice (the finished ones are written).
    KeyboardInterrupt
        Interrupted, after writing the finished runs as partial results.
    """
    from tracker.app.schedulers import open_scheduler
    from tracker.data.simulation import SCENARIOS
    from tracker.presets import check_prior_name

    fit, width, flt = FitOptions.from_args(args), PriorOptions.from_args(args), FilterOptions.from_args(args)
    subjects, grid = SubjectOptions.from_args(args), GridOptions.from_args(args)
    sched = SchedulerOptions.from_args(args)
    det, frames = DetectionOptions.from_args(args), RecordingOptions.from_args(args).frames
    scenarios = det.scenarios
    for k in width.priors:
        check_prior_name(k, "--priors")
    check_tail(width.tail, width.priors)
    tuned = grid.tune_inflation is not None and width.inflation is None
    preset = grid_preset(flt, width, width.priors, **({"inflation": None} if tuned else {}))
    info(f"settings: preset {preset.grid_summary(width.priors, grid.particles)}")
    for sc in scenarios:
        if sc not in SCENARIOS:
            raise ValueError(f"--scenarios: unknown scenario {sc!r}; choose from {sorted(SCENARIOS)}")
    from tracker.pipeline import check_smoother

    for sc in scenarios:
        check_smoother(preset.smooth, SCENARIOS[sc].cameras, f"--scenarios {sc}")
    overlap = set(subjects.train) & set(subjects.test)
    if overlap:
        raise ValueError(f"subjects {sorted(overlap)} are in both --train and --test")
    from tracker.resources import check_memory

    check_memory(max(grid.particles), max(SCENARIOS[sc].cameras for sc in scenarios), "--particles",
                 n_frames=frames, keep_history=preset.smooth == "particles", copies=sched.jobs,
                 bundle=preset.smooth == "bundle")
    validate = list(grid.validate or [])
    values = grid.tune_inflation
    if (values is None) != (not validate):
        raise ValueError("--tune-inflation and --validate go together")
    if values is not None:
        from priors.base import checked_inflation

        if width.inflation is not None:
            raise ValueError("--inflation and --tune-inflation exclude each other")
        if not values:
            raise ValueError("--tune-inflation: give at least one value")
        values = [checked_inflation(f) for f in values]
        clash = set(validate) & (set(subjects.train) | set(subjects.test))
        if clash:
            raise ValueError(f"--validate subjects {sorted(clash)} are also in --train or --test")
    where = OutputOptions.from_args(args).out
    out_dir = Path(where)
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"--out {where}: exists and is not a folder")
    out_dir.mkdir(parents=True, exist_ok=True)
    check_writable(str(out_dir / "results.json"), "--out")
    store = _open_store(args, preset, width, out_dir)
    if len(store):
        info(f"resuming in {out_dir}: {len(store)} finished runs there are kept, not run again")
    plan = Plan(scenarios, grid.particles, grid.seeds, grid.first_seed, frames, flt.oracle_root, sched.jobs, preset,
                det.floor)
    with open_scheduler(sched.scheduler, sched.jobs) as client:
        if client is not None:
            info(f"runs on Dask: {sched.scheduler} ({len(client.scheduler_info()['workers'])} workers)")
        return _compare(fit, width, subjects, grid, plan, out_dir, validate, values, store, client)


def _open_store(args: argparse.Namespace, preset: Preset, width: PriorOptions, out_dir: Path):
    """The comparison's :class:`tracker.app.runstore.RunStore` in ``out_dir`` (created, or
    reopened to resume when its shared settings are these): every option but those of
    :data:`GRID_OPTIONS`, the preset's settings in place of its name."""
    from tracker.app.runstore import RunStore

    context = {k: v for k, v in vars(args).items() if k not in GRID_OPTIONS and k != "preset"}
    context.update(proposal=preset.proposal, moves=preset.moves, anneal=preset.anneal, smooth=preset.smooth,
                   tail=preset.tail, inflation=preset.inflation, momentum_reset=width.momentum_reset)
    return RunStore.open(out_dir, dict(sorted(context.items())))


def _first_per_subject(recordings: Sequence, limit: int | None) -> list:
    """At most ``limit`` recordings per subject (all when ``limit`` is None), in order."""
    if limit is None:
        return list(recordings)
    per: dict[str, int] = {}
    kept = []
    for p in recordings:
        per[p.subject] = per.get(p.subject, 0) + 1
        if per[p.subject] <= limit:
            kept.append(p)
    return kept


def _compare(fit: FitOptions, width: PriorOptions, subjects: SubjectOptions, grid: GridOptions, plan: Plan,
             out_dir: Path, validate: list[str], values: list[float] | None, store, client) -> int:
    """The work of :func:`run`, its settings checked."""
    from tracker.app.tracking import markdown_table
    from tracker.data.simulation import SCENARIOS
    from tracker.pipeline import fit_root_model

    preset = plan.preset
    seqs = load_recordings(fit.data, list(subjects.train) + list(subjects.test) + validate, fit.fps)
    train = prepared([s for s in seqs if s.subject in set(subjects.train)], fit.fps)
    tests = _first_per_subject(prepared([s for s in seqs if s.subject in set(subjects.test)], fit.fps),
                               grid.max_test)
    validation = _first_per_subject(prepared([s for s in seqs if s.subject in set(validate)], fit.fps),
                                    grid.max_test if grid.max_validate is None else grid.max_validate
                                    ) if validate else []
    priors = {k: fit_named_prior(k, train, fit, reset=width.momentum_reset) for k in width.priors}
    inflate(priors.values(), preset)
    config = {"data": fit.data or "synthetic", "train": subjects.train, "test": subjects.test,
              "tests": [t.name for t in tests], "fps": fit.fps, "frames": plan.frames,
              "oracle_root": plan.oracle_root, "baselines": grid.baselines, "seeds": plan.seeds,
              "first_seed": plan.first_seed, "preset": preset.name, "anneal": preset.anneal,
              "proposal": preset.proposal, "moves": preset.moves, "tail": preset.tail,
              "inflation": 1.0 if preset.inflation is None else preset.inflation,
              "scenarios": {s: SCENARIOS[s].__dict__ for s in plan.scenarios},
              "n_components": {k: getattr(getattr(p, "first_", p), "n_components_", None)
                               for k, p in priors.items()},
              "momentum_reset": {k: p.reset_ for k, p in priors.items() if hasattr(p, "reset_")}}
    if not plan.oracle_root:
        config["_root_model"] = fit_root_model(train)
    chosen = None
    if values is not None:
        chosen = _tune(priors, validation, values, plan, grid, config, store, client)
    baseline_rows = []
    if grid.baselines:
        from tracker.app.tracking import run_baselines

        baseline_rows = run_baselines(tests, plan.scenarios, plan.seeds, grid.baselines, plan.frames,
                                      plan.first_seed)
    summary = run_comparison(priors, tests, plan, out_dir, config, inflation=chosen, extra=baseline_rows,
                             store=store, client=client)
    print(markdown_table(summary))
    print(f"wrote {out_dir / 'results.json'}, {out_dir / 'results.md'}, {out_dir / 'mpjpe_vs_particles.png'}")
    return 0


def _tune(priors: dict, validation: list, values: list[float], plan: Plan, grid: GridOptions, config: dict,
          store=None, client=None) -> dict:
    """Choose each prior's inflation per scenario on the validation recordings; record the
    choice and the validation errors in ``config``."""
    from tracker.app.tracking import tune_inflation

    n, seeds, preset = grid.tune_particles, grid.tune_seeds, plan.preset
    info(f"choosing each prior's inflation from {values} on {len(validation)} validation recordings "
         f"({n} particles, {seeds} seed{'s' * (seeds > 1)})")
    bar = progress_bar("validation")
    total = len(values) * len(priors) * len(plan.scenarios) * len(validation) * seeds
    done = [0]

    def tick(row, _done, _total):
        done[0] += 1
        bar(done[0], total)

    chosen, errors = tune_inflation(priors, validation, plan.scenarios, values, n, seeds=seeds,
                                    oracle_root=plan.oracle_root, root_model=config.get("_root_model"),
                                    max_frames=plan.frames, anneal_layers=preset.anneal, proposal=preset.proposal,
                                    moves=preset.moves, jobs=plan.jobs, on_result=tick, store=store, client=client,
                                    floor=plan.floor)
    config["inflation"] = {k: {sc: chosen[(k, sc)] for sc in plan.scenarios} for k in priors}
    config["validation"] = {
        "recordings": [v.name for v in validation], "particles": n, "seeds": seeds, "grid": values,
        "mpjpe_mm": {k: {sc: {str(f): e for f, e in errors[(k, sc)].items()} for sc in plan.scenarios}
                     for k in priors},
    }
    for k in priors:
        info(f"  {k}: inflation " + ", ".join(f"{sc} {chosen[(k, sc)]:g}" for sc in plan.scenarios))
    return chosen


def run_comparison(priors: dict, tests: Sequence, plan: Plan, out_dir: Path, config: dict,
                   inflation: dict | None = None, extra: Sequence[dict] = (), store=None, client=None) -> dict:
    """Run the grid, saving the tables after every run; ``extra`` rows (the baselines)
    come first.

    Interrupted, it writes the finished runs as partial results (cells marked) and
    re-raises: the command exits 130, and with a ``store`` the same command resumes.

    Returns
    -------
    dict
        The summary (:func:`tracker.app.tracking.summarise`).

    Raises
    ------
    RunsFailed
        Runs lost with their workers twice, after the others are written.
    """
    from tracker.app.tracking import expected_runs, run_grid, write_outputs

    preset = plan.preset
    rows: list[dict] = list(extra)
    expected = expected_runs(list(priors), tests, plan.scenarios, plan.particles, plan.seeds, plan.oracle_root,
                             preset.smooth, [r["prior"] for r in extra])
    total = int(sum(expected.values()))
    bar = progress_bar("tracking")
    failed: list[dict] = []

    def on_result(row, done, n_runs):
        rows.append(row)
        bar(done, n_runs)
        write_outputs(rows, out_dir, config, expected, partial=len(rows) < total, failed=failed)

    try:
        run_grid(priors, tests, plan.scenarios, plan.particles, plan.seeds, oracle_root=plan.oracle_root,
                 root_model=config.get("_root_model"), max_frames=plan.frames, anneal_layers=preset.anneal,
                 proposal=preset.proposal, jobs=plan.jobs, on_result=on_result, inflation=inflation,
                 moves=preset.moves, first_seed=plan.first_seed, smooth=preset.smooth, store=store,
                 client=client, failed=failed, floor=plan.floor)
    except KeyboardInterrupt:
        config.pop("_root_model", None)
        write_outputs(rows, out_dir, config, expected, partial=True, failed=failed)
        resume = " (the same command resumes it)" if store is not None else ""
        info(f"interrupted: {len(rows)} of {total} rows finished, written to {out_dir / 'results.json'} "
             f"as partial results{resume}")
        raise
    config.pop("_root_model", None)
    summary = write_outputs(rows, out_dir, config, expected, failed=failed)
    for f in failed:
        k = f["key"]
        error(f"run failed: {k['prior']}, {k['sequence']}, {k['scenario']}, {k['particles']} particles, seed "
              f"{k['seed']}: {f['reason']}")
    if failed:
        raise RunsFailed(f"{len(failed)} runs failed and are missing from the results (marked partial); "
                         "the same command runs them again")
    return summary
