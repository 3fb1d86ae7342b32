"""Run many seeded episodes with several MPC variants and write a comparison report.

Layout of an output directory::

    DIR/results.jsonl     one line per finished episode (spec, variant, metrics, timing), appended
                          as each episode finishes: an interrupted run loses nothing, and a rerun
                          skips the episodes already there (same spec and variant)
    DIR/errors.jsonl      episodes that raised (retried by a rerun)
    DIR/series/KEY.npz    per-step time series of the episodes the plots need
    DIR/report.md         tables per scenario and variant, paired differences, a short reading
    DIR/*.png             the plots the report shows

Episodes are paired: every variant runs the same :class:`~solo_gym.episodes.EpisodeSpec` list,
so the statistics compare variants on identical seeds (paired differences). Workers are
processes of the "spawn" context; an episode's result does not depend on where it ran.
"""

from __future__ import annotations

import importlib
import json
import logging
import math
import multiprocessing
import os
import shlex
import time
import traceback
from collections.abc import Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from solo_gym.episodes import (
    GAIT_PHASES,
    HOLD_WINDOWS,
    PUSH_FORCES,
    SCENARIO_DESCRIPTIONS,
    SCENARIO_NAMES,
    EpisodeSpec,
    check_scenario,
    parse_push_case,
    run_episode,
    scenario_cases,
)
from solo_gym.metrics import Estimate, mean_ci, paired_difference

logger = logging.getLogger(__name__)

RESULTS_FILE = "results.jsonl"
ERRORS_FILE = "errors.jsonl"
SERIES_DIR = "series"
REPORT_FILE = "report.md"
FORMAT_VERSION = 1
VARIANT_NAMES = ("linear", "nonlinear", "footsteps")
# Scenarios whose seed-0 episodes keep their time series (for the velocity, trajectory and
# compensation plots, and the solve-time distributions); push episodes keep metrics only.
SERIES_SCENARIOS = ("straight", "s-turn", "outdoor", "compensation")
VELOCITY_PLOT_SCENARIOS = ("straight", "s-turn", "outdoor")
VARIANT_COLORS = {"linear": "tab:blue", "nonlinear": "tab:orange", "footsteps": "tab:green"}


# --- planning -----------------------------------------------------------------------------
@dataclass(frozen=True)
class PlannedEpisode:
    """One cell of the comparison: a scenario case, a seed and a variant."""

    scenario: str
    case: str
    seed: int
    spec: EpisodeSpec
    variant: str

    @property
    def key(self) -> str:
        """Key of the result (spec + variant): cases with one spec share it."""
        return self.spec.key(self.variant)


def parse_names(text: str | Sequence[str], valid: Sequence[str], what: str, allow_all: bool = False) -> list[str]:
    """Return the comma-separated names in ``text``, checked against ``valid`` ("all": every one)."""
    names = [n.strip() for n in text.split(",")] if isinstance(text, str) else [str(n).strip() for n in text]
    names = [n for n in names if n]
    if allow_all and names == ["all"]:
        return list(valid)
    if not names:
        raise ValueError(f"no {what} given; expected a comma-separated list of: {', '.join(valid)}")
    unknown = [n for n in names if n not in valid]
    if unknown:
        extra = " or 'all'" if allow_all else ""
        raise ValueError(f"unknown {what} {', '.join(map(repr, unknown))}; valid: {', '.join(valid)}{extra}")
    return list(dict.fromkeys(names))  # unique, in the given order


def plan_episodes(
    scenarios: Sequence[str],
    variants: Sequence[str],
    seeds: int,
    duration: float | None = None,
    push_forces: Sequence[float] | None = None,
) -> list[PlannedEpisode]:
    """Return every (scenario case, seed, variant) of a comparison; seeds are 0..seeds-1."""
    if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1:
        raise ValueError(f"the number of seeds must be an integer >= 1, got {seeds!r}")
    forces = None if push_forces is None else tuple(float(f) for f in push_forces)
    planned = []
    for scenario in scenarios:
        check_scenario(scenario)
        for seed in range(seeds):
            for case in scenario_cases(scenario, seed, duration=duration, push_forces=forces):
                for variant in variants:
                    planned.append(PlannedEpisode(scenario, case.name, seed, case.spec, variant))
    return planned


def check_variant_available(variant: str) -> str | None:
    """Return None if ``variant`` can be built, else a message saying why not."""
    from controllers.mpc import VARIANTS

    if variant not in VARIANTS:
        return f"unknown MPC variant {variant!r}; valid: {', '.join(VARIANTS)}"
    module, cls = VARIANTS[variant]
    try:
        getattr(importlib.import_module(module), cls)
    except (ImportError, AttributeError, SyntaxError) as err:
        return f"variant {variant!r} cannot be imported ({module}.{cls}): {type(err).__name__}: {err}"
    try:
        import gymnasium as gym

        import solo_gym

        gym.make(solo_gym.ENV_ID, controller=variant, episode_duration=0.1).close()
    except Exception as err:  # any construction failure makes the variant unavailable: say why
        return f"variant {variant!r} cannot be built: {type(err).__name__}: {err}"
    return None


def check_output_dir(out: str | os.PathLike) -> Path:
    """Create ``out`` if needed and check that files can be written there; return it.

    Raises ValueError saying what went wrong (a file in the way, no permission, ...).
    """
    path = Path(out)
    probe = path / ".write-test"
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe.write_text("ok", encoding="utf-8")
        probe.unlink()
    except OSError as err:
        raise ValueError(f"--out must be a writable directory, got {str(path)!r}: {err.strerror or err}") from err
    return path


# --- running ------------------------------------------------------------------------------
def _job_payload(item: PlannedEpisode, keep_series: bool, timing: bool) -> dict[str, Any]:
    return {
        "key": item.key,
        "spec": item.spec.to_dict(),
        "variant": item.variant,
        "scenario": item.scenario,
        "case": item.case,
        "keep_series": keep_series,
        "timed": timing,
    }


