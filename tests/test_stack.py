"""The whole control stack walking in MuJoCo (paper §II-IV), through the env's controller mode."""

from __future__ import annotations

import copy
import functools
import logging
import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import solo_gym  # noqa: F401  (registers the env)
from controllers.backend import native_available
from controllers.config import EstimatorConfig, GaitConfig, MPCConfig, StackConfig, q_init_joints
from controllers.errors import ControllerError
from controllers.robot import RobotModel
from controllers.stack import ControlStack
from solo_gym.conversions import measurement_from_physics
from solo_gym.metrics import oscillation_amplitude, rmse
from solo_gym.model import ModelConfig, Physics, build_model, standing_qpos

VARIANTS = ("linear", "nonlinear", "footsteps")


def constant(vx: float, vy: float, wz: float, t: float) -> tuple[float, float, float]:
    """A constant command (picklable through functools.partial)."""
    return (vx, vy, wz)


def abrupt(t: float) -> tuple[float, float, float]:
    """Steps between commands, no smoothing: forward, sideways, backward-turning, stop."""
    if t < 1.0:
        return (0.0, 0.0, 0.0)
    if t < 2.5:
        return (0.5, 0.0, 0.0)
    if t < 4.0:
        return (0.0, 0.3, 0.0)
    if t < 5.5:
        return (-0.3, 0.0, 0.8)
    return (0.0, 0.0, 0.0)


def rollout(controller: str = "linear", seed: int = 0, **kwargs) -> dict[str, np.ndarray]:
    """Run one zero-action episode; return time, true velocity, command, base xy, termination."""
    env = gym.make("solo_gym/Solo12-v0", controller=controller, **kwargs)
    env.reset(seed=seed)
    rows, base = [], []
    while True:
        _, _, terminated, truncated, info = env.step(np.zeros(8))
        rows.append(np.concatenate([[info["time"]], info["base_velocity"], info["command"]]))
        base.append(env.unwrapped.physics.base_pos_world()[:2])
        if terminated or truncated:
            break
    rows = np.array(rows)
    env.close()
    return {
        "t": rows[:, 0],
        "v": rows[:, 1:4],
        "cmd": rows[:, 4:7],
        "base_xy": np.array(base),
        "termination": info["termination"],
        "info": info,
    }


# --------------------------------------------------------------------------- API
@pytest.mark.parametrize("variant", VARIANTS)
def test_check_env_and_same_seed_identity_with_controller(variant):
    env = gym.make("solo_gym/Solo12-v0", controller=variant, command="s-turn", episode_duration=0.4)
    check_env(env.unwrapped, skip_render_check=True)
    assert env.action_space.shape == (8,)

    def trace(seed):
        env.reset(seed=seed)
        out = []
        for k in range(15):
            obs, reward, _, _, info = env.step(np.full(8, 0.3 * np.sin(k)))
            out.append((obs, reward, info))
        return out

    a, b, c = trace(3), trace(3), trace(4)
    for (oa, ra, ia), (ob, rb, ib) in zip(a, b, strict=True):
        np.testing.assert_array_equal(oa, ob)
        assert ra == rb
        assert ia.keys() == ib.keys()
        for key in ia:
            np.testing.assert_array_equal(ia[key], ib[key])
    assert any(not np.array_equal(oa, oc) for (oa, _, _), (oc, _, _) in zip(a, c, strict=True))


def test_bad_footstep_action_is_rejected():
    env = gym.make("solo_gym/Solo12-v0", controller="linear", episode_duration=0.2)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(8,\)"):
        env.step(np.zeros(12))
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan] * 8))
    with pytest.raises(ValueError, match="unknown controller 'quadratic'; valid: None or one of linear"):
        gym.make("solo_gym/Solo12-v0", controller="quadratic")


