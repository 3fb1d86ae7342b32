"""The native stack against the Python one: open-loop replays of recorded Python episodes, closed loops.

Open loop: an episode is run on the Python stack in MuJoCo and every tick's inputs (measurement,
command, ground truth, footstep residual) and every MPC solution are recorded; both stacks are
then fed the same recording, the MPC replaying the recorded solutions, and every tick's outputs
(q_des, v_des, tau_ff), feet targets, touchdowns and forces, and every MPC problem they build,
are compared. Closed loop: same-seed episodes are bit-identical within the native backend, and
the one-call env step (MuJoCo stepped from C++) equals the per-tick native loop exactly.
"""

from __future__ import annotations

import json
import math
import pickle
from dataclasses import dataclass, field
from dataclasses import replace as dataclasses_replace

import gymnasium as gym
import numpy as np
import pytest
from native_support import assert_close, require_native_or_skip, robot  # tests/native_support.py
from processes import run_script  # tests/processes.py

import solo_gym  # noqa: F401  (registers the env)
from controllers.errors import ControllerError
from controllers.interface import Measurement
from controllers.stack import ControlStack
from solo_gym.perturbations import BasePush, SensorNoiseHook
from solo_gym.perturbations import SensorNoise as EnvSensorNoise
from solo_gym.terrain import FieldLayout, FootholdMap

require_native_or_skip()

from controllers.native.stack import NativeTickCore  # noqa: E402
from controllers.stack import PythonTickCore  # noqa: E402

VARIANTS = ("linear", "nonlinear", "footsteps")
GRID_MAP = FootholdMap(
    FieldLayout(
        "stones",
        tuple((0.2 * i, 0.2 * j, 0.2 * i + 0.16, 0.2 * j + 0.16) for i in range(-5, 10) for j in range(-5, 5)),
        (-1.0, 2.0),
    )
)
REPORT_CASES = (("outdoor", "default"), ("push", "25N-phase4"))
# Recorded inputs drive both stacks; only rounding separates them, and the filters and the
# integrated joint targets carry it from tick to tick: compared relative to each field's scale.
REPLAY_TOLERANCE = 1e-9
SNAPSHOT_FIELDS = (
    "odom_xy",
    "touchdown_heuristic_h",
    "touchdown_optimised_o",
    "feet_desired_o",
    "forces_mpc_h",
    "forces_wbc_h",
)


def command(t: float) -> tuple[float, float, float]:
    """Forward ramp with a sideways drift and a turn: every term of the planner and the odometry works."""
    return (0.5 * min(t / 0.6, 1.0), 0.1, 0.6 * math.sin(2.0 * t))


class SensorNoise:
    """A measurement hook adding seeded Gaussian noise to the gyro, accelerometer and encoders."""

    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def __call__(self, physics, m: Measurement) -> Measurement:
        e = self.rng.standard_normal(30)
        return m._replace(
            imu_gyro_b=m.imu_gyro_b + 0.01 * e[0:3],
            imu_acc_b=m.imu_acc_b + 0.1 * e[3:6],
            q_joints=m.q_joints + 1e-3 * e[6:18],
            v_joints=m.v_joints + 0.05 * e[18:30],
        )


class ReplayMPC:
    """An MPC that returns recorded solutions in order and keeps the problems it is given."""

    def __init__(self, solutions: list, mpc) -> None:
        self.solutions = solutions
        self.optimises_footsteps, self.reach_limit = mpc.optimises_footsteps, mpc.reach_limit  # the variant's
        self.problems: list = []

    def reset(self) -> None:
        self.problems = []

    def solve(self, problem):
        self.problems.append(problem)
        return self.solutions[len(self.problems) - 1]


@dataclass
class Recording:
    config: object = None
    reset_measurement: Measurement | None = None
    events: list = field(default_factory=list)  # ("residual", (4, 2)) or ("tick", (m, command, truth, out))
    solutions: list = field(default_factory=list)


def grid_map(physics) -> tuple:
    """Foothold regions of a grid of 16 cm squares every 20 cm, fixed in the world, in h from the true base pose.

    On flat ground the feet can land anywhere: the regions only move the targets (by up to ≈5 cm).
    """
    rot = physics.xmat_base_view
    return tuple(GRID_MAP.regions_h(physics.qpos_view[0:2], math.atan2(rot[3], rot[0]), (0.0, 0.0), radius=0.6))


def record(
    variant: str,
    estimator: str = "filter",
    push: bool = False,
    noise: bool = False,
    seconds: float = 1.2,
    foothold_map: bool = False,
):
    """Run one Python-stack episode in MuJoCo (random footstep residuals) and record it (``foothold_map``: grid_map)."""
    env = gym.make(
        "solo_gym/Solo12-v0",
        controller=variant,
        command=command,
        estimator=estimator,
        episode_duration=seconds,
        backend="python",
        measurement_hook=SensorNoise(1) if noise else None,
    )
    physics, stack = env.unwrapped.physics, env.unwrapped.stack
    rec = Recording(config=stack.config)
    tick, solve, residual, reset = stack.tick, stack.mpc.solve, stack.set_footstep_residual, stack.reset
    set_regions = stack.set_foothold_regions
    if foothold_map:
        env.unwrapped.foothold_source = grid_map

    def recording_regions(regions):
        set_regions(regions)
        rec.events.append(("regions", regions))

    def recording_tick(m, c, truth=None):
        out = tick(m, c, truth)
        rec.events.append(("tick", (m, np.array(c, dtype=float), truth, out)))
        return out

    def recording_solve(problem):
        solution = solve(problem)
        rec.solutions.append(solution)
        return solution

    def recording_residual(r):
        residual(r)
        rec.events.append(("residual", np.array(r, dtype=float)))

    def recording_reset(m, truth=None):
        reset(m, truth)
        rec.reset_measurement = m

    stack.tick, stack.mpc.solve = recording_tick, recording_solve
    stack.set_footstep_residual, stack.reset = recording_residual, recording_reset
    stack.set_foothold_regions = recording_regions
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for k in range(int(round(seconds / 0.02))):
        # A 30 N lateral push over 0.1 s in the middle of the episode.
        physics.data.xfrc_applied[physics.base_body, 1] = 30.0 if push and 25 <= k < 30 else 0.0
        _, _, terminated, truncated, _ = env.step(rng.uniform(-0.5, 0.5, 8))
        if terminated or truncated:
            break
    env.close()
    return rec


