"""Native estimator, gait, footstep planner and swing against their Python references on seeded inputs."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from native_support import assert_close, assert_same_arrays, require_native_or_skip, robot  # tests/native_support.py

from controllers.config import EstimatorConfig, GaitConfig, PlannerConfig, SwingConfig
from controllers.errors import ControllerError
from controllers.estimator import Estimator
from controllers.footsteps import FootstepPlanner
from controllers.gait import Gait
from controllers.interface import GroundTruth, Measurement
from controllers.robot import FOOT_RADIUS
from controllers.swing import SwingTrajectories

require_native_or_skip()

from native_blocks import (  # noqa: E402  tests/native_blocks.py
    NativeEstimator,
    NativeFootstepPlanner,
    NativeGait,
    NativeSwingTrajectories,
)

ESTIMATE_FIELDS = (
    "base_rpy",
    "world_R_base",
    "base_linvel_b",
    "base_linvel_h",
    "base_angvel_b",
    "base_height",
    "base_linvel_h_avg",
    "q_joints",
    "v_joints",
)
# A walk-like table (one foot swinging at a time) and one with a foot that never swings.
WALK = ((0, 1, 1, 1),) * 3 + ((1, 1, 1, 0),) * 3 + ((1, 0, 1, 1),) * 3 + ((1, 1, 0, 1),) * 3
PINNED = ((1, 0, 1, 1),) * 4 + ((1, 1, 0, 1),) * 4


def random_measurement(rng: np.random.Generator, yaw: float) -> Measurement:
    """Sensors of a robot trotting near q_init: small tilt, rates, accelerations around 1 g."""
    rpy = np.array([0.05 * rng.standard_normal(), 0.05 * rng.standard_normal(), yaw])
    quat = pin.Quaternion(pin.rpy.rpyToMatrix(rpy)).coeffs()
    return Measurement(
        imu_quat_xyzw=np.array(quat),
        imu_gyro_b=0.3 * rng.standard_normal(3),
        imu_acc_b=np.array([0.0, 0.0, 9.81]) + rng.standard_normal(3),
        q_joints=robot().q_init[7:] + 0.1 * rng.standard_normal(12),
        v_joints=rng.standard_normal(12),
    )


@pytest.mark.parametrize("config", [EstimatorConfig(), EstimatorConfig(rolling_feet=True, average_window=50)])
def test_native_estimator_matches_python_over_a_trot(config):
    rng = np.random.default_rng(0)
    python, native = Estimator(robot(), config), NativeEstimator(robot(), config)
    first = random_measurement(rng, 3.0)
    python.reset(first)
    native.reset(first)
    gait = Gait(GaitConfig())
    # 600 ticks: past one window of the moving average (its exact re-sum) and across yaw ±π.
    for n in range(600):
        if n % 20 == 0 and n > 0:
            gait.advance()
        m = random_measurement(rng, 3.0 + 0.002 * n)
        a, b = python.update(m, gait.contacts_now()), native.update(m, gait.contacts_now())
        assert_same_arrays(a, b, ESTIMATE_FIELDS)
        assert (native.alpha_velocity, native.n_kinematic_feet) == (python.alpha_velocity, python.n_kinematic_feet)
        if python.base_linvel_kin_b is None:
            assert native.base_linvel_kin_b is None
        else:
            assert_close(native.base_linvel_kin_b, python.base_linvel_kin_b)


def test_native_estimator_ground_truth_mode_matches_python():
    rng = np.random.default_rng(1)
    config = EstimatorConfig(ground_truth=True)
    python, native = Estimator(robot(), config), NativeEstimator(robot(), config)
    m = random_measurement(rng, -1.0)
    python.reset(m)
    native.reset(m)
    for _ in range(30):
        m = random_measurement(rng, -1.0)
        truth = GroundTruth(
            np.array([0.1, 0.0, 0.24]) + 0.01 * rng.standard_normal(3),
            m.imu_quat_xyzw,
            rng.standard_normal(3),
            m.imu_gyro_b,
        )
        contacts = np.array([True, False, False, True])
        assert_same_arrays(python.update(m, contacts, truth), native.update(m, contacts, truth), ESTIMATE_FIELDS)
    with pytest.raises(ValueError, match="ground_truth"):
        native.update(m, contacts, None)


def test_native_estimator_rejects_bad_input_like_python():
    native = NativeEstimator(robot())
    m = random_measurement(np.random.default_rng(2), 0.0)
    with pytest.raises(RuntimeError, match="before reset"):
        native.update(m, np.ones(4, dtype=bool))
    native.reset(m)
    with pytest.raises(ValueError, match="non-zero finite quaternion"):
        native.update(m._replace(imu_quat_xyzw=np.zeros(4)), np.ones(4, dtype=bool))
    with pytest.raises(ValueError, match=r"q_joints: expected shape \(12,\)"):
        native.update(m._replace(q_joints=np.zeros(11)), np.ones(4, dtype=bool))
    with pytest.raises(ValueError, match="alpha_height"):
        NativeEstimator(robot(), EstimatorConfig(alpha_height=1.0))
    # A non-finite reading is bad input; a filter state blowing up from finite readings is a
    # breakdown of the estimator (ControllerError, what ends an episode as "controller_error").
    with pytest.raises(ValueError, match=r"measurement.imu_acc_b: expected finite values"):
        native.update(m._replace(imu_acc_b=np.array([np.inf, 0.0, 0.0])), np.ones(4, dtype=bool))
    for _ in range(20):  # the feet now count for the kinematic velocity
        native.update(m, np.ones(4, dtype=bool))
    with pytest.raises(ControllerError, match="estimator state is not finite"):
        native.update(m._replace(v_joints=np.full(12, 1e308)), np.ones(4, dtype=bool))  # overflows


@pytest.mark.parametrize("pattern", [GaitConfig().pattern, WALK, PINNED])
def test_native_gait_matches_python_on_every_row(pattern):
    config = GaitConfig(pattern=pattern)
    python, native = Gait(config), NativeGait(config)
    np.testing.assert_array_equal(native.stance_duration, python.stance_duration)
    for _ in range(2 * len(pattern)):
        np.testing.assert_array_equal(native.contacts_now(), python.contacts_now())
        np.testing.assert_array_equal(native.rows_until_touchdown(), python.rows_until_touchdown())
        for t in (0.0, 0.007, 0.02):
            for got, want in zip(native.phase(t), python.phase(t), strict=True):
                np.testing.assert_array_equal(got, want)
        python.advance()
        native.advance()


@pytest.mark.parametrize("wz", [0.0, 0.8, -1.1])
def test_native_footstep_planner_matches_python(wz):
    rng = np.random.default_rng(3)
    stance = Gait(GaitConfig()).stance_duration
    python, native = FootstepPlanner(PlannerConfig(), stance), NativeFootstepPlanner(PlannerConfig(), stance)
    gait = Gait(GaitConfig())
    for k in range(30):
        v_avg = rng.standard_normal(3) * (0.6, 0.3, 0.0)
        v_ref = np.array([rng.uniform(-1, 1), rng.uniform(-0.5, 0.5), wz])
        residual = 0.05 * rng.uniform(-1, 1, (4, 2))
        t = rng.uniform(0.0, 0.3, 4)
        assert_close(native.heuristic_offsets(v_avg, v_ref), python.heuristic_offsets(v_avg, v_ref))
        # A residual as large as the reach: its clamp (last) binds in some cases.
        wide = 0.155 * rng.uniform(-1, 1, (4, 2))
        assert_close(native.heuristic_offsets(v_avg, v_ref, wide), python.heuristic_offsets(v_avg, v_ref, wide))
        assert_close(native.touchdown_targets(t, v_avg, v_ref, wide), python.touchdown_targets(t, v_avg, v_ref, wide))
        assert_close(native.touchdown_targets(t, v_avg, v_ref), python.touchdown_targets(t, v_avg, v_ref))
        assert_close(
            native.touchdown_targets(t, v_avg, v_ref, residual), python.touchdown_targets(t, v_avg, v_ref, residual)
        )
        assert_close(native.shoulders_at(t, v_ref), python.shoulders_at(t, v_ref))
        feet = robot().foot_pos_base_init[:, :2] + 0.01 * rng.standard_normal((4, 2))
        horizon = gait.horizon(24)
        assert_close(
            native.horizon_footholds(horizon, feet, 0.02, v_avg, v_ref, residual),
            python.horizon_footholds(horizon, feet, 0.02, v_avg, v_ref, residual),
        )
        for _ in range(k % 5):
            gait.advance()


def test_native_swing_matches_python_over_two_gait_periods():
    rng = np.random.default_rng(4)
    gait_config, dt = GaitConfig(), 0.001
    gait = Gait(gait_config)
    python = SwingTrajectories(SwingConfig(), ground_z=FOOT_RADIUS)
    native = NativeSwingTrajectories(SwingConfig(), ground_z=FOOT_RADIUS)
    feet = robot().foot_pos_base_init[:, :2]
    python.reset(feet)
    native.reset(feet)
    targets = feet.copy()
    for n in range(2 * 480):
        row_tick = n % 20
        if row_tick == 0 and n > 0:
            gait.advance()
        elapsed, duration = gait.phase((row_tick + 1) * dt)
        swing = ~gait.contacts_now()
        targets = targets + 0.002 * rng.standard_normal((4, 2))  # re-planned touchdowns drift
        python.update(swing, elapsed, duration, targets, dt)
        native.update(swing, elapsed, duration, targets, dt)
        for name in ("pos", "vel", "acc"):
            assert_close(getattr(native, name), getattr(python, name), name)
