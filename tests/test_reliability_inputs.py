"""Bad input to the readers, one kind per test: a clear error naming the file, or a
documented result.  The docstring of a test names the item of the reliability issue it
checks ("Reliability: nothing lost, nothing silently wrong"); tests without an item number
cover further kinds a user meets."""
from __future__ import annotations

import json
import re
import tracemalloc
import warnings

import numpy as np
import pytest

from observations.camera import Camera, CameraRig
from observations.coco import MAX_PIXELS, read_coco_json, write_coco_json
from observations.detections import load_detections
from observations.keypoints import Keypoints2D
from observations.openpose import read_openpose_folder, write_openpose_folder
from tracker.data.io import Sequence, load_amc, load_bvh, read_amc, read_asf, read_bvh, write_bvh

# -------------------------------------------------------------------------- fixtures

# name, parent, direction, length (file units), dofs: the 15 landmark bones and a spine
BONES = [
    ("lhipjoint", "root", (1, -1, 0.3), 2.0, ()),
    ("lfemur", "lhipjoint", (0.34, -0.94, 0), 7.0, ("rx", "ry", "rz")),
    ("ltibia", "lfemur", (0.34, -0.94, 0), 7.0, ("rx",)),
    ("rhipjoint", "root", (-1, -1, 0.3), 2.0, ()),
    ("rfemur", "rhipjoint", (-0.34, -0.94, 0), 7.0, ("rx", "ry", "rz")),
    ("rtibia", "rfemur", (-0.34, -0.94, 0), 7.0, ("rx",)),
    ("lowerback", "root", (0, 1, 0), 3.0, ("rx", "ry", "rz")),
    ("thorax", "lowerback", (0, 1, 0), 5.0, ("rx", "ry", "rz")),
    ("upperneck", "thorax", (0, 1, 0), 3.0, ("rx", "ry", "rz")),
    ("lclavicle", "thorax", (1, 0.2, 0), 3.0, ("ry", "rz")),
    ("lhumerus", "lclavicle", (1, 0, 0), 5.0, ("rx", "ry", "rz")),
    ("lradius", "lhumerus", (1, 0, 0), 4.0, ("rx",)),
    ("rclavicle", "thorax", (-1, 0.2, 0), 3.0, ("ry", "rz")),
    ("rhumerus", "rclavicle", (-1, 0, 0), 5.0, ("rx", "ry", "rz")),
    ("rradius", "rhumerus", (-1, 0, 0), 4.0, ("rx",)),
]


def asf_text(bones=BONES) -> str:
    out = [":version 1.10", ":name mini", ":units", "  length 0.45", "  angle deg", ":root",
           "   order TX TY TZ RX RY RZ", "   axis XYZ", "   position 0 0 0", "   orientation 0 0 0",
           ":bonedata"]
    for i, (name, _, d, length, dof) in enumerate(bones, start=1):
        out += ["  begin", f"     id {i}", f"     name {name}",
                "     direction " + " ".join(map(str, d)), f"     length {length}",
                "     axis 0 0 0 XYZ"]
        if dof:
            out.append("    dof " + " ".join(dof))
        out.append("  end")
    kids: dict[str, list[str]] = {}
    for name, parent, *_ in bones:
        kids.setdefault(parent, []).append(name)
    out += [":hierarchy", "  begin"] + [f"    {p} {' '.join(c)}" for p, c in kids.items()]
    return "\n".join(out + ["  end", ""])


def amc_text(n_frames: int = 5, bones=BONES, header=(":FULLY-SPECIFIED", ":DEGREES"), edit=None) -> str:
    """An AMC of ``n_frames`` frames; ``edit(frame, bone, values)`` may change the values."""
    rng = np.random.default_rng(0)
    out = list(header)
    for f in range(1, n_frames + 1):
        out.append(str(f))
        rows = [("root", list(np.r_[rng.normal(size=3) * 10, rng.normal(size=3) * 30]))]
        rows += [(name, list(rng.normal(size=len(dof)) * 20)) for name, _, _, _, dof in bones if dof]
        for name, vals in rows:
            vals = edit(f, name, vals) if edit else vals
            out.append(name + " " + " ".join(v if isinstance(v, str) else f"{v:.6f}" for v in vals))
    return "\n".join(out) + "\n"


@pytest.fixture
def subject(tmp_path, monkeypatch):
    """A subject folder holding ``mini.asf``; returns a function writing an AMC there."""
    monkeypatch.setenv("KINETRACK_CACHE", "off")
    (tmp_path / "mini.asf").write_text(asf_text())

    def write(name: str, text: str):
        path = tmp_path / name
        path.write_text(text)
        return path

    return write


def _line(path, needle: str) -> int:
    return next(i for i, line in enumerate(path.read_text().splitlines(), 1) if line.startswith(needle))


def _sequence(T: int = 6) -> Sequence:
    from tracker.data.synthetic import generate, make_subject

    return generate(make_subject(3), "walk", T / 30.0, 30.0, np.random.default_rng(1))


def _bvh(tmp_path, name: str = "walk.bvh"):
    path = tmp_path / name
    write_bvh(_sequence(), path)
    return path


def _motion_lines(path) -> tuple[list[str], int]:
    lines = path.read_text().splitlines()
    return lines, lines.index("MOTION") + 3  # index of the first frame line


def _joints(T: int = 3, seed: int = 0):
    rng = np.random.default_rng(seed)
    return rng.uniform(100, 900, (T, 15, 2)), np.ones((T, 15), bool), rng.uniform(0.2, 1.0, (T, 15))


def _coco(tmp_path, name: str = "cam0.json", T: int = 3):
    path = write_coco_json(tmp_path / name, *_joints(T))
    return path, json.loads(path.read_text())


def _openpose(tmp_path, name: str = "cam0", T: int = 3, numbers=None):
    folder = tmp_path / name
    write_openpose_folder(folder, *_joints(T), frame_numbers=numbers)
    return folder


