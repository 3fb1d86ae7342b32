"""Stepping stones and gaps: the layouts (seeded, traversable, refused when impossible) and the foothold map."""

from __future__ import annotations

import copy
import math
import pickle

import numpy as np
import pytest

from controllers.backend import native_available
from controllers.robot import FOOT_RADIUS, RobotModel
from controllers.stack import ControlStack
from solo_gym.episodes import EpisodeSpec, Terrain
from solo_gym.terrain import (
    FIELD,
    HEADLINE_GAPS,
    HEADLINE_STONES,
    FieldLayout,
    FootholdMap,
    field_layout,
    traversable,
    traversal_shifts,
)

SEEDS = range(20)


def _shoelace(polygon: np.ndarray) -> float:
    x, y = polygon[:, 0], polygon[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


# --- layouts ----------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["gaps", "stones"])
def test_headline_layouts_are_seeded_and_traversable(kind):
    layouts = [Terrain(kind, seed=s).layout() for s in SEEDS]
    assert Terrain(kind, seed=3).layout() == layouts[3]  # same seed, same layout
    assert len({layout.tops for layout in layouts}) == len(layouts)  # seeds vary the layout
    for layout in layouts:
        assert traversable(layout), f"{kind} seed layout not traversable: {layout}"
        # Solid start: at least 1 m ahead of the front feet at rest (x = 0.18 m), and behind the robot.
        start = layout.rects[0]
        assert start[0] < -1.0 and start[2] >= 0.18 + 1.0
        # Solid ground after the field, long enough to walk on.
        end = layout.rects[-1]
        assert end[0] <= layout.field_end + 1e-12 and end[2] >= layout.field_end + 5.0


def test_gaps_have_their_width_and_jittered_spacing():
    gap, spacing = HEADLINE_GAPS["gap"], HEADLINE_GAPS["spacing"]
    for seed in SEEDS:
        rects = Terrain("gaps", seed=seed).layout().rects
        widths = rects[1:, 0] - rects[:-1, 2]
        np.testing.assert_allclose(widths, gap, atol=1e-12)
        gap_starts = rects[:-1, 2]
        assert np.all(np.abs(np.diff(gap_starts) / spacing - 1.0) <= FIELD.spacing_jitter + 1e-12)
        assert gap_starts[0] == pytest.approx(FIELD.start_x)


def test_stones_lie_on_the_tracks_within_their_jitter_and_never_touch():
    size, gap, jitter = HEADLINE_STONES["stone_size"], HEADLINE_STONES["gap"], HEADLINE_STONES["jitter"]
    for seed in SEEDS:
        stones = Terrain("stones", seed=seed).layout().rects[1:-1]
        np.testing.assert_allclose(stones[:, 2] - stones[:, 0], size, atol=1e-12)
        np.testing.assert_allclose(stones[:, 3] - stones[:, 1], size, atol=1e-12)
        for track, y in enumerate((FIELD.track_y, -FIELD.track_y)):
            row = stones[track::2]
            centre = (row[:, :2] + row[:, 2:]) / 2
            nominal_x = FIELD.start_x + gap + size / 2 + np.arange(len(row)) * (size + gap)
            assert np.all(np.abs(centre[:, 0] - nominal_x) <= jitter + 1e-12)
            assert np.all(np.abs(centre[:, 1] - y) <= jitter + 1e-12)
            assert np.all(row[1:, 0] - row[:-1, 2] >= gap - 2 * jitter - 1e-12)


def test_a_wide_gap_is_not_traversable_and_the_check_says_so():
    layout = field_layout("gaps", 0, gap=0.25, spacing=0.5, length=2.0)
    assert not traversable(layout)
    assert np.abs(traversal_shifts(layout)[:, 0]).max() > 0.125  # the middle of a 0.25 m gap


@pytest.mark.parametrize(
    ("params", "message"),
    [
        (dict(kind="stones", jitter=0.03), "jitter must be < gap / 2"),
        (dict(kind="stones", stone_size=2 * (FOOT_RADIUS + FIELD.projection_margin) - 1e-3), "smaller than 2"),
        (dict(kind="stones", stone_size=0.0), "> 0"),
        (dict(kind="stones", gap=-0.1), "> 0"),
        (dict(kind="stones", jitter=-0.01), ">= 0"),
        (dict(kind="gaps", gap=0.0), "> 0"),
        (dict(kind="gaps", spacing=-1.0), "> 0"),
        (dict(kind="gaps", length=FIELD.max_length + 1), "beyond the terrain's extent"),
        (dict(kind="stones", length=FIELD.max_length + 1), "beyond the terrain's extent"),
        (dict(kind="gaps", gap=0.33, spacing=0.4), "solid strips"),
        (dict(kind="gaps", length=0.05), "too short"),
        (dict(kind="flat", gap=0.1), "not of 'flat'"),
        (dict(kind="stones", spacing=0.3), "not of 'stones'"),
        (dict(kind="stones", amplitude=0.01), "amplitude must be 0"),
    ],
)
def test_impossible_fields_are_refused_with_the_reason(params, message):
    with pytest.raises(ValueError, match=message):
        Terrain(**params)


def test_spec_keys_of_existing_episodes_stay_and_fields_round_trip():
    assert set(EpisodeSpec().to_dict()["terrain"]) == {"kind", "seed", "amplitude"}
    bumpy = EpisodeSpec(terrain=Terrain("bumpy", seed=1, amplitude=0.01, friction_spread=0.5))
    assert set(bumpy.to_dict()["terrain"]) == {"kind", "seed", "amplitude", "friction_spread"}
    stones = EpisodeSpec(command="walk", terrain=Terrain("stones", seed=2, gap=0.05))
    assert set(stones.to_dict()["terrain"]) == {"kind", "seed", "amplitude", "length", "gap", "stone_size", "jitter"}
    assert EpisodeSpec.from_dict(stones.to_dict()) == stones
    gaps = EpisodeSpec(command="walk", terrain=Terrain("gaps", seed=2))
    assert set(gaps.to_dict()["terrain"]) == {"kind", "seed", "amplitude", "length", "gap", "spacing"}
    assert EpisodeSpec.from_dict(gaps.to_dict()) == gaps
    assert stones.key() != EpisodeSpec(command="walk", terrain=Terrain("stones", seed=3, gap=0.05)).key()


def test_pickling_and_copies_keep_the_terrain():
    terrain = Terrain("stones", seed=5)
    fmap = FootholdMap.from_terrain(terrain)
    for thing in (terrain, terrain.layout(), fmap):
        assert pickle.loads(pickle.dumps(thing)) == thing
        assert copy.deepcopy(thing) == thing
    restored = pickle.loads(pickle.dumps(fmap))
    points = np.random.default_rng(0).uniform([1.0, -0.4], [3.5, 0.4], (200, 2))
    np.testing.assert_array_equal(restored.heights(points), fmap.heights(points))


# --- the foothold map on a hand-made layout -----------------------------------------------------
# Two tops: A = [0, 1] x [0, 1] and B = [2, 3] x [0, 1]; the pit between them and around.
HAND = FieldLayout("custom", ((0.0, 0.0, 1.0, 1.0), (2.0, 0.0, 3.0, 1.0)), (1.0, 2.0), depth=0.3)


def test_safe_with_a_margin():
    fmap = FootholdMap(HAND)
    assert fmap.safe([0.5, 0.5])
    assert fmap.safe([0.5, 0.5], margin=0.5)  # exactly 0.5 m inside every edge
    assert not fmap.safe([0.5, 0.5], margin=0.51)
    assert fmap.safe([1.0, 0.5]) and not fmap.safe([1.0, 0.5], margin=1e-9)  # on the edge
    np.testing.assert_array_equal(fmap.safe([[1.5, 0.5], [2.95, 0.95], [2.95, 0.95]], 0.0), [False, True, True])
    assert not fmap.safe([2.95, 0.95], margin=0.1)


def test_nearest_safe_on_hand_worked_cases():
    fmap = FootholdMap(HAND)
    np.testing.assert_allclose(fmap.nearest_safe([0.5, 0.5], 0.1), [0.5, 0.5])  # already safe: itself
    np.testing.assert_allclose(fmap.nearest_safe([1.4, 0.5], 0.1), [0.9, 0.5])  # A's shrunk edge, 0.5 m
    np.testing.assert_allclose(fmap.nearest_safe([1.7, 0.5], 0.1), [2.1, 0.5])  # B's, 0.4 m
    np.testing.assert_allclose(fmap.nearest_safe([1.8, 1.5], 0.1), [2.1, 0.9])  # B's shrunk corner
    np.testing.assert_allclose(fmap.nearest_safe([0.5, 0.05], 0.2), [0.5, 0.2])  # inside but too near the edge
    np.testing.assert_allclose(fmap.nearest_safe([1.5, 0.5], 0.1), [0.9, 0.5])  # a tie: the first top
    batch = fmap.nearest_safe(np.array([[[1.4, 0.5], [1.7, 0.5]]]), 0.1)
    np.testing.assert_allclose(batch, [[[0.9, 0.5], [2.1, 0.5]]])
    with pytest.raises(ValueError, match="wider than twice the margin"):
        fmap.nearest_safe([1.5, 0.5], 0.6)
    with pytest.raises(ValueError, match=r"\(\.\.\., 2\)"):
        fmap.nearest_safe([1.5, 0.5, 0.0], 0.1)


def test_region_holds_or_is_nearest_and_is_counter_clockwise():
    fmap = FootholdMap(HAND)
    np.testing.assert_allclose(fmap.region([0.2, 0.9]), [[0, 0], [1, 0], [1, 1], [0, 1]])
    np.testing.assert_allclose(fmap.region([1.6, -0.5]), [[2, 0], [3, 0], [3, 1], [2, 1]])
    assert _shoelace(fmap.region([0.2, 0.9])) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="one point"):
        fmap.region([[0.2, 0.9]])


