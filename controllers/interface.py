"""What passes between a simulator (or the robot) and the stack at each 1 kHz tick.

In: :class:`Measurement` (the sensors) and, for the ground-truth estimator mode only,
:class:`GroundTruth`. Out: :class:`StackOutput` (commands for the motor-board PD, paper §V-A).
Conventions are pinocchio's: quaternions x y z w, leg order FL FR HL HR, joints HAA HFE KFE.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from controllers.config import N_JOINTS


class Measurement(NamedTuple):
    """What the robot's sensors give at one tick (the IMU at the base origin, axes along the base)."""

    imu_quat_xyzw: np.ndarray  # (4,) orientation world_R_base of the base, quaternion x y z w
    imu_gyro_b: np.ndarray  # (3,) angular velocity of the base, base frame, radians/second
    # (3,) specific force, base frame, metres/second²: R^T (a - g), reads +9.81 along z at rest.
    imu_acc_b: np.ndarray
    q_joints: np.ndarray  # (12,) joint angles, radians, leg order FL FR HL HR (HAA HFE KFE)
    v_joints: np.ndarray  # (12,) joint velocities, radians/second


# The length of each field of Measurement and GroundTruth, in their order: the one statement of the
# layouts that the native plant's flat rows follow too (SOLO_PLANT_MEASUREMENT_SIZE 34 and
# SOLO_PLANT_TRUTH_SIZE 13 of controllers/native/src/plant.h; tests/test_native_layouts.py).
MEASUREMENT_SIZES = (4, 3, 3, N_JOINTS, N_JOINTS)
MEASUREMENT_SIZE = sum(MEASUREMENT_SIZES)


def field_slices(sizes: tuple[int, ...], start: int = 0) -> tuple[slice, ...]:
    """Return the slice of each field of ``sizes`` laid one after the other in a flat row from ``start``."""
    out = []
    for size in sizes:
        out.append(slice(start, start + size))
        start += size
    return tuple(out)


class GroundTruth(NamedTuple):
    """Simulator truth for the estimator's ground-truth mode (any 4-tuple in this order is accepted)."""

    base_pos_world: np.ndarray  # (3,) base origin in the world, metres (ground at z = 0)
    base_quat_xyzw: np.ndarray  # (4,) world_R_base as a quaternion x y z w
    base_linvel_world: np.ndarray  # (3,) base linear velocity in the world frame, metres/second
    base_angvel_b: np.ndarray  # (3,) base angular velocity in the base frame, radians/second


GROUND_TRUTH_SIZES = (3, 4, 3, 3)
GROUND_TRUTH_SIZE = sum(GROUND_TRUTH_SIZES)


class StackOutput(NamedTuple):
    """Commands for the motor-board PD, one tick: tau = Kp (q_des - q) + Kd (v_des - v) + tau_ff."""

    q_des: np.ndarray  # (12,) radians
    v_des: np.ndarray  # (12,) radians/second
    tau_ff: np.ndarray  # (12,) newton-metres