def test_timing_adds_only_wall_clock_keys():
    plain = gym.make("solo_gym/Solo12-v0", controller="linear", episode_duration=0.1)
    timed = gym.make("solo_gym/Solo12-v0", controller="linear", episode_duration=0.1, timing=True)
    plain.reset(seed=1)
    timed.reset(seed=1)
    _, _, _, _, info = plain.step(np.zeros(8))
    _, _, _, _, info_t = timed.step(np.zeros(8))
    assert set(info_t) - set(info) == {"mpc_solve_time", "tick_time", "physics_time"}
    assert info_t["mpc_solve_time"] > 0
    assert set(info_t["tick_time"]) == {"estimator", "planner_swing", "mpc", "ik", "qp", "total"}
    for key in ("mpc_status", "mpc_iterations", "mpc_failures", "wbc_status", "wbc_failures"):
        assert key in info


def test_one_control_period_and_the_estimator_window_follows_the_stack_config():
    assert StackConfig().period == GaitConfig().dt == MPCConfig().dt == 0.02
    fine = StackConfig(tick=0.0005, mpc_every=40)  # 2 kHz ticks, the same 20 ms period
    assert fine.period == 0.02
    core = ControlStack(RobotModel.load(), "linear", fine, backend="python").core  # the reference blocks
    assert core.estimator.switch_window == 40 and core.estimator.dt == 0.0005  # one MPC period, in ticks
    with pytest.raises(ValueError, match=r"gait row \(0.02 s\), MPC node \(0.02 s\) and MPC period \(10 x 0.001 s\)"):
        StackConfig(mpc_every=10)
    with pytest.raises(ValueError, match="mpc_every must be a whole number of ticks"):
        StackConfig(mpc_every=0)


# --------------------------------------------------------------------------- loop
def _stack_on_floor(variant: str = "linear", config: StackConfig | None = None):
    env = gym.make("solo_gym/Solo12-v0", controller=variant, stack_config=config, episode_duration=1.0)
    env.reset(seed=0)
    return env.unwrapped


def test_mpc_solution_takes_effect_after_its_latency():
    env = _stack_on_floor("linear")  # fixed latency 2 ms
    stack, physics = env.stack, env.physics
    ages = []
    for _ in range(60):
        out = stack.tick(measurement_from_physics(physics), np.array([0.2, 0.0, 0.0]))
        physics.step_pd(out.q_des, out.v_des, out.tau_ff)
        ages.append(stack.solution_age)
    ages = np.array(ages)
    # Ticks 0, 1 of each period still apply the previous period's solve (20, 21 ticks old);
    # tick 2 applies the new one (computed 2 ticks earlier): ages cycle 21, 22, 3, ..., 22.
    period = ages[20:40]
    assert period[0] == 21 and period[1] == 22 and period[2] == 3
    assert period.max() == 22 and period.min() == 3


def test_long_latency_keeps_every_solution():
    # A latency longer than one MPC period: solutions queue up, none is dropped.
    base = StackConfig()
    config = StackConfig(latency={**base.latency, "linear": 0.03})
    env = _stack_on_floor("linear", config)
    stack, physics = env.stack, env.physics
    applied_ticks = set()
    for _ in range(200):
        out = stack.tick(measurement_from_physics(physics), np.zeros(3))
        physics.step_pd(out.q_des, out.v_des, out.tau_ff)
        if stack.solution_age >= 0:
            applied_ticks.add(stack.tick_index - stack.solution_age)
    # Solves at 0, 20, ..., 160 are released 30 ticks later; all of them got applied in turn.
    assert applied_ticks == set(range(0, 161, 20))
    assert stack.solution_age == 200 - 160


def test_solver_failure_keeps_previous_solution_and_never_raises():
    config = StackConfig(mpc=MPCConfig(max_iter=1))
    env = gym.make(
        "solo_gym/Solo12-v0", controller="linear", stack_config=config, command="straight", episode_duration=1.0
    )
    env.reset(seed=0)
    for _ in range(50):
        _, _, terminated, truncated, info = env.step(np.zeros(8))
        if terminated or truncated:
            break
    assert info["mpc_failures"] == info["mpc_solves"] > 0
    assert info["mpc_status"] != "solved"
    assert info["mpc_solution_age"] == -1  # nothing ever applied: the fallback forces m g / n


