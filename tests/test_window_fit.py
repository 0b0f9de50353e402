"""The causal skeleton fit (:mod:`tracker.window_fit`): causal, the same frame by frame
as over a track, and better than the causal track it starts from."""
import numpy as np
import pytest

from observations.keypoints import DetectorNoise, Keypoints2D, KeypointLikelihood, simulate
from tracker.baseline.triangulation import run_baseline
from tracker.body import BONE_CHILDREN, BONE_PARENTS
from tracker.window_fit import WindowFit, window_fit

N_FRAMES = 60


def _error_mm(X, truth):
    return 1e3 * np.linalg.norm(X - truth, axis=-1).mean()


@pytest.fixture(scope="module")
def scene(walk, rig):
    """The procedural walk seen by four cameras at 5 px with outliers and dropouts, its
    causal RANSAC + Kalman track and its true bone lengths."""
    truth = walk.positions[:N_FRAMES]
    kp = simulate(truth, rig, DetectorNoise(sigma_px=5.0, outlier_rate=0.03, dropout_rate=0.05),
                  np.random.default_rng(0))
    lik = KeypointLikelihood(rig, 5.0, 0.03)
    kalman = run_baseline(kp, rig, 5.0, walk.fps, "ransac+kalman").joints
    lengths = np.median(np.linalg.norm(truth[:, BONE_CHILDREN] - truth[:, BONE_PARENTS], axis=-1), axis=0)
    return truth, kp, lik, kalman, lengths, walk.fps


def test_it_beats_the_causal_track_it_starts_from(scene):
    truth, kp, lik, kalman, lengths, fps = scene
    fitted = window_fit(kalman, kp, lik, fps, lengths)
    assert _error_mm(fitted, truth) < 0.85 * _error_mm(kalman, truth), (_error_mm(fitted, truth),
                                                                          _error_mm(kalman, truth))
    np.testing.assert_allclose(fitted[:, 0], 0.5 * (fitted[:, 1] + fitted[:, 4]))     # the pelvis: the hips'


def test_no_frame_reads_a_later_detection(scene):
    """Scrambling every detection after frame 30 (and the starts there) leaves frames
    0..30 exactly as they were."""
    truth, kp, lik, kalman, lengths, fps = scene
    before = window_fit(kalman, kp, lik, fps, lengths)
    rng = np.random.default_rng(5)
    uv = kp.uv.copy()
    uv[:, 31:] += rng.normal(0.0, 40.0, uv[:, 31:].shape)
    start = kalman.copy()
    start[31:] += rng.normal(0.0, 0.1, start[31:].shape)
    after = window_fit(start, Keypoints2D(uv, kp.visible), lik, fps, lengths)
    np.testing.assert_array_equal(after[:31], before[:31])
    assert not np.allclose(after[31:], before[31:])


def test_frame_by_frame_is_the_track(scene):
    truth, kp, lik, kalman, lengths, fps = scene
    fit = WindowFit(lik, fps, lengths, window=6, max_iter=3)
    live = np.stack([fit.update(kalman[t], kp.uv[:, t], kp.visible[:, t]) for t in range(N_FRAMES)])
    np.testing.assert_array_equal(live, window_fit(kalman, kp, lik, fps, lengths, window=6, max_iter=3))
    fit.reset()                                         # a new take starts from nothing
    np.testing.assert_array_equal(fit.update(kalman[0], kp.uv[:, 0], kp.visible[:, 0]), live[0])


def test_a_lag_waits_for_its_frames_and_no_longer(scene):
    """With a lag of 2 a frame's estimate reads the two frames after it and none later;
    frame by frame the estimates come two frames late and :meth:`WindowFit.flush` gives
    the last two; the later frames make the estimate better than the causal one."""
    truth, kp, lik, kalman, lengths, fps = scene
    lagged = window_fit(kalman, kp, lik, fps, lengths, lag=2)
    assert lagged.shape == kalman.shape
    causal = window_fit(kalman, kp, lik, fps, lengths)
    assert _error_mm(lagged, truth) < 0.9 * _error_mm(causal, truth), (_error_mm(lagged, truth),
                                                                         _error_mm(causal, truth))
    uv = kp.uv.copy()
    uv[:, 31:] += np.random.default_rng(5).normal(0.0, 40.0, uv[:, 31:].shape)
    after = window_fit(kalman, Keypoints2D(uv, kp.visible), lik, fps, lengths, lag=2)
    np.testing.assert_array_equal(after[:29], lagged[:29])
    assert not np.allclose(after[29], lagged[29])           # frame 29 reads frame 31
    fit = WindowFit(lik, fps, lengths, lag=2)
    got = [fit.update(kalman[t], kp.uv[:, t], kp.visible[:, t]) for t in range(N_FRAMES)]
    assert got[0] is None and got[1] is None
    np.testing.assert_array_equal(np.concatenate([np.stack(got[2:]), fit.flush()]), lagged)
    assert fit.flush().shape == (0, 15, 3)                  # flushed: nothing is left
    with pytest.raises(ValueError, match="lag: at most 9 frames"):
        WindowFit(lik, fps, lengths, lag=10)


