"""Statistics of a sweep: outcome rates and tracking error per cell, paired differences, breaking points.

The *outcome* of an episode is what the sweep counts: ``survived`` (ended without a fall) or, in
the field scenarios, ``crossed`` (the base got past the field's end with no fall,
:func:`solo_gym.metrics.crossed`); :func:`outcome_of` gives a scenario's. The cells of a sweep
are :class:`~solo_gym.campaign.cells.Cell` (one per grid, cell and row, seeds in order), so a
difference between two rows is paired over the same seeded episodes, as in a comparison.
Outcome rates carry a Wilson score interval; tracking errors a Student-t interval over the
episodes that did not fall (a fall ends the episode, so its error is not comparable).

A *breaking point* along an axis whose larger (or, for friction and stone size, smaller) values
are harder is the value where the outcome rate falls through :data:`BREAK_RATE`, interpolated
linearly between the two grid values around the crossing, for each combination of the other
axes' values. Its 95 % interval comes from a bootstrap over seeds (whole seeds are resampled, so
the episodes of one seed stay together along the axis), widened to at least the two grid values
around the crossing: the grid resolves no finer. A row succeeding over the whole range is
censored above (">= the last value"), one failing already at the first value below. Where the
rate climbs back to BREAK_RATE at a harder value after its first fall the outcome is not
monotonic in the value: the breaking point is that first failure's, and
:attr:`BreakingPoint.recovered` holds the harder values passed again.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from itertools import product
from typing import Any, NamedTuple

import numpy as np
from scipy import stats as scipy_stats

from solo_gym.campaign.cells import Cell, CellKey, Records, metric, variant_pairs
from solo_gym.metrics import Estimate, mean_ci, paired_difference
from solo_gym.sweep.grid import Grid, cell_name, parameter
from solo_gym.terrain import FIELD_KINDS

BREAK_RATE = 0.5  # outcome rate that defines a breaking point
BOOTSTRAP_SAMPLES = 2000
BOOTSTRAP_SEED = 0  # the intervals are reproducible
CONFIDENCE = 0.95


def survived(record: Mapping[str, Any]) -> bool:
    """Return whether an episode ended without a fall."""
    return not metric(record, "fell")


def tracking_error(record: Mapping[str, Any]) -> float | None:
    """Return the planar velocity tracking error of an episode, m/s: hypot(RMSE vx, RMSE vy) (None if it fell)."""
    if not survived(record):
        return None
    vx, vy = metric(record, "rmse_vx"), metric(record, "rmse_vy")
    return None if vx is None or vy is None else math.hypot(vx, vy)


def crossed(record: Mapping[str, Any]) -> bool:
    """Return whether an episode crossed its field (False on ground without one)."""
    return bool(metric(record, "crossed"))


OUTCOMES = {"survived": survived, "crossed": crossed}  # what a sweep counts, by name
# The outcome's name in the report's words: its rate, and its maps' file names.
OUTCOME_WORDS = {"survived": ("survival", "survival"), "crossed": ("crossing", "crossed")}


def outcome_of(scenario: str) -> str:
    """Return the outcome a sweep of ``scenario`` counts: "crossed" on a field, else "survived"."""
    return "crossed" if scenario in FIELD_KINDS else "survived"


def _check_outcome(outcome: str) -> str:
    if outcome not in OUTCOMES:
        raise ValueError(f"unknown sweep outcome {outcome!r}; valid: {', '.join(OUTCOMES)}")
    return outcome


def _outcomes(cell: Cell, records: Records, outcome: str = "survived") -> list[float | None]:
    """Return 1.0 (succeeded) / 0.0 (failed) per seed, None where the episode has not finished."""
    test = OUTCOMES[_check_outcome(outcome)]
    return [float(test(records[k])) if k in records else None for k in cell.keys]


def _errors(cell: Cell, records: Records) -> list[float | None]:
    return [tracking_error(records[k]) if k in records else None for k in cell.keys]


class Rate(NamedTuple):
    """A count of successes (survived, crossed) with its Wilson score interval."""

    successes: int
    total: int
    low: float
    high: float

    @property
    def rate(self) -> float:
        """Return the fraction of successes (NaN without episodes)."""
        return self.successes / self.total if self.total else math.nan

    def format(self) -> str:
        """Return e.g. "3/4 [0.30, 0.95]"."""
        if not self.total:
            return "–"
        return f"{self.successes}/{self.total} [{self.low:.2f}, {self.high:.2f}]"


def wilson(successes: int, total: int, confidence: float = CONFIDENCE) -> Rate:
    """Return the count and its Wilson score interval (NaN bounds without trials)."""
    if total == 0:
        return Rate(0, 0, math.nan, math.nan)
    z = float(scipy_stats.norm.ppf(0.5 + confidence / 2))
    p = successes / total
    centre = (p + z * z / (2 * total)) / (1 + z * z / total)
    half = z * math.sqrt(p * (1 - p) / total + z * z / (4 * total * total)) / (1 + z * z / total)
    return Rate(successes, total, max(0.0, centre - half), min(1.0, centre + half))


class CellStats(NamedTuple):
    """Outcome rate and tracking error of one row in one cell."""

    outcome: Rate  # survived or crossed, as the sweep counts
    tracking: Estimate  # m/s, over the episodes that did not fall


def cell_stats(cell: Cell, records: Records, outcome: str = "survived") -> CellStats:
    """Return the outcome rate (``outcome``: "survived" or "crossed") and tracking error of a cell."""
    outcomes = [o for o in _outcomes(cell, records, outcome) if o is not None]
    return CellStats(wilson(int(sum(outcomes)), len(outcomes)), mean_ci(_errors(cell, records)))


class PairStats(NamedTuple):
    """Row b against row a in one cell, paired over seeds (b − a)."""

    outcome: Estimate  # difference of the outcome's indicators (−1..1)
    tracking: Estimate  # m/s, over the seeds where neither fell


def pair_stats(a: Cell, b: Cell, records: Records, outcome: str = "survived") -> PairStats:
    """Return the paired differences b − a of the outcome and the tracking error."""
    return PairStats(
        paired_difference(_outcomes(a, records, outcome), _outcomes(b, records, outcome)),
        paired_difference(_errors(a, records), _errors(b, records)),
    )


# --- maps ---------------------------------------------------------------------------------------
def map_shape(grid: Grid) -> tuple[str | None, str | None, list[dict[str, float]]]:
    """Return the map's x axis, y axis (None for a 1-D grid) and the panels (values of the other axes)."""
    names = list(grid.names)
    x = names[0] if names else None
    y = names[1] if len(names) > 1 else None
    rest = names[2:]
    panels = [dict(zip(rest, values, strict=True)) for values in product(*(grid.values(n) for n in rest))]
    return x, y, panels


