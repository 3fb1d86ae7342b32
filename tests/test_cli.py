"""The solo-gym command line: bad input stops before any episode runs; run and compare work."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import controllers.mpc
import solo_gym.compare
import solo_gym.episodes
from solo_gym.cli import main


@pytest.fixture
def no_episodes(monkeypatch):
    """Fail the test if an episode or a comparison starts."""

    def forbidden(*args, **kwargs):
        raise AssertionError("an episode ran despite the bad input")

    monkeypatch.setattr(solo_gym.episodes, "run_episode", forbidden)
    monkeypatch.setattr(solo_gym.compare, "run_episode", forbidden)
    monkeypatch.setattr(solo_gym.compare, "run_compare", forbidden)


def run_cli(capsys, *argv: str) -> tuple[int, str, str]:
    try:
        code = main(list(argv))
    except SystemExit as exit_:  # argparse errors
        code = exit_.code
    captured = capsys.readouterr()
    return code, captured.out, captured.err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["compare", "--scenario", "stairs", "--out", "{tmp}"], "unknown scenario 'stairs'; valid: straight, s-turn"),
        (
            ["compare", "--scenario", "straight", "--variants", "linear,mpc", "--out", "{tmp}"],
            "unknown variant 'mpc'; valid: linear, nonlinear, footsteps",
        ),
        (
            ["compare", "--scenario", "all", "--seeds", "0", "--out", "{tmp}"],
            "--seeds: expected an integer >= 1, got '0'",
        ),
        (["compare", "--scenario", "all", "--seeds", "two", "--out", "{tmp}"], "expected an integer >= 1, got 'two'"),
        (["compare", "--scenario", "all", "--workers", "0", "--out", "{tmp}"], "--workers: expected an integer >= 1"),
        (["compare", "--scenario", "all", "--duration", "0", "--out", "{tmp}"], "expected a duration in seconds > 0"),
        (["compare", "--scenario", "push", "--push-forces", "20,x", "--out", "{tmp}"], "comma-separated forces"),
        (["compare", "--scenario", "all", "--out", "{file}/sub"], "--out must be a writable directory"),
        (["compare", "--scenario", "all"], "the following arguments are required: --out"),
        (["run", "--controller", "mpc", "--scenario", "straight"], "unknown controller 'mpc'; valid: linear"),
        (["run", "--controller", "linear", "--scenario", "stairs"], "unknown scenario 'stairs'"),
        (
            ["run", "--controller", "linear", "--scenario", "push", "--case", "hard"],
            "a push case is <force>N-phase<0-7>",
        ),
        (["run", "--controller", "linear", "--scenario", "compensation", "--case", "half"], "valid: on, off"),
        (["view", "{tmp}/missing.rrd"], "expected an existing .rrd file"),
        (["fly"], "invalid choice: 'fly'"),
    ],
)
def test_bad_input_exits_2_with_a_clear_message(capsys, tmp_path, no_episodes, argv, message):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    argv = [a.format(tmp=tmp_path / "out", file=blocker) for a in argv]
    code, out, err = run_cli(capsys, *argv)
    assert code == 2
    assert message in err, err
    assert not (tmp_path / "out" / "results.jsonl").exists()


def test_an_unavailable_variant_stops_compare_with_its_error(capsys, tmp_path, no_episodes, monkeypatch):
    monkeypatch.setitem(controllers.mpc.VARIANTS, "footsteps", ("controllers.mpc.missing_module", "FootstepsMPC"))
    code, _, err = run_cli(
        capsys, "compare", "--scenario", "straight", "--variants", "linear,footsteps", "--out", str(tmp_path)
    )
    assert code == 1
    assert "variant 'footsteps' cannot be imported" in err and "missing_module" in err
    assert "--variants linear" in err


def test_run_prints_the_metrics(capsys):
    code, out, _ = run_cli(capsys, "run", "--controller", "linear", "--scenario", "straight", "--duration", "0.4")
    assert code == 0
    assert "straight/default with linear, seed 0" in out
    for name in ("rmse_vx", "peak_torque", "slip_mean", "mpc_solve_median_ms", "termination"):
        assert name in out


def test_compare_writes_the_report(capsys, tmp_path):
    code, out, _ = run_cli(
        capsys, "compare", "--scenario", "straight", "--variants", "linear", "--seeds", "1", "--duration", "0.4",
        "--out", str(tmp_path),
    )  # fmt: skip
    assert code == 0
    assert f"Report: {tmp_path / 'report.md'}" in out
    assert "solo-gym compare --scenario straight" in (tmp_path / "report.md").read_text()
    assert len((tmp_path / "results.jsonl").read_text().splitlines()) == 1


def test_the_console_script_is_installed():
    exe = shutil.which("solo-gym", path=str(Path(sys.executable).parent))
    assert exe is not None
    result = subprocess.run(
        [exe, "compare", "--scenario", "all", "--seeds", "0", "--out", "x"], capture_output=True, text=True
    )
    assert result.returncode == 2
    assert "--seeds: expected an integer >= 1, got '0'" in result.stderr
