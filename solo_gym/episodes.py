"""Seeded, serialisable episode specs and the named scenarios of the comparison.

An :class:`EpisodeSpec` says everything that makes an episode what it is, independent of the
controller: seed, command, duration and perturbations — floor friction, extra masses the
controller does not know about (the paper's outdoor batteries, §V-B), a seeded bumpy
heightfield, pushes at a chosen gait phase, sensor noise — plus the compensation switch of paper
eq. 9. Every perturbation is an option of the env (:mod:`solo_gym.perturbations`), so a spec is
turned into ``gym.make`` options (:func:`solo_gym.rollout.make_env`); all randomness is drawn from
the spec's seeds. :func:`solo_gym.rollout.run_episode`
replays a spec with one MPC variant and returns its metrics.

A :class:`Push` is timed by the gait: it starts with gait row 3·phase of gait cycle ``cycle``
(8 phases per 0.48 s trot period) and lasts whole env steps of one MPC period.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

import numpy as np

from controllers.config import StackConfig
from solo_gym.commands import COMMAND_NAMES, KnotCommand, RampCommand
from solo_gym.perturbations import BasePush, ExtraMass, SensorNoise, solo12_imu_tilt
from solo_gym.terrain import FIELD_KINDS, HEADLINE_GAPS, HEADLINE_STONES, FieldLayout, field_layout
from solo_gym.validation import check_bool, check_instances, check_int, check_number

_STACK = StackConfig()  # the paper's stack, whose MPC period is the env's default step
STEP_DT = _STACK.period  # seconds per env step (one MPC period = one gait row)
GAIT = _STACK.gait
GAIT_PHASES = 8  # push phases per gait period
ROWS_PER_PHASE = GAIT.n_rows // GAIT_PHASES  # 3 rows: one phase every 3 MPC periods

# Commands an episode may use: the env's named ones and a constant-speed walk for pushes.
WALK_SPEED = 0.3  # metres/second, forward, the "walk" command's plateau
WALK_RAMP = (0.5, 1.2)  # seconds: at rest, then a smooth ramp to WALK_SPEED between these times
EPISODE_COMMANDS = (*COMMAND_NAMES, "walk", "ramp")
# The top-speed ramp: at rest, then forward speed rising at RAMP_ACCELERATION up to its speed.
RAMP_START = 0.5  # seconds at rest
RAMP_ACCELERATION = 0.1  # m/s², slow enough that the speed at a fall is the speed the gait lost
RAMP_SPEED = 1.6  # m/s, the ramp's default top (beyond every variant's fall so far)
# The constant-velocity hold where the oscillation amplitude is read (paper: 0.8 m/s, t = 4-6 s).
HOLD_WINDOWS: dict[str, tuple[float, float]] = {"straight": (4.0, 6.0)}

TERRAIN_KINDS = ("flat", "bumpy", *FIELD_KINDS)
# Per field kind, its parameters and their defaults (the headline settings of solo_gym.terrain), metres.
FIELD_PARAMS: dict[str, dict[str, float]] = {"gaps": HEADLINE_GAPS, "stones": HEADLINE_STONES}
WALK_ACCELERATION = WALK_SPEED / (WALK_RAMP[1] - WALK_RAMP[0])  # m/s², the walk's ramp (faster walks ramp longer)
OPTIONAL_FIELDS = (
    "speed",
    "latency",
    "k_feedback",
    "imu_tilt",
    "foothold_map",
    "map_error",
    "steer",
)  # EpisodeSpec fields left out of to_dict when None


@dataclass(frozen=True)
class Terrain:
    """The ground: ``"flat"``, ``"bumpy"`` (a seeded heightfield, bumps up to ``amplitude`` m) or a field.

    Bumpy ground may carry friction patches: 0.5 m squares whose friction is the spec's times
    ``1 + friction_spread * u``, u uniform in [-1, 1] from the terrain seed.

    Fields (:mod:`solo_gym.terrain`; tops at z = 0, pits below, solid start and end):
    ``Terrain("gaps", seed, gap=, spacing=, length=)`` — transverse gaps of ``gap`` m every
    ``spacing`` m (jittered ≤ 10 % by the seed) over ``length`` m; ``Terrain("stones", seed,
    stone_size=, gap=, jitter=, length=)`` — square stones along the two foot tracks, ``gap``
    between neighbours, each offset ≤ ``jitter`` m. Parameters left out take the headline
    settings (FIELD_PARAMS); those of other kinds stay None and out of :meth:`EpisodeSpec.to_dict`.
    """

    kind: str = "flat"
    seed: int = 0
    amplitude: float = 0.0  # metres, highest bump above the floor plane
    friction_spread: float = 0.0  # relative spread of the patches' friction (0: none; left out of to_dict then)
    # Field parameters, metres (None: not a parameter of this kind, or its default; left out of to_dict when None).
    length: float | None = None  # along x, from solo_gym.terrain.FIELD.start_x
    gap: float | None = None  # gaps: width of each gap; stones: free space between neighbours
    spacing: float | None = None  # gaps: from one gap to the next
    stone_size: float | None = None  # stones: side of a square top
    jitter: float | None = None  # stones: largest offset of a stone in x and in y

    def __post_init__(self) -> None:
        if self.kind not in TERRAIN_KINDS:
            raise ValueError(f"unknown terrain {self.kind!r}; valid: {', '.join(TERRAIN_KINDS)}")
        object.__setattr__(self, "seed", check_int(self.seed, "terrain seed"))
        object.__setattr__(self, "amplitude", check_number(self.amplitude, "terrain amplitude (m)", low=0.0))
        if self.kind == "bumpy" and self.amplitude <= 0:
            raise ValueError(f"bumpy terrain needs an amplitude > 0 m, got {self.amplitude!r}")
        spread = check_number(self.friction_spread, "terrain friction spread", low=0.0, high=0.9)
        object.__setattr__(self, "friction_spread", spread)
        if spread > 0 and self.kind != "bumpy":
            raise ValueError("friction patches are parts of bumpy ground: friction_spread needs kind 'bumpy'")
        params = FIELD_PARAMS.get(self.kind, {})
        for name in FIELD_PARAMETERS:
            value = getattr(self, name)
            if name not in params:
                if value is not None:
                    valid = ", ".join(k for k, p in FIELD_PARAMS.items() if name in p)
                    raise ValueError(f"{name} is a parameter of terrain {valid}, not of {self.kind!r}")
                continue
            value = params[name] if value is None else check_number(value, f"{self.kind} {name} (m)")
            object.__setattr__(self, name, value)
        if params:
            if self.amplitude > 0:
                raise ValueError(
                    f"a {self.kind} field has its tops at z = 0: amplitude must be 0, got {self.amplitude}"
                )
            self.layout()  # refuses what cannot be laid out, with the reason

    @property
    def height(self) -> float:
        """Heightfield height for the model, metres (0: flat)."""
        return self.amplitude if self.kind == "bumpy" else 0.0

    def layout(self) -> FieldLayout | None:
        """Return the field's tops (:class:`solo_gym.terrain.FieldLayout`), None for flat or bumpy ground."""
        if self.kind not in FIELD_PARAMS:
            return None
        return field_layout(self.kind, self.seed, **{name: getattr(self, name) for name in FIELD_PARAMS[self.kind]})


