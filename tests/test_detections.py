"""Reading and writing real 2D detections: COCO-17 files, OpenPose folders, load_detections."""
from __future__ import annotations

import json
import tempfile
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from observations.camera import CameraRig
from observations.coco import JOINT_NAMES, read_coco_cameras, read_coco_json, write_coco_json
from observations.detections import frame_ids, load_detections
from observations.keypoints import Keypoints2D
from observations.openpose import read_openpose_folder, write_openpose_folder

LHIP, RHIP, NECK, HEAD, LSHO, RSHO, PELVIS = 1, 4, 7, 8, 9, 12, 0


def _joints(rng, T: int, derived: tuple[str, ...] = ("pelvis", "neck")):
    """Random detections whose pelvis / neck are what the COCO reader rebuilds.

    ``derived`` names the joints made the midpoint of the hips / shoulders (visible when
    both are, with the smaller confidence), as a round trip through COCO gives them back.
    """
    uv = rng.uniform(0.0, 1000.0, (T, 15, 2))
    visible = rng.random((T, 15)) > 0.25
    conf = rng.uniform(0.05, 1.0, (T, 15))
    pairs = {"pelvis": (PELVIS, LHIP, RHIP), "neck": (NECK, LSHO, RSHO)}
    for name in derived:
        j, a, b = pairs[name]
        uv[:, j] = 0.5 * (uv[:, a] + uv[:, b])
        visible[:, j] = visible[:, a] & visible[:, b]
        conf[:, j] = np.minimum(conf[:, a], conf[:, b])
    return uv, visible, conf


def _assert_round_trip(uv_back, conf_back, uv, visible, conf):
    """Same visibility and confidence; same pixels (the head, written as the nose, to rounding)."""
    seen = conf_back > 0
    np.testing.assert_array_equal(seen, visible)
    np.testing.assert_array_equal(np.isnan(uv_back).any(-1), ~visible)
    np.testing.assert_array_equal(conf_back, np.where(visible, conf, 0.0))
    expected = np.where(visible[..., None], uv, np.nan)
    other = [j for j in range(15) if j != HEAD]
    np.testing.assert_array_equal(uv_back[:, other], expected[:, other])
    np.testing.assert_allclose(uv_back[:, HEAD], expected[:, HEAD], rtol=1e-14, atol=0)


# -- COCO -------------------------------------------------------------------------------


def test_coco_write_read_round_trip(tmp_path):
    rng = np.random.default_rng(1)
    uv, visible, conf = _joints(rng, 40)
    visible[7] = False  # a frame with nothing seen is still written (all triples zero)
    ids = np.arange(40) * 3 + 100
    path = write_coco_json(tmp_path / "cam.json", uv, visible, conf, image_ids=ids)
    assert not list(tmp_path.glob(".*tmp"))  # the temporary file was moved into place
    data = json.loads(path.read_text())
    assert len(data) == 40 and data[0]["category_id"] == 1 and len(data[0]["keypoints"]) == 51
    frames, uv_back, conf_back = read_coco_json(path)
    np.testing.assert_array_equal(frames, ids)
    _assert_round_trip(uv_back, conf_back, uv, visible, conf)

    # Without confidences visible keypoints are written with confidence 1.
    frames, uv_back, conf_back = read_coco_json(write_coco_json(tmp_path / "c1.json", uv, visible, None))
    np.testing.assert_array_equal(frames, np.arange(40))
    _assert_round_trip(uv_back, conf_back, uv, visible, visible.astype(float))


def test_coco_pelvis_and_neck_are_rebuilt_from_hips_and_shoulders(tmp_path):
    rng = np.random.default_rng(2)
    uv, visible, conf = _joints(rng, 5, derived=())
    visible[:, [LHIP, RHIP, LSHO, RSHO, PELVIS, NECK]] = True
    visible[4, RHIP] = False
    frames, uv_back, conf_back = read_coco_json(write_coco_json(tmp_path / "c.json", uv, visible, conf))
    np.testing.assert_allclose(uv_back[:4, PELVIS], 0.5 * (uv[:4, LHIP] + uv[:4, RHIP]))
    np.testing.assert_allclose(uv_back[:, NECK], 0.5 * (uv[:, LSHO] + uv[:, RSHO]))
    assert np.isnan(uv_back[4, PELVIS]).all() and conf_back[4, PELVIS] == 0  # one hip unseen