K = [[1000.0, 0.0, 500.0], [0.0, 1000.0, 500.0], [0.0, 0.0, 1.0]]


def _rig() -> CameraRig:
    return CameraRig.default(2, distortion=False)


def _raises(exc, path, pattern: str = ""):
    """``pytest.raises`` whose message starts with the file's path and matches ``pattern``."""
    return pytest.raises(exc, match=re.escape(str(path)) + (".*" + pattern if pattern else ""))


# -------------------------------------------------------------------------- item 1


def test_amc_joint_angle_of_1e308_is_refused_naming_the_line(subject):
    """Item 1: a joint angle of 1e308 in an AMC is refused, naming the file and the line."""
    path = subject("take.amc", amc_text(edit=lambda f, b, v: ["1e308"] + v[1:] if (f, b) == (3, "thorax") else v))
    line = _line(path, "thorax 1e308")
    message = rf"take\.amc:{line}: value 1e\+308 of 'thorax' rx in frame 3 is beyond 10000 degrees"
    with pytest.raises(ValueError, match=message):
        load_amc(path, fps=30)
    with pytest.raises(ValueError, match=message):
        read_amc(path, read_asf(path.parent / "mini.asf"), fast=False)


def test_amc_angle_just_beyond_the_bound_is_refused_and_within_it_read(subject):
    """Item 1: the bound is 1e4 degrees (1e4 * pi / 180 radians under ``:RADIANS``)."""
    for value, ok in ((9999.0, True), (-10001.0, False)):
        path = subject("take.amc", amc_text(edit=lambda f, b, v: [value] + v[1:] if b == "lfemur" else v))
        if ok:
            assert load_amc(path, fps=30).n_frames == 5
        else:
            with pytest.raises(ValueError, match=r"take\.amc:\d+: value -10001 of 'lfemur' rx in frame 1"):
                load_amc(path, fps=30)
    text = amc_text(header=(":RADIANS",), edit=lambda f, b, v: [200.0] + v[1:] if b == "ltibia" else v)
    path = subject("rad.amc", text)
    with pytest.raises(ValueError, match=r"rad\.amc:\d+: value 200 of 'ltibia' rx .* beyond 174\.533 radians"):
        load_amc(path, fps=30)


def test_amc_infinite_angle_is_refused_naming_the_line(subject):
    """Item 1: non-finite values (``inf``, ``1e999``) are refused with the line."""
    path = subject("inf.amc", amc_text(edit=lambda f, b, v: ["1e999"] + v[1:] if (f, b) == (2, "lhumerus") else v))
    with pytest.raises(ValueError, match=rf"inf\.amc:{_line(path, 'lhumerus 1e999')}: NaN or infinite value for bone "
                                         r"'lhumerus' in frame 2"):
        load_amc(path, fps=30)


@pytest.mark.parametrize("key, old, new, message", [
    ("axis", "axis 0 0 0 XYZ", "axis 1e308 0 0 XYZ", r"'axis' value 1e\+308 is beyond 10000 degrees"),
    ("orientation", "orientation 0 0 0", "orientation 0 nan 0", r"'orientation' has a NaN or infinite value"),
    ("position", "position 0 0 0", "position 0 1e308 0", r"'position' value 1e\+308 is beyond 100000 length units"),
    ("direction", "direction 0 1 0", "direction 0 1e308 0", r"'direction' value 1e\+308 is beyond 100000"),
    ("length", "length 7.0", "length 1e308", r"'length' value 1e\+308 is beyond 100000 length units"),
    ("negative length", "length 7.0", "length -7.0", r"bone length must not be negative"),
    ("units", "length 0.45", "length 1e-300", r"units length must be between 1e-05 and 100000, got 1e-300"),
])
def test_asf_absurd_value_is_refused_naming_the_line(tmp_path, key, old, new, message):
    """Item 1: ASF angles, lengths and positions out of bounds are refused with their line."""
    path = tmp_path / "bad.asf"
    path.write_text(asf_text().replace(old, new, 1))
    line = next(i for i, l in enumerate(path.read_text().splitlines(), 1) if new in l)
    with pytest.raises(ValueError, match=rf"bad\.asf:{line}: {message}"):
        read_asf(path)


def test_bvh_rotation_of_1e308_is_refused_naming_the_line(tmp_path):
    """Item 1: a BVH rotation channel of 1e308 degrees is refused, naming the file and line."""
    path = _bvh(tmp_path)
    lines, first = _motion_lines(path)
    values = lines[first + 2].split()
    values[4] = "1e308"  # channel 5: the root's Xrotation
    lines[first + 2] = " ".join(values)
    path.write_text("\n".join(lines) + "\n")
    message = rf"walk\.bvh:{first + 3}: value 1e\+308 \(channel 5\) is beyond 10000 degrees"
    with pytest.raises(ValueError, match=message):
        load_bvh(path)


# -------------------------------------------------------------------------- item 2


def test_amc_root_position_of_1e308_in_frames_40_to_60_is_refused(subject):
    """Item 2: a root position of 1e308 for frames 40-60 is refused before any kinematics."""
    text = amc_text(80, edit=lambda f, b, v: ["1e308"] + v[1:] if b == "root" and 40 <= f <= 60 else v)
    path = subject("far.amc", text)
    line = _line(path, "root 1e308")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no overflow on the way
        with pytest.raises(ValueError, match=rf"far\.amc:{line}: value 1e\+308 of 'root' tx in frame 40 is beyond "
                                             r"100000 length units"):
            load_amc(path, fps=30)


