"""Footstep policies, the training side: writing policy files from stable-baselines3 models, warm starts.

``policy.zip`` holds arrays and JSON only (nothing in it is pickled, so reading a shared file
runs no code); :mod:`solo_gym.policy` reads it and runs it with numpy (:class:`Policy`,
:func:`load_policy`, re-exported here), and describes its JSON meta and actor. Written here:

- ``solo_gym_policy.json`` and ``solo_gym_actor.npz`` (:func:`save_policy`; the meta's defaults
  in :func:`policy_meta_defaults`);
- ``solo_gym_warm_start.npz``: the rest of the stable-baselines3 policy's parameters, float32,
  under their ``state_dict`` names: ``log_std`` and the critic (``mlp_extractor.value_net.*``,
  ``value_net.*``), what a warm start needs beyond the actor;
- for a policy trained on top of another one (``solo-gym train --base-policy``), that base
  policy's meta and actor under ``base/`` (and its own base under ``base/base/``, and so on): the
  file carries everything it runs.

A warm start (:func:`restore_warm_start`: ``solo-gym train --init``, ``solo-gym imitate --init``)
copies arrays of the file into a new SB3 model: the actor (mean network), ``log_std`` and, when
asked, the critic; the caller takes the observation normalisation statistics (``obs_mean``,
``obs_var``) from the meta. Files written by stable-baselines3's ``model.save`` (members
``data``, ``policy.pth``, ...) are never read: loading those unpickles them.
"""

from __future__ import annotations

import io
import json
import logging
import os
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from typing import IO, Any

import numpy as np

# The inference side (reading a file, running it with numpy) is solo_gym's, re-exported here.
from solo_gym.policy import (  # noqa: F401
    ACTOR_NAME,
    BASE_PREFIX,
    DEFAULT_FOOTSTEP_SCALE,
    FORMAT_VERSION,
    META_NAME,
    POLICY_FILE,
    Policy,
    load_policy,
    open_zip,
    policy_path,
    read_actor,
    read_member,
    read_meta,
    read_npz,
)

logger = logging.getLogger(__name__)

RL_INSTALL_HINT = "pip install 'solo-gym[rl]'"
WARM_START_NAME = "solo_gym_warm_start.npz"
# Members of stable-baselines3's own archives: pickled (data, *.pth), never read here.
SB3_MEMBERS = ("data", "policy.pth", "policy.optimizer.pth", "pytorch_variables.pth")
ACTOR_PREFIXES = ("mlp_extractor.policy_net.", "action_net.")  # SB3 names of the actor's parameters
CRITIC_PREFIXES = ("mlp_extractor.value_net.", "value_net.")


def require_rl() -> tuple[Any, Any]:
    """Return (torch, stable_baselines3), or raise ImportError saying how to install them."""
    try:
        import stable_baselines3
        import torch
    except ImportError as err:
        raise ImportError(
            f"training footstep policies needs torch and stable-baselines3 ({err}); install them with {RL_INSTALL_HINT}"
        ) from err
    return torch, stable_baselines3


def _actor_linears(sb3_policy) -> list[tuple[str, Any]]:
    """Return (state_dict prefix, torch Linear) of the actor's layers, input to output."""
    import torch

    if not isinstance(sb3_policy.activation_fn(), torch.nn.Tanh):
        raise ValueError("footstep policies use tanh hidden layers")
    linears = [
        (f"mlp_extractor.policy_net.{i}.", m)
        for i, m in enumerate(sb3_policy.mlp_extractor.policy_net)
        if isinstance(m, torch.nn.Linear)
    ]
    return [*linears, ("action_net.", sb3_policy.action_net)]


def actor_layers(sb3_policy) -> list[tuple[np.ndarray, np.ndarray]]:
    """Return the actor's (weight, bias) pairs of an SB3 ActorCriticPolicy with tanh MLPs."""
    return [
        (m.weight.detach().double().numpy().copy(), m.bias.detach().double().numpy().copy())
        for _, m in _actor_linears(sb3_policy)
    ]


def warm_start_arrays(sb3_policy) -> dict[str, np.ndarray]:
    """Return the SB3 policy's parameters other than the actor's (log_std, critic) by state_dict name."""
    return {
        name: value.detach().cpu().numpy().copy()
        for name, value in sb3_policy.state_dict().items()
        if not name.startswith(ACTOR_PREFIXES)
    }


def npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    """Return ``arrays`` as the bytes of an .npz file (plain arrays: no pickled objects)."""
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


def _actor_bytes(layers: list[tuple[np.ndarray, np.ndarray]]) -> bytes:
    weights = {f"w{i}": w for i, (w, _) in enumerate(layers)}
    return npz_bytes({**weights, **{f"b{i}": b for i, (_, b) in enumerate(layers)}})


def _write_actor(archive: zipfile.ZipFile, prefix: str, policy: Policy) -> None:
    """Write ``policy``'s meta and layers (and its bases, recursively) under ``prefix`` in ``archive``."""
    archive.writestr(prefix + META_NAME, json.dumps(policy.meta, indent=1, sort_keys=True))
    archive.writestr(prefix + ACTOR_NAME, _actor_bytes(policy.layers))
    if policy.base is not None:
        _write_actor(archive, prefix + BASE_PREFIX, policy.base)


