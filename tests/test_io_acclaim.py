"""Acclaim ASF/AMC: parsing, forward kinematics, landmarks, bad input, fps, the cache."""
from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tracker import body
from tracker.data.io import acclaim, cache as io_cache
from tracker.data.io import CacheWarning, TruncatedFrameWarning, load_amc, load_sequence, read_amc, read_asf

DATA = Path(os.environ.get("KINETRACK_DATA") or
            Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "mocap").resolve()
needs_data = pytest.mark.skipif(not (DATA / "index.csv").is_file(),
                                reason=f"shared mocap corpus not found at {DATA}")
M = 0.0254 / 0.45  # metres per Acclaim unit at ":units length 0.45"

# name, parent, direction, length (file units), axis angles, axis order, dofs
MINI = [
    ("lhipjoint", "root", (1, -1, 0.3), 2.0, (0, 0, 0), "XYZ", ()),
    ("lfemur", "lhipjoint", (0.34, -0.94, 0), 7.0, (0, 0, 20), "XYZ", ("rx", "ry", "rz")),
    ("ltibia", "lfemur", (0.34, -0.94, 0), 7.0, (0, 0, 20), "XYZ", ("rx",)),
    ("rhipjoint", "root", (-1, -1, 0.3), 2.0, (0, 0, 0), "XYZ", ()),
    ("rfemur", "rhipjoint", (-0.34, -0.94, 0), 7.0, (0, 0, -20), "XYZ", ("rx", "ry", "rz")),
    ("rtibia", "rfemur", (-0.34, -0.94, 0), 7.0, (0, 0, -20), "XYZ", ("rx",)),
    ("lowerback", "root", (0, 1, 0), 3.0, (0, 0, 0), "XYZ", ("rx", "ry", "rz")),
    ("thorax", "lowerback", (0, 1, 0), 5.0, (0, 0, 0), "XYZ", ("rx", "ry", "rz")),
    ("upperneck", "thorax", (0, 1, 0), 3.0, (0, 0, 0), "XYZ", ("rx", "ry", "rz")),
    ("lclavicle", "thorax", (1, 0.2, 0), 3.0, (0, 0, -20), "XYZ", ("ry", "rz")),
    ("lhumerus", "lclavicle", (1, 0, 0), 5.0, (0, 0, -90), "XYZ", ("rx", "ry", "rz")),
    ("lradius", "lhumerus", (1, 0, 0), 4.0, (0, 0, -90), "XYZ", ("rx",)),
    ("rclavicle", "thorax", (-1, 0.2, 0), 3.0, (0, 0, 20), "XYZ", ("ry", "rz")),
    ("rhumerus", "rclavicle", (-1, 0, 0), 5.0, (0, 0, 90), "XYZ", ("rx", "ry", "rz")),
    ("rradius", "rhumerus", (-1, 0, 0), 4.0, (0, 0, 90), "XYZ", ("rx",)),
]


def asf_text(bones=MINI, length=0.45, angle="deg", root_order="TX TY TZ RX RY RZ",
             root_axis="XYZ", position=(0, 0, 0), orientation=(0, 0, 0)) -> str:
    out = ["# test skeleton", ":version 1.10", ":name mini", ":units", "  mass 1.0",
           f"  length {length}", f"  angle {angle}", ":documentation", "  made by a test",
           ":root", f"   order {root_order}", f"   axis {root_axis}",
           "   position " + " ".join(map(str, position)),
           "   orientation " + " ".join(map(str, orientation)), ":bonedata"]
    for i, (name, _, d, ln, ax, order, dof) in enumerate(bones, start=1):
        out += ["  begin", f"     id {i}", f"     name {name}",
                "     direction " + " ".join(map(str, d)), f"     length {ln}",
                "     axis " + " ".join(map(str, ax)) + f" {order}"]
        if dof:
            out.append("    dof " + " ".join(dof))
            out.append("    limits (-180.0 180.0)")
            out += ["           (-180.0 180.0)"] * (len(dof) - 1)
        out.append("  end")
    out += [":hierarchy", "  begin"]
    kids: dict[str, list[str]] = {}
    for name, parent, *_ in bones:
        kids.setdefault(parent, []).append(name)
    out += [f"    {p} {' '.join(c)}" for p, c in kids.items()]
    out += ["  end", ""]
    return "\n".join(out)


