"""A person's bone lengths from a file (:mod:`tracker.skeleton`, ``track --skeleton``):
every form read back to the lengths written, real motion capture measured, bad files
refused naming the file and the bone."""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from tracker import body
from tracker.body import BONES
from tracker.data.dataset import prepare
from tracker.data.io import load_sequence, save_npz
from tracker.data.synthetic import generate, make_subject
from tracker.skeleton import check_lengths, load_lengths, save_lengths

DATA = Path(os.environ.get("KINETRACK_DATA") or
            Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "mocap").resolve()


@pytest.fixture(scope="module")
def walk():
    return generate(make_subject(7), "walk", 1.0, 30.0, np.random.default_rng(0))


def test_json_round_trip(tmp_path, walk):
    lengths = prepare(walk, 30.0).lengths
    path = save_lengths(tmp_path / "me.json", lengths)
    data = json.loads(path.read_text())
    assert list(data["bones"]) == list(BONES) and data["units"] == "m"
    assert np.allclose(load_lengths(path), lengths, atol=1e-6)


def test_a_tracks_estimates_give_the_lengths_it_tracked_with(tmp_path, walk):
    from tracker.estimates import TrackEstimates

    dec = body.decompose(walk.positions, "walk")
    T = len(walk.positions)
    lengths = body.subject_lengths(dec.lengths) * 1.03            # not the recording's own
    est = TrackEstimates(walk.positions, np.full((T, 15), 0.01), dec.rotation, dec.translation, dec.directions,
                         np.zeros(T), np.zeros(T, bool), np.zeros(T, bool), 30.0, lengths, {})
    est.save(tmp_path / "track.npz")
    assert np.array_equal(load_lengths(tmp_path / "track.npz"), lengths)


def test_a_recording_gives_its_bones_median_lengths(tmp_path, walk):
    save_npz(walk, tmp_path / "walk.npz")
    assert np.allclose(load_lengths(tmp_path / "walk.npz"), prepare(walk, None).lengths)


@pytest.mark.skipif(not (DATA / "index.csv").is_file(), reason=f"shared mocap corpus not found at {DATA}")
def test_real_motion_capture_is_measured():
    """An Acclaim take of the corpus (its ASF found beside it): the lengths are its
    prepared lengths, and the skeleton stands as tall as a person."""
    from tracker.filter.initialise import skeleton_height

    amc = DATA / "cmu_131" / "131_01.amc"
    lengths = load_lengths(amc)
    assert np.allclose(lengths, prepare(load_sequence(amc), None).lengths)
    assert 1.4 < skeleton_height(lengths) < 2.0
    assert np.isclose(lengths[BONES.index("lthigh")], lengths[BONES.index("rthigh")], rtol=0.1)


def _bones(**changes):
    from tracker.filter.initialise import DEFAULT_LENGTHS

    bones = {name: float(v) for name, v in zip(BONES, DEFAULT_LENGTHS)}
    bones.update(changes)
    return {"bones": {k: v for k, v in bones.items() if v is not None}}


@pytest.mark.parametrize("content, message", [
    (_bones(lshin=None), "missing lshin"),
    (_bones(ltail=0.2), "unknown ltail"),
    (_bones(lthigh=-0.4), "bone 'lthigh' is -0.4 m; expected 0.01 to 1.0 m"),
    (_bones(head=True), "bone 'head' is True; expected metres"),
    (_bones(spine="0.5"), "bone 'spine' is '0.5'; expected metres"),
    (_bones(lthigh=0.9, rthigh=0.9, lshin=0.9, rshin=0.9, spine=0.9), "stands 3.06 m"),
    ({"lengths": [0.1] * 14}, 'expected an object with "bones"'),
])
def test_bad_json_is_refused_naming_the_file_and_bone(tmp_path, content, message):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(content))
    with pytest.raises(ValueError, match="--skeleton .*bad.json") as e:
        load_lengths(path)
    assert message in str(e.value)


def test_other_bad_files_are_refused(tmp_path):
    with pytest.raises(FileNotFoundError, match="--skeleton .*missing.json: no such file"):
        load_lengths(tmp_path / "missing.json")
    (tmp_path / "s.txt").write_text("0.1")
    with pytest.raises(ValueError, match="unknown skeleton file .txt"):
        load_lengths(tmp_path / "s.txt")
    (tmp_path / "s.json").write_text("{")
    with pytest.raises(ValueError, match="not JSON"):
        load_lengths(tmp_path / "s.json")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(ValueError, match="neither a track's estimates .* nor a recording"):
        load_lengths(tmp_path / "other.npz")
    with pytest.raises(ValueError, match="expected 14 bone lengths"):
        check_lengths(np.ones(13), "here")
    with pytest.raises(ValueError, match="written as .json"):
        save_lengths(tmp_path / "s.yaml", np.full(14, 0.2))
