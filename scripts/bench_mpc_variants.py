"""Benchmark the DDP variants (nonlinear, footsteps) of the centroidal MPC on a receding-horizon trot.

The loop runs on the MPC's own model (:func:`controllers.mpc.base.centroidal_step`): each solve's
first force moves the state one node, plus a little Gaussian velocity noise (a stand-in for
estimation error and model mismatch); contacts roll one row of the trot per solve; a foot that
touches down stays where it landed (for "footsteps": the foothold the MPC optimised); future
footholds come from the stack's Raibert planner (paper eq. 11). Every problem is written in
the horizontal frame of its solve instant (base xy at the origin, yaw 0), as the stack does.

Usage: ``python scripts/bench_mpc_variants.py [--solves 100] [--speed 0.5] [--variants nonlinear
footsteps] [--solver numpy native crocoddyl] [--regions]``. The first solve (cold start) is
reported apart; "ddp" is the solver call alone (the rest of a solve is the Python set-up: OCP,
warm start). With more than one solver a table sets their medians side by side, as ratios to
the first one (default: numpy and, when the extension is built, native).

``--regions`` times the footsteps MPC's foothold-region cost instead: the trot crosses a field of
20 cm stones (6 cm gaps, the stones scenario's), its footholds projected onto the stones near the
robot and each problem carrying them (the stack's foothold map); the problems of that walk are
then solved twice per solver, with and without their regions (two MPCs, solves interleaved so
that the machine's load falls on both alike), and the median solve times compared. There
"native" is the stack's native footsteps MPC (the whole period in C++), numpy the reference
class.
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import sys
import time

import numpy as np
from tqdm import tqdm

from controllers.config import GaitConfig, MPCConfig, PlannerConfig
from controllers.footholds import RegionSet
from controllers.footsteps import FootstepPlanner, base_displacement
from controllers.mpc import make_mpc
from controllers.mpc.base import STATE_DIM, X_ANGVEL, X_LINVEL, X_POS, CentroidalBody, MPCProblem, centroidal_step
from controllers.mpc.footsteps import FootstepsMPC
from controllers.native import ddp as native_ddp
from controllers.robot import RobotModel

LINVEL_NOISE = 0.01  # metres/second, standard deviation per solve
ANGVEL_NOISE = 0.02  # radians/second, standard deviation per solve
VARIANTS = ("nonlinear", "footsteps")
SOLVERS = ("numpy", "native", "crocoddyl")


STONE = 0.2  # metres, side of the stones of --regions
STONE_GAP = 0.06  # metres between stones
MAP_RADIUS = 0.6  # metres: the stones within this square window around the base are the regions


def stones_map():
    """Return a field of square stones (STONE, STONE_GAP apart) around the trot's path, as a foothold map."""
    from solo_gym.terrain import FieldLayout, FootholdMap

    pitch = STONE + STONE_GAP
    tops = tuple(
        (pitch * i - STONE / 2, pitch * j - STONE / 2, pitch * i + STONE / 2, pitch * j + STONE / 2)
        for i in range(-4, 60)
        for j in range(-3, 4)
    )
    return FootholdMap(FieldLayout("stones", tops, (-1.0, 16.0)))


