"""Tracking from the detections alone: the root is tracked, not given.

What is checked here:

- over a 5 s walk the tracked root does not drift off the person (and the root model
  alone, with neither the detection root proposal nor moves, does);
- the root proposal's ``p / q`` correction makes its draws weighted like the root model's;
- the Metropolis-Hastings moves of the root (translation, turn, swivel about the spine)
  leave their target invariant;
- the root model's transition density is a normalised density of what ``sample`` draws;
- Kabsch's fit, the triangulated initialisation and the default skeleton;
- nothing of the recording but the detections reaches the filter, and a seed fixes a run.
"""
from dataclasses import replace

import numpy as np
import pytest
from scipy import stats
from scipy.integrate import trapezoid
from scipy.spatial.transform import Rotation

from observations.camera import CameraRig
from observations.keypoints import DetectorNoise, KeypointLikelihood, Keypoints2D, simulate
from priors.base import combine_parts
from priors.diffusion import LocalDiffusion
from priors.manifold import assume_valid
from tracker import body
from tracker.body import BONE_INDEX, JOINT_INDEX, compose
from tracker.data.dataset import pose_pairs, prepare
from tracker.filter.model import Frame
from tracker.filter.particle import ParticleFilter
from tracker.filter.initialise import (DEFAULT_HEIGHT, DEFAULT_LENGTHS, default_lengths, first_pose,
                                initialise_multiview, skeleton_height)
from tracker.filter.root import ConstantVelocityRoot, RootState
from tracker.filter.root_proposal import FIT_JOINTS, DetectionRootProposal, kabsch
from tracker.filter.state import ParticleState
from tracker.data.synthetic import generate, make_subject
from tracker.data.simulation import SCENARIOS, centred, detector_noise
from tracker.pipeline import fit_root_model, track_prepared

SWIVEL_JOINTS = [JOINT_INDEX[j] for j in ("lhip", "lknee", "lankle", "rhip", "rknee", "rankle")]
OTHER_JOINTS = [j for j in range(15) if j not in SWIVEL_JOINTS]


@pytest.fixture(scope="module")
def training():
    """Procedural recordings of two subjects (walk, run, turn; 6 s each), none of them
    the tracked one."""
    return [prepare(generate(make_subject(s), a, 6.0, 30.0, np.random.default_rng(10 * s + i)), None)
            for s in (2, 3) for i, a in enumerate(["walk", "run", "turn"])]


@pytest.fixture(scope="module")
def diffusion(training):
    pairs = pose_pairs(training)
    return LocalDiffusion(body.fitted_pose_manifold).fit(pairs.poses, pairs.next_poses)


@pytest.fixture(scope="module")
def long_walk():
    """A 5 s walk (150 frames at 30 Hz) of a subject the prior never saw; about 6 m of
    path along z, 2 m along x."""
    return prepare(generate(make_subject(7), "walk", 5.0, 30.0, np.random.default_rng(77)), None)


@pytest.fixture(scope="module")
def small_prior(walk_and_wave):
    pairs = pose_pairs(walk_and_wave)
    return LocalDiffusion(body.fitted_pose_manifold).fit(pairs.poses, pairs.next_poses)


def _pelvis_error_mm(res, truth):
    return 1000.0 * np.linalg.norm(res.estimates[:, 0] - truth[:, 0], axis=-1)


