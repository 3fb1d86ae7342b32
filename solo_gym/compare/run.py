"""Run the planned episodes, in-process or in a pool of worker processes, and store each as it ends."""

from __future__ import annotations

import logging
import multiprocessing
import os
import time
import traceback
from collections.abc import Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from solo_gym import episodes
from solo_gym.compare.plan import PlannedEpisode, check_output_dir, keeps_series, plan_episodes
from solo_gym.compare.report import RunInfo, write_report
from solo_gym.compare.store import RESULTS_FILE, load_records, save_error, save_result
from solo_gym.episodes import EpisodeSpec

logger = logging.getLogger(__name__)


def _job_payload(item: PlannedEpisode, keep_series: bool, timing: bool) -> dict[str, Any]:
    return {
        "key": item.key,
        "spec": item.spec.to_dict(),
        "variant": item.variant,
        "scenario": item.scenario,
        "case": item.case,
        "keep_series": keep_series,
        "timed": timing,
    }


def run_job(payload: dict[str, Any]) -> dict[str, Any]:
    """Run one episode of a comparison (in a worker or in-process) and return its record."""
    spec = EpisodeSpec.from_dict(payload["spec"])
    try:
        result = episodes.run_episode(
            spec, payload["variant"], timing=payload["timed"], keep_series=payload["keep_series"]
        )
    except Exception:  # one failing episode must not lose the others: recorded, reported, retried
        return {**payload, "error": traceback.format_exc()}
    return {
        **payload,
        "metrics": result.metrics,
        "timing_metrics": result.timing,
        "series_arrays": result.series,
    }


def _label(payload: dict[str, Any]) -> str:
    return f"{payload['scenario']}/{payload['case']} {payload['variant']}"


def _worker_init() -> None:
    logging.basicConfig(level=logging.WARNING)


@dataclass
class CompareOutcome:
    """What :func:`run_compare` did."""

    report: Path
    n_planned: int  # distinct episodes (spec x variant)
    n_run: int
    n_skipped: int  # already in results.jsonl
    n_errors: int
    wall_time: float  # seconds


def run_compare(
    out: str | os.PathLike,
    scenarios: Sequence[str],
    variants: Sequence[str],
    seeds: int,
    workers: int = 1,
    duration: float | None = None,
    push_forces: Sequence[float] | None = None,
    timing: bool = True,
    progress: bool = True,
    command_line: str | None = None,
) -> CompareOutcome:
    """Run the comparison into ``out`` (skipping finished episodes), then write the report."""
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    out = check_output_dir(out)
    planned = plan_episodes(scenarios, variants, seeds, duration, push_forces)
    done = load_records(out)
    jobs: dict[str, dict[str, Any]] = {}
    for item in planned:
        keep = keeps_series(item)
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
    for record in _execute(todo, workers, progress):
        if "error" in record:
            n_errors += 1
            logger.error(
                "episode %s/%s (%s) failed:\n%s", record["scenario"], record["case"], record["variant"], record["error"]
            )
            save_error(out, record)
        else:
            save_result(out, record)
    wall = time.perf_counter() - start
    run = RunInfo(seeds, workers, wall, len(todo) - n_errors, n_skipped, command_line)
    report = write_report(out, planned, load_records(out), variants, run)
    return CompareOutcome(report, len(distinct), len(todo) - n_errors, n_skipped, n_errors, wall)


def _execute(todo: list[dict[str, Any]], workers: int, progress: bool) -> Iterable[dict[str, Any]]:
    from tqdm import tqdm

    bar = tqdm(total=len(todo), desc="episodes", unit="ep", disable=not progress or not todo, dynamic_ncols=True)
    try:
        if workers == 1 or len(todo) <= 1:
            for payload in todo:
                bar.set_postfix_str(_label(payload), refresh=False)
                yield run_job(payload)
                bar.update()
            return
        # concurrent.futures rather than multiprocessing.Pool: a worker that dies (e.g. killed,
        # or unable to import) raises BrokenProcessPool here instead of hanging the run.
        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(
            max_workers=min(workers, len(todo)), mp_context=context, initializer=_worker_init
        ) as pool:
            futures = [pool.submit(run_job, payload) for payload in todo]
            try:
                for future in as_completed(futures):
                    record = future.result()
                    bar.set_postfix_str(_label(record), refresh=False)
                    yield record
                    bar.update()
            except BaseException:
                for future in futures:
                    future.cancel()
                raise
    finally:
        bar.close()
