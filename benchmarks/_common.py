"""What the benchmark scripts share: the corpus location and the BLAS switch."""
from __future__ import annotations

import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def corpus_root() -> Path:
    """The shared corpus (``$KINETRACK_DATA`` or ``../shared/data/mocap``); exit if absent."""
    from tracker.data.io import default_data_root

    root = default_data_root()
    if root is None or not root.is_dir():
        sys.exit(f"no corpus at {root or ROOT.parent / 'shared' / 'data' / 'mocap'} (set KINETRACK_DATA)")
    return root


def reexec_without_coretype(script: str) -> None:
    """Run ``script`` again with ``OPENBLAS_CORETYPE`` and ``OPENBLAS_L2_SIZE`` unset (and
    say so), dropping ``--fast-blas`` from its arguments; return if neither is set."""
    if "OPENBLAS_CORETYPE" not in os.environ and "OPENBLAS_L2_SIZE" not in os.environ:
        return
    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE")}
    print("re-running with OPENBLAS_CORETYPE and OPENBLAS_L2_SIZE unset", flush=True)
    argv = [a for a in sys.argv[1:] if a != "--fast-blas"]
    os.execve(sys.executable, [sys.executable, script] + argv, env)
