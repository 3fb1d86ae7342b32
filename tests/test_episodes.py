"""Episode specs, perturbations acting on the simulation, named scenarios, replay determinism."""

from __future__ import annotations

import copy
import json
import math
import multiprocessing
import pickle
from concurrent.futures import ProcessPoolExecutor

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import solo_gym
from solo_gym.compare import run_job
from solo_gym.conversions import measurement_from_physics
from solo_gym.episodes import (
    GAIT,
    GAIT_PHASES,
    LATENCIES,
    OUTDOOR_BATTERIES,
    PUSH_FORCES,
    ROWS_PER_PHASE,
    SCENARIO_NAMES,
    STEP_DT,
    EpisodeSpec,
    ExtraMass,
    Push,
    SensorNoise,
    Terrain,
    parse_push_case,
    ramp_end,
    scenario_cases,
    with_sensors,
)
from solo_gym.model import (
    BASE_BODY,
    FLOOR_GEOM,
    TERRAIN_CENTRE,
    TERRAIN_GEOM,
    TERRAIN_HALF_SIZE,
    TERRAIN_PATCH,
    ModelConfig,
    Physics,
    add_point_masses,
    build_model,
    build_spec,
    friction_patches,
)
from solo_gym.perturbations import SensorNoiseHook
from solo_gym.rollout import make_env, run_episode

SPEC = EpisodeSpec(
    seed=3,
    command="straight",
    duration=2.0,
    friction=0.7,
    masses=(ExtraMass(0.1, (0.15, 0.0, 0.02)),),
    terrain=Terrain("bumpy", seed=2, amplitude=0.008),
    pushes=(Push(force=12.0, direction=45.0, duration=0.06, phase=5, cycle=1),),
    noise=SensorNoise(gyro=0.01, encoder_pos=0.001, seed=4),
    compensation=False,
)


# --- specs ----------------------------------------------------------------------------------
def test_spec_round_trips_through_json():
    data = json.loads(json.dumps(SPEC.to_dict()))
    again = EpisodeSpec.from_dict(data)
    assert again == SPEC
    assert again.key("linear") == SPEC.key("linear") != SPEC.key("nonlinear")
    assert SPEC.key() != EpisodeSpec().key()
    assert EpisodeSpec().hold_window == (4.0, 6.0)
    # Integers and floats of the same value name the same episode.
    assert EpisodeSpec(friction=1, duration=11, pushes=(Push(force=20, duration=0.1),)).key() == (
        EpisodeSpec(friction=1.0, duration=11.0, pushes=(Push(force=20.0, duration=0.1),)).key()
    )
    with pytest.raises(ValueError, match="unknown episode spec keys"):
        EpisodeSpec.from_dict({**data, "gravity": 1.0})


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"command": "zigzag"}, "unknown command 'zigzag'"),
        ({"duration": 0.0}, "duration"),
        ({"friction": -1.0}, "friction"),
        ({"seed": -1}, "seed"),
        ({"masses": (ExtraMass(0.1, (0.0, 0.0, 0.0)), "battery")}, "ExtraMass"),
        ({"pushes": (Push(10.0, cycle=30),)}, "does not happen"),
    ],
)
def test_bad_specs_are_refused(kwargs, message):
    with pytest.raises((ValueError, TypeError), match=message):
        EpisodeSpec(**kwargs)


