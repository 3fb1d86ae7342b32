"""Solo-12 in MuJoCo as a Gymnasium environment, with the paper's MPC stack as an option.

``import solo_gym`` registers ``solo_gym/Solo12-v0`` (see :mod:`solo_gym.env`).
"""

from __future__ import annotations

import gymnasium as gym

from solo_gym import render as _render

# MuJoCo reads MUJOCO_GL when it is first imported: choose a headless backend before that.
_render.configure_gl_backend()

ENV_ID = "solo_gym/Solo12-v0"

if ENV_ID not in gym.registry:
    # No max_episode_steps: the env truncates itself at the command's duration (11 s for the
    # paper scenarios; ``episode_duration=`` sets another), naming it info["termination"] =
    # "time_limit". A user's gym.make(..., max_episode_steps=N) adds Gymnasium's TimeLimit, which
    # only sets ``truncated`` (solo_gym.env.TimeLimitTermination names it too). The vector entry
    # point, gym.make_vec's default mode once registered, is the batched native env
    # (solo_gym.vector.NativeVectorEnv: a controller on the native backend); it takes
    # max_episode_steps itself and names that ending. Other envs: vectorization_mode="sync" or "async".
    gym.register(
        id=ENV_ID,
        entry_point="solo_gym.env:Solo12Env",
        vector_entry_point="solo_gym.vector:NativeVectorEnv",
    )

__all__ = ["ENV_ID", "Solo12Env"]


def __getattr__(name: str):
    # Lazy: `import solo_gym` stays light (no mujoco, no pinocchio) until the env is used.
    if name == "Solo12Env":
        from solo_gym.env import Solo12Env

        return Solo12Env
    raise AttributeError(f"module 'solo_gym' has no attribute {name!r}")