def random_frames(rng, bones=MINI, n=5, root_chans=6, scale=30.0):
    frames = []
    for _ in range(n):
        f = {"root": list(np.r_[rng.normal(size=3) * 10, rng.normal(size=root_chans - 3) * 60])}
        for name, _, _, _, _, _, dof in bones:
            if dof:
                f[name] = list(rng.normal(size=len(dof)) * scale)
        frames.append(f)
    return frames


def amc_text(frames, start=1, header=("#!OML:ASF made by a test", ":FULLY-SPECIFIED", ":DEGREES"),
             eol="\n") -> str:
    out = list(header)
    for k, f in enumerate(frames):
        out.append(str(start + k))
        for name, vals in f.items():
            out.append(name + " " + " ".join(f"{v:.6f}" if isinstance(v, float) else str(v)
                                             for v in vals))
    return eol.join(out) + eol


@pytest.fixture
def no_cache(monkeypatch):
    monkeypatch.setenv("KINETRACK_CACHE", "off")


@pytest.fixture
def mini(tmp_path, no_cache):
    """A subject folder with the mini ASF and a 5-frame AMC; returns (folder, frames)."""
    d = tmp_path / "subj"
    d.mkdir()
    (d / "mini.asf").write_text(asf_text())
    frames = random_frames(np.random.default_rng(0))
    (d / "take.amc").write_text(amc_text(frames))
    return d, frames


def reference_fk(skel, motion, frames):
    """Per-frame Acclaim kinematics written out plainly with scipy Euler angles."""
    out = []
    for t in frames:
        tr = np.array(skel.root_position, float)
        axes, ang = "", []
        for j, ch in enumerate(skel.root_order):
            if ch[0] == "t":
                tr["xyz".index(ch[1])] = motion.root[t, j]
            else:
                axes += ch[1]
                ang.append(motion.root[t, j])
        c = Rotation.from_euler(skel.root_axis, skel.root_orientation).as_matrix()
        G = {"root": c @ Rotation.from_euler(axes, ang).as_matrix() @ c.T}
        E = {"root": tr}
        row = [tr]
        for n in skel.order:
            b, p = skel.bones[n], skel.parents[n]
            c = Rotation.from_euler(b.axis_order, b.axis).as_matrix()
            L = (Rotation.from_euler("".join(d[1] for d in b.dof), motion.angles[n][t]).as_matrix()
                 if b.dof else np.eye(3))
            G[n] = G[p] @ c @ L @ c.T
            E[n] = E[p] + G[n] @ (b.direction * b.length)
            row.append(E[n])
        out.append(row)
    return np.array(out)


# --------------------------------------------------------------------------- conventions


def test_units_and_rotation_conventions_by_hand(tmp_path):
    bones = [("lfemur", "root", (1, 0, 0), 0.45, (0, 0, 90), "XYZ", ("rx",))]
    p = tmp_path / "one.asf"
    p.write_text(asf_text(bones, length=0.45))
    sk = read_asf(p)
    assert sk.bones["lfemur"].length == pytest.approx(0.0254)  # 0.45 units = 1 inch
    frames = [{"root": [0.45, 0, 0, 0, 0, 0], "lfemur": [0.0]},
              {"root": [0, 0, 0, 0, 0, 0], "lfemur": [90.0]},
              {"root": [0, 0, 0, 0, 90, 0], "lfemur": [0.0]}]
    (tmp_path / "one.amc").write_text(amc_text(frames))
    m = read_amc(tmp_path / "one.amc", sk)
    J = sk.forward_kinematics(m.root, m.angles)
    np.testing.assert_allclose(J[0, 0], [0.0254, 0, 0], atol=1e-15)       # root TX in units
    np.testing.assert_allclose(J[0, 1], [2 * 0.0254, 0, 0], atol=1e-15)   # rest direction
    # rx about the bone's local x axis, which C = Rz(90) turns into world y: x -> -z
    np.testing.assert_allclose(J[1, 1], [0, 0, -0.0254], atol=1e-15)
    # root RY 90 turns the bone from +x to -z as well
    np.testing.assert_allclose(J[2, 1], [0, 0, -0.0254], atol=1e-15)


def test_length_unit_is_respected(tmp_path):
    for u in (0.45, 0.9):
        (tmp_path / f"s{u}.asf").write_text(asf_text(length=u))
    a, b = read_asf(tmp_path / "s0.45.asf"), read_asf(tmp_path / "s0.9.asf")
    assert a.bones["lfemur"].length == pytest.approx(7.0 * 0.0254 / 0.45)
    assert b.bones["lfemur"].length == pytest.approx(a.bones["lfemur"].length / 2)


