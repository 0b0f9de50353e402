"""The tracker: body model, particle filter, pipelines, presets and the ``kinetrack`` command.

The public names below are imported when first used (``from tracker import Tracker``), so
that ``import tracker.body`` or the command line does not load the filter and the priors:

* :class:`Tracker`, :class:`Track`, :class:`FrameEstimate` (:mod:`tracker.api`): track
  detections offline (``track``) or frame by frame (``step``, ``stream``);
* :mod:`presets`, :class:`Preset`, :data:`PRESETS`, :func:`fit_prior`
  (:mod:`tracker.presets`): the named configurations and the priors they track with;
* :func:`load_sequence`, :func:`load_corpus` (:mod:`tracker.data.io`): recordings;
* :class:`TrackEstimates` (:mod:`tracker.estimates`): a track's per-frame output files;
* :func:`track_detections` (:mod:`tracker.pipeline`): the offline path of the command line;
* :class:`ParticleFilter` (:mod:`tracker.filter.particle`).
"""
from __future__ import annotations

__all__ = ["Tracker", "Track", "FrameEstimate", "presets", "Preset", "PRESETS", "fit_prior",
           "load_sequence", "load_corpus", "TrackEstimates", "track_detections", "ParticleFilter"]


def __getattr__(name: str):
    if name in ("Tracker", "Track", "FrameEstimate"):
        import tracker.api as module
    elif name == "presets":
        import tracker.presets as module

        return module
    elif name in ("Preset", "PRESETS", "fit_prior"):
        import tracker.presets as module
    elif name in ("load_sequence", "load_corpus"):
        import tracker.data.io as module
    elif name == "TrackEstimates":
        import tracker.estimates as module
    elif name == "track_detections":
        import tracker.pipeline as module
    elif name == "ParticleFilter":
        import tracker.filter.particle as module
    else:
        raise AttributeError(f"module 'tracker' has no attribute {name!r}")
    return getattr(module, name)


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
