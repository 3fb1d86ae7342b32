"""Tests of the complementary-filter state estimator against pinocchio-synthesised truth.

The truth: a base following an analytic trajectory (constant + sinusoidal velocity, small
sinusoidal roll/pitch/yaw), feet held still on the ground while in planned stance and moved
along a smooth arc while in swing; joint angles from leg IK at every tick, joint velocities
from the leg Jacobians, IMU signals (quaternion, gyro, specific force with gravity) from the
base motion. No MuJoCo here.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np
import pinocchio as pin
import pytest

from controllers.config import GRAVITY, N_JOINTS, N_LEGS, EstimatorConfig, GaitConfig
from controllers.errors import ControllerError
from controllers.estimator import EstimatedState, Estimator, matrix_to_rpy, rpy_to_matrix
from controllers.interface import GroundTruth, Measurement
from controllers.robot import FOOT_RADIUS, Q_JOINTS, RobotModel

# The synthetic truth keeps each stance foot's sphere centre still (a point foot); MuJoCo's
# rolling spheres are covered by tests/test_stack.py.
PointFeet = functools.partial(EstimatorConfig, rolling_feet=False)

DT = 0.001  # seconds per tick
SWING_APEX = 0.04  # metres, apex of the synthetic swing arcs
VEL_TOL = 0.02  # metres/second: documented accuracy of the velocity estimate (noisy sensors)
HEIGHT_TOL = 0.005  # metres


@functools.cache
def robot() -> RobotModel:
    return RobotModel.load()


class BaseMotion(NamedTuple):
    """Analytic base trajectory: v(t) = v0 + amp sin(w t), rpy(t) = rpy0 + rpy_amp sin(w_rpy t)."""

    v0: tuple[float, float, float] = (0.0, 0.0, 0.0)  # metres/second, world
    v_amp: tuple[float, float, float] = (0.0, 0.0, 0.0)  # metres/second
    omega: float = 2.0 * math.pi * 1.5  # radians/second
    height: float = 0.25  # metres, base height at t = 0
    rpy0: tuple[float, float, float] = (0.0, 0.0, 0.0)  # radians
    rpy_amp: tuple[float, float, float] = (0.0, 0.0, 0.0)  # radians
    omega_rpy: float = 2.0 * math.pi * 1.0  # radians/second

    def position(self, t: float) -> np.ndarray:
        v0, amp = np.asarray(self.v0), np.asarray(self.v_amp)
        p = v0 * t + amp / self.omega * (1.0 - math.cos(self.omega * t))
        return p + np.array([0.0, 0.0, self.height])

    def velocity(self, t: float) -> np.ndarray:
        return np.asarray(self.v0) + np.asarray(self.v_amp) * math.sin(self.omega * t)

    def acceleration(self, t: float) -> np.ndarray:
        return np.asarray(self.v_amp) * self.omega * math.cos(self.omega * t)

    def rpy(self, t: float) -> np.ndarray:
        return np.asarray(self.rpy0) + np.asarray(self.rpy_amp) * math.sin(self.omega_rpy * t)

    def rpy_rate(self, t: float) -> np.ndarray:
        return np.asarray(self.rpy_amp) * self.omega_rpy * math.cos(self.omega_rpy * t)


class Truth(NamedTuple):
    """Truth and clean sensor signals at ticks k = 0..n-1 (time k dt)."""

    pos_world: np.ndarray  # (n, 3)
    world_R_base: np.ndarray  # (n, 3, 3)
    rpy: np.ndarray  # (n, 3)
    linvel_world: np.ndarray  # (n, 3)
    linvel_b: np.ndarray  # (n, 3)
    angvel_b: np.ndarray  # (n, 3)
    quat_xyzw: np.ndarray  # (n, 4)
    acc_b: np.ndarray  # (n, 3) specific force
    q_joints: np.ndarray  # (n, 12)
    v_joints: np.ndarray  # (n, 12)
    contacts: np.ndarray  # (n, 4) bool
    feet_world: np.ndarray  # (n, 4, 3) foot-sphere centres

    def measurement(self, k: int) -> Measurement:
        return Measurement(self.quat_xyzw[k], self.angvel_b[k], self.acc_b[k], self.q_joints[k], self.v_joints[k])

    def ground_truth(self, k: int) -> GroundTruth:
        return GroundTruth(self.pos_world[k], self.quat_xyzw[k], self.linvel_world[k], self.angvel_b[k])


def trot_contacts(n_ticks: int, start_tick: int = 0) -> np.ndarray:
    """Return (n_ticks, 4) bool planned stance of the default trot, tick k at gait tick k + start."""
    gait = GaitConfig()
    ticks_per_row = round(gait.dt / DT)
    rows = ((np.arange(n_ticks) + start_tick) // ticks_per_row) % gait.n_rows
    return np.asarray(gait.pattern, dtype=bool)[rows]


def _smooth(tau: float) -> tuple[float, float]:
    """Quintic 0→1 with zero end velocity/acceleration, and its derivative in tau."""
    return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2), 30.0 * tau**2 * (1.0 - tau) ** 2


def foot_trajectories(motion: BaseMotion, contacts: np.ndarray, margin: int) -> tuple[np.ndarray, np.ndarray]:
    """Return foot-sphere centres (n, 4, 3) and velocities in the world, n = len(contacts) - 2 margin.

    ``contacts`` is the table of ticks -margin .. n + margin - 1 (padded so that every swing of
    ticks 0..n-1 has both ends). A foot in stance stays at the nominal shoulder position of the
    middle of its stance interval; in swing it travels on a smooth arc between the two.
    """
    n = contacts.shape[0]
    shoulders_b = robot().foot_pos_base_init[:, :2]
    pos = np.zeros((n, N_LEGS, 3))
    vel = np.zeros((n, N_LEGS, 3))
    for leg in range(N_LEGS):
        col = contacts[:, leg]
        # Stance intervals [a, b] (inclusive ticks).
        edges = np.flatnonzero(np.diff(np.concatenate(([0], col.astype(int), [0]))))
        intervals = list(zip(edges[::2], edges[1::2] - 1, strict=True))
        holds = []
        for a, b in intervals:
            t_mid = (0.5 * (a + b) - margin) * DT
            yaw = motion.rpy(t_mid)[2]
            c, s = math.cos(yaw), math.sin(yaw)
            sx, sy = shoulders_b[leg]
            p = motion.position(t_mid)
            holds.append(np.array([p[0] + c * sx - s * sy, p[1] + s * sx + c * sy, FOOT_RADIUS]))
            pos[a : b + 1, leg] = holds[-1]
        for (_, b1), (a2, _), p1, p2 in zip(intervals[:-1], intervals[1:], holds[:-1], holds[1:], strict=True):
            duration = (a2 - b1) * DT
            for k in range(b1 + 1, a2):
                tau = (k - b1) * DT / duration
                sv, dsv = _smooth(tau)
                bump = SWING_APEX * 16.0 * tau**2 * (1.0 - tau) ** 2
                dbump = SWING_APEX * 32.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau)
                pos[k, leg] = p1 + (p2 - p1) * sv + np.array([0.0, 0.0, bump])
                vel[k, leg] = ((p2 - p1) * dsv + np.array([0.0, 0.0, dbump])) / duration
    return pos[margin : n - margin], vel[margin : n - margin]


def leg_jacobian(model: pin.Model, data: pin.Data, frame_id: int, leg: int) -> np.ndarray:
    """(3, 3) Jacobian of a foot position w.r.t. its own leg's joints (after computeJointJacobians)."""
    jac = pin.getFrameJacobian(model, data, frame_id, pin.LOCAL_WORLD_ALIGNED)
    return jac[:3, 6 + 3 * leg : 9 + 3 * leg]


