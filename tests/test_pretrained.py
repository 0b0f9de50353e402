"""The shipped pretrained prior (priors.pretrained): present, described, used by ``track``
when no prior is given, and rebuilt only as documented."""
from __future__ import annotations

import json

import numpy as np
import pytest

from priors.base import fitted_frame_rate
from priors.pretrained import HELD_OUT, PRETRAINED, load_pretrained, provenance
from tracker import body
from tracker.cli import main
from tracker.io import save_npz
from tracker.synthetic import generate, make_subject


def test_the_shipped_prior_is_small_and_says_what_it_was_fitted_on():
    assert PRETRAINED.is_file() and PRETRAINED.stat().st_size < 2_000_000
    prov = provenance()
    assert prov["subjects"] and all(s.startswith("cmu_") for s in prov["subjects"])   # no HDM05 (CC BY-SA)
    assert not set(prov["subjects"]) & set(HELD_OUT)
    assert prov["fps"] == 30.0 and prov["kinetrack"] and prov["pairs"] > 5000
    prior = load_pretrained(bones=body.BONES)
    assert fitted_frame_rate(prior) == 30.0
    assert prior.tail_weight == prov["tail"] and prior.inflation == prov["inflation"]
    assert prior.provenance_ == prov


def test_track_without_a_prior_uses_the_shipped_one(tmp_path, capsys):
    seq = tmp_path / "walk.npz"
    save_npz(generate(make_subject(11), "walk", 2.0, 30.0, np.random.default_rng(0)), seq)
    out = tmp_path / "t.json"
    assert main(["track", str(seq), "--particles", "20", "--frames", "6", "--json", str(out)]) == 0
    err = capsys.readouterr().err
    assert "prior: the shipped pretrained prior (limbs fitted on" in err and "no --data" not in err
    assert json.loads(out.read_text())["prior"] == "pretrained"
    # at another frame rate it is refused, saying both
    assert main(["track", str(seq), "--particles", "20", "--frames", "6", "--fps", "60"]) == 2
    assert "fitted at 30 frames/s, but the tracking runs at 60" in capsys.readouterr().err


@pytest.mark.parametrize("extra, message", [
    ([], "--pretrained: give --data DIR"),
    (["--data", "DATA", "--prior", "gfmm"], "leave out --prior and --fps"),
    (["--data", "DATA", "--fps", "60"], "leave out --prior and --fps"),
])
def test_rebuilding_the_shipped_prior_takes_only_its_own_settings(tmp_path, capsys, extra, message):
    args = ["fit", "--pretrained", "--out", str(tmp_path / "p.npz")] + [str(tmp_path) if a == "DATA" else a
                                                                       for a in extra]
    assert main(args) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "p.npz").exists()


def test_fit_without_a_prior_or_an_output_says_what_it_needs(capsys):
    assert main(["fit", "--prior", "limbs"]) == 2
    assert "fit needs --prior NAME and --out MODEL.npz (or --pretrained)" in capsys.readouterr().err
