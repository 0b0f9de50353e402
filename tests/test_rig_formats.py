"""Camera rig files: JSON / Anipose-Pose2Sim TOML / OpenCV YAML and XML, read and written."""
from __future__ import annotations

import re

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from observations import rig_formats
from observations.camera import Camera, CameraRig
from observations.rig_formats import KEY_ALIASES, SUFFIXES, read_rig, toml_text, write_toml_rig

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

FORMATS = ("json", "toml", "yaml", "yml", "xml")


@pytest.fixture(scope="module")
def rig() -> CameraRig:
    """The covering rig (distorted, rotated about every axis) and one skewed odd camera."""
    odd = Camera(
        K=[[1402.5, 0.75, 655.25], [0.0, 1398.125, 351.5], [0.0, 0.0, 1.0]],
        R=Rotation.from_rotvec([0.3, -2.1, 0.7]).as_matrix(),
        t=[0.123456789, -1.5, 7.25],
        dist=[-0.21, 0.087, 1.3e-3, -7.1e-4, -0.011],
        size=(1280, 720),
        name='odd "one" \\ é',
    )
    return CameraRig(list(CameraRig.covering(3.0, n=4, min_views=2)) + [odd])


def _points(n: int = 40) -> np.ndarray:
    return np.random.default_rng(7).normal([0.0, 1.0, 0.0], [1.0, 0.6, 1.0], (n, 3))


def _assert_close(a: CameraRig, b: CameraRig, tol: float = 1e-12) -> None:
    assert a.names == b.names
    for x, y in zip(a, b):
        assert x.size == y.size
        for field in ("K", "R", "t", "dist"):
            np.testing.assert_allclose(getattr(y, field), getattr(x, field), rtol=0, atol=tol, err_msg=field)


def _write(tmp_path, name: str, text: str):
    path = tmp_path / name
    path.write_text(text)
    return path


