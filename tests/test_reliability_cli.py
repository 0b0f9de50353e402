"""Bad settings, bad model files and failing disks: each a one-line error before any work,
or a documented handling, never a traceback or a silently wrong result (issue 19)."""
from __future__ import annotations

import errno
import json
import os

import numpy as np
import pytest

from tracker.app.cli import main
from tracker.data.io import save_npz
from tracker.data.synthetic import generate, make_subject


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    """A short procedural walk to track."""
    path = tmp_path_factory.mktemp("seq") / "walk.npz"
    save_npz(generate(make_subject(11), "walk", 2.0, 30.0, np.random.default_rng(0)), path)
    return path


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    """A small fitted GFMM file (30 fps)."""
    path = tmp_path_factory.mktemp("model") / "g.npz"
    assert main(["fit", "--prior", "gfmm", "--subjects", "synth_00", "--max-components", "3",
                 "--subsample", "0.2", "--out", str(path)]) == 0
    return path


def _rewrite(src, dst, **changes):
    """A copy of the model file ``src`` with some arrays (or ``metadata``, a dict) replaced."""
    with np.load(src, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    for key, value in changes.items():
        if key == "metadata":
            meta = json.loads(str(arrays["metadata"]))
            meta.update(value)
            value = np.array(json.dumps(meta))
        arrays[key] = value
    np.savez(dst, **arrays)
    return dst


def _track(model_path, sequence, *extra):
    return main(["track", str(sequence), "--prior", str(model_path), "--particles", "20", "--frames", "5",
                 *extra])


@pytest.mark.parametrize("weights, what", [
    (lambda w: np.where(np.arange(w.size) == 0, np.nan, w), "NaN or infinite"),
    (lambda w: np.zeros_like(w), "do not sum to 1"),
    (lambda w: w * 2.0, "do not sum to 1"),
    (lambda w: -w, "negative"),
])
def test_a_model_with_impossible_weights_is_refused(model, tmp_path, sequence, capsys, weights, what):
    """Item 3: a NaN weight, all weights zero (or any set that is not a distribution)."""
    with np.load(model) as z:
        bad = _rewrite(model, tmp_path / "bad.npz", weights=weights(z["weights"]))
    assert _track(bad, sequence) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and what in err and "Traceback" not in err


def test_a_model_with_a_nan_covariance_is_refused(model, tmp_path, sequence, capsys):
    with np.load(model) as z:
        cov = z["covariances"].copy()
    cov.flat[0] = np.inf
    bad = _rewrite(model, tmp_path / "bad.npz", covariances=cov)
    assert _track(bad, sequence) == 2
    assert "array 'covariances' holds NaN or infinite values" in capsys.readouterr().err


def test_a_model_fitted_at_another_frame_rate_is_refused(model, tmp_path, sequence, capsys):
    """Item 4: a model fitted at 60 fps, tracked at 30."""
    at60 = _rewrite(model, tmp_path / "g60.npz", metadata={"fps": 60.0})
    assert _track(at60, sequence) == 2
    err = capsys.readouterr().err
    assert "fitted at 60 frames/s" in err and "runs at 30" in err and "--fps" in err
    assert _track(at60, sequence, "--fps", "60") == 0           # at its own rate it tracks


def test_the_api_refuses_another_frame_rate_too(model):
    from priors.base import check_frame_rate
    from priors.persist import load_prior

    prior = load_prior(model)
    check_frame_rate(prior, 30.0)
    with pytest.raises(ValueError, match="fitted at 30 frames/s, but the tracking runs at 60"):
        check_frame_rate(prior, 60.0)


def test_too_many_particles_are_refused_before_allocating(monkeypatch):
    """Item 5: the memory a setting needs is checked first, in one line."""
    from observations.camera import CameraRig
    from observations.keypoints import KeypointLikelihood
    from priors.diffusion import LocalDiffusion
    from tracker.body import BodyModel
    from tracker.filter.particle import ParticleFilter
    from tracker.filter.initialise import DEFAULT_LENGTHS
    from tracker.resources import memory_needed

    rig = CameraRig.covering(4)
    with pytest.raises(ValueError, match=r"n_particles 10000000000: tracking needs about [\d,.]+ GiB"):
        ParticleFilter(LocalDiffusion(), KeypointLikelihood(rig, 5.0), BodyModel(DEFAULT_LENGTHS), 10**10)
    # the estimate grows with particles, cameras and a kept history, and 500 particles fit anywhere
    assert memory_needed(1000, 4) < memory_needed(2000, 4) < memory_needed(2000, 8)
    assert memory_needed(1000, 4, 150, keep_history=True) > memory_needed(1000, 4)
    assert memory_needed(500, 4) < 2**30
    # the skeleton fit's need grows with the frames up to one window's, and is checked
    # against what is free
    from tracker import resources
    from tracker.resources import BASE_BYTES, BUNDLE_BYTES, BUNDLE_WINDOW, check_memory

    assert memory_needed(100, 4, 1000, bundle=True) == BASE_BYTES + BUNDLE_BYTES * 1000 > memory_needed(100, 4, 1000)
    assert memory_needed(100, 4, 10**8, bundle=True) == memory_needed(100, 4, BUNDLE_WINDOW, bundle=True)
    assert memory_needed(100, 4, BUNDLE_WINDOW, bundle=True) > memory_needed(100, 4, 1000, bundle=True)
    check_memory(100, 4, "--particles", n_frames=10**8, bundle=True)     # a window fits anywhere
    free = memory_needed(100, 4, 10**8) + 1
    monkeypatch.setattr(resources, "memory_available", lambda: free)
    with pytest.raises(ValueError, match=rf"--smooth bundle: fitting the skeleton to {BUNDLE_WINDOW} frames at "
                                         "once needs about"):
        check_memory(100, 4, "--particles", n_frames=10**8, bundle=True)
    check_memory(100, 4, "--particles", n_frames=10**8)


def test_compare_checks_the_memory_of_all_its_jobs(tmp_path, capsys):
    assert main(["compare", "--train", "synth_00", "--test", "synth_02", "--priors", "local",
                 "--particles", "20,3000000000", "--jobs", "2", "--out", str(tmp_path / "c")]) == 2
    assert "for 2 jobs at once" in capsys.readouterr().err
    assert not (tmp_path / "c" / "runs").exists()


def _no_space(monkeypatch):
    """Every fsync of an atomic write fails as on a full disk."""
    from observations import atomic

    def full(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(atomic.os, "fsync", full)


def test_fit_onto_a_full_disk_keeps_the_old_model(model, tmp_path, monkeypatch, capsys):
    """Item 15: the old model whole, no temporary file left, one line naming the path."""
    out = tmp_path / "m.npz"
    out.write_bytes(model.read_bytes())
    _no_space(monkeypatch)
    rc = main(["fit", "--prior", "local", "--subjects", "synth_00", "--out", str(out)])
    assert rc == 1
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err == f"kinetrack: error: {out}: No space left on device"
    assert out.read_bytes() == model.read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.npz"]


def test_json_onto_a_full_disk_after_the_run_is_one_line(tmp_path, sequence, monkeypatch, capsys):
    """Item 7, the write that still fails at the end: one line naming the path."""
    _no_space(monkeypatch)
    out = tmp_path / "t.json"
    assert main(["track", str(sequence), "--prior", "local", "--particles", "20", "--frames", "5",
                 "--json", str(out)]) == 1
    assert capsys.readouterr().err.strip().splitlines()[-1] == f"kinetrack: error: {out}: No space left on device"
    assert not out.exists() and not list(tmp_path.iterdir())


def test_a_full_device_is_refused_before_any_work(tmp_path, sequence, monkeypatch, capsys):
    """Item 7, what can be checked first: an output on a device with no space left."""
    import shutil
    from collections import namedtuple

    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda path: usage(10**9, 10**9, 0))
    for option in ("--json", "--rrd", "--estimates", "--bvh"):
        suffix = {"--json": ".json", "--rrd": ".rrd", "--estimates": ".npz", "--bvh": ".bvh"}[option]
        assert main(["track", str(sequence), "--prior", "local", option, str(tmp_path / f"x{suffix}")]) == 2
        err = capsys.readouterr().err
        assert f"{option}: " in err and "no space left on the device" in err and "fitting" not in err


def test_strict_json_from_track(tmp_path, sequence):
    """Item 2: the run's JSON is strict (a non-finite figure would be null, never Infinity)."""
    out = tmp_path / "t.json"
    assert main(["track", str(sequence), "--prior", "local", "--particles", "20", "--frames", "5",
                 "--json", str(out)]) == 0
    text = out.read_text()
    assert "Infinity" not in text and "NaN" not in text
    json.loads(text, parse_constant=lambda c: pytest.fail(f"non-strict JSON constant {c}"))


def test_a_track_that_is_mostly_degenerate_fails(capsys):
    """Item 9: most frames degenerate is reported and the exit status is 1; a few are a warning."""
    from tracker.app.commands.track import lost_track_status as _lost_track_status

    assert _lost_track_status({"degenerate_frames": 75, "frames": 75}) == 1
    assert "75 of 75 frames were degenerate" in capsys.readouterr().err
    assert _lost_track_status({"degenerate_frames": 3, "frames": 75}) == 0
    assert "warning: 3 of 75 frames" in capsys.readouterr().err
    assert _lost_track_status({"degenerate_frames": 0, "frames": 75}) == 0
    assert capsys.readouterr().err == ""


def test_gfmm_fits_are_seeded_by_default():
    """Beyond the list: a mixture fitted twice with default settings is the same model
    (the fits are seeded as every other part is; ``random_state=None`` asks for fresh
    entropy)."""
    from priors.gfmm import GeodesicMixture
    from priors.manifold import BoneSpheres, normalize, tangent_basis

    ref = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
    rng = np.random.default_rng(3)
    centres = normalize(rng.normal(size=(3, 2, 3)))
    x = normalize(centres[rng.integers(0, 3, 300)] + 0.1 * rng.normal(size=(300, 2, 3))).reshape(300, 6)

    def fit():
        return GeodesicMixture(BoneSpheres(ref, tangent_basis(ref), np.eye(4)), max_components=6).fit(x)

    a, b = fit(), fit()
    assert a.n_components_ == b.n_components_
    np.testing.assert_array_equal(a.weights_, b.weights_)
    np.testing.assert_array_equal(a.means_, b.means_)

    from priors.kinematic import GFMMPrior
    from tracker import body
    from tracker.data.dataset import pose_pairs, prepare
    from tracker.data.synthetic import make_corpus

    pairs = pose_pairs([prepare(s, 30.0) for s in make_corpus(seconds=8.0, fps=30.0)[:6]])

    def fit_prior():      # a subsample drawn at random: the same only if seeded
        return GFMMPrior(body.fitted_pose_manifold, max_components=3, subsample=0.5).fit(
            pairs.poses, pairs.next_poses)

    a, b = fit_prior(), fit_prior()
    np.testing.assert_array_equal(a.weights_, b.weights_)
    np.testing.assert_array_equal(a.means_, b.means_)
