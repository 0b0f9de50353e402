"""Load the 2D detections of every camera of a rig into one :class:`Keypoints2D`.

:func:`load_detections` reads

* a :class:`~observations.keypoints.Keypoints2D` ``.npz`` (:meth:`Keypoints2D.save`);
* one COCO-17 keypoint JSON file (:mod:`observations.coco`): one camera, or several when
  its entries carry a ``"camera"`` field;
* a folder with one detection source per camera: a COCO JSON file ``<camera>.json`` or an
  OpenPose folder ``<camera>/`` of ``*_keypoints.json`` files (:mod:`observations.openpose`);
  the two may be mixed.  Hidden entries (``.name``) and files that do not end in ``.json``
  are ignored; every other subfolder is a camera.  A folder that itself holds only OpenPose
  frame files (``<name>_<digits>_keypoints.json``) is one OpenPose camera.

**Cameras.**  Sources are matched to ``camera_names`` (the rig's names, in rig order; a
:class:`~observations.camera.CameraRig` is accepted too) by file stem, subfolder name or
``"camera"`` field, and put in that order; without names they are taken in sorted order.
A single camera without a name (a COCO file without camera field, a lone OpenPose folder)
takes the rig's name when the rig has one camera, else its stem.  The names in a file must
be exactly the rig's: a missing or an extra camera is refused, listing both, before any
file is parsed.  In a folder, a rig camera without a source is refused the same way, and
other files (a ``rig.json`` beside the detections, say) are left alone.  An ``.npz`` with camera names is reordered to the rig's; one without must have
the rig's camera count.

**Frames.**  All cameras share one frame axis built from the union of their frame (image)
ids.  A camera without a detection in a frame is invisible there (not an error), and so is
a keypoint with NaN pixels; infinite pixels and pixels beyond
:data:`observations.coco.MAX_PIXELS` are refused by the readers, naming the file and the
field, but image bounds are not checked (the caller may).  The ids map to frames in one of
two ways (``frames=``):

* ``"contiguous"``: frame ``t`` is id ``first + t``, from the smallest to the largest id,
  so ids without a detection (gaps) are frames where nothing is seen and the frame rate
  is kept.  Refused (naming the files holding the extreme ids) when the span exceeds
  ``max_frames``;
* ``"ids"``: frame ``t`` is the ``t``-th of the sorted distinct ids (gaps are dropped);
* ``"auto"`` (default): contiguous when the span is at most ``max(4 * n_ids, 10_000)``
  frames (and ``max_frames``), ids otherwise.  Memory is then bounded by the input, so
  ids such as 0 and 10**12 give two frames, not a terabyte.

``settings`` records ``source`` ("detections"), ``path``, per camera its ``format``
("coco" or "openpose") and ``file``, ``min_confidence``, ``clip_confidence``,
``frame_mapping`` ("contiguous" or "ids"), ``first_frame`` and, for "ids", ``frame_ids``
(the id of every frame); :func:`frame_ids` gives the ids of the frames in both cases.

**Confidence.**  Keypoint confidences outside ``[0, 1]`` are refused, naming the file, the
entry and the keypoint (``clip_confidence=True`` clips them instead, as the readers do by
default: some detectors, e.g. RTMPose, give scores above 1).  NaN counts as 0.  A keypoint
is visible when its confidence is above ``min_confidence``.

**Errors.**  ``FileNotFoundError`` for a missing path; otherwise ``ValueError`` naming the
file (and the field): a file that is not UTF-8 JSON ("<file>: not a UTF-8 JSON file"),
invalid JSON, a malformed entry, an empty folder, camera names not matching the rig, no
detection at all.
"""
from __future__ import annotations

from pathlib import Path
from typing import NamedTuple, Sequence

import numpy as np

from .camera import CameraRig
from .coco import MAX_FRAMES, N_JOINTS, read_coco_cameras
from .keypoints import Keypoints2D
from .openpose import _FILE as _OPENPOSE_FILE
from .openpose import read_openpose_folder

