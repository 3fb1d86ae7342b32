"""The footstep observation written by the native core equals the one built in Python, to the last bit.

On the native backend :func:`solo_gym.footstep_obs.footstep_observation` has the C++ core write
the observation in one call (numpy's sin and cos of the gait phase added in Python); the Python
path builds it from ``stack.footstep_features``. Both read the same stack, over whole seeded
episodes of the real env (random residual actions, sensor noise).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from native_support import require_native_or_skip  # tests/native_support.py

import solo_gym  # noqa: F401  (registers the env)
import solo_gym.env_controller
from solo_gym.footstep_obs import (
    FOOTSTEP_OBS_DIM,
    FOOTSTEP_OBS_LAYOUT,
    footstep_observation,
    footstep_observation_from_features,
)
from solo_gym.perturbations import SensorNoise

require_native_or_skip()

NOISE = SensorNoise(imu_orientation=0.005, gyro=0.02, accelerometer=0.1, encoder_pos=1e-3, encoder_vel=0.05, seed=4)
PREV = FOOTSTEP_OBS_LAYOUT["prev_action"]


def make_env(variant: str, **kwargs):
    return gym.make(
        "solo_gym/Solo12-v0",
        controller=variant,
        observation="footstep",
        backend="native",
        command="s-turn",
        episode_duration=2.0,
        visual_meshes=False,
        **kwargs,
    )


@pytest.mark.parametrize(
    ("variant", "noise", "seed"), [("linear", None, 0), ("footsteps", None, 1), ("linear", NOISE, 2)]
)
def test_native_observation_equals_the_python_one_at_every_step(variant, noise, seed):
    env = make_env(variant, sensor_noise=noise)
    stack = env.unwrapped.stack
    assert hasattr(stack.core, "write_footstep_observation")  # the native writer is the one tested
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed)
    steps, phases = 0, set()
    while True:
        # The env's observation (the native writer's), against the Python one of the same stack now.
        want = footstep_observation_from_features(stack, info["command"], obs[PREV])
        assert obs.shape == (FOOTSTEP_OBS_DIM,) and obs.dtype == np.float64
        assert np.array_equal(obs, want), (steps, np.flatnonzero(obs != want))
        # A command beyond the stack's limits (clipped) and another residual: the same again.
        command = rng.uniform(-3.0, 3.0, 3)
        action = rng.uniform(-1.0, 1.0, 8)
        got = footstep_observation(stack, command, action)
        assert np.array_equal(got, footstep_observation_from_features(stack, command, action)), steps
        phases.add(float(np.arctan2(*got[FOOTSTEP_OBS_LAYOUT["gait_phase"]])))
        obs, _, terminated, truncated, info = env.step(rng.uniform(-1.0, 1.0, 8))
        steps += 1
        if terminated or truncated:
            break
    env.close()
    assert steps >= 50 and len(phases) > 12  # a walked episode, the gait's phases visited


def test_env_episode_is_unchanged_by_the_native_writer(monkeypatch):
    """The same seeded episode with the env's observation built in Python: the same observations and rewards."""

    def episode():
        env = make_env("linear", sensor_noise=NOISE)
        rng = np.random.default_rng(7)
        obs, _ = env.reset(seed=7)
        trace = [obs]
        while True:
            obs, reward, terminated, truncated, _ = env.step(rng.uniform(-1.0, 1.0, 8))
            trace += [obs, reward]
            if terminated or truncated:
                break
        env.close()
        return trace

    native = episode()
    monkeypatch.setattr(solo_gym.env_controller, "footstep_observation", footstep_observation_from_features)
    python = episode()
    assert len(native) == len(python) > 100
    for a, b in zip(native, python, strict=True):
        assert np.array_equal(a, b)


def test_bad_inputs_of_the_native_writer_raise():
    env = make_env("linear")
    env.reset(seed=0)
    stack = env.unwrapped.stack
    with pytest.raises(ValueError, match=r"prev_action must have shape \(8,\).*got \(4,\)"):
        footstep_observation(stack, np.zeros(3), np.zeros(4))
    with pytest.raises(TypeError):  # the output buffer: (FOOTSTEP_OBS_DIM,) float64
        stack.core.write_footstep_observation(np.zeros(3), np.zeros(8), np.empty(FOOTSTEP_OBS_DIM - 1))
    env.close()