# -- 1. no drift over a long track ------------------------------------------------------------
def test_the_tracked_root_stays_on_the_person_over_a_long_walk(long_walk, diffusion):
    """150 frames of a walk seen by the 4 studio cameras with the multiview scenario's
    detector (5 px, 5 % dropout, 2 % outliers), 60 particles, partitioned, 3 sweeps of
    moves, the root found and tracked from the detections (root model: the pipeline's
    default, fitted on mocap).

    Measured (seed 0, the root starting at rest): MPJPE 33.2 mm; pelvis error median
    16.8 mm / max 50.9 mm over the last 50 frames, 147.7 mm over the whole track (the
    start).  Seeds 0-5 gave MPJPE 32.6-43.6 mm, last-50 median 15-25 mm, max from frame 30
    on 35-72 mm; with the first velocities fitted to the first frames, seeds 0-2 give
    31.2 / 33.2 / 34.4 mm.

    The control, the root model alone moving the root (``root_weight=0``, ``moves=0``),
    fails every bound: seed 0 MPJPE 219 mm, last-50 median 84 mm / max 187 mm, max from
    frame 30 on 371 mm, 415 mm over the whole track.  Over seeds 0-5 the MPJPE (131-222
    mm) and the max from frame 30 on (202-509 mm) always fail; the last-50 median alone
    would not separate it (23-84 mm).
    (With moves but without the detection root proposal, ``root_weight=0, moves=3``, the
    track is as good: MPJPE 29.8-37.1 mm over seeds 0-5.)
    """
    sc = SCENARIOS["multiview"]
    truth = centred(long_walk).positions
    res, summary = track_prepared(long_walk, diffusion, sc, 60, seed=0, oracle_root=False,
                                  proposal="partitioned", moves=3)
    assert res.estimates.shape == truth.shape and np.all(np.isfinite(res.estimates))
    assert not res.root_observed.any()                    # by default the root model alone proposes
    err = _pelvis_error_mm(res, truth)
    assert summary["mpjpe_mm"] < 60.0, summary
    assert np.median(err[-50:]) < 40.0, err[-50:]
    assert err[-50:].max() < 100.0, err[-50:]
    assert err[30:].max() < 120.0, err
    assert err.max() < 250.0, err

    alone, s_alone = track_prepared(long_walk, diffusion, sc, 60, seed=0, oracle_root=False,
                                    proposal="partitioned", moves=0, root_weight=0.0)
    e_alone = _pelvis_error_mm(alone, truth)
    assert s_alone["mpjpe_mm"] > 60.0, s_alone          # the control drifts off the person
    assert e_alone[30:].max() > 120.0, e_alone


def test_no_drift_with_a_root_model_fitted_on_procedural_recordings(long_walk, diffusion, training):
    """The setting of the headline test, but the root model fitted on the training
    recordings (:func:`tracker.pipeline.fit_root_model`: sigma 0.47 / 5.0 / 0.61 mm per
    frame, 0.0022 rad per frame), far tighter than real motion.  A track that starts at
    rest never catches the walk with it: the pelvis error grew by about the walking speed
    every frame (353 mm at frame 10, 2.0 m at frame 60, MPJPE 0.82 m).  With the first
    velocities fitted to the first frames' triangulation the same filter stays on the
    person."""
    t = 60
    truth = centred(long_walk, t).positions[:t]
    res, _ = track_prepared(long_walk, diffusion, SCENARIOS["multiview"], 60, seed=0, oracle_root=False,
                            root_model=fit_root_model(training), proposal="partitioned", moves=3, max_frames=t)
    assert _pelvis_error_mm(res, truth).max() < 150.0


# -- 2. the root proposal's weights ------------------------------------------------------------
@pytest.mark.parametrize("tail_weight", [0.0, 0.2])
def test_root_proposal_weights_give_the_root_models_distribution(walk, rig, tail_weight):
    """With a flat likelihood the weighted draws of the proposal are the root model's.

    20,000 particles from one state; the observed root (the true one, from noise-free
    detections of the particles' own pose) is 3.6 model sigmas from the model's mean
    translation and 3 sigmas from its mean omega.  The draws, weighted by the proposal's
    returned ``p / q`` alone, have the model's mean and covariance (within Monte Carlo
    error: about 0.01 sigma on a mean); unweighted, half of them are pulled to the
    observation (measured: means 1.5 and 1.0 sigma off, spreads 1.4-1.8 sigma).
    """
    k, n = 10, 20000
    kp = simulate(walk.positions[k:k + 1], rig, DetectorNoise(1e-6, 0.0, 0.0, 0.0), np.random.default_rng(0))
    model = ConstantVelocityRoot(0.01, 0.05, tail_weight=tail_weight)
    prop = DetectionRootProposal(rig, model, weight=0.5, sigma_translation=0.01, sigma_rotation=0.05)
    seen = prop.observe(kp.uv[:, 0], kp.visible[:, 0])
    assert seen is not None and np.all(seen[1] == 1.0)
    np.testing.assert_allclose(seen[0], walk.positions[k, FIT_JOINTS], atol=1e-4)

    velocity, omega = np.array([0.03, 0.0, -0.02]), np.array([0.0, 0.15, 0.0])
    state = RootState.repeat(walk.rotation[k], walk.translation[k], n, omega=omega, velocity=velocity)
    dirs = np.repeat(walk.directions[k][None], n, axis=0)
    new, corr, observed = prop.propose(state, np.random.default_rng(1), kp.uv[:, 0], kp.visible[:, 0], None,
                                       dirs, walk.lengths)
    assert observed and corr.shape == (n,) and np.all(np.isfinite(corr))
    assert np.all(corr <= np.log(2.0) + 1e-9)             # p / q <= 1 / (1 - alpha)
    # the state is consistent: the rotation is Exp(omega) R_prev, the velocity t - t_prev
    np.testing.assert_allclose(new.rotation, Rotation.from_rotvec(new.omega).as_matrix() @ state.rotation,
                               atol=1e-12)
    np.testing.assert_allclose(new.velocity, new.translation - state.translation, atol=1e-15)

    w = np.exp(corr - corr.max())
    w /= w.sum()
    ess = 1.0 / np.sum(w * w)
    assert ess > 0.3 * n
    wide = np.sqrt((1 - tail_weight) + tail_weight * model.tail_scale ** 2)   # std of the mixture / sigma
    mc = wide / np.sqrt(ess)
    for x, mean, sigma, observed_at in [
        (new.translation, walk.translation[k] + velocity, model.sigma_translation_[0], walk.translation[k]),
        (new.omega, omega, model.sigma_rotation_, np.zeros(3)),
    ]:
        m = w @ x
        d = x - m
        cov = np.einsum("n,ni,nj->ij", w, d, d) / (wide * sigma) ** 2
        assert np.all(np.abs(m - mean) / sigma < 5 * mc), (m - mean) / sigma
        tol = 0.04 if tail_weight == 0 else 0.12
        assert np.all(np.abs(np.diag(cov) - 1.0) < tol), np.diag(cov)
        assert np.all(np.abs(cov[~np.eye(3, dtype=bool)]) < tol), cov
        # the unweighted draws are pulled half way to the observation
        offset = observed_at - mean
        pull = (x.mean(axis=0) - mean) @ offset / (offset @ offset)
        assert 0.4 < pull < 0.6, pull


