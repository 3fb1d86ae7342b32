"""Statistics of a comparison: estimates per cell, paired differences, ratios, push survival.

Every function returns numbers (:class:`~solo_gym.metrics.Estimate`, NamedTuples, arrays); the
report renders them. A *cell* is the planned episodes of one (scenario, case, variant), in seed
order. The cells of one (scenario, case) hold the same seeded episodes for each variant, so a
difference between two variants is paired: the Student-t interval of the per-seed differences
(:func:`~solo_gym.metrics.paired_difference`), in which the spread between seeds cancels.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np

from solo_gym.campaign.cells import (  # noqa: F401  (the campaign's, named here too)
    Cell,
    CellKey,
    Records,
    as_number,
    group_cells,
    metric,
    row_bases,
    seeds_per_case,
    variant_pairs,
)
from solo_gym.episodes import GAIT_PHASES, LATENCIES, latency_case_name, parse_push_case
from solo_gym.metrics import Estimate, mean_ci, paired_difference

SIMILAR_SPREAD = 0.25  # relative RMSE spread under which variants count as tracking alike
TRACKING_METRICS = ("rmse_vx", "rmse_vy", "rmse_wz")
OUTDOOR_METRICS = ("rmse_vx", "osc_vx_hold", "rmse_vy")  # outdoor / straight ratios
COMPENSATION_METRICS = ("osc_vx_hold", "rmse_vx", "osc_vy_hold")  # off against on (paper Fig. 4)
FALL_SCENARIOS = ("push", "top-speed", "latency", "stones", "gaps")  # scenarios that measure falls (read on their own)


def mean_ratio(numerator: Sequence[float | None], denominator: Sequence[float | None]) -> float | None:
    """Return mean(numerator) / mean(denominator), None when either is empty or the denominator is 0."""
    a, b = mean_ci(numerator), mean_ci(denominator)
    if a.n == 0 or b.n == 0 or b.mean == 0:
        return None
    return a.mean / b.mean


# --- one cell, and pairs of cells ----------------------------------------------------------
class CellSummary(NamedTuple):
    """What one cell gives: episode counts and the mean ± 95 % CI of each metric over its seeds."""

    finished: int
    planned: int
    falls: int
    estimates: dict[str, Estimate]


def summarise(cell: Cell, records: Records, names: Iterable[str]) -> CellSummary:
    """Return the counts of a cell and :func:`~solo_gym.metrics.mean_ci` of each named metric."""
    estimates = {name: mean_ci(cell.values(records, name)) for name in names}
    return CellSummary(cell.finished(records), len(cell.keys), cell.falls(records), estimates)


def paired_differences(
    cells: Mapping[CellKey, Cell], records: Records, scenario: str, case: str, a: str, b: str, names: Iterable[str]
) -> dict[str, Estimate] | None:
    """Return mean(b − a) ± 95 % CI per metric over the seeds of one case (None if a cell is missing)."""
    ca, cb = cells.get((scenario, case, a)), cells.get((scenario, case, b))
    if ca is None or cb is None:
        return None
    return {name: paired_difference(ca.values(records, name), cb.values(records, name)) for name in names}


def same_episodes(cells: Mapping[CellKey, Cell], scenario: str, case: str, variants: Sequence[str]) -> CellKey | None:
    """Return (scenario, case, first variant) of another scenario that runs exactly these episodes, or None."""
    keys = [k for v in variants if (scenario, case, v) in cells for k in cells[(scenario, case, v)].keys]
    for s, c, v in cells:
        if s != scenario and v == variants[0]:
            other = [k for w in variants if (s, c, w) in cells for k in cells[(s, c, w)].keys]
            if other == keys:
                return s, c, v
    return None


class FallCount(NamedTuple):
    """Falls of one cell."""

    scenario: str
    case: str
    variant: str
    falls: int
    finished: int


def falls_outside_push(cells: Mapping[CellKey, Cell], records: Records) -> list[FallCount]:
    """Return the cells with at least one fall, outside the scenarios that measure falls (FALL_SCENARIOS)."""
    counts = (FallCount(*key, cell.falls(records), cell.finished(records)) for key, cell in cells.items())
    return [c for c in counts if c.scenario not in FALL_SCENARIOS and c.falls]


# --- tracking: do the variants track alike? -------------------------------------------------
class Spread(NamedTuple):
    """The best and worst variant of one metric in one scenario, and their paired difference."""

    metric: str
    low_variant: str
    low: float  # mean over seeds
    high_variant: str
    high: float
    relative: float  # (high − low) / low; inf when low is not > 0
    difference: Estimate  # paired high − low

    @property
    def alike(self) -> bool:
        """Whether the spread is within :data:`SIMILAR_SPREAD` of the best."""
        return self.relative <= SIMILAR_SPREAD


def tracking_spread(
    cells: Mapping[CellKey, Cell], records: Records, scenario: str, variants: Sequence[str], name: str
) -> Spread | None:
    """Return the spread of a metric over the variants' "default" cells (None with fewer than two)."""
    means = {
        v: mean_ci(cells[(scenario, "default", v)].values(records, name))
        for v in variants
        if (scenario, "default", v) in cells
    }
    means = {v: e for v, e in means.items() if e.n}
    if len(means) < 2:
        return None
    lo, hi = min(means, key=lambda v: means[v].mean), max(means, key=lambda v: means[v].mean)
    rel = (means[hi].mean - means[lo].mean) / means[lo].mean if means[lo].mean > 0 else math.inf
    diff = paired_difference(
        cells[(scenario, "default", lo)].values(records, name), cells[(scenario, "default", hi)].values(records, name)
    )
    return Spread(name, lo, means[lo].mean, hi, means[hi].mean, rel, diff)


