"""Imitation of the footsteps MPC: labelled states, behaviour cloning, DAgger (``solo-gym imitate``).

A label is the footsteps MPC's next touchdown of each foot minus the heuristic one (paper eq. 11
vs eq. 14), in residual action units (``ControlStack.footstep_decision``, divided by the env's
``footstep_scale``), for the observation the policy had just before that MPC period. Feet
without a reachable optimised touchdown are labelled 0 (the footsteps stack keeps the heuristic
there) and marked invalid; the loss uses the valid ones.

- Round 0 (behaviour cloning): the footsteps stack drives, its own solves are the labels; the
  observation's ``prev_action`` slot holds the previous label (what the learner will have fed back).
- DAgger rounds: the learner drives the base stack (``linear``); a separate footsteps MPC is
  solved on every period's problem (heuristic footholds) and labels the states the learner visits.

The episodes run in worker processes (``--workers``) or on one batched native env (``--envs N
--threads T``: every env's step, the footstep expert's solve included, in one native call); the
same data set, bit for bit.

The policy is an SB3 PPO actor (tanh MLP) fitted by least squares on the action mean, so PPO
can start from it (``solo-gym train --init``).
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import time
import zipfile
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from multiprocessing import get_context
from typing import Any

import numpy as np

from agents.envs import TrainingEpisode, _build_key, make_spec_env, randomisation, sample_episode
from agents.policy import POLICY_FILE, Policy, WarmStart, read_warm_start, require_rl, restore_warm_start, save_policy
from solo_gym.footstep_obs import FOOTSTEP_OBS_DIM, FOOTSTEP_SCALE, footstep_observation

logger = logging.getLogger(__name__)

NET_ARCH = (64, 64)  # hidden units of the actor (and of PPO's critic)
OBS_VAR_FLOOR = 1e-4  # variance floor of the normalisation (constant features stay bounded)
EXPERT = "footsteps"


@dataclass
class Dataset:
    """Labelled states: obs (n, D), labels (n, 8) in action units, valid (n, 8) per action value."""

    obs: np.ndarray
    labels: np.ndarray
    valid: np.ndarray
    episode: np.ndarray  # (n,) episode index within its collection

    @classmethod
    def empty(cls) -> Dataset:
        return cls(np.zeros((0, FOOTSTEP_OBS_DIM)), np.zeros((0, 8)), np.zeros((0, 8), bool), np.zeros(0, int))

    @classmethod
    def concat(cls, parts: list[Dataset]) -> Dataset:
        parts = [p for p in parts if len(p)] or [cls.empty()]
        return cls(*(np.concatenate([getattr(p, f) for p in parts]) for f in ("obs", "labels", "valid", "episode")))

    def __len__(self) -> int:
        return int(self.obs.shape[0])

    def save(self, path: str) -> None:
        """Write the arrays to ``path`` (.npz) atomically: a killed run leaves the old file or none."""
        tmp = f"{path}.tmp{os.getpid()}"
        with open(tmp, "wb") as f:
            np.savez_compressed(f, obs=self.obs, labels=self.labels, valid=self.valid, episode=self.episode)
        os.replace(tmp, path)

    @classmethod
    def load(cls, path: str) -> Dataset:
        """Read a data set saved by :meth:`save`; a file that is not one raises ValueError naming it."""
        try:
            with np.load(path) as data:
                dataset = cls(data["obs"], data["labels"], data["valid"], data["episode"])
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as err:
            raise ValueError(f"{path!r} is not a readable data set of labelled states ({err})") from None
        n = len(dataset)
        if dataset.labels.shape != (n, 8) or dataset.valid.shape != (n, 8) or dataset.episode.shape != (n,):
            raise ValueError(f"{path!r} holds arrays of mismatched shapes, not a data set of labelled states")
        return dataset

    @classmethod
    def load_or_none(cls, path: str) -> Dataset | None:
        """Return the data set at ``path``; None when there is none or it is unreadable (then it is removed
        with a warning naming it, so the caller collects it again)."""
        if not os.path.isfile(path):
            return None
        try:
            return cls.load(path)
        except ValueError as err:
            logger.warning("%s; collecting it again", err)
            os.remove(path)
            return None


def _expert_mpc(stack):
    from controllers.mpc import make_mpc
    from controllers.mpc.base import CentroidalBody

    cfg, robot = stack.config, stack.robot
    body = CentroidalBody(robot.mass, robot.inertia_init, robot.com_offset_init, cfg.planner.shoulders_xy)
    return make_mpc(EXPERT, cfg.mpc, body, stack_backend=stack.backend)


_ENVS: dict[tuple, Any] = {}
# The stack backend of DAgger rounds (None: the env's default). Both backends build the separate
# expert's problem without the learner's residual (tests/test_agents_labels.py and
# tests/test_native_stack.py check it), so the labels are offsets from the heuristic footholds.
DAGGER_BACKEND: str | None = None


def _env_for(episode: TrainingEpisode, variant: str, backend: str | None = None):
    """Return this process's env for the episode (:class:`agents.envs.SpecEnv`), rebuilt for other limits or map.

    Friction, payload, noise and ground change at the env's reset (:func:`agents.envs._build_key`).
    """
    key = (variant, backend, _build_key(episode))
    env = _ENVS.get(key)
    if env is None:
        for old in _ENVS.values():
            old.close()
        _ENVS.clear()
        env = _ENVS[key] = make_spec_env(episode, variant, **({} if backend is None else {"backend": backend}))
    return env


class _EpisodeLabels:
    """The labelled states of one episode as it runs: the action of each step, then its label.

    ``policy`` None: the footsteps stack drives with zero residuals, observed as the policy will
    be (the ``prev_action`` slot holds the previous label); else the policy drives and a separate
    footsteps MPC labels every period. Built right after the env's reset (``obs``, ``info``).
    """

    def __init__(self, env, policy: Policy | None, index: int, obs: np.ndarray, info: dict) -> None:
        self.stack = env.stack
        self.scale = env.footstep_scale
        self.policy = policy
        self.index = index
        self.stack.set_footstep_expert(self.stack.mpc if policy is None else _expert_mpc(self.stack))
        self.rows: tuple[list, list, list] = ([], [], [])
        self.prev = np.zeros(8)
        self._next(obs, info)

    def _next(self, obs: np.ndarray, info: dict) -> None:
        """Set the observation and action of the next step."""
        if self.policy is None:
            self.obs = footstep_observation(self.stack, info["command"], self.prev)
            self.action = np.zeros(8)
        else:
            self.obs = obs
            self.action = self.policy(obs)

    def record(self, obs: np.ndarray, terminated: bool, truncated: bool, info: dict) -> bool:
        """Take a step's outcome (its label, if any); return whether the episode ended."""
        decision = self.stack.expert_decision
        if decision is not None and info.get("termination") in (None, "time_limit"):
            label = np.clip(decision.residual_xy.ravel() / self.scale, -1.0, 1.0)
            for rows, row in zip(self.rows, (self.obs, label, np.repeat(decision.valid, 2)), strict=True):
                rows.append(row)
            self.prev = label
        if terminated or truncated:
            return True
        self._next(obs, info)
        return False

    def finish(self) -> Dataset:
        """Stop the expert; return the episode's labelled states."""
        self.stack.set_footstep_expert(None)
        obs, labels, valid = self.rows
        if not obs:
            return Dataset.empty()
        return Dataset(np.array(obs), np.array(labels), np.array(valid, bool), np.full(len(obs), self.index))


