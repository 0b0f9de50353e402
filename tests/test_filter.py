"""The particle filter: it tracks, survives missing detections, and is reproducible."""
import functools

import numpy as np
import pytest

from observations.camera import CameraRig
from observations.keypoints import DetectorNoise, KeypointLikelihood, simulate
from priors.diffusion import LocalDiffusion
from tracker import body
from tracker.data.dataset import pose_pairs, prepare
from priors.manifold import assume_valid
from tracker.filter.model import Frame
from tracker.filter.moves import ResampleMove
from tracker.filter.particle import InitialState, ParticleFilter
from tracker.filter.state import ParticleState
from tracker.metrics import mpjpe, per_frame_error
from tracker.filter.root import ConstantVelocityRoot
from tracker.data.synthetic import generate, make_subject


@pytest.fixture(scope="module")
def setup():
    return _setup()


def _setup():
    subj = make_subject(1)
    train = [prepare(generate(subj, a, 6.0, 30.0, np.random.default_rng(i)), None)
             for i, a in enumerate(["walk", "run", "wave"])]
    prior = LocalDiffusion(body.fitted_pose_manifold).fit(*_xy(pose_pairs(train)))
    test = prepare(generate(subj, "walk", 1.5, 30.0, np.random.default_rng(99)), None)
    rig = CameraRig.default(4)
    noise = DetectorNoise(sigma_px=2.0, dropout_rate=0.0, outlier_rate=0.0, swap_rate=0.0)
    kp = simulate(test.positions, rig, noise, np.random.default_rng(5))
    lik = KeypointLikelihood(rig, sigma_px=2.0, outlier_rate=0.01)
    root = ConstantVelocityRoot().fit([(p.rotation, p.translation) for p in train])
    return prior, test, kp, lik, root


def _xy(pairs):
    return pairs.poses, pairs.next_poses


class GuidedPrior:
    """A proposal centred on the true next pose (noise ``sigma`` rad): it isolates the
    filter's weighting, estimation and resampling from the quality of a learned prior."""

    def __init__(self, truth_dirs, manifold, sigma=0.03):
        self.truth, self.manifold_, self.sigma, self.k = truth_dirs, manifold, sigma, 0

    def sample(self, poses, rng):
        self.k += 1
        target = np.broadcast_to(self.truth[self.k], poses.shape)
        v = self.manifold_.log(target, poses) + self.sigma * rng.standard_normal((len(poses), self.manifold_.dim))
        return self.manifold_.exp(v, poses)


def _run(setup, seed=0, n=200, kp=None, lik=None, known_root=True, guided=True, **kw):
    prior, test, kp0, lik0, root = setup
    if guided:
        prior = GuidedPrior(test.directions, prior.manifold_)
    pf = ParticleFilter(prior, lik or lik0, body.BodyModel(test.lengths), n, root_model=root, **kw)
    init = InitialState.from_decomposition(test.rotation, test.translation, test.directions)
    rt = (test.rotation, test.translation) if known_root else None
    return pf.run(kp or kp0, init, np.random.default_rng(seed), root_truth=rt)


def test_tracks_with_accurate_detections(setup):
    res = _run(setup)
    truth = setup[1].positions
    err = mpjpe(res.estimates, truth)
    assert err < 30.0, err
    assert np.all(np.isfinite(res.estimates))
    assert res.n_resamples > 0
    # with a flat likelihood nothing is selected: weights stay uniform, no resampling
    class Flat:
        def log_likelihood(self, joints, uv, visible, confidence=None, temperature=1.0):
            return np.zeros(len(joints))
    flat = _run(setup, lik=Flat())
    np.testing.assert_allclose(flat.ess, 200.0)
    assert flat.n_resamples == 0


def test_tracks_with_the_root_model(setup):
    # a likelihood as broad as a real detector's errors (10 px) keeps several particles
    # alive; with 2 px the weights collapse onto one particle every frame
    lik = KeypointLikelihood(setup[3].rig, sigma_px=10.0, outlier_rate=0.01)
    errs = [mpjpe(_run(setup, known_root=False, n=300, lik=lik, seed=s).estimates, setup[1].positions)
            for s in range(3)]
    assert np.mean(errs) < 40.0, errs


def test_runs_with_a_learned_prior(setup):
    res = _run(setup, guided=False, n=100)
    assert np.all(np.isfinite(res.estimates))
    # a blind random walk loses much of the motion, but stays near the body
    assert mpjpe(res.estimates, setup[1].positions) < 200.0


