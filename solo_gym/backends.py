"""Where the episodes of ``compare`` and ``sweep`` run: in-process, a local process pool, or Ray.

A backend maps a job function over payloads (plain JSON-like dicts) and yields each result as it
finishes, in completion order; the caller stores it at once, so an interrupted run loses only the
episodes in flight. The job function must be importable (a module-level function) and deterministic
in its payload: an episode gives the same record wherever it runs.

- :class:`LocalBackend`: ``workers`` processes of the "spawn" context (one worker: in-process).
  At most ``workers`` jobs are in flight. A worker that dies (killed, out of memory) breaks the
  pool: the jobs in flight then are rerun one at a time, each in a pool of its own (so the one
  that kills its worker is found), up to :data:`MAX_ATTEMPTS` times; the others go on in a new pool.
- :class:`RayBackend`: ``ray.remote`` tasks on a local Ray instance of ``workers`` CPUs, or on
  the running cluster at ``address``. Ray resubmits a task whose worker died
  (``max_retries``); its workers import this same source tree on a local instance (the driver's
  ``sys.path`` is handed to them, as the spawn pool does), the installed package on a cluster.

A payload given up on (its worker died every time) comes back as ``lost(payload, message)``.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import sys
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Protocol

logger = logging.getLogger(__name__)

BACKEND_NAMES = ("local", "ray")
MAX_ATTEMPTS = 3  # runs of one job whose worker died, before it is given up (recorded as an error)
RAY_INSTALL_HINT = "pip install 'solo-gym[ray]'"

Payload = dict[str, Any]
Job = Callable[[Payload], Any]
Lost = Callable[[Payload, str], Any]


class Backend(Protocol):
    """Runs jobs; yields their results as they finish."""

    name: str
    workers: int

    def run(self, job: Job, payloads: Sequence[Payload], lost: Lost) -> Iterator[Any]:
        """Yield ``job(p)`` for every payload, in completion order (``lost(p, why)`` for a job given up)."""
        ...


def _worker_init() -> None:
    logging.basicConfig(level=logging.WARNING)


class LocalBackend:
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
            yield from self._pool_run(job, queue, suspects)
            if suspects:
                logger.warning("a worker process died: rerunning its %d episode(s) one at a time", len(suspects))
            for payload in suspects:
                yield self._alone(job, payload, lost)

    def _pool_run(self, job: Job, queue: deque[Payload], suspects: list[Payload]) -> Iterator[Any]:
        """Run jobs from ``queue`` (at most ``workers`` in flight) until it is empty or the pool breaks.

        The jobs in flight when a worker died go to ``suspects``; the others stay queued.
        """
        # concurrent.futures rather than multiprocessing.Pool: a worker that dies raises
        # BrokenProcessPool here instead of hanging the run.
        with _pool(self.workers) as pool:
            in_flight: dict[Future, Payload] = {}
            try:
                while queue or in_flight:
                    while queue and len(in_flight) < self.workers and not suspects:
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
        raise ImportError(f"the Ray backend needs Ray: {RAY_INSTALL_HINT} ({err})") from err
    return ray


class RayBackend:
    """Jobs as Ray tasks: on a local instance of ``workers`` CPUs, or on the cluster at ``address``."""

    name = "ray"

    def __init__(self, workers: int = 1, address: str | None = None) -> None:
        self.workers = _check_workers(workers)
        if address is not None and (not isinstance(address, str) or not address.strip()):
            raise ValueError(f"--address must be a Ray address like 'auto' or 'ray://HOST:10001', got {address!r}")
        self.address = address
        self.ray = import_ray()

    def connect(self) -> bool:
        """Connect to (or start) Ray unless it already runs here; return whether this call did it."""
        ray = self.ray
        if ray.is_initialized():
            return False
        if self.address is None:
            paths = [p for p in sys.path if p and os.path.isdir(p)]
            ray.init(
                num_cpus=self.workers,
                include_dashboard=False,
                log_to_driver=False,
                runtime_env={"env_vars": {"PYTHONPATH": os.pathsep.join(paths)}},
            )
        else:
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


def make_backend(name: str, workers: int = 1, address: str | None = None) -> Backend:
    """Return the backend ``name`` ("local" or "ray"); ``address`` only with "ray"."""
    if name not in BACKEND_NAMES:
        raise ValueError(f"unknown backend {name!r}; valid: {', '.join(BACKEND_NAMES)}")
    if name == "local":
        if address is not None:
            raise ValueError("--address names a Ray cluster; it needs --backend ray")
        return LocalBackend(workers)
    return RayBackend(workers, address)
