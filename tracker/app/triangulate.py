"""``kinetrack triangulate``: the classical baseline from the command line.

    kinetrack triangulate --keypoints DETS --rig RIG [--smooth none|kalman|window[:LAG]|rts|savgol|bundle]
                          [--noise-px 5] [--fps 30] --estimates OUT.npz|.csv
                          [--truth SEQ] [--frames N]

Triangulates the detections of every frame robustly and smooths each joint's track
(:mod:`tracker.baseline.triangulation`; ``--smooth none`` is the method ``"ransac"``, ``kalman``
``"ransac+kalman"`` and so on; default ``rts``).  ``bundle`` refines the RTS track by
fitting the skeleton to every frame's detections at once (:func:`tracker.bundle.bundle_adjust`,
outlier weight 0.05): the most accurate for a recorded file, a second or two more per
150 frames.  ``window`` refines the Kalman track frame by frame by fitting the skeleton
to the last frames' detections (:func:`tracker.window_fit.window_fit`): the most accurate
causal method, at about 70 frames a second; ``window:LAG`` gives each frame's estimate
``LAG`` frames late, fitted with the frames after it (a latency, and most of ``bundle``'s
accuracy).

* ``--keypoints``: read with :func:`observations.detections.load_detections` (a
  :class:`~observations.keypoints.Keypoints2D` ``.npz``, a COCO JSON file, a folder of
  per-camera COCO or OpenPose sources), the cameras matched to the rig's names; where that
  module is absent, a ``Keypoints2D`` ``.npz`` only.
* ``--rig``: :meth:`observations.camera.CameraRig.load` (kinetrack JSON, Anipose TOML,
  OpenCV YAML/XML), at least two cameras.
* ``--noise-px``: mean per-axis detector noise, pixels, spread over the joints in COCO's
  proportions as ``kinetrack track`` does (:func:`tracker.data.simulation.detector_noise`); it
  sets the inlier threshold and the default measurement noise.
* ``--sigma-acc`` (m/s^2) and ``--sigma-meas`` (mm) override the model noise of the
  Kalman smoothers (defaults: :func:`tracker.baseline.triangulation.default_noise`).
* ``--estimates``: a :class:`tracker.estimates.TrackEstimates` (``.npz``, or ``.csv``).
  ``joints`` are the baseline's; ``spread`` the per-joint 3D uncertainty radius (the
  triangulation's linearised one, held through gaps; the filter's posterior for
  ``kalman``; see :class:`tracker.baseline.triangulation.BaselineResult`); root pose and bone directions
  from :func:`tracker.body.decompose` of the joints, ``lengths`` the median bone lengths;
  ``ess`` is 0 (no particles), ``degenerate`` marks frames where no joint was
  triangulated (the estimate there is all held or predicted), ``reseeded`` is False.
* ``--truth``: a recording (:func:`tracker.data.io.load_sequence`, at ``--fps`` through
  :func:`tracker.data.dataset.prepare`, in the rig's world frame): prints the MPJPE over the
  frames both have.

Every argument is checked before any work (missing files, a bad ``--smooth``, an
output that cannot be written).  The ``kinetrack`` entry point registers the command
with :func:`add_parser`; :func:`run` returns the exit status and raises ``ValueError`` /
``FileNotFoundError`` for the entry point to report.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

__all__ = ["SMOOTH_CHOICES", "DEFAULT_SMOOTH", "add_parser", "run", "smooth_method"]

#: ``--smooth`` values and the baseline method of each.
SMOOTH_CHOICES = {"none": "ransac", "kalman": "ransac+kalman", "window": "ransac+window", "rts": "ransac+rts",
                  "savgol": "ransac+savgol", "bundle": "ransac+bundle"}
DEFAULT_SMOOTH = "rts"


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``triangulate`` on an ``argparse`` sub-parser set; returns its parser."""
    from tracker.argtypes import checked
    from tracker.baseline.triangulation import BONE_TOLERANCE

    p = subparsers.add_parser(
        "triangulate", help="the classical baseline: robust triangulation and smoothing of 2D detections",
        description="The classical baseline from the command line: robust per-frame triangulation "
                    "of 2D detections, then a per-joint smoother (tracker.baseline.triangulation).")
    p.add_argument("--keypoints", required=True,
                   help="detections: Keypoints2D .npz, COCO JSON, or a folder of per-camera COCO/OpenPose files")
    p.add_argument("--rig", required=True, help="camera rig (.json, .toml, .yaml, .xml), at least two cameras")
    p.add_argument("--smooth", type=checked(_smooth_choice, "--smooth"), default=DEFAULT_SMOOTH,
                   metavar="{" + ",".join(SMOOTH_CHOICES) + ",window:LAG}",
                   help="none (per-frame RANSAC, gaps held), kalman (causal), window (kalman, then the "
                        "skeleton fitted to the last frames' detections as each comes; causal; window:LAG each "
                        "estimate waiting LAG frames for the frames after it), rts (offline), "
                        "savgol (offline), bundle (rts, then the skeleton fitted to every frame's detections; "
                        f"offline); default {DEFAULT_SMOOTH}")
    p.add_argument("--noise-px", type=float, default=5.0, help="mean detector noise, pixels (default 5)")
    p.add_argument("--fps", type=float, default=30.0, help="frame rate of the detections (default 30)")
    p.add_argument("--sigma-acc", type=float, default=None,
                   help="white acceleration of the Kalman model, m/s^2 (default: fitted on motion capture "
                        "at --fps, tracker.baseline.triangulation.MOCAP_SIGMA_ACC)")
    p.add_argument("--sigma-meas", type=float, default=None,
                   help="measurement noise of the Kalman model, mm per axis (default: the triangulations' "
                        "median linearised uncertainty)")
    p.add_argument("--bone-tolerance", type=float, default=BONE_TOLERANCE,
                   help="drop a joint whose bones all differ from their reference length by more than this "
                        f"fraction (default {BONE_TOLERANCE}; 0: no gate)")
    p.add_argument("--estimates", required=True, help="output: TrackEstimates .npz or .csv")
    p.add_argument("--truth", default=None, help="a recording of the same motion, to print the MPJPE")
    p.add_argument("--seq-fps", type=float, default=None, help="frame rate of an AMC --truth without an index")
    p.add_argument("--frames", type=int, default=None, help="only the first N frames")
    p.set_defaults(func=run)
    return p


