"""The classical baseline: per-frame robust triangulation, then a per-joint smoother.

What a user runs instead of the particle filter when the detections come from two or more
calibrated cameras (``kinetrack triangulate``, :mod:`tracker.app.triangulate`;
``benchmarks/baseline.py`` scores it against the tracker).  Every method of
:data:`BASELINE_METHODS` starts from the same gated triangulations (steps 1-3) and returns
a ``(T, 15, 3)`` array finite in every frame:

1. *Triangulation.*  :func:`observations.triangulation.triangulate` (RANSAC over camera
   pairs, a confidence-weighted refit and a Gauss-Newton refinement) with the inlier
   threshold :func:`detection_threshold_px` (4 detector sigmas per
   joint, at least 10 px) and ``min_views=2``.  The detector's pelvis is not used (the
   pelvis is the hip midpoint in the body model, step 4).
2. *Bone gate* (``bone_tolerance``, default :data:`BONE_TOLERANCE` = 0.4).  A wrong
   triangulation (a two-view point with an outlier, a left/right swap seen the same way
   by two cameras) usually breaks the lengths of the bones at that joint.  The reference
   length of each bone is the median of its first ``bone_window`` (default
   :data:`BONE_WINDOW` = 30) measured lengths (frames where both of its joints were
   triangulated): a reference that needs no future beyond those first measurements, so
   the causal methods stay causal after them.  A joint is dropped (becomes a gap) in a
   frame where at least one of its bones was measured and none of them is within
   ``bone_tolerance`` (relative) of its reference.  ``bone_tolerance=None`` turns the gate
   off.  On the first recording of four training subjects (cmu_05 cmu_55 cmu_87 hdm05_bd,
   150 frames, seed 0) in the ``occluded`` scenario the gate drops about 7 % of the joints
   and brings the RTS smoother from 72 to 38 mm MPJPE (``multiview``: 0.3 % dropped, 17.5
   to 14.4 mm); tolerances from 0.25 to 0.6 and windows of 10 to all frames gave the same
   errors to 2 mm.
3. *Per-point uncertainty.*  The linearised covariance of each triangulated point,
   ``(sum_c J_c^T J_c / sigma_j^2)^-1`` over its inlier cameras (``J_c`` the 2 x 3
   Jacobian of camera ``c``'s projection, by central differences through the full
   distortion model, ``sigma_j`` the detector noise of joint ``j``):
   :func:`triangulation_uncertainty`.  It sets the default ``sigma_meas``
   (:func:`default_noise`) and the ``spread`` of :class:`BaselineResult`.
4. *Smoothing*, per :data:`BASELINE_METHODS`:

   * ``"ransac"``: no smoothing; a gap (a joint not triangulated, or gated, in a frame)
     is held *causally* at the joint's last estimate; frames before a joint's first
     estimate are back-filled with it (the only look-ahead).
   * ``"ransac+kalman"``: :func:`tracker.baseline.smoothing.kalman`, the causal constant-velocity
     Kalman filter (through a gap it predicts: constant-velocity extrapolation; frames
     before the first estimate back-filled).
   * ``"ransac+rts"``: :func:`tracker.baseline.smoothing.rts`, the offline RTS smoother on the same
     filter.
   * ``"ransac+savgol"``: :func:`tracker.baseline.smoothing.savgol` (window 9, order 2) after
     linear interpolation of the gaps; offline.
   * ``"ransac+window"``: the ``"ransac+kalman"`` track refined frame by frame by fitting
     the skeleton to the last frames' detections (:func:`tracker.window_fit.window_fit`,
     the same keypoint term, the bone lengths held at those measured as the frames come,
     as the tracker's: :func:`tracker.causal_skeleton.measured_lengths` with the Kalman
     track's estimates, its first frames' lengths for a bone not triangulated yet); causal.
   * ``"ransac+bundle"``: the ``"ransac+rts"`` track refined by fitting the skeleton to
     every frame's detections at once (:func:`tracker.bundle.bundle_adjust`, with the
     robust keypoint term of :class:`observations.keypoints.KeypointLikelihood` at
     ``sigma_px`` and ``outlier_rate``); offline.  Not a per-joint smoother: it goes back
     to the detections, holds every bone at one length and uses the cameras' geometry.

   Then the pelvis is set to the midpoint of the estimated hips.

A joint never triangulated in any frame (after the gate) cannot be estimated: that is a
``ValueError`` naming it.

**Model noise** (:func:`default_noise`).  ``sigma_acc`` (m/s^2) is
:data:`MOCAP_SIGMA_ACC`, measured with :meth:`tracker.baseline.smoothing.ConstantVelocityNoise.fit`
on the joints of every recording of the training subjects of ``../shared/data/mocap``
(cmu_05 cmu_07 cmu_55 cmu_64 cmu_87 hdm05_bd hdm05_dg, 7.5 to 33 m/s^2 from 24 to 120 Hz,
8.15 m/s^2 at 30 Hz), interpolated linearly in the frame rate.  ``sigma_meas`` (m) is the
median of the per-axis linearised uncertainty (step 3) over the triangulated points when
the triangulation is at hand (what :func:`run_baseline` does), else over probe points
around the cameras' convergence point: for the 4-camera capture rig at 5 px about 17 mm
(the measured per-axis error of the RANSAC triangulations of the training subjects,
``1.4826 * median |error|``, is 16.5 mm; their median 3D error 26 mm).  On the same four
training recordings, scaling ``sigma_acc`` by 0.5 or 2 and ``sigma_meas`` by 0.5 to 3
found no lower RTS error than these defaults in ``multiview``, ``occluded`` and
``twoview``, and Kalman errors lower by at most 1 mm.  A
:class:`~tracker.baseline.smoothing.ConstantVelocityNoise` passed as ``noise`` overrides both, and
``sigma_acc`` / ``sigma_meas`` of :func:`run_baseline` either one.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from observations.camera import CameraRig
from observations.triangulation import Triangulation, triangulate
from tracker.body import JOINT_INDEX, JOINTS, N_JOINTS
from tracker.baseline.lengths import (BONE_TOLERANCE, BONE_WINDOW, CausalLengths, _check_rig, _gated, _hip_midpoint,
                                      _sigma15, bone_gate, detection_threshold_px, reference_lengths)
from tracker.baseline.smoothing import ConstantVelocityNoise, kalman, positive, smooth

__all__ = ["BASELINE_METHODS", "SMOOTHER_OF", "BONE_TOLERANCE", "BONE_WINDOW", "MOCAP_SIGMA_ACC",
           "SAVGOL_WINDOW", "CAUSAL_METHODS", "BaselineResult", "mocap_sigma_acc", "default_noise", "bone_gate",
           "reference_lengths", "CausalLengths", "triangulation_uncertainty", "run_baseline", "triangulation_baseline",
           "simulated_detections"]

#: The baseline's methods, in the order the command line and the benchmark list them.
BASELINE_METHODS = ("ransac", "ransac+kalman", "ransac+window", "ransac+rts", "ransac+savgol", "ransac+bundle")
#: The :data:`tracker.baseline.smoothing.SMOOTHERS` name behind each method (``"ransac+window"``
#: starts from the Kalman filter's track, ``"ransac+bundle"`` from the RTS smoother's).
SMOOTHER_OF = {"ransac": "none", "ransac+kalman": "kalman", "ransac+window": "kalman", "ransac+rts": "rts",
               "ransac+savgol": "savgol", "ransac+bundle": "rts"}
#: The methods that read no detection after the frame they estimate (beyond the first
#: measurements of the bone gate's reference lengths).
CAUSAL_METHODS = ("ransac", "ransac+kalman", "ransac+window")
#: Savitzky-Golay window (frames) of ``"ransac+savgol"``; at 30 Hz 9 frames was the best
#: of 5, 9 and 15 on the training subjects (multiview).
SAVGOL_WINDOW = 9

#: ``sigma_acc`` (m/s^2) of :meth:`ConstantVelocityNoise.fit` on the 15 joints of every
#: recording of the training subjects of ``../shared/data/mocap`` (cmu_05 cmu_07 cmu_55
#: cmu_64 cmu_87 hdm05_bd hdm05_dg; resampled with :func:`tracker.data.dataset.prepare`), by frame
#: rate (Hz).  All ten subjects give 8.13 at 30 Hz.  The rise with the rate is the
#: recordings' high-frequency content (marker jitter at 120 Hz), not faster people.
MOCAP_SIGMA_ACC = {24.0: 7.47, 25.0: 7.46, 30.0: 8.15, 50.0: 10.97, 60.0: 14.00, 120.0: 33.04}

_PROBE_OFFSETS = np.stack(np.meshgrid(*[[-0.5, 0.0, 0.5]] * 3, indexing="ij"), -1).reshape(-1, 3)
_FD_STEP_M = 1e-4


def mocap_sigma_acc(fps: float) -> float:
    """:data:`MOCAP_SIGMA_ACC` at ``fps``: linear in the rate between the measured rates,
    the end values outside them."""
    fps = positive(fps, "fps")
    rates = np.array(sorted(MOCAP_SIGMA_ACC))
    return float(np.interp(fps, rates, [MOCAP_SIGMA_ACC[r] for r in rates]))


# -- checks ----------------------------------------------------------------------------


def _check_method(method) -> str:
    if method not in BASELINE_METHODS:
        raise ValueError(f"method: expected one of {', '.join(BASELINE_METHODS)}, got {method!r}")
    return method


# -- uncertainty -----------------------------------------------------------------------


def _jacobians(rig: CameraRig, X: np.ndarray) -> np.ndarray:
    """``(C, ..., 2, 3)`` pixel Jacobians of points ``X (..., 3)`` (central differences;
    NaN where a camera has no image of a shifted point)."""
    cols = []
    for k in range(3):
        d = np.zeros(3)
        d[k] = _FD_STEP_M
        cols.append((rig.project(X + d) - rig.project(X - d)) / (2 * _FD_STEP_M))
    return np.stack(cols, axis=-1)


def _axis_sigma(J: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """Per-axis standard uncertainty ``sqrt(trace(cov) / 3)`` from Jacobians ``(C, ..., 2, 3)``
    and weights ``(C, ...)`` (``1 / sigma^2`` of used cameras, 0 otherwise); NaN where
    fewer than two cameras are usable or the information is singular."""
    w = np.where(np.isfinite(J).all(axis=(-2, -1)), weight, 0.0)
    Jz = np.where(np.isfinite(J), J, 0.0)
    H = np.einsum("c...ai,c...ak->...ik", Jz * w[..., None, None], Jz)
    out = np.full(H.shape[:-2], np.nan)
    ok = (w > 0).sum(axis=0) >= 2
    if ok.any():
        Hk = H[ok]
        good = np.linalg.cond(Hk) < 1e12
        cov = np.full(Hk.shape, np.nan)
        cov[good] = np.linalg.inv(Hk[good])
        tr = np.trace(cov, axis1=-2, axis2=-1)
        out[ok] = np.sqrt(np.maximum(tr, 0.0) / 3.0)
    return out


def triangulation_uncertainty(rig: CameraRig, tri: Triangulation, sigma_px) -> np.ndarray:
    """Per-axis standard uncertainty (metres) of each triangulated point, ``(..., J)``.

    The linearised covariance ``(sum_c J_c^T J_c / sigma_j^2)^-1`` over the point's inlier
    cameras (``J_c`` the pixel Jacobian of camera ``c`` at the point, ``sigma_j`` the
    detector noise of joint ``j``), reported as ``sqrt(trace / 3)``; NaN where the point
    was not triangulated.  The 3D RMS radius (``sqrt(trace)``) is ``sqrt(3)`` times it.
    """
    rig = _check_rig(rig)
    s = _sigma15(sigma_px)
    X = np.where(np.isfinite(tri.points), tri.points, 0.0)
    if X.shape[-2] != N_JOINTS:
        raise ValueError(f"tri.points: expected {N_JOINTS} joints, got shape {tri.points.shape}")
    weight = tri.inliers / s**2
    out = _axis_sigma(_jacobians(rig, X), weight)
    out[~tri.valid] = np.nan
    return out


def _convergence_point(rig: CameraRig) -> np.ndarray:
    """The point closest (least squares) to every optical axis, pulled weakly to the
    cameras' centroid (the axes of two facing cameras are one line)."""
    centres = np.stack([c.position for c in rig])
    A = np.zeros((3, 3))
    b = np.zeros(3)
    for cam, c in zip(rig, centres):
        d = cam.R[2] / np.linalg.norm(cam.R[2])
        P = np.eye(3) - np.outer(d, d)
        A += P
        b += P @ c
    eps = 1e-6 * np.trace(A)
    return np.linalg.solve(A + eps * np.eye(3), b + eps * centres.mean(axis=0))


