"""Exact arithmetic: the particle filter's weights, ESS and log-evidence, the mixture's
M-step weights with a starved component, and the log map at the antipode.

The filter is run with a prior that keeps every pose, the true root and no resampling,
so that the weighting alone acts on the particles; its likelihood reads a fixed table
of log-likelihoods, one row per frame, and every number it reports has a closed form.
"""
import numpy as np
import pytest
from scipy.special import logsumexp, softmax

from observations.keypoints import Keypoints2D
from priors.gfmm import GeodesicMixture
from priors.manifold import BoneSpheres, normalize, sphere_exp, sphere_log, tangent_basis
from tracker.body import REST_DIRECTIONS, BodyModel, pose_manifold
from tracker.filter.particle import InitialState, ParticleFilter
from tracker.filter.initialise import DEFAULT_LENGTHS

N_PARTICLES = 12
N_FRAMES = 3


class IdentityPrior:
    """A motion prior that keeps every pose, ``x_{t+1} = x_t``.

    It offers what :class:`tracker.filter.particle.ParticleFilter` asks of a first-order prior
    (:class:`priors.base.MotionPrior`'s ``fit`` and ``sample``; no ``order``, no
    ``log_prob``, so no moves): the particles never move, and only the filter's
    weighting acts on them.
    """

    def fit(self, poses, next_poses):
        """Nothing to learn.

        Parameters
        ----------
        poses, next_poses : ndarray, shape (M, B, 3)
            Ignored.

        Returns
        -------
        IdentityPrior
            ``self``.
        """
        return self

    def sample(self, poses, rng):
        """The current poses, unchanged.

        Parameters
        ----------
        poses : ndarray, shape (N, B, 3)
            Bone directions of every particle.
        rng : numpy.random.Generator
            Not drawn from.

        Returns
        -------
        ndarray, shape (N, B, 3)
            A copy of ``poses``.
        """
        return np.array(poses, dtype=float, copy=True)


class TableLikelihood:
    """Log-likelihoods read from a fixed table: particle ``i`` at frame ``k`` scores
    ``table[k, i]``.

    The frame is read from the keypoints, every pixel of frame ``k`` holding ``k`` (see
    :func:`frame_keypoints`), so the likelihood keeps no count of its calls.  The joints
    it is asked to score are kept in :attr:`scored`.

    Parameters
    ----------
    table : ndarray, shape (T, N)
        Log-likelihood of every particle at every frame.
    """

    def __init__(self, table: np.ndarray) -> None:
        self.table = np.asarray(table, dtype=float)
        self.scored: list[tuple[int, np.ndarray]] = []

    def log_likelihood(self, joints, uv, visible, confidence=None, temperature=1.0):
        """Row ``k`` of the table for the keypoints of frame ``k``.

        Parameters
        ----------
        joints : ndarray, shape (N, 15, 3)
            The particles' joints (recorded, not used).
        uv : ndarray, shape (C, 15, 2)
            The frame's keypoints; every entry is the frame's index.
        visible : ndarray, shape (C, 15)
            Ignored.
        confidence : ndarray or None
            Ignored.
        temperature : float
            Must be 1 (no annealing).

        Returns
        -------
        ndarray, shape (N,)
            ``table[k]``.
        """
        frame = int(uv.flat[0])
        assert np.all(uv == frame) and temperature == 1.0
        self.scored.append((frame, np.array(joints, dtype=float)))
        return self.table[frame].copy()


def frame_keypoints(n_frames: int) -> Keypoints2D:
    """Keypoints of one camera whose every pixel at frame ``k`` is ``k``.

    Parameters
    ----------
    n_frames : int

    Returns
    -------
    Keypoints2D
        ``uv (1, n_frames, 15, 2)``, every keypoint visible.
    """
    uv = np.broadcast_to(np.arange(n_frames, dtype=float)[None, :, None, None], (1, n_frames, 15, 2))
    return Keypoints2D(uv.copy(), np.ones((1, n_frames, 15), dtype=bool))


