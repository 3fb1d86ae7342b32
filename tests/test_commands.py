"""Velocity command profiles: the paper's knots, smoothness, random draws, validation."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from solo_gym.commands import (
    COMMAND_NAMES,
    CallableCommand,
    KnotCommand,
    RandomCommandConfig,
    make_command,
    random_command,
    s_turn_command,
    straight_command,
)

# The paper's scenarios (§V-B, Fig. 7).
STRAIGHT_KNOTS = {
    "t": [0, 1, 2, 3, 4, 6, 7, 8, 9],
    "vx": [0, 0, 0.25, 0.5, 0.8, 0.8, 0.5, 0.25, 0],
}
S_TURN_KNOTS = {
    "t": [0, 1, 3, 4, 6, 7, 9, 10, 11],
    "vx": [0, 0.25, 0.5, 0.5, 0.5, 0.5, 0.5, 0.25, 0],
    "wz": [0, 0.8, -0.8, -0.8, 0.8, 0.8, -0.8, 0, 0],
}


def test_straight_hits_its_knots_exactly():
    cmd = make_command("straight")
    assert cmd.duration == 11.0
    for t, vx in zip(STRAIGHT_KNOTS["t"], STRAIGHT_KNOTS["vx"], strict=True):
        assert cmd(float(t)).tolist() == [vx, 0.0, 0.0]
    np.testing.assert_array_equal(cmd.evaluate(np.array(STRAIGHT_KNOTS["t"], float))[:, 0], STRAIGHT_KNOTS["vx"])
    assert cmd(10.5).tolist() == [0.0, 0.0, 0.0]  # at rest after the last knot


def test_s_turn_hits_its_knots_exactly():
    cmd = make_command("s-turn")
    assert cmd.duration == 11.0
    for t, vx, wz in zip(S_TURN_KNOTS["t"], S_TURN_KNOTS["vx"], S_TURN_KNOTS["wz"], strict=True):
        assert cmd(float(t)).tolist() == [vx, 0.0, wz]
    values = cmd.evaluate(np.array(S_TURN_KNOTS["t"], float))
    np.testing.assert_array_equal(values[:, 0], S_TURN_KNOTS["vx"])
    np.testing.assert_array_equal(values[:, 2], S_TURN_KNOTS["wz"])


@pytest.mark.parametrize("cmd", [straight_command(), s_turn_command()], ids=["straight", "s-turn"])
def test_profiles_are_continuous_in_velocity_and_acceleration(cmd):
    h = 1e-4
    t = np.arange(0.0, cmd.duration + h / 2, h)
    v = cmd.evaluate(t)
    acc = np.diff(v, axis=0) / h
    jerk = np.diff(acc, axis=0) / h
    # Bounded acceleration and jerk everywhere: no velocity or acceleration jumps, knots included.
    assert np.abs(acc).max() < 3.0  # m/s² (largest: 1.6 rad/s in 2 s, peak slope 15/8 × 0.8)
    assert np.abs(jerk).max() < 10.0
    for knot in cmd.times:
        i = int(round(knot / h))
        if 0 < i < len(acc):
            # Zero slope on both sides of each knot.
            np.testing.assert_allclose(acc[i - 1], 0.0, atol=1e-3)
            np.testing.assert_allclose(acc[i], 0.0, atol=1e-3)


def test_scalar_and_vectorised_evaluation_agree():
    cmd = s_turn_command()
    t = np.linspace(-1.0, 12.0, 401)
    np.testing.assert_allclose(cmd.evaluate(t), np.array([cmd(float(x)) for x in t]), atol=1e-15)


def test_random_command_is_reproducible_and_in_range():
    cfg = RandomCommandConfig()
    a = random_command(np.random.default_rng(3))
    b = random_command(np.random.default_rng(3))
    c = random_command(np.random.default_rng(4))
    assert a == b and a != c
    t = np.linspace(0.0, a.duration, 2001)
    v = a.evaluate(t)
    assert np.abs(v[:, 0]).max() <= cfg.vx_max
    assert np.abs(v[:, 1]).max() <= cfg.vy_max
    assert np.abs(v[:, 2]).max() <= cfg.wz_max
    assert a(0.0).tolist() == [0.0, 0.0, 0.0]
    assert a.times[-1] >= a.duration
    assert np.abs(v).max() > 0  # it moves
    assert a.duration == 11.0


def test_random_needs_a_generator():
    with pytest.raises(ValueError, match="needs a numpy.random.Generator"):
        make_command("random")
    with pytest.raises(TypeError, match="numpy.random.Generator"):
        random_command(42)  # type: ignore[arg-type]


def test_unknown_name_lists_the_valid_ones():
    with pytest.raises(ValueError, match="unknown command 'zigzag'.*straight, s-turn, random"):
        make_command("zigzag")
    assert COMMAND_NAMES == ("straight", "s-turn", "random")


def test_non_callable_is_rejected():
    with pytest.raises(TypeError, match="command must be one of straight, s-turn, random"):
        make_command(3.0)  # type: ignore[arg-type]


def test_callable_command_passes_values_through():
    cmd = make_command(lambda t: (0.1 * t, -0.2, 0.3))
    assert isinstance(cmd, CallableCommand)
    assert cmd.duration == 11.0
    np.testing.assert_allclose(cmd(2.0), [0.2, -0.2, 0.3])
    np.testing.assert_allclose(cmd.evaluate(np.array([0.0, 1.0])), [[0.0, -0.2, 0.3], [0.1, -0.2, 0.3]])
    assert make_command(cmd, duration=5.0).duration == 5.0


@pytest.mark.parametrize(
    "fn, error, match",
    [
        (lambda t: (0.1, 0.2), ValueError, r"must return 3 values .* shape \(2,\)"),
        (lambda t: (0.1, 0.2, 0.3, 0.4), ValueError, r"must return 3 values .* shape \(4,\)"),
        (lambda t: (0.1, float("nan"), 0.3), ValueError, "must return finite values"),
        (lambda t: (0.1, float("inf"), 0.3), ValueError, "must return finite values"),
        (lambda t: ("fast", 0.0, 0.0), TypeError, "must return 3 numbers"),
        (lambda t: None, ValueError, r"must return 3 values .* shape \(\)"),
    ],
)
def test_bad_callable_output_is_reported(fn, error, match):
    cmd = make_command(fn)
    with pytest.raises(error, match=match):
        cmd(0.5)


def test_knot_command_validation():
    with pytest.raises(ValueError, match="strictly increasing"):
        KnotCommand(name="x", times=np.array([0.0, 0.0]), values=np.zeros((2, 3)), duration=1.0)
    with pytest.raises(ValueError, match=r"values \(K, 3\)"):
        KnotCommand(name="x", times=np.array([0.0, 1.0]), values=np.zeros((2, 2)), duration=1.0)


def test_commands_pickle():
    cmd = random_command(np.random.default_rng(0))
    assert pickle.loads(pickle.dumps(cmd)) == cmd
    np.testing.assert_array_equal(pickle.loads(pickle.dumps(cmd))(3.3), cmd(3.3))
