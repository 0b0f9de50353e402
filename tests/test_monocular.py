"""One camera: the root by PnP, the searched first pose, and the PnP root proposal.

What is checked here:

- ``pnp_root`` recovers a known root exactly from noise-free projections, through the
  studio's lens distortion, a strong one and a skewed ``K``, with and without a guess;
  RANSAC with a robust loss sheds a wild detection; it refuses fewer than four points
  and a fit behind the camera;
- the candidate library lies on the body model's manifold, its mirror images too;
- ``initialise_monocular`` finds the true pose and root when it is a candidate, and
  from the default library places the root within measured bounds (lateral: centimetres;
  along the camera ray: decimetres, the monocular ambiguity);
- ``PnPRootProposal``: with a flat likelihood the draws weighted by its ``p / q`` have
  the root model's distribution, its anisotropic Gaussian is a normalised density of
  what it draws, and every particle's observed root fits that particle's own pose.
"""
import numpy as np
import pytest
from scipy import stats
from scipy.spatial.transform import Rotation

from observations.camera import Camera
from observations.keypoints import DetectorNoise, simulate
from tracker.body import compose, decompose
from tracker.filter.monocular import (PnPRootProposal, candidate_library, initialise_monocular, mirror_poses, pnp_fit,
                               pnp_fit_many, pnp_root)
from tracker.filter.root import ConstantVelocityRoot, RootState
from tracker.data.simulation import capture_rig


@pytest.fixture(scope="module")
def rig():
    """The monocular scenario's camera (8.5 m from the centre, 1150 px, barrel distortion)."""
    return capture_rig(1)


def _cameras():
    """The four studio cameras (distortion -0.2, 0.24, ...), a strongly distorted one and
    one with a skewed, non-square ``K`` (which OpenCV's model ignores)."""
    strong = Camera.look_at([5.0, 1.2, -4.0], [0.0, 1.0, 0.0], 900.0, (1280, 960),
                            dist=[-0.35, 0.15, 0.001, -0.002, -0.03], name="strong")
    base = Camera.look_at([-3.0, 2.0, 5.0], [0.0, 0.9, 0.0], 1000.0)
    skewed = Camera(np.array([[1100.0, 4.0, 480.0], [0.0, 1060.0, 530.0], [0.0, 0.0, 1.0]]), base.R, base.t,
                    dist=[-0.1, 0.05, 0.0, 0.001, 0.0], name="skewed")
    return list(capture_rig(4)) + [strong, skewed]


def _scene(rng, k):
    """A random library pose at a random root near the centre of the volume."""
    dirs = candidate_library()[rng.integers(len(candidate_library()))]
    rot = Rotation.random(random_state=k).as_matrix()
    trans = np.array([rng.uniform(-1.0, 1.0), rng.uniform(0.8, 1.2), rng.uniform(-1.0, 1.0)])
    return dirs, rot, trans


def _angle(a, b):
    return Rotation.from_matrix(a @ b.T).magnitude()


# -- 1. PnP ------------------------------------------------------------------------------------
@pytest.mark.parametrize("cam", _cameras(), ids=lambda c: c.name)
def test_pnp_root_recovers_a_known_root_from_noise_free_projections(cam):
    """Six random roots and poses per camera: the root to 1e-6 (measured: 1e-11 rad and
    5e-11 m at worst), with or without a guess, with any of the losses."""
    rng = np.random.default_rng(0)
    for k in range(6):
        dirs, rot, trans = _scene(rng, k)
        local = compose(np.eye(3), np.zeros(3), dirs, np.full(14, 0.3))
        uv = cam.project(local @ rot.T + trans)
        assert np.isfinite(uv).all()
        guess = (Rotation.from_rotvec([0.1, -0.15, 0.05]).as_matrix() @ rot, trans + [0.1, -0.05, 0.2])
        for kw in (dict(), dict(guess=guess), dict(loss="cauchy", ransac_px=5.0), dict(loss="huber")):
            got = pnp_root(cam, local, uv, **kw)
            assert got is not None, kw
            assert _angle(got[0], rot) < 1e-6, kw
            assert np.abs(got[1] - trans).max() < 1e-6, kw
            np.testing.assert_allclose(got[0] @ got[0].T, np.eye(3), atol=1e-12)
            assert np.linalg.det(got[0]) > 0


