"""Causal: the skeleton fitted to the last few frames' detections, as each frame comes.

The causal counterpart of :mod:`tracker.bundle`.  When frame ``t`` comes, the energy ``E``
of :mod:`tracker.bundle` (the robust keypoint term, the relative acceleration density
:class:`tracker.bundle.MotionPrior`, the bone-length term) over the frames
``max(0, t - window + 1) .. t`` is minimised with the bone lengths held, by at most
``max_iter`` Levenberg-Marquardt steps started from the joints this fit gave the earlier
frames of the window and, for frame ``t``, from a causal track's estimate (``start``).
Frame ``t``'s fitted joints are the estimate.  An earlier frame's joints move inside the
window (they are the next fits' starts) but its estimate is the one given when it came,
so nothing reads a detection after the frame it estimates: the fit is causal, and runs
frame by frame (:class:`WindowFit`) as well as over a whole track (:func:`window_fit`).

**A lag.**  With ``lag = L > 0`` the estimate of frame ``t - L`` is given when frame ``t``
comes: its joints in the window ending at ``t``, which has seen ``L`` frames after it
(the last ``L`` frames of a take from its last window, :meth:`WindowFit.flush`).  A
latency of ``L`` frames, no longer causal, and most of the offline fit's accuracy: on
cmu_135 (three recordings, seed 0) the lags 0, 1, 2 and 3 gave 17.1, 12.9, 11.5 and 10.8 mm
multiview, 33.3, 26.9, 23.7 and 22.1 occluded (``python benchmarks/window_fit.py
--recordings 3 --scenarios multiview,occluded --windows 10 --iters 5 --lags 0 1 2 3``).
The first frame has no motion term (one frame is no second difference), the second none
either; from the third on the window holds it.

**Choices** (``python benchmarks/window_fit.py``, on cmu_135: a subject no prior or
density was fitted on and not one of the held-out subjects of ``docs/results/tracking.md``;
six recordings, three scenarios):

- ``window`` (:data:`WINDOW` = 10 frames): longer windows gave the same errors to about
  0.5 mm at several times the cost;
- ``max_iter`` (:data:`MAX_ITER` = 5): each new frame starts near its answer, since the
  rest of the window was fitted one frame before;
- the start matters little: from the tracker's causal estimate or from RANSAC + Kalman
  the fit ends within about 0.5 mm (``docs/results/tracking.md``, "Causal: the skeleton
  fitted to the last frames").

The lengths are the caller's and are held, the same for every frame or each frame's
(:func:`window_fit`'s ``lengths``, :attr:`WindowFit.lengths` between updates): the tracker
and :func:`tracker.baseline.triangulation.run_baseline` give those measured as the frames
came (:mod:`tracker.causal_skeleton`).  Needs two cameras or more, as the offline fit
(:func:`tracker.bundle.bundle_adjust`, which says why).
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from priors.gfmm import one_blas_thread
from tracker.body import JOINT_INDEX, N_BONES, N_JOINTS
from tracker.bundle import DEFAULT_MOTION, MotionPrior, _minimise, _Problem

__all__ = ["WindowFit", "window_fit", "WINDOW", "MAX_ITER", "check_lag", "check_count"]

#: Frames the causal fit spans (the newest included).
WINDOW = 10
#: Levenberg-Marquardt steps per frame, at most.
MAX_ITER = 5

_PELVIS, _LHIP, _RHIP = JOINT_INDEX["pelvis"], JOINT_INDEX["lhip"], JOINT_INDEX["rhip"]


def check_count(value, name: str, least: int) -> int:
    """``value`` as an int, or a ``ValueError`` naming ``name`` unless it is an integer of
    at least ``least`` (a bool is not one)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < least:
        raise ValueError(f"{name}: expected an integer of at least {least}, got {value!r}")
    return int(value)