FIELD_PARAMETERS = ("length", "gap", "spacing", "stone_size", "jitter")  # Terrain fields of the field kinds
MAX_MAP_ERROR = 0.2  # metres per axis, sanity bound of an episode's map_error


@dataclass(frozen=True)
class Push:
    """A horizontal force on the base at a chosen gait phase.

    The force starts with gait row ``3·phase`` of gait cycle ``cycle`` (cycle k starts at
    t = 0.48 k s; phase 0 is the start of the FR+HL swing, phase 4 the start of the FL+HR swing)
    and lasts ``duration`` seconds, rounded to whole env steps of one MPC period (STEP_DT).
    ``direction`` is an angle in the robot's yaw frame at the onset (0: forward, 90: to the left),
    held fixed in the world during the push. :meth:`base_push` gives the env's timed push.
    """

    force: float  # newtons
    direction: float = 90.0  # degrees
    duration: float = 0.1  # seconds
    phase: int = 0  # 0..7
    cycle: int = 4  # gait periods after the start

    def __post_init__(self) -> None:
        object.__setattr__(self, "force", check_number(self.force, "push force (N)", low=0.0))
        object.__setattr__(self, "direction", check_number(self.direction, "push direction (deg)"))
        object.__setattr__(self, "duration", check_number(self.duration, "push duration (s)", low=STEP_DT))
        object.__setattr__(self, "phase", check_int(self.phase, "push gait phase", 0, GAIT_PHASES - 1))
        object.__setattr__(self, "cycle", check_int(self.cycle, "push gait cycle"))

    @property
    def start_step(self) -> int:
        """Index of the first env step under the force (during step k the gait is at row k mod 24)."""
        return self.cycle * GAIT.n_rows + self.phase * ROWS_PER_PHASE

    @property
    def n_steps(self) -> int:
        """Number of env steps the force lasts."""
        return max(1, int(round(self.duration / STEP_DT)))

    @property
    def start_time(self) -> float:
        """Onset time, seconds."""
        return self.start_step * STEP_DT

    @property
    def stop_time(self) -> float:
        """End of the force, seconds."""
        return (self.start_step + self.n_steps) * STEP_DT

    def base_push(self) -> BasePush:
        """Return the env's push (timed in seconds) acting during the same env steps."""
        return BasePush(force=self.force, direction=self.direction, start=self.start_time, duration=self.duration)


