"""The solo-gym command line: bad input stops before any episode runs; run and compare work."""

from __future__ import annotations

import shutil
import signal
import subprocess
import sys
import urllib.request
from pathlib import Path

import pytest
from cli_support import run_cli  # tests/cli_support.py
from processes import (  # tests/processes.py
    alive,
    children,
    clean_up,
    command_line,
    listening_addresses,
    read_line_containing,
    wait_until,
)

import controllers.mpc

ROOT = Path(__file__).resolve().parents[1]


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
        (["compare", "--scenario", "all", "--out", ""], "--out: expected a directory path, got ''"),
        (["demo", "--out", ""], "--out: expected a directory path, got ''"),
        (["run", "--controller", "linear", "--scenario", "straight", "--rrd", ""], "--rrd: expected a path to an .rrd"),
        (
            ["run", "--controller", "linear", "--scenario", "straight", "--rrd", "{file}/run.rrd"],
            "a-file' is a file, not a folder",
        ),
        (
            ["run", "--controller", "linear", "--scenario", "straight", "--rrd", "{file}/sub/run.rrd"],
            "a-file' is a file, not a folder",
        ),
        (["run", "--controller", "linear", "--scenario", "straight", "--rrd", "{cwd}"], "got the directory"),
        (["view", "{tmp}/missing.rrd"], "expected an existing .rrd file"),
        (["view", "{file}"], "is not a readable Rerun recording"),
        (["view", "--web", "{file}"], "is not a readable Rerun recording"),
        (["view", "--web", "{text}"], "is not a readable Rerun recording"),
        (["fly"], "invalid choice: 'fly'"),
    ],
)
def test_bad_input_exits_2_with_a_clear_message(capsys, tmp_path, monkeypatch, no_episodes, argv, message):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    text = tmp_path / "notes.rrd"
    text.write_text("not a recording\n")
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    argv = [a.format(tmp=tmp_path / "out", file=blocker, text=text, cwd=cwd) for a in argv]
    code, out, err = run_cli(capsys, *argv)
    assert code == 2
    assert message in err, err
    assert not (tmp_path / "out" / "results.jsonl").exists()
    assert list(cwd.iterdir()) == []  # nothing written where the user stands
    assert out == ""  # stopped before announcing any episode


def _unwritable_dir(tmp_path: Path) -> Path:
    """Return a directory where no file can be created (root writes anywhere except e.g. /sys)."""
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    for candidate in (locked, Path("/sys")):
        probe = candidate / "solo_gym_probe"
        try:
            probe.touch()
        except OSError:
            return candidate
        probe.unlink()
    pytest.skip("no unwritable directory on this machine")


def test_rrd_in_an_unwritable_place_exits_2_before_any_episode(capsys, tmp_path, no_episodes):
    place = _unwritable_dir(tmp_path)
    try:
        for target in (place / "run.rrd", place / "sub" / "run.rrd"):
            argv = ["run", "--controller", "linear", "--scenario", "straight", "--rrd", str(target)]
            code, out, err = run_cli(capsys, *argv)
            assert code == 2
            assert f"--rrd: cannot write a recording to {str(target)!r}" in err, err
            assert out == ""
            assert not target.exists()
    finally:
        (tmp_path / "locked").chmod(0o700)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("how", ["SIGINT", "SIGTERM"])
