"""The C++ tick core of :class:`controllers.stack.ControlStack` (mirrors :class:`controllers.stack.PythonTickCore`).

``controllers/native/src/stack.cpp`` runs the blocks of a tick (estimator, gait, footsteps,
swing, latency queue, forces, WBC, odometry) and holds the one latency queue. With a built-in
variant's native solver (the linear QP, :class:`controllers.native.linear_mpc.NativeLinearMPC`;
the DDP variants' whole period, :mod:`controllers.native.nonlinear_mpc`) it also builds and
solves the MPC problem at the first tick of each period, with the stack's latency model, so
:meth:`NativeTickCore.env_step` runs the native part of a whole env step (the plant's step opened
and closed, its ticks, the state reached read) in one native call; a footstep expert with its
native solver (the footsteps variant's) is solved there too, beside the stack's MPC. With any
other MPC or expert (a plug-in variant, a reference class) the period's first tick is split in two
calls, between which :class:`~controllers.stack.ControlStack` solves the MPC in Python and hands
the result over. The state is read from C++ when asked for;
nothing is mirrored.
"""

from __future__ import annotations

import logging
from types import SimpleNamespace
from typing import NamedTuple

import numpy as np

from controllers.config import GRAVITY, N_LEGS, StackConfig
from controllers.estimator import EstimatedState, _vector, ground_truth_items
from controllers.footholds import RegionSet
from controllers.interface import MEASUREMENT_SIZES, GroundTruth, Measurement, StackOutput
from controllers.mpc.base import MPCProblem, MPCSolution
from controllers.native import require_native
from controllers.native.model import native_robot
from controllers.robot import FOOT_RADIUS, RobotModel
from controllers.stack import AppliedSolution, CorePlan, FootstepDecision, FootstepFeatures, _Pending
from controllers.wbc import WBCOutput, WBCSolverSettings

logger = logging.getLogger("controllers.stack")
_wbc_logger = logging.getLogger("controllers.wbc")

# What stopped an env step's ticks (EnvStepResult.error).
STEP_OK, STEP_VALUE_ERROR, STEP_CONTROLLER_ERROR, STEP_OTHER_ERROR = range(4)


class EnvStepResult(NamedTuple):
    """What the native part of an env step gives back (:meth:`NativeTickCore.env_step`, :meth:`StepPool.wait`)."""

    ticks: int  # ticks begun (one reading each, a failed tick included)
    error: int  # STEP_OK, or what stopped the ticks: STEP_VALUE_ERROR, STEP_CONTROLLER_ERROR, STEP_OTHER_ERROR
    message: str  # the error's message ("" without one)
    diverged: bool  # the simulation diverged during the step (solo_gym.model.Physics.diverged)
    noise_used: int  # readings that took a noise row
    warnings: int  # MuJoCo warnings the plant kept for Python to log (0: none to take)
    regions: int  # foothold region sets the plant handed the stack (0: none to take)
    tick_stats: tuple[float, float, float, int]  # (torque_peak, slip_max, slip_sum, slip_count) of the step
    events: tuple[int, int]  # (commands clipped, WBC QP failures) of the episode so far
    info: tuple  # ControlStack.info()'s values, in controllers.stack.INFO_KEYS order
    block_times: tuple  # the step's last tick's block_times() (s; 0 with timing off)

    def controller_error(self) -> str | None:
        """Return the ``ControllerError`` that stopped the ticks as ``info["error"]`` says it (None: none).

        Raises the ``ValueError`` (bad input, e.g. a map that cannot be built) or other error that stopped them.
        """
        if self.error == STEP_OK:
            return None
        if self.error == STEP_CONTROLLER_ERROR:
            return f"ControllerError: {self.message}"
        raise (ValueError if self.error == STEP_VALUE_ERROR else RuntimeError)(self.message)