def synthesize(motion: BaseMotion, contacts: np.ndarray) -> Truth:
    """Build the truth for ticks 0..n-1 of ``contacts`` (n, 4); feet still when in stance."""
    model = robot().model
    data = model.createData()
    foot_ids = robot().foot_frame_ids
    n = contacts.shape[0]
    if contacts.all():
        feet_w = np.zeros((n, N_LEGS, 3))
        p0, r0 = motion.position(0.0), pin.rpy.rpyToMatrix(motion.rpy(0.0))
        feet_w[:] = p0 + (r0 @ robot().foot_pos_base_init.T).T
        feet_w[:, :, 2] = FOOT_RADIUS
        feet_v = np.zeros_like(feet_w)
    else:
        margin = 480  # ticks of the same trot before and after, so every swing has two ends
        padded = trot_contacts(n + 2 * margin, start_tick=-margin)
        if not np.array_equal(padded[margin : margin + n], contacts):
            raise ValueError("synthesize supports all-stance or trot_contacts(n) tables")
        feet_w, feet_v = foot_trajectories(motion, padded, margin)
    q = pin.neutral(model)
    q[Q_JOINTS] = robot().q_init[Q_JOINTS]
    out = {key: [] for key in Truth._fields}
    for k in range(n):
        t = k * DT
        p, v, a = motion.position(t), motion.velocity(t), motion.acceleration(t)
        rpy, rpy_rate = motion.rpy(t), motion.rpy_rate(t)
        rot = pin.rpy.rpyToMatrix(rpy)
        omega_b = pin.rpy.computeRpyJacobian(rpy, pin.LOCAL) @ rpy_rate
        target_b = (feet_w[k] - p) @ rot  # rows: R^T (foot - base)
        # Leg IK (Newton, warm-started from the previous tick), base at the origin.
        for _ in range(30):
            pin.framesForwardKinematics(model, data, q)
            err = np.array([target_b[i] - data.oMf[fid].translation for i, fid in enumerate(foot_ids)])
            if np.abs(err).max() < 1e-12:
                break
            pin.computeJointJacobians(model, data, q)
            for i, fid in enumerate(foot_ids):
                jac = leg_jacobian(model, data, fid, i)
                q[7 + 3 * i : 10 + 3 * i] += np.linalg.solve(jac, err[i])
        else:
            raise RuntimeError(f"leg IK did not converge at tick {k}: residual {np.abs(err).max()}")
        pin.computeJointJacobians(model, data, q)
        # Relative foot velocity in the base frame: R^T (v_foot - v_base) - ω × r.
        rel_vel_b = (feet_v[k] - v) @ rot - np.cross(omega_b, target_b)
        v_joints = np.zeros(N_JOINTS)
        for i, fid in enumerate(foot_ids):
            jac = leg_jacobian(model, data, fid, i)
            v_joints[3 * i : 3 * i + 3] = np.linalg.solve(jac, rel_vel_b[i])
        out["pos_world"].append(p)
        out["world_R_base"].append(rot)
        out["rpy"].append(rpy)
        out["linvel_world"].append(v)
        out["linvel_b"].append(rot.T @ v)
        out["angvel_b"].append(omega_b)
        out["quat_xyzw"].append(pin.Quaternion(rot).coeffs().copy())
        out["acc_b"].append(rot.T @ (a + np.array([0.0, 0.0, GRAVITY])))
        out["q_joints"].append(q[Q_JOINTS].copy())
        out["v_joints"].append(v_joints)
        out["contacts"].append(contacts[k])
        out["feet_world"].append(feet_w[k])
    return Truth(**{key: np.array(val) for key, val in out.items()})