def _positive(value, option: str) -> None:
    """A given option is a positive number (an option left out is None)."""
    from tracker.baseline.smoothing import positive

    if value is not None:
        positive(value, option)


def smooth_method(text: str) -> tuple[str, int]:
    """A ``--smooth`` value as the baseline method and lag: ``("ransac+window", 2)`` of
    ``window:2``; a ``ValueError`` naming the choices for any other text."""
    from tracker.presets import check_smooth, smoother_lag

    name, lag = smoother_lag(text)
    if name not in SMOOTH_CHOICES or (":" in text and name != "window"):
        raise ValueError(f"--smooth: expected one of {', '.join(SMOOTH_CHOICES)} or window:LAG, got {text!r}")
    if ":" in text:
        check_smooth(text)
    return SMOOTH_CHOICES[name], lag


def _smooth_choice(text: str) -> str:
    smooth_method(text)
    return text


def _check_args(args) -> Path:
    """Everything that can be checked before reading a file; returns the output path."""
    from tracker.paths import check_writable

    smooth_method(args.smooth)
    _positive(args.noise_px, "--noise-px")
    _positive(args.fps, "--fps")
    _positive(args.sigma_acc, "--sigma-acc")
    _positive(args.sigma_meas, "--sigma-meas")
    _positive(args.seq_fps, "--seq-fps")
    tol = args.bone_tolerance
    if tol is None or not (np.isfinite(tol) and tol >= 0):
        raise ValueError(f"--bone-tolerance: expected a number >= 0 (0: no gate), got {tol}")
    if args.frames is not None and args.frames < 1:
        raise ValueError(f"--frames: expected at least 1, got {args.frames}")
    out = Path(args.estimates)
    if out.suffix.lower() not in (".npz", ".csv"):
        raise ValueError(f"--estimates: {out}: expected a .npz or .csv file name")
    for option, path in (("--keypoints", args.keypoints), ("--rig", args.rig), ("--truth", args.truth)):
        if path is not None and not Path(path).exists():
            raise FileNotFoundError(f"{option}: {path}: no such file or directory")
    return check_writable(out, "--estimates")


