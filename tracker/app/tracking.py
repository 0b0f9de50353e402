"""The comparison grid: priors × scenarios × particle counts × seeds, its tables and plots.

Scenarios and their simulated detections are :mod:`tracker.data.simulation`'s.  Real detections (``keypoints`` with their
``rig``) are used as they are.  The likelihood is matched to the simulated
detector (:meth:`observations.keypoints.KeypointLikelihood.from_noise`).  The recording
is the ground truth only: the skeleton, the first pose and the root are found from the
detections and tracked (:func:`tracker.pipeline.track_detections`).  With
``oracle_root=True`` the true skeleton, first pose and root of every frame are handed to
the filter instead, which isolates the pose prior: an ablation, not a tracking result.

Random streams: the detections and the filter draw from independent children of
``numpy.random.SeedSequence(seed)``, so a seed fixes a run and the detections do not
change with the prior or the particle count.
"""
from __future__ import annotations

import copy
from pathlib import Path
from typing import Callable, Sequence as Seq

import numpy as np

from tracker import presets
from tracker.data.dataset import Prepared
from tracker.data.simulation import SCENARIOS, simulated_detections
from tracker.pipeline import fit_root_model, track_prepared
from tracker.metrics import mpjpe
from tracker.filter.root import ConstantVelocityRoot

__all__ = ["run_baselines", "fit_root_model", "run_grid",
           "tune_inflation", "summarise", "write_outputs"]


# -- the comparison grid ----------------------------------------------------------------
#: Appended to a prior's name in the rows of a comparison run with the true root, so that
#: the prior-only ablation is never read as a tracking result.
ORACLE_LABEL = " (oracle root)"


def smoothed_label(kind: str, smooth: str) -> str:
    """The row name of a prior's smoothed track: ``"limbs (smoothed: rts)"``, and for a
    causal smoother (:data:`tracker.presets.CAUSAL_SMOOTHERS`) ``"limbs (refined: window)"``."""
    return f"{kind} ({presets.smoothed_word(smooth)}: {smooth})"


def _job(args) -> list[dict]:
    """One run of the grid: its row, and with a smoother the smoothed track's row too
    (the prior's name with the smoother's, its MPJPE in ``mpjpe_mm``)."""
    (prep, kind, prior, scenario, n, seed, oracle, root_model, max_frames, anneal, proposal, inflation, moves,
     smooth, floor) = args
    if inflation is not None:       # a shallow copy: the fitted state is shared, not copied
        prior = copy.copy(prior)
        prior.inflation = inflation
    _, s = track_prepared(prep, prior, scenario, n, seed, oracle, root_model, anneal, max_frames,
                          proposal=proposal, moves=moves, smooth=None if oracle else smooth,
                          floor=None if oracle else floor)
    row = {"prior": kind + (ORACLE_LABEL if oracle else ""), "sequence": prep.name, "subject": prep.subject,
           "scenario": scenario.name, "particles": n, "seed": seed,
           "inflation": float(getattr(prior, "inflation", 1.0)), **s}
    if "smoothed_mpjpe_mm" not in s:
        return [row]
    smoothed = dict(row, prior=smoothed_label(kind, smooth), offline=presets.smoothed_word(smooth) == "smoothed",
                    mpjpe_mm=s["smoothed_mpjpe_mm"],
                    mpjpe_root_aligned_mm=s["smoothed_mpjpe_root_aligned_mm"])
    return [row, smoothed]


def run_key(purpose: str, kind: str, prep: Prepared, scenario: str, n_particles: int, seed: int,
            inflation: float | None) -> dict:
    """The settings that tell one run of a grid from another (its
    :class:`tracker.app.runstore.RunStore` key); the settings every run shares are the
    store's context."""
    return {"purpose": purpose, "prior": kind, "sequence": prep.name, "scenario": scenario,
            "particles": int(n_particles), "seed": int(seed),
            "inflation": None if inflation is None else float(inflation)}


