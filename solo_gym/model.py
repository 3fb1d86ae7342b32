"""Build the MuJoCo model of Solo-12 from the example-robot-data URDF, and wrap its physics.

The URDF is the one pinocchio loads in ``controllers.robot``, so masses, inertias and
kinematics match the controller's model by construction (checked in ``tests/test_model.py``).
MuJoCo's URDF import yields a fixed base; :func:`build_spec` adds the free joint, the floor,
primitive contact geometry, torque motors, sensors, sites, a light and a camera with ``MjSpec``.

MuJoCo conventions (verified on mujoco 4.0.1, see ``solo_gym.conversions``): qpos (19,) =
[base position in world (3), base quaternion wxyz (4), joints (12)]; qvel (18,) = [base-origin
linear velocity in the WORLD frame (3), angular velocity in the BASE frame (3), joints (12)].
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace
from typing import NamedTuple

import mujoco
import numpy as np

from controllers.config import LEGS, N_JOINTS, PDConfig, q_init_joints
from controllers.robot import FOOT_FRAMES, FOOT_RADIUS, JOINT_NAMES, solo12_mesh_dir, solo12_urdf_path
from solo_gym.mujoco_log import route_mujoco_warnings
from solo_gym.perturbations import ExtraMass
from solo_gym.terrain import FieldLayout, FootholdMap
from solo_gym.validation import check_instances

# MuJoCo's warnings go to logging, not to stdout and a MUJOCO_LOG.TXT in the user's directory
# (also in compare's worker processes, which import this module but never run the CLI).
route_mujoco_warnings()

# --- Names of model elements (one place, mujoco_playground style) ---------------------------
BASE_BODY = "base_link"
FREE_JOINT = "root"
FLOOR_GEOM = "floor"
TRUNK_GEOM = "trunk"
IMU_SITE = "imu"
TRACKING_CAMERA = "track"
FOOT_BODIES = FOOT_FRAMES  # URDF FOOT links, kept as bodies (fusestatic off): origin = FOOT frame
FOOT_GEOMS = tuple(f"{leg}_foot" for leg in LEGS)
SHANK_BODIES = tuple(f"{leg}_LOWER_LEG" for leg in LEGS)
SHANK_GEOMS = tuple(f"{leg}_shank" for leg in LEGS)
FIELD_BOX = "field_box"  # field_box_<i>: the pool of box geoms a field's tops are placed in
FOOT_SITES = tuple(f"{leg}_foot" for leg in LEGS)
SENSOR_IMU_QUAT = "imu_quat"
SENSOR_IMU_GYRO = "imu_gyro"
SENSOR_IMU_ACC = "imu_acc"
SENSOR_JOINT_POS = tuple(f"{name}_pos" for name in JOINT_NAMES)
SENSOR_JOINT_VEL = tuple(f"{name}_vel" for name in JOINT_NAMES)

# --- Layout of MuJoCo state vectors -----------------------------------------------------------
NQ = 7 + N_JOINTS
NV = 6 + N_JOINTS
QPOS_BASE_POS = slice(0, 3)  # metres, world
QPOS_BASE_QUAT = slice(3, 7)  # wxyz, world_R_base
QPOS_JOINTS = slice(7, NQ)  # radians, order JOINT_NAMES
QVEL_BASE_LIN = slice(0, 3)  # metres/second, base origin, WORLD frame
QVEL_BASE_ANG = slice(3, 6)  # radians/second, BASE frame
QVEL_JOINTS = slice(6, NV)  # radians/second

# Joint position limits |q| <= limit, radians (authors' code, quadruped-reactive-walking); the URDF's are placeholders.
JOINT_LIMITS = {"HAA": 1.2, "HFE": 1.3, "KFE": 3.0}

# Robot geoms collide with the floor only (bit 0 of the floor's conaffinity): no foot-foot or
# foot-trunk contacts, which the real robot's geometry rules out in normal use anyway.
_FLOOR_BITS = (1, 1)  # contype, conaffinity
_ROBOT_BITS = (2, 1)
_VISUAL_GROUP = 1  # geom group of the URDF visual meshes
_COLLISION_GROUP = 3  # geom group of the primitive contact geometry (hidden in the viewer by default)
OFFSCREEN_WIDTH = 1280  # pixels, largest offscreen (rgb_array) image
OFFSCREEN_HEIGHT = 960


# Bumpy terrain (ModelConfig.terrain_height > 0): a heightfield over the area the scenarios walk
# in, its lowest points on the floor plane (z = 0) and its bumps above it.
TERRAIN_GEOM = "terrain"
TERRAIN_CENTRE = (2.5, 0.0)  # metres, world xy of the heightfield's centre
TERRAIN_HALF_SIZE = (5.0, 5.0)  # metres: x in [-2.5, 7.5], y in [-5, 5]
TERRAIN_SPACING = 0.025  # metres between grid points
TERRAIN_BUMP_WIDTH = 0.05  # metres, standard deviation of the Gaussian smoothing of white noise
TERRAIN_FLAT_RADIUS = (0.4, 0.8)  # metres: flat within the first radius of the origin, full bumps beyond the second
TERRAIN_MAX_HEIGHT = 0.1  # metres, sanity bound of terrain_height
TERRAIN_BASE = 0.05  # metres, depth of the heightfield's base box below its lowest point
# Friction patches (ModelConfig.terrain_friction_spread > 0): the heightfield is cut into square
# patches, each its own heightfield geom with its own seeded friction (see friction_patches).
TERRAIN_PATCH = 0.5  # metres, side of a friction patch (a multiple of TERRAIN_SPACING)
IMU_MAX_TILT = 0.1  # radians, sanity bound of imu_tilt
# Shanks (lower legs) collide with the ground as capsules from the knee towards the foot, stopping
# short of the foot sphere: on flat ground they cannot touch while the foot does (the capsule's
# lowest point stays SHANK_FOOT_GAP·cos - SHANK_RADIUS + FOOT_RADIUS > 0 above it), so flat-ground
# results do not change; over stones a shank can catch an edge.
SHANK_RADIUS = 0.01  # metres (the lower leg is ≈2 cm wide)
SHANK_FOOT_GAP = 0.02  # metres along the shank between the capsule's end and the foot-sphere centre
# Fields (ModelConfig.field): the floor plane is lowered to the pit floor and every top is a box
# geom of a pool, placed per field by place_field (no recompile): a pool compiled once serves
# every field with as many tops (pool sizes are powers of two from FIELD_POOL_MIN).
FIELD_POOL_MIN = 16
FIELD_PARKED_Z = -10.0  # metres: where unused pool boxes wait (also disabled for collisions)
FIELD_STONE_RGBA = (0.55, 0.5, 0.45, 1.0)
LOCAL_GROUND_RADIUS = 0.5  # metres: tops within this of a point make its local ground (trunk half-length + slack)


@dataclass(frozen=True)
class ModelConfig:
    """What the MuJoCo model is built from. Frozen: build a new model to change it."""

    physics_dt: float = 0.001  # seconds; the 1 ms control tick or a divisor of it
    friction: float = 1.0  # sliding friction of the floor, used for every foot contact (the authors simulated with 1.0)
    torque_limit: float = PDConfig.torque_limit  # Nm, saturation of the motor PD output
    visual_meshes: bool = True  # keep the URDF meshes as non-colliding visual geoms
    # Bumpy ground (outdoor scenario): a seeded heightfield of bumps up to terrain_height metres
    # above the floor plane, flat near the start (see bumpy_terrain). 0: flat floor only.
    terrain_height: float = 0.0  # metres
    terrain_seed: int = 0
    # Friction patches on the bumpy ground: each TERRAIN_PATCH square gets the friction
    # friction * (1 + spread * u), u uniform in [-1, 1] from terrain_seed. 0: one friction.
    terrain_friction_spread: float = 0.0
    # Mounting error of the IMU: roll and pitch (radians) of the IMU frame in the base frame. The
    # stack takes the IMU as aligned with the base, so its attitude estimate is off by as much.
    imu_tilt: tuple[float, float] = (0.0, 0.0)
    # Contact stiffness of the floor (MuJoCo solref time constant, seconds; ≥ 2 physics steps).
    # MuJoCo's default 0.02 lets the loaded feet sink ≈5 mm, which biases the kinematic height
    # estimate by as much and makes the robot drift ≈1.3 cm/s when trotting in place; 0.005
    # leaves ≈0.5 mm (measured with the linear stack, zero command, 5 s).
    contact_timeconst: float = 0.005
    # Point masses fixed to the base, merged into its mass, CoM and inertia (add_point_masses);
    # the controller's pinocchio model does not know them.
    extra_masses: tuple[ExtraMass, ...] = ()
    # A field of stones or gaps (solo_gym.terrain): tops at z = 0 as boxes of a pool, the floor
    # lowered to the pit floor. None: no field. Placed after compiling, so fields of the same
    # pool size share one compiled model (see place_field).
    field: FieldLayout | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "extra_masses", check_instances(self.extra_masses, ExtraMass, "extra_masses"))
        if self.field is not None and not isinstance(self.field, FieldLayout):
            raise TypeError(f"field must be a solo_gym.terrain.FieldLayout or None, got {type(self.field).__name__}")
        if self.field is not None and self.terrain_height > 0:
            raise ValueError("a field replaces the ground: it cannot go with bumpy terrain (terrain_height > 0)")
        ticks = 0.001 / self.physics_dt if self.physics_dt > 0 else 0.0
        if not (self.physics_dt > 0 and abs(ticks - round(ticks)) < 1e-9 and round(ticks) >= 1):
            raise ValueError(
                f"physics_dt must be 1 ms or an integer divisor of it (0.001, 0.0005, ...), got {self.physics_dt!r}"
            )
        if not (math.isfinite(self.friction) and self.friction > 0):
            raise ValueError(f"friction must be a positive finite number, got {self.friction!r}")
        if not (math.isfinite(self.contact_timeconst) and self.contact_timeconst >= 2 * self.physics_dt):
            raise ValueError(
                f"contact_timeconst must be at least 2 physics steps ({2 * self.physics_dt} s), "
                f"got {self.contact_timeconst!r}"
            )
        if not (math.isfinite(self.torque_limit) and self.torque_limit > 0):
            raise ValueError(f"torque_limit must be a positive finite number (Nm), got {self.torque_limit!r}")
        if not (math.isfinite(self.terrain_height) and 0.0 <= self.terrain_height <= TERRAIN_MAX_HEIGHT):
            raise ValueError(f"terrain_height must be in [0, {TERRAIN_MAX_HEIGHT}] m, got {self.terrain_height!r}")
        if (
            not isinstance(self.terrain_seed, (int, np.integer))
            or isinstance(self.terrain_seed, bool)
            or self.terrain_seed < 0
        ):
            raise ValueError(f"terrain_seed must be an integer >= 0, got {self.terrain_seed!r}")
        spread = self.terrain_friction_spread
        if not (isinstance(spread, (int, float)) and math.isfinite(spread) and 0.0 <= spread < 1.0):
            raise ValueError(f"terrain_friction_spread must be in [0, 1), got {spread!r}")
        if spread > 0 and self.terrain_height <= 0:
            raise ValueError(
                "terrain_friction_spread needs bumpy ground (terrain_height > 0): the patches are its parts"
            )
        try:
            tilt = tuple(float(a) for a in self.imu_tilt)
        except (TypeError, ValueError):
            tilt = ()
        if len(tilt) != 2 or not all(math.isfinite(a) and abs(a) <= IMU_MAX_TILT for a in tilt):
            raise ValueError(
                f"imu_tilt must be (roll, pitch) in radians, each within ±{IMU_MAX_TILT}, got {self.imu_tilt!r}"
            )
        object.__setattr__(self, "imu_tilt", tilt)


def _urdf_text() -> str:
    """Return the Solo-12 URDF with absolute mesh paths and MuJoCo import options."""
    with open(solo12_urdf_path(), encoding="utf-8") as f:
        text = f.read()
    text = text.replace("package://example-robot-data/robots/", solo12_mesh_dir().rstrip("/") + "/")
    # Import options, read by MuJoCo's URDF parser from a <mujoco> element inside <robot>:
    # keep the visual meshes (converted to contype=conaffinity=0 geoms), keep the FOOT links as
    # bodies so their origin (pinocchio's FOOT frame) carries the foot geometry, take inertias
    # from the URDF <inertial> elements only (every link has one), and never alter them.
    options = (
        '<mujoco><compiler discardvisual="false" fusestatic="false" strippath="false" '
        'balanceinertia="false" inertiafromgeom="false" boundmass="0" boundinertia="0"/></mujoco>'
    )
    start = text.index("<robot")
    end = text.index(">", start) + 1
    return text[:end] + options + text[end:]


def _look_at_quat(offset: np.ndarray) -> np.ndarray:
    """Return the wxyz quaternion of a camera at ``offset`` from its target, looking at it, z up."""
    z_cam = offset / np.linalg.norm(offset)  # MuJoCo cameras look along their -z axis
    x_cam = np.cross([0.0, 0.0, 1.0], z_cam)
    x_cam /= np.linalg.norm(x_cam)
    y_cam = np.cross(z_cam, x_cam)
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.column_stack([x_cam, y_cam, z_cam]).ravel())
    return quat


def _roll_pitch_quat(roll: float, pitch: float) -> list[float]:
    """Return the wxyz quaternion of R = Ry(pitch) Rx(roll) (roll about x first, then pitch about y)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    return [cp * cr, cp * sr, sp * cr, -sp * sr]


