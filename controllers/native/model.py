"""The C++ robot model the native blocks share, built once from the Python model's URDF."""

from __future__ import annotations

import functools

from controllers.native import require_native
from controllers.robot import FOOT_FRAMES, JOINT_NAMES, RobotModel, solo12_urdf_path


@functools.cache
def _native_model(urdf_path: str):
    return require_native().RobotModel(urdf_path, list(FOOT_FRAMES), list(JOINT_NAMES))


def native_robot(robot: RobotModel):
    """Return the C++ model of ``robot`` (built once from the same URDF; frame ids checked)."""
    model = _native_model(solo12_urdf_path())
    if tuple(model.foot_frame_ids) != tuple(robot.foot_frame_ids):
        raise RuntimeError(
            f"native model foot frames {tuple(model.foot_frame_ids)} differ from the Python model's "
            f"{tuple(robot.foot_frame_ids)}"
        )
    return model
