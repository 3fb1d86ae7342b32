"""Test wrappers: the C++ blocks one by one, with the interfaces of their Python references.

Each class here wraps one C++ block of ``controllers/native/src`` (same constructors, methods and
returns as the Python class it mirrors), so that the tests hold the two to each other on seeded
inputs; the stack itself runs the C++ tick core whole (:mod:`controllers.native.stack`).
"""

from __future__ import annotations

import numpy as np

from controllers.config import (
    GRAVITY,
    N_JOINTS,
    N_LEGS,
    EstimatorConfig,
    GaitConfig,
    PlannerConfig,
    StackConfig,
    SwingConfig,
    WBCConfig,
)
from controllers.estimator import EstimatedState
from controllers.interface import Measurement
from controllers.native import require_native
from controllers.native.model import native_robot
from controllers.robot import FOOT_RADIUS, RobotModel
from controllers.wbc import FORCE_DIM, NV, TaskKinematics, WBCOutput, WBCSolverSettings


def _array(name: str, value, shape: tuple[int, ...]) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {arr.shape}")
    return arr


def _contacts(value) -> np.ndarray:
    contacts = np.asarray(value, dtype=bool)
    if contacts.shape != (N_LEGS,):
        raise ValueError(f"contacts: expected shape ({N_LEGS},), got {contacts.shape}")
    return contacts


class NativeWholeBodyController:
    """C++ :class:`controllers.wbc.WholeBodyController` (same arguments, same outputs)."""

    def __init__(
        self,
        robot: RobotModel,
        config: WBCConfig | None = None,
        solver: WBCSolverSettings | None = None,
    ) -> None:
        self.robot = robot
        self.config = config or WBCConfig()
        self.solver_settings = solver or WBCSolverSettings()
        self._impl = require_native().WholeBodyController(
            native_robot(robot), self.config, self.solver_settings, np.asarray(robot.q_init, dtype=float)
        )

    def reset(self, q_joints: np.ndarray) -> None:
        """Start an episode: q_cmd = q_joints (12,) radians, v_cmd = 0, a fresh QP workspace."""
        self._impl.reset(_array("q_joints", q_joints, (N_JOINTS,)))

    @property
    def q_cmd(self) -> np.ndarray:
        """Commanded joint positions (12,), radians (a copy)."""
        return self._impl.q_cmd

    @property
    def v_cmd(self) -> np.ndarray:
        """Commanded joint velocities (12,), radians/second (a copy)."""
        return self._impl.v_cmd

    @property
    def n_qp_failures(self) -> int:
        """QP failures since construction."""
        return self._impl.n_qp_failures

    def task_kinematics(self, q: np.ndarray, v: np.ndarray) -> TaskKinematics:
        """Return feet positions, task Jacobian and drift at pinocchio state q (19,), v (18,)."""
        q = _array("q", q, (self.robot.model.nq,))
        v = _array("v", v, (NV,))
        return TaskKinematics(*self._impl.task_kinematics(q, v))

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
        """Run the IK and the QP for one control tick (arguments as the Python WBC's compute)."""
        return WBCOutput(
            *self._impl.compute(
                _array("base_rpy", base_rpy, (3,)),
                _array("base_linvel_b", base_linvel_b, (3,)),
                _array("base_angvel_b", base_angvel_b, (3,)),
                _contacts(contacts),
                _array("feet_pos_h", feet_pos_h, (N_LEGS, 3)),
                _array("feet_vel_h", feet_vel_h, (N_LEGS, 3)),
                _array("feet_acc_h", feet_acc_h, (N_LEGS, 3)),
                _array("base_vel_ref", base_vel_ref, (3,)),
                _array("f_mpc", f_mpc, (FORCE_DIM,)),
            )
        )


