"""Seeded, serialisable episodes with perturbations, the named scenarios, and running one episode.

An :class:`EpisodeSpec` says everything that makes an episode what it is, independent of the
controller: seed, command, duration and perturbations — floor friction, extra masses the
controller does not know about (the paper's outdoor batteries), a seeded bumpy heightfield,
pushes at a chosen gait phase, sensor noise — plus the compensation switch of paper eq. 9.
:func:`run_episode` replays a spec with one MPC variant and returns ground-truth metrics
(:mod:`solo_gym.metrics`); the same spec and variant give bit-identical metrics in any process.
Wall-clock quantities (solve and tick times) are kept apart in ``EpisodeResult.timing``.

How the perturbations act (all randomness is drawn from the spec's seeds):

- friction, terrain: the MuJoCo model is built with them (``ModelConfig.friction``,
  ``terrain_height``/``terrain_seed``);
- extra masses: point masses merged into the base body's mass, CoM and inertia of the
  simulated model before the episode starts (the controller's pinocchio model is unchanged);
- pushes: a horizontal force on the base (``MjData.xfrc_applied``) over whole env steps (20 ms
  each), starting at gait row 3·phase of gait cycle ``cycle`` (8 phases per 0.48 s trot period);
- sensor noise: Gaussian noise added to the IMU and encoder readings at every control tick, via
  the env's ``measurement_hook``.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import time as _time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields
from typing import Any, NamedTuple

import gymnasium as gym
import mujoco
import numpy as np

from controllers.config import GaitConfig
from controllers.estimator import Measurement
from controllers.robot import FOOT_RADIUS
from solo_gym.commands import COMMAND_NAMES, KnotCommand
from solo_gym.metrics import contact_slip_speed, percentile_summary, tracking_metrics

logger = logging.getLogger(__name__)

ENV_ID = "solo_gym/Solo12-v0"
STEP_DT = 0.02  # seconds per env step (one MPC period)
GAIT = GaitConfig()
GAIT_PHASES = 8  # push phases per gait period
ROWS_PER_PHASE = GAIT.n_rows // GAIT_PHASES  # 3 rows of 20 ms: one phase every 0.06 s

# Commands an episode may use: the env's named ones and a constant-speed walk for pushes.
WALK_SPEED = 0.3  # metres/second, forward, the "walk" command's plateau
WALK_RAMP = (0.5, 1.2)  # seconds: at rest, then a smooth ramp to WALK_SPEED between these times
EPISODE_COMMANDS = (*COMMAND_NAMES, "walk")
# The constant-velocity hold where the oscillation amplitude is read (paper: 0.8 m/s, t = 4-6 s).
HOLD_WINDOWS: dict[str, tuple[float, float]] = {"straight": (4.0, 6.0)}

SLIP_SETTLE_TICKS = 10  # ticks (1 ms) a foot must have been touching before its speed counts as slip
PUSH_SURVIVAL_WINDOW = 1.0  # seconds after a push's onset over which its deviation is measured
TERMINATION_OK = ("time_limit", None)


def _check_finite(value: float, what: str, low: float | None = None) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise TypeError(f"{what} must be a number, got {type(value).__name__}: {value!r}")
    if not math.isfinite(value) or (low is not None and value < low):
        bound = f" >= {low}" if low is not None else ""
        raise ValueError(f"{what} must be a finite number{bound}, got {value!r}")


def _check_int(value: Any, what: str, low: int = 0, high: int | None = None) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{what} must be an integer, got {type(value).__name__}: {value!r}")
    if value < low or (high is not None and value > high):
        upper = f"..{high}" if high is not None else " or more"
        raise ValueError(f"{what} must be in {low}{upper}, got {value!r}")


@dataclass(frozen=True)
class ExtraMass:
    """A point mass fixed to the base that the controller does not know about."""

    mass: float  # kilograms
    position: tuple[float, float, float]  # metres, base frame

    def __post_init__(self) -> None:
        _check_finite(self.mass, "extra mass (kg)", low=0.0)
        object.__setattr__(self, "mass", float(self.mass))  # floats: stable JSON and keys
        position = tuple(float(p) for p in self.position)
        if len(position) != 3 or not all(math.isfinite(p) for p in position):
            raise ValueError(f"extra mass position must be 3 finite numbers (m, base frame), got {self.position!r}")
        object.__setattr__(self, "position", position)


TERRAIN_KINDS = ("flat", "bumpy")


@dataclass(frozen=True)
class Terrain:
    """The ground: ``"flat"`` or ``"bumpy"`` (a seeded heightfield, bumps up to ``amplitude`` m)."""

    kind: str = "flat"
    seed: int = 0
    amplitude: float = 0.0  # metres, highest bump above the floor plane

    def __post_init__(self) -> None:
        if self.kind not in TERRAIN_KINDS:
            raise ValueError(f"unknown terrain {self.kind!r}; valid: {', '.join(TERRAIN_KINDS)}")
        _check_int(self.seed, "terrain seed")
        _check_finite(self.amplitude, "terrain amplitude (m)", low=0.0)
        object.__setattr__(self, "seed", int(self.seed))
        object.__setattr__(self, "amplitude", float(self.amplitude))
        if self.kind == "bumpy" and self.amplitude <= 0:
            raise ValueError(f"bumpy terrain needs an amplitude > 0 m, got {self.amplitude!r}")

    @property
    def height(self) -> float:
        """Heightfield height for the model, metres (0: flat)."""
        return self.amplitude if self.kind == "bumpy" else 0.0


@dataclass(frozen=True)
class Push:
    """A horizontal force on the base at a chosen gait phase.

    The force starts with gait row ``3·phase`` of gait cycle ``cycle`` (cycle k starts at
    t = 0.48 k s; phase 0 is the start of the FR+HL swing, phase 4 the start of the FL+HR swing)
    and lasts ``duration`` seconds, rounded to whole env steps of 20 ms. ``direction`` is an
    angle in the robot's yaw frame at the onset (0: forward, 90: to the left), held fixed in the
    world during the push.
    """

    force: float  # newtons
    direction: float = 90.0  # degrees
    duration: float = 0.1  # seconds
    phase: int = 0  # 0..7
    cycle: int = 4  # gait periods after the start

    def __post_init__(self) -> None:
        _check_finite(self.force, "push force (N)", low=0.0)
        _check_finite(self.direction, "push direction (deg)")
        _check_finite(self.duration, "push duration (s)", low=STEP_DT)
        _check_int(self.phase, "push gait phase", 0, GAIT_PHASES - 1)
        _check_int(self.cycle, "push gait cycle")
        for name in ("force", "direction", "duration"):
            object.__setattr__(self, name, float(getattr(self, name)))
        object.__setattr__(self, "phase", int(self.phase))
        object.__setattr__(self, "cycle", int(self.cycle))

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


@dataclass(frozen=True)
class SensorNoise:
    """Standard deviations of white Gaussian noise on the robot's sensors, per tick and axis."""

    imu_orientation: float = 0.0  # radians, a random rotation of the IMU attitude
    gyro: float = 0.0  # radians/second
    accelerometer: float = 0.0  # metres/second²
    encoder_pos: float = 0.0  # radians
    encoder_vel: float = 0.0  # radians/second
    seed: int = 0  # seed of the noise stream

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name == "seed":
                _check_int(self.seed, "sensor noise seed")
            else:
                _check_finite(getattr(self, f.name), f"sensor noise {f.name}", low=0.0)
                object.__setattr__(self, f.name, float(getattr(self, f.name)))
        object.__setattr__(self, "seed", int(self.seed))

    @property
    def active(self) -> bool:
        """Whether any standard deviation is non-zero."""
        return any(getattr(self, f.name) > 0 for f in fields(self) if f.name != "seed")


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

    def __post_init__(self) -> None:
        _check_int(self.seed, "seed")
        if self.command not in EPISODE_COMMANDS:
            raise ValueError(f"unknown command {self.command!r}; valid: {', '.join(EPISODE_COMMANDS)}")
        _check_finite(self.duration, "duration (s)", low=STEP_DT)
        _check_finite(self.friction, "friction")
        if self.friction <= 0:
            raise ValueError(f"friction must be > 0, got {self.friction!r}")
        object.__setattr__(self, "seed", int(self.seed))
        object.__setattr__(self, "duration", float(self.duration))
        object.__setattr__(self, "friction", float(self.friction))
        object.__setattr__(self, "masses", tuple(self.masses))
        object.__setattr__(self, "pushes", tuple(self.pushes))
        for m in self.masses:
            if not isinstance(m, ExtraMass):
                raise TypeError(f"masses must be ExtraMass, got {type(m).__name__}")
        for p in self.pushes:
            if not isinstance(p, Push):
                raise TypeError(f"pushes must be Push, got {type(p).__name__}")
            if p.start_time >= self.duration:
                raise ValueError(
                    f"a push at t = {p.start_time:.2f} s (cycle {p.cycle}, phase {p.phase}) does not "
                    f"happen in an episode of {self.duration:g} s"
                )
        if not isinstance(self.terrain, Terrain) or not isinstance(self.noise, SensorNoise):
            raise TypeError("terrain must be a Terrain and noise a SensorNoise")
        if not isinstance(self.compensation, bool):
            raise TypeError(f"compensation must be True or False, got {self.compensation!r}")

    # --- serialisation -------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Return the spec as plain JSON types."""
        out = asdict(self)
        out["masses"] = [{"mass": m.mass, "position": list(m.position)} for m in self.masses]
        out["pushes"] = [asdict(p) for p in self.pushes]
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
def walk_command(duration: float) -> KnotCommand:
    """Return the push scenario's walk: at rest, a smooth ramp, then WALK_SPEED forward."""
    times = np.array([0.0, WALK_RAMP[0], WALK_RAMP[1]])
    values = np.zeros((3, 3))
    values[2, 0] = WALK_SPEED
    return KnotCommand(name="walk", times=times, values=values, duration=float(duration))


