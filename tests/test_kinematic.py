"""The conditional GFMM prior: closed form vs Monte Carlo, normalisation, persistence."""
import numpy as np
import pytest

from priors.kinematic import GFMMPrior
from priors.manifold import BoneSpheres, normalize, tangent_basis
from priors.persist import load_prior


def one_bone():
    ref = np.array([[0.0, -1.0, 0.0]])
    return BoneSpheres(ref, tangent_basis(ref), np.eye(2), names=("shin",))


def two_regime_pairs(rng, n=3000):
    """Poses in two clusters, each with its own velocity field tied to the pose."""
    m = one_bone()
    k = rng.random(n) < 0.4
    y = np.where(k[:, None], [0.5, 0.0], [-0.4, 0.3]) + 0.08 * rng.normal(size=(n, 2))
    x = m.exp(y, np.broadcast_to(m.reference, (n, 1, 3)))
    a = np.where(k[:, None, None], [[0.0, -0.2], [0.2, 0.0]], [[0.1, 0.0], [0.0, -0.1]])
    mean_v = np.einsum("nij,nj->ni", a, y - np.where(k[:, None], [0.5, 0.0], [-0.4, 0.3]))
    v = np.where(k[:, None], [0.0, 0.03], [0.02, 0.0]) + mean_v + 0.004 * rng.normal(size=(n, 2))
    return m, x, m.exp(v, x)


@pytest.fixture(scope="module")
def fitted():
    rng = np.random.default_rng(0)
    m, x, y = two_regime_pairs(rng)
    # a floor below the simulated velocity noise (0.004 rad x 30 = 0.12 per coordinate)
    prior = GFMMPrior(m, max_components=8, covariance="full", reg_covar=1e-6, random_state=0).fit(x, y)
    return prior, x, y


def test_fit_finds_the_regimes(fitted):
    prior, x, y = fitted
    assert 2 <= prior.n_components_ <= 4
    assert prior.mixture_.weights_.max() < 0.75


def test_closed_form_conditional_matches_monte_carlo_from_joint(fitted):
    """Drawing x from the joint model and v from p(v | x) must reproduce the joint."""
    prior, _, _ = fitted
    rng = np.random.default_rng(1)
    joint = prior.mixture_.sample(40000, rng)
    x = joint[:, :3].reshape(-1, 1, 3)
    u_joint = joint[:, 3:]
    nxt = prior.sample(x, rng)
    u_cond = prior.velocity_scale * prior.manifold_.log(nxt, x)
    y = prior.manifold_.log(x, np.broadcast_to(prior.manifold_.reference, x.shape))
    for f in (lambda u: u, lambda u: u * u, lambda u: u * y[:, :1], lambda u: u * y[:, 1:]):
        a, b = f(u_joint), f(u_cond)
        se = np.sqrt(a.var(axis=0) / len(a) + b.var(axis=0) / len(b))
        assert np.all(np.abs(a.mean(axis=0) - b.mean(axis=0)) < 5 * se + 1e-9)


def test_log_prob_is_joint_over_marginal(fitted):
    """log p(v|x) = log p(x, u) - log p(x) + D log s, with p(x) by direct summation."""
    prior, x, y = fitted
    mix = prior.mixture_
    joint = np.hstack([x[:50].reshape(50, 3), prior.velocity_scale * prior.manifold_.log(y[:50], x[:50])])
    log_joint = mix.score_samples(joint)
    d = prior.manifold_.dim
    marg = np.zeros(50)
    for k in range(mix.n_components_):
        mu = mix.means_[k, :3].reshape(1, 3)
        l = prior.manifold_.log(x[:50], np.broadcast_to(mu, (50, 1, 3)))
        s = mix.covariances_[k, :d, :d]
        q = np.einsum("ni,ij,nj->n", l, np.linalg.inv(s), l)
        marg += mix.weights_[k] * np.exp(-0.5 * q) / np.sqrt((2 * np.pi) ** d * np.linalg.det(s))
    expect = log_joint - np.log(marg) + d * np.log(prior.velocity_scale)
    np.testing.assert_allclose(prior.log_prob(x[:50], y[:50]), expect, rtol=1e-8, atol=1e-8)


@pytest.mark.parametrize("inflation", [1.0, 2.5])
def test_density_integrates_to_one_over_the_velocity_plane(fitted, inflation):
    prior, x, _ = fitted
    prior.inflation = inflation
    try:
        for pose in x[:3]:
            h = 0.002
            g = np.arange(-0.25, 0.25, h) + h / 2
            vv = np.stack(np.meshgrid(g, g, indexing="ij"), axis=-1).reshape(-1, 2)
            base = np.broadcast_to(pose, (len(vv), 1, 3))
            nxt = prior.manifold_.exp(vv, base)
            total = np.exp(prior.log_prob(base, nxt)).sum() * h * h
            assert abs(total - 1.0) < 2e-3
            # the one-pose form agrees with the batched one at any inflation, tails included;
            # pruning by pose weight agrees near the mode and is never above
            one = prior.condition(pose).log_prob(nxt[::7])
            np.testing.assert_allclose(prior.log_prob(base[::7], nxt[::7]), one, rtol=1e-9, atol=1e-9)
            pruned = prior.log_prob(base[::7], nxt[::7], prune=True)
            near = one > one.max() - 20.0
            assert near.sum() > 50
            np.testing.assert_allclose(pruned[near], one[near], rtol=1e-9, atol=1e-9)
            assert np.all(pruned <= one + 1e-9)
    finally:
        prior.inflation = 1.0


