"""Track a person from 2D detections: the Python API, offline and online.

    from tracker import Tracker
    from observations import CameraRig, Keypoints2D

    tracker = Tracker.from_preset("recommended", rig=CameraRig.load("rig.toml"))
    result = tracker.track(Keypoints2D.load("detections/"))        # a whole sequence
    result.save("track.npz"); print(result.summary())

    for frame in camera_stream:                                     # or frame by frame
        estimate = tracker.step(frame)      # None until the track has started

A :class:`Tracker` holds a rig, a motion prior, a root model and a preset
(:mod:`tracker.presets`); :meth:`Tracker.track` tracks a whole sequence,
:meth:`Tracker.step` one frame at a time (:meth:`Tracker.stream` over an iterable of
frames), and the two give the same estimates to the last digit: ``track`` is ``step``
over the sequence.

**The prior.**  A fitted prior, a model file ``.npz`` (``kinetrack fit``), or ``None``:
then the preset's prior, fitted by :meth:`Tracker.fit` on recordings
(:func:`tracker.presets.fit_prior`); when a track starts without a fit, the prior shipped
with kinetrack (:mod:`priors.pretrained`) if it is the preset's, else the preset's prior
fitted on the built-in procedural motions (:mod:`tracker.data.synthetic`, as ``kinetrack track
--prior NAME`` without ``--data``), kept in the cache of :mod:`tracker.data.io.cache`
(``$KINETRACK_CACHE``) under a key of everything the fit depends on, so that it is made
once.  A model file and the shipped prior get the preset's tail and inflation, as
``kinetrack track --prior MODEL.npz --tail W --inflation F``; a prior object is used as it
is.

**A causal start.**  The filter starts from the detections alone
(:mod:`tracker.filter.initialise`): the frames are buffered until :data:`START_FRAMES` of them
are in, their triangulations give the skeleton (each bone's median length over those
frames), the first pose and the root's first velocity; the filter then tracks the
buffered frames and every later one as it comes.  The first ``START_FRAMES - 1`` calls of
:meth:`Tracker.step` return ``None``; the next returns the estimate of its own frame,
the estimates of the frames before it are in :meth:`Tracker.result` (and
:meth:`Tracker.stream` yields them then, in order).  When a bone is not triangulated
in those frames the start waits for more, up to :data:`START_LIMIT` frames.  From then
on the skeleton is measured as frames come (:class:`tracker.causal_skeleton.CausalSkeleton`:
the triangulations' gated medians until 15 frames are tracked, then the skeleton fit over
the frames tracked so far, refitted whenever they double), and the filter's body model
takes it before each frame.  The causal path of the command line
(:func:`tracker.pipeline.track_detections` with no smoother or ``window``) does the same
over a whole take, so the two give the same track; an offline smoother there measures the
skeleton from every frame.

**Refined as it comes.**  With ``smooth="window"`` (``Tracker.from_preset(...,
smooth="window")``) each frame's estimate is refined as the frame comes by the causal
skeleton fit (:class:`tracker.window_fit.WindowFit`), its bones held at the lengths
measured so far, as the filter's: :meth:`Tracker.step` returns the refined joints, and
:meth:`Tracker.result` and :meth:`Tracker.track` give them as the track's ``joints``
(the filter's own in ``result.estimates``).  With ``smooth="window:L"`` each estimate waits for ``L`` more
frames: :meth:`Tracker.step` returns the estimate of the frame ``L`` before the one
given, and :meth:`Tracker.result` the last ``L`` frames' as the last window has them.

**Cameras.**  The detections' cameras are put in the rig's order by name (a folder read
without the rig's names comes in sorted order); detections with other cameras than the
rig's are refused, naming both.
"""
from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Iterator

import numpy as np

from tracker import presets as _presets
from tracker.filter.initialise import START_FRAMES, START_LIMIT

__all__ = ["Tracker", "Track", "FrameEstimate", "match_cameras", "shipped_prior", "builtin_prior", "START_FRAMES",
           "START_LIMIT"]


