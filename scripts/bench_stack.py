"""Benchmark the whole stack on both backends: per-block tick times, MPC solve times, real-time factor.

    python scripts/bench_stack.py [--variants linear,nonlinear,footsteps] [--duration 11] [--backends python,native]
                                  [--rl] [--rl-steps 300]

Runs the paper's "straight" scenario once per variant and backend (estimator in the loop, zero
action) pinned to one core, and, in the same run, bare ``mj_step`` of the same model as the
reference. Besides ``python`` and ``native``, ``--backends`` takes ``native-noise`` (the native
backend with :data:`NOISE` on the sensors) and ``native-pympc`` (the native stack with the Python
MPC of the linear variant, :class:`controllers.mpc.linear.LinearMPC`, instead of its native solve). Tick blocks are those of the last tick of each env step (not an MPC tick); "env tick"
is the wall clock of an env step per tick minus the MPC solve, i.e. the whole per-tick path (stack,
sensors, PD, MuJoCo and the Python around them). Figures are medians / percentiles of wall-clock
times on this machine: compare ratios from one run, not absolutes.

``--rl`` adds the RL view first (before pinning): env steps/s of one env and of an
``AsyncVectorEnv`` of one env per core, per backend (linear variant, random footstep residuals).
"""

from __future__ import annotations

import argparse
import functools
import os
import time

import gymnasium as gym
import mujoco
import numpy as np

import solo_gym  # noqa: F401
from controllers import native
from solo_gym.model import Physics, standing_qpos
from solo_gym.perturbations import SensorNoise

BLOCKS = ("estimator", "planner_swing", "mpc", "ik", "qp", "total")
# Sensor noise of the native-noise column: every reading perturbed (the attitude included).
NOISE = SensorNoise(imu_orientation=0.005, gyro=0.02, accelerometer=0.1, encoder_pos=1e-3, encoder_vel=0.05, seed=0)
# What each --backends name runs: the stack's backend, sensor noise, the Python linear MPC.
SETUPS = {
    "python": ("python", None, False),
    "native": ("native", None, False),
    "native-noise": ("native", NOISE, False),
    "native-pympc": ("native", None, True),
}


def pin_to_one_core() -> int | None:
    """Run on the first core this process may use (Linux); return it, or None where unsupported."""
    if not hasattr(os, "sched_setaffinity"):
        return None
    core = min(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {core})
    return core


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


def run_variant(variant: str, setup: str, duration: float) -> dict:
    backend, noise, python_mpc = SETUPS[setup]
    env = gym.make(
        "solo_gym/Solo12-v0",
        controller=variant,
        command="straight",
        timing=True,
        episode_duration=duration,
        backend=backend,
        sensor_noise=noise,
    )
    if python_mpc and variant == "linear":
        from controllers.mpc.linear import LinearMPC

        stack = env.unwrapped.stack
        stack.mpc = LinearMPC(stack.config.mpc, stack.mpc.mass, stack.mpc.inertia_body)
    env.reset(seed=0)
    ticks_per_step = env.unwrapped.ticks_per_step
    ticks = {b: [] for b in BLOCKS}
    solves, iterations, env_tick = [], [], []
    start = time.perf_counter()
    while True:
        step_start = time.perf_counter()
        _, _, terminated, truncated, info = env.step(np.zeros(8))
        step_wall = time.perf_counter() - step_start
        for b in BLOCKS:
            ticks[b].append(info["tick_time"][b])  # the last tick of the step (not an MPC tick)
        solves.append(info["mpc_solve_time"])
        iterations.append(info["mpc_iterations"])
        env_tick.append((step_wall - info["mpc_solve_time"]) / ticks_per_step)
        if terminated or truncated:
            break
    wall = time.perf_counter() - start
    env.close()
    return {
        "sim_time": info["time"],
        "wall": wall,
        "termination": info["termination"],
        "ticks": {b: np.array(v) for b, v in ticks.items()},
        "env_tick": np.array(env_tick),
        "solve": np.array(solves),
        "iterations": np.array(iterations),
    }