def test_bvh_offset_and_position_channel_beyond_the_bound_are_refused(tmp_path):
    """Item 2: BVH ``OFFSET`` s and position channels beyond 1e5 file units are refused."""
    path = _bvh(tmp_path)
    text = path.read_text()
    bad = tmp_path / "offset.bvh"
    bad.write_text(text.replace("OFFSET 0.00000000", "OFFSET 1e308", 1))
    line = next(i for i, l in enumerate(bad.read_text().splitlines(), 1) if "OFFSET 1e308" in l)
    with pytest.raises(ValueError, match=rf"offset\.bvh:{line}: OFFSET 1e\+308 is beyond 100000 file units"):
        read_bvh(bad)
    bad.write_text(text.replace("OFFSET 0.00000000", "OFFSET nan", 1))
    with pytest.raises(ValueError, match=rf"offset\.bvh:{line}: OFFSET must be a finite number, got 'nan'"):
        read_bvh(bad)
    lines, first = _motion_lines(path)
    values = lines[first].split()
    values[1] = "-2e5"  # the root's Yposition
    lines[first] = " ".join(values)
    bad.write_text("\n".join(lines) + "\n")
    message = rf"offset\.bvh:{first + 1}: value -200000 \(channel 2\) is beyond 100000 file units"
    with pytest.raises(ValueError, match=message):
        read_bvh(bad)


def test_sequence_with_coordinates_beyond_1e5_m_is_refused():
    """Item 2: a Sequence (every mocap reader's result) refuses coordinates beyond 1e5 m."""
    p = _sequence().positions.copy()
    p[4, 3, 0] = 1e306
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ValueError, match=r"walk\.amc: frame 4 has coordinates beyond 100000 m \(1 such frames"):
            Sequence(p, 30, source="walk.amc")


# -------------------------------------------------------------------------- item 8


@pytest.mark.parametrize("value, shown", [(1e308, "1e+308"), (float("inf"), "inf"), (-2e6, "-2e+06")])
def test_coco_keypoint_far_outside_any_image_is_refused_naming_the_field(tmp_path, value, shown):
    """Item 8: COCO keypoints at 1e308 px, infinite or beyond 1e6 px are refused, naming the
    file, the entry and the keypoint (whatever its confidence)."""
    path, entries = _coco(tmp_path)
    entries[2]["keypoints"][5 * 3 + 1] = value  # left_shoulder y
    entries[2]["keypoints"][5 * 3 + 2] = 0.0
    path.write_text(json.dumps(entries))
    message = (rf"cam0\.json: \[2\]\.keypoints: y = {re.escape(shown)} of keypoint 5 \(left_shoulder\) "
               r"is beyond 1e\+06 px")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ValueError, match=message):
            load_detections(path)
        with pytest.raises(ValueError, match=message):
            read_coco_json(path)


def test_coco_dataset_and_mmpose_layouts_refuse_absurd_pixels(tmp_path):
    """Item 8: the same in the COCO dataset and MMPose layouts."""
    kps = [100.0, 100.0, 2] * 17
    kps[0] = 1e308
    (tmp_path / "gt.json").write_text(json.dumps({"annotations": [{"image_id": 1, "keypoints": kps}]}))
    with pytest.raises(ValueError, match=r"gt\.json: annotations\[0\]\.keypoints: x = 1e\+308 of keypoint 0 \(nose\)"):
        read_coco_json(tmp_path / "gt.json")
    xy = [[100.0, 100.0]] * 17
    xy[16] = [100.0, -1e7]
    mm = {"instance_info": [{"frame_id": 0, "instances": [{"keypoints": xy, "keypoint_scores": [0.5] * 17}]}]}
    (tmp_path / "mm.json").write_text(json.dumps(mm))
    with pytest.raises(ValueError, match=r"mm\.json: instance_info\[0\]\.instances\[0\]\.keypoints: y = -1e\+07 of "
                                         r"keypoint 16 \(right_ankle\)"):
        read_coco_json(tmp_path / "mm.json")


def test_openpose_keypoint_of_1e308_px_is_refused_naming_the_field(tmp_path):
    """Item 8: an OpenPose keypoint at 1e308 px is refused, naming the file, person and keypoint."""
    folder = _openpose(tmp_path)
    path = sorted(folder.iterdir())[1]
    data = json.loads(path.read_text())
    data["people"][0]["pose_keypoints_2d"][3 * 4] = 1e308  # RWrist x
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=re.escape(path.name) + r": people\[0\]\.pose_keypoints_2d: x = 1e\+308 "
                                                                r"of keypoint 4 \(RWrist\) is beyond 1e\+06 px"):
        load_detections(folder)


def test_keypoints2d_refuses_pixels_beyond_1e6_and_infinite_confidence():
    """Item 8: Keypoints2D refuses pixels beyond 1e6 px, visible or not (no float32 overflow
    later), and infinite confidences."""
    uv = np.full((2, 3, 15, 2), 100.0)
    vis = np.ones((2, 3, 15), bool)
    Keypoints2D(uv, vis)
    uv[1, 2, 4, 1] = 1e308
    vis[1, 2, 4] = False
    with pytest.raises(ValueError, match=r"uv: 1e\+308 px \(camera 1, frame 2, joint 4\) is beyond 1e\+06 px"):
        Keypoints2D(uv, vis)
    uv[1, 2, 4, 1] = MAX_PIXELS  # the bound itself is accepted
    conf = np.full((2, 3, 15), 0.5)
    conf[0, 1, 7] = np.inf
    with pytest.raises(ValueError, match=r"confidence: infinite value \(camera 0, frame 1, joint 7\)"):
        Keypoints2D(uv, vis, conf)


def test_keypoints2d_nan_is_a_missed_detection_and_infinity_becomes_one():
    """Item 8: NaN keeps meaning a missed detection; infinite pixels in memory are made NaN
    and invisible (the convention of the constructor), so a saved file never holds them."""
    uv = np.full((1, 2, 15, 2), 100.0)
    uv[0, 0, 3] = [np.nan, 1.0]
    uv[0, 1, 5] = [-np.inf, 1.0]
    kp = Keypoints2D(uv, np.ones((1, 2, 15), bool))
    assert not kp.visible[0, 0, 3] and not kp.visible[0, 1, 5] and kp.visible.sum() == 28
    assert np.isnan(kp.uv[0, 1, 5, 0]) and np.isinf(uv[0, 1, 5, 0])  # the caller's array is untouched


