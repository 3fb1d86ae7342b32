"""Benchmark of the learning side, in one run: env steps/s, policy inference, BC fit time, PPO fps.

- env steps/s of the joint-target env (no controller), the residual env (linear stack, default
  observation) and the residual env with the footstep observation and a policy choosing the
  residuals (what ``linear + bc`` costs), each the fastest of ``--repeats`` runs of ``--steps``;
- the policy's inference time per call and the footstep observation's build time (µs, wall clock
  and this process's CPU time; one call per MPC period);
- behaviour-cloning fit time on a data set (``--data``, an imitation ``data_round0.npz``; else
  synthetic states of the same size);
- PPO's vector env alone (random actions) on 1 and 2 workers (``--workers``), and the policy's
  torch forward that PPO's main process runs between two vector steps (µs per call, a batch of
  as many observations as the most workers, 2 by default);
- PPO training steps/s (env steps, updates included) on 1 and 2 workers, ``--ppo-steps`` each;
- ``--native-vector`` (alone), in the committed ``ppo_linear`` training configuration (robust
  episodes, its reward and base policy): env steps/s of PPO's batched native vector env
  (``train --envs 8 --threads T``, random actions) against T independent one-worker training
  envs in as many processes at once (``--steps`` each), and PPO training steps/s on it
  (``--ppo-steps``, updates included, from the first rollout on: the envs built and reset first,
  as the batched env alone, timed over as many steps), T = 1, 2, each the best of
  ``--repeats`` interleaved rounds;
- ``--step-times`` (alone): the distribution of that batched env's vector step time (median, p90,
  p99, max, ms) over ``--steps`` vector steps on 2 threads, the steps with an episode restart (a
  new world: friction, payload, noise, maybe a rebuilt env) apart from those without, the restart
  overlapping the other envs' ticks, against the restarts run after the batch (as before the
  pool reported its tasks as they finish; the same episodes, so the same steps restart: the
  paired ratio of their times); the envs stepped in turn; the same for plain autoresets of
  ``NativeVectorEnv`` (no world change; episodes of 1 to 1.7 s, one env restarting at a time); and
  on bumps with a new ground (the bumps of another seed) at every restart, taken in place by the
  reset against the env rebuilt for it (the same episodes: the paired ratio).
- ``--imitate`` (alone): imitation's collection, episodes/s of ``imitate --envs 8 --threads 2``
  (one batched native env, the footstep expert solved in its native step) against ``imitate
  --workers 2`` (processes, spawned and building their envs inside the timing, as imitate's;
  this process has built its first env before) on the same ``--episodes`` episodes of
  imitate's round 0 (the expert driving) and of a DAgger round (``dagger_forward`` driving the
  linear stack, the expert labelling), the data sets checked equal; each the best of
  ``--repeats`` interleaved rounds.

The machine it runs on is shared and noisy: compare ratios from one run.

Usage: python scripts/bench_agents.py [--policy DIR] [--data FILE] [--steps N] [--repeats R] [--ppo-steps N]
                                     [--workers 1,2]
       python scripts/bench_agents.py --native-vector [--steps N] [--ppo-steps N] [--repeats R]
       python scripts/bench_agents.py --step-times [--steps N]
       python scripts/bench_agents.py --imitate [--episodes N] [--repeats R]
"""

from __future__ import annotations

import argparse
import functools
import json
import tempfile
import time

import gymnasium as gym
import numpy as np

import solo_gym  # noqa: F401
from solo_gym.footstep_obs import FOOTSTEP_OBS_DIM, footstep_observation


def env_rate(steps: int, repeats: int, policy=None, **kwargs) -> float:
    """Return the best env steps/s over ``repeats`` runs of ``steps`` (episode restarts included)."""
    env = gym.make("solo_gym/Solo12-v0", visual_meshes=False, disable_env_checker=True, **kwargs)
    best = 0.0
    for r in range(repeats):
        obs, _ = env.reset(seed=r)
        zero = np.zeros(env.action_space.shape)
        start = time.perf_counter()
        for _ in range(steps):
            action = policy(obs) if policy is not None else zero
            obs, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                obs, _ = env.reset(seed=r)
        best = max(best, steps / (time.perf_counter() - start))
    env.close()
    return best


def vec_env_rate(venv, steps: int) -> float:
    """Return env steps/s of an SB3 vector env over ``steps`` vector steps of random actions."""
    rng = np.random.default_rng(0)
    venv.reset()
    for _ in range(10):
        venv.step(rng.uniform(-0.2, 0.2, (venv.num_envs, 8)))
    start = time.perf_counter()
    for _ in range(steps):
        venv.step(rng.uniform(-0.2, 0.2, (venv.num_envs, 8)))
    return steps * venv.num_envs / (time.perf_counter() - start)