# --- perturbations: outdoor, compensation ---------------------------------------------------
class OutdoorEffect(NamedTuple):
    """Outdoor against straight for one variant (same seeds and command)."""

    variant: str
    ratios: dict[str, float | None]  # mean(outdoor) / mean(straight), per OUTDOOR_METRICS
    falls: int  # outdoors


def outdoor_effects(
    cells: Mapping[CellKey, Cell], records: Records, variants: Sequence[str], scenario: str = "outdoor"
) -> list[OutdoorEffect]:
    """Return the ``scenario``/straight ratios ("outdoor" or "rough") of each variant that ran both."""
    out = []
    for variant in variants:
        indoor, outdoor = cells.get(("straight", "default", variant)), cells.get((scenario, "default", variant))
        if indoor is None or outdoor is None:
            continue
        ratios = {n: mean_ratio(outdoor.values(records, n), indoor.values(records, n)) for n in OUTDOOR_METRICS}
        out.append(OutdoorEffect(variant, ratios, outdoor.falls(records)))
    return out


class CompensationEffect(NamedTuple):
    """The compensation term of eq. 9 switched off against on, for one variant."""

    variant: str
    differences: dict[str, Estimate]  # off − on, paired over seeds, per COMPENSATION_METRICS
    ratios: dict[str, float | None]  # mean(off) / mean(on)
    falls_off: int


def compensation_effects(
    cells: Mapping[CellKey, Cell], records: Records, variants: Sequence[str]
) -> list[CompensationEffect]:
    """Return the off-against-on effect of each variant that ran both cases."""
    out = []
    for variant in variants:
        on, off = cells.get(("compensation", "on", variant)), cells.get(("compensation", "off", variant))
        if on is None or off is None:
            continue
        differences, ratios = {}, {}
        for name in COMPENSATION_METRICS:
            a, b = on.values(records, name), off.values(records, name)
            differences[name], ratios[name] = paired_difference(a, b), mean_ratio(b, a)
        out.append(CompensationEffect(variant, differences, ratios, off.falls(records)))
    return out


# --- pushes ---------------------------------------------------------------------------------
def _survived(record: Mapping[str, Any]) -> bool:
    return bool(record["metrics"]["push_survived"])


