"""Human3.6M ``D3_Positions`` files (``.cdf``) through the optional cdflib package.

A ``D3_Positions`` file (``S1/MyPoseFeatures/D3_Positions/Walking 1.cdf``) holds one
variable ``Pose`` of shape ``(1, T, 96)``: 32 joints x (x, y, z) in millimetres, world
coordinates with **Z up**, at 50 Hz.  The body model's joints are taken from
:data:`H36M_JOINTS`; the head is joint 14 ("Neck/Nose", level with the head centre like
the Acclaim ``upperneck`` end point) rather than 15 (the top of the head).  Positions are
converted to metres and to Y up by the proper rotation ``(x, y, z) -> (x, z, -y)``, so
left and right are preserved.  (The ``D3_Positions_mono`` files are in camera
coordinates and are not read here.)

Install the extra with ``pip install 'kinetrack[h36m]'`` (or ``pip install cdflib``).
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from tracker import body
from tracker.data.io.sequence import Sequence

__all__ = ["H36M_JOINTS", "H36M_FPS", "load_h36m", "z_up_to_y_up"]

H36M_FPS = 50.0

#: Body-model joint -> index among the 32 Human3.6M joints.
H36M_JOINTS: dict[str, int] = {
    "lhip": 6, "lknee": 7, "lankle": 8,
    "rhip": 1, "rknee": 2, "rankle": 3,
    "neck": 13, "head": 14,
    "lshoulder": 17, "lelbow": 18, "lwrist": 19,
    "rshoulder": 25, "relbow": 26, "rwrist": 27,
}


def z_up_to_y_up(p: np.ndarray) -> np.ndarray:
    """Rotate ``(..., 3)`` points from a Z-up to a Y-up frame: ``(x, y, z) -> (x, z, -y)``."""
    p = np.asarray(p, dtype=float)
    return np.stack([p[..., 0], p[..., 2], -p[..., 1]], axis=-1)


def _cdflib():
    try:
        import cdflib
    except ImportError:
        raise ImportError("reading Human3.6M .cdf files needs the optional package cdflib: "
                          "pip install 'kinetrack[h36m]' (or pip install cdflib)") from None
    return cdflib


def load_h36m(path: str | Path, fps: float | None = None, *, subject: str | None = None,
              action: str | None = None) -> Sequence:
    """Read a Human3.6M ``D3_Positions`` ``.cdf`` file into a :class:`Sequence`.

    Parameters
    ----------
    path : str or Path
    fps : float, optional
        Default 50 (the rate of the Human3.6M pose files).
    subject, action : str, optional
        Default: the ``S<n>`` component of the path, and the file stem ("Walking 1").

    Raises
    ------
    ImportError
        cdflib is not installed (the message says how to install it).
    ValueError
        No ``Pose`` variable, or it is not 32 x 3 values per frame.
    """
    cdflib = _cdflib()
    path = Path(path)
    src = str(path)
    if not path.is_file():
        raise FileNotFoundError(f"CDF file not found: {src}")
    try:
        cdf = cdflib.CDF(src)
    except Exception as exc:
        raise ValueError(f"{src}: not a readable CDF file ({exc})") from None
    info = cdf.cdf_info()
    names = list(getattr(info, "zVariables", [])) + list(getattr(info, "rVariables", []))
    if "Pose" not in names:
        raise ValueError(f"{src}: no 'Pose' variable (found {', '.join(names) or 'none'}); "
                         "expected a Human3.6M D3_Positions file")
    pose = np.asarray(cdf.varget("Pose"), dtype=float)
    if pose.ndim == 3 and pose.shape[0] == 1:
        pose = pose[0]
    if pose.ndim == 2 and pose.shape[1] == 96:
        pose = pose.reshape(-1, 32, 3)
    if pose.ndim != 3 or pose.shape[1:] != (32, 3):
        raise ValueError(f"{src}: 'Pose' has shape {np.shape(cdf.varget('Pose'))}, expected "
                         "(1, T, 96) = 32 joints x 3 per frame")
    pts = z_up_to_y_up(pose * 1e-3)
    out = np.empty((pose.shape[0], body.N_JOINTS, 3))
    for joint, j in H36M_JOINTS.items():
        out[:, body.JOINT_INDEX[joint]] = pts[:, j]
    if subject is None:
        subject = next((p for p in reversed(path.parts) if re.fullmatch(r"S\d+", p)), "")
    return Sequence(body.recentre_pelvis(out), H36M_FPS if fps is None else fps,
                    subject=subject, action=path.stem if action is None else action,
                    name=path.stem, source=src)
