"""The native linear MPC (controllers/native/linear_mpc.py) against the Python LinearMPC, its reference.

Both solve the same QP (the Python class lays it out) with the same OSQP library: on the same
problems, in the same order (warm starts included), they take the same iterations to the same
iterate, up to the rounding of the B entries (numpy vs C++ summation order).
"""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import osqp
import pytest
from mpc_problems import trot_problem  # tests/mpc_problems.py
from native_support import assert_close, require_native_or_skip, robot  # tests/native_support.py

import solo_gym  # noqa: F401  (registers the env)
from controllers import native
from controllers.config import MPCConfig
from controllers.mpc import make_mpc
from controllers.mpc.base import CentroidalBody, MPCProblem
from controllers.mpc.linear import LinearMPC
from controllers.stack import ControlStack

require_native_or_skip()

from controllers.native.linear_mpc import NativeLinearMPC  # noqa: E402

CONFIG = MPCConfig()
# The B entries differ by rounding (≈1e-16 relative); OSQP's iterations carry that to ≈1e-11.
SOLUTION_TOLERANCE = 1e-8


def pair(config: MPCConfig = CONFIG, **options) -> tuple[LinearMPC, NativeLinearMPC]:
    r = robot()
    python = LinearMPC(config, r.mass, r.inertia_init, **options)
    return python, NativeLinearMPC(config, r.mass, r.inertia_init, **options)


def seeded_problems(seed: int, n: int) -> list[MPCProblem]:
    """Trot problems at every gait phase with random references and a perturbed state."""
    rng = np.random.default_rng(seed)
    problems = []
    for k in range(n):
        v_ref = (rng.uniform(-0.5, 1.0), rng.uniform(-0.3, 0.3), rng.uniform(-0.8, 0.8))
        p = trot_problem(phase=k % 16, v_ref=v_ref, v0=(rng.uniform(0.0, 0.6), rng.uniform(-0.1, 0.1), 0.0))
        p.x0 = p.x0 + rng.normal(0.0, 0.01, 12)
        p.footholds = p.footholds + np.concatenate(
            [rng.normal(0.0, 0.01, (*p.footholds.shape[:2], 2)), np.zeros((*p.footholds.shape[:2], 1))], axis=2
        )
        problems.append(p)
    return problems


def assert_same_solution(a, b, name: str) -> None:
    assert (b.success, b.status, b.iterations) == (a.success, a.status, a.iterations), name
    assert_close(b.forces, a.forces, f"{name} forces", SOLUTION_TOLERANCE)
    assert_close(b.states, a.states, f"{name} states", SOLUTION_TOLERANCE)
    np.testing.assert_array_equal(b.footholds, a.footholds)
    np.testing.assert_array_equal(b.forces == 0.0, a.forces == 0.0)  # swing feet: exact zeros in both


def test_native_mpc_uses_the_osqp_library_of_the_osqp_package():
    assert native.OSQP_LIBRARY == osqp.ext_builtin.__file__
    assert native.OSQP_VERSION and native.OSQP_VERSION[0].isdigit()


@pytest.mark.parametrize("seed", [0, 1])
def test_warm_started_sequence_matches_the_python_mpc(seed):
    python, nat = pair()
    for k, problem in enumerate(seeded_problems(seed, 40)):
        assert_same_solution(python.solve(problem), nat.solve(problem), f"solve {k}")


def test_reset_makes_a_cold_start_as_in_python():
    python, nat = pair()
    problems = seeded_problems(2, 12)
    for problem in problems:
        python.solve(problem), nat.solve(problem)
    python.reset(), nat.reset()
    a, b = python.solve(problems[0]), nat.solve(problems[0])
    assert_same_solution(a, b, "after reset")
    # A reset native MPC replays a fresh one exactly (a replayed episode is bit-identical).
    fresh = pair()[1]
    nat.reset()
    for k, problem in enumerate(problems[:5]):
        x, y = nat.solve(problem), fresh.solve(problem)
        np.testing.assert_array_equal(x.forces, y.forces, err_msg=f"solve {k}")
        assert x.iterations == y.iterations


def test_solver_settings_and_failures_match():
    # Overridden settings (rho set after setup, fixed rho) and an iteration limit that stops
    # short: the same unsuccessful status and iterate, kept as the next warm start by both.
    python, nat = pair(dataclasses.replace(CONFIG, max_iter=10), solver_settings={"adaptive_rho": False, "rho": 0.3})
    for k, problem in enumerate(seeded_problems(3, 6)):
        a, b = python.solve(problem), nat.solve(problem)
        assert not a.success
        assert_same_solution(a, b, f"solve {k}")


def test_bad_problems_raise_the_errors_of_the_python_mpc():
    python, nat = pair()
    good = seeded_problems(4, 1)[0]
    bad_shape = dataclasses.replace(good, x_ref=good.x_ref[:-1])
    bad_value = dataclasses.replace(good, footholds=np.where(np.arange(3) == 1, np.nan, good.footholds))
    for problem in (bad_shape, bad_value):
        with pytest.raises(ValueError) as want:
            python.solve(problem)
        with pytest.raises(ValueError) as got:
            nat.solve(problem)
        assert str(got.value) == str(want.value)


def test_stack_backends_pick_their_linear_mpc():
    body = CentroidalBody(robot().mass, robot().inertia_init)
    assert type(make_mpc("linear", CONFIG, body, stack_backend="native")) is NativeLinearMPC
    assert type(make_mpc("linear", CONFIG, body, stack_backend="python")) is LinearMPC
    assert type(make_mpc("linear", CONFIG, body)) is LinearMPC  # the reference unless asked
    assert type(ControlStack(robot(), "linear", backend="native").mpc) is NativeLinearMPC
    assert type(ControlStack(robot(), "linear", backend="python").mpc) is LinearMPC
    with pytest.raises(ValueError, match="unknown backend 'gpu'; valid: python, native"):
        make_mpc("linear", CONFIG, body, stack_backend="gpu")


@pytest.mark.parametrize("estimator", ["filter", "ground_truth"])
def test_open_loop_replay_of_a_python_episodes_mpc_problems(estimator):
    # The problems a Python-stack episode posed to its MPC (a push, a turning command), solved in
    # order by fresh Python and native MPCs: the same solutions, solve by solve.
    env = gym.make(
        "solo_gym/Solo12-v0",
        controller="linear",
        command=lambda t: (0.4, 0.1, 0.5),
        estimator=estimator,
        episode_duration=1.0,
        backend="python",
    )
    stack = env.unwrapped.stack
    problems, solve = [], stack.mpc.solve

    def recording_solve(problem):
        problems.append(problem)
        return solve(problem)

    stack.mpc.solve = recording_solve
    env.reset(seed=0)
    physics = env.unwrapped.physics
    for k in range(50):
        physics.data.xfrc_applied[physics.base_body, 1] = 30.0 if 20 <= k < 25 else 0.0
        env.step(np.zeros(8))
    env.close()
    assert len(problems) == 50  # one per MPC period of 20 ms
    python, nat = pair()
    for k, problem in enumerate(problems):
        assert_same_solution(python.solve(problem), nat.solve(problem), f"solve {k}")
