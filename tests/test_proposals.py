"""The particle filter's parts: the particles, the model, the proposals and the moves.

What is checked here:

- :class:`ParticleState` selects every field of a particle together, and copies a
  bone's direction with its past;
- :class:`PoseModel` reads what a prior declares, with the first-order defaults for a
  prior that does not;
- under a flat likelihood every proposal's weighted particles are the model's
  distribution: the bootstrap's weights stay equal, the detection-driven proposal's
  ``p / q`` turns its draws into the root model's, and annealing and the partitioned
  torso stage resample by that ``p / q``;
- the partitioned stages copy a bone with its past from one particle, and weight by
  the keypoints;
- the moves keep every particle's past.
"""
import numpy as np
import pytest

from observations.keypoints import DetectorNoise, KeypointLikelihood, simulate
from priors.diffusion import LocalDiffusion
from priors.momentum import MomentumPrior
from tracker import body
from tracker.data.dataset import pose_triples
from tracker.filter.model import DECLARED_DEFAULTS, Frame, PoseModel, declared
from tracker.filter.moves import ResampleMove
from tracker.filter.proposals import (AnnealedProposal, BootstrapProposal, DetectionDrivenProposal,
                                      PartitionedProposal, anneal_beta)
from tracker.filter import resampling
from tracker.filter.root import ConstantVelocityRoot, RootState
from tracker.filter.root_proposal import DetectionRootProposal
from tracker.filter.state import ParticleState

K = 10                       # the frame the particles start from


@pytest.fixture(scope="module")
def prior(local_prior):
    return local_prior


@pytest.fixture(scope="module")
def frame(walk, rig):
    """Noise-free detections of frame ``K``, as the next frame's (the person where the
    particles were: the root model expects them 3.6 of its sigmas further on)."""
    kp = simulate(walk.positions[K:K + 1], rig, DetectorNoise(1e-6, 0.0, 0.0, 0.0), np.random.default_rng(0))
    return Frame(kp.uv[:, 0], kp.visible[:, 0], None, index=1)


ROOT_MODEL = ConstantVelocityRoot(0.01, 0.05)
VELOCITY, OMEGA = np.array([0.03, 0.0, -0.02]), np.array([0.0, 0.15, 0.0])


def _particles(walk, n, previous_root=False):
    """``n`` particles at frame ``K`` of the walk, moving (the state the tests start from)."""
    root = RootState.repeat(walk.rotation[K], walk.translation[K], n, omega=OMEGA, velocity=VELOCITY)
    if previous_root:
        root.previous = RootState.repeat(walk.rotation[K - 1], walk.translation[K - 1], n)
    return ParticleState.at_rest(root, np.repeat(walk.directions[K][None], n, axis=0))


def _uniform(n):
    return np.full(n, -np.log(n))


def _weighted_moments(x, w):
    m = w @ x
    d = x - m
    return m, np.einsum("n,ni,nj->ij", w, d, d)


def _assert_root_model_distribution(root, w, walk, tol=0.05, mean_tol=None):
    """The ``w``-weighted roots have the root model's mean and covariance of the
    translation and of the rotation vector (a state at rest: omega, velocity as given)."""
    ess = 1.0 / np.sum(w * w)
    mean_tol = 5.0 / np.sqrt(ess) if mean_tol is None else mean_tol
    for x, mean, sigma in [(root.translation, walk.translation[K] + VELOCITY, ROOT_MODEL.sigma_translation_[0]),
                           (root.omega, OMEGA, ROOT_MODEL.sigma_rotation_)]:
        m, cov = _weighted_moments(x, w)
        assert np.all(np.abs(m - mean) / sigma < mean_tol), (m - mean) / sigma
        cov = cov / sigma ** 2
        assert np.all(np.abs(np.diag(cov) - 1.0) < tol), np.diag(cov)
        assert np.all(np.abs(cov[~np.eye(3, dtype=bool)]) < tol), cov


