"""A small on-disk cache of parsed recordings, keyed by file content.

Parsing a text motion file costs far more than loading its numbers back, so readers
store what they computed as an ``.npz`` file named by a hash of everything the result
depends on (the bytes of the input files and the parser version): a changed file is
re-read, an unchanged one is loaded.

Where: ``$KINETRACK_CACHE`` if set (the values ``off``, ``0``, ``none`` or an empty
string turn the cache off), else ``$XDG_CACHE_HOME/kinetrack``, else
``~/.cache/kinetrack``; never beside the data, which may be read-only.

The cache is an optimisation only: an unreadable entry is a miss, and a failure to
write (a read-only or full disk) warns once per process with :class:`CacheWarning` and
otherwise goes unnoticed.
"""
from __future__ import annotations

import hashlib
import os
import tempfile
import warnings
from pathlib import Path

import numpy as np

__all__ = ["CacheWarning", "cache_dir", "content_key", "load", "store", "clear"]

_OFF = {"off", "0", "none", "false", "no", ""}
_warned = False


class CacheWarning(UserWarning):
    """The parse cache could not be written; results are computed each time."""


def cache_dir() -> Path | None:
    """The cache directory, or ``None`` when the cache is turned off."""
    env = os.environ.get("KINETRACK_CACHE")
    if env is not None:
        return None if env.strip().lower() in _OFF else Path(env).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return base / "kinetrack"


def content_key(*parts: str | bytes) -> str:
    """A hex digest of the parts, in order."""
    h = hashlib.sha256()
    for p in parts:
        b = p.encode() if isinstance(p, str) else bytes(p)
        h.update(len(b).to_bytes(8, "little"))
        h.update(b)
    return h.hexdigest()


def _path(key: str) -> Path | None:
    d = cache_dir()
    return None if d is None else d / "parsed" / f"{key}.npz"


def load(key: str) -> dict[str, np.ndarray] | None:
    """The arrays stored under ``key``, or ``None`` (missing, unreadable, cache off)."""
    p = _path(key)
    if p is None or not p.is_file():
        return None
    try:
        with np.load(p, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except Exception:  # a damaged entry is a miss; it is overwritten on the next store
        return None


def store(key: str, **arrays: np.ndarray) -> bool:
    """Store arrays under ``key`` atomically; return whether it worked."""
    global _warned
    p = _path(key)
    if p is None:
        return False
    tmp = None
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".npz", dir=p.parent)
        with os.fdopen(fd, "wb") as f:
            np.savez(f, **arrays)
        os.replace(tmp, p)
        return True
    except Exception as exc:
        if tmp is not None:
            try:
                os.unlink(tmp)
            except OSError:
                pass
        if not _warned:
            _warned = True
            warnings.warn(f"could not write the parse cache in {p.parent} ({exc}); "
                          "set KINETRACK_CACHE to a writable directory or to 'off'",
                          CacheWarning, stacklevel=3)
        return False


def clear() -> int:
    """Delete every cached entry; return how many were removed."""
    d = cache_dir()
    if d is None or not (d / "parsed").is_dir():
        return 0
    n = 0
    for p in (d / "parsed").glob("*.npz"):
        try:
            p.unlink()
            n += 1
        except OSError:
            pass
    return n