def test_missing_detections_produce_no_nan_and_tracking_recovers(setup):
    prior, test, kp, lik, root = setup
    hole = kp.visible.copy()
    hole[:, 10:20] = False
    kp2 = type(kp)(np.where(hole[..., None], kp.uv, np.nan), hole)
    res = _run(setup, kp=kp2)
    assert np.all(np.isfinite(res.estimates)) and np.all(np.isfinite(res.ess))
    err = per_frame_error(res.estimates, test.positions)
    assert err[35:].mean() < 40.0


def test_degenerate_weights_keep_previous_weights(setup):
    prior, test, kp, lik, root = setup

    class Broken:
        """Returns -inf or NaN for frames 5-9, else the real likelihood."""
        def __init__(self):
            self.calls = 0

        def log_likelihood(self, joints, uv, visible, confidence=None, temperature=1.0):
            self.calls += 1
            if 6 <= self.calls <= 10:
                return np.full(len(joints), -np.inf if self.calls % 2 else np.nan)
            return lik.log_likelihood(joints, uv, visible)

    res = _run(setup, lik=Broken())
    assert res.degenerate[5:10].all() and not res.degenerate[:5].any()
    assert np.all(np.isfinite(res.estimates))
    assert np.all(res.log_evidence[5:10] == 0.0)


def test_same_seed_same_estimates_other_seed_differs(setup):
    a, b, c = _run(setup, seed=3, n=50), _run(setup, seed=3, n=50), _run(setup, seed=4, n=50)
    np.testing.assert_array_equal(a.estimates, b.estimates)
    assert np.abs(a.estimates - c.estimates).max() > 1e-6


def test_annealing_raises_ess_after_weighting(setup):
    plain = _run(setup, n=200, guided=False)
    annealed = _run(setup, n=200, anneal_layers=3, guided=False)
    assert np.all(np.isfinite(annealed.estimates))
    assert np.median(annealed.ess) > np.median(plain.ess)


def test_bad_input(setup):
    prior, test, kp, lik, root = setup
    with pytest.raises(ValueError, match="n_particles"):
        ParticleFilter(prior, lik, body.BodyModel(test.lengths), 0)
    with pytest.raises(ValueError, match="resampling"):
        ParticleFilter(prior, lik, body.BodyModel(test.lengths), 10, resampling="magic")
    pf = ParticleFilter(prior, lik, body.BodyModel(test.lengths), 10, root_model=root)
    init = InitialState.from_decomposition(test.rotation, test.translation, test.directions)
    short = type(kp)(kp.uv[:, :1], kp.visible[:, :1])
    with pytest.raises(ValueError, match="at least 2 frames"):
        pf.run(short, init, np.random.default_rng(0))
    with pytest.raises(ValueError, match="keypoints"):
        pf.run(type("K", (), {"uv": kp.uv[..., :1], "visible": kp.visible})(), init, np.random.default_rng(0))
    for bad in (test.lengths[:5], np.where(np.arange(14) == 3, np.nan, test.lengths), -test.lengths):
        with pytest.raises(ValueError, match="set_lengths: expected 14 positive bone lengths"):
            pf.set_lengths(bad)
    from tracker.filter.recovery import DetectionReseeder

    pf = ParticleFilter(prior, lik, body.BodyModel(test.lengths), 10, root_model=root,
                        reseeder=DetectionReseeder(lik.rig, test.lengths))
    pf.set_lengths(test.lengths * 1.1)                     # the next frames' skeleton, the reseeder's too
    np.testing.assert_allclose(pf.body.lengths, test.lengths * 1.1)
    np.testing.assert_allclose(pf.reseeder.lengths, test.lengths * 1.1)


# -- partitioned sampling ----------------------------------------------------------------
def test_partitioned_tracks_and_beats_the_bootstrap_filter_with_a_blind_prior(setup):
    truth = setup[1].positions
    guided = _run(setup, n=100, proposal="partitioned")
    assert mpjpe(guided.estimates, truth) < 20.0
    assert guided.n_resamples == len(truth)          # every frame ends resampled
    boot = [mpjpe(_run(setup, guided=False, n=100, seed=s).estimates, truth) for s in range(2)]
    part = [mpjpe(_run(setup, guided=False, n=100, seed=s, proposal="partitioned").estimates, truth)
            for s in range(2)]
    assert np.mean(part) < 0.7 * np.mean(boot), (part, boot)


def test_partitioned_ess_is_per_group_and_larger(setup):
    boot = _run(setup, n=200, guided=False)
    part = _run(setup, n=200, guided=False, proposal="partitioned")
    assert np.all((part.ess >= 1.0) & (part.ess <= 200.0))
    assert np.median(part.ess) > 3 * np.median(boot.ess)