def test_only_a_numerical_breakdown_of_the_stack_is_a_controller_error():
    env = _stack_on_floor("linear")
    stack, physics = env.stack, env.physics
    measurement = measurement_from_physics(physics)
    for _ in range(30):  # past the first solve: every block has run
        out = stack.tick(measurement_from_physics(physics), np.zeros(3))
        physics.step_pd(out.q_des, out.v_des, out.tau_ff)
    # A non-finite reading is the caller's bad input ...
    with pytest.raises(ValueError, match="finite"):
        stack.tick(measurement._replace(imu_gyro_b=np.array([np.nan, 0.0, 0.0])), np.zeros(3))
    # ... finite readings the filters cannot carry are the controller's failure.
    tilt = np.array([np.sin(np.pi / 8), 0.0, 0.0, np.cos(np.pi / 8)])  # 45° about x
    huge = measurement._replace(imu_quat_xyzw=tilt, imu_acc_b=np.full(3, 1.7e308))
    with pytest.raises(ControllerError, match="estimator state is not finite"):
        stack.tick(huge, np.zeros(3))
    with pytest.raises(ValueError, match=r"shape \(12,\)"):  # a shape bug stays a ValueError
        stack.tick(measurement._replace(q_joints=np.zeros(3)), np.zeros(3))


def test_out_of_range_command_is_clipped_with_a_warning(caplog):
    stack = ControlStack(RobotModel.load(), "linear", backend="python")
    stack.core.reset_counters()
    with caplog.at_level(logging.WARNING, logger="controllers.stack"):
        clipped = stack.core.clip_command(np.array([2.0, -0.1, -3.0]))
    np.testing.assert_allclose(clipped, [1.0, -0.1, -1.2])
    assert "outside the supported range" in caplog.text
    assert stack.info()["commands_clipped"] == 1


# --------------------------------------------------------------------------- walking
@pytest.mark.slow
def test_stands_still_with_zero_command():
    run = rollout("linear", command=functools.partial(constant, 0.0, 0.0, 0.0), episode_duration=5.0)
    assert run["termination"] == "time_limit"
    drift = np.linalg.norm(run["base_xy"] - run["base_xy"][0], axis=1).max()
    assert drift <= 0.05


@pytest.fixture(scope="module")
def paper_runs():
    """The paper's two scenarios for each variant, estimator in the loop (11 s each)."""
    return {(v, s): rollout(v, command=s) for v in VARIANTS for s in ("straight", "s-turn")}


@pytest.mark.slow
@pytest.mark.parametrize("variant", VARIANTS)
def test_paper_straight_scenario(paper_runs, variant):
    run = paper_runs[(variant, "straight")]
    assert run["termination"] == "time_limit"
    bar = 0.06 if variant == "linear" else 0.07
    assert rmse(run["v"][:, 0], run["cmd"][:, 0]) <= bar
    # Forward oscillation during the 0.8 m/s hold (paper Fig. 7: about 0.15 m/s).
    assert oscillation_amplitude(run["t"], run["v"][:, 0], run["cmd"][:, 0], 4.0, 6.0) <= 0.15


@pytest.mark.slow
@pytest.mark.parametrize("variant", VARIANTS)
def test_paper_s_turn_scenario(paper_runs, variant):
    run = paper_runs[(variant, "s-turn")]
    assert run["termination"] == "time_limit"
    bar = 0.06 if variant == "linear" else 0.07
    assert rmse(run["v"][:, 0], run["cmd"][:, 0]) <= bar
    assert rmse(run["v"][:, 2], run["cmd"][:, 2]) <= 0.10


@pytest.mark.slow
def test_footsteps_variant_moves_the_footholds(paper_runs):
    info = paper_runs[("footsteps", "s-turn")]["info"]
    assert info["footstep_offset_mean"] > 0.005  # metres: optimised ≠ heuristic
    assert info["footstep_fallbacks"] == 0  # every optimised foothold within d_lim of its shoulder


USER_COMMANDS = {
    "sideways": functools.partial(constant, 0.0, 0.3, 0.0),
    "backwards": functools.partial(constant, -0.4, 0.0, 0.0),
    "turn-on-the-spot": functools.partial(constant, 0.0, 0.0, 0.8),
    "abrupt": abrupt,
}