def test_pnp_robust_fit_sheds_a_wild_detection(rig):
    """One detection 360 px off, the body 8.8 m away.  RANSAC with the Cauchy loss
    (scale 10 px) finds the root to 1.2 mm (the outlier keeps a weight of 1e-3; measured),
    the others' residuals below 0.07 px; from the same start the Huber loss is pulled
    4.7 cm, least squares from SQPnP 1.6 m.  Weight 0 on the detection gives the exact
    root."""
    cam = rig[0]
    rng = np.random.default_rng(3)
    dirs, rot, trans = _scene(rng, 3)
    local = compose(np.eye(3), np.zeros(3), dirs, np.full(14, 0.3))
    uv = cam.project(local @ rot.T + trans)
    bad = uv.copy()
    bad[5] += [300.0, -200.0]
    robust = pnp_fit(cam, local, bad, loss="cauchy", ransac_px=20.0)
    assert np.abs(robust.translation - trans).max() < 3e-3
    assert robust.residual_px[5] > 300.0 and np.nanmax(np.delete(robust.residual_px, 5)) < 0.2
    huber = pnp_root(cam, local, bad, loss="huber", ransac_px=20.0)
    assert np.abs(huber[1] - trans).max() > 0.01
    plain = pnp_root(cam, local, bad)
    assert np.abs(plain[1] - trans).max() > 0.1
    w = np.ones(15)
    w[5] = 0.0
    masked = pnp_root(cam, local, bad, w)
    assert np.abs(masked[1] - trans).max() < 1e-6


def test_pnp_refuses_too_few_points_and_a_body_behind_the_camera(rig):
    cam = rig[0]
    rng = np.random.default_rng(1)
    dirs, rot, trans = _scene(rng, 1)
    local = compose(np.eye(3), np.zeros(3), dirs, np.full(14, 0.3))
    uv = cam.project(local @ rot.T + trans)
    vis = np.zeros(15, dtype=bool)
    vis[[0, 3, 8]] = True
    assert pnp_root(cam, local, uv, vis) is None                        # three points
    vis[11] = True
    assert pnp_root(cam, local, uv, vis) is not None                    # four
    nan = uv.copy()
    nan[[0, 3]] = np.nan                                                # non-finite pixels do not count
    assert pnp_root(cam, local, nan, vis) is None
    assert pnp_fit_many(cam, local[None], uv, vis, min_points=5) is None
    # a body behind the camera: its pinhole "pixels" (x/z with z < 0) are fitted exactly
    # only behind it, and from there the fit is refused
    behind = local @ rot.T + cam.position + 3.0 * (cam.position - trans) / np.linalg.norm(cam.position - trans)
    xc = cam.to_camera(behind)
    assert np.all(xc[:, 2] < 0)
    pix = (xc[:, :2] / xc[:, 2:]) @ cam.K[:2, :2].T + cam.K[:2, 2]
    undistorted = Camera(cam.K, cam.R, cam.t)
    assert pnp_root(undistorted, local, pix, guess=(rot, behind[0])) is None


# -- 2. the candidate library ------------------------------------------------------------------
def test_the_candidate_library_is_on_the_body_manifold():
    lib = candidate_library()
    assert lib.shape == (241, 14, 3) and not lib.flags.writeable
    for poses in (lib, mirror_poses(lib)):
        joints = compose(np.eye(3), np.zeros(3), poses, np.full(14, 0.3))
        rot, trans, dirs, _ = decompose(joints)
        np.testing.assert_allclose(dirs, poses, atol=1e-9)
        np.testing.assert_allclose(rot, np.broadcast_to(np.eye(3), rot.shape), atol=1e-9)
    np.testing.assert_array_equal(mirror_poses(mirror_poses(lib)), lib)


# -- 3. the searched first pose ----------------------------------------------------------------
def _errors(ini, prep, frame, cam):
    """Root error along the camera ray and across it, rotation error, root-aligned MPJPE."""
    s = ini.state
    err = s.translation - prep.translation[frame]
    ray = prep.translation[frame] - cam.position
    ray /= np.linalg.norm(ray)
    est = compose(s.rotation, s.translation, s.directions, ini.lengths)
    truth = prep.positions[frame]
    ra = np.linalg.norm((est - est[0]) - (truth - truth[0]), axis=-1).mean()
    return err @ ray, np.linalg.norm(err - (err @ ray) * ray), np.degrees(_angle(s.rotation, prep.rotation[frame])), ra


