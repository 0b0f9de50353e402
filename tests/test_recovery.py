"""Lost-track detection and re-seeding (tracker.filter.recovery): the lost test's
patience, the triangulated pose of four cameras and the searched pose of one."""
import numpy as np
import pytest

from observations.camera import CameraRig
from observations.keypoints import DetectorNoise, simulate
from tracker.body import compose
from tracker.filter.recovery import DetectionReseeder, MonocularReseeder, reseed


def _detections(walk, rig, k, sigma=1e-6):
    kp = simulate(walk.positions[k:k + 1], rig, DetectorNoise(sigma, 0.0, 0.0, 0.0), np.random.default_rng(k))
    conf = None if kp.confidence is None else kp.confidence[:, 0]
    return kp.uv[:, 0], kp.visible[:, 0], conf


def test_lost_needs_patience_frames_in_a_row_and_then_waits(walk, rig):
    uv, vis, _ = _detections(walk, rig, 10)
    truth = walk.positions[10]
    r = DetectionReseeder(rig, walk.lengths, threshold_px=25.0, patience=3)
    off = truth + [0.5, 0.0, 0.0]                          # half a metre: far off in every image
    assert r.error_px(truth, uv, vis) < 1e-3 and r.error_px(off, uv, vis) > 25.0
    assert [r.lost(off, uv, vis) for _ in range(3)] == [False, False, True]
    # no re-seed within the next patience frames: the count starts again from -patience
    assert [r.lost(off, uv, vis) for _ in range(6)] == [False] * 5 + [True]
    r2 = DetectionReseeder(rig, walk.lengths, threshold_px=25.0, patience=2)
    assert [r2.lost(off, uv, vis), r2.lost(truth, uv, vis), r2.lost(off, uv, vis), r2.lost(off, uv, vis)] == \
        [False, False, False, True]                        # a good frame starts the count again


def test_four_cameras_reseed_from_the_triangulated_pose(walk, rig):
    uv, vis, conf = _detections(walk, rig, 20)
    rot, trans, dirs = DetectionReseeder(rig, walk.lengths).pose(walk.positions[20] + 1.0, uv, vis, conf)
    joints = compose(rot, trans, dirs, walk.lengths)
    assert np.abs(joints - walk.positions[20]).max() < 1e-3


@pytest.mark.parametrize("k", [5, 40, 80])
def test_one_camera_reseeds_from_the_searched_pose_near_the_person(walk, rig, k):
    """One camera, 2 px detections of frame ``k`` of a walk, the estimate two metres off
    and in the pose of half a second later: the pose library's best fit is on the person
    (measured: pelvis 1.4-8.5 cm off, root-aligned 3.9-5.8 cm, 3-5 px)."""
    one = CameraRig([rig[0]])
    uv, vis, conf = _detections(walk, one, k, sigma=2.0)
    truth = walk.positions[k]
    assert DetectionReseeder(one, walk.lengths).pose(truth + 2.0, uv, vis, conf) is None   # nothing to triangulate
    estimate = walk.positions[k + 15] + [2.0, 0.0, 2.0]
    rot, trans, dirs = MonocularReseeder(one, walk.lengths).pose(estimate, uv, vis, conf)
    joints = compose(rot, trans, dirs, walk.lengths)
    assert np.linalg.norm(joints[0] - truth[0]) < 0.2
    aligned = (joints - joints[0]) - (truth - truth[0])
    assert np.linalg.norm(aligned, axis=-1).mean() < 0.1
    assert MonocularReseeder(one, walk.lengths).error_px(joints, uv, vis) < 10.0


