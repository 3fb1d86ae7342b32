"""Evaluate footstep policies on the named scenarios' episodes (held-out seeds), beside the MPC variants.

::

    python -m agents.evaluate --row linear+bc=agents/policies/bc_footsteps --scenarios push,straight,s-turn \
        --seeds 0,1 --out runs/eval_bc.jsonl
    python -m agents.evaluate --row linear --row footsteps ... (a plain variant)
    python -m agents.evaluate --summary runs/eval_bc.jsonl scripts/example_report/results.jsonl

A row is ``LABEL=POLICY_PATH`` (a policy on its base variant) or a variant name (zero residual);
``--k K`` overrides the heuristic's feedback gain of eq. 11 (the tuned-heuristic baseline, its
label gets ``@k=K``). Every finished episode is appended to ``--out`` (a JSON line with its
metrics); a rerun skips the done ones. Seeds must be held out (below
:data:`agents.envs.TRAINING_SEED_MIN`). ``--summary`` prints per row: push survival, tracking
RMSE per scenario and the paired difference against a reference row.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from multiprocessing import get_context
from typing import Any

import numpy as np

from agents.envs import episode_seeds_held_out
from solo_gym.episodes import run_episode, scenario_cases


def _episode(job) -> dict[str, Any]:
    label, variant, policy, k, scenario, case, spec_json, seed = job
    from solo_gym.episodes import EpisodeSpec

    spec = EpisodeSpec.from_dict(json.loads(spec_json))
    start = time.perf_counter()
    if k is None:
        result = run_episode(spec, variant, keep_series=False, policy=policy)
        metrics = result.metrics
    else:
        metrics = _episode_with_gain(spec, variant, policy, k)
    return {
        "row": label,
        "variant": variant,
        "policy": policy,
        "k": k,
        "scenario": scenario,
        "case": case,
        "seed": seed,
        "key": spec.key(label),
        "metrics": metrics,
        "wall_time": time.perf_counter() - start,
    }


def _episode_with_gain(spec, variant: str, policy, k: float) -> dict[str, Any]:
    """Run ``spec`` with the heuristic gain k changed; the metrics of run_episode."""
    return run_episode(replace(spec, k_feedback=float(k)), variant, keep_series=False, policy=policy).metrics


def parse_row(text: str, k: float | None) -> tuple[str, str, str | None]:
    """Return (label, variant, policy path) of a ``--row``."""
    if "=" in text:
        label, path = text.split("=", 1)
        from agents import load_policy

        variant = load_policy(path).controller
        return label + ("" if k is None else f"@k={k:g}"), variant, path
    if text not in ("linear", "nonlinear", "footsteps"):
        raise ValueError(f"a row is LABEL=POLICY_PATH or a variant (linear, nonlinear, footsteps), got {text!r}")
    return text + ("" if k is None else f"@k={k:g}"), text, None


def run(rows: list[str], scenarios: list[str], seeds: list[int], out: str, workers: int, k: float | None) -> int:
    """Run every (row, case, seed) not yet in ``out``; return how many ran."""
    episode_seeds_held_out(seeds)
    done = set()
    if os.path.isfile(out):
        with open(out) as f:
            done = {json.loads(line)["key"] for line in f if line.strip()}
    jobs = []
    for text in rows:
        label, variant, policy = parse_row(text, k)
        for scenario in scenarios:
            for seed in seeds:
                for case in scenario_cases(scenario, seed=seed):
                    if case.spec.key(label) not in done:
                        jobs.append((label, variant, policy, k, scenario, case.name, case.spec.to_json(), seed))
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    with open(out, "a") as f:
        if workers <= 1:
            results = map(_episode, jobs)
        else:
            pool = ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"))
            results = pool.map(_episode, jobs)
        for record in results:
            f.write(json.dumps(record) + "\n")
            f.flush()
    return len(jobs)


def _rows_of(files: list[str]) -> dict[str, list[dict]]:
    """Return row label -> records; the example report's records are keyed by their variant."""
    out: dict[str, list[dict]] = defaultdict(list)
    for file in files:
        with open(file) as f:
            for line in f:
                if not line.strip():
                    continue
                record = json.loads(line)
                if "row" not in record:  # a compare results.jsonl
                    record = {
                        "row": record["variant"],
                        "scenario": record["scenario"],
                        "case": record["case"],
                        "seed": record["spec"]["seed"],
                        "metrics": record["metrics"],
                    }
                out[record["row"]].append(record)
    return out


