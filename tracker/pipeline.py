"""Track a person from 2D detections and a calibrated rig, with nothing else.

:func:`track_detections` is the whole path a user's own detections take:

1. the skeleton, the first pose and the root are found from the detections
   (:mod:`tracker.filter.initialise`), unless given;
2. a particle filter (:class:`tracker.filter.particle.ParticleFilter`) tracks the bone directions
   with the motion prior and the root with the root model and Metropolis-Hastings moves
   against the whole-body likelihood (optionally proposed from a mixture of the model
   and the torso triangulated in each frame, :mod:`tracker.filter.root_proposal`, its density
   in the weights); a lost track is re-seeded from the detections
   (:mod:`tracker.filter.recovery`);
3. the per-frame output holds the joints, each joint's spread in the particle cloud, the
   ESS, the degenerate and re-seeded frames and the skeleton
   (:meth:`tracker.estimates.TrackEstimates.from_result` adds the root and bone
   directions of the estimate).

A ground truth (``truth``) is only passed through to the Rerun log: nothing of it reaches
the filter.
"""
from __future__ import annotations

import contextlib
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence as Seq

import numpy as np

from observations.camera import CameraRig
from observations.keypoints import KeypointLikelihood
from tracker import presets
from tracker.body import BodyModel
from tracker.data.dataset import Prepared
from tracker.data.simulation import Scenario, detector_noise, simulated_detections
from tracker.metrics import mpjpe
from tracker.filter.particle import InitialState, ParticleFilter, TrackResult
from tracker.filter.initialise import DEFAULT_HEIGHT
from tracker.filter.root import ConstantVelocityRoot

__all__ = ["TrackOutput", "track_detections", "track_prepared", "fit_root_model", "run_summary", "DEFAULT_ROOT_SIGMAS",
           "SMOOTHERS", "ROOT_PROPOSALS", "forward_backward", "reversed_in_time",
           "smooth_track", "check_smoother", "backward_seed", "rts_over", "MONOCULAR_ROOT_PROPOSAL",
           "named_root_proposal"]

#: The smoothers of :func:`track_detections` (None: the causal filter alone; those of
#: :data:`tracker.presets.CAUSAL_SMOOTHERS` causal).
SMOOTHERS = (None, *presets.SMOOTHERS)
#: The smoothers that fit the skeleton to the detections (two cameras or more, the keypoints kept).
SKELETON_FITS = ("bundle", "window")

#: Root model noise at 30 frames/s when no training recordings are given: the
#: maximum-likelihood constant-velocity residuals (metres per frame per axis, radians per
#: frame) of all the CMU and HDM05 recordings of ``../shared/data/mocap`` resampled
#: to 30 frames/s (world axes x, y up, z).
DEFAULT_ROOT_SIGMAS = (np.array([0.0022, 0.0043, 0.0026]), 0.0099)

#: The named root proposals of :func:`track_detections`: ``"laplace"``, the Laplace
#: proposal on the torso keypoints (:class:`tracker.filter.laplace.LaplaceRootProposal`,
#: its defaults); ``"laplace-all"``, the same fitted to every keypoint of the particle's
#: skeleton; ``"pnp"``, the one-camera PnP proposal
#: (:class:`tracker.filter.monocular.PnPRootProposal`, its defaults).
ROOT_PROPOSALS = ("laplace", "laplace-all", "pnp")

#: The root proposal of a one-camera track when none is named (``root_proposal="auto"``):
#: none, the root model alone.  Measured (``benchmarks/monocular.py``: cmu_131 and
#: hdm05_bk, 150 frames, seeds 0 and 1) neither the Laplace proposal on every keypoint nor
#: the PnP proposal held the depth better than the model alone, and PnP halves the speed.
MONOCULAR_ROOT_PROPOSAL = None


def named_root_proposal(name: str, rig, likelihood, root_model: ConstantVelocityRoot):
    """The root proposal called ``name`` (:data:`ROOT_PROPOSALS`) on a track's rig,
    likelihood and root model.

    Raises ``ValueError`` for an unknown name.
    """
    if name in ("laplace", "laplace-all"):
        from tracker.filter.laplace import LaplaceRootProposal

        return LaplaceRootProposal(likelihood, root_model, joints="all" if name == "laplace-all" else "torso")
    if name == "pnp":
        from tracker.filter.monocular import PnPRootProposal

        return PnPRootProposal(rig, root_model)
    raise ValueError(f"unknown root proposal {name!r}; choose from {list(ROOT_PROPOSALS)}")