@pytest.mark.slow
@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("name", list(USER_COMMANDS))
def test_ordinary_user_commands(variant, name):
    run = rollout(variant, command=USER_COMMANDS[name], episode_duration=6.0)
    assert run["termination"] == "time_limit"
    settled = run["t"] >= 1.0
    err = run["v"][settled] - run["cmd"][settled]
    assert np.sqrt((err[:, :2] ** 2).mean()) <= 0.12  # m/s, mean over vx and vy
    assert np.sqrt((err[:, 2] ** 2).mean()) <= 0.2  # rad/s


@pytest.mark.slow
@pytest.mark.parametrize(("rolling_feet", "max_bias"), [(False, 0.03), (True, 0.01)])
def test_estimated_velocity_tracks_the_true_one_during_a_trot(rolling_feet, max_bias):
    config = StackConfig(estimator=EstimatorConfig(rolling_feet=rolling_feet))
    command = functools.partial(constant, 0.4, 0.0, 0.3)
    env = gym.make("solo_gym/Solo12-v0", controller="linear", command=command, stack_config=config)
    env.reset(seed=0)
    errors = []
    for k in range(150):
        _, _, terminated, _, info = env.step(np.zeros(8))
        assert not terminated
        stack, physics = env.unwrapped.stack, env.unwrapped.physics
        yaw = stack.estimate.base_rpy[2]
        c, s = np.cos(yaw), np.sin(yaw)
        vw = physics.base_linvel_world()
        true_h = np.array([c * vw[0] + s * vw[1], -s * vw[0] + c * vw[1]])
        if k >= 25:  # after the first half second
            errors.append(stack.estimate.base_linvel_h[:2] - true_h)
    errors = np.array(errors)
    # Documented error of the complementary filter in a trot (MuJoCo, 0.4 m/s, 0.3 rad/s):
    # the foot-frame estimate (default, as the authors') is biased by the rolling of the feet.
    assert np.sqrt((errors**2).mean()) <= 0.04  # m/s
    assert np.abs(errors.mean(axis=0)).max() <= max_bias  # m/s


@pytest.mark.slow
def test_compensation_reduces_forward_oscillation():
    """The closed-loop claim of eq. 9, in the report's metric: the largest forward-velocity error in the hold."""
    on = rollout("linear", command="straight", compensation=True)
    off = rollout("linear", command="straight", compensation=False)

    def hold_oscillation(run):  # the report's "osc. vx hold": t = 4-6 s at 0.8 m/s
        return oscillation_amplitude(run["t"], run["v"][:, 0], run["cmd"][:, 0], 4.0, 6.0)

    assert on["termination"] == off["termination"] == "time_limit"
    # Paper Fig. 4: about halved with the term; here (README) switching it off multiplies it by 1.4-1.5.
    assert hold_oscillation(off) >= 1.4 * hold_oscillation(on)


def test_measured_latency_mode_releases_after_the_real_solve_time():
    env = gym.make("solo_gym/Solo12-v0", controller="linear", latency="measured", episode_duration=0.5)
    env.reset(seed=0)
    stack, physics = env.unwrapped.stack, env.unwrapped.physics
    ages = []
    for _ in range(100):
        out = stack.tick(measurement_from_physics(physics), np.array([0.2, 0.0, 0.0]))
        physics.step_pd(out.q_des, out.v_des, out.tau_ff)
        ages.append(stack.solution_age)
    # On the tick of a solve, the previous solution is still the one applied (released only
    # after the solve's real duration, rounded up to whole ticks).
    assert all(ages[k] >= 21 for k in range(20, 100, 20))
    assert min(ages[20:]) >= 2
    assert stack.mpc_solves == 5 and stack.mpc_failures == 0
    with pytest.raises(ValueError, match="latency_mode must be 'fixed' or 'measured'"):
        gym.make("solo_gym/Solo12-v0", controller="linear", latency="sometimes")


# --------------------------------------------------------------------------- foothold regions
BACKENDS = ("python", "native") if native_available() else ("python",)


def square(x: float, y: float, half: float = 0.05) -> np.ndarray:
    """A counter-clockwise square (4, 2) centred at (x, y), metres."""
    return np.array([[x - half, y - half], [x + half, y - half], [x + half, y + half], [x - half, y + half]])


