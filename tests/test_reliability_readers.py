"""Property tests of the readers: damaged files give a valid result or a clear error.

Every reader of a user's file (ASF/AMC, BVH, COCO JSON, OpenPose folders, rig files in
JSON / TOML / OpenCV YAML and XML, keypoint ``.npz``) is fed valid files made by the
project's own writers (or small fixtures, and a slice of a real CMU recording when the
shared corpus is present) after random damage: truncation, byte flips, and huge or
non-finite numbers inserted or put in place of a number.  The reader must return a valid
result or raise ``ValueError`` (``FileNotFoundError``) whose message names the file; any
other exception, and any warning (overflow shows up as a ``RuntimeWarning``), fails.
"""
from __future__ import annotations

import json
import os
import re
import tempfile
import warnings
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from observations.camera import Camera, CameraRig
from observations.coco import MAX_PIXELS, read_coco_cameras, write_coco_json
from observations.detections import load_detections
from observations.keypoints import Keypoints2D
from observations.openpose import read_openpose_folder, write_openpose_folder
from tracker.data.io import TruncatedFrameWarning, load_amc, load_bvh, read_asf, write_bvh
from tracker.data.io.sequence import MAX_POSITION_M

DATA = Path(os.environ.get("KINETRACK_DATA") or
            Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "mocap").resolve()

EXAMPLES = 300
SETTINGS = settings(max_examples=EXAMPLES, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

#: What may be put into a file: huge, tiny, non-finite and over-long numbers.
HUGE = [b"1e308", b"-1e308", b"1e999", b"-1e999", b"inf", b"-inf", b"nan", b"NaN", b"Infinity",
        b"-Infinity", b"1.7976931348623157e308", b"5e-324", b"9" * 25, b"1" + b"0" * 400,
        b"9" * 5000, b"-0", b"1e6", b"123456789012345678901234567890", b".inf", b"0x7fffffff"]
_NUMBER = re.compile(rb"-?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?")


@st.composite
def damaged(draw, valid: bytes) -> bytes:
    """``valid`` after up to four random edits: cuts, byte flips, insertions and
    replacements of a number by one of :data:`HUGE`."""
    data = bytearray(valid)
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(["cut", "flip", "insert", "replace", "replace"]))
        if kind == "cut":
            del data[draw(st.integers(0, len(data))):]
        elif kind == "flip" and data:
            data[draw(st.integers(0, len(data) - 1))] ^= draw(st.integers(1, 255))
        elif kind == "insert":
            at = draw(st.integers(0, len(data)))
            data[at:at] = draw(st.sampled_from(HUGE))
        elif kind == "replace":
            numbers = list(_NUMBER.finditer(bytes(data)))
            if numbers:
                m = numbers[draw(st.integers(0, len(numbers) - 1))]
                data[m.start():m.end()] = draw(st.sampled_from(HUGE))
    return bytes(data)


@contextmanager
def strict():
    """Warnings are errors (overflow, division by zero and invalid values appear as a
    RuntimeWarning; underflow to zero is no error), except the documented warning about a
    dropped truncated last AMC frame."""
    with warnings.catch_warnings(), np.errstate(over="warn", divide="warn", invalid="warn", under="ignore"):
        warnings.simplefilter("error")
        warnings.simplefilter("ignore", TruncatedFrameWarning)
        yield


def outcome(read, *named: Path):
    """``read()``'s result, or None after a ValueError / FileNotFoundError naming one of
    ``named``; any other exception propagates (and fails the test)."""
    with strict():
        try:
            return read()
        except (ValueError, FileNotFoundError) as exc:
            text = str(exc)
            assert any(str(p) in text for p in named), f"the message does not name the file: {text}"
            assert "\n" not in text.strip(), f"a message of several lines: {text!r}"
            return None


@contextmanager
def folder():
    with tempfile.TemporaryDirectory() as tmp:
        yield Path(tmp)


# -------------------------------------------------------------------------- ASF / AMC