def test_initialise_monocular_finds_the_true_pose_when_it_is_a_candidate(walk, rig):
    kp = simulate(walk.positions[20:22], rig, DetectorNoise(1e-9, 0.0, 0.0, 0.0), np.random.default_rng(0))
    cands = np.concatenate([candidate_library(), walk.directions[20:21]])
    ini = initialise_monocular(kp, rig, walk.lengths, candidates=cands, frames=1)
    assert ini.candidate == len(cands) - 1 and ini.score_px[-1] < 1e-6
    assert np.abs(ini.state.translation - walk.translation[20]).max() < 1e-6
    assert _angle(ini.state.rotation, walk.rotation[20]) < 1e-6
    np.testing.assert_allclose(ini.state.directions, walk.directions[20], atol=1e-6)
    np.testing.assert_array_equal(ini.state.velocity, 0.0)
    assert np.isnan(ini.points).all() and ini.points.shape == (1, 15, 3)


@pytest.mark.parametrize("frame", [0, 20, 45, 70])
def test_initialise_monocular_from_the_library_places_the_root(walk, rig, frame):
    """Noise-free detections of four frames of a walk (subject 4; the library is subject
    0's), the true bone lengths, the default 8 frames.  Measured: along the ray -157 /
    -161 / -234 / +66 mm, across it 12 / 9 / 4 / 33 mm, rotation 9.8 / 3.3 / 3.2 / 6.0
    deg, root-aligned MPJPE 64 / 52 / 37 / 47 mm; first velocity 11-45 mm a frame off
    (the walk: 43)."""
    kp = simulate(walk.positions[frame:frame + 8], rig, DetectorNoise(1e-9, 0.0, 0.0, 0.0), np.random.default_rng(0))
    ini = initialise_monocular(kp, rig, walk.lengths)
    depth, lateral, angle, ra = _errors(ini, walk, frame, rig[0])
    assert abs(depth) < 0.32 and lateral < 0.05, (depth, lateral)
    assert angle < 14.0 and ra < 0.09, (angle, ra)
    assert ini.fitted.shape == (8, 15, 3) and np.isfinite(ini.fitted).all()
    ray = ini.state.translation - rig[0].position          # the first velocity is across the ray only
    assert abs(ini.state.velocity @ ray) < 1e-9 * np.linalg.norm(ray)
    assert ini.score_px.shape == (len(candidate_library()),) and ini.score_px[ini.candidate] < 6.0


def test_initialise_monocular_with_detector_noise(walk, rig):
    """5 px per axis, seeds 0-3, frames 0, 20, 45, 70 (16 cases).  Measured: along the
    ray -338 to -23 mm (median -144: the library's poses, and the noise, make the body
    look nearer), across it at most 35 mm, rotation at most 17.6 deg, root-aligned MPJPE
    36-101 mm (median 56)."""
    depth, lateral, angle, ra = [], [], [], []
    for frame in (0, 20, 45, 70):
        for seed in range(4):
            kp = simulate(walk.positions[frame:frame + 8], rig, DetectorNoise(5.0, 0.0, 0.0, 0.0),
                          np.random.default_rng(seed))
            e = _errors(initialise_monocular(kp, rig, walk.lengths), walk, frame, rig[0])
            for out, v in zip((depth, lateral, angle, ra), e):
                out.append(v)
    assert np.max(np.abs(depth)) < 0.45 and np.max(lateral) < 0.06, (depth, lateral)
    assert np.max(angle) < 25.0 and np.max(ra) < 0.14 and np.median(ra) < 0.075, (angle, ra)


def test_initialise_monocular_refuses_a_frame_without_the_body(walk, rig):
    kp = simulate(walk.positions[:2], rig, DetectorNoise(1e-9, 0.0, 0.0, 0.0), np.random.default_rng(0))
    kp.visible[:] = False
    with pytest.raises(ValueError, match="velocity"):
        initialise_monocular(kp, rig, walk.lengths, velocity="depth")
    with pytest.raises(ValueError, match="detections"):
        initialise_monocular(kp, rig, walk.lengths)


