"""Camera rig files in the formats people have.

:meth:`CameraRig.load <observations.camera.CameraRig.load>` and
:meth:`CameraRig.save <observations.camera.CameraRig.save>` pick the format from the
file's suffix (case-insensitive):

========================  ================================================================
suffix                    format
========================  ================================================================
``.json``                 kinetrack's own rig (:meth:`CameraRig.to_dict`), metres
``.toml``                 Anipose / Pose2Sim calibration (``calibration.toml``, ``Calib*.toml``)
``.yaml``, ``.yml``,      OpenCV ``cv::FileStorage`` (``!!opencv-matrix`` nodes, plain
``.xml``                  sequences, or ROS-style ``rows``/``cols``/``data`` maps)
========================  ================================================================

The parsing and writing are :mod:`observations.rig_io`'s, on plain per-camera parameters;
the readers here give :class:`~observations.camera.CameraRig` objects of them.

Every format holds OpenCV's convention (``Xc = R X + t``, world -> camera; distortion
``(k1, k2, p1, p2, k3)``; size ``(width, height)`` in pixels).  Writing goes to a temporary
file in the target's folder that then replaces the target
(:func:`observations.atomic.atomic_write_text`), so a reader never sees half a file.  JSON
and OpenCV (17 significant digits) round trips are bit-exact; TOML ones (the rotation
stored as a Rodrigues vector) agree to about ``1e-14``.

**Units.**  kinetrack works in metres.  Pose2Sim writes metres; Anipose writes the units of
its calibration board's square size (often millimetres), and an OpenCV calibration is in
whatever units its object points had.  ``translation_scale`` (metres per file unit, e.g.
``0.001`` for millimetres) multiplies the translations read from TOML and OpenCV files;
writers always write metres.  JSON rigs are metres by definition and refuse a scale.

Anipose / Pose2Sim TOML
-----------------------
One table per camera, in file order (Anipose itself sorts the table names, which differs
from file order only when names sort differently, e.g. ``cam_10`` before ``cam_2``; the
writer zero-pads its ``cam_<i>`` names so both agree).  Tables named ``metadata`` and tables
without any camera key are skipped::

    [cam_0]
    name = "A"                  # optional, default: the table name
    size = [1280, 1024]         # [width, height]; integral floats (Pose2Sim) accepted
    matrix = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]
    distortions = [k1, k2, p1, p2]      # 4 or 5 values, padded to 5 with k3 = 0; optional
    rotation = [rx, ry, rz]     # Rodrigues vector (cv2.Rodrigues) of R
    translation = [tx, ty, tz]  # file units, times translation_scale -> metres
    fisheye = false             # true (Anipose's fisheye model) is refused

OpenCV FileStorage (YAML / XML)
-------------------------------
Three layouts are recognised, in this order:

1. a top-level ``cameras`` node: a sequence of camera maps (what :func:`write_opencv_rig`
   writes) or a map of them keyed by camera name;
2. the top level holds one camera's keys (e.g. ``camera_matrix``, ``R``, ``T``): a rig of
   that one camera, named by its ``name`` key or else the file's stem;
3. one top-level map per camera (``cam_0: {K: ..., R: ..., T: ...}``), named by its key
   unless it holds a ``name``; top-level entries that are not maps with camera keys are
   ignored.

A top-level sequence of camera maps is read like layout 1.  Matrices may be
``!!opencv-matrix`` nodes, nested or flat sequences, or ``rows``/``cols``/``data`` maps;
vectors (``dist``, ``rvec``, ``T``, ``size``) may be ``1 x n``, ``n x 1`` or flat.  A
rotation is given as a 3 x 3 matrix or a Rodrigues vector; if both are present they must
agree to 1e-6.  Distortion vectors of 8, 12 or 14 coefficients (OpenCV's rational and
thin-prism models) are accepted when the coefficients past ``k3`` are zero.  Fisheye
cameras (``fisheye: 1`` or ``distortion_model: fisheye`` / ``equidistant``) are refused.
EasyMocap's split ``intri.yml`` / ``extri.yml`` (``K_01``, ``Rot_01``, ...) is not read.

Key aliases
-----------
The keys each field is read from (held in :data:`KEY_ALIASES`); the first OpenCV key is
the one :func:`write_opencv_rig` writes, the TOML key is the only one read from TOML and
the one written there ("-": not in that format).  Where several aliases are present the
first in this order wins.

===============  ===============  ===============================================================
field            TOML key         OpenCV FileStorage keys
===============  ===============  ===============================================================
name             name             name, camera_name, cam_name
size [w, h]      size             size, image_size, imageSize, resolution
width            \\-               image_width, width, imageWidth
height           \\-               image_height, height, imageHeight
K (3 x 3)        matrix           camera_matrix, K, cameraMatrix, intrinsic_matrix, matrix, M, mtx
dist             distortions      distortion_coefficients, dist, distCoeffs, dist_coeffs,
                                  distortion, distortions, D
R (3 x 3)        \\-               R, rotation_matrix, Rot, rmat
rvec (3)         rotation         rvec, rotation_vector, rotation
t (3)            translation      T, tvec, t, translation, translation_vector
fisheye (flag)   fisheye          fisheye
model (lens)     \\-               distortion_model
===============  ===============  ===============================================================

The image size is required (``size``, or both ``width`` and ``height``), as are ``K``, a
rotation and ``t``; ``dist`` defaults to zeros.  Values no camera has are refused
(:mod:`observations.camera`): ``|t|`` beyond 1e4 m after ``translation_scale``, intrinsics
or a size beyond 1e6 pixels, distortion coefficients beyond 1e4, a Rodrigues vector of more
than 1e4 radians, an ``R`` that is not a rotation.

Errors
------
A missing field, a value of the wrong shape or out of bounds, or an unreadable file (not
UTF-8, a syntax error with its line, an OpenCV parse error) raises ``ValueError`` naming the
file, the camera and the key, e.g. ``rig.toml: [cam_1].matrix: missing`` or
``rig.yml: cameras[0].T: expected 3 values, got shape (2,)``; a file that does not exist
raises ``FileNotFoundError``, an unknown suffix a ``ValueError`` listing :data:`SUFFIXES`.
"""
from __future__ import annotations

