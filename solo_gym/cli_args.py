"""What every ``solo-gym`` subcommand shares: the argument types, the error without traceback, exit codes.

Imported by :mod:`solo_gym.cli` and by the modules that add subcommands to it (the
``solo_gym.commands`` entry points, e.g. :mod:`agents.cli`), so that neither imports the other's
command line. argparse turns an argument type's ``ArgumentTypeError`` into exit code 2.
"""

from __future__ import annotations

import argparse
import math

EXIT_USAGE = 2  # bad input, found before any episode runs
EXIT_FAILURE = 1  # a missing optional dependency, an unavailable variant, a failed episode


class CLIError(Exception):
    """An error to report without a traceback (exit code in ``code``)."""

    def __init__(self, message: str, code: int = EXIT_FAILURE) -> None:
        super().__init__(message)
        self.code = code


def _int_at_least(text: str, low: int) -> int:
    """Parse an integer >= ``low``."""
    try:
        value = int(text)
    except ValueError:
        value = None
    if value is None or value < low:
        raise argparse.ArgumentTypeError(f"expected an integer >= {low}, got {text!r}")
    return value


def _positive_finite(text: str, what: str) -> float:
    """Parse a finite number > 0; ``what`` names it in the error ("a number", "a duration in seconds")."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected {what} > 0, got {text!r}")
    return value


def positive_int(text: str) -> int:
    """Parse an integer >= 1."""
    return _int_at_least(text, 1)


def non_negative_int(text: str) -> int:
    """Parse an integer >= 0."""
    return _int_at_least(text, 0)


def positive_float(text: str) -> float:
    """Parse a finite number > 0."""
    return _positive_finite(text, "a finite number")


def positive_seconds(text: str) -> float:
    """Parse a finite duration > 0 s."""
    return _positive_finite(text, "a duration in seconds")


def force_list(text: str) -> tuple[float, ...]:
    """Parse comma-separated push forces in newtons (> 0)."""
    try:
        values = tuple(float(t) for t in text.split(",") if t.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated forces in N (e.g. 20,30), got {text!r}") from None
    if not values or not all(math.isfinite(v) and v > 0 for v in values):
        raise argparse.ArgumentTypeError(f"expected comma-separated forces in N > 0 (e.g. 20,30), got {text!r}")
    return values


def output_dir(text: str) -> str:
    """Parse an output directory path (not empty: "" would mean the current directory)."""
    if not text.strip():
        raise argparse.ArgumentTypeError(f"expected a directory path, got {text!r}")
    return text


def recording_file(text: str) -> str:
    """Parse the path of a recording to write (not empty)."""
    if not text.strip():
        raise argparse.ArgumentTypeError(f"expected a path to an .rrd file, got {text!r}")
    return text