def default_noise(sigma_px, rig: CameraRig, fps: float, triangulation: Triangulation | None = None
                  ) -> ConstantVelocityNoise:
    """The baseline's constant-velocity model noise (module notes).

    Parameters
    ----------
    sigma_px : float or (15,)
        Detector noise, pixels (per axis).
    rig : CameraRig
        At least two cameras.
    fps : float
        Frame rate, Hz.
    triangulation : Triangulation, optional
        The triangulated joints: ``sigma_meas`` is then the median linearised per-axis
        uncertainty of its points (:func:`triangulation_uncertainty`).  Without it, the
        median over probe points on a 1 m cube (3 x 3 x 3, 0.5 m apart) about the cameras'
        convergence point, each seen by every camera that has it in its image (at least
        two), and the 15 joints' noise.

    Returns
    -------
    ConstantVelocityNoise
        ``sigma_acc = mocap_sigma_acc(fps)``, ``sigma_meas`` as above.

    Raises
    ------
    ValueError
        Fewer than two cameras, bad ``sigma_px`` or ``fps``, or no point (triangulated, or
        probe) with an uncertainty.
    """
    rig = _check_rig(rig)
    s = _sigma15(sigma_px)
    sigma_acc = mocap_sigma_acc(fps)
    if triangulation is not None:
        u = triangulation_uncertainty(rig, triangulation, s)
        u = u[np.isfinite(u)]
        if u.size == 0:
            raise ValueError("default_noise: nothing was triangulated, no measurement noise to measure")
        return ConstantVelocityNoise(sigma_acc, float(np.median(u)))
    probes = _convergence_point(rig) + _PROBE_OFFSETS                 # (P, 3)
    uv, valid = rig.project(probes, return_mask=True)
    seen = valid & rig.in_image(uv)                                  # (C, P)
    unit = _axis_sigma(_jacobians(rig, probes), seen.astype(float))   # per-axis sigma at 1 px
    unit = unit[np.isfinite(unit)]
    if unit.size == 0:
        raise ValueError("default_noise: no point near the cameras' convergence point is seen by two "
                         "cameras; give the model noise (sigma_meas) explicitly")
    return ConstantVelocityNoise(sigma_acc, float(np.median(np.outer(unit, s))))


