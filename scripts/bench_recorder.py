"""Benchmark: the Rerun recorder's cost as a share of an episode's wall time, in one run.

The same seeded episode (``solo_gym.rollout.run_episode``: a scenario's first case, an MPC
variant, zero residuals or a policy) runs with and without a :class:`solo_gym.recorder.RerunRecorder`
saving to a temporary ``.rrd``, interleaved ``--repeats`` times (plain then recorded, then
recorded then plain, ...: a machine whose speed drifts while it runs weighs on both alike);
each figure is the median over the rounds of the recorded episode against the plain one next
to it, printed with the range of the middle half of the rounds (how far one round is to be
trusted). A first pair of rounds warms up and is not counted: the process's first env and first
recorder pay one-time costs (imports, MuJoCo's and rerun's first calls) that no later episode pays.

The figures:

- the wall time of the whole call (env construction, the episode, the recorder's construction
  with its layout, styles and meshes, and its close with the final send and write): the
  target, at most 5 %;
- the CPU time of the whole call, all threads of the process (``time.process_time``): the
  same work, Rerun's background encoding and writing threads included, but not the time the
  process waits for a core; on a machine loaded by other work it moves far less than the wall
  time, which then also measures the load;
- the wall time of the episode loop alone (``timing["wall_time"]``: the per-step buffering and
  the column sends every ``flush_every`` steps);
- the recorder's CPU time measured inside, as a share of the plain call's main thread
  (``time.thread_time``): on the main thread its construction, its step and reset minus the
  env's it wraps and its close, plus the CPU time the recorded call spent in the other threads
  beyond the plain one's (Rerun's encoding and writing); split per part. Of all figures the
  one that a loaded machine moves least.

The stack runs on the native backend unless ``--backend python`` (the variable
``SOLO_GYM_BACKEND`` is set for this process). Run it under the shared lock of the timing
scripts (``flock /tmp/solo_bench.lock python scripts/bench_recorder.py``).

``--json`` prints the figures as one JSON object on stdout (the table goes to stderr), with each counted
round's episode metrics, plain and recorded: the recorder only watches, so they are the same.

Usage: python scripts/bench_recorder.py [--controller linear|nonlinear|footsteps] [--scenario straight]
       [--duration S] [--repeats R] [--warmup W] [--backend native|python] [--policy PATH] [--every K] [--json]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import statistics
import sys
import tempfile
import time

import gymnasium as gym
import numpy as np

TARGET_SHARE = 0.05  # the recorder's cost, share of an episode's wall time
CLOCK = time.thread_time  # the recorder's own work: CPU time of the main thread


class _Timed(gym.Wrapper):
    """Accumulate the CPU time of this thread spent in the wrapped env's step, reset and close."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.steps = 0.0
        self.closing = 0.0

    def step(self, action):
        start = CLOCK()
        out = self.env.step(action)
        self.steps += CLOCK() - start
        return out

    def reset(self, **kwargs):
        start = CLOCK()
        out = self.env.reset(**kwargs)
        self.steps += CLOCK() - start
        return out

    def close(self):
        start = CLOCK()
        self.env.close()
        self.closing += CLOCK() - start


