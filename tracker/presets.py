"""Named tracking configurations, and the priors they track with.

A :class:`Preset` is every setting of a track that trades accuracy for speed: the motion
prior (its name, heavy tail and width), the particles, the proposal, the
Metropolis-Hastings moves, annealing and offline smoothing.  :data:`PRESETS` holds the
named ones; the command line, the Python API (:class:`tracker.api.Tracker`), the
benchmarks and the README read them from here.

============  ===========================================================================
name          what it is
============  ===========================================================================
recommended   the most accurate setting that keeps at least 10 frames/s on one core:
              the limb prior (tail 0.1), 100 particles, partitioned sampling, 10 sweeps
realtime      at least 30 frames/s on one core: per-bone diffusion, 70 particles,
              partitioned sampling, 4 sweeps of moves
accurate      the limb prior, 400 particles, partitioned sampling, 20 sweeps: about 3
              frames/s, for recordings tracked offline
paper         the whole-body GFMM of Simo-Serra et al. (MVA 2015) in a bootstrap filter,
              as published: 500 particles, no partitioning, no moves
============  ===========================================================================

Measured speeds and errors are in each preset's ``description`` and come from
``python benchmarks/presets.py`` (one held-out recording, four simulated cameras, one
core).

**Overrides.**  ``preset.replace(moves=3)`` is the preset with one setting changed,
checked as the command line checks its options, with the same messages;
:func:`resolve` applies options named as the command line's (``particles``,
``proposal``, ``moves``, ``anneal``, ``tail``, ``inflation``, ``smooth``, ``prior``),
skipping those that are ``None`` (not given).

**Priors.**  :func:`prior` makes the unfitted prior of a name (or of a preset) exactly as
``kinetrack track --prior NAME`` does (:data:`LIMB_PARAMS`, :data:`FACTORED_PARAMS`,
:data:`TRACKING_REG_COVAR`; ``--tail``, ``--inflation``); its ``fit`` takes pose pairs.
:func:`fit_prior` fits one on recordings, e.g. ``fit_prior("limbs",
load_corpus(DIR))``: they are resampled to the frame rate (:func:`tracker.data.dataset.prepare`),
cut into pose pairs (triples for ``NAME+momentum``) and the prior fitted on them, its
tail and width set afterwards, as ``kinetrack fit`` and ``kinetrack track`` do.

This module imports neither the command line nor the priors until a prior is made.
"""
from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

from tracker.argtypes import integer, real
from tracker.body import limb_groups

__all__ = [
    "Preset", "PRESETS", "get", "names", "resolve", "prior", "fit_prior", "set_width", "prepared_recordings",
    "check_prior_name", "smoothed_word", "smoother_lag", "check_smooth", "MAX_LAG", "OPTIONS",
    "PRIOR_CHOICES", "SAVABLE_PRIORS", "TAILED", "FACTORED_PARAMS", "LIMB_PARAMS", "TRACKING_REG_COVAR",
    "PROPOSALS", "SMOOTHERS", "CAUSAL_SMOOTHERS", "BACKWARD_SMOOTHERS", "MOMENTUM",
]

