"""Residual PPO on the footstep heuristic of any MPC variant (``solo-gym train``), stable-baselines3.

Each worker plays randomised training episodes (:class:`agents.envs.RandomisedEnv`, seeded
``seed + 1000 · worker``) with the footstep observation and the named reward terms of
:mod:`agents.rewards`, under ``Monitor``; ``VecNormalize`` normalises observations and rewards
(``SubprocVecEnv`` over ``workers`` processes, ``DummyVecEnv`` for one). An ``EvalCallback``
plays fixed held-out episodes (their own seed stream); checkpoints (model + normalisation) every
``checkpoint_every`` steps let ``--resume`` continue; logs go to CSV and TensorBoard
(``DIR/logs``), with the mean of each reward term per rollout (``reward_terms/<name>``).
``--init PATH`` starts the actor (and normalisation) from a policy, e.g. the imitation one.
``--base-policy PATH`` trains a correction of that policy instead: the env applies
``clip(base(obs) + action)``, the residual penalty weighs the correction only, and the actor's
output layer starts at zero, so training starts exactly at the base policy and is anchored
there (a warm start of the actor itself is anchored at the plain heuristic, zero residual).
The saved policy carries its base (:mod:`agents.policy`).
Ctrl-C (SIGINT) stops early and still writes the outputs. At the end: ``DIR/policy.zip``
(:func:`agents.load_policy`), ``DIR/vecnormalize.pkl``, ``DIR/train.json`` and the learning
curve ``DIR/learning_curve.png``; a resumed segment logs to ``DIR/logs/resumed_<steps>``.
"""

from __future__ import annotations

import glob
import json
import logging
import os
import re
import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from agents.envs import RandomisedEnv, randomisation, sample_episode
from agents.imitation import NET_ARCH
from agents.policy import POLICY_FILE, read_meta, require_rl, save_policy
from agents.rewards import REWARD_TERMS, ResidualReward, reward_config
from solo_gym.footstep_obs import FOOTSTEP_OBS_DIM

logger = logging.getLogger(__name__)

EVAL_STREAM = 7_777  # seed stream of the held-out evaluation episodes


@dataclass(frozen=True)
class TrainConfig:
    """Settings of ``solo-gym train`` (PPO hyper-parameters included)."""

    controller: str = "linear"
    timesteps: int = 100_000
    seed: int = 0
    workers: int = 1
    init: str | None = None
    n_steps: int = 512  # rollout steps per worker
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
    from agents.policy import load_policy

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
    Monitor files ``{monitor_prefix}w{i}`` when a prefix is given."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    builders = [
        _make_train_env(config, config.seed + 1000 * i, None if monitor_prefix is None else f"{monitor_prefix}w{i}")
        for i in range(config.workers)
    ]
    if config.workers > 1:
        return SubprocVecEnv(builders, start_method="spawn")
    return DummyVecEnv(builders)


def _make_eval_env(config: TrainConfig):
    def build():
        from stable_baselines3.common.monitor import Monitor

        episodes = evaluation_episodes(config.seed, config.eval_episodes, config.randomisation)
        reward = ResidualReward(reward_config(config.reward))
        return Monitor(FixedEpisodesEnv(config.controller, episodes, reward=reward, base_policy=_base_policy(config)))

    return build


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


def _latest_checkpoint(out: str) -> tuple[str, str, int] | None:
    best = None
    for path in glob.glob(os.path.join(out, "checkpoints", "ppo_*_steps.zip")):
        match = re.search(r"ppo_(\d+)_steps\.zip$", path)
        if match:
            steps = int(match.group(1))
            norm = os.path.join(out, "checkpoints", f"ppo_vecnormalize_{steps}_steps.pkl")
            if os.path.isfile(norm) and (best is None or steps > best[2]):
                best = (path, norm, steps)
    return best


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


