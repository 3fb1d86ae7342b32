"""Solo12Env's description of itself: its constructor arguments and its observation layout."""

from __future__ import annotations

import inspect
import pickle

import numpy as np

from solo_gym.env import OBS_DIM, OBS_LAYOUT, Solo12Env, obs_layout
from solo_gym.rewards import RewardConfig


def test_config_dict_holds_every_constructor_argument():
    reward = RewardConfig(alive=0.3)
    env = Solo12Env(friction=0.8, reward=reward, command="s-turn")
    config = env.config_dict()
    names = [name for name in inspect.signature(Solo12Env.__init__).parameters if name != "self"]
    assert sorted(config) == sorted(names)
    assert config["friction"] == 0.8 and config["command"] == "s-turn" and config["reward"]["alive"] == 0.3
    # A pickled env keeps them (and continues: tests/test_env.py).
    assert pickle.loads(pickle.dumps(env)).config_dict() == config
    env.close()


def test_the_observation_dimension_follows_the_layout():
    assert OBS_DIM == 46 and max(s.stop for s in OBS_LAYOUT.values()) == OBS_DIM
    slots = sorted(obs_layout(8).values(), key=lambda s: s.start)
    assert [s.start for s in slots[1:]] == [s.stop for s in slots[:-1]]  # contiguous, from 0
    env = Solo12Env(controller="linear")
    assert env.observation_space.shape == (slots[-1].stop,) == (42,)
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(obs[env.obs_layout["command"]], env.command(0.0))
    env.close()


def test_the_env_of_each_mode_is_its_own_class_and_stays_it_through_copies():
    import copy

    import gymnasium as gym
    import pytest

    from solo_gym.env_controller import ControllerEnv
    from solo_gym.env_joint_targets import JointTargetEnv

    plain, driven = Solo12Env(), Solo12Env(controller="linear", backend="python")
    assert type(plain) is JointTargetEnv and type(driven) is ControllerEnv
    assert isinstance(plain, Solo12Env) and isinstance(driven, Solo12Env)
    assert (plain.action_space.shape, driven.action_space.shape) == ((12,), (8,))
    made = gym.make("solo_gym/Solo12-v0", controller="nonlinear", backend="python")
    assert type(made.unwrapped) is ControllerEnv and made.unwrapped.controller == "nonlinear"
    for env in (plain, driven):
        env.reset(seed=1)
        assert type(pickle.loads(pickle.dumps(env))) is type(env) is type(copy.deepcopy(env))
    with pytest.raises(ValueError, match="needs a controller"):
        ControllerEnv()
    with pytest.raises(ValueError, match="takes no controller"):
        JointTargetEnv(controller="linear")
    for env in (plain, driven, made):
        env.close()
