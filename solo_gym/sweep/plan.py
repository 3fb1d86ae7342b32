"""Plan a sweep: one :class:`~solo_gym.episodes.EpisodeSpec` per (grid cell, seed), run by every row.

A cell's spec is the base scenario's with the cell's parameters applied
(:func:`cell_spec`); parameters a grid does not vary keep the scenario's values. The rows are
MPC variants and tuned rows (``VARIANT@NAME=VALUE``, :func:`solo_gym.campaign.plan.tuned_row`, e.g.
``linear@foothold_map=1``). The planned episodes are
:class:`~solo_gym.campaign.plan.PlannedEpisode` (scenario: the grid's name, case: the cell's
name), so they run, store and resume exactly as a comparison's.

The field scenarios (``stones``, ``gaps``) are the comparison's walk through the headline field;
a cell may change the field (``gap``, ``spacing``, ``stone_size``, ``jitter``: the field is laid
out from the cell's values, or refused with the reason), the walk's ``speed`` (the episode lasts
until the command has the base past the field) and, on rows with the foothold map, the map's
error ``map_error``: a shift of that many metres in frame h, in a direction drawn from the seed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import replace

import numpy as np

from solo_gym.campaign.plan import PlannedEpisode, TunedRow, tuned_spec
from solo_gym.episodes import (
    FIELD_PARAMS,
    PAPER_DURATION,
    PUSH_CYCLE,
    PUSH_DIRECTION,
    PUSH_DURATION,
    PUSH_EPISODE,
    EpisodeSpec,
    Push,
    Terrain,
    check_sensors,
    field_spec,
    walk_ramp_end,
    with_sensors,
)
from solo_gym.perturbations import ExtraMass
from solo_gym.sweep.grid import Grid, cell_name, check_grid_name
from solo_gym.terrain import FIELD_KINDS

SWEEP_SCENARIOS = ("walk", "straight", "s-turn", *FIELD_KINDS)
SPEED_SCENARIOS = ("walk", *FIELD_KINDS)  # scenarios whose walk's plateau ``speed`` sets
SPEED_HOLD = 2.0  # seconds a swept walk speed is held after its ramp
FIELD_AXES = ("gap", "spacing", "stone_size", "jitter")  # parameters of a field's layout
MAP_ERROR_STREAM = 22  # seed stream of the map error's direction (the fields use 20 and 21)


def _duration(scenario: str, cell: Mapping[str, float], duration: float | None) -> float:
    if duration is not None:
        return float(duration)
    if scenario != "walk":
        return PAPER_DURATION
    # A walk lasts as the push scenario's (a push at its latest phase, then the recovery), longer
    # when a faster walk needs its ramp and a hold.
    return round(max(PUSH_EPISODE, walk_ramp_end(cell.get("speed")) + SPEED_HOLD), 6)


def map_error(magnitude: float, seed: int) -> tuple[float, float] | None:
    """Return the foothold map's shift (dx, dy), m in frame h, of ``magnitude`` m in the direction of ``seed``.

    The direction is uniform in [0, 2π) from ``np.random.default_rng([seed, MAP_ERROR_STREAM])``;
    None for a magnitude of 0 (the map as it is).
    """
    if magnitude == 0:
        return None
    angle = np.random.default_rng([int(seed), MAP_ERROR_STREAM]).uniform(0.0, 2.0 * math.pi)
    return (round(magnitude * math.cos(angle), 12), round(magnitude * math.sin(angle), 12))


def _either(names: Sequence[str]) -> str:
    return " or ".join(names) if len(names) < 3 else f"{', '.join(names[:-1])} or {names[-1]}"


def check_axes(scenario: str, names: Sequence[str]) -> None:
    """Raise ValueError if ``scenario`` cannot vary one of the parameters ``names``."""
    if scenario not in SWEEP_SCENARIOS:
        raise ValueError(f"unknown sweep scenario {scenario!r}; valid: {', '.join(SWEEP_SCENARIOS)}")
    for name in names:
        if name in FIELD_AXES and name not in FIELD_PARAMS.get(scenario, ()):
            kinds = [kind for kind, params in FIELD_PARAMS.items() if name in params]
            raise ValueError(
                f"{name} is a parameter of the {' and '.join(kinds)} field{'s' if len(kinds) > 1 else ''}; "
                f"it needs --scenario {_either(kinds)}, got {scenario!r}"
            )
        if name == "map_error" and scenario not in FIELD_KINDS:
            raise ValueError(
                f"map_error shifts a field's foothold map; it needs --scenario stones or gaps, got {scenario!r}"
            )
        if name == "roughness" and scenario in FIELD_KINDS:
            raise ValueError(f"roughness lays bumpy ground; the {scenario!r} scenario walks on its field")
        if name == "speed" and scenario not in SPEED_SCENARIOS:
            raise ValueError(
                f"speed sets the walk's plateau; it needs --scenario {_either(SPEED_SCENARIOS)}, got {scenario!r}"
            )


def _base_spec(scenario: str, cell: Mapping[str, float], seed: int, duration: float | None) -> EpisodeSpec:
    if scenario in FIELD_KINDS:
        params = {name: cell[name] for name in FIELD_AXES if name in cell}
        return field_spec(scenario, seed, duration, cell.get("speed"), **params)
    return EpisodeSpec(seed=seed, command=scenario, duration=_duration(scenario, cell, duration))


def cell_spec(
    scenario: str,
    cell: Mapping[str, float],
    seed: int,
    duration: float | None = None,
    sensors: str = "solo12",
    overrides: Sequence[tuple[str, float]] = (),
) -> EpisodeSpec:
    """Return the episode of ``scenario`` with the cell's parameters, for ``seed``, read through ``sensors``.

    ``duration`` (s) replaces the scenario's (walk: the push scenario's episode, longer for a
    fast walk; straight, s-turn: 11 s; stones, gaps: until the command has the base past the
    field); ``sensors`` as :func:`solo_gym.episodes.with_sensors`; ``overrides``: a tuned row's
    settings (:class:`solo_gym.campaign.plan.TunedRow`). Raises ValueError for a combination the
    scenario cannot run (e.g. ``speed`` outside a walk, a field that cannot be laid out, a push
    after the episode's end, a map error on a row without the map).
    """
    check_axes(scenario, list(cell))
    try:
        spec = _base_spec(scenario, cell, seed, duration)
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
        spec = tuned_spec(replace(spec, **changes), overrides)
        if "map_error" in cell:
            if not spec.foothold_map:
                raise ValueError(
                    "map_error shifts the foothold map: it needs a row with the map, e.g. linear@foothold_map=1"
                )
            spec = replace(spec, map_error=map_error(cell["map_error"], seed))
        return with_sensors(spec, sensors)
    except ValueError as err:
        raise ValueError(f"cell {cell_name(cell)} of the {scenario!r} scenario: {err}") from None


def plan_sweep(
    grids: Sequence[Grid],
    variants: Sequence[str],
    seeds: int,
    scenario: str = "walk",
    duration: float | None = None,
    sensors: str = "solo12",
    tuned: Sequence[TunedRow] = (),
    first_seed: int = 0,
) -> list[PlannedEpisode]:
    """Return every (grid, cell, seed, row) of a sweep: the variants, then the tuned rows.

    Seeds are first_seed..first_seed+seeds-1; ``sensors`` as :func:`cell_spec`. Every check runs
    before the first episode is planned: a grid axis the scenario cannot vary, a map error on a
    row without the map, a cell whose episode cannot be built raise ValueError.
    """
    if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1:
        raise ValueError(f"the number of seeds must be an integer >= 1, got {seeds!r}")
    if isinstance(first_seed, bool) or not isinstance(first_seed, int) or first_seed < 0:
        raise ValueError(f"the first seed must be an integer >= 0, got {first_seed!r}")
    labels = [*variants, *(row.label for row in tuned)]
    if not labels:
        raise ValueError("a sweep needs at least one row: a variant or a tuned row")
    if len(set(labels)) != len(labels):
        raise ValueError(f"two rows of the sweep have the same label: {labels}")
    check_sensors(sensors)
    names = [check_grid_name(g.name) for g in grids]
    if len(set(names)) != len(names):
        raise ValueError(f"grid names must differ, got {names}")
    for grid in grids:
        check_axes(scenario, grid.names)
        if "map_error" in grid.names:
            blind = [*variants, *(r.label for r in tuned if ("foothold_map", 1.0) not in r.overrides)]
            if blind:
                raise ValueError(
                    f"grid {grid.name!r}: map_error shifts the foothold map, so every row needs it "
                    f"(e.g. --tuned linear@foothold_map=1); rows without: {', '.join(blind)}"
                )
    rows = [(v, v, ()) for v in variants] + [(r.label, r.base, r.overrides) for r in tuned]
    planned = []
    for grid in grids:
        for cell in grid.cells():
            case = cell_name(cell)
            for seed in range(first_seed, first_seed + seeds):
                for label, base, overrides in rows:
                    spec = cell_spec(scenario, cell, seed, duration, sensors, overrides)
                    base_variant = None if label == base else base
                    planned.append(PlannedEpisode(grid.name, case, seed, spec, label, base_variant=base_variant))
    return planned
