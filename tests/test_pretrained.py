"""The shipped pretrained prior (priors.pretrained): present, described, used by ``track``
when no prior is given, and rebuilt only as documented."""
from __future__ import annotations

import json

import numpy as np
import pytest

from priors.base import fitted_frame_rate
from priors.pretrained import HELD_OUT, SHIPPED, load_pretrained, provenance
from tracker import body
from tracker.app.cli import main
from tracker.data.io import save_npz
from tracker.data.synthetic import generate, make_subject


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_the_shipped_priors_are_small_and_say_what_they_were_fitted_on(name):
    assert SHIPPED[name].is_file() and SHIPPED[name].stat().st_size < 2_000_000
    prov = provenance(name)
    assert prov["prior"] == name
    assert prov["subjects"] and all(s.startswith("cmu_") for s in prov["subjects"])   # no HDM05 (CC BY-SA)
    assert not set(prov["subjects"]) & set(HELD_OUT)
    assert prov["fps"] == 30.0 and prov["kinetrack"] and prov["pairs"] > 5000
    prior = load_pretrained(name, bones=body.BONES)
    assert prior.inflation == 1.0 and getattr(prior, "tail_weight", 0.0) == 0.0    # a preset sets its width
    assert prior.provenance_ == prov


def test_every_preset_prior_that_ships_matches_the_rate():
    from tracker import presets

    shipped = [p for p in presets.PRESETS.values() if p.prior in SHIPPED]
    assert {p.name for p in shipped} >= {"recommended", "realtime"}
    for p in shipped:
        assert fitted_frame_rate(load_pretrained(p.prior)) in (None, 30.0)


def test_track_without_a_prior_uses_the_shipped_one(tmp_path, capsys):
    seq = tmp_path / "walk.npz"
    save_npz(generate(make_subject(11), "walk", 2.0, 30.0, np.random.default_rng(0)), seq)
    out = tmp_path / "t.json"
    assert main(["track", str(seq), "--particles", "20", "--frames", "6", "--json", str(out)]) == 0
    err = capsys.readouterr().err
    assert "settings: preset recommended: prior limbs (tail 0.1, inflation 2), 20 particles" in err
    assert "prior: the shipped pretrained prior (limbs fitted on" in err and "no --data" not in err
    assert json.loads(out.read_text())["prior"] == "limbs (shipped)"
    # at another frame rate it is refused, saying both
    assert main(["track", str(seq), "--particles", "20", "--frames", "6", "--fps", "60"]) == 2
    assert "fitted at 30 frames/s, but the tracking runs at 60" in capsys.readouterr().err
    # a preset whose prior does not ship fits it, saying on what
    assert main(["track", str(seq), "--preset", "paper", "--particles", "20", "--frames", "6",
                 "--max-components", "3"]) == 0
    err = capsys.readouterr().err
    assert "settings: preset paper: prior gfmm, 20 particles, bootstrap" in err and "no --data" in err
    assert main(["track", str(seq), "--preset", "fastest"]) == 2
    assert "unknown preset 'fastest'; choose from recommended, realtime, accurate, paper" in capsys.readouterr().err


@pytest.mark.parametrize("extra, message", [
    ([], "--pretrained: give --data DIR"),
    (["--data", "DATA", "--prior", "gfmm"], "leave out --prior, --fps and --out"),
    (["--data", "DATA", "--fps", "60"], "leave out --prior, --fps and --out"),
    (["--data", "DATA", "--out", "OUT"], "leave out --prior, --fps and --out"),
])
def test_rebuilding_the_shipped_prior_takes_only_its_own_settings(tmp_path, capsys, extra, message):
    args = ["fit", "--pretrained"] + [str(tmp_path) if a == "DATA" else str(tmp_path / "p.npz") if a == "OUT"
                                      else a for a in extra]
    assert main(args) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "p.npz").exists()


def test_fit_without_a_prior_or_an_output_says_what_it_needs(capsys):
    assert main(["fit", "--prior", "limbs"]) == 2
    assert "fit needs --prior NAME and --out MODEL.npz (or --pretrained)" in capsys.readouterr().err
