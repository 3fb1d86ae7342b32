"""Fixtures shared by the test modules."""

from __future__ import annotations

import pytest

import solo_gym.compare
import solo_gym.rollout


@pytest.fixture
def no_episodes(monkeypatch):
    """Fail the test if an episode, a comparison or a recording pass starts (bad input must stop first)."""

    def forbidden(*args, **kwargs):
        raise AssertionError("an episode ran despite the bad input")

    monkeypatch.setattr(solo_gym.rollout, "run_episode", forbidden)
    monkeypatch.setattr(solo_gym.compare, "run_compare", forbidden)
    monkeypatch.setattr(solo_gym.compare, "record_cases", forbidden)
