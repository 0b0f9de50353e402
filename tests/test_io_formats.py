"""Sequence validation, BVH, Human3.6M CDF, npz, resampling, dispatch and conversion."""
from __future__ import annotations

import os
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from priors.manifold import normalize
from tracker import body
from tracker.data.io import (Sequence, convert, describe, load_bvh, load_h36m, load_npz, load_sequence,
                        read_bvh, resample, save_npz, write_bvh)
from tracker.data.io import h36m

DATA = Path(os.environ.get("KINETRACK_DATA") or
            Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "mocap").resolve()
needs_data = pytest.mark.skipif(not (DATA / "index.csv").is_file(),
                                reason=f"shared mocap corpus not found at {DATA}")
LENGTHS = np.array([0.1, 0.45, 0.42, 0.1, 0.45, 0.42, 0.5, 0.25, 0.18, 0.3, 0.27, 0.18, 0.3, 0.27])


def synthetic(rng, T=40, fps=30.0, spread=0.5) -> Sequence:
    """Random poses near the rest pose, constant bone lengths, random root motion."""
    m = body.pose_manifold()
    base = np.broadcast_to(m.reference, (T, body.N_BONES, 3))
    dirs = m.exp(spread * rng.normal(size=(T, m.dim)), base)
    rot = Rotation.random(T, random_state=int(rng.integers(1 << 31))).as_matrix()
    trans = rng.normal(size=(T, 3))
    return Sequence(body.compose(rot, trans, dirs, LENGTHS), fps, subject="syn", action="random",
                    name="syn", source="synthetic")


@pytest.fixture(autouse=True)
def no_cache(monkeypatch):
    monkeypatch.setenv("KINETRACK_CACHE", "off")


# --------------------------------------------------------------------------- Sequence


def test_sequence_validation_names_the_source_and_frame():
    p = synthetic(np.random.default_rng(0)).positions
    bad = p.copy()
    bad[3, 7, 1] = np.nan
    with pytest.raises(ValueError, match=r"walk\.amc: frame 3 has NaN"):
        Sequence(bad, 30, source="walk.amc")
    bad[3, 7, 1] = np.inf
    with pytest.raises(ValueError, match=r"frame 3"):
        Sequence(bad, 30, source="walk.amc")
    bad = p.copy()
    bad[5, body.JOINT_INDEX["lelbow"]] = bad[5, body.JOINT_INDEX["lshoulder"]]
    with pytest.raises(ValueError, match=r"walk\.amc: frame 5: bone 'lupperarm' has zero length"):
        Sequence(bad, 30, source="walk.amc")
    with pytest.raises(ValueError, match=r"shape \(T, 15, 3\)"):
        Sequence(p[:, :14], 30, source="x")
    with pytest.raises(ValueError, match="empty"):
        Sequence(p[:0], 30, source="x")
    for fps in (0, -1, np.nan, "fast"):
        with pytest.raises(ValueError, match="fps"):
            Sequence(p, fps, source="x")


def test_sequence_puts_the_pelvis_at_the_hip_centre_and_reports_its_length():
    p = synthetic(np.random.default_rng(1), T=12, fps=24).positions.copy()
    p[:, 0] += 0.05
    s = Sequence(p, 24)
    np.testing.assert_allclose(s.positions[:, 0], body.hip_centre(p), atol=1e-15)
    assert s.n_frames == 12 and s.duration == pytest.approx(0.5)
    np.testing.assert_allclose(s.times, np.arange(12) / 24)


def test_describe_reports_lengths_and_the_manifold():
    s = synthetic(np.random.default_rng(2), T=30, fps=60)
    d = describe(s)
    assert (d["frames"], d["fps"], d["duration"]) == (30, 60.0, 0.5)
    assert d["manifold_dim"] == body.pose_manifold().dim == 23
    assert list(d["bone_lengths"]) == list(body.BONES)
    np.testing.assert_allclose(list(d["bone_lengths"].values()), LENGTHS, atol=1e-12)
    assert max(d["bone_length_range"].values()) < 1e-12


