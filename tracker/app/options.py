"""Option groups of the ``kinetrack`` command line.

Each group is a small frozen dataclass whose fields are command-line options: a field
declares its option once (:func:`option`: flags, type, help), :meth:`OptionGroup.add_to`
puts the group's options on a command's parser (all of them, or those named, with the
command's own defaults), and :meth:`OptionGroup.from_args` builds the group from the
parsed namespace, checking what argparse cannot.

=================  ======================================================================
group              options
=================  ======================================================================
FitOptions         --data, --fps, --subsample, --max-components, --covariance, --seed,
                   --reg-covar: the recordings and how priors are fitted on them
PriorOptions       --prior, --priors, --pretrained, --tail, --inflation, --momentum-reset
SubjectOptions     --subjects, --train, --test
FilterOptions      --preset, --particles, --proposal, --moves, --anneal, --smooth,
                   --oracle-root: the particle filter (:mod:`tracker.presets`)
DetectionOptions   --keypoints, --rig, --rig-scale, --truth, --cameras, --noise-px,
                   --dropout, --outlier-rate, --swap-rate, --height, --skeleton, --floor,
                   --scenario, --scenarios
RecordingOptions   --seq-fps, --frames
OutputOptions      --out (a folder), --out (a model file), --rrd, --log-particles,
                   --estimates, --bvh, --trc, --json
GridOptions        the cells of ``compare``: --particles (a list), --seeds, --first-seed,
                   --max-test, --validate, --max-validate, --tune-inflation,
                   --tune-particles, --tune-seeds, --baselines
SchedulerOptions   --jobs, --scheduler
=================  ======================================================================

A field's name is its option's ``dest``, so a group built from a namespace has the
namespace's attribute names; no two groups share one (``--particles`` is the filter's
``n_particles``, a count, and the grid's ``particles``, a list of counts).  Options with
a preset's value default to ``None`` (not given): :meth:`FilterOptions.resolve` applies
those given over the preset (:func:`tracker.presets.resolve`).
"""
from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass, field
from typing import Any, ClassVar, Sequence, TypeVar

from tracker import presets
from tracker.argtypes import checked, floor, integer, integers, real, reals
from tracker.body import PERSON_HEIGHT_M

__all__ = ["REQUIRED", "Option", "option", "OptionGroup", "FitOptions", "PriorOptions", "SubjectOptions",
           "FilterOptions", "DetectionOptions", "RecordingOptions", "OutputOptions", "GridOptions",
           "SchedulerOptions", "GROUPS", "name_list", "baselines", "momentum_reset"]

G = TypeVar("G", bound="OptionGroup")


class _Required:
    """The default of an option a command requires (:data:`REQUIRED`)."""

    def __repr__(self) -> str:
        return "REQUIRED"


#: Passed to :meth:`OptionGroup.add_to` as an option's default: the command requires it.
REQUIRED = _Required()


@dataclass(frozen=True)
class Option:
    """One command-line option, as a group's field declares it.

    Parameters
    ----------
    flags : tuple of str
        Its flags, e.g. ``("--particles",)``.
    help : str
        What it is, without its default.
    kwargs : dict
        Further ``argparse`` keywords (``type``, ``choices``, ``nargs``, ``action``).
    shown : str or bool or None
        How the help names the default: ``None`` names the value itself (and nothing
        when it is ``None``), a text names a default of ``None`` in words ("the
        preset's"), ``False`` never names it (the help does).
    """

    flags: tuple[str, ...]
    help: str
    kwargs: dict
    shown: str | bool | None = None

    def help_text(self, default: Any) -> str:
        """The help with the default a command gives it (none for a required option)."""
        if default is REQUIRED or self.shown is False or self.kwargs.get("action") == "store_true":
            return self.help
        if default is None:
            return self.help if self.shown is None else f"{self.help} (default: {self.shown})"
        return f"{self.help} (default {_shown(default)})"


