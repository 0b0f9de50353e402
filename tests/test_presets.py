"""Presets: named, checked as the command line checks its options, and the priors they make
are the command line's."""
import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tracker import presets
from tracker.presets import PRESETS, Preset

ROOT = Path(__file__).resolve().parents[1]


def test_the_named_presets():
    assert list(PRESETS) == ["recommended", "realtime", "accurate", "paper"] == list(presets.names())
    for name, p in PRESETS.items():
        assert isinstance(p, Preset) and p.name == name and p.description
        assert presets.get(name) is p
        json.dumps(p.settings())
        assert name in p.summary()
    paper = presets.get("paper")
    assert (paper.prior, paper.proposal, paper.moves, paper.tail) == ("gfmm", "bootstrap", 0, None)
    rec, fast = presets.get("recommended"), presets.get("realtime")
    assert rec.proposal == fast.proposal == "partitioned" and rec.moves > fast.moves > 0
    assert fast.n_particles * fast.moves < rec.n_particles * rec.moves
    for p in (rec, fast):                   # what it measured, in its description
        assert "frames/s" in p.description and " mm " in p.description


def test_an_unknown_preset_lists_the_valid_ones():
    with pytest.raises(ValueError, match="unknown preset 'fast'; choose from recommended, realtime, accurate, paper"):
        presets.get("fast")
    with pytest.raises(ValueError, match="unknown preset"):
        presets.resolve("fast", moves=2)


def test_presets_are_frozen_and_replace_checks_the_fields():
    p = presets.get("recommended")
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.moves = 3
    q = p.replace(moves=3, n_particles=40)
    assert (q.moves, q.n_particles, q.prior) == (3, 40, p.prior) and p.moves != 3
    with pytest.raises(ValueError, match="unknown preset setting.*particles; choose from name"):
        p.replace(particles=3)


# every refusal of the command line, with its message (kinetrack track ... OPTION)
REFUSED = [
    (dict(moves=-1), ["--moves", "-1"]),
    (dict(n_particles=0), ["--particles", "0"]),
    (dict(tail=1.5), ["--tail", "1.5"]),
    (dict(inflation=0), ["--inflation", "0"]),
    (dict(proposal="annealed"), ["--proposal", "annealed"]),
    (dict(smooth="kalman"), ["--smooth", "kalman"]),
    (dict(anneal=-2), ["--anneal", "-2"]),
    (dict(anneal=2), ["--proposal", "partitioned", "--anneal", "2"]),
    (dict(prior="gfmm"), ["--prior", "gfmm", "--tail", "0.1"]),
    (dict(prior="nope", tail=None), ["--prior", "nope"]),
]


