"""The pruned conditional agrees with the dense closed form, near and far from the data."""
import numpy as np
import pytest
from scipy.special import logsumexp

from priors.kinematic import GFMMPrior
from priors.manifold import Euclidean, ProductManifold
from priors.kernels import _HALF_S, _RATIO_S, _ratio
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
    # both branches, and both sides of the switch between them
    edges = [np.arccos(1.0 - 2.0 * e) * (1 + np.linspace(-1e-6, 1e-6, 21)) for e in (_RATIO_S, _HALF_S)]
    th = np.r_[np.logspace(-9, 0, 300), np.linspace(1.0, 3.1, 300), *edges]
    got = np.array([_ratio(c) for c in np.cos(th)])
    np.testing.assert_allclose(got, th / np.sin(th), rtol=1e-12)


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
    # the pruned weights are the dense responsibilities, to 1e-9, with negligible mass left out
    lw = p._fast.marg.log_weights(x)
    dense_lw = p._cond.log_resp(p._pose_coords(x))
    kept = np.isfinite(lw)
    assert kept.any(axis=1).all() and (~kept).any()
    np.testing.assert_allclose(lw[kept], dense_lw[kept], atol=1e-9)
    assert np.all(np.exp(dense_lw)[~kept] < 1e-9)
    y = p.sample(x, rng)
    fast = p.log_prob(x, y)
    pruned = p.log_prob(x, y, prune=True)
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
    # velocities drawn from the prior: pruning by pose weight changes nothing
    np.testing.assert_allclose(pruned, dense, rtol=1e-9, atol=1e-9)
    uf = p._fast.sample(xs, np.random.default_rng(2))
    se = np.sqrt(uf.var(0) / len(uf) + ud.var(0) / len(ud))
    assert np.all(np.abs(uf.mean(0) - ud.mean(0)) < 5 * se + 1e-12)


def test_bound_is_an_upper_bound_of_the_exact_log_weights():
    rng = np.random.default_rng(3)
    p, m, mu_x, covs = random_prior(rng, k=25)
    x = m.exp(0.5 * rng.normal(size=(200, m.dim)), np.broadcast_to(m.reference, (200, 14, 3)))
    mg = p._fast.marg
    w = p._pose_coords(x) @ p._cond.prec_x                              # (K, N, D)
    exact = (mg.base[:, None] - 0.5 * np.sum(w * w, axis=-1)).T
    assert np.all(exact <= mg.bound(x) + 1e-9)
    # the bound is informative: within a few nats of the exact value for most pairs
    assert np.median(mg.bound(x) - exact) < 20


def test_one_pose_sampler_is_the_exponential_of_the_sampled_velocities():
    rng = np.random.default_rng(4)
    p, m, mu_x, covs = random_prior(rng, k=12)
    pose = m.exp(0.3 * rng.normal(size=m.dim), m.reference)
    cm = p.condition(pose)
    # large velocities too, so both branches of the exponential map run
    cm.means = cm.means * 20.0
    fast = cm.sample(5000, np.random.default_rng(9))
    v = cm.sample_velocities(5000, np.random.default_rng(9))
    np.testing.assert_allclose(fast, m.exp(v, np.broadcast_to(pose, (5000, 14, 3))), atol=1e-12)


def test_compiled_exponential_map_matches_the_manifold():
    rng = np.random.default_rng(5)
    p, m, mu_x, covs = random_prior(rng, k=5)
    x = m.exp(0.8 * rng.normal(size=(300, m.dim)), np.broadcast_to(m.reference, (300, 14, 3)))
    # small steps (series branch) and large ones
    v = rng.normal(size=(300, m.dim)) * np.r_[np.full(150, 0.01), np.full(150, 1.0)][:, None]
    from priors.kernels import exp_poses

    np.testing.assert_allclose(exp_poses(x, 3.0 * v, 3.0, *p._exp_args), m.exp(v, x), atol=1e-13)


