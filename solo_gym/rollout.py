"""Run one :class:`~solo_gym.episodes.EpisodeSpec` with an MPC variant and measure it.

:func:`make_env` turns a spec into ``gym.make`` options — friction, terrain, extra masses,
pushes, sensor noise and the compensation switch are all the env's own — so the episode's world
is the env's, whoever builds it. :func:`run_episode` replays a spec with zero footstep residuals
and returns ground-truth metrics (:mod:`solo_gym.metrics`); the same spec and variant give
bit-identical metrics in any process. Wall-clock quantities (solve and tick times) are kept apart
in ``EpisodeResult.timing``. :class:`EpisodeLogger` gathers what the metrics need per env step:
the series, and the torque peak and foot slip the env measures at its control ticks
(``tick_stats=True``, :mod:`solo_gym.tick_stats`).
"""

from __future__ import annotations

import math
import time as _time
from collections.abc import Callable
from dataclasses import replace
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np

from controllers.config import StackConfig, WBCConfig
from controllers.geometry import yaw_from_matrix
from controllers.robot import FOOT_RADIUS
from solo_gym.episodes import GAIT, EpisodeSpec, command_top_speed, episode_command
from solo_gym.metrics import crossed, distance, missteps, percentile_summary, touchdowns, tracking_metrics
from solo_gym.policy import Policy, load_policy
from solo_gym.terrain import FootholdMap

PUSH_SURVIVAL_WINDOW = 1.0  # seconds after a push's onset over which its deviation is measured
TERMINATION_OK = ("time_limit", None)


class EpisodeResult(NamedTuple):
    """What one episode gives: deterministic metrics, wall-clock timing, and its time series."""

    spec: EpisodeSpec
    variant: str
    metrics: dict[str, Any]  # deterministic: identical for the same spec and variant
    timing: dict[str, float | None]  # wall clock (s, ms): differs between runs
    series: dict[str, np.ndarray] | None  # per env step, see SERIES_FIELDS
    backend: str | None = None  # the stack's backend that ran it, "python" or "native"


# Per-step time series (row k = after step k): name -> columns.
SERIES_FIELDS = {
    "time": 1,  # s
    "command": 3,  # applied vx, vy m/s (yaw frame), wz rad/s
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
    # On a field only (EpisodeLogger(feet=True)):
    "foot_contact": 4,  # 1 where the foot sphere touches the ground after the step (MuJoCo contacts), FL FR HL HR
    "foot_position": 12,  # foot-sphere centres after the step, world, m, (x, y, z) per foot FL FR HL HR
}
FOOT_SERIES = ("foot_contact", "foot_position")  # logged on a field only


def env_options(spec: EpisodeSpec, variant: str | None = None) -> dict[str, Any]:
    """Return the ``gym.make`` options of the spec's world and stack settings (all but the controller).

    A field (stones or gaps) is the env's ``field`` (with ``foothold_map`` and ``map_error`` when
    the spec has them); ``steer`` passes through; a spec's ``latency`` or ``k_feedback`` gives a
    ``stack_config`` (the paper's stack with that solve delay for every variant, ``variant``
    included, or that gain of eq. 11); a "walk" or "ramp" command faster than the stack's vx
    clip lifts the clip to its top speed (``command_limits``).
    """
    options = {
        "command": episode_command(spec),
        "episode_duration": spec.duration,
        "friction": spec.friction,
        "compensation": spec.compensation,
        "terrain_height": spec.terrain.height,
        "terrain_seed": spec.terrain.seed,
        "terrain_friction_spread": spec.terrain.friction_spread,
        "extra_masses": spec.masses,
        "pushes": tuple(push.base_push() for push in spec.pushes),
        "sensor_noise": spec.noise,
    }
    if spec.latency is not None or spec.k_feedback is not None:
        config = StackConfig(wbc=WBCConfig(compensation=spec.compensation))
        if spec.latency is not None:
            names = [*config.latency, *([variant] if variant is not None and variant not in config.latency else [])]
            config = replace(config, latency=dict.fromkeys(names, spec.latency))
        if spec.k_feedback is not None:
            config = replace(config, planner=replace(config.planner, k_feedback=spec.k_feedback))
        options["stack_config"] = config
    if spec.imu_tilt is not None:
        options["imu_tilt"] = spec.imu_tilt
    layout = spec.terrain.layout()
    if layout is not None:
        options["field"] = layout
    if spec.foothold_map:
        options["foothold_map"] = True
        if spec.map_error is not None:
            options["map_error"] = spec.map_error
    if spec.steer:
        options["steer"] = True
    limits = StackConfig().command_limits
    top = command_top_speed(spec)
    if top is not None and top > limits[0]:
        options["command_limits"] = (top, *limits[1:])
    return options