#: Appended to a prior's name: the second-order prior on it (:mod:`priors.momentum`).
MOMENTUM = "+momentum"
#: Priors by name: global and per-bone diffusion, the whole-body GFMM, one geodesic
#: mixture per bone or per limb, and scikit-learn's tangent-plane mixtures per bone or limb.
PRIOR_CHOICES = ("diffusion", "local", "gfmm", "factored", "limbs", "sklearn", "sklearn-limbs")
#: The priors ``kinetrack fit`` can save: every one ``track`` accepts.
SAVABLE_PRIORS = PRIOR_CHOICES
#: The priors with a heavy tail (:class:`priors.base.HeavyTail`): those taking ``tail``.
TAILED = ("factored", "limbs", "sklearn", "sklearn-limbs")
_TAIL_OWNERS = f"only the products of mixtures ({', '.join(TAILED)}, also with +momentum) have a tail"
#: The per-bone product of geodesic mixtures as measured in the README: 20 components at
#: the start of each bone's MML search, floor 1e-4, Ledoit-Wolf shrinkage.
FACTORED_PARAMS = dict(groups="bone", max_components=20, reg_covar=1e-4, shrinkage="ledoit_wolf", tol=1e-5)
#: One geodesic mixture per limb (:data:`tracker.body.LIMBS`), otherwise as the per-bone
#: product; a limb's mixture (up to three bones, pose x velocity dimension 12) starts its
#: MML search from 30 components.
#: EM's tolerance 1e-5 in both products (:class:`priors.factored.FactoredGFMM`'s ``tol``):
#: the limb prior fits in about half the time of 1e-6, held-out log-likelihoods within EM
#: noise of it (docs/results/speed.md).
LIMB_PARAMS = dict(groups=limb_groups(), max_components=30, reg_covar=1e-4, shrinkage="ledoit_wolf", tol=1e-5)
#: The whole-body GFMM's covariance floor for tracking.  A particle filter proposes from
#: the prior, and a sharper conditional serves it better than the one of best held-out
#: density: on the shared corpus (two held-out subjects, 4 cameras, 100 particles) the
#: GFMM with a floor of 1e-6 and no shrinkage tracked to 92.7 mm, with the density-optimal
#: floor 1e-2 (:class:`priors.kinematic.GFMMPrior`) to 107.2 mm.
TRACKING_REG_COVAR = 1e-6
#: Proposals of the filter (:data:`tracker.filter.particle.PROPOSALS`).
PROPOSALS = ("bootstrap", "partitioned")
#: Smoothers of the finished track (:func:`tracker.pipeline.track_detections`; ``None``: the
#: filter's track alone), offline but for those of :data:`CAUSAL_SMOOTHERS`.
SMOOTHERS = ("rts", "forward-backward", "bundle", "particles", "window")
#: The smoothers that read no detection after the frame they estimate, and so run live;
#: ``"window:L"`` is the same one waiting ``L`` frames for each estimate (:func:`smoother_lag`).
CAUSAL_SMOOTHERS = ("window",)
#: The longest lag of ``"window:L"``: the causal fit's window less its newest frame
#: (:data:`tracker.window_fit.WINDOW`, checked equal by the tests).
MAX_LAG = 9
#: The smoothers that track the detections again in reverse time (and so need the whole sequence).
BACKWARD_SMOOTHERS = ("forward-backward", "bundle")


def smoother_lag(smooth: str | None) -> tuple[str | None, int]:
    """A ``--smooth`` value as its smoother and lag: ``("window", 2)`` of ``"window:2"``,
    ``(smooth, 0)`` of any other (unchecked: :func:`check_smooth` checks)."""
    if isinstance(smooth, str) and ":" in smooth:
        name, _, lag = smooth.partition(":")
        return name, int(lag) if lag.isdigit() else -1
    return smooth, 0


def check_smooth(smooth: str | None) -> str | None:
    """``smooth`` if it is a smoother of :data:`SMOOTHERS` or ``"window:L"`` with a lag
    ``L`` from 1 to :data:`MAX_LAG` frames; else a ``ValueError`` in the command line's words."""
    if smooth is None:
        return None
    name, lag = smoother_lag(smooth)
    if not isinstance(smooth, str) or name not in SMOOTHERS or (":" in smooth and name not in CAUSAL_SMOOTHERS):
        raise ValueError(f"--smooth: expected one of {', '.join(SMOOTHERS)} or window:LAG, got {smooth!r}")
    if ":" in smooth and not 1 <= lag <= MAX_LAG:
        raise ValueError(f"--smooth: {smooth!r}: the lag is a number of frames from 1 to {MAX_LAG}")
    return smooth


def smoothed_word(smooth: str | None) -> str:
    """How a track's second estimate is named: ``"refined"`` for a causal smoother
    (:data:`CAUSAL_SMOOTHERS`, with or without a lag), ``"smoothed"`` for the others."""
    return "refined" if smoother_lag(smooth)[0] in CAUSAL_SMOOTHERS else "smoothed"


#: Command-line option (its ``argparse`` name) -> :class:`Preset` field.
OPTIONS = {"prior": "prior", "tail": "tail", "inflation": "inflation", "particles": "n_particles",
           "proposal": "proposal", "moves": "moves", "anneal": "anneal", "smooth": "smooth"}
_FLAG = {field: option for option, field in OPTIONS.items()}