# -- the particles ----------------------------------------------------------------------------
def _distinct_state(n=7, b=14, seed=0):
    """A state whose every field differs from particle to particle."""
    rng = np.random.default_rng(seed)
    prev = RootState(rng.normal(size=(n, 3, 3)), rng.normal(size=(n, 3)), rng.normal(size=(n, 3)),
                     rng.normal(size=(n, 3)))
    root = RootState(rng.normal(size=(n, 3, 3)), rng.normal(size=(n, 3)), rng.normal(size=(n, 3)),
                     rng.normal(size=(n, 3)), prev)
    return ParticleState(root, rng.normal(size=(n, b, 3)), rng.normal(size=(n, b, 3)), rng.normal(size=(n, b, 3)))


def _fields(p):
    r = p.root
    return {"rotation": r.rotation, "translation": r.translation, "omega": r.omega, "velocity": r.velocity,
            "previous.rotation": r.previous.rotation, "previous.translation": r.previous.translation,
            "previous.omega": r.previous.omega, "previous.velocity": r.previous.velocity,
            "directions": p.directions, "previous": p.previous, "before": p.before}


def test_take_indexes_every_field_together():
    p = _distinct_state()
    idx = np.array([3, 3, 0, 6, 1, 1, 2])
    q = p.take(idx)
    assert q.n == p.n == 7
    for name, arr in _fields(p).items():
        np.testing.assert_array_equal(_fields(q)[name], arr[idx], err_msg=name)
    # a boolean mask selects the same way, and a selection is a copy
    mask = np.array([True, False, True, False, False, True, True])
    for name, arr in _fields(p.take(mask)).items():
        np.testing.assert_array_equal(arr, _fields(p)[name][mask], err_msg=name)
    q.directions[:] = 0.0
    assert np.all(p.directions != 0.0)


def test_take_round_trip_with_a_permutation():
    p = _distinct_state(n=50, seed=1)
    perm = np.random.default_rng(2).permutation(50)
    back = p.take(perm).take(np.argsort(perm))
    for name, arr in _fields(p).items():
        np.testing.assert_array_equal(_fields(back)[name], arr, err_msg=name)
    assert not np.array_equal(p.take(perm).directions, p.directions)


def test_bones_are_copied_with_their_past_and_the_past_shifts():
    p = _distinct_state(n=5, seed=3)
    src = _distinct_state(n=5, seed=4)
    out = p.copy()
    bones, idx = np.array([9, 10]), np.array([4, 0, 0, 2, 1])
    out.copy_bones(bones, src, idx)
    other = np.setdiff1d(np.arange(14), bones)
    for name in ("directions", "previous", "before"):
        np.testing.assert_array_equal(getattr(out, name)[:, bones], getattr(src, name)[idx][:, bones])
        np.testing.assert_array_equal(getattr(out, name)[:, other], getattr(p, name)[:, other])
    assert out.root is p.root
    nxt = p.advanced(src.directions)
    assert nxt.directions is src.directions and nxt.previous is p.directions and nxt.before is p.previous
    rest = ParticleState.at_rest(p.root, p.directions)
    np.testing.assert_array_equal(rest.previous, p.directions)
    np.testing.assert_array_equal(rest.before, p.directions)


# -- the model --------------------------------------------------------------------------------
def test_the_model_reads_what_a_prior_declares(flat_likelihood, prior, walk_and_wave):
    tr = pose_triples(walk_and_wave)
    mom = MomentumPrior(LocalDiffusion(body.fitted_pose_manifold), reset=0.3).fit(tr.poses, tr.next_poses,
                                                                                 tr.previous_poses)
    for p, order in ((prior, 1), (mom, 2)):
        model = PoseModel(p, flat_likelihood, body.BodyModel(walk_and_wave[0].lengths))
        assert model.order == order and model.manifold is p.manifold_ and callable(model.factor_bones)
        assert model.local and model.has_density and model.has_keypoint_terms

    class Bare:                         # a prior that declares nothing: a first-order prior
        def sample(self, poses, rng):
            return poses

    model = PoseModel(Bare(), None, None)
    assert (model.order, model.factor_bones, model.manifold) == (1, None, None)
    assert {k: declared(Bare(), k) for k in DECLARED_DEFAULTS} == DECLARED_DEFAULTS
    assert not model.has_density and not model.has_keypoint_terms


