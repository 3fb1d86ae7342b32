"""solo_gym/Solo12-v0 with joint-position actions: API, determinism, physics, bad input."""

from __future__ import annotations

import copy
import json
import logging
import math
import os
import pickle
import subprocess
import sys
import warnings

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from processes import run_script  # tests/processes.py

import solo_gym
from controllers.config import StackConfig
from solo_gym.env import (
    DEFAULT_CONTROL_PERIOD,
    MAX_RESET_NOISE,
    OBS_DIM,
    OBS_LAYOUT,
    REWARD_TERMS,
    RewardConfig,
    Solo12Env,
    TimeLimitTermination,
    lin_vel_tracking,
)
from solo_gym.episodes import EpisodeSpec, episode_command
from solo_gym.model import NV
from solo_gym.perturbations import BasePush, ExtraMass, SensorNoise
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
    assert solo_gym.Solo12Env is Solo12Env  # the lazy attribute of the package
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
    """Why the joint-target mode uses kp = 6: on kp = 3 without feed-forward the robot sags."""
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
        (np.full(12, 0.1 + 0.5j), TypeError, "action must be real numbers .* got complex values"),
        ([0.2j] * 12, TypeError, "action must be real numbers .* got complex values"),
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
    timed, plain = make(timing=True), make()
    timed.reset(seed=0)
    plain.reset(seed=0)
    obs_t, reward_t, *_, info_t = timed.step(np.zeros(12))
    obs_p, reward_p, *_, info_p = plain.step(np.zeros(12))
    assert set(info_t) - set(info_p) == {"physics_time"} and info_t["physics_time"] > 0
    del info_t["physics_time"]
    assert_same_info(info_t, info_p)
    np.testing.assert_array_equal(obs_t, obs_p)
    assert reward_t == reward_p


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
    result = run_script("bench_env.py", "--steps", "30", "--repeats", "1", "--json")
    assert "steps/s" in result.stderr and "ratio env step / 20 bare mj_steps" in result.stderr  # the table
    figures = json.loads(result.stdout)
    for name in ("ratio_env_to_bare_period", "ratio_unwrapped_to_bare_period", "real_time_factor"):
        assert math.isfinite(figures[name]) and figures[name] > 0, name
    assert all(math.isfinite(s) and s > 0 for s in figures["seconds_per_step"].values())
    end = {name: np.array(state) for name, state in figures["end_state"].items()}
    # The runs time the same motion: one mj_step call per physics step or nstep=20, the same
    # computation (bit for bit); the wrappers change nothing of the env's step; the Python PD is
    # the actuators' PD, its rounding aside.
    np.testing.assert_array_equal(end["single"], end["batched"])
    np.testing.assert_array_equal(end["env"], end["unwrapped"])
    np.testing.assert_allclose(end["python_pd"], end["batched"], rtol=0, atol=1e-9)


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
        assert set(endings) <= {"fall", "time_limit"}, (kwargs, endings)  # never a blown-up simulation


@pytest.mark.skipif(has_display(), reason="would open a window")
def test_human_mode_without_display_warns_and_runs():
    with pytest.warns(UserWarning, match="needs a display"):
        env = Solo12Env(render_mode="human")
    env.reset(seed=0)
    env.step(np.zeros(12))
    assert env.render() is None
    env.close()


def test_stepping_past_the_end_keeps_working():
    env = Solo12Env(command="s-turn", episode_duration=0.1)
    env.reset(seed=0)
    results = [env.step(np.zeros(12)) for _ in range(8)]
    assert [r[3] for r in results] == [False] * 4 + [True] * 4
    assert [r[4]["termination"] for r in results] == [None] * 4 + ["time_limit"] * 4
    assert [r[4]["time"] for r in results] == pytest.approx([0.02 * (k + 1) for k in range(8)])  # time runs on
    assert all(np.isfinite(r[0]).all() and not r[2] for r in results)
    # The profile holds its value at the episode's end (s-turn is still turning up there).
    end = env.command(0.1)
    assert not np.array_equal(end, env.command(0.16))
    for r in results[4:]:
        np.testing.assert_array_equal(r[4]["command"], end)