def test_the_presets_longest_lag_is_the_windows():
    from tracker import presets
    from tracker.window_fit import WINDOW, check_lag

    assert presets.MAX_LAG == WINDOW - 1 == check_lag(WINDOW - 1)


@pytest.mark.parametrize("text, ok", [("window", True), ("window:1", True), ("window:9", True), ("rts", True),
                                      ("window:0", False), ("window:10", False), ("window:x", False),
                                      ("rts:2", False), ("bundle:1", False), ("windows", False)])
def test_smoother_names_with_a_lag(text, ok):
    from tracker import presets

    if ok:
        assert presets.check_smooth(text) == text
        assert presets.get("recommended").replace(smooth=text).smooth == text
    else:
        with pytest.raises(ValueError, match="--smooth: "):
            presets.check_smooth(text)


def test_noise_free_detections_from_the_truth_stay_on_it(walk, rig):
    """With detections said to be sharp (0.2 px) the keypoint term outweighs the motion
    density, whose pull towards small accelerations is the fit's only bias (at 5 px it
    is several millimetres on the procedural walk's wrists)."""
    truth = walk.positions[:30]
    uv = rig.project(truth)
    kp = Keypoints2D(uv, np.isfinite(uv).all(-1))
    lengths = np.median(np.linalg.norm(truth[:, BONE_CHILDREN] - truth[:, BONE_PARENTS], axis=-1), axis=0)
    fitted = window_fit(truth, kp, KeypointLikelihood(rig, 0.2, 0.02), walk.fps, lengths)
    assert _error_mm(fitted, truth) < 1.0


def test_a_window_of_one_frame_fits_each_frame_alone(scene):
    """No motion term: the fit of a frame depends on its own detections only."""
    truth, kp, lik, kalman, lengths, fps = scene
    fitted = window_fit(kalman, kp, lik, fps, lengths, window=1)
    alone = WindowFit(lik, fps, lengths, window=1).update(kalman[20], kp.uv[:, 20], kp.visible[:, 20])
    np.testing.assert_array_equal(fitted[20], alone)
    assert _error_mm(fitted, truth) < _error_mm(run_baseline(kp, lik.rig, 5.0, fps, "ransac").joints, truth)


def test_progress_counts_the_frames(scene):
    truth, kp, lik, kalman, lengths, fps = scene
    seen = []
    window_fit(kalman[:5], Keypoints2D(kp.uv[:, :5], kp.visible[:, :5]), lik, fps, lengths,
               progress=lambda k, n: seen.append((k, n)))
    assert seen == [(k, 5) for k in range(1, 6)]


@pytest.mark.parametrize("change, message", [
    ({"lengths": np.ones(3)}, "lengths: expected 14 positive bone lengths"),
    ({"lengths": -np.ones(14)}, "lengths: expected 14 positive bone lengths"),
    ({"fps": 0.0}, "fps: expected a positive frame rate"),
    ({"window": 0}, "window: expected an integer of at least 1"),
    ({"max_iter": 0}, "max_iter: expected an integer of at least 1"),
])
def test_bad_settings_are_refused(scene, change, message):
    truth, kp, lik, kalman, lengths, fps = scene
    kwargs = {"likelihood": lik, "fps": fps, "lengths": lengths, **change}
    with pytest.raises(ValueError, match=message):
        WindowFit(**kwargs)


def test_one_camera_and_bad_frames_are_refused(scene):
    from observations.camera import CameraRig

    truth, kp, lik, kalman, lengths, fps = scene
    with pytest.raises(ValueError, match="two cameras or more; the rig has 1"):
        WindowFit(KeypointLikelihood(CameraRig(list(lik.rig)[:1]), 5.0, 0.03), fps, lengths)
    fit = WindowFit(lik, fps, lengths)
    with pytest.raises(ValueError, match=r"uv \(4, 15, 2\)"):
        fit.update(kalman[0], kp.uv[:2, 0], kp.visible[:2, 0])
    bad = kalman[0].copy()
    bad[3] = np.nan
    with pytest.raises(ValueError, match="the start is not finite"):
        fit.update(bad, kp.uv[:, 0], kp.visible[:, 0])
