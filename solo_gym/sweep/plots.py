"""Heat-maps of a sweep (matplotlib, Agg): outcome rate and tracking error per row, paired differences.

One figure per grid and quantity: a row of panels per row of the sweep (or per pair of rows), a
panel per combination of the axes beyond the first two; x is the grid's first axis, y its
second. Each square is annotated with its number (succeeded/finished for the outcome — survived,
or crossed on a field; ``*`` on a paired difference whose 95 % interval excludes 0). The
outcome's maps are ``GRID_survival.png`` (``GRID_crossed.png`` on a field) and
``GRID_diff_survival.png`` (``GRID_diff_crossed.png``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import numpy as np

from solo_gym.campaign.cells import variant_pairs
from solo_gym.campaign.figures import pyplot, save_figure
from solo_gym.sweep import stats
from solo_gym.sweep.grid import Grid, parameter

MAX_PANELS = 12  # panels per row; further combinations of the extra axes are left out of the figure

# A square of a map: its value (NaN: none) and its annotation, from the cell name.
Square = Callable[[str], tuple[float, str]]


def _fmt(value: float, digits: int = 2) -> str:
    return f"{value:.{digits}g}" if math.isfinite(value) else ""


def _squares(grid: Grid, panel: Mapping[str, float], square: Square) -> tuple[np.ndarray, list[list[str]]]:
    names = stats.map_cell_names(grid, panel)
    pairs = [[square(name) for name in row] for row in names]
    return np.array([[v for v, _ in row] for row in pairs], dtype=float), [[t for _, t in row] for row in pairs]


def _figure(
    out: Path, name: str, grid: Grid, rows: Sequence[tuple[str, Square]], title: str, cmap: str, limits, colorbar: str
) -> str | None:
    """Draw a row of heat-maps per (label, square) and save the figure; return its name (None without axes)."""
    x, y, panels = stats.map_shape(grid)
    if x is None or not rows:
        return None
    plt = pyplot()
    panels = panels[:MAX_PANELS]
    xs, ys = grid.values(x), (grid.values(y) if y else ("",))
    width, height = max(3.0, 0.6 * len(xs) + 1.5), max(1.9, 0.45 * len(ys) + 1.6)
    fig, axes = plt.subplots(
        len(rows),
        len(panels),
        figsize=(width * len(panels) + 1.5, height * len(rows)),
        squeeze=False,
        layout="constrained",
    )
    maps = [[_squares(grid, panel, square) for panel in panels] for _, square in rows]
    vmin, vmax = limits(np.array([m[0] for row in maps for m in row]))
    image = None
    for r, (label, _) in enumerate(rows):
        for c, panel in enumerate(panels):
            ax = axes[r][c]
            data, notes = maps[r][c]
            image = ax.imshow(data, origin="lower", aspect="auto", cmap=cmap, vmin=vmin, vmax=vmax)
            for i, row in enumerate(notes):
                for j, text in enumerate(row):
                    ax.text(j, i, text, ha="center", va="center", fontsize=7)
            ax.set_xticks(range(len(xs)), [f"{v:g}" for v in xs], fontsize=7)
            ax.set_yticks(range(len(ys)), [f"{v:g}" if y else "" for v in ys], fontsize=7)
            ax.set_xlabel(parameter(x).label, fontsize=8)
            if c == 0:
                ax.set_ylabel(f"{label}\n{parameter(y).label}" if y else label, fontsize=8)
            if r == 0 and panel:
                ax.set_title(", ".join(f"{k}={v:g}" for k, v in panel.items()), fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.colorbar(image, ax=axes, shrink=0.8, label=colorbar)
    return save_figure(plt, fig, out, name, tight_layout=False, bbox_inches="tight")


def _unit_range(data: np.ndarray) -> tuple[float, float]:
    return 0.0, 1.0


def _zero_to_max(data: np.ndarray) -> tuple[float, float | None]:
    finite = data[np.isfinite(data)]
    return 0.0, (float(finite.max()) if finite.size and finite.max() > 0 else None)


def _symmetric(data: np.ndarray) -> tuple[float, float]:
    finite = np.abs(data[np.isfinite(data)])
    limit = float(finite.max()) if finite.size and finite.max() > 0 else 1.0
    return -limit, limit


def write_maps(
    out: Path,
    grids: Sequence[Grid],
    variants: Sequence[str],
    results: stats.SweepStats,
) -> dict[str, list[str]]:
    """Write the heat-maps of every grid from the sweep's statistics; return the file names by grid."""
    return {grid.name: _grid_maps(out, grid, variants, results) for grid in grids}


def _grid_maps(out: Path, grid: Grid, variants: Sequence[str], results: stats.SweepStats) -> list[str]:
    outcome = results.outcome
    rate_word, file_word = stats.OUTCOME_WORDS[outcome]

    def cell_of(name: str, variant: str) -> stats.CellStats | None:
        return results.cells.get((grid.name, name, variant))

    def succeeded(variant: str) -> Square:
        def square(name: str) -> tuple[float, str]:
            s = cell_of(name, variant)
            if s is None or not s.outcome.total:
                return math.nan, ""
            return s.outcome.rate, f"{s.outcome.successes}/{s.outcome.total}"

        return square

    def tracking(variant: str) -> Square:
        def square(name: str) -> tuple[float, str]:
            s = cell_of(name, variant)
            value = s.tracking.mean if s is not None and s.tracking.n else math.nan
            return value, _fmt(value)

        return square

    def difference(a: str, b: str, field: str) -> Square:
        def square(name: str) -> tuple[float, str]:
            pair = results.pairs.get((grid.name, name, a, b))
            if pair is None:
                return math.nan, ""
            e = getattr(pair, field)
            if not e.n:
                return math.nan, ""
            return e.mean, _fmt(e.mean) + (" *" if e.excludes_zero else "")

        return square

    pairs = variant_pairs(variants)
    figures = [
        (file_word, [(v, succeeded(v)) for v in variants], f"{rate_word} rate", "RdYlGn", _unit_range, outcome),
        (
            "tracking",
            [(v, tracking(v)) for v in variants],
            "velocity tracking error (episodes that did not fall)",
            "viridis",
            _zero_to_max,
            "hypot(RMSE vx, RMSE vy), m/s",
        ),
    ]
    if pairs:
        figures += [
            (
                f"diff_{file_word}",
                [(f"{b} − {a}", difference(a, b, "outcome")) for a, b in pairs],
                f"paired {rate_word} difference (*: 95 % CI excludes 0)",
                "coolwarm_r",
                _symmetric,
                f"b − a, {outcome} fraction",
            ),
            (
                "diff_tracking",
                [(f"{b} − {a}", difference(a, b, "tracking")) for a, b in pairs],
                "paired tracking-error difference (*: 95 % CI excludes 0)",
                "coolwarm",
                _symmetric,
                "b − a, m/s",
            ),
        ]
    names = []
    for suffix, rows, title, cmap, limits, bar in figures:
        written = _figure(out, f"{grid.name}_{suffix}.png", grid, rows, f"{grid.name}: {title}", cmap, limits, bar)
        if written:
            names.append(written)
    return names
