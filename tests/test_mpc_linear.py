"""Tests of the linear centroidal MPC on OSQP (controllers/mpc/linear.py); real OSQP, no mocks."""

from __future__ import annotations

import dataclasses
import importlib.util
from pathlib import Path

import numpy as np
import pytest

from controllers.config import GRAVITY, GaitConfig, MPCConfig
from controllers.mpc.base import FORCE_DIM, STATE_DIM, X_LINVEL, X_POS, MPCProblem, centroidal_step
from controllers.mpc.linear import LinearMPC
from controllers.robot import RobotModel

CONFIG = MPCConfig()
# Tolerances tight enough that OSQP's answer is the QP's optimum to ~1e-4 (tests of the formulation).
TIGHT = dataclasses.replace(CONFIG, eps_abs=1e-8, eps_rel=1e-8, max_iter=100_000)
N = CONFIG.horizon
HEIGHT = 0.24  # CoM above the ground, metres
# Feet at the corners of the trunk, xy relative to the CoM, metres (FL FR HL HR).
CORNERS = np.array([[0.195, 0.147], [0.195, -0.147], [-0.195, 0.147], [-0.195, -0.147]])
FD_TOL = np.finfo(float).eps ** (1.0 / 3.0)


def primal_tol(config: MPCConfig) -> float:
    """Return OSQP's primal-residual bound eps_abs + eps_rel max|Az|, with |Az| <= (1 + mu) fz_max."""
    return config.eps_abs + config.eps_rel * (1.0 + config.mu) * config.fz_max


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return RobotModel.load()


def make_mpc(robot: RobotModel, config: MPCConfig = CONFIG, **kwargs) -> LinearMPC:
    return LinearMPC(config, robot.mass, robot.inertia_init, **kwargs)


def standing_problem(x0: np.ndarray | None = None) -> MPCProblem:
    """Four feet on the ground at the corners, reference = the CoM at rest at HEIGHT."""
    rest = np.zeros(STATE_DIM)
    rest[2] = HEIGHT
    footholds = np.zeros((N, 4, 3))
    footholds[:, :, :2] = CORNERS
    return MPCProblem(
        x0=rest.copy() if x0 is None else x0,
        x_ref=np.tile(rest, (N, 1)),
        contacts=np.ones((N, 4), dtype=bool),
        footholds=footholds,
    )


def trot_problem(step: int, x0_world: np.ndarray, speed: float) -> tuple[MPCProblem, np.ndarray]:
    """Return the trot problem of solve ``step`` (frame: base xy at the origin) and its offset (3,).

    The reference base moves at ``speed`` along x from the origin at t = 0; each stance phase
    puts the foot under its corner at the reference base position of mid-stance.
    """
    pattern = np.array(GaitConfig().pattern, dtype=bool)
    n_rows = len(pattern)
    stance_rows = int(pattern[:, 0].sum())
    contacts = pattern[(step + np.arange(N)) % n_rows]
    footholds = np.zeros((N, 4, 3))
    for k in range(N):
        for leg in range(4):
            row = step + k
            if pattern[row % n_rows, leg]:
                while pattern[(row - 1) % n_rows, leg]:
                    row -= 1
            else:
                while not pattern[row % n_rows, leg]:
                    row += 1
            mid_stance_x = speed * CONFIG.dt * (row + 0.5 * stance_rows)
            footholds[k, leg, :2] = CORNERS[leg] + np.array([mid_stance_x, 0.0])
    x_ref = np.zeros((N, STATE_DIM))
    x_ref[:, 0] = x0_world[0] + speed * CONFIG.dt * np.arange(1, N + 1)
    x_ref[:, 1] = x0_world[1]
    x_ref[:, 2] = HEIGHT
    x_ref[:, X_LINVEL.start] = speed
    offset = np.array([x0_world[0], x0_world[1], 0.0])
    x0 = x0_world.copy()
    x0[X_POS] -= offset
    x_ref[:, X_POS] -= offset
    return MPCProblem(x0=x0, x_ref=x_ref, contacts=contacts, footholds=footholds - offset), offset


