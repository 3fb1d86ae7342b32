"""Metrics of one episode (the paper's §V-B quantities) from simulator ground truth, and statistics across episodes.

Signals: ``time`` (T,) seconds; ``velocity`` and ``command`` (T, 3) = (vx, vy) in the robot's
yaw frame, metres/second, and wz, radians/second. Every function takes plain arrays, so each can
be checked on synthetic signals with known answers (``tests/test_metrics.py``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from scipy import stats

VELOCITY_NAMES = ("vx", "vy", "wz")
CONSTANT_PHASE_MIN_DURATION = 0.5  # seconds: shorter plateaus of the command are not phases
CONSTANT_PHASE_TOLERANCE = 1e-9  # command units: changes below this count as constant


def rmse(measured: np.ndarray, reference: np.ndarray) -> float:
    """Return the root-mean-square error of two equal-length signals."""
    measured, reference = np.asarray(measured, float), np.asarray(reference, float)
    if measured.shape != reference.shape or measured.size == 0:
        raise ValueError(f"signals must be non-empty and of one shape, got {measured.shape} and {reference.shape}")
    return float(np.sqrt(np.mean((measured - reference) ** 2)))


def oscillation_amplitude(
    time: np.ndarray, measured: np.ndarray, reference: np.ndarray, start: float, stop: float
) -> float:
    """Return max |measured − reference| over start ≤ t ≤ stop (paper Fig. 7 reading)."""
    time = np.asarray(time, float)
    window = (time >= start) & (time <= stop)
    if not window.any():
        raise ValueError(
            f"no samples in the window [{start}, {stop}] s (episode covers {time.min():.2f}-{time.max():.2f} s)"
        )
    return float(np.max(np.abs(np.asarray(measured)[window] - np.asarray(reference)[window])))


def normalised_rmse(measured: np.ndarray, reference: np.ndarray) -> float:
    """Return RMSE / max |measured|, the authors' normalised error (0 if the signal is all zero)."""
    peak = float(np.max(np.abs(measured)))
    return rmse(measured, reference) / peak if peak > 0 else 0.0


def constant_phases(
    time: np.ndarray,
    command: np.ndarray,
    min_duration: float = CONSTANT_PHASE_MIN_DURATION,
    tolerance: float = CONSTANT_PHASE_TOLERANCE,
) -> list[tuple[float, float]]:
    """Return the [start, stop] windows (s) where every command component stays constant.

    A window is a maximal run of samples whose command differs from the run's first sample by
    at most ``tolerance`` in each component, lasting at least ``min_duration`` seconds.
    """
    time = np.asarray(time, float)
    command = np.asarray(command, float).reshape(time.size, -1)
    windows = []
    start = 0
    for i in range(1, time.size + 1):
        if i == time.size or np.max(np.abs(command[i] - command[start])) > tolerance:
            if time[i - 1] - time[start] >= min_duration - 1e-12:
                windows.append((float(time[start]), float(time[i - 1])))
            start = i
    return windows


def max_in_windows(time: np.ndarray, error: np.ndarray, windows: Sequence[tuple[float, float]]) -> float | None:
    """Return max |error| over the samples inside any of the windows (None if none is)."""
    time = np.asarray(time, float)
    inside = np.zeros(time.size, dtype=bool)
    for start, stop in windows:
        inside |= (time >= start) & (time <= stop)
    if not inside.any():
        return None
    return float(np.max(np.abs(np.asarray(error, float)[inside])))


def tracking_metrics(
    time: np.ndarray,
    velocity: np.ndarray,
    command: np.ndarray,
    hold_window: tuple[float, float] | None = None,
) -> dict[str, float | None]:
    """Return RMSE, normalised RMSE and oscillation amplitudes of each velocity component.

    Keys: ``rmse_<c>``, ``nrmse_<c>`` and ``osc_<c>_const`` (max |error| over the command's
    constant phases, :func:`constant_phases`) for c in vx, vy, wz; ``osc_<c>_hold`` (max |error|
    in ``hold_window``, e.g. t = 4–6 s at 0.8 m/s in "straight"; None without one or when the
    episode ended before it).
    """
    time = np.asarray(time, float)
    velocity = np.asarray(velocity, float)
    command = np.asarray(command, float)
    if velocity.shape != (time.size, 3) or command.shape != (time.size, 3) or time.size == 0:
        raise ValueError(
            f"need time (T,) and velocity, command (T, 3) with T > 0, got {time.shape}, "
            f"{velocity.shape}, {command.shape}"
        )
    error = velocity - command
    phases = constant_phases(time, command)
    out: dict[str, float | None] = {}
    for k, name in enumerate(VELOCITY_NAMES):
        out[f"rmse_{name}"] = rmse(velocity[:, k], command[:, k])
        out[f"nrmse_{name}"] = normalised_rmse(velocity[:, k], command[:, k])
    for k, name in enumerate(VELOCITY_NAMES):
        hold = None if hold_window is None else max_in_windows(time, error[:, k], [hold_window])
        out[f"osc_{name}_hold"] = hold
        out[f"osc_{name}_const"] = max_in_windows(time, error[:, k], phases)
    return out