# --------------------------------------------------------------------------- npz


def test_npz_round_trip(tmp_path):
    s = synthetic(np.random.default_rng(3))
    s.issues, s.meta = "held frames 3-4", {"skeleton": "x.asf", "first_frame": 1}
    p = save_npz(s, tmp_path / "s.data")  # the name is kept as given
    assert p == tmp_path / "s.data" and p.is_file()
    r = load_npz(p)
    np.testing.assert_array_equal(r.positions, s.positions)
    assert (r.fps, r.subject, r.action, r.name, r.issues) == (s.fps, s.subject, s.action,
                                                              s.name, s.issues)
    assert r.meta["skeleton"] == "x.asf" and r.meta["converted_from"] == "synthetic"
    assert load_npz(p, fps=10).fps == 10


def test_bad_npz_files_are_refused(tmp_path):
    p = tmp_path / "x.npz"
    np.savez(p, positions=np.zeros((2, 15, 3)))
    with pytest.raises(ValueError, match=r"x\.npz: not a kinetrack sequence \(missing fps, metadata"):
        load_npz(p)
    np.savez(p, positions=np.zeros((2, 15, 3)), fps=30.0, metadata=np.array("{oops"))
    with pytest.raises(ValueError, match="not JSON"):
        load_npz(p)
    s = synthetic(np.random.default_rng(4))
    save_npz(s, p)
    with np.load(p) as z:
        meta = str(z["metadata"]).replace('"lwrist"', '"lhand"')
        np.savez(p, positions=z["positions"], fps=z["fps"], metadata=np.array(meta))
    with pytest.raises(ValueError, match="joints"):
        load_npz(p)
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="junk.npz"):
        load_npz(tmp_path / "junk.npz")
    s.meta = {"obj": object()}
    with pytest.raises(ValueError, match="JSON"):
        save_npz(s, tmp_path / "y.npz")


# --------------------------------------------------------------------------- BVH


def test_bvh_write_read_round_trip(tmp_path):
    s = synthetic(np.random.default_rng(5), T=50, fps=120, spread=0.8)
    err = write_bvh(s, tmp_path / "s.bvh")
    assert err < 1e-12
    r = load_bvh(tmp_path / "s.bvh")
    np.testing.assert_allclose(r.positions, s.positions, atol=1e-6)
    assert np.abs(r.positions - s.positions).max() < 1e-7
    assert r.fps == 120.0 and r.meta["scale"] == 0.01 and r.n_frames == 50
    m = read_bvh(tmp_path / "s.bvh")
    assert m.names[0] == "pelvis" and m.values.shape == (50, 6 + 3 * 17)


def test_bvh_round_trip_near_singular_directions(tmp_path):
    # bones pointing (almost) opposite to their rest direction, and a frame at gimbal lock
    rng = np.random.default_rng(6)
    s = synthetic(rng, T=6)
    R, t, d, L = body.decompose(s.positions)
    d[:, body.BONE_INDEX["lthigh"]] = -body.REST_DIRECTIONS[body.BONE_INDEX["lthigh"]]
    d[1, body.BONE_INDEX["lforearm"]] = normalize(-body.REST_DIRECTIONS[10] + 1e-9)
    R[2] = Rotation.from_euler("YXZ", [30, 90, 10], degrees=True).as_matrix()
    s = Sequence(body.compose(R, t, d, L), 30)
    write_bvh(s, tmp_path / "s.bvh")
    np.testing.assert_allclose(load_bvh(tmp_path / "s.bvh").positions, s.positions, atol=1e-6)


