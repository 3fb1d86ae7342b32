"""solo_gym/Solo12-v0 with the paper's stack inside: copies continue, errors, commands, control period."""

from __future__ import annotations

import copy
import logging
import pickle

import gymnasium as gym
import numpy as np
import pytest

import solo_gym
from controllers.config import GaitConfig, MPCConfig, StackConfig
from controllers.errors import ControllerError
from solo_gym.env import RewardConfig, lin_vel_tracking
from solo_gym.perturbations import BasePush, SensorNoise


def make(**kwargs) -> gym.Env:
    kwargs.setdefault("visual_meshes", False)
    return gym.make(solo_gym.ENV_ID, **kwargs)


def assert_same_step(a: tuple, b: tuple) -> None:
    obs_a, reward_a, terminated_a, truncated_a, info_a = a
    obs_b, reward_b, terminated_b, truncated_b, info_b = b
    np.testing.assert_array_equal(obs_a, obs_b)
    assert (reward_a, terminated_a, truncated_a) == (reward_b, terminated_b, truncated_b)
    assert info_a.keys() == info_b.keys()
    for key, value in info_a.items():
        if isinstance(value, np.ndarray):
            np.testing.assert_array_equal(value, info_b[key], err_msg=key)
        else:
            assert value == info_b[key], key


# --- copies continue -------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "variant, options",
    [
        ("linear", {"sensor_noise": SensorNoise(gyro=0.01, encoder_vel=0.02, seed=5)}),
        ("footsteps", {"estimator": "ground_truth"}),
    ],
)
def test_a_pickled_or_copied_env_continues_exactly(variant, options):
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.5, 0.5, (16, 8))
    env = make(
        controller=variant,
        command="s-turn",
        pushes=(BasePush(15.0, direction=-60.0, start=0.12, duration=0.1),),
        **options,
    )
    env.reset(seed=4)
    for action in actions[:8]:  # into the push
        env.step(action)
    pickled = pickle.loads(pickle.dumps(env))
    copied = copy.deepcopy(env)
    for action in actions[8:]:
        original = env.step(action)
        assert_same_step(pickled.step(action), original)
        assert_same_step(copied.step(action), original)
    assert original[4]["mpc_solves"] > 0


def test_a_copy_made_before_reset_asks_for_reset():
    clone = pickle.loads(pickle.dumps(make(controller="linear").unwrapped))
    with pytest.raises(RuntimeError, match=r"reset\(\) before step\(\)"):
        clone.step(np.zeros(8))


# --- which errors end an episode ----------------------------------------------------------------
def test_a_controller_error_in_the_stack_ends_the_episode_with_its_reason():
    # Python stack: its tick is the one replaced (the native one-call ticks: tests/test_native_stack.py).
    env = make(controller="linear", episode_duration=1.0, backend="python")
    env.reset(seed=0)
    stack = env.unwrapped.stack
    real_tick, ticks = stack.tick, []

    def tick(measurement, command, ground_truth=None):
        # The real stack, failing numerically at its 25th tick (as a singular QP would).
        ticks.append(1)
        if len(ticks) == 25:
            raise ControllerError("WBC QP: non-finite solution")
        return real_tick(measurement, command, ground_truth)

    stack.tick = tick
    _, _, terminated, _, info = env.step(np.zeros(8))
    assert not terminated and info["termination"] is None
    obs, reward, terminated, truncated, info = env.step(np.zeros(8))
    assert terminated and not truncated
    assert info["termination"] == "controller_error"
    assert info["error"] == "ControllerError: WBC QP: non-finite solution"
    assert reward == 0.0 and np.isfinite(obs).all()
    assert len(ticks) == 25  # the step stopped at the failing tick


def test_other_exceptions_propagate():
    calls = []

    def hook(physics, measurement):
        calls.append(1)
        if len(calls) == 5:
            raise ValueError("sensor model broke")
        return measurement

    env = make(controller="linear", measurement_hook=hook)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="sensor model broke"):
        env.step(np.zeros(8))

    # A shape bug reaching the stack is a bug, not a controller that lost the robot.
    readings = []

    def truncate_later(physics, measurement):
        readings.append(1)
        return measurement if len(readings) < 3 else measurement._replace(q_joints=measurement.q_joints[:11])

    env = make(controller="linear", measurement_hook=truncate_later)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"\(12,\)"):
        env.step(np.zeros(8))


