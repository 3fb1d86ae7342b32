"""NativeVectorEnv: many native envs stepped in one call on a C++ thread pool (solo_gym.vector)."""

from __future__ import annotations

import functools
import os

import gymnasium as gym
import numpy as np
import pytest
from native_support import step_alike  # tests/native_support.py

import solo_gym
from solo_gym import native
from solo_gym.perturbations import BasePush, SensorNoise

pytestmark = pytest.mark.skipif(not native.AVAILABLE, reason="the native backend is not built")

# Short episodes (1 s), the footstep observation of the learning code, a lean info.
COMMON = dict(controller="linear", observation="footstep", lean_info=True, episode_duration=1.0)


def _vector(n: int, threads: int = 2, env_kwargs=None, **common):
    from solo_gym.vector import NativeVectorEnv

    return NativeVectorEnv(n, threads=threads, env_kwargs=env_kwargs, **{**COMMON, **common})


@pytest.mark.parametrize("threads", [1, 2])  # 2: steps closed and resets run beside the others' ticks
@pytest.mark.parametrize("variant", ["linear", "nonlinear"])
def test_env_i_seeded_s_is_the_single_native_env_seeded_s_through_resets(variant, threads):
    # Per-env options (a push, sensor noise) and autoresets; more envs than threads.
    per_env = [{}, {"pushes": (BasePush(25.0, start=0.2),)}, {"sensor_noise": SensorNoise(seed=3)}]
    common = {**COMMON, "controller": variant}
    # 0.02-s env steps: episodes of 15 (linear) and 10 (DDP) steps, ended by their time limit.
    common["episode_duration"] = 0.3 if variant == "linear" else 0.2
    steps = 40 if variant == "linear" else 25
    vec = _vector(
        3, threads=threads, env_kwargs=per_env, controller=variant, episode_duration=common["episode_duration"]
    )
    singles = [gym.make(solo_gym.ENV_ID, backend="native", **common, **kw) for kw in per_env]
    try:
        obs, _ = vec.reset(seed=7)
        assert np.array_equal(obs, np.stack([env.reset(seed=7 + i)[0] for i, env in enumerate(singles)]))
        assert step_alike(vec, singles, steps, np.random.default_rng(0)) >= 3
    finally:
        vec.close()
        for env in singles:
            env.close()


def _take(results: dict, i: int, *result) -> None:
    results[i] = result


def test_an_env_left_out_of_a_step_is_left_as_it_is():
    # step_each(active=...): the envs left out neither step nor restart nor get a call, their
    # rows unread (a NaN there is no error); the others step as single envs do, autoresets included.
    per_env = [{}, {"pushes": (BasePush(25.0, start=0.1),)}, {}]
    common = {**COMMON, "episode_duration": 0.2}
    vec = _vector(3, env_kwargs=per_env, episode_duration=0.2)
    singles = [gym.make(solo_gym.ENV_ID, backend="native", **common, **kw) for kw in per_env]
    rng = np.random.default_rng(1)
    try:
        vec.reset(seed=2)
        for i, env in enumerate(singles):
            env.reset(seed=2 + i)
        autoreset = [False] * 3
        steps, resets = [0] * 3, 0
        for k in range(40):
            active = rng.uniform(size=3) < 0.6
            actions = rng.uniform(-1.0, 1.0, (3, 8))
            actions[~active] = np.nan
            results: dict = {}
            vec.step_each(actions, functools.partial(_take, results), active=active)
            assert sorted(results) == list(np.flatnonzero(active)), k
            for i in results:
                if autoreset[i]:
                    single = (singles[i].reset()[0], 0.0, False, False)
                    resets += 1
                else:
                    single = singles[i].step(actions[i])[:4]
                    steps[i] += 1
                autoreset[i] = single[2] or single[3]
                assert np.array_equal(single[0], results[i][0]) and single[1:] == results[i][1:4], (k, i)
        assert min(steps) >= 10 and resets >= 3  # episodes of 10 steps: each env through one and more
        with pytest.raises(ValueError, match="active: expected 3 booleans"):
            vec.step_each(np.zeros((3, 8)), lambda *_: None, active=[1, 0, 1])
    finally:
        vec.close()
        for env in singles:
            env.close()


def test_num_envs_is_n_envs_and_the_spaces_are_batched():
    from solo_gym.vector import NativeVectorEnv

    vec = NativeVectorEnv(num_envs=2, **COMMON)  # as gym.make_vec's vector entry point passes it
    try:
        assert vec.num_envs == 2 and vec.threads == min(2, os.cpu_count() or 1)
        obs, _ = vec.reset(seed=0)
        assert obs.shape == (2, *vec.single_observation_space.shape) == vec.observation_space.shape
        obs, rewards, terminated, truncated, infos = vec.step(np.zeros(vec.action_space.shape))
        assert rewards.shape == terminated.shape == truncated.shape == (2,)
        assert infos["termination"].tolist() == [None, None]
    finally:
        vec.close()
    with pytest.raises(ValueError, match="n_envs=3 and num_envs=2"):
        NativeVectorEnv(3, num_envs=2, **COMMON)


