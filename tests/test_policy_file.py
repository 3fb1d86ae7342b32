"""The policy file's inference side (solo_gym.policy, numpy only): what a policy says about the env it
was trained for, gym.make from it, run_episode in it, and a meta it cannot trust refused."""

from __future__ import annotations

import json
import zipfile
from dataclasses import replace
from pathlib import Path

import gymnasium as gym
import pytest
from processes import ROOT  # tests/processes.py

import solo_gym
from controllers.config import PlannerConfig
from solo_gym.episodes import EpisodeSpec, scenario_cases
from solo_gym.policy import META_NAME, load_policy, read_meta
from solo_gym.rollout import policy_spec, run_episode

BC_FOOTSTEPS = ROOT / "agents" / "policies" / "bc_footsteps" / "policy.zip"
SPEC = EpisodeSpec(seed=2, command="straight", duration=0.5)
GAIN = 0.16  # seconds, a heuristic gain (eq. 11) other than the paper's 0.03


def rewrite_meta(path: Path, **changes) -> Path:
    """Write a copy of the committed bc_footsteps policy with its meta changed; return its path."""
    meta = {**read_meta(BC_FOOTSTEPS), **changes}
    with zipfile.ZipFile(BC_FOOTSTEPS) as source, zipfile.ZipFile(path, "w") as target:
        for name in source.namelist():
            data = json.dumps(meta) if name == META_NAME else source.read(name)
            target.writestr(name, data)
    return path


def test_a_committed_policy_reads_its_env_settings_with_the_defaults_of_files_before_them():
    policy = load_policy(BC_FOOTSTEPS)
    assert (policy.controller, policy.observation, policy.footstep_scale) == ("linear", "footstep", 0.05)
    assert (policy.foothold_map, policy.settings) == (False, {})
    assert policy.env_kwargs() == {"observation": "footstep", "footstep_scale": 0.05}


def test_env_kwargs_build_the_env_the_policy_was_trained_for(tmp_path):
    policy = load_policy(rewrite_meta(tmp_path / "p.zip", footstep_scale=0.03, env={"k_feedback": GAIN}))
    env = gym.make(solo_gym.ENV_ID, controller=policy.controller, **policy.env_kwargs())
    try:
        assert env.observation_space.shape == (policy.obs_dim,)
        assert env.unwrapped.footstep_scale == 0.03
        assert env.unwrapped.stack.config.planner.k_feedback == GAIN != PlannerConfig().k_feedback
    finally:
        env.close()
    mapped = load_policy(rewrite_meta(tmp_path / "m.zip", foothold_map=True))
    assert mapped.env_kwargs()["foothold_map"] is True


def test_run_episode_runs_the_policy_with_its_settings_where_the_spec_leaves_them_unset(tmp_path):
    tuned = rewrite_meta(tmp_path / "k.zip", env={"k_feedback": GAIN})
    result = run_episode(SPEC, "linear", keep_series=False, policy=tuned)
    assert result.spec.k_feedback == GAIN
    by_hand = run_episode(replace(SPEC, k_feedback=GAIN), "linear", keep_series=False, policy=BC_FOOTSTEPS)
    assert result.metrics == by_hand.metrics
    assert result.metrics != run_episode(SPEC, "linear", keep_series=False, policy=BC_FOOTSTEPS).metrics
    # A spec that sets its own gain keeps it (an evaluation over gains).
    assert policy_spec(replace(SPEC, k_feedback=0.05), load_policy(tuned)).k_feedback == 0.05


def test_the_foothold_map_is_switched_on_where_there_is_a_field(tmp_path):
    mapped = load_policy(rewrite_meta(tmp_path / "m.zip", foothold_map=True))
    stones = scenario_cases("stones", 0)[0].spec
    assert not stones.foothold_map and policy_spec(stones, mapped).foothold_map
    assert policy_spec(SPEC, mapped) == SPEC  # flat ground: nothing to map


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"env": {"gain": 1.0}}, "unknown env settings \\['gain'\\]; known: k_feedback"),
        ({"env": {"k_feedback": -0.1}}, "env settings must be >= 0"),
        ({"env": [0.16]}, "env must be a JSON object"),
        ({"foothold_map": "yes"}, "foothold_map must be true or false, got 'yes'"),
        ({"footstep_scale": -0.05}, "footstep_scale must be >= 0 metres"),
    ],
)
def test_a_meta_with_settings_it_cannot_trust_is_refused_naming_the_file(tmp_path, changes, message):
    path = rewrite_meta(tmp_path / "bad.zip", **changes)
    with pytest.raises(ValueError, match=message) as err:
        load_policy(path)
    assert "bad.zip" in str(err.value)
