"""The corpus index: ``index.csv`` at the root of a corpus of ``<subject>/<file>`` folders.

Columns used (others are kept in :attr:`IndexEntry.extra`): ``file`` (path relative to
the root, required), ``subject``, ``trial``, ``action``, ``fps``, ``frames``,
``skeleton``, ``dataset`` and ``issues`` (free text describing known problems of the
recording; the readers pass it on as :attr:`tracker.data.io.Sequence.issues`).
"""
from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["IndexEntry", "read_index", "index_entry_for", "INDEX_NAME"]

INDEX_NAME = "index.csv"


@dataclass(frozen=True)
class IndexEntry:
    """One row of ``index.csv``."""

    file: str
    subject: str = ""
    trial: str = ""
    action: str = ""
    fps: float | None = None
    frames: int | None = None
    skeleton: str = ""
    dataset: str = ""
    issues: str = ""
    line: int = 0
    extra: dict[str, str] = field(default_factory=dict, compare=False, hash=False)


_CACHE: dict[str, tuple[float, int, dict[str, IndexEntry]]] = {}
_KNOWN = {"file", "subject", "trial", "action", "fps", "frames", "skeleton", "dataset", "issues"}


def _number(text: str, kind, path: Path, line: int, col: str):
    text = text.strip()
    if not text:
        return None
    try:
        v = kind(text)
    except ValueError:
        raise ValueError(f"{path}:{line}: column '{col}' is not a number: {text!r}") from None
    if kind is float and not (v > 0 and v < float("inf")):
        raise ValueError(f"{path}:{line}: column '{col}' must be positive, got {text!r}")
    return v


def read_index(path: str | Path) -> dict[str, IndexEntry]:
    """Read an ``index.csv`` (a file, or a folder holding one).

    Returns
    -------
    dict[str, IndexEntry]
        Keyed by the ``file`` column (a POSIX path relative to the index's folder), in
        file order.

    Raises
    ------
    FileNotFoundError
        No such index.
    ValueError
        No ``file`` column, a duplicate file, or a non-numeric ``fps``/``frames`` (naming
        the line).
    """
    path = Path(path)
    if path.is_dir():
        path = path / INDEX_NAME
    if not path.is_file():
        raise FileNotFoundError(f"corpus index not found: {path}")
    st = path.stat()
    key = str(path.resolve())
    hit = _CACHE.get(key)
    if hit is not None and hit[0] == st.st_mtime and hit[1] == st.st_size:
        return hit[2]
    out: dict[str, IndexEntry] = {}
    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        if reader.fieldnames is None or "file" not in reader.fieldnames:
            raise ValueError(f"{path}: the index has no 'file' column")
        for row in reader:
            line = reader.line_num
            file = (row.get("file") or "").strip().replace("\\", "/")
            if not file:
                raise ValueError(f"{path}:{line}: empty 'file' column")
            if file in out:
                raise ValueError(f"{path}:{line}: file {file!r} is listed twice "
                                 f"(first on line {out[file].line})")
            out[file] = IndexEntry(
                file=file,
                subject=(row.get("subject") or "").strip(),
                trial=(row.get("trial") or "").strip(),
                action=(row.get("action") or "").strip(),
                fps=_number(row.get("fps") or "", float, path, line, "fps"),
                frames=_number(row.get("frames") or "", int, path, line, "frames"),
                skeleton=(row.get("skeleton") or "").strip(),
                dataset=(row.get("dataset") or "").strip(),
                issues=(row.get("issues") or "").strip(),
                line=line,
                extra={k: v for k, v in row.items() if k not in _KNOWN and k is not None},
            )
    _CACHE[key] = (st.st_mtime, st.st_size, out)
    return out


def index_entry_for(path: str | Path) -> IndexEntry | None:
    """The index row of ``<root>/<subject>/<file>`` from ``<root>/index.csv``, if any."""
    p = Path(path).resolve()
    root = p.parent.parent
    idx_path = root / INDEX_NAME
    if not idx_path.is_file():
        return None
    return read_index(idx_path).get(f"{p.parent.name}/{p.name}")
