"""SB3 on the batched native env: :class:`RandomisedVecEnv`, PPO's randomised episodes in one native call per step.

``solo-gym train --envs N --threads T`` trains on it (``agents.ppo.training_vec_env``); it
needs the native build and stable-baselines3 (the ``rl`` extra).
"""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.vec_env import VecEnv

from agents.envs import (
    RandomisationConfig,
    _build_key,
    _episode_reset_options,
    _world_options,
    footstep_spaces,
    sample_episode,
)


class BatchVecEnv(VecEnv):
    """SB3's per-env attribute calls on a vector env whose envs are one batch: they answer for the
    batch, once per index asked (no sub-env objects to reach into)."""

    def get_attr(self, attr_name: str, indices=None) -> list:
        return [getattr(self, attr_name) for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value, indices=None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *args, indices=None, **kwargs) -> list:
        return [getattr(self, method_name)(*args, **kwargs) for _ in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._indices(indices)]

    def _indices(self, indices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        return [indices] if isinstance(indices, int) else list(indices)


class RandomisedVecEnv(BatchVecEnv):
    """:class:`RandomisedEnv` ``n_envs`` times over one ``solo_gym.vector.NativeVectorEnv``, as an SB3 ``VecEnv``.

    Env ``i`` draws its episodes as ``RandomisedEnv(variant, seeds[i], ...)`` does (reseeded by
    SB3's ``seed()`` the same way), and gives the same observations, rewards, episode ends and
    infos: ``DummyVecEnv([RandomisedEnv])`` for one env, the same numbers. All envs step in one
    native call per vector step on ``threads`` C++ threads; SB3's semantics: an ended episode
    restarts in the same step, its last observation in ``infos[i]["terminal_observation"]``. A
    new world (friction, payload, noise, ground) is taken at the reset (in place on the same
    kind of ground); other limits, compensation or foothold map rebuild that env.
    """

    def __init__(
        self,
        variant: str,
        seeds: list[int],
        config: RandomisationConfig = RandomisationConfig(),  # noqa: B008  (frozen, as RandomisedEnv)
        reward_factory=None,
        base_policy=None,
        threads: int | None = None,
    ) -> None:
        from solo_gym import native
        from solo_gym.footstep_obs import FOOTSTEP_OBS_DIM

        if not native.AVAILABLE:
            raise ImportError(
                f"--envs needs the native backend, which is not built ({native.IMPORT_ERROR}): build it with "
                "`pip install -e .`, or train on processes (--workers)"
            )
        if base_policy is not None:
            base_policy.check_env(variant, FOOTSTEP_OBS_DIM)
        self.variant = variant
        self.config = config
        self.base_policy = base_policy
        self.render_mode = None
        self.rewards = [None if reward_factory is None else reward_factory() for _ in seeds]
        self._rngs = [np.random.default_rng(seed) for seed in seeds]
        self._threads = threads
        self._vec = None  # built at the first reset, from the first episodes' worlds
        self._keys: list[tuple | None] = [None] * len(seeds)
        self._last_obs = np.zeros((len(seeds), FOOTSTEP_OBS_DIM))
        observation_space, action_space = footstep_spaces()
        self._base_actions = np.zeros((len(seeds), *action_space.shape))  # the base policy's for _last_obs
        self._actions = None
        super().__init__(len(seeds), observation_space, action_space)

    def set_seeds(self, seeds: list[int | None]) -> None:
        """Reseed the envs' generators at the next reset, env i with ``seeds[i]`` (``seed()``, one seed per env)."""
        if len(seeds) != self.num_envs:
            raise ValueError(f"seeds: expected {self.num_envs} (one per env), got {len(seeds)}")
        self._seeds = list(seeds)

    # ------------------------------------------------------------------ episodes
    def _restart(self, i: int, episode=None) -> tuple[np.ndarray, dict]:
        """Start env i's next episode (drawn here unless given); its env rebuilt for other limits or foothold map."""
        if episode is None:
            episode = sample_episode(self._rngs[i], self.config)
        key = _build_key(episode)
        rebuild = None
        if key != self._keys[i]:
            rebuild = _world_options(episode)
            self._keys[i] = key
        obs, info = self._vec.reset_at(
            i, seed=episode.spec.seed, options=_episode_reset_options(episode), env_kwargs=rebuild
        )
        if self.rewards[i] is not None:
            self.rewards[i].reset(self._vec.envs[i])
        info["episode_spec"] = episode.spec.to_json()
        self._observe(i, obs)
        return obs, info

    def _observe(self, i: int, obs: np.ndarray) -> None:
        """Take env i's observation, and the base policy's residuals for it (its next step's, computed
        now: while the pool runs the other envs' steps, not before the next vector step)."""
        self._last_obs[i] = obs
        if self.base_policy is not None:
            self._base_actions[i] = self.base_policy(self._last_obs[i])

    def _build(self, episodes: list) -> None:
        """Build the envs for the first episodes (their grounds and limits)."""
        from solo_gym.vector import NativeVectorEnv

        self._keys = [_build_key(e) for e in episodes]
        self._vec = NativeVectorEnv(
            self.num_envs,
            threads=self._threads,
            env_kwargs=[_world_options(e) for e in episodes],
            autoreset_mode="disabled",
            controller=self.variant,
            observation="footstep",
            lean_info=True,
        )

    # ------------------------------------------------------------------ SB3's VecEnv
    def reset(self):
        for i, seed in enumerate(self._seeds):
            if seed is not None:
                self._rngs[i] = np.random.default_rng(seed)
        episodes = [sample_episode(rng, self.config) for rng in self._rngs]
        if self._vec is None:
            self._build(episodes)
        infos = [self._restart(i, episode)[1] for i, episode in enumerate(episodes)]
        self.reset_infos = infos
        self._reset_seeds()
        self._reset_options()
        return self._last_obs.copy()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        n = self.num_envs
        actions = np.clip(np.asarray(self._actions, dtype=float).reshape(n, -1), -1.0, 1.0)
        applied = actions
        if self.base_policy is not None:  # applied_action's, row by row: clip(base(obs) + action)
            applied = np.clip(self._base_actions + actions, -1.0, 1.0)
        rewards = np.zeros(n, dtype=np.float32)
        dones = np.zeros(n, dtype=bool)
        infos: list[dict | None] = [None] * n

        def close(i: int, obs, _, terminated: bool, truncated: bool, info: dict) -> None:
            # Env i's step is done while the pool runs the others': its reward, and a new episode
            # (its settle overlapping their ticks) when this one ended.
            if self.rewards[i] is not None:
                reward, info["agent_reward_terms"] = self.rewards[i](self._vec.envs[i], actions[i], info, terminated)
                rewards[i] = reward
            dones[i] = terminated or truncated
            info["TimeLimit.truncated"] = truncated and not terminated
            if dones[i]:
                info["terminal_observation"] = obs
                _, self.reset_infos[i] = self._restart(i)
            else:
                self._observe(i, obs)
            infos[i] = info

        self._vec.step_each(applied, close)
        return self._last_obs.copy(), rewards, dones, infos

    def close(self) -> None:
        if self._vec is not None:
            self._vec.close()