@dataclass(frozen=True)
class EpisodeSpec:
    """One episode, independent of the controller: replayed identically for every variant."""

    seed: int = 0  # reset seed (initial joint jitter; "random" commands)
    command: str = "straight"  # one of EPISODE_COMMANDS
    duration: float = 11.0  # seconds
    friction: float = 1.0  # floor sliding friction
    masses: tuple[ExtraMass, ...] = ()
    terrain: Terrain = field(default_factory=Terrain)
    pushes: tuple[Push, ...] = ()
    noise: SensorNoise = field(default_factory=SensorNoise)
    compensation: bool = True  # contact-force compensation of paper eq. 9
    # Optional settings (None: the default; left out of to_dict then, so keys of existing specs stay):
    speed: float | None = (
        None  # m/s, top of the "walk" or "ramp" command (None: WALK_SPEED / RAMP_SPEED); lifts the vx clip
    )
    latency: float | None = None  # s, MPC solve delay of every variant (None: the stack's per variant)
    k_feedback: float | None = None  # s, Raibert feedback gain k of paper eq. 11 (None: 0.03 s)
    imu_tilt: tuple[float, float] | None = None  # rad, roll and pitch of the IMU in the base (None: aligned)
    # The stack is handed the field's tops near the robot once per MPC period (solo_gym.terrain.FootholdMap)
    # from the true base pose, shifted by map_error = (dx, dy) m in frame h (a perception error). None: no map.
    foothold_map: bool | None = None
    map_error: tuple[float, float] | None = None  # metres, frame h (None: (0, 0)); needs foothold_map
    # An operator steers the walk along the x axis from the true base pose (solo_gym.steering), as the
    # paper's joystick did. None (False is taken as None, so existing specs keep their keys): no operator.
    steer: bool | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "seed", check_int(self.seed, "seed"))
        if self.command not in EPISODE_COMMANDS:
            raise ValueError(f"unknown command {self.command!r}; valid: {', '.join(EPISODE_COMMANDS)}")
        object.__setattr__(self, "duration", check_number(self.duration, "duration (s)", low=STEP_DT))
        object.__setattr__(self, "friction", check_number(self.friction, "friction", low=0.0, low_open=True))
        object.__setattr__(self, "masses", check_instances(self.masses, ExtraMass, "masses"))
        object.__setattr__(self, "pushes", check_instances(self.pushes, Push, "pushes"))
        for p in self.pushes:
            if p.start_time >= self.duration:
                raise ValueError(
                    f"a push at t = {p.start_time:.2f} s (cycle {p.cycle}, phase {p.phase}) does not "
                    f"happen in an episode of {self.duration:g} s"
                )
        if not isinstance(self.terrain, Terrain) or not isinstance(self.noise, SensorNoise):
            raise TypeError("terrain must be a Terrain and noise a SensorNoise")
        check_bool(self.compensation, "compensation")
        if self.speed is not None:
            object.__setattr__(self, "speed", check_number(self.speed, "walk speed (m/s)", low=0.0, low_open=True))
            if self.command not in ("walk", "ramp"):
                raise ValueError(f"speed sets the top of the 'walk' or 'ramp' command, got command {self.command!r}")
        if self.latency is not None:
            object.__setattr__(self, "latency", check_number(self.latency, "MPC solve latency (s)", low=0.0))
        if self.k_feedback is not None:
            object.__setattr__(self, "k_feedback", check_number(self.k_feedback, "k_feedback (s)", low=0.0))
        if self.imu_tilt is not None:
            tilt = tuple(self.imu_tilt) if isinstance(self.imu_tilt, (tuple, list)) else ()
            if len(tilt) != 2:
                raise ValueError(f"imu_tilt must be (roll, pitch) in radians, got {self.imu_tilt!r}")
            object.__setattr__(
                self, "imu_tilt", tuple(check_number(a, "IMU tilt (rad)", low=-0.1, high=0.1) for a in tilt)
            )
        if self.foothold_map is not None:
            check_bool(self.foothold_map, "foothold_map")
            if self.foothold_map and self.terrain.layout() is None:
                raise ValueError(f"foothold_map needs a field of stones or gaps, got terrain {self.terrain.kind!r}")
        if self.map_error is not None:
            error = tuple(self.map_error) if isinstance(self.map_error, (tuple, list)) else ()
            if len(error) != 2:
                raise ValueError(f"map_error must be (dx, dy) in metres, got {self.map_error!r}")
            if not self.foothold_map:
                raise ValueError("map_error shifts the foothold map: it needs foothold_map=True")
            object.__setattr__(
                self,
                "map_error",
                tuple(check_number(e, "map error (m)", low=-MAX_MAP_ERROR, high=MAX_MAP_ERROR) for e in error),
            )

        if self.steer is not None:
            check_bool(self.steer, "steer")
            if not self.steer:
                object.__setattr__(self, "steer", None)

    # --- serialisation -------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Return the spec as plain JSON types."""
        out = asdict(self)
        out["masses"] = [{"mass": m.mass, "position": list(m.position)} for m in self.masses]
        out["pushes"] = [asdict(p) for p in self.pushes]
        if not self.terrain.friction_spread:
            del out["terrain"]["friction_spread"]  # keys of specs without patches stay as they were
        for name in FIELD_PARAMETERS:
            if out["terrain"][name] is None:
                del out["terrain"][name]  # keys of specs without a field stay as they were
        for name in OPTIONAL_FIELDS:
            if out[name] is None:
                del out[name]
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> EpisodeSpec:
        """Return the spec of :meth:`to_dict` (unknown keys raise ValueError)."""
        known = {f.name for f in fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"unknown episode spec keys {sorted(unknown)}; valid: {sorted(known)}")
        data = dict(data)
        data["masses"] = tuple(ExtraMass(m["mass"], tuple(m["position"])) for m in data.get("masses", ()))
        data["pushes"] = tuple(Push(**p) for p in data.get("pushes", ()))
        if data.get("imu_tilt") is not None:
            data["imu_tilt"] = tuple(data["imu_tilt"])
        if data.get("map_error") is not None:
            data["map_error"] = tuple(data["map_error"])
        if "terrain" in data:
            data["terrain"] = Terrain(**data["terrain"])
        if "noise" in data:
            data["noise"] = SensorNoise(**data["noise"])
        return cls(**data)

    def to_json(self) -> str:
        """Return the canonical JSON text of the spec (sorted keys)."""
        return json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))

    def key(self, variant: str | None = None) -> str:
        """Return a short stable hash of the spec (and the variant): names one episode's results."""
        text = self.to_json() + ("" if variant is None else f"|{variant}")
        return hashlib.sha1(text.encode()).hexdigest()[:16]

    @property
    def hold_window(self) -> tuple[float, float] | None:
        """Window of the constant-velocity hold where the oscillation is read (s), if any."""
        return HOLD_WINDOWS.get(self.command)


