"""Camera rig files as plain per-camera parameters: the parsing and the writing of every
format of :mod:`observations.rig_formats`.

A reader checks a file field by field and yields one :class:`CameraParameters` per camera,
its numbers in metres and pixels; it builds no camera.  :mod:`observations.camera` makes
:class:`~observations.camera.Camera` and :class:`~observations.camera.CameraRig` objects of
them, and :mod:`observations.rig_formats` is the public face of both.  The writers take any
rig of cameras with OpenCV's parameters (:class:`RigLike`).  Every message names the file,
the camera and the key, as :mod:`observations.rig_formats` documents.

This module imports nothing of :mod:`observations` but the atomic writer and the JSON and
parse-error helpers of :mod:`observations.coco`.
"""
from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator, Mapping, Protocol

import numpy as np

from .atomic import atomic_write_text
from .coco import parse_error, read_json_file

__all__ = [
    "CameraLike",
    "CameraParameters",
    "KEY_ALIASES",
    "MAX_TRANSLATION_M",
    "RigLike",
    "SUFFIXES",
    "centre_distance",
    "check_scale",
    "opencv_cameras",
    "opencv_text",
    "read_json_rig",
    "rig_format",
    "toml_cameras",
    "toml_text",
    "write_opencv_rig",
    "write_rig",
    "write_toml_rig",
]

#: Largest distance (metres) of a camera centre from the world origin, ``|t|``: a reader
#: refuses a camera beyond it, and so does :class:`observations.camera.Camera`.
MAX_TRANSLATION_M = 1e4


def centre_distance(t: np.ndarray) -> float:
    """``|t|``, the distance of the camera centre from the world origin (metres), without
    overflowing: beyond :data:`MAX_TRANSLATION_M` the largest component stands for it."""
    reach = float(np.abs(t).max())
    return float(np.linalg.norm(t)) if reach <= MAX_TRANSLATION_M else reach


@dataclass(frozen=True)
class CameraParameters:
    """One camera of a rig file, each field checked, before it is a camera.

    Attributes
    ----------
    K : ndarray, shape (3, 3)
        Intrinsics (pixels).
    R : ndarray, shape (3, 3)
        World -> camera rotation.
    t : ndarray, shape (3,)
        Translation in metres (the file's units times ``translation_scale``).
    dist : ndarray, shape (5,), or None
        ``(k1, k2, p1, p2, k3)``; ``None`` when the file gives none.
    size : tuple of int
        ``(width, height)`` in pixels.
    name : str
    where : str
        The file and the camera, the prefix of a message about the camera as a whole
        (``"rig.toml: [cam_1]"``).
    """

    K: np.ndarray
    R: np.ndarray
    t: np.ndarray
    dist: np.ndarray | None
    size: tuple[int, int]
    name: str
    where: str