def run_job(payload: dict[str, Any]) -> dict[str, Any]:
    """Run one episode of a comparison (in a worker or in-process) and return its record."""
    spec = EpisodeSpec.from_dict(payload["spec"])
    try:
        result = run_episode(spec, payload["variant"], timing=payload["timed"], keep_series=payload["keep_series"])
    except Exception:  # one failing episode must not lose the others: recorded, reported, retried
        return {**payload, "error": traceback.format_exc()}
    return {
        **payload,
        "metrics": result.metrics,
        "timing_metrics": result.timing,
        "series_arrays": result.series,
    }


def _worker_init() -> None:
    logging.basicConfig(level=logging.WARNING)


def load_records(out: Path) -> dict[str, dict[str, Any]]:
    """Return the finished episodes of ``out/results.jsonl`` by key (a torn last line is skipped)."""
    records: dict[str, dict[str, Any]] = {}
    path = out / RESULTS_FILE
    if not path.exists():
        return records
    with path.open(encoding="utf-8") as f:
        for number, line in enumerate(f, start=1):
            line = line.strip()
            if not line:
                continue
            try:
                record = json.loads(line)
            except json.JSONDecodeError:
                logger.warning("%s line %d is not valid JSON (an interrupted write?): ignored", path, number)
                continue
            if record.get("version") == FORMAT_VERSION and "key" in record and "metrics" in record:
                records[record["key"]] = record
    return records


def _append_line(path: Path, record: dict[str, Any]) -> None:
    text = json.dumps(record, sort_keys=True) + "\n"
    if path.exists() and path.stat().st_size > 0:
        with path.open("rb") as f:
            f.seek(-1, os.SEEK_END)
            if f.read(1) != b"\n":  # a line torn by an interrupted write: start a new one
                text = "\n" + text
    with path.open("a", encoding="utf-8") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())


def _save_series(out: Path, key: str, series: dict[str, np.ndarray]) -> str:
    folder = out / SERIES_DIR
    folder.mkdir(exist_ok=True)
    name = f"{SERIES_DIR}/{key}.npz"
    tmp = out / f"{name}.tmp.npz"
    np.savez_compressed(tmp, **{k: np.asarray(v, dtype=np.float32) for k, v in series.items()})
    os.replace(tmp, out / name)
    return name


def load_series(out: Path, record: dict[str, Any]) -> dict[str, np.ndarray] | None:
    """Return the time series of a record, or None if it has none."""
    name = record.get("series")
    if not name or not (out / name).exists():
        return None
    with np.load(out / name) as data:
        return {k: data[k].astype(float) for k in data.files}


@dataclass
class CompareOutcome:
    """What :func:`run_compare` did."""

    report: Path
    n_planned: int  # distinct episodes (spec x variant)
    n_run: int
    n_skipped: int  # already in results.jsonl
    n_errors: int
    wall_time: float  # seconds


def run_compare(
    out: str | os.PathLike,
    scenarios: Sequence[str],
    variants: Sequence[str],
    seeds: int,
    workers: int = 1,
    duration: float | None = None,
    push_forces: Sequence[float] | None = None,
    timing: bool = True,
    progress: bool = True,
    command_line: str | None = None,
) -> CompareOutcome:
    """Run the comparison into ``out`` (skipping finished episodes), then write the report."""
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    out = check_output_dir(out)
    planned = plan_episodes(scenarios, variants, seeds, duration, push_forces)
    done = load_records(out)
    jobs: dict[str, dict[str, Any]] = {}
    for item in planned:
        keep = item.scenario in SERIES_SCENARIOS and item.seed == 0  # the plotted seed
        if item.key in jobs:
            jobs[item.key]["keep_series"] |= keep
        elif item.key not in done:
            jobs[item.key] = _job_payload(item, keep, timing)
    distinct = {item.key for item in planned}
    n_skipped = len(distinct) - len(jobs)
    if n_skipped:
        logger.info("%d of %d episodes already in %s: skipped", n_skipped, len(distinct), out / RESULTS_FILE)
    start = time.perf_counter()
    n_errors = 0
    todo = list(jobs.values())
    for record in _execute(todo, workers, progress):
        if "error" in record:
            n_errors += 1
            logger.error(
                "episode %s/%s (%s) failed:\n%s", record["scenario"], record["case"], record["variant"], record["error"]
            )
            _append_line(out / ERRORS_FILE, {k: v for k, v in record.items() if k != "series_arrays"})
            continue
        series = record.pop("series_arrays", None)
        record["series"] = _save_series(out, record["key"], series) if series is not None else None
        record["version"] = FORMAT_VERSION
        _append_line(out / RESULTS_FILE, record)
    wall = time.perf_counter() - start
    records = load_records(out)
    report = write_report(
        out,
        planned,
        records,
        variants,
        settings={
            "scenarios": list(scenarios),
            "variants": list(variants),
            "seeds": seeds,
            "duration": duration,
            "push_forces": list(push_forces) if push_forces is not None else list(PUSH_FORCES),
            "workers": workers,
            "command_line": command_line,
            "wall_time": wall,
            "n_run": len(todo) - n_errors,
            "n_skipped": n_skipped,
        },
    )
    return CompareOutcome(report, len(distinct), len(todo) - n_errors, n_skipped, n_errors, wall)


