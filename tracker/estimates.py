"""The per-frame output of a track, and its files: ``.npz``, ``.csv``, BVH and OpenSim TRC.

:class:`TrackEstimates` holds what a run of the tracker says about every frame: the
estimated joints (the weighted mean of the particle cloud), how spread the cloud is about
each joint, the root pose and bone directions of the estimate, the effective sample size,
and flags for degenerate and re-seeded frames; plus the frame rate, the bone lengths the
tracker used and JSON-ready metadata (settings, source files).

Files (every writer is atomic, :mod:`observations.atomic`: an existing file is replaced
whole or not at all):

* ``.npz`` (:meth:`TrackEstimates.save` / :meth:`TrackEstimates.load`): every array, the
  frame rate and a JSON ``metadata`` string; read with ``allow_pickle=False``; the round
  trip is exact.
* ``.csv`` (:meth:`TrackEstimates.save`): one row per frame for spreadsheets and pandas:
  ``frame`` (from 0), ``time_s``, ``ess``, ``degenerate``, ``reseeded`` (0/1), then for
  each of the 15 joints ``<joint>_x``, ``<joint>_y``, ``<joint>_z`` (metres) and
  ``<joint>_spread`` (metres).  Numbers are written with the shortest representation that
  reads back to the same float.
* BVH (:meth:`TrackEstimates.write_bvh`): through :func:`tracker.data.io.bvh.write_bvh` with
  the track's bone lengths, for Blender and other animation tools.
* OpenSim TRC (:meth:`TrackEstimates.write_trc`, :func:`read_trc`): the 15 joints as
  markers, in millimetres or metres.

Coordinates are written as they are held, in the world (rig) frame; OpenSim and BVH
viewers expect Y up.
"""
from __future__ import annotations

import io
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tracker import body
from tracker.data.io import bvh as _bvh
from observations.atomic import atomic_path, atomic_save_npz, atomic_write_text
from tracker.data.io.sequence import Sequence

__all__ = ["TrackEstimates", "read_trc", "cloud_spread", "FORMAT", "VERSION", "TRC_UNITS"]

FORMAT = "kinetrack.track"
VERSION = 1

#: Units :meth:`TrackEstimates.write_trc` writes (file units per metre).
TRC_UNITS: dict[str, float] = {"mm": 1000.0, "m": 1.0}
# units read_trc understands (metres per file unit)
_TRC_READ_UNITS = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}
_TRC_KEYS = ("DataRate", "CameraRate", "NumFrames", "NumMarkers", "Units", "OrigDataRate",
             "OrigDataStartFrame", "OrigNumFrames")

_ARRAYS = ("joints", "spread", "root_rotation", "root_translation", "directions", "ess",
           "degenerate", "reseeded", "lengths")
_ORTHO_TOL = 1e-6  # rotations orthonormal, directions unit, to this