def test_heights_scan_zero_on_tops_and_the_documented_depth_over_pits():
    fmap = FootholdMap(HAND)
    points = np.array([[0.5, 0.5, 7.0], [1.5, 0.5, 0.0], [1.0, 1.0, 0.0], [2.5, -0.1, 0.0], [9.0, 9.0, 0.0]])
    np.testing.assert_array_equal(fmap.heights(points), [0.0, -0.3, 0.0, -0.3, -0.3])
    assert fmap.heights(points[:, :2]).shape == (5,)
    assert fmap.ground_height([1.5, 0.5], radius=0.6) == 0.0  # a narrow pit: the tops are the ground
    assert fmap.ground_height([1.5, 3.0], radius=0.6) == -0.3  # far from any top: the pit floor


def test_regions_near_a_base_pose_in_frame_h_shifted_by_the_map_error():
    fmap = FootholdMap(HAND, near_radius=0.2)
    base, yaw = np.array([2.5, 0.5]), np.pi / 2
    regions = fmap.regions_h(base, yaw)
    assert regions.shape == (1, 4, 2)  # A is out of the window; B clipped to [2.3, 2.7] x [0.3, 0.7]
    world = regions[0] @ np.array([[0.0, 1.0], [-1.0, 0.0]]) + base  # back to the world: R(yaw) x_h + base
    np.testing.assert_allclose(world, [[2.3, 0.3], [2.7, 0.3], [2.7, 0.7], [2.3, 0.7]], atol=1e-12)
    assert _shoelace(regions[0]) == pytest.approx(0.16)  # counter-clockwise in h too
    shifted = fmap.regions_h(base, yaw, map_error=(0.02, -0.01))
    np.testing.assert_allclose(shifted - regions, np.broadcast_to([0.02, -0.01], regions.shape), atol=1e-15)
    wide = fmap.regions_h([1.5, 0.5], 0.0, radius=0.6)
    assert wide.shape == (2, 4, 2)
    with pytest.raises(ValueError, match="map_error"):
        fmap.regions_h(base, yaw, map_error=(0.1,))


