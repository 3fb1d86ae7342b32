"""The residual-policy reward, named for training: :mod:`solo_gym.rewards` holds its terms.

``REWARDS`` are the named weightings of ``solo-gym train --reward NAME``; each term is logged
(``info["agent_reward_terms"]``, tags ``reward_terms/<name>``) under the names of
:data:`REWARD_TERMS`, the same names as the env's own reward terms.
"""

from __future__ import annotations

from solo_gym.rewards import RESIDUAL_REWARD_TERMS as REWARD_TERMS
from solo_gym.rewards import RESIDUAL_REWARDS as REWARDS
from solo_gym.rewards import ResidualReward, ResidualRewardConfig
from solo_gym.rewards import residual_reward_config as reward_config

__all__ = ["REWARDS", "REWARD_TERMS", "ResidualReward", "ResidualRewardConfig", "reward_config"]
