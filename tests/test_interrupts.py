"""A Ctrl-C is told from a failure even when an extension turns it into another error or swallows it."""

from __future__ import annotations

import signal

import pytest

from solo_gym import interrupts


def _mangled(convert: bool) -> None:
    # What pybind11 does to a KeyboardInterrupt raised while it converts an argument (MuJoCo's
    # bindings): another error; or code that catches everything and carries on.
    try:
        signal.raise_signal(signal.SIGINT)
    except KeyboardInterrupt as err:
        if convert:
            raise TypeError("incompatible function arguments") from err


@pytest.mark.parametrize("convert", [True, False])
def test_a_sigint_is_remembered_inside_watch_whatever_becomes_of_its_exception(convert):
    with interrupts.watch():
        assert not interrupts.interrupted()
        if convert:
            with pytest.raises(TypeError):
                _mangled(convert)
        else:
            _mangled(convert)
        assert interrupts.interrupted()
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # given back
    with interrupts.watch():  # a new watch starts clean
        assert not interrupts.interrupted()


def test_watch_leaves_an_ignored_sigint_or_a_handler_of_the_callers_alone():
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with interrupts.watch():
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, previous)
