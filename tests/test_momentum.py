"""Second-order priors: damped constant velocity with a first-order fallback."""
import numpy as np
import pytest

from observations.camera import CameraRig
from observations.keypoints import DetectorNoise, KeypointLikelihood, simulate
from priors.base import default_manifold
from priors.diffusion import LocalDiffusion
from priors.momentum import MomentumPrior, fit_damping, fit_mixing_weight
from tracker import body
from tracker.data.dataset import pose_triples, prepare
from tracker.filter.particle import InitialState, ParticleFilter
from tracker.metrics import mpjpe
from tracker.data.synthetic import generate, make_subject

A_TRUE = np.array([0.9, 0.5, 0.0, 0.7, 0.95, 0.3])
SIGMA = np.array([0.02, 0.02, 0.05, 0.05, 0.01, 0.01])   # per coordinate: one sigma per bone


def _ar1_motion(n_seq=40, length=60, seed=0, resets=0.0):
    """Three free bones moving by v_t = A tau_t + noise: triples with known A and sigma.
    With probability ``resets`` a step forgets its velocity: v_t ~ N(0, (3 sigma)^2)."""
    rng = np.random.default_rng(seed)
    ref = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    m = default_manifold(ref[None])
    prev, cur, nxt = [], [], []
    for _ in range(n_seq):
        x0 = m.exp(0.3 * rng.standard_normal((1, m.dim)), ref[None])
        x1 = m.exp(0.05 * rng.standard_normal((1, m.dim)), x0)
        xs = [x0, x1]
        for _ in range(length):
            tau = -m.log(xs[-2], xs[-1])
            v = A_TRUE * tau + SIGMA * rng.standard_normal((1, m.dim))
            if rng.random() < resets:
                v = 3 * SIGMA * rng.standard_normal((1, m.dim))
            xs.append(m.exp(v, xs[-1]))
        xs = np.concatenate(xs)
        prev.append(xs[:-2])
        cur.append(xs[1:-1])
        nxt.append(xs[2:])
    return m, np.concatenate(prev), np.concatenate(cur), np.concatenate(nxt)


@pytest.fixture(scope="module")
def fitted():
    m, prev, cur, nxt = _ar1_motion()
    return m, MomentumPrior(LocalDiffusion(m), reset=0.2).fit(cur, nxt, prev), (prev, cur, nxt)


def test_recovers_the_damping_and_the_residual_noise(fitted):
    m, prior, (prev, cur, nxt) = fitted
    # least squares: the standard error of a_i is about sqrt(1 - a_i^2) / sqrt(n)
    np.testing.assert_allclose(prior.damping_, A_TRUE, atol=4 / np.sqrt(len(cur)))
    np.testing.assert_allclose(prior.residual_.sigma_, SIGMA, rtol=0.05)
    # the first-order component is the plain fit of the steps, wider than the residual
    plain = LocalDiffusion(m).fit(cur, nxt)
    np.testing.assert_allclose(prior.first_.sigma_, plain.sigma_)
    # every bone has a persistent coordinate: it moves more than its innovations
    assert np.all(prior.first_.sigma_ > 1.15 * prior.residual_.sigma_)
    assert not hasattr(prior.base, "sigma_")          # the object passed in is left unfitted


def test_constant_speed_geodesic_is_predicted_by_the_last_step():
    # along a great circle at constant speed, -log_x(previous) equals log_x(next)
    m = default_manifold(np.array([[[1.0, 0.0, 0.0]]]))
    t = 0.13 * np.arange(3)
    xs = np.stack([np.cos(t), np.sin(t), np.zeros(3)], axis=-1)[:, None, :]
    np.testing.assert_allclose(-m.log(xs[:1], xs[1:2]), m.log(xs[2:], xs[1:2]), atol=1e-12)
    tau = -m.log(xs[:1], xs[1:2])
    moving = np.abs(tau[0]) > 1e-6
    assert moving.any()
    np.testing.assert_allclose(fit_damping(m.log(xs[2:], xs[1:2]), tau)[moving], 1.0)


