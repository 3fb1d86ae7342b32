"""Compare the MPC variants on identical seeded episodes and write a report.

Layout of an output directory::

    DIR/results.jsonl     one line per finished episode (spec, variant, metrics, timing), appended
                          as each episode finishes: an interrupted run loses nothing, and a rerun
                          skips the episodes already there (same spec and variant)
    DIR/errors.jsonl      episodes that raised (retried by a rerun)
    DIR/series/KEY.npz    per-step time series of the episodes the plots need
    DIR/report.md         tables per scenario and variant, paired differences, a short reading
    DIR/*.png             the plots the report shows
    DIR/recordings/SCENARIO/CASE_seedK.rrd
                          with ``--record``: every row of a case and seed in one Rerun recording

Episodes are paired: every variant runs the same :class:`~solo_gym.episodes.EpisodeSpec` list,
so the statistics compare variants on identical seeds (paired differences). Workers are
processes of the "spawn" context; an episode's result does not depend on where it ran.

The comparison is a front end on the campaign layer (:mod:`solo_gym.campaign`: the planned
episode and its rows, the run loop over an executor, the store, resume), as the sweep is. Rerunning
a finished comparison runs nothing and writes the report again from ``results.jsonl``.

One trade per module, in the order of a run:

- :mod:`~solo_gym.compare.plan`: which episodes run (scenario case x seed x variant);
- :mod:`~solo_gym.compare.run`: plans, runs them on the campaign's loop, writes the report;
- :mod:`~solo_gym.compare.stats`: the numbers (estimates, paired differences, push survival), the
  report's whole-comparison statistics computed once (:func:`~solo_gym.compare.stats.comparison_stats`);
- :mod:`~solo_gym.compare.report`, :mod:`~solo_gym.compare.reading`: the Markdown and its prose;
- :mod:`~solo_gym.compare.plots`: the figures;
- :mod:`~solo_gym.compare.record`: chosen cases re-run into paired Rerun recordings.

:mod:`~solo_gym.compare.store` names the campaign's store (:mod:`solo_gym.campaign.store`) here too.
"""

from solo_gym.compare.plan import (
    VARIANT_NAMES,
    PlannedEpisode,
    PolicyRow,
    TunedRow,
    check_output_dir,
    check_variant_available,
    parse_names,
    plan_episodes,
    policy_label,
    policy_rows,
    tuned_row,
)
from solo_gym.compare.record import RECORDINGS_DIR, RecordOutcome, parse_record_cases, record_cases
from solo_gym.compare.report import REPORT_FILE, RunInfo, command_line, policy_pairing, write_report
from solo_gym.compare.run import CompareOutcome, run_compare, run_job
from solo_gym.compare.store import ERRORS_FILE, RESULTS_FILE, SERIES_DIR, SeriesError, load_records, load_series
from solo_gym.episodes import HOLD_WINDOWS, SCENARIO_NAMES

__all__ = [
    "ERRORS_FILE",
    "HOLD_WINDOWS",
    "RECORDINGS_DIR",
    "REPORT_FILE",
    "RESULTS_FILE",
    "SCENARIO_NAMES",
    "SERIES_DIR",
    "VARIANT_NAMES",
    "CompareOutcome",
    "PlannedEpisode",
    "PolicyRow",
    "RecordOutcome",
    "TunedRow",
    "RunInfo",
    "SeriesError",
    "check_output_dir",
    "check_variant_available",
    "command_line",
    "load_records",
    "load_series",
    "parse_names",
    "parse_record_cases",
    "plan_episodes",
    "policy_label",
    "policy_pairing",
    "policy_rows",
    "record_cases",
    "run_compare",
    "run_job",
    "tuned_row",
    "write_report",
]
