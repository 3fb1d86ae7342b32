"""Footstep policies: a file format shared by imitation and PPO, and a numpy-only deterministic actor.

``policy.zip`` holds arrays and JSON only (nothing in it is pickled, so reading a shared file
runs no code):

- ``solo_gym_policy.json``: base variant (``controller``), observation name and size, action
  size and scale, the observation normalisation (mean, variance, clip), how it was trained;
- ``solo_gym_actor.npz``: the actor's layers (the mean of the Gaussian policy), float64,
  ``w0, b0, w1, b1, ...`` (input to output);
- ``solo_gym_warm_start.npz``: the rest of the stable-baselines3 policy's parameters, float32,
  under their ``state_dict`` names: ``log_std`` and the critic (``mlp_extractor.value_net.*``,
  ``value_net.*``), what a warm start needs beyond the actor;
- for a policy trained on top of another one (``solo-gym train --base-policy``), that base
  policy's meta and actor under ``base/`` (and its own base under ``base/base/``, and so on): the
  file carries everything it runs.

``Policy(obs)`` normalises the observation as the training's ``VecNormalize`` did, runs the MLP
(tanh hidden layers, linear output) and clips to [-1, 1]: the same numbers at every call. A
policy with a base returns ``clip(base(obs) + own(obs))``: its network learnt a correction of the
base's footstep residuals.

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
import math
import os
import zipfile
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import IO, Any

import numpy as np

logger = logging.getLogger(__name__)

RL_INSTALL_HINT = "pip install 'solo-gym[rl]'"
META_NAME = "solo_gym_policy.json"
ACTOR_NAME = "solo_gym_actor.npz"
WARM_START_NAME = "solo_gym_warm_start.npz"
POLICY_FILE = "policy.zip"
BASE_PREFIX = "base/"  # where a policy's base policy lies inside its file
FORMAT_VERSION = 1
# Members of stable-baselines3's own archives: pickled (data, *.pth), never read here.
SB3_MEMBERS = ("data", "policy.pth", "policy.optimizer.pth", "pytorch_variables.pth")
ACTOR_PREFIXES = ("mlp_extractor.policy_net.", "action_net.")  # SB3 names of the actor's parameters
CRITIC_PREFIXES = ("mlp_extractor.value_net.", "value_net.")
# Errors of reading a damaged zip or npz (a CRC mismatch or a truncated member).
_READ_ERRORS = (zipfile.BadZipFile, zlib.error, EOFError, KeyError, OSError, ValueError)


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


def _finite_array(name: str, value: Any, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """Return ``value`` as a float array; ValueError unless numeric, finite (and of ``shape``)."""
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be numbers, got {type(value).__name__}") from None
    if shape is not None and array.shape != shape:
        raise ValueError(f"{name} has shape {array.shape}, expected {shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} holds NaN or infinite values")
    return array


def _number(meta: dict[str, Any], key: str, positive: bool = False) -> float:
    value = meta[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{key} must be a finite number, got {value!r}")
    if positive and value <= 0:
        raise ValueError(f"{key} must be > 0, got {value!r}")
    return float(value)


class Policy:
    """A deterministic footstep policy: ``policy(obs) -> action`` (8,) in [-1, 1].

    ``controller``: the MPC variant it was trained on; ``observation``/``obs_dim``: what it
    expects; ``meta``: everything of ``solo_gym_policy.json``; ``base``: the policy whose
    actions this one corrects (None: it corrects the footstep heuristic itself). ValueError if
    the meta lacks a field, the weights do not chain, or weights or normalisation are not finite
    (or a variance is negative): a broken file is refused, not run.
    """

    def __init__(
        self, meta: dict[str, Any], layers: list[tuple[np.ndarray, np.ndarray]], base: Policy | None = None
    ) -> None:
        if not isinstance(meta, dict):
            raise ValueError(f"policy meta must be a JSON object, got {type(meta).__name__}")
        try:
            self.controller: str = str(meta["controller"])
            self.observation: str = str(meta["observation"])
            self.obs_dim = int(meta["obs_dim"])
            self.action_dim = int(meta["action_dim"])
            epsilon = _number(meta, "epsilon")
            self._clip = _number(meta, "clip_obs", positive=True)
        except KeyError as err:
            raise ValueError(f"policy meta lacks {err.args[0]!r}") from None
        except (TypeError, ValueError) as err:
            raise ValueError(f"policy meta: {err}") from None
        if self.obs_dim < 1 or self.action_dim < 1:
            raise ValueError(f"policy meta: obs_dim and action_dim must be >= 1, got {self.obs_dim}, {self.action_dim}")
        self.meta = dict(meta)
        self._mean = _finite_array("obs_mean", meta.get("obs_mean"), (self.obs_dim,))
        var = _finite_array("obs_var", meta.get("obs_var"), (self.obs_dim,))
        if np.any(var < 0) or epsilon < 0 or np.any(var + epsilon <= 0):
            raise ValueError("obs_var must be >= 0 (and obs_var + epsilon > 0): it is a variance")
        self._inv_std = 1.0 / np.sqrt(var + epsilon)
        if not layers:
            raise ValueError("a policy needs at least one layer")
        self.layers = []
        width = self.obs_dim
        for i, (w, b) in enumerate(layers):
            w = _finite_array(f"layer {i} weights", w)
            b = _finite_array(f"layer {i} biases", b)
            if w.ndim != 2 or w.shape[1] != width or b.shape != (w.shape[0],):
                what = "obs_dim" if i == 0 else f"layer {i - 1}'s outputs"
                raise ValueError(
                    f"policy normalisation/weights do not match: layer {i} has weights {w.shape} and biases "
                    f"{b.shape}, expected (n, {width}) and (n,) for {what} = {width}"
                )
            self.layers.append((w, b))
            width = w.shape[0]
        if width != self.action_dim:
            raise ValueError(f"policy output has {width} values, expected {self.action_dim}")
        if base is not None:
            base.check_env(self.controller, self.obs_dim)
        self.base = base

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """Return the action (action_dim,) for one observation (obs_dim,)."""
        obs = np.asarray(obs, dtype=float)
        if obs.shape != (self.obs_dim,):
            raise ValueError(
                f"this policy expects a {self.observation!r} observation of {self.obs_dim} values "
                f"(trained on the {self.controller!r} base), got shape {obs.shape}"
            )
        x = (obs - self._mean) * self._inv_std
        np.minimum(x, self._clip, out=x)  # in place: cheaper than np.clip on one small vector
        np.maximum(x, -self._clip, out=x)
        for w, b in self.layers[:-1]:
            x = np.tanh(w @ x + b)
        w, b = self.layers[-1]
        y = w @ x + b
        if self.base is not None:
            np.minimum(y, 1.0, out=y)  # the correction, clipped as the training env clipped it
            np.maximum(y, -1.0, out=y)
            y += self.base(obs)
        np.minimum(y, 1.0, out=y)
        np.maximum(y, -1.0, out=y)
        return y

    def check_env(self, controller: str, obs_dim: int) -> None:
        """Raise ValueError unless the policy fits an env of ``controller`` with ``obs_dim`` observations."""
        if controller != self.controller:
            raise ValueError(
                f"the policy was trained on the {self.controller!r} base, not {controller!r}; "
                f"run it with variant {self.controller!r}"
            )
        if obs_dim != self.obs_dim:
            raise ValueError(f"the policy expects {self.obs_dim} observation values, the env gives {obs_dim}")

    def __repr__(self) -> str:
        on = "" if self.base is None else f", base={self.base!r}"
        return f"Policy(controller={self.controller!r}, kind={self.meta.get('kind')!r}, obs_dim={self.obs_dim}{on})"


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


def read_npz(data: bytes, what: str) -> dict[str, np.ndarray]:
    """Return the arrays of .npz bytes; ValueError naming ``what`` if they are damaged or hold objects."""
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as arrays:
            return {name: arrays[name] for name in arrays.files}
    except _READ_ERRORS as err:
        raise ValueError(f"{what} is not a readable .npz of plain arrays ({err})") from None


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
    """Return ``meta`` with the format, normalisation defaults and base description of a policy file."""
    meta = {"format": FORMAT_VERSION, "epsilon": 1e-8, "clip_obs": 10.0, **meta}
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


def policy_path(path: str | os.PathLike) -> str:
    """Return the policy file of ``path`` (a policy.zip, or a directory holding one)."""
    path = os.fspath(path)
    if os.path.isdir(path):
        path = os.path.join(path, POLICY_FILE)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"no policy at {path!r}: expected a {POLICY_FILE} or a directory holding one")
    return path


def open_zip(file: str, what: str = "a solo-gym footstep policy") -> zipfile.ZipFile:
    """Open ``file`` as a zip; ValueError saying whether it is no zip at all or a damaged one."""
    try:
        return zipfile.ZipFile(file)
    except zipfile.BadZipFile:
        with open(file, "rb") as f:
            head = f.read(4)
        if head.startswith(b"PK"):
            raise ValueError(
                f"{file!r} is a truncated or corrupt zip (its end is missing or damaged); expected {what}"
            ) from None
        raise ValueError(f"{file!r} is not a zip file; expected {what} (a .zip)") from None


def read_member(archive: zipfile.ZipFile, name: str, file: str) -> bytes:
    """Return member ``name`` of ``archive``; ValueError if it is missing or damaged."""
    if name not in archive.namelist():
        raise ValueError(f"{file!r} lacks {name}")
    try:
        return archive.read(name)
    except _READ_ERRORS as err:
        raise ValueError(f"{file!r}: {name} is damaged, the zip is truncated or corrupt ({err})") from None


def _read_meta_of(archive: zipfile.ZipFile, prefix: str, file: str) -> dict[str, Any]:
    if prefix + META_NAME not in archive.namelist():
        if not prefix:
            raise ValueError(f"{file!r} is not a solo-gym footstep policy (no {META_NAME} inside)")
        raise ValueError(f"{file!r} lacks {prefix + META_NAME}")
    data = read_member(archive, prefix + META_NAME, file)
    try:
        meta = json.loads(data)
    except (UnicodeDecodeError, ValueError) as err:
        raise ValueError(f"{file!r}: {prefix + META_NAME} is not valid JSON ({err})") from None
    if not isinstance(meta, dict):
        raise ValueError(f"{file!r}: {prefix + META_NAME} must be a JSON object")
    if meta.get("format") != FORMAT_VERSION:
        raise ValueError(f"{file!r} has policy format {meta.get('format')!r}, this version reads {FORMAT_VERSION}")
    return meta


def _read_actor(archive: zipfile.ZipFile, prefix: str, file: str) -> Policy:
    """Return the policy stored under ``prefix`` of ``archive`` (with its bases)."""
    meta = _read_meta_of(archive, prefix, file)
    name = prefix + ACTOR_NAME
    arrays = read_npz(read_member(archive, name, file), f"{file!r}: {name}")
    n = len([k for k in arrays if k.startswith("w")])
    try:
        layers = [(arrays[f"w{i}"], arrays[f"b{i}"]) for i in range(n)]
    except KeyError as err:
        raise ValueError(f"{file!r}: {name} lacks the array {err.args[0]!r} (expected w0, b0, w1, b1, ...)") from None
    base = None
    if prefix + BASE_PREFIX + META_NAME in archive.namelist():
        base = _read_actor(archive, prefix + BASE_PREFIX, file)
    try:
        return Policy(meta, layers, base)
    except ValueError as err:
        where = f" ({prefix.rstrip('/')} policy)" if prefix else ""
        raise ValueError(f"{file!r}{where}: {err}") from None


def read_meta(path: str | os.PathLike) -> dict[str, Any]:
    """Return the ``solo_gym_policy.json`` of a policy file or directory.

    FileNotFoundError if there is none; ValueError naming the file if it is not a zip, a
    truncated or corrupt one, or not a solo-gym footstep policy.
    """
    file = policy_path(path)
    with open_zip(file) as archive:
        return _read_meta_of(archive, "", file)


def load_policy(path: str | os.PathLike | Policy) -> Policy:
    """Return the deterministic policy of a ``policy.zip`` or of a directory holding one (no torch needed).

    Errors as :func:`read_meta`, and ValueError for weights or normalisation that are not finite.
    """
    if isinstance(path, Policy):
        return path
    file = policy_path(path)
    with open_zip(file) as archive:
        return _read_actor(archive, "", file)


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
        policy = _read_actor(archive, "", file)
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