def test_radians_from_asf_and_amc_keyword(tmp_path):
    bones = [("lfemur", "root", (1, 0, 0), 0.45, (0, 0, 0), "XYZ", ("rz",))]
    (tmp_path / "r.asf").write_text(asf_text(bones, angle="rad"))
    sk = read_asf(tmp_path / "r.asf")
    f = [{"root": [0, 0, 0, 0, 0, 0], "lfemur": [repr(np.pi / 2)]}]
    (tmp_path / "a.amc").write_text(amc_text(f, header=(":FULLY-SPECIFIED",)))
    (tmp_path / "b.amc").write_text(amc_text([{"root": [0] * 6, "lfemur": [90.0]}]))
    for name in ("a.amc", "b.amc"):  # ASF unit by default; ":DEGREES" overrides it
        m = read_amc(tmp_path / name, sk)
        np.testing.assert_allclose(sk.forward_kinematics(m.root, m.angles)[0, 1],
                                   [0, 0.0254, 0], atol=1e-15)


@pytest.mark.parametrize("variant", ["plain", "odd orders"])
def test_vectorised_kinematics_match_a_per_frame_reference(tmp_path, variant):
    rng = np.random.default_rng(1)
    if variant == "plain":
        bones, kw, rc = MINI, {}, 6
    else:  # other axis orders, dof orders, root channel order, orientation and position
        bones = [(n, p, d, ln, tuple(rng.uniform(-90, 90, 3)), "ZXY", tuple(reversed(dof)))
                 for n, p, d, ln, _, _, dof in MINI]
        kw = dict(root_order="RY RX RZ TX TY TZ", root_axis="ZYX", position=(1, 2, 3),
                  orientation=(10, -20, 30))
        rc = 6
    (tmp_path / "s.asf").write_text(asf_text(bones, **kw))
    sk = read_asf(tmp_path / "s.asf")
    frames = random_frames(rng, bones, n=7, root_chans=rc, scale=60.0)
    if variant != "plain":  # the AMC lists root channels in the ASF's order
        for f in frames:
            f["root"] = f["root"][3:] + f["root"][:3]
    (tmp_path / "s.amc").write_text(amc_text(frames))
    m = read_amc(tmp_path / "s.amc", sk)
    J = sk.forward_kinematics(m.root, m.angles)
    np.testing.assert_allclose(J, reference_fk(sk, m, range(7)), atol=1e-12)


@needs_data
def test_real_kinematics_match_the_reference(no_cache):
    sk = read_asf(DATA / "cmu_131" / "131.asf")
    m = read_amc(DATA / "cmu_131" / "131_01.amc", sk)
    frames = [0, 250, 500, m.n_frames - 1]
    J = sk.forward_kinematics(m.root, m.angles)
    np.testing.assert_allclose(J[frames], reference_fk(sk, m, frames), atol=1e-12)
    assert len(sk.bones) == 30 and len(sk.joint_names) == 31


def test_landmarks_are_bone_end_points_and_pelvis_is_the_hip_centre(mini):
    d, _ = mini
    sk = read_asf(d / "mini.asf")
    m = read_amc(d / "take.amc", sk)
    J = sk.forward_kinematics(m.root, m.angles)
    seq = load_amc(d / "take.amc", fps=30)
    row = {n: i for i, n in enumerate(sk.joint_names)}
    for joint, bone in acclaim.LANDMARK_BONES.items():
        np.testing.assert_allclose(seq.positions[:, body.JOINT_INDEX[joint]], J[:, row[bone]])
    np.testing.assert_allclose(seq.positions[:, 0], body.hip_centre(seq.positions), atol=1e-15)
    assert not np.allclose(seq.positions[:, 0], J[:, 0])  # not the Acclaim root


def test_fast_and_line_readers_agree(mini, tmp_path):
    d, frames = mini
    sk = read_asf(d / "mini.asf")
    # the same frames with CR, CRLF and LF endings mixed, blank lines, bones reordered
    text = (amc_text(frames[:2], eol="\r\n") + "\n" + amc_text(frames[2:3], start=3, header=())
            + "\n# a comment\n" + amc_text(frames[3:], start=4, header=(), eol="\r"))
    (tmp_path / "mixed.amc").write_bytes(text.encode())
    ref = read_amc(d / "take.amc", sk, fast=False)
    data = (d / "take.amc").read_bytes()
    start, _ = acclaim._amc_header(data.splitlines(), "take.amc")
    assert acclaim._amc_fast(data.splitlines(), data, start, sk) is not None  # fast path ran
    for path in (d / "take.amc", tmp_path / "mixed.amc"):
        got = read_amc(path, sk)
        np.testing.assert_array_equal(got.frames, ref.frames)
        np.testing.assert_array_equal(got.root, ref.root)
        for k in ref.angles:
            np.testing.assert_array_equal(got.angles[k], ref.angles[k])
    shuffled = [dict(reversed(list(f.items()))) for f in frames]
    (tmp_path / "shuffled.amc").write_text(amc_text(shuffled))
    got = read_amc(tmp_path / "shuffled.amc", sk)  # needs the line reader
    for k in ref.angles:
        np.testing.assert_array_equal(got.angles[k], ref.angles[k])