def cloud_spread(particles: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Per-joint spread of a weighted particle cloud: sqrt of the trace of its covariance.

    Parameters
    ----------
    particles : ndarray, shape (..., N, J, 3)
        Joint positions of ``N`` particles, metres.
    weights : ndarray, shape (..., N)
        Non-negative weights (normalised here).

    Returns
    -------
    ndarray, shape (..., J)
        ``sqrt(sum_n w_n |x_n - mean|^2)`` per joint, metres: the root-mean-square distance
        of the particles from their weighted mean.
    """
    x = np.asarray(particles, dtype=float)
    w = np.asarray(weights, dtype=float)
    if x.ndim < 3 or x.shape[-1] != 3 or w.shape != x.shape[:-2]:
        raise ValueError(f"particles (..., N, J, 3) and weights (..., N) do not match: "
                         f"{x.shape} and {w.shape}")
    total = w.sum(axis=-1, keepdims=True)
    if np.any(w < 0) or np.any(total <= 0):
        raise ValueError("weights must be non-negative with a positive sum")
    w = w / total
    mean = np.einsum("...n,...njd->...jd", w, x)
    sq = np.sum((x - mean[..., None, :, :]) ** 2, axis=-1)            # (..., N, J)
    return np.sqrt(np.maximum(np.einsum("...n,...nj->...j", w, sq), 0.0))


def _first_bad(bad: np.ndarray) -> int:
    """First frame (leading axis) where ``bad`` holds anywhere."""
    return int(np.flatnonzero(bad.reshape(bad.shape[0], -1).any(axis=1))[0])


def _array(name: str, value: Any, shape: tuple[int, ...], dims: str) -> np.ndarray:
    """``value`` as a finite float array of ``shape``; errors name the field and frame."""
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a numeric array of shape {dims}, got "
                         f"{type(value).__name__}") from None
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {dims} = {shape}, got {a.shape}")
    bad = ~np.isfinite(a)
    if bad.any():
        if a.ndim and len(shape) and dims.startswith("(T"):
            raise ValueError(f"{name}: frame {_first_bad(bad)} has NaN or infinite values "
                             f"({int(bad.reshape(a.shape[0], -1).any(axis=1).sum())} bad "
                             "frames in all)")
        raise ValueError(f"{name} has NaN or infinite values")
    return a


def _flags(name: str, value: Any, T: int) -> np.ndarray:
    a = np.asarray(value)
    if a.shape != (T,):
        raise ValueError(f"{name} must have shape (T,) = ({T},), got {a.shape}")
    if a.dtype != bool:
        if a.dtype.kind not in "biuf" or not np.all((a == 0) | (a == 1)):
            raise ValueError(f"{name} must be booleans (or 0/1), got dtype {a.dtype}")
    return a.astype(bool)


@dataclass(eq=False)
class TrackEstimates:
    """Per-frame estimates of one track.

    Parameters
    ----------
    joints : ndarray, shape (T, 15, 3)
        Estimated joint positions (weighted mean of the particles), metres, world (rig)
        frame, joint order :data:`tracker.body.JOINTS`.
    spread : ndarray, shape (T, 15)
        Per-joint spread of the particle cloud, metres: the square root of the trace of
        the weighted covariance (:func:`cloud_spread`).
    root_rotation : ndarray, shape (T, 3, 3)
        Body frame -> world (the body axes as columns), see :mod:`tracker.body`.
    root_translation : ndarray, shape (T, 3)
        Hip centre, metres.
    directions : ndarray, shape (T, 14, 3)
        Unit bone directions in the body frame.
    ess : ndarray, shape (T,)
        Effective sample size per frame, >= 0.
    degenerate : ndarray of bool, shape (T,)
        Frames whose weights were unusable.
    reseeded : ndarray of bool, shape (T,)
        Frames where part of the cloud was re-seeded from the detections.
    fps : float
        Frames per second, > 0.
    lengths : ndarray, shape (14,)
        Bone lengths the tracker used, metres, > 0 (a causal track measures them as the
        frames come, :mod:`tracker.causal_skeleton`: those of its last frame).
    meta : dict
        JSON-ready metadata: settings, source files.

    Raises
    ------
    ValueError
        On construction: a wrong shape (every per-frame array must have the frames of
        ``joints``), NaN or infinite values (naming the first bad frame), a rotation that
        is not a rotation or a direction that is not a unit vector (naming the frame),
        a negative spread or ESS, flags that are not booleans, ``fps`` not a positive
        finite number, a non-positive bone length, or ``meta`` that is not a
        JSON-serialisable dict.  Every message starts with the name of the field.
    """

    joints: np.ndarray
    spread: np.ndarray
    root_rotation: np.ndarray
    root_translation: np.ndarray
    directions: np.ndarray
    ess: np.ndarray
    degenerate: np.ndarray
    reseeded: np.ndarray
    fps: float
    lengths: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        J, B = body.N_JOINTS, body.N_BONES
        try:
            joints = np.array(self.joints, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"joints must be a numeric array of shape (T, {J}, 3)") from None
        self.joints = body.check_positions(joints, "joints")
        T = self.joints.shape[0]
        self.spread = _array("spread", self.spread, (T, J), f"(T, {J})")
        if np.any(self.spread < 0):
            raise ValueError(f"spread: frame {_first_bad(self.spread < 0)} has a negative spread")
        R = _array("root_rotation", self.root_rotation, (T, 3, 3), "(T, 3, 3)")
        err = np.abs(np.einsum("tji,tjk->tik", R, R) - np.eye(3)).max(axis=(1, 2))
        bad = (err > _ORTHO_TOL) | (np.linalg.det(R) < 0)
        if bad.any():
            raise ValueError(f"root_rotation: frame {_first_bad(bad)} is not a rotation matrix "
                             f"(orthonormality error {err[_first_bad(bad)]:.3g}, "
                             f"det {np.linalg.det(R[_first_bad(bad)]):.3g})")
        self.root_rotation = R
        self.root_translation = _array("root_translation", self.root_translation, (T, 3),
                                       "(T, 3)")
        d = _array("directions", self.directions, (T, B, 3), f"(T, {B}, 3)")
        norm_err = np.abs(np.linalg.norm(d, axis=-1) - 1.0)
        if np.any(norm_err > _ORTHO_TOL):
            f, b = (int(i[0]) for i in np.nonzero(norm_err > _ORTHO_TOL))
            raise ValueError(f"directions: frame {f}: bone '{body.BONES[b]}' is not a unit "
                             f"vector (norm {np.linalg.norm(d[f, b]):.6g})")
        self.directions = d
        self.ess = _array("ess", self.ess, (T,), "(T,)")
        if np.any(self.ess < 0):
            raise ValueError(f"ess: frame {_first_bad(self.ess < 0)} is negative")
        self.degenerate = _flags("degenerate", self.degenerate, T)
        self.reseeded = _flags("reseeded", self.reseeded, T)
        try:
            fps = float(self.fps)
        except (TypeError, ValueError):
            raise ValueError(f"fps must be a number, got {self.fps!r}") from None
        if not np.isfinite(fps) or fps <= 0:
            raise ValueError(f"fps must be positive and finite, got {self.fps!r}")
        self.fps = fps
        L = _array("lengths", self.lengths, (B,), f"({B},)")
        if np.any(L <= 0):
            b = int(np.flatnonzero(L <= 0)[0])
            raise ValueError(f"lengths: bone '{body.BONES[b]}' has length {L[b]!r} (must be > 0)")
        self.lengths = L
        if not isinstance(self.meta, dict):
            raise ValueError(f"meta must be a dict, got {type(self.meta).__name__}")
        try:
            json.dumps(self.meta)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"meta must be JSON-serialisable ({exc})") from None

    # ------------------------------------------------------------------ basics

    @property
    def n_frames(self) -> int:
        """Number of frames ``T``."""
        return int(self.joints.shape[0])

    @property
    def times(self) -> np.ndarray:
        """Frame times in seconds, ``(T,)``, from 0."""
        return np.arange(self.n_frames) / self.fps

    def __repr__(self) -> str:
        return (f"TrackEstimates(frames={self.n_frames}, fps={self.fps:g}, "
                f"degenerate={int(self.degenerate.sum())}, reseeded={int(self.reseeded.sum())})")

    def to_sequence(self, name: str = "track") -> Sequence:
        """The joints as a :class:`tracker.data.io.Sequence` (pelvis set to the hip centre).

        ``subject`` and ``action`` come from ``meta`` when it has string entries of those
        names; the sequence's ``meta`` is a copy of this one.
        """
        sub, act = self.meta.get("subject", ""), self.meta.get("action", "")
        return Sequence(self.joints.copy(), self.fps,
                        subject=sub if isinstance(sub, str) else "",
                        action=act if isinstance(act, str) else "",
                        name=name, meta=json.loads(json.dumps(self.meta)))

    def rigid_joints(self) -> np.ndarray:
        """The joints with the track's bone lengths: what :meth:`write_bvh` stores.

        Each frame's root pose and bone directions are those of :attr:`joints`
        (:func:`tracker.body.decompose`, after :func:`tracker.body.recentre_pelvis`); the
        bones get :attr:`lengths`.  Equal to :attr:`joints` (up to rounding) when their
        bone lengths are the track's.

        Returns
        -------
        ndarray, shape (T, 15, 3)
        """
        R, t, d, _ = body.decompose(body.recentre_pelvis(self.joints), "joints")
        return body.compose(R, t, d, self.lengths)

    # ------------------------------------------------------------------ npz / csv

    def save(self, path: str | Path) -> Path:
        """Write the estimates to ``path``, by suffix, atomically; return the path.

        ``.npz``: every array, ``fps`` and a JSON ``metadata`` string (format, version,
        joints, bones, meta), compressed; :meth:`load` reads it back exactly.  ``.csv``:
        one row per frame, columns as described in the module notes.

        Raises
        ------
        ValueError
            Another suffix (BVH and TRC have :meth:`write_bvh` and :meth:`write_trc`).
        OSError
            Naming ``path`` (no space, no such folder, ...); an old file stays as it was.
        """
        path = Path(path)
        suffix = path.suffix.lower()
        if suffix == ".npz":
            meta = {"format": FORMAT, "version": VERSION, "joints": list(body.JOINTS),
                    "bones": list(body.BONES), "meta": self.meta}
            return atomic_save_npz(path, **{k: getattr(self, k) for k in _ARRAYS},
                                   fps=np.float64(self.fps), metadata=np.array(json.dumps(meta)))
        if suffix == ".csv":
            return atomic_write_text(path, self._csv_text())
        raise ValueError(f"{path}: unknown suffix {path.suffix!r}: save writes .npz or .csv "
                         "(write_bvh and write_trc write .bvh and .trc)")

    def csv_header(self) -> list[str]:
        """Column names of the ``.csv`` file."""
        cols = ["frame", "time_s", "ess", "degenerate", "reseeded"]
        for j in body.JOINTS:
            cols += [f"{j}_x", f"{j}_y", f"{j}_z", f"{j}_spread"]
        return cols

    def _csv_text(self) -> str:
        T = self.n_frames
        per_joint = np.concatenate([self.joints, self.spread[..., None]], axis=-1).reshape(T, -1)
        lines = [",".join(self.csv_header())]
        times, ess = self.times.tolist(), self.ess.tolist()
        deg, res = self.degenerate.astype(int).tolist(), self.reseeded.astype(int).tolist()
        for k, row in enumerate(per_joint.tolist()):
            lines.append(f"{k},{times[k]!r},{ess[k]!r},{deg[k]},{res[k]},"
                         + ",".join(map(repr, row)))
        return "\n".join(lines) + "\n"

    @classmethod
    def from_result(cls, result, fps: float, meta: dict | None = None, smoothed: bool = False) -> "TrackEstimates":
        """The estimates of a filter run (:class:`tracker.filter.particle.TrackResult`), its
        ``smoothed`` track in place of the causal one when asked; the root and bone
        directions are the body-frame decomposition of the joints.  A partitioned
        filter's joints are means under their stages' weights, so the pelvis sits off the
        mean hips by rounding-sized amounts: it is put back on them first."""
        joints, spread = ((result.smoothed, result.smoothed_spread) if smoothed
                          else (result.estimates, result.spread))
        rot, trans, dirs, _ = body.decompose(body.recentre_pelvis(joints), "the estimated joints")
        return cls(joints=joints, spread=spread, root_rotation=rot, root_translation=trans, directions=dirs,
                   ess=result.ess, degenerate=result.degenerate, reseeded=result.reseeded, fps=fps,
                   lengths=result.lengths, meta=dict(meta or {}))

    @classmethod
    def load(cls, path: str | Path) -> "TrackEstimates":
        """Read estimates written by :meth:`save` to a ``.npz`` file.

        Raises
        ------
        FileNotFoundError
            No such file.
        ValueError
            Not a ``.npz`` name, not a readable ``.npz`` file, a missing or unreadable
            array (e.g. one that would need pickling), metadata that is not this format
            or is for another joint set, or invalid contents; messages name the file and
            the array.
        """
        path = Path(path)
        src = str(path)
        if path.suffix.lower() != ".npz":
            raise ValueError(f"{src}: TrackEstimates.load reads .npz files (the .csv, .bvh and "
                             ".trc outputs do not hold every array)")
        if not path.is_file():
            raise FileNotFoundError(f"track file not found: {src}")
        arrays: dict[str, np.ndarray] = {}
        try:
            z = np.load(path, allow_pickle=False)
        except Exception as exc:
            raise ValueError(f"{src}: not a readable .npz file ({exc})") from None
        with z:
            missing = [k for k in (*_ARRAYS, "fps", "metadata") if k not in z.files]
            if missing:
                raise ValueError(f"{src}: not a kinetrack track file (missing array"
                                 f"{'s' if len(missing) > 1 else ''} "
                                 f"{', '.join(repr(m) for m in missing)})")
            for k in (*_ARRAYS, "fps", "metadata"):
                try:
                    arrays[k] = z[k]
                except Exception as exc:
                    raise ValueError(f"{src}: array {k!r} cannot be read ({exc})") from None
        try:
            meta = json.loads(str(arrays["metadata"][()]))
        except (json.JSONDecodeError, TypeError, ValueError, IndexError) as exc:
            raise ValueError(f"{src}: array 'metadata' is not a JSON string ({exc})") from None
        if not isinstance(meta, dict) or meta.get("format") != FORMAT:
            got = meta.get("format") if isinstance(meta, dict) else type(meta).__name__
            raise ValueError(f"{src}: not a kinetrack track file (metadata format {got!r})")
        version = meta.get("version", VERSION)
        if not isinstance(version, int) or version > VERSION:
            raise ValueError(f"{src}: written by a newer kinetrack (track format version "
                             f"{meta.get('version')}, this one reads {VERSION})")
        if tuple(meta.get("joints", ())) != body.JOINTS or tuple(meta.get("bones", ())) != body.BONES:
            raise ValueError(f"{src}: stored for joints {meta.get('joints')} and bones "
                             f"{meta.get('bones')}, expected {body.JOINTS} and {body.BONES}")
        if arrays["fps"].shape != ():
            raise ValueError(f"{src}: array 'fps' must be a scalar, got shape {arrays['fps'].shape}")
        user_meta = meta.get("meta", {})
        try:
            return cls(**{k: arrays[k] for k in _ARRAYS}, fps=arrays["fps"][()],
                       meta=user_meta if isinstance(user_meta, dict) else {"meta": user_meta})
        except ValueError as exc:
            raise ValueError(f"{src}: {exc}") from None

    # ------------------------------------------------------------------ BVH / TRC

    def write_bvh(self, path: str | Path) -> Path:
        """Write the joints as BVH (centimetres, degrees) for Blender; atomic.

        Goes through :func:`tracker.data.io.bvh.write_bvh` with the track's :attr:`lengths`:
        the file's skeleton is rigid, its bones point along the bone directions of
        :attr:`joints` frame by frame, and :func:`tracker.data.io.bvh.load_bvh` reads back
        :meth:`rigid_joints` to about 1e-8 m, which are :attr:`joints` themselves when
        their bone lengths are the track's.

        Raises
        ------
        ValueError
            A frame without a body frame (hips coincide, ...), naming ``path`` and it.
        OSError
            Naming ``path``; an old file stays as it was.
        """
        path = Path(path)
        try:
            seq = self.to_sequence(name=path.stem)
            with atomic_path(path) as tmp:
                _bvh.write_bvh(seq, tmp, lengths=self.lengths)
        except ValueError as exc:
            raise ValueError(f"{path}: cannot write BVH: {exc}") from None
        return path

    def write_trc(self, path: str | Path, units: str = "mm") -> Path:
        """Write the joints as an OpenSim TRC marker file (tab separated); atomic.

        Layout (``PathFileType 4``)::

            PathFileType  4  (X/Y/Z)  <file name>
            DataRate  CameraRate  NumFrames  NumMarkers  Units  OrigDataRate  OrigDataStartFrame  OrigNumFrames
            <fps>     <fps>       <T>        15          mm     <fps>         1                   <T>
            Frame#  Time  pelvis  .  .  lhip  .  .  ...
                          X1      Y1 Z1 X2    Y2 Z2 ...
            <blank line>
            1       0.000000  x  y  z ...

        Markers are the 15 joints (:data:`tracker.body.JOINTS`); frame numbers start at
        1 and ``Time`` at 0.

        Parameters
        ----------
        path : str or Path
        units : {"mm", "m"}
            Coordinates are written with 6 decimals in mm, 9 in m (1e-9 m either way).

        Raises
        ------
        ValueError
            Other units.
        OSError
            Naming ``path``; an old file stays as it was.
        """
        if units not in TRC_UNITS:
            raise ValueError(f"units must be one of {', '.join(TRC_UNITS)}, got {units!r}")
        path = Path(path)
        T, M = self.n_frames, body.N_JOINTS
        rate = np.format_float_positional(self.fps, trim="-")
        values = [rate, rate, str(T), str(M), units, rate, "1", str(T)]
        head = [
            f"PathFileType\t4\t(X/Y/Z)\t{path.name}",
            "\t".join(_TRC_KEYS),
            "\t".join(values),
            "Frame#\tTime\t" + "\t".join(f"{j}\t\t" for j in body.JOINTS).rstrip("\t") + "\t\t",
            "\t\t" + "\t".join(f"X{i}\tY{i}\tZ{i}" for i in range(1, M + 1)),
            "",
        ]
        table = np.column_stack([np.arange(1, T + 1), self.times,
                                 self.joints.reshape(T, 3 * M) * TRC_UNITS[units]])
        buf = io.StringIO()
        coord = "%.6f" if units == "mm" else "%.9f"
        np.savetxt(buf, table, fmt=["%d", "%.6f"] + [coord] * (3 * M), delimiter="\t",
                   newline="\n")
        return atomic_write_text(path, "\n".join(head) + "\n" + buf.getvalue())


def read_trc(path: str | Path) -> tuple[np.ndarray, float, list[str]]:
    """Read an OpenSim TRC marker file (``PathFileType 4``, tab separated).

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    positions : ndarray, shape (T, M, 3)
        Metres (``Units`` mm, cm or m are converted); a missing (empty) value is NaN.
    fps : float
        ``DataRate``.
    names : list of str
        The marker names, in column order.

    Raises
    ------
    FileNotFoundError
        No such file.
    ValueError
        A malformed header, unknown units, a marker count different from ``NumMarkers``,
        a data row with too few or non-numeric values, or a row count different from
        ``NumFrames``; the message names the file (and line).
    """
    path = Path(path)
    src = str(path)
    if not path.is_file():
        raise FileNotFoundError(f"TRC file not found: {src}")
    lines = path.read_bytes().decode("utf-8", errors="replace").splitlines()
    if len(lines) < 5 or not lines[0].startswith("PathFileType"):
        raise ValueError(f"{src}: not a TRC file (no 'PathFileType' header)")
    keys = [k.strip() for k in lines[1].split("\t")]
    vals = [v.strip() for v in lines[2].split("\t")]
    header = dict(zip(keys, vals))
    for k in ("DataRate", "NumMarkers", "Units"):
        if k not in header or not header[k]:
            raise ValueError(f"{src}:2: the header lacks {k}")
    try:
        fps = float(header["DataRate"])
        n_markers = int(header["NumMarkers"])
        n_frames = int(header["NumFrames"]) if header.get("NumFrames") else None
    except ValueError:
        raise ValueError(f"{src}:3: bad DataRate, NumMarkers or NumFrames value") from None
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"{src}:3: DataRate must be positive, got {header['DataRate']!r}")
    units = header["Units"].lower()
    if units not in _TRC_READ_UNITS:
        raise ValueError(f"{src}:3: unknown Units {header['Units']!r} (expected one of "
                         f"{', '.join(_TRC_READ_UNITS)})")
    names_row = lines[3].split("\t")
    if not names_row or names_row[0].strip() != "Frame#":
        raise ValueError(f"{src}:4: expected 'Frame#' and 'Time' then the marker names")
    names = [n.strip() for n in names_row[2:] if n.strip()]
    if len(names) != n_markers:
        raise ValueError(f"{src}:4: {len(names)} marker names, NumMarkers says {n_markers}")
    width = 2 + 3 * n_markers
    rows: list[list[float]] = []
    for n, line in enumerate(lines[5:], 6):
        if not line.strip():
            continue
        fields = line.split("\t")
        if len(fields) < width or any(f.strip() for f in fields[width:]):
            raise ValueError(f"{src}:{n}: {len([f for f in fields if f.strip()])} values on a "
                             f"data row, expected {width} (Frame#, Time, 3 per marker)")
        try:
            rows.append([float(f) if f.strip() else np.nan for f in fields[:width]])
        except ValueError:
            bad = next(f for f in fields[:width] if f.strip() and not _is_float(f))
            raise ValueError(f"{src}:{n}: non-numeric value {bad.strip()!r}") from None
    if n_frames is not None and len(rows) != n_frames:
        raise ValueError(f"{src}: NumFrames says {n_frames} but the file has {len(rows)} data rows")
    data = np.array(rows, dtype=float).reshape(len(rows), width)
    positions = data[:, 2:].reshape(len(rows), n_markers, 3) * _TRC_READ_UNITS[units]
    return positions, fps, names


def _is_float(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True
