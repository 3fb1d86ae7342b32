"""The paper's control loop (Fig. 2): one call per 1 kHz tick, the MPC every 20 ticks.

Data flows one way through a tick:
measurement → estimator → gait/footsteps/swing → (MPC, every period, released after its
latency) → WBC (IK + QP) → joint targets and feed-forward torques for the motor-board PD.

:class:`ControlStack` is backend-neutral: the MPC period's Python part (problem, solve, latency,
footstep expert), the per-period inputs (footstep residual, foothold regions), ``info()`` and
``snapshot()``, over a *tick core* that runs the blocks of a tick and holds the one latency queue.
The tick core has two implementations, chosen in :func:`controllers.backend.make_core`:
:class:`PythonTickCore` here (the readable reference) and the C++ one
(``controllers.native.stack.NativeTickCore``), which also solves the built-in MPCs itself (the
linear QP, the DDP variants' period, and a native footstep expert beside them), so that a whole
env step is one native call. A plug-in MPC
(any :class:`~controllers.mpc.base.MPCVariant` assigned to ``stack.mpc``) is solved in Python at
each period on either core.

Frames: o = odometry frame, where the reference velocity moves the robot (paper Fig. 3);
h = horizontal frame of the base now (origin at the base, yaw only). The tasks never use
an estimated base position (paper §III-A): the base is taken to be where the reference
puts it, so feet targets in h come from o through the reference pose.
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from collections.abc import Sequence
from typing import NamedTuple, Protocol

import numpy as np
import pinocchio as pin

from controllers import backend as backends
from controllers.config import GRAVITY, N_LEGS, StackConfig
from controllers.estimator import EstimatedState, Estimator
from controllers.footholds import RegionSet
from controllers.footsteps import FootstepPlanner
from controllers.gait import Gait
from controllers.geometry import rot2
from controllers.interface import GroundTruth, Measurement, StackOutput
from controllers.mpc import variant_stack_config
from controllers.mpc.base import CentroidalBody, MPCProblem, MPCSolution, MPCVariant, reference_states
from controllers.robot import FOOT_RADIUS, RobotModel
from controllers.swing import SwingTrajectories
from controllers.wbc import WholeBodyController

logger = logging.getLogger(__name__)

# The timed blocks of a tick, in the order of TickCore.block_times (``info["tick_time"]``'s keys).
BLOCK_NAMES = ("estimator", "planner_swing", "mpc", "ik", "qp", "total")


class _Pending(NamedTuple):
    """A finished solve waiting for its latency to elapse."""

    release_tick: int
    solve_tick: int
    solution: MPCSolution
    contacts: np.ndarray  # (N, 4) the contact rows the solve used
    odom_xy: np.ndarray  # (2,) reference base position in o at the solve, metres
    yaw_ref: float  # yaw of o→h at the solve, radians
    v_ref: np.ndarray  # (3,) the (filtered) reference velocity the solve used
    heuristic_xy: np.ndarray  # (4, 2) heuristic next touchdowns in h at the solve (swing feet)


class FootstepFeatures(NamedTuple):
    """What a footstep decision can use at the start of the next tick (see ``footstep_features``).

    Frames as in the module docstring (h: the reference base now, yaw only). Estimated, never
    simulator state: metres, radians, seconds.
    """

    base_linvel_h: np.ndarray  # (3,) estimated base velocity in h, m/s
    base_linvel_h_avg: np.ndarray  # (3,) its mean over one gait period (eq. 11's v), m/s
    base_rpy: np.ndarray  # (3,) estimated roll, pitch, yaw, rad
    base_angvel_h: np.ndarray  # (3,) estimated angular velocity in h, rad/s
    base_height: float  # estimated base height above the ground, m
    command: np.ndarray  # (3,) the reference (vx, vy, wz) clipped to the command limits
    gait_phase: float  # position in the gait cycle, [0, 1)
    contacts_ahead: np.ndarray  # (rows, 4) bool, planned stance of the next gait rows (row 0: the next tick's)
    time_to_touchdown: np.ndarray  # (4,) s until each foot's next touchdown
    heuristic_h: np.ndarray  # (4, 2) heuristic touchdowns (eq. 11, no residual) at those times, h
    feet_h: np.ndarray  # (4, 2) desired feet positions now, h


class FootstepDecision(NamedTuple):
    """A footsteps MPC's next touchdown of every foot, as a residual on the heuristic (eq. 11, 14).

    ``residual_xy`` is in the base frame at touchdown (the env's residual action, metres): the
    heuristic target plus it is the optimised touchdown. Zero where ``valid`` is False (no
    touchdown in the horizon, a failed solve or an unreachable foothold: the footsteps stack then
    keeps the heuristic).
    """

    residual_xy: np.ndarray  # (4, 2) metres
    valid: np.ndarray  # (4,) bool
    touchdown_h: np.ndarray  # (4, 2) optimised touchdowns, h at the solve (heuristic where not valid)
    heuristic_h: np.ndarray  # (4, 2) heuristic touchdowns of the problem, h at the solve
    landing_time: np.ndarray  # (4,) seconds from the solve to each touchdown (inf: none in the horizon)


class StackSnapshot(NamedTuple):
    """Copies of the stack's plan after a tick, for logging and plots (read-only; frames as named).

    o = odometry frame, h = horizontal frame of the base now (see the module docstring); the
    MPC frame is h at the ground at the applied solve (its pose in o: ``solution_odom_xy``,
    ``solution_yaw``). Metres, radians, newtons, seconds.
    """

    tick: int  # ticks since reset
    odom_xy: np.ndarray  # (2,) reference base position in o
    odom_yaw: float  # reference yaw in o
    contacts: np.ndarray  # (4,) bool, planned stance now
    touchdown_heuristic_h: np.ndarray  # (4, 2) heuristic (+ residual) next touchdowns, h
    touchdown_optimised_o: np.ndarray | None  # (4, 2) optimised touchdowns in o (footsteps variant)
    touchdown_optimised_valid: np.ndarray  # (4,) bool, which optimised touchdowns the swing uses
    feet_desired_o: np.ndarray  # (4, 3) desired foot-sphere centres in o, z above the ground
    forces_mpc_h: np.ndarray  # (12,) MPC forces applied this tick, h
    forces_wbc_h: np.ndarray | None  # (12,) WBC QP forces f_MPC + f_comp + δf, h (None before a tick)
    solution_tick: int  # tick of the applied solve, -1 before the first
    solution_odom_xy: np.ndarray | None  # (2,) reference base position in o at that solve
    solution_yaw: float  # reference yaw in o at that solve
    predicted_states: np.ndarray | None  # (N, 12) predicted x_1..x_N, MPC frame
    solution_footholds: np.ndarray | None  # (N, 4, 3) contact points of the solution, MPC frame
    solution_contacts: np.ndarray | None  # (N, 4) bool, contact rows of the solution
    mpc_status: str
    mpc_iterations: int
    mpc_solve_time: float  # wall clock of the last solve
    mpc_failures: int
    foothold_regions: tuple[np.ndarray, ...] | None = None  # convex polygons (k_i, 2) in h, CCW, metres


class AppliedSolution(NamedTuple):
    """The MPC solution a tick core applies now (for snapshots; frames as in :class:`StackSnapshot`)."""

    solve_tick: int
    odom_xy: np.ndarray  # (2,) reference base position in o at the solve
    yaw_ref: float  # reference yaw in o at the solve
    states: np.ndarray  # (N, 12) predicted x_1..x_N, MPC frame
    footholds: np.ndarray | None  # (N, 4, 3) contact points of the solution, MPC frame
    contacts: np.ndarray  # (N, 4) bool, contact rows of the solution


class CorePlan(NamedTuple):
    """A tick core's plan after a tick (copies; what :meth:`ControlStack.snapshot` reports)."""

    tick: int
    odom_xy: np.ndarray
    odom_yaw: float
    contacts: np.ndarray  # (4,) bool, planned stance now
    heuristic_targets_o: np.ndarray  # (4, 2)
    opt_targets_o: np.ndarray  # (4, 2)
    opt_valid: np.ndarray  # (4,) bool
    feet_desired_o: np.ndarray  # (4, 3)
    forces_mpc_h: np.ndarray  # (12,)
    forces_wbc_h: np.ndarray | None  # (12,), None before a tick
    applied: AppliedSolution | None


class TickCore(Protocol):
    """What :class:`ControlStack` asks of a tick core (:class:`PythonTickCore` or the native one).

    A tick is :meth:`tick_begin` (estimator, gait, footsteps, swing) then :meth:`tick_end` (a
    built-in MPC solve at a period's first tick, the latency queue, forces, WBC, odometry); when
    :meth:`python_mpc_due`, the stack solves the MPC in Python between the two and hands the
    result over (:meth:`record_solve`, :meth:`push_solution` or :meth:`drop_optimised_footholds`).
    """

    tick_index: int

    def reset(self, measurement: Measurement) -> None: ...
    def set_footstep_residual(self, residual_xy: np.ndarray) -> None: ...
    def set_foothold_regions(self, regions: tuple[np.ndarray, ...] | np.ndarray | None) -> None: ...
    def set_builtin_mpc(self, mpc: MPCVariant | None, latency_ticks: int, measured: bool) -> None: ...
    def set_footstep_expert(self, expert, mpc: MPCVariant) -> bool: ...
    def expert_decision(self) -> FootstepDecision | None: ...
    def python_mpc_due(self) -> bool: ...
    def tick(self, measurement: Measurement, command: np.ndarray, ground_truth: GroundTruth | None) -> StackOutput: ...
    def tick_begin(self, measurement: Measurement, command: np.ndarray, ground_truth: GroundTruth | None) -> bool: ...
    def tick_end(self) -> StackOutput: ...
    def mpc_problem(self, residual_xy: np.ndarray) -> tuple[MPCProblem, np.ndarray]: ...
    def record_solve(self, solution: MPCSolution) -> None: ...
    def push_solution(self, pending: _Pending) -> None: ...
    def drop_optimised_footholds(self) -> None: ...
    def counters(self) -> dict: ...
    def plan(self) -> CorePlan: ...
    def footstep_features(self, command: np.ndarray) -> FootstepFeatures: ...
    def block_times(self) -> tuple[float, ...]: ...
    def set_timing(self, on: bool) -> None: ...


def foothold_regions_array(regions) -> tuple[np.ndarray, ...] | None:
    """Return foothold regions as read-only float arrays (k_i, 2), or None; raise ValueError if malformed.

    ``regions``: None (no map), a sequence of convex polygons, each (k_i >= 3, 2) vertices
    counter-clockwise in h, metres, or an array (R, K >= 3, 2) of R polygons of K vertices.
    """
    return _polygons(_checked_regions(regions))


def _polygons(held: tuple[np.ndarray, ...] | np.ndarray | None) -> tuple[np.ndarray, ...] | None:
    """Return regions held as :func:`_checked_regions` gives them as a tuple of polygons (k_i, 2), or None."""
    return held if held is None or isinstance(held, tuple) else tuple(held)


def _checked_regions(regions) -> tuple[np.ndarray, ...] | np.ndarray | None:
    """Return foothold regions checked and copied, read-only: None, one array (R, K, 2), or a tuple of (k_i, 2).

    Polygons that all have K vertices (an (R, K, 2) array, or arrays of one shape) are held as
    one array, the tick cores' form; polygons of several sizes as a tuple.
    """
    if regions is None:
        return None
    if isinstance(regions, np.ndarray):
        # The foothold map's form (R, K, 2): checked and copied at once.
        if regions.ndim != 3 or regions.shape[1] < 3 or regions.shape[2] != 2:
            raise ValueError(f"foothold regions as one array must have shape (R, K >= 3, 2), got {regions.shape}")
        stacked = np.array(regions, dtype=float)
        # Finite vertices within 1e150 m (their sum of squares is finite): one quick reduction.
        if not math.isfinite(np.vdot(stacked, stacked)):
            raise ValueError("foothold regions: vertices must be finite (and within 1e150 m)")
        stacked.setflags(write=False)
        return stacked
    if not isinstance(regions, Sequence):
        raise ValueError(
            f"foothold regions must be None, a sequence of (k, 2) arrays or an (R, K, 2) array, "
            f"got {type(regions).__name__}"
        )
    if regions and all(isinstance(polygon, np.ndarray) for polygon in regions):
        # Polygons of one shape: checked and copied at once, one read-only array.
        shape = regions[0].shape
        if len(shape) == 2 and shape[0] >= 3 and shape[1] == 2 and all(p.shape == shape for p in regions):
            stacked = np.array(regions, dtype=float)
            if np.isfinite(stacked).all():
                stacked.setflags(write=False)
                return stacked
    out = []
    for i, polygon in enumerate(regions):
        arr = np.array(polygon, dtype=float)
        if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] < 3:
            raise ValueError(f"foothold region {i}: expected shape (k >= 3, 2), got {arr.shape}")
        if not np.isfinite(arr).all():
            raise ValueError(f"foothold region {i}: vertices must be finite")
        arr.setflags(write=False)
        out.append(arr)
    return tuple(out)


