"""Argument types of the ``exo`` commands: finite, bounded numbers, refused at the parser.

``argparse`` prints the message of an :class:`argparse.ArgumentTypeError` after the option's
name, with the usage, and exits with code 2::

    exo evaluate: error: argument --duration: 'inf' is not finite: expected a number of
    seconds in (0, 600]

The bounds here are the command line's (what a run of one command may ask for); the library
checks its own limits too. Values are never clipped: a value out of bounds is refused.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from typing import NoReturn

from exo_pin.conventions import CYCLE_DURATION_RANGE, MAX_EPISODE_DURATION
from exo_pin.gait.trajectory import MAX_HARMONICS

__all__ = [
    "MAX_CYCLE_DURATION",
    "MAX_EPISODE_DURATION",
    "MAX_HARMONICS",
    "MAX_IDENTIFY_DURATION",
    "MAX_SUBJECTS",
    "MAX_TRAIN_STEPS",
    "MIN_CYCLE_DURATION",
    "bounded_int",
    "finite_float",
    "optional",
    "Parser",
]

# The library's own limits, refused already at the parser (one source of truth):
# the longest episode [s], the stride range [s] and the most low-pass harmonics.
MAX_CYCLE_DURATION = CYCLE_DURATION_RANGE[1]
MIN_CYCLE_DURATION = CYCLE_DURATION_RANGE[0]
#: Most evaluation episodes (``--subjects``) in one command.
MAX_SUBJECTS = 10_000
#: Most training steps (transitions) asked of one ``exo train`` run.
MAX_TRAIN_STEPS = 100_000_000
#: Longest simulated identification run [s].
MAX_IDENTIFY_DURATION = 3600.0


def _interval(low: float | None, high: float | None, low_open: bool, high_open: bool) -> str:
    left = "(" if low_open or low is None else "["
    right = ")" if high_open or high is None else "]"
    lo = "-inf" if low is None else f"{low:g}"
    hi = "inf" if high is None else f"{high:g}"
    return f"{left}{lo}, {hi}{right}"


def finite_float(
    low: float | None = None,
    high: float | None = None,
    *,
    low_open: bool = False,
    high_open: bool = False,
    unit: str = "",
) -> Callable[[str], float]:
    """An argparse ``type=``: a finite float in ``[low, high]`` (open ends where asked).

    Args:
        low: Lower bound, or ``None`` for none.
        high: Upper bound, or ``None`` for none.
        low_open: Exclude ``low`` itself.
        high_open: Exclude ``high`` itself.
        unit: The unit, for the message (``"s"``, ``"Hz"``, ``"deg"``).

    Returns:
        The conversion function; it raises :class:`argparse.ArgumentTypeError` naming the value
        and the interval.
    """
    interval = _interval(low, high, low_open, high_open)
    expected = f"expected a finite number in {interval}" + (f" {unit}" if unit else "")

    def convert(text: str) -> float:
        try:
            if "_" in text:  # float('1_0') is 10.0: a typo on a command line
                raise ValueError(text)
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number: {expected}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{text!r} is not finite: {expected}")
        too_low = low is not None and (value < low or (low_open and value == low))
        too_high = high is not None and (value > high or (high_open and value == high))
        if too_low or too_high:
            raise argparse.ArgumentTypeError(f"{text!r} is out of range: {expected}")
        return value

    convert.__name__ = "finite number"
    return convert


def bounded_int(low: int | None = None, high: int | None = None) -> Callable[[str], int]:
    """An argparse ``type=``: an integer in ``[low, high]`` (``None``: unbounded on that side).

    Integers are written in decimal (``1000``, ``-3``); ``1e9`` and ``2.5`` are refused.
    """
    if low is not None and high is not None:
        expected = f"expected an integer in [{low}, {high}]"
    elif low is not None:
        expected = f"expected an integer >= {low}"
    elif high is not None:
        expected = f"expected an integer <= {high}"
    else:
        expected = "expected an integer"

    def convert(text: str) -> int:
        try:
            value = int(text.strip().replace("_", "x"))  # '1_0' is not 10 on a command line
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer: {expected}") from None
        if (low is not None and value < low) or (high is not None and value > high):
            raise argparse.ArgumentTypeError(f"{text!r} is out of range: {expected}")
        return value

    convert.__name__ = "integer"
    return convert


def optional(convert: Callable[[str], float | int], word: str = "none") -> Callable[[str], object]:
    """An argparse ``type=`` accepting ``word`` (``"none"``, any case) as ``None``."""

    def wrapped(text: str) -> object:
        return None if text.strip().lower() == word else convert(text)

    wrapped.__name__ = getattr(convert, "__name__", "value")
    return wrapped


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line: ``exo CMD: error: MESSAGE (see --help)``.

    argparse's default prints the whole usage block before the error; the ``exo`` commands print
    only the error (and exit with code 2, as argparse does), so every refusal is one line.
    """

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")
