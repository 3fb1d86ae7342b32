"""Small geometry of the stack: yaw angles, rotations about z, cross-product matrices, the friction pyramid.

Every function takes scalars or arrays with leading batch dimensions. Angles are radians;
a rotation by ``yaw`` turns a vector of a frame yawed by ``yaw`` into its parent frame
(``R(yaw) @ v_local = v_parent``). The element-wise helpers fix their order of operations
(documented per function) so that call sites give the same floating-point results as before.
"""

from __future__ import annotations

import numpy as np


def yaw_from_quat_xyzw(quat: np.ndarray) -> np.ndarray | float:
    """Return the yaw (heading, ZYX convention), radians, of quaternions (..., 4) in the order x y z w (pinocchio's)."""
    quat = _last_dim(quat, 4, "quaternion (x y z w)")
    x, y, z, w = np.moveaxis(quat, -1, 0)
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def yaw_from_quat_wxyz(quat: np.ndarray) -> np.ndarray | float:
    """Return the yaw (heading, ZYX convention), radians, of quaternions (..., 4) in the order w x y z (MuJoCo's)."""
    quat = _last_dim(quat, 4, "quaternion (w x y z)")
    w, x, y, z = np.moveaxis(quat, -1, 0)
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def yaw_from_matrix(rotation: np.ndarray) -> np.ndarray | float:
    """Return the yaw (heading, ZYX convention), radians, of rotation matrices (..., 3, 3): atan2(R[1, 0], R[0, 0])."""
    rotation = np.asarray(rotation, dtype=float)
    if rotation.shape[-2:] != (3, 3):
        raise ValueError(f"rotation must have shape (..., 3, 3), got {rotation.shape}")
    return np.arctan2(rotation[..., 1, 0], rotation[..., 0, 0])


def rot2(yaw: np.ndarray | float) -> np.ndarray:
    """Return the planar rotations (..., 2, 2) [[c, -s], [s, c]] of ``yaw`` (...)."""
    c, s = np.cos(yaw), np.sin(yaw)
    if np.ndim(yaw) == 0:  # the per-tick case: one small array, no stacking
        return np.array([[c, -s], [s, c]])
    return np.stack([np.stack([c, -s], axis=-1), np.stack([s, c], axis=-1)], axis=-2)


def rot_z(yaw: np.ndarray | float) -> np.ndarray:
    """Return the rotations (..., 3, 3) about z by ``yaw`` (...)."""
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.zeros((*np.shape(yaw), 3, 3))
    rot[..., 0, 0], rot[..., 0, 1], rot[..., 1, 0], rot[..., 1, 1], rot[..., 2, 2] = c, -s, s, c, 1.0
    return rot


def rotate_xy(yaw: np.ndarray | float, xy: np.ndarray) -> np.ndarray:
    """Return R(yaw) xy (..., 2), computed as (c x - s y, s x + c y); ``yaw`` broadcasts against xy[..., 0]."""
    xy = np.asarray(xy, dtype=float)
    c, s = np.cos(yaw), np.sin(yaw)
    x, y = xy[..., 0], xy[..., 1]
    return np.stack([c * x - s * y, s * x + c * y], axis=-1)


def transform_xy(origin_xy: np.ndarray, yaw: np.ndarray | float, local_xy: np.ndarray) -> np.ndarray:
    """Return origin + R(yaw) local (..., 2), computed as (o_x + c l_x - s l_y, o_y + s l_x + c l_y).

    The points ``local_xy`` of a frame at ``origin_xy`` yawed by ``yaw`` in its parent frame;
    the three arguments broadcast against each other (per coordinate).
    """
    origin_xy = np.asarray(origin_xy, dtype=float)
    local_xy = np.asarray(local_xy, dtype=float)
    c, s = np.cos(yaw), np.sin(yaw)
    lx, ly = local_xy[..., 0], local_xy[..., 1]
    x = origin_xy[..., 0] + c * lx - s * ly
    y = origin_xy[..., 1] + s * lx + c * ly
    return np.stack([x, y], axis=-1)


def skew(v: np.ndarray) -> np.ndarray:
    """Return the cross-product matrices (..., 3, 3) of vectors v (..., 3): skew(a) @ b = a × b."""
    v = _last_dim(v, 3, "vector")
    s = np.zeros((*v.shape[:-1], 3, 3))
    s[..., 0, 1] = -v[..., 2]
    s[..., 0, 2] = v[..., 1]
    s[..., 1, 0] = v[..., 2]
    s[..., 1, 2] = -v[..., 0]
    s[..., 2, 0] = -v[..., 1]
    s[..., 2, 1] = v[..., 0]
    return s


def friction_pyramid(mu: float) -> np.ndarray:
    """Return the rows K (4, 3) of one foot's linearised friction cone: K f <= 0 is |fx| <= μ fz, |fy| <= μ fz.

    Row order: +fx, -fx, +fy, -fy (paper eq. 7, 20). Callers append their own normal-force rows.
    """
    return np.array(
        [
            [1.0, 0.0, -mu],
            [-1.0, 0.0, -mu],
            [0.0, 1.0, -mu],
            [0.0, -1.0, -mu],
        ]
    )


def _last_dim(value: np.ndarray, n: int, what: str) -> np.ndarray:
    """Return ``value`` as a float array whose last dimension is n, or raise ValueError."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0 or arr.shape[-1] != n:
        raise ValueError(f"{what} must have shape (..., {n}), got {arr.shape}")
    return arr
