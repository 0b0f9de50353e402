"""The offline skeleton fit (:mod:`tracker.bundle`): its gradient, its solver, its
densities, and what it recovers from noisy detections."""
import dataclasses

import numpy as np
import pytest
import scipy.sparse as sp

from observations.keypoints import DetectorNoise, KeypointLikelihood, simulate
from tracker import bundle
from tracker.body import BONE_CHILDREN, BONE_PARENTS, JOINT_INDEX
from tracker.bundle import DEFAULT_MOTION, MotionPrior, bundle_adjust

N_FRAMES = 40


def _lengths(X):
    return np.linalg.norm(X[:, BONE_CHILDREN] - X[:, BONE_PARENTS], axis=-1)


@pytest.fixture(scope="module")
def scene(walk, rig):
    """The procedural walk's first frames seen by four cameras through a detector with
    outliers and dropouts, and a start 2 cm off the truth in every joint."""
    truth = walk.positions[:N_FRAMES]
    noise = DetectorNoise(sigma_px=4.0, outlier_rate=0.03, dropout_rate=0.05)
    kp = simulate(truth, rig, noise, np.random.default_rng(0))
    lik = KeypointLikelihood(rig, 4.0, 0.03)
    start = truth + np.random.default_rng(1).normal(0.0, 0.02 / np.sqrt(3), truth.shape)
    return truth, kp, lik, start


def _error_mm(X, truth):
    return 1e3 * np.linalg.norm(X - truth, axis=-1).mean()


@pytest.mark.parametrize("relative", [False, True])
def test_the_linearisation_is_the_gradient_of_the_energy(scene, relative):
    """At any point the EM surrogate touches ``E`` with its gradient, so ``J^T r`` must be
    ``grad E``: checked against central differences of ``E`` in every block (a free
    joint, a hip (which moves the pelvis too), a bone length) of frames at the ends and
    in the middle."""
    truth, kp, lik, start = scene
    X = start.copy()
    X[:, 0] = 0.5 * (X[:, JOINT_INDEX["lhip"]] + X[:, JOINT_INDEX["rhip"]])
    motion = dataclasses.replace(DEFAULT_MOTION, relative=relative)
    problem = bundle._Problem(lik, kp.uv, kp.visible, None, 30.0, motion)
    x = problem.pack(X, _lengths(X).mean(0) * 1.02)
    r, J = problem.linearise(x)
    grad = J.T @ r
    rng = np.random.default_rng(2)
    picks = np.concatenate([rng.choice(problem.n_free, 30, replace=False), [0, 5, problem.n_free - 1],
                            problem.n_free + np.arange(14)])
    h = 1e-6
    for i in picks:
        e = np.zeros_like(x)
        e[i] = h
        fd = (problem.energy(x + e) - problem.energy(x - e)) / (2 * h)
        assert fd == pytest.approx(grad[i], rel=2e-3, abs=2e-2 * max(1.0, abs(grad[i]) ** 0.5)), i


def test_the_banded_solve_is_the_dense_solve(scene):
    truth, kp, lik, start = scene
    problem = bundle._Problem(lik, kp.uv, kp.visible, None, 30.0, DEFAULT_MOTION)
    x = problem.pack(start, _lengths(start).mean(0))
    r, J = problem.linearise(x)
    H = (J.T @ J).tocsc()
    A = H + sp.diags(1e-3 * H.diagonal())
    b = -(J.T @ r)
    assert np.allclose(bundle._solve(A, b, problem.n_free), np.linalg.solve(A.toarray(), b), rtol=1e-8, atol=1e-10)


