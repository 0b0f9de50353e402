"""Saving and loading fitted priors: ``.npz`` arrays plus one JSON metadata record.

Every prior gives its fitted state as a *record*, ``(metadata, arrays)``
(``to_record``), and is rebuilt from one by its class (``from_record``,
:class:`priors.base.BasePrior`).  This module holds the file format of a record: an
atomic write of the arrays with the metadata as one JSON string, the reading, and the
checks every file passes (no NaN or infinite numbers, mixture weights that are a
distribution, a positive frame rate).  :func:`load_prior` finds the class of the
file's ``kind`` through :mod:`priors.registry`; no prior module is imported here.

Files are read with ``allow_pickle=False``; the metadata names the kind of prior, the
format version and the skeleton's bone names, so a file of another version, another kind
or another skeleton is refused with a message instead of being misread.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from priors.registry import prior_class

__all__ = ["save_arrays", "read_metadata", "load_arrays", "check_record", "load_prior", "save_prior", "pack",
           "unpack", "read_prior"]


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


def check_record(metadata: dict, kind: str, version: int, bones: Sequence[str] | None = None) -> None:
    """Refuse a record of another kind, format version or skeleton.

    Parameters
    ----------
    metadata : dict
        The record's metadata.
    kind, version : str, int
        What the reader reads.
    bones : sequence of str, optional
        The skeleton's bone names, checked when given.

    Raises
    ------
    ValueError
        Saying which differs; a file's reader prefixes its path.
    """
    if metadata.get("kind") != kind:
        raise ValueError(f"holds a '{metadata.get('kind')}' prior, not '{kind}'")
    if metadata.get("format_version") != version:
        raise ValueError(f"model format version {metadata.get('format_version')}, this kinetrack "
                         f"reads version {version}; refit the model")
    if bones is not None and list(metadata.get("bones", [])) != list(bones):
        raise ValueError(f"model is for the skeleton {metadata.get('bones')}, not {list(bones)}")


def load_arrays(path: str | Path, kind: str, version: int,
                bones: Sequence[str] | None = None) -> tuple[dict, dict[str, np.ndarray]]:
    """Read a file of the given ``kind`` and ``version``; check the skeleton if ``bones``
    (:func:`check_record`, the message prefixed with the path)."""
    meta, arrays = read_metadata(path)
    try:
        check_record(meta, kind, version, bones)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from exc
    return meta, arrays


def pack(prior: Any) -> tuple[dict, dict[str, np.ndarray]]:
    """A fitted prior's record: what its file holds.

    Parameters
    ----------
    prior : object
        A fitted prior with ``to_record``.

    Returns
    -------
    metadata : dict
    arrays : dict of str to ndarray

    Raises
    ------
    ValueError
        The prior cannot be saved: it has no ``to_record``, or its ``save`` is not
        callable (a class sets ``save = None`` to say so).
    """
    opted_out = hasattr(prior, "save") and not callable(prior.save)
    if opted_out or not callable(getattr(prior, "to_record", None)):
        raise ValueError(f"a {type(prior).__name__} prior cannot be saved")
    return prior.to_record()


def unpack(metadata: dict, arrays: dict[str, np.ndarray], bones: Sequence[str] | None = None) -> Any:
    """The prior of a record made by :func:`pack`.

    Parameters
    ----------
    metadata : dict
    arrays : dict of str to ndarray
    bones : sequence of str, optional
        The skeleton's bone names, checked when given.

    Returns
    -------
    object
        The prior, built by the class of the record's ``kind``
        (:func:`priors.registry.prior_class`).

    Raises
    ------
    ValueError
        An unknown kind, another format version or skeleton, a corrupt record.
    """
    if not isinstance(metadata, dict):
        raise ValueError(f"a record's metadata must be an object, got {type(metadata).__name__}")
    return prior_class(metadata.get("kind")).from_record(metadata, arrays, bones)


def save_prior(prior: Any, path: str | Path, provenance: dict | None = None) -> Path:
    """Save any fitted kinetrack prior, atomically.

    Parameters
    ----------
    prior : object
        A fitted prior (:func:`pack`).
    path : str or Path
        The ``.npz`` file to write.
    provenance : dict, optional
        What it was fitted on and how (subjects, frame rate, settings, the kinetrack
        version): stored in the metadata record, and the loaded prior's ``provenance_``.

    Returns
    -------
    Path
        ``path``.
    """
    meta, arrays = pack(prior)
    if provenance is not None:
        meta = {**meta, "provenance": provenance}
    return save_arrays(path, meta, arrays)


def read_prior(path: str | Path, bones: Sequence[str] | None = None, cls: type | None = None) -> Any:
    """The prior in a model file.

    Parameters
    ----------
    path : str or Path
        A file written by :func:`save_prior` (or a prior's ``save``).
    bones : sequence of str, optional
        The skeleton's bone names, checked when given.
    cls : type, optional
        The class to build it; ``None``: the class of the file's kind
        (:func:`priors.registry.prior_class`).

    Returns
    -------
    object
        The prior; its ``provenance_`` is the file's provenance record, or ``None``.

    Raises
    ------
    FileNotFoundError
        No such file.
    ValueError
        Naming the file: not a model file, a corrupt one, an unknown kind (and the known
        ones), another kind than ``cls``'s, another format version or skeleton.
    """
    meta, arrays = read_metadata(path)
    try:
        prior = (prior_class(meta["kind"]) if cls is None else cls).from_record(meta, arrays, bones)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from exc
    prior.provenance_ = meta.get("provenance")
    return prior


def load_prior(path: str | Path, bones: Sequence[str] | None = None) -> Any:
    """Load a prior of whatever kind the file holds (:func:`read_prior`)."""
    return read_prior(path, bones)
