"""The env's tick statistics (torque peak, foot slip): the native plant's equal the Python reference.

An env step's ticks run in native calls (the plant takes the statistics in C++) or one by one
(a ``measurement_hook`` forces that path; the env's Python :class:`TickStats` takes them). Both
paths run the same native stack on the same physics, so the statistics must agree to rounding.
"""

from __future__ import annotations

import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest
from native_support import require_native_or_skip  # tests/native_support.py

import solo_gym  # noqa: F401  (registers the env)
from solo_gym.episodes import EpisodeSpec, Push, Terrain
from solo_gym.rollout import env_options

require_native_or_skip()

# Rough ground and a push: feet slip, land late and early, so every statistic is exercised.
SPEC = EpisodeSpec(
    seed=2,
    command="walk",
    duration=2.5,
    friction=0.5,
    terrain=Terrain("bumpy", seed=2, amplitude=0.03, friction_spread=0.5),
    pushes=(Push(30.0, direction=120.0, phase=3, cycle=2),),
)


def _identity(physics, m):
    return m


def stats_trace(**kwargs) -> list[dict]:
    env = gym.make(
        "solo_gym/Solo12-v0", controller="footsteps", backend="native", tick_stats=True, **env_options(SPEC), **kwargs
    )
    env.reset(seed=SPEC.seed)
    trace = []
    for _ in range(int(SPEC.duration / 0.02)):
        *_, terminated, truncated, info = env.step(np.zeros(8))
        trace.append(info["tick_stats"])
        if terminated or truncated:
            break
    env.close()
    return trace


def test_native_tick_stats_equal_the_python_reference():
    native = stats_trace()
    python = stats_trace(measurement_hook=_identity)
    assert len(native) == len(python) > 100
    for k, (a, b) in enumerate(zip(native, python, strict=True)):
        assert a["slip_count"] == b["slip_count"], k
        for name in ("torque_peak", "slip_max", "slip_sum"):
            assert a[name] == pytest.approx(b[name], rel=1e-12, abs=1e-15), (k, name)
    assert sum(s["slip_count"] for s in native) > 200  # settled feet counted
    assert max(s["slip_max"] for s in native) > 0.05  # the push made feet slide
    assert max(s["torque_peak"] for s in native) > 1.0


def test_tick_stats_need_a_controller_and_travel_with_copies():
    with pytest.raises(ValueError, match="need a controller"):
        gym.make("solo_gym/Solo12-v0", tick_stats=True)
    env = gym.make("solo_gym/Solo12-v0", controller="linear", tick_stats=True, **env_options(SPEC))
    env.reset(seed=0)
    for _ in range(30):
        env.step(np.zeros(8))
    clones = [copy.deepcopy(env), pickle.loads(pickle.dumps(env))]
    want = env.step(np.zeros(8))[4]["tick_stats"]  # the foot contact counters travel too
    assert want["slip_count"] > 0
    for clone in clones:
        assert clone.step(np.zeros(8))[4]["tick_stats"] == want
    env.close()
