"""A person's bone lengths read from a file: the skeleton of ``kinetrack track --skeleton``.

With one camera the tracker cannot measure the skeleton (a body twice the size twice as
far projects the same), so it takes one: the default adult's scaled to ``--height``, or
the person's own from a file.  :func:`load_lengths` reads the 14 bone lengths of
:data:`tracker.body.BONES` (metres) from:

- ``.json``: ``{"bones": {"lhip": 0.09, "lthigh": 0.41, ...}}``, every bone of
  :data:`tracker.body.BONES` by name (:func:`save_lengths` writes it);
- ``.npz``: a track's estimates (``kinetrack track`` or ``triangulate --estimates``,
  :class:`tracker.estimates.TrackEstimates`: the lengths it tracked with, e.g. an
  earlier track of the same person by more cameras), or else a recording
  (:func:`tracker.data.io.save_npz`);
- a recording of the person (``.amc`` with its ``.asf``, ``.bvh``, ``.cdf``): each
  bone's median length over its frames (:func:`tracker.data.dataset.prepare`).

Every length must be finite and between :data:`MIN_BONE_M` and :data:`MAX_BONE_M`, and
the skeleton's standing height (:func:`tracker.filter.initialise.skeleton_height`) a
person's (:data:`tracker.body.PERSON_HEIGHT_M`, as ``--height``); errors name the file and the bone.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from tracker.body import BONES, N_BONES, PERSON_HEIGHT_M

__all__ = ["load_lengths", "save_lengths", "check_lengths", "MIN_BONE_M", "MAX_BONE_M"]

#: Shortest and longest bone accepted, metres (a hip offset is about 9 cm, a thigh 45).
MIN_BONE_M, MAX_BONE_M = 0.01, 1.0

_RECORDINGS = (".amc", ".bvh", ".cdf")


def check_lengths(lengths, where: str) -> np.ndarray:
    """``lengths`` as a ``(14,)`` float array, or ``ValueError`` naming ``where`` and the
    first bone out of range (or a height that is not a person's)."""
    from tracker.filter.initialise import skeleton_height

    a = np.asarray(lengths, dtype=float)
    if a.shape != (N_BONES,):
        raise ValueError(f"{where}: expected {N_BONES} bone lengths ({', '.join(BONES)}), got shape {a.shape}")
    for name, value in zip(BONES, a):
        if not (np.isfinite(value) and MIN_BONE_M <= value <= MAX_BONE_M):
            raise ValueError(f"{where}: bone {name!r} is {float(value):g} m; expected {MIN_BONE_M} to {MAX_BONE_M} m")
    height, (lo, hi) = skeleton_height(a), PERSON_HEIGHT_M
    if not lo <= height <= hi:
        raise ValueError(f"{where}: the skeleton stands {height:.2f} m; expected a person's height ({lo} to {hi} m)")
    return a


def load_lengths(path: str | Path) -> np.ndarray:
    """The 14 bone lengths (metres) of the skeleton file ``path`` (module docstring).

    Raises
    ------
    FileNotFoundError
        No such file.
    ValueError
        An unknown suffix, a file of the wrong form, a bone missing or out of range, or a
        height that is not a person's; the message names the file (and the bone).
    """
    path = Path(path)
    where = f"--skeleton {path}"
    if not path.is_file():
        raise FileNotFoundError(f"{where}: no such file")
    suffix = path.suffix.lower()
    if suffix == ".json":
        return check_lengths(_json_lengths(path, where), where)
    if suffix == ".npz":
        from tracker.estimates import TrackEstimates

        try:
            lengths = TrackEstimates.load(path).lengths
        except ValueError as estimates_error:
            try:
                lengths = _recording_lengths(path)
            except ValueError as recording_error:
                raise ValueError(f"{where}: neither a track's estimates ({estimates_error}) nor a recording "
                                 f"({recording_error})") from None
        return check_lengths(lengths, where)
    if suffix in _RECORDINGS:
        return check_lengths(_recording_lengths(path), where)
    raise ValueError(f"{where}: unknown skeleton file {suffix or 'without a suffix'}; expected .json, .npz (a "
                     f"track's estimates or a recording) or a recording ({', '.join(_RECORDINGS)})")


def save_lengths(path: str | Path, lengths) -> Path:
    """Write ``lengths (14,)`` as the ``.json`` :func:`load_lengths` reads, atomically
    (:func:`observations.atomic.atomic_write_text`)."""
    from observations.atomic import atomic_write_text

    path = Path(path)
    if path.suffix.lower() != ".json":
        raise ValueError(f"{path}: a skeleton file is written as .json")
    a = check_lengths(lengths, str(path))
    text = json.dumps({"bones": {name: round(float(v), 6) for name, v in zip(BONES, a)}, "units": "m"}, indent=2)
    return Path(atomic_write_text(path, text + "\n"))


def _json_lengths(path: Path, where: str) -> np.ndarray:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"{where}: not JSON ({e})") from None
    bones = data.get("bones") if isinstance(data, dict) else None
    if not isinstance(bones, dict):
        raise ValueError(f"{where}: expected an object with \"bones\": {{bone name: metres}}")
    missing = [b for b in BONES if b not in bones]
    unknown = sorted(set(bones) - set(BONES))
    if missing or unknown:
        raise ValueError(f"{where}: \"bones\" must name every bone of {', '.join(BONES)}"
                         + (f"; missing {', '.join(missing)}" if missing else "")
                         + (f"; unknown {', '.join(unknown)}" if unknown else ""))
    out = np.empty(N_BONES)
    for i, name in enumerate(BONES):
        value = bones[name]
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{where}: bone {name!r} is {value!r}; expected metres")
        out[i] = float(value)
    return out


def _recording_lengths(path: Path) -> np.ndarray:
    from tracker.data.dataset import prepare
    from tracker.data.io import load_sequence

    return prepare(load_sequence(path), None).lengths
