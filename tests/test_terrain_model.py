"""Fields in the MuJoCo model (real MuJoCo): tops at z = 0, pits where the map says, a pool placed
without recompiling, copies that keep the field, shanks that collide, standing on stones and falling into a pit.
"""

from __future__ import annotations

import math
import pickle
from dataclasses import replace

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from controllers.config import q_init_joints
from controllers.robot import FOOT_RADIUS
from solo_gym import ENV_ID
from solo_gym.episodes import Terrain, walk_command
from solo_gym.model import (
    SHANK_GEOMS,
    ModelConfig,
    Physics,
    _compiled,
    build_model,
    field_boxes,
    field_pool_size,
    place_field,
    standing_qpos,
)
from solo_gym.terrain import FieldLayout, FootholdMap

COS_60 = math.cos(math.radians(60.0))  # the env's default tilt limit
TERRAIN_GROUP = np.array([1, 0, 0, 0, 0, 0], dtype=np.uint8)  # rays see geom group 0: floor and field boxes


def _ray_heights(physics: Physics, xy: np.ndarray) -> np.ndarray:
    """Return the z of the first terrain surface straight below each point (cast from z = 1 m)."""
    geom = np.zeros(1, dtype=np.int32)
    down = np.array([0.0, 0.0, -1.0])
    return np.array(
        [
            1.0 - mujoco.mj_ray(physics.model, physics.data, np.array([x, y, 1.0]), down, TERRAIN_GROUP, 1, -1, geom)
            for x, y in xy
        ]
    )


def _field_physics(field: FieldLayout) -> Physics:
    physics = Physics.from_config(ModelConfig(field=field, visual_meshes=False))
    physics.forward()
    return physics


@pytest.mark.parametrize("terrain", [Terrain("stones", seed=1), Terrain("gaps", seed=1)], ids=["stones", "gaps"])
def test_tops_at_zero_and_pits_where_the_map_says(terrain):
    layout = terrain.layout()
    physics = _field_physics(layout)
    model = physics.model
    used = field_boxes(model)[: len(layout.tops)]
    np.testing.assert_allclose(model.geom_pos[used, 2] + model.geom_size[used, 2], 0.0, atol=1e-9)
    xy = np.random.default_rng(0).uniform([0.8, -0.5], [layout.field_end + 0.5, 0.5], (1500, 2))
    expected = FootholdMap(layout).heights(xy)
    assert (expected == 0).sum() > 300 and (expected < 0).sum() > 100  # both tops and pits sampled
    np.testing.assert_allclose(_ray_heights(physics, xy), expected, atol=1e-9)
    assert expected.min() == -layout.depth and layout.depth >= 0.2


def test_a_new_field_is_placed_without_recompiling():
    first, second = Terrain("stones", seed=1).layout(), Terrain("stones", seed=2).layout()
    assert field_pool_size(first) == field_pool_size(second)
    physics = _field_physics(first)
    misses = _compiled.cache_info().misses
    physics.set_world(replace(physics.config, field=second))
    physics.forward()
    fresh = build_model(ModelConfig(field=second, visual_meshes=False))
    assert _compiled.cache_info().misses == misses  # the compiled pool model was reused
    boxes = field_boxes(fresh)
    np.testing.assert_array_equal(physics.model.geom_pos[boxes], fresh.geom_pos[boxes])
    np.testing.assert_array_equal(physics.model.geom_size[boxes], fresh.geom_size[boxes])
    np.testing.assert_array_equal(physics.model.bvh_aabb, fresh.bvh_aabb)
    xy = np.random.default_rng(1).uniform([0.8, -0.4], [3.5, 0.4], (600, 2))
    np.testing.assert_allclose(_ray_heights(physics, xy), FootholdMap(second).heights(xy), atol=1e-9)
    place_field(physics.model, None)  # back to flat ground: the floor at 0, every box parked
    physics.forward()
    assert np.all(_ray_heights(physics, xy) == 0.0)
    with pytest.raises(ValueError, match="pool holds"):
        place_field(physics.model, FieldLayout("custom", tuple((i, 0.0, i + 0.5, 1.0) for i in range(17)), (0, 17)))