def write_atomically(path: str, write: Callable[[IO[bytes]], None]) -> None:
    """Write a file with ``write(f)`` into a temporary file beside ``path``, then rename it there.

    A crash or Ctrl-C while writing leaves the previous file (or none), never a torn one.
    """
    directory = os.path.dirname(os.path.abspath(path))
    os.makedirs(directory, exist_ok=True)
    tmp = os.path.join(directory, f".{os.path.basename(path)}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def policy_meta_defaults(meta: dict[str, Any], base: Policy | None = None) -> dict[str, Any]:
    """Return ``meta`` with the format, normalisation and env defaults and base description of a policy file.

    Env defaults: the env's footstep scale, no foothold map, no changed stack settings (``env``:
    {}); a trainer that changed any records it in ``meta`` (see :class:`solo_gym.policy.Policy`).
    """
    defaults = {
        "format": FORMAT_VERSION,
        "epsilon": 1e-8,
        "clip_obs": 10.0,
        "footstep_scale": DEFAULT_FOOTSTEP_SCALE,
        "foothold_map": False,
        "env": {},
    }
    meta = {**defaults, **meta}
    for key in ("controller", "observation", "obs_dim", "action_dim", "obs_mean", "obs_var"):
        if key not in meta:
            raise ValueError(f"policy meta needs {key!r}")
    meta["obs_mean"] = [float(v) for v in meta["obs_mean"]]
    meta["obs_var"] = [float(v) for v in meta["obs_var"]]
    if base is not None:
        meta["base_policy"] = {"kind": base.meta.get("kind"), "controller": base.controller}
    return meta


def save_policy(model, path: str, meta: dict[str, Any], base: Policy | None = None) -> Policy:
    """Write the SB3 ``model``'s policy and ``meta`` (with obs_mean, obs_var) to ``path`` (a .zip); return its Policy.

    The file holds the actor, ``log_std`` and the critic as arrays (no pickle); it is written
    to a temporary file and renamed, so a crash leaves the previous file whole. ``base``: the
    policy whose actions ``model`` corrects; it is stored inside the file.
    """
    meta = policy_meta_defaults(meta, base)
    policy = Policy(meta, actor_layers(model.policy), base)
    extra = warm_start_arrays(model.policy)

    def write(f: IO[bytes]) -> None:
        with zipfile.ZipFile(f, "w", compression=zipfile.ZIP_DEFLATED) as archive:
            _write_actor(archive, "", policy)
            archive.writestr(WARM_START_NAME, npz_bytes(extra))

    write_atomically(path, write)
    return policy


@dataclass
class WarmStart:
    """What a policy file gives a new SB3 model: ``policy`` (meta, actor layers), ``extra`` arrays.

    ``extra``: ``log_std`` and the critic's parameters by SB3 state_dict name (empty for a file
    that has no ``solo_gym_warm_start.npz``).
    """

    file: str
    policy: Policy
    extra: dict[str, np.ndarray]


def read_warm_start(path: str | os.PathLike) -> WarmStart:
    """Read the arrays a warm start copies from a policy file (numpy only; nothing unpickled)."""
    file = policy_path(path)
    with open_zip(file) as archive:
        policy = read_actor(archive, "", file)
        names = archive.namelist()
        sb3 = [m for m in SB3_MEMBERS if m in names]
        if sb3:
            members = ", ".join(sb3)
            logger.warning("%r: its stable-baselines3 members (%s) are not read: they are pickled", file, members)
        extra: dict[str, np.ndarray] = {}
        if WARM_START_NAME in names:
            extra = read_npz(read_member(archive, WARM_START_NAME, file), f"{file!r}: {WARM_START_NAME}")
            for name, value in extra.items():
                if not np.issubdtype(value.dtype, np.number) or not np.all(np.isfinite(value)):
                    raise ValueError(f"{file!r}: {WARM_START_NAME} array {name!r} is not finite numbers")
        else:
            logger.warning(
                "%r has no %s: a warm start copies its actor and normalisation only (log_std and critic start fresh)",
                file,
                WARM_START_NAME,
            )
    return WarmStart(file, policy, extra)


def restore_warm_start(model, source: str | os.PathLike | WarmStart, critic: bool) -> list[str]:
    """Copy a policy file's arrays into the SB3 ``model``'s policy; return the state_dict names copied.

    Copied: the actor (mean network, from ``solo_gym_actor.npz``), ``log_std`` and, with
    ``critic``, the critic's layers (from ``solo_gym_warm_start.npz``, where present). Not
    copied: the optimiser state and the observation normalisation (``obs_mean``/``obs_var`` of
    ``warm.policy.meta``; the caller sets it) and a base policy the file carries (its own network
    is copied, the correction). ValueError if the file's shapes do not fit the model.
    """
    import torch

    warm = source if isinstance(source, WarmStart) else read_warm_start(source)
    own = model.policy.state_dict()
    state: dict[str, np.ndarray] = {}
    linears = _actor_linears(model.policy)
    if len(linears) != len(warm.policy.layers):
        raise ValueError(
            f"{warm.file!r} has an actor of {len(warm.policy.layers)} layers, the model {len(linears)}: "
            "another network architecture"
        )
    for (prefix, _), (w, b) in zip(linears, warm.policy.layers, strict=True):
        state[prefix + "weight"], state[prefix + "bias"] = w, b
    for name, value in warm.extra.items():
        if name == "log_std" or (critic and name.startswith(CRITIC_PREFIXES)):
            state[name] = value
    for name, value in state.items():
        if name not in own or tuple(own[name].shape) != value.shape:
            expected = "no such parameter" if name not in own else f"shape {tuple(own[name].shape)}"
            raise ValueError(f"{warm.file!r}: {name} has shape {value.shape}, the model has {expected}")
    with torch.no_grad():
        for name, value in state.items():
            own[name].copy_(torch.from_numpy(np.ascontiguousarray(value)).to(own[name].dtype))
    return sorted(state)
