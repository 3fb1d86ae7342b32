"""Benchmark: cost of the Rerun recorder, env steps/s with and without it, in one run.

Two identical envs (same arguments, same seed, zero actions) run the same steps, alternating
step by step so both see the same machine load; the fastest of ``--repeats`` rounds is kept.
The recorded one saves to a temporary ``.rrd``; its step time includes the buffering and the
column sends (every ``flush_every`` steps and at each reset). Two figures: the ratio of the
step times (which also feels Rerun's background encoding/writing threads competing for the
cores), and the recorder's own time measured directly (recorded step minus its inner step).

Usage: python scripts/bench_recorder.py [--controller linear|nonlinear|footsteps|none]
       [--steps N] [--repeats R] [--every K]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import gymnasium as gym
import numpy as np

import solo_gym
from solo_gym.recorder import RerunRecorder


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


def interleaved(plain: gym.Env, recorded: gym.Env, timed: _Timed, n_steps: int) -> tuple[float, float, float]:
    """Run the same seeded rollout (zero actions) in both envs, alternating step by step.

    Return the wall times (s) of the plain env, of the recorded env and of the recorder's own
    work (the recorded env minus its inner env), resets included. Alternating single steps
    exposes both envs to the same machine load.
    """
    clock = time.perf_counter
    timed.seconds = 0.0
    t_plain = t_recorded = 0.0
    action = np.zeros(plain.action_space.shape)
    for env in (plain, recorded):
        start = clock()
        env.reset(seed=0)
        if env is plain:
            t_plain += clock() - start
        else:
            t_recorded += clock() - start
    for _ in range(n_steps):
        start = clock()
        _, _, terminated, truncated, _ = plain.step(action)
        if terminated or truncated:
            plain.reset()
        middle = clock()
        _, _, terminated, truncated, _ = recorded.step(action)
        if terminated or truncated:
            recorded.reset()
        t_plain += middle - start
        t_recorded += clock() - middle
    return t_plain, t_recorded, t_recorded - timed.seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--controller", default="linear", help="linear, nonlinear, footsteps or none")
    parser.add_argument("--command", default="straight", help="scenario (default straight)")
    parser.add_argument("--steps", type=int, default=250, help="env steps per round (default 250 = 5 s)")
    parser.add_argument("--repeats", type=int, default=3, help="interleaved rounds, fastest kept (default 3)")
    parser.add_argument("--every", type=int, default=1, help="recorder logs every K-th step (default 1)")
    args = parser.parse_args()
    controller = None if args.controller == "none" else args.controller

    def make() -> gym.Env:
        return gym.make(solo_gym.ENV_ID, controller=controller, command=args.command)

    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "bench.rrd")
        plain = make()
        timed = _Timed(make())
        recorded = RerunRecorder(timed, path=path, every=args.every)
        best_plain = best_recorded = best_own = float("inf")
        for _ in range(args.repeats):
            t_plain, t_recorded, t_own = interleaved(plain, recorded, timed, args.steps)
            best_plain, best_recorded, best_own = (
                min(best_plain, t_plain),
                min(best_recorded, t_recorded),
                min(best_own, t_own),
            )
        start = time.perf_counter()
        recorded.close()  # the last flush
        closing = time.perf_counter() - start
        size = os.path.getsize(path)
        plain.close()

    n = args.steps
    step_plain, step_recorded = best_plain / n, best_recorded / n
    own = best_own / n
    print(f"controller={args.controller} command={args.command} steps={n} repeats={args.repeats} every={args.every}")
    print(f"{'env step without recorder':<36} {step_plain * 1e3:8.3f} ms = {1 / step_plain:7.1f} steps/s")
    print(f"{'env step with recorder':<36} {step_recorded * 1e3:8.3f} ms = {1 / step_recorded:7.1f} steps/s")
    print(f"{'ratio with / without':<36} {step_recorded / step_plain:8.3f}")
    print(
        f"{'recorder overhead, measured inside':<36} {own * 1e3:8.3f} ms per step = {own / step_plain:6.1%} of a step"
    )
    print(f"{'final flush at close':<36} {closing * 1e3:8.3f} ms")
    seconds_simulated = args.repeats * n * 0.02
    print(f"{'.rrd size':<36} {size / 1e6:8.2f} MB = {size / 1e3 / seconds_simulated:6.1f} kB per simulated second")


if __name__ == "__main__":
    main()
