"""Residual PPO on the footstep heuristic of any MPC variant (``solo-gym train``), stable-baselines3.

Each worker plays randomised training episodes (:class:`agents.envs.RandomisedEnv`, seeded
``seed + 1000 · worker``) with the footstep observation and the named reward terms of
:mod:`agents.rewards`, under ``Monitor``; ``VecNormalize`` normalises observations and rewards
(``SubprocVecEnv`` over ``workers`` processes, ``DummyVecEnv`` for one). An ``EvalCallback``
plays fixed held-out episodes (their own seed stream); checkpoints every ``checkpoint_every``
steps let ``--resume`` continue; logs go to CSV and TensorBoard (``DIR/logs``), with the mean of
each reward term per rollout (``reward_terms/<name>``).
``--init PATH`` starts from a policy, e.g. the imitation one: its actor (mean network), its
``log_std`` and its observation normalisation statistics, read as arrays from the policy file
(:func:`agents.policy.restore_warm_start`); the critic and the optimiser start fresh.
``--base-policy PATH`` trains a correction of that policy instead: the env applies
``clip(base(obs) + action)``, the residual penalty weighs the correction only, and the actor's
output layer starts at zero, so training starts exactly at the base policy and is anchored
there (a warm start of the actor itself is anchored at the plain heuristic, zero residual).
The saved policy carries its base (:mod:`agents.policy`).

A checkpoint (``DIR/checkpoints/checkpoint_<steps>_steps.zip``, :func:`save_checkpoint`) holds
arrays and JSON only, so resuming unpickles nothing:

- ``checkpoint.json``: format, ``num_timesteps``, ``n_updates``, the run's config, the Adam
  hyper-parameters (``param_groups``, with parameter names) and step counts per parameter, the
  ``VecNormalize`` settings (clip_obs, clip_reward, gamma, epsilon, norm_obs, norm_reward) and
  the recent training episodes (``ep_info_buffer``: r, l, t, for the rollout logs);
- ``policy.npz``: every parameter of the SB3 policy by state_dict name (actor, critic, ``log_std``);
- ``optimizer.npz``: Adam's moments, ``exp_avg/<name>`` and ``exp_avg_sq/<name>``;
- ``vecnormalize.npz``: ``obs_mean``, ``obs_var``, ``obs_count``, ``ret_mean``, ``ret_var``, ``ret_count``.

Checkpoints are written to a temporary file and renamed; ``--resume`` takes the newest that
reads whole (a damaged one is named in a warning and the previous one used), builds a new model
with :func:`build_model` (this command's hyper-parameters) and loads those arrays into it; the
random generators are seeded from the config's seed, as a new run's. The held-out evaluations
of the segments before the checkpoint stay in ``DIR/eval/evaluations.npz``, and
``DIR/eval/best_policy.zip`` (a policy file) is the best evaluated policy over the whole history.

``--record-every N`` records one held-out episode (:data:`RECORD_CASE`, seed 0) with the
current policy every N env steps for the Rerun viewer, ``DIR/recordings/step_<steps>.rrd``,
keeping the newest ``--record-keep`` files (:func:`_record_callback`).

Ctrl-C (SIGINT) stops early and still writes the outputs. At the end: ``DIR/policy.zip``
(:func:`agents.load_policy`; it holds the observation normalisation), a final checkpoint,
``DIR/train.json`` and the learning curve ``DIR/learning_curve.png``; a resumed segment logs to
``DIR/logs/resumed_<steps>``.
"""

from __future__ import annotations

import glob
import json
import logging
import math
import os
import re
import time
import zipfile
from collections import deque
from dataclasses import asdict, dataclass
from typing import IO, Any

import numpy as np

from agents.envs import RandomisedEnv, randomisation, sample_episode
from agents.imitation import NET_ARCH
from agents.policy import (
    POLICY_FILE,
    Policy,
    WarmStart,
    load_policy,
    npz_bytes,
    open_zip,
    read_member,
    read_npz,
    read_warm_start,
    require_rl,
    restore_warm_start,
    save_policy,
    write_atomically,
)
from agents.rewards import REWARD_TERMS, ResidualReward, reward_config
from solo_gym import interrupts
from solo_gym.footstep_obs import FOOTSTEP_OBS_DIM, FOOTSTEP_SCALE

logger = logging.getLogger(__name__)

EVAL_STREAM = 7_777  # seed stream of the held-out evaluation episodes
CHECKPOINT_FORMAT = 1
CHECKPOINT_KIND = "solo-gym PPO checkpoint"
CHECKPOINT_MEMBERS = ("checkpoint.json", "policy.npz", "optimizer.npz", "vecnormalize.npz")
_CHECKPOINT_RE = re.compile(r"checkpoint_(\d+)_steps\.zip$")
RECORDINGS_DIR = "recordings"
RECORD_CASE = ("push", "30N-phase3")  # the held-out episode recorded during training: walking, pushed
_RECORDING_RE = re.compile(r"step_(\d+)\.rrd$")
BEST_POLICY = "best_policy.zip"  # in DIR/eval: the best held-out evaluation's policy


@dataclass(frozen=True)
class TrainConfig:
    """Settings of ``solo-gym train`` (PPO hyper-parameters included)."""

    controller: str = "linear"
    timesteps: int = 100_000
    seed: int = 0
    workers: int = 1
    # envs > 0: that many envs in one batched native vector env (agents.native_vec), stepped on
    # ``threads`` C++ threads (None: one per core, at most envs), instead of one process per worker.
    envs: int = 0
    threads: int | None = None
    backend: str = "local"  # "ray": rollouts on Ray actors, workers x envs (agents.ray_vec)
    address: str | None = None  # the Ray cluster (None: a local instance on 127.0.0.1)
    init: str | None = None
    n_steps: int = 512  # rollout steps per worker (per env with envs)
    batch_size: int = 128
    n_epochs: int = 5
    learning_rate: float = 3e-4
    gamma: float = 0.98  # one step = 20 ms: a horizon of about 1 s
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    log_std_init: float = -1.6  # σ ≈ 0.2 action units = 1 cm of foothold
    eval_every: int = 20_000
    eval_episodes: int = 4
    checkpoint_every: int = 10_000
    progress: bool = True
    randomisation: str = "default"  # training distribution, agents.envs.RANDOMISATIONS
    reward: str = "default"  # reward weighting, agents.rewards.REWARDS
    critic_warmup: int = 0  # steps at the start during which only the critic learns (actor frozen)
    target_kl: float | None = None  # stop an update's epochs early past this KL (SB3's target_kl)
    base_policy: str | None = None  # a policy whose actions this one corrects (None: the heuristic's)
    record_every: int = 0  # env steps between recorded evaluation episodes (0: none)
    record_keep: int = 5  # recordings kept in DIR/recordings (the oldest removed)

    @property
    def n_envs(self) -> int:
        """Envs a rollout steps at once: ``envs`` when given, else one per worker."""
        if self.backend == "ray":
            return self.envs * self.workers
        return self.envs or self.workers


