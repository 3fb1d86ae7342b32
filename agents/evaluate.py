"""Evaluate footstep policies on the named scenarios' episodes (held-out seeds), beside the MPC variants.

::

    python -m agents.evaluate --row linear+bc=agents/policies/bc_footsteps --scenarios push,straight,s-turn \
        --seeds 0,1 --out runs/eval_bc.jsonl
    python -m agents.evaluate --row linear --row footsteps ... (a plain variant)
    python -m agents.evaluate --summary runs/eval_bc.jsonl scripts/example_report/results.jsonl

A row is ``LABEL=POLICY_PATH`` (a policy on its base variant), a variant name (zero residual)
or ``VARIANT@k=K``: the heuristic's feedback gain of eq. 11 set to K s (the tuned-heuristic
baseline; ``--k K`` does the same for every row). Besides the named scenarios, ``top-speed`` is
the flat-ground ramp (1 → 6 s) to ``--top-speed`` m/s (default 1.2) held 3 s, with the command
limit raised (:func:`speed_hold`). Every finished episode is appended to ``--out`` (a JSON line
with its spec and metrics); a rerun skips the done ones. Seeds must be held out (below
:data:`agents.envs.TRAINING_SEED_MIN`).

``--summary`` prints per row: push survival, tracking RMSE per scenario and McNemar pairs
against ``--reference``; ``--paired`` prints the paired statistics over seeds instead: per row
the mean ± 95 % Student-t interval over seeds of each metric, and, against each reference row,
the paired difference per seed with its interval (:func:`solo_gym.metrics.paired_difference`,
the compare report's) and for the pushes the exact McNemar p over the same cases::

    python -m agents.evaluate --paired runs/eval.jsonl --reference linear,footsteps --seeds 0,1,2,3,4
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

from agents.envs import TRAINING_SEED_MIN, episode_seeds_held_out
from solo_gym.episodes import scenario_cases
from solo_gym.rollout import run_episode

TOP_SPEED = "top-speed"  # the ramp-and-hold pseudo-scenario of speed_hold
TOP_SPEED_RAMP = (1.0, 6.0)  # seconds: at rest, then a smooth ramp to the target between these times
TOP_SPEED_HOLD = 3.0  # seconds held at the target


def _episode(job) -> dict[str, Any]:
    label, variant, policy, k, scenario, case, spec_json, seed = job
    from solo_gym.episodes import EpisodeSpec

    spec = EpisodeSpec.from_dict(json.loads(spec_json))
    start = time.perf_counter()
    if scenario == TOP_SPEED:
        metrics = _speed_hold_metrics(spec, variant, policy, float(case.split("=")[1]))
    elif k is None:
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
        "key": _key(spec, label, scenario, case),
        "spec": json.loads(spec_json),
        "metrics": metrics,
        "wall_time": time.perf_counter() - start,
    }


def _episode_with_gain(spec, variant: str, policy, k: float) -> dict[str, Any]:
    """Run ``spec`` with the heuristic gain k changed; the metrics of run_episode."""
    return run_episode(replace(spec, k_feedback=float(k)), variant, keep_series=False, policy=policy).metrics


def _key(spec, label: str, scenario: str, case: str) -> str:
    return spec.key(label) if scenario != TOP_SPEED else spec.key(f"{label}|{case}")


def parse_row(text: str, k: float | None = None) -> tuple[str, str, str | None, float | None]:
    """Return (label, variant, policy path, heuristic gain k or None) of a ``--row``.

    ``VARIANT@k=K`` sets the gain of that row (``k``, the ``--k`` option, is the default of every row).
    """
    if "=" in text and not text.split("=", 1)[0].endswith("@k"):
        label, path = text.split("=", 1)
        from agents import load_policy

        variant = load_policy(path).controller
        return label + ("" if k is None else f"@k={k:g}"), variant, path, k
    name = text
    if "@k=" in text:
        name, value = text.split("@k=", 1)
        try:
            k = float(value)
        except ValueError:
            raise ValueError(f"a row's gain is VARIANT@k=SECONDS, got {text!r}") from None
    if name not in ("linear", "nonlinear", "footsteps"):
        raise ValueError(
            f"a row is LABEL=POLICY_PATH, a variant (linear, nonlinear, footsteps) or VARIANT@k=K, got {text!r}"
        )
    return name + ("" if k is None else f"@k={k:g}"), name, None, k


def top_speed_spec(seed: int, target: float, k: float | None = None):
    """Return the spec of the top-speed episode (its command is :func:`top_speed_command`)."""
    from solo_gym.episodes import EpisodeSpec

    duration = TOP_SPEED_RAMP[1] + TOP_SPEED_HOLD
    return EpisodeSpec(seed=seed, command="random", duration=duration, k_feedback=None if k is None else float(k))


def top_speed_command(target: float):
    """Return the top-speed profile: at rest until 1 s, a smooth ramp to ``target`` m/s at 6 s, held 3 s."""
    from solo_gym.commands import KnotCommand

    return KnotCommand(
        name="ramp",
        times=np.array([0.0, *TOP_SPEED_RAMP]),
        values=np.array([[0, 0, 0], [0, 0, 0], [target, 0, 0]], dtype=float),
        duration=TOP_SPEED_RAMP[1] + TOP_SPEED_HOLD,
    )


# The sensors of the evaluation episodes: the model cards' tables were evaluated with the
# simulator's sensors read exactly, before Solo-12's sensors became the scenarios' default
# (solo_gym.episodes.SENSOR_MODELS); "ideal" keeps those tables reproducible.
EVALUATION_SENSORS = "ideal"


def _cases(
    scenario: str, seed: int, k: float | None, top_speed: float, push_forces: tuple[float, ...] | None = None
) -> list[tuple[str, Any]]:
    """Return (case name, spec) of a scenario's episodes for one seed (top-speed: one ramp).

    ``push_forces``: a part of the push grid (its cases are the full grid's, same specs).
    """
    if scenario == TOP_SPEED:
        return [(f"target={top_speed:g}", top_speed_spec(seed, top_speed, k))]
    forces = push_forces if scenario == "push" else None
    cases = scenario_cases(scenario, seed=seed, push_forces=forces, sensors=EVALUATION_SENSORS)
    return [(case.name, case.spec) for case in cases]


def run(
    rows: list[str],
    scenarios: list[str],
    seeds: list[int],
    out: str,
    workers: int,
    k: float | None = None,
    top_speed: float = 1.2,
    validation: bool = False,
    push_forces: tuple[float, ...] | None = None,
) -> int:
    """Run every (row, case, seed) not yet in ``out``; return how many ran.

    ``validation``: the seeds are validation ones (choosing a checkpoint, diagnosing), which must
    lie in the training range (>= TRAINING_SEED_MIN) so they never touch the evaluation seeds.
    """
    if validation:
        if any(s < TRAINING_SEED_MIN for s in seeds):
            raise ValueError(
                f"validation seeds must be >= {TRAINING_SEED_MIN} (evaluation seeds lie below), got {seeds}"
            )
    else:
        episode_seeds_held_out(seeds)
    done = set()
    if os.path.isfile(out):
        with open(out) as f:
            done = {json.loads(line)["key"] for line in f if line.strip()}
    jobs = []
    parsed = [parse_row(text, k) for text in rows]
    for scenario in scenarios:  # scenario by scenario: a stopped run has whole scenarios for every row
        for seed in seeds:
            for label, variant, policy, row_k in parsed:
                for name, spec in _cases(scenario, seed, row_k, top_speed, push_forces):
                    if _key(spec, label, scenario, name) not in done:
                        jobs.append((label, variant, policy, row_k, scenario, name, spec.to_json(), seed))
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
    """Return row label -> records; the example report's records are keyed by their variant.

    An episode (row, scenario, case, seed) found in several files counts once (the first).
    """
    out: dict[str, list[dict]] = defaultdict(list)
    seen: set[tuple] = set()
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
                episode = (record["row"], record["scenario"], record["case"], record["seed"])
                if episode not in seen:
                    seen.add(episode)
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


# --- paired statistics over seeds ------------------------------------------------------------
# (scenario, metric, column title); push survival is counted per seed, top-speed survival in s.
PAIRED_COLUMNS = (
    ("push", "survived", "push survived / seed"),
    ("straight", "rmse_vx", "straight vx RMSE"),
    ("straight", "osc_vx_hold", "straight 0.8 m/s osc"),
    ("s-turn", "rmse_vx", "s-turn vx RMSE"),
    ("s-turn", "rmse_wz", "s-turn wz RMSE"),
    ("outdoor", "rmse_vx", "outdoor vx RMSE"),
    (TOP_SPEED, "survived_time", "top-speed time standing (s, of 9)"),
)


def per_seed(records: list[dict], scenario: str, name: str, seeds: list[int]) -> list[float | None]:
    """Return one value per seed of a row's records: the metric's mean over the seed's cases.

    ``survived`` counts the seed's episodes that did not fall (pushes: ``push_survived``).
    """
    out: list[float | None] = []
    for seed in seeds:
        cases = [r["metrics"] for r in records if r["scenario"] == scenario and r["seed"] == seed]
        if not cases:
            out.append(None)
        elif name == "survived":
            out.append(float(sum(bool(m.get("push_survived", not m["fell"])) for m in cases)))
        else:
            values = [m.get(name) for m in cases if m.get(name) is not None]
            out.append(float(np.mean(values)) if values else None)
    return out


def _paired_push(a: list[dict], b: list[dict], seeds: list[int]) -> tuple[int, int, int, int]:
    """Return (both, only a, only b, neither) survived over the push cases both rows ran."""
    survived_a = {(r["case"], r["seed"]): r["metrics"]["push_survived"] for r in a if r["scenario"] == "push"}
    counts = [0, 0, 0, 0]
    for r in b:
        key = (r["case"], r["seed"])
        if r["scenario"] == "push" and r["seed"] in seeds and key in survived_a:
            x, y = bool(survived_a[key]), bool(r["metrics"]["push_survived"])
            counts[0 if x and y else 1 if x else 2 if y else 3] += 1
    return counts[0], counts[1], counts[2], counts[3]


def paired_summary(
    files: list[str], references: list[str], seeds: list[int], push_forces: tuple[float, ...] | None = None
) -> str:
    """Return markdown: per row the mean ± 95 % CI over seeds, then paired differences per reference.

    Intervals are Student-t over the seeds (:func:`solo_gym.metrics.mean_ci` and
    :func:`solo_gym.metrics.paired_difference`, as in the compare report); the push pairs also
    get the exact McNemar p over the same (case, seed) episodes.
    """
    from solo_gym.episodes import parse_push_case
    from solo_gym.metrics import mean_ci, paired_difference

    def kept(r: dict) -> bool:
        if r["seed"] not in seeds:
            return False
        return r["scenario"] != "push" or push_forces is None or parse_push_case(r["case"])[0] in push_forces

    rows = {label: [r for r in recs if kept(r)] for label, recs in _rows_of(files).items()}
    rows = {label: recs for label, recs in rows.items() if recs}

    def present(scenario: str, name: str) -> bool:
        return any(
            r["scenario"] == scenario and (name == "survived" or name in r["metrics"]) for v in rows.values() for r in v
        )

    columns = [(s, n, t) for s, n, t in PAIRED_COLUMNS if present(s, n)]
    head = "| row | " + " | ".join(t for _, _, t in columns) + " |"
    rule = "| --- |" + " --- |" * len(columns)
    grid = "" if push_forces is None else f"; pushes of {', '.join(f'{f:g}' for f in push_forces)} N only"
    lines = [f"Seeds {','.join(map(str, seeds))}: mean ± 95 % CI over seeds{grid}.", "", head, rule]
    for label in sorted(rows):
        cells = [mean_ci(per_seed(rows[label], s, n, seeds)).format(3) for s, n, _ in columns]
        held = [r for r in rows[label] if r["scenario"] == TOP_SPEED]
        if held and columns[-1][0] == TOP_SPEED:
            cells[-1] += f" (held {sum(not r['metrics']['fell'] for r in held)}/{len(held)})"
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    for reference in references:
        if reference not in rows:
            continue
        lines += [
            "",
            f"Paired against {reference}: row − {reference} per seed, mean ± 95 % CI (relative to "
            f"{reference}'s mean); pushes: both / only row / only {reference} / neither, exact McNemar p.",
            "",
        ]
        lines += [head + " push pairs (McNemar p) |", rule + " --- |"]
        ref = rows[reference]
        for label in sorted(rows):
            if label == reference:
                continue
            cells = []
            for s, n, _ in columns:
                a, b = per_seed(ref, s, n, seeds), per_seed(rows[label], s, n, seeds)
                diff = paired_difference(a, b)
                base = mean_ci(a).mean
                rel = f" ({100 * diff.mean / base:+.0f} %)" if diff.n and base and n != "survived" else ""
                star = " *" if diff.excludes_zero else ""
                cells.append(diff.format(3) + rel + star)
            both, only_row, only_ref, neither = _paired_push(rows[label], ref, seeds)
            pairs = "–"
            if both + only_row + only_ref + neither:
                pairs = f"{both}/{only_row}/{only_ref}/{neither} (p = {mcnemar_p(only_row, only_ref):.2g})"
            lines.append(f"| {label} | " + " | ".join(cells) + f" | {pairs} |")
    lines += ["", "\\* the interval excludes 0."]
    return "\n".join(lines)


def _speed_hold_metrics(spec, variant: str, policy, target: float) -> dict[str, Any]:
    """Play the top-speed spec; return fell, fall_time (s, None: held), survived_time and hold_vx_rmse."""
    from agents import load_policy
    from agents.envs import TrainingEpisode, make_spec_env

    if isinstance(policy, str):
        policy = load_policy(policy)
    env = make_spec_env(TrainingEpisode(spec, top_speed_command(target), (max(target, 1.0), 0.5, 1.2)), variant)
    obs, info = env.reset()
    errors = []
    fall = None
    while True:
        action = policy(obs) if policy is not None else np.zeros(8)
        obs, _, terminated, truncated, info = env.step(action)
        if info["time"] >= TOP_SPEED_RAMP[1]:
            errors.append(info["base_velocity"][0] - info["command"][0])
        if terminated:
            fall = float(info["time"])
            break
        if truncated:
            break
    env.close()
    rmse = float(np.sqrt(np.mean(np.square(errors)))) if errors else None
    return {
        "fell": fall is not None,
        "fall_time": fall,
        "survived_time": spec.duration if fall is None else fall,
        "hold_vx_rmse": rmse,
    }


def speed_hold(row: str, target: float = 1.2, seed: int = 0, k: float | None = None) -> dict[str, Any]:
    """Ramp (1 -> 6 s) to ``target`` m/s forward on flat ground, hold 3 s; return when it fell (None: held).

    The stack's command limit is raised to the target (``StackConfig.command_limits``).
    """
    episode_seeds_held_out([seed])
    label, variant, path, k = parse_row(row, k)
    metrics = _speed_hold_metrics(top_speed_spec(seed, target, k), variant, path, target)
    return {"row": label, "target": target, "seed": seed, **metrics}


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


def fit_report(data_path: str, rows: list[str]) -> list[dict[str, Any]]:
    """Per policy row: R² against the expert's labels of an imitation data set, and its gain fit.

    ``data_path``: a ``data_*.npz`` of ``solo-gym imitate`` (e.g. its held-out validation states);
    the expert's own labels get a gain fit too (row "expert").
    """
    from agents import load_policy
    from agents.imitation import Dataset, r_squared

    data = Dataset.load(data_path)
    out = [{"row": "expert", "states": len(data), "gain_fit": gain_fit(data.obs, data.labels, data.valid)}]
    for text in rows:
        label, _, path, _ = parse_row(text)
        if path is None:
            continue
        policy = load_policy(path)
        actions = np.array([policy(o) for o in data.obs])
        out.append(
            {
                "row": label,
                "r2_vs_expert": r_squared(policy, data),
                "gain_fit": gain_fit(data.obs, actions, data.valid),
                "mean_abs_offset_cm": float(np.mean(np.abs(actions[data.valid])) * 5.0),
            }
        )
    return out


def main(argv: list[str] | None = None) -> int:
    """Run ``python -m agents.evaluate``; return the exit code (2 for bad input, said without a traceback)."""
    parser = argparse.ArgumentParser(prog="python -m agents.evaluate", description=__doc__.split("\n\n")[0])
    parser.add_argument("--row", action="append", default=[], help="LABEL=POLICY_PATH or a variant name")
    parser.add_argument("--scenarios", default="push,straight,s-turn")
    parser.add_argument("--seeds", default="0,1", help="held-out seeds, comma-separated")
    parser.add_argument("--out", help="results JSON lines (appended; a rerun resumes)")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--k", type=float, help="heuristic feedback gain of eq. 11 (s) for these rows")
    parser.add_argument("--summary", nargs="+", metavar="JSONL", help="print the tables of these results")
    parser.add_argument("--reference", help="row(s) to pair against, comma-separated (--summary: the first)")
    parser.add_argument("--paired", nargs="+", metavar="JSONL", help="print the paired statistics over seeds")
    parser.add_argument(
        "--validation", action="store_true", help="seeds >= 1e6: validation (model choice), never evaluation"
    )
    parser.add_argument("--push-forces", help="forces (N) of the push grid to run, comma-separated (default: all)")
    parser.add_argument("--top-speed", type=float, default=1.2, help="target of the top-speed scenario (m/s)")
    parser.add_argument("--speed", type=float, help="run the top-speed ramp to this speed (m/s) per row instead")
    parser.add_argument("--gain-fit", metavar="NPZ", help="R² and gain fit of the rows' policies on imitation states")
    args = parser.parse_args(argv)
    try:
        return _main(args, parser)
    except (ValueError, FileNotFoundError) as err:  # bad input (a policy file, a row, seeds): no traceback
        parser.exit(2, f"{parser.prog}: error: {err}\n")


def _main(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    """Run the command of the parsed ``args``; ValueError/FileNotFoundError for bad input."""
    seeds = [int(s) for s in args.seeds.split(",") if s]
    references = [r for r in (args.reference or "").split(",") if r]
    if args.gain_fit:
        for entry in fit_report(args.gain_fit, args.row):
            print(json.dumps(entry))
        return 0
    if args.paired:
        forces = None if not args.push_forces else tuple(float(f) for f in args.push_forces.split(",") if f)
        print(paired_summary(args.paired, references, seeds, forces))
        return 0
    if args.summary:
        print(summary(args.summary, references[0] if references else None, seeds))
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
    scenarios = [s for s in args.scenarios.split(",") if s]
    forces = None if not args.push_forces else tuple(float(f) for f in args.push_forces.split(",") if f)
    n = run(args.row, scenarios, seeds, args.out, args.workers, args.k, args.top_speed, args.validation, forces)
    print(f"{n} episodes run into {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
