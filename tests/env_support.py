"""Checks that a copied or pickled env continues exactly as the original does."""

from __future__ import annotations

import copy
import pickle

import numpy as np


def clones_mid_episode(env, seed: int = 2, steps: int = 30) -> list:
    """Reset ``env`` with ``seed``, step it ``steps`` times with zero actions; return a pickled and a deep copy."""
    env.reset(seed=seed)
    for _ in range(steps):
        env.step(np.zeros(env.action_space.shape))
    return [pickle.loads(pickle.dumps(env)), copy.deepcopy(env)]


def assert_clones_continue(env, clones: list, steps: int = 10, seed: int = 0) -> None:
    """Step ``env`` and each clone with the same random actions: observations and rewards equal to the bit."""
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        action = rng.uniform(-1, 1, env.action_space.shape)
        obs, reward, *_ = env.step(action)
        for clone in clones:
            got, got_reward, *_ = clone.step(action)
            np.testing.assert_array_equal(got, obs)
            assert got_reward == reward
