"""Tracking experiments: one recording in one setting, and the comparison grid.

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
The shift moves nothing a pose prior sees.  Real detections (``keypoints`` with their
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
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable, Sequence as Seq

import numpy as np

from observations.camera import CameraRig
from observations.keypoints import DetectorNoise, KeypointLikelihood, coco_sigma_px, simulate
from tracker.body import BodyModel
from tracker.dataset import Prepared
from tracker.filter import InitialState, ParticleFilter, TrackResult
from tracker.metrics import mpjpe
from tracker.root import ConstantVelocityRoot

__all__ = ["Scenario", "SCENARIOS", "detector_noise", "simulated_detections", "track_prepared", "run_baselines", "fit_root_model", "run_grid",
           "tune_inflation", "summarise", "write_outputs"]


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


def fit_root_model(prepared: Seq[Prepared]) -> ConstantVelocityRoot:
    """Root noise fitted on training recordings (at their working rate), with the
    tracker's heavy tail (:data:`tracker.root.TRACKING_TAIL`)."""
    from tracker.root import TRACKING_TAIL

    return ConstantVelocityRoot(tail_weight=TRACKING_TAIL).fit((p.rotation, p.translation) for p in prepared)


def track_prepared(
    prep: Prepared,
    prior,
    scenario: Scenario,
    n_particles: int,
    seed: int = 0,
    oracle_root: bool = False,
    root_model: ConstantVelocityRoot | None = None,
    anneal_layers: int = 0,
    max_frames: int | None = None,
    rig: CameraRig | None = None,
    keypoints=None,
    rrd: str | Path | None = None,
    log_particles: int = 100,
    init_noise: float = 0.0,
    progress: Callable[[int, int], None] | None = None,
    proposal: str = "bootstrap",
    moves: int = 0,
    root_weight: float = 0.0,
    smooth: str | None = None,
) -> tuple[TrackResult, dict]:
    """Track one prepared recording against simulated (or given) keypoints.

    Without ``oracle_root`` the recording is the ground truth only: the detections are
    simulated from it (or given), and the skeleton, the first pose and the root are
    found from the detections and tracked (:func:`tracker.pipeline.track_detections`);
    the recording scores the estimate.  With ``oracle_root`` (the prior-only ablation)
    the true bone lengths, first pose and root of every frame are handed to the filter.

    Returns
    -------
    result : TrackResult
    summary : dict
        ``mpjpe_mm``, ``mpjpe_root_aligned_mm``, ``ess_mean``, ``ess_min``, ``fps``,
        ``n_resamples``, ``degenerate_frames``, ``log_evidence``, ``frames``,
        ``oracle_root``, and with ``moves`` the mean ``move_acceptance``.
    """
    t = prep.positions.shape[0] if max_frames is None else min(max_frames, prep.positions.shape[0])
    if t < 2:
        raise ValueError(f"{prep.name}: a sequence to track needs at least 2 frames, got {t}")
    _, pf_seq = np.random.SeedSequence(seed).spawn(2)
    noise = detector_noise(scenario)
    if keypoints is None:
        prep, keypoints, rig, noise = simulated_detections(prep, scenario, seed, t)
        likelihood = KeypointLikelihood.from_noise(rig, noise)
    else:
        if keypoints.n_cameras != len(rig):
            raise ValueError(f"keypoints have {keypoints.n_cameras} cameras, the rig has {len(rig)}")
        if keypoints.n_frames < t:
            raise ValueError(f"keypoints have {keypoints.n_frames} frames, the recording {t}")
        if keypoints.n_frames > t:
            conf = getattr(keypoints, "confidence", None)
            keypoints = type(keypoints)(keypoints.uv[:, :t], keypoints.visible[:, :t],
                                        None if conf is None else conf[:, :t])
        likelihood = KeypointLikelihood(rig, noise.sigma_px, max(scenario.outlier_rate, 0.01))
    truth = prep.positions[:t]
    if oracle_root:
        res = _track_oracle(prep, t, prior, likelihood, keypoints, rig, n_particles, anneal_layers, proposal,
                            moves, pf_seq, rrd, log_particles, init_noise, truth, progress)
    else:
        from tracker.pipeline import track_detections

        out = track_detections(keypoints, rig, prior, likelihood=likelihood, sigma_px=noise.sigma_px,
                               root_model=root_model, n_particles=n_particles, seed=pf_seq, proposal=proposal,
                               moves=moves, anneal_layers=anneal_layers, root_weight=root_weight, rrd=rrd,
                               log_particles=log_particles, fps=prep.fps, truth=truth, progress=progress,
                               smooth=smooth)
        res = out.result
    return res, run_summary(res, truth, oracle_root, moves)