class FixedEpisodesEnv(RandomisedEnv):
    """Plays a fixed list of episodes in turn (the held-out evaluation of EvalCallback)."""

    def __init__(self, variant: str, episodes: list, reward=None, base_policy=None) -> None:
        super().__init__(variant, seed=0, reward=reward, base_policy=base_policy)
        self.episodes = list(episodes)
        self._next = 0

    def reset(self, *, seed=None, options=None):
        episode = self.episodes[self._next % len(self.episodes)]
        self._next += 1
        return self._reset_episode(episode)


def evaluation_episodes(seed: int, n: int, distribution: str = "default") -> list:
    """Return the ``n`` held-out evaluation episodes of a run (their own seed stream)."""
    rng = np.random.default_rng([seed, EVAL_STREAM])
    cfg = randomisation(distribution)
    return [sample_episode(rng, cfg) for _ in range(n)]


def _base_policy(config: TrainConfig):
    """Return the policy that ``config`` trains a correction of (None: the heuristic itself)."""
    if config.base_policy is None:
        return None
    base = load_policy(config.base_policy)
    try:
        base.check_env(config.controller, FOOTSTEP_OBS_DIM)
    except ValueError as err:
        raise ValueError(f"--base-policy {config.base_policy!r}: {err}") from None
    return base


def _make_train_env(config: TrainConfig, seed: int, monitor_file: str | None):
    def build():
        from stable_baselines3.common.monitor import Monitor

        reward = ResidualReward(reward_config(config.reward))
        env = RandomisedEnv(
            config.controller,
            seed=seed,
            config=randomisation(config.randomisation),
            reward=reward,
            base_policy=_base_policy(config),
        )
        return Monitor(env, filename=monitor_file)

    return build


def training_vec_env(config: TrainConfig, monitor_prefix: str | None = None):
    """Return the SB3 vector env PPO trains on: ``config.workers`` randomised envs, worker i
    seeded ``config.seed + 1000 i`` (``SubprocVecEnv`` for several, ``DummyVecEnv`` for one);
    Monitor files ``{monitor_prefix}w{i}`` when a prefix is given.

    With ``config.envs``: that many envs seeded the same way (env i as worker i) in one
    :class:`agents.native_vec.RandomisedVecEnv` (one native call per vector step), under a
    ``VecMonitor`` writing ``{monitor_prefix}envs``."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    if config.envs and config.backend == "ray":
        from agents.ray_vec import RayVecEnv

        venv = RayVecEnv(config, config.workers, config.envs, config.address)
        return VecMonitor(venv, filename=None if monitor_prefix is None else f"{monitor_prefix}envs")
    if config.envs:
        venv = batched_env(config, [config.seed + 1000 * i for i in range(config.envs)])
        return VecMonitor(venv, filename=None if monitor_prefix is None else f"{monitor_prefix}envs")

    builders = [
        _make_train_env(config, config.seed + 1000 * i, None if monitor_prefix is None else f"{monitor_prefix}w{i}")
        for i in range(config.workers)
    ]
    if config.workers > 1:
        return SubprocVecEnv(builders, start_method="spawn")
    return DummyVecEnv(builders)


def batched_env(config: TrainConfig, seeds: list[int]):
    """Return the batched native training env of ``seeds`` (one env each), on ``config.threads`` threads."""
    from agents.native_vec import RandomisedVecEnv

    return RandomisedVecEnv(
        config.controller,
        list(seeds),
        randomisation(config.randomisation),
        reward_factory=lambda: ResidualReward(reward_config(config.reward)),
        base_policy=_base_policy(config),
        threads=config.threads,
    )


def _make_eval_env(config: TrainConfig, monitor: bool = True):
    def build():
        from stable_baselines3.common.monitor import Monitor

        episodes = evaluation_episodes(config.seed, config.eval_episodes, config.randomisation)
        reward = ResidualReward(reward_config(config.reward))
        env = FixedEpisodesEnv(config.controller, episodes, reward=reward, base_policy=_base_policy(config))
        return Monitor(env) if monitor else env

    return build


def evaluation_vec_env(config: TrainConfig):
    """Return the held-out evaluation's SB3 vector env (one env), wrapped as the training env is.

    SB3 copies the normalisation statistics by walking both envs' wrappers layer by layer, so the
    evaluation env mirrors the training env's ``VecMonitor`` of ``--envs`` (batched or Ray)."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

    if config.envs:
        return VecMonitor(DummyVecEnv([_make_eval_env(config, monitor=False)]))
    return DummyVecEnv([_make_eval_env(config)])


def _zero_correction(model, venv, base) -> None:
    """Start a correction of ``base`` at zero: output layer zeroed, normalisation from the base."""
    import torch

    with torch.no_grad():
        model.policy.action_net.weight.zero_()
        model.policy.action_net.bias.zero_()
    venv.obs_rms.mean = np.asarray(base.meta["obs_mean"], dtype=float)
    venv.obs_rms.var = np.asarray(base.meta["obs_var"], dtype=float)
    venv.obs_rms.count = 1e4


def _critic_warmup_callback(steps: int):
    """Freeze the actor (mean network and log σ) for the first ``steps`` env steps of a run.

    A warm-started actor meets a critic that knows nothing: the first advantages are noise and
    would pull the imitation policy away. Frozen parameters get no gradient, so Adam leaves
    them (and their moments) alone while the value network learns.
    """
    from stable_baselines3.common.callbacks import BaseCallback

    class CriticWarmup(BaseCallback):
        def _actor_parameters(self):
            policy = self.model.policy
            return [*policy.mlp_extractor.policy_net.parameters(), *policy.action_net.parameters(), policy.log_std]

        def _set_frozen(self, frozen: bool) -> None:
            for p in self._actor_parameters():
                p.requires_grad_(not frozen)

        def _on_training_start(self) -> None:
            self._frozen = self.model.num_timesteps <= steps
            self._set_frozen(self._frozen)

        def _on_step(self) -> bool:
            return True

        def _on_rollout_end(self) -> None:  # before the update of this rollout
            if self._frozen and self.model.num_timesteps > steps:
                self._frozen = False
                self._set_frozen(False)
            self.logger.record("train/actor_frozen", float(self._frozen))

    return CriticWarmup()


