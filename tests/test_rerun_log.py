"""Rerun recordings: write a short run, read the .rrd back, check what was logged."""
from types import SimpleNamespace

import numpy as np
import pytest
import rerun as rr
from rerun.chunk import RrdReader

from tracker import metrics
from tracker.body import N_JOINTS, PARENTS
from tracker.viz.rerun import (ESTIMATE_COLOUR, SKELETON_EDGES, TRUTH_COLOUR, RerunLogger,
                               viridis)

T, N, MAX_PARTICLES = 5, 40, 12


@pytest.fixture(autouse=True)
def strict_mode():
    before = rr.strict_mode()
    rr.set_strict_mode(True)
    yield
    rr.set_strict_mode(before)


def look_at(position, target, focal=500.0, size=(640, 480)):
    """A fake camera: just the attributes the logger reads (OpenCV world -> camera)."""
    position, target = np.asarray(position, float), np.asarray(target, float)
    forward = (target - position) / np.linalg.norm(target - position)
    right = np.cross(forward, [0.0, 1.0, 0.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    R = np.stack([right, down, forward])
    K = np.array([[focal, 0, size[0] / 2], [0, focal, size[1] / 2], [0, 0, 1.0]])
    return SimpleNamespace(K=K, R=R, t=-R @ position, size=size)


def project(cam, X):
    xc = X @ cam.R.T + cam.t
    return (xc[:, :2] / xc[:, 2:]) @ cam.K[:2, :2].T + cam.K[:2, 2]


def fake_run(seed=0):
    rng = np.random.default_rng(seed)
    cams = [look_at([4.0, 1.5, 0.5], [0, 1, 0]), look_at([-0.5, 1.8, 4.0], [0, 1, 0])]
    truth = 0.3 * rng.normal(size=(T, N_JOINTS, 3)) + [0.0, 1.0, 0.0]
    est = truth + 0.02 * rng.normal(size=truth.shape)
    particles = est[:, None] + 0.05 * rng.normal(size=(T, N, N_JOINTS, 3))
    weights = rng.dirichlet(np.full(N, 0.5), size=T)
    uv = np.stack([np.stack([project(c, truth[k]) for k in range(T)]) for c in cams])
    visible = rng.random((2, T, N_JOINTS)) > 0.3
    visible[1, 3] = False                                  # camera 1 sees nothing in frame 3
    proj = np.stack([np.stack([project(c, est[k]) for k in range(T)]) for c in cams])
    return SimpleNamespace(cams=cams, truth=truth, est=est, particles=particles,
                           weights=weights, uv=uv, visible=visible, proj=proj)


def write(path, run, **kwargs):
    with RerunLogger(path, cameras=run.cams, max_particles=MAX_PARTICLES, strict=True,
                     **kwargs) as log:
        for k in range(T):
            log.log_frame(k, truth=run.truth[k], estimate=run.est[k],
                          particles=run.particles[k], weights=run.weights[k],
                          keypoints=run.uv[:, k], visible=run.visible[:, k],
                          projected=run.proj[:, k])
            log.log_scalars(k, ess=float(k + 1), mpjpe_mm=10.0 * k,
                            log_evidence=-np.inf if k == 2 else -float(k))
    return path


def frames(entity_data):
    """Frame numbers of an entity's rows on the ``frame`` timeline (static rows left out)."""
    return sorted(k for k in entity_data if k is not None)


def read_back(path):
    """``{entity: {frame (None if static): {component: value}}}`` over every chunk."""
    out: dict = {}
    for chunk in RrdReader(path).stream().to_chunks():
        rb = chunk.to_record_batch()
        names = [n for n in rb.schema.names if ":" in n]
        frames = rb.column("frame").to_pylist() if "frame" in rb.schema.names else None
        for row in range(rb.num_rows):
            frame = None if frames is None else frames[row]
            slot = out.setdefault(chunk.entity_path, {}).setdefault(frame, {})
            for n in names:
                value = rb.column(n)[row].values
                slot[n] = np.asarray(value.to_pylist() if value is not None else [])
    return out


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    run = fake_run()
    path = write(tmp_path_factory.mktemp("rrd") / "run.rrd", run)
    return run, read_back(path), path


def test_truth_and_estimate_round_trip(recording):
    run, data, _ = recording
    for entity, expected in (("/world/truth", run.truth), ("/world/estimate", run.est)):
        assert frames(data[entity]) == list(range(T))        # every frame on "frame"
        for k in range(T):
            got = data[entity][k]["Points3D:positions"]
            assert got.shape == (N_JOINTS, 3)
            np.testing.assert_allclose(got, expected[k].astype(np.float32), rtol=0, atol=1e-6)
            bones = data[entity][k]["LineStrips3D:strips"]
            np.testing.assert_allclose(np.stack(list(bones)), expected[k][np.array(SKELETON_EDGES)],
                                       atol=1e-6)


def test_skeleton_edges_follow_the_parent_table():
    assert len(SKELETON_EDGES) == N_JOINTS - 1
    assert all(PARENTS[c] == p for p, c in SKELETON_EDGES)


def test_at_most_max_particles_are_logged_and_they_are_the_heaviest(recording):
    run, data, _ = recording
    assert frames(data["/world/particles"]) == list(range(T))
    for k in range(T):
        got = data["/world/particles"][k]["Points3D:positions"].reshape(-1, N_JOINTS, 3)
        assert len(got) == MAX_PARTICLES < N
        heaviest = np.argsort(-run.weights[k])[:MAX_PARTICLES]
        np.testing.assert_allclose(got, run.particles[k][heaviest], atol=1e-6)
        # colour by weight: the heaviest particle is viridis(1), all joints alike
        rgba = data["/world/particles"][k]["Points3D:colors"].astype(np.uint32)
        rgb = np.stack([(rgba >> 24) & 255, (rgba >> 16) & 255, (rgba >> 8) & 255], axis=-1)
        rgb = rgb.reshape(MAX_PARTICLES, N_JOINTS, 3)
        assert (rgb == rgb[:, :1]).all()
        level = run.weights[k][heaviest] / run.weights[k][heaviest[0]]
        np.testing.assert_array_equal(rgb[:, 0], viridis(level))


def test_fewer_particles_than_the_limit_are_all_logged(tmp_path):
    rng = np.random.default_rng(1)
    p = rng.normal(size=(5, N_JOINTS, 3))
    with RerunLogger(tmp_path / "few.rrd", max_particles=100, strict=True) as log:
        log.log_frame(0, particles=p, weights=np.full(5, 0.2))
        log.log_frame(1, particles=p)                        # no weights: first ones
    data = read_back(tmp_path / "few.rrd")
    for k in (0, 1):
        got = data["/world/particles"][k]["Points3D:positions"].reshape(-1, N_JOINTS, 3)
        np.testing.assert_allclose(got, p, atol=1e-6)


def test_cameras_pose_and_intrinsics(recording):
    run, data, _ = recording
    rdf = [d.value for d in rr.components.ViewCoordinates.RDF.coordinates]
    y_up = [d.value for d in rr.components.ViewCoordinates.RIGHT_HAND_Y_UP.coordinates]
    np.testing.assert_array_equal(data["/world"][None]["ViewCoordinates:xyz"], [y_up])
    for i, cam in enumerate(run.cams):
        static = data[f"/world/cameras/cam{i}"][None]
        centre = -cam.R.T @ cam.t
        np.testing.assert_allclose(static["Transform3D:translation"][0], centre, atol=1e-6)
        # Rerun stores 3x3 matrices column-major; the pose is world_from_camera = R^T
        np.testing.assert_allclose(static["Transform3D:mat3x3"][0].reshape(3, 3, order="F"),
                                   cam.R.T, atol=1e-6)
        np.testing.assert_allclose(static["Pinhole:image_from_camera"][0].reshape(3, 3, order="F"),
                                   cam.K, atol=1e-4)
        np.testing.assert_array_equal(static["Pinhole:resolution"][0], cam.size)
        np.testing.assert_array_equal(static["Pinhole:camera_xyz"][0], rdf)


def test_keypoints_only_visible_ones_and_projected_estimate(recording):
    run, data, _ = recording
    for i in range(2):
        kp = data[f"/world/cameras/cam{i}/keypoints"]
        pr = data[f"/world/cameras/cam{i}/estimate"]
        assert frames(kp) == frames(pr) == list(range(T))
        for k in range(T):
            want = run.uv[i, k][run.visible[i, k]]
            got = kp[k]["Points2D:positions"].reshape(-1, 2)
            np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-3)
            np.testing.assert_allclose(pr[k]["Points2D:positions"], run.proj[i, k], atol=1e-3)
    assert data["/world/cameras/cam1/keypoints"][3]["Points2D:positions"].size == 0


def test_metrics_time_series(recording):
    _, data, _ = recording
    ess = data["/metrics/ess"]
    assert sorted(ess) == list(range(T))
    np.testing.assert_allclose([ess[k]["Scalars:scalars"][0] for k in range(T)],
                               np.arange(1, T + 1))
    np.testing.assert_allclose([data["/metrics/mpjpe_mm"][k]["Scalars:scalars"][0]
                                for k in range(T)], 10.0 * np.arange(T))
    # the -inf log-evidence of frame 2 is skipped, not logged
    assert sorted(data["/metrics/log_evidence"]) == [0, 1, 3, 4]


def test_styles_are_static_and_frames_carry_only_data(recording):
    _, data, _ = recording
    for entity, colour in (("/world/truth", TRUTH_COLOUR), ("/world/estimate", ESTIMATE_COLOUR)):
        static = data[entity][None]
        r, g, b = colour
        packed = (r << 24) | (g << 16) | (b << 8) | 255
        np.testing.assert_array_equal(static["Points3D:colors"], [packed])
        assert "Points3D:positions" not in static
        assert "Points3D:colors" not in data[entity][0]


def test_strict_logger_restores_the_global_flag(tmp_path):
    rr.set_strict_mode(False)
    with RerunLogger(tmp_path / "s.rrd", strict=True) as log:
        log.log_frame(0, truth=np.zeros((N_JOINTS, 3)))
        log.log_scalars(0, ess=1.0)
    assert rr.strict_mode() is False


def test_file_holds_a_default_blueprint(recording):
    _, _, path = recording
    reader = RrdReader(path)
    assert len(reader.recordings()) == 1 and len(reader.blueprints()) == 1
    assert reader.recordings()[0].application_id == "kinetrack"


def test_filter_callback_logs_frames_keypoints_and_mpjpe(tmp_path):
    """The logger as ``ParticleFilter.run(..., log=logger)``'s per-frame callback."""
    run = fake_run(seed=3)
    cams = [SimpleNamespace(**vars(c), project=lambda X, c=c: project(c, X)) for c in run.cams]
    path = tmp_path / "cb.rrd"
    with RerunLogger(path, cameras=cams, max_particles=MAX_PARTICLES, strict=True, fps=30.0) as log:
        log.set_keypoints(run.uv, run.visible)
        for k in range(T):
            log(k, estimate=run.est[k], particles=run.particles[k], weights=run.weights[k],
                ess=5.0, log_evidence=-1.0, truth=run.truth[k])
    data = read_back(path)
    for k in range(T):
        want = metrics.mpjpe(run.est[k][None], run.truth[k][None])
        assert data["/metrics/mpjpe_mm"][k]["Scalars:scalars"][0] == pytest.approx(want)
        np.testing.assert_allclose(data["/world/cameras/cam0/estimate"][k]["Points2D:positions"],
                                   run.proj[0, k], atol=1e-3)
        assert len(data["/world/cameras/cam1/keypoints"][k]["Points2D:positions"]) == \
            run.visible[1, k].sum()
    assert frames(data["/world/truth"]) == list(range(T))


def test_bad_input_is_refused(tmp_path):
    run = fake_run()
    with pytest.raises(FileNotFoundError, match="does not exist"):
        RerunLogger(tmp_path / "missing" / "x.rrd")
    with pytest.raises(ValueError, match="is a directory"):
        RerunLogger(tmp_path)
    with pytest.raises(ValueError, match="max_particles"):
        RerunLogger(tmp_path / "x.rrd", max_particles=-1)
    with pytest.raises(ValueError, match=r"cameras\[0\] needs attributes"):
        RerunLogger(tmp_path / "x.rrd", cameras=[object()])
    with RerunLogger(tmp_path / "x.rrd", cameras=run.cams, strict=True) as log:
        with pytest.raises(ValueError, match=r"truth must have shape \(15, 3\)"):
            log.log_frame(0, truth=np.zeros((14, 3)))
        with pytest.raises(ValueError, match=r"keypoints must have shape \(2, 15, 2\)"):
            log.log_frame(0, keypoints=np.zeros((3, 15, 2)))
        with pytest.raises(ValueError, match="weights must be finite and non-negative"):
            log.log_frame(0, particles=run.particles[0], weights=-run.weights[0])
        with pytest.raises(ValueError, match="frame must be a non-negative integer"):
            log.log_scalars(-1, ess=1.0)
    with RerunLogger(tmp_path / "y.rrd") as log:
        with pytest.raises(ValueError, match="give the cameras"):
            log.log_frame(0, keypoints=run.uv[:, 0])
    with pytest.raises(ValueError, match="closed"):
        log.log_frame(1, truth=run.truth[0])


def test_an_interrupted_recording_leaves_the_earlier_file_whole(tmp_path):
    """The recording streams into a temporary file renamed onto the path when the logger
    closes normally; an exception inside the ``with`` drops it, leaving no temporary file."""
    path = tmp_path / "run.rrd"
    with RerunLogger(path, max_particles=10, strict=True) as log:
        log.log_frame(0, estimate=np.zeros((15, 3)))
    first = path.read_bytes()
    assert len(first) > 0
    with pytest.raises(KeyboardInterrupt):
        with RerunLogger(path, max_particles=10, strict=True) as log:
            log.log_frame(0, estimate=np.ones((15, 3)))
            assert path.read_bytes() == first              # the old file is still the one there
            raise KeyboardInterrupt
    assert path.read_bytes() == first
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.rrd"]