@needs_data
def test_fast_and_line_readers_agree_on_a_real_file():
    sk = read_asf(DATA / "hdm05_bd" / "HDM_bd.asf")
    path = next((DATA / "hdm05_bd").glob("*.amc"))
    a, b = read_amc(path, sk), read_amc(path, sk, fast=False)
    data = path.read_bytes()
    start, _ = acclaim._amc_header(data.splitlines(), str(path))
    assert acclaim._amc_fast(data.splitlines(), data, start, sk) is not None
    np.testing.assert_array_equal(a.root, b.root)
    assert all(np.array_equal(a.angles[k], b.angles[k]) for k in a.angles)


# --------------------------------------------------------------------------- bad input


def _write(d: Path, name: str, text: str) -> Path:
    p = d / name
    p.write_text(text)
    return p


def test_truncated_last_frame_is_dropped_with_a_warning(mini):
    d, frames = mini
    last = dict(list(frames[-1].items())[:4])
    p = _write(d, "cut.amc", amc_text(frames[:-1] + [last]))
    with pytest.warns(TruncatedFrameWarning, match=r"last frame \(5, line \d+\)"):
        seq = load_amc(p, fps=30)
    assert seq.n_frames == 4
    assert "truncated" in seq.issues and "5" in seq.issues
    full = load_amc(d / "take.amc", fps=30)
    np.testing.assert_array_equal(seq.positions, full.positions[:4])


def test_truncated_middle_frame_is_refused(mini):
    d, frames = mini
    frames = [dict(f) for f in frames]
    del frames[2]["ltibia"]
    p = _write(d, "hole.amc", amc_text(frames))
    with pytest.raises(ValueError, match=r"hole\.amc:\d+: frame 3 is truncated \(missing ltibia\)"):
        load_amc(p, fps=30)


def test_amc_without_asf(tmp_path, no_cache):
    d = tmp_path / "lonely"
    d.mkdir()
    p = _write(d, "x.amc", amc_text(random_frames(np.random.default_rng(2), n=2)))
    with pytest.raises(FileNotFoundError, match=r"no \.asf skeleton in .*lonely"):
        load_amc(p, fps=30)
    with pytest.raises(FileNotFoundError, match="not found"):
        load_amc(p, fps=30, asf=tmp_path / "missing.asf")


def test_several_asf_need_an_explicit_choice(mini):
    d, _ = mini
    (d / "other.asf").write_text(asf_text())
    with pytest.raises(ValueError, match=r"several \.asf .*mini\.asf, other\.asf"):
        load_amc(d / "take.amc", fps=30)
    assert load_amc(d / "take.amc", fps=30, asf=d / "other.asf").n_frames == 5


def test_asf_missing_a_landmark_bone(mini):
    d, _ = mini
    (d / "mini.asf").write_text(asf_text([b for b in MINI if b[0] != "lradius"]))
    frames = [{k: v for k, v in f.items() if k != "lradius"}
              for f in random_frames(np.random.default_rng(3), n=2)]
    p = _write(d, "take.amc", amc_text(frames))
    with pytest.raises(ValueError, match=r"mini\.asf: the skeleton has no bone 'lradius'.*'lwrist'"):
        load_amc(p, fps=30)


def _line_of(text: str, needle: str) -> int:
    return next(i for i, l in enumerate(text.splitlines(), 1) if l.startswith(needle))


@pytest.mark.parametrize("case", ["unknown bone", "too many values", "too few values",
                                  "non-numeric", "nan", "frame gap", "values first"])
