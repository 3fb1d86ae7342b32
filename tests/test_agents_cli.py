"""``solo-gym imitate`` and ``solo-gym train`` end to end on tiny budgets, and the rl extra missing."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from processes import run_script  # tests/processes.py

from solo_gym.cli import main
from solo_gym.footstep_obs import FOOTSTEP_OBS_DIM

pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

from agents import load_policy  # noqa: E402

BC_FOOTSTEPS = Path(__file__).resolve().parents[1] / "agents" / "policies" / "bc_footsteps"
DAGGER_FORWARD = Path(__file__).resolve().parents[1] / "agents" / "policies" / "dagger_forward"


def _train(out, *extra: str) -> int:
    return main(
        ["train", "--controller", "linear", "--out", str(out), "--n-steps", "32", "--eval-every", "0"]
        + ["--checkpoint-every", "32", "--no-progress", *extra]
    )


def test_imitate_end_to_end_writes_a_loadable_policy(tmp_path, capsys):
    out = tmp_path / "bc"
    args = ["imitate", "--expert", "footsteps", "--controller", "linear", "--episodes", "1", "--dagger", "1"]
    assert main([*args, "--dagger-episodes", "1", "--epochs", "3", "--out", str(out)]) == 0
    assert "R² on held-out states" in capsys.readouterr().out
    summary = json.loads((out / "imitate.json").read_text())
    assert [r["round"] for r in summary["rounds"]] == [0, 1]
    assert summary["rounds"][1]["states"] > summary["rounds"][0]["states"] > 100
    policy = load_policy(out)
    assert policy.controller == "linear" and policy.meta["kind"] == "dagger"
    action = policy(np.zeros(FOOTSTEP_OBS_DIM))
    assert action.shape == (8,) and np.abs(action).max() <= 1.0
    # More DAgger rounds from that policy, on forward walks: its normalisation kept, refitted.
    more = tmp_path / "more"
    args = ["imitate", "--episodes", "1", "--dagger", "1", "--dagger-episodes", "1", "--epochs", "2"]
    assert main([*args, "--init", str(out), "--randomisation", "forward-mix", "--out", str(more)]) == 0
    summary = json.loads((more / "imitate.json").read_text())
    assert [r["round"] for r in summary["rounds"]] == [0, 1] and summary["rounds"][0]["init"] == str(out)
    refit = load_policy(more)
    assert refit.meta["init"] == str(out) and refit.meta["kind"] == "dagger"
    np.testing.assert_array_equal(refit.meta["obs_mean"], policy.meta["obs_mean"])
    assert not np.array_equal(refit.layers[0][0], policy.layers[0][0])


def test_train_is_reproducible_and_resumes(tmp_path):
    assert _train(tmp_path / "a", "--timesteps", "32", "--seed", "4") == 0
    assert _train(tmp_path / "b", "--timesteps", "32", "--seed", "4") == 0
    a, b = load_policy(tmp_path / "a"), load_policy(tmp_path / "b")
    assert a.meta["timesteps"] == 32
    for (wa, ba), (wb, bb) in zip(a.layers, b.layers, strict=True):
        np.testing.assert_array_equal(wa, wb)
        np.testing.assert_array_equal(ba, bb)
    np.testing.assert_array_equal(a.meta["obs_mean"], b.meta["obs_mean"])
    # The first update moved the actor away from its initialisation.
    c = tmp_path / "c"
    assert _train(c, "--timesteps", "32", "--seed", "5") == 0
    assert not np.array_equal(load_policy(c).layers[0][0], a.layers[0][0])
    # --resume continues from the checkpoint to the new budget.
    assert _train(tmp_path / "a", "--timesteps", "64", "--seed", "4", "--resume") == 0
    summary = json.loads((tmp_path / "a" / "train.json").read_text())
    assert summary["timesteps_done"] == 64 and summary["resumed_from"] == 32
    assert (tmp_path / "a" / "learning_curve.png").stat().st_size > 0
    assert (tmp_path / "a" / "logs" / "progress.csv").read_text().count("reward_terms/tracking") == 1
    assert (tmp_path / "a" / "logs" / "resumed_32" / "progress.csv").read_text().count("reward_terms/tracking") == 1


def test_train_refuses_an_init_policy_of_another_base(tmp_path, capsys):
    assert _train(tmp_path / "f", "--timesteps", "32", "--controller", "footsteps") == 0
    code = _train(tmp_path / "g", "--timesteps", "32", "--init", str(tmp_path / "f"))
    assert code == 2
    assert "trained for the 'footsteps' base" in capsys.readouterr().err


def test_without_torch_training_says_how_to_install_and_the_env_still_works(tmp_path, monkeypatch, capsys):
    from agents.policy import require_rl

    zero = tmp_path / "p"
    assert _train(zero, "--timesteps", "32") == 0
    monkeypatch.setitem(sys.modules, "torch", None)
    monkeypatch.setitem(sys.modules, "stable_baselines3", None)
    with pytest.raises(ImportError, match=r"pip install 'solo-gym\[rl\]'"):
        require_rl()
    code = main(["imitate", "--episodes", "1", "--out", str(tmp_path / "x")])
    assert code == 1 and "pip install 'solo-gym[rl]'" in capsys.readouterr().err
    policy = load_policy(zero)  # running a trained policy needs numpy only
    env = gym.make("solo_gym/Solo12-v0", controller="linear", observation="footstep", visual_meshes=False)
    obs, _ = env.reset(seed=0)
    for _ in range(5):
        obs, _, terminated, _, _ = env.step(policy(obs))
    assert not terminated


def test_a_critic_warmup_keeps_the_initial_actor_and_names_are_checked(tmp_path, capsys):
    init = load_policy(BC_FOOTSTEPS)
    out = tmp_path / "w"
    extra = ["--randomisation", "robust", "--reward", "robust", "--critic-warmup", "32"]
    assert _train(out, "--timesteps", "32", "--init", str(BC_FOOTSTEPS), *extra) == 0
    for (wa, ba), (wb, bb) in zip(load_policy(out).layers, init.layers, strict=True):
        np.testing.assert_array_equal(wa, wb)  # one update, with the actor frozen
        np.testing.assert_array_equal(ba, bb)
    config = json.loads((out / "train_config.json").read_text())
    assert config["randomisation"] == "robust" and config["critic_warmup"] == 32
    with pytest.raises(SystemExit):  # argparse: not one of the named distributions
        _train(tmp_path / "x", "--timesteps", "32", "--randomisation", "nope")
    assert "invalid choice: 'nope'" in capsys.readouterr().err


def test_a_correction_of_a_base_policy_starts_at_it_carries_it_and_checks_it(tmp_path, capsys):
    from agents.policy import Policy

    base = load_policy(DAGGER_FORWARD)
    states = np.random.default_rng(0).normal(size=(20, FOOTSTEP_OBS_DIM)) * np.sqrt(base.meta["obs_var"])
    states += np.asarray(base.meta["obs_mean"])
    frozen = tmp_path / "frozen"
    assert _train(frozen, "--timesteps", "32", "--base-policy", str(DAGGER_FORWARD), "--critic-warmup", "32") == 0
    policy = load_policy(frozen)  # one update with the actor frozen: the correction is still zero
    assert policy.base is not None and policy.base.meta == base.meta
    assert policy.meta["base_policy"] == {"kind": base.meta["kind"], "controller": "linear"}
    for obs in states:
        np.testing.assert_array_equal(policy(obs), base(obs))
    moved = tmp_path / "moved"
    assert _train(moved, "--timesteps", "32", "--base-policy", str(DAGGER_FORWARD), "--seed", "1") == 0
    policy = load_policy(moved)
    own = Policy(policy.meta, policy.layers)  # the correction alone
    assert max(np.abs(own(obs)).max() for obs in states) > 0
    for obs in states:
        np.testing.assert_array_equal(policy(obs), np.clip(base(obs) + own(obs), -1.0, 1.0))
    # Resuming with another base, or warm-starting a plain policy on a base, is refused.
    code = _train(moved, "--timesteps", "64", "--seed", "1", "--resume")
    assert code == 2 and "correction of" in capsys.readouterr().err
    code = _train(
        tmp_path / "x", "--timesteps", "32", "--base-policy", str(DAGGER_FORWARD), "--init", str(BC_FOOTSTEPS)
    )
    assert code == 2 and "count the base twice" in capsys.readouterr().err
    code = _train(
        tmp_path / "y", "--timesteps", "32", "--controller", "footsteps", "--base-policy", str(DAGGER_FORWARD)
    )
    assert code == 2 and "trained on the 'linear' base" in capsys.readouterr().err
    code = main(["imitate", "--episodes", "1", "--dagger", "1", "--init", str(frozen), "--out", str(tmp_path / "z")])
    assert code == 2 and "is a correction of a base policy" in capsys.readouterr().err


def test_bench_agents_script_smoke():
    run = run_script("bench_agents.py", "--steps", "3", "--repeats", "1", "--ppo-steps", "64", "--epochs", "1")
    out = json.loads(run.stdout)
    for workers in (1, 2):
        assert out[f"training_vec_env_steps_per_s_{workers}_workers"] > 0
        assert out[f"ppo_steps_per_s_{workers}_workers"] > 0
    assert out["ppo_policy_forward_us"] > 0 and out["residual_env_steps_per_s"] > 0