def test_keypoints_npz_with_infinite_or_absurd_pixels_is_refused_naming_the_file(tmp_path):
    """Item 8: an .npz of keypoints holding infinite pixels or pixels beyond 1e6 px is refused,
    naming the file and the array."""
    uv = np.full((1, 2, 15, 2), 100.0)
    uv[0, 1, 2, 0] = np.inf
    np.savez(tmp_path / "inf.npz", uv=uv, visible=np.ones((1, 2, 15), bool))
    with pytest.raises(ValueError, match=r"inf\.npz: array 'uv' holds infinite pixels"):
        load_detections(tmp_path / "inf.npz")
    uv[0, 1, 2, 0] = 1e308
    np.savez(tmp_path / "far.npz", uv=uv, visible=np.ones((1, 2, 15), bool))
    with pytest.raises(ValueError, match=r"far\.npz: uv: 1e\+308 px \(camera 0, frame 1, joint 2\)"):
        Keypoints2D.load(tmp_path / "far.npz")


# -------------------------------------------------------------------------- item 9


@pytest.mark.parametrize("fmt", ["json", "toml", "yaml", "xml"])
def test_rig_camera_with_t_of_1e308_is_refused_naming_file_camera_and_field(tmp_path, fmt):
    """Item 9: a camera with t = 1e308 (or beyond 1e4 m) is refused by every rig reader,
    naming the file, the camera and the field."""
    path = _rig().save(tmp_path / f"rig.{fmt}")
    text = path.read_text()
    if fmt == "json":
        data = json.loads(text)
        data["cameras"][1]["t"][2] = 1e308
        path.write_text(json.dumps(data))
        message = (r"rig\.json\.cameras\[1\]: camera 'cam1': t: the camera is 1e\+308 m from the world origin, "
                   r"beyond 10000 m")
    elif fmt == "toml":
        lines = text.splitlines()
        i = [k for k, l in enumerate(lines) if l.startswith("translation =")][1]
        lines[i] = "translation = [0.0, 0.0, 1e308]"
        path.write_text("\n".join(lines) + "\n")
        message = (r"rig\.toml: \[cam_1\]\.translation: the camera is 1e\+308 m from the world origin, beyond "
                   r"10000 m; a rig in millimetres needs translation_scale=0\.001")
    else:
        CameraRig([_rig()[0], Camera(K, np.eye(3), [0.0, 0.0, 1234.5], None, (1000, 1000), "far")]).save(path)
        path.write_text(path.read_text().replace("1234.5", "1.0e+308"))
        message = rf"rig\.{fmt}: cameras\[1\]\.T: the camera is 1e\+308 m from the world origin"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ValueError, match=message):
            CameraRig.load(path)


def test_camera_with_absurd_translation_is_refused():
    """Item 9: Camera itself refuses |t| beyond 1e4 m (also the sum of moderate components)."""
    Camera(K, np.eye(3), [0.0, 0.0, 9999.0])
    with pytest.raises(ValueError, match=r"camera 'c': t: the camera is 10392\.3 m from the world origin"):
        Camera(K, np.eye(3), [6000.0, 6000.0, 6000.0], name="c")
    with pytest.raises(ValueError, match=r"camera 'c': t: contains NaN or infinite"):
        Camera(K, np.eye(3), [0.0, 0.0, np.inf], name="c")


@pytest.mark.parametrize("change, message", [
    (lambda c: c.update(K=[[0.0, 0, 500], [0, 1000.0, 500], [0, 0, 1]]),
     r"K focal lengths must be positive, got fx=0\.0"),
    (lambda c: c.update(K=[[1e308, 0, 500], [0, 1000.0, 500], [0, 0, 1]]), r"K: fx = 1e\+308 px is beyond 1e\+06 px"),
    (lambda c: c.update(K=[[1000.0, 0, 500], [0, 1000.0, -1e7], [0, 0, 1]]),
     r"K: cy = -1e\+07 px is beyond 1e\+06 px"),
    (lambda c: c.update(R=[[1e308, 0, 0], [0, 1, 0], [0, 0, 1]]),
     r"R is not a rotation \(an entry of magnitude 1e\+308\)"),
    (lambda c: c.update(R=[[1, 0, 0], [0, 1, 0], [0, 0, 0.99]]), r"R is not a rotation \(max \|R R\^T - I\|"),
    (lambda c: c.update(dist=[1e308, 0, 0, 0, 0]), r"dist: coefficient 1e\+308 is beyond 10000"),
    (lambda c: c.update(size=[10**12, 1000]), r"size must be positive and at most 1e\+06 pixels"),
])
def test_rig_json_camera_with_absurd_intrinsics_or_rotation_is_refused(tmp_path, change, message):
    """Item 9: non-finite or absurd K, R, dist or size in a rig file are refused, naming the
    file, the camera and the field, without overflow warnings."""
    data = _rig().to_dict()
    change(data["cameras"][0])
    path = tmp_path / "rig.json"
    path.write_text(json.dumps(data))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ValueError, match=r"rig\.json\.cameras\[0\]: camera 'cam0': " + message):
            CameraRig.load(path)


def test_toml_rig_with_absurd_rotation_vector_or_huge_integer_is_refused(tmp_path):
    """Item 9: a Rodrigues vector of 1e308 rad and an integer beyond floats in a TOML rig."""
    text = _rig().save(tmp_path / "rig.toml").read_text()
    i = text.index("rotation = [") + len("rotation = [")
    (tmp_path / "rot.toml").write_text(text[:i] + "1e308, " + text[text.index(",", i) + 2:])
    message = r"rot\.toml: \[cam_0\]\.rotation: a rotation of 1e\+308 rad or more, beyond 10000 rad"
    with pytest.raises(ValueError, match=message):
        CameraRig.load(tmp_path / "rot.toml")
    (tmp_path / "big.toml").write_text(text.replace("size = [1000, 1000]", "size = [1" + "0" * 400 + ", 1000]", 1))
    with pytest.raises(ValueError, match=r"big\.toml: \[cam_0\]\.size: expected numbers"):
        CameraRig.load(tmp_path / "big.toml")
    (tmp_path / "nan.toml").write_text(re.sub(r"matrix = \[\[[^,]*", "matrix = [[nan", text, count=1))
    with pytest.raises(ValueError, match=r"nan\.toml: \[cam_0\]\.matrix: contains NaN or infinite values"):
        CameraRig.load(tmp_path / "nan.toml")


