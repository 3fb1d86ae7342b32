"""Write ``report.md``: the run's header, the reading, tables per scenario and case, plots, files.

The tables render the numbers of :mod:`solo_gym.compare.stats` (mean ± 95 % CI over seeds,
paired differences between variants); :mod:`solo_gym.compare.reading` writes the prose and
:mod:`solo_gym.compare.plots` the figures.
"""

from __future__ import annotations

import math
import shlex
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from solo_gym.campaign.markdown import (  # noqa: F401  (the campaign's, named here too)
    REPORT_FILE,
    SENSORS_TEXT,
    errors_section,
    markdown_table,
    save_report,
)
from solo_gym.campaign.store import RESULTS_FILE, SERIES_DIR, load_all_series
from solo_gym.compare import plots, stats
from solo_gym.compare.plan import (
    VELOCITY_PLOT_SCENARIOS,
    PlannedEpisode,
    PolicyRow,
    TunedRow,
    describe_override,
)
from solo_gym.compare.reading import reading
from solo_gym.compare.stats import Cell, CellKey, Records
from solo_gym.episodes import GAIT_PHASES, SCENARIO_DESCRIPTIONS, scenario_cases
from solo_gym.metrics import Estimate


@dataclass(frozen=True)
class RunInfo:
    """What the report's header says about the run that wrote it."""

    seeds: int  # per case, 0..seeds-1
    workers: int
    wall_time: float  # seconds spent running episodes now
    n_run: int  # episodes run now
    n_skipped: int  # episodes taken from earlier runs
    command_line: str | None = None
    policies: tuple[PolicyRow, ...] = ()  # footstep-policy rows, after the variants
    sensors: str = "solo12"  # the episodes' sensors (solo_gym.episodes.SENSOR_MODELS)
    tuned: tuple[TunedRow, ...] = ()  # variants with changed stack settings, after the variants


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
PAIRED_DIGITS = 2
# Scenarios over a field of stones or gaps: how far each row got and whether it crossed.
FIELD_SCENARIOS = ("stones", "gaps")
FIELD_COLUMNS = (Column("distance", "distance (m)", 3), Column("missteps", "missteps", 2))
COMPENSATION_TITLES = {"osc_vx_hold": "osc. vx hold", "rmse_vx": "RMSE vx", "osc_vy_hold": "osc. vy hold"}

METHODS = (
    "Metrics are simulator ground truth: velocities of the base in its yaw frame against the "
    "reference; *osc.* is the largest |measured − reference| in the constant-velocity hold "
    "(t = 4–6 s at 0.8 m/s in 'straight', as in the paper) or over the command's constant phases; "
    "*nRMSE* = RMSE / max |measured|; peak τ over all 1 kHz physics steps; slip = horizontal speed "
    "of the contact point of feet in established contact. Cells give mean ± 95 % CI half-width "
    "(Student t over seeds; no CI with one seed). "
    "Paired differences 'b − a' are the mean over seeds "
    "of (b's value − a's value) on the same episode, ± its 95 % CI; `*` marks an interval that excludes 0. "
    "Solve and tick times are wall clock on this machine (the paper's C++ solves took ≈2 ms, "
    "≈6 ms for footsteps), means over seeds without intervals."
)


def command_line(argv: Sequence[str]) -> str:
    """Return a shell-quoted ``solo-gym`` command line."""
    return "solo-gym " + " ".join(shlex.quote(a) for a in argv)


