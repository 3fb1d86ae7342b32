"""A vector env of Solo12Env workers with a lean per-step protocol: one process per env, shared-memory batches.

``gymnasium.vector.AsyncVectorEnv`` runs generic bookkeeping in its workers and main process
around every step, on the critical path of each vector step (``scripts/bench_stack.py --rl``
measures it alone). :class:`SubprocVectorEnv` keeps the same API and results
(``gymnasium.vector.VectorEnv``, autoreset on the step after an episode ends, sub-env ``i`` seeded
``seed + i``) with less of it: actions, observations, rewards and the episode flags live in shared
memory, and a step sends one small message each way per env (the step command, then the env's
``info``, which ``lean_info=True`` keeps small).

    from solo_gym.vector import SubprocVectorEnv
    envs = SubprocVectorEnv([functools.partial(gym.make, ENV_ID, controller="linear", lean_info=True)] * 2)

Any env works; the env functions must pickle with the ``context``'s start method (``fork``, the
Linux default, needs nothing). An exception in a worker is raised again in the caller.
"""

from __future__ import annotations

import multiprocessing
import os
import traceback
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import CloudpickleWrapper, batch_space

_STEP, _RESET, _CALL, _CLOSE = "step", "reset", "call", "close"


def _shared(ctx, shape: tuple[int, ...], dtype: np.dtype):
    """Return a shared buffer for an array of ``shape`` and ``dtype`` (inherited or pickled to workers)."""
    return ctx.RawArray("b", max(1, int(np.prod(shape)) * np.dtype(dtype).itemsize))


def _view(buffer, shape: tuple[int, ...], dtype: np.dtype) -> np.ndarray:
    return np.frombuffer(buffer, dtype=dtype, count=int(np.prod(shape))).reshape(shape)


def _worker(index: int, env_fn: CloudpickleWrapper, conn, buffers: dict, layout: dict) -> None:
    """Run one env: answer each command on ``conn`` with (True, result) or (False, exception)."""
    # This env's row of each batch, as a (1, ...) view into the shared buffer.
    arrays = {name: _view(buffers[name], *layout[name])[index : index + 1] for name in buffers}
    env = None
    autoreset = False
    try:
        env = env_fn()
        while True:
            command, data = conn.recv()
            try:
                if command == _STEP:
                    if autoreset:  # the step after an episode ended starts the next one (NEXT_STEP)
                        obs, info = env.reset()
                        reward, terminated, truncated = 0.0, False, False
                    else:
                        obs, reward, terminated, truncated, info = env.step(arrays["actions"][0].copy())
                    autoreset = bool(terminated or truncated)
                    arrays["observations"][0] = obs
                    arrays["rewards"][...] = reward
                    arrays["terminated"][...] = terminated
                    arrays["truncated"][...] = truncated
                    conn.send((True, info))
                elif command == _RESET:
                    seed, options = data
                    obs, info = env.reset(seed=seed, options=options)
                    autoreset = False
                    arrays["observations"][0] = obs
                    conn.send((True, info))
                elif command == _CALL:
                    name, args, kwargs = data
                    attr = env.get_wrapper_attr(name)
                    conn.send((True, attr(*args, **kwargs) if callable(attr) else attr))
                elif command == _CLOSE:
                    env.close()
                    env = None
                    conn.send((True, None))
                    return
                else:
                    raise ValueError(f"unknown command {command!r}")
            except Exception as err:  # noqa: BLE001  (sent to the caller, which raises it)
                conn.send((False, _portable(err)))
    except (EOFError, KeyboardInterrupt):
        pass
    except Exception as err:  # noqa: BLE001  (the env could not be built)
        try:
            conn.send((False, _portable(err)))
        except (BrokenPipeError, EOFError):
            pass
    finally:
        if env is not None:
            env.close()
        conn.close()


def _portable(err: Exception) -> Exception:
    """Return ``err`` if it pickles, else a RuntimeError with its type, message and traceback."""
    import pickle

    try:
        pickle.dumps(err)
        return err
    except Exception:  # noqa: BLE001
        text = "".join(traceback.format_exception(type(err), err, err.__traceback__))
        return RuntimeError(f"{type(err).__name__}: {err}\n{text}")