# -------------------------------------------------------------------------- item 10


@pytest.mark.parametrize("suffix, message", [
    (".json", r"not a UTF-8 JSON file \(binary data\)"),
    (".toml", r"not valid TOML \(not UTF-8"),
    (".yaml", r"not a UTF-8 text file \(binary data\)"),
    (".xml", r"not a UTF-8 text file \(binary data\)"),
])
def test_binary_file_read_as_a_rig_names_the_file(tmp_path, suffix, message):
    """Item 10: a binary file read as a JSON, TOML or OpenCV rig gives a ValueError naming the file."""
    path = tmp_path / f"photo{suffix}"
    path.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\xff\xfe\x00\x01" * 8)
    with pytest.raises(ValueError, match=re.escape(str(path)) + ": (" + message + ")"):
        CameraRig.load(path)


def test_binary_file_read_as_detections_names_the_file(tmp_path):
    """Item 10: a binary file read as COCO JSON, an OpenPose frame or an .npz names the file."""
    blob = bytes(range(256)) * 4
    (tmp_path / "coco.json").write_bytes(blob)
    with _raises(ValueError, tmp_path / "coco.json", "not a UTF-8 JSON file"):
        load_detections(tmp_path / "coco.json")
    (tmp_path / "op").mkdir()
    (tmp_path / "op" / "v_000000000000_keypoints.json").write_bytes(blob)
    with _raises(ValueError, tmp_path / "op" / "v_000000000000_keypoints.json", "not a UTF-8 JSON file"):
        load_detections(tmp_path / "op")
    (tmp_path / "kp.npz").write_bytes(blob)
    with _raises(ValueError, tmp_path / "kp.npz", "not a keypoint .npz file"):
        load_detections(tmp_path / "kp.npz")


def test_latin1_rig_json_names_the_file(tmp_path):
    """Item 10: a rig JSON that is not UTF-8 (a camera name in Latin-1) names the file,
    instead of "'utf-8' codec can't decode"."""
    text = json.dumps(_rig().to_dict()).replace('"cam0"', '"caméra"')
    (tmp_path / "rig.json").write_bytes(text.encode("latin-1"))
    with pytest.raises(ValueError, match=r"rig\.json: not a UTF-8 JSON file \(byte \d+ is not UTF-8\)"):
        CameraRig.load(tmp_path / "rig.json")


def test_integer_of_5000_digits_or_deep_nesting_names_the_file(tmp_path):
    """Item 10: Python's limits on the digits of an integer and on nesting surface as a short
    error naming the file (rig JSON, COCO JSON, TOML), not as a bare ValueError or
    RecursionError."""
    (tmp_path / "rig.json").write_text('{"cameras": [' + "9" * 5000 + "]}")
    with pytest.raises(ValueError, match=r"rig\.json: not valid JSON \(an integer of more than 4300 digits\)$"):
        CameraRig.load(tmp_path / "rig.json")
    (tmp_path / "coco.json").write_text('[{"image_id": ' + "9" * 5000 + "}]")
    with pytest.raises(ValueError, match=r"coco\.json: not valid JSON \(an integer of more than 4300 digits\)$"):
        load_detections(tmp_path / "coco.json")
    (tmp_path / "deep.json").write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(ValueError, match=r"deep\.json: not valid JSON \(nested too deeply\)$"):
        load_detections(tmp_path / "deep.json")
    (tmp_path / "rig.toml").write_text("[cam_0]\nsize = [" + "9" * 5000 + ", 1]\n")
    with pytest.raises(ValueError, match=r"rig\.toml: not valid TOML \(an integer of more than 4300 digits\)$"):
        CameraRig.load(tmp_path / "rig.toml")


def test_binary_file_read_as_mocap_names_the_file(tmp_path, subject):
    """Item 10: a binary file read as ASF, AMC or BVH gives a ValueError naming the file."""
    blob = bytes(range(256)) * 4
    for name, read in (("x.asf", read_asf), ("x.bvh", read_bvh),
                       ("x.amc", lambda p: read_amc(p, read_asf(tmp_path / "mini.asf")))):
        (tmp_path / name).write_bytes(blob)
        try:
            read(tmp_path / name)
        except ValueError as exc:
            assert str(tmp_path / name) in str(exc)
        else:  # the ASF reader ignores what it does not know: an empty skeleton
            assert name == "x.asf"
            with _raises(ValueError, tmp_path / name, "no bone"):
                read(tmp_path / name).require_landmarks()


# -------------------------------------------------------------------------- item 11