# -- the proposals under a flat likelihood ------------------------------------------------------
def test_bootstrap_draws_the_model_and_keeps_the_weights(flat_likelihood, walk, prior, frame):
    """Nothing seen: the weights stay as they were, the evidence increment is zero, and
    the draws are the prior's (bone velocities of the fitted sigma) and the root
    model's."""
    n = 20000
    model = PoseModel(prior, flat_likelihood, body.BodyModel(walk.lengths), ROOT_MODEL)
    logw = np.log(np.random.default_rng(5).dirichlet(np.ones(n)))
    p0 = _particles(walk, n)
    out = BootstrapProposal(model).propose(p0, logw, frame, np.random.default_rng(1))
    np.testing.assert_allclose(out.log_weights, logw, rtol=0, atol=1e-12)
    assert out.log_evidence == pytest.approx(0.0, abs=1e-12) and not out.degenerate and not out.observed
    np.testing.assert_allclose(out.weights, np.exp(logw), rtol=1e-9)
    _assert_root_model_distribution(out.particles.root, np.full(n, 1.0 / n), walk)
    v = prior.manifold_.log(out.particles.directions, p0.directions)
    assert np.all(np.abs(np.std(v, axis=0) / prior.sigma_ - 1.0) < 0.05)
    assert np.all(np.abs(np.mean(v, axis=0) / prior.sigma_) < 0.05)
    # the drawn particles carry the start as their past, the start's root as the root's previous
    np.testing.assert_array_equal(out.particles.previous, p0.directions)
    np.testing.assert_array_equal(out.particles.root.previous.translation, p0.root.translation)
    # the first frame is weighted as it is, a given root replaces the root
    first = BootstrapProposal(model).propose(p0, logw, Frame(frame.uv, frame.visible), np.random.default_rng(1))
    assert first.particles is p0
    given = RootState.repeat(walk.rotation[K], walk.translation[K], n)
    fixed = BootstrapProposal(model).draw(p0, Frame(frame.uv, frame.visible, None, 1, given), np.random.default_rng(1))
    assert fixed.particles.root is given and np.all(fixed.correction == 0.0)


@pytest.mark.parametrize("tail_weight", [0.0, 0.2])
def test_detection_driven_weights_give_the_root_models_distribution(flat_likelihood, walk, rig, prior, frame, tail_weight):
    """The root drawn half the time around the root the detections show (3.6 model sigmas
    from the model's mean translation, 3 from its omega): weighted by the log-weights
    the proposal returns, which hold ``p / q``, the draws have the root model's mean and
    covariance; unweighted they are pulled towards the observation."""
    n = 20000
    rm = ConstantVelocityRoot(0.01, 0.05, tail_weight=tail_weight)
    model = PoseModel(prior, flat_likelihood, body.BodyModel(walk.lengths), rm)
    prop = DetectionDrivenProposal(model, DetectionRootProposal(rig, rm, weight=0.5, sigma_translation=0.01,
                                                                sigma_rotation=0.05))
    p0 = _particles(walk, n)
    out = prop.propose(p0, _uniform(n), frame, np.random.default_rng(1))
    assert out.observed and not out.degenerate
    w = np.exp(out.log_weights)
    np.testing.assert_allclose(w, out.weights, rtol=1e-9)
    assert 1.0 / np.sum(w * w) > 0.3 * n and out.ess == pytest.approx(1.0 / np.sum(w * w))
    wide = np.sqrt((1 - tail_weight) + tail_weight * rm.tail_scale ** 2)
    tol = 0.04 if tail_weight == 0 else 0.12
    root = out.particles.root
    for x, mean, sigma in [(root.translation, walk.translation[K] + VELOCITY, rm.sigma_translation_[0]),
                           (root.omega, OMEGA, rm.sigma_rotation_)]:
        m, cov = _weighted_moments(x, w)
        assert np.all(np.abs(m - mean) / sigma < 5 * wide / np.sqrt(1.0 / np.sum(w * w))), (m - mean) / sigma
        cov = cov / (wide * sigma) ** 2
        assert np.all(np.abs(np.diag(cov) - 1.0) < tol), np.diag(cov)
        assert np.all(np.abs(cov[~np.eye(3, dtype=bool)]) < tol), cov
    pull = np.linalg.norm(root.translation.mean(axis=0) - walk.translation[K] - VELOCITY) / rm.sigma_translation_[0]
    assert pull > 1.0, pull
    # the evidence increment under a flat likelihood is log sum_i W_i p_i / q_i, near 0
    assert abs(out.log_evidence) < 0.05


