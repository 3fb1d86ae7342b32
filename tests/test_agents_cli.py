"""``solo-gym imitate`` and ``solo-gym train`` end to end on tiny budgets, and the rl extra missing."""

from __future__ import annotations

import json
import math
import sys
import zipfile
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
    assert (tmp_path / "a" / "logs" / "progress.csv").read_text().count("reward_terms/lin_vel_tracking") == 1
    resumed = (tmp_path / "a" / "logs" / "resumed_32" / "progress.csv").read_text()
    assert resumed.count("reward_terms/lin_vel_tracking") == 1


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


@pytest.mark.parametrize("workers", ["1", pytest.param("1,2", marks=pytest.mark.slow)])
def test_bench_agents_script_smoke(workers):
    args = ["--steps", "3", "--repeats", "1", "--ppo-steps", "64", "--epochs", "1", "--workers", workers]
    out = json.loads(run_script("bench_agents.py", *args).stdout)
    for n in workers.split(","):
        assert f"training_vec_env_steps_per_s_{n}_workers" in out and f"ppo_steps_per_s_{n}_workers" in out
    assert {"ppo_policy_forward_us", "residual_env_steps_per_s", "policy_inference_us", "bc_fit_s"} <= set(out)
    # Every figure, rates and times alike, is a finite positive number.
    assert all(math.isfinite(value) and value > 0 for value in out.values()), out
    assert out["bc_fit_epochs"] == 1


# --- checkpoints: arrays and JSON, atomic, a damaged newest one skipped ----------------------------
def _zip_members(folder: Path) -> dict[str, set[str]]:
    members = {}
    for path in folder.rglob("*.zip"):
        with zipfile.ZipFile(path) as archive:
            members[str(path.relative_to(folder))] = set(archive.namelist())
    return members


def test_checkpoints_hold_no_pickle_and_a_torn_newest_one_falls_back_to_the_previous(tmp_path, caplog):
    out = tmp_path / "a"
    assert _train(out, "--timesteps", "64", "--seed", "2") == 0
    assert not list(out.rglob("*.pkl")), "nothing pickled is written"
    for name, members in _zip_members(out).items():
        assert not members & {"data", "policy.pth", "policy.optimizer.pth", "pytorch_variables.pth"}, name
    newest = sorted((out / "checkpoints").glob("*64_steps.zip"))
    assert len(newest) == 1 and len(list((out / "checkpoints").glob("*32_steps.zip"))) == 1
    with zipfile.ZipFile(newest[0]) as archive:
        assert set(archive.namelist()) == {"checkpoint.json", "policy.npz", "optimizer.npz", "vecnormalize.npz"}
    newest[0].write_bytes(newest[0].read_bytes()[:1000])  # a crash half-way through writing it
    assert _train(out, "--timesteps", "96", "--seed", "2", "--resume") == 0
    assert newest[0].name in caplog.text and "truncated or corrupt" in caplog.text
    summary = json.loads((out / "train.json").read_text())
    assert summary["resumed_from"] == 32 and summary["timesteps_done"] == 96


def test_resume_refuses_the_former_pickled_checkpoints(tmp_path, capsys):
    folder = tmp_path / "old" / "checkpoints"
    folder.mkdir(parents=True)
    (folder / "ppo_32_steps.zip").write_bytes(b"PK\x05\x06" + bytes(18))
    (folder / "ppo_vecnormalize_32_steps.pkl").write_bytes(b"\x80\x04.")
    assert _train(tmp_path / "old", "--timesteps", "64", "--resume") == 2
    err = capsys.readouterr().err
    assert "stable-baselines3 checkpoints" in err and "unpickles" in err and "Traceback" not in err


def test_a_checkpoint_restores_the_whole_training_state(tmp_path):
    import torch
    from stable_baselines3.common.vec_env import VecNormalize

    from agents.ppo import (
        TrainConfig,
        build_model,
        read_checkpoint,
        restore_checkpoint,
        save_checkpoint,
        training_vec_env,
    )

    config = TrainConfig(n_steps=32, batch_size=32, progress=False, eval_every=0)
    envs = [VecNormalize(training_vec_env(config), gamma=config.gamma) for _ in range(2)]
    model = build_model(config, envs[0])
    model.learn(64)  # two updates: Adam has moments and step counts
    model.ep_info_buffer.append({"r": 1.5, "l": 20, "t": 0.25})
    path = str(tmp_path / "checkpoint_64_steps.zip")
    save_checkpoint(model, envs[0], config, path)
    fresh = build_model(config, envs[1])
    restore_checkpoint(fresh, envs[1], read_checkpoint(path))
    for name, value in model.policy.state_dict().items():
        assert torch.equal(fresh.policy.state_dict()[name], value), name
    saved, restored = model.policy.optimizer.state_dict(), fresh.policy.optimizer.state_dict()
    assert saved["param_groups"] == restored["param_groups"] and saved["state"].keys() == restored["state"].keys()
    for index, state in saved["state"].items():
        for key, value in state.items():
            assert torch.equal(restored["state"][index][key], value), (index, key)
    for a, b in ((envs[0].obs_rms, envs[1].obs_rms), (envs[0].ret_rms, envs[1].ret_rms)):
        np.testing.assert_array_equal(a.mean, b.mean)
        np.testing.assert_array_equal(a.var, b.var)
        assert a.count == b.count
    assert fresh.num_timesteps == 64 and fresh._n_updates == model._n_updates
    assert list(fresh.ep_info_buffer) == [{"r": 1.5, "l": 20.0, "t": 0.25}]
    for env in envs:
        env.close()


