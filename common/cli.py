"""Small pieces shared by the command lines: one-line argument errors and numeric
argument types that reject NaN, infinities and out-of-range values by name."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from typing import NoReturn


class OneLineParser(argparse.ArgumentParser):
    """argparse whose errors are one line on stderr (exit 2), as docs/interfaces.md asks."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


def float_list(count: int, name: str) -> Callable[[str], tuple[float, ...]]:
    """An argparse type for ``count`` comma-separated finite numbers."""

    def parse(text: str) -> tuple[float, ...]:
        try:
            values = tuple(float(v) for v in text.split(","))
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{name} must be {count} comma-separated numbers, got {text!r}"
            ) from None
        if len(values) != count or not all(math.isfinite(v) for v in values):
            raise argparse.ArgumentTypeError(
                f"{name} must be {count} finite comma-separated numbers, got {text!r}"
            )
        return values

    return parse


def finite_float(text: str) -> float:
    """An argparse type for one finite number."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"not a finite number: {text!r}")
    return value


def bounded_float(
    low: float, high: float, *, low_open: bool = True, high_open: bool = False
) -> Callable[[str], float]:
    """An argparse type for a finite number in the interval (low, high] (the openness of
    each end as given); the error names the interval."""
    lo, hi = "(" if low_open else "[", ")" if high_open else "]"

    def parse(text: str) -> float:
        value = finite_float(text)
        above = value > low if low_open else value >= low
        below = value < high if high_open else value <= high
        if not (above and below):
            raise argparse.ArgumentTypeError(f"{text} is outside {lo}{low:g}, {high:g}{hi}")
        return value

    return parse


def fail(prog: str, message: str, code: int = 2) -> NoReturn:
    """Print one error line for `prog` on stderr and exit with `code`."""
    print(f"{prog}: error: {message}", file=sys.stderr)
    raise SystemExit(code)
