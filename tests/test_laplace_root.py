"""The Laplace root proposal (:mod:`tracker.filter.laplace`).

What is checked here:

- under a flat likelihood the weighted draws are the root model's (mean and
  covariance of the translation and of the rotation vector, against the closed form),
  with and without the model's heavy tail, while unweighted they are pulled towards the
  detections;
- on noise-free detections of the true pose, Gauss-Newton finds the true translation
  to well under a millimetre (a root model too wide to pull it);
- the correction is exactly ``log p - log q``, both densities evaluated directly (scipy's
  multivariate normal for ``q``'s components);
- a draw is reproducible from its seed; with no fitted keypoint seen the model draws
  alone; the filter builds the proposal by name and tracks with it in the partitioned
  proposal and with moves.
"""
import numpy as np
import pytest
from scipy.stats import multivariate_normal

from observations.keypoints import DetectorNoise, KeypointLikelihood, simulate
from tracker import body
from tracker.filter.laplace import TORSO_JOINTS, LaplaceRootProposal
from tracker.filter.model import Frame, PoseModel
from tracker.filter.particle import InitialState, ParticleFilter
from tracker.filter.proposals import DetectionDrivenProposal
from tracker.filter.root import ConstantVelocityRoot, RootState
from tracker.filter.state import ParticleState

K = 10
VELOCITY, OMEGA = np.array([0.03, 0.0, -0.02]), np.array([0.0, 0.15, 0.0])


@pytest.fixture(scope="module")
def prior(local_prior):
    return local_prior


@pytest.fixture(scope="module")
def likelihood(rig):
    return KeypointLikelihood(rig, 5.0, 0.05)


@pytest.fixture(scope="module")
def frame(walk, rig):
    """Noise-free detections of frame ``K``: the root model expects the person a few of
    its sigmas further on."""
    kp = simulate(walk.positions[K:K + 1], rig, DetectorNoise(1e-6, 0.0, 0.0, 0.0), np.random.default_rng(0))
    return Frame(kp.uv[:, 0], kp.visible[:, 0], None, index=1)


def _particles(walk, n):
    root = RootState.repeat(walk.rotation[K], walk.translation[K], n, omega=OMEGA, velocity=VELOCITY)
    return ParticleState.at_rest(root, np.repeat(walk.directions[K][None], n, axis=0))


def _weighted_moments(x, w):
    m = w @ x
    d = x - m
    return m, np.einsum("n,ni,nj->ij", w, d, d)


@pytest.mark.parametrize("tail_weight", [0.0, 0.2])
def test_flat_likelihood_weights_give_the_root_models_distribution(flat_likelihood, walk, prior, likelihood, frame, tail_weight):
    n = 20000
    rm = ConstantVelocityRoot(0.01, 0.05, tail_weight=tail_weight)
    model = PoseModel(prior, flat_likelihood, body.BodyModel(walk.lengths), rm)
    prop = DetectionDrivenProposal(model, LaplaceRootProposal(likelihood, rm, weight=0.8))
    out = prop.propose(_particles(walk, n), np.full(n, -np.log(n)), frame, np.random.default_rng(1))
    assert out.observed and not out.degenerate
    w = np.exp(out.log_weights)
    ess = 1.0 / np.sum(w * w)
    assert ess > 0.2 * n, ess
    root = out.particles.root
    wide = np.sqrt((1 - tail_weight) + tail_weight * rm.tail_scale ** 2)
    tol = 0.05 if tail_weight == 0 else 0.15
    mean_t = walk.translation[K] + VELOCITY
    for x, mean, sigma in [(root.translation, mean_t, rm.sigma_translation_[0]), (root.omega, OMEGA, rm.sigma_rotation_)]:
        m, cov = _weighted_moments(x, w)
        assert np.all(np.abs(m - mean) / sigma < 5 * wide / np.sqrt(ess)), (m - mean) / sigma
        cov = cov / (wide * sigma) ** 2
        assert np.all(np.abs(np.diag(cov) - 1.0) < tol), np.diag(cov)
        assert np.all(np.abs(cov[~np.eye(3, dtype=bool)]) < tol), cov
    # unweighted, the draws are pulled towards the detected person
    pull = np.linalg.norm(root.translation.mean(axis=0) - mean_t) / rm.sigma_translation_[0]
    assert pull > 1.0, pull
    assert abs(out.log_evidence) < 0.05


@pytest.mark.parametrize("joints", ["torso", "all"])
def test_gauss_newton_recovers_the_true_translation(walk, likelihood, frame, joints):
    n = 6
    rm = ConstantVelocityRoot(1.0, 0.05)                       # a prior that does not pull
    prop = LaplaceRootProposal(likelihood, rm, joints=joints)
    # the previous roots predict the person 2 to 7 cm away
    prev = RootState.repeat(walk.rotation[K], walk.translation[K] - VELOCITY, n, velocity=VELOCITY)
    prev.translation = prev.translation + np.linspace(-0.05, 0.05, n)[:, None] * np.array([1.0, 0.3, -0.5])
    rot = np.repeat(walk.rotation[K][None], n, axis=0)
    dirs = np.repeat(walk.directions[K][None], n, axis=0)
    fit = prop.fit(prev, rot, dirs, walk.lengths, frame.uv, frame.visible)
    assert fit.ok.all()
    err = np.linalg.norm(fit.point - walk.translation[K], axis=1)
    assert np.all(err < 1e-4), err                         # a tenth of a millimetre
    assert np.all(np.linalg.norm(fit.means[:, 0] - walk.translation[K], axis=1) < 1e-4)
    # the Laplace width is the likelihood's: a few millimetres per axis
    sd = np.sqrt(np.diagonal(np.linalg.inv(fit.precisions[:, 0]), axis1=1, axis2=2))
    assert np.all((sd > 1e-4) & (sd < 0.02)), sd


