"""COCO-17 keypoints: the keypoint sigmas, the mapping to the 15 body joints, and JSON input.

**Joints.**  Observations work on the 15-joint body (index: name)::

     0 pelvis   1 lhip   2 lknee   3 lankle   4 rhip   5 rknee   6 rankle   7 neck
     8 head     9 lshoulder  10 lelbow  11 lwrist  12 rshoulder  13 relbow  14 rwrist

("left" is the person's left, as in COCO).  Twelve joints are COCO keypoints.  The other
three are derived from the COCO-17 detections of one person:

* ``pelvis`` = midpoint of the two hips (it is the hip centre in the body model); seen only
  when both hips are, with the smaller of their two confidences;
* ``neck`` = midpoint of the two shoulders, likewise;
* ``head`` = confidence-weighted mean of whichever face keypoints (nose, eyes, ears) are
  seen, with their mean confidence.  The body model's head joint is not a COCO keypoint;
  the face centroid is a stable proxy for the centre of the head (it does not jump when
  the person turns and the nose or an ear disappears), but it sits somewhat lower and
  further forward than the end of a mocap head segment, a bias of several centimetres
  that a user of real detections should know about.

**Sigmas.**  ``COCO_SIGMAS`` are the per-keypoint constants of COCO's object keypoint
similarity (Ronchi & Perona 2017; ``pycocotools.cocoeval``): the standard deviation of
human annotations of each keypoint relative to the person's scale.  ``SIGMAS_15`` maps
them to the 15 joints: a joint that is a COCO keypoint takes its sigma; pelvis and neck
take the sigma of the hips and of the shoulders (their two errors are correlated in
practice, so no ``1 / sqrt(2)`` reduction is claimed); head takes the ear's 0.035, the
largest face sigma, because the head joint is a derived point.  Note what the table says:
in COCO the hips are the least precise keypoints (0.107) and the wrists (0.062) are more
precise than the shoulders (0.079); ankles (0.089) are in between.

**Files.**  :func:`read_coco_json` accepts three layouts of one camera's detections:

1. a COCO *results* list ``[{"image_id", "keypoints": [x1, y1, s1, ... x17, y17, s17],
   "score"?}, ...]`` (what MMPose, Detectron2 and OpenPose's ``--write_coco_json`` write);
   the third value of each triple is a confidence score;
2. a COCO *dataset* object ``{"annotations": [{"image_id", "keypoints": [...]}, ...], ...}``;
   the third value is COCO's visibility flag ``v`` (0: not labelled, 1 or 2: labelled) and
   becomes confidence ``1.0`` where ``v > 0``;
3. MMPose's ``--save-predictions`` object ``{"instance_info": [{"frame_id", "instances":
   [{"keypoints": [[x, y], ...17], "keypoint_scores": [...17], "bbox_score"?}]}]}``.

The image (frame) id is the frame number.  When an image holds several people, the one
with the highest ``score`` (``bbox_score``; without one, the highest mean keypoint
confidence) is kept: the tracker follows one person.  Keypoint confidences are clipped to
``[0, 1]`` (``clip_confidence=False`` refuses values outside it instead, naming the file and
the entry); NaN confidences count as 0, and keypoints with NaN pixels (``null`` or ``NaN``
in the file) are not seen.  Infinite pixels and pixels beyond :data:`MAX_PIXELS` (either
sign) are refused, naming the file, the entry and the keypoint, whatever the confidence:
they come from a damaged file, not from a detector.  Frame ids must be integers that fit in
64 bits.

**Several cameras in one file.**  Entries (a results item, an annotation, or an
``instance_info`` frame) may carry a ``"camera"`` (or ``"camera_name"``) field, a string
(an integer is taken as its decimal string).  :func:`read_coco_cameras` splits such a file
per camera; either every entry of a file has the field or none has.  :func:`read_coco_json`
reads one camera and refuses a file that holds several.

**Writing** (:func:`write_coco_json`, :func:`joints_to_coco17`).  The 15 joints are written
as a COCO results list, the confidence as the third value of each keypoint triple (1 for a
visible keypoint without confidences; an unseen keypoint is ``0, 0, 0``) and ``score`` the
mean confidence of the written keypoints (0 when none; the reader only uses it to choose
between people, and a written file has one person per image).  Every frame is written, also
one with nothing visible (all triples zero), so the frame ids survive.  The inverse of the
reader's rules, and what a write -> read round trip gives back:

* the 12 joints that are COCO keypoints: exactly (pixels and confidence);
* ``head`` is written as the *nose*, with eyes and ears unseen, so the reader's face
  centroid is the head again: the same pixels to rounding (``c * x / c``, one unit in the
  last place) and the same confidence.  A COCO consumer other than this reader therefore
  sees a nose at the head joint;
* ``pelvis`` and ``neck`` have no COCO keypoint and are *not written*; the reader rebuilds
  them from the hips and the shoulders, so they come back exactly when they are the
  midpoint ``0.5 * (left + right)`` of the two, both seen, with the smaller of their
  confidences (the body model's pelvis is the hip midpoint; its neck usually is not the
  shoulder midpoint), and not at all when a hip (shoulder) is unseen;
* a visible keypoint with confidence 0 comes back unseen (the reader takes 0 as missing),
  and so does a visible keypoint with NaN pixels or NaN confidence.

The file is written to a temporary file in the same folder and moved into place with
:func:`os.replace`, so a reader never sees half a file.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Iterator, NamedTuple, Sequence

import numpy as np

from .atomic import atomic_write_text

__all__ = [
    "COCO17_NAMES",
    "COCO_SIGMAS",
    "JOINT_NAMES",
    "SIGMAS_15",
    "LEFT_RIGHT_PAIRS",
    "MAX_FRAMES",
    "MAX_PIXELS",
    "coco17_to_joints",
    "coco_results",
    "joints_to_coco17",
    "read_coco_cameras",
    "read_coco_json",
    "write_coco_json",
]

#: Largest frame count a reader allocates for a contiguous range of frame ids (one camera's
#: arrays of 10**6 frames take about 375 MB).
MAX_FRAMES = 1_000_000
#: Largest pixel coordinate (either sign) a detection may have: no image is a million
#: pixels wide, and far larger values overflow the single-precision likelihood.
MAX_PIXELS = 1e6
_INT64 = 2**63

COCO17_NAMES: tuple[str, ...] = (
    "nose", "left_eye", "right_eye", "left_ear", "right_ear",
    "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
    "left_wrist", "right_wrist", "left_hip", "right_hip",
    "left_knee", "right_knee", "left_ankle", "right_ankle",
)
#: COCO's OKS sigmas, in the order of :data:`COCO17_NAMES`.
COCO_SIGMAS = np.array(
    [0.026, 0.025, 0.025, 0.035, 0.035, 0.079, 0.079, 0.072, 0.072,
     0.062, 0.062, 0.107, 0.107, 0.087, 0.087, 0.089, 0.089]
)

JOINT_NAMES: tuple[str, ...] = (
    "pelvis", "lhip", "lknee", "lankle", "rhip", "rknee", "rankle", "neck", "head",
    "lshoulder", "lelbow", "lwrist", "rshoulder", "relbow", "rwrist",
)
N_JOINTS = len(JOINT_NAMES)
#: Left/right joint pairs of the 15-joint body (what a left/right swap exchanges).
LEFT_RIGHT_PAIRS: tuple[tuple[int, int], ...] = ((1, 4), (2, 5), (3, 6), (9, 12), (10, 13), (11, 14))

#: COCO index of each of the 15 joints that is a COCO keypoint (-1: derived).
_DIRECT = np.array([-1, 11, 13, 15, 12, 14, 16, -1, -1, 5, 7, 9, 6, 8, 10])
_FACE = np.arange(5)

#: Per-joint sigmas of the 15 joints (see the module docstring for the derived ones).
SIGMAS_15 = np.where(_DIRECT >= 0, COCO_SIGMAS[np.maximum(_DIRECT, 0)], 0.0)
SIGMAS_15[0] = COCO_SIGMAS[11]  # pelvis: as a hip
SIGMAS_15[7] = COCO_SIGMAS[5]  # neck: as a shoulder
SIGMAS_15[8] = COCO_SIGMAS[3]  # head: as an ear
SIGMAS_15.setflags(write=False)
COCO_SIGMAS.setflags(write=False)


def coco17_to_joints(
    xy: np.ndarray, confidence: np.ndarray, min_confidence: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Map COCO-17 keypoints to the 15 body joints (rules in the module docstring).

    Parameters
    ----------
    xy : ndarray, shape (..., 17, 2)
        Keypoint pixels.
    confidence : ndarray, shape (..., 17)
        Per-keypoint confidence in [0, 1]; a keypoint is seen when its confidence is
        above ``min_confidence`` and its pixels are finite.

    Returns
    -------
    uv : ndarray, shape (..., 15, 2)
        Joint pixels, NaN where not seen.
    confidence : ndarray, shape (..., 15)
        Joint confidence, 0 where not seen.
    """
    xy = np.asarray(xy, dtype=float)
    conf = np.asarray(confidence, dtype=float)
    if xy.shape[-2:] != (17, 2) or conf.shape != xy.shape[:-1]:
        raise ValueError(f"expected xy (..., 17, 2) and confidence (..., 17), got {xy.shape} and {conf.shape}")
    conf = np.nan_to_num(conf, nan=0.0)
    seen = (conf > min_confidence) & np.isfinite(xy).all(axis=-1)
    conf = np.where(seen, conf, 0.0)
    xy = np.where(seen[..., None], xy, 0.0)

    lead = xy.shape[:-2]
    uv = np.full(lead + (N_JOINTS, 2), np.nan)
    out_conf = np.zeros(lead + (N_JOINTS,))
    direct = np.flatnonzero(_DIRECT >= 0)
    src = _DIRECT[direct]
    uv[..., direct, :] = np.where(seen[..., src, None], xy[..., src, :], np.nan)
    out_conf[..., direct] = conf[..., src]

    for joint, (a, b) in ((0, (11, 12)), (7, (5, 6))):
        both = seen[..., a] & seen[..., b]
        uv[..., joint, :] = np.where(both[..., None], 0.5 * (xy[..., a, :] + xy[..., b, :]), np.nan)
        out_conf[..., joint] = np.where(both, np.minimum(conf[..., a], conf[..., b]), 0.0)

    w = conf[..., _FACE]  # zero where not seen
    total = w.sum(axis=-1)
    n_seen = seen[..., _FACE].sum(axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        head = (w[..., None] * xy[..., _FACE, :]).sum(axis=-2) / total[..., None]
        uv[..., 8, :] = np.where((total > 0)[..., None], head, np.nan)
        out_conf[..., 8] = np.where(n_seen > 0, total / np.maximum(n_seen, 1), 0.0)
    return uv, out_conf


def read_json_file(path, what: str = "keypoint"):
    """Parse a UTF-8 JSON file; ``FileNotFoundError`` or ``ValueError`` naming the file.

    A file with NUL bytes or bytes that are not UTF-8 is refused as "not a UTF-8 JSON file";
    a JSON syntax error gives its line and column.  A UTF-8 byte-order mark is accepted.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what} file not found: {path}")
    raw = path.read_bytes()
    if b"\x00" in raw:
        raise ValueError(f"{path}: not a UTF-8 JSON file (binary data)")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not a UTF-8 JSON file (byte {exc.start} is not UTF-8)") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})") from exc
    except (ValueError, RecursionError) as exc:  # e.g. an integer of more than 4300 digits
        raise ValueError(f"{path}: not valid JSON ({parse_error(exc)})") from exc


def parse_error(exc: BaseException) -> str:
    """A parser's error in a few words, Python's own limits (the digits of an integer, the
    depth of nesting) said plainly."""
    if isinstance(exc, RecursionError):
        return "nested too deeply"
    text = str(exc)
    if "integer string conversion" in text:
        return "an integer of more than 4300 digits"
    return text.splitlines()[0] if text else type(exc).__name__


def _number_list(value, n: int, where: str) -> np.ndarray:
    if not isinstance(value, list) or len(value) != n:
        got = f"{len(value)} values" if isinstance(value, list) else type(value).__name__
        raise ValueError(f"{where}: expected a list of {n} numbers, got {got}")
    if not all(v is None or (isinstance(v, (int, float)) and not isinstance(v, bool)) for v in value):
        raise ValueError(f"{where}: expected numbers")  # not nested lists, strings or booleans
    try:
        arr = np.array([np.nan if v is None else v for v in value], dtype=float)
    except (TypeError, ValueError, OverflowError) as exc:  # OverflowError: an integer beyond floats
        raise ValueError(f"{where}: expected numbers") from exc
    return arr


def _frame_id(value, where: str) -> int:
    ok = not isinstance(value, bool) and isinstance(value, (int, float))
    if ok and isinstance(value, float):
        ok = value.is_integer()  # False for NaN and infinities
    if ok:
        ok = -_INT64 <= int(value) < _INT64
    if not ok:
        shown = repr(value)[:40]
        raise ValueError(f"{where}: expected an integer frame number (64 bits), got {shown}")
    return int(value)


def _score(value) -> float | None:
    """A person's ranking score, or None when it is missing or not a finite number."""
    if isinstance(value, list):  # some MMPose versions wrap the bbox score
        value = value[0] if value else None
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    try:
        value = float(value)
    except OverflowError:
        return None
    return value if np.isfinite(value) else None


def _camera_field(item: dict, where: str) -> str | None:
    """The entry's ``"camera"`` / ``"camera_name"`` as a string, or None without one."""
    names = []
    for key in ("camera", "camera_name"):
        if key in item:
            value = item[key]
            if isinstance(value, bool) or not isinstance(value, (str, int)) or value == "":
                raise ValueError(f"{where}.{key}: expected a camera name (a string), got {repr(value)[:40]}")
            names.append(str(value))
    if len(set(names)) > 1:
        raise ValueError(f"{where}: 'camera' {names[0]!r} and 'camera_name' {names[1]!r} differ")
    return names[0] if names else None


class _Entry(NamedTuple):
    frame: int
    xy: np.ndarray  # (17, 2)
    conf: np.ndarray  # (17,), raw
    score: float | None
    camera: str | None
    where: str  # the entry, for messages
    conf_where: str  # the field holding the confidences


def _entries(data, path: Path) -> Iterator[_Entry]:
    """Every person in the file (layouts in the module docstring)."""
    if isinstance(data, list):
        layout, items, flags = "results", data, False
    elif isinstance(data, dict) and "annotations" in data:
        layout, items, flags = "annotations", data["annotations"], True
    elif isinstance(data, dict) and "instance_info" in data:
        layout, items, flags = "instance_info", data["instance_info"], False
    else:
        keys = list(data)[:5] if isinstance(data, dict) else type(data).__name__
        raise ValueError(
            f"{path}: not a COCO keypoint file (expected a results list, or an object with "
            f"'annotations' or 'instance_info'; got {keys})"
        )
    if not isinstance(items, list):
        raise ValueError(f"{path}: {layout}: expected a list")
    for i, item in enumerate(items):
        where = f"{path}: {layout}[{i}]" if layout != "results" else f"{path}: [{i}]"
        if not isinstance(item, dict):
            raise ValueError(f"{where}: expected an object")
        camera = _camera_field(item, where)
        if layout == "instance_info":
            if "frame_id" not in item:
                raise ValueError(f"{where}: missing field 'frame_id'")
            frame = _frame_id(item["frame_id"], f"{where}.frame_id")
            instances = item.get("instances")
            if not isinstance(instances, list):
                raise ValueError(f"{where}.instances: expected a list")
            for k, inst in enumerate(instances):
                iw = f"{where}.instances[{k}]"
                if not isinstance(inst, dict) or "keypoints" not in inst:
                    raise ValueError(f"{iw}: missing field 'keypoints'")
                kp = inst["keypoints"]
                if not isinstance(kp, list) or len(kp) != 17:
                    raise ValueError(f"{iw}.keypoints: expected 17 [x, y] pairs")
                xy = np.stack([_number_list(p, 2, f"{iw}.keypoints[{j}]") for j, p in enumerate(kp)])
                _checked_pixels(xy, f"{iw}.keypoints", COCO17_NAMES)
                if "keypoint_scores" not in inst:
                    raise ValueError(f"{iw}: missing field 'keypoint_scores'")
                conf = _number_list(inst["keypoint_scores"], 17, f"{iw}.keypoint_scores")
                yield _Entry(frame, xy, conf, _score(inst.get("bbox_score")), camera, where,
                             f"{iw}.keypoint_scores")
            continue
        for key in ("image_id", "keypoints"):
            if key not in item:
                raise ValueError(f"{where}: missing field {key!r}")
        frame = _frame_id(item["image_id"], f"{where}.image_id")
        triples = _number_list(item["keypoints"], 51, f"{where}.keypoints").reshape(17, 3)
        xy, third = _checked_pixels(triples[:, :2], f"{where}.keypoints", COCO17_NAMES), triples[:, 2]
        conf = (third > 0).astype(float) if flags else third
        yield _Entry(frame, xy, conf, _score(item.get("score")), camera, where, f"{where}.keypoints")


def _checked_pixels(xy: np.ndarray, where: str, names: Sequence[str]) -> np.ndarray:
    """``xy (K, 2)`` as it is; infinite pixels or pixels beyond :data:`MAX_PIXELS` refused
    naming the keypoint (NaN: not seen)."""
    bad = ~(np.isnan(xy) | (np.abs(xy) <= MAX_PIXELS))
    if bad.any():
        k, axis = (int(i[0]) for i in np.nonzero(bad))
        raise ValueError(
            f"{where}: {'xy'[axis]} = {xy[k, axis]:g} of keypoint {k} ({names[k]}) is beyond {MAX_PIXELS:g} px"
        )
    return xy


def _checked_confidence(conf: np.ndarray, where: str, clip: bool, names: Sequence[str]) -> np.ndarray:
    """NaN -> 0; values outside [0, 1] clipped, or refused naming the keypoint."""
    if not clip:
        bad = ~(np.isnan(conf) | ((conf >= 0.0) & (conf <= 1.0)))
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise ValueError(f"{where}: confidence {conf[k]} of keypoint {k} ({names[k]}) is outside [0, 1]")
    return np.clip(np.nan_to_num(conf, nan=0.0), 0.0, 1.0)


def _empty_camera() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return np.zeros(0, dtype=np.int64), np.zeros((0, N_JOINTS, 2)), np.zeros((0, N_JOINTS))


def _best_to_joints(best: dict, min_confidence: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``{frame: (rank, xy17, conf17)}`` -> sorted frames and their 15 joints."""
    if not best:
        return _empty_camera()
    frames = np.array(sorted(best), dtype=np.int64)
    xy17 = np.stack([best[f][1] for f in frames])
    conf17 = np.stack([best[f][2] for f in frames])
    uv, conf = coco17_to_joints(xy17, conf17, min_confidence)
    return frames, uv, conf


def read_coco_cameras(
    path, min_confidence: float = 0.0, *, clip_confidence: bool = True
) -> dict[str | None, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Read a COCO-17 keypoint file and split it per camera (the ``"camera"`` field).

    Parameters
    ----------
    path : path-like
        A file in one of the layouts of the module docstring.
    min_confidence : float
        Keypoints of at most this confidence are not seen.
    clip_confidence : bool
        Clip keypoint confidences to ``[0, 1]`` (default); ``False`` refuses a value
        outside it with a ``ValueError`` naming the file, the entry and the keypoint.

    Returns
    -------
    dict
        ``{camera: (frames, uv, confidence)}`` in the order the cameras first appear, each
        as :func:`read_coco_json` returns it.  A file whose entries have no camera field
        gives the single key ``None`` (also an empty file).
    """
    path = Path(path)
    data = read_json_file(path, "keypoint")
    best: dict[str | None, dict[int, tuple[float, np.ndarray, np.ndarray]]] = {}
    named: bool | None = None
    for e in _entries(data, path):
        if named is None:
            named = e.camera is not None
        elif named != (e.camera is not None):
            has = "has a" if e.camera is not None else "has no"
            raise ValueError(
                f"{e.where}: {has} 'camera' field, unlike the entries before it "
                "(either every entry names its camera or none does)"
            )
        conf = _checked_confidence(e.conf, e.conf_where, clip_confidence, COCO17_NAMES)
        rank = e.score if e.score is not None else float(conf.mean())
        frames = best.setdefault(e.camera, {})
        if e.frame not in frames or rank > frames[e.frame][0]:
            frames[e.frame] = (rank, e.xy, conf)
    if not best:
        return {None: _empty_camera()}
    return {camera: _best_to_joints(frames, min_confidence) for camera, frames in best.items()}


def read_coco_json(
    path, min_confidence: float = 0.0, *, clip_confidence: bool = True
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read one camera's COCO-17 detections (layouts in the module docstring).

    A file whose ``"camera"`` field names several cameras is refused (see
    :func:`read_coco_cameras`); ``clip_confidence`` as there.

    Returns
    -------
    frames : ndarray of int, shape (F,)
        Sorted frame numbers that hold a detection.
    uv : ndarray, shape (F, 15, 2)
        Joint pixels of the best person of each frame, NaN where not seen.
    confidence : ndarray, shape (F, 15)
        Joint confidences in [0, 1], 0 where not seen.
    """
    cameras = read_coco_cameras(path, min_confidence, clip_confidence=clip_confidence)
    if len(cameras) > 1:
        raise ValueError(
            f"{path}: holds the detections of {len(cameras)} cameras ({', '.join(map(str, cameras))}) "
            "in its 'camera' field; read it with read_coco_cameras or observations.detections.load_detections"
        )
    return next(iter(cameras.values()))


# -- writing ----------------------------------------------------------------------------


def _joint_arrays(uv, visible, confidence) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Checked ``(uv, seen, conf)`` of ``(..., 15)`` joints: zeros where not seen.

    A joint is seen when it is visible with finite pixels and a non-NaN confidence;
    without confidences a seen joint has confidence 1.
    """
    uv = np.asarray(uv, dtype=float)
    if uv.ndim < 2 or uv.shape[-2:] != (N_JOINTS, 2):
        raise ValueError(f"uv: expected shape (..., {N_JOINTS}, 2), got {uv.shape}")
    visible = np.asarray(visible)
    if visible.shape != uv.shape[:-1] or visible.dtype != bool:
        raise ValueError(f"visible: expected booleans of shape {uv.shape[:-1]}, got {visible.dtype} {visible.shape}")
    seen = visible & np.isfinite(uv).all(axis=-1)
    if confidence is None:
        conf = seen.astype(float)
    else:
        conf = np.asarray(confidence, dtype=float)
        if conf.shape != visible.shape:
            raise ValueError(f"confidence: expected shape {visible.shape}, got {conf.shape}")
        seen &= ~np.isnan(conf)
        if np.any(seen & ~((conf >= 0.0) & (conf <= 1.0))):
            raise ValueError("confidence: values of visible keypoints must be in [0, 1]")
        conf = np.where(seen, conf, 0.0)
    return np.where(seen[..., None], uv, 0.0), seen, conf


def joints_to_coco17(uv, visible, confidence=None) -> tuple[np.ndarray, np.ndarray]:
    """The COCO-17 keypoints that :func:`coco17_to_joints` maps back to these joints.

    Parameters
    ----------
    uv : array_like, shape (..., 15, 2)
    visible : array_like of bool, shape (..., 15)
    confidence : array_like, shape (..., 15), optional
        In [0, 1] where visible; default 1 for every visible joint.

    Returns
    -------
    xy : ndarray, shape (..., 17, 2)
        Keypoint pixels, 0 where not seen.
    confidence : ndarray, shape (..., 17)
        0 where not seen.  The head goes to the nose; pelvis and neck are not written
        (what round-trips: module docstring).
    """
    uv, _, conf = _joint_arrays(uv, visible, confidence)
    lead = uv.shape[:-2]
    xy = np.zeros(lead + (17, 2))
    out = np.zeros(lead + (17,))
    direct = np.flatnonzero(_DIRECT >= 0)
    xy[..., _DIRECT[direct], :] = uv[..., direct, :]
    out[..., _DIRECT[direct]] = conf[..., direct]
    xy[..., 0, :] = uv[..., 8, :]  # head -> nose
    out[..., 0] = conf[..., 8]
    return xy, out


def _image_ids(image_ids, T: int) -> np.ndarray:
    if image_ids is None:
        return np.arange(T, dtype=np.int64)
    ids = np.asarray(image_ids)
    if ids.shape != (T,) or ids.dtype.kind not in "iu":
        raise ValueError(f"image_ids: expected {T} integers, got {ids.dtype} {ids.shape}")
    if np.unique(ids).size != T:
        raise ValueError("image_ids: must be distinct (one entry per image)")
    return ids.astype(np.int64)


def coco_results(uv, visible, confidence=None, *, image_ids=None, camera=None) -> list[dict]:
    """COCO results entries of one camera ``(T, 15, ...)`` or of several ``(C, T, 15, ...)``.

    ``camera`` is ``None`` or a name for one camera (written as the ``"camera"`` field of
    every entry), a sequence of ``C`` names for several.  One entry per camera and frame,
    cameras first; the rules are those of :func:`write_coco_json`.
    """
    uv = np.asarray(uv, dtype=float)
    visible = np.asarray(visible)
    if uv.ndim == 3:
        if camera is not None and not isinstance(camera, str):
            raise ValueError(f"camera: expected one name for uv of shape {uv.shape}, got {camera!r}")
        cameras = [camera]
        uv, visible = uv[None], visible[None]
        confidence = None if confidence is None else np.asarray(confidence, dtype=float)[None]
    elif uv.ndim == 4:
        if camera is None or isinstance(camera, str) or len(camera) != uv.shape[0]:
            raise ValueError(f"camera: expected {uv.shape[0]} names for uv of shape {uv.shape}, got {camera!r}")
        cameras = [str(c) for c in camera]
    else:
        raise ValueError(f"uv: expected shape (T, {N_JOINTS}, 2) or (C, T, {N_JOINTS}, 2), got {uv.shape}")
    xy, conf = joints_to_coco17(uv, visible, confidence)
    ids = _image_ids(image_ids, uv.shape[1]).tolist()
    n_seen = (conf > 0).sum(axis=-1)
    scores = np.where(n_seen > 0, conf.sum(axis=-1) / np.maximum(n_seen, 1), 0.0).tolist()
    triples = np.concatenate([xy, conf[..., None]], axis=-1).reshape(xy.shape[:2] + (51,)).tolist()
    entries = []
    for name, kps, score in zip(cameras, triples, scores):
        extra = {} if name is None else {"camera": name}
        entries += [
            {"image_id": i, "category_id": 1, "keypoints": k, "score": s, **extra}
            for i, k, s in zip(ids, kps, score)
        ]
    return entries


def write_coco_json(
    path, uv, visible, confidence=None, *, image_ids=None, camera=None
) -> Path:
    """Write detections of the 15 joints as a COCO-17 results file (atomically).

    Parameters
    ----------
    path : path-like
        The file; its folder must exist.
    uv : array_like, shape (T, 15, 2), or (C, T, 15, 2) with ``camera`` naming the C cameras
        Pixels; NaN or invisible joints are written unseen (``0, 0, 0``).
    visible : array_like of bool, shape (T, 15) (or (C, T, 15))
    confidence : array_like, shape (T, 15) (or (C, T, 15)), optional
        In [0, 1] where visible; written as the third value of each keypoint.  Default 1.
    image_ids : array_like of int, shape (T,), optional
        Distinct image (frame) id of each frame; default ``0 .. T - 1``.
    camera : str or sequence of str, optional
        Written as the ``"camera"`` field of each entry (see :func:`read_coco_cameras`).

    Returns
    -------
    Path
        ``path``.  What a round trip through :func:`read_coco_json` gives back is listed in
        the module docstring (pelvis and neck are rebuilt from hips and shoulders; the head
        is written as the nose).
    """
    entries = coco_results(uv, visible, confidence, image_ids=image_ids, camera=camera)
    text = "[\n" + ",\n".join(json.dumps(e, allow_nan=False) for e in entries) + "\n]\n" if entries else "[]\n"
    return atomic_write_text(path, text)
