"""Where the independent runs of a grid are computed: in this process, in worker
processes of this machine (``--jobs J``), or on a Dask cluster (``--scheduler``).

:func:`run_tasks` calls ``fn(item)`` for every item and hands each result to ``done``
as it arrives, in whatever order the runs finish; the caller orders them.  The results
do not depend on the schedule: every run draws from its own seeded stream.

A worker process that dies (killed, out of memory) loses only the runs it held: each is
retried once on a fresh worker (with ``--jobs``, in a process of its own, so a neighbour
that killed the pool is not blamed), and a run lost twice is reported through
``failed`` instead of stopping the grid.  An exception raised *by* a run (bad input, a bug) stops
the grid as it would in one process.  On Ctrl-C the workers are stopped and
``KeyboardInterrupt`` propagates once every finished run has been handed over.

``--scheduler dask`` starts a ``dask.distributed.LocalCluster`` of ``jobs`` single-
threaded worker processes on this machine; ``--scheduler tcp://HOST:PORT`` uses a
running cluster (its scheduler's own ``distributed.scheduler.allowed-failures`` then
says how often a run lost with its worker is retried).  Dask is an optional extra:
``pip install 'kinetrack[dask]'``.
"""
from __future__ import annotations

import contextlib
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Callable, Iterator, Sequence

__all__ = ["check_scheduler", "open_scheduler", "run_tasks", "worker_setup"]

#: How often a run whose worker died is run again before it is reported as failed
#: (``distributed.scheduler.allowed-failures`` of a local Dask cluster).
RETRIES = 1


def worker_setup() -> None:
    """A worker runs its compiled loops on one thread (the processes already use the
    cores, and threads of several processes on the same cores wait for each other at
    every parallel loop), and leaves Ctrl-C to the parent, which stops the workers
    itself: a terminal's interrupt reaches the whole process group, and each worker
    would otherwise print its own traceback."""
    import signal

    import numba

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    numba.set_num_threads(1)


def _call_in_worker(fn: Callable, item: Any) -> Any:
    """``fn(item)`` on a Dask worker, set up as :func:`worker_setup` sets up a process."""
    import numba

    numba.set_num_threads(1)
    return fn(item)


def check_scheduler(text: str | None) -> str | None:
    """``None``, ``"dask"`` or a ``tcp://HOST:PORT`` address; ``ValueError`` otherwise,
    and when Dask is not installed."""
    if text is None:
        return None
    if text != "dask" and not (text.startswith("tcp://") and ":" in text[len("tcp://"):]):
        raise ValueError(f"--scheduler: expected 'dask' or tcp://HOST:PORT, got {text!r}")
    try:
        import distributed  # noqa: F401
    except ImportError:
        raise ValueError("--scheduler needs Dask: pip install 'kinetrack[dask]'") from None
    return text


@contextlib.contextmanager
def open_scheduler(scheduler: str | None, jobs: int, timeout: float = 3.0) -> Iterator[Any]:
    """A connected ``dask.distributed.Client`` for ``scheduler`` (``None``: yields
    ``None``), closed (with its local cluster) on exit.

    Connects at once, so an unreachable address fails before any work:
    ``ValueError`` naming the address.
    """
    if check_scheduler(scheduler) is None:
        yield None
        return
    import logging

    import dask
    from distributed import Client, LocalCluster

    cluster = None
    try:
        if scheduler == "dask":
            # one run at a time per single-threaded worker (worker-saturation 1): a worker
            # that dies then holds only the run that killed it, not a queued neighbour
            with dask.config.set({"distributed.scheduler.allowed-failures": RETRIES,
                                  "distributed.scheduler.worker-saturation": 1.0}):
                cluster = LocalCluster(n_workers=max(int(jobs), 1), threads_per_worker=1, processes=True,
                                       dashboard_address=None, silence_logs=logging.ERROR)
            client = Client(cluster, timeout=timeout)
        else:
            try:
                client = Client(scheduler, timeout=timeout)
            except (OSError, TimeoutError) as exc:
                raise ValueError(f"--scheduler {scheduler}: cannot reach the scheduler ({exc})") from None
    except BaseException:
        if cluster is not None:
            cluster.close()
        raise
    try:
        yield client
    finally:
        with contextlib.suppress(Exception):
            client.close()
        if cluster is not None:
            with contextlib.suppress(Exception):
                cluster.close()