def write_report(
    out: Path, planned: Sequence[PlannedEpisode], records: Records, variants: Sequence[str], run: RunInfo
) -> Path:
    """Write ``out/report.md`` and its plots from the records of the planned episodes; return its path."""
    cells = stats.group_cells(planned)
    scenarios = list(dict.fromkeys(item.scenario for item in planned))
    keys = list(dict.fromkeys(item.key for item in planned))
    series, unreadable = load_all_series(out, records, keys, plots.PLOTTED_ARRAYS)
    results = stats.comparison_stats(cells, records, variants, scenarios)  # once: the text and plots render it
    plots_written = plots.write_plots(out, cells, series, variants, results)

    lines: list[str] = ["# solo-gym: paired comparison of the MPC variants", ""]
    if run.command_line:
        lines += ["Generated by:", "", "```", run.command_line, "```", ""]
    lines += [
        f"Variants: {', '.join(variants)}. Scenarios: {', '.join(scenarios)}. Seeds per case: {run.seeds} "
        f"(0..{run.seeds - 1}); every variant runs the same seeded episodes.",
        f"Episodes: {sum(k in records for k in keys)} of {len(keys)} finished ({run.n_run} run now in "
        f"{run.wall_time:.0f} s with {run.workers} worker(s), {run.n_skipped} taken from earlier runs).",
        "",
    ]
    lines += _tuned_lines(run.tuned)
    lines += _policy_lines(run.policies, variants)
    backends = sorted(
        {str(records[k].get("stack_backend")) for k in keys if k in records and records[k].get("stack_backend")}
    )
    ran_on = f" Stack backend: {', '.join(backends)}." if backends else ""
    lines += [METHODS + ran_on, "", SENSORS_TEXT[run.sensors], ""]
    lines += ["## Reading", ""] + [f"- {r}" for r in reading(cells, records, variants, scenarios, results)] + [""]
    for scenario in scenarios:
        lines += _scenario_section(cells, records, planned, scenario, variants, results)
    if "trajectories.png" in plots_written:
        lines += ["## Trajectories (top view)", "", "![trajectories](trajectories.png)", ""]
    if "solve_times.png" in plots_written:
        lines += ["## MPC solve times", "", "![solve times](solve_times.png)", ""]
    if unreadable:
        lines += ["## Time series not used", ""] + [f"- {message}" for message in unreadable]
        lines += ["", "The metrics of these episodes are in the tables; only their plots are missing.", ""]
    lines += errors_section(out, keys, records)
    lines += [
        "## Files",
        "",
        f"- `{RESULTS_FILE}`: one JSON line per episode (spec, variant, metrics, timing).",
        f"- `{SERIES_DIR}/`: per-step time series (npz) of the plotted episodes (seed 0).",
        "- " + ", ".join(f"`{p}`" for p in plots_written) + ": the plots above.",
        "",
    ]
    return save_report(out, lines)


# --- Markdown -------------------------------------------------------------------------------


def _fmt(estimate: Estimate, digits: int = 3, star: bool = False) -> str:
    text = estimate.format(digits)
    if star and estimate.excludes_zero:
        text += " *"
    return text


def _mean_only(estimate: Estimate) -> Estimate:
    return Estimate(estimate.mean, math.nan, min(estimate.n, 1))


def _count(n: float, of: float) -> str:
    return f"{int(n)}/{int(of)}"


# --- sections -------------------------------------------------------------------------------
def _scenario_section(
    cells: dict[CellKey, Cell],
    records: Records,
    planned: Sequence[PlannedEpisode],
    scenario: str,
    variants: Sequence[str],
    results: stats.ComparisonStats,
) -> list[str]:
    lines = [f"## {scenario}", "", _description(planned, scenario) + ".", ""]
    lines += _hold_lines(planned, scenario)
    if scenario == "push":
        return lines + _push_section(results, variants) + ["", "![push survival](push_survival.png)", ""]
    if scenario == "latency":
        return lines + _latency_section(results.latency)
    if scenario == "top-speed":
        lines += _top_speed_section(results.top_speeds)
        return lines + ["", "![velocities top-speed](velocity_top-speed.png)", ""]
    cases = list(dict.fromkeys(i.case for i in planned if i.scenario == scenario))
    for case in cases:
        if len(cases) > 1:
            lines += [f"### compensation {case}" if scenario == "compensation" else f"### {case}", ""]
        same = stats.same_episodes(cells, scenario, case, variants)
        if same:
            label = f"'{same[0]}'" if same[1] == "default" else f"'{same[0]}/{same[1]}'"
            lines += [f"(The same episodes as {label}.)", ""]
        if scenario in FIELD_SCENARIOS:
            lines += _field_table(cells, records, scenario, case, variants)
        lines += _variant_tables(cells, records, scenario, case, variants)
        lines += _paired_table(cells, records, scenario, case, variants)
    if scenario == "compensation":
        lines += _compensation_table(results.compensation)
        lines += ["", "![compensation on/off](compensation.png)", ""]
    if scenario in VELOCITY_PLOT_SCENARIOS:
        lines += ["", f"![velocities {scenario}](velocity_{scenario}.png)", ""]
    return lines


def _durations(planned: Sequence[PlannedEpisode], scenario: str) -> list[float]:
    """Return the episode durations (s) of a scenario's planned episodes, shortest first."""
    return sorted({item.spec.duration for item in planned if item.scenario == scenario})


def _description(planned: Sequence[PlannedEpisode], scenario: str) -> str:
    """Return the scenario's description, with the duration of these episodes where it is not its own."""
    text = SCENARIO_DESCRIPTIONS[scenario]
    own = sorted({case.spec.duration for case in scenario_cases(scenario)})
    durations = _durations(planned, scenario)
    if not durations or durations == own:
        return text
    these = " and ".join(f"{d:g} s" for d in durations)
    if len(own) == 1 and text.endswith(f", {own[0]:g} s"):  # e.g. "..., 11 s"
        text = text[: -len(f", {own[0]:g} s")]
    own_text = " and ".join(f"{d:g} s" for d in own)
    return f"{text}; episodes of {these} here (`--duration`; the scenario's own: {own_text})"


