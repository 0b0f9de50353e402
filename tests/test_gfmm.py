"""GeodesicMixture: recovery of known mixtures, model selection, densities, sampling, errors."""
import warnings

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment
from scipy.special import logsumexp
from scipy.stats import chisquare, multivariate_normal

from priors.gfmm import ConvergenceWarning, GeodesicMixture, NotFittedError, _second_moments, _shrink, _Structure
from priors.manifold import BoneSpheres, Euclidean, ProductManifold, tangent_basis

REF = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])


def spheres3() -> BoneSpheres:
    """(S^2)^3 with full S^2 coordinates (dimension 6, points flattened to 9 numbers)."""
    return BoneSpheres(REF, tangent_basis(REF), np.eye(6))


def draw_mixture(rng, weights, means, covs, n):
    """``n`` flat points from a tangent-Gaussian mixture on (S^2)^3, and their labels."""
    m = ProductManifold([spheres3()])
    lab = rng.choice(len(weights), size=n, p=weights)
    x = np.empty((n, 9))
    for k in range(len(weights)):
        i = np.flatnonzero(lab == k)
        v = rng.multivariate_normal(np.zeros(6), covs[k], size=i.size)
        x[i] = m.exp(v, means[k][None])
    return x, lab


def true_mixture(rng):
    """Three well separated components with correlated covariances (0.05-0.15 rad)."""
    m = spheres3()
    base = np.broadcast_to(REF, (3, 3, 3))
    means = m.exp(np.array([[0.0, 0, 0, 0, 0, 0], [1.2, 0, -1.0, 0.3, 0, 0.8],
                            [-0.3, 1.1, 0.4, -1.2, 0.9, 0]]), base).reshape(3, 9)
    covs = []
    for _ in range(3):
        a = rng.normal(size=(6, 6)) * 0.05
        covs.append(a @ a.T + 0.004 * np.eye(6))
    return np.array([0.5, 0.3, 0.2]), means, np.array(covs)


@pytest.fixture(scope="module")
def known():
    rng = np.random.default_rng(7)
    w, mu, cov = true_mixture(rng)
    x, lab = draw_mixture(rng, w, mu, cov, 2400)
    g = GeodesicMixture(spheres3(), max_components=12, covariance="full", random_state=0).fit(x)
    return g, x, (w, mu, cov)


def match(g, mu):
    d = ProductManifold([spheres3()]).dist(g.means_[:, None], mu[None])
    r, c = linear_sum_assignment(d)
    return r, c, d[r, c]


# --- recovery and model selection --------------------------------------------------------
def test_recovers_known_mixture_from_larger_start(known):
    g, x, (w, mu, cov) = known
    assert g.n_components_ == 3  # from max_components=12
    r, c, d = match(g, mu)
    assert np.all(d < 0.05), d
    np.testing.assert_allclose(g.weights_[r], w[c], atol=0.05)
    # covariances in the (unique) parallel-transport frame at each mean: close to the truth
    for i, j in zip(r, c):
        np.testing.assert_allclose(g.covariances_[i], cov[j], atol=0.01)


def test_selected_model_has_lowest_message_length(known):
    g, x, _ = known
    ks = [h["n_components"] for h in g.history_]
    assert ks == sorted(ks, reverse=True) and len(set(ks)) == len(ks)
    lengths = np.array([h["message_length"] for h in g.history_])
    assert g.message_length_ == pytest.approx(lengths.min())
    best = [h for h in g.history_ if h["message_length"] == lengths.min()][-1]
    assert best["n_components"] == g.n_components_
    # the stored numbers belong to the returned model
    n, n_p, k = len(x), g.n_parameters_per_component(), g.n_components_
    assert g.log_likelihood_ == pytest.approx(g.score_samples(x).sum(), rel=1e-10)
    length = (n_p / 2 * np.sum(np.log(n * g.weights_ / 12)) + k / 2 * np.log(n / 12)
              + k * (n_p + 1) / 2 - g.log_likelihood_)
    assert g.message_length_ == pytest.approx(length, rel=1e-10)
    assert g.converged_ and g.n_iter_ == sum(h["n_iter"] for h in g.history_)


