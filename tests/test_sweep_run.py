"""Sweeps that run: the Ray backend against the local pool, interruption and resume, dead workers retried."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from processes import ROOT, run_script, wait_until  # tests/processes.py

from solo_gym.campaign.run import lost_job
from solo_gym.campaign.store import RESULTS_FILE, load_records
from solo_gym.executors import MAX_ATTEMPTS, LocalExecutor, RayExecutor
from solo_gym.sweep import build_grids, run_sweep

DURATION = 0.3  # seconds per episode: a few MPC periods, enough for distinct numbers per cell
PARAMS = ["latency=0.002,0.02", "payload=0,1"]


def results_lines(out: Path) -> list[str]:
    path = out / RESULTS_FILE
    return [line for line in path.read_text().splitlines() if line.strip()] if path.exists() else []


def metrics_by_key(out: Path) -> dict[str, dict]:
    return {k: r["metrics"] for k, r in load_records(out).items()}


@pytest.fixture(scope="module")
def local_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("local")
    outcome = run_sweep(out, build_grids(PARAMS), ["linear"], 1, duration=DURATION, workers=1, progress=False)
    assert (outcome.n_planned, outcome.n_run, outcome.n_errors) == (4, 4, 0)
    return out


def test_cells_give_different_episodes(local_run):
    metrics = list(metrics_by_key(local_run).values())
    assert len({m["rmse_vx"] for m in metrics}) == 4  # latency and payload both change the motion
    assert "## Grid `grid`" in (local_run / "report.md").read_text()


@pytest.fixture(scope="module")
def ray_instance():
    """One local Ray instance of 2 CPUs for this module's Ray tests (the backend uses a running one)."""
    ray = pytest.importorskip("ray")
    RayExecutor(workers=2).connect()
    yield
    ray.shutdown()


def test_ray_gives_the_records_of_the_local_pool(local_run, ray_instance, tmp_path):
    outcome = run_sweep(
        tmp_path, build_grids(PARAMS), ["linear"], 1, duration=DURATION, workers=2, backend="ray", progress=False
    )
    assert (outcome.n_run, outcome.n_errors) == (4, 0)
    assert metrics_by_key(tmp_path) == metrics_by_key(local_run)
    assert "on the ray backend with 2 worker(s)" in (tmp_path / "report.md").read_text()


def test_an_interrupted_sweep_resumes_without_losing_or_repeating_episodes(local_run, tmp_path):
    args = ["sweep", "--variants", "linear", "--seeds", "1", "--out", str(tmp_path), "--duration", str(DURATION)]
    for p in PARAMS:
        args += ["--param", p]
    proc = subprocess.Popen(
        [sys.executable, "-m", "solo_gym.cli", *args],
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert wait_until(lambda: len(results_lines(tmp_path)) >= 1, timeout=240), "no episode finished"
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 130, err
    assert "rerun the same command to resume" in err
    before = results_lines(tmp_path)
    assert 1 <= len(before) < 4
    outcome = run_sweep(tmp_path, build_grids(PARAMS), ["linear"], 1, duration=DURATION, progress=False)
    assert (outcome.n_skipped, outcome.n_run) == (len(before), 4 - len(before))
    after = results_lines(tmp_path)
    assert after[: len(before)] == before  # the finished lines are kept as they were
    assert len(after) == 4 and len({json.loads(line)["key"] for line in after}) == 4
    assert metrics_by_key(tmp_path) == metrics_by_key(local_run)


# --- dead workers (no episodes: a job that kills its own process) --------------------------------
def die_once(payload: dict) -> dict:
    """Kill this worker process the first time a payload runs (a marker file remembers), then succeed."""
    marker = Path(payload["marker"])
    if payload.get("always") or not marker.exists():
        marker.touch()
        os._exit(1)
    return {**payload, "pid": os.getpid()}


def _payloads(tmp_path: Path) -> list[dict]:
    return [
        {"key": "dies-once", "marker": str(tmp_path / "once")},
        {"key": "fine", "marker": str(tmp_path / "fine")},
        {"key": "always-dies", "marker": str(tmp_path / "always"), "always": True},
    ]


def _check_retries(results: list[dict]) -> None:
    by_key = {r["key"]: r for r in results}
    assert sorted(by_key) == ["always-dies", "dies-once", "fine"]
    assert "error" not in by_key["dies-once"] and "error" not in by_key["fine"]
    assert by_key["always-dies"]["error"].startswith("episode given up")


def test_the_local_pool_resubmits_the_episodes_of_a_dead_worker(tmp_path):
    (tmp_path / "fine").touch()
    results = list(LocalExecutor(workers=2).run(die_once, _payloads(tmp_path), lost_job))
    _check_retries(results)
    assert f"died each of {MAX_ATTEMPTS} times" in next(r for r in results if r["key"] == "always-dies")["error"]


def test_ray_retries_a_task_whose_worker_died(ray_instance, tmp_path):
    (tmp_path / "fine").touch()
    results = list(RayExecutor(workers=2).run(die_once, _payloads(tmp_path)[:2], lost_job))
    assert sorted(r["key"] for r in results) == ["dies-once", "fine"]
    assert not any("error" in r for r in results)
    assert (tmp_path / "once").exists()  # it did die once


@pytest.mark.slow
def test_bench_script_runs_both_backends():
    pytest.importorskip("ray")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = run_script("bench_sweep.py", "--seeds", "1", "--duration", "0.2", "--json", cwd=ROOT, env=env, timeout=600)
    assert "same records on both backends: yes" in proc.stderr  # --json: the lines go to stderr
    figures = json.loads(proc.stdout)["backends"]
    assert set(figures) == {"local", "ray"}
    for backend, run in figures.items():
        assert run["episodes"] == len(run["metrics"]) == 6, backend
        assert math.isfinite(run["episodes_per_s"]) and run["episodes_per_s"] > 0, backend
    # The same episodes on both backends: the same numbers, exactly (the same computation).
    assert figures["ray"]["metrics"] == figures["local"]["metrics"]
    assert all(m["termination"] == "time_limit" for m in figures["local"]["metrics"].values())