def rotation_about(axis, angle: float) -> np.ndarray:
    """The rotation matrix of ``angle`` radians about ``axis`` (Rodrigues).

    Parameters
    ----------
    axis : array_like, shape (3,)
    angle : float

    Returns
    -------
    ndarray, shape (3, 3)
    """
    k = normalize(np.asarray(axis, dtype=float))
    cross = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(angle) * cross + (1.0 - np.cos(angle)) * cross @ cross


@pytest.fixture(scope="module")
def weighted_run():
    """A run of the filter over the table (spread of 2 nats) with the known root."""
    rng = np.random.default_rng(20240611)
    table = 2.0 * rng.standard_normal((N_FRAMES, N_PARTICLES))
    rotation = np.stack([rotation_about([0.2, 1.0, -0.1], 0.3 + 0.05 * k) for k in range(N_FRAMES)])
    translation = np.array([0.4, 0.95, 3.0]) + np.array([0.02, 0.0, -0.01]) * np.arange(N_FRAMES)[:, None]
    likelihood = TableLikelihood(table)
    body = BodyModel(DEFAULT_LENGTHS)
    pf = ParticleFilter(IdentityPrior(), likelihood, body, N_PARTICLES, ess_threshold=0.0)
    logged = []

    def log(frame, **kw):
        logged.append((frame, np.array(kw["weights"], dtype=float), kw["ess"], kw["log_evidence"]))

    init = InitialState(rotation[0], translation[0], REST_DIRECTIONS.copy())
    res = pf.run(frame_keypoints(N_FRAMES), init, np.random.default_rng(0), log=log,
                 root_truth=(rotation, translation), keep_history=True)
    return dict(table=table, likelihood=likelihood, body=body, res=res, logged=logged,
                rotation=rotation, translation=translation)


def expected_log_weights(table: np.ndarray) -> np.ndarray:
    """Normalised log-weights after every frame of a filter that only reweights.

    Parameters
    ----------
    table : ndarray, shape (T, N)

    Returns
    -------
    ndarray, shape (T, N)
        ``log softmax(sum_{j <= k} table[j])`` at row ``k``.
    """
    summed = np.cumsum(table, axis=0)
    return summed - logsumexp(summed, axis=1, keepdims=True)


def test_only_the_weighting_acts(weighted_run):
    res, lik, body = weighted_run["res"], weighted_run["likelihood"], weighted_run["body"]
    assert res.n_resamples == 0
    assert not res.degenerate.any()
    assert [k for k, _ in lik.scored] == list(range(N_FRAMES))      # one scoring per frame
    for k, joints in lik.scored:
        pose = body.joints(weighted_run["rotation"][k], weighted_run["translation"][k], REST_DIRECTIONS)
        np.testing.assert_allclose(joints, np.broadcast_to(pose, joints.shape), rtol=0, atol=1e-12)
        # every particle is the same pose, so the estimate is that pose whatever the weights
        np.testing.assert_allclose(res.estimates[k], pose, rtol=0, atol=1e-12)
    assert [k for k, *_ in weighted_run["logged"]] == list(range(N_FRAMES))


def test_weights_are_the_softmax_of_the_summed_table(weighted_run):
    table, res = weighted_run["table"], weighted_run["res"]
    for k, weights, _, _ in weighted_run["logged"]:
        expected = softmax(table[:k + 1].sum(axis=0))
        np.testing.assert_allclose(weights, expected, rtol=1e-12, atol=0)
        np.testing.assert_allclose(res.history.weights[k], expected, rtol=1e-12, atol=0)
    # the table's frames disagree: forgetting the earlier frames would change the weights
    assert np.max(np.abs(softmax(table[-1]) - softmax(table.sum(axis=0)))) > 0.05
    np.testing.assert_allclose(np.exp(expected_log_weights(table)), res.history.weights, rtol=1e-12, atol=0)