# --- the held-out evaluations over a resume ------------------------------------------------------
def test_a_resumed_run_keeps_its_evaluation_history_and_the_best_policy_over_it(tmp_path):
    out = tmp_path / "e"
    extra = ["--eval-every", "32", "--eval-episodes", "1", "--seed", "6"]
    assert _train(out, "--timesteps", "64", *extra) == 0
    assert _train(out, "--timesteps", "128", "--resume", *extra) == 0
    with np.load(out / "eval" / "evaluations.npz") as data:
        timesteps, results = data["timesteps"].tolist(), data["results"]
    assert timesteps == [32, 64, 96, 128]
    best = load_policy(out / "eval" / "best_policy.zip")  # a policy file, not SB3's pickled best_model.zip
    assert not (out / "eval" / "best_model.zip").exists()
    means = results.mean(axis=1)
    assert best.meta["eval_mean_reward"] == pytest.approx(means.max())
    assert best.meta["timesteps"] == timesteps[int(np.argmax(means))]


def test_evaluation_history_keeps_what_came_before_the_checkpoint(tmp_path):
    from agents.ppo import evaluation_history

    (tmp_path / "eval").mkdir()
    results = np.array([[1.0, 2.0], [5.0, 6.0], [9.0, 9.0]])
    np.savez(tmp_path / "eval" / "evaluations.npz", timesteps=[32, 64, 96], results=results, ep_lengths=[[3, 3]] * 3)
    history = evaluation_history(str(tmp_path), until=64, episodes=2)
    assert history.timesteps == [32, 64] and history.results == [[1.0, 2.0], [5.0, 6.0]] and history.best() == 5.5
    with pytest.raises(ValueError, match="--eval-episodes 2"):
        evaluation_history(str(tmp_path), until=64, episodes=4)


def test_the_learning_curve_counts_a_resumed_segment_from_its_checkpoint(tmp_path):
    from agents.ppo import _monitor_rows

    (tmp_path / "monitor").mkdir()

    def monitor(name: str, episodes: list[tuple[float, int, float]]) -> None:
        rows = "".join(f"{r},{n},{t}\n" for r, n, t in episodes)
        (tmp_path / "monitor" / f"{name}.monitor.csv").write_text('#{"t_start": 0}\nr,l,t\n' + rows)

    monitor("r0_w0", [(1.0, 30, 1.0), (2.0, 30, 3.0), (3.0, 30, 5.0)])  # 30, 60, 90 steps: 90 is replayed
    monitor("r64_w0", [(4.0, 20, 0.5), (5.0, 20, 2.0)])  # its clock starts again at 0
    assert _monitor_rows(str(tmp_path)) == [(30, 1.0), (60, 2.0), (84, 4.0), (104, 5.0)]


# --- a file that is not a policy: exit 2 naming it, no traceback ---------------------------------
def test_a_file_that_is_not_a_policy_exits_2_in_every_command(tmp_path, capsys):
    from agents.evaluate import main as evaluate_main

    text = tmp_path / "notes.zip"
    text.write_text("not a zip at all")
    torn = tmp_path / "torn.zip"
    torn.write_bytes((BC_FOOTSTEPS / "policy.zip").read_bytes()[:5000])
    commands = [
        (main, ["compare", "--scenario", "straight", "--variants", "linear", "--seeds", "1", "--policy", str(text)]),
        (main, ["train", "--controller", "linear", "--timesteps", "32", "--init", str(text)]),
        (main, ["train", "--controller", "linear", "--timesteps", "32", "--base-policy", str(torn)]),
        (main, ["imitate", "--episodes", "1", "--dagger", "1", "--init", str(text)]),
        (evaluate_main, ["--row", f"x={torn}", "--out", str(tmp_path / "e.jsonl")]),
    ]
    for run, argv in commands:
        if run is main:
            argv = [*argv, "--out", str(tmp_path / "out")]
        try:
            code = run(argv)
        except SystemExit as exit_:
            code = exit_.code
        err = capsys.readouterr().err
        assert code == 2, (argv, err)
        expected = "is not a zip file" if str(text) in argv[-3:] or f"={text}" in argv else "truncated or corrupt zip"
        assert expected in err and "Traceback" not in err, (argv, err)
    assert not (tmp_path / "out" / "policy.zip").exists()
