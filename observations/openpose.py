"""OpenPose keypoints: one JSON file per frame, BODY_25 or COCO-18, mapped to the 15 joints.

**Files.**  OpenPose's ``--write_json FOLDER`` writes one file per frame,
``<name>_000000000123_keypoints.json``, each ``{"version": ..., "people": [{
"pose_keypoints_2d": [x0, y0, c0, x1, y1, c1, ...], ...}, ...]}`` with ``K`` keypoints of
its body model: 25 for ``BODY_25`` (the default model), 18 for ``COCO_18`` (``--model_pose
COCO``; ``"COCO"`` is accepted as its name).  The layout is recognised from ``K``; every
file of a folder must have the same one.  The frame number is the group of digits before
``_keypoints.json``; the frames of a folder run from its smallest to its largest number,
and a number without a file (a gap in the numbering) is a frame with no detection, as is a
file with an empty ``people`` list.  A missing keypoint is ``x = y = c = 0``: a keypoint is
seen when its confidence ``c`` is above ``min_confidence`` (default 0) and its pixels are
not NaN; infinite pixels and pixels beyond :data:`observations.coco.MAX_PIXELS` are refused,
naming the file, the person and the keypoint.  The span of the frame numbers is bounded,
since the frames of the gaps are allocated: at most ``10 * files + 1000`` frames (and
``max_frames``), so two files numbered 0 and 10**9 are refused, naming the folder and both
files, instead of allocating a billion frames.

**Person.**  As the COCO reader does without scores (:mod:`observations.coco`), the person
with the highest mean keypoint confidence over the ``K`` keypoints is kept (the first on a
tie); OpenPose writes no person score.

**Joints** (OpenPose index of each of the 15 joints)::

    joint       BODY_25                  COCO_18
    pelvis      MidHip 8                 midpoint of RHip 8 and LHip 11 (both seen)
    lhip        LHip 12                  LHip 11
    lknee       LKnee 13                 LKnee 12
    lankle      LAnkle 14                LAnkle 13
    rhip        RHip 9                   RHip 8
    rknee       RKnee 10                 RKnee 9
    rankle      RAnkle 11                RAnkle 10
    neck        Neck 1                   Neck 1
    head        face centroid of Nose 0, REye 15, LEye 16, REar 17, LEar 18 (BODY_25)
                or of Nose 0, REye 14, LEye 15, REar 16, LEar 17 (COCO_18)
    lshoulder   LShoulder 5              LShoulder 5
    lelbow      LElbow 6                 LElbow 6
    lwrist      LWrist 7                 LWrist 7
    rshoulder   RShoulder 2              RShoulder 2
    relbow      RElbow 3                 RElbow 3
    rwrist      RWrist 4                 RWrist 4

The head is the confidence-weighted mean of the seen face points, with their mean
confidence, exactly as for COCO-17; a pelvis made from the hips has the smaller of their
confidences.  OpenPose's own Neck and MidHip are used as they are (they are trained
keypoints, not midpoints; MidHip is close to the hip midpoint, the neck sits above the
shoulder line).  The six foot keypoints of BODY_25 (19-24) are not used.

**Writing** (:func:`write_openpose_folder`).  The inverse mapping: the head is written as
the nose (eyes and ears unseen), BODY_25's Neck and MidHip are the neck and pelvis, feet are
unseen.  A write -> read round trip gives back every joint of BODY_25 (the head to
rounding, ``c * x / c``); in COCO_18 the pelvis is not written and comes back only as the
hip midpoint (exactly when it is one, both hips seen, with the smaller confidence).  A
frame with nothing visible is written with an empty ``people`` list, so it stays a frame.
"""
from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Sequence

import numpy as np

from .atomic import atomic_write_text
from .coco import (
    MAX_FRAMES,
    N_JOINTS,
    _checked_confidence,
    _checked_pixels,
    _joint_arrays,
    _number_list,
    coco17_to_joints,
    joints_to_coco17,
    read_json_file,
)

__all__ = [
    "BODY25_NAMES",
    "COCO18_NAMES",
    "LAYOUTS",
    "joints_to_openpose",
    "openpose_frame_number",
    "openpose_to_joints",
    "read_openpose_folder",
    "write_openpose_folder",
]

