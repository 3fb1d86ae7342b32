"""Ctrl-C that an extension module cannot lose.

A SIGINT raises ``KeyboardInterrupt`` at the next Python bytecode of the main thread. When that
bytecode runs inside an extension's own Python-level work, the interrupt may come out as another
error or not at all: pybind11 (MuJoCo's bindings) turns it, raised while it converts an argument,
into a ``TypeError: incompatible function arguments``; code that catches broad exceptions and
carries on loses it. Inside :func:`watch` every SIGINT is remembered as well as raised, so that
the long runs (campaigns, training) that stop on Ctrl-C can tell an interrupt from a failure
(:func:`interrupted`).
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

_received = False


def _remember(signum, frame) -> None:
    global _received
    _received = True
    raise KeyboardInterrupt


@contextlib.contextmanager
def watch() -> Iterator[None]:
    """Within: remember every SIGINT, then raise ``KeyboardInterrupt`` as Python's own handler does.

    Only in the main thread and when SIGINT has Python's default handler (an ignored SIGINT or
    a handler of the caller's stays as it is).
    """
    global _received
    if threading.current_thread() is not threading.main_thread() or (
        signal.getsignal(signal.SIGINT) is not signal.default_int_handler
    ):
        yield
        return
    _received = False
    signal.signal(signal.SIGINT, _remember)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)


def interrupted() -> bool:
    """Return whether a SIGINT arrived inside the current (or last) :func:`watch`."""
    return _received
