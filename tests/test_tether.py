"""solo_gym.tether: a command started through it ends with the process that started it, however that ends."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap

import pytest
from processes import alive, clean_up, start_python, wait_until  # tests/processes.py

from solo_gym import tether

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc; prctl is Linux only")

# A command that reports its pid, then would run for 10 minutes.
SLEEPER = [sys.executable, "-c", "import os, time; print(os.getpid(), flush=True); time.sleep(600)"]

# The starting process: tethers SLEEPER, reports the tether's and SLEEPER's pids, then ends as told.
PARENT = textwrap.dedent(
    """
    import os, subprocess, sys, time
    from solo_gym import tether
    proc = tether.popen({sleeper!r}, stdout=subprocess.PIPE, text=True)
    print(proc.pid, proc.stdout.readline().strip(), flush=True)
    how = sys.argv[1]
    if how == "exception":
        sys.stdin.readline()
        raise RuntimeError("an uncaught error")
    if how == "return":
        sys.stdin.readline()
        sys.exit(0)
    time.sleep(600)
    """
)


def _start_parent(how: str) -> tuple[subprocess.Popen, int, int]:
    parent = start_python(PARENT.format(sleeper=SLEEPER), how)
    line = parent.stdout.readline().split()
    assert len(line) == 2, parent.stderr.read()
    tether_pid, command_pid = (int(v) for v in line)
    assert alive(tether_pid) and alive(command_pid)
    return parent, tether_pid, command_pid


@pytest.mark.parametrize("how", ["SIGKILL", "SIGTERM", "SIGINT", "exception", "return"])
def test_the_command_dies_with_the_starting_process(how):
    parent, tether_pid, command_pid = _start_parent(how)
    try:
        if how.startswith("SIG"):
            parent.send_signal(getattr(signal, how))
        else:
            parent.stdin.write("\n")
            parent.stdin.flush()
        parent.wait(timeout=60)
        assert wait_until(lambda: not alive(command_pid)), f"the command outlived the parent ({how})"
        assert wait_until(lambda: not alive(tether_pid))
    finally:
        clean_up(parent, (command_pid, tether_pid))
    if how == "exception":
        assert parent.returncode == 1


def test_the_command_dies_when_the_tether_is_killed():
    proc = tether.popen(SLEEPER, stdout=subprocess.PIPE, text=True)
    command_pid = int(proc.stdout.readline())
    try:
        proc.kill()  # SIGKILL: the tether cannot forward anything, the kernel signals the command
        proc.wait(timeout=30)
        assert wait_until(lambda: not alive(command_pid))
    finally:
        if alive(command_pid):
            os.kill(command_pid, signal.SIGKILL)
        proc.stdout.close()


def test_terminate_and_stop_end_the_command_and_report_its_code():
    proc = tether.popen(SLEEPER, stdout=subprocess.PIPE, text=True)
    command_pid = int(proc.stdout.readline())
    proc.terminate()
    assert proc.wait(timeout=30) == 128 + signal.SIGTERM
    assert wait_until(lambda: not alive(command_pid))
    proc.stdout.close()

    proc = tether.popen(SLEEPER, stdout=subprocess.PIPE, text=True)
    command_pid = int(proc.stdout.readline())
    assert tether.stop(proc) == 128 + signal.SIGTERM
    assert not alive(command_pid)
    proc.stdout.close()


def test_the_commands_own_exit_code_comes_through():
    proc = tether.popen([sys.executable, "-c", "import sys; print('hi'); sys.exit(3)"], stdout=subprocess.PIPE)
    out = proc.stdout.read()  # not communicate(): closing stdin would stop the command
    assert proc.wait(timeout=60) == 3
    assert out.strip() == b"hi"
    proc.stdout.close()


def test_bad_arguments_are_rejected():
    with pytest.raises(ValueError, match="non-empty list of arguments, got \\[\\]"):
        tether.popen([])
    with pytest.raises(ValueError, match="list of arguments, got 'rerun --serve-web'"):
        tether.popen("rerun --serve-web")
    with pytest.raises(ValueError, match="stdin"):
        tether.popen(SLEEPER, stdin=subprocess.DEVNULL)