def _gauss(x, s):
    return np.sum(-0.5 * (x / s) ** 2 - np.log(s) - 0.5 * np.log(2 * np.pi), axis=-1)


def test_log_prob_is_the_closed_form_mixture_and_samples_agree(fitted):
    m, prior, (prev, cur, nxt) = fitted
    x, p, y = cur[:50], prev[:50], nxt[:50]
    v, tau = m.log(y, x), -m.log(p, x)
    e, sr, sf = prior.reset_, prior.residual_.sigma_, prior.first_.sigma_
    closed = np.logaddexp(np.log1p(-e) + _gauss(v - prior.damping_ * tau, sr), np.log(e) + _gauss(v, sf))
    np.testing.assert_allclose(prior.log_prob(x, y, p), closed, rtol=1e-9, atol=1e-9)
    # Monte Carlo: the mixture's mean and variance per coordinate
    n = 40000
    rng = np.random.default_rng(1)
    xx, pp = np.repeat(x[:1], n, axis=0), np.repeat(p[:1], n, axis=0)
    steps = m.log(prior.sample(xx, rng, previous=pp), xx)
    mu = prior.damping_ * tau[0]
    mean = (1 - e) * mu
    var = (1 - e) * (sr ** 2 + mu ** 2) + e * sf ** 2 - mean ** 2
    np.testing.assert_allclose(steps.mean(axis=0), mean, atol=5 * np.sqrt(var.max() / n))
    np.testing.assert_allclose(steps.var(axis=0), var, rtol=0.05)


def test_reset_weight_zero_and_one_are_the_two_components(fitted):
    m, prior, (prev, cur, nxt) = fitted
    x, p, y = cur[:30], prev[:30], nxt[:30]
    r = m.exp(m.log(y, x) - prior.damping_ * -m.log(p, x), x)
    pure = MomentumPrior(LocalDiffusion(m), reset=0.0).fit(cur, nxt, prev)
    np.testing.assert_allclose(pure.log_prob(x, y, p), pure.residual_.log_prob(x, r), atol=1e-12)
    first = MomentumPrior(LocalDiffusion(m), reset=1.0).fit(cur, nxt, prev)
    np.testing.assert_allclose(first.log_prob(x, y, p), first.first_.log_prob(x, y), atol=1e-12)
    a = first.sample(x, np.random.default_rng(4), previous=p)
    b = first.first_.sample(x, np.random.default_rng(4))
    assert a.shape == x.shape and np.all(np.isfinite(a))
    # reset 1 ignores the previous pose: the samples do not depend on it
    np.testing.assert_allclose(first.sample(x, np.random.default_rng(4), previous=x), a, atol=1e-12)
    assert b.shape == a.shape


def test_fitted_mixing_weight_recovers_a_known_mixture():
    rng = np.random.default_rng(3)
    n, e = 20000, 0.3
    wide = rng.random(n) < e
    x = np.where(wide, 3.0 * rng.standard_normal(n), rng.standard_normal(n))
    got = fit_mixing_weight(_gauss(x[:, None], 1.0), _gauss(x[:, None], 3.0))
    assert got == pytest.approx(e, abs=0.02)
    with pytest.raises(ValueError, match="finite"):
        fit_mixing_weight(np.array([0.0, -np.inf]), np.zeros(2))
    with pytest.raises(ValueError, match="same length"):
        fit_mixing_weight(np.zeros(3), np.zeros(2))


def test_reset_fit_is_the_likelihood_maximum():
    m, prev, cur, nxt = _ar1_motion(resets=0.2)
    prior = MomentumPrior(LocalDiffusion(m), reset="fit").fit(cur, nxt, prev)
    assert 0.05 < prior.reset_ < 0.6
    best, fitted = np.mean(prior.log_prob(cur, nxt, prev)), prior.reset_
    for other in (0.8 * fitted, 1.2 * fitted):
        prior.reset_ = other
        assert np.mean(prior.log_prob(cur, nxt, prev)) < best
    # without resets in the data the weight is smaller
    m, prev, cur, nxt = _ar1_motion()
    assert MomentumPrior(LocalDiffusion(m), reset="fit").fit(cur, nxt, prev).reset_ < fitted