# --- commands -----------------------------------------------------------------------------
def walk_ramp_end(speed: float | None = None) -> float:
    """Return when the walk reaches its plateau, s: WALK_RAMP's end, later for a faster walk (same acceleration)."""
    if speed is None or speed <= WALK_SPEED:
        return WALK_RAMP[1]
    return WALK_RAMP[0] + speed / WALK_ACCELERATION


def walk_command(duration: float, speed: float | None = None) -> KnotCommand:
    """Return the push scenario's walk: at rest, a smooth ramp, then ``speed`` (default WALK_SPEED) forward."""
    times = np.array([0.0, WALK_RAMP[0], walk_ramp_end(speed)])
    values = np.zeros((3, 3))
    values[2, 0] = WALK_SPEED if speed is None else speed
    return KnotCommand(name="walk", times=times, values=values, duration=float(duration))


def ramp_command(duration: float, speed: float | None = None) -> RampCommand:
    """Return the top-speed ramp: at rest for RAMP_START s, then forward at RAMP_ACCELERATION up to ``speed``."""
    top = RAMP_SPEED if speed is None else speed
    return RampCommand(name="ramp", top=top, acceleration=RAMP_ACCELERATION, start=RAMP_START, duration=float(duration))


def ramp_end(speed: float | None = None) -> float:
    """Return when the ramp reaches its top, s."""
    return ramp_command(1.0, speed).end