BODY25_NAMES: tuple[str, ...] = (
    "Nose", "Neck", "RShoulder", "RElbow", "RWrist", "LShoulder", "LElbow", "LWrist",
    "MidHip", "RHip", "RKnee", "RAnkle", "LHip", "LKnee", "LAnkle",
    "REye", "LEye", "REar", "LEar",
    "LBigToe", "LSmallToe", "LHeel", "RBigToe", "RSmallToe", "RHeel",
)
COCO18_NAMES: tuple[str, ...] = (
    "Nose", "Neck", "RShoulder", "RElbow", "RWrist", "LShoulder", "LElbow", "LWrist",
    "RHip", "RKnee", "RAnkle", "LHip", "LKnee", "LAnkle", "REye", "LEye", "REar", "LEar",
)

#: Per layout: keypoint names, the OpenPose index of each COCO-17 keypoint (in the order of
#: :data:`observations.coco.COCO17_NAMES`), and the indices of Neck and MidHip (None: none).
LAYOUTS: dict[str, dict] = {
    "BODY_25": {
        "names": BODY25_NAMES,
        "coco17": np.array([0, 16, 15, 18, 17, 5, 2, 6, 3, 7, 4, 12, 9, 13, 10, 14, 11]),
        "neck": 1,
        "midhip": 8,
    },
    "COCO_18": {
        "names": COCO18_NAMES,
        "coco17": np.array([0, 15, 14, 17, 16, 5, 2, 6, 3, 7, 4, 11, 8, 12, 9, 13, 10]),
        "neck": 1,
        "midhip": None,
    },
}
_ALIASES = {"BODY_25": "BODY_25", "BODY25": "BODY_25", "COCO_18": "COCO_18", "COCO18": "COCO_18", "COCO": "COCO_18"}
_BY_SIZE = {len(v["names"]): k for k, v in LAYOUTS.items()}
_FILE = re.compile(r"(\d+)_keypoints\.json$")
#: A folder's frame numbers may span at most this many frames per file, plus the slack.
_GAP_FACTOR, _GAP_SLACK = 10, 1000
_PATTERN = "*_keypoints.json"


def _layout(name: str) -> str:
    key = _ALIASES.get(str(name).upper())
    if key is None:
        raise ValueError(f"layout: expected 'BODY_25' or 'COCO_18', got {name!r}")
    return key


def openpose_to_joints(xy, confidence, layout: str = "BODY_25", min_confidence: float = 0.0):
    """Map OpenPose keypoints to the 15 body joints (table in the module docstring).

    Parameters
    ----------
    xy : array_like, shape (..., K, 2)
        Keypoint pixels (K = 25 for BODY_25, 18 for COCO_18).
    confidence : array_like, shape (..., K)
        In [0, 1]; NaN counts as 0.  A keypoint is seen when its confidence is above
        ``min_confidence`` and its pixels are finite.

    Returns
    -------
    uv : ndarray, shape (..., 15, 2)
        NaN where not seen.
    confidence : ndarray, shape (..., 15)
        0 where not seen.
    """
    spec = LAYOUTS[_layout(layout)]
    xy = np.asarray(xy, dtype=float)
    conf = np.nan_to_num(np.asarray(confidence, dtype=float), nan=0.0)
    K = len(spec["names"])
    if xy.shape[-2:] != (K, 2) or conf.shape != xy.shape[:-1]:
        raise ValueError(f"expected xy (..., {K}, 2) and confidence (..., {K}), got {xy.shape} and {conf.shape}")
    uv, out = coco17_to_joints(xy[..., spec["coco17"], :], conf[..., spec["coco17"]], min_confidence)
    for joint, src in ((7, spec["neck"]), (0, spec["midhip"])):
        if src is None:
            continue  # COCO_18 pelvis: the hip midpoint from coco17_to_joints
        seen = (conf[..., src] > min_confidence) & np.isfinite(xy[..., src, :]).all(axis=-1)
        uv[..., joint, :] = np.where(seen[..., None], xy[..., src, :], np.nan)
        out[..., joint] = np.where(seen, conf[..., src], 0.0)
    return uv, out


def joints_to_openpose(uv, visible, confidence=None, layout: str = "BODY_25"):
    """The OpenPose keypoints that :func:`openpose_to_joints` maps back to these joints.

    Returns ``xy (..., K, 2)`` and ``confidence (..., K)``, zeros where not seen (OpenPose's
    convention for a missing keypoint).  Rules in the module docstring.
    """
    spec = LAYOUTS[_layout(layout)]
    uv, seen, conf = _joint_arrays(uv, visible, confidence)
    xy17, conf17 = joints_to_coco17(uv, seen, conf)
    lead = uv.shape[:-2]
    K = len(spec["names"])
    xy = np.zeros(lead + (K, 2))
    out = np.zeros(lead + (K,))
    xy[..., spec["coco17"], :] = xy17
    out[..., spec["coco17"]] = conf17
    for joint, dst in ((7, spec["neck"]), (0, spec["midhip"])):
        if dst is not None:
            xy[..., dst, :] = uv[..., joint, :]
            out[..., dst] = conf[..., joint]
    return xy, out


