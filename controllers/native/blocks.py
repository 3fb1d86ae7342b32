"""Native blocks with the interfaces of their Python references (same constructors, methods, returns).

Each class here wraps one C++ block of ``controllers/native/src`` and is a drop-in for the Python
class it mirrors; the tests hold them to each other on seeded inputs.
"""

from __future__ import annotations

import functools

import numpy as np

from controllers.config import N_JOINTS, N_LEGS, WBCConfig
from controllers.native import require_native
from controllers.robot import FOOT_FRAMES, JOINT_NAMES, RobotModel, solo12_urdf_path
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


@functools.cache
def _native_model(urdf_path: str):
    return require_native().RobotModel(urdf_path, list(FOOT_FRAMES), list(JOINT_NAMES))


def native_robot(robot: RobotModel):
    """Return the C++ model of ``robot`` (built once from the same URDF; frame ids checked)."""
    model = _native_model(solo12_urdf_path())
    if tuple(model.foot_frame_ids) != tuple(robot.foot_frame_ids):
        raise RuntimeError(
            f"native model foot frames {tuple(model.foot_frame_ids)} differ from the Python model's "
            f"{tuple(robot.foot_frame_ids)}"
        )
    return model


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
