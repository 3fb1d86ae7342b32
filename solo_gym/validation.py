"""Checks of user input shared by the env, its perturbations and the episode specs.

Each raises TypeError for a value of the wrong kind and ValueError for one out of range, with a
message saying what was expected and what came.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def check_number(
    value: Any,
    what: str,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
) -> float:
    """Return ``value`` as a float if it is a finite real number in [low, high] (``low_open``: > low)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{what} must be a number, got {type(value).__name__}: {value!r}")
    too_low = low is not None and (value <= low if low_open else value < low)
    too_high = high is not None and value > high
    if not math.isfinite(value) or too_low or too_high:
        bounds = []
        if low is not None:
            bounds.append(f"{'>' if low_open else '>='} {low:g}")
        if high is not None:
            bounds.append(f"<= {high:g}")
        bound = f" {' and '.join(bounds)}" if bounds else ""
        raise ValueError(f"{what} must be a finite number{bound}, got {value!r}")
    return float(value)


def check_int(value: Any, what: str, low: int = 0, high: int | None = None) -> int:
    """Return ``value`` as an int if it is an integer in [low, high]."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{what} must be an integer, got {type(value).__name__}: {value!r}")
    if value < low or (high is not None and value > high):
        upper = f"..{high}" if high is not None else " or more"
        raise ValueError(f"{what} must be in {low}{upper}, got {value!r}")
    return int(value)


def check_bool(value: Any, what: str) -> bool:
    """Return ``value`` if it is True or False (a string such as "off" is refused, not read as True)."""
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{what} must be True or False, got {type(value).__name__}: {value!r}")
    return bool(value)


def check_instances(values: Any, kind: type, what: str) -> tuple:
    """Return ``values`` (any iterable) as a tuple whose items are all ``kind``."""
    if isinstance(values, (str, bytes)) or not hasattr(values, "__iter__"):
        raise TypeError(f"{what} must be a sequence of {kind.__name__}, got {type(values).__name__}: {values!r}")
    out = tuple(values)
    for item in out:
        if not isinstance(item, kind):
            raise TypeError(f"{what} must be {kind.__name__} items, got {type(item).__name__}: {item!r}")
    return out


def check_backend_env() -> str | None:
    """Return the stack backend the environment variable SOLO_GYM_BACKEND names (None: unset or empty).

    Raises ValueError naming the variable and the valid values for any other value.
    """
    from controllers.backend import backend_from_env

    return backend_from_env()
