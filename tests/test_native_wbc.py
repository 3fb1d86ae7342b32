"""The native whole-body controller against the Python one (controllers/wbc.py) on seeded inputs."""

from __future__ import annotations

import numpy as np
import pytest
from native_support import assert_same_arrays, require_native_or_skip, robot  # tests/native_support.py

from controllers.config import GRAVITY, N_LEGS, WBCConfig
from controllers.wbc import WBCSolverSettings, WholeBodyController

require_native_or_skip()

from native_blocks import NativeWholeBodyController  # noqa: E402  tests/native_blocks.py

ARRAYS = ("q_des", "v_des", "tau_ff", "f_qp", "qddot", "f_comp", "delta_qddot_base", "delta_f")
PATTERNS = [np.array(c, dtype=bool) for c in ((1, 0, 0, 1), (0, 1, 1, 0), (1, 1, 1, 1), (1, 1, 0, 1))]


def random_tick(rng: np.random.Generator, contacts: np.ndarray) -> tuple:
    """Inputs of one tick around the trot: tilted, moving base, feet near stance, noisy MPC forces."""
    f = np.zeros((N_LEGS, 3))
    f[contacts, 2] = robot().mass * GRAVITY / contacts.sum()
    f += 2.0 * rng.standard_normal((N_LEGS, 3))
    return (
        0.05 * rng.standard_normal(3),
        0.3 * rng.standard_normal(3),
        0.5 * rng.standard_normal(3),
        contacts,
        robot().foot_pos_base_init + 0.02 * rng.standard_normal((N_LEGS, 3)),
        0.3 * rng.standard_normal((N_LEGS, 3)),
        3.0 * rng.standard_normal((N_LEGS, 3)),
        rng.standard_normal(3) * (0.5, 0.2, 0.5),
        f.ravel(),
    )


def run_both(config: WBCConfig, solver: WBCSolverSettings, n_ticks: int = 150, seed: int = 0) -> int:
    """Feed both controllers the same ticks; assert every output agrees; return the OSQP ticks."""
    rng = np.random.default_rng(seed)
    python = WholeBodyController(robot(), config, solver)
    native = NativeWholeBodyController(robot(), config, solver)
    osqp_ticks = 0
    for k in range(n_ticks):
        args = random_tick(rng, PATTERNS[k % len(PATTERNS)])
        a, b = python.compute(*args), native.compute(*args)
        assert (b.qp_success, b.qp_status, b.qp_iterations) == (a.qp_success, a.qp_status, a.qp_iterations), k
        assert_same_arrays(a, b, ARRAYS)
        osqp_ticks += a.qp_iterations > 0
    np.testing.assert_allclose(native.q_cmd, python.q_cmd, rtol=0, atol=1e-12)
    assert native.n_qp_failures == python.n_qp_failures
    return osqp_ticks


@pytest.mark.parametrize("compensation", [True, False])
def test_native_wbc_matches_python_closed_form_and_osqp(compensation):
    # Random forces violate the pyramid on some ticks: both the closed form and OSQP run.
    osqp_ticks = run_both(WBCConfig(compensation=compensation), WBCSolverSettings())
    assert 0 < osqp_ticks < 150


def test_native_wbc_matches_python_with_osqp_on_every_tick():
    # The same OSQP library, data and settings: same status, same iterations, same iterate.
    assert run_both(WBCConfig(), WBCSolverSettings(closed_form_when_inactive=False)) == 150


def test_native_wbc_failed_qp_falls_back_like_python():
    solver = WBCSolverSettings(max_iter=1, closed_form_when_inactive=False)
    python = WholeBodyController(robot(), WBCConfig(), solver)
    native = NativeWholeBodyController(robot(), WBCConfig(), solver)
    args = random_tick(np.random.default_rng(3), PATTERNS[0])
    a, b = python.compute(*args), native.compute(*args)
    assert not b.qp_success and b.qp_status == a.qp_status
    assert native.n_qp_failures == 1
    assert_same_arrays(a, b, ARRAYS)


def test_native_task_kinematics_and_reset_match_python():
    rng = np.random.default_rng(1)
    q = np.array(robot().q_init)
    q[7:] += 0.2 * rng.standard_normal(12)
    q[3:7] = (0.03, -0.05, 0.0, 1.0)
    q[3:7] /= np.linalg.norm(q[3:7])
    v = rng.standard_normal(18)
    python, native = WholeBodyController(robot()), NativeWholeBodyController(robot())
    assert_same_arrays(python.task_kinematics(q, v), native.task_kinematics(q, v), ("feet_pos", "jacobian", "drift"))
    args = random_tick(rng, PATTERNS[0])
    first = native.compute(*args)
    native.reset(robot().q_init[7:])
    again = native.compute(*args)
    for name in ARRAYS:  # a reset replays bit-identically
        np.testing.assert_array_equal(getattr(again, name), getattr(first, name))


def test_native_wbc_rejects_bad_input_like_python():
    native = NativeWholeBodyController(robot())
    args = list(random_tick(np.random.default_rng(2), PATTERNS[0]))
    bad_shape = args.copy()
    bad_shape[4] = np.zeros((3, 3))
    with pytest.raises(ValueError, match=r"feet_pos_h: expected shape \(4, 3\)"):
        native.compute(*bad_shape)
    not_finite = args.copy()
    not_finite[1] = np.array([np.nan, 0.0, 0.0])
    with pytest.raises(ValueError, match="non-finite"):
        native.compute(*not_finite)
    with pytest.raises(ValueError, match="out of range"):
        NativeWholeBodyController(robot(), WBCConfig(q1=0.0))