class NativeTickCore:
    """The tick core in C++ (same methods and results to rounding as :class:`~controllers.stack.PythonTickCore`)."""

    def __init__(self, robot: RobotModel, config: StackConfig, optimises_footsteps: bool, reach_limit: float) -> None:
        cfg = self.config = config
        self.robot = robot
        # The foothold regions held (polygons), and prepared for the MPC problems built here (on demand).
        self._polygons: tuple[np.ndarray, ...] | None = None
        self._regions: RegionSet | None = None
        params = SimpleNamespace(
            tick=cfg.tick,
            mpc_every=cfg.mpc_every,
            lp_alpha=float(1.0 - np.exp(-2.0 * np.pi * cfg.mpc_input_cutoff * cfg.tick)),
            command_limits=np.asarray(cfg.command_limits, dtype=float),
            mass=float(robot.mass),
            gravity=GRAVITY,
            base_height_ref=float(robot.standing_height),
            com_offset=np.asarray(robot.com_offset_init, dtype=float),
            feet_xy_init=np.ascontiguousarray(robot.foot_pos_base_init[:, :2], dtype=float),
            optimises_footsteps=bool(optimises_footsteps),
            reach_limit=float(reach_limit),
            mpc_dt=cfg.mpc.dt,
            horizon=cfg.mpc.horizon,
            foot_radius=FOOT_RADIUS,
            estimator=cfg.estimator,
            gait=cfg.gait,
            planner=cfg.planner,
            swing=cfg.swing,
            wbc=cfg.wbc,
            wbc_solver=WBCSolverSettings(),
            q_init=np.asarray(robot.q_init, dtype=float),
        )
        self._impl = require_native().ControlStack(native_robot(robot), params)
        self._truth_mode = bool(cfg.estimator.ground_truth)
        self._builtin = None  # the MPC object whose C++ solver the core runs (kept alive here)
        self._expert = None  # the footstep expert whose C++ solver the core runs
        self._warned_clip = self._warned_qp = False
        self._solves_mpc = False  # until set_builtin_mpc

    # ------------------------------------------------------------------ episode
    def reset(self, measurement: Measurement) -> None:
        """Start an episode from the robot standing still at (about) q_init."""
        self._impl.reset(*_measurement(measurement))
        self._polygons = self._regions = None  # the C++ core drops its regions at a reset too
        self._warned_clip = self._warned_qp = False

    def set_footstep_residual(self, residual_xy: np.ndarray) -> None:
        self._impl.set_footstep_residual(residual_xy)

    def set_foothold_regions(self, regions: tuple[np.ndarray, ...] | np.ndarray | None) -> None:
        """Hand the regions over to the C++ core, which holds them: an (R, K, 2) array and R vertex counts.

        ``regions``: one array (R, K, 2) (handed over as it is) or polygons (k_i, 2) (padded), or None.
        """
        # The same regions for the MPC problems built here (prepared when one is: the period in
        # C++ needs none of it).
        self._polygons = regions if regions is not None and len(regions) else None
        self._regions = None
        if regions is None:
            self._impl.set_foothold_regions(None, [])
            return
        if isinstance(regions, np.ndarray):
            self._impl.set_foothold_regions(regions, [regions.shape[1]] * len(regions))
            return
        counts = [len(polygon) for polygon in regions]
        vertices = np.zeros((len(regions), max(counts, default=0), 2))
        for i, polygon in enumerate(regions):
            vertices[i, : counts[i]] = polygon
        self._impl.set_foothold_regions(vertices, counts)

    def foothold_regions(self) -> tuple[np.ndarray, ...] | None:
        """Return the regions the C++ core holds (as set), or None."""
        held = self._impl.foothold_regions()
        if held is None:
            return None
        flat, counts = held
        return tuple(flat[i].reshape(-1, 2)[:c] for i, c in enumerate(counts))

    def set_builtin_mpc(self, mpc, latency_ticks: int, measured: bool) -> None:
        """Solve ``mpc`` in C++ when it has a native solver (the linear QP or a DDP variant's period).

        Else the stack's Python period solves it.
        """
        solver = getattr(mpc, "native_solver", None)
        self._builtin = mpc if solver is not None else None
        if isinstance(solver, require_native().ddp.NonlinearMPC):
            self._impl.set_ddp_mpc(solver, int(latency_ticks), bool(measured))
        else:
            self._impl.set_linear_mpc(solver, int(latency_ticks), bool(measured))
        self._solves_mpc = self._impl.solves_mpc  # read at every env step

    def set_footstep_expert(self, expert, mpc) -> bool:
        """Solve ``expert`` (a footsteps MPC) at the periods this core solves ``mpc``; return whether it does.

        Both need their native solver (the expert a DDP variant's); else (or with no expert,
        None) the core runs none and returns False.
        """
        solver = getattr(expert, "native_solver", None)
        runs = (
            isinstance(solver, require_native().ddp.NonlinearMPC)
            and bool(getattr(expert, "optimises_footsteps", False))
            and getattr(mpc, "native_solver", None) is not None
        )
        self._expert = expert if runs else None  # kept alive with its solver
        self._impl.set_footstep_expert(solver if runs else None, float(expert.reach_limit) if runs else 0.0)
        return runs

    def expert_decision(self) -> FootstepDecision | None:
        """The decision of the expert this core solved at its last period (None before one)."""
        held = self._impl.expert_decision()
        return None if held is None else FootstepDecision(*held)

    @property
    def solves_mpc(self) -> bool:
        """Whether the C++ core solves the MPC itself (the whole env step in one native call)."""
        return self._solves_mpc

    def python_mpc_due(self) -> bool:
        return self._impl.python_mpc_due()

    # ------------------------------------------------------------------ tick
    def tick(self, measurement: Measurement, command: np.ndarray, ground_truth: GroundTruth | None) -> StackOutput:
        out = StackOutput(*self._impl.tick(*_measurement(measurement), _command(command), self._truth(ground_truth)))
        self._log_new_events()
        return out

    def tick_begin(self, measurement: Measurement, command: np.ndarray, ground_truth: GroundTruth | None) -> bool:
        return self._impl.tick_begin(*_measurement(measurement), _command(command), self._truth(ground_truth))

    def tick_end(self) -> StackOutput:
        out = StackOutput(*self._impl.tick_end())
        self._log_new_events()
        return out

    def run_plant_ticks(self, capsule, commands: np.ndarray, python_mpc_period) -> tuple[int, bool]:
        """Run ticks against a native plant (``solo_gym.native.MujocoPlant.capsule``), one per row of ``commands``.

        One native call for all of them when the core solves its MPC itself; otherwise one
        call per stretch between MPC periods and the period's tick in two halves around
        ``python_mpc_period()``. A plant that hands foothold regions (``MujocoPlant.use_map``)
        gives the core each period's before its first tick, in C++ (the polygons this object
        prepares for a Python period are those set through :meth:`set_foothold_regions`: the env
        hands a plant the map only when the core solves its MPC). Returns (ticks run, diverged).
        """
        impl = self._impl
        commands = np.ascontiguousarray(commands, dtype=float)
        k, n = 0, len(commands)
        try:
            while k < n:
                # The native ticks stop before a tick whose MPC Python solves (or after a divergence).
                ran, diverged = impl.run_ticks(capsule, commands[k:])
                k += ran
                if diverged:
                    return k, True
                if k < n:
                    impl.plant_tick_begin(capsule, commands[k])
                    python_mpc_period()
                    k += 1
                    if impl.plant_tick_end(capsule):
                        return k, True
        finally:
            self._log_new_events()
        return k, False

    def env_step(self, step) -> EnvStepResult:
        """Run the native part of an env step in one native call; return what it gives back.

        ``step`` (:class:`solo_gym.plant.NativeStep`): the plant's ``capsule``, the footstep
        ``residual`` (4, 2), the ``commands`` (n, 3) and the plant's arrays (``arrays()``). The call
        sets the residual, opens the plant's step, runs the ticks (the MPC periods and a map's
        regions included: the core solves its MPC, :attr:`solves_mpc`), closes the step and reads
        the state reached. A numerical breakdown or bad input is in the result, not raised.
        """
        result = EnvStepResult._make(self._impl.env_step(step.capsule, step.residual, step.commands, *step.arrays()))
        clipped, qp_failures = result.events
        if (clipped and not self._warned_clip) or (qp_failures and not self._warned_qp):
            self.note_events(clipped, qp_failures)
        return result

    def _truth(self, ground_truth: GroundTruth | None):
        return ground_truth_items(ground_truth) if self._truth_mode else None

    def _log_new_events(self) -> None:
        """Log the first clipped command and the first WBC QP failure, as the Python blocks do."""
        if not (self._warned_clip and self._warned_qp):
            self.note_events(*self._impl.events())

    def note_events(self, clipped: int, qp_failures: int) -> None:
        """Log the first clipped command and the first WBC QP failure of the episode, given the counts so far."""
        if clipped and not self._warned_clip:
            self._warned_clip = True
            logger.warning(
                "velocity command %s outside the supported range ±%s (vx, vy m/s, wz rad/s); clipped",
                np.round(self._impl.state()["last_clipped_command"], 3).tolist(),
                list(self.config.command_limits),
            )
        if qp_failures and not self._warned_qp:
            self._warned_qp = True
            s = self._impl.state()
            _wbc_logger.warning(
                "WBC QP failed (%s after %d iterations, native WBC): keeping q̈_IK and clipping "
                "f_MPC + f_comp into the friction pyramid",
                s["last_wbc_status"],
                s["last_wbc_iterations"],
            )

    # ------------------------------------------------------------------ the Python MPC period
    def mpc_problem(self, residual_xy: np.ndarray) -> tuple[MPCProblem, np.ndarray]:
        """Build the MPC problem in h at the ground in C++ with the footstep residual ``residual_xy``."""
        x0, x_ref, contacts, footholds = self._impl.mpc_problem_with(np.asarray(residual_xy, dtype=float))
        problem = MPCProblem(
            x0=x0, x_ref=x_ref, contacts=contacts, footholds=footholds.reshape(-1, N_LEGS, 3), regions=self._prepared()
        )
        return problem, contacts

    def _prepared(self) -> RegionSet | None:
        """The held regions prepared for an MPC problem (None: no map, or an empty one)."""
        if self._regions is None and self._polygons is not None:
            self._regions = RegionSet(self._polygons, self.config.planner.foothold.inset)
        return self._regions

    def record_solve(self, solution: MPCSolution) -> None:
        self._impl.record_solve(
            bool(solution.success), str(solution.status), int(solution.iterations), float(solution.solve_time)
        )

    def push_solution(self, p: _Pending) -> None:
        solution = p.solution
        footholds = None if solution.footholds is None else np.ascontiguousarray(solution.footholds, dtype=float)
        self._impl.push_solution(
            p.release_tick,
            p.solve_tick,
            np.ascontiguousarray(solution.forces, dtype=float),
            np.ascontiguousarray(p.contacts, dtype=bool),
            np.asarray(p.odom_xy, dtype=float),
            float(p.yaw_ref),
            np.asarray(p.v_ref, dtype=float),
            np.ascontiguousarray(p.heuristic_xy, dtype=float),
            None if footholds is None else np.ascontiguousarray(footholds[0, :, :2]),
            np.ascontiguousarray(solution.states, dtype=float),
            None if footholds is None else footholds.reshape(footholds.shape[0], -1),
        )

    def drop_optimised_footholds(self) -> None:
        self._impl.drop_optimised_footholds()

    # ------------------------------------------------------------------ reading the state
    @property
    def tick_index(self) -> int:
        return self._impl.tick_index

    @property
    def odom_xy(self) -> np.ndarray:
        return self._impl.state()["odom_xy"]

    @property
    def odom_yaw(self) -> float:
        return self._impl.state()["odom_yaw"]

    @property
    def mpc_input(self) -> np.ndarray | None:
        s = self._impl.state()
        return s["mpc_input"] if s["has_mpc_input"] else None

    @property
    def estimate(self) -> EstimatedState:
        return EstimatedState(*self._impl.estimate())

    @property
    def wbc_output(self) -> WBCOutput:
        return WBCOutput(*self._impl.wbc_output())

    @property
    def gait(self):
        """The C++ gait (``row``, ``table``), live."""
        return self._impl.gait

    @property
    def applied_solve_tick(self) -> int:
        return self._impl.state()["applied_solve_tick"]

    def counters(self) -> dict:
        # One native call for the counters alone, as a dict (state() converts the whole C++ state).
        return self._impl.counters()

    def plan(self) -> CorePlan:
        """Return the plan after a tick in one native call (copies)."""
        tick, odom_xy, odom_yaw, contacts, heuristic, optimised, valid, feet, forces, f_qp, applied = self._impl.plan()
        if applied is not None:
            solve_tick, solve_xy, yaw_ref, states, footholds, solve_contacts = applied
            applied = AppliedSolution(
                int(solve_tick),
                solve_xy,
                float(yaw_ref),
                states,
                None if footholds is None else footholds.reshape(-1, N_LEGS, 3),
                solve_contacts,
            )
        return CorePlan(
            tick=tick,
            odom_xy=odom_xy,
            odom_yaw=float(odom_yaw),
            contacts=contacts,
            heuristic_targets_o=heuristic,
            opt_targets_o=optimised,
            opt_valid=valid,
            feet_desired_o=feet,
            forces_mpc_h=forces,
            forces_wbc_h=f_qp,
            applied=applied,
        )

    def block_times(self) -> tuple[float, ...]:
        return tuple(self._impl.block_times())

    def set_timing(self, on: bool) -> None:
        """Read the clock for :meth:`block_times` at each tick (on, the default), or not: they then stay 0."""
        self._impl.set_timing(bool(on))

    def footstep_features(self, command: np.ndarray) -> FootstepFeatures:
        """As :meth:`PythonTickCore.footstep_features`, in one native call."""
        return FootstepFeatures(*self._impl.footstep_features(np.asarray(command, dtype=float)))

    def write_footstep_observation(self, command: np.ndarray, prev_action: np.ndarray, out: np.ndarray) -> float:
        """Write :func:`solo_gym.footstep_obs.footstep_observation` from :meth:`footstep_features` into ``out``
        (FOOTSTEP_OBS_DIM,) float64, in one native call; return the gait phase.

        The gait-phase slots (its sin and cos) are left 0: the caller computes them with numpy
        (which may differ from the C++ library's in the last bit). ``prev_action``: (8,) floats.
        """
        return self._impl.write_footstep_observation(np.asarray(command, dtype=float), prev_action, out)

    # A recorder's rows, each written in one native call (controllers/native/src/recorder_row.cpp;
    # the layouts are the recorder's PLAN_COLUMNS and HEURISTIC_COLUMNS, solo_gym/recorder.py).
    def write_plan_row(self, rows: np.ndarray, i: int, horizon: int) -> str:
        """Write the plan after the tick and the MPC counters into ``rows[i]``; return the MPC status."""
        return require_native().recorder_plan_row(self._impl, rows, i, horizon)

    def write_heuristic_row(self, command: np.ndarray, rows: np.ndarray, i: int) -> None:
        """Write the heuristic a step starts from (as :meth:`footstep_features` sees it) into ``rows[i]``."""
        require_native().recorder_heuristic_row(self._impl, command, rows, i)


