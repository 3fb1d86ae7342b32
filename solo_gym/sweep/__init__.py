"""Sweep episode and controller parameters over grids and find where each MPC variant breaks.

``solo-gym sweep --variants linear,footsteps --seeds 3 --param payload=0:3:0.5 --out runs/sw``
runs every cell of the grid (a combination of parameter values) x seed x variant as paired
episodes — the same seeded episode for every variant — and writes, like ``compare``::

    DIR/results.jsonl     one line per finished episode, appended as it ends (a rerun resumes)
    DIR/errors.jsonl      episodes that raised (retried by a rerun)
    DIR/report.md         reading, per grid its maps, breaking points and cells
    DIR/GRID_*.png        heat-maps: survival (fields crossed), tracking error, paired differences

Rows are MPC variants and tuned rows (``--tuned linear@foothold_map=1``); ``--scenario stones``
or ``gaps`` walks the comparison's fields, a cell changing the field (``gap``, ``stone_size``,
...), the walk's ``speed`` or the foothold map's error (``map_error``), and counts the fields
crossed instead of the episodes survived.

One trade per module: :mod:`~solo_gym.sweep.grid` (parameters, ``--param`` and TOML grids,
checks), :mod:`~solo_gym.sweep.plan` (cells to episode specs), :mod:`~solo_gym.sweep.stats`
(survival, tracking error, paired differences, breaking points), :mod:`~solo_gym.sweep.plots`,
:mod:`~solo_gym.sweep.report`, :mod:`~solo_gym.sweep.run`. Planning rows, running, storing and
resuming are the campaign's (:mod:`solo_gym.campaign`), as for a comparison, on an executor of
:mod:`solo_gym.executors` (local processes or Ray).
"""

from solo_gym.sweep.grid import MAX_CELLS, PARAMETER_NAMES, PARAMETERS, Grid, build_grids, load_grid_file, parse_param
from solo_gym.sweep.plan import SWEEP_SCENARIOS, cell_spec, map_error, plan_sweep
from solo_gym.sweep.run import SweepOutcome, run_sweep
from solo_gym.sweep.stats import BreakingPoint, breaking_point, breaking_points, outcome_of

__all__ = [
    "MAX_CELLS",
    "PARAMETERS",
    "PARAMETER_NAMES",
    "SWEEP_SCENARIOS",
    "BreakingPoint",
    "Grid",
    "SweepOutcome",
    "breaking_point",
    "breaking_points",
    "build_grids",
    "cell_spec",
    "load_grid_file",
    "map_error",
    "outcome_of",
    "parse_param",
    "plan_sweep",
    "run_sweep",
]