def random_problem(rng: np.random.Generator) -> MPCProblem:
    """Random state, reference (with yaw), contacts and footholds."""
    x0 = rng.normal(scale=0.2, size=STATE_DIM)
    x_ref = rng.normal(scale=0.2, size=(N, STATE_DIM))
    x0[5], x_ref[:, 5] = rng.uniform(-np.pi, np.pi), rng.uniform(-np.pi, np.pi, N)  # yaw
    contacts = rng.random((N, 4)) < 0.6
    footholds = rng.normal(scale=0.2, size=(N, 4, 3))
    return MPCProblem(x0=x0, x_ref=x_ref, contacts=contacts, footholds=footholds)


def re_tuple(shape: tuple[int, ...]) -> str:
    """Return the regex of ``str(shape)``."""
    return str(shape).replace("(", r"\(").replace(")", r"\)")


def fd_jacobian(fun, at: np.ndarray) -> np.ndarray:
    """Central finite differences of ``fun`` at ``at``, step eps^(1/3) scaled to the variable."""
    cols = []
    for j in range(at.size):
        h = FD_TOL * max(1.0, abs(at[j]))
        e = np.zeros_like(at)
        e[j] = h
        cols.append((fun(at + e) - fun(at - e)) / (2.0 * h))
    return np.stack(cols, axis=1)


def one_step_residuals(mpc: LinearMPC, problem: MPCProblem, sol, robot: RobotModel) -> np.ndarray:
    """Return max |centroidal_step(x_k, f_k) - x_{k+1}| per node, x_k from the solution."""
    origins, yaws = mpc.node_references(problem)
    prev = np.vstack([problem.x0, sol.states[:-1]])
    res = []
    for k in range(N):
        step = centroidal_step(
            prev[k],
            sol.forces[k],
            problem.contacts[k],
            problem.footholds[k],
            origins[k],
            robot.mass,
            robot.inertia_init,
            yaws[k],
            mpc.config.dt,
        )
        res.append(np.abs(step - sol.states[k]).max())
    return np.array(res)


def rollout(mpc: LinearMPC, problem: MPCProblem, forces: np.ndarray, robot: RobotModel) -> np.ndarray:
    """Return x_1..x_N (N, 12) of centroidal_step from x0 under ``forces`` (N, 12)."""
    origins, yaws = mpc.node_references(problem)
    x = problem.x0
    out = []
    for k in range(N):
        x = centroidal_step(
            x,
            forces[k],
            problem.contacts[k],
            problem.footholds[k],
            origins[k],
            robot.mass,
            robot.inertia_init,
            yaws[k],
            mpc.config.dt,
        )
        out.append(x)
    return np.array(out)


# ----------------------------------------------------------------------------------- dynamics


def test_dynamics_matrices_match_finite_differences_of_centroidal_step(robot):
    rng = np.random.default_rng(7)
    mpc = make_mpc(robot)
    problem = random_problem(rng)
    a, b, c = mpc.dynamics_matrices(problem)
    assert a.shape == (STATE_DIM, STATE_DIM) and b.shape == (N, STATE_DIM, FORCE_DIM) and c.shape == (12,)
    origins, yaws = mpc.node_references(problem)
    for k in range(N):

        def step(x, f, k=k):
            return centroidal_step(
                x,
                f,
                problem.contacts[k],
                problem.footholds[k],
                origins[k],
                robot.mass,
                robot.inertia_init,
                yaws[k],
                CONFIG.dt,
            )

        x = rng.normal(scale=0.3, size=STATE_DIM)
        f = rng.normal(scale=5.0, size=FORCE_DIM)
        np.testing.assert_allclose(fd_jacobian(lambda v, f=f: step(v, f), x), a, rtol=FD_TOL, atol=FD_TOL)
        np.testing.assert_allclose(fd_jacobian(lambda v, x=x: step(x, v), f), b[k], rtol=FD_TOL, atol=FD_TOL)
        np.testing.assert_allclose(a @ x + b[k] @ f + c, step(x, f), rtol=0, atol=1e-12)
        swing_cols = np.repeat(~problem.contacts[k], 3)
        assert np.all(b[k][:, swing_cols] == 0.0)


