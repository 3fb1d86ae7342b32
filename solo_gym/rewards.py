"""The reward terms and their named weightings: the env's reward and the residual policy's.

One set of term functions, one set of names. A reward is Σ weight · term over the terms of its
configuration, summed in the configuration's order:

- ``lin_vel_tracking``: exp(-|v_xy - v_ref_xy|² / sigma_lin_vel), true base velocity in the yaw
  frame against the applied command, in [0, 1];
- ``yaw_rate_tracking``: exp(-(wz - wz_ref)² / sigma_yaw_rate), in [0, 1];
- ``torque``: Σ τ² of the motor torques at the end of the step, Nm²;
- ``action_rate``: Σ (a - a_prev)² (the env's reward);
- ``alive``: 1 per step standing; on the step that ends in a failure the configuration's
  ``fall_penalty`` (the env's reward: 0);
- ``attitude``: roll² + pitch² of the true base, rad² (the residual policy's reward);
- ``residual``: mean squared residual action, the policy's departure from its base (the
  residual policy's reward).

:class:`RewardConfig` weighs the env's reward (``info["reward_terms"]``);
:class:`ResidualRewardConfig` the residual policy's (``info["agent_reward_terms"]``, named in
:data:`RESIDUAL_REWARDS`: ``solo-gym train --reward NAME``), computed by :class:`ResidualReward`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import InitVar, asdict, dataclass

import numpy as np


# --- the terms ---------------------------------------------------------------------------------
def lin_vel_tracking(base_vel_h: Sequence[float], command: Sequence[float], sigma: float) -> float:
    """Return exp(-|v_xy - v_ref_xy|² / sigma) in [0, 1]."""
    dx = base_vel_h[0] - command[0]
    dy = base_vel_h[1] - command[1]
    return math.exp(-(dx * dx + dy * dy) / sigma)


def yaw_rate_tracking(base_vel_h: Sequence[float], command: Sequence[float], sigma: float) -> float:
    """Return exp(-(wz - wz_ref)² / sigma) in [0, 1]."""
    dz = base_vel_h[2] - command[2]
    return math.exp(-(dz * dz) / sigma)


def torque_squared(torque: np.ndarray) -> float:
    """Return Σ tau² (Nm²)."""
    return float(np.dot(torque, torque))


def action_rate(action: np.ndarray, prev_action: np.ndarray) -> float:
    """Return Σ (a - a_prev)²."""
    diff = action - prev_action
    return float(np.dot(diff, diff))


def attitude_squared(world_R_base: np.ndarray) -> float:
    """Return roll² + pitch² (rad²) of a base orientation given as its 9 row-major entries."""
    # pitch = -asin(R20), roll = atan2(R21, R22).
    pitch = -math.asin(max(-1.0, min(1.0, float(world_R_base[6]))))
    roll = math.atan2(float(world_R_base[7]), float(world_R_base[8]))
    return roll * roll + pitch * pitch


def residual_squared(action: np.ndarray) -> float:
    """Return the mean of the squared residual action, clipped to [-1, 1]."""
    return float(np.mean(np.square(np.clip(action, -1.0, 1.0))))


# --- the env's reward --------------------------------------------------------------------------
REWARD_TERMS = ("lin_vel_tracking", "yaw_rate_tracking", "torque", "action_rate", "alive")


@dataclass(frozen=True)
class RewardConfig:
    """Weights of the env's reward terms (reward = Σ weight · term) and their shape parameters."""

    lin_vel_tracking: float = 1.0
    yaw_rate_tracking: float = 0.5
    torque: float = -1e-3
    action_rate: float = -0.01
    alive: float = 0.1  # 1 while not fallen, 0 on the fall
    sigma_lin_vel: float = 0.25  # (m/s)²
    sigma_yaw_rate: float = 0.25  # (rad/s)²

    def weights(self) -> dict[str, float]:
        """Return term name -> weight, in the order of ``info["reward_terms"]``."""
        return {name: getattr(self, name) for name in REWARD_TERMS}

    def total(self, terms: dict[str, float]) -> float:
        """Return Σ weight · term, summed in the order of :data:`REWARD_TERMS` (from 0)."""
        total = 0
        total += self.lin_vel_tracking * terms["lin_vel_tracking"]
        total += self.yaw_rate_tracking * terms["yaw_rate_tracking"]
        total += self.torque * terms["torque"]
        total += self.action_rate * terms["action_rate"]
        total += self.alive * terms["alive"]
        return float(total)


def env_reward_terms(
    cfg: RewardConfig,
    base_vel_h: Sequence[float],
    command: Sequence[float],
    torque_sq: float,
    action: np.ndarray,
    prev_action: np.ndarray,
    alive: bool,
) -> dict[str, float]:
    """Return the env's unweighted terms, name -> value in the order of :data:`REWARD_TERMS`.

    ``torque_sq``: Σ τ² of the motor torques (:func:`torque_squared`; the env's readout has it).
    """
    return {
        "lin_vel_tracking": lin_vel_tracking(base_vel_h, command, cfg.sigma_lin_vel),
        "yaw_rate_tracking": yaw_rate_tracking(base_vel_h, command, cfg.sigma_yaw_rate),
        "torque": torque_sq,
        "action_rate": action_rate(action, prev_action),
        "alive": 1.0 if alive else 0.0,
    }