def run_grid(
    priors: dict,
    tests: Seq[Prepared],
    scenarios: Seq[str],
    particles: Seq[int],
    seeds: int = 3,
    oracle_root: bool = False,
    root_model: ConstantVelocityRoot | None = None,
    max_frames: int | None = 150,
    anneal_layers: int = 0,
    proposal: str = "bootstrap",
    jobs: int = 1,
    on_result: Callable[[dict, int, int], None] | None = None,
    inflation: dict | None = None,
    moves: int = 0,
    first_seed: int = 0,
    smooth: str | None = None,
    store=None,
    purpose: str = "test",
    client=None,
    failed: list | None = None,
    floor: str | None = None,
) -> list[dict]:
    """Track every test recording with every prior, particle count, scenario and seed
    (seeds ``first_seed`` to ``first_seed + seeds - 1``: more seeds later without
    repeating the first).

    ``inflation`` maps ``(prior name, scenario)`` to the inflation that prior runs with
    in that scenario (e.g. from :func:`tune_inflation`); without an entry a prior keeps
    its own.  ``smooth`` (a smoother of :func:`tracker.pipeline.track_detections`) adds
    each tracked run's smoothed row; ``floor`` (its ``floor``) is every tracked run's.
    ``on_result(row, done, total)`` is called for every row as its run finishes (``done``
    and ``total`` count runs; to save progress).

    ``store`` (a :class:`tracker.app.runstore.RunStore`) makes the grid resumable: a run
    whose key (:func:`run_key`, with ``purpose``) is in the store is not run again (its
    rows are reported through ``on_result`` first), and every run is saved there as it
    finishes.

    The runs are computed here (``jobs <= 1``), in ``jobs`` worker processes, or on the
    Dask ``client`` (:mod:`tracker.app.schedulers`); a run lost with its worker is retried
    once, and one lost twice is appended to ``failed`` (its key and the reason) instead
    of stopping the grid.

    Returns the rows in the order of the grid (scenario, prior, particles, seed,
    recording), whatever order the runs finished in, so ``jobs`` does not change them.

    Raises
    ------
    KeyboardInterrupt
        When interrupted, after ``on_result`` has seen every finished run (and the store
        saved it); the workers of ``jobs > 1`` are stopped.
    """
    for name in scenarios:
        if name not in SCENARIOS:
            raise ValueError(f"unknown scenario {name!r}; choose from {sorted(SCENARIOS)}")
    if any(int(n) < 1 for n in particles):
        raise ValueError(f"particle counts must be >= 1, got {list(particles)}")
    work, keys = [], []
    for sc in scenarios:
        for kind, prior in priors.items():
            f = (inflation or {}).get((kind, sc))
            for n in particles:
                for seed in range(first_seed, first_seed + seeds):
                    for p in tests:
                        work.append((p, kind, prior, SCENARIOS[sc], int(n), seed, oracle_root, root_model,
                                     max_frames, anneal_layers, proposal, f, moves, smooth, floor))
                        keys.append(run_key(purpose, kind, p, sc, n, seed, f))
    results: list[list[dict] | None] = [None] * len(work)
    total = len(work)
    done = 0

    def finished(i: int, got: list[dict], fresh: bool) -> None:
        nonlocal done
        results[i] = got
        if fresh and store is not None:
            store.put(keys[i], got)
        done += 1
        if on_result:
            for row in got:
                on_result(row, done, total)

    todo = []
    for i, key in enumerate(keys):
        saved = store.get(key) if store is not None else None
        if saved is None:
            todo.append(i)
        else:
            finished(i, saved, fresh=False)
    from tracker.app.schedulers import run_tasks

    def lost(i: int, reason: str) -> None:
        if failed is None:
            raise RuntimeError(f"run {keys[i]}: {reason}")
        failed.append({"key": keys[i], "reason": reason})

    run_tasks(_job, work, todo, jobs=jobs, client=client, done=lambda i, got: finished(i, got, fresh=True),
              failed=lost)
    return [row for got in results if got is not None for row in got]


def run_baselines(
    tests: Seq[Prepared],
    scenarios: Seq[str],
    seeds: int,
    methods: Seq[str],
    max_frames: int | None = 150,
    first_seed: int = 0,
    sigma_acc: float | None = None,
) -> list[dict]:
    """The triangulation baseline (:mod:`tracker.baseline.triangulation`) on the detections every
    prior of :func:`run_grid` sees for the same recordings, scenarios and seeds: rows like
    :func:`run_grid`'s, with ``prior`` the method's name and ``particles`` 0.  Scenarios
    of one camera have nothing to triangulate and give no rows.  ``sigma_acc`` (m/s^2) is
    the Kalman model's acceleration noise (default: the mocap value at the rate)."""
    import time

    from observations.keypoints import KeypointLikelihood
    from tracker.baseline.triangulation import BASELINE_METHODS, run_baseline

    for m in methods:
        if m not in BASELINE_METHODS:
            raise ValueError(f"unknown baseline {m!r}; choose from {list(BASELINE_METHODS)}")
    rows = []
    for sc in scenarios:
        scenario = SCENARIOS[sc]
        if scenario.cameras < 2:
            continue
        for seed in range(first_seed, first_seed + seeds):
            for prep in tests:
                p, kp, rig, noise = simulated_detections(prep, scenario, seed, max_frames)
                truth = p.positions[:kp.n_frames]
                eps = KeypointLikelihood.from_noise(rig, noise).outlier_rate      # the tracker's
                for m in methods:
                    t0 = time.perf_counter()
                    est = run_baseline(kp, rig, noise.sigma_px, p.fps, m, sigma_acc=sigma_acc, outlier_rate=eps).joints
                    secs = time.perf_counter() - t0
                    rows.append({"prior": m, "sequence": p.name, "subject": p.subject, "scenario": sc,
                                 "particles": 0, "seed": seed, "inflation": 1.0, "frames": int(kp.n_frames),
                                 "oracle_root": False, "baseline": True,
                                 "mpjpe_mm": mpjpe(est, truth),
                                 "mpjpe_root_aligned_mm": mpjpe(est, truth, root_aligned=True),
                                 "ess_mean": 0.0, "ess_min": 0.0, "fps": kp.n_frames / max(secs, 1e-9),
                                 "n_resamples": 0, "degenerate_frames": 0, "log_evidence": 0.0})
    return rows


