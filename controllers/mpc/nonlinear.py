"""The nonlinear centroidal MPC (paper §IV, eq. 13, 15-20): lever arms from the predicted CoM.

Same problem as the linear variant (state, costs, weights, output) except that the torque of
node k is Σ (r_i* - p_k) × f_i with p_k the CoM the solver predicts, not the reference one, so
the dynamics are bilinear in state and forces and the friction cone and force bounds become
squared barriers (eq. 20). Solved by DDP, at most 10 iterations, warm-started from the previous
solution shifted by one node (the authors' code; paper §V-A: Crocoddyl). Models:
:mod:`controllers.mpc.action_models`; problem: :mod:`controllers.mpc.ocp`; solver: :mod:`controllers.mpc.ddp`.
"""

from __future__ import annotations

import logging
import math
import time
import warnings

import numpy as np

from controllers import backend as backends
from controllers.config import GRAVITY, N_LEGS, MPCConfig
from controllers.mpc.action_models import YAW
from controllers.mpc.base import (
    FORCE_DIM,
    STATE_DIM,
    CentroidalBody,
    MPCProblem,
    MPCSolution,
    check_body,
    check_problem_shapes,
    failed_solution,
    problem_is_finite,
)
from controllers.mpc.crocoddyl_models import solve_with_crocoddyl
from controllers.mpc.ddp import BatchedDDP, DDPResult
from controllers.mpc.ddp_config import NonlinearMPCConfig
from controllers.mpc.ocp import CentroidalOCP, build_ocp

logger = logging.getLogger(__name__)

__all__ = ["NonlinearMPC", "NonlinearMPCConfig"]

SOLVERS = ("numpy", "crocoddyl", "native")  # BatchedDDP, crocoddyl's SolverDDP on Python models, BatchedDDP in C++
# Statuses after which the solution is not applied.
FAILED_STATUSES = frozenset({"non-finite input", "non-finite initial guess", "regularisation limit"})


