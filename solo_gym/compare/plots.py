"""The report's plots (matplotlib, Agg): velocities, top-view trajectories, compensation, pushes, solve times.

The velocity and trajectory plots follow the paper's Fig. 7 and 8 (scenarios 1 and 2 of Sec. V-B),
the compensation plot its Fig. 4 (Sec. III-B, eq. 9). Each plot takes arrays already loaded by
:mod:`solo_gym.campaign.store` and statistics from :mod:`solo_gym.compare.stats`.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import numpy as np

from controllers.geometry import rotate_xy
from solo_gym.campaign.figures import pyplot, save_figure  # noqa: F401  (the campaign's, named here too)
from solo_gym.compare import stats
from solo_gym.compare.plan import VELOCITY_PLOT_SCENARIOS
from solo_gym.compare.stats import Cell, CellKey
from solo_gym.episodes import GAIT_PHASES, HOLD_WINDOWS
from solo_gym.rollout import SERIES_FIELDS

VARIANT_COLORS = {"linear": "tab:blue", "nonlinear": "tab:orange", "footsteps": "tab:green"}
# Tuned and policy rows (labels other than a variant's): these colours in the order of the rows.
ROW_COLORS = ("tab:purple", "tab:red", "tab:brown", "tab:pink", "tab:olive", "tab:cyan", "tab:gray")


def row_colors(rows: Sequence[str]) -> dict[str, str]:
    """Return a colour per row: a variant's own, then ROW_COLORS in row order for the others (cycling)."""
    others = [r for r in rows if r not in VARIANT_COLORS]
    colours = {r: ROW_COLORS[i % len(ROW_COLORS)] for i, r in enumerate(others)}
    return {r: VARIANT_COLORS.get(r) or colours[r] for r in rows}


# The arrays the plots read from a time series, with their columns (see SERIES_FIELDS).
PLOTTED_ARRAYS = {
    name: SERIES_FIELDS[name]
    for name in ("time", "command", "velocity", "position", "yaw", "mpc_solve_time", "tick_time")
}


def _first_seed_series(cells, series, scenario: str, case: str, variant: str) -> dict[str, np.ndarray] | None:
    """Return the time series of the lowest seed of a cell that has one."""
    cell = cells.get((scenario, case, variant))
    if cell is None:
        return None
    return next((series[key] for key in cell.keys if key in series), None)


def _default_series(cells, series, scenario: str, variants) -> dict[str, dict[str, np.ndarray]]:
    """Return the first-seed series of the scenario's "default" case, by variant (those that have one)."""
    data = {v: _first_seed_series(cells, series, scenario, "default", v) for v in variants}
    return {v: s for v, s in data.items() if s is not None}


def _reference_path(series: dict[str, np.ndarray]) -> np.ndarray:
    """Integrate the reference velocity (yaw frame) from the first pose: (T, 2) world xy."""
    dt = np.diff(series["time"], prepend=0.0)
    x, y = series["position"][0, :2]
    yaw = series["yaw"][0]
    path = np.empty((dt.size, 2))
    for k, (vx, vy, wz) in enumerate(series["command"]):
        yaw += wz * dt[k]
        dx, dy = rotate_xy(yaw, (vx, vy)) * dt[k]
        x, y = x + dx, y + dy
        path[k] = (x, y)
    return path


def write_plots(
    out: Path,
    cells: Mapping[CellKey, Cell],
    series: Mapping[str, dict[str, np.ndarray]],
    variants: Sequence[str],
    results: stats.ComparisonStats,
) -> list[str]:
    """Write the report's PNG plots into ``out``; return their file names.

    ``series`` holds the time series by result key (:func:`~solo_gym.campaign.store.load_all_series`
    with :data:`PLOTTED_ARRAYS`); ``results`` (:func:`~solo_gym.compare.stats.comparison_stats`) the push outcomes.
    """
    plt = pyplot()
    scenarios = list(dict.fromkeys(scenario for scenario, _, _ in cells))
    tracking = [s for s in VELOCITY_PLOT_SCENARIOS if s in scenarios]
    written = [_plot_velocities(plt, out, cells, series, scenario, variants) for scenario in tracking]
    written += [
        _plot_trajectories(plt, out, cells, series, tracking, variants),
        _plot_compensation(plt, out, cells, series, variants) if "compensation" in scenarios else None,
        _plot_push(plt, out, results.push_grids, variants) if "push" in scenarios else None,
        _plot_solve_times(plt, out, cells, series, variants),
    ]
    return [name for name in written if name]


