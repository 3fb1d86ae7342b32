"""Gait table, footstep heuristic (paper eq. 11) and swing trajectories against hand-computed truth."""

import numpy as np
import pytest

from controllers.config import GaitConfig, PlannerConfig, SwingConfig
from controllers.dimensions import FOOT_RADIUS
from controllers.footsteps import FootstepPlanner, base_displacement
from controllers.gait import Gait
from controllers.swing import SwingTrajectories, bump, quintic_coefficients, quintic_eval


def test_trot_table_rolls_and_times_phases():
    gait = Gait(GaitConfig())
    assert gait.table.shape == (24, 4)
    np.testing.assert_array_equal(gait.contacts_now(), [True, False, False, True])
    for _ in range(12):
        gait.advance()
    np.testing.assert_array_equal(gait.contacts_now(), [False, True, True, False])
    # Row 12 + 5 ms: FL, HR started swinging 5 ms ago; FR, HL started stance 5 ms ago.
    elapsed, duration = gait.phase(0.005)
    np.testing.assert_allclose(elapsed, 0.005)
    np.testing.assert_allclose(duration, 0.24)
    np.testing.assert_array_equal(gait.rows_until_touchdown(), [12, 0, 0, 12])
    horizon = gait.horizon(24)
    assert horizon[0].tolist() == [False, True, True, False]
    assert horizon[12].tolist() == [True, False, False, True]


def test_bad_gait_pattern_is_rejected():
    with pytest.raises(ValueError, match="shape"):
        Gait(GaitConfig(pattern=((1, 0, 1),)))


def test_heuristic_matches_eq_11_by_hand():
    cfg = PlannerConfig()
    planner = FootstepPlanner(cfg, np.full(4, 0.24))
    v = np.array([0.4, -0.1, 0.0])
    v_ref = np.array([0.5, 0.0, 0.3])
    # FL by hand: T/2 v + k (v - v_ref) + 0.5 sqrt(h/g) (v x w_ref)
    gain = 0.5 * np.sqrt(0.244 / 9.81)
    expected_x = 0.12 * 0.4 + 0.03 * (0.4 - 0.5) + gain * (-0.1 * 0.3)
    expected_y = 0.12 * -0.1 + 0.03 * (-0.1 - 0.0) + gain * (-0.4 * 0.3)
    offsets = planner.heuristic_offsets(v, v_ref)
    np.testing.assert_allclose(offsets[0], [expected_x, expected_y], atol=1e-12)
    # Landing now: the target is shoulder + offset.
    targets = planner.touchdown_targets(np.zeros(4), v, v_ref)
    np.testing.assert_allclose(targets[0], np.array(cfg.shoulders_xy[0]) + offsets[0], atol=1e-12)


def test_heuristic_offset_is_clamped():
    planner = FootstepPlanner(PlannerConfig(), np.full(4, 0.24))
    offsets = planner.heuristic_offsets(np.array([3.0, -3.0, 0.0]), np.zeros(3))
    np.testing.assert_allclose(offsets[:, 0], 0.155)
    np.testing.assert_allclose(offsets[:, 1], -0.155)


def test_a_residual_cannot_move_a_target_beyond_the_clamp():
    # The heuristic's offset + the residual, then the clamp: a residual pushing outward from a
    # clamped heuristic changes nothing, one pulling inward moves the target from the limit.
    planner = FootstepPlanner(PlannerConfig(), np.full(4, 0.24))
    v, v_ref = np.array([3.0, -3.0, 0.0]), np.zeros(3)  # both axes far beyond the clamp
    outward = np.tile([0.05, -0.05], (4, 1))
    np.testing.assert_array_equal(planner.heuristic_offsets(v, v_ref, outward), planner.heuristic_offsets(v, v_ref))
    raw = 0.12 * 3.0 + 0.03 * 3.0  # T/2 v + k (v - v_ref): 0.45 m forward
    inward = np.tile([-(raw - 0.155) - 0.02, 0.0], (4, 1))  # brings x 0.02 m inside the limit
    np.testing.assert_allclose(planner.heuristic_offsets(v, v_ref, inward)[:, 0], 0.135, atol=1e-12)
    targets = planner.touchdown_targets(np.zeros(4), v, v_ref, outward)
    np.testing.assert_allclose(targets - np.asarray(PlannerConfig().shoulders_xy), [[0.155, -0.155]] * 4, atol=1e-12)
    # Within the clamp a residual is added as it is.
    small_v = np.array([0.2, 0.0, 0.0])
    inside = planner.heuristic_offsets(small_v, v_ref)
    np.testing.assert_allclose(planner.heuristic_offsets(small_v, v_ref, outward), inside + outward, atol=1e-15)


