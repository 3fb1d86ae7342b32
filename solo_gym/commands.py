"""Reference velocity profiles f(t) -> (vx, vy, wz) in the robot's horizontal (yaw) frame.

vx, vy in metres/second, wz in radians/second, t in seconds from the episode start.

- ``"straight"``, ``"s-turn"``: the paper's two scenarios (§V-B, Fig. 7), through the knots below. Between
  consecutive knots the profile follows a quintic smoothstep (zero slope and curvature at both
  knots), so it is continuous in velocity and acceleration (and jerk-free at the knots) and
  takes each knot's value exactly. Both last 11 s.
- ``"random"``: sampled from a ``np.random.Generator`` (:class:`RandomCommandConfig`): starts
  at rest, then holds uniformly drawn velocities (|vx| <= 0.5, |vy| <= 0.3, |wz| <= 0.8) for
  1-3 s each, joined by smooth transitions of 0.5-1.5 s; 11 s.
- any callable ``f(t) -> (vx, vy, wz)``: wrapped with validation of what it returns.
"""

from __future__ import annotations

import bisect
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

logger = logging.getLogger(__name__)

PAPER_DURATION = 11.0  # seconds, both paper scenarios (§V-B)
DEFAULT_CALLABLE_DURATION = 11.0  # seconds, for a user callable unless told otherwise
COMMAND_DIM = 3  # (vx, vy, wz)

VelocityFn = Callable[[float], "tuple[float, float, float] | np.ndarray"]


def smoothstep5(a: np.ndarray | float) -> np.ndarray | float:
    """Return the quintic smoothstep 10a³ - 15a⁴ + 6a⁵ of a in [0, 1] (s(0)=0, s(1)=1, s', s'' = 0 there)."""
    return a * a * a * (10.0 + a * (-15.0 + 6.0 * a))


class Command:
    """A velocity reference and its duration. Subclasses implement :meth:`evaluate`."""

    name: str  # scenario name, for reports
    duration: float  # seconds: episodes under this command are truncated then

    def __call__(self, t: float) -> np.ndarray:
        """Return (vx, vy, wz) (3,) at time t (s)."""
        return self.evaluate(np.array([t], dtype=float))[0]

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        """Return (vx, vy, wz) for each time in t (n,) as an array (n, 3)."""
        raise NotImplementedError


@dataclass(frozen=True, eq=False)
class KnotCommand(Command):
    """Piecewise quintic-smoothstep profile through knots; constant outside them.

    ``times`` (K,) strictly increasing seconds; ``values`` (K, 3) (vx, vy, wz) at those times.
    """

    name: str
    times: np.ndarray
    values: np.ndarray
    duration: float
    _times_list: list[float] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        times = np.array(self.times, dtype=float)
        values = np.array(self.values, dtype=float)
        if times.ndim != 1 or times.size < 2 or values.shape != (times.size, COMMAND_DIM):
            raise ValueError(
                f"knots need times (K,) with K >= 2 and values (K, {COMMAND_DIM}), "
                f"got times {times.shape} and values {values.shape}"
            )
        if not (np.isfinite(times).all() and np.isfinite(values).all()):
            raise ValueError("knot times and values must be finite")
        if not (np.diff(times) > 0).all():
            raise ValueError(f"knot times must be strictly increasing, got {times.tolist()}")
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"duration must be a positive number of seconds, got {self.duration!r}")
        times.setflags(write=False)
        values.setflags(write=False)
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "values", values)
        object.__setattr__(self, "_times_list", times.tolist())

    def __call__(self, t: float) -> np.ndarray:
        """Return (vx, vy, wz) (3,) at time t (s); the scalar fast path used every env step."""
        times = self._times_list
        i = min(max(bisect.bisect_right(times, t) - 1, 0), len(times) - 2)
        t0, t1 = times[i], times[i + 1]
        a = min(max((t - t0) / (t1 - t0), 0.0), 1.0)
        s = smoothstep5(a)
        # (1 - s) v0 + s v1 rather than v0 + s (v1 - v0): exact at both knots (s = 0 or 1).
        return (1.0 - s) * self.values[i] + s * self.values[i + 1]

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        """Return (vx, vy, wz) for each time in t (n,) as an array (n, 3)."""
        t = np.asarray(t, dtype=float).reshape(-1)
        i = np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, self.times.size - 2)
        j = i + 1
        t0, t1 = self.times.take(i), self.times.take(j)  # take: the rows of fancy indexing, faster
        s = smoothstep5(np.clip((t - t0) / (t1 - t0), 0.0, 1.0))[:, None]
        return (1.0 - s) * self.values.take(i, axis=0) + s * self.values.take(j, axis=0)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, KnotCommand):
            return NotImplemented
        return (
            self.name == other.name
            and self.duration == other.duration
            and np.array_equal(self.times, other.times)
            and np.array_equal(self.values, other.values)
        )

    __hash__ = None  # type: ignore[assignment]