# -- 3. the root moves leave the target invariant ----------------------------------------------
def _blind_frame():
    return np.full((4, 15, 2), np.nan), np.zeros((4, 15), dtype=bool)


def _moved_particles(walk, rig, prior, root_model, n=4000, seed=0, root_step=(1.5, 1.5, 5.0), only_swivel=False):
    """Particles drawn from the root model and the prior given one previous state, moved
    by five sweeps against a flat likelihood."""
    k = 30
    pf = ParticleFilter(prior, KeypointLikelihood(rig, 5.0, 0.02), body.BodyModel(walk.lengths), n,
                        root_model=root_model, moves=5)
    pf.mover.prepare()
    if only_swivel:
        pf.mover.move_root = lambda root, joints, terms, *args: (root, joints, terms, np.zeros(len(joints), bool))
    rng = np.random.default_rng(seed)
    prev = RootState.repeat(walk.rotation[k], walk.translation[k], n, omega=np.array([0.01, 0.02, -0.01]),
                            velocity=np.array([0.02, 0.0, -0.03]))
    root = root_model.sample(prev, rng)
    x0 = np.repeat(walk.directions[k][None], n, axis=0)
    dirs = prior.sample(x0, rng)
    steps = np.array([1.5 * np.mean(prior.sigma_[b[1]]) for b in pf.mover.blocks])
    uv, vis = _blind_frame()
    with assume_valid():
        after, joints, ll, rate = pf.mover.move(ParticleState(root, dirs, x0, x0), Frame(uv, vis, None), rng, steps,
                                                np.array(root_step, float))
    moved, mdirs = after.root, after.directions
    return pf, prev, root, dirs, x0, moved, mdirs, joints, ll


class _NoTransition(ConstantVelocityRoot):
    """A root model whose moves would ignore its own density (a broken kernel)."""

    def log_transition(self, state, new):
        return np.zeros(len(new.translation))


