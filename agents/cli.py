"""The learning subcommands of ``solo-gym``: ``imitate`` and ``train``.

:func:`add_subcommands` is the ``solo_gym.commands`` entry point ``learning`` (pyproject.toml):
the command line finds it in the installed metadata and never imports this package by name.

::

    solo-gym imitate --expert footsteps --controller linear --episodes N [--dagger R] --out DIR
                     [--workers W | --envs N [--threads T]]
    solo-gym train --controller V --timesteps N --out DIR [--seed K] [--workers W | --envs N [--threads T]]
                   [--init PATH] [--resume]

Both write ``DIR/policy.zip`` (load it with :func:`solo_gym.policy.load_policy`) and need the ``rl``
extra (``pip install 'solo-gym[rl]'``): without it they stop with exit code 1 and that hint.
"""

from __future__ import annotations

import json
import logging
import os
import time

from agents.envs import RANDOMISATIONS
from agents.rewards import REWARDS
from controllers.mpc import variant_names
from solo_gym.cli_args import non_negative_int, positive_float, positive_int

logger = logging.getLogger(__name__)

COLLECTION_ENVS = 8  # imitate's batched env when neither --workers nor --envs is given


def add_subcommands(sub, cli_error: type[Exception]) -> None:
    """Add ``imitate`` and ``train`` to the ``solo-gym`` subparsers ``sub``.

    ``cli_error(message, code)`` is the CLI's exception for errors reported without a traceback.
    """
    imitate = sub.add_parser("imitate", help="learn the footsteps MPC's foothold decisions (BC + DAgger)")
    imitate.add_argument("--expert", default="footsteps", choices=["footsteps"], help="the expert variant")
    imitate.add_argument("--controller", default="linear", choices=["linear", "nonlinear"], help="the learner's base")
    imitate.add_argument("--episodes", type=positive_int, required=True, help="expert episodes (randomised)")
    imitate.add_argument("--dagger", type=non_negative_int, default=0, help="DAgger rounds (default 0)")
    imitate.add_argument("--dagger-episodes", type=positive_int, help="episodes per DAgger round (default N/2)")
    imitate.add_argument("--out", required=True, metavar="DIR", help="output directory (a rerun reuses its data)")
    imitate.add_argument("--seed", type=non_negative_int, default=0, help="seed of the episodes and fit")
    imitate.add_argument(
        "--workers", type=positive_int, default=None, help="collection processes instead of --envs (same data)"
    )
    imitate.add_argument(
        "--envs",
        type=positive_int,
        default=None,
        help=f"collect on envs of one batched native env (same data; default {COLLECTION_ENVS} when the native "
        "backend is built and --workers is not given, else one process)",
    )
    imitate.add_argument("--threads", type=positive_int, default=None, help="C++ threads of --envs (default: cores)")
    imitate.add_argument("--epochs", type=positive_int, default=60, help="fitting epochs per round")
    imitate.add_argument("--init", metavar="PATH", help="continue DAgger from this policy (no expert round 0)")
    imitate.add_argument(
        "--randomisation", default="default", choices=list(RANDOMISATIONS), help="episodes of the DAgger rounds"
    )
    imitate.add_argument("--no-progress", action="store_true", help="no progress bars")
    imitate.set_defaults(handler=lambda a, p, argv: _cmd_imitate(a, argv, cli_error), subparser=imitate)

    train = sub.add_parser("train", help="residual PPO on the footstep heuristic of an MPC variant")
    train.add_argument("--controller", required=True, choices=variant_names(), help="the base MPC variant")
    train.add_argument("--timesteps", type=positive_int, required=True, help="env steps (20 ms each) to train")
    train.add_argument("--out", required=True, metavar="DIR", help="output directory")
    train.add_argument("--seed", type=non_negative_int, default=0, help="seed (episodes, network, sampling)")
    train.add_argument("--workers", type=positive_int, default=1, help="env processes (SubprocVecEnv when > 1)")
    train.add_argument(
        "--envs",
        type=positive_int,
        default=None,
        help="envs in one batched native vector env, stepped in one call per step (instead of --workers)",
    )
    train.add_argument(
        "--threads", type=positive_int, default=None, help="C++ threads of --envs (default: cores, at most envs)"
    )
    train.add_argument(
        "--backend",
        choices=("local", "ray"),
        default="local",
        help="ray: rollouts on --workers Ray actors of --envs envs each, the learner here",
    )
    train.add_argument("--address", default=None, help="with --backend ray: the cluster (HOST:PORT, ray://..., auto)")
    train.add_argument("--init", metavar="PATH", help="start from this policy (e.g. the imitation one)")
    train.add_argument(
        "--base-policy", metavar="PATH", help="learn a correction of this policy's residuals (zero = that policy)"
    )
    train.add_argument("--resume", action="store_true", help="continue from DIR's latest checkpoint")
    train.add_argument("--n-steps", type=positive_int, default=512, help="PPO rollout steps per worker")
    train.add_argument("--learning-rate", type=positive_float, default=3e-4, help="Adam step size (default 3e-4)")
    train.add_argument("--eval-every", type=non_negative_int, default=20_000, help="steps between evaluations")
    train.add_argument("--eval-episodes", type=positive_int, default=4, help="held-out evaluation episodes")
    train.add_argument("--checkpoint-every", type=positive_int, default=10_000, help="steps between checkpoints")
    train.add_argument("--batch-size", type=positive_int, default=128, help="PPO minibatch, >= 2 (default 128)")
    train.add_argument(
        "--randomisation",
        default="default",
        choices=list(RANDOMISATIONS),
        help="training distribution (agents/envs.py)",
    )
    train.add_argument("--reward", default="default", choices=list(REWARDS), help="reward weights (agents/rewards.py)")
    train.add_argument(
        "--critic-warmup", type=non_negative_int, default=0, help="first steps with the actor frozen (warm starts)"
    )
    train.add_argument(
        "--target-kl", type=positive_float, help="stop an update's epochs past this KL > 0 (default: none)"
    )
    train.add_argument(
        "--record-every",
        type=non_negative_int,
        default=0,
        metavar="N",
        help="every N env steps, record a held-out episode (push/30N-phase3) with the current policy to "
        "DIR/recordings/step_<steps>.rrd for the Rerun viewer (default 0: none)",
    )
    train.add_argument(
        "--record-keep",
        type=positive_int,
        default=5,
        metavar="K",
        help="recordings kept, the oldest removed (default 5)",
    )
    train.add_argument("--no-progress", action="store_true", help="no progress bar")
    train.set_defaults(handler=lambda a, p, argv: _cmd_train(a, argv, cli_error), subparser=train)


