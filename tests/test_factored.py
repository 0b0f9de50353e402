"""A product of per-group GFMM priors: grouping, density convention, persistence."""
import numpy as np
import pytest

from priors.factored import FactoredGFMM, bone_groups
from priors.persist import load_prior
from tracker import body


@pytest.fixture(scope="module")
def pairs(walk_and_wave):
    from tracker.data.dataset import pose_pairs

    return pose_pairs(walk_and_wave)


def test_bone_groups_keep_ties_and_skip_fixed_bones():
    m = body.pose_manifold()
    groups = bone_groups(m)
    assert [body.BONE_INDEX["lhip"], body.BONE_INDEX["rhip"]] in groups
    flat = [b for g in groups for b in g]
    assert body.BONE_INDEX["spine"] not in flat and len(flat) == 13


def test_log_prob_is_the_sum_over_groups_and_samples_keep_constraints(pairs):
    prior = FactoredGFMM(body.fitted_pose_manifold, max_components=3).fit(pairs.poses, pairs.next_poses)
    x, y = pairs.poses[:200], pairs.next_poses[:200]
    total = sum(p.log_prob(x[:, g], y[:, g]) for g, p in prior.parts_)
    np.testing.assert_allclose(prior.log_prob(x, y), total)
    s = prior.sample(x, np.random.default_rng(0))
    li, ri, si = (body.BONE_INDEX[b] for b in ("lhip", "rhip", "spine"))
    np.testing.assert_allclose(s[:, ri], -s[:, li], atol=1e-12)
    np.testing.assert_allclose(s[:, si], x[:, si])
    # the product's samples are consistent with its density: they score like data
    assert prior.score(x, s) > prior.score(x, x[::-1]) + 20


def test_save_load_identical(pairs, tmp_path):
    prior = FactoredGFMM(body.fitted_pose_manifold, max_components=3).fit(pairs.poses, pairs.next_poses)
    path = prior.save(tmp_path / "f.npz")
    back = load_prior(path, bones=body.BONES)
    x, y = pairs.poses[:100], pairs.next_poses[:100]
    np.testing.assert_array_equal(back.log_prob(x, y), prior.log_prob(x, y))
    np.testing.assert_array_equal(back.sample(x, np.random.default_rng(1)), prior.sample(x, np.random.default_rng(1)))


@pytest.fixture(scope="module")
def tailed(pairs):
    return FactoredGFMM(body.fitted_pose_manifold, max_components=3, tail_weight=0.1,
                        tail_inflation=9.0, inflation=1.5).fit(pairs.poses, pairs.next_poses)


def test_tail_saves(pairs, tailed, tmp_path):
    back = load_prior(tailed.save(tmp_path / "t.npz"), bones=body.BONES)
    assert (back.tail_weight, back.tail_inflation, back.inflation) == (0.1, 9.0, 1.5)
    x, y = pairs.poses[:100], pairs.next_poses[:100]
    np.testing.assert_array_equal(back.log_prob(x, y), tailed.log_prob(x, y))
    np.testing.assert_array_equal(back.sample(x, np.random.default_rng(1)), tailed.sample(x, np.random.default_rng(1)))


def test_bad_groups(pairs):
    with pytest.raises(ValueError, match="more than one group"):
        FactoredGFMM(body.fitted_pose_manifold, groups=[[0, 3], [0, 3]]).fit(pairs.poses, pairs.next_poses)
    with pytest.raises(ValueError, match="in no group"):
        FactoredGFMM(body.fitted_pose_manifold, groups=[[0, 3]]).fit(pairs.poses, pairs.next_poses)
    spine_alone = bone_groups(body.pose_manifold()) + [[body.BONE_INDEX["spine"]]]
    with pytest.raises(ValueError, match="must hold a bone with coordinates"):
        FactoredGFMM(body.fitted_pose_manifold, groups=spine_alone).fit(pairs.poses, pairs.next_poses)


