"""The MuJoCo model against pinocchio's model of the same URDF, and MuJoCo's conventions."""

from __future__ import annotations

from dataclasses import replace

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from controllers.config import PDConfig, q_init_joints
from controllers.geometry import yaw_from_quat_wxyz
from controllers.robot import FOOT_RADIUS, JOINT_NAMES, RobotModel
from solo_gym import conversions
from solo_gym.model import (
    FOOT_GEOMS,
    JOINT_LIMITS,
    NQ,
    NV,
    QPOS_JOINTS,
    QVEL_BASE_ANG,
    QVEL_BASE_LIN,
    QVEL_JOINTS,
    SHANK_GEOMS,
    TRUNK_GEOM,
    ModelConfig,
    Physics,
    build_model,
    standing_qpos,
)

TOL = 1e-6
N_CONFIGS = 10


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return RobotModel.load()


@pytest.fixture()
def physics() -> Physics:
    return Physics.from_config()


def random_state(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Return a random MuJoCo (qpos, qvel): any orientation, joints within their limits."""
    qpos = np.zeros(NQ)
    qpos[:3] = rng.uniform(-1.0, 1.0, 3)
    quat = rng.normal(size=4)
    qpos[3:7] = quat / np.linalg.norm(quat)
    limits = np.array([JOINT_LIMITS[name.split("_")[1]] for name in JOINT_NAMES])
    qpos[QPOS_JOINTS] = rng.uniform(-limits, limits)
    qvel = rng.uniform(-2.0, 2.0, NV)
    return qpos, qvel


def base_velocity_map(qpos: np.ndarray) -> np.ndarray:
    """Return T (18, 18) with pinocchio v = T @ MuJoCo qvel."""
    t = np.eye(NV)
    t[QVEL_BASE_LIN, QVEL_BASE_LIN] = conversions.rotation_from_wxyz(qpos[3:7]).T
    return t


def test_total_mass_matches_pinocchio(robot):
    model = build_model()
    assert model.body_mass.sum() == pytest.approx(robot.mass, abs=1e-9)
    assert robot.mass == pytest.approx(2.50, abs=0.01)


def test_joint_order_matches_pinocchio(robot):
    model = build_model()
    hinge_names = [
        mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
        for j in range(model.njnt)
        if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE
    ]
    assert tuple(hinge_names) == JOINT_NAMES == tuple(robot.model.names)[2:]
    for i, name in enumerate(JOINT_NAMES):
        j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        assert model.jnt_qposadr[j] == 7 + i and model.jnt_dofadr[j] == 6 + i


def test_free_joint_velocity_frames_mujoco():
    """MuJoCo's free joint: linear velocity in the world frame, angular velocity in the base frame."""
    physics = Physics.from_config()
    model, data = physics.model, physics.data
    model.opt.gravity[:] = 0.0
    qpos = standing_qpos(physics=physics)
    qpos[2] = 1.0  # in the air
    yaw = np.pi / 2
    qpos[3:7] = (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
    qvel = np.zeros(NV)
    qvel[QVEL_BASE_LIN] = (1.0, 0.0, 0.0)
    physics.set_state(qpos, qvel)
    mujoco.mj_step(model, data)
    # Facing +y, a qvel of +x still moves the base along world +x.
    step = (data.qpos[:3] - qpos[:3]) / model.opt.timestep
    np.testing.assert_allclose(step, [1.0, 0.0, 0.0], atol=1e-9)

    qvel = np.zeros(NV)
    qvel[QVEL_BASE_ANG] = (1.0, 0.0, 0.0)  # about the base x axis = world y here
    physics.set_state(qpos, qvel)
    vel = np.zeros(6)
    mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_XBODY, physics.base_body, vel, 0)
    np.testing.assert_allclose(vel[:3], [0.0, 1.0, 0.0], atol=1e-12)


def test_kinematics_and_dynamics_match_pinocchio(robot):
    """CoM, feet, foot Jacobians and velocities, mass matrix and bias forces agree to 1e-6."""
    physics = Physics.from_config()
    model, data = physics.model, physics.data
    pdata = robot.model.createData()
    rng = np.random.default_rng(1234)
    jac_pos = np.zeros((3, NV))
    mass_mj = np.zeros((NV, NV))
    for _ in range(N_CONFIGS):
        qpos, qvel = random_state(rng)
        physics.set_state(qpos, qvel)
        q, v = conversions.mj_to_pin(qpos, qvel)
        t_map = base_velocity_map(qpos)
        np.testing.assert_allclose(v, t_map @ qvel, atol=1e-12)

        pin.computeJointJacobians(robot.model, pdata, q)
        pin.framesForwardKinematics(robot.model, pdata, q)
        com = pin.centerOfMass(robot.model, pdata, q)
        np.testing.assert_allclose(data.subtree_com[physics.base_body], com, atol=TOL)

        np.testing.assert_allclose(
            physics.foot_pos_world(),
            [pdata.oMf[f].translation for f in robot.foot_frame_ids],
            atol=TOL,
        )
        for k, frame in enumerate(robot.foot_frame_ids):
            jac_pin = pin.getFrameJacobian(robot.model, pdata, frame, pin.LOCAL_WORLD_ALIGNED)[:3]
            mujoco.mj_jacSite(model, data, jac_pos, None, physics.foot_sites[k])
            np.testing.assert_allclose(jac_pos, jac_pin @ t_map, atol=TOL)
            # Foot velocities, each side in its own convention.
            np.testing.assert_allclose(jac_pos @ qvel, jac_pin @ v, atol=TOL)

        mujoco.mj_fullM(model, data, mass_mj)
        mass_pin = pin.crba(robot.model, pdata, q)
        mass_pin = np.triu(mass_pin) + np.triu(mass_pin, 1).T
        np.testing.assert_allclose(mass_mj, t_map.T @ mass_pin @ t_map, atol=1e-10)

        # Bias forces: with v = T qvel, MuJoCo's c = Tᵀ (c_pin + M dT/dt qvel), where the
        # base-linear part of dT/dt qvel is -ω × v_lin (local frame).
        bias_pin = pin.rnea(robot.model, pdata, q, v, np.zeros(NV))
        t_dot_qvel = np.zeros(NV)
        t_dot_qvel[:3] = -np.cross(v[3:6], v[:3])
        np.testing.assert_allclose(data.qfrc_bias, t_map.T @ (bias_pin + mass_pin @ t_dot_qvel), atol=1e-9)


def test_conversions_round_trip_and_batch():
    rng = np.random.default_rng(7)
    states = [random_state(rng) for _ in range(5)]
    qpos = np.array([s[0] for s in states])
    qvel = np.array([s[1] for s in states])
    q, v = conversions.mj_to_pin(qpos, qvel)
    np.testing.assert_array_equal(q[:, 3:7], qpos[:, [4, 5, 6, 3]])
    for i in range(5):
        qi, vi = conversions.mj_to_pin(qpos[i], qvel[i])
        np.testing.assert_allclose(qi, q[i], atol=1e-15)
        np.testing.assert_allclose(vi, v[i], atol=1e-15)
    back_qpos, back_qvel = conversions.pin_to_mj(q, v)
    np.testing.assert_allclose(back_qpos, qpos, atol=1e-14)
    np.testing.assert_allclose(back_qvel, qvel, atol=1e-14)
    with pytest.raises(ValueError, match=r"qpos must have shape \(\.\.\., 19\)"):
        conversions.mj_to_pin(np.zeros(18), np.zeros(18))


def test_conversion_rotation_matches_mujoco():
    rng = np.random.default_rng(3)
    for _ in range(5):
        quat = rng.normal(size=4)
        quat /= np.linalg.norm(quat)
        mat = np.zeros(9)
        mujoco.mju_quat2Mat(mat, quat)
        np.testing.assert_allclose(conversions.rotation_from_wxyz(quat), mat.reshape(3, 3), atol=1e-14)
        yaw = yaw_from_quat_wxyz(quat)
        r = mat.reshape(3, 3)
        assert yaw == pytest.approx(np.arctan2(r[1, 0], r[0, 0]), abs=1e-12)


def test_standing_height_matches_pinocchio(robot, physics):
    qpos = standing_qpos(physics=physics)
    assert qpos[2] == pytest.approx(robot.standing_height, abs=1e-6)
    assert qpos[2] == pytest.approx(0.259, abs=1e-3)
    np.testing.assert_allclose(physics.foot_pos_world()[:, 2], FOOT_RADIUS, atol=1e-6)


def test_only_primitives_collide(physics):
    model = physics.model
    colliding = [g for g in range(model.ngeom) if model.geom_contype[g] or model.geom_conaffinity[g]]
    names = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in colliding}
    assert names == {"floor", TRUNK_GEOM, *FOOT_GEOMS, *SHANK_GEOMS}  # shanks: capsules, for stones and gaps
    for g in colliding:
        assert model.geom_type[g] != mujoco.mjtGeom.mjGEOM_MESH
    np.testing.assert_allclose(model.geom_size[physics.foot_geoms, 0], FOOT_RADIUS)
    assert model.ngeom > len(colliding)  # the visual meshes are still there


