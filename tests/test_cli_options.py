"""The command line's options: every one has help text, the groups declare each once,
and ``--preset`` on compare and demo resolves as on track (tracker.app.options)."""
from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from tracker import presets
from tracker.app import options
from tracker.app.cli import build_parser, main

CLI = Path(__file__).resolve().parents[1] / "tracker" / "app" / "cli.py"


def _subparsers(parser: argparse.ArgumentParser, path: str = "kinetrack"):
    """``(command path, parser)`` of ``parser`` and every sub-parser below it."""
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _subparsers(sub, f"{path} {name}")


def _actions(parser: argparse.ArgumentParser):
    """Every action of ``parser`` but ``-h``, and each command listed by a sub-parser set."""
    for action in parser._actions:
        if isinstance(action, argparse._HelpAction):
            continue
        yield action
        if isinstance(action, argparse._SubParsersAction):
            yield from action._choices_actions


def test_every_option_of_every_command_has_help():
    missing = [(path, action.option_strings or [action.dest])
               for path, parser in _subparsers(build_parser())
               for action in _actions(parser)
               if not (action.help and action.help.strip())]
    assert missing == []


def test_the_walk_reaches_every_command():
    paths = {path for path, _ in _subparsers(build_parser())}
    assert {"kinetrack data info", "kinetrack data convert", "kinetrack fit", "kinetrack loglik",
            "kinetrack track", "kinetrack simulate", "kinetrack compare", "kinetrack triangulate",
            "kinetrack demo"} <= paths


def test_a_group_declares_each_option_once_and_builds_from_the_namespace():
    for group in options.GROUPS:
        flags = [f for opt in group.options().values() for f in opt.flags]
        if group is not options.OutputOptions:             # --out: a folder, or fit's model file
            assert len(flags) == len(set(flags)), group
    dests = [name for group in options.GROUPS for name in group.options()]
    assert len(dests) == len(set(dests))                   # a namespace attribute is one group's
    args = build_parser().parse_args(["compare", "--train", "a", "--test", "b", "--out", "o", "--moves", "3",
                                      "--particles", "10,20", "--jobs", "2"])
    assert options.FilterOptions.from_args(args).moves == 3
    assert options.GridOptions.from_args(args).particles == [10, 20]
    assert options.SchedulerOptions.from_args(args).jobs == 2
    assert options.FilterOptions.from_args(args).n_particles is None      # not a compare option
    with pytest.raises(ValueError, match="no option nope"):
        options.FitOptions.add_to(argparse.ArgumentParser(), "nope")


def test_demo_declares_no_option_of_its_own_but_the_test_subject():
    demo = dict(_subparsers(build_parser()))["kinetrack demo"]
    declared = {f for g in options.GROUPS for opt in g.options().values() for f in opt.flags}
    own = {f for a in demo._actions for f in a.option_strings} - declared - {"-h", "--help"}
    assert own == {"--test-subject"}


def test_cli_is_the_parser_and_main_only():
    assert len(CLI.read_text().splitlines()) <= 300


def test_momentum_reset_is_checked_by_its_group():
    args = build_parser().parse_args(["track", "--momentum-reset", "fit"])
    assert options.PriorOptions.from_args(args).momentum_reset == "fit"
    args.momentum_reset = "2"
    with pytest.raises(ValueError, match="--momentum-reset must be 'fit' or a number in"):
        options.PriorOptions.from_args(args)


def _resolved(*argv):
    from tracker.app.commands.compare import grid_preset

    args = build_parser().parse_args(["compare", "--train", "a", "--test", "b", "--out", "o", *argv])
    width = options.PriorOptions.from_args(args)
    return grid_preset(options.FilterOptions.from_args(args), width, width.priors)


def test_compare_takes_the_presets_filter_and_single_flags_override_it():
    rec = presets.get("recommended")
    p = _resolved()
    assert (p.name, p.proposal, p.moves, p.inflation) == ("recommended", rec.proposal, rec.moves, rec.inflation)
    p = _resolved("--preset", "paper", "--moves", "2")
    paper = presets.get("paper")
    assert (p.name, p.proposal, p.moves, p.anneal, p.inflation) == ("paper", paper.proposal, 2, paper.anneal, None)
    with pytest.raises(ValueError, match="--preset: unknown preset 'fastest'"):
        _resolved("--preset", "fastest")


def test_a_presets_tail_goes_to_the_grids_tailed_priors_only(monkeypatch):
    tailed = presets.get("recommended").replace(name="tailed", prior="limbs", tail=0.1)
    monkeypatch.setitem(presets.PRESETS, "tailed", tailed)
    assert _resolved("--preset", "tailed", "--priors", "local,limbs").tail == 0.1
    assert _resolved("--preset", "tailed", "--priors", "local,diffusion").tail is None


@pytest.mark.parametrize("command", [
    ["compare", "--train", "synth_00", "--test", "synth_02", "--out", "{tmp}/c"],
    ["demo", "--out", "{tmp}/d"],
])
def test_compare_and_demo_print_the_settings_first_and_refuse_bad_presets(tmp_path, capsys, command):
    argv = [a.format(tmp=tmp_path) for a in command]
    assert main(argv + ["--preset", "fastest"]) == 2
    assert "--preset: unknown preset 'fastest'; choose from recommended" in capsys.readouterr().err
    assert main(argv + ["--preset", "paper", "--proposal", "partitioned", "--anneal", "2"]) == 2
    assert "--proposal partitioned does not combine with --anneal" in capsys.readouterr().err
    # a bad setting after the preset is resolved: its settings line comes first
    bad = ["--scenarios", "underwater"] if command[0] == "compare" else ["--test-subject", "nobody"]
    assert main(argv + ["--preset", "realtime", "--moves", "1"] + bad) == 2
    err = capsys.readouterr().err.splitlines()
    real = presets.get("realtime")
    assert err[0].startswith("settings: preset realtime: priors diffusion, local, gfmm "
                             f"(inflation {real.inflation:g}), ")
    assert f"{real.proposal}, 1 sweep of moves" in err[0]
    assert err[-1].startswith("kinetrack: error: ")
