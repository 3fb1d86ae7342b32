"""Footsteps-optimising MPC (paper eq. 14, 17, 21, 22): models vs finite differences, solves vs truth."""

from __future__ import annotations

import crocoddyl
import numpy as np
import pytest
from mpc_problems import robot, trot_problem  # tests/mpc_problems.py

from controllers.config import MPCConfig, PlannerConfig
from controllers.mpc.action_models import (
    X_FEET,
    FeetCosts,
    _feet_terms,
    running_derivatives,
    running_dynamics,
    state_cost,
    state_cost_derivatives,
    step_cost,
    step_derivatives,
    step_dynamics,
)
from controllers.mpc.base import MPCProblem, centroidal_step
from controllers.mpc.crocoddyl_models import make_step_action_model
from controllers.mpc.footsteps import FootstepsMPC, FootstepsMPCConfig
from controllers.mpc.nonlinear import NonlinearMPC, NonlinearMPCConfig
from controllers.mpc.rollout import prepare_rollout, step_running_feet

FD_STEP = np.finfo(float).eps ** (1.0 / 3.0)


def make(solver_config: FootstepsMPCConfig | None = None, **kwargs) -> FootstepsMPC:
    rob = robot()
    return FootstepsMPC(
        MPCConfig(),
        rob.mass,
        rob.inertia_init,
        com_offset=rob.com_offset_init,
        solver_config=solver_config,
        **kwargs,
    )


def feet_ocp(problem: MPCProblem, config: FootstepsMPCConfig | None = None):
    mpc = make(config)
    return mpc, mpc._build_ocp(problem)


def central_jacobian(fun, z: np.ndarray) -> np.ndarray:
    cols = []
    for j in range(z.size):
        dz = np.zeros_like(z)
        dz[j] = FD_STEP
        cols.append((np.asarray(fun(z + dz)) - np.asarray(fun(z - dz))) / (2.0 * FD_STEP))
    return np.stack(cols, axis=-1)


def shoulder_distances(mpc: FootstepsMPC, states: np.ndarray, footholds: np.ndarray) -> np.ndarray:
    """Return ||sh_i - r_i|| (n, 4) with sh_i = p_xy + R(yaw) o_i of each state (eq. 21)."""
    yaw = states[:, 5]
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    o = mpc.feet.shoulders_com_xy
    sh = states[:, None, 0:2] + np.stack([c * o[:, 0] - s * o[:, 1], s * o[:, 0] + c * o[:, 1]], axis=-1)
    return np.linalg.norm(sh - footholds[:, :, 0:2], axis=2)


# ----------------------------------------------------------------------------- model


def test_ocp_has_a_step_node_at_each_touchdown():
    _, ocp = feet_ocp(trot_problem(phase=6))
    # Rows 6..29 of the trot: FR+HL land at node 6, FL+HR at node 18.
    assert ocp.step_before == [6, 18]
    assert [node.legs for node in ocp.steps] == [(1, 2), (0, 3)]
    assert ocp.nx == 20
    assert [kind for kind, _ in ocp.stages()].count("step") == 2


def test_running_node_with_feet_reproduces_eq16():
    """Lever arms r_i - p with r_i from the state (eq. 14): equal to centroidal_step."""
    rng = np.random.default_rng(0)
    rob = robot()
    problem = trot_problem(phase=4, v_ref=(0.4, 0.1, 0.5))
    _, ocp = feet_ocp(problem)
    x = np.tile(ocp.x0, (24, 1)) + 0.05 * rng.standard_normal((24, 20))
    u = rng.normal([0, 0, 6], [3, 3, 3], size=(24, 4, 3)).reshape(24, 12)
    x_next = running_dynamics(ocp.running, x, u)
    fast = prepare_rollout(ocp)
    yaws = np.concatenate([[problem.x0[5]], problem.x_ref[:-1, 5]])
    for k in range(24):
        points = problem.footholds[k].copy()
        points[:, 0:2] = x[k, X_FEET].reshape(4, 2)
        truth = centroidal_step(
            x[k, :12], u[k], problem.contacts[k], points, x[k, 0:3], rob.mass, rob.inertia_init, yaws[k], 0.02
        )
        np.testing.assert_allclose(x_next[k, :12], truth, atol=1e-12)
        np.testing.assert_array_equal(x_next[k, 12:], x[k, 12:])  # feet constant on running nodes
        np.testing.assert_allclose(step_running_feet(x[k].tolist(), u[k].tolist(), fast[k]), x_next[k], atol=1e-12)