def test_view_web_serves_a_recording_until_stopped(tmp_path, how):
    """The real command: serves a valid recording on 127.0.0.1 until stopped, and leaves no server behind."""
    import rerun as rr

    path = tmp_path / "run.rrd"
    rec = rr.RecordingStream("solo_gym_test")
    rec.save(str(path))
    rec.log("points", rr.Points3D([[0.0, 0.0, 0.1]]))
    rec.flush()
    rec.disconnect()
    proc = subprocess.Popen(
        [sys.executable, "-m", "solo_gym.cli", "-v", "view", "--web", str(path)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    servers: list[int] = []
    try:
        line = read_line_containing(proc, " at http://127.0.0.1:")
        url = line.split(" at ", 1)[1].split()[0]
        port = int(url.split(":")[2].split("?")[0])
        assert wait_until(lambda: bool(listening_addresses(port)))
        assert listening_addresses(port) == {"0100007F"}
        with urllib.request.urlopen(url, timeout=10) as response:
            assert response.status == 200
        servers = [pid for tether in children(proc.pid) for pid in (tether, *children(tether))]
        assert len(servers) == 2  # the tether and the rerun server under it
        proc.send_signal(getattr(signal, how))  # to the PID only, not to its process group
        assert proc.wait(timeout=60) == (0 if how == "SIGINT" else -signal.SIGTERM)
        assert wait_until(lambda: not any(alive(pid) for pid in servers))
        assert not listening_addresses(port)
    finally:
        clean_up(proc, servers)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_view_passes_a_file_named_like_an_option_as_a_file(tmp_path):
    """A recording named ``--bind=0.0.0.0.rrd`` is shown on 127.0.0.1 only, not taken as rerun's option."""
    import rerun as rr

    name = "--bind=0.0.0.0.rrd"
    rec = rr.RecordingStream("solo_gym_test")
    rec.save(str(tmp_path / name))
    rec.log("points", rr.Points3D([[0.0, 0.0, 0.1]]))
    rec.flush()
    rec.disconnect()
    proc = subprocess.Popen(
        [sys.executable, "-m", "solo_gym.cli", "-v", "view", "--web", "--", name],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        cwd=tmp_path,
    )
    servers: list[int] = []
    try:
        line = read_line_containing(proc, " at http://127.0.0.1:")
        port = int(line.split(" at ", 1)[1].split()[0].split(":")[2].split("?")[0])
        assert wait_until(lambda: bool(listening_addresses(port)) or proc.poll() is not None)
        assert listening_addresses(port) == {"0100007F"}, f"exit code {proc.poll()}"
        servers = [pid for tether in children(proc.pid) for pid in (tether, *children(tether))]
        rerun = [pid for pid in servers if "--serve-web" in command_line(pid)]
        assert rerun and command_line(rerun[0]).endswith(f" -- {name}")
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=60) == 0
    finally:
        clean_up(proc, servers)


def test_a_bad_backend_variable_exits_2_naming_it(capsys, monkeypatch, no_episodes):
    monkeypatch.setenv("SOLO_GYM_BACKEND", "fortran")
    code, out, err = run_cli(capsys, "run", "--controller", "linear", "--scenario", "straight")
    assert code == 2 and out == ""
    assert "SOLO_GYM_BACKEND='fortran' names no control-stack backend; valid: python, native" in err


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


def test_run_of_a_multi_case_scenario_says_which_case_ran_and_how_to_pick_another(capsys):
    argv = ["run", "--controller", "linear", "--scenario", "compensation", "--duration", "0.2", "--no-timing"]
    code, out, _ = run_cli(capsys, *argv)
    assert code == 0
    assert "compensation has 2 cases; running the first, on (pick another with --case on|off)" in out
    assert "compensation/on with linear, seed 0" in out
    code, out, _ = run_cli(capsys, *argv, "--case", "compensation/off")  # the scenario's name may lead
    assert code == 0 and "compensation/off with linear" in out and "running the first" not in out


def test_run_of_push_names_its_cases_and_takes_one_by_name(capsys):
    code, out, _ = run_cli(capsys, "run", "--controller", "linear", "--scenario", "push", "--no-timing")
    assert code == 0
    assert "push has 32 cases; running the first, 20N-phase0 (pick another with --case <force>N-phase<0-7>" in out
    assert "e.g. --case push/35N-phase3" in out and "push/20N-phase0 with linear, seed 0" in out
    argv = ["run", "--controller", "linear", "--scenario", "push", "--no-timing", "--case", "push/30N-phase3"]
    code, out, _ = run_cli(capsys, *argv)
    assert code == 0 and "push/30N-phase3 with linear, seed 0" in out and "running the first" not in out
    code, _, err = run_cli(capsys, "run", "--controller", "linear", "--scenario", "push", "--case", "push/30N")
    assert code == 2 and "a push case is <force>N-phase<0-7>" in err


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


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="a display is assumed elsewhere")
def test_viewer_without_a_display_exits_1_before_any_episode(capsys, monkeypatch, no_episodes):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    code, out, err = run_cli(capsys, "run", "--controller", "linear", "--scenario", "straight", "--viewer")
    assert code == 1
    assert "--viewer needs a display" in err and "--rrd FILE" in err
    assert out == ""


def test_rrd_without_rerun_exits_1_before_any_episode(capsys, tmp_path, monkeypatch, no_episodes):
    import solo_gym.recorder

    monkeypatch.setattr(solo_gym.recorder, "rr", None)  # as without the viz extra
    argv = ["run", "--controller", "linear", "--scenario", "straight", "--rrd", str(tmp_path / "run.rrd")]
    code, out, err = run_cli(capsys, *argv)
    assert code == 1
    assert "pip install 'solo-gym[viz]'" in err
    assert out == "" and list(tmp_path.iterdir()) == []
