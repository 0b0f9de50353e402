"""Time reading the whole shared corpus: without cache, cold cache, warm cache.

    python benchmarks/corpus.py [ROOT] [--repeat N]

ROOT defaults to ``$KINETRACK_DATA`` or ``../shared/data/mocap``.  The cache used here is
a fresh temporary directory (``KINETRACK_CACHE`` is set for this process only), so the
user's cache is neither used nor touched.  The process environment is otherwise left
as it is (``OPENBLAS_CORETYPE`` is reported, not changed; the reader does not use BLAS
beyond small 3x3 products).
"""
from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tracker.data.io import default_data_root, load_corpus, read_index  # noqa: E402


def timed(root: Path) -> tuple[float, int, int]:
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        seqs = load_corpus(root)
    return time.perf_counter() - t0, len(seqs), sum(s.n_frames for s in seqs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("root", nargs="?", default=None)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    root = Path(args.root) if args.root else default_data_root()
    if root is None or not root.is_dir():
        sys.exit("no corpus found: pass ROOT or set KINETRACK_DATA")
    print(f"corpus: {root}")
    print(f"machine: {platform.machine()}, {os.cpu_count()} cpus, python {platform.python_version()}, "
          f"numpy {np.__version__}, OPENBLAS_CORETYPE={os.environ.get('OPENBLAS_CORETYPE', '(unset)')}")
    with tempfile.TemporaryDirectory() as tmp:
        rows = []
        os.environ["KINETRACK_CACHE"] = "off"
        for _ in range(args.repeat):
            rows.append(("no cache", *timed(root)))
        os.environ["KINETRACK_CACHE"] = tmp
        rows.append(("cold cache", *timed(root)))
        for _ in range(args.repeat):
            rows.append(("warm cache", *timed(root)))
        size = sum(p.stat().st_size for p in Path(tmp).rglob("*.npz"))
    for label in ("no cache", "cold cache", "warm cache"):
        ts = [r[1] for r in rows if r[0] == label]
        n_seq, n_frames = next((r[2], r[3]) for r in rows if r[0] == label)
        print(f"{label:>10}: {min(ts):6.2f} s best, {np.median(ts):6.2f} s median of {len(ts)} "
              f"({n_seq} sequences, {n_frames} frames, {n_frames / min(ts):,.0f} frames/s)")
    print(f"cache size: {size / 1e6:.1f} MB")
    if (root / "index.csv").is_file():
        listed = sum(e.frames or 0 for e in read_index(root).values())
        n_frames = rows[0][3]
        print(f"index lists {listed} frames; read {n_frames} ({listed - n_frames} truncated last "
              "frames dropped)")


if __name__ == "__main__":
    main()