def episode_command(spec: EpisodeSpec):
    """Return the env ``command`` argument of the spec (a name, or a Command object)."""
    if spec.command == "walk":
        return walk_command(spec.duration)
    return spec.command


# --- perturbations acting on the simulated model ----------------------------------------------
def add_point_masses(model: mujoco.MjModel, data: mujoco.MjData, body: int, masses: tuple[ExtraMass, ...]) -> None:
    """Merge point masses (positions in the body frame) into ``body``'s mass, CoM and inertia.

    The body's inertia about its new CoM is the old one moved by the parallel-axis theorem plus
    each point's m (|d|² I − d dᵀ); its principal axes and moments are written back to
    ``body_iquat``/``body_inertia``. ``mj_setConst`` then updates the derived constants.
    """
    if not masses:
        return
    m0 = float(model.body_mass[body])
    c0 = model.body_ipos[body].copy()
    rot0 = np.empty(9)
    mujoco.mju_quat2Mat(rot0, model.body_iquat[body])
    inertia0 = rot0.reshape(3, 3) @ np.diag(model.body_inertia[body]) @ rot0.reshape(3, 3).T
    points = [(m0, c0)] + [(m.mass, np.asarray(m.position, float)) for m in masses]
    total = sum(mi for mi, _ in points)
    com = sum(mi * pi for mi, pi in points) / total
    inertia = inertia0.copy()
    for mi, pi in points:
        d = pi - com
        inertia += mi * (np.dot(d, d) * np.eye(3) - np.outer(d, d))
    moments, axes = np.linalg.eigh(inertia)
    if np.linalg.det(axes) < 0:
        axes[:, 0] = -axes[:, 0]
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, axes.ravel())
    model.body_mass[body] = total
    model.body_ipos[body] = com
    model.body_inertia[body] = moments
    model.body_iquat[body] = quat
    mujoco.mj_setConst(model, data)


