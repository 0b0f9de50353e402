"""Where a grid's runs are computed (tracker.app.schedulers): worker processes or Dask give the
numbers of one process; a worker that dies loses only its run, which is retried once and
reported when lost again; an unreachable scheduler fails at once."""
from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import pytest

from tracker.app.cli import main
from tracker.app.schedulers import check_scheduler, open_scheduler, run_tasks

distributed = pytest.importorskip("distributed")

BASE = ["compare", "--train", "synth_00", "--test", "synth_02", "--priors", "diffusion,local",
        "--particles", "15", "--seeds", "2", "--frames", "12", "--scenarios", "multiview,twoview",
        "--max-test", "2", "--jobs", "2"]


def _numbers(path: Path):
    record = json.loads(path.read_text())
    return [{k: v for k, v in r.items() if k != "fps"} for r in record["runs"]], record["summary"]


def test_dask_local_cluster_gives_the_numbers_of_worker_processes(tmp_path):
    """Issue 18: a two-worker LocalCluster comparison writes the results of --jobs 2."""
    assert main(BASE + ["--out", str(tmp_path / "jobs")]) == 0
    assert main(BASE + ["--scheduler", "dask", "--out", str(tmp_path / "dask")]) == 0
    runs, summary = _numbers(tmp_path / "dask" / "results.json")
    ref_runs, ref_summary = _numbers(tmp_path / "jobs" / "results.json")
    assert runs == ref_runs and len(runs) == 2 * 2 * 2 * 2
    for sc in summary:
        for prior in summary[sc]:
            for n, cell in summary[sc][prior].items():
                assert cell["mean"] == ref_summary[sc][prior][n]["mean"]


def test_an_unreachable_scheduler_fails_at_once_naming_it(tmp_path, capsys):
    t0 = time.perf_counter()
    assert main(BASE + ["--scheduler", "tcp://127.0.0.1:9", "--out", str(tmp_path / "c")]) == 2
    assert time.perf_counter() - t0 < 20
    err = capsys.readouterr().err
    assert "--scheduler tcp://127.0.0.1:9: cannot reach the scheduler" in err and "fitting" not in err


@pytest.mark.parametrize("text", ["foo", "tcp://nohostport", "http://a:1"])
def test_a_scheduler_that_is_not_one_is_refused(text):
    with pytest.raises(ValueError, match="--scheduler"):
        check_scheduler(text)


def dies(item):
    """``item = (value, marker folder, how often to die)``: the worker process exits hard
    the first ``n`` times it starts this item (counted by files in the folder)."""
    value, folder, n = item
    if value == 3:
        folder = Path(folder)
        seen = len(list(folder.glob("died-*")))
        if seen < n:
            (folder / f"died-{seen}").touch()
            os._exit(17)
    time.sleep(0.05)
    return value * 10


@pytest.fixture
def by_value():
    """Dask workers are fresh interpreters: send this module's functions by value."""
    import cloudpickle

    module = sys.modules[__name__]
    cloudpickle.register_pickle_by_value(module)
    yield
    cloudpickle.unregister_pickle_by_value(module)


@pytest.mark.parametrize("where", ["processes", "dask"])
@pytest.mark.parametrize("deaths, lost", [(1, False), (5, True)])
def test_a_dying_worker_loses_only_its_run(tmp_path, where, deaths, lost, by_value):
    """Issue 18: a run whose worker dies is retried once; lost again, it is reported and
    every other run still finishes."""
    items = [(v, str(tmp_path), deaths) for v in range(8)]
    done, failed = {}, []
    with open_scheduler("dask" if where == "dask" else None, 2) as client:
        run_tasks(dies, items, range(8), jobs=2, client=client, done=done.__setitem__,
                  failed=lambda i, why: failed.append((i, why)))
    others = {i: 10 * i for i in range(8) if i != 3}
    if lost:
        assert done == others and [i for i, _ in failed] == [3] and "died" in failed[0][1]
    else:
        assert done == {**others, 3: 30} and failed == []
    assert len(list(tmp_path.glob("died-*"))) == (2 if lost else 1)     # tried twice at most


def test_serial_runs_keep_raising_what_a_run_raises():
    def bad(item):
        raise ValueError("bad input")

    with pytest.raises(ValueError, match="bad input"):
        run_tasks(bad, [1], [0], done=lambda i, r: None)
