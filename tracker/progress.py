"""Progress on stderr for anything longer than a few seconds, drawn by tqdm.

tqdm rather than a bar of our own: it handles terminals and logs (a redrawn line on a
terminal, sparse lines in a file), rates and remaining time.
"""
from __future__ import annotations

import sys
from typing import Callable, Iterable, TypeVar

__all__ = ["progress_bar", "progress"]

T = TypeVar("T")


def _bar(label: str, total: int | None, unit: str):
    from tqdm import tqdm

    tty = sys.stderr.isatty()
    return tqdm(total=total, desc=label, unit=unit, file=sys.stderr, dynamic_ncols=tty, leave=True,
                mininterval=0.2 if tty else 10.0, ascii=not tty)


def progress_bar(label: str, unit: str = "run") -> Callable[[int, int], None]:
    """A callback ``show(done, total)`` that draws one bar, for loops that report how far
    they are (``tracker.app.tracking.run_grid``'s ``on_result``, the filter's ``progress``);
    the bar closes when ``done`` reaches ``total``."""
    state: dict = {}

    def show(done: int, total: int) -> None:
        bar = state.get("bar")
        if bar is None:
            bar = state["bar"] = _bar(label, total, unit)
        if bar.total != total:
            bar.total = total
        bar.update(done - bar.n)
        if done >= total:
            bar.close()
            state.pop("bar")

    return show


def progress(items: Iterable[T], label: str, total: int | None = None, unit: str = "file") -> Iterable[T]:
    """``items``, drawing one bar as they are consumed."""
    bar = _bar(label, total if total is not None else (len(items) if hasattr(items, "__len__") else None), unit)
    try:
        for item in items:
            yield item
            bar.update(1)
    finally:
        bar.close()
