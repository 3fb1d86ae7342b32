"""Tests of the whole-body controller (IK + QP + compensation) with real pinocchio and OSQP."""

from __future__ import annotations

import functools
import importlib.util
import pathlib

import numpy as np
import pinocchio as pin
import pytest

from controllers.config import CONTROL_TICK, GRAVITY, N_LEGS, WBCConfig
from controllers.errors import ControllerError
from controllers.robot import Q_JOINTS, V_BASE, V_JOINTS, RobotModel
from controllers.wbc import (
    TASK_BASE_ANG,
    TASK_BASE_LIN,
    TASK_FEET,
    WBCSolverSettings,
    WholeBodyController,
)

DT = CONTROL_TICK  # seconds per control tick
FD_STEP = 1e-6  # first differences; error ≈ step² + eps/step ≈ 1e-10
FD2_STEP = 1e-4  # second differences; error ≈ step² + eps/step² ≈ 1e-8
ZERO3 = np.zeros(3)
ALL_STANCE = np.ones(N_LEGS, dtype=bool)
TROT_FL_HR = np.array([True, False, False, True])
OSQP_EVERY_TICK = WBCSolverSettings(closed_form_when_inactive=False)


@functools.cache
def robot() -> RobotModel:
    return RobotModel.load()


def weight_share(contacts: np.ndarray) -> np.ndarray:
    """MPC-like forces (12,): the weight shared by the stance feet, vertical."""
    f = np.zeros((N_LEGS, 3))
    f[contacts, 2] = robot().mass * GRAVITY / contacts.sum()
    return f.ravel()


def standing_tick(wbc: WholeBodyController, f_mpc: np.ndarray | None = None):
    feet = robot().foot_pos_base_init
    zeros = np.zeros((N_LEGS, 3))
    f = weight_share(ALL_STANCE) if f_mpc is None else f_mpc
    return wbc.compute(ZERO3, ZERO3, ZERO3, ALL_STANCE, feet, zeros, zeros, ZERO3, f)


def ik_configuration(q_joints: np.ndarray, roll: float = 0.0, pitch: float = 0.0) -> np.ndarray:
    """Pinocchio q (19,) of the IK: base at the origin, orientation R(roll, pitch, 0)."""
    q = np.array(robot().q_init)
    q[3:7] = pin.Quaternion(pin.rpy.rpyToMatrix(roll, pitch, 0.0)).coeffs()
    q[Q_JOINTS] = q_joints
    return q


def contact_jacobian(q: np.ndarray) -> np.ndarray:
    """Stacked LOCAL_WORLD_ALIGNED foot Jacobians (12, 18), computed independently."""
    model = robot().model
    data = model.createData()
    pin.computeJointJacobians(model, data, q)
    pin.framesForwardKinematics(model, data, q)
    rows = [pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)[:3] for fid in robot().foot_frame_ids]
    return np.vstack(rows)


def feet_positions(q: np.ndarray) -> np.ndarray:
    model = robot().model
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    return np.array([data.oMf[fid].translation for fid in robot().foot_frame_ids])


def assert_in_pyramid(forces: np.ndarray, contacts: np.ndarray, config: WBCConfig, tol: float = 1e-6) -> None:
    f = forces.reshape(N_LEGS, 3)
    assert np.all(f[~contacts] == 0.0)
    fx, fy, fz = f[contacts].T
    assert np.all(fz >= -tol) and np.all(fz <= config.fz_max + tol)
    assert np.all(np.abs(fx) <= config.mu * fz + tol)
    assert np.all(np.abs(fy) <= config.mu * fz + tol)


def qp_cost(out, config: WBCConfig) -> float:
    return config.q1 * out.delta_qddot_base @ out.delta_qddot_base + config.q2 * out.delta_f @ out.delta_f


def swinging_legs_run(compensation: bool, solver: WBCSolverSettings, n_ticks: int = 300) -> list:
    """Trot stance FL+HR, FR and HL swung fast (3 cm, 4 Hz in x and z: ≈0.75 m/s, ≈19 m/s²)."""
    config = WBCConfig(compensation=compensation)
    wbc = WholeBodyController(robot(), config, solver)
    p0 = robot().foot_pos_base_init
    omega, amp = 2.0 * np.pi * 4.0, 0.03
    swing = ~TROT_FL_HR
    outputs = []
    for k in range(1, n_ticks + 1):
        t = k * DT
        pos, vel, acc = p0.copy(), np.zeros((N_LEGS, 3)), np.zeros((N_LEGS, 3))
        for axis in (0, 2):
            pos[swing, axis] += amp * np.sin(omega * t)
            vel[swing, axis] = amp * omega * np.cos(omega * t)
            acc[swing, axis] = -amp * omega**2 * np.sin(omega * t)
        outputs.append(wbc.compute(ZERO3, ZERO3, ZERO3, TROT_FL_HR, pos, vel, acc, ZERO3, weight_share(TROT_FL_HR)))
    return outputs