def _trunk_box(model: mujoco.MjModel, base_id: int) -> tuple[np.ndarray, np.ndarray]:
    """Return (centre (3,), half extents (3,)) of the base mesh's bounding box in the base frame."""
    for g in range(model.ngeom):
        if model.geom_bodyid[g] == base_id and model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
            mesh = model.geom_dataid[g]
            start, count = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
            rot = np.empty(9)
            mujoco.mju_quat2Mat(rot, model.geom_quat[g])
            verts = model.mesh_vert[start : start + count] @ rot.reshape(3, 3).T + model.geom_pos[g]
            lo, hi = verts.min(axis=0), verts.max(axis=0)
            return (lo + hi) / 2, (hi - lo) / 2
    raise RuntimeError(f"no mesh geom on body {BASE_BODY!r} in the URDF import")


def build_spec(config: ModelConfig = ModelConfig(), field_pool: int = 0) -> mujoco.MjSpec:
    """Return the MjSpec of Solo-12 on a floor, ready to compile.

    ``field_pool`` > 0 adds that many parked box geoms for a field's tops (:func:`place_field`
    puts a layout in them); ``config.field`` itself is not built here.
    """
    spec = mujoco.MjSpec.from_string(_urdf_text())
    spec.modelname = "solo12"

    # The trunk box is fitted to the base mesh, so compile the bare import once to read it.
    bare = spec.compile()
    trunk_centre, trunk_half = _trunk_box(bare, mujoco.mj_name2id(bare, mujoco.mjtObj.mjOBJ_BODY, BASE_BODY))

    # Mesh collisions make the step several times slower than the primitives added below: drop
    # the URDF <collision> geoms.
    for geom in list(spec.geoms):
        if geom.group != _VISUAL_GROUP or not config.visual_meshes:
            spec.delete(geom)
    for geom in spec.geoms:
        geom.contype, geom.conaffinity = 0, 0
        geom.density = 0.0
    if not config.visual_meshes:
        for mesh in list(spec.meshes):
            spec.delete(mesh)

    spec.option.timestep = config.physics_dt
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_EULER  # explicit actuator forces, like the board
    spec.visual.global_.offwidth = OFFSCREEN_WIDTH
    spec.visual.global_.offheight = OFFSCREEN_HEIGHT
    spec.visual.quality.shadowsize = 4096
    spec.visual.headlight.diffuse = [0.4, 0.4, 0.4]
    spec.visual.headlight.ambient = [0.2, 0.2, 0.2]

    # Floor: a plane whose friction wins every contact (priority), so `friction` is the only knob.
    spec.add_texture(
        name="grid",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        width=512,
        height=512,
        rgb1=[0.22, 0.26, 0.30],
        rgb2=[0.32, 0.36, 0.40],
        mark=mujoco.mjtMark.mjMARK_EDGE,
        markrgb=[0.5, 0.5, 0.5],
    )
    spec.add_texture(
        name="sky",
        type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
        width=256,
        height=256,
        rgb1=[0.6, 0.75, 0.9],
        rgb2=[0.1, 0.15, 0.2],
    )
    floor_mat = spec.add_material(name="grid", texrepeat=[4, 4], texuniform=True, reflectance=0.1)
    floor_mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "grid"
    world = spec.worldbody
    world.add_geom(
        name=FLOOR_GEOM,
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[0.0, 0.0, 0.05],  # zero half-sizes: an infinite plane
        friction=[config.friction, 0.005, 0.0001],
        solref=[config.contact_timeconst, 1.0],
        priority=1,
        contype=_FLOOR_BITS[0],
        conaffinity=_FLOOR_BITS[1],
        material="grid",
    )

    if config.terrain_height > 0:
        _add_terrain(spec, config)
    if field_pool > 0:
        _add_field_pool(spec, config, field_pool)

    base = spec.body(BASE_BODY)
    base.add_freejoint(name=FREE_JOINT)
    base.add_geom(
        name=TRUNK_GEOM,
        type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=trunk_centre,
        size=trunk_half,
        density=0.0,  # inertias come from the URDF only
        contype=_ROBOT_BITS[0],
        conaffinity=_ROBOT_BITS[1],
        group=_COLLISION_GROUP,
        rgba=[0.9, 0.5, 0.2, 0.3],
    )
    # A spot light following the robot from above: its shadow map covers the robot wherever it walks.
    base.add_light(
        name="spot",
        type=mujoco.mjtLightType.mjLIGHT_SPOT,
        mode=mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM,
        pos=[0.5, -0.5, 2.0],
        dir=[-0.25, 0.25, -1.0],
        cutoff=35.0,
        exponent=2.0,
        diffuse=[0.8, 0.8, 0.8],
        specular=[0.2, 0.2, 0.2],
        castshadow=True,
    )
    # IMU at the base origin, axes of the base up to the mounting error imu_tilt.
    base.add_site(name=IMU_SITE, pos=[0.0, 0.0, 0.0], quat=_roll_pitch_quat(*config.imu_tilt))
    cam_offset = np.array([0.7, -1.0, 0.45])  # metres from the base, world axes
    base.add_camera(
        name=TRACKING_CAMERA,
        mode=mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM,
        pos=cam_offset,
        quat=_look_at_quat(cam_offset),
        fovy=45.0,
    )

    for body_name, geom_name, site_name in zip(FOOT_BODIES, FOOT_GEOMS, FOOT_SITES, strict=True):
        foot = spec.body(body_name)
        foot.add_geom(
            name=geom_name,
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[FOOT_RADIUS, 0.0, 0.0],
            density=0.0,
            contype=_ROBOT_BITS[0],
            conaffinity=_ROBOT_BITS[1],
            condim=3,
            group=_COLLISION_GROUP,
            rgba=[0.9, 0.5, 0.2, 0.5],
        )
        foot.add_site(name=site_name, size=[0.005, 0.0, 0.0])

    for body_name, foot_name, geom_name in zip(SHANK_BODIES, FOOT_BODIES, SHANK_GEOMS, strict=True):
        shank = spec.body(body_name)
        foot_pos = np.asarray(spec.body(foot_name).pos, dtype=float)  # foot-sphere centre in the shank frame
        end = foot_pos * (1.0 - SHANK_FOOT_GAP / float(np.linalg.norm(foot_pos)))
        shank.add_geom(
            name=geom_name,
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            fromto=[0.0, 0.0, 0.0, *end],
            size=[SHANK_RADIUS, 0.0, 0.0],
            density=0.0,  # inertias come from the URDF only
            contype=_ROBOT_BITS[0],
            conaffinity=_ROBOT_BITS[1],
            condim=3,
            group=_COLLISION_GROUP,
            rgba=[0.9, 0.5, 0.2, 0.3],
        )

    for name in JOINT_NAMES:
        joint = spec.joint(name)
        limit = JOINT_LIMITS[name.split("_")[1]]
        joint.range = [-limit, limit]
        joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        joint.actfrclimited = mujoco.mjtLimited.mjLIMITED_FALSE  # the URDF's 1000 Nm placeholder
        # Motor board PD as an affine actuator: force = ctrl - kp q - kd qdot, clamped to
        # ±torque_limit. With ctrl = kp q_des + kd v_des + tau_ff this is exactly the board's
        # clip(kp (q_des - q) + kd (v_des - v) + tau_ff) at every physics step (see Physics.step_pd).
        spec.add_actuator(
            name=name,
            target=name,
            trntype=mujoco.mjtTrn.mjTRN_JOINT,
            dyntype=mujoco.mjtDyn.mjDYN_NONE,
            gaintype=mujoco.mjtGain.mjGAIN_FIXED,
            biastype=mujoco.mjtBias.mjBIAS_AFFINE,
            gainprm=[1.0] + [0.0] * 9,
            biasprm=[0.0] * 10,
            ctrllimited=mujoco.mjtLimited.mjLIMITED_FALSE,
            forcelimited=mujoco.mjtLimited.mjLIMITED_TRUE,
            forcerange=[-config.torque_limit, config.torque_limit],
        )

    spec.add_sensor(
        name=SENSOR_IMU_QUAT,
        type=mujoco.mjtSensor.mjSENS_FRAMEQUAT,
        objtype=mujoco.mjtObj.mjOBJ_SITE,
        objname=IMU_SITE,
    )
    spec.add_sensor(
        name=SENSOR_IMU_GYRO,
        type=mujoco.mjtSensor.mjSENS_GYRO,
        objtype=mujoco.mjtObj.mjOBJ_SITE,
        objname=IMU_SITE,
    )
    spec.add_sensor(
        name=SENSOR_IMU_ACC,
        type=mujoco.mjtSensor.mjSENS_ACCELEROMETER,
        objtype=mujoco.mjtObj.mjOBJ_SITE,
        objname=IMU_SITE,
    )
    for kind, names in (
        (mujoco.mjtSensor.mjSENS_JOINTPOS, SENSOR_JOINT_POS),
        (mujoco.mjtSensor.mjSENS_JOINTVEL, SENSOR_JOINT_VEL),
    ):
        for joint_name, sensor_name in zip(JOINT_NAMES, names, strict=True):
            spec.add_sensor(name=sensor_name, type=kind, objtype=mujoco.mjtObj.mjOBJ_JOINT, objname=joint_name)
    return spec


