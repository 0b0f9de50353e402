"""The classical baseline: triangulation + smoothing, its command and its defaults."""
import argparse

import numpy as np
import pytest

from observations.keypoints import DetectorNoise, Keypoints2D, simulate
from tracker.baseline.triangulation import (BASELINE_METHODS, MOCAP_SIGMA_ACC, default_noise, mocap_sigma_acc, run_baseline,
                              simulated_detections, triangulation_baseline)
from tracker.metrics import mpjpe
from tracker.data.simulation import SCENARIOS, capture_rig, centred, detector_noise


def _noisy(truth, rig, sigma, dropout=0.0, outliers=0.0, seed=0):
    return simulate(truth, rig, DetectorNoise(np.full(15, sigma), dropout, outliers, 0.0),
                    np.random.default_rng(seed))


def test_noise_free_detections_give_the_joints_to_well_below_a_millimetre(walk, rig):
    truth = walk.positions
    uv = rig.project(truth)
    kp = Keypoints2D(uv, np.isfinite(uv).all(-1))
    est = triangulation_baseline(kp, rig, 5.0, walk.fps, method="ransac")
    assert est.shape == truth.shape
    assert mpjpe(est, truth) < 0.1


def test_kalman_and_rts_beat_raw_ransac_on_5px_noise(walk, rig):
    truth = walk.positions
    kp = _noisy(truth, rig, 5.0)
    err = {m: mpjpe(triangulation_baseline(kp, rig, 5.0, walk.fps, method=m), truth) for m in BASELINE_METHODS}
    assert 5.0 < err["ransac"] < 60.0
    assert err["ransac+kalman"] < err["ransac"]
    assert err["ransac+rts"] < err["ransac+kalman"]
    assert err["ransac+savgol"] < err["ransac"]
    assert err["ransac+bundle"] < 0.9 * err["ransac+rts"], err   # the skeleton fit goes back to the pixels
    assert err["ransac+window"] < 0.9 * err["ransac+kalman"], err      # and so does its causal form


def test_every_frame_is_finite_through_dropout_and_empty_frames(walk, rig):
    truth = walk.positions
    kp = _noisy(truth, rig, 5.0, dropout=0.4, outliers=0.05, seed=1)
    kp.visible[:, :3] = False                 # nothing seen at the start: back-filled
    kp.visible[:, 40:50] = False              # nor in a whole stretch: held / bridged
    kp.visible[:, :20, 11] = False        # the left wrist missing for 20 frames
    for m in BASELINE_METHODS:
        res = run_baseline(kp, rig, 5.0, walk.fps, m)
        assert np.isfinite(res.joints).all() and np.isfinite(res.spread).all(), m
        assert (res.spread >= 0).all()
        assert not res.triangulated[40:50].any()
        pelvis = 0.5 * (res.joints[:, 1] + res.joints[:, 4])
        np.testing.assert_allclose(res.joints[:, 0], pelvis)
        if m == "ransac":                     # causal hold at the last estimate
            np.testing.assert_array_equal(res.joints[40:50], np.repeat(res.joints[39:40], 10, axis=0))
            first = np.argmax(res.triangulated[:, 11])
            np.testing.assert_array_equal(res.joints[:first, 11], np.repeat(res.joints[first:first + 1, 11],
                                                                             first, axis=0))
        assert mpjpe(res.joints, truth) < 150.0, m


def test_a_joint_never_triangulated_is_named(walk, rig):
    kp = _noisy(walk.positions[:20], rig, 5.0)
    kp.visible[1:, :, 8] = False              # the head in one camera only
    with pytest.raises(ValueError, match="head"):
        triangulation_baseline(kp, rig, 5.0, 30.0)


def test_bad_arguments_are_refused(walk, rig):
    kp = _noisy(walk.positions[:10], rig, 5.0)
    with pytest.raises(ValueError, match="method"):
        triangulation_baseline(kp, rig, 5.0, 30.0, method="kalman")
    with pytest.raises(ValueError, match="two cameras"):
        triangulation_baseline(Keypoints2D(kp.uv[:1], kp.visible[:1]), capture_rig(1), 5.0, 30.0)
    with pytest.raises(ValueError, match="cameras"):
        triangulation_baseline(kp, capture_rig(2), 5.0, 30.0)
    with pytest.raises(ValueError, match="noise"):
        triangulation_baseline(kp, rig, 5.0, 30.0, noise=(1.0, 0.02))


def test_the_gate_drops_a_wrong_joint(walk, rig):
    truth = walk.positions[:60]
    kp = _noisy(truth, rig, 2.0)
    true_uv = rig.project(truth + np.array([0.0, 0.0, 0.6]))   # the left knee 60 cm off in every camera
    kp.uv[:, 30, 2] = true_uv[:, 30, 2]
    res = run_baseline(kp, rig, 2.0, 30.0, "ransac")
    assert res.gated[30, 2] and not res.triangulated[30, 2]
    assert np.linalg.norm(res.joints[30, 2] - truth[30, 2]) < 0.05
    off = run_baseline(kp, rig, 2.0, 30.0, "ransac", bone_tolerance=None)
    assert np.linalg.norm(off.joints[30, 2] - truth[30, 2]) > 0.5