def _stop_pool(ex: ProcessPoolExecutor, futures) -> None:
    """Cancel what has not started and end the workers now."""
    for f in futures:
        f.cancel()
    for proc in list((getattr(ex, "_processes", None) or {}).values()):
        proc.terminate()
    ex.shutdown(wait=False, cancel_futures=True)


_STARTED = None       # in a worker process: the queue it reports the runs it starts on


def _setup_tracked(queue) -> None:
    global _STARTED
    _STARTED = queue
    worker_setup()


def _tracked(fn: Callable, i: int, item: Any) -> Any:
    """``fn(item)``, first telling the parent that run ``i`` started (so that when a
    worker dies the parent knows which runs it held)."""
    _STARTED.put(i)
    return fn(item)


def _run_alone(fn, item) -> tuple[bool, Any]:
    """``fn(item)`` in a worker process of its own: ``(True, result)``, or ``(False,
    None)`` when that worker died too."""
    ex = ProcessPoolExecutor(max_workers=1, initializer=worker_setup)
    fut = ex.submit(fn, item)
    try:
        return True, fut.result()
    except BrokenProcessPool:
        return False, None
    except BaseException:
        _stop_pool(ex, [fut])
        raise
    finally:
        ex.shutdown(wait=False, cancel_futures=True)


def _run_processes(fn, items, todo, jobs, done, failed) -> None:
    """Worker processes.  When a worker dies the pool is lost; it is made anew for the
    runs that had not started, and each run that was running then (it, or a neighbour
    in another worker, killed the pool) is retried once in a process of its own: only a
    run that dies alone as well is reported failed."""
    import multiprocessing

    pending = list(todo)
    while pending:
        started = multiprocessing.SimpleQueue()
        ex = ProcessPoolExecutor(max_workers=jobs, initializer=_setup_tracked, initargs=(started,))
        futs = {ex.submit(_tracked, fn, i, items[i]): i for i in pending}
        lost = []
        try:
            for f in as_completed(futs):
                i = futs[f]
                try:
                    result = f.result()
                except BrokenProcessPool:
                    lost.append(i)
                    continue
                done(i, result)
        except BaseException:
            _stop_pool(ex, futs)
            raise
        ex.shutdown(wait=True, cancel_futures=True)
        held = set()
        while not started.empty():
            held.add(started.get())
        suspects = sorted(set(lost) & held)
        pending = sorted(set(lost) - held)
        for i in suspects:
            ok, result = _run_alone(fn, items[i])
            if ok:
                done(i, result)
            else:
                failed(i, "its worker process died twice, the second time running alone")


def _run_dask(client, fn, items, todo, done, failed) -> None:
    from distributed import as_completed as dask_completed

    futs = {}
    for i in todo:
        futs[client.submit(_call_in_worker, fn, items[i], pure=False)] = i
    try:
        for f in dask_completed(list(futs)):
            i = futs[f]
            if f.status == "error":
                exc = f.exception()
                if type(exc).__name__ == "KilledWorker":
                    failed(i, f"its worker died ({exc})")
                    continue
                raise exc
            done(i, f.result())
    except BaseException:
        client.cancel(list(futs))
        raise


def run_tasks(fn: Callable[[Any], Any], items: Sequence[Any], todo: Sequence[int], *, jobs: int = 1,
              client=None, done: Callable[[int, Any], None],
              failed: Callable[[int, str], None] | None = None) -> None:
    """Run ``fn(items[i])`` for every ``i`` in ``todo`` (module docstring).

    ``client`` (from :func:`open_scheduler`) runs them on Dask; otherwise ``jobs > 1``
    runs them in that many worker processes, ``jobs <= 1`` here.  ``done(i, result)``
    is called in this process as each finishes; ``failed(i, reason)`` for a run lost
    with its worker more than :data:`RETRIES` times (default: raise ``RuntimeError``).
    """
    def lost(i: int, reason: str) -> None:
        if failed is None:
            raise RuntimeError(f"run {i}: {reason}")
        failed(i, reason)

    if client is not None:
        _run_dask(client, fn, items, todo, done, lost)
    elif jobs <= 1:
        for i in todo:
            done(i, fn(items[i]))
    else:
        _run_processes(fn, items, todo, jobs, done, lost)
