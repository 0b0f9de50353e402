"""The prior registry: every kind saved and loaded through its record, the shipped priors,
unknown kinds, and the capabilities every prior declares."""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from priors import registry
from priors.base import BasePrior, default_manifold
from priors.manifold import BoneSpheres
from priors.persist import load_prior, pack, read_metadata, save_arrays, save_prior, unpack
from priors.registry import BUILTIN_KINDS, kinds, prior_class, register

ROOT = Path(__file__).resolve().parents[1]


def _triples(n: int = 400, seed: int = 0):
    """Three free bones moving by damped constant velocity: ``(manifold, previous,
    current, next)`` poses, ``(n, 3, 3)`` each."""
    rng = np.random.default_rng(seed)
    ref = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    m = default_manifold(ref[None])
    xs = [m.exp(0.3 * rng.standard_normal((1, m.dim)), ref[None])]
    xs.append(m.exp(0.05 * rng.standard_normal((1, m.dim)), xs[0]))
    for _ in range(n):
        tau = -m.log(xs[-2], xs[-1])
        xs.append(m.exp(0.8 * tau + 0.03 * rng.standard_normal((1, m.dim)), xs[-1]))
    xs = np.concatenate(xs)
    return m, xs[:-2], xs[1:-1], xs[2:]


def _fit(kind: str, m, prev, cur, nxt):
    """A small fitted prior of every built-in kind (non-default widths and tails, so that
    they are saved too)."""
    from priors.diffusion import GaussianDiffusion, LocalDiffusion
    from priors.factored import FactoredGFMM
    from priors.kinematic import GFMMPrior
    from priors.momentum import MomentumPrior

    if kind == "diffusion":
        return GaussianDiffusion(m).fit(cur, nxt)
    if kind == "local":
        return LocalDiffusion(m, inflation=1.5).fit(cur, nxt)
    if kind == "gfmm":
        return GFMMPrior(m, max_components=3, fps=30.0).fit(cur, nxt)
    if kind == "factored":
        return FactoredGFMM(m, max_components=2, fps=30.0, tail_weight=0.1).fit(cur, nxt)
    if kind == "sklearn":
        pytest.importorskip("sklearn")
        from priors.tangent_gmm import TangentGMMPrior

        return TangentGMMPrior(m, n_components=2, tail_weight=0.05, fps=30.0).fit(cur, nxt)
    if kind == "momentum":
        return MomentumPrior(LocalDiffusion(m), reset=0.3, inflation=1.2).fit(cur, nxt, prev)
    if kind == "gfmm+momentum":                  # a base with no local form, nested record of a mixture
        return MomentumPrior(GFMMPrior(m, max_components=2), reset=0.2).fit(cur, nxt, prev)
    raise AssertionError(f"no fixture for kind {kind!r}")


CASES = sorted(BUILTIN_KINDS) + ["gfmm+momentum"]


@pytest.fixture(scope="module")
def data():
    return _triples()


@pytest.fixture(scope="module")
def fitted(data):
    return {case: _fit(case, *data) for case in CASES}


def _draws(prior, data, n: int = 60):
    """Samples and log-densities for a fixed seed."""
    _, prev, cur, nxt = data
    kw = {"previous": prev[:n]} if prior.order == 2 else {}
    return (prior.sample(cur[:n], np.random.default_rng(5), **kw), prior.log_prob(cur[:n], nxt[:n], **kw))


def _assert_same_record(a, b):
    (meta_a, arrays_a), (meta_b, arrays_b) = a, b
    assert meta_a == meta_b
    assert sorted(arrays_a) == sorted(arrays_b)
    for name in arrays_a:
        x, y = np.asarray(arrays_a[name]), np.asarray(arrays_b[name])
        assert x.dtype == y.dtype and x.shape == y.shape, name
        np.testing.assert_array_equal(x, y, err_msg=name)


def _assert_same_prior(a, b, data):
    assert type(a) is type(b)
    _assert_same_record(a.to_record(), b.to_record())
    for x, y in zip(_draws(a, data), _draws(b, data)):
        np.testing.assert_array_equal(x, y)


# -- the registry --------------------------------------------------------------------------
def test_every_registered_kind_has_a_case_here(fitted):
    assert set(kinds()) == set(BUILTIN_KINDS)
    assert {p.record_kind for p in fitted.values()} == set(kinds())