def test_the_fit_recovers_the_walk_from_noisy_detections(scene):
    """From a start 2 cm off in every joint: the energy falls at every kept step, the
    joints end far closer to the truth and as close as the fit started from the truth
    itself (within a millimetre), the pelvis stays the hips' midpoint, the bones
    keep one length each (to millimetres) and the lengths come within millimetres of the
    subject's; the planted outliers are found as outliers."""
    truth, kp, lik, start = scene
    out = bundle_adjust(start, kp, lik, 30.0)
    assert np.all(np.diff(out.energy) < 0) and out.iterations >= 2
    assert _error_mm(out.joints, truth) < 0.6 * _error_mm(start, truth), (_error_mm(out.joints, truth),
                                                                           _error_mm(start, truth))
    assert abs(_error_mm(out.joints, truth) - _error_mm(bundle_adjust(truth, kp, lik, 30.0).joints, truth)) < 1.0
    hips = 0.5 * (out.joints[:, JOINT_INDEX["lhip"]] + out.joints[:, JOINT_INDEX["rhip"]])
    assert np.allclose(out.joints[:, 0], hips)
    true_lengths = np.median(_lengths(truth), axis=0)
    assert np.abs(out.lengths - true_lengths).max() < 0.01
    spine = 6
    rigid = np.delete(_lengths(out.joints).std(0), spine)
    assert rigid.max() < 0.005
    planted, seen = kp.outlier, kp.visible
    assert out.inlier[planted].mean() < 0.1 and out.inlier[seen & ~planted].mean() > 0.9


def test_the_fit_beats_the_detections_triangulated_and_smoothed(scene, rig):
    """Against what a user would run offline on the same detections (RANSAC and the RTS
    smoother), started from that very track."""
    from tracker.baseline.triangulation import run_baseline

    truth, kp, lik, _ = scene
    rts = run_baseline(kp, rig, 4.0, 30.0, "ransac+rts").joints
    out = bundle_adjust(rts, kp, lik, 30.0)
    assert _error_mm(out.joints, truth) < 0.9 * _error_mm(rts, truth), (_error_mm(out.joints, truth),
                                                                        _error_mm(rts, truth))


def test_a_long_track_fitted_in_windows_is_the_whole_fit(scene):
    """In windows of 30 frames sharing 10 (two over the 40 frames) the fit is the first
    window's own fit up to the shared stretch, the bones at that window's lengths
    throughout; it ends within 2 mm of the fit of all frames at once on average (the
    lengths of 30 frames are a millimetre or two off those of 40) and as close to the
    truth, its joints as smooth across the shared stretch; the progress it reports only
    rises."""
    truth, kp, lik, start = scene
    whole = bundle_adjust(start, kp, lik, 30.0)
    seen = []
    parts = bundle_adjust(start, kp, lik, 30.0, window=30, overlap=10, progress=lambda k, n: seen.append((k, n)))
    first = bundle_adjust(start[:30], type(kp)(kp.uv[:, :30], kp.visible[:, :30]), lik, 30.0,
                          lengths=np.median(_lengths(start), axis=0))       # the whole start's, as the windows'
    assert np.allclose(parts.lengths, first.lengths, rtol=0, atol=1e-6)
    assert np.allclose(parts.joints[:20], first.joints[:20], rtol=0, atol=1e-6)
    gap = 1e3 * np.linalg.norm(parts.joints - whole.joints, axis=-1)
    assert gap.mean() < 2.0 and gap.max() < 8.0, (gap.mean(), gap.max())
    assert abs(_error_mm(parts.joints, truth) - _error_mm(whole.joints, truth)) < 0.2
    jump = np.linalg.norm(np.diff(parts.joints, 2, axis=0), axis=-1).max()
    assert jump < 1.5 * np.linalg.norm(np.diff(whole.joints, 2, axis=0), axis=-1).max()
    assert np.allclose(parts.joints[:, 0], 0.5 * (parts.joints[:, JOINT_INDEX["lhip"]]
                                                  + parts.joints[:, JOINT_INDEX["rhip"]]))
    assert parts.inlier.shape == kp.visible.shape
    steps = [k for k, _ in seen]
    assert steps == sorted(steps) and seen[-1][0] == seen[-1][1] == parts.iterations
    assert parts.iterations > whole.iterations
    assert np.array_equal(bundle_adjust(start, kp, lik, 30.0, window=None).joints, whole.joints)
    with pytest.raises(ValueError, match="overlap between 1 and window - 1"):
        bundle_adjust(start, kp, lik, 30.0, window=30, overlap=30)


