"""Nonlinear centroidal MPC (paper eq. 13): models vs finite differences and eq. 16, solves vs truth."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import crocoddyl
import numpy as np
import pytest
from mpc_problems import robot, trot_problem  # tests/mpc_problems.py

from controllers.config import GRAVITY, MPCConfig, PlannerConfig
from controllers.mpc.action_models import (
    control_cost,
    control_cost_derivatives,
    running_cost,
    running_derivatives,
    running_dynamics,
    state_cost,
    state_cost_derivatives,
)
from controllers.mpc.base import MPCProblem, centroidal_step
from controllers.mpc.crocoddyl_models import make_running_action_model
from controllers.mpc.linear import LinearMPC
from controllers.mpc.nonlinear import NonlinearMPC, NonlinearMPCConfig
from controllers.mpc.ocp import build_ocp
from controllers.mpc.rollout import prepare_rollout, step_running_fixed, step_running_frozen
from controllers.native import ddp as native_ddp

FD_STEP = np.finfo(float).eps ** (1.0 / 3.0)  # central differences


def standing_problem() -> MPCProblem:
    problem = trot_problem(v_ref=(0.0, 0.0, 0.0), v0=(0.0, 0.0, 0.0))
    problem.contacts[:] = True
    problem.footholds[:, :, 0:2] = np.array(PlannerConfig().shoulders_xy)
    return problem


def make(**kwargs) -> NonlinearMPC:
    return NonlinearMPC(MPCConfig(), robot().mass, robot().inertia_init, **kwargs)


def random_point(rng: np.random.Generator, ocp, margin: float = 1e-3):
    """Return (x, u) for the running nodes with barriers active and inactive, away from their kinks."""
    n, nx = ocp.running.n, ocp.running.nx
    x = np.tile(ocp.x0, (n, 1)) + 0.05 * rng.standard_normal((n, nx))
    for _ in range(1000):
        u = rng.normal([0, 0, 6], [5, 5, 9], size=(n, 4, 3)).reshape(n, 12)
        resid = u.reshape(n, 4, 3) @ ocp.running.friction_m.T + ocp.running.friction_c
        if np.all(np.abs(resid) > margin) and np.any(resid > 0.0):
            return x, u
    raise RuntimeError("no point away from the kinks")


def central_jacobian(fun, z: np.ndarray) -> np.ndarray:
    """Return d fun / d z (fun: (m,) for z (k,)) by central differences."""
    cols = []
    for j in range(z.size):
        dz = np.zeros_like(z)
        dz[j] = FD_STEP
        cols.append((np.asarray(fun(z + dz)) - np.asarray(fun(z - dz))) / (2.0 * FD_STEP))
    return np.stack(cols, axis=-1)


# ----------------------------------------------------------------------------- model


def test_dynamics_reproduce_eq16_with_predicted_com():
    """running_dynamics and the rollout arithmetic equal centroidal_step with lever origin = x[0:3]."""
    rng = np.random.default_rng(0)
    rob = robot()
    problem = trot_problem(v_ref=(0.4, 0.1, 0.6))
    ocp = build_ocp(problem, MPCConfig(), NonlinearMPCConfig(), rob.mass, np.linalg.inv(rob.inertia_init))
    x, u = random_point(rng, ocp)
    x_next = running_dynamics(ocp.running, x, u)
    fast = prepare_rollout(ocp)
    yaws = np.concatenate([[problem.x0[5]], problem.x_ref[:-1, 5]])  # yaw of the state node k starts from
    for k in range(24):
        truth = centroidal_step(
            x[k],
            u[k],
            problem.contacts[k],
            problem.footholds[k],
            x[k, 0:3],
            rob.mass,
            rob.inertia_init,
            yaws[k],
            0.02,
        )
        np.testing.assert_allclose(x_next[k], truth, rtol=0, atol=1e-12)
        np.testing.assert_allclose(step_running_fixed(x[k].tolist(), u[k].tolist(), fast[k]), truth, atol=1e-12)


def test_frozen_com_reduces_to_the_linear_variant_dynamics():
    """With the lever origin at the reference CoM, the model is the linear QP's eq. 16 (A, B_k, c)."""
    rng = np.random.default_rng(1)
    rob = robot()
    problem = trot_problem(v_ref=(0.4, 0.1, 0.6))
    a, b, c = LinearMPC(MPCConfig(), rob.mass, rob.inertia_init).dynamics_matrices(problem)
    ocp = build_ocp(
        problem, MPCConfig(), NonlinearMPCConfig(), rob.mass, np.linalg.inv(rob.inertia_init), frozen_com=True
    )
    x, u = random_point(rng, ocp)
    expected = x @ a.T + np.einsum("kij,kj->ki", b, u) + c
    np.testing.assert_allclose(running_dynamics(ocp.running, x, u), expected, atol=1e-12)
    der = running_derivatives(ocp.running, x, u)
    np.testing.assert_allclose(der.fx, np.broadcast_to(a, der.fx.shape), atol=1e-15)
    np.testing.assert_allclose(der.fu, b, atol=1e-15)
    fast = prepare_rollout(ocp)
    for k in (0, 7, 23):
        np.testing.assert_allclose(step_running_frozen(x[k].tolist(), u[k].tolist(), fast[k]), expected[k], atol=1e-12)