def _parsed(field: str, parse, value):
    """``value`` through the command line's parser of ``field``'s option; its message
    (``argument --moves: must be at least 0, got -1``) as a ``ValueError``."""
    if isinstance(value, bool):
        raise ValueError(f"argument --{_FLAG[field]}: expected a number, got {value!r}")
    try:
        return parse(str(value))
    except argparse.ArgumentTypeError as exc:
        raise ValueError(f"argument --{_FLAG[field]}: {exc}") from None


def _choice(field: str, value, choices) -> None:
    if value not in choices:
        raise ValueError(f"argument --{_FLAG[field]}: invalid choice: {value!r} (choose from "
                         f"{', '.join(map(repr, choices))})")


def check_prior_name(name: str, what: str = "--prior") -> None:
    """A prior name: one of :data:`PRIOR_CHOICES`, optionally with ``+momentum``;
    ``ValueError`` listing them otherwise."""
    if not isinstance(name, str) or name.removesuffix(MOMENTUM) not in PRIOR_CHOICES:
        raise ValueError(f"{what}: unknown prior {name!r}; choose from {PRIOR_CHOICES}, "
                         f"each optionally with {MOMENTUM!r} (a second-order prior)")


def _tailed(name: str) -> bool:
    """Whether the prior ``name`` takes a tail (a model file may: known once loaded)."""
    return name.removesuffix(MOMENTUM) in TAILED or name.endswith(".npz")


