"""Synthetic detections, keypoint files, COCO import, and the robust keypoint likelihood."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from scipy.special import logsumexp

from observations import coco
from observations.camera import CameraRig
from observations.keypoints import (
    DetectorNoise,
    KeypointLikelihood,
    Keypoints2D,
    coco_sigma_px,
    simulate,
)

# A standing person at the origin facing +z (Y up), so the person's left is +x.
POSE = np.array([
    [0.00, 0.95, 0.00],                                              # pelvis
    [0.10, 0.95, 0.00], [0.11, 0.52, 0.03], [0.12, 0.08, -0.02],     # left leg
    [-0.10, 0.95, 0.00], [-0.11, 0.52, 0.03], [-0.12, 0.08, -0.02],  # right leg
    [0.00, 1.45, 0.00], [0.00, 1.70, 0.02],                          # neck, head
    [0.18, 1.43, 0.00], [0.22, 1.15, 0.02], [0.24, 0.90, 0.08],      # left arm
    [-0.18, 1.43, 0.00], [-0.22, 1.15, 0.02], [-0.24, 0.90, 0.08],   # right arm
])


@pytest.fixture(scope="module")
def rig() -> CameraRig:
    return CameraRig.default(4)


def _walk(T: int, rng: np.random.Generator) -> np.ndarray:
    """A pose wandering slowly inside the fully covered part of the default rig."""
    offsets = np.cumsum(rng.normal(0, 0.01, (T, 1, 3)), axis=0) * [1, 0, 1]
    return POSE + np.clip(offsets, -0.8, 0.8)


def _reference_loglik(rig, joints, uv, weight, sigma, eps):
    """Straight from the formula, in double precision, through the public projection."""
    pred = rig.project(joints).transpose(1, 0, 2, 3)  # (N, C, J, 2)
    d2 = ((pred - uv) ** 2).sum(-1)
    gauss = np.log1p(-eps) - np.log(2 * np.pi * sigma**2) - d2 / (2 * sigma**2)
    floor = np.log(eps) - np.log(rig.image_areas)[None, :, None]
    gauss = np.where(np.isnan(gauss), -np.inf, gauss)
    terms = logsumexp(np.stack(np.broadcast_arrays(gauss, floor)), axis=0)
    return (terms * weight).sum(axis=(1, 2))


# -- constants ------------------------------------------------------------------------


def test_tables_agree_with_the_body_model():
    body = pytest.importorskip("tracker.body")
    assert coco.JOINT_NAMES == body.JOINTS
    assert coco.LEFT_RIGHT_PAIRS == body.LEFT_RIGHT_JOINTS
    assert coco.SIGMAS_15.shape == (15,)
    # Joints that are COCO keypoints carry COCO's sigma.
    for j, name in enumerate(coco.JOINT_NAMES):
        side = {"l": "left_", "r": "right_"}.get(name[0], "")
        coco_name = side + name[1:] if side else None
        if coco_name in coco.COCO17_NAMES:
            assert coco.SIGMAS_15[j] == coco.COCO_SIGMAS[coco.COCO17_NAMES.index(coco_name)]


def test_observations_does_not_import_tracker_or_priors():
    code = ("import sys, observations; "
            "bad = [m for m in sys.modules if m.split('.')[0] in ('tracker', 'priors')]; "
            "assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True)


# -- simulation -----------------------------------------------------------------------


def test_simulated_noise_has_the_configured_per_joint_std(rig):
    rng = np.random.default_rng(10)
    sigma = coco_sigma_px(60.0)
    positions = _walk(600, rng)
    kp = simulate(positions, rig, DetectorNoise(sigma, 0.0, 0.0, 0.0), rng)
    true_uv = rig.project(positions)
    assert kp.visible.all()
    resid = (kp.uv - true_uv).transpose(2, 0, 1, 3).reshape(15, -1)  # (J, C*T*2)
    std = resid.std(axis=1)
    np.testing.assert_allclose(std, sigma, rtol=0.05)
    assert np.all(np.abs(resid.mean(axis=1)) < 4 * sigma / np.sqrt(resid.shape[1]))  # unbiased
    assert std[11] < std[9] < std[1]  # wrist < shoulder < hip, as in COCO's table


def test_dropout_outlier_and_swap_rates(rig):
    rng = np.random.default_rng(11)
    positions = _walk(800, rng)
    noise = DetectorNoise(1.0, dropout_rate=0.1, outlier_rate=0.08, swap_rate=0.15)
    kp = simulate(positions, rig, noise, rng)
    true_uv = rig.project(positions)
    n = kp.visible.size
    tol = 4 * np.sqrt(0.1 * 0.9 / n)
    # Every joint projects well inside every image, so only dropout hides one ...
    assert abs((~kp.visible).mean() - 0.1) < tol
    # ... outliers are a fraction of the visible detections, spread over the image ...
    vis = kp.visible
    assert abs(kp.outlier[vis].mean() - 0.08) < 4 * np.sqrt(0.08 * 0.92 / vis.sum())
    far = np.linalg.norm(kp.uv - true_uv, axis=-1)
    assert np.all(far[vis & ~kp.outlier & ~kp.swapped] < 8.0)
    out_uv = kp.uv[kp.outlier]
    np.testing.assert_allclose(out_uv.mean(axis=0), [500, 500], atol=20)
    np.testing.assert_allclose(out_uv.std(axis=0), 1000 / np.sqrt(12), rtol=0.05)
    # ... and a swap exchanges a whole limb pair: the left knee's label at the right knee.
    legs_swapped = kp.swapped[..., 2] | kp.swapped[..., 5]
    sw = kp.swapped[..., 2] & ~kp.outlier[..., 2]
    assert np.all(np.linalg.norm(kp.uv[..., 2, :][sw] - true_uv[..., 5, :][sw], axis=-1) < 8.0)
    sw_right = kp.swapped[..., 5] & ~kp.outlier[..., 5]
    assert sw_right.sum() > 100
    assert np.all(np.linalg.norm(kp.uv[..., 5, :][sw_right] - true_uv[..., 2, :][sw_right], axis=-1) < 8.0)
    both = kp.visible[..., 2] & kp.visible[..., 5]
    np.testing.assert_array_equal(kp.swapped[..., 2][both], kp.swapped[..., 5][both])  # whole limb pairs
    three = both & kp.visible[..., 3]
    np.testing.assert_array_equal(kp.swapped[..., 2][three], kp.swapped[..., 3][three])
    frames = kp.visible[..., 2] & kp.visible[..., 5]
    assert abs(legs_swapped[frames].mean() - 0.15) < 4 * np.sqrt(0.15 * 0.85 / frames.sum())
    assert not kp.swapped[..., [0, 7, 8]].any()  # pelvis, neck, head have no side


def test_simulation_is_reproducible_from_the_seed(rig):
    positions = _walk(20, np.random.default_rng(0))
    a = simulate(positions, rig, DetectorNoise(), np.random.default_rng(5))
    b = simulate(positions, rig, DetectorNoise(), np.random.default_rng(5))
    c = simulate(positions, rig, DetectorNoise(), np.random.default_rng(6))
    np.testing.assert_array_equal(a.uv, b.uv)
    np.testing.assert_array_equal(a.visible, b.visible)
    assert not np.array_equal(a.uv, c.uv, equal_nan=True)
    assert a.settings == {"source": "simulate", "noise": DetectorNoise().to_dict()}
    with pytest.raises(ValueError, match="Generator"):
        simulate(positions, rig, DetectorNoise(), 5)


def test_points_outside_the_image_or_behind_a_camera_are_not_visible(rig):
    cam = rig[0]
    # Stand the person just behind camera 0 (looking away from it) and far to one side.
    behind = POSE - POSE[0] + cam.position - 1.0 * cam.R[2] * [1, 0, 1] + [0, -1.5, 0]
    aside = POSE + 40.0 * cam.R[0]
    kp = simulate(np.stack([behind, aside]), rig, DetectorNoise(1.0, 0.0, 0.0, 0.0), np.random.default_rng(0))
    assert not kp.visible[0, 0].any()
    assert not kp.visible[0, 1].any()
    assert np.isnan(kp.uv[0]).all()
    # A person half out of view: only the joints inside the image are seen.
    cut = POSE + [0.0, 2.0, 0.0]
    uv = rig.project(cut)
    inside = rig.in_image(uv)
    kp = simulate(cut[None], rig, DetectorNoise(0.01, 0.0, 0.0, 0.0), np.random.default_rng(0))
    assert 0 < inside.sum() < inside.size
    np.testing.assert_array_equal(kp.visible[:, 0], inside)


def test_detector_noise_rejects_bad_settings():
    with pytest.raises(ValueError, match="dropout_rate"):
        DetectorNoise(dropout_rate=1.5)
    with pytest.raises(ValueError, match="sigma_px"):
        DetectorNoise(sigma_px=[1.0, 2.0])
    with pytest.raises(ValueError, match="sigma_px"):
        DetectorNoise(sigma_px=-1.0)
    assert DetectorNoise.from_dict(DetectorNoise(2.0, 0.1, 0.2, 0.3).to_dict()) == DetectorNoise(2.0, 0.1, 0.2, 0.3)


# -- files ----------------------------------------------------------------------------


def test_keypoints_npz_round_trip_is_exact(tmp_path, rig):
    rng = np.random.default_rng(12)
    kp = simulate(_walk(30, rng), rig, DetectorNoise(), rng)
    back = Keypoints2D.load(kp.save(tmp_path / "kp.npz"))
    np.testing.assert_array_equal(back.uv, kp.uv)  # NaNs included
    for name in ("visible", "outlier", "swapped"):
        np.testing.assert_array_equal(getattr(back, name), getattr(kp, name))
    assert back.confidence is None and back.settings == kp.settings and back.camera_names == rig.names
    conf = rng.uniform(0, 1, kp.visible.shape)
    real = Keypoints2D(kp.uv, kp.visible, conf, {"source": "x"}, None)
    back = Keypoints2D.load(real.save(tmp_path / "real.npz"))
    np.testing.assert_array_equal(back.confidence, conf)
    assert back.outlier is None and back.camera_names is None


def test_keypoints_files_and_arrays_are_checked(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.npz"):
        Keypoints2D.load(tmp_path / "nope.npz")
    np.savez(tmp_path / "bad.npz", uv=np.zeros((1, 2, 15, 2)))
    with pytest.raises(ValueError, match=r"bad\.npz: missing array 'visible'"):
        Keypoints2D.load(tmp_path / "bad.npz")
    np.savez(tmp_path / "shape.npz", uv=np.zeros((1, 2, 15, 2)), visible=np.ones((1, 3, 15), bool))
    with pytest.raises(ValueError, match=r"shape\.npz: visible: expected shape \(1, 2, 15\)"):
        Keypoints2D.load(tmp_path / "shape.npz")
    uv = np.zeros((1, 2, 15, 2))
    uv[0, 1, 3] = [np.nan, 1.0]
    uv[0, 0, 4] = [np.inf, 1.0]
    kp = Keypoints2D(uv, np.ones((1, 2, 15), bool))
    assert not kp.visible[0, 1, 3] and not kp.visible[0, 0, 4] and kp.visible.sum() == 28


def _coco_person(rng, score=None, drop=()):
    xy = rng.uniform(100, 900, (17, 2))
    conf = rng.uniform(0.3, 1.0, 17)
    conf[list(drop)] = 0.0
    kps = np.concatenate([xy, conf[:, None]], axis=1)
    kps[list(drop), :2] = 0.0  # OpenPose and MMPose write zeros for missing keypoints
    item = {"keypoints": kps.ravel().tolist(), "category_id": 1}
    if score is not None:
        item["score"] = score
    return item, xy, conf


def test_coco_results_json_imports_correctly(tmp_path):
    rng = np.random.default_rng(13)
    p0, xy0, c0 = _coco_person(rng, score=0.9, drop=(0, 3, 12))
    decoy, _, _ = _coco_person(rng, score=0.4)
    p1, xy1, c1 = _coco_person(rng, score=0.8)
    cam0 = [dict(p0, image_id=10), dict(decoy, image_id=10), dict(p1, image_id=12)]
    q0, xq, cq = _coco_person(rng, score=0.7)
    cam1 = [dict(q0, image_id=11)]
    (tmp_path / "cam0.json").write_text(json.dumps(cam0))
    (tmp_path / "cam1.json").write_text(json.dumps(cam1))
    kp = Keypoints2D.from_coco([tmp_path / "cam0.json", tmp_path / "cam1.json"])
    assert (kp.n_cameras, kp.n_frames, kp.n_joints) == (2, 3, 15)
    assert kp.camera_names == ("cam0", "cam1") and kp.settings["first_frame"] == 10
    # Frame 0 of camera 0 is the higher-scoring person, mapped to the 15 joints.
    np.testing.assert_array_equal(kp.uv[0, 0, 1], xy0[11])  # lhip = left_hip
    np.testing.assert_array_equal(kp.uv[0, 0, 14], xy0[10])  # rwrist = right_wrist
    np.testing.assert_array_equal(kp.uv[0, 0, 9], xy0[5])  # lshoulder
    np.testing.assert_allclose(kp.uv[0, 0, 7], 0.5 * (xy0[5] + xy0[6]))  # neck
    assert kp.confidence[0, 0, 7] == min(c0[5], c0[6])
    # right_hip (12) is missing: rhip and the pelvis are not seen.
    assert not kp.visible[0, 0, 4] and not kp.visible[0, 0, 0] and np.isnan(kp.uv[0, 0, 0]).all()
    # Head: confidence-weighted mean of the seen face points (nose and left ear missing).
    face = [1, 2, 4]
    np.testing.assert_allclose(kp.uv[0, 0, 8], (c0[face, None] * xy0[face]).sum(0) / c0[face].sum())
    np.testing.assert_allclose(kp.confidence[0, 0, 8], c0[face].mean())
    # Frames without a detection are invisible in that camera.
    assert not kp.visible[0, 1].any() and kp.visible[0, 2].all()
    assert not kp.visible[1, 0].any() and kp.visible[1, 1].all() and not kp.visible[1, 2].any()
    np.testing.assert_allclose(kp.uv[1, 1, 0], 0.5 * (xq[11] + xq[12]))
    assert kp.confidence[1, 1, 0] == min(cq[11], cq[12])


def test_coco_dataset_and_mmpose_layouts(tmp_path):
    rng = np.random.default_rng(14)
    item, xy, _ = _coco_person(rng)
    kps = np.asarray(item["keypoints"]).reshape(17, 3)
    kps[:, 2] = 2
    kps[15, 2] = 0  # left ankle not labelled
    (tmp_path / "gt.json").write_text(json.dumps(
        {"images": [{"id": 3}], "annotations": [{"image_id": 3, "keypoints": kps.ravel().tolist()}]}))
    kp = Keypoints2D.from_coco([tmp_path / "gt.json"])
    assert kp.n_frames == 1 and not kp.visible[0, 0, 3] and kp.visible[0, 0].sum() == 14
    np.testing.assert_array_equal(kp.confidence[0, 0][kp.visible[0, 0]], 1.0)

    scores = rng.uniform(0.5, 1.0, 17)
    mm = {"meta_info": {}, "instance_info": [
        {"frame_id": 1, "instances": [{"keypoints": xy.tolist(), "keypoint_scores": scores.tolist(), "bbox_score": 0.9}]},
        {"frame_id": 2, "instances": []},
    ]}
    (tmp_path / "mm.json").write_text(json.dumps(mm))
    kp = Keypoints2D.from_coco([tmp_path / "mm.json"], n_frames=3)
    assert kp.n_frames == 3 and kp.visible[0, 0].all() and not kp.visible[0, 1:].any()
    np.testing.assert_array_equal(kp.uv[0, 0, 3], xy[15])
    np.testing.assert_array_equal(kp.confidence[0, 0, 3], scores[15])


def test_malformed_coco_json_names_the_field(tmp_path):
    rng = np.random.default_rng(15)
    item, _, _ = _coco_person(rng)

    def load(data, name="bad.json"):
        (tmp_path / name).write_text(json.dumps(data) if not isinstance(data, str) else data)
        return Keypoints2D.from_coco([tmp_path / name])

    with pytest.raises(ValueError, match=r"bad\.json: \[1\]\.keypoints: expected a list of 51 numbers, got 48"):
        load([dict(item, image_id=0), dict(item, image_id=1, keypoints=item["keypoints"][:48])])
    with pytest.raises(ValueError, match=r"\[0\]: missing field 'image_id'"):
        load([item])
    with pytest.raises(ValueError, match=r"\[0\]\.image_id: expected an integer"):
        load([dict(item, image_id="frame1")])
    with pytest.raises(ValueError, match=r"instance_info\[0\]\.instances\[0\]: missing field 'keypoint_scores'"):
        load({"instance_info": [{"frame_id": 0, "instances": [{"keypoints": [[0, 0]] * 17}]}]})
    with pytest.raises(ValueError, match="not a COCO keypoint file"):
        load({"people": []})
    with pytest.raises(ValueError, match=r"bad\.json: not valid JSON \(line 1"):
        load("[{")
    with pytest.raises(FileNotFoundError, match="absent.json"):
        Keypoints2D.from_coco([tmp_path / "absent.json"])


# -- likelihood -----------------------------------------------------------------------


def test_loglik_matches_the_formula_in_both_precisions(rig):
    rng = np.random.default_rng(20)
    kp = simulate(POSE[None], rig, DetectorNoise(), rng)
    uv, vis, _ = kp.frame(0)
    vis = vis.copy()
    vis[1, 3] = False
    joints = POSE + rng.normal(0, 0.03, (200, 15, 3))
    joints[0, 0] = rig[2].position - 0.3 * rig[2].R[2]  # a joint behind camera 2
    sigma = coco_sigma_px(50.0)
    weight = (vis & np.isfinite(uv).all(-1)).astype(float)
    ref = _reference_loglik(rig, joints, np.nan_to_num(uv), weight, sigma, 0.05)
    for dtype, tol in (("float64", 1e-9), ("float32", 2e-3)):
        lik = KeypointLikelihood(rig, sigma, 0.05, dtype=dtype)
        ll = lik.log_likelihood(joints, uv, vis)
        assert ll.shape == (200,) and ll.dtype == np.float64
        np.testing.assert_allclose(ll, ref, rtol=1e-6 if dtype == "float64" else 1e-5, atol=tol)
        np.testing.assert_allclose(lik.per_keypoint(joints, uv, vis).sum(axis=(1, 2)), ref, rtol=1e-5, atol=tol)
    # The joint behind camera 2 meets only the uniform term there.
    terms = KeypointLikelihood(rig, sigma, 0.05, dtype="float64").per_keypoint(joints[:1], uv, vis)
    assert terms[0, 2, 0] == pytest.approx(np.log(0.05 / 1e6))


def test_loglik_peaks_at_the_true_pose_and_falls_with_perturbation(rig):
    rng = np.random.default_rng(21)
    uv = rig.project(POSE)  # noise-free detections
    vis = np.ones((4, 15), bool)
    lik = KeypointLikelihood(rig)
    direction = rng.normal(0, 1, (15, 3))
    direction /= np.linalg.norm(direction)
    scales = np.array([0.0, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1])
    ll = lik.log_likelihood(POSE + scales[:, None, None] * direction, uv, vis)
    assert np.all(np.diff(ll) < 0)
    # Random perturbations of growing size: never better than the truth, worse on average.
    for scale in (0.005, 0.02, 0.08):
        perturbed = lik.log_likelihood(POSE + rng.normal(0, scale, (300, 15, 3)), uv, vis)
        assert perturbed.max() < ll[0]
    means = [lik.log_likelihood(POSE + rng.normal(0, s, (300, 15, 3)), uv, vis).mean() for s in (0.005, 0.02, 0.08)]
    assert means[0] > means[1] > means[2]
    # With noisy detections, the truth still beats poses a few centimetres away.
    kp = simulate(POSE[None], rig, DetectorNoise(dropout_rate=0, outlier_rate=0, swap_rate=0), rng)
    noisy_uv, noisy_vis, _ = kp.frame(0)
    truth = lik.log_likelihood(POSE[None], noisy_uv, noisy_vis)[0]
    assert np.all(lik.log_likelihood(POSE + rng.normal(0, 0.03, (100, 15, 3)), noisy_uv, noisy_vis) < truth)


def test_invisible_keypoints_do_not_change_the_loglik(rig):
    rng = np.random.default_rng(22)
    uv = rig.project(POSE) + rng.normal(0, 2, (4, 15, 2))
    vis = rng.random((4, 15)) > 0.3
    joints = POSE + rng.normal(0, 0.03, (50, 15, 3))
    lik = KeypointLikelihood(rig)
    base = lik.log_likelihood(joints, uv, vis)
    for garbage in (np.nan, np.inf, 1e9, -3.0):
        changed = uv.copy()
        changed[~vis] = garbage
        np.testing.assert_array_equal(lik.log_likelihood(joints, changed, vis), base)
    # NaN pixels count as not visible even when flagged visible.
    nan_uv = uv.copy()
    nan_uv[~vis] = np.nan
    np.testing.assert_array_equal(lik.log_likelihood(joints, nan_uv, np.ones((4, 15), bool)), base)
    # Confidence 0 is the same as invisible; confidence scales a term.
    np.testing.assert_array_equal(lik.log_likelihood(joints, uv, np.ones((4, 15), bool), vis.astype(float)), base)
    half = lik.per_keypoint(joints, uv, vis, np.full((4, 15), 0.5))
    np.testing.assert_allclose(half, 0.5 * lik.per_keypoint(joints, uv, vis), rtol=1e-12)
    # A subset of joints gives exactly the full result's columns.
    full = lik.per_keypoint(joints, uv, vis)
    for sel in ([8], [2, 3, 5], [14, 0]):
        np.testing.assert_array_equal(lik.per_keypoint(joints, uv, vis, select=sel), full[:, :, sel])


def test_one_wild_outlier_changes_the_loglik_by_a_bounded_amount(rig):
    rng = np.random.default_rng(23)
    uv = rig.project(POSE) + rng.normal(0, 2, (4, 15, 2))
    vis = np.ones((4, 15), bool)
    joints = POSE + rng.normal(0, 0.05, (400, 15, 3))
    lik = KeypointLikelihood(rig, outlier_rate=0.05)
    low, high = lik.bounds()
    base = lik.log_likelihood(joints, uv, vis)
    for c, j, where in ((0, 11, (1e7, -1e7)), (2, 8, (999.0, 0.0)), (3, 3, (0.0, 500.0))):
        wild = uv.copy()
        wild[c, j] = where
        delta = lik.log_likelihood(joints, wild, vis) - base
        bound = high[c, j] - low[c, j]
        assert np.all(np.abs(delta) <= bound + 1e-3)
        assert np.abs(delta).max() > 0.5 * bound  # the bound is nearly reached: it is tight
    # A pure Gaussian would have been moved without bound.
    d2 = ((rig.project(joints)[0, :, 11] - [1e7, -1e7]) ** 2).sum(-1)
    assert d2.min() / (2 * lik.sigma_px[11] ** 2) > 1e12


def test_all_invisible_gives_a_constant_finite_loglik(rig):
    lik = KeypointLikelihood(rig)
    joints = POSE + np.random.default_rng(24).normal(0, 0.1, (30, 15, 3))
    nan_uv = np.full((4, 15, 2), np.nan)
    for uv, vis in ((nan_uv, np.ones((4, 15), bool)), (np.zeros((4, 15, 2)), np.zeros((4, 15), bool))):
        ll = lik.log_likelihood(joints, uv, vis, temperature=3.0)
        np.testing.assert_array_equal(ll, np.zeros(30))
    ll = lik.log_likelihood(joints, np.zeros((4, 15, 2)), np.ones((4, 15), bool), confidence=np.full((4, 15), np.nan))
    np.testing.assert_array_equal(ll, np.zeros(30))


def test_temperature_divides_the_loglik(rig):
    uv = rig.project(POSE)
    vis = np.ones((4, 15), bool)
    joints = POSE + np.random.default_rng(25).normal(0, 0.02, (20, 15, 3))
    lik = KeypointLikelihood(rig)
    ll = lik.log_likelihood(joints, uv, vis)
    np.testing.assert_allclose(lik.log_likelihood(joints, uv, vis, temperature=4.0), ll / 4.0, rtol=1e-12)
    with pytest.raises(ValueError, match="temperature"):
        lik.log_likelihood(joints, uv, vis, temperature=0.0)


def test_loglik_rejects_bad_input(rig):
    lik = KeypointLikelihood(rig)
    joints = POSE[None].repeat(3, axis=0)
    uv = rig.project(POSE)
    vis = np.ones((4, 15), bool)
    with pytest.raises(ValueError, match=r"uv: expected shape \(4, 15, 2\) for a 4-camera rig"):
        lik.log_likelihood(joints, uv[:3], vis[:3])
    with pytest.raises(ValueError, match=r"visible: expected shape \(4, 15\)"):
        lik.log_likelihood(joints, uv, vis[:, :14])
    with pytest.raises(ValueError, match=r"joints: expected shape \(N, J, 3\)"):
        lik.log_likelihood(POSE, uv, vis)
    bad = joints.copy()
    bad[1, 2, 0] = np.nan
    with pytest.raises(ValueError, match="joints: NaN"):
        lik.log_likelihood(bad, uv, vis)
    with pytest.raises(ValueError, match="confidence"):
        lik.log_likelihood(joints, uv, vis, confidence=-np.ones((4, 15)))
    with pytest.raises(ValueError, match="outlier_rate"):
        KeypointLikelihood(rig, outlier_rate=0.0)
    with pytest.raises(ValueError, match="dtype"):
        KeypointLikelihood(rig, dtype="float16")


def test_particle_count_and_blocking_do_not_change_the_result(rig):
    uv = rig.project(POSE)
    vis = np.ones((4, 15), bool)
    lik = KeypointLikelihood(rig)
    rng = np.random.default_rng(26)
    big = POSE + rng.normal(0, 0.02, (64, 15, 3))
    full = lik.log_likelihood(big, uv, vis)
    np.testing.assert_allclose(lik.log_likelihood(big[:5], uv, vis), full[:5], rtol=1e-6)
    np.testing.assert_allclose(lik.log_likelihood(big, uv, vis), full, rtol=0)
    lik.chunk = 10  # blocks of particles, with a remainder of 4
    np.testing.assert_allclose(lik.log_likelihood(big, uv, vis), full, rtol=1e-6)


def test_a_pose_far_off_a_distorting_camera_scores_without_overflow():
    """A joint far off a camera's axis lands where the lens polynomial has blown up, ~1e28
    px away; the squared residual would overflow single precision.  It scores as any
    far-off joint does, quietly."""
    import warnings

    from observations.camera import Camera

    K = [[1000.0, 0.0, 500.0], [0.0, 1000.0, 500.0], [0.0, 0.0, 1.0]]
    dist = [0.1, 0.01, 0.0, 0.0, 0.001]
    rig = CameraRig([Camera(K, np.eye(3), np.zeros(3), dist=dist, name="a"),
                     Camera(K, np.eye(3), [0.0, 0.0, 3.0], dist=dist, name="b")])
    lik = KeypointLikelihood(rig, 5.0, 0.05)
    joints = np.zeros((2, 15, 3))
    joints[:, :, 2] = 1.0
    joints[0, :, 0] = 1e4                    # x / z = 1e4: the polynomial gives ~1e28 px
    joints[1, :, 0] = 10.0                   # x / z = 10: far off too, finite squares
    uv = np.full((2, 15, 2), 500.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ll = lik.log_likelihood(joints, uv, np.ones((2, 15), bool))
    assert np.all(np.isfinite(ll)) and ll[0] == pytest.approx(ll[1], abs=1e-6)
