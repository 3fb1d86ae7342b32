"""Raibert footstep heuristic (paper eq. 11) and the footholds over the MPC horizon (paper §IV-A).

Frames: h = horizontal frame of the base now (origin at the base, yaw only). Velocities
v_avg and v_ref are in h. Touchdown targets are ground points in h.

With a foothold map (the stack's per-period foothold regions, :class:`controllers.footholds.RegionSet`)
each target — heuristic + residual, clamped to the reach limit — is then moved to the nearest point
of a region that keeps the foot ``PlannerConfig.foothold.inset`` m inside its edges.
"""

from __future__ import annotations

import numpy as np

from controllers.config import GRAVITY, PlannerConfig
from controllers.footholds import RegionSet
from controllers.geometry import transform_xy


def base_displacement(v_ref: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return the base xy displacement (…, 2) and yaw (…) after t seconds at v_ref = (vx, vy, wz).

    The reference velocity is constant in the moving base frame, so the base follows an arc.
    """
    vx, vy, wz = float(v_ref[0]), float(v_ref[1]), float(v_ref[2])
    t = np.asarray(t, dtype=float)
    yaw = wz * t
    if abs(wz) < 1e-9:
        disp = np.stack([vx * t, vy * t], axis=-1)
    else:
        s, c = np.sin(yaw), np.cos(yaw)
        disp = np.stack([(vx * s + vy * (c - 1.0)) / wz, (vy * s - vx * (c - 1.0)) / wz], axis=-1)
    return disp, yaw


class FootstepPlanner:
    """Next touchdown of each foot from the heuristic of paper eq. 11."""

    def __init__(self, config: PlannerConfig, stance_duration: np.ndarray) -> None:
        self.config = config
        self.shoulders_xy = np.asarray(config.shoulders_xy, dtype=float)  # (4, 2) base frame, metres
        self.stance_duration = np.asarray(stance_duration, dtype=float)  # (4,) seconds
        self._centrifugal_gain = 0.5 * np.sqrt(config.h_ref / GRAVITY)

    def heuristic_offsets(
        self, v_avg_h: np.ndarray, v_ref: np.ndarray, residual_xy: np.ndarray | None = None
    ) -> np.ndarray:
        """Return the offsets (4, 2) from the shoulders of eq. 11 plus ``residual_xy``, clamped, metres.

        ``v_avg_h`` (≥2,) is the base velocity averaged over one gait period; ``v_ref`` =
        (vx, vy, wz) the reference; ``residual_xy`` (4, 2) the residual action (None: none).
        The clamp (``max_offset`` per axis) comes last, so no residual moves a target beyond it.
        """
        v = np.asarray(v_avg_h[:2], dtype=float)
        v_err = v - np.asarray(v_ref[:2], dtype=float)
        wz = float(v_ref[2])
        # v × ω_ref with ω_ref = (0, 0, wz): (vy wz, -vx wz).
        cross = np.array([v[1] * wz, -v[0] * wz])
        offsets = (
            0.5 * self.stance_duration[:, None] * v[None, :]
            + self.config.k_feedback * v_err[None, :]
            + self._centrifugal_gain * cross[None, :]
        )
        if residual_xy is not None:
            offsets = offsets + residual_xy
        return np.clip(offsets, -self.config.max_offset, self.config.max_offset)

    def touchdown_targets(
        self,
        time_to_touchdown: np.ndarray,
        v_avg_h: np.ndarray,
        v_ref: np.ndarray,
        residual_xy: np.ndarray | None = None,
        regions: RegionSet | None = None,
    ) -> np.ndarray:
        """Return each foot's touchdown point xy (4, 2) in h, landing ``time_to_touchdown`` (4,) s from now.

        ``residual_xy`` (4, 2), metres in the base frame at touchdown, is added to the heuristic
        before its clamp (the residual action of the env); ``regions``: the foothold map's regions in h, onto
        which the targets are projected (None: no map).
        """
        offsets = self.heuristic_offsets(v_avg_h, v_ref, residual_xy)
        targets = self._targets_at(np.asarray(time_to_touchdown, dtype=float), offsets, v_ref)
        if regions is not None:
            targets = regions.project(targets)[0]
        return targets

    def shoulders_at(self, t: np.ndarray, v_ref: np.ndarray) -> np.ndarray:
        """Return the shoulder projections xy (…, 4, 2) in h where the reference puts the base t (…, 4) s from now."""
        return self._targets_at(np.asarray(t, dtype=float), np.zeros_like(self.shoulders_xy), v_ref)

    def _targets_at(self, t: np.ndarray, offsets: np.ndarray, v_ref: np.ndarray) -> np.ndarray:
        """Touchdown points (…, 4, 2) for touchdown times t (…, 4): base pose then + R(yaw)(shoulder+offset)."""
        disp, yaw = base_displacement(v_ref, t)
        return transform_xy(disp, yaw, self.shoulders_xy + offsets)

    def horizon_footholds(
        self,
        contacts: np.ndarray,
        stance_feet_xy: np.ndarray,
        node_dt: float,
        v_avg_h: np.ndarray,
        v_ref: np.ndarray,
        residual_xy: np.ndarray | None = None,
        regions: RegionSet | None = None,
    ) -> np.ndarray:
        """Return the contact points (N, 4, 3) in h for MPC nodes starting now, ground at z = 0.

        ``contacts`` (N, 4): stance flags of node k (node 0 = the current row);
        ``stance_feet_xy`` (4, 2): where the feet are now (used until their next touchdown).
        A foot landing at node j uses the heuristic target for a touchdown j·node_dt from now,
        projected onto ``regions`` when given (as :meth:`touchdown_targets`).
        """
        contacts = np.asarray(contacts, dtype=bool)
        n = contacts.shape[0]
        starts = np.zeros_like(contacts)
        starts[1:] = contacts[1:] & ~contacts[:-1]
        node_idx = np.arange(n)[:, None]
        last_start = np.maximum.accumulate(np.where(starts, node_idx, -1), axis=0)  # (N, 4)
        offsets = self.heuristic_offsets(v_avg_h, v_ref, residual_xy)
        targets = self._targets_at(np.maximum(last_start, 0) * node_dt, offsets, v_ref)  # (N, 4, 2)
        if regions is not None:
            targets = regions.project(targets)[0]
        footholds = np.zeros((n, contacts.shape[1], 3))
        current = np.broadcast_to(np.asarray(stance_feet_xy, dtype=float), targets.shape)
        footholds[..., :2] = np.where((last_start < 0)[..., None], current, targets)
        return footholds