@dataclass(frozen=True)
class Preset:
    """A named tracking configuration (module docstring).

    Parameters
    ----------
    name : str
        Its name in :data:`PRESETS`.
    description : str
        What it is for and what it measured.
    prior : str
        A prior name (:data:`PRIOR_CHOICES`, optionally with ``+momentum``) fitted on the
        training recordings, or a model file ``.npz`` (``kinetrack fit``).
    n_particles : int
        Particles (``--particles``).
    proposal : {"bootstrap", "partitioned"}
        ``--proposal`` (:mod:`tracker.filter.particle`).
    moves : int
        Metropolis-Hastings sweeps per frame (``--moves``).
    tail : float or None
        Weight in [0, 1) of the wide component in every factor of a product of mixtures
        (``--tail``; :class:`priors.base.HeavyTail`); ``None``: the prior's own.
    inflation : float or None
        Variance multiplier of the prior's velocity distribution (``--inflation``);
        ``None``: the prior's own (1 for a prior fitted now).
    anneal : int
        Annealing layers per frame (``--anneal``; bootstrap only).
    smooth : {None, "rts", "forward-backward", "bundle", "particles", "window", "window:L"}
        Smoothing of the track (``--smooth``): offline, but ``"window"``, which refines
        each frame as it comes (:mod:`tracker.window_fit`), and ``"window:L"``, the same
        waiting ``L`` frames (1 to :data:`MAX_LAG`) for each estimate.

    Raises
    ------
    ValueError
        A setting the command line refuses, with its message.
    """

    name: str
    description: str
    prior: str
    n_particles: int
    proposal: str
    moves: int
    tail: float | None = None
    inflation: float | None = None
    anneal: int = 0
    smooth: str | None = None

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"name: a preset needs a name, got {self.name!r}")
        if not isinstance(self.prior, str) or not (self.prior.endswith(".npz") or
                                                   self.prior.removesuffix(MOMENTUM) in PRIOR_CHOICES):
            check_prior_name(self.prior)
        set_(self, "n_particles", _parsed("n_particles", integer(1), self.n_particles))
        set_(self, "moves", _parsed("moves", integer(0), self.moves))
        set_(self, "anneal", _parsed("anneal", integer(0), self.anneal))
        _choice("proposal", self.proposal, PROPOSALS)
        check_smooth(self.smooth)
        if self.inflation is not None:
            set_(self, "inflation", _parsed("inflation", real(0, lo_open=True), self.inflation))
        if self.tail is not None:
            w = _parsed("tail", real(0, 1, hi_open=True), self.tail)
            if not _tailed(self.prior):
                raise ValueError(f"--tail: {_TAIL_OWNERS}, not {self.prior}")
            set_(self, "tail", w)
        if self.proposal == "partitioned" and self.anneal > 0:
            raise ValueError("--proposal partitioned does not combine with --anneal")

    def replace(self, **overrides: Any) -> "Preset":
        """This preset with ``overrides`` (fields of :class:`Preset`), checked.

        Raises
        ------
        ValueError
            An unknown field (naming the valid ones) or a value the command line refuses.
        """
        fields = [f.name for f in dataclasses.fields(self)]
        unknown = sorted(set(overrides) - set(fields))
        if unknown:
            raise ValueError(f"unknown preset setting(s) {', '.join(unknown)}; choose from {', '.join(fields)}")
        return dataclasses.replace(self, **overrides)

    def settings(self) -> dict[str, Any]:
        """The tracking settings as a JSON-ready dict (every field but the description)."""
        return {k: v for k, v in dataclasses.asdict(self).items() if k != "description"}

    def filter_options(self) -> dict[str, Any]:
        """Keywords of :func:`tracker.pipeline.track_detections` and
        :func:`tracker.pipeline.track_prepared`: ``n_particles``, ``proposal``, ``moves``,
        ``anneal_layers``, ``smooth``."""
        return dict(n_particles=self.n_particles, proposal=self.proposal, moves=self.moves,
                    anneal_layers=self.anneal, smooth=self.smooth)

    def make_prior(self, **options: Any):
        """The preset's prior, unfitted (:func:`prior`); ``options`` as :func:`prior`'s."""
        if self.prior.endswith(".npz"):
            raise ValueError(f"preset {self.name!r}: its prior is the model file {self.prior}: load it "
                             "(priors.persist.load_prior), there is nothing to fit")
        return prior(self.prior, tail=self.tail, inflation=self.inflation, **options)

    def summary(self, prior: str | None = None) -> str:
        """One line: the prior and the filter (``prior``: what to call a prior given in
        place of the preset's)."""
        prior_text = prior if prior is not None else self.prior + self._width()
        return self._line(f"prior {prior_text}", f"{self.n_particles} particles")

    def grid_summary(self, priors: Iterable[str], particles: Iterable[int]) -> str:
        """One line as :meth:`summary` for a comparison: the ``priors`` and particle
        counts of its grid in place of the preset's prior and particles, with the
        preset's tail, width and filter."""
        return self._line(f"priors {', '.join(priors)}{self._width()}",
                          f"{', '.join(str(n) for n in particles)} particles")

    def _width(self) -> str:
        extra = [f"tail {self.tail:g}"] if self.tail is not None else []
        extra += [f"inflation {self.inflation:g}"] if self.inflation is not None else []
        return f" ({', '.join(extra)})" if extra else ""

    def _line(self, prior_text: str, particles_text: str) -> str:
        moves = f", {self.moves} sweep{'s' * (self.moves > 1)} of moves" if self.moves else ""
        anneal = f", {self.anneal} annealing layer{'s' * (self.anneal > 1)}" if self.anneal else ""
        name, lag = smoother_lag(self.smooth)
        when = f"{lag} frame{'s' * (lag > 1)} late" if lag else "causally"
        smooth = (f", refined {when} ({self.smooth})" if name in CAUSAL_SMOOTHERS else
                  f", smoothed offline ({self.smooth})" if self.smooth else "")
        return f"{self.name}: {prior_text}, {particles_text}, {self.proposal}{moves}{anneal}{smooth}"