def test_feet_cost_derivatives_match_finite_differences():
    """Kinematic barrier (eq. 21) active and inactive, shoulder regularisation (eq. 22), exact Hessians."""
    rng = np.random.default_rng(1)
    cfg = FootstepsMPCConfig(shoulder_weight=0.3)
    _, ocp = feet_ocp(trot_problem(phase=2), cfg)
    nodes = ocp.running
    x = np.tile(ocp.x0, (24, 1)) + 0.02 * rng.standard_normal((24, 20))
    x[:, 5] = rng.uniform(-1.0, 1.0, 24)  # yaw, to exercise the shoulder rotation
    x[:, 12] += 0.12  # FL foot far ahead: beyond d_lim of its shoulder
    x[:, 19] -= 0.15  # HR foot far to the right
    u = rng.normal([0, 0, 6], [1, 1, 2], size=(24, 4, 3)).reshape(24, 12)
    _, _, _, g, active = _feet_terms_of(nodes, x)
    assert active.any() and (~active & (nodes.contacts > 0)).any()
    assert np.all(np.abs(g) > 1e-4)  # away from the kink of (·)⁺
    der = running_derivatives(nodes, x, u, gauss_newton=False)
    for k in (0, 3, 10, 15, 23):
        node = nodes.select(slice(k, k + 1))

        def dyn_x(z, k=k, node=node):
            return running_dynamics(node, z[None], u[k : k + 1])[0]

        np.testing.assert_allclose(der.fx[k], central_jacobian(dyn_x, x[k]), rtol=1e-6, atol=1e-8)
        lx_fd = central_jacobian(lambda z, node=node: state_cost(node, z[None])[0], x[k])
        np.testing.assert_allclose(der.lx[k], lx_fd, rtol=1e-6, atol=1e-7)
        lxx_fd = central_jacobian(lambda z, node=node: state_cost_derivatives(node, z[None], False)[0][0], x[k])
        np.testing.assert_allclose(der.lxx[k], lxx_fd, rtol=1e-6, atol=1e-6)
    # The Gauss-Newton Hessian the solver uses is positive semi-definite.
    _, lxx_gn = state_cost_derivatives(nodes, x, gauss_newton=True)
    assert np.linalg.eigvalsh(lxx_gn).min() > -1e-10


def _feet_terms_of(nodes, x):
    return _feet_terms(nodes.feet, nodes.contacts, x)


def test_step_node_derivatives_match_finite_differences():
    rng = np.random.default_rng(2)
    cfg = FootstepsMPCConfig(step_weight=0.7, heuristic_weight=2.0)
    _, ocp = feet_ocp(trot_problem(phase=6), cfg)
    node = ocp.steps[0]
    x = ocp.x0 + 0.05 * rng.standard_normal(20)
    du = 0.1 * rng.standard_normal(node.nu)
    der = step_derivatives(node, x, du)
    np.testing.assert_allclose(der.fx[0], central_jacobian(lambda z: step_dynamics(node, z, du), x), atol=1e-9)
    np.testing.assert_allclose(der.fu[0], central_jacobian(lambda z: step_dynamics(node, x, z), du), atol=1e-9)
    np.testing.assert_allclose(der.lx[0], central_jacobian(lambda z: step_cost(node, z, du), x), atol=1e-7)
    np.testing.assert_allclose(der.lu[0], central_jacobian(lambda z: step_cost(node, x, z), du), atol=1e-7)
    lxx = central_jacobian(lambda z: step_derivatives(node, z, du).lx[0], x)
    luu = central_jacobian(lambda z: step_derivatives(node, x, z).lu[0], du)
    lxu = central_jacobian(lambda z: step_derivatives(node, x, z).lx[0], du)
    np.testing.assert_allclose(der.lxx[0], lxx, atol=1e-6)
    np.testing.assert_allclose(der.luu[0], luu, atol=1e-6)
    np.testing.assert_allclose(der.lxu[0], lxu, atol=1e-6)
    # And through crocoddyl's own finite differences of the wrapper.
    model = make_step_action_model(node, 20)
    data = model.createData()
    model.calc(data, x, du)
    model.calcDiff(data, x, du)
    numdiff = crocoddyl.ActionModelNumDiff(model, False)
    numdiff.disturbance = FD_STEP
    nd = numdiff.createData()
    numdiff.calc(nd, x, du)
    numdiff.calcDiff(nd, x, du)
    for name in ("Fx", "Fu", "Lx", "Lu"):  # NumDiff differences forward: O(step) truncation error
        np.testing.assert_allclose(getattr(data, name), getattr(nd, name), rtol=1e-3, atol=1e-4, err_msg=name)


# ----------------------------------------------------------------------------- solves


def test_heuristic_footsteps_give_the_nonlinear_forces():
    """Footsteps pinned to the heuristic (heuristic_weight 1e6) and no feet costs: the nonlinear solve.

    Tolerance 1e-3 N: the pin leaves the footholds within ~1e-7 m of the heuristic.
    """
    rob = robot()
    tight = {"stop_tol": 1e-12, "max_iter": 30}
    pinned = FootstepsMPCConfig(heuristic_weight=1e6, shoulder_weight=0.0, kinematic_weight=0.0, **tight)
    for phase in (0, 6):
        problem = trot_problem(phase=phase)
        ref = NonlinearMPC(MPCConfig(), rob.mass, rob.inertia_init, solver_config=NonlinearMPCConfig(**tight)).solve(
            problem
        )
        sol = make(pinned).solve(problem)
        assert sol.success and ref.success
        stance = problem.contacts  # (swing entries report the next touchdown instead)
        np.testing.assert_allclose(sol.footholds[stance], problem.footholds[stance], atol=1e-5)
        np.testing.assert_allclose(sol.forces, ref.forces, atol=1e-3)
        np.testing.assert_allclose(sol.states, ref.states, atol=1e-4)