def bumpy_terrain(seed: int) -> np.ndarray:
    """Return the normalised heights (nrow, ncol) in [0, 1] of the seeded bumpy ground.

    Row i is at y = centre_y - half_y + i * spacing, column j at x = centre_x - half_x + j * spacing
    (MuJoCo's heightfield layout). Gaussian-smoothed white noise from ``np.random.default_rng(seed)``,
    min-max normalised, faded to 0 near the origin so the robot starts on flat ground.
    """
    from scipy.ndimage import gaussian_filter

    fade = _terrain_fade()
    noise = np.random.default_rng(seed).standard_normal(fade.shape)
    bumps = gaussian_filter(noise, sigma=TERRAIN_BUMP_WIDTH / TERRAIN_SPACING, mode="reflect")
    low, high = np.percentile(bumps, [1.0, 99.0])  # spread the bumps over the whole height range
    bumps = np.clip((bumps - low) / (high - low), 0.0, 1.0)
    heights = bumps * fade
    return heights / heights.max()


@functools.cache
def _terrain_fade() -> np.ndarray:
    """Return the bumps' fade (nrow, ncol), read-only: 0 within the first flat radius, 1 beyond the second."""
    ncol = int(round(2 * TERRAIN_HALF_SIZE[0] / TERRAIN_SPACING)) + 1
    nrow = int(round(2 * TERRAIN_HALF_SIZE[1] / TERRAIN_SPACING)) + 1
    x = TERRAIN_CENTRE[0] - TERRAIN_HALF_SIZE[0] + TERRAIN_SPACING * np.arange(ncol)
    y = TERRAIN_CENTRE[1] - TERRAIN_HALF_SIZE[1] + TERRAIN_SPACING * np.arange(nrow)
    radius = np.hypot(x[None, :], y[:, None])
    r0, r1 = TERRAIN_FLAT_RADIUS
    a = np.clip((radius - r0) / (r1 - r0), 0.0, 1.0)
    fade = a * a * (3.0 - 2.0 * a)  # smoothstep 0 -> 1
    fade.setflags(write=False)
    return fade