@dataclass
class TrackOutput:
    """What :func:`track_detections` produced.

    Attributes
    ----------
    result : TrackResult
        The filter's per-frame record (estimates, spread, ESS, evidence, the skeleton ...);
        :meth:`tracker.estimates.TrackEstimates.from_result` makes the output files of it.
    init : InitialState
        Where the track started.
    """

    result: TrackResult
    init: InitialState

    @property
    def lengths(self) -> np.ndarray:
        """The skeleton tracked with: ``(14,)`` bone lengths in metres."""
        return self.result.lengths


@contextlib.contextmanager
def rerun_log(rrd, rig, keypoints, max_particles: int, fps: float):
    """A :class:`tracker.viz.rerun.RerunLogger` of a track's cameras and detections, closed
    (the file complete) when the block ends; ``None`` without ``rrd``.  Rerun is imported
    only when a recording is written."""
    if rrd is None:
        yield None
        return
    from tracker.viz.rerun import RerunLogger

    with RerunLogger(rrd, cameras=list(rig), max_particles=max_particles, fps=fps) as logger:
        logger.set_keypoints(keypoints.uv, keypoints.visible, getattr(keypoints, "confidence", None))
        yield logger


def log_outcome(logger, result: TrackResult) -> None:
    """What a track knows only once a frame is done, into its Rerun recording (``logger``
    may be ``None``): each frame's mean acceptance of the moves (``acceptance``, when the
    filter moved) and its ``degenerate`` and ``reseeded`` flags."""
    if logger is None:
        return
    acc = np.asarray(result.acceptance, float)
    rate = np.full(len(result.estimates), np.nan)
    if acc.ndim == 2 and acc.shape[1] and acc.shape[0] == rate.size:
        seen = np.isfinite(acc).any(axis=1)
        rate[seen] = np.nanmean(acc[seen], axis=1)
    reseeded = np.asarray(result.reseeded, bool) if np.size(result.reseeded) else np.zeros(rate.size, bool)
    for k in range(rate.size):
        if np.isfinite(rate[k]):
            logger.log_scalars(k, acceptance=rate[k])
        logger.log_flags(k, degenerate=bool(result.degenerate[k]), reseeded=bool(reseeded[k]))


def default_root_model() -> ConstantVelocityRoot:
    """The root model of :data:`DEFAULT_ROOT_SIGMAS` (for 30 frames/s), with the tracker's
    heavy tail (:data:`tracker.filter.root.TRACKING_TAIL`)."""
    from tracker.filter.root import TRACKING_TAIL

    st, sw = DEFAULT_ROOT_SIGMAS
    return ConstantVelocityRoot(st, sw, tail_weight=TRACKING_TAIL)