def test_coco_ids_0_and_1e12_map_to_two_frames_without_allocating_the_range(tmp_path):
    """Item 11: load_detections maps sparse ids to consecutive frames (the "auto" rule of
    observations.detections), so ids 0 and 10**12 give two frames, not 218 TiB."""
    uv, vis, conf = _joints(2)
    path = write_coco_json(tmp_path / "sparse.json", uv, vis, conf, image_ids=[0, 10**12])
    tracemalloc.start()
    try:
        kp = load_detections(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert kp.n_frames == 2 and peak < 5e6


def test_keypoints2d_from_coco_refuses_a_range_far_larger_than_its_ids(tmp_path):
    """Item 11: Keypoints2D.from_coco keeps ids as frame numbers (gaps are frames without
    detections) but refuses a range longer than 10 x the distinct ids + 1000, naming the
    files, instead of a MemoryError."""
    uv, vis, conf = _joints(2)
    write_coco_json(tmp_path / "a.json", uv, vis, conf, image_ids=[0, 5])
    write_coco_json(tmp_path / "b.json", uv, vis, conf, image_ids=[3, 10**12])
    message = (r"a\.json, .*b\.json: frames 0 to 1000000000000 are 1000000000001 frames for 4 distinct ids, "
               r"more than 1040; observations\.detections\.load_detections maps sparse ids one by one")
    with pytest.raises(ValueError, match=message):
        Keypoints2D.from_coco([tmp_path / "a.json", tmp_path / "b.json"])
    with pytest.raises(ValueError, match=r"more than 1000000"):
        Keypoints2D.from_coco([tmp_path / "a.json"], n_frames=10**7)
    assert Keypoints2D.from_coco([tmp_path / "a.json"]).n_frames == 6


def test_openpose_frame_numbers_far_apart_are_refused_naming_the_files(tmp_path):
    """Item 11: an OpenPose folder whose numbering spans more than 10 frames per file + 1000
    is refused, naming the folder and the first and last file (gaps are allocated frames)."""
    folder = _openpose(tmp_path, numbers=[0, 1, 5000])
    message = (r"cam0: frame numbers 0 \(frame_000000000000_keypoints\.json\) to 5000 "
               r"\(frame_000000005000_keypoints\.json\) span 5001 frames for 3 files, more than 1030")
    with pytest.raises(ValueError, match=message):
        read_openpose_folder(folder)
    assert read_openpose_folder(_openpose(tmp_path, "near", numbers=[0, 1, 1000]))[0].size == 1001


def test_openpose_frame_number_of_5000_digits_is_refused_naming_the_file(tmp_path):
    """Item 11: a frame number of thousands of digits in a file name is refused, naming it."""
    folder = _openpose(tmp_path, T=1)
    name = "v_" + "9" * 5000 + "_keypoints.json"
    try:
        (folder / name).write_text('{"people": []}')
    except OSError:  # file names are limited to 255 bytes on most file systems
        name = "v_" + "9" * 200 + "_keypoints.json"
        (folder / name).write_text('{"people": []}')
    with pytest.raises(ValueError, match=re.escape(name) + r": frame number of \d+ digits does not fit in 64 bits"):
        load_detections(folder)


def test_amc_frame_number_of_30_digits_is_refused_naming_the_line(subject):
    """Item 11: an AMC frame number beyond 64 bits is refused with its line."""
    text = amc_text(2).replace("\n1\n", "\n" + "1" * 30 + "\n", 1)
    path = subject("big.amc", text)
    message = rf"big\.amc:{_line(path, '1' * 30)}: frame number of 30 digits \(at most 18\)"
    with pytest.raises(ValueError, match=message):
        load_amc(path, fps=30)


# -------------------------------------------------------------------------- further kinds


@pytest.mark.parametrize("name, read, message", [
    ("empty.asf", read_asf, None),
    ("empty.bvh", read_bvh, r"no MOTION section \(not a BVH file\?\)"),
    ("empty.json", CameraRig.load, r"not valid JSON \(line 1, column 1"),
    ("empty.toml", CameraRig.load, r"no camera tables found"),
    ("empty.npz", Keypoints2D.load, r"not a keypoint \.npz file"),
])
def test_empty_file_is_refused_naming_the_file(tmp_path, name, read, message):
    """An empty file: a clear error naming it (an empty ASF is a skeleton without bones,
    refused when the body model needs its landmarks)."""
    path = tmp_path / name
    path.write_bytes(b"")
    if message is None:
        with _raises(ValueError, path, "the skeleton has no bone 'lhipjoint'"):
            read(path).require_landmarks()
    else:
        with _raises(ValueError, path, message):
            read(path)


def test_empty_coco_and_openpose_files_are_refused_naming_the_file(tmp_path):
    """An empty COCO file and an empty OpenPose frame file."""
    (tmp_path / "cam0.json").write_bytes(b"")
    with _raises(ValueError, tmp_path / "cam0.json", r"not valid JSON \(line 1, column 1"):
        load_detections(tmp_path / "cam0.json")
    (tmp_path / "op").mkdir()
    (tmp_path / "op" / "v_000000000000_keypoints.json").write_bytes(b"")
    with _raises(ValueError, tmp_path / "op" / "v_000000000000_keypoints.json", "not valid JSON"):
        load_detections(tmp_path / "op")


def test_bvh_of_only_a_header_is_refused(tmp_path):
    """A BVH whose motion header says frames follow but none do, and one without frames."""
    path = _bvh(tmp_path)
    lines, first = _motion_lines(path)
    path.write_text("\n".join(lines[:first]) + "\n")
    with _raises(ValueError, path, rf":{first - 1}: 'Frames: 6' but the file has 0 frame lines"):
        read_bvh(path)
    path.write_text("\n".join(lines[:first - 2]) + "\n")
    with _raises(ValueError, path, "the MOTION section lacks 'Frames:' or 'Frame Time:'"):
        read_bvh(path)
    path.write_text("HIERARCHY\nMOTION\n")
    with _raises(ValueError, path, r"the hierarchy ends early \(expected 'ROOT'\)"):
        read_bvh(path)


@pytest.mark.parametrize("pattern, new, message", [
    (r"Frame Time: .*", "Frame Time: 1e-320",
     r"Frame Time must be between 1e-06 and 10000 seconds, got 9\.99989e-321"),
    (r"Frame Time: .*", "Frame Time: nan", r"Frame Time must be between 1e-06 and 10000 seconds, got nan"),
    (r"CHANNELS 3", "CHANNELS inf", r"bad channel count inf \(0 to 6\)"),
    (r"CHANNELS 3", "CHANNELS 7", r"bad channel count 7 \(0 to 6\)"),
])
def test_bvh_absurd_header_value_is_refused_naming_the_line(tmp_path, pattern, new, message):
    """BVH header values out of bounds: a frame time that overflows the frame rate, a
    channel count that is infinite or beyond six."""
    path = _bvh(tmp_path)
    path.write_text(re.sub(pattern, new, path.read_text(), count=1))
    line = next(i for i, l in enumerate(path.read_text().splitlines(), 1) if new in l)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ValueError, match=rf"walk\.bvh:{line}: {message}"):
            read_bvh(path)


