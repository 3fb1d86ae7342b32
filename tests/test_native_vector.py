"""The cheap vector path of the native backend: ``lean_info`` and :class:`solo_gym.vector.SubprocVectorEnv`.

A lean info is the full info's subset with the same values (the episodes are unchanged); the
subprocess vector env gives the episodes of gymnasium's ``SyncVectorEnv`` over the same env
functions, seeds and actions, autoresets included.
"""

from __future__ import annotations

import functools

import gymnasium as gym
import numpy as np
import pytest

import solo_gym  # noqa: F401  (registers the env)
from solo_gym.env import LEAN_INFO_KEYS
from solo_gym.perturbations import BasePush, SensorNoise
from solo_gym.vector import SubprocVectorEnv

ENV = "solo_gym/Solo12-v0"
NOISE = SensorNoise(gyro=0.02, encoder_pos=1e-3, encoder_vel=0.05, seed=1)


def test_lean_info_is_the_full_infos_subset_and_the_episode_is_unchanged():
    push = (BasePush(20.0, start=0.1, duration=0.1),)
    full = gym.make(ENV, controller="linear", command="random", pushes=push)
    lean = gym.make(ENV, controller="linear", command="random", pushes=push, lean_info=True)
    rng = np.random.default_rng(0)
    (obs_f, info_f), (obs_l, info_l) = full.reset(seed=3), lean.reset(seed=3)
    np.testing.assert_array_equal(obs_f, obs_l)
    assert set(info_l) == set(LEAN_INFO_KEYS)
    pushed = False
    for _ in range(15):
        action = rng.uniform(-1, 1, 8)
        a, b = full.step(action), lean.step(action)
        np.testing.assert_array_equal(a[0], b[0])
        assert a[1:4] == b[1:4]
        info_f, info_l = a[4], b[4]
        assert set(LEAN_INFO_KEYS) <= set(info_l) <= set(info_f) - {"mpc_status", "reward_terms"}
        for key, value in info_l.items():
            np.testing.assert_array_equal(value, info_f[key], err_msg=key)
        pushed |= "push_force" in info_l  # the keys of events stay
    assert pushed
    with pytest.raises(TypeError, match="lean_info must be True or False"):
        gym.make(ENV, lean_info="yes")


def assert_same_step(a: tuple, b: tuple, where: str) -> None:
    for name, x, y in zip(("obs", "reward", "terminated", "truncated"), a[:4], b[:4], strict=True):
        np.testing.assert_array_equal(x, y, err_msg=f"{where} {name}")
    assert a[4].keys() == b[4].keys(), where
    for key in a[4]:
        if isinstance(a[4][key], dict):
            assert a[4][key].keys() == b[4][key].keys(), f"{where} {key}"
            for sub in a[4][key]:
                np.testing.assert_array_equal(a[4][key][sub], b[4][key][sub], err_msg=f"{where} {key}.{sub}")
        else:
            np.testing.assert_array_equal(a[4][key], b[4][key], err_msg=f"{where} {key}")


@pytest.mark.parametrize("lean_info", [False, True])
def test_subproc_vector_env_gives_the_episodes_of_single_envs(lean_info):
    # Short episodes (0.3 s): each env ends and autoresets inside the run; noise and the native
    # backend (where built) as the RL envs use them.
    make = functools.partial(
        gym.make,
        ENV,
        controller="linear",
        command="random",
        episode_duration=0.3,
        sensor_noise=NOISE,
        lean_info=lean_info,
    )
    vector, reference = SubprocVectorEnv([make] * 2), gym.vector.SyncVectorEnv([make] * 2)
    try:
        assert vector.metadata["autoreset_mode"] == reference.metadata["autoreset_mode"]
        assert vector.observation_space == reference.observation_space
        obs_v, info_v = vector.reset(seed=7)
        obs_r, info_r = reference.reset(seed=7)
        np.testing.assert_array_equal(obs_v, obs_r)
        assert info_v.keys() == info_r.keys()
        rng = np.random.default_rng(0)
        ended = 0
        for k in range(40):
            actions = rng.uniform(-1, 1, (2, 8))
            a, b = vector.step(actions), reference.step(actions)
            assert_same_step(a, b, f"step {k}")
            ended += int(np.sum(a[2] | a[3]))
        assert ended >= 4  # both envs went through autoresets
        # Seeds per env, and attribute calls reach the workers.
        np.testing.assert_array_equal(vector.reset(seed=[3, 4])[0], reference.reset(seed=[3, 4])[0])
        assert vector.call("control_period") == (0.02, 0.02)
    finally:
        vector.close()
        reference.close()


def test_subproc_vector_env_errors():
    vector = SubprocVectorEnv([functools.partial(gym.make, ENV)] * 2)
    try:
        vector.reset(seed=0)
        with pytest.raises(ValueError, match=r"actions: expected shape \(2, 12\)"):
            vector.step(np.zeros((3, 12)))
        bad = np.zeros((2, 12))
        bad[1, 0] = np.nan
        with pytest.raises(ValueError, match="action"):  # the env's own error, raised again here
            vector.step(bad)
        with pytest.raises(TypeError, match="actions must be real numbers, got complex values"):
            vector.step(np.full((2, 12), 0.5j))  # not cast to 0 (the imaginary part dropped)
        vector.step(np.zeros((2, 12)))  # still usable
        with pytest.raises(ValueError, match="expected 2 seeds"):
            vector.reset(seed=[1])
    finally:
        vector.close()
    vector.close()  # twice: nothing to do
    with pytest.raises(RuntimeError, match="closed"):
        vector.step(np.zeros((2, 12)))
    with pytest.raises(ValueError, match="at least one env"):
        SubprocVectorEnv([])