def test_one_coco_file_with_a_camera_field(tmp_path):
    rng = np.random.default_rng(3)
    names = ["side", "front", "back"]
    data = [_joints(rng, 6) for _ in names]
    uv, visible, conf = (np.stack(a) for a in zip(*data))
    path = write_coco_json(tmp_path / "all.json", uv, visible, conf, camera=names)
    per = read_coco_cameras(path)
    assert list(per) == names
    for c, name in enumerate(names):
        frames, uv_c, conf_c = per[name]
        np.testing.assert_array_equal(frames, np.arange(6))
        _assert_round_trip(uv_c, conf_c, uv[c], visible[c], conf[c])
    with pytest.raises(ValueError, match=r"all\.json: holds the detections of 3 cameras"):
        read_coco_json(path)

    rig_order = ["back", "side", "front"]
    kp = load_detections(path, rig_order)
    assert kp.camera_names == tuple(rig_order) and kp.uv.shape == (3, 6, 15, 2)
    for c, name in enumerate(rig_order):
        k = names.index(name)
        _assert_round_trip(kp.uv[c], kp.confidence[c], uv[k], visible[k], conf[k])
    assert kp.settings["cameras"]["back"] == {"format": "coco", "file": str(path)}
    assert load_detections(path).camera_names == ("back", "front", "side")  # sorted without a rig

    # "camera_name" works as well; an entry without the field among named ones does not.
    entries = json.loads(path.read_text())
    for e in entries:
        e["camera_name"] = e.pop("camera")
    (tmp_path / "alt.json").write_text(json.dumps(entries))
    assert list(read_coco_cameras(tmp_path / "alt.json")) == names
    del entries[4]["camera_name"]
    (tmp_path / "mixed.json").write_text(json.dumps(entries))
    with pytest.raises(ValueError, match=r"mixed\.json: \[4\]: has no 'camera' field"):
        load_detections(tmp_path / "mixed.json")


# -- OpenPose ---------------------------------------------------------------------------


@pytest.mark.parametrize("layout", ["BODY_25", "COCO_18"])
def test_openpose_write_read_round_trip_with_a_numbering_gap(tmp_path, layout):
    rng = np.random.default_rng(4)
    # BODY_25 has its own neck and pelvis (Neck, MidHip); COCO_18 has a neck but no pelvis.
    uv, visible, conf = _joints(rng, 8, derived=() if layout == "BODY_25" else ("pelvis",))
    visible[2] = False  # nothing seen: written with an empty people list
    numbers = [10, 11, 12, 13, 17, 18, 19, 20]  # 14, 15, 16 have no file
    paths = write_openpose_folder(tmp_path / "cam", uv, visible, conf, layout=layout, frame_numbers=numbers)
    assert paths[4].name == "frame_000000000017_keypoints.json"
    assert json.loads(paths[2].read_text())["people"] == []
    n = len(json.loads(paths[0].read_text())["people"][0]["pose_keypoints_2d"])
    assert n == (75 if layout == "BODY_25" else 54)
    frames, uv_back, conf_back = read_openpose_folder(tmp_path / "cam")
    np.testing.assert_array_equal(frames, np.arange(10, 21))
    t = np.array(numbers) - 10
    _assert_round_trip(uv_back[t], conf_back[t], uv, visible, conf)
    assert np.isnan(uv_back[4:7]).all() and not conf_back[4:7].any()  # the gap: no detection
    with pytest.raises(ValueError, match=r"frame_000000000010_keypoints\.json: people\[0\]\.pose_keypoints_2d: "
                                         r"\d+ keypoints \(\w+\), but the folder's layout is"):
        read_openpose_folder(tmp_path / "cam", layout="COCO_18" if layout == "BODY_25" else "BODY_25")


def _triples(points: dict[int, tuple[float, float, float]], K: int = 25) -> list[float]:
    out = np.zeros((K, 3))
    for k, p in points.items():
        out[k] = p
    return out.ravel().tolist()