def test_bvh_nested_too_deeply_is_refused(tmp_path):
    """A BVH hierarchy nested 5000 joints deep is refused (no RecursionError)."""
    body_ = "".join(f"JOINT j{i}\n{{\nOFFSET 0 1 0\nCHANNELS 0\n" for i in range(5000))
    text = ("HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 0\n" + body_ + "}\n" * 5001
            + "MOTION\nFrames: 0\nFrame Time: 0.1\n")
    (tmp_path / "deep.bvh").write_text(text)
    with pytest.raises(ValueError, match=r"deep\.bvh:\d+: joints nested more than 256 deep"):
        read_bvh(tmp_path / "deep.bvh")


@pytest.mark.parametrize("edit, message", [
    (lambda t: t.replace("name lfemur", "name lhipjoint", 1), r":\d+: bone 'lhipjoint' is defined twice"),
    (lambda t: t.replace("    lfemur ltibia", "    lfemur ltibia\n    rfemur ltibia", 1),
     r":\d+: bone 'ltibia' has two parents \('lfemur' and 'rfemur'\)"),
    (lambda t: t.replace("    root lhipjoint", "    ltibia lhipjoint\n    root", 1),
     r": the hierarchy has a cycle through bone"),
    (lambda t: t.replace("     axis 0 0 0 XYZ\n  end", "     axis 0 0 0 XYZ", 1),
     r":\d+: 'begin' inside a bone block"),
    (lambda t: t.replace("length 7.0", "length", 1), r":\d+: 'length' needs 1 numbers, got 0"),
])
def test_asf_with_a_broken_hierarchy_or_block_is_refused(tmp_path, edit, message):
    """ASF structure: a bone defined twice, a bone with two parents, a cycle, a block
    without 'end', a length without a value."""
    path = tmp_path / "bad.asf"
    path.write_text(edit(asf_text()))
    with pytest.raises(ValueError, match=r"bad\.asf" + message):
        read_asf(path)


def test_amc_bone_twice_in_a_frame_is_refused(subject):
    """An AMC frame listing a bone twice."""
    text = amc_text(3).replace("\nthorax", "\nthorax 1 2 3\nthorax", 1)
    path = subject("twice.amc", text)
    message = rf"twice\.amc:{_line(path, 'thorax') + 1}: bone 'thorax' appears twice in frame 1"
    with pytest.raises(ValueError, match=message):
        load_amc(path, fps=30)


@pytest.mark.parametrize("data, message", [
    ({"version": 1.3}, r"not an OpenPose keypoint file \(expected an object with 'people'; got \['version'\]\)"),
    ([], r"not an OpenPose keypoint file \(expected an object with 'people'; got list\)"),
    ({"people": {"pose_keypoints_2d": []}}, r"people: expected a list"),
    ({"people": [{"face_keypoints_2d": []}]}, r"people\[0\]: missing field 'pose_keypoints_2d'"),
    ({"people": [{"pose_keypoints_2d": ["x"] * 75}]}, r"people\[0\]\.pose_keypoints_2d: expected numbers"),
])
def test_openpose_file_without_people_or_keypoints_is_refused_naming_the_field(tmp_path, data, message):
    """An OpenPose frame file without its ``people`` field, or a person without keypoints."""
    folder = tmp_path / "cam0"
    folder.mkdir()
    path = folder / "v_000000000000_keypoints.json"
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=re.escape(str(path)) + ": " + message):
        load_detections(folder)


@pytest.mark.parametrize("data, message", [
    ([{"image_id": 0, "keypoints": [0.0] * 54}], r"\[0\]\.keypoints: expected a list of 51 numbers, got 54 values"),
    ([{"image_id": 0, "keypoints": "0 0 0"}], r"\[0\]\.keypoints: expected a list of 51 numbers, got str"),
    ([{"image_id": 0, "keypoints": [[0.0, 0.0, 1.0]] * 17}],
     r"\[0\]\.keypoints: expected a list of 51 numbers, got 17"),
    ([{"image_id": 0, "keypoints": [[0.0]] * 51}], r"\[0\]\.keypoints: expected numbers"),
    ({"instance_info": [{"frame_id": 0, "instances": [{"keypoints": [[0, 0]] * 25, "keypoint_scores": [1] * 25}]}]},
     r"instance_info\[0\]\.instances\[0\]\.keypoints: expected 17 \[x, y\] pairs"),
    ({"instance_info": [{"instances": []}]}, r"instance_info\[0\]: missing field 'frame_id'"),
    ({"annotations": {"image_id": 0}}, r"annotations: expected a list"),
])
def test_coco_with_a_wrong_keypoint_layout_is_refused_naming_the_field(tmp_path, data, message):
    """COCO entries with the wrong keypoint count or shape (wrong number of values, 17 x 3
    nested, 25 MMPose keypoints), an MMPose frame without ``frame_id``, annotations that are
    not a list."""
    path = tmp_path / "cam0.json"
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=r"cam0\.json: " + message):
        load_detections(path)


def test_duplicate_camera_names_are_refused_in_json_and_opencv_rigs(tmp_path):
    """Duplicate camera names in a JSON rig and in an OpenCV YAML rig (TOML: in
    tests/test_rig_formats.py)."""
    data = _rig().to_dict()
    data["cameras"][1]["name"] = "cam0"
    (tmp_path / "rig.json").write_text(json.dumps(data))
    with pytest.raises(ValueError, match=r"rig\.json: cameras: names must be unique, got \['cam0', 'cam0'\]"):
        CameraRig.load(tmp_path / "rig.json")
    text = _rig().save(tmp_path / "rig.yaml").read_text().replace("name: cam1", "name: cam0")
    (tmp_path / "dup.yaml").write_text(text)
    with pytest.raises(ValueError, match=r"dup\.yaml: cameras: names must be unique"):
        CameraRig.load(tmp_path / "dup.yaml")