from pathlib import Path

from .camera import CameraRig
from .rig_io import (KEY_ALIASES, SUFFIXES, opencv_cameras, opencv_text, toml_cameras, toml_text, write_opencv_rig,
                     write_rig, write_toml_rig)

__all__ = [
    "KEY_ALIASES",
    "SUFFIXES",
    "opencv_text",
    "read_opencv_rig",
    "read_rig",
    "read_toml_rig",
    "toml_text",
    "write_opencv_rig",
    "write_rig",
    "write_toml_rig",
]


def read_rig(path, *, translation_scale: float = 1.0) -> CameraRig:
    """Read a camera rig, the format chosen by the file's suffix.

    Parameters
    ----------
    path : str or Path
        A ``.json`` (kinetrack), ``.toml`` (Anipose / Pose2Sim) or ``.yaml`` / ``.yml`` /
        ``.xml`` (OpenCV FileStorage) file.
    translation_scale : float
        Metres per file unit of the translations, e.g. ``0.001`` for an Anipose
        calibration made with a board measured in millimetres.  TOML and OpenCV files only:
        JSON rigs are in metres.

    Returns
    -------
    CameraRig

    Raises
    ------
    FileNotFoundError
        The file does not exist.
    ValueError
        Unknown suffix, unreadable file, or a camera with a missing or malformed field
        (the message names the file, the camera and the key).
    """
    return CameraRig.load(path, translation_scale=translation_scale)


def read_toml_rig(path, *, translation_scale: float = 1.0) -> CameraRig:
    """Read an Anipose / Pose2Sim calibration TOML (see the module docstring).

    Parameters
    ----------
    path : str or Path
        The ``.toml`` file.
    translation_scale : float
        Metres per file unit of ``translation``: ``1.0`` for Pose2Sim (metres), the board's
        unit for Anipose (``0.001`` when its square size was given in millimetres).

    Returns
    -------
    CameraRig
    """
    path = Path(path)
    return CameraRig.from_parameters(toml_cameras(path, translation_scale=translation_scale), where=str(path))


def read_opencv_rig(path, *, translation_scale: float = 1.0) -> CameraRig:
    """Read a rig from an OpenCV FileStorage YAML or XML file (see the module docstring).

    Parameters
    ----------
    path : str or Path
        The ``.yaml`` / ``.yml`` / ``.xml`` file (OpenCV detects YAML or XML from the text).
    translation_scale : float
        Metres per file unit of the translations (``0.001`` for millimetres).

    Returns
    -------
    CameraRig
    """
    path = Path(path)
    return CameraRig.from_parameters(opencv_cameras(path, translation_scale=translation_scale), where=str(path))
