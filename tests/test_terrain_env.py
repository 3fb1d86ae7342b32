"""Fields in the env and the episodes (real MuJoCo, OSQP): the options and their refusals, the map
handed to the stack, copies that continue exactly, the stones and gaps scenarios and their metrics,
and one seed per scenario where the blind walk fails and the walk with the map crosses.
"""

from __future__ import annotations

import math
from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest
from env_support import assert_clones_continue, clones_mid_episode  # tests/env_support.py

from solo_gym import ENV_ID
from solo_gym.compare import load_records, plan_episodes, run_compare, tuned_row
from solo_gym.episodes import (
    HEADLINE_GAPS,
    HEADLINE_STONES,
    EpisodeSpec,
    Terrain,
    field_duration,
    scenario_cases,
    walk_command,
)
from solo_gym.metrics import CROSSED_PAST
from solo_gym.rollout import env_options, run_episode
from solo_gym.terrain import FootholdMap, MapRegions

STONES = Terrain("stones", seed=3).layout()


def _env(**kwargs) -> gym.Env:
    options = dict(controller="linear", command=walk_command(3.0), visual_meshes=False, backend="python")
    return gym.make(ENV_ID, **{**options, **kwargs})


@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        ({"foothold_map": True}, ValueError, r"needs a field and a controller, got field=None"),
        ({"foothold_map": True, "field": STONES, "controller": None}, ValueError, r"controller=None"),
        ({"map_error": (0.02, 0.0), "field": STONES}, ValueError, r"needs foothold_map=True"),
        ({"map_error": (0.02,), "field": STONES, "foothold_map": True}, ValueError, r"\(dx, dy\) in metres"),
        ({"map_error": (math.nan, 0.0), "field": STONES, "foothold_map": True}, ValueError, r"map_error x"),
        ({"foothold_map": 1, "field": STONES}, TypeError, r"foothold_map"),
        ({"field": "stones"}, TypeError, r"field must be a solo_gym.terrain.FieldLayout"),
        ({"field": STONES, "terrain_height": 0.02}, ValueError, r"cannot go with bumpy terrain"),
    ],
)
def test_field_options_are_refused_with_the_reason(kwargs, error, message):
    with pytest.raises(error, match=message):
        _env(**kwargs)


def test_the_map_hands_the_stack_the_tops_near_the_true_base_in_frame_h():
    env = _env(field=STONES, foothold_map=True, map_error=(0.02, -0.01)).unwrapped
    assert isinstance(env.foothold_source, MapRegions) and env.map_error == (0.02, -0.01)
    env.reset(seed=0)
    for _ in range(3):
        env.step(np.zeros(8))
    held = env.stack.snapshot().foothold_regions
    rot = env.physics.xmat_base_view
    # Set at the start of the step's MPC period, from the base pose then; the base moved little since.
    want = FootholdMap(STONES).regions_h(env.physics.qpos_view[:2], math.atan2(rot[3], rot[0]), (0.02, -0.01))
    assert len(held) == len(want) and all(h.shape == (4, 2) for h in held)
    np.testing.assert_allclose(np.array(held), want, atol=5e-3)
    # Without the map the stack gets none; a field alone changes the ground, not the stack's inputs.
    blind = _env(field=STONES).unwrapped
    blind.reset(seed=0)
    blind.step(np.zeros(8))
    assert blind.foothold_source is None and blind.stack.snapshot().foothold_regions is None


def test_copies_and_pickles_of_an_env_on_a_field_with_the_map_continue_exactly():
    env = _env(field=STONES, foothold_map=True, map_error=(0.01, 0.0)).unwrapped
    clones = clones_mid_episode(env)
    for clone in clones:
        assert clone.physics.field == STONES and clone.map_error == (0.01, 0.0)
    assert_clones_continue(env, clones)


