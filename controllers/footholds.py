"""Foothold regions in the reference stack: projecting footstep targets onto safe ground, and the region penalty.

The paper's footstep heuristic and footsteps MPC assume flat ground (§V-B: neither "can handle a
non-flat ground"). Given a map of where the feet may land — convex polygons in the horizontal
frame h, vertices counter-clockwise, metres (the stack's per-period foothold input) — these
blocks keep the footholds on it, in the footstep target order of the stack: heuristic (eq. 11)
+ residual, clamped to the reach limit, then **projected** onto the nearest safe point of a
region (:func:`project_targets`); the footsteps MPC may then move a touchdown only inside its
**assigned** region, through a squared-hinge penalty of the region's edges
(:func:`region_penalty`), the same kind of penalised inequality as the shoulder limit of eq. 21.

A region with k edges is the half-planes nᵢ·p ≤ cᵢ (nᵢ the outward unit normal of edge i);
"safe with margin m" is nᵢ·p + m ≤ cᵢ for every i, the region shrunk by m. The margin a foot
needs is its sphere's radius plus a projection margin (:class:`FootholdConfig`). Pure numpy.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from controllers.dimensions import FOOT_RADIUS

_FEASIBLE_TOL = 1e-12  # metres: a candidate point this far outside a shrunk edge still counts as on it
PAD_OFFSET = 1e9  # metres: offset of the padding half-planes of a batch (never active)


@dataclass(frozen=True)
class FootholdConfig:
    """Numbers of the foothold blocks."""

    foot_radius: float = FOOT_RADIUS  # metres, the foot sphere
    # Kept inside a region's edge beyond the foot radius: the swing foot lands within ≈1 cm of
    # its target on flat ground; the rest is slack. Tops narrower than twice the inset are
    # refused by the terrain (solo_gym.terrain.FieldConfig.projection_margin, the same number).
    projection_margin: float = 0.015  # metres
    # Weight of the squared hinge of the region inequality, per m², on each node where the foot
    # is in stance (like eq. 21's kinematic barrier). Against the shoulder regularisation of
    # eq. 22 (0.5 per m², ≈12 stance nodes, a foot a few cm off its shoulder) the hinge's
    # gradient 2 w v balances at a violation v of well under 1 mm with w = 1e3; to be measured on
    # the footsteps MPC's problems when the blocks are wired in.
    region_weight: float = 1e3

    @property
    def inset(self) -> float:
        """Distance (m) a foot centre is kept inside a region's edge: foot radius + projection margin."""
        return self.foot_radius + self.projection_margin


class Halfspaces(NamedTuple):
    """A convex region as half-planes: normals (k, 2) · p ≤ offsets (k,), metres."""

    normals: np.ndarray  # (k, 2) outward unit normals of the edges
    offsets: np.ndarray  # (k,) nᵢ·vᵢ for a vertex vᵢ of edge i


class FootholdProjection(NamedTuple):
    """Targets after the projection onto the map."""

    targets: np.ndarray  # (n, 2) projected targets, metres, frame h
    region: np.ndarray  # (n,) index of each target's assigned region, -1 when none could hold it
    moved: np.ndarray  # (n,) bool, whether the projection moved the target


def check_polygon(polygon: np.ndarray, what: str = "region") -> np.ndarray:
    """Return ``polygon`` as a float array (k, 2) if it is a convex polygon, vertices counter-clockwise.

    Raises ValueError (what was expected, what came) for another shape, non-finite vertices,
    clockwise order, or a non-convex or degenerate polygon.
    """
    poly = np.asarray(polygon, dtype=float)
    if poly.ndim != 2 or poly.shape[1] != 2 or poly.shape[0] < 3:
        raise ValueError(f"{what} must be a polygon (k, 2) with k >= 3 vertices (m, frame h), got shape {poly.shape}")
    if not np.isfinite(poly).all():
        raise ValueError(f"{what} has non-finite vertices: {poly.tolist()}")
    edges = np.roll(poly, -1, axis=0) - poly
    turns = edges[:, 0] * np.roll(edges, -1, axis=0)[:, 1] - edges[:, 1] * np.roll(edges, -1, axis=0)[:, 0]
    scale = float(np.max(np.abs(edges))) ** 2
    if not (turns > 1e-12 * scale).all():
        raise ValueError(
            f"{what} must be convex with its vertices counter-clockwise (every turn to the left), "
            f"got vertices {poly.tolist()}"
        )
    return poly


def check_regions(regions: Sequence[np.ndarray] | None) -> tuple[np.ndarray, ...] | None:
    """Return the regions as a tuple of checked polygons (:func:`check_polygon`), or None for none."""
    if regions is None:
        return None
    if isinstance(regions, (str, bytes)) or not hasattr(regions, "__iter__"):
        raise ValueError(
            f"foothold regions must be None or a sequence of polygons (k, 2), got {type(regions).__name__}"
        )
    return tuple(check_polygon(r, f"foothold region {i}") for i, r in enumerate(regions))