def collect_episode(episode: TrainingEpisode, base: str, policy: Policy | None = None, index: int = 0) -> Dataset:
    """Run one episode and return its labelled states.

    ``policy`` None: the footsteps stack drives (``base`` must be "footsteps"); else the policy
    drives ``base`` and a separate footsteps MPC labels every period.
    """
    _check_base(base, policy)
    env = _env_for(episode, base, None if policy is None else DAGGER_BACKEND)
    obs, info = env.reset(options={"episode": episode})
    labels = _EpisodeLabels(env.unwrapped, policy, index, obs, info)
    while True:
        obs, _, terminated, truncated, info = env.step(labels.action)
        if labels.record(obs, terminated, truncated, info):
            return labels.finish()


def _check_base(base: str, policy: Policy | None) -> None:
    if policy is None and base != EXPERT:
        raise ValueError(f"expert-driven collection runs the {EXPERT!r} stack, got base {base!r}")


def _collect_chunk(args) -> Dataset:
    episodes, base, policy, first, cache = args
    data = None if cache is None else Dataset.load_or_none(cache)
    if data is None:
        data = Dataset.concat([collect_episode(ep, base, policy, first + i) for i, ep in enumerate(episodes)])
        if cache is not None:
            data.save(cache)
    return data


def collect_batched(
    episodes: list[tuple[int, TrainingEpisode]],
    base: str,
    policy: Policy | None,
    envs: int,
    threads: int | None,
    on_episode,
) -> None:
    """Collect the labelled states of ``episodes`` ((index, episode) pairs) on one batched native env.

    ``envs`` envs of a :class:`solo_gym.vector.NativeVectorEnv` step in one native call per step on
    ``threads`` C++ threads (the footstep expert solved inside it), each taking the next episode
    as its own ends; ``on_episode(index, data)`` gets each episode's states as it ends (in the
    order they end). An episode's states are those :func:`collect_episode` collects.
    """
    from collections import deque

    from agents.envs import _build_key, _episode_reset_options, _world_options
    from solo_gym.vector import NativeVectorEnv

    _check_base(base, policy)
    if policy is not None and DAGGER_BACKEND not in (None, "native"):
        raise ValueError(f"the batched collection runs the native backend, not {DAGGER_BACKEND!r}")
    queue = deque(episodes)
    first = [queue.popleft() for _ in range(min(envs, len(queue)))]
    if not first:
        return
    vec = NativeVectorEnv(
        len(first),
        threads=threads,
        env_kwargs=[_world_options(episode) for _, episode in first],
        autoreset_mode="disabled",
        controller=base,
        observation="footstep",
        lean_info=True,
    )
    keys = [_build_key(episode) for _, episode in first]
    running: list[_EpisodeLabels | None] = [None] * len(first)

    def start(i: int, index: int, episode: TrainingEpisode) -> None:
        key = _build_key(episode)
        rebuild = None
        if key != keys[i]:  # other limits or foothold map; friction, payload, noise and ground change at the reset
            rebuild, keys[i] = _world_options(episode), key
        obs, info = vec.reset_at(i, seed=episode.spec.seed, options=_episode_reset_options(episode), env_kwargs=rebuild)
        running[i] = _EpisodeLabels(vec.envs[i], policy, index, obs, info)

    def close(i: int, obs, _, terminated: bool, truncated: bool, info: dict) -> None:
        # Env i's step is done while the pool runs the others': its label, its next action, or
        # (its episode over) the next episode's reset.
        labels = running[i]
        if labels.record(obs, terminated, truncated, info):
            running[i] = None
            on_episode(labels.index, labels.finish())
            if queue:
                start(i, *queue.popleft())

    try:
        for i, (index, episode) in enumerate(first):
            start(i, index, episode)
        actions = np.zeros((len(first), 8))
        while any(labels is not None for labels in running):
            active = np.array([labels is not None for labels in running])
            for i, labels in enumerate(running):
                if labels is not None:
                    actions[i] = labels.action
            vec.step_each(actions, close, active=active)
    finally:
        vec.close()


