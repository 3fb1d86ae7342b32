"""Native DDP (controllers.native.ddp) against the Python BatchedDDP and action models it mirrors."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from mpc_problems import trot_problem  # tests/mpc_problems.py
from native_support import assert_close, robot  # tests/native_support.py

from controllers.config import MPCConfig
from controllers.mpc import make_mpc
from controllers.mpc.action_models import (
    running_cost,
    running_derivatives,
    running_dynamics,
    state_cost,
    state_cost_derivatives,
    step_cost,
    step_derivatives,
    step_dynamics,
)
from controllers.mpc.base import CentroidalBody
from controllers.mpc.ddp import BatchedDDP
from controllers.mpc.footsteps import FootstepsMPC
from controllers.mpc.nonlinear import NonlinearMPC
from controllers.native import ddp as native_ddp
from controllers.stack import ControlStack
from solo_gym.episodes import EpisodeSpec
from solo_gym.rollout import run_episode

if native_ddp.native.BUILD_STATE == "off":
    pytest.skip(f"native backend not built: {native_ddp.native.BUILD_REASON}", allow_module_level=True)
native_ddp.require_ddp()

SOLUTION_TOLERANCE = 1e-8  # iterates of two DDPs that differ only by rounding (summation order)
VARIANTS = {"nonlinear": NonlinearMPC, "footsteps": FootstepsMPC}


def make(variant: str, solver: str, **kwargs):
    rob = robot()
    extra = {"com_offset": rob.com_offset_init} if variant == "footsteps" else {}
    return VARIANTS[variant](MPCConfig(), rob.mass, rob.inertia_init, solver=solver, **extra, **kwargs)


@pytest.mark.parametrize("variant", list(VARIANTS))
@pytest.mark.parametrize("gauss_newton", [True, False])
def test_stage_cost_dynamics_and_derivatives_match_python(variant, gauss_newton):
    """Every stage of a horizon (running and step nodes) and the terminal state give Python's numbers."""
    rng = np.random.default_rng(3)
    mpc = make(variant, "native")
    problem = trot_problem(phase=1, v_ref=(0.4, 0.1, 0.5))
    ocp = mpc._build_ocp(problem)
    stages = ocp.stages()
    xs = ocp.rollout(mpc._initial_forces(problem.contacts), mpc._initial_steps(ocp, problem))
    barrier_active = feet_active = False
    for s, (kind, i) in enumerate(stages):
        x = xs[s] + 0.05 * rng.standard_normal(ocp.nx)
        if kind == "run":
            u = rng.normal([0, 0, 6], [5, 5, 9], size=(4, 3)).ravel()
            node = ocp.running.select(slice(i, i + 1))
            want_cost = running_cost(node, x[None], u[None])[0]
            want_next = running_dynamics(node, x[None], u[None])[0]
            want = running_derivatives(node, x[None], u[None], gauss_newton)
            resid = u.reshape(4, 3) @ node.friction_m.T + node.friction_c
            barrier_active |= bool(np.any((resid > 0) & (node.contacts[0, :, None] > 0)))
        else:
            u = 0.05 * rng.standard_normal(ocp.steps[i].nu)
            want_cost = step_cost(ocp.steps[i], x, u)
            want_next = step_dynamics(ocp.steps[i], x, u)
            want = step_derivatives(ocp.steps[i], x, u)
        cost, x_next, *der = native_ddp.stage_model(ocp, s, x, u, gauss_newton)
        assert_close(cost, want_cost, f"stage {s} cost")
        assert_close(x_next, want_next, f"stage {s} x_next")
        for name, got, ref in zip(want._fields, der, want, strict=True):
            assert_close(got, ref[0], f"stage {s} {name}")
    assert barrier_active, "the points should activate some friction barriers"
    # Terminal state, with feet far enough from the shoulders to activate the kinematic barrier.
    x = xs[-1].copy()
    if variant == "footsteps":
        x[12:14] += 0.3
        feet_active = True
    cost, lx, lxx = native_ddp.terminal_model(ocp, x)
    want_lx, want_lxx = state_cost_derivatives(ocp.terminal, x[None])
    assert_close(cost, state_cost(ocp.terminal, x[None])[0], "terminal cost")
    assert_close(lx, want_lx[0], "terminal lx")
    assert_close(lxx, want_lxx[0], "terminal lxx")
    assert feet_active or variant == "nonlinear"


