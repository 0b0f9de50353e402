"""Acclaim ASF/AMC motion capture: skeleton, motion, forward kinematics, 15 landmarks.

An Acclaim recording is two files: the **ASF** describes one subject's skeleton (bones
with a rest direction, a length, a local axis and their degrees of freedom) and the
**AMC** gives, frame by frame, the root translation and rotation and every bone's joint
angles.  This module reads both and runs the standard Acclaim forward kinematics
(the convention of the CMU database and its reference readers):

* Each bone ``b`` has a constant axis rotation ``C_b`` from its ASF ``axis a1 a2 a3 ORDER``
  line: value ``i`` is the angle about the axis named by letter ``i`` of ``ORDER``, and the
  rotations are applied in that order (``XYZ``: ``C = Rz(a3) Ry(a2) Rx(a1)``).
* The frame's local rotation ``L_b`` comes from the AMC values of the bone's ``dof`` list
  (``rx ry rz`` in the listed order, the first listed applied first, as for ``C``).
* The global rotation is ``G_b = G_parent C_b L_b C_b^-1`` and the bone runs from its
  parent's end point to ``end_b = end_parent + G_b (direction_b * length_b)``; directions
  are given in the world frame of the rest pose.
* The root has ``C_root`` from its ``orientation`` and ``axis`` lines and ``L_root`` from
  the AMC rotation channels in the order of its ``order`` line; the AMC translation
  channels give its position (absolute; a missing one keeps the ASF ``position``).

**Units.**  ``:units length u`` means one file unit is ``1/u`` inches, so metres =
``value / u * 0.0254`` (CMU and HDM05: ``u = 0.45``); this applies to bone lengths, the
root position and the AMC translations.  Angles are degrees unless the ASF says
``angle rad`` (the AMC's ``:DEGREES``/``:RADIANS`` keyword, when present, decides for the
AMC values).  Acclaim data are Y up; nothing is rotated.

**Landmarks.**  The body model's 15 joints are end points of Acclaim bones
(:data:`LANDMARK_BONES`, as in the corpus's PROVENANCE.md): hips = ``lhipjoint`` /
``rhipjoint``, knees = ``lfemur`` / ``rfemur``, ankles = ``ltibia`` / ``rtibia``, neck =
``thorax``, head = ``upperneck`` (the head centre; ``head`` is its top), shoulders =
``lclavicle`` / ``rclavicle``, elbows = ``lhumerus`` / ``rhumerus``, wrists = ``lradius`` /
``rradius``.  The pelvis is the hip centre (the midpoint of the hips), *not* the Acclaim
root, which sits a few centimetres above and behind the hip line.

**Damaged files.**  Every error names the file and the line or frame.  A frame that lacks
some of the skeleton's moving bones is *truncated*: if it is the last frame of the file
it is dropped with a :class:`TruncatedFrameWarning` naming it (a capture that stopped
mid-write, like the last frame of CMU ``64_golf01.amc``); anywhere else the file is
refused with a ``ValueError``, since dropping frames in the middle would change the
timing.  Unknown bone names, wrong value counts, non-numeric or non-finite values, frame
numbers out of sequence and files without frames are refused (``ValueError``), and so are
absurd values (:mod:`tracker.data.io.sequence`): an angle beyond 1e4 degrees (the AMC's joint
and root rotations, the ASF's ``axis`` and ``orientation``), a length or position beyond
1e5 file units (the AMC's root translation, the ASF's ``position``, ``direction`` and bone
``length``), a negative bone length, a ``:units length`` outside [1e-5, 1e5] and a frame
number of more than 18 digits.

**Speed.**  The AMC body is tokenised in one pass and, when every frame has the layout of
the first one (the usual case), converted with a handful of numpy calls; otherwise a
line-by-line reader takes over, which also produces the precise error messages.  The
kinematics loop over the 31 bones and are vectorised over frames.  :func:`load_amc`
caches the 15 landmarks per file content (:mod:`tracker.data.io.cache`).
"""
from __future__ import annotations

import hashlib
import math
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tracker import body
from tracker.data.io import cache as _cache
from tracker.data.io._rotations import euler, rotate_columns
from tracker.data.io.index import index_entry_for
from tracker.data.io.sequence import MAX_ANGLE_DEG, MAX_FILE_LENGTH, Sequence

__all__ = [
    "LANDMARK_BONES",
    "INCH",
    "DEFAULT_FPS",
    "TruncatedFrameWarning",
    "AcclaimBone",
    "Skeleton",
    "AMCMotion",
    "read_asf",
    "read_amc",
    "find_asf",
    "landmarks",
    "load_amc",
]

PARSER_VERSION = "acclaim-2"
INCH = 0.0254
DEFAULT_FPS = 120.0

#: Body-model joint -> the Acclaim bone whose end point it is (pelvis: the hip centre).
LANDMARK_BONES: dict[str, str] = {
    "lhip": "lhipjoint", "lknee": "lfemur", "lankle": "ltibia",
    "rhip": "rhipjoint", "rknee": "rfemur", "rankle": "rtibia",
    "neck": "thorax", "head": "upperneck",
    "lshoulder": "lclavicle", "lelbow": "lhumerus", "lwrist": "lradius",
    "rshoulder": "rclavicle", "relbow": "rhumerus", "rwrist": "rradius",
}

_ROT_DOFS = ("rx", "ry", "rz")
_ROOT_CHANNELS = ("tx", "ty", "tz", "rx", "ry", "rz")


class TruncatedFrameWarning(UserWarning):
    """The last frame of an AMC file lacked bones and was dropped."""


# --------------------------------------------------------------------------- skeleton


@dataclass
class AcclaimBone:
    """One ASF bone (lengths in metres, angles in radians)."""

    name: str
    direction: np.ndarray            # (3,) unit vector, world frame of the rest pose
    length: float                    # metres
    axis: np.ndarray                 # (3,) radians, the angles of the axis line
    axis_order: str                  # e.g. "xyz": axis[i] is about axis_order[i]
    dof: tuple[str, ...] = ()        # subset of ("rx", "ry", "rz"), AMC value order
    limits: tuple[tuple[float, float], ...] = ()   # radians, one pair per dof
    line: int = 0                    # line of the bone's "begin" in the ASF

    axis_matrix: np.ndarray = field(init=False, repr=False)  # C, (3, 3)

    def __post_init__(self) -> None:
        self.axis_matrix = euler(self.axis, self.axis_order)


@dataclass
class Skeleton:
    """An ASF skeleton: the root, the bones and the hierarchy.

    Attributes
    ----------
    bones : dict[str, AcclaimBone]
        In file order.
    parents : dict[str, str]
        Parent of every bone (``"root"`` for the root's children).
    order : tuple[str, ...]
        Bones in an order where parents come first (kinematic order).
    root_order : tuple[str, ...]
        The AMC root channels, e.g. ``("tx", "ty", "tz", "rx", "ry", "rz")``.
    """

    source: str
    name: str
    metres_per_unit: float
    angle_unit: str                  # "deg" or "rad": ASF angles and default AMC angles
    root_order: tuple[str, ...]
    root_axis: str
    root_position: np.ndarray        # (3,) metres
    root_orientation: np.ndarray     # (3,) radians
    bones: dict[str, AcclaimBone]
    parents: dict[str, str]
    order: tuple[str, ...] = field(default=())

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Names of the rows of :meth:`forward_kinematics`: ``root`` then :attr:`order`."""
        return ("root",) + self.order

    def forward_kinematics(self, root: np.ndarray, angles: dict[str, np.ndarray]) -> np.ndarray:
        """End points of all bones for every frame.

        Parameters
        ----------
        root : ndarray, shape (T, len(root_order))
            Root channels; translations in metres, rotations in radians.
        angles : dict[str, ndarray]
            For every bone with degrees of freedom, ``(T, len(dof))`` radians in the order
            of its ``dof`` line.  Bones without degrees of freedom need no entry.

        Returns
        -------
        ndarray, shape (T, 1 + n_bones, 3)
            Metres, rows in the order of :attr:`joint_names` (the root position first).
        """
        root = np.asarray(root, dtype=float)
        T = root.shape[0]
        pos = np.broadcast_to(self.root_position, (T, 3)).copy()
        rot = []
        for j, ch in enumerate(self.root_order):
            if ch[0] == "t":
                pos[:, "xyz".index(ch[1])] = root[:, j]
            else:
                rot.append((ch[1], root[:, j]))
        # Work with H_b = G_b C_b = G_parent C_b L_b: then H_child = H_b (C_b^T C_child)
        # L_child, a constant product and a few column rotations per bone, and the bone
        # vector is H_b (C_b^T direction length).
        c_root = euler(self.root_orientation, self.root_axis)
        h_root = np.broadcast_to(c_root, (T, 3, 3)).copy()
        for axis, theta in reversed(rot):
            rotate_columns(h_root, axis, theta)
        frames = {"root": (h_root, c_root)}
        ends = {"root": pos}
        out = np.empty((T, 1 + len(self.order), 3))
        out[:, 0] = pos
        for i, name in enumerate(self.order, start=1):
            b = self.bones[name]
            h_par, c_par = frames[self.parents[name]]
            c = b.axis_matrix
            h = (h_par.reshape(-1, 3) @ (c_par.T @ c)).reshape(T, 3, 3)
            if b.dof:
                vals = np.asarray(angles[name], dtype=float)
                for j in reversed(range(len(b.dof))):
                    rotate_columns(h, b.dof[j][1], vals[:, j])
            frames[name] = (h, c)
            vec = (h.reshape(-1, 3) @ (c.T @ (b.direction * b.length))).reshape(T, 3)
            ends[name] = ends[self.parents[name]] + vec
            out[:, i] = ends[name]
        return out

    def rest_positions(self) -> np.ndarray:
        """End points ``(1 + n_bones, 3)`` of the rest pose (all channels zero), metres."""
        root = np.zeros((1, len(self.root_order)))
        for j, ch in enumerate(self.root_order):
            if ch[0] == "t":
                root[0, j] = self.root_position["xyz".index(ch[1])]
        ang = {n: np.zeros((1, len(b.dof))) for n, b in self.bones.items() if b.dof}
        return self.forward_kinematics(root, ang)[0]

    def require_landmarks(self) -> None:
        """Raise ``ValueError`` naming the ASF and the bone if a landmark bone is missing."""
        for joint, bone in LANDMARK_BONES.items():
            if bone not in self.bones:
                raise ValueError(f"{self.source}: the skeleton has no bone '{bone}', which the "
                                 f"body model needs for the joint '{joint}'")


def _floats(tokens: list[str], path: str, lineno: int, what: str, n: int | None = None,
            bound: tuple[float, str] | None = None) -> list[float]:
    """The numbers of a line; with ``bound = (limit, unit)`` finite and at most ``limit``."""
    if n is not None and len(tokens) != n:
        raise ValueError(f"{path}:{lineno}: '{what}' needs {n} numbers, got {len(tokens)}")
    try:
        vals = [float(t) for t in tokens]
    except ValueError:
        raise ValueError(f"{path}:{lineno}: '{what}' has a non-numeric value in "
                         f"{' '.join(tokens)!r}") from None
    if bound is not None:
        if not all(map(math.isfinite, vals)):
            raise ValueError(f"{path}:{lineno}: '{what}' has a NaN or infinite value")
        limit, unit = bound
        far = next((v for v in vals if abs(v) > limit), None)
        if far is not None:
            raise ValueError(f"{path}:{lineno}: '{what}' value {far:g} is beyond {limit:g} {unit}")
    return vals


def _angle_bound(unit: str) -> tuple[float, str]:
    """(limit, unit) of an angle in ``unit`` ("deg" or "rad"): :data:`MAX_ANGLE_DEG` degrees."""
    return (MAX_ANGLE_DEG, "degrees") if unit == "deg" else (math.radians(MAX_ANGLE_DEG), "radians")


_LENGTH_BOUND = (MAX_FILE_LENGTH, "length units")


def _parse_limits(tokens: list[str], path: str, lineno: int) -> list[tuple[float, float]]:
    text = " ".join(tokens)
    pairs = re.findall(r"\(\s*([^\s()]+)\s+([^\s()]+)\s*\)", text)
    if len(pairs) * 2 != len(text.replace("(", " ").replace(")", " ").split()):
        raise ValueError(f"{path}:{lineno}: malformed limits {text!r}")
    return [tuple(_floats(list(p), path, lineno, "limits")) for p in pairs]


def read_asf(path: str | Path) -> Skeleton:
    """Read an Acclaim ASF skeleton.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    Skeleton

    Raises
    ------
    FileNotFoundError
        The file does not exist.
    ValueError
        A malformed line (named), a bone without name, direction or length, an unknown
        degree of freedom, a hierarchy naming an unknown bone, a bone with two parents or
        none, or a cycle.
    """
    path = Path(path)
    src = str(path)
    if not path.is_file():
        raise FileNotFoundError(f"ASF skeleton not found: {src}")
    lines = path.read_bytes().decode("latin-1").splitlines()
    name = path.stem
    length_unit = 1.0
    angle_unit = "deg"
    root_order: tuple[str, ...] = _ROOT_CHANNELS
    root_axis = "xyz"
    root_pos = [0.0, 0.0, 0.0]
    root_ori = [0.0, 0.0, 0.0]
    raw_bones: list[dict] = []
    cur: dict | None = None
    hierarchy: list[tuple[int, list[str]]] = []
    section = ""
    in_block = False
    last_key = ""
    for lineno, raw in enumerate(lines, start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        if line.startswith(":"):
            if cur is not None:
                raise ValueError(f"{src}:{cur['line']}: bone block without 'end'")
            key, _, rest = line[1:].partition(" ")
            section = key.lower()
            in_block = False
            if section == "name" and rest.strip():
                name = rest.strip()
            continue
        tok = line.split()
        key = tok[0].lower()
        if section == "units":
            if key == "length":
                (length_unit,) = _floats(tok[1:], src, lineno, "length", 1)
                if not 1 / MAX_FILE_LENGTH <= length_unit <= MAX_FILE_LENGTH:
                    raise ValueError(f"{src}:{lineno}: units length must be between "
                                     f"{1 / MAX_FILE_LENGTH:g} and {MAX_FILE_LENGTH:g}, "
                                     f"got {length_unit:g}")
            elif key == "angle":
                if len(tok) != 2 or tok[1].lower() not in ("deg", "rad"):
                    raise ValueError(f"{src}:{lineno}: units angle must be 'deg' or 'rad'")
                angle_unit = tok[1].lower()
        elif section == "root":
            if key == "order":
                chans = tuple(t.lower() for t in tok[1:])
                bad = [t for t in chans if t not in _ROOT_CHANNELS]
                if bad or len(set(chans)) != len(chans):
                    raise ValueError(f"{src}:{lineno}: root order must use TX TY TZ RX RY RZ "
                                     f"once each, got {' '.join(tok[1:])!r}")
                root_order = chans
            elif key == "axis":
                if len(tok) != 2 or sorted(tok[1].lower()) != ["x", "y", "z"]:
                    raise ValueError(f"{src}:{lineno}: root axis must be an order like XYZ")
                root_axis = tok[1].lower()
            elif key == "position":
                root_pos = _floats(tok[1:], src, lineno, "position", 3, _LENGTH_BOUND)
            elif key == "orientation":
                root_ori = _floats(tok[1:], src, lineno, "orientation", 3,
                                   _angle_bound(angle_unit))
        elif section == "bonedata":
            if key == "begin":
                if cur is not None:
                    raise ValueError(f"{src}:{lineno}: 'begin' inside a bone block "
                                     f"(line {cur['line']})")
                cur = {"line": lineno}
                last_key = ""
            elif key == "end":
                if cur is None:
                    raise ValueError(f"{src}:{lineno}: 'end' without 'begin'")
                raw_bones.append(cur)
                cur = None
            elif cur is None:
                raise ValueError(f"{src}:{lineno}: bone data outside a begin/end block")
            elif key == "name":
                cur["name"] = tok[1] if len(tok) > 1 else ""
            elif key == "direction":
                cur["direction"] = _floats(tok[1:], src, lineno, "direction", 3, _LENGTH_BOUND)
            elif key == "length":
                (cur["length"],) = _floats(tok[1:], src, lineno, "length", 1, _LENGTH_BOUND)
                if cur["length"] < 0:
                    raise ValueError(f"{src}:{lineno}: bone length must not be negative")
            elif key == "axis":
                if len(tok) != 5 or sorted(tok[4].lower()) != ["x", "y", "z"]:
                    raise ValueError(f"{src}:{lineno}: axis needs three angles and an order "
                                     f"like XYZ, got {line!r}")
                cur["axis"] = _floats(tok[1:4], src, lineno, "axis", 3, _angle_bound(angle_unit))
                cur["axis_order"] = tok[4].lower()
            elif key == "dof":
                dof = tuple(t.lower() for t in tok[1:])
                bad = [d for d in dof if d not in _ROT_DOFS]
                if bad:
                    raise ValueError(f"{src}:{lineno}: degree of freedom {bad[0]!r} is not "
                                     "supported (only rx, ry, rz)")
                if len(set(dof)) != len(dof):
                    raise ValueError(f"{src}:{lineno}: repeated degree of freedom in {line!r}")
                cur["dof"] = dof
            elif key == "limits":
                cur["limits"] = _parse_limits(tok[1:], src, lineno)
                cur["limits_line"] = lineno
            elif key.startswith("(") and last_key == "limits":
                cur["limits"] = cur.get("limits", []) + _parse_limits(tok, src, lineno)
                continue
            last_key = key
        elif section == "hierarchy":
            if key == "begin":
                in_block = True
            elif key == "end":
                in_block = False
            elif in_block:
                hierarchy.append((lineno, tok))
    if cur is not None:
        raise ValueError(f"{src}:{cur['line']}: bone block without 'end'")

    a_scale = np.pi / 180.0 if angle_unit == "deg" else 1.0
    m_per_unit = INCH / length_unit
    bones: dict[str, AcclaimBone] = {}
    for rb in raw_bones:
        for req in ("name", "direction", "length"):
            if not rb.get(req):
                if req == "length" and rb.get("length") == 0.0:
                    continue
                raise ValueError(f"{src}:{rb['line']}: bone block without '{req}'")
        bname = rb["name"]
        if bname in bones or bname == "root":
            raise ValueError(f"{src}:{rb['line']}: bone '{bname}' is defined twice")
        d = np.asarray(rb["direction"], dtype=float)
        n = np.linalg.norm(d)
        if rb["length"] != 0.0 and n < 1e-12:
            raise ValueError(f"{src}:{rb['line']}: bone '{bname}' has a zero direction")
        dof = rb.get("dof", ())
        limits = tuple((lo * a_scale, hi * a_scale) for lo, hi in rb.get("limits", []))
        if limits and len(limits) != len(dof):
            raise ValueError(f"{src}:{rb.get('limits_line', rb['line'])}: bone '{bname}' has "
                             f"{len(limits)} limits for {len(dof)} degrees of freedom")
        bones[bname] = AcclaimBone(
            name=bname,
            direction=d / n if n > 0 else d,
            length=float(rb["length"]) * m_per_unit,
            axis=np.asarray(rb.get("axis", [0.0, 0.0, 0.0])) * a_scale,
            axis_order=rb.get("axis_order", "xyz"),
            dof=dof,
            limits=limits,
            line=rb["line"],
        )
    parents: dict[str, str] = {}
    for lineno, tok in hierarchy:
        par = tok[0]
        if par != "root" and par not in bones:
            raise ValueError(f"{src}:{lineno}: hierarchy names an unknown bone '{par}'")
        for child in tok[1:]:
            if child not in bones:
                raise ValueError(f"{src}:{lineno}: hierarchy names an unknown bone '{child}'")
            if child in parents:
                raise ValueError(f"{src}:{lineno}: bone '{child}' has two parents "
                                 f"('{parents[child]}' and '{par}')")
            parents[child] = par
    orphans = [b for b in bones if b not in parents]
    if orphans:
        raise ValueError(f"{src}: bone '{orphans[0]}' is not in the :hierarchy")
    order: list[str] = []
    placed = {"root"}
    children: dict[str, list[str]] = {}
    for b in bones:
        children.setdefault(parents[b], []).append(b)
    stack = list(reversed(children.get("root", [])))
    while stack:
        b = stack.pop()
        order.append(b)
        placed.add(b)
        stack.extend(reversed(children.get(b, [])))
    if len(order) != len(bones):
        b = next(b for b in bones if b not in placed)
        raise ValueError(f"{src}: the hierarchy has a cycle through bone '{b}'")
    return Skeleton(
        source=src,
        name=name,
        metres_per_unit=m_per_unit,
        angle_unit=angle_unit,
        root_order=root_order,
        root_axis=root_axis,
        root_position=np.asarray(root_pos, dtype=float) * m_per_unit,
        root_orientation=np.asarray(root_ori, dtype=float) * a_scale,
        bones=bones,
        parents=parents,
        order=tuple(order),
    )


# --------------------------------------------------------------------------- motion


@dataclass
class AMCMotion:
    """The channels of an AMC file, converted to metres and radians.

    Attributes
    ----------
    frames : ndarray, shape (T,)
        The AMC frame numbers (usually 1..T).
    root : ndarray, shape (T, len(skeleton.root_order))
    angles : dict[str, ndarray]
        ``(T, len(dof))`` per moving bone.
    notes : list[str]
        What the reader did that a user should know (a dropped truncated last frame).
    """

    source: str
    frames: np.ndarray
    root: np.ndarray
    angles: dict[str, np.ndarray]
    notes: list[str] = field(default_factory=list)

    @property
    def n_frames(self) -> int:
        return int(self.frames.shape[0])


def _is_int(tok: bytes) -> bool:
    return tok.isdigit()


def _amc_header(lines: list[bytes], src: str) -> tuple[int, str | None]:
    """Index of the first frame-number line and the angle unit keyword (or None)."""
    unit = None
    for i, raw in enumerate(lines):
        s = raw.strip()
        if not s or s.startswith(b"#"):
            continue
        if s.startswith(b":"):
            kw = s.split()[0].upper()
            if kw == b":DEGREES":
                unit = "deg"
            elif kw == b":RADIANS":
                unit = "rad"
            continue
        if _is_int(s):
            return i, unit
        raise ValueError(f"{src}:{i + 1}: expected a frame number, got "
                         f"{s[:40].decode('latin-1')!r}")
    raise ValueError(f"{src}: the AMC file has no frames")


def _channel_counts(skel: Skeleton) -> dict[bytes, int]:
    counts = {b.encode(): len(v.dof) for b, v in skel.bones.items()}
    counts[b"root"] = len(skel.root_order)
    return counts


def _moving(skel: Skeleton) -> list[bytes]:
    return [b"root"] + [b.encode() for b, v in skel.bones.items() if v.dof]


_MAX_FRAME_DIGITS = 18  # frame numbers below 10**18 fit in 64 bits


class _Bounds:
    """The largest absolute value of every AMC channel, in the file's units."""

    def __init__(self, skel: Skeleton, unit: str):
        angle = _angle_bound(unit)
        self.channels = {b.encode(): v.dof for b, v in skel.bones.items()}
        self.channels[b"root"] = skel.root_order
        self.limits = {
            name: [(_LENGTH_BOUND if ch[0] == "t" else angle) for ch in chans]
            for name, chans in self.channels.items()
        }

    def row(self, layout: list[tuple[bytes, int]]) -> np.ndarray:
        """Limits of the value columns of a frame with this layout."""
        return np.array([lim for name, _ in layout for lim, _ in self.limits[name]])

    def check(self, name: bytes, vals: list[float], src: str, lineno: int, frame: int) -> None:
        for v, ch, (limit, unit) in zip(vals, self.channels[name], self.limits[name]):
            if abs(v) > limit:
                raise ValueError(f"{src}:{lineno}: value {v:g} of '{name.decode('latin-1')}' {ch} "
                                 f"in frame {frame} is beyond {limit:g} {unit}")


def _amc_fast(lines: list[bytes], data: bytes, start: int, skel: Skeleton,
              bounds: _Bounds | None = None):
    """Vectorised reading when every frame repeats the first frame's layout; else None.

    ``bounds`` defaults to those of the skeleton's angle unit.
    """
    bounds = bounds or _Bounds(skel, skel.angle_unit)
    counts = _channel_counts(skel)
    layout: list[tuple[bytes, int]] = []
    for raw in lines[start + 1:]:
        tok = raw.split()
        if not tok:
            continue
        if len(tok) == 1 and _is_int(tok[0]):
            break
        if tok[0] not in counts or counts[tok[0]] != len(tok) - 1:
            return None
        layout.append((tok[0], len(tok) - 1))
    names = [n for n, _ in layout]
    if len(set(names)) != len(names) or set(_moving(skel)) - set(names):
        return None
    n_header = sum(len(raw.split()) for raw in lines[:start])
    tokens = data.split()[n_header:]
    width = 1 + sum(1 + k for _, k in layout)
    if len(tokens) % width:
        return None
    T = len(tokens) // width
    table = np.array(tokens, dtype=object).reshape(T, width)
    name_cols, value_cols, col = [], [], 1
    for _, k in layout:
        name_cols.append(col)
        value_cols.extend(range(col + 1, col + 1 + k))
        col += 1 + k
    if not (table[:, name_cols] == np.array(names, dtype=object)).all():
        return None
    if len(table[0, 0]) > _MAX_FRAME_DIGITS or len(table[-1, 0]) > _MAX_FRAME_DIGITS:
        return None
    first = int(table[0, 0])
    expected = np.array([str(i).encode() for i in range(first, first + T)], dtype=object)
    if not (table[:, 0] == expected).all():
        return None
    try:
        values = np.array(table[:, value_cols].ravel().tolist(), dtype=float).reshape(T, -1)
    except ValueError:
        return None
    if not (np.abs(values) <= bounds.row(layout)).all():  # also False for NaN
        return None
    out, col = {}, 0
    for n, k in layout:
        out[n.decode()] = values[:, col:col + k]
        col += k
    return np.arange(first, first + T), out, []


def _amc_lines(lines: list[bytes], start: int, skel: Skeleton, src: str,
               bounds: _Bounds | None = None):
    """Line-by-line reading: the general case and the precise error messages."""
    bounds = bounds or _Bounds(skel, skel.angle_unit)
    counts = _channel_counts(skel)
    moving = _moving(skel)
    frames: list[int] = []
    frame_lines: list[int] = []
    rows: list[dict[bytes, list[float]]] = []
    notes: list[str] = []
    cur: dict[bytes, list[float]] | None = None

    def missing(row):
        return [m.decode() for m in moving if m not in row]

    for i in range(start, len(lines)):
        tok = lines[i].split()
        lineno = i + 1
        if not tok or tok[0].startswith(b"#"):
            continue
        if len(tok) == 1 and _is_int(tok[0]):
            if len(tok[0]) > _MAX_FRAME_DIGITS:
                raise ValueError(f"{src}:{lineno}: frame number of {len(tok[0])} digits (at most "
                                 f"{_MAX_FRAME_DIGITS})")
            num = int(tok[0])
            if frames and num != frames[-1] + 1:
                raise ValueError(f"{src}:{lineno}: frame number {num} follows frame "
                                 f"{frames[-1]} (frames must be consecutive)")
            if cur is not None and missing(cur):
                raise ValueError(f"{src}:{frame_lines[-1]}: frame {frames[-1]} is truncated "
                                 f"(missing {', '.join(missing(cur))}); only a truncated last "
                                 "frame is dropped, one in the middle is refused")
            frames.append(num)
            frame_lines.append(lineno)
            cur = {}
            rows.append(cur)
            continue
        if cur is None:
            raise ValueError(f"{src}:{lineno}: bone values before the first frame number")
        name = tok[0]
        sname = name.decode("latin-1")
        if name not in counts:
            raise ValueError(f"{src}:{lineno}: unknown bone '{sname}' (not in the skeleton "
                             f"{skel.source})")
        if name in cur:
            raise ValueError(f"{src}:{lineno}: bone '{sname}' appears twice in frame "
                             f"{frames[-1]}")
        if len(tok) - 1 != counts[name]:
            raise ValueError(f"{src}:{lineno}: bone '{sname}' has {len(tok) - 1} values, the "
                             f"skeleton gives it {counts[name]} channels")
        try:
            vals = [float(t) for t in tok[1:]]
        except ValueError:
            bad = next(t for t in tok[1:] if not _float_ok(t))
            raise ValueError(f"{src}:{lineno}: non-numeric value "
                             f"'{bad.decode('latin-1')}' for bone '{sname}'") from None
        if not all(map(math.isfinite, vals)):
            raise ValueError(f"{src}:{lineno}: NaN or infinite value for bone '{sname}' in "
                             f"frame {frames[-1]}")
        bounds.check(name, vals, src, lineno, frames[-1])
        cur[name] = vals
    if not rows:
        raise ValueError(f"{src}: the AMC file has no frames")
    if missing(rows[-1]):
        miss = missing(rows[-1])
        msg = (f"{src}: the last frame ({frames[-1]}, line {frame_lines[-1]}) is truncated "
               f"(missing {', '.join(miss)}); dropped it")
        notes.append(msg)
        rows.pop()
        frames.pop()
        if not rows:
            raise ValueError(f"{src}: the AMC file has no complete frame")
    angles = {}
    for m in moving:
        angles[m.decode()] = np.array([r[m] for r in rows], dtype=float).reshape(len(rows), -1)
    return np.asarray(frames), angles, notes


def _float_ok(t: bytes) -> bool:
    try:
        float(t)
    except ValueError:
        return False
    return True


def read_amc(path: str | Path, skeleton: Skeleton, *, fast: bool = True) -> AMCMotion:
    """Read an AMC motion for ``skeleton``.

    Parameters
    ----------
    path : str or Path
    skeleton : Skeleton
        From :func:`read_asf`.
    fast : bool
        Try the vectorised reader first (the result is the same; ``False`` forces the
        line-by-line reader).

    Returns
    -------
    AMCMotion
        Channels in metres and radians.  A truncated last frame is dropped with a
        :class:`TruncatedFrameWarning` (also recorded in ``notes``).

    Raises
    ------
    ValueError
        See the module notes; the message names the file and the line or frame.
    """
    path = Path(path)
    src = str(path)
    if not path.is_file():
        raise FileNotFoundError(f"AMC motion not found: {src}")
    data = path.read_bytes()
    motion = _read_amc_bytes(data, src, skeleton, fast=fast)
    for n in motion.notes:
        warnings.warn(n, TruncatedFrameWarning, stacklevel=2)
    return motion


def _read_amc_bytes(data: bytes, src: str, skel: Skeleton, fast: bool = True) -> AMCMotion:
    lines = data.splitlines()
    start, unit = _amc_header(lines, src)
    unit = unit or skel.angle_unit
    bounds = _Bounds(skel, unit)
    res = _amc_fast(lines, data, start, skel, bounds) if fast else None
    if res is None:
        res = _amc_lines(lines, start, skel, src, bounds)
    frames, raw, notes = res
    a_scale = np.pi / 180.0 if unit == "deg" else 1.0
    root = raw.pop("root").copy()
    for j, ch in enumerate(skel.root_order):
        root[:, j] *= skel.metres_per_unit if ch[0] == "t" else a_scale
    angles = {n: v * a_scale for n, v in raw.items()}
    return AMCMotion(src, frames, root, angles, notes)


# --------------------------------------------------------------------------- landmarks


def landmarks(skeleton: Skeleton, joints: np.ndarray) -> np.ndarray:
    """The body model's 15 joints from full Acclaim end points.

    Parameters
    ----------
    skeleton : Skeleton
    joints : ndarray, shape (T, 1 + n_bones, 3)
        From :meth:`Skeleton.forward_kinematics`.

    Returns
    -------
    ndarray, shape (T, 15, 3)
        Metres; joint 0 is the hip centre.
    """
    skeleton.require_landmarks()
    row = {n: i for i, n in enumerate(skeleton.joint_names)}
    out = np.empty((joints.shape[0], body.N_JOINTS, 3))
    for joint, bone in LANDMARK_BONES.items():
        out[:, body.JOINT_INDEX[joint]] = joints[:, row[bone]]
    return body.recentre_pelvis(out)


def find_asf(amc_path: str | Path) -> Path:
    """The ASF skeleton of an AMC file: the one ``.asf`` in the AMC's folder.

    Raises
    ------
    FileNotFoundError
        The folder has no ``.asf`` file.
    ValueError
        The folder has several (pass ``asf=`` explicitly).
    """
    folder = Path(amc_path).resolve().parent
    found = sorted(p for p in folder.iterdir() if p.suffix.lower() == ".asf" and p.is_file())
    if not found:
        raise FileNotFoundError(f"no .asf skeleton in {folder} for {Path(amc_path).name}; "
                                "an AMC needs the ASF of its subject (pass asf=...)")
    if len(found) > 1:
        raise ValueError(f"several .asf skeletons in {folder} "
                         f"({', '.join(p.name for p in found)}); pass asf=... to choose")
    return found[0]


_SKELETONS: dict[tuple[str, str], Skeleton] = {}


def _skeleton_cached(asf: Path, digest: str) -> Skeleton:
    key = (str(asf), digest)
    sk = _SKELETONS.get(key)
    if sk is None:
        sk = read_asf(asf)
        _SKELETONS[key] = sk
    return sk


def load_amc(
    path: str | Path,
    fps: float | None = None,
    *,
    asf: str | Path | None = None,
    subject: str | None = None,
    action: str | None = None,
    issues: str | None = None,
    cache: bool = True,
) -> Sequence:
    """Read an AMC file (and its ASF) into a :class:`Sequence` of the 15 body joints.

    Parameters
    ----------
    path : str or Path
        The ``.amc`` file.
    fps : float, optional
        Frame rate (AMC files carry none).  Default: the ``fps`` of the file's row in an
        ``index.csv`` next to the subject folder (``<root>/index.csv`` for
        ``<root>/<subject>/<file>.amc``), else 120 with a warning.
    asf : str or Path, optional
        The skeleton; default the only ``.asf`` in the AMC's folder.
    subject, action, issues : str, optional
        Metadata; default from the index row, else the folder name, "" and "".
    cache : bool
        Use the parse cache of :mod:`tracker.data.io.cache` (keyed by the content of both
        files and the parser version).

    Returns
    -------
    Sequence
        ``meta`` holds ``skeleton`` (the ASF path) and ``first_frame`` (the AMC number of
        frame 0).  A dropped truncated last frame is noted in ``issues`` and warned about.
    """
    path = Path(path)
    src = str(path)
    if path.suffix.lower() != ".amc":
        raise ValueError(f"{src}: not an .amc file")
    if not path.is_file():
        raise FileNotFoundError(f"AMC motion not found: {src}")
    asf_path = Path(asf) if asf is not None else find_asf(path)
    if not asf_path.is_file():
        raise FileNotFoundError(f"ASF skeleton not found: {asf_path} (for {src})")
    data = path.read_bytes()
    asf_bytes = asf_path.read_bytes()
    asf_digest = hashlib.sha256(asf_bytes).hexdigest()
    key = _cache.content_key(PARSER_VERSION, hashlib.sha256(data).hexdigest(), asf_digest)
    hit = _cache.load(key) if cache else None
    if hit is not None and "positions" in hit and "notes" in hit and "first_frame" in hit:
        positions = hit["positions"]
        notes = [str(n) for n in hit["notes"]]
        first = int(hit["first_frame"])
    else:
        skel = _skeleton_cached(asf_path, asf_digest)
        skel.require_landmarks()
        motion = _read_amc_bytes(data, src, skel)
        positions = landmarks(skel, skel.forward_kinematics(motion.root, motion.angles))
        notes = motion.notes
        first = int(motion.frames[0])
        if cache:
            _cache.store(key, positions=positions, notes=np.array(notes, dtype=str),
                         first_frame=np.array(first))
    for n in notes:
        warnings.warn(n, TruncatedFrameWarning, stacklevel=2)
    entry = index_entry_for(path)
    if fps is None:
        if entry is not None and entry.fps is not None:
            fps = entry.fps
        else:
            warnings.warn(f"{src}: AMC files carry no frame rate and no index.csv lists this "
                          f"file; assuming {DEFAULT_FPS:g} fps (pass fps=...)", stacklevel=2)
            fps = DEFAULT_FPS
    if subject is None:
        subject = entry.subject if entry is not None and entry.subject else path.parent.name
    if action is None:
        action = entry.action if entry is not None else ""
    if issues is None:
        issues = entry.issues if entry is not None else ""
    issues = "; ".join(s for s in [issues] + [f"reader: {n}" for n in notes] if s)
    return Sequence(positions, fps, subject=subject, action=action, name=path.stem,
                    source=src, issues=issues,
                    meta={"skeleton": str(asf_path), "first_frame": first})
