"""Causal: a track's bone lengths measured from the frames it has seen.

A live track cannot wait for the whole take to measure the person's skeleton, and a
track called causal should not either.  :class:`CausalSkeleton` gives, before each
frame, the bone lengths the frames so far say:

- until :data:`FIRST_FIT` frames are tracked, the triangulations'
  (:class:`tracker.baseline.lengths.CausalLengths`: each bone's median over its
  first gated lengths, this frame's included; the start's where a bone has none yet);
- from then on, the lengths of the skeleton fit (:func:`tracker.bundle.bundle_adjust`,
  the lengths free) over the last :data:`MOST_FRAMES` frames tracked at most: their
  detections, started from the track's own estimates, at most :data:`MAX_ITER` steps.
  It is fitted again whenever the frames tracked have doubled (at 15, 30, 60, 120, 240,
  480, ... frames).  A bone the fit makes more than :data:`MOST_CHANGE` times longer or
  shorter than it was, or not a bone of a person (:data:`tracker.skeleton.MIN_BONE_M` to
  :data:`tracker.skeleton.MAX_BONE_M`), keeps its length: a fit started from a track that
  has lost the person may end anywhere, while the first frames' medians can be 50 % off
  on a short bone (a hip offset of 9 cm) and must be mended.

Every fit reads frames already tracked, so the lengths a frame is tracked with come from
that frame's detections and the earlier frames' alone.  The same object serves a
whole take (:meth:`tracker.filter.particle.ParticleFilter.run`'s ``skeleton``) and a
stream (:class:`tracker.api.Tracker`), so the two give the same track.

**Why the fit.**  A bone's triangulated lengths scatter with the detector's noise (and
more where a joint is seen by two cameras only); the fit holds every bone to one length
over the frames and weighs each keypoint by its inlier responsibility.  On cmu_135 (a
subject no density was fitted on and not one of the held-out subjects of
``docs/results/tracking.md``; three recordings, 150 frames, the causal skeleton fit
(:mod:`tracker.window_fit`) from RANSAC + Kalman with these lengths), the bones' mean
error over the frames went from 5.7 to 3.5 mm in multiview and from 13.2 to 8.9 mm
occluded, and the fit's MPJPE from 17.60 to 17.02 mm and from 34.93 to 32.71 mm; the
whole take's triangulated medians, which a causal track cannot have, gave 16.88 and
32.74 mm.  Started from a track of RANSAC + Kalman's accuracy, 10 steps end where 20 do
(5 steps: 0.3 mm worse occluded).  Refitting every 30 frames from the 30th in place of at
each doubling from the 15th was no better (17.04 and 33.07 mm).
"""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from tracker.baseline.lengths import CausalLengths
from tracker.body import N_BONES, N_JOINTS
from tracker.skeleton import MAX_BONE_M, MIN_BONE_M
from tracker.window_fit import check_count

__all__ = ["CausalSkeleton", "measured_lengths", "FIRST_FIT", "MOST_FRAMES", "MAX_ITER", "MOST_CHANGE"]

#: Frames tracked before the first fit of the lengths (then at each doubling).
FIRST_FIT = 15
#: Frames each fit spans at most (the last ones tracked): ten seconds at 30 Hz.
MOST_FRAMES = 300
#: Levenberg-Marquardt steps of each fit, at most.
MAX_ITER = 10
#: A fit may make a bone at most this many times longer or shorter than it was.
MOST_CHANGE = 2.0