@dataclass(frozen=True)
class FrameEstimate:
    """One frame of a track.

    Attributes
    ----------
    frame : int
        The frame's index (from 0, the first frame given to the tracker).
    joints : ndarray, shape (15, 3)
        Estimated joints (the particle cloud's weighted mean; with ``smooth="window"`` that
        refined by the causal skeleton fit, :class:`tracker.window_fit.WindowFit`), metres,
        in the rig's frame, joint order :data:`tracker.body.JOINTS`.
    spread : ndarray, shape (15,)
        Each joint's spread in the cloud, metres.
    ess : float
        Effective sample size (partitioned: the mean over the groups of bones).
    log_evidence : float
        The frame's log-evidence increment.
    degenerate : bool
        No particle explained the frame's detections (the cloud was carried forward).
    reseeded : bool
        The track was lost and part of the cloud re-seeded from the frame's triangulation.
    reprojection_px : float
        Median reprojection error of the estimate, pixels.
    seconds : float
        Wall time the frame took in the filter.
    """

    frame: int
    joints: np.ndarray
    spread: np.ndarray
    ess: float
    log_evidence: float
    degenerate: bool
    reseeded: bool
    reprojection_px: float
    seconds: float

    @classmethod
    def from_record(cls, record, joints=None) -> "FrameEstimate":
        """From a :class:`tracker.filter.particle.FrameRecord` (``joints`` in place of its estimate)."""
        joints = record.estimate if joints is None else joints
        return cls(record.frame, np.array(joints), np.array(record.spread), float(record.ess),
                   float(record.log_evidence), bool(record.degenerate), bool(record.reseeded),
                   float(record.reprojection_px), float(record.seconds))


@dataclass(eq=False)
class Track:
    """A finished (or running) track: the filter's record and what it was made with.

    Attributes
    ----------
    result : TrackResult
        Every frame's estimate, spread, ESS, flags and the skeleton
        (:class:`tracker.filter.particle.TrackResult`); ``smoothed`` with a smoothing preset.
    init : InitialState
        Where the track started.
    preset : Preset
        The settings tracked with.
    fps : float
        Frames per second of the detections.
    truth : ndarray (T, 15, 3) or None
        The recording that scores it, when one was given.
    wall_seconds, cpu_seconds : float
        Time the frames took (wall and this process's CPU), the prior's fit excluded.
    meta : dict
        JSON-ready metadata written with the estimates (preset, prior, particles, seed,
        source).
    prior : str
        What the prior was: the preset's name for it, a model file, or a given prior's kind.
    """

    result: Any
    init: Any
    preset: _presets.Preset
    fps: float
    truth: np.ndarray | None = None
    wall_seconds: float = 0.0
    cpu_seconds: float = 0.0
    meta: dict = field(default_factory=dict)
    prior: str | None = None

    @property
    def n_frames(self) -> int:
        return int(len(self.result.estimates))

    @property
    def joints(self) -> np.ndarray:
        """``(T, 15, 3)`` metres: the smoothed track with a smoothing preset, else the causal one."""
        return self.result.estimates if self.result.smoothed is None else self.result.smoothed

    @property
    def estimates(self):
        """The per-frame output (:class:`tracker.estimates.TrackEstimates`), as
        ``kinetrack track --estimates`` writes it: the smoothed track in place of the
        causal one when there is one."""
        from tracker.estimates import TrackEstimates

        smoothed = self.result.smoothed is not None
        meta = dict(self.meta, smoothed=self.preset.smooth) if smoothed else dict(self.meta)
        return TrackEstimates.from_result(self.result, self.fps, meta, smoothed=smoothed)

    def save(self, path: str | Path) -> Path:
        """Write the estimates to ``path`` (``.npz`` or ``.csv``, atomically;
        :meth:`tracker.estimates.TrackEstimates.save`) and return it."""
        return self.estimates.save(path)

    def write_bvh(self, path: str | Path) -> Path:
        """The track as BVH (Blender), atomically."""
        return self.estimates.write_bvh(path)

    def write_trc(self, path: str | Path, units: str = "mm") -> Path:
        """The track as an OpenSim TRC marker file, atomically."""
        return self.estimates.write_trc(path, units)

    def metrics(self) -> dict:
        """The run's figures (:func:`tracker.pipeline.run_summary`): ``frames``, ``mpjpe_mm``
        and ``mpjpe_root_aligned_mm`` with a truth, ``ess_mean``, ``ess_min``,
        ``degenerate_frames``, ``n_resamples``, ``log_evidence``, ...; plus
        ``reseeded_frames``, ``frames_per_second`` and ``cpu_ms_per_frame``."""
        from tracker.pipeline import run_summary

        s = run_summary(self.result, self.truth, False, self.preset.moves)
        s["reseeded_frames"] = int(np.sum(self.result.reseeded))
        s["frames_per_second"] = self.n_frames / max(self.wall_seconds, 1e-12)
        s["cpu_ms_per_frame"] = 1e3 * self.cpu_seconds / max(self.n_frames, 1)
        return s

    def summary(self) -> str:
        """A few lines for a person: frames and settings, MPJPE (with a truth), ESS,
        degenerate and re-seeded frames, speed."""
        s = self.metrics()
        lines = [f"{s['frames']} frames, preset {self.preset.summary(self.prior)}"]
        if "mpjpe_mm" in s:
            lines.append(f"  MPJPE {s['mpjpe_mm']:.1f} mm (root-aligned {s['mpjpe_root_aligned_mm']:.1f} mm)")
        if "smoothed_mpjpe_mm" in s:
            word = _presets.smoothed_word(self.preset.smooth)
            lines.append(f"  {word} ({self.preset.smooth}): MPJPE {s['smoothed_mpjpe_mm']:.1f} mm")
        per = " per group of bones" if self.preset.proposal == "partitioned" else ""
        lines.append(f"  ESS{per} mean {s['ess_mean']:.1f} (min {s['ess_min']:.1f}), "
                     f"{s['degenerate_frames']} degenerate frames, {s['reseeded_frames']} re-seeded")
        lines.append(f"  speed {s['frames_per_second']:.1f} frames/s "
                     f"({1e3 / max(s['frames_per_second'], 1e-12):.0f} ms per frame, "
                     f"{s['cpu_ms_per_frame']:.0f} ms CPU)")
        return "\n".join(lines)

    def __repr__(self) -> str:
        return f"Track({self.n_frames} frames, preset {self.preset.name!r})"