def test_without_a_previous_pose_the_momentum_is_zero(fitted):
    m, prior, (prev, cur, nxt) = fitted
    x, y = cur[:30], nxt[:30]
    np.testing.assert_allclose(prior.log_prob(x, y), prior.log_prob(x, y, x), atol=1e-12)
    np.testing.assert_allclose(prior.sample(x, np.random.default_rng(5)),
                               prior.sample(x, np.random.default_rng(5), previous=x), atol=1e-12)


def test_inflation_widens_both_components(fitted):
    m, prior, (prev, cur, nxt) = fitted
    x, p, y = cur[:40], prev[:40], nxt[:40]
    lp1 = prior.log_prob(x, y, p)
    prior.inflation = 4.0
    try:
        lp4 = prior.log_prob(x, y, p)
        assert prior.residual_.inflation == prior.first_.inflation == 4.0
        # wider in every direction: a step of the fitted mean scores lower by about log 4 per bone
        x0 = np.repeat(x[:1], 2, axis=0)
        y0 = m.exp(np.repeat(prior.damping_ * -m.log(p[:1], x[:1]), 2, axis=0), x0)
        peak4 = prior.log_prob(x0, y0, np.repeat(p[:1], 2, axis=0))[0]
        assert not np.allclose(lp4, lp1)
    finally:
        prior.inflation = 1.0
    np.testing.assert_allclose(prior.log_prob(x, y, p), lp1)
    peak1 = prior.log_prob(x0, y0, np.repeat(p[:1], 2, axis=0))[0]
    assert peak1 - peak4 == pytest.approx(m.dim / 2 * np.log(4.0), abs=0.3)


def test_bad_input(fitted):
    m, prior, (prev, cur, nxt) = fitted
    with pytest.raises(ValueError, match="previous_poses"):
        MomentumPrior(LocalDiffusion(m)).fit(cur, nxt, None)
    with pytest.raises(ValueError, match="reset"):
        MomentumPrior(LocalDiffusion(m), reset=1.5).fit(cur, nxt, prev)
    with pytest.raises(ValueError, match="not fitted"):
        MomentumPrior(LocalDiffusion(m)).sample(cur[:2], np.random.default_rng(0))
    with pytest.raises(ValueError, match="shape"):
        prior.sample(cur[:4], np.random.default_rng(0), previous=prev[:3])
    bad = prev[:4].copy()
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match="previous poses"):
        prior.sample(cur[:4], np.random.default_rng(0), previous=bad)
    prior.inflation = 0.0
    try:
        with pytest.raises(ValueError, match="inflation"):
            prior.sample(cur[:4], np.random.default_rng(0))
    finally:
        prior.inflation = 1.0


def test_pose_triples_are_consecutive_frames():
    seq = prepare(generate(make_subject(2), "walk", 1.0, 30.0, np.random.default_rng(0)), None)
    tr = pose_triples([seq])
    assert len(tr.poses) == len(seq.directions) - 2 and tr.n_dropped == 0
    np.testing.assert_array_equal(tr.previous_poses[1:], tr.poses[:-1])
    np.testing.assert_array_equal(tr.next_poses[:-1], tr.poses[1:])
    with pytest.raises(ValueError, match="three"):
        pose_triples([prepare(generate(make_subject(2), "walk", 2 / 30, 30.0, np.random.default_rng(0)), None)])


class _Spy:
    """A second-order prior that records what the filter gives it and jitters the poses."""

    order = 2

    def __init__(self, manifold):
        self.manifold_, self.calls = manifold, []

    def sample(self, poses, rng, previous=None):
        out = self.manifold_.exp(0.05 * rng.standard_normal((len(poses), self.manifold_.dim)), poses)
        self.calls.append((poses.copy(), previous.copy(), out.copy()))
        return out