def test_node_references_are_the_reference_state_each_node_starts_from(robot):
    problem = random_problem(np.random.default_rng(3))
    origins, yaws = make_mpc(robot).node_references(problem)
    np.testing.assert_array_equal(origins[0], problem.x0[:3])
    np.testing.assert_array_equal(origins[1:], problem.x_ref[:-1, :3])
    assert yaws[0] == problem.x0[5]
    np.testing.assert_array_equal(yaws[1:], problem.x_ref[:-1, 5])


def test_solution_follows_centroidal_step_with_yaw_and_random_contacts(robot):
    # The matrix written into OSQP, for any yaw and contact pattern, is eq. 16.
    mpc = make_mpc(robot, TIGHT)
    for seed in (0, 1):
        problem = random_problem(np.random.default_rng(seed))
        sol = mpc.solve(problem)
        assert sol.success, sol.status
        assert one_step_residuals(mpc, problem, sol, robot).max() < 2.0 * primal_tol(TIGHT)


def test_optimum_matches_dense_kkt_when_no_inequality_is_active(robot):
    # Perturbed standing: forces stay well inside the pyramid and fz bounds, so the QP optimum
    # is the one of the equality-constrained problem, solved here densely from eq. 16, 18, 19.
    x0 = np.zeros(STATE_DIM)
    x0[2] = HEIGHT
    x0[3:5] = [0.02, -0.02]
    x0[6:12] = [0.05, -0.03, 0.02, 0.1, -0.1, 0.05]
    problem = standing_problem(x0)
    mpc = make_mpc(robot, TIGHT)
    sol = mpc.solve(problem)
    assert sol.success, sol.status

    a, b, c = mpc.dynamics_matrices(problem)
    nx = N * STATE_DIM
    w = np.tile(np.asarray(TIGHT.state_weights), N)
    f_ref = np.tile([0.0, 0.0, robot.mass * GRAVITY / 4.0] * 4, N)
    hess = np.diag(np.concatenate([2.0 * w, np.full(nx, 2.0 * TIGHT.force_weight)]))
    grad = np.concatenate([-2.0 * w * problem.x_ref.ravel(), -2.0 * TIGHT.force_weight * f_ref])
    a_eq = np.zeros((nx, 2 * nx))
    b_eq = np.tile(c, N)
    b_eq[:STATE_DIM] += a @ x0
    for k in range(N):
        rows = slice(STATE_DIM * k, STATE_DIM * (k + 1))
        a_eq[rows, rows] = np.eye(STATE_DIM)
        if k > 0:
            a_eq[rows, STATE_DIM * (k - 1) : STATE_DIM * k] = -a
        a_eq[rows, nx + FORCE_DIM * k : nx + FORCE_DIM * (k + 1)] = -b[k]
    kkt = np.block([[hess, a_eq.T], [a_eq, np.zeros((nx, nx))]])
    dense = np.linalg.solve(kkt, np.concatenate([-grad, b_eq]))
    states, forces = dense[:nx].reshape(N, STATE_DIM), dense[nx : 2 * nx].reshape(N, 4, 3)
    assert forces[:, :, 2].min() > TIGHT.fz_min + 1.0 and forces[:, :, 2].max() < TIGHT.fz_max - 1.0
    assert np.all(np.abs(forces[:, :, :2]) < TIGHT.mu * forces[:, :, 2:3] - 0.5)

    np.testing.assert_allclose(sol.states, states, atol=1e-4)
    np.testing.assert_allclose(sol.forces, forces.reshape(N, FORCE_DIM), atol=1e-2)


# ----------------------------------------------------------------------------------- behaviour


