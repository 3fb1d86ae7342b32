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
import traceback
from collections.abc import Callable, Sequence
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
        if seed is None or isinstance(seed, (int, np.integer)):
            seeds = [None if seed is None else int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"seed: expected {self.num_envs} seeds (one per env), got {len(seeds)}")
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
