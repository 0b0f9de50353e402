"""Atomic file output: a file is either replaced whole or left as it was.

Every writer here puts its bytes in a temporary file in the target's folder (so the final
rename stays on one file system), flushes and ``fsync`` s it, and ``os.replace`` s it over
the target only once everything was written.  On any exception the temporary file is
removed and the old target, if any, is untouched; a reader never sees a half-written
file, and a full disk or a killed process does not destroy the previous output.

An ``OSError`` raised while writing (no space left, permission denied, a missing folder)
is re-raised as the same ``OSError`` subclass, with the same ``errno``, whose message
names the target: ``"track.bvh: No space left on device"``.

The replaced file gets the permissions of the file it replaces, or ``0o666`` less the
process umask for a new file (:func:`tempfile.NamedTemporaryFile` would leave ``0o600``).
"""
from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import IO, Any, Iterator

import numpy as np

__all__ = ["atomic_write", "atomic_path", "atomic_write_text", "atomic_save_npz"]

_WRITE_MODES = frozenset({"w", "wb", "wt", "x", "xb", "xt"})


def _umask() -> int:
    """The process umask (read from /proc where possible, which does not change it)."""
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _target_mode(path: Path) -> int:
    try:
        return os.stat(path).st_mode & 0o7777
    except OSError:
        return 0o666 & ~_umask()


def _named(exc: OSError, path: Path, tmp: str | None = None, *, force: bool = False) -> OSError:
    """``exc`` as the same OSError subclass, same errno, with a message naming ``path``.

    An error about some other file (its ``filename`` is neither ``path`` nor the temporary
    file ``tmp``) is returned unchanged unless ``force``.
    """
    if not force and exc.filename is not None and os.fspath(exc.filename) not in (str(path), tmp):
        return exc
    reason = exc.strerror or str(exc)
    if str(path) in reason:
        msg = reason
    else:
        msg = f"{path}: {reason}"
    try:
        new = type(exc)(msg)
    except Exception:  # an exotic subclass with another signature
        new = OSError(msg)
    new.errno = exc.errno  # strerror stays unset so that str(new) is exactly msg
    return new


def _fsync_folder(folder: Path) -> None:
    """Make the rename durable (POSIX); best effort, silently skipped where unsupported."""
    if os.name != "posix":
        return
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _remove(name: str) -> None:
    with contextlib.suppress(OSError):
        os.unlink(name)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; move it onto ``path`` on success.

    For writers that open a path themselves (e.g. :func:`tracker.data.io.bvh.write_bvh`): the
    body writes the temporary path, which is then fsynced and renamed onto ``path``.  On
    any exception the temporary file is removed and ``path`` is left as it was.

    Parameters
    ----------
    path : str or PathLike
        The final file.

    Yields
    ------
    Path
        The temporary file (already created, empty) in the same folder.

    Raises
    ------
    OSError
        Of the same kind as the original, its message naming ``path``.
    """
    path = Path(path)
    folder = path.parent
    try:
        tmp = tempfile.NamedTemporaryFile(dir=folder, prefix=f".{path.name}.", suffix=".tmp",
                                          delete=False)
        tmp.close()
    except OSError as exc:
        raise _named(exc, path, force=True) from exc
    name = tmp.name
    try:
        try:
            yield Path(name)
            fd = os.open(name, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
            os.chmod(name, _target_mode(path))
            os.replace(name, path)
        except OSError as exc:
            new = _named(exc, path, name)
            if new is exc:
                raise
            raise new from exc
    except BaseException:
        _remove(name)
        raise
    _fsync_folder(folder)


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike[str], mode: str = "wb", *,
                 encoding: str | None = None, newline: str | None = None,
                 fsync: bool = True) -> Iterator[IO[Any]]:
    """Open ``path`` for writing, atomically: a context manager yielding the file object.

    The data go to a temporary file in the same folder
    (``tempfile.NamedTemporaryFile(dir=..., delete=False)``), which is flushed, fsynced and
    ``os.replace`` d onto ``path`` when the ``with`` block ends normally.  If the block
    raises, the temporary file is removed and ``path`` keeps its old content.

    Parameters
    ----------
    path : str or PathLike
        The final file.
    mode : str
        ``"wb"`` (default) or ``"w"`` / ``"wt"`` for text (``"x"`` variants are accepted
        and mean the same: the temporary file is always new).
    encoding, newline : str, optional
        For text mode, as for :func:`open`; the encoding defaults to UTF-8.
    fsync : bool
        Flush the data (and the folder's entry) to the disk before and after the rename
        (default): safe against a crash, slower for many small files.  Without it the
        rename is still atomic for every reader.

    Yields
    ------
    file object

    Raises
    ------
    ValueError
        A mode that does not write a new file (``"r"``, ``"a"``, ``"+"``).
    OSError
        Of the same kind as the original, its message naming ``path``
        (``"out/track.bvh: No space left on device"``).

    Examples
    --------
    >>> with atomic_write("track.csv", "w") as f:   # doctest: +SKIP
    ...     f.write("frame,x\\n")
    """
    if mode not in _WRITE_MODES:
        raise ValueError(f"atomic_write: mode must be one of {sorted(_WRITE_MODES)}, got {mode!r}")
    binary = "b" in mode
    if binary and (encoding is not None or newline is not None):
        raise ValueError("atomic_write: encoding and newline are for text modes only")
    path = Path(path)
    folder = path.parent
    kwargs: dict[str, Any] = {} if binary else {"encoding": encoding or "utf-8", "newline": newline}
    try:
        f = tempfile.NamedTemporaryFile(mode="wb" if binary else "w", dir=folder,
                                        prefix=f".{path.name}.", suffix=".tmp", delete=False,
                                        **kwargs)
    except OSError as exc:
        raise _named(exc, path, force=True) from exc
    name = f.name
    try:
        try:
            with f:
                yield f
                f.flush()
                if fsync:
                    os.fsync(f.fileno())
            os.chmod(name, _target_mode(path))
            os.replace(name, path)
        except OSError as exc:
            new = _named(exc, path, name)
            if new is exc:
                raise
            raise new from exc
    except BaseException:
        with contextlib.suppress(Exception):
            f.close()
        _remove(name)
        raise
    if fsync:
        _fsync_folder(folder)


def atomic_write_text(path: str | os.PathLike[str], text: str, *, encoding: str = "utf-8",
                      newline: str | None = "\n", fsync: bool = True) -> Path:
    """Write ``text`` to ``path`` atomically (see :func:`atomic_write`); return the path.

    ``newline="\\n"`` (default) writes line ends as given on every platform.
    """
    path = Path(path)
    with atomic_write(path, "w", encoding=encoding, newline=newline, fsync=fsync) as f:
        f.write(text)
    return path


def atomic_save_npz(path: str | os.PathLike[str], /, **arrays: Any) -> Path:
    """Write ``arrays`` to a compressed ``.npz`` atomically; return the path.

    The name is kept as given (no ``.npz`` is appended).  Object arrays are refused
    (they would need pickling, which readers here disable).

    Raises
    ------
    ValueError
        An array of dtype object.
    OSError
        Naming ``path``, as for :func:`atomic_write`.
    """
    path = Path(path)
    clean = {}
    for key, value in arrays.items():
        a = np.asanyarray(value)
        if a.dtype == object:
            raise ValueError(f"{path}: array {key!r} has dtype object (cannot be saved "
                             "without pickling)")
        clean[key] = a
    with atomic_write(path, "wb") as f:
        np.savez_compressed(f, **clean)
    return path