def test_bad_perturbations_are_refused():
    with pytest.raises(ValueError, match="gait phase"):
        Push(10.0, phase=GAIT_PHASES)
    with pytest.raises(ValueError, match="extra mass"):
        ExtraMass(-0.1, (0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="position"):
        ExtraMass(0.1, (0.0, 0.0))
    with pytest.raises(ValueError, match="unknown terrain"):
        Terrain("stairs")
    with pytest.raises(ValueError, match="amplitude"):
        Terrain("bumpy", amplitude=0.0)
    with pytest.raises(ValueError, match="gyro"):
        SensorNoise(gyro=-1.0)


def test_push_timing_follows_the_gait():
    push = Push(20.0, phase=5, cycle=2, duration=0.1)
    assert push.start_step == 2 * GAIT.n_rows + 5 * ROWS_PER_PHASE
    assert push.start_time == pytest.approx(2 * 0.48 + 5 * 0.06)
    assert push.n_steps == 5
    # The env's push, timed in seconds, acts during the same env steps.
    assert push.base_push().steps(STEP_DT) == range(push.start_step, push.start_step + push.n_steps)


# --- scenarios ------------------------------------------------------------------------------
def test_named_scenarios():
    assert set(SCENARIO_NAMES) == {
        "straight", "s-turn", "outdoor", "push", "compensation", "rough", "top-speed", "latency", "stones", "gaps"
    }  # fmt: skip
    (straight,) = scenario_cases("straight", seed=1, sensors="ideal")
    assert straight.spec == EpisodeSpec(seed=1, command="straight", duration=11.0)
    (outdoor,) = scenario_cases("outdoor", seed=2, duration=7.0)
    assert outdoor.spec.duration == 7.0 and outdoor.spec.friction == pytest.approx(0.6)
    assert outdoor.spec.masses == OUTDOOR_BATTERIES and sum(m.mass for m in outdoor.spec.masses) == pytest.approx(0.2)
    assert outdoor.spec.terrain.kind == "bumpy" and outdoor.spec.terrain.seed == 2
    on, off = scenario_cases("compensation", seed=1, sensors="ideal")
    assert (on.name, off.name) == ("on", "off")
    assert on.spec == straight.spec.__class__(**{**on.spec.__dict__, "compensation": True})
    assert off.spec.compensation is False and on.spec.compensation is True
    assert EpisodeSpec.from_dict({**on.spec.to_dict(), "compensation": False}) == off.spec
    pushes = scenario_cases("push", seed=0, duration=3.0)  # push episodes keep their own length
    assert len(pushes) == len(PUSH_FORCES) * GAIT_PHASES
    assert all(c.spec.command == "walk" and c.spec.duration > c.spec.pushes[0].stop_time + 1.0 for c in pushes)
    assert parse_push_case(pushes[11].name) == (PUSH_FORCES[1], 3)
    assert parse_push_case("default") is None
    with pytest.raises(ValueError, match="unknown scenario 'stairs'"):
        scenario_cases("stairs")
    (rough,) = scenario_cases("rough", seed=3)
    assert rough.spec.terrain.amplitude > outdoor.spec.terrain.amplitude and rough.spec.terrain.friction_spread > 0
    (ramp,) = scenario_cases("top-speed", seed=0, duration=3.0)  # the ramp keeps its own length
    assert ramp.spec.command == "ramp" and ramp.spec.duration == pytest.approx(ramp_end() + 1.0)
    delays = scenario_cases("latency", seed=0)
    assert [c.spec.latency for c in delays] == list(LATENCIES) and delays[1].name == "20ms"


def test_scenarios_read_solo12_sensors_drawn_from_the_seed():
    (a,) = scenario_cases("straight", seed=4)
    (b,) = scenario_cases("outdoor", seed=4)
    (c,) = scenario_cases("straight", seed=5)
    assert a.spec.noise == SensorNoise.solo12(seed=4) and a.spec.noise.active
    assert a.spec.imu_tilt == b.spec.imu_tilt != c.spec.imu_tilt
    assert all(0 < abs(x) < 5 * math.radians(0.5) for x in a.spec.imu_tilt + c.spec.imu_tilt)
    assert with_sensors(a.spec, "ideal") == EpisodeSpec(seed=4, command="straight", duration=11.0)
    assert EpisodeSpec.from_dict(json.loads(a.spec.to_json())) == a.spec
    with pytest.raises(ValueError, match="unknown sensors 'perfect'; valid: solo12, ideal"):
        scenario_cases("straight", sensors="perfect")


# --- perturbations act on the simulation ----------------------------------------------------
def test_extra_masses_match_welded_bodies():
    config = ModelConfig(visual_meshes=False)
    masses = OUTDOOR_BATTERIES + (ExtraMass(0.05, (0.02, -0.07, 0.03)),)
    model = build_model(config)
    data = mujoco.MjData(model)
    before = mujoco.mj_getTotalmass(model)
    base = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, BASE_BODY)
    add_point_masses(model, data, base, masses)
    assert mujoco.mj_getTotalmass(model) == pytest.approx(before + 0.25, abs=1e-12)

    # The same batteries as bodies welded to the base: identical mass matrix at any posture.
    spec = build_spec(config)
    for i, m in enumerate(masses):
        spec.body(BASE_BODY).add_body(
            name=f"battery{i}", pos=list(m.position), ipos=[0.0, 0.0, 0.0], mass=m.mass, inertia=[1e-12] * 3
        )
    welded = spec.compile()
    welded_data = mujoco.MjData(welded)
    rng = np.random.default_rng(0)
    qpos = welded.qpos0.copy()
    qpos[3:7] = rng.normal(size=4)
    qpos[3:7] /= np.linalg.norm(qpos[3:7])
    qpos[7:] = rng.uniform(-0.5, 0.5, 12)
    full = []
    for m, d in ((model, data), (welded, welded_data)):
        d.qpos[:] = qpos
        mujoco.mj_forward(m, d)
        dense = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, dense)
        full.append(dense)
    np.testing.assert_allclose(full[0], full[1], atol=1e-9)
    np.testing.assert_allclose(data.subtree_com[0], welded_data.subtree_com[0], atol=1e-12)

    # ModelConfig.extra_masses builds the same model.
    built = build_model(ModelConfig(visual_meshes=False, extra_masses=masses))
    for name in ("body_mass", "body_ipos", "body_inertia", "body_iquat", "body_subtreemass"):
        np.testing.assert_array_equal(getattr(built, name), getattr(model, name), err_msg=name)


