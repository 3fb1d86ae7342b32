"""Foothold blocks of the reference stack: projection onto safe regions, assignment, the region penalty.

Hand-worked cases for the projection and the penalty; the penalty's gradient and Hessian against
central finite differences (tolerance about eps^(1/3)).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.footholds import (
    FootholdConfig,
    Halfspaces,
    RegionSet,
    assign_region,
    check_regions,
    halfspaces,
    project_targets,
    project_to_region,
    region_penalty,
    stack_halfspaces,
)
from controllers.robot import FOOT_RADIUS
from solo_gym.terrain import FIELD

SQUARE = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
TRIANGLE = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 2.0]])
FD_TOL = np.finfo(float).eps ** (1 / 3)  # ≈ 6e-6


def test_config_matches_the_robot_and_the_terrain():
    config = FootholdConfig()
    assert config.foot_radius == FOOT_RADIUS
    assert config.inset == pytest.approx(FIELD.inset)  # the terrain refuses tops narrower than 2 × inset


def test_halfspaces_of_the_unit_square():
    normals, offsets = halfspaces(SQUARE)
    np.testing.assert_allclose(normals, [[0, -1], [1, 0], [0, 1], [-1, 0]], atol=1e-15)
    np.testing.assert_allclose(offsets, [0, 1, 1, 0], atol=1e-15)


@pytest.mark.parametrize(
    ("point", "margin", "expected"),
    [
        ((0.5, 0.5), 0.1, (0.5, 0.5)),  # safe: itself
        ((1.5, 0.5), 0.1, (0.9, 0.5)),  # past one edge: onto the shrunk edge
        ((1.5, 1.5), 0.1, (0.9, 0.9)),  # past a corner: the shrunk corner
        ((0.5, 0.05), 0.2, (0.5, 0.2)),  # inside but too near the edge
        ((-3.0, 0.5), 0.0, (0.0, 0.5)),  # no margin: onto the edge itself
    ],
)
def test_projection_onto_the_square(point, margin, expected):
    np.testing.assert_allclose(project_to_region(np.array(point), SQUARE, margin), expected, atol=1e-12)


def test_projection_onto_the_triangle_by_hand():
    m = 0.1
    # Beyond the hypotenuse x + y <= 2: onto the shrunk one x + y = 2 - m√2, along (1, 1).
    q = project_to_region(np.array([2.0, 2.0]), TRIANGLE, m)
    np.testing.assert_allclose(q, [1 - m / math.sqrt(2), 1 - m / math.sqrt(2)], atol=1e-12)
    # Below the far corner: the shrunk corner where y = m meets x + y = 2 - m√2.
    q = project_to_region(np.array([3.0, -1.0]), TRIANGLE, m)
    np.testing.assert_allclose(q, [2 - m * math.sqrt(2) - m, m], atol=1e-12)
    # A margin larger than the inscribed circle (radius 2 / (2 + √2) ≈ 0.586): nothing is safe.
    assert project_to_region(np.array([0.5, 0.5]), TRIANGLE, 0.6) is None
    assert project_to_region(np.array([0.5, 0.5]), SQUARE, 0.51) is None


def test_assignment_picks_the_nearest_region_that_can_hold_the_foot():
    far = SQUARE + [2.0, 0.0]  # [2, 3] x [0, 1]
    thin = np.array([[1.2, 0.0], [1.3, 0.0], [1.3, 1.0], [1.2, 1.0]])  # 0.1 m wide
    assert assign_region(np.array([1.4, 0.5]), [SQUARE, far], 0.1)[0] == 0  # 0.5 m vs 0.7 m
    index, q = assign_region(np.array([1.7, 0.5]), [SQUARE, far], 0.1)
    assert index == 1 and np.allclose(q, [2.1, 0.5])
    assert assign_region(np.array([1.25, 0.5]), [SQUARE, thin, far], 0.0)[0] == 1  # inside: kept
    assert assign_region(np.array([1.25, 0.5]), [SQUARE, thin, far], 0.1)[0] == 0  # too thin for 0.1 m
    assert assign_region(np.array([0.5, 0.5]), [SQUARE], 0.6) == (-1, None)


def test_project_targets_keeps_targets_without_regions_and_moves_only_unsafe_ones():
    targets = np.array([[0.5, 0.5], [1.4, 0.5], [1.7, 0.5], [5.0, 5.0]])
    kept = project_targets(targets, None, 0.1)
    np.testing.assert_array_equal(kept.targets, targets)
    assert (kept.region == -1).all() and not kept.moved.any()
    out = project_targets(targets, [SQUARE, SQUARE + [2.0, 0.0]], 0.1)
    np.testing.assert_allclose(out.targets, [[0.5, 0.5], [0.9, 0.5], [2.1, 0.5], [2.9, 0.9]], atol=1e-12)
    np.testing.assert_array_equal(out.region, [0, 0, 1, 1])
    np.testing.assert_array_equal(out.moved, [False, True, True, True])


@pytest.mark.parametrize(
    ("regions", "message"),
    [
        ([SQUARE[::-1]], "counter-clockwise"),
        ([np.array([[0, 0], [2, 0], [1, 0.2], [2, 1], [0, 1]])], "convex"),
        ([np.array([[0, 0], [1, 0], [2, 0]])], "convex"),
        ([SQUARE[:2]], "k >= 3"),
        ([np.full((4, 2), np.nan)], "non-finite"),
        ("square", "sequence of polygons"),
    ],
)
def test_bad_regions_are_refused_with_what_was_expected(regions, message):
    with pytest.raises(ValueError, match=message):
        check_regions(regions)


def test_region_penalty_by_hand():
    square = halfspaces(SQUARE)
    value, grad, hess = region_penalty(np.array([0.5, 0.5]), square, 0.1, 2.0)
    assert value == 0.0 and not grad.any() and not hess.any()
    # Past the right edge: violation 1.2 - 1 + 0.1 = 0.3 -> 2·0.3² = 0.18, ∇ = 2·2·0.3 (1, 0).
    value, grad, hess = region_penalty(np.array([1.2, 0.5]), square, 0.1, 2.0)
    assert value == pytest.approx(0.18)
    np.testing.assert_allclose(grad, [1.2, 0.0], atol=1e-12)
    np.testing.assert_allclose(hess, [[4.0, 0.0], [0.0, 0.0]], atol=1e-12)
    # Past the top-right corner: violations 0.3 and 0.4 -> 2 (0.09 + 0.16) = 0.5.
    value, grad, hess = region_penalty(np.array([1.2, 1.3]), square, 0.1, 2.0)
    assert value == pytest.approx(0.5)
    np.testing.assert_allclose(grad, [1.2, 1.6], atol=1e-12)
    np.testing.assert_allclose(hess, 4.0 * np.eye(2), atol=1e-12)
    # Inside the region but within the margin of the left edge: still penalised.
    value, grad, _ = region_penalty(np.array([0.05, 0.5]), square, 0.1, 2.0)
    assert value == pytest.approx(2.0 * 0.05**2)
    np.testing.assert_allclose(grad, [-0.2, 0.0], atol=1e-12)


def _hexagon(rng: np.random.Generator) -> np.ndarray:
    angles = np.sort(rng.uniform(0, 2 * np.pi, 6))
    radii = rng.uniform(0.08, 0.12)
    return np.column_stack([np.cos(angles), np.sin(angles)]) * radii + rng.uniform(-0.2, 0.2, 2)


def test_region_penalty_derivatives_against_finite_differences():
    rng = np.random.default_rng(3)
    weight, margin, h = FootholdConfig().region_weight, FootholdConfig().inset, 1e-6
    checked = 0
    while checked < 200:
        polygon = _hexagon(rng)
        try:
            region = halfspaces(polygon)
        except ValueError:  # random angles too close: degenerate
            continue
        r = polygon.mean(axis=0) + rng.uniform(-0.25, 0.25, 2)
        slack = region.normals @ r - region.offsets + margin
        if np.min(np.abs(slack)) < 1e-4:  # too near a kink of the hinge for a difference quotient
            continue
        value, grad, hess = region_penalty(r, region, margin, weight)
        fd_grad = np.zeros(2)
        fd_hess = np.zeros((2, 2))
        for j in range(2):
            e = np.zeros(2)
            e[j] = h
            fd_grad[j] = (
                region_penalty(r + e, region, margin, weight)[0] - region_penalty(r - e, region, margin, weight)[0]
            ) / (2 * h)
            fd_hess[:, j] = (
                region_penalty(r + e, region, margin, weight)[1] - region_penalty(r - e, region, margin, weight)[1]
            ) / (2 * h)
        scale = 1.0 + np.abs(grad).max()
        np.testing.assert_allclose(fd_grad, grad, rtol=FD_TOL, atol=FD_TOL * scale)
        np.testing.assert_allclose(fd_hess, hess, rtol=FD_TOL, atol=FD_TOL * (1.0 + np.abs(hess).max()))
        np.testing.assert_allclose(hess, hess.T)
        assert np.linalg.eigvalsh(hess).min() >= -1e-9  # positive semi-definite, as DDP needs
        checked += value > 0


def test_batched_penalty_with_padded_regions_equals_one_by_one():
    rng = np.random.default_rng(5)
    polygons = [SQUARE * 0.2, TRIANGLE * 0.1 + 0.3, np.array([[0, 0], [0.3, 0], [0.35, 0.1], [0.2, 0.3], [0, 0.2]])]
    spaces = [halfspaces(p) for p in polygons]
    batch = stack_halfspaces(spaces)
    assert batch.normals.shape == (3, 5, 2) and batch.offsets.shape == (3, 5)
    r = rng.uniform(-0.2, 0.6, (3, 2))
    value, grad, hess = region_penalty(r, batch, 0.03, 10.0)
    for i, space in enumerate(spaces):
        v, g, hh = region_penalty(r[i], space, 0.03, 10.0)
        assert value[i] == pytest.approx(v, abs=1e-15)
        np.testing.assert_allclose(grad[i], g, atol=1e-15)
        np.testing.assert_allclose(hess[i], hh, atol=1e-15)
    one = region_penalty(r, spaces[0], 0.03, 10.0)  # one region broadcast over the points
    assert one[0].shape == (3,) and one[1].shape == (3, 2) and one[2].shape == (3, 2, 2)
    with pytest.raises(ValueError, match="more than the batch"):
        stack_halfspaces(spaces, n_edges=4)
    assert isinstance(batch, Halfspaces)


def test_projected_targets_on_a_headline_field_are_safe_on_the_map():
    """The stack's regions (FootholdMap.regions_h) and these blocks agree on what is safe."""
    from solo_gym.episodes import Terrain
    from solo_gym.terrain import FootholdMap

    fmap = FootholdMap.from_terrain(Terrain("stones", seed=2))
    base, yaw = np.array([1.9, 0.01]), 0.05
    regions = check_regions(fmap.regions_h(base, yaw))
    targets_h = np.array([[0.25, 0.147], [0.25, -0.147], [-0.14, 0.147], [-0.14, -0.147]])
    out = project_targets(targets_h, regions, FootholdConfig().inset)
    assert (out.region >= 0).all()
    c, s = math.cos(yaw), math.sin(yaw)
    world = out.targets @ np.array([[c, s], [-s, c]]) + base
    assert fmap.safe(world, FootholdConfig().inset - 1e-9).all()
    np.testing.assert_allclose(world, fmap.nearest_safe(targets_h @ np.array([[c, s], [-s, c]]) + base, FIELD.inset))