def command_top_speed(spec: EpisodeSpec) -> float | None:
    """Return the forward speed the spec's command reaches (m/s) for "walk" and "ramp", else None."""
    if spec.command == "walk":
        return WALK_SPEED if spec.speed is None else spec.speed
    if spec.command == "ramp":
        return RAMP_SPEED if spec.speed is None else spec.speed
    return None


def episode_command(spec: EpisodeSpec):
    """Return the env ``command`` argument of the spec (a name, or a Command object)."""
    if spec.command == "walk":
        return walk_command(spec.duration, spec.speed)
    if spec.command == "ramp":
        return ramp_command(spec.duration, spec.speed)
    return spec.command


# --- named scenarios ----------------------------------------------------------------------
@dataclass(frozen=True)
class Case:
    """One episode of a scenario (before the variant is chosen)."""

    scenario: str
    name: str  # "default"; "on"/"off" for compensation; "<force>N-phase<p>" for pushes
    spec: EpisodeSpec


OUTDOOR_FRICTION = 0.6  # wet grass
OUTDOOR_BATTERIES = (  # paper §V-B: two 100 g batteries, front and back, not in the model
    ExtraMass(0.1, (0.15, 0.0, 0.02)),
    ExtraMass(0.1, (-0.15, 0.0, 0.02)),
)
OUTDOOR_BUMPS = 0.01  # metres, highest bump
PUSH_FORCES = (20.0, 25.0, 30.0, 35.0)  # newtons, default grid (lateral, 0.1 s): around the survival limit
PUSH_DIRECTION = 90.0  # degrees: to the robot's left
PUSH_DURATION = 0.1  # seconds
PUSH_CYCLE = 4  # gait cycle of the push (t = 1.92 s + phase · 0.06 s, walking at WALK_SPEED)
PUSH_RECOVERY = 1.5  # seconds simulated after the latest push ends
PUSH_EPISODE = (PUSH_CYCLE * GAIT.n_rows + (GAIT_PHASES - 1) * ROWS_PER_PHASE) * STEP_DT + PUSH_DURATION + PUSH_RECOVERY
PAPER_DURATION = 11.0
ROUGH_BUMPS = 0.04  # metres, highest bump: four times outdoor's
ROUGH_FRICTION = 0.6  # mean friction of the patches (outdoor's wet grass)
ROUGH_FRICTION_SPREAD = 0.5  # patches of friction 0.3 to 0.9
TOP_SPEED_HOLD = 1.0  # seconds simulated at the ramp's top
LATENCIES = (0.0, 0.02, 0.05, 0.1, 0.2, 0.4)  # seconds, the latency scenario's solve delays (the MPC horizon: 0.48 s)
# Sensors of the named scenarios: "solo12" (the default) gives every episode Solo-12's sensor noise
# and an IMU mounting error, both drawn from the episode's seed (SensorNoise.solo12,
# solo12_imu_tilt); "ideal" reads the simulator's sensors exactly.
SENSOR_MODELS = ("solo12", "ideal")