# The keys of ControlStack.info(), in its order; mpc_solve_time (last) only with solve_time.
INFO_KEYS = (
    "mpc_status",
    "mpc_iterations",
    "mpc_solves",
    "mpc_failures",
    "mpc_solution_age",
    "wbc_status",
    "wbc_iterations",
    "wbc_failures",
    "commands_clipped",
    "footstep_fallbacks",
    "footstep_offset_mean",
    "mpc_solve_time",
)
_DETERMINISTIC_INFO_KEYS = INFO_KEYS[:-1]


class ControlStack:
    """Estimator, planner, MPC and WBC of one robot; stateful across ticks of one episode.

    ``backend``: "python" (the reference tick core, :class:`PythonTickCore`, and the reference
    MPC solvers) or "native" (the C++ tick core and solvers); None picks the default of
    :func:`controllers.backend.resolve_backend`. Both have this interface and the same results
    to rounding.
    """

    def __init__(
        self, robot: RobotModel, variant: str = "linear", config: StackConfig | None = None, backend: str | None = None
    ) -> None:
        self.robot = robot
        # A registered variant brings its declared solve delay and horizon (controllers.mpc.register).
        self.config = variant_stack_config(variant, config or StackConfig())
        cfg = self.config
        self.variant = variant
        self.backend = backends.resolve_backend(backend)
        body = CentroidalBody(robot.mass, robot.inertia_init, robot.com_offset_init, cfg.planner.shoulders_xy)
        mpc = backends.make_mpc(variant, cfg.mpc, body, self.backend)
        # A variant that optimises the touchdowns (paper eq. 14): they replace the heuristic
        # ones of the swing feet, if within ``mpc.reach_limit`` of their shoulders.
        self.optimises_footsteps = bool(mpc.optimises_footsteps)
        if variant not in cfg.latency:
            raise ValueError(f"StackConfig.latency has no solve delay for variant {variant!r}: {dict(cfg.latency)}")
        self.latency_ticks = int(round(cfg.latency[variant] / cfg.tick))
        # Pure functions of the config (shoulders, heuristic): for footstep decisions and observations.
        self.planner = FootstepPlanner(cfg.planner, Gait(cfg.gait).stance_duration)
        self.base_height_ref = robot.standing_height  # metres, base above the ground at q_init
        self.core: TickCore = backends.make_core(self.backend, robot, cfg, self.optimises_footsteps, mpc.reach_limit)
        self._residual = np.zeros((N_LEGS, 2))
        # The foothold regions held: None, one read-only array (R, K, 2) or a tuple of polygons (k_i, 2).
        self.held_foothold_regions: tuple[np.ndarray, ...] | np.ndarray | None = None
        # Imitation (agents/): a footsteps MPC solved on every period's problem, zero residual.
        self.footstep_expert = None
        self._decision: FootstepDecision | None = None  # the expert's in the Python period
        self._expert_in_core = False  # whether the core solves the expert at its periods
        self._mpc: MPCVariant = mpc
        self._route_mpc()

    # ------------------------------------------------------------------ the MPC
    @property
    def mpc(self) -> MPCVariant:
        """The MPC solved at every period; assign any :class:`MPCVariant` to plug one in (solved in Python)."""
        return self._mpc

    @mpc.setter
    def mpc(self, mpc: MPCVariant) -> None:
        self._mpc = mpc
        self._route_mpc()

    def _route_mpc(self) -> None:
        """Let the core solve the MPC itself when it can (its own solver; the footstep expert too, if any)."""
        expert = self.footstep_expert
        self._expert_in_core = self.core.set_footstep_expert(expert, self._mpc) and expert is not None
        builtin = self._mpc if expert is None or self._expert_in_core else None
        self.core.set_builtin_mpc(builtin, self.latency_ticks, self.config.latency_mode == "measured")

    # ------------------------------------------------------------------ episode
    def reset(self, measurement: Measurement, ground_truth: GroundTruth | None = None) -> None:
        """Start an episode from the robot standing still at (about) q_init."""
        self._residual[:] = 0.0
        self.mpc.reset()
        self.core.reset(measurement)
        self.set_foothold_regions(None)

    def set_footstep_residual(self, residual_xy: np.ndarray) -> None:
        """Offset the heuristic touchdown targets by residual_xy (4, 2), metres (base frame)."""
        if not (type(residual_xy) is np.ndarray and residual_xy.shape == (N_LEGS, 2)):  # else checked
            residual_xy = np.asarray(residual_xy, dtype=float)
            if residual_xy.shape != (N_LEGS, 2):
                raise ValueError(f"footstep residual must have shape (4, 2), got {residual_xy.shape}")
        self._residual[:] = residual_xy
        self.core.set_footstep_residual(self._residual)

    def set_foothold_regions(self, regions: Sequence[np.ndarray] | np.ndarray | None) -> None:
        """Hold the foothold regions of the coming MPC periods (None: no map) until replaced.

        ``regions``: convex polygons, each (k_i, 2) vertices counter-clockwise in h (the frame of
        :attr:`touchdown_targets_h`), metres, or polygons of K vertices each as one array
        (R, K, 2) (the foothold map's form); set once per MPC period before the tick that plans.
        Held copied and read-only (:attr:`foothold_regions`; :attr:`held_foothold_regions`, the
        form kept, one array (R, K, 2) when the polygons all have K vertices). Both tick cores take
        and hold them; the footstep targets and the MPC's footholds are projected onto them,
        and the footsteps MPC keeps its touchdowns in their regions.
        """
        self.held_foothold_regions = _checked_regions(regions)
        self.core.set_foothold_regions(self.held_foothold_regions)

    def took_foothold_regions(self, regions: tuple[np.ndarray, ...] | np.ndarray | None) -> None:
        """Hold ``regions`` as the core's: those it took inside an env step's one native call.

        The native plant builds the built-in map's regions at each MPC period of the call and
        hands them to the core itself (in the form :meth:`set_foothold_regions` keeps, read-only);
        the env passes the last of them here, so that :attr:`foothold_regions` says what the core
        holds. Nothing goes to the core.
        """
        self.held_foothold_regions = regions

    @property
    def foothold_regions(self) -> tuple[np.ndarray, ...] | None:
        """The foothold regions held, read-only polygons (k_i, 2) in h (None: no map)."""
        return _polygons(self.held_foothold_regions)

    # ------------------------------------------------------------------ tick
    def tick(
        self, measurement: Measurement, command: np.ndarray, ground_truth: GroundTruth | None = None
    ) -> StackOutput:
        """Run one 1 ms control tick and return the PD commands.

        ``command`` = (vx, vy, wz) reference in h (metres/second, radians/second).
        ``ground_truth`` is passed to the estimator (used only in its ground-truth mode).

        Raises ValueError (or TypeError) for malformed input, including non-finite readings, and
        :class:`~controllers.errors.ControllerError` only for a numerical breakdown of the stack
        itself (estimator or WBC); an MPC or QP failure takes its fallback instead.
        """
        core = self.core
        if not core.python_mpc_due():
            return core.tick(measurement, command, ground_truth)
        core.tick_begin(measurement, command, ground_truth)
        self._solve_mpc()
        return core.tick_end()

    def run_ticks(self, plant, commands: np.ndarray) -> tuple[int, bool]:
        """Run ticks against a plant, one per row of ``commands`` (n, 3); return (ticks run, diverged).

        ``plant`` gives each tick's reading and takes its PD commands (``solo_gym``'s plants):
        ``plant.measure()`` → (Measurement, GroundTruth or None), ``plant.actuate(output)`` →
        whether the simulation diverged; a plant with a ``capsule`` (MuJoCo stepped from C++)
        runs on the native core in native calls. Stops after a diverged tick; errors of a tick
        propagate as from :meth:`tick` (the plant counts the readings taken).
        """
        capsule = getattr(plant, "capsule", None)
        if capsule is not None:
            return self.core.run_plant_ticks(capsule, commands, self._solve_mpc)
        ticks = 0
        for command in commands:
            measurement, truth = plant.measure()
            ticks += 1
            if plant.actuate(self.tick(measurement, command, truth)):
                return ticks, True
        return ticks, False

    def env_step(self, step) -> tuple:
        """Run the native part of an env step in one native call, on a core that solves its MPC itself.

        ``step``: a :class:`solo_gym.plant.NativeStep` (the native plant's step, the footstep
        residual and the commands). Returns the core's result
        (:class:`controllers.native.stack.EnvStepResult`): the residual set, the ticks run, the
        plant's step closed and the state reached read, all in C++. (The residual goes to the core
        only: the stack's own copy is for its Python MPC periods, which a step of this call has none of.)
        """
        return self.core.env_step(step)

    @staticmethod
    def info_of(values: tuple, solve_time: bool = False) -> dict:
        """Return :meth:`info` from its values in :data:`INFO_KEYS` order (an env step's result gives them)."""
        if solve_time:
            return dict(zip(INFO_KEYS, values, strict=True))
        return dict(zip(_DETERMINISTIC_INFO_KEYS, values, strict=False))  # the solve time (last) left out

    def _solve_mpc(self) -> None:
        """The MPC period in Python, between the core's tick_begin and tick_end."""
        core = self.core
        n = core.tick_index
        problem, contacts = core.mpc_problem(self._residual)
        start = time.perf_counter()
        solution = self.mpc.solve(problem)
        wall = time.perf_counter() - start
        core.record_solve(solution)
        if self.footstep_expert is not None:
            self._decision = self._expert_decision(problem, solution)
        if not solution.success:
            # Keep applying the previous solution; counted for info. The
            # footsteps variant falls back to the heuristic touchdowns.
            core.drop_optimised_footholds()
            logger.debug("MPC solve failed at tick %d: %s", n, solution.status)
            return
        if self.config.latency_mode == "fixed":
            delay = self.latency_ticks
        else:
            delay = max(1, int(np.ceil(wall / self.config.tick)))
        v_ref = core.mpc_input[9:12].copy()
        heuristic = problem.footholds[contacts.argmax(axis=0), np.arange(N_LEGS), :2]
        core.push_solution(
            _Pending(n + delay, n, solution, contacts, core.odom_xy.copy(), core.odom_yaw, v_ref, heuristic)
        )

    # ------------------------------------------------------------------ learning (agents/)
    def set_footstep_expert(self, mpc) -> None:
        """Solve ``mpc`` (a footsteps MPC, reset here) on every period's problem; None: stop.

        Its decision for the heuristic footholds (zero residual) lands in ``expert_decision``
        at each solve. Passing the stack's own footsteps MPC reuses its solution (no second solve).
        """
        if mpc is not None:
            if not hasattr(mpc, "solver_config") or not hasattr(mpc.solver_config, "d_lim"):
                raise TypeError(f"the footstep expert must be a footsteps MPC, got {type(mpc).__name__}")
            if mpc is not self.mpc:
                mpc.reset()
        self.footstep_expert = mpc
        self._decision = None
        self._route_mpc()

    @property
    def expert_decision(self) -> FootstepDecision | None:
        """The footstep expert's decision at the last MPC period (None before one, or without an expert)."""
        return self.core.expert_decision() if self._expert_in_core else self._decision

    def _expert_decision(self, problem: MPCProblem, solution: MPCSolution) -> FootstepDecision:
        expert = self.footstep_expert
        v_ref = self.core.mpc_input[9:12].copy()
        d_lim = expert.solver_config.d_lim
        if expert is self.mpc and not self._residual.any():
            return self.footstep_decision(problem, solution, v_ref, d_lim)
        heuristic_problem, _ = self.core.mpc_problem(np.zeros((N_LEGS, 2)))
        return self.footstep_decision(heuristic_problem, expert.solve(heuristic_problem), v_ref, d_lim)

    def footstep_decision(
        self, problem: MPCProblem, solution: MPCSolution, v_ref: np.ndarray, d_lim: float
    ) -> FootstepDecision:
        """Return a footsteps solution's next touchdowns as residuals on the problem's heuristic footholds.

        Reachable = within ``d_lim`` of the shoulder where the reference puts it at landing, as the
        stack requires of the swing feet (``PythonTickCore._take_optimised_footholds``); ``v_ref`` =
        (vx, vy, wz) the reference the problem was built for.
        """
        contacts = np.asarray(problem.contacts, dtype=bool)
        starts = np.zeros_like(contacts)
        starts[1:] = contacts[1:] & ~contacts[:-1]
        has = starts.any(axis=0)
        node = np.where(has, starts.argmax(axis=0), 0)
        legs = np.arange(N_LEGS)
        heuristic = problem.footholds[node, legs, :2].copy()
        optimised = np.asarray(solution.footholds, dtype=float)[node, legs, :2]
        landing = np.where(has, node * self.config.mpc.dt, np.inf)
        shoulders = self.planner.shoulders_at(np.where(has, landing, 0.0), v_ref)
        valid = has & bool(solution.success) & np.isfinite(optimised).all(axis=1)
        valid &= np.linalg.norm(np.nan_to_num(optimised) - shoulders, axis=1) <= d_lim
        touchdown = np.where(valid[:, None], np.nan_to_num(optimised), heuristic)
        residual = np.zeros((N_LEGS, 2))
        for i in np.flatnonzero(valid):
            # Targets are shoulder + offset turned by the reference yaw at landing (eq. 11).
            residual[i] = rot2(v_ref[2] * landing[i]).T @ (touchdown[i] - heuristic[i])
        return FootstepDecision(residual, valid, touchdown, heuristic, landing)

    def footstep_features(self, command: np.ndarray) -> FootstepFeatures:
        """Return what a footstep policy may observe before the next tick (estimates, plan, command)."""
        return self.core.footstep_features(command)

    # ------------------------------------------------------------------ state (read from the core)
    @property
    def tick_index(self) -> int:
        """Ticks since reset."""
        return self.core.tick_index

    @property
    def odom_xy(self) -> np.ndarray:
        """(2,) reference base position in o, metres."""
        return self.core.odom_xy

    @property
    def odom_yaw(self) -> float:
        """Reference yaw in o, radians."""
        return self.core.odom_yaw

    @property
    def mpc_input(self) -> np.ndarray | None:
        """Low-passed MPC inputs (12,): height, roll, pitch, v_h (3), w_h (3), v_ref (3); None before a tick."""
        return self.core.mpc_input

    @property
    def estimate(self) -> EstimatedState:
        """The estimate of the last tick (the estimator's output)."""
        return self.core.estimate

    @property
    def wbc_output(self):
        """The WBC output of the last tick (:class:`controllers.wbc.WBCOutput`)."""
        return self.core.wbc_output

    @property
    def gait(self):
        """The gait of the core (``row``, ``table``)."""
        return self.core.gait

    @property
    def mpc_solves(self) -> int:
        return self.core.counters()["mpc_solves"]

    @property
    def mpc_failures(self) -> int:
        return self.core.counters()["mpc_failures"]

    @property
    def last_mpc_solve_time(self) -> float:
        """Wall clock of the last MPC solve, seconds."""
        return self.core.counters()["mpc_solve_time"]

    @property
    def solution_age(self) -> int:
        """Ticks since the state that the applied MPC solution was computed from (-1: none yet)."""
        applied = self.core.applied_solve_tick
        return -1 if applied < 0 else self.core.tick_index - applied

    @property
    def touchdown_targets_h(self) -> np.ndarray:
        """Heuristic touchdown points (4, 2) of the current period, in h now, metres."""
        plan = self.core.plan()
        return (plan.heuristic_targets_o - plan.odom_xy) @ rot2(plan.odom_yaw)

    def block_times(self) -> dict[str, float]:
        """Return the wall-clock seconds of each block in the last tick (not deterministic; 0 with timing off)."""
        return self.block_times_of(self.core.block_times())

    @staticmethod
    def block_times_of(values: tuple) -> dict[str, float]:
        """Return :meth:`block_times` from its values in :data:`BLOCK_NAMES` order (an env step's result gives them)."""
        return dict(zip(BLOCK_NAMES, values, strict=True))

    def set_timing(self, on: bool) -> None:
        """Time the blocks of every tick (on, the default) or not (the native core then reads no clock per tick).

        Off, :meth:`block_times` gives zeros on the native backend; the MPC solves are timed either
        way (their latency and ``mpc_solve_time``).
        """
        self.core.set_timing(on)

    def info(self, solve_time: bool = False) -> dict:
        """Return the deterministic solver statistics of the episode so far.

        ``solve_time``: add ``mpc_solve_time``, the wall clock of the last solve (s, not deterministic).
        """
        c = self.core.counters()
        applied = c["applied_solve_tick"]
        info = {
            "mpc_status": c["mpc_status"],
            "mpc_iterations": int(c["mpc_iterations"]),
            "mpc_solves": int(c["mpc_solves"]),
            "mpc_failures": int(c["mpc_failures"]),
            "mpc_solution_age": -1 if applied < 0 else int(c["tick_index"] - applied),
            "wbc_status": c["wbc_status"],
            "wbc_iterations": int(c["wbc_iterations"]),
            "wbc_failures": int(c["wbc_failures"]),
            "commands_clipped": int(c["commands_clipped"]),
            "footstep_fallbacks": int(c["footstep_fallbacks"]),
            # Mean distance of the optimised touchdowns from the heuristic ones (footsteps variant), metres.
            "footstep_offset_mean": c["footstep_offset_sum"] / max(c["footstep_offset_count"], 1),
        }
        if solve_time:
            info["mpc_solve_time"] = c["mpc_solve_time"]
        return info

    def snapshot(self) -> StackSnapshot:
        """Return copies of the current plan (targets, forces, applied MPC solution) for logging."""
        plan = self.core.plan()
        c = self.core.counters()
        applied = plan.applied
        optimised = self.optimises_footsteps
        return StackSnapshot(
            tick=int(plan.tick),
            odom_xy=plan.odom_xy,
            odom_yaw=float(plan.odom_yaw),
            contacts=plan.contacts,
            touchdown_heuristic_h=(plan.heuristic_targets_o - plan.odom_xy) @ rot2(plan.odom_yaw),
            touchdown_optimised_o=plan.opt_targets_o if optimised else None,
            touchdown_optimised_valid=plan.opt_valid if optimised else np.zeros(N_LEGS, dtype=bool),
            feet_desired_o=plan.feet_desired_o,
            forces_mpc_h=plan.forces_mpc_h,
            forces_wbc_h=None if plan.tick == 0 else plan.forces_wbc_h,
            solution_tick=-1 if applied is None else int(applied.solve_tick),
            solution_odom_xy=None if applied is None else applied.odom_xy,
            solution_yaw=0.0 if applied is None else float(applied.yaw_ref),
            predicted_states=None if applied is None else applied.states,
            solution_footholds=None if applied is None else applied.footholds,
            solution_contacts=None if applied is None else applied.contacts,
            mpc_status=str(c["mpc_status"]),
            mpc_iterations=int(c["mpc_iterations"]),
            mpc_solve_time=float(c["mpc_solve_time"]),
            mpc_failures=int(c["mpc_failures"]),
            foothold_regions=self.foothold_regions,
        )


