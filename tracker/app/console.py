"""What the ``kinetrack`` commands say on stderr, and the checks of their outputs
before any work."""
from __future__ import annotations

import sys
from pathlib import Path
from typing import Callable

from tracker.paths import check_writable as _writable

__all__ = ["error", "info", "check_writable", "progress_bar"]


def error(msg: str) -> None:
    """One line ``kinetrack: error: MSG`` on stderr."""
    print(f"kinetrack: error: {msg}", file=sys.stderr)


def info(msg: str) -> None:
    """One line on stderr, flushed (progress and notes, apart from the results on stdout)."""
    print(msg, file=sys.stderr, flush=True)


def check_writable(path: str | None, what: str) -> Path | None:
    """``path`` as a :class:`~pathlib.Path`, refused before any work when it cannot be
    written (:func:`tracker.paths.check_writable`: ``FileNotFoundError`` or ``ValueError``
    naming ``what``); ``None`` for an output not asked for."""
    return None if path is None else _writable(path, what)


def progress_bar(label: str, unit: str = "run") -> Callable[[int, int], None]:
    """One bar on stderr for a long loop (:func:`tracker.progress.progress_bar`)."""
    from tracker.progress import progress_bar as bar

    return bar(label, unit)