def openpose_frame_number(path) -> int:
    """Frame number of ``<name>_000000000123_keypoints.json`` (the digits before the suffix)."""
    match = _FILE.search(Path(path).name)
    if match is None:
        raise ValueError(f"{path}: no frame number in the file name (expected <name>_<digits>_keypoints.json)")
    digits = match.group(1).lstrip("0") or "0"
    if len(digits) > 19 or int(digits) >= 2**63:  # no int() of thousands of digits
        shown = digits if len(digits) <= 25 else f"of {len(digits)} digits"
        raise ValueError(f"{path}: frame number {shown} does not fit in 64 bits")
    return int(digits)


def _frame_files(folder: Path, max_frames: int) -> tuple[np.ndarray, list[Path]]:
    """Sorted frame numbers and files of an OpenPose folder; errors name the folder or file."""
    if not folder.is_dir():
        raise FileNotFoundError(f"OpenPose folder not found: {folder}")
    files = [p for p in folder.glob(_PATTERN) if p.is_file() and not p.name.startswith(".")]
    if not files:
        raise ValueError(f"{folder}: no OpenPose {_PATTERN} files")
    pairs = sorted((openpose_frame_number(p), p) for p in files)
    numbers = [n for n, _ in pairs]
    files = [p for _, p in pairs]
    for (a, fa), (b, fb) in zip(pairs, pairs[1:]):
        if a == b:
            raise ValueError(f"{folder}: files {fa.name} and {fb.name} have the same frame number {a}")
    span = numbers[-1] - numbers[0] + 1
    limit = min(max_frames, _GAP_FACTOR * len(files) + _GAP_SLACK)
    if span > limit:
        raise ValueError(
            f"{folder}: frame numbers {numbers[0]} ({files[0].name}) to {numbers[-1]} ({files[-1].name}) "
            f"span {span} frames for {len(files)} files, more than {limit} "
            f"({_GAP_FACTOR} per file + {_GAP_SLACK}, at most max_frames={max_frames})"
        )
    return np.array(numbers, dtype=np.int64), files


def _people(path: Path, K: int | None, clip: bool) -> tuple[list[tuple[np.ndarray, np.ndarray]], int | None]:
    """Every person of one frame file as ``(xy (K, 2), conf (K,))``, and the keypoint count."""
    data = read_json_file(path, "OpenPose")
    if not isinstance(data, dict) or "people" not in data:
        got = list(data)[:5] if isinstance(data, dict) else type(data).__name__
        raise ValueError(f"{path}: not an OpenPose keypoint file (expected an object with 'people'; got {got})")
    people = data["people"]
    if not isinstance(people, list):
        raise ValueError(f"{path}: people: expected a list")
    out = []
    for i, person in enumerate(people):
        where = f"{path}: people[{i}]"
        if not isinstance(person, dict) or "pose_keypoints_2d" not in person:
            raise ValueError(f"{where}: missing field 'pose_keypoints_2d'")
        values = person["pose_keypoints_2d"]
        n = len(values) if isinstance(values, list) else None
        if n is None or n % 3 or n // 3 not in _BY_SIZE:
            got = f"{n} values" if n is not None else type(values).__name__
            raise ValueError(f"{where}.pose_keypoints_2d: expected 75 (BODY_25) or 54 (COCO_18) numbers, got {got}")
        if K is not None and n // 3 != K:
            raise ValueError(
                f"{where}.pose_keypoints_2d: {n // 3} keypoints ({_BY_SIZE[n // 3]}), but the folder's "
                f"layout is {_BY_SIZE[K]} ({K} keypoints); one layout per folder"
            )
        K = n // 3
        triples = _number_list(values, n, f"{where}.pose_keypoints_2d").reshape(K, 3)
        names = LAYOUTS[_BY_SIZE[K]]["names"]
        _checked_pixels(triples[:, :2], f"{where}.pose_keypoints_2d", names)
        conf = _checked_confidence(triples[:, 2], f"{where}.pose_keypoints_2d", clip, names)
        out.append((triples[:, :2], conf))
    return out, K


