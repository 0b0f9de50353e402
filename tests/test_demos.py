"""Every demo runs, as a user runs it, on its smallest setting (the built-in motions)."""
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DEMOS = ROOT / "demos"
SMALL = ["--prior", "local", "--frames", "20", "--particles", "20", "--moves", "1", "--seconds", "2"]


def _run(tmp_path, script, *argv, timeout=120):
    env = dict(os.environ, NUMBA_NUM_THREADS="1", KINETRACK_CACHE=str(tmp_path / "cache"), MPLBACKEND="Agg")
    out = subprocess.run([sys.executable, str(DEMOS / script), *argv], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=timeout)
    assert out.returncode == 0, out.stdout + out.stderr
    return out.stdout


def test_compare_priors(tmp_path):
    out = _run(tmp_path, "compare_priors.py", "--priors", "local,diffusion", "--frames", "20", "--particles", "20",
               "--moves", "1", "--seconds", "2", "--out", "cmp")
    for line in ("| local | 20 |", "| diffusion | 20 |", "| ransac+kalman | - |"):
        assert line in out
    for name in ("results.md", "results.json", "mpjpe_vs_particles.png"):
        assert (tmp_path / "cmp" / name).stat().st_size > 0


def test_particle_cloud(tmp_path):
    out = _run(tmp_path, "particle_cloud.py", *SMALL, "--log-particles", "10", "--out", "cloud")
    assert "MPJPE" in out and "rerun" in out
    assert (tmp_path / "cloud" / "cloud.rrd").stat().st_size > 0


def test_real_detections(tmp_path):
    out = _run(tmp_path, "real_detections.py", *SMALL, "--out", "real")
    assert "never seen by the tracker" in out
    for name in ("track.npz", "track.csv", "track.bvh", "rig.toml", "truth.npz"):
        assert (tmp_path / "real" / name).stat().st_size > 0
    assert len(list((tmp_path / "real" / "detections").glob("*.json"))) == 4


def test_live(tmp_path):
    out = _run(tmp_path, "live.py", *SMALL, "--every", "5")
    assert "starting" in out and "frames estimated as they came, 20 in the track" in out


def test_a_demo_on_real_recordings(tmp_path):
    from tracker.data.io import default_data_root

    data = default_data_root()
    if data is None or not (data / "cmu_131").is_dir():
        pytest.skip("no motion capture at ../shared/data/mocap (or $KINETRACK_DATA)")
    out = _run(tmp_path, "live.py", "--data", str(data), "--prior", "local", "--frames", "20", "--particles", "20",
               "--moves", "1", timeout=300)
    assert "131_" in out and "MPJPE of the stream" in out
