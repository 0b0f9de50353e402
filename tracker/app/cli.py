"""The ``kinetrack`` command line.

    kinetrack data info PATH...              summary of recordings
    kinetrack data convert IN OUT            to .npz or .bvh
    kinetrack fit --prior gfmm --out M.npz   fit and save one prior
    kinetrack loglik --train S.. --test S..  the paper's log-likelihood table
    kinetrack track SEQUENCE --prior ...     track one recording against 2D keypoints
    kinetrack simulate SEQUENCE --out DIR    a simulated rig's detections, as a user's files
    kinetrack compare --train .. --test ..   every prior x particle count x scenario
    kinetrack triangulate --keypoints ..     the classical baseline
    kinetrack demo                           the whole pipeline on built-in motions

Commands that learn from recordings read ``--data DIR`` (an ASF/AMC corpus with
``index.csv``, or any folder of supported files); without it they use the built-in
procedural motions of :mod:`tracker.data.synthetic`.  ``track``, ``compare`` and ``demo``
track with a preset (``--preset``, default ``recommended``; :mod:`tracker.presets`), the
single options given overriding it, and print the settings in force first.

Each command is a module of :mod:`tracker.app.commands` (``triangulate`` is
:mod:`tracker.app.triangulate`); their options are the groups of
:mod:`tracker.app.options`, declared once.  Exit status: 0, 1 for runs that failed (a
lost track, runs lost with their workers, a write that failed late), 2 for bad
arguments or inputs (one line on stderr), 130 when interrupted.
"""
from __future__ import annotations

import argparse
import sys
from typing import Sequence

from tracker.app import triangulate
from tracker.app.commands import compare, data, demo, fit, loglik, simulate, track
from tracker.app.commands.compare import RunsFailed
from tracker.app.console import error

__all__ = ["main", "build_parser"]

#: The commands, in the order of ``kinetrack --help``.
COMMANDS = (data, fit, loglik, track, simulate, compare, triangulate, demo)


def build_parser() -> argparse.ArgumentParser:
    """The ``kinetrack`` parser: one sub-parser per command of :data:`COMMANDS`, each
    with its ``func``."""
    p = argparse.ArgumentParser(prog="kinetrack", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True, help="the command (kinetrack COMMAND --help)")
    for command in COMMANDS:
        command.add_parser(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``kinetrack`` with ``argv`` (default: the process's arguments).

    Returns
    -------
    int
        The exit status: 0; 1 for failed runs (:class:`tracker.app.commands.compare.RunsFailed`,
        a lost track, an ``OSError`` of a late write); 2 for bad arguments and inputs
        (``ValueError``, ``FileNotFoundError``, ``ImportError``, or argparse's refusal);
        130 on Ctrl-C.  Errors are one line on stderr, ``kinetrack: error: ...``.
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:               # --help, or a bad option (argparse printed why)
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError, ImportError) as exc:
        error(str(exc))
        return 2
    except RunsFailed as exc:
        error(str(exc))
        return 1
    except OSError as exc:        # a write that failed after the checks (a disk filled meanwhile)
        error(str(exc))           # the writers name their file (observations.atomic)
        return 1
    except KeyboardInterrupt:
        error("interrupted")
        return 130


if __name__ == "__main__":
    sys.exit(main())