def test_copies_keep_the_field_and_continue_identically():
    config = ModelConfig(field=Terrain("gaps", seed=4).layout(), visual_meshes=False)
    restored_config = pickle.loads(pickle.dumps(config))
    assert restored_config == config
    physics = Physics.from_config(config)
    physics.set_state(standing_qpos(physics=physics))
    physics.set_gains(6.0, 0.3)
    q_des, zero = q_init_joints(), np.zeros(12)
    for _ in range(100):
        physics.step_pd(q_des, zero, zero)
    copy = Physics.from_config(restored_config)
    copy.set_gains(6.0, 0.3)
    copy.restore_state(physics.get_state())
    for _ in range(200):
        physics.step_pd(q_des, zero, zero)
        copy.step_pd(q_des, zero, zero)
    np.testing.assert_array_equal(copy.qpos(), physics.qpos())
    assert copy.field == physics.field


def _stand(field: FieldLayout, seconds: float = 2.0) -> Physics:
    """Stand the robot at q_init under a stiff PD (no controller) on ``field`` for ``seconds``."""
    physics = _field_physics(field)
    physics.set_state(standing_qpos(physics=physics))
    physics.set_gains(6.0, 0.3)  # the stiffness that holds the stance without feed-forward
    q_des, zero = q_init_joints(), np.zeros(12)
    for _ in range(int(round(seconds / physics.timestep))):
        physics.step_pd(q_des, zero, zero)
    return physics


def _stones_under_the_feet(half: float = 0.05) -> tuple[tuple[float, float, float, float], ...]:
    physics = Physics.from_config(ModelConfig(visual_meshes=False))
    standing_qpos(physics=physics)
    return tuple((x - half, y - half, x + half, y + half) for x, y in physics.foot_pos_world()[:, :2])


def test_the_robot_stands_on_stones_and_a_foot_over_a_pit_falls_in():
    stones = _stones_under_the_feet()
    on_stones = _stand(FieldLayout("custom", stones, (-1.0, 1.0)))
    assert on_stones.base_height() > 0.23
    assert not on_stones.fell(0.12, COS_60)
    np.testing.assert_allclose(on_stones.foot_pos_world()[:, 2], FOOT_RADIUS, atol=2e-3)  # resting on the tops

    without_fl = _stand(FieldLayout("custom", stones[1:], (-1.0, 1.0)))  # FL's stone taken away
    assert without_fl.foot_pos_world()[0, 2] < -0.05 or without_fl.base_height() < 0.12
    assert without_fl.fell(0.12, COS_60)


def test_shanks_collide_with_the_floor_and_with_field_boxes():
    for config in (ModelConfig(visual_meshes=False), ModelConfig(visual_meshes=False, field=Terrain("gaps").layout())):
        physics = Physics.from_config(config)
        qpos = standing_qpos(physics=physics)
        qpos[2] -= 0.2  # sunk into the ground: the lower legs pass through the top
        physics.set_state(qpos)
        shanks = [mujoco.mj_name2id(physics.model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in SHANK_GEOMS]
        touching = set(physics.data.contact.geom[: physics.data.ncon].ravel().tolist())
        assert set(shanks) <= touching


def test_on_flat_ground_the_shanks_never_touch_while_walking():
    """The walk of the push scenario with the linear stack: no shank contact at any control tick."""
    shank_ids: list[int] = []
    touched: list[float] = []

    def watch(physics, measurement):
        if not shank_ids:
            shank_ids.extend(mujoco.mj_name2id(physics.model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in SHANK_GEOMS)
        geoms = physics.data.contact.geom[: physics.data.ncon]
        if np.isin(geoms, shank_ids).any():
            touched.append(physics.time)
        return measurement

    env = gym.make(ENV_ID, controller="linear", command=walk_command(3.0), measurement_hook=watch, backend="python")
    env.reset(seed=0)
    for _ in range(150):
        _, _, terminated, truncated, _ = env.step(np.zeros(8, dtype=np.float32))
        assert not terminated
    env.close()
    assert shank_ids and not touched


def test_a_robot_kneeling_on_its_shanks_under_a_heavy_payload_has_fallen():
    """Under 2.5 kg the linear stack sinks until its lower legs rest on the floor: that is a fall,
    as it was before the shanks collided (the trunk then reached the floor)."""
    from solo_gym.rollout import run_episode
    from solo_gym.sweep.plan import cell_spec

    spec = cell_spec("walk", {"payload": 2.5}, seed=0, sensors="ideal")
    result = run_episode(spec, "linear", keep_series=False)
    assert result.metrics["termination"] == "fall", result.metrics["termination"]
    light = run_episode(cell_spec("walk", {"payload": 0.5}, seed=0, sensors="ideal"), "linear", keep_series=False)
    assert light.metrics["termination"] == "time_limit"  # a payload it carries is not a fall
