"""Ground where footholds decide: the layouts of the stepping-stone and gap fields, and their foothold map.

A field is a straight strip of the world x axis that the robot walks through after a solid start
area and before solid ground (the paper's outdoor discussion, §V-B: "neither the footsteps
heuristics [...] nor the footsteps optimization [...] can handle a non-flat ground"). Every top
the robot can stand on is an axis-aligned rectangle at z = 0 (world frame, metres); everything
else is a pit whose floor lies :attr:`FieldConfig.pit_depth` below. The layout is pure geometry
(no MuJoCo): :mod:`solo_gym.model` builds it as box geoms, :class:`FootholdMap` answers the
controller's questions about it.

- ``gaps``: solid ground cut by transverse gaps of width ``gap`` every ``spacing`` m (each
  spacing jittered by at most :attr:`FieldConfig.spacing_jitter` of itself, from the seed) over
  ``length`` m;
- ``stones``: square tops of side ``stone_size`` along the two foot tracks (y = ±track_y), ``gap``
  between neighbours along a track, each stone offset by at most ``jitter`` in x and in y (uniform,
  from the seed).

Both start at x = :attr:`FieldConfig.start_x` (the robot starts at the origin, its front feet at
x ≈ 0.18 m, so at least 1 m of solid start) and are followed by solid ground.
"""

from __future__ import annotations

import bisect
import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from controllers.config import PlannerConfig, StackConfig
from controllers.robot import FOOT_RADIUS

FIELD_KINDS = ("gaps", "stones")


@dataclass(frozen=True)
class FieldConfig:
    """Where fields lie and how deep their pits are (one place for the numbers of the geometry)."""

    start_x: float = 1.2  # metres, world x where every field starts (front feet at rest: x ≈ 0.18)
    max_length: float = 10.0  # metres, longest field (the terrain's extent along x)
    ground_behind: float = 5.0  # metres of solid start area behind the origin
    ground_after: float = 20.0  # metres of solid ground after the field
    ground_half_width: float = 5.0  # metres, lateral half-width of the solid ground and the gaps
    pit_depth: float = 0.25  # metres below the tops: deeper than a leg reaches (0.32 m) from the standing base (0.24 m)
    track_y: float = 0.147  # metres, lateral position of the two foot tracks (shoulders_xy of the planner)
    spacing_jitter: float = 0.1  # relative jitter of the gap spacing (at most 10 %)
    foot_radius: float = FOOT_RADIUS  # metres, foot sphere
    # The controller's projection keeps the foot centre this far inside a top beyond the foot
    # radius (swing tracking error at touchdown, ≈1 cm measured on flat ground, plus slack);
    # tops narrower than twice (foot_radius + projection_margin) are refused.
    projection_margin: float = 0.015  # metres

    @property
    def inset(self) -> float:
        """Distance (m) a foot centre is kept inside a top's edge: foot radius + projection margin."""
        return self.foot_radius + self.projection_margin


FIELD = FieldConfig()
# Headline settings (the README reports them): gaps of 0.10 m every 0.40 m; stones of 0.20 m, 0.06 m apart.
HEADLINE_GAPS = {"gap": 0.10, "spacing": 0.40, "length": 2.0}  # metres
HEADLINE_STONES = {"stone_size": 0.20, "gap": 0.06, "jitter": 0.02, "length": 2.0}  # metres
NOMINAL_SPEED = 0.3  # m/s, the walk through the fields (traversability is checked at this speed)
TRAVERSE_SAMPLE = 0.002  # metres between the sampled nominal footholds of the traversability check


@dataclass(frozen=True)
class FieldLayout:
    """The tops of one field, world frame: rectangles (x_min, y_min, x_max, y_max), metres, all at z = 0.

    ``field_x`` = (start, end) of the field along x (the pits lie between); ``depth`` (m) is how
    far below the tops the pit floor is. Hashable (tuples only), so it can be part of a
    :class:`solo_gym.model.ModelConfig`.
    """

    kind: str
    tops: tuple[tuple[float, float, float, float], ...]
    field_x: tuple[float, float]
    depth: float = FIELD.pit_depth

    def __post_init__(self) -> None:
        tops = tuple(tuple(float(v) for v in top) for top in self.tops)
        for top in tops:
            if len(top) != 4 or not all(math.isfinite(v) for v in top) or top[2] <= top[0] or top[3] <= top[1]:
                raise ValueError(f"a top must be (x_min, y_min, x_max, y_max) with max > min, got {top!r}")
        if not tops:
            raise ValueError("a field layout needs at least one top")
        object.__setattr__(self, "tops", tops)
        object.__setattr__(self, "field_x", (float(self.field_x[0]), float(self.field_x[1])))
        if not (math.isfinite(self.depth) and self.depth > 0):
            raise ValueError(f"pit depth must be > 0 m, got {self.depth!r}")

    @functools.cached_property
    def rects(self) -> np.ndarray:
        """Return the tops as an array (n, 4): x_min, y_min, x_max, y_max, metres, world."""
        return np.array(self.tops, dtype=float)

    @property
    def field_end(self) -> float:
        """World x (m) where the field ends and solid ground starts."""
        return self.field_x[1]