class NonlinearMPC:
    """Nonlinear centroidal MPC (paper eq. 13) solved by DDP.

    Build once; call :meth:`solve` every MPC period. ``solver`` is "numpy"
    (:class:`~controllers.mpc.ddp.BatchedDDP`, crocoddyl's algorithm batched in numpy, the
    reference), "native" (the same BatchedDDP in C++, built by :func:`controllers.backend.make_ddp`:
    same iterates to rounding) or "crocoddyl" (``crocoddyl.SolverDDP`` on Python action models); all
    reach the same optimum (``scripts/bench_mpc_variants.py --solver numpy native crocoddyl``
    times them). ``None`` (the default): "native" when the extension is built, else "numpy";
    the environment variable ``SOLO_GYM_BACKEND=python`` picks "numpy" (see
    :func:`controllers.backend.resolve_backend`). ``backend`` is the old spelling of ``solver``
    (deprecated: a DeprecationWarning).
    ``iterations`` counts derivative evaluations + backward sweeps (each followed by a step).
    """

    backend = "python"  # the stack backend of the class; the native one's solves its period in C++
    optimises_footsteps = False  # the footholds are data (heuristic, eq. 11)
    reach_limit = math.inf

    def __init__(
        self,
        config: MPCConfig,
        mass: float,
        inertia_body: np.ndarray,
        *,
        solver_config: NonlinearMPCConfig | None = None,
        solver: str | None = None,
        frozen_com: bool = False,
        backend: str | None = None,
    ) -> None:
        """Set up for a body of ``mass`` kg and ``inertia_body`` (3, 3) kg m² (about the CoM, body frame).

        ``frozen_com`` (cross-checks only) starts the lever arms from the reference CoM (eq. 12):
        the linear variant's model, with the constraints as barriers.
        """
        if config.horizon < 2:
            raise ValueError(f"horizon must be >= 2 nodes, got {config.horizon}")
        if config.dt <= 0.0:
            raise ValueError(f"dt must be positive seconds, got {config.dt}")
        if len(config.state_weights) != STATE_DIM:
            raise ValueError(f"state_weights must have {STATE_DIM} entries, got {len(config.state_weights)}")
        inertia_body = check_body(mass, inertia_body)
        solver = renamed_solver(solver, backend, type(self).__name__)
        solver = default_solver() if solver is None else solver
        if solver not in SOLVERS:
            raise ValueError(f"unknown DDP solver {solver!r}; valid: {', '.join(SOLVERS)}")
        solver_config = self._default_solver_config() if solver_config is None else solver_config
        if solver_config.max_iter < 1:
            raise ValueError(f"max_iter must be >= 1, got {solver_config.max_iter}")
        self.config = config
        self.solver_config = solver_config
        self.mass = float(mass)
        self.inertia_body = inertia_body  # a read-only copy
        self._inertia_body_inv = np.linalg.inv(inertia_body)
        self.horizon = config.horizon
        self.solver = solver
        self.frozen_com = bool(frozen_com)
        self._ddp = BatchedDDP(solver_config) if solver != "native" else backends.make_ddp(solver_config)
        self._prev_forces: np.ndarray | None = None  # (N, 12) of the last successful solve
        self._prev_states: np.ndarray | None = None  # (N, 12) its predicted x_1..x_N
        self._solves = 0  # solve() calls so far: one per MPC period, the horizon moves one node each
        self._prev_solve = 0  # index of the solve that produced the warm start
        self.last_result: DDPResult | None = None  # raw solver output of the last solve (for diagnostics)

    @classmethod
    def from_body(cls, config: MPCConfig, body: CentroidalBody, **options) -> NonlinearMPC:
        """Build for the mass and inertia of ``body`` (the footholds come with each problem)."""
        return cls(config, body.mass, body.inertia, **options)

    # ----------------------------------------------------------------------------- public

    def reset(self) -> None:
        """Drop the warm start (e.g. at an episode reset)."""
        self._prev_forces = None
        self._prev_states = None
        self.last_result = None
        self._solves = 0
        self._prev_solve = 0

    def solve(self, problem: MPCProblem) -> MPCSolution:
        """Solve ``problem``; never raises on a solver failure (then ``success`` is False).

        Raises ``ValueError`` for malformed input (wrong shapes). Non-finite input is a failure
        (``success`` False, status "non-finite input"). On a failure the arrays are NaN and must
        not be applied: the caller keeps its previous solution (as the stack does); the warm start is kept.
        Statuses: "converged", "iteration limit" (``max_iter`` reached) and "line search failed"
        are successes (a dynamically consistent trajectory, its cost not above the warm start's);
        "non-finite input", "non-finite initial guess", "regularisation limit" and "non-finite
        result" are failures. ``solve_time`` is the wall clock of the whole call.
        """
        start = time.perf_counter()
        self._check_problem(problem)
        self._solves += 1
        if not self._finite(problem):
            return self._failed(problem, "non-finite input", 0, start)
        ocp = self._build_ocp(problem)
        contacts = np.asarray(problem.contacts, dtype=bool)
        u_run = self._initial_forces(contacts)
        u_step = self._initial_steps(ocp, problem)
        xs_init = self._initial_states(ocp, problem, u_step)
        with np.errstate(all="ignore"):  # divergence is reported through the status, not warnings
            if self.solver != "crocoddyl":
                result = self._ddp.solve(ocp, u_run, u_step, xs_init)
            else:
                result = solve_with_crocoddyl(ocp, u_run, u_step, self.solver_config, xs_init)
        self.last_result = result
        stages = ocp.stages()
        after_run = np.array([s + 1 for s, (kind, _) in enumerate(stages) if kind == "run"])
        states = result.xs[after_run, :STATE_DIM]
        forces = (result.u_run.reshape(-1, N_LEGS, 3) * contacts[:, :, None]).reshape(-1, FORCE_DIM)
        finite = bool(np.all(np.isfinite(states)) and np.all(np.isfinite(forces)))
        if result.status in FAILED_STATUSES or not finite:
            logger.debug("DDP failed: %s after %d iterations", result.status, result.iterations)
            status = result.status if result.status in FAILED_STATUSES else "non-finite result"
            return self._failed(problem, status, result.iterations, start)
        footholds = self._solution_footholds(ocp, problem, result)
        self._prev_forces = forces.copy()
        self._prev_states = states.copy()
        self._prev_solve = self._solves
        self._remember(ocp, problem, result, footholds)
        return MPCSolution(
            forces=forces,
            states=states.copy(),
            footholds=footholds,
            success=True,
            status=result.status,
            iterations=result.iterations,
            solve_time=time.perf_counter() - start,
        )

    # ------------------------------------------------------------------- variant hooks

    @staticmethod
    def _default_solver_config() -> NonlinearMPCConfig:
        return NonlinearMPCConfig()

    def _build_ocp(self, problem: MPCProblem) -> CentroidalOCP:
        return build_ocp(
            problem,
            self.config,
            self.solver_config,
            self.mass,
            self._inertia_body_inv,
            frozen_com=self.frozen_com,
        )

    def _initial_steps(self, ocp: CentroidalOCP, problem: MPCProblem) -> list[np.ndarray]:
        return []

    def _solution_footholds(self, ocp: CentroidalOCP, problem: MPCProblem, result: DDPResult) -> np.ndarray:
        return np.asarray(problem.footholds, dtype=float).copy()

    def _remember(self, ocp: CentroidalOCP, problem: MPCProblem, result: DDPResult, footholds) -> None:
        """Keep what the next warm start needs beyond the forces."""

    # ---------------------------------------------------------------------------- private

    @property
    def _shift(self) -> int:
        """Nodes the horizon moved since the warm start was stored (1 unless solves failed)."""
        return self._solves - self._prev_solve

    def _initial_forces(self, contacts: np.ndarray) -> np.ndarray:
        """Return the previous forces shifted by one node (last copied), else m g / n_c per stance foot.

        A foot in stance whose shifted force is not a stance force (it was in swing in the
        previous solve) starts from the nominal force; swing feet start from 0.
        """
        n = self.horizon
        n_contacts = contacts.sum(axis=1)
        nominal = np.zeros((n, N_LEGS, 3))
        nominal[:, :, 2] = (self.mass * GRAVITY / np.maximum(n_contacts, 1))[:, None]
        forces = nominal
        shift = self._shift
        if self._prev_forces is not None and shift < n:
            prev = self._prev_forces.reshape(n, N_LEGS, 3)
            shifted = np.concatenate([prev[shift:], np.repeat(prev[-1:], shift, axis=0)])
            usable = shifted[:, :, 2] > 0.0
            forces = np.where(usable[:, :, None], shifted, nominal)
        return (forces * contacts[:, :, None]).reshape(n, FORCE_DIM)

    def _frame_shift(self, x0: np.ndarray) -> tuple[np.ndarray, float]:
        """Return (δxy (2,), δyaw) that carry the previous solution's frame to this problem's.

        Each problem is written in the frame of its solve instant (as the stack does), so last solve's
        prediction of the current state (its x_shift) and this x0 differ by the frame change
        (plus disturbances); the warm start is translated by that difference (rotation by the
        small δyaw of one period is neglected).
        """
        if self._prev_states is None or self._shift > self.horizon:
            return np.zeros(2), 0.0
        now = self._prev_states[self._shift - 1]
        return x0[0:2] - now[0:2], float(x0[YAW] - now[YAW])

    def _initial_base_states(self, problem: MPCProblem) -> np.ndarray:
        """Return the initial guess (N + 1, 12) of x_0..x_N: last solution shifted, else the reference."""
        n = self.horizon
        x0 = np.asarray(problem.x0, dtype=float)
        out = np.empty((n + 1, STATE_DIM))
        out[0] = x0
        shift = self._shift
        if self._prev_states is None or shift > n:
            out[1:] = np.asarray(problem.x_ref, dtype=float)
            return out
        d_xy, d_yaw = self._frame_shift(x0)
        idx = np.minimum(np.arange(n) + shift, n - 1)  # x_{k+shift} of the last solve for k = 1..N
        out[1:] = self._prev_states[idx]
        out[1:, 0:2] += d_xy
        out[1:, YAW] += d_yaw
        return out

    def _initial_states(self, ocp: CentroidalOCP, problem: MPCProblem, u_step: list[np.ndarray]) -> np.ndarray:
        """Return the states (S + 1, nx) entering each stage for the solver's (infeasible) initial guess."""
        return self._initial_base_states(problem)

    def _check_problem(self, problem: MPCProblem) -> None:
        check_problem_shapes(problem, self.horizon)

    @staticmethod
    def _finite(problem: MPCProblem) -> bool:
        return problem_is_finite(problem)

    def _failed(self, problem: MPCProblem, status: str, iterations: int, start: float) -> MPCSolution:
        return failed_solution(problem, self.horizon, status, iterations, time.perf_counter() - start)


def default_solver() -> str:
    """Return the DDP of ``solver=None``: "native" if built (and SOLO_GYM_BACKEND is not python), else "numpy"."""
    return backends.default_ddp_solver()


def default_backend() -> str:
    """Deprecated spelling of :func:`default_solver` (kept for one version)."""
    warnings.warn("default_backend() is deprecated: use default_solver()", DeprecationWarning, stacklevel=2)
    return default_solver()


BACKENDS = SOLVERS  # deprecated spelling of SOLVERS (kept for one version)


def renamed_solver(solver: str | None, backend: str | None, owner: str) -> str | None:
    """Return ``solver``, or ``backend`` (the old spelling, with a DeprecationWarning) when given.

    Raises ValueError when both are given and differ.
    """
    if backend is None:
        return solver
    warnings.warn(
        f"{owner}(backend={backend!r}) is deprecated: the DDP's keyword is solver= (solver={backend!r})",
        DeprecationWarning,
        stacklevel=3,
    )
    if solver is not None and solver != backend:
        raise ValueError(f"{owner}: solver={solver!r} and its old spelling backend={backend!r} disagree")
    return backend