#: The named presets (module docstring).  Measured with ``python benchmarks/presets.py
#: --seeds 4`` (131_01, 150 frames, four simulated cameras, priors fitted on seven other
#: subjects, one core) and on the held-out fold of docs/results/tracking.md (cmu_131 and
#: hdm05_bk, 100 particles, two seeds): the limb prior, its moves computed with the past
#: fixed and drawn in waves (:func:`tracker.filter.moves.move_waves`), keeps 10 frames/s
#: at ten sweeps (23.2 mm against the per-bone diffusion's 23.8 at ten); at 30 frames/s
#: (four sweeps) the diffusion is as accurate and faster (34.0 mm at 31.2 frames/s
#: against 34.1 at 26.7), so ``realtime`` keeps it.  Drawn in waves the bone moves run
#: breadth first (every limb's first bone, then the next); at three sweeps that tracked
#: worse than the moves one limb after another (66.8 against 45.3 mm over 12 seeds), at
#: four it tracks better (34.0 against 40.4 at three sweeps one by one).
PRESETS: dict[str, Preset] = {
    "recommended": Preset(
        "recommended",
        "The most accurate setting that keeps at least 10 frames/s on one core: the limb prior "
        "(one geodesic mixture per limb; tail 0.1, inflation 2), 100 particles, partitioned "
        "sampling, ten sweeps of moves; 23.2 mm at 11.8 frames/s (131_01, multiview, seeds 0-3).",
        prior="limbs", tail=0.1, inflation=2.0, n_particles=100, proposal="partitioned", moves=10),
    "realtime": Preset(
        "realtime",
        "At least 30 frames/s on one core: per-bone diffusion (inflation 2), 70 particles, "
        "partitioned sampling, four sweeps of moves; 34.0 mm at 31.2 frames/s (131_01, "
        "multiview, seeds 0-3).",
        prior="local", inflation=2.0, n_particles=70, proposal="partitioned", moves=4),
    "accurate": Preset(
        "accurate",
        "For recordings tracked offline, where time matters less: the limb prior (tail 0.1, "
        "inflation 2), 400 particles, partitioned sampling, twenty sweeps of moves; 20.5 / 39.9 / "
        "27.1 mm in multiview / occluded / two views at 2.9 frames/s (cmu_131 and hdm05_bk held "
        "out, seeds 0 and 1; 0.88x / 0.64x / 0.82x RANSAC + Kalman); with --smooth bundle "
        "11.7 / 22.4 / 15.6 mm.",
        prior="limbs", tail=0.1, inflation=2.0, n_particles=400, proposal="partitioned", moves=20),
    "paper": Preset(
        "paper",
        "The whole-body GFMM prior of Simo-Serra, Torras and Moreno-Noguer (MVA 2015) in a "
        "bootstrap filter, as published: 500 particles, no partitioning, no moves.  Tracked from "
        "the detections alone the root, moved by its model only, drifts off: 150.2 mm at "
        "224 frames/s (131_01, multiview, seeds 0-3).",
        prior="gfmm", n_particles=500, proposal="bootstrap", moves=0),
}


def names() -> tuple[str, ...]:
    """The preset names, in :data:`PRESETS` order."""
    return tuple(PRESETS)


def get(name: str | Preset) -> Preset:
    """The preset of ``name`` (a :class:`Preset` is returned as it is).

    Raises
    ------
    ValueError
        An unknown name, listing the valid ones.
    """
    if isinstance(name, Preset):
        return name
    if name not in PRESETS:
        raise ValueError(f"--preset: unknown preset {name!r}; choose from {', '.join(PRESETS)}")
    return PRESETS[name]


def resolve(name: str | Preset, **options: Any) -> Preset:
    """The preset ``name`` with the command-line ``options`` given (:data:`OPTIONS`:
    ``particles``, ``proposal``, ``moves``, ``anneal``, ``tail``, ``inflation``,
    ``smooth``, ``prior``); an option that is ``None`` was not given and keeps the
    preset's value.

    A new ``prior`` without a tail drops the preset's ``tail`` when the new prior takes
    none (``--prior gfmm`` over ``recommended`` is the GFMM, untailed).

    Raises
    ------
    ValueError
        An unknown preset or option, or a value the command line refuses.
    """
    preset = get(name)
    unknown = sorted(set(options) - set(OPTIONS))
    if unknown:
        raise ValueError(f"unknown option(s) {', '.join(unknown)}; choose from {', '.join(OPTIONS)}")
    changes = {OPTIONS[k]: v for k, v in options.items() if v is not None}
    if "prior" in changes and "tail" not in changes and not _tailed(changes["prior"]):
        changes["tail"] = None
    return preset.replace(**changes) if changes else preset