# -- 4. the PnP root proposal ------------------------------------------------------------------
@pytest.mark.parametrize("tail_weight", [0.0, 0.2])
def test_pnp_root_proposal_weights_give_the_root_models_distribution(walk, rig, tail_weight):
    """With a flat likelihood the weighted draws of the proposal are the root model's.

    The mirror of the multi-view test
    (``test_tracking_from_detections.py::test_root_proposal_weights_give_the_root_models_distribution``):
    20,000 particles from one state, the observed root (the true one, from noise-free
    detections of the particles' own pose) 3.6 model sigmas from the model's mean
    translation and 3 from its mean omega; ``q_z`` is anisotropic (1 cm across the camera
    ray, 3 cm along it).  Weighted by the returned ``p / q`` the draws have the model's
    mean and covariance; unweighted, half of them are pulled to the observation.
    """
    k, n = 10, 20000
    kp = simulate(walk.positions[k:k + 1], rig, DetectorNoise(1e-6, 0.0, 0.0, 0.0), np.random.default_rng(0))
    model = ConstantVelocityRoot(0.01, 0.05, tail_weight=tail_weight)
    prop = PnPRootProposal(rig, model, weight=0.5, sigma_lateral=0.01, sigma_depth=0.03, sigma_rotation=0.05)
    velocity, omega = np.array([0.03, 0.0, -0.02]), np.array([0.0, 0.15, 0.0])
    state = RootState.repeat(walk.rotation[k], walk.translation[k], n, omega=omega, velocity=velocity)
    dirs = np.repeat(walk.directions[k][None], n, axis=0)
    seen = prop.observed_roots(kp.uv[:, 0], kp.visible[:, 0], None, dirs[:2], walk.lengths)
    np.testing.assert_allclose(seen[1], walk.translation[k][None].repeat(2, 0), atol=1e-5)
    new, corr, observed = prop.propose(state, np.random.default_rng(1), kp.uv[:, 0], kp.visible[:, 0], None,
                                       dirs, walk.lengths)
    assert observed and corr.shape == (n,) and np.all(np.isfinite(corr))
    assert np.all(corr <= np.log(2.0) + 1e-9)             # p / q <= 1 / (1 - alpha)
    np.testing.assert_allclose(new.rotation, Rotation.from_rotvec(new.omega).as_matrix() @ state.rotation,
                               atol=1e-12)
    np.testing.assert_allclose(new.velocity, new.translation - state.translation, atol=1e-15)

    w = np.exp(corr - corr.max())
    w /= w.sum()
    ess = 1.0 / np.sum(w * w)
    assert ess > 0.3 * n
    wide = np.sqrt((1 - tail_weight) + tail_weight * model.tail_scale ** 2)
    mc = wide / np.sqrt(ess)
    for x, mean, sigma, observed_at in [
        (new.translation, walk.translation[k] + velocity, model.sigma_translation_[0], walk.translation[k]),
        (new.omega, omega, model.sigma_rotation_, np.zeros(3)),
    ]:
        m = w @ x
        d = x - m
        cov = np.einsum("n,ni,nj->ij", w, d, d) / (wide * sigma) ** 2
        assert np.all(np.abs(m - mean) / sigma < 5 * mc), (m - mean) / sigma
        tol = 0.04 if tail_weight == 0 else 0.12
        assert np.all(np.abs(np.diag(cov) - 1.0) < tol), np.diag(cov)
        assert np.all(np.abs(cov[~np.eye(3, dtype=bool)]) < tol), cov
        offset = observed_at - mean
        pull = (x.mean(axis=0) - mean) @ offset / (offset @ offset)
        assert 0.4 < pull < 0.6, pull


