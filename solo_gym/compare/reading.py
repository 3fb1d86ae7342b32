"""The report's automatic reading: one sentence per finding, written from the statistics.

The sentences set the simulated numbers beside the paper's hardware results (Léziart et al.,
RA-L 2022): Sec. V-B for the tracking of scenarios 1 and 2 (Fig. 7) and the outdoor test
(Fig. 9), Sec. III-B for the compensation term of eq. 9 (Fig. 4).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from controllers.mpc import variant_names
from solo_gym.compare import stats
from solo_gym.compare.stats import Cell, CellKey, Records
from solo_gym.metrics import paired_difference

_TRACKING_LABELS = {"rmse_vx": ("vx", "m/s"), "rmse_vy": ("vy", "m/s"), "rmse_wz": ("wz", "rad/s")}
TRACKING_SCENARIOS = ("straight", "s-turn", "outdoor", "rough")  # whose RMSEs are compared across variants
_OUTDOOR_LABELS = {"rmse_vx": "RMSE vx", "osc_vx_hold": "osc. vx", "rmse_vy": "RMSE vy"}


def reading(
    cells: Mapping[CellKey, Cell],
    records: Records,
    variants: Sequence[str],
    scenarios: Sequence[str],
    results: stats.ComparisonStats,
) -> list[str]:
    """Return the sentences of the reading, in report order (``results``: the comparison's statistics)."""
    out: list[str] = []
    if stats.seeds_per_case(cells) < 2:
        out.append("One seed per case: no confidence intervals; differences below are single paired episodes.")
    falls = [
        f"{c.variant} in {c.scenario}/{c.case}" + (f" ({c.falls}/{c.finished})" if c.finished > 1 else "")
        for c in stats.falls_outside_push(cells, records)
    ]
    out.append("Falls outside the push grid: " + (", ".join(falls) if falls else "none") + ".")
    mpc = [v for v in variants if v in variant_names()]  # "the variants": the MPC variants among themselves
    out += _similarity(cells, records, mpc, scenarios)
    out += _against_base(cells, records, variants, scenarios, results)
    for ground in ("outdoor", "rough"):
        if ground in scenarios and "straight" in scenarios:
            out += _outdoor(results.outdoor[ground], ground)
    if "compensation" in scenarios:
        out += _compensation(results.compensation)
    if "push" in scenarios:
        out += _pushes([(v, results.push_grids[v]) for v in variants])
    if "top-speed" in scenarios:
        out += _top_speed(results.top_speeds)
    if "latency" in scenarios:
        out += _latency(results.latency)
    if "straight" in scenarios:
        out += _paper(cells, records, variants)
    return out


def _similarity(cells, records, variants, scenarios) -> list[str]:
    """One line per tracking scenario: do the variants track alike (RMSE spread ≤ 25 %)?"""
    out = []
    if len(variants) < 2:
        return out
    for scenario in (s for s in scenarios if s in TRACKING_SCENARIOS):
        alike, apart = [], []
        for name in stats.TRACKING_METRICS:
            spread = stats.tracking_spread(cells, records, scenario, variants, name)
            if spread is None:
                continue
            label, unit = _TRACKING_LABELS[name]
            resolved = ", paired CI excludes 0" if spread.difference.excludes_zero else ""
            text = f"{label} {spread.low:.3f} ({spread.low_variant}) to {spread.high:.3f} {unit} "
            text += f"({spread.high_variant}), +{100 * spread.relative:.0f} %{resolved}"
            (alike if spread.alike else apart).append(text)
        if not (alike or apart):
            continue
        if not apart:
            out.append(
                f"{scenario}: the variants track alike — every RMSE within {100 * stats.SIMILAR_SPREAD:.0f} % of the "
                "best (" + "; ".join(alike) + ")."
            )
        else:
            line = f"{scenario}: the variants differ in " + "; ".join(apart)
            if alike:
                line += "; alike in " + "; ".join(alike)
            out.append(line + ".")
    return out


def _against_base(cells, records, variants, scenarios, results: stats.ComparisonStats) -> list[str]:
    """One line per tuned or policy row: its tracking and push survival against its base variant."""
    out = []
    bases = stats.row_bases(cells)
    for row in variants:
        base = bases.get(row)
        if base is None or base not in variants:
            continue
        parts = []
        for scenario in (s for s in scenarios if s in TRACKING_SCENARIOS):
            a, b = cells.get((scenario, "default", base)), cells.get((scenario, "default", row))
            if a is None or b is None:
                continue
            ratio = stats.mean_ratio(b.values(records, "rmse_vx"), a.values(records, "rmse_vx"))
            diff = paired_difference(a.values(records, "rmse_vx"), b.values(records, "rmse_vx"))
            if ratio is not None:
                parts.append(
                    f"{scenario} RMSE vx ×{ratio:.2f}" + (" (paired CI excludes 0)" if diff.excludes_zero else "")
                )
        if "push" in scenarios:
            mine, theirs = results.push_grids[row], results.push_grids[base]
            if mine.n_total and theirs.n_total:
                parts.append(
                    f"pushes survived {mine.n_survived}/{mine.n_total} against {theirs.n_survived}/{theirs.n_total}"
                )
        if parts:
            out.append(f"{row} against its base {base}: " + "; ".join(parts) + ".")
    return out


def _outdoor(effects: Sequence[stats.OutdoorEffect], ground: str = "outdoor") -> list[str]:
    """Outdoor (or rough) against straight on the same seeds (same command): what the ground changed."""
    parts = []
    for effect in effects:
        ratios = [f"{_OUTDOOR_LABELS[n]} ×{r:.2f}" for n, r in effect.ratios.items() if r is not None]
        if effect.falls:
            ratios.append(f"{effect.falls} fall(s)")
        if ratios:
            parts.append(f"{effect.variant} " + ", ".join(ratios))
    if not parts:
        return []
    return [f"{ground.capitalize()} vs straight (same seeds and command; {ground}/straight): " + "; ".join(parts) + "."]


def _compensation(effects: Sequence[stats.CompensationEffect]) -> list[str]:
    parts, rmse_only = [], []
    for effect in effects:
        ratio, ratio_rmse = effect.ratios["osc_vx_hold"], effect.ratios["rmse_vx"]
        fall_text = f", {effect.falls_off} fall(s) without it" if effect.falls_off else ""
        if ratio is not None:
            rmse_text = f" (RMSE vx ×{ratio_rmse:.2f})" if ratio_rmse is not None else ""
            parts.append(f"{effect.variant} ×{ratio:.2f}{rmse_text}{fall_text}")
        elif ratio_rmse is not None:
            rmse_only.append(f"{effect.variant} ×{ratio_rmse:.2f}{fall_text}")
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


def _pushes(grids: Sequence[tuple[str, stats.PushGrid]]) -> list[str]:
    out = []
    for variant, grid in grids:
        if not grid.forces or grid.n_total == 0:
            continue
        full, none = grid.forces_all_survived, grid.forces_none_survived
        text = f"{variant} survives {grid.n_survived}/{grid.n_total} pushes ({100 * grid.rate:.0f} %)"
        if full:
            text += (
                f"; all phases up to {max(full):g} N"
                if all(f in full for f in grid.forces if f <= max(full))
                else f"; all phases at {', '.join(f'{f:g}' for f in full)} N"
            )
        if none:
            text += f"; none at {', '.join(f'{f:g}' for f in none)} N"
        rates = grid.phase_rates
        if rates.max() > rates.min():
            weak, strong = grid.weakest_phases, grid.strongest_phases
            text += f"; weakest phase(s) {', '.join(map(str, weak))}, strongest {', '.join(map(str, strong))}"
        else:
            text += "; no phase dependence at this grid"
        out.append("Pushes: " + text + ".")
    return out


def _top_speed(results: Sequence[stats.TopSpeed]) -> list[str]:
    """Who runs fastest on the ramp: the command at the fall, and the speed actually reached."""
    parts = []
    for r in results:
        if not r.finished:
            continue
        if r.falls == r.finished:
            text = f"{r.variant} falls at {r.at_fall.format(3)} m/s"
        elif r.falls:
            text = f"{r.variant} falls in {r.falls}/{r.finished} seeds (at {r.at_fall.format(3)} m/s)"
            text += f", holds {r.ramp_top:g} m/s in the others"
        else:
            text = f"{r.variant} holds the whole ramp ({r.ramp_top:g} m/s)"
        if r.vx_top.n:
            text += f", measured {r.vx_top.format(3)} m/s at best"
        parts.append(text)
    if not parts:
        return []
    return [
        "Top speed (command ramp at 0.1 m/s², clip lifted; mean ± CI over seeds): "
        + "; ".join(parts)
        + " (paper: 1.0 m/s on hardware; the authors name the legs' singularities as the limit)."
    ]


def _latency(rows: Sequence[stats.LatencyRow]) -> list[str]:
    """The longest solve delay each variant walks the paper's scenario 1 with, and its cost in tracking."""
    parts = []
    for row in rows:
        tolerated = row.tolerated
        if tolerated is None:
            parts.append(f"{row.variant} falls already at {row.latencies[0] * 1000:g} ms")
            continue
        text = f"{row.variant} walks up to {tolerated * 1000:g} ms"
        i = row.latencies.index(tolerated)
        if i + 1 < len(row.latencies):
            text += f" and falls at {row.latencies[i + 1] * 1000:g} ms ({row.falls[i + 1]}/{row.finished[i + 1]})"
        else:
            text += " (the longest delay of the grid) without a fall"
        first, last = row.rmse_vx[0], row.rmse_vx[i]
        if first.n and last.n and i > 0:
            text += f"; RMSE vx {first.mean:.3f} → {last.mean:.3f} m/s"
        parts.append(text)
    if not parts:
        return []
    return ["Latency (scenario 1 with every solve delayed): " + "; ".join(parts) + "."]


def _paper(cells, records, variants) -> list[str]:
    """The 0.8 m/s hold of scenario 1 against the paper's hardware numbers (Sec. V-B, Fig. 7)."""
    parts = []
    for variant in variants:
        cell = cells.get(("straight", "default", variant))
        if cell is None:
            continue
        e = stats.summarise(cell, records, ("osc_vx_hold", "osc_vy_hold", "peak_torque")).estimates
        if e["osc_vx_hold"].n:
            parts.append(
                f"{variant}: vx {e['osc_vx_hold'].mean:.2f}, vy {e['osc_vy_hold'].mean:.2f} m/s, "
                f"peak τ {e['peak_torque'].mean:.2f} Nm"
            )
    if not parts:
        return []
    return [
        "Against the paper's hardware numbers at 0.8 m/s (oscillation ≈0.15 m/s forward, ≈0.1 m/s lateral, "
        "torque peaks ≈2.1 Nm): " + "; ".join(parts) + " (the simulated motors saturate at 2.7 Nm)."
    ]