@pytest.mark.parametrize("kind", ["stones", "gaps"])
def test_regions_are_every_top_meeting_the_window_in_layout_order(kind):
    # The search by x must find exactly the tops a plain test of every top finds, in the
    # layout's order, clipped to the window, whatever the pose (before, on and after the field);
    # the C++ builder (the native backend's) and the Python reference give the same bits.
    fmap = FootholdMap.from_terrain(Terrain(kind, seed=3))
    rects = fmap.layout.rects
    rng = np.random.default_rng(0)
    for _ in range(300):
        base = rng.uniform([-6.0, -1.5], [16.0, 1.5])
        half = float(rng.choice([0.05, 0.3, 0.8, 3.0]))
        yaw = float(rng.uniform(-np.pi, np.pi))
        lo, hi = base - half, base + half
        box = np.concatenate([np.maximum(rects[:, :2], lo), np.minimum(rects[:, 2:], hi)], axis=1)
        box = box[(box[:, 2] > box[:, 0]) & (box[:, 3] > box[:, 1])]
        x, y = np.moveaxis(box[:, [0, 1, 2, 1, 2, 3, 0, 3]].reshape(-1, 4, 2) - base, -1, 0)
        c, s = math.cos(yaw), math.sin(yaw)
        want = np.stack([x * c + y * s + 0.01, y * c - x * s - 0.02], axis=-1)  # R(-yaw) (x, y) + error
        got = fmap.regions_h(base, yaw, (0.01, -0.02), radius=half)
        assert got.tobytes() == want.tobytes() and got.shape == want.shape
        reference = fmap._window_regions_python(*base.tolist(), c, s, 0.01, -0.02, half)
        assert reference.tobytes() == want.tobytes()


