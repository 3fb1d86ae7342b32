"""Plan a comparison: every (scenario case, seed, variant) it runs, and the checks before it starts.

The scenarios and their cases come from :mod:`solo_gym.episodes`: the paper's indoor scenarios 1
and 2 and its outdoor test (Léziart et al., RA-L 2022, Sec. V-B), a grid of pushes by gait phase
(which the paper could not repeat on hardware), and the compensation term of eq. 9 on and off
(Sec. III-B, Fig. 4).
"""

from __future__ import annotations

from collections.abc import Sequence

from controllers.mpc import BUILTIN_VARIANTS
from solo_gym.campaign.plan import (  # noqa: F401  (the campaign's, named here too)
    SWITCHES,
    TUNABLE,
    PlannedEpisode,
    PolicyRow,
    TunedRow,
    check_output_dir,
    check_variant_available,
    describe_override,
    parse_names,
    policy_kind,
    policy_label,
    policy_rows,
    tuned_row,
    tuned_spec,
)
from solo_gym.episodes import check_scenario, check_sensors, scenario_cases

VARIANT_NAMES = BUILTIN_VARIANTS  # the paper's; registered variants run too (controllers.mpc.variant_names)
# Scenarios whose seed-0 episodes keep their time series (for the velocity, trajectory and
# compensation plots, and the solve-time distributions); push episodes keep metrics only.
SERIES_SCENARIOS = ("straight", "s-turn", "outdoor", "rough", "top-speed", "compensation")
PLOTTED_SEED = 0
VELOCITY_PLOT_SCENARIOS = (
    "straight",
    "s-turn",
    "outdoor",
    "rough",
    "top-speed",
)  # scenarios plotted against their command


def plan_episodes(
    scenarios: Sequence[str],
    variants: Sequence[str],
    seeds: int,
    duration: float | None = None,
    push_forces: Sequence[float] | None = None,
    policies: Sequence[PolicyRow] = (),
    sensors: str = "solo12",
    tuned: Sequence[TunedRow] = (),
) -> list[PlannedEpisode]:
    """Return every (scenario case, seed, variant) of a comparison, then the tuned and policy rows.

    Seeds are 0..seeds-1; ``sensors`` as :func:`solo_gym.episodes.scenario_cases`.
    """
    if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1:
        raise ValueError(f"the number of seeds must be an integer >= 1, got {seeds!r}")
    check_sensors(sensors)
    labels = [*variants, *(r.label for r in tuned), *(r.label for r in policies)]
    if len(set(labels)) != len(labels):
        raise ValueError(f"two rows of the comparison have the same label: {labels}")
    forces = None if push_forces is None else tuple(float(f) for f in push_forces)
    planned = []
    for scenario in scenarios:
        check_scenario(scenario)
        for seed in range(seeds):
            for case in scenario_cases(scenario, seed, duration=duration, push_forces=forces, sensors=sensors):
                for variant in variants:
                    planned.append(PlannedEpisode(scenario, case.name, seed, case.spec, variant))
                for row in tuned:
                    spec = tuned_spec(case.spec, row.overrides)
                    planned.append(PlannedEpisode(scenario, case.name, seed, spec, row.label, base_variant=row.base))
                for row in policies:
                    planned.append(PlannedEpisode(scenario, case.name, seed, case.spec, row.label, row, row.base))
    return planned


def keeps_series(item: PlannedEpisode) -> bool:
    """Return whether the episode keeps its time series (the plotted seed of a plotted scenario)."""
    return item.scenario in SERIES_SCENARIOS and item.seed == PLOTTED_SEED
