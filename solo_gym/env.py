"""``solo_gym/Solo12-v0``: Solo-12 in MuJoCo tracking a velocity command.

:class:`Solo12Env` is the env of both modes; built with ``controller=None`` (the default) it is
a :class:`solo_gym.env_joint_targets.JointTargetEnv` (an action is 12 joint targets tracked by the
motor-board PD at kp = 6), with a variant (``"linear"``, ``"nonlinear"``, ``"footsteps"`` or a
registered one) a :class:`solo_gym.env_controller.ControllerEnv`, where the paper's whole stack
runs inside ``step`` (estimator, gait, footsteps, swing, MPC with its solve latency, IK + QP WBC,
motor PD at kp = 3, kd = 0.3) and the action is a residual on the footstep heuristic. This module
holds what the two share: the arguments, the world, commands and pushes, the observation, the
reward, the episode's end, rendering and pickling.

Observation (float64, layout in :data:`OBS_LAYOUT`): IMU orientation quaternion world_R_base
wxyz (4), gyro in the base frame rad/s (3), joint positions rad (12), joint velocities rad/s
(12), previous action (12, or 8 with a controller; ``env.obs_layout``), applied command (vx m/s,
vy m/s, wz rad/s) (3). With a controller ``info`` adds the solver statistics (``mpc_status``,
``mpc_iterations``, ``mpc_failures``, ``mpc_solution_age`` in ticks, ``wbc_status``,
``wbc_failures``, ...), all deterministic; ``timing=True`` adds ``mpc_solve_time`` (s) and
``tick_time`` per block (s). ``lean_info=True`` keeps only :data:`LEAN_INFO_KEYS` (and the keys of
events: ``error``, ``push_force``), for vector envs, where every key is pickled and merged per step.

Commands: in both modes a velocity command beyond ``command_limits`` (default ±(1.0 m/s,
0.5 m/s, 1.2 rad/s), the stack's ``StackConfig.command_limits``; the paper reached 1.0 m/s) is
clipped, with a logged warning once per episode. The clipped command is the one applied: the
stack tracks it, the observation holds it and the reward measures against it (``info["command"]``);
``info["command_requested"]`` is what the command profile asked for, and
``info["commands_clipped"]`` counts the control ticks (env steps without a controller) clipped.

Perturbations of the simulated world (:mod:`solo_gym.perturbations`) are options too:
``extra_masses`` (built into the MuJoCo model, unknown to the controller), ``pushes`` (forces on
the base during chosen steps; ``info["push_force"]``, world frame N, while the episode has any) and,
with a controller, ``sensor_noise`` on the readings the stack gets (observations stay clean).

Episodes start with the robot standing on the floor at q_init plus a small uniform joint jitter
(``reset_noise`` rad) drawn from ``np_random``; they end with ``truncated=True`` at the
command's duration (11 s for the paper scenarios), ``terminated=True`` on a fall (base lower
than 0.12 m above the local ground, tilted more than 60°, or trunk on the ground), when the
simulation diverges, or when the stack fails numerically (:class:`controllers.errors.ControllerError`,
reason in ``info["error"]``). Any other exception, e.g. from a ``measurement_hook``, propagates.

Fields of stepping stones or gaps (``field``, :mod:`solo_gym.terrain`) put the tops at z = 0 and
pits below; the local ground is then the tops around the robot. With ``foothold_map=True`` the
stack is handed, before every MPC period, the tops near the robot as convex regions in its frame
h (from the true base pose, shifted by ``map_error``): its footstep targets are projected onto
them and the footsteps MPC keeps its touchdowns inside them.
With ``steer`` an operator who sees the robot steers it along the x axis, as the paper's
joystick did (:mod:`solo_gym.steering`): the applied command (the stack's, ``info["command"]``)
is the clipped profile plus the operator's correction from the true base pose.

A pickled or copied env continues where the original was, with a controller too: the stack
(whose OSQP workspaces do not pickle) is rebuilt and replayed through the inputs it got since the
last reset (:mod:`solo_gym.stack_replay`), so the copy's next steps equal the original's (with
``latency="measured"`` the replay measures its solve delays again).

The step in parts (``step`` = :meth:`Solo12Env.begin_step`, :meth:`Solo12Env.run_ticks`,
:meth:`Solo12Env.end_step`) lets :mod:`solo_gym.vector` run many envs' ticks in one native call
(:meth:`Solo12Env.pool_task`).
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, fields, is_dataclass, replace
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from controllers.config import N_JOINTS, EstimatorConfig, StackConfig, WBCConfig, q_init_joints
from controllers.geometry import yaw_from_matrix
from controllers.interface import Measurement
from controllers.mpc import BUILTIN_VARIANTS, variant_names
from controllers.robot import JOINT_NAMES
from solo_gym import render as render_utils
from solo_gym.commands import COMMAND_DIM, Command, CommandSchedule, VelocityFn, make_command
from solo_gym.footstep_obs import FOOTSTEP_OBS_LAYOUT, FOOTSTEP_SCALE, OBSERVATIONS
from solo_gym.model import (
    _CONTACT_CHECK_CLEARANCE,
    JOINT_LIMITS,
    OFFSCREEN_HEIGHT,
    OFFSCREEN_WIDTH,
    TRACKING_CAMERA,
    ModelConfig,
    Physics,
    same_ground,
    standing_qpos,
)
from solo_gym.perturbations import BasePush, ExtraMass, PushSchedule, SensorNoise, SensorNoiseHook
from solo_gym.plant import EnvPlants, Readout, readout_velocity_h
from solo_gym.rewards import REWARD_TERMS, RewardConfig, env_reward_terms, lin_vel_tracking, yaw_rate_tracking  # noqa: F401  (re-exported)
from solo_gym.steering import SteerConfig
from solo_gym.terrain import FieldLayout, MapRegions
from solo_gym.tick_stats import TickStats
from solo_gym.validation import check_bool, check_instances, check_int, check_number


def obs_layout(action_dim: int) -> dict[str, slice]:
    """Return the observation layout (name -> slice) for an action of ``action_dim`` values."""
    sizes = (
        ("imu_quat", 4),  # world_R_base, wxyz
        ("gyro", 3),  # rad/s, base frame
        ("joint_pos", N_JOINTS),  # rad, order controllers.robot.JOINT_NAMES
        ("joint_vel", N_JOINTS),  # rad/s
        ("prev_action", action_dim),  # the last action applied, in [-1, 1]
        ("command", COMMAND_DIM),  # applied vx m/s, vy m/s (yaw frame), wz rad/s
    )
    layout, start = {}, 0
    for name, size in sizes:
        layout[name] = slice(start, start + size)
        start += size
    return layout


# Observation layout of the joint-target mode (no controller).
OBS_LAYOUT: dict[str, slice] = obs_layout(N_JOINTS)
OBS_DIM = OBS_LAYOUT["command"].stop  # 46

# Controller variants: the paper's Table I names, and any registered one (controllers.mpc.variant_names).
CONTROLLER_NAMES = BUILTIN_VARIANTS
ESTIMATOR_MODES = ("filter", "ground_truth")
# The stack's configuration when none is given: its MPC period is the default env step (one
# source for the control period: StackConfig's gait row = mpc_every ticks).
DEFAULT_STACK_CONFIG = StackConfig()
DEFAULT_CONTROL_PERIOD = DEFAULT_STACK_CONFIG.period  # seconds, one MPC period
MAX_CONTROL_PERIOD = 1.0  # seconds per env step, sanity bound
# Largest reset jitter that keeps every jittered joint inside its limits (radians).
MAX_RESET_NOISE = min(JOINT_LIMITS[n.split("_")[1]] - abs(q) for n, q in zip(JOINT_NAMES, q_init_joints(), strict=True))
# Start-up (controller mode): the robot settles on the floor under a stiff PD before the gait
# starts, as the authors' put-on-floor phase did (quadruped-reactive-walking).
SETTLE_TIME = 0.3  # seconds, not counted in the episode
SETTLE_KP = 6.0  # Nm/rad
TERMINATION_CONTROLLER = "controller_error"

TERMINATION_FALL = "fall"
TERMINATION_DIVERGED = "diverged"
TERMINATION_TIME_LIMIT = "time_limit"
# A new world at a reset: in place (no compile) on the same kind of ground (solo_gym.model.same_ground).
_GROUND_OPTIONS = ("terrain_height", "terrain_seed", "terrain_friction_spread", "field")
_WORLD_OPTIONS = ("friction", "extra_masses", "sensor_noise", *_GROUND_OPTIONS)
RESET_OPTIONS = ("command", "pushes", *_WORLD_OPTIONS)
# What info holds with lean_info=True (besides the keys of events: error, push_force).
LEAN_INFO_KEYS = ("command", "base_velocity", "time", "termination")


class PendingStep(NamedTuple):
    """One env step between :meth:`Solo12Env.begin_step` and :meth:`Solo12Env.end_step`."""

    action: np.ndarray  # validated, clipped
    push_force: np.ndarray | None  # world N on the base during the step
    ticks: Any  # the stack's ticks to run (solo_gym.env_controller.StepTicks; None: joint targets, simulated)


@dataclass(frozen=True)
class TerminationConfig:
    """When an episode counts as a fall."""

    min_base_height: float = 0.12  # metres, base origin above the floor (standing: ~0.241)
    max_tilt: float = math.radians(60.0)  # radians between the base z axis and the vertical
    trunk_contact: bool = True  # the trunk box touching the floor is a fall
    # A lower leg on the ground is a fall: the robot kneels (a trotting robot touches the ground
    # with its feet only; without this, a robot sinking under a payload rests on its shanks).
    shank_contact: bool = True


def _map_error(value: Any) -> tuple[float, float]:
    """Return ``value`` as a finite (dx, dy) in metres or raise ValueError."""
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) != 2:
        raise ValueError(f"map_error must be (dx, dy) in metres (frame h), got {value!r}")
    return tuple(check_number(v, f"map_error {name} (m)") for name, v in zip("xy", value, strict=True))  # type: ignore[return-value]


def _command_limits(value: Any) -> tuple[float, float, float]:
    """Return ``value`` as 3 positive finite limits (vx m/s, vy m/s, wz rad/s) or raise."""
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) != COMMAND_DIM:
        raise ValueError(f"command_limits must be 3 numbers (vx m/s, vy m/s, wz rad/s), got {value!r}")
    names = ("vx", "vy", "wz")
    return tuple(  # type: ignore[return-value]
        check_number(v, f"command_limits {name}", low=0.0, low_open=True) for name, v in zip(names, value, strict=True)
    )


class Solo12Env(gym.Env, gym.utils.RecordConstructorArgs):
    """Solo-12 quadruped in MuJoCo tracking a velocity command (details in the module docstring).

    ## Action space

    | ``controller``    | space             | an action is                                            |
    |-------------------|-------------------|---------------------------------------------------------|
    | None              | Box(-1, 1, (12,)) | joint offsets from q_init, times ``action_scale`` rad   |
    | a variant         | Box(-1, 1, (8,))  | footstep residuals xy per foot (FL FR HL HR), times     |
    |                   |                   | ``footstep_scale`` m                                    |

    Values outside [-1, 1] are clipped.

    ## Observation space

    ``observation="default"``: Box(-inf, inf, (OBS_DIM,)) float64, ``env.obs_layout``
    (:func:`obs_layout`; :data:`OBS_DIM` = 46 without a controller, 42 with one):

    | slot            | size    | unit                                         |
    |-----------------|---------|----------------------------------------------|
    | ``imu_quat``    | 4       | world_R_base, wxyz                           |
    | ``gyro``        | 3       | rad/s, base frame                            |
    | ``joint_pos``   | 12      | rad, order ``controllers.robot.JOINT_NAMES`` |
    | ``joint_vel``   | 12      | rad/s                                        |
    | ``prev_action`` | 12 or 8 | the last action, in [-1, 1]                  |
    | ``command``     | 3       | applied vx, vy m/s (yaw frame), wz rad/s     |

    ``observation="footstep"`` (with a controller): the stack's estimates and plan,
    :data:`solo_gym.footstep_obs.FOOTSTEP_OBS_LAYOUT`.

    ## Rewards

    Σ weight · term of :class:`solo_gym.rewards.RewardConfig` (``reward=``), each term in
    ``info["reward_terms"]``:

    | term                  | value                           | default weight |
    |-----------------------|---------------------------------|----------------|
    | ``lin_vel_tracking``  | exp(-‖v_xy - v_ref_xy‖² / 0.25) | 1.0            |
    | ``yaw_rate_tracking`` | exp(-(wz - wz_ref)² / 0.25)     | 0.5            |
    | ``torque``            | Σ τ², Nm²                       | -1e-3          |
    | ``action_rate``       | Σ (a - a_prev)²                 | -0.01          |
    | ``alive``             | 1 standing, 0 on the fall       | 0.1            |

    A diverged simulation or a controller error gives 0 for every term.

    ## Starting state

    Standing on the floor at q_init plus a uniform joint jitter of ±``reset_noise`` rad.

    ## Episode end

    | ending                                                    | flags          | ``info["termination"]``  |
    |-----------------------------------------------------------|----------------|--------------------------|
    | the command's duration (or ``episode_duration``)          | ``truncated``  | ``"time_limit"``         |
    | a fall (height, tilt, trunk or shank on the local ground) | ``terminated`` | ``"fall"``               |
    | the simulation diverges                                   | ``terminated`` | ``"diverged"``           |
    | the stack fails numerically (reason in ``info["error"]``) | ``terminated`` | ``"controller_error"``   |

    ## Version history

    - v0: the only version (``solo_gym/Solo12-v0``).

    ## Arguments

    Args:
        controller: None (joint-position actions) or the MPC variant of the whole stack,
            ``"linear"``, ``"nonlinear"`` or ``"footsteps"`` (footstep-residual actions).
        command: ``"straight"``, ``"s-turn"``, ``"random"``, a :class:`Command`, or a callable
            ``f(t) -> (vx, vy, wz)`` (yaw frame, m/s and rad/s). ``reset(options={"command": ...})``
            overrides it for one episode.
        control_period: seconds per env step, a multiple of ``physics_dt`` (and of the control
            tick with a controller), at most 1 s; None: one MPC period of the stack's config
            (``StackConfig().period``, 0.02 s by default) in both modes.
        render_mode: None, ``"rgb_array"`` (works headless) or ``"human"`` (needs a display).
        physics_dt: physics step, seconds (1 ms or an integer divisor of it).
        friction: floor sliding friction.
        kp, kd: motor PD gains, Nm/rad and Nm s/rad, scalars or (12,); None: the mode's
            default (joint targets: 6 and 0.3).
        action_scale: radians per unit of action, scalar or (12,).
        reward: weights of the reward terms.
        termination: fall conditions.
        reset_noise: half-width of the uniform joint jitter at reset, radians, in
            [0, :data:`MAX_RESET_NOISE`] (jittered joints stay inside their limits).
        episode_duration: seconds; overrides the command's own duration when given.
        timing: add wall-clock ``info["physics_time"]`` (s) — the only key that then differs
            between identical runs. True or False.
        width, height: size of ``rgb_array`` images, pixels (at most 1280 x 960).
        visual_meshes: keep the robot's meshes in the model (False: primitives only).
        compensation: with a controller, the contact-force compensation of paper eq. 9 on/off
            (True or False).
        estimator: with a controller, ``"filter"`` (IMU + kinematics complementary filters) or
            ``"ground_truth"`` (simulator base state).
        latency: with a controller, ``"fixed"`` (deterministic solve delay per variant, paper
            §V-A) or ``"measured"`` (the real solve time; runs then differ).
        footstep_scale: metres per unit of the footstep-residual action.
        stack_config: a full :class:`controllers.config.StackConfig` (overrides the three
            options above it when given).
        terrain_height, terrain_seed: bumpy ground, metres and seed of the heightfield
            (:func:`solo_gym.model.bumpy_terrain`); 0 m: flat floor.
        terrain_friction_spread: friction patches on the bumpy ground, each 0.5 m square with
            friction ``friction * (1 + spread * u)``, u uniform in [-1, 1] from the terrain seed
            (:func:`solo_gym.model.friction_patches`); 0: one friction.
        imu_tilt: (roll, pitch) radians, the IMU's mounting error in the base; the stack takes
            the IMU as aligned, so its attitude estimate is off by as much.
        measurement_hook: with a controller, ``f(physics, measurement) -> measurement`` called
            at every control tick before the stack reads the sensors, after ``sensor_noise``
            (evaluation tools, e.g. per-tick logging); it must return a
            :class:`~controllers.interface.Measurement` (TypeError otherwise); None: the sensors
            as simulated.
        command_limits: largest |vx| (m/s), |vy| (m/s), |wz| (rad/s) applied; larger commands are
            clipped. None: the stack config's (default (1.0, 0.5, 1.2)); given, it replaces them
            in the stack config too, e.g. ``command_limits=(2.0, 0.5, 1.2)`` to try past 1 m/s.
        extra_masses: :class:`~solo_gym.perturbations.ExtraMass` point masses fixed to the base,
            built into the MuJoCo model (the controller's model does not know them).
        pushes: :class:`~solo_gym.perturbations.BasePush` forces on the base, applied inside
            ``step`` at their steps; ``reset(options={"pushes": ...})`` overrides them for one episode.
        sensor_noise: with a controller, a :class:`~solo_gym.perturbations.SensorNoise` on the
            IMU and encoder readings the stack gets (its stream restarts from its seed at every
            reset); None: none.
        backend: with a controller, ``"python"`` or ``"native"`` (the C++ tick, see
            :mod:`controllers.native`); None: native when built (``SOLO_GYM_BACKEND`` overrides).
        tick_stats: with a controller, report ``info["tick_stats"]`` at every step: the torque
            peak and the feet's contact-point speeds over the step's control ticks
            (:class:`solo_gym.tick_stats.TickStats`; what :func:`solo_gym.rollout.run_episode`
            measures). True or False.
        observation: ``"default"`` (layout above) or, with a controller, ``"footstep"``: the
            footstep-policy observation of :mod:`solo_gym.footstep_obs` (estimates and plan only).
        lean_info: True: ``info`` holds only :data:`LEAN_INFO_KEYS`, plus ``error`` and
            ``push_force`` when they occur, ``physics_time`` with ``timing`` and ``tick_stats``
            when asked (no solver statistics, reward terms or requested command: cheaper to
            build, and to pickle and merge in a vector env); False: all of them.
        field: a field of stepping stones or gaps (:class:`solo_gym.terrain.FieldLayout`, e.g.
            ``Terrain("stones", seed).layout()``): tops at z = 0, pits below; falls are then
            measured from the local ground. None: no field.
        foothold_map: with a controller and a field, hand the stack the field's tops near the
            robot once per MPC period (convex polygons in frame h from the true base pose,
            :class:`solo_gym.terrain.MapRegions`); its footstep targets are then projected onto
            them. True or False.
        map_error: (dx, dy) metres in frame h added to the map's regions (a perception error);
            needs ``foothold_map`` when not zero.
        steer: with a controller, an operator steers the walk along the x axis (True, or the
            gains as a :class:`solo_gym.steering.SteerConfig`): once per env step, from the true
            base pose, the applied command gets a clipped proportional correction of the heading
            (yaw rate) and of the lateral offset from y = 0 (lateral velocity). False: none.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": int(round(1.0 / DEFAULT_CONTROL_PERIOD))}
    # What a mode without a controller leaves unset (solo_gym.env_controller.ControllerEnv sets them).
    stack = None  # the control stack
    backend: str | None = None  # the stack's, "python" or "native"
    substeps_per_tick = 1  # physics steps per control tick
    _stack_log = None  # solo_gym.stack_replay.StackInputLog
    _action_meaning = "actions in [-1, 1]"

    def __new__(cls, controller: str | None = None, *args: Any, **kwargs: Any) -> Solo12Env:
        """Return the env of the mode ``controller`` asks for (a subclass of this one)."""
        if cls is Solo12Env:
            from solo_gym.env_controller import ControllerEnv
            from solo_gym.env_joint_targets import JointTargetEnv

            cls = JointTargetEnv if controller is None else ControllerEnv
        return super().__new__(cls)

    def __init__(
        self,
        controller: str | None = None,
        command: str | Command | VelocityFn = "straight",
        control_period: float | None = None,
        render_mode: str | None = None,
        physics_dt: float = 0.001,
        friction: float = 1.0,
        kp: float | np.ndarray | None = None,
        kd: float | np.ndarray | None = None,
        action_scale: float | np.ndarray = 0.5,
        reward: RewardConfig = RewardConfig(),  # noqa: B008 (frozen)
        termination: TerminationConfig = TerminationConfig(),
        reset_noise: float = 0.02,
        episode_duration: float | None = None,
        timing: bool = False,
        width: int = render_utils.DEFAULT_WIDTH,
        height: int = render_utils.DEFAULT_HEIGHT,
        visual_meshes: bool = True,
        compensation: bool = True,
        estimator: str = "filter",
        latency: str = "fixed",
        footstep_scale: float = FOOTSTEP_SCALE,
        stack_config: StackConfig | None = None,
        terrain_height: float = 0.0,
        terrain_seed: int = 0,
        terrain_friction_spread: float = 0.0,
        imu_tilt: Sequence[float] = (0.0, 0.0),
        measurement_hook: Callable[[Physics, Measurement], Measurement] | None = None,
        command_limits: Sequence[float] | None = None,
        extra_masses: Sequence[ExtraMass] = (),
        pushes: Sequence[BasePush] = (),
        sensor_noise: SensorNoise | None = None,
        backend: str | None = None,
        observation: str = "default",
        tick_stats: bool = False,
        lean_info: bool = False,
        field: FieldLayout | None = None,
        foothold_map: bool = False,
        map_error: Sequence[float] = (0.0, 0.0),
        steer: bool | SteerConfig = False,
    ) -> None:
        # The arguments as given (not copied), for config_dict() and gymnasium's spec tools.
        args = {name: value for name, value in locals().items() if name not in ("self", "__class__")}
        gym.utils.RecordConstructorArgs.__init__(self, _disable_deepcopy=True, **args)
        if observation not in OBSERVATIONS or (observation == "footstep" and controller is None):
            raise ValueError(
                f"observation must be one of {', '.join(OBSERVATIONS)} ('footstep' needs a controller), "
                f"got {observation!r} with controller={controller!r}"
            )
        self.observation = observation
        if controller is not None and controller not in variant_names():
            raise ValueError(f"unknown controller {controller!r}; valid: None or one of {', '.join(variant_names())}")
        if estimator not in ESTIMATOR_MODES:
            raise ValueError(f"unknown estimator {estimator!r}; valid: {', '.join(ESTIMATOR_MODES)}")
        self.footstep_scale = check_number(footstep_scale, "footstep_scale (m)", low=0.0)
        self.controller = controller
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"unknown render_mode {render_mode!r}; valid: None, {', '.join(self.metadata['render_modes'])}"
            )
        if not isinstance(reward, RewardConfig):
            raise TypeError(f"reward must be a RewardConfig, got {type(reward).__name__}")
        if not isinstance(termination, TerminationConfig):
            raise TypeError(f"termination must be a TerminationConfig, got {type(termination).__name__}")
        if stack_config is not None and not isinstance(stack_config, StackConfig):
            raise TypeError(f"stack_config must be a StackConfig or None, got {type(stack_config).__name__}")
        self.reset_noise = check_number(reset_noise, "reset_noise (rad)", low=0.0, high=MAX_RESET_NOISE)
        self.timing = check_bool(timing, "timing")
        self.lean_info = check_bool(lean_info, "lean_info")
        compensation = check_bool(compensation, "compensation")
        visual_meshes = check_bool(visual_meshes, "visual_meshes")
        self.width = check_int(width, "width (pixels)", low=1, high=OFFSCREEN_WIDTH)
        self.height = check_int(height, "height (pixels)", low=1, high=OFFSCREEN_HEIGHT)
        if episode_duration is not None:
            episode_duration = check_number(episode_duration, "episode_duration (s)", low=0.0, low_open=True)
        # Fail early on a bad name or type ("random" is drawn at each reset, so not here).
        if not (isinstance(command, str) and command == "random"):
            make_command(command, duration=episode_duration)
        self._pushes = check_instances(pushes, BasePush, "pushes")
        if sensor_noise is not None and not isinstance(sensor_noise, SensorNoise):
            raise TypeError(f"sensor_noise must be a SensorNoise or None, got {type(sensor_noise).__name__}")
        if sensor_noise is not None and sensor_noise.active and controller is None:
            raise ValueError("sensor_noise acts on the readings the stack gets: it needs a controller")
        self._noise_hook = SensorNoiseHook(sensor_noise) if sensor_noise is not None and sensor_noise.active else None

        self.model_config = ModelConfig(
            physics_dt=physics_dt,
            friction=friction,
            visual_meshes=visual_meshes,
            terrain_height=terrain_height,
            terrain_seed=terrain_seed,
            terrain_friction_spread=terrain_friction_spread,
            imu_tilt=imu_tilt,
            extra_masses=extra_masses,
            field=field,
        )
        if measurement_hook is not None and not callable(measurement_hook):
            raise TypeError(f"measurement_hook must be callable or None, got {type(measurement_hook).__name__}")
        self.measurement_hook = measurement_hook
        # Foothold regions of the stack's per-period input (ControlStack.set_foothold_regions):
        # f(physics) -> convex polygons (k_i, 2) in the stack's frame h, or None, called before
        # the first tick of every MPC period. None: no map (the stack gets none).
        self.foothold_source: Callable[[Physics], Sequence[np.ndarray] | None] | None = None
        self.map_error = _map_error(map_error)
        if check_bool(foothold_map, "foothold_map"):
            if field is None or controller is None:
                raise ValueError(
                    "foothold_map hands a field's tops to the stack: it needs a field and a controller, "
                    f"got field={None if field is None else field.kind!r}, controller={controller!r}"
                )
            self.foothold_source = MapRegions(self.map_error)
        elif any(self.map_error):
            raise ValueError(f"map_error shifts the foothold map: it needs foothold_map=True, got {self.map_error}")
        # The operator's steering (solo_gym.steering): None, or the gains of its correction of the
        # applied command from the true base pose, once per env step.
        if isinstance(steer, SteerConfig):
            self.steer: SteerConfig | None = steer
        else:
            self.steer = SteerConfig() if check_bool(steer, "steer") else None
        if self.steer is not None and controller is None:
            raise ValueError("steer corrects the command the stack tracks: it needs a controller")
        if stack_config is None:
            stack_config = StackConfig(
                wbc=WBCConfig(compensation=compensation),
                estimator=EstimatorConfig(ground_truth=estimator == "ground_truth"),
                latency_mode=latency,
            )
        if command_limits is not None:
            stack_config = replace(stack_config, command_limits=_command_limits(command_limits))
        if control_period is None:
            control_period = stack_config.period
        control_period = check_number(
            control_period, "control_period (s)", low=0.0, high=MAX_CONTROL_PERIOD, low_open=True
        )
        n_substeps = control_period / physics_dt
        if not (n_substeps >= 1 and abs(n_substeps - round(n_substeps)) < 1e-9):
            raise ValueError(
                f"control_period must be a positive multiple of physics_dt={physics_dt} s, got {control_period!r}"
            )
        self.control_period = control_period
        self.n_substeps = int(round(n_substeps))
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / self.control_period))}
        self.reward_config = reward
        self.termination_config = termination
        self._cos_max_tilt = math.cos(termination.max_tilt)
        self._command_spec = command  # the command of every episode (a reset's option overrides it)
        self._episode_duration = episode_duration
        self.action_scale = self._per_joint(action_scale, "action_scale")
        self._stack_config = stack_config
        default_kp, default_kd, action_dim, tick = self._setup_mode(stack_config, backend)
        self._commands = CommandSchedule(_command_limits(stack_config.command_limits), control_period, tick)
        self.command_limits = self._commands.limits  # vx, vy m/s, wz rad/s
        self.kp = self._per_joint(default_kp if kp is None else kp, "kp")
        self.kd = self._per_joint(default_kd if kd is None else kd, "kd")
        self.action_dim = action_dim
        self.obs_layout = obs_layout(action_dim) if observation == "default" else dict(FOOTSTEP_OBS_LAYOUT)
        self._prev_action_slot = self.obs_layout.get("prev_action")
        self._command_slot = self.obs_layout.get("command")
        # "human" without a display shows nothing (with a warning) rather than failing, so the
        # same script runs on a workstation and on a headless machine.
        self._headless_human = render_mode == "human" and not render_utils.has_display()
        if self._headless_human:
            warnings.warn(
                'render_mode="human" needs a display (DISPLAY/WAYLAND_DISPLAY unset): nothing will be shown. '
                'Use render_mode="rgb_array" for images on a headless machine.',
                stacklevel=2,
            )

        self.action_space = spaces.Box(-1.0, 1.0, shape=(action_dim,), dtype=np.float32)
        obs_dim = max(sl.stop for sl in self.obs_layout.values())
        self._obs_dim = obs_dim
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(obs_dim,), dtype=np.float64)

        self.q_init = q_init_joints()
        self._zeros = np.zeros(N_JOINTS)
        self._build_physics()
        if check_bool(tick_stats, "tick_stats") and controller is None:
            raise ValueError("tick_stats are taken at the stack's control ticks: they need a controller")
        self._tick_stats = TickStats(self.physics) if tick_stats else None
        # Episode state (set by reset).
        self._prev_action = np.zeros(action_dim)
        self._step_count = 0
        self._physics_time = 0.0
        self._episode_pushes = PushSchedule()

    def _setup_mode(self, stack_config: StackConfig, backend: str | None) -> tuple[Any, Any, int, float | None]:
        """Set up the mode's parts; return its default PD gains, the action's size and the control tick (s)."""
        raise NotImplementedError

    # --- construction helpers ------------------------------------------------------------
    @staticmethod
    def _per_joint(value: float | np.ndarray, name: str) -> np.ndarray:
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError) as err:
            raise TypeError(f"{name} must be a number or (12,) numbers, got {value!r}") from err
        if arr.shape not in ((), (N_JOINTS,)):
            raise ValueError(f"{name} must be a scalar or have shape ({N_JOINTS},), got shape {arr.shape}")
        if not (np.isfinite(arr).all() and (arr >= 0).all()):
            raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
        out = np.broadcast_to(arr, (N_JOINTS,)).copy()
        out.setflags(write=False)
        return out

    def _build_physics(self) -> None:
        """Create the physics (and forget renderers) from the construction arguments."""
        self.physics = Physics.from_config(self.model_config)
        self.physics.set_gains(self.kp, self.kd)
        ground_truth = self.controller is not None and self._stack_config.estimator.ground_truth
        self._plants = EnvPlants(
            self.physics,
            self.substeps_per_tick,
            self._stack_log,
            ground_truth,
            native=self.backend == "native",
        )
        self._renderer: Any = None
        self._viewer: Any = None
        self._last_render_wall = 0.0

    # --- Gymnasium API -------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        """Start an episode: robot standing at q_init (jittered), command drawn or overridden.

        ``options``: ``{"command": ...}`` (as the ``command`` argument) and ``{"pushes": ...}``
        (a sequence of BasePush) override the env's for this episode. ``"friction"``,
        ``"extra_masses"``, ``"sensor_noise"`` and the ground's ``"terrain_height"``,
        ``"terrain_seed"``, ``"terrain_friction_spread"`` and ``"field"`` (as the arguments)
        change the env's world from this episode on; the episode is then the one of an env built
        with them. On the same kind of ground (bumps or not, friction patches or not, a field of
        as many tops to a power of two) the model takes the world in place, without a compile
        (:meth:`solo_gym.model.Physics.set_world`); another kind builds the physics anew.
        """
        if options is not None and not isinstance(options, Mapping):
            raise TypeError(f"reset options must be a dict or None, got {type(options).__name__}: {options!r}")
        options = {} if options is None else dict(options)
        unknown = set(options) - set(RESET_OPTIONS)
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; valid: {', '.join(RESET_OPTIONS)}")
        pushes = check_instances(options.get("pushes", self._pushes), BasePush, "pushes")
        if any(name in options for name in _WORLD_OPTIONS):
            self._set_world(options)
        super().reset(seed=seed)
        spec = options.get("command", self._command_spec)
        command = make_command(spec, rng=self.np_random, duration=self._episode_duration)
        self._commands.start(command, max(1, int(round(command.duration / self.control_period))))
        self._step_count = 0
        self._prev_action = np.zeros(self.action_dim)
        self._physics_time = 0.0
        self._episode_pushes = PushSchedule(pushes, self.control_period)

        q_joints = self.q_init + self.np_random.uniform(-self.reset_noise, self.reset_noise, N_JOINTS)
        self.physics.reset()
        standing_qpos(q_joints, self.physics)
        self.physics.clear_divergence()
        if self._noise_hook is not None:
            self._noise_hook.reset()
        self._start_episode(q_joints)

        requested, applied = self._commands.at_step(0)
        obs = np.empty(self._obs_dim) if self.observation == "default" else None
        state = self._plants.readout(obs)
        obs = self._get_obs(applied, obs)
        info = self._get_info(
            requested, applied, np.array(readout_velocity_h(state)), termination=None, reward_terms=None
        )
        if self.render_mode == "human":
            self.render()
        return obs, info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        """Run one control period under ``action``; return the Gymnasium 5-tuple."""
        pending = self.begin_step(action)
        error = self.run_ticks(pending) if pending.ticks is not None else None
        return self.end_step(pending, error)

    # --- the step in parts, for vector envs ----------------------------------------------
    # step() = begin_step, run_ticks, end_step. ``solo_gym.vector.NativeVectorEnv`` runs the
    # ticks of many envs in one native call instead (their pool_task), with the same numbers.
    def begin_step(self, action: Any) -> PendingStep:
        """Validate ``action``, apply the step's push and open the stack's ticks (joint targets: simulate).

        Raises as :meth:`step` does on a bad action; the step is then not begun.
        """
        if self.command is None:
            raise RuntimeError("call reset() before step()")
        action = self._validate_action(action)
        pushes = self._episode_pushes
        push_force = pushes.force(self._step_count, self._yaw) if pushes.pushes else None
        if push_force is not None:
            self.physics.data.xfrc_applied[self.physics.base_body, :3] = push_force
        return PendingStep(action, push_force, self._act(action))

    def pool_task(self, pending: PendingStep) -> tuple[Any, Any] | None:
        """Return the begun step's native part as one call, (stack core, :class:`solo_gym.plant.NativeStep`), or None.

        None: the ticks run in Python (:meth:`run_ticks`): the Python backend, a plug-in MPC
        variant, a per-tick ``measurement_hook``, or a user's ``foothold_source`` (called before
        every MPC period; the built-in map's regions the native plant builds). A pool running the
        task (``controllers.native.stack.StepPool``) and handing its result to the step's
        ``NativeStep.ran`` stands for :meth:`run_ticks`. Joint targets: no ticks (``pending.ticks``
        is None; the step's physics ran in :meth:`begin_step`).
        """
        return None

    def run_ticks(self, pending: PendingStep) -> str | None:
        """Run the begun step's ticks in Python; return the stack's numerical failure (None: none).

        The foothold regions are set before each MPC period's first tick. Any other error (e.g. a
        ``ValueError`` from a ``measurement_hook``) propagates and leaves the step open.
        """
        return None

    def end_step(self, pending: PendingStep, error: str | None = None) -> tuple[np.ndarray, float, bool, bool, dict]:
        """Close the begun step after its ticks ran; return the Gymnasium 5-tuple.

        ``error``: the stack's numerical failure during the ticks (:meth:`run_ticks`' return, or
        the pool's ``ControllerError`` message), which ends the episode with ``"controller_error"``.
        """
        extra, state = (None, None) if pending.ticks is None else self._close_ticks(pending.ticks)
        if pending.push_force is not None:
            self.physics.data.xfrc_applied[self.physics.base_body, :3] = 0.0
        return self._finish_step(pending.action, extra, error, pending.push_force, state)

    def _set_world(self, options: Mapping[str, Any]) -> None:
        """Take the reset's world: friction, extra masses, ground and sensor noise (validated as the constructor does).

        On the same kind of ground (bumps or not, friction patches or not, a field's pool size:
        :func:`solo_gym.model.same_ground`) the model takes it in place; else the physics is
        built anew (its model compiled once per kind of ground and cached).
        """
        config = self.model_config
        masses = check_instances(options.get("extra_masses", config.extra_masses), ExtraMass, "extra_masses")
        ground = {name: options[name] for name in _GROUND_OPTIONS if name in options}
        world = replace(config, friction=options.get("friction", config.friction), extra_masses=masses, **ground)
        if self.foothold_source is not None and world.field is None:
            raise ValueError("foothold_map hands a field's tops to the stack: a reset of this env needs a field")
        if "sensor_noise" in options:
            noise = options["sensor_noise"]
            if noise is not None and not isinstance(noise, SensorNoise):
                raise TypeError(f"sensor_noise must be a SensorNoise or None, got {type(noise).__name__}")
            if noise is not None and noise.active and self.stack is None:
                raise ValueError("sensor_noise acts on the readings the stack gets: it needs a controller")
            self._noise_hook = SensorNoiseHook(noise) if noise is not None and noise.active else None
        if world == config:
            return
        self.model_config = world
        if any(getattr(world, name) != getattr(config, name) for name in _GROUND_OPTIONS):
            self.close()  # the renderer's textures and the viewer hold the old ground: new ones at the next render
        if same_ground(config, world):
            self.physics.set_world(world)
            return
        self._build_physics()
        if self._tick_stats is not None:
            self._tick_stats = TickStats(self.physics)

    # --- what each mode gives the shared step ----------------------------------------------
    def _start_episode(self, q_joints: np.ndarray) -> None:
        """Start the mode's episode with the robot standing at ``q_joints`` (nothing to do by default)."""

    def _act(self, action: np.ndarray) -> Any:
        """Act on the validated ``action``: simulate the step, or return the ticks the step has to run."""
        raise NotImplementedError

    def _close_ticks(self, ticks: Any) -> tuple[dict[str, Any] | None, tuple | None]:
        """Close the ticks :meth:`_act` returned after they ran; return the info they add (None: none) and the state.

        The state: (observation with its sensors read, :class:`Readout`, diverged) when the ticks'
        native call read it; None: :meth:`_finish_step` reads it.
        """
        raise NotImplementedError

    def _next_command(self, state: Readout, requested: np.ndarray, applied: np.ndarray) -> np.ndarray:
        """Return the command the observation and the reward take after a step (``applied``, or steered)."""
        raise NotImplementedError

    # --- the shared step ---------------------------------------------------------------------
    def _validate_action(self, action: Any) -> np.ndarray:
        """Return the action as a clipped float64 array (a new one), or raise TypeError/ValueError."""
        n = self.action_dim
        if type(action) is np.ndarray and action.shape == (n,) and action.dtype.kind == "f":  # the usual case
            values = action.tolist()
            # Inside [-1, 1] and finite (a NaN fails the comparisons or makes the sum NaN): a copy.
            if -1.0 <= min(values) and max(values) <= 1.0 and math.isfinite(sum(values)):
                return action.astype(np.float64)
        meaning = self._action_meaning
        try:
            complex_values = np.iscomplexobj(action)  # float64 would drop their imaginary parts without a word
            arr = np.empty(0) if complex_values else np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise TypeError(
                f"action must be a numeric array of shape ({n},), got {type(action).__name__}: {action!r}"
            ) from err
        if complex_values:
            raise TypeError(f"action must be real numbers ({meaning}), got complex values: {action!r}")
        if arr.shape != (n,):
            raise ValueError(f"action must have shape ({n},) ({meaning}), got shape {arr.shape}")
        if not np.isfinite(arr).all():
            raise ValueError(f"action must be finite, got {arr.tolist()}")
        return arr.clip(-1.0, 1.0)

    def _finish_step(
        self,
        action: np.ndarray,
        extra_info: dict[str, Any] | None = None,
        controller_error: str | None = None,
        push_force: np.ndarray | None = None,
        reached: tuple | None = None,
    ) -> tuple[np.ndarray, float, bool, bool, dict]:
        """Build (obs, reward, terminated, truncated, info) after the physics of one period.

        ``reached``: (obs with its sensors, :class:`Readout`, diverged) already read; None: read now.
        """
        self._step_count += 1
        if reached is None:
            obs = np.empty(self._obs_dim) if self.observation == "default" else None
            state = self._plants.readout(obs)  # the observation's sensors into obs, the rest for the reward
            diverged = self.physics.diverged()
        else:
            obs, state, diverged = reached
        requested, applied = self._commands.at_step(self._step_count)
        applied = self._next_command(state, requested, applied)
        if diverged or controller_error is not None:
            termination: str | None = TERMINATION_DIVERGED if diverged else TERMINATION_CONTROLLER
            base_vel_h = np.zeros(3)
            terms = dict.fromkeys(REWARD_TERMS, 0.0)
            reward = 0.0
            terminated = True
        else:
            velocity = readout_velocity_h(state)
            base_vel_h = np.array(velocity)
            fell = self._fell(state)
            terms = env_reward_terms(
                self.reward_config, velocity, applied.tolist(), state.torque_sq, action, self._prev_action, not fell
            )
            reward = self.reward_config.total(terms)
            terminated = fell
            termination = TERMINATION_FALL if fell else None
        truncated = not terminated and self._step_count >= self._commands.n_steps
        if truncated:
            termination = TERMINATION_TIME_LIMIT
        self._prev_action = action  # the validated action is the env's own copy
        obs = self._get_obs(applied, obs)
        if termination in (TERMINATION_DIVERGED, TERMINATION_CONTROLLER):
            obs = np.nan_to_num(obs, nan=0.0, posinf=0.0, neginf=0.0)
        info = self._get_info(requested, applied, base_vel_h, termination, terms)
        if extra_info:
            info.update(extra_info)
        if not self.lean_info:
            info["commands_clipped"] = self._commands.clipped  # the stack only ever gets applied commands
        if self._tick_stats is not None:  # asked for: kept in a lean info too
            info["tick_stats"] = self._tick_stats.take_step()
        if push_force is not None:
            info["push_force"] = push_force
        if controller_error is not None:
            info["error"] = controller_error
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, truncated, info

    def _get_obs(self, command: np.ndarray, sensors: np.ndarray | None = None) -> np.ndarray:
        """Return a new observation vector (OBS_DIM,), layout OBS_LAYOUT (or the footstep one).

        ``sensors``: the new vector with its sensor values already read (:meth:`EnvPlants.readout`);
        None: read them now.
        """
        obs = sensors
        if obs is None:
            obs = np.empty(self._obs_dim)
            self._plants.readout(obs)
        obs[self._prev_action_slot] = self._prev_action
        obs[self._command_slot] = command
        return obs

    def _yaw(self) -> float:
        """Return the yaw of the base, radians (world frame)."""
        return float(yaw_from_matrix(self.physics.xmat_base_view.reshape(3, 3)))  # world_R_base

    def _base_velocity_h(self) -> np.ndarray:
        """Return the true (vx, vy) of the base origin in the yaw frame (m/s) and wz (rad/s), (3,)."""
        return np.array(readout_velocity_h(self._plants.readout()))

    def _fell(self, state: Readout) -> bool:
        """Return whether the robot has fallen (height, tilt, trunk or shank contact), from the local ground.

        As :meth:`solo_gym.model.Physics.fell` with the env's :class:`TerminationConfig`, on the
        numbers of ``state`` (the ground level is the field's where there is one).
        """
        cfg = self.termination_config
        physics = self.physics
        field = physics.foothold_map is not None
        ground = physics.ground_level(np.array([state.x, state.y])) if field else 0.0
        if state.z - ground < cfg.min_base_height:
            return True
        if state.rot_22 < self._cos_max_tilt:  # base z axis . world z
            return True
        if cfg.shank_contact and state.shank_contact:
            return True
        if not (cfg.trunk_contact and state.trunk_contact):
            return False
        clearance = state.trunk_lowest
        if field:
            clearance -= physics.ground_level(np.array([state.trunk_x, state.trunk_y]))
        return not clearance > _CONTACT_CHECK_CLEARANCE

    def _get_info(
        self,
        requested: np.ndarray,
        applied: np.ndarray,
        base_vel_h: np.ndarray,
        termination: str | None,
        reward_terms: dict[str, float] | None,
    ) -> dict[str, Any]:
        if self.lean_info:
            info: dict[str, Any] = {
                "command": np.array(applied, dtype=float),
                "base_velocity": base_vel_h,
                "time": self._step_count * self.control_period,
                "termination": termination,
            }
            if self.timing:
                info["physics_time"] = self._physics_time
            return info
        info = {
            "command": np.array(applied, dtype=float),
            "command_requested": np.array(requested, dtype=float),
            "base_velocity": base_vel_h,
            "time": self._step_count * self.control_period,
            "termination": termination,
        }
        if reward_terms is not None:
            info["reward_terms"] = reward_terms
        if self.timing:
            info["physics_time"] = self._physics_time
        return info

    # --- rendering -----------------------------------------------------------------------
    def render(self) -> np.ndarray | None:
        """Return an RGB image (height, width, 3) uint8 for "rgb_array"; update the viewer for "human"."""
        if self.render_mode == "rgb_array":
            if self._renderer is None:
                self._renderer = render_utils.make_renderer(self.physics.model, self.width, self.height)
            self._renderer.update_scene(self.physics.data, camera=TRACKING_CAMERA)
            return self._renderer.render()
        if self.render_mode == "human" and not self._headless_human:
            if self._viewer is None:
                self._viewer = render_utils.launch_viewer(self.physics.model, self.physics.data)
            # Pace the window at real time.
            wait = self.control_period - (time.perf_counter() - self._last_render_wall)
            if 0 < wait <= self.control_period:
                time.sleep(wait)
            self._viewer.sync()
            self._last_render_wall = time.perf_counter()
            return None
        return None

    def close(self) -> None:
        """Release the renderer and the viewer window."""
        if getattr(self, "_renderer", None) is not None:
            self._renderer.close()
            self._renderer = None
        if getattr(self, "_viewer", None) is not None:
            self._viewer.close()
            self._viewer = None

    # --- pickling ------------------------------------------------------------------------
    # The physics is rebuilt from the model config (extra masses included) and its state
    # restored; the stack, whose OSQP workspaces do not pickle, is rebuilt and replayed through
    # the logged inputs of the episode so far (solo_gym.stack_replay).
    _UNPICKLED = ("physics", "_plants", "_renderer", "_viewer", "stack")  # the controller's env rebuilds its stack

    def __getstate__(self) -> dict[str, Any]:
        state = {k: v for k, v in self.__dict__.items() if k not in self._UNPICKLED}
        state["_sim_state"] = self.physics.get_state()
        state["_sim_gains"] = (self.physics.kp, self.physics.kd)  # a controller may change them
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        state = dict(state)
        sim_state = state.pop("_sim_state")
        sim_gains = state.pop("_sim_gains")
        self.__dict__.update(state)
        self._build_physics()
        self.physics.set_gains(*sim_gains)
        self.physics.restore_state(sim_state)
        self.physics.clear_divergence()

    # --- introspection -------------------------------------------------------------------
    @property
    def command(self) -> Command | None:
        """The episode's command (None before the first reset)."""
        return self._commands.command

    @property
    def time(self) -> float:
        """Episode time, seconds."""
        return self._step_count * self.control_period

    def config_dict(self) -> dict[str, Any]:
        """Return the construction arguments (configs, perturbations as plain dicts and lists), e.g. for reports."""
        out = {name: _plain(value) for name, value in self._saved_kwargs.items() if name != "command"}
        command = self._saved_kwargs["command"]
        out["command"] = command if isinstance(command, str) else getattr(command, "name", repr(command))
        return out


def _plain(value: Any) -> Any:
    """Return dataclasses, mappings and sequences in ``value`` as dicts and lists (other values as they are)."""
    if is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in fields(value)}
    if isinstance(value, Mapping):
        return {key: _plain(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(item) for item in value]
    return value


class TimeLimitTermination(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Name the ending of an episode truncated by an outer TimeLimit: ``info["termination"] = "time_limit"``.

    ``gym.make(ENV_ID, max_episode_steps=N)`` puts a TimeLimit around the env, which truncates
    without the env knowing: ``TimeLimitTermination(gym.make(ENV_ID, max_episode_steps=N))``.
    """

    def __init__(self, env: gym.Env) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        if truncated and not terminated and info.get("termination") is None:
            info["termination"] = TERMINATION_TIME_LIMIT
        return obs, reward, terminated, truncated, info