def _execute(todo: list[dict[str, Any]], workers: int, progress: bool) -> Iterable[dict[str, Any]]:
    from tqdm import tqdm

    bar = tqdm(total=len(todo), desc="episodes", unit="ep", disable=not progress or not todo, dynamic_ncols=True)
    try:
        if workers == 1 or len(todo) <= 1:
            for payload in todo:
                bar.set_postfix_str(f"{payload['scenario']}/{payload['case']} {payload['variant']}", refresh=False)
                yield run_job(payload)
                bar.update()
            return
        # concurrent.futures rather than multiprocessing.Pool: a worker that dies (e.g. killed,
        # or unable to import) raises BrokenProcessPool here instead of hanging the run.
        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(
            max_workers=min(workers, len(todo)), mp_context=context, initializer=_worker_init
        ) as pool:
            futures = [pool.submit(run_job, payload) for payload in todo]
            try:
                for future in as_completed(futures):
                    record = future.result()
                    bar.set_postfix_str(f"{record['scenario']}/{record['case']} {record['variant']}", refresh=False)
                    yield record
                    bar.update()
            except BaseException:
                for future in futures:
                    future.cancel()
                raise
    finally:
        bar.close()


# --- statistics ---------------------------------------------------------------------------
def _metric(records: dict[str, dict], key: str, name: str) -> Any:
    record = records.get(key)
    if record is None:
        return None
    if name in record["metrics"]:
        return record["metrics"][name]
    return (record.get("timing_metrics") or {}).get(name)


def _as_number(value: Any) -> float | None:
    if value is None:
        return None
    if isinstance(value, bool):
        return float(value)
    return float(value)


@dataclass(frozen=True)
class Column:
    """A metric column of a report table."""

    name: str  # metric key
    title: str
    digits: int = 3
    ci: bool = True  # False: the mean only (wall-clock times: machine load, not seeds, makes them vary)


TRACKING_COLUMNS = (
    Column("rmse_vx", "RMSE vx (m/s)"),
    Column("rmse_vy", "RMSE vy (m/s)"),
    Column("rmse_wz", "RMSE wz (rad/s)"),
    Column("nrmse_vx", "nRMSE vx"),
    Column("osc_vx_hold", "osc. vx hold (m/s)"),
    Column("osc_vy_hold", "osc. vy hold (m/s)"),
    Column("osc_vx_const", "osc. vx const (m/s)"),
)
EFFORT_COLUMNS = (
    Column("peak_torque", "peak τ (Nm)"),
    Column("slip_mean", "slip mean (m/s)"),
    Column("slip_max", "slip max (m/s)"),
    Column("mpc_iterations_mean", "MPC iters"),
    Column("mpc_solve_median_ms", "solve med. (ms)", ci=False),
    Column("mpc_solve_p95_ms", "solve p95 (ms)", ci=False),
    Column("mpc_solve_max_ms", "solve max (ms)", ci=False),
    Column("wbc_median_ms", "WBC (ms)", ci=False),
    Column("realtime_factor", "× real time", 2, ci=False),
)
PAIRED_COLUMNS = (
    Column("rmse_vx", "Δ RMSE vx"),
    Column("rmse_vy", "Δ RMSE vy"),
    Column("rmse_wz", "Δ RMSE wz"),
    Column("osc_vx_hold", "Δ osc. vx hold"),
    Column("peak_torque", "Δ peak τ"),
    Column("slip_mean", "Δ slip mean"),
)


class Cell:
    """The planned episodes of one (scenario, case, variant), in seed order."""

    def __init__(self, items: list[PlannedEpisode]) -> None:
        self.items = sorted(items, key=lambda i: i.seed)

    @property
    def keys(self) -> list[str]:
        return [i.key for i in self.items]

    def values(self, records: dict[str, dict], name: str) -> list[float | None]:
        return [_as_number(_metric(records, k, name)) for k in self.keys]

    def finished(self, records: dict[str, dict]) -> int:
        return sum(k in records for k in self.keys)

    def falls(self, records: dict[str, dict]) -> int:
        return sum(bool(_metric(records, k, "fell")) for k in self.keys if k in records)


def _cells(planned: list[PlannedEpisode]) -> dict[tuple[str, str, str], Cell]:
    groups: dict[tuple[str, str, str], list[PlannedEpisode]] = {}
    for item in planned:
        groups.setdefault((item.scenario, item.case, item.variant), []).append(item)
    return {k: Cell(v) for k, v in groups.items()}


def _fmt(estimate: Estimate, digits: int = 3, star: bool = False) -> str:
    text = estimate.format(digits)
    if star and estimate.excludes_zero:
        text += " *"
    return text


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(["---"] * len(header)) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return lines