@needs_data
def test_bvh_of_a_real_recording_keeps_directions_and_median_lengths(tmp_path):
    s = load_sequence(DATA / "cmu_131" / "131_03.amc")
    err = write_bvh(s, tmp_path / "r.bvh")
    r = load_bvh(tmp_path / "r.bvh")
    a, b = body.decompose(s.positions), body.decompose(r.positions)
    np.testing.assert_allclose(b.directions, a.directions, atol=1e-7)
    np.testing.assert_allclose(b.rotation, a.rotation, atol=1e-7)
    np.testing.assert_allclose(b.lengths, np.broadcast_to(body.subject_lengths(a.lengths),
                                                          b.lengths.shape), atol=1e-7)
    actual = np.linalg.norm(r.positions - s.positions, axis=-1).max()
    assert err == pytest.approx(actual, abs=1e-6)
    assert err < 0.06  # the spine's length varies by a few cm over the recording


CGSPEED = [  # name, parent, offset (Acclaim units); cgspeed/CMU-style names
    ("Hips", None, (0, 0, 0)),
    ("LHipJoint", "Hips", (0, 0, 0)), ("LeftUpLeg", "LHipJoint", (1.36, -1.79, 0.78)),
    ("LeftLeg", "LeftUpLeg", (2.49, -6.85, 0)), ("LeftFoot", "LeftLeg", (2.37, -6.5, 0)),
    ("RHipJoint", "Hips", (0, 0, 0)), ("RightUpLeg", "RHipJoint", (-1.31, -1.82, 0.79)),
    ("RightLeg", "RightUpLeg", (-2.47, -6.77, 0)), ("RightFoot", "RightLeg", (-2.39, -6.57, 0)),
    ("LowerBack", "Hips", (0, 0, 0)), ("Spine", "LowerBack", (0.03, 2.06, -0.01)),
    ("Spine1", "Spine", (0.06, 2.07, 0.02)), ("Neck", "Spine1", (0.02, 1.95, 0.02)),
    ("Neck1", "Neck", (0.03, 1.59, 0.06)), ("Head", "Neck1", (-0.04, 1.61, -0.01)),
    ("LeftShoulder", "Spine1", (0.02, 1.95, 0.02)), ("LeftArm", "LeftShoulder", (3.35, 0, 0)),
    ("LeftForeArm", "LeftArm", (5.13, 0, 0)), ("LeftHand", "LeftForeArm", (3.6, 0, 0)),
    ("RightShoulder", "Spine1", (0.02, 1.95, 0.02)), ("RightArm", "RightShoulder", (-3.3, 0, 0)),
    ("RightForeArm", "RightArm", (-5.3, 0, 0)), ("RightHand", "RightForeArm", (-3.5, 0, 0)),
]

N_CGSPEED = 6 + 3 * (len(CGSPEED) - 1)  # channels: root 6, every other joint 3


def bvh_text(joints, values, frame_time=1 / 120, order="Zrotation Yrotation Xrotation") -> str:
    kids: dict[str | None, list] = {}
    for j in joints:
        kids.setdefault(j[1], []).append(j)
    out = ["HIERARCHY"]

    def emit(j, depth):
        ind = "\t" * depth
        out.append(f"{ind}{'ROOT' if depth == 0 else 'JOINT'} {j[0]}")
        out.append(ind + "{")
        out.append(f"{ind}\tOFFSET " + " ".join(f"{v:.6f}" for v in j[2]))
        ch = "6 Xposition Yposition Zposition" if depth == 0 else "3"
        out.append(f"{ind}\tCHANNELS {ch} {order}")
        for k in kids.get(j[0], []):
            emit(k, depth + 1)
        if not kids.get(j[0]):
            out.extend([f"{ind}\tEnd Site", ind + "\t{", f"{ind}\t\tOFFSET 0 1 0", ind + "\t}"])
        out.append(ind + "}")

    emit(joints[0], 0)
    out += ["MOTION", f"Frames: {len(values)}", f"Frame Time: {frame_time:.7f}"]
    out += [" ".join(f"{v:.6f}" for v in row) for row in values]
    return "\n".join(out) + "\n"


