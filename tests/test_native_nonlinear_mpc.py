"""The DDP variants' period in C++ (controllers.native.nonlinear_mpc) against the Python reference.

The problems of recorded Python episodes (a push, sensor noise, random footstep residuals) are
solved in sequence by the C++ period (OCP, shifted warm start, DDP, read-out) and by the
reference classes: the numpy DDP (the reference solver) and the same C++ DDP on the OCP the
Python class builds. Same statuses and iterations at every solve, the solutions to rounding,
a failed solve in the middle included (the warm start is kept across it).
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from native_support import assert_close, require_native_or_skip  # tests/native_support.py

import solo_gym  # noqa: F401  (registers the env)
from controllers.mpc import build_variant, make_mpc
from controllers.mpc.base import CentroidalBody, MPCProblem
from solo_gym.perturbations import BasePush, SensorNoise

require_native_or_skip()

from controllers.native.nonlinear_mpc import NativeFootstepsMPC, NativeNonlinearMPC  # noqa: E402

DDP_VARIANTS = ("nonlinear", "footsteps")
# OCPs assembled in C++ and numpy differ in the last bits (the node inertias' products); DDP
# iterates carry that to ≈1e-10 of the forces' scale over a horizon.
TOLERANCE = 1e-8
NOISE = SensorNoise(imu_orientation=0.005, gyro=0.02, accelerometer=0.1, encoder_pos=1e-3, encoder_vel=0.05, seed=4)


def command(t: float) -> tuple[float, float, float]:
    return (0.5 * min(t / 0.6, 1.0), 0.1, 0.6 * math.sin(2.0 * t))


def recorded_problems(variant: str, steps: int = 40) -> tuple[list[MPCProblem], CentroidalBody, object]:
    """Run a Python-backend episode and return the MPC problems of its periods, the body and the MPC config."""
    push = (BasePush(30.0, direction=90.0, start=0.3, duration=0.1),)
    env = gym.make(
        "solo_gym/Solo12-v0", controller=variant, backend="python", command=command, pushes=push, sensor_noise=NOISE
    )
    stack = env.unwrapped.stack
    problems = []
    solve = stack.mpc.solve

    def recording(problem):
        problems.append(problem)
        return solve(problem)

    stack.mpc.solve = recording
    env.reset(seed=3)
    rng = np.random.default_rng(3)
    for _ in range(steps):
        env.step(rng.uniform(-1, 1, 8))
    robot, cfg = stack.robot, stack.config
    body = CentroidalBody(robot.mass, robot.inertia_init, robot.com_offset_init, cfg.planner.shoulders_xy)
    return problems, body, cfg.mpc


def non_finite(problem: MPCProblem) -> MPCProblem:
    x0 = np.array(problem.x0, dtype=float)
    x0[7] = np.nan
    return MPCProblem(x0=x0, x_ref=problem.x_ref, contacts=problem.contacts, footholds=problem.footholds)


@pytest.mark.parametrize("variant", DDP_VARIANTS)
def test_the_native_period_solves_as_the_reference_classes(variant):
    problems, body, config = recorded_problems(variant)
    assert len(problems) >= 30
    problems.insert(12, non_finite(problems[12]))  # a failed solve: the warm start is kept across it
    native = make_mpc(variant, config, body, stack_backend="native")
    assert isinstance(native, NativeNonlinearMPC if variant == "nonlinear" else NativeFootstepsMPC)
    references = {name: build_variant(variant, config, body, solver=name) for name in ("numpy", "native")}
    statuses = set()
    for j, problem in enumerate(problems):
        got = native.solve(problem)
        statuses.add(got.status)
        for name, reference in references.items():
            want = reference.solve(problem)
            where = f"solve {j} against the {name} DDP"
            assert (got.success, got.status, got.iterations) == (want.success, want.status, want.iterations), where
            if not want.success:
                assert np.isnan(got.forces).all() and np.isnan(got.states).all(), where
                np.testing.assert_array_equal(got.footholds, want.footholds, err_msg=where)
                continue
            for field in ("forces", "states", "footholds"):
                assert_close(getattr(got, field), getattr(want, field), f"{where}: {field}", TOLERANCE)
    assert "non-finite input" in statuses and len(statuses) >= 2
    # reset: a cold start again, as the reference's.
    native.reset()
    references["numpy"].reset()
    assert_close(native.solve(problems[5]).forces, references["numpy"].solve(problems[5]).forces, "cold", TOLERANCE)


def test_bad_problem_shapes_raise_the_reference_errors():
    problems, body, config = recorded_problems("nonlinear", steps=2)
    native = make_mpc("nonlinear", config, body, stack_backend="native")
    reference = build_variant("nonlinear", config, body, solver="numpy")
    bad = MPCProblem(
        x0=problems[0].x0[:6], x_ref=problems[0].x_ref, contacts=problems[0].contacts, footholds=problems[0].footholds
    )
    with pytest.raises(ValueError) as want:
        reference.solve(bad)
    with pytest.raises(ValueError) as got:
        native.solve(bad)
    assert str(got.value) == str(want.value)


@pytest.mark.parametrize("variant", DDP_VARIANTS)
def test_a_ddp_variant_with_another_solver_keeps_its_python_period(variant):
    # The DDP variants solve their whole period in C++ on the native backend; the reference
    # class (any of its solvers) plugged in keeps a Python period.
    env = gym.make("solo_gym/Solo12-v0", controller=variant, backend="native")
    env.reset(seed=0)
    stack = env.unwrapped.stack
    assert stack.core.solves_mpc
    robot, cfg = stack.robot, stack.config
    body = CentroidalBody(robot.mass, robot.inertia_init, robot.com_offset_init, cfg.planner.shoulders_xy)
    for solver in ("numpy", "native"):  # the reference class, with its Python period
        stack.mpc = build_variant(variant, cfg.mpc, body, solver=solver)
        assert not stack.core.solves_mpc
    env.step(np.zeros(8))
    assert stack.info()["mpc_solves"] == 1


@pytest.mark.parametrize("variant", DDP_VARIANTS)
def test_measured_latency_in_the_native_period(variant):
    # latency="measured": the delay is the C++ solve's wall clock (at least one tick).
    env = gym.make("solo_gym/Solo12-v0", controller=variant, backend="native", latency="measured", command=command)
    env.reset(seed=1)
    assert env.unwrapped.stack.core.solves_mpc
    ages = []
    for _ in range(15):
        _, _, terminated, _, info = env.step(np.zeros(8))
        assert not terminated
        ages.append(info["mpc_solution_age"])
    assert info["mpc_solves"] == 15 and info["mpc_failures"] == 0
    assert min(ages) >= 1