def _smoothstep5_integral(a: np.ndarray) -> np.ndarray:
    """Return the integral of smoothstep5 from 0 to a in [0, 1] (2.5a⁴ - 3a⁵ + a⁶; 1/2 at a = 1)."""
    return a**4 * (2.5 + a * (-3.0 + a))


@dataclass(frozen=True, eq=False)
class RampCommand(Command):
    """Forward speed rising at a constant acceleration from rest to ``top`` (m/s), then held.

    At rest until ``start`` (s); the acceleration then rises to ``acceleration`` (m/s²) along a
    quintic smoothstep over ``blend`` s, stays constant, and falls back to 0 over the last
    ``blend`` s before ``top``: continuous in velocity and acceleration, the speed at a time a
    known straight line in between (``top`` reached at :attr:`end`).
    """

    name: str
    top: float
    acceleration: float
    start: float
    duration: float
    blend: float = 1.0

    def __post_init__(self) -> None:
        for what, value in (("top", self.top), ("acceleration", self.acceleration), ("blend", self.blend)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"ramp {what} must be a positive number, got {value!r}")
        if not (math.isfinite(self.start) and self.start >= 0):
            raise ValueError(f"ramp start must be a number of seconds >= 0, got {self.start!r}")
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"duration must be a positive number of seconds, got {self.duration!r}")

    @property
    def end(self) -> float:
        """Return when the ramp reaches ``top``, s."""
        return self.start + self.top / self.acceleration + self.blend

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        """Return (vx, 0, 0) for each time in t (n,) as an array (n, 3)."""
        tau = np.clip(np.asarray(t, dtype=float).reshape(-1) - self.start, 0.0, self.end - self.start)
        a, b, total = self.acceleration, self.blend, self.end - self.start
        vx = np.where(
            tau < b,
            a * b * _smoothstep5_integral(np.clip(tau / b, 0.0, 1.0)),
            np.where(
                tau > total - b,
                self.top - a * b * _smoothstep5_integral(np.clip((total - tau) / b, 0.0, 1.0)),
                a * (tau - b / 2),
            ),
        )
        out = np.zeros((vx.size, COMMAND_DIM))
        out[:, 0] = vx
        return out


def _knots(times: list[float], vx: list[float], wz: list[float] | None = None) -> tuple[np.ndarray, np.ndarray]:
    values = np.zeros((len(times), COMMAND_DIM))
    values[:, 0] = vx
    if wz is not None:
        values[:, 2] = wz
    return np.asarray(times, dtype=float), values


def straight_command() -> KnotCommand:
    """Return the paper's scenario 1: forward up to 0.8 m/s and back to rest (§V-B), 11 s."""
    times, values = _knots(
        [0.0, 1.0, 2.0, 3.0, 4.0, 6.0, 7.0, 8.0, 9.0],
        [0.0, 0.0, 0.25, 0.5, 0.8, 0.8, 0.5, 0.25, 0.0],
    )
    return KnotCommand(name="straight", times=times, values=values, duration=PAPER_DURATION)


def s_turn_command() -> KnotCommand:
    """Return the paper's scenario 2: 0.5 m/s with alternating ±0.8 rad/s turns (§V-B), 11 s."""
    times, values = _knots(
        [0.0, 1.0, 3.0, 4.0, 6.0, 7.0, 9.0, 10.0, 11.0],
        [0.0, 0.25, 0.5, 0.5, 0.5, 0.5, 0.5, 0.25, 0.0],
        [0.0, 0.8, -0.8, -0.8, 0.8, 0.8, -0.8, 0.0, 0.0],
    )
    return KnotCommand(name="s-turn", times=times, values=values, duration=PAPER_DURATION)


@dataclass(frozen=True)
class RandomCommandConfig:
    """Ranges of the ``"random"`` command (all bounds inclusive)."""

    vx_max: float = 0.5  # metres/second, |vx| <= vx_max
    vy_max: float = 0.3  # metres/second
    wz_max: float = 0.8  # radians/second
    still: float = 1.0  # seconds at rest at the start (like the paper scenarios)
    hold: tuple[float, float] = (1.0, 3.0)  # seconds a drawn velocity is held, uniform
    transition: tuple[float, float] = (0.5, 1.5)  # seconds of each smooth change, uniform
    duration: float = PAPER_DURATION  # seconds