# -- gate and gaps ---------------------------------------------------------------------


def _hold(values: np.ndarray, observed: np.ndarray) -> np.ndarray:
    """Each joint's last observed value through gaps (first frames back-filled); ``values``
    ``(T, J, ...)``, ``observed (T, J)``; joints never observed stay as they are (NaN)."""
    T = observed.shape[0]
    idx = np.where(observed, np.arange(T)[:, None], -1)
    idx = np.maximum.accumulate(idx, axis=0)
    first = np.argmax(observed, axis=0)
    idx = np.where(idx < 0, first[None, :], idx)
    return np.take_along_axis(values, idx.reshape(idx.shape + (1,) * (values.ndim - 2)), axis=0)


# -- the baseline ----------------------------------------------------------------------


@dataclass
class BaselineResult:
    """What :func:`run_baseline` found.

    Attributes
    ----------
    joints : ndarray, shape (T, 15, 3)
        Estimated joints, metres, finite everywhere; the pelvis is the hip midpoint.
    spread : ndarray, shape (T, 15)
        3D RMS uncertainty radius of each joint, metres: ``sqrt(trace(cov))`` of the
        triangulation's linearised covariance (step 3), held like the joints through gaps,
        for ``"ransac"``, ``"ransac+rts"`` and ``"ransac+savgol"`` (for the two offline
        smoothers an upper bound: smoothing only narrows it); the filter's posterior
        covariance for ``"ransac+kalman"``.  The pelvis gets the hips' mean.
    triangulated : ndarray of bool, shape (T, 15)
        Where the joint was triangulated and kept by the gate (the pelvis: both hips).
    gated : ndarray of bool, shape (T, 15)
        Where a triangulated joint was dropped by the bone gate.
    noise : ConstantVelocityNoise
        The model noise used (or that would be used, for ``"ransac"`` and ``"ransac+savgol"``).
    method : str
    """

    joints: np.ndarray
    spread: np.ndarray
    triangulated: np.ndarray
    gated: np.ndarray
    noise: ConstantVelocityNoise
    method: str