def _check_positive(value: float | None, what: str) -> float:
    if value is None or isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{what} must be a number > 0 (metres), got {value!r}")
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{what} must be > 0 m, got {value!r}")
    return float(value)


def _check_length(length: float | None, config: FieldConfig) -> float:
    length = _check_positive(length, "field length")
    if length > config.max_length:
        raise ValueError(
            f"a field of {length:g} m goes beyond the terrain's extent: the longest is {config.max_length:g} m"
        )
    return length


def gaps_layout(seed: int, gap: float, spacing: float, length: float, config: FieldConfig = FIELD) -> FieldLayout:
    """Return the layout of solid ground cut by transverse gaps of ``gap`` m every ≈``spacing`` m over ``length`` m.

    Gap k starts at start_x + Σ_{j<k} spacing·(1 + spacing_jitter·u_j), u_j uniform in [-1, 1]
    from ``np.random.default_rng([seed, 20])``; gaps are laid while they end within the field.
    Refused: sizes ≤ 0, a field beyond the extent, a solid strip between gaps narrower than
    2 × (foot radius + projection margin), a field too short for one gap.
    """
    gap = _check_positive(gap, "gap width")
    spacing = _check_positive(spacing, "gap spacing")
    length = _check_length(length, config)
    narrowest = spacing * (1.0 - config.spacing_jitter) - gap
    if narrowest < 2.0 * config.inset:
        raise ValueError(
            f"gaps of {gap:g} m every {spacing:g} m (±{config.spacing_jitter:.0%}) leave solid strips of "
            f"{narrowest:.3f} m; a foot needs at least 2 × (foot radius + projection margin) = {2 * config.inset:.3f} m"
        )
    if gap > length:
        raise ValueError(f"a field of {length:g} m is too short for one gap of {gap:g} m")
    rng = np.random.default_rng([int(seed), 20])
    x0, x_end = config.start_x, config.start_x + length
    starts = []
    x = x0
    while x + gap <= x_end + 1e-12:
        starts.append(x)
        x += spacing * (1.0 + config.spacing_jitter * rng.uniform(-1.0, 1.0))
    w = config.ground_half_width
    tops = [(-config.ground_behind, -w, starts[0], w)]
    for a, b in zip(starts[:-1], starts[1:], strict=True):
        tops.append((a + gap, -w, b, w))
    tops.append((starts[-1] + gap, -w, x_end + config.ground_after, w))
    return FieldLayout("gaps", tuple(tops), (x0, x_end), config.pit_depth)


