"""Benchmark: env steps/s of solo_gym/Solo12-v0 (no controller) against bare mj_step, in one run.

One env step = one 0.02 s control period = 20 physics steps of 1 ms with the motor PD.
Also measured, for the record: the same period with the PD computed in a Python loop
(numpy torque, write ctrl, mj_step, 20 times), the alternative the env does not use.

Usage: python scripts/bench_env.py [--steps N] [--repeats R]
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import mujoco
import numpy as np

import solo_gym
from controllers.config import q_init_joints
from solo_gym.model import QPOS_JOINTS, QVEL_JOINTS, Physics, standing_qpos


def best_of(repeats: int, fn) -> float:
    """Return the smallest wall time (s) of ``repeats`` calls of fn()."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def bench_bare_mj_step(n_env_steps: int, repeats: int, actions: np.ndarray) -> tuple[float, float]:
    """Return seconds per physics step of bare mj_step under the env's own actions and PD.

    The same model, start state and action sequence as the env measurement (so the same
    motion and contacts), with ctrl written directly: one mj_step call per physics step, and
    one mj_step(nstep=20) call per control period.
    """
    physics = Physics.from_config()
    standing_qpos(physics=physics)
    kp = 6.0
    physics.set_gains(kp, 0.3)
    model, data = physics.model, physics.data
    state = physics.get_state()
    ctrls = kp * (q_init_joints() + 0.5 * actions)  # ctrl = kp q_des: the affine-actuator PD
    episode = 550  # env steps per episode: resets at the same points as the env

    def single() -> None:
        physics.restore_state(state)
        for k in range(n_env_steps):
            if k % episode == 0:
                physics.restore_state(state)
            data.ctrl[:] = ctrls[k % len(ctrls)]
            for _ in range(20):
                mujoco.mj_step(model, data)

    def batched() -> None:
        for k in range(n_env_steps):
            if k % episode == 0:
                physics.restore_state(state)
            data.ctrl[:] = ctrls[k % len(ctrls)]
            mujoco.mj_step(model, data, 20)

    n_physics = 20 * n_env_steps
    return best_of(repeats, single) / n_physics, best_of(repeats, batched) / n_physics


def bench_python_pd(n_env_steps: int, repeats: int, actions: np.ndarray) -> float:
    """Return seconds per control period with the PD in a Python loop (plain torque motors)."""
    physics = Physics.from_config()
    standing_qpos(physics=physics)
    physics.set_gains(0.0, 0.0)  # the actuators become plain motors: force = ctrl, clamped ±2.7
    model, data = physics.model, physics.data
    kp, kd, limit = 6.0, 0.3, physics.torque_limit
    q_init = q_init_joints()
    state = physics.get_state()

    def run() -> None:
        physics.restore_state(state)
        for k in range(n_env_steps):
            q_des = q_init + 0.5 * actions[k % len(actions)]
            for _ in range(20):
                tau = kp * (q_des - data.qpos[QPOS_JOINTS]) - kd * data.qvel[QVEL_JOINTS]
                data.ctrl[:] = np.clip(tau, -limit, limit)
                mujoco.mj_step(model, data)

    return best_of(repeats, run) / n_env_steps


def bench_env(env: gym.Env, n_env_steps: int, repeats: int, actions: np.ndarray) -> float:
    """Return seconds per env step (resets on episode end, not timed separately)."""

    def run() -> None:
        env.reset(seed=0)
        for k in range(n_env_steps):
            _, _, terminated, truncated, _ = env.step(actions[k % len(actions)])
            if terminated or truncated:
                env.reset()

    return best_of(repeats, run) / n_env_steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000, help="env steps per measurement (default 3000)")
    parser.add_argument("--repeats", type=int, default=3, help="measurements, the best is kept (default 3)")
    args = parser.parse_args()

    rng = np.random.default_rng(0)
    # Small random offsets: the robot stays up and its feet keep touching the floor.
    actions = rng.uniform(-0.2, 0.2, (256, 12)).astype(np.float32)
    bare_single, bare_batched = bench_bare_mj_step(args.steps, args.repeats, actions)
    wrapped = gym.make(solo_gym.ENV_ID)
    env_wrapped = bench_env(wrapped, args.steps, args.repeats, actions)
    env_raw = bench_env(wrapped.unwrapped, args.steps, args.repeats, actions)
    python_pd = bench_python_pd(args.steps, args.repeats, actions)

    period_bare = 20 * bare_single
    rows = [
        ("bare mj_step, 1 call per physics step", bare_single, "us/physics step"),
        ("bare mj_step, nstep=20 per call", bare_batched, "us/physics step"),
        ("20 bare mj_steps = one control period", period_bare, "periods/s"),
        ("env step via gym.make (wrappers)", env_wrapped, "steps/s"),
        ("env step, unwrapped", env_raw, "steps/s"),
        ("control period with a Python-loop PD", python_pd, "periods/s"),
    ]
    for label, seconds, unit in rows:
        rate = "" if unit.startswith("us") else f" = {1 / seconds:7.0f} {unit}"
        print(f"{label:<40} {seconds * 1e6:8.2f} us{rate}")
    ratio, ratio_raw = env_wrapped / period_bare, env_raw / period_bare
    print(f"{'ratio env step / 20 bare mj_steps':<40} {ratio:8.2f} (unwrapped {ratio_raw:.2f})")
    print(f"{'real-time factor of the env':<40} {0.02 / env_wrapped:8.0f}x")


if __name__ == "__main__":
    main()