def test_model_limits_actuators_and_options():
    model = build_model(ModelConfig(physics_dt=0.0005, friction=0.6))
    assert model.opt.timestep == 0.0005
    floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    assert model.geom_friction[floor, 0] == 0.6
    for name in JOINT_NAMES:
        j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        limit = JOINT_LIMITS[name.split("_")[1]]
        np.testing.assert_array_equal(model.jnt_range[j], [-limit, limit])
    np.testing.assert_array_equal(model.actuator_forcerange, [[-PDConfig.torque_limit, PDConfig.torque_limit]] * 12)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"physics_dt": 0.0007}, "physics_dt must be 1 ms or an integer divisor"),
        ({"physics_dt": 0.002}, "physics_dt must be 1 ms or an integer divisor"),
        ({"friction": -1.0}, "friction must be a positive"),
    ],
)
def test_model_config_rejects_bad_values(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ModelConfig(**kwargs)


def test_sensors_read_the_state(physics):
    qpos = standing_qpos(physics=physics)
    rng = np.random.default_rng(0)
    qvel = rng.uniform(-1, 1, NV)
    qpos[3:7] = (np.cos(0.2), 0.0, np.sin(0.2), 0.0)
    physics.set_state(qpos, qvel)
    np.testing.assert_allclose(physics.imu_quat_wxyz(), qpos[3:7], atol=1e-12)
    np.testing.assert_allclose(physics.imu_gyro(), qvel[QVEL_BASE_ANG], atol=1e-12)
    np.testing.assert_allclose(physics.encoder_pos(), qpos[QPOS_JOINTS], atol=1e-12)
    np.testing.assert_allclose(physics.encoder_vel(), qvel[QVEL_JOINTS], atol=1e-12)
    out = physics.encoder_pos()
    out[:] = 99.0  # a copy: the simulator is untouched
    np.testing.assert_allclose(physics.encoder_pos(), qpos[QPOS_JOINTS], atol=1e-12)


def test_accelerometer_reads_gravity_at_rest(physics):
    standing_qpos(physics=physics)
    physics.set_gains(6.0, 0.3)
    q_init = q_init_joints()
    zeros = np.zeros(12)
    physics.step_pd(q_init, zeros, zeros, n_substeps=1500)
    np.testing.assert_allclose(physics.imu_accelerometer(), physics.world_R_base().T @ [0, 0, 9.81], atol=0.05)


def test_pd_is_the_motor_board_law_at_every_step(physics):
    """tau = clip(kp (q_des - q) + kd (v_des - v) + tau_ff, ±2.7), with the q, v of each step."""
    qpos = standing_qpos(physics=physics)
    rng = np.random.default_rng(5)
    physics.set_state(qpos, rng.uniform(-1, 1, NV))
    kp = rng.uniform(1, 8, 12)
    kd = rng.uniform(0.1, 0.5, 12)
    physics.set_gains(kp, kd)
    for _ in range(20):
        q_des = q_init_joints() + rng.uniform(-0.5, 0.5, 12)
        v_des = rng.uniform(-1, 1, 12)
        tau_ff = rng.uniform(-3, 3, 12)  # large enough to saturate some joints
        expected = physics.pd_torque(q_des, v_des, tau_ff)
        physics.step_pd(q_des, v_des, tau_ff, n_substeps=1)
        np.testing.assert_allclose(physics.joint_torque(), expected, atol=1e-12)
    assert np.abs(physics.joint_torque()).max() == pytest.approx(PDConfig.torque_limit)


def test_step_pd_substeps_match_single_steps():
    a, b = Physics.from_config(), Physics.from_config()
    for p in (a, b):
        standing_qpos(physics=p)
        p.set_gains(6.0, 0.3)
    q_des = q_init_joints() + 0.1
    zeros = np.zeros(12)
    a.step_pd(q_des, zeros, zeros, n_substeps=20)
    for _ in range(20):
        b.step_pd(q_des, zeros, zeros, n_substeps=1)
    np.testing.assert_array_equal(a.qpos(), b.qpos())
    np.testing.assert_array_equal(a.qvel(), b.qvel())
    np.testing.assert_array_equal(a.data.sensordata, b.data.sensordata)


def test_state_restore_continues_identically():
    a = Physics.from_config()
    standing_qpos(physics=a)
    a.set_gains(6.0, 0.3)
    zeros = np.zeros(12)
    a.step_pd(q_init_joints(), zeros, zeros, n_substeps=50)
    state = a.get_state()
    b = Physics.from_config()
    b.set_gains(6.0, 0.3)
    b.restore_state(state)
    # The copy reads what the original reads, the accelerometer of the last step included.
    np.testing.assert_array_equal(a.data.sensordata, b.data.sensordata)
    np.testing.assert_array_equal(a.joint_torque(), b.joint_torque())
    for p in (a, b):
        p.step_pd(q_init_joints() + 0.2, zeros, zeros, n_substeps=100)
    np.testing.assert_array_equal(a.qpos(), b.qpos())
    np.testing.assert_array_equal(a.data.sensordata, b.data.sensordata)


def test_trunk_clearance_and_contact(physics):
    qpos = standing_qpos(physics=physics)
    assert not physics.trunk_touches_floor()
    rng = np.random.default_rng(9)
    model, data = physics.model, physics.data
    half = model.geom_size[physics.trunk_geom]
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    for _ in range(5):
        quat = rng.normal(size=4)
        qpos[3:7] = quat / np.linalg.norm(quat)
        qpos[2] = rng.uniform(0.0, 0.3)
        physics.set_state(qpos)
        rot = data.geom_xmat[physics.trunk_geom].reshape(3, 3)
        corners = data.geom_xpos[physics.trunk_geom] + (signs * half) @ rot.T
        assert physics.trunk_clearance() == pytest.approx(corners[:, 2].min(), abs=1e-12)
    qpos = standing_qpos(physics=physics)
    qpos[2] = 0.02  # trunk through the floor
    physics.set_state(qpos)
    assert physics.trunk_clearance() < 0 and physics.trunk_touches_floor()


def _whole_compile(config: ModelConfig):
    """``config`` compiled in one piece, its bumps and friction included (the extra masses merged, the field placed)."""
    from solo_gym.model import BASE_BODY, add_point_masses, build_spec, field_pool_size, place_field

    model = build_spec(replace(config, field=None), field_pool_size(config.field)).compile()
    if config.extra_masses:
        base = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, BASE_BODY)
        add_point_masses(model, mujoco.MjData(model), base, config.extra_masses)
    if config.field is not None:
        place_field(model, config.field)
    return model


