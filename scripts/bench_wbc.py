"""Benchmark WholeBodyController.compute: wall clock per call, split into IK and QP blocks.

A synthetic trot at 0.5 m/s (period 0.48 s, FL+HR then FR+HL): stance feet targets slide
backward in h, swing feet follow a cosine step with a 5 cm bump, the base attitude and
velocity wobble, the MPC forces share the weight between the stance feet. Reported per call:
median and 99th percentile in microseconds of the whole call, of the IK block (pinocchio
terms + IK) and of the QP block (compensation + QP + torques), and how often OSQP ran.

    python scripts/bench_wbc.py [--ticks 20000] [--osqp-every-tick] [--no-compensation]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from controllers.config import CONTROL_TICK, GRAVITY, N_LEGS, WBCConfig
from controllers.robot import RobotModel
from controllers.wbc import WBCSolverSettings, WholeBodyController

TICK = CONTROL_TICK  # seconds
HALF_PERIOD = 0.24  # seconds of stance (= swing) per foot in the trot
V_REF = np.array([0.5, 0.0, 0.0])  # vx m/s, vy m/s, wz rad/s in h
STEP_HEIGHT = 0.05  # metres
TROT_PAIRS = (np.array([True, False, False, True]), np.array([False, True, True, False]))


def trot_inputs(robot: RobotModel, n_ticks: int, rng: np.random.Generator) -> list[tuple]:
    """Return the compute() arguments of n_ticks ticks of the synthetic trot."""
    nominal = robot.foot_pos_base_init
    half_stride = 0.5 * V_REF[0] * HALF_PERIOD  # metres
    ticks_per_half = int(round(HALF_PERIOD / TICK))
    weight = robot.mass * GRAVITY
    inputs = []
    for k in range(n_ticks):
        phase_index, tick_in_half = divmod(k, ticks_per_half)
        s = (tick_in_half + 1) / ticks_per_half  # 0..1 within the half period
        contacts = TROT_PAIRS[phase_index % 2]
        pos, vel, acc = nominal.copy(), np.zeros((N_LEGS, 3)), np.zeros((N_LEGS, 3))
        # Stance: still on the ground, the target slides backward in h as the base advances.
        pos[contacts, 0] += half_stride * (1.0 - 2.0 * s)
        # Swing: cosine step from -half_stride to +half_stride with a sin² bump.
        swing = ~contacts
        omega = np.pi / HALF_PERIOD
        pos[swing, 0] += -half_stride * np.cos(np.pi * s)
        vel[swing, 0] = half_stride * omega * np.sin(np.pi * s)
        acc[swing, 0] = half_stride * omega**2 * np.cos(np.pi * s)
        pos[swing, 2] += STEP_HEIGHT * np.sin(np.pi * s) ** 2
        vel[swing, 2] = STEP_HEIGHT * omega * np.sin(2.0 * np.pi * s)
        acc[swing, 2] = 2.0 * STEP_HEIGHT * omega**2 * np.cos(2.0 * np.pi * s)
        t = k * TICK
        rpy = np.array([0.02 * np.sin(2 * np.pi * 2.1 * t), 0.03 * np.sin(2 * np.pi * 1.3 * t), 0.0])
        linvel_b = V_REF + 0.05 * rng.standard_normal(3)
        angvel_b = 0.1 * rng.standard_normal(3)
        f_mpc = np.zeros((N_LEGS, 3))
        f_mpc[contacts, 2] = weight / contacts.sum() + rng.normal(0.0, 1.0, contacts.sum())
        f_mpc[contacts, 0] = rng.normal(0.0, 0.5, contacts.sum())
        inputs.append((rpy, linvel_b, angvel_b, contacts, pos, vel, acc, V_REF, f_mpc.ravel()))
    return inputs


def _stats(samples_s: np.ndarray) -> dict[str, float]:
    us = 1e6 * np.asarray(samples_s)
    return {
        "median_us": float(np.median(us)),
        "p99_us": float(np.percentile(us, 99)),
        "max_us": float(us.max()),
    }


def main(argv: list[str] | None = None) -> dict[str, dict[str, float]]:
    """Run the benchmark, print a table and return {block: {median_us, p99_us, max_us}}."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=20000, help="timed compute() calls")
    parser.add_argument("--warmup", type=int, default=500, help="untimed calls first")
    parser.add_argument("--osqp-every-tick", action="store_true", help="disable the closed-form path")
    parser.add_argument("--no-compensation", action="store_true", help="f_comp = 0 (eq. 9 off)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    robot = RobotModel.load()
    config = WBCConfig(compensation=not args.no_compensation)
    solver = WBCSolverSettings(closed_form_when_inactive=not args.osqp_every_tick)
    wbc = WholeBodyController(robot, config, solver)
    rng = np.random.default_rng(args.seed)
    inputs = trot_inputs(robot, args.warmup + args.ticks, rng)

    total, ik, qp, iterations = [], [], [], []
    failures = 0
    for k, tick_args in enumerate(inputs):
        start = time.perf_counter()
        out = wbc.compute(*tick_args)
        elapsed = time.perf_counter() - start
        if k < args.warmup:
            continue
        total.append(elapsed)
        ik.append(out.ik_time)
        qp.append(out.qp_time)
        iterations.append(out.qp_iterations)
        failures += not out.qp_success

    results = {"total": _stats(total), "ik": _stats(ik), "qp": _stats(qp)}
    iterations = np.asarray(iterations)
    print(
        f"WBC compute() over {args.ticks} ticks (compensation={config.compensation}, "
        f"closed form when inactive={solver.closed_form_when_inactive})"
    )
    print(f"{'block':<8}{'median µs':>12}{'p99 µs':>10}{'max µs':>10}")
    for name, r in results.items():
        print(f"{name:<8}{r['median_us']:>12.1f}{r['p99_us']:>10.1f}{r['max_us']:>10.1f}")
    osqp_ticks = iterations > 0
    print(
        f"OSQP ran on {osqp_ticks.mean():.1%} of ticks"
        + (f" (median {np.median(iterations[osqp_ticks]):.0f} iterations)" if osqp_ticks.any() else "")
        + f"; QP failures: {failures}"
    )
    return results


if __name__ == "__main__":
    main()