@pytest.mark.parametrize("proposal", ["bootstrap", "partitioned"])
def test_the_filter_hands_each_particle_its_own_previous_pose(proposal):
    subj = make_subject(1)
    test = prepare(generate(subj, "walk", 0.5, 30.0, np.random.default_rng(9)), None)
    rig = CameraRig.default(4)
    kp = simulate(test.positions, rig, DetectorNoise(2.0, 0.0, 0.0, 0.0), np.random.default_rng(1))
    spy = _Spy(body.fitted_pose_manifold(test.directions))
    pf = ParticleFilter(spy, KeypointLikelihood(rig, 2.0, 0.01), body.BodyModel(test.lengths), 50,
                        proposal=proposal)
    init = InitialState.from_decomposition(test.rotation, test.translation, test.directions)
    pf.run(kp, init, np.random.default_rng(0), root_truth=(test.rotation, test.translation))
    poses0, prev0, _ = spy.calls[0]
    np.testing.assert_array_equal(prev0, poses0)                      # the first step starts at rest
    for (poses_a, _, out_a), (poses_b, prev_b, _) in zip(spy.calls, spy.calls[1:]):
        # bone by bone (whole particles in the bootstrap filter), every (previous, current)
        # pair handed over is a (pose, proposal) pair of one particle of the frame before
        per_bone = [slice(None)] if proposal == "bootstrap" else [[b] for b in range(body.N_BONES)]
        for cols in per_bone:
            before = np.concatenate([poses_a[:, cols], out_a[:, cols]], axis=1).reshape(len(out_a), -1)
            now = np.concatenate([prev_b[:, cols], poses_b[:, cols]], axis=1).reshape(len(out_a), -1)
            d = np.abs(now[:, None, :] - before[None, :, :]).max(axis=2)
            assert d.min(axis=1).max() == 0.0
    # resampling did happen: some frame hands over particles in another order
    assert any(not np.array_equal(b[0], a[2]) for a, b in zip(spy.calls, spy.calls[1:]))


def test_momentum_tracks_a_smooth_walk_better():
    subj = make_subject(4)
    train = [prepare(generate(subj, a, 6.0, 30.0, np.random.default_rng(i)), None)
             for i, a in enumerate(["walk", "run", "wave"])]
    tr = pose_triples(train)
    first = LocalDiffusion(body.fitted_pose_manifold)
    pairs = first.fit(tr.poses, tr.next_poses)
    second = MomentumPrior(LocalDiffusion(body.fitted_pose_manifold)).fit(tr.poses, tr.next_poses,
                                                                           tr.previous_poses)
    assert np.mean(second.log_prob(tr.poses, tr.next_poses, tr.previous_poses)) > \
        np.mean(pairs.log_prob(tr.poses, tr.next_poses)) + 5.0
    test = prepare(generate(subj, "walk", 2.0, 30.0, np.random.default_rng(99)), None)
    rig = CameraRig.default(4)
    kp = simulate(test.positions, rig, DetectorNoise(3.0, 0.0, 0.0, 0.0), np.random.default_rng(5))
    lik = KeypointLikelihood(rig, 3.0, 0.01)
    init = InitialState.from_decomposition(test.rotation, test.translation, test.directions)
    err = {}
    for name, prior in (("first", first), ("second", second)):
        err[name] = np.mean([mpjpe(ParticleFilter(prior, lik, body.BodyModel(test.lengths), 200,
                                                  proposal="partitioned").run(
            kp, init, np.random.default_rng(s), root_truth=(test.rotation, test.translation)).estimates,
            test.positions) for s in range(2)])
    assert err["second"] < err["first"], err