@pytest.mark.parametrize("returned", [None, "no reading", ()])
def test_a_measurement_hook_that_returns_no_measurement_is_a_clear_type_error(returned):
    env = make(controller="linear", measurement_hook=lambda physics, measurement: returned)
    with pytest.raises(
        TypeError, match=rf"measurement_hook must return the Measurement .* got {type(returned).__name__}"
    ):
        env.reset(seed=0)  # the stack's first reading goes through the hook too
    calls = []

    def later(physics, measurement):
        calls.append(1)
        return measurement if len(calls) < 3 else returned

    env = make(controller="linear", measurement_hook=later)
    env.reset(seed=0)
    with pytest.raises(
        TypeError, match=rf"measurement_hook must return the Measurement .* got {type(returned).__name__}"
    ):
        env.step(np.zeros(8))


def test_a_bad_backend_variable_is_named_with_the_valid_values(monkeypatch):
    monkeypatch.setenv("SOLO_GYM_BACKEND", "fortran")
    with pytest.raises(
        ValueError, match=r"SOLO_GYM_BACKEND='fortran' names no control-stack backend; valid: python, native"
    ):
        make(controller="linear")
    make(controller="linear", backend="python")  # an explicit backend does not read it


# --- commands: requested and applied --------------------------------------------------------------
def test_the_stack_the_observation_and_the_reward_get_the_applied_command(caplog):
    fast = make(controller="linear", command=lambda t: (10.0, 0.0, 0.0), episode_duration=0.2)
    limit = make(controller="linear", command=lambda t: (1.0, 0.0, 0.0), episode_duration=0.2)
    with caplog.at_level(logging.WARNING, logger="solo_gym.env"):
        fast.reset(seed=0)
        limit.reset(seed=0)
        for _ in range(5):
            obs_fast, reward_fast, *_, info_fast = fast.step(np.zeros(8))
            obs_limit, reward_limit, *_, info_limit = limit.step(np.zeros(8))
    # 10 m/s is walked exactly as 1 m/s, and measured against 1 m/s.
    np.testing.assert_array_equal(obs_fast, obs_limit)
    assert reward_fast == reward_limit
    np.testing.assert_array_equal(info_fast["command"], [1.0, 0.0, 0.0])
    np.testing.assert_array_equal(info_fast["command_requested"], [10.0, 0.0, 0.0])
    expected = lin_vel_tracking(info_fast["base_velocity"], np.array([1.0, 0.0, 0.0]), RewardConfig().sigma_lin_vel)
    assert info_fast["reward_terms"]["lin_vel_tracking"] == expected
    assert info_fast["commands_clipped"] == 5 * fast.unwrapped.ticks_per_step and info_limit["commands_clipped"] == 0
    assert caplog.text.count("outside command_limits") == 1


def test_command_limits_option_reaches_the_stack():
    env = make(controller="linear", command=lambda t: (1.6, 0.0, 0.0), command_limits=(2.0, 0.5, 1.2))
    assert env.unwrapped.stack.config.command_limits == (2.0, 0.5, 1.2)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(8))
    np.testing.assert_array_equal(info["command"], [1.6, 0.0, 0.0])
    assert info["commands_clipped"] == 0
    with pytest.raises(ValueError, match="command_limits wz must be a finite number > 0"):
        make(controller="linear", command_limits=(2.0, 0.5, -1.0))


# --- control period ---------------------------------------------------------------------------------
def test_the_control_period_is_the_stacks_mpc_period():
    assert make(controller="linear").unwrapped.control_period == StackConfig().gait.dt
    slow = StackConfig(mpc_every=30, gait=GaitConfig(dt=0.03), mpc=MPCConfig(dt=0.03))
    env = make(controller="linear", stack_config=slow).unwrapped
    assert env.control_period == 0.03 and env.ticks_per_step == 30
    with pytest.raises(ValueError, match="multiple of the control tick"):
        make(controller="linear", control_period=0.0205, physics_dt=0.0005)