def test_ess_is_one_over_the_sum_of_squared_weights(weighted_run):
    res, logged = weighted_run["res"], weighted_run["logged"]
    w = np.exp(expected_log_weights(weighted_run["table"]))
    expected = 1.0 / np.sum(w * w, axis=1)
    np.testing.assert_allclose(res.ess, expected, rtol=1e-12, atol=0)
    np.testing.assert_allclose([ess for *_, ess, _ in logged], expected, rtol=1e-12, atol=0)
    assert np.all((1.0 <= res.ess) & (res.ess <= N_PARTICLES))
    # 1 / max w is a different number for these weights (a lower bound of 1 / sum w^2)
    assert np.all(expected - 1.0 / w.max(axis=1) > 0.1)


def test_log_evidence_increments_with_the_previous_weights(weighted_run):
    table, res, logged = weighted_run["table"], weighted_run["res"], weighted_run["logged"]
    previous = np.vstack([np.full(N_PARTICLES, -np.log(N_PARTICLES)), expected_log_weights(table)[:-1]])
    expected = logsumexp(previous + table, axis=1)
    # TrackResult.log_evidence holds per-frame increments, not their running sum
    np.testing.assert_allclose(res.log_evidence, expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose([ev for *_, ev in logged], expected, rtol=0, atol=1e-12)
    # the increments add up to the evidence of the whole sequence
    total = logsumexp(table.sum(axis=0)) - np.log(N_PARTICLES)
    assert abs(res.log_evidence.sum() - total) < 1e-12
    # the uniform average of the frame's likelihoods is a different number after frame 0
    assert np.all(np.abs(expected[1:] - (logsumexp(table[1:], axis=1) - np.log(N_PARTICLES))) > 0.05)


def test_weights_far_below_the_best_stay_below_it():
    """A particle more than 690.8 nats below the best (its weight underflows) keeps its true
    log-weight: a later frame that favours it gives it neither the weight nor the evidence."""
    table = np.array([[-2000.0, 0.0, 0.0, 0.0], [0.0, -1000.0, -1000.0, -1000.0], [0.0, 0.0, 0.0, 0.0]])
    rotation, translation = np.repeat(np.eye(3)[None], 3, axis=0), np.zeros((3, 3))
    pf = ParticleFilter(IdentityPrior(), TableLikelihood(table), BodyModel(DEFAULT_LENGTHS), 4,
                        ess_threshold=0.0)
    init = InitialState(rotation[0], translation[0], REST_DIRECTIONS.copy())
    res = pf.run(frame_keypoints(3), init, np.random.default_rng(0), root_truth=(rotation, translation),
                 keep_history=True)
    np.testing.assert_allclose(res.history.weights, np.exp(expected_log_weights(table)), rtol=1e-12, atol=1e-300)
    previous = np.vstack([np.full(4, -np.log(4)), expected_log_weights(table)[:-1]])
    np.testing.assert_allclose(res.log_evidence, logsumexp(previous + table, axis=1), rtol=0, atol=1e-9)


# --------------------------------------------------------------------------------------
# GeodesicMixture: a component kept at min_components with too few points

REF = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
FAR = np.array([1.0, -0.6, 0.8, 0.9, -1.1, 0.4])   # tangent coordinates of the far points at REF


def spheres3() -> BoneSpheres:
    """(S^2)^3 with full coordinates (dimension 6, points flattened to 9 numbers).

    Returns
    -------
    BoneSpheres
    """
    return BoneSpheres(REF, tangent_basis(REF), np.eye(6))


def cluster_and_outliers(rng: np.random.Generator) -> np.ndarray:
    """600 points in a tight cluster at ``REF`` and 6 near a point far from it.

    Parameters
    ----------
    rng : numpy.random.Generator

    Returns
    -------
    ndarray, shape (606, 9)
        The cluster first, then the 6 far points.
    """
    m = spheres3()
    near = m.exp(0.02 * rng.standard_normal((600, 6)), REF[None])
    far = m.exp(FAR + 0.02 * rng.standard_normal((6, 6)), REF[None])
    return np.concatenate([near, far]).reshape(606, 9)


@pytest.mark.parametrize("start", ["kmeans++", "given"])
def test_mixture_weights_stay_normalised_with_a_starved_component(start):
    x = cluster_and_outliers(np.random.default_rng(11))
    m = spheres3()
    init = np.stack([REF.reshape(9), m.exp(FAR, REF).reshape(9)]) if start == "given" else "kmeans++"
    g = GeodesicMixture(m, min_components=2, init=init, random_state=0).fit(x)
    assert g.n_components_ == 2
    # the far points are one component's, with fewer than N_p / 2 points: the MML update
    # would annihilate it, and min_components keeps it with its previous weight
    labels = g.predict(x)
    far = int(labels[600])
    assert np.all(labels[600:] == far) and np.all(labels[:600] != far)
    n_k = g.predict_proba(x).sum(axis=0)
    assert n_k[far] < 0.5 * g.n_parameters_per_component()
    assert abs(g.weights_.sum() - 1.0) <= 1e-12
    assert np.all(g.weights_ > 0)
    # the density is a mixture with those weights
    np.testing.assert_allclose(g.score_samples(x[:5]),
                               logsumexp(g.log_component_densities(x[:5]) + np.log(g.weights_), axis=1),
                               rtol=1e-12)


# --------------------------------------------------------------------------------------
# BoneSpheres.log at and near the antipode


def antipode_bases(rng: np.random.Generator) -> np.ndarray:
    """Base directions: the coordinate axes, directions whose least aligned axis is a tie,
    and random ones.

    Parameters
    ----------
    rng : numpy.random.Generator

    Returns
    -------
    ndarray, shape (B, 3)
        Unit vectors.
    """
    special = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0], [0, 0, -1.0], [1.0, 1.0, 1.0],
                        [0.0, 0.6, -0.8], [-1.0, 1.0, 0.0]])
    return normalize(np.concatenate([special, rng.standard_normal((7, 3))]))