# --- checkpoints: arrays and JSON, nothing pickled ---------------------------------------------
@dataclass
class Checkpoint:
    """A checkpoint as read from its file: ``meta`` (checkpoint.json) and its named arrays."""

    path: str
    meta: dict[str, Any]
    policy: dict[str, np.ndarray]
    optimizer: dict[str, np.ndarray]
    vecnormalize: dict[str, np.ndarray]

    @property
    def num_timesteps(self) -> int:
        return int(self.meta["num_timesteps"])


def checkpoint_path(out: str, steps: int) -> str:
    """Return the path of the checkpoint of ``out`` at ``steps`` env steps."""
    return os.path.join(out, "checkpoints", f"checkpoint_{int(steps)}_steps.zip")


def _json_value(value: Any) -> Any:
    """Return an optimiser hyper-parameter as JSON (tuples as lists); ValueError if it is not plain."""
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, (tuple, list)) and all(isinstance(v, (bool, int, float)) for v in value):
        return list(value)
    raise ValueError(f"cannot write an optimiser setting of type {type(value).__name__} to a checkpoint")


def save_checkpoint(model, venv, config: TrainConfig, path: str) -> None:
    """Write the training state of ``model`` and ``venv`` (a VecNormalize) to ``path``: arrays and JSON.

    The file is written to a temporary file and renamed: a crash leaves the previous checkpoints whole.
    """
    import torch

    policy = model.policy
    arrays = {name: value.detach().cpu().numpy().copy() for name, value in policy.state_dict().items()}
    name_of = {id(p): name for name, p in policy.named_parameters()}
    optimiser = policy.optimizer
    state = optimiser.state_dict()
    groups, steps, moments = [], {}, {}
    for group, saved in zip(optimiser.param_groups, state["param_groups"], strict=True):
        names = [name_of[id(p)] for p in group["params"]]
        groups.append({**{k: _json_value(v) for k, v in saved.items() if k != "params"}, "params": names})
        for index, name in zip(saved["params"], names, strict=True):
            for key, value in state["state"].get(index, {}).items():
                if key == "step":
                    steps[name] = float(value)
                elif isinstance(value, torch.Tensor):
                    moments[f"{key}/{name}"] = value.detach().cpu().numpy().copy()
                else:
                    raise ValueError(f"cannot write the optimiser state {key!r} of {name} to a checkpoint")
    norm = {
        "obs_mean": np.asarray(venv.obs_rms.mean, dtype=np.float64),
        "obs_var": np.asarray(venv.obs_rms.var, dtype=np.float64),
        "obs_count": np.asarray(venv.obs_rms.count, dtype=np.float64),
        "ret_mean": np.asarray(venv.ret_rms.mean, dtype=np.float64),
        "ret_var": np.asarray(venv.ret_rms.var, dtype=np.float64),
        "ret_count": np.asarray(venv.ret_rms.count, dtype=np.float64),
    }
    episodes = [{k: float(v) for k, v in info.items() if k in ("r", "l", "t")} for info in (model.ep_info_buffer or ())]
    meta = {
        "format": CHECKPOINT_FORMAT,
        "kind": CHECKPOINT_KIND,
        "num_timesteps": int(model.num_timesteps),
        "n_updates": int(getattr(model, "_n_updates", 0)),
        "config": asdict(config),
        "optimizer": {"class": type(optimiser).__name__, "param_groups": groups, "step": steps},
        "vecnormalize": {
            "norm_obs": bool(venv.norm_obs),
            "norm_reward": bool(venv.norm_reward),
            "clip_obs": float(venv.clip_obs),
            "clip_reward": float(venv.clip_reward),
            "gamma": float(venv.gamma),
            "epsilon": float(venv.epsilon),
        },
        "ep_info_buffer": episodes,
    }

    def write(f: IO[bytes]) -> None:
        with zipfile.ZipFile(f, "w", compression=zipfile.ZIP_DEFLATED) as archive:
            archive.writestr("checkpoint.json", json.dumps(meta, indent=1))
            archive.writestr("policy.npz", npz_bytes(arrays))
            archive.writestr("optimizer.npz", npz_bytes(moments))
            archive.writestr("vecnormalize.npz", npz_bytes(norm))

    write_atomically(path, write)


def _finite(arrays: dict[str, np.ndarray], what: str) -> None:
    for name, value in arrays.items():
        if not np.issubdtype(value.dtype, np.number) or not np.all(np.isfinite(value)):
            raise ValueError(f"{what} array {name!r} is not finite numbers")


def read_checkpoint(path: str) -> Checkpoint:
    """Return the checkpoint at ``path`` (numpy only); ValueError saying what is wrong with a damaged one."""
    what = "a solo-gym PPO checkpoint"
    with open_zip(path, what) as archive:
        data = {name: read_member(archive, name, path) for name in CHECKPOINT_MEMBERS}
    try:
        meta = json.loads(data["checkpoint.json"])
    except (UnicodeDecodeError, ValueError) as err:
        raise ValueError(f"{path!r}: checkpoint.json is not valid JSON ({err})") from None
    if not isinstance(meta, dict) or meta.get("kind") != CHECKPOINT_KIND:
        raise ValueError(f"{path!r} is not {what}")
    if meta.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(
            f"{path!r} has checkpoint format {meta.get('format')!r}, this version reads {CHECKPOINT_FORMAT}"
        )
    steps = meta.get("num_timesteps")
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 0:
        raise ValueError(f"{path!r}: num_timesteps must be an integer >= 0, got {steps!r}")
    for key, kind in (("config", dict), ("optimizer", dict), ("vecnormalize", dict), ("ep_info_buffer", list)):
        if not isinstance(meta.get(key), kind):
            raise ValueError(f"{path!r}: checkpoint.json lacks {key!r} (a JSON {kind.__name__})")
    arrays = {name[: -len(".npz")]: read_npz(data[name], f"{path!r}: {name}") for name in CHECKPOINT_MEMBERS[1:]}
    for name, values in arrays.items():
        _finite(values, f"{path!r}: {name}.npz")
    norm = arrays["vecnormalize"]
    for key in ("obs_mean", "obs_var", "obs_count", "ret_mean", "ret_var", "ret_count"):
        if key not in norm:
            raise ValueError(f"{path!r}: vecnormalize.npz lacks {key!r}")
    for key in ("obs_var", "ret_var"):
        if np.any(norm[key] < 0):
            raise ValueError(f"{path!r}: vecnormalize.npz {key!r} is negative: it is a variance")
    if norm["obs_mean"].shape != norm["obs_var"].shape:
        raise ValueError(f"{path!r}: vecnormalize.npz obs_mean and obs_var differ in shape")
    steps_of = meta["optimizer"].get("step", {})
    if not isinstance(steps_of, dict) or not all(
        isinstance(v, (int, float)) and math.isfinite(v) and v >= 0 for v in steps_of.values()
    ):
        raise ValueError(f"{path!r}: the optimiser's step counts must be numbers >= 0")
    for info in meta["ep_info_buffer"]:
        if not isinstance(info, dict) or not all(isinstance(v, (int, float)) for v in info.values()):
            raise ValueError(f"{path!r}: ep_info_buffer must be a list of {{r, l, t}} numbers")
    return Checkpoint(path, meta, arrays["policy"], arrays["optimizer"], arrays["vecnormalize"])