def friction_patches(config: ModelConfig) -> np.ndarray:
    """Return the friction of each TERRAIN_PATCH square (rows along y, columns along x).

    ``config.friction * (1 + spread * u)`` with u uniform in [-1, 1] drawn from
    ``np.random.default_rng([terrain_seed, 1])`` (a stream apart from the bumps'); all equal to
    ``config.friction`` without spread.
    """
    n = int(round(2 * TERRAIN_HALF_SIZE[0] / TERRAIN_PATCH)), int(round(2 * TERRAIN_HALF_SIZE[1] / TERRAIN_PATCH))
    if config.terrain_friction_spread <= 0:
        return np.full((n[1], n[0]), config.friction)
    u = np.random.default_rng([config.terrain_seed, 1]).uniform(-1.0, 1.0, size=(n[1], n[0]))
    return config.friction * (1.0 + config.terrain_friction_spread * u)


def _terrain_pieces(
    config: ModelConfig,
) -> list[tuple[str, np.ndarray, tuple[float, float], tuple[float, float], float]]:
    """Return the heightfields of ``config``'s bumpy ground: (name, heights in [0, 1], centre xy, half size, friction).

    Without friction patches one heightfield with the floor's friction; with them one per patch,
    cut from the same heights (neighbours share their edge points, so the ground is seamless),
    each with its patch's friction (:func:`friction_patches`).
    """
    heights = bumpy_terrain(config.terrain_seed)
    if config.terrain_friction_spread <= 0:
        return [(TERRAIN_GEOM, heights, TERRAIN_CENTRE, TERRAIN_HALF_SIZE, config.friction)]
    frictions = friction_patches(config)
    step = int(round(TERRAIN_PATCH / TERRAIN_SPACING))  # grid intervals per patch side
    x0 = TERRAIN_CENTRE[0] - TERRAIN_HALF_SIZE[0]
    y0 = TERRAIN_CENTRE[1] - TERRAIN_HALF_SIZE[1]
    half = (TERRAIN_PATCH / 2, TERRAIN_PATCH / 2)
    return [
        (
            f"{TERRAIN_GEOM}_{i}_{j}",
            heights[i * step : (i + 1) * step + 1, j * step : (j + 1) * step + 1],
            (x0 + (j + 0.5) * TERRAIN_PATCH, y0 + (i + 0.5) * TERRAIN_PATCH),
            half,
            float(frictions[i, j]),
        )
        for i, j in np.ndindex(frictions.shape)
    ]


def _hfield_span(heights: np.ndarray) -> tuple[float, float, np.ndarray]:
    """Return (lowest point, span, the heights spanned over [0, 1] as float32) of a heightfield's normalised heights.

    MuJoCo spans a heightfield's data over [0, elevation]; a patch is given its own span and is
    raised to its lowest point, so every patch keeps the heights of the whole field.
    """
    low, high = float(heights.min()), float(heights.max())
    span = max(high - low, 1e-6)
    return low, span, ((heights - low) / span).astype(np.float32)


def _add_terrain(spec: mujoco.MjSpec, config: ModelConfig) -> None:
    """Add the bumpy heightfield(s) on the floor plane (same priority as the floor), each with its friction."""
    for name, heights, centre, half, friction in _terrain_pieces(config):
        low, span, data = _hfield_span(heights)
        nrow, ncol = heights.shape
        spec.add_hfield(
            name=name,
            size=[half[0], half[1], config.terrain_height * span, TERRAIN_BASE],
            nrow=nrow,
            ncol=ncol,
            userdata=data.ravel().tolist(),
        )
        spec.worldbody.add_geom(
            name=name,
            type=mujoco.mjtGeom.mjGEOM_HFIELD,
            hfieldname=name,
            pos=[centre[0], centre[1], config.terrain_height * low],
            friction=[friction, 0.005, 0.0001],
            solref=[config.contact_timeconst, 1.0],
            priority=1,
            contype=_FLOOR_BITS[0],
            conaffinity=_FLOOR_BITS[1],
            material="grid",
        )


def place_bumps(model: mujoco.MjModel, config: ModelConfig) -> None:
    """Give the model's heightfields the bumps of ``config`` (its terrain_seed and terrain_height), in place.

    ``model`` has the heightfields of ``config``'s ground (bumps, with or without friction
    patches: :func:`_ground`). Written as compiling writes them: the data, the elevation, the
    lift to the lowest point, the geoms' sizes and local boxes, then the world's midphase tree
    refitted (:func:`_refit_bvh`).
    """
    for name, heights, _, _, _ in _terrain_pieces(config):
        low, span, data = _hfield_span(heights)
        h = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_HFIELD, name)
        g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)
        if h < 0 or g < 0 or model.hfield_nrow[h] * model.hfield_ncol[h] != data.size:
            raise ValueError(f"the model has no heightfield {name!r} of {data.shape} points: another ground")
        adr = int(model.hfield_adr[h])
        model.hfield_data[adr : adr + data.size] = data.ravel()
        model.hfield_size[h, 2] = config.terrain_height * span
        model.geom_pos[g, 2] = config.terrain_height * low
        top, base = float(model.hfield_size[h, 2]), float(model.hfield_size[h, 3])
        model.geom_size[g, 2] = 0.25 * top + 0.5 * base
        model.geom_aabb[g, 2] = 0.5 * (top - base)
        model.geom_aabb[g, 5] = 0.5 * (top + base)
        sx, sy = float(model.geom_size[g, 0]), float(model.geom_size[g, 1])
        model.geom_rbound[g] = math.sqrt(sx * sx + sy * sy + max(top, base) ** 2)
    _refit_bvh(model, 0)


def _add_field_pool(spec: mujoco.MjSpec, config: ModelConfig, n: int) -> None:
    """Add ``n`` parked, non-colliding box geoms to the world for a field's tops (floor's friction and priority)."""
    spec.add_material(name="stone", rgba=list(FIELD_STONE_RGBA), reflectance=0.05)
    for i in range(n):
        spec.worldbody.add_geom(
            name=f"{FIELD_BOX}_{i}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            pos=[0.0, 0.0, FIELD_PARKED_Z],
            size=[0.01, 0.01, 0.01],
            friction=[config.friction, 0.005, 0.0001],
            solref=[config.contact_timeconst, 1.0],
            priority=1,
            # Compiled as colliding so that MuJoCo's midphase tree holds them (it leaves out
            # geoms that cannot collide); place_field disables the parked ones.
            contype=_FLOOR_BITS[0],
            conaffinity=_FLOOR_BITS[1],
            material="stone",
        )


def field_pool_size(field: FieldLayout | None) -> int:
    """Return the pool of box geoms a model needs for ``field`` (0 without): a power of two ≥ its tops."""
    if field is None:
        return 0
    return max(FIELD_POOL_MIN, 1 << (len(field.tops) - 1).bit_length())


def field_boxes(model: mujoco.MjModel) -> np.ndarray:
    """Return the geom ids of the model's field pool, in order (empty without one)."""
    ids = []
    while (g := mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"{FIELD_BOX}_{len(ids)}")) >= 0:
        ids.append(g)
    return np.array(ids, dtype=int)