def _straight(seed: int, duration: float | None, **_) -> list[Case]:
    spec = EpisodeSpec(seed=seed, command="straight", duration=duration or PAPER_DURATION)
    return [Case("straight", "default", spec)]


def _s_turn(seed: int, duration: float | None, **_) -> list[Case]:
    spec = EpisodeSpec(seed=seed, command="s-turn", duration=duration or PAPER_DURATION)
    return [Case("s-turn", "default", spec)]


def _outdoor_spec(seed: int, duration: float | None, friction: float, terrain: Terrain) -> EpisodeSpec:
    """Scenario 1 with the outdoor batteries unknown to the controller, on ``terrain`` of ``friction``."""
    return EpisodeSpec(
        seed=seed,
        command="straight",
        duration=duration or PAPER_DURATION,
        friction=friction,
        masses=OUTDOOR_BATTERIES,
        terrain=terrain,
    )


def _outdoor(seed: int, duration: float | None, **_) -> list[Case]:
    terrain = Terrain("bumpy", seed=seed, amplitude=OUTDOOR_BUMPS)
    return [Case("outdoor", "default", _outdoor_spec(seed, duration, OUTDOOR_FRICTION, terrain))]


def _rough(seed: int, duration: float | None, **_) -> list[Case]:
    terrain = Terrain("bumpy", seed=seed, amplitude=ROUGH_BUMPS, friction_spread=ROUGH_FRICTION_SPREAD)
    return [Case("rough", "default", _outdoor_spec(seed, duration, ROUGH_FRICTION, terrain))]


def _top_speed(seed: int, duration: float | None, **_) -> list[Case]:
    # The ramp sets the length (its top reached, then TOP_SPEED_HOLD s): a shorter one would not reach it.
    del duration
    spec = EpisodeSpec(seed=seed, command="ramp", duration=round(ramp_end() + TOP_SPEED_HOLD, 6))
    return [Case("top-speed", "default", spec)]


def latency_case_name(latency: float) -> str:
    """Return the case name of a solve delay of ``latency`` s, e.g. "10ms"."""
    return f"{latency * 1000:g}ms"


def _latency(seed: int, duration: float | None, **_) -> list[Case]:
    return [
        Case(
            "latency",
            latency_case_name(latency),
            EpisodeSpec(seed=seed, command="straight", duration=duration or PAPER_DURATION, latency=latency),
        )
        for latency in LATENCIES
    ]


def _compensation(seed: int, duration: float | None, **_) -> list[Case]:
    on = EpisodeSpec(seed=seed, command="straight", duration=duration or PAPER_DURATION, compensation=True)
    off = EpisodeSpec(seed=seed, command="straight", duration=duration or PAPER_DURATION, compensation=False)
    return [Case("compensation", "on", on), Case("compensation", "off", off)]


def push_case_name(force: float, phase: int) -> str:
    """Return the case name of a push of ``force`` N at gait ``phase``."""
    return f"{force:g}N-phase{phase}"


def parse_push_case(name: str) -> tuple[float, int] | None:
    """Return (force N, phase) of a push case name like "30N-phase3", or None if it is not one."""
    force, sep, phase = name.partition("N-phase")
    try:
        value, index = float(force), int(phase)
    except ValueError:
        return None
    if not sep or not (math.isfinite(value) and value > 0) or not 0 <= index < GAIT_PHASES:
        return None
    return value, index