class NativeEstimator:
    """C++ :class:`controllers.estimator.Estimator` (same arguments, same outputs)."""

    def __init__(
        self,
        robot: RobotModel,
        config: EstimatorConfig | None = None,
        dt: float = StackConfig.tick,
        switch_window: int = StackConfig.mpc_every,
    ) -> None:
        self.robot = robot
        self.config = EstimatorConfig() if config is None else config
        self.dt = float(dt)
        self.switch_window = int(switch_window)
        self._impl = require_native().Estimator(
            native_robot(robot), self.config, FOOT_RADIUS, GRAVITY, self.dt, self.switch_window
        )

    def reset(self, measurement: Measurement) -> None:
        """Start a new estimate: store the current yaw as offset, zero velocity, height from 4 feet."""
        self._impl.reset(*_measurement(measurement))

    def update(self, measurement: Measurement, contacts: np.ndarray, ground_truth=None) -> EstimatedState:
        """Advance the filters by one tick and return the estimate (as the Python estimator's update)."""
        truth = None
        if self.config.ground_truth and ground_truth is not None:
            if len(ground_truth) != 4:
                raise ValueError(
                    "ground_truth: expected 4 items (base_pos_world, base_quat_xyzw, base_linvel_world, "
                    f"base_angvel_b), got {len(ground_truth)}"
                )
            names = ("base_pos_world", "base_quat_xyzw", "base_linvel_world", "base_angvel_b")
            sizes = (3, 4, 3, 3)
            truth = tuple(
                _array(f"ground_truth.{n}", v, (s,)) for n, v, s in zip(names, ground_truth, sizes, strict=True)
            )
        return EstimatedState(*self._impl.update(*_measurement(measurement), _contacts(contacts), truth))

    @property
    def alpha_velocity(self) -> float:
        """Weight on the IMU used by the last velocity update (1 = IMU only)."""
        return self._impl.alpha_velocity

    @property
    def n_kinematic_feet(self) -> int:
        """Number of feet that entered the kinematic estimates at the last update."""
        return self._impl.n_kinematic_feet

    @property
    def base_linvel_kin_b(self) -> np.ndarray | None:
        """Kinematic base velocity (3,) of the last update, base frame, m/s; None without feet."""
        return self._impl.base_linvel_kin_b


def _measurement(measurement: Measurement) -> tuple[np.ndarray, ...]:
    """Return the five measurement arrays, checked as the Python estimator checks them."""
    return (
        _array("imu_quat_xyzw", measurement.imu_quat_xyzw, (4,)),
        _array("imu_gyro_b", measurement.imu_gyro_b, (3,)),
        _array("imu_acc_b", measurement.imu_acc_b, (3,)),
        _array("q_joints", measurement.q_joints, (N_JOINTS,)),
        _array("v_joints", measurement.v_joints, (N_JOINTS,)),
    )


class NativeGait:
    """C++ :class:`controllers.gait.Gait` (the methods the stack uses)."""

    def __init__(self, config: GaitConfig) -> None:
        self.config = config
        self._impl = require_native().Gait(config)

    @property
    def row(self) -> int:
        return self._impl.row

    def reset(self) -> None:
        """Go back to the first row."""
        self._impl.reset()

    def advance(self) -> None:
        """Roll the table by one row."""
        self._impl.advance()

    def contacts_now(self) -> np.ndarray:
        """Return the stance flags (4,) of the current row."""
        return np.array(self._impl.contacts_now(), dtype=bool)

    def phase(self, time_in_row: float) -> tuple[np.ndarray, np.ndarray]:
        """Return (elapsed, duration) of each foot's current phase (4,), seconds."""
        return self._impl.phase(float(time_in_row))

    def rows_until_touchdown(self) -> np.ndarray:
        """Return, per foot, the rows from the current one to the start of its next stance (4,)."""
        return self._impl.rows_until_touchdown()

    @property
    def stance_duration(self) -> np.ndarray:
        """Stance duration of each foot (4,), seconds."""
        return self._impl.stance_duration