def tune_inflation(
    priors: dict,
    validation: Seq[Prepared],
    scenarios: Seq[str],
    grid: Seq[float],
    n_particles: int,
    seeds: int = 1,
    **grid_params,
) -> tuple[dict, dict]:
    """Each prior's inflation per scenario, chosen on validation recordings.

    Every prior tracks every validation recording with every value of ``grid``
    (``seeds`` seeds, ``n_particles`` particles, the other settings of :func:`run_grid`
    from ``grid_params``); the value of lowest MPJPE, averaged over recordings and
    seeds, wins, the smaller on a tie.  One seed is a noisy choice where tracking
    sometimes loses a limb (the occluded scenario): a few seeds make it steadier.

    Raises ``KeyboardInterrupt`` when interrupted (from :func:`run_grid`): a choice from
    part of the runs would be silently wrong.  With a ``store`` in ``grid_params`` the
    validation runs are kept there (``purpose="validation"``) and a resumed tuning
    repeats none.

    Returns
    -------
    chosen : dict
        ``{(prior name, scenario): inflation}``, for ``run_grid(..., inflation=chosen)``.
    errors : dict
        ``{(prior name, scenario): {inflation: mean MPJPE (mm)}}`` of the validation runs.
    """
    from priors.base import checked_inflation

    grid = sorted({checked_inflation(f) for f in grid})
    if not grid:
        raise ValueError("the inflation grid is empty")
    if not validation:
        raise ValueError("no validation recordings to choose the inflation on")
    seeds = int(seeds)
    if seeds < 1:
        raise ValueError(f"seeds: must be at least 1, got {seeds}")
    rows = []
    for f in grid:
        rows += run_grid(priors, validation, scenarios, [n_particles], seeds,
                         inflation={(k, sc): f for k in priors for sc in scenarios}, purpose="validation",
                         **grid_params)
    errors = {(kind, sc): {f: float(np.mean([r["mpjpe_mm"] for r in rows if r["prior"].removesuffix(ORACLE_LABEL) == kind
                                              and r["scenario"] == sc and r["inflation"] == f]))
                           for f in grid}
              for kind in priors for sc in scenarios}
    chosen = {key: min(grid, key=lambda f: (err[f], f)) for key, err in errors.items()}
    return chosen, errors


def summarise(rows: Seq[dict], expected: dict | None = None) -> dict:
    """Mean and spread of MPJPE over seeds (each seed averaged over test recordings).

    ``expected`` (from :func:`expected_runs`) adds to every cell ``runs``,
    ``expected_runs`` and ``complete``: a cell of an interrupted comparison averages only
    the runs that finished, and says so.

    Returns ``{scenario: {prior: {particles: {"mean", "std", "n_seeds", "ess_mean", "fps"}}}}``.
    """
    out: dict = {}
    keys = sorted({(r["scenario"], r["prior"], r["particles"]) for r in rows})
    for sc, kind, n in keys:
        sel = [r for r in rows if (r["scenario"], r["prior"], r["particles"]) == (sc, kind, n)]
        by_seed: dict[int, list[float]] = {}
        for r in sel:
            by_seed.setdefault(r["seed"], []).append(r["mpjpe_mm"])
        per_seed = np.array([np.mean(v) for v in by_seed.values()])
        cell = out.setdefault(sc, {}).setdefault(kind, {})[n] = {
            "mean": float(per_seed.mean()),
            "std": float(per_seed.std(ddof=1)) if len(per_seed) > 1 else 0.0,
            "n_seeds": len(per_seed),
            "ess_mean": float(np.mean([r["ess_mean"] for r in sel])),
            "fps": float(np.mean([r["fps"] for r in sel])),
        }
        if expected is not None:
            want = int(expected.get((sc, kind, n), len(sel)))
            cell.update(runs=len(sel), expected_runs=want, complete=len(sel) >= want)
    return out