@pytest.mark.parametrize("tail_weight", [0.0, 0.2])
def test_root_moves_leave_the_root_model_invariant_when_the_likelihood_is_flat(walk, rig, small_prior,
                                                                               tail_weight):
    """Roots drawn from the model stay distributed as the model after five sweeps of
    translation, turn and swivel moves (measured: mean within 0.03 sd, std ratio
    0.98-1.04; most particles moved).  A kernel that leaves the model's density out of
    the acceptance widens them (std ratio 2-4: the control below)."""
    rm = ConstantVelocityRoot(np.array([0.003, 0.005, 0.004]), 0.01, tail_weight=tail_weight)
    pf, prev, root, _, x0, moved, mdirs, joints, ll = _moved_particles(walk, rig, small_prior, rm)
    assert np.all(ll == 0.0)
    assert np.mean(np.any(moved.translation != root.translation, axis=1)) > 0.5
    assert np.mean(np.any(moved.omega != root.omega, axis=1)) > 0.5
    wide = np.sqrt((1 - tail_weight) + tail_weight * rm.tail_scale ** 2)
    tol = 0.05 if tail_weight == 0 else 0.08
    for x, mean, sigma in [(moved.translation, prev.translation[0] + prev.velocity[0], rm.sigma_translation_),
                           (moved.omega, prev.omega[0], rm.sigma_rotation_)]:
        z = (x - mean) / (sigma * wide)
        assert np.all(np.abs(z.mean(axis=0)) < tol), z.mean(axis=0)
        assert np.all(np.abs(z.std(axis=0) - 1.0) < tol), z.std(axis=0)
    # the turn about the spine (omega along the body's up axis) too
    up = prev.rotation[0][:, 1]
    zy = (moved.omega - prev.omega[0]) @ up / (rm.sigma_rotation_ * wide)
    assert abs(zy.mean()) < tol and abs(zy.std() - 1.0) < tol, (zy.mean(), zy.std())
    # the moved state is consistent: R = Exp(omega) R_prev, v = t - t_prev, joints of the state
    np.testing.assert_allclose(moved.rotation, Rotation.from_rotvec(moved.omega).as_matrix() @ prev.rotation,
                               atol=1e-12)
    np.testing.assert_allclose(moved.velocity, moved.translation - prev.translation, atol=1e-12)
    np.testing.assert_allclose(joints, pf.body.joints(moved.rotation, moved.translation, mdirs), atol=1e-12)

    if tail_weight == 0:        # the control: the same kernel without the model's density
        broken = _NoTransition(rm.sigma_translation_, rm.sigma_rotation_)
        _, prev, _, _, _, bad, _, _, _ = _moved_particles(walk, rig, small_prior, broken)
        z = (bad.translation - prev.translation[0] - prev.velocity[0]) / rm.sigma_translation_
        assert np.all(z.std(axis=0) > 1.5), z.std(axis=0)


def test_swivel_moves_alone_keep_the_turn_and_the_bones_distributed_as_the_model(walk, rig, small_prior):
    """The root's translation and turn moves switched off: five swivels (turns of the
    body frame about the spine, the bones turned back) keep the turn about the spine
    distributed as the model's omega and the bone directions as the prior's (measured:
    std ratio 1.002 for the turn, 0.98-1.03 for the bones; 55 % of particles turned)."""
    rm = ConstantVelocityRoot(np.array([0.003, 0.005, 0.004]), 0.01)
    _, prev, root, _, x0, moved, mdirs, _, _ = _moved_particles(walk, rig, small_prior, rm, only_swivel=True)
    np.testing.assert_array_equal(moved.translation, root.translation)
    assert np.mean(np.any(moved.omega != root.omega, axis=1)) > 0.3
    up = prev.rotation[0][:, 1]
    zy = (moved.omega - prev.omega[0]) @ up / rm.sigma_rotation_
    assert abs(zy.mean()) < 0.05 and abs(zy.std() - 1.0) < 0.05, (zy.mean(), zy.std())
    m = small_prior.manifold_
    v = m.log(mdirs, x0)
    ratio = np.std(v, axis=0) / small_prior.sigma_
    assert np.all(np.abs(ratio - 1.0) < 0.08), ratio
    assert np.max(np.abs(np.mean(v, axis=0) / small_prior.sigma_)) < 0.08


