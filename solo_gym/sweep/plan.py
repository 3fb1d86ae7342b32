"""Plan a sweep: one :class:`~solo_gym.episodes.EpisodeSpec` per (grid cell, seed), run by every variant.

A cell's spec is the base scenario's with the cell's parameters applied
(:func:`cell_spec`); parameters a grid does not vary keep the scenario's values. The planned
episodes are :class:`~solo_gym.compare.plan.PlannedEpisode` (scenario: the grid's name, case:
the cell's name), so they run, store and resume exactly as a comparison's.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace

from solo_gym.compare.plan import PlannedEpisode
from solo_gym.episodes import (
    PAPER_DURATION,
    PUSH_CYCLE,
    PUSH_DIRECTION,
    PUSH_DURATION,
    PUSH_EPISODE,
    EpisodeSpec,
    Push,
    Terrain,
    check_sensors,
    walk_ramp_end,
    with_sensors,
)
from solo_gym.perturbations import ExtraMass
from solo_gym.sweep.grid import Grid, cell_name, check_grid_name

SWEEP_SCENARIOS = ("walk", "straight", "s-turn")
SPEED_HOLD = 2.0  # seconds a swept walk speed is held after its ramp


def _duration(scenario: str, cell: Mapping[str, float], duration: float | None) -> float:
    if duration is not None:
        return float(duration)
    if scenario != "walk":
        return PAPER_DURATION
    # A walk lasts as the push scenario's (a push at its latest phase, then the recovery), longer
    # when a faster walk needs its ramp and a hold.
    return round(max(PUSH_EPISODE, walk_ramp_end(cell.get("speed")) + SPEED_HOLD), 6)


def cell_spec(
    scenario: str, cell: Mapping[str, float], seed: int, duration: float | None = None, sensors: str = "solo12"
) -> EpisodeSpec:
    """Return the episode of ``scenario`` with the cell's parameters, for ``seed``, read through ``sensors``.

    ``duration`` (s) replaces the scenario's (walk: the push scenario's episode, longer for a
    fast walk; straight, s-turn: 11 s); ``sensors`` as :func:`solo_gym.episodes.with_sensors`.
    Raises ValueError for a combination the scenario cannot run (e.g. ``speed`` outside the walk,
    a push after the episode's end).
    """
    if scenario not in SWEEP_SCENARIOS:
        raise ValueError(f"unknown sweep scenario {scenario!r}; valid: {', '.join(SWEEP_SCENARIOS)}")
    if "speed" in cell and scenario != "walk":
        raise ValueError(f"speed sets the walk's plateau; it needs --scenario walk, got {scenario!r}")
    spec = EpisodeSpec(seed=seed, command=scenario, duration=_duration(scenario, cell, duration))
    changes: dict = {}
    if "friction" in cell:
        changes["friction"] = cell["friction"]
    if cell.get("payload", 0.0) > 0:
        changes["masses"] = (ExtraMass(cell["payload"], (cell.get("payload_x", 0.0), 0.0, 0.0)),)
    if cell.get("roughness", 0.0) > 0:
        changes["terrain"] = Terrain("bumpy", seed=seed, amplitude=cell["roughness"])
    if cell.get("push_force", 0.0) > 0:
        push = Push(
            force=cell["push_force"],
            direction=cell.get("push_direction", PUSH_DIRECTION),
            duration=PUSH_DURATION,
            phase=int(cell.get("push_phase", 0)),
            cycle=PUSH_CYCLE,
        )
        changes["pushes"] = (push,)
    for name in ("speed", "latency", "k_feedback"):
        if name in cell:
            changes[name] = cell[name]
    try:
        return with_sensors(replace(spec, **changes), sensors)
    except ValueError as err:
        raise ValueError(f"cell {cell_name(cell)} of the {scenario!r} scenario: {err}") from None


def plan_sweep(
    grids: Sequence[Grid],
    variants: Sequence[str],
    seeds: int,
    scenario: str = "walk",
    duration: float | None = None,
    sensors: str = "solo12",
) -> list[PlannedEpisode]:
    """Return every (grid, cell, seed, variant) of a sweep; seeds are 0..seeds-1; ``sensors`` as :func:`cell_spec`."""
    if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1:
        raise ValueError(f"the number of seeds must be an integer >= 1, got {seeds!r}")
    if not variants:
        raise ValueError("a sweep needs at least one variant")
    check_sensors(sensors)
    names = [check_grid_name(g.name) for g in grids]
    if len(set(names)) != len(names):
        raise ValueError(f"grid names must differ, got {names}")
    planned = []
    for grid in grids:
        for cell in grid.cells():
            case = cell_name(cell)
            for seed in range(seeds):
                spec = cell_spec(scenario, cell, seed, duration, sensors)
                planned.extend(PlannedEpisode(grid.name, case, seed, spec, v) for v in variants)
    return planned
