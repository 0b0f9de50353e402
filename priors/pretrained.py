"""The motion prior that ships with kinetrack, for tracking without fitting first.

:data:`PRETRAINED` is the recommended prior (one geodesic mixture per limb, with the
heavy tail and the inflation the tracking measurements chose; ``kinetrack fit
--pretrained`` says exactly which) fitted on the CMU subjects of the project's motion
capture at 30 frames/s.  CMU's licence allows redistributing what is derived from it;
HDM05 (CC BY-SA) is left out of the shipped file, and so is ``cmu_131``, the CMU subject
the tracking results are measured on, so that those figures stay on a recording no
training touched.  The file's metadata holds its provenance (subjects, recordings, frame
rate, settings, kinetrack version): :func:`provenance`.

``kinetrack track`` and :class:`tracker.Tracker` use it when no prior is given; a track
at another frame rate than its 30 frames/s is refused (:func:`priors.base.check_frame_rate`).
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

__all__ = ["PRETRAINED", "HELD_OUT", "load_pretrained", "provenance"]

PRETRAINED = Path(__file__).resolve().parent / "data" / "recommended_cmu_30fps.npz"

#: CMU subjects kept out of the shipped prior (the held-out recordings of docs/results).
HELD_OUT = ("cmu_131",)


def load_pretrained(bones: Sequence[str] | None = None):
    """The shipped prior (``FileNotFoundError`` naming the rebuild command if absent)."""
    from priors.persist import load_prior

    if not PRETRAINED.is_file():
        raise FileNotFoundError(f"{PRETRAINED}: the shipped prior is missing; rebuild it with "
                                "kinetrack fit --pretrained --data DIR (the CMU subjects of a mocap corpus)")
    return load_prior(PRETRAINED, bones=bones)


def provenance() -> dict:
    """What the shipped prior was fitted on and how (its metadata's ``provenance``)."""
    from priors.persist import read_metadata

    meta, _ = read_metadata(PRETRAINED)
    return dict(meta.get("provenance") or {})