def test_a_swivel_moves_only_the_hips_and_legs(walk, rig, small_prior):
    """One swivel, called directly with real detections: every accepted particle's body
    frame is turned about its own up axis, its joints other than the hips and legs stay
    where they were, and what it returns (joints, keypoint terms, prior factors) is what
    the new state gives; rejected particles are unchanged."""
    n, k = 2000, 30
    lik = KeypointLikelihood(rig, 5.0, 0.02)
    rm = ConstantVelocityRoot(np.array([0.003, 0.005, 0.004]), 0.01)
    pf = ParticleFilter(small_prior, lik, body.BodyModel(walk.lengths), n, root_model=rm, moves=1)
    pf.mover.prepare()
    rng = np.random.default_rng(3)
    kp = simulate(walk.positions[k + 1:k + 2], rig, DetectorNoise(5.0, 0.0, 0.0, 0.0), rng)
    uv, vis = kp.uv[:, 0], kp.visible[:, 0]
    prev = RootState.repeat(walk.rotation[k], walk.translation[k], n, omega=np.zeros(3),
                            velocity=walk.translation[k + 1] - walk.translation[k])
    root = rm.sample(prev, rng)
    x0 = np.repeat(walk.directions[k][None], n, axis=0)
    dirs = small_prior.sample(x0, rng)
    joints = pf.body.joints(root.rotation, root.translation, dirs)
    terms = lik.per_keypoint(joints, uv, vis).sum(axis=1)
    parts = pf.model.transition_parts(dirs, x0, x0)
    lp = combine_parts(small_prior, parts)
    with assume_valid():
        after, nj, nterms, nlp, nparts, ok = pf.mover.swivel(ParticleState(root, dirs, x0, x0), joints, terms, lp,
                                                             parts, Frame(uv, vis, None), rng, np.array([1.0, 1.0, 5.0]))
    new, ndirs = after.root, after.directions
    assert 0.05 < ok.mean() < 0.95, ok.mean()
    # accepted: turned about the body's up axis, the other joints in place, the hips and legs moved
    rel = np.einsum("nji,njk->nik", root.rotation[ok], new.rotation[ok])      # R^T R'
    np.testing.assert_allclose(rel[:, :, 1], np.tile([0.0, 1.0, 0.0], (ok.sum(), 1)), atol=1e-12)
    np.testing.assert_allclose(nj[ok][:, OTHER_JOINTS], joints[ok][:, OTHER_JOINTS], atol=1e-12)
    assert np.all(np.linalg.norm(nj[ok][:, SWIVEL_JOINTS] - joints[ok][:, SWIVEL_JOINTS], axis=-1).max(axis=1)
                  > 1e-6)
    keep = [BONE_INDEX["lhip"], BONE_INDEX["rhip"], BONE_INDEX["spine"]]
    np.testing.assert_array_equal(ndirs[:, keep], dirs[:, keep])
    # what is returned is what the new state gives
    np.testing.assert_allclose(nj, pf.body.joints(new.rotation, new.translation, ndirs), atol=1e-12)
    np.testing.assert_allclose(nterms, lik.per_keypoint(nj, uv, vis).sum(axis=1), rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(nparts, pf.model.transition_parts(ndirs, x0, x0), atol=1e-9)
    np.testing.assert_allclose(nlp, combine_parts(small_prior, nparts), atol=1e-9)
    np.testing.assert_allclose(new.rotation, Rotation.from_rotvec(new.omega).as_matrix() @ prev.rotation,
                               atol=1e-12)
    # rejected: untouched
    np.testing.assert_array_equal(new.rotation[~ok], root.rotation[~ok])
    np.testing.assert_array_equal(ndirs[~ok], dirs[~ok])
    np.testing.assert_array_equal(nj[~ok], joints[~ok])
    np.testing.assert_array_equal(new.translation, root.translation)


# -- 4. the root model's density ----------------------------------------------------------------
def _root_model(tail_weight):
    return ConstantVelocityRoot(np.array([0.003, 0.005, 0.004]), 0.01, tail_weight=tail_weight)


def _prev_state(n):
    return RootState.repeat(np.eye(3), np.array([0.1, 0.9, -0.2]), n, omega=np.array([0.01, -0.02, 0.005]),
                            velocity=np.array([0.02, 0.0, -0.03]))


@pytest.mark.parametrize("tail_weight", [0.0, 0.2])
def test_log_transition_is_a_normalised_density(tail_weight):
    """``exp(log_transition)`` integrates to one over each of its two variables (radial
    integrals in the sigma-scaled coordinates, along an oblique axis: the density is a
    mixture of isotropic Gaussians there, so a per-axis mixture or a wrong constant
    shows), and its peak is the analytic ``((1 - w) + w / s^3)^2 / ((2 pi)^3 prod
    sigma_t sigma_w^3)``."""
    rm = _root_model(tail_weight)
    st, sw = rm.sigma_translation_, rm.sigma_rotation_
    r = np.linspace(0.0, 10.0 * rm.tail_scale, 40001)
    u = np.array([1.0, 2.0, -1.0]) / np.sqrt(6.0)
    prev = _prev_state(len(r))
    mean_t = prev.translation + prev.velocity

    def along(part):
        t = mean_t + (r[:, None] * st * u if part == 0 else 0.0)
        w = prev.omega + (r[:, None] * sw * u if part == 1 else 0.0)
        return rm.log_transition(prev, RootState(prev.rotation, t, w, t - prev.translation))

    lt, lw = along(0), along(1)
    i_t = 4 * np.pi * trapezoid(r ** 2 * np.exp(lt), r) * np.prod(st)      # = p_w(peak) if p_t integrates to 1
    i_w = 4 * np.pi * trapezoid(r ** 2 * np.exp(lw), r) * sw ** 3          # = p_t(peak)
    assert lt[0] == lw[0]
    np.testing.assert_allclose(i_t * i_w, np.exp(lt[0]), rtol=1e-6)
    w, s = tail_weight, rm.tail_scale
    peak = 2 * np.log((1 - w) + w / s ** 3) - 3 * np.log(2 * np.pi) - np.sum(np.log(st)) - 3 * np.log(sw)
    np.testing.assert_allclose(lt[0], peak, rtol=0, atol=1e-9)


@pytest.mark.parametrize("tail_weight", [0.0, 0.2])
def test_samples_follow_the_transition_density(tail_weight):
    """``sample`` draws what ``log_transition`` describes: the radius of each variable's
    noise in sigma units follows the mixture of chi(3) laws (KS test), the wide
    translation and rotation components are independent, and without a tail the mean
    log-density of the draws is the analytic negative entropy (measured: 21.9300 against
    21.9308, Monte Carlo error 0.004)."""
    rm = _root_model(tail_weight)
    st, sw = rm.sigma_translation_, rm.sigma_rotation_
    n = 100000
    prev = _prev_state(n)
    new = rm.sample(prev, np.random.default_rng(0))
    np.testing.assert_allclose(new.rotation, Rotation.from_rotvec(new.omega).as_matrix() @ prev.rotation, atol=1e-12)
    np.testing.assert_allclose(new.velocity, new.translation - prev.translation, atol=1e-15)
    assert new.previous is not None and new.previous.previous is None
    np.testing.assert_array_equal(new.previous.translation, prev.translation)
    zt = np.linalg.norm((new.translation - prev.translation - prev.velocity) / st, axis=1)
    zw = np.linalg.norm((new.omega - prev.omega) / sw, axis=1)
    s = rm.tail_scale

    def cdf(x):
        return (1 - tail_weight) * stats.chi.cdf(x, 3) + tail_weight * stats.chi.cdf(x / s, 3)

    assert stats.kstest(zt, cdf).pvalue > 1e-3
    assert stats.kstest(zw, cdf).pvalue > 1e-3
    lp = rm.log_transition(prev, new)
    if tail_weight == 0:
        neg_entropy = -3 * (1 + np.log(2 * np.pi)) - np.sum(np.log(st)) - 3 * np.log(sw)
        assert abs(lp.mean() - neg_entropy) < 5 * lp.std() / np.sqrt(n), (lp.mean(), neg_entropy)
    else:
        wide_t, wide_w = zt > 6, zw > 6          # beyond 6 sigma: almost only the wide component
        assert abs(wide_t.mean() - wide_w.mean()) < 0.01
        assert abs(np.mean(wide_t & wide_w) - wide_t.mean() * wide_w.mean()) < 0.003


# -- 5. Kabsch -----------------------------------------------------------------------------------
def test_kabsch_recovers_rotations_and_translations_exactly():
    rng = np.random.default_rng(0)
    n, j = 50, 6
    target = rng.normal(size=(j, 3))
    rot = Rotation.random(n, random_state=1).as_matrix()
    trans = rng.normal(size=(n, 3))
    local = np.einsum("nba,njb->nja", rot, target[None] - trans[:, None])     # R^T (target - t)
    for weights in (np.ones(j), rng.uniform(0.1, 2.0, j)):
        r, t = kabsch(local, target, weights)
        np.testing.assert_allclose(r, rot, atol=1e-10)
        np.testing.assert_allclose(t, trans, atol=1e-10)


def test_kabsch_is_proper_and_optimal_for_reflected_points():
    """Points mirrored through a plane: the unconstrained least-squares map is a
    reflection (det -1); Kabsch's is the best proper rotation (scipy's
    ``Rotation.align_vectors`` as the reference)."""
    rng = np.random.default_rng(2)
    n, j = 20, 6
    target = rng.normal(size=(j, 3))
    local = np.stack([(target * [-1.0, 1.0, 1.0]) @ Rotation.random(random_state=10 + i).as_matrix().T
                      + 0.01 * rng.normal(size=(j, 3)) for i in range(n)])
    weights = rng.uniform(0.5, 1.5, j)
    r, t = kabsch(local, target, weights)
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-10)
    np.testing.assert_allclose(np.einsum("nij,nkj->nik", r, r), np.broadcast_to(np.eye(3), (n, 3, 3)), atol=1e-10)
    w = weights / weights.sum()
    for i in range(n):
        cl, ct = w @ local[i], w @ target
        h = (local[i] - cl).T @ np.diag(w) @ (target - ct)
        u_, _, vt = np.linalg.svd(h)
        assert np.linalg.det(vt.T @ u_.T) < 0              # the reflection case is exercised
        ref, _ = Rotation.align_vectors(target - ct, local[i] - cl, weights)
        np.testing.assert_allclose(r[i], ref.as_matrix(), atol=1e-8)
        np.testing.assert_allclose(t[i], ct - r[i] @ cl, atol=1e-12)


