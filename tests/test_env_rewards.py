"""The env's and the residual policy's rewards: one module, the numbers of the formulas they replaced."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import solo_gym
from solo_gym.rewards import (
    RESIDUAL_REWARD_TERMS,
    RESIDUAL_REWARDS,
    REWARD_TERMS,
    ResidualReward,
    ResidualRewardConfig,
    RewardConfig,
)


def _old_env_reward(velocity, command, torque, action, prev_action) -> float:
    """The env's reward as it was written before the shared module (standing step)."""
    dx, dy, dz = velocity[0] - command[0], velocity[1] - command[1], velocity[2] - command[2]
    diff = action - prev_action
    total = 0
    total += 1.0 * math.exp(-(dx * dx + dy * dy) / 0.25)
    total += 0.5 * math.exp(-(dz * dz) / 0.25)
    total += -1e-3 * float(np.dot(torque, torque))
    total += -0.01 * float(np.dot(diff, diff))
    total += 0.1 * 1.0
    return float(total)


def _old_residual_reward(physics, action, info, terminated, residual_weight, fall_penalty) -> float:
    """The residual policy's reward as it was written before the shared module."""
    velocity, command = info["base_velocity"], info["command"]
    failed = terminated and info.get("termination") not in (None, "time_limit")
    if failed:
        tracking = 0.0
    else:
        e_v = float((velocity[0] - command[0]) ** 2 + (velocity[1] - command[1]) ** 2)
        e_w = float((velocity[2] - command[2]) ** 2)
        tracking = math.exp(-e_v / 0.04) + 0.5 * math.exp(-e_w / 0.1)
    rot = physics.xmat_base_view
    pitch = -math.asin(max(-1.0, min(1.0, float(rot[6]))))
    roll = math.atan2(float(rot[7]), float(rot[8]))
    torque = np.asarray(physics.actuator_force_view, dtype=float)
    terms = {
        "tracking": tracking,
        "survival": fall_penalty if failed else 1.0,
        "attitude": 0.0 if failed else roll * roll + pitch * pitch,
        "residual": float(np.mean(np.square(np.clip(action, -1.0, 1.0)))),
        "effort": 0.0 if failed else float(np.dot(torque, torque)),
    }
    weights = {"tracking": 1.0, "survival": 0.5, "attitude": -2.0, "residual": residual_weight, "effort": -1e-3}
    return float(sum(weights[name] * value for name, value in terms.items()))


def test_the_env_reward_is_the_old_formula_bit_for_bit_until_a_fall():
    env = gym.make(solo_gym.ENV_ID, command="s-turn")
    env.reset(seed=3)
    rng = np.random.default_rng(1)
    prev_action = np.zeros(12)
    fell = False
    for k in range(400):
        action = rng.uniform(-0.3, 0.3, 12) * (1.0 if k < 100 else 6.0)  # then wild: a fall
        _, reward, terminated, truncated, info = env.step(action)
        assert tuple(info["reward_terms"]) == REWARD_TERMS
        if terminated:
            assert info["termination"] == "fall"
            assert info["reward_terms"]["alive"] == 0.0
            fell = True
            break
        torque = env.unwrapped.physics.actuator_force_view
        old = _old_env_reward(info["base_velocity"], info["command"], torque, np.clip(action, -1, 1), prev_action)
        assert reward == old, k  # bit for bit
        prev_action = np.clip(action, -1, 1)
        assert not truncated
    assert fell
    env.close()


@pytest.mark.parametrize("backend", ["python", "native"])
def test_the_reward_with_a_controller_is_the_old_formula(backend):
    # The same formula under the whole stack: bit for bit on the Python backend; on the native one
    # the yaw-frame velocity and Σ τ² come out of the env step's native call (C++'s atan2 and sum
    # against numpy's), so the torque term agrees to rounding.
    if backend == "native":
        from native_support import require_native_or_skip  # tests/native_support.py

        require_native_or_skip()
    env = gym.make(solo_gym.ENV_ID, controller="linear", command="s-turn", backend=backend)
    env.reset(seed=3)
    physics = env.unwrapped.physics
    rng = np.random.default_rng(1)
    prev_action = np.zeros(8)
    for k in range(40):
        action = rng.uniform(-1.0, 1.0, 8)
        _, reward, terminated, _, info = env.step(action)
        assert not terminated
        old = _old_env_reward(info["base_velocity"], info["command"], physics.actuator_force_view, action, prev_action)
        yaw = math.atan2(physics.xmat_base_view[3], physics.xmat_base_view[0])
        c, s = math.cos(yaw), math.sin(yaw)
        vx, vy = physics.qvel_view[:2]
        np.testing.assert_allclose(info["base_velocity"][:2], [c * vx + s * vy, -s * vx + c * vy], rtol=0, atol=1e-13)
        if backend == "python":
            assert reward == old, k  # bit for bit
        else:
            assert math.isclose(reward, old, rel_tol=1e-13, abs_tol=1e-13), k
        prev_action = action
    env.close()


@pytest.mark.parametrize("name", ["default", "robust"])
def test_the_residual_reward_is_the_old_formula_bit_for_bit(name):
    from agents.envs import RandomisedEnv

    config = RESIDUAL_REWARDS[name]
    reward = ResidualReward(config)
    env = RandomisedEnv("linear", seed=7, reward=reward)
    env.reset()
    rng = np.random.default_rng(2)
    for k in range(40):
        action = rng.uniform(-1.2, 1.2, 8).astype(np.float32)
        _, r, terminated, truncated, info = env.step(action)
        action = np.clip(np.asarray(action, dtype=float), -1.0, 1.0)  # what the env hands the reward
        assert tuple(info["agent_reward_terms"]) == RESIDUAL_REWARD_TERMS
        physics = env._current.unwrapped.physics
        old = _old_residual_reward(physics, action, info, terminated, config.residual, config.fall_penalty)
        assert r == old, k
        # The same step, counted as a fall: the tracking, attitude and torque terms drop, alive is the penalty.
        failing = {**info, "termination": "fall"}
        r_fail, terms = reward(env._current, action, failing, True)
        assert r_fail == _old_residual_reward(physics, action, failing, True, config.residual, config.fall_penalty)
        assert terms["alive"] == config.fall_penalty and terms["lin_vel_tracking"] == 0.0
        if terminated or truncated:
            env.reset()
    env.close()


def test_the_env_and_the_residual_reward_share_their_term_names():
    assert set(REWARD_TERMS) & set(RESIDUAL_REWARD_TERMS) == {
        "lin_vel_tracking",
        "yaw_rate_tracking",
        "torque",
        "alive",
    }
    assert set(RewardConfig().weights()) == set(REWARD_TERMS)
    assert set(ResidualRewardConfig().weights()) == set(RESIDUAL_REWARD_TERMS)
    assert RewardConfig().sigma_lin_vel == 0.25 and ResidualRewardConfig().sigma_lin_vel == 0.04


def test_the_residual_config_takes_its_old_field_names():
    old = ResidualRewardConfig(tracking=2.0, survival=0.3, effort=-2e-3, sigma_linvel=0.09)
    assert old == ResidualRewardConfig(
        lin_vel_tracking=2.0, yaw_rate_tracking=1.0, alive=0.3, torque=-2e-3, sigma_lin_vel=0.09
    )
    assert "tracking" not in old.weights() and old.weights()["alive"] == 0.3
