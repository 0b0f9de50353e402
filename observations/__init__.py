"""What the tracker is scored against: calibrated cameras, 2D keypoints, their likelihood.

Works on 3D joint positions ``(..., 15, 3)`` in metres (the body model's joint order, see
:mod:`observations.coco`) and depends on neither ``tracker`` nor ``priors``.
"""
from .camera import NEAR_M, Camera, CameraRig
from .coco import (
    COCO17_NAMES,
    COCO_SIGMAS,
    JOINT_NAMES,
    LEFT_RIGHT_PAIRS,
    SIGMAS_15,
    coco17_to_joints,
    read_coco_json,
)
from .keypoints import (
    DEFAULT_SCALE_PX,
    DetectorNoise,
    KeypointLikelihood,
    Keypoints2D,
    coco_sigma_px,
    simulate,
)

__all__ = [
    "NEAR_M",
    "Camera",
    "CameraRig",
    "COCO17_NAMES",
    "COCO_SIGMAS",
    "JOINT_NAMES",
    "LEFT_RIGHT_PAIRS",
    "SIGMAS_15",
    "coco17_to_joints",
    "read_coco_json",
    "DEFAULT_SCALE_PX",
    "DetectorNoise",
    "KeypointLikelihood",
    "Keypoints2D",
    "coco_sigma_px",
    "simulate",
]