def expected_runs(priors: Seq[str], tests: Seq[Prepared], scenarios: Seq[str], particles: Seq[int], seeds: int,
                  oracle_root: bool = False, smooth: str | None = None, baselines: Seq[str] = ()) -> dict:
    """``{(scenario, row label, particles): runs}`` a complete comparison has: what
    :func:`summarise` marks cells complete against."""
    labels = [k + (ORACLE_LABEL if oracle_root else "") for k in priors]
    if smooth and not oracle_root:
        labels += [smoothed_label(k, smooth) for k in priors]
    per_cell = len(tests) * int(seeds)
    out = {(sc, label, int(n)): per_cell for sc in scenarios for label in labels for n in particles}
    out.update({(sc, m, 0): per_cell for sc in scenarios if SCENARIOS[sc].cameras >= 2 for m in baselines})
    return out


def markdown_table(summary: dict) -> str:
    """MPJPE (mm, mean ± std over seeds): one row per prior and particle count; a cell
    of an unfinished comparison says how many of its runs it averages."""
    scen = list(summary)
    lines = ["| Prior | Particles | " + " | ".join(f"{s} MPJPE (mm)" for s in scen) + " |",
             "|---|---:|" + "---:|" * len(scen)]
    kinds = sorted({k for s in scen for k in summary[s]})
    parts = sorted({n for s in scen for k in summary[s] for n in summary[s][k]})
    for k in kinds:
        for n in parts:
            cells = []
            for s in scen:
                c = summary[s].get(k, {}).get(n)
                text = "-" if c is None else f"{c['mean']:.1f} ± {c['std']:.1f}"
                if c is not None and not c.get("complete", True):
                    text += f" (partial: {c['runs']}/{c['expected_runs']} runs)"
                cells.append(text)
            if all(c == "-" for c in cells):
                continue
            lines.append(f"| {k} | {n if n else '-'} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _row_order(row: dict) -> tuple:
    return (row["scenario"], row["prior"], row["particles"], row["seed"], row["sequence"])


def write_outputs(rows: Seq[dict], out_dir: Path, config: dict, expected: dict | None = None,
                  partial: bool = False, failed: Seq[dict] = ()) -> dict:
    """``results.json``, ``results.md`` and ``mpjpe_vs_particles.png`` in ``out_dir``,
    each written atomically.

    Rows are written in a fixed order (scenario, prior, particles, seed, recording), so
    the same runs give the same file however they were scheduled.  ``partial`` (an
    interrupted comparison, or one with ``failed`` runs: their keys and reasons, listed
    in ``results.json``) is recorded in ``results.json`` and heads ``results.md``;
    with ``expected`` (:func:`expected_runs`) every cell says whether it is complete.
    Non-finite figures are written as ``null`` (strict JSON).
    """
    from observations.atomic import atomic_path, atomic_write_text
    from tracker.app.runstore import dumps_json

    out_dir = Path(out_dir)
    rows = sorted(rows, key=_row_order)
    summary = summarise(rows, expected)
    config = {k: v for k, v in config.items() if not k.startswith("_")}    # "_": objects, not settings
    partial = bool(partial or failed)
    record = {"config": config, "partial": partial, "runs_done": len(rows)}
    if failed:
        record["failed_runs"] = list(failed)
    if expected is not None:
        record["runs_expected"] = int(sum(expected.values()))
    atomic_write_text(out_dir / "results.json", dumps_json({**record, "runs": rows, "summary": summary}) + "\n")
    md = markdown_table(summary) if rows else "(no finished runs)"
    if partial:
        why = f"{len(failed)} runs failed" if failed else "the comparison was interrupted"
        md = (f"**Partial results: {why}, {len(rows)} of {record.get('runs_expected', '?')} rows; "
              "the same command resumes it.**\n\n" + md)
    atomic_write_text(out_dir / "results.md", md + "\n")
    if rows:
        try:
            with atomic_path(out_dir / "mpjpe_vs_particles.png") as tmp:
                from tracker.viz.plots import plot_summary

                plot_summary(summary, tmp)
        except Exception:
            if not partial:
                raise
            # an interrupt that landed inside the plotting library (e.g. while it was
            # being imported) leaves it unusable in this process: the tables are written,
            # the plot comes with the resumed run
    return summary
