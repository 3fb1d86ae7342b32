"""Sweeps over the stones and gaps fields: cells to specs, the checks before any episode, breaking
points on the crossing rate (hand-made records, a case not monotonic in the value), one real sweep."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from cli_support import run_cli  # tests/cli_support.py

from solo_gym.campaign.cells import group_cells
from solo_gym.campaign.plan import tuned_row, tuned_spec
from solo_gym.campaign.store import RESULTS_FILE
from solo_gym.episodes import HEADLINE_GAPS, scenario_cases
from solo_gym.rollout import env_options
from solo_gym.sweep import build_grids, cell_spec, plan_sweep
from solo_gym.sweep.report import SweepRunInfo, write_sweep_report
from solo_gym.sweep.stats import breaking_points

MAPPED = tuned_row("linear@foothold_map=1")


# --- cells to specs ---------------------------------------------------------------------------------
def test_a_field_cell_is_the_compare_scenario_with_the_cells_field():
    seed = 100
    headline = scenario_cases("gaps", seed)[0].spec
    assert cell_spec("gaps", {}, seed) == headline  # the comparison's episode, key and all
    mapped = cell_spec("gaps", {"map_error": 0.0}, seed, overrides=MAPPED.overrides)
    assert mapped == tuned_spec(headline, MAPPED.overrides) and mapped.map_error is None  # 0: the map as it is
    wide = cell_spec("gaps", {"gap": 0.2}, seed)
    assert (wide.terrain.gap, wide.terrain.spacing, wide.terrain.seed) == (0.2, HEADLINE_GAPS["spacing"], seed)
    assert wide.steer and wide.command == "walk" and wide.duration == headline.duration
    stones = cell_spec("stones", {"stone_size": 0.15, "gap": 0.08, "jitter": 0.0}, seed)
    assert (stones.terrain.stone_size, stones.terrain.gap, stones.terrain.jitter) == (0.15, 0.08, 0.0)
    # A slower walk lasts longer: the episode ends once the command has the base past the field.
    slow, fast = cell_spec("gaps", {"speed": 0.15}, seed), cell_spec("gaps", {"speed": 0.6}, seed)
    assert (slow.speed, fast.speed) == (0.15, 0.6)
    assert slow.duration > 1.8 * headline.duration and headline.duration > fast.duration


def test_a_map_error_has_the_cells_size_in_a_direction_drawn_from_the_seed():
    seeds = range(100, 110)
    specs = [cell_spec("stones", {"map_error": 0.05}, s, overrides=MAPPED.overrides) for s in seeds]
    assert all(s.foothold_map and math.hypot(*s.map_error) == pytest.approx(0.05) for s in specs)
    assert len({round(math.atan2(dy, dx), 6) for dx, dy in (s.map_error for s in specs)}) == len(specs)
    assert cell_spec("stones", {"map_error": 0.05}, 100, overrides=MAPPED.overrides) == specs[0]  # reproducible
    double = cell_spec("stones", {"map_error": 0.1}, 100, overrides=MAPPED.overrides).map_error
    assert double == pytest.approx(tuple(2 * e for e in specs[0].map_error))  # the seed's direction, twice as far
    assert env_options(specs[0])["map_error"] == specs[0].map_error  # it reaches the env


def test_rows_with_changed_settings_and_later_seeds_are_planned():
    grids = build_grids(["gap=0.1,0.2"])
    planned = plan_sweep(grids, ["linear"], 2, "gaps", tuned=[MAPPED], first_seed=100)
    assert [(p.case, p.seed, p.variant) for p in planned[:4]] == [
        ("gap=0.1", 100, "linear"),
        ("gap=0.1", 100, "linear@foothold_map=1"),
        ("gap=0.1", 101, "linear"),
        ("gap=0.1", 101, "linear@foothold_map=1"),
    ]
    blind, mapped = planned[0], planned[1]
    assert mapped.base_variant == "linear" and mapped.spec.foothold_map and not blind.spec.foothold_map
    assert mapped.spec.terrain == blind.spec.terrain


# --- checks before any episode ----------------------------------------------------------------------
@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--scenario", "gaps", "--param", "stone_size=0.1,0.2"], "stone_size is a parameter of the stones field"),
        (["--scenario", "walk", "--param", "gap=0.1"], "it needs --scenario gaps or stones, got 'walk'"),
        (["--scenario", "stones", "--param", "stone_size=0.2,0.05"], "stones of 0.05 m are smaller than"),
        (["--scenario", "stones", "--param", "gap=0.06,0.03"], "jitter must be < gap / 2 = 0.015 m"),
        (["--scenario", "stones", "--param", "jitter=0.01,0.03"], "jitter must be < gap / 2 = 0.03 m"),
        (["--scenario", "gaps", "--param", "gap=0.1,0.35"], "gaps of 0.35 m every 0.4 m"),
        (["--scenario", "gaps", "--param", "gap=0,0.1"], "gap: expected a value in (0, inf), got 0"),
        (["--scenario", "stones", "--param", "roughness=0.02"], "roughness lays bumpy ground"),
        (["--scenario", "straight", "--param", "speed=0.5"], "it needs --scenario walk, gaps or stones"),
        (["--scenario", "gaps", "--param", "map_error=0.02"], "rows without: linear"),
        (["--scenario", "gaps", "--tuned", "linear@latency=0.01", "--param", "map_error=0.02"], "linear@latency"),
        (["--scenario", "walk", "--param", "map_error=0.02"], "it needs --scenario stones or gaps"),
        (["--scenario", "gaps", "--param", "map_error=0.25"], "map_error: expected a value in [0, 0.2], got 0.25"),
        (["--scenario", "gaps", "--first-seed", "-1", "--param", "gap=0.1"], "expected an integer >= 0"),
    ],
)
def test_bad_field_sweeps_stop_with_exit_2_before_any_episode(tmp_path, capsys, monkeypatch, args, message):
    import solo_gym.campaign.run as run

    monkeypatch.setattr(run, "run_job", lambda payload: pytest.fail("an episode ran"))
    out = tmp_path / "out"
    code, _, err = run_cli(capsys, "sweep", "--variants", "linear", "--seeds", "1", "--out", str(out), *args)
    assert code == 2 and message in err, err
    assert not (out / RESULTS_FILE).exists()


# --- breaking points on the crossing rate -----------------------------------------------------------
GAPS = (0.1, 0.14, 0.18, 0.22)
# Seeds (of 4) crossing at each gap width: a row crossing less as the gaps widen, and one whose
# crossing comes back at 0.18 m after failing at 0.14 m.
CROSSED = {"linear@foothold_map=1": (4, 4, 1, 0), "nonlinear@foothold_map=1": (4, 1, 3, 0)}


def _field_records(planned) -> dict:
    records = {}
    for item in planned:
        index = GAPS.index(item.spec.terrain.gap)
        crossed = item.seed - 100 < CROSSED[item.variant][index]
        # The last seed of a failure stands still before the field instead of falling: not crossed either.
        fell = not crossed and item.seed != 103
        metrics = {"fell": fell, "crossed": crossed, "rmse_vx": 0.05, "rmse_vy": 0.01}
        records[item.key] = {"key": item.key, "metrics": metrics, "timing_metrics": {}}
    return records


def test_breaking_points_on_hand_made_crossings_and_a_case_not_monotonic(tmp_path):
    rows = [tuned_row(label) for label in CROSSED]
    grids = build_grids(["gap=" + ",".join(map(str, GAPS))])
    planned = plan_sweep(grids, [], 4, "gaps", tuned=rows, first_seed=100)
    records = _field_records(planned)
    cells = group_cells(planned)
    (linear,) = breaking_points(cells, records, grids[0], "linear@foothold_map=1", "crossed")
    # Crossed on 4/4 at 0.14 m and 1/4 at 0.18 m: half the seeds at 0.14 + 0.04 · (1 − 0.5) / (1 − 0.25).
    assert linear.estimate == pytest.approx(0.14 + 0.04 * 0.5 / 0.75)
    assert linear.low <= 0.14 and linear.high >= 0.18  # no finer than the grid around the crossing
    assert linear.rates == (1.0, 1.0, 0.25, 0.0) and linear.monotonic and linear.seeds == 4
    (nonlinear,) = breaking_points(cells, records, grids[0], "nonlinear@foothold_map=1", "crossed")
    assert not nonlinear.monotonic and nonlinear.recovered == (0.18,) and nonlinear.first_failure == 0.14
    assert nonlinear.estimate == pytest.approx(0.1 + 0.04 * 0.5 / 0.75)  # the first failure's crossing
    # Counted on survival instead, the seed standing still would pass: the sweep counts crossings.
    (survival,) = breaking_points(cells, records, grids[0], "linear@foothold_map=1", "survived")
    assert survival.rates[2:] == (0.5, 0.25)

    run = SweepRunInfo("gaps", 4, "local", 1, 0.0, 0, len(records), "solo-gym sweep ...", first_seed=100)
    report = write_sweep_report(tmp_path, grids, planned, records, list(CROSSED), run).read_text()
    assert "Seeds per cell: 4 (100..103)" in report and "*Crossing*" in report
    assert "(the largest value crossed by half the seeds): linear@foothold_map=1 0.167 [" in report
    assert "| gap (m) | – | 0.167 [0.14, 0.193] | 0.127 [0.1, 0.2] (not monotonic) |" in report
    assert (
        "nonlinear@foothold_map=1: crossing is not monotonic in gap (m) — it first fails at 0.14 (1/4 crossed) "
        "yet passes again at 0.18 (3/4); the breaking point given is the first failure's." in report
    )
    assert "| gap=0.18 | 1/4 [0.05, 0.70] | 3/4 [0.30, 0.95] |" in report
    for png in ("grid_crossed.png", "grid_diff_crossed.png"):
        assert (tmp_path / png).stat().st_size > 5_000 and f"]({png})" in report
    assert not (tmp_path / "grid_survival.png").exists()


# --- one real sweep ---------------------------------------------------------------------------------
def test_a_tiny_gap_sweep_runs_through_the_cli(tmp_path, capsys):
    out = tmp_path / "sw"
    # 6 s: the walk reaches the first gap (the field starts at x = 1.2 m), so the width changes the episode.
    code, printed, err = run_cli(
        capsys,
        "sweep",
        "--tuned",
        "linear@foothold_map=1",
        "--scenario",
        "gaps",
        "--param",
        "gap=0.1,0.25",
        "--seeds",
        "1",
        "--first-seed",
        "100",
        "--duration",
        "6",
        "--out",
        str(out),
    )
    assert code == 0, err
    assert "2 episodes (2 cells x linear@foothold_map=1 x 1 seed(s), gaps)" in printed
    records = [json.loads(line) for line in (out / RESULTS_FILE).read_text().splitlines()]
    gaps = {r["spec"]["terrain"]["gap"]: r for r in records}
    assert sorted(gaps) == [0.1, 0.25]
    assert all(r["spec"]["seed"] == 100 and r["spec"]["foothold_map"] for r in records)
    assert all(r["metrics"]["crossed"] is False for r in records)  # 6 s is too short to get past the field
    assert not np.isclose(gaps[0.1]["metrics"]["rmse_vx"], gaps[0.25]["metrics"]["rmse_vx"])
    report = (out / "report.md").read_text()
    assert "| gap (m) | – | < 0.1 |" in report and "(grid_crossed.png)" in report
