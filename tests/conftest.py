"""Fixtures shared by the test modules."""

from __future__ import annotations

import signal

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


def pytest_sessionstart(session):
    """Give Ctrl-C back to the children the tests start when the suite itself runs with it ignored.

    A shell starts background jobs with SIGINT ignored, and an ignored signal stays ignored
    across exec: the tests that interrupt a child (``view --web``, ``train``, a sweep, the
    tether) would then wait for a child that cannot be interrupted.
    """
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
