"""Start helper processes (the Rerun web server) that die with the Python process that started them.

:func:`popen` runs ``COMMAND`` under this file run as a script, the tether: a small stdlib-only
Python process that starts ``COMMAND`` as its own child and stops it (SIGTERM, then SIGKILL after
:data:`GRACE` seconds) as soon as

- its standard input reaches end of file: the write end of that pipe is held only by the starting
  process, and the kernel closes it however that process ends (return, uncaught exception,
  SIGINT, SIGTERM, SIGKILL), or when :func:`stop` closes it;
- it receives SIGTERM, SIGINT or SIGHUP (``Popen.terminate()`` of the returned object).

If the tether itself is killed (SIGKILL), Linux sends the command SIGTERM
(``prctl(PR_SET_PDEATHSIG)``, set in the command's process before it runs). The tether exits
with the command's exit code (128 + N for a command ended by signal N).

A process forked from the starting one (``multiprocessing`` with the fork method) inherits the
pipe's write end: the command then lives until those children have ended too.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import threading
from collections.abc import Callable, Sequence
from typing import Any

GRACE = 5.0  # seconds between SIGTERM and SIGKILL when stopping the command
_PR_SET_PDEATHSIG = 1  # from <linux/prctl.h>
_STOP_SIGNALS = tuple(getattr(signal, name) for name in ("SIGTERM", "SIGINT", "SIGHUP") if hasattr(signal, name))


def popen(cmd: Sequence[str], **kwargs: Any) -> subprocess.Popen:
    """Start ``cmd`` tethered to this process; return the tether's ``Popen``.

    ``kwargs`` go to :class:`subprocess.Popen` (``stdout``, ``stderr``, ``env``, ...; the
    command inherits the tether's). ``stdin`` is the tether's pipe and cannot be given: closing
    it (:func:`stop`, but also ``communicate()``) stops the command, as does ``terminate()``.
    The ``returncode`` of the result is the command's.
    """
    if "stdin" in kwargs:
        raise ValueError("popen() owns stdin (the pipe that tethers the command); do not pass it")
    if isinstance(cmd, (str, bytes)) or not cmd:
        raise ValueError(f"expected a command as a non-empty list of arguments, got {cmd!r}")
    # -I -S: isolated and without site-packages, the tether needs the standard library only.
    tether = [sys.executable, "-I", "-S", os.path.abspath(__file__)]
    return subprocess.Popen([*tether, *cmd], stdin=subprocess.PIPE, **kwargs)


def stop(proc: subprocess.Popen, timeout: float = 2 * GRACE) -> int:
    """Stop a tethered command started by :func:`popen` and return its exit code."""
    if proc.stdin is not None and not proc.stdin.closed:
        try:
            proc.stdin.close()  # end of file: the tether stops the command
        except OSError:
            pass
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()  # the command then gets SIGTERM from the kernel (Linux)
        return proc.wait()


# --- the tether process (this file run as a script) ----------------------------------------------
def _die_with(tether_pid: int) -> Callable[[], None] | None:
    """Return a pre-exec function making the command receive SIGTERM when the tether dies (Linux)."""
    if not sys.platform.startswith("linux"):
        return None
    prctl = ctypes.CDLL(None, use_errno=True).prctl  # looked up before fork: nothing to load in the child

    def set_parent_death_signal() -> None:
        prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM))
        if os.getppid() != tether_pid:  # the tether died before prctl took effect
            os._exit(1)

    return set_parent_death_signal


def _send(child: subprocess.Popen, sig: int) -> None:
    try:
        child.send_signal(sig)  # no-op once the child has been reaped
    except ProcessLookupError:
        pass


def _main(argv: list[str]) -> int:
    if not argv:
        print("usage: python tether.py COMMAND [ARGS...] (stdin: the pipe from the starting process)", file=sys.stderr)
        return 2
    # Started while this process has a single thread, so the pre-exec function is safe.
    child = subprocess.Popen(argv, stdin=subprocess.DEVNULL, preexec_fn=_die_with(os.getpid()))
    stopping = threading.Event()

    def stop_child(*_: object) -> None:
        if stopping.is_set():
            return
        stopping.set()
        _send(child, signal.SIGTERM)
        killer = threading.Timer(GRACE, _send, (child, signal.SIGKILL))
        killer.daemon = True
        killer.start()

    for sig in _STOP_SIGNALS:
        signal.signal(sig, stop_child)

    def watch_parent() -> None:
        try:
            while os.read(0, 4096):
                pass
        except OSError:
            pass
        stop_child()

    threading.Thread(target=watch_parent, daemon=True).start()
    code = child.wait()
    return code if code >= 0 else 128 - code


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