def test_one_gaussian_ends_at_one_component():
    rng = np.random.default_rng(3)
    w, mu, cov = true_mixture(rng)
    x, _ = draw_mixture(rng, [1.0], mu[1:2], cov[1:2], 1200)
    g = GeodesicMixture(spheres3(), max_components=8, covariance="full", random_state=1).fit(x)
    assert g.n_components_ == 1
    assert g.weights_ == pytest.approx([1.0])
    assert ProductManifold([spheres3()]).dist(g.means_[0], mu[1]) < 0.02
    # run to convergence, the first EM round annihilates every component but one (with the
    # search's looser tolerance it stops earlier, and the removal rounds finish the work)
    exact = GeodesicMixture(spheres3(), max_components=8, covariance="full", random_state=1,
                            search_tol=None).fit(x)
    assert exact.history_[0]["n_components"] == 1


def test_min_components_is_respected():
    rng = np.random.default_rng(3)
    w, mu, cov = true_mixture(rng)
    x, _ = draw_mixture(rng, [1.0], mu[:1], cov[:1], 600)
    g = GeodesicMixture(spheres3(), max_components=5, min_components=2, random_state=0).fit(x)
    assert g.n_components_ == 2
    assert all(h["n_components"] >= 2 for h in g.history_)


def test_too_many_initial_components_survive_as_one():
    # every initial component has ~2 points, far below N_p / 2 = 13.5: a plain block MML
    # update would annihilate all of them at once
    rng = np.random.default_rng(0)
    w, mu, cov = true_mixture(rng)
    x, _ = draw_mixture(rng, [1.0], mu[:1], cov[:1], 120)
    g = GeodesicMixture(spheres3(), max_components=50, random_state=0).fit(x)
    assert g.n_components_ == 1 and np.all(np.isfinite(g.covariances_))


def test_kept_and_recomputed_tangent_vectors_give_the_same_fit(monkeypatch):
    # the M-step keeps the tangent vectors for the E-step when they fit in memory; above
    # the bound the E-step maps the points again: the same arithmetic
    import priors.gfmm as gfmm

    rng = np.random.default_rng(8)
    w, mu, cov = true_mixture(rng)
    x, _ = draw_mixture(rng, w, mu, cov, 900)
    a = GeodesicMixture(spheres3(), max_components=6, random_state=2).fit(x)
    monkeypatch.setattr(gfmm, "_KEEP_ELEMENTS", 0)
    b = GeodesicMixture(spheres3(), max_components=6, random_state=2).fit(x)
    assert a.n_components_ == b.n_components_ and a.n_iter_ == b.n_iter_
    assert a.log_likelihood_ == pytest.approx(b.log_likelihood_, rel=1e-12)
    np.testing.assert_allclose(a.means_, b.means_, atol=1e-12)
    np.testing.assert_allclose(a.covariances_, b.covariances_, atol=1e-12)


def test_reproducible_with_seed():
    rng = np.random.default_rng(5)
    w, mu, cov = true_mixture(rng)
    x, _ = draw_mixture(rng, w, mu, cov, 600)
    a = GeodesicMixture(spheres3(), max_components=5, random_state=11).fit(x)
    b = GeodesicMixture(spheres3(), max_components=5, random_state=np.random.default_rng(11)).fit(x)
    np.testing.assert_array_equal(a.means_, b.means_)
    np.testing.assert_array_equal(a.covariances_, b.covariances_)


# --- densities ---------------------------------------------------------------------------
def direct_log_density(g, x):
    """Slow reference: loop over points and components with scipy's multivariate normal."""
    m = ProductManifold([spheres3()])
    out = np.empty(len(x))
    for n, xn in enumerate(x):
        terms = [np.log(g.weights_[k]) + multivariate_normal.logpdf(
            m.log(xn, g.means_[k]), np.zeros(6), g.covariances_[k]) for k in range(g.n_components_)]
        out[n] = logsumexp(terms)
    return out


@pytest.mark.parametrize("covariance,groups", [
    ("full", None), ("diag", None), ("block", [np.array([0, 3]), np.array([1, 2, 4]), np.array([5])]),
])
def test_score_samples_matches_direct_evaluation(covariance, groups):
    rng = np.random.default_rng(2)
    w, mu, cov = true_mixture(rng)
    x, _ = draw_mixture(rng, w, mu, cov, 900)
    g = GeodesicMixture(spheres3(), max_components=4, covariance=covariance, groups=groups,
                        random_state=0).fit(x)
    np.testing.assert_allclose(g.score_samples(x[:40]), direct_log_density(g, x[:40]), rtol=1e-10)
    assert g.score(x) == pytest.approx(np.mean(g.score_samples(x)))
    proba = g.predict_proba(x)
    np.testing.assert_allclose(proba.sum(axis=1), 1.0)
    np.testing.assert_array_equal(g.predict(x), np.argmax(proba, axis=1))
    comp = g.log_component_densities(x[:5])
    np.testing.assert_allclose(logsumexp(comp + np.log(g.weights_), axis=1), g.score_samples(x[:5]))


