"""Process and socket checks on Linux (/proc), shared by the tether and recorder tests; running a script."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEATH_TIMEOUT = 30.0  # seconds a stopped process may take to disappear (generous: a loaded machine)


def run_script(name: str, *args: str, timeout: float = 300, **kwargs) -> subprocess.CompletedProcess:
    """Run ``scripts/<name>`` with this interpreter; assert it succeeds (stderr in the message)."""
    result = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / name), *args], capture_output=True, text=True, timeout=timeout, **kwargs
    )
    assert result.returncode == 0, result.stderr
    return result


def alive(pid: int) -> bool:
    """Return whether process ``pid`` runs (a zombie, dead but not yet reaped, does not)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            state = f.read().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return False
    return state not in ("Z", "X")


def children(pid: int) -> list[int]:
    """Return the processes whose parent is ``pid``."""
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                ppid = int(f.read().rsplit(")", 1)[1].split()[1])
        except (FileNotFoundError, ProcessLookupError, IndexError, ValueError):
            continue
        if ppid == pid:
            found.append(int(entry))
    return found


def descendants(pid: int) -> list[int]:
    """Return the processes below ``pid``: its children, theirs, and so on."""
    found, todo = [], [pid]
    while todo:
        below = children(todo.pop())
        found += below
        todo += below
    return found


def command_line(pid: int) -> str:
    """Return the command line of process ``pid`` ("" once it ended)."""
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().replace(b"\0", b" ").decode(errors="replace").strip()
    except (FileNotFoundError, ProcessLookupError):
        return ""


def _address(hex_address: str) -> str:
    """Return the IP address of a /proc/net/tcp{,6} local address in hex (little-endian 32-bit words)."""
    import ipaddress

    raw = bytes.fromhex(hex_address)
    words = b"".join(raw[i : i + 4][::-1] for i in range(0, len(raw), 4))
    return str(ipaddress.ip_address(words))


def listening_sockets(pid: int) -> set[tuple[str, int]]:
    """Return the (address, port) of each TCP socket process ``pid`` listens on (IPv4 and IPv6)."""
    inodes = set()
    try:
        for fd in os.listdir(f"/proc/{pid}/fd"):
            try:
                target = os.readlink(f"/proc/{pid}/fd/{fd}")
            except OSError:
                continue
            if target.startswith("socket:["):
                inodes.add(target[8:-1])
    except (FileNotFoundError, ProcessLookupError, PermissionError):
        return set()
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        with open(table) as f:
            for line in f.readlines()[1:]:
                fields = line.split()
                if fields[3] == "0A" and fields[9] in inodes:  # LISTEN
                    address, hex_port = fields[1].rsplit(":", 1)
                    found.add((_address(address), int(hex_port, 16)))
    return found


def is_loopback(address: str) -> bool:
    """Return whether an IP address is a loopback one (127.0.0.0/8, ::1, or 127.x mapped into IPv6)."""
    import ipaddress

    ip = ipaddress.ip_address(address)
    mapped = getattr(ip, "ipv4_mapped", None)
    return ip.is_loopback or (mapped is not None and mapped.is_loopback)


def listening_addresses(port: int) -> set[str]:
    """Return the local addresses (hex, /proc/net/tcp{,6} format) listening on TCP ``port``."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        with open(table) as f:
            for line in f.readlines()[1:]:
                fields = line.split()
                address, hex_port = fields[1].rsplit(":", 1)
                if int(hex_port, 16) == port and fields[3] == "0A":  # LISTEN
                    found.add(address)
    return found


def wait_until(condition: Callable[[], bool], timeout: float = DEATH_TIMEOUT) -> bool:
    """Poll ``condition`` until it holds or ``timeout`` seconds pass; return its last value."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.1)
    return True


def start_python(code: str, *args: str) -> subprocess.Popen:
    """Start ``python -c code *args`` on this tree, with text pipes on stdin, stdout and stderr."""
    return subprocess.Popen(
        [sys.executable, "-c", code, *args],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )


def clean_up(proc: subprocess.Popen, pids: Iterable[int] = ()) -> None:
    """Kill what a test started and may have left running: the processes ``pids``, then ``proc``."""
    for pid in pids:
        if alive(pid):
            os.kill(pid, signal.SIGKILL)
    if proc.poll() is None:
        proc.kill()
    proc.communicate()


def read_line_containing(proc: subprocess.Popen, marker: str, timeout: float = 120.0) -> str:
    """Return the first line of ``proc``'s stderr (text mode) that contains ``marker``.

    Other lines (log noise) are skipped. Fails after ``timeout`` seconds, or when stderr closes,
    with the lines seen; never blocks on a child that keeps running without printing the marker.
    A daemon thread reads the pipe, so a silent child cannot hang the test.
    """
    import queue
    import threading

    lines: queue.Queue[str] = queue.Queue()

    def pump() -> None:
        for line in proc.stderr:
            lines.put(line)
            if marker in line:
                return
        lines.put("")  # end of stream

    threading.Thread(target=pump, daemon=True).start()
    seen: list[str] = []
    deadline = time.monotonic() + timeout
    while (left := deadline - time.monotonic()) > 0:
        try:
            line = lines.get(timeout=left)
        except queue.Empty:
            break
        if marker in line:
            return line
        if not line:
            break
        seen.append(line)
    raise AssertionError(f"no line with {marker!r} on stderr within {timeout} s; got:\n{''.join(seen)}")