def reference_bvh_fk(joints, values):
    """Per-frame BVH kinematics with scipy: intrinsic ZYX rotations, offsets in parent frames."""
    T = len(values)
    out = np.zeros((T, len(joints), 3))
    idx = {j[0]: i for i, j in enumerate(joints)}
    for t in range(T):
        G = {}
        col = 0
        for i, (name, parent, off) in enumerate(joints):
            if parent is None:
                pos, col = np.array(values[t][:3]), 3
                Gp, base = np.eye(3), np.zeros(3)
            else:
                Gp, base = G[parent], out[t, idx[parent]]
                pos = Gp @ np.array(off)
            r = Rotation.from_euler("ZYX", values[t][col:col + 3], degrees=True).as_matrix()
            col += 3
            G[name] = Gp @ r
            out[t, i] = base + pos
    return out


def test_generic_bvh_full_kinematics_and_cgspeed_names(tmp_path):
    rng = np.random.default_rng(7)
    T = 5
    values = np.concatenate([rng.normal(size=(T, 3)) * 10, rng.normal(size=(T, 3 * len(CGSPEED))) * 40],
                            axis=1)
    (tmp_path / "c.bvh").write_text(bvh_text(CGSPEED, values))
    m = read_bvh(tmp_path / "c.bvh")
    assert len(m.names) == len(CGSPEED) + 5 and m.end_site.sum() == 5  # end sites kept
    full = m.positions()[:, ~m.end_site]
    # the text holds the values to 6 decimals; the reference reads them back the same way
    np.testing.assert_allclose(full, reference_bvh_fk(CGSPEED, np.round(values, 6)), atol=1e-9)
    s = load_bvh(tmp_path / "c.bvh")
    assert s.meta["scale"] == pytest.approx(0.0254 / 0.45)   # leg length says Acclaim units
    assert s.fps == 120.0   # 0.0083333 s
    row = {n: i for i, n in enumerate(m.names)}
    for joint, name in [("lhip", "LeftUpLeg"), ("lknee", "LeftLeg"), ("neck", "Neck"),
                        ("head", "Head"), ("lshoulder", "LeftArm"), ("rwrist", "RightHand")]:
        np.testing.assert_allclose(s.positions[:, body.JOINT_INDEX[joint]],
                                   m.positions(s.meta["scale"])[:, row[name]], atol=1e-12)
    assert load_bvh(tmp_path / "c.bvh", fps=60, scale=0.01).fps == 60


def test_bvh_position_channels_replace_the_offset(tmp_path):
    joints = [("Hips", None, (5, 5, 5)), ("Spine", "Hips", (0, 10, 0))]
    text = bvh_text(joints, np.zeros((1, 9))).replace(
        "\tCHANNELS 3 Zrotation", "\tCHANNELS 6 Xposition Yposition Zposition Zrotation")
    text = text.replace("0.000000 0.000000 0.000000 0.000000 0.000000 0.000000 0.000000 0.000000 "
                        "0.000000", "1 2 3 0 0 0 0 20 0 0 0 0")
    (tmp_path / "p.bvh").write_text(text)
    np.testing.assert_allclose(read_bvh(tmp_path / "p.bvh").positions()[0, :2],
                               [[1, 2, 3], [1, 22, 3]])


def _bad(tmp_path, text, name="bad.bvh"):
    (tmp_path / name).write_text(text)
    return tmp_path / name


def test_bvh_channel_count_mismatch_names_the_line(tmp_path):
    values = np.zeros((4, N_CGSPEED))
    text = bvh_text(CGSPEED, values)
    lines = text.splitlines()
    first = lines.index("MOTION") + 3
    lines[first + 2] += " 0.5"
    p = _bad(tmp_path, "\n".join(lines))
    with pytest.raises(ValueError, match=rf"bad\.bvh:{first + 3}: {values.shape[1] + 1} values on a "
                                         rf"frame line, the hierarchy has {values.shape[1]} channels"):
        read_bvh(p)
    lines[first + 2] = lines[first + 2].rsplit(" ", 2)[0]
    with pytest.raises(ValueError, match=rf"bad\.bvh:{first + 3}: {values.shape[1] - 1} values"):
        read_bvh(_bad(tmp_path, "\n".join(lines)))