def place_field(model: mujoco.MjModel, field: FieldLayout | None) -> None:
    """Put ``field``'s tops in the model's box pool and lower the floor to its pit floor, in place.

    Each top becomes a box from z = -depth to z = 0 (its top exactly at 0); unused boxes are
    parked below the floor and disabled for collisions. ``None`` parks every box and puts the
    floor back at z = 0. MuJoCo's midphase keeps a bounding-volume tree of the world body's geoms
    built at compile time, so the tree's boxes are refitted here; nothing else caches the geoms'
    placement but the "same frame" flags, cleared for the moved geoms. Raises ValueError if the
    pool is smaller than the field.
    """
    boxes = field_boxes(model)
    n_tops = 0 if field is None else len(field.tops)
    if n_tops > len(boxes):
        raise ValueError(f"the field has {n_tops} tops but the model's pool holds {len(boxes)} boxes")
    floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, FLOOR_GEOM)
    # A geom compiled at its body's frame (the floor at the origin) is flagged "same frame" and
    # its pos is then ignored by the kinematics: unflag the geoms moved here.
    model.geom_sameframe[floor] = mujoco.mjtSameFrame.mjSAMEFRAME_NONE
    model.geom_sameframe[boxes] = mujoco.mjtSameFrame.mjSAMEFRAME_NONE
    model.geom_pos[floor, 2] = 0.0 if field is None else -field.depth
    if n_tops:
        rects = field.rects
        half_z = field.depth / 2
        centre = np.column_stack([(rects[:, 0] + rects[:, 2]) / 2, (rects[:, 1] + rects[:, 3]) / 2])
        half = np.column_stack([(rects[:, 2] - rects[:, 0]) / 2, (rects[:, 3] - rects[:, 1]) / 2])
        used = boxes[:n_tops]
        model.geom_pos[used, 0:2] = centre
        model.geom_pos[used, 2] = -half_z  # top at -half_z + half_z = 0 exactly
        model.geom_size[used, 0:2] = half
        model.geom_size[used, 2] = half_z
        model.geom_contype[used], model.geom_conaffinity[used] = _FLOOR_BITS
    parked = boxes[n_tops:]
    model.geom_pos[parked] = (0.0, 0.0, FIELD_PARKED_Z)
    model.geom_size[parked] = 0.01
    model.geom_contype[parked] = 0
    model.geom_conaffinity[parked] = 0
    model.geom_rgba[parked, 3] = 0.0
    model.geom_rgba[boxes[:n_tops], 3] = 1.0
    model.geom_aabb[boxes, 0:3] = 0.0  # boxes' local bounding boxes: centred, half-sizes
    model.geom_aabb[boxes, 3:6] = model.geom_size[boxes]
    model.geom_rbound[boxes] = np.linalg.norm(model.geom_size[boxes], axis=1)
    _refit_bvh(model, 0)


def _refit_bvh(model: mujoco.MjModel, body: int) -> None:
    """Recompute the boxes of ``body``'s bounding-volume tree (body frame) from its geoms' placement.

    The tree's shape stays the compiled one; only the nodes' boxes change, each the union of its
    children's, so the midphase stays exact for geoms moved after compiling (world body geoms:
    identity orientation of the body; geom orientations are taken into account).
    """
    start, count = int(model.body_bvhadr[body]), int(model.body_bvhnum[body])
    if count == 0:
        return
    child = model.bvh_child[start : start + count]
    nodeid = model.bvh_nodeid[start : start + count]
    aabb = model.bvh_aabb[start : start + count]
    rot = np.empty(9)

    def fit(node: int) -> tuple[np.ndarray, np.ndarray]:
        g = int(nodeid[node])
        if g >= 0:  # a leaf: the geom's local box turned into the body frame
            mujoco.mju_quat2Mat(rot, model.geom_quat[g])
            r = rot.reshape(3, 3)
            centre = model.geom_pos[g] + r @ model.geom_aabb[g, 0:3]
            half = np.abs(r) @ model.geom_aabb[g, 3:6]
            lo, hi = centre - half, centre + half
        else:
            lo_a, hi_a = fit(int(child[node, 0]))
            lo_b, hi_b = fit(int(child[node, 1]))
            lo, hi = np.minimum(lo_a, lo_b), np.maximum(hi_a, hi_b)
        aabb[node, 0:3] = (lo + hi) / 2
        aabb[node, 3:6] = (hi - lo) / 2
        return lo, hi

    fit(0)
    model.bvh_aabb[start : start + count] = aabb


@functools.lru_cache(maxsize=8)
def _compiled(ground: ModelConfig, field_pool: int = 0) -> mujoco.MjModel:
    """Compile ``ground`` (a :func:`_ground` config) with ``field_pool`` parked boxes; cached per ground."""
    model = build_spec(ground, field_pool).compile()
    _check_layout(model)
    return model


def _ground(config: ModelConfig) -> tuple[ModelConfig, int]:
    """Return the model ``config`` is given in place from: its config and its field pool size.

    What is left out is written into a copy of that model in place (:func:`build_model`): the
    friction and extra masses (:func:`set_world`), the field's tops (:func:`place_field`) and the
    bumps' seed and height (:func:`place_bumps`). Only whether there are bumps and friction
    patches, the pool size and the rest of ``config`` (timestep, contact, meshes, sensors) need
    a model of their own.
    """
    bumps = config.terrain_height > 0
    ground = replace(
        config,
        friction=1.0,
        extra_masses=(),
        field=None,
        terrain_height=TERRAIN_MAX_HEIGHT / 2 if bumps else 0.0,
        terrain_seed=0,
        terrain_friction_spread=0.5 if config.terrain_friction_spread > 0 else 0.0,
    )
    return ground, field_pool_size(config.field)


def same_ground(a: ModelConfig, b: ModelConfig) -> bool:
    """Return whether a model of ``a`` takes ``b`` in place (:meth:`Physics.set_world`): the same :func:`_ground`."""
    return _ground(a) == _ground(b)


def add_point_masses(model: mujoco.MjModel, data: mujoco.MjData, body: int, masses: tuple[ExtraMass, ...]) -> None:
    """Merge point masses (positions in the body frame) into ``body``'s mass, CoM and inertia.

    The body's inertia about its new CoM is the old one moved by the parallel-axis theorem plus
    each point's m (|d|² I − d dᵀ); its principal axes and moments are written back to
    ``body_iquat``/``body_inertia``. ``mj_setConst`` then updates the derived constants.
    """
    if not masses:
        return
    m0 = float(model.body_mass[body])
    c0 = model.body_ipos[body].copy()
    rot0 = np.empty(9)
    mujoco.mju_quat2Mat(rot0, model.body_iquat[body])
    inertia0 = rot0.reshape(3, 3) @ np.diag(model.body_inertia[body]) @ rot0.reshape(3, 3).T
    points = [(m0, c0)] + [(m.mass, np.asarray(m.position, float)) for m in masses]
    total = sum(mi for mi, _ in points)
    com = sum(mi * pi for mi, pi in points) / total
    inertia = inertia0.copy()
    for mi, pi in points:
        d = pi - com
        inertia += mi * (np.dot(d, d) * np.eye(3) - np.outer(d, d))
    moments, axes = np.linalg.eigh(inertia)
    if np.linalg.det(axes) < 0:
        axes[:, 0] = -axes[:, 0]
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, axes.ravel())
    model.body_mass[body] = total
    model.body_ipos[body] = com
    model.body_inertia[body] = moments
    model.body_iquat[body] = quat
    mujoco.mj_setConst(model, data)


