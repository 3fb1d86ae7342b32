"""The committed example report stays reproducible: replaying some of its episodes gives its metrics.

``scripts/example_report/results.jsonl`` holds each episode's spec and deterministic metrics. Any
change that alters what the simulation or the stack computes shows up here as a metric that moved.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from solo_gym.episodes import EpisodeSpec, run_episode

RESULTS = Path(__file__).resolve().parents[1] / "scripts" / "example_report" / "results.jsonl"
# One outdoor run (extra masses, friction, terrain) and one push per variant, seed 0.
REPLAYED = [("outdoor", "default"), ("push", "25N-phase4")]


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
    monkeypatch.setenv("SOLO_GYM_BACKEND", "python")  # the reference backend that wrote the report
    spec = EpisodeSpec.from_dict(record["spec"])
    result = run_episode(spec, record["variant"], keep_series=False)
    assert set(result.metrics) == set(record["metrics"])
    for name, want in record["metrics"].items():
        _assert_same(name, result.metrics[name], want)