# A hand-made BODY_25 frame (OpenPose indices: 0 Nose, 1 Neck, 2-4 right arm, 5-7 left arm,
# 8 MidHip, 9-11 right leg, 12-14 left leg, 15/16 eyes, 17/18 ears, 19-24 feet).
_PERSON = {
    0: (100.0, 50.0, 0.8),   # nose
    1: (100.0, 80.0, 0.9),   # neck
    2: (80.0, 82.0, 0.9), 3: (70.0, 120.0, 0.7), 4: (65.0, 160.0, 0.6),     # right arm
    5: (120.0, 82.0, 0.9), 6: (130.0, 120.0, 0.7), 7: (135.0, 160.0, 0.5),  # left arm
    8: (100.0, 170.0, 0.8),  # MidHip
    9: (90.0, 170.0, 0.8), 10: (88.0, 230.0, 0.7), 11: (87.0, 290.0, 0.6),  # right leg
    12: (110.0, 170.0, 0.8), 13: (112.0, 230.0, 0.7),                        # left leg, no ankle
    17: (90.0, 50.0, 0.4), 18: (110.0, 56.0, 0.4),                           # ears; eyes missing
    22: (80.0, 300.0, 0.5),                                                  # a toe (not used)
}
_DECOY = {0: (500.0, 500.0, 0.3), 1: (500.0, 530.0, 0.2)}  # a second, less confident person


def test_a_hand_made_openpose_body25_file_gives_the_expected_joints(tmp_path):
    frame = {"version": 1.3, "people": [
        {"person_id": [-1], "pose_keypoints_2d": _triples(_DECOY), "face_keypoints_2d": []},
        {"person_id": [-1], "pose_keypoints_2d": _triples(_PERSON), "face_keypoints_2d": []},
    ]}
    (tmp_path / "video_000000000042_keypoints.json").write_text(json.dumps(frame))
    frames, uv, conf = read_openpose_folder(tmp_path)
    assert frames.tolist() == [42] and uv.shape == (1, 15, 2)
    expected = {
        "pelvis": (100, 170, 0.8), "lhip": (110, 170, 0.8), "lknee": (112, 230, 0.7),
        "rhip": (90, 170, 0.8), "rknee": (88, 230, 0.7), "rankle": (87, 290, 0.6),
        "neck": (100, 80, 0.9),
        # confidence-weighted mean of nose and ears: ((80 + 36 + 44) / 1.6, (40 + 20 + 22.4) / 1.6)
        "head": (100, 51.5, 1.6 / 3),
        "lshoulder": (120, 82, 0.9), "lelbow": (130, 120, 0.7), "lwrist": (135, 160, 0.5),
        "rshoulder": (80, 82, 0.9), "relbow": (70, 120, 0.7), "rwrist": (65, 160, 0.6),
    }
    for j, name in enumerate(JOINT_NAMES):
        if name == "lankle":  # 0, 0, 0 in the file: missing
            assert np.isnan(uv[0, j]).all() and conf[0, j] == 0
            continue
        x, y, c = expected[name]
        np.testing.assert_allclose(uv[0, j], [x, y], rtol=1e-12, err_msg=name)
        assert conf[0, j] == pytest.approx(c), name
    # Through load_detections: one OpenPose folder is one camera, named after the rig's.
    kp = load_detections(tmp_path, ["cam0"])
    assert kp.camera_names == ("cam0",) and kp.visible[0, 0].sum() == 14
    assert kp.settings["cameras"]["cam0"]["format"] == "openpose"


# -- load_detections ----------------------------------------------------------------------


def test_folder_of_cameras_is_matched_to_the_rig_by_name(tmp_path):
    rng = np.random.default_rng(5)
    rig_order = ["side", "front", "back"]
    truth = {}
    for name in ["back", "side"]:  # COCO files, written out of rig order
        truth[name] = _joints(rng, 10)
        write_coco_json(tmp_path / f"{name}.json", *truth[name], image_ids=np.arange(10) + 5)
    truth["front"] = _joints(rng, 10, derived=())
    write_openpose_folder(tmp_path / "front", *truth["front"], frame_numbers=np.arange(10) + 5)
    (tmp_path / "notes.txt").write_text("ignored")
    kp = load_detections(tmp_path, rig_order)
    assert kp.camera_names == tuple(rig_order) and kp.n_frames == 10
    assert frame_ids(kp).tolist() == list(range(5, 15)) and kp.settings["frame_mapping"] == "contiguous"
    for c, name in enumerate(rig_order):
        _assert_round_trip(kp.uv[c], kp.confidence[c], *truth[name])
    assert {v["format"] for v in kp.settings["cameras"].values()} == {"coco", "openpose"}
    assert load_detections(tmp_path).camera_names == ("back", "front", "side")
    # A rig object is accepted for its names.
    for c, name in enumerate(("cam0", "cam1", "cam2")):
        (tmp_path / "rig").mkdir(exist_ok=True)
        write_coco_json(tmp_path / "rig" / f"{name}.json", *truth[rig_order[c]])
    assert load_detections(tmp_path / "rig", CameraRig.default(3)).camera_names == ("cam0", "cam1", "cam2")