def map_cell_names(grid: Grid, panel: Mapping[str, float]) -> list[list[str]]:
    """Return the cell names of one map panel: rows are the y values, columns the x values."""
    x, y, _ = map_shape(grid)
    xs = grid.values(x) if x else (None,)
    ys = grid.values(y) if y else (None,)
    rows = []
    for yv in ys:
        row = []
        for xv in xs:
            values = {**panel, **({x: xv} if x else {}), **({y: yv} if y else {})}
            row.append(cell_name({n: values[n] for n in grid.names}))
        rows.append(row)
    return rows


# --- breaking points ----------------------------------------------------------------------------
class BreakingPoint(NamedTuple):
    """Where the outcome rate falls through BREAK_RATE along one axis, with its bootstrap interval."""

    axis: str
    others: dict[str, float]  # the other axes' values (the slice)
    variant: str
    values: tuple[float, ...]  # the axis values, from easiest to hardest
    rates: tuple[float, ...]  # outcome rate at each (NaN: nothing finished)
    estimate: float  # -inf: fails already at the easiest value; +inf: succeeds at the hardest
    low: float
    high: float
    seeds: int  # seeds with every episode of the slice finished
    recovered: tuple[float, ...] = ()  # harder values than the first failure passed again: not monotonic

    @property
    def monotonic(self) -> bool:
        """Whether no value harder than the first failure is passed again."""
        return not self.recovered

    @property
    def first_failure(self) -> float | None:
        """Return the easiest value whose rate is below BREAK_RATE (None: no value is)."""
        return first_failure(self.values, self.rates)

    def format(self, digits: int = 3) -> str:
        """Return e.g. "2.3 [1.9, 2.8]", "≥ 40" (survives the hardest value) or "< 0" (fails at the easiest)."""
        harder = parameter(self.axis).harder

        def one(v: float) -> str:
            progress = harder * v
            if progress == math.inf:
                return f"{'≥' if harder > 0 else '≤'} {self.values[-1]:.{digits}g}"
            if progress == -math.inf:
                return f"{'<' if harder > 0 else '>'} {self.values[0]:.{digits}g}"
            return f"{v:.{digits}g}"

        if not self.seeds:
            return "–"
        text = one(self.estimate)
        if self.low == self.high == self.estimate:
            return text
        return f"{text} [{one(self.low)}, {one(self.high)}]"