class PythonTickCore:
    """The reference tick core: the Python blocks of one tick and the latency queue (see :class:`TickCore`)."""

    def __init__(self, robot: RobotModel, config: StackConfig, optimises_footsteps: bool, reach_limit: float) -> None:
        cfg = self.config = config
        self.robot = robot
        self.optimises_footsteps = bool(optimises_footsteps)
        self.reach_limit = float(reach_limit)
        # The IMU-only window after a contact switch is one MPC period (authors' code).
        self.estimator = Estimator(robot, cfg.estimator, dt=cfg.tick, switch_window=cfg.mpc_every)
        self.gait = Gait(cfg.gait)
        self.planner = FootstepPlanner(cfg.planner, self.gait.stance_duration)
        self.base_height_ref = robot.standing_height  # metres, base above the ground at q_init
        self.swing = SwingTrajectories(cfg.swing, ground_z=FOOT_RADIUS)
        self.wbc = WholeBodyController(robot, cfg.wbc)
        self._lp_alpha = 1.0 - np.exp(-2.0 * np.pi * cfg.mpc_input_cutoff * cfg.tick)
        self._com_offset = np.asarray(robot.com_offset_init, dtype=float)
        self._residual = np.zeros((N_LEGS, 2))
        self._command_limits = np.asarray(cfg.command_limits, dtype=float)
        self.foothold_regions: tuple[np.ndarray, ...] | np.ndarray | None = None  # held until replaced
        self._regions: RegionSet | None = None  # the same, prepared for the planner's projection
        self.tick_index = 0
        self._pending: deque[_Pending] = deque()
        self._applied: _Pending | None = None
        self.estimate: EstimatedState | None = None
        self.wbc_output = None
        self.reset_counters()

    # ------------------------------------------------------------------ episode
    def reset_counters(self) -> None:
        """Zero the per-episode solver statistics."""
        self.mpc_solves = 0
        self.mpc_failures = 0
        self.wbc_failures = 0
        self.last_mpc_status = "none"
        self.last_mpc_iterations = 0
        self.last_mpc_solve_time = 0.0
        self.last_wbc_status = "none"
        self.last_wbc_iterations = 0
        self.commands_clipped = 0
        self.footstep_fallbacks = 0
        self.footstep_offset_sum = 0.0  # metres, optimised vs heuristic touchdowns
        self.footstep_offset_count = 0

    def reset(self, measurement: Measurement) -> None:
        """Start an episode from the robot standing still at (about) q_init."""
        self.tick_index = 0
        self.estimator.reset(measurement)
        self.gait.reset()
        self.wbc.reset(np.asarray(measurement.q_joints, dtype=float))
        self.odom_xy = np.zeros(2)  # reference base position in o, metres
        self.odom_yaw = 0.0  # reference yaw in o, radians
        feet_xy = self.robot.foot_pos_base_init[:, :2].copy()
        self.swing.reset(feet_xy)
        self._pending.clear()
        self._applied = None
        self.mpc_input = None  # low-passed (height, roll, pitch, v_h(3), w_h(3), v_ref(3))
        self._residual[:] = 0.0
        self.reset_counters()
        self._heuristic_targets_o = feet_xy.copy()  # heuristic touchdowns in o, metres
        self.last_forces = np.tile([0.0, 0.0, self.robot.mass * GRAVITY / N_LEGS], N_LEGS)
        self._opt_targets_o = np.zeros((N_LEGS, 2))  # optimised touchdowns in o (footsteps variant)
        self._opt_valid = np.zeros(N_LEGS, dtype=bool)
        self._opt_solve_tick = 0
        self._block_times = (0.0,) * 6
        self.estimate = None
        self.wbc_output = None

    def set_footstep_residual(self, residual_xy: np.ndarray) -> None:
        """Offset the heuristic touchdown targets by residual_xy (4, 2), metres (base frame)."""
        self._residual[:] = residual_xy

    def set_foothold_regions(self, regions: tuple[np.ndarray, ...] | np.ndarray | None) -> None:
        """Hold the foothold regions until replaced; the planner projects onto them.

        ``regions``: convex polygons (k_i, 2) in h, as a tuple or one array (R, K, 2), or None.
        """
        self.foothold_regions = regions
        held = regions is not None and len(regions) > 0
        self._regions = RegionSet(regions, self.config.planner.foothold.inset) if held else None

    def set_builtin_mpc(self, mpc, latency_ticks: int, measured: bool) -> None:
        """The reference core solves no MPC itself: the stack's Python MPC period does."""

    def set_footstep_expert(self, expert, mpc) -> bool:
        """The stack's Python MPC period solves the footstep expert: False."""
        return False

    def expert_decision(self) -> None:
        return None

    def python_mpc_due(self) -> bool:
        """Whether the next tick starts an MPC period (solved in Python between tick_begin and tick_end)."""
        return self.tick_index % self.config.mpc_every == 0

    def clip_command(self, command: np.ndarray) -> np.ndarray:
        """Return the command clipped to ``config.command_limits``; warn when it had to be."""
        limits = self._command_limits
        if all(-lim <= c <= lim for c, lim in zip(command.tolist(), limits.tolist(), strict=True)):
            return command
        clipped = np.clip(command, -limits, limits)
        if not np.array_equal(clipped, command):
            if self.commands_clipped == 0:
                logger.warning(
                    "velocity command %s outside the supported range ±%s (vx, vy m/s, wz rad/s); clipped",
                    np.round(command, 3).tolist(),
                    limits.tolist(),
                )
            self.commands_clipped += 1
        return clipped

    # ------------------------------------------------------------------ tick
    def tick(
        self, measurement: Measurement, command: np.ndarray, ground_truth: GroundTruth | None = None
    ) -> StackOutput:
        """One tick without a Python MPC solve (tick_begin + tick_end)."""
        self.tick_begin(measurement, command, ground_truth)
        return self.tick_end()

    def tick_begin(
        self, measurement: Measurement, command: np.ndarray, ground_truth: GroundTruth | None = None
    ) -> bool:
        """Estimator, gait, touchdown targets and swing; return whether the MPC is due now."""
        cfg = self.config
        n = self.tick_index
        clock = time.perf_counter
        t0 = clock()
        v_ref = self.clip_command(np.asarray(command, dtype=float))
        row_tick = n % cfg.mpc_every
        if row_tick == 0 and n > 0:
            self.gait.advance()
        contacts = self.gait.contacts_now()
        est = self.estimator.update(measurement, contacts, ground_truth)
        self.estimate = est
        self._filter_mpc_input(est, v_ref)
        t1 = clock()

        # Feet: touchdown targets (heuristic + residual), then the swing trajectories in o.
        elapsed, duration = self.gait.phase((row_tick + 1) * cfg.tick)
        swing = ~contacts
        rot = rot2(self.odom_yaw)
        if row_tick == 0:
            # Once per MPC period, like the MPC's footholds: in o, where the reference moves
            # the base, a touchdown point planned for a constant reference is the same world
            # point whichever tick it is computed at.
            time_to_touchdown = np.where(swing, duration - elapsed + cfg.tick, 0.0)
            targets_h = self.planner.touchdown_targets(
                time_to_touchdown, est.base_linvel_h_avg, v_ref, self._residual, self._regions
            )
            self._heuristic_targets_o = self.odom_xy + targets_h @ rot.T
        targets_o = self._heuristic_targets_o.copy()
        if self.optimises_footsteps:
            # The optimised touchdown of the latest solve made during this very swing.
            use = swing & self._opt_valid & (n - self._opt_solve_tick < elapsed / cfg.tick)
            if use.any():
                targets_o[use] = self._opt_targets_o[use] + self._residual[use] @ rot.T
        self.swing.update(swing, elapsed, duration, targets_o, cfg.tick)
        t2 = clock()
        self._tick = (t0, t1, t2, v_ref, contacts, rot)
        return row_tick == 0

    def tick_end(self) -> StackOutput:
        """Release solutions, forces, WBC, odometry; return the PD commands."""
        cfg = self.config
        n = self.tick_index
        t0, t1, t2, v_ref, contacts, rot = self._tick
        est = self.estimate
        self._release_solutions(n)
        f_mpc = self._forces_now(n, contacts)
        t3 = time.perf_counter()

        feet_pos_h, feet_vel_h, feet_acc_h = self._feet_in_h(rot)
        out = self.wbc.compute(
            est.base_rpy,
            est.base_linvel_b,
            est.base_angvel_b,
            contacts,
            feet_pos_h,
            feet_vel_h,
            feet_acc_h,
            v_ref,
            f_mpc,
        )
        if not out.qp_success:
            self.wbc_failures += 1
        self.last_wbc_status = out.qp_status
        self.last_wbc_iterations = out.qp_iterations
        self.last_forces = f_mpc
        self.wbc_output = out

        # The reference moves the robot in o (paper §III-A).
        self.odom_xy += rot @ v_ref[:2] * cfg.tick
        self.odom_yaw += v_ref[2] * cfg.tick
        self.tick_index = n + 1
        t4 = time.perf_counter()
        self._block_times = (t1 - t0, t2 - t1, t3 - t2, out.ik_time, out.qp_time, t4 - t0)
        return StackOutput(out.q_des, out.v_des, out.tau_ff)

    # ------------------------------------------------------------------ the MPC period
    def _filter_mpc_input(self, est: EstimatedState, v_ref: np.ndarray) -> None:
        """First-order low-pass of the MPC inputs (authors' code: 15 Hz, ``mpc_input_cutoff``)."""
        h_R_base = pin.rpy.rpyToMatrix(est.base_rpy[0], est.base_rpy[1], 0.0)
        sample = np.concatenate(
            [[est.base_height], est.base_rpy[:2], est.base_linvel_h, h_R_base @ est.base_angvel_b, v_ref]
        )
        if self.mpc_input is None:
            self.mpc_input = sample
        else:
            self.mpc_input += self._lp_alpha * (sample - self.mpc_input)

    def mpc_problem(self, residual_xy: np.ndarray) -> tuple[MPCProblem, np.ndarray]:
        """Build the MPC problem in h at the ground: footholds at z = 0 (authors' code, paper §IV).

        ``residual_xy`` (4, 2): the footstep residual the footholds take (the stack's, or zero
        for a footstep expert's heuristic problem).
        """
        cfg = self.config
        n_nodes = cfg.mpc.horizon
        height, roll, pitch = self.mpc_input[0:3]
        v_h, w_h, v_ref = self.mpc_input[3:6], self.mpc_input[6:9], self.mpc_input[9:12]
        h_R_base = pin.rpy.rpyToMatrix(roll, pitch, 0.0)
        com_h = h_R_base @ self._com_offset
        x0 = np.concatenate([[com_h[0], com_h[1], height + com_h[2], roll, pitch, 0.0], v_h, w_h])

        x_ref = reference_states(
            v_ref, n_nodes, cfg.mpc.dt, self._com_offset, self.base_height_ref + self._com_offset[2]
        )

        contacts = self.gait.horizon(n_nodes)
        rot = rot2(self.odom_yaw)
        feet_xy_h = (self.swing.pos[:, :2] - self.odom_xy) @ rot
        footholds = self.planner.horizon_footholds(
            contacts, feet_xy_h, cfg.mpc.dt, self.estimate.base_linvel_h_avg, v_ref, residual_xy, self._regions
        )
        problem = MPCProblem(x0=x0, x_ref=x_ref, contacts=contacts, footholds=footholds, regions=self._regions)
        return problem, contacts

    def record_solve(self, solution: MPCSolution) -> None:
        """Count a solve made by the stack's MPC period (``info()``)."""
        self.mpc_solves += 1
        self.mpc_failures += not solution.success
        self.last_mpc_status = solution.status
        self.last_mpc_iterations = solution.iterations
        self.last_mpc_solve_time = solution.solve_time

    def push_solution(self, pending: _Pending) -> None:
        """Queue a solution until its release tick."""
        self._pending.append(pending)

    def drop_optimised_footholds(self) -> None:
        """A failed solve: the footsteps variant falls back to the heuristic touchdowns."""
        if self.optimises_footsteps and self._opt_valid.any():
            self.footstep_fallbacks += int(self._opt_valid.sum())
            self._opt_valid[:] = False

    def _release_solutions(self, n: int) -> None:
        """Apply every pending solution whose latency has elapsed, in order."""
        while self._pending and self._pending[0].release_tick <= n:
            self._applied = self._pending.popleft()
            if self.optimises_footsteps:
                self._take_optimised_footholds(self._applied)

    def _take_optimised_footholds(self, applied: _Pending) -> None:
        """Keep the solve's next touchdowns of the swing feet, if reachable (else the heuristic)."""
        swing = ~applied.contacts[0]
        footholds = applied.solution.footholds[0, :, :2]  # swing feet: their next touchdown, h at the solve
        # When each swing foot lands, and where the reference puts its shoulder then.
        lands = applied.contacts.argmax(axis=0) * self.config.mpc.dt
        shoulders = self.planner.shoulders_at(lands, applied.v_ref)
        reachable = np.isfinite(footholds).all(axis=1)
        reachable &= np.linalg.norm(np.nan_to_num(footholds) - shoulders, axis=1) <= self.reach_limit
        self.footstep_fallbacks += int((swing & ~reachable).sum())
        self._opt_valid = swing & reachable
        if self._opt_valid.any():
            moved = np.linalg.norm(footholds - applied.heuristic_xy, axis=1)[self._opt_valid]
            self.footstep_offset_sum += float(moved.sum())
            self.footstep_offset_count += int(moved.size)
        self._opt_targets_o = applied.odom_xy + np.nan_to_num(footholds) @ rot2(applied.yaw_ref).T
        self._opt_solve_tick = applied.solve_tick

    def _forces_now(self, n: int, contacts: np.ndarray) -> np.ndarray:
        """Forces (12,) in h for this tick: the node of the applied solution matching now (authors' code).

        If the contact row now is the one the applied solve predicted for this node, its forces;
        otherwise (or before the first solve) m g / n_contacts on each stance foot.
        """
        applied = self._applied
        if applied is not None:
            node = (n - applied.solve_tick) // self.config.mpc_every
            if node < applied.contacts.shape[0] and np.array_equal(applied.contacts[node], contacts):
                f = applied.solution.forces[node].reshape(N_LEGS, 3)
                rot = rot2(applied.yaw_ref - self.odom_yaw)
                out = f.copy()
                out[:, :2] = f[:, :2] @ rot.T
                return out.ravel()
        n_contacts = max(int(contacts.sum()), 1)
        fz = self.robot.mass * GRAVITY / n_contacts
        f = np.zeros((N_LEGS, 3))
        f[contacts, 2] = fz
        return f.ravel()

    def _feet_in_h(self, rot: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Desired feet (4, 3) position/velocity/acceleration in h from the swing state in o."""
        sw = self.swing
        pos = np.empty((N_LEGS, 3))
        vel = np.empty((N_LEGS, 3))
        acc = np.empty((N_LEGS, 3))
        pos[:, :2] = (sw.pos[:, :2] - self.odom_xy) @ rot
        pos[:, 2] = sw.pos[:, 2] - self.base_height_ref
        vel[:, :2] = sw.vel[:, :2] @ rot
        vel[:, 2] = sw.vel[:, 2]
        acc[:, :2] = sw.acc[:, :2] @ rot
        acc[:, 2] = sw.acc[:, 2]
        return pos, vel, acc

    # ------------------------------------------------------------------ reading the state
    @property
    def applied_solve_tick(self) -> int:
        """Tick of the applied solve, -1 before the first."""
        return -1 if self._applied is None else self._applied.solve_tick

    def counters(self) -> dict:
        """Return the solver statistics and the tick (``ControlStack.info()``)."""
        return {
            "tick_index": self.tick_index,
            "applied_solve_tick": self.applied_solve_tick,
            "mpc_status": self.last_mpc_status,
            "mpc_iterations": self.last_mpc_iterations,
            "mpc_solves": self.mpc_solves,
            "mpc_failures": self.mpc_failures,
            "mpc_solve_time": self.last_mpc_solve_time,
            "wbc_status": self.last_wbc_status,
            "wbc_iterations": self.last_wbc_iterations,
            "wbc_failures": self.wbc_failures,
            "commands_clipped": self.commands_clipped,
            "footstep_fallbacks": self.footstep_fallbacks,
            "footstep_offset_sum": self.footstep_offset_sum,
            "footstep_offset_count": self.footstep_offset_count,
        }

    def plan(self) -> CorePlan:
        """Return copies of the plan after the last tick."""
        applied = self._applied
        wbc = self.wbc_output

        def copy(a):
            return None if a is None else np.array(a, copy=True)

        return CorePlan(
            tick=self.tick_index,
            odom_xy=self.odom_xy.copy(),
            odom_yaw=float(self.odom_yaw),
            contacts=self.gait.contacts_now().copy(),
            heuristic_targets_o=self._heuristic_targets_o.copy(),
            opt_targets_o=self._opt_targets_o.copy(),
            opt_valid=self._opt_valid.copy(),
            feet_desired_o=self.swing.pos.copy(),
            forces_mpc_h=np.array(self.last_forces, copy=True),
            forces_wbc_h=None if wbc is None else wbc.f_qp.copy(),
            applied=None
            if applied is None
            else AppliedSolution(
                int(applied.solve_tick),
                applied.odom_xy.copy(),
                float(applied.yaw_ref),
                copy(applied.solution.states),
                copy(applied.solution.footholds),
                copy(applied.contacts),
            ),
        )

    def block_times(self) -> tuple[float, ...]:
        """Wall-clock seconds of estimator, planner_swing, mpc, ik, qp and total in the last tick."""
        return self._block_times

    def set_timing(self, on: bool) -> None:
        """Accepted for the tick cores' interface: the Python blocks are always timed (a small part of their work)."""

    def footstep_features(self, command: np.ndarray) -> FootstepFeatures:
        """Return what a footstep policy may observe before the next tick (estimates, plan, command)."""
        cfg = self.config
        n = self.tick_index
        table = self.gait.table
        n_rows = table.shape[0]
        row = self.gait.row
        if n > 0 and n % cfg.mpc_every == 0:
            row = (row + 1) % n_rows  # the next tick starts a new row
        time_in_row = (n % cfg.mpc_every) * cfg.tick
        ahead = table[(row + np.arange(2 * n_rows + 1)) % n_rows]
        starts = ahead[1:] & ~ahead[:-1]
        rows_to_land = np.where(starts.any(axis=0), starts.argmax(axis=0) + 1, 2 * n_rows)
        time_to_touchdown = rows_to_land * cfg.gait.dt - time_in_row
        v_ref = np.clip(np.asarray(command, dtype=float), -self._command_limits, self._command_limits)
        est = self.estimate if n > 0 else None
        if est is None:  # standing still at reset
            linvel, linvel_avg, rpy, angvel_h = np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3)
            height = self.base_height_ref
        else:
            linvel, linvel_avg, rpy = est.base_linvel_h.copy(), est.base_linvel_h_avg.copy(), est.base_rpy.copy()
            angvel_h = pin.rpy.rpyToMatrix(rpy[0], rpy[1], 0.0) @ est.base_angvel_b
            height = float(est.base_height)
        heuristic = self.planner.touchdown_targets(time_to_touchdown, linvel_avg, v_ref)
        feet_h = (self.swing.pos[:, :2] - self.odom_xy) @ rot2(self.odom_yaw)
        return FootstepFeatures(
            base_linvel_h=linvel,
            base_linvel_h_avg=linvel_avg,
            base_rpy=rpy,
            base_angvel_h=angvel_h,
            base_height=height,
            command=v_ref,
            gait_phase=float(((row + time_in_row / cfg.gait.dt) / n_rows) % 1.0),
            contacts_ahead=ahead[:n_rows].copy(),
            time_to_touchdown=time_to_touchdown,
            heuristic_h=heuristic,
            feet_h=feet_h,
        )
