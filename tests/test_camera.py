"""Cameras and rigs: projection against OpenCV, construction, validity masks, JSON files."""
from __future__ import annotations

import json
import pickle

import cv2
import numpy as np
import pytest

from observations.camera import NEAR_M, Camera, CameraRig


def _points_in_view(cam: Camera, n: int, rng: np.random.Generator, depth=(2.0, 9.0)) -> np.ndarray:
    """World points whose undistorted projections fill the image (and a margin)."""
    w, h = cam.size
    u = rng.uniform(-0.1 * w, 1.1 * w, n)
    v = rng.uniform(-0.1 * h, 1.1 * h, n)
    z = rng.uniform(*depth, n)
    xc = np.stack([(u - cam.K[0, 2]) / cam.K[0, 0] * z, (v - cam.K[1, 2]) / cam.K[1, 1] * z, z], axis=-1)
    return (xc - cam.t) @ cam.R  # camera -> world


def _random_camera(rng: np.random.Generator, name: str = "camera") -> Camera:
    position = rng.uniform([-6, 0.5, -6], [6, 3, 6])
    target = rng.uniform(-1, 1, 3) + [0, 1, 0]
    dist = [rng.uniform(-0.3, -0.05), rng.uniform(0.0, 0.2), rng.uniform(-3e-3, 3e-3), rng.uniform(-3e-3, 3e-3),
            rng.uniform(-0.02, 0.02)]
    return Camera.look_at(position, target, rng.uniform(800, 1600), (1280, 720), dist=dist,
                          principal_point=(rng.uniform(620, 660), rng.uniform(340, 380)), name=name)


def test_projection_agrees_with_opencv_with_distortion():
    rng = np.random.default_rng(1)
    cams = list(CameraRig.default(4)) + [_random_camera(rng) for _ in range(4)]
    for cam in cams:
        assert np.any(cam.dist != 0)
        points = _points_in_view(cam, 2000, rng)
        uv, valid = cam.project(points, return_mask=True)
        assert valid.all()
        rvec, tvec, K, dist = cam.opencv()
        ref, _ = cv2.projectPoints(points, rvec, tvec, K, dist)
        np.testing.assert_allclose(uv, ref.reshape(-1, 2), rtol=0, atol=1e-6)


def test_rig_projection_matches_each_camera_and_keeps_batch_shape():
    rng = np.random.default_rng(2)
    rig = CameraRig([_random_camera(rng, f"c{i}") for i in range(3)])
    joints = rng.normal([0, 1, 0], 0.5, (7, 15, 3))
    uv, valid = rig.project(joints, return_mask=True)
    assert uv.shape == (3, 7, 15, 2) and valid.shape == (3, 7, 15)
    for c, cam in enumerate(rig):
        np.testing.assert_array_equal(uv[c], cam.project(joints))
    # One point, no batch axes.
    np.testing.assert_array_equal(rig.project(joints[0, 0]), uv[:, 0, 0])
    np.testing.assert_array_equal(rig[0].project(joints[0, 0]), uv[0, 0, 0])


def test_single_precision_hot_path_agrees_with_double():
    rng = np.random.default_rng(3)
    rig = CameraRig.default(4)
    pts = rng.normal([0, 1, 0], 1.0, (500, 3)).T.astype(np.float32).copy()
    u32, v32, valid32 = rig._project_planes(*pts, reuse=True)
    u64, v64, valid64 = rig._project_planes(*pts.astype(float))
    assert u32.dtype == np.float32
    np.testing.assert_array_equal(valid32, valid64)
    inside = valid64 & rig.in_image(np.stack([u64, v64], axis=-1))
    assert inside.mean() > 0.5
    # Single precision: ~1e-7 relative, so well below 1e-3 px inside a 1000 px image.
    np.testing.assert_allclose(u32[inside], u64[inside], atol=1e-3)
    np.testing.assert_allclose(v32[inside], v64[inside], atol=1e-3)
    np.testing.assert_allclose(u32[valid64], u64[valid64], rtol=2e-6, atol=1e-3)


def test_look_at_geometry():
    cam = Camera.look_at((3.0, 1.5, 4.0), (0.0, 1.0, 0.0), 1150.0, (1000, 1000), dist=(-0.2, 0.2, 0.0, 0.0, 0.0))
    np.testing.assert_allclose(cam.position, (3.0, 1.5, 4.0), atol=1e-12)
    np.testing.assert_allclose(cam.R @ cam.R.T, np.eye(3), atol=1e-12)
    # The target sits on the optical axis: the image centre, whatever the radial distortion.
    np.testing.assert_allclose(cam.project([0.0, 1.0, 0.0]), (500.0, 500.0), atol=1e-9)
    # World up is image up (smaller v); the camera's right is image right.
    above = cam.project([0.0, 1.5, 0.0])
    assert above[1] < 500.0 and abs(above[0] - 500.0) < 1e-6
    right = cam.R[0]  # world direction of the camera's +x
    assert cam.project(np.array([0.0, 1.0, 0.0]) + 0.3 * right)[0] > 500.0
    with pytest.raises(ValueError, match="parallel"):
        Camera.look_at((0.0, 5.0, 0.0), (0.0, 0.0, 0.0), 1000.0)