TROT_MOTION = BaseMotion(
    v0=(0.3, 0.05, 0.0),
    v_amp=(0.05, 0.04, 0.02),
    rpy0=(0.0, 0.0, 0.7),  # a yaw offset at the start
    rpy_amp=(0.03, 0.04, 0.15),
)
STAND_MOTION = BaseMotion(
    v_amp=(0.15, 0.1, 0.04),
    rpy0=(0.0, 0.0, 3.1),  # yaw crosses +π: the IMU's yaw jumps to -π
    rpy_amp=(0.05, 0.05, 0.1),
)
N_TROT = 2000  # ticks
N_STAND = 1000


@functools.cache
def trot_truth() -> Truth:
    return synthesize(TROT_MOTION, trot_contacts(N_TROT))


@functools.cache
def stand_truth() -> Truth:
    return synthesize(STAND_MOTION, np.ones((N_STAND, N_LEGS), dtype=bool))


class Noise(NamedTuple):
    """Standard deviations of white sensor noise, plus a constant accelerometer bias."""

    gyro: float = 0.0  # radians/second
    acc: float = 0.0  # metres/second²
    q_joints: float = 0.0  # radians
    v_joints: float = 0.0  # radians/second
    acc_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)  # metres/second², base frame


def run(
    truth: Truth,
    config: EstimatorConfig | None = None,
    noise: Noise | None = None,
    rng: np.random.Generator | None = None,
) -> tuple[list[EstimatedState], Estimator]:
    """Reset on tick 0, update on ticks 1..n-1; return the states of ticks 1..n-1."""
    estimator = Estimator(robot(), config or PointFeet(), dt=DT)
    noise = noise or Noise()
    rng = rng or np.random.default_rng(0)
    bias = np.asarray(noise.acc_bias)

    def noisy(k: int) -> Measurement:
        m = truth.measurement(k)
        return Measurement(
            m.imu_quat_xyzw,
            m.imu_gyro_b + noise.gyro * rng.standard_normal(3),
            m.imu_acc_b + bias + noise.acc * rng.standard_normal(3),
            m.q_joints + noise.q_joints * rng.standard_normal(N_JOINTS),
            m.v_joints + noise.v_joints * rng.standard_normal(N_JOINTS),
        )

    estimator.reset(noisy(0))
    states = [
        estimator.update(noisy(k), truth.contacts[k], truth.ground_truth(k)) for k in range(1, len(truth.contacts))
    ]
    return states, estimator