class ClosedLoopTrot:
    """A trot on the centroidal model, with the footholds of the feet that landed kept in the world.

    ``field``: a foothold map (``--regions``): the footholds are projected onto its tops near the
    robot and the problems carry them as regions.
    """

    def __init__(self, config: MPCConfig, robot: RobotModel, speed: float, field=None) -> None:
        self.config = config
        self.robot = robot
        self.field = field
        self.inset = PlannerConfig().foothold.inset
        self.pattern = np.array(GaitConfig().pattern, dtype=bool)
        self.v_ref = np.array([speed, 0.0, 0.0])
        self.height = PlannerConfig().h_ref + robot.com_offset_init[2]  # CoM height reference, metres
        stance_duration = self.pattern.sum(axis=0) * config.dt
        self.planner = FootstepPlanner(PlannerConfig(), stance_duration)
        shoulders = np.array(PlannerConfig().shoulders_xy)
        self.feet_world = shoulders.copy()  # (4, 2) where each foot is (or last landed), metres
        self.x_world = np.zeros(STATE_DIM)
        self.x_world[X_POS] = [robot.com_offset_init[0], robot.com_offset_init[1], self.height]

    def problem(self, step: int) -> tuple[MPCProblem, np.ndarray]:
        """Return the problem of solve ``step`` and the world position (3,) of its frame origin."""
        n, dt = self.config.horizon, self.config.dt
        contacts = self.pattern[(step + np.arange(n)) % len(self.pattern)]
        com_off = self.robot.com_offset_init
        origin = np.array([self.x_world[0] - com_off[0], self.x_world[1] - com_off[1], 0.0])
        x0 = self.x_world.copy()
        x0[X_POS] -= origin
        feet_h = self.feet_world - origin[:2]
        regions = None
        if self.field is not None:
            regions = RegionSet(self.field.regions_h(origin[:2], 0.0, radius=MAP_RADIUS), self.inset)
        footholds = self.planner.horizon_footholds(contacts, feet_h, dt, x0[X_LINVEL], self.v_ref, regions=regions)
        disp, yaw = base_displacement(self.v_ref, dt * np.arange(1, n + 1))
        x_ref = np.zeros((n, STATE_DIM))
        x_ref[:, 0] = disp[:, 0] + com_off[0]
        x_ref[:, 1] = disp[:, 1] + com_off[1]
        x_ref[:, 2] = self.height
        x_ref[:, 5] = yaw
        x_ref[:, X_LINVEL.start] = self.v_ref[0]
        return MPCProblem(x0=x0, x_ref=x_ref, contacts=contacts, footholds=footholds, regions=regions), origin

    def advance(self, problem: MPCProblem, origin: np.ndarray, forces: np.ndarray, footholds, rng) -> None:
        """Apply the first node's forces for one node; land the feet that touch down next."""
        x_next = centroidal_step(
            problem.x0,
            forces[0],
            problem.contacts[0],
            footholds[0],
            problem.x0[X_POS],
            self.robot.mass,
            self.robot.inertia_init,
            float(problem.x0[5]),
            self.config.dt,
        )
        x_next[X_POS] += origin
        x_next[X_LINVEL] += LINVEL_NOISE * rng.standard_normal(3)
        x_next[X_ANGVEL] += ANGVEL_NOISE * rng.standard_normal(3)
        self.x_world = x_next
        landing = problem.contacts[1] & ~problem.contacts[0]
        self.feet_world[landing] = footholds[1, landing, 0:2] + origin[:2]


