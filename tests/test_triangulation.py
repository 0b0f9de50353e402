"""Robust multi-view triangulation: exactness, robustness to outliers, weighting, inputs."""
from __future__ import annotations

import numpy as np
import pytest

from observations.camera import Camera, CameraRig
from observations.triangulation import (
    Triangulation,
    _Params,
    _refine,
    reprojection_error,
    triangulate,
    undistort_normalised,
)


@pytest.fixture(scope="module")
def rig() -> CameraRig:
    return CameraRig.covering(3.0, n=4, min_views=2)


@pytest.fixture(scope="module")
def distorted_rig() -> CameraRig:
    """Four cameras with strong, different radial and tangential distortion; two skewed."""
    base = CameraRig.default(4, radius=5.5, distortion=False)
    dists = [
        (-0.32, 0.12, 0.002, -0.0015, -0.01),
        (0.08, -0.02, -0.001, 0.002, 0.0),
        (-0.25, 0.05, 0.0, 0.0, 0.01),
        (-0.10, 0.0, 0.003, 0.003, 0.0),
    ]
    cams = []
    for k, (cam, dist) in enumerate(zip(base, dists)):
        K = cam.K.copy()
        K[0, 1] = 3.0 * (k % 2)  # skew on cameras 1 and 3
        K[1, 1] *= 1.02
        cams.append(Camera(K, cam.R, cam.t, dist=dist, size=cam.size, name=cam.name))
    return CameraRig(cams)


@pytest.fixture(scope="module")
def motion(walk_and_wave) -> np.ndarray:
    """A walk (centred on the origin) then a wave: (240, 15, 3) metres."""
    walk, wave = (p.positions.copy() for p in walk_and_wave)
    walk -= [walk[:, 0, 0].mean(), 0.0, walk[:, 0, 2].mean()]
    return np.concatenate([walk, wave])


def _observe(rig: CameraRig, points: np.ndarray):
    """Noise-free detections (C, ..., J, 2) and where they exist (in front, inside the image)."""
    uv, valid = rig.project(points, return_mask=True)
    visible = valid & rig.in_image(uv)
    uv[~visible] = np.nan
    return uv, visible


def _corrupt(uv: np.ndarray, rng: np.random.Generator, sigma=5.0, rate=0.2, shift=200.0):
    """Gaussian pixel noise plus a fraction ``rate`` of detections moved ``shift`` px."""
    noisy = uv + rng.normal(0.0, sigma, uv.shape)
    outlier = rng.random(uv.shape[:-1]) < rate
    angle = rng.uniform(0.0, 2.0 * np.pi, uv.shape[:-1])
    bad = noisy + shift * np.stack([np.cos(angle), np.sin(angle)], axis=-1) * outlier[..., None]
    return noisy, bad, outlier


def _error_m(result: Triangulation, truth: np.ndarray) -> np.ndarray:
    return np.linalg.norm(result.points - truth, axis=-1)


# -- exactness --------------------------------------------------------------------------


@pytest.mark.parametrize("which", ["rig", "distorted_rig"])
def test_noise_free_detections_are_recovered_exactly(request, motion, which):
    cams = request.getfixturevalue(which)
    uv, visible = _observe(cams, motion)
    seen = visible.sum(0)
    assert (seen >= 2).mean() > 0.95  # the test is about something
    res = triangulate(cams, uv, visible)
    assert res.points.shape == motion.shape
    assert res.inliers.shape == visible.shape and res.inliers.dtype == bool
    np.testing.assert_array_equal(res.valid, seen >= 2)
    assert np.nanmax(_error_m(res, motion)) < 1e-4
    np.testing.assert_array_equal(res.inliers, visible & (seen >= 2))
    np.testing.assert_array_equal(res.n_views, np.where(seen >= 2, seen, 0))
    assert np.nanmax(res.error_px) < 1e-6
    # the linear estimate alone is exact too (undistortion is), if less so
    lin = triangulate(cams, uv, visible, refine=False)
    assert np.nanmax(_error_m(lin, motion)) < 1e-4


def test_undistort_normalised_inverts_the_projection(distorted_rig, motion):
    for cam in distorted_rig:
        uv, valid = cam.project(motion, return_mask=True)
        inside = valid & cam.in_image(uv)
        xc = cam.to_camera(motion)
        expected = xc[..., :2] / xc[..., 2:]
        xy = undistort_normalised(cam, uv)
        assert xy.shape == uv.shape
        assert np.abs(xy - expected)[inside].max() < 1e-9
    bad = np.array([[np.nan, 3.0], [500.0, 500.0], [np.inf, 0.0]])
    out = undistort_normalised(distorted_rig[0], bad)
    assert np.isnan(out[[0, 2]]).all() and np.isfinite(out[1]).all()