def _load_keypoints(path: str, rig):
    try:
        from observations.detections import load_detections
    except ModuleNotFoundError as exc:
        if exc.name != "observations.detections":
            raise
        from observations.keypoints import Keypoints2D

        if Path(path).suffix.lower() != ".npz":
            raise ValueError(f"--keypoints: {path}: only Keypoints2D .npz files can be read here "
                             "(observations.detections is not installed)") from None
        kp = Keypoints2D.load(path)
    else:
        kp = load_detections(path, camera_names=rig.names)
    if kp.n_cameras != len(rig):
        raise ValueError(f"--keypoints: {path} has {kp.n_cameras} cameras, --rig {len(rig)}")
    if kp.n_joints != 15:
        raise ValueError(f"--keypoints: {path} has {kp.n_joints} joints per camera, expected 15")
    return kp


def run(args) -> int:
    """Run ``kinetrack triangulate`` with parsed ``args``; 0 on success.

    Raises
    ------
    ValueError, FileNotFoundError
        Bad arguments (naming the option) or inputs, before any work where they can be
        seen from the arguments.
    """
    out = _check_args(args)

    from observations.camera import CameraRig
    from observations.keypoints import Keypoints2D
    from tracker.app.console import progress_bar
    from tracker import body
    from tracker.baseline.triangulation import run_baseline
    from tracker.estimates import TrackEstimates
    from tracker.data.simulation import Scenario, detector_noise

    rig = CameraRig.load(args.rig)
    if len(rig) < 2:
        raise ValueError(f"--rig: {args.rig} has {len(rig)} camera; triangulation needs at least two")
    truth = None
    if args.truth is not None:
        from tracker.data.dataset import prepare
        from tracker.data.io import load_sequence

        truth = prepare(load_sequence(args.truth, fps=args.seq_fps), args.fps).positions
    kp = _load_keypoints(args.keypoints, rig)
    if args.frames is not None and args.frames < kp.n_frames:
        conf = kp.confidence
        kp = Keypoints2D(kp.uv[:, :args.frames], kp.visible[:, :args.frames],
                         None if conf is None else conf[:, :args.frames], kp.settings, kp.camera_names)
    method, lag = smooth_method(args.smooth)
    sigma_px = detector_noise(Scenario("cli", len(rig), args.noise_px)).sigma_px
    bar = (progress_bar("fitting the skeleton to every frame", "step") if method == "ransac+bundle" else
           progress_bar("fitting the skeleton to the last frames", "frame") if method == "ransac+window" else None)
    res = run_baseline(kp, rig, sigma_px, args.fps, method, bone_tolerance=args.bone_tolerance or None,
                       sigma_acc=args.sigma_acc,
                       sigma_meas=None if args.sigma_meas is None else args.sigma_meas / 1000.0, progress=bar,
                       lag=lag)

    joints = body.recentre_pelvis(res.joints)
    dec = body.decompose(joints, "the baseline's joints")
    T = joints.shape[0]
    meta = {"source": "kinetrack triangulate", "method": method, "lag": lag, "keypoints": str(args.keypoints),
            "rig": str(args.rig), "noise_px": float(args.noise_px),
            "sigma_acc": res.noise.sigma_acc, "sigma_meas": res.noise.sigma_meas,
            "bone_tolerance": float(args.bone_tolerance),
            "triangulated_fraction": float(res.triangulated.mean()),
            "gated_fraction": float(res.gated.mean()),
            "spread": "3D RMS radius of the triangulation's linearised uncertainty (kalman: the filter's)",
            "ess": "0: no particles"}
    est = TrackEstimates(joints, res.spread, dec.rotation, dec.translation, dec.directions,
                         np.zeros(T), ~res.triangulated.any(axis=1), np.zeros(T, bool), args.fps,
                         body.subject_lengths(dec.lengths), meta)
    est.save(out)
    print(f"{T} frames, {len(rig)} cameras, {method}: {res.triangulated.mean():.1%} of the joints "
          f"triangulated ({res.gated.mean():.1%} dropped by the bone gate)")
    if method in ("ransac+kalman", "ransac+rts"):
        print(f"  model noise: sigma_acc {res.noise.sigma_acc:.2f} m/s^2, "
              f"sigma_meas {res.noise.sigma_meas * 1000:.1f} mm")
    if truth is not None:
        from tracker.metrics import mpjpe

        n = min(T, truth.shape[0])
        note = "" if truth.shape[0] == T else f" (the estimates have {T} frames, the recording {truth.shape[0]})"
        print(f"  MPJPE {mpjpe(joints[:n], truth[:n]):.1f} mm "
              f"(root-aligned {mpjpe(joints[:n], truth[:n], root_aligned=True):.1f} mm) over {n} frames{note}")
    print(f"wrote {out}")
    return 0
