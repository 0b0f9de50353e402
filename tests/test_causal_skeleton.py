"""The skeleton measured as the frames come (:mod:`tracker.causal_skeleton`): the
triangulations' lengths until the first fit, then the fit's, fitted when the frames
double; causal; closer to the person's bones than the triangulations; and the filter
tracking a take with it is the stream's track."""
import numpy as np
import pytest

from observations.keypoints import DetectorNoise, Keypoints2D, KeypointLikelihood, simulate
from tracker.baseline.triangulation import CausalLengths, run_baseline
from tracker.body import BONE_CHILDREN, BONE_PARENTS
from tracker.causal_skeleton import FIRST_FIT, CausalSkeleton
from tracker.filter.initialise import initialise_causal

N_FRAMES = 64


@pytest.fixture(scope="module")
def scene(walk, rig):
    """The procedural walk seen by four cameras at 5 px with outliers and dropouts, its
    causal RANSAC + Kalman track, the first frames' skeleton and the true bone lengths."""
    truth = walk.positions[:N_FRAMES]
    kp = simulate(truth, rig, DetectorNoise(sigma_px=5.0, outlier_rate=0.03, dropout_rate=0.05),
                  np.random.default_rng(0))
    lik = KeypointLikelihood(rig, 5.0, 0.03)
    kalman = run_baseline(kp, rig, 5.0, walk.fps, "ransac+kalman").joints
    start = initialise_causal(kp, rig, 5.0).lengths
    true = np.median(np.linalg.norm(truth[:, BONE_CHILDREN] - truth[:, BONE_PARENTS], axis=-1), axis=0)
    return kp, lik, kalman, start, true, walk.fps


def _measure(kp, lik, track, start, fps, **kw):
    """Each frame's lengths, and the skeleton, fed the frames and the track's estimates."""
    skeleton = CausalSkeleton(lik, fps, 5.0, start, **kw)
    out = []
    for t in range(kp.n_frames):
        out.append(skeleton.see(kp.uv[:, t], kp.visible[:, t]))
        skeleton.tracked(track[t])
    return np.array(out), skeleton


def test_the_triangulations_until_the_first_fit_then_the_fit_at_each_doubling(scene):
    kp, lik, kalman, start, true, fps = scene
    lengths, skeleton = _measure(kp, lik, kalman, start, fps)
    assert skeleton.fits == [15, 30, 60]
    triangulated = CausalLengths(lik.rig, 5.0)
    for t in range(FIRST_FIT + 1):                 # frame 15 is tracked with the lengths of frames 0..14's fit
        triangulated.add(kp.uv[:, t], kp.visible[:, t])
        if t < FIRST_FIT:
            np.testing.assert_array_equal(lengths[t], triangulated.lengths(start))
    assert not np.array_equal(lengths[FIRST_FIT], triangulated.lengths(start))
    changes = np.flatnonzero(np.any(np.diff(lengths, axis=0) != 0, axis=1)) + 1
    assert set(changes[changes > FIRST_FIT]) <= {30, 60}         # the fit's lengths, held between fits


def test_the_fit_measures_the_bones_better_than_the_triangulations(scene):
    kp, lik, kalman, start, true, fps = scene
    lengths, _ = _measure(kp, lik, kalman, start, fps)
    triangulated = CausalLengths(lik.rig, 5.0)
    for t in range(N_FRAMES):
        triangulated.add(kp.uv[:, t], kp.visible[:, t])
    fitted_mm = 1e3 * np.abs(lengths[-1] - true).mean()
    triangulated_mm = 1e3 * np.abs(triangulated.lengths(start) - true).mean()
    assert fitted_mm < 0.7 * triangulated_mm and fitted_mm < 3.0, (fitted_mm, triangulated_mm)


def test_a_frame_is_tracked_with_lengths_of_its_own_and_earlier_frames_only(scene):
    """Scrambling every detection and estimate after frame 40 leaves the lengths of
    frames 0..40 exactly as they were (the fit at 60 frames sees the change)."""
    kp, lik, kalman, start, true, fps = scene
    before, _ = _measure(kp, lik, kalman, start, fps)
    rng = np.random.default_rng(5)
    uv, track = kp.uv.copy(), kalman.copy()
    uv[:, 41:] += rng.normal(0.0, 20.0, uv[:, 41:].shape)
    track[41:] += rng.normal(0.0, 0.05, track[41:].shape)
    after, _ = _measure(Keypoints2D(uv, kp.visible), lik, track, start, fps)
    np.testing.assert_array_equal(after[:41], before[:41])
    assert not np.allclose(after[60:], before[60:])


def test_a_fit_spans_the_last_frames_at_most(scene):
    kp, lik, kalman, start, true, fps = scene
    _, skeleton = _measure(kp, lik, kalman, start, fps, first_fit=4, most=10)
    assert skeleton.fits == [4, 8, 16, 32, 64] and len(skeleton._uv) == len(skeleton._joints) == 10


def test_a_fit_from_a_lost_track_leaves_the_bones_a_person_s(scene):
    """Handed a track that is nowhere near the person (every estimate 3 m off and three
    times the size), the fits may end anywhere; no bone changes by more than
    ``MOST_CHANGE`` times or leaves a person's range."""
    from tracker.causal_skeleton import MOST_CHANGE
    from tracker.skeleton import MAX_BONE_M, MIN_BONE_M

    kp, lik, kalman, start, true, fps = scene
    wild = 3.0 * kalman + 3.0
    lengths, skeleton = _measure(kp, lik, wild, start, fps)
    assert skeleton.fits == [15, 30, 60]
    ratio = lengths[1:] / lengths[:-1]
    assert np.all((ratio <= MOST_CHANGE) & (ratio >= 1.0 / MOST_CHANGE))
    assert np.all((lengths >= MIN_BONE_M) & (lengths <= MAX_BONE_M))


def test_bad_use_is_refused(scene, rig):
    kp, lik, kalman, start, true, fps = scene
    from observations.camera import CameraRig

    with pytest.raises(ValueError, match="two cameras or more"):
        CausalSkeleton(KeypointLikelihood(CameraRig([rig[0]]), 5.0), fps, 5.0, start)
    with pytest.raises(ValueError, match="start_lengths"):
        CausalSkeleton(lik, fps, 5.0, start[:5])
    with pytest.raises(ValueError, match="fps"):
        CausalSkeleton(lik, 0.0, 5.0, start)
    with pytest.raises(ValueError, match="most: at least first_fit"):
        CausalSkeleton(lik, fps, 5.0, start, first_fit=20, most=10)
    with pytest.raises(ValueError, match="max_iter"):
        CausalSkeleton(lik, fps, 5.0, start, max_iter=0)
    skeleton = CausalSkeleton(lik, fps, 5.0, start)
    with pytest.raises(ValueError, match="no frame seen"):
        skeleton.tracked(kalman[0])
    skeleton.see(kp.uv[:, 0], kp.visible[:, 0])
    with pytest.raises(ValueError, match="not been tracked"):
        skeleton.see(kp.uv[:, 1], kp.visible[:, 1])
    with pytest.raises(ValueError, match="expected uv"):
        CausalSkeleton(lik, fps, 5.0, start).see(kp.uv[:2, 0], kp.visible[:2, 0])
    with pytest.raises(ValueError, match="finite joints"):
        skeleton.tracked(np.full((15, 3), np.nan))