def test_region_set_projects_as_project_targets_on_random_convex_regions():
    # The planner's batched projection: the same regions and points as one by one (ties, margins too big).
    rng = np.random.default_rng(7)
    for _ in range(60):
        regions = []
        for _ in range(int(rng.integers(1, 7))):
            angles = np.sort(rng.uniform(0.0, 2.0 * np.pi, int(rng.integers(3, 7))))
            regions.append(rng.uniform(-0.5, 0.5, 2) + rng.uniform(0.02, 0.2) * np.c_[np.cos(angles), np.sin(angles)])
        try:
            check_regions(regions)
        except ValueError:
            continue  # a degenerate draw
        points = rng.uniform(-0.8, 0.8, (15, 2))
        got, index = RegionSet(regions, 0.03).project(points)
        want = project_targets(points, regions, 0.03)
        np.testing.assert_array_equal(index, want.region)
        np.testing.assert_allclose(got, want.targets, rtol=0.0, atol=1e-12)


def test_region_set_by_hand():
    # Two unit squares side by side, 0.5 m apart; margin 0.1 m.
    regions = [SQUARE, SQUARE + [1.5, 0.0]]
    points = np.array([[[0.5, 0.5], [1.2, 0.5]], [[1.3, 0.5], [5.0, 5.0]]])  # any leading shape
    got, index = RegionSet(regions, 0.1).project(points)
    np.testing.assert_allclose(got, [[[0.5, 0.5], [0.9, 0.5]], [[1.6, 0.5], [2.4, 0.9]]], atol=1e-15)
    np.testing.assert_array_equal(index, [[0, 0], [1, 1]])
    # Equidistant: the lowest index; no region wide enough: kept, -1.
    assert RegionSet(regions, 0.1).project(np.array([1.25, 0.5]))[1] == 0
    kept, none = RegionSet(regions, 0.6).project(np.array([0.2, 0.3]))
    np.testing.assert_array_equal(kept, [0.2, 0.3])
    assert none == -1
    with pytest.raises(ValueError, match="at least one region"):
        RegionSet([], 0.1)


def test_region_set_half_planes_are_halfspaces_stacked_bit_for_bit():
    rng = np.random.default_rng(11)
    regions = [TRIANGLE, SQUARE + [2.0, 0.0]]
    for _ in range(5):
        angles = np.sort(rng.uniform(0.0, 2.0 * np.pi, int(rng.integers(3, 8))))
        regions.append(rng.uniform(-1, 1, 2) + 0.2 * np.c_[np.cos(angles), np.sin(angles)])
    got = RegionSet(regions, 0.0).spaces
    want = stack_halfspaces([halfspaces(r) for r in regions])
    np.testing.assert_array_equal(got.normals, want.normals)
    np.testing.assert_array_equal(got.offsets, want.offsets)
    with pytest.raises(ValueError, match="foothold region 1 must be convex"):
        RegionSet([SQUARE, SQUARE[::-1]], 0.0)  # clockwise
    with pytest.raises(ValueError, match=r"foothold region 0 must be a polygon \(k, 2\)"):
        RegionSet([np.zeros((2, 2))], 0.0)