def rl_steps_per_second(backend: str, n_envs: int, steps: int, variant: str = "linear") -> float:
    """Env steps/s (summed over envs) of random-residual episodes: one env, or a vector env of n_envs."""
    make = functools.partial(
        gym.make, "solo_gym/Solo12-v0", controller=variant, command="random", backend=backend, episode_duration=60.0
    )
    rng = np.random.default_rng(0)
    if n_envs == 1:
        env = make()
        env.reset(seed=0)
        start = time.perf_counter()
        for _ in range(steps):
            _, _, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 8))
            if terminated or truncated:
                env.reset()
        rate = steps / (time.perf_counter() - start)
    else:
        env = gym.vector.AsyncVectorEnv([make] * n_envs)
        env.reset(seed=0)
        start = time.perf_counter()
        for _ in range(steps):
            env.step(rng.uniform(-1, 1, (n_envs, 8)))  # finished episodes reset themselves
        rate = n_envs * steps / (time.perf_counter() - start)
    env.close()
    return rate


def _row(name: str, results: dict[str, dict], values, unit: float, fmt: str = "{:>9.1f}{:>9.1f}") -> str:
    cells = []
    for r in results.values():
        v = np.asarray(values(r)) * unit
        cells.append(fmt.format(np.median(v), np.percentile(v, 99)))
    return f"  {name:<16}" + "".join(f"  {c}" for c in cells)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--variants", default="linear,nonlinear,footsteps")
    parser.add_argument("--backends", default="python,native" if native.AVAILABLE else "python")
    parser.add_argument("--duration", type=float, default=11.0, help="seconds of the straight scenario")
    parser.add_argument("--rl", action="store_true", help="also the RL view: env steps/s, one env and a vector env")
    parser.add_argument("--rl-steps", type=int, default=300, help="env steps per RL measurement")
    args = parser.parse_args()
    backends = args.backends.split(",")
    unknown = [b for b in backends if b not in SETUPS]
    if unknown:
        parser.error(f"unknown --backends {unknown}; valid: {', '.join(SETUPS)}")
    if args.rl:
        n_cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
        print(f"RL view (linear, random residuals), env steps/s; vector env: {n_cores} envs on {n_cores} cores")
        for backend in dict.fromkeys(SETUPS[b][0] for b in backends):
            one = rl_steps_per_second(backend, 1, args.rl_steps)
            vec = rl_steps_per_second(backend, n_cores, args.rl_steps)
            print(f"  {backend:<8} one env {one:8.0f}   AsyncVectorEnv({n_cores}) {vec:8.0f}")
    core = pin_to_one_core()
    bare = bare_step_time()
    print(f"one core: {core if core is not None else 'not pinned'}; bare mj_step: {bare * 1e6:.1f} us median")
    if not native.AVAILABLE:
        print(f"native backend not available: {native.IMPORT_ERROR}")
    for variant in args.variants.split(","):
        results = {b: run_variant(variant, b, args.duration) for b in backends}
        first = next(iter(results.values()))
        print(f"\n== {variant}: {first['sim_time']:.1f} s simulated")
        print(f"  {'':<16}" + "".join(f"  {b:>18}" for b in backends))
        print(f"  {'tick block (us)':<16}" + "".join(f"  {'median':>9}{'p99':>9}" for _ in backends))
        for b in BLOCKS:
            print(_row(b, results, lambda r, b=b: r["ticks"][b], 1e6))
        print(_row("env tick", results, lambda r: r["env_tick"], 1e6))
        print(_row("env - mj_step", results, lambda r: r["env_tick"] - bare, 1e6))
        print(_row("MPC solve (ms)", results, lambda r: r["solve"], 1e3, "{:>9.2f}{:>9.2f}"))
        print(
            f"  {'real-time factor':<16}"
            + "".join(f"  {r['sim_time'] / r['wall']:>18.2f}" for r in results.values())
            + "   ("
            + ", ".join(f"{b}: {r['termination']}" for b, r in results.items())
            + ")"
        )


if __name__ == "__main__":
    main()