def test_make_env_applies_friction_terrain_and_masses():
    env = make_env(SPEC, "linear")
    physics = env.unwrapped.physics
    model = physics.model
    floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, FLOOR_GEOM)
    terrain = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, TERRAIN_GEOM)
    assert model.geom_friction[floor, 0] == pytest.approx(0.7)
    assert terrain >= 0 and model.geom_friction[terrain, 0] == pytest.approx(0.7)
    assert mujoco.mj_getTotalmass(model) == pytest.approx(2.5 + 0.1, abs=1e-3)
    env.close()


def test_extra_masses_survive_pickling_copying_and_vector_envs():
    bare = build_model(ModelConfig(visual_meshes=False))
    base = mujoco.mj_name2id(bare, mujoco.mjtObj.mjOBJ_BODY, BASE_BODY)
    with_batteries = float(bare.body_mass[base]) + 0.2  # the outdoor scenario's two 100 g batteries

    def base_mass(env) -> float:
        return float(env.unwrapped.physics.model.body_mass[base])

    (outdoor,) = scenario_cases("outdoor", seed=0, duration=1.0)
    env = make_env(outdoor.spec, "linear")
    assert base_mass(env) == pytest.approx(with_batteries, abs=1e-12)
    assert base_mass(pickle.loads(pickle.dumps(env))) == base_mass(env)
    assert base_mass(copy.deepcopy(env)) == base_mass(env)
    vec = gym.make_vec(
        solo_gym.ENV_ID, num_envs=2, vectorization_mode="sync", extra_masses=OUTDOOR_BATTERIES, visual_meshes=False
    )
    assert [base_mass(e) for e in vec.envs] == [base_mass(env)] * 2
    vec.close()