def test_kabsch_ignores_points_of_zero_weight():
    rng = np.random.default_rng(4)
    n, j = 10, 5
    target = rng.normal(size=(j, 3))
    local = target[None] @ Rotation.random(n, random_state=5).as_matrix() + 0.05 * rng.normal(size=(n, j, 3))
    weights = rng.uniform(0.5, 1.5, j)
    r, t = kabsch(local, target, weights)
    junk_local = np.concatenate([local, 100 * rng.normal(size=(n, 3, 3))], axis=1)
    junk_target = np.concatenate([target, -50 * rng.normal(size=(3, 3))])
    r2, t2 = kabsch(junk_local, junk_target, np.concatenate([weights, np.zeros(3)]))
    np.testing.assert_allclose(r2, r, atol=1e-12)
    np.testing.assert_allclose(t2, t, atol=1e-12)


# -- 6. the initialisation from triangulation ---------------------------------------------------
def _clean_noise():
    """The multiview scenario's detector noise (5 px mean, COCO-shaped) without dropout or outliers."""
    return DetectorNoise(detector_noise(SCENARIOS["multiview"]).sigma_px, 0.0, 0.0, 0.0)


def test_initialisation_recovers_the_skeleton_and_the_first_pose(rig):
    """2 s walks of four subjects at 5 px (no outliers), 4 cameras.  Measured: the worst
    bone off by 7.0 / 7.2 / 10.5 / 6.3 mm, the bones off by 2.7-3.6 mm on average (all
    slightly long: +0.7 to +2.7 mm, the bias of a noisy length); the first pose 22 / 25 /
    25 / 40 mm MPJPE (one frame's triangulation, about 25 mm per joint at 6.3 m); the
    first root velocity within a quarter of the walking speed (a track that starts at
    rest never catches a walking person with a root model of a few millimetres a frame)."""
    noise = _clean_noise()
    worst, mean_err, pose_err, vel_err, speed = [], [], [], [], []
    for s in range(4):
        w = centred(prepare(generate(make_subject(4 + s), "walk", 2.0, 30.0, np.random.default_rng(s)), None))
        kp = simulate(w.positions, rig, noise, np.random.default_rng(10 + s))
        ini = initialise_multiview(kp, rig, noise.sigma_px)
        err = np.abs(ini.lengths - w.lengths) * 1000
        worst.append(err.max())
        mean_err.append(err.mean())
        st = ini.state
        pose = compose(st.rotation[None], st.translation[None], st.directions[None], ini.lengths)[0]
        pose_err.append(1000 * np.linalg.norm(pose - w.positions[0], axis=1).mean())
        # the first velocities: a line through the first frames' triangulated hip centre
        true_v = np.mean(np.diff(w.translation[:8], axis=0), axis=0)
        vel_err.append(1000 * np.linalg.norm(st.velocity - true_v))
        speed.append(1000 * np.linalg.norm(true_v))
        assert ini.points.shape == w.positions.shape
    assert max(worst) < 12.0, worst
    assert max(mean_err) < 5.0, mean_err
    assert np.mean(pose_err) < 40.0 and max(pose_err) < 50.0, pose_err
    assert max(vel_err) < 0.25 * min(speed), (vel_err, speed)       # walking at ~40 mm a frame


