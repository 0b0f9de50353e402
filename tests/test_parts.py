"""The local form of a prior's density: its factors add up to ``log_prob``, and changing
one bone changes only that bone's factors."""
import numpy as np
import pytest

from priors.base import combine_parts, has_parts, log_prob_parts
from priors.diffusion import GaussianDiffusion, LocalDiffusion
from priors.factored import FactoredGFMM, bone_groups
from priors.kinematic import GFMMPrior
from priors.momentum import MomentumPrior
from priors.tangent_gmm import TangentGMMPrior
from tracker import body
from tracker.filter.moves import move_blocks, own_factors


@pytest.fixture(scope="module")
def triples(walk_and_wave):
    from tracker.data.dataset import pose_triples

    return pose_triples(walk_and_wave)


M = body.fitted_pose_manifold
MAKERS = {
    "diffusion": lambda: GaussianDiffusion(M),
    "local": lambda: LocalDiffusion(M),
    "factored": lambda: FactoredGFMM(M, max_components=3),
    "factored+tail": lambda: FactoredGFMM(M, max_components=3, tail_weight=0.1),
    "sklearn": lambda: TangentGMMPrior(M, 3, "bone", random_state=0),
    "sklearn+tail": lambda: TangentGMMPrior(M, 3, "bone", random_state=0, tail_weight=0.1),
    "local+momentum": lambda: MomentumPrior(LocalDiffusion(M), reset=0.3),
    "factored+momentum": lambda: MomentumPrior(FactoredGFMM(M, max_components=3), reset=0.3),
    "sklearn+momentum": lambda: MomentumPrior(TangentGMMPrior(M, 3, "bone", random_state=0), reset=0.3),
    "gfmm+momentum": lambda: MomentumPrior(GFMMPrior(M, max_components=3), reset=0.3),
    "gfmm": lambda: GFMMPrior(M, max_components=3),
}


@pytest.fixture(scope="module")
def fitted(triples):
    out = {}
    for name, make in MAKERS.items():
        p = make()
        out[name] = (p.fit(triples.poses, triples.next_poses, triples.previous_poses) if name.endswith("momentum")
                     else p.fit(triples.poses, triples.next_poses))
        out[name].inflation = 1.5          # the local form honours the inflation too
    return out


def _lp(prior, x, y, prev):
    if getattr(prior, "order", 1) == 2:
        return prior.log_prob(x, y, previous=prev)
    return prior.log_prob(x, y)


@pytest.mark.parametrize("name", list(MAKERS))
def test_parts_add_up_to_the_density(fitted, triples, name):
    prior = fitted[name]
    x, y, prev = triples.poses[:150], triples.next_poses[:150], triples.previous_poses[:150]
    parts = log_prob_parts(prior, x, y, previous=prev)
    np.testing.assert_allclose(combine_parts(prior, parts), _lp(prior, x, y, prev), rtol=1e-10, atol=1e-8)
    assert has_parts(prior) == (name != "gfmm")     # momentum has it on any base


@pytest.mark.parametrize("name", list(MAKERS))
def test_changing_one_bone_changes_only_its_factors(fitted, triples, name):
    prior = fitted[name]
    m = prior.manifold_
    rng = np.random.default_rng(3)
    x, y, prev = triples.poses[:120], triples.next_poses[:120], triples.previous_poses[:120]
    total = log_prob_parts(prior, x, y, previous=prev)
    for bones in bone_groups(m):
        v = np.zeros((len(x), m.dim))
        cols = np.flatnonzero(np.isin(m.coordinate_bones, bones))
        v[:, cols] = 0.05 * rng.standard_normal((len(x), cols.size))
        y2 = y.copy()
        y2[:, bones] = m.exp(v, y)[:, bones]
        new = (total - log_prob_parts(prior, x, y, bones, previous=prev)
               + log_prob_parts(prior, x, y2, bones, previous=prev))
        want = _lp(prior, x, y2, prev)
        np.testing.assert_allclose(combine_parts(prior, new), want, rtol=1e-9, atol=1e-7)
        if not name.startswith("gfmm"):                      # a product: a bone's factors are not the body
            assert not np.allclose(log_prob_parts(prior, x, y, bones, previous=prev), total)


@pytest.mark.parametrize("name", [n for n in MAKERS if n != "gfmm"])
def test_factor_bones_name_what_the_factors_read(fitted, triples, name):
    """Changing a bone outside ``factor_bones(bones)`` leaves the factors of ``bones`` as
    they are, and the particle filter keeps each move's factors only when no other
    move's bones are among them (the whole-body GFMM under momentum: never)."""
    from tracker.filter.particle import ParticleFilter

    prior = fitted[name]
    m = prior.manifold_
    x, y, prev = triples.poses[:80], triples.next_poses[:80], triples.previous_poses[:80]
    groups = bone_groups(m)
    rng = np.random.default_rng(4)
    for bones in groups:
        span = set(np.asarray(prior.factor_bones(bones)).tolist())
        assert set(bones) <= span
        outside = [b for g in groups if not span.intersection(g) for b in g]
        y2 = y.copy()
        v = 0.1 * rng.standard_normal((len(x), m.dim))
        y2[:, outside] = m.exp(v, y)[:, outside]
        np.testing.assert_array_equal(log_prob_parts(prior, x, y2, bones, previous=prev),
                                      log_prob_parts(prior, x, y, bones, previous=prev))
    pf = ParticleFilter(prior, None, None, 10)
    assert own_factors(pf.model, move_blocks(pf.model)) == (name != "gfmm+momentum")