def _push(seed: int, duration: float | None, push_forces: tuple[float, ...] | None = None, **_) -> list[Case]:
    # Push episodes keep their own length (the latest push + PUSH_RECOVERY): a shorter one would
    # end before a fall could show, a longer one only adds walking.
    del duration
    forces = PUSH_FORCES if push_forces is None else tuple(push_forces)
    cases = []
    for force in forces:
        for phase in range(GAIT_PHASES):
            push = Push(
                force=float(force), direction=PUSH_DIRECTION, duration=PUSH_DURATION, phase=phase, cycle=PUSH_CYCLE
            )
            spec = EpisodeSpec(seed=seed, command="walk", duration=round(PUSH_EPISODE, 6), pushes=(push,))
            cases.append(Case("push", push_case_name(force, phase), spec))
    return cases


# Fields (stones, gaps): walk at WALK_SPEED through the headline field (solo_gym.terrain), seeds
# varying the layout, long enough for the base to get CROSSED_PAST beyond the field's end.
FIELD_SLACK = 1.0  # seconds beyond the time the command takes the base past the field (for a lagging walk)


def field_slack(speed: float = WALK_SPEED) -> float:
    """Return the seconds a walk at ``speed`` gets beyond its command's time past the field.

    FIELD_SLACK at WALK_SPEED and faster; a slower walk gets as long as it takes to cover the
    same ground (FIELD_SLACK · WALK_SPEED / speed): a walk lagging its command by a share of the
    way has as much time to make up at any speed.
    """
    return FIELD_SLACK * max(1.0, WALK_SPEED / speed)


def field_duration(layout: FieldLayout, speed: float = WALK_SPEED) -> float:
    """Return the episode length (s) of a walk through ``layout``: the command's base past its end + CROSSED_PAST.

    The walk ramps smoothly from rest from WALK_RAMP[0] to :func:`walk_ramp_end` (covering about
    half its speed × the ramp's length), then holds ``speed``; :func:`field_slack` s are added, the
    sum rounded up to whole env steps.
    """
    from solo_gym.metrics import CROSSED_PAST  # here: metrics loads scipy

    end = walk_ramp_end(speed)
    target = layout.field_end + CROSSED_PAST
    seconds = end + (target - 0.5 * speed * (end - WALK_RAMP[0])) / speed + field_slack(speed)
    return round(math.ceil(seconds / STEP_DT - 1e-9) * STEP_DT, 6)


def field_spec(
    kind: str, seed: int, duration: float | None = None, speed: float | None = None, **params: float
) -> EpisodeSpec:
    """Return the walk through a field of ``kind`` laid from ``seed``, steered by the operator.

    ``params``: the field's parameters (FIELD_PARAMS; those left out take the headline settings);
    ``speed``: the walk's plateau (None: WALK_SPEED); ``duration`` (s) replaces
    :func:`field_duration`. Raises ValueError for a field that cannot be laid out.
    """
    terrain = Terrain(kind, seed=seed, **params)
    length = duration or field_duration(terrain.layout(), WALK_SPEED if speed is None else speed)
    # The operator steers along the field's axis (the stone tracks are 0.3 m apart: a heading drift
    # of the gyro walks the feet off them).
    return EpisodeSpec(seed=seed, command="walk", duration=length, terrain=terrain, steer=True, speed=speed)


def _field(kind: str, seed: int, duration: float | None) -> list[Case]:
    return [Case(kind, "default", field_spec(kind, seed, duration))]


def _stones(seed: int, duration: float | None, **_) -> list[Case]:
    return _field("stones", seed, duration)


def _gaps(seed: int, duration: float | None, **_) -> list[Case]:
    return _field("gaps", seed, duration)