def free_spheres(bases: np.ndarray, rng: np.random.Generator) -> BoneSpheres:
    """One free S^2 per base, each frame's reference near its base, so that the frames
    are defined at the bases (the log map is taken at the bases only).

    Parameters
    ----------
    bases : ndarray, shape (B, 3)
    rng : numpy.random.Generator

    Returns
    -------
    BoneSpheres
        Full coordinates (dimension 2B).
    """
    ref = normalize(bases + 0.3 * rng.standard_normal(bases.shape))
    m = BoneSpheres(ref, tangent_basis(ref), np.eye(2 * len(bases)))
    m.check_frames(bases[None], tol=0.5)
    return m


def near_antipodes(bases: np.ndarray, distance: float, rng: np.random.Generator) -> np.ndarray:
    """Points ``distance`` radians from the antipode of each base, in random directions.

    Parameters
    ----------
    bases : ndarray, shape (B, 3)
    distance : float
    rng : numpy.random.Generator

    Returns
    -------
    ndarray, shape (B, 3)
    """
    t = rng.standard_normal(bases.shape)
    t = normalize(t - np.sum(t * bases, axis=-1, keepdims=True) * bases)   # tangent at -x and at x
    return sphere_exp(-bases, distance * t)


def test_bone_spheres_log_at_the_antipode_is_sphere_log():
    rng = np.random.default_rng(3)
    x = antipode_bases(rng)
    m = free_spheres(x, rng)
    u = m.coords_to_tangent(m.log(-x, x), x)
    v = sphere_log(x, -x)
    np.testing.assert_allclose(np.linalg.norm(u, axis=-1), np.pi, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.sum(u * x, axis=-1), 0.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(u, v, rtol=0, atol=1e-12)
    np.testing.assert_allclose(sphere_exp(x, u), -x, rtol=0, atol=1e-12)


def test_bone_spheres_log_at_the_antipode_in_every_batched_form():
    rng = np.random.default_rng(4)
    x = antipode_bases(rng)
    m = free_spheres(x, rng)
    others = normalize(rng.standard_normal((3,) + x.shape))
    points = np.concatenate([(-x)[None], others, (-x)[None]])          # (5, B, 3), two antipodal rows
    bases = np.stack([x, others[0]])                                    # (2, B, 3)
    expected = m.tangent_to_coords(sphere_log(bases[:, None], points[None]), bases[:, None])
    # all pairs of points and bases (the product path), and the broadcast one
    np.testing.assert_allclose(m.log(points[None], bases[:, None]), expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(m.log(points, x), expected[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(m.log(-x, np.broadcast_to(x, (4,) + x.shape)),
                               np.broadcast_to(expected[0, 0], (4, m.dim)), rtol=0, atol=1e-12)


@pytest.mark.parametrize("distance", [1e-9, 1e-10, 1e-13])
def test_bone_spheres_log_near_the_antipode_is_sphere_log(distance):
    rng = np.random.default_rng(5)
    x = antipode_bases(rng)
    m = free_spheres(x, rng)
    y = near_antipodes(x, distance, rng)
    u = m.coords_to_tangent(m.log(y, x), x)
    v = sphere_log(x, y)
    # Above sphere_log's antipode threshold the direction is that of y + x, of size
    # ``distance`` and known to ~1e-16 (the rounding of y), and the length is
    # theta / sin(theta) times it, with sin(theta) near pi known to ~1e-16 too: both
    # maps are as good as ~1e-16 / distance there.  Below it, both take the fixed
    # direction of length pi.
    above = distance > 1e-12
    tol = 4e-15 / distance if above else 1e-12
    np.testing.assert_allclose(np.linalg.norm(u, axis=-1), np.pi - distance * above, rtol=0, atol=tol)
    np.testing.assert_allclose(np.linalg.norm(v, axis=-1), np.pi - distance * above, rtol=0, atol=tol)
    np.testing.assert_allclose(np.sum(u * x, axis=-1), 0.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.sum(v * x, axis=-1), 0.0, rtol=0, atol=tol)
    np.testing.assert_allclose(u, v, rtol=0, atol=tol)
    if above:
        np.testing.assert_allclose(u, (np.pi - distance) * normalize(y + x), rtol=0, atol=tol)
    else:
        np.testing.assert_allclose(u, sphere_log(x, -x), rtol=0, atol=1e-12)


@pytest.mark.xfail(strict=True, reason=(
    "sphere_log and BoneSpheres.log scale the offset y - (x . y) x, of size s, by "
    "theta / sin(theta); near the antipode sin(theta) carries the ~1.2e-16 error of pi "
    "in floating point, so the length is off by ~4e-16 / s radians (4e-6 at s = 1e-10), "
    "and exp_x(log_x(y)) misses y by as much; theta times the unit offset would be "
    "exact to rounding"))
def test_exp_of_log_returns_a_point_near_the_antipode():
    rng = np.random.default_rng(6)
    x = antipode_bases(rng)
    m = free_spheres(x, rng)
    y = near_antipodes(x, 1e-10, rng)
    back = sphere_exp(x, m.coords_to_tangent(m.log(y, x), x))
    np.testing.assert_allclose(back, y, rtol=0, atol=1e-12)


def test_pose_manifold_log_at_the_antipode_is_sphere_log_in_its_coordinates():
    m = pose_manifold()
    x = m.reference
    expected = m.tangent_to_coords(sphere_log(x, -x), x)
    np.testing.assert_allclose(m.log(-x, x), expected, rtol=0, atol=1e-12)
    # the free bones' coordinates keep the whole tangent vector, of length pi
    free = [b for b in range(m.n_bones) if np.count_nonzero(m.coordinate_bones == b) == 2]
    full = m.to_full(m.log(-x, x))
    np.testing.assert_allclose(np.linalg.norm(full[free], axis=-1), np.pi, rtol=0, atol=1e-12)
