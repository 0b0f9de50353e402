"""Resampling schemes: unbiasedness, agreement with filterpy, log-weight bookkeeping."""
import numpy as np
import pytest
from filterpy.monte_carlo import (
    multinomial_resample,
    residual_resample,
    stratified_resample,
    systematic_resample,
)

from tracker.filter import resampling as rs


@pytest.fixture
def global_np_random():
    """filterpy draws from the global state: seed it for the test, then restore it."""
    state = np.random.get_state()
    yield np.random
    np.random.set_state(state)


def crafted_weights():
    """Uneven weights with a zero, a dominant particle and several near-ties."""
    w = np.array([0.0, 0.31, 0.02, 0.17, 0.0, 0.05, 0.05, 0.29, 0.01, 0.1])
    return w / w.sum()


def mean_counts(scheme, w, rng, n, draws):
    counts = np.zeros(w.size)
    for _ in range(draws):
        counts += np.bincount(scheme(w, rng, n), minlength=w.size)
    return counts / draws


def test_schemes_are_registered_by_name():
    assert set(rs.SCHEMES) == {"systematic", "stratified", "multinomial", "residual"}
    w = crafted_weights()
    for name, fn in rs.SCHEMES.items():
        a = rs.resample(w, np.random.default_rng(3), scheme=name)
        b = fn(w, np.random.default_rng(3))
        np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="unknown resampling scheme 'bogus'"):
        rs.resample(w, np.random.default_rng(0), scheme="bogus")


@pytest.mark.parametrize("name", sorted(rs.SCHEMES))
@pytest.mark.parametrize("n", [None, 7, 23])
def test_every_scheme_is_unbiased(name, n):
    w = crafted_weights()
    n_draws = w.size if n is None else n
    draws = 6000
    rng = np.random.default_rng(11)
    mean = mean_counts(rs.SCHEMES[name], w, rng, n, draws)
    expected = n_draws * w
    # A count's variance is at most the multinomial n w (1 - w), or 1/4 for the grid
    # schemes (whose counts take two adjacent values); 5 standard errors of the mean.
    var = np.maximum(n_draws * w * (1 - w), 0.25)
    np.testing.assert_array_less(np.abs(mean - expected), 5 * np.sqrt(var / draws) + 1e-12)
    assert mean[w == 0].sum() == 0.0   # a zero-weight particle never survives


@pytest.mark.parametrize("name", ["systematic", "stratified", "residual"])
def test_low_variance_schemes_keep_counts_near_n_w(name):
    """Systematic and residual counts are floor(n w) or more; systematic at most ceil."""
    w = crafted_weights()
    rng = np.random.default_rng(5)
    for _ in range(200):
        c = np.bincount(rs.SCHEMES[name](w, rng), minlength=w.size)
        assert c.sum() == w.size
        if name == "systematic":
            assert ((c == np.floor(w.size * w)) | (c == np.ceil(w.size * w))).all()
        if name == "residual":
            assert (c >= np.floor(w.size * w)).all()
        if name == "stratified":   # one position per stratum: at most ceil(n w) + 1
            assert (c <= np.ceil(w.size * w) + 1).all()


@pytest.mark.parametrize("seed", range(8))
def test_systematic_agrees_with_filterpy_given_the_same_uniform(seed, global_np_random):
    w = np.random.default_rng(seed).dirichlet(np.full(50, 0.3))
    w[seed] = 0.0
    w /= w.sum()
    global_np_random.seed(seed)
    reference = systematic_resample(w)
    global_np_random.seed(seed)
    u0 = global_np_random.random()
    np.testing.assert_array_equal(rs.systematic_from_uniform(w, u0), reference)


@pytest.mark.parametrize("seed", range(8))
def test_stratified_agrees_with_filterpy_given_the_same_uniforms(seed, global_np_random):
    w = np.random.default_rng(100 + seed).dirichlet(np.full(50, 0.3))
    w[2 * seed] = 0.0
    w /= w.sum()
    global_np_random.seed(seed)
    reference = stratified_resample(w)
    global_np_random.seed(seed)
    u = global_np_random.random(w.size)
    np.testing.assert_array_equal(rs.stratified_from_uniforms(w, u), reference)