def check_lag(lag, window: int = WINDOW) -> int:
    """``lag`` as an int: from 0 to ``window - 1`` frames (the lagged frame is in the window)."""
    lag = check_count(lag, "lag", 0)
    if lag >= window:
        raise ValueError(f"lag: at most {window - 1} frames (the window's {window} less the newest), got {lag}")
    return lag


class WindowFit:
    """The causal skeleton fit, one frame at a time (module docstring).

    Parameters
    ----------
    likelihood : KeypointLikelihood
        The detections' model (``rig``, ``sigma_px``, ``outlier_rate``), two cameras or more.
    fps : float
        Frame rate of the detections, Hz.
    lengths : (14,)
        The bone lengths held, metres.
    motion : MotionPrior, optional
        Default :data:`tracker.bundle.DEFAULT_MOTION`.
    window, max_iter
        :data:`WINDOW` frames and :data:`MAX_ITER` steps by default.
    lag : int
        Frames the estimates wait for (module docstring), less than ``window``; 0: causal.

    Examples
    --------
    >>> fit = WindowFit(likelihood, 30.0, lengths)            # doctest: +SKIP
    >>> for t in range(T):                                     # doctest: +SKIP
    ...     joints = fit.update(estimate[t], uv[:, t], visible[:, t])
    >>> fit.flush()        # with a lag: the last frames' joints, (lag, 15, 3)   # doctest: +SKIP
    """

    def __init__(self, likelihood, fps: float, lengths, motion: MotionPrior | None = None,
                 window: int = WINDOW, max_iter: int = MAX_ITER, lag: int = 0):
        rig = likelihood.rig
        if len(rig) < 2:
            raise ValueError("the causal skeleton fit needs the detections of two cameras or more; "
                             f"the rig has {len(rig)}")
        self.likelihood = likelihood
        self.fps = float(fps)
        if not np.isfinite(self.fps) or self.fps <= 0:
            raise ValueError(f"fps: expected a positive frame rate, got {fps!r}")
        self.lengths = np.asarray(lengths, float)
        if self.lengths.shape != (N_BONES,) or not (np.isfinite(self.lengths).all() and (self.lengths > 0).all()):
            raise ValueError(f"lengths: expected {N_BONES} positive bone lengths, got {self.lengths!r}")
        self.motion = DEFAULT_MOTION if motion is None else motion
        self.window = check_count(window, "window", 1)
        self.max_iter = check_count(max_iter, "max_iter", 1)
        self.lag = check_lag(lag, self.window)
        self.reset()

    def reset(self) -> None:
        """Forget the frames seen (a new take)."""
        self._joints: list[np.ndarray] = []
        self._uv: list[np.ndarray] = []
        self._visible: list[np.ndarray] = []
        self._confidence: list[np.ndarray] = []
        self._seen = 0                                  # frames given to update

    def update(self, start, uv, visible, confidence=None) -> np.ndarray | None:
        """Fit the window ending at a new frame and return that frame's joints (with a
        lag, those of the frame ``lag`` before it; ``None`` for the first ``lag`` frames).

        Parameters
        ----------
        start : (15, 3)
            The new frame's starting joints (a causal track's estimate), metres.
        uv : (C, 15, 2)
            The frame's detections, pixels.
        visible : (C, 15) bool
        confidence : (C, 15), optional
            Weights of the keypoint terms (default 1).

        Returns
        -------
        (15, 3) or None
            The fitted joints, the pelvis the hips' midpoint.
        """
        C = len(self.likelihood.rig)
        X = np.array(start, float)
        uv = np.asarray(uv, float)
        visible = np.asarray(visible, bool)
        if X.shape != (N_JOINTS, 3) or uv.shape != (C, N_JOINTS, 2) or visible.shape != (C, N_JOINTS):
            raise ValueError(f"WindowFit.update: expected start ({N_JOINTS}, 3), uv ({C}, {N_JOINTS}, 2) and "
                             f"visible ({C}, {N_JOINTS}), got {X.shape}, {uv.shape}, {visible.shape}")
        if not np.isfinite(X).all():
            raise ValueError("WindowFit.update: the start is not finite")
        conf = np.ones((C, N_JOINTS)) if confidence is None else np.asarray(confidence, float)
        X[_PELVIS] = 0.5 * (X[_LHIP] + X[_RHIP])
        for buf, value in ((self._joints, X), (self._uv, uv), (self._visible, visible), (self._confidence, conf)):
            buf.append(value)
            del buf[:-self.window]
        problem = _Problem(self.likelihood, np.stack(self._uv, 1), np.stack(self._visible, 1),
                           np.stack(self._confidence, 1), self.fps, self.motion)
        with one_blas_thread():
            fit = _minimise(problem, problem.pack(np.stack(self._joints), self.lengths), self.max_iter, 1e-7,
                            None, fit_lengths=False)
        self._joints = list(fit.joints)
        self._seen += 1
        return fit.joints[-1 - self.lag].copy() if self._seen > self.lag else None

    def pending(self) -> np.ndarray:
        """The joints of the frames :meth:`update` has not returned yet (the last
        ``min(lag, frames seen)``) as the last window has them, ``(k, 15, 3)``; the fit
        goes on as before."""
        k = min(self.lag, self._seen)
        return np.stack(self._joints[len(self._joints) - k:]) if k else np.empty((0, N_JOINTS, 3))

    def flush(self) -> np.ndarray:
        """:meth:`pending`, then :meth:`reset`: the end of a take."""
        rest = self.pending()
        self.reset()
        return rest