def test_stones_and_gaps_scenarios_walk_through_the_headline_fields():
    for kind, params in (("stones", HEADLINE_STONES), ("gaps", HEADLINE_GAPS)):
        layouts = set()
        for seed in range(3):
            (case,) = scenario_cases(kind, seed)
            spec = case.spec
            assert (case.scenario, case.name, spec.command, spec.terrain.kind) == (kind, "default", "walk", kind)
            assert all(getattr(spec.terrain, name) == value for name, value in params.items())
            layout = spec.terrain.layout()
            layouts.add(layout.tops)
            assert spec.duration == field_duration(layout)
            # The command takes the base CROSSED_PAST beyond the field's end before the episode ends.
            command = walk_command(spec.duration)
            t = np.arange(0.0, spec.duration, 0.001)
            reached = np.cumsum(command.evaluate(t)[:, 0]) * 0.001
            assert reached[-1] >= layout.field_end + CROSSED_PAST and 11.0 < spec.duration < 14.0
            options = env_options(spec)
            assert options["field"] == layout and "foothold_map" not in options
            mapped = env_options(replace(spec, foothold_map=True, map_error=(0.02, 0.0)))
            assert mapped["foothold_map"] is True and mapped["map_error"] == (0.02, 0.0)
        assert len(layouts) == 3  # seeds vary the layout
    # Flat ground: no field option, no field metrics.
    assert "field" not in env_options(EpisodeSpec())


@pytest.mark.slow
@pytest.mark.parametrize("variant", ["linear", "footsteps"])
@pytest.mark.parametrize("scenario", ["stones", "gaps"])
def test_blind_the_walk_fails_to_cross_and_with_the_map_it_crosses(scenario, variant):
    # The projected heuristic (linear) and the footsteps MPC keeping its touchdowns in their regions,
    # steered by the operator (seed 1: on seed 0 the steered linear walk with the map falls at the
    # first gap, one of its 2/20 gap falls in the README's table).
    (case,) = scenario_cases(scenario, seed=1)
    blind = run_episode(case.spec, variant, keep_series=False).metrics
    mapped = run_episode(replace(case.spec, foothold_map=True), variant, keep_series=False).metrics
    # Blind, a foot lands in a pit or a leg catches an edge (a shank on the ground is a fall).
    assert not blind["crossed"] and blind["fell"]
    assert mapped["crossed"] and not mapped["fell"] and mapped["missteps"] == 0
    assert mapped["distance"] > blind["distance"]
    assert mapped["distance"] >= case.spec.terrain.layout().field_end + CROSSED_PAST - 0.1  # from x ≈ 0.1 at rest


def test_the_foothold_map_row_of_compare_maps_the_fields_only():
    row = tuned_row("footsteps@foothold_map=1")
    assert (row.label, row.base, row.overrides) == ("footsteps@foothold_map=1", "footsteps", (("foothold_map", 1.0),))
    planned = plan_episodes(["stones", "straight"], ["footsteps"], 2, tuned=[row])
    mapped = {(p.scenario, p.seed): p.spec for p in planned if p.variant == row.label}
    base = {(p.scenario, p.seed): p.spec for p in planned if p.variant == "footsteps"}
    assert all(mapped[k] == replace(base[k], foothold_map=True) for k in base if k[0] == "stones")
    assert all(mapped[k] == base[k] for k in base if k[0] == "straight")  # no field: nothing to map
    for text in ("linear@foothold_map=2", "linear@foothold_map=yes", "linear@foothold_map=0.5"):
        with pytest.raises(ValueError, match="foothold_map is a switch, 0 or 1"):
            tuned_row(text)


@pytest.mark.slow
def test_compare_runs_the_map_row_through_the_stones(tmp_path):
    row = tuned_row("linear@foothold_map=1")
    run_compare(tmp_path, ["stones"], ["linear"], seeds=1, progress=False, tuned=[row])
    records = {r["variant"]: r["metrics"] for r in load_records(tmp_path).values()}
    assert not records["linear"]["crossed"] and records[row.label]["crossed"]
    report = (tmp_path / "report.md").read_text()
    assert "- linear@foothold_map=1: the linear stack with the foothold map (on fields)" in report
    assert "Crossing the field: *crossed*" in report
    assert "| linear | 0/1 |" in report and "| linear@foothold_map=1 | 1/1 | 3." in report  # distance ≈ 3.5 m