def _quat_mul_xyzw(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ]
    )


class TickObserver:
    """The env's ``measurement_hook``: logs torques and foot slip every tick, adds sensor noise.

    Per tick (1 kHz): peak |motor torque| of the last physics step; for each foot in contact
    for at least SLIP_SETTLE_TICKS ticks (the touchdown impact excluded), the horizontal speed
    of its contact point (:func:`solo_gym.metrics.contact_slip_speed`).
    """

    _NOISE_DIM = 3 + 3 + 3 + 12 + 12  # orientation, gyro, accelerometer, encoder pos, encoder vel

    def __init__(self, noise: SensorNoise) -> None:
        self.noise = noise
        self._rng = np.random.default_rng(noise.seed) if noise.active else None
        self._std = np.concatenate(
            [
                np.full(3, noise.imu_orientation),
                np.full(3, noise.gyro),
                np.full(3, noise.accelerometer),
                np.full(12, noise.encoder_pos),
                np.full(12, noise.encoder_vel),
            ]
        )
        self._bound: Any = None
        self.reset_episode()

    def reset_episode(self) -> None:
        """Forget the statistics gathered so far (e.g. during the env's settling at reset)."""
        self.reset_step()
        self._contact_ticks = np.zeros(4, dtype=int)
        self.slip_sum = 0.0
        self.slip_count = 0
        self.slip_max = 0.0
        self.torque_peak = 0.0

    def _bind(self, physics) -> None:
        model = physics.model
        self._bound = physics
        self._foot_bodies = model.site_bodyid[physics.foot_sites].copy()
        self._roots = model.body_rootid[self._foot_bodies].copy()

    def reset_step(self) -> None:
        """Start the per-step peaks again."""
        self.step_torque_peak = 0.0
        self.step_slip_max = 0.0

    def __call__(self, physics, measurement: Measurement) -> Measurement:
        if self._bound is not physics:
            self._bind(physics)
        data = physics.data
        torque = float(np.max(np.abs(data.actuator_force)))
        if torque > self.step_torque_peak:
            self.step_torque_peak = torque
        touching = physics.foot_contacts()
        self._contact_ticks = np.where(touching, self._contact_ticks + 1, 0)
        contacts = self._contact_ticks > SLIP_SETTLE_TICKS
        if contacts.any():
            bodies = self._foot_bodies[contacts]
            cvel = data.cvel[bodies]  # (rot, lin) at the subtree CoM of the root, world axes
            offset = data.site_xpos[physics.foot_sites[contacts]] - data.subtree_com[self._roots[contacts]]
            lin = cvel[:, 3:] + np.cross(cvel[:, :3], offset)
            speeds = contact_slip_speed(lin, cvel[:, :3], FOOT_RADIUS)
            self.slip_sum += float(speeds.sum())
            self.slip_count += int(speeds.size)
            peak = float(speeds.max())
            if peak > self.step_slip_max:
                self.step_slip_max = peak
        if self._rng is None:
            return measurement
        return self._noisy(measurement)

    def end_step(self) -> tuple[float, float]:
        """Return (peak torque Nm, peak slip m/s) of the step and fold them into the episode's."""
        torque, slip = self.step_torque_peak, self.step_slip_max
        self.torque_peak = max(self.torque_peak, torque)
        self.slip_max = max(self.slip_max, slip)
        self.reset_step()
        return torque, slip

    def _noisy(self, m: Measurement) -> Measurement:
        e = self._rng.standard_normal(self._NOISE_DIM) * self._std
        quat = m.imu_quat_xyzw
        delta = e[0:3]
        angle = float(np.linalg.norm(delta))
        if angle > 0:
            axis = delta / angle
            dq = np.concatenate([axis * math.sin(angle / 2), [math.cos(angle / 2)]])
            quat = _quat_mul_xyzw(quat, dq)
        return m._replace(
            imu_quat_xyzw=quat,
            imu_gyro_b=m.imu_gyro_b + e[3:6],
            imu_acc_b=m.imu_acc_b + e[6:9],
            q_joints=m.q_joints + e[9:21],
            v_joints=m.v_joints + e[21:33],
        )