def test_default_noise(rig):
    assert mocap_sigma_acc(30.0) == MOCAP_SIGMA_ACC[30.0]
    assert mocap_sigma_acc(200.0) == MOCAP_SIGMA_ACC[120.0]
    assert MOCAP_SIGMA_ACC[30.0] < mocap_sigma_acc(40.0) < MOCAP_SIGMA_ACC[50.0]
    noise = default_noise(5.0, rig, 30.0)
    assert noise.sigma_acc == MOCAP_SIGMA_ACC[30.0]
    assert 0.010 < noise.sigma_meas < 0.030         # about 17 mm per axis, 4 cameras at 5 px
    assert default_noise(10.0, rig, 30.0).sigma_meas == pytest.approx(2 * noise.sigma_meas)
    with pytest.raises(ValueError, match="two cameras"):
        default_noise(5.0, capture_rig(1), 30.0)


def test_simulated_detections_are_the_trackers(walk_and_wave):
    prep = walk_and_wave[1]
    for sc in (SCENARIOS["occluded"], SCENARIOS.get("twoview", SCENARIOS["multiview"])):
        truth, kp, rig, sigma_px = simulated_detections(prep, sc, seed=3, max_frames=50)
        np.testing.assert_array_equal(truth, centred(prep, 50).positions[:50])
        obs_seq, _ = np.random.SeedSequence(3).spawn(2)
        assert rig is capture_rig(sc.cameras, getattr(sc, "ring", None))
        ref = simulate(truth, rig, detector_noise(sc), np.random.default_rng(obs_seq))
        np.testing.assert_array_equal(kp.visible, ref.visible)
        np.testing.assert_array_equal(kp.uv[kp.visible], ref.uv[ref.visible])
        np.testing.assert_array_equal(sigma_px, detector_noise(sc).sigma_px)


# -- the command ------------------------------------------------------------------------


def _parser():
    from tracker.app.triangulate import add_parser

    p = argparse.ArgumentParser(prog="kinetrack")
    add_parser(p.add_subparsers(dest="command", required=True))
    return p


@pytest.fixture(scope="module")
def files(tmp_path_factory, walk, rig):
    from tracker.data.io import save_npz
    from tracker.data.io.sequence import Sequence

    d = tmp_path_factory.mktemp("tri")
    truth = walk.positions[:60]
    rig.save(d / "rig.json")
    kp = simulate(truth, rig, detector_noise(SCENARIOS["multiview"]), np.random.default_rng(0))
    kp.save(d / "dets.npz")
    save_npz(Sequence(truth, walk.fps, "s", "walk", "walk"), d / "truth.npz")
    return d


@pytest.mark.parametrize("smooth", ["none", "kalman", "window", "window:2", "rts", "savgol", "bundle"])
def test_cli_writes_loadable_estimates_and_prints_mpjpe(files, smooth, capsys):
    from tracker.app.triangulate import run
    from tracker.estimates import TrackEstimates

    out = files / f"est_{smooth}.npz"
    args = _parser().parse_args(["triangulate", "--keypoints", str(files / "dets.npz"), "--rig",
                                 str(files / "rig.json"), "--smooth", smooth, "--estimates", str(out),
                                 "--truth", str(files / "truth.npz"), "--frames", "50"])
    assert args.func(args) == 0 and args.func is run
    captured = capsys.readouterr()
    text = captured.out
    assert "MPJPE" in text and "over 50 frames" in text
    assert ("fitting the skeleton to every frame" in captured.err) == (smooth == "bundle")
    assert ("fitting the skeleton to the last frames" in captured.err) == smooth.startswith("window")
    mm = float(text.split("MPJPE ")[1].split()[0])
    assert mm < 40.0
    est = TrackEstimates.load(out)
    assert est.n_frames == 50 and est.fps == 30.0
    assert np.isfinite(est.joints).all() and (est.ess == 0).all() and (est.spread > 0).all()
    assert est.meta["method"] == ("ransac" if smooth == "none" else f"ransac+{smooth.split(':')[0]}")
    assert est.meta["lag"] == (2 if smooth == "window:2" else 0)


def test_cli_writes_csv_and_takes_the_model_noise(files, capsys):
    out = files / "est.csv"
    args = _parser().parse_args(["triangulate", "--keypoints", str(files / "dets.npz"), "--rig",
                                 str(files / "rig.json"), "--smooth", "kalman", "--estimates", str(out),
                                 "--sigma-acc", "3", "--sigma-meas", "25"])
    assert args.func(args) == 0
    assert "sigma_acc 3.00 m/s^2, sigma_meas 25.0 mm" in capsys.readouterr().out
    lines = out.read_text().splitlines()
    assert len(lines) == 61 and lines[0].startswith("frame,time_s,ess")


