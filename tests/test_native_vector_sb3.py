"""SB3 on the batched native env: agents.native_vec.RandomisedVecEnv and ``solo-gym train --envs``."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from solo_gym import native
from solo_gym.cli import main

pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")
pytestmark = pytest.mark.skipif(not native.AVAILABLE, reason="the native backend is not built")

from agents import load_policy  # noqa: E402

DAGGER_FORWARD = Path(__file__).resolve().parents[1] / "agents" / "policies" / "dagger_forward"


def test_the_batched_env_gives_the_episodes_of_the_process_path_through_resets_and_new_worlds():
    # ppo_linear's configuration: "robust" episodes, its reward, its base policy; env i as worker i.
    from stable_baselines3.common.vec_env import DummyVecEnv

    from agents.envs import RandomisedEnv, randomisation
    from agents.native_vec import RandomisedVecEnv
    from agents.rewards import ResidualReward, reward_config

    cfg, base = randomisation("robust"), load_policy(DAGGER_FORWARD)
    seeds = [3, 1003]

    def reward():
        return ResidualReward(reward_config("robust"))

    def one(seed):
        return lambda: RandomisedEnv("linear", seed=seed, config=cfg, reward=reward(), base_policy=base)

    ref = DummyVecEnv([one(s) for s in seeds])
    new = RandomisedVecEnv("linear", seeds, cfg, reward_factory=reward, base_policy=base, threads=2)
    try:
        ref.seed(7)
        new.seed(7)  # as PPO(seed=7) does: env i's generator reseeded with 7 + i at the first reset
        np.testing.assert_array_equal(ref.reset(), new.reset())
        assert [i["episode_spec"] for i in ref.reset_infos] == [i["episode_spec"] for i in new.reset_infos]
        rng = np.random.default_rng(0)
        ends = 0
        for k in range(300):
            actions = rng.uniform(-1, 1, (2, 8)).astype(np.float32)
            (obs_r, rew_r, done_r, info_r), (obs_n, rew_n, done_n, info_n) = ref.step(actions), new.step(actions)
            np.testing.assert_array_equal(obs_r, obs_n, err_msg=str(k))
            np.testing.assert_array_equal(rew_r, rew_n, err_msg=str(k))
            np.testing.assert_array_equal(done_r, done_n, err_msg=str(k))
            for a, b in zip(info_r, info_n, strict=True):
                assert a.keys() == b.keys() and a["TimeLimit.truncated"] == b["TimeLimit.truncated"]
                assert a["agent_reward_terms"] == b["agent_reward_terms"]
                if "terminal_observation" in a:
                    np.testing.assert_array_equal(a["terminal_observation"], b["terminal_observation"])
            ends += int(done_r.sum())
        assert ends >= 2  # restarts (with new worlds) inside the comparison
    finally:
        ref.close()
        new.close()


def test_each_batched_env_episode_ends_at_its_own_duration():
    # The envs are reused across episodes of one ground: each episode lasts its own drawn duration.
    from agents.envs import STEP_DT, RandomisationConfig
    from agents.native_vec import RandomisedVecEnv

    env = RandomisedVecEnv("linear", [5, 6], RandomisationConfig(duration=(0.2, 0.8)), threads=2)
    try:
        env.reset()
        durations = [[json.loads(info["episode_spec"])["duration"]] for info in env.reset_infos]
        lengths = [[0], [0]]
        while min(len(d) for d in durations) < 4:
            _, _, dones, infos = env.step(np.zeros((2, 8), dtype=np.float32))
            for i, done in enumerate(dones):
                lengths[i][-1] += 1
                if done:
                    assert infos[i]["TimeLimit.truncated"]
                    durations[i].append(json.loads(env.reset_infos[i]["episode_spec"])["duration"])
                    lengths[i].append(0)
        for i in range(2):
            assert lengths[i][:3] == [round(d / STEP_DT) for d in durations[i][:3]]
            assert len(set(durations[i][:3])) == 3
    finally:
        env.close()


def _train(out, *extra: str) -> int:
    return main(
        ["train", "--controller", "linear", "--out", str(out), "--n-steps", "32", "--eval-every", "0"]
        + ["--checkpoint-every", "32", "--no-progress", "--timesteps", "32", "--seed", "4", *extra]
    )


def test_train_on_one_batched_env_makes_the_first_update_of_one_worker(tmp_path):
    assert _train(tmp_path / "workers") == 0
    assert _train(tmp_path / "envs", "--envs", "1", "--threads", "1") == 0
    a, b = load_policy(tmp_path / "workers"), load_policy(tmp_path / "envs")
    for (wa, ba), (wb, bb) in zip(a.layers, b.layers, strict=True):
        np.testing.assert_array_equal(wa, wb)
        np.testing.assert_array_equal(ba, bb)
    np.testing.assert_array_equal(a.meta["obs_mean"], b.meta["obs_mean"])
    config = json.loads((tmp_path / "envs" / "train_config.json").read_text())
    assert config["envs"] == 1 and config["threads"] == 1
    assert list((tmp_path / "envs" / "monitor").glob("*envs.monitor.csv"))


def test_train_on_batched_envs_evaluates_the_held_out_episodes_as_one_worker_does(tmp_path):
    """The evaluation during training runs on the batched path too, with the workers' numbers."""
    evaluate = ("--eval-every", "32", "--eval-episodes", "1")
    assert _train(tmp_path / "workers", *evaluate) == 0
    assert _train(tmp_path / "envs", "--envs", "1", "--threads", "1", *evaluate) == 0
    a, b = (np.load(tmp_path / run / "eval" / "evaluations.npz") for run in ("workers", "envs"))
    assert a["results"].size == 1
    np.testing.assert_array_equal(a["timesteps"], b["timesteps"])
    np.testing.assert_array_equal(a["ep_lengths"], b["ep_lengths"])
    # The same episode and actions; SB3's VecMonitor sums the rewards in float32, Monitor in float64.
    np.testing.assert_allclose(a["results"], b["results"], rtol=1e-6)


