"""The stack's geometry helpers against pinocchio and plain definitions."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from controllers.geometry import (
    friction_pyramid,
    rot2,
    rot_z,
    rotate_xy,
    skew,
    transform_xy,
    yaw_from_matrix,
    yaw_from_quat_wxyz,
    yaw_from_quat_xyzw,
)


def random_rotations(n: int, seed: int = 0) -> list[pin.Quaternion]:
    rng = np.random.default_rng(seed)
    rpy = rng.uniform([-0.6, -0.6, -np.pi], [0.6, 0.6, np.pi], size=(n, 3))
    return [pin.Quaternion(pin.rpy.rpyToMatrix(r)) for r in rpy]


def test_yaw_from_quaternions_in_both_orders_and_from_matrices_matches_pinocchio():
    quats = random_rotations(50)
    expected = np.array([pin.rpy.matrixToRpy(q.matrix())[2] for q in quats])
    xyzw = np.array([q.coeffs() for q in quats])  # pinocchio's coeffs() are x y z w
    wxyz = xyzw[:, [3, 0, 1, 2]]
    np.testing.assert_allclose(yaw_from_quat_xyzw(xyzw), expected, atol=1e-12)
    np.testing.assert_allclose(yaw_from_quat_wxyz(wxyz), expected, atol=1e-12)
    np.testing.assert_allclose(yaw_from_matrix(np.array([q.matrix() for q in quats])), expected, atol=1e-12)
    assert yaw_from_quat_xyzw(xyzw[0]) == pytest.approx(expected[0], abs=1e-12)  # one quaternion: a scalar
    with pytest.raises(ValueError, match=r"quaternion \(w x y z\) must have shape \(\.\.\., 4\), got \(3,\)"):
        yaw_from_quat_wxyz(np.zeros(3))
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 3, 3\)"):
        yaw_from_matrix(np.eye(2))


def test_rotations_about_z_agree_and_rotate_points():
    yaws = np.linspace(-3.0, 3.0, 7)
    r3 = rot_z(yaws)
    r2 = rot2(yaws)
    assert r3.shape == (7, 3, 3) and r2.shape == (7, 2, 2)
    for yaw, a, b in zip(yaws, r3, r2, strict=True):
        np.testing.assert_allclose(a, pin.rpy.rpyToMatrix(0.0, 0.0, yaw), atol=1e-15)
        np.testing.assert_array_equal(b, a[:2, :2])
        np.testing.assert_array_equal(rot2(yaw), b)  # the scalar form is the same matrix
        np.testing.assert_array_equal(rot_z(yaw), a)
    points = np.random.default_rng(1).standard_normal((7, 2))
    np.testing.assert_allclose(rotate_xy(yaws, points), np.einsum("nij,nj->ni", r2, points), atol=1e-15)
    origin = np.array([0.3, -1.2])
    np.testing.assert_allclose(transform_xy(origin, yaws, points), origin + rotate_xy(yaws, points), atol=1e-15)
    # Broadcasting: one yaw per row of points (n, 4, 2) against one local set (4, 2).
    local = points[:4]
    out = transform_xy(np.zeros((3, 4, 2)), yaws[:3, None], local)
    np.testing.assert_allclose(out[2], rotate_xy(yaws[2], local), atol=1e-15)


def test_skew_is_the_cross_product():
    rng = np.random.default_rng(2)
    a, b = rng.standard_normal((5, 3)), rng.standard_normal((5, 3))
    np.testing.assert_allclose(skew(a) @ b[..., None], np.cross(a, b)[..., None], atol=1e-15)
    np.testing.assert_array_equal(skew(a[0]), pin.skew(a[0]))
    with pytest.raises(ValueError, match="vector must have shape"):
        skew(np.zeros(2))


def test_friction_pyramid_accepts_forces_inside_the_cone_only():
    mu = 0.9
    rows = friction_pyramid(mu)
    assert rows.shape == (4, 3)
    inside = np.array([0.8 * mu * 10.0, -0.5 * mu * 10.0, 10.0])
    assert np.all(rows @ inside <= 0.0)
    for axis in (0, 1):
        for sign in (1.0, -1.0):
            outside = np.array([0.0, 0.0, 10.0])
            outside[axis] = sign * 1.01 * mu * 10.0
            assert np.sum(rows @ outside > 0.0) == 1  # exactly one row catches each side
