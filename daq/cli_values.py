"""Typed command-line values: argparse `type=` functions that refuse a bad value with one line.

Every room's cli.py uses these for its numeric options, so `--seed -1`, `--timeout -1` or `--speed nan`
are refused by the parser (exit 2, "rhhi ...: error: argument --speed: expected a number > 0, got 'nan'")
rather than silently replaced or failing somewhere deep inside the command.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable

SEED_MAX = 2**32 - 1  # numpy's legacy seeds and most generators take 32 bits


def _bounds_text(kind: str, low: float | None, high: float | None, low_open: bool) -> str:
    def show(x: float) -> str:
        return str(x) if isinstance(x, int) else f"{x:g}"

    if low is not None and high is not None:
        return f"{kind} in {'(' if low_open else '['}{show(low)}, {show(high)}]"
    if low is not None:
        return f"{kind} {'>' if low_open else '>='} {show(low)}"
    if high is not None:
        return f"{kind} <= {show(high)}"
    return kind


def integer(low: int | None = None, high: int | None = None, what: str = "an integer") -> Callable[[str], int]:
    """An int within [low, high] (either end may be open-ended)."""
    expected = _bounds_text(what, low, high, False)

    def parse(text: str) -> int:
        try:
            value = int(text, 10)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}") from None
        if (low is not None and value < low) or (high is not None and value > high):
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}")
        return value

    parse.__name__ = "integer"
    return parse


def number(
    low: float | None = None, high: float | None = None, *, low_open: bool = False, what: str = "a number"
) -> Callable[[str], float]:
    """A finite float within the bounds (low_open: strictly above low)."""
    expected = _bounds_text(what, low, high, low_open)

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}") from None
        too_low = low is not None and (value <= low if low_open else value < low)
        if not math.isfinite(value) or too_low or (high is not None and value > high):
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}")
        return value

    parse.__name__ = "number"
    return parse


seed = integer(0, SEED_MAX, "a seed")
positive_int = integer(1)
positive_seconds = number(0.0, low_open=True, what="a number of seconds")
speed_factor = number(0.0, 1000.0, low_open=True, what="a speed factor")