def replay(rec: Recording, variant: str, backend: str) -> tuple[ControlStack, list, list, list]:
    """Feed a recording to a fresh stack of ``backend``; return it, its outputs, its snapshots and
    the footstep features before each tick (for 3x the tick's command, so some are clipped)."""
    stack = ControlStack(robot(), variant, rec.config, backend=backend)
    stack.mpc = ReplayMPC(rec.solutions, stack.mpc)
    stack.reset(rec.reset_measurement)
    outputs, snapshots, features = [], [], []
    for kind, item in rec.events:
        if kind == "residual":
            stack.set_footstep_residual(item)
            continue
        if kind == "regions":
            stack.set_foothold_regions(item)
            continue
        m, c, truth, _ = item
        features.append(stack.footstep_features(3.0 * c))
        outputs.append(stack.tick(m, c, truth))
        snapshots.append(stack.snapshot())
    return stack, outputs, snapshots, features


def assert_same_features(a, b, where: str) -> None:
    """Footstep features of both backends: the plan exactly, the estimates to rounding."""
    for name in a._fields:
        want, got = getattr(a, name), getattr(b, name)
        if name == "contacts_ahead":
            np.testing.assert_array_equal(got, want, err_msg=where)
        else:
            assert_close(got, want, f"{where} {name}", REPLAY_TOLERANCE)


def assert_replays_agree(rec: Recording, variant: str) -> None:
    python, out_py, snap_py, feat_py = replay(rec, variant, "python")
    native, out_nat, snap_nat, feat_nat = replay(rec, variant, "native")
    for k, (a, b) in enumerate(zip(feat_py, feat_nat, strict=True)):
        assert_same_features(a, b, f"before tick {k}")
    commands = [3.0 * item[1] for kind, item in rec.events if kind == "tick"]
    assert any(np.any(f.command != c) for f, c in zip(feat_py, commands, strict=True)), "no command was clipped"
    assert isinstance(native.core, NativeTickCore) and isinstance(python.core, PythonTickCore)
    recorded = [item[3] for kind, item in rec.events if kind == "tick"]
    assert len(out_py) == len(out_nat) == len(recorded) > 0
    for k, (want, a, b, sa, sb) in enumerate(zip(recorded, out_py, out_nat, snap_py, snap_nat, strict=True)):
        for name in ("q_des", "v_des", "tau_ff"):
            # The Python replay is the recording itself (deterministic); the native one agrees to rounding.
            np.testing.assert_array_equal(getattr(a, name), getattr(want, name))
            assert_close(getattr(b, name), getattr(a, name), f"tick {k} {name}", REPLAY_TOLERANCE)
        for name in SNAPSHOT_FIELDS:
            if getattr(sa, name) is None:
                assert getattr(sb, name) is None, (k, name)
            else:
                assert_close(getattr(sb, name), getattr(sa, name), f"tick {k} {name}", REPLAY_TOLERANCE)
        np.testing.assert_array_equal(sb.contacts, sa.contacts)
        np.testing.assert_array_equal(sb.touchdown_optimised_valid, sa.touchdown_optimised_valid)
        assert (sb.tick, sb.solution_tick) == (sa.tick, sa.solution_tick)
    # The MPC problems built from the native state are those of the Python stack.
    assert len(native.mpc.problems) == len(python.mpc.problems) == len(rec.solutions)
    for j, (pa, pb) in enumerate(zip(python.mpc.problems, native.mpc.problems, strict=True)):
        for name in ("x0", "x_ref", "footholds"):
            assert_close(getattr(pb, name), getattr(pa, name), f"solve {j} {name}", REPLAY_TOLERANCE)
        np.testing.assert_array_equal(pb.contacts, pa.contacts)
    info_py, info_nat = python.info(), native.info()
    assert info_nat.keys() == info_py.keys()
    for key, want in info_py.items():
        if isinstance(want, float):
            assert math.isclose(info_nat[key], want, rel_tol=REPLAY_TOLERANCE), key
        else:
            assert info_nat[key] == want, key


@pytest.mark.parametrize("variant", VARIANTS)
def test_open_loop_replay_with_the_estimator(variant):
    assert_replays_agree(record(variant), variant)


@pytest.mark.parametrize("variant", VARIANTS)
def test_open_loop_replay_with_ground_truth_a_push_and_noise(variant):
    assert_replays_agree(record(variant, estimator="ground_truth", push=True, noise=True), variant)


def test_open_loop_replay_with_the_estimator_a_push_and_noise():
    assert_replays_agree(record("footsteps", push=True, noise=True), "footsteps")


@pytest.mark.parametrize("variant", VARIANTS)
def test_open_loop_replay_with_the_foothold_map(variant):
    # The targets and the MPC's footholds projected onto the map's regions, the same on both backends.
    rec = record(variant, foothold_map=True)
    assert sum(kind == "regions" for kind, _ in rec.events) >= 50  # once per MPC period
    assert_replays_agree(rec, variant)
    python, *_ = replay(rec, variant, "python")
    held = python.core._regions
    targets = python.snapshot().touchdown_heuristic_h
    assert held is not None and (held.project(targets)[1] >= 0).all()  # every target on a square