def test_a_lost_one_camera_track_is_reseeded_and_comes_back(walk, rig, walk_and_wave):
    """One camera, a walk, the filter started 2 m off: the reprojection error says lost
    after ``patience`` frames, the reseeder puts the track back on the person (measured:
    2.1 m off at the re-seeded frame, 0.06 m the frame after), and the frame is marked; without
    recovery the track stays 2 m off.  (After the re-seed the depth drifts again at about
    the walk's speed along the ray, 3 cm a frame: one view says little of it.)"""
    from observations.keypoints import KeypointLikelihood
    from priors.diffusion import LocalDiffusion
    from tracker import body
    from tracker.data.dataset import pose_pairs
    from tracker.filter.monocular import initialise_monocular
    from tracker.pipeline import track_detections

    pairs = pose_pairs(walk_and_wave)
    prior = LocalDiffusion(body.fitted_pose_manifold).fit(pairs.poses, pairs.next_poses)
    one = CameraRig([rig[0]])
    noise = DetectorNoise(3.0, 0.0, 0.0, 0.0)
    kp = simulate(walk.positions[:20], one, noise, np.random.default_rng(3))
    lik = KeypointLikelihood.from_noise(one, noise)
    init = initialise_monocular(kp, one, walk.lengths, velocity="none").state
    init.translation = init.translation + [1.5, 0.0, -1.5]
    err = {}
    for recover in (True, False):
        res = track_detections(kp, one, prior, likelihood=lik, sigma_px=3.0, n_particles=60, seed=0,
                               proposal="partitioned", moves=2, lengths=walk.lengths, init=init,
                               recover=recover).result
        err[recover] = (np.linalg.norm(res.estimates[:, 0] - walk.positions[:20, 0], axis=-1), res.reseeded)
    (on, marks), (off, none) = err[True], err[False]
    first = int(np.flatnonzero(marks)[0])
    assert first <= 3 and not none.any()
    assert on[first] > 1.5 and on[first + 1] < 0.3, on            # the re-seed serves the next frame
    assert off.min() > 1.5, off


def test_reseed_replaces_the_share_asked_for(walk, rig):
    from tracker.filter.root import RootState
    from tracker.filter.state import ParticleState

    n = 40
    d = np.repeat(walk.directions[:1], n, axis=0)
    root = RootState.repeat(np.eye(3), np.zeros(3), n)
    p = ParticleState(root, d.copy(), d.copy(), d.copy())
    pose = (walk.rotation[30], walk.translation[30], walk.directions[30])
    out = reseed(p, pose, 0.25, np.random.default_rng(0))
    moved = np.all(np.isclose(out.root.translation, walk.translation[30]), axis=1)
    assert moved.sum() == 10
    np.testing.assert_array_equal(out.directions[moved], np.repeat(walk.directions[30][None], 10, axis=0))
    np.testing.assert_array_equal(out.directions[~moved], d[~moved])


def test_one_camera_depth_check_finds_a_track_that_drifted_along_the_ray(walk, rig):
    """The estimate moved 20 % further along every camera ray projects exactly where the
    detections are, so the reprojection test cannot see it; the depth check (the frame's
    own search and PnP every ``depth_every`` frames) does, after ``depth_checks`` checks
    that agree, and re-seeds from that fit.  The true estimate is never lost."""
    one = CameraRig([rig[0]])
    k = 30
    uv, vis, conf = _detections(walk, one, k, sigma=1.0)
    truth = walk.positions[k]
    cam = one[0].position
    far = cam + 1.2 * (truth - cam)
    plain = MonocularReseeder(one, walk.lengths, depth_every=None)
    assert plain.error_px(far, uv, vis) < 3.0
    assert not any(plain.lost(far, uv, vis) for _ in range(6))               # without the depth check
    checked = MonocularReseeder(one, walk.lengths, depth_every=1, depth_checks=2)
    assert [checked.lost(far, uv, vis) for _ in range(2)] == [False, True]
    rot, trans, dirs = checked.pose(far, uv, vis, conf)
    assert np.linalg.norm(trans - truth[0]) < 0.3
    honest = MonocularReseeder(one, walk.lengths, depth_every=1, depth_checks=2)
    assert not any(honest.lost(truth, uv, vis) for _ in range(4))


def test_the_depth_check_weighs_the_detections_by_their_confidence(walk, rig):
    """Keypoints given confidence 0 count as missing in the depth check's search and PnP,
    as they do in the re-seed's: the offsets along the ray are those of the same frame
    with those keypoints taken away, however far off they were detected."""
    one = CameraRig([rig[0]])
    k = 30
    uv, vis, _ = _detections(walk, one, k, sigma=1.0)
    truth = walk.positions[k]
    legs = [1, 2, 3, 4, 5, 6]
    moved = uv.copy()
    moved[:, legs] += [120.0, -80.0]
    conf = np.ones(vis.shape)
    conf[:, legs] = 0.0
    hidden = vis.copy()
    hidden[:, legs] = False

    def offsets(*frame):
        r = MonocularReseeder(one, walk.lengths, depth_every=1, depth_checks=3)
        for _ in range(2):
            r.lost(truth, *frame)
        return np.array(r._offsets)

    weighed, missing = offsets(moved, vis, conf), offsets(uv, hidden, None)
    assert weighed.shape == (2,) and np.allclose(weighed, missing, atol=1e-6), (weighed, missing)
    assert not np.allclose(offsets(moved, vis, None), missing, atol=1e-3)   # counted, they move the fit
