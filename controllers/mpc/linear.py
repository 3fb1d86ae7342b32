"""The linear centroidal MPC (paper §IV, eq. 12, 16, 18-20) as one sparse QP solved by OSQP.

Decision variables z (24 N) = [x_1 .. x_N (12 each), f_0 .. f_{N-1} (12 each)]; with the
paper's horizon N = 24 that is 576 variables. Constraint rows, node-major in three blocks:

- dynamics (12 N): eq. 16 in its velocity form (below), with x_0 = ``problem.x0`` moved to
  the bounds of node 0;
- normal force (4 N), one row per foot: fz in [fz_min, fz_max] in stance, [0, fz_max] in swing;
- friction pyramid (16 N), |fx| <= mu fz and |fy| <= mu fz (4 rows per foot, eq. 20 as hard
  constraints), kept for swing feet too.

Swing feet: their columns of B_k are zero, exactly as ``centroidal_step`` masks them, so their
forces cannot act on the state; their only other terms are the regularisation toward 0 and the
rows above, whose optimum is f = 0. The solution returns them as exact zeros.

Conventions of the linear variant (eq. 12: lever arms r_i* - p*). Node k (k = 0..N-1) moves
x_k to x_{k+1}; its *reference state* is the state the node starts from on the reference
trajectory: ``x0`` for node 0, ``x_ref[k - 1]`` for k >= 1. The lever arms of node k start
from the position of that reference state and the world inertia of node k is the body
inertia turned by its yaw. Node 0 thus uses the measured position and yaw, which in the
stack's horizontal frame h are the origin and 0. :meth:`LinearMPC.node_references` returns
both, and :func:`controllers.mpc.base.centroidal_step` with them reproduces the QP's rows.

Eq. 16 is x_{k+1} = A x_k + B_k f_k + c with A of eq. 16b. The rows hold the same equations
multiplied by A^-1 (an invertible row operation, so the feasible set and the optimum are
unchanged): p_{k+1} - dt v_{k+1} - p_k = 0, rpy_{k+1} - dt w_{k+1} - rpy_k = 0, v_{k+1} - v_k
- dt/m sum f = -dt g e_z, w_{k+1} - w_k - dt I_k^-1 sum [r_i* - p*_k]x f_i = 0. Only the
velocity rows then touch the forces (12 entries per foot instead of 24 in B_k = A B_v,k): half
the force entries, a smaller KKT factor and a faster solve.
:meth:`LinearMPC.dynamics_matrices` returns the explicit (A, B_k, c) of eq. 16.

The sparsity pattern is the same for every contact pattern (every B entry and every pyramid
row are always present, swing columns hold zeros), so each solve only writes new numbers into
preallocated arrays and calls ``OSQP.update`` (never ``setup`` again).

Accuracy at the paper's tolerances (eps 1e-4): the cost is badly conditioned (force weight
5e-5 against state weights up to 10), so OSQP stops within ~0.15 N (median; p95 ~0.5 N) of the
exact first-node net force on a trot. Directions the cost barely sees, such as how the load is
split between the two diagonals when four feet stand, converge slowly (up to ~1 N per foot);
the net wrench does not. ``scripts/bench_mpc.py --accuracy`` measures this.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

import numpy as np
import osqp
import scipy.sparse as sp

from controllers.config import GRAVITY, N_LEGS, MPCConfig
from controllers.geometry import friction_pyramid, rot_z, skew
from controllers.mpc.base import (
    FORCE_DIM,
    STATE_DIM,
    X_ANGVEL,
    X_LINVEL,
    X_POS,
    X_RPY,
    CentroidalBody,
    MPCProblem,
    MPCSolution,
    check_body,
    check_problem_shapes,
    failed_solution,
    problem_is_finite,
)

logger = logging.getLogger(__name__)

N_PYRAMID_ROWS = len(friction_pyramid(1.0))  # per foot: +fx, -fx, +fy, -fy against mu fz
# Force entries of the velocity-form rows per foot and node: linear velocity (3, diagonal),
# then angular velocity (3x3, row-major).
_B_ENTRIES_PER_FOOT = 12

# Solver settings that are not numbers of the paper (OSQP's own knobs; the tolerances and the
# iteration limit come from MPCConfig). Chosen with scripts/bench_mpc.py on a 0.5 m/s trot,
# comparing against a 1e-9-accurate solution of the same problems.
DEFAULT_OSQP_SETTINGS: Mapping[str, Any] = MappingProxyType(
    {
        "verbose": False,
        "polishing": False,  # a second factorisation per solve; the MPC needs no active-set accuracy
        "warm_starting": True,
        # Terminate on primal and dual residuals only, as OSQP 0.6 (the authors' era) did; the
        # duality-gap test of OSQP 1.x costs ~1.5x the iterations for the same tolerances.
        "check_dualgap": False,
        "check_termination": 5,  # iterations between checks (default 25 wastes up to 24)
        # Ruiz passes. OSQP recomputes the scaling at every matrix update, i.e. every solve:
        # 5 are as accurate as the default 10 (first-node force error p95 0.49 N vs 0.47 N) and
        # cheaper; 1 pass lets that error grow to 2.2 N (scripts/bench_mpc.py --accuracy
        # --osqp scaling=10 measures both).
        "scaling": 5,
        # adaptive_rho stays on (OSQP's default): without it a solve takes ~2600 iterations.
    }
)

# OSQP statuses whose solution is applied. "solved inaccurate" is accepted: it means the
# iterate met OSQP's relaxed tolerances, which is still far closer to the current optimum than
# the previous, 20 ms old solution the caller would otherwise keep. ``status`` tells them apart.
ACCEPTED_STATUSES = frozenset({int(osqp.SolverStatus.OSQP_SOLVED), int(osqp.SolverStatus.OSQP_SOLVED_INACCURATE)})


def _b_block_pattern() -> tuple[np.ndarray, np.ndarray]:
    """Return (rows, cols) (12,) of one foot's entries of B_v inside its (12, 3) column block."""
    diag = np.arange(3)
    full_r, full_c = np.divmod(np.arange(9), 3)  # row-major 3x3
    rows = np.concatenate([X_LINVEL.start + diag, X_ANGVEL.start + full_r])
    cols = np.concatenate([diag, full_c])
    return rows, cols


