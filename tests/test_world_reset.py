"""A new world at a reset without a model compile: friction, payload, ground and sensor noise in place."""

from __future__ import annotations

import numpy as np
import pytest

from solo_gym import model as model_module
from solo_gym.env import Solo12Env
from solo_gym.perturbations import ExtraMass, SensorNoise

COMMON = dict(controller="linear", observation="footstep", lean_info=True, episode_duration=0.6)
WORLD = dict(friction=0.5, extra_masses=(ExtraMass(0.2, (0.05, -0.02, 0.03)),), sensor_noise=SensorNoise(seed=4))
BARE = dict(friction=1.0, extra_masses=(), sensor_noise=None)


def _episode(env, options=None, steps: int = 30) -> np.ndarray:
    obs, _ = env.reset(seed=5, options=options)
    rows, rng = [obs], np.random.default_rng(1)
    for _ in range(steps):
        obs, reward, *_ = env.step(rng.uniform(-1, 1, env.action_space.shape))
        rows += [obs, [reward]]
    return np.concatenate(rows)


@pytest.mark.parametrize("backend", ["python", "native"])
def test_a_world_given_at_reset_plays_the_episode_of_an_env_built_with_it(backend):
    from solo_gym import native

    if backend == "native" and not native.AVAILABLE:
        pytest.skip("the native backend is not built")
    built_with = (dict(), dict(friction=0.7, extra_masses=(ExtraMass(0.1, (0.0, 0.03, 0.0)),)))
    for first in built_with:
        env = Solo12Env(backend=backend, **COMMON, **first)
        # Bit for bit: the model's arrays are those a compile of the new world gives.
        np.testing.assert_array_equal(_episode(env, WORLD), _episode(Solo12Env(backend=backend, **COMMON, **WORLD)))
        assert env.model_config.friction == 0.5 and env.model_config.extra_masses == WORLD["extra_masses"]
        np.testing.assert_array_equal(_episode(env, BARE), _episode(Solo12Env(backend=backend, **COMMON)))


def test_a_world_at_reset_compiles_nothing(monkeypatch):
    env = Solo12Env(**COMMON)
    env.reset(seed=0, options=WORLD)  # the ground's bare model, compiled once and cached

    def no_compile(*args, **kwargs):
        raise AssertionError("a model was compiled at a reset")

    monkeypatch.setattr(model_module, "build_spec", no_compile)
    for i, friction in enumerate((0.5, 0.7, 1.0)):
        env.reset(seed=i, options={"friction": friction, "extra_masses": (ExtraMass(0.05 * (i + 1), (0, 0, 0)),)})
        env.step(np.zeros(env.action_space.shape))


def test_world_options_are_checked_as_the_constructor_checks_them():
    env = Solo12Env(**COMMON)
    with pytest.raises(ValueError, match="friction"):
        env.reset(options={"friction": -1.0})
    with pytest.raises(TypeError, match="sensor_noise"):
        env.reset(options={"sensor_noise": 0.1})
    with pytest.raises(ValueError, match="needs a controller"):
        Solo12Env().reset(options={"sensor_noise": SensorNoise(gyro=0.1)})


def test_the_vector_env_takes_a_world_at_reset_at():
    from solo_gym import native

    if not native.AVAILABLE:
        pytest.skip("the native backend is not built")
    from solo_gym.vector import NativeVectorEnv

    vec = NativeVectorEnv(2, threads=2, autoreset_mode="disabled", backend="native", **COMMON)
    single = Solo12Env(backend="native", **COMMON, **WORLD)
    try:
        vec.reset(seed=0)
        obs, _ = vec.reset_at(1, seed=5, options=WORLD)
        np.testing.assert_array_equal(obs, single.reset(seed=5)[0])
        rng = np.random.default_rng(1)
        for _ in range(10):
            actions = rng.uniform(-1, 1, vec.action_space.shape)
            obs, rewards, *_ = vec.step(actions)
            single_obs, single_reward, *_ = single.step(actions[1])
            np.testing.assert_array_equal(obs[1], single_obs)
            assert rewards[1] == single_reward
    finally:
        vec.close()


def _grounds():
    from solo_gym.episodes import Terrain

    stones = dict(field=Terrain("stones", seed=1).layout())
    return [
        # (built with, a reset's ground of the same kind, a ground of another kind)
        (
            dict(terrain_height=0.02, terrain_seed=1),
            dict(terrain_seed=7, terrain_height=0.03),
            dict(terrain_height=0.0),
        ),
        (
            dict(terrain_height=0.02, terrain_seed=1, terrain_friction_spread=0.3),
            dict(terrain_seed=2, terrain_friction_spread=0.5),
            dict(terrain_friction_spread=0.0),
        ),
        (stones, dict(field=Terrain("stones", seed=6).layout()), dict(field=None)),
    ]


@pytest.mark.parametrize("backend", ["python", "native"])
def test_a_ground_given_at_reset_plays_the_episode_of_an_env_built_on_it(backend, monkeypatch):
    from solo_gym import native

    if backend == "native" and not native.AVAILABLE:
        pytest.skip("the native backend is not built")
    for built, same_kind, other_kind in _grounds():
        env = Solo12Env(backend=backend, **COMMON, **built)
        env.reset(seed=0)
        on_it = {**built, **same_kind}
        expected = _episode(Solo12Env(backend=backend, **COMMON, **on_it, **WORLD))
        with monkeypatch.context() as patch:
            patch.setattr(model_module, "build_spec", _no_compile)
            physics = env.physics
            np.testing.assert_array_equal(_episode(env, {**same_kind, **WORLD}), expected)
            assert env.physics is physics  # in place
        assert all(getattr(env.model_config, name) == value for name, value in on_it.items())
        # Another kind of ground: the physics is built anew (the world kept), the episode still the built env's.
        rebuilt = Solo12Env(backend=backend, **COMMON, **{**on_it, **other_kind}, **WORLD)
        np.testing.assert_array_equal(_episode(env, other_kind), _episode(rebuilt))


def _no_compile(*args, **kwargs):
    raise AssertionError("a model was compiled at a reset")


def test_a_mapped_env_keeps_its_map_across_fields_and_needs_one():
    from solo_gym.episodes import Terrain

    first, second = Terrain("stones", seed=1).layout(), Terrain("stones", seed=6).layout()
    env = Solo12Env(**COMMON, field=first, foothold_map=True)
    np.testing.assert_array_equal(
        _episode(env, {"field": second}), _episode(Solo12Env(**COMMON, field=second, foothold_map=True))
    )
    with pytest.raises(ValueError, match="needs a field"):
        env.reset(options={"field": None})
    with pytest.raises(ValueError, match="terrain_height"):
        env.reset(options={"terrain_height": -1.0})
