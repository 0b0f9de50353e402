"""Saving and loading fitted priors: ``.npz`` arrays plus one JSON metadata record.

Files are read with ``allow_pickle=False``; the metadata names the kind of prior, the
format version and the skeleton's bone names, so a file of another version, another kind
or another skeleton is refused with a message instead of being misread.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Sequence

import numpy as np

__all__ = ["save_arrays", "load_arrays", "load_prior", "save_prior", "pack", "unpack"]


def save_arrays(path: str | Path, metadata: dict, arrays: dict[str, np.ndarray]) -> Path:
    """Write ``arrays`` and ``metadata`` (as the JSON string ``metadata``) to ``path``,
    atomically: a full disk or a killed process leaves any earlier file at ``path`` as it
    was (:func:`observations.atomic.atomic_write`)."""
    path = Path(path)
    if path.suffix != ".npz":
        raise ValueError(f"{path}: a model file must end in .npz")
    if not path.parent.exists():
        raise FileNotFoundError(f"{path.parent}: no such directory")
    from observations.atomic import atomic_write

    with atomic_write(path, "wb") as f:      # a failed write leaves the old model whole
        np.savez(f, metadata=np.array(json.dumps(metadata)), **arrays)
    return path


def read_metadata(path: str | Path) -> tuple[dict, dict[str, np.ndarray]]:
    """Read any file written by :func:`save_arrays`; ``ValueError`` if it is not one."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such model file")
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except Exception as exc:  # zipfile, pickle refusal, truncation: all mean "not ours"
        raise ValueError(f"{path}: not a kinetrack model file ({exc})") from exc
    if "metadata" not in arrays:
        raise ValueError(f"{path}: not a kinetrack model file (no metadata record)")
    try:
        meta = json.loads(str(arrays.pop("metadata")))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: corrupt metadata record ({exc})") from exc
    if not isinstance(meta, dict) or "kind" not in meta or "format_version" not in meta:
        raise ValueError(f"{path}: metadata lacks 'kind' or 'format_version'")
    _check_arrays(path, arrays)
    fps = meta.get("fps")
    if fps is not None and not (isinstance(fps, (int, float)) and np.isfinite(fps) and fps > 0):
        raise ValueError(f"{path}: corrupt model (frame rate {fps!r})")
    return meta, arrays


def _check_arrays(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Refuse a model whose numbers cannot be a fitted prior's: a non-finite entry in any
    array, or mixture ``weights`` (any array whose name ends in ``weights``) that are
    negative, all zero or do not sum to 1."""
    for name, a in arrays.items():
        if a.dtype.kind in "fc" and not np.all(np.isfinite(a)):
            raise ValueError(f"{path}: corrupt model: array '{name}' holds NaN or infinite values")
        if name.split("/")[-1].endswith("weights") and a.dtype.kind in "fiu" and a.size:
            w = a.astype(float)
            total = w.sum(axis=-1)
            if np.any(w < 0) or not np.allclose(total, 1.0, rtol=0, atol=1e-6):
                raise ValueError(f"{path}: corrupt model: mixture weights '{name}' are negative or do not "
                                 f"sum to 1 (sum {np.round(np.ravel(total)[:3], 6).tolist()})")


def load_arrays(path, kind: str, version: int, bones: Sequence[str] | None = None):
    """Read a file of the given ``kind`` and ``version``; check the skeleton if ``bones``."""
    meta, arrays = read_metadata(path)
    if meta["kind"] != kind:
        raise ValueError(f"{path}: holds a '{meta['kind']}' prior, not '{kind}'")
    if meta["format_version"] != version:
        raise ValueError(f"{path}: model format version {meta['format_version']}, this kinetrack "
                         f"reads version {version}; refit the model")
    if bones is not None and list(meta.get("bones", [])) != list(bones):
        raise ValueError(f"{path}: model is for the skeleton {meta.get('bones')}, not {list(bones)}")
    return meta, arrays


def save_prior(prior, path: str | Path, provenance: dict | None = None) -> Path:
    """Save any fitted kinetrack prior (each implements ``save``), atomically.

    ``provenance`` (what it was fitted on and how: subjects, frame rate, settings, the
    kinetrack version) is stored in the metadata record and comes back as the loaded
    prior's ``provenance_``.
    """
    if provenance is None:
        return prior.save(path)
    meta, arrays = pack(prior)
    return save_arrays(path, {**meta, "provenance": provenance}, arrays)


def pack(prior) -> tuple[dict, dict[str, np.ndarray]]:
    """A fitted prior's record as ``(metadata, arrays)``, what its ``save`` writes, for a
    prior that holds others (:class:`priors.momentum.MomentumPrior`)."""
    import tempfile

    if not callable(getattr(prior, "save", None)):
        raise ValueError(f"a {type(prior).__name__} prior cannot be saved")
    with tempfile.TemporaryDirectory() as tmp:
        return read_metadata(prior.save(Path(tmp) / "part.npz"))


def unpack(metadata: dict, arrays: dict[str, np.ndarray], bones: Sequence[str] | None = None):
    """The prior of a record made by :func:`pack` (checked as :func:`load_prior` checks a file)."""
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        return load_prior(save_arrays(Path(tmp) / "part.npz", metadata, arrays), bones)


def load_prior(path: str | Path, bones: Sequence[str] | None = None):
    """Load a prior of whatever kind the file holds."""
    from priors.diffusion import GaussianDiffusion, LocalDiffusion
    from priors.factored import FactoredGFMM
    from priors.kinematic import GFMMPrior
    from priors.momentum import MomentumPrior
    from priors.tangent_gmm import TangentGMMPrior

    meta, _ = read_metadata(path)
    classes = {"gfmm": GFMMPrior, "diffusion": GaussianDiffusion, "local": LocalDiffusion,
               "factored": FactoredGFMM, "momentum": MomentumPrior, "sklearn": TangentGMMPrior}
    if meta["kind"] not in classes:
        raise ValueError(f"{path}: unknown prior kind '{meta['kind']}'")
    prior = classes[meta["kind"]].load(path, bones=bones)
    prior.provenance_ = meta.get("provenance")
    return prior