class PushGrid(NamedTuple):
    """Push survival of one variant by force (rows, ascending) and gait phase (columns)."""

    forces: list[float]  # N
    survived: np.ndarray  # (F, GAIT_PHASES) episodes that survived
    total: np.ndarray  # (F, GAIT_PHASES) finished episodes

    @property
    def n_survived(self) -> int:
        """Return the survived pushes over the grid."""
        return int(self.survived.sum())

    @property
    def n_total(self) -> int:
        """Return the finished push episodes over the grid."""
        return int(self.total.sum())

    @property
    def rate(self) -> float:
        """Return the survived fraction over the grid (NaN without finished pushes)."""
        return self.n_survived / self.n_total if self.n_total else float("nan")

    def _by_force(self) -> list[tuple[float, float, float]]:
        """Return (force, survived, finished) per force, over the phases."""
        return list(zip(self.forces, self.survived.sum(axis=1), self.total.sum(axis=1), strict=True))

    @property
    def forces_all_survived(self) -> list[float]:
        """Return the forces survived at every phase that ran."""
        return [f for f, s, t in self._by_force() if t and s == t]

    @property
    def forces_none_survived(self) -> list[float]:
        """Return the forces survived at no phase that ran."""
        return [f for f, s, t in self._by_force() if t and s == 0]

    @property
    def phase_rates(self) -> np.ndarray:
        """Return the survived fraction per gait phase over all forces, (GAIT_PHASES,)."""
        return self.survived.sum(axis=0) / np.maximum(self.total.sum(axis=0), 1)

    @property
    def weakest_phases(self) -> list[int]:
        """Return the phases of the lowest survival rate."""
        rates = self.phase_rates
        return [p for p in range(GAIT_PHASES) if rates[p] == rates.min()]

    @property
    def strongest_phases(self) -> list[int]:
        """Return the phases of the highest survival rate."""
        rates = self.phase_rates
        return [p for p in range(GAIT_PHASES) if rates[p] == rates.max()]


def _push_cells(cells: Mapping[CellKey, Cell], variant: str) -> list[tuple[float, int, Cell]]:
    """Return (force N, phase, cell) of each push case of a variant, in planning order."""
    out = []
    for (scenario, case, v), cell in cells.items():
        push = parse_push_case(case) if scenario == "push" and v == variant else None
        if push is not None:
            out.append((*push, cell))
    return out


def push_grid(cells: Mapping[CellKey, Cell], records: Records, variant: str) -> PushGrid:
    """Return the survival counts of a variant's pushes over the finished episodes."""
    grid = _push_cells(cells, variant)
    forces = sorted({force for force, _, _ in grid})
    survived = np.zeros((len(forces), GAIT_PHASES))
    total = np.zeros((len(forces), GAIT_PHASES))
    for force, phase, cell in grid:
        i = forces.index(force)
        for key in cell.keys:
            if key in records:
                total[i, phase] += 1
                survived[i, phase] += _survived(records[key])
    return PushGrid(forces, survived, total)


class PairedOutcomes(NamedTuple):
    """Outcomes of the same push (same case and seed) under two variants."""

    both: int
    only_first: int
    only_second: int
    neither: int


def paired_push_outcomes(cells: Mapping[CellKey, Cell], records: Records, a: str, b: str) -> PairedOutcomes:
    """Return how often both, only a, only b or neither survived the same push."""
    counts = np.zeros((2, 2), dtype=int)  # [a survived, b survived]
    for (scenario, case, v), cell in cells.items():
        if scenario != "push" or v != a or ("push", case, b) not in cells:
            continue
        for ka, kb in zip(cell.keys, cells[("push", case, b)].keys, strict=True):
            if ka in records and kb in records:
                counts[int(_survived(records[ka])), int(_survived(records[kb]))] += 1
    return PairedOutcomes(int(counts[1, 1]), int(counts[1, 0]), int(counts[0, 1]), int(counts[0, 0]))


def push_deviations(cells: Mapping[CellKey, Cell], records: Records, variant: str) -> dict[float, Estimate]:
    """Return, per force of the variant's grid, the mean ± CI of ``push_deviation`` over the survived pushes."""
    grid = _push_cells(cells, variant)
    out = {}
    for force in sorted({force for force, _, _ in grid}):
        values = [
            as_number(records[k]["metrics"]["push_deviation"])
            for f, _, cell in grid
            if f == force
            for k in cell.keys
            if k in records and _survived(records[k])
        ]
        out[force] = mean_ci(values)
    return out


# --- top speed and latency --------------------------------------------------------------------
class TopSpeed(NamedTuple):
    """One variant on the top-speed ramp."""

    variant: str
    falls: int
    finished: int
    at_fall: Estimate  # the applied forward command at the fall, m/s, over the seeds that fell
    vx_top: Estimate  # largest gait-period mean of the measured forward velocity, m/s, over all seeds
    ramp_top: float | None  # the ramp's top (the command at the end of an episode that held), m/s