# --- the report ---------------------------------------------------------------------------
def write_report(
    out: Path,
    planned: list[PlannedEpisode],
    records: dict[str, dict[str, Any]],
    variants: Sequence[str],
    settings: dict[str, Any],
) -> Path:
    """Write ``out/report.md`` and its plots from the records of the planned episodes."""
    cells = _cells(planned)
    scenarios = list(dict.fromkeys(item.scenario for item in planned))
    lines: list[str] = ["# solo-gym: paired comparison of the MPC variants", ""]
    if settings.get("command_line"):
        lines += ["Generated by:", "", "```", settings["command_line"], "```", ""]
    seeds = settings["seeds"]
    n_distinct = len({i.key for i in planned})
    n_done = sum(k in records for k in {i.key for i in planned})
    lines += [
        f"Variants: {', '.join(variants)}. Scenarios: {', '.join(scenarios)}. Seeds per case: {seeds} "
        f"(0..{seeds - 1}); every variant runs the same seeded episodes.",
        f"Episodes: {n_done} of {n_distinct} finished ({settings['n_run']} run now in "
        f"{settings['wall_time']:.0f} s with {settings['workers']} worker(s), {settings['n_skipped']} "
        "taken from earlier runs).",
        "",
        "Metrics are simulator ground truth: velocities of the base in its yaw frame against the "
        "reference; *osc.* is the largest |measured − reference| in the constant-velocity hold "
        "(t = 4–6 s at 0.8 m/s in 'straight', as in the paper) or over the command's constant phases; "
        "*nRMSE* = RMSE / max |measured|; peak τ over all 1 kHz physics steps; slip = horizontal speed "
        "of the contact point of feet in established contact. Cells give mean ± 95 % CI half-width "
        "(Student t over seeds; no CI with one seed). Seeds change the initial joint jitter (±0.02 rad) "
        "and, outdoors, the terrain; on flat ground the motions of two seeds converge, so intervals are "
        "narrow and small differences can be 'significant' without mattering. "
        "Paired differences 'b − a' are the mean over seeds "
        "of (b's value − a's value) on the same episode, ± its 95 % CI; `*` marks an interval that excludes 0. "
        "Solve and tick times are wall clock on this machine (Python; the paper's C++ solves took ≈2 ms, "
        "≈6 ms for footsteps), means over seeds without intervals.",
        "",
    ]
    reading = _reading(cells, records, variants, scenarios)
    lines += ["## Reading", ""] + [f"- {r}" for r in reading] + [""]

    for scenario in scenarios:
        lines += [f"## {scenario}", "", SCENARIO_DESCRIPTIONS[scenario] + ".", ""]
        if scenario == "push":
            lines += _push_section(cells, records, variants)
            lines += ["", "![push survival](push_survival.png)", ""]
            continue
        cases = list(dict.fromkeys(i.case for i in planned if i.scenario == scenario))
        for case in cases:
            if len(cases) > 1:
                lines += [f"### compensation {case}" if scenario == "compensation" else f"### {case}", ""]
            same = _same_episodes(cells, scenario, case, variants)
            if same:
                lines += [f"(The same episodes as {same}.)", ""]
            lines += _variant_tables(cells, records, scenario, case, variants)
            lines += _paired_table(cells, records, scenario, case, variants)
        if scenario == "compensation":
            lines += _compensation_table(cells, records, variants)
            lines += ["", "![compensation on/off](compensation.png)", ""]
        if scenario in VELOCITY_PLOT_SCENARIOS:
            lines += ["", f"![velocities {scenario}](velocity_{scenario}.png)", ""]
    plots_written = write_plots(out, planned, records, variants)
    if "trajectories.png" in plots_written:
        lines += ["## Trajectories (top view)", "", "![trajectories](trajectories.png)", ""]
    if "solve_times.png" in plots_written:
        lines += ["## MPC solve times", "", "![solve times](solve_times.png)", ""]
    errors = _errors(out, {i.key for i in planned})
    if errors:
        lines += ["## Episodes that raised", ""]
        lines += [
            f"- {e['scenario']}/{e['case']} seed {e['spec']['seed']} {e['variant']}: "
            f"`{e['error'].strip().splitlines()[-1]}`"
            for e in errors
        ]
        lines += ["", f"Full tracebacks in `{ERRORS_FILE}`; a rerun retries them.", ""]
    lines += [
        "## Files",
        "",
        f"- `{RESULTS_FILE}`: one JSON line per episode (spec, variant, metrics, timing).",
        f"- `{SERIES_DIR}/`: per-step time series (npz) of the plotted episodes (seed 0).",
        "- " + ", ".join(f"`{p}`" for p in plots_written) + ": the plots above.",
        "",
    ]
    path = out / REPORT_FILE
    path.write_text("\n".join(lines), encoding="utf-8")
    return path


def _same_episodes(cells, scenario: str, case: str, variants) -> str | None:
    """Return "'<scenario>'" if another scenario's case runs exactly these episodes."""
    keys = [k for v in variants if (scenario, case, v) in cells for k in cells[(scenario, case, v)].keys]
    for s, c, v in cells:
        if s != scenario and v == variants[0]:
            other = [k for w in variants if (s, c, w) in cells for k in cells[(s, c, w)].keys]
            if other == keys:
                return f"'{s}'" if c == "default" else f"'{s}/{c}'"
    return None


def _errors(out: Path, keys: set[str]) -> list[dict[str, Any]]:
    path = out / ERRORS_FILE
    if not path.exists():
        return []
    done = load_records(out)
    errors = {}
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            record = json.loads(line)
        except json.JSONDecodeError:
            continue
        if record.get("key") in keys and record["key"] not in done:
            errors[record["key"]] = record
    return list(errors.values())


def _variant_tables(cells, records, scenario: str, case: str, variants) -> list[str]:
    rows_tracking, rows_effort = [], []
    for variant in variants:
        cell = cells.get((scenario, case, variant))
        if cell is None:
            continue
        n = cell.finished(records)
        head = [variant, f"{n}/{len(cell.keys)}", f"{cell.falls(records)}"]
        rows_tracking.append(head + [_cell_text(cell, records, c) for c in TRACKING_COLUMNS])
        rows_effort.append([variant] + [_cell_text(cell, records, c) for c in EFFORT_COLUMNS])
    lines = _table(["variant", "episodes", "falls"] + [c.title for c in TRACKING_COLUMNS], rows_tracking)
    lines += [""] + _table(["variant"] + [c.title for c in EFFORT_COLUMNS], rows_effort) + [""]
    return lines


def _cell_text(cell: Cell, records, column: Column) -> str:
    estimate = mean_ci(cell.values(records, column.name))
    if not column.ci:
        estimate = Estimate(estimate.mean, math.nan, min(estimate.n, 1))
    return _fmt(estimate, column.digits)


def _paired_table(cells, records, scenario: str, case: str, variants) -> list[str]:
    pairs = [(a, b) for i, a in enumerate(variants) for b in variants[i + 1 :]]
    if not pairs:
        return []
    rows = []
    for a, b in pairs:
        ca, cb = cells.get((scenario, case, a)), cells.get((scenario, case, b))
        if ca is None or cb is None:
            continue
        rows.append(
            [f"{b} − {a}"]
            + [
                _fmt(paired_difference(ca.values(records, c.name), cb.values(records, c.name)), 2, star=True)
                for c in PAIRED_COLUMNS
            ]
        )
    return ["Paired differences:", ""] + _table(["pair"] + [c.title for c in PAIRED_COLUMNS], rows) + [""]


