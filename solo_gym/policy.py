"""Footstep policy files, the inference side: load one and run it with numpy (no torch).

A policy file (``policy.zip``, written by :func:`agents.policy.save_policy`) holds arrays and JSON
only (nothing in it is pickled, so reading a shared file runs no code):

- ``solo_gym_policy.json``: base variant (``controller``), observation name and size, action
  size and ``footstep_scale`` (metres per action unit), whether it expects the foothold map
  (``foothold_map``), the env or stack settings it was trained with (``env``, e.g.
  ``{"k_feedback": 0.16}``), the observation normalisation (mean, variance, clip), how it was
  trained;
- ``solo_gym_actor.npz``: the actor's layers (the mean of the Gaussian policy), float64,
  ``w0, b0, w1, b1, ...`` (input to output);
- for a policy trained on top of another one, that base policy's meta and actor under ``base/``
  (and its own base under ``base/base/``, and so on): the file carries everything it runs.

``Policy(obs)`` normalises the observation as the training's ``VecNormalize`` did, runs the MLP
(tanh hidden layers, linear output) and clips to [-1, 1]: the same numbers at every call. A
policy with a base returns ``clip(base(obs) + own(obs))``: its network learnt a correction of the
base's footstep residuals. ``policy.env_kwargs()`` gives the ``gym.make`` options of the env it
was trained for::

    env = gym.make(solo_gym.ENV_ID, controller=policy.controller, **policy.env_kwargs())

Training and writing policies (torch, stable-baselines3) is :mod:`agents.policy`'s.
"""

from __future__ import annotations

import io
import json
import math
import os
import zipfile
import zlib
from dataclasses import replace
from typing import Any

import numpy as np

from controllers.config import PlannerConfig, StackConfig
from solo_gym.footstep_obs import FOOTSTEP_SCALE

META_NAME = "solo_gym_policy.json"
ACTOR_NAME = "solo_gym_actor.npz"
POLICY_FILE = "policy.zip"
BASE_PREFIX = "base/"  # where a policy's base policy lies inside its file
FORMAT_VERSION = 1
# Metres per action unit of files that predate the field: the env's default, which they were trained with.
DEFAULT_FOOTSTEP_SCALE = FOOTSTEP_SCALE
# Stack settings a policy may have been trained with (its meta's "env"), as EpisodeSpec fields:
# k_feedback, seconds, the Raibert gain of the footstep heuristic (paper eq. 11).
POLICY_SETTINGS = ("k_feedback",)
# Errors of reading a damaged zip or npz (a CRC mismatch or a truncated member).
_READ_ERRORS = (zipfile.BadZipFile, zlib.error, EOFError, KeyError, OSError, ValueError)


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


def _flag(value: Any, key: str) -> bool:
    if not isinstance(value, bool):
        raise ValueError(f"{key} must be true or false, got {value!r}")
    return value


def _settings(value: Any) -> dict[str, float]:
    """Return a policy meta's ``env`` settings, checked: a JSON object of POLICY_SETTINGS names to numbers >= 0."""
    if not isinstance(value, dict):
        raise ValueError(f"env must be a JSON object of settings, got {type(value).__name__}")
    unknown = sorted(set(value) - set(POLICY_SETTINGS))
    if unknown:
        raise ValueError(f"unknown env settings {unknown}; known: {', '.join(POLICY_SETTINGS)}")
    out = {name: _number(value, name) for name in value}
    negative = {name: number for name, number in out.items() if number < 0}
    if negative:
        raise ValueError(f"env settings must be >= 0, got {negative}")
    return out


class Policy:
    """A deterministic footstep policy: ``policy(obs) -> action`` (8,) in [-1, 1].

    ``controller``: the MPC variant it was trained on; ``observation``/``obs_dim``: what it
    expects; ``footstep_scale``: metres per action unit; ``foothold_map``: whether it was trained
    with the foothold map; ``settings``: the stack settings it was trained with (names of
    :data:`POLICY_SETTINGS`); ``meta``: everything of ``solo_gym_policy.json``; ``base``: the
    policy whose actions this one corrects (None: it corrects the footstep heuristic itself).
    ValueError if the meta lacks a field, the weights do not chain, or weights or normalisation
    are not finite (or a variance is negative): a broken file is refused, not run.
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
            self.footstep_scale = _number(
                {"footstep_scale": meta.get("footstep_scale", DEFAULT_FOOTSTEP_SCALE)}, "footstep_scale"
            )
            self.foothold_map: bool = _flag(meta.get("foothold_map", False), "foothold_map")
            self.settings: dict[str, float] = _settings(meta.get("env", {}))
        except KeyError as err:
            raise ValueError(f"policy meta lacks {err.args[0]!r}") from None
        except (TypeError, ValueError) as err:
            raise ValueError(f"policy meta: {err}") from None
        if self.obs_dim < 1 or self.action_dim < 1:
            raise ValueError(f"policy meta: obs_dim and action_dim must be >= 1, got {self.obs_dim}, {self.action_dim}")
        if self.footstep_scale < 0:
            raise ValueError(f"policy meta: footstep_scale must be >= 0 metres, got {self.footstep_scale!r}")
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

    def spec_settings(self) -> dict[str, Any]:
        """Return the settings the policy was trained with as EpisodeSpec fields (``foothold_map``, ``k_feedback``)."""
        out: dict[str, Any] = dict(self.settings)
        if self.foothold_map:
            out["foothold_map"] = True
        return out

    def env_kwargs(self) -> dict[str, Any]:
        """Return the ``gym.make`` options (all but ``controller``) of the env the policy was trained for.

        The observation and footstep scale it was trained with, ``foothold_map=True`` if it expects
        the map (the env then needs a ``field``), and a ``stack_config`` (the paper's stack with
        the policy's settings) if it was trained with any.
        """
        kwargs: dict[str, Any] = {"observation": self.observation, "footstep_scale": self.footstep_scale}
        if self.foothold_map:
            kwargs["foothold_map"] = True
        if "k_feedback" in self.settings:
            planner = replace(PlannerConfig(), k_feedback=self.settings["k_feedback"])
            kwargs["stack_config"] = StackConfig(planner=planner)
        return kwargs

    def __repr__(self) -> str:
        on = "" if self.base is None else f", base={self.base!r}"
        return f"Policy(controller={self.controller!r}, kind={self.meta.get('kind')!r}, obs_dim={self.obs_dim}{on})"


def read_npz(data: bytes, what: str) -> dict[str, np.ndarray]:
    """Return the arrays of .npz bytes; ValueError naming ``what`` if they are damaged or hold objects."""
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as arrays:
            return {name: arrays[name] for name in arrays.files}
    except _READ_ERRORS as err:
        raise ValueError(f"{what} is not a readable .npz of plain arrays ({err})") from None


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


def read_actor(archive: zipfile.ZipFile, prefix: str, file: str) -> Policy:
    """Return the policy stored under ``prefix`` (``""``: the file's own) of an open policy file (with its bases)."""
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
        base = read_actor(archive, prefix + BASE_PREFIX, file)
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
        return read_actor(archive, "", file)