@pytest.mark.parametrize("frozen", [False, True])
def test_running_derivatives_match_finite_differences(frozen):
    rng = np.random.default_rng(2)
    rob = robot()
    problem = trot_problem(phase=5, v_ref=(0.4, -0.1, 0.5))
    ocp = build_ocp(
        problem,
        MPCConfig(),
        NonlinearMPCConfig(),
        rob.mass,
        np.linalg.inv(rob.inertia_init),
        frozen_com=frozen,
    )
    x, u = random_point(rng, ocp)
    der = running_derivatives(ocp.running, x, u, gauss_newton=False)
    for k in (0, 5, 6, 17):
        node = ocp.running.select(slice(k, k + 1))

        def dyn_x(z, k=k, node=node):
            return running_dynamics(node, z[None], u[k : k + 1])[0]

        def dyn_u(z, k=k, node=node):
            return running_dynamics(node, x[k : k + 1], z[None])[0]

        np.testing.assert_allclose(der.fx[k], central_jacobian(dyn_x, x[k]), rtol=1e-6, atol=1e-8)
        np.testing.assert_allclose(der.fu[k], central_jacobian(dyn_u, u[k]), rtol=1e-6, atol=1e-8)
        # FD of each part (the large barrier cost of the forces would drown the state gradient in
        # round-off); the split running = state + control is asserted below.
        lx_fd = central_jacobian(lambda z, node=node: state_cost(node, z[None])[0], x[k])
        lu_fd = central_jacobian(lambda z, node=node: control_cost(node, z[None])[0], u[k])
        np.testing.assert_allclose(der.lx[k], lx_fd, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(der.lu[k], lu_fd, rtol=1e-6, atol=1e-6)
        lxx_fd = central_jacobian(lambda z, node=node: state_cost_derivatives(node, z[None], False)[0][0], x[k])
        luu_fd = central_jacobian(lambda z, node=node: control_cost_derivatives(node, z[None])[0][0], u[k])
        np.testing.assert_allclose(der.lxx[k], lxx_fd, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(der.luu[k], luu_fd, rtol=1e-6, atol=1e-6)
        np.testing.assert_array_equal(der.lxu[k], 0.0)  # no cost couples state and forces
    # Costs split exactly into their state and force parts.
    np.testing.assert_allclose(
        running_cost(ocp.running, x, u), state_cost(ocp.running, x) + control_cost(ocp.running, u)
    )


def test_crocoddyl_action_model_matches_numdiff():
    """The crocoddyl wrapper agrees with crocoddyl.ActionModelNumDiff (Fx, Fu, Lx, Lu)."""
    rng = np.random.default_rng(3)
    rob = robot()
    problem = trot_problem(phase=3)
    ocp = build_ocp(problem, MPCConfig(), NonlinearMPCConfig(), rob.mass, np.linalg.inv(rob.inertia_init))
    x, u = random_point(rng, ocp)
    for k in (0, 9, 20):
        model = make_running_action_model(ocp.running.select(slice(k, k + 1)))
        data = model.createData()
        model.calc(data, x[k], u[k])
        model.calcDiff(data, x[k], u[k])
        numdiff = crocoddyl.ActionModelNumDiff(model, False)
        numdiff.disturbance = FD_STEP
        nd = numdiff.createData()
        numdiff.calc(nd, x[k], u[k])
        numdiff.calcDiff(nd, x[k], u[k])
        np.testing.assert_allclose(data.xnext, running_dynamics(ocp.running, x, u)[k], atol=1e-14)
        for name in ("Fx", "Fu"):
            np.testing.assert_allclose(getattr(data, name), getattr(nd, name), rtol=1e-4, atol=1e-6, err_msg=name)
        for name in ("Lx", "Lu"):
            np.testing.assert_allclose(getattr(data, name), getattr(nd, name), rtol=1e-4, atol=1e-3, err_msg=name)


def test_terminal_cost_derivatives_match_finite_differences():
    rng = np.random.default_rng(4)
    rob = robot()
    ocp = build_ocp(trot_problem(), MPCConfig(), NonlinearMPCConfig(), rob.mass, np.linalg.inv(rob.inertia_init))
    x = ocp.x0 + 0.1 * rng.standard_normal(12)
    lx, lxx = state_cost_derivatives(ocp.terminal, x[None], False)
    np.testing.assert_allclose(lx[0], central_jacobian(lambda z: state_cost(ocp.terminal, z[None])[0], x), atol=1e-7)
    np.testing.assert_allclose(lxx[0], np.diag(2.0 * np.array(MPCConfig().state_weights)), atol=1e-12)


# ----------------------------------------------------------------------------- solves


def test_standing_forces_carry_the_weight():
    rob = robot()
    sol = make().solve(standing_problem())
    assert sol.success, sol.status
    assert 1 <= sol.iterations <= NonlinearMPCConfig().max_iter
    fz = sol.forces.reshape(24, 4, 3)[:, :, 2]
    np.testing.assert_allclose(fz.sum(axis=1), rob.mass * GRAVITY, rtol=1e-3)
    # It stays put: the tiny force regularisation toward m g / 4 trades against the CoM offset of
    # the stance with a sub-milliradian pitch sway (the exact optimum, also at stop_tol 1e-12).
    np.testing.assert_allclose(sol.states[:, 6:9], 0.0, atol=1e-3)
    np.testing.assert_allclose(sol.states[:, 3:6], 0.0, atol=1e-3)
    assert sol.solve_time > 0.0


def test_trot_heads_to_the_reference_velocity_within_the_barriers():
    cfg = MPCConfig()
    problem = trot_problem(v_ref=(0.5, 0.0, 0.0), v0=(0.2, 0.0, 0.0))
    sol = make().solve(problem)
    assert sol.success, sol.status
    vx = sol.states[:, 6]
    assert abs(vx[-1] - 0.5) < 0.5 * abs(problem.x0[6] - 0.5)
    assert abs(vx[11] - 0.5) < abs(problem.x0[6] - 0.5)
    f = sol.forces.reshape(24, 4, 3)
    np.testing.assert_array_equal(f[~problem.contacts], 0.0)  # swing feet: exactly zero
    stance = f[problem.contacts]
    tol = 0.01  # newtons: squared barriers (eq. 20) are soft; the chosen weight keeps them far tighter
    assert np.all(stance[:, 2] >= cfg.fz_min - tol) and np.all(stance[:, 2] <= cfg.fz_max + tol)
    assert np.all(np.abs(stance[:, 0:2]) <= cfg.mu * stance[:, 2:3] + tol)
    # The predicted states obey eq. 16 with the predicted CoM.
    rob = robot()
    x = problem.x0
    yaws = np.concatenate([[problem.x0[5]], problem.x_ref[:-1, 5]])
    for k in range(24):
        x = centroidal_step(
            x,
            sol.forces[k],
            problem.contacts[k],
            problem.footholds[k],
            x[0:3],
            rob.mass,
            rob.inertia_init,
            yaws[k],
            0.02,
        )
        np.testing.assert_allclose(sol.states[k], x, atol=1e-9)


def test_frozen_com_solve_gives_the_linear_variant_forces():
    """With the CoM frozen at the reference, the DDP solve equals the linear QP (OSQP, tight tolerances).

    Tolerance 1e-4 N: both solvers at tight tolerances; no bound is active on this problem, so the
    barriers and the QP's hard constraints describe the same optimum.
    """
    rob = robot()
    problem = trot_problem()
    linear = LinearMPC(
        MPCConfig(),
        rob.mass,
        rob.inertia_init,
        solver_settings={"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iter": 200000, "polishing": True},
    )
    ref = linear.solve(problem)
    assert ref.success, ref.status
    sol = make(frozen_com=True, solver_config=NonlinearMPCConfig(stop_tol=1e-12, max_iter=50)).solve(problem)
    assert sol.success, sol.status
    np.testing.assert_allclose(sol.forces, ref.forces, atol=1e-4)
    np.testing.assert_allclose(sol.states, ref.states, atol=1e-6)
    # The predicted CoM does change the answer (eq. 13 vs eq. 12), by a little.
    free = make().solve(problem)
    assert 1e-3 < np.abs(free.forces - ref.forces).max() < 5.0


def test_the_old_backend_keyword_still_picks_the_solver_with_a_warning():
    """``backend=`` (the DDP's old keyword) warns, naming ``solver=``, and solves as ``solver=`` does."""
    from controllers.mpc import build_variant
    from controllers.mpc.base import CentroidalBody

    problem = trot_problem()
    new = make(solver="numpy").solve(problem)
    with pytest.warns(DeprecationWarning, match=r"backend='numpy'\) is deprecated.*solver="):
        old = make(backend="numpy")
    assert old.solver == "numpy"
    np.testing.assert_array_equal(old.solve(problem).forces, new.forces)
    rob = robot()
    body = CentroidalBody(rob.mass, rob.inertia_init, rob.com_offset_init, PlannerConfig().shoulders_xy)
    with pytest.warns(DeprecationWarning, match=r"FootstepsMPC\(backend='numpy'\) is deprecated"):
        assert build_variant("footsteps", MPCConfig(), body, backend="numpy").solver == "numpy"
    with pytest.raises(ValueError, match="disagree"), pytest.warns(DeprecationWarning):
        make(solver="numpy", backend="crocoddyl")


def test_the_old_names_of_the_solver_helpers_still_answer_with_a_warning():
    """``BACKENDS``, ``default_backend()`` and ``default_ddp_backend()`` (renamed) still answer, for one version."""
    from controllers import backend
    from controllers.mpc import nonlinear

    assert nonlinear.BACKENDS == nonlinear.SOLVERS
    with pytest.warns(DeprecationWarning, match=r"default_solver\(\)"):
        assert nonlinear.default_backend() == nonlinear.default_solver()
    with pytest.warns(DeprecationWarning, match=r"default_ddp_solver\(\)"):
        assert backend.default_ddp_backend() == backend.default_ddp_solver()


def test_numpy_and_crocoddyl_backends_reach_the_same_optimum():
    problem = trot_problem(phase=7, v_ref=(0.3, 0.1, 0.5))
    tight = NonlinearMPCConfig(stop_tol=1e-12, max_iter=30)
    ours = make(solver_config=tight, solver="numpy").solve(problem)
    theirs = make(solver_config=tight, solver="crocoddyl").solve(problem)
    assert ours.success and theirs.success
    np.testing.assert_allclose(ours.forces, theirs.forces, atol=1e-6)
    np.testing.assert_allclose(ours.states, theirs.states, atol=1e-8)


def test_receding_horizon_warm_start_converges_in_few_iterations():
    """Warm-started solves of a rolling trot take about 2 DDP iterations (the paper caps at 10)."""
    mpc = make()
    its = []
    for step in range(12):
        sol = mpc.solve(trot_problem(phase=step, v0=(0.5, 0.0, 0.0)))
        assert sol.success, sol.status
        its.append(sol.iterations)
    assert max(its[1:]) <= 5
    mpc.reset()
    assert mpc.solve(trot_problem(phase=12)).success


def test_iteration_limit_is_reported_not_raised():
    sol = make(solver_config=NonlinearMPCConfig(max_iter=1)).solve(trot_problem())
    assert sol.success
    assert sol.status == "iteration limit"
    assert sol.iterations == 1


def test_non_finite_input_fails_without_raising_and_keeps_the_warm_start():
    mpc = make()
    good = mpc.solve(trot_problem())
    bad_problem = trot_problem(phase=1)
    bad_problem.x0[6] = np.nan
    bad = mpc.solve(bad_problem)
    assert not bad.success
    assert bad.status == "non-finite input"
    assert np.all(np.isnan(bad.forces)) and np.all(np.isnan(bad.states))
    assert good.success and mpc.solve(trot_problem(phase=2)).success


def test_bad_shapes_and_options_raise_value_error():
    mpc = make()
    problem = trot_problem()
    problem.x_ref = problem.x_ref[:10]
    with pytest.raises(ValueError, match="x_ref"):
        mpc.solve(problem)
    with pytest.raises(ValueError, match="unknown DDP solver 'casadi'"):
        make(solver="casadi")
    with pytest.raises(ValueError, match="inertia"):
        NonlinearMPC(MPCConfig(), robot().mass, np.eye(2))
    with pytest.raises(ValueError, match="mass"):
        NonlinearMPC(MPCConfig(), -1.0, robot().inertia_init)


def test_bench_script_smoke():
    scripts = Path(__file__).resolve().parents[1] / "scripts"
    sys.path.insert(0, str(scripts))
    try:
        import bench_mpc_variants
    finally:
        sys.path.remove(str(scripts))
    results = bench_mpc_variants.main(["--solves", "4"])
    backends = ["numpy", "native"] if native_ddp.AVAILABLE else ["numpy"]
    assert set(results) == {f"{v}/{b}" for v in ("nonlinear", "footsteps") for b in backends}
    for res in results.values():
        assert res["median_ms"] > 0.0 and res["iter_max"] <= NonlinearMPCConfig().max_iter
        assert math.isfinite(res["median_ms"]) and math.isfinite(res["vx_rmse_second_half"])
    # The same closed loop on both DDPs: the same outcome, the tracking to the closed loop's rounding.
    for variant in ("nonlinear", "footsteps") if "native" in backends else ():
        numpy_run, native_run = results[f"{variant}/numpy"], results[f"{variant}/native"]
        assert native_run["statuses"] == numpy_run["statuses"], variant
        for name in ("vx_rmse_second_half", "foothold_change_mean"):
            if name in numpy_run:
                assert math.isclose(native_run[name], numpy_run[name], rel_tol=1e-3, abs_tol=1e-6), (variant, name)
    # --regions: the footsteps MPC with and without the stones' regions, on the same problems.
    mapped = bench_mpc_variants.main(["--solves", "4", "--regions"])
    assert set(mapped) == set(backends)
    for res in mapped.values():
        assert res["with"]["median_ms"] > 0.0 and res["without"]["median_ms"] > 0.0 and res["ratio"] > 0.0
