"""Imitation's collection on the batched native env (``solo-gym imitate --envs N``): the workers' data."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from solo_gym import native
from solo_gym.cli import main

pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")
pytestmark = pytest.mark.skipif(not native.AVAILABLE, reason="the native backend is not built")

from agents import load_policy  # noqa: E402
from agents.cli import COLLECTION_ENVS  # noqa: E402
from agents.envs import RandomisationConfig, sample_episode  # noqa: E402
from agents.imitation import Dataset, collect  # noqa: E402

DAGGER_FORWARD = Path(__file__).resolve().parents[1] / "agents" / "policies" / "dagger_forward"
FIELDS = ("obs", "labels", "valid", "episode")


def _episodes(seed: int, n: int = 5):
    # Short episodes of other durations and worlds (friction, payload, noise changed at resets).
    rng = np.random.default_rng(seed)
    return [sample_episode(rng, RandomisationConfig(duration=(0.4, 1.0))) for _ in range(n)]


def _assert_same(a: Dataset, b: Dataset) -> None:
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


@pytest.mark.parametrize(
    ("base", "policy", "workers", "threads"),
    [("footsteps", None, 2, 2), ("linear", DAGGER_FORWARD, 1, 1)],  # the expert's round 0, a DAgger round
)
def test_the_batched_collection_is_the_workers_data_set_bit_for_bit(tmp_path, base, policy, workers, threads):
    policy = None if policy is None else load_policy(policy)
    episodes = _episodes(3 if policy is None else 4)
    ref = collect(episodes, base, policy, workers=workers, chunk=2, cache=str(tmp_path / "ref"))
    new = collect(episodes, base, policy, chunk=2, cache=str(tmp_path / "new"), envs=3, threads=threads)
    assert len(ref) > 100 and set(ref.episode) == set(range(5)) and ref.valid.any()
    _assert_same(ref, new)
    for k in range(3):  # each chunk saved as the workers save it
        _assert_same(Dataset.load(f"{tmp_path}/ref_part{k:04d}.npz"), Dataset.load(f"{tmp_path}/new_part{k:04d}.npz"))
    # A rerun collects only the chunks it lacks.
    Path(f"{tmp_path}/new_part0001.npz").unlink()
    _assert_same(ref, collect(episodes, base, policy, chunk=2, cache=str(tmp_path / "new"), envs=2, threads=threads))
    assert Path(f"{tmp_path}/new_part0001.npz").is_file()


def test_imitate_on_envs_gives_the_policy_of_workers(tmp_path, capsys):
    import torch

    # The fit runs on one torch thread; the network's initialisation rounds by the threads it
    # finds (the first fit of a process then differs from later ones): one thread from the start.
    torch.set_num_threads(1)
    args = ["imitate", "--episodes", "1", "--dagger", "1", "--dagger-episodes", "1", "--epochs", "2", "--no-progress"]
    assert main([*args, "--out", str(tmp_path / "workers"), "--workers", "1"]) == 0
    assert main([*args, "--out", str(tmp_path / "envs"), "--envs", "2", "--threads", "2"]) == 0
    assert main([*args, "--out", str(tmp_path / "default")]) == 0  # neither: the batched env
    a = load_policy(tmp_path / "workers")
    for other in ("envs", "default"):
        for (wa, ba), (wb, bb) in zip(a.layers, load_policy(tmp_path / other).layers, strict=True):
            np.testing.assert_array_equal(wa, wb)
            np.testing.assert_array_equal(ba, bb)
    summaries = {d: json.loads((tmp_path / d / "imitate.json").read_text()) for d in ("workers", "envs", "default")}
    states = {d: [r["states"] for r in summary["rounds"]] for d, summary in summaries.items()}
    assert states["workers"] == states["envs"] == states["default"]
    assert summaries["envs"]["config"]["envs"] == 2
    assert summaries["default"]["config"]["envs"] == COLLECTION_ENVS
    assert summaries["workers"]["config"]["envs"] == 0
    capsys.readouterr()
    assert main([*args, "--out", str(tmp_path / "both"), "--envs", "2", "--workers", "2"]) == 2
    assert "--envs 2" in capsys.readouterr().err


def test_imitate_collects_in_one_process_when_the_python_backend_is_asked_for(monkeypatch):
    from argparse import Namespace

    from agents.cli import _collection

    given = Namespace(envs=None, workers=None)
    assert _collection(given) == {"workers": 1, "envs": COLLECTION_ENVS}
    monkeypatch.setenv("SOLO_GYM_BACKEND", "python")  # the batched env is native: one process instead
    assert _collection(given) == {"workers": 1, "envs": 0}
    assert _collection(Namespace(envs=None, workers=2)) == {"workers": 2, "envs": 0}


@pytest.mark.slow
def test_bench_agents_imitate_smoke():
    from processes import run_script  # tests/processes.py

    out = json.loads(run_script("bench_agents.py", "--imitate", "--episodes", "2", "--repeats", "1").stdout)
    for name in ("expert", "dagger"):
        assert out[name]["same_data"] and out[name]["states"] > 100, name  # the two ways collect the same data
        rates = [
            out[name][key]
            for key in ("workers_2_episodes_per_s", "envs_8_threads_2_episodes_per_s", "envs_over_workers")
        ]
        assert all(math.isfinite(rate) and rate > 0 for rate in rates), (name, rates)