def test_condition_agrees_with_batched_forms(fitted):
    prior, x, y = fitted
    cm = prior.condition(x[7])
    np.testing.assert_allclose(cm.weights.sum(), 1.0)
    base = np.broadcast_to(x[7], (20, 1, 3))
    nxt = prior.sample(base, np.random.default_rng(2))
    np.testing.assert_allclose(cm.log_prob(nxt), prior.log_prob(base, nxt), rtol=1e-10, atol=1e-10)
    s = cm.sample(20000, np.random.default_rng(3))
    v = prior.manifold_.log(s, np.broadcast_to(x[7], s.shape))
    np.testing.assert_allclose(v.mean(axis=0), cm.weights @ cm.means, atol=3e-4)


def test_conditional_learns_pose_dependent_velocity(fitted):
    prior, x, y = fitted
    # in the first regime velocity is (0, 0.03) at its centre; in the second (0.02, 0)
    m = prior.manifold_
    for centre, v0 in (([0.5, 0.0], [0.0, 0.03]), ([-0.4, 0.3], [0.02, 0.0])):
        pose = m.exp(np.array([centre]), m.reference[None])[0]
        cm = prior.condition(pose)
        np.testing.assert_allclose(cm.weights @ cm.means, v0, atol=3e-3)


def test_save_load_identical(fitted, tmp_path):
    prior, x, y = fitted
    path = prior.save(tmp_path / "gfmm.npz")
    back = load_prior(path, bones=("shin",))
    np.testing.assert_array_equal(back.log_prob(x[:100], y[:100]), prior.log_prob(x[:100], y[:100]))
    np.testing.assert_array_equal(back.sample(x[:100], np.random.default_rng(4)),
                                  prior.sample(x[:100], np.random.default_rng(4)))
    with pytest.raises(ValueError, match="skeleton"):
        GFMMPrior.load(path, bones=("thigh",))
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip file")
    with pytest.raises(ValueError, match="not a kinetrack model"):
        GFMMPrior.load(bad)
    np.savez(tmp_path / "foreign.npz", a=np.zeros(3))
    with pytest.raises(ValueError, match="no metadata"):
        GFMMPrior.load(tmp_path / "foreign.npz")


def test_bad_input():
    rng = np.random.default_rng(5)
    m, x, y = two_regime_pairs(rng, n=200)
    with pytest.raises(ValueError, match="subsample"):
        GFMMPrior(m, subsample=0.0).fit(x, y)
    with pytest.raises(ValueError, match="subsample"):
        GFMMPrior(m, subsample=1.5).fit(x, y)
    bad = x.copy()
    bad[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        GFMMPrior(m).fit(bad, y)
    with pytest.raises(ValueError, match="unit"):
        GFMMPrior(m).fit(x * 1.1, y)
    with pytest.raises(ValueError):
        GFMMPrior(m, max_components=2).fit(x[:3], y[:3])
    with pytest.raises(ValueError, match="not fitted"):
        GFMMPrior(m).sample(x, rng)


def test_subsample_is_seeded():
    rng = np.random.default_rng(6)
    m, x, y = two_regime_pairs(rng, n=1500)
    a = GFMMPrior(m, max_components=4, subsample=0.3, random_state=3).fit(x, y)
    b = GFMMPrior(m, max_components=4, subsample=0.3, random_state=3).fit(x, y)
    assert a.n_train_ == 450
    np.testing.assert_array_equal(a.means_, b.means_)


@pytest.mark.parametrize("covariance", ["block", "full"])      # the compiled and the numpy path
def test_sample_steps_are_the_velocities_of_sample(covariance):
    from priors.base import default_manifold

    rng = np.random.default_rng(0)
    ref = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    m = default_manifold(ref[None])
    x = m.exp(0.3 * rng.standard_normal((400, m.dim)), np.repeat(ref[None], 400, axis=0))
    y = m.exp(0.05 * rng.standard_normal((400, m.dim)) + 0.1, x)
    prior = GFMMPrior(m, max_components=3, covariance=covariance, random_state=0).fit(x, y)
    assert (prior._fast is not None) == (covariance == "block")
    a = prior.sample(x[:50], np.random.default_rng(7))
    v = prior.sample_steps(x[:50], np.random.default_rng(7))
    np.testing.assert_allclose(m.exp(v, x[:50]), a, atol=1e-9)
    np.testing.assert_allclose(v, m.log(a, x[:50]), atol=1e-7)


@pytest.mark.parametrize("covariance", ["full", "block"])
def test_log_prob_widths_is_log_prob_at_each_inflation(covariance):
    """Dense (full) and compiled (block) paths: one call at several widths gives what
    ``log_prob`` gives with each set as the prior's inflation."""
    rng = np.random.default_rng(1)
    m, x, y = two_regime_pairs(rng, 800)
    prior = GFMMPrior(m, max_components=4, covariance=covariance, random_state=0).fit(x, y)
    rows = prior.log_prob_widths(x[:60], y[:60], (1.0, 16.0))
    for row, f in zip(rows, (1.0, 16.0)):
        prior.inflation = f
        np.testing.assert_allclose(row, prior.log_prob(x[:60], y[:60]), rtol=1e-12)
    assert np.all(rows[0] != rows[1])
    with pytest.raises(ValueError, match="inflation"):
        prior.log_prob_widths(x[:5], y[:5], (1.0, -2.0))
