"""MPJPE: known offsets, root alignment, consistency of the reductions, bad input."""
import numpy as np
import pytest

from tracker import metrics


def random_poses(rng, t=12, j=15):
    return rng.normal(scale=0.4, size=(t, j, 3)) + np.array([0.0, 1.0, 3.0])


def unit_vectors(rng, shape):
    v = rng.normal(size=shape + (3,))
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def test_constant_shift_of_10_mm():
    rng = np.random.default_rng(0)
    truth = random_poses(rng)
    shift = 0.010 * np.array([3.0, -4.0, 0.0]) / 5.0       # 10 mm, in metres
    est = truth + shift
    assert metrics.mpjpe(est, truth) == pytest.approx(10.0, rel=1e-9)
    assert metrics.mpjpe(est, truth, root_aligned=True) == pytest.approx(0.0, abs=1e-9)
    assert metrics.root_aligned_mpjpe(est, truth) == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(metrics.per_joint_error(est, truth), 10.0, rtol=1e-9)
    np.testing.assert_allclose(metrics.per_frame_error(est, truth), 10.0, rtol=1e-9)
    np.testing.assert_allclose(metrics.per_frame_error(est, truth, root_aligned=True), 0.0,
                               atol=1e-9)


def test_per_joint_offsets_are_recovered():
    """Joint j displaced by j mm in a random direction (per frame): per-joint error j."""
    rng = np.random.default_rng(1)
    truth = random_poses(rng, t=8)
    mm = np.arange(15.0)
    est = truth + 1e-3 * mm[None, :, None] * unit_vectors(rng, (8, 15))
    np.testing.assert_allclose(metrics.per_joint_error(est, truth), mm, atol=1e-9)
    np.testing.assert_allclose(metrics.per_frame_error(est, truth), mm.mean(), atol=1e-9)
    assert metrics.mpjpe(est, truth) == pytest.approx(7.0, abs=1e-9)
    # root-aligned: joint 0 is not moved, so its error is 0 and the others are unchanged
    ra = metrics.per_joint_error(est, truth, root_aligned=True)
    np.testing.assert_allclose(ra, mm, atol=1e-9)


def test_root_aligned_error_of_a_moved_root():
    """Moving only the pelvis by d: absolute error d/J; root-aligned, every other joint is
    off by d, so the mean is d (J - 1) / J."""
    rng = np.random.default_rng(2)
    truth = random_poses(rng, t=5)
    est = truth.copy()
    est[:, 0] += np.array([0.0, 0.03, 0.0])           # 30 mm
    assert metrics.mpjpe(est, truth) == pytest.approx(30.0 / 15, rel=1e-9)
    assert metrics.mpjpe(est, truth, root_aligned=True) == pytest.approx(30.0 * 14 / 15, rel=1e-9)
    ra = metrics.per_joint_error(est, truth, root_aligned=True)
    assert ra[0] == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(ra[1:], 30.0, rtol=1e-9)


def test_per_frame_offsets_and_reductions_agree_with_a_direct_loop():
    rng = np.random.default_rng(3)
    truth = random_poses(rng, t=10, j=7)
    est = truth + 0.05 * rng.normal(size=truth.shape)
    est[4] = truth[4] + np.array([0.0, 0.0, 0.002])    # frame 4: 2 mm everywhere
    e = np.array([[1000 * np.sqrt(np.sum((est[t, j] - truth[t, j]) ** 2)) for j in range(7)]
                  for t in range(10)])
    np.testing.assert_allclose(metrics.joint_errors(est, truth), e, rtol=1e-12)
    np.testing.assert_allclose(metrics.per_frame_error(est, truth), e.mean(axis=1), rtol=1e-12)
    np.testing.assert_allclose(metrics.per_joint_error(est, truth), e.mean(axis=0), rtol=1e-12)
    assert metrics.per_frame_error(est, truth)[4] == pytest.approx(2.0, rel=1e-9)
    assert metrics.mpjpe(est, truth) == pytest.approx(e.mean(), rel=1e-12)


def test_root_aligned_error_ignores_per_frame_translation_only():
    rng = np.random.default_rng(4)
    truth = random_poses(rng)
    est = truth + 0.02 * rng.normal(size=truth.shape)
    moved = est + rng.normal(size=(12, 1, 3))          # a different translation per frame
    assert metrics.mpjpe(moved, truth, root_aligned=True) == pytest.approx(
        metrics.mpjpe(est, truth, root_aligned=True), rel=1e-10)
    assert metrics.mpjpe(moved, truth) > metrics.mpjpe(est, truth) + 100.0
    assert metrics.mpjpe(truth, truth) == 0.0
    assert metrics.mpjpe(est, truth) == pytest.approx(metrics.mpjpe(truth, est))


def test_bad_input_is_a_clear_value_error():
    rng = np.random.default_rng(5)
    truth = random_poses(rng, t=4)
    with pytest.raises(ValueError, match=r"shapes differ: \(3, 15, 3\) vs \(4, 15, 3\)"):
        metrics.mpjpe(truth[:3], truth)
    with pytest.raises(ValueError, match=r"estimate must have shape \(T, J, 3\), got \(15, 3\)"):
        metrics.mpjpe(truth[0], truth)
    with pytest.raises(ValueError, match="truth must have shape"):
        metrics.per_joint_error(truth, truth[..., :2])
    bad = truth.copy()
    bad[2, 11, 1] = np.nan
    with pytest.raises(ValueError, match="truth: frame 2, joint 11 has NaN"):
        metrics.per_frame_error(truth, bad)
    bad[2, 11, 1] = np.inf
    with pytest.raises(ValueError, match="estimate: frame 2, joint 11"):
        metrics.mpjpe(bad, truth, root_aligned=True)
    with pytest.raises(ValueError, match="empty"):
        metrics.mpjpe(truth[:0], truth[:0])
