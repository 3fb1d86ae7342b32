"""The foothold map in the native call (real MuJoCo, OSQP, DDP): the plant builds each MPC period's regions.

An env on a field with ``foothold_map=True`` on the native backend runs its step in one native
call: the plant builds the map's regions from the true base pose at each period's first tick
(:meth:`solo_gym.native.MujocoPlant.use_map`) instead of Python calling the env's
:class:`~solo_gym.terrain.MapRegions` between per-period calls. Any other source keeps the
per-period path, so a source that calls ``MapRegions`` gives the reference: both must give the
same episodes to the bit, the same logged regions, copies that continue alike, and a vector env
whose mapped envs run on its pool as single envs.
"""

from __future__ import annotations

import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest
from native_support import step_alike  # tests/native_support.py

from solo_gym import ENV_ID, native
from solo_gym.episodes import Terrain, walk_command
from solo_gym.perturbations import BasePush, SensorNoise
from solo_gym.terrain import MapRegions

pytestmark = pytest.mark.skipif(not native.AVAILABLE, reason="the native backend is not built")

STONES = Terrain("stones", seed=3).layout()


class PerPeriodMap:
    """A user source giving the built-in map's regions: the env calls it from Python before every period."""

    def __init__(self, map_error) -> None:
        self.regions = MapRegions(map_error)

    def __call__(self, physics) -> np.ndarray:
        return self.regions(physics)


def _env(per_period: bool, **kwargs) -> gym.Env:
    options = dict(
        controller="linear",
        command=walk_command(6.0),
        episode_duration=6.0,
        backend="native",
        field=STONES,
        foothold_map=True,
        map_error=(0.02, -0.01),
        visual_meshes=False,
        steer=True,
    )
    env = gym.make(ENV_ID, **{**options, **kwargs})
    if per_period:
        u = env.unwrapped
        u.foothold_source = PerPeriodMap(u.map_error)
    return env


def _logged_regions(env) -> dict:
    return env.unwrapped._stack_log._regions


def _assert_same_regions(got: dict, want: dict) -> None:
    assert got.keys() == want.keys()
    for key, regions in want.items():
        assert got[key].shape == regions.shape and np.array_equal(got[key], regions), key


def _assert_same_info(got: dict, want: dict) -> None:
    assert got.keys() == want.keys()
    for key, value in want.items():
        if key in ("mpc_solve_time", "physics_time", "tick_time"):
            continue  # wall clocks
        if isinstance(value, np.ndarray):
            assert np.array_equal(got[key], value), key
        else:
            assert got[key] == value or (value != value and got[key] != got[key]), key


def _run_alike(one_call, per_period, steps: int, rng) -> int:
    """Step both envs with the same actions; assert the same results to the bit; return the steps run."""
    for k in range(steps):
        action = rng.uniform(-1.0, 1.0, 8)
        got, want = one_call.step(action), per_period.step(action)
        assert np.array_equal(got[0], want[0]), k
        assert got[1:4] == want[1:4], k
        _assert_same_info(got[4], want[4])
        if want[2] or want[3]:
            return k + 1
    return steps


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"controller": "footsteps", "map_error": (-0.03, 0.015)},
        {"pushes": (BasePush(20.0, start=0.5, duration=0.1),), "sensor_noise": SensorNoise(seed=5)},
        {"control_period": 0.03},  # 30 ticks a step, MPC periods of 20: periods start inside steps too
    ],
    ids=["linear", "footsteps", "push-noise", "periods-inside-steps"],
)
def test_the_one_call_step_gives_the_per_period_episode_and_logs_the_same_regions(kwargs):
    steps = 300  # 6 s: onto the stones (the field starts 1.2 m ahead)
    one_call, per_period = _env(False, **kwargs), _env(True, **kwargs)
    try:
        a, _ = one_call.reset(seed=4)
        b, _ = per_period.reset(seed=4)
        assert np.array_equal(a, b)
        ran = _run_alike(one_call, per_period, steps, np.random.default_rng(1))
        assert ran > 60
        logged = _logged_regions(per_period)
        assert len(logged) >= ran  # a period per step at least: the map was used throughout
        assert any(k > 0 for _, k in logged) == ("control_period" in kwargs)
        assert any(len(regions) > 2 for regions in logged.values())  # stones in the window, not just ground
        _assert_same_regions(_logged_regions(one_call), logged)
        assert not any(regions.flags.writeable for regions in _logged_regions(one_call).values())
        u, ref = one_call.unwrapped, per_period.unwrapped
        assert np.array_equal(u.stack.held_foothold_regions, ref.stack.held_foothold_regions)
        assert np.array_equal(np.array(u.stack.core.foothold_regions()), np.array(ref.stack.core.foothold_regions()))
    finally:
        one_call.close()
        per_period.close()


