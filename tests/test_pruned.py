"""The pruned conditional agrees with the dense closed form, near and far from the data."""
import numpy as np
import pytest

from priors.kinematic import GFMMPrior
from priors.manifold import Euclidean, ProductManifold
from priors.pruned import _ratio
from tracker import body


def random_prior(rng, k=40, spread=0.4):
    m = body.pose_manifold()
    d = m.dim
    mu_x = m.exp(spread * rng.normal(size=(k, d)), np.broadcast_to(m.reference, (k, 14, 3)))
    mu_u = 0.3 * rng.normal(size=(k, d))
    covs = np.zeros((k, 2 * d, 2 * d))
    for j in range(k):
        for b in np.unique(m.coordinate_bones):
            idx = np.flatnonzero(m.coordinate_bones == b)
            g = np.r_[idx, idx + d]
            a = rng.normal(size=(len(g), len(g)))
            covs[j][np.ix_(g, g)] = 0.01 * (a @ a.T + len(g) * np.eye(len(g)))
    p = GFMMPrior(m)
    p.manifold_ = m
    p._set_components(rng.dirichlet(np.ones(k)), ProductManifold([m, Euclidean(d)]).join([mu_x, mu_u]), covs)
    return p, m, mu_x, covs


def test_ratio_matches_theta_over_sin():
    th = np.r_[np.logspace(-9, 0, 300), np.linspace(1.0, 3.1, 300)]
    np.testing.assert_allclose(_ratio(np.cos(th)), th / np.sin(th), rtol=1e-12)


@pytest.mark.parametrize("where", ["near", "far"])
def test_fast_path_equals_dense_closed_form(where):
    rng = np.random.default_rng(0)
    p, m, mu_x, covs = random_prior(rng)
    assert p._fast is not None
    n = 600
    if where == "near":
        k = rng.integers(0, len(mu_x), n)
        chol = np.linalg.cholesky(covs[k][:, :m.dim, :m.dim])
        x = m.exp(np.einsum("nij,nj->ni", chol, rng.normal(size=(n, m.dim))), mu_x[k])
    else:
        x = m.exp(0.6 * rng.normal(size=(n, m.dim)), np.broadcast_to(m.reference, (n, 14, 3)))
    groups = p._fast.marg.log_weights(x)
    assert sorted(np.concatenate([g[0] for g in groups]).tolist()) == list(range(n))
    y = p.sample(x, rng)
    fast = p.log_prob(x, y)
    fast_prior = p._fast
    p._fast = None
    try:
        dense = p.log_prob(x, y)
        # sampling: the component frequencies of the two paths agree for one pose
        xs = np.repeat(x[:1], 20000, axis=0)
        ud = p._cond.sample(p._pose_coords(xs), np.random.default_rng(1))
    finally:
        p._fast = fast_prior
    np.testing.assert_allclose(fast, dense, rtol=1e-9, atol=1e-9)
    uf = p._fast.sample(xs, np.random.default_rng(2))
    se = np.sqrt(uf.var(0) / len(uf) + ud.var(0) / len(ud))
    assert np.all(np.abs(uf.mean(0) - ud.mean(0)) < 5 * se + 1e-12)


def test_bound_is_an_upper_bound_of_the_exact_log_weights():
    rng = np.random.default_rng(3)
    p, m, mu_x, covs = random_prior(rng, k=25)
    x = m.exp(0.5 * rng.normal(size=(200, m.dim)), np.broadcast_to(m.reference, (200, 14, 3)))
    mg = p._fast.marg
    from priors.pruned import _monomials

    mono = _monomials(x[:, mg.bones])
    bound = mg.base - 0.5 * (mono.reshape(len(x), -1) @ mg.bound_coef)
    exact, _ = mg._exact(np.broadcast_to(np.arange(mg.k), (len(x), mg.k)), x, mono)
    assert np.all(exact <= bound + 1e-9)
    # and exact matches the dense responsibilities up to normalisation
    dense = p._cond.log_resp(p._pose_coords(x))
    np.testing.assert_allclose(exact - exact.max(1, keepdims=True), dense - dense.max(1, keepdims=True),
                               atol=1e-9)