def stones_layout(
    seed: int, stone_size: float, gap: float, jitter: float, length: float, config: FieldConfig = FIELD
) -> FieldLayout:
    """Return the layout of square stones of top ``stone_size`` m along the two foot tracks over ``length`` m.

    Along each track stone k has its nominal square on [x_k, x_k + stone_size] with
    x_k = start_x + gap + k·(stone_size + gap), centred on y = ±track_y, and is offset by
    (jitter·u, jitter·u') with u, u' uniform in [-1, 1] from ``np.random.default_rng([seed, 21])``;
    the solid ground resumes ``gap`` after the last nominal stone. Refused: sizes ≤ 0 (jitter < 0),
    ``jitter ≥ gap / 2`` (neighbours could touch), a top smaller than 2 × (foot radius +
    projection margin), a field beyond the extent or too short for one stone.
    """
    stone_size = _check_positive(stone_size, "stone size")
    gap = _check_positive(gap, "gap between stones")
    length = _check_length(length, config)
    numeric = isinstance(jitter, (int, float, np.integer, np.floating)) and not isinstance(jitter, bool)
    if not (numeric and math.isfinite(jitter) and jitter >= 0):
        raise ValueError(f"stone jitter must be a number >= 0 (metres), got {jitter!r}")
    jitter = float(jitter)
    if jitter >= gap / 2:
        raise ValueError(f"stone jitter must be < gap / 2 = {gap / 2:g} m (neighbours must not touch), got {jitter:g}")
    if stone_size < 2.0 * config.inset:
        raise ValueError(
            f"stones of {stone_size:g} m are smaller than 2 × (foot radius + projection margin) = "
            f"{2 * config.inset:.3f} m"
        )
    pitch = stone_size + gap
    n = int(math.floor((length - gap) / pitch + 1e-9))
    if n < 1:
        raise ValueError(
            f"a field of {length:g} m is too short for one stone of {stone_size:g} m with gaps of {gap:g} m"
        )
    rng = np.random.default_rng([int(seed), 21])
    offsets = rng.uniform(-jitter, jitter, size=(2, n, 2))  # track (left, right), stone, (dx, dy)
    x0 = config.start_x
    x_end = x0 + gap + n * pitch
    w = config.ground_half_width
    half = stone_size / 2
    tops = [(-config.ground_behind, -w, x0, w)]
    for k in range(n):
        cx = x0 + gap + k * pitch + half
        for t, cy in enumerate((config.track_y, -config.track_y)):
            dx, dy = offsets[t, k]
            tops.append((cx + dx - half, cy + dy - half, cx + dx + half, cy + dy + half))
    tops.append((x_end, -w, x_end + config.ground_after, w))
    return FieldLayout("stones", tuple(tops), (x0, x_end), config.pit_depth)


def field_layout(kind: str, seed: int = 0, **params: float) -> FieldLayout:
    """Return the layout of field ``kind`` ("gaps": gap, spacing, length; "stones": stone_size, gap, jitter, length)."""
    if kind == "gaps":
        return _cached_gaps(int(seed), params.get("gap"), params.get("spacing"), params.get("length"))
    if kind == "stones":
        return _cached_stones(
            int(seed), params.get("stone_size"), params.get("gap"), params.get("jitter"), params.get("length")
        )
    raise ValueError(f"unknown field kind {kind!r}; valid: {', '.join(FIELD_KINDS)}")


@functools.lru_cache(maxsize=64)
def _cached_gaps(seed: int, gap, spacing, length) -> FieldLayout:
    return gaps_layout(seed, gap, spacing, length)


@functools.lru_cache(maxsize=64)
def _cached_stones(seed: int, stone_size, gap, jitter, length) -> FieldLayout:
    return stones_layout(seed, stone_size, gap, jitter, length)


# --- the foothold map -------------------------------------------------------------------------
def _pair(xy: np.ndarray | Sequence[float]) -> tuple[float, float] | None:
    """Return ``xy`` as two finite floats, or None when it is not a finite (2,)."""
    if isinstance(xy, np.ndarray):
        xy = xy.tolist() if xy.shape == (2,) else ()
    elif not isinstance(xy, (list, tuple)):
        xy = np.asarray(xy, dtype=float).tolist() if np.shape(xy) == (2,) else ()
    if len(xy) != 2:
        return None
    x, y = (float(v) for v in xy)
    return (x, y) if math.isfinite(x) and math.isfinite(y) else None


def _points(xy: np.ndarray | Sequence[float], what: str = "xy") -> np.ndarray:
    points = np.asarray(xy, dtype=float)
    if points.ndim == 0 or points.shape[-1] != 2 or not np.isfinite(points).all():
        raise ValueError(f"{what} must be finite points (..., 2) in metres, got shape {np.shape(xy)}")
    return points


_RECT_CORNERS = [0, 1, 2, 1, 2, 3, 0, 3]  # (x_min, y_min, x_max, y_max) -> 4 corners counter-clockwise
_WIDE = 1.0  # metres: FootholdMap.regions_h checks the tops wider than this (solid ground) always


def rect_polygon(rect: Sequence[float]) -> np.ndarray:
    """Return the vertices (4, 2) of rectangle (x_min, y_min, x_max, y_max), counter-clockwise."""
    x0, y0, x1, y1 = (float(v) for v in rect)
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])


