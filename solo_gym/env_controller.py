"""The env with a controller: the paper's whole stack inside ``step`` (:class:`ControllerEnv`).

``Solo12Env(controller=V)`` (``gym.make(ENV_ID, controller=V)``) is this env for a variant V of
:func:`controllers.mpc.variant_names`. One env step is one MPC period of the stack's config
(20 control ticks of 1 ms by default): per tick the estimator, gait, footsteps, swing, the MPC
with its solve latency, IK + QP WBC, then the motor-board PD at every physics step. On the native
backend the step's native part (the plant's step, its ticks, the state reached) is one native call
(:class:`solo_gym.plant.NativeStep`, :meth:`ControllerEnv.pool_task`); the Python stack is its reference.

Data of one step, one way: :meth:`~solo_gym.env.Solo12Env.begin_step` hands the stack the
action's footstep residual and the step's commands, one row per tick, and opens the plant
(:mod:`solo_gym.plant`); the ticks run (:meth:`ControllerEnv.run_ticks`, or a pool in
:mod:`solo_gym.vector`); :meth:`~solo_gym.env.Solo12Env.end_step` closes the plant, takes the
stack's ``info`` and builds the observation and reward. Every input the stack got since the
reset is logged (:class:`solo_gym.stack_replay.StackInputLog`), so a pickled or copied env
rebuilds its stack (whose OSQP workspaces do not pickle) and replays it to the same state.
"""

from __future__ import annotations

import time
from typing import Any, NamedTuple

import numpy as np

from controllers.config import N_LEGS, StackConfig
from controllers.errors import ControllerError
from controllers.interface import Measurement
from solo_gym.conversions import measurement_from_physics
from solo_gym.env import SETTLE_KP, SETTLE_TIME, PendingStep, Solo12Env
from solo_gym.footstep_obs import footstep_observation
from solo_gym.plant import NativeStep, Readout, readout_yaw
from solo_gym.stack_replay import StackInputLog
from solo_gym.steering import steer_correction
from solo_gym.terrain import MapRegions

FOOTSTEP_ACTION_DIM = 8  # xy per foot, FL FR HL HR


class StepTicks(NamedTuple):
    """The ticks of one controller step, between :meth:`Solo12Env.begin_step` and :meth:`Solo12Env.end_step`."""

    plant: Any  # solo_gym.plant: a NativeStep (one native call), the native MujocoPlant begun, or the PythonPlant
    commands: np.ndarray  # (ticks_per_step, 3) applied commands, one row per tick
    requested: np.ndarray  # (3,) held or (ticks_per_step, 3)
    applied: np.ndarray
    start: float  # perf_counter at the start (timing)
    one_call: bool  # the step's native part is one native call (plant is a NativeStep)