def test_each_builtin_module_registers_exactly_the_kinds_declared_for_it():
    for kind, module in BUILTIN_KINDS.items():
        cls = prior_class(kind)
        assert cls.__module__ == module and cls.record_kind == kind
    registered = {k for k in kinds() if prior_class(k).__module__.startswith("priors.")}
    assert registered == set(BUILTIN_KINDS)


def test_an_unknown_kind_is_named_with_the_known_ones():
    with pytest.raises(ValueError, match=r"unknown prior kind 'magic'; the known kinds are diffusion, factored, "
                                         r"gfmm, local, momentum, sklearn"):
        prior_class("magic")
    with pytest.raises(ValueError, match="unknown prior kind"):
        prior_class(["not", "a", "string"])


def test_register_refuses_a_taken_kind_and_a_class_without_records():
    class Other(BasePrior):
        def to_record(self):
            return {}, {}

        @classmethod
        def from_record(cls, metadata, arrays, bones=None):
            return cls()

    with pytest.raises(ValueError, match=r"prior kind 'local' is already registered to "
                                         r"priors\.diffusion\.LocalDiffusion"):
        register("local")(Other)
    assert prior_class("local").__name__ == "LocalDiffusion" and Other.record_kind is None

    class NoRecords:
        pass

    with pytest.raises(TypeError, match="needs a to_record method"):
        register("no-records")(NoRecords)
    with pytest.raises(ValueError, match="non-empty string"):
        register("")


def test_a_prior_of_ones_own_is_saved_and_loaded_once_registered(monkeypatch, tmp_path):
    monkeypatch.setattr(registry, "_CLASSES", dict(registry._CLASSES))     # undone after the test

    @register("still")
    class Still(BasePrior):
        """Keeps every pose; its record is one number."""

        def __init__(self, level: float = 0.0) -> None:
            self.level = level

        def to_record(self):
            return {"kind": self.record_kind, "format_version": 1, "bones": []}, {"level": np.array([self.level])}

        @classmethod
        def from_record(cls, metadata, arrays, bones=None):
            return cls(float(arrays["level"][0]))

    path = save_prior(Still(2.5), tmp_path / "still.npz", provenance={"by": "hand"})
    back = load_prior(path)
    assert type(back) is Still and back.level == 2.5 and back.provenance_ == {"by": "hand"}
    assert "still" in kinds()


# -- every kind through a file and through its record ---------------------------------------------
@pytest.mark.parametrize("case", CASES)
def test_every_kind_round_trips_through_a_file(case, fitted, data, tmp_path):
    prior = fitted[case]
    provenance = {"subjects": ["synthetic"], "fps": 30.0, "case": case}
    path = save_prior(prior, tmp_path / "prior.npz", provenance=provenance)
    meta, arrays = read_metadata(path)
    record_meta, record_arrays = prior.to_record()
    assert meta == {**record_meta, "provenance": provenance}
    _assert_same_record((record_meta, record_arrays), (record_meta, arrays))
    m = data[0]
    back = load_prior(path, bones=m.names)
    assert back.provenance_ == provenance
    _assert_same_prior(prior, back, data)
    # a prior's own save and its class's load are the same file and the same prior
    again = type(prior).load(prior.save(tmp_path / "own.npz"), bones=m.names)
    assert again.provenance_ is None
    _assert_same_prior(prior, again, data)


@pytest.mark.parametrize("case", CASES)
def test_from_record_of_to_record_is_the_same_prior(case, fitted, data):
    prior = fitted[case]
    record = prior.to_record()
    back = type(prior).from_record(*record)
    _assert_same_record(record, back.to_record())
    _assert_same_prior(prior, back, data)
    assert unpack(*pack(prior)).to_record()[0] == record[0]


@pytest.mark.parametrize("case", CASES)
def test_a_record_of_another_kind_or_skeleton_is_refused(case, fitted):
    prior = fitted[case]
    meta, arrays = prior.to_record()
    with pytest.raises(ValueError, match=r"model is for the skeleton"):
        type(prior).from_record(meta, arrays, bones=("a", "b", "c"))
    with pytest.raises(ValueError, match=r"model format version 99, this kinetrack reads version 1"):
        type(prior).from_record({**meta, "format_version": 99}, arrays)
    other = "local" if prior.record_kind != "local" else "gfmm"
    with pytest.raises(ValueError, match=rf"holds a '{re.escape(prior.record_kind)}' prior, not '{other}'"):
        prior_class(other).from_record(meta, arrays)