def test_frames_missing_in_one_camera_are_invisible_there(tmp_path):
    rng = np.random.default_rng(6)
    a, b = _joints(rng, 10), _joints(rng, 6)
    write_coco_json(tmp_path / "a.json", *a, image_ids=np.arange(10))
    write_coco_json(tmp_path / "b.json", *b, image_ids=[0, 1, 2, 3, 8, 9])
    kp = load_detections(tmp_path, ["a", "b"])
    assert kp.n_frames == 10
    assert not kp.visible[1, 4:8].any() and np.isnan(kp.uv[1, 4:8]).all()
    _assert_round_trip(kp.uv[1, [0, 1, 2, 3, 8, 9]], kp.confidence[1, [0, 1, 2, 3, 8, 9]], *b)
    _assert_round_trip(kp.uv[0], kp.confidence[0], *a)


def test_sparse_huge_image_ids_are_mapped_without_allocating_the_range(tmp_path):
    rng = np.random.default_rng(7)
    uv, visible, conf = _joints(rng, 2)
    path = write_coco_json(tmp_path / "sparse.json", uv, visible, conf, image_ids=[10**12, 0])
    tracemalloc.start()
    try:
        kp = load_detections(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 5e6, peak
    assert kp.n_frames == 2 and kp.settings["frame_mapping"] == "ids"
    assert frame_ids(kp).tolist() == [0, 10**12]
    _assert_round_trip(kp.uv[0], kp.confidence[0], uv[::-1], visible[::-1], conf[::-1])
    with pytest.raises(ValueError, match=r"sparse\.json: image ids 0 to 1000000000000 span .* max_frames"):
        load_detections(path, frames="contiguous")
    # A saved result keeps the ids.
    assert frame_ids(Keypoints2D.load(kp.save(tmp_path / "kp.npz"))).tolist() == [0, 10**12]
    # Small gaps keep the frame rate by default; "ids" drops them on request.
    write_coco_json(tmp_path / "gaps.json", *_joints(rng, 3), image_ids=[0, 5, 9])
    assert load_detections(tmp_path / "gaps.json").n_frames == 10
    assert load_detections(tmp_path / "gaps.json", frames="ids").n_frames == 3


def test_npz_detections_are_reordered_to_the_rig(tmp_path):
    rng = np.random.default_rng(8)
    uv = rng.uniform(0, 100, (2, 4, 15, 2))
    conf = rng.uniform(0.2, 1.0, (2, 4, 15))
    kp = Keypoints2D(uv, np.ones((2, 4, 15), bool), conf, {"source": "x"}, ["a", "b"])
    path = kp.save(tmp_path / "kp.npz")
    back = load_detections(path, ["b", "a"])
    assert back.camera_names == ("b", "a")
    np.testing.assert_array_equal(back.uv, uv[::-1])
    assert back.settings["source"] == "x" and back.settings["loaded_from"] == str(path)
    assert load_detections(path, min_confidence=0.5).visible.sum() == (conf > 0.5).sum()
    mismatch = r"kp\.npz: the cameras .* \['a', 'b'\] do not match the rig's cameras \['a', 'c'\]"
    with pytest.raises(ValueError, match=mismatch):
        load_detections(path, ["a", "c"])
    Keypoints2D(uv, np.ones((2, 4, 15), bool), conf * 2).save(tmp_path / "loud.npz")
    with pytest.raises(ValueError, match=r"loud\.npz: array 'confidence': .* outside \[0, 1\]"):
        load_detections(tmp_path / "loud.npz")
    with pytest.raises(ValueError, match=r"loud\.npz: 2 cameras \(no camera names\), but the rig has 3"):
        load_detections(tmp_path / "loud.npz", ["a", "b", "c"])


# -- bad input --------------------------------------------------------------------------


def test_camera_names_not_matching_the_rig_are_refused_listing_both(tmp_path):
    rng = np.random.default_rng(9)
    for name in ("cam0", "cam1"):
        write_coco_json(tmp_path / f"{name}.json", *_joints(rng, 3))
    listed = (r"the cameras on disk \['cam0', 'cam1'\] do not match the rig's cameras \['cam0', 'cam2'\] "
              r"\(2 against 2; missing: \['cam2'\]; not in the rig: \['cam1'\]\)")
    with pytest.raises(ValueError, match=listed):
        load_detections(tmp_path, ["cam0", "cam2"])
    with pytest.raises(ValueError, match=r"\(2 against 3; missing: \['cam2'\]; not in the rig: none\)"):
        load_detections(tmp_path, ["cam0", "cam1", "cam2"])
    lone = r"cam0\.json: one camera \(the entries have no 'camera' field\), but the rig has 2"
    with pytest.raises(ValueError, match=lone):
        load_detections(tmp_path / "cam0.json", ["cam0", "cam1"])
    (tmp_path / "cam1").mkdir()
    with pytest.raises(ValueError, match=r"camera 'cam1' is both cam1\.json and cam1"):
        load_detections(tmp_path)
    with pytest.raises(ValueError, match="camera_names: expected a sequence"):
        load_detections(tmp_path, "cam0")


def test_bad_files_are_refused_naming_the_file(tmp_path):
    rng = np.random.default_rng(10)
    uv, _, conf = _joints(rng, 2)
    good = write_coco_json(tmp_path / "good.json", uv, np.ones((2, 15), bool), conf)
    entries = json.loads(good.read_text())

    def write(name, data):
        path = tmp_path / name
        path.write_bytes(data if isinstance(data, bytes) else json.dumps(data).encode())
        return path

    with pytest.raises(FileNotFoundError, match="absent.json"):
        load_detections(tmp_path / "absent.json")
    with pytest.raises(ValueError, match=r"binary\.json: not a UTF-8 JSON file"):
        load_detections(write("binary.json", b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR"))
    with pytest.raises(ValueError, match=r"latin\.json: not a UTF-8 JSON file"):
        load_detections(write("latin.json", '[{"camera": "caméra"}]'.encode("latin-1")))
    with pytest.raises(ValueError, match=r"cut\.json: not valid JSON \(line"):
        load_detections(write("cut.json", good.read_bytes()[:100]))
    with pytest.raises(ValueError, match=r"empty\.json: no detections in any camera"):
        load_detections(write("empty.json", []))
    loud = json.loads(json.dumps(entries))
    loud[1]["keypoints"][5 * 3 + 2] = 1.5
    with pytest.raises(ValueError, match=r"loud\.json: \[1\]\.keypoints: confidence 1\.5 of keypoint 5 "
                                         r"\(left_shoulder\) is outside \[0, 1\]"):
        load_detections(write("loud.json", loud))
    assert load_detections(tmp_path / "loud.json", clip_confidence=True).confidence[0, 1, 9] == 1.0
    for bad_id in (float("nan"), float("inf"), 10**30, 2.5):
        item = dict(entries[0], image_id=bad_id)
        with pytest.raises(ValueError, match=r"ids\.json: \[0\]\.image_id: expected an integer frame number"):
            load_detections(write("ids.json", b"[" + json.dumps(item).encode() + b"]"))
    huge = json.dumps(entries).replace(json.dumps(entries[0]["keypoints"][0]), "1" + "0" * 400, 1)
    with pytest.raises(ValueError, match=r"huge\.json: \[0\]\.keypoints: expected numbers"):
        load_detections(write("huge.json", huge.encode()))
    # NaN pixels are not an error: the keypoint is invisible.
    nan = json.loads(json.dumps(entries))
    nan[0]["keypoints"][11 * 3] = float("nan")  # left hip x
    kp = load_detections(write("nan.json", nan))
    assert not kp.visible[0, 0, LHIP] and not kp.visible[0, 0, PELVIS]  # the pelvis needs both hips
    assert kp.visible[0, 0].sum() == 13 and kp.visible[0, 1].all()
    # Folders.
    (tmp_path / "none").mkdir()
    with pytest.raises(ValueError, match=r"none: empty folder"):
        load_detections(tmp_path / "none")
    (tmp_path / "rig" / "cam0").mkdir(parents=True)
    with pytest.raises(ValueError, match=r"cam0: no OpenPose \*_keypoints\.json files"):
        load_detections(tmp_path / "rig")


def test_bad_openpose_folders_are_refused_naming_the_file(tmp_path):
    def frame(folder, name, people):
        folder.mkdir(exist_ok=True)
        (folder / name).write_text(json.dumps({"version": 1.3, "people": people}))

    person25 = {"pose_keypoints_2d": _triples(_PERSON)}
    frame(tmp_path / "a", "v_000000000000_keypoints.json", [person25])
    frame(tmp_path / "a", "v_000000000001_keypoints.json", [{"pose_keypoints_2d": _triples({}, 18)}])
    mixed = (r"v_000000000001_keypoints\.json: people\[0\]\.pose_keypoints_2d: 18 keypoints "
             r"\(COCO_18\), but the folder's layout is BODY_25")
    with pytest.raises(ValueError, match=mixed):
        read_openpose_folder(tmp_path / "a")
    frame(tmp_path / "b", "v_000000000000_keypoints.json", [{"pose_keypoints_2d": [1.0] * 45}])
    count = r"people\[0\]\.pose_keypoints_2d: expected 75 \(BODY_25\) or 54 \(COCO_18\) numbers, got 45"
    with pytest.raises(ValueError, match=count):
        read_openpose_folder(tmp_path / "b")
    frame(tmp_path / "c", "x_000000000003_keypoints.json", [person25])
    frame(tmp_path / "c", "y_3_keypoints.json", [person25])
    with pytest.raises(ValueError, match=r"have the same frame number 3"):
        read_openpose_folder(tmp_path / "c")
    frame(tmp_path / "d", "frame_keypoints.json", [person25])
    with pytest.raises(ValueError, match=r"frame_keypoints\.json: no frame number in the file name"):
        read_openpose_folder(tmp_path / "d")
    loud = _triples(_PERSON)
    loud[3 * 4 + 2] = -0.5
    frame(tmp_path / "e", "v_000000000000_keypoints.json", [{"pose_keypoints_2d": loud}])
    with pytest.raises(ValueError, match=r"v_000000000000_keypoints\.json: people\[0\]\.pose_keypoints_2d: confidence "
                                         r"-0\.5 of keypoint 4 \(RWrist\) is outside \[0, 1\]"):
        load_detections(tmp_path / "e")
    frame(tmp_path / "f", "v_000000000000_keypoints.json", [person25])
    frame(tmp_path / "f", "v_900000000000_keypoints.json", [person25])
    span = r"f: frame numbers 0 \(v_000000000000_keypoints\.json\) to 900000000000 .* max_frames"
    with pytest.raises(ValueError, match=span):
        load_detections(tmp_path / "f")
    (tmp_path / "g").mkdir()
    (tmp_path / "g" / "v_000000000000_keypoints.json").write_bytes(b"\xff\xfe{\x00")
    with pytest.raises(ValueError, match=r"v_000000000000_keypoints\.json: not a UTF-8 JSON file"):
        load_detections(tmp_path / "g")


# -- damaged files ----------------------------------------------------------------------

def _valid_file() -> bytes:
    """A small valid COCO results file: two cameras (the camera field), two frames each."""
    rng = np.random.default_rng(11)
    entries = [
        {"image_id": t, "category_id": 1, "camera": cam, "score": 0.9,
         "keypoints": np.round(rng.uniform(0, 1, 51), 3).tolist()}
        for t in (0, 1) for cam in ("cam0", "cam1")
    ]
    return json.dumps(entries).encode()


_VALID = _valid_file()


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    cut=st.integers(0, len(_VALID)),
    flips=st.lists(st.tuples(st.integers(0, len(_VALID) - 1), st.integers(1, 255)), max_size=3),
    with_rig=st.booleans(),
)
def test_damaged_coco_files_give_a_result_or_a_value_error_naming_the_file(cut, flips, with_rig):
    data = bytearray(_VALID)
    for pos, xor in flips:
        data[pos] ^= xor
    data = bytes(data[:cut]) if cut < len(data) else bytes(data)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "damaged.json"
        path.write_bytes(data)
        try:
            kp = load_detections(path, ["cam0", "cam1"] if with_rig else None)
        except ValueError as exc:
            assert str(path) in str(exc)
        else:
            assert isinstance(kp, Keypoints2D) and kp.n_joints == 15
            assert kp.n_frames <= 10_000
            assert np.all((kp.confidence >= 0) & (kp.confidence <= 1))
