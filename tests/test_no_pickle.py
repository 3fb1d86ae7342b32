"""Nothing a user hands in is unpickled: no unpickling load in the packages, and a pickled policy does not run.

A policy file, checkpoint or data set is arrays and JSON. The scan below reads the packages'
source (``ast``) for the calls that can unpickle: ``pickle``/``cloudpickle`` loads, an SB3
algorithm's or ``VecNormalize``'s ``load``, ``torch.load`` without ``weights_only=True`` and
``np.load(..., allow_pickle=True)``.
"""

from __future__ import annotations

import ast
import base64
import json
import pickle
import zipfile
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("solo_gym", "controllers", "agents")
PICKLE_MODULES = {"pickle", "_pickle", "cPickle", "cloudpickle", "dill", "joblib", "shelve", "marshal"}
PICKLE_FUNCTIONS = {"load", "loads", "Unpickler", "open", "read_pickle"}
# Classes whose ``load`` reads a stable-baselines3 archive (cloudpickle) or a pickled VecNormalize.
SB3_LOADERS = {
    "PPO", "A2C", "SAC", "TD3", "DQN", "DDPG", "HER", "TRPO", "TQC", "ARS", "QRDQN", "CrossQ", "RecurrentPPO",
    "MaskablePPO", "BaseAlgorithm", "OnPolicyAlgorithm", "OffPolicyAlgorithm", "VecNormalize", "BasePolicy",
    "ActorCriticPolicy",
}  # fmt: skip
SB3_FUNCTIONS = {"load_from_zip_file", "load_from_pkl", "json_to_data", "set_parameters", "load_replay_buffer"}


def _name(node: ast.AST) -> str | None:
    """Return the last name of ``a.b.c`` (``c``) or of a plain name."""
    if isinstance(node, ast.Attribute):
        return node.attr
    if isinstance(node, ast.Name):
        return node.id
    return None


def _keyword(call: ast.Call, name: str) -> ast.AST | None:
    return next((k.value for k in call.keywords if k.arg == name), None)


def _is_constant(node: ast.AST | None, value: bool) -> bool:
    return isinstance(node, ast.Constant) and node.value is value


