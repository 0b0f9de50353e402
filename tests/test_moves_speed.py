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


def _waves_of(prior):
    from tracker.filter.model import PoseModel
    from tracker.filter.moves import move_blocks, move_waves

    model = PoseModel(prior, None, body.BodyModel(np.full(14, 0.3)))
    blocks = move_blocks(model)
    return model, blocks, move_waves(model, blocks)


def test_waves_hold_moves_that_share_no_keypoint_and_no_factor(limbs, local_prior, pairs):
    for prior in (limbs, local_prior):
        model, blocks, waves = _waves_of(prior)
        assert sorted(i for w in waves for i in w) == list(range(len(blocks)))
        assert len(waves) == 3                           # hips, head, clavicles; then upper limbs; then lower
        for wave in waves:
            for a in wave:
                for b in wave:
                    if a < b:
                        assert not np.intersect1d(blocks[a][2], blocks[b][2]).size
                        fa, fb = model.factor_groups, model.factor_bones
                        if fa is not None:
                            assert not set(fa(blocks[a][0])) & set(fa(blocks[b][0]))
                        else:
                            assert not np.intersect1d(fb(blocks[a][0]), blocks[b][0]).size
    whole = GFMMPrior(body.fitted_pose_manifold, max_components=2, random_state=0).fit(pairs.poses, pairs.next_poses)
    model, blocks, waves = _waves_of(whole)
    assert waves == [[i] for i in range(len(blocks))]   # one density: one move at a time


def test_a_wave_leaves_the_target_of_its_moves_one_by_one(local_prior, walk):
    """The moves of a wave drawn together (one projection) and the same moves one after
    the other in the same order leave the same posterior: after 15 sweeps from the prior's
    draws, 3000 particles agree in every joint's mean to within 4.5 standard errors and in
    spread to 6 %.  (Scoring a move by another's keypoints shifts the means by tens of
    standard errors.)"""
    from priors.manifold import assume_valid
    from tracker.filter.model import Frame, PoseModel
    from tracker.filter.moves import ResampleMove
    from tracker.filter.root import RootState
    from tracker.filter.state import ParticleState

    rig = CameraRig.default(4)
    kp = simulate(walk.positions[:12], rig, DetectorNoise(sigma_px=3.0), np.random.default_rng(1))
    lik = KeypointLikelihood(rig, sigma_px=3.0, outlier_rate=0.01)
    model = PoseModel(local_prior, lik, body.BodyModel(walk.lengths))
    n, k = 3000, 10
    x0 = np.repeat(walk.directions[k][None], n, axis=0)
    frame = Frame(kp.uv[:, k + 1], kp.visible[:, k + 1], None)
    out = []
    for together in (True, False):
        mover = ResampleMove(model, 15)
        mover.prepare()
        assert len(mover.waves) < len(mover.blocks)
        if not together:
            mover.waves = [[i] for w in mover.waves for i in w]
            mover._wave_plans = [mover._plan(w) for w in mover.waves]
        rng = np.random.default_rng(3)
        state = ParticleState(RootState.repeat(walk.rotation[k + 1], walk.translation[k + 1], n),
                              local_prior.sample(x0, rng), x0, x0)
        steps = np.array([np.mean(local_prior.sigma_[cols]) for _, cols, *_ in mover.blocks])
        with assume_valid():
            _, joints, ll, rate = mover.move(state, frame, rng, steps, fixed_root=True)
        out.append((joints, ll, rate))
    (ja, la, ra), (jb, lb, rb) = out
    se = np.sqrt(ja.var(axis=0) / n + jb.var(axis=0) / n)
    assert np.max(np.abs(ja.mean(axis=0) - jb.mean(axis=0)) / se) < 4.5
    spread = ja.std(axis=0).mean(axis=-1) / jb.std(axis=0).mean(axis=-1)
    assert np.all(np.abs(spread[1:] - 1.0) < 0.06), spread        # the pelvis is the fixed root
    assert np.all(np.abs(ra - rb) < 0.03), (ra, rb)