def _quartiles(values: list[float]) -> tuple[float, float, float]:
    """Return the lower quartile, the median and the upper quartile of ``values``."""
    q1, q2, q3 = np.percentile(values, [25, 50, 75])
    return float(q1), float(q2), float(q3)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--controller", default="linear", help="MPC variant (default linear)")
    parser.add_argument("--scenario", default="straight", help="scenario, its first case (default straight)")
    parser.add_argument("--duration", type=float, help="seconds of simulated time (default: the scenario's, 11 s)")
    parser.add_argument("--repeats", type=int, default=9, help="interleaved rounds, median kept (default 9)")
    parser.add_argument("--backend", default="native", choices=("native", "python"), help="stack backend")
    parser.add_argument("--policy", help="a footstep policy setting the residuals (default: none)")
    parser.add_argument("--every", type=int, default=1, help="the recorder logs every K-th step (default 1)")
    parser.add_argument("--warmup", type=int, default=1, help="pairs of rounds run first, not counted (default 1)")
    parser.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    args = parser.parse_args()
    if args.repeats < 1 or args.warmup < 0:
        parser.error(f"expected --repeats >= 1 and --warmup >= 0, got {args.repeats} and {args.warmup}")
    os.environ["SOLO_GYM_BACKEND"] = args.backend  # before any stack is built

    from solo_gym.episodes import scenario_cases
    from solo_gym.recorder import RerunRecorder
    from solo_gym.rollout import run_episode

    spec = scenario_cases(args.scenario, 0, duration=args.duration)[0].spec
    rounds: list[dict[str, float]] = []
    size = 0
    backend = None
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "bench.rrd")

        def one(recorded: bool) -> dict[str, float]:
            """Run the episode once; return its wall times (s) and, recorded, the recorder's own parts."""
            nonlocal backend
            parts: dict[str, float] = {}
            wrappers: list[_Timed] = []

            def wrap(env):
                inner = _Timed(env)
                if not recorded:
                    return inner
                start = CLOCK()
                recorder = RerunRecorder(inner, path=path, every=args.every)
                parts["construction"] = CLOCK() - start
                wrappers.extend([inner, _Timed(recorder)])
                return wrappers[-1]

            wall, cpu, thread = time.perf_counter(), time.process_time(), CLOCK()
            result = run_episode(
                spec, args.controller, keep_series=False, wrap=wrap, visual_meshes=True, policy=args.policy
            )
            out: dict = {
                "call": time.perf_counter() - wall,
                "cpu": time.process_time() - cpu,
                "thread": CLOCK() - thread,
                "loop": result.timing["wall_time"],
                **parts,
            }
            if recorded:
                inner, outer = wrappers
                out["steps"] = outer.steps - inner.steps
                out["close"] = outer.closing - inner.closing
            backend = result.backend
            out["metrics"] = result.metrics
            return out

        for round_ in range(args.warmup + args.repeats):
            order = (False, True) if round_ % 2 == 0 else (True, False)
            this = {}
            for recorded in order:
                this["recorded" if recorded else "plain"] = one(recorded)
            if round_ >= args.warmup:
                rounds.append(this)
            size = os.path.getsize(path)
            os.remove(path)

    steps = round(spec.duration / 0.02)

    def share(key: str) -> tuple[float, float, float]:
        return _quartiles([r["recorded"][key] / r["plain"][key] - 1.0 for r in rounds])

    def own(key: str) -> tuple[float, float, float]:
        return _quartiles([r["recorded"][key] / r["plain"]["thread"] for r in rounds])

    def median(side: str, key: str) -> float:
        return float(statistics.median(r[side][key] for r in rounds))

    def spread(q: tuple[float, float, float]) -> str:
        return f"{q[1]:7.1%}  (middle half of the rounds {q[0]:.1%} .. {q[2]:.1%})"

    for r in rounds:
        rec, plain = r["recorded"], r["plain"]
        rec["own"] = rec["construction"] + rec["steps"] + rec["close"]
        rec["other"] = (rec["cpu"] - rec["thread"]) - (plain["cpu"] - plain["thread"])  # Rerun's threads
        rec["total"] = rec["own"] + rec["other"]
    # --json: the table on stderr, the figures on stdout
    with contextlib.redirect_stdout(sys.stderr) if args.json else contextlib.nullcontext():
        print(
            f"controller={args.controller} scenario={args.scenario} duration={spec.duration:g} s ({steps} steps) "
            f"backend={backend} repeats={args.repeats} (+{args.warmup} warm-up) every={args.every} "
            f"policy={args.policy or 'none'}"
        )
        for key, name in (("call", "whole call"), ("loop", "episode loop"), ("cpu", "CPU time")):
            label = f"{name} without / with recorder"
            print(f"{label:<40} {median('plain', key):6.3f} s / {median('recorded', key):.3f} s")
        print(f"{'recorder share of the whole call':<40} {spread(share('call'))}  target <= {TARGET_SHARE:.0%}")
        print(f"{'  of its CPU time (all threads)':<40} {spread(share('cpu'))}")
        print(f"{'  of the episode loop':<40} {spread(share('loop'))}")
        print(f"{'recorder CPU measured inside':<40} {spread(own('total'))}  of the plain call's main thread")
        per_step = median("recorded", "steps") / (steps + 1) * 1e6  # the reset's row too
        print(f"{'  construction (layout, styles, meshes)':<40} {own('construction')[1]:7.1%}")
        print(f"{'  steps and reset':<40} {own('steps')[1]:7.1%}  = {per_step:.0f} us per logged step")
        print(f"{'  close (final send, write)':<40} {own('close')[1]:7.1%}")
        print(f"{'  other threads (Rerun: encode, write)':<40} {own('other')[1]:7.1%}")
        print(f"{'.rrd size':<40} {size / 1e6:6.2f} MB = {size / 1e3 / spec.duration:6.1f} kB per simulated second")
    if args.json:
        figures = {
            "controller": args.controller,
            "scenario": args.scenario,
            "duration": spec.duration,
            "backend": backend,
            "repeats": args.repeats,
            "seconds": {side: {k: median(side, k) for k in ("call", "loop", "cpu")} for side in ("plain", "recorded")},
            "share": {k: share(k) for k in ("call", "cpu", "loop")},  # quartiles: lower, median, upper
            "own_share": {k: own(k) for k in ("total", "construction", "steps", "close", "other")},
            "us_per_logged_step": per_step,
            "rrd_bytes": size,
            "episode_metrics": [{side: r[side]["metrics"] for side in ("plain", "recorded")} for r in rounds],
        }
        print(json.dumps(figures))


if __name__ == "__main__":
    main()