# name, parent, direction, length, dofs (the landmark bones of the body model)
_BONES = [
    ("lhipjoint", "root", "1 -1 0.3", 2.0, ""), ("lfemur", "lhipjoint", "0.34 -0.94 0", 7.0, "rx ry rz"),
    ("ltibia", "lfemur", "0.34 -0.94 0", 7.0, "rx"), ("rhipjoint", "root", "-1 -1 0.3", 2.0, ""),
    ("rfemur", "rhipjoint", "-0.34 -0.94 0", 7.0, "rx ry rz"), ("rtibia", "rfemur", "-0.34 -0.94 0", 7.0, "rx"),
    ("lowerback", "root", "0 1 0", 3.0, "rx ry rz"), ("thorax", "lowerback", "0 1 0", 5.0, "rx ry rz"),
    ("upperneck", "thorax", "0 1 0", 3.0, "rx ry rz"), ("lclavicle", "thorax", "1 0.2 0", 3.0, "ry rz"),
    ("lhumerus", "lclavicle", "1 0 0", 5.0, "rx ry rz"), ("lradius", "lhumerus", "1 0 0", 4.0, "rx"),
    ("rclavicle", "thorax", "-1 0.2 0", 3.0, "ry rz"), ("rhumerus", "rclavicle", "-1 0 0", 5.0, "rx ry rz"),
    ("rradius", "rhumerus", "-1 0 0", 4.0, "rx"),
]


def _mini_acclaim() -> tuple[bytes, bytes]:
    asf = [":version 1.10", ":name mini", ":units", "  length 0.45", "  angle deg", ":root",
           "   order TX TY TZ RX RY RZ", "   axis XYZ", "   position 0 0 0", "   orientation 0 0 0", ":bonedata"]
    for name, _, d, length, dof in _BONES:
        asf += ["  begin", f"     name {name}", f"     direction {d}", f"     length {length}", "     axis 0 0 20 XYZ"]
        if dof:
            asf += [f"    dof {dof}", "    limits" + " (-180.0 180.0)" * len(dof.split())]
        asf.append("  end")
    kids: dict[str, list[str]] = {}
    for name, parent, *_ in _BONES:
        kids.setdefault(parent, []).append(name)
    asf += [":hierarchy", "  begin"] + [f"    {p} {' '.join(c)}" for p, c in kids.items()] + ["  end", ""]
    rng = np.random.default_rng(0)
    amc = [":FULLY-SPECIFIED", ":DEGREES"]
    for f in (1, 2, 3):
        root = np.r_[rng.normal(size=3) * 10, rng.normal(size=3) * 30]
        amc += [str(f), "root " + " ".join(f"{v:.4f}" for v in root)]
        amc += [f"{name} " + " ".join(f"{v:.4f}" for v in rng.normal(size=len(dof.split())) * 20)
                for name, _, _, _, dof in _BONES if dof]
    return "\n".join(asf).encode(), ("\n".join(amc) + "\n").encode()


def _real_acclaim() -> tuple[bytes, bytes] | None:
    """The ASF of CMU subject 05 and the first three frames of 05_01 (read-only corpus)."""
    asf, amc = DATA / "cmu_05" / "05.asf", DATA / "cmu_05" / "05_01.amc"
    if not (asf.is_file() and amc.is_file()):
        return None
    lines, frames = [], 0
    for line in amc.read_bytes().splitlines():
        if line.strip().isdigit():
            frames += 1
            if frames > 3:
                break
        lines.append(line)
    return asf.read_bytes(), b"\n".join(lines) + b"\n"


ACCLAIM = {"mini": _mini_acclaim(), "cmu_05": _real_acclaim()}


def _load_amc(d: Path, asf: bytes, amc: bytes):
    (d / "s.asf").write_bytes(asf)
    (d / "take.amc").write_bytes(amc)
    seq = outcome(lambda: load_amc(d / "take.amc", fps=30, asf=d / "s.asf", cache=False), d / "s.asf", d / "take.amc")
    if seq is not None:
        assert np.isfinite(seq.positions).all() and np.abs(seq.positions).max() <= MAX_POSITION_M
        assert seq.n_frames >= 1
    return seq