def test_the_momentum_record_holds_its_components_records(fitted):
    prior = fitted["momentum"]
    meta, arrays = prior.to_record()
    for name in ("residual", "first"):
        part_meta, part_arrays = getattr(prior, name + "_").to_record()
        assert meta[name] == part_meta and part_meta["kind"] == "local"
        for key, value in part_arrays.items():
            np.testing.assert_array_equal(arrays[f"{name}.{key}"], value)
    assert meta["kind"] == "momentum" and meta["base_kind"] == "local" and prior.kind == "local+momentum"


def test_a_momentum_file_with_a_component_of_unknown_kind_names_the_file_and_the_kind(fitted, tmp_path):
    meta, arrays = fitted["momentum"].to_record()
    meta = {**meta, "first": {**meta["first"], "kind": "magic"}}
    path = save_arrays(tmp_path / "m.npz", meta, arrays)
    with pytest.raises(ValueError, match=rf"{re.escape(str(path))}: corrupt momentum model \(unknown prior kind "
                                         r"'magic'; the known kinds are "):
        load_prior(path)


# -- files ------------------------------------------------------------------------------------------
def test_an_unknown_kind_in_a_file_is_refused_naming_the_file_and_the_kind(tmp_path):
    path = save_arrays(tmp_path / "magic.npz", {"kind": "magic", "format_version": 1, "bones": ["a"]},
                       {"sigma": np.ones(2)})
    with pytest.raises(ValueError, match=rf"{re.escape(str(path))}: unknown prior kind 'magic'; the known kinds "
                                         r"are diffusion, factored, gfmm, local, momentum, sklearn"):
        load_prior(path)


def test_a_class_refuses_a_file_of_another_kind_naming_the_file(fitted, tmp_path):
    from priors.kinematic import GFMMPrior

    path = fitted["local"].save(tmp_path / "local.npz")
    with pytest.raises(ValueError, match=rf"{re.escape(str(path))}: holds a 'local' prior, not 'gfmm'"):
        GFMMPrior.load(path)


def test_a_prior_without_a_record_cannot_be_saved(tmp_path):
    with pytest.raises(ValueError, match="a object prior cannot be saved"):
        save_prior(object(), tmp_path / "x.npz")
    assert not (tmp_path / "x.npz").exists()


def test_the_shipped_priors_load_with_their_provenance_and_their_records_unchanged():
    from priors.pretrained import SHIPPED, load_pretrained, provenance
    from tracker import body

    for name, path in SHIPPED.items():
        meta, arrays = read_metadata(path)
        prior = load_pretrained(name, bones=body.BONES)
        assert type(prior) is prior_class(meta["kind"]) and prior.record_kind == meta["kind"]
        assert prior.provenance_ == provenance(name) == meta["provenance"]
        record_meta, record_arrays = prior.to_record()
        _assert_same_record(({**record_meta, "provenance": meta["provenance"]}, record_arrays), (meta, arrays))


def test_reading_a_file_imports_only_the_prior_it_holds():
    code = ("import sys; from priors.persist import load_prior; from priors.pretrained import SHIPPED; "
            "p = load_prior(SHIPPED['local']); "
            "print(type(p).__name__, sorted(m for m in ('priors.kinematic', 'priors.factored', 'priors.momentum', "
            "'priors.tangent_gmm', 'priors.gfmm') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["LocalDiffusion", "[]"]


# -- declared capabilities ------------------------------------------------------------------------
def test_every_prior_declares_order_factor_bones_and_manifold(fitted, data):
    m = data[0]
    for kind in kinds():
        cls = prior_class(kind)
        assert issubclass(cls, BasePrior)
        assert cls.order == (2 if kind == "momentum" else 1)
        assert cls.factor_bones is None or callable(cls.factor_bones)
    assert prior_class("gfmm").factor_bones is None                     # one mixture over the body
    for kind in ("diffusion", "local", "factored", "sklearn", "momentum"):
        assert callable(prior_class(kind).factor_bones)
    for case, prior in fitted.items():
        assert isinstance(prior.manifold_, BoneSpheres) and prior.manifold_.names == m.names, case
        if prior.factor_bones is not None:
            span = np.asarray(prior.factor_bones([0]), dtype=int)
            assert 0 in span and set(span.tolist()) <= set(range(m.n_bones)), case
    from priors.diffusion import LocalDiffusion
    from priors.kinematic import GFMMPrior
    from priors.momentum import MomentumPrior

    for unfitted in (LocalDiffusion(), GFMMPrior(), MomentumPrior(LocalDiffusion())):
        assert unfitted.manifold_ is None and unfitted.provenance_ is None