def _differing_arrays(a, b) -> list[str]:
    return [
        name
        for name in dir(b)
        if isinstance(getattr(b, name, None), np.ndarray) and not np.array_equal(getattr(a, name), getattr(b, name))
    ]


def _grounds_and_worlds():
    from solo_gym.episodes import Terrain
    from solo_gym.perturbations import ExtraMass

    masses = (ExtraMass(0.3, (0.05, -0.02, 0.03)),)
    flat = ModelConfig(visual_meshes=False)
    bumps = replace(flat, terrain_height=0.02, terrain_seed=3)
    patches = replace(bumps, terrain_friction_spread=0.4)
    stones = replace(flat, field=Terrain("stones", seed=2).layout())
    worlds = [dict(friction=0.55), dict(extra_masses=masses), dict(friction=0.8, extra_masses=masses)]
    bump_worlds = [
        dict(terrain_seed=11),
        dict(terrain_seed=4, terrain_height=0.08, friction=0.7),
    ]  # 0.08: above the base
    return [
        (flat, worlds),
        (bumps, worlds + bump_worlds),
        (patches, worlds + bump_worlds + [dict(terrain_friction_spread=0.2, terrain_seed=5)]),
        (
            stones,
            worlds + [dict(field=Terrain("stones", seed=5).layout()), dict(field=Terrain("gaps", seed=1).layout())],
        ),
    ]