class LinearMPC:
    """Linear centroidal MPC (paper eq. 12) on a fixed-pattern OSQP workspace.

    Build once; call :meth:`solve` every MPC period. Warm-started from the previous solution
    shifted by one node; :meth:`reset` drops that warm start (e.g. at an episode reset).
    """

    optimises_footsteps = False  # the footholds are data (heuristic, eq. 11)
    reach_limit = math.inf
    backend = "python"  # the native backend's subclass solves the same QP in C++ (controllers.backend.make_mpc)

    def __init__(
        self,
        config: MPCConfig,
        mass: float,
        inertia_body: np.ndarray,
        *,
        solver_settings: Mapping[str, Any] | None = None,
    ) -> None:
        """Set up the QP of ``config`` for a body of ``mass`` kg and ``inertia_body`` (3, 3) kg m².

        ``inertia_body`` is about the CoM in the body frame; node k uses it turned by its
        reference yaw. ``solver_settings`` overrides OSQP settings (e.g. ``{"adaptive_rho":
        False}``) on top of :data:`DEFAULT_OSQP_SETTINGS` and the config's tolerances.
        """
        self._check_config(config)
        inertia_body = check_body(mass, inertia_body)

        self.config = config
        self.mass = float(mass)
        self.inertia_body = inertia_body  # a read-only copy
        self._inertia_body_inv = np.linalg.inv(inertia_body)
        n = self.horizon = config.horizon
        dt = config.dt

        # Index layout of z and of the constraint rows.
        self._n_states = n * STATE_DIM
        self._n_vars = self._n_states + n * FORCE_DIM
        self._row_fz = n * STATE_DIM
        self._row_pyr = self._row_fz + n * N_LEGS
        self._n_rows = self._row_pyr + n * N_LEGS * N_PYRAMID_ROWS
        state_col = np.arange(self._n_states).reshape(n, STATE_DIM)  # column of x_{k+1}
        force_col = self._n_states + np.arange(n * FORCE_DIM).reshape(n, N_LEGS, 3)

        # State transition A of eq. 16b and its inverse E (the velocity-form rows are
        # E x_{k+1} - x_k - B_v f_k = d, with B_k = A B_v and c = A d).
        self._a = np.eye(STATE_DIM)
        self._a[X_POS, X_LINVEL] = dt * np.eye(3)
        self._a[X_RPY, X_ANGVEL] = dt * np.eye(3)
        e_mat = np.eye(STATE_DIM)
        e_mat[X_POS, X_LINVEL] = -dt * np.eye(3)
        e_mat[X_RPY, X_ANGVEL] = -dt * np.eye(3)
        self._d = np.zeros(STATE_DIM)
        self._d[X_LINVEL.start + 2] = -dt * GRAVITY  # gravity, metres/second per node

        # Triplets of the constraint matrix: constant entries, then the B entries.
        rows: list[np.ndarray] = []
        cols: list[np.ndarray] = []
        vals: list[np.ndarray] = []
        dyn_row = np.arange(self._n_states).reshape(n, STATE_DIM)
        e_r, e_c = np.nonzero(e_mat)
        rows.append(dyn_row[:, e_r].ravel())  # + E x_{k+1}
        cols.append(state_col[:, e_c].ravel())
        vals.append(np.tile(e_mat[e_r, e_c], n))
        rows.append(dyn_row[1:].ravel())  # - x_k, k >= 1 (x_0 is data)
        cols.append(state_col[:-1].ravel())
        vals.append(-np.ones((n - 1) * STATE_DIM))
        rows.append(self._row_fz + np.arange(n * N_LEGS))  # fz of every foot
        cols.append(force_col[:, :, 2].ravel())
        vals.append(np.ones(n * N_LEGS))
        pyr_row = self._row_pyr + np.arange(n * N_LEGS * N_PYRAMID_ROWS).reshape(n, N_LEGS, N_PYRAMID_ROWS)
        pyramid = friction_pyramid(config.mu)
        pyr_r, pyr_c = np.nonzero(pyramid)  # per foot: ± fx or ± fy, and - mu fz, of each row
        rows.append(pyr_row[:, :, pyr_r].ravel())
        cols.append(force_col[:, :, pyr_c].ravel())
        vals.append(np.tile(pyramid[pyr_r, pyr_c], n * N_LEGS))
        n_const = sum(r.size for r in rows)
        self._b_rows_local, self._b_cols_local = _b_block_pattern()
        b_rows = dyn_row[:, None, self._b_rows_local]  # (n, 1, 12), same rows for every foot
        b_cols = force_col[:, :, self._b_cols_local]  # (n, 4, 12)
        b_rows = np.broadcast_to(b_rows, b_cols.shape)
        rows.append(b_rows.ravel())
        cols.append(b_cols.ravel())
        all_rows = np.concatenate(rows)
        all_cols = np.concatenate(cols)
        const_vals = np.concatenate(vals)

        # CSC layout by hand: entries sorted by column then row. ``order[j]`` is the triplet
        # stored at data index j, so ``data_index[t]`` is where triplet t lives in A.data.
        order = np.lexsort((all_rows, all_cols))
        data_index = np.empty_like(order)
        data_index[order] = np.arange(order.size)
        sorted_rows, sorted_cols = all_rows[order], all_cols[order]
        duplicate = (np.diff(sorted_rows) == 0) & (np.diff(sorted_cols) == 0)
        if np.any(duplicate):
            raise RuntimeError("internal error: duplicate entries in the MPC constraint matrix")
        indptr = np.zeros(self._n_vars + 1, dtype=np.int64)
        np.cumsum(np.bincount(all_cols, minlength=self._n_vars), out=indptr[1:])
        self._ax = np.zeros(order.size)
        self._ax[data_index[:n_const]] = const_vals
        self._b_data_index = data_index[n_const:].reshape(n, N_LEGS, _B_ENTRIES_PER_FOOT)

        # Cost (eq. 18, 19): sum_k sum_j w_j e_kj^2 + force_weight sum ||f - f_ref||^2,
        # i.e. 1/2 z^T P z + q^T z with P = 2 diag(w), q = -2 w z_ref (OSQP's 1/2 convention).
        self._state_weights = np.asarray(config.state_weights, dtype=float)
        p_diag = np.concatenate(
            [np.tile(2.0 * self._state_weights, n), np.full(n * FORCE_DIM, 2.0 * config.force_weight)]
        )
        p_mat = sp.csc_matrix(
            (p_diag, np.arange(self._n_vars), np.arange(self._n_vars + 1)),
            shape=(self._n_vars, self._n_vars),
        )

        # Bounds: dynamics rows l = u = d (+ x0 for node 0), pyramid rows (-inf, 0].
        self._inf = float(osqp.constant("OSQP_INFTY"))
        self._q = np.zeros(self._n_vars)
        self._l = np.zeros(self._n_rows)
        self._u = np.zeros(self._n_rows)
        self._l[: self._row_fz] = np.tile(self._d, n)
        self._u[: self._row_fz] = np.tile(self._d, n)
        self._l[self._row_pyr :] = -self._inf
        # Normal-force bounds indexed by contact status: [swing, stance]. A swing foot gets
        # [0, fz_max], not [0, 0]: its force is already cut off (zero column in the dynamics) and
        # its own sub-problem (regularised toward 0 inside the pyramid) has the optimum f = 0.
        # An equality row would flip OSQP's row type (and its rho vector) at every gait shift and
        # cost an extra KKT refactorisation per solve.
        self._fz_lower = np.array([0.0, config.fz_min])
        self._fz_upper = np.array([config.fz_max, config.fz_max])

        # A nominal problem (every foot in stance, zero lever arms) fills the B entries for setup.
        self._write_b(np.ones((n, N_LEGS), dtype=bool), np.zeros((n, N_LEGS, 3)), np.zeros((n, 3)), np.zeros(n))
        self._write_fz_bounds(np.ones((n, N_LEGS), dtype=bool))
        a_mat = sp.csc_matrix(
            (self._ax.copy(), sorted_rows.astype(np.int64), indptr), shape=(self._n_rows, self._n_vars)
        )
        settings = dict(DEFAULT_OSQP_SETTINGS)
        settings.update(eps_abs=config.eps_abs, eps_rel=config.eps_rel, max_iter=config.max_iter)
        if solver_settings:
            settings.update(solver_settings)
        # Kept to set the workspace up again at reset: OSQP adapts rho from solve to solve, so
        # only a fresh workspace makes a replayed episode bit-identical.
        self._setup_args = (p_mat, self._q.copy(), a_mat, self._l.copy(), self._u.copy(), settings)
        self._setup_solver()

        self._warm_x: np.ndarray | None = None
        self._warm_y: np.ndarray | None = None

    @classmethod
    def from_body(cls, config: MPCConfig, body: CentroidalBody, **options) -> LinearMPC:
        """Build for the mass and inertia of ``body`` (the linear model needs no more)."""
        return cls(config, body.mass, body.inertia, **options)

    # ----------------------------------------------------------------------------- public

    @property
    def n_variables(self) -> int:
        """Number of QP variables (24 N)."""
        return self._n_vars

    @property
    def n_constraints(self) -> int:
        """Number of QP constraint rows (32 N)."""
        return self._n_rows

    def qp_data(self) -> dict[str, Any]:
        """Return the QP as set up (CSC arrays of P and A, q, l, u, OSQP settings) and where each solve writes.

        What another implementation of :meth:`solve` needs to solve the same QP
        (the native backend's); copies, in the layout above.
        """
        p_mat, q, a_mat, lower, upper, settings = self._setup_args
        return {
            "horizon": self.horizon,
            "dt": float(self.config.dt),
            "mass": self.mass,
            "gravity": GRAVITY,
            "force_weight": float(self.config.force_weight),
            "inertia_body_inv": self._inertia_body_inv.copy(),
            "state_weights": self._state_weights.copy(),
            "d": self._d.copy(),
            "fz_lower": self._fz_lower.copy(),
            "fz_upper": self._fz_upper.copy(),
            "row_fz": self._row_fz,
            "row_pyr": self._row_pyr,
            "n_rows": self._n_rows,
            "n_states": self._n_states,
            "n_vars": self._n_vars,
            "p_indptr": p_mat.indptr.copy(),
            "p_indices": p_mat.indices.copy(),
            "p_data": p_mat.data.copy(),
            "a_indptr": a_mat.indptr.copy(),
            "a_indices": a_mat.indices.copy(),
            "a_data": a_mat.data.copy(),
            "q": q.copy(),
            "l": lower.copy(),
            "u": upper.copy(),
            "b_data_index": self._b_data_index.copy(),
            "settings": dict(settings),
        }

    def reset(self) -> None:
        """Drop the warm start and set the workspace up anew: the next solve is a cold start."""
        self._warm_x = None
        self._warm_y = None
        self._setup_solver()

    def _setup_solver(self) -> None:
        p_mat, q, a_mat, lower, upper, settings = self._setup_args
        self._solver = osqp.OSQP()
        self._solver.setup(p_mat, q, a_mat, lower, upper, **settings)

    def node_references(self, problem: MPCProblem) -> tuple[np.ndarray, np.ndarray]:
        """Return the lever-arm origins (N, 3) metres and inertia yaws (N,) radians of the nodes.

        Node k uses the reference state it starts from: ``x0`` for k = 0, ``x_ref[k - 1]``
        otherwise (paper eq. 12: lever arms r_i* - p*).
        """
        self._check_problem(problem)
        return self._node_references(np.asarray(problem.x0, float), np.asarray(problem.x_ref, float))

    def dynamics_matrices(self, problem: MPCProblem) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return (A (12, 12), B (N, 12, 12), c (12,)) with x_{k+1} = A x_k + B[k] f_k + c.

        These are the numbers the QP's dynamics rows hold for ``problem`` (eq. 16); the
        columns of swing feet are zero, as in ``centroidal_step``.
        """
        self._check_problem(problem)
        contacts = np.asarray(problem.contacts, dtype=bool)
        origins, yaws = self._node_references(np.asarray(problem.x0, float), np.asarray(problem.x_ref, float))
        values = self._b_values(contacts, np.asarray(problem.footholds, float), origins, yaws)
        b_v = np.zeros((self.horizon, STATE_DIM, N_LEGS, 3))
        b_v[:, self._b_rows_local, :, self._b_cols_local] = np.moveaxis(values, 2, 0)
        b = self._a @ b_v.reshape(self.horizon, STATE_DIM, FORCE_DIM)
        return self._a.copy(), b, self._a @ self._d

    def solve(self, problem: MPCProblem) -> MPCSolution:
        """Solve ``problem``; never raises on a solver failure (then ``success`` is False).

        ``solve_time`` is the wall clock of this whole call (data update + OSQP). On a failure
        the returned arrays hold OSQP's last iterate (NaN if it has none) and must not be
        applied: the caller keeps its previous solution (as the stack does). Raises
        ``ValueError`` only for malformed or non-finite input.
        """
        start = time.perf_counter()
        self._check_problem(problem)
        n = self.horizon
        x0 = np.asarray(problem.x0, dtype=float)
        x_ref = np.asarray(problem.x_ref, dtype=float)
        contacts = np.asarray(problem.contacts, dtype=bool)
        footholds = np.asarray(problem.footholds, dtype=float)

        origins, yaws = self._node_references(x0, x_ref)
        self._write_b(contacts, footholds, origins, yaws)
        self._write_fz_bounds(contacts)
        dyn0 = x0 + self._d
        self._l[:STATE_DIM] = dyn0
        self._u[:STATE_DIM] = dyn0
        self._q[: self._n_states] = -2.0 * (x_ref * self._state_weights).ravel()
        n_contacts = contacts.sum(axis=1)
        fz_ref = np.where(n_contacts > 0, self.mass * GRAVITY / np.maximum(n_contacts, 1), 0.0)
        q_force = np.zeros((n, N_LEGS, 3))
        q_force[:, :, 2] = -2.0 * self.config.force_weight * fz_ref[:, None] * contacts
        self._q[self._n_states :] = q_force.ravel()

        warm_x, warm_y = self._shifted_warm_start()
        try:
            self._solver.update(q=self._q, l=self._l, u=self._u, Ax=self._ax)
            self._solver.warm_start(x=warm_x, y=warm_y)
            result = self._solver.solve(raise_error=False)
        except osqp.OSQPException as err:
            self.reset()
            logger.debug("OSQP raised %r", err)
            return self._failed(problem, f"osqp error {err.args}", 0, start)

        status_val = int(result.info.status_val)
        if status_val == osqp.SolverStatus.OSQP_SIGINT:  # OSQP caught Ctrl-C: hand it on
            raise KeyboardInterrupt
        status = str(result.info.status)
        iterations = int(result.info.iter)
        z = np.array(result.x, dtype=float, copy=True)
        if z.shape != (self._n_vars,) or not np.all(np.isfinite(z)):
            self.reset()
            logger.debug("OSQP returned no finite iterate (status %s)", status)
            return self._failed(problem, status, iterations, start)
        success = status_val in ACCEPTED_STATUSES
        if not success:
            logger.debug("OSQP status %s after %d iterations", status, iterations)
        # The last iterate is the best guess for the next solve even after a failure.
        self._warm_x = z
        self._warm_y = np.array(result.y, dtype=float, copy=True)

        states = z[: self._n_states].reshape(n, STATE_DIM)
        forces = z[self._n_states :].reshape(n, N_LEGS, 3) * contacts[:, :, None]  # swing: exactly 0
        return MPCSolution(
            forces=forces.reshape(n, FORCE_DIM),
            states=states.copy(),
            footholds=footholds.copy(),
            success=success,
            status=status,
            iterations=iterations,
            solve_time=time.perf_counter() - start,
        )

    # ---------------------------------------------------------------------------- private

    @staticmethod
    def _check_config(config: MPCConfig) -> None:
        if config.horizon < 1:
            raise ValueError(f"horizon must be >= 1 node, got {config.horizon}")
        if config.dt <= 0.0:
            raise ValueError(f"dt must be positive seconds, got {config.dt}")
        if len(config.state_weights) != STATE_DIM:
            raise ValueError(f"state_weights must have {STATE_DIM} entries, got {len(config.state_weights)}")
        if min(config.state_weights) < 0.0 or config.force_weight < 0.0:
            raise ValueError(
                f"weights must be >= 0, got state_weights={config.state_weights}, force_weight={config.force_weight}"
            )
        if config.mu <= 0.0:
            raise ValueError(f"mu must be positive, got {config.mu}")
        if not 0.0 <= config.fz_min <= config.fz_max:
            raise ValueError(
                f"force bounds must satisfy 0 <= fz_min <= fz_max, got fz_min={config.fz_min}, fz_max={config.fz_max}"
            )

    def _check_problem(self, problem: MPCProblem) -> None:
        check_problem_shapes(problem, self.horizon)
        if not problem_is_finite(problem):
            for name in ("x0", "x_ref", "footholds"):
                bad = int(np.size(getattr(problem, name)) - np.isfinite(getattr(problem, name)).sum())
                if bad:
                    raise ValueError(f"MPCProblem.{name}: expected finite values, got {bad} NaN or inf entries")

    @staticmethod
    def _node_references(x0: np.ndarray, x_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        start = np.vstack([x0[None, :], x_ref[:-1]])  # reference state each node starts from
        return start[:, X_POS].copy(), start[:, X_RPY.start + 2].copy()

    def _b_values(
        self, contacts: np.ndarray, footholds: np.ndarray, origins: np.ndarray, yaws: np.ndarray
    ) -> np.ndarray:
        """Return the B_v entries (N, 4, 12) in the order of :func:`_b_block_pattern`."""
        dt, m = self.config.dt, self.mass
        rot = rot_z(yaws)
        inertia_inv_world = rot @ self._inertia_body_inv @ rot.transpose(0, 2, 1)  # (N, 3, 3)
        lever = skew(footholds - origins[:, None, :])  # (N, 4, 3, 3)
        ang = np.einsum("kab,kibc->kiac", inertia_inv_world, lever).reshape(*contacts.shape, 9)
        mask = contacts[:, :, None].astype(float)
        values = np.empty((*contacts.shape, _B_ENTRIES_PER_FOOT))
        values[:, :, 0:3] = dt / m * mask
        values[:, :, 3:12] = dt * ang * mask
        return values

    def _write_b(self, contacts: np.ndarray, footholds: np.ndarray, origins: np.ndarray, yaws: np.ndarray) -> None:
        self._ax[self._b_data_index] = -self._b_values(contacts, footholds, origins, yaws)

    def _write_fz_bounds(self, contacts: np.ndarray) -> None:
        stance = contacts.astype(np.intp).ravel()
        self._l[self._row_fz : self._row_pyr] = self._fz_lower[stance]
        self._u[self._row_fz : self._row_pyr] = self._fz_upper[stance]

    def _shifted_warm_start(self) -> tuple[np.ndarray, np.ndarray]:
        """Return the previous (x, y) shifted by one node (last node copied), or zeros."""
        if self._warm_x is None or self._warm_y is None:
            return np.zeros(self._n_vars), np.zeros(self._n_rows)
        x = np.empty_like(self._warm_x)
        y = np.empty_like(self._warm_y)
        blocks_x = ((0, self._n_states), (self._n_states, self._n_vars))
        blocks_y = ((0, self._row_fz), (self._row_fz, self._row_pyr), (self._row_pyr, self._n_rows))
        for src, dst, blocks in ((self._warm_x, x, blocks_x), (self._warm_y, y, blocks_y)):
            for lo, hi in blocks:
                per_node = src[lo:hi].reshape(self.horizon, -1)
                out = dst[lo:hi].reshape(self.horizon, -1)
                out[:-1] = per_node[1:]
                out[-1] = per_node[-1]
        return x, y

    def _failed(self, problem: MPCProblem, status: str, iterations: int, start: float) -> MPCSolution:
        return failed_solution(problem, self.horizon, status, iterations, time.perf_counter() - start)