def test_gauss_newton_converges_through_distortion(distorted_rig, motion):
    """From 5 cm off, the refinement reaches the true joints (analytic Jacobians work)."""
    uv, visible = _observe(distorted_rig, motion[:30])
    C = len(distorted_rig)
    keep = visible.reshape(C, -1).sum(0) >= 2
    truth = motion[:30].reshape(-1, 3)[keep]
    start = truth + np.random.default_rng(3).normal(0.0, 0.05, truth.shape)
    obs = uv.reshape(C, -1, 2)[:, keep]
    w = visible.reshape(C, -1)[:, keep].astype(float)
    X = _refine(_Params(distorted_rig), start, obs, w)
    assert np.abs(X - truth).max() < 1e-6


def test_refinement_lowers_the_weighted_pixel_error(rig, motion):
    rng = np.random.default_rng(4)
    uv, visible = _observe(rig, motion[:60])
    noisy, _, _ = _corrupt(uv, rng)
    conf = rng.uniform(0.2, 1.0, visible.shape)
    lin = triangulate(rig, noisy, visible, conf, refine=False)
    ref = triangulate(rig, noisy, visible, conf)
    np.testing.assert_array_equal(lin.inliers, ref.inliers)

    def cost(res):
        err = reprojection_error(rig, res.points, noisy, res.inliers)
        return np.nansum(conf * err**2, axis=0)

    assert np.all(cost(ref) <= cost(lin) * (1 + 1e-9) + 1e-9)
    assert cost(ref).sum() < cost(lin).sum()


# -- robustness -------------------------------------------------------------------------


def test_ransac_rejects_gross_outliers(rig, motion):
    rng = np.random.default_rng(7)
    truth = motion[:120]
    uv, visible = _observe(rig, truth)
    noisy, bad, outlier = _corrupt(uv, rng)
    outlier &= visible
    clean = visible & ~outlier

    floor = _error_m(triangulate(rig, noisy, visible), truth)  # noise only
    robust_res = triangulate(rig, bad, visible)
    robust = _error_m(robust_res, truth)
    plain = _error_m(triangulate(rig, bad, visible, threshold_px=np.inf, refine=False), truth)

    # near the noise floor (a few cm at 5 px from 6 m), the plain DLT far from it
    assert np.nanmedian(robust) < 1.3 * np.nanmedian(floor)
    assert np.nanmedian(plain) > 4.0 * np.nanmedian(robust)
    assert np.nanpercentile(plain, 90) > 5.0 * np.nanpercentile(robust, 90)
    # with three or more clean views (noise well within the threshold) the consensus is
    # unambiguous; with two, a pair of displaced views that happen to agree can win a tie
    close = clean & (reprojection_error(rig, truth, noisy, visible) < 10.0)
    safe = close.sum(0) >= 3
    assert safe.mean() > 0.5
    assert robust_res.valid[safe].all()
    assert np.nanmean(robust[safe]) < 1.25 * np.nanmean(floor[safe])
    # ... and no displaced detection is used there, while almost every clean one is
    assert not robust_res.inliers[outlier & safe].any()
    assert robust_res.inliers[clean & safe].mean() > 0.97
    # over all points, few outliers slip in (two displaced views may agree by chance)
    assert robust_res.inliers[outlier].mean() < 0.1
    # error_px is the mean over the inliers, which are all within the threshold
    assert np.nanmax(robust_res.error_px) < 15.0


def test_per_joint_thresholds(rig, motion):
    rng = np.random.default_rng(8)
    uv, visible = _observe(rig, motion[:40])
    noisy, _, _ = _corrupt(uv, rng, rate=0.0)
    thr = np.full(15, 15.0)
    thr[8] = 1e-3  # no pair of noisy views agrees to a thousandth of a pixel
    res = triangulate(rig, noisy, visible, threshold_px=thr)
    assert res.valid[:, 8].mean() < 0.05
    assert res.valid[:, np.arange(15) != 8].mean() > 0.95


