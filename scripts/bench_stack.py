"""Benchmark the whole stack: per-block tick times, MPC solve times and real-time factor.

    python scripts/bench_stack.py [--variants linear,nonlinear,footsteps] [--duration 11]

Runs the paper's "straight" scenario once per variant (estimator in the loop, zero action)
and, in the same run, bare ``mj_step`` of the same model as the reference. Figures are
medians / percentiles of wall-clock times on this machine: compare ratios, not absolutes.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import mujoco
import numpy as np

import solo_gym  # noqa: F401
from solo_gym.model import Physics, standing_qpos

BLOCKS = ("estimator", "planner_swing", "mpc", "ik", "qp", "total")


def bare_step_time(n: int = 5000) -> float:
    """Median seconds of one plain mj_step of the robot standing (batches of 100)."""
    physics = Physics.from_config()
    standing_qpos(physics=physics)
    times = []
    for _ in range(n // 100):
        start = time.perf_counter()
        mujoco.mj_step(physics.model, physics.data, 100)
        times.append((time.perf_counter() - start) / 100)
    return float(np.median(times))


def run_variant(variant: str, duration: float) -> dict:
    env = gym.make("solo_gym/Solo12-v0", controller=variant, command="straight", timing=True, episode_duration=duration)
    env.reset(seed=0)
    ticks = {b: [] for b in BLOCKS}
    solves, iterations, steps = [], [], 0
    start = time.perf_counter()
    while True:
        _, _, terminated, truncated, info = env.step(np.zeros(8))
        steps += 1
        for b in BLOCKS:
            ticks[b].append(info["tick_time"][b])  # the last tick of the step (not an MPC tick)
        solves.append(info["mpc_solve_time"])
        iterations.append(info["mpc_iterations"])
        if terminated or truncated:
            break
    wall = time.perf_counter() - start
    return {
        "sim_time": info["time"],
        "wall": wall,
        "termination": info["termination"],
        "ticks": {b: np.array(v) for b, v in ticks.items()},
        "solve": np.array(solves),
        "iterations": np.array(iterations),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--variants", default="linear,nonlinear,footsteps")
    parser.add_argument("--duration", type=float, default=11.0, help="seconds of the straight scenario")
    args = parser.parse_args()
    bare = bare_step_time()
    print(f"bare mj_step: {bare * 1e6:.1f} us median")
    for variant in args.variants.split(","):
        r = run_variant(variant, args.duration)
        rtf = r["sim_time"] / r["wall"]
        print(
            f"\n== {variant}: {r['sim_time']:.1f} s simulated in {r['wall']:.1f} s -> real-time factor {rtf:.2f}"
            f" ({r['termination']})"
        )
        print("  tick block      median us    p99 us")
        for b in BLOCKS:
            v = r["ticks"][b] * 1e6
            print(f"  {b:<14}{np.median(v):>10.1f}{np.percentile(v, 99):>10.1f}")
        total = np.median(r["ticks"]["total"])
        print(f"  tick / bare mj_step: {total / bare:.1f}x")
        s = r["solve"] * 1e3
        print(
            f"  MPC solve ms: median {np.median(s):.2f}  p95 {np.percentile(s, 95):.2f}  max {s.max():.2f};"
            f" iterations median {np.median(r['iterations']):.0f} max {r['iterations'].max()}"
        )


if __name__ == "__main__":
    main()
