"""The footstep-policy observation: what the robot measures and a foothold decision needs.

Built from the control stack's estimates and plan only (``ControlStack.footstep_features``), so
a policy trained on it is deployable: no simulator state enters it. Frames: h = the horizontal
(yaw-only) frame of the base as the stack places it (README, "What is in the tree": stack.py).
The heuristic targets are those of the Raibert rule (paper eq. 11) without the residual; the
residual action moves them, in the base frame at touchdown (``Solo12-v0`` with a controller).

Layout (:data:`FOOTSTEP_OBS_LAYOUT`, float64), legs FL FR HL HR:

- ``base_linvel`` (3): estimated base velocity in h, m/s;
- ``base_linvel_avg`` (2): its mean over one gait period (eq. 11's v), m/s;
- ``base_attitude`` (2): estimated roll, pitch, rad;
- ``base_angvel`` (3): estimated angular velocity in h, rad/s;
- ``base_height`` (1): estimated base height above the ground minus the standing height, m;
- ``command`` (3): the reference (vx, vy m/s, wz rad/s), clipped to the stack's limits;
- ``gait_phase`` (2): sin and cos of 2π · (position in the gait cycle);
- ``contacts_ahead`` (12): planned stance (0/1) per foot of the gait rows 0, 4 and 8 ahead;
- ``time_to_touchdown`` (4): s until each foot's next touchdown;
- ``heuristic_targets`` (8): each foot's heuristic touchdown xy in h, minus its shoulder, m;
- ``feet_pos`` (8): each foot's current (desired) xy in h, minus its shoulder, m;
- ``prev_action`` (8): the last residual action, in [-1, 1].
"""

from __future__ import annotations

import numpy as np

FOOTSTEP_SCALE = 0.05  # metres per unit of the footstep-residual action: the env's default
CONTACT_ROWS_AHEAD = (0, 4, 8)  # gait rows (20 ms each) ahead whose contact flags are observed

_SIZES = (
    ("base_linvel", 3),
    ("base_linvel_avg", 2),
    ("base_attitude", 2),
    ("base_angvel", 3),
    ("base_height", 1),
    ("command", 3),
    ("gait_phase", 2),
    ("contacts_ahead", 4 * len(CONTACT_ROWS_AHEAD)),
    ("time_to_touchdown", 4),
    ("heuristic_targets", 8),
    ("feet_pos", 8),
    ("prev_action", 8),
)


def _layout() -> dict[str, slice]:
    out, start = {}, 0
    for name, size in _SIZES:
        out[name] = slice(start, start + size)
        start += size
    return out


FOOTSTEP_OBS_LAYOUT: dict[str, slice] = _layout()
FOOTSTEP_OBS_DIM = FOOTSTEP_OBS_LAYOUT["prev_action"].stop
OBSERVATIONS = ("default", "footstep")


_PHASE = FOOTSTEP_OBS_LAYOUT["gait_phase"]


def footstep_observation(stack, command: np.ndarray, prev_action: np.ndarray) -> np.ndarray:
    """Return the observation (FOOTSTEP_OBS_DIM,) of ``stack`` before its next tick.

    ``command``: the reference (vx, vy, wz) for the next step; ``prev_action``: the last
    residual action (8,). A native core writes it in one call (the same values as
    :func:`footstep_observation_from_features`, to the last bit); else it is built from
    ``stack.footstep_features`` here.
    """
    prev_action = _residuals(prev_action)
    write = getattr(getattr(stack, "core", None), "write_footstep_observation", None)
    if write is None:
        return footstep_observation_from_features(stack, command, prev_action)
    out = np.empty(FOOTSTEP_OBS_DIM)
    phase = write(command, prev_action, out)
    # numpy's sin and cos, as footstep_observation_from_features computes them (not C++'s: the last bit).
    out[_PHASE] = np.sin(2 * np.pi * phase), np.cos(2 * np.pi * phase)
    return out


def _residuals(prev_action) -> np.ndarray:
    prev_action = np.asarray(prev_action, dtype=float)
    if prev_action.shape != (8,):
        raise ValueError(f"prev_action must have shape (8,) (footstep residuals), got {prev_action.shape}")
    return prev_action


def footstep_observation_from_features(stack, command: np.ndarray, prev_action: np.ndarray) -> np.ndarray:
    """:func:`footstep_observation` built from ``stack.footstep_features(command)`` in Python (any core)."""
    prev_action = _residuals(prev_action)
    f = stack.footstep_features(command)
    shoulders = stack.planner.shoulders_xy
    return np.concatenate(
        (
            f.base_linvel_h,
            f.base_linvel_h_avg[:2],
            f.base_rpy[:2],
            f.base_angvel_h,
            [f.base_height - stack.base_height_ref],
            f.command,
            [np.sin(2 * np.pi * f.gait_phase), np.cos(2 * np.pi * f.gait_phase)],
            f.contacts_ahead[list(CONTACT_ROWS_AHEAD)].ravel().astype(float),
            f.time_to_touchdown,
            (f.heuristic_h - shoulders).ravel(),
            (f.feet_h - shoulders).ravel(),
            prev_action,
        )
    )
