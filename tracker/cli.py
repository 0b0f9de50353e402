"""The ``kinetrack`` command line.

    kinetrack data info PATH...              summary of recordings
    kinetrack data convert IN OUT            to .npz or .bvh
    kinetrack fit --prior gfmm --out M.npz   fit and save one prior
    kinetrack loglik --train S.. --test S..  the paper's log-likelihood table
    kinetrack track SEQUENCE --prior ...     track one recording against 2D keypoints
    kinetrack compare --train .. --test ..   every prior x particle count x scenario
    kinetrack demo                           the whole pipeline on built-in motions

Commands that learn from recordings read ``--data DIR`` (an ASF/AMC corpus with
``index.csv``, or any folder of supported files); without it they use the built-in
procedural motions of :mod:`tracker.synthetic`.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

__all__ = ["main"]


def _err(msg: str) -> None:
    print(f"kinetrack: error: {msg}", file=sys.stderr)


def _info(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _check_writable(path: str | None, what: str) -> Path | None:
    """Fail before any work if ``path`` cannot be written."""
    if path is None:
        return None
    p = Path(path)
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.exists():
        raise ValueError(f"{what}: directory {parent} does not exist")
    if p.is_dir():
        raise ValueError(f"{what}: {p} is a directory")
    try:
        with open(p, "ab"):
            pass
    except OSError as exc:
        raise ValueError(f"{what}: cannot write {p} ({exc.strerror})") from None
    return p


def load_recordings(data: str | None, subjects=None, fps: float = 30.0, seconds: float = 8.0,
                    progress: bool = True):
    """Recordings from ``data`` (a corpus folder), or the built-in procedural corpus."""
    if data is None:
        from tracker.synthetic import make_corpus

        seqs = make_corpus(seconds=seconds, fps=fps)
    else:
        from tracker.io import load_corpus

        root = Path(data)
        if not root.exists():
            raise FileNotFoundError(f"--data {data}: no such directory")
        seqs = load_corpus(root, subjects=None, progress=progress)
    from tracker.dataset import select_subjects

    return select_subjects(seqs, subjects)


def _prepared(seqs, fps, progress=True):
    from tracker.dataset import prepare

    out = []
    for i, s in enumerate(seqs):
        out.append(prepare(s, fps))
        if progress and len(seqs) > 20 and (i + 1) % 20 == 0:
            _info(f"  prepared {i + 1}/{len(seqs)} recordings")
    return out


# -- data ---------------------------------------------------------------------------
def cmd_data_info(args) -> int:
    from tracker.io import describe, load_sequence

    for path in args.paths:
        seq = load_sequence(path, fps=args.fps)
        d = describe(seq)
        if args.json:
            print(json.dumps(d, indent=2))
            continue
        print(f"{path}")
        print(f"  name {d['name']}  subject {d['subject'] or '-'}  action {d['action'] or '-'}")
        print(f"  frames {d['frames']}  fps {d['fps']:g}  duration {d['duration']:.2f} s")
        print(f"  pose manifold: S^1 x (S^2)^11, dimension {d['manifold_dim']} "
              f"(pose x velocity: {2 * d['manifold_dim']})")
        print("  bone lengths (m, median; range over frames):")
        for b, v in d["bone_lengths"].items():
            print(f"    {b:<10} {v:.4f}  ({d['bone_length_range'][b] * 1000:.1f} mm)")
        if d.get("issues"):
            print(f"  known issues: {d['issues']}")
    return 0


def cmd_data_convert(args) -> int:
    from tracker.io import convert

    out = convert(args.input, args.output, fps=args.fps)
    print(f"wrote {out}")
    return 0


# -- priors -------------------------------------------------------------------------
def cmd_fit(args) -> int:
    from tracker.dataset import pose_pairs
    from tracker.experiments import fit_prior

    out = _check_writable(args.out, "--out")
    if out.suffix != ".npz":
        raise ValueError("--out must end in .npz")
    seqs = load_recordings(args.data, args.subjects, args.fps)
    pairs = pose_pairs(_prepared(seqs, args.fps))
    _info(f"fitting {args.prior} on {len(pairs.poses)} pose pairs from {len(seqs)} recordings"
          + (f" ({pairs.n_dropped} implausible steps dropped)" if pairs.n_dropped else ""))
    prior = fit_prior(args.prior, pairs, fps=args.fps, subsample=args.subsample,
                      max_components=args.max_components, covariance=args.covariance,
                      seed=args.seed, verbose=1)
    prior.save(out)
    k = getattr(prior, "n_components_", None)
    print(f"wrote {out}" + (f" ({k} components)" if k else ""))
    return 0


def cmd_loglik(args) -> int:
    from tracker.experiments import format_table, loglik_table

    json_out = _check_writable(args.json, "--json")
    overlap = set(args.train) & set(args.test)
    if overlap:
        raise ValueError(f"subjects {sorted(overlap)} are in both --train and --test")
    seqs = load_recordings(args.data, list(args.train) + list(args.test), args.fps)
    train = _prepared([s for s in seqs if s.subject in set(args.train)], args.fps)
    test = _prepared([s for s in seqs if s.subject in set(args.test)], args.fps)
    rows, info = loglik_table(train, test, kinds=args.priors, fps=args.fps, subsample=args.subsample,
                              max_components=args.max_components, covariance=args.covariance,
                              seed=args.seed, verbose=1, log=_info)
    print(format_table(rows))
    if info["dropped_train"] or info["dropped_test"]:
        print(f"\nimplausible steps dropped: {info['dropped_train']} train, {info['dropped_test']} test")
    if json_out:
        json_out.write_text(json.dumps({"rows": [r.as_dict() for r in rows], **info,
                                        "train": args.train, "test": args.test, "fps": args.fps},
                                       indent=2))
        print(f"wrote {json_out}")
    return 0


# -- parser -------------------------------------------------------------------------
def _csv(kind):
    def parse(text):
        return [kind(x) for x in text.split(",") if x]
    return parse


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="kinetrack", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)

    data = sub.add_parser("data", help="inspect and convert recordings")
    dsub = data.add_subparsers(dest="data_command", required=True)
    info = dsub.add_parser("info", help="frames, fps, duration, subject, bone lengths")
    info.add_argument("paths", nargs="+")
    info.add_argument("--fps", type=float, default=None, help="frame rate of AMC files without an index")
    info.add_argument("--json", action="store_true", help="print JSON")
    info.set_defaults(func=cmd_data_info)
    conv = dsub.add_parser("convert", help="convert a recording to .npz or .bvh")
    conv.add_argument("input")
    conv.add_argument("output")
    conv.add_argument("--fps", type=float, default=None)
    conv.set_defaults(func=cmd_data_convert)

    def common_fit(q):
        q.add_argument("--data", default=None, help="corpus folder (default: built-in procedural motions)")
        q.add_argument("--fps", type=float, default=30.0, help="working frame rate (default 30)")
        q.add_argument("--subsample", type=float, default=1.0, help="fraction of pairs the GFMM is fitted on")
        q.add_argument("--max-components", type=int, default=None)
        q.add_argument("--covariance", choices=["block", "full", "diag"], default="block")
        q.add_argument("--seed", type=int, default=0)

    fit = sub.add_parser("fit", help="fit one prior and save it")
    common_fit(fit)
    fit.add_argument("--subjects", nargs="+", default=None)
    fit.add_argument("--prior", choices=["gfmm", "diffusion", "local"], required=True)
    fit.add_argument("--out", required=True)
    fit.set_defaults(func=cmd_fit)

    ll = sub.add_parser("loglik", help="held-out log-likelihood of every prior (paper Table 2)")
    common_fit(ll)
    ll.add_argument("--train", nargs="+", required=True)
    ll.add_argument("--test", nargs="+", required=True)
    ll.add_argument("--priors", type=_csv(str), default=["diffusion", "local", "gfmm"])
    ll.add_argument("--json", default=None)
    ll.set_defaults(func=cmd_loglik)

    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError) as exc:
        _err(str(exc))
        return 2
    except KeyboardInterrupt:
        _err("interrupted")
        return 130


if __name__ == "__main__":
    sys.exit(main())
