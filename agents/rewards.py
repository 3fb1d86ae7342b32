"""The residual-policy reward: named terms, each logged (``info["agent_reward_terms"]``).

reward = Σ weight · term over

- ``tracking``: exp(-|v_xy - v_ref_xy|² / σ_v) + ½ exp(-(wz - wz_ref)² / σ_w), true base
  velocity in the yaw frame (the critic may see the truth; the actor never does);
- ``survival``: 1 per step standing, ``fall_penalty`` on the step that ends in a fall or a
  controller error;
- ``attitude``: roll² + pitch² of the true base, rad²;
- ``residual``: mean squared residual action (the policy's departure from the heuristic);
- ``effort``: Σ τ² of the motor torques at the end of the step, Nm².
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

REWARD_TERMS = ("tracking", "survival", "attitude", "residual", "effort")


@dataclass(frozen=True)
class ResidualRewardConfig:
    """Weights and shapes of the reward terms."""

    tracking: float = 1.0
    survival: float = 0.5
    attitude: float = -2.0
    residual: float = -0.2
    effort: float = -1e-3
    sigma_linvel: float = 0.04  # (m/s)²
    sigma_yaw_rate: float = 0.1  # (rad/s)²
    fall_penalty: float = -20.0  # survival term on a failing step


# Named reward weightings (``solo-gym train --reward NAME``). "robust": a fall costs 2.5x more
# (-50, i.e. -25 after the survival weight, about 15 steps of full tracking reward) and the
# residual's penalty is halved, so recovering from a push by a larger foothold change pays.
REWARDS: dict[str, ResidualRewardConfig] = {
    "default": ResidualRewardConfig(),
    "robust": ResidualRewardConfig(residual=-0.1, fall_penalty=-50.0),
}


def reward_config(name: str) -> ResidualRewardConfig:
    """Return the named reward weighting of :data:`REWARDS` (ValueError naming the valid ones)."""
    if name not in REWARDS:
        raise ValueError(f"unknown reward {name!r}; valid: {', '.join(REWARDS)}")
    return REWARDS[name]


class ResidualReward:
    """Callable ``(env, action, info, terminated) -> (reward, terms)`` for :class:`agents.envs.RandomisedEnv`."""

    def __init__(self, config: ResidualRewardConfig = ResidualRewardConfig()) -> None:
        self.config = config

    def reset(self, env) -> None:
        """Start an episode (no state kept today)."""

    def __call__(self, env, action: np.ndarray, info: dict, terminated: bool) -> tuple[float, dict[str, float]]:
        cfg = self.config
        physics = env.unwrapped.physics
        velocity, command = info["base_velocity"], info["command"]
        failed = terminated and info.get("termination") not in (None, "time_limit")
        if failed:
            tracking = 0.0
        else:
            e_v = float((velocity[0] - command[0]) ** 2 + (velocity[1] - command[1]) ** 2)
            e_w = float((velocity[2] - command[2]) ** 2)
            tracking = math.exp(-e_v / cfg.sigma_linvel) + 0.5 * math.exp(-e_w / cfg.sigma_yaw_rate)
        rot = physics.xmat_base_view
        # Roll and pitch of world_R_base (row-major): pitch = -asin(R20), roll = atan2(R21, R22).
        pitch = -math.asin(max(-1.0, min(1.0, float(rot[6]))))
        roll = math.atan2(float(rot[7]), float(rot[8]))
        torque = np.asarray(physics.actuator_force_view, dtype=float)
        terms = {
            "tracking": tracking,
            "survival": cfg.fall_penalty if failed else 1.0,
            "attitude": 0.0 if failed else roll * roll + pitch * pitch,
            "residual": float(np.mean(np.square(np.clip(action, -1.0, 1.0)))),
            "effort": 0.0 if failed else float(np.dot(torque, torque)),
        }
        reward = sum(getattr(cfg, name) * value for name, value in terms.items())
        return float(reward), terms

    def weights(self) -> dict:
        """Return the configuration as a dict (for the run's config file)."""
        return asdict(self.config)
