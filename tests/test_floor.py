"""The floor: its plane, the ankle-height and trunk-tilt densities, and the likelihood they
multiply (observations.floor)."""
import numpy as np
import pytest

from observations.floor import (ANKLES, NECK, AnkleHeight, Floor, FloorLikelihood, FloorModel, TrunkTilt,
                                DEFAULT_ANKLE_HEIGHT, DEFAULT_TRUNK_TILT)


@pytest.fixture(scope="module")
def small_walk_prior(walk_and_wave):
    from priors.diffusion import LocalDiffusion
    from tracker import body
    from tracker.data.dataset import pose_pairs

    pairs = pose_pairs(walk_and_wave)
    return LocalDiffusion(body.fitted_pose_manifold).fit(pairs.poses, pairs.next_poses)


def _vmf_cos(rng, kappa, n):
    """``cos tau`` of von Mises-Fisher draws on S^2 around the pole (exact inversion)."""
    u = rng.random(n)
    return 1.0 + np.log(u + (1.0 - u) * np.exp(-2.0 * kappa)) / kappa


@pytest.mark.parametrize("spec, axis, sign, height", [("y=0", 1, 1, 0.0), ("z=0.05", 2, 1, 0.05),
                                                      ("-y=1.5", 1, -1, -1.5), (" Y = -0.2 ", 1, 1, -0.2)])
# "-y=1.5": up is -y and the floor is the plane y = 1.5, i.e. -1.5 along up
def test_floor_parses_and_prints_back(spec, axis, sign, height):
    f = Floor.parse(spec)
    assert (f.axis, f.sign) == (axis, sign) and f.height == pytest.approx(height)
    assert Floor.parse(str(f)) == f
    up = np.zeros(3)
    up[axis] = sign
    np.testing.assert_array_equal(f.up, up)
    # a point one metre above the floor, along the up direction
    p = np.zeros(3)
    p[axis] = sign * (f.height + 1.0)
    assert f.heights(p) == pytest.approx(1.0)


@pytest.mark.parametrize("spec", ["y", "w=0", "y=", "y=abc", "y=0=1", "", "y=nan"])
def test_floor_refuses_bad_text_naming_the_option(spec):
    with pytest.raises(ValueError, match="--floor"):
        Floor.parse(spec)


def test_ankle_height_fit_recovers_a_known_mixture():
    rng = np.random.default_rng(0)
    h = np.concatenate([rng.normal(0.08, 0.02, 30000), rng.normal(0.30, 0.10, 10000)])
    m = AnkleHeight(n_components=2).fit(h)
    np.testing.assert_allclose(m.weights_, [0.75, 0.25], atol=0.01)
    np.testing.assert_allclose(m.means_, [0.08, 0.30], atol=0.005)
    np.testing.assert_allclose(m.sigmas_, [0.02, 0.10], rtol=0.05)
    # sample weights: the same data counted twice weighs as the data once
    twice = AnkleHeight(n_components=2).fit(np.concatenate([h, h]))
    np.testing.assert_allclose(twice.means_, m.means_, atol=1e-6)
    w = AnkleHeight(n_components=2).fit(h, sample_weight=np.r_[np.full(30000, 1.0), np.full(10000, 3.0)])
    np.testing.assert_allclose(w.weights_, [0.5, 0.5], atol=0.01)


def test_ankle_height_density_integrates_to_one():
    m = AnkleHeight(**DEFAULT_ANKLE_HEIGHT)
    x = np.linspace(-3.0, 5.0, 200001)
    assert np.trapezoid(np.exp(m.log_density(x)), x) == pytest.approx(1.0, abs=1e-6)


def test_trunk_tilt_fit_recovers_a_known_mixture_and_is_a_density_on_the_sphere():
    rng = np.random.default_rng(1)
    c = np.concatenate([_vmf_cos(rng, 150.0, 21000), _vmf_cos(rng, 4.0, 9000)])
    m = TrunkTilt(n_components=2).fit(c)
    np.testing.assert_allclose(m.weights_, [0.7, 0.3], atol=0.01)
    np.testing.assert_allclose(m.kappas_, [150.0, 4.0], rtol=0.05)
    # on S^2: integral of p(u) du = 2 pi * integral over cos tau in [-1, 1]
    for d in (m, TrunkTilt(**DEFAULT_TRUNK_TILT), TrunkTilt([1.0], [1e-9]), TrunkTilt([1.0], [2000.0])):
        x = np.linspace(-1.0, 1.0, 2000001)
        assert 2.0 * np.pi * np.trapezoid(np.exp(d.log_density(x)), x) == pytest.approx(1.0, abs=1e-4)


