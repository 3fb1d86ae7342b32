"""Learning on top of the control stack: footstep policies by imitation and residual PPO (extra ``rl``).

Loading and running a trained policy needs only numpy (:func:`load_policy`, from
:mod:`solo_gym.policy`, where the simulation side uses it without this package); training
(``solo-gym imitate``, ``solo-gym train``) needs torch and stable-baselines3
(``pip install 'solo-gym[rl]'``).
"""

from agents.policy import RL_INSTALL_HINT, Policy, load_policy, require_rl

__all__ = ["RL_INSTALL_HINT", "Policy", "load_policy", "require_rl"]