def _ratio(num: Sequence[float | None], den: Sequence[float | None]) -> float | None:
    a, b = mean_ci(num), mean_ci(den)
    if a.n == 0 or b.n == 0 or b.mean == 0:
        return None
    return a.mean / b.mean


def _compensation_table(cells, records, variants) -> list[str]:
    rows = []
    for variant in variants:
        on, off = cells.get(("compensation", "on", variant)), cells.get(("compensation", "off", variant))
        if on is None or off is None:
            continue
        row = [variant]
        for name in ("osc_vx_hold", "rmse_vx", "osc_vy_hold"):
            a, b = on.values(records, name), off.values(records, name)
            ratio = _ratio(b, a)
            row += [_fmt(paired_difference(a, b), 2, star=True), "–" if ratio is None else f"{ratio:.2f}"]
        rows.append(row)
    header = [
        "variant",
        "off − on: osc. vx hold",
        "off/on",
        "off − on: RMSE vx",
        "off/on",
        "off − on: osc. vy hold",
        "off/on",
    ]
    return (
        ["Compensation off vs on (paired over seeds; off/on = ratio of the means):", ""] + _table(header, rows) + [""]
    )


def _push_grid(cells, records, variant) -> tuple[list[float], np.ndarray, np.ndarray]:
    """Return (forces, survived counts (F, 8), episode counts (F, 8)) of a variant."""
    grid = {(s, c, v): parse_push_case(c) for (s, c, v) in cells if s == "push" and v == variant}
    forces = sorted({fp[0] for fp in grid.values() if fp is not None})
    survived = np.zeros((len(forces), GAIT_PHASES))
    total = np.zeros((len(forces), GAIT_PHASES))
    for cell_key, fp in grid.items():
        if fp is None:
            continue
        cell = cells[cell_key]
        i, j = forces.index(fp[0]), fp[1]
        for key in cell.keys:
            if key in records:
                total[i, j] += 1
                survived[i, j] += bool(records[key]["metrics"]["push_survived"])
    return forces, survived, total


def _push_section(cells, records, variants) -> list[str]:
    lines = []
    for variant in variants:
        forces, survived, total = _push_grid(cells, records, variant)
        if not forces:
            continue
        rows = []
        for i, force in enumerate(forces):
            cells_text = [
                f"{int(survived[i, j])}/{int(total[i, j])}" if total[i, j] else "–" for j in range(GAIT_PHASES)
            ]
            rows.append([f"{force:g} N"] + cells_text + [f"{int(survived[i].sum())}/{int(total[i].sum())}"])
        lines += [f"Survived pushes, {variant} (gait phase 0..7; phase p starts at gait row 3p):", ""]
        lines += _table(["force"] + [str(p) for p in range(GAIT_PHASES)] + ["all"], rows) + [""]
    # Paired survival: same push, same seed.
    pairs = [(a, b) for i, a in enumerate(variants) for b in variants[i + 1 :]]
    rows = []
    for a, b in pairs:
        both = only_a = only_b = neither = 0
        for (s, case, v), cell in cells.items():
            if s != "push" or v != a or ("push", case, b) not in cells:
                continue
            for ka, kb in zip(cell.keys, cells[("push", case, b)].keys, strict=True):
                if ka in records and kb in records:
                    sa = bool(records[ka]["metrics"]["push_survived"])
                    sb = bool(records[kb]["metrics"]["push_survived"])
                    both += sa and sb
                    only_a += sa and not sb
                    only_b += sb and not sa
                    neither += not sa and not sb
        rows.append([f"{a} vs {b}", str(both), str(only_a), str(only_b), str(neither)])
    if rows:
        lines += ["Paired push outcomes (same push, same seed):", ""]
        lines += _table(["pair", "both survive", "only first", "only second", "both fall"], rows) + [""]
    deviation_rows = []
    for variant in variants:
        forces, _, _ = _push_grid(cells, records, variant)
        row = [variant]
        for force in forces:
            values = [
                _as_number(records[k]["metrics"]["push_deviation"])
                for (s, case, v), cell in cells.items()
                if s == "push" and v == variant and case.startswith(f"{force:g}N-")
                for k in cell.keys
                if k in records and records[k]["metrics"]["push_survived"]
            ]
            row.append(_fmt(mean_ci(values), 3))
        deviation_rows.append((forces, row))
    if deviation_rows:
        forces = deviation_rows[0][0]
        lines += ["Largest horizontal velocity error within 1 s of the onset, over the survived pushes (m/s):", ""]
        lines += _table(["variant"] + [f"{f:g} N" for f in forces], [r for _, r in deviation_rows]) + [""]
    return lines


# --- the automatic reading ----------------------------------------------------------------
def _reading(cells, records, variants, scenarios) -> list[str]:
    out: list[str] = []
    seeds = max((len(c.keys) for c in cells.values()), default=0)
    if seeds < 2:
        out.append("One seed per case: no confidence intervals; differences below are single paired episodes.")
    falls = [
        f"{v} in {s}/{c}" + (f" ({cell.falls(records)}/{cell.finished(records)})" if cell.finished(records) > 1 else "")
        for (s, c, v), cell in cells.items()
        if s != "push" and cell.falls(records)
    ]
    out.append("Falls outside the push grid: " + (", ".join(falls) if falls else "none") + ".")
    out += _similarity(cells, records, variants, scenarios)
    if "outdoor" in scenarios and "straight" in scenarios:
        out += _outdoor_reading(cells, records, variants)
    if "compensation" in scenarios:
        out += _compensation_reading(cells, records, variants)
    if "push" in scenarios:
        out += _push_reading(cells, records, variants)
    out += _paper_reading(cells, records, variants, scenarios)
    return out


SIMILAR_SPREAD = 0.25  # relative RMSE spread under which variants count as tracking alike


