"""Any row in Rerun: ``run --tuned/--policy``, the residual drawn, ``compare --record`` (real MuJoCo and rerun)."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from cli_support import run_cli  # tests/cli_support.py
from test_recorder import Recording  # tests/test_recorder.py: an .rrd read back with rerun's RrdReader

import solo_gym
import solo_gym.compare
import solo_gym.episodes
from solo_gym import recorder
from solo_gym.compare import load_records, parse_record_cases, plan_episodes, record_cases, run_compare, tuned_row
from solo_gym.compare.store import RESULTS_FILE

rr = pytest.importorskip("rerun", reason="rerun-sdk not installed (pip install 'solo-gym[viz]')")
from rerun.chunk import RrdReader  # noqa: E402

POLICIES = Path(__file__).resolve().parents[1] / "agents" / "policies"
BC_FOOTSTEPS = POLICIES / "bc_footsteps"  # trained on linear
PUSH = "push/30N-phase3"


def _landings(rec: Recording) -> list[tuple[int, int, np.ndarray]]:
    """Return (row, foot, ground point) of each new touchdown in the recording."""
    found, last = [], {}
    for i, row in enumerate(rec.rows["/world/footholds/touchdown"]):
        for point, foot in zip(row.get("Points3D:positions") or [], row.get("Points3D:class_ids") or [], strict=True):
            point = np.array(point)
            if foot not in last or not np.array_equal(last[foot], point):
                last[foot] = point
                found.append((i, foot, point))
    return found


def test_the_residual_is_drawn_from_the_heuristic_and_the_feet_land_at_its_tip(tmp_path):
    """A constant residual of 5 cm forward: the arrows say so, and the measured touchdowns follow them."""
    path = tmp_path / "residual.rrd"
    env = recorder.RerunRecorder(
        gym.make(solo_gym.ENV_ID, controller="linear", command="straight", episode_duration=2.0), path=str(path)
    )
    env.reset(seed=0)
    action = np.tile([1.0, 0.0], 4)  # +1 x per foot = +footstep_scale (5 cm) forward, base frame
    truncated = terminated = False
    while not (terminated or truncated):
        _, _, terminated, truncated, _ = env.step(action)
    env.close()
    rec = Recording(path)

    # The reset row has none (no step yet): empty there.
    base = np.array([r for r in rec.column("world/footholds/heuristic_base", "Points3D:positions") if r])
    arrows = np.array([r for r in rec.column("world/footholds/residual", "Arrows3D:vectors") if r])
    targets = np.array(rec.column("world/footholds/heuristic", "Points3D:positions"))[1:]  # the reset row has no step
    planned = np.array(rec.column("plots/contacts/planned", "Scalars:scalars"))[1:]
    assert base.shape == arrows.shape == targets.shape and base.shape[1:] == (4, 3)
    # The arrows are the residual turned into the world: 5 cm, forward on a straight walk.
    np.testing.assert_allclose(np.linalg.norm(arrows, axis=2), 0.05, atol=1e-9)
    assert (arrows[..., 0] > 0.045).all()
    # For the swinging feet, heuristic + arrow is the stack's own target (heuristic + residual), within
    # a few mm: the stack recomputes it at the step's first tick, from an estimate one tick newer.
    swing = planned - np.floor(planned) < 0.5
    assert swing.any()
    tips = (base + arrows)[swing][:, :2]
    np.testing.assert_allclose(tips, targets[swing][:, :2], atol=6e-3)

    landings = _landings(rec)
    assert len(landings) >= 8  # a trot of 2 s: every foot lands several times
    to_tip, to_tail = [], []
    for row, foot, point in landings:
        assert abs(point[2]) < 5e-3  # on the floor
        step = row - 1  # the step before the landing (row 0: the reset)
        to_tip.append(np.linalg.norm(point[:2] - (base[step, foot] + arrows[step, foot])[:2]))
        to_tail.append(np.linalg.norm(point[:2] - base[step, foot, :2]))
    assert np.median(to_tip) < 0.025 < np.median(to_tail)


def test_run_records_a_policy_row_with_its_residual(tmp_path, capsys):
    path = tmp_path / "policy.rrd"
    code, out, err = run_cli(
        capsys,
        *("run", "--controller", "linear", "--policy", str(BC_FOOTSTEPS), "--scenario", "straight"),
        *("--duration", "1", "--rrd", str(path), "--no-timing"),
    )
    assert code == 0, err
    assert "with linear+bc_footsteps" in out and f"recording: {path}" in out
    rec = Recording(path)
    arrows = np.array([r for r in rec.column("world/footholds/residual", "Arrows3D:vectors") if r])
    assert np.abs(arrows).max() > 1e-3  # the policy moves the footholds
    assert np.abs(arrows).max() <= 0.05 * np.sqrt(2) + 1e-9  # within the action's bound (footstep_scale)


def test_run_takes_a_tuned_row(tmp_path, capsys):
    path = tmp_path / "tuned.rrd"
    code, out, err = run_cli(
        capsys,
        *("run", "--controller", "linear", "--tuned", "linear@k_feedback=0.16", "--scenario", "straight"),
        *("--duration", "0.5", "--rrd", str(path), "--no-timing"),
    )
    assert code == 0, err
    assert "with linear@k_feedback=0.16" in out
    arrows = np.array([r for r in Recording(path).column("world/footholds/residual", "Arrows3D:vectors") if r])
    assert arrows.size and not arrows.any()  # no policy: no residual


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("--controller", "nonlinear", "--policy", str(BC_FOOTSTEPS)), "trained on 'linear'"),
        (("--controller", "linear", "--policy", "/no/such/policy"), "--policy"),
        (("--controller", "linear", "--tuned", "footsteps@latency=0.01"), "tunes 'footsteps'"),
        (("--controller", "linear", "--tuned", "linear@gain=2"), "unknown setting"),
        (("--controller", "linear", "--tuned", "linear@latency=0.01", "--policy", str(BC_FOOTSTEPS)), "give one"),
        (("--controller", "linear", "--case", "30N-phase9"), "push case"),
        (("--controller", "linear", "--rrd", "/proc/no/run.rrd"), "--rrd"),
    ],
)
def test_run_refuses_bad_rows_before_any_episode(capsys, no_episodes, args, message):
    code, out, err = run_cli(capsys, "run", "--scenario", "push", *args)
    assert code == 2
    assert message in err
    assert "cases; running the first" not in out  # refused before it says what it would run


@pytest.fixture(scope="module")
def paired(tmp_path_factory):
    """A push comparison of linear and a tuned linear at 30 N, one seed, recorded at phase 3."""
    out = tmp_path_factory.mktemp("paired")
    tuned = [tuned_row("linear@k_feedback=0.16")]
    run_compare(out, ["push"], ["linear"], 1, push_forces=[30.0], progress=False, tuned=tuned, timing=False)
    planned = plan_episodes(["push"], ["linear"], 1, push_forces=[30.0], tuned=tuned)
    before = (out / RESULTS_FILE).read_bytes()
    outcome = record_cases(out, planned, parse_record_cases(PUSH, planned), progress=False)
    return out, planned, before, outcome


def test_compare_record_puts_every_row_of_a_case_on_one_timeline(paired):
    out, _, before, outcome = paired
    path = out / "recordings" / "push" / "30N-phase3_seed0.rrd"
    assert outcome.recordings == [path]
    assert outcome.mismatched == [] and outcome.unchecked == []  # the re-run rows equal the stored ones
    assert (out / RESULTS_FILE).read_bytes() == before  # left untouched
    rec = Recording(path)
    roots = {e.split("/")[1] for e in rec.entities if not e.startswith("/__")} - {recorder.REFERENCE_ROOT}
    assert roots == {"linear", "linear_k_feedback_0.16"}
    for root in roots:
        assert f"/{root}/world/robot/base_link" in rec.entities
        assert f"/{root}/world/footholds/touchdown" in rec.entities
    # One timeline from t = 0: the rows' steps are at the same simulated times.
    t_plain, t_tuned = rec.times("linear/plots/velocity/vx"), rec.times("linear_k_feedback_0.16/plots/velocity/vx")
    assert t_plain[0] == t_tuned[0] == 0.0
    n = min(len(t_plain), len(t_tuned))
    np.testing.assert_array_equal(t_plain[:n], t_tuned[:n])
    names = rec.static[("/linear_k_feedback_0.16/plots/base_height", "SeriesLines:names")][0]
    assert names == ["linear@k_feedback=0.16 base height"]

    # The rows share one reference: one series (one legend entry) spanning the longest row, each row's
    # plots its measured series alone.
    for root in roots:
        assert np.array(rec.column(f"{root}/plots/velocity/vx", "Scalars:scalars")).shape[1] == 1
    assert rec.static[("/reference/plots/velocity/vx", "SeriesLines:names")][0] == ["vx reference"]
    assert rec.static[("/reference/plots/base_height", "SeriesLines:names")][0] == ["reference height"]
    t_ref = rec.times("reference/plots/velocity/vx")
    np.testing.assert_array_equal(t_ref, t_plain if len(t_plain) >= len(t_tuned) else t_tuned)  # no time twice
    reference = np.array(rec.column("reference/plots/velocity/vx", "Scalars:scalars"))[:, 0]
    assert reference.max() > 0.1  # the push case's walk command (m/s)

    # The blueprint: a 3D view per row (named by its label) and the two shared plots.
    reader = RrdReader(path)
    store = reader.store(store=reader.blueprints()[0])
    views = []
    for chunk in store.stream().to_chunks():
        batch = chunk.to_record_batch()
        if "ViewBlueprint:display_name" in batch.schema.names:
            views += [v[0] for v in batch.column("ViewBlueprint:display_name").to_pylist() if v]
    assert set(views) == {
        "linear",
        "linear@k_feedback=0.16",
        "vx (m/s): measured vs reference",
        "base height (m) vs reference",
    }


def test_compare_record_says_when_a_recorded_row_differs_from_the_stored_one(paired, tmp_path):
    out, planned, _, _ = paired
    for name in (RESULTS_FILE,):
        lines = (out / name).read_text().splitlines()
    changed = []
    for line in lines:
        record = json.loads(line)
        if record["case"] == "30N-phase3" and record["variant"] == "linear":
            record["metrics"]["rmse_vx"] += 1.0
        changed.append(json.dumps(record, sort_keys=True))
    (tmp_path / RESULTS_FILE).write_text("\n".join(changed) + "\n")
    outcome = record_cases(tmp_path, planned, [("push", "30N-phase3")], progress=False)
    assert outcome.mismatched == ["push/30N-phase3 seed 0 linear"]
    assert load_records(tmp_path)  # still readable, untouched


def test_compare_record_refuses_an_unknown_case_before_any_episode(capsys, no_episodes, tmp_path):
    out = tmp_path / "cmp"
    args = ("compare", "--scenario", "push", "--push-forces", "30", "--variants", "linear", "--seeds", "1")
    code, _, err = run_cli(capsys, *args, "--out", str(out), "--record", "push/31N-phase3")
    assert code == 2 and "runs no case 'push/31N-phase3'" in err and "push/30N-phase3" in err
    code, _, err = run_cli(capsys, *args, "--out", str(out), "--record", "straight")
    assert code == 2 and "runs no case 'straight'" in err
    assert not (out / RESULTS_FILE).exists()


def test_train_records_the_held_out_episode_every_n_steps_and_keeps_the_newest(tmp_path, capsys):
    pytest.importorskip("stable_baselines3", reason="the rl extra is not installed")
    from agents.ppo import recording_spec, recordings

    out = tmp_path / "train"
    code, _, err = run_cli(
        capsys,
        *("train", "--controller", "linear", "--out", str(out), "--timesteps", "96", "--n-steps", "32"),
        *("--eval-every", "0", "--no-progress", "--record-every", "32", "--record-keep", "2"),
    )
    assert code == 0, err
    kept = recordings(str(out))
    assert [steps for steps, _ in kept] == [64, 96]  # step 32's was the oldest of three: removed
    assert sorted(p.name for p in (out / "recordings").iterdir()) == ["step_64.rrd", "step_96.rrd"]
    for _, path in kept:
        recorder.check_recording(path)
        rec = Recording(Path(path))
        # The held-out push episode, played by the policy of that step (its residuals drawn) to its
        # end or to a fall (a policy of 64 steps may well fall).
        times = rec.times("plots/velocity/vx")
        assert times[0] == 0.0 and 0.5 < times[-1] <= recording_spec().duration + 1e-9
        assert "/world/footholds/residual" in rec.entities


def test_train_refuses_a_bad_record_keep(tmp_path, capsys):
    code, _, err = run_cli(
        capsys,
        *("train", "--controller", "linear", "--out", str(tmp_path / "t"), "--timesteps", "32"),
        *("--record-every", "32", "--record-keep", "0"),
    )
    assert code == 2 and "--record-keep" in err
    assert not (tmp_path / "t").exists()


def test_compare_record_from_the_command_line(tmp_path, capsys):
    out = tmp_path / "cmp"
    code, stdout, err = run_cli(
        capsys,
        *("compare", "--scenario", "push", "--push-forces", "30", "--variants", "linear", "--seeds", "1"),
        *("--policy", str(BC_FOOTSTEPS), "--out", str(out), "--record", PUSH),
    )
    assert code == 0, err
    path = out / "recordings" / "push" / "30N-phase3_seed0.rrd"
    assert f"recording: {path}" in stdout
    recorder.check_recording(path)
    roots = {e.split("/")[1] for e in Recording(path).entities if not e.startswith("/__")}
    assert roots == {"linear", "linear_bc_footsteps", recorder.REFERENCE_ROOT}
