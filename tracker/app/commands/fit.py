"""``kinetrack fit --prior NAME --out MODEL.npz``: fit one prior and save it; ``kinetrack
fit --pretrained --data DIR``: rebuild the shipped priors (:mod:`priors.pretrained`)."""
from __future__ import annotations

import argparse

from tracker.app.console import check_writable, info
from tracker.app.fitting import describe_provenance, fit_named_prior, load_recordings, prepared
from tracker.app.options import FitOptions, OutputOptions, PriorOptions, SubjectOptions

__all__ = ["add_parser", "run"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``fit`` on an ``argparse`` sub-parser set."""
    p = subparsers.add_parser("fit", help="fit one prior and save it")
    FitOptions.add_to(p)
    SubjectOptions.add_to(p, "subjects")
    PriorOptions.add_to(p, "prior", "pretrained", "momentum_reset")
    OutputOptions.add_to(p, "model")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Fit and save ``--prior`` (or the shipped priors with ``--pretrained``); 0.

    Raises
    ------
    ValueError
        A prior that cannot be saved, a missing ``--prior`` or ``--out``, an ``--out``
        not ending in ``.npz``.
    """
    from tracker.loglik import MOMENTUM
    from tracker.presets import SAVABLE_PRIORS

    fit, prior = FitOptions.from_args(args), PriorOptions.from_args(args)
    model = OutputOptions.from_args(args).model
    if prior.pretrained:
        return _fit_pretrained(fit, prior, model)
    if prior.prior is None or model is None:
        raise ValueError("fit needs --prior NAME and --out MODEL.npz (or --pretrained)")
    if prior.prior.removesuffix(MOMENTUM) not in SAVABLE_PRIORS:
        raise ValueError(f"--prior: cannot fit and save {prior.prior!r}; choose from {SAVABLE_PRIORS}, "
                         f"each optionally with {MOMENTUM!r} (a second-order prior)")
    out = check_writable(model, "--out")
    if out.suffix != ".npz":
        raise ValueError("--out must end in .npz")
    seqs = load_recordings(fit.data, SubjectOptions.from_args(args).subjects, fit.fps)
    info(f"{len(seqs)} recordings")
    fitted = fit_named_prior(prior.prior, prepared(seqs, fit.fps), fit, reset=prior.momentum_reset, tracking=False)
    fitted.save(out)
    k = getattr(getattr(fitted, "first_", fitted), "n_components_", None)
    print(f"wrote {out}" + (f" ({k} components)" if k else ""))
    return 0


def _fit_pretrained(fit: FitOptions, prior: PriorOptions, model: str | None) -> int:
    """Every shipped prior (:data:`priors.pretrained.SHIPPED`), rebuilt from the CMU
    subjects of ``--data`` but the held-out ones, saved with its provenance."""
    import platform
    from importlib.metadata import PackageNotFoundError, version

    from priors.persist import save_prior
    from priors.pretrained import FPS, HELD_OUT, SHIPPED
    from tracker.data.dataset import pose_pairs

    if fit.data is None:
        raise ValueError("--pretrained: give --data DIR, a mocap corpus with CMU subjects (cmu_*)")
    if prior.prior is not None or fit.fps != FPS or model is not None:
        raise ValueError(f"--pretrained fixes the priors ({', '.join(SHIPPED)}), the frame rate ({FPS:g}) and "
                         "the files (priors/data/); leave out --prior, --fps and --out")
    outs = {name: check_writable(str(path), "--pretrained") for name, path in SHIPPED.items()}
    seqs = [s for s in load_recordings(fit.data, None, fit.fps)
            if s.subject.startswith("cmu_") and s.subject not in HELD_OUT]
    if not seqs:
        raise ValueError(f"--data {fit.data}: no CMU recordings (subjects cmu_*) outside {list(HELD_OUT)}")
    subjects = sorted({s.subject for s in seqs})
    info(f"fitting the shipped priors on {len(seqs)} recordings of {len(subjects)} CMU subjects "
         f"({', '.join(subjects)}; held out: {', '.join(HELD_OUT)})")
    train = prepared(seqs, fit.fps)
    try:
        kt = version("kinetrack")
    except PackageNotFoundError:
        kt = "unknown"
    for name, out in outs.items():
        fitted = fit_named_prior(name, train, fit, reset=prior.momentum_reset, tracking=False)
        prov = {"prior": name, "fps": fit.fps, "subjects": subjects, "held_out": list(HELD_OUT),
                "recordings": [s.name for s in seqs], "pairs": int(len(pose_pairs(train).poses)),
                "seed": fit.seed, "data": "CMU motion capture (mocap.cs.cmu.edu; free to use)",
                "kinetrack": kt, "python": platform.python_version(),
                "command": "kinetrack fit --pretrained --data DIR"}
        save_prior(fitted, out, provenance=prov)
        print(f"wrote {out} ({describe_provenance(prov)})")
    return 0
