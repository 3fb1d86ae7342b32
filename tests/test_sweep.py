"""The sweep without simulation: grids and their checks, cells to episode specs, breaking points, the report."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from solo_gym.campaign.store import RESULTS_FILE
from solo_gym.cli import main
from solo_gym.episodes import PUSH_CYCLE, EpisodeSpec, with_sensors
from solo_gym.rollout import env_options
from solo_gym.sweep import MAX_CELLS, breaking_point, build_grids, cell_spec, load_grid_file, parse_param, plan_sweep
from solo_gym.sweep.grid import parse_values
from solo_gym.sweep.report import SweepRunInfo, write_sweep_report
from solo_gym.sweep.stats import crossing, wilson


# --- grids ----------------------------------------------------------------------------------------
def test_param_lists_and_inclusive_ranges():
    assert parse_param("payload=0,0.5,1") == ("payload", (0.0, 0.5, 1.0))
    assert parse_param("push_force=20:40:10") == ("push_force", (20.0, 30.0, 40.0))
    assert parse_param("latency=0:0.03:0.01") == ("latency", (0.0, 0.01, 0.02, 0.03))
    assert parse_param(" friction = 0.4, 0.4 ,1") == ("friction", (0.4, 1.0))  # a repeated value is one cell


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("mass=1", "unknown sweep parameter 'mass'; valid: payload"),
        ("payload", "expects NAME=v1,v2"),
        ("payload=", "no values given"),
        ("payload=a,1", "must be a number, got 'a'"),
        ("payload=0:two:1", "range stop must be a number, got 'two'"),
        ("payload=2:1:0.5", "empty range"),
        ("payload=0:1:0", "a step > 0"),
        ("payload=0:1", "a range is start:stop:step"),
        ("payload=-1", "expected a value in [0, inf)"),
        ("friction=0", "expected a value in (0, 10]"),
        ("push_phase=8", "expected a value in [0, 7]"),
        ("push_phase=1.5", "expected a whole number"),
        ("latency=nan", "expected a finite number"),
    ],
)
def test_bad_params_say_what_was_expected(text, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        parse_param(text)


def test_grid_file_with_several_grids_and_params_crossed_in(tmp_path):
    path = tmp_path / "grid.toml"
    path.write_text(
        "[grid.payload]\npayload = [0, 1]\n"
        '[grid.push]\npush_force = "20:30:10"\npush_phase = {start = 0, stop = 4, num = 2}\n'
    )
    grids = load_grid_file(path)
    assert [(g.name, g.axes) for g in grids] == [
        ("payload", (("payload", (0.0, 1.0)),)),
        ("push", (("push_force", (20.0, 30.0)), ("push_phase", (0.0, 4.0)))),
    ]
    crossed = build_grids(["k_feedback=0.03,0.16", "payload=2"], path)
    assert crossed[0].axes == (("payload", (2.0,)), ("k_feedback", (0.03, 0.16)))
    assert crossed[1].n_cells == 4 * 2 * 1  # push_force x push_phase x k_feedback x payload


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("payload = [0, 1", "is not valid TOML"),
        ("speed_limit = [1]", "unknown sweep parameter 'speed_limit'"),
        ("payload = []", "no values given"),
        ('payload = ["heavy"]', "must be a number, got 'heavy'"),
        ("payload = {start = 0, stop = 2}", "exactly one of step or num"),
        ("payload = {start = 0, stop = 2, step = 1, by = 3}", "start, stop and step"),
        ("[grid.a]\n", "no parameters"),
        ("", "defines no parameters"),
    ],
)
def test_bad_grid_files_name_the_file_and_the_problem(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ValueError, match=re.escape(message)) as err:
        build_grids([], path)
    assert "bad.toml" in str(err.value)


def test_a_grid_over_the_cell_limit_needs_confirming():
    params = ["push_force=0:999:1", "payload=0:100.5:0.5"]  # 1000 x 202 cells
    with pytest.raises(ValueError, match=f"202000 cells \\(over {MAX_CELLS}\\); pass --yes"):
        build_grids(params)
    assert build_grids(params, confirmed=True)[0].n_cells == 202_000
    with pytest.raises(ValueError, match="needs parameters"):
        build_grids([])


def test_cli_rejects_bad_grids_before_any_episode(tmp_path, capsys, monkeypatch):
    import solo_gym.campaign.run as run

    monkeypatch.setattr(run, "run_job", lambda payload: pytest.fail("an episode ran"))
    out = tmp_path / "out"
    base = ["sweep", "--variants", "linear", "--seeds", "1", "--out", str(out)]
    for args, message in (
        (["--param", "gravity=1"], "unknown sweep parameter 'gravity'"),
        (["--param", "payload=1:0:1"], "empty range"),
        (["--param", "speed=1.2", "--scenario", "s-turn"], "needs --scenario walk"),
        (["--param", "push_force=20", "--duration", "1"], "does not happen in an episode of 1 s"),
        (["--param", "push_force=0:999:1", "--param", "roughness=0:0.1:0.0005"], "pass --yes"),
        (["--param", "payload=1", "--address", "auto"], "needs --backend ray"),
        (["--param", "payload=1", "--variants", "quadratic"], "unknown variant 'quadratic'"),
    ):
        with pytest.raises(SystemExit) as exit_:
            main([*base, *args])
        assert exit_.value.code == 2
        assert message in capsys.readouterr().err
    assert not (out / RESULTS_FILE).exists()


# --- cells to specs --------------------------------------------------------------------------------
def test_a_cell_changes_only_what_it_names():
    base = cell_spec("walk", {}, seed=3, sensors="ideal")
    assert base == EpisodeSpec(seed=3, command="walk", duration=base.duration)
    assert cell_spec("walk", {}, seed=3) == with_sensors(base, "solo12")  # Solo-12's sensors by default
    spec = cell_spec(
        "walk",
        {"payload": 1.5, "payload_x": 0.1, "friction": 0.5, "roughness": 0.02, "push_force": 30, "push_phase": 5},
        seed=3,
    )
    assert spec.masses[0].mass == 1.5 and spec.masses[0].position == (0.1, 0.0, 0.0)
    assert spec.friction == 0.5 and spec.terrain.amplitude == 0.02 and spec.terrain.seed == 3
    (push,) = spec.pushes
    assert (push.force, push.direction, push.phase, push.cycle) == (30.0, 90.0, 5, PUSH_CYCLE)
    assert cell_spec("walk", {"payload": 0.0, "push_force": 0.0}, 0) == cell_spec("walk", {}, 0)  # 0: none


def test_stack_settings_reach_the_env_and_keep_other_specs_keys():
    fast = cell_spec("walk", {"speed": 1.5, "latency": 0.03, "k_feedback": 0.16}, seed=0)
    options = env_options(fast)
    assert options["command_limits"][0] == 1.5  # the 1 m/s clip lifted to the swept speed
    assert dict(options["stack_config"].latency) == {"linear": 0.03, "nonlinear": 0.03, "footsteps": 0.03}
    assert options["stack_config"].planner.k_feedback == 0.16
    assert fast.duration > cell_spec("walk", {}, 0).duration  # a longer ramp, then a hold
    assert "stack_config" not in env_options(cell_spec("walk", {}, 0))
    assert "latency" not in EpisodeSpec().to_dict()  # unset settings leave existing keys as they were
    assert EpisodeSpec.from_dict(fast.to_dict()) == fast


def test_every_variant_runs_the_same_episodes():
    grids = build_grids(["payload=0,1", "latency=0.002,0.02"])
    planned = plan_sweep(grids, ["linear", "footsteps"], seeds=2)
    assert len(planned) == 4 * 2 * 2
    by_variant = {v: [(p.case, p.seed, p.spec) for p in planned if p.variant == v] for v in ("linear", "footsteps")}
    assert by_variant["linear"] == by_variant["footsteps"]
    assert len({p.key for p in planned}) == len(planned)


# --- breaking points --------------------------------------------------------------------------------
def test_crossing_interpolates_and_censors():
    assert crossing([0, 1, 2], [1.0, 1.0, 0.0]) == pytest.approx(1.5)
    assert crossing([0, 1, 2], [1.0, 0.75, 0.25]) == pytest.approx(1.5)
    assert crossing([0, 1, 2], [1.0, 1.0, 1.0]) == math.inf
    assert crossing([0, 1, 2], [0.0, 0.0, 0.0]) == -math.inf
    assert crossing([1.0, 0.5, 0.2], [1.0, 1.0, 1.0], harder=-1) == -math.inf  # survives the lowest friction


def test_breaking_point_of_synthetic_outcomes_with_a_bootstrap_interval():
    # 8 seeds; seed s survives payloads below its own limit 1.0 + 0.25 s (kg): the crossing lies
    # between the grid values, and resampling seeds moves it.
    values = [0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0]
    limits = 1.0 + 0.25 * np.arange(8)
    outcomes = np.array([[float(v < lim) for lim in limits] for v in values])
    estimate, low, high, xs, rates, n = breaking_point(values, outcomes, harder=+1)
    assert n == 8 and xs == tuple(values)
    assert rates[1] == 1.0 and rates[3:5] == (5 / 8, 3 / 8) and rates[-1] == 0.0
    assert estimate == pytest.approx(1.75)  # 5/8 at 1.5 kg, 3/8 at 2 kg: half-way
    assert low <= 1.5 and high >= 2.0  # at least the grid values around the crossing
    assert values[1] <= low and high <= values[-2]
    # The same outcomes read as friction (smaller is harder) cross at the mirrored place.
    mirrored = breaking_point([-v for v in values], outcomes, harder=-1)
    assert mirrored[0] == pytest.approx(-estimate)
    # An unfinished episode leaves its seed out.
    outcomes[3, 0] = np.nan
    assert breaking_point(values, outcomes)[5] == 7


def test_wilson_interval():
    rate = wilson(8, 10)
    assert rate.rate == 0.8 and 0.49 < rate.low < 0.5 and 0.94 < rate.high < 0.95
    assert wilson(0, 4).low == 0.0 and wilson(4, 4).high == 1.0


def _record(item, fell: bool, rmse: float) -> dict:
    metrics = {"fell": fell, "rmse_vx": rmse, "rmse_vy": 0.0, "termination": "fall" if fell else "time_limit"}
    return {"key": item.key, "metrics": metrics, "timing_metrics": {}}


def test_report_of_synthetic_records_gives_maps_breaking_points_and_pairs(tmp_path):
    grids = build_grids(["payload=0,1,2,3", "push_phase=0,4"])
    variants = ["linear", "footsteps"]
    planned = plan_sweep(grids, variants, seeds=4)
    limit = {"linear": 1.5, "footsteps": 2.5}  # kg: survives payloads below, at every phase and seed
    records = {}
    for item in planned:
        payload = item.spec.masses[0].mass if item.spec.masses else 0.0
        records[item.key] = _record(item, payload > limit[item.variant], 0.05 + 0.01 * item.seed)
    run = SweepRunInfo("walk", 4, "local", 1, 0.0, 0, len(records), "solo-gym sweep ...")
    report = write_sweep_report(tmp_path, grids, planned, records, variants, run).read_text()
    for png in ("grid_survival.png", "grid_tracking.png", "grid_diff_survival.png", "grid_diff_tracking.png"):
        assert (tmp_path / png).stat().st_size > 5_000 and f"]({png})" in report
    # payload breaks between 1 and 2 kg for linear, 2 and 3 for footsteps, in both phase slices.
    # Every seed agrees, so the interval is the grid's resolution around the crossing.
    assert "| payload (kg) | push_phase=0 | 1.5 [1, 2] | 2.5 [2, 3] |" in report
    assert "| payload (kg) | push_phase=4 | 1.5 [1, 2] | 2.5 [2, 3] |" in report
    assert "farthest (ties count for each) — linear in 0, footsteps in 2 of 2" in report
    assert "linear 16/32" in report and "footsteps 24/32" in report
    assert "| payload=2,push_phase=0 | 0/4 [0.00, 0.49] | 4/4 [0.51, 1.00] |" in report


def test_compare_takes_the_backend_options(tmp_path, capsys, monkeypatch):
    import solo_gym.campaign.run as run

    monkeypatch.setattr(run, "run_job", lambda payload: pytest.fail("an episode ran"))
    with pytest.raises(SystemExit) as exit_:
        main(["compare", "--scenario", "straight", "--out", str(tmp_path), "--address", "ray://head:10001"])
    assert exit_.value.code == 2 and "needs --backend ray" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_:
        main(["compare", "--scenario", "straight", "--out", str(tmp_path), "--backend", "dask"])
    assert exit_.value.code == 2 and "invalid choice: 'dask'" in capsys.readouterr().err


# --- names and sizes that must not reach the file system or memory --------------------------------
@pytest.mark.parametrize("name", ["../../evil", "/tmp/x", "a/b", "..", ".", "x*y", "", "grid 2"])
def test_grid_names_must_be_plain_names(tmp_path, name):
    path = tmp_path / "grids.toml"
    path.write_text(f'[grid."{name}"]\npayload = [0, 1]\n')
    with pytest.raises(ValueError, match=r"a grid name must be a plain name .*got " + re.escape(repr(name))):
        load_grid_file(path)


def test_the_cli_refuses_a_grid_name_that_leaves_out_before_any_episode(tmp_path, capsys, monkeypatch):
    import solo_gym.campaign.run as run

    monkeypatch.setattr(run, "run_job", lambda payload: pytest.fail("an episode ran"))
    (tmp_path / "grids.toml").write_text('[grid."../../evil"]\npayload = [0, 1]\n[grid.ok-1.5_x]\npayload = [2]\n')
    out = tmp_path / "a" / "b" / "out"
    args = ["sweep", "--variants", "linear", "--seeds", "1", "--out", str(out), "--grid", str(tmp_path / "grids.toml")]
    with pytest.raises(SystemExit) as exit_:
        main(args)
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "a grid name must be a plain name" in err and "'../../evil'" in err and "Traceback" not in err
    assert not list(tmp_path.rglob("*.png"))


def test_plots_are_written_only_inside_the_output_folder(tmp_path):
    """Defence in depth: a grid that reaches the report with a path for a name writes nothing outside."""
    from solo_gym.sweep.grid import Grid

    out = tmp_path / "out"
    out.mkdir()
    grids = [Grid("../escaped", (("payload", (0.0, 1.0)),))]
    with pytest.raises(ValueError, match="a grid name must be a plain name"):
        plan_sweep(grids, ["linear"], seeds=1)
    planned = plan_sweep(build_grids(["payload=0,1"]), ["linear"], seeds=1)
    records = {item.key: _record(item, False, 0.1) for item in planned}
    run = SweepRunInfo("walk", 1, "local", 1, 0.0, 0, len(records), "solo-gym sweep ...")
    with pytest.raises(ValueError, match="a plot's file name must be a plain name in the output folder"):
        write_sweep_report(out, grids, planned, records, ["linear"], run)
    assert not list(tmp_path.rglob("*.png"))


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ({"start": 0, "stop": 1, "num": 1e9}, "num = 1e+09 values; at most 10000"),
        ({"start": 0, "stop": 1, "num": 10_001}, "num = 10001 values; at most 10000"),
        ({"start": 0, "stop": 1, "num": float("inf")}, "num must be a whole number >= 1, got inf"),
        ({"start": 0, "stop": 1, "num": float("nan")}, "num must be a whole number >= 1, got nan"),
        ("0:1e308:1e-308", "has infinitely many values; at most 10000"),
        ("0:1e20:1", "has about 1e+20 values; at most 10000"),
        ("0:10000:0.5", "has 20001 values; at most 10000"),
        ("-1e308:1e308:1e307", "finite bounds (their difference too)"),
        ({"start": -1e308, "stop": 1e308, "num": 3}, "finite bounds (their difference too)"),
    ],
)
def test_huge_or_overflowing_ranges_are_refused_before_any_value_is_made(spec, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        parse_values("payload", spec)


def test_the_cli_refuses_a_huge_num_range_with_exit_2(tmp_path, capsys):
    (tmp_path / "grid.toml").write_text("payload = {start = 0, stop = 1, num = 1e9}\n")
    base = ["sweep", "--variants", "linear", "--seeds", "1", "--out", str(tmp_path / "out")]
    with pytest.raises(SystemExit) as exit_:
        main([*base, "--grid", str(tmp_path / "grid.toml")])
    assert exit_.value.code == 2 and "at most 10000" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_:
        main([*base, "--param", "payload=0:1e308:1e-308"])
    assert exit_.value.code == 2 and "infinitely many values" in capsys.readouterr().err