__all__ = ["FRAME_MAPPINGS", "frame_ids", "load_detections"]

FRAME_MAPPINGS = ("auto", "contiguous", "ids")
#: ``frames="auto"`` maps contiguously when the span of ids is at most this many frames ...
_SMALL_SPAN = 10_000
#: ... or at most this many times the number of distinct ids.
_DENSE_FACTOR = 4


class _Camera(NamedTuple):
    name: str
    format: str  # "coco" or "openpose"
    file: Path
    frames: np.ndarray  # (F,) sorted ids
    uv: np.ndarray  # (F, 15, 2)
    conf: np.ndarray  # (F, 15)


def _camera_names(camera_names) -> tuple[str, ...] | None:
    if camera_names is None:
        return None
    if isinstance(camera_names, CameraRig):
        camera_names = camera_names.names
    if isinstance(camera_names, str):
        raise ValueError(f"camera_names: expected a sequence of names, got the string {camera_names!r}")
    names = tuple(str(n) for n in camera_names)
    if not names or len(set(names)) != len(names):
        raise ValueError(f"camera_names: expected distinct names, one per camera, got {list(names)}")
    return names


def _match(found: Sequence[str], wanted: tuple[str, ...] | None, where: Path, what: str,
           allow_extra: bool = False) -> list[str]:
    """``found`` in rig order (sorted without a rig); a clear error when the sets differ
    (with ``allow_extra``, only when a rig camera is missing)."""
    if wanted is None:
        return sorted(found)
    if set(found) != set(wanted) and not (allow_extra and set(wanted) <= set(found)):
        missing = [n for n in wanted if n not in found]
        extra = sorted(set(found) - set(wanted))
        raise ValueError(
            f"{where}: {what} {sorted(found)} do not match the rig's cameras {list(wanted)} "
            f"({len(found)} against {len(wanted)}; missing: {missing or 'none'}; not in the rig: {extra or 'none'})"
        )
    return list(wanted)


def _lone_name(path: Path, wanted: tuple[str, ...] | None, what: str) -> str:
    """Name of the only camera of a source that does not name it."""
    if wanted is None:
        return path.stem if path.is_file() else path.name
    if len(wanted) != 1:
        raise ValueError(f"{path}: one camera ({what}), but the rig has {len(wanted)} cameras: {list(wanted)}")
    return wanted[0]


def _from_coco_file(path: Path, wanted, min_confidence: float, clip: bool) -> list[_Camera]:
    per = read_coco_cameras(path, min_confidence, clip_confidence=clip)
    if list(per) == [None]:
        name = _lone_name(path, wanted, "the entries have no 'camera' field")
        return [_Camera(name, "coco", path, *per[None])]
    order = _match(list(per), wanted, path, "the cameras of the 'camera' field")
    return [_Camera(name, "coco", path, *per[name]) for name in order]


def _folder_sources(folder: Path, wanted) -> list[tuple[str, str, Path]]:
    """``(camera, format, path)`` of every camera of a folder, in rig order (no parsing)."""
    entries = sorted(p for p in folder.iterdir() if not p.name.startswith("."))
    files = [p for p in entries if p.is_file() and p.suffix.lower() == ".json"]
    dirs = [p for p in entries if p.is_dir()]
    if not files and not dirs:
        raise ValueError(f"{folder}: empty folder (no .json detection files and no camera subfolders)")
    if not dirs and all(_OPENPOSE_FILE.search(p.name) for p in files):
        return [(_lone_name(folder, wanted, "a folder of OpenPose frame files"), "openpose", folder)]
    sources: dict[str, tuple[str, Path]] = {}
    for fmt, group, key in (("coco", files, lambda p: p.stem), ("openpose", dirs, lambda p: p.name)):
        for p in group:
            name = key(p)
            if name in sources:
                raise ValueError(f"{folder}: camera {name!r} is both {sources[name][1].name} and {p.name}")
            sources[name] = (fmt, p)
    order = _match(list(sources), wanted, folder, "the cameras on disk", allow_extra=True)
    return [(name, *sources[name]) for name in order]