def run_baseline(keypoints, rig: CameraRig, sigma_px, fps: float, method: str = "ransac+kalman",
                 noise: ConstantVelocityNoise | None = None, *, bone_tolerance: float | None = BONE_TOLERANCE,
                 bone_window: int = BONE_WINDOW, sigma_acc: float | None = None,
                 sigma_meas: float | None = None, outlier_rate: float = 0.05,
                 progress: Callable[[int, int], None] | None = None, lag: int = 0) -> BaselineResult:
    """The baseline (module notes) with its by-products; :func:`triangulation_baseline`
    returns just the joints.  Parameters as there, ``sigma_acc`` (m/s^2) or
    ``sigma_meas`` (m), which replace that part of :func:`default_noise` (only without
    ``noise``), ``outlier_rate``, the outlier weight of the skeleton fits' keypoint
    term, and ``progress``, told its fit's steps (:func:`tracker.bundle.bundle_adjust`) or
    frames (:func:`tracker.window_fit.window_fit`), and ``lag``, the frames each estimate of
    ``"ransac+window"`` waits for (0: causal)."""
    method = _check_method(method)
    if lag and method != "ransac+window":
        raise ValueError(f"lag: only ransac+window waits for later frames, not {method}")
    rig = _check_rig(rig)
    s = _sigma15(sigma_px)
    fps = positive(fps, "fps")
    if noise is not None and not isinstance(noise, ConstantVelocityNoise):
        raise ValueError(f"noise: expected a ConstantVelocityNoise, got {type(noise).__name__}")
    uv = np.asarray(keypoints.uv, dtype=float)
    if uv.ndim != 4 or uv.shape[2:] != (N_JOINTS, 2):
        raise ValueError(f"keypoints: expected uv of shape (C, T, {N_JOINTS}, 2), got {uv.shape}")
    if uv.shape[0] != len(rig):
        raise ValueError(f"keypoints have {uv.shape[0]} cameras, the rig has {len(rig)}")
    if uv.shape[1] < 1:
        raise ValueError("keypoints: no frames")
    conf = getattr(keypoints, "confidence", None)
    tri = triangulate(rig, uv, keypoints.visible, conf, threshold_px=detection_threshold_px(s), min_views=2)
    if noise is None:
        noise = default_noise(s, rig, fps, triangulation=tri)
        if sigma_acc is not None or sigma_meas is not None:
            noise = ConstantVelocityNoise(noise.sigma_acc if sigma_acc is None else sigma_acc,
                                          noise.sigma_meas if sigma_meas is None else sigma_meas)
    elif sigma_acc is not None or sigma_meas is not None:
        raise ValueError("give either noise or sigma_acc / sigma_meas, not both")

    pelvis, lhip, rhip = JOINT_INDEX["pelvis"], JOINT_INDEX["lhip"], JOINT_INDEX["rhip"]
    points, gated = _gated(tri.points, bone_tolerance, bone_window)
    observed = np.isfinite(points).all(axis=-1)
    missing = [JOINTS[j] for j in range(N_JOINTS) if not observed[:, j].any()]
    if missing:
        raise ValueError(f"joint(s) {', '.join(missing)} never triangulated (seen by at least two cameras "
                         "in agreement in some frame): no estimate")

    var = 3.0 * triangulation_uncertainty(rig, tri, s) ** 2       # trace of each point's covariance
    var[:, pelvis] = 0.25 * (var[:, lhip] + var[:, rhip])
    var = np.where(observed, var, np.nan)

    smoother = SMOOTHER_OF[method]
    if smoother == "none":
        joints = _hold(points, observed)
    elif smoother == "kalman":
        joints, cov = kalman(points, fps, noise, return_covariance=True)
    elif smoother == "savgol":
        joints = smooth(points, "savgol", fps, window=SAVGOL_WINDOW)
    else:
        joints = smooth(points, smoother, fps, noise)
    joints = _hip_midpoint(joints)
    if method == "ransac+window":
        from observations.keypoints import KeypointLikelihood
        from tracker.causal_skeleton import measured_lengths
        from tracker.filter.initialise import START_FRAMES
        from tracker.window_fit import window_fit

        likelihood = KeypointLikelihood(rig, s, outlier_rate)
        held = measured_lengths(keypoints, likelihood, fps, s, joints, reference_lengths(joints, START_FRAMES))
        joints = window_fit(joints, keypoints, likelihood, fps, held, lag=lag, progress=progress)
    elif method == "ransac+bundle":
        from observations.keypoints import KeypointLikelihood
        from tracker.bundle import bundle_adjust

        joints = bundle_adjust(joints, keypoints, KeypointLikelihood(rig, s, outlier_rate), fps,
                               progress=progress).joints
    if smoother == "kalman":
        tr = np.trace(cov, axis1=-2, axis2=-1)
        tr[:, pelvis] = 0.25 * (tr[:, lhip] + tr[:, rhip])
        spread = np.sqrt(tr)
    else:
        spread = np.sqrt(_hold(var, observed))
    if not np.isfinite(joints).all():                # a safeguard: every joint was observed
        raise ValueError(f"{method}: the smoother left non-finite estimates")
    spread = np.where(np.isfinite(spread), spread, 0.0)
    return BaselineResult(joints, spread, observed, gated, noise, method)


