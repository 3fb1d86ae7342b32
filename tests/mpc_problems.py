"""MPC problems built the way the stack builds them, shared by the MPC variant tests."""

from __future__ import annotations

import functools

import numpy as np

from controllers.config import GRAVITY, MPC_PERIOD, GaitConfig, PlannerConfig, q_init_joints
from controllers.footsteps import FootstepPlanner
from controllers.gait import Gait
from controllers.interface import Measurement
from controllers.mpc.base import MPCProblem, reference_states
from controllers.robot import RobotModel


@functools.cache
def robot() -> RobotModel:
    return RobotModel.load()


def standing_measurement() -> Measurement:
    """The robot standing level and still at q_init."""
    return Measurement(
        imu_quat_xyzw=np.array([0.0, 0.0, 0.0, 1.0]),
        imu_gyro_b=np.zeros(3),
        imu_acc_b=np.array([0.0, 0.0, GRAVITY]),
        q_joints=q_init_joints(),
        v_joints=np.zeros(12),
    )


def trot_problem(phase: int = 0, v_ref=(0.5, 0.0, 0.0), v0=(0.3, 0.0, 0.0), n: int = 24) -> MPCProblem:
    """Return a trot problem in the horizontal frame, built like ``ControlStack._mpc_problem`` does."""
    off = robot().com_offset_init
    contacts = np.roll(np.array(GaitConfig().pattern, dtype=bool), -phase, axis=0)[:n]
    v_ref = np.asarray(v_ref, dtype=float)
    planner = FootstepPlanner(PlannerConfig(), Gait(GaitConfig()).stance_duration)
    feet_xy = np.array(PlannerConfig().shoulders_xy)
    footholds = planner.horizon_footholds(contacts, feet_xy, MPC_PERIOD, np.asarray(v0), v_ref)
    height = PlannerConfig().h_ref + off[2]
    x_ref = reference_states(v_ref, n, MPC_PERIOD, off, height)
    x0 = np.zeros(12)
    x0[0:3] = [off[0], off[1], height]
    x0[6:9] = v0
    return MPCProblem(x0=x0, x_ref=x_ref, contacts=contacts, footholds=footholds)