class _Run:
    """One track in progress: the start buffer, then the filter and its state."""

    def __init__(self, tracker: "Tracker", n_frames: int | None = None, keep_history: bool = False,
                 seed: np.random.SeedSequence | None = None) -> None:
        self.tracker = tracker
        self.n_frames = n_frames
        self.keep_history = keep_history
        self.seed = np.random.SeedSequence(tracker.seed) if seed is None else seed
        self.buffer: list[tuple[np.ndarray, np.ndarray, np.ndarray | None]] = []
        self.records: list = []
        self.refined: dict[int, np.ndarray] = {}        # smooth="window": each frame's refined joints
        self.filter = self.state = self.init = self.window = self.skeleton = None
        self.wall = self.cpu = 0.0

    @property
    def started(self) -> bool:
        return self.filter is not None

    def advance(self, uv, visible, confidence) -> list:
        """Take one frame; return the frames it finished (none while the start waits,
        the buffered ones at the start, else this one)."""
        t0, c0 = time.perf_counter(), time.process_time()
        if not self.started:
            self.buffer.append((uv, visible, confidence))
            done = self._start() if len(self.buffer) >= START_FRAMES else []
        else:
            done = [r for r in [self._step(uv, visible, confidence)] if r is not None]
        self.wall += time.perf_counter() - t0
        self.cpu += time.process_time() - c0
        return done

    def _start(self) -> list:
        from tracker.body import BodyModel
        from tracker.filter.particle import ParticleFilter
        from tracker.filter.initialise import detection_threshold_px, initialise_multiview

        t = self.tracker
        window = _Window(self.buffer)
        try:
            start = initialise_multiview(window, t.rig, t._sigma_px)
        except ValueError as exc:
            if len(self.buffer) >= START_LIMIT:
                raise ValueError(f"no start in the first {START_LIMIT} frames: {exc}") from None
            return []
        prior, root_model = t._fitted()
        reseeder = None
        if t.recover:
            from tracker.filter.recovery import DetectionReseeder

            threshold = detection_threshold_px(np.broadcast_to(t._sigma_px, (15,)))
            lost_px = max(25.0, 5.0 * float(np.mean(t._sigma_px)))            # as track_detections
            reseeder = DetectionReseeder(t.rig, start.lengths, threshold_px=lost_px, inlier_px=threshold)
        p = t.preset
        self.filter = ParticleFilter(prior, t._likelihood, BodyModel(start.lengths), p.n_particles,
                                     anneal_layers=p.anneal, root_model=root_model, proposal=p.proposal,
                                     moves=p.moves, reseeder=reseeder)
        self.init = start.state
        from tracker.causal_skeleton import CausalSkeleton

        self.skeleton = CausalSkeleton(t._likelihood, t.fps, t._sigma_px, start.lengths)    # measured as frames come
        name, lag = _presets.smoother_lag(p.smooth)
        if name == "window":
            from tracker.window_fit import WindowFit

            self.window = WindowFit(t._likelihood, t.fps, start.lengths, lag=lag)
        rng = np.random.default_rng(self.seed)
        self.state = self.filter.start(start.state, rng, keep_history=self.keep_history, n_frames=self.n_frames)
        buffered, self.buffer = self.buffer, []
        return [r for r in (self._step(*frame) for frame in buffered) if r is not None]

    def _step(self, uv, visible, confidence):
        if self.n_frames is not None and self.state.frame >= self.n_frames:
            raise ValueError(f"the track was started for {self.n_frames} frames")
        r = self.filter.step(self.state, uv, visible, confidence, skeleton=self.skeleton)
        self.records.append(r)
        if self.window is None:
            return r
        self.window.lengths = r.lengths                 # the bones the frame was tracked with
        joints = self.window.update(r.estimate, uv, visible, confidence)
        if joints is None:                  # a lag: the first frames wait for the later ones
            return None
        done = self.records[r.frame - self.window.lag]
        self.refined[done.frame] = joints
        return done

    def finish(self, truth=None, source=None, backward=None, keypoints=None) -> Track:
        """The :class:`Track` of the frames so far, smoothed as the preset says (as
        :func:`tracker.pipeline.track_detections` smooths; ``"forward-backward"`` needs
        ``backward``, the :class:`TrackResult` of the same frames tracked in reverse, and
        ``"bundle"`` that and the ``keypoints`` tracked)."""
        if not self.started:
            raise ValueError(f"the track has not started: {len(self.buffer)} frame(s) buffered, a start needs "
                             f"{START_FRAMES} with every bone triangulated")
        t, p = self.tracker, self.tracker.preset
        for r in self.records:
            r.particles = r.weights = None
        res = self.filter.result(self.state, self.records)
        if p.smooth == "particles" and res.history is None:
            raise ValueError("smooth='particles' smooths the particles of every frame, which a stream does not "
                             "keep: track the whole sequence (Tracker.track), or smooth='rts'")
        if p.smooth in _presets.BACKWARD_SMOOTHERS and backward is None:
            raise ValueError(f"smooth={p.smooth!r} tracks the detections again in reverse time, which a "
                             "stream does not keep: track the whole sequence (Tracker.track), or smooth='rts'")
        if self.window is not None:                      # refined frame by frame as they came
            rest = self.window.pending()                 # with a lag, the last frames' so far
            refined = {**self.refined, **{len(self.records) - len(rest) + k: j for k, j in enumerate(rest)}}
            res.smoothed = np.stack([refined[r.frame] for r in self.records])
            res.smoothed_spread = res.spread
        else:
            from tracker.pipeline import smooth_track

            smooth_track(res, p.smooth, t.fps, self.filter.prior, self.filter.root_model, backward,
                         keypoints=keypoints, likelihood=self.filter.likelihood)
        label = t._prior_label()
        meta = {"preset": p.name, "prior": label or p.prior, "particles": p.n_particles, "seed": t.seed,
                "settings": p.settings()}
        if source is not None:
            meta["source"] = str(source)
        n = len(res.estimates)
        return Track(res, self.init, p, t.fps, None if truth is None else truth[:n], self.wall, self.cpu, meta,
                     label)


