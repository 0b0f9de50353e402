"""The shared motion-capture corpus: every file parses, known issues, the body model on real data.

The corpus (../shared/data/mocap, or $KINETRACK_DATA) is parsed once per module, without
the user's cache (a few seconds on two cores).
"""
from __future__ import annotations

import os
import warnings
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tracker import body
from tracker.data.io import (TruncatedFrameWarning, corpus_files, load_corpus, read_amc, read_asf,
                        read_index, resample)
from tracker.data.io.acclaim import landmarks

DATA = Path(os.environ.get("KINETRACK_DATA") or
            Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "mocap").resolve()
pytestmark = pytest.mark.skipif(not (DATA / "index.csv").is_file(),
                                reason=f"shared mocap corpus not found at {DATA}")
RIGID = [b for b in range(body.N_BONES) if body.BONES[b] not in ("spine", "head")]


@pytest.fixture(scope="module")
def corpus():
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("KINETRACK_CACHE", "off")
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            seqs = load_corpus(DATA)
    return seqs, caught


@pytest.fixture(scope="module")
def by_name(corpus):
    return {s.name: s for s in corpus[0]}


def test_every_indexed_file_parses_with_the_index_metadata(corpus):
    seqs, caught = corpus
    index = read_index(DATA)
    assert len(seqs) == len(index) == 223
    for s, (rel, e) in zip(seqs, index.items()):
        assert Path(s.source) == DATA / rel
        assert (s.subject, s.action, s.fps) == (e.subject, e.action, e.fps)
        expected = e.frames - 1 if rel == "cmu_64/64_golf01.amc" else e.frames
        assert s.n_frames == expected, rel
    assert sum(s.n_frames for s in seqs) == 95030 - 1
    assert {s.fps for s in seqs if s.subject == "cmu_87"} == {60.0}
    # the only warning: the truncated last frame of the golf swing
    assert [type(w.message) for w in caught] == [TruncatedFrameWarning]
    assert "64_golf01.amc: the last frame (444" in str(caught[0].message)


def test_known_bad_files_behave_as_documented(by_name):
    golf = by_name["64_golf01"]
    assert golf.n_frames == 443 and "dropped" in golf.issues and "444" in golf.issues
    # the right-hip flip of 05_05 is kept (not silently dropped) and described in issues
    flip = by_name["05_05"]
    assert flip.n_frames == 915 and "20 m/s" in flip.issues
    speed = np.linalg.norm(np.diff(flip.positions, axis=0), axis=-1) * flip.fps
    rknee = body.JOINT_INDEX["rknee"]
    assert speed[321, rknee] > 20 and speed[873, rknee] > 20   # frames 322->323, 874->875
    assert np.percentile(speed[:, rknee], 50) < 2
    # 135_08 is a calibration pose with almost no motion
    calm = by_name["135_08"]
    assert (np.linalg.norm(np.diff(calm.positions, axis=0), axis=-1) * calm.fps).max() < 0.2
    assert all(s.issues == "" for s in by_name.values() if s.name not in
               {"64_golf01", "05_05"} and not read_index(DATA)[f"{s.subject}/{s.name}.amc"].issues)


def test_subject_selection(corpus):
    files = corpus_files(DATA, subjects=["cmu_87", "cmu_07"])
    assert [p.name for p, _ in files] == ["07_03.amc", "87_backflip.amc"]
    assert [kw["fps"] for _, kw in files] == [120.0, 60.0]
    with pytest.raises(ValueError, match="no subject cmu_99"):
        corpus_files(DATA, subjects=["cmu_99"])


def test_compose_inverts_decompose_on_every_subject(corpus):
    subjects = defaultdict(list)
    for s in corpus[0]:
        subjects[s.subject].append(s)
    assert len(subjects) == 10
    for name, seqs in subjects.items():
        x = np.concatenate([s.positions for s in seqs])
        dec = body.decompose(x, name)
        assert np.abs(body.compose(*dec) - x).max() < 1e-9, name


def test_bone_directions_are_invariant_to_a_global_rigid_motion(by_name):
    rng = np.random.default_rng(0)
    for name in ("131_09", "HDM_bk_lieDownFloor_007_120", "87_backflip"):
        x = by_name[name].positions
        q = Rotation.random(random_state=int(rng.integers(1 << 31))).as_matrix()
        c = rng.normal(size=3) * 5
        y = x @ q.T + c
        a, b = body.decompose(x), body.decompose(y)
        np.testing.assert_allclose(b.directions, a.directions, atol=1e-9)
        np.testing.assert_allclose(b.lengths, a.lengths, atol=1e-9)
        np.testing.assert_allclose(b.rotation, q @ a.rotation, atol=1e-9)
        np.testing.assert_allclose(b.translation, a.translation @ q.T + c, atol=1e-9)