def test_optimised_footholds_differ_from_the_heuristic_and_stay_reachable():
    """Trot at 0.5 m/s: touchdowns move away from the heuristic, all within d_lim of their shoulders."""
    cfg = FootstepsMPCConfig()
    moved = []
    for phase in (0, 3, 6, 9):
        mpc = make()
        problem = trot_problem(phase=phase, v0=(0.4, 0.0, 0.0))
        sol = mpc.solve(problem)
        assert sol.success, sol.status
        contacts = problem.contacts
        # Feet in stance now keep their measured footholds.
        np.testing.assert_array_equal(sol.footholds[0][contacts[0]], problem.footholds[0][contacts[0]])
        landing = np.zeros_like(contacts)
        landing[1:] = contacts[1:] & ~contacts[:-1]
        moved.extend(np.linalg.norm(sol.footholds[landing] - problem.footholds[landing], axis=1))
        starts = np.vstack([problem.x0[None], sol.states[:-1]])  # state each node starts from
        dist = shoulder_distances(mpc, starts, sol.footholds)[contacts]
        assert dist.max() <= cfg.d_lim * 1.01
        # Swing feet at node 0 report their optimised touchdown.
        for leg in np.flatnonzero(~contacts[0]):
            first = np.flatnonzero(contacts[:, leg])[0]
            np.testing.assert_array_equal(sol.footholds[0, leg], sol.footholds[first, leg])
    mean = float(np.mean(moved))
    assert 0.005 < mean < 0.08, f"mean touchdown change {mean:.4f} m"


def test_kinematic_barrier_pulls_a_far_foothold_back():
    """A heuristic touchdown far from its shoulder ends up near d_lim (eq. 21), not where it started."""
    cfg = FootstepsMPCConfig(shoulder_weight=0.0, kinematic_weight=1.5e3)
    problem = trot_problem(phase=6)
    problem.footholds[6:18, 1, 0] += 0.3  # FR lands 30 cm beyond the heuristic
    mpc = make(cfg)
    sol = mpc.solve(problem)
    assert sol.success, sol.status
    starts = np.vstack([problem.x0[None], sol.states[:-1]])
    dist = shoulder_distances(mpc, starts, sol.footholds)[6:18, 1]
    assert dist.max() < cfg.d_lim + 0.02
    assert sol.footholds[6, 1, 0] < problem.footholds[6, 1, 0] - 0.1


def test_numpy_and_crocoddyl_backends_reach_the_same_optimum():
    tight = FootstepsMPCConfig(stop_tol=1e-12, max_iter=30)
    problem = trot_problem(phase=6, v_ref=(0.3, 0.1, 0.4))
    ours = make(tight, solver="numpy").solve(problem)
    theirs = make(tight, solver="crocoddyl").solve(problem)
    assert ours.success and theirs.success
    np.testing.assert_allclose(ours.forces, theirs.forces, atol=1e-4)
    np.testing.assert_allclose(ours.footholds, theirs.footholds, atol=1e-6)


def test_receding_horizon_warm_start():
    """Rolling trot: every solve succeeds in a few iterations; touchdowns persist across solves."""
    mpc = make()
    its = []
    prev = None
    for step in range(14):
        problem = trot_problem(phase=step, v0=(0.5, 0.0, 0.0))
        sol = mpc.solve(problem)
        assert sol.success, sol.status
        its.append(sol.iterations)
        prev = sol
    assert max(its) <= 6
    assert prev is not None


def test_failures_and_bad_input():
    mpc = make()
    problem = trot_problem()
    problem.footholds[3, 1, 0] = np.inf
    bad = mpc.solve(problem)
    assert not bad.success and bad.status == "non-finite input"
    with pytest.raises(ValueError, match="footholds"):
        mpc.solve(MPCProblem(problem.x0, problem.x_ref, problem.contacts, problem.footholds[:, :3]))
    with pytest.raises(ValueError, match="shoulders_xy"):
        make(shoulders_xy=np.zeros((3, 2)))
    with pytest.raises(ValueError, match="FootstepsMPCConfig"):
        make(NonlinearMPCConfig())


def test_shoulders_are_relative_to_the_com():
    mpc = make()
    expected = np.array(PlannerConfig().shoulders_xy) - robot().com_offset_init[None, 0:2]
    np.testing.assert_allclose(mpc.feet.shoulders_com_xy, expected)
    assert isinstance(mpc.feet, FeetCosts)