def mapped_problems(steps: int = 40) -> tuple[list, object, object]:
    """Run a Python-stack footsteps episode on the grid map; return its MPC problems (with regions), body, config."""
    from controllers.mpc.base import CentroidalBody

    env = gym.make("solo_gym/Solo12-v0", controller="footsteps", command=command, backend="python")
    env.unwrapped.foothold_source = grid_map
    stack = env.unwrapped.stack
    problems, solve = [], stack.mpc.solve

    def recording(problem):
        problems.append(problem)
        return solve(problem)

    stack.mpc.solve = recording
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(steps):
        env.step(rng.uniform(-0.5, 0.5, 8))
    env.close()
    cfg = stack.config
    body = CentroidalBody(robot().mass, robot().inertia_init, robot().com_offset_init, cfg.planner.shoulders_xy)
    return problems, body, cfg.mpc


def test_the_native_mapped_footsteps_period_solves_as_the_reference_classes():
    # The footsteps period with foothold regions in C++ (region assignment and region cost in
    # the OCP built there) against the reference class on its OCP built in Python, with the
    # numpy DDP and with the same C++ DDP: same statuses and iterations, solutions to rounding.
    from controllers.mpc import build_variant, make_mpc

    problems, body, config = mapped_problems()
    assert len(problems) == 40 and all(p.regions is not None for p in problems)
    native = make_mpc("footsteps", config, body, stack_backend="native")
    references = {name: build_variant("footsteps", config, body, solver=name) for name in ("numpy", "native")}
    blind = make_mpc("footsteps", config, body, stack_backend="native")
    iterations, moved = set(), []
    for j, problem in enumerate(problems):
        got = native.solve(problem)
        assert got.success, j
        iterations.add(got.iterations)
        for name, reference in references.items():
            want = reference.solve(problem)
            where = f"solve {j} against the {name} DDP"
            assert (got.success, got.status, got.iterations) == (want.success, want.status, want.iterations), where
            for name in ("forces", "states", "footholds"):
                assert_close(getattr(got, name), getattr(want, name), f"{where}: {name}", 1e-8)
        free = blind.solve(dataclasses_replace(problem, regions=None))
        moved.append(np.abs(free.footholds - got.footholds).max())
    assert len(iterations) >= 3  # warm starts of several lengths
    assert min(moved) > 0.01  # the regions hold the touchdowns: without them they land elsewhere (metres)


def test_one_ddp_iteration_from_the_warm_start_equals_the_references():
    # Stopped after one iteration, the solve still shows its initial guess (shifted forces, the
    # nominal m g / n_c of the feet that land, the touchdowns): the footsteps variant converges to
    # the same answer from nearby guesses, so its warm start is held here.
    from controllers.mpc import build_variant, make_mpc
    from controllers.mpc.ddp_config import FootstepsMPCConfig

    problems, body, config = mapped_problems(steps=12)
    one = FootstepsMPCConfig(max_iter=1)
    native = make_mpc("footsteps", config, body, stack_backend="native", solver_config=one)
    reference = build_variant("footsteps", config, body, solver="numpy", solver_config=one)
    for j, problem in enumerate(problems):
        got, want = native.solve(problem), reference.solve(problem)
        assert (got.status, got.iterations) == (want.status, want.iterations) == ("iteration limit", 1), j
        for name in ("forces", "states", "footholds"):
            assert_close(getattr(got, name), getattr(want, name), f"solve {j}: {name}", 1e-8)


def test_a_mapped_footsteps_episode_runs_its_mpc_in_the_native_step():
    # With the map the footsteps MPC stays in the native step (one native call per period); the
    # same episode with the reference class plugged in (its OCP built in Python, the same C++
    # DDP; the stack's Python period) walks alike, to rounding.
    from controllers.mpc import build_variant
    from controllers.mpc.base import CentroidalBody

    traces = []
    for plugged in (False, True):
        env = gym.make("solo_gym/Solo12-v0", controller="footsteps", command=command, backend="native")
        env.unwrapped.foothold_source = grid_map
        stack = env.unwrapped.stack
        if plugged:
            cfg = stack.config
            body = CentroidalBody(robot().mass, robot().inertia_init, robot().com_offset_init, cfg.planner.shoulders_xy)
            stack.mpc = build_variant("footsteps", cfg.mpc, body, solver="native")
        env.reset(seed=4)
        rng = np.random.default_rng(4)
        trace = []
        for _ in range(40):
            obs, reward, terminated, _, info = env.step(rng.uniform(-0.3, 0.3, 8))
            assert not terminated
            assert stack.core.solves_mpc is not plugged
            trace.append((obs, stack.snapshot().touchdown_optimised_o))
        assert info["mpc_solves"] == 40 and info["mpc_failures"] == 0
        traces.append(trace)
    for k, ((obs_a, td_a), (obs_b, td_b)) in enumerate(zip(*traces, strict=True)):
        # Rounding, amplified at the contacts to ≈1e-6 of the observation's scale (a solve near
        # the stopping tolerance may take one iteration more or less: the same touchdowns).
        assert_close(obs_a, obs_b, f"step {k} observation", 1e-5)
        assert_close(td_a, td_b, f"step {k} optimised touchdowns", 1e-6)