def reset_seeds(seed: int | Sequence[int | None] | None, n_envs: int) -> list[int | None]:
    """Return each env's reset seed: ``seed + i`` for env ``i`` (None: unseeded), or ``seed[i]``."""
    if seed is None or isinstance(seed, (int, np.integer)):
        return [None if seed is None else int(seed) + i for i in range(n_envs)]
    seeds = list(seed)
    if len(seeds) != n_envs:
        raise ValueError(f"seed: expected {n_envs} seeds (one per env), got {len(seeds)}")
    return seeds


class SubprocVectorEnv(gym.vector.VectorEnv):
    """``num_envs = len(env_fns)`` envs, each in its own process, stepped in parallel (see the module docstring)."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, env_fns: Sequence[Callable[[], gym.Env]], context: str | None = None) -> None:
        self.closed = True  # until the workers run (a failed construction has nothing to close)
        env_fns = list(env_fns)
        if not env_fns:
            raise ValueError("env_fns must hold at least one env function, got none")
        if not all(callable(fn) for fn in env_fns):
            raise TypeError(f"env_fns must be callables returning envs, got {[type(fn).__name__ for fn in env_fns]}")
        probe = env_fns[0]()  # the spaces, as AsyncVectorEnv takes them
        self.single_observation_space = probe.observation_space
        self.single_action_space = probe.action_space
        self.metadata = {**probe.metadata, "autoreset_mode": AutoresetMode.NEXT_STEP}
        self.render_mode = probe.render_mode
        self.spec = probe.spec
        probe.close()
        self.num_envs = len(env_fns)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)

        ctx = multiprocessing.get_context(context)
        n = self.num_envs
        obs_space, act_space = self.single_observation_space, self.single_action_space
        if not isinstance(obs_space, gym.spaces.Box) or not isinstance(act_space, gym.spaces.Box):
            raise TypeError(
                "SubprocVectorEnv needs Box observation and action spaces, got "
                f"{type(obs_space).__name__} and {type(act_space).__name__}"
            )
        # Float actions travel as float64: the envs get the numbers given (as in a single env).
        act_dtype = np.float64 if np.issubdtype(act_space.dtype, np.floating) else act_space.dtype
        layout = {
            "actions": ((n, *act_space.shape), act_dtype),
            "observations": ((n, *obs_space.shape), obs_space.dtype),
            "rewards": ((n,), np.float64),
            "terminated": ((n,), np.bool_),
            "truncated": ((n,), np.bool_),
        }
        buffers = {name: _shared(ctx, *spec) for name, spec in layout.items()}
        self._arrays = {name: _view(buffers[name], *layout[name]) for name in layout}
        self._conns, self._procs = [], []
        for index, env_fn in enumerate(env_fns):
            parent, child = ctx.Pipe()
            proc = ctx.Process(
                target=_worker,
                name=f"SubprocVectorEnv-{index}",
                args=(index, CloudpickleWrapper(env_fn), child, buffers, layout),
                daemon=True,
            )
            proc.start()
            child.close()
            self._conns.append(parent)
            self._procs.append(proc)
        self.closed = False

    # ------------------------------------------------------------------ the VectorEnv API
    def reset(self, *, seed: int | Sequence[int | None] | None = None, options: dict[str, Any] | None = None):
        """Reset every env (env ``i`` with ``seed + i``, or ``seed[i]``); return (observations, infos)."""
        seeds = reset_seeds(seed, self.num_envs)
        infos = self._gather([(_RESET, (s, options)) for s in seeds])
        return self._arrays["observations"].copy(), infos

    def step(self, actions):
        """Step every env with its row of ``actions``; return batched (obs, rewards, terminated, truncated, infos)."""
        if np.iscomplexobj(actions):  # the cast would drop their imaginary parts without a word
            raise TypeError(f"actions must be real numbers, got complex values of dtype {np.asarray(actions).dtype}")
        actions = np.asarray(actions, dtype=self._arrays["actions"].dtype)
        expected = self._arrays["actions"].shape
        if actions.shape != expected:
            raise ValueError(f"actions: expected shape {expected} (one row per env), got {actions.shape}")
        self._arrays["actions"][...] = actions
        infos = self._gather([(_STEP, None)] * self.num_envs)
        a = self._arrays
        return a["observations"].copy(), a["rewards"].copy(), a["terminated"].copy(), a["truncated"].copy(), infos

    def call(self, name: str, *args, **kwargs) -> tuple:
        """Return each env's ``name(*args, **kwargs)`` (or attribute ``name``), in env order."""
        return tuple(self._replies([(_CALL, (name, args, kwargs))] * self.num_envs))

    def close_extras(self, **kwargs) -> None:
        """Close the envs and stop their processes."""
        for conn, proc in zip(self._conns, self._procs, strict=True):
            if proc.is_alive():
                try:
                    conn.send((_CLOSE, None))
                    conn.recv()
                except (BrokenPipeError, EOFError, OSError):
                    pass
        for conn, proc in zip(self._conns, self._procs, strict=True):
            proc.join(timeout=10)
            if proc.is_alive():
                proc.terminate()
                proc.join()
            conn.close()

    # ------------------------------------------------------------------ messages
    def _replies(self, messages: list) -> list:
        """Send message i to env i, wait for every reply; raise the first worker error after all replied."""
        if self.closed:
            raise RuntimeError("SubprocVectorEnv is closed")
        for conn, message in zip(self._conns, messages, strict=True):
            conn.send(message)
        results, error = [], None
        for index, conn in enumerate(self._conns):
            try:
                ok, payload = conn.recv()
            except EOFError:
                ok, payload = False, RuntimeError(f"worker {index} ended (exit code {self._procs[index].exitcode})")
            if not ok and error is None:
                error = (index, payload)
            results.append(payload if ok else None)
        if error is not None:
            index, err = error
            raise err from RuntimeError(f"raised in SubprocVectorEnv worker {index}")
        return results

    def _gather(self, messages: list) -> dict:
        infos: dict = {}
        for index, info in enumerate(self._replies(messages)):
            infos = self._add_info(infos, info, index)
        return infos