def window_fit(start: np.ndarray, keypoints, likelihood, fps: float, lengths, motion: MotionPrior | None = None,
               window: int = WINDOW, max_iter: int = MAX_ITER, lag: int = 0,
               progress: Callable[[int, int], None] | None = None) -> np.ndarray:
    """The causal skeleton fit over a whole track, frame by frame (:class:`WindowFit`).

    Parameters
    ----------
    start : (T, 15, 3)
        The causal track refined (each frame's start), metres.
    keypoints : Keypoints2D-like
        ``uv (C, T, 15, 2)``, ``visible (C, T, 15)`` and optional ``confidence``.
    likelihood, fps, motion, window, max_iter, lag
        As :class:`WindowFit`.
    lengths : (14,) or (T, 14)
        The bone lengths held, metres: the same for every frame, or each frame's (a
        skeleton measured as the frames came, :class:`tracker.causal_skeleton.CausalSkeleton`:
        the window ending at frame ``t`` holds frame ``t``'s).
    progress : callable(k, n), optional
        Called after each frame with the frames done and their number.

    Returns
    -------
    (T, 15, 3)
        Each frame's joints as fitted when it came (with a lag, ``lag`` frames later).
    """
    start = np.asarray(start, float)
    uv = np.asarray(keypoints.uv, float)
    visible = np.asarray(keypoints.visible, bool)
    conf = getattr(keypoints, "confidence", None)
    if uv.ndim != 4 or start.shape != (uv.shape[1], N_JOINTS, 3):
        raise ValueError(f"window_fit: start {start.shape} and keypoints {uv.shape} do not match")
    T = len(start)
    per_frame = np.asarray(lengths, float)
    if per_frame.ndim == 2 and per_frame.shape != (T, N_BONES):
        raise ValueError(f"window_fit: lengths of every frame must be ({T}, {N_BONES}), got {per_frame.shape}")
    fit = WindowFit(likelihood, fps, per_frame[0] if per_frame.ndim == 2 else per_frame, motion, window, max_iter, lag)
    out = []
    for t in range(T):
        if per_frame.ndim == 2:
            fit.lengths = per_frame[t]
        joints = fit.update(start[t], uv[:, t], visible[:, t], None if conf is None else np.asarray(conf)[:, t])
        if joints is not None:
            out.append(joints)
        if progress is not None:
            progress(t + 1, T)
    return np.concatenate([np.reshape(out, (-1, N_JOINTS, 3)), fit.flush()])