# --- flags, magnitudes and options ---------------------------------------------------------------
@pytest.mark.parametrize(
    "kwargs",
    [{"compensation": "off"}, {"timing": "False"}, {"visual_meshes": 1}, {"compensation": None}],
)
def test_flags_must_be_bools(kwargs):
    name = next(iter(kwargs))
    with pytest.raises(TypeError, match=f"{name} must be True or False"):
        Solo12Env(**kwargs)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"control_period": 1e9}, r"control_period \(s\) must be a finite number > 0 and <= 1"),
        ({"control_period": -0.02}, "control_period"),
        ({"reset_noise": 10.0}, r"reset_noise \(rad\) must be a finite number >= 0 and <= 0.53"),
        ({"width": 0}, r"width \(pixels\) must be in 1..1280"),
        ({"height": 5000}, r"height \(pixels\) must be in 1..960"),
        ({"episode_duration": -1.0}, "episode_duration"),
        ({"command_limits": (1.0, 0.0, 1.0)}, "command_limits vy must be a finite number > 0"),
        ({"command_limits": (1.0, 0.5)}, "command_limits must be 3 numbers"),
        ({"sensor_noise": SensorNoise(gyro=0.01)}, "needs a controller"),
    ],
)
def test_out_of_range_magnitudes_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Solo12Env(**kwargs)
    assert 0.5 < MAX_RESET_NOISE < 0.54  # HFE: 1.3 rad limit - 0.764 rad stance


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"width": 64.5}, "width .* must be an integer"),
        ({"pushes": (25.0,)}, "pushes must be BasePush items"),
        ({"extra_masses": (ExtraMass(0.1, (0.0, 0.0, 0.0)), 0.2)}, "extra_masses must be ExtraMass items"),
        ({"sensor_noise": 0.01}, "sensor_noise must be a SensorNoise"),
    ],
)
def test_wrong_kinds_are_refused(kwargs, match):
    with pytest.raises(TypeError, match=match):
        Solo12Env(**kwargs)


def test_bad_reset_options_are_refused():
    env = Solo12Env()
    with pytest.raises(TypeError, match="reset options must be a dict or None, got int"):
        env.reset(options=5)
    with pytest.raises(ValueError, match="unknown reset options.*valid: command, pushes"):
        env.reset(options={"push": ()})
    with pytest.raises(TypeError, match="pushes must be BasePush items"):
        env.reset(options={"pushes": [1.0]})


def test_control_period_defaults_to_the_stacks_mpc_period():
    env = Solo12Env()
    assert env.control_period == DEFAULT_CONTROL_PERIOD == 0.02
    assert env.metadata["render_fps"] == 50


def test_max_episode_steps_of_gym_make_names_the_ending_through_time_limit_termination():
    env = TimeLimitTermination(make(max_episode_steps=3))
    env.reset(seed=0)
    results = [env.step(np.zeros(12)) for _ in range(3)]
    assert [r[3] for r in results] == [False, False, True]
    assert [r[4]["termination"] for r in results] == [None, None, "time_limit"]


# --- commands: requested and applied ---------------------------------------------------------
def test_out_of_range_command_is_clipped_and_both_are_reported(caplog):
    env = make(command=lambda t: (10.0, -0.1, -3.0))
    with caplog.at_level(logging.WARNING, logger="solo_gym.env"):
        obs, info = env.reset(seed=0)
        results = [env.step(np.zeros(12)) for _ in range(3)]
    np.testing.assert_array_equal(obs[OBS_LAYOUT["command"]], [1.0, -0.1, -1.2])
    obs, reward, _, _, info = results[-1]
    np.testing.assert_array_equal(info["command"], [1.0, -0.1, -1.2])
    np.testing.assert_array_equal(info["command_requested"], [10.0, -0.1, -3.0])
    np.testing.assert_array_equal(obs[OBS_LAYOUT["command"]], info["command"])
    # The reward measures against the applied command (10 m/s would give exp(-400) ≈ 0).
    expected = lin_vel_tracking(info["base_velocity"], np.array([1.0, -0.1, -1.2]), RewardConfig().sigma_lin_vel)
    assert info["reward_terms"]["lin_vel_tracking"] == pytest.approx(expected, rel=1e-12)
    assert info["reward_terms"]["lin_vel_tracking"] > 0.01
    assert info["commands_clipped"] == 3  # one per step without a controller
    assert caplog.text.count("outside command_limits") == 1  # once per episode