def test_malformed_amc_lines_name_the_line(mini, case):
    d, frames = mini
    frames = [dict(f) for f in frames]
    text = amc_text(frames)
    if case == "unknown bone":
        text = text.replace("\n3\n", "\n3\nlpinky 1 2\n")
        needle, msg = "lpinky", r"unknown bone 'lpinky'"
    elif case == "too many values":
        frames[1]["ltibia"] = [1.0, 2.0]
        text, needle, msg = amc_text(frames), "ltibia 1.000000 2", r"bone 'ltibia' has 2 values.*1 channels"
    elif case == "too few values":
        frames[3]["lfemur"] = [1.0, 2.0]
        text, needle, msg = amc_text(frames), "lfemur 1.000000 2", r"bone 'lfemur' has 2 values.*3 channels"
    elif case == "non-numeric":
        frames[2]["thorax"] = ["1.0", "abc", "2"]
        text, needle, msg = amc_text(frames), "thorax 1.0 abc", r"non-numeric value 'abc'"
    elif case == "nan":
        frames[2]["thorax"] = ["1.0", "nan", "2"]
        text, needle, msg = amc_text(frames), "thorax 1.0 nan", r"NaN or infinite .*frame 3"
    elif case == "frame gap":
        text = text.replace("\n4\n", "\n7\n")
        needle, msg = "7", r"frame number 7 follows frame 3"
    else:
        text = text.replace(":DEGREES\n1\n", ":DEGREES\n")
        needle, msg = "root", r"expected a frame number"
    p = _write(d, "bad.amc", text)
    line = _line_of(text, needle)
    with pytest.raises(ValueError, match=rf"bad\.amc:{line}: {msg}"):
        load_amc(p, fps=30)


@pytest.mark.parametrize("text", ["", "#!OML:ASF x\n:FULLY-SPECIFIED\n:DEGREES\n"])
def test_empty_amc_is_refused(mini, text):
    d, _ = mini
    p = _write(d, "empty.amc", text)
    with pytest.raises(ValueError, match=r"empty\.amc: the AMC file has no frames"):
        load_amc(p, fps=30)


def test_single_truncated_frame_is_refused(mini):
    d, frames = mini
    p = _write(d, "stub.amc", amc_text([{"root": frames[0]["root"]}]))
    with pytest.raises(ValueError, match=r"stub\.amc: the AMC file has no complete frame"):
        load_amc(p, fps=30)


@pytest.mark.parametrize("edit, msg", [
    (lambda t: t.replace("axis 0 0 20 XYZ", "axis 0 0 20", 1), r"axis needs three angles"),
    (lambda t: t.replace("length 7.0", "length seven", 1), r"'length' has a non-numeric"),
    (lambda t: t.replace("dof rx ry rz", "dof rx ry tx", 1), r"degree of freedom 'tx'"),
    (lambda t: t.replace("root lhipjoint", "root lhipjoint lpinky", 1), r"unknown bone 'lpinky'"),
    (lambda t: t.replace("    lhipjoint lfemur\n", "", 1), r"bone 'lfemur' is not in the :hierarchy"),
])
def test_malformed_asf_is_refused_with_its_line(tmp_path, edit, msg):
    p = _write(tmp_path, "bad.asf", edit(asf_text()))
    with pytest.raises(ValueError, match=msg) as e:
        read_asf(p)
    assert "bad.asf" in str(e.value)


# --------------------------------------------------------------------------- frame rate


def _corpus(tmp_path: Path, fps: str = "60") -> Path:
    root = tmp_path / "corpus"
    (root / "s1").mkdir(parents=True)
    (root / "s1" / "s1.asf").write_text(asf_text())
    (root / "s1" / "a.amc").write_text(amc_text(random_frames(np.random.default_rng(4), n=3)))
    (root / "index.csv").write_text(
        "subject,trial,action,fps,frames,seconds,file,skeleton,dataset,issues\n"
        f's1,a,"wave, slowly",{fps},3,0.05,s1/a.amc,s1/s1.asf,TEST,"held frames 2-3"\n')
    return root


def test_fps_from_caller_then_index_then_default(tmp_path, no_cache):
    root = _corpus(tmp_path)
    amc = root / "s1" / "a.amc"
    seq = load_sequence(amc)
    assert (seq.fps, seq.subject, seq.action, seq.issues) == (60.0, "s1", "wave, slowly",
                                                              "held frames 2-3")
    assert load_sequence(amc, fps=24).fps == 24.0
    (root / "index.csv").unlink()
    with pytest.warns(UserWarning, match=r"a\.amc: AMC files carry no frame rate.*120"):
        seq = load_sequence(amc)
    assert seq.fps == 120.0 and seq.subject == "s1" and seq.issues == ""


