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
confidence) is kept: the tracker follows one person.  Scores are clipped to ``[0, 1]``;
NaN scores count as 0.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .camera import read_json

__all__ = [
    "COCO17_NAMES",
    "COCO_SIGMAS",
    "JOINT_NAMES",
    "SIGMAS_15",
    "LEFT_RIGHT_PAIRS",
    "coco17_to_joints",
    "read_coco_json",
]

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


def _number_list(value, n: int, where: str) -> np.ndarray:
    if not isinstance(value, list) or len(value) != n:
        got = f"{len(value)} values" if isinstance(value, list) else type(value).__name__
        raise ValueError(f"{where}: expected a list of {n} numbers, got {got}")
    try:
        arr = np.array([np.nan if v is None else v for v in value], dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: expected numbers") from exc
    return arr


def _frame_id(value, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or float(value) != int(value):
        raise ValueError(f"{where}: expected an integer frame number, got {value!r}")
    return int(value)


def _entries(data, path: Path):
    """Yield ``(frame, xy (17, 2), conf (17,), score)`` for every person in the file."""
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
                if "keypoint_scores" not in inst:
                    raise ValueError(f"{iw}: missing field 'keypoint_scores'")
                conf = _number_list(inst["keypoint_scores"], 17, f"{iw}.keypoint_scores")
                score = inst.get("bbox_score")
                if isinstance(score, list):  # some MMPose versions wrap it
                    score = score[0] if score else None
                yield frame, xy, conf, score
            continue
        for key in ("image_id", "keypoints"):
            if key not in item:
                raise ValueError(f"{where}: missing field {key!r}")
        frame = _frame_id(item["image_id"], f"{where}.image_id")
        triples = _number_list(item["keypoints"], 51, f"{where}.keypoints").reshape(17, 3)
        xy, third = triples[:, :2], triples[:, 2]
        conf = (third > 0).astype(float) if flags else third
        yield frame, xy, conf, item.get("score")


def read_coco_json(path, min_confidence: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read one camera's COCO-17 detections (layouts in the module docstring).

    Returns
    -------
    frames : ndarray of int, shape (F,)
        Sorted frame numbers that hold a detection.
    uv : ndarray, shape (F, 15, 2)
        Joint pixels of the best person of each frame, NaN where not seen.
    confidence : ndarray, shape (F, 15)
        Joint confidences in [0, 1], 0 where not seen.
    """
    path = Path(path)
    data = read_json(path, "keypoint")
    best: dict[int, tuple[float, np.ndarray, np.ndarray]] = {}
    for frame, xy, conf, score in _entries(data, path):
        conf = np.clip(np.nan_to_num(conf, nan=0.0), 0.0, 1.0)
        rank = float(score) if isinstance(score, (int, float)) and np.isfinite(score) else float(conf.mean())
        if frame not in best or rank > best[frame][0]:
            best[frame] = (rank, xy, conf)
    frames = np.array(sorted(best), dtype=int)
    if frames.size == 0:
        return frames, np.zeros((0, N_JOINTS, 2)), np.zeros((0, N_JOINTS))
    xy17 = np.stack([best[f][1] for f in frames])
    conf17 = np.stack([best[f][2] for f in frames])
    uv, conf = coco17_to_joints(xy17, conf17, min_confidence)
    return frames, uv, conf