def test_the_anisotropic_translation_density_is_normalised(rig):
    """``translation_logpdf`` is the Gaussian of covariance ``sl^2 I + (sd^2 - sl^2) d
    d^T`` (scipy's density to 1e-10), and ``translation_noise`` draws from it."""
    model = ConstantVelocityRoot(0.01, 0.05)
    prop = PnPRootProposal(rig, model, sigma_lateral=0.03, sigma_depth=0.15)
    t_obs = np.array([0.4, 1.0, -0.3])
    d = prop.ray(t_obs[None])[0]
    np.testing.assert_allclose(d, (t_obs - rig[0].position) / np.linalg.norm(t_obs - rig[0].position))
    cov = 0.03 ** 2 * np.eye(3) + (0.15 ** 2 - 0.03 ** 2) * np.outer(d, d)
    x = np.random.default_rng(0).normal(0.0, 0.1, (50, 3))
    np.testing.assert_allclose(prop.translation_logpdf(x, np.repeat(t_obs[None], 50, 0)),
                               stats.multivariate_normal(np.zeros(3), cov).logpdf(x), rtol=0, atol=1e-10)
    draws = prop.translation_noise(np.random.default_rng(1), np.repeat(t_obs[None], 200000, 0))
    np.testing.assert_allclose(np.cov(draws.T), cov, atol=0.02 * 0.15 ** 2)
    assert abs(np.std(draws @ d) / 0.15 - 1.0) < 0.01
    # the normalising constant: the density integrates to one along the ray and across it
    s = np.linspace(-1.0, 1.0, 4001)
    e = np.linalg.svd(np.outer(d, d))[0][:, 1]                 # a direction across the ray
    along = np.exp(prop.translation_logpdf(s[:, None] * d, np.repeat(t_obs[None], s.size, 0)))
    np.testing.assert_allclose(np.trapezoid(along, s) * 2 * np.pi * 0.03 ** 2, 1.0, rtol=1e-6)
    across = np.exp(prop.translation_logpdf(0.2 * s[:, None] * e, np.repeat(t_obs[None], s.size, 0)))
    np.testing.assert_allclose(np.trapezoid(across, 0.2 * s) * np.sqrt(2 * np.pi) ** 2 * 0.03 * 0.15, 1.0,
                               rtol=1e-6)


def test_every_particle_is_fitted_with_its_own_pose(walk, rig):
    """Noise-free detections of frame 30; half of the particles hold the true pose, half
    that of frame 45.  Per particle, the true-pose ones observe the true root exactly,
    the others another root; with ``per_particle=False`` every particle gets the fit of
    the mean pose."""
    k = 30
    kp = simulate(walk.positions[k:k + 1], rig, DetectorNoise(1e-9, 0.0, 0.0, 0.0), np.random.default_rng(0))
    model = ConstantVelocityRoot(0.01, 0.05)
    dirs = np.concatenate([np.repeat(walk.directions[k][None], 3, 0), np.repeat(walk.directions[45][None], 3, 0)])
    rot, trans, ok = PnPRootProposal(rig, model).observed_roots(kp.uv[:, 0], kp.visible[:, 0], None, dirs,
                                                                walk.lengths)
    assert ok.all()
    assert np.abs(trans[:3] - walk.translation[k]).max() < 1e-6
    assert max(_angle(r, walk.rotation[k]) for r in rot[:3]) < 1e-6
    assert np.linalg.norm(trans[3] - walk.translation[k]) > 0.01
    np.testing.assert_allclose(trans[3:], trans[3:4].repeat(3, 0))
    rot1, trans1, ok1 = PnPRootProposal(rig, model, per_particle=False).observed_roots(
        kp.uv[:, 0], kp.visible[:, 0], None, dirs, walk.lengths)
    np.testing.assert_allclose(trans1, trans1[:1].repeat(6, 0))
    assert ok1.all()


def test_without_detections_the_model_alone_proposes(walk, rig):
    n = 50
    model = ConstantVelocityRoot(0.01, 0.05)
    state = RootState.repeat(walk.rotation[0], walk.translation[0], n)
    dirs = np.repeat(walk.directions[0][None], n, axis=0)
    blind = np.full((1, 15, 2), np.nan), np.zeros((1, 15), dtype=bool)
    for prop, (uv, vis) in [(PnPRootProposal(rig, model), blind),
                            (PnPRootProposal(rig, model, weight=0.0),
                             (rig.project(walk.positions[0]), np.ones((1, 15), dtype=bool)))]:
        new, corr, observed = prop.propose(state, np.random.default_rng(0), uv, vis, None, dirs, walk.lengths)
        ref = model.sample(state, np.random.default_rng(0))
        assert not observed and np.all(corr == 0.0)
        np.testing.assert_array_equal(new.translation, ref.translation)
    with pytest.raises(ValueError, match="sigma_depth"):
        PnPRootProposal(rig, model, sigma_depth=0.0)