class ControllerEnv(Solo12Env):
    """Solo-12 under the paper's whole stack; an action is a residual on the footstep heuristic.

    Action: Box(-1, 1, (8,)), xy per foot (FL, FR, HL, HR) times ``footstep_scale`` m, in the
    base frame at touchdown; all-zero is the pure paper controller. Observation: the default
    layout with an 8-value ``prev_action`` (42), or ``observation="footstep"``. ``info`` adds the
    stack's solver statistics unless ``lean_info``. Built by :class:`Solo12Env` (arguments there).
    """

    _action_meaning = "footstep residuals xy per foot in [-1, 1]"

    def _setup_mode(self, stack_config: StackConfig, backend: str | None) -> tuple[np.ndarray, np.ndarray, int, float]:
        """Build the stack; return its PD gains, the action's size and the control tick (s)."""
        if self.controller is None:
            raise ValueError("ControllerEnv needs a controller; Solo12Env(controller=None) is the joint-target env")
        cfg = stack_config
        physics_dt = self.model_config.physics_dt
        if abs(cfg.tick - physics_dt * round(cfg.tick / physics_dt)) > 1e-12:
            raise ValueError(f"physics_dt={physics_dt} s must divide the control tick {cfg.tick} s")
        self.ticks_per_step = int(round(self.control_period / cfg.tick))
        if abs(self.ticks_per_step * cfg.tick - self.control_period) > 1e-12:
            raise ValueError(
                f"control_period must be a multiple of the control tick {cfg.tick} s, got {self.control_period!r}"
            )
        self.stack = self._make_stack(backend)
        self.backend = self.stack.backend  # resolved once: a copy keeps it whatever its process's default
        self.substeps_per_tick = int(round(cfg.tick / physics_dt))
        self._stack_log = StackInputLog(cfg.estimator.ground_truth)
        return cfg.pd.kp, cfg.pd.kd, FOOTSTEP_ACTION_DIM, cfg.tick

    # --- the step's parts ----------------------------------------------------------------
    def _start_episode(self, q_joints: np.ndarray) -> None:
        """Settle the robot on the floor under a stiff PD, then start the stack (the gait starts at t = 0)."""
        physics = self.physics
        n_settle = int(round(SETTLE_TIME / physics.timestep))
        physics.step_pd(q_joints, self._zeros, self._zeros, kp=SETTLE_KP, kd=self.kd, n_substeps=n_settle)
        physics.set_gains(self.kp, self.kd)
        measurement = self._measure()
        self.stack.reset(measurement)
        self._stack_log.start(measurement)
        if self._tick_stats is not None:
            self._tick_stats.reset()

    def _act(self, action: np.ndarray) -> StepTicks:
        """Hand the stack the step's residual and commands and open its plant: what the step's ticks run on.

        When the core solves the MPC itself and the foothold regions are none or the built-in map's
        (the native plant builds those), a native step is one native call (:class:`solo_gym.plant.NativeStep`,
        which takes the residual and commands itself); else the ticks run from Python.
        """
        residual = action.reshape(N_LEGS, 2) * self.footstep_scale
        n = self.ticks_per_step
        requested, applied = self._commands.for_ticks(self._step_count, n)
        steered = applied if self.steer is None else applied + self._steer_now()  # clipped count: of applied
        start = time.perf_counter() if self.timing else 0.0
        commands = steered if steered.ndim == 2 else np.tile(steered, (n, 1))  # rows of a C-contiguous block
        source = self.foothold_source
        one_call = getattr(self.stack.core, "solves_mpc", False) and (source is None or type(source) is MapRegions)
        plant = self._plants.for_step(  # the step's inputs logged
            residual,
            commands,
            self._measure,
            self._noise_hook,
            self._tick_stats,
            per_tick_hook=self.measurement_hook is not None,
            one_call=one_call,
            foothold_map=source,
            obs=np.empty(self._obs_dim) if self.observation == "default" else None,
        )
        one_call = type(plant) is NativeStep  # else its ticks run from Python (a hook, a diverged physics)
        if not one_call:
            self.stack.set_footstep_residual(residual)
        return StepTicks(plant, commands, requested, applied, start, one_call)

    def pool_task(self, pending: PendingStep) -> tuple[Any, NativeStep] | None:
        ticks = pending.ticks
        return (self.stack.core, ticks.plant) if ticks.one_call else None

    def run_ticks(self, pending: PendingStep) -> str | None:
        ticks = pending.ticks
        if ticks.one_call:
            return ticks.plant.ran(self.stack.env_step(ticks.plant))
        try:
            self._run_ticks(ticks.plant, ticks.commands)
        except ControllerError as err:
            return f"{type(err).__name__}: {err}"
        return None

    def _run_ticks(self, plant, commands: np.ndarray) -> None:
        """Run the step's ticks on ``plant`` from Python, the foothold regions set before each MPC period's first tick.

        Without a ``foothold_source`` the whole step is one ``stack.run_ticks`` call; else one call
        per MPC period, the regions taken from ``foothold_source(physics)`` at each period's start.
        """
        stack = self.stack
        source = self.foothold_source
        if source is None:
            stack.run_ticks(plant, commands)
            return
        every = stack.config.mpc_every
        k, n = 0, len(commands)
        while k < n:
            stop = min(n, k + every - stack.tick_index % every)
            if stack.tick_index % every == 0:
                stack.set_foothold_regions(source(self.physics))
                self._stack_log.set_foothold_regions(k, stack.held_foothold_regions)
            ran, diverged = stack.run_ticks(plant, commands[k:stop])
            k += ran
            if diverged:
                return

    def _close_ticks(self, ticks: StepTicks) -> tuple[dict[str, Any] | None, tuple | None]:
        """Close the step's plant after its ticks ran; return the stack's info (None if lean) and the state reached.

        The state: (observation with its sensors, :class:`Readout`, diverged) read in the native
        call of a :class:`NativeStep`; None: the env reads it. The regions the native plant
        handed the stack during the step are logged at their ticks, as :meth:`_run_ticks` logs a
        source's, and the last is the stack's held one.
        """
        plant = ticks.plant
        state = None
        if ticks.one_call:
            ticks_run, handed, reached = plant.close()
            if handed:
                for k, regions in handed:
                    self._stack_log.set_foothold_regions(k, regions)
                self.stack.took_foothold_regions(handed[-1][1])
            state = (plant.obs, reached, plant.result.diverged)
        else:
            ticks_run = plant.finish()
        if self.timing:
            self._physics_time = time.perf_counter() - ticks.start
        requested, applied = ticks.requested, ticks.applied
        if applied is not requested:  # clipped rows to count (CommandSchedule gives its input when inside the limits)
            if applied.ndim == 1:
                self._commands.count_clipped(requested, applied, repeats=ticks_run)
            else:
                self._commands.count_clipped(requested, applied, rows=ticks_run)
        if self.lean_info:
            return None, state
        stack = self.stack
        if ticks.one_call:
            result = plant.result
            extra = stack.info_of(result.info, solve_time=self.timing)
            if self.timing:
                extra["tick_time"] = stack.block_times_of(result.block_times)
        else:
            extra = stack.info(solve_time=self.timing)
            if self.timing:
                extra["tick_time"] = stack.block_times()
        return extra, state

    def _next_command(self, state: Readout, requested: np.ndarray, applied: np.ndarray) -> np.ndarray:
        if self.steer is None:
            return applied
        # The next step's command: the pose does not change before it.
        return applied + steer_correction(self.steer, state.y, readout_yaw(state))

    def _get_obs(self, command: np.ndarray, sensors: np.ndarray | None = None) -> np.ndarray:
        if self.observation == "footstep":
            return footstep_observation(self.stack, command, self._prev_action)
        return super()._get_obs(command, sensors)

    def _measure(self) -> Measurement:
        """Return the sensor readings for the stack, through sensor_noise and measurement_hook if any."""
        if self._tick_stats is not None:
            self._tick_stats.observe(self.physics)
        measurement = measurement_from_physics(self.physics)
        if self._noise_hook is not None:
            measurement = self._noise_hook(self.physics, measurement)
        if self.measurement_hook is not None:
            returned = self.measurement_hook(self.physics, measurement)
            if not isinstance(returned, Measurement):
                raise TypeError(
                    "measurement_hook must return the Measurement to give the stack (e.g. the one it was "
                    f"given, or measurement._replace(...)), got {type(returned).__name__}: {returned!r:.80}"
                )
            measurement = returned
        return measurement

    def _steer_now(self) -> np.ndarray:
        """Return the operator's correction (3,) of the command from the true base pose (solo_gym.steering)."""
        return steer_correction(self.steer, float(self.physics.qpos_view[1]), self._yaw())

    def _make_stack(self, backend: str | None):
        """Build the control stack on ``backend`` (None: native when built), its blocks timed with ``timing``."""
        from controllers.robot import RobotModel
        from controllers.stack import ControlStack

        stack = ControlStack(RobotModel.load(), self.controller, self._stack_config, backend=backend)
        stack.set_timing(self.timing)  # tick_time is only reported with timing
        return stack

    # --- pickling: the stack is rebuilt and replayed through the episode's logged inputs ---
    def __setstate__(self, state: dict[str, Any]) -> None:
        super().__setstate__(state)
        self.stack = self._make_stack(self.backend)
        if self.command is not None:  # an episode is under way: bring the new stack to its state
            self._stack_log.replay(self.stack)