def set_world(model: mujoco.MjModel, data: mujoco.MjData, config: ModelConfig) -> None:
    """Give ``model`` the friction and extra masses of ``config`` in place, without compiling.

    ``model`` is :func:`build_model`'s of a config on the same ground (:func:`same_ground`): the
    ground's geoms (floor, heightfield patches, field pool) get the friction as :func:`build_spec`
    gives it, the base its compiled mass, CoM and inertia with the point masses merged as
    :func:`add_point_masses` does (``mj_setConst`` then, which uses ``data`` as scratch: reset it
    after). The same arrays as compiling ``config``, so the same simulation.
    """
    names = [FLOOR_GEOM] + [f"{FIELD_BOX}_{i}" for i in range(model.ngeom)]
    for name in names:
        g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)
        if g < 0 and name != FLOOR_GEOM:
            break  # the pool's boxes are numbered from 0
        model.geom_friction[g, 0] = config.friction
    if config.terrain_height > 0:
        if config.terrain_friction_spread <= 0:
            model.geom_friction[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, TERRAIN_GEOM), 0] = config.friction
        else:
            frictions = friction_patches(config)
            for i, j in np.ndindex(frictions.shape):
                g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"{TERRAIN_GEOM}_{i}_{j}")
                model.geom_friction[g, 0] = float(frictions[i, j])
    bare = _compiled(*_ground(config))  # cached: one compile per ground
    base = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, BASE_BODY)
    for name in ("body_mass", "body_ipos", "body_inertia", "body_iquat"):
        getattr(model, name)[base] = getattr(bare, name)[base]
    if config.extra_masses:
        add_point_masses(model, data, base, config.extra_masses)
    else:
        mujoco.mj_setConst(model, data)


def build_model(config: ModelConfig = ModelConfig()) -> mujoco.MjModel:
    """Return a fresh MjModel of Solo-12: its ground compiled once (then copied), the rest given in place.

    The compile is cached per ground (:func:`_ground`: bumps or not, friction patches or not, a
    field's pool size, timestep, ...); the copy gets the bumps (:func:`place_bumps`), the
    friction and extra masses (:func:`set_world`) and the field (:func:`place_field`). So the
    models of many worlds and grounds of one kind come from one compile, and a model takes
    another world of its kind in place (:meth:`Physics.set_world`) with the same arrays as a
    model built for it.
    """
    if not isinstance(config, ModelConfig):
        raise TypeError(f"config must be a ModelConfig, got {type(config).__name__}")
    model = _compiled(*_ground(config)).__copy__()
    _place_world(model, mujoco.MjData(model), config)  # its scratch MjData is dropped
    return model


def _place_world(model: mujoco.MjModel, data: mujoco.MjData, config: ModelConfig) -> None:
    """Write ``config``'s world into a model of its ground (:func:`_ground`): bumps, friction and masses, field."""
    if config.terrain_height > 0:
        place_bumps(model, config)
    set_world(model, data, config)
    if config.field is not None:  # a pool: place_field flags its geoms (floor included) as moved
        place_field(model, config.field)  # after set_world: mj_setConst recomputes the "same frame" flags


def _check_layout(model: mujoco.MjModel) -> None:
    """Check that qpos/qvel follow the layout constants and the joints the order JOINT_NAMES."""
    if (model.nq, model.nv, model.nu) != (NQ, NV, N_JOINTS):
        raise RuntimeError(f"unexpected model sizes nq={model.nq} nv={model.nv} nu={model.nu}")
    root = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, FREE_JOINT)
    if root < 0 or model.jnt_qposadr[root] != 0 or model.jnt_type[root] != mujoco.mjtJoint.mjJNT_FREE:
        raise RuntimeError("the free joint must come first in qpos")
    for i, name in enumerate(JOINT_NAMES):
        j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        if j < 0 or model.jnt_qposadr[j] != QPOS_JOINTS.start + i or model.jnt_dofadr[j] != QVEL_JOINTS.start + i:
            raise RuntimeError(f"joint {name} is not at index {i} of the joint block")
        a = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name)
        if a != i or model.actuator_trnid[a, 0] != j:
            raise RuntimeError(f"actuator {i} does not drive joint {name}")


def _sensor_slice(model: mujoco.MjModel, name: str) -> slice:
    i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, name)
    if i < 0:
        raise KeyError(f"sensor {name!r} not in the model")
    adr = int(model.sensor_adr[i])
    return slice(adr, adr + int(model.sensor_dim[i]))


def _block_slice(model: mujoco.MjModel, names: tuple[str, ...]) -> slice:
    """Return the one slice of sensordata covering the scalar sensors ``names`` in order."""
    first = _sensor_slice(model, names[0])
    block = slice(first.start, first.start + len(names))
    for k, name in enumerate(names):
        if _sensor_slice(model, name).start != block.start + k:
            raise RuntimeError(f"sensors {names} are not contiguous in sensordata")
    return block


# Trunk higher than this above the floor (metres) cannot be in contact (geom margins are 0).
_CONTACT_CHECK_CLEARANCE = 0.005


class SensorSlices(NamedTuple):
    """Where each sensor lives in ``MjData.sensordata``."""

    imu_quat: slice  # (4,) world_R_imu, wxyz
    imu_gyro: slice  # (3,) rad/s, IMU frame
    imu_acc: slice  # (3,) m/s², IMU frame, proper acceleration
    joint_pos: slice  # (12,) rad, order JOINT_NAMES
    joint_vel: slice  # (12,) rad/s


# MuJoCo's own checks for a blown-up state (each resets MjData and counts a warning):
# non-finite or huge qpos / qvel (mj_checkPos, mj_checkVel in every mj_step and mj_step1) and qacc.
_DIVERGENCE_WARNINGS = tuple(
    int(w)
    for w in (
        mujoco.mjtWarning.mjWARN_BADQPOS,
        mujoco.mjtWarning.mjWARN_BADQVEL,
        mujoco.mjtWarning.mjWARN_BADQACC,
    )
)