def run(variant: str, solver: str, solves: int, speed: float, seed: int, robot: RobotModel) -> dict:
    """Run ``solves`` receding-horizon solves of ``variant``; return timing, iterations, tracking."""
    config = MPCConfig()
    rng = np.random.default_rng(seed)
    body = CentroidalBody(robot.mass, robot.inertia_init, robot.com_offset_init, PlannerConfig().shoulders_xy)
    mpc = make_mpc(variant, config, body, solver=solver)
    ddp_times = _time_solver_calls(mpc)
    loop = ClosedLoopTrot(config, robot, speed)
    cpu: list[float] = []  # process CPU time per solve (less sensitive to other load on a shared machine)
    times, iterations, vx, moved, shoulder_dist = [], [], [], [], []
    statuses: dict[str, int] = {}
    fz_low, cone = 0.0, 0.0
    last = None
    for step in tqdm(range(solves), desc=f"{variant}/{solver}", leave=False):
        problem, origin = loop.problem(step)
        cpu_start = time.process_time()
        sol = mpc.solve(problem)
        cpu.append(time.process_time() - cpu_start)
        times.append(sol.solve_time)
        iterations.append(sol.iterations)
        statuses[sol.status] = statuses.get(sol.status, 0) + 1
        if sol.success:
            last = (sol.forces, sol.footholds)
            f = sol.forces.reshape(-1, 4, 3)[problem.contacts]
            fz_low = max(fz_low, float(np.max(config.fz_min - f[:, 2])))
            cone = max(cone, float(np.max(np.abs(f[:, :2]) - config.mu * f[:, 2:3])))
            if mpc.optimises_footsteps:
                landing = np.zeros_like(problem.contacts)
                landing[1:] = problem.contacts[1:] & ~problem.contacts[:-1]
                diff = sol.footholds[:, :, :2] - problem.footholds[:, :, :2]
                moved.extend(np.linalg.norm(diff[landing], axis=1).tolist())
                shoulder_dist.append(_max_shoulder_distance(mpc, sol, problem))
        if last is None:
            raise RuntimeError(f"{variant}: the first solve failed ({sol.status})")
        loop.advance(problem, origin, last[0], last[1], rng)
        vx.append(loop.x_world[X_LINVEL.start])
    warm_t = np.array(times[1:]) * 1e3
    warm_it = np.array(iterations[1:])
    half = len(vx) // 2
    out = {
        "cold_ms": times[0] * 1e3,
        "cpu_median_ms": float(np.median(np.array(cpu[1:]) * 1e3)),
        "ddp_median_ms": float(np.median(np.array(ddp_times[1:]) * 1e3)) if ddp_times else float("nan"),
        "cold_iter": iterations[0],
        "median_ms": float(np.median(warm_t)),
        "p95_ms": float(np.percentile(warm_t, 95)),
        "max_ms": float(warm_t.max()),
        "iter_median": float(np.median(warm_it)),
        "iter_p95": float(np.percentile(warm_it, 95)),
        "iter_max": int(warm_it.max()),
        "statuses": statuses,
        "vx_rmse_second_half": float(np.sqrt(np.mean((np.array(vx[half:]) - speed) ** 2))),
        "fz_below_min_max": fz_low,
        "cone_excess_max": cone,
    }
    if moved:
        out["foothold_change_mean"] = float(np.mean(moved))
        out["foothold_change_max"] = float(np.max(moved))
        out["shoulder_distance_max"] = float(np.max(shoulder_dist))
    return out


def mapped_problems(solves: int, speed: float, seed: int, robot: RobotModel) -> list[MPCProblem]:
    """Return the problems of a footsteps trot (numpy solver) across the stones of :func:`stones_map`."""
    config = MPCConfig()
    rng = np.random.default_rng(seed)
    body = CentroidalBody(robot.mass, robot.inertia_init, robot.com_offset_init, PlannerConfig().shoulders_xy)
    mpc = make_mpc("footsteps", config, body, solver="numpy")
    loop = ClosedLoopTrot(config, robot, speed, field=stones_map())
    problems, last = [], None
    for step in tqdm(range(solves), desc="stones walk", leave=False):
        problem, origin = loop.problem(step)
        problems.append(problem)
        sol = mpc.solve(problem)
        if sol.success:
            last = (sol.forces, sol.footholds)
        if last is None:
            raise RuntimeError(f"footsteps on the stones: the first solve failed ({sol.status})")
        loop.advance(problem, origin, last[0], last[1], rng)
    return problems


def run_regions(solver: str, problems: list[MPCProblem], robot: RobotModel) -> dict:
    """Solve ``problems`` in sequence with and without their regions (two MPCs, interleaved); return the medians."""
    body = CentroidalBody(robot.mass, robot.inertia_init, robot.com_offset_init, PlannerConfig().shoulders_xy)
    # "native": the stack's native solver (the whole period in C++: OCP, warm start, DDP); the
    # others the reference class with that DDP.
    options = {"stack_backend": "native"} if solver == "native" else {"solver": solver}
    mpcs = {mode: make_mpc("footsteps", MPCConfig(), body, **options) for mode in ("without", "with")}
    wall: dict[str, list[float]] = {"without": [], "with": []}
    cpu: dict[str, list[float]] = {"without": [], "with": []}
    iterations: dict[str, list[int]] = {"without": [], "with": []}
    for problem in tqdm(problems, desc=f"regions/{solver}", leave=False):
        for mode, mpc in mpcs.items():
            p = problem if mode == "with" else dataclasses.replace(problem, regions=None)
            start, cpu_start = time.perf_counter(), time.process_time()
            sol = mpc.solve(p)
            wall[mode].append(time.perf_counter() - start)
            cpu[mode].append(time.process_time() - cpu_start)
            iterations[mode].append(sol.iterations)
    out = {}
    for mode in wall:
        out[mode] = {
            "median_ms": float(np.median(np.array(wall[mode][1:]) * 1e3)),
            "cpu_median_ms": float(np.median(np.array(cpu[mode][1:]) * 1e3)),
            "iter_median": float(np.median(iterations[mode][1:])),
            "iter_mean": float(np.mean(iterations[mode][1:])),
        }
    out["ratio"] = out["with"]["median_ms"] / out["without"]["median_ms"]
    out["cpu_ratio"] = out["with"]["cpu_median_ms"] / out["without"]["cpu_median_ms"]
    return out


