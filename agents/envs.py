"""Randomised training episodes and the one function that builds an env from an episode spec.

A training episode is a :class:`solo_gym.episodes.EpisodeSpec` (seed, friction, unmodelled
payload, pushes at gait phases, sensor noise) plus its own velocity profile (knots up to the
policy's speed target) and the stack's command limits, all drawn from one seeded
``np.random.Generator``: a training run is reproducible from its seed. Episode seeds are drawn
at or above :data:`TRAINING_SEED_MIN`, so the evaluation seeds below it are never trained on.

:func:`make_spec_env` is the only place that turns a spec into an env; :class:`SpecEnv` applies
its pushes and payload inside ``step``/``reset`` (as :func:`solo_gym.rollout.run_episode`
does) and :class:`RandomisedEnv` draws a new episode at every reset (for PPO).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from controllers.config import StackConfig
from solo_gym.commands import Command, KnotCommand, make_command
from solo_gym.episodes import (
    GAIT,
    GAIT_PHASES,
    ROWS_PER_PHASE,
    STEP_DT,
    EpisodeSpec,
    ExtraMass,
    Push,
    SensorNoise,
    episode_command,
)

TRAINING_SEED_MIN = 1_000_000  # training episode seeds are >= this; evaluation uses seeds below it
SPEED_TARGET = 1.2  # metres/second, the forward speed a policy is trained up to
FRICTIONS = (0.5, 0.7, 1.0)  # floor friction values drawn (a few, so envs are reused)


@dataclass(frozen=True)
class RandomisationConfig:
    """Ranges of the randomised training episodes (probabilities per episode)."""

    duration: tuple[float, float] = (3.0, 6.0)  # seconds
    speed_target: float = SPEED_TARGET  # largest forward command, m/s
    p_fast: float = 0.2  # chance of a forward ramp to [0.8, speed_target] m/s
    vx: tuple[float, float] = (-0.3, 0.8)  # m/s, other episodes
    vy_max: float = 0.3  # m/s
    wz_max: float = 0.8  # rad/s
    p_payload: float = 0.5
    payload_mass: tuple[float, float] = (0.05, 0.3)  # kg, at most 0.1 m / 0.05 m from the base centre
    p_push: float = 0.6
    push_force: tuple[float, float] = (10.0, 40.0)  # newtons, 0.1 s, any horizontal direction
    p_second_push: float = 0.3
    p_noise: float = 0.5
    # Fast episodes (forward ramp to top speed): ramp length, and a hold at the top speed that
    # lengthens the episode (None: the episode keeps its drawn duration, as the imitation data).
    fast_ramp: tuple[float, float] = (1.5, 2.5)  # seconds
    fast_hold: tuple[float, float] | None = None  # seconds at the top speed
    # Forward walks (vy = wz = 0): ramps of forward_ramp s between held speeds in [0, forward_max]
    # m/s, each held forward_hold s — the shape of the paper's straight run, at other speeds.
    p_forward: float = 0.0
    forward_max: float = 1.0  # m/s
    forward_ramp: tuple[float, float] = (1.0, 3.5)  # seconds
    forward_hold: tuple[float, float] = (1.0, 2.5)  # seconds


# Named training distributions (``solo-gym train --randomisation NAME``). "default" is the
# imitation data's; "robust" aims PPO at push recovery and top speed: most episodes pushed, harder and
# more often (up to 45 N, the push grid's 20–35 N inside), and a third of the episodes ramping
# slowly to 0.8–1.3 m/s and holding it 2–4 s (the 1.2 m/s hold inside the range).
# "forward-mix" (DAgger rounds of imitation): half the episodes are forward walks, ramping
# between speeds and holding them, the rest as "default" but 4–9 s long.
RANDOMISATIONS: dict[str, RandomisationConfig] = {
    "default": RandomisationConfig(),
    "robust": RandomisationConfig(
        speed_target=1.3,
        p_fast=0.3,
        fast_ramp=(2.0, 5.0),
        fast_hold=(2.0, 4.0),
        p_push=0.85,
        push_force=(15.0, 45.0),
        p_second_push=0.4,
    ),
    "forward-mix": RandomisationConfig(duration=(4.0, 9.0), p_forward=0.5),
}


def randomisation(name: str) -> RandomisationConfig:
    """Return the named training distribution of :data:`RANDOMISATIONS` (ValueError naming the valid ones)."""
    if name not in RANDOMISATIONS:
        raise ValueError(f"unknown randomisation {name!r}; valid: {', '.join(RANDOMISATIONS)}")
    return RANDOMISATIONS[name]


@dataclass(frozen=True)
class TrainingEpisode:
    """An episode spec, its velocity profile and the command limits of the stack."""

    spec: EpisodeSpec
    command: KnotCommand | None = None  # None: the spec's named command
    command_limits: tuple[float, float, float] = (SPEED_TARGET, 0.5, 1.2)


def _command(rng: np.random.Generator, cfg: RandomisationConfig, duration: float) -> KnotCommand:
    """Return at rest 0.5 s, then held velocities joined by smooth ramps (fast: one ramp to top speed).

    A fast episode with ``cfg.fast_hold`` lasts at least its ramp plus the drawn hold (the
    command's ``duration`` is then longer than the one given).
    """
    times, values = [0.0, 0.5], [np.zeros(3), np.zeros(3)]
    t = 0.5
    if cfg.p_forward > 0 and rng.uniform() < cfg.p_forward:  # no draw at all otherwise: streams unchanged
        while t < duration:
            t += rng.uniform(*cfg.forward_ramp)
            target = np.array([rng.uniform(0.0, cfg.forward_max), 0.0, 0.0])
            times.append(t)
            values.append(target)
            t += rng.uniform(*cfg.forward_hold)
            times.append(t)
            values.append(target)
        return KnotCommand(name="random", times=np.array(times), values=np.array(values), duration=duration)
    if rng.uniform() < cfg.p_fast:
        ramp = rng.uniform(*cfg.fast_ramp)
        target = np.array([rng.uniform(0.8, cfg.speed_target), 0.0, 0.0])
        times.append(t + ramp)
        values.append(target)
        if cfg.fast_hold is not None:
            duration = max(duration, round(float(t + ramp + rng.uniform(*cfg.fast_hold)), 2))
        return KnotCommand(name="random", times=np.array(times), values=np.array(values), duration=duration)
    while t < duration:
        t += rng.uniform(0.5, 1.5)
        target = np.array(
            [rng.uniform(*cfg.vx), rng.uniform(-cfg.vy_max, cfg.vy_max), rng.uniform(-cfg.wz_max, cfg.wz_max)]
        )
        times.append(t)
        values.append(target)
        t += rng.uniform(1.0, 2.5)
        times.append(t)
        values.append(target)
    return KnotCommand(name="random", times=np.array(times), values=np.array(values), duration=duration)


def _push(rng: np.random.Generator, cfg: RandomisationConfig, duration: float) -> Push | None:
    first, last = 2, int((duration - 0.8) / GAIT.period)  # whole gait cycles, at least 0.8 s to recover
    if last < first:
        return None
    return Push(
        force=float(rng.uniform(*cfg.push_force)),
        direction=float(rng.uniform(0.0, 360.0)),
        duration=0.1,
        phase=int(rng.integers(GAIT_PHASES)),
        cycle=int(rng.integers(first, last + 1)),
    )


def sample_episode(rng: np.random.Generator, cfg: RandomisationConfig = RandomisationConfig()) -> TrainingEpisode:
    """Draw one randomised training episode from ``rng``."""
    duration = round(float(rng.uniform(*cfg.duration)), 2)
    seed = int(rng.integers(TRAINING_SEED_MIN, 2**31 - 1))
    command = _command(rng, cfg, duration)
    duration = command.duration  # a fast episode may hold its top speed longer
    masses: tuple[ExtraMass, ...] = ()
    if rng.uniform() < cfg.p_payload:
        position = (rng.uniform(-0.1, 0.1), rng.uniform(-0.05, 0.05), 0.02)
        masses = (ExtraMass(float(rng.uniform(*cfg.payload_mass)), position),)
    pushes = []
    if rng.uniform() < cfg.p_push:
        for _ in range(2 if rng.uniform() < cfg.p_second_push else 1):
            push = _push(rng, cfg, duration)
            if push is not None and all(p.start_step != push.start_step for p in pushes):
                pushes.append(push)
    noise = SensorNoise()
    if rng.uniform() < cfg.p_noise:
        scale = rng.uniform(0.5, 1.5)
        noise = SensorNoise(
            imu_orientation=0.002 * scale,
            gyro=0.01 * scale,
            accelerometer=0.05 * scale,
            encoder_pos=0.001 * scale,
            encoder_vel=0.05 * scale,
            seed=int(rng.integers(2**31 - 1)),
        )
    spec = EpisodeSpec(
        seed=seed,
        command="random",  # the profile is the episode's own knots (TrainingEpisode.command)
        duration=duration,
        friction=float(FRICTIONS[int(rng.integers(len(FRICTIONS)))]),
        masses=masses,
        pushes=tuple(sorted(pushes, key=lambda p: p.start_step)),
        noise=noise,
    )
    limits = (max(1.0, cfg.speed_target), 0.5, 1.2)
    return TrainingEpisode(spec, command, limits)


def _episode_command(episode: TrainingEpisode) -> Command:
    """Return the episode's velocity profile, lasting the spec's duration (the episode ends with it)."""
    spec = episode.spec
    command = episode_command(spec) if episode.command is None else episode.command
    # Named profiles with the spec's duration; "random" drawn from the spec's seed.
    rng = np.random.default_rng(spec.seed) if isinstance(command, str) else None
    return make_command(command, rng=rng, duration=spec.duration)


def _build_key(episode: TrainingEpisode) -> tuple:
    """What an env is built with (not changeable at reset): limits, compensation, the foothold map and its error.

    Friction, payload, sensor noise and the ground change at a reset (``Solo12Env.reset``'s world
    options: in place on the same kind of ground, no model compile; the episode of an env built
    with them).
    """
    spec = episode.spec
    return (tuple(episode.command_limits), spec.compensation, spec.foothold_map, spec.map_error)


def _training_episode(episode: TrainingEpisode | EpisodeSpec) -> TrainingEpisode:
    """Return ``episode``, a spec as :func:`solo_gym.rollout.run_episode` plays it (the stack's command limits)."""
    if isinstance(episode, EpisodeSpec):
        return TrainingEpisode(episode, None, StackConfig().command_limits)
    return episode


class SpecEnv(gym.Wrapper):
    """Plays episode specs that share limits, compensation and foothold map (:func:`_build_key`): the rest per reset.

    ``reset(options={"episode": TrainingEpisode | EpisodeSpec})`` switches the episode; the reset
    seed is the spec's. Command limits, compensation and the foothold map are the env's own
    options, fixed when it was built (:func:`make_spec_env`); command (lasting the spec's
    duration), pushes, friction, payload, sensor noise and the ground go to the env's reset options.
    """

    def __init__(self, env: gym.Env, episode: TrainingEpisode) -> None:
        super().__init__(env)
        self.episode = episode

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        options = dict(options or {})
        episode = options.pop("episode", self.episode)
        episode = _training_episode(episode)
        if _build_key(episode) != _build_key(self.episode):
            raise ValueError(
                f"this env was built for the limits, compensation and map {_build_key(self.episode)}, "
                f"the episode needs {_build_key(episode)}"
            )
        self.episode = episode
        options.update(_episode_reset_options(episode))
        return self.env.reset(seed=episode.spec.seed if seed is None else seed, options=options)


def make_spec_env(
    episode: TrainingEpisode | EpisodeSpec, variant: str, observation: str = "footstep", **env_kwargs: Any
) -> SpecEnv:
    """Return the training env of ``episode`` for the MPC ``variant`` (reset per episode to its spec).

    The world comes from :func:`solo_gym.rollout.env_options` (the same as ``run_episode``'s), the
    command limits from the episode; :class:`SpecEnv` switches command and pushes at each reset.
    """
    from solo_gym import ENV_ID  # registers the env

    episode = _training_episode(episode)
    options = _world_options(episode)
    options.update(env_kwargs)
    env = gym.make(ENV_ID, controller=variant, observation=observation, disable_env_checker=True, **options)
    return SpecEnv(env, episode)


def _world_options(episode: TrainingEpisode) -> dict[str, Any]:
    """Return the env options of the episode's world (ground, friction, limits, payload, noise, map...) and its command.

    No ``episode_duration``: the command lasts the spec's duration, so an env reset with another
    episode's command ends at that episode's duration (an env's ``episode_duration`` would
    override every command's, holding each episode to the first one's).
    """
    from solo_gym.rollout import env_options

    options = env_options(episode.spec)
    del options["episode_duration"]
    options.update(command=_episode_command(episode), command_limits=tuple(episode.command_limits))
    return options


def _episode_reset_options(episode: TrainingEpisode) -> dict[str, Any]:
    """Return the reset options of an episode in an env of its ground (what :class:`SpecEnv` hands on)."""
    spec = episode.spec
    return {
        "command": _episode_command(episode),
        "pushes": tuple(push.base_push() for push in spec.pushes),
        "friction": spec.friction,
        "extra_masses": spec.masses,
        "sensor_noise": spec.noise,
        "terrain_height": spec.terrain.height,
        "terrain_seed": spec.terrain.seed,
        "terrain_friction_spread": spec.terrain.friction_spread,
        "field": spec.terrain.layout(),
    }


def footstep_spaces() -> tuple[gym.spaces.Box, gym.spaces.Box]:
    """Return the observation and action spaces of a footstep-residual training env."""
    from solo_gym.footstep_obs import FOOTSTEP_OBS_DIM

    observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(FOOTSTEP_OBS_DIM,), dtype=np.float64)
    return observation_space, gym.spaces.Box(-1.0, 1.0, shape=(8,), dtype=np.float32)


def applied_action(base_policy, obs: np.ndarray, action: np.ndarray) -> np.ndarray:
    """Return the residual the stack gets for a clipped ``action``: itself, or with a base policy
    ``clip(base(obs) + action)`` (the action corrects the base's residuals)."""
    if base_policy is None:
        return action
    return np.clip(base_policy(obs) + action, -1.0, 1.0)


class RandomisedEnv(gym.Env):
    """A new randomised training episode at every reset, drawn from a generator seeded once.

    Envs are built once per :func:`_build_key` (limits, compensation, foothold map) and reused,
    friction, payload, noise and ground changed at a reset (in place: no model compile), with
    ``lean_info`` (the
    reward needs only command, velocity and termination). ``info["episode_spec"]`` at reset
    holds the spec's JSON. With ``base_policy`` (an :class:`agents.Policy`), an action corrects
    that policy's residuals: the stack gets ``clip(base(obs) + clip(action))``, and the reward's
    residual term measures the correction, so zero is the base policy.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        variant: str,
        seed: int = 0,
        config: RandomisationConfig = RandomisationConfig(),
        reward=None,
        base_policy=None,
    ) -> None:
        from solo_gym.footstep_obs import FOOTSTEP_OBS_DIM

        if base_policy is not None:
            base_policy.check_env(variant, FOOTSTEP_OBS_DIM)
        self.variant = variant
        self.config = config
        self.reward = reward
        self.base_policy = base_policy
        self._obs: np.ndarray | None = None
        self._rng = np.random.default_rng(seed)
        self._envs: dict[tuple, SpecEnv] = {}
        self._current: SpecEnv | None = None
        self.observation_space, self.action_space = footstep_spaces()

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        return self._reset_episode(sample_episode(self._rng, self.config))

    def _reset_episode(self, episode: TrainingEpisode):
        key = _build_key(episode)
        env = self._envs.get(key)
        if env is None:  # a new world: build its env, drop the previous one (payloads rarely repeat)
            self.close()
            env = self._envs[key] = make_spec_env(episode, self.variant, lean_info=True)
        self._current = env
        obs, info = env.reset(options={"episode": episode})
        self._obs = obs
        if self.reward is not None:
            self.reward.reset(env)
        info["episode_spec"] = episode.spec.to_json()
        return obs, info

    def step(self, action):
        if self._current is None:
            raise RuntimeError("call reset() before step()")
        action = np.clip(np.asarray(action, dtype=float), -1.0, 1.0)
        obs, reward, terminated, truncated, info = self._current.step(
            applied_action(self.base_policy, self._obs, action)
        )
        self._obs = obs
        if self.reward is not None:
            reward, terms = self.reward(self._current, action, info, terminated)
            info["agent_reward_terms"] = terms
        return obs, float(reward), terminated, truncated, info

    def close(self) -> None:
        for env in self._envs.values():
            env.close()
        self._envs.clear()


def episode_seeds_held_out(seeds) -> None:
    """Raise ValueError if an evaluation seed could be a training one (>= TRAINING_SEED_MIN)."""
    bad = [s for s in seeds if s >= TRAINING_SEED_MIN]
    if bad:
        raise ValueError(f"evaluation seeds must be < {TRAINING_SEED_MIN} (training draws above), got {bad}")


__all__ = [
    "FRICTIONS",
    "ROWS_PER_PHASE",
    "STEP_DT",
    "RANDOMISATIONS",
    "RandomisationConfig",
    "RandomisedEnv",
    "SpecEnv",
    "TrainingEpisode",
    "make_spec_env",
    "randomisation",
    "sample_episode",
]