def test_partitioned_estimate_agrees_with_a_large_bootstrap_filter(setup):
    """One frame from a spread-out start under a broad likelihood: both filters estimate
    the same posterior mean, the bootstrap one with 10x the particles."""
    prior, test, kp, lik, root = setup
    broad = KeypointLikelihood(lik.rig, sigma_px=40.0, outlier_rate=0.01)
    short = type(kp)(kp.uv[:, :2], kp.visible[:, :2])

    def first_frame(n, proposal, seed, likelihood=broad):
        pf = ParticleFilter(prior, likelihood, body.BodyModel(test.lengths), n, proposal=proposal)
        init = InitialState.from_decomposition(test.rotation, test.translation, test.directions)
        res = pf.run(short, init, np.random.default_rng(seed), init_noise=0.4,
                     root_truth=(test.rotation, test.translation))
        return res.estimates[0]

    ref = first_frame(40000, "bootstrap", 1)
    est = first_frame(4000, "partitioned", 2)
    flat = KeypointLikelihood(lik.rig, sigma_px=1e5, outlier_rate=0.01)
    prior_mean = first_frame(40000, "bootstrap", 3, flat)
    moved = np.linalg.norm(ref - prior_mean, axis=1)
    err = np.linalg.norm(est - ref, axis=1)
    assert moved.mean() > 0.02          # the likelihood moves the estimate by centimetres
    assert err.max() < 0.5 * moved.max() and err.mean() < 0.5 * moved.mean(), (err, moved)


def test_partitioned_survives_missing_detections(setup):
    prior, test, kp, lik, root = setup
    hole = kp.visible.copy()
    hole[:, 10:20] = False
    kp2 = type(kp)(np.where(hole[..., None], kp.uv, np.nan), hole)
    res = _run(setup, kp=kp2, proposal="partitioned")
    assert res.degenerate[10:20].all() and not res.degenerate[:10].any()
    assert np.all(np.isfinite(res.estimates)) and np.all(res.log_evidence[10:20] == 0.0)
    assert per_frame_error(res.estimates, test.positions)[35:].mean() < 40.0


def test_partitioned_same_seed_same_estimates(setup):
    a, b = (_run(setup, seed=3, n=50, guided=False, proposal="partitioned") for _ in range(2))
    c = _run(setup, seed=4, n=50, guided=False, proposal="partitioned")
    np.testing.assert_array_equal(a.estimates, b.estimates)
    assert np.abs(a.estimates - c.estimates).max() > 1e-6


def test_partitioned_bad_input(setup):
    prior, test, kp, lik, root = setup
    bm = body.BodyModel(test.lengths)
    with pytest.raises(ValueError, match="proposal"):
        ParticleFilter(prior, lik, bm, 10, proposal="magic")
    with pytest.raises(ValueError, match="annealing"):
        ParticleFilter(prior, lik, bm, 10, proposal="partitioned", anneal_layers=2)

    class WholeBodyOnly:
        def log_likelihood(self, joints, uv, visible, confidence=None, temperature=1.0):
            return np.zeros(len(joints))

    with pytest.raises(ValueError, match="per_keypoint"):
        ParticleFilter(prior, WholeBodyOnly(), bm, 10, proposal="partitioned")


def test_partitioned_tracks_with_the_root_model(setup):
    # the torso stage weights the root by the pelvis, hip and neck keypoints
    lik = KeypointLikelihood(setup[3].rig, sigma_px=10.0, outlier_rate=0.01)
    truth = setup[1].positions
    err = {p: [mpjpe(_run(setup, known_root=False, n=300, lik=lik, seed=s, proposal=p).estimates, truth)
               for s in range(3)] for p in ("bootstrap", "partitioned")}
    assert np.mean(err["partitioned"]) < 25.0, err
    assert np.mean(err["partitioned"]) < np.mean(err["bootstrap"]), err


# -- Metropolis-Hastings moves -------------------------------------------------------------
def _blind(kp):
    """The detections with nothing visible: the likelihood is flat."""
    return type(kp)(kp.uv, np.zeros_like(kp.visible))