def test_far_points_are_finite_and_very_negative(known):
    g, x, _ = known
    far = -x[:50]  # every bone at the antipode of a training direction
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        s = g.score_samples(far)
        p = g.predict_proba(far)
    assert np.all(np.isfinite(s)) and np.all(s < g.score_samples(x).min() - 100)
    assert np.all(np.isfinite(p)) and np.allclose(p.sum(axis=1), 1.0)
    np.testing.assert_allclose(s, direct_log_density(g, far[:5]).tolist() + list(s[5:]), rtol=1e-10)


# --- structure, parameter counts, shrinkage -------------------------------------------------
def test_parameter_counts():
    m = spheres3()
    groups = [np.array([0, 1]), np.array([2, 3, 4]), np.array([5])]
    assert GeodesicMixture(m, covariance="full").n_parameters_per_component() == 6 + 21
    assert GeodesicMixture(m, covariance="diag").n_parameters_per_component() == 6 + 6
    blk = GeodesicMixture(m, covariance="block", groups=groups)
    assert blk.n_parameters_per_component() == 6 + 3 + 6 + 1
    # independent count: the upper triangle (with diagonal) of the block mask
    mask = np.zeros((6, 6), bool)
    for gi in groups:
        mask[np.ix_(gi, gi)] = True
    assert blk.n_parameters_per_component() == 6 + np.triu(mask).sum()
    # the mean counts the manifold's dimension, not the ambient one
    p = ProductManifold([m, Euclidean(2)])
    assert GeodesicMixture(p, covariance="diag").n_parameters_per_component() == 8 + 8


def test_block_covariances_are_block_diagonal_and_spd():
    rng = np.random.default_rng(4)
    w, mu, cov = true_mixture(rng)
    x, _ = draw_mixture(rng, w, mu, cov, 900)
    groups = [np.array([4, 0]), np.array([1, 2, 3]), np.array([5])]
    mask = np.zeros((6, 6), bool)
    for gi in groups:
        mask[np.ix_(gi, gi)] = True
    for shrinkage in (None, "oas", "ledoit_wolf"):
        g = GeodesicMixture(spheres3(), max_components=4, covariance="block", groups=groups,
                            shrinkage=shrinkage, random_state=0).fit(x)
        c, p = g.covariances_, g.precisions_cholesky_
        assert np.all(c[:, ~mask] == 0) and np.all(p[:, ~mask] == 0)
        assert np.all(np.linalg.eigvalsh(c) > 0)
        np.testing.assert_allclose(c, np.swapaxes(c, 1, 2))
        np.testing.assert_allclose(p @ np.swapaxes(p, 1, 2), np.linalg.inv(c), rtol=1e-8, atol=1e-8)
        assert np.all(np.tril(p, -1) == 0)  # upper triangular


def test_diag_covariances_are_diagonal():
    rng = np.random.default_rng(4)
    w, mu, cov = true_mixture(rng)
    x, _ = draw_mixture(rng, w, mu, cov, 600)
    g = GeodesicMixture(spheres3(), max_components=3, covariance="diag", random_state=0).fit(x)
    off = ~np.eye(6, dtype=bool)
    assert np.all(g.covariances_[:, off] == 0) and np.all(np.diagonal(g.covariances_, axis1=1, axis2=2) > 0)