class CameraLike(Protocol):
    """What a writer reads of a camera (:class:`observations.camera.Camera` has it)."""

    name: str
    size: tuple[int, int]
    K: np.ndarray
    R: np.ndarray
    t: np.ndarray
    dist: np.ndarray

    def opencv(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(rvec, tvec, K, dist)``."""


class RigLike(Protocol):
    """What a writer reads of a rig (:class:`observations.camera.CameraRig` has it)."""

    def __len__(self) -> int:
        """The number of cameras."""

    def __iter__(self) -> Iterator[CameraLike]:
        """The cameras, in order."""

    def to_dict(self) -> dict:
        """kinetrack's JSON description."""


#: Accepted rig file suffixes (compared case-insensitively).
SUFFIXES = (".json", ".toml", ".yaml", ".yml", ".xml")

#: Per camera field: ``(TOML key or None, OpenCV FileStorage keys)``; the first OpenCV key
#: is the one written.  The one table of key names (documented in :mod:`observations.rig_formats`).
KEY_ALIASES: dict[str, tuple[str | None, tuple[str, ...]]] = {
    "name": ("name", ("name", "camera_name", "cam_name")),
    "size": ("size", ("size", "image_size", "imageSize", "resolution")),
    "width": (None, ("image_width", "width", "imageWidth")),
    "height": (None, ("image_height", "height", "imageHeight")),
    "K": ("matrix", ("camera_matrix", "K", "cameraMatrix", "intrinsic_matrix", "matrix", "M", "mtx")),
    "dist": (
        "distortions",
        ("distortion_coefficients", "dist", "distCoeffs", "dist_coeffs", "distortion", "distortions", "D"),
    ),
    "R": (None, ("R", "rotation_matrix", "Rot", "rmat")),
    "rvec": ("rotation", ("rvec", "rotation_vector", "rotation")),
    "t": ("translation", ("T", "tvec", "t", "translation", "translation_vector")),
    "fisheye": ("fisheye", ("fisheye",)),
    "model": (None, ("distortion_model",)),
}

_TOML_KEYS = {field: (toml,) for field, (toml, _) in KEY_ALIASES.items() if toml is not None}
_OPENCV_KEYS = {field: keys for field, (_, keys) in KEY_ALIASES.items()}
#: Fields whose presence makes a map a camera.
_CAMERA_FIELDS = ("K", "dist", "R", "rvec", "t")
#: ``distortion_model`` values of lens models other than OpenCV's pinhole one.
_FISHEYE_MODELS = {"fisheye", "equidistant", "equi", "kannala_brandt", "kannala-brandt"}
_ROTATION_AGREE = 1e-6
#: Largest angle (the norm of a Rodrigues vector) read; beyond it cos and sin are noise.
_MAX_ROTATION_RAD = 1e4


# -- dispatch ---------------------------------------------------------------------------
def _suffix(path: Path) -> str:
    suffix = path.suffix.lower()
    if suffix not in SUFFIXES:
        raise ValueError(
            f"{path}: unknown camera rig format (suffix {path.suffix!r}); "
            f"accepted suffixes: {', '.join(SUFFIXES)}"
        )
    return suffix


def rig_format(path: Path) -> str:
    """The format of a rig file by its suffix: ``"json"``, ``"toml"`` or ``"opencv"``.

    Raises
    ------
    ValueError
        An unknown suffix; the message lists :data:`SUFFIXES`.
    """
    suffix = _suffix(Path(path))
    return {".json": "json", ".toml": "toml"}.get(suffix, "opencv")


def check_scale(translation_scale: float) -> float:
    """``translation_scale`` as a float; ``ValueError`` unless it is a positive number."""
    try:
        scale = float(translation_scale)
    except (TypeError, ValueError):
        scale = math.nan
    if not (math.isfinite(scale) and scale > 0.0):
        raise ValueError(
            f"translation_scale: expected a positive number (metres per file unit), got {translation_scale!r}"
        )
    return scale


def read_json_rig(path: Path, translation_scale: float = 1.0) -> Any:
    """The JSON value of a kinetrack rig file (its checks are
    :meth:`observations.camera.CameraRig.from_dict`'s).

    Raises
    ------
    FileNotFoundError
        The file does not exist.
    ValueError
        ``translation_scale`` is not 1 (JSON rigs are in metres), or the file is not
        UTF-8 JSON (the message names the line).
    """
    if check_scale(translation_scale) != 1.0:
        raise ValueError(
            f"{path}: translation_scale applies to TOML and OpenCV rigs; "
            "kinetrack JSON rigs are in metres"
        )
    return read_json_file(Path(path), "camera rig")


def write_rig(rig: RigLike, path) -> Path:
    """Write ``rig`` in the format of ``path``'s suffix (see :data:`SUFFIXES`), atomically.

    Translations are written in metres.  Returns the path.
    """
    path = Path(path)
    suffix = _suffix(path)
    if suffix == ".json":
        text = json.dumps(rig.to_dict(), indent=2) + "\n"
    elif suffix == ".toml":
        text = toml_text(rig)
    else:
        text = opencv_text(rig, "xml" if suffix == ".xml" else "yaml")
    return atomic_write_text(path, text)


# -- one camera from a mapping of keys ----------------------------------------------------
def _describe(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


class _Fields:
    """One camera's key -> value mapping, looked up by field through a key table.

    ``cam`` labels the camera in messages (``"[cam_1]"``, ``"cameras[0]"``; empty for a
    file that is one camera), ``keys`` maps a field to the keys it may be stored under.
    """

    def __init__(self, data: Mapping[str, Any], keys: Mapping[str, tuple[str, ...]], path: Path, cam: str):
        self.data = data
        self.keys = keys
        self.path = path
        self.cam = cam

    def label(self, key: str) -> str:
        return f"{self.path}: {self.cam}.{key}" if self.cam else f"{self.path}: {key}"

    def where(self) -> str:
        return f"{self.path}: {self.cam}" if self.cam else str(self.path)

    def find(self, field: str) -> tuple[str, Any] | None:
        """``(key, value)`` of the first key of ``field`` present, else ``None``."""
        for key in self.keys.get(field, ()):
            if key in self.data and self.data[key] is not None:
                return key, self.data[key]
        return None

    def missing(self, field: str, also: str = "") -> ValueError:
        keys = self.keys[field]
        looked = f" (looked for {', '.join(keys)}{also})" if len(keys) > 1 or also else ""
        return ValueError(f"{self.label(keys[0])}: missing{looked}")

    def require(self, field: str) -> tuple[str, Any]:
        found = self.find(field)
        if found is None:
            raise self.missing(field)
        return found


def _numbers(value: Any, label: str) -> np.ndarray:
    if value is None or isinstance(value, (str, bytes, bool, dict)):
        raise ValueError(f"{label}: expected numbers, got {_describe(value)}")
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError, OverflowError) as exc:  # OverflowError: an integer beyond floats
        raise ValueError(f"{label}: expected numbers, got {_describe(value)}") from exc
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{label}: contains NaN or infinite values")
    return arr


def _matrix3(value: Any, label: str) -> np.ndarray:
    arr = _numbers(value, label)
    if arr.shape != (3, 3):
        raise ValueError(f"{label}: expected a 3 x 3 matrix, got shape {arr.shape}")
    return arr


def _vector(value: Any, label: str, lengths: tuple[int, ...], expected: str = "") -> np.ndarray:
    """A flat vector from ``(n,)``, ``(1, n)`` or ``(n, 1)`` with ``n`` in ``lengths``.

    The error says ``expected <expected>`` (default: ``"<n> values"``) and the shape found.
    """
    arr = _numbers(value, label)
    if arr.ndim > 2 or (arr.ndim == 2 and min(arr.shape) != 1) or arr.size not in lengths:
        expected = expected or " or ".join(str(n) for n in lengths) + " values"
        raise ValueError(f"{label}: expected {expected}, got shape {arr.shape}")
    return arr.reshape(-1)


def _pixels(value: Any, label: str) -> int:
    """A positive whole number of pixels (an integral float is accepted)."""
    number = _vector(value, label, (1,))[0]
    if not number.is_integer() or number <= 0:
        raise ValueError(f"{label}: expected a positive integer number of pixels, got {_describe(value)}")
    return int(number)


def _size(fields: _Fields) -> tuple[int, int]:
    found = fields.find("size")
    if found is not None:
        key, value = found
        label = fields.label(key)
        wh = _vector(value, label, (2,), "2 values [width, height]")
        if not all(float(v).is_integer() and v > 0 for v in wh):
            raise ValueError(f"{label}: expected two positive integers [width, height], got {wh.tolist()}")
        return int(wh[0]), int(wh[1])
    width, height = fields.find("width"), fields.find("height")
    if width is None and height is None:
        if "width" not in fields.keys:
            raise fields.missing("size")
        raise fields.missing("size", f", or {fields.keys['width'][0]} and {fields.keys['height'][0]}")
    if width is None or height is None:
        raise fields.missing("width" if width is None else "height")
    (w_key, w_value), (h_key, h_value) = width, height
    return _pixels(w_value, fields.label(w_key)), _pixels(h_value, fields.label(h_key))


def _distortion(fields: _Fields) -> np.ndarray | None:
    found = fields.find("dist")
    if found is None:
        return None
    key, value = found
    label = fields.label(key)
    dist = _vector(value, label, (0, 4, 5, 8, 12, 14), "4 or 5 coefficients (k1, k2, p1, p2[, k3])")
    if dist.size > 5 and np.any(dist[5:] != 0.0):
        raise ValueError(
            f"{label}: only OpenCV's five-coefficient model (k1, k2, p1, p2, k3) is supported; "
            f"coefficients 6-{dist.size} must be zero, got {dist[5:].tolist()}"
        )
    out = np.zeros(5)
    out[: min(dist.size, 5)] = dist[:5]
    return out


def _check_pinhole(fields: _Fields) -> None:
    flag = fields.find("fisheye")
    model = fields.find("model")
    if flag is not None and flag[1] not in (False, "false", "False", "0", ""):  # 0 == 0.0 == False
        raise ValueError(
            f"{fields.label(flag[0])}: fisheye cameras are not supported "
            "(only OpenCV's pinhole model with distortion k1, k2, p1, p2, k3)"
        )
    if model is not None and str(model[1]).strip().lower() in _FISHEYE_MODELS:
        raise ValueError(
            f"{fields.label(model[0])}: the {model[1]!r} lens model is not supported "
            "(only OpenCV's pinhole model with distortion k1, k2, p1, p2, k3)"
        )


def _rotation(fields: _Fields) -> np.ndarray:
    import cv2

    matrix, rvec = fields.find("R"), fields.find("rvec")
    if matrix is None and rvec is None:
        if "R" in fields.keys:
            raise fields.missing("R", f", or a rotation vector {', '.join(fields.keys['rvec'])}")
        raise fields.missing("rvec")
    R = None if matrix is None else _matrix3(matrix[1], fields.label(matrix[0]))
    if rvec is not None:
        vec = _vector(rvec[1], fields.label(rvec[0]), (3,), "3 values (a Rodrigues vector)")
        if np.abs(vec).max() > _MAX_ROTATION_RAD or np.linalg.norm(vec) > _MAX_ROTATION_RAD:
            raise ValueError(
                f"{fields.label(rvec[0])}: a rotation of {np.abs(vec).max():g} rad or more, "
                f"beyond {_MAX_ROTATION_RAD:g} rad"
            )
        from_vec, _ = cv2.Rodrigues(vec.reshape(3, 1))
        if R is None:
            return from_vec
        diff = float(np.abs(R - from_vec).max())
        if diff > _ROTATION_AGREE:
            raise ValueError(
                f"{fields.where()}: {matrix[0]} and {rvec[0]} describe different rotations "
                f"(max difference {diff:.3g}); keep one"
            )
    return R


def _name(fields: _Fields, default: str) -> str:
    found = fields.find("name")
    return default if found is None else _name_of(found[1], fields.label(found[0]))


def _name_of(value: Any, label: str) -> str:
    """A camera name: a string, or a number as a file may hold it (``name: 3``)."""
    if isinstance(value, bool) or not isinstance(value, (str, int, float)):
        raise ValueError(f"{label}: expected a string, got {_describe(value)}")
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    return str(value)


def _camera(fields: _Fields, default_name: str, scale: float) -> CameraParameters:
    """One camera's parameters (translation times ``scale``); errors name file, camera and key."""
    _check_pinhole(fields)
    K_key, K_value = fields.require("K")
    K = _matrix3(K_value, fields.label(K_key))
    R = _rotation(fields)
    t_key, t_value = fields.require("t")
    with np.errstate(over="ignore"):  # an overflow to infinity is refused just below
        t = _vector(t_value, fields.label(t_key), (3,)) * scale
    reach = centre_distance(t)
    if reach > MAX_TRANSLATION_M:
        hint = "; a rig in millimetres needs translation_scale=0.001" if scale == 1.0 else ""
        raise ValueError(
            f"{fields.label(t_key)}: the camera is {reach:g} m from the world origin, "
            f"beyond {MAX_TRANSLATION_M:g} m{hint}"
        )
    dist = _distortion(fields)
    size = _size(fields)
    name = _name(fields, default_name)
    return CameraParameters(K, R, t, dist, size, name, fields.where())


def _is_camera(data: Any, keys: Mapping[str, tuple[str, ...]]) -> bool:
    return isinstance(data, dict) and any(k in data for f in _CAMERA_FIELDS for k in keys.get(f, ()))


def _require_file(path: Path) -> None:
    if not path.is_file():
        raise FileNotFoundError(f"camera rig file not found: {path}")


# -- Anipose / Pose2Sim TOML ----------------------------------------------------------------
def _tomllib():
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib
    return tomllib


def toml_cameras(path, *, translation_scale: float = 1.0) -> Iterator[CameraParameters]:
    """The cameras of an Anipose / Pose2Sim calibration TOML (:mod:`observations.rig_formats`),
    in file order, each parsed when reached (so that errors come in file order).

    Parameters
    ----------
    path : str or Path
        The ``.toml`` file.
    translation_scale : float
        Metres per file unit of ``translation``: ``1.0`` for Pose2Sim (metres), the board's
        unit for Anipose (``0.001`` when its square size was given in millimetres).

    Yields
    ------
    CameraParameters

    Raises
    ------
    FileNotFoundError
        The file does not exist.
    ValueError
        Naming the file, and the camera and key where there is one.
    """
    path = Path(path)
    scale = check_scale(translation_scale)
    _require_file(path)
    toml = _tomllib()
    try:
        data = toml.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML (not UTF-8: {exc.reason} at byte {exc.start})") from exc
    except (ValueError, RecursionError) as exc:  # TOMLDecodeError, or an integer of 4300+ digits
        raise ValueError(f"{path}: not valid TOML ({parse_error(exc)})") from exc
    tables = [
        (key, table) for key, table in data.items() if key != "metadata" and _is_camera(table, _TOML_KEYS)
    ]
    if not tables:
        raise ValueError(
            f"{path}: no camera tables found (expected tables such as [cam_0] with "
            "matrix, distortions, rotation, translation and size)"
        )
    for key, table in tables:
        yield _camera(_Fields(table, _TOML_KEYS, path, f"[{key}]"), key, scale)


def _toml_string(text: str) -> str:
    """A TOML basic string (escapes quote, backslash and control characters)."""
    out = []
    for ch in text:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _toml_array(values) -> str:
    """Nested lists of numbers as a TOML array, floats with ``repr`` precision."""
    if isinstance(values, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_toml_array(v) for v in values) + "]"
    if isinstance(values, (int, np.integer)) and not isinstance(values, bool):
        return str(int(values))
    return repr(float(values))


_TOML_HEADER = """\
# Camera rig written by kinetrack, in Anipose / Pose2Sim calibration form.
# OpenCV convention: Xc = R X + t (world -> camera); rotation is the Rodrigues vector
# of R, translation is in metres; distortions = [k1, k2, p1, p2, k3];
# size = [width, height] and matrix in pixels.
"""


def toml_text(rig: RigLike) -> str:
    """The text of :func:`write_toml_rig`: tables ``[cam_0]``, ``[cam_1]``, ... in rig order.

    Table names are zero-padded (``cam_00`` ...) for ten or more cameras so that Anipose,
    which sorts them, keeps the rig's order.
    """
    width = len(str(len(rig) - 1))
    parts = [_TOML_HEADER]
    for i, cam in enumerate(rig):
        rvec, tvec, K, dist = cam.opencv()
        parts.append(
            f"\n[cam_{i:0{width}d}]\n"
            f"name = {_toml_string(cam.name)}\n"
            f"size = {_toml_array(list(cam.size))}\n"
            f"matrix = {_toml_array(K.tolist())}\n"
            f"distortions = {_toml_array(dist.tolist())}\n"
            f"rotation = {_toml_array(rvec.tolist())}\n"
            f"translation = {_toml_array(tvec.tolist())}\n"
            "fisheye = false\n"
        )
    return "".join(parts)


def write_toml_rig(rig: RigLike, path) -> Path:
    """Write ``rig`` as an Anipose / Pose2Sim calibration TOML (metres), atomically.

    Readable by Anipose (``CameraGroup.load``), Pose2Sim and :func:`read_toml_rig`, which
    gives back the rig to about 1e-14 (the rotation passes through a Rodrigues vector).
    Returns the path.
    """
    return atomic_write_text(path, toml_text(rig))


# -- OpenCV FileStorage -----------------------------------------------------------------------
def _cv_message(exc: BaseException) -> str:
    """The useful part of an OpenCV parse error: ``'line N: message'`` where it has one."""
    cause = exc.__cause__ if isinstance(exc, SystemError) and exc.__cause__ is not None else exc
    text = str(cause).strip()
    inner = re.search(r"in function '(.*)'\s*$", text, re.S)
    if inner:
        text = inner.group(1)
        located = re.match(r".*?\((\d+)\): (.*)$", text, re.S)
        if located:
            return f"line {located.group(1)}: {located.group(2)}"
        return text
    return text.splitlines()[-1] if text else type(cause).__name__


def _child(label: str, part: str) -> str:
    """The label of a node inside ``label`` (``"rig.yml:"`` at the top: ``"rig.yml: K"``)."""
    return f"{label} {part.lstrip('.')}" if label.endswith(":") else label + part


def _node_value(node, label: str) -> Any:
    """A FileNode as plain Python: None, float, str, list, dict or ndarray (matrices)."""
    if node.isNone() or node.empty():
        return None
    if node.isInt() or node.isReal():
        return node.real()
    if node.isString():
        return node.string()
    if node.isSeq():
        return [_node_value(node.at(i), _child(label, f"[{i}]")) for i in range(node.size())]
    if node.isMap():
        value = {key: _node_value(node.getNode(key), _child(label, f".{key}")) for key in node.keys()}
        if "data" in value and "rows" in value and "cols" in value:  # !!opencv-matrix, ROS camera_info
            return _rows_cols_data(value, label)
        return value
    raise ValueError(f"{label}: unsupported FileStorage node type {node.type()}")


def _rows_cols_data(value: dict, label: str) -> np.ndarray:
    """A matrix from ``rows``, ``cols``, ``data`` and, for an ``!!opencv-matrix``, ``dt``.

    Built here rather than by OpenCV's ``FileNode.mat()``, which crashes the process on a
    damaged size (``cols: 99999999999``) instead of raising.
    """
    data = _numbers(value["data"], _child(label, ".data")).reshape(-1)
    channels = 1
    if "dt" in value:
        dt = value["dt"]
        match = re.fullmatch(r"(\d{0,3})[ucwsifdh]", dt) if isinstance(dt, str) else None
        if match is None:
            raise ValueError(
                f"{_child(label, '.dt')}: expected an OpenCV element type such as 'd', got {_describe(dt)}"
            )
        channels = int(match.group(1) or 1)
    rows, cols = value["rows"], value["cols"]
    if not all(isinstance(n, float) and n.is_integer() and n >= 0 for n in (rows, cols)):
        raise ValueError(f"{label}: rows and cols must be integers, got {_describe(rows)} and {_describe(cols)}")
    rows, cols = int(rows), int(cols)
    if rows * cols * channels != data.size:
        raise ValueError(f"{label}: rows x cols = {rows} x {cols} but data has {data.size} values")
    return data.reshape((rows, cols) if channels == 1 else (rows, cols, channels))


def _read_filestorage(path: Path) -> Any:
    import cv2

    _require_file(path)
    raw = path.read_bytes()
    if not raw:
        raise ValueError(f"{path}: empty file (expected an OpenCV FileStorage YAML or XML rig)")
    if b"\x00" in raw:
        raise ValueError(f"{path}: not a UTF-8 text file (binary data)")
    try:
        raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not a UTF-8 text file (byte {exc.start} is not UTF-8)") from None
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as exc:
        raise ValueError(f"{path}: not a readable OpenCV FileStorage file ({_cv_message(exc)})") from exc
    try:
        if not fs.isOpened():
            raise ValueError(f"{path}: OpenCV could not open the file")
        return _node_value(fs.root(), f"{path}:")
    finally:
        fs.release()


def _opencv_cameras(path: Path, root: Any) -> list[tuple[str, dict, str]]:
    """``(label, map, default name)`` per camera, following the layouts of
    :mod:`observations.rig_formats`."""
    keys = _OPENCV_KEYS
    if isinstance(root, list):
        root = {"cameras": root}
    if not isinstance(root, dict):
        raise ValueError(f"{path}: expected a map of nodes at the top level")
    if "cameras" in root:
        cams = root["cameras"]
        if isinstance(cams, list):
            entries = [(f"cameras[{i}]", cam, f"cam{i}") for i, cam in enumerate(cams)]
        elif isinstance(cams, dict):
            entries = [(f"cameras.{name}", cam, name) for name, cam in cams.items()]
        else:
            raise ValueError(f"{path}: cameras: expected a sequence or map of cameras, got {_describe(cams)}")
        if not entries:
            raise ValueError(f"{path}: cameras: expected at least one camera")
        for label, cam, _ in entries:
            if not isinstance(cam, dict):
                raise ValueError(f"{path}: {label}: expected a map of camera keys, got {_describe(cam)}")
        return entries
    if any(k in root for k in keys["K"]):
        return [("", root, path.stem)]
    entries = [(name, node, name) for name, node in root.items() if _is_camera(node, keys)]
    if not entries:
        raise ValueError(
            f"{path}: no cameras found (expected a 'cameras' sequence, one map per camera, or one "
            f"camera's {keys['K'][0]}, {keys['R'][0]} and {keys['t'][0]} at the top level)"
        )
    return entries


def opencv_cameras(path, *, translation_scale: float = 1.0) -> Iterator[CameraParameters]:
    """The cameras of an OpenCV FileStorage YAML or XML file (:mod:`observations.rig_formats`),
    in file order, each parsed when reached (so that errors come in file order).

    Parameters
    ----------
    path : str or Path
        The ``.yaml`` / ``.yml`` / ``.xml`` file (OpenCV detects YAML or XML from the text).
    translation_scale : float
        Metres per file unit of the translations (``0.001`` for millimetres).

    Yields
    ------
    CameraParameters

    Raises
    ------
    FileNotFoundError
        The file does not exist.
    ValueError
        Naming the file, and the camera and key where there is one.
    """
    path = Path(path)
    scale = check_scale(translation_scale)
    root = _read_filestorage(path)
    for label, data, default in _opencv_cameras(path, root):
        yield _camera(_Fields(data, _OPENCV_KEYS, path, label), default, scale)


_OPENCV_COMMENT = (
    "Camera rig written by kinetrack. OpenCV convention: Xc = R X + T (world to camera), "
    "T in metres, distortion_coefficients = (k1, k2, p1, p2, k3), camera_matrix in pixels."
)


def opencv_text(rig: RigLike, fmt: str = "yaml") -> str:
    """The text of :func:`write_opencv_rig` in ``fmt`` (``"yaml"`` or ``"xml"``).

    Layout: a ``cameras`` sequence of maps with ``name``, ``image_width``,
    ``image_height``, ``camera_matrix`` (3 x 3), ``distortion_coefficients`` (1 x 5),
    ``R`` (3 x 3) and ``T`` (3 x 1), matrices as ``!!opencv-matrix`` with 17 significant
    digits.  Raises ``ValueError`` for a camera name that OpenCV would not read back
    unchanged (e.g. ``true`` in YAML).
    """
    import cv2

    if fmt not in ("yaml", "xml"):
        raise ValueError(f"fmt: expected 'yaml' or 'xml', got {fmt!r}")
    k = {field: keys[0] for field, keys in _OPENCV_KEYS.items()}
    suffix = ".yml" if fmt == "yaml" else ".xml"  # in memory, the name only picks the format
    fs = cv2.FileStorage(suffix, cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY)
    fs.writeComment(_OPENCV_COMMENT)
    fs.startWriteStruct("cameras", cv2.FileNode_SEQ)
    for cam in rig:
        fs.startWriteStruct("", cv2.FileNode_MAP)
        fs.write(k["name"], cam.name)
        fs.write(k["width"], int(cam.size[0]))
        fs.write(k["height"], int(cam.size[1]))
        fs.write(k["K"], np.array(cam.K, dtype=np.float64))
        fs.write(k["dist"], np.array(cam.dist, dtype=np.float64).reshape(1, 5))
        fs.write(k["R"], np.array(cam.R, dtype=np.float64))
        fs.write(k["t"], np.array(cam.t, dtype=np.float64).reshape(3, 1))
        fs.endWriteStruct()
    fs.endWriteStruct()
    text = fs.releaseAndGetString()
    _check_names_survive(rig, text, fmt)
    return text


def _check_names_survive(rig: RigLike, text: str, fmt: str) -> None:
    import cv2

    try:
        fs = cv2.FileStorage(text, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
        node = fs.getNode("cameras")
        back = [_name_of(_node_value(node.at(i).getNode("name"), "name"), "name") for i in range(node.size())]
        fs.release()
    except (cv2.error, SystemError, ValueError) as exc:
        raise ValueError(f"camera rig: OpenCV cannot read back its own {fmt.upper()} ({exc})") from exc
    for cam, name in zip(rig, back):
        if name != cam.name:
            raise ValueError(
                f"camera {cam.name!r}: OpenCV {fmt.upper()} would read this name back as {name!r}; "
                "rename the camera"
            )


def write_opencv_rig(rig: RigLike, path) -> Path:
    """Write ``rig`` as OpenCV FileStorage YAML (``.yaml``/``.yml``) or XML (``.xml``), atomically.

    See :func:`opencv_text` for the layout.  Returns the path.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".yaml", ".yml", ".xml"):
        raise ValueError(f"{path}: an OpenCV rig file needs the suffix .yaml, .yml or .xml")
    return atomic_write_text(path, opencv_text(rig, "xml" if suffix == ".xml" else "yaml"))