def make_env(
    spec: EpisodeSpec,
    variant: str,
    timing: bool = False,
    visual_meshes: bool = False,
    measurement_hook: Callable | None = None,
    observation: str = "default",
    tick_stats: bool = False,
    footstep_scale: float | None = None,
) -> gym.Env:
    """Return the env of the spec for ``variant`` (not reset); ``observation``, ``tick_stats``,
    ``footstep_scale`` (None: the env's default): the env's options."""
    from solo_gym import ENV_ID  # registers the env

    options = env_options(spec, variant)
    if footstep_scale is not None:
        options["footstep_scale"] = footstep_scale
    return gym.make(
        ENV_ID,
        controller=variant,
        timing=timing,
        visual_meshes=visual_meshes,
        measurement_hook=measurement_hook,
        observation=observation,
        tick_stats=tick_stats,
        **options,
    )


def policy_spec(spec: EpisodeSpec, policy: Policy) -> EpisodeSpec:
    """Return ``spec`` with the settings ``policy`` was trained with where the spec leaves them unset.

    A ``k_feedback`` the spec sets stays (e.g. an evaluation over gains); the foothold map is
    switched on where the ground has a field to map (elsewhere there is nothing to map).
    """
    changes: dict[str, Any] = {}
    for name, value in policy.spec_settings().items():
        if name == "foothold_map":
            if spec.terrain.layout() is not None and not spec.foothold_map:
                changes[name] = True
        elif getattr(spec, name) is None:
            changes[name] = value
    return replace(spec, **changes) if changes else spec


class EpisodeLogger:
    """What one episode's metrics need, per env step: the series, the torque peak and foot slip.

    :meth:`end_step` closes an env step from its ``info``: it appends the step's row to the
    series (SERIES_FIELDS) and folds in the step's ``info["tick_stats"]`` (an env made with
    ``tick_stats=True``, :class:`solo_gym.tick_stats.TickStats`): peak |motor torque| and the
    contact-point speed of settled feet over the step's control ticks.
    """

    def __init__(self, feet: bool = False) -> None:
        self.feet = bool(feet)  # also log the feet's contacts and positions (FOOT_SERIES), for a field's missteps
        self.start()

    def start(self) -> None:
        """Forget everything gathered so far."""
        self.slip_sum = 0.0
        self.slip_count = 0
        self.slip_max = 0.0
        self.torque_peak = 0.0
        self.rows: dict[str, list] = {name: [] for name in SERIES_FIELDS if self.feet or name not in FOOT_SERIES}

    def end_step(self, physics, info: dict[str, Any]) -> None:
        """Close an env step: fold its peaks into the episode's and append its row (``info`` of the step)."""
        stats = info["tick_stats"]
        torque, slip = stats["torque_peak"], stats["slip_max"]
        self.torque_peak = max(self.torque_peak, torque)
        self.slip_max = max(self.slip_max, slip)
        self.slip_sum += stats["slip_sum"]
        self.slip_count += stats["slip_count"]
        rows = self.rows
        rows["time"].append(info["time"])
        rows["command"].append(info["command"])
        rows["velocity"].append(info["base_velocity"])
        rows["position"].append(physics.base_pos_world())
        rows["linvel_world"].append(physics.base_linvel_world())
        rot = physics.xmat_base_view
        rows["yaw"].append(float(yaw_from_matrix(rot.reshape(3, 3))))
        rows["torque_peak"].append(torque)
        rows["slip_peak"].append(slip)
        rows["mpc_iterations"].append(info.get("mpc_iterations", 0))
        rows["mpc_solve_time"].append(info.get("mpc_solve_time", math.nan))
        tick = info.get("tick_time") or {}
        rows["tick_time"].append(tick.get("total", math.nan))
        rows["wbc_time"].append(tick.get("ik", math.nan) + tick.get("qp", math.nan) if tick else math.nan)
        if self.feet:
            rows["foot_contact"].append(physics.foot_contacts())
            rows["foot_position"].append(physics.foot_pos_world().ravel())

    def series(self) -> dict[str, np.ndarray]:
        """Return the series so far, name -> array (steps,) or (steps, columns)."""
        return {name: np.asarray(values, dtype=float) for name, values in self.rows.items()}

    @property
    def slip_mean(self) -> float:
        """Mean contact-point speed of settled feet in contact over the episode, m/s."""
        return self.slip_sum / self.slip_count if self.slip_count else 0.0


