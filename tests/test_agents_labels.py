"""The footstep observation and the expert labels of imitation (footsteps MPC decisions)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import solo_gym  # noqa: F401
from agents.envs import TrainingEpisode, make_spec_env
from agents.imitation import _expert_mpc, collect_episode
from solo_gym.episodes import EpisodeSpec, Push
from solo_gym.footstep_obs import FOOTSTEP_OBS_DIM, FOOTSTEP_OBS_LAYOUT

SPEC = EpisodeSpec(seed=3, command="walk", duration=1.5, pushes=(Push(force=25.0, direction=60.0, phase=5, cycle=1),))


def test_footstep_observation_layout_and_plan():
    slices = sorted(FOOTSTEP_OBS_LAYOUT.values(), key=lambda s: s.start)
    assert slices[0].start == 0 and all(a.stop == b.start for a, b in zip(slices, slices[1:], strict=False))
    env = gym.make("solo_gym/Solo12-v0", controller="linear", observation="footstep", visual_meshes=False)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (FOOTSTEP_OBS_DIM,) == env.observation_space.shape
    action = np.linspace(-0.5, 0.5, 8)
    for _ in range(13):
        obs, *_ = env.step(action)
    layout = env.unwrapped.obs_layout
    np.testing.assert_array_equal(obs[layout["prev_action"]], action)
    contacts = obs[layout["contacts_ahead"]].reshape(-1, 4)[0].astype(bool)
    stack = env.unwrapped.stack
    # The next tick starts a new gait row: its stance flags are what the observation shows.
    np.testing.assert_array_equal(contacts, stack.gait.table[(stack.gait.row + 1) % stack.gait.table.shape[0]])
    ttd = obs[layout["time_to_touchdown"]]
    assert (ttd[~contacts] <= 0.24 + 1e-9).all() and (ttd[contacts] > 0.24 - 1e-9).all()
    env.close()


def test_footstep_observation_needs_a_controller():
    with pytest.raises(ValueError, match="'footstep' needs a controller"):
        gym.make("solo_gym/Solo12-v0", observation="footstep")
    with pytest.raises(ValueError, match="observation must be one of"):
        gym.make("solo_gym/Solo12-v0", controller="linear", observation="pixels")


def test_expert_decisions_are_the_footsteps_mpc_touchdowns_on_the_visited_states():
    """A separate footsteps MPC on the heuristic problem decides what the footsteps stack does."""
    env = make_spec_env(SPEC, "footsteps")
    env.reset()
    stack = env.unwrapped.stack
    stack.set_footstep_expert(_expert_mpc(stack))
    checked = 0
    for _ in range(int(SPEC.duration / 0.02)):
        _, _, terminated, truncated, _ = env.step(np.zeros(8))
        decision, snap = stack.expert_decision, stack.snapshot()
        swing = ~snap.solution_contacts[0]
        # The solve of this step was applied at its latency (6 ms < 20 ms): same touchdowns, same validity.
        np.testing.assert_array_equal(decision.valid[swing], snap.touchdown_optimised_valid[swing])
        use = swing & decision.valid
        np.testing.assert_allclose(decision.touchdown_h[use], snap.solution_footholds[0, use, :2], atol=1e-9)
        checked += int(use.sum())
        # The residual moves the heuristic target onto the touchdown (in the base frame at landing).
        wz = stack.mpc_input[11]
        for i in np.flatnonzero(decision.valid):
            c, s = np.cos(wz * decision.landing_time[i]), np.sin(wz * decision.landing_time[i])
            moved = decision.heuristic_h[i] + np.array([[c, -s], [s, c]]) @ decision.residual_xy[i]
            np.testing.assert_allclose(moved, decision.touchdown_h[i], atol=1e-9)
        if terminated or truncated:
            break
    assert checked > 20


def test_dagger_labels_equal_the_expert_driven_labels_when_the_states_are_the_same():
    """Labelling by a separate expert (DAgger) and by the footsteps stack itself (BC) agree."""
    from agents.policy import Policy

    zero = Policy(
        {
            "controller": "footsteps",
            "observation": "footstep",
            "obs_dim": FOOTSTEP_OBS_DIM,
            "action_dim": 8,
            "obs_mean": [0.0] * FOOTSTEP_OBS_DIM,
            "obs_var": [1.0] * FOOTSTEP_OBS_DIM,
            "epsilon": 1e-8,
            "clip_obs": 10.0,
        },
        [(np.zeros((8, FOOTSTEP_OBS_DIM)), np.zeros(8))],
    )
    episode = TrainingEpisode(SPEC, None, (1.0, 0.5, 1.2))
    expert_driven = collect_episode(episode, "footsteps", None)
    dagger = collect_episode(episode, "footsteps", zero)
    assert len(expert_driven) == len(dagger) > 50
    # DAgger and the expert-driven round run on the same (default) backend: the same numbers up
    # to rounding.
    np.testing.assert_allclose(dagger.labels, expert_driven.labels, atol=1e-8)
    np.testing.assert_array_equal(dagger.valid, expert_driven.valid)
    assert np.abs(expert_driven.labels).max() > 0.05  # the expert does move the feet
    # The observations differ only in prev_action (the previous label vs the zero action).
    layout = FOOTSTEP_OBS_LAYOUT
    keep = np.ones(FOOTSTEP_OBS_DIM, bool)
    keep[layout["prev_action"]] = False
    np.testing.assert_allclose(dagger.obs[:, keep], expert_driven.obs[:, keep], atol=1e-8)
    np.testing.assert_array_equal(expert_driven.obs[1:, layout["prev_action"]], expert_driven.labels[:-1])


def test_dagger_labels_do_not_depend_on_the_learners_own_residual():
    """The expert labels the state, not the learner's footholds: at the first solve (same state
    whatever the learner does) a learner pushing every foot 3 cm gets the same labels as a zero one."""
    from agents.policy import Policy

    def constant(value: float) -> Policy:
        meta = {"controller": "linear", "observation": "footstep", "obs_dim": FOOTSTEP_OBS_DIM, "action_dim": 8}
        meta |= {"obs_mean": [0.0] * FOOTSTEP_OBS_DIM, "obs_var": [1.0] * FOOTSTEP_OBS_DIM, "epsilon": 1e-8}
        return Policy(meta | {"clip_obs": 10.0}, [(np.zeros((8, FOOTSTEP_OBS_DIM)), np.full(8, value))])

    episode = TrainingEpisode(EpisodeSpec(seed=2, command="walk", duration=0.1), None, (1.0, 0.5, 1.2))
    zero, pushed = collect_episode(episode, "linear", constant(0.0)), collect_episode(episode, "linear", constant(0.6))
    assert len(zero) == len(pushed) > 0 and zero.valid[0].any()
    np.testing.assert_array_equal(pushed.valid[0], zero.valid[0])
    np.testing.assert_allclose(pushed.labels[0], zero.labels[0], atol=1e-9)
