"""Benchmark: env steps/s of solo_gym/Solo12-v0 (no controller) against bare mj_step, in one run.

One env step = one 0.02 s control period = 20 physics steps of 1 ms with the motor PD.
"Bare" replays the same actions on the same model from the same start state (so the same
motion and contacts) with ctrl written directly and mj_step called in a loop, once per
physics step or once per period with nstep=20. Also measured, for the record: the period
with the PD computed in a Python loop (numpy torque, write ctrl, mj_step, 20 times), the
alternative the env does not use.

The measurements are interleaved and each keeps its fastest repeat, which filters out the
noise of other processes on a shared machine.

``--json`` prints the figures as one JSON object on stdout (the table goes to stderr), with
the end state of each run: the two bare loops replay the same computation (their states agree
exactly), and so do the env through its wrappers and unwrapped.

Usage: python scripts/bench_env.py [--steps N] [--repeats R] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable

import gymnasium as gym
import mujoco
import numpy as np

import solo_gym
from controllers.config import q_init_joints
from solo_gym.env_joint_targets import JOINT_TARGET_KD, JOINT_TARGET_KP
from solo_gym.model import QPOS_JOINTS, QVEL_JOINTS, Physics, standing_qpos

SUBSTEPS = 20  # physics steps per env step at the default 0.02 s / 1 ms
EPISODE = 550  # env steps per episode ("straight": 11 s): the bare loops reset there too
ACTION_SCALE = 0.5  # rad, the env's default


def standing_physics(kp: float, kd: float) -> tuple[Physics, np.ndarray]:
    """Return a Physics standing at q_init with gains (kp, kd), and its state for restarts."""
    physics = Physics.from_config()
    standing_qpos(physics=physics)
    physics.set_gains(kp, kd)
    return physics, physics.get_state()


def bare_loops(n_env_steps: int, actions: np.ndarray) -> tuple[Callable[[], np.ndarray], Callable[[], np.ndarray]]:
    """Return (one mj_step call per physics step, one mj_step(nstep=20) call per period) runs."""
    physics, state = standing_physics(JOINT_TARGET_KP, JOINT_TARGET_KD)
    model, data = physics.model, physics.data
    # The affine actuators are the PD: ctrl = kp q_des (v_des = 0, no feed-forward).
    ctrls = JOINT_TARGET_KP * (q_init_joints() + ACTION_SCALE * actions)

    def single() -> np.ndarray:
        for k in range(n_env_steps):
            if k % EPISODE == 0:
                physics.restore_state(state)
            data.ctrl[:] = ctrls[k % len(ctrls)]
            for _ in range(SUBSTEPS):
                mujoco.mj_step(model, data)
        return data.qpos.copy()

    def batched() -> np.ndarray:
        for k in range(n_env_steps):
            if k % EPISODE == 0:
                physics.restore_state(state)
            data.ctrl[:] = ctrls[k % len(ctrls)]
            mujoco.mj_step(model, data, SUBSTEPS)
        return data.qpos.copy()

    return single, batched


def python_pd_loop(n_env_steps: int, actions: np.ndarray) -> Callable[[], np.ndarray]:
    """Return a run with the PD computed in Python at every physics step (plain torque motors)."""
    physics, state = standing_physics(0.0, 0.0)  # zero bias: force = ctrl, clamped ±2.7 Nm
    model, data = physics.model, physics.data
    kp, kd, limit = JOINT_TARGET_KP, JOINT_TARGET_KD, physics.torque_limit
    q_init = q_init_joints()

    def run() -> np.ndarray:
        for k in range(n_env_steps):
            if k % EPISODE == 0:
                physics.restore_state(state)
            q_des = q_init + ACTION_SCALE * actions[k % len(actions)]
            for _ in range(SUBSTEPS):
                tau = kp * (q_des - data.qpos[QPOS_JOINTS]) - kd * data.qvel[QVEL_JOINTS]
                data.ctrl[:] = np.clip(tau, -limit, limit)
                mujoco.mj_step(model, data)
        return data.qpos.copy()

    return run


def env_loop(env: gym.Env, n_env_steps: int, actions: np.ndarray) -> Callable[[], np.ndarray]:
    """Return a run of env steps (resets at episode ends are included); it returns the last observation."""

    def run() -> np.ndarray:
        env.reset(seed=0)
        for k in range(n_env_steps):
            obs, _, terminated, truncated, _ = env.step(actions[k % len(actions)])
            if terminated or truncated:
                obs, _ = env.reset()
        return obs

    return run


def fastest(runs: dict[str, Callable[[], np.ndarray]], repeats: int) -> tuple[dict[str, float], dict[str, np.ndarray]]:
    """Return the fastest wall time (s) of each run over ``repeats`` interleaved rounds, and its last end state."""
    best = dict.fromkeys(runs, float("inf"))
    ends = {}
    for _ in range(repeats):
        for name, run in runs.items():
            start = time.perf_counter()
            ends[name] = run()
            best[name] = min(best[name], time.perf_counter() - start)
    return best, ends


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1100, help="env steps per measurement (default 1100)")
    parser.add_argument("--repeats", type=int, default=7, help="interleaved rounds, fastest kept (default 7)")
    parser.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    args = parser.parse_args()

    rng = np.random.default_rng(0)
    # Small random offsets: the robot stays up and its feet keep touching the floor.
    actions = rng.uniform(-0.2, 0.2, (256, 12)).astype(np.float32)
    wrapped = gym.make(solo_gym.ENV_ID)
    single, batched = bare_loops(args.steps, actions)
    runs = {
        "single": single,
        "batched": batched,
        "env": env_loop(wrapped, args.steps, actions),
        "unwrapped": env_loop(wrapped.unwrapped, args.steps, actions),
        "python_pd": python_pd_loop(args.steps, actions),
    }
    best, ends = fastest(runs, args.repeats)
    per_step = {name: seconds / args.steps for name, seconds in best.items()}

    bare_period = per_step["batched"]
    ratio, ratio_raw = per_step["env"] / bare_period, per_step["unwrapped"] / bare_period
    rows = [
        ("bare mj_step, 1 call per physics step", per_step["single"] / SUBSTEPS, None),
        ("bare mj_step, nstep=20 per call", per_step["batched"] / SUBSTEPS, None),
        ("20 bare mj_steps = one control period", bare_period, "periods/s"),
        ("env step via gym.make (wrappers)", per_step["env"], "steps/s"),
        ("env step, unwrapped", per_step["unwrapped"], "steps/s"),
        ("control period with a Python-loop PD", per_step["python_pd"], "periods/s"),
    ]
    table = sys.stderr if args.json else sys.stdout  # --json: the table on stderr, the figures on stdout
    for label, seconds, unit in rows:
        rate = f" = {1 / seconds:7.0f} {unit}" if unit else " per physics step"
        print(f"{label:<40} {seconds * 1e6:8.2f} us{rate}", file=table)
    print(f"{'ratio env step / 20 bare mj_steps':<40} {ratio:8.2f} (unwrapped {ratio_raw:.2f})", file=table)
    print(f"{'real-time factor of the env':<40} {0.02 / per_step['env']:8.0f}x", file=table)
    if args.json:
        figures = {
            "seconds_per_step": per_step,
            "ratio_env_to_bare_period": ratio,
            "ratio_unwrapped_to_bare_period": ratio_raw,
            "real_time_factor": 0.02 / per_step["env"],
            "end_state": {name: end.tolist() for name, end in ends.items()},  # qpos, or the env's observation
        }
        print(json.dumps(figures))


if __name__ == "__main__":
    main()