@dataclass(frozen=True)
class FootholdMap:
    """What a controller may know of a field: where its tops are (from the layout, no MuJoCo).

    Points are xy in the world frame, metres, any leading shape (..., 2). A point is *safe with
    margin m* when it lies at least m inside some top (a foot centre needs m ≥ the foot radius to
    rest wholly on it). Over a pit :meth:`heights` gives ``-depth``, the pit floor.
    """

    layout: FieldLayout
    near_radius: float = 0.8  # metres: regions_h hands the tops within this window of the base
    _rects: np.ndarray = field(init=False, repr=False, compare=False)
    # regions_h's search (_by_x): the tops wider than _WIDE as (layout index, rect); the others
    # as their x_min ascending, their (layout index, rect) in that order and the widest's width
    _by_x: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.layout, FieldLayout):
            raise TypeError(f"layout must be a FieldLayout, got {type(self.layout).__name__}")
        object.__setattr__(self, "_rects", np.ascontiguousarray(self.layout.rects, dtype=float).reshape(-1, 4))
        tops = sorted(enumerate(self.layout.tops), key=lambda item: item[1][0])
        wide = [(i, top) for i, top in tops if top[2] - top[0] > _WIDE]
        narrow = [(i, top) for i, top in tops if top[2] - top[0] <= _WIDE]
        widest = max((top[2] - top[0] for _, top in narrow), default=0.0)
        object.__setattr__(self, "_by_x", (wide, [top[0] for _, top in narrow], narrow, widest))

    @classmethod
    def from_terrain(cls, terrain) -> FootholdMap:
        """Return the map of a :class:`solo_gym.episodes.Terrain` with a field (kind "gaps" or "stones")."""
        layout = terrain.layout()
        if layout is None:
            raise ValueError(f"terrain {terrain.kind!r} has no field: a foothold map needs kind 'gaps' or 'stones'")
        return cls(layout)

    @property
    def depth(self) -> float:
        """Depth of the pits below the tops, metres."""
        return self.layout.depth

    def inside_distance(self, xy: np.ndarray) -> np.ndarray:
        """Return (..., n) how far each point lies inside each top (negative: outside), metres."""
        p = _points(xy)[..., None, :]
        r = self._rects
        return np.minimum.reduce([p[..., 0] - r[:, 0], r[:, 2] - p[..., 0], p[..., 1] - r[:, 1], r[:, 3] - p[..., 1]])

    def safe(self, xy: np.ndarray, margin: float = 0.0) -> np.ndarray | bool:
        """Return whether each point lies at least ``margin`` m inside a top (shape ``xy.shape[:-1]``)."""
        out = (self.inside_distance(xy) >= margin).any(axis=-1)
        return bool(out) if out.ndim == 0 else out

    def _clamped(self, xy: np.ndarray, margin: float) -> tuple[np.ndarray, np.ndarray]:
        """Return each point clamped to each top shrunk by ``margin`` (..., n, 2) and the distances (..., n)."""
        p = _points(xy)[..., None, :]
        r = self._rects
        lo = r[:, 0:2] + margin
        hi = r[:, 2:4] - margin
        valid = (hi > lo).all(axis=-1)
        q = np.clip(p, lo, np.maximum(lo, hi))
        dist = np.where(valid, np.linalg.norm(q - p, axis=-1), np.inf)
        return q, dist

    def nearest_safe(self, xy: np.ndarray, margin: float) -> np.ndarray:
        """Return the nearest point (..., 2) that is safe with ``margin`` (the point itself when it is).

        Raises ValueError when no top is wider than 2 × margin.
        """
        q, dist = self._clamped(xy, float(margin))
        if not np.isfinite(dist).any(axis=-1).all():
            raise ValueError(f"no top is wider than twice the margin {margin:g} m")
        best = np.argmin(dist, axis=-1)
        return np.take_along_axis(q, best[..., None, None], axis=-2)[..., 0, :]

    def region_index(self, xy: np.ndarray) -> np.ndarray | int:
        """Return the index of the top holding each point, or of the nearest one (ties: the lowest index)."""
        _, dist = self._clamped(xy, 0.0)
        best = np.argmin(dist, axis=-1)
        return int(best) if best.ndim == 0 else best

    def region(self, xy: np.ndarray) -> np.ndarray:
        """Return the convex top (4, 2) holding one point or nearest to it: vertices counter-clockwise, world."""
        p = _points(xy)
        if p.shape != (2,):
            raise ValueError(f"region takes one point (2,), got shape {p.shape}")
        return rect_polygon(self._rects[self.region_index(p)])

    def heights(self, points: np.ndarray) -> np.ndarray:
        """Return the ground height (...) under each point, metres: 0 on a top (edges included), ``-depth`` over a pit.

        ``points`` (..., 2) xy or (..., 3) (z ignored), world frame: a height scan.
        """
        p = np.asarray(points, dtype=float)
        if p.ndim == 0 or p.shape[-1] not in (2, 3):
            raise ValueError(f"points must have shape (..., 2) or (..., 3), got {p.shape}")
        on_top = (self.inside_distance(p[..., :2]) >= 0.0).any(axis=-1)
        return np.where(on_top, 0.0, -self.depth)

    def ground_height(self, xy: np.ndarray, radius: float) -> np.ndarray | float:
        """Return the local ground (m): 0 where a top lies within ``radius`` of the point, else ``-depth``.

        The level a robot standing there walks on, for fall and clearance checks: a robot whose
        base is over a narrow pit still has the tops around it as its ground.
        """
        _, dist = self._clamped(xy, 0.0)
        out = np.where((dist <= radius).any(axis=-1), 0.0, -self.depth)
        return float(out) if out.ndim == 0 else out

    def regions_h(
        self,
        base_xy_world: np.ndarray,
        base_yaw: float,
        map_error: Sequence[float] = (0.0, 0.0),
        radius: float | None = None,
    ) -> np.ndarray:
        """Return the tops near a base pose as convex polygons, an array (m, 4, 2) in the horizontal frame h, metres.

        The stack's per-period foothold input: the tops meeting the square window of half-side
        ``radius`` (default ``near_radius``) around the base, clipped to it (world axes), expressed
        in h (origin at the base, yaw ``base_yaw``) and shifted by ``map_error`` = (dx, dy) in h
        (a perception error). Vertices counter-clockwise; order: the layout's. The stack's
        ``set_foothold_regions`` input (:class:`MapRegions`). Built in C++ with the native
        backend, the same numbers bit for bit (:meth:`_window_regions_python`, the reference).
        """
        base = _pair(base_xy_world)
        error = _pair(map_error)
        if base is None or error is None:
            raise ValueError(
                f"base_xy_world and map_error must be finite (2,) in metres, got shapes "
                f"{np.shape(base_xy_world)}, {np.shape(map_error)}"
            )
        half = self.near_radius if radius is None else float(radius)
        return self._window_regions(*base, float(base_yaw), *error, half)

    def _window_regions(self, bx: float, by: float, yaw: float, ex: float, ey: float, half: float) -> np.ndarray:
        """:meth:`regions_h` of checked floats: in C++ when the native backend is built, else in Python."""
        c, s = math.cos(yaw), math.sin(yaw)
        native = _native_window_regions()
        if native is None:
            return self._window_regions_python(bx, by, c, s, ex, ey, half)
        return native(self._rects, bx, by, half, c, s, ex, ey)

    def _window_regions_python(
        self, bx: float, by: float, c: float, s: float, ex: float, ey: float, half: float
    ) -> np.ndarray:
        """The reference of :meth:`regions_h` ((c, s): cos and sin of the yaw), what the C++ one reproduces."""
        lo_x, lo_y, hi_x, hi_y = bx - half, by - half, bx + half, by + half  # the window, world axes
        # The tops meeting the window, clipped to it (max and min of each bound): the wide ones
        # and, of the others in x_min order, those from the first whose x_min + the widest one's
        # width reaches the window to the last whose x_min lies before its right edge.
        wide, x_min, narrow, widest = self._by_x
        first = bisect.bisect_left(x_min, lo_x - widest - 1e-9)
        boxes = []
        for index, (x0, y0, x1, y1) in wide + narrow[first : bisect.bisect_left(x_min, hi_x)]:
            x0 = lo_x if lo_x > x0 else x0
            y0 = lo_y if lo_y > y0 else y0
            x1 = hi_x if hi_x < x1 else x1
            y1 = hi_y if hi_y < y1 else y1
            if x1 > x0 and y1 > y0:
                # Counter-clockwise corners, like rect_polygon, relative to the base.
                x0, y0, x1, y1 = x0 - bx, y0 - by, x1 - bx, y1 - by
                boxes.append((index, (x0, y0, x1, y0, x1, y1, x0, y1)))
        boxes.sort()  # the layout's order
        corners = np.array([v for _, box in boxes for v in box], dtype=float).reshape(-1, 2)
        x, y = corners[:, 0], corners[:, 1]
        # x_h = R(-yaw) x, element by element (products, then sums, as the C++ one): a rotation
        # keeps the vertices counter-clockwise.
        out = np.empty_like(corners)
        out[:, 0] = x * c + y * s + ex
        out[:, 1] = y * c - x * s + ey
        return out.reshape(-1, 4, 2)


