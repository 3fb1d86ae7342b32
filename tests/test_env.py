"""solo_gym/Solo12-v0 with joint-position actions: API, determinism, physics, bad input."""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import solo_gym
from solo_gym.env import OBS_DIM, OBS_LAYOUT, REWARD_TERMS, RewardConfig, Solo12Env
from solo_gym.model import NV
from solo_gym.render import has_display

STEPS_PER_SECOND = 50  # default control period 0.02 s


def make(**kwargs) -> Solo12Env:
    return gym.make(solo_gym.ENV_ID, **kwargs)


def rollout(env, seed: int, n_steps: int, action_seed: int = 0):
    """Return lists of observations, rewards and infos of a seeded rollout with random actions."""
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(action_seed)
    observations, rewards, infos = [obs], [], [info]
    for _ in range(n_steps):
        obs, reward, terminated, truncated, info = env.step(rng.uniform(-0.3, 0.3, 12).astype(np.float32))
        observations.append(obs)
        rewards.append(reward)
        infos.append(info)
        if terminated or truncated:
            break
    return observations, rewards, infos


def assert_same_info(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for key in a:
        if isinstance(a[key], np.ndarray):
            np.testing.assert_array_equal(a[key], b[key])
        else:
            assert a[key] == b[key], key


def test_registered_and_check_env_passes():
    env = make()
    assert isinstance(env.unwrapped, Solo12Env)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*infinity.*")  # unbounded Box: deliberate
        warnings.filterwarnings("ignore", message=".*needs a display.*")  # check_env tries "human"
        check_env(env.unwrapped)
    env.close()


def test_spaces_and_observation_layout():
    env = make()
    obs, info = env.reset(seed=0)
    assert env.action_space.shape == (12,) and env.action_space.dtype == np.float32
    assert obs.shape == (OBS_DIM,) and obs.dtype == np.float64
    covered = np.zeros(OBS_DIM, dtype=int)
    for sl in OBS_LAYOUT.values():
        covered[sl] += 1
    np.testing.assert_array_equal(covered, 1)
    physics = env.unwrapped.physics
    np.testing.assert_allclose(obs[OBS_LAYOUT["imu_quat"]], physics.base_quat_wxyz(), atol=1e-12)
    np.testing.assert_allclose(obs[OBS_LAYOUT["joint_pos"]], physics.joint_pos(), atol=1e-12)
    np.testing.assert_array_equal(obs[OBS_LAYOUT["command"]], [0.0, 0.0, 0.0])
    for key in ("command", "base_velocity", "time", "termination"):
        assert key in info
    action = np.full(12, 0.1, dtype=np.float32)
    obs, *_ = env.step(action)
    # Fresh state, not a step old: sensors describe the state the step reached.
    np.testing.assert_allclose(obs[OBS_LAYOUT["joint_pos"]], physics.joint_pos(), atol=1e-12)
    np.testing.assert_allclose(obs[OBS_LAYOUT["gyro"]], physics.base_angvel_base(), atol=1e-12)
    np.testing.assert_allclose(obs[OBS_LAYOUT["prev_action"]], action, atol=1e-7)


def test_observation_is_a_copy():
    env = make()
    obs, _ = env.reset(seed=0)
    before = obs.copy()
    env.unwrapped.physics.data.qpos[7:] += 0.3
    env.unwrapped.physics.forward()
    np.testing.assert_array_equal(obs, before)


def test_info_at_every_step_and_reward_is_the_weighted_sum():
    weights = RewardConfig().weights()
    env = make(command="s-turn")
    env.reset(seed=1)
    rng = np.random.default_rng(0)
    for k in range(60):
        _, reward, terminated, truncated, info = env.step(rng.uniform(-0.2, 0.2, 12))
        assert info["time"] == pytest.approx((k + 1) * 0.02)
        assert info["command"].shape == (3,) and info["base_velocity"].shape == (3,)
        np.testing.assert_array_equal(info["command"], env.unwrapped.command((k + 1) * 0.02))
        assert info["termination"] is None
        assert tuple(info["reward_terms"]) == REWARD_TERMS
        assert reward == pytest.approx(sum(weights[n] * v for n, v in info["reward_terms"].items()), abs=1e-12)
        assert not (terminated or truncated)


def test_base_velocity_is_in_the_yaw_frame():
    env = make()
    env.reset(seed=0)
    physics = env.unwrapped.physics
    qpos, qvel = physics.qpos(), np.zeros(NV)
    yaw = 1.0
    qpos[3:7] = (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
    qvel[:3] = (np.cos(yaw) * 0.4, np.sin(yaw) * 0.4, 0.0)  # 0.4 m/s forward, world frame
    qvel[5] = 0.7  # yaw rate about the (vertical) base z axis
    physics.set_state(qpos, qvel)
    np.testing.assert_allclose(env.unwrapped._base_velocity_h(), [0.4, 0.0, 0.7], atol=1e-12)


def test_same_seed_is_bit_identical_and_other_seed_differs():
    a = rollout(make(command="random"), seed=11, n_steps=80)
    b = rollout(make(command="random"), seed=11, n_steps=80)
    c = rollout(make(command="random"), seed=12, n_steps=80)
    for oa, ob in zip(a[0], b[0], strict=True):
        np.testing.assert_array_equal(oa, ob)
    assert a[1] == b[1]
    for ia, ib in zip(a[2], b[2], strict=True):
        assert_same_info(ia, ib)
    assert not np.array_equal(a[0][0], c[0][0])
    assert not np.array_equal(a[0][-1], c[0][-1])


def test_pickle_round_trip_steps_identically():
    env = make(command="random", render_mode="rgb_array")
    env.reset(seed=5)
    for _ in range(10):
        env.step(np.full(12, 0.05))
    clone = pickle.loads(pickle.dumps(env))
    for _ in range(30):
        action = np.linspace(-0.3, 0.3, 12)
        oa, ra, ta, tra, ia = env.step(action)
        ob, rb, tb, trb, ib = clone.step(action)
        np.testing.assert_array_equal(oa, ob)
        assert (ra, ta, tra) == (rb, tb, trb)
        assert_same_info(ia, ib)
    # Resets draw from the restored generator too.
    np.testing.assert_array_equal(env.reset()[0], clone.reset()[0])
    assert clone.render().shape == (480, 640, 3)
    env.close()
    clone.close()


def test_reset_option_overrides_the_command_for_one_episode():
    env = make(command="straight")
    env.reset(seed=0, options={"command": lambda t: (0.0, 0.2, 0.0)})
    _, _, _, _, info = env.step(np.zeros(12))
    np.testing.assert_array_equal(info["command"], [0.0, 0.2, 0.0])
    env.reset(seed=0, options={"command": "s-turn"})
    assert env.unwrapped.command.name == "s-turn"
    env.reset(seed=0)
    assert env.unwrapped.command.name == "straight"
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(options={"comand": "straight"})


def test_zero_action_stands_and_holds_height():
    env = make()
    env.reset(seed=0)
    heights = []
    for _ in range(3 * STEPS_PER_SECOND):
        _, _, terminated, truncated, info = env.step(np.zeros(12))
        assert not (terminated or truncated), info["termination"]
        heights.append(env.unwrapped.physics.base_pos_world()[2])
    held = np.array(heights[STEPS_PER_SECOND:])  # after 1 s of settling, the next 2 s
    assert held.max() - held.min() < 0.01
    assert held.mean() == pytest.approx(0.241, abs=0.01)


def test_paper_gains_without_feed_forward_sag():
    """Why the joint-target mode uses kp = 6: on kp = 3 without feed-forward the robot sags (SPEC §3)."""
    env = make(kp=3.0, kd=0.3)
    env.reset(seed=0)
    for _ in range(3 * STEPS_PER_SECOND):
        env.step(np.zeros(12))
    assert env.unwrapped.physics.base_pos_world()[2] < 0.2


def test_dropped_from_10_cm_lands_on_its_feet():
    env = make()
    env.reset(seed=0)
    physics = env.unwrapped.physics
    qpos = physics.qpos()
    qpos[2] += 0.10
    physics.set_state(qpos)
    heights = []
    for _ in range(3 * STEPS_PER_SECOND):
        _, _, terminated, _, info = env.step(np.zeros(12))
        assert not terminated, info["termination"]
        heights.append(physics.base_pos_world()[2])
    assert physics.foot_contacts().all()
    assert not physics.trunk_touches_floor()
    held = np.array(heights[-STEPS_PER_SECOND:])
    assert held.max() - held.min() < 0.01
    assert held.mean() > 0.2
    assert physics.world_R_base()[2, 2] > np.cos(np.radians(10))  # level


def test_truncates_at_the_scenario_end():
    env = make(command="straight")
    env.reset(seed=0)
    n_steps = 0
    while True:
        _, _, terminated, truncated, info = env.step(np.zeros(12))
        n_steps += 1
        if terminated or truncated or n_steps > 1000:
            break
    assert truncated and not terminated
    assert n_steps == 11 * STEPS_PER_SECOND
    assert info["time"] == pytest.approx(11.0)
    assert info["termination"] == "time_limit"


def test_episode_duration_argument():
    env = make(command=lambda t: (0.1, 0.0, 0.0), episode_duration=0.1)
    env.reset(seed=0)
    results = [env.step(np.zeros(12)) for _ in range(5)]
    assert [r[3] for r in results] == [False, False, False, False, True]


def test_upside_down_is_a_fall():
    env = make()
    env.reset(seed=0)
    physics = env.unwrapped.physics
    qpos = physics.qpos()
    qpos[2] = 0.3
    qpos[3:7] = (0.0, 1.0, 0.0, 0.0)  # rolled by 180°
    physics.set_state(qpos)
    for _ in range(50):
        _, reward, terminated, truncated, info = env.step(np.zeros(12))
        if terminated:
            break
    assert terminated and not truncated
    assert info["termination"] == "fall"
    assert info["reward_terms"]["alive"] == 0.0


def test_collapsed_robot_is_a_fall():
    env = make()
    env.reset(seed=0)
    # Knees fully bent, hips up: the trunk drops onto the floor.
    action = np.tile([0.0, 1.0, 1.0], 4)
    for _ in range(100):
        _, _, terminated, _, info = env.step(action)
        if terminated:
            break
    assert terminated and info["termination"] == "fall"


def test_divergence_ends_the_episode_cleanly():
    env = make()
    env.reset(seed=0)
    physics = env.unwrapped.physics
    qvel = physics.qvel()
    qvel[:] = 1e12  # MuJoCo flags the accelerations as bad and resets its data
    physics.set_state(physics.qpos(), qvel)
    obs, reward, terminated, truncated, info = env.step(np.zeros(12))
    assert terminated and info["termination"] == "diverged"
    assert np.isfinite(obs).all() and reward == 0.0
    obs, info = env.reset(seed=0)  # and the env is usable again
    _, _, terminated, _, info = env.step(np.zeros(12))
    assert not terminated and info["termination"] is None


@pytest.mark.parametrize(
    "action, error, match",
    [
        (np.zeros(11), ValueError, r"shape \(12,\).*got shape \(11,\)"),
        (np.zeros((2, 12)), ValueError, r"shape \(12,\).*got shape \(2, 12\)"),
        (np.full(12, np.nan), ValueError, "action must be finite"),
        (np.r_[np.zeros(11), np.inf], ValueError, "action must be finite"),
        ("forward", TypeError, "numeric array of shape"),
        (None, ValueError, r"got shape \(\)"),
    ],
)
def test_bad_actions_are_rejected(action, error, match):
    env = Solo12Env()
    env.reset(seed=0)
    with pytest.raises(error, match=match):
        env.step(action)


def test_step_before_reset_is_an_error():
    with pytest.raises(RuntimeError, match=r"reset\(\) before step\(\)"):
        Solo12Env().step(np.zeros(12))


@pytest.mark.parametrize(
    "kwargs, error, match",
    [
        (
            {"command": "zigzag"},
            ValueError,
            "unknown command 'zigzag'; valid names: straight, s-turn, random",
        ),
        (
            {"controller": "quadratic"},
            ValueError,
            "unknown controller 'quadratic'.*linear, nonlinear, footsteps",
        ),
        ({"render_mode": "window"}, ValueError, "unknown render_mode 'window'"),
        ({"control_period": 0.0205}, ValueError, "control_period must be a positive multiple"),
        ({"physics_dt": 0.003}, ValueError, "physics_dt must be 1 ms or an integer divisor"),
        ({"kp": [1.0, 2.0]}, ValueError, r"kp must be a scalar or have shape \(12,\)"),
        ({"action_scale": -0.1}, ValueError, "action_scale must be finite and >= 0"),
        ({"command": 5}, TypeError, "command must be one of"),
    ],
)
def test_bad_constructor_arguments(kwargs, error, match):
    with pytest.raises(error, match=match):
        Solo12Env(**kwargs)


def test_bad_command_callable_is_reported_at_reset():
    env = Solo12Env(command=lambda t: (0.1, 0.2))
    with pytest.raises(ValueError, match="must return 3 values"):
        env.reset(seed=0)


def test_rgb_array_renders_headless():
    env = make(render_mode="rgb_array", width=160, height=120)
    env.reset(seed=0)
    env.step(np.zeros(12))
    image = env.render()
    assert image.shape == (120, 160, 3) and image.dtype == np.uint8
    assert image.std() > 5  # a scene, not a blank frame
    env.close()


def test_timing_adds_only_wall_clock_keys():
    env = make(timing=True)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(12))
    assert info["physics_time"] > 0


def test_physics_dt_divisor_and_friction():
    env = make(physics_dt=0.0005, friction=0.5)
    env.reset(seed=0)
    physics = env.unwrapped.physics
    assert env.unwrapped.n_substeps == 40
    assert physics.time == 0.0
    env.step(np.zeros(12))
    assert physics.time == pytest.approx(0.02)


def _headless_environ() -> dict[str, str]:
    """Return this process's environment without display or GL backend choice."""
    drop = ("MUJOCO_GL", "PYOPENGL_PLATFORM", "DISPLAY", "WAYLAND_DISPLAY")
    return {k: v for k, v in os.environ.items() if k not in drop}


def test_rgb_array_works_headless_whatever_the_import_order():
    """mujoco imported before solo_gym with MUJOCO_GL unset: rendering still works without a display."""
    code = (
        "import mujoco, gymnasium as gym, solo_gym, numpy as np\n"
        "env = gym.make(solo_gym.ENV_ID, render_mode='rgb_array', width=64, height=48)\n"
        "env.reset(seed=0)\n"
        "print(env.render().shape)\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=300,
        env=_headless_environ(),
        check=False,
    )
    assert result.returncode == 0, result.stderr
    assert "(48, 64, 3)" in result.stdout


def test_bench_script_smoke():
    script = Path(__file__).resolve().parents[1] / "scripts" / "bench_env.py"
    result = subprocess.run(
        [sys.executable, str(script), "--steps", "30", "--repeats", "1"],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    assert "steps/s" in result.stdout and "ratio env step / 20 bare mj_steps" in result.stdout


def _random_episodes(env, n_episodes: int, seed: int) -> list[str | None]:
    """Run episodes of uniform random actions; check every step's output; return terminations."""
    rng = np.random.default_rng(seed)
    endings = []
    for episode in range(n_episodes):
        obs, _ = env.reset(seed=seed + episode)
        while True:
            obs, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, 12))
            assert np.isfinite(obs).all() and np.isfinite(reward)
            assert info["termination"] in (None, "fall", "diverged", "time_limit")
            if terminated or truncated:
                endings.append(info["termination"])
                break
    return endings


def test_random_actions_never_raise():
    endings = _random_episodes(make(command="random"), n_episodes=3, seed=100)
    assert all(e in ("fall", "time_limit") for e in endings)


@pytest.mark.slow
def test_random_actions_never_raise_many_settings():
    for kwargs in ({"physics_dt": 0.0005}, {"action_scale": 1.5, "kp": 20.0, "kd": 0.0}, {"friction": 0.2}):
        endings = _random_episodes(make(command="random", **kwargs), n_episodes=5, seed=7)
        assert len(endings) == 5


@pytest.mark.skipif(has_display(), reason="would open a window")
def test_human_mode_without_display_warns_and_runs():
    with pytest.warns(UserWarning, match="needs a display"):
        env = Solo12Env(render_mode="human")
    env.reset(seed=0)
    env.step(np.zeros(12))
    assert env.render() is None
    env.close()


def test_stepping_past_the_end_keeps_working():
    env = Solo12Env(command="straight", episode_duration=0.04)
    env.reset(seed=0)
    results = [env.step(np.zeros(12)) for _ in range(4)]
    assert [r[3] for r in results] == [False, True, True, True]
    assert solo_gym.Solo12Env is Solo12Env
