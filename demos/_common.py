"""What the demos share: recordings to learn from and to track, and their options.

Without ``--data`` the recordings are the built-in procedural motions
(:mod:`tracker.data.synthetic`, subjects ``synth_00`` ... ``synth_05``); with ``--data DIR``
the corpus there (e.g. ``/work/shared/data/mocap``).  One subject is held out: nothing
fitted sees it, and its recordings are the ones tracked.  The priors are fitted on
``--train`` (default: every other subject; in the shared corpus the seven subjects of
``docs/results/tracking.md``, :data:`TRAIN`).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


#: The training subjects of docs/results/tracking.md, used when the corpus has them all.
TRAIN = ("cmu_05", "cmu_07", "cmu_55", "cmu_64", "cmu_87", "hdm05_bd", "hdm05_dg")


def add_data_options(ap: argparse.ArgumentParser) -> None:
    """``--data``, ``--train``, ``--test-subject``, ``--seconds``, ``--fps`` and ``--seed``."""
    ap.add_argument("--data", default=None,
                    help="a motion-capture corpus folder (default: the built-in procedural motions)")
    ap.add_argument("--train", nargs="+", default=None,
                    help="subjects to fit on (default: the seven of docs/results/tracking.md when the corpus has "
                         "them, else every subject but the held-out one)")
    ap.add_argument("--test-subject", default=None,
                    help="the held-out subject (default: cmu_131 with --data, else the last subject)")
    ap.add_argument("--seconds", type=float, default=8.0,
                    help="length of each built-in procedural recording (default 8 s)")
    ap.add_argument("--fps", type=float, default=30.0, help="working frame rate (default 30)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the detections and the filter (default 0)")


def add_preset_options(ap: argparse.ArgumentParser, default: str) -> None:
    """``--preset`` (default ``default``) and the single settings given over it:
    ``--prior``, ``--particles``, ``--moves``, ``--smooth``."""
    ap.add_argument("--preset", default=default, help=f"tracking preset (default {default})")
    ap.add_argument("--prior", default=None, help="a prior name in place of the preset's")
    ap.add_argument("--particles", type=int, default=None, help="particles (default: the preset's)")
    ap.add_argument("--moves", type=int, default=None, help="sweeps of moves per frame (default: the preset's)")
    ap.add_argument("--smooth", default=None, help="a smoother in place of the preset's: window (each frame refined "
                                                  "as it comes), window:LAG (LAG frames late), rts, ...")


def preset_of(args):
    """The :class:`tracker.presets.Preset` of :func:`add_preset_options`' options."""
    from tracker import presets

    return presets.resolve(args.preset, prior=args.prior, particles=args.particles, moves=args.moves,
                           smooth=getattr(args, "smooth", None))


def recordings(args) -> tuple[list, list]:
    """``(train, test)``: recordings prepared at ``args.fps``, the test subject's apart."""
    from tracker.data.dataset import prepare

    if args.data is None:
        from tracker.data.synthetic import make_corpus

        seqs = make_corpus(seconds=args.seconds, fps=args.fps)
    else:
        from tracker.data.io import load_corpus

        seqs = load_corpus(args.data)
    subjects = sorted({s.subject for s in seqs})
    held = args.test_subject or ("cmu_131" if "cmu_131" in subjects else subjects[-1])
    if held not in subjects:
        raise SystemExit(f"--test-subject {held}: not among {subjects}")
    fit_on = args.train or (TRAIN if set(TRAIN) <= set(subjects) else [x for x in subjects if x != held])
    if held in fit_on:
        raise SystemExit(f"--train: {held} is the held-out subject")
    train = [prepare(s, args.fps) for s in seqs if s.subject in set(fit_on)]
    test = [prepare(s, args.fps) for s in seqs if s.subject == held]
    if not train:
        raise SystemExit("no training recordings left: every recording belongs to the test subject")
    return train, test


def first_walk(test: list):
    """The recording to show: a walk when there is one, else the first."""
    return next((p for p in test if p.action == "walk"), test[0])