def test_shrinkage_formulas():
    rng = np.random.default_rng(0)
    n, d = 40, 6
    v = rng.normal(size=(n, d)) @ rng.normal(size=(d, d))
    st = _Structure(d, (np.arange(d)[None],))
    blocks, fourth = _second_moments(v, np.ones(n), st)
    s = blocks[0][0] / n
    tr, t2 = np.trace(s), np.trace(s @ s)
    # OAS, Chen et al. 2010, eq. 23
    rho = min(1.0, ((1 - 2 / d) * t2 + tr ** 2) / ((n + 1 - 2 / d) * (t2 - tr ** 2 / d)))
    oas = _shrink([s[None, None]], np.array([fourth]), np.array([float(n)]), "oas", d)[0][0, 0]
    np.testing.assert_allclose(oas, (1 - rho) * s + rho * tr / d * np.eye(d), rtol=1e-12)
    lw = _shrink([s[None, None]], np.array([fourth]), np.array([float(n)]), "ledoit_wolf", d)[0][0, 0]
    sk = pytest.importorskip("sklearn.covariance")
    np.testing.assert_allclose(lw, sk.ledoit_wolf(v, assume_centered=True)[0], rtol=1e-10)
    # weights act as counts: integer weights equal repeated points
    w = rng.integers(1, 4, size=n).astype(float)
    bw, fw = _second_moments(v, w, st)
    br, fr = _second_moments(np.repeat(v, w.astype(int), axis=0), np.ones(int(w.sum())), st)
    np.testing.assert_allclose(bw[0], br[0])
    assert fw == pytest.approx(fr)


# --- sampling ---------------------------------------------------------------------------
def test_sample_uses_every_component_in_proportion(known):
    g, _, _ = known
    s = g.sample(6000, np.random.default_rng(1))
    assert s.shape == (6000, 9)
    np.testing.assert_allclose(np.linalg.norm(s.reshape(-1, 3, 3), axis=-1), 1.0)
    lab = g.predict(s)
    counts = np.bincount(lab, minlength=g.n_components_)
    assert chisquare(counts, g.weights_ * len(s)).pvalue > 1e-3
    # shuffled: labels are not sorted into runs
    assert np.count_nonzero(np.diff(lab)) > len(s) / 3
    # each component's tangent spread is its covariance
    m = ProductManifold([spheres3()])
    for k in range(g.n_components_):
        v = m.log(s[lab == k], g.means_[k][None])
        np.testing.assert_allclose(v.T @ v / len(v), g.covariances_[k], atol=3e-3)
    a = g.sample(100, np.random.default_rng(9))
    np.testing.assert_array_equal(a, g.sample(100, np.random.default_rng(9)))
    assert not np.array_equal(a, g.sample(100, np.random.default_rng(10)))


# --- errors and warnings ----------------------------------------------------------------
@pytest.mark.parametrize("kwargs,match", [
    ({"covariance": "spherical"}, "covariance"),
    ({"covariance": "block"}, "groups"),
    ({"covariance": "block", "groups": [np.array([0, 1, 2]), np.array([2, 3, 4, 5])]}, "more than one"),
    ({"covariance": "block", "groups": [np.array([0, 1, 2]), np.array([3, 4])]}, "in no group"),
    ({"covariance": "block", "groups": [np.arange(6), np.array([6])]}, "outside"),
    ({"covariance": "full", "groups": [np.arange(6)]}, "only used"),
    ({"shrinkage": "ledoit"}, "shrinkage"),
    ({"max_components": 0}, "max_components"),
    ({"min_components": 3, "max_components": 2}, "below"),
    ({"init": "kmeans"}, "init"),
    ({"reg_covar": -1.0}, "reg_covar"),
])
def test_bad_parameters(kwargs, match):
    x, _ = draw_mixture(np.random.default_rng(0), [1.0], REF.reshape(1, 9), [0.01 * np.eye(6)], 100)
    with pytest.raises(ValueError, match=match):
        GeodesicMixture(spheres3(), **kwargs).fit(x)


def test_bad_data():
    m = spheres3()
    x, _ = draw_mixture(np.random.default_rng(0), [1.0], REF.reshape(1, 9), [0.01 * np.eye(6)], 100)
    bad = x.copy()
    bad[3, 2] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        GeodesicMixture(m).fit(bad)
    bad[3, 2] = np.inf
    with pytest.raises(ValueError, match="NaN or infinite"):
        GeodesicMixture(m).fit(bad)
    with pytest.raises(ValueError, match=r"shape \(N, 9\)"):
        GeodesicMixture(m).fit(x[:, :6])
    with pytest.raises(ValueError, match="not on the manifold"):
        GeodesicMixture(m).fit(2.0 * x)
    with pytest.raises(ValueError, match="fewer than the 27"):
        GeodesicMixture(m).fit(x[:20])
    g = GeodesicMixture(m, max_components=2, random_state=0)
    with pytest.raises(NotFittedError):
        g.score_samples(x)
    g.fit(x)
    with pytest.raises(ValueError, match="shape"):
        g.score_samples(x[:, :3])