class NativeFootstepPlanner:
    """C++ :class:`controllers.footsteps.FootstepPlanner` (same methods)."""

    def __init__(self, config: PlannerConfig, stance_duration: np.ndarray) -> None:
        self.config = config
        self._impl = require_native().FootstepPlanner(config, _array("stance_duration", stance_duration, (4,)), GRAVITY)

    def heuristic_offsets(self, v_avg_h: np.ndarray, v_ref: np.ndarray, residual_xy=None) -> np.ndarray:
        """Return the offsets (4, 2) from the shoulders of eq. 11 plus the residual, clamped, metres."""
        residual = None if residual_xy is None else _array("residual_xy", residual_xy, (N_LEGS, 2))
        return self._impl.heuristic_offsets(_vec3(v_avg_h), _array("v_ref", v_ref, (3,)), residual)

    def touchdown_targets(self, time_to_touchdown, v_avg_h, v_ref, residual_xy=None) -> np.ndarray:
        """Return each foot's touchdown point xy (4, 2) in h."""
        residual = None if residual_xy is None else _array("residual_xy", residual_xy, (N_LEGS, 2))
        return self._impl.touchdown_targets(
            _array("time_to_touchdown", time_to_touchdown, (N_LEGS,)),
            _vec3(v_avg_h),
            _array("v_ref", v_ref, (3,)),
            residual,
        )

    def shoulders_at(self, t: np.ndarray, v_ref: np.ndarray) -> np.ndarray:
        """Return the shoulder projections xy (4, 2) in h where the reference puts the base t (4,) s from now."""
        return self._impl.shoulders_at(_array("t", t, (N_LEGS,)), _array("v_ref", v_ref, (3,)))

    def horizon_footholds(self, contacts, stance_feet_xy, node_dt, v_avg_h, v_ref, residual_xy=None) -> np.ndarray:
        """Return the contact points (N, 4, 3) in h for MPC nodes starting now, ground at z = 0."""
        contacts = np.ascontiguousarray(contacts, dtype=bool)
        residual = None if residual_xy is None else _array("residual_xy", residual_xy, (N_LEGS, 2))
        flat = self._impl.horizon_footholds(
            contacts,
            _array("stance_feet_xy", stance_feet_xy, (N_LEGS, 2)),
            float(node_dt),
            _vec3(v_avg_h),
            _array("v_ref", v_ref, (3,)),
            residual,
        )
        return flat.reshape(contacts.shape[0], N_LEGS, 3)


def _vec3(v_avg_h) -> np.ndarray:
    """The planner reads only v_avg_h[:2]; the native one takes the (3,) vector (z ignored)."""
    v = np.zeros(3)
    v[:2] = np.asarray(v_avg_h, dtype=float)[:2]
    return v


class NativeSwingTrajectories:
    """C++ :class:`controllers.swing.SwingTrajectories` (same methods; pos, vel, acc are copies)."""

    def __init__(self, config: SwingConfig, ground_z: float) -> None:
        self.config = config
        self.ground_z = ground_z
        self._impl = require_native().SwingTrajectories(config, float(ground_z))

    def reset(self, feet_xy: np.ndarray) -> None:
        """Place the four feet on the ground at feet_xy (4, 2) in the odometry frame."""
        self._impl.reset(_array("feet_xy", feet_xy, (N_LEGS, 2)))

    def update(self, swing, elapsed, duration, targets_xy, dt: float) -> None:
        """Advance the desired feet to this tick (as the Python update)."""
        self._impl.update(
            _contacts(swing),
            _array("elapsed", elapsed, (N_LEGS,)),
            _array("duration", duration, (N_LEGS,)),
            _array("targets_xy", targets_xy, (N_LEGS, 2)),
            float(dt),
        )

    @property
    def pos(self) -> np.ndarray:
        return self._impl.pos

    @property
    def vel(self) -> np.ndarray:
        return self._impl.vel

    @property
    def acc(self) -> np.ndarray:
        return self._impl.acc
