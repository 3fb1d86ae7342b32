"""Benchmark: the Rerun recorder's cost as a share of an episode's wall time, in one run.

The same seeded episode (``solo_gym.rollout.run_episode``: a scenario's first case, an MPC
variant, zero residuals or a policy) runs with and without a :class:`solo_gym.recorder.RerunRecorder`
saving to a temporary ``.rrd``, alternating, ``--repeats`` times; each figure is the median over
the rounds of the recorded round against the plain one next to it (robust to a machine whose
load changes while it runs). A first pair of rounds warms up and is not counted: the process's
first env and first recorder pay one-time costs (imports, MuJoCo's and rerun's first calls) that
no later episode pays.
Two shares are printed: of the whole call (env construction, the episode, the recorder's static
meshes and its final flush at close), and of the episode loop alone (``timing["wall_time"]``:
the per-step buffering and the column sends every ``flush_every`` steps). Both include Rerun's
background encoding and writing threads competing for the cores; a third figure, the
recorder's own work measured inside (its step minus the env step it wraps), does not. The stack runs on the native
backend unless ``--backend python`` (the variable ``SOLO_GYM_BACKEND`` is set for this process).
The target: at most 5 % of the episode.

Usage: python scripts/bench_recorder.py [--controller linear|nonlinear|footsteps] [--scenario straight]
       [--duration S] [--repeats R] [--warmup W] [--backend native|python] [--policy PATH] [--every K]
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time

import gymnasium as gym

TARGET_SHARE = 0.05  # the recorder's cost, share of an episode's wall time


class _Timed(gym.Wrapper):
    """Accumulate the wall time spent in the wrapped env's step and reset."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.seconds = 0.0

    def step(self, action):
        start = time.perf_counter()
        out = self.env.step(action)
        self.seconds += time.perf_counter() - start
        return out

    def reset(self, **kwargs):
        start = time.perf_counter()
        out = self.env.reset(**kwargs)
        self.seconds += time.perf_counter() - start
        return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--controller", default="linear", help="MPC variant (default linear)")
    parser.add_argument("--scenario", default="straight", help="scenario, its first case (default straight)")
    parser.add_argument("--duration", type=float, default=5.0, help="seconds of simulated time (default 5)")
    parser.add_argument("--repeats", type=int, default=5, help="alternating rounds, median kept (default 5)")
    parser.add_argument("--backend", default="native", choices=("native", "python"), help="stack backend")
    parser.add_argument("--policy", help="a footstep policy setting the residuals (default: none)")
    parser.add_argument("--every", type=int, default=1, help="the recorder logs every K-th step (default 1)")
    parser.add_argument("--warmup", type=int, default=1, help="pairs of rounds run first, not counted (default 1)")
    args = parser.parse_args()
    os.environ["SOLO_GYM_BACKEND"] = args.backend  # before any stack is built

    from solo_gym.episodes import scenario_cases
    from solo_gym.recorder import RerunRecorder
    from solo_gym.rollout import run_episode

    spec = scenario_cases(args.scenario, 0, duration=args.duration)[0].spec
    rounds: list[dict[str, tuple[float, float, float]]] = []  # per round: name -> (call, loop, loop outside env)
    size = 0
    backend = None
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "bench.rrd")
        timed: list[_Timed] = []

        def plain(env):
            timed.append(_Timed(env))
            return timed[-1]

        def recorded(env):
            return RerunRecorder(plain(env), path=path, every=args.every)

        for round_ in range(args.warmup + args.repeats):
            this = {}
            for name, wrapper in (("plain", plain), ("recorded", recorded)):
                start = time.perf_counter()
                result = run_episode(
                    spec, args.controller, keep_series=False, wrap=wrapper, visual_meshes=True, policy=args.policy
                )
                call = time.perf_counter() - start
                loop = result.timing["wall_time"]
                this[name] = (call, loop, loop - timed[-1].seconds)
                backend = result.backend
            if round_ >= args.warmup:
                rounds.append(this)
            size = os.path.getsize(path)
            os.remove(path)

    def median(values) -> float:
        return float(statistics.median(values))

    share_call = median(r["recorded"][0] / r["plain"][0] - 1.0 for r in rounds)
    share_loop = median(r["recorded"][1] / r["plain"][1] - 1.0 for r in rounds)
    own = [(r["recorded"][2] - r["plain"][2]) for r in rounds]  # the recorder's own seconds in the loop
    share_own = median(o / r["plain"][1] for o, r in zip(own, rounds, strict=True))
    steps = round(spec.duration / 0.02)
    print(
        f"controller={args.controller} scenario={args.scenario} duration={spec.duration:g} s ({steps} steps) "
        f"backend={backend} repeats={args.repeats} (+{args.warmup} warm-up) every={args.every} "
        f"policy={args.policy or 'none'}"
    )
    print(f"{'episode loop without recorder':<36} {median(r['plain'][1] for r in rounds):8.3f} s (median)")
    print(f"{'episode loop with recorder':<36} {median(r['recorded'][1] for r in rounds):8.3f} s")
    print(f"{'whole call without recorder':<36} {median(r['plain'][0] for r in rounds):8.3f} s (construction, close)")
    print(f"{'whole call with recorder':<36} {median(r['recorded'][0] for r in rounds):8.3f} s")
    print(f"{'recorder share of the episode loop':<36} {share_loop:8.1%}")
    print(
        f"{'recorder work measured inside':<36} {share_own:8.1%} of the loop = {median(own) / steps * 1e6:.0f} us/step"
    )
    print(f"{'recorder share of the whole call':<36} {share_call:8.1%} (target <= {TARGET_SHARE:.0%})")
    print(f"{'.rrd size':<36} {size / 1e6:8.2f} MB = {size / 1e3 / spec.duration:6.1f} kB per simulated second")


if __name__ == "__main__":
    main()