def _command_line(argv) -> str:
    return " ".join(["solo-gym", *argv])


def _cmd_imitate(args, argv, cli_error) -> int:
    try:
        from agents.imitation import ImitationConfig, imitate
        from agents.policy import require_rl

        require_rl()
    except ImportError as err:
        raise cli_error(str(err), 1) from None
    config = ImitationConfig(
        controller=args.controller,
        expert=args.expert,
        episodes=args.episodes,
        dagger=args.dagger,
        dagger_episodes=args.dagger_episodes,
        seed=args.seed,
        **_collection(args),
        threads=args.threads,
        epochs=args.epochs,
        init=args.init,
        randomisation=args.randomisation,
        progress=not args.no_progress,
    )
    _warn_workers(config.workers)
    if args.init is not None:  # before minutes of collection
        try:
            from agents.policy import load_policy

            load_policy(args.init)
        except (ValueError, FileNotFoundError) as err:
            raise cli_error(f"--init: {err}", 2) from None
    _writable(args.out, cli_error)
    start = time.perf_counter()
    try:
        summary = imitate(config, args.out)
    except (ValueError, FileNotFoundError) as err:
        raise cli_error(str(err), 2) from None
    summary["command_line"] = _command_line(argv)
    with open(os.path.join(args.out, "imitate.json"), "w") as f:
        json.dump(summary, f, indent=1)
    last = summary["rounds"][-1]
    print(
        f"{last['states']} labelled states, R² on held-out states {last['r2_validation']:.3f} "
        f"({time.perf_counter() - start:.0f} s). Policy: {os.path.join(args.out, 'policy.zip')}"
    )
    return 0


def _collection(args) -> dict[str, int]:
    """imitate's collection: ``--envs`` or ``--workers`` as given; neither: a batched native env when it runs here.

    Every path collects the same data. The batched env needs the native backend (and no
    ``SOLO_GYM_BACKEND=python``); without it, one process.
    """
    if args.envs is not None or args.workers is not None:
        return {"workers": args.workers or 1, "envs": args.envs or 0}
    from controllers.backend import backend_from_env, native_available

    native = native_available() and backend_from_env() in (None, "native")
    return {"workers": 1, "envs": COLLECTION_ENVS if native else 0}


def _cmd_train(args, argv, cli_error) -> int:
    try:
        from agents.policy import require_rl
        from agents.ppo import TrainConfig, check_config, train

        require_rl()
    except ImportError as err:
        raise cli_error(str(err), 1) from None
    _warn_workers(args.workers)
    config = TrainConfig(
        controller=args.controller,
        timesteps=args.timesteps,
        seed=args.seed,
        workers=args.workers,
        envs=args.envs or 0,
        threads=args.threads,
        backend=args.backend,
        address=args.address,
        init=args.init,
        n_steps=args.n_steps,
        learning_rate=args.learning_rate,
        eval_every=args.eval_every,
        eval_episodes=args.eval_episodes,
        checkpoint_every=args.checkpoint_every,
        progress=not args.no_progress,
        batch_size=args.batch_size,
        randomisation=args.randomisation,
        reward=args.reward,
        critic_warmup=args.critic_warmup,
        target_kl=args.target_kl,
        base_policy=args.base_policy,
        record_every=args.record_every,
        record_keep=args.record_keep,
    )
    try:
        check_config(config)  # before --out is created
    except ValueError as err:
        raise cli_error(str(err), 2) from None
    if config.record_every:
        from solo_gym import recorder

        if recorder.rr is None:
            raise cli_error(f"--record-every needs the Rerun extra: {recorder.INSTALL_HINT}", 1)
    _writable(args.out, cli_error)
    try:
        summary = train(config, args.out, resume=args.resume, command_line=_command_line(argv))
    except (ValueError, FileNotFoundError) as err:
        raise cli_error(str(err), 2) from None
    print(
        f"{summary['timesteps_done']} steps in {summary['wall_time_s']:.0f} s ({summary['fps']:.0f} steps/s). "
        f"Policy: {os.path.join(args.out, 'policy.zip')}"
    )
    if summary["interrupted"]:  # the outputs are written; the exit code still says it stopped early
        print("interrupted: the policy of the last update is saved; --resume continues from the last checkpoint")
        return 130
    return 0


def _warn_workers(workers: int) -> None:
    cores = os.cpu_count() or 1
    if workers > cores:
        logger.warning(
            "--workers %d is more than this machine's %d cores: the workers share them and run no faster",
            workers,
            cores,
        )


def _writable(out: str, cli_error) -> None:
    try:
        os.makedirs(out, exist_ok=True)
    except OSError as err:
        raise cli_error(f"--out {out!r} cannot be created: {err}", 2) from None
    if not os.access(out, os.W_OK):
        raise cli_error(f"--out {out!r} is not writable", 2)