def checkpoints(out: str) -> list[tuple[int, str]]:
    """Return (steps, path) of the checkpoints in ``out/checkpoints``, newest first."""
    found = []
    for path in glob.glob(os.path.join(out, "checkpoints", "checkpoint_*_steps.zip")):
        match = _CHECKPOINT_RE.search(path)
        if match:
            found.append((int(match.group(1)), path))
    return sorted(found, reverse=True)


def latest_checkpoint(out: str) -> Checkpoint:
    """Return the newest checkpoint of ``out`` that reads whole; a damaged one is named in a warning and skipped.

    FileNotFoundError if there is none, ValueError if none reads.
    """
    folder = os.path.join(out, "checkpoints")
    found = checkpoints(out)
    if not found:
        old = glob.glob(os.path.join(folder, "ppo_*_steps.zip")) + glob.glob(os.path.join(folder, "*.pkl"))
        if old:
            raise FileNotFoundError(
                f"--resume: {folder!r} holds only stable-baselines3 checkpoints (ppo_<N>_steps.zip, *.pkl), which "
                "are not read: loading them unpickles, which can run code; expected checkpoint_<N>_steps.zip"
            )
        raise FileNotFoundError(f"--resume: no checkpoint in {folder!r}")
    problems = []
    for _, path in found:
        try:
            return read_checkpoint(path)
        except (ValueError, OSError) as err:
            problems.append(str(err))
            logger.warning("--resume: skipping the damaged checkpoint %s: %s", path, err)
    raise ValueError(f"--resume: no checkpoint in {folder!r} reads whole: " + "; ".join(problems))


def _fresh_optimiser_groups(model) -> list[tuple[list[str], dict[str, Any]]]:
    name_of = {id(p): name for name, p in model.policy.named_parameters()}
    return [([name_of[id(p)] for p in g["params"]], g) for g in model.policy.optimizer.param_groups]


def restore_checkpoint(model, venv, checkpoint: Checkpoint) -> None:
    """Load ``checkpoint`` into a new ``model`` (of :func:`build_model`) and its VecNormalize ``venv``.

    Restored: every policy parameter (actor, critic, log_std), Adam's moments, step counts and
    hyper-parameters, the VecNormalize statistics, ``num_timesteps``, the update count and the
    recent training episodes. ValueError (nothing changed) if the arrays do not fit the model.
    """
    import torch

    file = checkpoint.path
    own = model.policy.state_dict()
    if set(own) != set(checkpoint.policy):
        raise ValueError(
            f"{file!r} holds the parameters {sorted(checkpoint.policy)}, the model {sorted(own)}: another network"
        )
    for name, value in checkpoint.policy.items():
        if tuple(own[name].shape) != value.shape:
            raise ValueError(f"{file!r}: {name} has shape {value.shape}, the model {tuple(own[name].shape)}")
    # The optimiser's state, by parameter name, in the layout torch's load_state_dict takes.
    shapes = {name: tuple(p.shape) for name, p in model.policy.named_parameters()}
    saved_groups = checkpoint.meta["optimizer"].get("param_groups", [])
    fresh = _fresh_optimiser_groups(model)
    if checkpoint.meta["optimizer"].get("class") != type(model.policy.optimizer).__name__ or len(saved_groups) != len(
        fresh
    ):
        raise ValueError(f"{file!r}: its optimiser is not this model's ({type(model.policy.optimizer).__name__})")
    scalar = torch.float64 if torch.get_default_dtype() == torch.float64 else torch.float32
    steps = checkpoint.meta["optimizer"].get("step", {})
    groups, state, index = [], {}, 0
    for saved, (names, group) in zip(saved_groups, fresh, strict=True):
        if not isinstance(saved, dict) or saved.get("params") != names:
            raise ValueError(f"{file!r}: its optimiser's parameters are not this model's")
        settings = {k: (tuple(v) if isinstance(group[k], tuple) else v) for k, v in saved.items() if k in group}
        groups.append({**{k: v for k, v in group.items() if k != "params"}, **settings})
        groups[-1]["params"] = list(range(index, index + len(names)))
        for i, name in enumerate(names):
            entry = {
                key.split("/", 1)[0]: value
                for key, value in checkpoint.optimizer.items()
                if key.split("/", 1)[1:] == [name]
            }
            if name in steps:
                if not {"exp_avg", "exp_avg_sq"} <= set(entry):
                    raise ValueError(f"{file!r}: optimizer.npz lacks Adam's moments of {name}")
                for key, value in entry.items():
                    if value.shape != shapes[name]:
                        raise ValueError(f"{file!r}: optimiser {key} of {name} has shape {value.shape}")
                state[index + i] = {
                    "step": torch.tensor(float(steps[name]), dtype=scalar),
                    **{key: torch.from_numpy(value.copy()) for key, value in entry.items()},
                }
        index += len(names)
    norm = checkpoint.vecnormalize
    if norm["obs_mean"].shape != np.shape(venv.obs_rms.mean) or norm["ret_mean"].shape != np.shape(venv.ret_rms.mean):
        raise ValueError(f"{file!r}: its normalisation has {norm['obs_mean'].shape} observations, the env another size")
    with torch.no_grad():
        for name, value in checkpoint.policy.items():
            own[name].copy_(torch.from_numpy(value.copy()).to(own[name].dtype))
    try:
        model.policy.optimizer.load_state_dict({"state": state, "param_groups": groups})
    except (ValueError, KeyError, RuntimeError) as err:
        raise ValueError(f"{file!r}: its optimiser state does not fit this model ({err})") from None
    venv.obs_rms.mean, venv.obs_rms.var = norm["obs_mean"].copy(), norm["obs_var"].copy()
    venv.obs_rms.count = float(norm["obs_count"])
    venv.ret_rms.mean, venv.ret_rms.var = norm["ret_mean"].copy(), norm["ret_var"].copy()
    venv.ret_rms.count = float(norm["ret_count"])
    model.num_timesteps = checkpoint.num_timesteps
    model._n_updates = int(checkpoint.meta.get("n_updates", 0))
    model.ep_info_buffer = deque(checkpoint.meta["ep_info_buffer"], maxlen=model._stats_window_size)
    model.ep_success_buffer = deque(maxlen=model._stats_window_size)