@functools.cache
def _native_window_regions():
    """The C++ builder of the map's regions (solo_gym.native), or None without the native backend."""
    from solo_gym import native

    return native.window_regions if native.AVAILABLE else None


@dataclass(frozen=True)
class MapRegions:
    """The env's foothold source: the map's tops near the *true* base pose, in frame h, shifted by ``map_error``.

    Called with the env's :class:`solo_gym.model.Physics` before every MPC period; returns the
    counter-clockwise polygons of :meth:`FootholdMap.regions_h`, an array (m, 4, 2): the stack's
    ``set_foothold_regions`` input, taken in one piece. Holds numbers only, so an env with it
    pickles and copies.
    """

    map_error: tuple[float, float] = (0.0, 0.0)  # metres, (dx, dy) in frame h: a perception error

    def __post_init__(self) -> None:
        error = _pair(self.map_error)
        if error is None:
            raise ValueError(f"map_error must be finite (dx, dy) in metres, got {self.map_error!r}")
        object.__setattr__(self, "map_error", error)

    def __call__(self, physics) -> np.ndarray:
        fmap = physics.foothold_map
        if fmap is None:
            raise ValueError("the foothold map needs a field in the model (Physics.foothold_map is None)")
        q = physics.qpos_view
        bx, by = float(q[0]), float(q[1])
        if not (math.isfinite(bx) and math.isfinite(by)):
            raise ValueError(f"the base position must be finite, got ({bx}, {by})")
        rot = physics.xmat_base_view  # world_R_base, row-major (9,)
        yaw = math.atan2(float(rot[3]), float(rot[0]))
        return fmap._window_regions(bx, by, yaw, *self.map_error, fmap.near_radius)

    def native_map(self, physics) -> tuple[np.ndarray, float, tuple[float, float]]:
        """Return what a native plant builds these regions from: the map's tops (n, 4), ``near_radius``, ``map_error``.

        :meth:`solo_gym.native.MujocoPlant.use_map`: the plant reads the true base pose at each
        MPC period and builds the regions of :meth:`__call__` in C++, the same numbers.
        """
        fmap = physics.foothold_map
        if fmap is None:
            raise ValueError("the foothold map needs a field in the model (Physics.foothold_map is None)")
        return fmap._rects, float(fmap.near_radius), self.map_error