# --- running one episode ------------------------------------------------------------------
class EpisodeResult(NamedTuple):
    """What one episode gives: deterministic metrics, wall-clock timing, and its time series."""

    spec: EpisodeSpec
    variant: str
    metrics: dict[str, Any]  # deterministic: identical for the same spec and variant
    timing: dict[str, float | None]  # wall clock (s, ms): differs between runs
    series: dict[str, np.ndarray] | None  # per env step, see SERIES_FIELDS


# Per-step time series (row k = after step k): name -> columns.
SERIES_FIELDS = {
    "time": 1,  # s
    "command": 3,  # vx, vy m/s (yaw frame), wz rad/s
    "velocity": 3,  # true vx, vy m/s (yaw frame), wz rad/s
    "position": 3,  # base origin, world, m
    "linvel_world": 3,  # base origin linear velocity, world, m/s
    "yaw": 1,  # rad
    "torque_peak": 1,  # Nm, max |tau| over the step's physics steps
    "slip_peak": 1,  # m/s, max contact-point speed of feet in contact over the step
    "mpc_iterations": 1,
    "mpc_solve_time": 1,  # s, wall clock (NaN without timing)
    "tick_time": 1,  # s, wall clock of the step's last tick (NaN without timing)
    "wbc_time": 1,  # s, IK + QP of the step's last tick (NaN without timing)
}


