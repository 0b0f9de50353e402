"""The moves' evaluation of the prior with the past fixed equals the full rescoring to the digit."""
import numpy as np
import pytest

from observations.camera import CameraRig
from observations.keypoints import DetectorNoise, KeypointLikelihood, simulate
from priors.factored import FactoredGFMM
from priors.kinematic import GFMMPrior
from tracker import body
from tracker.data.dataset import pose_pairs
from tracker.filter.moves import shared_factors, whole_order
from tracker.filter.particle import InitialState, ParticleFilter
from tracker.filter.root import ConstantVelocityRoot

LIMBS = [[0, 3], [1, 2], [4, 5], [7], [8, 9, 10], [11, 12, 13]]


@pytest.fixture(scope="module")
def pairs(walk_and_wave):
    return pose_pairs(walk_and_wave)


@pytest.fixture(scope="module")
def limbs(pairs):
    return FactoredGFMM(body.fitted_pose_manifold, groups=LIMBS, max_components=3).fit(pairs.poses,
                                                                                         pairs.next_poses)


def _states(pairs, prior, n, seed):
    """Random current poses and next poses near the data's, ``(n, B, 3)`` each."""
    rng = np.random.default_rng(seed)
    m = prior.manifold_
    i = rng.integers(0, len(pairs.poses), n)
    return pairs.poses[i], m.exp(0.05 * rng.standard_normal((n, m.dim)), pairs.next_poses[i])


def _check_given(prior, x, y, y2):
    given = prior.given(x)
    for prune in (False, True):
        assert np.array_equal(given.log_prob_widths(y, (1.0, 2.0, 16.0), prune),
                              prior.log_prob_widths(x, y, (1.0, 2.0, 16.0), prune))
    assert np.array_equal(given.log_prob(y2), prior.log_prob(x, y2))      # other next poses, same poses


def test_given_poses_equal_the_full_density(pairs, limbs):
    whole = GFMMPrior(body.fitted_pose_manifold, max_components=3).fit(pairs.poses, pairs.next_poses)
    assert whole._fast is not None                       # per-bone blocks: the compiled pose part
    dense = [(g, p) for g, p in limbs.parts_ if p._fast is None]
    assert dense                                         # a limb's full covariance: the numpy form
    for n in (1, 7, 300):
        x, y = _states(pairs, whole, n, n)
        y2 = _states(pairs, whole, n, n + 1)[1]
        _check_given(whole, x, y, y2)
        for g, p in limbs.parts_:
            _check_given(p, x[:, g], y[:, g], y2[:, g])


def test_pose_terms_kernel_equals_log_prob_block(pairs):
    from priors.kernels import log_prob_block, log_prob_terms, pose_terms

    prior = GFMMPrior(body.fitted_pose_manifold, max_components=4).fit(pairs.poses, pairs.next_poses)
    fast = prior._fast
    x, y = _states(pairs, prior, 50, 3)
    x = np.ascontiguousarray(x)
    u = np.ascontiguousarray(30.0 * prior.manifold_.log(y, x))
    coef, margin, *rest = fast.marg.model_args()
    for mg in (margin, np.inf):
        full = log_prob_block(x, u, coef, mg, *rest, fast.mean_u, *fast.gain, *fast.prec, fast.logdet_c)
        terms = pose_terms(x, coef, mg, *rest)
        cand, logw, _, count = terms
        assert np.all(count >= 1) and np.all(count <= fast.mean_u.shape[0])
        np.testing.assert_allclose(np.exp(logw).sum(axis=1), 1.0, rtol=1e-12)
        assert np.array_equal(log_prob_terms(u, *terms, fast.mean_u, *fast.gain, *fast.prec, fast.logdet_c,
                                             fast.marg.swap), full)


@pytest.mark.parametrize("tail", [0.0, 0.1])
def test_given_factors_equal_log_prob_parts(pairs, limbs, tail):
    limbs.tail_weight = tail
    try:
        x, y = _states(pairs, limbs, 64, 5)
        given = limbs.given(x)
        for bones in (None, [1], [8, 9], [7], [0, 3], [2, 12]):
            assert np.array_equal(given.log_prob_parts(y, bones), limbs.log_prob_parts(x, y, bones))
        assert np.array_equal(given.log_prob(y), limbs.log_prob(x, y))
    finally:
        limbs.tail_weight = 0.0


def test_factor_groups_share_the_moves_of_a_limb(limbs):
    from tracker.filter.model import PoseModel
    from tracker.filter.moves import move_blocks

    model = PoseModel(limbs, None, body.BodyModel(np.full(14, 0.3)))
    blocks = move_blocks(model)
    slot = shared_factors(model, blocks)
    assert slot is not None
    for (bones, *_), k in zip(blocks, slot):
        group = [i for i, g in enumerate(LIMBS) if set(g) & set(bones.tolist())]
        assert all(model.factor_groups(b) == tuple(group) for (b, *_), kk in zip(blocks, slot) if kk == k)
    order = whole_order(model, blocks, slot)
    assert [model.factor_groups(blocks[slot.index(k)][0])[0] for k in order] == list(range(len(LIMBS)))


def _track(limbs, walk_and_wave, proposal, rescore: bool):
    test = walk_and_wave[0]
    rig = CameraRig.default(4)
    kp = simulate(test.positions[:12], rig, DetectorNoise(sigma_px=3.0), np.random.default_rng(1))
    lik = KeypointLikelihood(rig, sigma_px=3.0, outlier_rate=0.01)
    root = ConstantVelocityRoot().fit([(p.rotation, p.translation) for p in walk_and_wave])
    pf = ParticleFilter(limbs, lik, body.BodyModel(test.lengths), 40, root_model=root, proposal=proposal, moves=3)
    if rescore:                      # every factor recomputed in full at every move, as before the cache
        prepare = pf.mover.prepare

        def recomputing(*args, **kw):
            prepare(*args, **kw)
            pf.mover.shared = pf.mover.whole = None

        pf.mover.prepare = recomputing
        model = pf.model
        model.given_parts = lambda previous, before: (
            lambda d, bones=None: model.transition_parts(d, previous, before, bones))
    init = InitialState.from_decomposition(test.rotation, test.translation, test.directions)
    res = pf.run(kp, init, np.random.default_rng(2))
    assert (pf.mover.shared is None) == rescore and (pf.mover.whole is None) == rescore
    return res


@pytest.mark.parametrize("proposal", ["partitioned", "bootstrap"])
def test_kept_factors_track_as_the_full_rescoring(limbs, walk_and_wave, proposal):
    limbs.tail_weight = 0.1
    try:
        fast = _track(limbs, walk_and_wave, proposal, rescore=False)
        full = _track(limbs, walk_and_wave, proposal, rescore=True)
    finally:
        limbs.tail_weight = 0.0
    for name in ("estimates", "ess", "log_evidence", "acceptance"):
        assert np.array_equal(getattr(fast, name), getattr(full, name), equal_nan=True), name