# ---------------------------------------------------------------------- kinematics
def test_task_jacobian_and_drift_match_finite_differences():
    rng = np.random.default_rng(0)
    model = robot().model
    wbc = WholeBodyController(robot())
    q = ik_configuration(robot().q_init[Q_JOINTS] + 0.2 * rng.standard_normal(12), roll=0.1, pitch=-0.08)
    v = rng.standard_normal(model.nv)
    kin = wbc.task_kinematics(q, v)

    def tasks(qq: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        rot = pin.Quaternion(qq[3:7]).toRotationMatrix()
        return qq[0:3].copy(), rot, feet_positions(qq).ravel()

    np.testing.assert_allclose(kin.feet_pos, feet_positions(q), atol=1e-12)
    jac_fd = np.zeros_like(kin.jacobian)
    for j in range(model.nv):
        dv = np.zeros(model.nv)
        dv[j] = FD_STEP
        pos_p, rot_p, feet_p = tasks(pin.integrate(model, q, dv))
        pos_m, rot_m, feet_m = tasks(pin.integrate(model, q, -dv))
        jac_fd[TASK_BASE_LIN, j] = (pos_p - pos_m) / (2 * FD_STEP)
        jac_fd[TASK_BASE_ANG, j] = pin.log3(rot_p @ rot_m.T) / (2 * FD_STEP)  # world angular velocity
        jac_fd[TASK_FEET, j] = (feet_p - feet_m) / (2 * FD_STEP)
    np.testing.assert_allclose(kin.jacobian, jac_fd, atol=1e-7)

    # Along q(t) = q ⊕ t v the velocity v is constant (q̈ = 0), so the second derivative of the
    # task positions is J̇ v.
    pos_p, _, feet_p = tasks(pin.integrate(model, q, FD2_STEP * v))
    pos_0, _, feet_0 = tasks(q)
    pos_m, _, feet_m = tasks(pin.integrate(model, q, -FD2_STEP * v))
    np.testing.assert_allclose(kin.drift[TASK_FEET], (feet_p - 2 * feet_0 + feet_m) / FD2_STEP**2, atol=1e-5)
    np.testing.assert_allclose(kin.drift[TASK_BASE_LIN], (pos_p - 2 * pos_0 + pos_m) / FD2_STEP**2, atol=1e-5)
    np.testing.assert_array_equal(kin.drift[TASK_BASE_ANG], 0.0)


# ---------------------------------------------------------------------- standing
@pytest.mark.parametrize("solver", [WBCSolverSettings(), OSQP_EVERY_TICK], ids=["closed-form", "osqp"])
def test_standing_keeps_q_init_and_balances_the_weight(solver):
    config = WBCConfig()
    wbc = WholeBodyController(robot(), config, solver)
    for _ in range(20):
        out = standing_tick(wbc)
    assert out.qp_success and out.qp_status == "solved"
    q_init_joints = robot().q_init[Q_JOINTS]
    np.testing.assert_allclose(out.q_des, q_init_joints, atol=1e-12)
    np.testing.assert_allclose(out.v_des, 0.0, atol=1e-12)
    np.testing.assert_array_equal(out.f_comp, 0.0)  # at rest nothing to compensate
    assert_in_pyramid(out.f_qp, ALL_STANCE, config)

    # Independent dynamics at the IK configuration (base level at the origin, at rest).
    model = robot().model
    data = model.createData()
    q = ik_configuration(q_init_joints)
    jc = contact_jacobian(q)
    tau_id = pin.rnea(model, data, q, np.zeros(model.nv), out.qddot) - jc.T @ out.f_qp
    np.testing.assert_allclose(tau_id[V_BASE], 0.0, atol=1e-5)  # the QP's equality rows (eq. 8)
    np.testing.assert_allclose(out.tau_ff, tau_id[V_JOINTS], atol=1e-9)

    # Close to plain gravity compensation of the MPC forces: the QP moves little.
    gravity = pin.computeGeneralizedGravity(model, data, q)
    static = gravity[V_JOINTS] - jc[:, V_JOINTS].T @ weight_share(ALL_STANCE)
    np.testing.assert_allclose(out.tau_ff, static, atol=0.02)
    assert np.abs(out.tau_ff).max() > 0.3  # knees carry the weight
    np.testing.assert_allclose(out.f_qp.reshape(N_LEGS, 3).sum(axis=0), [0, 0, robot().mass * GRAVITY], atol=0.05)


def test_closed_form_equals_osqp_when_no_pyramid_row_is_active():
    runs = {}
    for name, solver in (("closed", WBCSolverSettings()), ("osqp", OSQP_EVERY_TICK)):
        wbc = WholeBodyController(robot(), WBCConfig(), solver)
        runs[name] = [standing_tick(wbc, weight_share(ALL_STANCE) + 0.3) for _ in range(5)]
    for closed, osqp_out in zip(runs["closed"], runs["osqp"], strict=True):
        assert closed.qp_iterations == 0 and osqp_out.qp_iterations > 0
        np.testing.assert_allclose(closed.f_qp, osqp_out.f_qp, atol=1e-3)
        np.testing.assert_allclose(closed.delta_qddot_base, osqp_out.delta_qddot_base, atol=1e-3)


def test_active_pyramid_runs_osqp_and_caps_the_normal_force():
    config = WBCConfig()
    wbc = WholeBodyController(robot(), config)
    f_mpc = weight_share(ALL_STANCE)
    f_mpc[2] = 50.0  # above fz_max = 35 N on FL
    out = standing_tick(wbc, f_mpc)
    assert out.qp_success and out.qp_iterations > 0
    assert_in_pyramid(out.f_qp, ALL_STANCE, config, tol=1e-3)
    assert out.f_qp[2] == pytest.approx(config.fz_max, abs=1e-2)
    model = robot().model
    q = ik_configuration(robot().q_init[Q_JOINTS])
    residual = pin.rnea(model, model.createData(), q, np.zeros(model.nv), out.qddot) - contact_jacobian(q).T @ out.f_qp
    np.testing.assert_allclose(residual[V_BASE], 0.0, atol=1e-3)


# ---------------------------------------------------------------------- swing foot
def test_swing_foot_target_is_reached_and_v_des_is_consistent():
    wbc = WholeBodyController(robot())
    contacts = np.array([False, True, True, True])
    target = robot().foot_pos_base_init.copy()
    target[0] += (0.01, 0.0, 0.0)  # FL 1 cm forward
    zeros = np.zeros((N_LEGS, 3))
    f_mpc = weight_share(contacts)
    for _ in range(5):
        out = wbc.compute(ZERO3, ZERO3, ZERO3, contacts, target, zeros, zeros, ZERO3, f_mpc)
    np.testing.assert_allclose(feet_positions(ik_configuration(out.q_des)), target, atol=1e-9)
    np.testing.assert_allclose(out.v_des, 0.0, atol=1e-9)
    assert out.f_qp[0:3].tolist() == [0.0, 0.0, 0.0]  # a swing foot pushes nothing

    # A moving target: q_des follows it, v_des is its time derivative and maps to its velocity.
    omega, amp = 2.0 * np.pi * 2.0, 0.02
    q_prev = out.q_des
    for k in range(1, 101):
        t = k * DT
        pos, vel, acc = target.copy(), zeros.copy(), zeros.copy()
        pos[0, 0] += amp * np.sin(omega * t)
        vel[0, 0] = amp * omega * np.cos(omega * t)
        acc[0, 0] = -amp * omega**2 * np.sin(omega * t)
        out = wbc.compute(ZERO3, ZERO3, ZERO3, contacts, pos, vel, acc, ZERO3, f_mpc)
        q_fd = (out.q_des - q_prev) / DT
        q_prev = out.q_des
    q_cmd = ik_configuration(out.q_des)
    np.testing.assert_allclose(feet_positions(q_cmd), pos, atol=1e-7)
    foot_vel = contact_jacobian(q_cmd)[:, V_JOINTS] @ out.v_des
    np.testing.assert_allclose(foot_vel, vel.ravel(), atol=2e-3)
    np.testing.assert_allclose(q_fd, out.v_des, atol=0.05 * np.abs(out.v_des).max())


def test_stance_feet_stay_on_their_targets_when_the_base_is_tilted():
    wbc = WholeBodyController(robot())
    feet = robot().foot_pos_base_init
    zeros = np.zeros((N_LEGS, 3))
    rpy = np.array([0.05, -0.04, 1.0])  # yaw is ignored
    for _ in range(5):
        out = wbc.compute(rpy, ZERO3, ZERO3, ALL_STANCE, feet, zeros, zeros, ZERO3, weight_share(ALL_STANCE))
    # Eq. 2 carries the orientation task: q_des puts the feet on their targets with a level
    # base, to first order in the tilt (second order: |tilt|² |r| / 2 ≈ 0.6 mm here).
    level = feet_positions(ik_configuration(out.q_des))
    tilted = feet_positions(ik_configuration(out.q_des, roll=0.05, pitch=-0.04))
    np.testing.assert_allclose(level, feet, atol=1e-3)
    assert np.abs(tilted - feet).max() > 5 * np.abs(level - feet).max()
    assert out.qp_success
    qdd_ik_base = out.qddot[V_BASE] - out.delta_qddot_base
    np.testing.assert_allclose(qdd_ik_base[3:5], [-0.5, 0.4], rtol=0.05)  # Kp · (-tilt): levels the base


# ---------------------------------------------------------------------- compensation
def equilibrium_offset(outputs: list) -> np.ndarray:
    """Per tick, |left - right| of eq. 8 at δ = 0: S(M q̈_IK + h) - S J_cᵀ (f_MPC + f_comp), pinocchio's own.

    Evaluated, as the WBC does, at the commanded state before the tick (the previous q_des,
    v_des; base level at the origin and still in these runs).
    """
    model = robot().model
    data = model.createData()
    q_joints, v_joints = robot().q_init[Q_JOINTS], np.zeros(12)
    offsets = []
    for out in outputs:
        q = ik_configuration(q_joints)
        v = np.zeros(model.nv)
        v[V_JOINTS] = v_joints
        qdd_ik = out.qddot.copy()
        qdd_ik[V_BASE] -= out.delta_qddot_base
        f0 = out.f_qp - out.delta_f
        residual = pin.rnea(model, data, q, v, qdd_ik) - contact_jacobian(q).T @ f0
        offsets.append(np.linalg.norm(residual[V_BASE]))
        q_joints, v_joints = out.q_des, out.v_des
    return np.array(offsets)


@pytest.mark.parametrize("solver", [WBCSolverSettings(), OSQP_EVERY_TICK], ids=["closed-form", "osqp"])
def test_compensation_starts_the_qp_closer_to_equilibrium(solver):
    """Paper §III-B: with f_comp the two sides of eq. 8 nearly agree before the QP, so (δq̈, δf) are lower."""
    on, off = swinging_legs_run(True, solver), swinging_legs_run(False, solver)
    config = WBCConfig()
    assert all(o.qp_success for o in on + off)
    for a, b in zip(on, off, strict=True):
        np.testing.assert_array_equal(a.q_des, b.q_des)  # the IK does not depend on eq. 9
    assert all(not o.f_comp.any() for o in off)
    for out in on:
        assert_in_pyramid(out.f_qp, TROT_FL_HR, config, tol=1e-3)
        assert not out.f_comp[3:9].any()  # swing feet get no compensation
    # The leg inertia and nonlinear effects the centroidal MPC ignores are what f_comp takes
    # out of the offset: on every tick it keeps less than a tenth of it.
    assert np.all(equilibrium_offset(on) < 0.1 * equilibrium_offset(off))
    # Hence the QP's corrections are smaller (once the legs swing).
    assert np.mean([qp_cost(o, config) for o in on[50:]]) < np.mean([qp_cost(o, config) for o in off[50:]])


def test_compensation_term_matches_its_definition():
    """f_comp reproduces C_u + M_u q̈_IK,a through the stance feet (eq. 9), with 3 stance feet."""
    contacts = np.array([True, True, True, False])
    wbc = WholeBodyController(robot())
    p0 = robot().foot_pos_base_init
    zeros = np.zeros((N_LEGS, 3))
    vel, acc = zeros.copy(), zeros.copy()
    vel[3] = (0.5, 0.0, 0.4)
    acc[3] = (5.0, 0.0, -8.0)
    q_before = ik_configuration(wbc.q_cmd)
    out = wbc.compute(ZERO3, ZERO3, ZERO3, contacts, p0, vel, acc, ZERO3, weight_share(contacts))
    model = robot().model
    data = model.createData()
    v = np.zeros(model.nv)
    qdd_a = np.zeros(model.nv)
    qdd_a[V_JOINTS] = out.qddot[V_JOINTS]
    # C + M_u q̈_a = rnea(q, v, [0; q̈_a]) - g; v = 0 here (first tick from rest).
    target = pin.rnea(model, data, q_before, v, qdd_a) - pin.computeGeneralizedGravity(model, data, q_before)
    jc = contact_jacobian(q_before)
    np.testing.assert_allclose(jc[:, V_BASE].T @ out.f_comp, target[V_BASE], atol=1e-4)
    assert np.abs(target[V_BASE]).max() > 0.1


# ---------------------------------------------------------------------- failures and inputs
def test_failed_qp_does_not_raise_and_falls_back():
    config = WBCConfig()
    wbc = WholeBodyController(robot(), config, WBCSolverSettings(max_iter=1, closed_form_when_inactive=False))
    f_mpc = weight_share(ALL_STANCE)
    f_mpc[2] = 50.0
    out = standing_tick(wbc, f_mpc)
    assert not out.qp_success
    assert out.qp_status != "solved" and out.qp_iterations == 1
    assert wbc.n_qp_failures == 1
    np.testing.assert_array_equal(out.delta_qddot_base, 0.0)
    assert_in_pyramid(out.f_qp, ALL_STANCE, config)
    assert out.f_qp[2] == config.fz_max
    assert np.isfinite(out.tau_ff).all()
    np.testing.assert_allclose(out.q_des, robot().q_init[Q_JOINTS], atol=1e-12)  # the IK is unaffected


def test_reset_replays_bit_identically():
    wbc = WholeBodyController(robot(), solver=OSQP_EVERY_TICK)

    def episode():
        wbc.reset(robot().q_init[Q_JOINTS])
        return [standing_tick(wbc, weight_share(ALL_STANCE) + 0.1 * k) for k in range(5)]

    first, second = episode(), episode()
    for a, b in zip(first, second, strict=True):
        for name in ("q_des", "v_des", "tau_ff", "f_qp", "qddot"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
        assert a.qp_iterations == b.qp_iterations


def test_invalid_inputs_raise_value_error():
    wbc = WholeBodyController(robot())
    feet = robot().foot_pos_base_init
    zeros = np.zeros((N_LEGS, 3))
    with pytest.raises(ValueError, match="feet_pos_h"):
        wbc.compute(ZERO3, ZERO3, ZERO3, ALL_STANCE, feet[:3], zeros, zeros, ZERO3, weight_share(ALL_STANCE))
    with pytest.raises(ValueError, match="contacts"):
        wbc.compute(ZERO3, ZERO3, ZERO3, ALL_STANCE[:2], feet, zeros, zeros, ZERO3, weight_share(ALL_STANCE))
    with pytest.raises(ValueError, match="non-finite"):
        wbc.compute(np.array([np.nan, 0, 0]), ZERO3, ZERO3, ALL_STANCE, feet, zeros, zeros, ZERO3, np.zeros(12))
    with pytest.raises(ValueError, match="fz_max"):
        WholeBodyController(robot(), WBCConfig(fz_max=-1.0))
    with pytest.raises(ValueError, match="q_joints"):
        wbc.reset(np.zeros(3))


def test_a_numerical_breakdown_is_a_controller_error_and_bad_input_a_value_error():
    wbc = WholeBodyController(robot())
    feet = robot().foot_pos_base_init
    zeros = np.zeros((N_LEGS, 3))
    f_mpc = weight_share(ALL_STANCE)
    with pytest.raises(ValueError, match=r"non-finite input to WholeBodyController.compute: base_angvel_b"):
        wbc.compute(ZERO3, ZERO3, np.array([0.0, np.nan, 0.0]), ALL_STANCE, feet, zeros, zeros, ZERO3, f_mpc)
    # Finite but absurd rates: the centripetal terms of the feet overflow inside pinocchio.
    with pytest.raises(ControllerError, match="IK right-hand side is not finite for finite inputs"):
        wbc.compute(ZERO3, ZERO3, np.full(3, 1e200), ALL_STANCE, feet, zeros, zeros, ZERO3, f_mpc)


# ---------------------------------------------------------------------- script
def test_bench_script_smoke():
    path = pathlib.Path(__file__).resolve().parents[1] / "scripts" / "bench_wbc.py"
    spec = importlib.util.spec_from_file_location("bench_wbc", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    results = module.main(["--ticks", "40", "--warmup", "5"])
    assert set(results) >= {"total", "ik", "qp"}
    assert all(r["median_us"] > 0 for r in results.values())