def _similarity(cells, records, variants, scenarios) -> list[str]:
    """One line per tracking scenario: do the variants track alike (RMSE spread ≤ 25 %)?"""
    out = []
    if len(variants) < 2:
        return out
    for scenario in (s for s in scenarios if s in VELOCITY_PLOT_SCENARIOS):
        alike, apart = [], []
        for name, label, unit in (("rmse_vx", "vx", "m/s"), ("rmse_vy", "vy", "m/s"), ("rmse_wz", "wz", "rad/s")):
            means = {
                v: mean_ci(cells[(scenario, "default", v)].values(records, name))
                for v in variants
                if (scenario, "default", v) in cells
            }
            means = {v: e for v, e in means.items() if e.n}
            if len(means) < 2:
                continue
            lo, hi = min(means, key=lambda v: means[v].mean), max(means, key=lambda v: means[v].mean)
            rel = (means[hi].mean - means[lo].mean) / means[lo].mean if means[lo].mean > 0 else math.inf
            diff = paired_difference(
                cells[(scenario, "default", lo)].values(records, name),
                cells[(scenario, "default", hi)].values(records, name),
            )
            resolved = ", paired CI excludes 0" if diff.excludes_zero else ""
            text = f"{label} {means[lo].mean:.3f} ({lo}) to {means[hi].mean:.3f} {unit} ({hi})"
            text += f", +{100 * rel:.0f} %{resolved}"
            (alike if rel <= SIMILAR_SPREAD else apart).append(text)
        if not (alike or apart):
            continue
        if not apart:
            out.append(
                f"{scenario}: the variants track alike — every RMSE within {100 * SIMILAR_SPREAD:.0f} % of the "
                "best (" + "; ".join(alike) + ")."
            )
        else:
            line = f"{scenario}: the variants differ in " + "; ".join(apart)
            if alike:
                line += "; alike in " + "; ".join(alike)
            out.append(line + ".")
    return out


def _outdoor_reading(cells, records, variants) -> list[str]:
    """Outdoor against straight on the same seeds (same command): what the perturbations changed."""
    parts = []
    for variant in variants:
        indoor, outdoor = cells.get(("straight", "default", variant)), cells.get(("outdoor", "default", variant))
        if indoor is None or outdoor is None:
            continue
        ratios = []
        for name, label in (("rmse_vx", "RMSE vx"), ("osc_vx_hold", "osc. vx"), ("rmse_vy", "RMSE vy")):
            ratio = _ratio(outdoor.values(records, name), indoor.values(records, name))
            if ratio is not None:
                ratios.append(f"{label} ×{ratio:.2f}")
        falls = outdoor.falls(records)
        if falls:
            ratios.append(f"{falls} fall(s)")
        if ratios:
            parts.append(f"{variant} " + ", ".join(ratios))
    if not parts:
        return []
    return ["Outdoor vs straight (same seeds and command; outdoor/straight): " + "; ".join(parts) + "."]


def _compensation_reading(cells, records, variants) -> list[str]:
    parts, rmse_only = [], []
    for variant in variants:
        on, off = cells.get(("compensation", "on", variant)), cells.get(("compensation", "off", variant))
        if on is None or off is None:
            continue
        ratio = _ratio(off.values(records, "osc_vx_hold"), on.values(records, "osc_vx_hold"))
        ratio_rmse = _ratio(off.values(records, "rmse_vx"), on.values(records, "rmse_vx"))
        falls = off.falls(records)
        fall_text = f", {falls} fall(s) without it" if falls else ""
        if ratio is not None:
            rmse_text = f" (RMSE vx ×{ratio_rmse:.2f})" if ratio_rmse is not None else ""
            parts.append(f"{variant} ×{ratio:.2f}{rmse_text}{fall_text}")
        elif ratio_rmse is not None:
            rmse_only.append(f"{variant} ×{ratio_rmse:.2f}{fall_text}")
    out = []
    if parts:
        out.append(
            "Compensation (eq. 9): switching it off multiplies the largest forward-velocity error in the 0.8 m/s "
            "hold by " + "; ".join(parts) + " (paper Fig. 4: about ×2, i.e. compensation halves the oscillation)."
        )
    if rmse_only:
        out.append(
            "Compensation (eq. 9): the episodes end before the 0.8 m/s hold (t = 4–6 s); switching it off "
            "multiplies the RMSE of vx by " + "; ".join(rmse_only) + "."
        )
    return out


def _push_reading(cells, records, variants) -> list[str]:
    out = []
    for variant in variants:
        forces, survived, total = _push_grid(cells, records, variant)
        if not forces or total.sum() == 0:
            continue
        rate = survived.sum() / total.sum()
        full = [forces[i] for i in range(len(forces)) if total[i].sum() and survived[i].sum() == total[i].sum()]
        none = [forces[i] for i in range(len(forces)) if total[i].sum() and survived[i].sum() == 0]
        by_phase = survived.sum(axis=0) / np.maximum(total.sum(axis=0), 1)
        weak = [p for p in range(GAIT_PHASES) if by_phase[p] == by_phase.min()]
        strong = [p for p in range(GAIT_PHASES) if by_phase[p] == by_phase.max()]
        text = f"{variant} survives {int(survived.sum())}/{int(total.sum())} pushes ({100 * rate:.0f} %)"
        if full:
            text += (
                f"; all phases up to {max(full):g} N"
                if all(f in full for f in forces if f <= max(full))
                else f"; all phases at {', '.join(f'{f:g}' for f in full)} N"
            )
        if none:
            text += f"; none at {', '.join(f'{f:g}' for f in none)} N"
        if by_phase.max() > by_phase.min():
            text += f"; weakest phase(s) {', '.join(map(str, weak))}, strongest {', '.join(map(str, strong))}"
        else:
            text += "; no phase dependence at this grid"
        out.append("Pushes: " + text + ".")
    return out