def top_speeds(cells: Mapping[CellKey, Cell], records: Records, variants: Sequence[str]) -> list[TopSpeed]:
    """Return the top-speed ramp's outcome for each variant that ran it."""
    out = []
    for variant in variants:
        cell = cells.get(("top-speed", "default", variant))
        if cell is None:
            continue
        done = [records[k] for k in cell.keys if k in records]
        fell = [float(r["metrics"]["final_command_vx"]) for r in done if r["metrics"]["fell"]]
        held = [float(r["metrics"]["final_command_vx"]) for r in done if not r["metrics"]["fell"]]
        out.append(
            TopSpeed(
                variant,
                len(fell),
                len(done),
                mean_ci(fell),
                mean_ci(cell.values(records, "vx_top")),
                max(held) if held else None,
            )
        )
    return out


class LatencyRow(NamedTuple):
    """One variant over the latency grid."""

    variant: str
    latencies: list[float]  # s, the grid's delays that ran
    falls: list[int]
    finished: list[int]
    rmse_vx: list[Estimate]  # over the seeds that did not fall

    @property
    def tolerated(self) -> float | None:
        """Return the longest delay below which no episode fell (None if the shortest already fell)."""
        best = None
        for latency, falls, finished in zip(self.latencies, self.falls, self.finished, strict=True):
            if not finished:
                continue
            if falls:
                break
            best = latency
        return best


def latency_rows(cells: Mapping[CellKey, Cell], records: Records, variants: Sequence[str]) -> list[LatencyRow]:
    """Return each variant's falls and forward tracking per delay of the latency scenario."""
    out = []
    for variant in variants:
        found = [
            (t, cells[("latency", latency_case_name(t), variant)])
            for t in LATENCIES
            if ("latency", latency_case_name(t), variant) in cells
        ]
        if not found:
            continue
        rmse = []
        for _, cell in found:
            values = [
                as_number(records[k]["metrics"]["rmse_vx"])
                for k in cell.keys
                if k in records and not records[k]["metrics"]["fell"]
            ]
            rmse.append(mean_ci(values))
        out.append(
            LatencyRow(
                variant,
                [t for t, _ in found],
                [c.falls(records) for _, c in found],
                [c.finished(records) for _, c in found],
                rmse,
            )
        )
    return out


# --- the report's statistics, once ---------------------------------------------------------
class ComparisonStats(NamedTuple):
    """The statistics of a comparison that span its cells, computed once (:func:`comparison_stats`).

    The Markdown (:mod:`~solo_gym.compare.report`, :mod:`~solo_gym.compare.reading`) and the plots
    (:mod:`~solo_gym.compare.plots`) render these; a scenario the comparison did not run has none.
    """

    outdoor: dict[str, list[OutdoorEffect]]  # by ground ("outdoor", "rough"): against straight
    compensation: list[CompensationEffect]
    push_grids: dict[str, PushGrid]  # by row
    push_pairs: dict[tuple[str, str], PairedOutcomes]  # by (a, b) of variant_pairs(rows)
    push_deviations: dict[str, dict[float, Estimate]]  # by row, then force
    top_speeds: list[TopSpeed]
    latency: list[LatencyRow]


def comparison_stats(
    cells: Mapping[CellKey, Cell], records: Records, rows: Sequence[str], scenarios: Sequence[str]
) -> ComparisonStats:
    """Return the statistics of the comparison's ``scenarios`` over its ``rows`` (variants, tuned and policy rows)."""
    grounds = [g for g in ("outdoor", "rough") if g in scenarios and "straight" in scenarios]
    pushed = "push" in scenarios
    return ComparisonStats(
        outdoor={g: outdoor_effects(cells, records, rows, g) for g in grounds},
        compensation=compensation_effects(cells, records, rows) if "compensation" in scenarios else [],
        push_grids={v: push_grid(cells, records, v) for v in rows} if pushed else {},
        push_pairs={(a, b): paired_push_outcomes(cells, records, a, b) for a, b in variant_pairs(rows)}
        if pushed
        else {},
        push_deviations={v: push_deviations(cells, records, v) for v in rows} if pushed else {},
        top_speeds=top_speeds(cells, records, rows) if "top-speed" in scenarios else [],
        latency=latency_rows(cells, records, rows) if "latency" in scenarios else [],
    )
