"""Where the episodes of ``compare`` and ``sweep`` run (their ``--backend``): in-process, a local process pool, or Ray.

An executor maps a job function over payloads (plain JSON-like dicts) and yields each result as it
finishes, in completion order; the caller stores it at once, so an interrupted run loses only the
episodes in flight. The job function must be importable (a module-level function) and deterministic
in its payload: an episode gives the same record wherever it runs.

- :class:`LocalExecutor`: ``workers`` processes of the "spawn" context (one worker: in-process),
  never more processes than jobs. At most ``workers`` jobs are in flight. A worker that dies
  (killed, out of memory) breaks the pool: the jobs in flight then are rerun one at a time, each
  in a pool of its own (so the one that kills its worker is found), up to :data:`MAX_ATTEMPTS`
  times; the others go on in a new pool.
- :class:`RayExecutor`: ``ray.remote`` tasks on a local Ray instance of ``workers`` CPUs, or on
  the running cluster at ``address``. Ray resubmits a task whose worker died
  (``max_retries``); its workers import this same source tree on a local instance (the driver's
  ``sys.path`` is handed to them, as the spawn pool does), the installed package on a cluster.
  A local instance listens on 127.0.0.1 only (every Ray process of it: GCS, raylet, workers,
  agents); a cluster's address is tried with a plain TCP connection first (at most
  :data:`CONNECT_TIMEOUT` s), so an address where nothing listens is an error, not a wait.

A payload given up on (its worker died every time) comes back as ``lost(payload, message)``.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import socket
import sys
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from typing import Any, Protocol

logger = logging.getLogger(__name__)

EXECUTORS = ("local", "ray")
MAX_ATTEMPTS = 3  # runs of one job whose worker died, before it is given up (recorded as an error)
RAY_INSTALL_HINT = "pip install 'solo-gym[ray]'"
CONNECT_TIMEOUT = 5.0  # seconds a TCP connection to --address may take before it counts as unreachable
LOOPBACK = "127.0.0.1"  # the node address of a local Ray instance: Ray then binds its servers to it alone
# Ray's own switch for a single-machine instance (its default on macOS and Windows): with it off, Ray
# takes the loopback address as the node's address instead of a routable one.
RAY_CLUSTER_ENV = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"
ADDRESS_FORMS = "'auto', HOST:PORT or ray://HOST:PORT"

Payload = dict[str, Any]
Job = Callable[[Payload], Any]
Lost = Callable[[Payload, str], Any]


class ExecutorUnavailable(RuntimeError):
    """The executor cannot run here as it must (e.g. a local Ray instance that would not stay on loopback)."""


def available_cores() -> int:
    """Return the CPU cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


class Executor(Protocol):
    """Runs jobs; yields their results as they finish."""

    name: str
    workers: int

    def run(self, job: Job, payloads: Sequence[Payload], lost: Lost) -> Iterator[Any]:
        """Yield ``job(p)`` for every payload, in completion order (``lost(p, why)`` for a job given up)."""
        ...


def _worker_init() -> None:
    logging.basicConfig(level=logging.WARNING)


