"""``.npz`` storage of a :class:`Sequence`: the positions and a JSON metadata string.

Keys: ``positions`` ``(T, 15, 3)`` float64 metres, ``fps`` (scalar) and ``metadata`` (a
JSON object with ``format``, ``version``, ``joints``, ``subject``, ``action``, ``name``,
``source``, ``issues`` and ``meta``).  Files are read with ``allow_pickle=False``.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from tracker import body
from tracker.data.io.sequence import Sequence

__all__ = ["save_npz", "load_npz"]

FORMAT = "kinetrack.sequence"
VERSION = 1


def save_npz(seq: Sequence, path: str | Path) -> Path:
    """Write ``seq`` to ``path`` (the name is kept as given); return the path."""
    path = Path(path)
    meta = {
        "format": FORMAT, "version": VERSION, "joints": list(body.JOINTS),
        "subject": seq.subject, "action": seq.action, "name": seq.name,
        "source": seq.source, "issues": seq.issues, "meta": seq.meta,
    }
    try:
        text = json.dumps(meta)
    except TypeError as exc:
        raise ValueError(f"{path}: Sequence.meta must be JSON-serialisable ({exc})") from None
    with open(path, "wb") as f:
        np.savez(f, positions=np.asarray(seq.positions, dtype=float), fps=np.float64(seq.fps),
                 metadata=np.array(text))
    return path


def load_npz(path: str | Path, fps: float | None = None) -> Sequence:
    """Read a sequence written by :func:`save_npz`.

    Parameters
    ----------
    path : str or Path
    fps : float, optional
        Overrides the stored frame rate.

    Raises
    ------
    ValueError
        Not such a file: keys missing, metadata not JSON, another joint set.
    """
    path = Path(path)
    src = str(path)
    if not path.is_file():
        raise FileNotFoundError(f"npz file not found: {src}")
    try:
        with np.load(path, allow_pickle=False) as z:
            files = set(z.files)
            arrays = {k: z[k] for k in ("positions", "fps", "metadata") if k in files}
    except Exception as exc:
        raise ValueError(f"{src}: not a readable .npz file ({exc})") from None
    missing = [k for k in ("positions", "fps", "metadata") if k not in arrays]
    if missing:
        raise ValueError(f"{src}: not a kinetrack sequence (missing {', '.join(missing)})")
    positions = arrays["positions"]
    stored_fps = float(arrays["fps"])
    text = str(arrays["metadata"])
    try:
        meta = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{src}: the metadata is not JSON ({exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise ValueError(f"{src}: not a kinetrack sequence (format {meta.get('format')!r})"
                         if isinstance(meta, dict) else f"{src}: metadata is not an object")
    if tuple(meta.get("joints", ())) != body.JOINTS:
        raise ValueError(f"{src}: stored for joints {meta.get('joints')}, expected {body.JOINTS}")
    extra = dict(meta.get("meta") or {})
    if meta.get("source") and meta["source"] != src:
        extra.setdefault("converted_from", meta["source"])
    return Sequence(positions, stored_fps if fps is None else fps,
                    subject=meta.get("subject", ""), action=meta.get("action", ""),
                    name=meta.get("name", path.stem), source=src,
                    issues=meta.get("issues", ""), meta=extra)