def test_points_behind_the_camera_are_not_valid():
    cam = Camera.look_at((0.0, 1.5, 5.0), (0.0, 1.0, 0.0), 1150.0)
    behind = cam.position - 2.0 * cam.R[2]  # on the optical axis, behind the lens
    on_plane = cam.position + cam.R[0]  # in the camera plane (z = 0)
    ahead = cam.position + 2.0 * cam.R[2]
    uv, valid = cam.project(np.stack([behind, on_plane, ahead]), return_mask=True)
    np.testing.assert_array_equal(valid, [False, False, True])
    assert np.isnan(uv[:2]).all() and np.isfinite(uv[2]).all()
    assert not cam.in_image(uv[:2]).any()
    assert cam.project(cam.position + 0.5 * NEAR_M * cam.R[2], return_mask=True)[1] == np.False_


def test_points_past_the_distortion_fold_are_not_valid():
    # k1 < 0 alone: r (1 + k1 r^2) turns at r^2 = -1 / (3 k1).
    cam = Camera(np.diag([1000.0, 1000.0, 1.0]) + [[0, 0, 500], [0, 0, 500], [0, 0, 0]], np.eye(3), np.zeros(3),
                 dist=(-0.5, 0.0, 0.0, 0.0, 0.0))
    assert cam.r2_max == pytest.approx(1 / 1.5)
    r = np.array([0.5, 0.8, 0.9, 1.5])  # normalised radii, fold at 0.816
    uv, valid = cam.project(np.stack([r, np.zeros(4), np.ones(4)], axis=-1), return_mask=True)
    np.testing.assert_array_equal(valid, [True, True, False, False])
    # Without the mask, the point at r = 1.5 (56 degrees off axis) would fold back into
    # the image, at u = 1000 * 1.5 * (1 - 0.5 * 1.5^2) + 500 = 312.5.
    assert np.isnan(uv[3]).all()
    assert 0 <= 1000 * 1.5 * (1 - 0.5 * 1.5**2) + 500 < 1000


def test_camera_rejects_bad_parameters():
    K = [[1000.0, 0, 500], [0, 1000.0, 500], [0, 0, 1]]
    with pytest.raises(ValueError, match="not a rotation"):
        Camera(K, np.diag([1.0, 1.0, 1.01]), np.zeros(3))
    with pytest.raises(ValueError, match="not a rotation.*det = -1"):
        Camera(K, np.diag([1.0, 1.0, -1.0]), np.zeros(3))
    with pytest.raises(ValueError, match="K must have the form"):
        Camera(np.ones((3, 3)), np.eye(3), np.zeros(3))
    with pytest.raises(ValueError, match="focal lengths must be positive"):
        Camera([[-1000.0, 0, 500], [0, 1000.0, 500], [0, 0, 1]], np.eye(3), np.zeros(3))
    with pytest.raises(ValueError, match="dist: expected shape"):
        Camera(K, np.eye(3), np.zeros(3), dist=[0.1, 0.0])
    with pytest.raises(ValueError, match="t: contains NaN"):
        Camera(K, np.eye(3), [0.0, np.nan, 0.0])
    with pytest.raises(ValueError, match="size"):
        Camera(K, np.eye(3), np.zeros(3), size=(1000, -5))
    with pytest.raises(ValueError, match="unique"):
        CameraRig([Camera(K, np.eye(3), np.zeros(3)), Camera(K, np.eye(3), np.zeros(3))])


def test_default_rig_layout():
    rig = CameraRig.default(4)
    assert len(rig) == 4 and rig.names == ("cam0", "cam1", "cam2", "cam3")
    for cam in rig:
        x, y, z = cam.position
        assert np.hypot(x, z) == pytest.approx(4.5) and y == pytest.approx(1.5)
        assert cam.size == (1000, 1000) and cam.K[0, 0] == 1150.0
        np.testing.assert_allclose(cam.project([0.0, 1.0, 0.0]), (500.0, 500.0), atol=1e-9)
        assert 0 < np.abs(cam.dist).max() < 0.3
    positions = np.array([c.position for c in rig])
    assert len({tuple(np.round(p, 6)) for p in positions}) == 4
    # The radial map stays monotone over the whole image (corners at r^2 ~ 0.38).
    assert min(c.r2_max for c in rig) > 10 * (500 / 1150) ** 2 * 2


