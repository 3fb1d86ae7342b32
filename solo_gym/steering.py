"""An operator steering the walk along the x axis, from the true base pose (the joystick of the paper's runs).

The stack tracks a velocity command, not a heading: with a noisy gyro the walk turns slowly
(Léziart et al., RA-L 2022, run their experiments with an operator on a joystick). The operator
here sees the robot (the simulator's base pose) and, once per env step, adds to the applied
command a proportional correction of the heading error (target yaw 0) to the yaw rate and of
the lateral offset (target y = 0) to the lateral velocity, each clipped so it stays small; the
forward velocity is left as commanded (README, "Stepping stones and gaps").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from solo_gym.validation import check_number


@dataclass(frozen=True)
class SteerConfig:
    """Gains and limits of the steering operator (first-order time constants, s; clips, m/s and rad/s)."""

    heading_time: float = 1.0  # s, wz correction = -yaw / heading_time
    lateral_time: float = 1.0  # s, vy correction = -y / lateral_time
    max_yaw_rate: float = 0.3  # rad/s, |Δwz| clip
    max_lateral_speed: float = 0.1  # m/s, |Δvy| clip

    def __post_init__(self) -> None:
        for name in ("heading_time", "lateral_time", "max_yaw_rate", "max_lateral_speed"):
            object.__setattr__(self, name, check_number(getattr(self, name), name, low=0.0, low_open=True))


def steer_correction(config: SteerConfig, base_y_world: float, yaw: float) -> np.ndarray:
    """Return the operator's correction (Δvx, Δvy, Δwz) = (0, m/s in the yaw frame, rad/s), (3,).

    ``base_y_world``: the true lateral offset of the base from the field's axis, m (world);
    ``yaw``: the true heading of the base, rad (world; wrapped to (-π, π]).
    """
    heading = math.remainder(yaw, 2.0 * math.pi)
    dwz = -heading / config.heading_time
    dvy = -base_y_world / config.lateral_time
    return np.array(
        [
            0.0,
            min(max(dvy, -config.max_lateral_speed), config.max_lateral_speed),
            min(max(dwz, -config.max_yaw_rate), config.max_yaw_rate),
        ]
    )
