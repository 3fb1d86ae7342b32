"""Statistics of a comparison on synthetic records whose answers are worked out by hand.

Three seeds of two variants over straight, outdoor, compensation and a two-force push grid; no
simulation. Intervals are Student t: with 3 seeds the 97.5 % quantile of t(2) is 4.302653
(any t table), so a half-width is 4.302653 · sd / √3.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from solo_gym.compare import RunInfo, plan_episodes, stats, write_report
from solo_gym.episodes import LATENCIES

VARIANTS = ["linear", "nonlinear"]
SEEDS = 3
T_2 = 4.302653  # t(2) quantile at 0.975
RMSE_VX_EXTRA = (0.01, 0.02, 0.01)  # nonlinear − linear RMSE vx per seed


def synthetic_metrics(item) -> dict:
    """Metrics of one planned episode; see the module docstring for the numbers they make."""
    spec, seed, nonlinear = item.spec, item.seed, item.variant == "nonlinear"
    outdoor = spec.friction < 1.0
    rmse_vx = 0.04 + 0.02 * seed + (RMSE_VX_EXTRA[seed] if nonlinear else 0.0)
    off = not spec.compensation
    metrics = {
        "fell": off and nonlinear and seed == 2,
        "rmse_vx": rmse_vx * (1.5 if outdoor else 1.0),
        "rmse_vy": 0.04 if nonlinear else 0.03,  # nonlinear 33 % worse: not alike
        "rmse_wz": 0.07,  # equal: no spread
        "osc_vx_hold": 0.2 + 0.01 * seed if off else 0.1,
        "osc_vy_hold": 0.1,
        "peak_torque": 2.5,
        "push_survived": None,
        "push_deviation": None,
    }
    if spec.pushes:
        push = spec.pushes[0]
        survived = push.force < 30 or (nonlinear and push.phase < 4 and seed != 2)
        deviation = 0.02 * push.force + 0.01 * seed if survived else 9.9  # falls must not count
        metrics.update(push_survived=survived, push_deviation=deviation, fell=not survived)
    return metrics


@pytest.fixture(scope="module")
def planned():
    return plan_episodes(["straight", "outdoor", "compensation", "push"], VARIANTS, SEEDS, push_forces=[20.0, 30.0])


@pytest.fixture(scope="module")
def records(planned):
    return {i.key: {"key": i.key, "metrics": synthetic_metrics(i), "timing_metrics": {}} for i in planned}


@pytest.fixture(scope="module")
def cells(planned):
    return stats.group_cells(planned)


def test_a_cell_holds_one_case_and_variant_in_seed_order(cells, records):
    cell = cells[("straight", "default", "linear")]
    assert cell.values(records, "rmse_vx") == pytest.approx([0.04, 0.06, 0.08])
    assert (cell.finished(records), cell.falls(records)) == (3, 0)
    assert cells[("compensation", "off", "nonlinear")].falls(records) == 1
    # A seed not finished yet counts as planned, not finished, and drops out of the estimates.
    partial = {k: r for k, r in records.items() if k != cell.keys[1]}
    summary = stats.summarise(cell, partial, ["rmse_vx"])
    assert (summary.finished, summary.planned, summary.falls) == (2, 3, 0)
    assert summary.estimates["rmse_vx"].n == 2
    assert summary.estimates["rmse_vx"].mean == pytest.approx(0.06)
    # One seed: a mean without an interval.
    one = stats.summarise(cell, {cell.keys[0]: records[cell.keys[0]]}, ["rmse_vx"]).estimates["rmse_vx"]
    assert (one.mean, one.n) == (pytest.approx(0.04), 1) and math.isnan(one.half_width)


def test_mean_and_ci_of_a_cell(cells, records):
    estimate = stats.summarise(cells[("straight", "default", "linear")], records, ["rmse_vx"]).estimates["rmse_vx"]
    # 0.04, 0.06, 0.08: mean 0.06, sd 0.02.
    assert estimate.mean == pytest.approx(0.06)
    assert estimate.half_width == pytest.approx(T_2 * 0.02 / math.sqrt(3), rel=1e-6)


def test_paired_difference_and_its_ci(cells, records):
    names = ["rmse_vx", "rmse_vy"]
    diffs = stats.paired_differences(cells, records, "straight", "default", "linear", "nonlinear", names)
    # Per-seed differences 0.01, 0.02, 0.01: mean 0.04/3, sd √(1/3)·0.01; the seed spread cancels.
    vx = diffs["rmse_vx"]
    assert vx.n == 3 and vx.mean == pytest.approx(0.04 / 3)
    assert vx.half_width == pytest.approx(T_2 * math.sqrt(1 / 3) * 0.01 / math.sqrt(3), rel=1e-6)
    assert not vx.excludes_zero  # 0.0133 ± 0.0143
    vy = diffs["rmse_vy"]  # a constant difference: a zero-width interval that excludes 0
    assert vy.mean == pytest.approx(0.01) and vy.half_width == pytest.approx(0.0, abs=1e-12) and vy.excludes_zero
    assert stats.paired_differences(cells, records, "straight", "default", "linear", "footsteps", ["rmse_vx"]) is None
    assert stats.variant_pairs(["a", "b", "c"]) == [("a", "b"), ("a", "c"), ("b", "c")]


def test_tracking_spread_names_the_best_and_worst_variant(cells, records):
    vx = stats.tracking_spread(cells, records, "straight", VARIANTS, "rmse_vx")
    assert (vx.low_variant, vx.high_variant) == ("linear", "nonlinear")
    assert (vx.low, vx.high) == (pytest.approx(0.06), pytest.approx(0.06 + 0.04 / 3))
    assert vx.relative == pytest.approx((0.04 / 3) / 0.06) and vx.alike  # +22 % ≤ 25 %
    assert vx.difference.mean == pytest.approx(0.04 / 3)  # paired: worst − best
    vy = stats.tracking_spread(cells, records, "straight", VARIANTS, "rmse_vy")
    assert vy.relative == pytest.approx(1 / 3) and not vy.alike and vy.difference.excludes_zero
    wz = stats.tracking_spread(cells, records, "straight", VARIANTS, "rmse_wz")
    assert (wz.low_variant, wz.high_variant, wz.relative) == ("linear", "linear", 0.0)
    assert stats.tracking_spread(cells, records, "straight", ["linear"], "rmse_vx") is None


def test_outdoor_and_compensation_effects(cells, records):
    (linear, nonlinear) = stats.outdoor_effects(cells, records, VARIANTS)
    assert linear.variant == "linear" and linear.ratios["rmse_vx"] == pytest.approx(1.5)
    assert linear.ratios["rmse_vy"] == pytest.approx(1.0) and linear.falls == 0
    assert nonlinear.ratios["rmse_vx"] == pytest.approx(1.5)

    effects = {e.variant: e for e in stats.compensation_effects(cells, records, VARIANTS)}
    on_off = effects["linear"]
    # osc. vx hold on 0.1, off 0.20, 0.21, 0.22: paired off − on 0.11 ± t·0.01/√3, ratio 0.21/0.1.
    assert on_off.differences["osc_vx_hold"].mean == pytest.approx(0.11)
    assert on_off.differences["osc_vx_hold"].half_width == pytest.approx(T_2 * 0.01 / math.sqrt(3), rel=1e-6)
    assert on_off.ratios["osc_vx_hold"] == pytest.approx(2.1)
    assert on_off.ratios["rmse_vx"] == pytest.approx(1.0) and on_off.falls_off == 0
    assert effects["nonlinear"].falls_off == 1


def test_push_survival_grid(cells, records):
    linear = stats.push_grid(cells, records, "linear")
    assert linear.forces == [20.0, 30.0]
    np.testing.assert_array_equal(linear.total, np.full((2, 8), 3))
    np.testing.assert_array_equal(linear.survived, [[3] * 8, [0] * 8])
    assert (linear.n_survived, linear.n_total, linear.rate) == (24, 48, 0.5)
    assert (linear.forces_all_survived, linear.forces_none_survived) == ([20.0], [30.0])
    np.testing.assert_array_equal(linear.phase_rates, np.full(8, 0.5))  # no phase dependence

    nonlinear = stats.push_grid(cells, records, "nonlinear")
    np.testing.assert_array_equal(nonlinear.survived, [[3] * 8, [2] * 4 + [0] * 4])
    assert (nonlinear.n_survived, nonlinear.forces_all_survived, nonlinear.forces_none_survived) == (32, [20.0], [])
    np.testing.assert_allclose(nonlinear.phase_rates, [5 / 6] * 4 + [0.5] * 4)
    assert (nonlinear.weakest_phases, nonlinear.strongest_phases) == ([4, 5, 6, 7], [0, 1, 2, 3])

    # Unfinished pushes count nowhere.
    assert stats.push_grid(cells, {}, "linear").n_total == 0


def test_paired_push_outcomes_and_deviations(cells, records):
    outcomes = stats.paired_push_outcomes(cells, records, "linear", "nonlinear")
    # 20 N: both survive all 24; 30 N: nonlinear alone survives phases 0-3 of seeds 0 and 1.
    assert outcomes == stats.PairedOutcomes(both=24, only_first=0, only_second=8, neither=16)
    linear = stats.push_deviations(cells, records, "linear")
    assert list(linear) == [20.0, 30.0]
    assert (linear[20.0].mean, linear[20.0].n) == (pytest.approx(0.41), 24)  # 0.40, 0.41, 0.42 per seed
    assert linear[30.0].n == 0  # no survived push: no estimate
    nonlinear = stats.push_deviations(cells, records, "nonlinear")
    assert (nonlinear[30.0].mean, nonlinear[30.0].n) == (pytest.approx(0.605), 8)


def test_falls_and_shared_episodes(cells, records):
    assert stats.falls_outside_push(cells, records) == [stats.FallCount("compensation", "off", "nonlinear", 1, 3)]
    # 'straight' and compensation 'on' are the same episodes; 'off' differs.
    assert stats.same_episodes(cells, "straight", "default", VARIANTS) == ("compensation", "on", "linear")
    assert stats.same_episodes(cells, "compensation", "on", VARIANTS) == ("straight", "default", "linear")
    assert stats.same_episodes(cells, "compensation", "off", VARIANTS) is None
    assert stats.seeds_per_case(cells) == SEEDS
    assert stats.mean_ratio([1.0, 3.0], [0.0, 0.0]) is None and stats.mean_ratio([], [1.0]) is None


def test_the_report_renders_the_statistics(tmp_path, planned, records, cells):
    run = RunInfo(seeds=SEEDS, workers=1, wall_time=0.0, n_run=0, n_skipped=len(records), command_line="solo-gym x")
    report = write_report(tmp_path, planned, records, VARIANTS, run).read_text()
    diffs = stats.paired_differences(cells, records, "straight", "default", "linear", "nonlinear", ["rmse_vx"])
    assert f"| nonlinear − linear | {diffs['rmse_vx'].format(2)} |" in report
    effect = stats.compensation_effects(cells, records, VARIANTS)[0]
    assert f"×{effect.ratios['osc_vx_hold']:.2f}" in report
    grid = stats.push_grid(cells, records, "linear")
    assert f"linear survives {grid.n_survived}/{grid.n_total} pushes" in report
    for section in ("## Reading", "## straight", "## outdoor", "## push", "### compensation off", "## Files"):
        assert section in report, section
    # Without time series only the push plot can be drawn.
    assert sorted(p.name for p in tmp_path.glob("*.png")) == ["push_survival.png"]
    assert "## Time series not used" not in report


# --- top speed and latency: their own synthetic episodes ----------------------------------------
def ramp_and_delay_metrics(item) -> dict:
    """linear falls on the ramp at 1.30/1.32/1.34 m/s; nonlinear holds seed 0 and falls at 1.4/1.5.

    On the latency grid linear falls from its fifth delay on, nonlinear only at the sixth on seed 0;
    the RMSE of vx is 0.03 m/s plus the delay in seconds.
    """
    seed, nonlinear = item.seed, item.variant == "nonlinear"
    if item.scenario == "top-speed":
        fell = not (nonlinear and seed == 0)
        final = (1.3 + 0.1 * seed if nonlinear else 1.30 + 0.02 * seed) if fell else 1.6
        return {"fell": fell, "final_command_vx": final, "vx_top": final - 0.1, "rmse_vx": 0.1}
    latency = item.spec.latency
    fell = (latency >= LATENCIES[5] and seed == 0) if nonlinear else latency >= LATENCIES[4]
    return {"fell": fell, "rmse_vx": 0.03 + latency, "final_command_vx": 0.0, "vx_top": 0.8}


def test_top_speed_and_latency_tolerance(tmp_path):
    planned = plan_episodes(["top-speed", "latency"], VARIANTS, SEEDS)
    records = {i.key: {"key": i.key, "metrics": ramp_and_delay_metrics(i), "timing_metrics": {}} for i in planned}
    cells = stats.group_cells(planned)
    linear, nonlinear = stats.top_speeds(cells, records, VARIANTS)
    assert (linear.falls, linear.finished, linear.ramp_top) == (3, 3, None)
    assert linear.at_fall.mean == pytest.approx(1.32)
    assert linear.at_fall.half_width == pytest.approx(T_2 * 0.02 / math.sqrt(3))
    assert (nonlinear.falls, nonlinear.ramp_top) == (2, 1.6) and nonlinear.at_fall.mean == pytest.approx(1.45)
    rows = {r.variant: r for r in stats.latency_rows(cells, records, VARIANTS)}
    assert rows["linear"].tolerated == LATENCIES[3] and rows["nonlinear"].tolerated == LATENCIES[4]
    assert rows["linear"].falls == [0, 0, 0, 0, 3, 3] and rows["nonlinear"].falls == [0, 0, 0, 0, 0, 1]
    last = rows["nonlinear"].rmse_vx[5]
    assert last.n == 2 and last.mean == pytest.approx(0.03 + LATENCIES[5])
    assert stats.falls_outside_push(cells, records) == []  # these scenarios measure falls
    run = RunInfo(seeds=SEEDS, workers=1, wall_time=0.0, n_run=0, n_skipped=len(records))
    report = write_report(tmp_path, planned, records, VARIANTS, run).read_text()
    assert f"| linear | 3/3 | {linear.at_fall.format(3)} | – |" in report
    ms = [f"{t * 1000:g}" for t in LATENCIES]
    assert f"linear walks up to {ms[3]} ms and falls at {ms[4]} ms (3/3)" in report
    assert f"nonlinear walks up to {ms[4]} ms and falls at {ms[5]} ms (1/3)" in report
    cells_text = " | ".join(f"3/3, {0.03 + t:.3f}" for t in LATENCIES[:5])
    assert f"| nonlinear | {cells_text} | 2/3, {0.03 + LATENCIES[5]:.3f} | {ms[4]} |" in report