class _Window:
    """The buffered frames as the keypoints :func:`tracker.filter.initialise.initialise_multiview` reads."""

    def __init__(self, frames) -> None:
        self.uv = np.stack([f[0] for f in frames], axis=1)
        self.visible = np.stack([f[1] for f in frames], axis=1)
        conf = [f[2] for f in frames]
        self.confidence = (None if all(c is None for c in conf) else
                           np.stack([np.ones(f[1].shape) if c is None else c for f, c in zip(frames, conf)], axis=1))


class Tracker:
    """Tracks one person seen by a calibrated rig, from 2D detections (module docstring).

    Parameters
    ----------
    rig : CameraRig
        The calibrated cameras, two or more.
    prior : fitted prior, path of a model file, prior name, or None
        The motion prior (module docstring); ``None``: the preset's, fitted by :meth:`fit`,
        else the shipped prior or the preset's fitted on the built-in procedural motions
        (cached); a prior name (``"local"``, ``"gfmm"``, ...): the preset with that prior,
        as ``--prior NAME`` over a preset.
    preset : str or Preset
        The tracking settings (:data:`tracker.presets.PRESETS`).
    root_model : ConstantVelocityRoot, optional
        The root's motion model; default the one fitted by :meth:`fit`, else
        :func:`tracker.pipeline.default_root_model` (fitted on the shared corpus).
    noise_px : float
        The detector's mean noise in pixels (per joint shaped as COCO's sigmas), as
        ``kinetrack track --noise-px``.
    outlier_rate : float
        Share of wrong detections the likelihood expects (at least 0.01), as
        ``--outlier-rate``.
    fps : float
        Frame rate of the detections; the prior must be fitted at it.
    seed : int
        Fixes the filter's random stream.
    recover : bool
        Re-seed part of the cloud from the frame's triangulation when the track is lost
        (:mod:`tracker.filter.recovery`).
    log_particles : int
        Particles drawn per frame into a Rerun recording (``rrd``).
    floor : str, Floor or FloorModel, optional
        The floor of the rig's world frame (``"y=0"``, as ``kinetrack track --floor``):
        the likelihood is multiplied by the ankles' height above it and the trunk's tilt
        from its vertical (:mod:`observations.floor`).
    verbose : int
        0: silent; 1: one line on stderr before a long step (fitting a prior).

    Attributes
    ----------
    prior_ : the prior tracked with (after :meth:`fit` or the first track)
    root_model_ : ConstantVelocityRoot
    """

    def __init__(self, rig, prior=None, *, preset: str | _presets.Preset = "recommended", root_model=None,
                 noise_px: float = 5.0, outlier_rate: float = 0.05, fps: float = 30.0, seed: int = 0,
                 recover: bool = True, log_particles: int = 100, floor=None, verbose: int = 1) -> None:
        if not hasattr(rig, "names") or len(rig) < 2:
            raise ValueError("rig: tracking needs a CameraRig of two cameras or more (one camera's detections "
                             "cannot be tracked alone yet)")
        for name, value, lo in (("noise_px", noise_px, 0.0), ("fps", fps, 0.0)):
            if not (isinstance(value, (int, float, np.number)) and np.isfinite(value) and value > lo):
                raise ValueError(f"{name}: expected a positive number, got {value!r}")
        if not (isinstance(outlier_rate, (int, float, np.number)) and 0.0 <= outlier_rate < 1.0):
            raise ValueError(f"outlier_rate: expected a number in [0, 1), got {outlier_rate!r}")
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"seed: expected an integer >= 0, got {seed!r}")
        preset = _presets.get(preset)
        if isinstance(prior, str) and not prior.endswith(".npz"):
            _presets.check_prior_name(prior, "prior")
            preset, prior = _presets.resolve(preset, prior=prior), None
        elif isinstance(prior, Path) and prior.suffix != ".npz":
            raise ValueError(f"prior: a model file ends in .npz, got {str(prior)!r}")
        self.rig = rig
        self.prior = prior
        self.preset = preset
        self.root_model = root_model
        self.noise_px = float(noise_px)
        self.outlier_rate = float(outlier_rate)
        self.fps = float(fps)
        self.seed = int(seed)
        self.recover = bool(recover)
        self.log_particles = int(log_particles)
        self.verbose = int(verbose)
        self._run: _Run | None = None

        from observations.keypoints import KeypointLikelihood, coco_sigma_px

        base = coco_sigma_px()
        self._sigma_px = base * (self.noise_px / base.mean())
        self._likelihood = KeypointLikelihood(rig, self._sigma_px, max(self.outlier_rate, 0.01))
        from observations.floor import FloorModel

        self.floor = FloorModel.of(floor)
        if self.floor is not None:
            self._likelihood = self.floor.wrap(self._likelihood)

    @classmethod
    def from_preset(cls, name: str | _presets.Preset = "recommended", *, rig, prior=None, **params) -> "Tracker":
        """A tracker with the preset ``name``; ``params`` are :class:`Tracker`'s keywords
        or settings of the preset to override (``n_particles=200``, ``moves=3``, ...).

        Raises
        ------
        ValueError
            An unknown preset (listing the valid ones), setting or value.
        """
        fields = set(_presets.Preset.__dataclass_fields__) - {"name", "description"}
        overrides = {k: params.pop(k) for k in list(params) if k in fields}
        preset = _presets.get(name)
        return cls(rig, prior, preset=preset.replace(**overrides) if overrides else preset, **params)

    def __repr__(self) -> str:
        return f"Tracker({len(self.rig)} cameras, preset {self.preset.name!r}, seed {self.seed})"

    # -- the models ---------------------------------------------------------------------
    def fit(self, recordings=None, *, progress: bool = False) -> "Tracker":
        """Fit what was not given on recordings: the preset's prior (unless ``prior`` was
        given) and the root model (unless ``root_model`` was given).

        Parameters
        ----------
        recordings : folder, iterable of Sequence or Prepared, or None
            As :func:`tracker.presets.fit_prior` (``None``: the built-in procedural motions).
        progress : bool
            Print one line per file read.

        Returns
        -------
        Tracker
            ``self``.
        """
        from tracker.pipeline import fit_root_model

        prepared = _presets.prepared_recordings(recordings, self.fps, progress)
        if self.prior is None:
            self._say(f"fitting the {self.preset.prior} prior on {len(prepared)} recordings")
            self.prior_ = _presets.fit_prior(self.preset, prepared, fps=self.fps, seed=self.seed)
        self.root_model_ = self.root_model if self.root_model is not None else fit_root_model(prepared)
        return self

    def _fitted(self):
        """The prior and root model to track with, made on first use."""
        from priors.base import check_frame_rate

        if getattr(self, "prior_", None) is None:
            self.prior_ = self._resolve_prior()
        check_frame_rate(self.prior_, self.fps, "prior", "fps")
        if getattr(self, "root_model_", None) is None:
            from tracker.pipeline import default_root_model

            self.root_model_ = self.root_model if self.root_model is not None else default_root_model()
        return self.prior_, self.root_model_

    def _resolve_prior(self):
        p = self.preset
        source = self.prior if self.prior is not None else (p.prior if p.prior.endswith(".npz") else None)
        if source is None:
            shipped = shipped_prior(p, self.fps)
            return shipped if shipped is not None else builtin_prior(p, self.fps, self.seed, say=self._say)
        if isinstance(source, (str, Path)):
            from priors.persist import load_prior
            from tracker.body import BONES

            loaded = load_prior(source, bones=BONES)
            _presets.set_width(loaded, p.tail, p.inflation)
            return loaded
        if not callable(getattr(source, "sample", None)):
            raise ValueError(f"prior: expected a fitted prior (with sample), a model file or None, got "
                             f"{type(source).__name__}")
        return source

    def _prior_label(self) -> str | None:
        """What to call a prior given in place of the preset's (None: the preset's own)."""
        if self.prior is None:
            return None
        if isinstance(self.prior, (str, Path)):
            return str(self.prior)
        return f"{getattr(self.prior, 'kind', type(self.prior).__name__)} (given)"

    def _say(self, text: str) -> None:
        if self.verbose:
            print(text, file=sys.stderr, flush=True)

    # -- tracking -----------------------------------------------------------------------
    def _keypoints(self, keypoints):
        """Detections in the rig's camera order: a path is read with the rig's names."""
        from observations.detections import load_detections

        if isinstance(keypoints, (str, Path)):
            return load_detections(keypoints, camera_names=self.rig.names)
        if not hasattr(keypoints, "uv"):
            raise ValueError(f"keypoints: expected Keypoints2D or a path, got {type(keypoints).__name__}")
        return match_cameras(keypoints, self.rig)

    def _truth(self, truth, n_frames: int) -> np.ndarray | None:
        if truth is None:
            return None
        if isinstance(truth, (str, Path)):
            from tracker.data.io import load_sequence

            truth = load_sequence(truth)
        if hasattr(truth, "positions") and hasattr(truth, "fps"):
            from tracker.data.dataset import prepare

            truth = prepare(truth, self.fps).positions
        truth = np.asarray(truth, float)
        if truth.ndim != 3 or truth.shape[1:] != (15, 3):
            raise ValueError(f"truth: expected joints (T, 15, 3), a recording or its path, got shape {truth.shape}")
        if len(truth) < n_frames:
            raise ValueError(f"truth: {len(truth)} frames at {self.fps:g} frames/s, the detections {n_frames}")
        return truth[:n_frames]

    def track(self, keypoints, *, truth=None, rrd: str | Path | None = None, progress=None) -> Track:
        """Track a whole sequence: :meth:`step` over its frames, then the preset's smoothing.

        Parameters
        ----------
        keypoints : Keypoints2D or path
            Detections of the rig's cameras (a path is read with the rig's camera names).
        truth : (T, 15, 3), recording or path, optional
            Scores the track (:meth:`Track.summary`); never seen by the filter.
        rrd : path, optional
            Write a Rerun recording (cameras, detections, estimate, particles, truth).
        progress : callable, optional
            ``progress(frames done, frames)``.

        Returns
        -------
        Track
        """
        from tracker.pipeline import rerun_log

        kp = self._keypoints(keypoints)
        n = kp.n_frames
        if n < 2:
            raise ValueError(f"keypoints: a sequence to track needs at least 2 frames, got {n}")
        truth = self._truth(truth, n)
        self._fitted()                     # the prior before the clock starts
        run = _Run(self, n_frames=n, keep_history=self.preset.smooth == "particles")
        with rerun_log(rrd, self.rig, kp, self.log_particles, self.fps) as logger:
            for k in range(n):
                for r in run.advance(*self._frame(kp.frame(k))):
                    if logger is not None:
                        logger(r.frame, estimate=r.estimate, particles=r.particles, weights=r.weights, ess=r.ess,
                               log_evidence=r.log_evidence, truth=None if truth is None else truth[r.frame])
                    r.particles = r.weights = None
                if progress is not None:
                    progress(k + 1, n)
        backward = None
        if self.preset.smooth in _presets.BACKWARD_SMOOTHERS:     # the same filter on the frames last first
            from tracker.pipeline import backward_seed, reversed_in_time

            back = _Run(self, n_frames=n, seed=backward_seed(np.random.SeedSequence(self.seed)))
            rk = reversed_in_time(kp)
            for k in range(n):
                for r in back.advance(*self._frame(rk.frame(k))):
                    r.particles = r.weights = None
            backward = back.filter.result(back.state, back.records)
            run.wall, run.cpu = run.wall + back.wall, run.cpu + back.cpu
        return run.finish(truth, source=keypoints if isinstance(keypoints, (str, Path))
                          else kp.settings.get("path"), backward=backward, keypoints=kp)

    def step(self, frame) -> FrameEstimate | None:
        """Track one more frame of a live stream; its estimate, or ``None`` while the start
        waits for its frames (module docstring).

        Parameters
        ----------
        frame : tuple or array
            ``(uv (C, 15, 2), visible (C, 15)[, confidence (C, 15)])``, as
            :meth:`observations.keypoints.Keypoints2D.frame` gives it; or ``uv (C, 15, 2)``
            (NaN where not detected); or ``(C, 15, 3)`` pixels and confidence (visible
            where the confidence is above 0).  Cameras in the rig's order.

        Returns
        -------
        FrameEstimate or None
        """
        done = self._advance(frame)
        return done[-1] if done else None

    def stream(self, frames: Iterable) -> Iterator[FrameEstimate]:
        """Track an iterable of frames (as :meth:`step` takes them) and yield every frame's
        estimate in order, those of the start's frames together once it has started."""
        for frame in frames:
            yield from self._advance(frame)

    def _advance(self, frame) -> list[FrameEstimate]:
        """One frame into the stream's track; the estimates of the frames it finished."""
        if self._run is None:
            self._fitted()
            self._run = _Run(self)
        done = self._run.advance(*self._frame(frame))
        for r in done:
            r.particles = r.weights = None
        return [FrameEstimate.from_record(r, self._run.refined.get(r.frame)) for r in done]

    def result(self, truth=None) -> Track:
        """The :class:`Track` of the frames stepped so far (scored by ``truth`` when
        given), smoothed as the preset says."""
        if self._run is None:
            raise ValueError("no frames tracked yet: call step (or stream) first")
        n = len(self._run.records)
        return self._run.finish(self._truth(truth, n) if truth is not None else None)

    def reset(self) -> "Tracker":
        """Forget the stream: the next :meth:`step` starts a new track (the fitted prior
        and root model are kept)."""
        self._run = None
        return self

    @property
    def started(self) -> bool:
        """Whether the stream's track has started (:meth:`step` returns estimates)."""
        return self._run is not None and self._run.started

    def _frame(self, frame) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """``(uv, visible, confidence)`` of one frame, checked (:meth:`step`)."""
        conf = None
        if isinstance(frame, tuple) and len(frame) in (2, 3):
            uv, vis = np.asarray(frame[0], float), np.asarray(frame[1])
            conf = None if len(frame) == 2 or frame[2] is None else np.asarray(frame[2], float)
        else:
            a = np.asarray(frame, float)
            if a.ndim == 3 and a.shape[-1] == 3:
                uv, conf = a[..., :2], a[..., 2]
                vis = np.isfinite(conf) & (conf > 0)
            else:
                uv = a
                vis = np.isfinite(uv).all(axis=-1) if uv.ndim == 3 else np.zeros(uv.shape[:-1], bool)
        c = len(self.rig)
        if uv.shape != (c, 15, 2):
            raise ValueError(f"frame: expected uv ({c}, 15, 2) for the rig's {c} cameras (or ({c}, 15, 3) with "
                             f"confidence), got {uv.shape}")
        if vis.shape != (c, 15) or vis.dtype != bool:
            raise ValueError(f"frame: expected visible ({c}, 15) booleans, got {vis.dtype} {vis.shape}")
        if conf is not None and conf.shape != (c, 15):
            raise ValueError(f"frame: expected confidence ({c}, 15), got {conf.shape}")
        vis = vis & np.isfinite(uv).all(axis=-1)
        return uv, vis, conf