def test_annealing_resamples_by_p_over_q_at_its_first_layer(flat_likelihood, walk, rig, prior, frame):
    """Under a flat likelihood every layer's beta is 1: the first layer resamples by the
    root's ``p / q`` alone, so the annealed particles, equally weighted, are the root
    model's (the model here has no root noise to re-diffuse with, and the bones none)."""
    n = 20000
    model = PoseModel(prior, flat_likelihood, body.BodyModel(walk.lengths), None)
    base = DetectionDrivenProposal(model, DetectionRootProposal(rig, ROOT_MODEL, weight=0.5, sigma_translation=0.01,
                                                                sigma_rotation=0.05))
    p0 = _particles(walk, n)
    out = AnnealedProposal(base, layers=3, sigma=0.0).propose(p0, _uniform(n), frame, np.random.default_rng(1))
    np.testing.assert_allclose(out.log_weights, _uniform(n), rtol=0, atol=1e-12)
    assert out.ess == pytest.approx(n) and out.log_evidence == pytest.approx(0.0, abs=1e-12)
    _assert_root_model_distribution(out.particles.root, np.full(n, 1.0 / n), walk, tol=0.06, mean_tol=0.06)
    # no layers: the base proposal itself, draw for draw
    a = AnnealedProposal(BootstrapProposal(model), layers=0).propose(p0, _uniform(n), frame, np.random.default_rng(2))
    b = BootstrapProposal(model).propose(p0, _uniform(n), frame, np.random.default_rng(2))
    np.testing.assert_array_equal(a.particles.directions, b.particles.directions)
    np.testing.assert_array_equal(a.log_weights, b.log_weights)


def test_anneal_beta_hits_the_ess_target():
    ll = 30.0 * np.random.default_rng(0).standard_normal(500)
    beta = anneal_beta(ll, 0.5)
    assert 0.0 < beta < 1.0
    assert resampling.effective_sample_size(beta * ll) / ll.size >= 0.5
    assert resampling.effective_sample_size((beta + 1e-6) * ll) / ll.size < 0.5
    assert anneal_beta(np.zeros(10), 0.5) == 1.0