def _checkpoint_callback(config: TrainConfig, out: str):
    """Write a checkpoint (:func:`save_checkpoint`) every ``config.checkpoint_every`` env steps."""
    from stable_baselines3.common.callbacks import BaseCallback

    every = max(1, config.checkpoint_every // config.n_envs)

    class Checkpoints(BaseCallback):
        def _on_step(self) -> bool:
            if self.n_calls % every == 0:
                path = checkpoint_path(out, self.model.num_timesteps)
                save_checkpoint(self.model, self.model.get_vec_normalize_env(), config, path)
            return True

    return Checkpoints()


def recording_spec():
    """Return the held-out episode that ``--record-every`` records (:data:`RECORD_CASE`, seed 0)."""
    from solo_gym.episodes import parse_push_case, scenario_cases

    scenario, case = RECORD_CASE
    force, _ = parse_push_case(case)
    return next(c.spec for c in scenario_cases(scenario, 0, push_forces=(force,)) if c.name == case)


def recordings(out: str) -> list[tuple[int, str]]:
    """Return the training recordings of ``out`` as (steps, path), oldest first."""
    folder = os.path.join(out, RECORDINGS_DIR)
    found = []
    for name in os.listdir(folder) if os.path.isdir(folder) else ():
        match = _RECORDING_RE.fullmatch(name)
        if match:
            found.append((int(match.group(1)), os.path.join(folder, name)))
    return sorted(found)


def _record_callback(config: TrainConfig, out: str, base: Policy | None):
    """Record the held-out episode with the current policy every ``config.record_every`` env steps.

    The policy is the one a ``policy.zip`` saved now would hold (actor and observation
    normalisation); the episode is :func:`recording_spec`, the same at every step. Files are
    written under a temporary name and renamed; beyond ``config.record_keep`` the oldest go.
    """
    from stable_baselines3.common.callbacks import BaseCallback

    from agents.policy import actor_layers, policy_meta_defaults
    from solo_gym import recorder
    from solo_gym.rollout import run_episode

    spec = recording_spec()
    folder = os.path.join(out, RECORDINGS_DIR)

    class Recordings(BaseCallback):
        def _on_training_start(self) -> None:
            self._done = self.model.num_timesteps // config.record_every  # a resumed run goes on from there

        def _on_step(self) -> bool:
            if self.model.num_timesteps // config.record_every > self._done:
                self._done = self.model.num_timesteps // config.record_every
                self._record(self.model.num_timesteps)
            return True

        def _record(self, steps: int) -> None:
            venv = self.model.get_vec_normalize_env()
            meta = policy_meta_defaults(policy_meta(config, venv, self.model), base)
            policy = Policy(meta, actor_layers(self.model.policy), base)
            os.makedirs(folder, exist_ok=True)
            path = os.path.join(folder, f"step_{steps}.rrd")
            partial = path + ".part"

            def wrap(env):
                return recorder.RerunRecorder(env, path=partial, app_id=f"solo_gym_train_step_{steps}")

            result = run_episode(
                spec, config.controller, keep_series=False, wrap=wrap, visual_meshes=True, policy=policy
            )
            os.replace(partial, path)
            logger.info(
                "recorded %s at %d steps (%s): %s", "/".join(RECORD_CASE), steps, result.metrics["termination"], path
            )
            for _, old in recordings(out)[: -config.record_keep]:
                os.remove(old)

    return Recordings()


def _reward_term_callback():
    from stable_baselines3.common.callbacks import BaseCallback

    class RewardTerms(BaseCallback):
        """Log the mean of each named reward term over the rollout."""

        def _on_rollout_start(self) -> None:
            self._sums = dict.fromkeys(REWARD_TERMS, 0.0)
            self._n = 0

        def _on_step(self) -> bool:
            for info in self.locals.get("infos", ()):
                terms = info.get("agent_reward_terms")
                if terms:
                    for name in REWARD_TERMS:
                        self._sums[name] += terms[name]
                    self._n += 1
            return True

        def _on_rollout_end(self) -> None:
            for name in REWARD_TERMS:
                self.logger.record(f"reward_terms/{name}", self._sums[name] / max(self._n, 1))

    return RewardTerms()


def _progress_callback(total: int):
    """A tqdm bar over the env steps of this run (tqdm is a core dependency; SB3's bar needs rich)."""
    from stable_baselines3.common.callbacks import BaseCallback
    from tqdm import tqdm

    class Progress(BaseCallback):
        def _on_training_start(self) -> None:
            self._bar = tqdm(total=total, unit="step", desc="PPO", smoothing=0.05)

        def _on_step(self) -> bool:
            self._bar.update(self.training_env.num_envs)
            return True

        def _on_training_end(self) -> None:
            self._bar.close()

    return Progress()


def _clock_callback(clock: dict):
    """Note in ``clock["start"]`` when the learner starts collecting (its envs built and reset)."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Clock(BaseCallback):
        def _on_training_start(self) -> None:
            clock["start"], clock["steps"] = time.perf_counter(), self.model.num_timesteps

        def _on_step(self) -> bool:
            return True

    return Clock()


def _interrupt_callback():
    """Stop the learning at the next env step after a Ctrl-C that an extension swallowed (solo_gym.interrupts)."""
    from stable_baselines3.common.callbacks import BaseCallback

    class StopOnInterrupt(BaseCallback):
        def _on_step(self) -> bool:
            return not interrupts.interrupted()

    return StopOnInterrupt()


def build_model(config: TrainConfig, venv, tensorboard_log: str | None = None):
    """Return a new PPO model for ``venv`` with the footstep actor/critic."""
    _, sb3 = require_rl()
    policy_kwargs = {"net_arch": {"pi": list(NET_ARCH), "vf": list(NET_ARCH)}, "log_std_init": config.log_std_init}
    return sb3.PPO(
        "MlpPolicy",
        venv,
        n_steps=config.n_steps,
        batch_size=min(config.batch_size, config.n_steps * config.n_envs),
        n_epochs=config.n_epochs,
        learning_rate=config.learning_rate,
        gamma=config.gamma,
        gae_lambda=config.gae_lambda,
        clip_range=config.clip_range,
        target_kl=config.target_kl,
        policy_kwargs=policy_kwargs,
        seed=config.seed,
        device="cpu",
        verbose=0,
        tensorboard_log=tensorboard_log,
    )


def _read_init(config: TrainConfig) -> WarmStart:
    """Read the ``--init`` policy's arrays and check it fits this run (before any env is built)."""
    warm = read_warm_start(config.init)
    meta = warm.policy.meta
    if warm.policy.controller != config.controller or warm.policy.obs_dim != FOOTSTEP_OBS_DIM:
        raise ValueError(
            f"--init {config.init!r} was trained for the {meta['controller']!r} base with {meta['obs_dim']} "
            f"observations; this run needs {config.controller!r} with {FOOTSTEP_OBS_DIM}"
        )
    return warm


def _init_from(model, venv, warm: WarmStart) -> None:
    """Warm-start ``model`` from a policy file: its actor (mean network) and ``log_std``, and
    ``venv``'s observation normalisation from its ``obs_mean``/``obs_var``; all read as arrays.

    The critic is not copied (it was fitted to another run's returns, or never trained for an
    imitation policy): it starts fresh with this run's seed, as does the optimiser.
    """
    restore_warm_start(model, warm, critic=False)
    venv.obs_rms.mean = np.asarray(warm.policy.meta["obs_mean"], dtype=float)
    venv.obs_rms.var = np.asarray(warm.policy.meta["obs_var"], dtype=float)
    venv.obs_rms.count = 1e4


def policy_meta(config: TrainConfig, venv, model) -> dict[str, Any]:
    """Return the meta of the policy file of ``model`` trained under ``venv``'s normalisation."""
    return {
        "kind": "ppo",
        "controller": config.controller,
        "observation": "footstep",
        "obs_dim": FOOTSTEP_OBS_DIM,
        "action_dim": 8,
        "obs_mean": venv.obs_rms.mean,
        "obs_var": venv.obs_rms.var,
        "epsilon": float(venv.epsilon),
        "clip_obs": float(venv.clip_obs),
        "footstep_scale": FOOTSTEP_SCALE,  # the training envs are made with the default
        "config": asdict(config),
        "timesteps": int(model.num_timesteps),
    }


@dataclass
class EvaluationHistory:
    """The held-out evaluations of a run: timesteps (n,), results and ep_lengths (n, episodes)."""

    timesteps: list[int]
    results: list[list[float]]
    ep_lengths: list[list[int]]

    def best(self) -> float:
        """Return the best mean return of the history (-inf when empty)."""
        return max((float(np.mean(r)) for r in self.results), default=-np.inf)


def evaluation_history(out: str, until: int, episodes: int) -> EvaluationHistory:
    """Return the evaluations in ``out/eval/evaluations.npz`` up to step ``until`` (the resumed checkpoint).

    Evaluations after it belong to the stretch of training the resume replays and are dropped.
    An unreadable file is moved aside (named in a warning); ValueError if its evaluations played
    another number of episodes than ``episodes`` (--eval-episodes).
    """
    path = os.path.join(out, "eval", "evaluations.npz")
    empty = EvaluationHistory([], [], [])
    if not os.path.isfile(path):
        return empty
    try:
        with np.load(path, allow_pickle=False) as data:
            timesteps, results, lengths = (np.asarray(data[k]) for k in ("timesteps", "results", "ep_lengths"))
        n = timesteps.shape[0]
        if timesteps.ndim != 1 or results.shape[:1] != (n,) or lengths.shape != results.shape or results.ndim != 2:
            raise ValueError(f"shapes timesteps {timesteps.shape}, results {results.shape}, lengths {lengths.shape}")
        if not np.all(np.isfinite(results)):
            raise ValueError("results hold NaN or infinite values")
    except (OSError, ValueError, KeyError, zipfile.BadZipFile, EOFError) as err:
        aside = os.path.join(out, "eval", "evaluations_unreadable.npz")
        os.replace(path, aside)
        logger.warning(
            "--resume: %s is unreadable (%s): moved to %s; the evaluation history restarts", path, err, aside
        )
        return empty
    if n and results.shape[1] != episodes:
        raise ValueError(
            f"--resume: the evaluations in {path!r} played {results.shape[1]} episodes each, this run "
            f"--eval-episodes {episodes}: the learning curve would mix two measures; resume with "
            f"--eval-episodes {results.shape[1]}"
        )
    keep = timesteps <= until
    return EvaluationHistory(
        [int(t) for t in timesteps[keep]],
        [[float(r) for r in row] for row in results[keep]],
        [[int(v) for v in row] for row in lengths[keep]],
    )


def _evaluation_callback(config: TrainConfig, out: str, eval_env, history: EvaluationHistory, base: Policy | None):
    """Return the held-out EvalCallback of a run, continuing ``history`` (the segments before a resume).

    ``eval/evaluations.npz`` holds the whole history (written to a temporary file and renamed);
    when an evaluation beats every earlier one, its policy is written to ``eval/best_policy.zip``
    (a policy file, :func:`agents.policy.save_policy`).
    """
    from stable_baselines3.common.callbacks import EvalCallback

    folder = os.path.join(out, "eval")
    final = os.path.join(folder, "evaluations.npz")
    best_path = os.path.join(folder, BEST_POLICY)

    class HeldOutEvaluation(EvalCallback):
        def __init__(self) -> None:
            super().__init__(
                eval_env,
                n_eval_episodes=config.eval_episodes,
                eval_freq=max(1, config.eval_every // config.n_envs),
                log_path=folder,
                best_model_save_path=None,  # SB3 would pickle it; _on_step writes a policy file instead
                deterministic=True,
            )
            self.log_path = os.path.join(folder, ".evaluations.partial")  # SB3 adds .npz; renamed to final
            self.evaluations_timesteps = list(history.timesteps)
            self.evaluations_results = [list(r) for r in history.results]
            self.evaluations_length = [list(v) for v in history.ep_lengths]
            self.best_mean_reward = history.best()

        def _on_step(self) -> bool:
            done, best = len(self.evaluations_timesteps), self.best_mean_reward
            go = super()._on_step()
            if len(self.evaluations_timesteps) > done:
                os.replace(self.log_path + ".npz", final)
            if self.best_mean_reward > best:
                venv = self.model.get_vec_normalize_env()
                meta = {**policy_meta(config, venv, self.model), "eval_mean_reward": float(self.best_mean_reward)}
                save_policy(self.model, best_path, meta, base=base)
            return go

    return HeldOutEvaluation()


def _drop_stale_best(out: str, until: int) -> None:
    """Remove ``eval/best_policy.zip`` if it was evaluated after step ``until`` (a stretch a resume replays)."""
    path = os.path.join(out, "eval", BEST_POLICY)
    if not os.path.isfile(path):
        return
    try:
        steps = int(load_policy(path).meta.get("timesteps", 0))
    except (ValueError, OSError) as err:
        steps, reason = until + 1, f"it is unreadable ({err})"
    else:
        reason = f"it was evaluated at step {steps}, after the checkpoint"
    if steps > until:
        os.remove(path)
        logger.warning("--resume: removed %s: %s (step %d)", path, reason, until)


def _monitor_rows(out: str) -> list[tuple[int, float]]:
    """Return (env step, return) of the training episodes, over the segments of a resumed run.

    A segment's monitor files are ``r<steps>_w<i>``: its steps count from the checkpoint it
    resumed; episodes a later segment replays (past its checkpoint) are left out.
    """
    segments: dict[int, list[tuple[float, float, int]]] = {}
    for file in glob.glob(os.path.join(out, "monitor", "*.monitor.csv")):
        match = re.match(r"r(\d+)_", os.path.basename(file))
        start = int(match.group(1)) if match else 0
        with open(file) as f:
            lines = f.read().splitlines()[2:]
        for line in lines:
            r, length, t = line.split(",")[:3]
            segments.setdefault(start, []).append((float(t), float(r), int(length)))
    starts = sorted(segments)
    points = []
    for i, start in enumerate(starts):
        end = starts[i + 1] if i + 1 < len(starts) else None
        rows = sorted(segments[start])
        steps = start + np.cumsum([n for _, _, n in rows])
        points += [(int(s), r) for s, (_, r, _) in zip(steps, rows, strict=True) if end is None or s <= end]
    return points


def learning_curve(out: str, path: str) -> None:
    """Plot the episode returns of the monitors and the evaluations against timesteps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    rows = _monitor_rows(out)
    if rows:
        steps = np.array([s for s, _ in rows])
        returns = np.array([r for _, r in rows])
        window = max(1, min(50, len(returns) // 5))
        smooth = np.convolve(returns, np.ones(window) / window, mode="valid")
        ax.plot(steps, returns, ".", alpha=0.2, label="training episodes")
        ax.plot(steps[window - 1 :], smooth, label=f"mean of {window}")
    evaluations = os.path.join(out, "eval", "evaluations.npz")
    if os.path.isfile(evaluations):
        with np.load(evaluations, allow_pickle=False) as data:
            ax.errorbar(
                data["timesteps"], data["results"].mean(axis=1), data["results"].std(axis=1), fmt="o-", label="held-out"
            )
    ax.set_xlabel("env steps (20 ms)")
    ax.set_ylabel("episode return")
    if ax.get_legend_handles_labels()[0]:
        ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _check_resumed_run(config: TrainConfig, out: str, saved: dict[str, Any], where: str) -> None:
    """Raise ValueError unless ``saved`` (a config of ``out``) trains the same run as ``config``."""
    if saved.get("controller") != config.controller or saved.get("seed") != config.seed:
        raise ValueError(
            f"--resume: {out!r} trains {saved.get('controller')!r} seed {saved.get('seed')} ({where}), not this run"
        )
    if saved.get("base_policy") != config.base_policy:
        raise ValueError(
            f"--resume: {out!r} trains a correction of {saved.get('base_policy')!r} ({where}), "
            f"not of {config.base_policy!r} (--base-policy)"
        )


def check_config(config: TrainConfig) -> None:
    """Raise ValueError for settings PPO cannot run, naming the option and the value."""
    if config.controller not in ("linear", "nonlinear", "footsteps"):
        raise ValueError(f"unknown controller {config.controller!r}; valid: linear, nonlinear, footsteps")
    for name, value in (("--learning-rate", config.learning_rate), ("--target-kl", config.target_kl)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    # SB3 normalises advantages over each minibatch: one sample is no batch.
    if config.batch_size < 2:
        raise ValueError(
            f"--batch-size must be >= 2 (advantages are normalised per minibatch), got {config.batch_size}"
        )
    if config.record_every < 0 or config.record_keep < 1:
        raise ValueError(
            f"--record-every must be >= 0 and --record-keep >= 1, got {config.record_every} and {config.record_keep}"
        )
    if config.backend not in ("local", "ray"):
        raise ValueError(f"--backend must be local or ray, got {config.backend!r}")
    if config.backend == "ray" and config.envs < 1:
        raise ValueError("--backend ray runs --workers actors of --envs envs each: give --envs (>= 1)")
    if config.backend == "local" and config.address is not None:
        raise ValueError("--address names a Ray cluster: it needs --backend ray")
    if config.envs < 0 or (config.envs and config.workers != 1 and config.backend == "local"):
        raise ValueError(
            f"--envs must be >= 0 and runs in one process (--workers 1), got --envs {config.envs} "
            f"--workers {config.workers}"
        )
    if config.threads is not None and config.threads < 1:
        raise ValueError(f"--threads must be >= 1, got {config.threads}")
    if config.n_steps * config.n_envs < 2:
        raise ValueError(
            f"a rollout of --n-steps {config.n_steps} x {config.n_envs} envs = {config.n_steps * config.n_envs} "
            "step is too short: PPO needs at least 2 steps per rollout"
        )


def steps_to_run(config: TrainConfig, done_before: int) -> int:
    """Return the env steps this run trains: up to ``config.timesteps``, rounded up to whole rollouts.

    PPO updates after each rollout of ``n_steps`` per worker, so a run stops at a whole number of
    them; a total in between is rounded up, with a warning saying so.
    """
    remaining = max(0, config.timesteps - done_before)
    rollout = config.n_steps * config.n_envs
    rounded = -(-remaining // rollout) * rollout
    if rounded != remaining:
        logger.warning(
            "--timesteps %d is not a whole number of rollouts of %d steps (--n-steps %d x %d envs): "
            "training runs %d steps, to %d",
            config.timesteps,
            rollout,
            config.n_steps,
            config.n_envs,
            rounded,
            done_before + rounded,
        )
    return rounded


def train(config: TrainConfig, out: str, resume: bool = False, command_line: str = "") -> dict[str, Any]:
    """Train (or resume) residual PPO into ``out``; return the summary (also ``out/train.json``)."""
    torch, _ = require_rl()
    torch.set_num_threads(1)  # a small MLP: more threads only contend with the simulation
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.vec_env import VecNormalize

    check_config(config)
    randomisation(config.randomisation)  # unknown names: ValueError before any env is built
    reward_config(config.reward)
    base = _base_policy(config)
    os.makedirs(os.path.join(out, "monitor"), exist_ok=True)
    config_path = os.path.join(out, "train_config.json")
    checkpoint = latest_checkpoint(out) if resume else None
    history = EvaluationHistory([], [], [])
    if checkpoint is not None:
        _check_resumed_run(config, out, checkpoint.meta["config"], os.path.basename(checkpoint.path))
        if os.path.isfile(config_path):
            with open(config_path) as f:
                _check_resumed_run(config, out, json.load(f), "train_config.json")
        history = evaluation_history(out, checkpoint.num_timesteps, config.eval_episodes)
    warm = _read_init(config) if config.init else None
    if warm is not None and base is not None and "base_policy" not in warm.policy.meta:
        raise ValueError(
            f"--init {config.init!r} corrects the heuristic itself; with --base-policy it would count the base "
            "twice: start from a policy trained with --base-policy, or drop --init"
        )
    with open(config_path, "w") as f:
        json.dump(asdict(config), f, indent=1)

    done_before = 0 if checkpoint is None else checkpoint.num_timesteps
    raw = training_vec_env(config, os.path.join(out, "monitor", done_before_tag(checkpoint)))
    eval_raw = evaluation_vec_env(config)
    if checkpoint is not None:
        norm = checkpoint.meta["vecnormalize"]
        venv = VecNormalize(
            raw,
            norm_obs=bool(norm.get("norm_obs", True)),
            norm_reward=bool(norm.get("norm_reward", True)),
            clip_obs=float(norm.get("clip_obs", 10.0)),
            clip_reward=float(norm.get("clip_reward", 10.0)),
            gamma=float(norm.get("gamma", config.gamma)),
            epsilon=float(norm.get("epsilon", 1e-8)),
        )
        model = build_model(config, venv)
        try:
            restore_checkpoint(model, venv, checkpoint)
        except ValueError:
            venv.close()
            eval_raw.close()
            raise
        _drop_stale_best(out, done_before)
        logger.info("resuming from %s (%d steps)", checkpoint.path, done_before)
    else:
        venv = VecNormalize(raw, norm_obs=True, norm_reward=True, clip_obs=10.0, gamma=config.gamma)
        model = build_model(config, venv)
        if base is not None:
            _zero_correction(model, venv, base)
        if warm is not None:
            _init_from(model, venv, warm)
    eval_env = VecNormalize(eval_raw, norm_obs=True, norm_reward=False, training=False, clip_obs=10.0)
    # A resumed segment logs beside the first one (SB3 would truncate progress.csv).
    log_dir = os.path.join(out, "logs", *(() if checkpoint is None else (f"resumed_{done_before}",)))
    model.set_logger(configure(log_dir, ["csv", "tensorboard"]))
    clock: dict = {}
    callbacks = [
        _clock_callback(clock),
        _reward_term_callback(),
        *([_critic_warmup_callback(config.critic_warmup)] if config.critic_warmup > 0 else []),
        _checkpoint_callback(config, out),
        *([_record_callback(config, out, base)] if config.record_every > 0 else []),
    ]
    if config.eval_every > 0:
        callbacks.append(_evaluation_callback(config, out, eval_env, history, base))
    remaining = steps_to_run(config, done_before)
    if config.progress:
        callbacks.append(_progress_callback(remaining))
    start = time.perf_counter()
    interrupted = False
    callbacks.append(_interrupt_callback())
    try:
        model.learn(remaining, callback=CallbackList(callbacks), reset_num_timesteps=checkpoint is None)
    except KeyboardInterrupt:  # Ctrl-C / SIGINT: keep what was learnt (the policy of the last update)
        interrupted = True
    except Exception:
        if not interrupts.interrupted():  # else a Ctrl-C an extension turned into another error
            raise
        interrupted = True
    interrupted = interrupted or interrupts.interrupted()  # also one an extension swallowed
    if interrupted:
        logger.warning("interrupted at %d steps: saving the current policy", model.num_timesteps)
    end = time.perf_counter()
    wall = end - start
    save_checkpoint(model, venv, config, checkpoint_path(out, model.num_timesteps))
    save_policy(model, os.path.join(out, POLICY_FILE), policy_meta(config, venv, model), base=base)
    try:
        learning_curve(out, os.path.join(out, "learning_curve.png"))
    except (OSError, ValueError) as err:  # a plot is not worth failing a finished run
        logger.warning("learning curve not drawn: %s", err)
    summary = {
        "config": asdict(config),
        "command_line": command_line,
        "timesteps_done": int(model.num_timesteps),
        "wall_time_s": wall,
        "fps": (model.num_timesteps - done_before) / wall if wall > 0 else 0.0,
        # From the first rollout on (the envs built and reset first: a one-time cost).
        "fps_collecting": (model.num_timesteps - clock["steps"]) / (end - clock["start"]) if clock else 0.0,
        "interrupted": interrupted,
        "resumed_from": None if checkpoint is None else done_before,
    }
    with open(os.path.join(out, "train.json"), "w") as f:
        json.dump(summary, f, indent=1)
    venv.close()
    eval_env.close()
    return summary


def done_before_tag(checkpoint: Checkpoint | None) -> str:
    """Return the monitor file prefix of a run segment (resumed segments do not overwrite)."""
    return "r0_" if checkpoint is None else f"r{checkpoint.num_timesteps}_"