def match_cameras(keypoints, rig):
    """``keypoints`` with their cameras in ``rig``'s order, by name.

    Keypoints without camera names must have the rig's camera count; named ones the rig's
    names, in any order.  ``ValueError`` naming both otherwise.
    """
    names, wanted = keypoints.camera_names, tuple(rig.names)
    if names is None or tuple(names) == wanted:
        if keypoints.n_cameras != len(wanted):
            raise ValueError(f"keypoints: {keypoints.n_cameras} cameras, the rig has {len(wanted)}: {list(wanted)}")
        return keypoints
    if sorted(names) != sorted(wanted):
        missing = [n for n in wanted if n not in names]
        extra = sorted(set(names) - set(wanted))
        raise ValueError(f"keypoints: cameras {sorted(names)} do not match the rig's cameras {list(wanted)} "
                         f"(missing: {missing or 'none'}; not in the rig: {extra or 'none'})")
    index = np.array([list(names).index(n) for n in wanted])
    pick = lambda a: None if a is None else a[index]  # noqa: E731
    return type(keypoints)(keypoints.uv[index], keypoints.visible[index], pick(keypoints.confidence),
                           keypoints.settings, wanted, pick(getattr(keypoints, "outlier", None)),
                           pick(getattr(keypoints, "swapped", None)))