def crossing(values: Sequence[float], rates: Sequence[float], harder: int = +1, threshold: float = BREAK_RATE) -> float:
    """Return where ``rates`` (ordered from easiest to hardest value) first fall below ``threshold``.

    Linear interpolation between the last value at or above the threshold and the first below.
    Beyond the grid it is an infinity on the side of the values: ``harder`` · inf if no rate falls
    below (it survives the hardest value), −``harder`` · inf if the first one already does.
    NaN rates (no episodes) are skipped.
    """
    return _crossing(values, rates, harder, threshold)[0]


def first_failure(values: Sequence[float], rates: Sequence[float], threshold: float = BREAK_RATE) -> float | None:
    """Return the first of ``values`` (easiest to hardest) whose rate is below ``threshold`` (None: none is)."""
    return next((v for v, r in zip(values, rates, strict=True) if not math.isnan(r) and r < threshold), None)


def recovered(values: Sequence[float], rates: Sequence[float], threshold: float = BREAK_RATE) -> tuple[float, ...]:
    """Return the values harder than the first failure whose rate is back at ``threshold`` or above."""
    first = first_failure(values, rates, threshold)
    if first is None:
        return ()
    later = list(zip(values, rates, strict=True))[list(values).index(first) + 1 :]
    return tuple(v for v, r in later if not math.isnan(r) and r >= threshold)


def _crossing(
    values: Sequence[float], rates: Sequence[float], harder: int, threshold: float = BREAK_RATE
) -> tuple[float, tuple[float, float] | None]:
    """Return the crossing and the two grid values around it (None when it lies beyond the grid)."""
    pairs = [(v, r) for v, r in zip(values, rates, strict=True) if not math.isnan(r)]
    if not pairs:
        return math.nan, None
    if pairs[0][1] < threshold:
        return -harder * math.inf, None
    for (v0, r0), (v1, r1) in zip(pairs, pairs[1:], strict=False):
        if r1 < threshold:
            return v0 + (r0 - threshold) / (r0 - r1) * (v1 - v0), (v0, v1)
    return harder * math.inf, None


def breaking_point(
    values: Sequence[float],
    outcomes: np.ndarray,
    harder: int = +1,
    samples: int = BOOTSTRAP_SAMPLES,
    seed: int = BOOTSTRAP_SEED,
) -> tuple[float, float, float, tuple[float, ...], tuple[float, ...], int]:
    """Return (estimate, low, high, ordered values, rates, seeds) of a breaking point.

    ``outcomes``: (len(values), seeds) of 1 (succeeded), 0 (failed) or NaN (not finished); seeds with
    a NaN are left out. ``harder``: +1 when larger values are harder, -1 when smaller are.
    """
    if harder not in (-1, 1):
        raise ValueError(f"harder must be +1 or -1, got {harder!r}")
    order = np.argsort(values)[::harder]
    xs = tuple(float(values[i]) for i in order)
    data = np.asarray(outcomes, dtype=float)[order]
    data = data[:, ~np.isnan(data).any(axis=0)] if data.size else data
    n = data.shape[1] if data.ndim == 2 else 0
    if n == 0:
        return math.nan, math.nan, math.nan, xs, tuple(math.nan for _ in xs), 0
    rates = tuple(float(r) for r in data.mean(axis=1))
    estimate, bracket = _crossing(xs, rates, harder)
    rng = np.random.default_rng(seed)
    boot = np.array([crossing(xs, data[:, rng.integers(0, n, n)].mean(axis=1), harder) for _ in range(samples)])
    tail = (1 - CONFIDENCE) / 2
    lo, hi = np.quantile(boot, [tail, 1 - tail], method="inverted_cdf")
    low, high = float(lo), float(hi)
    if bracket is not None:  # the grid resolves no finer than the two values around the crossing
        low, high = min(low, *bracket), max(high, *bracket)
    return estimate, low, high, xs, rates, n