def _paper_reading(cells, records, variants, scenarios) -> list[str]:
    if "straight" not in scenarios:
        return []
    parts = []
    for variant in variants:
        cell = cells.get(("straight", "default", variant))
        if cell is None:
            continue
        ox, oy = mean_ci(cell.values(records, "osc_vx_hold")), mean_ci(cell.values(records, "osc_vy_hold"))
        tau = mean_ci(cell.values(records, "peak_torque"))
        if ox.n:
            parts.append(f"{variant}: vx {ox.mean:.2f}, vy {oy.mean:.2f} m/s, peak τ {tau.mean:.2f} Nm")
    if not parts:
        return []
    return [
        "Against the paper's hardware numbers at 0.8 m/s (oscillation ≈0.15 m/s forward, ≈0.1 m/s lateral, "
        "torque peaks ≈2.1 Nm): " + "; ".join(parts) + " (the simulated motors saturate at 2.7 Nm)."
    ]


# --- plots --------------------------------------------------------------------------------
def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _first_seed_series(out: Path, cells, records, scenario: str, case: str, variant: str):
    cell = cells.get((scenario, case, variant))
    if cell is None:
        return None
    for key in cell.keys:
        if key in records:
            series = load_series(out, records[key])
            if series is not None:
                return series
    return None


def _reference_path(series: dict[str, np.ndarray]) -> np.ndarray:
    """Integrate the reference velocity (yaw frame) from the first pose: (T, 2) world xy."""
    dt = np.diff(series["time"], prepend=0.0)
    x, y = series["position"][0, :2]
    yaw = series["yaw"][0]
    path = np.empty((dt.size, 2))
    for k, (vx, vy, wz) in enumerate(series["command"]):
        yaw += wz * dt[k]
        x += (vx * math.cos(yaw) - vy * math.sin(yaw)) * dt[k]
        y += (vx * math.sin(yaw) + vy * math.cos(yaw)) * dt[k]
        path[k] = (x, y)
    return path


def write_plots(out: Path, planned: list[PlannedEpisode], records: dict, variants: Sequence[str]) -> list[str]:
    """Write the report's PNG plots into ``out``; return their file names."""
    plt = _pyplot()
    cells = _cells(planned)
    scenarios = list(dict.fromkeys(item.scenario for item in planned))
    written = []
    for scenario in (s for s in VELOCITY_PLOT_SCENARIOS if s in scenarios):
        name = _plot_velocities(plt, out, cells, records, scenario, variants)
        if name:
            written.append(name)
    for name in (
        _plot_trajectories(plt, out, cells, records, [s for s in VELOCITY_PLOT_SCENARIOS if s in scenarios], variants),
        _plot_compensation(plt, out, cells, records, variants) if "compensation" in scenarios else None,
        _plot_push(plt, out, cells, records, variants) if "push" in scenarios else None,
        _plot_solve_times(plt, out, cells, records, variants),
    ):
        if name:
            written.append(name)
    return written


def _plot_velocities(plt, out, cells, records, scenario, variants) -> str | None:
    data = {v: _first_seed_series(out, cells, records, scenario, "default", v) for v in variants}
    data = {v: s for v, s in data.items() if s is not None}
    if not data:
        return None
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    labels = ("forward vx (m/s)", "lateral vy (m/s)", "yaw rate wz (rad/s)")
    ref = next(iter(data.values()))
    for k, ax in enumerate(axes):
        ax.plot(ref["time"], ref["command"][:, k], "k--", lw=1.2, label="reference")
        for variant, series in data.items():
            ax.plot(series["time"], series["velocity"][:, k], color=VARIANT_COLORS.get(variant), lw=1.0, label=variant)
        ax.set_ylabel(labels[k])
        ax.grid(alpha=0.3)
        window = HOLD_WINDOWS.get("straight") if scenario in ("straight", "outdoor") else None
        if window:
            ax.axvspan(*window, color="0.9", zorder=0)
    axes[0].legend(loc="upper right", ncol=len(data) + 1, fontsize=8)
    axes[-1].set_xlabel("time (s)")
    grey = "; grey: the 0.8 m/s hold" if scenario in ("straight", "outdoor") else ""
    fig.suptitle(f"{scenario}: true base velocity vs reference (seed 0{grey})")
    fig.tight_layout()
    name = f"velocity_{scenario}.png"
    fig.savefig(out / name, dpi=110)
    plt.close(fig)
    return name


def _plot_trajectories(plt, out, cells, records, scenarios, variants) -> str | None:
    panels = []
    for scenario in scenarios:
        data = {v: _first_seed_series(out, cells, records, scenario, "default", v) for v in variants}
        data = {v: s for v, s in data.items() if s is not None}
        if data:
            panels.append((scenario, data))
    if not panels:
        return None
    fig, axes = plt.subplots(1, len(panels), figsize=(5 * len(panels), 4.6), squeeze=False)
    for ax, (scenario, data) in zip(axes[0], panels, strict=True):
        ref = _reference_path(next(iter(data.values())))
        ax.plot(ref[:, 0], ref[:, 1], "k--", lw=1.2, label="reference (integrated)")
        for variant, series in data.items():
            pos = series["position"]
            ax.plot(pos[:, 0], pos[:, 1], color=VARIANT_COLORS.get(variant), lw=1.2, label=variant)
            ax.plot(pos[-1, 0], pos[-1, 1], "o", color=VARIANT_COLORS.get(variant), ms=4)
        ax.set_title(scenario)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8, loc="best")
    fig.suptitle("Top view of the base trajectory (seed 0)")
    fig.tight_layout()
    fig.savefig(out / "trajectories.png", dpi=110)
    plt.close(fig)
    return "trajectories.png"