def test_bad_fps_in_the_index_names_the_line(tmp_path, no_cache):
    root = _corpus(tmp_path, fps="fast")
    with pytest.raises(ValueError, match=r"index\.csv:2: column 'fps' is not a number"):
        load_sequence(root / "s1" / "a.amc")


# --------------------------------------------------------------------------- cache


def test_cache_hit_gives_the_same_sequence_without_parsing(mini, monkeypatch, tmp_path):
    d, frames = mini
    monkeypatch.setenv("KINETRACK_CACHE", str(tmp_path / "cache"))
    first = load_amc(d / "take.amc", fps=30)
    assert list((tmp_path / "cache").rglob("*.npz"))

    def boom(*a, **k):
        raise AssertionError("parsed although cached")

    monkeypatch.setattr(acclaim, "_read_amc_bytes", boom)
    again = load_amc(d / "take.amc", fps=30)
    np.testing.assert_array_equal(again.positions, first.positions)
    # a changed file is parsed again
    (d / "take.amc").write_text(amc_text(frames[:3]))
    with pytest.raises(AssertionError, match="parsed although cached"):
        load_amc(d / "take.amc", fps=30)
    # and so is a changed skeleton
    monkeypatch.undo()
    monkeypatch.setenv("KINETRACK_CACHE", str(tmp_path / "cache"))
    (d / "mini.asf").write_text(asf_text(length=0.9))
    half = load_amc(d / "take.amc", fps=30)
    np.testing.assert_allclose(half.positions, first.positions[:3] / 2, atol=1e-12)


def test_cache_replays_the_truncation_warning(mini, monkeypatch, tmp_path):
    d, frames = mini
    monkeypatch.setenv("KINETRACK_CACHE", str(tmp_path / "cache"))
    p = _write(d, "cut.amc", amc_text(frames[:-1] + [{"root": frames[-1]["root"]}]))
    for _ in range(2):
        with pytest.warns(TruncatedFrameWarning, match="frame"):
            seq = load_amc(p, fps=30)
        assert seq.n_frames == 4 and "truncated" in seq.issues


def test_cache_failures_fall_back_to_parsing(mini, monkeypatch, tmp_path):
    d, _ = mini
    ref = load_amc(d / "take.amc", fps=30)
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("a file where the cache folder should be")
    monkeypatch.setenv("KINETRACK_CACHE", str(blocker))
    monkeypatch.setattr(io_cache, "_warned", False)
    with pytest.warns(CacheWarning, match="could not write the parse cache"):
        seq = load_amc(d / "take.amc", fps=30)
    np.testing.assert_array_equal(seq.positions, ref.positions)
    # a damaged entry is a miss, then overwritten
    cdir = tmp_path / "cache"
    monkeypatch.setenv("KINETRACK_CACHE", str(cdir))
    load_amc(d / "take.amc", fps=30)
    (entry,) = cdir.rglob("*.npz")
    entry.write_bytes(b"garbage")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        seq = load_amc(d / "take.amc", fps=30)
    np.testing.assert_array_equal(seq.positions, ref.positions)
    with np.load(entry) as z:
        np.testing.assert_array_equal(z["positions"], ref.positions)


def test_cache_location(monkeypatch, tmp_path):
    monkeypatch.delenv("KINETRACK_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert io_cache.cache_dir() == tmp_path / "xdg" / "kinetrack"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert io_cache.cache_dir() == Path.home() / ".cache" / "kinetrack"
    monkeypatch.setenv("KINETRACK_CACHE", str(tmp_path / "mine"))
    assert io_cache.cache_dir() == tmp_path / "mine"
    monkeypatch.setenv("KINETRACK_CACHE", "off")
    assert io_cache.cache_dir() is None


# --------------------------------------------------------------------------- real files


@needs_data
def test_golf_last_frame_is_truncated_and_dropped(no_cache):
    with pytest.warns(TruncatedFrameWarning, match=r"64_golf01\.amc: the last frame \(444"):
        seq = load_sequence(DATA / "cmu_64" / "64_golf01.amc")
    assert seq.n_frames == 443 and seq.fps == 120.0
    assert "dropped" in seq.issues


@needs_data
def test_real_skeletons_have_a_plausible_rest_stature():
    for asf in sorted(DATA.glob("*/*.asf")):
        sk = read_asf(asf)
        rest = sk.rest_positions()
        stature = rest[:, 1].max() - rest[:, 1].min()  # toes to the top of the head
        assert 1.4 < stature < 2.0, (asf, stature)
        assert sk.metres_per_unit == pytest.approx(M)