@pytest.mark.slow
def test_a_stones_episode_with_the_map_crosses_as_with_the_python_period(monkeypatch):
    # The stones scenario's episode (seed 0) with the foothold map, its footsteps MPC in the
    # native step and, as before, in the stack's Python period (the reference class on the same
    # C++ DDP): the same outcome, the metrics to rounding amplified over 13 s of walking.
    from controllers.mpc import build_variant
    from controllers.mpc.base import CentroidalBody
    from solo_gym.episodes import scenario_cases
    from solo_gym.rollout import run_episode

    monkeypatch.setenv("SOLO_GYM_BACKEND", "native")
    (case,) = scenario_cases("stones", 0)
    spec = dataclasses_replace(case.spec, foothold_map=True)

    def python_period(env):
        stack = env.unwrapped.stack
        cfg = stack.config
        body = CentroidalBody(robot().mass, robot().inertia_init, robot().com_offset_init, cfg.planner.shoulders_xy)
        stack.mpc = build_variant("footsteps", cfg.mpc, body, solver="native")
        return env

    native = run_episode(spec, "footsteps", keep_series=False).metrics
    before = run_episode(spec, "footsteps", keep_series=False, wrap=python_period).metrics
    assert native["crossed"] and not native["fell"]
    for name, want in before.items():
        got = native[name]
        if isinstance(want, float) and isinstance(got, float):
            # A few of the mean's ~650 solves, near the stopping tolerance, an iteration apart.
            tol = 5e-3 if name == "mpc_iterations_mean" else 1e-6
            assert math.isclose(got, want, rel_tol=1e-3, abs_tol=tol), (name, got, want)
        else:
            assert got == want, (name, got, want)


def rollout(backend: str, variant: str = "linear", seed: int = 3, steps: int = 30, **kwargs) -> list:
    env = gym.make("solo_gym/Solo12-v0", controller=variant, command=command, backend=backend, **kwargs)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    trace = []
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, 8))
        trace.append((obs, reward, {k: v for k, v in info.items() if k != "tick_time"}))
        if terminated or truncated:
            break
    env.close()
    return trace


def assert_same_trace(a: list, b: list) -> None:
    assert len(a) == len(b)
    for (oa, ra, ia), (ob, rb, ib) in zip(a, b, strict=True):
        np.testing.assert_array_equal(oa, ob)
        assert ra == rb
        assert ia.keys() == ib.keys()
        for key in ia:
            np.testing.assert_array_equal(ia[key], ib[key], err_msg=key)


@pytest.mark.parametrize("variant", VARIANTS)
def test_native_episodes_are_bit_identical_for_the_same_seed(variant):
    assert_same_trace(rollout("native", variant), rollout("native", variant))


@pytest.mark.parametrize("estimator", ["filter", "ground_truth"])
def test_one_call_env_step_logs_the_inputs_the_per_tick_loop_logs(estimator):
    # The one native call writes each tick's command and the step's footstep residual into the
    # input log's rows as it opens the step (the readings as it takes them): the rows the per-tick
    # loop logs from Python, bit for bit, over a profile that changes within steps and random actions.
    def identity(physics, m):
        return m

    logs = []
    for hook in (None, identity):
        env = gym.make(
            "solo_gym/Solo12-v0",
            controller="linear",
            command="s-turn",
            backend="native",
            estimator=estimator,
            measurement_hook=hook,
        ).unwrapped
        env.reset(seed=2)
        rng = np.random.default_rng(2)
        for _ in range(12):
            pending = env.begin_step(rng.uniform(-1, 1, 8))
            assert pending.ticks.one_call is (hook is None)
            env.end_step(pending, env.run_ticks(pending))
        logs.append(env._stack_log)
    fast, per_tick = logs
    assert fast._rows == per_tick._rows == [20] * 12
    for a, b in zip(fast._steps, per_tick._steps, strict=True):
        np.testing.assert_array_equal(a, b)
    assert np.ptp(np.concatenate(fast._steps)[:, 34:37], axis=0).any()  # the commands moved
    assert np.abs(fast._steps[-1][:, 37:45]).max() > 0.0


@pytest.mark.parametrize("estimator", ["filter", "ground_truth"])
def test_one_call_env_step_equals_the_per_tick_native_loop(estimator):
    # A measurement hook makes the env run the native stack one tick at a time, MuJoCo stepped
    # from Python; without it the non-MPC ticks of a step run in one call, MuJoCo stepped from C++.
    # A push (the env's, inside step) acts on both alike.
    def identity(physics, m):
        return m

    push = (BasePush(30.0, direction=90.0, start=0.2, duration=0.1),)
    fast = rollout("native", "footsteps", estimator=estimator, pushes=push)
    per_tick = rollout("native", "footsteps", estimator=estimator, pushes=push, measurement_hook=identity)
    assert any("push_force" in info for _, _, info in fast)
    assert_same_trace(fast, per_tick)


def test_native_ticks_without_timing_leave_the_block_times_at_zero_and_walk_alike():
    # The ticks read the clock for the block times only when asked: without, they stay 0 and the
    # episode is the same (an MPC solve is timed either way, for its latency and mpc_solve_time).
    traces, tick_times = [], []
    for timing in (True, False):
        env = gym.make("solo_gym/Solo12-v0", controller="footsteps", command=command, backend="native", timing=True)
        env.reset(seed=3)
        env.unwrapped.stack.core.set_timing(timing)
        rng = np.random.default_rng(3)
        trace = []
        for _ in range(10):
            obs, reward, _, _, info = env.step(rng.uniform(-1, 1, 8))
            clocks = ("tick_time", "mpc_solve_time", "physics_time")
            trace.append((obs, reward, {k: v for k, v in info.items() if k not in clocks}))
        assert info["mpc_solve_time"] > 0
        tick_times.append(info["tick_time"])
        traces.append(trace)
        env.close()
    assert_same_trace(*traces)
    assert tick_times[0]["total"] > 0
    assert tick_times[1] == dict.fromkeys(tick_times[0], 0.0)


