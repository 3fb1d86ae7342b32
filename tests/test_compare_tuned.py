"""``solo-gym compare --tuned``: a variant with changed stack settings as a row of its own."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest

from solo_gym.cli import main
from solo_gym.compare import load_records, plan_episodes, run_compare, tuned_row
from solo_gym.compare.plan import TUNABLE
from solo_gym.episodes import OPTIONAL_FIELDS, scenario_cases
from solo_gym.rollout import run_episode

DURATION = 1.5  # seconds: enough steps for the Raibert gain of eq. 11 to move the footholds


def test_tunable_settings_are_optional_spec_fields():
    assert set(TUNABLE) <= set(OPTIONAL_FIELDS)  # left out of a spec's key when unset


def test_a_tuned_row_runs_its_variant_with_the_changed_settings_and_is_reported(tmp_path):
    row = tuned_row("linear@k_feedback=0.16")
    assert (row.label, row.base, row.overrides) == ("linear@k_feedback=0.16", "linear", (("k_feedback", 0.16),))
    planned = plan_episodes(["push"], ["linear"], 1, push_forces=[25.0], tuned=[row])
    tuned = [p for p in planned if p.variant == row.label]
    assert len(tuned) == 8 and all(p.spec.k_feedback == 0.16 and p.base_variant == "linear" for p in tuned)

    run_compare(tmp_path, ["straight"], ["linear"], seeds=1, duration=DURATION, progress=False, tuned=[row])
    records = {r["variant"]: r for r in load_records(tmp_path).values()}
    assert set(records) == {"linear", row.label}
    spec = scenario_cases("straight", 0, duration=DURATION)[0].spec
    alone = run_episode(replace(spec, k_feedback=0.16), "linear", timing=False)
    assert records[row.label]["metrics"] == json.loads(json.dumps(alone.metrics))
    assert records[row.label]["metrics"]["rmse_vx"] != records["linear"]["metrics"]["rmse_vx"]
    report = (tmp_path / "report.md").read_text()
    assert "- linear@k_feedback=0.16: the linear stack with k_feedback = 0.16 s" in report
    assert "| linear@k_feedback=0.16 |" in report and "linear@k_feedback=0.16 − linear" in report


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("linear", "expected VARIANT@NAME=VALUE"),
        ("walker@k_feedback=0.1", "VARIANT one of linear, nonlinear, footsteps"),
        ("linear@kp=3", "unknown setting 'kp'"),
        ("linear@k_feedback=fast", "k_feedback must be a number"),
        ("linear@latency=-0.01", "MPC solve latency"),
    ],
)
def test_bad_tuned_rows_are_refused_before_any_episode(tmp_path, capsys, no_episodes, text, message):
    with pytest.raises(SystemExit) as exit_:
        main(["compare", "--scenario", "straight", "--seeds", "1", "--out", str(tmp_path), "--tuned", text])
    assert exit_.value.code == 2
    assert message in capsys.readouterr().err