class LocalExecutor:
    """Jobs in this process (one worker) or in a pool of spawned worker processes."""

    name = "local"

    def __init__(self, workers: int = 1) -> None:
        self.workers = _check_workers(workers)

    def run(self, job: Job, payloads: Sequence[Payload], lost: Lost) -> Iterator[Any]:
        """Yield ``job(p)`` for every payload, in completion order."""
        if self.workers == 1 or len(payloads) <= 1:
            for payload in payloads:
                yield job(payload)
            return
        queue = deque(payloads)
        while queue:
            suspects: list[Payload] = []
            yield from self._pool_run(job, queue, suspects, min(self.workers, len(queue)))
            if suspects:
                logger.warning("a worker process died: rerunning its %d episode(s) one at a time", len(suspects))
            for payload in suspects:
                yield self._alone(job, payload, lost)

    def _pool_run(self, job: Job, queue: deque[Payload], suspects: list[Payload], processes: int) -> Iterator[Any]:
        """Run jobs from ``queue`` on ``processes`` workers (as many in flight) until it is empty or the pool breaks.

        The jobs in flight when a worker died go to ``suspects``; the others stay queued.
        """
        # concurrent.futures rather than multiprocessing.Pool: a worker that dies raises
        # BrokenProcessPool here instead of hanging the run.
        with _pool(processes) as pool:
            in_flight: dict[Future, Payload] = {}
            try:
                while queue or in_flight:
                    while queue and len(in_flight) < processes and not suspects:
                        payload = queue.popleft()
                        in_flight[pool.submit(job, payload)] = payload
                    if not in_flight:
                        return
                    done, _ = wait(in_flight, return_when=FIRST_COMPLETED)
                    for future in done:
                        payload = in_flight.pop(future)
                        try:
                            result = future.result()
                        except BrokenProcessPool:
                            suspects.append(payload)
                            continue
                        yield result
            except BaseException:
                for future in in_flight:
                    future.cancel()
                raise

    def _alone(self, job: Job, payload: Payload, lost: Lost) -> Any:
        """Run one job in a pool of its own, up to MAX_ATTEMPTS times while its worker dies."""
        for _ in range(MAX_ATTEMPTS):
            with _pool(1) as pool:
                try:
                    return pool.submit(job, payload).result()
                except BrokenProcessPool:
                    continue
        return lost(payload, f"its worker process died each of {MAX_ATTEMPTS} times it ran alone")


def _pool(workers: int) -> ProcessPoolExecutor:
    context = multiprocessing.get_context("spawn")
    return ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_worker_init)


def _check_workers(workers: int) -> int:
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    return workers


def import_ray():
    """Return the ``ray`` module, or raise ImportError saying how to install it."""
    try:
        import ray
    except ImportError as err:
        raise ImportError(f"the Ray executor needs Ray: {RAY_INSTALL_HINT} ({err})") from err
    return ray


class RayExecutor:
    """Jobs as Ray tasks: on a local instance of ``workers`` CPUs, or on the cluster at ``address``."""

    name = "ray"

    def __init__(self, workers: int = 1, address: str | None = None) -> None:
        self.workers = _check_workers(workers)
        self.endpoint = None if address is None else _parse_address(address)
        self.address = address
        self.ray = import_ray()

    def check_address(self) -> None:
        """Raise ConnectionError if nothing accepts a TCP connection at ``address`` (within CONNECT_TIMEOUT s).

        Ray itself retries an unreachable address for minutes; this check fails in seconds.
        ``auto`` (Ray finds the cluster of this machine) and no address are not checked.
        """
        if self.endpoint is None:
            return
        host, port = self.endpoint
        try:
            with socket.create_connection((host, port), timeout=CONNECT_TIMEOUT):
                pass
        except OSError as err:
            why = "timed out" if isinstance(err, TimeoutError) else (err.strerror or str(err))
            raise ConnectionError(
                f"cannot reach the Ray cluster at --address {self.address!r}: a TCP connection to {host}:{port} "
                f"failed ({why}, {CONNECT_TIMEOUT:g} s at most); is a Ray head node running there?"
            ) from err

    def connect(self) -> bool:
        """Connect to (or start) Ray unless it already runs here; return whether this call did it."""
        ray = self.ray
        if ray.is_initialized():
            return False
        if self.address is None:
            paths = [p for p in sys.path if p and os.path.isdir(p)]
            with _single_machine(ray):
                ray.init(
                    num_cpus=self.workers,
                    include_dashboard=False,
                    log_to_driver=False,
                    runtime_env={"env_vars": {"PYTHONPATH": os.pathsep.join(paths)}},
                    _node_ip_address=LOOPBACK,
                )
            node = ray.util.get_node_ip_address()
            if node != LOOPBACK:  # this Ray would listen on every interface: stop it rather than run
                ray.shutdown()
                raise ExecutorUnavailable(
                    f"the local Ray instance took {node} as its address instead of {LOOPBACK}, so it would "
                    "listen on every network interface; it was stopped (this Ray version ignores "
                    f"{RAY_CLUSTER_ENV}=0)"
                )
        else:
            self.check_address()
            try:
                ray.init(address=self.address, log_to_driver=False)
            except (ConnectionError, RuntimeError, ValueError) as err:
                raise ConnectionError(f"cannot reach the Ray cluster at --address {self.address!r}: {err}") from err
        return True

    def run(self, job: Job, payloads: Sequence[Payload], lost: Lost) -> Iterator[Any]:
        """Yield ``job(p)`` for every payload, in completion order (Ray retries dead workers)."""
        if not payloads:
            return
        ray = self.ray
        started = self.connect()
        try:
            task = ray.remote(num_cpus=1, max_retries=MAX_ATTEMPTS - 1, retry_exceptions=False)(job)
            # A window of tasks in flight (twice the cluster's CPUs): memory stays bounded on a
            # large grid, and an interruption has little to cancel.
            window = 2 * max(1, int(ray.cluster_resources().get("CPU", self.workers)))
            queue = deque(payloads)
            refs: dict[Any, Payload] = {}
            try:
                while queue or refs:
                    while queue and len(refs) < window:
                        payload = queue.popleft()
                        refs[task.remote(payload)] = payload
                    done, _ = ray.wait(list(refs), num_returns=1)
                    for ref in done:
                        payload = refs.pop(ref)
                        try:
                            yield ray.get(ref)
                        except ray.exceptions.RayError as err:  # worker died every time, node lost, ...
                            yield lost(payload, f"{type(err).__name__}: {err}")
            except BaseException:
                for ref in refs:
                    ray.cancel(ref, force=True)
                raise
        finally:
            if started:
                ray.shutdown()