class Physics:
    """Solo-12's MjModel and MjData with named accessors (dm_control style).

    Every accessor returns a copy, never a view into MjData. Frames and units are in the
    names: ``*_world`` in the world frame, ``*_base`` in the base frame; metres, radians, seconds.
    """

    def __init__(
        self, model: mujoco.MjModel, field: FieldLayout | None = None, config: ModelConfig | None = None
    ) -> None:
        """Wrap ``model``; ``field``: the layout placed in its pool (:func:`place_field`), if any.

        ``config``: the config ``model`` was built from (:meth:`from_config`), which
        :meth:`set_world` needs; its field is then ``field``.
        """
        _check_layout(model)
        self.model = model
        self.config = config
        self.field = field if config is None else config.field
        self.foothold_map = None if self.field is None else FootholdMap(self.field)
        self.data = mujoco.MjData(model)
        self.sensor_slices = SensorSlices(
            imu_quat=_sensor_slice(model, SENSOR_IMU_QUAT),
            imu_gyro=_sensor_slice(model, SENSOR_IMU_GYRO),
            imu_acc=_sensor_slice(model, SENSOR_IMU_ACC),
            joint_pos=_block_slice(model, SENSOR_JOINT_POS),
            joint_vel=_block_slice(model, SENSOR_JOINT_VEL),
        )
        self.floor_geom = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, FLOOR_GEOM)
        self.trunk_geom = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, TRUNK_GEOM)
        self.foot_geoms = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in FOOT_GEOMS])
        self.shank_geoms = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in SHANK_GEOMS])
        self.foot_sites = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, n) for n in FOOT_SITES])
        self.base_body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, BASE_BODY)
        self.torque_limit = float(model.actuator_forcerange[0, 1])
        self._kp = np.zeros(N_JOINTS)
        self._kd = np.zeros(N_JOINTS)
        self._ctrl = np.empty(N_JOINTS)
        self._warning_number = self.data.warning.number  # view into MjData: live counts
        # Views into MjData for the env's per-step code (read-only use; accessors return copies).
        self.qpos_view = self.data.qpos
        self.qvel_view = self.data.qvel
        self.sensordata_view = self.data.sensordata
        self.xmat_base_view = self.data.xmat[self.base_body]  # world_R_base, row-major (9,)
        self.actuator_force_view = self.data.actuator_force
        self._trunk_xpos = self.data.geom_xpos[self.trunk_geom]
        self._trunk_xmat = self.data.geom_xmat[self.trunk_geom]
        self._trunk_half = tuple(float(h) for h in model.geom_size[self.trunk_geom])
        self._warning_counts = self._divergence_warning_count()

    @classmethod
    def from_config(cls, config: ModelConfig = ModelConfig()) -> Physics:
        """Build the model from ``config`` and wrap it."""
        return cls(build_model(config), config=config)

    def set_world(self, config: ModelConfig) -> None:
        """Take the world of ``config`` on the same kind of ground (:func:`same_ground`) in place; reset after.

        Friction, extra masses, the field's tops and the bumps' seed and height: the model's
        arrays become those of :func:`build_model` of ``config``. Raises ValueError for another
        ground (build a new Physics).
        """
        if self.config is None:
            raise ValueError("set_world needs the physics' own config: build it with Physics.from_config")
        if not same_ground(self.config, config):
            raise ValueError(
                "another ground needs another model: bumps, friction patches and the field's pool size "
                f"must match, got {_ground(config)[0]} (pool {field_pool_size(config.field)}) for a model of "
                f"{_ground(self.config)[0]} (pool {field_pool_size(self.config.field)})"
            )
        _place_world(self.model, self.data, config)
        self.config = config
        self.field = config.field
        self.foothold_map = None if config.field is None else FootholdMap(config.field)

    # --- state ---------------------------------------------------------------------------
    @property
    def time(self) -> float:
        """Simulated time, seconds."""
        return float(self.data.time)

    @property
    def timestep(self) -> float:
        """Physics step, seconds."""
        return float(self.model.opt.timestep)

    def reset(self) -> None:
        """Reset MjData to the model defaults and clear the divergence flag."""
        mujoco.mj_resetData(self.model, self.data)
        mujoco.mj_forward(self.model, self.data)
        self._warning_counts = self._divergence_warning_count()

    def set_state(self, qpos: np.ndarray, qvel: np.ndarray | None = None) -> None:
        """Set qpos (19,) and qvel (18,) (MuJoCo conventions, zero velocity if None), then forward."""
        qpos = np.asarray(qpos, dtype=float)
        qvel = np.zeros(NV) if qvel is None else np.asarray(qvel, dtype=float)
        if qpos.shape != (NQ,) or qvel.shape != (NV,):
            raise ValueError(f"expected qpos ({NQ},) and qvel ({NV},), got {qpos.shape} and {qvel.shape}")
        self.data.qpos[:] = qpos
        self.data.qvel[:] = qvel
        mujoco.mj_forward(self.model, self.data)

    def forward(self) -> None:
        """Recompute every derived quantity (kinematics, contacts, sensors) of the current state."""
        mujoco.mj_forward(self.model, self.data)

    def qpos(self) -> np.ndarray:
        """Return qpos (19,), MuJoCo layout."""
        return self.data.qpos.copy()

    def qvel(self) -> np.ndarray:
        """Return qvel (18,), MuJoCo layout (base linear velocity in the world frame)."""
        return self.data.qvel.copy()

    def base_pos_world(self) -> np.ndarray:
        """Return the base origin (3,), metres, world frame."""
        return self.data.qpos[QPOS_BASE_POS].copy()

    def base_quat_wxyz(self) -> np.ndarray:
        """Return the base orientation world_R_base as a quaternion (4,), wxyz."""
        return self.data.qpos[QPOS_BASE_QUAT].copy()

    def world_R_base(self) -> np.ndarray:
        """Return the base rotation matrix (3, 3), world from base."""
        return self.data.xmat[self.base_body].reshape(3, 3).copy()

    def base_linvel_world(self) -> np.ndarray:
        """Return the base-origin linear velocity (3,), metres/second, world frame."""
        return self.data.qvel[QVEL_BASE_LIN].copy()

    def base_angvel_base(self) -> np.ndarray:
        """Return the base angular velocity (3,), radians/second, base frame."""
        return self.data.qvel[QVEL_BASE_ANG].copy()

    def joint_pos(self) -> np.ndarray:
        """Return the joint positions (12,), radians, order JOINT_NAMES."""
        return self.data.qpos[QPOS_JOINTS].copy()

    def joint_vel(self) -> np.ndarray:
        """Return the joint velocities (12,), radians/second."""
        return self.data.qvel[QVEL_JOINTS].copy()

    def joint_torque(self) -> np.ndarray:
        """Return the motor torques applied in the last physics step (12,), Nm (saturated)."""
        return self.data.actuator_force.copy()

    # --- sensors -------------------------------------------------------------------------
    def imu_quat_wxyz(self) -> np.ndarray:
        """Return the IMU orientation world_R_imu (4,), wxyz (the IMU is aligned with the base)."""
        return self.data.sensordata[self.sensor_slices.imu_quat].copy()

    def imu_gyro(self) -> np.ndarray:
        """Return the IMU angular velocity (3,), radians/second, IMU (= base) frame."""
        return self.data.sensordata[self.sensor_slices.imu_gyro].copy()

    def imu_accelerometer(self) -> np.ndarray:
        """Return the IMU proper acceleration (3,), metres/second², IMU frame (+9.81 z at rest)."""
        return self.data.sensordata[self.sensor_slices.imu_acc].copy()

    def encoder_pos(self) -> np.ndarray:
        """Return the joint encoder positions (12,), radians."""
        return self.data.sensordata[self.sensor_slices.joint_pos].copy()

    def encoder_vel(self) -> np.ndarray:
        """Return the joint encoder velocities (12,), radians/second."""
        return self.data.sensordata[self.sensor_slices.joint_vel].copy()

    def foot_pos_world(self) -> np.ndarray:
        """Return the foot-sphere centres (4, 3), metres, world frame, order FL FR HL HR."""
        return self.data.site_xpos[self.foot_sites].copy()

    def foot_contacts(self) -> np.ndarray:
        """Return whether each foot sphere touches the floor (4,) bool."""
        ncon = self.data.ncon
        if ncon == 0:
            return np.zeros(len(self.foot_geoms), dtype=bool)
        geoms = self.data.contact.geom[:ncon]
        return np.isin(self.foot_geoms, geoms)

    def ground_level(self, xy: np.ndarray | None = None) -> float:
        """Return the local ground under ``xy`` (world, m; default: the base), metres.

        The level the robot walks on, which fall and clearance checks measure from: z = 0 on flat
        ground (bumps of a heightfield are not counted, as before) and on a field, where every top
        is at 0 — over a pit too while a top lies within LOCAL_GROUND_RADIUS; farther from every
        top, the pit floor. The lowered floor under a field is never the reference.
        """
        if self.foothold_map is None:
            return 0.0
        point = self.data.qpos[0:2] if xy is None else xy
        return float(self.foothold_map.ground_height(point, LOCAL_GROUND_RADIUS))

    def base_height(self) -> float:
        """Return the base origin's height above the local ground (:meth:`ground_level`), metres."""
        return float(self.qpos_view[2]) - self.ground_level()

    def trunk_clearance(self) -> float:
        """Return the height of the trunk box's lowest point above the local ground (z = 0 without a field), metres."""
        rot_z = self._trunk_xmat[6:9].tolist()  # world z row of world_R_trunk
        hx, hy, hz = self._trunk_half
        support = abs(rot_z[0]) * hx + abs(rot_z[1]) * hy + abs(rot_z[2]) * hz
        lowest = float(self._trunk_xpos[2]) - support
        if self.foothold_map is None:
            return lowest
        return lowest - self.ground_level(self._trunk_xpos[0:2])

    def trunk_touches_floor(self) -> bool:
        """Return whether the trunk box is in contact with the ground (floor, heightfield or a field's boxes)."""
        # Reading MjData.contact costs more than this check: look only when the box is close.
        if self.trunk_clearance() > _CONTACT_CHECK_CLEARANCE:
            return False
        ncon = self.data.ncon
        return ncon > 0 and bool((self.data.contact.geom[:ncon] == self.trunk_geom).any())

    def shanks_touch_ground(self) -> bool:
        """Return whether a lower leg (shank capsule) is in contact with the ground.

        Robot geoms collide with the ground only, so any contact of a shank is with the floor,
        a heightfield or a field's boxes.
        """
        ncon = self.data.ncon
        return ncon > 0 and bool(np.isin(self.data.contact.geom[:ncon], self.shank_geoms).any())

    def fell(
        self, min_base_height: float, cos_max_tilt: float, trunk_contact: bool = True, shank_contact: bool = False
    ) -> bool:
        """Return whether the robot has fallen: base lower than ``min_base_height`` m above the local
        ground, its z axis tilted beyond ``arccos(cos_max_tilt)``, (``trunk_contact``) the trunk on
        the ground or (``shank_contact``) a lower leg on the ground — the robot kneels.

        The env's termination check (``TerminationConfig``); on flat ground the same test as
        comparing the base's world z with the height.
        """
        if self.base_height() < min_base_height:
            return True
        if self.xmat_base_view[8] < cos_max_tilt:  # base z axis · world z
            return True
        if shank_contact and self.shanks_touch_ground():
            return True
        return trunk_contact and self.trunk_touches_floor()

    # --- actuation -----------------------------------------------------------------------
    def set_gains(self, kp: float | np.ndarray, kd: float | np.ndarray) -> None:
        """Set the motor-board PD gains: kp (Nm/rad), kd (Nm s/rad), scalars or (12,)."""
        kp_arr = np.broadcast_to(np.asarray(kp, dtype=float), (N_JOINTS,))
        kd_arr = np.broadcast_to(np.asarray(kd, dtype=float), (N_JOINTS,))
        if not (
            np.isfinite(kp_arr).all() and np.isfinite(kd_arr).all() and (kp_arr >= 0).all() and (kd_arr >= 0).all()
        ):
            raise ValueError(f"PD gains must be finite and >= 0, got kp={kp!r}, kd={kd!r}")
        self._kp[:] = kp_arr
        self._kd[:] = kd_arr
        self.model.actuator_biasprm[:, 1] = -self._kp
        self.model.actuator_biasprm[:, 2] = -self._kd

    @property
    def kp(self) -> np.ndarray:
        """Current PD stiffness per joint (12,), Nm/rad."""
        return self._kp.copy()

    @property
    def kd(self) -> np.ndarray:
        """Current PD damping per joint (12,), Nm s/rad."""
        return self._kd.copy()

    def step_pd(
        self,
        q_des: np.ndarray,
        v_des: np.ndarray,
        tau_ff: np.ndarray,
        kp: float | np.ndarray | None = None,
        kd: float | np.ndarray | None = None,
        n_substeps: int = 1,
    ) -> None:
        """Advance ``n_substeps`` physics steps under the motor-board PD, held targets.

        At every physics step MuJoCo applies tau = clip(kp (q_des - q) + kd (v_des - v) + tau_ff,
        ±torque_limit) with the q, v of that step: the affine actuators compute
        ctrl - kp q - kd v, with ctrl = kp q_des + kd v_des + tau_ff written once here, and clamp
        it to their forcerange. ``kp``/``kd`` (None: keep the current gains) are set first.
        Inputs: q_des (12,) rad, v_des (12,) rad/s, tau_ff (12,) Nm. Inputs are not validated
        here (hot loop); the env validates actions. Expects the position/velocity stage of
        MjData to be current (true after set_state, reset, forward and step_pd).
        """
        if n_substeps < 1:
            raise ValueError(f"n_substeps must be a positive integer, got {n_substeps!r}")
        if kp is not None or kd is not None:
            self.set_gains(self._kp if kp is None else kp, self._kd if kd is None else kd)
        ctrl = self._ctrl
        np.multiply(self._kp, q_des, out=ctrl)
        ctrl += self._kd * v_des
        ctrl += tau_ff
        self.data.ctrl[:] = ctrl
        # mj_step2 integrates from the position/velocity stage already computed for the current
        # state; the closing mj_step1 computes it for the new state. Same cost as
        # mj_step(n_substeps), but kinematics, contacts and the position/velocity sensors
        # (IMU orientation and gyro, encoders) end up describing the state reached, not the one
        # a step earlier. The accelerometer describes the last physics step.
        model, data = self.model, self.data
        mujoco.mj_step2(model, data)
        if n_substeps > 1:
            mujoco.mj_step(model, data, n_substeps - 1)
        mujoco.mj_step1(model, data)

    def pd_torque(self, q_des: np.ndarray, v_des: np.ndarray, tau_ff: np.ndarray) -> np.ndarray:
        """Return the board's torque (12,) for the current state, computed the explicit way (Nm)."""
        tau = (
            self._kp * (q_des - self.data.qpos[QPOS_JOINTS]) + self._kd * (v_des - self.data.qvel[QVEL_JOINTS]) + tau_ff
        )
        return np.clip(tau, -self.torque_limit, self.torque_limit)

    # --- health --------------------------------------------------------------------------
    def _divergence_warning_count(self) -> int:
        number = self._warning_number
        return int(number[_DIVERGENCE_WARNINGS[0]] + number[_DIVERGENCE_WARNINGS[1]] + number[_DIVERGENCE_WARNINGS[2]])

    def diverged(self) -> bool:
        """Return whether the simulation blew up since the last reset or clear_divergence.

        MuJoCo checks qpos and qvel for non-finite or huge values (> 1e10) at every step, and
        qacc after solving; on a failure it resets MjData to the model defaults and counts a
        warning. A changed count is the signal: the state is then finite but meaningless.
        """
        return self._divergence_warning_count() != self._warning_counts

    def clear_divergence(self) -> None:
        """Accept the current warning counts as the new baseline."""
        self._warning_counts = self._divergence_warning_count()

    # --- pickling ------------------------------------------------------------------------
    def get_state(self) -> np.ndarray:
        """Return the full integration state (time, qpos, qvel, act, warm start, ctrl, ...).

        Appended: the sensor readings and actuator forces of the last physics step, which the
        state does not determine (the accelerometer and the forces describe the step that led
        here, see :meth:`step_pd`), so that a restored copy reads exactly what the original reads.
        """
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        state = np.empty(mujoco.mj_stateSize(self.model, spec))
        mujoco.mj_getState(self.model, self.data, state, spec)
        return np.concatenate([state, self.data.sensordata, self.data.actuator_force])

    def restore_state(self, state: np.ndarray) -> None:
        """Restore a state of :meth:`get_state` and recompute derived quantities, warm start kept."""
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        n = mujoco.mj_stateSize(self.model, spec)
        n_sensor, n_actuator = self.model.nsensordata, self.model.nu
        state = np.asarray(state, dtype=float)
        if state.shape != (n + n_sensor + n_actuator,):
            raise ValueError(f"expected a state of shape ({n + n_sensor + n_actuator},), got {state.shape}")
        mujoco.mj_setState(self.model, self.data, state[:n], spec)
        mujoco.mj_forward(self.model, self.data)
        mujoco.mj_setState(self.model, self.data, state[:n], spec)  # mj_forward may touch the warm start
        self.data.sensordata[:] = state[n : n + n_sensor]
        self.data.actuator_force[:] = state[n + n_sensor :]


def standing_qpos(q_joints: np.ndarray | None = None, physics: Physics | None = None) -> np.ndarray:
    """Return qpos (19,) with the base level at the origin and the lowest foot on the floor.

    ``q_joints`` (12,) defaults to q_init. Uses ``physics`` (built if None) for the kinematics;
    its state is left at the returned configuration.
    """
    if physics is None:
        physics = Physics.from_config()
    qpos = np.zeros(NQ)
    qpos[QPOS_BASE_QUAT] = (1.0, 0.0, 0.0, 0.0)
    qpos[QPOS_JOINTS] = q_init_joints() if q_joints is None else q_joints
    physics.data.qpos[:] = qpos
    physics.data.qvel[:] = 0.0
    mujoco.mj_kinematics(physics.model, physics.data)
    qpos[2] = FOOT_RADIUS - physics.data.site_xpos[physics.foot_sites, 2].min()
    physics.set_state(qpos)
    return qpos