def test_initialisation_refuses_one_camera_and_names_a_joint_never_seen(walk, rig):
    noise = _clean_noise()
    kp = simulate(walk.positions[:20], rig, noise, np.random.default_rng(0))
    one = CameraRig([list(rig)[0]])
    with pytest.raises(ValueError, match="at least two cameras"):
        initialise_multiview(Keypoints2D(kp.uv[:1], kp.visible[:1]), one, noise.sigma_px)
    vis = kp.visible.copy()
    vis[:, :, JOINT_INDEX["lwrist"]] = False
    # the skeleton is measured first: the error names the bone the unseen joint ends
    with pytest.raises(ValueError, match="never triangulated") as err:
        initialise_multiview(Keypoints2D(kp.uv, vis), rig, noise.sigma_px)
    assert "lforearm" in str(err.value) and "lupperarm" not in str(err.value)
    # the first pose names the joint itself
    points = walk.positions[:5].copy()
    points[:, JOINT_INDEX["lwrist"]] = np.nan
    with pytest.raises(ValueError, match="lwrist"):
        first_pose(points)


def test_default_skeleton_scales_and_refuses_heights_that_are_not_a_persons():
    np.testing.assert_array_equal(default_lengths(), DEFAULT_LENGTHS)
    assert skeleton_height(DEFAULT_LENGTHS) == pytest.approx(DEFAULT_HEIGHT)
    tall = default_lengths(1.8)
    ratio = tall / DEFAULT_LENGTHS
    np.testing.assert_allclose(ratio, ratio[0])                                   # every bone scaled alike
    assert ratio[0] > 1.8 / DEFAULT_HEIGHT        # the bones take all the extra height, the feet none
    np.testing.assert_allclose(tall[:3], tall[3:6])                               # left-right symmetric
    for bad in (0.3, 3.0, float("nan")):
        with pytest.raises(ValueError, match="--height"):
            default_lengths(bad)


