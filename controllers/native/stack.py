"""The control stack on the native tick: :class:`controllers.stack.ControlStack` with its per-tick blocks in C++.

Everything but the MPC runs in C++ (estimator, gait, footsteps, swing, latency queue, forces,
WBC, odometry; ``controllers/native/src/stack.cpp`` mirrors ``ControlStack.tick``). At the first
tick of an MPC period the tick is split in two calls: the C++ first half (estimator, footsteps,
swing), then this Python class builds and solves the MPC problem with the reference code
(``ControlStack._mpc_problem`` and ``_solve_mpc``, reading the C++ state) and queues the solution
in C++, then the C++ second half (queue release, forces, WBC). The other ticks are one call
each, or, with :meth:`run_ticks`, a batch of ticks against a simulator in one call.

The attributes of the Python stack that describe its state (``odom_xy``, ``tick_index``,
counters, ``gait.row``, ``swing.pos``, ...) mirror the C++ state: they are refreshed from it when
read, so ``info()``, ``snapshot()`` and the recorder see the native stack as they see the Python one.
"""

from __future__ import annotations

import logging
from types import SimpleNamespace

import numpy as np

from controllers.config import GRAVITY, N_LEGS, StackConfig
from controllers.estimator import EstimatedState, _vector, ground_truth_items
from controllers.interface import GroundTruth, Measurement, StackOutput
from controllers.mpc.base import MPCProblem
from controllers.native import require_native
from controllers.native.blocks import native_robot
from controllers.robot import FOOT_RADIUS, RobotModel
from controllers.stack import ControlStack, FootstepFeatures
from controllers.wbc import WBCOutput

logger = logging.getLogger("controllers.stack")
_wbc_logger = logging.getLogger("controllers.wbc")

_MEASUREMENT_SIZES = (4, 3, 3, 12, 12)  # the fields of Measurement
_BLOCKS = ("estimator", "planner_swing", "mpc", "ik", "qp", "total")


class _Mirrored:
    """A state attribute of the Python stack that mirrors the native one (refreshed when read)."""

    def __set_name__(self, owner: type, name: str) -> None:
        self.key = f"_mirror_{name}"

    def __get__(self, obj, objtype=None):
        if obj is None:
            return self
        obj._refresh()
        return obj.__dict__[self.key]

    def __set__(self, obj, value) -> None:
        obj.__dict__[self.key] = value