def _read_source(name: str, fmt: str, path: Path, min_confidence: float, clip: bool, max_frames: int) -> _Camera:
    if fmt == "openpose":
        data = read_openpose_folder(path, min_confidence, clip_confidence=clip, max_frames=max_frames)
    else:
        per = read_coco_cameras(path, min_confidence, clip_confidence=clip)
        if list(per) not in ([None], [name]):
            raise ValueError(
                f"{path}: the file of camera {name!r} names other cameras in its 'camera' field "
                f"({', '.join(map(str, per))})"
            )
        data = next(iter(per.values()))
    return _Camera(name, fmt, path, *data)


def _frame_axis(
    path: Path, cameras: list[_Camera], mode: str, max_frames: int
) -> tuple[np.ndarray, bool]:
    """Frame ids of the shared axis and whether it is the contiguous range."""
    union = np.unique(np.concatenate([c.frames for c in cameras]))
    if union.size == 0:
        raise ValueError(f"{path}: no detections in any camera ({', '.join(c.name for c in cameras)})")
    first, last = int(union[0]), int(union[-1])
    span = last - first + 1  # Python ints: no overflow
    if mode == "auto":
        contiguous = span <= min(max_frames, max(_DENSE_FACTOR * union.size, _SMALL_SPAN))
    elif mode == "contiguous":
        if span > max_frames:
            holders = [c.file for c in cameras if c.frames.size and int(c.frames[0]) == first][:1]
            holders += [c.file for c in cameras if c.frames.size and int(c.frames[-1]) == last][:1]
            named = ", ".join(dict.fromkeys(map(str, holders)))
            raise ValueError(
                f"{named}: image ids {first} to {last} span {span} frames, more than max_frames={max_frames}; "
                f"frames='ids' maps the {union.size} distinct ids to frames instead"
            )
        contiguous = True
    else:
        contiguous = False
    return (np.arange(first, last + 1, dtype=np.int64) if contiguous else union), contiguous


def _assemble(
    path: Path, cameras: list[_Camera], min_confidence: float, clip: bool, mode: str, max_frames: int
) -> Keypoints2D:
    ids, contiguous = _frame_axis(path, cameras, mode, max_frames)
    C, T = len(cameras), ids.size
    uv = np.full((C, T, N_JOINTS, 2), np.nan)
    conf = np.zeros((C, T, N_JOINTS))
    for c, cam in enumerate(cameras):
        t = cam.frames - ids[0] if contiguous else np.searchsorted(ids, cam.frames)
        uv[c, t] = cam.uv
        conf[c, t] = cam.conf
    visible = (conf > min_confidence) & np.isfinite(uv).all(axis=-1)
    uv[~visible] = np.nan
    settings = {
        "source": "detections",
        "path": str(path),
        "cameras": {cam.name: {"format": cam.format, "file": str(cam.file)} for cam in cameras},
        "min_confidence": float(min_confidence),
        "clip_confidence": bool(clip),
        "frame_mapping": "contiguous" if contiguous else "ids",
        "first_frame": int(ids[0]),
    }
    if not contiguous:
        settings["frame_ids"] = ids.tolist()
    return Keypoints2D(uv, visible, conf, settings, [cam.name for cam in cameras])


