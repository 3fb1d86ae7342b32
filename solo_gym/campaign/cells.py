"""The cells of a campaign: its planned episodes grouped by (scenario, case, row), and their records' metrics.

A *cell* is the planned episodes of one (scenario, case, variant), in seed order; the cells of one
(scenario, case) hold the same seeded episodes for each row, so differences between rows are paired.
The records are those of :func:`solo_gym.campaign.store.load_records`, by key.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from solo_gym.campaign.plan import PlannedEpisode

CellKey = tuple[str, str, str]  # (scenario, case, variant)
Records = Mapping[str, Mapping[str, Any]]  # finished episodes by key, as in results.jsonl


def metric(record: Mapping[str, Any], name: str) -> Any:
    """Return a metric of a record: deterministic metrics first, then wall-clock timing (None if absent)."""
    if name in record["metrics"]:
        return record["metrics"][name]
    return (record.get("timing_metrics") or {}).get(name)


def as_number(value: Any) -> float | None:
    """Return a stored metric as a float (None stays None)."""
    return None if value is None else float(value)


class Cell:
    """The planned episodes of one (scenario, case, variant), in seed order."""

    def __init__(self, items: Iterable[PlannedEpisode]) -> None:
        self.items = sorted(items, key=lambda i: i.seed)

    @property
    def keys(self) -> list[str]:
        """Return the result keys, in seed order."""
        return [i.key for i in self.items]

    def values(self, records: Records, name: str) -> list[float | None]:
        """Return a metric per seed (None where the episode has not finished or lacks it)."""
        return [as_number(metric(records[k], name)) if k in records else None for k in self.keys]

    def finished(self, records: Records) -> int:
        """Return how many of the episodes have finished."""
        return sum(k in records for k in self.keys)

    def falls(self, records: Records) -> int:
        """Return how many of the finished episodes fell."""
        return sum(bool(metric(records[k], "fell")) for k in self.keys if k in records)


def group_cells(planned: Iterable[PlannedEpisode]) -> dict[CellKey, Cell]:
    """Return the cells of the planned episodes, in planning order."""
    groups: dict[CellKey, list[PlannedEpisode]] = {}
    for item in planned:
        groups.setdefault((item.scenario, item.case, item.variant), []).append(item)
    return {k: Cell(v) for k, v in groups.items()}


def row_bases(cells: Mapping[CellKey, Cell]) -> dict[str, str]:
    """Return the base MPC variant of each tuned or policy row (as planned), by row label."""
    return {v: c.items[0].base_variant for (_, _, v), c in cells.items() if c.items and c.items[0].base_variant}


def seeds_per_case(cells: Mapping[CellKey, Cell]) -> int:
    """Return the largest number of seeds of a cell (0 without cells)."""
    return max((len(c.keys) for c in cells.values()), default=0)


def variant_pairs(variants: Sequence[str]) -> list[tuple[str, str]]:
    """Return every (a, b) of two variants, a before b in the given order."""
    return [(a, b) for i, a in enumerate(variants) for b in variants[i + 1 :]]