def run_episode(
    spec: EpisodeSpec,
    variant: str,
    timing: bool = False,
    keep_series: bool = True,
    wrap: Callable[[gym.Env], gym.Env] | None = None,
    visual_meshes: bool = False,
    policy=None,
) -> EpisodeResult:
    """Run ``spec`` with the MPC ``variant`` and return its result.

    ``timing``: measure solve and tick wall-clock times (``EpisodeResult.timing``); ``wrap``:
    wraps the env (e.g. a recorder) before the episode; ``visual_meshes``: keep the robot's
    meshes (for recording; no effect on the physics); ``policy``: a footstep policy (a path or
    a :class:`solo_gym.policy.Policy` trained on ``variant``) that sets the residuals at every
    step, in the env it was trained for (its observation, footstep scale and settings,
    :func:`policy_spec`; default: zero residuals, the pure MPC).
    """
    observation, footstep_scale = "default", None
    if policy is not None:
        from solo_gym.footstep_obs import FOOTSTEP_OBS_DIM

        policy = load_policy(policy)
        policy.check_env(variant, FOOTSTEP_OBS_DIM)
        spec = policy_spec(spec, policy)
        observation, footstep_scale = policy.observation, policy.footstep_scale
    logger = EpisodeLogger(feet=spec.terrain.layout() is not None)
    env = make_env(
        spec,
        variant,
        timing=timing,
        visual_meshes=visual_meshes,
        observation=observation,
        tick_stats=True,
        footstep_scale=footstep_scale,
    )
    if wrap is not None:
        env = wrap(env)
    try:
        return _run(env, spec, variant, logger, timing, keep_series, policy)
    finally:
        env.close()


def _run(env, spec, variant, logger: EpisodeLogger, timing: bool, keep_series: bool, policy=None) -> EpisodeResult:
    physics = env.unwrapped.physics
    wall_start = _time.perf_counter()
    obs, _ = env.reset(seed=spec.seed)
    logger.start()
    action = np.zeros(env.action_space.shape, dtype=np.float32)
    info: dict[str, Any] = {}
    termination = None
    while True:  # the env truncates at the spec's duration
        if policy is not None:
            action = policy(obs)
        obs, _, terminated, truncated, info = env.step(action)
        logger.end_step(physics, info)
        if terminated or truncated:
            termination = info["termination"]
            break
    wall = _time.perf_counter() - wall_start
    series = logger.series()
    metrics = _episode_metrics(spec, series, termination, info, logger)
    timings = _timing_metrics(series, wall) if timing else {"wall_time": wall}
    backend = env.unwrapped.backend
    return EpisodeResult(spec, variant, metrics, timings, series if keep_series else None, backend)


def _episode_metrics(spec, series, termination, info, logger: EpisodeLogger) -> dict[str, Any]:
    time = series["time"]
    failed = termination not in TERMINATION_OK
    out: dict[str, Any] = {
        "duration": float(time[-1]) if time.size else 0.0,
        "termination": termination,
        "fell": bool(failed),
        "fall_time": float(time[-1]) if failed else None,
    }
    out.update(tracking_metrics(time, series["velocity"], series["command"], spec.hold_window))
    out.update(_speed_metrics(series))
    out["peak_torque"] = logger.torque_peak
    out["slip_mean"] = logger.slip_mean
    out["slip_max"] = logger.slip_max
    iterations = series["mpc_iterations"]
    out["mpc_iterations_mean"] = float(iterations.mean()) if iterations.size else 0.0
    out["mpc_iterations_max"] = int(iterations.max()) if iterations.size else 0
    out["mpc_failures"] = int(info.get("mpc_failures", 0))
    out["wbc_failures"] = int(info.get("wbc_failures", 0))
    out.update(_push_metrics(spec, series, failed))
    out.update(_field_metrics(spec, series, failed))
    return out


def _field_metrics(spec: EpisodeSpec, series, failed: bool) -> dict[str, Any]:
    """Return distance (m), crossed and missteps on a field of stones or gaps (nothing on other ground)."""
    layout = spec.terrain.layout()
    if layout is None:
        return {}
    position = series["position"].reshape(-1, 3)
    landed = touchdowns(series["foot_contact"].reshape(-1, 4) > 0.5, series["foot_position"].reshape(-1, 4, 3))
    return {
        "distance": distance(position),
        "crossed": crossed(position, failed, layout.field_end),
        "missteps": missteps(landed.foot_pos_world, FootholdMap(layout), FOOT_RADIUS),
    }


def _speed_metrics(series) -> dict[str, float | None]:
    """Return final_command_vx (m/s, the applied command at the end or the fall) and vx_top (m/s).

    ``vx_top`` is the largest forward velocity averaged over one gait period (the trot's own
    oscillation averaged out), None if the episode is shorter than a period.
    """
    command, vx = series["command"].reshape(-1, 3), series["velocity"].reshape(-1, 3)[:, 0]
    period = GAIT.n_rows  # env steps per gait period
    top = float(np.convolve(vx, np.full(period, 1.0 / period), mode="valid").max()) if vx.size >= period else None
    return {"final_command_vx": float(command[-1, 0]) if len(command) else 0.0, "vx_top": top}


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