@pytest.mark.parametrize("override, argv", REFUSED, ids=[" ".join(a) for _, a in REFUSED])
def test_the_python_api_refuses_what_the_command_line_refuses_with_its_message(tmp_path, override, argv):
    with pytest.raises(ValueError) as exc:
        LIMBS.replace(**override)
    message = str(exc.value)
    rec = tmp_path / "walk.npz"
    if "--prior" in argv and "nope" in argv:                  # the name is checked once a recording is read
        from tracker.data.io import save_npz
        from tracker.data.synthetic import generate, make_subject

        save_npz(generate(make_subject(0), "walk", 0.5, 30.0, np.random.default_rng(0)), rec)
    cli = ["track", str(rec), "--prior", "limbs", "--frames", "2", *argv]
    out = subprocess.run([sys.executable, "-m", "tracker.app.cli", *cli], cwd=ROOT, capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 2, out.stderr
    assert message in out.stderr, (message, out.stderr)


#: The README's setting: the limb prior with its tail and width (a preset of the test's own).
LIMBS = Preset("limbs-10", "the README's setting", prior="limbs", tail=0.1, inflation=2.0, n_particles=100,
               proposal="partitioned", moves=10)


def test_resolve_applies_the_options_given():
    p = presets.resolve(LIMBS, particles=30, moves=None, tail=None, smooth="rts")
    assert (p.n_particles, p.moves, p.tail, p.smooth) == (30, 10, 0.1, "rts")
    assert presets.resolve("recommended") is presets.get("recommended")
    g = presets.resolve(LIMBS, prior="gfmm")                 # an untailed prior drops the preset's tail
    assert (g.prior, g.tail) == ("gfmm", None)
    assert presets.resolve("paper", prior="limbs", tail=0.2).tail == 0.2
    assert presets.resolve(LIMBS, prior="model.npz").tail == 0.1      # a model file may have one
    with pytest.raises(ValueError, match="unknown option.*n_particles; choose from prior"):
        presets.resolve("recommended", n_particles=3)
    assert set(presets.OPTIONS.values()) == {f.name for f in dataclasses.fields(Preset)} - {"name", "description"}


def _cli_args(*argv):
    from tracker.app.cli import build_parser

    return build_parser().parse_args(["track", "--prior", "x", *argv])


@pytest.mark.parametrize("kind", ["limbs", "factored", "gfmm", "local", "diffusion", "sklearn", "sklearn-limbs"])
def test_an_unfitted_prior_is_the_command_lines(kind):
    from tracker.app.fitting import inflate as _inflate, named_prior as _named_prior

    args = _cli_args("--tail", "0.1", "--inflation", "2") if kind in presets.TAILED else _cli_args("--inflation", "2")
    theirs = _named_prior(kind, args)
    _inflate([theirs], args)
    ours = presets.prior(kind, tail=args.tail, inflation=2.0)
    assert type(ours) is type(theirs)
    mine, cli = vars(ours), vars(theirs)
    cli.pop("verbose", None), mine.pop("verbose", None)        # the command line prints the GFMM's search
    assert mine == cli


def test_a_preset_names_its_prior_with_its_tail_and_width():
    p = presets.prior(LIMBS)
    assert (p.tail_weight, p.inflation, p.groups) == (0.1, 2.0, presets.LIMB_PARAMS["groups"])
    assert LIMBS.make_prior().tail_weight == 0.1
    assert presets.prior(LIMBS, tail=0.3).tail_weight == 0.3
    rec = presets.get("recommended")
    assert type(presets.prior("recommended")) is type(presets.prior(rec.prior))
    assert presets.prior("recommended").inflation == (rec.inflation or 1.0)
    with pytest.raises(ValueError, match="--prior: unknown prior 'limb'"):
        presets.prior("limb")
    with pytest.raises(ValueError, match="--tail: only the products of mixtures"):
        presets.prior("local", tail=0.1)
    m = presets.prior("limbs+momentum", tail=0.1, inflation=2)
    assert (m.base.tail_weight, m.inflation, m.reset) == (0.1, 2.0, 0.25)


def test_fit_prior_fits_as_the_command_line_does(tmp_path):
    """The limb prior fitted from Python and by ``kinetrack track``'s path agree to the last digit."""
    from tracker.app.fitting import fit_named_prior as _fit_named_prior, inflate as _inflate, prepared as _prepared
    from tracker.data.synthetic import make_corpus

    seqs = make_corpus(n_subjects=1, seconds=2.0)
    args = _cli_args("--tail", "0.1", "--inflation", "2", "--max-components", "2")
    theirs = _fit_named_prior("limbs", _prepared(seqs, 30.0, progress=False), args, log=lambda *_: None)
    _inflate([theirs], args)
    ours = presets.fit_prior("limbs", seqs, tail=0.1, inflation=2.0, max_components=2)
    a, b = theirs.save(tmp_path / "cli.npz"), ours.save(tmp_path / "api.npz")
    with np.load(a) as za, np.load(b) as zb:
        assert za.files == zb.files
        for k in za.files:
            assert np.array_equal(za[k], zb[k]), k
    from tracker.data.dataset import prepare

    d = prepare(seqs[0], 30.0).directions[:5]
    assert np.array_equal(ours.sample(d, np.random.default_rng(1)), theirs.sample(d, np.random.default_rng(1)))


def test_fit_prior_reads_a_corpus_folder_and_refuses_nothing_to_fit(tmp_path):
    from tracker.data.io import save_npz
    from tracker.data.synthetic import generate, make_subject

    (tmp_path / "s1").mkdir()
    for i, action in enumerate(["walk", "wave"]):
        rec = generate(make_subject(3), action, 1.5, 30.0, np.random.default_rng(i))
        save_npz(rec, tmp_path / "s1" / f"{action}.npz")
    p = presets.fit_prior("local", tmp_path)
    assert p.sample(np.asarray(p.manifold_.reference)[None], np.random.default_rng(0)).shape == (1, 14, 3)
    with pytest.raises(ValueError, match="recordings: nothing to fit"):
        presets.fit_prior("local", [])
    with pytest.raises(FileNotFoundError, match="no such directory"):
        presets.fit_prior("local", tmp_path / "missing")


def test_the_presets_import_neither_the_command_line_nor_a_prior():
    code = ("import sys; import tracker.presets as p; p.get('recommended').replace(moves=2); "
            "bad = [m for m in ('tracker.app.cli', 'priors.kinematic', 'priors.factored', 'tracker.filter.particle') "
            "if m in sys.modules]; print(bad); sys.exit(1 if bad else 0)")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr
