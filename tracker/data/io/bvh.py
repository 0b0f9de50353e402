"""BVH (Biovision hierarchy) motion files: a general reader and a 15-joint writer.

**Reading.**  :func:`read_bvh` parses any hierarchy (``ROOT`` / ``JOINT`` / ``End Site``
with ``OFFSET`` and ``CHANNELS``) and its ``MOTION`` block; :meth:`BVHMotion.positions`
runs the forward kinematics of the file's own skeleton and returns every joint.  The
usual BVH conventions: the rotation channels of a joint are applied in the order listed
as intrinsic rotations (``Zrotation Xrotation Yrotation`` gives ``Rz Rx Ry``); a joint's
position channels, where present, *replace* the matching components of its ``OFFSET``
(exporters that give every joint six channels write the offset there); angles in degrees.
Absurd values are refused, naming the line (:mod:`tracker.data.io.sequence`): a rotation beyond
1e4 degrees, an ``OFFSET`` or position channel beyond 1e5 file units, a ``Frame Time``
outside [1e-6, 1e4] seconds, a ``CHANNELS`` count other than 0 to 6, and a hierarchy nested
more than 256 joints deep.

:func:`load_bvh` maps the file's joints onto the 15-joint body model by name
(:data:`JOINT_ALIASES`: this project's own names, then the names of the cgspeed / CMU
conversions, Mixamo-like and SMPL-like rigs; case-insensitive, a ``prefix:`` namespace is
ignored).  The pelvis is the hip centre.  BVH files carry no unit, so ``scale`` (metres
per file unit) is taken from the argument, from this project's writer (centimetres), or
from the leg length of the rest pose (thigh + shin between 0.6 and 1.2 m selects one of
m, cm, mm, inches and Acclaim units; anything else is refused with a request for
``scale``).  ``Frame Time`` gives the frame rate unless the caller passes ``fps`` (the
cgspeed conversions of CMU say 120 Hz for every subject, which is wrong for some).

**Writing.**  :func:`write_bvh` writes a hierarchy whose ``OFFSET`` s are the subject's
bone lengths (:func:`tracker.body.subject_lengths`) along the rest directions of
:data:`tracker.body.REST_DIRECTIONS`, and per-frame rotations that carry every bone onto
its recorded direction.  Branching joints get zero-offset helper joints (``hips``,
``lcollar``, ``rcollar``) so each bone has a rotation of its own.  Reading the file back
gives the positions to about 1e-8 m when the bone lengths are constant over frames, as
BVH requires; bones whose length varies (the spine and head of a recording from a finer
skeleton) are written at their median length, and :func:`write_bvh` returns the largest
resulting displacement.  Rotations are written as ``Yrotation Xrotation Zrotation`` (no
gimbal lock for an upright body turning about the vertical).
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from tracker import body
from tracker.data.io._rotations import minimal_rotation, rotate_columns
from tracker.data.io.sequence import MAX_ANGLE_DEG, MAX_FILE_LENGTH, Sequence

__all__ = ["BVHMotion", "read_bvh", "load_bvh", "write_bvh", "JOINT_ALIASES", "UNIT_SCALES"]

#: Body-model joint -> BVH joint names that mean it (first match wins).
JOINT_ALIASES: dict[str, tuple[str, ...]] = {
    "lhip": ("lhip", "LeftUpLeg", "LeftHip", "L_Hip", "LeftThigh", "LThigh"),
    "lknee": ("lknee", "LeftLeg", "LeftKnee", "L_Knee", "LeftShin", "LShin"),
    "lankle": ("lankle", "LeftFoot", "LeftAnkle", "L_Ankle"),
    "rhip": ("rhip", "RightUpLeg", "RightHip", "R_Hip", "RightThigh", "RThigh"),
    "rknee": ("rknee", "RightLeg", "RightKnee", "R_Knee", "RightShin", "RShin"),
    "rankle": ("rankle", "RightFoot", "RightAnkle", "R_Ankle"),
    "neck": ("neck", "Neck", "Neck1"),
    "head": ("head", "Head"),
    "lshoulder": ("lshoulder", "LeftArm", "LeftUpArm", "LeftUpperArm", "L_Shoulder", "LShldr"),
    "lelbow": ("lelbow", "LeftForeArm", "LeftElbow", "LeftLowArm", "L_Elbow", "LForeArm"),
    "lwrist": ("lwrist", "LeftHand", "LeftWrist", "L_Wrist", "LHand"),
    "rshoulder": ("rshoulder", "RightArm", "RightUpArm", "RightUpperArm", "R_Shoulder", "RShldr"),
    "relbow": ("relbow", "RightForeArm", "RightElbow", "RightLowArm", "R_Elbow", "RForeArm"),
    "rwrist": ("rwrist", "RightHand", "RightWrist", "R_Wrist", "RHand"),
}

#: Candidate units (metres per file unit) for files that do not say.
UNIT_SCALES: dict[str, float] = {
    "m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254, "acclaim": 0.0254 / 0.45,
}

_WRITER_UNITS = 0.01  # this module writes centimetres
_ROT_ORDER = "yxz"
_CHANNEL_AXES = {"xrotation": "x", "yrotation": "y", "zrotation": "z"}
_POSITION_AXES = {"xposition": 0, "yposition": 1, "zposition": 2}
_MAX_DEPTH = 256  # joints nested deeper than this are refused (no skeleton has them)
_FRAME_TIME = (1e-6, 1e4)  # seconds


@dataclass
class BVHMotion:
    """A BVH file: its skeleton and its channel values.

    Attributes
    ----------
    names : tuple[str, ...]
        Joints in file order; an ``End Site`` is named ``<parent>_end``.
    parents : ndarray, shape (J,)
        Parent index of every joint, -1 for the root; parents precede children.
    offsets : ndarray, shape (J, 3)
        In file units.
    channels : tuple[tuple[str, ...], ...]
        Channel names per joint (lower case), in file order.
    end_site : ndarray of bool, shape (J,)
    frame_time : float
        Seconds.
    values : ndarray, shape (T, C)
        The motion block (degrees and file units).
    """

    source: str
    names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    end_site: np.ndarray
    frame_time: float
    values: np.ndarray

    @property
    def n_frames(self) -> int:
        return int(self.values.shape[0])

    @property
    def fps(self) -> float:
        """``1 / frame_time``, rounded to an integer when within 1e-4 of one (relative):
        files print the frame time with few digits (0.0083333 for 120 Hz)."""
        f = 1.0 / self.frame_time
        r = round(f)
        return float(r) if r > 0 and abs(f - r) < 1e-4 * f else f

    def positions(self, scale: float = 1.0) -> np.ndarray:
        """Forward kinematics of the file's skeleton.

        Parameters
        ----------
        scale : float
            Metres per file unit (1 keeps file units).

        Returns
        -------
        ndarray, shape (T, J, 3)
            Every joint (end sites included), rows in the order of :attr:`names`.
        """
        T, J = self.n_frames, len(self.names)
        out = np.empty((T, J, 3))
        glob = np.empty((J, T, 3, 3))
        col = 0
        for j in range(J):
            p = int(self.parents[j])
            trans = np.broadcast_to(self.offsets[j], (T, 3)).copy()
            g = np.broadcast_to(np.eye(3), (T, 3, 3)).copy() if p < 0 else glob[p].copy()
            for ch in self.channels[j]:
                v = self.values[:, col]
                col += 1
                if ch in _POSITION_AXES:
                    trans[:, _POSITION_AXES[ch]] = v
                else:
                    rotate_columns(g, _CHANNEL_AXES[ch], np.deg2rad(v))
            if p < 0:
                out[:, j] = trans
            else:
                out[:, j] = out[:, p] + np.einsum("tij,tj->ti", glob[p], trans)
            glob[j] = g
        return out * scale

    def rest_positions(self) -> np.ndarray:
        """Joint positions ``(J, 3)`` of the rest pose (offsets only), file units."""
        out = np.zeros((len(self.names), 3))
        for j, p in enumerate(self.parents):
            out[j] = self.offsets[j] + (out[p] if p >= 0 else 0.0)
        return out


class _Tokens:
    def __init__(self, items: list[tuple[str, int]], src: str):
        self.items, self.i, self.src = items, 0, src

    def line(self) -> int:
        return self.items[min(self.i, len(self.items) - 1)][1] if self.items else 0

    def next(self, what: str) -> str:
        if self.i >= len(self.items):
            raise ValueError(f"{self.src}: the hierarchy ends early (expected {what})")
        tok = self.items[self.i][0]
        self.i += 1
        return tok

    def expect(self, word: str) -> None:
        line = self.line()
        tok = self.next(repr(word))
        if tok.upper() != word.upper():
            raise ValueError(f"{self.src}:{line}: expected {word!r}, got {tok!r}")

    def number(self, what: str, limit: float | None = None) -> float:
        line = self.line()
        tok = self.next(what)
        try:
            value = float(tok)
        except ValueError:
            raise ValueError(f"{self.src}:{line}: {what} must be a number, got {tok!r}") from None
        if limit is not None and not math.isfinite(value):
            raise ValueError(f"{self.src}:{line}: {what} must be a finite number, got {tok!r}")
        if limit is not None and abs(value) > limit:
            raise ValueError(f"{self.src}:{line}: {what} {value:g} is beyond {limit:g} file units")
        return value


def read_bvh(path: str | Path) -> BVHMotion:
    """Read a BVH file (any hierarchy).

    Raises
    ------
    FileNotFoundError
        No such file.
    ValueError
        A malformed hierarchy, a frame line whose number of values is not the number of
        channels of the hierarchy, a non-numeric, infinite or absurd value (module notes),
        or a frame count different from ``Frames:``; the message names the line.
    """
    path = Path(path)
    src = str(path)
    if not path.is_file():
        raise FileNotFoundError(f"BVH file not found: {src}")
    lines = path.read_bytes().decode("latin-1").splitlines()
    motion_at = next((i for i, l in enumerate(lines) if l.strip().upper() == "MOTION"), None)
    if motion_at is None:
        raise ValueError(f"{src}: no MOTION section (not a BVH file?)")
    toks = _Tokens([(t, n) for n, l in enumerate(lines[:motion_at], 1) for t in l.split()], src)
    toks.expect("HIERARCHY")
    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[tuple[str, ...]] = []
    end_site: list[bool] = []

    def joint(parent: int, is_end: bool, depth: int = 0) -> None:
        if depth > _MAX_DEPTH:
            raise ValueError(f"{src}:{toks.line()}: joints nested more than {_MAX_DEPTH} deep")
        if is_end:
            toks.expect("Site")
            name = f"{names[parent]}_end"
        else:
            name = toks.next("a joint name")
        j = len(names)
        names.append(name)
        parents.append(parent)
        end_site.append(is_end)
        channels.append(())
        toks.expect("{")
        toks.expect("OFFSET")
        offsets.append([toks.number("OFFSET", MAX_FILE_LENGTH) for _ in range(3)])
        while True:
            line = toks.line()
            tok = toks.next("'}'")
            up = tok.upper()
            if up == "CHANNELS" and not is_end:
                n = toks.number("the channel count")
                if not 0 <= n <= 6 or n != int(n):  # NaN and infinities fail the first test
                    raise ValueError(f"{src}:{line}: bad channel count {n:g} (0 to 6)")
                chans = tuple(toks.next("a channel name").lower() for _ in range(int(n)))
                bad = [c for c in chans if c not in _CHANNEL_AXES and c not in _POSITION_AXES]
                if bad:
                    raise ValueError(f"{src}:{line}: unknown channel {bad[0]!r}")
                channels[j] = chans
            elif up == "JOINT" and not is_end:
                joint(j, False, depth + 1)
            elif up == "END" and not is_end:
                joint(j, True, depth + 1)
            elif up == "}":
                break
            else:
                raise ValueError(f"{src}:{line}: unexpected {tok!r} in joint {name!r}")

    toks.expect("ROOT")
    joint(-1, False)
    if toks.i != len(toks.items):
        raise ValueError(f"{src}:{toks.line()}: unexpected {toks.items[toks.i][0]!r} after the "
                         "root joint (one ROOT per file is supported)")
    n_channels = sum(len(c) for c in channels)

    # MOTION header
    i = motion_at + 1
    header: dict[str, tuple[str, int]] = {}
    while i < len(lines) and len(header) < 2:
        s = lines[i].strip()
        i += 1
        if not s:
            continue
        key, sep, val = s.partition(":")
        key = key.strip().lower()
        if not sep or key not in ("frames", "frame time"):
            raise ValueError(f"{src}:{i}: expected 'Frames:' and 'Frame Time:', got {s[:40]!r}")
        header[key] = (val.strip(), i)
    if len(header) < 2:
        raise ValueError(f"{src}: the MOTION section lacks 'Frames:' or 'Frame Time:'")
    try:
        n_frames = int(header["frames"][0])
        frame_time = float(header["frame time"][0])
    except ValueError:
        raise ValueError(f"{src}:{header['frames'][1]}: bad 'Frames:' or 'Frame Time:' "
                         "value") from None
    if not _FRAME_TIME[0] <= frame_time <= _FRAME_TIME[1]:
        raise ValueError(f"{src}:{header['frame time'][1]}: Frame Time must be between "
                         f"{_FRAME_TIME[0]:g} and {_FRAME_TIME[1]:g} seconds, got {frame_time:g}")
    rows = [(n, l) for n, l in enumerate(lines[i:], i + 1) if l.strip()]
    flat = " ".join(l for _, l in rows).split()
    if len(flat) != len(rows) * n_channels:
        for n, l in rows:
            k = len(l.split())
            if k != n_channels:
                raise ValueError(f"{src}:{n}: {k} values on a frame line, the hierarchy has "
                                 f"{n_channels} channels")
    try:
        values = np.array(flat, dtype=float).reshape(len(rows), n_channels)
    except ValueError:
        for n, l in rows:
            for t in l.split():
                try:
                    float(t)
                except ValueError:
                    raise ValueError(f"{src}:{n}: non-numeric value {t!r}") from None
        raise
    if len(rows) != n_frames:
        raise ValueError(f"{src}:{header['frames'][1]}: 'Frames: {n_frames}' but the file has "
                         f"{len(rows)} frame lines")
    bad = ~np.isfinite(values).all(axis=1)
    if bad.any():
        raise ValueError(f"{src}:{rows[int(np.flatnonzero(bad)[0])][0]}: NaN or infinite value")
    kinds = [c in _POSITION_AXES for chans in channels for c in chans]
    limits = np.where(kinds, MAX_FILE_LENGTH, MAX_ANGLE_DEG)
    far = np.abs(values) > limits
    if far.any():
        r, c = (int(i[0]) for i in np.nonzero(far))
        unit = "file units" if kinds[c] else "degrees"
        raise ValueError(f"{src}:{rows[r][0]}: value {values[r, c]:g} (channel {c + 1}) is beyond "
                         f"{limits[c]:g} {unit}")
    return BVHMotion(src, tuple(names), np.asarray(parents), np.asarray(offsets, float),
                     tuple(channels), np.asarray(end_site), frame_time, values)


def _strip(name: str) -> str:
    return name.rsplit(":", 1)[-1].lower()


def _map_joints(motion: BVHMotion) -> dict[str, int]:
    """Body joint -> row of :attr:`BVHMotion.names`; raise naming the missing ones."""
    lookup: dict[str, int] = {}
    for j, n in enumerate(motion.names):
        if not motion.end_site[j]:
            lookup.setdefault(_strip(n), j)
    found, missing = {}, []
    for joint, aliases in JOINT_ALIASES.items():
        j = next((lookup[a.lower()] for a in aliases if a.lower() in lookup), None)
        if j is None:
            missing.append(joint)
        else:
            found[joint] = j
    if missing:
        raise ValueError(f"{motion.source}: no BVH joint for {', '.join(missing)} (known names: "
                         f"tracker.data.io.bvh.JOINT_ALIASES); read_bvh(...).positions() gives all "
                         "joints of the file")
    return found


def _writer_file(motion: BVHMotion) -> bool:
    return set(motion.names) == set(_writer_names())


def _guess_scale(motion: BVHMotion, rows: dict[str, int]) -> float:
    rest = motion.rest_positions()
    leg = np.mean([
        np.linalg.norm(rest[rows[k]] - rest[rows[h]]) + np.linalg.norm(rest[rows[a]] - rest[rows[k]])
        for h, k, a in (("lhip", "lknee", "lankle"), ("rhip", "rknee", "rankle"))
    ])
    fits = [s for s in UNIT_SCALES.values() if 0.6 <= leg * s <= 1.2]
    if len(fits) != 1:
        raise ValueError(f"{motion.source}: cannot tell the length unit (rest leg length "
                         f"{leg:.4g} file units); pass scale= (metres per unit)")
    return fits[0]


def load_bvh(path: str | Path, fps: float | None = None, *, scale: float | None = None,
             subject: str | None = None, action: str = "") -> Sequence:
    """Read a BVH file into a :class:`Sequence` of the 15 body joints.

    Parameters
    ----------
    path : str or Path
    fps : float, optional
        Overrides the file's ``Frame Time``.
    scale : float, optional
        Metres per file unit; default as described in the module notes.
    subject, action : str, optional
        Metadata; default the folder name and "".
    """
    motion = read_bvh(path)
    rows = _map_joints(motion)
    if scale is None:
        scale = _WRITER_UNITS if _writer_file(motion) else _guess_scale(motion, rows)
    full = motion.positions(scale)
    pos = np.empty((motion.n_frames, body.N_JOINTS, 3))
    for joint, j in rows.items():
        pos[:, body.JOINT_INDEX[joint]] = full[:, j]
    path = Path(path)
    return Sequence(body.recentre_pelvis(pos), motion.fps if fps is None else fps,
                    subject=path.parent.name if subject is None else subject, action=action,
                    name=path.stem, source=str(path), meta={"scale": float(scale)})


# --------------------------------------------------------------------------- writer

# (joint, parent joint, bone it carries or None): parents precede children.
_WRITER_TREE: tuple[tuple[str, str | None, str | None], ...] = (
    ("pelvis", None, "spine"),
    ("hips", "pelvis", "lhip"),     # carries both hip bones (rhip is the antipode of lhip)
    ("lhip", "hips", "lthigh"),
    ("lknee", "lhip", "lshin"),
    ("lankle", "lknee", None),
    ("rhip", "hips", "rthigh"),
    ("rknee", "rhip", "rshin"),
    ("rankle", "rknee", None),
    ("neck", "pelvis", "head"),
    ("head", "neck", None),
    ("lcollar", "neck", "lclavicle"),
    ("lshoulder", "lcollar", "lupperarm"),
    ("lelbow", "lshoulder", "lforearm"),
    ("lwrist", "lelbow", None),
    ("rcollar", "neck", "rclavicle"),
    ("rshoulder", "rcollar", "rupperarm"),
    ("relbow", "rshoulder", "rforearm"),
    ("rwrist", "relbow", None),
)
# offset of each joint: the bone joining its parent to it (None: a zero-offset helper)
_OFFSET_BONE = {"hips": None, "lcollar": None, "rcollar": None, "pelvis": None,
                **{body.JOINTS[c]: body.BONES[c - 1] for c in range(1, body.N_JOINTS)}}


def _writer_names() -> list[str]:
    names = [j for j, _, _ in _WRITER_TREE]
    return names + [f"{j}_end" for j, _, b in _WRITER_TREE if b is None]


def write_bvh(seq: Sequence, path: str | Path, *, lengths: np.ndarray | None = None) -> float:
    """Write a sequence as BVH (centimetres, degrees).

    Parameters
    ----------
    seq : Sequence
    path : str or Path
    lengths : ndarray, shape (14,), optional
        Bone lengths in metres for the ``OFFSET`` s; default the sequence's
        :func:`tracker.body.subject_lengths`.

    Returns
    -------
    float
        The largest distance in metres between a joint of ``seq`` and the same joint of
        the written file (zero up to rounding when the bone lengths are constant).
    """
    R, t, dirs, per_frame = body.decompose(seq.positions, seq.source or seq.name)
    L = body.subject_lengths(per_frame) if lengths is None else np.asarray(lengths, float)
    if L.shape != (body.N_BONES,) or not np.all(np.isfinite(L)) or np.any(L <= 0):
        raise ValueError(f"lengths must be {body.N_BONES} positive numbers, got {L!r}")
    rest = body.REST_DIRECTIONS
    bi = body.BONE_INDEX
    T = seq.n_frames
    world = np.einsum("tij,tbj->tbi", R, dirs)            # bone directions, world frame
    glob: dict[str, np.ndarray] = {}
    local: dict[str, np.ndarray] = {}
    for joint, parent, bone in _WRITER_TREE:
        g_par = np.broadcast_to(np.eye(3), (T, 3, 3)) if parent is None else glob[parent]
        if parent is None:
            m = R.copy()  # the spine is the body frame's second axis: exact with A = R
        elif bone is None:
            m = np.broadcast_to(np.eye(3), (T, 3, 3)).copy()
        else:
            target = np.einsum("tji,tj->ti", g_par, world[:, bi[bone]])
            m = minimal_rotation(np.broadcast_to(rest[bi[bone]], target.shape), target)
        local[joint] = m
        glob[joint] = m if parent is None else np.einsum("tij,tjk->tik", g_par, m)

    def offset(joint: str) -> np.ndarray:
        b = _OFFSET_BONE[joint]
        return np.zeros(3) if b is None else rest[bi[b]] * L[bi[b]]

    children: dict[str, list[str]] = {}
    for joint, parent, _ in _WRITER_TREE:
        if parent is not None:
            children.setdefault(parent, []).append(joint)
    out: list[str] = ["HIERARCHY"]
    chan = "Yrotation Xrotation Zrotation"

    def emit(joint: str, depth: int) -> None:
        ind = "  " * depth
        head = "ROOT" if depth == 0 else "JOINT"
        out.append(f"{ind}{head} {joint}")
        out.append(f"{ind}{{")
        o = offset(joint) / _WRITER_UNITS
        out.append(f"{ind}  OFFSET {o[0]:.8f} {o[1]:.8f} {o[2]:.8f}")
        if depth == 0:
            out.append(f"{ind}  CHANNELS 6 Xposition Yposition Zposition {chan}")
        else:
            out.append(f"{ind}  CHANNELS 3 {chan}")
        kids = children.get(joint, [])
        for k in kids:
            emit(k, depth + 1)
        if not kids:
            # an end site a tenth of the last bone further on, for viewers
            b = _OFFSET_BONE[joint]
            e = rest[bi[b]] * L[bi[b]] * 0.1 / _WRITER_UNITS
            out.append(f"{ind}  End Site")
            out.append(f"{ind}  {{")
            out.append(f"{ind}    OFFSET {e[0]:.8f} {e[1]:.8f} {e[2]:.8f}")
            out.append(f"{ind}  }}")
        out.append(f"{ind}}}")

    emit("pelvis", 0)
    order = _emit_order(children)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*[Gg]imbal lock.*")
        eul = {j: np.rad2deg(Rotation.from_matrix(local[j]).as_euler(_ROT_ORDER.upper()))
               for j in order}
    cols = [t / _WRITER_UNITS] + [eul[j] for j in order]
    table = np.concatenate(cols, axis=1)
    out.append("MOTION")
    out.append(f"Frames: {T}")
    out.append(f"Frame Time: {1.0 / seq.fps:.12g}")
    path = Path(path)
    with open(path, "w", encoding="ascii", newline="\n") as f:
        f.write("\n".join(out) + "\n")
        np.savetxt(f, table, fmt="%.8f")
    written = body.compose(R, t, dirs, L)
    return float(np.max(np.linalg.norm(written - seq.positions, axis=-1)))


def _emit_order(children: dict[str, list[str]]) -> list[str]:
    order: list[str] = []

    def visit(j: str) -> None:
        order.append(j)
        for k in children.get(j, []):
            visit(k)

    visit("pelvis")
    return order