# -- 5. one camera end to end ------------------------------------------------------------------
@pytest.fixture(scope="module")
def simulated_files(tmp_path_factory):
    """``kinetrack simulate`` of a procedural walk (subject 11, 2 s) in the monocular
    scenario: one camera's COCO file, its rig and the truth; and the walk's height."""
    from tracker.app.cli import main
    from tracker.data.io import save_npz
    from tracker.data.synthetic import generate, make_subject
    from tracker.filter.initialise import skeleton_height

    root = tmp_path_factory.mktemp("mono")
    seq = generate(make_subject(11), "walk", 2.0, 30.0, np.random.default_rng(0))
    save_npz(seq, root / "walk.npz")
    sim = root / "sim"
    assert main(["simulate", str(root / "walk.npz"), "--scenario", "monocular", "--seed", "2", "--frames", "24",
                 "--out", str(sim)]) == 0
    from tracker.data.dataset import prepare

    return sim, skeleton_height(prepare(seq, 30.0).lengths)


def _track_cli(sim, out, *extra):
    from tracker.app.cli import main

    return main(["track", "--keypoints", str(sim), "--rig", str(sim / "rig.json"), "--truth", str(sim / "truth.npz"),
                 "--prior", "local", "--train", "synth_00", "--particles", "30", "--proposal", "partitioned",
                 "--moves", "2", "--seed", "4", "--estimates", str(out), *extra])


def test_one_camera_track_runs_end_to_end_from_the_command_line(simulated_files, tmp_path, capsys):
    """One camera's detections and rig, no recording: the track runs, prints both MPJPEs
    against ``--truth``, writes the estimates, and the same seed writes the same track."""
    from tracker.estimates import TrackEstimates

    sim, height = simulated_files
    assert sorted(p.name for p in sim.iterdir()) == ["cam0.json", "rig.json", "rig.toml", "truth.npz"]
    assert _track_cli(sim, tmp_path / "a.npz", "--height", f"{height:.3f}") == 0
    cap = capsys.readouterr()
    assert f"the default adult skeleton at {height:.2f} m" in cap.err
    assert "root tracked from the detections" in cap.out
    line = next(s for s in cap.out.splitlines() if "MPJPE" in s)
    assert "root-aligned" in line
    est = TrackEstimates.load(tmp_path / "a.npz")
    assert est.joints.shape == (24, 15, 3) and np.isfinite(est.joints).all()
    assert _track_cli(sim, tmp_path / "b.npz", "--height", f"{height:.3f}") == 0
    np.testing.assert_array_equal(TrackEstimates.load(tmp_path / "b.npz").joints, est.joints)


def test_one_camera_without_a_height_uses_the_default_and_says_so(simulated_files, tmp_path, capsys):
    from tracker.app.cli import main

    sim, _ = simulated_files
    assert _track_cli(sim, tmp_path / "d.npz", "--frames", "6") == 0
    assert "(the default height; --height or --skeleton gives the person's)" in capsys.readouterr().err
    # --height is a one-camera setting: refused with four cameras, before any work
    assert main(["track", str(sim / "truth.npz"), "--prior", "local", "--height", "1.7", "--frames", "4"]) == 2
    assert "--height sets the skeleton of a one-camera track" in capsys.readouterr().err
    assert main(["track", str(sim / "truth.npz"), "--prior", "local", "--height", "3.5"]) == 2