def make_env(
    spec: EpisodeSpec,
    variant: str,
    timing: bool = False,
    visual_meshes: bool = False,
    measurement_hook: Callable | None = None,
    observation: str = "default",
) -> gym.Env:
    """Return the env of the spec for ``variant``, extra masses applied (not yet reset)."""
    import solo_gym  # noqa: F401  (registers the env)

    env = gym.make(
        ENV_ID,
        controller=variant,
        command=episode_command(spec),
        episode_duration=spec.duration,
        friction=spec.friction,
        compensation=spec.compensation,
        timing=timing,
        visual_meshes=visual_meshes,
        terrain_height=spec.terrain.height,
        terrain_seed=spec.terrain.seed,
        measurement_hook=measurement_hook,
        observation=observation,
    )
    physics = env.unwrapped.physics
    add_point_masses(physics.model, physics.data, physics.base_body, spec.masses)
    return env


def _yaw(physics) -> float:
    rot = physics.xmat_base_view
    return math.atan2(rot[3], rot[0])


def run_episode(
    spec: EpisodeSpec,
    variant: str,
    timing: bool = False,
    keep_series: bool = True,
    wrap: Callable[[gym.Env], gym.Env] | None = None,
    visual_meshes: bool = False,
    policy=None,
) -> EpisodeResult:
    """Run ``spec`` with the MPC ``variant`` (zero footstep residuals) and return its result.

    ``timing``: measure solve and tick wall-clock times (``EpisodeResult.timing``); ``wrap``:
    wraps the env (e.g. a recorder) before the episode; ``visual_meshes``: keep the robot's
    meshes (for recording; no effect on the physics); ``policy``: a footstep policy (a path or
    an :class:`agents.Policy` trained on ``variant``) that sets the residuals at every step.
    """
    observer = TickObserver(spec.noise)
    observation = "default"
    if policy is not None:
        from agents import load_policy  # learning lives in agents/
        from solo_gym.footstep_obs import FOOTSTEP_OBS_DIM

        policy = load_policy(policy)
        policy.check_env(variant, FOOTSTEP_OBS_DIM)
        observation = policy.observation
    env = make_env(
        spec, variant, timing=timing, visual_meshes=visual_meshes, measurement_hook=observer, observation=observation
    )
    if wrap is not None:
        env = wrap(env)
    try:
        return _run(env, spec, variant, observer, timing, keep_series, policy)
    finally:
        env.close()


