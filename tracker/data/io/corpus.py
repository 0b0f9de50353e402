"""Reading a whole corpus: ``<root>/<subject>/<file>`` with an optional ``index.csv``.

With an index (:mod:`tracker.data.io.index`) the files, their subject, action and frame rate
come from it, in its order; the ``issues`` column becomes :attr:`Sequence.issues` and no
frame is dropped because of it (the shared corpus documents, for example, a right-hip
flip in ``cmu_05/05_05.amc``: the caller decides).  The only frames a reader drops are
truncated *last* frames of AMC files (with a warning; see :mod:`tracker.data.io.acclaim`).
Without an index every supported file below the root is read, sorted by path, and the
subject is its folder name.

The shared data live in ``../shared/data/mocap`` beside a source checkout, or wherever
the environment variable ``KINETRACK_DATA`` points (:func:`default_data_root`).
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Iterable

from tracker.data.io.index import INDEX_NAME, read_index
from tracker.data.io.load import SUFFIXES, load_sequence
from tracker.data.io.sequence import Sequence

__all__ = ["load_corpus", "corpus_files", "default_data_root"]


def default_data_root() -> Path | None:
    """``$KINETRACK_DATA`` if set, else ``../shared/data/mocap`` beside the checkout, if it exists."""
    env = os.environ.get("KINETRACK_DATA")
    if env:
        return Path(env).expanduser()
    p = (Path(__file__).resolve().parents[3] / ".." / "shared" / "data" / "mocap").resolve()
    return p if p.is_dir() else None


def corpus_files(root: str | Path, subjects: Iterable[str] | None = None) -> list[tuple[Path, dict]]:
    """The files of a corpus and the metadata to read them with.

    Returns
    -------
    list of (path, kwargs)
        ``kwargs`` for :func:`tracker.data.io.load_sequence` (``fps``, ``subject``, ``action``,
        ``issues`` from the index; empty without one).
    """
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"corpus folder not found: {root}")
    wanted = None if subjects is None else set(subjects)
    if (root / INDEX_NAME).is_file():
        index = read_index(root / INDEX_NAME)
        out = []
        for rel, e in index.items():
            subject = e.subject or Path(rel).parent.name
            if wanted is not None and subject not in wanted:
                continue
            p = root / rel
            if not p.is_file():
                raise FileNotFoundError(f"{root / INDEX_NAME}:{e.line}: listed file {rel} "
                                        "does not exist")
            kw: dict = {"fps": e.fps}
            if p.suffix.lower() == ".amc":
                kw.update(subject=subject, action=e.action, issues=e.issues)
            out.append((p, kw))
        if wanted is not None:
            known = {e.subject or Path(r).parent.name for r, e in index.items()}
            unknown = sorted(wanted - known)
            if unknown:
                raise ValueError(f"{root / INDEX_NAME}: no subject {', '.join(unknown)} "
                                 f"(known: {', '.join(sorted(known))})")
        return out
    files = sorted(p for p in root.rglob("*") if p.suffix.lower() in SUFFIXES and p.is_file())
    if wanted is not None:
        files = [p for p in files if p.parent.name in wanted]
    return [(p, {}) for p in files]


def load_corpus(
    root: str | Path,
    subjects: Iterable[str] | None = None,
    fps: float | None = None,
    progress: bool = False,
) -> list[Sequence]:
    """Read every recording of a corpus.

    Parameters
    ----------
    root : str or Path
        The corpus folder (``<root>/<subject>/<file>``, optionally ``<root>/index.csv``).
    subjects : iterable of str, optional
        Only these subjects (index ``subject`` column, else folder names).
    fps : float, optional
        Frame rate for every file, overriding the index (use it only for a corpus
        recorded at one rate); default: the index, else each reader's default.
    progress : bool
        Draw one progress bar on stderr (:func:`tracker.progress.progress`).

    Returns
    -------
    list of Sequence
        In index order (else sorted by path).
    """
    items = corpus_files(root, subjects)
    if progress:
        from tracker.progress import progress as bar

        items = bar(items, f"reading {Path(root).name}")
    out = []
    for p, kw in items:
        if fps is not None:
            kw = {**kw, "fps": fps}
        f = kw.pop("fps", None)
        out.append(load_sequence(p, f, **kw))
    return out
