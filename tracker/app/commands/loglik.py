"""``kinetrack loglik --train S.. --test S..``: the held-out log-likelihood of every prior
(the paper's Table 2, :func:`tracker.loglik.loglik_table`)."""
from __future__ import annotations

import argparse

from tracker.app.console import check_writable, info
from tracker.app.fitting import load_recordings, prepared
from tracker.app.options import REQUIRED, FitOptions, OutputOptions, PriorOptions, SubjectOptions

__all__ = ["add_parser", "run"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``loglik`` on an ``argparse`` sub-parser set."""
    p = subparsers.add_parser("loglik", help="held-out log-likelihood of every prior (paper Table 2)")
    FitOptions.add_to(p)
    SubjectOptions.add_to(p, "train", "test", train=REQUIRED, test=REQUIRED)
    PriorOptions.add_to(p, "priors")
    OutputOptions.add_to(p, "json")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Print the table (and write ``--json``); 0.

    Raises
    ------
    ValueError
        A subject in both ``--train`` and ``--test``.
    """
    from tracker.loglik import format_table, loglik_table

    fit, subjects = FitOptions.from_args(args), SubjectOptions.from_args(args)
    kinds = PriorOptions.from_args(args).priors
    json_out = check_writable(OutputOptions.from_args(args).json, "--json")
    overlap = set(subjects.train) & set(subjects.test)
    if overlap:
        raise ValueError(f"subjects {sorted(overlap)} are in both --train and --test")
    seqs = load_recordings(fit.data, list(subjects.train) + list(subjects.test), fit.fps)
    train = prepared([s for s in seqs if s.subject in set(subjects.train)], fit.fps)
    test = prepared([s for s in seqs if s.subject in set(subjects.test)], fit.fps)
    rows, _, stats = loglik_table(train, test, kinds=kinds, verbose=1, log=info,
                                    **fit.gfmm_options(tracking=False))
    print(format_table(rows))
    if stats["dropped_train"] or stats["dropped_test"]:
        print(f"\nimplausible steps dropped: {stats['dropped_train']} train, {stats['dropped_test']} test")
    if json_out:
        from observations.atomic import atomic_write_text
        from tracker.app.runstore import dumps_json

        atomic_write_text(json_out, dumps_json({"rows": [r.as_dict() for r in rows], **stats,
                                                "train": subjects.train, "test": subjects.test,
                                                "fps": fit.fps}) + "\n")
        print(f"wrote {json_out}")
    return 0