class NativeVectorEnv(gym.vector.VectorEnv):
    """``n_envs`` native Solo12Envs in this process, their stacks' ticks run in one native call per step.

    Each vector step validates every row of ``actions`` (a bad row: ``ValueError`` naming the
    env, nothing stepped), opens each env's step in Python (push, commands, the noise drawn) and
    hands its native part -- the residual, the plant's step opened, physics, tick blocks and the
    MPC period, linear or DDP, the step closed and the state read -- at once to a C++ thread pool
    of ``threads`` threads running them with the GIL released (``controllers.native.stack.
    StepPool``; they start on the first env's while the next ones' steps open), and closes
    each env's step in Python (observation, reward, ``info``) as soon as its ticks are done,
    while the pool runs the others' (the calling thread is one of the pool's, running ticks
    between two closings). The envs whose episode ended restart meanwhile: the
    settling before a gait starts is MuJoCo stepping, which releases the GIL, so a reset runs
    beside the others' ticks (several on ``threads`` Python threads), and :meth:`step_each` lets a
    caller restart an env (:meth:`reset_at`, a new world) as soon as its step is closed. An env
    whose step is not one native call (a ``measurement_hook``, a user's ``foothold_source``, a plug-in
    MPC variant) steps in Python in the same call, while the pool runs the others'.

    Thread safety: every env owns its MuJoCo data (``Physics``), its stack's pinocchio data and
    OSQP/DDP workspaces; the pinocchio model they share is immutable, and no pool thread touches
    a Python object. A numerical breakdown of one env's stack ends that env's episode
    (``info["error"]``, termination ``"controller_error"``) while the others go on; a ValueError
    raised inside env ``i``'s step is raised after the call as ``ValueError("env i: ...")``, the
    other envs' steps done and env ``i`` left mid-step (as its own ``step`` leaves it when it raises).
    The vector env itself is not thread-safe: step it from one thread at a time.

    ``common`` are Solo12Env options for every env (a controller is required; ``backend`` is
    ``"native"``), ``env_kwargs`` (a list of ``n_envs`` dicts) per env on top of them. Env ``i``
    is seeded ``seed + i`` by ``reset(seed=seed)``; autoreset is Gymnasium's default (the step
    after an episode ends resets that env and returns its first observation, reward 0);
    ``autoreset_mode="disabled"``: never (the caller restarts an ended env with :meth:`reset_at`,
    e.g. with a new world: SB3's same-step reset in ``agents.native_vec``).
    ``threads``: None takes ``min(n_envs, os.cpu_count())``; more threads than cores are allowed.
    ``max_episode_steps``: each episode truncated after that many steps (as Gymnasium's TimeLimit
    around each env), ``info["termination"] = "time_limit"`` unless it ended otherwise.

    It is the registered vector entry point, what ``gym.make_vec(ENV_ID, num_envs=N,
    controller=...)`` builds by default (``num_envs`` is ``n_envs`` under the name it passes);
    ``vectorization_mode="sync"`` or ``"async"`` gives Gymnasium's vector envs of ``gym.make``
    envs (joint targets, the Python backend, wrappers).

    Needs the native build (``pip install -e .``); :class:`SubprocVectorEnv` works without it.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        n_envs: int | None = None,
        threads: int | None = None,
        env_kwargs: Sequence[dict[str, Any]] | None = None,
        *,
        num_envs: int | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        max_episode_steps: int | None = None,
        **common: Any,
    ) -> None:
        self.closed = True  # until built (a failed construction has nothing to close)
        self._pool = None
        from controllers.native import stack as native_stack
        from solo_gym import native

        if not native.AVAILABLE:
            raise ImportError(
                f"NativeVectorEnv needs the native backend, which is not built ({native.IMPORT_ERROR}); build it "
                "with `pip install -e .` (needs g++ and cmake; scripts/dev.sh does it), or use "
                'solo_gym.vector.SubprocVectorEnv or gym.make_vec(..., vectorization_mode="sync"), which work '
                "without it"
            )
        from solo_gym.env import Solo12Env
        from solo_gym.validation import check_int

        if n_envs is None or num_envs is not None:  # gym.make_vec passes num_envs
            if n_envs is not None and n_envs != num_envs:
                raise ValueError(f"n_envs={n_envs} and num_envs={num_envs}: give one (the same)")
            n_envs = num_envs
        if n_envs is None:
            raise TypeError("NativeVectorEnv needs n_envs (or num_envs)")
        n_envs = check_int(n_envs, "n_envs", low=1)
        modes = (AutoresetMode.NEXT_STEP, AutoresetMode.DISABLED)
        given = autoreset_mode
        if isinstance(given, str):  # "NextStep" / "next_step", "Disabled" / "disabled"
            autoreset_mode = {m.value.lower(): m for m in modes} | {m.name.lower(): m for m in modes}
            autoreset_mode = autoreset_mode.get(given.lower())
        if autoreset_mode not in modes:
            raise ValueError(f"autoreset_mode: expected one of {[m.value for m in modes]}, got {given!r}")
        if threads is None:
            threads = min(n_envs, os.cpu_count() or 1)
        threads = check_int(threads, "threads", low=1)
        if max_episode_steps is not None:
            max_episode_steps = check_int(max_episode_steps, "max_episode_steps", low=1)
        self._max_steps = max_episode_steps
        self._elapsed = np.zeros(n_envs, dtype=np.int64)
        if env_kwargs is None:
            env_kwargs = [{}] * n_envs
        env_kwargs = list(env_kwargs)
        if len(env_kwargs) != n_envs or not all(isinstance(kw, Mapping) for kw in env_kwargs):
            raise ValueError(f"env_kwargs: expected a list of {n_envs} dicts (one per env), got {env_kwargs!r:.200}")
        self._common = dict(common)
        self._make = Solo12Env
        self.envs = [self._build(i, kw) for i, kw in enumerate(env_kwargs)]
        first = self.envs[0]
        for i, env in enumerate(self.envs):
            self._check_spaces(i, env, first)
        self.num_envs = n_envs
        self.single_observation_space = first.observation_space
        self.single_action_space = first.action_space
        self.observation_space = batch_space(self.single_observation_space, n_envs)
        self.action_space = batch_space(self.single_action_space, n_envs)
        self.metadata = {**first.metadata, "autoreset_mode": autoreset_mode}
        self.render_mode = None
        self._autoreset = np.zeros(n_envs, dtype=bool)
        self._resets = autoreset_mode == AutoresetMode.NEXT_STEP
        self._pool = native_stack.StepPool(threads)
        self._reset_threads: ThreadPoolExecutor | None = None
        self._in_pool: set[int] = set()
        self.closed = False

    @property
    def threads(self) -> int:
        """Threads of the pool."""
        return self._pool.threads

    # ------------------------------------------------------------------ the VectorEnv API
    def reset(self, *, seed: int | Sequence[int | None] | None = None, options: dict[str, Any] | None = None):
        """Reset every env (env ``i`` with ``seed + i``, or ``seed[i]``); return (observations, infos)."""
        self._check_open()
        seeds = reset_seeds(seed, self.num_envs)
        obs = np.empty(self.observation_space.shape, dtype=self.single_observation_space.dtype)
        infos: dict = {}
        resets = self._resets_of(range(self.num_envs), seeds, options)
        for i in range(self.num_envs):
            obs[i], info = resets[i].result()
            infos = self._add_info(infos, info, i)
        self._autoreset[:] = False
        self._elapsed[:] = 0
        return obs, infos

    def step(self, actions):
        """Step every env with its row of ``actions``; return batched (obs, rewards, terminated, truncated, infos)."""
        n = self.num_envs
        obs = np.empty(self.observation_space.shape, dtype=self.single_observation_space.dtype)
        rewards = np.zeros(n, dtype=np.float64)
        terminated = np.zeros(n, dtype=bool)
        truncated = np.zeros(n, dtype=bool)
        env_infos: list[dict | None] = [None] * n

        def take(i: int, obs_i, reward, term, trunc, info) -> None:
            obs[i], rewards[i], terminated[i], truncated[i], env_infos[i] = obs_i, reward, term, trunc, info

        self.step_each(actions, take)
        infos: dict = {}
        for i, info in enumerate(env_infos):
            if info is not None:
                infos = self._add_info(infos, info, i)
        return obs, rewards, terminated, truncated, infos

    def step_each(
        self,
        actions,
        on_step: Callable[[int, np.ndarray, float, bool, bool, dict], None],
        active: Sequence[bool] | np.ndarray | None = None,
    ) -> None:
        """Step every env with its row of ``actions``, calling ``on_step(i, obs, reward, terminated, truncated, info)``
        for each env as its step is done (in the order they finish, not by index).

        ``on_step`` runs in Python while the pool's threads run the other envs' steps: it may
        read env ``i`` and restart it with :meth:`reset_at` (the new episode's settle overlapping
        the others' ticks), nothing else of the envs. :meth:`step` collects the calls in arrays.
        An env whose step raised gets no call; the first error is raised after all others are done.
        An error of ``on_step`` is raised once every step is closed (no more calls after it).
        ``active``: one flag per env, the envs to step (None: all); the others are left as they
        are (no step, no restart, no call), their rows of ``actions`` unread.
        """
        self._check_open()
        idle = self._idle(active)
        actions = self._check_actions(actions, idle)
        failed_call: list[BaseException] = []

        def hand(i: int, *result) -> None:
            if not failed_call:
                try:
                    on_step(i, *result)
                except BaseException as err:  # noqa: BLE001  (raised after the other envs' steps are closed)
                    failed_call.append(err)

        pending: list = [None] * self.num_envs
        batch: list[int] = []  # the env of each pool task, in the order added
        python_steps: list[int] = []  # the envs whose ticks run in Python
        raised: list[Exception] = []
        errors: dict[int, str | None] = {}
        resets: dict[int, Future] = {}
        restarting: list[int] = []
        self._pool.open(self.num_envs)
        try:
            # Each env's step begun, and its ticks handed to the pool's threads at once when they
            # are one native call: the threads run them while the next envs' steps begin.
            for i, env in enumerate(self.envs):
                if i in idle:
                    continue
                if self._autoreset[i]:  # the step after an episode ended starts the next one
                    restarting.append(i)
                    continue
                pending[i] = p = env.begin_step(actions[i])
                task = env.pool_task(p)
                if task is not None:
                    self._pool.add(*task)
                    batch.append(i)
                    self._in_pool.add(i)
                elif p.ticks is not None:
                    python_steps.append(i)
            # While the pool runs: the others step in Python, the ended episodes restart, the
            # Python steps close.
            for i in python_steps:
                try:
                    errors[i] = self.envs[i].run_ticks(pending[i])
                except ValueError as err:
                    raised.append(ValueError(f"env {i}: {err}"))
                    pending[i] = None  # left mid-step, as the single env's step leaves it when it raises
            resets = self._resets_of(restarting)
            for i, p in enumerate(pending):
                if p is not None and i not in self._in_pool:
                    self._close_step(i, p, errors.get(i), hand)
            while done := self._pool.wait():
                for k, result in done:
                    i = batch[k]
                    self._in_pool.discard(i)
                    try:
                        error = pending[i].ticks.plant.ran(result)  # as the env's own run_ticks takes it
                    except (ValueError, RuntimeError) as err:  # left mid-step, as the single env's step leaves it
                        raised.append(type(err)(f"env {i}: {err}"))
                        continue
                    self._close_step(i, pending[i], error, hand)
            for i in restarting:
                obs_i, info = resets[i].result()
                self._autoreset[i] = False
                self._elapsed[i] = 0
                hand(i, obs_i, 0.0, False, False, info)
        finally:
            while self._pool.wait():  # an error above: the pool's envs done first
                pass
            for future in resets.values():  # and the resets
                future.exception()
            self._in_pool = set()
        if failed_call:
            raise failed_call[0]
        if raised:
            raise raised[0]

    def _resets_of(self, indices, seeds=None, options=None) -> dict[int, Future]:
        """Start ``envs[i].reset(seed=seeds[i], options=options)`` for each i; return their futures.

        Several run on ``threads`` Python threads: the settling before a gait starts is MuJoCo
        stepping, which releases the GIL, so they run beside each other and the pool's ticks.
        """
        indices = list(indices)
        seeds = [None] * self.num_envs if seeds is None else seeds
        out: dict[int, Future] = {}
        if len(indices) > 1 and self.threads > 1:
            if self._reset_threads is None:
                self._reset_threads = ThreadPoolExecutor(self.threads, thread_name_prefix="NativeVectorEnv-reset")
            for i in indices:
                out[i] = self._reset_threads.submit(self.envs[i].reset, seed=seeds[i], options=options)
            return out
        for i in indices:
            out[i] = Future()
            try:
                out[i].set_result(self.envs[i].reset(seed=seeds[i], options=options))
            except Exception as err:  # noqa: BLE001  (raised by result(), as a thread's)
                out[i].set_exception(err)
        return out

    def _close_step(self, i: int, pending, error: str | None, on_step) -> None:
        """Close env i's step after its ticks (observation, reward, info) and hand it to ``on_step``."""
        obs, reward, terminated, truncated, info = self.envs[i].end_step(pending, error)
        self._elapsed[i] += 1
        if self._max_steps is not None and self._elapsed[i] >= self._max_steps:
            # As Gymnasium's TimeLimit and solo_gym.env.TimeLimitTermination around the env.
            from solo_gym.env import TERMINATION_TIME_LIMIT

            if not (truncated or terminated) and info.get("termination") is None:
                info["termination"] = TERMINATION_TIME_LIMIT
            truncated = True
        if self._resets:
            self._autoreset[i] = terminated or truncated
        on_step(i, obs, reward, terminated, truncated, info)

    def reset_at(
        self,
        index: int,
        *,
        seed: int | None = None,
        options: dict[str, Any] | None = None,
        env_kwargs: dict[str, Any] | None = None,
    ) -> tuple[np.ndarray, dict]:
        """Reset env ``index`` alone (``Solo12Env.reset(seed=, options=)``); return its (observation, info).

        ``env_kwargs``: first rebuild it with ``common`` and these options instead of its own
        (what a reset cannot change: command limits, the foothold map, ...), the spaces
        unchanged; a new world (friction, payload, noise, ground) needs no rebuild: ``options``
        (``Solo12Env.reset``). With ``autoreset_mode="disabled"`` this is how an ended episode
        restarts.
        """
        self._check_open()
        index = int(index)
        if not 0 <= index < self.num_envs:
            raise ValueError(f"index: expected an env index in [0, {self.num_envs}), got {index}")
        if index in self._in_pool:
            raise RuntimeError(f"env {index} is stepping on the pool: reset it once its step is done (step_each)")
        if env_kwargs is not None:
            env = self._build(index, env_kwargs)
            self._check_spaces(index, env, self.envs[index])
            self.envs[index].close()
            self.envs[index] = env
        self._autoreset[index] = False
        self._elapsed[index] = 0
        return self.envs[index].reset(seed=seed, options=options)

    def call(self, name: str, *args, **kwargs) -> tuple:
        """Return each env's ``name(*args, **kwargs)`` (or attribute ``name``), in env order."""
        self._check_open()
        out = []
        for env in self.envs:
            attr = getattr(env, name)
            out.append(attr(*args, **kwargs) if callable(attr) else attr)
        return tuple(out)

    def close_extras(self, **kwargs) -> None:
        """Close the envs and join the pool's threads."""
        if self._pool is not None:
            self._pool.close()
        if getattr(self, "_reset_threads", None) is not None:
            self._reset_threads.shutdown()
        for env in getattr(self, "envs", ()):
            env.close()

    # ------------------------------------------------------------------ helpers
    def _build(self, i: int, kwargs: Mapping[str, Any]):
        options = {**self._common, **kwargs}
        if options.get("backend", "native") != "native":
            got = options["backend"]
            raise ValueError(
                f"env {i}: NativeVectorEnv runs backend='native' envs, got backend={got!r}; other backends: "
                'gym.make_vec(..., vectorization_mode="sync") or "async"'
            )
        if options.get("controller") is None:
            raise ValueError(
                f"env {i}: NativeVectorEnv needs a controller (one of the MPC variants), got none; joint-target "
                'envs: gym.make_vec(..., vectorization_mode="sync") or "async"'
            )
        options["backend"] = "native"
        return self._make(**options)

    @staticmethod
    def _check_spaces(i: int, env, first) -> None:
        if env.observation_space != first.observation_space or env.action_space != first.action_space:
            raise ValueError(f"env {i}: its spaces differ from the other envs' (observation or footstep options)")

    def _check_open(self) -> None:
        if self.closed:
            raise RuntimeError("NativeVectorEnv is closed")

    def _idle(self, active) -> set[int]:
        """Return the envs ``active`` (one flag per env, None: all) leaves out of a step."""
        if active is None:
            return set()
        flags = np.asarray(active)
        if flags.shape != (self.num_envs,) or flags.dtype != np.bool_:
            raise ValueError(f"active: expected {self.num_envs} booleans (one per env), got {active!r:.200}")
        return {int(i) for i in np.flatnonzero(~flags)}

    def _check_actions(self, actions, idle: set[int] = frozenset()) -> np.ndarray:
        """Return ``actions`` (n_envs, action_dim) float64, or raise ValueError naming the first bad env (of
        those not ``idle``)."""
        shape = self.action_space.shape
        try:
            complex_values = np.iscomplexobj(actions)
            arr = np.asarray(actions) if complex_values else np.asarray(actions, dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise ValueError(
                f"actions: expected a numeric array of shape {shape}, got {type(actions).__name__}"
            ) from err
        if arr.ndim != len(shape) or arr.shape[0] != shape[0]:
            raise ValueError(f"actions: expected shape {shape} (one row per env), got {arr.shape}")
        for i in range(shape[0]):
            if i in idle:
                continue
            if complex_values:  # the cast to float64 would drop imaginary parts without a word
                raise ValueError(f"env {i}: action must be real numbers, got complex values: {arr[i]!r}")
            if arr[i].shape != shape[1:]:
                raise ValueError(f"env {i}: action must have shape {shape[1:]}, got {arr[i].shape}")
            if not np.isfinite(arr[i]).all():
                raise ValueError(f"env {i}: action must be finite, got {arr[i].tolist()}")
        return arr