def test_models_of_many_worlds_on_one_ground_compile_it_once_and_equal_a_whole_compile():
    from solo_gym.model import _compiled, field_pool_size

    for ground, worlds in _grounds_and_worlds():
        assert _differing_arrays(build_model(ground), _whole_compile(ground)) == []
        misses = _compiled.cache_info().misses
        for world in worlds:
            config = replace(ground, **world)
            assert field_pool_size(config.field) == field_pool_size(ground.field)
            built = build_model(config)
            assert _compiled.cache_info().misses == misses  # the ground's compile, reused
            assert _differing_arrays(built, _whole_compile(config)) == [], f"{world} on {ground}"
            floor = mujoco.mj_name2id(built, mujoco.mjtObj.mjOBJ_GEOM, "floor")
            assert built.geom_friction[floor, 0] == config.friction


def test_physics_takes_another_world_of_its_ground_in_place_and_refuses_another_ground():
    for ground, worlds in _grounds_and_worlds():
        physics = Physics.from_config(ground)
        model = physics.model
        for world in [*worlds, {}]:  # and back to the first
            config = replace(ground, **world)
            physics.set_world(config)
            assert physics.model is model and physics.config == config and physics.field == config.field
            assert _differing_arrays(physics.model, build_model(config)) == [], f"{world} on {ground}"
    physics = Physics.from_config(ModelConfig(visual_meshes=False))
    with pytest.raises(ValueError, match="another ground needs another model"):
        physics.set_world(ModelConfig(visual_meshes=False, terrain_height=0.02))
