"""The backends as a campaign meets them: a local Ray instance on loopback only, an unreachable
``--address`` refused in seconds, ``--workers`` beyond the jobs or the machine's cores."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading

import pytest
from processes import ROOT, children, command_line, is_loopback  # tests/processes.py

from solo_gym.cli import main
from solo_gym.compare.store import RESULTS_FILE
from solo_gym.executors import RayExecutor, available_cores

linux_only = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")

# A fresh driver (Ray imported before the backend, as in a session that already used Ray) starts a
# local instance through RayExecutor, runs a task (so a worker process exists), then prints what
# every process of the instance listens on: [pid, command line, [[address, port], ...]] each.
LOCAL_INSTANCE = """
import json, os, sys
sys.path.insert(0, os.path.join(os.getcwd(), "tests"))
import ray
from processes import command_line, descendants, listening_sockets
from solo_gym.executors import RayExecutor

assert RayExecutor(workers=1).connect()

@ray.remote
def pid():
    return os.getpid()

try:
    worker = ray.get(pid.remote())
    pids = [os.getpid(), *descendants(os.getpid())]
    print(json.dumps({
        "worker": worker,
        "processes": [[p, command_line(p), sorted(listening_sockets(p))] for p in pids],
    }))
finally:
    ray.shutdown()
"""


@linux_only
def test_a_local_ray_instance_listens_on_loopback_only(tmp_path):
    pytest.importorskip("ray")
    # Files, not pipes: a pipe stays open while any process of the instance that inherited it runs.
    stdout, stderr = tmp_path / "stdout", tmp_path / "stderr"
    with stdout.open("w") as out, stderr.open("w") as err:
        proc = subprocess.Popen(
            [sys.executable, "-c", LOCAL_INSTANCE],
            cwd=ROOT,
            env={**os.environ, "PYTHONPATH": str(ROOT)},
            stdout=out,
            stderr=err,
        )
        try:
            code = proc.wait(timeout=300)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    assert code == 0, stderr.read_text()
    report = json.loads(stdout.read_text().strip().splitlines()[-1])
    listening = {(pid, cmd): sockets for pid, cmd, sockets in report["processes"] if sockets}
    wide = {f"{pid} {cmd[:80]}": s for (pid, cmd), s in listening.items() if not all(is_loopback(a) for a, _ in s)}
    assert not wide, f"Ray processes listening beyond loopback: {wide}"
    # The check saw the instance: its control server, its raylet and the worker that ran the task.
    commands = " ".join(cmd for _, cmd in listening)
    assert "gcs_server" in commands and "raylet" in commands, listening
    assert report["worker"] in {pid for pid, _ in listening}


def test_an_unreachable_address_exits_2_in_seconds(tmp_path):
    """The real command on a port where nothing listens: a clear error, not Ray's endless retries."""
    pytest.importorskip("ray")
    out = tmp_path / "out"
    argv = ["compare", "--scenario", "straight", "--variants", "linear", "--seeds", "1", "--out", str(out)]
    # A hang fails the test at the subprocess's timeout (Ray alone retries for minutes).
    result = subprocess.run(
        [sys.executable, "-m", "solo_gym.cli", *argv, "--backend", "ray", "--address", "127.0.0.1:1"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 2, result.stderr
    assert "cannot reach the Ray cluster at --address '127.0.0.1:1'" in result.stderr
    assert "Traceback" not in result.stderr
    assert not (out / RESULTS_FILE).exists()


@pytest.mark.parametrize(
    ("address", "endpoint"),
    [
        ("auto", None),
        ("head:6379", ("head", 6379)),
        ("ray://10.0.0.2:10001", ("10.0.0.2", 10001)),
        ("[::1]:6379", ("::1", 6379)),
    ],
)
def test_ray_addresses_are_parsed_for_the_reachability_check(address, endpoint):
    pytest.importorskip("ray")
    assert RayExecutor(address=address).endpoint == endpoint


@pytest.mark.parametrize("address", ["local", "head", "head:port", "ray://head:99999", "http://head:8265", " "])
def test_addresses_that_are_not_ray_addresses_are_refused(address):
    pytest.importorskip("ray")
    with pytest.raises(ValueError, match="--address must be a Ray address: 'auto', HOST:PORT or ray://HOST:PORT"):
        RayExecutor(address=address)


@linux_only
def test_a_thousand_workers_start_no_more_processes_than_episodes_and_warn(tmp_path, capsys):
    """Two episodes on --workers 1000: a pool of at most two processes, and a warning naming the cores."""
    peak = [0]
    done = threading.Event()

    def count_pool_processes() -> None:
        while not done.is_set():
            pool = [p for p in children(os.getpid()) if "spawn_main" in command_line(p)]
            peak[0] = max(peak[0], len(pool))
            done.wait(0.01)

    counter = threading.Thread(target=count_pool_processes, daemon=True)
    counter.start()
    try:
        code = main(
            ["compare", "--scenario", "straight", "--variants", "linear", "--seeds", "2", "--duration", "0.2"]
            + ["--out", str(tmp_path), "--workers", "1000"]
        )
    finally:
        done.set()
        counter.join()
    err = capsys.readouterr().err
    assert code == 0, err
    assert len((tmp_path / RESULTS_FILE).read_text().splitlines()) == 2
    assert 1 <= peak[0] <= 2, f"{peak[0]} pool processes for 2 episodes"
    assert f"warning: --workers 1000 is more than the {available_cores()} CPU core(s) of this machine" in err


def test_the_old_module_name_still_gives_the_executors():
    """``solo_gym.backends`` (the module's old name) hands out the executors under their old names."""
    from solo_gym import backends, executors

    assert backends.LocalBackend is executors.LocalExecutor and backends.RayBackend is executors.RayExecutor
    assert backends.make_backend("local", 1).name == "local"
    assert backends.BACKEND_NAMES == executors.EXECUTORS == ("local", "ray")