def random_command(
    rng: np.random.Generator,
    config: RandomCommandConfig = RandomCommandConfig(),
    duration: float | None = None,
) -> KnotCommand:
    """Return a random profile drawn from ``rng`` (see :class:`RandomCommandConfig`)."""
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"random commands need a numpy.random.Generator, got {type(rng).__name__}")
    duration = config.duration if duration is None else float(duration)
    limits = np.array([config.vx_max, config.vy_max, config.wz_max])
    times = [0.0, config.still]
    values = [np.zeros(COMMAND_DIM), np.zeros(COMMAND_DIM)]
    t = config.still
    while t < duration:
        t += rng.uniform(*config.transition)
        target = rng.uniform(-limits, limits)
        times.append(t)
        values.append(target)
        t += rng.uniform(*config.hold)
        times.append(t)
        values.append(target)
    return KnotCommand(name="random", times=np.array(times), values=np.array(values), duration=duration)


def _as_velocity(value: object, t: float, source: str) -> np.ndarray:
    """Return ``value`` as a finite (3,) float array or raise a clear TypeError/ValueError."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as err:
        raise TypeError(
            f"{source} must return 3 numbers (vx m/s, vy m/s, wz rad/s); at t={t:g} s it returned {value!r}"
        ) from err
    if arr.shape != (COMMAND_DIM,):
        raise ValueError(
            f"{source} must return 3 values (vx, vy, wz); at t={t:g} s it returned shape {arr.shape}: {value!r}"
        )
    if not np.isfinite(arr).all():
        raise ValueError(f"{source} must return finite values; at t={t:g} s it returned {arr.tolist()}")
    return arr


class CallableCommand(Command):
    """A user function f(t) -> (vx, vy, wz), its output checked at every call."""

    def __init__(self, fn: VelocityFn, duration: float = DEFAULT_CALLABLE_DURATION, name: str | None = None) -> None:
        if not callable(fn):
            raise TypeError(f"command must be callable f(t) -> (vx, vy, wz), got {type(fn).__name__}")
        duration = float(duration)
        if not (math.isfinite(duration) and duration > 0):
            raise ValueError(f"duration must be a positive number of seconds, got {duration!r}")
        self.fn = fn
        self.duration = duration
        self.name = name or getattr(fn, "__name__", "callable")
        self._source = f"command callable {self.name!r}"

    def __call__(self, t: float) -> np.ndarray:
        """Return (vx, vy, wz) (3,) at time t (s)."""
        return _as_velocity(self.fn(t), t, self._source)

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        """Return (vx, vy, wz) for each time in t (n,) as an array (n, 3)."""
        t = np.asarray(t, dtype=float).reshape(-1)
        return np.array([self(float(ti)) for ti in t]).reshape(t.size, COMMAND_DIM)


# Named scenarios: name -> builder(rng, duration) (STYLE: variants from an explicit table).
_NAMED: dict[str, Callable[[np.random.Generator | None, float | None], Command]] = {
    "straight": lambda rng, duration: _with_duration(straight_command(), duration),
    "s-turn": lambda rng, duration: _with_duration(s_turn_command(), duration),
    "random": lambda rng, duration: random_command(_need_rng(rng), duration=duration),
}
COMMAND_NAMES = tuple(_NAMED)


def _with_duration(command: KnotCommand, duration: float | None) -> KnotCommand:
    if duration is None:
        return command
    return KnotCommand(name=command.name, times=command.times, values=command.values, duration=float(duration))


def _need_rng(rng: np.random.Generator | None) -> np.random.Generator:
    if rng is None:
        raise ValueError('the "random" command needs a numpy.random.Generator (rng=...)')
    return rng


def make_command(
    command: str | Command | VelocityFn,
    rng: np.random.Generator | None = None,
    duration: float | None = None,
) -> Command:
    """Return a :class:`Command` from a name in COMMAND_NAMES, a Command, or a callable f(t).

    ``rng`` is needed by ``"random"``; ``duration`` (s) overrides the scenario's own duration
    (a callable's default is 11 s).
    """
    if isinstance(command, str):
        builder = _NAMED.get(command)
        if builder is None:
            raise ValueError(f"unknown command {command!r}; valid names: {', '.join(COMMAND_NAMES)} or a callable f(t)")
        return builder(rng, duration)
    if isinstance(command, Command):
        if duration is None or duration == command.duration:
            return command
        if isinstance(command, KnotCommand):
            return _with_duration(command, duration)
        if isinstance(command, CallableCommand):
            return CallableCommand(command.fn, duration, command.name)
        raise TypeError(f"cannot change the duration of a {type(command).__name__}")
    if callable(command):
        return CallableCommand(command, DEFAULT_CALLABLE_DURATION if duration is None else duration)
    raise TypeError(
        f"command must be one of {', '.join(COMMAND_NAMES)}, a Command, or a callable f(t) -> (vx, vy, wz); "
        f"got {type(command).__name__}"
    )


_PROFILE_CHUNK = 1024  # env steps of a profile evaluated at once
_TICK_PROFILE_CHUNK = 64  # env steps of a profile evaluated at once tick by tick


class CommandSchedule:
    """An episode's command as the env applies it: clipped to ``limits``, per env step or per control tick.

    A profile (:class:`KnotCommand`) is evaluated and clipped for many steps at once (the same
    numbers as row by row) and held at its end when stepping on past it; a user callable is called
    once per step (it may depend on anything) and held over the step. The rows returned are views
    of those blocks: do not modify them. :meth:`count_clipped` counts the clipped ones and logs a
    warning at the first of an episode.
    """

    def __init__(self, limits: tuple[float, float, float], control_period: float, tick: float | None = None) -> None:
        self._limits = limits
        self.limits = np.asarray(limits, dtype=float)  # vx, vy m/s, wz rad/s
        self.limits.setflags(write=False)
        self.control_period = control_period
        self.tick = tick  # seconds per control tick (None: no ticks, one command per step)
        self.command: Command | None = None
        self.start(None, 0)

    def start(self, command: Command | None, n_steps: int) -> None:
        """Begin an episode of ``n_steps`` env steps under ``command``."""
        self.command = command
        self.n_steps = n_steps
        self.clipped = 0  # control ticks (env steps without ticks) whose command was clipped
        self._profile, self._profile_start = np.empty((0, COMMAND_DIM)), 0  # profile rows from a step
        self._profile_applied = self._profile  # the rows clipped (the same array when they are inside)
        self._tick_profile: tuple[int, np.ndarray, np.ndarray] | None = None  # (first tick, requested, applied)

    def clip(self, command: np.ndarray) -> np.ndarray:
        """Return ``command`` (3,) or (n, 3) clipped to the limits (itself when inside them)."""
        if command.ndim == 1:  # once per step: the scalar test is the cheaper one
            (lx, ly, lz), (x, y, z) = self._limits, command.tolist()
            if -lx <= x <= lx and -ly <= y <= ly and -lz <= z <= lz:
                return command
        elif (np.abs(command) <= self.limits).all():
            return command
        return np.clip(command, -self.limits, self.limits)

    def at_step(self, step: int) -> tuple[np.ndarray, np.ndarray]:
        """Return the requested and applied commands (3,) at env step ``step``."""
        command = self.command
        if isinstance(command, KnotCommand):
            k = min(step, self.n_steps)  # past the end (stepping on after truncation) the last value holds
            row = k - self._profile_start
            if not 0 <= row < len(self._profile):
                stop = min(k + _PROFILE_CHUNK, self.n_steps + 1)
                self._profile = command.evaluate(np.arange(k, stop) * self.control_period)
                self._profile_applied = self.clip(self._profile)
                self._profile_start, row = k, 0
            requested = self._profile[row]
            if self._profile_applied is self._profile:  # the block is inside the limits: the row is its own clip
                return requested, requested
            return requested, self.clip(requested)
        requested = command(step * self.control_period)
        return requested, self.clip(requested)

    def for_ticks(self, step: int, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Return the requested and applied commands of env step ``step``'s ``n`` ticks: (n, 3), or (3,) held."""
        command = self.command
        if isinstance(command, KnotCommand):
            first = step * n
            cached = self._tick_profile
            if cached is None or not 0 <= first - cached[0] <= len(cached[1]) - n:
                ticks = np.minimum(first + np.arange(_TICK_PROFILE_CHUNK * n), self.n_steps * n)
                requested = command.evaluate(ticks * self.tick)
                cached = self._tick_profile = (first, requested, self.clip(requested))
            row = first - cached[0]
            requested = cached[1][row : row + n]
            # A block inside the limits is its own clipped block: the same rows (no clipped count).
            return requested, requested if cached[2] is cached[1] else cached[2][row : row + n]
        requested = command(step * self.control_period)
        return requested, self.clip(requested)

    def count_clipped(
        self, requested: np.ndarray, applied: np.ndarray, rows: int | None = None, repeats: int = 1
    ) -> None:
        """Count the clipped commands: the first ``rows`` of (n, 3) arrays, or a (3,) one used ``repeats`` times."""
        if applied is requested:  # clip() returns its input when it is inside the limits
            return
        clipped = np.reshape(requested != applied, (-1, COMMAND_DIM))[:rows].any(axis=1)
        n = int(np.count_nonzero(clipped)) * repeats
        if n and self.clipped == 0:
            logger.warning(
                "velocity command %s outside command_limits ±%s (vx, vy m/s, wz rad/s): clipped; "
                "pass command_limits=(vx, vy, wz) to allow more",
                np.round(np.reshape(requested, (-1, COMMAND_DIM))[clipped][0], 3).tolist(),
                self.limits.tolist(),
            )
        self.clipped += n
