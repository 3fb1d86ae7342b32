"""gym.make_vec of the registered env: the batched native env as its vector entry point (and
its default mode), Gymnasium's sync/async vector envs as before; step_each, whose callback closes
an env's step (and may restart it) while the pool runs the others."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import solo_gym
from solo_gym import native

pytestmark = pytest.mark.skipif(not native.AVAILABLE, reason="the native backend is not built")

COMMON = dict(controller="linear", observation="footstep", lean_info=True, episode_duration=1.0)


@pytest.mark.parametrize("mode", ["vector_entry_point", None])  # None: make_vec's default, once registered
def test_make_vec_builds_the_batched_env_whose_env_i_is_the_single_env_seeded_s_plus_i(mode):
    from solo_gym.vector import NativeVectorEnv

    vec = gym.make_vec(solo_gym.ENV_ID, num_envs=2, vectorization_mode=mode, threads=2, **COMMON)
    singles = [gym.make(solo_gym.ENV_ID, **COMMON) for _ in range(2)]
    try:
        assert isinstance(vec, NativeVectorEnv) and vec.num_envs == 2 and vec.threads == 2
        assert vec.spec.id == solo_gym.ENV_ID and vec.spec.kwargs["vectorization_mode"] == "vector_entry_point"
        obs, _ = vec.reset(seed=5)
        np.testing.assert_array_equal(obs, np.stack([env.reset(seed=5 + i)[0] for i, env in enumerate(singles)]))
        rng = np.random.default_rng(0)
        for _ in range(4):
            actions = rng.uniform(-1, 1, vec.action_space.shape)
            obs, rewards, *_ = vec.step(actions)
            for i, env in enumerate(singles):
                single_obs, single_reward, *_ = env.step(actions[i])
                np.testing.assert_array_equal(obs[i], single_obs)
                assert rewards[i] == single_reward
    finally:
        vec.close()
        for env in singles:
            env.close()


def test_max_episode_steps_of_make_vec_truncates_and_names_the_ending_then_autoresets():
    vec = gym.make_vec(solo_gym.ENV_ID, num_envs=2, max_episode_steps=3, **COMMON)
    try:
        first, _ = vec.reset(seed=0)
        zeros = np.zeros(vec.action_space.shape)
        steps = [vec.step(zeros) for _ in range(4)]
        assert [s[3].tolist() for s in steps[:3]] == [[False, False], [False, False], [True, True]]
        assert steps[2][4]["termination"].tolist() == ["time_limit", "time_limit"]
        obs, rewards, terminated, truncated, _ = steps[3]  # the next episode's first observation
        assert not truncated.any() and not terminated.any() and (rewards == 0).all()
        single = gym.make(solo_gym.ENV_ID, **COMMON)
        single.reset(seed=0)
        np.testing.assert_array_equal(obs[0], single.reset()[0])  # the env's own generator goes on
        single.close()
    finally:
        vec.close()
    with pytest.raises(ValueError, match="max_episode_steps must be in 1 or more"):
        gym.make_vec(solo_gym.ENV_ID, num_envs=2, max_episode_steps=0, **COMMON)


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_sync_and_async_modes_still_vectorise_gym_make_envs(mode):
    vec = gym.make_vec(solo_gym.ENV_ID, num_envs=2, vectorization_mode=mode, max_episode_steps=2, visual_meshes=False)
    try:
        assert type(vec) is (gym.vector.SyncVectorEnv if mode == "sync" else gym.vector.AsyncVectorEnv)
        vec.reset(seed=0)
        zeros = np.zeros(vec.action_space.shape)  # joint targets: no controller
        truncated = [vec.step(zeros)[3].tolist() for _ in range(2)]
        assert truncated == [[False, False], [True, True]]  # Gymnasium's TimeLimit around each env
    finally:
        vec.close()


def test_the_vector_entry_point_says_which_mode_vectorises_other_envs():
    with pytest.raises(ValueError, match='needs a controller.*vectorization_mode="sync"'):
        gym.make_vec(solo_gym.ENV_ID, num_envs=2)
    with pytest.raises(ValueError, match="backend='native'.*vectorization_mode"):
        gym.make_vec(solo_gym.ENV_ID, num_envs=2, controller="linear", backend="python")
    with pytest.raises(gym.error.Error, match="wrappers"):
        gym.make_vec(
            solo_gym.ENV_ID, num_envs=2, vectorization_mode="vector_entry_point", wrappers=[lambda e: e], **COMMON
        )


@pytest.mark.parametrize("threads", [1, 2])  # 1: the batch in one call, then the callbacks
def test_step_each_restarts_an_env_in_its_callback_and_an_error_there_leaves_the_env_usable(threads):
    from solo_gym.vector import NativeVectorEnv

    vec = NativeVectorEnv(3, threads=threads, autoreset_mode="disabled", **COMMON)
    single = gym.make(solo_gym.ENV_ID, **COMMON, friction=0.6)
    try:
        vec.reset(seed=0)
        zeros = np.zeros(vec.action_space.shape)
        seen, restarted = [], {}

        def close(i, obs, reward, terminated, truncated, info):
            seen.append(i)
            if i == 1:  # a new world while the others may still be stepping
                restarted[i] = vec.reset_at(i, seed=9, options={"friction": 0.6})[0]

        vec.step_each(zeros, close)
        assert sorted(seen) == [0, 1, 2]
        np.testing.assert_array_equal(restarted[1], single.reset(seed=9)[0])
        obs, *_ = vec.step(zeros)
        np.testing.assert_array_equal(obs[1], single.step(zeros[1])[0])  # env 1 goes on in its new episode

        def fail(i, *_):
            raise RuntimeError(f"callback of env {i}")

        times = vec.call("time")
        with pytest.raises(RuntimeError, match="callback of env"):
            vec.step_each(zeros, fail)
        assert vec.call("time") == tuple(t + vec.envs[0].control_period for t in times)  # all stepped
        vec.step(zeros)  # the pool is free again
    finally:
        vec.close()
        single.close()