@pytest.mark.parametrize(
    "bad, message",
    [
        (lambda a: a.__setitem__((1, 3), np.nan), "env 1: action must be finite"),
        (lambda a: a.__setitem__((2, 0), np.inf), "env 2: action must be finite"),
    ],
)
def test_a_bad_row_names_its_env_and_steps_nothing(bad, message):
    vec = _vector(3)
    try:
        vec.reset(seed=0)
        times = vec.call("time")
        actions = np.zeros(vec.action_space.shape)
        bad(actions)
        with pytest.raises(ValueError, match=message):
            vec.step(actions)
        assert vec.call("time") == times  # nothing stepped
        with pytest.raises(ValueError, match=r"env 0: action must be real numbers"):
            vec.step(np.zeros(vec.action_space.shape, dtype=complex))
        with pytest.raises(ValueError, match=r"expected shape \(3, 8\)"):
            vec.step(np.zeros((2, 8)))
        with pytest.raises(ValueError, match=r"env 0: action must have shape \(8,\)"):
            vec.step(np.zeros((3, 7)))
        with pytest.raises(ValueError, match="numeric array"):
            vec.step([["a"] * 8] * 3)
        assert vec.call("time") == times
        vec.step(np.zeros(vec.action_space.shape))  # still usable
    finally:
        vec.close()


def test_a_diverged_env_ends_its_episode_while_the_others_go_on():
    per_env = [{}, {"pushes": (BasePush(1e12, start=0.1),)}, {}]  # a push no simulation survives
    vec = _vector(3, env_kwargs=per_env, observation="default")
    try:
        vec.reset(seed=0)
        for _ in range(12):
            obs, _, terminated, _, infos = vec.step(np.zeros(vec.action_space.shape))
            if terminated.any():
                break
        assert terminated.tolist() == [False, True, False]
        assert infos["termination"][1] == "diverged" and np.isfinite(obs).all()
        obs, rewards, terminated, _, _ = vec.step(np.zeros(vec.action_space.shape))  # env 1 starts again
        assert rewards[1] == 0.0 and not terminated.any()
    finally:
        vec.close()


def test_threads_options_and_closing_twice():
    from solo_gym.vector import NativeVectorEnv

    with pytest.raises(ValueError, match="threads"):
        NativeVectorEnv(2, threads=0, **COMMON)
    with pytest.raises(TypeError, match="threads"):
        NativeVectorEnv(2, threads=1.5, **COMMON)
    with pytest.raises(ValueError, match="backend='native'"):
        NativeVectorEnv(2, backend="python", **COMMON)
    with pytest.raises(ValueError, match="env_kwargs"):
        NativeVectorEnv(2, env_kwargs=[{}], **COMMON)
    vec = NativeVectorEnv(2, threads=16, **COMMON)  # more threads than cores: allowed
    assert vec.threads == 16
    vec.reset(seed=0)
    vec.step(np.zeros(vec.action_space.shape))
    vec.close()
    vec.close()
    with pytest.raises(RuntimeError, match="closed"):
        vec.step(np.zeros(vec.action_space.shape))


def test_a_breakdown_in_a_pool_thread_ends_that_env_as_the_single_env_ends_it():
    # Readings far past what the robot can do (finite): the WBC's torques overflow in C++.
    from solo_gym.env import Solo12Env

    vec = _vector(3, observation="default")
    single = Solo12Env(backend="native", **{**COMMON, "observation": "default"})
    try:
        vec.reset(seed=0)
        single.reset(seed=1)
        for _ in range(3):
            vec.step(np.zeros(vec.action_space.shape))
            single.step(np.zeros(single.action_space.shape))
        for physics in (vec.envs[1].physics, single.physics):
            physics.data.sensordata[physics.sensor_slices.joint_vel] = 1e300
        _, _, terminated, _, infos = vec.step(np.zeros(vec.action_space.shape))
        *_, single_info = single.step(np.zeros(single.action_space.shape))
        assert terminated.tolist() == [False, True, False]
        assert infos["termination"][1] == single_info["termination"] == "controller_error"
        assert infos["error"][1] == single_info["error"]
        assert single_info["error"].startswith("ControllerError: ")
    finally:
        vec.close()


def test_bad_input_inside_a_pool_thread_is_a_value_error_naming_the_env():
    vec = _vector(3, observation="default")
    try:
        vec.reset(seed=0)
        vec.step(np.zeros(vec.action_space.shape))
        physics = vec.envs[2].physics
        physics.data.sensordata[physics.sensor_slices.joint_vel] = np.nan
        with pytest.raises(ValueError, match="env 2: measurement.v_joints: expected finite values"):
            vec.step(np.zeros(vec.action_space.shape))
        assert vec.call("time") == (0.04, 0.04, 0.02)  # the others stepped, env 2 left mid-step
    finally:
        vec.close()


@pytest.mark.parametrize("threads", [1, 2])
def test_an_env_stepped_in_python_beside_the_pools_gives_its_single_envs_episode(threads):
    # A measurement_hook makes env 1's step Python's (a call back per tick): it runs while the
    # pool runs envs 0 and 2, whose tasks start as their steps begin; all as single envs.
    def hook(physics, measurement):
        return measurement

    per_env = [{}, {"measurement_hook": hook}, {"pushes": (BasePush(25.0, start=0.1),)}]
    vec = _vector(3, threads=threads, env_kwargs=per_env, episode_duration=0.3)
    singles = [
        gym.make(solo_gym.ENV_ID, backend="native", **{**COMMON, "episode_duration": 0.3}, **kw) for kw in per_env
    ]
    try:
        vec.reset(seed=3)
        for i, env in enumerate(singles):
            env.reset(seed=3 + i)
        assert step_alike(vec, singles, 20, np.random.default_rng(1)) >= 3
        hooked = singles[1].unwrapped
        assert hooked.pool_task(hooked.begin_step(np.zeros(8))) is None  # its step is Python's indeed
    finally:
        vec.close()
        for env in singles:
            env.close()