def stones_ahead(physics) -> list[np.ndarray]:
    """Foothold regions that move with the true base (a deterministic function of the simulator)."""
    x = float(physics.qpos_view[0])
    return [square(0.2 - x, 0.15), square(0.2 - x, -0.15), np.array([[-0.3, -0.2], [-0.1, -0.2], [-0.2, 0.1]])]


@pytest.mark.parametrize("backend", BACKENDS)
def test_foothold_regions_are_held_until_replaced_and_snapshotted(backend):
    stack = ControlStack(RobotModel.load(), "linear", backend=backend)
    physics = Physics(build_model(ModelConfig()))
    standing_qpos(q_init_joints(), physics)
    stack.reset(measurement_from_physics(physics))
    assert stack.snapshot().foothold_regions is None
    regions = [square(0.2, 0.15), square(0.2, -0.15, 0.08)]
    stack.set_foothold_regions(regions)
    for _ in range(25):  # across an MPC period: held
        stack.tick(measurement_from_physics(physics), np.zeros(3))
    held = stack.snapshot().foothold_regions
    assert len(held) == 2 and all(np.array_equal(h, r) for h, r in zip(held, regions, strict=True))
    if backend == "native":  # the C++ core holds the same input
        got = stack.core.foothold_regions()
        assert all(np.array_equal(h, r) for h, r in zip(got, regions, strict=True))
    with pytest.raises(ValueError, match=r"foothold region 0: expected shape \(k >= 3, 2\)"):
        stack.set_foothold_regions([np.zeros((2, 2))])
    stack.set_foothold_regions(None)
    assert stack.snapshot().foothold_regions is None
    if backend == "native":
        assert stack.core.foothold_regions() is None


def rollout_trace(env, steps: int = 12) -> list:
    rng = np.random.default_rng(3)
    trace = []
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, 8))
        trace.append((obs, reward, {k: v for k, v in info.items() if k != "tick_time"}))
    return trace


def assert_traces_equal(a: list, b: list) -> None:
    assert len(a) == len(b)
    for (oa, ra, ia), (ob, rb, ib) in zip(a, b, strict=True):
        np.testing.assert_array_equal(oa, ob)
        assert ra == rb and ia.keys() == ib.keys()
        for key in ia:
            np.testing.assert_array_equal(ia[key], ib[key], err_msg=key)


@pytest.mark.parametrize("backend", BACKENDS)
def test_foothold_regions_survive_copy_and_pickle_and_none_changes_nothing(backend):
    def make(source):
        env = gym.make("solo_gym/Solo12-v0", controller="footsteps", backend=backend, command="straight")
        env.unwrapped.foothold_source = source
        env.reset(seed=4)
        return env.unwrapped

    plain = make(None)
    no_map = make(lambda physics: None)
    stones = make(stones_ahead)
    trace = rollout_trace(plain)
    assert_traces_equal(rollout_trace(no_map), trace)  # a map of None: bit-identical
    moved = rollout_trace(stones)  # the planner projects its targets onto the regions
    assert not all(np.array_equal(a[0], b[0]) for a, b in zip(moved, trace, strict=True))
    assert no_map.stack.snapshot().foothold_regions is None
    regions = stones.stack.snapshot().foothold_regions
    assert len(regions) == 3 and regions[0][0, 0] != square(0.2, 0.15)[0, 0]  # from the simulated base
    clone = pickle.loads(pickle.dumps(stones))  # replayed: the regions of the last period included
    held = clone.stack.snapshot().foothold_regions
    assert all(np.array_equal(h, r) for h, r in zip(held, regions, strict=True))
    if backend == "native":
        assert all(np.array_equal(h, r) for h, r in zip(clone.stack.core.foothold_regions(), regions, strict=True))
    copied = copy.deepcopy(stones)
    after = rollout_trace(stones, 5)
    assert_traces_equal(rollout_trace(clone, 5), after)
    assert_traces_equal(rollout_trace(copied, 5), after)
    for other in (clone, copied):
        got = other.stack.snapshot().foothold_regions
        assert all(np.array_equal(h, r) for h, r in zip(got, stones.stack.snapshot().foothold_regions, strict=True))