def _hold_lines(planned: Sequence[PlannedEpisode], scenario: str) -> list[str]:
    """Return a note when these episodes end before, or within, the constant-velocity hold."""
    windows = {item.spec.hold_window for item in planned if item.scenario == scenario} - {None}
    durations = _durations(planned, scenario)
    if len(windows) != 1 or not durations:
        return []
    start, end = windows.pop()
    hold = f"The 0.8 m/s hold (t = {start:g}–{end:g} s)"
    ends = f"{durations[0]:g} s" if len(durations) == 1 else f"{durations[0]:g}–{durations[-1]:g} s"
    if durations[-1] <= start:
        return [
            f"{hold} is absent from these episodes: they end at {ends}, before it starts, so the "
            "osc. … hold columns are empty and the plots shade no hold.",
            "",
        ]
    if durations[0] < end:
        return [
            f"{hold} is cut short: these episodes end at {ends}, so the osc. … hold columns read only "
            "the part of the hold they reach.",
            "",
        ]
    return []


def policy_pairing(row: PolicyRow, rows: Sequence[str]) -> str:
    """Return which row a policy row is paired against: its base variant if compared, else say so."""
    if row.base in rows:
        return f"paired against its base variant {row.base}"
    others = [r for r in rows if r != row.label]
    against = f"paired against {', '.join(others)} only" if others else "paired against no other row"
    return f"its base variant {row.base} is not compared: {against}"


def _tuned_lines(tuned: Sequence[TunedRow]) -> list[str]:
    """Return the header lines naming each tuned row: its base variant and changed settings."""
    if not tuned:
        return []
    lines = ["Tuned rows (an MPC variant with changed stack settings, on the same episodes):", ""]
    for row in tuned:
        changes = ", ".join(describe_override(name, value) for name, value in row.overrides)
        lines.append(f"- {row.label}: the {row.base} stack with {changes}; paired against every other row.")
    return lines + [""]


def _policy_lines(policies: Sequence[PolicyRow], rows: Sequence[str]) -> list[str]:
    """Return the header lines naming each policy row: its policy file, base stack and pairing."""
    if not policies:
        return []
    lines = ["Policy rows (learned footstep residuals on a variant's stack, on the same episodes):", ""]
    for row in policies:
        kind = f" ({row.kind})" if row.kind else ""
        lines.append(f"- {row.label}: policy `{row.path}`{kind} on the {row.base} stack; {policy_pairing(row, rows)}.")
    return lines + [""]


def _field_table(cells, records, scenario: str, case: str, variants) -> list[str]:
    """Return the field table: per row the episodes that crossed, the distance and the missteps."""
    rows = []
    for variant in variants:
        cell = cells.get((scenario, case, variant))
        if cell is None:
            continue
        summary = stats.summarise(cell, records, [c.name for c in FIELD_COLUMNS])
        crossed = sum(1 for v in cell.values(records, "crossed") if v)
        rows.append([variant, f"{crossed}/{summary.finished}"] + [_column_text(summary, c) for c in FIELD_COLUMNS])
    intro = (
        "Crossing the field: *crossed* = the base 0.3 m past its end with no fall; *distance* = how far "
        "forward the base got; *missteps* = touchdowns whose contact is off a top (an edge, a side or a pit)."
    )
    header = ["variant", "crossed", *(c.title for c in FIELD_COLUMNS)]
    return [intro, ""] + markdown_table(header, rows) + [""]


def _variant_tables(cells, records, scenario: str, case: str, variants) -> list[str]:
    names = [c.name for c in (*TRACKING_COLUMNS, *EFFORT_COLUMNS)]
    rows_tracking, rows_effort = [], []
    for variant in variants:
        cell = cells.get((scenario, case, variant))
        if cell is None:
            continue
        summary = stats.summarise(cell, records, names)
        head = [variant, _count(summary.finished, summary.planned), f"{summary.falls}"]
        rows_tracking.append(head + [_column_text(summary, c) for c in TRACKING_COLUMNS])
        rows_effort.append([variant] + [_column_text(summary, c) for c in EFFORT_COLUMNS])
    lines = markdown_table(["variant", "episodes", "falls"] + [c.title for c in TRACKING_COLUMNS], rows_tracking)
    lines += [""] + markdown_table(["variant"] + [c.title for c in EFFORT_COLUMNS], rows_effort) + [""]
    return lines