@pytest.mark.parametrize("tail_weight", [0.0, 0.1])
def test_correction_is_log_p_minus_log_q(walk, likelihood, frame, tail_weight):
    n = 50
    rm = ConstantVelocityRoot(0.01, 0.05, tail_weight=tail_weight)
    prop = LaplaceRootProposal(likelihood, rm, weight=0.7, inflation=1.5)
    p0 = _particles(walk, n)
    rng = np.random.default_rng(3)
    dirs = p0.directions + 0.02 * rng.standard_normal(p0.directions.shape)
    dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
    new, corr, observed = prop.propose(p0.root, np.random.default_rng(4), frame.uv, frame.visible, None, dirs,
                                       walk.lengths)
    assert observed and np.all(np.isfinite(corr))
    fit = prop.fit(p0.root, new.rotation, dirs, walk.lengths, frame.uv, frame.visible)
    assert fit.ok.all()
    mean_t = p0.root.translation + p0.root.velocity
    s = rm.sigma_translation_
    log_p_t = np.log((1 - tail_weight) * multivariate_normal(np.zeros(3), np.diag(s ** 2)).pdf(new.translation - mean_t)
                     + tail_weight * multivariate_normal(np.zeros(3), np.diag((rm.tail_scale * s) ** 2)).pdf(
                         new.translation - mean_t))
    q_l = np.array([sum(np.exp(fit.log_mix[i, k]) * multivariate_normal(fit.means[i, k],
                                                                         np.linalg.inv(fit.precisions[i, k])).pdf(
                        new.translation[i]) for k in range(fit.means.shape[1])) for i in range(n)])
    log_q_t = np.log(0.7 * q_l + 0.3 * np.exp(log_p_t))
    np.testing.assert_allclose(corr, log_p_t - log_q_t, rtol=1e-8, atol=1e-9)
    # the whole transition density: the rotation's factor cancels in p / q
    log_p = rm.log_transition(p0.root, new)
    log_p_omega = rm._mixture_logpdf(new.omega - OMEGA, rm.sigma_rotation_)
    np.testing.assert_allclose(corr, log_p - (log_q_t + log_p_omega), rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(np.exp(fit.log_mix).sum(axis=1), 1.0)


def test_reproducible_by_seed(walk, likelihood, frame):
    rm = ConstantVelocityRoot(0.01, 0.05, tail_weight=0.1)
    prop = LaplaceRootProposal(likelihood, rm)
    p0 = _particles(walk, 40)
    runs = [prop.propose(p0.root, np.random.default_rng(s), frame.uv, frame.visible, None, p0.directions,
                         walk.lengths) for s in (7, 7, 8)]
    for a, b in ((runs[0], runs[1]),):
        np.testing.assert_array_equal(a[0].translation, b[0].translation)
        np.testing.assert_array_equal(a[0].rotation, b[0].rotation)
        np.testing.assert_array_equal(a[1], b[1])
    assert not np.array_equal(runs[0][0].translation, runs[2][0].translation)


def test_nothing_seen_is_the_model_with_no_correction(walk, likelihood, frame):
    rm = ConstantVelocityRoot(0.01, 0.05)
    prop = LaplaceRootProposal(likelihood, rm)
    p0 = _particles(walk, 10)
    hidden = frame.visible.copy()
    hidden[:, TORSO_JOINTS] = False
    new, corr, observed = prop.propose(p0.root, np.random.default_rng(0), frame.uv, hidden, None, p0.directions,
                                       walk.lengths)
    model = rm.sample(p0.root, np.random.default_rng(0))
    assert not observed and np.all(corr == 0.0)
    np.testing.assert_array_equal(new.translation, model.translation)


def test_the_filter_builds_it_by_name_and_tracks(walk, prior, likelihood, rig):
    kp = simulate(walk.positions[:12], rig, DetectorNoise(5.0, 0.05, 0.02, 0.0), np.random.default_rng(0))
    rm = ConstantVelocityRoot(0.005, 0.02, tail_weight=0.1)
    init = InitialState.from_decomposition(walk.rotation, walk.translation, walk.directions, 0)
    results = {}
    for name in (None, "laplace"):
        pf = ParticleFilter(prior, likelihood, body.BodyModel(walk.lengths), 40, root_model=rm,
                            proposal="partitioned", moves=1, root_proposal=name)
        assert (name is None) == (pf.root_proposal is None)
        results[name] = pf.run(kp, init, np.random.default_rng(0))
    assert results["laplace"].root_observed[1:].all() and not results[None].root_observed.any()
    for res in results.values():             # a short track, a prior fitted on two recordings: loose bounds
        err = np.linalg.norm(res.estimates - walk.positions[:12], axis=-1)
        assert np.all(np.isfinite(err)) and err.mean() < 0.2, err.mean()
        assert err[:, 0].mean() < 0.05, err[:, 0].mean()
    with pytest.raises(ValueError, match="unknown root proposal"):
        ParticleFilter(prior, likelihood, body.BodyModel(walk.lengths), 10, root_model=rm, root_proposal="nope")
    with pytest.raises(ValueError, match="needs a root_model"):
        ParticleFilter(prior, likelihood, body.BodyModel(walk.lengths), 10, root_proposal="laplace")
