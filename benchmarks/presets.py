"""Speed and accuracy of every tracking preset on one held-out recording, on one core.

    python benchmarks/presets.py [--frames 150] [--seeds 1] [--test 131_01] [--variant recommended:moves=3]

Fits each preset's prior (:func:`tracker.presets.fit_prior`, untailed; its tail and
inflation set afterwards, as the command line does) and the root model on the training
subjects (by default those of ``docs/results/tracking.md``: cmu_05, cmu_07, cmu_55,
cmu_64, cmu_87, hdm05_bd, hdm05_dg), then tracks the first ``--frames`` frames of the
held-out ``--test`` recording from detections simulated in the ``multiview`` scenario
(four cameras; :func:`tracker.pipeline.track_prepared`, the path of ``kinetrack track
REC``).  Prints one row per preset (and per ``--variant BASE:field=value,...``): MPJPE,
frames per second of wall time and of this process's CPU time
(``time.process_time``; the fairer figure on a shared machine), CPU milliseconds per
frame, and the filter's own rate (its frames after the first).

Runs on one core: ``NUMBA_NUM_THREADS``, ``OMP_NUM_THREADS`` and ``OPENBLAS_NUM_THREADS``
are set to 1 unless already set.  Fitted priors are kept in
``$KINETRACK_CACHE/benchmark-priors`` (the parse cache's folder) between runs.
"""
from __future__ import annotations

import argparse
import os

for _var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import copy  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from _common import corpus_root  # noqa: E402

TRAIN = ("cmu_05", "cmu_07", "cmu_55", "cmu_64", "cmu_87", "hdm05_bd", "hdm05_dg")


def _variant(text: str):
    """``BASE:field=value,...`` -> the preset ``BASE`` with those fields replaced."""
    from tracker import presets

    base, _, spec = text.partition(":")
    fields = set(presets.get(base).settings())
    changes = {}
    for item in filter(None, spec.split(",")):
        key, _, value = item.partition("=")
        if value in ("None", "none", ""):
            changes[key] = None
        elif key in ("n_particles", "moves", "anneal"):
            changes[key] = int(value)
        elif key in ("tail", "inflation"):
            changes[key] = float(value)
        else:
            changes[key] = value
    unknown = set(changes) - set(fields)
    if unknown:
        raise SystemExit(f"--variant {text}: unknown field(s) {sorted(unknown)}")
    preset = presets.get(base).replace(**changes)
    return preset.replace(name=f"{base} ({spec})") if spec else preset


def _fitted(kind: str, train, fps: float, subjects) -> object:
    """The untailed prior ``kind`` fitted on ``train``, from the benchmark's cache (keyed
    by the settings, the training frames and the source a fit depends on:
    :func:`tracker.api.fitting_source`, so that a changed fit is refitted)."""
    from priors.persist import load_prior
    from tracker import presets
    from tracker.api import fitting_source
    from tracker.body import BONES
    from tracker.data.io import cache

    folder = cache.cache_dir()
    key = cache.content_key(kind, f"{fps:g}", *sorted(subjects), str(sum(len(p.positions) for p in train)),
                            fitting_source())
    path = None if folder is None else folder / "benchmark-priors" / f"{kind}-{key[:16]}.npz"
    if path is not None and path.is_file():
        return load_prior(path, bones=BONES)
    t0 = time.perf_counter()
    prior = presets.fit_prior(kind, train, fps=fps)
    print(f"  fitted {kind} in {time.perf_counter() - t0:.0f} s", flush=True)
    if path is not None and callable(getattr(prior, "save", None)):
        path.parent.mkdir(parents=True, exist_ok=True)
        prior.save(path)
    return prior


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--seeds", type=int, default=1, help="seeds 0 .. SEEDS-1, averaged (default 1)")
    ap.add_argument("--test", default="131_01", help="the held-out recording (default 131_01 of cmu_131)")
    ap.add_argument("--train", nargs="+", default=list(TRAIN))
    ap.add_argument("--presets", default=None, help="comma list (default: every preset)")
    ap.add_argument("--variant", action="append", default=[],
                    help="also BASE:field=value,... (e.g. recommended:n_particles=80,moves=4); repeatable")
    ap.add_argument("--fps", type=float, default=30.0)
    args = ap.parse_args()

    from tracker import presets
    from tracker.data.dataset import prepare, select_subjects
    from tracker.data.io import load_corpus
    from tracker.data.simulation import SCENARIOS
    from tracker.pipeline import fit_root_model, track_prepared

    seqs = load_corpus(corpus_root())
    train = [prepare(s, args.fps) for s in select_subjects(seqs, args.train)]
    test = next((prepare(s, args.fps) for s in seqs if s.name == args.test), None)
    if test is None:
        raise SystemExit(f"--test {args.test}: no such recording in the corpus")
    if test.subject in set(args.train):
        raise SystemExit(f"--test {args.test} belongs to {test.subject}, a training subject")
    chosen = [presets.get(n) for n in (args.presets.split(",") if args.presets else presets.names())]
    chosen += [_variant(v) for v in args.variant]
    print(f"train {', '.join(args.train)} ({len(train)} recordings); test {test.name} ({test.subject}), "
          f"{args.frames} frames, multiview (4 cameras), seeds 0-{args.seeds - 1}, "
          f"NUMBA_NUM_THREADS={os.environ['NUMBA_NUM_THREADS']}", flush=True)
    root_model = fit_root_model(train)
    fitted: dict[str, object] = {}
    rows = []
    for preset in chosen:
        if preset.prior not in fitted:
            fitted[preset.prior] = _fitted(preset.prior, train, args.fps, args.train)
        prior = copy.deepcopy(fitted[preset.prior])
        presets.set_width(prior, preset.tail, preset.inflation)
        err, wall, cpu, inner, frames = [], 0.0, 0.0, [], 0
        for seed in range(args.seeds):
            t0, c0 = time.perf_counter(), time.process_time()
            res, s = track_prepared(test, prior, SCENARIOS["multiview"], preset.n_particles, seed=seed,
                                    root_model=root_model, max_frames=args.frames, proposal=preset.proposal,
                                    moves=preset.moves, anneal_layers=preset.anneal, smooth=preset.smooth)
            wall += time.perf_counter() - t0
            cpu += time.process_time() - c0
            err.append(s.get("smoothed_mpjpe_mm", s["mpjpe_mm"]))
            inner.append(s["fps"])
            frames += s["frames"]
        rows.append((preset, float(np.mean(err)), frames / wall, frames / cpu, 1e3 * cpu / frames,
                     float(np.mean(inner))))
        print(f"  {preset.name}: {rows[-1][1]:.1f} mm, {rows[-1][2]:.1f} frames/s wall, "
              f"{rows[-1][3]:.1f} frames/s CPU", flush=True)
    print()
    print("| preset | prior | particles | proposal | moves | MPJPE (mm) | frames/s (wall) | frames/s (CPU) "
          "| CPU ms/frame | filter frames/s |")
    print("|---|---|---:|---|---:|---:|---:|---:|---:|---:|")
    for p, e, fw, fc, ms, fi in rows:
        prior = p.prior + (f" (tail {p.tail:g}, inflation {p.inflation:g})" if p.tail is not None else
                           (f" (inflation {p.inflation:g})" if p.inflation is not None else ""))
        print(f"| {p.name} | {prior} | {p.n_particles} | {p.proposal} | {p.moves} | {e:.1f} | {fw:.1f} | {fc:.1f} "
              f"| {ms:.0f} | {fi:.1f} |")


if __name__ == "__main__":
    main()