def contact_slip_speed(foot_linvel: np.ndarray, foot_angvel: np.ndarray, radius: float) -> np.ndarray:
    """Return the horizontal speed (n,) of the lowest point of each foot sphere, m/s.

    ``foot_linvel`` (n, 3): velocity of the sphere centres, world frame, m/s; ``foot_angvel``
    (n, 3): angular velocity of the feet, world frame, rad/s; ``radius``: sphere radius, m. The
    contact point is ``radius`` below the centre (flat ground): its velocity is
    v + ω × (0, 0, −r), zero for a foot rolling without slipping.
    """
    v = np.asarray(foot_linvel, float)
    w = np.asarray(foot_angvel, float)
    vx = v[..., 0] - radius * w[..., 1]
    vy = v[..., 1] + radius * w[..., 0]
    return np.hypot(vx, vy)


def percentile_summary(samples: np.ndarray, scale: float = 1.0) -> dict[str, float | None]:
    """Return median, p95 and max of the samples times ``scale`` (None for no samples)."""
    samples = np.asarray(samples, float).ravel()
    if samples.size == 0:
        return {"median": None, "p95": None, "max": None}
    return {
        "median": float(np.median(samples)) * scale,
        "p95": float(np.percentile(samples, 95)) * scale,
        "max": float(np.max(samples)) * scale,
    }


class Estimate(NamedTuple):
    """A sample mean and the half-width of its confidence interval."""

    mean: float
    half_width: float  # NaN with fewer than two samples
    n: int

    def format(self, digits: int = 3) -> str:
        """Return "mean ± half_width" (or just the mean for n = 1, "–" for n = 0)."""
        if self.n == 0 or not math.isfinite(self.mean):
            return "–"
        if self.n < 2 or not math.isfinite(self.half_width):
            return f"{self.mean:.{digits}g}"
        if self.half_width <= 1e-9 * abs(self.mean) or self.half_width < 1e-300:
            return f"{self.mean:.{digits}g} ± 0"  # rounding noise of identical samples
        return f"{self.mean:.{digits}g} ± {self.half_width:.2g}"

    @property
    def excludes_zero(self) -> bool:
        """Whether the interval lies entirely on one side of zero."""
        return self.n >= 2 and math.isfinite(self.half_width) and abs(self.mean) > self.half_width * (1 + 1e-9)


def mean_ci(values: Sequence[float | None], confidence: float = 0.95) -> Estimate:
    """Return the mean and the Student-t confidence half-width of the values (None/NaN dropped)."""
    x = np.array([v for v in values if v is not None], dtype=float)
    x = x[np.isfinite(x)]
    n = int(x.size)
    if n == 0:
        return Estimate(math.nan, math.nan, 0)
    mean = float(x.mean())
    if n < 2:
        return Estimate(mean, math.nan, 1)
    sem = float(x.std(ddof=1)) / math.sqrt(n)
    return Estimate(mean, float(stats.t.ppf(0.5 + confidence / 2, n - 1)) * sem, n)


def paired_difference(a: Sequence[float | None], b: Sequence[float | None], confidence: float = 0.95) -> Estimate:
    """Return mean(b − a) ± CI over the pairs where both values exist (a paired t interval)."""
    if len(a) != len(b):
        raise ValueError(f"paired samples need equal lengths, got {len(a)} and {len(b)}")
    diffs = [
        float(y) - float(x)
        for x, y in zip(a, b, strict=True)
        if x is not None and y is not None and math.isfinite(x) and math.isfinite(y)
    ]
    return mean_ci(diffs, confidence)