@pytest.mark.parametrize("which", ["mini", "cmu_05"])
def test_the_valid_acclaim_files_read(which):
    if ACCLAIM[which] is None:
        pytest.skip(f"shared mocap corpus not found at {DATA}")
    with folder() as d:
        assert _load_amc(d, *ACCLAIM[which]).n_frames == 3


@pytest.mark.parametrize("which", ["mini", "cmu_05"])
@SETTINGS
@given(data=st.data())
def test_damaged_amc_gives_a_sequence_or_an_error_naming_the_file(which, data):
    if ACCLAIM[which] is None:
        pytest.skip(f"shared mocap corpus not found at {DATA}")
    asf, amc = ACCLAIM[which]
    with folder() as d:
        _load_amc(d, asf, data.draw(damaged(amc)))


@pytest.mark.parametrize("which", ["mini", "cmu_05"])
@SETTINGS
@given(data=st.data())
def test_damaged_asf_gives_a_sequence_or_an_error_naming_a_file(which, data):
    if ACCLAIM[which] is None:
        pytest.skip(f"shared mocap corpus not found at {DATA}")
    asf, amc = ACCLAIM[which]
    with folder() as d:
        (d / "s.asf").write_bytes(data.draw(damaged(asf)))
        outcome(lambda: read_asf(d / "s.asf"), d / "s.asf")
        _load_amc(d, (d / "s.asf").read_bytes(), amc)


# -------------------------------------------------------------------------- BVH


def _sequence(T: int = 3):
    from tracker.data.synthetic import generate, make_subject

    return generate(make_subject(2), "wave", T / 30.0, 30.0, np.random.default_rng(0))


def _bvh_bytes() -> bytes:
    with folder() as d:
        write_bvh(_sequence(), d / "w.bvh")
        return (d / "w.bvh").read_bytes()


BVH = _bvh_bytes()


@SETTINGS
@given(data=st.data())
def test_damaged_bvh_gives_a_sequence_or_an_error_naming_the_file(data):
    with folder() as d:
        path = d / "walk.bvh"
        path.write_bytes(data.draw(damaged(BVH)))
        seq = outcome(lambda: load_bvh(path), path)
        if seq is not None:
            assert np.isfinite(seq.positions).all() and np.abs(seq.positions).max() <= MAX_POSITION_M


# -------------------------------------------------------------------------- detections