def test_groups_that_stop_at_the_iteration_limit_warn_once_by_name(pairs, monkeypatch):
    import warnings

    import priors.factored as factored
    from priors.gfmm import ConvergenceWarning

    real = factored.GFMMPrior
    monkeypatch.setattr(factored, "GFMMPrior", lambda *a, **k: real(*a, mixture_params={"max_iter": 1}, **k))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        FactoredGFMM(body.fitted_pose_manifold, max_components=3).fit(pairs.poses[:400], pairs.next_poses[:400])
    conv = [w for w in caught if issubclass(w.category, ConvergenceWarning)]
    assert len(conv) == 1, [str(w.message) for w in caught]
    assert "12 of 12 groups" in str(conv[0].message) and "lhip+rhip" in str(conv[0].message)


def test_limb_groups_cover_every_bone_with_coordinates_once():
    groups = body.limb_groups()
    flat = sorted(b for g in groups for b in g)
    assert flat == sorted(b for g in bone_groups(body.pose_manifold()) for b in g)
    assert [body.BONE_INDEX[b] for b in ("lclavicle", "lupperarm", "lforearm")] in groups


def _geodesic(m, groups):
    return FactoredGFMM(m, groups=groups, max_components=3)


def _tangent(m, groups):
    from priors.tangent_gmm import TangentGMMPrior

    return TangentGMMPrior(m, n_components=3, structure=groups)


@pytest.mark.parametrize("make", [_geodesic, _tangent], ids=["geodesic", "tangent-plane"])
def test_a_limb_mixture_keeps_the_coupling_a_product_over_bones_loses(make):
    """The forearm turns with the upper arm (its velocity coordinates are the upper arm's,
    plus a little noise).
    Flipping the forearm's velocity keeps every bone's marginal, so the per-bone product
    scores both alike; the limb's mixture knows the two move together."""
    m = body.pose_manifold()
    rng = np.random.default_rng(0)
    n = 3000
    rest = np.broadcast_to(body.REST_DIRECTIONS, (n,) + body.REST_DIRECTIONS.shape)
    x = m.exp(0.15 * rng.standard_normal((n, m.dim)), rest)
    ua, fa = (m.coordinates_of([body.BONE_INDEX[b]]) for b in ("lupperarm", "lforearm"))
    v = 0.03 * rng.standard_normal((n, m.dim))
    v[:, fa] = v[:, ua] + 0.005 * rng.standard_normal((n, fa.size))
    flipped = v.copy()
    flipped[:, fa] = -v[:, fa]
    y, y_flipped = m.exp(v, x), m.exp(flipped, x)
    fit, test = slice(0, 2000), slice(2000, None)
    gaps = {}
    for groups in ("bone", body.limb_groups()):
        prior = make(m, groups).fit(x[fit], y[fit])
        gaps[str(groups)] = prior.score(x[test], y[test]) - prior.score(x[test], y_flipped[test])
    per_bone, limbs = gaps["bone"], gaps[str(body.limb_groups())]
    assert abs(per_bone) < 0.5
    assert limbs > 5.0


def test_the_tangent_plane_baseline_refuses_groups_that_miss_or_repeat_a_bone():
    from priors.tangent_gmm import TangentGMMPrior

    m = body.pose_manifold()
    x = np.broadcast_to(body.REST_DIRECTIONS, (10,) + body.REST_DIRECTIONS.shape)
    for bad in (body.limb_groups()[1:], body.limb_groups() + [[body.BONE_INDEX["head"]]], "limbs"):
        with pytest.raises(ValueError, match="structure"):
            TangentGMMPrior(m, n_components=2, structure=bad).fit(x, x)


def test_the_tolerance_reaches_every_group_and_a_looser_one_takes_fewer_iterations():
    from priors.factored import FactoredGFMM
    from tracker import body
    from tracker.data.dataset import pose_pairs, prepare
    from tracker.data.synthetic import make_corpus

    pairs = pose_pairs([prepare(s, 30.0) for s in make_corpus(n_subjects=2, seconds=4.0, seed=0)])
    fits = {}
    for tol in (1e-6, 1e-3):
        p = FactoredGFMM(body.fitted_pose_manifold, groups=body.limb_groups(), max_components=6, tol=tol,
                         random_state=0).fit(pairs.poses, pairs.next_poses)
        assert all(part.mixture_.tol == tol for _, part in p.parts_)
        fits[tol] = sum(part.mixture_.n_iter_ for _, part in p.parts_)
    assert fits[1e-3] < fits[1e-6]
    assert FactoredGFMM(body.fitted_pose_manifold).tol is None  # the mixture's own default unless asked