@pytest.mark.parametrize("backend", ["python", "native"])
def test_the_stack_holds_the_maps_regions_as_one_read_only_copy(backend):
    # The map's regions reach the stack in one piece (R, K, 2): held copied and read-only, the
    # same polygons as handed one by one; a malformed array is refused, saying what was expected.
    if backend == "native" and not native_available():
        pytest.skip("native backend not built")
    regions = FootholdMap.from_terrain(Terrain("stones", seed=0)).regions_h([2.0, 0.0], 0.3)
    want = regions.copy()
    stack = ControlStack(RobotModel.load(), "linear", backend=backend)
    stack.set_foothold_regions(regions)
    regions[:] = 0.0  # the caller's array: not what the stack holds
    held = stack.foothold_regions
    assert isinstance(held, tuple) and len(held) == len(want) >= 8
    assert all(np.array_equal(h, w) for h, w in zip(held, want, strict=True))
    with pytest.raises(ValueError, match="read-only"):
        held[0][0, 0] = 1.0
    if backend == "native":  # the C++ core holds the same numbers
        assert all(np.array_equal(h, w) for h, w in zip(stack.core.foothold_regions(), want, strict=True))
    one_by_one = ControlStack(RobotModel.load(), "linear", backend=backend)
    one_by_one.set_foothold_regions(list(want))
    assert all(np.array_equal(h, w) for h, w in zip(one_by_one.foothold_regions, want, strict=True))
    with pytest.raises(ValueError, match=r"shape \(R, K >= 3, 2\), got \(3, 4, 3\)"):
        stack.set_foothold_regions(np.zeros((3, 4, 3)))
    with pytest.raises(ValueError, match="finite"):
        stack.set_foothold_regions(np.where(np.arange(want.size).reshape(want.shape) == 5, np.nan, want))


def test_headline_regions_cover_the_feet_around_the_robot():
    fmap = FootholdMap.from_terrain(Terrain("stones", seed=0))
    regions = fmap.regions_h([2.0, 0.0], 0.0)
    assert 8 <= len(regions) <= 20  # the stones of about one stride ahead and behind, both tracks
    assert all(_shoelace(r) > 0 for r in regions)
    with pytest.raises(ValueError, match="no field"):
        FootholdMap.from_terrain(Terrain())


def test_spec_foothold_map_and_map_error():
    stones = Terrain("stones", seed=1)
    spec = EpisodeSpec(command="walk", terrain=stones, foothold_map=True, map_error=(0.02, -0.01))
    assert spec.to_dict()["foothold_map"] is True and list(spec.to_dict()["map_error"]) == [0.02, -0.01]
    assert EpisodeSpec.from_dict(spec.to_dict()) == spec
    assert spec.key() != EpisodeSpec(command="walk", terrain=stones, foothold_map=True).key()
    assert "foothold_map" not in EpisodeSpec(command="walk", terrain=stones).to_dict()
    with pytest.raises(ValueError, match="needs a field"):
        EpisodeSpec(foothold_map=True)
    with pytest.raises(ValueError, match="needs foothold_map"):
        EpisodeSpec(command="walk", terrain=stones, map_error=(0.02, 0.0))
    with pytest.raises(ValueError, match=r"\(dx, dy\)"):
        EpisodeSpec(command="walk", terrain=stones, foothold_map=True, map_error=(0.02,))