def assert_same_solution(python_mpc, native_mpc, python_sol, native_sol, label: str) -> None:
    """Same status and iterations, states, forces, footholds and raw iterates to rounding."""
    assert native_sol.status == python_sol.status, label
    assert native_sol.iterations == python_sol.iterations, label
    assert native_sol.success == python_sol.success, label
    for name in ("states", "forces", "footholds"):
        assert_close(getattr(native_sol, name), getattr(python_sol, name), f"{label} {name}", SOLUTION_TOLERANCE)
    a, b = python_mpc.last_result, native_mpc.last_result
    assert_close(b.xs, a.xs, f"{label} xs", SOLUTION_TOLERANCE)
    assert_close(b.u_run, a.u_run, f"{label} u_run", SOLUTION_TOLERANCE)
    assert len(b.u_step) == len(a.u_step)
    for j, (got, want) in enumerate(zip(b.u_step, a.u_step, strict=True)):
        assert_close(got, want, f"{label} u_step[{j}]", SOLUTION_TOLERANCE)
    assert_close(b.cost, a.cost, f"{label} cost", SOLUTION_TOLERANCE)
    assert b.converged == a.converged


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_cold_solves_match_python(variant):
    """Cold solves (no warm start) of seeded trot problems: the same solution, iterations and status."""
    rng = np.random.default_rng(7)
    for trial in range(4):
        v_ref = (rng.uniform(-0.3, 0.8), rng.uniform(-0.3, 0.3), rng.uniform(-0.6, 0.6))
        v0 = (rng.uniform(-0.2, 0.5), rng.uniform(-0.2, 0.2), 0.0)
        problem = trot_problem(phase=int(rng.integers(0, 16)), v_ref=v_ref, v0=v0)
        python_mpc, native_mpc = make(variant, "numpy"), make(variant, "native")
        a, b = python_mpc.solve(problem), native_mpc.solve(problem)
        assert a.success
        assert_same_solution(python_mpc, native_mpc, a, b, f"{variant} trial {trial}")


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_warm_started_receding_horizon_matches_python(variant):
    """A receding horizon (contacts rolled one row per solve, warm starts shifted): every solve agrees."""
    python_mpc, native_mpc = make(variant, "numpy"), make(variant, "native")
    for step in range(10):
        problem = trot_problem(phase=step, v_ref=(0.5, 0.1, 0.3), v0=(0.3 + 0.02 * step, 0.0, 0.0))
        a, b = python_mpc.solve(problem), native_mpc.solve(problem)
        assert_same_solution(python_mpc, native_mpc, a, b, f"{variant} solve {step}")


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_iteration_limit_and_feasible_start_match_python(variant):
    """max_iter = 1 stops both at "iteration limit"; a feasible start (no xs_init) gives the same iterates."""
    mpc = make(variant, "numpy")
    cfg = dataclasses.replace(mpc.solver_config, max_iter=1)
    python_mpc, native_mpc = make(variant, "numpy", solver_config=cfg), make(variant, "native", solver_config=cfg)
    problem = trot_problem(phase=3, v_ref=(0.6, 0.0, 0.0))
    a, b = python_mpc.solve(problem), native_mpc.solve(problem)
    assert a.status == "iteration limit"
    assert_same_solution(python_mpc, native_mpc, a, b, f"{variant} max_iter=1")
    ocp = mpc._build_ocp(problem)
    u_run, u_step = mpc._initial_forces(problem.contacts), mpc._initial_steps(ocp, problem)
    want = BatchedDDP(mpc.solver_config).solve(ocp, u_run, u_step)
    got = native_ddp.NativeDDP(mpc.solver_config).solve(ocp, u_run, u_step)
    assert (got.status, got.iterations) == (want.status, want.iterations)
    assert_close(got.xs, want.xs, "feasible start xs", SOLUTION_TOLERANCE)
    assert_close(got.u_run, want.u_run, "feasible start u_run", SOLUTION_TOLERANCE)