def run_summary(res: TrackResult, truth: np.ndarray | None, oracle_root: bool, moves: int) -> dict:
    """``frames``, ``oracle_root``, ``mpjpe_mm`` and ``mpjpe_root_aligned_mm`` (with a
    truth), ``ess_mean``, ``ess_min``, ``fps``, ``n_resamples``, ``degenerate_frames``,
    ``log_evidence``, and with ``moves`` the mean ``move_acceptance`` of a run."""
    summary = {"frames": int(len(res.estimates)), "oracle_root": bool(oracle_root)}
    if truth is not None:
        summary["mpjpe_mm"] = mpjpe(res.estimates, truth)
        summary["mpjpe_root_aligned_mm"] = mpjpe(res.estimates, truth, root_aligned=True)
    summary.update({
        "ess_mean": float(np.mean(res.ess)),
        "ess_min": float(np.min(res.ess)),
        "fps": res.fps,
        "n_resamples": int(res.n_resamples),
        "degenerate_frames": int(np.sum(res.degenerate)),
        "log_evidence": float(np.sum(res.log_evidence)),
    })
    if moves:
        summary["move_acceptance"] = float(np.nanmean(res.acceptance))
    if res.smoothed is not None and truth is not None:
        summary["smoothed_mpjpe_mm"] = mpjpe(res.smoothed, truth)
        summary["smoothed_mpjpe_root_aligned_mm"] = mpjpe(res.smoothed, truth, root_aligned=True)
    return summary


def _track_oracle(prep, t, prior, likelihood, keypoints, rig, n_particles, anneal_layers, proposal, moves,
                  pf_seq, rrd, log_particles, init_noise, truth, progress) -> TrackResult:
    """The prior-only ablation: true skeleton, first pose and root every frame."""
    pf = ParticleFilter(prior, likelihood, BodyModel(prep.lengths), n_particles,
                        anneal_layers=anneal_layers, proposal=proposal, moves=moves)
    init = InitialState.from_decomposition(prep.rotation, prep.translation, prep.directions, 0)
    from tracker.pipeline import rerun_log

    with rerun_log(rrd, rig, keypoints, log_particles, prep.fps) as logger:
        return pf.run(keypoints, init, np.random.default_rng(pf_seq), log=logger, init_noise=init_noise,
                      root_truth=(prep.rotation[:t], prep.translation[:t]), truth=truth, progress=progress)


# -- the comparison grid ----------------------------------------------------------------
#: Appended to a prior's name in the rows of a comparison run with the true root, so that
#: the prior-only ablation is never read as a tracking result.
ORACLE_LABEL = " (oracle root)"


def _job(args) -> list[dict]:
    """One run of the grid: its row, and with a smoother the smoothed track's row too
    (the prior's name with the smoother's, its MPJPE in ``mpjpe_mm``)."""
    (prep, kind, prior, scenario, n, seed, oracle, root_model, max_frames, anneal, proposal, inflation, moves,
     smooth) = args
    if inflation is not None:       # a shallow copy: the fitted state is shared, not copied
        prior = copy.copy(prior)
        prior.inflation = inflation
    _, s = track_prepared(prep, prior, scenario, n, seed, oracle, root_model, anneal, max_frames,
                          proposal=proposal, moves=moves, smooth=None if oracle else smooth)
    row = {"prior": kind + (ORACLE_LABEL if oracle else ""), "sequence": prep.name, "subject": prep.subject,
           "scenario": scenario.name, "particles": n, "seed": seed,
           "inflation": float(getattr(prior, "inflation", 1.0)), **s}
    if "smoothed_mpjpe_mm" not in s:
        return [row]
    smoothed = dict(row, prior=f"{kind} (smoothed: {smooth})", offline=True, mpjpe_mm=s["smoothed_mpjpe_mm"],
                    mpjpe_root_aligned_mm=s["smoothed_mpjpe_root_aligned_mm"])
    return [row, smoothed]