def yaw_rot(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def truth_linvel_h(truth: Truth) -> np.ndarray:
    """(n, 3) true base velocity in the horizontal frame."""
    return np.array([yaw_rot(rpy[2]).T @ v for rpy, v in zip(truth.rpy, truth.linvel_world, strict=True)])


# ------------------------------------------------------------------------------------------------
def test_synthetic_truth_is_consistent():
    """The test data itself: stance feet still on the ground, IK exact, kinematics = truth."""
    truth = trot_truth()
    model, data = robot().model, robot().model.createData()
    for k in (0, 250, 1234):
        q = np.concatenate((truth.pos_world[k], truth.quat_xyzw[k], truth.q_joints[k]))
        v = np.concatenate((truth.linvel_b[k], truth.angvel_b[k], truth.v_joints[k]))
        pin.forwardKinematics(model, data, q, v)
        for leg, fid in enumerate(robot().foot_frame_ids):
            foot = pin.updateFramePlacement(model, data, fid).translation
            np.testing.assert_allclose(foot, truth.feet_world[k, leg], atol=1e-10)
            foot_vel = pin.getFrameVelocity(model, data, fid, pin.LOCAL_WORLD_ALIGNED).linear
            if truth.contacts[k, leg]:
                assert foot[2] == pytest.approx(FOOT_RADIUS)
                np.testing.assert_allclose(foot_vel, 0.0, atol=1e-9)
    # Both trot diagonals appear, and the feet do move over the run.
    assert truth.contacts[:, 0].any() and not truth.contacts[:, 0].all()
    assert np.ptp(truth.feet_world[:, 0, 0]) > 0.3


def test_attitude_and_rates_from_imu_with_yaw_offset_removed():
    truth = trot_truth()
    states, _ = run(truth)
    yaw0 = truth.rpy[0, 2]
    assert abs(yaw0) > 0.5  # the test starts with a real offset
    for k in (1, 100, 999, N_TROT - 1):
        state = states[k - 1]
        np.testing.assert_allclose(state.base_rpy[:2], truth.rpy[k, :2], atol=1e-12)
        assert state.base_rpy[2] == pytest.approx(truth.rpy[k, 2] - yaw0, abs=1e-12)
        np.testing.assert_allclose(state.world_R_base, yaw_rot(-yaw0) @ truth.world_R_base[k], atol=1e-12)
        np.testing.assert_allclose(state.base_angvel_b, truth.angvel_b[k], atol=1e-15)
        np.testing.assert_array_equal(state.q_joints, truth.q_joints[k])
        np.testing.assert_array_equal(state.v_joints, truth.v_joints[k])
    assert states[0].base_rpy[2] == pytest.approx(truth.rpy[1, 2] - yaw0, abs=1e-12)


def test_yaw_is_wrapped_across_pi():
    """Yaw 3.1 ± 0.1 rad crosses π: the relative yaw stays small and continuous, no 2π jump."""
    truth = stand_truth()
    imu_yaw = np.array([pin.rpy.matrixToRpy(rot)[2] for rot in truth.world_R_base])
    assert imu_yaw.min() < -3.0 < 3.0 < imu_yaw.max()  # the raw yaw does wrap
    states, _ = run(truth)
    rel_yaw = np.array([s.base_rpy[2] for s in states])
    np.testing.assert_allclose(rel_yaw, truth.rpy[1:, 2] - truth.rpy[0, 2], atol=1e-12)


def test_kinematic_velocity_equals_truth():
    """Each counting foot gives the exact base velocity when the feet are still."""
    truth = stand_truth()
    estimator = Estimator(robot(), PointFeet(), dt=DT)
    estimator.reset(truth.measurement(0))
    for k in range(1, 200):
        estimator.update(truth.measurement(k), truth.contacts[k])
        if k >= PointFeet().min_contact_ticks:
            assert estimator.n_kinematic_feet == 4
            np.testing.assert_allclose(estimator.base_linvel_kin_b, truth.linvel_b[k], atol=1e-9)
        else:
            assert estimator.n_kinematic_feet == 0
            assert estimator.base_linvel_kin_b is None


@pytest.mark.parametrize("truth_fn", [trot_truth, stand_truth], ids=["trot", "stand"])
def test_velocity_converges_clean_sensors(truth_fn):
    truth = truth_fn()
    states, _ = run(truth)
    settle = 300  # ticks: the estimate starts at zero, time constant ≈ 33 ms of stance
    est_b = np.array([s.base_linvel_b for s in states])[settle:]
    est_h = np.array([s.base_linvel_h for s in states])[settle:]
    np.testing.assert_allclose(est_b, truth.linvel_b[1 + settle :], atol=1e-3)
    np.testing.assert_allclose(est_h, truth_linvel_h(truth)[1 + settle :], atol=1e-3)
    if np.linalg.norm(truth.linvel_b[0]) > 0.1:  # the trot starts moving: it had to converge from zero
        assert np.linalg.norm(states[0].base_linvel_b - truth.linvel_b[1]) > 0.1


def test_velocity_within_tolerance_with_noisy_sensors():
    truth = trot_truth()
    noise = Noise(gyro=0.02, acc=0.2, q_joints=1e-3, v_joints=0.1)
    states, _ = run(truth, noise=noise, rng=np.random.default_rng(7))
    settle = 300
    err = np.array([s.base_linvel_b for s in states])[settle:] - truth.linvel_b[1 + settle :]
    assert np.abs(err).max() < VEL_TOL
    # And the filter does filter: its error is far below the raw kinematic velocity noise.
    assert np.sqrt((err**2).mean()) < 0.005


def test_height_from_stance_kinematics():
    for truth in (trot_truth(), stand_truth()):
        states, _ = run(truth)
        height = np.array([s.base_height for s in states])
        np.testing.assert_allclose(height, truth.pos_world[1:, 2], atol=HEIGHT_TOL)
        assert isinstance(states[0].base_height, float)


def test_constant_accelerometer_bias_stays_bounded():
    """The complementary filter's point: an IMU bias does not integrate away while feet touch."""
    truth = trot_truth()
    bias = Noise(acc_bias=(0.3, -0.25, 0.2))  # metres/second², a badly calibrated IMU
    states, _ = run(truth, noise=bias)
    err = np.linalg.norm(np.array([s.base_linvel_b for s in states]) - truth.linvel_b[1:], axis=1)
    # Predicted: α b dt / (1 - α) ≈ 0.014 m/s in stance + b · 20 ms ≈ 0.009 m/s per IMU-only window.
    assert err[300:].max() < 0.03
    assert err[-500:].max() < err[300:800].max() + 1e-3  # no growth over time
    # IMU-only integration (α = 1) drifts by ≈ |b| t (0.9 m/s after 2 s, plus its initial error).
    states_imu, _ = run(truth, PointFeet(alpha_velocity_min=1.0), noise=bias)
    drift = np.linalg.norm(states_imu[-1].base_linvel_b - truth.linvel_b[-1])
    assert drift > 0.5


def test_alpha_schedule_follows_contact_switches():
    truth = trot_truth()
    config = PointFeet()
    estimator = Estimator(robot(), config, dt=DT)
    estimator.reset(truth.measurement(0))
    since_switch = 0
    stance_ticks = np.zeros(N_LEGS, dtype=int)
    for k in range(1, 700):
        switched = k == 1 or not np.array_equal(truth.contacts[k], truth.contacts[k - 1])
        since_switch = 0 if switched else since_switch + 1
        estimator.update(truth.measurement(k), truth.contacts[k])
        expected = 1.0 if since_switch < 20 else config.alpha_velocity_min
        assert estimator.alpha_velocity == expected, f"tick {k}"
        # Feet count after min_contact_ticks of stance (this tick included).
        stance_ticks = np.where(truth.contacts[k], stance_ticks + 1, 0)
        assert estimator.n_kinematic_feet == np.count_nonzero(stance_ticks >= config.min_contact_ticks)
        if since_switch >= 20:
            assert estimator.n_kinematic_feet == 2  # a trot: the new diagonal counts by then


def test_moving_average_is_mean_of_last_window():
    truth = trot_truth()
    states, _ = run(truth)
    window = PointFeet().average_window
    vel_h = np.array([s.base_linvel_h for s in states])
    avg = np.array([s.base_linvel_h_avg for s in states])
    for i in (0, 10, window - 1, window, window + 1, 2 * window - 1, 2 * window + 3, len(states) - 1):
        expected = vel_h[max(0, i + 1 - window) : i + 1].mean(axis=0)
        np.testing.assert_allclose(avg[i], expected, rtol=0, atol=1e-14)
    # Over one gait period the average removes most of the 1.5 Hz oscillation.
    true_avg = truth_linvel_h(truth)[-window:].mean(axis=0)
    np.testing.assert_allclose(avg[-1], true_avg, atol=2e-3)


def test_ground_truth_mode_returns_truth():
    truth = trot_truth()
    states, _ = run(truth, PointFeet(ground_truth=True), noise=Noise(acc_bias=(5.0, 5.0, 5.0)))
    yaw0 = truth.rpy[0, 2]
    vel_h = truth_linvel_h(truth)
    for k in (1, 5, 700, N_TROT - 1):
        state = states[k - 1]
        np.testing.assert_allclose(state.base_linvel_b, truth.linvel_b[k], atol=1e-12)
        np.testing.assert_allclose(state.base_linvel_h, vel_h[k], atol=1e-12)
        np.testing.assert_allclose(state.base_angvel_b, truth.angvel_b[k], atol=0)
        np.testing.assert_allclose(state.world_R_base, yaw_rot(-yaw0) @ truth.world_R_base[k], atol=1e-12)
        np.testing.assert_allclose(state.base_rpy[:2], truth.rpy[k, :2], atol=1e-12)
        assert state.base_rpy[2] == pytest.approx(truth.rpy[k, 2] - yaw0, abs=1e-12)
        assert state.base_height == truth.pos_world[k, 2]
    window = PointFeet().average_window
    np.testing.assert_allclose(states[-1].base_linvel_h_avg, vel_h[-window:].mean(axis=0), atol=1e-14)


def test_ground_truth_mode_requires_truth():
    truth = stand_truth()
    estimator = Estimator(robot(), PointFeet(ground_truth=True), dt=DT)
    estimator.reset(truth.measurement(0))
    with pytest.raises(ValueError, match="ground_truth: expected .* got None"):
        estimator.update(truth.measurement(1), truth.contacts[1])
    with pytest.raises(ValueError, match="expected 4 items .* got 3"):
        estimator.update(truth.measurement(1), truth.contacts[1], truth.ground_truth(1)[:3])
    bad = truth.ground_truth(1)._replace(base_linvel_world=np.zeros(4))
    with pytest.raises(ValueError, match=r"base_linvel_world: expected shape \(3,\), got \(4,\)"):
        estimator.update(truth.measurement(1), truth.contacts[1], bad)


@pytest.mark.parametrize(
    ("field", "bad", "expected", "got"),
    [
        ("imu_quat_xyzw", np.zeros(3), r"\(4,\)", r"\(3,\)"),
        ("imu_gyro_b", np.zeros((3, 1)), r"\(3,\)", r"\(3, 1\)"),
        ("imu_acc_b", np.zeros(2), r"\(3,\)", r"\(2,\)"),
        ("q_joints", np.zeros(19), r"\(12,\)", r"\(19,\)"),
        ("v_joints", np.zeros(18), r"\(12,\)", r"\(18,\)"),
    ],
)
def test_bad_measurement_shapes_raise(field, bad, expected, got):
    truth = stand_truth()
    estimator = Estimator(robot(), PointFeet(), dt=DT)
    estimator.reset(truth.measurement(0))
    measurement = truth.measurement(1)._replace(**{field: bad})
    with pytest.raises(ValueError, match=f"{field}: expected shape {expected}, got {got}"):
        estimator.update(measurement, truth.contacts[1])


def test_bad_contacts_quaternion_and_order_raise():
    truth = stand_truth()
    estimator = Estimator(robot(), PointFeet(), dt=DT)
    with pytest.raises(RuntimeError, match="before reset"):
        estimator.update(truth.measurement(1), truth.contacts[1])
    estimator.reset(truth.measurement(0))
    with pytest.raises(ValueError, match=r"contacts: expected shape \(4,\), got \(2,\)"):
        estimator.update(truth.measurement(1), np.ones(2, dtype=bool))
    zero_quat = truth.measurement(1)._replace(imu_quat_xyzw=np.zeros(4))
    with pytest.raises(ValueError, match="imu_quat_xyzw: expected a non-zero finite quaternion"):
        estimator.update(zero_quat, truth.contacts[1])
    with pytest.raises(ValueError, match=r"q_joints: expected shape \(12,\), got \(3,\)"):
        estimator.reset(truth.measurement(0)._replace(q_joints=np.zeros(3)))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"alpha_velocity_min": 1.2}, r"alpha_velocity_min: expected in \(0, 1\], got 1.2"),
        ({"alpha_height": 1.0}, r"alpha_height: expected in \[0, 1\), got 1.0"),
        ({"min_contact_ticks": 0}, "min_contact_ticks: expected >= 1, got 0"),
        ({"average_window": 0}, "average_window: expected >= 1, got 0"),
    ],
)
def test_bad_config_raises(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Estimator(robot(), PointFeet(**kwargs))


def test_returned_arrays_are_copies():
    truth = stand_truth()
    estimator = Estimator(robot(), PointFeet(), dt=DT)
    estimator.reset(truth.measurement(0))
    measurement = truth.measurement(1)
    gyro_before = measurement.imu_gyro_b.copy()
    first = estimator.update(measurement, truth.contacts[1])
    snapshot = [np.array(a, copy=True) for a in first]
    first.base_angvel_b[:] = 99.0  # the caller owns its arrays
    np.testing.assert_array_equal(measurement.imu_gyro_b, gyro_before)
    estimator.update(truth.measurement(2), truth.contacts[2])
    for field, before, after in zip(EstimatedState._fields, snapshot, first, strict=True):
        if field != "base_angvel_b":
            np.testing.assert_array_equal(after, before, err_msg=field)


def test_rpy_helpers_round_trip():
    rpy = np.array([0.1, -0.3, 2.9])
    rotation = rpy_to_matrix(rpy)
    np.testing.assert_allclose(rotation, yaw_rot(2.9) @ pin.rpy.rpyToMatrix(0.1, -0.3, 0.0), atol=1e-15)
    np.testing.assert_allclose(matrix_to_rpy(rotation), rpy, atol=1e-14)
    with pytest.raises(ValueError, match=r"rotation: expected shape \(3, 3\), got \(9,\)"):
        matrix_to_rpy(np.eye(3).ravel())
    with pytest.raises(ValueError, match=r"rpy: expected shape \(3,\), got \(2,\)"):
        rpy_to_matrix(np.zeros(2))


def test_non_finite_readings_are_bad_input_but_a_broken_filter_state_is_a_controller_error():
    truth = stand_truth()
    estimator = Estimator(robot(), PointFeet(), dt=DT)
    estimator.reset(truth.measurement(0))
    nan_acc = truth.measurement(1)._replace(imu_acc_b=np.array([0.0, np.nan, 9.81]))
    with pytest.raises(ValueError, match=r"measurement\.imu_acc_b: expected finite values"):
        estimator.update(nan_acc, truth.contacts[1])
    # Finite readings whose rotated sum overflows: the filter state, not the input, broke down.
    tilt = np.array([np.sin(np.pi / 8), 0.0, 0.0, np.cos(np.pi / 8)])  # 45° about x
    huge = truth.measurement(1)._replace(imu_quat_xyzw=tilt, imu_acc_b=np.full(3, 1.7e308))
    with pytest.raises(ControllerError, match="estimator state is not finite after a finite measurement"):
        estimator.update(huge, truth.contacts[1])
    gt = Estimator(robot(), PointFeet(ground_truth=True), dt=DT)
    gt.reset(truth.measurement(0))
    bad = truth.ground_truth(1)._replace(base_linvel_world=np.array([np.nan, 0.0, 0.0]))
    with pytest.raises(ValueError, match=r"ground_truth\.base_linvel_world: expected finite values"):
        gt.update(truth.measurement(1), truth.contacts[1], bad)