# -- the default priors ----------------------------------------------------------------
def shipped_prior(preset: _presets.Preset, fps: float = 30.0):
    """The prior shipped with kinetrack (:mod:`priors.pretrained`) when it is the preset's
    (same prior, fitted at ``fps``), with the preset's tail and inflation; else ``None``
    (also when this installation has none)."""
    from priors import pretrained

    if pretrained.path(preset.prior) is None or abs(pretrained.FPS - float(fps)) > 1e-9:
        return None
    from tracker.body import BONES

    prior = pretrained.load_pretrained(preset.prior, bones=BONES)
    _presets.set_width(prior, preset.tail, preset.inflation)
    return prior


def fitting_source() -> bytes:
    """The source of everything a fitted prior depends on: the priors and the data path
    (a part of every cache key of a fitted prior, here and in ``benchmarks/``)."""
    root = Path(__file__).resolve().parents[1]
    files = sorted((root / "priors").glob("*.py")) + [root / "tracker" / n for n in
                                                      ("body.py", "data/dataset.py", "data/synthetic.py", "presets.py")]
    return b"".join(f.read_bytes() for f in files if f.is_file())


def builtin_prior(preset: _presets.Preset, fps: float = 30.0, seed: int = 0, say=None):
    """The preset's prior fitted on the built-in procedural motions
    (:func:`tracker.presets.fit_prior` with no recordings), its tail and inflation set.

    The fit is kept in the cache of :mod:`tracker.data.io.cache` under a key of the prior's
    settings, the training pairs and the source they were computed with; a prior that
    cannot be saved, or a cache turned off, is fitted every time.  ``say(text)`` is told
    before a fit.
    """
    from tracker.data.dataset import pose_pairs, pose_triples
    from tracker.data.io import cache

    preset = _presets.get(preset)
    prepared = _presets.prepared_recordings(None, fps, False)
    kind = preset.prior
    data = pose_triples(prepared) if kind.endswith(_presets.MOMENTUM) else pose_pairs(prepared)
    settings = json.dumps({"prior": kind, "fps": float(fps), "seed": int(seed), "corpus": "synthetic"}, sort_keys=True)
    arrays = [data.poses, data.next_poses] + ([data.previous_poses] if hasattr(data, "previous_poses") else [])
    key = cache.content_key(settings, *(np.ascontiguousarray(a).tobytes() for a in arrays), fitting_source())
    folder = cache.cache_dir()
    path = None if folder is None else folder / "priors" / f"{key}.npz"
    fitted = None
    if path is not None and path.is_file():
        from priors.persist import load_prior
        from tracker.body import BONES

        try:
            fitted = load_prior(path, bones=BONES)
        except (ValueError, OSError):
            fitted = None                              # an unreadable entry is a miss
    if fitted is None:
        if say is not None:
            say(f"fitting the {kind} prior on the built-in procedural motions (once: it is cached)")
        fitted = _presets.fit_prior(kind, prepared, fps=fps, seed=seed)
        if path is not None and callable(getattr(fitted, "save", None)):
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                fitted.save(path)
            except (OSError, ValueError):
                pass                                   # the cache is an optimisation only
    _presets.set_width(fitted, preset.tail, preset.inflation)
    return fitted
