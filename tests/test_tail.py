"""The heavy tail of the per-bone mixtures (``priors.base.HeavyTail``): its density is the
per-group mixture of two widths, its sampler draws from that density, bad settings fail."""
import copy

import numpy as np
import pytest

from priors.factored import FactoredGFMM
from tracker import body

M = body.fitted_pose_manifold


def _makers():
    tangent = pytest.importorskip("priors.tangent_gmm")
    return {
        "factored": lambda: FactoredGFMM(M, max_components=3, tail_weight=0.1, tail_inflation=9.0, inflation=1.5),
        "sklearn": lambda: tangent.TangentGMMPrior(M, 3, "bone", random_state=0, tail_weight=0.1,
                                                   tail_inflation=9.0, inflation=1.5),
    }


@pytest.fixture(scope="module")
def pairs(walk_and_wave):
    from tracker.data.dataset import pose_pairs

    return pose_pairs(walk_and_wave)


@pytest.fixture(scope="module", params=["factored", "sklearn"])
def tailed(request, pairs):
    return _makers()[request.param]().fit(pairs.poses, pairs.next_poses)


def _variant(prior, **settings):
    """The same fitted mixtures with other tail or width settings."""
    other = copy.copy(prior)
    for name, value in settings.items():
        setattr(other, name, value)
    return other


def _groups(prior) -> list[list[int]]:
    """One bone of every factor (the bones of a factor are what factor_bones returns)."""
    seen, heads = set(), []
    for b in np.unique(prior.manifold_.coordinate_bones):
        span = tuple(prior.factor_bones([b]).tolist())
        if span not in seen:
            seen.add(span)
            heads.append([int(b)])
    return heads


def test_tail_is_a_mixture_of_two_widths_in_every_group(pairs, tailed):
    x, y = pairs.poses[:200], pairs.next_poses[:200]
    narrow = _variant(tailed, tail_weight=0.0)
    wide = _variant(tailed, tail_weight=0.0, inflation=1.5 * 9.0)
    groups = _groups(tailed)
    assert len(groups) >= 12                     # one factor per free bone (hips tied)
    expected = sum(np.logaddexp(np.log(0.9) + narrow.log_prob_parts(x, y, g)[:, 0],
                                np.log(0.1) + wide.log_prob_parts(x, y, g)[:, 0]) for g in groups)
    np.testing.assert_allclose(tailed.log_prob(x, y), expected, rtol=1e-12)
    # far steps cost less than under the plain product, usual ones a little more
    assert np.all(tailed.log_prob(x, y) > narrow.log_prob(x, y) + len(groups) * np.log(0.9) - 1e-9)
    assert np.mean(tailed.log_prob(x, x[::-1]) - narrow.log_prob(x, x[::-1])) > 5


def test_tail_samples_follow_its_density(pairs, tailed):
    """Importance weights of the plain product against the tailed one, under the tailed
    one's samples, average to one (a sampler drawing the wide component at another rate
    would not: its mean is the integral of plain * sampled / tailed)."""
    x = np.repeat(pairs.poses[50:51], 40_000, axis=0)
    s = tailed.sample(x, np.random.default_rng(3))
    li, ri = body.BONE_INDEX["lhip"], body.BONE_INDEX["rhip"]
    np.testing.assert_allclose(s[:, ri], -s[:, li], atol=1e-12)       # ties kept by both widths
    plain = _variant(tailed, tail_weight=0.0)
    ratio = np.exp(plain.log_prob(x, s) - tailed.log_prob(x, s))
    assert abs(ratio.mean() - 1.0) < 0.03
    # the same average over the plain product's samples is far from one
    s = plain.sample(x, np.random.default_rng(3))
    assert np.exp(plain.log_prob(x, s) - tailed.log_prob(x, s)).mean() > 1.3


def test_a_tail_as_wide_as_the_prior_is_the_prior(pairs, tailed):
    """The two weights sum to one: with ``tail_inflation = 1`` the mixture is the plain
    density."""
    x, y = pairs.poses[:300], pairs.next_poses[:300]
    np.testing.assert_allclose(_variant(tailed, tail_inflation=1.0).log_prob(x, y),
                               _variant(tailed, tail_weight=0.0).log_prob(x, y), rtol=1e-12)


@pytest.mark.parametrize("name, value", [("tail_weight", 1.0), ("tail_weight", -0.1),
                                         ("tail_inflation", 0.5), ("tail_inflation", np.nan)])
def test_bad_tail_settings_fail(pairs, tailed, name, value):
    x, y = pairs.poses[:10], pairs.next_poses[:10]
    bad = _variant(tailed, **{name: value})
    with pytest.raises(ValueError, match=name):
        bad.log_prob(x, y)
    with pytest.raises(ValueError, match=name):
        bad.sample(x, np.random.default_rng(0))