def ground_heights(model: mujoco.MjModel, xy: np.ndarray) -> np.ndarray:
    """Return the ground height under each (x, y) by casting rays at the static geoms (group 0)."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    groups = np.array([1, 0, 0, 0, 0, 0], dtype=np.uint8)
    geom = np.zeros(1, dtype=np.int32)
    out = []
    for x, y in xy:
        dist = mujoco.mj_ray(model, data, np.array([x, y, 1.0]), np.array([0.0, 0.0, -1.0]), groups, 1, -1, geom)
        out.append(1.0 - dist)
    return np.array(out)


def test_bumpy_terrain_is_seeded_and_not_flat():
    rng = np.random.default_rng(0)
    far = np.column_stack([rng.uniform(1.0, 6.0, 200), rng.uniform(-3.0, 3.0, 200)])
    near = np.column_stack([rng.uniform(-0.25, 0.25, 20), rng.uniform(-0.25, 0.25, 20)])
    model = build_model(ModelConfig(visual_meshes=False, terrain_height=0.01, terrain_seed=1))
    heights = ground_heights(model, far)
    assert heights.min() >= -1e-9 and heights.max() <= 0.01 + 1e-9
    assert heights.max() - heights.min() > 0.006  # bumps of several millimetres
    assert np.std(heights) > 0.001
    np.testing.assert_allclose(ground_heights(model, near), 0.0, atol=1e-9)  # flat start
    same = build_model(ModelConfig(visual_meshes=False, terrain_height=0.01, terrain_seed=1))
    other = build_model(ModelConfig(visual_meshes=False, terrain_height=0.01, terrain_seed=2))
    np.testing.assert_array_equal(ground_heights(same, far), heights)
    assert np.abs(ground_heights(other, far) - heights).max() > 0.003
    flat = build_model(ModelConfig(visual_meshes=False))
    np.testing.assert_allclose(ground_heights(flat, far), 0.0, atol=1e-9)


def test_friction_patches_keep_the_ground_and_set_each_contact_friction():
    rng = np.random.default_rng(1)
    xy = np.column_stack([rng.uniform(-2.0, 7.0, 400), rng.uniform(-4.0, 4.0, 400)])
    plain = ModelConfig(visual_meshes=False, friction=0.6, terrain_height=0.04, terrain_seed=3)
    patched = ModelConfig(**{**plain.__dict__, "terrain_friction_spread": 0.5})
    one, many = build_model(plain), build_model(patched)
    np.testing.assert_allclose(ground_heights(many, xy), ground_heights(one, xy), atol=1e-7)  # seamless
    frictions = friction_patches(patched)
    assert frictions.min() >= 0.3 - 1e-12 and frictions.max() <= 0.9 + 1e-12 and frictions.std() > 0.1
    np.testing.assert_array_equal(friction_patches(patched), frictions)  # seeded
    # Walking on it: every foot contact takes the friction of the patch under the foot.
    spec = EpisodeSpec(
        seed=3, command="straight", duration=3.0, friction=0.6,
        terrain=Terrain("bumpy", seed=3, amplitude=0.04, friction_spread=0.5),
    )  # fmt: skip
    env = make_env(spec, "linear")
    env.reset(seed=3)
    model, data, seen = env.unwrapped.physics.model, env.unwrapped.physics.data, set()
    x0, y0 = TERRAIN_CENTRE[0] - TERRAIN_HALF_SIZE[0], TERRAIN_CENTRE[1] - TERRAIN_HALF_SIZE[1]
    for _ in range(100):
        env.step(np.zeros(env.action_space.shape, dtype=np.float32))
        for c in data.contact[: data.ncon]:
            names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or "" for g in c.geom]
            patch = [n for n in names if n.startswith(TERRAIN_GEOM + "_")]
            if not patch:
                continue  # the floor plane around the terrain (and under its flat start)
            i, j = (int(k) for k in patch[0].split("_")[1:])
            assert c.friction[0] == pytest.approx(frictions[i, j])
            cell = (c.pos[0] - x0) / TERRAIN_PATCH - j, (c.pos[1] - y0) / TERRAIN_PATCH - i
            assert -0.05 < cell[0] < 1.05 and -0.05 < cell[1] < 1.05  # the patch under the foot
            seen.add((i, j))
    env.close()
    assert len({round(frictions[p], 6) for p in seen}) >= 2  # the feet walked over patches of different friction
    with pytest.raises(ValueError, match="needs bumpy ground"):
        ModelConfig(terrain_friction_spread=0.3)
    with pytest.raises(ValueError, match="friction_spread needs kind 'bumpy'"):
        Terrain("flat", friction_spread=0.3)


def test_imu_tilt_rotates_the_readings_the_stack_gets():
    tilt = (0.01, -0.02)
    physics = Physics.from_config(ModelConfig(visual_meshes=False, imu_tilt=tilt))
    physics.forward()
    R_imu = np.zeros(9)
    mujoco.mju_quat2Mat(R_imu, physics.imu_quat_wxyz())
    base_R_imu = physics.world_R_base().T @ R_imu.reshape(3, 3)
    expected = np.array(  # Ry(pitch) Rx(roll)
        [[math.cos(tilt[1]), 0, math.sin(tilt[1])], [0, 1, 0], [-math.sin(tilt[1]), 0, math.cos(tilt[1])]]
    ) @ np.array([[1, 0, 0], [0, math.cos(tilt[0]), -math.sin(tilt[0])], [0, math.sin(tilt[0]), math.cos(tilt[0])]])
    np.testing.assert_allclose(base_R_imu, expected, atol=1e-12)
    # At rest the accelerometer sees gravity tilted by the mounting error.
    acc = physics.imu_accelerometer()
    np.testing.assert_allclose(acc / np.linalg.norm(acc), expected.T @ physics.world_R_base().T @ [0, 0, 1], atol=1e-9)
    with pytest.raises(ValueError, match="imu_tilt must be"):
        ModelConfig(imu_tilt=(0.5, 0.0))


@pytest.mark.slow
def test_the_stack_walks_scenario_1_with_solo12_sensors_and_seeds_then_differ():
    results = {}
    for sensors, seed in (("ideal", 0), ("solo12", 0), ("solo12", 1)):
        (case,) = scenario_cases("straight", seed=seed, duration=6.0, sensors=sensors)
        results[sensors, seed] = run_episode(case.spec, "linear", keep_series=False).metrics
    assert not any(m["fell"] for m in results.values())
    ideal, noisy = results["ideal", 0]["rmse_vx"], results["solo12", 0]["rmse_vx"]
    assert noisy < 1.25 * ideal  # the sensors of the real robot cost little tracking
    assert noisy != ideal and results["solo12", 1]["rmse_vx"] != noisy


class _PushProbe(gym.Wrapper):
    """Record the force on the base during each step (info) and the gait row after it."""

    def __init__(self, env):
        super().__init__(env)
        self.forces, self.rows = [], []

    def step(self, action):
        out = self.env.step(action)
        self.forces.append(out[4]["push_force"])
        self.rows.append(self.env.unwrapped.stack.gait.row)
        return out


def test_a_push_acts_at_its_gait_phase_and_in_its_direction():
    push = Push(force=25.0, direction=90.0, duration=0.1, phase=2, cycle=1)
    spec = EpisodeSpec(seed=0, command="walk", duration=push.stop_time + 0.1, pushes=(push,))
    probes = []

    def wrap(env):
        probes.append(_PushProbe(env))
        return probes[0]

    result = run_episode(spec, "linear", wrap=wrap)
    probe = probes[0]
    pushed = [k for k, f in enumerate(probe.forces) if np.linalg.norm(f) > 0]
    assert pushed == list(range(push.start_step, push.start_step + push.n_steps))
    assert probe.rows[push.start_step] == push.phase * ROWS_PER_PHASE
    f = probe.forces[push.start_step]
    yaw = result.series["yaw"][push.start_step - 1]
    assert np.linalg.norm(f) == pytest.approx(25.0)
    assert math.atan2(f[1], f[0]) == pytest.approx(yaw + math.pi / 2, abs=1e-9)
    # 25 N for 0.1 s on 2.5 kg: about +1 m/s along the push (the legs resist a little).
    assert 0.6 < result.metrics["push_dv"] < 1.1
    k0, k1 = push.start_step - 1, push.start_step + push.n_steps - 1
    dv = result.series["linvel_world"][k1, :2] - result.series["linvel_world"][k0, :2]
    along = np.array([-math.sin(yaw), math.cos(yaw)])
    assert abs(dv @ np.array([math.cos(yaw), math.sin(yaw)])) < 0.3 * (dv @ along)
    assert result.metrics["push_survived"] is True


def test_sensor_noise_has_the_requested_spread_and_is_seeded():
    physics = Physics.from_config(ModelConfig(visual_meshes=False))
    physics.forward()
    clean = measurement_from_physics(physics)
    noise = SensorNoise(imu_orientation=0.01, gyro=0.02, accelerometer=0.1, encoder_pos=0.001, encoder_vel=0.05, seed=7)
    hook = SensorNoiseHook(noise)
    samples = [hook(physics, clean) for _ in range(3000)]
    q = np.array([s.q_joints - clean.q_joints for s in samples])
    gyro = np.array([s.imu_gyro_b - clean.imu_gyro_b for s in samples])
    acc = np.array([s.imu_acc_b - clean.imu_acc_b for s in samples])
    vel = np.array([s.v_joints - clean.v_joints for s in samples])
    for values, std in ((q, 0.001), (gyro, 0.02), (acc, 0.1), (vel, 0.05)):
        assert np.std(values) == pytest.approx(std, rel=0.05)
        assert abs(np.mean(values)) < 0.1 * std
    # Attitude noise: a rotation of about the requested angle per axis, still a unit quaternion.
    quats = np.array([s.imu_quat_xyzw for s in samples])
    np.testing.assert_allclose(np.linalg.norm(quats, axis=1), 1.0, atol=1e-12)
    angles = 2 * np.arccos(np.clip(np.abs(quats @ clean.imu_quat_xyzw), 0, 1))
    assert np.sqrt(np.mean(angles**2)) == pytest.approx(0.01 * math.sqrt(3), rel=0.05)
    hook.reset()  # the stream restarts from its seed
    np.testing.assert_array_equal(hook(physics, clean).q_joints, samples[0].q_joints)
    assert SensorNoiseHook(SensorNoise())(physics, clean) is clean  # no noise: the reading untouched


# --- replay -----------------------------------------------------------------------------------
def test_an_episode_replays_identically_in_process_and_in_a_worker():
    payload = {
        "key": SPEC.key("linear"),
        "spec": SPEC.to_dict(),
        "variant": "linear",
        "scenario": "test",
        "case": "all-perturbations",
        "keep_series": True,
        "timed": True,
    }
    first = run_job(payload)
    second = run_job(payload)
    assert "error" not in first, first.get("error")
    with ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn")) as pool:
        remote = pool.submit(run_job, payload).result()
    assert first["metrics"] == second["metrics"] == remote["metrics"]
    for name, values in first["series_arrays"].items():
        if name in ("mpc_solve_time", "tick_time", "wbc_time"):  # wall clock
            continue
        np.testing.assert_array_equal(values, remote["series_arrays"][name], err_msg=name)
    assert first["timing_metrics"]["mpc_solve_median_ms"] > 0
    m = first["metrics"]
    assert m["fell"] is False and m["duration"] == pytest.approx(2.0)
    assert m["push_survived"] is True and m["push_dv"] > 0.2
    assert 0 < m["peak_torque"] <= 2.7 + 1e-9
    assert 0 < m["slip_mean"] <= m["slip_max"]


def test_sensor_noise_reaches_the_stack_at_every_tick_and_spares_the_observation():
    noise = SensorNoise(gyro=0.02, encoder_pos=0.001, seed=1)
    seen = []

    def hook(physics, measurement):
        clean = measurement_from_physics(physics)
        seen.append(np.r_[measurement.imu_gyro_b - clean.imu_gyro_b, measurement.q_joints - clean.q_joints])
        return measurement

    env = gym.make(
        solo_gym.ENV_ID,
        controller="linear",
        sensor_noise=noise,
        measurement_hook=hook,
        episode_duration=0.2,
        visual_meshes=False,
    )
    env.reset(seed=3)
    assert len(seen) == 1  # the stack's reset reading
    for _ in range(5):
        obs, *_ = env.step(np.zeros(8))
    assert len(seen) == 1 + 5 * env.unwrapped.ticks_per_step  # every control tick
    errors = np.array(seen)
    assert np.std(errors[:, :3]) == pytest.approx(0.02, rel=0.15)
    assert np.std(errors[:, 3:]) == pytest.approx(0.001, rel=0.15)
    physics = env.unwrapped.physics
    np.testing.assert_array_equal(obs[env.unwrapped.obs_layout["joint_pos"]], physics.encoder_pos())
    # Each reset restarts the stream: the same seed gives the same readings.
    first = errors[0].copy()
    seen.clear()
    env.reset(seed=3)
    np.testing.assert_array_equal(seen[0], first)
    env.close()


@pytest.mark.parametrize("speed", [0.15, 0.3, 0.6, 1.2])
def test_a_field_walk_lasts_until_its_command_has_the_base_past_the_field(speed):
    from solo_gym.episodes import STEP_DT, episode_command, field_slack, field_spec
    from solo_gym.metrics import CROSSED_PAST

    spec = field_spec("gaps", seed=3, speed=speed)
    command = episode_command(spec)
    times = np.arange(0.0, spec.duration, STEP_DT)
    travelled = np.cumsum([command(t)[0] * STEP_DT for t in times])  # the commanded forward distance
    target = spec.terrain.layout().field_end + CROSSED_PAST
    reached = times[np.searchsorted(travelled, target)]
    slack = field_slack(speed)  # 1 s, longer for a slower walk: the time to cover 0.3 m at its speed
    assert slack == pytest.approx(max(1.0, 0.3 / speed))
    assert spec.duration - slack - 0.05 <= reached <= spec.duration - slack + 0.05
    assert spec.speed == speed and spec.steer and spec.terrain.seed == 3


def test_bench_episodes_script_smoke():
    from processes import run_script  # tests/processes.py

    args = ["--variants", "linear", "--repeats", "1", "--duration", "0.4", "--json"]
    run = run_script("bench_episodes.py", *args)
    assert "per-tick hook (RTF)" in run.stderr  # --json: the table goes to stderr
    figures = json.loads(run.stdout)["linear"]
    for name in ("native_plant_rtf", "per_tick_hook_rtf", "ratio"):
        assert math.isfinite(figures[name]) and figures[name] > 0, name
    # The same episode through the native plant's statistics and through a per-tick Python hook:
    # the same metrics, to the benchmark's own tolerance.
    plant, hook = figures["metrics"]["native_plant"], figures["metrics"]["per_tick_hook"]
    assert plant.keys() == hook.keys()
    for name, want in hook.items():
        if isinstance(want, float):
            assert math.isclose(plant[name], want, rel_tol=1e-9, abs_tol=1e-12), name
        else:
            assert plant[name] == want, name
    assert plant["termination"] == "time_limit" and plant["fell"] is False