def test_standing_optimum_carries_the_weight_equally(robot):
    sol = make_mpc(robot, TIGHT).solve(standing_problem())
    assert sol.success, sol.status
    fz = sol.forces.reshape(N, 4, 3)[:, :, 2]
    weight = robot.mass * GRAVITY
    np.testing.assert_allclose(fz.sum(axis=1), weight, rtol=1e-4)
    np.testing.assert_allclose(fz, weight / 4.0, rtol=1e-3)
    np.testing.assert_allclose(sol.forces.reshape(N, 4, 3)[:, :, :2], 0.0, atol=1e-3)
    np.testing.assert_allclose(sol.states, standing_problem().x_ref, atol=1e-4)


def test_standing_with_paper_tolerances_after_a_trot(robot):
    # Default tolerances, and the same workspace first solves a trot (another contact pattern):
    # the applied first node still carries the weight, with no net horizontal force or torque.
    mpc = make_mpc(robot)
    mpc.solve(trot_problem(0, standing_problem().x0, 0.5)[0])
    problem = standing_problem()
    for _ in range(3):  # receding horizon on a constant problem, as the stack re-solves it
        sol = mpc.solve(problem)
        assert sol.success, sol.status
    f0 = sol.forces.reshape(N, 4, 3)[0]
    weight = robot.mass * GRAVITY
    net = f0.sum(axis=0)
    torque = np.cross(problem.footholds[0] - problem.x0[X_POS], f0).sum(axis=0)
    assert abs(net[2] - weight) < 0.02 * weight
    assert np.all(np.abs(net[:2]) < 0.05 * weight)
    assert np.all(np.abs(torque) < 0.2)  # N m
    # The split between the two diagonals is a near-flat direction of the paper's cost (5e-5 per
    # N^2), so at eps 1e-4 the legs are only roughly equal (exact at tight tolerances, above).
    assert np.all(np.abs(f0[:, 2] - weight / 4.0) < 0.25 * weight / 4.0)
    np.testing.assert_allclose(sol.states[: N // 2, X_POS], problem.x_ref[: N // 2, X_POS], atol=2e-3)


def test_trot_solutions_are_dynamically_consistent_and_feasible(robot):
    mpc = make_mpc(robot)
    speed = 0.5
    x_world = standing_problem().x0  # at rest
    tol = primal_tol(CONFIG)
    start_vx = []
    for step in range(4):
        problem, offset = trot_problem(step, x_world, speed)
        sol = mpc.solve(problem)
        assert sol.success, sol.status
        assert sol.forces.shape == (N, FORCE_DIM) and sol.states.shape == (N, STATE_DIM)
        np.testing.assert_array_equal(sol.footholds, problem.footholds)

        assert one_step_residuals(mpc, problem, sol, robot).max() < 2.0 * tol
        np.testing.assert_allclose(rollout(mpc, problem, sol.forces, robot), sol.states, atol=0.02)

        forces = sol.forces.reshape(N, 4, 3)
        stance = problem.contacts
        assert np.all(forces[~stance] == 0.0)  # exactly
        fx, fy, fz = (forces[:, :, j][stance] for j in range(3))
        assert np.all(np.abs(fx) <= CONFIG.mu * fz + tol)
        assert np.all(np.abs(fy) <= CONFIG.mu * fz + tol)
        assert np.all(fz >= CONFIG.fz_min - tol) and np.all(fz <= CONFIG.fz_max + tol)

        vx = sol.states[:, X_LINVEL.start]
        assert abs(vx[-1] - speed) < 0.1 * speed  # the horizon reaches the reference
        assert vx[0] > problem.x0[X_LINVEL.start]  # and the first node accelerates toward it
        start_vx.append(problem.x0[X_LINVEL.start])
        x_world = sol.states[0].copy()
        x_world[X_POS] += offset
    assert np.all(np.diff(start_vx) > 0.0)


def test_warm_start_reduces_iterations(robot):
    speed = 0.5
    x_world = standing_problem().x0
    x_world[X_LINVEL.start] = speed
    mpc = make_mpc(robot)
    warm, cold = [], []
    for step in range(4):
        problem, offset = trot_problem(step, x_world, speed)
        sol = mpc.solve(problem)  # warm-started from the previous solve after step 0
        warm.append(sol.iterations)
        fresh = make_mpc(robot)
        cold.append(fresh.solve(problem).iterations)
        x_world = sol.states[0].copy()
        x_world[X_POS] += offset
    assert warm[0] == cold[0]  # the first solve of an instance is a cold start
    assert sum(warm[1:]) < 0.6 * sum(cold[1:]), (warm, cold)

    mpc.reset()
    after_reset = mpc.solve(problem).iterations
    assert after_reset > warm[-1]


def test_solver_failure_returns_unsuccessful_solution(robot):
    problem, _ = trot_problem(0, standing_problem().x0, 0.5)
    sol = make_mpc(robot, dataclasses.replace(CONFIG, max_iter=1)).solve(problem)
    assert not sol.success
    assert sol.status == "maximum iterations reached"
    assert sol.iterations == 1
    assert sol.forces.shape == (N, FORCE_DIM) and sol.solve_time > 0.0

    timed_out = make_mpc(robot, solver_settings={"time_limit": 1e-9}).solve(problem)
    assert not timed_out.success
    assert "time limit" in timed_out.status


@pytest.mark.parametrize(
    ("field", "shape"),
    [("x0", (11,)), ("x_ref", (N - 1, STATE_DIM)), ("contacts", (N, 3)), ("footholds", (N, 4, 2))],
)
def test_bad_problem_shapes_raise_value_error(robot, field, shape):
    mpc = make_mpc(robot)
    problem = dataclasses.replace(standing_problem(), **{field: np.zeros(shape)})
    expected = {"x0": (12,), "x_ref": (N, 12), "contacts": (N, 4), "footholds": (N, 4, 3)}[field]
    with pytest.raises(ValueError, match=rf"{field}.*expected shape {re_tuple(expected)}, got {re_tuple(shape)}"):
        mpc.solve(problem)
    with pytest.raises(ValueError, match=field):
        mpc.dynamics_matrices(problem)


def test_non_finite_problem_raises_value_error(robot):
    x0 = standing_problem().x0
    x0[4] = np.nan
    with pytest.raises(ValueError, match="x0: expected finite values, got 1 NaN"):
        make_mpc(robot).solve(standing_problem(x0))


def test_bad_constructor_arguments_raise_value_error(robot):
    with pytest.raises(ValueError, match=r"inertia_body must have shape \(3, 3\), got \(2, 2\)"):
        LinearMPC(CONFIG, robot.mass, np.eye(2))
    with pytest.raises(ValueError, match="mass"):
        LinearMPC(CONFIG, -1.0, robot.inertia_init)
    with pytest.raises(ValueError, match="fz_min"):
        LinearMPC(dataclasses.replace(CONFIG, fz_min=30.0), robot.mass, robot.inertia_init)
    with pytest.raises(ValueError, match="state_weights must have 12 entries, got 3"):
        LinearMPC(dataclasses.replace(CONFIG, state_weights=(1.0, 1.0, 1.0)), robot.mass, robot.inertia_init)


def test_problem_size_matches_the_layout(robot):
    mpc = make_mpc(robot)
    assert mpc.n_variables == N * (STATE_DIM + FORCE_DIM) == 576
    assert mpc.n_constraints == N * (STATE_DIM + 4 + 16)


def test_bench_script_smoke(capsys):
    path = Path(__file__).resolve().parents[1] / "scripts" / "bench_mpc.py"
    spec = importlib.util.spec_from_file_location("bench_mpc", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    results = module.main(["--solves", "6", "--preset", "paper"])
    assert results["paper"]["failures"] == 0
    assert results["paper"]["median_ms"] > 0.0
    assert "iterations: median" in capsys.readouterr().out
