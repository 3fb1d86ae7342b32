"""Whole-body control: inverse kinematics (paper eq. 1-5) and the force QP (eq. 6-9).

One :meth:`WholeBodyController.compute` call per 1 ms control tick turns the MPC forces and
the feet trajectories into joint targets (q_des, v_des) for the motor-board PD and
feed-forward torques tau_ff.

Frames (paper §III-A). ``h`` is the horizontal frame: origin at the base, rotated from the
world by the yaw only (z up, gravity along -z). The IK runs on a pinocchio configuration with
the base at position (0, 0, 0) and orientation R(roll, pitch, 0) from the estimated attitude,
so pinocchio's world frame *is* h at this instant and the base position error is zero by
construction (paper §III-A). Pinocchio's velocity convention is kept: the base velocity in
v[0:6] is expressed in the base frame. Every Jacobian here is LOCAL_WORLD_ALIGNED, so task
velocities and contact forces are in h axes.

Tasks, stacked in this order into the 18 x 18 Jacobian J (eq. 1):

* base linear velocity (3 rows, h axes): target (vx_ref, vy_ref, 0), no position task;
* base orientation (3 rows, h axes): roll and pitch to 0 with the error log3(R_des R^T), yaw
  rate to wz_ref (the yaw error is 0: the base is placed at yaw 0 every tick);
* feet positions (4 x 3 rows, h): the targets of the caller.

Velocities and accelerations of the targets are those relative to the ground (the odometry
frame o, inertial), expressed in h axes: a stance foot has zero target velocity while its
target *position* in h moves backward as the base advances. The base target's acceleration
is wz_ref ẑ × (vx_ref, vy_ref, 0), the reference being constant in h over a tick.

The IK works on the *commanded* joint state (the previous q_des, v_des, kept here) with the
estimated base velocity (authors' code). Eq. 2 is a position-level step, q_cmd += J⁺(x_des - x),
so the tick length does not enter it; eq. 3 gives v_cmd = J⁺ ẋ_des and eq. 4-5 give
q̈_IK = J⁺(Kp (x_des - x) + Kd (ẋ_des - ẋ) + ẍ_des - J̇q̇). J⁺ is the damped pseudo-inverse
Jᵀ(J Jᵀ + λ I)⁻¹ (paper [21]). Dynamics terms (M, h = C + g, J̇q̇) are evaluated at that
commanded state before the eq. 2 update.

QP (eq. 6-8): variables
z = [δq̈_base (6), δf (12)], cost δq̈ᵀ Q1 δq̈ + δfᵀ Q2 δf, subject to

* the 6 underactuated rows of M (q̈_IK + [δq̈_base; 0]) + h = J_cᵀ (f0 + δf), with
  f0 = f_MPC + f_comp and J_c the stacked foot Jacobians of the stance feet (base rows of
  pinocchio are in the base frame, forces in h: the transpose of the LOCAL_WORLD_ALIGNED
  Jacobian maps one to the other);
* per stance foot on f = f0 + δf: |fx| ≤ μ fz, |fy| ≤ μ fz, 0 ≤ fz ≤ fz_max (5 rows, the
  pyramid K of eq. 7). Swing feet apply no force: their columns of J_c are zero and their
  pyramid has fz_max = 0 (so f = 0; the result is then set to exactly 0). The MPC forces of
  swing feet are ignored. (Leaving those rows free, with infinite bounds, made OSQP's
  iterations markedly slower during some gait phases; cause not pinned down.)

Compensation (eq. 9): f_comp = (J_c,uᵀ)⁺ (C_u + M_u q̈_IK,a), with J_c,u the base columns of
J_c (stance feet only), C_u the 6 underactuated rows of the Coriolis-centrifugal vector
*without gravity* (C = h - g: the MPC's centroidal model already carries the weight, paper
eq. 8 lists g and C separately) and M_u = M[base, joints] the coupling of the joint
accelerations q̈_IK,a into the base dynamics. (·)⁺ is the damped pseudo-inverse (with two
stance feet J_c,uᵀ has rank 5: the moment about the line through the feet cannot be made).

Feed-forward torques: the actuated rows of M q̈ + h - J_cᵀ f with the final q̈ = q̈_IK +
[δq̈_base; 0] and f = f0 + δf.

Solving. The equality-constrained optimum has a closed form (P is diagonal):
z = P⁻¹Aᵀ(A P⁻¹ Aᵀ)⁻¹ b, a 6 x 6 solve. When it satisfies every pyramid row it *is* the QP's
solution (the problem is convex and no inequality is active), so by default it is taken as is
(``qp_iterations`` = 0) and OSQP runs only when a pyramid row is violated. This saves the
OSQP update and solve on most ticks; ``WBCSolverSettings(closed_form_when_inactive=False)``
runs OSQP on every tick (``scripts/bench_wbc.py`` times both). The OSQP
workspace is set up once per episode (in :meth:`reset`) with a fixed sparsity pattern; each
solve only updates A's values and the bounds in place.

A failed QP never raises: δq̈_base = 0 and the forces are f0 clipped into the pyramid (zero
for swing feet), the OSQP iterate is cold-started, ``qp_success`` is False and
``n_qp_failures`` counts it. What has no fallback — the IK or compensation solve breaking down,
non-finite torques from finite inputs — raises :class:`~controllers.errors.ControllerError`.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import osqp
import pinocchio as pin
import scipy.sparse as sp
from scipy.linalg import lapack

from controllers.config import FORCE_DIM, N_JOINTS, N_LEGS, WBCConfig
from controllers.errors import ControllerError
from controllers.geometry import friction_pyramid
from controllers.robot import (
    Q_BASE_POS,
    Q_BASE_QUAT,
    Q_JOINTS,
    V_BASE,
    V_BASE_ANG,
    V_BASE_LIN,
    V_JOINTS,
    RobotModel,
)

logger = logging.getLogger(__name__)

_LWA = pin.LOCAL_WORLD_ALIGNED
NV = 6 + N_JOINTS  # pinocchio velocity dimension (free flyer + joints)

# Rows of the stacked task vector / Jacobian (eq. 1).
TASK_BASE_LIN = slice(0, 3)
TASK_BASE_ANG = slice(3, 6)
TASK_FEET = slice(6, 6 + FORCE_DIM)
N_TASKS = 6 + FORCE_DIM

# QP layout: variables z = [δq̈_base, δf], rows = [underactuated dynamics, pyramids].
QP_DQDD = slice(0, 6)
QP_DF = slice(6, 6 + FORCE_DIM)
QP_N_VAR = 6 + FORCE_DIM
CONE_ROWS_PER_FOOT = 5  # ±fx ≤ μ fz, ±fy ≤ μ fz, 0 ≤ fz ≤ fz_max
QP_ROWS_DYN = slice(0, 6)
QP_ROWS_CONE = slice(6, 6 + CONE_ROWS_PER_FOOT * N_LEGS)
QP_N_ROWS = 6 + CONE_ROWS_PER_FOOT * N_LEGS

_OSQP_INFTY = float(osqp.constant("OSQP_INFTY"))
_QP_OK = (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE)


@dataclass(frozen=True)
class WBCSolverSettings:
    """OSQP settings of the WBC QP (solver numbers, not the paper's; see scripts/bench_wbc.py)."""

    eps_abs: float = 1e-5
    eps_rel: float = 1e-5
    max_iter: int = 1000
    check_termination: int = 5  # iterations between convergence checks
    # Never 0: OSQP would then adapt rho on wall-clock timings, and iteration counts, hence
    # episodes, would differ from run to run.
    adaptive_rho_interval: int = 25
    rho: float = 0.1
    # Take the closed-form equality-constrained optimum when no pyramid row is violated.
    closed_form_when_inactive: bool = True
    cone_tolerance: float = 1e-9  # newtons: pyramid violation still counted as satisfied


class _ContactTables(NamedTuple):
    """Constant arrays of one contact pattern."""

    mask: np.ndarray  # (12,) 1.0 for the force components of stance feet
    cone_l: np.ndarray  # (20,) lower bounds of K f (fz_max = 0 for swing feet)
    cone_u: np.ndarray  # (20,) upper bounds of K f
    check_bound: np.ndarray  # (40,) bounds of [K; -K] f, tolerance included


class TaskKinematics(NamedTuple):
    """Task-space kinematics of one configuration (pinocchio's world = h)."""

    feet_pos: np.ndarray  # (4, 3) foot-sphere centres, metres
    jacobian: np.ndarray  # (18, 18) stacked task Jacobian, rows as TASK_*, columns = pinocchio v
    drift: np.ndarray  # (18,) J̇ v of the tasks, metres/second² and radians/second²


class WBCOutput(NamedTuple):
    """Result of one tick. Forces are in h, newtons, 3 per foot, leg order FL FR HL HR."""

    q_des: np.ndarray  # (12,) commanded joint positions for the PD, radians
    v_des: np.ndarray  # (12,) commanded joint velocities, radians/second
    tau_ff: np.ndarray  # (12,) feed-forward joint torques, newton-metres
    f_qp: np.ndarray  # (12,) final contact forces f_MPC + f_comp + δf (0 for swing feet)
    qddot: np.ndarray  # (18,) final accelerations q̈_IK + [δq̈_base; 0], pinocchio convention
    qp_success: bool  # OSQP solved (or "solved inaccurate"), or the closed form applied
    qp_status: str  # OSQP's status text ("solved" for the closed form)
    qp_iterations: int
    f_comp: np.ndarray  # (12,) compensation forces of eq. 9 (0 when switched off)
    delta_qddot_base: np.ndarray  # (6,) δq̈_base of the QP (base frame, m/s², rad/s²)
    delta_f: np.ndarray  # (12,) δf of the QP, newtons (0 for swing feet)
    ik_time: float  # seconds, wall clock: pinocchio terms + IK
    qp_time: float  # seconds, wall clock: compensation + QP + torques


def _validate_config(config: WBCConfig) -> None:
    checks = {
        "kp": config.kp >= 0.0,
        "kd": config.kd >= 0.0,
        "damping": config.damping > 0.0,
        "q1": config.q1 > 0.0,
        "q2": config.q2 > 0.0,
        "mu": config.mu >= 0.0,
        "fz_max": config.fz_max > 0.0,
    }
    bad = [name for name, ok in checks.items() if not ok]
    if bad:
        raise ValueError(
            f"WBCConfig fields {bad} out of range: need kp, kd, mu >= 0 and damping, q1, q2, fz_max > 0; got {config}"
        )


def _as_array(name: str, value, shape: tuple[int, ...]) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {arr.shape}")
    return arr


def _raise_non_finite(inputs: dict[str, np.ndarray]) -> None:
    """Raise for a non-finite IK right-hand side: ValueError naming a non-finite input, else ControllerError."""
    for name, value in inputs.items():
        if not np.isfinite(value).all():
            raise ValueError(f"non-finite input to WholeBodyController.compute: {name} = {value.tolist()}")
    raise ControllerError(
        "WBC: the IK right-hand side is not finite for finite inputs (the pinocchio terms overflowed)"
    )


def _pyramid(mu: float) -> np.ndarray:
    """Return the (5, 3) rows of one foot's pyramid: ±fx - μ fz ≤ 0, ±fy - μ fz ≤ 0, fz."""
    return np.vstack([friction_pyramid(mu), [[0.0, 0.0, 1.0]]])


def _spd_solve(a: np.ndarray, b: np.ndarray, what: str) -> np.ndarray:
    """Solve a x = b for a symmetric positive-definite (LAPACK potrf/potrs); a is overwritten.

    Raises ControllerError if ``a`` is not positive definite: the damping makes it so for finite
    data, so a failure means a numerical breakdown, and there is no fallback for ``what``.
    """
    # a.T is the same matrix in Fortran order: LAPACK then takes it without a copy.
    _, x, info = lapack.dposv(a.T, b, overwrite_a=1)
    if info != 0:
        raise ControllerError(f"WBC {what}: Cholesky solve failed (LAPACK dposv info={info}), matrix not finite")
    return x


class WholeBodyController:
    """IK + QP whole-body controller of Solo-12 (paper §III); stateful across the ticks of an episode.

    Holds the commanded joint state (q_cmd, v_cmd) that the IK integrates, and one OSQP
    workspace (per episode) whose data are updated in place whenever OSQP runs.
    """

    def __init__(
        self,
        robot: RobotModel,
        config: WBCConfig | None = None,
        solver: WBCSolverSettings | None = None,
    ) -> None:
        self.robot = robot
        self.config = config or WBCConfig()
        self.solver_settings = solver or WBCSolverSettings()
        _validate_config(self.config)
        self._model = robot.model
        self._data = self._model.createData()
        self._data_gravity = self._model.createData()
        self._foot_ids = tuple(robot.foot_frame_ids)
        cfg = self.config

        # IK configuration: base at the origin, joints = the commanded state.
        self._q = np.array(robot.q_init, dtype=float)
        self._v = np.zeros(NV)
        # Task buffers.
        self._J = np.zeros((N_TASKS, NV))
        self._Jc = self._J[TASK_FEET]  # (12, 18) view: stacked foot Jacobians
        self._drift = np.zeros(N_TASKS)
        self._feet_pos = np.zeros((N_LEGS, 3))
        self._err = np.zeros(N_TASKS)  # x_des - x
        self._xd_des = np.zeros(N_TASKS)
        self._xdd_des = np.zeros(N_TASKS)
        self._rhs = np.zeros((N_TASKS, 3), order="F")  # [eq. 2 | eq. 3 | eq. 4] right-hand sides
        self._damp_tasks = cfg.damping * np.eye(N_TASKS)
        self._damp_base = cfg.damping * np.eye(6)
        self._rot = np.eye(3)

        # QP constant data.
        self._cone = np.kron(np.eye(N_LEGS), _pyramid(cfg.mu))  # (20, 12)
        cone_l = np.tile([-_OSQP_INFTY] * 4 + [0.0], N_LEGS)
        cone_u = np.tile([0.0] * 4 + [cfg.fz_max], N_LEGS)
        self._cone_l, self._cone_u = cone_l, cone_u
        self._cone_check = np.r_[self._cone, -self._cone]  # (40, 12)
        self._l = np.zeros(QP_N_ROWS)
        self._u = np.zeros(QP_N_ROWS)
        self._a_dyn = np.zeros((6, QP_N_VAR))  # underactuated rows [Y, -J_c,uᵀ]
        self._contact_tables: dict[bytes, _ContactTables] = {}
        self._build_qp_pattern()
        self._solver: osqp.OSQP | None = None
        self.n_qp_failures = 0
        self.reset(np.asarray(robot.q_init[Q_JOINTS]))

    # ------------------------------------------------------------------ set-up
    def _build_qp_pattern(self) -> None:
        """Fix the CSC sparsity of A and the positions of its changing entries."""
        pattern = np.zeros((QP_N_ROWS, QP_N_VAR), dtype=bool)
        pattern[QP_ROWS_DYN, :] = True
        pattern[QP_ROWS_CONE, QP_DF] = self._cone != 0.0
        cols, rows = np.nonzero(pattern.T)  # entries sorted by column, then row: CSC order
        indptr = np.searchsorted(cols, np.arange(QP_N_VAR + 1))
        self._a_indices = rows.astype(np.int64)
        self._a_indptr = indptr.astype(np.int64)
        position = np.full((QP_N_ROWS, QP_N_VAR), -1, dtype=np.int64)
        position[rows, cols] = np.arange(rows.size)
        self._a_dyn_pos = position[QP_ROWS_DYN, :].copy()  # (6, 18) positions in A.data
        self._ax = np.zeros(rows.size)
        cone_rows, cone_cols = np.nonzero(pattern[QP_ROWS_CONE, QP_DF])
        self._ax[position[cone_rows + QP_ROWS_CONE.start, cone_cols + QP_DF.start]] = self._cone[cone_rows, cone_cols]
        cfg = self.config
        self._p = sp.diags(np.r_[np.full(6, cfg.q1), np.full(FORCE_DIM, cfg.q2)]).tocsc()

    def _setup_solver(self) -> None:
        """Create the OSQP workspace (once per episode; solves only update its data)."""
        a = sp.csc_matrix((self._ax.copy(), self._a_indices, self._a_indptr), shape=(QP_N_ROWS, QP_N_VAR))
        # A placeholder problem with a non-singular base block; the first tick overwrites it.
        a.data[self._a_dyn_pos[:, :6].ravel()] = np.eye(6).ravel()
        lower = np.r_[np.zeros(6), self._cone_l]
        upper = np.r_[np.zeros(6), self._cone_u]
        s = self.solver_settings
        solver = osqp.OSQP()
        solver.setup(
            self._p,
            np.zeros(QP_N_VAR),
            a,
            lower,
            upper,
            eps_abs=s.eps_abs,
            eps_rel=s.eps_rel,
            max_iter=s.max_iter,
            check_termination=s.check_termination,
            adaptive_rho_interval=s.adaptive_rho_interval,
            rho=s.rho,
            polishing=False,
            warm_starting=True,
            verbose=False,
        )
        self._solver = solver

    def reset(self, q_joints: np.ndarray) -> None:
        """Start an episode: q_cmd = q_joints (12,) radians, v_cmd = 0, a fresh QP workspace."""
        q_joints = _as_array("q_joints", q_joints, (N_JOINTS,))
        if not np.isfinite(q_joints).all():
            raise ValueError(f"q_joints must be finite, got {q_joints}")
        self._q[Q_BASE_POS] = 0.0
        self._q[Q_BASE_QUAT] = (0.0, 0.0, 0.0, 1.0)
        self._q[Q_JOINTS] = q_joints
        self._v[:] = 0.0
        self._setup_solver()

    @property
    def q_cmd(self) -> np.ndarray:
        """Commanded joint positions (12,), radians (a copy)."""
        return self._q[Q_JOINTS].copy()

    @property
    def v_cmd(self) -> np.ndarray:
        """Commanded joint velocities (12,), radians/second (a copy)."""
        return self._v[V_JOINTS].copy()

    # ------------------------------------------------------------------ kinematics
    def _set_base(self, roll: float, pitch: float) -> None:
        """Put the IK base at the origin with orientation R(roll, pitch, 0) = R_y(pitch) R_x(roll)."""
        cr, sr = math.cos(roll), math.sin(roll)
        cp, sp_ = math.cos(pitch), math.sin(pitch)
        self._rot[:] = ((cp, sp_ * sr, sp_ * cr), (0.0, cr, -sr), (-sp_, cp * sr, cp * cr))
        chr_, shr = math.cos(0.5 * roll), math.sin(0.5 * roll)
        chp, shp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
        self._q[Q_BASE_QUAT] = (chp * shr, shp * chr_, -shp * shr, chp * chr_)  # xyzw

    def _update_terms(self) -> None:
        """Run pinocchio at (self._q, self._v): M, h, task Jacobian, drift J̇v, feet positions."""
        model, data = self._model, self._data
        # crba + nonLinearEffects + computeJointJacobians + forwardKinematics(q, v, a=0).
        pin.computeAllTerms(model, data, self._q, self._v)
        rot, jac, drift = self._rot, self._J, self._drift
        jac[TASK_BASE_LIN, V_BASE_LIN] = rot
        jac[TASK_BASE_ANG, V_BASE_ANG] = rot
        # d/dt (R v_b) = R (ω_b × v_b) at zero base acceleration; d/dt (R ω_b) = R ω̇_b: no drift.
        vx, vy, vz, wx, wy, wz = self._v[V_BASE].tolist()
        drift[TASK_BASE_LIN] = rot.dot((wy * vz - wz * vy, wz * vx - wx * vz, wx * vy - wy * vx))
        for i, fid in enumerate(self._foot_ids):
            rows = slice(6 + 3 * i, 9 + 3 * i)
            # getFrameJacobian also refreshes data.oMf[fid].
            jac[rows] = pin.getFrameJacobian(model, data, fid, _LWA)[:3]
            self._feet_pos[i] = data.oMf[fid].translation
            drift[rows] = pin.getFrameClassicalAcceleration(model, data, fid, _LWA).linear

    def task_kinematics(self, q: np.ndarray, v: np.ndarray) -> TaskKinematics:
        """Return feet positions, task Jacobian and drift at pinocchio state q (19,), v (18,).

        Runs the code of :meth:`compute`; the rows are the task quantities in h when q has the
        base at the origin with zero yaw. The commanded state is left unchanged.
        """
        q = _as_array("q", q, (self._model.nq,))
        v = _as_array("v", v, (NV,))
        saved_q, saved_v = self._q.copy(), self._v.copy()
        try:
            self._q[:] = q
            self._v[:] = v
            self._rot[:] = pin.Quaternion(q[Q_BASE_QUAT]).normalized().toRotationMatrix()
            self._update_terms()
            return TaskKinematics(self._feet_pos.copy(), self._J.copy(), self._drift.copy())
        finally:
            self._q[:] = saved_q
            self._v[:] = saved_v

    def _tables(self, contacts: np.ndarray) -> _ContactTables:
        """Return the constant arrays of one contact pattern (built once per pattern)."""
        key = contacts.tobytes()
        tables = self._contact_tables.get(key)
        if tables is None:
            mask = np.repeat(contacts.astype(float), 3)
            cone_l = self._cone_l.copy()
            cone_u = self._cone_u.copy()
            cone_u[CONE_ROWS_PER_FOOT - 1 :: CONE_ROWS_PER_FOOT] *= contacts  # fz ≤ 0 when swinging
            # Pyramid test as one product: [K; -K] f <= [u; -l].
            check_bound = np.r_[cone_u, -cone_l] + self.solver_settings.cone_tolerance
            for arr in (mask, cone_l, cone_u, check_bound):
                arr.setflags(write=False)
            tables = self._contact_tables[key] = _ContactTables(mask, cone_l, cone_u, check_bound)
        return tables

    # ------------------------------------------------------------------ tick
    def compute(
        self,
        base_rpy: np.ndarray,
        base_linvel_b: np.ndarray,
        base_angvel_b: np.ndarray,
        contacts: np.ndarray,
        feet_pos_h: np.ndarray,
        feet_vel_h: np.ndarray,
        feet_acc_h: np.ndarray,
        base_vel_ref: np.ndarray,
        f_mpc: np.ndarray,
    ) -> WBCOutput:
        """Run the IK and the QP for one control tick.

        Args:
            base_rpy: (3,) estimated roll, pitch, yaw, radians; the yaw is ignored.
            base_linvel_b: (3,) estimated base linear velocity in the base frame, metres/second.
            base_angvel_b: (3,) base angular velocity (gyro) in the base frame, radians/second.
            contacts: (4,) bool, stance flags FL FR HL HR.
            feet_pos_h: (4, 3) target foot-sphere centres in h, metres (stance z ≈ -0.244).
            feet_vel_h: (4, 3) target velocities relative to the ground, h axes, metres/second
                (0 for a stance foot).
            feet_acc_h: (4, 3) target accelerations relative to the ground, h axes, metres/second².
            base_vel_ref: (3,) reference (vx, vy, wz) in h, metres/second and radians/second.
            f_mpc: (12,) MPC contact forces in h, newtons (those of swing feet are ignored).

        Returns:
            The :class:`WBCOutput` of this tick; the commanded state advances to its q_des, v_des.

        Raises:
            ValueError: an input has the wrong shape or is not finite.
            ControllerError: a numerical breakdown from finite inputs (a non-finite IK
                right-hand side, a failed Cholesky solve, non-finite torques); no fallback exists.
        """
        t_start = time.perf_counter()
        cfg = self.config
        base_rpy = _as_array("base_rpy", base_rpy, (3,))
        base_linvel_b = _as_array("base_linvel_b", base_linvel_b, (3,))
        base_angvel_b = _as_array("base_angvel_b", base_angvel_b, (3,))
        contacts = np.asarray(contacts, dtype=bool)
        if contacts.shape != (N_LEGS,):
            raise ValueError(f"contacts: expected shape ({N_LEGS},), got {contacts.shape}")
        feet_pos_h = _as_array("feet_pos_h", feet_pos_h, (N_LEGS, 3))
        feet_vel_h = _as_array("feet_vel_h", feet_vel_h, (N_LEGS, 3))
        feet_acc_h = _as_array("feet_acc_h", feet_acc_h, (N_LEGS, 3))
        base_vel_ref = _as_array("base_vel_ref", base_vel_ref, (3,))
        f_mpc = _as_array("f_mpc", f_mpc, (FORCE_DIM,))

        # ---- IK (eq. 1-5) on the commanded state, base from the estimate.
        roll, pitch, _ = base_rpy.tolist()
        self._set_base(roll, pitch)
        v = self._v
        v[V_BASE_LIN] = base_linvel_b
        v[V_BASE_ANG] = base_angvel_b
        self._update_terms()
        jac = self._J
        vx_ref, vy_ref, wz_ref = base_vel_ref.tolist()
        err = self._err  # x_des - x; the base linear entries stay 0 (no position task)
        err[TASK_BASE_ANG] = -pin.log3(self._rot)  # log3(R_des Rᵀ) with R_des = I
        err[TASK_FEET] = (feet_pos_h - self._feet_pos).ravel()
        xd_des = self._xd_des  # entries 2, 3, 4 stay 0
        xd_des[0], xd_des[1], xd_des[5] = vx_ref, vy_ref, wz_ref
        xd_des[TASK_FEET] = feet_vel_h.ravel()
        xdd_des = self._xdd_des
        # The reference velocity is constant in h, which turns at wz: ẍ = ω_ref × v_ref.
        xdd_des[0], xdd_des[1] = -wz_ref * vy_ref, wz_ref * vx_ref
        xdd_des[TASK_FEET] = feet_acc_h.ravel()
        rhs = self._rhs
        rhs[:, 0] = err
        rhs[:, 1] = xd_des
        rhs[:, 2] = cfg.kp * err + cfg.kd * (xd_des - jac.dot(v)) + xdd_des - self._drift
        if not (np.isfinite(rhs).all() and np.isfinite(f_mpc).all()):
            _raise_non_finite(
                {
                    "base_rpy[:2]": base_rpy[:2],  # the yaw is ignored
                    "base_linvel_b": base_linvel_b,
                    "base_angvel_b": base_angvel_b,
                    "feet_pos_h": feet_pos_h,
                    "feet_vel_h": feet_vel_h,
                    "feet_acc_h": feet_acc_h,
                    "base_vel_ref": base_vel_ref,
                    "f_mpc": f_mpc,
                }
            )
        # Damped pseudo-inverse Jᵀ(JJᵀ + λI)⁻¹, the three right-hand sides in one factorisation.
        gram = jac.dot(jac.T)
        gram += self._damp_tasks
        sol = jac.T.dot(_spd_solve(gram, rhs, "damped pseudo-inverse of the IK"))
        qdd_ik = sol[:, 2]
        t_ik = time.perf_counter()

        # ---- Compensation (eq. 9) and QP (eq. 6-8), dynamics at the commanded state.
        data = self._data
        mass, nle = data.M, data.nle
        tables = self._tables(contacts)
        mask = tables.mask
        jcb = self._Jc[:, V_BASE] * mask[:, None]  # (12, 6) J_c,u, zero rows for swing feet
        jtj = jcb.T.dot(jcb)
        f0 = f_mpc * mask
        if cfg.compensation:
            gravity = pin.computeGeneralizedGravity(self._model, self._data_gravity, self._q)
            b_comp = nle[V_BASE] - gravity[V_BASE] + mass[V_BASE, V_JOINTS].dot(qdd_ik[V_JOINTS])
            f_comp = jcb.dot(_spd_solve(jtj + self._damp_base, b_comp, "compensation (eq. 9)"))
            f0 += f_comp
        else:
            f_comp = np.zeros(FORCE_DIM)
        # Underactuated rows: Y δq̈_base - J_c,uᵀ δf = J_c,uᵀ f0 - M_u-rows q̈_IK - h_u.
        b_eq = jcb.T.dot(f0) - mass[V_BASE].dot(qdd_ik) - nle[V_BASE]
        dqdd_base, delta_f, success, status, iterations = self._solve_qp(
            mass[V_BASE, V_BASE], jcb, jtj, b_eq, f0, tables
        )
        f_total = f0 + delta_f

        # ---- Final accelerations, feed-forward torques, commanded state (eq. 2, 3).
        qddot = qdd_ik.copy()
        qddot[V_BASE] += dqdd_base
        tau_ff = mass[V_JOINTS].dot(qddot) + nle[V_JOINTS] - self._Jc[:, V_JOINTS].T.dot(f_total)
        if not np.isfinite(tau_ff).all():
            raise ControllerError(f"WBC feed-forward torques are not finite: {tau_ff.tolist()}")
        self._q[Q_JOINTS] += sol[V_JOINTS, 0]
        self._v[V_JOINTS] = sol[V_JOINTS, 1]
        t_end = time.perf_counter()
        return WBCOutput(
            q_des=self._q[Q_JOINTS].copy(),
            v_des=self._v[V_JOINTS].copy(),
            tau_ff=tau_ff,
            f_qp=f_total,
            qddot=qddot,
            qp_success=success,
            qp_status=status,
            qp_iterations=iterations,
            f_comp=f_comp,
            delta_qddot_base=dqdd_base,
            delta_f=delta_f,
            ik_time=t_ik - t_start,
            qp_time=t_end - t_ik,
        )

    # ------------------------------------------------------------------ QP
    def _solve_qp(
        self,
        y_base: np.ndarray,
        jcb: np.ndarray,
        jtj: np.ndarray,
        b_eq: np.ndarray,
        f0: np.ndarray,
        tables: _ContactTables,
    ) -> tuple[np.ndarray, np.ndarray, bool, str, int]:
        """Return (δq̈_base (6,), δf (12,), success, status, iterations) of eq. 6-8.

        y_base: (6, 6) base block of M; jcb: (12, 6) base columns of the stance feet's
        Jacobians, jtj = jcbᵀ jcb; b_eq: (6,) right-hand side; f0: (12,) f_MPC + f_comp.
        """
        cfg, settings = self.config, self.solver_settings
        cone = self._cone
        if settings.closed_form_when_inactive:
            # min δq̈ᵀQ1δq̈ + δfᵀQ2δf s.t. [Y, -J_c,uᵀ] z = b: z = P⁻¹Aᵀ(AP⁻¹Aᵀ)⁻¹b, P = diag(Q1, Q2).
            schur = y_base.dot(y_base) * (1.0 / cfg.q1) + jtj * (1.0 / cfg.q2)
            _, lam, info = lapack.dposv(schur.T, b_eq, overwrite_a=1)
            delta_f = jcb.dot(lam) * (-1.0 / cfg.q2)
            if info == 0 and not (self._cone_check.dot(f0 + delta_f) > tables.check_bound).any():
                return y_base.dot(lam) * (1.0 / cfg.q1), delta_f, True, "solved", 0

        # OSQP: update the changing entries of A and the bounds in place, then solve.
        a_dyn = self._a_dyn
        a_dyn[:, QP_DQDD] = y_base
        a_dyn[:, QP_DF] = -jcb.T
        self._ax[self._a_dyn_pos] = a_dyn
        lower, upper = self._l, self._u
        lower[QP_ROWS_DYN] = b_eq
        upper[QP_ROWS_DYN] = b_eq
        cone_f0 = cone.dot(f0)
        lower_cone, upper_cone = lower[QP_ROWS_CONE], upper[QP_ROWS_CONE]
        np.subtract(tables.cone_l, cone_f0, out=lower_cone)
        np.subtract(tables.cone_u, cone_f0, out=upper_cone)
        solver = self._solver
        solver.update(Ax=self._ax, l=lower, u=upper)
        result = solver.solve(raise_error=False)
        info = result.info
        if info.status_val == osqp.SolverStatus.OSQP_SIGINT:  # OSQP caught Ctrl-C: hand it on
            raise KeyboardInterrupt
        status, iterations = str(info.status), int(info.iter)
        if info.status_val in _QP_OK:
            return result.x[QP_DQDD].copy(), result.x[QP_DF] * tables.mask, True, status, iterations
        return self._fallback(f0, tables.mask, status, iterations)

    def _fallback(
        self, f0: np.ndarray, mask: np.ndarray, status: str, iterations: int
    ) -> tuple[np.ndarray, np.ndarray, bool, str, int]:
        """After a failed QP: δq̈_base = 0, f0 clipped into the pyramid; cold-start OSQP."""
        self.n_qp_failures += 1
        log = logger.warning if self.n_qp_failures == 1 else logger.debug
        log(
            "WBC QP failed (%s after %d iterations, failure %d of this controller): "
            "keeping q̈_IK and clipping f_MPC + f_comp into the friction pyramid",
            status,
            iterations,
            self.n_qp_failures,
        )
        self._solver.warm_start(x=np.zeros(QP_N_VAR), y=np.zeros(QP_N_ROWS))
        f = f0.reshape(N_LEGS, 3)
        fz = np.clip(f[:, 2], 0.0, self.config.fz_max)
        limit = self.config.mu * fz
        clipped = np.stack([np.clip(f[:, 0], -limit, limit), np.clip(f[:, 1], -limit, limit), fz], axis=1)
        delta_f = clipped.ravel() * mask - f0
        return np.zeros(6), delta_f, False, status, iterations