def test_base_displacement_follows_the_arc():
    v_ref = np.array([0.5, 0.1, 0.8])
    t = np.array([0.3])
    disp, yaw = base_displacement(v_ref, t)
    # Integrate numerically the body-frame velocity.
    pos, th, dt = np.zeros(2), 0.0, 1e-5
    for _ in range(int(0.3 / dt)):
        c, s = np.cos(th), np.sin(th)
        pos += dt * np.array([c * 0.5 - s * 0.1, s * 0.5 + c * 0.1])
        th += dt * 0.8
    np.testing.assert_allclose(disp[0], pos, atol=1e-5)
    np.testing.assert_allclose(yaw[0], 0.24)


def test_horizon_footholds_keep_stance_feet_and_move_landing_ones():
    gait = Gait(GaitConfig())
    planner = FootstepPlanner(PlannerConfig(), gait.stance_duration)
    feet_now = np.array([[0.18, 0.15], [0.2, -0.15], [-0.2, 0.15], [-0.21, -0.15]])
    v_ref = np.array([0.5, 0.0, 0.0])
    footholds = planner.horizon_footholds(gait.horizon(24), feet_now, 0.02, v_ref, v_ref)
    # FL in stance for nodes 0..11 stays put; lands again at node 24 (beyond the horizon).
    np.testing.assert_allclose(footholds[:12, 0, :2], np.broadcast_to(feet_now[0], (12, 2)))
    # FR lands at node 12 (t = 0.24 s): base moved 0.12 m, offset T/2 v = 0.06 m.
    np.testing.assert_allclose(footholds[12, 1, :2], [0.12 + 0.18 + 0.06, -0.147], atol=1e-12)
    assert np.all(footholds[..., 2] == 0.0)


def test_quintic_boundary_conditions():
    p0, v0, a0, pf, tau = 0.1, -0.4, 3.0, 0.35, 0.17
    c = quintic_coefficients(np.array(p0), np.array(v0), np.array(a0), np.array(pf), np.array(tau))
    np.testing.assert_allclose(quintic_eval(c, 0.0), [p0, v0, a0], atol=1e-12)
    np.testing.assert_allclose(quintic_eval(c, tau), [pf, 0.0, 0.0], atol=1e-9)


def test_bump_has_apex_and_flat_ends():
    T, h = 0.24, 0.05
    z, dz, ddz = bump(np.array([0.0, T / 2, T]), np.full(3, T), h)
    np.testing.assert_allclose(z, [0.0, h, 0.0], atol=1e-15)
    np.testing.assert_allclose(dz, 0.0, atol=1e-12)
    np.testing.assert_allclose(ddz[[0, 2]], 0.0, atol=1e-12)


def test_swing_reaches_target_smoothly_and_freezes():
    cfg = SwingConfig()
    swing = SwingTrajectories(cfg, ground_z=FOOT_RADIUS)
    swing.reset(np.zeros((4, 2)))
    dt, T = 0.001, 0.24
    in_air = np.array([True, False, False, True])
    target = np.tile([0.10, 0.04], (4, 1))
    pos, vel, acc = [], [], []
    for k in range(1, 241):
        moved = target + (0.02 if k > 210 else 0.0)  # late change: must be ignored (frozen)
        swing.update(in_air, np.full(4, k * dt), np.full(4, T), moved, dt)
        pos.append(swing.pos.copy())
        vel.append(swing.vel.copy())
        acc.append(swing.acc.copy())
    pos, vel, acc = np.array(pos), np.array(vel), np.array(acc)
    np.testing.assert_allclose(pos[-1, 0], [0.10, 0.04, FOOT_RADIUS], atol=1e-9)
    np.testing.assert_allclose(vel[-1, 0], 0.0, atol=1e-9)
    np.testing.assert_allclose(pos[:, 1], np.broadcast_to([0.0, 0.0, FOOT_RADIUS], (240, 3)))  # stance foot still
    assert pos[:, 0, 2].max() == pytest.approx(FOOT_RADIUS + 0.05, abs=1e-4)
    # Continuity: velocity is the derivative of position, acceleration bounded.
    np.testing.assert_allclose(np.diff(pos[:, 0, 0]) / dt, vel[1:, 0, 0], atol=0.02)
    assert np.abs(acc[:, 0, :2]).max() < 30.0