def _column_text(summary: stats.CellSummary, column: Column) -> str:
    estimate = summary.estimates[column.name]
    return _fmt(estimate if column.ci else _mean_only(estimate), column.digits)


def _paired_table(cells, records, scenario: str, case: str, variants) -> list[str]:
    pairs = stats.variant_pairs(variants)
    if not pairs:
        return []
    rows = []
    for a, b in pairs:
        diffs = stats.paired_differences(cells, records, scenario, case, a, b, [c.name for c in PAIRED_COLUMNS])
        if diffs is not None:
            rows.append([f"{b} − {a}"] + [_fmt(diffs[c.name], PAIRED_DIGITS, star=True) for c in PAIRED_COLUMNS])
    return ["Paired differences:", ""] + markdown_table(["pair"] + [c.title for c in PAIRED_COLUMNS], rows) + [""]


def _compensation_table(effects: Sequence[stats.CompensationEffect]) -> list[str]:
    rows = []
    for effect in effects:
        row = [effect.variant]
        for name in COMPENSATION_TITLES:
            ratio = effect.ratios[name]
            row += [_fmt(effect.differences[name], PAIRED_DIGITS, star=True), "–" if ratio is None else f"{ratio:.2f}"]
        rows.append(row)
    header = ["variant"]
    for title in COMPENSATION_TITLES.values():
        header += [f"off − on: {title}", "off/on"]
    return (
        ["Compensation off vs on (paired over seeds; off/on = ratio of the means):", ""]
        + markdown_table(header, rows)
        + [""]
    )


def _push_section(results: stats.ComparisonStats, variants: Sequence[str]) -> list[str]:
    lines = []
    for variant in variants:
        grid = results.push_grids[variant]
        if not grid.forces:
            continue
        rows = []
        for i, force in enumerate(grid.forces):
            counts = [
                _count(grid.survived[i, j], grid.total[i, j]) if grid.total[i, j] else "–" for j in range(GAIT_PHASES)
            ]
            rows.append([f"{force:g} N"] + counts + [_count(grid.survived[i].sum(), grid.total[i].sum())])
        lines += [f"Survived pushes, {variant} (gait phase 0..7; phase p starts at gait row 3p):", ""]
        lines += markdown_table(["force"] + [str(p) for p in range(GAIT_PHASES)] + ["all"], rows) + [""]
    rows = []
    for (a, b), outcomes in results.push_pairs.items():
        rows.append([f"{a} vs {b}"] + [str(n) for n in outcomes])
    if rows:
        lines += ["Paired push outcomes (same push, same seed):", ""]
        lines += markdown_table(["pair", "both survive", "only first", "only second", "both fall"], rows) + [""]
    deviations = [(v, results.push_deviations[v]) for v in variants]
    if deviations:
        forces = list(deviations[0][1])
        lines += ["Largest horizontal velocity error within 1 s of the onset, over the survived pushes (m/s):", ""]
        rows = [[v] + [_fmt(e, 3) for e in by_force.values()] for v, by_force in deviations]
        lines += markdown_table(["variant"] + [f"{f:g} N" for f in forces], rows) + [""]
    return lines


def _top_speed_section(results: Sequence[stats.TopSpeed]) -> list[str]:
    rows = []
    for r in results:
        held = "–" if r.ramp_top is None else f"{r.ramp_top:g}"
        rows.append([r.variant, _count(r.falls, r.finished), _fmt(r.at_fall, 3), held, _fmt(r.vx_top, 3)])
    header = ["variant", "falls", "command at the fall (m/s)", "held to (m/s)", "measured vx, best gait period (m/s)"]
    return markdown_table(header, rows) + [""]


def _latency_section(rows: Sequence[stats.LatencyRow]) -> list[str]:
    if not rows:
        return []
    latencies = rows[0].latencies
    table = []
    for row in rows:
        cells = []
        for falls, finished, rmse in zip(row.falls, row.finished, row.rmse_vx, strict=True):
            text = f"{finished - falls}/{finished}"
            if rmse.n:
                text += f", {rmse.mean:.3f}"
            cells.append(text)
        tolerated = "–" if row.tolerated is None else f"{row.tolerated * 1000:g}"
        table.append([row.variant, *cells, tolerated])
    header = ["variant", *(f"{t * 1000:g} ms" for t in latencies), "walks up to (ms)"]
    lines = ["Episodes walked to the end and RMSE vx (m/s, mean over those) per solve delay:", ""]
    return lines + markdown_table(header, table) + [""]
