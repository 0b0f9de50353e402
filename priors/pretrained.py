"""The motion priors that ship with kinetrack, for tracking without fitting first.

:data:`SHIPPED` names one file per prior a tracking preset uses (:mod:`tracker.presets`):
the per-bone diffusion of ``recommended`` and ``realtime`` (``local``) and the limb prior
(``limbs``), each fitted with its tracking settings on the CMU subjects of the project's
motion capture at 30 frames/s, and saved at its fitted width (inflation 1, no tail: a
preset sets its own).  CMU's licence allows redistributing what is derived from it;
HDM05 (CC BY-SA) is left out of the shipped files, and so is ``cmu_131``, the CMU subject
the tracking results are measured on, so that those figures stay on a recording no
training touched.  Each file's metadata holds its provenance (subjects, recordings,
frame rate, settings, kinetrack version): :func:`provenance`.  ``kinetrack fit
--pretrained --data DIR`` rebuilds them.

``kinetrack track`` and :class:`tracker.Tracker` use the preset's shipped prior when no
prior is given; a track at another frame rate than 30 frames/s is refused
(:func:`priors.base.check_frame_rate`).
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

__all__ = ["SHIPPED", "FPS", "HELD_OUT", "path", "load_pretrained", "provenance"]

DATA = Path(__file__).resolve().parent / "data"
#: Frame rate of every shipped prior.
FPS = 30.0
#: Prior name -> shipped file.
SHIPPED = {name: DATA / f"{name}_cmu_30fps.npz" for name in ("local", "limbs")}
#: CMU subjects kept out of the shipped priors (the held-out recordings of docs/results).
HELD_OUT = ("cmu_131",)


def path(name: str) -> Path | None:
    """The shipped file of the prior ``name``, or ``None`` when none ships (or it is missing)."""
    p = SHIPPED.get(name)
    return p if p is not None and p.is_file() else None


def load_pretrained(name: str, bones: Sequence[str] | None = None):
    """The shipped prior ``name``; ``ValueError`` naming what ships, ``FileNotFoundError``
    naming the rebuild command when the file is missing."""
    from priors.persist import load_prior

    if name not in SHIPPED:
        raise ValueError(f"no shipped prior {name!r}; kinetrack ships {', '.join(SHIPPED)}")
    if path(name) is None:
        raise FileNotFoundError(f"{SHIPPED[name]}: the shipped prior is missing; rebuild it with "
                                "kinetrack fit --pretrained --data DIR (the CMU subjects of a mocap corpus)")
    prior = load_prior(SHIPPED[name], bones=bones)
    if getattr(prior, "fps", None) is None:     # a diffusion stores no rate: the file's is known
        prior.fps = FPS
    return prior


def provenance(name: str) -> dict:
    """What the shipped prior ``name`` was fitted on and how (its metadata's ``provenance``)."""
    from priors.persist import read_metadata

    if path(name) is None:
        raise FileNotFoundError(f"no shipped prior {name!r} here")
    meta, _ = read_metadata(SHIPPED[name])
    return dict(meta.get("provenance") or {})