def test_densities_refuse_bad_parameters():
    with pytest.raises(ValueError, match="sum to 1"):
        AnkleHeight([0.5, 0.6], [0.0, 0.1], [0.1, 0.1])
    with pytest.raises(ValueError, match="together"):
        AnkleHeight(weights=[1.0])
    with pytest.raises(ValueError, match="kappas"):
        TrunkTilt([1.0], [-1.0])
    with pytest.raises(RuntimeError, match="not fitted"):
        TrunkTilt().log_density(1.0)
    with pytest.raises(ValueError, match="at least"):
        AnkleHeight().fit([0.1, 0.2])


class _Terms:
    """A likelihood whose per-keypoint terms are a fixed function of the joints."""

    rig = "the rig"

    def per_keypoint(self, joints, uv, visible, confidence=None, select=None):
        j = np.asarray(joints)
        t = np.stack([j[..., 0], 2 * j[..., 2]], axis=1)     # (N, C=2, J)
        return t if select is None else t[:, :, select]

    def log_likelihood(self, joints, uv, visible, confidence=None, temperature=1.0):
        return self.per_keypoint(joints, uv, visible).sum(axis=(1, 2)) / temperature


def test_floor_likelihood_terms_add_up_and_belong_to_their_joints():
    rng = np.random.default_rng(2)
    joints = rng.normal(0.0, 0.5, (7, 15, 3))
    lik = FloorLikelihood(_Terms(), Floor.parse("y=0"))
    assert lik.rig == "the rig"                                  # the rest is the wrapped likelihood's
    full = lik.per_keypoint(joints, None, None)
    base = _Terms().per_keypoint(joints, None, None)
    changed = np.flatnonzero(np.any(full != base, axis=(0, 1)))
    np.testing.assert_array_equal(changed, np.sort(np.r_[ANKLES, NECK]))
    np.testing.assert_allclose(full.sum(axis=(1, 2)), lik.log_likelihood(joints, None, None))
    np.testing.assert_allclose(lik.log_likelihood(joints, None, None, temperature=4.0),
                               lik.log_likelihood(joints, None, None) / 4.0)
    for select in ([3, 0, 7], [1, 2], [6], [8, 7, 6, 3]):
        np.testing.assert_allclose(lik.per_keypoint(joints, None, None, select=select), full[:, :, select])
    # the ankle term: a pose lifted so that its ankles float a metre up scores lower
    lifted = joints.copy()
    lifted[:, :, 1] -= lifted[:, ANKLES, 1].min(axis=1, keepdims=True) - 0.09
    up = lifted.copy()
    up[:, :, 1] += 1.0
    assert np.all(lik.log_likelihood(lifted, None, None) > lik.log_likelihood(up, None, None))
    # the tilt term: upright beats lying down, and only the trunk's direction counts
    stand = np.zeros((1, 15, 3))
    stand[0, NECK] = [0.0, 0.5, 0.0]
    lie = np.zeros((1, 15, 3))
    lie[0, NECK] = [0.5, 0.0, 0.0]
    only = FloorLikelihood(_Terms(), Floor.parse("y=0"), ankle_height=False)
    assert only.log_likelihood(stand, None, None)[0] - 0.0 > only.log_likelihood(lie, None, None)[0] - 0.5
    shifted = stand + [3.0, 2.0, 1.0]
    assert (only.floor_terms(shifted)[1] == pytest.approx(only.floor_terms(stand)[1]))