def test_convergence_warning_and_best_model_returned():
    rng = np.random.default_rng(1)
    w, mu, cov = true_mixture(rng)
    x, _ = draw_mixture(rng, w, mu, cov, 600)
    with pytest.warns(ConvergenceWarning, match="max_iter=1"):
        g = GeodesicMixture(spheres3(), max_components=6, max_iter=1, random_state=0).fit(x)
    assert not g.converged_
    assert g.weights_.sum() == pytest.approx(1.0) and np.all(np.isfinite(g.score_samples(x)))


def test_verbose_prints_one_line_per_round(capsys):
    rng = np.random.default_rng(1)
    w, mu, cov = true_mixture(rng)
    x, _ = draw_mixture(rng, w, mu, cov, 600)
    g = GeodesicMixture(spheres3(), max_components=5, verbose=1, random_state=0).fit(x)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == len(g.history_)
    assert all("components" in e and "message length" in e for e in err)


def test_product_of_sphere_and_line_with_blocks():
    # S^2 x R, the kinematic prior's kind of manifold, with a block mixing both factors;
    # the number of components is fixed (min = max = 2): this checks the estimates
    bone = BoneSpheres(REF[:1], tangent_basis(REF[:1]), np.eye(2))
    m = ProductManifold([bone, Euclidean(1)])
    rng = np.random.default_rng(6)
    means = m.join([bone.exp(np.array([[0.0, 0.0], [0.9, -0.6]]), REF[:1][None]), np.array([[0.0], [2.0]])])
    cov = np.array([[0.010, 0.0, 0.004], [0.0, 0.02, 0.0], [0.004, 0.0, 0.03]])
    n = np.array([1200, 800])
    x = np.concatenate([m.exp(rng.multivariate_normal(np.zeros(3), cov, size=n[k]), means[k][None])
                        for k in range(2)])
    groups = [np.array([0, 2]), np.array([1])]
    g = GeodesicMixture(m, max_components=2, min_components=2, covariance="block", groups=groups,
                        random_state=0).fit(x)
    r, c = linear_sum_assignment(m.dist(g.means_[:, None], means[None]))
    assert np.all(m.dist(g.means_[r], means[c]) < 0.02)
    np.testing.assert_allclose(g.weights_[r], n[c] / n.sum(), atol=0.01)
    for i in r:
        np.testing.assert_allclose(g.covariances_[i], cov, atol=0.004)
        assert g.covariances_[i][0, 1] == 0 and g.covariances_[i][1, 2] == 0


# --- the vectorised EM step against a per-component reference ----------------------------
def reference_e_step(g, x, weights, means, covs):
    """Slow reference: every point and component with scipy, then the posterior."""
    m = g.manifold if isinstance(g.manifold, ProductManifold) else ProductManifold([g.manifold])
    k = len(weights)
    v = np.stack([m.log(x, means[j][None]) for j in range(k)])                   # (K, N, D)
    logd = np.stack([multivariate_normal.logpdf(v[j], np.zeros(v.shape[2]), covs[j]) for j in range(k)])
    lw = logd + np.log(weights)[:, None]
    norm = logsumexp(lw, axis=0)
    resp = np.exp(lw - norm)
    return float(norm.sum()), resp, np.einsum("kn,knd->kd", resp, v)


def reference_m_step(g, x, resp, means, mask):
    """Slow reference of one M-step, one component at a time: one Karcher step of the
    mean, the weighted tangent second moment at the new mean restricted to the structure,
    Ledoit-Wolf shrinkage with the effective count (when asked), the floor."""
    m = g.manifold if isinstance(g.manifold, ProductManifold) else ProductManifold([g.manifold])
    d = mask.shape[0]
    nk = resp.sum(axis=1)
    c = nk - 0.5 * g.n_parameters_per_component()
    new_means, new_covs = [], []
    for j in range(len(nk)):
        r = resp[j]
        step = r @ m.log(x, means[j][None]) / nk[j]
        mu = m.exp(step[None], means[j][None])[0]
        v = m.log(x, mu[None])
        s = (v * r[:, None]).T @ v * mask / nk[j]
        if g.shrinkage == "ledoit_wolf":
            mu_i = np.trace(s) / d
            d2 = np.sum((s - mu_i * np.eye(d)) ** 2)
            outer = np.einsum("ni,nj->nij", v, v) * mask
            b2 = min(max((r @ np.sum(outer ** 2, axis=(1, 2)) / nk[j] - np.sum(s * s)) / nk[j], 0.0), d2)
            rho = b2 / d2
            s = (1 - rho) * s + rho * mu_i * np.eye(d)
        new_means.append(mu)
        new_covs.append(s + g.reg_covar * np.eye(d))
    return c / c.sum(), np.array(new_means), np.array(new_covs)


