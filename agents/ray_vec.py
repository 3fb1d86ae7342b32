"""PPO's rollouts on Ray: :class:`RayVecEnv`, an SB3 ``VecEnv`` over actors each holding a batched native env.

``solo-gym train --backend ray [--address ADDR] --workers W --envs N``: W actors (one CPU each),
actor ``w`` holding an :class:`agents.native_vec.RandomisedVecEnv` of N envs; env ``k`` of the
whole batch is seeded as env ``k`` of ``--envs W*N`` on one machine (and as worker ``k``), so
the same seed and layout give the same data and the same first update as the local path. The
learner (SB3's PPO, its callbacks, logs, checkpoints and policy file) stays on the driver. A
local Ray instance listens on 127.0.0.1 only (:class:`solo_gym.executors.RayExecutor`).

An actor that dies is replaced: its envs' episodes end there (``TimeLimit.truncated``, so PPO
bootstraps them as cut short), the new actor's envs start new episodes (seeds offset by the
replacements so far), and the rollout goes on.
"""

from __future__ import annotations

import logging

import numpy as np

from agents.native_vec import BatchVecEnv

logger = logging.getLogger(__name__)

RESEED_STRIDE = 7_919  # seed offset of a replaced actor's envs, per replacement


class _Rollout:
    """The actor: one batched env (built by ``agents.ppo.batched_env(config, seeds)``)."""

    def __init__(self, config, seeds: list[int]) -> None:
        import torch

        from agents.ppo import batched_env

        torch.set_num_threads(1)
        self.venv = batched_env(config, seeds)

    def reset(self, seeds: list[int] | None) -> np.ndarray:
        if seeds is not None:
            self.venv.set_seeds(seeds)
        return self.venv.reset()

    def step(self, actions: np.ndarray):
        self.venv.step_async(actions)
        return self.venv.step_wait()

    def reset_infos(self) -> list[dict]:
        return self.venv.reset_infos

    def close(self) -> None:
        self.venv.close()


class RayVecEnv(BatchVecEnv):
    """``workers`` Ray actors of ``envs_per_worker`` envs each, stepped together (see the module docstring)."""

    def __init__(self, config, workers: int, envs_per_worker: int, address: str | None = None) -> None:
        from solo_gym.executors import RayExecutor

        executor = RayExecutor(workers, address)
        self._started = executor.connect()
        self._ray = ray = executor.ray
        self._config = config
        self._per = int(envs_per_worker)
        self._actor_class = ray.remote(num_cpus=1, max_restarts=0)(_Rollout)
        self._replaced = 0
        self._actors = [self._new_actor(w) for w in range(workers)]
        self._futures = None
        self._last_obs = None
        from agents.envs import footstep_spaces

        spaces = footstep_spaces()
        self.render_mode = None
        super().__init__(workers * self._per, *spaces)

    def _seeds_of(self, w: int, offset: int = 0) -> list[int]:
        return [self._config.seed + 1000 * k + offset for k in range(w * self._per, (w + 1) * self._per)]

    def _new_actor(self, w: int, offset: int = 0):
        return self._actor_class.remote(self._config, self._seeds_of(w, offset))

    def _slice(self, w: int) -> slice:
        return slice(w * self._per, (w + 1) * self._per)

    # ------------------------------------------------------------------ SB3's VecEnv
    def reset(self):
        ray = self._ray
        seeds = self._seeds
        refs = [
            actor.reset.remote(None if seeds[self._slice(w)][0] is None else seeds[self._slice(w)])
            for w, actor in enumerate(self._actors)
        ]
        self._last_obs = np.concatenate(ray.get(refs))
        self.reset_infos = [info for infos in ray.get([a.reset_infos.remote() for a in self._actors]) for info in infos]
        self._reset_seeds()
        self._reset_options()
        return self._last_obs.copy()

    def step_async(self, actions: np.ndarray) -> None:
        actions = np.asarray(actions)
        self._futures = [actor.step.remote(actions[self._slice(w)]) for w, actor in enumerate(self._actors)]

    def step_wait(self):
        ray = self._ray
        obs, rewards, dones, infos = [], [], [], []
        for w, ref in enumerate(self._futures):
            try:
                o, r, d, i = ray.get(ref)
            except ray.exceptions.RayActorError as err:
                o, r, d, i = self._replace(w, err)
            obs.append(o)
            rewards.append(r)
            dones.append(d)
            infos.extend(i)
        self._futures = None
        self._last_obs = np.concatenate(obs)
        return self._last_obs.copy(), np.concatenate(rewards), np.concatenate(dones), infos

    def _replace(self, w: int, err: Exception):
        """Start a new actor in slot ``w``; its envs' episodes end in this step as cut short."""
        self._replaced += 1
        why = str(err).splitlines()[0] if str(err) else type(err).__name__
        logger.warning("rollout actor %d died (%s); replaced, its %d episodes cut short", w, why, self._per)
        self._actors[w] = self._new_actor(w, RESEED_STRIDE * self._replaced)
        first = self._ray.get(self._actors[w].reset.remote(None))
        last = self._last_obs[self._slice(w)]
        infos = [{"terminal_observation": last[k].copy(), "TimeLimit.truncated": True} for k in range(self._per)]
        return first, np.zeros(self._per, dtype=np.float32), np.ones(self._per, dtype=bool), infos

    @property
    def replaced(self) -> int:
        """Actors replaced so far."""
        return self._replaced

    def kill_actor(self, w: int) -> None:
        """Kill actor ``w`` (a check of the replacement; the next step replaces it)."""
        self._ray.kill(self._actors[w], no_restart=True)

    def close(self) -> None:
        ray = self._ray
        for actor in self._actors:
            try:
                ray.get(actor.close.remote())
            except ray.exceptions.RayError:
                pass
            ray.kill(actor)
        if self._started:
            ray.shutdown()
