"""Field metrics: distance, crossed, touchdowns and missteps, on synthetic series and on a real MuJoCo landing."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.config import q_init_joints
from controllers.robot import FOOT_RADIUS
from solo_gym.metrics import CROSSED_PAST, crossed, distance, missteps, touchdowns
from solo_gym.model import ModelConfig, Physics, standing_qpos
from solo_gym.terrain import FieldLayout, FootholdMap


def _walk(x_end: float, steps: int = 50) -> np.ndarray:
    x = np.linspace(0.01, x_end, steps)
    return np.column_stack([x, 0.002 * np.sin(x), np.full(steps, 0.24)])


def test_distance_is_the_farthest_forward_before_the_end_or_a_fall():
    assert distance(_walk(2.0)) == pytest.approx(1.99)
    lunge_back = np.vstack([_walk(1.5), [[1.3, 0.0, 0.05]]])  # fell backwards into a pit at the end
    assert distance(lunge_back) == pytest.approx(1.49)
    assert distance(np.zeros((0, 3))) == 0.0
    assert distance(_walk(-0.5)) == 0.0  # walked backwards
    with pytest.raises(ValueError, match=r"\(T, 2\)"):
        distance(np.zeros(5))


def test_crossed_needs_the_base_past_the_field_and_no_fall():
    end = 3.08
    assert crossed(_walk(end + CROSSED_PAST + 0.01), fell=False, field_end_x=end)
    assert not crossed(_walk(end + CROSSED_PAST - 0.01), fell=False, field_end_x=end)
    assert not crossed(_walk(end + 1.0), fell=True, field_end_x=end)
    assert crossed(_walk(end + 0.11), fell=False, field_end_x=end, past=0.1)


def test_touchdowns_are_where_measured_contact_turns_on():
    contact = np.array(
        [
            [1, 0, 0, 1],  # standing start: no touchdown
            [1, 0, 0, 1],
            [0, 1, 1, 0],  # FR, HL land
            [0, 1, 1, 0],
            [1, 1, 1, 1],  # FL, HR land
        ],
        dtype=bool,
    )
    pos = np.arange(5 * 4 * 3, dtype=float).reshape(5, 4, 3)
    out = touchdowns(contact, pos)
    np.testing.assert_array_equal(out.step, [2, 2, 4, 4])
    np.testing.assert_array_equal(out.foot, [1, 2, 0, 3])
    np.testing.assert_array_equal(out.foot_pos_world, pos[[2, 2, 4, 4], [1, 2, 0, 3]])
    flat = touchdowns(contact, pos.reshape(5, 12))
    np.testing.assert_array_equal(flat.foot_pos_world, out.foot_pos_world)
    with pytest.raises(ValueError, match="foot_pos_world"):
        touchdowns(contact, pos[:, :3])


def test_missteps_by_hand():
    fmap = FootholdMap(FieldLayout("custom", ((0.0, 0.0, 1.0, 1.0),), (0.0, 1.0)))
    r = FOOT_RADIUS
    landed = np.array(
        [
            [0.5, 0.5, r],  # on the face
            [0.995, 0.5, r - 0.001],  # near the edge, centre over the top: on it
            [1.005, 0.5, r - 0.004],  # centre past the edge: resting on the edge
            [1.5, 0.5, -0.2],  # in the pit
            [0.5, 0.5, r - 0.02],  # over the top but low: hit a side on the way (impossible here, counted)
        ]
    )
    assert missteps(landed[:2], fmap, r) == 0
    assert missteps(landed, fmap, r) == 3
    assert missteps(np.zeros((0, 3)), fmap, r) == 0


def test_a_real_landing_on_an_edge_is_a_misstep():
    """Drop the standing robot 1 cm onto four stones, FL's shifted so that its foot lands on the edge."""
    probe = Physics.from_config(ModelConfig(visual_meshes=False))
    standing_qpos(physics=probe)
    feet = probe.foot_pos_world()[:, :2]
    half = 0.05
    stones = [(x - half, y - half, x + half, y + half) for x, y in feet]
    x, y = feet[0]
    stones[0] = (x - 2 * half - 0.006, y - half, x - 0.006, y + half)  # FL's centre 6 mm past its stone's edge
    layout = FieldLayout("custom", tuple(stones), (-1.0, 1.0))
    physics = Physics.from_config(ModelConfig(visual_meshes=False, field=layout))
    qpos = standing_qpos(physics=physics)
    qpos[2] += 0.01
    physics.set_state(qpos)
    physics.set_gains(6.0, 0.3)
    zero = np.zeros(12)
    contacts, positions = [], []
    for _ in range(15):  # env steps of 20 ms
        for _ in range(20):
            physics.step_pd(q_init_joints(), zero, zero)
        contacts.append(physics.foot_contacts())
        positions.append(physics.foot_pos_world())
    landed = touchdowns(np.array(contacts), np.array(positions))
    np.testing.assert_array_equal(np.sort(landed.foot), [0, 1, 2, 3])  # every foot landed once
    assert missteps(landed.foot_pos_world, FootholdMap(layout), FOOT_RADIUS) == 1
    fl = landed.foot_pos_world[landed.foot == 0]
    assert not FootholdMap(layout).safe(fl[:, :2]).any()
