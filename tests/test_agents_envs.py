"""Randomised training episodes: reproducible from a seed, and played as run_episode plays a spec."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agents.envs import TRAINING_SEED_MIN, RandomisedEnv, make_spec_env, sample_episode
from solo_gym.episodes import EpisodeSpec, ExtraMass, Push, SensorNoise
from solo_gym.rollout import run_episode


def test_training_episodes_are_reproducible_varied_and_never_evaluation_seeds():
    rng_a, rng_b = np.random.default_rng(11), np.random.default_rng(11)
    a = [sample_episode(rng_a) for _ in range(40)]
    b = [sample_episode(rng_b) for _ in range(40)]
    assert [e.spec.to_json() for e in a] == [e.spec.to_json() for e in b]
    assert all(np.array_equal(x.command.values, y.command.values) for x, y in zip(a, b, strict=True))
    assert all(e.spec.seed >= TRAINING_SEED_MIN for e in a)
    assert any(e.spec.pushes for e in a) and any(e.spec.masses for e in a) and any(e.spec.noise.active for e in a)
    assert len({e.spec.friction for e in a}) > 1
    top = max(float(e.command.values[:, 0].max()) for e in a)
    assert 1.0 < top <= 1.2 and all(e.command_limits[0] >= 1.2 for e in a)


def test_a_spec_env_plays_a_spec_as_run_episode_does():
    spec = EpisodeSpec(
        seed=2,
        command="walk",
        duration=1.4,
        masses=(ExtraMass(0.2, (0.05, 0.0, 0.02)),),
        pushes=(Push(force=30.0, direction=120.0, phase=3, cycle=1),),
        noise=SensorNoise(gyro=0.01, encoder_pos=0.001, seed=4),
    )
    reference = run_episode(spec, "linear")
    velocities, termination = _play(make_spec_env(spec, "linear", observation="default"))
    np.testing.assert_array_equal(velocities, reference.series["velocity"])
    assert termination == reference.metrics["termination"]


def _play(env, options=None) -> tuple[np.ndarray, str]:
    """Reset ``env`` (with ``options``) and play its episode under zero actions: the velocities and the ending."""
    env.reset(options=options)
    velocities = []
    while True:
        _, _, terminated, truncated, info = env.step(np.zeros(8))
        velocities.append(info["base_velocity"])
        if terminated or truncated:
            return np.array(velocities), info["termination"]


def test_one_spec_env_plays_specs_on_other_grounds_as_run_episode_does():
    from solo_gym.episodes import Terrain

    specs = [
        EpisodeSpec(seed=3, command="walk", duration=0.8, terrain=Terrain("bumpy", seed=1, amplitude=0.02)),
        EpisodeSpec(
            seed=4, command="walk", duration=0.8, terrain=Terrain("bumpy", seed=8, amplitude=0.03), friction=0.7
        ),
        EpisodeSpec(seed=5, command="walk", duration=0.8),  # flat: another kind of ground (a new physics)
        EpisodeSpec(seed=6, command="walk", duration=0.8, terrain=Terrain("stones", seed=2)),
    ]
    env = make_spec_env(specs[0], "linear", observation="default")
    for spec in specs:
        velocities, _ = _play(env, {"episode": spec})
        np.testing.assert_array_equal(velocities, run_episode(spec, "linear").series["velocity"])


def test_randomised_env_reuses_envs_and_reports_the_spec():
    env = RandomisedEnv("linear", seed=3)
    specs = set()
    for _ in range(3):
        obs, info = env.reset()
        specs.add(info["episode_spec"])
        assert obs.shape == env.observation_space.shape
        env.step(np.zeros(8))
    assert len(specs) == 3 and len(env._envs) <= 3
    env.close()


def test_on_a_base_policy_an_action_corrects_its_residuals():
    from pathlib import Path

    from agents import load_policy
    from agents.rewards import ResidualReward

    base = load_policy(Path(__file__).resolve().parents[1] / "agents" / "policies" / "dagger_forward")
    on_base = RandomisedEnv("linear", seed=4, reward=ResidualReward(), base_policy=base)
    plain = RandomisedEnv("linear", seed=4, reward=ResidualReward())
    obs_a, _ = on_base.reset()
    obs_b, _ = plain.reset()
    for _ in range(10):  # zero correction = the base policy driving the plain env
        obs_a, _, _, _, info_a = on_base.step(np.zeros(8))
        obs_b, _, _, _, info_b = plain.step(base(obs_b))
        np.testing.assert_array_equal(obs_a, obs_b)
        assert info_a["agent_reward_terms"]["residual"] == 0.0  # the penalty weighs the correction
        assert info_b["agent_reward_terms"]["residual"] > 0.0
    on_base.close()
    plain.close()


def test_the_robust_distribution_pushes_most_episodes_and_holds_top_speed():
    from agents.envs import randomisation

    cfg = randomisation("robust")
    rng = np.random.default_rng(5)
    episodes = [sample_episode(rng, cfg) for _ in range(60)]
    assert sum(bool(e.spec.pushes) for e in episodes) >= 40
    assert max(p.force for e in episodes for p in e.spec.pushes) > 40.0
    fast = [e for e in episodes if e.command.values[-1, 0] >= 0.8 and len(e.command.times) == 3]
    assert fast, "no fast episode drawn"
    for e in fast:  # the ramp's end is followed by at least 2 s at the top speed
        assert e.spec.duration - e.command.times[-1] >= 2.0 - 1e-9 and e.command.duration == e.spec.duration
    assert max(float(e.command.values[:, 0].max()) for e in episodes) > 1.2
    # The default distribution is unchanged by the new options (the imitation data's stream).
    a, b = np.random.default_rng(11), np.random.default_rng(11)
    assert [sample_episode(a).spec.to_json() for _ in range(20)] == [
        sample_episode(b, randomisation("default")).spec.to_json() for _ in range(20)
    ]
    rng = np.random.default_rng(6)
    forward = [e for e in (sample_episode(rng, randomisation("forward-mix")) for _ in range(20)) if e.spec.pushes == ()]
    walks = [e for e in forward if not e.command.values[:, 1:].any()]
    assert any(len(e.command.times) >= 6 for e in walks)  # ramps between held forward speeds
    with pytest.raises(ValueError, match="unknown randomisation 'x'; valid: default, robust"):
        randomisation("x")


def _steps_to_end(env) -> int:
    """Step ``env`` from its reset until its episode ends (a time limit, not a fall); return the steps."""
    steps = 0
    while True:
        _, _, terminated, truncated, info = env.step(np.zeros(8))
        steps += 1
        if terminated or truncated:
            assert truncated and not terminated, info.get("termination")
            return steps


def test_an_env_reset_with_another_episode_ends_at_that_episodes_duration():
    # One env (the same ground and limits) replays episodes of other lengths: each its own.
    from agents.envs import STEP_DT, TrainingEpisode

    env = make_spec_env(TrainingEpisode(EpisodeSpec(seed=1, command="straight", duration=0.3)), "linear")
    env.reset()
    assert _steps_to_end(env) == 15
    for seed, duration in ((2, 0.5), (3, 0.2)):
        env.reset(options={"episode": TrainingEpisode(EpisodeSpec(seed=seed, command="straight", duration=duration))})
        assert _steps_to_end(env) == round(duration / STEP_DT)
    env.close()

    # RandomisedEnv reuses one env for episodes of the same ground: each lasts its drawn duration.
    from agents.envs import RandomisationConfig

    env = RandomisedEnv("linear", seed=5, config=RandomisationConfig(duration=(0.2, 0.8)))
    durations = []
    for _ in range(3):
        _, info = env.reset()
        durations.append(json.loads(info["episode_spec"])["duration"])
        assert _steps_to_end(env) == round(durations[-1] / STEP_DT)
    assert len(set(durations)) == 3 and len(env._envs) == 1
    env.close()