def test_bone_lengths_are_constant_except_the_multi_segment_bones(corpus, by_name):
    for s in corpus[0]:
        L = body.decompose(s.positions).lengths
        spread = L.max(axis=0) - L.min(axis=0)
        assert spread[RIGID].max() < 1e-9, s.name            # single Acclaim chains: rigid
        assert spread[body.BONE_INDEX["head"]] < 0.02, s.name  # lower + upper neck
        # lower back + upper back + thorax: the chord shortens when the back bends, by up to
        # ~14 cm in HDM05's floor and lying-down motions
        assert spread[body.BONE_INDEX["spine"]] < 0.15, s.name
    walk = body.decompose(by_name["131_01"].positions).lengths
    assert 0.001 < np.ptp(walk[:, body.BONE_INDEX["spine"]]) < 0.06


def test_plausible_body_sizes(corpus):
    heights = defaultdict(list)
    for s in corpus[0]:
        L = body.subject_lengths(body.decompose(s.positions).lengths)
        legs = L[body.BONE_INDEX["lthigh"]] + L[body.BONE_INDEX["lshin"]]
        assert 0.7 < legs < 1.0, s.name
        assert abs(legs - L[body.BONE_INDEX["rthigh"]] - L[body.BONE_INDEX["rshin"]]) < 0.03
        p = s.positions
        heights[s.subject].append(p[:, 8, 1] - np.minimum(p[:, 3, 1], p[:, 6, 1]))
    for subject, h in heights.items():
        # head centre above the lower ankle when standing: stature minus ~0.2 m
        assert 1.2 < np.percentile(np.concatenate(h), 95) < 1.8, subject
    for asf in sorted(DATA.glob("*/*.asf")):
        rest = read_asf(asf).rest_positions()
        assert 1.4 < rest[:, 1].max() - rest[:, 1].min() < 2.0, asf  # toes to top of head


def test_left_is_on_the_subjects_left(corpus):
    """Independent of the labels: the feet say where the front is, Y says where up is."""
    for subject in sorted({s.subject for s in corpus[0]}):
        s = next(x for x in corpus[0] if x.subject == subject)
        sk = read_asf(next(Path(s.source).parent.glob("*.asf")))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", TruncatedFrameWarning)
            m = read_amc(s.source, sk)
        J = sk.forward_kinematics(m.root, m.angles)
        row = {n: i for i, n in enumerate(sk.joint_names)}
        fwd = sum(J[:, row[f"{k}toes"]] - J[:, row[f"{k}tibia"]] for k in "lr")
        fwd[:, 1] = 0.0
        left = np.cross([0.0, 1.0, 0.0], fwd)
        p = landmarks(sk, J)
        R = body.decompose(p).rotation
        upright = R[:, 1, 1] > 0.9                        # spine within ~25 deg of vertical
        assert upright.sum() > 50, subject
        side = np.einsum("ti,ti->t", p[:, 1] - p[:, 4], left)[upright]
        ahead = np.einsum("ti,ti->t", R[:, :, 0], fwd)[upright]
        # a golf swing turns the hips ~90 deg away from the feet; a swapped left/right
        # would give the opposite sign in most frames
        assert np.mean(side > 0) > 0.8, subject              # left hip on the left
        assert np.mean(ahead > 0) > 0.8, subject             # the body frame looks forward


def test_resampling_real_sequences_to_the_working_rate(by_name):
    s = by_name["131_02"]
    r = resample(s)
    assert r.fps == 30.0 and r.n_frames == (s.n_frames - 1) // 4 + 1
    np.testing.assert_allclose(r.positions, s.positions[::4], atol=1e-9)
    flip = resample(by_name["87_backflip"], 24)  # 60 -> 24 Hz: between recorded frames
    L = body.decompose(flip.positions).lengths
    assert (L.max(0) - L.min(0))[RIGID].max() < 1e-9


def test_the_default_data_root_is_the_shared_folder_beside_the_checkout(monkeypatch):
    from tracker.data.io import default_data_root

    monkeypatch.delenv("KINETRACK_DATA", raising=False)
    beside = (Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "mocap").resolve()
    assert default_data_root() == (beside if beside.is_dir() else None)