def main_regions(args, robot: RobotModel) -> dict[str, dict]:
    """``--regions``: the footsteps MPC's solve with and without the foothold regions, per solver."""
    print(
        f"Footsteps MPC with and without foothold regions, {args.solves} problems of a trot at {args.speed} m/s "
        f"across {100 * STONE:.0f} cm stones, {platform.processor()}"
    )
    problems = mapped_problems(args.solves, args.speed, args.seed, robot)
    regions = [len(p.regions.counts) for p in problems]
    print(f"    regions per problem: median {np.median(regions):.0f}, max {max(regions)}")
    results = {}
    for solver in args.solver:
        if solver == "crocoddyl":
            print("[crocoddyl] skipped: the crocoddyl solver has no foothold-region cost")
            continue
        res = results[solver] = run_regions(solver, problems, robot)
        a, b = res["without"], res["with"]
        print(
            f"[footsteps/{solver}] median warm solve ms: without regions {a['median_ms']:.3f}, with "
            f"{b['median_ms']:.3f}: x{res['ratio']:.2f} (CPU {a['cpu_median_ms']:.3f} vs {b['cpu_median_ms']:.3f}: "
            f"x{res['cpu_ratio']:.2f}); iterations mean {a['iter_mean']:.2f} vs {b['iter_mean']:.2f}"
        )
    return results


def _max_shoulder_distance(mpc: FootstepsMPC, sol, problem: MPCProblem) -> float:
    """Return the largest predicted shoulder-to-stance-foot distance of a footsteps solution, metres."""
    states = np.vstack([problem.x0[None], sol.states[:-1]])  # state each node starts from
    yaw = states[:, 5]
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    o = mpc.feet.shoulders_com_xy
    sh = states[:, None, 0:2] + np.stack([c * o[:, 0] - s * o[:, 1], s * o[:, 0] + c * o[:, 1]], axis=-1)
    dist = np.linalg.norm(sh - sol.footholds[:, :, 0:2], axis=2)
    return float(dist[problem.contacts].max())