def test_loglik_table_scores_first_and_second_order_priors_on_the_same_steps():
    from tracker.loglik import loglik_table

    subj = make_subject(6)
    train = [prepare(generate(subj, a, 4.0, 30.0, np.random.default_rng(i)), None)
             for i, a in enumerate(["walk", "run", "wave"])]
    test = [prepare(generate(make_subject(7), "walk", 3.0, 30.0, np.random.default_rng(9)), None)]
    rows, priors, _ = loglik_table(train, test, kinds=["local", "local+momentum"])
    first, second = rows
    assert first.n_test == second.n_test == len(pose_triples(test).poses)
    assert second.method == "Local diffusion + momentum" and priors["local+momentum"].order == 2
    assert second.test_loglik > first.test_loglik + 5.0
    te = pose_triples(test)
    np.testing.assert_allclose(first.test_loglik, np.mean(priors["local"].log_prob(te.poses, te.next_poses)))


def test_the_loglik_command_takes_second_order_priors(tmp_path, capsys):
    import json

    from tracker.app.cli import main

    out = tmp_path / "ll.json"
    assert main(["loglik", "--train", "synth_00", "synth_01", "--test", "synth_02", "--priors",
                 "local,local+momentum", "--json", str(out)]) == 0
    rows = json.loads(out.read_text())["rows"]
    assert [r["kind"] for r in rows] == ["local", "local+momentum"]
    assert rows[1]["test_loglik"] > rows[0]["test_loglik"]
    assert "Local diffusion + momentum" in capsys.readouterr().out


def test_the_loglik_table_refuses_an_unknown_prior_before_fitting():
    from tracker.loglik import loglik_table

    seq = [prepare(generate(make_subject(6), "walk", 1.0, 30.0, np.random.default_rng(0)), None)]
    with pytest.raises(ValueError, match="unknown prior 'magic\\+momentum'"):
        loglik_table(seq, seq, kinds=["local", "magic+momentum"])


@pytest.mark.parametrize("base", ["local", "factored"])
def test_save_and_load_round_trip(tmp_path, base):
    from priors.factored import FactoredGFMM
    from priors.persist import load_prior

    subj = make_subject(2)
    tr = pose_triples([prepare(generate(subj, a, 4.0, 30.0, np.random.default_rng(i)), None)
                       for i, a in enumerate(["walk", "wave"])])
    make = {"local": lambda: LocalDiffusion(body.fitted_pose_manifold),
            "factored": lambda: FactoredGFMM(body.fitted_pose_manifold, max_components=3)}[base]
    prior = MomentumPrior(make(), reset=0.3, inflation=2.0).fit(tr.poses, tr.next_poses, tr.previous_poses)
    path = prior.save(tmp_path / "m.npz")
    back = load_prior(path, bones=body.BONES)
    assert isinstance(back, MomentumPrior) and back.kind == f"{base}+momentum"
    assert back.reset_ == 0.3 and back.inflation == 2.0
    np.testing.assert_array_equal(back.damping_, prior.damping_)
    x, y, p = tr.poses[:100], tr.next_poses[:100], tr.previous_poses[:100]
    np.testing.assert_allclose(back.log_prob(x, y, previous=p), prior.log_prob(x, y, previous=p), rtol=1e-12)
    np.testing.assert_array_equal(back.sample(x, np.random.default_rng(4), previous=p),
                                  prior.sample(x, np.random.default_rng(4), previous=p))
    with pytest.raises(ValueError, match="skeleton"):
        load_prior(path, bones=tuple(reversed(body.BONES)))
    with pytest.raises(ValueError, match="not 'momentum'"):
        MomentumPrior.load(prior.first_.save(tmp_path / "first.npz"))


def test_a_prior_that_cannot_be_saved_says_so(tmp_path):
    from priors.diffusion import LocalDiffusion

    class Unsaveable(LocalDiffusion):
        """A first-order prior of a user's, without a ``save``."""
        save = None

    subj = make_subject(2)
    tr = pose_triples([prepare(generate(subj, "walk", 3.0, 30.0, np.random.default_rng(0)), None)])
    prior = MomentumPrior(Unsaveable(body.fitted_pose_manifold))
    prior.fit(tr.poses, tr.next_poses, tr.previous_poses)
    with pytest.raises(ValueError, match="cannot be saved"):
        prior.save(tmp_path / "m.npz")
    assert not (tmp_path / "m.npz").exists()
