"""PPO's rollouts on Ray actors (agents.ray_vec): the local path's data and first update; a dead actor replaced."""

from __future__ import annotations

import numpy as np
import pytest

from solo_gym import native
from solo_gym.cli import main

pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")
pytest.importorskip("ray")
pytestmark = pytest.mark.skipif(not native.AVAILABLE, reason="the native backend is not built")

from agents import load_policy  # noqa: E402


def _train(out, *extra: str) -> int:
    return main(
        ["train", "--controller", "linear", "--out", str(out), "--n-steps", "32", "--eval-every", "0"]
        + ["--checkpoint-every", "64", "--no-progress", "--timesteps", "64", "--seed", "4", *extra]
    )


def test_two_actors_of_one_env_make_the_first_update_of_two_local_envs(tmp_path):
    # A local Ray instance of 2 CPUs (127.0.0.1 only); env k seeded as env k of --envs 2.
    assert _train(tmp_path / "local", "--envs", "2", "--threads", "1") == 0
    assert _train(tmp_path / "ray", "--backend", "ray", "--workers", "2", "--envs", "1", "--threads", "1") == 0
    a, b = load_policy(tmp_path / "local"), load_policy(tmp_path / "ray")
    for (wa, ba), (wb, bb) in zip(a.layers, b.layers, strict=True):
        np.testing.assert_array_equal(wa, wb)
        np.testing.assert_array_equal(ba, bb)
    np.testing.assert_array_equal(a.meta["obs_mean"], b.meta["obs_mean"])


def test_a_killed_actor_is_replaced_and_the_rollout_goes_on(caplog):
    from agents.ppo import TrainConfig, batched_env
    from agents.ray_vec import RayVecEnv

    config = TrainConfig(controller="linear", seed=4, envs=1, workers=2, backend="ray", threads=1)
    venv = RayVecEnv(config, 2, 1)
    local = batched_env(config, [4, 1004])
    try:
        venv.seed(4)
        local.seed(4)
        np.testing.assert_array_equal(venv.reset(), local.reset())
        rng = np.random.default_rng(0)
        for _ in range(10):  # the same steps as the local batched env
            actions = rng.uniform(-1, 1, (2, 8)).astype(np.float32)
            venv.step_async(actions)
            local.step_async(actions)
            ray_step, local_step = venv.step_wait(), local.step_wait()
            for x, y in zip(ray_step[:3], local_step[:3], strict=True):
                np.testing.assert_array_equal(x, y)
        last = ray_step[0]
        venv.kill_actor(1)
        venv.step_async(np.zeros((2, 8), np.float32))
        obs, rewards, dones, infos = venv.step_wait()
        assert venv.replaced == 1 and dones.tolist() == [False, True] and rewards[1] == 0.0
        assert infos[1]["TimeLimit.truncated"] and np.array_equal(infos[1]["terminal_observation"], last[1])
        assert "rollout actor 1 died" in caplog.text
        for _ in range(3):  # the new actor steps on
            venv.step_async(np.zeros((2, 8), np.float32))
            obs, _, dones, _ = venv.step_wait()
            assert obs.shape == (2, 56) and np.isfinite(obs).all()
    finally:
        venv.close()
        local.close()


def test_ray_training_settings_are_checked(tmp_path, capsys):
    assert _train(tmp_path / "x", "--backend", "ray", "--workers", "2") == 2
    assert "--envs" in capsys.readouterr().err
    assert _train(tmp_path / "y", "--envs", "1", "--address", "127.0.0.1:1") == 2
    assert "--backend ray" in capsys.readouterr().err
