"""The footsteps MPC with foothold regions: each touchdown kept in its assigned region by the region
penalty (numpy action models against finite differences, the native DDP against numpy), the
crocoddyl solver refusing regions, and the native stack keeping a mapped period in its step.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from mpc_problems import robot, trot_problem  # tests/mpc_problems.py

from controllers.config import MPCConfig, PlannerConfig
from controllers.footholds import RegionSet
from controllers.mpc.action_models import X_FEET, state_cost, state_cost_derivatives
from controllers.mpc.footsteps import FootstepsMPC
from controllers.native import ddp as native_ddp

INSET = PlannerConfig().foothold.inset  # metres a foot centre is kept inside a region's edge
HALF_SAFE = 0.005  # metres: half-side of the safe square around each heuristic touchdown
FD_STEP = 1e-6  # metres


def squares_around(problem) -> list[np.ndarray]:
    """Counter-clockwise squares whose safe part (shrunk by INSET) is ±HALF_SAFE around each touchdown."""
    points = np.unique(np.round(problem.footholds[:, :, :2].reshape(-1, 2), 12), axis=0)
    h = INSET + HALF_SAFE
    return [np.array([[x - h, y - h], [x + h, y - h], [x + h, y + h], [x - h, y + h]]) for x, y in points]


def mapped(problem):
    return dataclasses.replace(problem, regions=RegionSet(squares_around(problem), INSET))


def make(solver: str) -> FootstepsMPC:
    rob = robot()
    return FootstepsMPC(MPCConfig(), rob.mass, rob.inertia_init, com_offset=rob.com_offset_init, solver=solver)


def touchdowns(problem, solution) -> np.ndarray:
    """The optimised touchdowns (n, 2) of the feet landing within the horizon (after node 0)."""
    contacts = np.asarray(problem.contacts, dtype=bool)
    landing = np.zeros_like(contacts)
    landing[1:] = contacts[1:] & ~contacts[:-1]
    return solution.footholds[landing][:, :2]


def test_region_cost_derivatives_against_finite_differences():
    mpc = make("numpy")
    problem = mapped(trot_problem(phase=3, v_ref=(0.4, 0.1, 0.3)))
    ocp = mpc._build_ocp(problem)
    nodes = ocp.running
    assert nodes.region_normals.shape[:2] == (24, 4) and nodes.region_weight == mpc.solver_config.region_weight
    rng = np.random.default_rng(0)
    x = np.tile(ocp.x0, (nodes.n, 1))
    x[:, X_FEET] += rng.normal(0.0, 0.02, (nodes.n, 8))  # feet off their small squares: hinges active
    with_map = state_cost(nodes, x)
    blind = state_cost(dataclasses.replace(nodes, region_normals=None, region_offsets=None), x)
    assert (with_map > blind).any()
    lx, lxx = state_cost_derivatives(nodes, x)
    for j in range(12, 20):  # the foot coordinates, where the region terms act
        dx = np.zeros_like(x)
        dx[:, j] = FD_STEP
        fd = (state_cost(nodes, x + dx) - state_cost(nodes, x - dx)) / (2 * FD_STEP)
        np.testing.assert_allclose(lx[:, j], fd, rtol=1e-5, atol=1e-6 * (1 + np.abs(fd).max()))
        lx_p, _ = state_cost_derivatives(nodes, x + dx)
        lx_m, _ = state_cost_derivatives(nodes, x - dx)
        fd_h = (lx_p - lx_m)[:, 12:20] / (2 * FD_STEP)
        # Gauss-Newton of the feet terms drops nothing in the foot coordinates: exact away from kinks.
        np.testing.assert_allclose(lxx[:, 12:20, j], fd_h, rtol=1e-4, atol=1e-4 * (1 + np.abs(fd_h).max()))


@pytest.mark.parametrize("solver", ["numpy", "native"])
def test_the_touchdowns_stay_in_their_regions(solver):
    if solver == "native" and native_ddp.native.BUILD_STATE == "off":
        pytest.skip("native backend not built")
    problem = trot_problem(phase=2, v_ref=(0.5, 0.0, 0.2), v0=(0.3, 0.0, 0.0))
    free = make(solver).solve(problem)
    kept = make(solver).solve(mapped(problem))
    assert free.success and kept.success
    heuristic = touchdowns(problem, problem)
    moved_free = np.abs(touchdowns(problem, free) - heuristic).max()
    moved_kept = np.abs(touchdowns(problem, kept) - heuristic).max()
    assert moved_free > 2 * HALF_SAFE  # on its own the MPC moves some touchdown farther than the region allows
    assert moved_kept <= HALF_SAFE + 1e-3  # with the regions, each stays within its safe square (+ the hinge's slack)


def test_native_ddp_with_regions_matches_numpy():
    if native_ddp.native.BUILD_STATE == "off":
        pytest.skip("native backend not built")
    python_mpc, native_mpc = make("numpy"), make("native")
    for step in range(6):
        problem = mapped(trot_problem(phase=step, v_ref=(0.5, 0.1, 0.3), v0=(0.3, 0.0, 0.0)))
        a, b = python_mpc.solve(problem), native_mpc.solve(problem)
        assert (a.status, a.iterations, a.success) == (b.status, b.iterations, b.success)
        for name in ("states", "forces", "footholds"):
            want, got = getattr(a, name), getattr(b, name)
            assert np.abs(got - want).max() <= 1e-8 * max(1.0, np.abs(want).max()), (step, name)
    ocp = python_mpc._build_ocp(problem)
    x = ocp.rollout(python_mpc._initial_forces(problem.contacts), python_mpc._initial_steps(ocp, problem))[-1]
    x[12:20] += 0.02
    cost, lx, lxx = native_ddp.terminal_model(ocp, x)
    want_lx, want_lxx = state_cost_derivatives(ocp.terminal, x[None])
    assert cost == pytest.approx(state_cost(ocp.terminal, x[None])[0], rel=1e-12)
    np.testing.assert_allclose(lx, want_lx[0], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(lxx, want_lxx[0], rtol=1e-12, atol=1e-12)


def test_crocoddyl_refuses_regions_with_the_reason():
    pytest.importorskip("crocoddyl")
    with pytest.raises(ValueError, match="crocoddyl solver has no foothold-region cost"):
        make("crocoddyl").solve(mapped(trot_problem()))


def test_a_native_stack_solves_a_mapped_footsteps_period_in_its_native_step():
    if native_ddp.native.BUILD_STATE == "off":
        pytest.skip("native backend not built")
    from controllers.stack import ControlStack

    stack = ControlStack(robot(), "footsteps", backend="native")
    assert stack.core.solves_mpc  # the whole period in C++
    square = np.array([[0.0, -0.3], [0.5, -0.3], [0.5, 0.3], [0.0, 0.3]])
    stack.set_foothold_regions([square])
    assert stack.core.solves_mpc  # the region cost is in the OCP the C++ period builds
    stack.set_foothold_regions(None)
    assert stack.core.solves_mpc
    linear = ControlStack(robot(), "linear", backend="native")
    linear.set_foothold_regions([square])
    assert linear.core.solves_mpc  # the linear MPC takes the projected footholds: still in C++