def test_cli_refuses_bad_arguments_before_work(files, capsys):
    from tracker.app.triangulate import run

    base = ["triangulate", "--keypoints", str(files / "dets.npz"), "--rig", str(files / "rig.json")]
    with pytest.raises(SystemExit):
        _parser().parse_args(base + ["--smooth", "median", "--estimates", str(files / "x.npz")])
    assert "--smooth" in capsys.readouterr().err
    for bad, message in (("kalman:2", "expected one of none, kalman"), ("window:10", "from 1 to 9"),
                         ("window:0", "from 1 to 9")):
        with pytest.raises(SystemExit):
            _parser().parse_args(base + ["--smooth", bad, "--estimates", str(files / "x.npz")])
        assert message in capsys.readouterr().err
    with pytest.raises(ValueError, match="lag: only ransac\\+window"):
        run_baseline(Keypoints2D.load(files / "dets.npz"), capture_rig(4), 5.0, 30.0, "ransac+rts", lag=2)
    args = _parser().parse_args(base + ["--estimates", str(files / "x.npz")])
    with pytest.raises(ValueError, match="--smooth"):
        run(replace_ns(args, smooth="median"))
    with pytest.raises(FileNotFoundError, match="--truth"):
        run(replace_ns(args, truth=str(files / "missing.npz")))
    with pytest.raises(FileNotFoundError, match="--keypoints"):
        run(replace_ns(args, keypoints=str(files / "missing.npz")))
    with pytest.raises(ValueError, match="--estimates"):
        run(replace_ns(args, estimates=str(files / "x.bvh")))
    with pytest.raises(ValueError, match="--noise-px"):
        run(replace_ns(args, noise_px=0.0))
    assert not (files / "x.npz").exists()


def replace_ns(ns, **kw):
    return argparse.Namespace(**{**vars(ns), **kw})


def test_cli_reads_a_keypoint_npz_without_the_detections_module(files, monkeypatch, capsys):
    import sys

    monkeypatch.setitem(sys.modules, "observations.detections", None)
    out = files / "fallback.npz"
    args = _parser().parse_args(["triangulate", "--keypoints", str(files / "dets.npz"), "--rig",
                                 str(files / "rig.json"), "--estimates", str(out)])
    assert args.func(args) == 0
    assert "ransac+rts" in capsys.readouterr().out and out.exists()


def test_causal_lengths_measure_the_bones_as_frames_come(walk, rig):
    """The live fit's bone lengths: noise-free detections give the true lengths from one
    frame; noisy ones the median of each bone's first measurements, as the bone gate's
    reference; a bone not seen yet keeps the fallback; complete once every bone has its
    measurements, after which frames change nothing."""
    from observations.triangulation import triangulate
    from tracker.baseline.triangulation import CausalLengths, bone_gate, detection_threshold_px, reference_lengths
    from tracker.body import BONE_CHILDREN, BONE_PARENTS

    truth = walk.positions[:40]
    true = np.linalg.norm(truth[0, BONE_CHILDREN] - truth[0, BONE_PARENTS], axis=-1)
    uv = rig.project(truth)
    exact = CausalLengths(rig, 5.0)
    visible = np.isfinite(uv).all(-1)
    visible[:, 0, 11] = False                                    # the left wrist unseen in frame 0
    exact.add(uv[:, 0], visible[:, 0])
    got = exact.lengths(np.full(14, 9.0))
    wrist = [b for b, c in enumerate(BONE_CHILDREN) if c == 11]
    np.testing.assert_array_equal(got[wrist], 9.0)
    np.testing.assert_allclose(np.delete(got, wrist), np.delete(true, wrist), atol=1e-4)
    kp = _noisy(truth, rig, 5.0, dropout=0.2, outliers=0.05, seed=3)
    live = CausalLengths(rig, 5.0, window=5)
    points = []
    for t in range(40):
        if not live.complete:
            p = triangulate(rig, kp.uv[:, t], kp.visible[:, t], threshold_px=detection_threshold_px(
                np.full(15, 5.0)), min_views=2).points
            p[0] = np.nan
            points.append(p)
        live.add(kp.uv[:, t], kp.visible[:, t])
    assert live.complete and len(points) < 40
    gated = np.stack(points)                                      # as the baseline: gate, then the hips
    gated[bone_gate(gated, window=5)] = np.nan
    gated[:, 0] = 0.5 * (gated[:, 1] + gated[:, 4])
    np.testing.assert_allclose(live.lengths(true), reference_lengths(gated, 5))
    assert np.abs(live.lengths(true) - true).mean() < 0.02
    with pytest.raises(ValueError, match="bone_window"):
        CausalLengths(rig, 5.0, window=0)