def test_floor_model_fit_weighs_groups_equally_and_reads_the_text():
    rng = np.random.default_rng(3)

    def recording(n, ankle):
        r = rng.normal(0.0, 0.01, (n, 15, 3))
        r[:, NECK] = [0.0, 0.5, 0.0]
        r[:, ANKLES, 1] = ankle + rng.normal(0.0, 0.005, (n, 2))
        return r

    recs = [recording(4000, 0.07), recording(1000, 0.30)]
    fitted = FloorModel.fit(recs, groups=["a", "b"], n_components=2)
    np.testing.assert_allclose(fitted.ankle_height.weights_, [0.5, 0.5], atol=0.01)
    np.testing.assert_allclose(fitted.ankle_height.means_, [0.07, 0.30], atol=0.002)
    assert fitted.trunk_tilt.kappas_[0] > 1000          # every trunk upright
    assert FloorModel.of("z=0").floor == Floor(2, 0.0, 1)
    assert FloorModel.of(None) is None and FloorModel.of(fitted) is fitted
    with pytest.raises(ValueError, match="floor"):
        FloorModel.of(3.0)
    with pytest.raises(ValueError, match="groups"):
        FloorModel.fit(recs, groups=["a"])


def test_the_floor_holds_hidden_ankles_to_the_ground_in_a_track(rig, small_walk_prior):
    """A procedural walk (3 s) seen by the four studio cameras, its knees and ankles
    hidden in every camera from frame 10 on; 60 particles, partitioned, 3 sweeps of moves,
    the root tracked.  With ``floor="y=0"`` the hidden ankles' height error stays near
    the contact component's width; without it the legs, held by the prior alone, float.

    Measured, mean |height error| over frames 10-89, seeds 0 / 1 / 2: 49.5 / 49.4 / 54.8
    mm with the floor, 158.1 / 57.7 / 91.1 without (means 51.2 and 102.3).
    """
    from observations.keypoints import KeypointLikelihood, Keypoints2D, simulate
    from tracker import body
    from tracker.data.dataset import prepare
    from tracker.data.simulation import SCENARIOS, centred, detector_noise
    from tracker.data.synthetic import generate, make_subject
    from tracker.pipeline import track_detections

    walk = centred(prepare(generate(make_subject(7), "walk", 3.0, 30.0, np.random.default_rng(77)), None))
    truth = walk.positions[:90]
    noise = detector_noise(SCENARIOS["multiview"])
    kp = simulate(truth, rig, noise, np.random.default_rng(0))
    legs = [body.JOINT_INDEX[j] for j in ("lknee", "lankle", "rknee", "rankle")]
    visible = kp.visible.copy()
    visible[:, 10:, legs] = False
    kp = Keypoints2D(kp.uv, visible, kp.confidence)
    lik = KeypointLikelihood.from_noise(rig, noise)
    floor = Floor.parse("y=0")

    def height_error_mm(f, seed):
        res = track_detections(kp, rig, small_walk_prior, likelihood=lik, sigma_px=noise.sigma_px, n_particles=60,
                               seed=seed, proposal="partitioned", moves=3, floor=f).result
        return 1e3 * np.abs(floor.heights(res.estimates[10:, ANKLES]) - floor.heights(truth[10:, ANKLES])).mean()

    with_floor = [height_error_mm("y=0", s) for s in (0, 1, 2)]
    without = [height_error_mm(None, s) for s in (0, 1, 2)]
    assert max(with_floor) < 70.0, with_floor
    assert np.mean(without) > np.mean(with_floor) + 20.0, (with_floor, without)


def test_a_floored_likelihood_copies_and_pickles_with_its_densities(rig):
    """Worker processes receive it pickled, the benchmarks deep-copy it: both keep the
    floor, the densities and the wrapped likelihood's settings, and score alike."""
    import copy
    import pickle

    from observations.keypoints import KeypointLikelihood

    lik = FloorModel.of("z=0.1").wrap(KeypointLikelihood(rig, 5.0, 0.03))
    joints = np.random.default_rng(4).normal([0.0, 1.0, 0.0], 0.3, (5, 15, 3))
    uv = rig.project(joints[0])
    visible = np.isfinite(uv).all(axis=-1)
    for other in (copy.deepcopy(lik), pickle.loads(pickle.dumps(lik))):
        assert other.floor == lik.floor and other.outlier_rate == 0.03
        np.testing.assert_array_equal(other.log_likelihood(joints, uv, visible), lik.log_likelihood(joints, uv, visible))