@pytest.mark.parametrize("estimator", ["filter", "ground_truth"])
def test_copied_native_env_continues_exactly(estimator):
    # The plant logs the readings of the one-call ticks, so a copy's rebuilt native stack replays
    # them and the copy steps on exactly as the original.
    env = gym.make("solo_gym/Solo12-v0", controller="footsteps", command=command, estimator=estimator, backend="native")
    env.reset(seed=2)
    rng = np.random.default_rng(2)
    for _ in range(7):
        env.step(rng.uniform(-1, 1, 8))
    clone = pickle.loads(pickle.dumps(env.unwrapped))
    assert clone.backend == clone.stack.backend == "native"
    actions = rng.uniform(-1, 1, (8, 8))
    for action in actions:
        a, b = env.unwrapped.step(action), clone.step(action)
        np.testing.assert_array_equal(a[0], b[0])
        assert a[1:4] == b[1:4]
        for key in a[4]:
            np.testing.assert_array_equal(a[4][key], b[4][key], err_msg=key)


def test_native_env_ends_a_controller_error_with_its_reason(monkeypatch):
    # Only ControllerError ends an episode as controller_error, on the one-call path (the error in
    # the native call's result) as on the per-tick one (raised from the ticks run in Python).
    from controllers.native.stack import STEP_CONTROLLER_ERROR, STEP_OTHER_ERROR

    def identity(physics, m):
        return m

    for per_tick in (False, True):
        env = gym.make(
            "solo_gym/Solo12-v0", controller="linear", backend="native", measurement_hook=identity if per_tick else None
        )
        env.reset(seed=0)
        stack = env.unwrapped.stack
        real = stack.env_step

        def raising(err):
            def run(*args, **kwargs):
                raise err

            return run

        def reporting(kind, message, real=real):
            return lambda step: real(step)._replace(error=kind, message=message)

        if per_tick:
            breaks, has_a_bug = raising(ControllerError("WBC broke down")), raising(RuntimeError("a bug"))
        else:
            breaks, has_a_bug = reporting(STEP_CONTROLLER_ERROR, "WBC broke down"), reporting(STEP_OTHER_ERROR, "a bug")
        name = "run_ticks" if per_tick else "env_step"
        monkeypatch.setattr(stack, name, breaks)
        _, reward, terminated, _, info = env.step(np.zeros(8))
        assert terminated and reward == 0.0
        assert info["termination"] == "controller_error" and info["error"] == "ControllerError: WBC broke down"
        monkeypatch.setattr(stack, name, has_a_bug)
        env.reset(seed=0)
        with pytest.raises(RuntimeError, match="a bug"):
            env.step(np.zeros(8))


# Realistic magnitudes on every sensor (the attitude rotation included).
NOISE = EnvSensorNoise(imu_orientation=0.005, gyro=0.02, accelerometer=0.1, encoder_pos=1e-3, encoder_vel=0.05, seed=4)


def test_noise_block_is_the_per_tick_stream():
    # The native env step draws a step's noise in one call: the same values as tick by tick, and
    # a step cut short puts the stream back after the ticks it used.
    per_tick, block = SensorNoiseHook(NOISE), SensorNoiseHook(NOISE)
    std = per_tick._std
    ticks = [per_tick._rng.standard_normal(SensorNoiseHook.NOISE_DIM) * std for _ in range(27)]
    np.testing.assert_array_equal(block.draw(20), ticks[:20])
    block.used(20, 20)
    np.testing.assert_array_equal(block.draw(20)[:7], ticks[20:27])
    block.used(3, 20)
    np.testing.assert_array_equal(block.draw(4), ticks[23:27])


@pytest.mark.parametrize("estimator", ["filter", "ground_truth"])
def test_plant_adds_the_sensor_noise_of_the_hook(estimator):
    # Per reading: the plant's noisy reading (C++) is SensorNoiseHook.apply on the clean one, bit
    # for bit: the attitude's rotation angle is numpy's norm, which differs from a plain sum of
    # squares in the last bit for about one rotation vector in ten (enough readings to see it).
    from solo_gym import native as native_plant
    from solo_gym.conversions import measurement_from_physics

    env = gym.make("solo_gym/Solo12-v0", controller="linear", estimator=estimator, backend="native")
    env.reset(seed=1)
    physics = env.unwrapped.physics
    readings = 100
    plant = native_plant.MujocoPlant(physics, env.unwrapped.substeps_per_tick)
    hook = SensorNoiseHook(dataclasses_replace(NOISE, imu_orientation=0.05))
    noise = hook.draw(readings)
    plant.add_noise(noise)
    rng = np.random.default_rng(0)
    for k in range(readings):
        clean = measurement_from_physics(physics)
        want = np.concatenate(SensorNoiseHook.apply(clean, noise[k]))
        np.testing.assert_array_equal(plant.read(), want, err_msg=f"reading {k}")
        physics.step_pd(env.unwrapped.q_init + rng.uniform(-0.1, 0.1, 12), np.zeros(12), np.zeros(12), n_substeps=1)
    assert plant.noise_used == readings
    plant.read()  # past the rows: a clean reading, counted
    assert plant.noise_used == readings + 1


@pytest.mark.parametrize(("variant", "estimator"), [("linear", "filter"), ("footsteps", "ground_truth")])
def test_noisy_one_call_env_step_equals_the_per_tick_loop(variant, estimator):
    # sensor_noise no longer sends the native env to the per-tick path: the noise drawn per step
    # and added in C++ gives the episodes of the Python hook, tick by tick, exactly.
    def identity(physics, m):
        return m

    fast = rollout("native", variant, estimator=estimator, sensor_noise=NOISE)
    per_tick = rollout("native", variant, estimator=estimator, sensor_noise=NOISE, measurement_hook=identity)
    assert_same_trace(fast, per_tick)
    assert_same_trace(fast, rollout("native", variant, estimator=estimator, sensor_noise=NOISE))  # same seed