SCENARIOS: dict[str, Callable[..., list[Case]]] = {
    "straight": _straight,
    "s-turn": _s_turn,
    "outdoor": _outdoor,
    "push": _push,
    "compensation": _compensation,
    "rough": _rough,
    "top-speed": _top_speed,
    "latency": _latency,
    "stones": _stones,
    "gaps": _gaps,
}
SCENARIO_NAMES = tuple(SCENARIOS)
SCENARIO_DESCRIPTIONS = {
    "straight": "paper scenario 1: forward to 0.8 m/s (held t = 4-6 s) and back to rest, 11 s",
    "s-turn": "paper scenario 2: 0.5 m/s with alternating ±0.8 rad/s turns, 11 s",
    "outdoor": (
        f"'straight' with two {OUTDOOR_BATTERIES[0].mass * 1000:g} g batteries (x = ±0.15 m) unknown to the "
        f"controller, friction {OUTDOOR_FRICTION} (wet grass), bumps up to {OUTDOOR_BUMPS * 100:g} cm"
    ),
    "push": (
        f"walking at {WALK_SPEED} m/s, a lateral push (to the left, {PUSH_DURATION} s) at each of "
        f"{GAIT_PHASES} gait phases of cycle {PUSH_CYCLE}, for each force of the grid"
    ),
    "compensation": "'straight' with the compensation term of eq. 9 on and off (paper Fig. 4)",
    "rough": (
        f"'outdoor' on rougher ground: bumps up to {ROUGH_BUMPS * 100:g} cm and 0.5 m patches of friction "
        f"{ROUGH_FRICTION * (1 - ROUGH_FRICTION_SPREAD):g} to {ROUGH_FRICTION * (1 + ROUGH_FRICTION_SPREAD):g}"
    ),
    "top-speed": (
        f"from rest, forward speed rising at {RAMP_ACCELERATION:g} m/s² (command clip lifted) up to "
        f"{RAMP_SPEED:g} m/s, held {TOP_SPEED_HOLD:g} s: the command at a fall is the variant's top speed"
    ),
    "latency": (
        "'straight' with the MPC solve delay of every variant set to "
        + ", ".join(f"{t * 1000:g}" for t in LATENCIES)
        + " ms (default: 2 ms, 6 ms for footsteps); a late solution is applied from its node for the current time"
    ),
    "stones": (
        f"walking at {WALK_SPEED} m/s over {HEADLINE_STONES['length']:g} m of stepping stones "
        f"({HEADLINE_STONES['stone_size'] * 100:g} cm tops, {HEADLINE_STONES['gap'] * 100:g} cm apart, "
        f"±{HEADLINE_STONES['jitter'] * 100:g} cm from the seed) along the foot tracks, pits between"
    ),
    "gaps": (
        f"walking at {WALK_SPEED} m/s over {HEADLINE_GAPS['length']:g} m of ground cut by "
        f"{HEADLINE_GAPS['gap'] * 100:g} cm gaps every {HEADLINE_GAPS['spacing'] * 100:g} cm (±10 % from the seed)"
    ),
}


def check_scenario(name: str) -> str:
    """Return ``name`` if it is a scenario, else raise ValueError listing the valid ones."""
    if name not in SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}; valid: {', '.join(SCENARIO_NAMES)}")
    return name


def check_sensors(sensors: str) -> str:
    """Return ``sensors`` if it is one of SENSOR_MODELS, else raise ValueError listing them."""
    if sensors not in SENSOR_MODELS:
        raise ValueError(f"unknown sensors {sensors!r}; valid: {', '.join(SENSOR_MODELS)}")
    return sensors


def with_sensors(spec: EpisodeSpec, sensors: str = "solo12") -> EpisodeSpec:
    """Return ``spec`` read through ``sensors``: "solo12" adds the noise and IMU tilt of its seed, "ideal" none."""
    if check_sensors(sensors) == "ideal":
        return replace(spec, noise=SensorNoise(), imu_tilt=None)
    return replace(spec, noise=SensorNoise.solo12(spec.seed), imu_tilt=solo12_imu_tilt(spec.seed))


def scenario_cases(
    name: str,
    seed: int = 0,
    duration: float | None = None,
    push_forces: tuple[float, ...] | None = None,
    sensors: str = "solo12",
) -> list[Case]:
    """Return the cases (episodes) of scenario ``name`` for one seed.

    ``duration`` (s) replaces the duration of the command-profile scenarios (all but "push" and
    "top-speed", whose episodes have their own length); ``push_forces`` (N) the push grid;
    ``sensors`` one of SENSOR_MODELS (default "solo12": seeded noise and IMU tilt).
    """
    check_sensors(sensors)
    cases = SCENARIOS[check_scenario(name)](seed, duration, push_forces=push_forces)
    return [replace(case, spec=with_sensors(case.spec, sensors)) for case in cases]
