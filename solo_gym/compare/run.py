"""Run a comparison: plan its episodes, run them on the campaign's loop, write the report."""

from __future__ import annotations

import os
from collections.abc import Sequence

from solo_gym.campaign.run import (  # noqa: F401  (the campaign's, named here too)
    CampaignOutcome,
    RunCounts,
    lost_job,
    run_job,
    run_planned,
)
from solo_gym.campaign.store import load_records
from solo_gym.compare.plan import PolicyRow, TunedRow, check_output_dir, keeps_series, plan_episodes
from solo_gym.compare.report import RunInfo, write_report
from solo_gym.executors import make_executor

CompareOutcome = CampaignOutcome  # what run_compare did: its report and episode counts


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
    backend: str = "local",
    address: str | None = None,
    policies: Sequence[PolicyRow] = (),
    sensors: str = "solo12",
    tuned: Sequence[TunedRow] = (),
) -> CampaignOutcome:
    """Run the comparison into ``out`` (skipping finished episodes), then write the report.

    ``policies``: footstep-policy rows (:func:`~solo_gym.compare.plan.policy_rows`), run on the
    same episodes as the variants and reported as rows of their own, next to their base variant;
    ``tuned``: variants with changed stack settings (:func:`~solo_gym.compare.plan.tuned_row`),
    rows of their own too. ``sensors``: "solo12" (seeded noise and IMU tilt) or "ideal".

    ``backend``: "local" (``workers`` processes) or "ray" (a local Ray instance of ``workers``
    CPUs, or the cluster at ``address``); the records are the same (:mod:`solo_gym.executors`).
    """
    executor = make_executor(backend, workers, address)
    out = check_output_dir(out)
    planned = plan_episodes(scenarios, variants, seeds, duration, push_forces, policies, sensors, tuned)
    counts = run_planned(out, planned, executor, timing, progress, keeps_series)
    run = RunInfo(
        seeds,
        workers,
        counts.wall_time,
        counts.n_run,
        counts.n_skipped,
        command_line,
        tuple(policies),
        sensors,
        tuple(tuned),
    )
    rows = [*variants, *(row.label for row in tuned), *(row.label for row in policies)]
    report = write_report(out, planned, load_records(out), rows, run)
    return CampaignOutcome(report, counts.n_planned, counts.n_run, counts.n_skipped, counts.n_errors, counts.wall_time)