def test_only_the_built_in_map_makes_the_step_one_native_call():
    one_call, per_period = _env(False).unwrapped, _env(True).unwrapped
    for env in (one_call, per_period):
        env.reset(seed=0)
    pending = one_call.begin_step(np.zeros(8))
    assert pending.ticks.one_call and one_call.pool_task(pending) is not None
    one_call.end_step(pending, one_call.run_ticks(pending))
    pending = per_period.begin_step(np.zeros(8))
    assert not pending.ticks.one_call and per_period.pool_task(pending) is None
    per_period.end_step(pending, per_period.run_ticks(pending))
    # The source replaced by a user's: the plant hands no regions any more, Python sets them.
    one_call.foothold_source = PerPeriodMap(one_call.map_error)
    pending = one_call.begin_step(np.zeros(8))
    assert not pending.ticks.one_call and one_call.pool_task(pending) is None
    one_call.end_step(pending, one_call.run_ticks(pending))
    per_period.step(np.zeros(8))
    assert one_call.stack.held_foothold_regions is not None
    assert np.array_equal(one_call.stack.held_foothold_regions, per_period.stack.held_foothold_regions)


def test_a_mid_episode_copy_of_the_one_call_env_continues_as_the_original_and_the_per_period_env():
    one_call, per_period = _env(False), _env(True)
    rng = np.random.default_rng(2)
    one_call.reset(seed=1)
    per_period.reset(seed=1)
    _run_alike(one_call, per_period, 40, rng)
    clones = [pickle.loads(pickle.dumps(one_call.unwrapped)), copy.deepcopy(one_call.unwrapped)]
    for step in range(40):
        action = rng.uniform(-1.0, 1.0, 8)
        want = per_period.step(action)
        got = one_call.step(action)
        assert np.array_equal(got[0], want[0]) and got[1] == want[1], step
        for clone in clones:
            again = clone.step(action)
            assert np.array_equal(again[0], want[0]) and again[1:4] == want[1:4], step
    for clone in clones:
        _assert_same_regions(clone._stack_log._regions, _logged_regions(per_period))


@pytest.mark.parametrize("threads", [1, 2])
def test_mapped_envs_of_the_vector_env_run_on_its_pool_as_single_envs(threads):
    from solo_gym.vector import NativeVectorEnv

    common = dict(
        controller="linear",
        command=walk_command(1.0),
        episode_duration=1.0,
        field=STONES,
        foothold_map=True,
        map_error=(0.02, -0.01),
        visual_meshes=False,
        lean_info=True,
        observation="footstep",
    )
    per_env = [{}, {"pushes": (BasePush(25.0, start=0.2),)}, {"map_error": (0.0, 0.01)}, {}]
    vec = NativeVectorEnv(4, threads=threads, env_kwargs=per_env, **common)
    singles = [gym.make(ENV_ID, backend="native", **{**common, **kw}) for kw in per_env]
    for env in singles:  # the reference: the regions set from Python before every period
        env.unwrapped.foothold_source = PerPeriodMap(env.unwrapped.map_error)
    try:
        obs, _ = vec.reset(seed=7)
        assert np.array_equal(obs, np.stack([env.reset(seed=7 + i)[0] for i, env in enumerate(singles)]))
        tasks = []
        assert step_alike(vec, singles, 60, np.random.default_rng(0)) >= 4
        for env, single in zip(vec.envs, singles, strict=True):
            _assert_same_regions(env._stack_log._regions, _logged_regions(single))
            pending = env.begin_step(np.zeros(8))
            tasks.append(env.pool_task(pending))
            env.end_step(pending, env.run_ticks(pending))
        assert all(task is not None for task in tasks)  # their steps are the pool's
    finally:
        vec.close()
        for env in singles:
            env.close()


def test_a_field_given_at_a_reset_is_the_map_the_plant_hands_from_then_on():
    # The ground changes in place at a reset (Physics.set_world): the plant takes the new map.
    other = Terrain("stones", seed=8).layout()
    one_call, per_period = _env(False), _env(True)
    try:
        for env in (one_call, per_period):
            env.reset(seed=0)
            for _ in range(5):
                env.step(np.zeros(8))
            env.reset(seed=5, options={"field": other})
            assert env.unwrapped.physics.field == other
        _run_alike(one_call, per_period, 150, np.random.default_rng(3))
        logged = _logged_regions(per_period)
        assert any(len(regions) > 2 for regions in logged.values())
        _assert_same_regions(_logged_regions(one_call), logged)
    finally:
        one_call.close()
        per_period.close()