def test_non_finite_guess_and_bad_input():
    """A non-finite initial guess is a status, as in Python; malformed input is a ValueError naming it."""
    mpc = make("nonlinear", "numpy")
    problem = trot_problem()
    ocp = mpc._build_ocp(problem)
    u_run = mpc._initial_forces(problem.contacts)
    xs = mpc._initial_states(ocp, problem, [])
    xs[5, 2] = np.inf
    solver = native_ddp.NativeDDP(mpc.solver_config)
    got = solver.solve(ocp, u_run, [], xs)
    want = BatchedDDP(mpc.solver_config).solve(ocp, u_run, [], xs)
    assert got.status == want.status == "non-finite initial guess"
    with pytest.raises(ValueError, match="u_run"):
        solver.solve(ocp, u_run[:-1], [], None)
    with pytest.raises(ValueError, match="xs_init"):
        solver.solve(ocp, u_run, [], xs[:-1])
    with pytest.raises(ValueError, match="u_step"):
        solver.solve(ocp, u_run, [np.zeros(2)], None)


def _with_ddp(solver: str):
    """Return a ``wrap`` hook of run_episode giving the env's stack its MPC variant with this DDP solver."""

    def wrap(env):
        stack = env.unwrapped.stack
        rob = stack.robot
        body = CentroidalBody(rob.mass, rob.inertia_init, rob.com_offset_init, stack.config.planner.shoulders_xy)
        stack.mpc = make_mpc(stack.variant, stack.config.mpc, body, solver=solver)
        return env

    return wrap


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_closed_loop_episode_walks_like_python(variant):
    """A short straight walk with the native DDP does not fall and tracks like the Python DDP."""
    spec = EpisodeSpec(seed=1, command="straight", duration=2.0)
    python = run_episode(spec, variant, keep_series=False, wrap=_with_ddp("numpy")).metrics
    native = run_episode(spec, variant, keep_series=False, wrap=_with_ddp("native")).metrics
    assert not native["fell"] and native["termination"] == python["termination"]
    assert native["mpc_failures"] == python["mpc_failures"] == 0
    for key in ("rmse_vx", "rmse_vy", "rmse_wz"):
        assert native[key] == pytest.approx(python[key], rel=0.05, abs=2e-3), key
    assert native["mpc_iterations_mean"] == pytest.approx(python["mpc_iterations_mean"], abs=0.2)


@pytest.mark.parametrize(("stack_backend", "ddp_solver"), [("python", "numpy"), ("native", "native")])
def test_the_stack_backend_picks_the_ddp(stack_backend, ddp_solver, monkeypatch):
    """The DDP variants of a stack run the DDP of its backend, whatever SOLO_GYM_BACKEND says."""
    monkeypatch.setenv("SOLO_GYM_BACKEND", "native" if stack_backend == "python" else "python")
    for variant in ("nonlinear", "footsteps"):
        assert ControlStack(robot(), variant, backend=stack_backend).mpc.solver == ddp_solver


def test_default_solver_is_native_when_built(monkeypatch):
    """solver=None picks the native DDP when it is built; SOLO_GYM_BACKEND=python picks the numpy one."""
    monkeypatch.delenv("SOLO_GYM_BACKEND", raising=False)
    assert make("nonlinear", None).solver == "native"
    monkeypatch.setenv("SOLO_GYM_BACKEND", "python")
    assert make("footsteps", None).solver == "numpy"
