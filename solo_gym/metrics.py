"""Metrics of one episode (the paper's §V-B quantities) from simulator ground truth, and statistics across episodes.

Signals: ``time`` (T,) seconds; ``velocity`` and ``command`` (T, 3) = (vx, vy) in the robot's
yaw frame, metres/second, and wz, radians/second. Every function takes plain arrays, so each can
be checked on synthetic signals with known answers (``tests/test_metrics.py``).

Fields of stones and gaps (:mod:`solo_gym.terrain`) add :func:`distance`, :func:`crossed` and
:func:`missteps`, from the base position series (``position`` (T, 3), world, metres) and, for
missteps, the feet's measured contacts and positions per env step (:func:`touchdowns`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple, Protocol

import numpy as np
from scipy import stats

VELOCITY_NAMES = ("vx", "vy", "wz")
CONSTANT_PHASE_MIN_DURATION = 0.5  # seconds: shorter plateaus of the command are not phases
CONSTANT_PHASE_TOLERANCE = 1e-9  # command units: changes below this count as constant
CROSSED_PAST = 0.3  # metres: a field is crossed when the base gets this far past its end with no fall
MISSTEP_HEIGHT_TOLERANCE = 0.005  # metres a landed foot centre may sit below (top + foot radius): contact sinks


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


# --- fields of stones and gaps ----------------------------------------------------------------
def _positions(position_world: np.ndarray) -> np.ndarray:
    position = np.asarray(position_world, dtype=float)
    if position.ndim != 2 or position.shape[1] < 2:
        raise ValueError(f"position_world must be (T, 2) or (T, 3) in metres, got shape {position.shape}")
    return position


def distance(position_world: np.ndarray) -> float:
    """Return how far forward (world +x, m) the base got before the episode's end or fall.

    The farthest x reached minus the first row's, from the base series ``position_world`` (T, ≥2)
    of an episode (which stops at a fall); 0 for an empty series.
    """
    position = _positions(position_world)
    if position.shape[0] == 0:
        return 0.0
    return max(0.0, float(position[:, 0].max() - position[0, 0]))


def crossed(position_world: np.ndarray, fell: bool, field_end_x: float, past: float = CROSSED_PAST) -> bool:
    """Return whether the base got ``past`` m beyond the field's end (world x, m) in an episode with no fall."""
    position = _positions(position_world)
    if fell or position.shape[0] == 0:
        return False
    return bool(position[:, 0].max() >= field_end_x + past)


class Touchdowns(NamedTuple):
    """The touchdowns of an episode, in time order."""

    step: np.ndarray  # (n,) row of the series where the foot is first in contact
    foot: np.ndarray  # (n,) foot index, order FL FR HL HR
    foot_pos_world: np.ndarray  # (n, 3) foot-sphere centre at that row, world, metres


def touchdowns(foot_contact: np.ndarray, foot_pos_world: np.ndarray) -> Touchdowns:
    """Return each foot's touchdowns: the rows where its measured contact turns on.

    ``foot_contact`` (T, 4) bool: whether each foot sphere touches the ground after each env step
    (MuJoCo's contacts, not the planned gait); ``foot_pos_world`` (T, 4, 3) or (T, 12): the
    foot-sphere centres then. A foot already in contact in the first row stood there: no touchdown.
    """
    contact = np.asarray(foot_contact, dtype=bool)
    pos = np.asarray(foot_pos_world, dtype=float)
    if contact.ndim != 2:
        raise ValueError(f"foot_contact must be (T, n_feet) bool, got shape {contact.shape}")
    pos = pos.reshape(contact.shape[0], contact.shape[1], 3) if pos.size == contact.size * 3 else pos
    if pos.shape != (*contact.shape, 3):
        raise ValueError(f"foot_pos_world must be (T, n_feet, 3) for foot_contact {contact.shape}, got {pos.shape}")
    rising = np.zeros_like(contact)
    rising[1:] = contact[1:] & ~contact[:-1]
    step, foot = np.nonzero(rising)  # row-major: time order, feet in order within a row
    return Touchdowns(step, foot, pos[step, foot])


class _TopMap(Protocol):
    def safe(self, xy: np.ndarray, margin: float = 0.0) -> np.ndarray: ...


def missteps(
    foot_pos_world: np.ndarray,
    foothold_map: _TopMap,
    foot_radius: float,
    tolerance: float = MISSTEP_HEIGHT_TOLERANCE,
) -> int:
    """Return how many touchdowns landed off a top: the contact on an edge, a side or a pit floor.

    ``foot_pos_world`` (n, 3): the foot-sphere centres at touchdown (:func:`touchdowns`);
    ``foothold_map``: a :class:`solo_gym.terrain.FootholdMap` (tops at z = 0). A sphere resting
    on a top's face has its centre over the top and ``foot_radius`` above it; a centre outside
    every top (the contact on an edge or a side) or lower than ``foot_radius - tolerance`` is a
    misstep.
    """
    pos = np.asarray(foot_pos_world, dtype=float).reshape(-1, 3)
    if pos.shape[0] == 0:
        return 0
    over_top = np.asarray(foothold_map.safe(pos[:, :2], 0.0), dtype=bool).reshape(-1)
    seated = pos[:, 2] >= foot_radius - tolerance
    return int(np.count_nonzero(~(over_top & seated)))