def _standing_bodies(radius: float) -> np.ndarray:
    rings = np.linspace(0.0, radius, 7)
    az = np.linspace(0, 2 * np.pi, 36, endpoint=False)
    centres = np.stack([np.outer(rings, np.sin(az)), 0 * np.outer(rings, az), np.outer(rings, np.cos(az))], -1)
    body = np.array([[dx, y, dz] for y in (0.0, 1.8) for dx in (-0.3, 0.3) for dz in (-0.3, 0.3)])
    return centres.reshape(-1, 1, 3) + body


def test_covering_rig_sees_every_standing_body_in_the_volume_twice():
    bodies = _standing_bodies(3.0)
    default = CameraRig.default(4)
    assert default.count_views(bodies).min() < 2  # why `covering` exists
    assert default.count_views(_standing_bodies(1.2)).min() == 4
    rig = CameraRig.covering(3.0, n=4, min_views=2)
    assert rig.count_views(bodies).min() >= 2
    radius = np.hypot(rig[0].position[0], rig[0].position[2])
    assert 4.5 < radius < 8.0
    # The smallest such distance on the 0.25 m search grid: one step closer fails.
    assert CameraRig.default(4, radius=radius - 0.25).count_views(bodies).min() < 2


def test_rig_json_round_trip_is_exact(tmp_path):
    rng = np.random.default_rng(4)
    rig = CameraRig(list(CameraRig.default(3)) + [_random_camera(rng, "odd")])
    path = rig.save(tmp_path / "rig.json")
    text = path.read_text()
    assert '"cameras"' in text and "\n  " in text  # human-readable
    back = CameraRig.load(path)
    assert back == rig
    for a, b in zip(rig, back):
        for name in ("K", "R", "t", "dist"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
        assert a.size == b.size and a.name == b.name
    pts = rng.normal([0, 1, 0], 1, (50, 3))
    np.testing.assert_array_equal(rig.project(pts), back.project(pts))


def test_malformed_rig_json_names_the_file_and_field(tmp_path):
    good = CameraRig.default(2).to_dict()

    def write(data, name="rig.json"):
        path = tmp_path / name
        path.write_text(json.dumps(data) if not isinstance(data, str) else data)
        return path

    bad = json.loads(json.dumps(good))
    del bad["cameras"][1]["R"]
    with pytest.raises(ValueError, match=r"rig\.json.*cameras\[1\].*R"):
        CameraRig.load(write(bad))
    bad = json.loads(json.dumps(good))
    bad["cameras"][0]["R"][0][0] = 2.0
    with pytest.raises(ValueError, match=r"cameras\[0\].*not a rotation"):
        CameraRig.load(write(bad))
    bad = json.loads(json.dumps(good))
    bad["cameras"][1]["dist"] = [0.1, 0.2]
    with pytest.raises(ValueError, match=r"cameras\[1\]\.dist: expected shape \(5,\)"):
        CameraRig.load(write(bad))
    bad = json.loads(json.dumps(good))
    bad["cameras"][0]["size"] = [1000.5, 1000]
    with pytest.raises(ValueError, match=r"cameras\[0\]\.size"):
        CameraRig.load(write(bad))
    with pytest.raises(ValueError, match=r"broken\.json: not valid JSON \(line 2"):
        CameraRig.load(write('{"cameras":\n [}', "broken.json"))
    with pytest.raises(ValueError, match=r"cameras: expected a non-empty list"):
        CameraRig.load(write({"cameras": []}))
    with pytest.raises(FileNotFoundError, match="missing.json"):
        CameraRig.load(tmp_path / "missing.json")


def test_rig_pickles_without_its_scratch_buffers():
    rig = CameraRig.default(3)
    pts = np.random.default_rng(5).normal([0, 1, 0], 1, (40, 3))
    rig._project_planes(*pts.T.astype(np.float32).copy(), reuse=True)
    assert rig._work
    back = pickle.loads(pickle.dumps(rig))
    assert back == rig and not back._work
    np.testing.assert_array_equal(back.project(pts), rig.project(pts))


def _data_dir():
    import os
    from pathlib import Path

    env = os.environ.get("KINETRACK_DATA")
    return Path(env) if env else Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "mocap"


@pytest.mark.filterwarnings("ignore:.*is truncated")  # a known short last frame in the corpus
def test_covering_rig_sees_every_shared_recording_in_two_views():
    data = _data_dir()
    if not (data / "index.csv").is_file():
        pytest.skip(f"shared mocap data not found at {data} (set KINETRACK_DATA)")
    load_sequence = pytest.importorskip("tracker.data.io").load_sequence
    rigs = {"default": CameraRig.default(4), "covering": CameraRig.covering(3.0)}
    seen = {k: 0 for k in rigs}
    total = 0
    for path in sorted(data.glob("*/*.amc")):
        positions = load_sequence(path).positions[::8]
        total += len(positions)
        for name, rig in rigs.items():
            seen[name] += int((rig.count_views(positions) >= 2).sum())
    assert total > 5000
    assert seen["covering"] == total  # every sampled frame, whole body, in >= 2 images
    assert 0.9 * total < seen["default"] < total  # the Human3.6M-like rig misses some