def track_detections(
    keypoints,
    rig,
    prior,
    *,
    likelihood,
    sigma_px,
    root_model: ConstantVelocityRoot | None = None,
    n_particles: int = 100,
    seed: int | np.random.SeedSequence = 0,
    proposal: str = "partitioned",
    moves: int = 0,
    anneal_layers: int = 0,
    lengths: np.ndarray | None = None,
    init: InitialState | None = None,
    root_weight: float = 0.0,
    root_proposal="auto",
    rrd: str | Path | None = None,
    log_particles: int = 100,
    fps: float = 30.0,
    truth: np.ndarray | None = None,
    progress: Callable[[int, int], None] | None = None,
    smooth: str | None = None,
    recover: bool = True,
    height: float | None = None,
    floor=None,
) -> TrackOutput:
    """Track the person of ``keypoints`` seen by ``rig`` (module docstring).

    Parameters
    ----------
    keypoints : Keypoints2D
    rig : CameraRig
    prior : fitted motion prior
    likelihood : KeypointLikelihood
        The observation model of the detections.
    sigma_px : float or (15,)
        Detector noise in pixels: the inlier threshold of the triangulations.
    root_model : ConstantVelocityRoot, optional
        Default: :func:`default_root_model`.
    n_particles, proposal, moves, anneal_layers
        Filter settings (:class:`tracker.filter.particle.ParticleFilter`).
    seed : int or SeedSequence
        Fixes the filter's random stream.
    lengths, init : optional
        The skeleton and the first state; found from the detections when not given
        (:func:`tracker.filter.initialise.initialise_multiview`, two cameras or more).
        A causal track (``smooth`` None, ``"window"`` or ``"window:L"``) measures them
        as a live stream must: it starts from the first frames
        (:func:`tracker.filter.initialise.initialise_causal`) and measures the skeleton
        as the frames come (:class:`tracker.causal_skeleton.CausalSkeleton`; the result's
        ``frame_lengths``); an offline one from every frame's triangulations.
        With one camera the skeleton is the default adult one at ``height``
        (:func:`tracker.filter.initialise.default_lengths`) and the first pose and root
        come from the pose-library search and PnP
        (:func:`tracker.filter.monocular.initialise_monocular`, ``velocity="ray"``).
    height : float, optional
        Standing height (metres) of a one-camera track's skeleton; default
        :data:`tracker.filter.initialise.DEFAULT_HEIGHT`.  Refused with two cameras or
        more when the skeleton is to be triangulated.
    floor : str, Floor or FloorModel, optional
        The ground plane of the rig's world frame (its text such as ``"y=0"``, an
        :class:`observations.floor.Floor`, or a :class:`observations.floor.FloorModel`
        with its own densities): the likelihood is multiplied by the ankles' height
        density above it and the trunk's tilt density from its vertical
        (:class:`observations.floor.FloorLikelihood`).  None: no floor.
    root_weight : float
        Share of root hypotheses drawn around the triangulated torso (``alpha`` of
        :class:`tracker.filter.root_proposal.DetectionRootProposal`); default 0, the root model
        alone proposes and the root moves track the root.  Measured on cmu_131 (limbs,
        100 particles, ten sweeps, seeds 0 and 1): multiview 22.3 / 22.7 mm at 0, 24.3 /
        22.8 at 0.1, 23.6 / 24.9 at 0.5; occluded 45.0 / 51.4, 48.8 / 53.9, 49.7 / 53.2.
        The model's density all but refuses hypotheses off its prediction, so the drawn
        ones are particles lost.
    root_proposal : {"auto", None, "laplace", "laplace-all", "pnp"} or a proposal object
        A named root proposal (:data:`ROOT_PROPOSALS`, :func:`named_root_proposal`), or
        one built already (``propose`` as
        :class:`tracker.filter.root_proposal.DetectionRootProposal`'s); not with
        ``root_weight``.  None: as ``root_weight`` says (with one camera a positive
        ``root_weight`` is the PnP proposal's ``alpha``).  ``"auto"`` (default):
        :data:`MONOCULAR_ROOT_PROPOSAL` with one camera, else None.
    rrd : path, optional
        Write a Rerun recording.
    truth : (T, 15, 3), optional
        Logged beside the estimate in the Rerun recording; never used by the filter.
    recover : bool
        Re-seed part of the particles from the frame's detections when the track is lost:
        its triangulated pose (:class:`tracker.filter.recovery.DetectionReseeder`), with
        one camera the pose-library search and PnP of the frame
        (:class:`tracker.filter.recovery.MonocularReseeder`).
    smooth : {None, "rts", "forward-backward", "bundle", "particles", "window"}
        Also smooth, into ``smoothed`` and ``smoothed_spread`` of the result
        (:data:`SMOOTHERS`): ``"rts"``, a Rauch-Tung-Striebel smoother over each joint of
        the filter's estimates, constant velocity, the measurement noise the median of
        the cloud's spread (:func:`tracker.baseline.smoothing.rts`);
        ``"forward-backward"``, the same filter run again on the detections in reverse
        time (its own start from the last frames, the same skeleton, its own random
        stream), the two causal estimates averaged frame by frame and that RTS-smoothed
        with the measurement noise divided by sqrt(2) (:func:`forward_backward`; twice the
        filter's time); ``"bundle"``, the forward-backward estimate refined by fitting the
        skeleton to every frame's detections at once (:func:`tracker.bundle.bundle_adjust`;
        two cameras or more); ``"particles"``, the marginal particle smoother with the
        prior's transition density (:func:`tracker.filter.smoother.smooth_marginal`);
        ``"window"``, causal, each frame's estimate refined by the skeleton fitted to the
        last frames' detections (:func:`tracker.window_fit.window_fit`; two cameras or more);
        ``"window:L"``, the same waiting ``L`` frames for each estimate.
    """
    from tracker.filter.initialise import detection_threshold_px, initialise_causal, initialise_multiview
    from tracker.filter.root_proposal import DetectionRootProposal

    if keypoints.n_cameras != len(rig):
        raise ValueError(f"keypoints have {keypoints.n_cameras} cameras, the rig has {len(rig)}")
    check_smoother(smooth, len(rig))
    from priors.base import check_frame_rate

    check_frame_rate(prior, fps)
    if floor is not None:
        from observations.floor import FloorModel

        likelihood = FloorModel.of(floor).wrap(likelihood)
    root_model = default_root_model() if root_model is None else root_model
    monocular = len(rig) < 2
    if height is not None and not monocular and lengths is None:
        raise ValueError("--height sets the skeleton of a one-camera track; with two cameras or more the "
                         "skeleton is measured from the triangulated detections")
    skeleton = None
    if lengths is None or init is None:
        if monocular:
            from tracker.filter.initialise import default_lengths
            from tracker.filter.monocular import initialise_monocular

            lengths = default_lengths(DEFAULT_HEIGHT if height is None else height) if lengths is None else lengths
            if init is None:
                init = initialise_monocular(keypoints, rig, lengths, velocity="ray").state
        else:
            causal = presets.smoother_lag(smooth)[0] in (None, *presets.CAUSAL_SMOOTHERS)
            start = (initialise_causal(keypoints, rig, sigma_px) if causal else
                     initialise_multiview(keypoints, rig, sigma_px))
            if causal and lengths is None:
                from tracker.causal_skeleton import CausalSkeleton

                skeleton = CausalSkeleton(likelihood, fps, sigma_px, start.lengths)
            lengths = start.lengths if lengths is None else lengths
            init = start.state if init is None else init
    threshold = detection_threshold_px(np.broadcast_to(np.asarray(sigma_px, float), (15,)))
    if root_proposal == "auto":
        root_proposal = MONOCULAR_ROOT_PROPOSAL if monocular and root_weight == 0 else None
    if root_proposal is not None and root_weight > 0:
        raise ValueError("root_weight (the torso-triangulation proposal) and root_proposal do not combine")
    if root_proposal is not None and not isinstance(root_proposal, str):
        proposer = root_proposal
    elif root_proposal is not None:
        proposer = named_root_proposal(root_proposal, rig, likelihood, root_model)
    elif root_weight > 0 and monocular:
        from tracker.filter.monocular import PnPRootProposal

        proposer = PnPRootProposal(rig, root_model, weight=root_weight)
    else:
        proposer = (DetectionRootProposal(rig, root_model, weight=root_weight, threshold_px=threshold)
                    if root_weight > 0 else None)
    reseeder = None
    if recover:
        from tracker.filter.recovery import DetectionReseeder, MonocularReseeder

        lost_px = max(25.0, 5.0 * float(np.mean(sigma_px)))
        reseeder = (MonocularReseeder(rig, lengths, threshold_px=lost_px) if monocular
                    else DetectionReseeder(rig, lengths, threshold_px=lost_px, inlier_px=threshold))
    pf = ParticleFilter(prior, likelihood, BodyModel(lengths), n_particles, anneal_layers=anneal_layers,
                        root_model=root_model, proposal=proposal, moves=moves, root_proposal=proposer,
                        reseeder=reseeder)
    seq = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    both = smooth in presets.BACKWARD_SMOOTHERS
    forward_progress = progress if progress is None or not both else (lambda k, n: progress(k, 2 * n))
    with rerun_log(rrd, rig, keypoints, log_particles, fps) as logger:
        res = pf.run(keypoints, init, np.random.default_rng(seq), log=logger, truth=truth,
                     progress=forward_progress, keep_history=smooth == "particles", skeleton=skeleton)
        log_outcome(logger, res)
    back = None
    if both:
        back = track_detections(
            reversed_in_time(keypoints), rig, prior, likelihood=likelihood, sigma_px=sigma_px, root_model=root_model,
            n_particles=n_particles, seed=backward_seed(seq), proposal=proposal, moves=moves,
            anneal_layers=anneal_layers, lengths=lengths, root_weight=root_weight, root_proposal=root_proposal,
            fps=fps, recover=recover, height=height,
            progress=None if progress is None else (lambda k, n: progress(n + k, 2 * n))).result
    smooth_track(res, smooth, fps, prior, root_model, back, keypoints=keypoints, likelihood=likelihood,
                 show_progress=progress is not None)
    return TrackOutput(res, init)