def collect(
    episodes: list[TrainingEpisode],
    base: str,
    policy: Policy | None = None,
    workers: int = 1,
    chunk: int = 4,
    cache: str | None = None,
    progress: str | None = None,
    envs: int = 0,
    threads: int | None = None,
) -> Dataset:
    """Collect labelled states of ``episodes`` (in order; workers give the same data).

    ``cache``: a path prefix; each chunk of episodes is saved as ``<cache>_part<i>.npz`` and
    reused by a rerun (an interrupted collection loses at most one chunk per worker; an unreadable
    chunk, e.g. torn by a crash, is collected again). ``workers`` processes, at most one per chunk.
    ``envs`` > 0: instead, the episodes run on ``envs`` envs of one batched native env on
    ``threads`` C++ threads (:func:`collect_batched`; the same data), each chunk saved once its
    episodes are done.
    ``progress``: the label of a progress bar over the episodes (None: no bar).
    """
    from tqdm import tqdm

    jobs = [
        (episodes[i : i + chunk], base, policy, i, None if cache is None else f"{cache}_part{i // chunk:04d}.npz")
        for i in range(0, len(episodes), chunk)
    ]
    workers = min(workers, len(jobs))
    parts: list[Dataset] = []
    with tqdm(total=len(episodes), unit="episode", desc=progress, disable=progress is None) as bar:
        if envs > 0:
            parts = _collect_chunks_batched(jobs, envs, threads, bar)
        elif workers <= 1:
            for job in jobs:
                parts.append(_collect_chunk(job))
                bar.update(len(job[0]))
        else:
            with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
                for job, part in zip(jobs, pool.map(_collect_chunk, jobs), strict=True):
                    parts.append(part)
                    bar.update(len(job[0]))
    return Dataset.concat(parts)