def _parse_address(address: Any) -> tuple[str, int] | None:
    """Return the (host, port) of a ``--address`` to check, None for "auto"; ValueError for anything else."""
    expected = f"--address must be a Ray address: {ADDRESS_FORMS} (e.g. ray://head:10001)"
    if not isinstance(address, str) or not address.strip():
        raise ValueError(f"{expected}, got {address!r}")
    text = address.strip()
    if text == "auto":
        return None
    rest = text.removeprefix("ray://")
    host, sep, port = rest.rpartition(":")
    host = host[1:-1] if host.startswith("[") and host.endswith("]") else host  # [IPv6]:PORT
    if not sep or not host or "/" in rest or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"{expected}, got {address!r}")
    return host, int(port)


@contextmanager
def _single_machine(ray) -> Iterator[None]:
    """Within: Ray takes 127.0.0.1 as this node's address, so its servers bind loopback only.

    Ray reads the switch when it is imported (the environment variable, which the processes it
    starts inherit) and at ``ray.init`` (its module constant, already set if Ray was imported
    earlier); both are put back afterwards, so a later connection to a cluster is not affected.
    """
    from ray._private import ray_constants

    saved_env, saved = os.environ.get(RAY_CLUSTER_ENV), getattr(ray_constants, "ENABLE_RAY_CLUSTER", None)
    os.environ[RAY_CLUSTER_ENV] = "0"
    ray_constants.ENABLE_RAY_CLUSTER = False
    try:
        yield
    finally:
        if saved_env is None:
            os.environ.pop(RAY_CLUSTER_ENV, None)
        else:
            os.environ[RAY_CLUSTER_ENV] = saved_env
        if saved is None:
            del ray_constants.ENABLE_RAY_CLUSTER
        else:
            ray_constants.ENABLE_RAY_CLUSTER = saved


def make_executor(name: str, workers: int = 1, address: str | None = None) -> Executor:
    """Return the executor ``name`` (``--backend``: "local" or "ray"); ``address`` only with "ray"."""
    if name not in EXECUTORS:
        raise ValueError(f"unknown backend {name!r} (where the episodes run); valid: {', '.join(EXECUTORS)}")
    if name == "local":
        if address is not None:
            raise ValueError("--address names a Ray cluster; it needs --backend ray")
        return LocalExecutor(workers)
    return RayExecutor(workers, address)