def build_model(config: TrainConfig, venv, tensorboard_log: str | None = None):
    """Return a new PPO model for ``venv`` with the footstep actor/critic."""
    _, sb3 = require_rl()
    policy_kwargs = {"net_arch": {"pi": list(NET_ARCH), "vf": list(NET_ARCH)}, "log_std_init": config.log_std_init}
    return sb3.PPO(
        "MlpPolicy",
        venv,
        n_steps=config.n_steps,
        batch_size=min(config.batch_size, config.n_steps * config.workers),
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


def _init_from(model, venv, path: str, controller: str) -> None:
    """Copy the actor (and the observation normalisation) of the policy at ``path``."""
    from stable_baselines3 import PPO

    from agents.policy import policy_path

    meta = read_meta(path)
    if meta["controller"] != controller or int(meta["obs_dim"]) != FOOTSTEP_OBS_DIM:
        raise ValueError(
            f"--init {path!r} was trained for the {meta['controller']!r} base with {meta['obs_dim']} observations; "
            f"this run needs {controller!r} with {FOOTSTEP_OBS_DIM}"
        )
    source = PPO.load(policy_path(path), device="cpu")
    state = {
        k: v for k, v in source.policy.state_dict().items() if not k.startswith(("value_net", "mlp_extractor.value"))
    }
    model.policy.load_state_dict(state, strict=False)
    venv.obs_rms.mean = np.asarray(meta["obs_mean"], dtype=float)
    venv.obs_rms.var = np.asarray(meta["obs_var"], dtype=float)
    venv.obs_rms.count = 1e4


def learning_curve(out: str, path: str) -> None:
    """Plot the episode returns of the monitors and the evaluations against timesteps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    rows = []
    for file in sorted(glob.glob(os.path.join(out, "monitor", "*.monitor.csv"))):
        with open(file) as f:
            lines = f.read().splitlines()[2:]
        for line in lines:
            r, length, t = line.split(",")[:3]
            rows.append((float(t), float(r), int(length)))
    if rows:
        rows.sort()
        returns = np.array([r for _, r, _ in rows])
        steps = np.cumsum([n for _, _, n in rows])
        window = max(1, min(50, len(returns) // 5))
        smooth = np.convolve(returns, np.ones(window) / window, mode="valid")
        ax.plot(steps, returns, ".", alpha=0.2, label="training episodes")
        ax.plot(steps[window - 1 :], smooth, label=f"mean of {window}")
    evaluations = os.path.join(out, "eval", "evaluations.npz")
    if os.path.isfile(evaluations):
        with np.load(evaluations) as data:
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


def train(config: TrainConfig, out: str, resume: bool = False, command_line: str = "") -> dict[str, Any]:
    """Train (or resume) residual PPO into ``out``; return the summary (also ``out/train.json``)."""
    torch, _ = require_rl()
    torch.set_num_threads(1)  # a small MLP: more threads only contend with the simulation
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback, EvalCallback
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    if config.controller not in ("linear", "nonlinear", "footsteps"):
        raise ValueError(f"unknown controller {config.controller!r}; valid: linear, nonlinear, footsteps")
    randomisation(config.randomisation)  # unknown names: ValueError before any env is built
    reward_config(config.reward)
    base = _base_policy(config)
    os.makedirs(os.path.join(out, "monitor"), exist_ok=True)
    config_path = os.path.join(out, "train_config.json")
    checkpoint = _latest_checkpoint(out) if resume else None
    if resume and checkpoint is None:
        raise FileNotFoundError(f"--resume: no checkpoint in {os.path.join(out, 'checkpoints')!r}")
    if resume and os.path.isfile(config_path):
        with open(config_path) as f:
            saved = json.load(f)
        if saved["controller"] != config.controller or saved["seed"] != config.seed:
            raise ValueError(f"--resume: {out!r} trains {saved['controller']!r} seed {saved['seed']}, not this run")
        if saved.get("base_policy") != config.base_policy:
            raise ValueError(
                f"--resume: {out!r} trains a correction of {saved.get('base_policy')!r}, "
                f"not of {config.base_policy!r} (--base-policy)"
            )
    if config.init and base is not None and "base_policy" not in read_meta(config.init):
        raise ValueError(
            f"--init {config.init!r} corrects the heuristic itself; with --base-policy it would count the base "
            "twice: start from a policy trained with --base-policy, or drop --init"
        )
    with open(config_path, "w") as f:
        json.dump(asdict(config), f, indent=1)

    raw = training_vec_env(config, os.path.join(out, "monitor", done_before_tag(checkpoint)))
    eval_raw = DummyVecEnv([_make_eval_env(config)])
    if checkpoint is not None:
        venv = VecNormalize.load(checkpoint[1], raw)
        model = PPO.load(checkpoint[0], env=venv, device="cpu")
        done_before = checkpoint[2]
        logger.info("resuming from %s (%d steps)", checkpoint[0], done_before)
    else:
        venv = VecNormalize(raw, norm_obs=True, norm_reward=True, clip_obs=10.0, gamma=config.gamma)
        model = build_model(config, venv)
        done_before = 0
        if base is not None:
            _zero_correction(model, venv, base)
        if config.init:
            _init_from(model, venv, config.init, config.controller)
    eval_env = VecNormalize(eval_raw, norm_obs=True, norm_reward=False, training=False, clip_obs=10.0)
    # A resumed segment logs beside the first one (SB3 would truncate progress.csv).
    log_dir = os.path.join(out, "logs", *(() if checkpoint is None else (f"resumed_{checkpoint[2]}",)))
    model.set_logger(configure(log_dir, ["csv", "tensorboard"]))
    n = config.workers
    callbacks = [
        _reward_term_callback(),
        *([_critic_warmup_callback(config.critic_warmup)] if config.critic_warmup > 0 else []),
        CheckpointCallback(
            save_freq=max(1, config.checkpoint_every // n),
            save_path=os.path.join(out, "checkpoints"),
            name_prefix="ppo",
            save_vecnormalize=True,
        ),
    ]
    if config.eval_every > 0:
        callbacks.append(
            EvalCallback(
                eval_env,
                n_eval_episodes=config.eval_episodes,
                eval_freq=max(1, config.eval_every // n),
                log_path=os.path.join(out, "eval"),
                best_model_save_path=os.path.join(out, "eval"),
                deterministic=True,
            )
        )
    remaining = max(0, config.timesteps - done_before)
    if config.progress:
        callbacks.append(_progress_callback(remaining))
    start = time.perf_counter()
    interrupted = False
    try:
        model.learn(remaining, callback=CallbackList(callbacks), reset_num_timesteps=checkpoint is None)
    except KeyboardInterrupt:  # Ctrl-C / SIGINT: keep what was learnt (the policy of the last update)
        interrupted = True
        logger.warning("interrupted at %d steps: saving the current policy", model.num_timesteps)
    wall = time.perf_counter() - start
    venv.save(os.path.join(out, "vecnormalize.pkl"))
    meta = {
        "kind": "ppo",
        "controller": config.controller,
        "observation": "footstep",
        "obs_dim": FOOTSTEP_OBS_DIM,
        "action_dim": 8,
        "obs_mean": venv.obs_rms.mean,
        "obs_var": venv.obs_rms.var,
        "epsilon": float(venv.epsilon),
        "clip_obs": float(venv.clip_obs),
        "footstep_scale": 0.05,
        "config": asdict(config),
        "timesteps": int(model.num_timesteps),
    }
    save_policy(model, os.path.join(out, POLICY_FILE), meta, base=base)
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
        "interrupted": interrupted,
        "resumed_from": None if checkpoint is None else checkpoint[2],
    }
    with open(os.path.join(out, "train.json"), "w") as f:
        json.dump(summary, f, indent=1)
    venv.close()
    eval_env.close()
    return summary


def done_before_tag(checkpoint) -> str:
    """Return the monitor file prefix of a run segment (resumed segments do not overwrite)."""
    return "r0_" if checkpoint is None else f"r{checkpoint[2]}_"
