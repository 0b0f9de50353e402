"""One entry point for every supported file type, and conversion between them."""
from __future__ import annotations

import warnings
from pathlib import Path

from tracker.data.io.acclaim import load_amc
from tracker.data.io.bvh import load_bvh, write_bvh
from tracker.data.io.h36m import load_h36m
from tracker.data.io.npz import load_npz, save_npz
from tracker.data.io.sequence import Sequence

__all__ = ["load_sequence", "convert", "SUFFIXES"]

#: Readable file types (lower-case suffix -> reader).
SUFFIXES = {".amc": load_amc, ".bvh": load_bvh, ".cdf": load_h36m, ".npz": load_npz}


def load_sequence(path: str | Path, fps: float | None = None, **kwargs) -> Sequence:
    """Read a recording, choosing the reader by the file suffix.

    Parameters
    ----------
    path : str or Path
        ``.amc`` (Acclaim, with the ``.asf`` of its folder), ``.bvh``, ``.cdf``
        (Human3.6M ``D3_Positions``) or ``.npz`` (:func:`tracker.data.io.save_npz`).
    fps : float, optional
        Frame rate; overrides what the file or its index says.  For ``.amc``, which
        carries none, the default is the ``index.csv`` of the corpus, else 120 Hz with a
        warning; ``.bvh`` uses its ``Frame Time``, ``.cdf`` 50 Hz, ``.npz`` the stored rate.
    **kwargs
        Passed to the reader (e.g. ``asf=`` for ``.amc``, ``scale=`` for ``.bvh``).

    Raises
    ------
    FileNotFoundError
        No such file.
    ValueError
        An unsupported suffix, or whatever the reader refuses (naming file and line or
        frame).
    """
    path = Path(path)
    reader = SUFFIXES.get(path.suffix.lower())
    if reader is None:
        raise ValueError(f"{path}: unsupported file type {path.suffix!r} (supported: "
                         f"{', '.join(sorted(SUFFIXES))})")
    if not path.is_file():
        raise FileNotFoundError(f"recording not found: {path}")
    return reader(path, fps, **kwargs)


def convert(in_path: str | Path, out_path: str | Path, fps: float | None = None,
            **kwargs) -> Path:
    """Read ``in_path`` (any supported type) and write it to ``out_path`` (``.npz`` or ``.bvh``).

    Parameters
    ----------
    in_path, out_path : str or Path
    fps : float, optional
        As for :func:`load_sequence`.
    **kwargs
        Passed to the reader.

    Returns
    -------
    Path
        ``out_path``.  For ``.bvh`` output, bones whose length varies over frames are
        written at their median length (see :func:`tracker.data.io.write_bvh`); a warning
        gives the largest resulting joint displacement when it exceeds 0.1 mm.
    """
    out_path = Path(out_path)
    suffix = out_path.suffix.lower()
    if suffix not in (".npz", ".bvh"):
        raise ValueError(f"{out_path}: can write .npz or .bvh, not {out_path.suffix!r}")
    if Path(in_path).resolve() == out_path.resolve():
        raise ValueError(f"{out_path}: the output would overwrite the input")
    seq = load_sequence(in_path, fps, **kwargs)
    if suffix == ".npz":
        save_npz(seq, out_path)
    else:
        err = write_bvh(seq, out_path)
        if err > 1e-4:
            warnings.warn(f"{out_path}: BVH bones are rigid; bones of {in_path} whose length "
                          f"varies were written at their median length, which moves joints by "
                          f"up to {err * 1000:.1f} mm", stacklevel=2)
    return out_path