def test_partitioned_under_a_flat_likelihood(flat_likelihood, walk, rig, prior, frame):
    """Nothing seen: the bootstrap's draws come back unresampled and the frame is
    degenerate; with the detection-driven root the torso stage resamples by ``p / q``,
    and the particles, equally weighted, are the root model's."""
    n = 20000
    model = PoseModel(prior, flat_likelihood, body.BodyModel(walk.lengths), ROOT_MODEL)
    p0 = _particles(walk, n)
    out = PartitionedProposal(BootstrapProposal(model)).propose(p0, _uniform(n), frame, np.random.default_rng(1))
    drawn = BootstrapProposal(model).draw(p0, frame, np.random.default_rng(1))
    np.testing.assert_array_equal(out.particles.directions, drawn.particles.directions)
    np.testing.assert_array_equal(out.particles.root.translation, drawn.particles.root.translation)
    assert out.degenerate and out.resampled and out.log_evidence == 0.0
    np.testing.assert_allclose(out.log_weights, _uniform(n))

    model = PoseModel(prior, flat_likelihood, body.BodyModel(walk.lengths), ROOT_MODEL)
    prop = PartitionedProposal(DetectionDrivenProposal(model, DetectionRootProposal(
        rig, ROOT_MODEL, weight=0.5, sigma_translation=0.01, sigma_rotation=0.05)))
    out = prop.propose(p0, _uniform(n), frame, np.random.default_rng(1))
    assert out.observed and out.resampled
    _assert_root_model_distribution(out.particles.root, np.full(n, 1.0 / n), walk, tol=0.06, mean_tol=0.06)


def test_partitioned_stages_copy_each_bone_with_its_past(walk, rig, prior, frame):
    """With the keypoints seen, every particle's bone (its direction and the two before)
    comes whole from one drawn particle, the weights of the frame are equal, and the
    estimate is near the detected pose."""
    n = 300
    lik = KeypointLikelihood(rig, 5.0, 0.02)
    model = PoseModel(prior, lik, body.BodyModel(walk.lengths), ROOT_MODEL)
    p0 = _particles(walk, n, previous_root=True)
    rng = np.random.default_rng(3)
    p0.previous = prior.sample(p0.directions, rng)        # a past that differs from particle to particle
    p0.before = prior.sample(p0.directions, rng)
    out = PartitionedProposal(BootstrapProposal(model)).propose(p0, _uniform(n), frame, np.random.default_rng(4))
    drawn = BootstrapProposal(model).draw(p0, frame, np.random.default_rng(4)).particles
    assert out.resampled and not out.degenerate and out.log_evidence != 0.0
    triple = np.concatenate([out.particles.directions, out.particles.previous, out.particles.before], axis=-1)
    source = np.concatenate([drawn.directions, drawn.previous, drawn.before], axis=-1)
    for b in range(triple.shape[1]):
        same = np.all(triple[:, None, b] == source[None, :, b], axis=-1)        # (N out, N drawn)
        assert np.all(same.any(axis=1)), b
    assert len(np.unique(out.particles.root.translation, axis=0)) < n        # the torso stage selected
    err = np.linalg.norm(out.estimate - walk.positions[K], axis=-1)
    assert np.median(err) < 0.1, err


# -- the moves --------------------------------------------------------------------------------
def test_moves_keep_every_particles_past(flat_likelihood, walk, prior, frame):
    n = 500
    model = PoseModel(prior, flat_likelihood, body.BodyModel(walk.lengths), ROOT_MODEL)
    p0 = _particles(walk, n, previous_root=True)
    p1 = BootstrapProposal(model).draw(p0, frame, np.random.default_rng(0)).particles
    mover = ResampleMove(model, sweeps=2)
    mover.prepare()
    steps = np.array([1.5 * np.mean(prior.sigma_[cols]) for _, cols, *_ in mover.blocks])
    start, root_step = steps.copy(), np.array([1.0, 1.0, 5.0])
    moved, joints, ll, rate = mover.move(p1, frame, np.random.default_rng(1), steps, root_step)
    assert moved.previous is p1.previous and moved.before is p1.before
    assert moved.root.previous is p1.root.previous
    np.testing.assert_allclose(joints, model.joints(moved), atol=1e-12)
    assert np.all(ll == 0.0) and np.all((rate > 0.05) & (rate < 1.0))
    assert np.mean(np.any(moved.directions != p1.directions, axis=(1, 2))) > 0.5
    assert not np.array_equal(steps, start) and not np.array_equal(root_step, [1.0, 1.0, 5.0])  # adapted in place