def triangulation_baseline(keypoints, rig: CameraRig, sigma_px, fps: float, method: str = "ransac+kalman",
                           noise: ConstantVelocityNoise | None = None, *,
                           bone_tolerance: float | None = BONE_TOLERANCE,
                           bone_window: int = BONE_WINDOW) -> np.ndarray:
    """3D joints from 2D detections by triangulation and smoothing (module notes).

    Parameters
    ----------
    keypoints : Keypoints2D-like
        ``uv (C, T, 15, 2)``, ``visible (C, T, 15)``, optional ``confidence`` (weights the
        refit).
    rig : CameraRig
        The ``C`` calibrated cameras, at least two.
    sigma_px : float or (15,)
        Detector noise, pixels: sets the inlier threshold and the measurement noise.
    fps : float
        Frame rate of the detections, Hz.
    method : str
        One of :data:`BASELINE_METHODS`.
    noise : ConstantVelocityNoise, optional
        Model noise of the Kalman methods; default :func:`default_noise` (with the
        triangulation).
    bone_tolerance : float or None
        The bone gate's relative tolerance; None: no gate.
    bone_window : int
        Measured lengths per bone whose median is the gate's reference.

    Returns
    -------
    ndarray, shape (T, 15, 3)
        Metres, finite in every frame; the pelvis is the hip midpoint.

    Raises
    ------
    ValueError
        An unknown method, fewer than two cameras, shapes that do not match, bad
        ``sigma_px``, ``fps`` or ``noise``, or a joint never triangulated.
    """
    return run_baseline(keypoints, rig, sigma_px, fps, method, noise, bone_tolerance=bone_tolerance,
                        bone_window=bone_window).joints


def simulated_detections(prep, scenario, seed: int = 0, max_frames: int | None = None):
    """``(truth (T, 15, 3), keypoints, rig, sigma_px (15,))`` of
    :func:`tracker.data.simulation.simulated_detections`: the tracker's detections for a seed."""
    from tracker.data.simulation import simulated_detections as simulate_scenario

    prep, keypoints, rig, noise = simulate_scenario(prep, scenario, seed, max_frames)
    return prep.positions[:keypoints.n_frames], keypoints, rig, noise.sigma_px