def test_candidates_behind_the_cameras_are_rejected():
    """Two side-by-side cameras: rays that meet behind them give no point."""
    K = np.array([[1000.0, 0.0, 500.0], [0.0, 1000.0, 500.0], [0.0, 0.0, 1.0]])
    cams = [Camera(K, np.eye(3), [-x, 0.0, 0.0], name=f"c{i}") for i, x in enumerate((-0.25, 0.25))]
    stereo = CameraRig(cams)
    front, behind = np.array([0.1, 0.2, 5.0]), np.array([0.1, 0.2, -5.0])
    uv = np.empty((2, 2, 2))
    for c, cam in enumerate(cams):
        for j, p in enumerate((front, behind)):
            xc = cam.to_camera(p)
            uv[c, j] = K[:2, :2] @ (xc[:2] / xc[2]) + K[:2, 2]  # pinhole image, whatever the side
    assert stereo.in_image(uv).all()
    res = triangulate(stereo, uv, np.ones((2, 2), dtype=bool))
    assert np.abs(res.points[0] - front).max() < 1e-9
    assert np.isnan(res.points[1]).all() and res.n_views[1] == 0 and not res.inliers[:, 1].any()


# -- visibility and shapes --------------------------------------------------------------


def test_invisible_and_nan_keypoints_are_ignored(rig, motion):
    truth = motion[50]
    uv, visible = _observe(rig, truth)
    assert visible.all()
    uv, visible = uv.copy(), visible.copy()
    visible[0, 3] = False
    uv[0, 3] = (5000.0, -3000.0)  # garbage behind visible=False
    uv[1, 4] = np.nan  # NaN although marked visible
    visible[1:, 5] = False  # joint 5 seen by camera 0 only
    visible[:, 6] = False  # joint 6 seen by none
    res = triangulate(rig, uv, visible)
    ok = np.ones(15, dtype=bool)
    ok[[5, 6]] = False
    np.testing.assert_array_equal(res.valid, ok)
    assert np.abs(res.points[ok] - truth[ok]).max() < 1e-4
    assert not res.inliers[0, 3] and not res.inliers[1, 4]
    assert res.n_views[3] == 3 and res.n_views[4] == 3
    for j in (5, 6):
        assert np.isnan(res.points[j]).all() and np.isnan(res.error_px[j])
        assert res.n_views[j] == 0 and not res.inliers[:, j].any()


def test_single_frames_agree_with_the_sequence(rig, motion):
    rng = np.random.default_rng(9)
    truth = motion[100:130]
    uv, visible = _observe(rig, truth)
    _, bad, _ = _corrupt(uv, rng)
    conf = rng.uniform(0.3, 1.0, visible.shape)
    seq = triangulate(rig, bad, visible, conf)
    T, J = truth.shape[:2]
    assert seq.points.shape == (T, J, 3) and seq.inliers.shape == (4, T, J)
    assert seq.n_views.shape == (T, J) and seq.error_px.shape == (T, J) and seq.valid.shape == (T, J)
    for t in (0, 7, 29):
        one = triangulate(rig, bad[:, t], visible[:, t], conf[:, t])
        assert one.points.shape == (J, 3) and one.inliers.shape == (4, J)
        assert one.n_views.shape == (J,) and one.error_px.shape == (J,)
        np.testing.assert_array_equal(one.inliers, seq.inliers[:, t])
        np.testing.assert_array_equal(one.n_views, seq.n_views[t])
        np.testing.assert_allclose(one.points, seq.points[t], atol=1e-8, equal_nan=True)
        np.testing.assert_allclose(one.error_px, seq.error_px[t], atol=1e-6, equal_nan=True)


def test_min_views(rig, motion):
    uv, visible = _observe(rig, motion[0])
    visible = visible.copy()
    visible[2:, 0] = False  # pelvis in two cameras
    assert triangulate(rig, uv, visible).valid[0]
    strict = triangulate(rig, uv, visible, min_views=3)
    assert not strict.valid[0] and strict.valid[1:].all()
    np.testing.assert_array_equal(triangulate(rig, uv, visible, min_views=4).valid, visible.all(0))


# -- confidence -------------------------------------------------------------------------


def test_low_confidence_camera_moves_the_estimate_less(rig, motion):
    truth = motion[:60]
    uv, visible = _observe(rig, truth)
    biased = uv.copy()
    biased[0] += (6.0, -5.0)  # a consistently wrong camera, within the inlier threshold
    full = triangulate(rig, biased, visible, np.ones(visible.shape))
    conf = np.ones(visible.shape)
    conf[0] = 0.1
    low = triangulate(rig, biased, visible, conf)
    np.testing.assert_array_equal(full.inliers, low.inliers)
    used = full.inliers[0] & (full.n_views >= 3)
    assert used.mean() > 0.8  # camera 0 is an inlier almost everywhere
    e_full, e_low = _error_m(full, truth)[used], _error_m(low, truth)[used]
    assert e_low.mean() < 0.3 * e_full.mean()
    assert np.mean(e_low < e_full) > 0.95


