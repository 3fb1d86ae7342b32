"""The operator steering along the field's axis (real MuJoCo, OSQP): its options and their
refusals, copies that continue exactly, a flat walk held on its line, and a stones layout that
the walk with the map crosses only steered.
"""

from __future__ import annotations

import math
from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest
from env_support import assert_clones_continue, clones_mid_episode  # tests/env_support.py

from solo_gym import ENV_ID
from solo_gym.episodes import EpisodeSpec, Terrain, scenario_cases, walk_command, with_sensors
from solo_gym.rollout import env_options, make_env, run_episode
from solo_gym.steering import SteerConfig, steer_correction

STONES = Terrain("stones", seed=3).layout()


def _env(**kwargs) -> gym.Env:
    options = dict(controller="linear", command=walk_command(3.0), visual_meshes=False, backend="python")
    return gym.make(ENV_ID, **{**options, **kwargs})


def test_the_correction_is_proportional_and_clipped():
    config = SteerConfig()
    np.testing.assert_allclose(steer_correction(config, 0.02, 0.05), [0.0, -0.02, -0.05])
    np.testing.assert_allclose(steer_correction(config, -1.0, -2.0), [0.0, 0.1, 0.3])
    # The heading is wrapped: a turn of 2π is no error.
    np.testing.assert_allclose(steer_correction(config, 0.0, 2.0 * math.pi + 0.01), [0.0, 0.0, -0.01], atol=1e-12)
    with pytest.raises(ValueError, match="heading_time"):
        SteerConfig(heading_time=0.0)


@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        ({"steer": True, "controller": None}, ValueError, r"steer corrects the command the stack tracks"),
        ({"steer": 1}, TypeError, r"steer"),
    ],
)
def test_steer_options_are_refused_with_the_reason(kwargs, error, message):
    with pytest.raises(error, match=message):
        _env(**kwargs)


def test_the_spec_option_is_left_out_when_off_and_refused_when_not_a_bool():
    spec = EpisodeSpec(command="walk", steer=True)
    assert spec.to_dict()["steer"] is True and EpisodeSpec.from_dict(spec.to_dict()) == spec
    assert env_options(spec)["steer"] is True
    # Off, the spec keeps the keys (and the hash) of a spec without the option.
    assert "steer" not in EpisodeSpec(command="walk").to_dict() and "steer" not in env_options(EpisodeSpec())
    assert EpisodeSpec(command="walk", steer=False).key() == EpisodeSpec(command="walk").key()
    assert spec.key() != EpisodeSpec(command="walk").key()
    with pytest.raises(TypeError, match="steer"):
        EpisodeSpec(steer="yes")
    # The field scenarios switch it on.
    for kind in ("stones", "gaps"):
        (case,) = scenario_cases(kind, 0)
        assert case.spec.steer is True


def test_copies_and_pickles_of_a_steered_env_continue_exactly():
    env = _env(field=STONES, foothold_map=True, steer=True).unwrapped
    clones = clones_mid_episode(env)
    assert all(clone.steer == SteerConfig() for clone in clones)
    assert_clones_continue(env, clones)


def _walk_end(seed: int, steer: bool) -> tuple[float, float]:
    """Return the true lateral offset (m) and heading (rad) of the base after an 8 s walk with Solo-12's sensors."""
    spec = with_sensors(EpisodeSpec(seed=seed, command="walk", duration=8.0, steer=steer))
    env = make_env(spec, "linear").unwrapped
    env.reset(seed=seed)
    terminated = truncated = False
    while not (terminated or truncated):
        _, _, terminated, truncated, info = env.step(np.zeros(env.action_dim))
    assert info["termination"] == "time_limit"
    return float(env.physics.qpos_view[1]), float(math.remainder(env._yaw(), 2.0 * math.pi))


@pytest.mark.slow
def test_on_flat_ground_the_operator_holds_the_walk_on_its_line():
    # Seed 2 turns by ≈0.04 rad and walks ≈7 cm sideways in 8 s with the noisy gyro.
    y, yaw = _walk_end(2, steer=False)
    y_steered, yaw_steered = _walk_end(2, steer=True)
    assert abs(y) > 0.03 and abs(y_steered) < 0.02
    assert abs(yaw_steered) < 0.5 * abs(yaw)


@pytest.mark.slow
@pytest.mark.parametrize("variant", ["linear", "footsteps"])
def test_with_the_map_a_stones_layout_is_crossed_steered_and_not_unsteered(variant):
    # Seed 2: unsteered, the gyro's heading drift walks the feet off the stone tracks (a fall
    # near 2.6 m); the operator holds the walk on the field's axis and it crosses.
    (case,) = scenario_cases("stones", seed=2)
    steered = replace(case.spec, foothold_map=True)
    unsteered = run_episode(replace(steered, steer=None), variant, keep_series=False).metrics
    crossed = run_episode(steered, variant, keep_series=False).metrics
    assert not unsteered["crossed"] and unsteered["fell"]
    assert crossed["crossed"] and not crossed["fell"] and crossed["missteps"] == 0