# The NativeVectorEnv rows: the committed ppo_linear training configuration (robust episodes,
# its reward and base policy; agents/policies/ppo_linear/train_config.json), 8 envs.
VECTOR_N = 8
PPO_LINEAR = dict(
    controller="linear",
    randomisation="robust",
    reward="robust",
    base_policy="agents/policies/dagger_forward",
    gamma=0.98,
    learning_rate=1e-4,
    n_epochs=5,
    target_kl=0.03,
)


def _training_env_steps(args: tuple[int, int, object]) -> float:
    """Run ``steps`` steps of PPO's one-worker training env (random actions) after ``barrier``; return the seconds."""
    from agents.ppo import TrainConfig, training_vec_env

    seed, steps, barrier = args
    venv = training_vec_env(TrainConfig(timesteps=1, seed=seed, **PPO_LINEAR))
    rng = np.random.default_rng(seed)
    venv.reset()
    for _ in range(10):
        venv.step(rng.uniform(-0.2, 0.2, (1, 8)))
    barrier.wait()
    start = time.perf_counter()
    for _ in range(steps):
        venv.step(rng.uniform(-0.2, 0.2, (1, 8)))
    seconds = time.perf_counter() - start
    venv.close()
    return seconds


def native_vector_rates(steps: int, ppo_steps: int, repeats: int = 1) -> dict[str, float]:
    """The batched env on T threads against T training-env processes at once, and PPO on it (env steps/s).

    Each the best of ``repeats`` rounds, the rounds interleaved (the machine's speed moves).
    """
    import multiprocessing

    from agents.ppo import TrainConfig, train, training_vec_env

    best: dict[str, float] = {}
    ctx = multiprocessing.get_context("spawn")
    tmp = tempfile.mkdtemp(prefix="bench_native_vector_")
    for r in range(repeats):
        for threads in (1, 2):
            with ctx.Manager() as manager:
                barrier = manager.Barrier(threads)
                with ctx.Pool(threads) as pool:
                    seconds = pool.map(_training_env_steps, [(1000 * i, steps, barrier) for i in range(threads)])
            processes = threads * steps / max(seconds)
            venv = training_vec_env(TrainConfig(timesteps=1, envs=VECTOR_N, threads=threads, **PPO_LINEAR))
            vector = vec_env_rate(venv, max(10, ppo_steps // VECTOR_N))  # as many steps as PPO's
            venv.close()
            n_steps = max(16, ppo_steps // VECTOR_N)
            config = TrainConfig(
                timesteps=n_steps * VECTOR_N,
                envs=VECTOR_N,
                threads=threads,
                n_steps=n_steps,
                batch_size=min(256, n_steps * VECTOR_N),
                eval_every=0,
                checkpoint_every=10**9,
                progress=False,
                **PPO_LINEAR,
            )
            # From its first rollout on: the batched env alone is timed built and reset, as here.
            ppo = train(config, f"{tmp}/ppo{threads}_{r}")["fps_collecting"]
            for key, value in (
                (f"training_env_processes_steps_per_s_{threads}", processes),
                (f"native_vector_env_{VECTOR_N}_envs_steps_per_s_{threads}_threads", vector),
                (f"ppo_on_native_vector_steps_per_s_{threads}_threads", ppo),
            ):
                best[key] = max(best.get(key, 0.0), value)
    out: dict[str, float] = {"repeats": repeats}
    for threads in (1, 2):
        processes = best[f"training_env_processes_steps_per_s_{threads}"]
        vector = best[f"native_vector_env_{VECTOR_N}_envs_steps_per_s_{threads}_threads"]
        ppo = best[f"ppo_on_native_vector_steps_per_s_{threads}_threads"]
        out[f"training_env_processes_steps_per_s_{threads}"] = processes
        out[f"native_vector_env_{VECTOR_N}_envs_steps_per_s_{threads}_threads"] = vector
        out[f"native_vector_over_processes_{threads}"] = vector / processes
        out[f"ppo_on_native_vector_steps_per_s_{threads}_threads"] = ppo
        out[f"ppo_over_native_vector_{threads}"] = ppo / vector
    return out


def _percentiles(seconds: list[float]) -> dict[str, float]:
    ms = np.asarray(seconds) * 1e3
    if not len(ms):
        return {"n": 0}
    q = np.percentile(ms, [50, 90, 99])
    return {"n": len(ms), "median": q[0], "p90": q[1], "p99": q[2], "max": float(ms.max())}


def _timed_steps(steppers: dict, n_envs: int, steps: int) -> dict[str, dict]:
    """Time ``steps`` calls of each ``step(actions) -> restarted`` of ``steppers``, interleaved (each
    vector step of one, then of the next, in turn: the machine's speed moves alike for all); return
    each one's step times split by whether the step restarted an env, and the raw times."""
    rng = np.random.default_rng(0)
    names = list(steppers)
    times = {name: [] for name in names}
    restarted = {name: [] for name in names}
    for k in range(steps):
        actions = rng.uniform(-0.2, 0.2, (n_envs, 8))
        for name in names[k % len(names) :] + names[: k % len(names)]:
            start = time.perf_counter()
            restarts = steppers[name](actions)
            times[name].append(time.perf_counter() - start)
            restarted[name].append(bool(restarts))
    out = {}
    for name in names:
        t, r = np.array(times[name]), np.array(restarted[name])
        out[name] = {"no_restart": _percentiles(t[~r]), "restart": _percentiles(t[r]), "_times": t, "_restarted": r}
    return out


def step_time_distribution(steps: int, threads: int = 2) -> dict[str, object]:
    """The batched env's vector step times (ms), with and without restarts (see the module docstring)."""
    from agents.ppo import TrainConfig, batched_env
    from solo_gym.vector import NativeVectorEnv

    config = TrainConfig(timesteps=1, envs=VECTOR_N, threads=threads, **PPO_LINEAR)
    seeds = [1000 * i for i in range(VECTOR_N)]
    overlapped, after = batched_env(config, seeds), batched_env(config, seeds)  # the same episodes
    overlapped.reset()
    after.reset()
    # The old order: every env's step closed first, then the ended ones restarted one by one, the
    # pool idle (the env's restart deferred to after its step_wait).
    restart, ended = after._restart, []

    def step_after(actions):
        after._restart = lambda i, episode=None: (ended.append(i), (after._last_obs[i], {}))[1]
        try:
            _, _, dones, _ = after.step(actions)
        finally:
            after._restart = restart
        for i in ended:
            _, after.reset_infos[i] = restart(i)
        ended.clear()
        return dones.any()

    # Plain autoresets (the same world), episodes of 1 to 1.7 s to restart often, one env at a time.
    vec = NativeVectorEnv(
        VECTOR_N,
        threads=threads,
        env_kwargs=[{"episode_duration": 1.0 + 0.1 * i} for i in range(VECTOR_N)],
        controller="linear",
        observation="footstep",
        lean_info=True,
    )
    vec.reset(seed=0)
    next_restarts = np.zeros(VECTOR_N, dtype=bool)  # Gymnasium's autoreset: the step after the end

    def step_plain(actions):
        restarts = next_restarts.any()
        _, _, terminated, truncated, _ = vec.step(actions)
        next_restarts[:] = terminated | truncated
        return restarts

    # A new ground at each restart (bumps of another seed, episodes of 1 to 1.7 s): taken in place
    # by the reset, or (as before grounds were reset options) the env rebuilt for it.
    bumpy = [
        NativeVectorEnv(
            VECTOR_N,
            threads=threads,
            env_kwargs=[{"episode_duration": 1.0 + 0.1 * i} for i in range(VECTOR_N)],
            autoreset_mode="disabled",
            controller="linear",
            observation="footstep",
            lean_info=True,
            terrain_height=0.02,
        )
        for _ in range(2)
    ]
    for env in bumpy:
        env.reset(seed=0)
    restarts_done = [0, 0]

    def new_ground(which: int):
        env = bumpy[which]

        def step(actions):
            ended = []

            def on_step(i, obs, reward, terminated, truncated, info):
                if terminated or truncated:
                    ended.append(i)
                    restarts_done[which] += 1
                    seed = 100 + restarts_done[which]
                    if which == 0:
                        env.reset_at(i, seed=seed, options={"terrain_seed": seed})
                    else:
                        kwargs = {"episode_duration": 1.0 + 0.1 * i, "terrain_height": 0.02, "terrain_seed": seed}
                        env.reset_at(i, seed=seed, env_kwargs=kwargs)

            env.step_each(actions, on_step)
            return bool(ended)

        return step

    timed = _timed_steps(
        {
            "new_world_restarts_overlapped": lambda actions: overlapped.step(actions)[2].any(),
            "new_world_restarts_after_batch": step_after,
            "same_world_autoresets": step_plain,
            "new_ground_restarts_in_place": new_ground(0),
            "new_ground_restarts_rebuilt": new_ground(1),
        },
        VECTOR_N,
        steps,
    )
    for env in (overlapped, after, vec, *bumpy):
        env.close()
    a, b = timed["new_world_restarts_overlapped"], timed["new_world_restarts_after_batch"]
    if np.array_equal(a["_restarted"], b["_restarted"]):  # the same episodes: the same steps restart
        ratio = a["_times"] / b["_times"]
        r = a["_restarted"]
        paired = {
            "restart_steps_median": float(np.median(ratio[r])) if r.any() else None,
            "no_restart_steps_median": float(np.median(ratio[~r])),
        }
    else:
        paired = None
    out: dict[str, object] = {"n_envs": VECTOR_N, "threads": threads}
    out |= {name: {k: v for k, v in d.items() if not k.startswith("_")} for name, d in timed.items()}
    out["overlapped_over_after_batch_paired"] = paired
    a, b = timed["new_ground_restarts_in_place"], timed["new_ground_restarts_rebuilt"]
    if np.array_equal(a["_restarted"], b["_restarted"]):
        r = a["_restarted"]
        out["in_place_over_rebuilt_paired"] = {
            "restart_steps_median": float(np.median(a["_times"][r] / b["_times"][r])) if r.any() else None,
            "no_restart_steps_median": float(np.median(a["_times"][~r] / b["_times"][~r])),
        }
    return out


def imitation_collection_rates(episodes: int, repeats: int = 1) -> dict[str, object]:
    """Return episodes/s of imitation's collection on 2 workers and on 8 batched envs on 2 threads."""
    from pathlib import Path

    from agents import load_policy
    from agents.imitation import _episodes, collect

    dagger = load_policy(Path(__file__).resolve().parents[1] / "agents" / "policies" / "dagger_forward")
    rounds = {"expert": ("footsteps", None, 0), "dagger": ("linear", dagger, 2)}
    ways = {"workers_2": {"workers": 2}, "envs_8_threads_2": {"envs": 8, "threads": 2}}
    out: dict[str, object] = {"episodes": episodes}
    # This process builds its first envs before the timing, as imitate's validation collection
    # does before its rounds (the workers are spawned, and import and build, at every collection).
    collect(_episodes(1, 1, 0), "footsteps", envs=1, threads=1)
    for name, (base, policy, stream) in rounds.items():
        todo = _episodes(0, episodes, stream)
        best = dict.fromkeys(ways, 0.0)
        data = {}
        for _ in range(repeats):
            for way, options in ways.items():
                start = time.perf_counter()
                data[way] = collect(todo, base, policy, **options)
                best[way] = max(best[way], episodes / (time.perf_counter() - start))
        a, b = data.values()
        same = all(np.array_equal(getattr(a, f), getattr(b, f)) for f in ("obs", "labels", "valid", "episode"))
        out[name] = {
            **{f"{way}_episodes_per_s": rate for way, rate in best.items()},
            "envs_over_workers": best["envs_8_threads_2"] / best["workers_2"],
            "states": len(a),
            "same_data": bool(same),
        }
    return out


def per_call_us(fn, n: int, clock=time.perf_counter) -> float:
    """Return the fastest of 5 runs of n calls, microseconds per call (``clock``: wall or CPU time)."""
    best = np.inf
    for _ in range(5):
        start = clock()
        for _ in range(n):
            fn()
        best = min(best, (clock() - start) / n)
    return best * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--policy", help="a policy to run (default: an untrained one of the same shape)")
    parser.add_argument("--data", help="an imitation data set (.npz) to time the BC fit on")
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--ppo-steps", type=int, default=1024)
    parser.add_argument("--epochs", type=int, default=60)
    parser.add_argument("--workers", default="1,2", help="PPO's worker counts, comma-separated (default 1,2)")
    parser.add_argument("--native-vector", action="store_true", help="only the NativeVectorEnv rows (see above)")
    parser.add_argument("--step-times", action="store_true", help="only the vector step time distribution")
    parser.add_argument("--imitate", action="store_true", help="only imitation's collection rates (see above)")
    parser.add_argument("--episodes", type=int, default=16, help="--imitate: episodes collected each way")
    args = parser.parse_args()
    try:
        worker_counts = sorted({int(w) for w in args.workers.split(",")})
    except ValueError:
        parser.error(f"--workers expects comma-separated positive integers, got {args.workers!r}")
    if worker_counts[0] < 1:
        parser.error(f"--workers expects comma-separated positive integers, got {args.workers!r}")
    if args.imitate:
        print(json.dumps(imitation_collection_rates(args.episodes, args.repeats), indent=1))
        return
    if args.step_times:
        print(json.dumps(step_time_distribution(args.steps), indent=1))
        return
    if args.native_vector:
        print(json.dumps(native_vector_rates(args.steps, args.ppo_steps, args.repeats), indent=1))
        return

    from agents import load_policy
    from agents.imitation import Dataset, fit_actor, new_model, normalisation
    from agents.policy import save_policy

    tmp = tempfile.mkdtemp(prefix="bench_agents_")
    if args.policy:
        policy = load_policy(args.policy)
    else:
        model = new_model(seed=0)
        meta = {"kind": "untrained", "controller": "linear", "observation": "footstep", "obs_dim": FOOTSTEP_OBS_DIM}
        meta |= {"action_dim": 8, "obs_mean": np.zeros(FOOTSTEP_OBS_DIM), "obs_var": np.ones(FOOTSTEP_OBS_DIM)}
        policy = save_policy(model, f"{tmp}/policy.zip", meta)
    out: dict[str, float] = {}
    out["joint_target_env_steps_per_s"] = env_rate(args.steps, args.repeats)
    out["residual_env_steps_per_s"] = env_rate(args.steps, args.repeats, controller="linear")
    out["residual_env_footstep_obs_policy_steps_per_s"] = env_rate(
        args.steps, args.repeats, policy, controller="linear", observation="footstep"
    )

    env = gym.make("solo_gym/Solo12-v0", controller="linear", observation="footstep", visual_meshes=False)
    obs, _ = env.reset(seed=0)
    for _ in range(30):
        obs, *_ = env.step(np.zeros(8))
    stack, command = env.unwrapped.stack, np.array([0.3, 0.0, 0.0])
    out["policy_inference_us"] = per_call_us(lambda: policy(obs), 2000)
    out["footstep_observation_us"] = per_call_us(lambda: footstep_observation(stack, command, np.zeros(8)), 2000)
    # CPU time of this process only: what a call costs when the machine is shared.
    out["policy_inference_cpu_us"] = per_call_us(lambda: policy(obs), 2000, time.process_time)
    out["footstep_observation_cpu_us"] = per_call_us(
        lambda: footstep_observation(stack, command, np.zeros(8)), 2000, time.process_time
    )
    env.close()

    if args.data:
        data = Dataset.load(args.data)
    else:
        rng = np.random.default_rng(0)
        n = 30_000
        data = Dataset(
            rng.normal(size=(n, FOOTSTEP_OBS_DIM)), rng.uniform(-1, 1, (n, 8)), np.ones((n, 8), bool), np.zeros(n, int)
        )
    mean, var = normalisation(data.obs)
    start = time.perf_counter()
    fit_actor(new_model(seed=0), data, mean, var, epochs=args.epochs)
    out["bc_fit_s"] = time.perf_counter() - start
    out["bc_fit_states"] = len(data)
    out["bc_fit_epochs"] = args.epochs

    from agents.ppo import TrainConfig, build_model, train, training_vec_env

    # What PPO's rollout is made of: its vector env alone (random actions), then the policy's
    # torch forward that SB3's main process runs between two vector steps.
    for workers in worker_counts:
        venv = training_vec_env(TrainConfig(controller="linear", timesteps=1, workers=workers))
        out[f"training_vec_env_steps_per_s_{workers}_workers"] = vec_env_rate(venv, max(50, args.ppo_steps // 8))
        if workers == worker_counts[-1]:
            import torch

            torch.set_num_threads(1)  # as in training
            model = build_model(TrainConfig(controller="linear", timesteps=1), venv)
            batch = torch.zeros((workers, FOOTSTEP_OBS_DIM))
            with torch.no_grad():
                out["ppo_policy_forward_us"] = per_call_us(functools.partial(model.policy, batch), 500)
        venv.close()

    for workers in worker_counts:
        config = TrainConfig(
            controller="linear",
            timesteps=args.ppo_steps,
            workers=workers,
            n_steps=max(32, args.ppo_steps // (2 * workers)),
            eval_every=0,
            checkpoint_every=10**9,
            progress=False,
        )
        summary = train(config, f"{tmp}/ppo{workers}")
        out[f"ppo_steps_per_s_{workers}_workers"] = summary["fps"]
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
