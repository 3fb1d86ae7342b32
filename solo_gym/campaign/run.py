"""The run loop of a campaign: the planned episodes not yet stored, run on an executor, each stored as it ends.

An episode is a job (a plain dict, so it crosses to worker processes and Ray), run by
:func:`run_job` on an executor of :mod:`solo_gym.executors` (in-process, local worker processes,
Ray); its record goes to ``results.jsonl`` (or ``errors.jsonl``) of :mod:`solo_gym.campaign.store`
as it arrives. A rerun skips what is stored: this is the resume.
"""

from __future__ import annotations

import logging
import time
import traceback
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from controllers.mpc import register, registration
from solo_gym import interrupts, rollout
from solo_gym.campaign.plan import PlannedEpisode
from solo_gym.campaign.store import RESULTS_FILE, load_records, save_error, save_result
from solo_gym.episodes import EpisodeSpec
from solo_gym.executors import Executor

logger = logging.getLogger(__name__)


def _job_payload(item: PlannedEpisode, keep_series: bool, timing: bool) -> dict[str, Any]:
    payload = {
        "key": item.key,
        "spec": item.spec.to_dict(),
        "variant": item.variant,
        "scenario": item.scenario,
        "case": item.case,
        "keep_series": keep_series,
        "timed": timing,
    }
    if item.base_variant is not None:  # a tuned or policy row: its label is the variant, run on the base's stack
        payload["base_variant"] = item.base_variant
    if item.policy is not None:
        payload["policy"] = item.policy.path
    target = registration(item.base_variant or item.variant)
    if target is not None:  # a registered variant: the worker registers it too (it may not find an entry point)
        payload["mpc_variant"] = target
    return payload


def run_job(payload: dict[str, Any]) -> dict[str, Any]:
    """Run one episode of a campaign (in a worker or in-process) and return its record."""
    spec = EpisodeSpec.from_dict(payload["spec"])
    try:
        if "mpc_variant" in payload:
            register(payload.get("base_variant", payload["variant"]), payload["mpc_variant"])
        result = rollout.run_episode(
            spec,
            payload.get("base_variant", payload["variant"]),
            timing=payload["timed"],
            keep_series=payload["keep_series"],
            policy=payload.get("policy"),
        )
    except Exception as err:  # one failing episode must not lose the others: recorded, reported, retried
        if interrupts.interrupted():  # a Ctrl-C an extension turned into another error: stop, as it asked
            raise KeyboardInterrupt from err
        return {**payload, "error": traceback.format_exc()}
    return {
        **payload,
        "stack_backend": result.backend,
        "metrics": result.metrics,
        "timing_metrics": result.timing,
        "series_arrays": result.series,
    }


def _label(payload: dict[str, Any]) -> str:
    return f"{payload['scenario']}/{payload['case']} {payload['variant']}"


def lost_job(payload: dict[str, Any], why: str) -> dict[str, Any]:
    """Return the error record of an episode given up by the executor (e.g. its worker kept dying)."""
    return {**payload, "error": f"episode given up: {why}"}


@dataclass
class RunCounts:
    """What :func:`run_planned` did."""

    n_planned: int  # distinct episodes (spec x variant)
    n_run: int
    n_skipped: int  # already in results.jsonl
    n_errors: int
    wall_time: float  # seconds


@dataclass
class CampaignOutcome:
    """What a campaign did (:func:`solo_gym.compare.run_compare`, :func:`solo_gym.sweep.run_sweep`): report, counts."""

    report: Path
    n_planned: int  # distinct episodes (spec x variant)
    n_run: int
    n_skipped: int  # already in results.jsonl
    n_errors: int
    wall_time: float  # seconds


def no_series(item: PlannedEpisode) -> bool:
    """Keep no episode's time series."""
    return False


def run_planned(
    out: Path,
    planned: Sequence[PlannedEpisode],
    executor: Executor,
    timing: bool = True,
    progress: bool = True,
    keep_series: Callable[[PlannedEpisode], bool] = no_series,
) -> RunCounts:
    """Run the planned episodes not yet in ``out/results.jsonl`` on ``executor``, storing each as it ends."""
    done = load_records(out)
    jobs: dict[str, dict[str, Any]] = {}
    for item in planned:
        keep = keep_series(item)
        if item.key in jobs:
            jobs[item.key]["keep_series"] |= keep
        elif item.key not in done:
            jobs[item.key] = _job_payload(item, keep, timing)
    distinct = {item.key for item in planned}
    n_skipped = len(distinct) - len(jobs)
    if n_skipped:
        logger.info("%d of %d episodes already in %s: skipped", n_skipped, len(distinct), out / RESULTS_FILE)
    start = time.perf_counter()
    n_errors = 0
    todo = list(jobs.values())
    for record in _execute(todo, executor, progress):
        if "error" in record:
            n_errors += 1
            logger.error(
                "episode %s/%s (%s) failed:\n%s", record["scenario"], record["case"], record["variant"], record["error"]
            )
            save_error(out, record)
        else:
            save_result(out, record)
    wall = time.perf_counter() - start
    return RunCounts(len(distinct), len(todo) - n_errors, n_skipped, n_errors, wall)


def _execute(todo: list[dict[str, Any]], executor: Executor, progress: bool) -> Iterable[dict[str, Any]]:
    from tqdm import tqdm

    bar = tqdm(total=len(todo), desc="episodes", unit="ep", disable=not progress or not todo, dynamic_ncols=True)
    try:
        for record in executor.run(run_job, todo, lost_job):
            bar.set_postfix_str(_label(record), refresh=False)
            yield record
            bar.update()
    finally:
        bar.close()
