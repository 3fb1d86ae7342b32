"""Run a sweep into its output folder (resuming there) on a backend, then write its report."""

from __future__ import annotations

import os

from solo_gym.campaign.plan import TunedRow, check_output_dir, describe_override
from solo_gym.campaign.run import CampaignOutcome, run_planned
from solo_gym.campaign.store import load_records
from solo_gym.executors import make_executor
from solo_gym.sweep.grid import Grid
from solo_gym.sweep.plan import plan_sweep
from solo_gym.sweep.report import SweepRunInfo, write_sweep_report

SweepOutcome = CampaignOutcome  # what run_sweep did: its report and episode counts


def run_sweep(
    out: str | os.PathLike,
    grids: list[Grid],
    variants: list[str],
    seeds: int,
    scenario: str = "walk",
    duration: float | None = None,
    workers: int = 1,
    backend: str = "local",
    address: str | None = None,
    timing: bool = True,
    progress: bool = True,
    command_line: str | None = None,
    sensors: str = "solo12",
    tuned: list[TunedRow] | tuple[TunedRow, ...] = (),
    first_seed: int = 0,
) -> SweepOutcome:
    """Run every (grid cell, seed, row) not yet in ``out/results.jsonl``, then write ``out/report.md``.

    Rows: the ``variants``, then the ``tuned`` rows (e.g. ``tuned_row("linear@foothold_map=1")``).
    Seeds: first_seed..first_seed+seeds-1. The episodes keep their metrics only (no time series).
    ``backend``: "local" (``workers`` processes) or "ray" (a local Ray instance of ``workers``
    CPUs, or the cluster at ``address``). ``sensors``: "solo12" (seeded noise and IMU tilt, the
    default) or "ideal".
    """
    planned = plan_sweep(grids, variants, seeds, scenario, duration, sensors, tuned, first_seed)
    executor = make_executor(backend, workers, address)
    out = check_output_dir(out)
    counts = run_planned(out, planned, executor, timing, progress)  # metrics only, no time series
    rows = [*variants, *(row.label for row in tuned)]
    described = tuple(
        f"{row.label}: the {row.base} stack with {', '.join(describe_override(n, v) for n, v in row.overrides)}."
        for row in tuned
    )
    run = SweepRunInfo(
        scenario,
        seeds,
        backend,
        workers,
        counts.wall_time,
        counts.n_run,
        counts.n_skipped,
        command_line,
        sensors,
        first_seed,
        described,
    )
    report = write_sweep_report(out, grids, planned, load_records(out), rows, run)
    return SweepOutcome(report, counts.n_planned, counts.n_run, counts.n_skipped, counts.n_errors, counts.wall_time)