def _joints(T: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    return (np.round(rng.uniform(0, 1000, (T, 15, 2)), 2), rng.random((T, 15)) > 0.2,
            np.round(rng.uniform(0.1, 1.0, (T, 15)), 3))


def _coco_bytes(cameras: tuple[str, ...] | None) -> bytes:
    with folder() as d:
        if cameras is None:
            return write_coco_json(d / "c.json", *_joints(2)).read_bytes()
        uv, vis, conf = (np.stack([a, a]) for a in _joints(2))
        return write_coco_json(d / "c.json", uv, vis, conf, camera=list(cameras)).read_bytes()


COCO_ONE, COCO_TWO = _coco_bytes(None), _coco_bytes(("cam0", "cam1"))


def _check_keypoints(kp: Keypoints2D | None) -> None:
    if kp is None:
        return
    assert isinstance(kp, Keypoints2D) and kp.n_joints == 15
    finite = kp.uv[np.isfinite(kp.uv)]
    assert not np.isinf(kp.uv).any() and (np.abs(finite) <= MAX_PIXELS).all()
    if kp.confidence is not None:
        assert np.all((kp.confidence[kp.visible] >= 0) & (kp.confidence[kp.visible] <= 1))


@SETTINGS
@given(data=st.data(), two=st.booleans())
def test_damaged_coco_json_gives_detections_or_an_error_naming_the_file(data, two):
    with folder() as d:
        path = d / "cam0.json"
        path.write_bytes(data.draw(damaged(COCO_TWO if two else COCO_ONE)))
        _check_keypoints(outcome(lambda: load_detections(path), path))
        outcome(lambda: read_coco_cameras(path, clip_confidence=False), path)
        _check_keypoints(outcome(lambda: Keypoints2D.from_coco([path]), path))


def _openpose_files() -> list[tuple[str, bytes]]:
    with folder() as d:
        paths = write_openpose_folder(d / "cam", *_joints(3, 1), frame_numbers=[4, 5, 7])
        return [(p.name, p.read_bytes()) for p in paths]


OPENPOSE = _openpose_files()


@SETTINGS
@given(data=st.data(), which=st.integers(0, len(OPENPOSE) - 1))
def test_damaged_openpose_frame_gives_detections_or_an_error_naming_the_file(data, which):
    with folder() as d:
        cam = d / "cam0"
        cam.mkdir()
        for i, (name, valid) in enumerate(OPENPOSE):
            (cam / name).write_bytes(data.draw(damaged(valid)) if i == which else valid)
        damaged_file = cam / OPENPOSE[which][0]
        _check_keypoints(outcome(lambda: load_detections(cam), damaged_file))
        outcome(lambda: read_openpose_folder(cam, clip_confidence=False), damaged_file)


def _npz_bytes(compressed: bool) -> bytes:
    uv, vis, conf = (a[None] for a in _joints(2, 2))
    kp = Keypoints2D(np.where(vis[..., None], uv, np.nan), vis, conf, {"source": "test"}, ["cam0"])
    with folder() as d:
        if compressed:
            return kp.save(d / "k.npz").read_bytes()
        np.savez(d / "k.npz", uv=kp.uv, visible=kp.visible, confidence=kp.confidence,
                 settings=np.array(json.dumps(kp.settings)), camera_names=np.array(kp.camera_names))
        return (d / "k.npz").read_bytes()


NPZ = {True: _npz_bytes(True), False: _npz_bytes(False)}


@SETTINGS
@given(data=st.data(), compressed=st.booleans())
def test_damaged_keypoints_npz_gives_keypoints_or_an_error_naming_the_file(data, compressed):
    with folder() as d:
        path = d / "kp.npz"
        path.write_bytes(data.draw(damaged(NPZ[compressed])))
        _check_keypoints(outcome(lambda: Keypoints2D.load(path), path))
        _check_keypoints(outcome(lambda: load_detections(path, ["cam0"]), path))


# -------------------------------------------------------------------------- rigs


def _rig_bytes() -> dict[str, bytes]:
    odd = Camera([[1402.5, 0.75, 655.25], [0.0, 1398.125, 351.5], [0.0, 0.0, 1.0]],
                 np.eye(3), [0.125, -1.5, 7.25], [-0.21, 0.087, 1.3e-3, -7.1e-4, -0.011], (1280, 720), "odd")
    rig = CameraRig([CameraRig.default(1)[0], odd])
    with folder() as d:
        return {fmt: rig.save(d / f"rig.{fmt}").read_bytes() for fmt in ("json", "toml", "yaml", "xml")}


RIGS = _rig_bytes()


@pytest.mark.parametrize("fmt", sorted(RIGS))
@SETTINGS
@given(data=st.data())
def test_damaged_rig_gives_a_rig_or_an_error_naming_the_file(fmt, data):
    with folder() as d:
        path = d / f"rig.{fmt}"
        path.write_bytes(data.draw(damaged(RIGS[fmt])))
        rig = outcome(lambda: CameraRig.load(path), path)
        if rig is not None:
            for cam in rig:
                assert np.all(np.isfinite(cam.K)) and np.all(np.isfinite(cam.t)) and np.all(np.isfinite(cam.dist))
            with strict():
                uv = rig.project(np.array([[0.0, 1.0, 0.0], [0.5, 1.5, -0.5]]))
            assert not np.isinf(uv).any()
