"""A comparison loses nothing: interrupted, it says so, marks what is partial and resumes
with the same command; extended, it runs only the new cells; another comparison's
folder is refused, not overwritten (tracker.app.runstore, tracker.app.tracking.run_grid)."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from tracker.app import tracking
from tracker.app.cli import main
from tracker.app.runstore import RunStore, dumps_json, json_safe

REAL_JOB = tracking._job
BASE = ["compare", "--train", "synth_00", "--test", "synth_02", "--priors", "diffusion,local",
        "--particles", "15", "--seeds", "2", "--frames", "12", "--scenarios", "multiview", "--max-test", "1"]


def _numbers(path):
    """The runs of a results.json without their timing (frames/s differ between runs)."""
    record = json.loads(path.read_text())
    return [{k: v for k, v in r.items() if k != "fps"} for r in record["runs"]], record


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    out = tmp_path_factory.mktemp("whole")
    assert main(BASE + ["--out", str(out)]) == 0
    return _numbers(out / "results.json")[0]


def _count_jobs(monkeypatch, stop_after=None):
    """Count the runs made; with ``stop_after``, Ctrl-C arrives as run ``stop_after + 1`` starts."""
    calls = []
    real = REAL_JOB

    def job(work):
        if stop_after is not None and len(calls) >= stop_after:
            raise KeyboardInterrupt
        calls.append(work)
        return real(work)

    monkeypatch.setattr(tracking, "_job", job)
    return calls


def test_interrupted_comparison_is_marked_partial_and_resumes_to_the_same_numbers(
        tmp_path, monkeypatch, capsys, uninterrupted):
    """Issue 19, item 12: exit 130, "interrupted", partial results with the incomplete cells
    marked, and the same command finishes with the numbers of an uninterrupted run."""
    out = tmp_path / "cmp"
    _count_jobs(monkeypatch, stop_after=3)
    assert main(BASE + ["--out", str(out)]) == 130
    err = capsys.readouterr().err
    assert "interrupted" in err and "resumes" in err
    runs, record = _numbers(out / "results.json")
    assert record["partial"] is True and record["runs_done"] == 3 and record["runs_expected"] == 4
    cells = record["summary"]["multiview"]
    assert cells["diffusion"]["15"]["complete"] is True
    assert cells["local"]["15"]["complete"] is False and cells["local"]["15"]["runs"] == 1
    assert "partial: 1/2 runs" in (out / "results.md").read_text()
    assert (out / "results.md").read_text().startswith("**Partial results")

    calls = _count_jobs(monkeypatch)
    assert main(BASE + ["--out", str(out)]) == 0
    assert len(calls) == 1                              # only the run that did not finish
    runs, record = _numbers(out / "results.json")
    assert record["partial"] is False and runs == uninterrupted
    assert all(c["complete"] for c in record["summary"]["multiview"]["local"].values())


def test_more_seeds_run_only_the_new_cells(tmp_path, monkeypatch, uninterrupted):
    """Issue 19, item 13: the README's "more seeds" recipe into the same --out keeps the
    finished runs and adds the new ones."""
    out = tmp_path / "cmp"
    assert main(BASE + ["--out", str(out)]) == 0
    calls = _count_jobs(monkeypatch)
    assert main(BASE[:-8] + ["--seeds", "3", "--frames", "12", "--scenarios", "multiview", "--max-test", "1",
                             "--out", str(out)]) == 0
    assert sorted({w[5] for w in calls}) == [2] and len(calls) == 2           # seed 2 of both priors
    runs, record = _numbers(out / "results.json")
    assert len(runs) == 6 and [r for r in runs if r["seed"] < 2] == uninterrupted


def test_other_settings_in_the_same_folder_are_refused(tmp_path, capsys):
    """Issue 19, item 13: another comparison's results are never overwritten or mixed."""
    out = tmp_path / "cmp"
    assert main(BASE + ["--out", str(out)]) == 0
    before = (out / "results.json").read_bytes()
    assert main([a if a != "12" else "14" for a in BASE] + ["--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "other settings" in err and "frames: 12 there, 14 here" in err
    assert (out / "results.json").read_bytes() == before


def test_results_not_made_by_a_store_are_refused(tmp_path, capsys):
    (tmp_path / "results.json").write_text("{}")
    assert main(BASE + ["--out", str(tmp_path)]) == 2
    assert "no resumable comparison made" in capsys.readouterr().err
    assert (tmp_path / "results.json").read_text() == "{}"


def test_out_naming_a_file_is_refused(tmp_path, capsys):
    """Issue 19, item 14: a clear error, not a FileExistsError traceback."""
    f = tmp_path / "taken"
    f.write_text("mine")
    assert main(BASE + ["--out", str(f)]) == 2
    assert "exists and is not a folder" in capsys.readouterr().err
    assert f.read_text() == "mine"


def test_store_round_trip_and_unreadable_runs(tmp_path):
    store = RunStore.open(tmp_path, {"frames": 12})
    key = {"prior": "local", "seed": 0}
    assert store.get(key) is None
    store.put(key, [{"mpjpe_mm": 1.5, "log_evidence": float("-inf")}])
    again = RunStore.open(tmp_path, {"frames": 12})
    assert again.get(key) == [{"mpjpe_mm": 1.5, "log_evidence": None}] and len(again) == 1
    assert again.get({"prior": "local", "seed": 1}) is None
    path = next(p for p in (tmp_path / "runs").glob("*.json") if p.name != "context.json")
    path.write_text('{"key": ')                      # a torn file counts as not run
    assert again.get(key) is None
    leftover = tmp_path / "runs" / f".{path.name}.x1y2.tmp"      # a write killed before its rename
    leftover.write_text("{")
    RunStore.open(tmp_path, {"frames": 12})
    assert not leftover.exists() and path.exists()
    with pytest.raises(ValueError, match="other settings"):
        RunStore.open(tmp_path, {"frames": 13})


def test_json_has_no_nan_or_infinity():
    """Issue 19, item 2: strict JSON; a non-finite figure is null."""
    import numpy as np

    text = dumps_json({"a": float("inf"), "b": [np.float32("nan"), 2.0], "c": np.array([1.0, np.inf])})
    assert json.loads(text) == {"a": None, "b": [None, 2.0], "c": [1.0, None]}
    assert json_safe({"k": (1, 2)}) == {"k": [1, 2]}


def _default_sigint():
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_ctrl_c_with_two_jobs_exits_130_without_worker_tracebacks(tmp_path):
    """Issue 19, item 12 with ``--jobs 2``: Ctrl-C reaches the whole process group (as a
    terminal sends it); the workers are stopped quietly and the run exits 130."""
    out = tmp_path / "cmp"
    cmd = [sys.executable, "-m", "tracker.app.cli"] + BASE[:-2] + ["--max-test", "3", "--frames", "60",
                                                               "--seeds", "3", "--jobs", "2", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, preexec_fn=_default_sigint)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if (out / "runs").is_dir() and len(list((out / "runs").glob("*.json"))) >= 2:   # context + one run
            break
        time.sleep(0.1)
    assert proc.poll() is None, "the comparison ended before it could be interrupted"
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    record = json.loads((out / "results.json").read_text())
    assert record["partial"] is True and 0 < record["runs_done"] < record["runs_expected"]