def halfspaces(polygon: np.ndarray) -> Halfspaces:
    """Return the half-planes of a convex counter-clockwise polygon (k, 2): edge i from vertex i to i + 1."""
    poly = check_polygon(polygon)
    edges = np.roll(poly, -1, axis=0) - poly
    normals = np.column_stack([edges[:, 1], -edges[:, 0]])  # the edge turned by -90°: outward for counter-clockwise
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return Halfspaces(normals, (normals * poly).sum(axis=1))


def project_to_region(point: np.ndarray, region: np.ndarray | Halfspaces, margin: float = 0.0) -> np.ndarray | None:
    """Return the nearest point (2,) to ``point`` that is ``margin`` m inside ``region``, or None if none is.

    The nearest point of the shrunk region {p: nᵢ·p ≤ cᵢ - margin} is the point itself, its
    projection onto one shrunk edge line or the meeting point of two; the nearest feasible
    candidate is the answer (exact, for any convex polygon: edges that the margin makes vanish
    simply give no feasible candidate).
    """
    p = np.asarray(point, dtype=float)
    if p.shape != (2,) or not np.isfinite(p).all():
        raise ValueError(f"point must be finite (2,) in metres, got {point!r}")
    normals, offsets = region if isinstance(region, Halfspaces) else halfspaces(region)
    c = offsets - float(margin)
    slack = normals @ p - c
    if (slack <= 0.0).all():
        return p.copy()
    k = len(c)
    # Projections onto each shrunk edge line.
    candidates = [p - slack[:, None] * normals]
    # Meeting points of every pair of lines.
    i, j = np.triu_indices(k, 1)
    det = normals[i, 0] * normals[j, 1] - normals[i, 1] * normals[j, 0]
    ok = np.abs(det) > 1e-12
    if ok.any():
        i, j, det = i[ok], j[ok], det[ok]
        x = (c[i] * normals[j, 1] - c[j] * normals[i, 1]) / det
        y = (normals[i, 0] * c[j] - normals[j, 0] * c[i]) / det
        candidates.append(np.column_stack([x, y]))
    q = np.concatenate(candidates)
    feasible = (q @ normals.T - c <= _FEASIBLE_TOL).all(axis=1)
    if not feasible.any():
        return None
    q = q[feasible]
    return q[np.argmin(((q - p) ** 2).sum(axis=1))]


def assign_region(
    point: np.ndarray, regions: Sequence[np.ndarray | Halfspaces], margin: float = 0.0
) -> tuple[int, np.ndarray | None]:
    """Return (index, projected point) of the region whose ``margin``-safe part is nearest to ``point``.

    A point already safe in a region is assigned the first such region and kept; ties go to the
    lowest index; regions too small for the margin are skipped. (-1, None) when none can hold it.
    """
    best, best_q, best_d = -1, None, np.inf
    p = np.asarray(point, dtype=float)
    for index, region in enumerate(regions):
        q = project_to_region(p, region, margin)
        if q is None:
            continue
        d = float(((q - p) ** 2).sum())
        if d < best_d:
            best, best_q, best_d = index, q, d
            if d == 0.0:
                break
    return best, best_q


def project_targets(targets_h: np.ndarray, regions: Sequence[np.ndarray] | None, margin: float) -> FootholdProjection:
    """Project each footstep target (n, 2) in h onto the nearest ``margin``-safe point of the regions.

    The step after the reach clamp in the stack's footstep target order. Without regions (None)
    the targets are kept and assigned no region; a target no region can hold is kept too
    (region -1), and the caller decides (e.g. keep the heuristic's).
    """
    targets = np.asarray(targets_h, dtype=float)
    if targets.ndim != 2 or targets.shape[1] != 2:
        raise ValueError(f"targets_h must be (n, 2) in metres, got shape {targets.shape}")
    out = targets.copy()
    index = np.full(len(targets), -1, dtype=int)
    if regions is None:
        return FootholdProjection(out, index, np.zeros(len(targets), dtype=bool))
    spaces = [halfspaces(r) for r in regions]
    for foot, target in enumerate(targets):
        k, q = assign_region(target, spaces, margin)
        if k >= 0:
            index[foot], out[foot] = k, q
    return FootholdProjection(out, index, (out != targets).any(axis=1))


