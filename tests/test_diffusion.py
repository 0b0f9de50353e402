"""Diffusion baselines: maximum-likelihood sigmas, densities, persistence."""
import numpy as np
import pytest

from priors.diffusion import GaussianDiffusion, LocalDiffusion
from priors.persist import load_prior
from tracker import body


def _pairs(rng, sigma, n=20000):
    m = body.pose_manifold()
    x = m.exp(0.3 * rng.normal(size=(n, m.dim)), np.broadcast_to(m.reference, (n, 14, 3)))
    v = rng.normal(size=(n, m.dim)) * sigma
    return m, x, m.exp(v, x)


def test_global_sigma_is_recovered():
    rng = np.random.default_rng(0)
    m, x, y = _pairs(rng, 0.02)
    prior = GaussianDiffusion(m).fit(x, y)
    assert abs(prior.group_sigma_[0] - 0.02) < 0.02 * 0.01
    assert np.all(prior.sigma_ == prior.sigma_[0])


def test_local_sigmas_are_recovered_per_bone():
    rng = np.random.default_rng(1)
    m = body.pose_manifold()
    bone_sigma = np.linspace(0.005, 0.05, 14)
    sigma = bone_sigma[m.coordinate_bones]
    _, x, y = _pairs(rng, sigma)
    prior = LocalDiffusion(m).fit(x, y)
    np.testing.assert_allclose(prior.sigma_, sigma, rtol=0.03)
    assert len(prior.group_sigma_) == 12  # spine and the tied right hip have no coordinates


def test_log_prob_matches_gaussian_formula_and_sampling_is_consistent():
    rng = np.random.default_rng(2)
    m, x, y = _pairs(rng, 0.03, n=4000)
    prior = LocalDiffusion(m).fit(x, y)
    lp = prior.log_prob(x, y)
    v = m.log(y, x)
    ref = np.sum(-0.5 * (v / prior.sigma_) ** 2 - np.log(prior.sigma_) - 0.5 * np.log(2 * np.pi), axis=1)
    np.testing.assert_allclose(lp, ref, rtol=1e-12)
    # samples refit to the same sigma
    s = prior.sample(x, np.random.default_rng(3))
    refit = LocalDiffusion(m).fit(x, s)
    np.testing.assert_allclose(refit.sigma_, prior.sigma_, rtol=0.06)
    # the local model explains heteroscedastic data better than the global one
    glob = GaussianDiffusion(m).fit(x, y)
    assert prior.score(x, y) >= glob.score(x, y) - 1e-9


def test_save_load_round_trip(tmp_path):
    rng = np.random.default_rng(4)
    m, x, y = _pairs(rng, 0.02, n=500)
    for cls in (GaussianDiffusion, LocalDiffusion):
        prior = cls(m).fit(x, y)
        path = prior.save(tmp_path / f"{cls.__name__}.npz")
        back = load_prior(path, bones=body.BONES)
        assert type(back) is cls
        np.testing.assert_array_equal(back.log_prob(x, y), prior.log_prob(x, y))
        np.testing.assert_array_equal(back.sample(x, np.random.default_rng(5)),
                                      prior.sample(x, np.random.default_rng(5)))
    with pytest.raises(ValueError, match="skeleton"):
        load_prior(path, bones=list(body.BONES)[::-1])


def test_bad_input():
    rng = np.random.default_rng(6)
    m, x, y = _pairs(rng, 0.02, n=100)
    with pytest.raises(ValueError, match="not fitted"):
        GaussianDiffusion(m).sample(x, rng)
    with pytest.raises(ValueError, match="differ in shape"):
        GaussianDiffusion(m).fit(x, y[:50])
    bad = x.copy()
    bad[3, 2, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        GaussianDiffusion(m).fit(bad, y)
    with pytest.raises(ValueError, match="unit"):
        GaussianDiffusion(m).fit(2 * x, y)
    with pytest.raises(ValueError, match="shape"):
        GaussianDiffusion(m).fit(x[:, :10], y[:, :10])