def main(argv: list[str] | None = None) -> dict[str, dict]:
    """Parse arguments, run each variant and solver, print a summary."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--solves", type=int, default=100, help="receding-horizon solves per variant")
    parser.add_argument("--speed", type=float, default=0.5, help="forward velocity reference, m/s")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--variants", nargs="+", choices=VARIANTS, default=list(VARIANTS))
    parser.add_argument(
        "--solver",
        "--backend",
        nargs="+",
        choices=SOLVERS,
        default=None,
        help="default: numpy native (--backend: the old spelling)",
    )
    parser.add_argument(
        "--regions", action="store_true", help="time the footsteps MPC with and without foothold regions"
    )
    args = parser.parse_args(argv)
    if args.solver is None:
        args.solver = ["numpy", "native"] if native_ddp.AVAILABLE else ["numpy"]
    if args.solves < 2:
        parser.error(f"--solves must be >= 2, got {args.solves}")
    robot = RobotModel.load()
    if args.regions:
        return main_regions(args, robot)
    print(f"DDP MPC variants, {args.solves} solves, trot at {args.speed} m/s, {platform.processor()}")
    results = {}
    for variant in args.variants:
        for solver in args.solver:
            start = time.perf_counter()
            res = run(variant, solver, args.solves, args.speed, args.seed, robot)
            wall = time.perf_counter() - start
            results[f"{variant}/{solver}"] = res
            line = (
                f"[{variant}/{solver}] solve ms: median {res['median_ms']:.2f} (ddp {res['ddp_median_ms']:.2f})  "
                f"p95 {res['p95_ms']:.2f}  "
                f"max {res['max_ms']:.2f}  (cold {res['cold_ms']:.1f} ms, {res['cold_iter']} it)\n"
                f"    iterations: median {res['iter_median']:.0f}  p95 {res['iter_p95']:.0f}  "
                f"max {res['iter_max']}  statuses {res['statuses']}\n"
                f"    vx rmse (2nd half) {res['vx_rmse_second_half']:.3f} m/s  "
                f"max fz below fz_min {res['fz_below_min_max']:.3f} N  "
                f"max cone excess {res['cone_excess_max']:.3f} N  (wall {wall:.1f} s)"
            )
            if "foothold_change_mean" in res:
                line += (
                    f"\n    touchdowns vs heuristic: mean {100 * res['foothold_change_mean']:.1f} cm  "
                    f"max {100 * res['foothold_change_max']:.1f} cm; "
                    f"max shoulder-foot distance {res['shoulder_distance_max']:.3f} m"
                )
            print(line)
        if {"numpy", "crocoddyl"} <= set(args.solver):
            fast, slow = results[f"{variant}/numpy"], results[f"{variant}/crocoddyl"]
            print(
                f"    crocoddyl/numpy median solve time: x{slow['median_ms'] / fast['median_ms']:.1f} "
                f"(iterations {slow['iter_median']:.0f} vs {fast['iter_median']:.0f})"
            )
    if len(args.solver) > 1:
        print(_side_by_side(results, args.variants, args.solver))
    return results


def _side_by_side(results: dict[str, dict], variants: list[str], solvers: list[str]) -> str:
    """Return tables of the warm-solve medians per variant and solver, with ratios to the first solver.

    Wall clock of the whole solve (and of the DDP alone), then process CPU time of the whole solve.
    """
    first = solvers[0]
    head = "".join(f"{b:>18}" for b in solvers) + "".join(f"{first + '/' + b:>18}" for b in solvers[1:])
    lines = [f"median warm solve, wall ms (ddp alone){'':1}{head}"]
    for variant in variants:
        row = [results[f"{variant}/{b}"] for b in solvers]
        cells = "".join(f"{r['median_ms']:>10.3f} ({r['ddp_median_ms']:.3f})" for r in row)
        ratios = "".join(
            f"{'x' + format(row[0]['median_ms'] / r['median_ms'], '.1f'):>10} "
            f"({'x' + format(row[0]['ddp_median_ms'] / r['ddp_median_ms'], '.1f')})"
            for r in row[1:]
        )
        lines.append(f"{variant:<39}{cells}{ratios}")
    lines.append("median warm solve, CPU ms")
    for variant in variants:
        row = [results[f"{variant}/{b}"] for b in solvers]
        cells = "".join(f"{r['cpu_median_ms']:>18.3f}" for r in row)
        ratios = "".join(f"{'x' + format(row[0]['cpu_median_ms'] / r['cpu_median_ms'], '.1f'):>18}" for r in row[1:])
        lines.append(f"{variant:<39}{cells}{ratios}")
    return "\n".join(lines)


def _time_solver_calls(mpc) -> list[float]:
    """Record the wall clock of each call of the variant's DDP (numpy, native); empty for other solvers."""
    times: list[float] = []
    ddp = getattr(mpc, "_ddp", None)
    if ddp is None or mpc.solver == "crocoddyl":
        return times
    solve = ddp.solve

    def timed(*args, **kwargs):
        start = time.perf_counter()
        out = solve(*args, **kwargs)
        times.append(time.perf_counter() - start)
        return out

    ddp.solve = timed
    return times


if __name__ == "__main__":
    main(sys.argv[1:])