def breaking_points(
    cells: Mapping[CellKey, Cell], records: Records, grid: Grid, variant: str, outcome: str = "survived"
) -> list[BreakingPoint]:
    """Return the breaking points of a row along each harder-is-worse axis, per slice of the others.

    ``outcome``: what succeeds, "survived" or "crossed" (:func:`outcome_of`).
    """
    out = []
    for axis in grid.names:
        harder = parameter(axis).harder
        if harder == 0 or len(grid.values(axis)) < 2:
            continue
        others = [n for n in grid.names if n != axis]
        for combo in product(*(grid.values(n) for n in others)):
            fixed = dict(zip(others, combo, strict=True))
            values = grid.values(axis)
            rows = []
            for v in values:
                cell_values = {n: (v if n == axis else fixed[n]) for n in grid.names}
                cell = cells.get((grid.name, cell_name(cell_values), variant))
                rows.append([math.nan if o is None else o for o in _outcomes(cell, records, outcome)] if cell else [])
            width = max((len(r) for r in rows), default=0)
            matrix = np.array([r + [math.nan] * (width - len(r)) for r in rows], dtype=float).reshape(len(rows), width)
            estimate, low, high, xs, rates, n = breaking_point(values, matrix, harder)
            again = recovered(xs, rates)
            out.append(BreakingPoint(axis, fixed, variant, xs, rates, estimate, low, high, n, again))
    return out


def farthest(points: Sequence[BreakingPoint]) -> list[str]:
    """Return the variants whose breaking point goes farthest among ``points`` (one slice, several variants)."""
    scored = [p for p in points if p.seeds and not math.isnan(p.estimate)]
    if not scored:
        return []
    sign = parameter(scored[0].axis).harder
    best = max(sign * p.estimate for p in scored)
    return [p.variant for p in scored if sign * p.estimate == best]


# --- the report's statistics, once ---------------------------------------------------------------
class SweepStats(NamedTuple):
    """The statistics of a sweep, computed once (:func:`sweep_stats`); the report and the maps render them."""

    outcome: str  # "survived" or "crossed"
    cells: dict[CellKey, CellStats]  # every cell of every row
    pairs: dict[tuple[str, str, str, str], PairStats]  # by (grid, cell, a, b), (a, b) of variant_pairs(rows)
    points: dict[str, list[BreakingPoint]]  # by grid: every row's breaking points, rows in order


def sweep_stats(
    cells: Mapping[CellKey, Cell], records: Records, grids: Sequence[Grid], rows: Sequence[str], outcome: str
) -> SweepStats:
    """Return the outcome and tracking of every cell, the paired differences and the breaking points of a sweep."""
    pairs = {}
    for grid, name, a in cells:
        for first, b in variant_pairs(rows):
            if first == a and (grid, name, b) in cells:
                pairs[(grid, name, a, b)] = pair_stats(cells[(grid, name, a)], cells[(grid, name, b)], records, outcome)
    return SweepStats(
        outcome,
        {key: cell_stats(cell, records, outcome) for key, cell in cells.items()},
        pairs,
        {g.name: [p for v in rows for p in breaking_points(cells, records, g, v, outcome)] for g in grids},
    )