def test_other_bvh_errors(tmp_path):
    values = np.zeros((3, N_CGSPEED))
    text = bvh_text(CGSPEED, values)
    with pytest.raises(ValueError, match=r"'Frames: 4' but the file has 3 frame lines"):
        read_bvh(_bad(tmp_path, text.replace("Frames: 3", "Frames: 4")))
    lines = text.splitlines()
    k = lines.index("MOTION") + 4
    lines[k] = lines[k].replace("0.000000", "zero", 1)
    with pytest.raises(ValueError, match=rf"bad\.bvh:{k + 1}: non-numeric value 'zero'"):
        read_bvh(_bad(tmp_path, "\n".join(lines)))
    broken = text.replace("\tOFFSET 1.360000", "\tOFFSET x", 1)
    line = next(i for i, l in enumerate(broken.splitlines(), 1) if "OFFSET x" in l)
    with pytest.raises(ValueError, match=rf"bad\.bvh:{line}: OFFSET must be a number"):
        read_bvh(_bad(tmp_path, broken))
    with pytest.raises(ValueError, match="no MOTION section"):
        read_bvh(_bad(tmp_path, text.split("MOTION")[0]))
    with pytest.raises(ValueError, match="unknown channel 'xscale'"):
        read_bvh(_bad(tmp_path, text.replace("Zrotation", "Xscale", 1)))


def test_unmapped_or_unit_less_bvh_needs_help(tmp_path):
    joints = [("Root", None, (0, 0, 0)), ("A", "Root", (0, 1, 0)), ("B", "A", (0, 1, 0))]
    p = _bad(tmp_path, bvh_text(joints, np.zeros((2, 12))), "odd.bvh")
    with pytest.raises(ValueError, match=r"odd\.bvh: no BVH joint for lhip, lknee.*positions\(\)"):
        load_bvh(p)
    assert read_bvh(p).positions().shape == (2, 4, 3)
    giant = [(n, par, tuple(1e4 * np.asarray(o))) for n, par, o in CGSPEED]
    p = _bad(tmp_path, bvh_text(giant, np.zeros((1, N_CGSPEED))), "giant.bvh")
    with pytest.raises(ValueError, match="cannot tell the length unit.*scale="):
        load_bvh(p)
    assert load_bvh(p, scale=1e-5).n_frames == 1


# --------------------------------------------------------------------------- Human3.6M


def write_pose_cdf(path: Path, pose_zup_mm: np.ndarray) -> None:
    pytest.importorskip("cdflib")
    from cdflib.cdfwrite import CDF
    T = pose_zup_mm.shape[0]
    flat = pose_zup_mm.reshape(1, T, -1)   # the layout of the Human3.6M files: (1, T, 96)
    cdf = CDF(str(path), cdf_spec={"Majority": "row_major"}, delete=True)
    cdf.write_var({"Variable": "Pose", "Data_Type": CDF.CDF_DOUBLE, "Num_Elements": 1,
                   "Rec_Vary": True, "Dim_Sizes": list(flat.shape[1:])}, var_data=flat)
    cdf.close()


