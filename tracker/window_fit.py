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

The lengths are the caller's and are held: :func:`tracker.baseline.triangulation.run_baseline`
gives its bone gate's reference lengths (the median of each bone's first measured
lengths), the tracker its own skeleton.  Needs two cameras or more, as the offline fit
(:func:`tracker.bundle.bundle_adjust`, which says why).
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from priors.gfmm import one_blas_thread
from tracker.body import JOINT_INDEX, N_BONES, N_JOINTS
from tracker.bundle import DEFAULT_MOTION, MotionPrior, _minimise, _Problem

__all__ = ["WindowFit", "window_fit", "WINDOW", "MAX_ITER"]

#: Frames the causal fit spans (the newest included).
WINDOW = 10
#: Levenberg-Marquardt steps per frame, at most.
MAX_ITER = 5

_PELVIS, _LHIP, _RHIP = JOINT_INDEX["pelvis"], JOINT_INDEX["lhip"], JOINT_INDEX["rhip"]


def _count(value, name: str, least: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < least:
        raise ValueError(f"{name}: expected an integer of at least {least}, got {value!r}")
    return int(value)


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

    Examples
    --------
    >>> fit = WindowFit(likelihood, 30.0, lengths)            # doctest: +SKIP
    >>> for t in range(T):                                     # doctest: +SKIP
    ...     joints = fit.update(estimate[t], uv[:, t], visible[:, t])
    """

    def __init__(self, likelihood, fps: float, lengths, motion: MotionPrior | None = None,
                 window: int = WINDOW, max_iter: int = MAX_ITER):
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
        self.window = _count(window, "window", 1)
        self.max_iter = _count(max_iter, "max_iter", 1)
        self.reset()

    def reset(self) -> None:
        """Forget the frames seen (a new take)."""
        self._joints: list[np.ndarray] = []
        self._uv: list[np.ndarray] = []
        self._visible: list[np.ndarray] = []
        self._confidence: list[np.ndarray] = []

    def update(self, start, uv, visible, confidence=None) -> np.ndarray:
        """Fit the window ending at a new frame and return that frame's joints.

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
        (15, 3)
            The frame's fitted joints, the pelvis the hips' midpoint.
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
        return fit.joints[-1].copy()


def window_fit(start: np.ndarray, keypoints, likelihood, fps: float, lengths, motion: MotionPrior | None = None,
               window: int = WINDOW, max_iter: int = MAX_ITER,
               progress: Callable[[int, int], None] | None = None) -> np.ndarray:
    """The causal skeleton fit over a whole track, frame by frame (:class:`WindowFit`).

    Parameters
    ----------
    start : (T, 15, 3)
        The causal track refined (each frame's start), metres.
    keypoints : Keypoints2D-like
        ``uv (C, T, 15, 2)``, ``visible (C, T, 15)`` and optional ``confidence``.
    likelihood, fps, lengths, motion, window, max_iter
        As :class:`WindowFit`.
    progress : callable(k, n), optional
        Called after each frame with the frames done and their number.

    Returns
    -------
    (T, 15, 3)
        Each frame's joints as fitted when it came.
    """
    start = np.asarray(start, float)
    uv = np.asarray(keypoints.uv, float)
    visible = np.asarray(keypoints.visible, bool)
    conf = getattr(keypoints, "confidence", None)
    if uv.ndim != 4 or start.shape != (uv.shape[1], N_JOINTS, 3):
        raise ValueError(f"window_fit: start {start.shape} and keypoints {uv.shape} do not match")
    fit = WindowFit(likelihood, fps, lengths, motion, window, max_iter)
    out = np.empty_like(start)
    T = len(start)
    for t in range(T):
        out[t] = fit.update(start[t], uv[:, t], visible[:, t], None if conf is None else np.asarray(conf)[:, t])
        if progress is not None:
            progress(t + 1, T)
    return out
