"""The committed example report stays reproducible: replaying some of its episodes gives its metrics.

``scripts/example_report/results.jsonl`` holds each episode's spec, the stack backend that ran it
and its deterministic metrics. Any change that alters what the simulation or the stack computes
shows up here as a metric that moved (regenerate the report with the command at its top).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from native_support import require_native_or_skip  # tests/native_support.py

from solo_gym.episodes import EpisodeSpec
from solo_gym.rollout import run_episode

RESULTS = Path(__file__).resolve().parents[1] / "scripts" / "example_report" / "results.jsonl"
# Per variant, seed 0: rough ground (masses, friction patches, bumps, Solo-12 sensors), a push
# and a tuned row's push (if the report has one).
REPLAYED = [("rough", "default"), ("push", "25N-phase4")]


def _records() -> list[dict]:
    records = [json.loads(line) for line in RESULTS.read_text().splitlines() if line.strip()]
    chosen = [r for r in records if (r["scenario"], r["case"]) in REPLAYED and r["spec"]["seed"] == 0]
    return sorted(chosen, key=lambda r: (r["scenario"], r["variant"]))


def _assert_same(name: str, got, want) -> None:
    if isinstance(want, float) and isinstance(got, float):
        assert math.isclose(got, want, rel_tol=1e-9, abs_tol=1e-12), f"{name}: {got!r} != {want!r}"
    else:
        assert got == want, f"{name}: {got!r} != {want!r}"


@pytest.mark.slow
@pytest.mark.parametrize("record", _records(), ids=lambda r: f"{r['scenario']}-{r['case']}-{r['variant']}")
def test_replayed_episode_gives_the_committed_metrics(record, monkeypatch):
    backend = record["stack_backend"]
    if backend == "native":
        require_native_or_skip()
    monkeypatch.setenv("SOLO_GYM_BACKEND", backend)  # the backend that wrote the report
    spec = EpisodeSpec.from_dict(record["spec"])
    result = run_episode(spec, record.get("base_variant", record["variant"]), keep_series=False)
    assert set(result.metrics) == set(record["metrics"])
    for name, want in record["metrics"].items():
        _assert_same(name, result.metrics[name], want)