def test_h36m_cdf_written_by_the_test(tmp_path):
    rng = np.random.default_rng(8)
    s = synthetic(rng, T=7)
    full = rng.normal(size=(7, 32, 3))  # joints the body model does not use stay random
    for joint, j in h36m.H36M_JOINTS.items():
        full[:, j] = s.positions[:, body.JOINT_INDEX[joint]]
    zup_mm = np.stack([full[..., 0], -full[..., 2], full[..., 1]], axis=-1) * 1000.0
    d = tmp_path / "S9" / "MyPoseFeatures" / "D3_Positions"
    d.mkdir(parents=True)
    write_pose_cdf(d / "Walking 1.cdf", zup_mm)
    r = load_sequence(d / "Walking 1.cdf")
    np.testing.assert_allclose(r.positions, s.positions, atol=1e-9)
    assert (r.fps, r.subject, r.action, r.n_frames) == (50.0, "S9", "Walking 1", 7)
    # a person standing on the floor of the file (Z up, millimetres) stands up in Y
    stand = np.zeros((1, 32, 3))
    for joint, j in h36m.H36M_JOINTS.items():
        side = {"l": -150.0, "r": 150.0}.get(joint[0], 0.0)
        height = {"hip": 900, "knee": 500, "ankle": 80, "neck": 1450, "head": 1600,
                  "shoulder": 1400, "elbow": 1100, "wrist": 850}[joint.lstrip("lr")]
        stand[0, j] = [side, 0.0, height]
    write_pose_cdf(tmp_path / "stand.cdf", stand)
    up = load_h36m(tmp_path / "stand.cdf").positions[0]
    np.testing.assert_allclose(up[:, 1], [0.9, 0.9, 0.5, 0.08, 0.9, 0.5, 0.08, 1.45, 1.6,
                                          1.4, 1.1, 0.85, 1.4, 1.1, 0.85])


def test_h36m_errors(tmp_path, monkeypatch):
    pytest.importorskip("cdflib")
    from cdflib.cdfwrite import CDF
    cdf = CDF(str(tmp_path / "other.cdf"), delete=True)
    cdf.write_var({"Variable": "Angles", "Data_Type": CDF.CDF_DOUBLE, "Num_Elements": 1,
                   "Rec_Vary": True, "Dim_Sizes": [3]}, var_data=np.zeros((2, 3)))
    cdf.close()
    with pytest.raises(ValueError, match=r"other\.cdf: no 'Pose' variable \(found Angles\)"):
        load_h36m(tmp_path / "other.cdf")
    write_pose_cdf(tmp_path / "short.cdf", np.zeros((2, 32, 3)).reshape(2, 32, 3)[:, :31])
    with pytest.raises(ValueError, match=r"short\.cdf: 'Pose' has shape"):
        load_h36m(tmp_path / "short.cdf")
    monkeypatch.setitem(sys.modules, "cdflib", None)
    with pytest.raises(ImportError, match=r"pip install 'kinetrack\[h36m\]'"):
        load_h36m(tmp_path / "short.cdf")


# --------------------------------------------------------------------------- resampling


def test_resampling_to_a_divisor_rate_keeps_recorded_frames():
    s = synthetic(np.random.default_rng(9), T=41, fps=120)
    r = resample(s, 30)
    assert r.fps == 30 and r.n_frames == 11 and r.meta["resampled_from"] == 120
    np.testing.assert_allclose(r.positions, s.positions[::4], atol=1e-12)
    same = resample(s, 120)
    np.testing.assert_allclose(same.positions, s.positions, atol=1e-12)


def test_resampling_follows_geodesics_exactly():
    # a body turning at a constant rate about the vertical, moving at constant speed, with a
    # forearm swinging at a constant rate on a great circle: slerp/lerp reproduce it exactly
    T, fps = 9, 10.0
    time = np.arange(T) / fps
    m = body.pose_manifold()
    dirs = np.broadcast_to(m.reference, (T, body.N_BONES, 3)).copy()
    b = body.BONE_INDEX["lforearm"]
    ang = 0.3 + 2.0 * time
    dirs[:, b] = np.stack([np.sin(ang), -np.cos(ang), 0 * ang], axis=-1)
    rot = Rotation.from_rotvec(np.outer(1.5 * time, [0, 1, 0])).as_matrix()
    trans = np.outer(time, [0.4, 0.0, -0.2]) + [0, 1, 0]

    def at(tt):
        a = 0.3 + 2.0 * tt
        d = np.broadcast_to(m.reference, (len(tt), body.N_BONES, 3)).copy()
        d[:, b] = np.stack([np.sin(a), -np.cos(a), 0 * a], axis=-1)
        r = Rotation.from_rotvec(np.outer(1.5 * tt, [0, 1, 0])).as_matrix()
        return body.compose(r, np.outer(tt, [0.4, 0.0, -0.2]) + [0, 1, 0], d, LENGTHS)

    s = Sequence(body.compose(rot, trans, dirs, LENGTHS), fps)
    r = resample(s, 25.0)
    assert r.n_frames == int((T - 1) * 25 / 10) + 1 == 21
    np.testing.assert_allclose(r.positions, at(np.arange(21) / 25.0), atol=1e-9)


