"""``solo-gym compare --policy``: a learned footstep policy as a row of the comparison, and bad policies refused."""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
from cli_support import run_cli  # tests/cli_support.py

from agents.policy import ACTOR_NAME, META_NAME, POLICY_FILE, read_meta
from solo_gym.compare import load_records, policy_rows, run_compare
from solo_gym.episodes import scenario_cases
from solo_gym.rollout import run_episode

BC_FOOTSTEPS = Path(__file__).resolve().parents[1] / "agents" / "policies" / "bc_footsteps"
DURATION = 1.0  # seconds per episode: a few steps, enough for the policy to move footholds


def test_a_policy_row_runs_the_planned_episodes_on_its_base_variant_and_is_reported(tmp_path):
    rows = policy_rows([str(BC_FOOTSTEPS)])
    assert [(r.label, r.base, r.kind) for r in rows] == [("linear+bc_footsteps", "linear", "bc")]
    ppo = policy_rows([str(BC_FOOTSTEPS.parent / "ppo_linear")])[0]  # a correction of a policy says so
    assert ppo.kind == "ppo, a correction of a dagger policy"
    run_compare(tmp_path, ["straight"], ["linear"], seeds=1, duration=DURATION, progress=False, policies=rows)

    records = {r["variant"]: r for r in load_records(tmp_path).values()}
    assert set(records) == {"linear", "linear+bc_footsteps"}
    row = records["linear+bc_footsteps"]
    assert row["key"] != records["linear"]["key"] and row["policy"] == str(BC_FOOTSTEPS)
    assert row["spec"] == records["linear"]["spec"]  # the same planned episode
    spec = scenario_cases("straight", 0, duration=DURATION)[0].spec
    alone = run_episode(spec, "linear", policy=str(BC_FOOTSTEPS), timing=False)
    assert row["metrics"] == json.loads(json.dumps(alone.metrics))
    assert row["metrics"] != records["linear"]["metrics"]  # the residuals change the episode

    report = (tmp_path / "report.md").read_text()
    assert "policy `" in report and "(bc) on the linear stack; paired against its base variant linear" in report
    assert "| linear+bc_footsteps |" in report  # its own row in the tables
    assert "linear+bc_footsteps − linear" in report  # paired against its base


def _write_policy(path: Path, obs_dim: int) -> None:
    """Write a policy file like bc_footsteps' (its actor and meta) but for ``obs_dim`` observation values."""
    meta = read_meta(BC_FOOTSTEPS)
    rng = np.random.default_rng(0)
    hidden = 16
    layers = [(rng.normal(size=(hidden, obs_dim)), np.zeros(hidden)), (rng.normal(size=(8, hidden)), np.zeros(8))]
    meta |= {"obs_dim": obs_dim, "obs_mean": [0.0] * obs_dim, "obs_var": [1.0] * obs_dim}
    buffer = io.BytesIO()
    np.savez(
        buffer, **{f"w{i}": w for i, (w, _) in enumerate(layers)}, **{f"b{i}": b for i, (_, b) in enumerate(layers)}
    )
    path.mkdir(parents=True)
    with zipfile.ZipFile(path / POLICY_FILE, "w") as archive:
        archive.writestr(META_NAME, json.dumps(meta))
        archive.writestr(ACTOR_NAME, buffer.getvalue())


@pytest.mark.parametrize(
    ("policy", "message"),
    [
        ("{tmp}/missing", "--policy '{tmp}/missing': no policy at '{tmp}/missing/policy.zip'"),
        ("{tmp}/small", "expects 10 observation values; the env's footstep observation has"),
        (f"{BC_FOOTSTEPS},{BC_FOOTSTEPS}", "two policies have the row label 'linear+bc_footsteps'"),
    ],
)
def test_a_bad_policy_exits_2_before_any_episode(capsys, tmp_path, no_episodes, policy, message):
    _write_policy(tmp_path / "small", obs_dim=10)
    (tmp_path / "missing").mkdir()
    out = tmp_path / "out"
    argv = ["compare", "--scenario", "straight", "--variants", "linear", "--seeds", "1", "--out", str(out)]
    code, _, err = run_cli(capsys, *argv, "--policy", policy.format(tmp=tmp_path))
    assert code == 2
    assert message.format(tmp=tmp_path) in err, err
    assert not (out / "results.jsonl").exists()