def _from_npz(path: Path, wanted, min_confidence: float, clip: bool) -> Keypoints2D:
    kp = Keypoints2D.load(path)
    names = kp.camera_names
    if wanted is None:
        index = np.arange(kp.n_cameras)
    elif names is None:
        if kp.n_cameras != len(wanted):
            raise ValueError(
                f"{path}: {kp.n_cameras} cameras (no camera names), but the rig has {len(wanted)}: {list(wanted)}"
            )
        index, names = np.arange(kp.n_cameras), wanted
    else:
        names = tuple(_match(names, wanted, path, "the cameras of array 'camera_names'"))
        index = np.array([kp.camera_names.index(n) for n in names])
    visible = kp.visible[index]
    conf = None if kp.confidence is None else kp.confidence[index]
    if conf is not None:
        bad = visible & ~((conf >= 0.0) & (conf <= 1.0))
        if bad.any() and not clip:
            c, t, j = (int(i) for i in np.argwhere(bad)[0])
            raise ValueError(
                f"{path}: array 'confidence': {conf[c, t, j]} (camera {c}, frame {t}, joint {j}) is outside [0, 1]"
            )
        conf = np.clip(conf, 0.0, 1.0)
        visible = visible & (conf > min_confidence) if min_confidence > 0 else visible
    pick = lambda a: None if a is None else a[index]  # noqa: E731
    settings = dict(kp.settings, loaded_from=str(path))
    return Keypoints2D(kp.uv[index], visible, conf, settings, names, pick(kp.outlier), pick(kp.swapped))


def load_detections(
    path,
    camera_names=None,
    *,
    min_confidence: float = 0.0,
    frames: str = "auto",
    max_frames: int = MAX_FRAMES,
    clip_confidence: bool = False,
) -> Keypoints2D:
    """Read the detections of every camera (sources, matching and frames: module docstring).

    Parameters
    ----------
    path : path-like
        A ``.npz``, a COCO JSON file, or a folder of per-camera sources.
    camera_names : sequence of str or CameraRig, optional
        The rig's camera names in rig order; the result's cameras follow it.
    min_confidence : float
        In [0, 1); keypoints of at most this confidence are invisible.
    frames : {"auto", "contiguous", "ids"}
        How frame ids map to frames.
    max_frames : int
        Largest contiguous span of ids allocated (also the span of one OpenPose folder).
    clip_confidence : bool
        Clip confidences outside [0, 1] instead of refusing them.

    Returns
    -------
    Keypoints2D
        ``(C, T, 15)`` with confidences, ``camera_names`` (for an ``.npz`` without names
        and no ``camera_names``, None) and ``settings`` recording the source.
    """
    path = Path(path)
    wanted = _camera_names(camera_names)
    min_confidence = float(min_confidence)
    if not 0.0 <= min_confidence < 1.0:
        raise ValueError(f"min_confidence: expected a value in [0, 1), got {min_confidence}")
    if frames not in FRAME_MAPPINGS:
        raise ValueError(f"frames: expected one of {FRAME_MAPPINGS}, got {frames!r}")
    if isinstance(max_frames, bool) or not isinstance(max_frames, (int, np.integer)) or max_frames < 1:
        raise ValueError(f"max_frames: expected a positive integer, got {max_frames!r}")
    if not path.exists():
        raise FileNotFoundError(f"detections not found: {path}")
    if path.is_file() and path.suffix.lower() == ".npz":
        return _from_npz(path, wanted, min_confidence, clip_confidence)
    if path.is_file():
        cameras = _from_coco_file(path, wanted, min_confidence, clip_confidence)
    else:
        cameras = [
            _read_source(name, fmt, p, min_confidence, clip_confidence, int(max_frames))
            for name, fmt, p in _folder_sources(path, wanted)
        ]
    return _assemble(path, cameras, min_confidence, clip_confidence, frames, int(max_frames))


def frame_ids(keypoints: Keypoints2D) -> np.ndarray:
    """Image (frame) id of every frame of ``keypoints``, shape ``(T,)``.

    From ``settings["frame_ids"]`` when the ids were mapped one by one, otherwise
    ``settings["first_frame"] + t`` (0 without a record, e.g. simulated detections).
    """
    settings = keypoints.settings
    if "frame_ids" in settings:
        ids = np.asarray(settings["frame_ids"], dtype=np.int64)
        if ids.shape != (keypoints.n_frames,):
            raise ValueError(f"settings['frame_ids']: {ids.size} ids for {keypoints.n_frames} frames")
        return ids
    return int(settings.get("first_frame", 0)) + np.arange(keypoints.n_frames, dtype=np.int64)