# --- traversability ---------------------------------------------------------------------------
def nominal_offset(speed: float = NOMINAL_SPEED, stack: StackConfig | None = None) -> float:
    """Return the heuristic's forward offset from the shoulder at a steady walk, m: T_stance/2 · v (eq. 11)."""
    stack = StackConfig() if stack is None else stack
    stance = stack.gait.n_rows / 2 * stack.period  # seconds: a trot's stance is half the period
    return 0.5 * stance * speed


def traversal_shifts(
    layout: FieldLayout, speed: float = NOMINAL_SPEED, margin: float | None = None, step: float = TRAVERSE_SAMPLE
) -> np.ndarray:
    """Return the move (N, 2), m, from each nominal foothold to its nearest safe point (``margin``: default inset).

    Nominal footholds: every ``step`` m along both foot tracks from a stride before the field to a
    stride after it (the gait's phase on arrival is not known, so every x is a possible touchdown).
    """
    margin = FIELD.inset if margin is None else margin
    x0, x1 = layout.field_x
    stride = speed * StackConfig().gait.n_rows * StackConfig().period
    x = np.arange(x0 - stride, x1 + stride, step)
    y = np.array([FIELD.track_y, -FIELD.track_y])
    points = np.stack(np.broadcast_arrays(x[:, None], y[None, :]), axis=-1).reshape(-1, 2)
    fmap = FootholdMap(layout)
    return fmap.nearest_safe(points, margin) - points


def traversable(layout: FieldLayout, speed: float = NOMINAL_SPEED, planner: PlannerConfig | None = None) -> bool:
    """Return whether every nominal foothold has a safe point within the planner's reach.

    The foothold the map moves a nominal one to must stay inside the clamp of eq. 11
    (|offset| ≤ max_offset per axis from the shoulder), the offset being T_stance/2 · v forward.
    """
    planner = PlannerConfig() if planner is None else planner
    shifts = traversal_shifts(layout, speed)
    offset = nominal_offset(speed)
    reach = planner.max_offset
    forward = shifts[:, 0] + offset
    return bool(((np.abs(forward) <= reach + 1e-12) & (np.abs(shifts[:, 1]) <= reach + 1e-12)).all())
