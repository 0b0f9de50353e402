"""TrackEstimates and its files (npz, csv, BVH, TRC), and atomic writing (observations.atomic)."""
from __future__ import annotations

import errno
import json
import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import pytest

from tracker import body
from tracker.estimates import TrackEstimates, cloud_spread, read_trc
from observations import atomic
from tracker.data.io import load_bvh, load_sequence
from observations.atomic import atomic_path, atomic_save_npz, atomic_write, atomic_write_text
from tracker.data.synthetic import generate_motion, make_subject

DATA = Path(os.environ.get("KINETRACK_DATA") or
            Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "mocap").resolve()
needs_data = pytest.mark.skipif(not (DATA / "index.csv").is_file(),
                                reason=f"shared mocap corpus not found at {DATA}")


@pytest.fixture(autouse=True)
def no_cache(monkeypatch):
    monkeypatch.setenv("KINETRACK_CACHE", "off")


def estimates_of(R, t, d, L, fps=30.0, rng=None, joints=None, meta=None) -> TrackEstimates:
    """Estimates of a known motion, with plausible spread/ESS/flags."""
    rng = np.random.default_rng(0) if rng is None else rng
    T = len(R)
    joints = body.compose(R, t, d, L) if joints is None else joints
    deg = np.zeros(T, bool)
    deg[T // 3] = True
    res = np.zeros(T, bool)
    res[[1, T // 2]] = True
    return TrackEstimates(
        joints=joints, spread=rng.uniform(0.005, 0.08, (T, body.N_JOINTS)),
        root_rotation=R, root_translation=t, directions=d,
        ess=rng.uniform(1, 500, T), degenerate=deg, reseeded=res, fps=fps, lengths=L,
        meta={"settings": {"particles": 500, "prior": "gfmm"}, "sources": ["cam0.json", "cam1.json"]}
        if meta is None else meta)


@pytest.fixture(scope="module")
def walk() -> TrackEstimates:
    """A realistic moving skeleton: a procedural walk (3 s at 30 Hz), rigid bones."""
    m = generate_motion(make_subject(3), "walk", 3.0, 30.0, rng=1)
    return estimates_of(m.rotation, m.translation, m.directions, m.lengths)


def fields_of(e: TrackEstimates) -> dict:
    return {k: getattr(e, k) for k in ("joints", "spread", "root_rotation", "root_translation",
                                       "directions", "ess", "degenerate", "reseeded", "fps",
                                       "lengths", "meta")}


# --------------------------------------------------------------------------- npz


def test_npz_round_trip_is_exact(walk, tmp_path):
    p = walk.save(tmp_path / "track.npz")
    assert p == tmp_path / "track.npz" and p.is_file()
    back = TrackEstimates.load(p)
    for k, v in fields_of(walk).items():
        w = getattr(back, k)
        if isinstance(v, np.ndarray):
            assert w.dtype == v.dtype and w.shape == v.shape, k
            assert np.array_equal(w, v), k
        else:
            assert w == v, k
    assert back.degenerate.dtype == bool and back.meta["sources"] == ["cam0.json", "cam1.json"]
    with zipfile.ZipFile(p) as z:  # compressed, and no pickles
        assert all(i.compress_type == zipfile.ZIP_DEFLATED for i in z.infolist())
    with np.load(p, allow_pickle=False) as z:
        meta = json.loads(str(z["metadata"]))
    assert meta["format"] == "kinetrack.track" and meta["joints"] == list(body.JOINTS)


def test_npz_load_errors_name_the_file_and_array(walk, tmp_path):
    good = dict(np.load(walk.save(tmp_path / "t.npz")))

    def write(name, **arrays):
        np.savez(tmp_path / name, **arrays)
        return tmp_path / name

    p = write("nospread.npz", **{k: v for k, v in good.items() if k != "spread"})
    with pytest.raises(ValueError, match=r"nospread\.npz: .*missing array 'spread'"):
        TrackEstimates.load(p)
    p = write("shape.npz", **{**good, "ess": good["ess"][:-1]})
    with pytest.raises(ValueError, match=r"shape\.npz: ess must have shape \(T,\)"):
        TrackEstimates.load(p)
    nan = good["joints"].copy()
    nan[7, 2, 0] = np.nan
    with pytest.raises(ValueError, match=r"nan\.npz: joints: frame 7 has NaN"):
        TrackEstimates.load(write("nan.npz", **{**good, "joints": nan}))
    obj = np.empty(3, dtype=object)
    with pytest.raises(ValueError, match=r"obj\.npz: array 'lengths' cannot be read"):
        TrackEstimates.load(write("obj.npz", **{**good, "lengths": obj}))
    other = json.dumps({"format": "kinetrack.sequence", "version": 1})
    with pytest.raises(ValueError, match=r"fmt\.npz: not a kinetrack track file"):
        TrackEstimates.load(write("fmt.npz", **{**good, "metadata": np.array(other)}))
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match=r"junk\.npz: not a readable \.npz"):
        TrackEstimates.load(tmp_path / "junk.npz")
    with pytest.raises(FileNotFoundError, match=r"absent\.npz"):
        TrackEstimates.load(tmp_path / "absent.npz")
    with pytest.raises(ValueError, match=r"reads \.npz"):
        TrackEstimates.load(tmp_path / "t.csv")


# --------------------------------------------------------------------------- csv


def test_csv_rows_header_and_values(walk, tmp_path):
    p = walk.save(tmp_path / "track.csv")
    lines = p.read_text().splitlines()
    T = walk.n_frames
    assert len(lines) == T + 1
    header = lines[0].split(",")
    assert header[:5] == ["frame", "time_s", "ess", "degenerate", "reseeded"]
    assert header[5:9] == ["pelvis_x", "pelvis_y", "pelvis_z", "pelvis_spread"]
    assert header[-4:] == ["rwrist_x", "rwrist_y", "rwrist_z", "rwrist_spread"]
    assert len(header) == 5 + 4 * body.N_JOINTS == len(walk.csv_header())
    table = np.loadtxt(p, delimiter=",", skiprows=1)
    assert table.shape == (T, len(header))
    np.testing.assert_array_equal(table[:, 0], np.arange(T))
    np.testing.assert_allclose(table[:, 1], np.arange(T) / 30.0, atol=1e-12)
    np.testing.assert_allclose(table[:, 2], walk.ess, atol=1e-9)
    np.testing.assert_array_equal(table[:, 3].astype(bool), walk.degenerate)
    np.testing.assert_array_equal(table[:, 4].astype(bool), walk.reseeded)
    per_joint = table[:, 5:].reshape(T, body.N_JOINTS, 4)
    np.testing.assert_allclose(per_joint[..., :3], walk.joints, atol=1e-9, rtol=0)
    np.testing.assert_allclose(per_joint[..., 3], walk.spread, atol=1e-9, rtol=0)
    named = np.genfromtxt(p, delimiter=",", names=True)
    np.testing.assert_allclose(named["lwrist_y"], walk.joints[:, body.JOINT_INDEX["lwrist"], 1],
                               atol=1e-9, rtol=0)


def test_save_refuses_an_unknown_suffix(walk, tmp_path):
    for name in ("t.bvh", "t.txt", "t"):
        with pytest.raises(ValueError, match=r"unknown suffix.*\.npz or \.csv"):
            walk.save(tmp_path / name)
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------- TRC


@pytest.mark.parametrize("units", ["mm", "m"])
def test_trc_round_trip_and_header(walk, tmp_path, units):
    p = walk.write_trc(tmp_path / "track.trc", units=units)
    pos, fps, names = read_trc(p)
    assert names == list(body.JOINTS) and fps == 30.0
    np.testing.assert_allclose(pos, walk.joints, atol=1e-6, rtol=0)
    lines = p.read_text().split("\n")
    assert lines[0].split("\t") == ["PathFileType", "4", "(X/Y/Z)", "track.trc"]
    keys, vals = lines[1].split("\t"), lines[2].split("\t")
    assert keys == ["DataRate", "CameraRate", "NumFrames", "NumMarkers", "Units", "OrigDataRate",
                    "OrigDataStartFrame", "OrigNumFrames"]
    head = dict(zip(keys, vals))
    T = walk.n_frames
    assert float(head["DataRate"]) == float(head["CameraRate"]) == float(head["OrigDataRate"]) == 30
    assert int(head["NumFrames"]) == int(head["OrigNumFrames"]) == T
    assert int(head["NumMarkers"]) == 15 and head["Units"] == units
    assert int(head["OrigDataStartFrame"]) == 1
    width = 2 + 3 * body.N_JOINTS
    names_row = lines[3].split("\t")
    assert names_row[:3] == ["Frame#", "Time", "pelvis"] and len(names_row) == width
    assert names_row[2::3] == list(body.JOINTS) and not any(names_row[3::3] + names_row[4::3])
    xyz = lines[4].split("\t")
    assert xyz[:5] == ["", "", "X1", "Y1", "Z1"] and xyz[-1] == "Z15" and len(xyz) == width
    assert lines[5] == ""
    rows = [l.split("\t") for l in lines[6:] if l]
    assert len(rows) == T and all(len(r) == width for r in rows)
    assert [int(r[0]) for r in rows] == list(range(1, T + 1))
    np.testing.assert_allclose([float(r[1]) for r in rows], np.arange(T) / 30.0, atol=1e-6)
    scale = 1000.0 if units == "mm" else 1.0
    assert float(rows[0][3]) == pytest.approx(walk.joints[0, 0, 1] * scale, abs=1e-5)


def test_trc_errors(walk, tmp_path):
    with pytest.raises(ValueError, match=r"units must be one of mm, m"):
        walk.write_trc(tmp_path / "t.trc", units="in")
    p = walk.write_trc(tmp_path / "t.trc")
    lines = p.read_text().splitlines()
    (tmp_path / "short.trc").write_text("\n".join(lines[:-1]) + "\n")
    with pytest.raises(ValueError, match=r"short\.trc: NumFrames says 90 but the file has 89"):
        read_trc(tmp_path / "short.trc")
    lines[8] = lines[8].replace("\t", "\tabc\t", 1).rsplit("\t", 1)[0]
    (tmp_path / "bad.trc").write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match=r"bad\.trc:9: non-numeric value 'abc'"):
        read_trc(tmp_path / "bad.trc")
    with pytest.raises(FileNotFoundError, match="none.trc"):
        read_trc(tmp_path / "none.trc")


# --------------------------------------------------------------------------- BVH


def test_bvh_of_a_walk_reads_back_the_joints(walk, tmp_path):
    p = walk.write_bvh(tmp_path / "walk.bvh")
    r = load_bvh(p)
    assert r.n_frames == walk.n_frames and r.fps == 30.0 and r.meta["scale"] == 0.01
    # as tests/test_io_formats.py's round trip: 1e-6 m, in fact better than 1e-7 m
    np.testing.assert_allclose(r.positions, walk.joints, atol=1e-6)
    assert np.abs(r.positions - walk.joints).max() < 1e-7
    np.testing.assert_allclose(r.bone_lengths(), walk.lengths, atol=1e-7)
    assert [f for f in os.listdir(tmp_path)] == ["walk.bvh"]


def test_bvh_of_non_rigid_mean_joints_holds_their_directions(walk, tmp_path):
    # weighted means of particles do not keep bone lengths exactly: the file is rigid
    rng = np.random.default_rng(4)
    joints = walk.joints + rng.normal(scale=0.005, size=walk.joints.shape)
    joints = body.recentre_pelvis(joints)
    e = TrackEstimates(**{**fields_of(walk), "joints": joints})
    r = load_bvh(e.write_bvh(tmp_path / "mean.bvh"))
    np.testing.assert_allclose(r.positions, e.rigid_joints(), atol=1e-6)
    a, b = body.decompose(joints), body.decompose(r.positions)
    np.testing.assert_allclose(b.directions, a.directions, atol=1e-7)
    np.testing.assert_allclose(b.rotation, a.rotation, atol=1e-7)
    np.testing.assert_allclose(b.lengths, np.broadcast_to(walk.lengths, b.lengths.shape), atol=1e-7)
    assert 0 < np.abs(r.positions - joints).max() < 0.05


@needs_data
def test_bvh_of_a_recorded_motion(tmp_path):
    s = load_sequence(DATA / "cmu_131" / "131_03.amc")
    R, t, d, L = body.decompose(s.positions[:240])
    e = estimates_of(R, t, d, body.subject_lengths(L), fps=s.fps, joints=s.positions[:240])
    r = load_bvh(e.write_bvh(tmp_path / "rec.bvh"))
    assert r.fps == s.fps == 120
    np.testing.assert_allclose(r.positions, e.rigid_joints(), atol=1e-6)
    np.testing.assert_allclose(body.decompose(r.positions).directions, d, atol=1e-7)


def test_to_sequence(walk):
    s = walk.to_sequence()
    assert s.name == "track" and s.fps == walk.fps and s.n_frames == walk.n_frames
    np.testing.assert_allclose(s.positions, walk.joints, atol=1e-15, rtol=0)  # pelvis recentred
    s.meta["settings"]["particles"] = 1
    assert walk.meta["settings"]["particles"] == 500  # a copy
    assert walk.to_sequence("x").name == "x"


# --------------------------------------------------------------------------- validation


def _bad_rotation(f):
    R = f["root_rotation"].copy()
    R[5] *= 1.01
    return R


def _bad_direction(f):
    d = f["directions"].copy()
    d[6, body.BONE_INDEX["lforearm"]] *= 1.5
    return d


def _nan_joint(f):
    j = f["joints"].copy()
    j[11, 3, 2] = np.nan
    j[20, 3, 2] = np.inf
    return j


@pytest.mark.parametrize("name, value, message", [
    ("joints", _nan_joint, r"joints: frame 11 has NaN or infinite coordinates \(2 bad frames"),
    ("joints", lambda f: f["joints"][:, :14], r"joints must have shape \(T, 15, 3\)"),
    ("spread", lambda f: f["spread"][:, :3], r"spread must have shape \(T, 15\) = \(90, 15\)"),
    ("spread", lambda f: -f["spread"], r"spread: frame 0 has a negative spread"),
    ("root_rotation", _bad_rotation, r"root_rotation: frame 5 is not a rotation"),
    ("root_rotation", lambda f: -f["root_rotation"], r"root_rotation: frame 0 is not a rotation"),
    ("root_translation", lambda f: f["root_translation"][:10], r"root_translation must have shape"),
    ("directions", _bad_direction, r"directions: frame 6: bone 'lforearm' is not a unit vector"),
    ("ess", lambda f: np.where(np.arange(90) == 8, np.nan, f["ess"]), r"ess: frame 8 has NaN"),
    ("ess", lambda f: -f["ess"], r"ess: frame 0 is negative"),
    ("degenerate", lambda f: np.full(90, 2), r"degenerate must be booleans"),
    ("reseeded", lambda f: np.zeros(3, bool), r"reseeded must have shape \(T,\) = \(90,\)"),
    ("fps", lambda f: 0.0, r"fps must be positive"),
    ("fps", lambda f: "fast", r"fps must be a number"),
    ("lengths", lambda f: -f["lengths"], r"lengths: bone 'lhip' has length"),
    ("lengths", lambda f: f["lengths"][:5], r"lengths must have shape \(14,\)"),
    ("meta", lambda f: {"x": object()}, r"meta must be JSON-serialisable"),
    ("meta", lambda f: ["a"], r"meta must be a dict"),
])
def test_validation_names_the_field(walk, name, value, message):
    f = fields_of(walk)
    with pytest.raises(ValueError, match=message):
        TrackEstimates(**{**f, name: value(f)})


def test_flags_accept_zero_one_and_arrays_are_copied(walk):
    f = fields_of(walk)
    joints = f["joints"].copy()
    e = TrackEstimates(**{**f, "joints": joints, "degenerate": walk.degenerate.astype(int)})
    assert e.degenerate.dtype == bool and np.array_equal(e.degenerate, walk.degenerate)
    joints[0] += 1.0
    assert not np.array_equal(e.joints, joints)


def test_cloud_spread_is_the_root_of_the_covariance_trace():
    rng = np.random.default_rng(2)
    x = rng.normal(size=(200, body.N_JOINTS, 3)) * [0.01, 0.02, 0.03]
    w = rng.uniform(size=200)
    s = cloud_spread(x, w)
    wn = w / w.sum()
    for j in (0, 7, 14):
        cov = np.cov(x[:, j].T, aweights=wn, bias=True)
        assert s[j] == pytest.approx(np.sqrt(np.trace(cov)), rel=1e-12)
    assert cloud_spread(x[None], w[None]).shape == (1, body.N_JOINTS)


# --------------------------------------------------------------------------- atomic writing


def test_atomic_write_replaces_the_content(tmp_path):
    p = tmp_path / "out.txt"
    p.write_text("old")
    os.chmod(p, 0o640)
    with atomic_write(p, "w") as f:
        f.write("new ")
        assert p.read_text() == "old"  # nothing visible before the end of the block
        assert Path(f.name).parent == tmp_path
        f.write("content")
    assert p.read_text() == "new content" and os.listdir(tmp_path) == ["out.txt"]
    assert os.stat(p).st_mode & 0o777 == 0o640  # the permissions of the replaced file
    atomic_write_text(tmp_path / "fresh.txt", "a\nb\n")
    assert (tmp_path / "fresh.txt").read_bytes() == b"a\nb\n"
    assert os.stat(tmp_path / "fresh.txt").st_mode & 0o777 == 0o666 & ~atomic._umask()
    atomic_save_npz(tmp_path / "a.npz", x=np.arange(3), y=np.eye(2))
    with np.load(tmp_path / "a.npz", allow_pickle=False) as z:
        assert np.array_equal(z["x"], np.arange(3)) and np.array_equal(z["y"], np.eye(2))
    with pytest.raises(ValueError, match="mode"):
        with atomic_write(p, "a"):
            pass


def test_failure_mid_write_keeps_the_old_file(tmp_path):
    p = tmp_path / "out.bin"
    p.write_bytes(b"old")
    for exc in (OSError(errno.ENOSPC, "No space left on device"), ValueError("boom"),
                KeyboardInterrupt()):
        with pytest.raises(type(exc)):
            with atomic_write(p) as f:
                f.write(b"partial")
                raise exc
        assert p.read_bytes() == b"old" and os.listdir(tmp_path) == ["out.bin"]
    # the OSError names the target and keeps its errno
    with pytest.raises(OSError) as info:
        with atomic_write(p) as f:
            raise OSError(errno.ENOSPC, "No space left on device")
    assert str(info.value) == f"{p}: No space left on device"
    assert info.value.errno == errno.ENOSPC
    with pytest.raises(FileNotFoundError, match=r"nodir[/\\]x\.bin: No such file"):
        atomic_write_text(tmp_path / "nodir" / "x.bin", "x")
    with pytest.raises(RuntimeError):
        with atomic_path(p) as tmp:
            tmp.write_bytes(b"half")
            raise RuntimeError
    assert p.read_bytes() == b"old" and os.listdir(tmp_path) == ["out.bin"]


def _failing_writes(monkeypatch):
    """Make the temporary files' ``write`` write part of the data, then fail (disk full)."""
    real = tempfile.NamedTemporaryFile

    def factory(*args, **kwargs):
        f = real(*args, **kwargs)
        inner = f.file

        def write(data):
            inner.write(data[: len(data) // 2])
            raise OSError(errno.ENOSPC, "No space left on device")

        f.write = write
        return f

    monkeypatch.setattr(atomic.tempfile, "NamedTemporaryFile", factory)


@pytest.mark.parametrize("name", ["t.csv", "t.npz", "t.trc"])
def test_failed_save_keeps_the_old_output(walk, tmp_path, monkeypatch, name):
    p = tmp_path / name
    p.write_bytes(b"previous run")
    _failing_writes(monkeypatch)
    with pytest.raises(OSError, match=rf"{name}: No space left on device") as info:
        walk.write_trc(p) if name.endswith(".trc") else walk.save(p)
    assert info.value.errno == errno.ENOSPC
    assert p.read_bytes() == b"previous run" and os.listdir(tmp_path) == [name]


def test_failed_bvh_keeps_the_old_output(walk, tmp_path, monkeypatch):
    from tracker.data.io import bvh
    p = tmp_path / "t.bvh"
    walk.write_bvh(p)
    before = p.read_bytes()

    def broken(seq, path, lengths=None):
        Path(path).write_text("HIERARCHY\nROOT pel")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(bvh, "write_bvh", broken)
    with pytest.raises(OSError, match=r"t\.bvh: No space left on device"):
        walk.write_bvh(p)
    assert p.read_bytes() == before and os.listdir(tmp_path) == ["t.bvh"]