def test_default_skeleton_has_the_height_asked_for():
    for h in (1.0, 1.5, 1.8, 2.0):
        assert skeleton_height(default_lengths(h)) == pytest.approx(h, abs=1e-9)


# -- 7. nothing from the truth reaches the filter; 8. a seed fixes a run --------------------------
def _short_track(prep, prior, seed=0, keypoints=None, rig=None, oracle_root=False, n=30):
    return track_prepared(prep, prior, SCENARIOS["multiview"], n, seed=seed, oracle_root=oracle_root,
                          proposal="partitioned", moves=1, max_frames=20, keypoints=keypoints, rig=rig)


def test_the_truth_only_scores(walk, rig, small_prior):
    """The same detections, two recordings that differ in everything but them (positions
    shifted by a metre, root and bone directions scrambled, other bone lengths): the
    estimates are identical, the scores are not.  With the oracle root (the ablation that
    does hand the truth to the filter) they differ, so the check can see a leak."""
    kp = simulate(walk.positions[:20], rig, detector_noise(SCENARIOS["multiview"]), np.random.default_rng(0))
    rng = np.random.default_rng(1)
    shift = np.array([1.0, 0.2, -0.5])
    other = replace(walk, positions=walk.positions + shift, translation=walk.translation + shift,
                    rotation=Rotation.random(len(walk.rotation), random_state=2).as_matrix(),
                    directions=walk.directions[rng.permutation(len(walk.directions))],
                    lengths=walk.lengths * 1.1)
    a, sa = _short_track(walk, small_prior, keypoints=kp, rig=rig)
    b, sb = _short_track(other, small_prior, keypoints=kp, rig=rig)
    np.testing.assert_array_equal(a.estimates, b.estimates)
    np.testing.assert_array_equal(a.best, b.best)
    np.testing.assert_array_equal(a.spread, b.spread)
    # scored against a truth a metre away (measured: 88 mm against 1.2 m)
    assert sb["mpjpe_mm"] > sa["mpjpe_mm"] + 500.0, (sa, sb)
    oa, _ = _short_track(walk, small_prior, keypoints=kp, rig=rig, oracle_root=True)
    ob, _ = _short_track(other, small_prior, keypoints=kp, rig=rig, oracle_root=True)
    assert np.abs(oa.estimates - ob.estimates).max() > 0.1


def test_the_same_seed_gives_the_same_track_another_seed_another(walk, rig, small_prior):
    a, sa = _short_track(walk, small_prior, seed=3)
    b, sb = _short_track(walk, small_prior, seed=3)
    c, _ = _short_track(walk, small_prior, seed=4)
    np.testing.assert_array_equal(a.estimates, b.estimates)
    np.testing.assert_array_equal(a.root_observed, b.root_observed)
    assert sa["mpjpe_mm"] == sb["mpjpe_mm"]
    assert np.abs(a.estimates - c.estimates).max() > 1e-6
    # given detections, the seed fixes the filter's own draws
    kp = simulate(walk.positions[:20], rig, detector_noise(SCENARIOS["multiview"]), np.random.default_rng(0))
    d, _ = _short_track(walk, small_prior, seed=3, keypoints=kp, rig=rig)
    e, _ = _short_track(walk, small_prior, seed=3, keypoints=kp, rig=rig)
    f, _ = _short_track(walk, small_prior, seed=5, keypoints=kp, rig=rig)
    np.testing.assert_array_equal(d.estimates, e.estimates)
    assert np.abs(d.estimates - f.estimates).max() > 1e-6
