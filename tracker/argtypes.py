"""Typed command-line values: each option refuses a value outside its range as it is
parsed, before any work, and argparse names the option in the message
(``argument --seed: must be at least 0, got -1``)."""
from __future__ import annotations

import argparse
import math
from typing import Any, Callable

__all__ = ["integer", "real", "integers", "reals", "floor", "checked"]


def _range_text(lo, hi, lo_open, hi_open) -> str:
    if lo is not None and hi is not None:
        return f"in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
    if lo is not None:
        return f"{'above' if lo_open else 'at least'} {lo:g}"
    return f"{'below' if hi_open else 'at most'} {hi:g}"


def _checked(kind: type, lo, hi, lo_open: bool, hi_open: bool) -> Callable[[str], float]:
    noun = "an integer" if kind is int else "a number"

    def parse(text: str):
        try:
            value = kind(text)
        except (TypeError, ValueError):
            raise argparse.ArgumentTypeError(f"expected {noun}, got {text!r}") from None
        if kind is float and not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
        if ((lo is not None and (value < lo or (lo_open and value == lo)))
                or (hi is not None and (value > hi or (hi_open and value == hi)))):
            raise argparse.ArgumentTypeError(f"must be {_range_text(lo, hi, lo_open, hi_open)}, got {text}")
        return value

    parse.__name__ = kind.__name__
    return parse


def integer(lo: int | None = None, hi: int | None = None) -> Callable[[str], int]:
    """An ``int`` option in ``[lo, hi]`` (either bound may be open-ended: ``None``)."""
    return _checked(int, lo, hi, False, False)


def real(lo: float | None = None, hi: float | None = None, lo_open: bool = False,
         hi_open: bool = False) -> Callable[[str], float]:
    """A finite ``float`` option between ``lo`` and ``hi`` (``lo_open``/``hi_open``
    exclude the bound itself)."""
    return _checked(float, lo, hi, lo_open, hi_open)


def _listed(one: Callable[[str], float]) -> Callable[[str], list]:
    def parse(text: str) -> list:
        items = [x for x in text.split(",") if x]
        if not items:
            raise argparse.ArgumentTypeError("give at least one value")
        return [one(x) for x in items]

    return parse


def integers(lo: int | None = None, hi: int | None = None) -> Callable[[str], list[int]]:
    """A comma-separated list of :func:`integer` values."""
    return _listed(integer(lo, hi))


def reals(lo: float | None = None, hi: float | None = None, lo_open: bool = False,
          hi_open: bool = False) -> Callable[[str], list[float]]:
    """A comma-separated list of :func:`real` values."""
    return _listed(real(lo, hi, lo_open, hi_open))


def checked(check: Callable[[str], Any], option: str) -> Callable[[str], Any]:
    """An ``argparse`` type of a ``check`` that raises ``ValueError`` in the command
    line's words (``"--smooth: ..."``): its value, or its message as the argument's
    error (argparse names the option itself, so ``"OPTION: "`` is dropped)."""
    def parse(text: str):
        try:
            return check(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc).removeprefix(f"{option}: ")) from None

    return parse


def floor(text: str) -> str:
    """A ground plane ``AXIS=HEIGHT`` (:meth:`observations.floor.Floor.parse`), kept as
    its canonical text (``"y=0"``)."""
    from observations.floor import Floor

    return checked(lambda t: str(Floor.parse(t)), "--floor")(text)