def _command(command) -> np.ndarray:
    return np.asarray(command, dtype=float)


def _measurement(measurement: Measurement) -> tuple[np.ndarray, ...]:
    """Return the readings as float arrays, or raise ValueError naming a reading of the wrong shape."""
    return tuple(
        _vector(f"measurement.{name}", value, size)
        for name, value, size in zip(measurement._fields, measurement, MEASUREMENT_SIZES, strict=True)
    )


class StepPool:
    """A fixed set of C++ threads running the native part of many env steps in one call, the GIL released.

    Each task is :meth:`NativeTickCore.env_step` of one env: its core against its own native plant
    (``solo_gym.native.MujocoPlant.capsule``). The cores own their pinocchio data and OSQP/DDP
    workspaces, the plants their MuJoCo data, the steps their arrays, so the tasks share nothing
    mutable (``solo_gym.vector.NativeVectorEnv``). Only cores that solve their MPC themselves
    (:attr:`NativeTickCore.solves_mpc`) run here.
    """

    def __init__(self, threads: int) -> None:
        self._impl = require_native().StepPool(int(threads))

    @property
    def threads(self) -> int:
        return self._impl.threads

    def open(self, n: int) -> None:
        """Open a batch of up to ``n`` tasks: :meth:`add` hands each to the threads, :meth:`wait` collects them."""
        self._started = []
        self._impl.open(int(n))

    def add(self, core: NativeTickCore, step) -> None:
        """Add ``core.env_step(step)`` (``step``: a :class:`solo_gym.plant.NativeStep`) to the open batch; the
        threads start on it at once. Its index in :meth:`wait`'s reports: the number added before."""
        self._impl.add(core._impl, step.capsule, step.residual, step.commands, *step.arrays())
        self._started.append(core)

    def wait(self) -> list[tuple[int, EnvStepResult]]:
        """Return (index, the step's result) of the tasks done since the last call, in the order they
        finished; when none is, first run one not yet taken on this thread (else wait for one to
        finish); [] once all were returned (the batch over)."""
        done = []
        for index, values in self._impl.wait():
            result = EnvStepResult._make(values)
            self._started[index].note_events(*result.events)
            done.append((index, result))
        return done

    def close(self) -> None:
        """Join the threads, after the batch under way if any (again: nothing)."""
        self._impl.close()
