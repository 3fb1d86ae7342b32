"""The comparison end to end: report, plots, JSONL results, resume, workers, failing episodes, checks."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import controllers.mpc
from solo_gym.compare import (
    ERRORS_FILE,
    RESULTS_FILE,
    check_output_dir,
    check_variant_available,
    load_records,
    parse_names,
    plan_episodes,
    run_compare,
    stats,
)
from solo_gym.episodes import SCENARIO_NAMES

DURATION = 1.0  # seconds per episode: enough to walk a few steps
SCENARIOS = ["straight", "compensation"]


def results_lines(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / RESULTS_FILE).read_text().splitlines() if line.strip()]


@pytest.fixture(scope="module")
def one_worker(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("one_worker")
    outcome = run_compare(out, SCENARIOS, ["linear"], seeds=2, workers=1, duration=DURATION, progress=False)
    # straight seed k and compensation "on" seed k are the same episode: run once, used twice.
    assert (outcome.n_planned, outcome.n_run, outcome.n_skipped, outcome.n_errors) == (4, 4, 0, 0)
    return out


def test_compare_writes_report_plots_and_results(one_worker):
    out = one_worker
    lines = results_lines(out)
    assert len(lines) == 4
    assert {(r["spec"]["seed"], r["spec"]["compensation"]) for r in lines} == {
        (0, True),
        (1, True),
        (0, False),
        (1, False),
    }
    for record in lines:
        assert record["variant"] == "linear" and record["metrics"]["duration"] == pytest.approx(DURATION)
        if record["spec"]["seed"] == 0:  # the plotted seed keeps its time series
            assert (out / record["series"]).exists()
        else:
            assert record["series"] is None
        assert record["timing_metrics"]["mpc_solve_median_ms"] > 0
    report = (out / "report.md").read_text()
    for text in ("## Reading", "## straight", "## compensation", "### compensation off", "RMSE vx", "± "):
        assert text in report, text
    for png in ("velocity_straight.png", "trajectories.png", "compensation.png", "solve_times.png"):
        assert (out / png).stat().st_size > 10_000, png
        assert f"]({png})" in report


def test_the_report_states_a_shorter_duration_and_a_hold_the_episodes_never_reached(one_worker):
    report = (one_worker / "report.md").read_text()
    assert ", 11 s." not in report  # the scenario's own length, not these episodes'
    assert "and back to rest; episodes of 1 s here (`--duration`; the scenario's own: 11 s)." in report
    absent = "The 0.8 m/s hold (t = 4–6 s) is absent from these episodes: they end at 1 s, before it starts"
    assert report.count(absent) == 2  # straight and compensation


def test_a_hold_is_shaded_and_reported_only_as_far_as_the_episodes_reach():
    from solo_gym.compare.plots import reached_window
    from solo_gym.compare.report import _hold_lines

    def ending_at(t_end: float) -> dict:
        return {"time": np.linspace(0.0, t_end, 11)}

    assert reached_window((4.0, 6.0), [ending_at(3.0)]) is None
    assert reached_window((4.0, 6.0), [ending_at(3.0), ending_at(5.0)]) == (4.0, 5.0)
    assert reached_window((4.0, 6.0), [ending_at(11.0)]) == (4.0, 6.0)
    assert reached_window(None, [ending_at(11.0)]) is None
    cut = _hold_lines(plan_episodes(["straight"], ["linear"], 1, 5.0), "straight")
    assert cut[0].startswith("The 0.8 m/s hold (t = 4–6 s) is cut short: these episodes end at 5 s")
    assert _hold_lines(plan_episodes(["straight"], ["linear"], 1, None), "straight") == []
    assert _hold_lines(plan_episodes(["s-turn"], ["linear"], 1, 3.0), "s-turn") == []  # no hold to miss


def test_a_rerun_skips_finished_episodes_and_resumes_an_interrupted_run(one_worker, tmp_path):
    again = run_compare(one_worker, SCENARIOS, ["linear"], seeds=2, workers=1, duration=DURATION, progress=False)
    assert (again.n_run, again.n_skipped) == (0, 4)
    assert len(results_lines(one_worker)) == 4

    # An interrupted run: two finished lines, the third torn in the middle of its write.
    text = (one_worker / RESULTS_FILE).read_text().splitlines()
    out = tmp_path / "resumed"
    out.mkdir()
    (out / RESULTS_FILE).write_text(text[0] + "\n" + text[1] + "\n" + text[2][: len(text[2]) // 2])
    resumed = run_compare(out, SCENARIOS, ["linear"], seeds=2, workers=1, duration=DURATION, progress=False)
    assert (resumed.n_run, resumed.n_skipped) == (2, 2)
    assert len(load_records(out)) == 4
    # The resumed episodes give the numbers of the uninterrupted run.
    first = {k: r["metrics"] for k, r in load_records(one_worker).items()}
    assert {k: r["metrics"] for k, r in load_records(out).items()} == first


def test_two_workers_give_the_numbers_of_one(one_worker, tmp_path):
    outcome = run_compare(tmp_path, SCENARIOS, ["linear"], seeds=2, workers=2, duration=DURATION, progress=False)
    assert outcome.n_run == 4
    one = {k: r["metrics"] for k, r in load_records(one_worker).items()}
    two = {k: r["metrics"] for k, r in load_records(tmp_path).items()}
    assert one == two


def test_an_episode_that_raises_is_recorded_and_retried(tmp_path, monkeypatch):
    import solo_gym.rollout

    def boom(*args, **kwargs):
        raise RuntimeError("solver exploded")

    monkeypatch.setattr(solo_gym.rollout, "run_episode", boom)
    outcome = run_compare(tmp_path, ["straight"], ["linear"], seeds=1, duration=DURATION, progress=False)
    assert (outcome.n_run, outcome.n_errors) == (0, 1)
    assert "solver exploded" in (tmp_path / ERRORS_FILE).read_text()
    assert "solver exploded" in (tmp_path / "report.md").read_text()
    assert load_records(tmp_path) == {}


# --- planning and validation (no simulation) -------------------------------------------------
def test_names_seeds_and_output_are_checked():
    assert parse_names("all", SCENARIO_NAMES, "scenario", allow_all=True) == list(SCENARIO_NAMES)
    assert parse_names("linear, footsteps,linear", ("linear", "nonlinear", "footsteps"), "variant") == [
        "linear",
        "footsteps",
    ]
    with pytest.raises(ValueError, match=r"unknown variant 'mpc'; valid: linear, nonlinear"):
        parse_names("linear,mpc", ("linear", "nonlinear"), "variant")
    with pytest.raises(ValueError, match="no scenario given"):
        parse_names(" , ", SCENARIO_NAMES, "scenario")
    with pytest.raises(ValueError, match="seeds must be an integer >= 1, got 0"):
        plan_episodes(["straight"], ["linear"], seeds=0)
    planned = plan_episodes(["push", "straight"], ["linear", "footsteps"], seeds=2, push_forces=[30.0])
    assert len(planned) == (8 + 1) * 2 * 2
    assert len({p.key for p in planned}) == len(planned)


def test_output_dir_must_be_writable(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    with pytest.raises(ValueError, match="writable directory.*a-file/out"):
        check_output_dir(blocker / "out")
    assert check_output_dir(tmp_path / "new" / "dir").is_dir()


def test_an_unavailable_variant_is_named_with_its_error(monkeypatch):
    assert check_variant_available("linear") is None
    monkeypatch.setitem(controllers.mpc.VARIANTS, "footsteps", ("controllers.mpc.no_such_module", "FootstepsMPC"))
    message = check_variant_available("footsteps")
    assert "'footsteps' cannot be imported" in message and "no_such_module" in message
    assert "unknown MPC variant 'pid'" in check_variant_available("pid")


# --- whole scenarios (slow) --------------------------------------------------------------------
@pytest.mark.slow
def test_push_grid_through_the_comparison(tmp_path):
    outcome = run_compare(tmp_path, ["push"], ["linear"], seeds=1, workers=2, push_forces=[20.0, 40.0], progress=False)
    assert (outcome.n_run, outcome.n_errors) == (16, 0)
    records = load_records(tmp_path)
    survived = {
        (r["spec"]["pushes"][0]["force"], r["spec"]["pushes"][0]["phase"]): r["metrics"]["push_survived"]
        for r in records.values()
    }
    # A 20 N push (0.8 m/s of impulse) is survived at every phase, a 40 N one at none.
    assert all(survived[(20.0, p)] for p in range(8)) and not any(survived[(40.0, p)] for p in range(8))
    planned = plan_episodes(["push"], ["linear"], seeds=1, push_forces=[20.0, 40.0])
    grid = stats.push_grid(stats.group_cells(planned), records, "linear")
    assert (grid.forces_all_survived, grid.forces_none_survived, grid.n_total) == ([20.0], [40.0], 16)
    assert "linear survives 8/16 pushes (50 %)" in (tmp_path / "report.md").read_text()
    assert (tmp_path / "push_survival.png").exists()


@pytest.mark.slow
def test_compensation_ablation_is_reported_as_its_episodes_measured(tmp_path):
    # The closed-loop claim itself (eq. 9, Fig. 4) is tested once, in tests/test_stack.py; here the
    # comparison must report the ratio its own two episodes give.
    run_compare(tmp_path, ["compensation"], ["linear"], seeds=1, progress=False)
    records = load_records(tmp_path)
    cells = stats.group_cells(plan_episodes(["compensation"], ["linear"], seeds=1))
    (effect,) = stats.compensation_effects(cells, records, ["linear"])
    assert effect.falls_off == 0 and not any(r["metrics"]["fell"] for r in records.values())
    by_switch = {r["spec"]["compensation"]: r["metrics"]["osc_vx_hold"] for r in records.values()}
    assert effect.ratios["osc_vx_hold"] == pytest.approx(by_switch[False] / by_switch[True], rel=1e-12)
    assert f"×{effect.ratios['osc_vx_hold']:.2f}" in (tmp_path / "report.md").read_text()