def test_moves_leave_the_prior_invariant_when_the_likelihood_is_flat(setup):
    """With nothing seen the target is the prior itself: particles drawn from it stay
    distributed as it after several sweeps (a kernel without the prior's ratio would
    widen them by the random walk's variance: steps of 1.5 sigma, five sweeps)."""
    prior, test, kp, lik, root = setup
    n, m = 4000, prior.manifold_
    pf = ParticleFilter(prior, lik, body.BodyModel(test.lengths), n, moves=5)
    pf.mover.prepare()
    assert pf.mover.own                # local diffusion: one factor per bone
    rng = np.random.default_rng(0)
    x0 = np.repeat(test.directions[10][None], n, axis=0)
    dirs = prior.sample(x0, rng)
    from tracker.filter.root import RootState
    state = RootState.repeat(test.rotation[10], test.translation[10], n)
    blind = _blind(kp)
    steps = np.array([1.5 * np.mean(prior.sigma_[b[1]]) for b in pf.mover.blocks])
    with assume_valid():
        after, _, ll, rate = pf.mover.move(ParticleState(state, dirs, x0, x0),
                                           Frame(blind.uv[:, 11], blind.visible[:, 11], None), rng, steps)
    moved = after.directions
    assert np.all(ll == 0.0)
    assert np.all((rate > 0.05) & (rate < 0.95))       # the chain moved
    v = m.log(moved, x0)
    ratio = np.std(v, axis=0) / prior.sigma_
    assert np.all(np.abs(ratio - 1.0) < 0.08), ratio
    assert abs(np.mean(ratio) - 1.0) < 0.02
    assert np.max(np.abs(np.mean(v, axis=0) / prior.sigma_)) < 0.08
    assert np.mean(np.abs(m.log(moved, dirs)) > 0) > 0.5   # most particles did move


def test_moves_lower_the_error_with_few_particles(setup):
    """30 particles of a blind random walk: the bootstrap filter loses the body, moves
    towards the posterior keep more of it (over five seeds 98 / 91 / 95 / 91 / 109 mm
    without, 92 / 63 / 65 / 94 / 69 with five sweeps)."""
    truth = setup[1].positions
    plain = [mpjpe(_run(setup, seed=s, n=30, guided=False).estimates, truth) for s in range(5)]
    moved = [mpjpe(_run(setup, seed=s, n=30, guided=False, moves=5).estimates, truth) for s in range(5)]
    assert np.mean(moved) < 0.85 * np.mean(plain), (plain, moved)
    assert np.median(moved) < np.min(plain), (plain, moved)


def test_move_steps_adapt_to_the_acceptance_asked_for(setup):
    res = _run(setup, n=50, guided=False, proposal="partitioned", moves=1, move_acceptance=0.3)
    assert res.acceptance.shape == (len(setup[1].positions), 12)
    assert np.all(np.isnan(res.acceptance[0]))
    late = res.acceptance[len(res.acceptance) // 2:]
    assert 0.15 < np.mean(late) < 0.45
    assert _run(setup, n=20, guided=False).acceptance.shape[1] == 0


def test_moves_with_a_second_order_prior_are_reproducible(setup):
    from priors.momentum import MomentumPrior
    from tracker.data.dataset import pose_triples

    prior, test, kp, lik, root = setup
    subj = make_subject(1)
    train = [prepare(generate(subj, a, 6.0, 30.0, np.random.default_rng(i)), None)
             for i, a in enumerate(["walk", "run", "wave"])]
    tr = pose_triples(train)
    mom = MomentumPrior(LocalDiffusion(body.fitted_pose_manifold)).fit(tr.poses, tr.next_poses, tr.previous_poses)
    init = InitialState.from_decomposition(test.rotation, test.translation, test.directions)
    rt = (test.rotation, test.translation)
    runs = [ParticleFilter(mom, lik, body.BodyModel(test.lengths), 40, moves=1, proposal="partitioned")
            .run(kp, init, np.random.default_rng(s), root_truth=rt) for s in (1, 1, 2)]
    np.testing.assert_array_equal(runs[0].estimates, runs[1].estimates)
    # each move's factors, kept from move to move, are those recomputed at every move
    recomputed = ParticleFilter(mom, lik, body.BodyModel(test.lengths), 40, moves=1, proposal="partitioned")
    recomputed.mover.prepare = functools.partial(ResampleMove.prepare, recomputed.mover, own=False)
    again = recomputed.run(kp, init, np.random.default_rng(1), root_truth=rt)
    np.testing.assert_allclose(again.estimates, runs[0].estimates, rtol=0, atol=1e-9)
    assert np.abs(runs[0].estimates - runs[2].estimates).max() > 1e-6
    assert np.all(np.isfinite(runs[0].estimates))
    assert 0.1 < np.nanmean(runs[0].acceptance) < 0.6


def test_moves_bad_input(setup):
    prior, test, kp, lik, root = setup
    b = body.BodyModel(test.lengths)
    with pytest.raises(ValueError, match="moves must be"):
        ParticleFilter(prior, lik, b, 10, moves=-1)
    with pytest.raises(ValueError, match="move_acceptance"):
        ParticleFilter(prior, lik, b, 10, moves=1, move_acceptance=1.0)
    with pytest.raises(ValueError, match="log_prob"):
        ParticleFilter(GuidedPrior(test.directions, prior.manifold_), lik, b, 10, moves=1)
    with pytest.raises(ValueError, match="per_keypoint"):
        ParticleFilter(prior, type("L", (), {"log_likelihood": lik.log_likelihood})(), b, 10, moves=1)