@pytest.mark.parametrize("variant", VARIANTS)
def test_one_call_env_step_equals_the_per_tick_loop_with_every_perturbation(variant):
    # Pushes, sensor noise, a payload unknown to the stack and the estimator in the loop: the
    # whole env step in one native call (MPC period included) is the per-tick loop (MuJoCo stepped
    # from Python, the noise added by the Python hook), tick by tick, exactly; and the Python
    # reference loop to rounding over these 0.6 s (measured: base velocity within 3e-10 m/s).
    from solo_gym.perturbations import ExtraMass

    def identity(physics, m):
        return m

    kwargs = dict(
        estimator="filter",
        pushes=(BasePush(30.0, direction=90.0, start=0.2, duration=0.1),),
        sensor_noise=NOISE,
        extra_masses=(ExtraMass(0.5, (0.05, 0.02, 0.0)),),
    )
    fast = rollout("native", variant, **kwargs)
    assert any("push_force" in info for _, _, info in fast) and fast[-1][2]["mpc_solves"] == len(fast)
    assert_same_trace(fast, rollout("native", variant, measurement_hook=identity, **kwargs))
    python = rollout("python", variant, **kwargs)
    assert len(python) == len(fast)
    for k, ((obs_py, reward_py, info_py), (obs_nat, reward_nat, info_nat)) in enumerate(zip(python, fast, strict=True)):
        assert_close(info_nat["base_velocity"], info_py["base_velocity"], f"step {k} base velocity", 1e-7)
        assert_close(obs_nat, obs_py, f"step {k} observation", 1e-7)
        # The reward's yaw-frame velocity and Σ τ² are C++'s on the native backend.
        assert_close(reward_nat, reward_py, f"step {k} reward", 1e-7)
        terms_nat, terms_py = info_nat["reward_terms"], info_py["reward_terms"]
        assert list(terms_nat) == list(terms_py)
        assert_close(list(terms_nat.values()), list(terms_py.values()), f"step {k} reward terms", 1e-6)
        assert (info_nat["mpc_status"], info_nat["mpc_iterations"]) == (
            info_py["mpc_status"],
            info_py["mpc_iterations"],
        )


def test_noisy_step_cut_short_leaves_the_stream_after_its_last_tick(monkeypatch):
    env = gym.make("solo_gym/Solo12-v0", controller="linear", backend="native", sensor_noise=NOISE)
    env.reset(seed=0)
    env.step(np.zeros(8))
    from controllers.native.stack import STEP_CONTROLLER_ERROR

    stack = env.unwrapped.stack
    env_step = stack.env_step

    def fails_after_five(step):
        step.commands = step.commands[:5]  # the native call stops after five ticks
        return env_step(step)._replace(error=STEP_CONTROLLER_ERROR, message="WBC broke down")

    monkeypatch.setattr(stack, "env_step", fails_after_five)
    _, _, terminated, _, info = env.step(np.zeros(8))
    assert terminated and info["termination"] == "controller_error"
    # Readings so far: the reset's, 20 of the first step, 5 of the second (one native call).
    reference = SensorNoiseHook(NOISE)
    reference._rng.standard_normal((1 + 20 + 5, SensorNoiseHook.NOISE_DIM))
    np.testing.assert_array_equal(env.unwrapped._noise_hook.draw(3), reference.draw(3))


def test_copied_noisy_native_env_continues_exactly():
    env = gym.make("solo_gym/Solo12-v0", controller="linear", command=command, backend="native", sensor_noise=NOISE)
    env.reset(seed=2)
    rng = np.random.default_rng(2)
    for _ in range(5):
        env.step(rng.uniform(-1, 1, 8))
    clone = pickle.loads(pickle.dumps(env.unwrapped))
    for action in rng.uniform(-1, 1, (6, 8)):
        a, b = env.unwrapped.step(action), clone.step(action)
        np.testing.assert_array_equal(a[0], b[0])
        assert a[1:4] == b[1:4]


def test_noisy_closed_loop_backends_walk_alike():
    python = rollout("python", steps=60, sensor_noise=NOISE)
    native = rollout("native", steps=60, sensor_noise=NOISE)
    assert len(python) == len(native) == 60
    v_py = np.array([info["base_velocity"] for _, _, info in python])
    v_nat = np.array([info["base_velocity"] for _, _, info in native])
    assert np.max(np.abs(v_py - v_nat)) < 1e-3


def test_closed_loop_backends_walk_alike():
    # Contact makes closed loops drift apart by rounding; over 1.2 s they stay close.
    python, native = rollout("python", steps=60), rollout("native", steps=60)
    assert len(python) == len(native) == 60
    v_py = np.array([info["base_velocity"] for _, _, info in python])
    v_nat = np.array([info["base_velocity"] for _, _, info in native])
    assert np.max(np.abs(v_py - v_nat)) < 1e-3


def test_backend_option_and_its_errors():
    env = gym.make("solo_gym/Solo12-v0", controller="linear", backend="python")
    assert env.unwrapped.stack.backend == "python"
    env = gym.make("solo_gym/Solo12-v0", controller="linear", backend="native")
    stack = env.unwrapped.stack
    assert isinstance(stack.core, NativeTickCore) and stack.backend == "native"
    with pytest.raises(ValueError, match="unknown backend 'fast'; valid: python, native"):
        ControlStack(robot(), "linear", backend="fast")