def test_resampling_keeps_lengths_and_manifold_structure():
    s = synthetic(np.random.default_rng(10), T=20, fps=60, spread=0.2)
    r = resample(s, 47)
    dec = body.decompose(r.positions)
    np.testing.assert_allclose(dec.lengths, np.broadcast_to(LENGTHS, dec.lengths.shape), atol=1e-9)
    assert r.n_frames == int(19 * 47 / 60) + 1
    np.testing.assert_allclose(r.positions[0], s.positions[0], atol=1e-12)
    with pytest.raises(ValueError, match="fps"):
        resample(s, 0)
    one = Sequence(s.positions[:1], 60)
    assert resample(one, 30).n_frames == 1


# --------------------------------------------------------------------------- dispatch


def test_load_sequence_dispatch_and_errors(tmp_path):
    s = synthetic(np.random.default_rng(11))
    save_npz(s, tmp_path / "a.npz")
    write_bvh(s, tmp_path / "a.bvh")
    for name in ("a.npz", "a.bvh"):
        np.testing.assert_allclose(load_sequence(tmp_path / name).positions, s.positions, atol=1e-7)
    (tmp_path / "a.c3d").write_bytes(b"")
    with pytest.raises(ValueError, match=r"unsupported file type '\.c3d'"):
        load_sequence(tmp_path / "a.c3d")
    with pytest.raises(FileNotFoundError, match="missing.bvh"):
        load_sequence(tmp_path / "missing.bvh")


def test_convert_between_formats(tmp_path):
    s = synthetic(np.random.default_rng(12))
    save_npz(s, tmp_path / "a.npz")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # constant lengths: nothing to warn about
        assert convert(tmp_path / "a.npz", tmp_path / "b.bvh") == tmp_path / "b.bvh"
    assert convert(tmp_path / "b.bvh", str(tmp_path / "c.npz")) == tmp_path / "c.npz"
    np.testing.assert_allclose(load_npz(tmp_path / "c.npz").positions, s.positions, atol=1e-7)
    with pytest.raises(ValueError, match=r"can write \.npz or \.bvh"):
        convert(tmp_path / "a.npz", tmp_path / "a.csv")
    with pytest.raises(ValueError, match="overwrite the input"):
        convert(tmp_path / "a.npz", tmp_path / "a.npz")


@needs_data
def test_convert_real_amc(tmp_path):
    src = DATA / "cmu_87" / "87_backflip.amc"
    convert(src, tmp_path / "flip.npz")
    s, r = load_sequence(src), load_sequence(tmp_path / "flip.npz")
    np.testing.assert_array_equal(r.positions, s.positions)
    assert (r.fps, r.subject, r.name) == (60.0, "cmu_87", "87_backflip")
    assert r.meta["converted_from"] == str(src)
    with pytest.warns(UserWarning, match=r"median length, which moves joints by up to \d"):
        convert(src, tmp_path / "flip.bvh")
    np.testing.assert_allclose(body.decompose(load_sequence(tmp_path / "flip.bvh").positions)
                               .directions, body.decompose(s.positions).directions, atol=1e-7)
