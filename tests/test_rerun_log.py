"""Rerun recordings: write a short run, read the .rrd back (the data and the blueprint
stores), check what was logged and how the layout shows it."""
import math
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest
import rerun as rr
from rerun.chunk import RrdReader

from tracker import metrics
from tracker.body import N_JOINTS, PARENTS
from tracker.viz import rerun_layout as layout
from tracker.viz.rerun import (ESTIMATE_COLOUR, KEYPOINT_COLOUR, PARTICLE_COLOUR_FLOOR,
                               PARTICLE_MIN_RADIUS_M, PARTICLE_RADIUS_M, SKELETON_EDGES,
                               TRUTH_COLOUR, RerunLogger, project_points, viridis)

T, N, MAX_PARTICLES = 5, 40, 12


@pytest.fixture(autouse=True)
def strict_mode():
    before = rr.strict_mode()
    rr.set_strict_mode(True)
    yield
    rr.set_strict_mode(before)


def look_at(position, target, focal=500.0, size=(640, 480), **extra):
    """A fake camera: just the attributes the logger reads (OpenCV world -> camera)."""
    position, target = np.asarray(position, float), np.asarray(target, float)
    forward = (target - position) / np.linalg.norm(target - position)
    right = np.cross(forward, [0.0, 1.0, 0.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    R = np.stack([right, down, forward])
    K = np.array([[focal, 0, size[0] / 2], [0, focal, size[1] / 2], [0, 0, 1.0]])
    return SimpleNamespace(K=K, R=R, t=-R @ position, size=size, **extra)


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


def write(path, run, truth=True, **kwargs):
    with RerunLogger(path, cameras=run.cams, max_particles=MAX_PARTICLES, strict=True,
                     **kwargs) as log:
        for k in range(T):
            log.log_frame(k, truth=run.truth[k] if truth else None, estimate=run.est[k],
                          particles=run.particles[k], weights=run.weights[k],
                          keypoints=run.uv[:, k], visible=run.visible[:, k],
                          projected=run.proj[:, k])
            log.log_scalars(k, ess=float(k + 1), mpjpe_mm=10.0 * k if truth else None,
                            log_evidence=-np.inf if k == 2 else -float(k))
    return path


def write_callback(path, run, truth=True, flags=False, cams=None):
    """A run logged as ``ParticleFilter.run(..., log=logger)`` logs it (with ``flags``,
    frame 2 re-seeded and frame 3 degenerate)."""
    with RerunLogger(path, cameras=run.cams if cams is None else cams,
                     max_particles=MAX_PARTICLES, strict=True, fps=30.0) as log:
        log.set_keypoints(run.uv, run.visible)
        for k in range(T):
            extra = dict(reseeded=k == 2, degenerate=k == 3) if flags else {}
            log(k, estimate=run.est[k], particles=run.particles[k], weights=run.weights[k],
                ess=5.0 + k, log_evidence=-100.0 - k,
                truth=run.truth[k] if truth else None, **extra)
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


def read_blueprint(path):
    """The views of the file's one blueprint store: ``[{kind, name, origin, props}]`` with
    ``props`` the view's property archetypes, ``{"EyeControls3D": {component: value}}``."""
    reader = RrdReader(path)
    (store,) = reader.blueprints()
    entities: dict = {}
    for chunk in reader.stream(store=store).to_chunks():
        rb = chunk.to_record_batch()
        for n in rb.schema.names:
            if ":" in n:
                batch = rb.column(n).to_pylist()[-1]                 # the latest row
                value = batch[0] if isinstance(batch, list) and len(batch) == 1 else batch
                entities.setdefault(chunk.entity_path, {})[n] = value
    views = []
    for path, comps in entities.items():
        if "ViewBlueprint:class_identifier" in comps:
            props = {p[len(path) + 1:]: c for p, c in entities.items() if p.startswith(path + "/")}
            views.append(dict(kind=comps["ViewBlueprint:class_identifier"],
                              name=comps["ViewBlueprint:display_name"],
                              origin=comps["ViewBlueprint:space_origin"], props=props))
    return views


def of_kind(views, kind):
    return {v["origin"]: v for v in views if v["kind"] == kind}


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


def test_particles_are_sized_and_coloured_by_normalised_weight(recording):
    run, data, _ = recording
    for k in range(T):
        heaviest = np.argsort(-run.weights[k])[:MAX_PARTICLES]
        level = run.weights[k][heaviest] / run.weights[k][heaviest[0]]
        entry = data["/world/particles"][k]
        rgba = entry["Points3D:colors"].astype(np.uint32)
        rgb = np.stack([(rgba >> 24) & 255, (rgba >> 16) & 255, (rgba >> 8) & 255], axis=-1)
        rgb = rgb.reshape(MAX_PARTICLES, N_JOINTS, 3)
        radii = entry["Points3D:radii"].reshape(MAX_PARTICLES, N_JOINTS)
        assert (rgb == rgb[:, :1]).all() and (radii == radii[:, :1]).all()  # joints alike
        # the heaviest: viridis' yellow end at the full radius; the lightest: still visible
        np.testing.assert_array_equal(rgb[0, 0], viridis(1.0))
        np.testing.assert_allclose(radii[0, 0], PARTICLE_RADIUS_M, rtol=1e-6)
        np.testing.assert_array_equal(
            rgb[:, 0], viridis(PARTICLE_COLOUR_FLOOR + (1 - PARTICLE_COLOUR_FLOOR) * level))
        np.testing.assert_allclose(
            radii[:, 0], np.maximum(PARTICLE_RADIUS_M * np.sqrt(level), PARTICLE_MIN_RADIUS_M),
            rtol=1e-6)
        assert np.all(np.diff(radii[:, 0]) <= 0)             # heavier, never smaller
        assert radii.min() >= PARTICLE_MIN_RADIUS_M * (1 - 1e-6)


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
    assert frames(ess) == list(range(T))
    np.testing.assert_allclose([ess[k]["Scalars:scalars"][0] for k in range(T)],
                               np.arange(1, T + 1))
    np.testing.assert_allclose([data["/metrics/mpjpe_mm"][k]["Scalars:scalars"][0]
                                for k in range(T)], 10.0 * np.arange(T))
    # the -inf log-evidence of frame 2 is skipped, not logged
    assert frames(data["/metrics/log_evidence"]) == [0, 1, 3, 4]
    # each series is its own entity, named with its unit for the plot's legend
    for name, unit in (("ess", "particles"), ("log_evidence", "nats"), ("mpjpe_mm", "mm")):
        (label,) = data[f"/metrics/{name}"][None]["SeriesLines:names"]
        assert f"({unit})" in label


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


# -- the blueprint -----------------------------------------------------------------------

@pytest.fixture(scope="module")
def callback_recording(tmp_path_factory):
    run = fake_run(seed=5)
    run.cams = [look_at([4.0, 1.5, 0.5], [0, 1, 0], name="left"),
                look_at([-0.5, 1.8, 4.0], [0, 1, 0], name="right")]
    run.uv = np.stack([np.stack([project(c, run.truth[k]) for k in range(T)]) for c in run.cams])
    path = write_callback(tmp_path_factory.mktemp("rrd") / "cb.rrd", run, flags=True)
    return run, read_back(path), read_blueprint(path)


def test_blueprint_holds_a_3d_view_a_view_per_camera_and_a_view_per_series(callback_recording):
    run, _, views = callback_recording
    assert list(of_kind(views, "3D")) == ["world"]
    cams = of_kind(views, "2D")
    assert sorted(cams) == ["world/cameras/cam0", "world/cameras/cam1"]
    assert cams["world/cameras/cam0"]["name"] == "left (px)"      # the camera's own name
    assert cams["world/cameras/cam1"]["name"] == "right (px)"
    plots = of_kind(views, "TimeSeries")
    # one quantity per view, each under its own entity, titled with its unit
    assert sorted(plots) == ["flags", "metrics/ess", "metrics/log_evidence", "metrics/mpjpe_mm"]
    assert plots["metrics/ess"]["name"] == f"ESS (particles, of {N})"
    assert plots["metrics/log_evidence"]["name"] == "log-evidence per frame (nats)"
    assert plots["metrics/mpjpe_mm"]["name"] == "MPJPE (mm)"
    assert plots["flags"]["name"] == "re-seeded / degenerate"
    assert all(v["props"]["ViewContents"]["ViewContents:query"] == "$origin/**"
               for v in plots.values())


def test_time_series_axes_are_their_own(callback_recording):
    _, _, views = callback_recording
    plots = of_kind(views, "TimeSeries")
    axis = {o: v["props"]["ScalarAxis"]["ScalarAxis:range"] for o, v in plots.items()}
    assert axis["metrics/ess"] == [0.0, float(N)]                 # the particle count
    lo, hi = axis["metrics/log_evidence"]                           # logged -100 .. -104
    assert lo < -100.0 - (T - 1) and -100.0 < hi < 0
    lo, hi = axis["metrics/mpjpe_mm"]                               # an error: from zero
    assert lo == 0.0 and hi > 0


def test_flags_are_marked_on_their_frames(callback_recording):
    _, data, _ = callback_recording
    assert frames(data["/flags/reseeded"]) == [2]
    assert frames(data["/flags/degenerate"]) == [3]
    assert data["/flags/reseeded"][2]["Scalars:scalars"][0] == 1.0
    assert "SeriesPoints:markers" in data["/flags/reseeded"][None]


def test_3d_view_is_framed_on_the_person(callback_recording):
    run, _, views = callback_recording
    (scene,) = of_kind(views, "3D").values()
    eye = scene["props"]["EyeControls3D"]
    target = np.asarray(eye["EyeControls3D:look_target"])
    position = np.asarray(eye["EyeControls3D:position"])
    np.testing.assert_allclose(eye["EyeControls3D:eye_up"], [0.0, 1.0, 0.0])
    lo, hi = run.est.min(axis=(0, 1)), run.est.max(axis=(0, 1))
    assert np.all(target > lo) and np.all(target < hi)            # inside the skeleton's space
    # the person (at least a standing one) fills most of the view's height
    radius = 0.5 * np.linalg.norm(np.maximum(hi - lo, layout.MIN_EXTENT_M))
    span = 2 * math.degrees(math.atan(radius / np.linalg.norm(position - target)))
    assert 0.5 * layout.VIEWER_FOV_Y_DEG < span < layout.VIEWER_FOV_Y_DEG
    assert position[1] > target[1]                                  # from a little above
    assert scene["props"]["LineGrid3D"]["LineGrid3D:spacing"] == layout.GRID_SPACING_M


def test_camera_views_frame_the_person_and_hold_the_legend(callback_recording):
    run, data, views = callback_recording
    for i, cam in enumerate(run.cams):
        view = of_kind(views, "2D")[f"world/cameras/cam{i}"]
        bounds = view["props"]["VisualBounds2D"]["VisualBounds2D:range"]
        (x0, x1), (y0, y1) = bounds["x_range"], bounds["y_range"]
        uv = np.concatenate([project(cam, run.truth[k]) for k in range(T)])
        inside = (uv[:, 0] > x0) & (uv[:, 0] < x1) & (uv[:, 1] > y0) & (uv[:, 1] < y1)
        assert inside.mean() > 0.9
        legend = data[f"/world/cameras/cam{i}/legend"][None]
        assert list(legend["Points2D:labels"]) == ["estimate", "truth", "detections"]
        xy = legend["Points2D:positions"]
        assert np.all((xy[:, 0] > x0) & (xy[:, 0] < x1) & (xy[:, 1] > y0) & (xy[:, 1] < y1))
        packed = [(r << 24) | (g << 16) | (b << 8) | 255
                  for r, g, b in (ESTIMATE_COLOUR, TRUTH_COLOUR, KEYPOINT_COLOUR)]
        np.testing.assert_array_equal(legend["Points2D:colors"], packed)


def test_without_anything_drawn_a_camera_view_shows_the_whole_image(tmp_path):
    run = fake_run()
    with RerunLogger(tmp_path / "empty.rrd", cameras=run.cams, strict=True) as log:
        log.log_scalars(0, ess=1.0)
    views = read_blueprint(tmp_path / "empty.rrd")
    bounds = of_kind(views, "2D")["world/cameras/cam0"]["props"]["VisualBounds2D"]
    assert bounds["VisualBounds2D:range"] == {"x_range": [0.0, 640.0], "y_range": [0.0, 480.0]}
    assert "EyeControls3D" not in of_kind(views, "3D")["world"]["props"]   # nothing to frame


# -- the truth in the camera views --------------------------------------------------------

def test_truth_is_projected_into_every_camera_view(callback_recording):
    run, data, _ = callback_recording
    for i, cam in enumerate(run.cams):
        entity = data[f"/world/cameras/cam{i}/truth"]
        assert frames(entity) == list(range(T))
        for k in range(T):
            np.testing.assert_allclose(entity[k]["Points2D:positions"], project(cam, run.truth[k]),
                                       atol=1e-3)
            assert len(entity[k]["LineStrips2D:strips"]) == len(SKELETON_EDGES)
        r, g, b = TRUTH_COLOUR
        np.testing.assert_array_equal(entity[None]["Points2D:colors"],
                                      [(r << 24) | (g << 16) | (b << 8) | 255])
        # drawn below the estimate, below the detections
        order = {w: data[f"/world/cameras/cam{i}/{w}"][None]["Points2D:draw_order"][0]
                 for w in ("truth", "estimate", "keypoints")}
        assert order["truth"] < order["estimate"] < order["keypoints"]


def test_without_a_truth_nothing_of_it_is_logged(tmp_path):
    run = fake_run(seed=2)
    data = read_back(write_callback(tmp_path / "nt.rrd", run, truth=False))
    views = read_blueprint(tmp_path / "nt.rrd")
    assert not [e for e in data if "truth" in e]                   # no entity at all
    assert "/metrics/mpjpe_mm" not in data
    for i in range(len(run.cams)):
        assert list(data[f"/world/cameras/cam{i}/legend"][None]["Points2D:labels"]) == \
            ["estimate", "detections"]
        assert frames(data[f"/world/cameras/cam{i}/estimate"]) == list(range(T))
    plots = of_kind(views, "TimeSeries")
    assert sorted(plots) == ["metrics/ess", "metrics/log_evidence"]   # no MPJPE, no flags


def test_camera_project_method_is_used_and_points_behind_are_dropped(tmp_path):
    """A camera's own ``project`` (lens distortion, say) draws its skeletons; a joint
    behind the camera is left out of its view."""
    run = fake_run(seed=4)
    shifted = [SimpleNamespace(**vars(c), project=lambda X, c=c: project(c, X) + [5.0, -3.0])
               for c in run.cams]
    data = read_back(write_callback(tmp_path / "pj.rrd", run, cams=shifted))
    for i, cam in enumerate(run.cams):
        np.testing.assert_allclose(data[f"/world/cameras/cam{i}/truth"][1]["Points2D:positions"],
                                   project(cam, run.truth[1]) + [5.0, -3.0], atol=1e-3)
    cam = run.cams[0]
    behind = np.stack([-cam.R.T @ cam.t - cam.R[2], -cam.R.T @ cam.t + cam.R[2]])
    uv = project_points(cam, cam.K, cam.R, cam.t, behind)
    assert np.isnan(uv[0]).all() and np.isfinite(uv[1]).all()
    np.testing.assert_allclose(uv[1], cam.K[:2, 2])               # on the optical axis


def test_series_titles_and_units():
    assert layout.series_spec("ess").label == "ESS (particles)"
    assert layout.series_spec("log_evidence").label == "log-evidence per frame (nats)"
    assert layout.series_spec("foot_skate_mm").label == "foot skate (mm)"
    assert layout.series_spec("seconds").label == "seconds"


def test_framing_without_cameras_and_with_cameras_facing_each_other():
    lo, hi = np.array([0.0, 0.0, 0.0]), np.array([0.4, 1.7, 0.3])
    alone = layout.frame_scene(lo, hi)
    np.testing.assert_allclose(alone.target, 0.5 * (lo + hi))
    away = alone.position - alone.target
    assert away[2] > 0 and abs(away[0]) < 1e-9 and away[1] > 0      # from +Z, a little above
    facing = layout.frame_scene(lo, hi, [np.array([5.0, 1.0, 0.15]), np.array([-5.0, 1.0, 0.15])])
    away = facing.position - facing.target
    assert away[0] > 0 and abs(away[2]) < 1e-9                      # from the first camera's side


def test_camera_region_is_padded_widened_and_roomy_for_the_legend():
    x, y = layout.frame_image(np.array([400.0, 300.0]), np.array([500.0, 700.0]), (1000, 1000))
    assert x[0] < 400 and x[1] > 500 and y[0] < 300 and y[1] > 700
    assert (x[1] - x[0]) >= layout.MIN_IMAGE_ASPECT * (y[1] - y[0]) - 1e-9
    assert (300 - y[0]) > (y[1] - 700)                               # the legend's row on top
    assert layout.frame_image(None, None, (640, 480)) == ([0.0, 640.0], [0.0, 480.0])


def test_rerun_verifies_the_file(tmp_path):
    """The viewer's own loader reads the recording (``rerun rrd verify``)."""
    path = write_callback(tmp_path / "v.rrd", fake_run(seed=6), flags=True)
    done = subprocess.run([sys.executable, "-m", "rerun", "rrd", "verify", str(path)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "verified without error" in done.stdout + done.stderr


def test_detections_are_coloured_by_their_confidence(tmp_path):
    from tracker.viz.rerun import LOW_CONFIDENCE_COLOUR, _pack_rgba, confidence_colours

    assert confidence_colours(np.array([0.0]))[0] == _pack_rgba(np.array(LOW_CONFIDENCE_COLOUR, np.uint8))
    assert confidence_colours(np.array([1.0]))[0] == _pack_rgba(np.array(KEYPOINT_COLOUR, np.uint8))
    assert confidence_colours(np.array([np.nan]))[0] == confidence_colours(np.array([0.0]))[0]
    run = fake_run(seed=3)
    conf = np.random.default_rng(1).random(run.visible.shape)
    path = tmp_path / "conf.rrd"
    with RerunLogger(path, cameras=run.cams, max_particles=0) as logger:
        logger.set_keypoints(run.uv, run.visible, conf)
        for k in range(T):
            logger(k, estimate=run.est[k])
    data = read_back(path)
    for i in range(2):
        for k in range(T):
            got = data[f"/world/cameras/cam{i}/keypoints"][k]["Points2D:colors"]
            np.testing.assert_array_equal(got, confidence_colours(conf[i, k][run.visible[i, k]]))


def test_a_track_records_the_moves_acceptance_and_its_flags(tmp_path):
    """The pipeline logs, once a track is done, each frame's acceptance of the moves and its
    flags: one more plot in the layout, titled with its unit."""
    from types import SimpleNamespace as NS

    from tracker.pipeline import log_outcome

    run = fake_run(seed=4)
    path = tmp_path / "outcome.rrd"
    acc = np.full((T, 3), 0.5)
    acc[0] = np.nan                       # frame 0 is not moved
    acc[2, 1] = np.nan                    # a bone not moved in frame 2
    res = NS(estimates=run.est, acceptance=acc, degenerate=np.arange(T) == 3, reseeded=np.arange(T) == 1)
    with RerunLogger(path, cameras=run.cams, max_particles=0) as logger:
        for k in range(T):
            logger(k, estimate=run.est[k], ess=1.0)
        log_outcome(logger, res)
    data = read_back(path)
    assert frames(data["/metrics/acceptance"]) == list(range(1, T))
    np.testing.assert_allclose([data["/metrics/acceptance"][k]["Scalars:scalars"][0] for k in range(1, T)], 0.5)
    assert frames(data["/flags/degenerate"]) == [3] and frames(data["/flags/reseeded"]) == [1]
    plots = of_kind(read_blueprint(path), "TimeSeries")
    assert plots["metrics/acceptance"]["name"] == "acceptance of the moves (fraction)"
    log_outcome(None, res)                # no recording: nothing to do


def test_the_heaviest_particles_are_drawn_as_faint_skeletons(recording):
    from tracker.viz.rerun import PARTICLE_SKELETONS

    run, data, _ = recording
    for k in range(T):
        strips = data["/world/particles/skeletons"][k]["LineStrips3D:strips"]
        heavy = np.argsort(-run.weights[k], kind="stable")[:PARTICLE_SKELETONS]
        want = run.particles[k][heavy][:, np.asarray(SKELETON_EDGES)].reshape(-1, 3)
        np.testing.assert_allclose(np.concatenate([np.asarray(s, float).reshape(-1, 3) for s in strips]), want,
                                   rtol=1e-6, atol=1e-6)