def _plot_velocities(plt, out, cells, series, scenario, variants) -> str | None:
    data = _default_series(cells, series, scenario, variants)
    if not data:
        return None
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    labels = ("forward vx (m/s)", "lateral vy (m/s)", "yaw rate wz (rad/s)")
    ref = next(iter(data.values()))
    window = HOLD_WINDOWS.get("straight") if scenario in ("straight", "outdoor") else None
    reached = reached_window(window, data.values())
    for k, ax in enumerate(axes):
        ax.plot(ref["time"], ref["command"][:, k], "k--", lw=1.2, label="reference")
        for variant, arrays in data.items():
            ax.plot(
                arrays["time"], arrays["velocity"][:, k], color=row_colors(variants)[variant], lw=1.0, label=variant
            )
        ax.set_ylabel(labels[k])
        ax.grid(alpha=0.3)
        if reached:
            ax.axvspan(*reached, color="0.9", zorder=0)
    axes[0].legend(loc="upper right", ncol=len(data) + 1, fontsize=8)
    axes[-1].set_xlabel("time (s)")
    grey = ""
    if reached:
        grey = "; grey: the 0.8 m/s hold" + ("" if reached == window else f", cut at {reached[1]:g} s")
    elif window:
        grey = f"; the episodes end before the 0.8 m/s hold at {window[0]:g}–{window[1]:g} s"
    fig.suptitle(f"{scenario}: true base velocity vs reference (seed 0{grey})")
    return save_figure(plt, fig, out, f"velocity_{scenario}.png")


def reached_window(
    window: tuple[float, float] | None, series: Iterable[Mapping[str, np.ndarray]]
) -> tuple[float, float] | None:
    """Return the part of ``window`` (s) the longest of these episodes reaches (None: no part, or no window)."""
    ends = [float(arrays["time"][-1]) for arrays in series if len(arrays["time"])]
    if window is None or not ends or max(ends) <= window[0]:
        return None
    return window[0], min(window[1], max(ends))


def _plot_trajectories(plt, out, cells, series, scenarios, variants) -> str | None:
    panels = []
    for scenario in scenarios:
        data = _default_series(cells, series, scenario, variants)
        if data:
            panels.append((scenario, data))
    if not panels:
        return None
    fig, axes = plt.subplots(1, len(panels), figsize=(5 * len(panels), 4.6), squeeze=False)
    for ax, (scenario, data) in zip(axes[0], panels, strict=True):
        ref = _reference_path(next(iter(data.values())))
        ax.plot(ref[:, 0], ref[:, 1], "k--", lw=1.2, label="reference (integrated)")
        for variant, arrays in data.items():
            pos = arrays["position"]
            ax.plot(pos[:, 0], pos[:, 1], color=row_colors(variants)[variant], lw=1.2, label=variant)
            ax.plot(pos[-1, 0], pos[-1, 1], "o", color=row_colors(variants)[variant], ms=4)
        ax.set_title(scenario)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8, loc="best")
    fig.suptitle("Top view of the base trajectory (seed 0)")
    return save_figure(plt, fig, out, "trajectories.png")


def _plot_compensation(plt, out, cells, series, variants) -> str | None:
    rows = []
    for variant in variants:
        on = _first_seed_series(cells, series, "compensation", "on", variant)
        off = _first_seed_series(cells, series, "compensation", "off", variant)
        if on is not None or off is not None:
            rows.append((variant, on, off))
    if not rows:
        return None
    fig, axes = plt.subplots(len(rows), 1, figsize=(9, 2.6 * len(rows) + 0.6), sharex=True, squeeze=False)
    window = HOLD_WINDOWS["straight"]
    reached = reached_window(window, [a for _, on, off in rows for a in (on, off) if a is not None])
    for ax, (variant, on, off) in zip(axes[:, 0], rows, strict=True):
        ref = on if on is not None else off
        ax.plot(ref["time"], ref["command"][:, 0], "k--", lw=1.2, label="reference")
        for label, arrays, color in (("without compensation", off, "tab:red"), ("with compensation", on, "tab:blue")):
            if arrays is None:
                continue
            t, err = arrays["time"], arrays["velocity"][:, 0] - arrays["command"][:, 0]
            mask = (t >= window[0]) & (t <= window[1])
            amp = f", osc. {np.max(np.abs(err[mask])):.3f} m/s" if mask.any() else ""
            ax.plot(t, arrays["velocity"][:, 0], color=color, lw=1.0, label=label + amp)
        if reached:
            ax.axvspan(*reached, color="0.9", zorder=0)
        ax.set_ylabel("vx (m/s)")
        ax.set_title(variant, fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper right")
    axes[-1, 0].set_xlabel("time (s)")
    absent = "" if reached else "; the episodes end before the 0.8 m/s hold"
    fig.suptitle(f"Forward velocity with and without the compensation term (paper Fig. 4; seed 0{absent})")
    return save_figure(plt, fig, out, "compensation.png")


def _plot_push(plt, out, push_grids: Mapping[str, stats.PushGrid], variants) -> str | None:
    grids = [(v, *push_grids[v]) for v in variants]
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
    return save_figure(plt, fig, out, "push_survival.png", tight_layout=False, bbox_inches="tight")


def _plot_solve_times(plt, out, cells, series, variants) -> str | None:
    solve: dict[str, list[np.ndarray]] = {v: [] for v in variants}
    tick: dict[str, list[np.ndarray]] = {v: [] for v in variants}
    seen = set()
    for (_, _, variant), cell in cells.items():
        for key in cell.keys:
            if key in seen or key not in series:
                continue
            seen.add(key)
            s, t = series[key]["mpc_solve_time"], series[key]["tick_time"]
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
            body.set_facecolor(row_colors(variants)[v])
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
    fig.suptitle("Wall-clock times over the plotted episodes (on the machine that ran them)")
    return save_figure(plt, fig, out, "solve_times.png")
