"""Footstep policies: a file format shared by imitation and PPO, and a numpy-only deterministic actor.

``policy.zip`` is a stable-baselines3 PPO archive (``PPO.load`` reads it: PPO resumes or starts
from it) with two more members that make it self-describing and loadable without torch:

- ``solo_gym_policy.json``: base variant (``controller``), observation name and size, action
  size and scale, the observation normalisation (mean, variance, clip), how it was trained;
- ``solo_gym_actor.npz``: the actor's layers (the mean of the Gaussian policy), float64;
- for a policy trained on top of another one (``solo-gym train --base-policy``), that base
  policy's two members under ``base/`` (and its own base under ``base/base/``, and so on): the
  file carries everything it runs.

``Policy(obs)`` normalises the observation as the training's ``VecNormalize`` did, runs the MLP
(tanh hidden layers, linear output) and clips to [-1, 1]: the same numbers at every call. A
policy with a base returns ``clip(base(obs) + own(obs))``: its network learnt a correction of the
base's footstep residuals.
"""

from __future__ import annotations

import io
import json
import os
import zipfile
from typing import Any

import numpy as np

RL_INSTALL_HINT = "pip install 'solo-gym[rl]'"
META_NAME = "solo_gym_policy.json"
ACTOR_NAME = "solo_gym_actor.npz"
POLICY_FILE = "policy.zip"
BASE_PREFIX = "base/"  # where a policy's base policy lies inside its file
FORMAT_VERSION = 1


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


class Policy:
    """A deterministic footstep policy: ``policy(obs) -> action`` (8,) in [-1, 1].

    ``controller``: the MPC variant it was trained on; ``observation``/``obs_dim``: what it
    expects; ``meta``: everything of ``solo_gym_policy.json``; ``base``: the policy whose
    actions this one corrects (None: it corrects the footstep heuristic itself).
    """

    def __init__(
        self, meta: dict[str, Any], layers: list[tuple[np.ndarray, np.ndarray]], base: Policy | None = None
    ) -> None:
        self.meta = dict(meta)
        self.controller: str = meta["controller"]
        self.observation: str = meta["observation"]
        self.obs_dim = int(meta["obs_dim"])
        self.action_dim = int(meta["action_dim"])
        self._mean = np.asarray(meta["obs_mean"], dtype=float)
        self._inv_std = 1.0 / np.sqrt(np.asarray(meta["obs_var"], dtype=float) + float(meta["epsilon"]))
        self._clip = float(meta["clip_obs"])
        self.layers = [(np.asarray(w, dtype=float), np.asarray(b, dtype=float)) for w, b in layers]
        if self._mean.shape != (self.obs_dim,) or self.layers[0][0].shape[1] != self.obs_dim:
            raise ValueError(f"policy normalisation/weights do not match obs_dim={self.obs_dim}")
        if self.layers[-1][0].shape[0] != self.action_dim:
            raise ValueError(f"policy output has {self.layers[-1][0].shape[0]} values, expected {self.action_dim}")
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


def actor_layers(sb3_policy) -> list[tuple[np.ndarray, np.ndarray]]:
    """Return the actor's (weight, bias) pairs of an SB3 ActorCriticPolicy with tanh MLPs."""
    import torch

    if not isinstance(sb3_policy.activation_fn(), torch.nn.Tanh):
        raise ValueError("footstep policies use tanh hidden layers")
    linears = [m for m in sb3_policy.mlp_extractor.policy_net if isinstance(m, torch.nn.Linear)]
    linears.append(sb3_policy.action_net)
    return [(m.weight.detach().double().numpy().copy(), m.bias.detach().double().numpy().copy()) for m in linears]


def _actor_bytes(layers: list[tuple[np.ndarray, np.ndarray]]) -> bytes:
    buffer = io.BytesIO()
    np.savez(
        buffer, **{f"w{i}": w for i, (w, _) in enumerate(layers)}, **{f"b{i}": b for i, (_, b) in enumerate(layers)}
    )
    return buffer.getvalue()


def _write_actor(archive: zipfile.ZipFile, prefix: str, policy: Policy) -> None:
    """Write ``policy``'s meta and layers (and its bases, recursively) under ``prefix`` in ``archive``."""
    archive.writestr(prefix + META_NAME, json.dumps(policy.meta, indent=1, sort_keys=True))
    archive.writestr(prefix + ACTOR_NAME, _actor_bytes(policy.layers))
    if policy.base is not None:
        _write_actor(archive, prefix + BASE_PREFIX, policy.base)


def _read_actor(archive: zipfile.ZipFile, prefix: str, file: str) -> Policy:
    """Return the policy stored under ``prefix`` of ``archive`` (with its bases)."""
    meta = json.loads(archive.read(prefix + META_NAME))
    if meta.get("format") != FORMAT_VERSION:
        raise ValueError(f"{file!r} has policy format {meta.get('format')!r}, this version reads {FORMAT_VERSION}")
    arrays = np.load(io.BytesIO(archive.read(prefix + ACTOR_NAME)))
    n = len([k for k in arrays.files if k.startswith("w")])
    layers = [(arrays[f"w{i}"], arrays[f"b{i}"]) for i in range(n)]
    base = None
    if prefix + BASE_PREFIX + META_NAME in archive.namelist():
        base = _read_actor(archive, prefix + BASE_PREFIX, file)
    return Policy(meta, layers, base)


def save_policy(model, path: str, meta: dict[str, Any], base: Policy | None = None) -> Policy:
    """Write the SB3 ``model`` and ``meta`` (with obs_mean, obs_var) to ``path`` (a .zip); return its Policy.

    ``base``: the policy whose actions ``model`` corrects; it is stored inside the file.
    """
    meta = {"format": FORMAT_VERSION, "epsilon": 1e-8, "clip_obs": 10.0, **meta}
    for key in ("controller", "observation", "obs_dim", "action_dim", "obs_mean", "obs_var"):
        if key not in meta:
            raise ValueError(f"policy meta needs {key!r}")
    meta["obs_mean"] = [float(v) for v in meta["obs_mean"]]
    meta["obs_var"] = [float(v) for v in meta["obs_var"]]
    if base is not None:
        meta["base_policy"] = {"kind": base.meta.get("kind"), "controller": base.controller}
    policy = Policy(meta, actor_layers(model.policy), base)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    model.save(path)
    with zipfile.ZipFile(path, "a", compression=zipfile.ZIP_DEFLATED) as archive:
        _write_actor(archive, "", policy)
    return policy


def policy_path(path: str | os.PathLike) -> str:
    """Return the policy file of ``path`` (a policy.zip, or a directory holding one)."""
    path = os.fspath(path)
    if os.path.isdir(path):
        path = os.path.join(path, POLICY_FILE)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"no policy at {path!r}: expected a {POLICY_FILE} or a directory holding one")
    return path


def read_meta(path: str | os.PathLike) -> dict[str, Any]:
    """Return the ``solo_gym_policy.json`` of a policy file or directory."""
    file = policy_path(path)
    with zipfile.ZipFile(file) as archive:
        if META_NAME not in archive.namelist():
            raise ValueError(f"{file!r} is not a solo-gym footstep policy (no {META_NAME} inside)")
        return json.loads(archive.read(META_NAME))


def load_policy(path: str | os.PathLike | Policy) -> Policy:
    """Return the deterministic policy of a ``policy.zip`` or of a directory holding one (no torch needed)."""
    if isinstance(path, Policy):
        return path
    file = policy_path(path)
    read_meta(file)  # a clear error for a zip that is not a footstep policy
    with zipfile.ZipFile(file) as archive:
        return _read_actor(archive, "", file)