@pytest.mark.parametrize("seed", range(4))
def test_multinomial_agrees_with_filterpy_given_the_same_uniforms(seed, global_np_random):
    w = np.random.default_rng(200 + seed).dirichlet(np.full(40, 0.5))
    global_np_random.seed(seed)
    reference = multinomial_resample(w)
    global_np_random.seed(seed)
    u = global_np_random.random(w.size)
    np.testing.assert_array_equal(rs.multinomial_from_uniforms(w, u), reference)


def test_filterpy_residual_is_biased_and_ours_is_not(global_np_random):
    """filterpy 2.0.0 takes ``w - floor(N w)`` as the residual instead of ``N w - floor(N w)``.

    With ten particles of weight 0.05 and one of 0.5 (N = 11), the heavy particle gets
    floor(5.5) = 5 copies and six draws remain.  The correct residuals are 0.55 for each
    light particle and 0.5 for the heavy one, so each light particle should survive 0.55
    times on average.  filterpy's "residuals" are 0.05 (light) and 0.5 - 5 = -4.5 (heavy);
    normalised by their negative sum they make a non-monotone "CDF" whose search always
    lands on the heavy particle: all 11 indices are the heavy one, every time.
    """
    w = np.array([0.05] * 10 + [0.5])
    n = w.size
    assert (w - np.floor(n * w)).min() < 0        # filterpy's residual is negative
    draws = 3000

    global_np_random.seed(0)
    theirs = np.zeros(n)
    for _ in range(draws):
        theirs += np.bincount(residual_resample(w), minlength=n)
    theirs /= draws

    ours = mean_counts(rs.residual, w, np.random.default_rng(0), None, draws)
    se = np.sqrt(n * w * (1 - w) / draws)
    np.testing.assert_array_less(np.abs(ours - n * w), 5 * se)
    assert np.all(theirs[:10] == 0.0) and theirs[10] == n      # biased: 0 vs 0.55 expected
    assert np.abs(theirs - n * w).max() > 50 * se.max()


def test_residual_deterministic_part():
    w = np.array([0.5, 0.25, 0.125, 0.125])
    copies, res = rs.residual_copies(w)
    np.testing.assert_array_equal(copies, [2, 1, 0, 0])
    np.testing.assert_allclose(res, [0.0, 0.0, 0.5, 0.5])
    rng = np.random.default_rng(1)
    for _ in range(20):
        idx = rs.residual(w, rng)
        np.testing.assert_array_equal(idx[:3], [0, 0, 1])
        assert idx[3] in (2, 3)
    # exact multiples of 1/N need no random draw at all
    np.testing.assert_array_equal(rs.residual(np.array([0.5, 0.0, 0.5]), None, 4), [0, 0, 2, 2])


@pytest.mark.parametrize("name", sorted(rs.SCHEMES))
def test_same_seed_same_indices_different_seed_different(name):
    w = np.random.default_rng(0).dirichlet(np.ones(200))
    a = rs.resample(w, np.random.default_rng(42), name)
    b = rs.resample(w, np.random.default_rng(42), name)
    c = rs.resample(w, np.random.default_rng(43), name)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert a.shape == (200,) and a.dtype.kind == "i" and a.min() >= 0 and a.max() < 200


def test_schemes_reject_bad_weights():
    rng = np.random.default_rng(0)
    for bad in (np.array([0.5, 0.6]), np.array([1.5, -0.5]), np.array([np.nan, 1.0]),
                np.ones((2, 2)) / 4, np.array([])):
        for fn in rs.SCHEMES.values():
            with pytest.raises(ValueError):
                fn(bad, rng)
    with pytest.raises(ValueError, match="u0"):
        rs.systematic_from_uniform(np.array([1.0]), 1.0)


