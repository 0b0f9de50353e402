"""Every prior's ``inflation``: a variance multiplier of its velocity distribution."""
import numpy as np
import pytest

from priors.diffusion import GaussianDiffusion, LocalDiffusion
from priors.factored import FactoredGFMM
from priors.kinematic import GFMMPrior
from priors.persist import load_prior
from tracker import body


@pytest.fixture(scope="module")
def pairs():
    rng = np.random.default_rng(0)
    m = body.pose_manifold()
    n = 2500
    x = m.exp(0.3 * rng.normal(size=(n, m.dim)), np.broadcast_to(m.reference, (n, 14, 3)))
    # velocities that depend on the pose, so mixtures have something to condition on
    v = 0.05 * np.tanh(m.log(x, np.broadcast_to(m.reference, x.shape))) + 0.01 * rng.normal(size=(n, m.dim))
    return m, x, m.exp(v, x)


def _makers():
    tangent = pytest.importorskip("priors.tangent_gmm")
    return {
        "diffusion": lambda m: GaussianDiffusion(m),
        "local": lambda m: LocalDiffusion(m),
        "gfmm block (compiled path)": lambda m: GFMMPrior(m, max_components=3, random_state=0),
        "gfmm full (dense path)": lambda m: GFMMPrior(m, max_components=1, covariance="full", random_state=0),
        "factored": lambda m: FactoredGFMM(m, groups=[[0, 3], [1, 2], [4, 5], [7], [8, 9, 10], [11, 12, 13]],
                                           max_components=2),
        "sklearn": lambda m: tangent.TangentGMMPrior(m, n_components=2),
    }


@pytest.mark.parametrize("kind", list(_makers()))
def test_inflation_scales_the_spread_of_every_sample(pairs, kind):
    m, x, y = pairs
    prior = _makers()[kind](m).fit(x, y)
    v = {}
    for f in (1.0, 4.0, 9.0):
        prior.inflation = f
        v[f] = m.log(prior.sample(x[:200], np.random.default_rng(5)), x[:200])
    # the same draws, scaled about the same means by sqrt(f) = 1, 2, 3
    np.testing.assert_allclose(v[9.0] - v[4.0], v[4.0] - v[1.0], atol=1e-9)
    assert np.abs(v[4.0] - v[1.0]).max() > 1e-4
    # the density follows: wider is less peaked at its own mode, and finite everywhere
    prior.inflation = 4.0
    lp4 = prior.log_prob(x[:200], y[:200])
    prior.inflation = 1.0
    lp1 = prior.log_prob(x[:200], y[:200])
    assert np.all(np.isfinite(lp4)) and not np.allclose(lp1, lp4)


@pytest.mark.parametrize("bad", [0.0, -1.0, np.nan, np.inf, "wide"])
def test_bad_inflation_is_refused(pairs, bad):
    m, x, y = pairs
    for make in (lambda: LocalDiffusion(m, inflation=bad), lambda: GFMMPrior(m, max_components=2, inflation=bad)):
        prior = make().fit(x, y)
        with pytest.raises(ValueError, match="inflation"):
            prior.sample(x[:3], np.random.default_rng(0))


def test_diffusion_inflation_is_the_gaussian_with_a_wider_sigma(pairs):
    m, x, y = pairs
    prior = LocalDiffusion(m, inflation=2.25).fit(x, y)
    v = m.log(y, x)
    s = 1.5 * prior.sigma_
    ref = np.sum(-0.5 * (v / s) ** 2 - np.log(s) - 0.5 * np.log(2 * np.pi), axis=1)
    np.testing.assert_allclose(prior.log_prob(x, y), ref, rtol=1e-12)


@pytest.mark.parametrize("kind", ["local", "gfmm block (compiled path)", "factored"])
def test_inflation_is_saved_with_the_model(pairs, kind, tmp_path):
    m, x, y = pairs
    prior = _makers()[kind](m).fit(x, y)
    prior.inflation = 3.0
    back = load_prior(prior.save(tmp_path / "p.npz"))
    assert back.inflation == 3.0
    np.testing.assert_allclose(back.log_prob(x[:50], y[:50]), prior.log_prob(x[:50], y[:50]), rtol=1e-12)