class NativeControlStack(ControlStack):
    """:class:`ControlStack` with the native tick (same constructor, methods and results to rounding)."""

    backend = "native"

    # State read from the native stack (see the module docstring).
    tick_index = _Mirrored()
    odom_xy = _Mirrored()
    odom_yaw = _Mirrored()
    mpc_input = _Mirrored()
    gait = _Mirrored()
    swing = _Mirrored()
    last_forces = _Mirrored()
    wbc_failures = _Mirrored()
    commands_clipped = _Mirrored()
    last_wbc_status = _Mirrored()
    last_wbc_iterations = _Mirrored()
    footstep_fallbacks = _Mirrored()
    footstep_offset_sum = _Mirrored()
    footstep_offset_count = _Mirrored()
    _heuristic_targets_o = _Mirrored()
    _opt_targets_o = _Mirrored()
    _opt_valid = _Mirrored()
    _opt_solve_tick = _Mirrored()
    _applied = _Mirrored()

    def __init__(self, robot: RobotModel, variant: str = "linear", config: StackConfig | None = None, **kwargs) -> None:
        self._impl = None  # no refresh while the Python part is built
        super().__init__(robot, variant, config, **kwargs)
        cfg = self.config
        params = SimpleNamespace(
            tick=cfg.tick,
            mpc_every=cfg.mpc_every,
            lp_alpha=float(self._lp_alpha),
            command_limits=np.asarray(cfg.command_limits, dtype=float),
            mass=float(robot.mass),
            gravity=GRAVITY,
            base_height_ref=float(self.base_height_ref),
            com_offset=np.asarray(robot.com_offset_init, dtype=float),
            feet_xy_init=np.ascontiguousarray(robot.foot_pos_base_init[:, :2], dtype=float),
            optimises_footsteps=bool(self.optimises_footsteps),
            d_lim=float(self.mpc.reach_limit),
            mpc_dt=cfg.mpc.dt,
            horizon=cfg.mpc.horizon,
            foot_radius=FOOT_RADIUS,
            estimator=cfg.estimator,
            gait=cfg.gait,
            planner=cfg.planner,
            swing=cfg.swing,
            wbc=cfg.wbc,
            wbc_solver=self.wbc.solver_settings,
            q_init=np.asarray(robot.q_init, dtype=float),
        )
        self._impl = require_native().ControlStack(native_robot(robot), params)
        self._truth_mode = bool(cfg.estimator.ground_truth)
        self._n = 0  # ticks since reset (the native tick_index, kept here to schedule the MPC)
        self._dirty = True
        self._cache: dict = {}
        self._warned_clip = False
        self._warned_qp = False

    # ------------------------------------------------------------------ mirror
    def _refresh(self) -> None:
        """Copy the native state into the mirrored attributes (once after each native call)."""
        if not self.__dict__.get("_dirty") or self.__dict__.get("_impl") is None:
            return
        self._dirty = False
        self._cache = {}
        s = self._impl.state()
        d = self.__dict__
        for name in ("tick_index", "odom_xy", "odom_yaw", "last_forces", "wbc_failures", "commands_clipped"):
            d[f"_mirror_{name}"] = s[name]
        for name in ("last_wbc_status", "last_wbc_iterations", "footstep_fallbacks", "footstep_offset_sum"):
            d[f"_mirror_{name}"] = s[name]
        d["_mirror_footstep_offset_count"] = s["footstep_offset_count"]
        d["_mirror_mpc_input"] = s["mpc_input"] if s["has_mpc_input"] else None
        d["_mirror__heuristic_targets_o"] = s["heuristic_targets_o"]
        d["_mirror__opt_targets_o"] = s["opt_targets_o"]
        d["_mirror__opt_valid"] = np.array(s["opt_valid"], dtype=bool)
        d["_mirror__opt_solve_tick"] = s["opt_solve_tick"]
        d["_mirror_gait"].row = s["gait_row"]
        d["_mirror_swing"].pos[:] = s["swing_pos"]
        # The applied solution: the Python queue holds the solutions (for snapshots), the native
        # one decides when each is released.
        applied_tick = s["applied_solve_tick"]
        pending = self._pending
        while pending and pending[0].solve_tick <= applied_tick:
            d["_mirror__applied"] = pending.popleft()
        self._log_new_events(s)

    def _log_new_events(self, s: dict) -> None:
        """Log the first clipped command and the first WBC QP failure, as the Python blocks do."""
        if s["commands_clipped"] and not self._warned_clip:
            self._warned_clip = True
            logger.warning(
                "velocity command %s outside the supported range ±%s (vx, vy m/s, wz rad/s); clipped",
                np.round(s["last_clipped_command"], 3).tolist(),
                list(self.config.command_limits),
            )
        if self._impl.wbc_qp_failures and not self._warned_qp:
            self._warned_qp = True
            _wbc_logger.warning(
                "WBC QP failed (%s after %d iterations, native WBC): keeping q̈_IK and clipping "
                "f_MPC + f_comp into the friction pyramid",
                s["last_wbc_status"],
                s["last_wbc_iterations"],
            )

    @property
    def estimate(self) -> EstimatedState:
        """The estimate of the last tick (the estimator's output)."""
        self._refresh()
        if "estimate" not in self._cache:
            self._cache["estimate"] = EstimatedState(*self._impl.estimate())
        return self._cache["estimate"]

    def footstep_features(self, command: np.ndarray) -> FootstepFeatures:
        """As :meth:`ControlStack.footstep_features`, in one native call (no mirroring)."""
        return FootstepFeatures(*self._impl.footstep_features(np.asarray(command, dtype=float)))

    @property
    def wbc_output(self) -> WBCOutput:
        """The WBC output of the last tick."""
        self._refresh()
        if "wbc_output" not in self._cache:
            self._cache["wbc_output"] = WBCOutput(*self._impl.wbc_output())
        return self._cache["wbc_output"]

    # ------------------------------------------------------------------ episode
    def reset(self, measurement: Measurement, ground_truth: GroundTruth | None = None) -> None:
        """Start an episode from the robot standing still at (about) q_init."""
        super().reset(measurement, ground_truth)
        self._impl.reset(*_measurement(measurement))
        self._native_residual = self._residual.copy()  # both zero after a reset
        self._n = 0
        self._dirty = True
        self._warned_clip = self._warned_qp = False

    def set_footstep_residual(self, residual_xy: np.ndarray) -> None:
        """Offset the heuristic touchdown targets by residual_xy (4, 2), metres (base frame)."""
        super().set_footstep_residual(residual_xy)
        self._impl.set_footstep_residual(self._residual)
        self._native_residual = self._residual.copy()

    # ------------------------------------------------------------------ tick
    def tick(
        self, measurement: Measurement, command: np.ndarray, ground_truth: GroundTruth | None = None
    ) -> StackOutput:
        """Run one 1 ms control tick and return the PD commands (as :meth:`ControlStack.tick`)."""
        command = np.asarray(command, dtype=float)
        truth = ground_truth_items(ground_truth) if self._truth_mode else None
        meas = _measurement(measurement)
        n = self._n
        if n % self.config.mpc_every == 0:
            self._impl.tick_begin(*meas, command, truth)
            self._n = n + 1
            self._dirty = True
            self._solve_mpc(n, None)  # the native _mpc_problem reads the estimate itself
            q_des, v_des, tau_ff = self._impl.tick_end()
        else:
            q_des, v_des, tau_ff = self._impl.tick(*meas, command, truth)
            self._n = n + 1
        self._dirty = True
        return StackOutput(q_des, v_des, tau_ff)

    def plant_tick(self, plant, command: np.ndarray) -> bool:
        """Run one tick (an MPC one included) against a simulator plant; return whether it diverged.

        As :meth:`tick` with the sensors read from and the targets applied to the plant natively.
        """
        n = self._n
        due = self._impl.plant_tick_begin(plant, np.asarray(command, dtype=float))
        self._n = n + 1
        self._dirty = True
        if due:
            self._solve_mpc(n, None)
        diverged = self._impl.plant_tick_end(plant)
        self._dirty = True
        return diverged

    def mpc_due(self) -> bool:
        """Whether the next tick starts an MPC period (it then needs :meth:`tick`, not :meth:`run_ticks`)."""
        return self._n % self.config.mpc_every == 0

    def run_ticks(self, plant, commands: np.ndarray) -> tuple[int, bool]:
        """Run ticks against a simulator plant (a ``solo_gym.native.Plant`` capsule) in one native call.

        ``commands`` (n, 3): the reference of each tick. Stops before a tick that needs an MPC
        solve (run that one with :meth:`tick`) or after the plant reports a diverged simulation.
        Returns (ticks run, diverged). Errors of a tick propagate as from :meth:`tick`.
        """
        commands = np.ascontiguousarray(commands, dtype=float)
        try:
            ticks, diverged = self._impl.run_ticks(plant, commands)
        finally:
            self._n = self._impl.tick_index
            self._dirty = True
        return ticks, diverged

    def _mpc_problem(self, est: EstimatedState | None) -> tuple[MPCProblem, np.ndarray]:
        """Build the MPC problem in h at the ground natively (as ControlStack._mpc_problem).

        With the stack's residual as it is now: a footstep expert's problem is built with none
        (ControlStack._expert_decision), then the native stack gets its own back.
        """
        native = getattr(self, "_native_residual", None)
        if native is not None and not np.array_equal(native, self._residual):
            self._impl.set_footstep_residual(self._residual)
            try:
                x0, x_ref, contacts, footholds = self._impl.mpc_problem()
            finally:
                self._impl.set_footstep_residual(native)
        else:
            x0, x_ref, contacts, footholds = self._impl.mpc_problem()
        problem = MPCProblem(x0=x0, x_ref=x_ref, contacts=contacts, footholds=footholds.reshape(-1, N_LEGS, 3))
        return problem, contacts

    def _solve_mpc(self, n: int, est: EstimatedState | None) -> None:
        """Solve the MPC with the Python code on the native state; queue the solution natively."""
        # Reading the native state releases queued solutions from the Python queue (_refresh):
        # release them before counting, or one released during the solve hides the new one.
        self._refresh()
        queued, failures = len(self._pending), self.mpc_failures
        super()._solve_mpc(n, est)
        if len(self._pending) > queued:
            p = self._pending[-1]
            footholds = None
            if p.solution.footholds is not None:
                footholds = np.ascontiguousarray(p.solution.footholds[0, :, :2], dtype=float)
            self._impl.push_solution(
                p.release_tick,
                p.solve_tick,
                np.ascontiguousarray(p.solution.forces, dtype=float),
                np.ascontiguousarray(p.contacts, dtype=bool),
                np.asarray(p.odom_xy, dtype=float),
                float(p.yaw_ref),
                np.asarray(p.v_ref, dtype=float),
                np.ascontiguousarray(p.heuristic_xy, dtype=float),
                footholds,
            )
        elif self.mpc_failures > failures:
            self._impl.drop_optimised_footholds()
        self._dirty = True

    def block_times(self) -> dict[str, float]:
        """Return the wall-clock seconds of each block in the last tick (not deterministic)."""
        return dict(zip(_BLOCKS, self._impl.block_times(), strict=True))


def _measurement(measurement: Measurement) -> tuple[np.ndarray, ...]:
    """Return the readings as float arrays, or raise ValueError naming a reading of the wrong shape."""
    return tuple(
        _vector(f"measurement.{name}", value, size)
        for name, value, size in zip(measurement._fields, measurement, _MEASUREMENT_SIZES, strict=True)
    )