def _run(env, spec, variant, observer: TickObserver, timing: bool, keep_series: bool, policy=None) -> EpisodeResult:
    physics = env.unwrapped.physics
    base = physics.base_body
    wall_start = _time.perf_counter()
    obs, _ = env.reset(seed=spec.seed)
    observer.reset_episode()
    action = np.zeros(env.action_space.shape, dtype=np.float32)
    n_steps = int(round(spec.duration / STEP_DT))
    rows: dict[str, list] = {name: [] for name in SERIES_FIELDS}
    push_force = {}  # push index -> world force (3,), fixed at onset
    info: dict[str, Any] = {}
    termination = None
    for k in range(n_steps):
        force = np.zeros(3)
        for i, push in enumerate(spec.pushes):
            if push.start_step <= k < push.start_step + push.n_steps:
                if i not in push_force:
                    angle = _yaw(physics) + math.radians(push.direction)
                    push_force[i] = push.force * np.array([math.cos(angle), math.sin(angle), 0.0])
                force += push_force[i]
        physics.data.xfrc_applied[base, :3] = force
        if policy is not None:
            action = policy(obs)
        obs, _, terminated, truncated, info = env.step(action)
        physics.data.xfrc_applied[base, :3] = 0.0
        torque_peak, slip_peak = observer.end_step()
        rows["time"].append(info["time"])
        rows["command"].append(info["command"])
        rows["velocity"].append(info["base_velocity"])
        rows["position"].append(physics.base_pos_world())
        rows["linvel_world"].append(physics.base_linvel_world())
        rows["yaw"].append(_yaw(physics))
        rows["torque_peak"].append(torque_peak)
        rows["slip_peak"].append(slip_peak)
        rows["mpc_iterations"].append(info.get("mpc_iterations", 0))
        rows["mpc_solve_time"].append(info.get("mpc_solve_time", math.nan))
        tick = info.get("tick_time") or {}
        rows["tick_time"].append(tick.get("total", math.nan))
        rows["wbc_time"].append(tick.get("ik", math.nan) + tick.get("qp", math.nan) if tick else math.nan)
        if terminated or truncated:
            termination = info["termination"]
            break
    wall = _time.perf_counter() - wall_start
    series = {name: np.asarray(values, dtype=float) for name, values in rows.items()}
    metrics = _episode_metrics(spec, series, termination, info, observer)
    timings = _timing_metrics(series, wall) if timing else {"wall_time": wall}
    return EpisodeResult(spec, variant, metrics, timings, series if keep_series else None)


def _episode_metrics(spec, series, termination, info, observer: TickObserver) -> dict[str, Any]:
    time = series["time"]
    failed = termination not in TERMINATION_OK
    out: dict[str, Any] = {
        "duration": float(time[-1]) if time.size else 0.0,
        "termination": termination,
        "fell": bool(failed),
        "fall_time": float(time[-1]) if failed else None,
    }
    out.update(tracking_metrics(time, series["velocity"], series["command"], spec.hold_window))
    out["peak_torque"] = observer.torque_peak
    out["slip_mean"] = observer.slip_sum / observer.slip_count if observer.slip_count else 0.0
    out["slip_max"] = observer.slip_max
    iterations = series["mpc_iterations"]
    out["mpc_iterations_mean"] = float(iterations.mean()) if iterations.size else 0.0
    out["mpc_iterations_max"] = int(iterations.max()) if iterations.size else 0
    out["mpc_failures"] = int(info.get("mpc_failures", 0))
    out["wbc_failures"] = int(info.get("wbc_failures", 0))
    out.update(_push_metrics(spec, series, failed))
    return out


