"""A campaign: planned episodes run on an executor into an output folder, resumed there, then reported.

The comparison (:mod:`solo_gym.compare`) and the sweep (:mod:`solo_gym.sweep`) are two front ends
on this layer: each plans its episodes (scenario case or grid cell x seed x row) as
:class:`~solo_gym.campaign.plan.PlannedEpisode` and writes its own report; what lies between is
shared. One trade per module, in the order of a run:

- :mod:`~solo_gym.campaign.plan`: the planned episode, the rows beside the MPC variants (tuned and
  footstep-policy rows), the checks before a run (names, variants, the output folder);
- :mod:`~solo_gym.campaign.run`: the run loop, the planned episodes not yet stored run on an
  executor of :mod:`solo_gym.executors`, each stored as it ends (a rerun resumes);
- :mod:`~solo_gym.campaign.store`: ``results.jsonl``, ``errors.jsonl``, ``series/*.npz``;
- :mod:`~solo_gym.campaign.cells`: the planned episodes grouped into cells, the records' metrics;
- :mod:`~solo_gym.campaign.markdown`, :mod:`~solo_gym.campaign.figures`: what the reports share.
"""

from solo_gym.campaign.cells import Cell, CellKey, Records, group_cells, metric
from solo_gym.campaign.plan import PlannedEpisode, PolicyRow, TunedRow, check_output_dir, tuned_row
from solo_gym.campaign.run import CampaignOutcome, RunCounts, run_job, run_planned
from solo_gym.campaign.store import ERRORS_FILE, RESULTS_FILE, SERIES_DIR, load_records, load_series

__all__ = [
    "ERRORS_FILE",
    "RESULTS_FILE",
    "SERIES_DIR",
    "CampaignOutcome",
    "Cell",
    "CellKey",
    "PlannedEpisode",
    "PolicyRow",
    "Records",
    "RunCounts",
    "TunedRow",
    "check_output_dir",
    "group_cells",
    "load_records",
    "load_series",
    "metric",
    "run_job",
    "run_planned",
    "tuned_row",
]
