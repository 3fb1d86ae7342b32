"""Benchmark: wall time of measured episodes (what compare, sweep and evaluation run), two paths, one run.

For each variant, the paper's scenario 1 with Solo-12's sensors (11 s simulated) is run as
:func:`solo_gym.rollout.run_episode` runs it — the env's tick statistics and sensor noise taken
by the native plant in C++ — and with a pass-through ``measurement_hook``, which sends every
1 kHz tick through Python (how episodes were measured before the plant took the statistics).
Both give the same metrics (checked); rounds alternate the two paths and the fastest round of
each is kept. Prints the real-time factor of each path and their ratio.

``--json`` prints the figures as one JSON object on stdout (the table goes to stderr): per
variant the two real-time factors, their ratio and each path's metrics.

Usage: python scripts/bench_episodes.py [--variants linear,nonlinear,footsteps] [--repeats 2] [--duration 11] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import numpy as np

from solo_gym.episodes import scenario_cases
from solo_gym.rollout import EpisodeLogger, _episode_metrics, make_env


def _pass_through(physics, measurement):
    return measurement


def run(spec, variant: str, per_tick: bool) -> tuple[float, dict]:
    """Run ``spec`` as run_episode does (``per_tick``: through a pass-through hook); return (wall s, metrics)."""
    logger = EpisodeLogger()
    hook = _pass_through if per_tick else None
    env = make_env(spec, variant, tick_stats=True, measurement_hook=hook)
    physics = env.unwrapped.physics
    start = time.perf_counter()
    env.reset(seed=spec.seed)
    action = np.zeros(env.action_space.shape, dtype=np.float32)
    while True:
        *_, terminated, truncated, info = env.step(action)
        logger.end_step(physics, info)
        if terminated or truncated:
            break
    wall = time.perf_counter() - start
    env.close()
    return wall, _episode_metrics(spec, logger.series(), info["termination"], info, logger)


def _same(a: dict, b: dict) -> bool:
    for name, value in a.items():
        other = b[name]
        if isinstance(value, float) and isinstance(other, float):
            if not math.isclose(value, other, rel_tol=1e-9, abs_tol=1e-12):
                return False
        elif value != other:
            return False
    return True


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variants", default="linear,nonlinear,footsteps")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--duration", type=float, default=11.0)
    parser.add_argument("--json", action="store_true", help="print the figures as one JSON object on stdout")
    args = parser.parse_args()
    table = sys.stderr if args.json else sys.stdout  # --json: the table on stderr, the figures on stdout
    figures = {}
    (case,) = scenario_cases("straight", seed=0, duration=args.duration)
    spec = case.spec
    print(
        f"scenario 1 with Solo-12 sensors, {spec.duration:g} s simulated, fastest of {args.repeats} round(s)",
        file=table,
    )
    print(
        f"{'variant':<10} {'native plant (RTF)':>19} {'per-tick hook (RTF)':>20} {'ratio':>6}  same metrics", file=table
    )
    for variant in args.variants.split(","):
        best = {False: math.inf, True: math.inf}
        metrics = {}
        for _ in range(args.repeats):
            for per_tick in (False, True):
                wall, metrics[per_tick] = run(spec, variant, per_tick)
                best[per_tick] = min(best[per_tick], wall)
        fast, slow = spec.duration / best[False], spec.duration / best[True]
        same = _same(metrics[False], metrics[True])
        print(f"{variant:<10} {fast:>19.2f} {slow:>20.2f} {fast / slow:>6.2f}  {same}", file=table)
        figures[variant] = {
            "native_plant_rtf": fast,
            "per_tick_hook_rtf": slow,
            "ratio": fast / slow,
            "metrics": {"native_plant": metrics[False], "per_tick_hook": metrics[True]},
        }
    if args.json:
        print(json.dumps(figures))


if __name__ == "__main__":
    main()