def test_confidence_defaults_scale_and_zero(rig, motion):
    rng = np.random.default_rng(11)
    uv, visible = _observe(rig, motion[:20])
    noisy, _, _ = _corrupt(uv, rng, rate=0.0)
    plain = triangulate(rig, noisy, visible)
    ones = triangulate(rig, noisy, visible, np.ones(visible.shape))
    half = triangulate(rig, noisy, visible, np.full(visible.shape, 0.5))
    np.testing.assert_allclose(ones.points, plain.points, atol=1e-12, equal_nan=True)
    np.testing.assert_allclose(half.points, plain.points, atol=1e-8, equal_nan=True)
    # a zero or NaN confidence is the same as not visible
    conf = np.ones(visible.shape)
    conf[1, :, :5] = 0.0
    conf[2, :, 5:8] = np.nan
    hidden = visible.copy()
    hidden[1, :, :5] = False
    hidden[2, :, 5:8] = False
    np.testing.assert_allclose(
        triangulate(rig, noisy, visible, conf).points, triangulate(rig, noisy, hidden).points,
        atol=1e-12, equal_nan=True,
    )


# -- reprojection error -----------------------------------------------------------------


def test_reprojection_error(rig, motion):
    truth = motion[:10]
    uv, visible = _observe(rig, truth)
    err = reprojection_error(rig, truth, uv, visible)
    assert err.shape == visible.shape
    assert np.nanmax(err) < 1e-9
    assert np.isnan(err[~visible]).all()
    moved = uv.copy()
    moved[2, 4, 7] += (3.0, 4.0)
    points = truth.copy()
    points[5, 1] = np.nan
    err = reprojection_error(rig, points, moved, visible)
    assert err[2, 4, 7] == pytest.approx(5.0, abs=1e-9)
    assert np.isnan(err[:, 5, 1]).all()
    one = reprojection_error(rig, truth[3], uv[:, 3], visible[:, 3])
    assert one.shape == (4, 15)


# -- bad input --------------------------------------------------------------------------


def _bad_calls(rig, uv, visible):
    C, J = visible.shape
    three = CameraRig(list(rig)[:3])
    return [
        ("uv", lambda: triangulate(rig, uv[..., 0], visible)),
        ("uv", lambda: triangulate(rig, np.zeros((C, J, 3)), visible)),
        ("uv", lambda: triangulate(rig, uv[None, None], visible)),
        ("visible", lambda: triangulate(rig, uv, visible[:, :-1])),
        ("visible", lambda: triangulate(rig, uv, visible.astype(float) * 0.5)),
        ("confidence", lambda: triangulate(rig, uv, visible, np.ones((C, J + 1)))),
        ("confidence", lambda: triangulate(rig, uv, visible, np.full((C, J), 1.5))),
        ("confidence", lambda: triangulate(rig, uv, visible, np.full((C, J), -0.1))),
        ("rig", lambda: triangulate(three, uv, visible)),
        ("rig", lambda: triangulate(list(rig), uv, visible)),
        ("threshold_px", lambda: triangulate(rig, uv, visible, threshold_px=np.nan)),
        ("threshold_px", lambda: triangulate(rig, uv, visible, threshold_px=np.full(J, np.nan))),
        ("threshold_px", lambda: triangulate(rig, uv, visible, threshold_px=np.ones(J + 1))),
        ("threshold_px", lambda: triangulate(rig, uv, visible, threshold_px=0.0)),
        ("min_views", lambda: triangulate(rig, uv, visible, min_views=1)),
        ("min_views", lambda: triangulate(rig, uv, visible, min_views=5)),
        ("points", lambda: reprojection_error(rig, np.zeros((J, 2)), uv, visible)),
        ("uv", lambda: reprojection_error(rig, np.zeros((J + 1, 3)), uv, visible)),
        ("rig", lambda: reprojection_error(three, np.zeros((J, 3)), uv, visible)),
        ("visible", lambda: reprojection_error(rig, np.zeros((J, 3)), uv, visible[:, :-1])),
        ("uv", lambda: undistort_normalised(rig[0], np.zeros((4, 3)))),
        ("camera", lambda: undistort_normalised(rig, np.zeros((4, 2)))),
    ]


def test_bad_input_errors_name_the_argument(rig, motion):
    uv, visible = _observe(rig, motion[0])
    for name, call in _bad_calls(rig, uv, visible):
        with pytest.raises(ValueError, match=rf"^{name}\b"):
            call()