def test_opencv_rows_cols_data_with_infinite_rows_is_refused(tmp_path):
    """A ROS-style ``rows``/``cols``/``data`` matrix whose ``rows`` is infinite."""
    text = ("%YAML:1.0\n---\nK:\n   rows: .inf\n   cols: 3\n   data: [ 900., 0., 320., 0., 900., 240., 0., 0., 1. ]\n"
            "R: [ 1., 0., 0., 0., 1., 0., 0., 0., 1. ]\nT: [ 0., 0., 4. ]\nimage_width: 640\nimage_height: 480\n")
    (tmp_path / "ros.yaml").write_text(text)
    with pytest.raises(ValueError, match=r"ros\.yaml.*K: rows and cols must be integers"):
        CameraRig.load(tmp_path / "ros.yaml")


def test_keypoints_npz_with_a_header_claiming_more_data_is_refused(tmp_path):
    """An .npz whose array header claims far more data than it holds is refused before
    anything is allocated for it."""
    import zipfile

    kp = Keypoints2D(np.full((1, 2, 15, 2), 10.0), np.ones((1, 2, 15), bool))
    np.savez(tmp_path / "ok.npz", uv=kp.uv, visible=kp.visible)
    with zipfile.ZipFile(tmp_path / "ok.npz") as z:
        members = {n: z.read(n) for n in z.namelist()}
    members["uv.npy"] = members["uv.npy"].replace(b"(1, 2, 15, 2)", b"(9999999999,)", 1)  # 80 GB
    with zipfile.ZipFile(tmp_path / "huge.npz", "w") as z:
        for n, b in members.items():
            z.writestr(n, b)
    with pytest.raises(ValueError, match=r"huge\.npz: not a keypoint \.npz file \(array 'uv': truncated"):
        Keypoints2D.load(tmp_path / "huge.npz")


def test_keypoints_npz_with_settings_that_are_not_an_object_is_refused(tmp_path):
    """An .npz whose ``settings`` is JSON but not an object, or whose names are not a list."""
    base = {"uv": np.zeros((1, 1, 15, 2)), "visible": np.ones((1, 1, 15), bool)}
    np.savez(tmp_path / "list.npz", settings=np.array("[1, 2]"), **base)
    with pytest.raises(ValueError, match=r"list\.npz: array 'settings' is not a JSON object"):
        Keypoints2D.load(tmp_path / "list.npz")
    np.savez(tmp_path / "names.npz", camera_names=np.array("ab"), **base)
    with pytest.raises(ValueError, match=r"names\.npz: array 'camera_names': expected one name per camera"):
        Keypoints2D.load(tmp_path / "names.npz")
    np.savez(tmp_path / "complex.npz", uv=np.zeros((1, 1, 15, 2), complex), visible=base["visible"])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ValueError, match=r"complex\.npz: uv: expected real numbers, got dtype complex128"):
            Keypoints2D.load(tmp_path / "complex.npz")


# -------------------------------------------------------------------------- found by the property tests


def test_opencv_matrix_with_a_damaged_size_is_refused_not_a_crash(tmp_path):
    """Item 9: an ``!!opencv-matrix`` whose ``cols`` is 10**25 made OpenCV's FileNode.mat()
    corrupt the heap and abort the process; the reader builds matrices itself and refuses it."""
    text = _rig().save(tmp_path / "rig.yaml").read_text()
    (tmp_path / "cols.yaml").write_text(text.replace("cols: 3", "cols: 9999999999999999999999999", 1))
    with pytest.raises(ValueError, match=r"cols\.yaml: cameras\[0\]\.camera_matrix: rows x cols = 3 x "
                                         r"\d+ but data has 9 values"):
        CameraRig.load(tmp_path / "cols.yaml")
    (tmp_path / "dt.yaml").write_text(text.replace("dt: d", "dt: q", 1))
    message = r"dt\.yaml: cameras\[0\]\.camera_matrix\.dt: expected an OpenCV element type"
    with pytest.raises(ValueError, match=message):
        CameraRig.load(tmp_path / "dt.yaml")
    text = _rig().save(tmp_path / "rig.xml").read_text()
    (tmp_path / "rows.xml").write_text(text.replace("<rows>3</rows>", "<rows>2.5</rows>", 1))
    with pytest.raises(ValueError, match=r"rows\.xml: cameras\[0\]\.camera_matrix: rows and cols must be integers"):
        CameraRig.load(tmp_path / "rows.xml")


def test_opencv_rig_that_is_not_utf8_names_the_file(tmp_path):
    """Item 10: a YAML or XML rig with a Latin-1 camera name gave "'utf-8' codec can't
    decode" from OpenCV's strings; now an error naming the file."""
    for fmt in ("yaml", "xml"):
        text = _rig().save(tmp_path / f"rig.{fmt}").read_text().replace("cam1", "caméra", 1)
        (tmp_path / f"latin.{fmt}").write_bytes(text.encode("latin-1"))
        with pytest.raises(ValueError, match=rf"latin\.{fmt}: not a UTF-8 text file \(byte \d+ is not UTF-8\)"):
            CameraRig.load(tmp_path / f"latin.{fmt}")


def test_denormal_distortion_coefficient_loads_without_overflow(tmp_path):
    """Item 9: a distortion coefficient of 5e-324 overflowed np.roots while finding the fold
    of the radial map; such a term is negligible over every radius a projection meets."""
    data = _rig().to_dict()
    data["cameras"][0]["dist"] = [-0.2, 0.2, 0.0, 0.0, 5e-324]
    (tmp_path / "rig.json").write_text(json.dumps(data))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rig = CameraRig.load(tmp_path / "rig.json")
    assert rig[0].r2_max == Camera(K, np.eye(3), np.zeros(3), [-0.2, 0.2, 0.0, 0.0, 0.0]).r2_max
