"""``kinetrack data info PATH...`` and ``kinetrack data convert IN OUT``: a summary of
recordings, and a recording converted to ``.npz`` or ``.bvh``."""
from __future__ import annotations

import argparse
import json

from tracker.argtypes import real

__all__ = ["add_parser", "run_info", "run_convert"]

_AMC_FPS = ("frame rate of AMC files without an index; it overrides what a file or its index says "
            "(default: theirs)")


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``data`` and its two commands on an ``argparse`` sub-parser set."""
    data = subparsers.add_parser("data", help="inspect and convert recordings")
    sub = data.add_subparsers(dest="data_command", required=True, help="what to do with the recordings")
    info = sub.add_parser("info", help="frames, fps, duration, subject, bone lengths")
    info.add_argument("paths", nargs="+", help="recordings (.amc, .bvh, .cdf, .npz)")
    info.add_argument("--fps", type=real(0, lo_open=True), default=None, help=_AMC_FPS)
    info.add_argument("--json", action="store_true", help="print JSON")
    info.set_defaults(func=run_info)
    conv = sub.add_parser("convert", help="convert a recording to .npz or .bvh")
    conv.add_argument("input", help="a recording (.amc, .bvh, .cdf, .npz)")
    conv.add_argument("output", help="the file to write: .npz or .bvh")
    conv.add_argument("--fps", type=real(0, lo_open=True), default=None, help=_AMC_FPS)
    conv.set_defaults(func=run_convert)
    return data


def run_info(args: argparse.Namespace) -> int:
    """Print each recording's summary (:func:`tracker.data.io.describe`); 0."""
    from tracker.data.io import describe, load_sequence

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


def run_convert(args: argparse.Namespace) -> int:
    """Convert ``args.input`` to ``args.output`` (:func:`tracker.data.io.convert`); 0."""
    from tracker.data.io import convert

    out = convert(args.input, args.output, fps=args.fps)
    print(f"wrote {out}")
    return 0