def test_command_limits_option_raises_the_limits():
    env = make(command=lambda t: (1.5, 0.0, 0.0), command_limits=(2.0, 0.5, 1.2))
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(12))
    np.testing.assert_array_equal(info["command"], [1.5, 0.0, 0.0])
    assert info["commands_clipped"] == 0
    np.testing.assert_array_equal(env.unwrapped.command_limits, [2.0, 0.5, 1.2])


# --- pushes ---------------------------------------------------------------------------------------
def test_a_push_changes_the_momentum_by_its_impulse():
    """In the air (no contact) a push of F newtons for one step changes the CoM velocity by F·Δt/m."""
    yaw = 0.7
    push = BasePush(force=25.0, direction=90.0, start=0.02, duration=0.02)  # step 1 only
    env = make(pushes=(push,))
    env.reset(seed=0)
    physics = env.unwrapped.physics
    qpos = physics.qpos()
    qpos[2] += 1.0  # well above the floor: 1 s of free fall is 4.9 m
    qpos[3:7] = (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
    physics.set_state(qpos)
    model, data = physics.model, physics.data
    mass = mujoco.mj_getTotalmass(model)

    def com_velocity() -> np.ndarray:
        mujoco.mj_subtreeVel(model, data)
        return data.subtree_linvel[physics.base_body].copy()

    infos = []
    before = None
    for k in range(3):
        if k == 1:
            before = com_velocity()
            rot = physics.world_R_base()
            yaw = np.arctan2(rot[1, 0], rot[0, 0])  # at the onset
        infos.append(env.step(np.zeros(12))[4])
        if k == 1:
            after = com_velocity()
    np.testing.assert_array_equal(infos[0]["push_force"], 0.0)
    np.testing.assert_array_equal(infos[2]["push_force"], 0.0)
    force = infos[1]["push_force"]
    assert np.linalg.norm(force) == pytest.approx(25.0)
    # 90° in the yaw frame at the onset: to the robot's left.
    np.testing.assert_allclose(force[:2] / 25.0, [np.cos(yaw + np.pi / 2), np.sin(yaw + np.pi / 2)], atol=1e-9)
    dv = after - before
    # Internal forces conserve momentum up to the discretisation (relative 1e-5 here).
    np.testing.assert_allclose(dv[:2], force[:2] * env.unwrapped.control_period / mass, rtol=1e-3)
    assert not data.xfrc_applied.any()  # nothing left on the base after the step


def test_reset_option_pushes_override_for_one_episode():
    env = make(pushes=(BasePush(10.0, start=0.0),))
    env.reset(seed=0)
    assert np.linalg.norm(env.step(np.zeros(12))[4]["push_force"]) == pytest.approx(10.0)
    env.reset(seed=0, options={"pushes": ()})
    assert "push_force" not in env.step(np.zeros(12))[4]
    env.reset(seed=0)
    assert np.linalg.norm(env.step(np.zeros(12))[4]["push_force"]) == pytest.approx(10.0)


def test_pushes_and_masses_travel_with_a_copy():
    env = make(pushes=(BasePush(20.0, start=0.1, duration=0.1),), extra_masses=(ExtraMass(0.3, (0.1, 0.0, 0.0)),))
    env.reset(seed=2)
    for _ in range(6):  # into the push
        env.step(np.full(12, 0.1))
    for clone in (pickle.loads(pickle.dumps(env)), copy.deepcopy(env)):
        np.testing.assert_array_equal(clone.unwrapped.physics.model.body_mass, env.unwrapped.physics.model.body_mass)
        a, b = copy.deepcopy(env), clone
        for _ in range(6):
            ra, rb = a.step(np.full(12, 0.1)), b.step(np.full(12, 0.1))
            np.testing.assert_array_equal(ra[0], rb[0])
            assert_same_info(ra[4], rb[4])


def test_a_long_profile_is_followed_step_by_step():
    env = make(command="s-turn", episode_duration=25.0)  # more steps than one evaluated chunk
    env.reset(seed=0)
    for k in range(1, 1101):
        _, _, _, truncated, info = env.step(np.zeros(12))
        np.testing.assert_array_equal(info["command"], env.unwrapped.command(min(k * 0.02, 11.0)))
        assert not truncated


def test_config_dict_is_plain_data():
    env = Solo12Env(
        controller=None,
        pushes=(BasePush(10.0),),
        extra_masses=(ExtraMass(0.1, (0.0, 0.0, 0.0)),),
        command_limits=(2.0, 0.5, 1.2),
    )
    config = env.config_dict()
    assert config["pushes"] == [{"force": 10.0, "direction": 90.0, "start": 0.0, "duration": 0.1}]
    assert config["extra_masses"] == [{"mass": 0.1, "position": [0.0, 0.0, 0.0]}]
    assert config["reward"] == dict(RewardConfig().__dict__)
    assert config["command_limits"] == [2.0, 0.5, 1.2]
    assert config["command"] == "straight"
    assert Solo12Env(command=episode_command(EpisodeSpec(command="walk"))).config_dict()["command"] == "walk"
    stack = Solo12Env(stack_config=StackConfig()).config_dict()["stack_config"]
    assert stack["latency"] == {"linear": 0.002, "nonlinear": 0.002, "footsteps": 0.006}
    assert stack["gait"]["dt"] == DEFAULT_CONTROL_PERIOD


# --- the step's readout of the state -----------------------------------------------------------
@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"controller": "footsteps", "pushes": (BasePush(60.0, direction=90.0, start=0.4, duration=0.2),)},
    ],
    ids=["joint targets", "footsteps pushed over"],
)
def test_readout_is_the_state_as_python_reads_it(kwargs):
    # What a step reads of the state (C++ when built) equals the Python reference bit for bit at
    # every step, feet and shanks on the ground and a fall included, and the observation's
    # sensors are the simulator's readings. The derived values (yaw-frame velocity, Σ τ²) are
    # C++'s on the native backend: the same to rounding there, bit for bit elsewhere.
    from solo_gym.plant import RAW_READOUT, python_readout

    env = make(**kwargs).unwrapped
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    physics = env.physics
    sl = physics.sensor_slices
    for _ in range(60):
        obs, _, terminated, truncated, info = env.step(rng.uniform(-1, 1, env.action_dim))
        got, want = list(env._plants.readout()), python_readout(physics, None)
        assert got[:RAW_READOUT] == want[:RAW_READOUT]
        if env.backend == "native":
            np.testing.assert_allclose(got[RAW_READOUT:], want[RAW_READOUT:], rtol=1e-14, atol=1e-15)
        else:
            assert got[RAW_READOUT:] == want[RAW_READOUT:]
        sensors = [physics.sensordata_view[s] for s in (sl.imu_quat, sl.imu_gyro, sl.joint_pos, sl.joint_vel)]
        np.testing.assert_array_equal(obs[:31], np.concatenate(sensors))
        yaw = np.arctan2(physics.xmat_base_view[3], physics.xmat_base_view[0])
        np.testing.assert_allclose(info["base_velocity"][:2], rotate(-yaw, physics.qvel_view[:2]), atol=1e-12)
        if terminated or truncated:
            break
    if kwargs:
        assert info["termination"] == "fall"


def rotate(yaw: float, xy: np.ndarray) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([c * xy[0] - s * xy[1], s * xy[0] + c * xy[1]])
