"""solo_gym.recorder's ground: the bumps drawn where MuJoCo has them, and each episode's own ground.

Read back with Rerun's own reader (tests/test_recorder.py's ``Recording``), against MuJoCo's rays.
"""

from __future__ import annotations

import copy

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from test_recorder import Recording  # tests/test_recorder.py: an .rrd read back with rerun's RrdReader

import solo_gym
from solo_gym import recorder as rec_mod

pytest.importorskip("rerun", reason="rerun-sdk not installed (pip install 'solo-gym[viz]')")

BUMPS = 0.05  # metres
N_STEPS = 5


def ground_height(model: mujoco.MjModel, xy: np.ndarray) -> np.ndarray:
    """MuJoCo's ground height under each point xy (n, 2) of ``model``: a ray down from 1 m, static geoms only."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    out = np.empty(len(xy))
    geomid = np.zeros(1, dtype=np.int32)
    for k, (x, y) in enumerate(xy):
        distance = mujoco.mj_ray(model, data, np.array([x, y, 1.0]), np.array([0.0, 0.0, -1.0]), None, 1, -1, geomid)
        out[k] = 1.0 - distance
    return out


def inner_vertices(vertices: np.ndarray) -> np.ndarray:
    """Some drawn vertices away from the robot (x > 1 m) and inside the heightfield's edges."""
    inside = (vertices[:, 0] > 1.0) & (vertices[:, 0] < 7.4) & (np.abs(vertices[:, 1]) < 4.9)
    return vertices[np.flatnonzero(inside)[::97]]


def drawn_ground(rec: Recording, episode: int) -> tuple[np.ndarray, np.ndarray]:
    """The ground mesh logged for the ``episode``-th drawing: vertices (V, 3) and triangles (T, 3)."""
    vertices = rec.column(rec_mod.GROUND, "Mesh3D:vertex_positions")[episode]
    triangles = rec.column(rec_mod.GROUND, "Mesh3D:triangle_indices")[episode]
    return np.array(vertices, dtype=float), np.array(triangles, dtype=int)


def steps(env, n: int = N_STEPS) -> None:
    for _ in range(n):
        env.step(np.zeros(env.action_space.shape))


@pytest.fixture(scope="module")
def three_grounds(tmp_path_factory):
    """Three episodes in one recording: bumps of seed 0, bumps of seed 7 (in place), flat (a new physics)."""
    path = tmp_path_factory.mktemp("rrd") / "ground.rrd"
    env = rec_mod.RerunRecorder(
        gym.make(solo_gym.ENV_ID, controller="linear", command="straight", terrain_height=BUMPS), path=str(path)
    )
    base = env.unwrapped
    physics, models = [], []  # each episode's physics, and a copy of its model as it was then
    for options in ({}, {"terrain_seed": 7}, {"terrain_height": 0.0}):
        env.reset(seed=1, options=options)
        physics.append(base.physics)
        models.append(copy.copy(base.physics.model))
        steps(env)
    base_now = base.physics.data.xpos[base.physics.base_body].copy()
    env.close()
    return Recording(path), physics, models, base_now


def test_the_bumps_are_drawn_where_mujoco_has_them(three_grounds):
    rec, _, models, _ = three_grounds
    vertices, triangles = drawn_ground(rec, 0)
    assert triangles.min() == 0 and triangles.max() == len(vertices) - 1
    assert vertices[:, 0].min() == pytest.approx(-2.5) and vertices[:, 0].max() == pytest.approx(7.5)
    assert vertices[:, 1].min() == pytest.approx(-5.0) and vertices[:, 1].max() == pytest.approx(5.0)
    # The drawn vertices are MuJoCo's grid points: its rays hit the ground at their heights.
    away = inner_vertices(vertices)
    np.testing.assert_allclose(ground_height(models[0], away[:, :2]), away[:, 2], atol=1e-5)
    assert np.ptp(away[:, 2]) > 0.5 * BUMPS  # bumps, not a plane
    # Every triangle faces up (counter-clockwise seen from above).
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    assert (np.cross(b - a, c - a)[:, 2] > 0).all()


def test_each_episode_shows_its_own_ground(three_grounds):
    rec, physics, models, _ = three_grounds
    starts = rec.times(rec_mod.GROUND)
    assert len(starts) == 3 and starts[0] == 0.0 and np.all(np.diff(starts) > 0)
    # A new seed's bumps (the same physics, written in place) are drawn at the second episode's start.
    assert physics[1] is physics[0]
    first, second = (inner_vertices(drawn_ground(rec, k)[0]) for k in (0, 1))
    np.testing.assert_allclose(ground_height(models[1], second[:, :2]), second[:, 2], atol=1e-5)
    assert np.abs(first[:, 2] - second[:, 2]).max() > 0.01  # other bumps
    # Flat ground (a new physics): no bumps drawn from the third episode's start.
    assert physics[2] is not physics[1]
    np.testing.assert_allclose(ground_height(models[2], second[:, :2]), 0.0, atol=1e-9)
    assert len(rec.column(rec_mod.GROUND, "Mesh3D:vertex_positions")) == 2
    cleared = [row["sim_time"] / 1e9 for row in rec.rows["/" + rec_mod.GROUND] if "Clear:is_recursive" in row]
    assert cleared == [starts[2]]


def test_the_robot_is_drawn_from_the_physics_a_reset_built(three_grounds):
    rec, _, _, base_now = three_grounds
    drawn = rec.single(f"{rec_mod.ROBOT}/base_link", "Transform3D:translation")
    np.testing.assert_allclose(drawn[-1], base_now, atol=1e-6)


def test_friction_patches_are_drawn_as_one_ground(tmp_path):
    # Bumps split into patches of their own friction: one mesh over all of them, on MuJoCo's ground.
    path = tmp_path / "patches.rrd"
    env = rec_mod.RerunRecorder(
        gym.make(solo_gym.ENV_ID, controller=None, terrain_height=BUMPS, terrain_friction_spread=0.3), path=str(path)
    )
    env.reset(seed=0)
    model = copy.copy(env.unwrapped.physics.model)
    env.close()
    vertices, triangles = drawn_ground(Recording(path), 0)
    assert len(vertices) <= rec_mod.GROUND_GRID_POINTS and triangles.max() == len(vertices) - 1
    away = inner_vertices(vertices)
    np.testing.assert_allclose(ground_height(model, away[:, :2]), away[:, 2], atol=1e-5)