def _push_metrics(spec: EpisodeSpec, series, failed: bool) -> dict[str, Any]:
    """Return push_survived, push_deviation (m/s) and push_dv (m/s) of the first push (None without)."""
    if not spec.pushes:
        return {"push_survived": None, "push_deviation": None, "push_dv": None}
    push = spec.pushes[0]
    time = series["time"]
    survived = not failed
    window = (time > push.start_time) & (time <= push.start_time + PUSH_SURVIVAL_WINDOW)
    error = series["velocity"][:, :2] - series["command"][:, :2]
    deviation = float(np.max(np.hypot(error[window, 0], error[window, 1]))) if window.any() else None
    # Velocity change along the push direction (world) from onset to the end of the force.
    k0 = push.start_step - 1  # row of the state at the onset
    k1 = min(push.start_step + push.n_steps - 1, time.size - 1)
    dv = None
    if 0 <= k0 < k1:
        angle = series["yaw"][k0] + math.radians(push.direction)
        direction = np.array([math.cos(angle), math.sin(angle)])
        dv = float(np.dot(series["linvel_world"][k1, :2] - series["linvel_world"][k0, :2], direction))
    return {"push_survived": survived, "push_deviation": deviation, "push_dv": dv}


def _timing_metrics(series, wall: float) -> dict[str, float | None]:
    out: dict[str, float | None] = {"wall_time": wall}
    solve = series["mpc_solve_time"]
    for name, value in percentile_summary(solve[np.isfinite(solve)], scale=1e3).items():
        out[f"mpc_solve_{name}_ms"] = value
    tick = series["tick_time"]
    out["tick_median_ms"] = percentile_summary(tick[np.isfinite(tick)], 1e3)["median"]
    wbc = series["wbc_time"]
    out["wbc_median_ms"] = percentile_summary(wbc[np.isfinite(wbc)], 1e3)["median"]
    simulated = float(series["time"][-1]) if series["time"].size else 0.0
    out["realtime_factor"] = simulated / wall if wall > 0 else None
    return out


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


def _straight(seed: int, duration: float | None, **_) -> list[Case]:
    spec = EpisodeSpec(seed=seed, command="straight", duration=duration or PAPER_DURATION)
    return [Case("straight", "default", spec)]


def _s_turn(seed: int, duration: float | None, **_) -> list[Case]:
    spec = EpisodeSpec(seed=seed, command="s-turn", duration=duration or PAPER_DURATION)
    return [Case("s-turn", "default", spec)]


def _outdoor(seed: int, duration: float | None, **_) -> list[Case]:
    spec = EpisodeSpec(
        seed=seed,
        command="straight",
        duration=duration or PAPER_DURATION,
        friction=OUTDOOR_FRICTION,
        masses=OUTDOOR_BATTERIES,
        terrain=Terrain("bumpy", seed=seed, amplitude=OUTDOOR_BUMPS),
    )
    return [Case("outdoor", "default", spec)]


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


SCENARIOS: dict[str, Callable[..., list[Case]]] = {
    "straight": _straight,
    "s-turn": _s_turn,
    "outdoor": _outdoor,
    "push": _push,
    "compensation": _compensation,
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
}


def check_scenario(name: str) -> str:
    """Return ``name`` if it is a scenario, else raise ValueError listing the valid ones."""
    if name not in SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}; valid: {', '.join(SCENARIO_NAMES)}")
    return name


def scenario_cases(
    name: str, seed: int = 0, duration: float | None = None, push_forces: tuple[float, ...] | None = None
) -> list[Case]:
    """Return the cases (episodes) of scenario ``name`` for one seed.

    ``duration`` (s) replaces the duration of the command-profile scenarios (all but "push",
    whose episodes end PUSH_RECOVERY s after the latest push); ``push_forces`` (N) the push grid.
    """
    return SCENARIOS[check_scenario(name)](seed, duration, push_forces=push_forces)