def test_train_refuses_envs_with_several_workers(tmp_path, capsys):
    assert _train(tmp_path / "x", "--envs", "2", "--workers", "2") == 2
    assert "--envs" in capsys.readouterr().err


@pytest.mark.slow
def test_bench_agents_native_vector_smoke():
    from processes import run_script  # tests/processes.py

    run = run_script("bench_agents.py", "--native-vector", "--steps", "3", "--ppo-steps", "128", "--repeats", "1")
    out = json.loads(run.stdout)
    for threads in (1, 2):
        assert f"native_vector_over_processes_{threads}" in out and f"ppo_over_native_vector_{threads}" in out
    assert all(math.isfinite(value) and value > 0 for value in out.values()), out


@pytest.mark.slow
def test_bench_agents_step_times_smoke():
    from processes import run_script  # tests/processes.py

    run = run_script("bench_agents.py", "--step-times", "--steps", "60")
    out = json.loads(run.stdout)
    autoresets = out["same_world_autoresets"]  # episodes of 50 + 5 i steps: env 0 restarts at step 51, env 1 at 56
    assert autoresets["no_restart"]["n"] == 58 and autoresets["restart"]["n"] == 2
    for name in ("new_world_restarts_overlapped", "new_world_restarts_after_batch"):
        times = out[name]["no_restart"]
        assert times["n"] > 0 and 0 < times["median"] <= times["p90"] <= times["p99"] <= times["max"]
    # The two orders run the same episodes: the same steps restart, so their times pair up.
    paired = out["overlapped_over_after_batch_paired"]
    assert paired is not None
    assert out["new_world_restarts_overlapped"]["restart"]["n"] == out["new_world_restarts_after_batch"]["restart"]["n"]
    assert all(value is None or (math.isfinite(value) and value > 0) for value in paired.values()), paired