def test_confidence_weights_the_detections(scene):
    """A detection of confidence 0 does not count: moving one camera's detections of a
    joint far away with confidence 0 leaves the fit as if they were missing."""
    truth, kp, lik, start = scene
    conf = np.ones(kp.uv.shape[:3])
    moved = kp.uv.copy()
    moved[0, :, 3] += 40.0
    conf[0, :, 3] = 0.0
    hidden = kp.visible.copy()
    hidden[0, :, 3] = False
    as_zero = bundle_adjust(start, type(kp)(moved, kp.visible, conf), lik, 30.0)
    as_missing = bundle_adjust(start, type(kp)(np.where(hidden[..., None], kp.uv, np.nan), hidden, None), lik, 30.0)
    assert np.allclose(as_zero.joints, as_missing.joints, atol=1e-7)


@pytest.mark.parametrize("relative", [False, True])
def test_the_motion_prior_recovers_a_known_scale_mixture(relative):
    """EM on draws of a known two-part isotropic scale mixture per joint (of each joint's
    own acceleration, or of its acceleration relative to its parent's) recovers its
    weights and scales; the density integrates to 1."""
    rng = np.random.default_rng(3)
    n, fps = 20_000, 30.0
    w_true, s_true = np.array([0.7, 0.3]), np.array([1.0, 6.0])      # m/s^2
    part = rng.random((n, 15)) < w_true[1]
    acc = rng.standard_normal((n, 15, 3)) * np.where(part, s_true[1], s_true[0])[..., None]
    # what moves, with these second differences times fps^2; then the joints it is of
    Y = np.cumsum(np.cumsum(acc / fps ** 2, axis=0), axis=0)
    pos = Y.copy()
    if relative:
        for j in range(1, 15):                       # parents come before their children
            pos[:, j] += pos[:, bundle._PARENT[j]]
    assert np.allclose(bundle.moving(pos, relative), Y)
    Rec = dataclasses.make_dataclass("Rec", ["positions", "fps"])
    fit = MotionPrior.fit([Rec(pos, fps)], relative=relative)
    assert fit.relative == relative
    assert np.allclose(fit.weights, w_true, atol=0.02) and np.allclose(fit.sigma_acc, s_true, rtol=0.03)
    assert fit.length_sd.shape == (14,) and np.all(fit.length_sd >= bundle.MIN_LENGTH_SD)
    # the density is normalised: isotropic, so its radial integral 4 pi r^2 p(r) is 1
    r = np.linspace(0.0, 200.0 / fps ** 2, 200_001)
    points = np.zeros((r.size, 15, 3))
    points[..., 0] = r[:, None]
    radial = 4 * np.pi * r[:, None] ** 2 * np.exp(fit.log_density(points, fps))
    assert np.allclose(np.trapezoid(radial, r, axis=0), 1.0, atol=1e-4)


def test_bad_input_is_refused(scene, rig):
    truth, kp, lik, start = scene
    one = KeypointLikelihood(type(rig)([rig[0]]), 4.0, 0.03)
    with pytest.raises(ValueError, match="two cameras or more"):
        bundle_adjust(start, type(kp)(kp.uv[:1], kp.visible[:1]), one, 30.0)
    with pytest.raises(ValueError, match="do not match"):
        bundle_adjust(start[:-1], kp, lik, 30.0)
    bad = start.copy()
    bad[3, 2, 1] = np.nan
    with pytest.raises(ValueError, match="not finite"):
        bundle_adjust(bad, kp, lik, 30.0)
    with pytest.raises(ValueError, match="weights must be positive"):
        MotionPrior(np.full((15, 2), 0.4), np.ones((15, 2)), np.ones(14))