def unpickling_calls(source: str) -> list[tuple[int, str]]:
    """Return (line, what) of every call in ``source`` that can unpickle a file."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] in PICKLE_MODULES:
            for alias in node.names:
                if alias.name in PICKLE_FUNCTIONS:
                    found.append((node.lineno, f"from {node.module} import {alias.name}"))
        if not isinstance(node, ast.Call):
            continue
        func = node.func
        called = _name(func)
        owner = _name(func.value) if isinstance(func, ast.Attribute) else None
        if owner in PICKLE_MODULES and called in PICKLE_FUNCTIONS:
            found.append((node.lineno, f"{owner}.{called}"))
        elif called == "read_pickle":
            found.append((node.lineno, "read_pickle"))
        elif called == "load" and owner in SB3_LOADERS:
            found.append((node.lineno, f"{owner}.load"))
        elif called in SB3_FUNCTIONS:
            found.append((node.lineno, called))
        elif called == "load" and owner in ("torch", "th"):
            if not _is_constant(_keyword(node, "weights_only"), True):
                found.append((node.lineno, "torch.load without weights_only=True"))
        elif called == "load" and owner in ("np", "numpy"):
            allow = _keyword(node, "allow_pickle")
            if allow is not None and not _is_constant(allow, False):
                found.append((node.lineno, "np.load with allow_pickle"))
    return found


@pytest.mark.parametrize(
    "snippet",
    [
        "import pickle\npickle.load(f)",
        "import cloudpickle\ncloudpickle.loads(b)",
        "from pickle import loads",
        "from stable_baselines3 import PPO\nPPO.load(path, device='cpu')",
        "sb3.PPO.load(path)",
        "VecNormalize.load(path, venv)",
        "torch.load(path)",
        "torch.load(path, weights_only=False)",
        "np.load(path, allow_pickle=True)",
        "numpy.load(path, allow_pickle=flag)",
        "model.set_parameters(path)",
        "pd.read_pickle(path)",
    ],
)
def test_the_scan_finds_each_kind_of_unpickling_load(snippet):
    assert unpickling_calls(snippet), snippet


def test_the_scan_lets_plain_loads_pass():
    safe = (
        "np.load(path)\nnp.load(path, allow_pickle=False)\ntorch.load(path, weights_only=True)\n"
        "json.load(f)\nRobotModel.load()\nDataset.load(path)\npickle.dumps(err)\ntomllib.load(f)"
    )
    assert unpickling_calls(safe) == []


def test_no_package_module_can_unpickle_a_file():
    found = []
    for package in PACKAGES:
        for file in sorted((ROOT / package).rglob("*.py")):
            for line, what in unpickling_calls(file.read_text()):
                found.append(f"{file.relative_to(ROOT)}:{line}: {what}")
    assert not found, "loads that can unpickle (and so run code from a file):\n" + "\n".join(found)


# --- a crafted policy file: stable-baselines3's archive with a pickled payload ---------------------
pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

from agents.imitation import new_model  # noqa: E402
from agents.policy import ACTOR_NAME, META_NAME, save_policy  # noqa: E402
from solo_gym.cli import main  # noqa: E402
from solo_gym.footstep_obs import FOOTSTEP_OBS_DIM  # noqa: E402


class _Payload:
    """Unpickling this creates ``marker`` (what a malicious file would do instead of something worse)."""

    def __init__(self, marker: Path) -> None:
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def _crafted_policy(folder: Path, marker: Path) -> Path:
    """Write a policy in the former format (SB3's archive plus the solo-gym members) whose ``data`` runs code."""
    folder.mkdir(parents=True)
    model = new_model(seed=0)
    meta = {
        "kind": "bc",
        "controller": "linear",
        "observation": "footstep",
        "obs_dim": FOOTSTEP_OBS_DIM,
        "action_dim": 8,
        "obs_mean": np.zeros(FOOTSTEP_OBS_DIM),
        "obs_var": np.ones(FOOTSTEP_OBS_DIM),
    }
    save_policy(model, str(folder / "ours.zip"), meta)
    model.save(str(folder / "sb3.zip"))  # stable-baselines3's own archive: data, policy.pth, ...
    with zipfile.ZipFile(folder / "sb3.zip") as sb3, zipfile.ZipFile(folder / "ours.zip") as ours:
        data = json.loads(sb3.read("data"))
        data["policy_class"][":serialized:"] = base64.b64encode(pickle.dumps(_Payload(marker))).decode()
        with zipfile.ZipFile(folder / "policy.zip", "w") as crafted:
            for name in sb3.namelist():
                crafted.writestr(name, json.dumps(data) if name == "data" else sb3.read(name))
            for name in (META_NAME, ACTOR_NAME):
                crafted.writestr(name, ours.read(name))
    (folder / "ours.zip").unlink()
    (folder / "sb3.zip").unlink()
    return folder / "policy.zip"


def _run(argv: list[str]):
    try:
        return main(argv)
    except BaseException as err:  # noqa: BLE001 - the old code failed in many ways after running the payload
        return err


def test_a_pickled_payload_in_a_policy_given_to_train_init_does_not_run(tmp_path, caplog):
    from agents import load_policy

    marker = tmp_path / "payload_ran"
    crafted = _crafted_policy(tmp_path / "crafted", marker)
    out = tmp_path / "run"
    argv = ["train", "--controller", "linear", "--timesteps", "32", "--n-steps", "32", "--eval-every", "0"]
    code = _run([*argv, "--no-progress", "--critic-warmup", "32", "--init", str(crafted), "--out", str(out)])
    assert not marker.exists(), "the pickled payload of the policy file ran"
    assert code == 0, code
    assert "are not read: they are pickled" in caplog.text and "data" in caplog.text
    # Its actor (the arrays) was the warm start: one update with the actor frozen keeps it.
    for (w, b), (w0, b0) in zip(load_policy(out).layers, load_policy(crafted).layers, strict=True):
        np.testing.assert_array_equal(w, w0)
        np.testing.assert_array_equal(b, b0)


def test_a_pickled_payload_in_a_policy_given_to_imitate_init_does_not_run(tmp_path):
    marker = tmp_path / "payload_ran"
    crafted = _crafted_policy(tmp_path / "crafted", marker)
    out = tmp_path / "run"
    argv = ["imitate", "--episodes", "1", "--dagger", "1", "--dagger-episodes", "1", "--epochs", "1"]
    code = _run([*argv, "--no-progress", "--init", str(crafted), "--out", str(out)])
    assert not marker.exists(), "the pickled payload of the policy file ran"
    assert code == 0, code
    with zipfile.ZipFile(out / "policy.zip") as archive:
        assert "data" not in archive.namelist()
