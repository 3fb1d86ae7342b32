"""Benchmark the whole stack on both backends: per-block tick times, MPC solve times, real-time factor.

    python scripts/bench_stack.py [--variants linear,nonlinear,footsteps] [--duration 11] [--backends python,native]
                                  [--rl] [--rl-steps 300] [--repeats 3] [--field]

Runs the paper's "straight" scenario once per variant and backend (estimator in the loop, zero
action) pinned to one core, and, in the same run, bare ``mj_step`` of the same model as the
reference; the ratios to the work ceiling take the episode's own mj_steps (timed from each
step's start state after the episode: a trot's two stance feet make them cheaper than the
standing robot's, whose ceiling is printed as "ratio, standing"). ``--repeats R`` (default 3)
runs R interleaved rounds: the tables are the fastest episode's; the ratios are the median of
the rounds' (each from per-step medians in thread CPU time), which filters out other processes'
load. Besides ``python`` and ``native``, ``--backends`` takes ``native-noise`` (the
native backend with :data:`NOISE` on the sensors) and ``native-pympc`` (the native stack with the
Python MPC of the linear variant, :class:`controllers.mpc.linear.LinearMPC`, instead of its native
solve). Tick blocks are those of the last tick of each env step (not an MPC tick); "env tick" is
the wall clock of an env step per tick minus the MPC solve, i.e. the whole per-tick path (stack,
sensors, PD, MuJoCo and the Python around them). "RTF ceiling" is the real-time factor of the bare
``mj_step`` ticks plus the median MPC solve alone: what the episode would reach if everything
else cost nothing. Figures are medians / percentiles of wall-clock times on this machine:
compare ratios from one run, not absolutes.

"glue share" is the step beyond its work ceiling; "in Python" is the part of it spent in Python
around the step's one native call (the rest is native: MuJoCo's steps run slower beside the
stack, whose work evicts their caches, than alone; ticks above the median tick; the plant's own
work), and "Python (us/step)" that time per step.

``--field`` adds the stepping stones with the foothold map (native backend, steered walk): the
env's step, whose one native call builds the map's regions in the plant, against the same
episode's step on the per-period Python path (a user's source: the env's source of the tops near
the robot, the stack taking and logging them, each timed; :func:`field_map_share`), thread CPU
time per step and the paired ratio per period / one call.

``--rl`` adds the RL view first (before pinning), per backend (linear variant, random footstep
residuals): env steps/s and CPU time per env step (all processes) of one env, of gymnasium's
``AsyncVectorEnv`` and of :class:`solo_gym.vector.SubprocVectorEnv` with one env per core, each
also with ``lean_info=True``, and of one independent process per core (the ceiling of a vector env).
The "lockstep bound" is what a vector env of one env per core would reach if its machinery cost
nothing: each vector step waits for the slowest env's step (one env's step times on as many
seeds, timed in turn: n / mean of the per-step maximum).

``--json`` prints the figures as one JSON object on stdout (the tables go to stderr): per
variant and backend the real-time factor, the ratio to the work ceiling, and the episode's
outcome (termination, steps, the RMSE of vx against the command), which the backends share up
to the rounding that contacts amplify; with ``--rl``, the RL view's rates.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import json
import math
import os
import sys
import time

import gymnasium as gym
import mujoco
import numpy as np

import solo_gym  # noqa: F401
from controllers import native
from controllers.config import StackConfig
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


def bare_step_time(n: int = 5000, clock=time.perf_counter) -> float:
    """Median seconds of one plain mj_step of the robot standing (batches of 100), by ``clock``."""
    physics = Physics.from_config()
    standing_qpos(physics=physics)
    times = []
    for _ in range(n // 100):
        start = clock()
        mujoco.mj_step(physics.model, physics.data, 100)
        times.append((clock() - start) / 100)
    return float(np.median(times))


def episode_step_time(model: mujoco.MjModel, states: list[np.ndarray], n: int, samples: int = 200) -> float:
    """Median thread CPU seconds of one plain mj_step over ``n`` steps from each of (up to ``samples`` of) ``states``.

    The bare physics of the episode itself: a trot has two feet on the ground, fewer contacts
    than the standing robot of :func:`bare_step_time` (whose mj_step costs about a third more).
    """
    data = mujoco.MjData(model)
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    times = []
    for state in states[:: max(1, len(states) // samples)]:
        mujoco.mj_setState(model, data, state, spec)
        start = time.thread_time()
        mujoco.mj_step(model, data, n)
        times.append((time.thread_time() - start) / n)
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
    native_cpu = _time_native_calls(env.unwrapped.stack.core)
    ticks_per_step = env.unwrapped.ticks_per_step
    ticks = {b: [] for b in BLOCKS}
    solves, iterations, env_tick, step_walls, step_cpus, vx_errors, python_cpus = [], [], [], [], [], [], []
    physics = env.unwrapped.physics
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    states = []  # each step's start state: its bare mj_steps are timed from it after the episode
    aside = 0.0  # seconds spent taking them (not the episode's)
    start = time.perf_counter()
    while True:
        taken = time.perf_counter()
        state = np.empty(mujoco.mj_stateSize(physics.model, spec))
        mujoco.mj_getState(physics.model, physics.data, state, spec)
        states.append(state)
        aside += time.perf_counter() - taken
        step_start, step_cpu = time.perf_counter(), time.thread_time()
        _, _, terminated, truncated, info = env.step(np.zeros(8))
        step_wall = time.perf_counter() - step_start
        step_cpus.append(time.thread_time() - step_cpu)
        python_cpus.append(step_cpus[-1] - sum(native_cpu) if native_cpu is not None else math.nan)
        if native_cpu is not None:
            native_cpu.clear()
        for b in BLOCKS:
            ticks[b].append(info["tick_time"][b])  # the last tick of the step (not an MPC tick)
        solves.append(info["mpc_solve_time"])
        iterations.append(info["mpc_iterations"])
        env_tick.append((step_wall - info["mpc_solve_time"]) / ticks_per_step)
        step_walls.append(step_wall)
        vx_errors.append(info["base_velocity"][0] - info["command"][0])
        if terminated or truncated:
            break
    wall = time.perf_counter() - start - aside
    n_physics = ticks_per_step * env.unwrapped.substeps_per_tick
    bare_walk = episode_step_time(physics.model, states, n_physics)
    env.close()
    return {
        "sim_time": info["time"],
        "wall": wall,
        "termination": info["termination"],
        "ticks": {b: np.array(v) for b, v in ticks.items()},
        "env_tick": np.array(env_tick),
        "solve": np.array(solves),
        "step_wall": np.array(step_walls),
        "step_cpu": np.array(step_cpus),
        "python_cpu": np.array(python_cpus),
        "bare_walk": bare_walk,
        "iterations": np.array(iterations),
        "vx_rmse": float(np.sqrt(np.mean(np.square(vx_errors)))),
        "steps": len(solves),
        "ticks_per_step": ticks_per_step,
        "substeps_per_tick": env.unwrapped.substeps_per_tick,
    }


def _time_native_calls(core) -> list[float] | None:
    """Time the core's one native call per env step (thread CPU s, appended to the list returned); None: no such call.

    The call is :meth:`controllers.native.stack.NativeTickCore.env_step` (its thin Python wrapper
    included); the rest of a step's time is the Python around it: the glue the native seam leaves.
    """
    if not getattr(core, "solves_mpc", False):
        return None
    calls: list[float] = []
    run = core.env_step

    def timed(*args, **kwargs):
        start = time.thread_time()
        try:
            return run(*args, **kwargs)
        finally:
            calls.append(time.thread_time() - start)

    core.env_step = timed
    return calls


class _CpuClock(gym.Wrapper):
    """Reports its process's CPU seconds (``AsyncVectorEnv.call("cpu_seconds")`` reaches the workers')."""

    def cpu_seconds(self) -> float:
        return time.process_time()


def _make_rl_env(backend: str, variant: str, lean_info: bool) -> gym.Env:
    env = gym.make(
        "solo_gym/Solo12-v0",
        controller=variant,
        command="random",
        backend=backend,
        episode_duration=60.0,
        lean_info=lean_info,
    )
    return _CpuClock(env)


def _step_times(make, steps: int, seed: int) -> np.ndarray:
    """Return the wall time of each of ``steps`` env steps of one env in this process."""
    env = make()
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    env.step(rng.uniform(-1, 1, 8))
    times = np.empty(steps)
    for i in range(steps):
        action = rng.uniform(-1, 1, 8)
        start = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(action)
        times[i] = time.perf_counter() - start
        if terminated or truncated:
            env.reset()
    env.close()
    return times


def lockstep_bound(backend: str, n_envs: int, steps: int, variant: str = "linear") -> float:
    """Return the env steps/s of ``n_envs`` envs stepped in lockstep if the vector machinery cost nothing.

    A vector step lasts as long as its slowest env's step: ``n_envs`` envs (seeds 0 … n - 1) are
    stepped one after the other here, each step timed, and the bound is n / mean(max over envs).
    """
    make = functools.partial(_make_rl_env, backend, variant, True)
    times = np.stack([_step_times(make, steps, seed) for seed in range(n_envs)])
    return n_envs / float(times.max(axis=0).mean())


def _one_env_run(make, steps: int, queue=None) -> tuple[float, float]:
    """Return (env steps/s, CPU seconds per step) of one env in this process."""
    env = make()
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    env.step(rng.uniform(-1, 1, 8))
    start, cpu = time.perf_counter(), time.process_time()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 8))
        if terminated or truncated:
            env.reset()
    result = (steps / (time.perf_counter() - start), (time.process_time() - cpu) / steps)
    env.close()
    if queue is not None:
        queue.put(result)
    return result


def rl_steps_per_second(
    backend: str, mode: str, n_envs: int, steps: int, variant: str = "linear", lean_info: bool = False
) -> tuple[float, float]:
    """Return (env steps/s summed over envs, CPU seconds per env step of all processes).

    ``mode``: "one" (one env here), "async" (gymnasium's ``AsyncVectorEnv`` of ``n_envs``; CPU =
    this process + its workers), "subproc" (:class:`solo_gym.vector.SubprocVectorEnv`, likewise)
    or "processes" (``n_envs`` independent processes with one env each).
    """
    make = functools.partial(_make_rl_env, backend, variant, lean_info)
    if mode == "one":
        return _one_env_run(make, steps)
    if mode == "processes":
        import multiprocessing

        ctx = multiprocessing.get_context("fork")
        queue = ctx.Queue()
        procs = [ctx.Process(target=_one_env_run, args=(make, steps, queue)) for _ in range(n_envs)]
        for p in procs:
            p.start()
        results = [queue.get() for _ in procs]
        for p in procs:
            p.join()
        return sum(r[0] for r in results), float(np.mean([r[1] for r in results]))
    if mode == "async":
        env = gym.vector.AsyncVectorEnv([make] * n_envs)
    else:
        from solo_gym.vector import SubprocVectorEnv

        env = SubprocVectorEnv([make] * n_envs)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    env.step(rng.uniform(-1, 1, (n_envs, 8)))
    workers = env.call("cpu_seconds")
    start, cpu = time.perf_counter(), time.process_time()
    for _ in range(steps):
        env.step(rng.uniform(-1, 1, (n_envs, 8)))  # finished episodes reset themselves
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu
    cpu += sum(b - a for a, b in zip(workers, env.call("cpu_seconds"), strict=True))
    env.close()
    return n_envs * steps / wall, cpu / (n_envs * steps)


class _ReplayEnv(gym.Env):
    """An env that only returns one recorded step of the real env (obs, info): the vector machinery alone."""

    def __init__(self, lean_info: bool) -> None:
        real = _make_rl_env("native" if native.AVAILABLE else "python", "linear", lean_info)
        self.observation_space, self.action_space = real.observation_space, real.action_space
        real.reset(seed=0)
        self._obs, _, _, _, self._info = real.step(np.zeros(real.action_space.shape))
        real.close()

    def reset(self, *, seed=None, options=None):
        return self._obs.copy(), dict(self._info)

    def step(self, action):
        return self._obs.copy(), 0.0, False, False, dict(self._info)

    def cpu_seconds(self) -> float:
        return time.process_time()


def vector_overhead(mode: str, n_envs: int, steps: int, lean_info: bool) -> tuple[float, float]:
    """Return (wall, CPU of all processes) seconds per vector step of ``n_envs`` replay envs."""
    make = functools.partial(_ReplayEnv, lean_info)
    if mode == "async":
        env = gym.vector.AsyncVectorEnv([make] * n_envs)
    else:
        from solo_gym.vector import SubprocVectorEnv

        env = SubprocVectorEnv([make] * n_envs)
    env.reset(seed=0)
    actions = np.zeros((n_envs, *env.single_action_space.shape))
    workers = env.call("cpu_seconds")
    start, cpu = time.perf_counter(), time.process_time()
    for _ in range(steps):
        env.step(actions)
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu
    cpu += sum(b - a for a, b in zip(workers, env.call("cpu_seconds"), strict=True))
    env.close()
    return wall / steps, cpu / steps


def rl_view(backends: list[str], steps: int, repeats: int = 1) -> dict:
    """Print env steps/s and CPU per env step of one env, a vector env and independent processes; return them."""
    n = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    print(f"RL view (linear, random residuals): env steps/s and CPU us per env step (all processes); n = {n} cores")
    rows = (
        ("one env", "one", 1, False),
        ("one env, lean_info", "one", 1, True),
        (f"AsyncVectorEnv({n})", "async", n, False),
        (f"AsyncVectorEnv({n}), lean_info", "async", n, True),
        (f"SubprocVectorEnv({n})", "subproc", n, False),
        (f"SubprocVectorEnv({n}), lean_info", "subproc", n, True),
        (f"{n} processes", "processes", n, False),
    )
    best: dict[tuple, tuple[float, float]] = {}
    bound: dict[str, float] = {}
    for _ in range(repeats):  # interleaved rounds, the fastest of each kept
        for backend in backends:
            for label, mode, n_envs, lean in rows:
                rate, cpu = rl_steps_per_second(backend, mode, n_envs, steps, lean_info=lean)
                if (backend, label) not in best or rate > best[backend, label][0]:
                    best[backend, label] = (rate, cpu)
            bound[backend] = max(bound.get(backend, 0.0), lockstep_bound(backend, n, steps))
    for backend in backends:
        for label, *_ in rows:
            rate, cpu = best[backend, label]
            print(f"  {backend:<8} {label:<30} {rate:8.0f} steps/s  {cpu * 1e6:8.0f} us CPU/step")
        print(f"  {backend:<8} {f'lockstep bound of {n} envs':<30} {bound[backend]:8.0f} steps/s  (free machinery)")
    figures: dict = {"cores": n, "machinery": {}}
    for backend in backends:
        figures[backend] = {
            label: dict(zip(("steps_per_s", "cpu_s_per_step"), best[backend, label], strict=True)) for label, *_ in rows
        }
        figures[backend]["lockstep bound"] = {"steps_per_s": bound[backend]}
    print(f"  the vector machinery alone ({n} envs replaying one recorded step): per vector step")
    for label, mode, lean in (
        ("AsyncVectorEnv", "async", False),
        ("AsyncVectorEnv, lean_info", "async", True),
        ("SubprocVectorEnv", "subproc", False),
        ("SubprocVectorEnv, lean_info", "subproc", True),
    ):
        wall, cpu = min(vector_overhead(mode, n, 5 * steps, lean) for _ in range(repeats))
        print(f"           {label:<30} {wall * 1e6:8.0f} us wall     {cpu * 1e6:8.0f} us CPU")
        figures["machinery"][label] = {"wall_s_per_step": wall, "cpu_s_per_step": cpu}
    return figures


class _Timed:
    """Calls ``fn`` and adds its wall clock to ``clock[key]`` (a per-step account)."""

    def __init__(self, fn, clock: dict, key: str) -> None:
        self.fn, self.clock, self.key = fn, clock, key

    def __call__(self, *args, **kwargs):
        start = time.perf_counter()
        try:
            return self.fn(*args, **kwargs)
        finally:
            self.clock[self.key] += time.perf_counter() - start


def field_map_share(variant: str, duration: float, seed: int = 1) -> dict:
    """Return per-step times of a native env step on stepping stones with the foothold map, both ways.

    Two envs of the same episode (steered walk along the field, seed ``seed``, zero action), stepped
    in turn: the env's own, whose one native call builds the map's regions in the plant at each MPC
    period, and one whose source is the same :class:`solo_gym.terrain.MapRegions` behind a plain
    callable, which keeps the per-period Python path (the source, the stack taking the regions and
    the log, each timed). Both give the same episode, so each step's thread CPU times pair up.
    Returns arrays of seconds per step.
    """
    from solo_gym.episodes import Terrain

    def make():
        return gym.make(
            "solo_gym/Solo12-v0",
            controller=variant,
            command="straight",
            episode_duration=duration,
            backend="native",
            field=Terrain("stones", seed).layout(),
            foothold_map=True,
            steer=True,
        )

    one_call, per_period = make(), make()
    u = per_period.unwrapped
    clock = {"source": 0.0, "stack": 0.0, "log": 0.0}
    u.foothold_source = _Timed(u.foothold_source, clock, "source")
    u.stack.set_foothold_regions = _Timed(u.stack.set_foothold_regions, clock, "stack")
    u._stack_log.set_foothold_regions = _Timed(u._stack_log.set_foothold_regions, clock, "log")
    one_call.reset(seed=0)
    per_period.reset(seed=0)
    out = {"one_call": [], "per_period": [], **{k: [] for k in clock}}
    action = np.zeros(8)
    while True:
        start = time.thread_time()
        _, _, terminated, truncated, info = one_call.step(action)
        out["one_call"].append(time.thread_time() - start)
        for k in clock:
            clock[k] = 0.0
        start = time.thread_time()
        _, _, *ends, other = per_period.step(action)
        out["per_period"].append(time.thread_time() - start)
        for k, v in clock.items():
            out[k].append(v)
        if not np.array_equal(other["base_velocity"], info["base_velocity"]):
            raise RuntimeError("the two paths of the mapped env gave different episodes")
        if terminated or truncated:
            break
    one_call.close()
    per_period.close()
    result = {k: np.array(v) for k, v in out.items()}
    result["termination"] = info["termination"]
    return result


def print_field_share(variants: list[str], duration: float, repeats: int) -> None:
    """Print the mapped env's step both ways and the per-period path's map work (median of the rounds)."""
    print(f"\n== stepping stones with the foothold map (native, {duration:g} s, median of {repeats} rounds)")
    print(
        f"  {'':<12}{'one call us':>12}{'per period us':>15}{'ratio':>7}"
        f"{'source us':>11}{'stack us':>10}{'log us':>8}  ending"
    )
    for variant in variants:
        rounds = [field_map_share(variant, duration) for _ in range(repeats)]
        keys = ("one_call", "per_period", "source", "stack", "log")
        med = {k: float(np.median([np.median(r[k]) for r in rounds])) for k in keys}
        ratio = np.median([np.median(r["per_period"] / r["one_call"]) for r in rounds])
        print(
            f"  {variant:<12}{med['one_call'] * 1e6:>12.0f}{med['per_period'] * 1e6:>15.0f}{ratio:>7.3f}"
            f"{med['source'] * 1e6:>11.1f}{med['stack'] * 1e6:>10.1f}{med['log'] * 1e6:>8.1f}"
            f"  {rounds[0]['termination']}"
        )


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
    parser.add_argument(
        "--field",
        action="store_true",
        help="also the stepping-stone map's per-period work as a share of the native env step",
    )
    parser.add_argument(
        "--repeats",
        type=int,
        default=3,
        help="interleaved rounds of every measurement: the fastest episode's tables, the rounds' median ratios",
    )
    parser.add_argument(
        "--json", action="store_true", help="print the figures as one JSON object on stdout (the tables on stderr)"
    )
    args = parser.parse_args()
    if args.repeats < 1:
        parser.error(f"--repeats must be a positive integer, got {args.repeats}")
    backends = args.backends.split(",")
    unknown = [b for b in backends if b not in SETUPS]
    if unknown:
        parser.error(f"unknown --backends {unknown}; valid: {', '.join(SETUPS)}")
    if not args.json:
        run(args, backends)
        return
    with contextlib.redirect_stdout(sys.stderr):
        figures = run(args, backends)
    print(json.dumps(figures))


def run(args: argparse.Namespace, backends: list[str]) -> dict:
    """Run and print the measurements; return their figures (what --json prints)."""
    figures: dict = {"variants": {}}
    if args.rl:
        figures["rl"] = rl_view(list(dict.fromkeys(SETUPS[b][0] for b in backends)), args.rl_steps, args.repeats)
    core = pin_to_one_core()
    bare = bare_step_time()
    print(f"one core: {core if core is not None else 'not pinned'}; bare mj_step: {bare * 1e6:.1f} us median")
    if not native.AVAILABLE:
        print(f"native backend not available: {native.IMPORT_ERROR}")
    for variant in args.variants.split(","):
        results: dict[str, dict] = {}
        ratios: dict[str, list[tuple[float, float]]] = {b: [] for b in backends}
        for _ in range(args.repeats):  # interleaved; the fastest episode of each backend kept
            for b in backends:
                bare_now = bare_step_time(2000, time.thread_time)  # the machine's speed at this episode
                r = run_variant(variant, b, args.duration)
                ratios[b].append((*ceiling_ratios(r, r["bare_walk"]), ceiling_ratios(r, bare_now)[0], python_share(r)))
                if b not in results or r["wall"] < results[b]["wall"]:
                    results[b] = r
        first = next(iter(results.values()))
        print(f"\n== {variant}: {first['sim_time']:.1f} s simulated (tables: fastest of {args.repeats})")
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
        # MuJoCo's ticks and the MPC solve (median: OSQP's, or the DDP's) per MPC period: their
        # real-time factor is the ceiling of the episode's, reached only if everything else (the
        # stack's ticks, sensors, PD, the Python around them) cost nothing.
        period = StackConfig().mpc_every
        print(
            f"  {'RTF ceiling':<16}"
            + "".join(
                f"  {period * StackConfig().tick / (period * bare + np.median(r['solve'])):>18.2f}"
                for r in results.values()
            )
        )
        # The work ceiling of an env step (ceiling_ratios): the ratio of each round, their median
        # printed, their range after it; the rest of the step is glue.
        work = {b: _work_per_step(r, r["bare_walk"]) for b, r in results.items()}
        print(
            f"  {'work ceiling RTF':<16}"
            + "".join(f"  {r['ticks_per_step'] * StackConfig().tick / work[b]:>18.2f}" for b, r in results.items())
        )
        median = {b: np.median(np.array(v), axis=0) for b, v in ratios.items()}
        print(f"  {'ratio to ceiling':<16}" + "".join(f"  {median[b][0]:>18.3f}" for b in backends))
        print(
            f"  {'  its range':<16}"
            + "".join(f"  {min(v[0] for v in ratios[b]):>9.3f}{max(v[0] for v in ratios[b]):>9.3f}" for b in backends)
        )
        print(f"  {'glue share':<16}" + "".join(f"  {1 - median[b][0]:>17.1%} " for b in backends))
        # Of it, the Python around the step's native call (the rest is native: mj_step slower
        # beside the stack than alone, ticks above the median tick, the plant's own work).
        print(f"  {'  in Python':<16}" + "".join(f"  {median[b][3]:>17.1%} " for b in backends))
        print(_row("Python (us/step)", results, lambda r: r["python_cpu"], 1e6))
        print(f"  {'ratio, mean solve':<16}" + "".join(f"  {median[b][1]:>18.3f}" for b in backends))
        # With the standing robot's mj_step as the bare physics (the ceiling before the episode's own).
        print(f"  {'ratio, standing':<16}" + "".join(f"  {median[b][2]:>18.3f}" for b in backends))
        figures["variants"][variant] = {
            b: {
                "real_time_factor": r["sim_time"] / r["wall"],
                "ratio_to_ceiling": float(median[b][0]),
                "ratio_mean_solve": float(median[b][1]),
                "ratio_standing": float(median[b][2]),
                "python_share": float(median[b][3]),
                "work_ceiling_rtf": r["ticks_per_step"] * StackConfig().tick / work[b],
                "mpc_solve_median_s": float(np.median(r["solve"])),
                "termination": r["termination"],
                "steps": r["steps"],
                "sim_time": r["sim_time"],
                "vx_rmse": r["vx_rmse"],
            }
            for b, r in results.items()
        }
    if args.field and native.AVAILABLE:
        print_field_share(args.variants.split(","), args.duration, args.repeats)
    return figures


def ceiling_ratios(r: dict, bare: float) -> tuple[float, float]:
    """Return an episode's ratio of its env step's work ceiling to its wall clock, with the median and the mean solve.

    The work ceiling of an env step: its bare mj_steps (``bare`` s each: the episode's own,
    :func:`episode_step_time`, or the standing robot's measured just before it), its tick blocks
    (median of the tick's total, MPC ticks aside) and its MPC solve; the rest of the step is glue
    (Python around the native calls, the plant's sensor reading and PD, info) -- the share the
    native seam is meant to remove. The step's time is the median of (step - its solve) plus the
    solve statistic, steps and bare mj_steps timed in this thread's CPU time (the time other
    processes hold the core is not counted): robust to other processes' load (its cache misses
    stay) and to the solve's spread (which is solver work, not glue). With the mean solve, a
    solve's varying iterations (the footsteps DDP's most) count as work in both.
    """
    rest = float(np.median(r["step_cpu"] - r["solve"]))
    out = []
    for stat in (np.median, np.mean):
        solve = float(stat(r["solve"]))
        out.append(_work_per_step(r, bare, stat) / (rest + solve))
    return out[0], out[1]


def python_share(r: dict) -> float:
    """Return the share of an episode's env step spent in Python around its native call (NaN: no one-call step).

    As :func:`ceiling_ratios`' step time: per-step medians in thread CPU time.
    """
    if np.isnan(r["python_cpu"]).all():
        return math.nan
    step = float(np.median(r["step_cpu"] - r["solve"])) + float(np.median(r["solve"]))
    return float(np.median(r["python_cpu"])) / step


def _work_per_step(r: dict, bare: float, solve_stat=np.median) -> float:
    """Seconds of unavoidable work per env step: bare mj_steps + median tick blocks + ``solve_stat`` MPC solve."""
    n = r["ticks_per_step"]
    return n * r["substeps_per_tick"] * bare + n * float(np.median(r["ticks"]["total"])) + float(solve_stat(r["solve"]))


if __name__ == "__main__":
    main()