def check_smoother(smooth: str | None, n_cameras: int, where: str = "") -> None:
    """Refuse an unknown ``smooth`` (:data:`SMOOTHERS`), and the skeleton fits (``"bundle"``,
    ``"window"``) with fewer than two cameras (``where`` names what has them, for the message)."""
    presets.check_smooth(smooth)
    if presets.smoother_lag(smooth)[0] in SKELETON_FITS and n_cameras < 2:
        raise ValueError(f"--smooth {smooth} fits the skeleton to the detections of two cameras or more; "
                         f"{where or 'the rig'} has {n_cameras}: use --smooth forward-backward")


def backward_seed(seq: np.random.SeedSequence) -> np.random.SeedSequence:
    """The random stream of a forward-backward smoother's backward run: a child of
    ``seq`` that nothing else draws from, made without spawning so that the same seed
    always gives the same track."""
    return np.random.SeedSequence(seq.entropy, spawn_key=(*seq.spawn_key, 1 << 30))


def smooth_track(res: TrackResult, smooth: str | None, fps: float, prior, root_model,
                 backward: TrackResult | None = None, keypoints=None, likelihood=None,
                 show_progress: bool = False) -> None:
    """Fill ``res.smoothed`` and ``res.smoothed_spread`` by the offline smoother
    ``smooth`` (:data:`SMOOTHERS`, the ``smooth`` of :func:`track_detections`; None:
    nothing): ``"particles"`` needs ``res.history`` (and drops it after),
    ``"forward-backward"`` the ``backward`` track of the same frames in reverse time, and
    ``"bundle"`` that, the ``keypoints`` tracked and their ``likelihood`` too (with
    ``show_progress`` its steps drawn on stderr); ``"window"``, causal, the ``keypoints``
    and ``likelihood`` (:func:`tracker.window_fit.window_fit` of the filter's track, the
    bones at each frame's ``res.frame_lengths``; the spread the filter's), ``"window:L"``
    the same with a lag of ``L`` frames."""
    if smooth == "particles":
        from tracker.filter.smoother import smooth_marginal

        res.smoothed, res.smoothed_spread, _ = smooth_marginal(prior, root_model, res.history)
        res.history = None                 # the particles of every frame: large, and used
    elif smooth == "rts":
        res.smoothed, res.smoothed_spread = rts_over(res.estimates, res.spread, fps), res.spread
    elif smooth in presets.BACKWARD_SMOOTHERS:
        res.smoothed, res.smoothed_spread = forward_backward(res, backward, fps)
    name, lag = presets.smoother_lag(smooth)
    if name in SKELETON_FITS and (keypoints is None or likelihood is None):
        raise ValueError(f"smooth={smooth!r} needs the keypoints tracked and their likelihood")
    if name == "window":
        from tracker.window_fit import window_fit

        held = res.lengths if res.frame_lengths is None else res.frame_lengths
        res.smoothed = window_fit(res.estimates, keypoints, likelihood, fps, held, lag=lag)
        res.smoothed_spread = res.spread
    if smooth == "bundle":
        from tracker.bundle import bundle_adjust

        from tracker.progress import progress_bar

        bar = progress_bar("fitting the skeleton to every frame", "step") if show_progress else None
        res.smoothed = bundle_adjust(res.smoothed, keypoints, likelihood, fps, lengths=res.lengths,
                                     progress=bar).joints


