"""The one place converting MuJoCo <-> pinocchio state conventions for Solo-12.

MuJoCo (free joint, verified on mujoco 4.0.1 in ``tests/test_model.py``):
  qpos (19,) = [base position, world (3), quaternion world_R_base **wxyz** (4), joints (12)]
  qvel (18,) = [base-origin linear velocity in the **world** frame (3),
                angular velocity in the **base** frame (3), joint velocities (12)]
pinocchio (free flyer, ``controllers.robot``):
  q (19,) = [base position, world (3), quaternion world_R_base **xyzw** (4), joints (12)]
  v (18,) = [base-origin linear velocity in the **base** frame (3),
             angular velocity in the base frame (3), joint velocities (12)]

Only the quaternion order and the frame of the linear velocity differ (v_lin = world_R_baseᵀ
qvel_lin). Feeding MuJoCo's world-frame velocity to pinocchio as local passes straight-line
walking and breaks turning (SPEC §8). Both sides order the joints as
``controllers.robot.JOINT_NAMES``; ``solo_gym.model`` checks that when it builds the MjModel.

Every function accepts a single state (19,)/(18,) or a batch (..., 19)/(..., 18) and returns
new arrays.
"""

from __future__ import annotations

import numpy as np

from controllers.interface import GroundTruth, Measurement
from solo_gym.model import NQ, NV, QPOS_BASE_POS, QPOS_BASE_QUAT, QVEL_BASE_ANG, QVEL_BASE_LIN

_W_XYZ_TO_XYZ_W = np.array([1, 2, 3, 0])  # wxyz -> xyzw
_XYZ_W_TO_W_XYZ = np.array([3, 0, 1, 2])  # xyzw -> wxyz


def quat_wxyz_to_xyzw(quat: np.ndarray) -> np.ndarray:
    """Return quaternions (..., 4) reordered from MuJoCo's wxyz to pinocchio's xyzw."""
    quat = np.asarray(quat, dtype=float)
    _check_last_dim(quat, 4, "quaternion")
    return quat[..., _W_XYZ_TO_XYZ_W]


def quat_xyzw_to_wxyz(quat: np.ndarray) -> np.ndarray:
    """Return quaternions (..., 4) reordered from pinocchio's xyzw to MuJoCo's wxyz."""
    quat = np.asarray(quat, dtype=float)
    _check_last_dim(quat, 4, "quaternion")
    return quat[..., _XYZ_W_TO_W_XYZ]


def rotation_from_wxyz(quat: np.ndarray) -> np.ndarray:
    """Return rotation matrices (..., 3, 3) world_R_base of unit quaternions (..., 4) wxyz."""
    quat = np.asarray(quat, dtype=float)
    _check_last_dim(quat, 4, "quaternion")
    w, x, y, z = np.moveaxis(quat, -1, 0)
    rot = np.empty(quat.shape[:-1] + (3, 3))
    rot[..., 0, 0] = 1 - 2 * (y * y + z * z)
    rot[..., 0, 1] = 2 * (x * y - w * z)
    rot[..., 0, 2] = 2 * (x * z + w * y)
    rot[..., 1, 0] = 2 * (x * y + w * z)
    rot[..., 1, 1] = 1 - 2 * (x * x + z * z)
    rot[..., 1, 2] = 2 * (y * z - w * x)
    rot[..., 2, 0] = 2 * (x * z - w * y)
    rot[..., 2, 1] = 2 * (y * z + w * x)
    rot[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return rot


def mj_to_pin(qpos: np.ndarray, qvel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return pinocchio (q (..., 19), v (..., 18)) of MuJoCo (qpos (..., 19), qvel (..., 18))."""
    qpos = np.asarray(qpos, dtype=float)
    qvel = np.asarray(qvel, dtype=float)
    _check_last_dim(qpos, NQ, "qpos")
    _check_last_dim(qvel, NV, "qvel")
    q = qpos.copy()
    q[..., QPOS_BASE_QUAT] = quat_wxyz_to_xyzw(qpos[..., QPOS_BASE_QUAT])
    v = qvel.copy()
    world_R_base = rotation_from_wxyz(qpos[..., QPOS_BASE_QUAT])
    # base_v = world_R_baseᵀ world_v
    v[..., QVEL_BASE_LIN] = np.einsum("...ji,...j->...i", world_R_base, qvel[..., QVEL_BASE_LIN])
    return q, v


def pin_to_mj(q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return MuJoCo (qpos (..., 19), qvel (..., 18)) of pinocchio (q (..., 19), v (..., 18))."""
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    _check_last_dim(q, NQ, "q")
    _check_last_dim(v, NV, "v")
    qpos = q.copy()
    qpos[..., QPOS_BASE_QUAT] = quat_xyzw_to_wxyz(q[..., QPOS_BASE_QUAT])
    qvel = v.copy()
    world_R_base = rotation_from_wxyz(qpos[..., QPOS_BASE_QUAT])
    qvel[..., QVEL_BASE_LIN] = np.einsum("...ij,...j->...i", world_R_base, v[..., QVEL_BASE_LIN])
    return qpos, qvel


def yaw_from_wxyz(quat: np.ndarray) -> np.ndarray | float:
    """Return the yaw (heading) angle, radians, of quaternions (..., 4) wxyz (ZYX convention)."""
    quat = np.asarray(quat, dtype=float)
    _check_last_dim(quat, 4, "quaternion")
    w, x, y, z = np.moveaxis(quat, -1, 0)
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def _check_last_dim(arr: np.ndarray, n: int, what: str) -> None:
    if arr.ndim == 0 or arr.shape[-1] != n:
        raise ValueError(f"{what} must have shape (..., {n}), got {arr.shape}")


def measurement_from_physics(physics) -> Measurement:
    """Return what the robot's sensors read now (IMU + encoders), in the stack's conventions."""
    sensordata = physics.sensordata_view
    sl = physics.sensor_slices
    return Measurement(
        imu_quat_xyzw=sensordata[sl.imu_quat][_W_XYZ_TO_XYZ_W],
        imu_gyro_b=sensordata[sl.imu_gyro].copy(),
        imu_acc_b=sensordata[sl.imu_acc].copy(),
        q_joints=sensordata[sl.joint_pos].copy(),
        v_joints=sensordata[sl.joint_vel].copy(),
    )


def ground_truth_from_physics(physics) -> GroundTruth:
    """Return the simulator's base state for the estimator's ground-truth mode."""
    qpos, qvel = physics.qpos_view, physics.qvel_view
    return GroundTruth(
        base_pos_world=qpos[QPOS_BASE_POS].copy(),
        base_quat_xyzw=qpos[QPOS_BASE_QUAT][_W_XYZ_TO_XYZ_W],
        base_linvel_world=qvel[QVEL_BASE_LIN].copy(),  # MuJoCo: world frame for a free joint
        base_angvel_b=qvel[QVEL_BASE_ANG].copy(),  # MuJoCo: base frame
    )