def read_openpose_folder(
    folder,
    min_confidence: float = 0.0,
    *,
    layout: str = "auto",
    clip_confidence: bool = True,
    max_frames: int = MAX_FRAMES,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read one camera's OpenPose ``*_keypoints.json`` files (rules in the module docstring).

    Parameters
    ----------
    folder : path-like
        The folder ``--write_json`` wrote (not searched recursively).
    min_confidence : float
        Keypoints of at most this confidence are not seen.
    layout : {"auto", "BODY_25", "COCO_18"}
        ``"auto"`` recognises the layout from the keypoint count; a named layout refuses
        files of the other one.
    clip_confidence : bool
        Clip confidences to [0, 1] (default); ``False`` refuses values outside it,
        naming the file, the person and the keypoint.
    max_frames : int
        Largest span of frame numbers accepted (the frames of the gaps are allocated); the
        span is also at most ``10 * files + 1000``.

    Returns
    -------
    frames : ndarray of int, shape (F,)
        Every frame number from the smallest to the largest in the folder.
    uv : ndarray, shape (F, 15, 2)
        The best person's joints, NaN where not seen (all NaN in gaps and empty frames).
    confidence : ndarray, shape (F, 15)
        0 where not seen.
    """
    folder = Path(folder)
    K = None if layout == "auto" else len(LAYOUTS[_layout(layout)]["names"])
    numbers, files = _frame_files(folder, max_frames)
    best: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for number, path in zip(numbers.tolist(), files):
        people, K = _people(path, K, clip_confidence)
        if people:
            best[number] = max(people, key=lambda p: float(p[1].mean()))  # first on a tie
    frames = np.arange(numbers[0], numbers[-1] + 1, dtype=np.int64)
    uv = np.full((frames.size, N_JOINTS, 2), np.nan)
    conf = np.zeros((frames.size, N_JOINTS))
    if best:
        t = np.array(sorted(best), dtype=np.int64)
        xy = np.stack([best[f][0] for f in t.tolist()])
        c = np.stack([best[f][1] for f in t.tolist()])
        uv[t - numbers[0]], conf[t - numbers[0]] = openpose_to_joints(xy, c, _BY_SIZE[K], min_confidence)
    return frames, uv, conf


def write_openpose_folder(
    folder,
    uv,
    visible,
    confidence=None,
    *,
    layout: str = "BODY_25",
    frame_numbers: Sequence[int] | None = None,
    name: str = "frame",
) -> list[Path]:
    """Write one camera's joints as OpenPose per-frame files (inverse of the reader).

    Parameters
    ----------
    folder : path-like
        Created if missing.
    uv : array_like, shape (T, 15, 2)
    visible : array_like of bool, shape (T, 15)
    confidence : array_like, shape (T, 15), optional
        In [0, 1] where visible; default 1.
    layout : {"BODY_25", "COCO_18"}
    frame_numbers : sequence of int, optional
        Distinct non-negative frame number of each frame (default ``0 .. T - 1``); the
        reader turns numbers missing between them into frames with no detection.
    name : str
        File name prefix: ``<name>_<12-digit number>_keypoints.json``.

    Returns
    -------
    list of Path
        The files, in frame order; each is written atomically (temporary file and
        ``os.replace``).
    """
    key = _layout(layout)
    uv = np.asarray(uv, dtype=float)
    if uv.ndim != 3:
        raise ValueError(f"uv: expected shape (T, {N_JOINTS}, 2), got {uv.shape}")
    T = uv.shape[0]
    numbers = np.arange(T) if frame_numbers is None else np.asarray(frame_numbers)
    if numbers.shape != (T,) or numbers.dtype.kind not in "iu" or np.any(numbers < 0):
        raise ValueError(f"frame_numbers: expected {T} non-negative integers, got {numbers.dtype} {numbers.shape}")
    if np.unique(numbers).size != T:
        raise ValueError("frame_numbers: must be distinct")
    xy, conf = joints_to_openpose(uv, visible, confidence, key)
    seen_any = (conf > 0).any(axis=-1).tolist()
    triples = np.concatenate([xy, conf[..., None]], axis=-1).reshape(T, -1).tolist()
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for number, values, any_seen in zip(numbers.tolist(), triples, seen_any):
        people = [{"person_id": [-1], "pose_keypoints_2d": values}] if any_seen else []
        path = folder / f"{name}_{number:012d}_keypoints.json"
        atomic_write_text(path, json.dumps({"version": 1.3, "people": people}, allow_nan=False), fsync=False)
        paths.append(path)
    return paths