def run_key(purpose: str, kind: str, prep: Prepared, scenario: str, n_particles: int, seed: int,
            inflation: float | None) -> dict:
    """The settings that tell one run of a grid from another (its
    :class:`tracker.runstore.RunStore` key); the settings every run shares are the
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
) -> list[dict]:
    """Track every test recording with every prior, particle count, scenario and seed
    (seeds ``first_seed`` to ``first_seed + seeds - 1``: more seeds later without
    repeating the first).

    ``inflation`` maps ``(prior name, scenario)`` to the inflation that prior runs with
    in that scenario (e.g. from :func:`tune_inflation`); without an entry a prior keeps
    its own.  ``smooth`` (a smoother of :func:`tracker.pipeline.track_detections`) adds
    each tracked run's smoothed row.  ``on_result(row, done, total)`` is called for every
    row as its run finishes (``done`` and ``total`` count runs; to save progress).

    ``store`` (a :class:`tracker.runstore.RunStore`) makes the grid resumable: a run
    whose key (:func:`run_key`, with ``purpose``) is in the store is not run again (its
    rows are reported through ``on_result`` first), and every run is saved there as it
    finishes.

    The runs are computed here (``jobs <= 1``), in ``jobs`` worker processes, or on the
    Dask ``client`` (:mod:`tracker.schedulers`); a run lost with its worker is retried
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
                                     max_frames, anneal_layers, proposal, f, moves, smooth))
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
    from tracker.schedulers import run_tasks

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
    """The triangulation baseline (:mod:`tracker.baseline`) on the detections every
    prior of :func:`run_grid` sees for the same recordings, scenarios and seeds: rows like
    :func:`run_grid`'s, with ``prior`` the method's name and ``particles`` 0.  Scenarios
    of one camera have nothing to triangulate and give no rows.  ``sigma_acc`` (m/s^2) is
    the Kalman model's acceleration noise (default: the mocap value at the rate)."""
    import time

    from tracker.baseline import BASELINE_METHODS, run_baseline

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
                for m in methods:
                    t0 = time.perf_counter()
                    est = run_baseline(kp, rig, noise.sigma_px, p.fps, m, sigma_acc=sigma_acc).joints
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
        labels += [f"{k} (smoothed: {smooth})" for k in priors]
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


def plot_summary(summary: dict, path: Path) -> Path:
    """``mpjpe_vs_particles.png``: one panel per scenario, one line per prior."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scen = list(summary)
    fig, axes = plt.subplots(1, len(scen), figsize=(4.5 * len(scen), 5.0), squeeze=False)
    kinds = sorted({k for s in scen for k in summary[s]})
    colour = {k: plt.get_cmap("tab20")(i % 20) for i, k in enumerate(kinds)}     # one per series, all panels
    for ax, s in zip(axes[0], scen):
        for kind, cells in sorted(summary[s].items()):
            ns = sorted(n for n in cells if n > 0)
            if 0 in cells:         # a baseline: no particles, a horizontal line across the panel
                ax.axhline(cells[0]["mean"], linestyle="--", linewidth=1.2, label=kind, color=colour[kind])
            if ns:
                ax.errorbar(ns, [cells[n]["mean"] for n in ns], yerr=[cells[n]["std"] for n in ns],
                            marker="o", capsize=3, label=kind, color=colour[kind])
        ax.set_xscale("log")
        ticks = sorted({n for cells in summary[s].values() for n in cells if n > 0})
        ax.set_xticks(ticks, [str(n) for n in ticks])
        ax.minorticks_off()
        ax.set_xlabel("particles")
        ax.set_ylabel("MPJPE (mm)")
        ax.set_title(s)
        ax.grid(alpha=0.3)
    # one legend for all panels, below them: inside a panel it hides the points
    seen: dict = {}
    for ax in axes[0]:
        for h, label in zip(*ax.get_legend_handles_labels()):
            seen.setdefault(label, h)
    ncol = min(len(seen), 4)
    rows = -(-len(seen) // max(ncol, 1))
    fig.tight_layout(rect=(0, 0.07 * rows, 1, 1))
    if seen:
        fig.legend(list(seen.values()), list(seen), loc="lower center", ncol=ncol, frameon=False)
    fig.savefig(path, dpi=110, format="png")
    plt.close(fig)
    return path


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
    from tracker.runstore import dumps_json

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
                plot_summary(summary, tmp)
        except Exception:
            if not partial:
                raise
            # an interrupt that landed inside the plotting library (e.g. while it was
            # being imported) leaves it unusable in this process: the tables are written,
            # the plot comes with the resumed run
    return summary