# -- priors --------------------------------------------------------------------------
def _base_prior(kind: str, *, fps, seed, max_components, reg_covar, subsample, covariance):
    """An unfitted first-order prior by name, as the tracking commands make it."""
    from tracker import body

    if kind in ("factored", "limbs"):
        from priors.factored import FactoredGFMM

        params = dict(FACTORED_PARAMS if kind == "factored" else LIMB_PARAMS)
        if max_components is not None:
            params["max_components"] = max_components          # per group
        return FactoredGFMM(body.fitted_pose_manifold, random_state=seed, fps=fps, **params)
    if kind in ("sklearn", "sklearn-limbs"):
        from priors.tangent_gmm import TangentGMMPrior

        return TangentGMMPrior(body.fitted_pose_manifold, n_components=20,
                               structure="bone" if kind == "sklearn" else limb_groups(), random_state=seed, fps=fps)
    from tracker.loglik import make_prior

    # the tracking commands' GFMM: the sharper floor, no shrinkage, the data-size start
    return make_prior(kind, fps=fps, subsample=subsample, max_components=max_components, covariance=covariance,
                      seed=seed, reg_covar=TRACKING_REG_COVAR if reg_covar is None else reg_covar, shrinkage=None)


def set_width(p, tail: float | None, inflation: float | None) -> None:
    """Set ``inflation`` on the prior ``p`` and ``tail`` on every part of it with a heavy
    tail, as ``--inflation`` and ``--tail`` do (``None``: left as it is); ``ValueError``
    for a tail no part takes."""
    from priors.base import checked_inflation

    if inflation is not None:
        p.inflation = checked_inflation(inflation)
    if tail is not None:
        parts = [q for q in (p, getattr(p, "residual_", None), getattr(p, "first_", None), getattr(p, "base", None))
                 if hasattr(q, "tail_weight")]
        if not parts:
            raise ValueError(f"--tail: {_TAIL_OWNERS}, and no prior here is one")
        for q in parts:
            q.tail_weight = float(tail)


def _check_width(kind: str, tail, inflation) -> None:
    """``--tail`` and ``--inflation`` for the prior ``kind``, as the command line checks them."""
    if tail is not None:
        _parsed("tail", real(0, 1, hi_open=True), tail)
        if not _tailed(kind):
            raise ValueError(f"--tail: {_TAIL_OWNERS}, not {kind}")
    if inflation is not None:
        _parsed("inflation", real(0, lo_open=True), inflation)


def _named(name: str, tail, inflation) -> tuple[str, float | None, float | None]:
    """A prior name with its tail and inflation: a preset name stands for its prior, its
    tail and its inflation (``tail`` and ``inflation`` given here win)."""
    if isinstance(name, Preset) or name in PRESETS:
        p = get(name)
        if p.prior.endswith(".npz"):
            raise ValueError(f"preset {p.name!r}: its prior is the model file {p.prior}, not a prior to fit")
        return p.prior, p.tail if tail is None else tail, p.inflation if inflation is None else inflation
    check_prior_name(name)
    return name, tail, inflation


def prior(name: str | Preset, *, tail: float | None = None, inflation: float | None = None, fps: float = 30.0,
          seed: int = 0, max_components: int | None = None, reg_covar: float | None = None,
          subsample: float = 1.0, covariance: str = "block", momentum_reset: float | str = 0.25):
    """An unfitted prior, configured as ``kinetrack track --prior NAME`` makes it.

    Parameters
    ----------
    name : str or Preset
        A prior name (:data:`PRIOR_CHOICES`, optionally with ``+momentum``), or a preset
        (its name or itself): its prior with its ``tail`` and ``inflation``.
    tail : float, optional
        ``--tail``: the heavy tail's weight in [0, 1) (the products of mixtures only).
    inflation : float, optional
        ``--inflation``: the velocity distribution's variance multiplier.
    fps : float
        ``--fps``: the frame rate it is fitted and tracks at.
    seed : int
        ``--seed``: the fit's random state.
    max_components : int, optional
        ``--max-components``: components at the start of the MML search (per group for
        ``factored`` and ``limbs``); default the prior's own.
    reg_covar : float, optional
        ``--reg-covar`` of the whole-body GFMM; default :data:`TRACKING_REG_COVAR`.
    subsample, covariance
        ``--subsample`` and ``--covariance`` of the whole-body GFMM.
    momentum_reset : float or "fit"
        ``--momentum-reset`` for ``NAME+momentum``.

    Returns
    -------
    prior
        Its ``fit`` takes pose pairs ``(M, 14, 3)``, ``(M, 14, 3)`` (and the previous poses
        for ``+momentum``); :func:`fit_prior` fits it on recordings.  Tail and inflation
        are set already (a single prior's fit reads neither; a ``+momentum`` prior whose
        ``momentum_reset`` is ``"fit"`` reads the tail: :func:`fit_prior` sets it after
        the fit, as the command line does).

    Raises
    ------
    ValueError
        An unknown name (listing the valid ones), a tail for a prior without one, a value
        out of range.
    """
    kind, tail, inflation = _named(name, tail, inflation)
    _check_width(kind, tail, inflation)
    base_name = kind.removesuffix(MOMENTUM)
    p = _base_prior(base_name, fps=fps, seed=seed, max_components=max_components, reg_covar=reg_covar,
                    subsample=subsample, covariance=covariance)
    if base_name != kind:
        from priors.momentum import MomentumPrior

        p = MomentumPrior(p, reset=momentum_reset)
    set_width(p, tail, inflation)
    return p