def _shown(value: Any) -> str:
    if isinstance(value, (list, tuple)):
        return ",".join(_shown(v) for v in value) if value else "none"
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def option(*flags: str, help: str, default: Any = None, shown: str | bool | None = None, **kwargs: Any) -> Any:
    """A dataclass field that is a command-line option (:class:`Option`).

    Parameters
    ----------
    *flags : str
        The option's flags.
    help : str
        What it is (the default is added by :meth:`Option.help_text`).
    default : object
        Its default; a tuple becomes a list on the namespace.
    shown : str or bool or None
        As :class:`Option`.
    **kwargs
        Further ``argparse`` keywords.
    """
    return field(default=default, metadata={"option": Option(tuple(flags), help, kwargs, shown)})


class OptionGroup:
    """A group of options: declared once by its fields, added to a command's parser by
    :meth:`add_to`, built from the parsed namespace by :meth:`from_args`."""

    #: The heading of the group in a command's ``--help``.
    TITLE: ClassVar[str] = "options"

    @classmethod
    def options(cls) -> dict[str, Option]:
        """The group's options by ``dest`` (its field names), in declaration order."""
        return {f.name: f.metadata["option"] for f in dataclasses.fields(cls) if "option" in f.metadata}

    @classmethod
    def add_to(cls, parser: argparse.ArgumentParser, *names: str, **defaults: Any) -> argparse._ArgumentGroup:
        """Add the group's options to ``parser`` under the group's heading.

        Parameters
        ----------
        parser : argparse.ArgumentParser
            A command's parser.
        *names : str
            The options to add, by ``dest`` (default: every option of the group).
        **defaults
            The command's own default of an option, by ``dest``; :data:`REQUIRED` makes
            the command require it.

        Returns
        -------
        argparse._ArgumentGroup
            The heading the options were added under.
        """
        known = cls.options()
        unknown = sorted((set(names) | set(defaults)) - set(known))
        if unknown:
            raise ValueError(f"{cls.__name__}: no option {', '.join(unknown)}")
        if names and set(defaults) - set(names):
            raise ValueError(f"{cls.__name__}: a default for an option not added: "
                             f"{', '.join(sorted(set(defaults) - set(names)))}")
        fields = {f.name: f for f in dataclasses.fields(cls)}
        group = parser.add_argument_group(cls.TITLE)
        for name in names or known:
            opt = known[name]
            default = defaults.get(name, fields[name].default)
            kwargs = dict(opt.kwargs, dest=name, help=opt.help_text(default))
            if default is REQUIRED:
                kwargs["required"] = True
            elif opt.kwargs.get("action") != "store_true":
                kwargs["default"] = list(default) if isinstance(default, tuple) else default
            group.add_argument(*opt.flags, **kwargs)
        return group

    @classmethod
    def from_args(cls: type[G], args: argparse.Namespace) -> G:
        """The group from a parsed namespace; an option the command does not have keeps
        the field's default.

        Raises
        ------
        ValueError
            A value argparse cannot check (naming the option).
        """
        values = {}
        for f in dataclasses.fields(cls):
            value = getattr(args, f.name, f.default)
            values[f.name] = list(value) if isinstance(value, tuple) else value
        return cls(**values)

    def as_dict(self) -> dict[str, Any]:
        """The group's values by ``dest``."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}


# -- option types --------------------------------------------------------------------
def name_list(text: str) -> list[str]:
    """A comma list of names (empty items dropped)."""
    return [x for x in text.split(",") if x]


#: ``--smooth``: a smoother of :data:`tracker.presets.SMOOTHERS` or ``window:LAG``.
smoother = checked(presets.check_smooth, "--smooth")


def baselines(text: str) -> list[str]:
    """``--baselines``: ``triangulation`` (every method) or a comma list of the methods
    of :data:`tracker.baseline.triangulation.BASELINE_METHODS`."""
    from tracker.baseline.triangulation import BASELINE_METHODS

    chosen = name_list(text)
    if chosen == ["triangulation"]:
        return list(BASELINE_METHODS)
    bad = [x for x in chosen if x not in BASELINE_METHODS]
    if bad:
        raise argparse.ArgumentTypeError(f"unknown baseline(s) {bad}; choose 'triangulation' or from "
                                         f"{list(BASELINE_METHODS)}")
    return chosen


def momentum_reset(text: str | float) -> float | str:
    """``--momentum-reset``: ``"fit"`` or a number in [0, 1].

    Raises
    ------
    ValueError
        Anything else, naming the option.
    """
    if text == "fit":
        return text
    try:
        value = float(text)
    except (TypeError, ValueError):
        value = float("nan")
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"--momentum-reset must be 'fit' or a number in [0, 1], got {text!r}")
    return value


def _set(group: Any, name: str, value: Any) -> None:
    object.__setattr__(group, name, value)


# -- the groups ----------------------------------------------------------------------
@dataclass(frozen=True)
class FitOptions(OptionGroup):
    """The recordings, the working frame rate, the seed, and the settings of the
    geodesic mixtures fitted on them."""

    TITLE = "recordings and fitting"

    data: str | None = option("--data", shown="the built-in procedural motions",
                              help="corpus folder: ASF/AMC with index.csv, or any folder of supported recordings")
    fps: float = option("--fps", type=real(0, lo_open=True), default=30.0,
                        help="working frame rate, frames/s: recordings are resampled to it")
    subsample: float = option("--subsample", type=real(0, 1, lo_open=True), default=1.0,
                              help="fraction of the pose pairs the GFMM is fitted on")
    max_components: int | None = option("--max-components", type=integer(1), shown="the prior's own",
                                        help="components the minimum-message-length search of the GFMM (of "
                                             "each group for factored and limbs) starts from")
    covariance: str = option("--covariance", choices=["block", "full", "diag"], default="block",
                             help="covariance structure of the GFMM's components")
    seed: int = option("--seed", type=integer(0), default=0,
                       help="seed of the fits, the simulated detections and the tracking")
    reg_covar: float | None = option("--reg-covar", type=real(0, lo_open=True), shown=False,
                                     help="GFMM covariance floor (default: 1e-2 for fit and loglik, the best "
                                          "held-out density; 1e-6 for track, compare and demo, the best "
                                          "tracking)")

    def gfmm_options(self, tracking: bool) -> dict[str, Any]:
        """Keywords of :func:`tracker.loglik.make_prior` and
        :func:`tracker.loglik.loglik_table`; ``tracking``: the sharper prior of the
        tracking commands (:data:`tracker.presets.TRACKING_REG_COVAR`, no shrinkage,
        the data-size start of the search)."""
        reg = self.reg_covar if self.reg_covar is not None else (presets.TRACKING_REG_COVAR if tracking else None)
        k0 = self.max_components if self.max_components is not None else (None if tracking else "default")
        opts = dict(fps=self.fps, subsample=self.subsample, max_components=k0, covariance=self.covariance,
                    seed=self.seed, reg_covar=reg)
        if tracking:
            opts["shrinkage"] = None
        return opts


@dataclass(frozen=True)
class PriorOptions(OptionGroup):
    """Which priors, and their heavy tail, width and second order."""

    TITLE = "prior"

    prior: str | None = option("--prior", shown=False,
                               help="a prior to fit now: diffusion, local, gfmm, factored (one geodesic mixture "
                                    "per bone), limbs (one per limb), sklearn or sklearn-limbs (scikit-learn's "
                                    "tangent-plane mixtures), each optionally with +momentum (the second-order "
                                    "prior on it, fitted on pose triples); track also reads a fitted MODEL.npz, "
                                    "and without --prior tracks with its preset's prior, shipped pretrained "
                                    "(priors.pretrained)")
    priors: Sequence[str] = option("--priors", type=name_list, default=("diffusion", "local", "gfmm"),
                                   help="priors by name, a comma list: diffusion, local, gfmm, factored, limbs, "
                                        "sklearn, sklearn-limbs, each optionally with +momentum; loglik scores "
                                        "diffusion, local and gfmm, every one on the steps of pose triples when "
                                        "one is second-order")
    pretrained: bool = option("--pretrained", action="store_true", default=False,
                              help="rebuild the shipped priors (priors.pretrained) from the CMU subjects of "
                                   "--data at 30 frames/s, into the package")
    tail: float | None = option("--tail", type=real(0, 1, hi_open=True), shown="the preset's",
                                help="weight in [0, 1) of a wide component (16 times the variance) in every "
                                     "factor of the products of mixtures (factored, limbs, sklearn, "
                                     "sklearn-limbs, also with +momentum): lost limbs come back "
                                     "(priors.base.HeavyTail); other priors are unchanged")
    inflation: float | None = option("--inflation", type=real(0, lo_open=True), shown="the preset's",
                                     help="variance multiplier of every prior's velocity distribution (a saved "
                                          "model keeps its own)")
    momentum_reset: float | str = option("--momentum-reset", default="0.25",
                                         help="for priors named NAME+momentum: the weight of the first-order "
                                              "component, a number in [0, 1] or 'fit' (priors.momentum)")

    def __post_init__(self) -> None:
        _set(self, "momentum_reset", momentum_reset(self.momentum_reset))
        if self.inflation is not None:
            from priors.base import checked_inflation

            checked_inflation(self.inflation)


@dataclass(frozen=True)
class SubjectOptions(OptionGroup):
    """The subjects fitted on and tested on."""

    TITLE = "subjects"

    subjects: Sequence[str] | None = option("--subjects", nargs="+", shown="every subject",
                                            help="subjects whose recordings the prior is fitted on")
    train: Sequence[str] | None = option("--train", nargs="+", shown="every subject but the tracked one",
                                         help="training subjects: the priors (and, to track, the root model) "
                                              "are fitted on their recordings")
    test: Sequence[str] | None = option("--test", nargs="+", help="test subjects: their recordings are scored")


@dataclass(frozen=True)
class FilterOptions(OptionGroup):
    """The particle filter: a preset (:mod:`tracker.presets`) and the single settings
    given over it."""

    TITLE = "filter"

    preset: str = option("--preset", default="recommended",
                         help="a named setting of prior, particles, proposal, moves, annealing, tail and "
                              f"inflation (tracker.presets: {', '.join(presets.names())}); compare and demo take "
                              "all of it but the prior and the particles, which their grid chooses; the single "
                              "options given override it, and the settings in force are printed first")
    n_particles: int | None = option("--particles", type=integer(1), metavar="PARTICLES", shown="the preset's",
                                     help="particles")
    proposal: str | None = option("--proposal", choices=list(presets.PROPOSALS), shown="the preset's",
                                  help="bootstrap: weight whole bodies; partitioned: weight and resample each "
                                       "bone by its own keypoints, outward from the torso")
    moves: int | None = option("--moves", type=integer(0), shown="the preset's",
                               help="Metropolis-Hastings sweeps over the bones per frame after resampling "
                                    "(resample-move: particles spread over the posterior; see "
                                    "tracker.filter.particle.ParticleFilter._move)")
    anneal: int | None = option("--anneal", type=integer(0), shown="the preset's",
                                help="annealing layers per frame (bootstrap only)")
    smooth: str | None = option("--smooth", type=smoother, metavar="{" + ",".join(presets.SMOOTHERS) + ",window:LAG}",
                                shown="the preset's",
                                help="also smooth offline: rts (Rauch-Tung-Striebel over the filter's estimates), "
                                     "forward-backward (the filter run again in reverse time, the two tracks "
                                     "averaged and RTS-smoothed; twice the time), bundle (that, then the "
                                     "skeleton fitted to every frame's detections at once; two cameras or more) "
                                     "or particles (the marginal "
                                     "particle smoother with the prior's transition density); or causally: window "
                                     "(each frame, as it comes, refined by the skeleton fitted to the last frames' "
                                     "detections; two cameras or more), window:LAG (the same, each estimate "
                                     f"waiting LAG frames, 1 to {presets.MAX_LAG}, for the frames after it); "
                                     "track writes the smoothed track to --estimates, --bvh and --trc")
    oracle_root: bool = option("--oracle-root", action="store_true", default=False,
                               help="ABLATION: hand the true root, first pose and skeleton to the filter every "
                                    "frame (isolates the pose prior; not a tracking result)")

    def resolve(self, prior: PriorOptions, name: str | None = None, **fixed: Any) -> presets.Preset:
        """The preset with the options given on the command line over it.

        Parameters
        ----------
        prior : PriorOptions
            Its ``tail`` and ``inflation`` (``None``: the preset's).
        name : str, optional
            The prior in place of the preset's (default ``prior.prior``: the preset's
            when ``None``); an untailed one drops the preset's tail.
        **fixed
            Preset fields a command sets itself (``tracker.presets.Preset.replace``).

        Raises
        ------
        ValueError
            An unknown preset, or settings the command line refuses.
        """
        preset = presets.resolve(self.preset, prior=prior.prior if name is None else name, tail=prior.tail,
                                 inflation=prior.inflation, particles=self.n_particles, proposal=self.proposal,
                                 moves=self.moves, anneal=self.anneal, smooth=self.smooth)
        return preset.replace(**fixed) if fixed else preset


@dataclass(frozen=True)
class DetectionOptions(OptionGroup):
    """The 2D detections: files of a real rig, or a rig simulated from a recording."""

    TITLE = "detections"

    keypoints: str | None = option("--keypoints",
                                   help="detections: a folder with one COCO JSON or OpenPose folder per camera "
                                        "(named as the rig's cameras), one COCO file, or a Keypoints2D .npz")
    rig: str | None = option("--rig", help="the cameras of --keypoints: .json, .toml (Anipose, Pose2Sim), "
                                           ".yaml/.yml/.xml (OpenCV)")
    rig_scale: float = option("--rig-scale", type=real(0, lo_open=True), default=1.0,
                              help="metres per translation unit of a TOML or OpenCV rig (0.001 for an Anipose "
                                   "rig in mm)")
    truth: str | None = option("--truth", help="a recording in the rig's frame that scores --keypoints' track")
    cameras: int = option("--cameras", type=integer(1, 64), default=4, help="simulated cameras")
    noise_px: float = option("--noise-px", type=real(0, 1000, lo_open=True), default=5.0,
                             help="detector noise, mean pixels (simulated, and the likelihood's)")
    dropout: float = option("--dropout", type=real(0, 1, hi_open=True), default=0.1,
                            help="simulated missed detections")
    outlier_rate: float = option("--outlier-rate", type=real(0, 1, hi_open=True), default=0.05,
                                 help="detections that are wrong (simulated, and the likelihood's)")
    swap_rate: float = option("--swap-rate", type=real(0, 1), default=0.0, help="simulated left-right swaps")
    height: float | None = option("--height", type=real(*PERSON_HEIGHT_M), shown="the default adult's, 1.65 m",
                                  help="standing height in metres of the person seen by one camera: the default "
                                       "adult skeleton is scaled to it (one camera only; with two or more the "
                                       "skeleton is triangulated)")
    skeleton: str | None = option("--skeleton", shown="none",
                                  help="the person's bone lengths from a file, instead of a skeleton scaled to "
                                       "--height or triangulated: .json {\"bones\": {name: metres}}, a track's "
                                       "estimates .npz (e.g. an earlier track of the same person by more cameras) "
                                       "or a recording of the person (.amc, .bvh, .npz; tracker.skeleton)")
    floor: str | None = option("--floor", type=floor, shown="none",
                               help="the floor of the rig's world frame, AXIS=HEIGHT: the axis that points up "
                                    "(-y where y points down) and the floor's coordinate on it in metres (y=0 "
                                    "for the simulated rigs and the mocap recordings); the track then keeps the "
                                    "ankles' heights and the trunk's tilt to what people do "
                                    "(observations.floor)")
    scenario: str = option("--scenario", default="multiview",
                           help="the simulated rig and detector (tracker.data.simulation.SCENARIOS): multiview, "
                                "occluded, twoview or monocular")
    scenarios: Sequence[str] = option("--scenarios", type=name_list, default=("multiview", "occluded", "twoview"),
                                      help="a comma list of scenarios: multiview, occluded, twoview, monocular")

    def custom_scenario(self):
        """The scenario of ``--cameras``, ``--noise-px``, ``--dropout``, ``--outlier-rate``
        and ``--swap-rate`` (:class:`tracker.data.simulation.Scenario`)."""
        from tracker.data.simulation import Scenario

        return Scenario("custom", self.cameras, self.noise_px, self.dropout, self.outlier_rate, self.swap_rate)


@dataclass(frozen=True)
class RecordingOptions(OptionGroup):
    """How a recording is read and how much of it is used."""

    TITLE = "recording"

    seq_fps: float | None = option("--seq-fps", type=real(0, lo_open=True), shown="the file's or its index's",
                                   help="frame rate of an AMC recording without an index; it overrides what a "
                                        "file or its index says")
    frames: int | None = option("--frames", type=integer(2), shown="all",
                                help="use the first N frames of each recording (or detection file)")


@dataclass(frozen=True)
class OutputOptions(OptionGroup):
    """What a command writes."""

    TITLE = "outputs"

    out: str | None = option("--out", help="the folder to write into")
    model: str | None = option("--out", help="the model file to write (.npz)")
    rrd: str | None = option("--rrd", help="write a Rerun recording")
    log_particles: int = option("--log-particles", type=integer(0), default=100,
                                help="particles drawn per frame in --rrd")
    estimates: str | None = option("--estimates",
                                   help="write per-frame joints, spread, root, ESS (.npz or .csv)")
    bvh: str | None = option("--bvh", help="write the track as BVH (opens in Blender)")
    trc: str | None = option("--trc", help="write the track as OpenSim TRC")
    json: str | None = option("--json", help="write the results as strict JSON (a track's summary, the "
                                             "log-likelihood table)")


@dataclass(frozen=True)
class GridOptions(OptionGroup):
    """The cells of a comparison: particle counts, seeds, test and validation
    recordings, the inflation tuning and the baselines beside the priors."""

    TITLE = "comparison grid"

    particles: Sequence[int] = option("--particles", type=integers(1), default=(50, 100, 200, 500, 1000),
                                      help="particle counts, a comma list")
    seeds: int = option("--seeds", type=integer(1), default=3, help="tracking seeds per setting")
    first_seed: int = option("--first-seed", type=integer(0), default=0,
                             help="tracking seeds are FIRST_SEED ... FIRST_SEED + SEEDS - 1: more seeds for a "
                                  "finished comparison without repeating its runs")
    max_test: int | None = option("--max-test", type=integer(1), shown="all",
                                  help="at most this many recordings of each test (and, by default, validation) "
                                       "subject")
    validate: Sequence[str] | None = option("--validate", nargs="+",
                                            help="subjects (in neither --train nor --test) to choose each "
                                                 "prior's inflation on")
    max_validate: int | None = option("--max-validate", type=integer(1), shown="--max-test",
                                      help="at most this many recordings of each validation subject")
    tune_inflation: Sequence[float] | None = option("--tune-inflation", type=reals(0, lo_open=True),
                                                    help="inflation values to choose from per prior and "
                                                         "scenario, e.g. 1,2,4,8 (with --validate; in place of "
                                                         "the preset's inflation)")
    tune_particles: int = option("--tune-particles", type=integer(1), default=200,
                                 help="particles of the validation runs")
    tune_seeds: int = option("--tune-seeds", type=integer(1), default=1,
                             help="seeds of the validation runs, their errors averaged")
    baselines: Sequence[str] = option("--baselines", type=baselines, default=(),
                                      help="'triangulation' (every method of kinetrack triangulate) or a comma list "
                                           "of them (e.g. ransac+kalman,ransac+window): rows beside the priors, "
                                           "on the same detections")


@dataclass(frozen=True)
class SchedulerOptions(OptionGroup):
    """Where the runs of a comparison are computed (:mod:`tracker.app.schedulers`)."""

    TITLE = "scheduler"

    jobs: int = option("--jobs", type=integer(1), default=1,
                       help="runs at once, one process each; with --scheduler dask, the workers")
    scheduler: str | None = option("--scheduler", shown="worker processes here",
                                   help="run the grid on Dask: 'dask' (a LocalCluster of --jobs workers here) or "
                                        "tcp://HOST:PORT (a running cluster's scheduler); needs kinetrack[dask]")

    def __post_init__(self) -> None:
        from tracker.app.schedulers import check_scheduler

        check_scheduler(self.scheduler)


#: Every group, in the order of a command's ``--help``.
GROUPS: tuple[type[OptionGroup], ...] = (FitOptions, PriorOptions, SubjectOptions, FilterOptions,
                                         DetectionOptions, RecordingOptions, GridOptions, SchedulerOptions,
                                         OutputOptions)