def test_compiled_logarithm_matches_the_manifold_including_the_cut_locus():
    rng = np.random.default_rng(6)
    p, m, mu_x, covs = random_prior(rng, k=5)
    n = 400
    x = m.exp(0.8 * rng.normal(size=(n, m.dim)), np.broadcast_to(m.reference, (n, 14, 3)))
    y = m.exp(rng.normal(size=(n, m.dim)) * np.r_[np.full(200, 1e-9), np.full(200, 1.0)][:, None], x)
    y[5] = m.project(-x[5])                 # a bone exactly opposite: the numpy path decides
    from priors.kinematic import _scaled_log

    got = _scaled_log(m, x, y, 2.0)
    np.testing.assert_allclose(got, 2.0 * m.log(y, x), atol=1e-12)
    one = _scaled_log(m, x[:1], y, 1.0)
    np.testing.assert_allclose(one, m.log(y, np.broadcast_to(x[:1], y.shape)), atol=1e-12)


def test_one_pose_scores_match_the_velocity_density():
    from scipy.stats import multivariate_normal

    rng = np.random.default_rng(7)
    p, m, mu_x, covs = random_prior(rng, k=15)
    pose = m.exp(0.3 * rng.normal(size=m.dim), m.reference)
    cm = p.condition(pose)
    nxt = cm.sample(500, rng)
    v = m.log(nxt, np.broadcast_to(pose, nxt.shape))
    # reference: the mixture density term by term
    comp = np.stack([multivariate_normal(cm.means[k], cm.covariances_cholesky[k] @ cm.covariances_cholesky[k].T)
                     .logpdf(v) for k in range(len(cm.weights))], axis=1)
    ref = logsumexp(comp + np.log(cm.weights), axis=1)
    np.testing.assert_allclose(cm.log_prob(nxt), ref, rtol=1e-10, atol=1e-8)
    np.testing.assert_allclose(cm.log_prob_velocities(v, chunk=7), ref, rtol=1e-10, atol=1e-8)
    # and the batched prior gives the same densities for the same pose
    np.testing.assert_allclose(p.log_prob(np.broadcast_to(pose, nxt.shape), nxt), ref, atol=1e-8)


def test_results_do_not_depend_on_the_thread_count():
    import numba

    rng = np.random.default_rng(8)
    p, m, mu_x, covs = random_prior(rng, k=20)
    x = m.exp(0.4 * rng.normal(size=(257, m.dim)), np.broadcast_to(m.reference, (257, 14, 3)))
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = p.sample(x, np.random.default_rng(3))
        lp_one = p.log_prob(x, one)
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
        many = p.sample(x, np.random.default_rng(3))
        lp_many = p.log_prob(x, many)
    finally:
        numba.set_num_threads(before)
    np.testing.assert_array_equal(one, many)
    np.testing.assert_array_equal(lp_one, lp_many)


def test_serial_and_parallel_builds_agree():
    """Below ``SERIAL_BELOW`` points the kernels run serial; both builds give the same
    numbers (every point is computed on its own), for scores, samples and the maps."""
    from priors import kernels

    rng = np.random.default_rng(11)
    p, m, mu_x, covs = random_prior(rng, k=12)
    n = 2 * kernels.SERIAL_BELOW - 2          # whole: the parallel build; halves: the serial one
    x = m.exp(0.3 * rng.normal(size=(n, m.dim)), np.broadcast_to(m.reference, (n, 14, 3)))
    y = m.exp(0.05 * rng.normal(size=(n, m.dim)), x)
    whole = p.log_prob(x, y, prune=True)
    halves = np.concatenate([p.log_prob(x[:n // 2], y[:n // 2], prune=True),
                             p.log_prob(x[n // 2:], y[n // 2:], prune=True)])
    np.testing.assert_array_equal(whole, halves)
    v = 0.1 * rng.normal(size=(n, m.dim))
    np.testing.assert_array_equal(kernels.exp_poses.parallel(x, v, 1.0, *p._exp_args),
                                  kernels.exp_poses.serial(x, v, 1.0, *p._exp_args))
    assert kernels.exp_poses(x[:3], v[:3], 1.0, *p._exp_args).shape == (3, 14, 3)