def _collect_chunks_batched(jobs: list[tuple], envs: int, threads: int | None, bar) -> list[Dataset]:
    """Return the data of each chunk of ``jobs`` (as :func:`_collect_chunk`'s), the uncached ones
    collected on one batched env, each saved once its episodes are done."""
    parts: list[Dataset | None] = []
    todo: list[tuple[int, TrainingEpisode]] = []
    done: dict[int, list[Dataset | None]] = {}  # chunk -> its episodes' data, in order
    for k, (chunk, _, _, first, cache) in enumerate(jobs):
        data = None if cache is None else Dataset.load_or_none(cache)
        parts.append(data)
        if data is None:
            done[k] = [None] * len(chunk)
            todo += [(first + j, episode) for j, episode in enumerate(chunk)]
        else:
            bar.update(len(chunk))
    if not todo:
        return parts
    size = len(jobs[0][0])  # a chunk's episodes (the last one's may be fewer)

    def on_episode(index: int, data: Dataset) -> None:
        k = index // size
        episodes = done[k]
        episodes[index - jobs[k][3]] = data
        bar.update(1)
        if all(d is not None for d in episodes):
            parts[k] = Dataset.concat(episodes)
            if jobs[k][4] is not None:
                parts[k].save(jobs[k][4])

    _, base, policy, _, _ = jobs[0]
    collect_batched(todo, base, policy, envs, threads, on_episode)
    return parts


# --- fitting ---------------------------------------------------------------------------------
class _SpacesEnv:
    """Just the spaces of the footstep env, to build an SB3 model without simulating."""

    def __init__(self, obs_dim: int) -> None:
        import gymnasium as gym

        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(obs_dim,), dtype=np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(8,), dtype=np.float32)