def mcnemar_p(b: int, c: int) -> float:
    """Return the two-sided exact McNemar p-value of b vs c discordant pairs (binomial, p = 1/2)."""
    n = b + c
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(min(b, c) + 1)) / 2**n
    return min(1.0, 2.0 * tail)


def summary(files: list[str], reference: str | None = None, seeds: list[int] | None = None) -> str:
    """Return a markdown table per row: push survival, tracking RMSE per scenario, paired diffs."""
    rows = _rows_of(files)
    if seeds is not None:
        rows = {k: [r for r in v if r["seed"] in seeds] for k, v in rows.items()}
    by_case = {
        label: {(r["scenario"], r["case"], r["seed"]): r["metrics"] for r in recs} for label, recs in rows.items()
    }
    lines = [
        "| row | push survived | straight vx RMSE | straight 0.8 m/s osc | s-turn vx RMSE | s-turn wz RMSE "
        "| outdoor survived | outdoor vx RMSE |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]

    def mean(label, scenario, key):
        values = [m[key] for (s, _, _), m in by_case[label].items() if s == scenario and m.get(key) is not None]
        return f"{np.mean(values):.4f}" if values else "–"

    def survived(label, scenario):
        cases = [m for (s, _, _), m in by_case[label].items() if s == scenario]
        return f"{sum(not m['fell'] for m in cases)}/{len(cases)}" if cases else "–"

    for label in sorted(by_case):
        lines.append(
            f"| {label} | {survived(label, 'push')} | {mean(label, 'straight', 'rmse_vx')} "
            f"| {mean(label, 'straight', 'osc_vx_hold')} | {mean(label, 's-turn', 'rmse_vx')} "
            f"| {mean(label, 's-turn', 'rmse_wz')} | {survived(label, 'outdoor')} "
            f"| {mean(label, 'outdoor', 'rmse_vx')} |"
        )
    if reference is not None and reference in by_case:
        lines += ["", f"Paired against {reference} (same cases and seeds):", ""]
        lines += [
            "| row | push: both survive | only row | only ref | neither | McNemar exact p |",
            "| --- | --- | --- | --- | --- | --- |",
        ]
        ref = by_case[reference]
        for label in sorted(by_case):
            if label == reference:
                continue
            common = [c for c in by_case[label] if c in ref and c[0] == "push"]
            counts = [0, 0, 0, 0]
            for c in common:
                a, b = not by_case[label][c]["fell"], not ref[c]["fell"]
                counts[0 if a and b else 1 if a else 2 if b else 3] += 1
            if common:
                p = mcnemar_p(counts[1], counts[2])
                lines.append(f"| {label} | {counts[0]} | {counts[1]} | {counts[2]} | {counts[3]} | {p:.3g} |")
    return "\n".join(lines)


def speed_hold(row: str, target: float = 1.2, seed: int = 0, k: float | None = None) -> dict[str, Any]:
    """Ramp (1 -> 6 s) to ``target`` m/s forward on flat ground, hold 3 s; return when it fell (None: held).

    The stack's command limit is raised to the target (``StackConfig.command_limits``).
    """
    from agents import load_policy
    from agents.envs import TrainingEpisode, make_spec_env
    from solo_gym.commands import KnotCommand
    from solo_gym.episodes import EpisodeSpec

    episode_seeds_held_out([seed])
    label, variant, path = parse_row(row, k)
    policy = None if path is None else load_policy(path)
    duration = 9.0
    command = KnotCommand(
        name="ramp",
        times=np.array([0.0, 1.0, 6.0]),
        values=np.array([[0, 0, 0], [0, 0, 0], [target, 0, 0]]),
        duration=duration,
    )
    spec = EpisodeSpec(seed=seed, command="random", duration=duration, k_feedback=None if k is None else float(k))
    env = make_spec_env(TrainingEpisode(spec, command, (max(target, 1.0), 0.5, 1.2)), variant)
    obs, info = env.reset()
    errors = []
    fall = None
    while True:
        action = policy(obs) if policy is not None else np.zeros(8)
        obs, _, terminated, truncated, info = env.step(action)
        if info["time"] >= 6.0:
            errors.append(info["base_velocity"][0] - info["command"][0])
        if terminated:
            fall = info["time"]
            break
        if truncated:
            break
    env.close()
    rmse = float(np.sqrt(np.mean(np.square(errors)))) if errors else None
    return {"row": label, "target": target, "seed": seed, "fall_time": fall, "hold_vx_rmse": rmse}


def gain_fit(obs: np.ndarray, actions: np.ndarray, valid: np.ndarray | None = None, scale: float = 0.05) -> dict:
    """Fit residual offsets (m) against the velocity error v - v_ref (m/s): is it only a feedback gain?

    Pools the x and y offsets of every foot (valid entries only) and fits offset = k · error + c
    by least squares, for the instantaneous estimated velocity and for its gait-period mean
    (eq. 11's v). Returns k (s, to compare with eq. 11's k), c and the R² of each fit.
    """
    from solo_gym.footstep_obs import FOOTSTEP_OBS_LAYOUT as L

    command = obs[:, L["command"]][:, :2]
    out = {}
    for name, velocity in (("instant", obs[:, L["base_linvel"]][:, :2]), ("gait_mean", obs[:, L["base_linvel_avg"]])):
        error = velocity - command
        xs, ys = [], []
        for axis in (0, 1):
            offsets = actions[:, axis::2] * scale  # (n, 4) this axis of every foot
            mask = np.ones_like(offsets, bool) if valid is None else valid[:, axis::2]
            xs.append(np.broadcast_to(error[:, axis : axis + 1], offsets.shape)[mask])
            ys.append(offsets[mask])
        x, y = np.concatenate(xs), np.concatenate(ys)
        design = np.stack([x, np.ones_like(x)], axis=1)
        (k, c), *_ = np.linalg.lstsq(design, y, rcond=None)
        residual = y - design @ np.array([k, c])
        r2 = 1.0 - float(residual @ residual) / float(((y - y.mean()) ** 2).sum())
        out[name] = {"k": float(k), "c": float(c), "r2": r2}
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m agents.evaluate", description=__doc__.split("\n\n")[0])
    parser.add_argument("--row", action="append", default=[], help="LABEL=POLICY_PATH or a variant name")
    parser.add_argument("--scenarios", default="push,straight,s-turn")
    parser.add_argument("--seeds", default="0,1", help="held-out seeds, comma-separated")
    parser.add_argument("--out", help="results JSON lines (appended; a rerun resumes)")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--k", type=float, help="heuristic feedback gain of eq. 11 (s) for these rows")
    parser.add_argument("--summary", nargs="+", metavar="JSONL", help="print the tables of these results")
    parser.add_argument("--reference", help="row to pair against in the summary")
    parser.add_argument("--speed", type=float, help="run the top-speed ramp to this speed (m/s) per row instead")
    args = parser.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",") if s]
    if args.summary:
        print(summary(args.summary, args.reference, seeds))
        return 0
    if args.speed is not None:
        for row in args.row:
            for seed in seeds:
                result = speed_hold(row, args.speed, seed, args.k)
                print(json.dumps(result))
                if args.out:
                    with open(args.out, "a") as f:
                        f.write(json.dumps(result) + "\n")
        return 0
    if not args.row or not args.out:
        parser.error("give --row (one or more) and --out, or --summary")
    n = run(args.row, [s for s in args.scenarios.split(",") if s], seeds, args.out, args.workers, args.k)
    print(f"{n} episodes run into {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
