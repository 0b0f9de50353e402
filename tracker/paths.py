"""Checks on output paths, made before any long work starts."""
from __future__ import annotations

import shutil
from pathlib import Path

__all__ = ["check_writable", "MIN_FREE_BYTES"]

#: Free space below which an output's device counts as full (a run's tables, a model or
#: a BVH need more than this; a Rerun recording far more, which the writers then report).
MIN_FREE_BYTES = 1 << 20


def check_writable(path: str | Path, what: str | None = None) -> Path:
    """Fail before any work when ``path`` cannot be written; return it as a ``Path``.

    Raises ``FileNotFoundError`` when its directory does not exist and ``ValueError`` when
    it is a directory, its device has less than :data:`MIN_FREE_BYTES` free, or it cannot
    be opened for writing (the probe opens it for appending and
    removes a file it created).  ``what`` (e.g. ``"--json"``) prefixes the messages.
    """
    p = Path(path)
    name = f"{what}: " if what else ""
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise FileNotFoundError(f"{name}{p}: directory {parent} does not exist")
    if p.is_dir():
        raise ValueError(f"{name}{p} is a directory, not a file name")
    free = shutil.disk_usage(parent).free
    if free < MIN_FREE_BYTES:
        raise ValueError(f"{name}{p}: no space left on the device of {parent} ({free:,} bytes free)")
    existed = p.exists()
    try:
        with open(p, "ab"):
            pass
    except OSError as exc:
        raise ValueError(f"{name}{p}: not writable ({exc.strerror})") from None
    if not existed:
        p.unlink()
    return p