def new_model(seed: int, obs_dim: int = FOOTSTEP_OBS_DIM, log_std_init: float = -1.6, **ppo_kwargs):
    """Return an untrained SB3 PPO model with the footstep actor/critic architecture (no env attached)."""
    import gymnasium as gym

    _, sb3 = require_rl()
    from stable_baselines3.common.env_util import make_vec_env

    spaces = _SpacesEnv(obs_dim)

    class _Dummy(gym.Env):
        observation_space = spaces.observation_space
        action_space = spaces.action_space

        def reset(self, *, seed=None, options=None):
            return np.zeros(obs_dim), {}

        def step(self, action):
            return np.zeros(obs_dim), 0.0, True, False, {}

    policy_kwargs = {"net_arch": {"pi": list(NET_ARCH), "vf": list(NET_ARCH)}, "log_std_init": log_std_init}
    return sb3.PPO(
        "MlpPolicy", make_vec_env(_Dummy, 1), seed=seed, policy_kwargs=policy_kwargs, device="cpu", **ppo_kwargs
    )


def normalisation(obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return the observation mean and (floored) variance of a data set."""
    return obs.mean(axis=0), np.maximum(obs.var(axis=0), OBS_VAR_FLOOR)


def fit_actor(
    model,
    data: Dataset,
    obs_mean: np.ndarray,
    obs_var: np.ndarray,
    epochs: int = 60,
    batch: int = 256,
    lr: float = 1e-3,
    seed: int = 0,
) -> list[float]:
    """Fit the actor mean of ``model`` to the valid labels by least squares (Adam); return the epoch losses."""
    torch, _ = require_rl()
    if len(data) == 0:
        raise ValueError("no labelled states to fit")
    torch.set_num_threads(1)  # a small MLP: more threads only contend on a shared machine
    torch.manual_seed(seed)
    generator = np.random.default_rng(seed)
    policy = model.policy
    x = np.clip((data.obs - obs_mean) / np.sqrt(obs_var + 1e-8), -10.0, 10.0)
    xs = torch.as_tensor(x, dtype=torch.float32)
    ys = torch.as_tensor(data.labels, dtype=torch.float32)
    ms = torch.as_tensor(data.valid, dtype=torch.float32)
    params = [*policy.mlp_extractor.policy_net.parameters(), *policy.action_net.parameters()]
    optimiser = torch.optim.Adam(params, lr=lr)
    losses = []
    n = len(data)
    for _ in range(epochs):
        order = generator.permutation(n)
        total = 0.0
        for start in range(0, n, batch):
            idx = torch.as_tensor(order[start : start + batch])
            mean = policy.action_net(policy.mlp_extractor.forward_actor(xs[idx]))
            err = (mean - ys[idx]) ** 2 * ms[idx]
            loss = err.sum() / ms[idx].sum().clamp(min=1.0)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            total += float(loss.detach()) * len(idx)
        losses.append(total / n)
    return losses


def r_squared(policy: Policy, data: Dataset) -> float:
    """Return R² of the policy's actions against the valid labels (pooled over the 8 values)."""
    if len(data) == 0:
        return float("nan")
    pred = np.array([policy(o) for o in data.obs])
    mask = data.valid
    sse, sst = 0.0, 0.0
    for j in range(data.labels.shape[1]):
        m = mask[:, j]
        if not m.any():
            continue
        y = data.labels[m, j]
        sse += float(np.sum((pred[m, j] - y) ** 2))
        sst += float(np.sum((y - y.mean()) ** 2))
    return 1.0 - sse / sst if sst > 0 else float("nan")


# --- the imitate command ---------------------------------------------------------------------
@dataclass(frozen=True)
class ImitationConfig:
    """Settings of ``solo-gym imitate``."""

    controller: str = "linear"
    expert: str = EXPERT
    episodes: int = 200
    dagger: int = 0  # rounds
    dagger_episodes: int | None = None  # per round (None: episodes // 2, at least 1)
    validation_episodes: int | None = None  # held-out episodes for R² (None: episodes // 10, at least 1)
    seed: int = 0
    workers: int = 1
    envs: int = 0  # > 0: collect on that many envs of one batched native env instead of workers
    threads: int | None = None  # C++ threads of the batched env (None: cores, at most envs)
    epochs: int = 60
    init: str | None = None  # continue DAgger from this policy (no expert-driven round 0)
    randomisation: str = "default"  # distribution of the DAgger rounds' episodes (agents.envs.RANDOMISATIONS)
    progress: bool = True  # progress bars over the collected episodes


def _episodes(seed: int, n: int, stream: int, distribution: str = "default") -> list[TrainingEpisode]:
    rng = np.random.default_rng([seed, stream])
    cfg = randomisation(distribution)
    return [sample_episode(rng, cfg) for _ in range(n)]


def _read_init(config: ImitationConfig) -> WarmStart:
    """Read the ``--init`` policy's arrays; ValueError unless it is a whole policy for this run's base."""
    warm = read_warm_start(config.init)
    policy = warm.policy
    if policy.controller != config.controller or policy.obs_dim != FOOTSTEP_OBS_DIM:
        raise ValueError(
            f"--init {config.init!r} was trained for the {policy.controller!r} base with {policy.obs_dim} "
            f"observations; this run needs {config.controller!r} with {FOOTSTEP_OBS_DIM}"
        )
    if policy.base is not None:
        raise ValueError(
            f"--init {config.init!r} is a correction of a base policy (solo-gym train --base-policy); "
            "imitation fits a whole policy: start from its base, or from an imitation policy"
        )
    return warm


def _dataset(path: str, make) -> Dataset:
    """Load a collected data set from ``path`` or collect it with ``make()`` and save it there."""
    data = Dataset.load_or_none(path)
    if data is not None:
        logger.info("reusing %s", path)
        return data
    data = make()
    data.save(path)
    return data


def imitate(config: ImitationConfig, out: str) -> dict[str, Any]:
    """Run behaviour cloning (+ DAgger rounds) into ``out``; return the summary (also ``out/imitate.json``).

    Collected data sets are kept in ``out`` (``data_round<k>.npz``, chunks in ``parts/``): a rerun
    reuses them. ``policy.zip`` is the last round's policy; ``policy_round<k>.zip`` each round's.

    With ``config.init`` the rounds continue from that policy instead: no expert-driven round 0,
    its observation normalisation is kept, and each round refits its network (from its weights,
    not from scratch) on the states the DAgger rounds collected; the held-out validation states
    are the same expert-driven ones as without it. The warm start reads the policy file's arrays
    only (:func:`agents.policy.restore_warm_start`): its actor (mean network), ``log_std`` and
    critic where present, and its observation normalisation statistics (``obs_mean``, ``obs_var``).
    """
    require_rl()
    if config.expert != EXPERT:
        raise ValueError(f"the expert must be {EXPERT!r} (the variant that optimises footsteps), got {config.expert!r}")
    if config.controller == EXPERT:
        raise ValueError(f"the learner's base must not be the expert itself ({EXPERT!r}); use linear or nonlinear")
    if config.envs > 0 and config.workers > 1:
        raise ValueError(
            f"--envs {config.envs} collects on one batched env in this process: give it or --workers, "
            f"not both (--workers {config.workers})"
        )
    if config.envs > 0:
        from solo_gym import native

        if not native.AVAILABLE:
            raise ValueError(
                f"--envs needs the native backend, which is not built ({native.IMPORT_ERROR}): build it with "
                "`pip install -e .`, or collect on processes (--workers)"
            )
    if config.init is not None and config.dagger < 1:
        raise ValueError("continuing from --init needs at least one DAgger round (--dagger R, R >= 1)")
    warm = _read_init(config) if config.init is not None else None  # before any episode is collected
    os.makedirs(out, exist_ok=True)
    start = time.perf_counter()
    n_val = config.validation_episodes or max(1, config.episodes // 10)
    n_dagger = config.dagger_episodes or max(1, config.episodes // 2)
    timings: dict[str, float] = {}
    os.makedirs(os.path.join(out, "parts"), exist_ok=True)

    def parts(name: str) -> str:
        return os.path.join(out, "parts", name)

    def bar(label: str) -> str | None:
        return label if config.progress else None

    t0 = time.perf_counter()
    validation = _dataset(
        os.path.join(out, "data_validation.npz"),
        lambda: collect(
            _episodes(config.seed, n_val, 1),
            EXPERT,
            None,
            config.workers,
            cache=parts("validation"),
            envs=config.envs,
            threads=config.threads,
            progress=bar("validation"),
        ),
    )
    history = []
    policy = None
    if config.init is None:
        rounds = [
            _dataset(
                os.path.join(out, "data_round0.npz"),
                lambda: collect(
                    _episodes(config.seed, config.episodes, 0),
                    EXPERT,
                    None,
                    config.workers,
                    cache=parts("round0"),
                    envs=config.envs,
                    threads=config.threads,
                    progress=bar("round 0 (expert)"),
                ),
            )
        ]
        obs_mean, obs_var = normalisation(rounds[0].obs)
        first = 0
    else:
        policy = warm.policy
        obs_mean, obs_var = np.asarray(policy.meta["obs_mean"], float), np.asarray(policy.meta["obs_var"], float)
        rounds, first = [], 1
        history.append({"round": 0, "init": config.init, "r2_validation": r_squared(policy, validation)})
    timings["collect_expert_s"] = time.perf_counter() - t0
    fit_time = 0.0
    for r in range(first, config.dagger + 1):
        if r > 0:
            t0 = time.perf_counter()
            rounds.append(
                _dataset(
                    os.path.join(out, f"data_round{r}.npz"),
                    lambda r=r, policy=policy: collect(
                        _episodes(config.seed, n_dagger, 1 + r, config.randomisation),
                        config.controller,
                        policy,
                        config.workers,
                        cache=parts(f"round{r}"),
                        envs=config.envs,
                        threads=config.threads,
                        progress=bar(f"DAgger round {r}"),
                    ),
                )
            )
            timings[f"collect_dagger{r}_s"] = time.perf_counter() - t0
            dagger_r2 = r_squared(policy, rounds[-1])  # the previous policy on the states it visited
        t0 = time.perf_counter()
        model = new_model(config.seed)
        if warm is not None:
            restore_warm_start(model, warm, critic=True)
        data = Dataset.concat(rounds)
        losses = fit_actor(model, data, obs_mean, obs_var, epochs=config.epochs, seed=config.seed)
        fit_time += time.perf_counter() - t0
        meta = {
            "kind": "bc" if r == 0 else "dagger",
            **({"init": config.init} if config.init else {}),
            "controller": config.controller,
            "expert": config.expert,
            "observation": "footstep",
            "obs_dim": int(data.obs.shape[1]),
            "action_dim": 8,
            "obs_mean": obs_mean,
            "obs_var": obs_var,
            "footstep_scale": FOOTSTEP_SCALE,  # the collection envs are made with the default
            "config": asdict(config),
        }
        policy = save_policy(model, os.path.join(out, POLICY_FILE), meta)
        shutil.copyfile(os.path.join(out, POLICY_FILE), os.path.join(out, f"policy_round{r}.zip"))
        entry = {
            "round": r,
            "states": len(data),
            "final_loss": losses[-1],
            "r2_validation": r_squared(policy, validation),
            "r2_train": r_squared(policy, data),
        }
        if r > 0:
            entry["r2_previous_policy_on_its_states"] = dagger_r2
        history.append(entry)
        logger.info("round %d: %s", r, entry)
    timings["fit_s"] = fit_time
    summary = {
        "config": asdict(config),
        "rounds": history,
        "timings": timings,
        "wall_time_s": time.perf_counter() - start,
        "validation_states": len(validation),
    }
    with open(os.path.join(out, "imitate.json"), "w") as f:
        json.dump(summary, f, indent=1)
    return summary
