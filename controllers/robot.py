"""The pinocchio model of Solo-12, built once from the example-robot-data URDF.

Conventions (pinocchio's): configuration q (19,) = [base position in world (3), base
quaternion xyzw (4), joints (12)]; velocity v (18,) = [base linear velocity in the base
frame (3), base angular velocity in the base frame (3), joint velocities (12)].
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from controllers.config import LEGS, N_JOINTS, q_init_joints
from controllers.dimensions import FOOT_RADIUS

URDF_SUBPATH = os.path.join("solo_description", "robots", "solo12.urdf")
FOOT_FRAMES = tuple(f"{leg}_FOOT" for leg in LEGS)
JOINT_NAMES = tuple(f"{leg}_{j}" for leg in LEGS for j in ("HAA", "HFE", "KFE"))

# Slices of pinocchio vectors.
Q_BASE_POS = slice(0, 3)
Q_BASE_QUAT = slice(3, 7)
Q_JOINTS = slice(7, 7 + N_JOINTS)
V_BASE_LIN = slice(0, 3)
V_BASE_ANG = slice(3, 6)
V_BASE = slice(0, 6)
V_JOINTS = slice(6, 6 + N_JOINTS)


def solo12_urdf_path() -> str:
    """Return the path of the Solo-12 URDF shipped by example-robot-data."""
    import example_robot_data

    robots_dir = example_robot_data.getModelPath(URDF_SUBPATH)
    path = os.path.normpath(os.path.join(robots_dir, URDF_SUBPATH))
    if not os.path.isfile(path):
        raise FileNotFoundError(f"Solo-12 URDF not found at {path}; reinstall example-robot-data")
    return path


def solo12_mesh_dir() -> str:
    """Return the folder that URDF mesh paths ``package://example-robot-data/robots/...`` refer to."""
    return os.path.dirname(os.path.dirname(os.path.dirname(solo12_urdf_path())))


@dataclass(frozen=True)
class RobotModel:
    """Pinocchio model of Solo-12 with a free-flyer root and its fixed quantities.

    Build with :meth:`load`. Holds only immutable data; each user creates its own
    ``pin.Data`` with ``model.createData()``.
    """

    model: pin.Model
    foot_frame_ids: tuple[int, ...]
    mass: float  # kg
    q_init: np.ndarray  # (19,) nominal stance, base at the origin with identity orientation
    com_offset_init: np.ndarray  # (3,) CoM in the base frame at q_init, metres
    inertia_init: np.ndarray  # (3, 3) composite rigid-body inertia about the CoM at q_init, kg m²
    foot_pos_base_init: np.ndarray  # (4, 3) foot-sphere centres in the base frame at q_init, metres

    @classmethod
    def load(cls) -> RobotModel:
        """Load the URDF and precompute the nominal-stance quantities."""
        model = pin.buildModelFromUrdf(solo12_urdf_path(), pin.JointModelFreeFlyer())
        names = tuple(model.names)[2:]
        if names != JOINT_NAMES:
            raise RuntimeError(f"unexpected joint order in the URDF: {names}, expected {JOINT_NAMES}")
        foot_ids = tuple(model.getFrameId(name) for name in FOOT_FRAMES)
        data = model.createData()
        q = pin.neutral(model)
        q[Q_JOINTS] = q_init_joints()
        pin.framesForwardKinematics(model, data, q)
        foot_pos = np.array([data.oMf[i].translation for i in foot_ids])
        pin.ccrba(model, data, q, np.zeros(model.nv))
        com = pin.centerOfMass(model, data, q)
        for arr in (q, foot_pos, com):
            arr.setflags(write=False)
        inertia = np.array(data.Ig.inertia)
        inertia.setflags(write=False)
        return cls(
            model=model,
            foot_frame_ids=foot_ids,
            mass=float(pin.computeTotalMass(model)),
            q_init=q,
            com_offset_init=com,
            inertia_init=inertia,
            foot_pos_base_init=foot_pos,
        )

    @property
    def standing_height(self) -> float:
        """Base height above the ground at q_init with the feet on the floor, metres."""
        return float(-self.foot_pos_base_init[:, 2].mean() + FOOT_RADIUS)