def test_one_camera_takes_the_persons_skeleton_from_a_file(simulated_files, tmp_path, capsys):
    """``--skeleton`` (here the recording the detections were simulated from): the track
    uses exactly those lengths and says so; with ``--height`` too, or a file that is no
    skeleton, it is refused before any work, naming the option."""
    from tracker.app.cli import main
    from tracker.estimates import TrackEstimates
    from tracker.skeleton import load_lengths

    sim, height = simulated_files
    assert _track_cli(sim, tmp_path / "k.npz", "--frames", "6", "--skeleton", str(sim / "truth.npz")) == 0
    assert f"the skeleton of {sim / 'truth.npz'} (standing {height:.2f} m)" in capsys.readouterr().err
    assert np.array_equal(TrackEstimates.load(tmp_path / "k.npz").lengths, load_lengths(sim / "truth.npz"))
    assert _track_cli(sim, tmp_path / "x.npz", "--skeleton", str(sim / "truth.npz"), "--height", "1.7") == 2
    assert "--skeleton gives the bone lengths, --height scales the default ones: not both" in capsys.readouterr().err
    assert _track_cli(sim, tmp_path / "x.npz", "--skeleton", str(sim / "rig.json")) == 2
    assert "--skeleton" in capsys.readouterr().err and not (tmp_path / "x.npz").exists()
    assert main(["track", str(sim / "truth.npz"), "--prior", "local", "--skeleton", str(sim / "truth.npz"),
                 "--oracle-root", "--frames", "4"]) == 2
    assert "--oracle-root hands the true ones in" in capsys.readouterr().err
    # four simulated cameras would triangulate the skeleton: a given one is used instead
    assert main(["track", str(sim / "truth.npz"), "--prior", "local", "--train", "synth_00", "--particles", "30",
                 "--frames", "10", "--skeleton", str(sim / "truth.npz"), "--estimates", str(tmp_path / "m.npz")]) == 0
    assert np.array_equal(TrackEstimates.load(tmp_path / "m.npz").lengths, load_lengths(sim / "truth.npz"))


def _mono_track(walk, rig, seed, frames, root_proposal="auto"):
    from observations.keypoints import KeypointLikelihood
    from tracker.data.simulation import SCENARIOS, detector_noise
    from tracker.filter.initialise import skeleton_height
    from tracker.pipeline import track_detections

    noise = detector_noise(SCENARIOS["monocular"])
    kp = simulate(walk.positions[:frames], rig, noise, np.random.default_rng(seed))
    prior = _mono_prior()
    out = track_detections(kp, rig, prior, likelihood=KeypointLikelihood.from_noise(rig, noise),
                           sigma_px=noise.sigma_px, n_particles=60, seed=seed, proposal="partitioned", moves=2,
                           root_proposal=root_proposal, height=skeleton_height(walk.lengths))
    return out.result.estimates


_PRIOR = {}


def _mono_prior():
    """A per-bone diffusion (inflation 2) fitted on a procedural walk of another subject."""
    if "p" not in _PRIOR:
        from tracker import presets
        from tracker.data.dataset import prepare
        from tracker.data.synthetic import generate, make_subject

        train = [prepare(generate(make_subject(7), "walk", 6.0, 30.0, np.random.default_rng(1)), 30.0)]
        _PRIOR["p"] = presets.fit_prior("local", train, fps=30.0)
        presets.set_width(_PRIOR["p"], None, 2.0)
    return _PRIOR["p"]


def test_one_camera_track_holds_depth_over_a_short_track_and_is_reproducible(walk, rig):
    """The first 16 frames of the walk (already under way, 37 mm a frame along the camera
    ray), the monocular scenario's detector, the default skeleton at the walk's height,
    seeds 0 and 1: the hip centre stays within :data:`DEPTH_BOUND_M` of the truth along
    the camera ray and :data:`LATERAL_BOUND_M` across it at every frame, and a seed gives
    the same track twice.  A start at rest along the ray (``velocity="lateral"``, the
    earlier one-camera start) falls behind at the walking speed: 0.49 m at frame 8 and
    0.75 m at frame 15 (seed 0)."""
    cam = rig[0]
    for seed in (0, 1):
        est = _mono_track(walk, rig, seed, 16)
        truth = walk.positions[:16]
        err = est[:, 0] - truth[:, 0]
        ray = truth[:, 0] - cam.position
        ray /= np.linalg.norm(ray, axis=-1, keepdims=True)
        along = np.sum(err * ray, axis=-1)
        across = np.linalg.norm(err - along[:, None] * ray, axis=-1)
        assert np.max(np.abs(along)) < DEPTH_BOUND_M, along
        assert np.max(across) < LATERAL_BOUND_M, across
    np.testing.assert_array_equal(_mono_track(walk, rig, 1, 12), _mono_track(walk, rig, 1, 12))


#: Bounds of :func:`test_one_camera_track_holds_depth_over_a_short_track_and_is_reproducible`
#: (metres; measured at most 0.29 along the ray and 0.03 across it, seeds 0 and 1).
DEPTH_BOUND_M = 0.35
LATERAL_BOUND_M = 0.08