class CausalSkeleton:
    """The bone lengths of a track as its frames come (module docstring).

    Parameters
    ----------
    likelihood, fps
        The fits' keypoint term and the detections' frame rate, as
        :class:`tracker.window_fit.WindowFit`'s (two cameras or more).
    sigma_px : float or (15,)
        Detector noise, pixels: the triangulations' inlier threshold.
    start_lengths : (14,)
        The lengths of the track's start (e.g. its first frames' triangulations), for a
        bone not measured yet.
    first_fit, most, max_iter
        :data:`FIRST_FIT`, :data:`MOST_FRAMES` and :data:`MAX_ITER` by default.

    Examples
    --------
    >>> skeleton = CausalSkeleton(likelihood, 30.0, 5.0, start.lengths)     # doctest: +SKIP
    >>> for t in range(T):                                              # doctest: +SKIP
    ...     body.lengths = skeleton.see(uv[:, t], visible[:, t])
    ...     skeleton.tracked(track_frame(t))
    """

    def __init__(self, likelihood, fps: float, sigma_px, start_lengths, first_fit: int = FIRST_FIT,
                 most: int = MOST_FRAMES, max_iter: int = MAX_ITER):
        rig = likelihood.rig
        if len(rig) < 2:
            raise ValueError(f"the skeleton is measured from two cameras or more; the rig has {len(rig)}")
        self.likelihood = likelihood
        self.fps = float(fps)
        if not np.isfinite(self.fps) or self.fps <= 0:
            raise ValueError(f"fps: expected a positive frame rate, got {fps!r}")
        start = np.asarray(start_lengths, float)
        if start.shape != (N_BONES,) or not (np.isfinite(start).all() and (start > 0).all()):
            raise ValueError(f"start_lengths: expected {N_BONES} positive bone lengths, got {start_lengths!r}")
        self.first_fit = check_count(first_fit, "first_fit", 3)
        self.most = check_count(most, "most", 3)
        self.max_iter = check_count(max_iter, "max_iter", 1)
        if self.most < self.first_fit:
            raise ValueError(f"most: at least first_fit ({first_fit}) frames, got {most}")
        self.start_lengths = start
        self._triangulated = CausalLengths(rig, sigma_px)
        self._lengths = start.copy()
        self._uv: list[np.ndarray] = []
        self._visible: list[np.ndarray] = []
        self._confidence: list[np.ndarray] = []
        self._joints: list[np.ndarray] = []
        self._count = 0                                 # frames tracked
        self.fits: list[int] = []
        """The frames (counts of frames tracked) at which the lengths were fitted."""

    @property
    def lengths(self) -> np.ndarray:
        """The lengths so far, ``(14,)`` metres (a copy)."""
        return self._lengths.copy()

    def see(self, uv, visible, confidence=None) -> np.ndarray:
        """A new frame's detections (``uv (C, 15, 2)``, ``visible (C, 15)``, optional
        ``confidence``), before it is tracked: kept for the fits, triangulated into the
        lengths until the first fit; returns the lengths to track it with."""
        C = len(self.likelihood.rig)
        uv = np.asarray(uv, float)
        visible = np.asarray(visible, bool)
        if uv.shape != (C, N_JOINTS, 2) or visible.shape != (C, N_JOINTS):
            raise ValueError(f"CausalSkeleton.see: expected uv ({C}, {N_JOINTS}, 2) and visible ({C}, {N_JOINTS}), "
                             f"got {uv.shape} and {visible.shape}")
        if len(self._uv) > len(self._joints):
            raise ValueError("CausalSkeleton.see: the last frame seen has not been tracked yet")
        conf = np.ones((C, N_JOINTS)) if confidence is None else np.asarray(confidence, float)
        for buf, value in ((self._uv, uv), (self._visible, visible), (self._confidence, conf)):
            buf.append(value)
        if not self.fits:                               # the triangulations' until the first fit
            self._triangulated.add(uv, visible, conf)
            self._lengths = self._triangulated.lengths(self.start_lengths)
        return self.lengths

    def tracked(self, joints) -> None:
        """The track's estimate of the frame last seen, ``(15, 3)`` metres; when the
        frames tracked reach the next fit's count, the lengths are fitted."""
        if len(self._joints) >= len(self._uv):
            raise ValueError("CausalSkeleton.tracked: no frame seen since the last one tracked")
        joints = np.asarray(joints, float)
        if joints.shape != (N_JOINTS, 3) or not np.isfinite(joints).all():
            raise ValueError(f"CausalSkeleton.tracked: expected finite joints ({N_JOINTS}, 3), got {joints.shape}")
        self._joints.append(joints)
        for buf in (self._uv, self._visible, self._confidence, self._joints):
            del buf[:-self.most]
        self._count += 1
        if self._count >= self.first_fit << len(self.fits):           # 15, 30, 60, ... frames
            self._fit()

    def _fit(self) -> None:
        from tracker.bundle import bundle_adjust

        frames = SimpleNamespace(uv=np.stack(self._uv, 1), visible=np.stack(self._visible, 1),
                                 confidence=np.stack(self._confidence, 1))
        fit = bundle_adjust(np.stack(self._joints), frames, self.likelihood, self.fps, lengths=self._lengths,
                            max_iter=self.max_iter, window=None)
        new = np.asarray(fit.lengths, float)
        with np.errstate(invalid="ignore"):
            ratio = new / self._lengths
            sane = ((new >= MIN_BONE_M) & (new <= MAX_BONE_M) & (ratio >= 1.0 / MOST_CHANGE)
                    & (ratio <= MOST_CHANGE))                                    # NaN: False
        self._lengths = np.where(sane, new, self._lengths)
        self.fits.append(self._count)


def measured_lengths(keypoints, likelihood, fps: float, sigma_px, track, start_lengths, **settings) -> np.ndarray:
    """Each frame's lengths ``(T, 14)`` of a :class:`CausalSkeleton` (``settings`` its
    ``first_fit``, ``most``, ``max_iter``) shown a take's frames (``keypoints``: ``uv (C,
    T, 15, 2)``, ``visible``, optional ``confidence``) and handed a causal track's
    estimates of them (``track (T, 15, 3)``): the lengths each frame would have been
    tracked with."""
    uv = np.asarray(keypoints.uv, float)
    visible = np.asarray(keypoints.visible, bool)
    conf = getattr(keypoints, "confidence", None)
    track = np.asarray(track, float)
    if uv.ndim != 4 or track.shape != (uv.shape[1], N_JOINTS, 3):
        raise ValueError(f"measured_lengths: track {track.shape} and keypoints {uv.shape} do not match")
    skeleton = CausalSkeleton(likelihood, fps, sigma_px, start_lengths, **settings)
    out = np.empty((uv.shape[1], N_BONES))
    for t in range(uv.shape[1]):
        out[t] = skeleton.see(uv[:, t], visible[:, t], None if conf is None else np.asarray(conf)[:, t])
        skeleton.tracked(track[t])
    return out
