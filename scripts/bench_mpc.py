"""Benchmark the linear OSQP MPC on a receding-horizon trot.

The loop runs on the MPC's own model: each solve's first predicted state, plus a little
Gaussian noise (a stand-in for estimation error and model mismatch), is the next solve's
initial state. Contacts roll one row of the trot per solve; stance feet stay where they
landed; future footholds follow a Raibert-style heuristic on the reference velocity. Every
problem is written in the horizontal frame of its solve instant (base xy at the origin),
as the stack does.

Usage: ``python scripts/bench_mpc.py [--solves 200] [--speed 0.5] [--preset paper fast]
[--accuracy] [--osqp KEY=VALUE ...]``. ``--osqp`` overrides OSQP settings on top of
``DEFAULT_OSQP_SETTINGS`` (e.g. ``--osqp scaling=10`` or ``--osqp check_dualgap=true``), to
time the choices documented there against the defaults.
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import sys
import time

import numpy as np
import osqp

from controllers.config import GaitConfig, MPCConfig, PlannerConfig
from controllers.mpc.base import STATE_DIM, X_ANGVEL, X_LINVEL, X_POS, MPCProblem
from controllers.mpc.linear import DEFAULT_OSQP_SETTINGS, LinearMPC
from controllers.robot import RobotModel

# A force regularisation of 0.03 instead of the paper's 5e-5 conditions the QP far better (fewer
# OSQP iterations for about the same tracking). It is measured here only as a comparison; the
# library default (and "paper") is MPCConfig(), the paper's weights.
FAST_FORCE_WEIGHT = 0.03
PRESETS = {
    "paper": MPCConfig,
    "fast": lambda: dataclasses.replace(MPCConfig(), force_weight=FAST_FORCE_WEIGHT),
}
LINVEL_NOISE = 0.01  # metres/second, standard deviation per solve
ANGVEL_NOISE = 0.02  # radians/second, standard deviation per solve


class TrotScenario:
    """Trot contact schedule and footholds for a forward velocity ``speed`` (m/s)."""

    def __init__(self, horizon: int, speed: float, height: float) -> None:
        gait = GaitConfig()
        self.pattern = np.array(gait.pattern, dtype=bool)  # (rows, 4)
        self.dt = gait.dt
        self.horizon = horizon
        self.speed = speed
        self.height = height  # CoM reference height above the ground, metres
        self.shoulders = np.array(PlannerConfig().shoulders_xy)  # (4, 2), base frame
        self.stance_rows = int(self.pattern[:, 0].sum())
        self.planted = np.full((4, 2), np.nan)  # world xy of the feet in stance

    def _phase_start(self, row: int, leg: int) -> int:
        """Return the first row of the stance phase in progress at ``row`` or of the next one."""
        col = self.pattern[:, leg]
        n = len(col)
        if col[row % n]:
            while col[(row - 1) % n]:
                row -= 1
        else:
            while not col[row % n]:
                row += 1
        return row

    def _raibert(self, base_xy: np.ndarray, rows_ahead: int, leg: int) -> np.ndarray:
        """Return the world xy of a touchdown ``rows_ahead`` rows from now."""
        ahead = np.array([self.speed * (rows_ahead + 0.5 * self.stance_rows) * self.dt, 0.0])
        return base_xy + self.shoulders[leg] + ahead

    def problem(self, step: int, x_world: np.ndarray) -> tuple[MPCProblem, np.ndarray]:
        """Return the problem of solve ``step`` from the world state, and the frame offset (3,)."""
        n = self.horizon
        rows = step + np.arange(n)
        contacts = self.pattern[rows % len(self.pattern)]
        base_xy = x_world[:2]
        for leg in range(4):
            if not contacts[0, leg]:
                self.planted[leg] = np.nan
            elif np.isnan(self.planted[leg, 0]):
                self.planted[leg] = self._raibert(base_xy, 0, leg)  # touches down now
        footholds = np.zeros((n, 4, 3))
        for leg in range(4):
            for k in range(n):
                in_first_stance = contacts[: k + 1, leg].all()
                if in_first_stance and not np.isnan(self.planted[leg, 0]):
                    footholds[k, leg, :2] = self.planted[leg]
                else:
                    start = self._phase_start(step + k, leg)
                    footholds[k, leg, :2] = self._raibert(base_xy, start - step, leg)
        x_ref = np.zeros((n, STATE_DIM))
        x_ref[:, 0] = x_world[0] + self.speed * self.dt * np.arange(1, n + 1)
        x_ref[:, 1] = x_world[1]
        x_ref[:, 2] = self.height
        x_ref[:, X_LINVEL.start] = self.speed
        offset = np.array([x_world[0], x_world[1], 0.0])
        x0 = x_world.copy()
        x0[X_POS] -= offset
        x_ref[:, X_POS] -= offset
        footholds -= offset
        return MPCProblem(x0=x0, x_ref=x_ref, contacts=contacts, footholds=footholds), offset


def run(
    config: MPCConfig,
    robot: RobotModel,
    solves: int,
    speed: float,
    noise: float,
    seed: int,
    accuracy: bool = False,
    solver_settings: dict | None = None,
) -> dict:
    """Run ``solves`` receding-horizon solves; return timing, iteration and tracking figures.

    With ``accuracy``, each problem is also solved to eps 1e-9 and the first-node forces (the
    ones the WBC applies) are compared with it.
    """
    rng = np.random.default_rng(seed)
    mpc = LinearMPC(config, robot.mass, robot.inertia_init, solver_settings=solver_settings)
    exact = None
    if accuracy:
        exact_config = dataclasses.replace(config, eps_abs=1e-9, eps_rel=1e-9, max_iter=200_000)
        exact = LinearMPC(exact_config, robot.mass, robot.inertia_init, solver_settings={"scaling": 10})
    net_errors, foot_errors = [], []
    height = PlannerConfig().h_ref
    scenario = TrotScenario(config.horizon, speed, height)
    x_world = np.zeros(STATE_DIM)
    x_world[2] = height  # start at rest
    times, iterations, vx = [], [], []
    failures = 0
    statuses: dict[str, int] = {}
    for step in range(solves):
        problem, offset = scenario.problem(step, x_world)
        sol = mpc.solve(problem)
        times.append(sol.solve_time)
        iterations.append(sol.iterations)
        statuses[sol.status] = statuses.get(sol.status, 0) + 1
        if exact is not None:
            ref = exact.solve(problem)
            f0, g0 = sol.forces[0].reshape(4, 3), ref.forces[0].reshape(4, 3)
            net_errors.append(np.abs(f0.sum(axis=0) - g0.sum(axis=0)).max())
            foot_errors.append(np.abs(f0 - g0).max())
        if not sol.success:
            failures += 1
            continue  # keep the state: the stack would keep the previous forces
        x_world = sol.states[0].copy()
        x_world[X_POS] += offset
        x_world[X_LINVEL] += noise * LINVEL_NOISE * rng.standard_normal(3)
        x_world[X_ANGVEL] += noise * ANGVEL_NOISE * rng.standard_normal(3)
        vx.append(x_world[X_LINVEL.start])
    warm_t = np.array(times[1:]) * 1e3  # the first solve is a cold start
    warm_it = np.array(iterations[1:])
    half = len(vx) // 2
    if net_errors:
        net, foot = np.array(net_errors), np.array(foot_errors)
        accuracy_figures = {
            "net_force_error_n": (float(np.median(net)), float(np.percentile(net, 95)), float(net.max())),
            "foot_force_error_n": (float(np.median(foot)), float(np.percentile(foot, 95)), float(foot.max())),
        }
    else:
        accuracy_figures = {}
    return {
        **accuracy_figures,
        "cold_ms": times[0] * 1e3,
        "cold_iter": iterations[0],
        "median_ms": float(np.median(warm_t)),
        "p95_ms": float(np.percentile(warm_t, 95)),
        "max_ms": float(warm_t.max()),
        "iter_median": float(np.median(warm_it)),
        "iter_p95": float(np.percentile(warm_it, 95)),
        "iter_max": int(warm_it.max()),
        "failures": failures,
        "statuses": statuses,
        "vx_mean_second_half": float(np.mean(vx[half:])) if vx else float("nan"),
        "vx_rms_error_second_half": float(np.sqrt(np.mean((np.array(vx[half:]) - speed) ** 2))) if vx else float("nan"),
    }


def _osqp_setting(item: str) -> tuple[str, bool | int | float]:
    """Parse KEY=VALUE into an OSQP setting: true/false, an integer or a float."""
    key, sep, text = item.partition("=")
    if not sep or not key:
        raise ValueError(f"--osqp expects KEY=VALUE, got {item!r}")
    if text.lower() in ("true", "false"):
        return key, text.lower() == "true"
    try:
        return key, int(text)
    except ValueError:
        pass
    try:
        return key, float(text)
    except ValueError:
        raise ValueError(f"--osqp {key}: expected true, false or a number, got {text!r}") from None


def main(argv: list[str] | None = None) -> dict[str, dict]:
    """Parse arguments, run the benchmark of each preset and print a summary."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--solves", type=int, default=200, help="receding-horizon solves per preset")
    parser.add_argument("--speed", type=float, default=0.5, help="forward velocity reference, m/s")
    parser.add_argument("--noise", type=float, default=1.0, help="scale of the state noise (0: none)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--accuracy",
        action="store_true",
        help="also solve every problem to eps 1e-9 and report the first-node force error (slow)",
    )
    parser.add_argument(
        "--preset",
        nargs="+",
        choices=sorted(PRESETS),
        default=["paper", "fast"],
        help="paper = MPCConfig() (the default); fast = force weight 0.03 (opt-in)",
    )
    parser.add_argument(
        "--osqp",
        nargs="+",
        default=[],
        metavar="KEY=VALUE",
        help="OSQP settings to override, e.g. scaling=10 polishing=true",
    )
    args = parser.parse_args(argv)
    if args.solves < 2:
        parser.error(f"--solves must be >= 2, got {args.solves}")
    try:
        overrides = dict(_osqp_setting(item) for item in args.osqp)
    except ValueError as err:
        parser.error(str(err))

    robot = RobotModel.load()
    print(
        f"linear OSQP MPC, {args.solves} solves, trot at {args.speed} m/s; "
        f"osqp {osqp.__version__}, {platform.platform()}"
    )
    print(f"OSQP settings: {dict(DEFAULT_OSQP_SETTINGS)}" + (f", overridden: {overrides}" if overrides else ""))
    results = {}
    for name in args.preset:
        config = PRESETS[name]()
        start = time.perf_counter()
        res = run(config, robot, args.solves, args.speed, args.noise, args.seed, args.accuracy, overrides)
        wall = time.perf_counter() - start
        results[name] = res
        print(
            f"[{name}] force_weight={config.force_weight:g}  "
            f"solve ms: median {res['median_ms']:.3f}  p95 {res['p95_ms']:.3f}  max {res['max_ms']:.3f}  "
            f"(cold first solve {res['cold_ms']:.2f} ms, {res['cold_iter']} it)\n"
            f"         iterations: median {res['iter_median']:.0f}  p95 {res['iter_p95']:.0f}  "
            f"max {res['iter_max']}  failures {res['failures']}  statuses {res['statuses']}\n"
            f"         vx second half: mean {res['vx_mean_second_half']:.3f} m/s, "
            f"rms error {res['vx_rms_error_second_half']:.3f} m/s  (loop wall {wall:.2f} s)"
        )
        if args.accuracy:
            for key, label in (("net_force_error_n", "net"), ("foot_force_error_n", "per-foot")):
                med, p95, worst = res[key]
                print(
                    f"         first-node {label} force error vs eps 1e-9 (N): "
                    f"median {med:.3f}  p95 {p95:.3f}  max {worst:.3f}"
                )
    return results


if __name__ == "__main__":
    main(sys.argv[1:])