def one_step_case(covariance, groups, shrinkage, manifold, d, seed=0, n=500, k=4):
    """A mixture in mid-fit: random means among the data, random SPD covariances (zeros
    off the structure), random weights; the estimator prepared as ``fit`` prepares it."""
    rng = np.random.default_rng(seed)
    g = GeodesicMixture(manifold, covariance=covariance, groups=groups, shrinkage=shrinkage, reg_covar=1e-3)
    g._st, g._n_p = g._structure, g.n_parameters_per_component()
    mask = g._st.mask
    flat = manifold if isinstance(manifold, ProductManifold) else ProductManifold([manifold])
    centre = flat.project(rng.normal(size=(1, manifold.ambient_dim)))
    x = flat.exp(0.4 * rng.normal(size=(n, d)), centre)
    means = x[rng.choice(n, k, replace=False)]
    a = rng.normal(size=(k, d, d)) * 0.2
    covs = (a @ np.swapaxes(a, 1, 2) + 0.05 * np.eye(d)) * mask
    weights = rng.dirichlet(np.full(k, 3.0))
    return g, x, weights, means, covs, mask


@pytest.mark.parametrize("covariance,groups,shrinkage", [
    ("full", None, None), ("full", None, "ledoit_wolf"), ("diag", None, None),
    ("block", [np.array([0, 3]), np.array([1, 2, 4]), np.array([5])], "ledoit_wolf"),
])
def test_vectorised_em_step_equals_per_component_reference(covariance, groups, shrinkage):
    g, x, weights, means, covs, mask = one_step_case(covariance, groups, shrinkage, spheres3(), 6)
    p = g._make_params(weights, means, g._st.gather(covs))
    ll, resp, grad = g._e_step(x, p)
    ref_ll, ref_resp, ref_grad = reference_e_step(g, x, weights, means, covs)
    assert ll == pytest.approx(ref_ll, rel=1e-11)
    np.testing.assert_allclose(resp, ref_resp, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(resp.sum(axis=0), 1.0, rtol=1e-12)
    np.testing.assert_allclose(grad, ref_grad, rtol=1e-9, atol=1e-12)
    new, keep, _ = g._m_step(x, resp, grad, p)
    np.testing.assert_array_equal(keep, np.arange(len(weights)))    # every n_k well above N_p / 2
    w, mu, cov = reference_m_step(g, x, ref_resp, means, mask)
    assert new.weights.sum() == pytest.approx(1.0, abs=1e-14)
    np.testing.assert_allclose(new.weights, w, rtol=1e-10)
    np.testing.assert_allclose(new.means, mu, atol=1e-12)
    np.testing.assert_allclose(g._st.scatter(new.cov), cov, rtol=1e-9, atol=1e-13)


def test_vectorised_em_step_on_a_product_with_a_line():
    # S^1 x S^2 x R^3 coordinates mixed in blocks: the kinematic prior's kind of manifold
    ref = REF[:2]
    bones = BoneSpheres(ref, tangent_basis(ref), np.array([[1.0, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]))
    m = ProductManifold([bones, Euclidean(3)])
    groups = [np.array([0, 3]), np.array([1, 2, 4, 5])]
    g, x, weights, means, covs, mask = one_step_case("block", groups, "ledoit_wolf", m, 6, seed=3)
    p = g._make_params(weights, means, g._st.gather(covs))
    ll, resp, grad = g._e_step(x, p)
    ref_ll, ref_resp, _ = reference_e_step(g, x, weights, means, covs)
    assert ll == pytest.approx(ref_ll, rel=1e-11)
    new, _, _ = g._m_step(x, resp, grad, p)
    w, mu, cov = reference_m_step(g, x, ref_resp, means, mask)
    np.testing.assert_allclose(new.means, mu, atol=1e-12)
    np.testing.assert_allclose(g._st.scatter(new.cov), cov, rtol=1e-9, atol=1e-13)


def test_weights_sum_to_one_after_every_round():
    rng = np.random.default_rng(12)
    w, mu, cov = true_mixture(rng)
    x, _ = draw_mixture(rng, w, mu, cov, 900)
    g = GeodesicMixture(spheres3(), max_components=8, random_state=0).fit(x)
    assert g.weights_.sum() == pytest.approx(1.0, abs=1e-12) and np.all(g.weights_ > 0)
    np.testing.assert_allclose(g.predict_proba(x).sum(axis=1), 1.0, rtol=1e-12)


def spheres2() -> BoneSpheres:
    """(S^2)^2 with full S^2 coordinates (dimension 4)."""
    return BoneSpheres(REF[:2], tangent_basis(REF[:2]), np.eye(4))


def test_recovers_three_clusters_on_two_spheres():
    rng = np.random.default_rng(21)
    m = spheres2()
    flat = ProductManifold([m])
    base = np.broadcast_to(REF[:2], (3, 2, 3))
    mu = m.exp(np.array([[0.0, 0, 0, 0], [1.0, -0.6, 0.4, 0.9], [-0.7, 0.8, -0.9, -0.3]]), base).reshape(3, 6)
    a = rng.normal(size=(3, 4, 4)) * 0.05
    cov = a @ np.swapaxes(a, 1, 2) + 0.003 * np.eye(4)
    w = np.array([0.5, 0.3, 0.2])
    lab = rng.choice(3, size=3000, p=w)
    x = np.empty((3000, 6))
    for k in range(3):
        i = lab == k
        x[i] = flat.exp(rng.multivariate_normal(np.zeros(4), cov[k], size=i.sum()), mu[k][None])
    g = GeodesicMixture(m, max_components=10).fit(x)
    assert g.n_components_ == 3 and g.converged_
    r, c = linear_sum_assignment(flat.dist(g.means_[:, None], mu[None]))
    assert np.all(flat.dist(g.means_[r], mu[c]) < 0.02)
    np.testing.assert_allclose(g.weights_[r], w[c], atol=0.03)
    for i, j in zip(r, c):
        np.testing.assert_allclose(g.covariances_[i], cov[j], atol=0.004)


def test_search_tolerance_returns_the_model_of_the_exact_search(known):
    g, x, _ = known
    exact = GeodesicMixture(spheres3(), max_components=12, covariance="full", random_state=0,
                            search_tol=None).fit(x)
    assert exact.n_components_ == g.n_components_ and g.n_iter_ < exact.n_iter_
    r, c = linear_sum_assignment(ProductManifold([spheres3()]).dist(g.means_[:, None], exact.means_[None]))
    np.testing.assert_allclose(g.means_[r], exact.means_[c], atol=1e-4)
    np.testing.assert_allclose(g.weights_[r], exact.weights_[c], atol=1e-4)
    assert g.log_likelihood_ / len(x) == pytest.approx(exact.log_likelihood_ / len(x), abs=1e-4)
    # the returned model's round holds its numbers after the final EM to tol
    best = [h for h in g.history_ if h["n_components"] == g.n_components_]
    assert len(best) == 1 and best[0]["log_likelihood"] == g.log_likelihood_ and best[0]["converged"]


def test_seeded_by_default_and_unseeded_on_request():
    from priors.kinematic import GFMMPrior

    rng = np.random.default_rng(5)
    w, mu, cov = true_mixture(rng)
    x, _ = draw_mixture(rng, w, mu, cov, 600)
    a = GeodesicMixture(spheres3(), max_components=5).fit(x)
    b = GeodesicMixture(spheres3(), max_components=5).fit(x)
    c = GeodesicMixture(spheres3(), max_components=5, random_state=0).fit(x)
    for other in (b, c):
        np.testing.assert_array_equal(a.means_, other.means_)
        np.testing.assert_array_equal(a.covariances_, other.covariances_)
        assert a.history_ == [dict(h, seconds=a.history_[i]["seconds"]) for i, h in enumerate(other.history_)]
    assert GeodesicMixture(spheres3()).random_state == 0 and GFMMPrior().random_state == 0
    fresh = GeodesicMixture(spheres3(), max_components=5, random_state=None).fit(x)   # fresh entropy
    assert fresh.n_components_ >= 1 and fresh.weights_.sum() == pytest.approx(1.0)