def prepared_recordings(recordings, fps: float = 30.0, progress: bool = False) -> list:
    """Recordings prepared at ``fps`` (:func:`tracker.data.dataset.prepare`): from a corpus
    folder, recordings or prepared ones; ``None``: the built-in procedural corpus
    (:func:`tracker.data.synthetic.make_corpus`, 8 s per recording, as the command line
    without ``--data``)."""
    from tracker.data.dataset import Prepared, prepare

    if recordings is None:
        from tracker.data.synthetic import make_corpus

        recordings = make_corpus(seconds=8.0, fps=fps)
    elif isinstance(recordings, (str, Path)):
        from tracker.data.io import load_corpus

        root = Path(recordings)
        if not root.exists():
            raise FileNotFoundError(f"--data {recordings}: no such directory")
        recordings = load_corpus(root, progress=progress)
    out = []
    for r in recordings:
        if isinstance(r, Prepared):
            if abs(r.fps - float(fps)) > 1e-9:
                raise ValueError(f"recordings: {r.name} is prepared at {r.fps:g} frames/s, the prior is fitted "
                                 f"at {float(fps):g}")
            out.append(r)
        else:
            out.append(prepare(r, fps))
    if not out:
        raise ValueError("recordings: nothing to fit the prior on")
    return out


def fit_prior(name: str | Preset, recordings: str | Path | Iterable | None = None, *, fps: float = 30.0,
              seed: int = 0, tail: float | None = None, inflation: float | None = None,
              progress: bool = False, **options: Any):
    """A prior fitted on recordings, as ``kinetrack fit`` / ``kinetrack track --prior
    NAME`` fit it.

    Parameters
    ----------
    name : str or Preset
        As :func:`prior`.
    recordings : folder, iterable of Sequence or Prepared, or None
        A corpus folder (:func:`tracker.data.io.load_corpus`), recordings
        (``load_corpus(DIR)``, :func:`tracker.data.io.load_sequence`, :mod:`tracker.data.synthetic`)
        or recordings already prepared at ``fps``; ``None``: the built-in procedural
        motions (subjects ``synth_00`` ... ``synth_05``, as the command line without
        ``--data``).
    fps, seed, tail, inflation
        As :func:`prior`.
    progress : bool
        Print one line per file read to stderr.
    **options
        ``max_components``, ``reg_covar``, ``subsample``, ``covariance``,
        ``momentum_reset``: as :func:`prior`.

    Returns
    -------
    prior
        Fitted on the recordings' pose pairs (implausible steps dropped,
        :func:`tracker.data.dataset.pose_pairs`), or pose triples for ``NAME+momentum``; its
        tail and inflation set after the fit.
    """
    from tracker.data.dataset import pose_pairs, pose_triples

    kind, tail, inflation = _named(name, tail, inflation)
    _check_width(kind, tail, inflation)                              # before the work
    unfitted = prior(kind, fps=fps, seed=seed, **options)            # the width is set after the fit
    prepared = prepared_recordings(recordings, fps, progress)
    if kind.endswith(MOMENTUM):
        data = pose_triples(prepared)
        fitted = unfitted.fit(data.poses, data.next_poses, data.previous_poses)
    else:
        data = pose_pairs(prepared)
        fitted = unfitted.fit(data.poses, data.next_poses)
    set_width(fitted, tail, inflation)
    return fitted