def stack_halfspaces(spaces: Sequence[Halfspaces], n_edges: int | None = None) -> Halfspaces:
    """Return the regions' half-planes stacked for a batch: normals (n, K, 2), offsets (n, K).

    Regions with fewer than K edges (default: the most of any) are padded with half-planes that
    are never active (zero normal, a huge offset).
    """
    k_max = max(len(s.offsets) for s in spaces) if n_edges is None else int(n_edges)
    normals = np.zeros((len(spaces), k_max, 2))
    offsets = np.full((len(spaces), k_max), PAD_OFFSET)
    for i, (n, c) in enumerate(spaces):
        if len(c) > k_max:
            raise ValueError(f"region {i} has {len(c)} edges, more than the batch's {k_max}")
        normals[i, : len(c)] = n
        offsets[i, : len(c)] = c
    return Halfspaces(normals, offsets)


def region_penalty(
    r: np.ndarray, region: Halfspaces, margin: float, weight: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return the region penalty ℓ = w Σᵢ ((nᵢ·r - cᵢ + margin)⁺)², its gradient and Gauss-Newton Hessian.

    ``r`` (..., 2): touchdown points in h, metres; ``region``: half-planes (..., k, 2) and (..., k)
    broadcasting against ``r`` (one region, or one per point from :func:`stack_halfspaces`).
    Zero inside the region shrunk by ``margin``, growing with the square of the distance past
    each edge: the penalised inequality of eq. 21's kind. Returns value (...), gradient (..., 2)
    = 2 w Σ vᵢ⁺ nᵢ and Hessian (..., 2, 2) = 2 w Σ_{vᵢ > 0} nᵢ nᵢᵀ — the Gauss-Newton form of
    eq. 21's, here exact wherever no edge is exactly at its limit (the inequality is linear in r).
    """
    r = np.asarray(r, dtype=float)
    normals, offsets = region
    violation = np.maximum(np.einsum("...kj,...j->...k", normals, r) - offsets + margin, 0.0)
    value = weight * (violation * violation).sum(axis=-1)
    grad = 2.0 * weight * np.einsum("...k,...kj->...j", violation, normals)
    active = (violation > 0.0).astype(float)
    hess = 2.0 * weight * np.einsum("...k,...ki,...kj->...ij", active, normals, normals)
    return value, grad, hess


def _stacked_halfspaces(regions: Sequence[np.ndarray]) -> Halfspaces:
    """Return :func:`stack_halfspaces` of the regions' :func:`halfspaces`, computed for all at once.

    The same numbers as region by region (the same operations per edge), and the same errors
    (:func:`check_polygon` names the first bad region).
    """
    polygons = [np.asarray(r, dtype=float) for r in regions]
    if not polygons:
        raise ValueError("a RegionSet needs at least one region; use None for no map")
    for i, poly in enumerate(polygons):
        if poly.ndim != 2 or poly.shape[1] != 2 or poly.shape[0] < 3 or not np.isfinite(poly).all():
            check_polygon(poly, f"foothold region {i}")  # raises, saying what was expected
    counts = np.array([len(p) for p in polygons])
    k = int(counts.max())
    vertices = np.zeros((len(polygons), k, 2))
    for i, poly in enumerate(polygons):
        vertices[i, : len(poly)] = poly
    index = np.arange(k)
    valid = index[None, :] < counts[:, None]  # (R, K)
    rows = np.arange(len(polygons))[:, None]
    edges = vertices[rows, (index[None, :] + 1) % counts[:, None]] - vertices  # edge i: vertex i to i + 1
    following = edges[rows, (index[None, :] + 1) % counts[:, None]]
    turns = edges[..., 0] * following[..., 1] - edges[..., 1] * following[..., 0]
    scale = np.where(valid, np.abs(edges).max(axis=-1), 0.0).max(axis=1) ** 2
    bad = np.flatnonzero(~np.where(valid, turns > 1e-12 * scale[:, None], True).all(axis=1))
    if bad.size:
        check_polygon(polygons[bad[0]], f"foothold region {bad[0]}")  # raises, saying what was expected
    normals = np.stack([edges[..., 1], -edges[..., 0]], axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        normals = normals / np.sqrt((normals * normals).sum(axis=-1, keepdims=True))
    offsets = (normals * vertices).sum(axis=-1)
    normals = np.where(valid[..., None], normals, 0.0)
    offsets = np.where(valid, offsets, PAD_OFFSET)
    return Halfspaces(normals, offsets)


class RegionSet:
    """A period's foothold regions, prepared once for projecting many targets (the planner's form).

    ``regions``: convex counter-clockwise polygons (k_i, 2) in h, metres. Holds their half-planes
    stacked (:func:`stack_halfspaces`) and the meeting points of every pair of edge lines of each
    region shrunk by ``margin``; :meth:`project` gives what :func:`project_targets` gives, for
    any number of points at once.
    """

    def __init__(self, regions: Sequence[np.ndarray], margin: float) -> None:
        self.margin = float(margin)
        self.spaces = _stacked_halfspaces(regions)
        self.counts = [len(r) for r in regions]  # vertices of each region
        # The polygons padded to (R, K, 2) with zeros (the form the native blocks take).
        self.vertices = np.zeros((len(regions), max(self.counts), 2))
        for i, polygon in enumerate(regions):
            self.vertices[i, : self.counts[i]] = polygon
        normals, offsets = self.spaces
        self._shrunk = offsets - self.margin  # (R, K)
        self.shrunk = Halfspaces(normals, self._shrunk)  # the regions shrunk by the margin (padded: never active)
        k = normals.shape[1]
        i, j = np.triu_indices(k, 1)
        det = normals[:, i, 0] * normals[:, j, 1] - normals[:, i, 1] * normals[:, j, 0]  # (R, P)
        ok = np.abs(det) > 1e-12
        c = self._shrunk
        with np.errstate(divide="ignore", invalid="ignore"):
            x = (c[:, i] * normals[:, j, 1] - c[:, j] * normals[:, i, 1]) / det
            y = (normals[:, i, 0] * c[:, j] - normals[:, j, 0] * c[:, i]) / det
        corners = np.stack([x, y], axis=-1)  # (R, P, 2)
        feasible = (np.einsum("rpj,rkj->rpk", np.nan_to_num(corners), normals) - c[:, None, :] <= _FEASIBLE_TOL).all(-1)
        self._corners = np.where((ok & feasible)[..., None], corners, np.nan)

    def project(self, points_h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return each point (..., 2) moved to the nearest ``margin``-safe point of a region, and the region index.

        A point safe in a region is kept and assigned the first such region; ties go to the
        lowest index; a point no region can hold is kept, index -1.

        A region's distance is at least its largest edge slack (the point's distance past that
        edge line), so the candidates are searched only in the regions that bound does not rule
        out against the region of the smallest bound: the same answer as searching them all.
        """
        p = np.asarray(points_h, dtype=float)
        shape = p.shape[:-1]
        p = p.reshape(-1, 2)
        normals, _ = self.spaces
        slack = np.einsum("rkj,nj->nrk", normals, p) - self._shrunk  # (n, R, K)
        inside = (slack <= 0.0).all(axis=-1)  # (n, R)
        bound = np.maximum(slack.max(axis=-1), 0.0) ** 2  # (n, R): at most the squared distance
        rows = np.arange(len(p))
        first = np.argmin(bound, axis=-1)  # (n,): the region of the smallest bound
        d = np.full(bound.shape, np.inf)
        q = np.zeros((*bound.shape, 2))
        q[rows, first], d[rows, first] = self._nearest(p, first, slack[rows, first])
        d = np.where(inside, 0.0, d)
        # The other regions whose bound does not exceed that distance (usually none: the regions
        # are apart).
        maybe = bound <= d[rows, first][:, None]
        maybe[rows, first] = False
        if maybe.any():
            pi, ri = np.nonzero(maybe)
            q[pi, ri], d[pi, ri] = self._nearest(p[pi], ri, slack[pi, ri])
            d = np.where(inside, 0.0, d)
        q = np.where(inside[..., None], p[:, None, :], q)
        region = np.argmin(d, axis=-1)  # (n,): first nearest region
        found = np.isfinite(d[rows, region])
        out = np.where(found[:, None], q[rows, region], p)
        index = np.where(found, region, -1)
        return out.reshape(*shape, 2), index.reshape(shape)

    def _nearest(self, p: np.ndarray, region: np.ndarray, slack: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return the nearest safe point (m, 2) of region ``region[i]`` (m,) to ``p[i]`` and its squared distance (m,).

        ``slack`` (m, K): n·p - c' of the region's edges. The candidates: the projections onto
        each shrunk edge line and the meeting points of two, the first nearest feasible one
        (distance inf when none is feasible).
        """
        normals = self.spaces.normals[region]  # (m, K, 2)
        c = self._shrunk[region]  # (m, K)
        edge = p[:, None, :] - slack[..., None] * normals  # (m, K, 2)
        edge_ok = (np.einsum("mej,mkj->mek", edge, normals) - c[:, None, :] <= _FEASIBLE_TOL).all(-1)
        q = np.concatenate([np.where(edge_ok[..., None], edge, np.nan), self._corners[region]], axis=1)  # (m, C, 2)
        d = ((q - p[:, None, :]) ** 2).sum(axis=-1)
        d = np.where(np.isnan(d), np.inf, d)
        best = np.argmin(d, axis=-1)  # first nearest candidate
        rows = np.arange(len(p))
        return q[rows, best], d[rows, best]
