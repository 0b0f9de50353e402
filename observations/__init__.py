"""What the tracker is scored against: calibrated cameras, 2D keypoints, their likelihood.

Works on 3D joint positions ``(..., 15, 3)`` in metres (the body model's joint order, see
:mod:`observations.coco`) and depends on neither ``tracker`` nor ``priors``.

**Reading detections.**  :func:`load_detections` reads every source a user has (a
folder with one COCO JSON file or OpenPose folder per camera, one COCO file, a
``Keypoints2D`` ``.npz``; :mod:`observations.detections`).  The :class:`Keypoints2D` of
this package is :class:`observations.keypoints.Keypoints2D` whose :meth:`~Keypoints2D.load`
goes through it, so that ``Keypoints2D.load("detections/")`` reads a folder: the class
of :mod:`observations.keypoints` keeps its ``load`` of its own ``.npz`` files (which
:func:`load_detections` itself uses), and the function stays the one reader with every
option; the subclass only gives it the name a user looks for first.
"""
from __future__ import annotations

from pathlib import Path

from . import keypoints as _keypoints
from .camera import NEAR_M, Camera, CameraRig
from .coco import (
    COCO17_NAMES,
    COCO_SIGMAS,
    JOINT_NAMES,
    LEFT_RIGHT_PAIRS,
    SIGMAS_15,
    coco17_to_joints,
    read_coco_json,
    write_coco_json,
)
from .detections import frame_ids, load_detections
from .keypoints import (
    DEFAULT_SCALE_PX,
    DetectorNoise,
    KeypointLikelihood,
    coco_sigma_px,
    simulate,
)
from .openpose import read_openpose_folder, write_openpose_folder
from .triangulation import Triangulation, reprojection_error, triangulate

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
    "write_coco_json",
    "read_openpose_folder",
    "write_openpose_folder",
    "load_detections",
    "frame_ids",
    "DEFAULT_SCALE_PX",
    "DetectorNoise",
    "KeypointLikelihood",
    "Keypoints2D",
    "coco_sigma_px",
    "simulate",
    "Triangulation",
    "triangulate",
    "reprojection_error",
]


class Keypoints2D(_keypoints.Keypoints2D):
    """:class:`observations.keypoints.Keypoints2D` whose :meth:`load` reads any detections.

    Everything but :meth:`load` is the base class's; instances of either work wherever
    keypoints are taken.
    """

    @classmethod
    def load(cls, path, camera_names=None, **options) -> "Keypoints2D":
        """Read detections: a folder of per-camera sources, a COCO JSON file or an ``.npz``
        (:func:`observations.load_detections`, whose module describes the layouts).

        Parameters
        ----------
        path : path-like
            A folder with one COCO JSON file ``<camera>.json`` or OpenPose folder
            ``<camera>/`` per camera, one COCO file, or a ``Keypoints2D`` ``.npz``.
        camera_names : sequence of str or CameraRig, optional
            The rig's cameras, in rig order: the sources are matched to them by name, and
            other files of the folder are left alone.  Without them the cameras are taken
            in sorted order, named by their files (a tracker puts them in its rig's order
            by name, :meth:`tracker.api.Tracker.track`), and every ``.json`` file and
            subfolder of a folder must be a camera's.
        **options
            ``min_confidence``, ``frames``, ``max_frames``, ``clip_confidence`` of
            :func:`observations.load_detections`.

        Raises
        ------
        FileNotFoundError
            No such path.
        ValueError
            Naming the file (and the field) of what cannot be read.
        """
        kp = load_detections(Path(path), camera_names, **options)
        return cls(kp.uv, kp.visible, kp.confidence, kp.settings, kp.camera_names, kp.outlier, kp.swapped)
