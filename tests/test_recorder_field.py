"""solo_gym.recorder on a field of stepping stones with the foothold map: read back with Rerun's own reader."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from test_recorder import Recording  # tests/test_recorder.py: an .rrd read back with rerun's RrdReader

from solo_gym import recorder as rec_mod
from solo_gym.episodes import scenario_cases
from solo_gym.rollout import make_env

pytest.importorskip("rerun", reason="rerun-sdk not installed (pip install 'solo-gym[viz]')")

N_STEPS = 330  # 6.6 s: the base reaches the first stones (x = 1.2 m), the targets ahead land on them


@pytest.fixture(scope="module")
def stones(tmp_path_factory):
    """The footsteps MPC walking onto the stones with the map, recorded; the recording and the field's map."""
    spec = replace(scenario_cases("stones", 0)[0].spec, foothold_map=True)
    env = rec_mod.RerunRecorder(make_env(spec, "footsteps"), path=tmp_path_factory.mktemp("rrd") / "stones.rrd")
    env.reset(seed=spec.seed)
    for _ in range(N_STEPS):
        _, _, terminated, truncated, info = env.step(np.zeros(env.action_space.shape))
        assert not (terminated or truncated), info.get("termination")
    env.close()
    base = env.unwrapped
    return Recording(env.path), base.physics.foothold_map, base.stack.config.planner.foothold.inset


def test_the_field_is_drawn_as_its_tops(stones):
    rec, fmap, _ = stones
    rects = fmap.layout.rects
    assert rec.times(rec_mod.FIELD_TOPS).tolist() == [0.0]  # drawn once, at the episode's start
    (centers,) = map(np.array, rec.column(rec_mod.FIELD_TOPS, "Boxes3D:centers"))
    (half,) = map(np.array, rec.column(rec_mod.FIELD_TOPS, "Boxes3D:half_sizes"))
    np.testing.assert_allclose(centers[:, :2], (rects[:, :2] + rects[:, 2:]) / 2, atol=1e-5)
    np.testing.assert_allclose(2 * half[:, :2], rects[:, 2:] - rects[:, :2], atol=1e-5)
    np.testing.assert_allclose(centers[:, 2] + half[:, 2], 0.0, atol=1e-6)  # the tops at z = 0, the pit below


def test_the_regions_the_stack_was_handed_lie_on_the_tops_in_the_world(stones):
    rec, fmap, _ = stones
    regions = rec.column(rec_mod.FIELD_REGIONS, "LineStrips3D:strips")
    assert len(regions) == N_STEPS  # handed anew every MPC period (= every step), logged each time
    assert max(len(row) for row in regions) > 1  # the start's ground and, later, stones
    vertices = np.concatenate([np.array(strip)[:, :2] for row in regions for strip in row])
    assert fmap.safe(vertices, margin=-1e-5).all()  # h → world: the clipped tops on the tops


def test_targets_are_projected_onto_the_stones_and_the_optimised_touchdowns_stay_on_them(stones):
    rec, fmap, inset = stones

    def drawn(entity: str, component: str) -> list[np.ndarray]:
        return [np.array(row)[:, :2] for row in rec.column(entity, component) if row]  # rows without points left out

    before = drawn(rec_mod.FIELD_HEURISTIC, "Points3D:positions")
    after = drawn(rec_mod.FIELD_PROJECTED, "Points3D:positions")
    arrows = drawn(rec_mod.FIELD_PROJECTION, "Arrows3D:vectors")
    assert len(before) == len(after) == len(arrows) == N_STEPS  # one per step, four feet each
    before, after, arrows = np.stack(before), np.stack(after), np.stack(arrows)
    np.testing.assert_allclose(before + arrows, after, atol=1e-5)
    assert fmap.safe(after, margin=inset - 1e-3).all()
    off = ~fmap.safe(before, margin=inset - 1e-3)
    assert off.sum() > 50  # heuristic targets over the gaps or an edge, moved onto a stone
    optimised = np.concatenate(drawn(rec_mod.FOOTHOLDS_OPTIMISED, "Points3D:positions"))
    assert len(optimised) > 100 and fmap.safe(optimised, margin=0.0).all()