def test_bench_stack_script_smoke():
    args = ["--variants", "linear", "--duration", "0.2", "--backends", "python,native", "--rl", "--rl-steps", "2"]
    run = run_script("bench_stack.py", *args, "--repeats", "1", "--json")
    tables = run.stderr  # --json: the tables go to stderr
    assert "real-time factor" in tables and "AsyncVectorEnv" in tables and "lockstep bound" in tables
    figures = json.loads(run.stdout)
    episodes = figures["variants"]["linear"]
    assert set(episodes) == {"python", "native"}
    for backend, episode in episodes.items():
        for name in ("real_time_factor", "ratio_to_ceiling", "work_ceiling_rtf", "mpc_solve_median_s"):
            assert math.isfinite(episode[name]) and episode[name] > 0, (backend, name)
        assert episode["termination"] == "time_limit" and episode["steps"] == 10, backend
    # The same episode on both backends: the same outcome, the tracking to the closed loop's rounding.
    python, native = episodes["python"], episodes["native"]
    assert math.isclose(native["vx_rmse"], python["vx_rmse"], rel_tol=1e-3, abs_tol=1e-6)
    # The Python around the native step: a part of the step (none on the Python backend, no one call).
    assert 0 < native["python_share"] < 1 and math.isnan(python["python_share"])
    for backend in ("python", "native"):
        rates = figures["rl"][backend]
        assert {"one env", "lockstep bound"} <= set(rates), backend
        assert all(math.isfinite(r["steps_per_s"]) and r["steps_per_s"] > 0 for r in rates.values()), backend
    machinery = figures["rl"]["machinery"]
    assert all(m["wall_s_per_step"] > 0 and math.isfinite(m["wall_s_per_step"]) for m in machinery.values())


@pytest.mark.slow
@pytest.mark.parametrize("variant", VARIANTS)
def test_native_closed_loop_gives_the_example_report_metrics(variant, monkeypatch):
    # The committed report's outdoor and push episodes (seed 0), run on the native backend: the
    # closed loop may drift from the Python one by rounding amplified at contacts, so the metrics
    # are held to a tolerance, the outcomes (fall, survival) exactly.
    import json
    from pathlib import Path

    from solo_gym.episodes import EpisodeSpec
    from solo_gym.rollout import run_episode

    monkeypatch.setenv("SOLO_GYM_BACKEND", "native")
    results = Path(__file__).resolve().parents[1] / "scripts" / "example_report" / "results.jsonl"
    records = [json.loads(line) for line in results.read_text().splitlines() if line.strip()]
    chosen = [
        r
        for r in records
        if r["variant"] == variant and r["spec"]["seed"] == 0 and (r["scenario"], r["case"]) in REPORT_CASES
    ]
    assert len(chosen) == len(REPORT_CASES)
    for record in chosen:
        result = run_episode(EpisodeSpec.from_dict(record["spec"]), variant, keep_series=False)
        for name, want in record["metrics"].items():
            got = result.metrics[name]
            if isinstance(want, float) and isinstance(got, float):
                assert math.isclose(got, want, rel_tol=1e-3, abs_tol=1e-6), (record["case"], name, got, want)
            else:
                assert got == want, (record["case"], name, got, want)


def test_a_footstep_experts_decision_ignores_the_learners_residual_on_both_backends():
    """DAgger's labels: the expert solves the heuristic problem, whatever residual the learner applies."""
    from controllers.mpc import make_mpc
    from controllers.mpc.base import CentroidalBody

    decisions = {}
    for backend in ("python", "native"):
        for value in (0.0, 0.6):
            env = gym.make("solo_gym/Solo12-v0", controller="linear", backend=backend, command="straight")
            env.reset(seed=2)
            stack = env.unwrapped.stack
            cfg, robot = stack.config, stack.robot
            body = CentroidalBody(robot.mass, robot.inertia_init, robot.com_offset_init, cfg.planner.shoulders_xy)
            stack.set_footstep_expert(make_mpc("footsteps", cfg.mpc, body, stack_backend=stack.backend))
            env.step(np.full(8, value, dtype=np.float32))  # the step's first tick solves: same state for any action
            decisions[backend, value] = stack.expert_decision
            env.close()
    for backend in ("python", "native"):
        np.testing.assert_allclose(
            decisions[backend, 0.6].residual_xy, decisions[backend, 0.0].residual_xy, atol=1e-9, err_msg=backend
        )
    np.testing.assert_allclose(decisions["native", 0.0].residual_xy, decisions["python", 0.0].residual_xy, atol=1e-7)


