"""Properties of the sphere geometry, tangent frames and Frechet means."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from hypothesis.extra.numpy import arrays

from priors.manifold import (
    BoneSpheres, Euclidean, ProductManifold, frechet_mean, normalize, parallel_transport,
    reference_from_data, slerp, sphere_dist, sphere_exp, sphere_log, tangent_basis,
)

finite = st.floats(-1.0, 1.0, allow_nan=False, width=64)
vec3 = arrays(np.float64, (3,), elements=finite).filter(lambda v: np.linalg.norm(v) > 1e-3)


def unit(v):
    return v / np.linalg.norm(v)


@settings(max_examples=200, deadline=None)
@given(vec3, vec3, st.floats(0.0, 3.0))
def test_log_exp_round_trip(a, b, t):
    x = unit(a)
    # a tangent vector at x with norm t < pi
    u = b - np.dot(b, x) * x
    if np.linalg.norm(u) < 1e-6:
        return
    v = t * unit(u)
    y = sphere_exp(x, v)
    assert abs(np.linalg.norm(y) - 1) < 1e-12
    np.testing.assert_allclose(sphere_log(x, y), v, atol=1e-8)
    assert abs(sphere_dist(x, y) - t) < 1e-8


@settings(max_examples=200, deadline=None)
@given(vec3, vec3)
def test_exp_log_round_trip_and_symmetry(a, b):
    x, y = unit(a), unit(b)
    if np.dot(x, y) < -1 + 1e-8:
        return
    np.testing.assert_allclose(sphere_exp(x, sphere_log(x, y)), y, atol=1e-8)
    assert abs(sphere_dist(x, y) - sphere_dist(y, x)) < 1e-12
    assert abs(np.linalg.norm(sphere_log(x, y)) - sphere_dist(x, y)) < 1e-9
    assert abs(np.dot(sphere_log(x, y), x)) < 1e-9


def test_small_angles_are_accurate():
    x = np.array([0.0, 0.0, 1.0])
    for t in [1e-12, 1e-8, 1e-5, 1e-3]:
        y = sphere_exp(x, np.array([t, 0.0, 0.0]))
        np.testing.assert_allclose(sphere_log(x, y), [t, 0, 0], rtol=1e-6, atol=1e-15)
        assert abs(sphere_dist(x, y) - t) < 1e-3 * t + 1e-16


def test_antipode_is_defined():
    x = normalize(np.array([[0.3, -0.2, 0.9], [0, 0, 1.0]]))
    v = sphere_log(x, -x)
    assert np.all(np.isfinite(v))
    np.testing.assert_allclose(np.linalg.norm(v, axis=-1), np.pi)
    np.testing.assert_allclose(np.sum(v * x, axis=-1), 0, atol=1e-12)
    np.testing.assert_allclose(sphere_exp(x, v), -x, atol=1e-12)
    np.testing.assert_allclose(sphere_dist(x, -x), np.pi)


def test_batching_broadcasts():
    rng = np.random.default_rng(0)
    x = normalize(rng.normal(size=(4, 1, 3)))
    y = normalize(rng.normal(size=(1, 5, 3)))
    d = sphere_dist(x, y)
    assert d.shape == (4, 5)
    assert sphere_log(x, y).shape == (4, 5, 3)
    for i in range(4):
        for j in range(5):
            assert abs(d[i, j] - np.arccos(np.clip(x[i, 0] @ y[0, j], -1, 1))) < 1e-7


def test_parallel_transport_is_isometry_and_tangent():
    rng = np.random.default_rng(1)
    a = normalize(rng.normal(size=(100, 3)))
    b = normalize(rng.normal(size=(100, 3)))
    basis = tangent_basis(a)
    e = parallel_transport(basis, a[:, None], b[:, None])
    gram = np.einsum("nid,njd->nij", e, e)
    np.testing.assert_allclose(gram, np.broadcast_to(np.eye(2), gram.shape), atol=1e-10)
    np.testing.assert_allclose(np.einsum("nid,nd->ni", e, b), 0, atol=1e-10)
    # orientation is kept: e1 x e2 = point
    np.testing.assert_allclose(np.cross(e[:, 0], e[:, 1]), b, atol=1e-10)


def test_slerp_endpoints_and_midpoint():
    x = np.array([1.0, 0, 0])
    y = np.array([0, 1.0, 0])
    np.testing.assert_allclose(slerp(x, y, 0.0), x, atol=1e-12)
    np.testing.assert_allclose(slerp(x, y, 1.0), y, atol=1e-12)
    np.testing.assert_allclose(slerp(x, y, 0.5), normalize(x + y), atol=1e-12)
    t = np.array([0.25, 0.5])
    out = slerp(np.stack([x, x]), np.stack([y, y]), t)
    np.testing.assert_allclose(sphere_dist(x, out), t * np.pi / 2, atol=1e-12)


def _three_bones():
    ref = normalize(np.array([[0, 0, 1.0], [0, 1.0, 0], [1.0, 1.0, 0]]))
    return BoneSpheres(ref, tangent_basis(ref), np.eye(6))


def test_bone_spheres_coordinates_round_trip():
    m = _three_bones()
    rng = np.random.default_rng(2)
    base = m.exp(0.5 * rng.normal(size=(50, 6)), np.broadcast_to(m.reference, (50, 3, 3)))
    v = 0.7 * rng.normal(size=(50, 6))
    y = m.exp(v, base)
    np.testing.assert_allclose(m.log(y, base), v, atol=1e-9)
    # the coordinates are an isometry: |v| equals the product geodesic distance
    np.testing.assert_allclose(m.dist(base, y), np.linalg.norm(v, axis=-1), atol=1e-9)


def test_frames_are_continuous_away_from_antipode():
    m = _three_bones()
    rng = np.random.default_rng(3)
    x = m.exp(0.8 * rng.normal(size=(200, 6)), np.broadcast_to(m.reference, (200, 3, 3)))
    dx = m.exp(1e-6 * rng.normal(size=(200, 6)), x)
    jump = np.abs(m.frames(x) - m.frames(dx)).max()
    assert jump < 1e-4


def test_check_frames_rejects_antipode():
    m = _three_bones()
    x = np.broadcast_to(m.reference, (2, 3, 3)).copy()
    m.check_frames(x)
    x[1, 2] = -m.reference[2]
    with pytest.raises(ValueError, match="bone2"):
        m.check_frames(x)


def test_check_points_errors():
    m = _three_bones()
    with pytest.raises(ValueError, match="shape"):
        m.check_points(np.zeros((4, 2, 3)))
    bad = np.broadcast_to(m.reference, (4, 3, 3)).copy()
    bad[1, 1, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        m.check_points(bad)
    bad[1, 1] = [2.0, 0, 0]
    with pytest.raises(ValueError, match="unit"):
        m.check_points(bad)


def test_assume_valid_skips_the_value_checks_only_within_it():
    from priors.manifold import assume_valid

    m = _three_bones()
    bad = np.broadcast_to(m.reference, (4, 3, 3)).copy()
    bad[1, 1] = [2.0, 0, 0]
    with assume_valid():
        assert m.check_points(bad) is not None
        with pytest.raises(ValueError, match="shape"):
            m.check_points(np.zeros((4, 2, 3)))
    with pytest.raises(ValueError, match="unit"):
        m.check_points(bad)
    with pytest.raises(RuntimeError):
        with assume_valid():
            raise RuntimeError
    with pytest.raises(ValueError, match="unit"):       # left on an exception too
        m.check_points(bad)


def test_frechet_mean_recovers_centre_and_weights():
    rng = np.random.default_rng(4)
    centre = normalize(np.array([[0.2, 0.3, 1.0], [1.0, 0, 0]]))
    m = BoneSpheres(centre, tangent_basis(centre), np.eye(4))
    # symmetric samples around the centre: the Frechet mean is the centre
    v = 0.4 * rng.normal(size=(500, 4))
    v = np.concatenate([v, -v])
    pts = m.exp(v, np.broadcast_to(centre, (1000, 2, 3)))
    mean, n_iter = frechet_mean(pts, tol=1e-12)
    np.testing.assert_allclose(mean, centre, atol=1e-9)
    assert n_iter < 100
    # weights select a subset: a weighted mean equals the unweighted mean of that subset
    w = np.zeros((2, 1000))
    w[0, :500] = 1.0
    w[1] = 1.0
    means, _ = frechet_mean(pts, w, tol=1e-12)
    sub, _ = frechet_mean(pts[:500], tol=1e-12)
    np.testing.assert_allclose(means[0], sub, atol=1e-9)
    np.testing.assert_allclose(means[1], centre, atol=1e-9)
    # the gradient vanishes at the mean
    g = np.mean(sphere_log(means[0][None], pts[:500]), axis=0)
    assert np.abs(g).max() < 1e-9


def test_reference_from_data_refuses_spread_bones():
    rng = np.random.default_rng(5)
    d = normalize(rng.normal(size=(4000, 2, 3)))
    d[:, 0] = normalize(d[:, 0] * 0.1 + [0, 0, 1])
    with pytest.raises(ValueError, match=r"bones \[1\]"):
        reference_from_data(d)
    ref = reference_from_data(d[:, :1])
    assert ref[0, 2] > 0.99


def test_product_manifold_splits_and_joins():
    bones = _three_bones()
    prod = ProductManifold([bones, Euclidean(2)])
    assert prod.dim == 8 and prod.ambient_dim == 11
    rng = np.random.default_rng(6)
    base = prod.join([np.broadcast_to(bones.reference, (10, 3, 3)), rng.normal(size=(10, 2))])
    v = 0.5 * rng.normal(size=(10, 8))
    y = prod.exp(v, base)
    np.testing.assert_allclose(prod.log(y, base), v, atol=1e-9)
    np.testing.assert_allclose(prod.dist(base, y), np.linalg.norm(v, axis=-1), atol=1e-9)
    mean = prod.mean(y, np.ones((1, 10)), base[:1], 1e-12, 100)
    assert mean.shape == (1, 11)
    np.testing.assert_allclose(mean[0, 9:], y[:, 9:].mean(axis=0))


def test_log_of_some_bones_equals_the_columns_of_the_whole_log():
    from tracker import body

    m = body.pose_manifold()
    rng = np.random.default_rng(21)
    n = 50
    base = m.exp(0.5 * rng.normal(size=(n, m.dim)), np.broadcast_to(m.reference, (n, 14, 3)))
    x = m.exp(0.3 * rng.normal(size=(n, m.dim)), base)
    whole = m.log(x, base)
    li, ri = body.BONE_INDEX["lhip"], body.BONE_INDEX["rhip"]
    for bones in ([li], [ri], [li, ri], [body.BONE_INDEX["lforearm"]], [1, 2, 9], None):
        cols = m.coordinates_of(bones)
        np.testing.assert_allclose(m.log_of(x, base, bones), whole[:, cols], atol=1e-14)
    assert m.coordinates_of([ri]).size == 0            # the tied bone has no coordinate of its own
    assert m.coordinates_of([li]).size == 1            # the hip moves on a circle
