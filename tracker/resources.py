"""What a tracking setting needs from the machine, checked before anything is allocated.

``--particles 10000000000`` should not end in numpy's ``_ArrayMemoryError`` traceback
minutes into a run: :func:`check_memory` compares a setting's peak memory with what the
machine has free and refuses, in one line, a setting that cannot fit.

The estimate is measured, not derived: the peak resident memory of ``kinetrack track``
(partitioned proposal, moves, 4 cameras, 15 joints) grows by about 11–12.5 kB per particle
between 2,000 and 60,000 particles (222 MB at 2,000, 446 MB at 20,000, 901 MB at
60,000), of which the projections and residuals per camera are most; a bootstrap filter
needs about half.  :data:`BYTES_PER_PARTICLE` and :data:`BYTES_PER_CAMERA` are that slope
rounded up; a particle history (``keep_history``, the particle smoother) adds
:data:`HISTORY_BYTES` per particle and frame, and the skeleton fit of ``--smooth bundle``
(:mod:`tracker.bundle`) :data:`BUNDLE_BYTES` per frame (its peak traced allocation was
150 kB a frame at 600 and at 1,800 frames, four cameras) of one window of
:data:`BUNDLE_WINDOW` frames at most: a longer track is fitted a window at a time.
"""
from __future__ import annotations

import os

__all__ = ["memory_needed", "memory_available", "check_memory"]

BASE_BYTES = 300 * 2**20          # the interpreter, numpy, numba's compiled loops, a prior
BYTES_PER_PARTICLE = 1024         # state: root, bone directions, two frames before, weights
BYTES_PER_CAMERA = 3 * 1024       # per particle and camera: projections, residuals, temporaries
HISTORY_BYTES = 640               # per particle and frame kept: directions, root, weight
BUNDLE_BYTES = 160 * 1024         # per frame of the skeleton fit: Jacobian, banded normal matrix
#: Frames of the skeleton fit at once (a minute at 30 Hz, about 290 MB), and the frames
#: two windows share (:func:`tracker.bundle.bundle_adjust`).
BUNDLE_WINDOW = 1800
WINDOW_OVERLAP = 60


def memory_needed(n_particles: int, n_cameras: int, n_frames: int = 0, keep_history: bool = False,
                  bundle: bool = False) -> int:
    """Estimated peak bytes of tracking with ``n_particles`` against ``n_cameras`` (and
    with ``bundle``, fitting the skeleton to ``n_frames`` after, :data:`BUNDLE_WINDOW` at
    most at once; the two do not overlap)."""
    n = int(n_particles)
    per = BYTES_PER_PARTICLE + BYTES_PER_CAMERA * max(int(n_cameras), 1)
    if keep_history:
        per += HISTORY_BYTES * max(int(n_frames), 1)
    return BASE_BYTES + max(n * per, _bundle_bytes(n_frames) if bundle else 0)


def _bundle_bytes(n_frames: int) -> int:
    return BUNDLE_BYTES * min(int(n_frames), BUNDLE_WINDOW)


def _read_int(path: str) -> int | None:
    try:
        with open(path, encoding="ascii") as f:
            text = f.read().strip()
    except OSError:
        return None
    return int(text) if text.isdigit() else None


def memory_available() -> int | None:
    """Bytes this process can still use: the smaller of the system's available memory
    (``MemAvailable`` in ``/proc/meminfo``, else physical pages) and a cgroup limit less
    its current use; ``None`` when neither can be read."""
    free = None
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    free = int(line.split()[1]) * 1024
                    break
    except (OSError, ValueError, IndexError):
        pass
    if free is None:
        try:
            free = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError, AttributeError):
            free = None
    limit, used = _read_int("/sys/fs/cgroup/memory.max"), _read_int("/sys/fs/cgroup/memory.current")
    if limit is not None and used is not None:
        free = limit - used if free is None else min(free, limit - used)
    return free


def _gib(n: float) -> str:
    return f"{n / 2**30:,.1f} GiB" if n >= 2**30 else f"{n / 2**20:,.0f} MiB"


def check_memory(n_particles: int, n_cameras: int, what: str = "n_particles", n_frames: int = 0,
                 keep_history: bool = False, copies: int = 1, bundle: bool = False) -> int:
    """Raise ``ValueError`` naming ``what`` when the setting needs more memory than is free.

    ``copies`` runs at once (``compare --jobs``) each need their own.  Returns the
    estimate in bytes.  Nothing is refused when the free memory cannot be read.
    """
    need = memory_needed(n_particles, n_cameras, n_frames, keep_history, bundle) * max(int(copies), 1)
    free = memory_available()
    if free is not None and need > free:
        jobs = f" for {copies} jobs at once" if copies > 1 else ""
        if bundle and BASE_BYTES + _bundle_bytes(n_frames) > memory_needed(n_particles, n_cameras, n_frames,
                                                                           keep_history):
            raise ValueError(f"--smooth bundle: fitting the skeleton to {min(int(n_frames), BUNDLE_WINDOW)} frames "
                             f"at once needs about {_gib(need)}{jobs}, and {_gib(free)} of memory is free; "
                             "use --smooth forward-backward")
        raise ValueError(f"{what} {n_particles}: tracking needs about {_gib(need)}{jobs}, and {_gib(free)} "
                         "of memory is free; use fewer particles")
    return need