def test_tail_rounding_never_selects_a_zero_weight_particle():
    # cumsum(1/7 x 7) ends a hair below 1; a naive search for a position in that gap
    # runs into the trailing zero-weight particles (or past the end)
    w = np.concatenate([np.full(7, 1 / 7), [0.0, 0.0]])
    top = np.nextafter(1.0, 0.0)
    assert np.cumsum(w)[6] < top
    assert np.searchsorted(np.cumsum(w), top, side="right") > 6
    assert rs.systematic_from_uniform(w, top).max() == 6
    assert rs.multinomial_from_uniforms(w, np.array([top]))[0] == 6
    assert rs.stratified_from_uniforms(w, np.full(9, top)).max() == 6


# ----------------------------------------------------------------------------- weights


def test_ess_of_uniform_and_one_hot_weights():
    assert rs.effective_sample_size(np.full(500, -3.7)) == pytest.approx(500, rel=1e-12)
    one_hot = np.full(500, -np.inf)
    one_hot[17] = 12.0
    assert rs.effective_sample_size(one_hot) == pytest.approx(1.0, rel=1e-12)
    # k equal weights among N: ESS = k
    lw = np.full(100, -np.inf)
    lw[:25] = 0.0
    assert rs.effective_sample_size(lw) == pytest.approx(25.0)


def test_ess_is_stable_for_huge_log_weights_and_matches_the_direct_formula():
    rng = np.random.default_rng(2)
    lw = rng.normal(scale=3.0, size=300)
    w = np.exp(lw) / np.exp(lw).sum()
    direct = 1.0 / np.sum(w ** 2)
    assert rs.effective_sample_size(lw) == pytest.approx(direct, rel=1e-10)
    assert rs.effective_sample_size(lw - 1e5) == pytest.approx(direct, rel=1e-10)
    assert rs.effective_sample_size(lw + 1e5) == pytest.approx(direct, rel=1e-10)


def test_normalise_log_weights():
    lw = np.array([-1000.0, -1001.0, -np.inf, np.nan])
    w, log_norm = rs.normalise_log_weights(lw)
    e = np.exp([0.0, -1.0])
    np.testing.assert_allclose(w, [e[0] / e.sum(), e[1] / e.sum(), 0.0, 0.0], rtol=1e-14)
    assert log_norm == pytest.approx(-1000.0 + np.log(e.sum()), rel=1e-14)
    assert w.sum() == pytest.approx(1.0, abs=1e-15)
    # log_norm is the logsumexp: shifting every log-weight shifts it by the same amount
    w2, log_norm2 = rs.normalise_log_weights(lw + 5.0)
    np.testing.assert_allclose(w2, w)
    assert log_norm2 == pytest.approx(log_norm + 5.0)


@pytest.mark.parametrize("lw", [
    [-np.inf, -np.inf, -np.inf],
    [np.nan, np.nan],
    [np.nan, -np.inf, np.nan],
])
def test_degenerate_weights_are_detected(lw):
    lw = np.array(lw)
    assert rs.is_degenerate(lw)
    assert rs.effective_sample_size(lw) == 0.0
    with pytest.raises(rs.DegenerateWeightsError, match="-inf or NaN"):
        rs.normalise_log_weights(lw)
    assert issubclass(rs.DegenerateWeightsError, ValueError)


def test_one_finite_weight_is_not_degenerate():
    lw = np.array([np.nan, -np.inf, -1e300])
    assert not rs.is_degenerate(lw)
    w, _ = rs.normalise_log_weights(lw)
    np.testing.assert_array_equal(w, [0.0, 0.0, 1.0])


def test_positive_infinite_log_weight_is_an_error():
    with pytest.raises(ValueError, match=r"log_weights\[1\] is \+inf"):
        rs.normalise_log_weights(np.array([0.0, np.inf]))
    with pytest.raises(ValueError, match="shape"):
        rs.is_degenerate(np.zeros((2, 3)))