def _plot_compensation(plt, out, cells, records, variants) -> str | None:
    rows = []
    for variant in variants:
        on = _first_seed_series(out, cells, records, "compensation", "on", variant)
        off = _first_seed_series(out, cells, records, "compensation", "off", variant)
        if on is not None or off is not None:
            rows.append((variant, on, off))
    if not rows:
        return None
    fig, axes = plt.subplots(len(rows), 1, figsize=(9, 2.6 * len(rows) + 0.6), sharex=True, squeeze=False)
    window = HOLD_WINDOWS["straight"]
    for ax, (variant, on, off) in zip(axes[:, 0], rows, strict=True):
        ref = on if on is not None else off
        ax.plot(ref["time"], ref["command"][:, 0], "k--", lw=1.2, label="reference")
        for label, series, color in (("without compensation", off, "tab:red"), ("with compensation", on, "tab:blue")):
            if series is None:
                continue
            t, err = series["time"], series["velocity"][:, 0] - series["command"][:, 0]
            mask = (t >= window[0]) & (t <= window[1])
            amp = f", osc. {np.max(np.abs(err[mask])):.3f} m/s" if mask.any() else ""
            ax.plot(t, series["velocity"][:, 0], color=color, lw=1.0, label=label + amp)
        ax.axvspan(*window, color="0.9", zorder=0)
        ax.set_ylabel("vx (m/s)")
        ax.set_title(variant, fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper right")
    axes[-1, 0].set_xlabel("time (s)")
    fig.suptitle("Forward velocity with and without the compensation term (paper Fig. 4; seed 0)")
    fig.tight_layout()
    fig.savefig(out / "compensation.png", dpi=110)
    plt.close(fig)
    return "compensation.png"


def _plot_push(plt, out, cells, records, variants) -> str | None:
    grids = [(v, *_push_grid(cells, records, v)) for v in variants]
    grids = [g for g in grids if g[1] and g[3].sum()]
    if not grids:
        return None
    n_forces = max(len(g[1]) for g in grids)
    fig, axes = plt.subplots(
        1, len(grids), figsize=(4.2 * len(grids) + 0.8, 0.55 * n_forces + 2.2), squeeze=False, layout="constrained"
    )
    image = None
    for ax, (variant, forces, survived, total) in zip(axes[0], grids, strict=True):
        rate = np.where(total > 0, survived / np.maximum(total, 1), np.nan)
        image = ax.imshow(rate, cmap="RdYlGn", vmin=0, vmax=1, origin="lower", aspect="auto")
        for i in range(len(forces)):
            for j in range(GAIT_PHASES):
                if total[i, j]:
                    ax.text(j, i, f"{int(survived[i, j])}/{int(total[i, j])}", ha="center", va="center", fontsize=7)
        ax.set_xticks(range(GAIT_PHASES))
        ax.set_yticks(range(len(forces)))
        ax.set_yticklabels([f"{f:g} N" for f in forces])
        ax.set_xlabel("gait phase (0-3: FR+HL swing, 4-7: FL+HR swing)")
        ax.set_title(variant)
    fig.colorbar(image, ax=axes[0].tolist(), label="fraction survived", shrink=0.9)
    fig.suptitle("Lateral pushes (0.1 s, to the left) while walking at 0.3 m/s: survival by gait phase and force")
    fig.savefig(out / "push_survival.png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return "push_survival.png"


def _plot_solve_times(plt, out, cells, records, variants) -> str | None:
    solve: dict[str, list[np.ndarray]] = {v: [] for v in variants}
    tick: dict[str, list[np.ndarray]] = {v: [] for v in variants}
    seen = set()
    for (_, _, variant), cell in cells.items():
        for key in cell.keys:
            if key in seen or key not in records:
                continue
            seen.add(key)
            series = load_series(out, records[key])
            if series is None:
                continue
            s, t = series["mpc_solve_time"], series["tick_time"]
            solve[variant].append(s[np.isfinite(s)] * 1e3)
            tick[variant].append(t[np.isfinite(t)] * 1e3)
    names = [v for v in variants if solve[v] and np.concatenate(solve[v]).size]
    if not names:
        return None
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, data, title in (
        (axes[0], solve, "MPC solve (ms)"),
        (axes[1], tick, "control tick, last of each step (ms)"),
    ):
        values = [np.concatenate(data[v]) for v in names]
        parts = ax.violinplot([np.log10(np.maximum(x, 1e-3)) for x in values], showmedians=True)
        for body, v in zip(parts["bodies"], names, strict=True):
            body.set_facecolor(VARIANT_COLORS.get(v, "0.5"))
        ax.set_xticks(range(1, len(names) + 1))
        ax.set_xticklabels(names)
        ticks = np.arange(-2, 3)
        ax.set_yticks(ticks)
        ax.set_yticklabels([f"{10.0**t:g}" for t in ticks])
        lo = min(np.log10(np.maximum(x, 1e-3)).min() for x in values)
        hi = max(np.log10(np.maximum(x, 1e-3)).max() for x in values)
        ax.set_ylim(lo - 0.2, hi + 0.2)
        ax.set_title(title + ", log scale")
        ax.grid(alpha=0.3, axis="y")
        for i, x in enumerate(values, start=1):
            ax.annotate(
                f"med {np.median(x):.2f}",
                (i, np.log10(max(np.median(x), 1e-3))),
                xytext=(8, 0),
                textcoords="offset points",
                fontsize=8,
                va="center",
            )
    fig.suptitle("Wall-clock times over the plotted episodes (Python on this machine)")
    fig.tight_layout()
    fig.savefig(out / "solve_times.png", dpi=110)
    plt.close(fig)
    return "solve_times.png"


def command_line(argv: Sequence[str]) -> str:
    """Return a shell-quoted ``solo-gym`` command line."""
    return "solo-gym " + " ".join(shlex.quote(a) for a in argv)


__all__ = [
    "HOLD_WINDOWS",
    "SCENARIO_NAMES",
    "VARIANT_NAMES",
    "CompareOutcome",
    "PlannedEpisode",
    "check_output_dir",
    "check_variant_available",
    "load_records",
    "load_series",
    "parse_names",
    "plan_episodes",
    "run_compare",
    "run_job",
    "write_report",
]