class PluginMPC:
    """The stack's own MPC handed in as a plug-in: the stack then solves it in Python at every period."""

    def __init__(self, mpc) -> None:
        self._mpc = mpc
        self.optimises_footsteps, self.reach_limit, self.horizon = mpc.optimises_footsteps, mpc.reach_limit, mpc.horizon

    def reset(self) -> None:
        self._mpc.reset()

    def solve(self, problem):
        return self._mpc.solve(problem)


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize(("estimator", "latency"), [("filter", "fixed"), ("ground_truth", "fixed")])
def test_mpc_solved_in_the_native_step_equals_the_python_mpc_period(variant, estimator, latency):
    # The native core solves the MPC itself (the linear QP, the DDP variants' OCP and solve: the
    # whole env step in one native call); with the same solver plugged in, the stack solves it in
    # Python between the two halves of the period's tick. Same problems, same solver: the same
    # episode exactly, pushes and noise included.
    push = (BasePush(30.0, direction=90.0, start=0.2, duration=0.1),)
    kwargs = dict(estimator=estimator, pushes=push, sensor_noise=NOISE, latency=latency, command=command)
    env = gym.make("solo_gym/Solo12-v0", controller=variant, backend="native", **kwargs)
    plugged = gym.make("solo_gym/Solo12-v0", controller=variant, backend="native", **kwargs)
    stack = plugged.unwrapped.stack
    stack.mpc = PluginMPC(stack.mpc)
    assert env.unwrapped.stack.core.solves_mpc and not stack.core.solves_mpc
    traces = []
    for e in (env, plugged):
        e.reset(seed=5)
        rng = np.random.default_rng(5)
        trace = []
        for _ in range(30):
            obs, reward, terminated, truncated, info = e.step(rng.uniform(-1, 1, 8))
            trace.append((obs, reward, {k: v for k, v in info.items() if k != "tick_time"}))
        snap = e.unwrapped.stack.snapshot()
        traces.append((trace, snap))
    assert_same_trace(traces[0][0], traces[1][0])
    a, b = traces[0][1], traces[1][1]
    for name in ("solution_tick", "predicted_states", "solution_footholds", "solution_contacts", "forces_mpc_h"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert traces[0][0][-1][2]["mpc_solves"] == 30


def test_a_native_footstep_expert_stays_in_the_native_step():
    from controllers.mpc import build_variant, make_mpc
    from controllers.mpc.base import CentroidalBody

    stack = ControlStack(robot(), "linear", backend="native")
    assert stack.core.solves_mpc
    cfg = stack.config
    body = CentroidalBody(robot().mass, robot().inertia_init, robot().com_offset_init, cfg.planner.shoulders_xy)
    stack.set_footstep_expert(make_mpc("footsteps", cfg.mpc, body, stack_backend="native"))
    assert stack.core.solves_mpc  # the expert solved in the core's period too
    stack.set_footstep_expert(build_variant("footsteps", cfg.mpc, body, solver="native"))
    assert not stack.core.solves_mpc  # the reference class: the stack's Python period
    stack.set_footstep_expert(None)
    assert stack.core.solves_mpc


@pytest.mark.parametrize(("variant", "own", "mapped"), [("linear", False, False), ("footsteps", True, True)])
def test_the_native_footstep_expert_labels_as_in_the_python_period(variant, own, mapped):
    # DAgger's labels with the expert solved in the native step against the stack's Python period
    # (the stack's MPC plugged in, the expert solved from Python): the same solvers on the same
    # problems, so the same decisions and the same episode exactly. A separate expert on the
    # learner's residuals (its own problem without them), or the footsteps stack's own MPC (its
    # solution reused at a zero residual) on the foothold map.
    from controllers.mpc import make_mpc
    from controllers.mpc.base import CentroidalBody

    runs = []
    for plugged in (False, True):
        env = gym.make("solo_gym/Solo12-v0", controller=variant, backend="native", command=command)
        if mapped:
            env.unwrapped.foothold_source = grid_map
        stack = env.unwrapped.stack
        if plugged:
            stack.mpc = PluginMPC(stack.mpc)
        cfg = stack.config
        body = CentroidalBody(robot().mass, robot().inertia_init, robot().com_offset_init, cfg.planner.shoulders_xy)
        env.reset(seed=6)
        if own and plugged:
            stack.mpc.solver_config = stack.mpc._mpc.solver_config  # the plug-in as the expert
        stack.set_footstep_expert(stack.mpc if own else make_mpc("footsteps", cfg.mpc, body, stack_backend="native"))
        assert stack.core.solves_mpc is not plugged
        rng = np.random.default_rng(6)
        trace, decisions = [], []
        for k in range(30):
            action = np.zeros(8) if own and k % 2 else rng.uniform(-1, 1, 8)
            obs, reward, terminated, _, info = env.step(action)
            assert not terminated
            trace.append((obs, reward, {k: v for k, v in info.items() if k != "tick_time"}))
            decisions.append(stack.expert_decision)
        runs.append((trace, decisions))
        env.close()
    assert_same_trace(runs[0][0], runs[1][0])
    valid = 0
    for k, (a, b) in enumerate(zip(runs[0][1], runs[1][1], strict=True)):
        np.testing.assert_array_equal(a.valid, b.valid, err_msg=f"step {k}")
        for name in ("residual_xy", "touchdown_h", "heuristic_h", "landing_time"):
            # The residual's rotation into the base frame is written out in C++ (≈1e-16 apart).
            want, got = getattr(b, name), getattr(a, name)
            np.testing.assert_allclose(got, want, rtol=0.0, atol=1e-15, err_msg=f"step {k} {name}")
        valid += a.valid.sum()
    assert valid >= 30  # the labels are the optimised touchdowns of reachable footholds


def test_mujoco_warnings_in_the_native_step_are_collected_and_logged_after_it(caplog):
    # A diverging simulation inside the one-call step: MuJoCo's warning goes to the log after the
    # call (no Python callback from inside it), the episode ends as diverged, and the process's
    # warning handler is the one it was.
    import logging

    import mujoco

    env = gym.make("solo_gym/Solo12-v0", controller="linear", backend="native")
    env.reset(seed=0)
    handler = mujoco.get_mju_user_warning()
    env.unwrapped.physics.data.qvel[:] = 1e12  # past MuJoCo's 1e10 bound: warned and reset at the next step
    with caplog.at_level(logging.WARNING, logger="solo_gym.mujoco_log"):
        _, reward, terminated, _, info = env.step(np.zeros(8))
    assert terminated and reward == 0.0 and info["termination"] == "diverged"
    assert any("MuJoCo warning" in r.getMessage() and "unstable" in r.getMessage() for r in caplog.records)
    assert mujoco.get_mju_user_warning() is handler