def rts_over(estimates: np.ndarray, spread: np.ndarray, fps: float, n_tracks: int = 1) -> np.ndarray:
    """A constant-velocity RTS smoother over each joint of ``estimates (T, 15, 3)``, the
    mean of ``n_tracks`` tracks: the acceleration noise of motion capture at ``fps``
    (:func:`tracker.baseline.triangulation.mocap_sigma_acc`), the measurement noise the
    median of one track's cloud ``spread`` (at least 1 mm) over ``sqrt(n_tracks)``."""
    from tracker.baseline.smoothing import ConstantVelocityNoise, rts
    from tracker.baseline.triangulation import mocap_sigma_acc

    noise = ConstantVelocityNoise(mocap_sigma_acc(fps), float(max(np.median(spread), 1e-3)) / np.sqrt(n_tracks))
    return rts(estimates, fps, noise)


def reversed_in_time(keypoints):
    """``keypoints`` with their frames in reverse order (the same type and cameras)."""
    conf = getattr(keypoints, "confidence", None)
    return type(keypoints)(keypoints.uv[:, ::-1], keypoints.visible[:, ::-1], None if conf is None else conf[:, ::-1])


def forward_backward(forward: TrackResult, backward: TrackResult, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """The offline estimate from a causal track and the track of the same detections in
    reverse time (``backward``, its frames last first): their mean frame by frame, which
    cancels most of each filter's lag (the forward one trails the motion, the backward
    one leads it), then a constant-velocity RTS smoother over each joint with the
    measurement noise of a mean of two (the median spread of the clouds over sqrt(2)).
    A heuristic two-filter smoother: the mean is not the product of the two filters'
    densities (the backward filter's prior runs the motion backwards), but it uses the
    frames after each frame as a particle smoother would, without its degeneracy.

    Returns
    -------
    joints : ndarray, shape (T, 15, 3)
    spread : ndarray, shape (T, 15)
        ``sqrt(s_f^2 + s_b^2) / 2``, the spread of the mean of two independent estimates.
    """
    if backward.estimates.shape != forward.estimates.shape:
        raise ValueError(f"forward and backward tracks differ in shape: {forward.estimates.shape} vs "
                         f"{backward.estimates.shape}")
    back, back_spread = backward.estimates[::-1], backward.spread[::-1]
    mean = 0.5 * (forward.estimates + back)
    spread = 0.5 * np.sqrt(forward.spread ** 2 + back_spread ** 2)
    return rts_over(mean, forward.spread, fps, n_tracks=2), spread


# -- one recording through simulated (or given) detections, scored against it ------------
def fit_root_model(prepared: Seq[Prepared]) -> ConstantVelocityRoot:
    """Root noise fitted on training recordings (at their working rate), with the
    tracker's heavy tail (:data:`tracker.filter.root.TRACKING_TAIL`)."""
    from tracker.filter.root import TRACKING_TAIL

    return ConstantVelocityRoot(tail_weight=TRACKING_TAIL).fit((p.rotation, p.translation) for p in prepared)


def track_prepared(
    prep: Prepared,
    prior,
    scenario: Scenario,
    n_particles: int,
    seed: int = 0,
    oracle_root: bool = False,
    root_model: ConstantVelocityRoot | None = None,
    anneal_layers: int = 0,
    max_frames: int | None = None,
    rig: CameraRig | None = None,
    keypoints=None,
    rrd: str | Path | None = None,
    log_particles: int = 100,
    init_noise: float = 0.0,
    progress: Callable[[int, int], None] | None = None,
    proposal: str = "bootstrap",
    moves: int = 0,
    root_weight: float = 0.0,
    smooth: str | None = None,
    root_proposal="auto",
    height: float | None = None,
    lengths: np.ndarray | None = None,
    floor=None,
) -> tuple[TrackResult, dict]:
    """Track one prepared recording against simulated (or given) keypoints.

    Without ``oracle_root`` the recording is the ground truth only: the detections are
    simulated from it (or given), and the skeleton, the first pose and the root are
    found from the detections and tracked (:func:`tracker.pipeline.track_detections`);
    the recording scores the estimate.  With ``oracle_root`` (the prior-only ablation)
    the true bone lengths, first pose and root of every frame are handed to the filter.
    ``root_proposal`` is :func:`track_detections`' (unused with ``oracle_root``).

    Returns
    -------
    result : TrackResult
    summary : dict
        ``mpjpe_mm``, ``mpjpe_root_aligned_mm``, ``ess_mean``, ``ess_min``, ``fps``,
        ``n_resamples``, ``degenerate_frames``, ``log_evidence``, ``frames``,
        ``oracle_root``, and with ``moves`` the mean ``move_acceptance``.
    """
    t = prep.positions.shape[0] if max_frames is None else min(max_frames, prep.positions.shape[0])
    if t < 2:
        raise ValueError(f"{prep.name}: a sequence to track needs at least 2 frames, got {t}")
    _, pf_seq = np.random.SeedSequence(seed).spawn(2)
    noise = detector_noise(scenario)
    if keypoints is None:
        prep, keypoints, rig, noise = simulated_detections(prep, scenario, seed, t)
        likelihood = KeypointLikelihood.from_noise(rig, noise)
    else:
        if keypoints.n_cameras != len(rig):
            raise ValueError(f"keypoints have {keypoints.n_cameras} cameras, the rig has {len(rig)}")
        if keypoints.n_frames < t:
            raise ValueError(f"keypoints have {keypoints.n_frames} frames, the recording {t}")
        if keypoints.n_frames > t:
            conf = getattr(keypoints, "confidence", None)
            keypoints = type(keypoints)(keypoints.uv[:, :t], keypoints.visible[:, :t],
                                        None if conf is None else conf[:, :t])
        likelihood = KeypointLikelihood(rig, noise.sigma_px, max(scenario.outlier_rate, 0.01))
    truth = prep.positions[:t]
    if oracle_root:
        res = _track_oracle(prep, t, prior, likelihood, keypoints, rig, n_particles, anneal_layers, proposal,
                            moves, pf_seq, rrd, log_particles, init_noise, truth, progress)
    else:
        out = track_detections(keypoints, rig, prior, likelihood=likelihood, sigma_px=noise.sigma_px,
                               root_model=root_model, n_particles=n_particles, seed=pf_seq, proposal=proposal,
                               moves=moves, anneal_layers=anneal_layers, root_weight=root_weight,
                               root_proposal=root_proposal, rrd=rrd,
                               log_particles=log_particles, fps=prep.fps, truth=truth, progress=progress,
                               smooth=smooth, height=height, lengths=lengths, floor=floor)
        res = out.result
    return res, run_summary(res, truth, oracle_root, moves)


def run_summary(res: TrackResult, truth: np.ndarray | None, oracle_root: bool, moves: int) -> dict:
    """``frames``, ``oracle_root``, ``mpjpe_mm`` and ``mpjpe_root_aligned_mm`` (with a
    truth), ``ess_mean``, ``ess_min``, ``fps``, ``n_resamples``, ``degenerate_frames``,
    ``log_evidence``, and with ``moves`` the mean ``move_acceptance`` of a run."""
    summary = {"frames": int(len(res.estimates)), "oracle_root": bool(oracle_root)}
    if truth is not None:
        summary["mpjpe_mm"] = mpjpe(res.estimates, truth)
        summary["mpjpe_root_aligned_mm"] = mpjpe(res.estimates, truth, root_aligned=True)
    summary.update({
        "ess_mean": float(np.mean(res.ess)),
        "ess_min": float(np.min(res.ess)),
        "fps": res.fps,
        "n_resamples": int(res.n_resamples),
        "degenerate_frames": int(np.sum(res.degenerate)),
        "log_evidence": float(np.sum(res.log_evidence)),
    })
    if moves:
        summary["move_acceptance"] = float(np.nanmean(res.acceptance))
    if res.smoothed is not None and truth is not None:
        summary["smoothed_mpjpe_mm"] = mpjpe(res.smoothed, truth)
        summary["smoothed_mpjpe_root_aligned_mm"] = mpjpe(res.smoothed, truth, root_aligned=True)
    return summary


def _track_oracle(prep, t, prior, likelihood, keypoints, rig, n_particles, anneal_layers, proposal, moves,
                  pf_seq, rrd, log_particles, init_noise, truth, progress) -> TrackResult:
    """The prior-only ablation: true skeleton, first pose and root every frame."""
    pf = ParticleFilter(prior, likelihood, BodyModel(prep.lengths), n_particles,
                        anneal_layers=anneal_layers, proposal=proposal, moves=moves)
    init = InitialState.from_decomposition(prep.rotation, prep.translation, prep.directions, 0)
    with rerun_log(rrd, rig, keypoints, log_particles, prep.fps) as logger:
        res = pf.run(keypoints, init, np.random.default_rng(pf_seq), log=logger, init_noise=init_noise,
                     root_truth=(prep.rotation[:t], prep.translation[:t]), truth=truth, progress=progress)
        log_outcome(logger, res)
        return res