# -- round trips ---------------------------------------------------------------------------
@pytest.mark.parametrize("fmt", FORMATS)
def test_round_trip_through_every_format(rig, fmt, tmp_path):
    path = rig.save(tmp_path / f"rig.{fmt}")
    assert path == tmp_path / f"rig.{fmt}"
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temporary file left behind
    back = CameraRig.load(path)
    _assert_close(rig, back)
    if fmt in ("json", "yaml", "yml", "xml"):  # 17 significant digits: bit-exact
        assert back == rig
    uv, back_uv = rig.project(_points()), back.project(_points())
    assert np.isfinite(uv).any()
    np.testing.assert_allclose(back_uv, uv, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(np.isnan(back_uv), np.isnan(uv))


def test_upper_case_suffix_and_overwrite(rig, tmp_path):
    path = tmp_path / "RIG.YML"
    path.write_text("stale")
    rig.save(path)
    _assert_close(rig, CameraRig.load(path))


def test_toml_is_in_anipose_form(rig, tmp_path):
    path = write_toml_rig(rig, tmp_path / "rig.toml")
    data = tomllib.loads(path.read_text())
    assert list(data) == [f"cam_{i}" for i in range(len(rig))]
    for table, cam in zip(data.values(), rig):
        assert set(table) == {"name", "size", "matrix", "distortions", "rotation", "translation", "fisheye"}
        assert table["name"] == cam.name and table["size"] == list(cam.size) and table["fisheye"] is False
        np.testing.assert_allclose(Rotation.from_rotvec(table["rotation"]).as_matrix(), cam.R, atol=1e-12)
        assert table["translation"] == cam.t.tolist()  # metres, repr precision


def test_toml_table_names_sort_in_rig_order_for_ten_cameras_or_more(tmp_path):
    rig = CameraRig.default(11)
    data = tomllib.loads(toml_text(rig))
    assert list(data) == sorted(data) and list(data)[:2] == ["cam_00", "cam_01"]
    back = read_rig(_write(tmp_path, "eleven.toml", toml_text(rig)))
    assert back.names == rig.names


# -- hand-written files of other tools -------------------------------------------------------------
ANIPOSE_TOML = """\
# Anipose calibration.toml, board measured in millimetres
[cam_0]
name = "A"
size = [ 1280, 1024,]
matrix = [ [ 1402.5, 0.0, 640.25,], [ 0.0, 1399.75, 511.5,], [ 0.0, 0.0, 1.0,],]
distortions = [ -0.21, 0.09, 0.0012, -0.0007,]
rotation = [ 0.1, -0.2, 0.05,]
translation = [ 150.0, -420.5, 3200.0,]

[cam_1]
name = "B"
size = [ 1280, 1024,]
matrix = [ [ 1390.0, 0.0, 638.0,], [ 0.0, 1391.0, 515.0,], [ 0.0, 0.0, 1.0,],]
distortions = [ -0.18, 0.05, 0.0, 0.0,]
rotation = [ 0.02, 1.5, -0.01,]
translation = [ -2500.0, -380.0, 2100.0,]

[metadata]
adjusted = true
error = 0.42
"""


def test_anipose_toml_in_millimetres_reads_to_the_expected_cameras(tmp_path):
    rig = CameraRig.load(_write(tmp_path, "calibration.toml", ANIPOSE_TOML), translation_scale=0.001)
    assert rig.names == ("A", "B")
    a, b = rig
    assert a.size == b.size == (1280, 1024)
    np.testing.assert_array_equal(a.K, [[1402.5, 0.0, 640.25], [0.0, 1399.75, 511.5], [0.0, 0.0, 1.0]])
    np.testing.assert_array_equal(a.dist, [-0.21, 0.09, 0.0012, -0.0007, 0.0])  # padded with k3 = 0
    np.testing.assert_array_equal(b.dist, [-0.18, 0.05, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(a.R, Rotation.from_rotvec([0.1, -0.2, 0.05]).as_matrix(), rtol=0, atol=1e-12)
    np.testing.assert_allclose(b.R, Rotation.from_rotvec([0.02, 1.5, -0.01]).as_matrix(), rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.t, [0.15, -0.4205, 3.2], rtol=0, atol=1e-15)
    np.testing.assert_allclose(b.t, [-2.5, -0.38, 2.1], rtol=0, atol=1e-15)
    # The projection is the one OpenCV computes from the file's own numbers (metres).
    pts = np.array([[0.1, 0.2, 0.5], [-0.3, 0.1, 0.2]])
    rvec, tvec = np.array([0.1, -0.2, 0.05]), np.array([0.15, -0.4205, 3.2])
    expected, _ = cv2.projectPoints(pts, rvec, tvec, a.K, np.array([-0.21, 0.09, 0.0012, -0.0007]))
    np.testing.assert_allclose(a.project(pts), expected.reshape(-1, 2), rtol=0, atol=1e-8)
    # Without the scale the same file is read in file units.
    np.testing.assert_allclose(CameraRig.load(tmp_path / "calibration.toml")[0].t, [150.0, -420.5, 3200.0])


def test_pose2sim_toml_with_float_sizes_and_named_tables(tmp_path):
    text = """\
[int_cam01_img]
name = "cam01"
size = [ 1088.0, 1920.0]
matrix = [ [ 1203.2, 0.0, 542.0], [ 0.0, 1204.0, 950.0], [ 0.0, 0.0, 1.0]]
distortions = [ -0.047, 0.047, -0.0005, 0.0009]
rotation = [ 1.67, 0.69, -0.61]
translation = [ 0.5, 1.1, 3.9]
fisheye = false

[int_cam02_img]
size = [ 1088.0, 1920.0]
matrix = [ [ 1210.0, 0.0, 540.0], [ 0.0, 1211.0, 955.0], [ 0.0, 0.0, 1.0]]
distortions = [ -0.05, 0.04, 0.0, 0.0, 0.001]
rotation = [ 1.2, -0.7, 0.3]
translation = [ -0.4, 1.0, 4.2]
fisheye = false

[metadata]
adjusted = false
error = 0.0
"""
    rig = CameraRig.load(_write(tmp_path, "Calib_scene.toml", text))
    assert rig.names == ("cam01", "int_cam02_img")  # a missing name falls back to the table's
    assert rig[0].size == (1088, 1920)
    np.testing.assert_array_equal(rig[1].dist, [-0.05, 0.04, 0.0, 0.0, 0.001])
    np.testing.assert_array_equal(rig[0].t, [0.5, 1.1, 3.9])


OPENCV_YAML = """\
%YAML:1.0
---
calibration_date: "2024-05-01"
cam_left:
   K: !!opencv-matrix
      rows: 3
      cols: 3
      dt: d
      data: [ 900., 0., 320., 0., 905., 240., 0., 0., 1. ]
   dist: !!opencv-matrix
      rows: 1
      cols: 4
      dt: d
      data: [ -0.1, 0.02, 0., 0. ]
   rvec: [ 0.0, 0.3, 0.0 ]
   tvec: [ -500.0, 0.0, 4000.0 ]
   image_size: [ 640, 480 ]
cam_right:
   camera_name: right
   cameraMatrix:
      rows: 3
      cols: 3
      data: [ 910., 0., 322., 0., 911., 238., 0., 0., 1. ]
   distCoeffs: [ -0.1, 0.02, 0.001, 0.0005, 0.003, 0., 0., 0. ]
   R: [ [ 0., 0., -1. ], [ 0., 1., 0. ], [ 1., 0., 0. ] ]
   T: !!opencv-matrix
      rows: 3
      cols: 1
      dt: d
      data: [ 100., -50., 3500. ]
   image_width: 640
   image_height: 480
"""


def test_opencv_yaml_with_alias_keys_reads(tmp_path):
    rig = CameraRig.load(_write(tmp_path, "stereo.yml", OPENCV_YAML), translation_scale=0.001)
    assert rig.names == ("cam_left", "right")
    left, right = rig
    assert left.size == right.size == (640, 480)
    np.testing.assert_array_equal(left.K, [[900.0, 0.0, 320.0], [0.0, 905.0, 240.0], [0.0, 0.0, 1.0]])
    np.testing.assert_array_equal(left.dist, [-0.1, 0.02, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(left.R, Rotation.from_rotvec([0.0, 0.3, 0.0]).as_matrix(), rtol=0, atol=1e-12)
    np.testing.assert_allclose(left.t, [-0.5, 0.0, 4.0], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(right.K[:2], [[910.0, 0.0, 322.0], [0.0, 911.0, 238.0]])
    np.testing.assert_array_equal(right.dist, [-0.1, 0.02, 0.001, 0.0005, 0.003])  # zero k4..k6 dropped
    np.testing.assert_array_equal(right.R, [[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    np.testing.assert_allclose(right.t, [0.1, -0.05, 3.5], rtol=0, atol=1e-15)


def test_opencv_xml_with_one_camera_at_the_top_level(tmp_path):
    text = """<?xml version="1.0"?>
<opencv_storage>
<image_width>800</image_width>
<image_height>600</image_height>
<camera_matrix type_id="opencv-matrix">
  <rows>3</rows><cols>3</cols><dt>d</dt>
  <data>1000. 0. 400. 0. 1000. 300. 0. 0. 1.</data></camera_matrix>
<distortion_coefficients type_id="opencv-matrix">
  <rows>5</rows><cols>1</cols><dt>d</dt>
  <data>-0.2 0.1 0. 0. 0.01</data></distortion_coefficients>
<rotation_matrix type_id="opencv-matrix">
  <rows>3</rows><cols>3</cols><dt>d</dt>
  <data>1. 0. 0. 0. 1. 0. 0. 0. 1.</data></rotation_matrix>
<translation_vector>0. -1. 5.</translation_vector>
</opencv_storage>
"""
    rig = CameraRig.load(_write(tmp_path, "front.xml", text))
    assert rig.names == ("front",) and rig[0].size == (800, 600)
    np.testing.assert_array_equal(rig[0].dist, [-0.2, 0.1, 0.0, 0.0, 0.01])
    np.testing.assert_array_equal(rig[0].t, [0.0, -1.0, 5.0])


def _docstring_alias_rows() -> dict[str, str]:
    """The module docstring's alias table: field -> the text of its row (continuations joined)."""
    lines = rig_formats.__doc__.split("Key aliases")[1].splitlines()
    rules = [i for i, line in enumerate(lines) if line.startswith("====")]
    rows: dict[str, str] = {}
    field = None
    for line in lines[rules[1] + 1 : rules[2]]:
        if line[:1].strip():
            field = line.split()[0]
        rows[field] = rows.get(field, "") + " " + line
    return rows


def test_every_alias_is_in_the_docstring_table():
    rows = _docstring_alias_rows()
    assert set(rows) == set(KEY_ALIASES)
    for field, (toml_key, keys) in KEY_ALIASES.items():
        words = set(re.findall(r"[\w-]+", rows[field]))
        assert set(keys) <= words, field
        assert toml_key is None or toml_key in words, field


# -- errors -------------------------------------------------------------------------------------
def _toml_without(text: str, table: str, key: str, value: str | None = None) -> str:
    """``text`` with ``key`` of ``[table]`` removed (or its value replaced)."""
    head, rest = text.split(f"[{table}]\n", 1)
    lines = rest.split("\n")
    i = next(i for i, line in enumerate(lines) if line.startswith(f"{key} ="))
    if value is None:
        del lines[i]
    else:
        lines[i] = f"{key} = {value}"
    return f"{head}[{table}]\n" + "\n".join(lines)


@pytest.mark.parametrize(
    "table, key, value, message",
    [
        ("cam_1", "matrix", None, r"rig\.toml: \[cam_1\]\.matrix: missing"),
        ("cam_0", "rotation", None, r"rig\.toml: \[cam_0\]\.rotation: missing"),
        ("cam_1", "translation", None, r"rig\.toml: \[cam_1\]\.translation: missing"),
        ("cam_0", "size", None, r"rig\.toml: \[cam_0\]\.size: missing"),
        ("cam_1", "matrix", "[[1.0, 0.0, 2.0], [0.0, 1.0, 3.0]]",
         r"rig\.toml: \[cam_1\]\.matrix: expected a 3 x 3 matrix, got shape \(2, 3\)"),
        ("cam_0", "distortions", "[0.1, 0.2, 0.3]",
         r"rig\.toml: \[cam_0\]\.distortions: expected 4 or 5 coefficients .* got shape \(3,\)"),
        ("cam_0", "rotation", "[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]",
         r"rig\.toml: \[cam_0\]\.rotation: expected 3 values \(a Rodrigues vector\), got shape \(3, 3\)"),
        ("cam_1", "translation", "[1.0, 2.0]", r"rig\.toml: \[cam_1\]\.translation: expected 3 values"),
        ("cam_1", "translation", '"far"', r"rig\.toml: \[cam_1\]\.translation: expected numbers"),
        ("cam_0", "size", "[1280.5, 1024]", r"rig\.toml: \[cam_0\]\.size: expected two positive integers"),
        ("cam_0", "name", '"B"', r"rig\.toml: cameras: names must be unique"),
        ("cam_1", "matrix", "[[1.0, 0.0, 2.0], [0.0, 1.0, 3.0], [0.0, 0.0, 2.0]]",
         r"rig\.toml: \[cam_1\]: camera 'B': K must have the form"),
    ],
)
def test_bad_toml_names_file_camera_and_field(tmp_path, table, key, value, message):
    path = _write(tmp_path, "rig.toml", _toml_without(ANIPOSE_TOML, table, key, value))
    with pytest.raises(ValueError, match=message):
        CameraRig.load(path)


def test_bad_toml_files(tmp_path):
    with pytest.raises(ValueError, match=r"rig\.toml: \[cam_1\]\.fisheye: fisheye cameras are not supported"):
        fisheye = ANIPOSE_TOML.replace("[cam_1]\n", "[cam_1]\nfisheye = true\n")
        CameraRig.load(_write(tmp_path, "rig.toml", fisheye))
    with pytest.raises(ValueError, match=r"broken\.toml: not valid TOML \(.*line 2"):
        CameraRig.load(_write(tmp_path, "broken.toml", '[cam_0]\nname = "A\nsize = [1, 2]\n'))
    with pytest.raises(ValueError, match=r"latin\.toml: not valid TOML \(not UTF-8"):
        path = tmp_path / "latin.toml"
        path.write_bytes(b'[cam_0]\nname = "caf\xe9"\n')
        CameraRig.load(path)
    with pytest.raises(ValueError, match=r"meta\.toml: no camera tables found"):
        CameraRig.load(_write(tmp_path, "meta.toml", "[metadata]\nerror = 0.1\n"))
    with pytest.raises(FileNotFoundError, match=r"absent\.toml"):
        CameraRig.load(tmp_path / "absent.toml")


def _yaml_cameras(*cameras: str) -> str:
    return "%YAML:1.0\n---\ncameras:\n" + "".join(cameras)


_IDENTITY = "[ [ 1., 0., 0. ], [ 0., 1., 0. ], [ 0., 0., 1. ] ]"


def _yaml_cam(name: str = "c", **keys: str | None) -> str:
    """One camera of a ``cameras`` sequence; a key given as ``None`` is left out."""
    fields = {
        "name": name,
        "camera_matrix": "[ [ 900., 0., 320. ], [ 0., 900., 240. ], [ 0., 0., 1. ] ]",
        "R": _IDENTITY,
        "T": "[ 0., 0., 4. ]",
        "image_width": "640",
        "image_height": "480",
    }
    fields.update(keys)
    lines = [f"{key}: {value}" for key, value in fields.items() if value is not None]
    return "   - " + "\n     ".join(lines) + "\n"


@pytest.mark.parametrize(
    "text, message",
    [
        (_yaml_cameras(_yaml_cam("a"), _yaml_cam("b", T=None)),
         r"rig\.yml: cameras\[1\]\.T: missing \(looked for T, tvec,"),
        (_yaml_cameras(_yaml_cam(R="[ [ 1., 0., 0. ], [ 0., 1., 0. ] ]")),
         r"rig\.yml: cameras\[0\]\.R: expected a 3 x 3 matrix, got shape \(2, 3\)"),
        (_yaml_cameras(_yaml_cam(T="[ 0., 4. ]")),
         r"rig\.yml: cameras\[0\]\.T: expected 3 values, got shape \(2,\)"),
        (_yaml_cameras(_yaml_cam(R=None)), r"rig\.yml: cameras\[0\]\.R: missing \(looked for R, .*rvec"),
        (_yaml_cameras(_yaml_cam(rvec="[ 0., 0.5, 0. ]")),
         r"rig\.yml: cameras\[0\]: R and rvec describe different rotations"),
        (_yaml_cameras(_yaml_cam(image_height=None)), r"rig\.yml: cameras\[0\]\.image_height: missing"),
        (_yaml_cameras(_yaml_cam(dist="[ 0.1, 0., 0., 0., 0., 0.2, 0., 0. ]")),
         r"rig\.yml: cameras\[0\]\.dist: only OpenCV's five-coefficient model"),
        (_yaml_cameras(_yaml_cam(distortion_model="equidistant")),
         r"rig\.yml: cameras\[0\]\.distortion_model: the 'equidistant' lens model is not supported"),
        ("%YAML:1.0\n---\ncam_a:\n   R: [ 1., 0., 0. ]\n   T: [ 0., 0., 1. ]\n",
         r"rig\.yml: cam_a\.camera_matrix: missing \(looked for camera_matrix, K,"),
        ("%YAML:1.0\n---\nsquare_size: 25.0\n", r"rig\.yml: no cameras found"),
        ("%YAML:1.0\n---\ncameras: [ 1, 2 ]\n", r"rig\.yml: cameras\[0\]: expected a map of camera keys"),
        ("%YAML:1.0\n---\ncameras:\n  - K: [1, 2\n   name: : x\n",
         r"rig\.yml: not a readable OpenCV FileStorage file \(line \d+: "),
        ("", r"rig\.yml: empty file"),
    ],
)
def test_bad_opencv_yaml_names_file_camera_and_field(tmp_path, text, message):
    with pytest.raises(ValueError, match=message):
        CameraRig.load(_write(tmp_path, "rig.yml", text))


def test_bad_opencv_xml_names_the_file(tmp_path):
    broken = '<?xml version="1.0"?>\n<opencv_storage>\n<K>1 2 3</K><name>abc</opencv_storage>\n'
    message = r"rig\.xml: not a readable OpenCV FileStorage file \(line 3: .*closing tag"
    with pytest.raises(ValueError, match=message):
        CameraRig.load(_write(tmp_path, "rig.xml", broken))


def test_unknown_suffix_scale_and_atomic_failure(rig, tmp_path):
    accepted = re.escape(", ".join(SUFFIXES))
    with pytest.raises(ValueError, match=rf"rig\.txt: unknown camera rig format .*{accepted}"):
        CameraRig.load(tmp_path / "rig.txt")
    with pytest.raises(ValueError, match=rf"rig\.txt: unknown camera rig format .*{accepted}"):
        rig.save(tmp_path / "rig.txt")
    assert not (tmp_path / "rig.txt").exists()
    path = rig.save(tmp_path / "rig.json")
    with pytest.raises(ValueError, match=r"rig\.json: translation_scale applies to TOML and OpenCV"):
        CameraRig.load(path, translation_scale=0.001)
    with pytest.raises(ValueError, match=r"translation_scale: expected a positive number"):
        CameraRig.load(tmp_path / "rig.toml", translation_scale=0.0)
    # A name OpenCV's YAML reads back as a number is refused before the old file is touched.
    old = rig.save(tmp_path / "rig.yaml").read_text()
    renamed = CameraRig([Camera(c.K, c.R, c.t, c.dist, c.size, "true" if i == 0 else c.name)
                         for i, c in enumerate(rig)])
    with pytest.raises(ValueError, match=r"camera 'true': OpenCV YAML would read this name back"):
        renamed.save(tmp_path / "rig.yaml")
    assert (tmp_path / "rig.yaml").read_text() == old
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rig.json", "rig.yaml"]
    assert CameraRig.load(renamed.save(tmp_path / "rig.xml")).names[0] == "true"  # XML keeps it