# --- the residual policy's reward --------------------------------------------------------------
RESIDUAL_REWARD_TERMS = ("lin_vel_tracking", "yaw_rate_tracking", "alive", "attitude", "residual", "torque")

# The names these fields had before the two rewards shared theirs (still accepted as keywords).
_OLD_RESIDUAL_FIELDS = {"survival": "alive", "effort": "torque", "sigma_linvel": "sigma_lin_vel"}


@dataclass(frozen=True)
class ResidualRewardConfig:
    """Weights and shapes of the residual policy's reward terms.

    Old keywords still work: ``survival`` (now ``alive``), ``effort`` (``torque``),
    ``sigma_linvel`` (``sigma_lin_vel``), and ``tracking=w``, which sets
    ``lin_vel_tracking=w`` and ``yaw_rate_tracking=w/2`` (the old tracking term was
    lin + ½ yaw).
    """

    lin_vel_tracking: float = 1.0
    yaw_rate_tracking: float = 0.5
    alive: float = 0.5
    attitude: float = -2.0
    residual: float = -0.2
    torque: float = -1e-3
    sigma_lin_vel: float = 0.04  # (m/s)²
    sigma_yaw_rate: float = 0.1  # (rad/s)²
    fall_penalty: float = -20.0  # the alive term on a failing step
    tracking: InitVar[float | None] = None
    survival: InitVar[float | None] = None
    effort: InitVar[float | None] = None
    sigma_linvel: InitVar[float | None] = None

    def __post_init__(self, tracking, survival, effort, sigma_linvel) -> None:
        if tracking is not None:
            object.__setattr__(self, "lin_vel_tracking", tracking)
            object.__setattr__(self, "yaw_rate_tracking", 0.5 * tracking)
        for old, value in (("survival", survival), ("effort", effort), ("sigma_linvel", sigma_linvel)):
            if value is not None:
                object.__setattr__(self, _OLD_RESIDUAL_FIELDS[old], value)

    def weights(self) -> dict[str, float]:
        """Return term name -> weight, in the order of ``info["agent_reward_terms"]``."""
        return {name: getattr(self, name) for name in RESIDUAL_REWARD_TERMS}


# Named residual weightings (``solo-gym train --reward NAME``). "robust": a fall costs 2.5x more
# (-50, i.e. -25 after the alive weight, about 15 steps of full tracking reward) and the
# residual's penalty is halved, so recovering from a push by a larger foothold change pays.
RESIDUAL_REWARDS: dict[str, ResidualRewardConfig] = {
    "default": ResidualRewardConfig(),
    "robust": ResidualRewardConfig(residual=-0.1, fall_penalty=-50.0),
}


def residual_reward_config(name: str) -> ResidualRewardConfig:
    """Return the named weighting of :data:`RESIDUAL_REWARDS` (ValueError naming the valid ones)."""
    if name not in RESIDUAL_REWARDS:
        raise ValueError(f"unknown reward {name!r}; valid: {', '.join(RESIDUAL_REWARDS)}")
    return RESIDUAL_REWARDS[name]


class ResidualReward:
    """Callable ``(env, action, info, terminated) -> (reward, terms)`` for :class:`agents.envs.RandomisedEnv`.

    The tracking terms use the true base velocity (the critic may see the truth; the actor
    never does). On a failing step (a fall, a diverged simulation or a controller error) the
    tracking, attitude and torque terms are 0 and ``alive`` is ``fall_penalty``.
    """

    def __init__(self, config: ResidualRewardConfig = ResidualRewardConfig()) -> None:
        self.config = config

    def reset(self, env) -> None:
        """Start an episode (no state kept today)."""

    def __call__(self, env, action: np.ndarray, info: dict, terminated: bool) -> tuple[float, dict[str, float]]:
        cfg = self.config
        physics = env.unwrapped.physics
        velocity, command = info["base_velocity"], info["command"]
        failed = terminated and info.get("termination") not in (None, "time_limit")
        terms = {
            "lin_vel_tracking": 0.0 if failed else lin_vel_tracking(velocity, command, cfg.sigma_lin_vel),
            "yaw_rate_tracking": 0.0 if failed else yaw_rate_tracking(velocity, command, cfg.sigma_yaw_rate),
            "alive": cfg.fall_penalty if failed else 1.0,
            "attitude": 0.0 if failed else attitude_squared(physics.xmat_base_view),
            "residual": residual_squared(action),
            "torque": 0.0 if failed else torque_squared(np.asarray(physics.actuator_force_view, dtype=float)),
        }
        reward = sum(getattr(cfg, name) * value for name, value in terms.items())
        return float(reward), terms

    def weights(self) -> dict:
        """Return the configuration as a dict (for the run's config file)."""
        return asdict(self.config)
