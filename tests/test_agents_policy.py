"""Footstep policies: the file format, deterministic loading, fitting a known map, clear errors."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

from agents import load_policy  # noqa: E402
from agents.imitation import Dataset, fit_actor, new_model, normalisation, r_squared  # noqa: E402
from agents.policy import save_policy  # noqa: E402
from solo_gym.episodes import EpisodeSpec, Push  # noqa: E402
from solo_gym.footstep_obs import FOOTSTEP_OBS_DIM  # noqa: E402
from solo_gym.rollout import run_episode  # noqa: E402


def _meta(obs_mean, obs_var, controller="linear", obs_dim=FOOTSTEP_OBS_DIM):
    return {
        "kind": "test",
        "controller": controller,
        "observation": "footstep",
        "obs_dim": obs_dim,
        "action_dim": 8,
        "obs_mean": obs_mean,
        "obs_var": obs_var,
    }


_MAP = np.random.default_rng(123)
SCALES = _MAP.uniform(0.1, 3.0, FOOTSTEP_OBS_DIM)  # features of very different sizes
MIXING = _MAP.normal(size=(8, FOOTSTEP_OBS_DIM)) / np.sqrt(FOOTSTEP_OBS_DIM)


def _synthetic(n: int, seed: int) -> Dataset:
    """States of a known smooth map to residuals; 20 % of the labels are invalid (and 0)."""
    rng = np.random.default_rng(seed)
    z = rng.normal(size=(n, FOOTSTEP_OBS_DIM))
    obs = z * SCALES + 1.0
    labels = 0.8 * np.tanh(z @ MIXING.T)
    valid = rng.uniform(size=(n, 8)) < 0.8
    return Dataset(obs, np.where(valid, labels, 0.0), valid, np.zeros(n, int))


def test_behaviour_cloning_recovers_a_known_map(tmp_path):
    train = _synthetic(4000, 0)
    held_out = _synthetic(500, 1)  # the same map on fresh states
    model = new_model(seed=0)
    mean, var = normalisation(train.obs)
    losses = fit_actor(model, train, mean, var, epochs=40, seed=0)
    assert losses[-1] < 0.1 * losses[0]
    policy = save_policy(model, str(tmp_path / "policy.zip"), _meta(mean, var))
    assert r_squared(policy, held_out) > 0.9


def test_save_then_load_gives_identical_actions_and_matches_torch(tmp_path):
    import torch

    data = _synthetic(200, 3)
    model = new_model(seed=3)
    mean, var = normalisation(data.obs)
    fit_actor(model, data, mean, var, epochs=3, seed=3)
    trained = save_policy(model, str(tmp_path / "run" / "policy.zip"), _meta(mean, var))
    for source in (tmp_path / "run", tmp_path / "run" / "policy.zip"):
        loaded = load_policy(source)
        assert loaded.controller == "linear"
        for obs in data.obs[:20]:
            np.testing.assert_array_equal(loaded(obs), trained(obs))
            np.testing.assert_array_equal(loaded(obs), loaded(obs))
    x = torch.as_tensor(np.clip((data.obs[:5] - mean) / np.sqrt(var + 1e-8), -10, 10), dtype=torch.float32)
    with torch.no_grad():
        reference = model.policy.action_net(model.policy.mlp_extractor.forward_actor(x)).numpy().clip(-1, 1)
    np.testing.assert_allclose(np.array([trained(o) for o in data.obs[:5]]), reference, atol=1e-5)


def test_load_policy_of_a_missing_or_foreign_file_says_what_it_expected(tmp_path):
    with pytest.raises(FileNotFoundError, match="policy.zip"):
        load_policy(tmp_path)
    (tmp_path / "policy.zip").write_bytes(b"")
    import zipfile

    with zipfile.ZipFile(tmp_path / "policy.zip", "w") as archive:
        archive.writestr("data", "{}")
    with pytest.raises(ValueError, match="not a solo-gym footstep policy"):
        load_policy(tmp_path)


def _zero_policy(path, controller="linear", obs_dim=FOOTSTEP_OBS_DIM):
    model = new_model(seed=0, obs_dim=obs_dim)
    with __import__("torch").no_grad():
        model.policy.action_net.weight.zero_()
        model.policy.action_net.bias.zero_()
    return save_policy(model, str(path), _meta(np.zeros(obs_dim), np.ones(obs_dim), controller, obs_dim))


PUSH_SPEC = EpisodeSpec(seed=5, command="walk", duration=1.6, pushes=(Push(force=20.0, phase=2, cycle=2),))


def test_a_zero_policy_reproduces_the_paper_controller_episode(tmp_path):
    policy = _zero_policy(tmp_path / "zero.zip")
    plain = run_episode(PUSH_SPEC, "linear", keep_series=False)
    driven = run_episode(PUSH_SPEC, "linear", keep_series=False, policy=tmp_path / "zero.zip")
    assert driven.metrics == plain.metrics
    assert policy(np.ones(FOOTSTEP_OBS_DIM)).tolist() == [0.0] * 8


def test_a_policy_for_another_base_or_observation_size_is_refused(tmp_path):
    footsteps_policy = _zero_policy(tmp_path / "f.zip", controller="footsteps")
    with pytest.raises(ValueError, match="trained on the 'footsteps' base"):
        run_episode(PUSH_SPEC, "linear", policy=footsteps_policy)
    small = _zero_policy(tmp_path / "s.zip", obs_dim=30)
    with pytest.raises(ValueError, match="expects 30 observation values"):
        run_episode(PUSH_SPEC, "linear", policy=small)
    with pytest.raises(ValueError, match="observation of 30 values"):
        small(np.zeros(FOOTSTEP_OBS_DIM))


def test_gain_fit_recovers_a_pure_feedback_gain():
    from agents.evaluate import gain_fit
    from solo_gym.footstep_obs import FOOTSTEP_OBS_LAYOUT as L

    rng = np.random.default_rng(0)
    obs = rng.normal(scale=0.2, size=(300, FOOTSTEP_OBS_DIM))
    error = obs[:, L["base_linvel"]][:, :2] - obs[:, L["command"]][:, :2]
    actions = np.tile(0.16 * error / 0.05, 4)  # x, y per foot: k = 0.16 s on the instantaneous error
    fit = gain_fit(obs, actions)
    assert fit["instant"]["k"] == pytest.approx(0.16) and fit["instant"]["r2"] == pytest.approx(1.0)
    assert fit["gait_mean"]["r2"] < 0.5


def test_mcnemar_exact_p_values():
    from agents.evaluate import mcnemar_p

    assert mcnemar_p(0, 11) == pytest.approx(2 / 2**11)
    assert mcnemar_p(5, 2) == pytest.approx(58 / 128)
    assert mcnemar_p(3, 3) == 1.0 and mcnemar_p(0, 0) == 1.0


def test_rows_with_a_gain_and_paired_statistics_over_seeds(tmp_path):
    import json

    from agents.evaluate import paired_summary, parse_row

    assert parse_row("linear@k=0.16") == ("linear@k=0.16", "linear", None, 0.16)
    assert parse_row("footsteps") == ("footsteps", "footsteps", None, None)
    with pytest.raises(ValueError, match="VARIANT@k=SECONDS"):
        parse_row("linear@k=fast")
    # Two rows on the same 3 seeds: a push case each seed, and a straight RMSE 10 % higher for "b".
    records = []
    for seed in range(3):
        for row, survived, rmse in (("a", seed > 0, 0.040 + 0.001 * seed), ("b", True, 0.044 + 0.0011 * seed)):
            metrics = {"fell": not survived, "push_survived": survived}
            records.append({"row": row, "scenario": "push", "case": "30N-phase0", "seed": seed, "metrics": metrics})
            records.append(
                {"row": row, "scenario": "straight", "case": "default", "seed": seed, "metrics": {"rmse_vx": rmse}}
            )
    path = tmp_path / "r.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in records))
    text = paired_summary([str(path)], ["a"], [0, 1, 2])
    assert "| a | 0.667 ± 1.4 | 0.041 ± 0.0025 |" in text
    # b − a per seed: straight +0.004, +0.0041, +0.0042 (about +10 %); pushes: b survives one more.
    assert "| b | 0.333 ± 1.4 | 0.0041 ± 0.00025 (+10 %) * | 2/1/0/0 (p = 1) |" in text


def test_the_committed_policies_load_and_ppo_linear_carries_its_base():
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "agents" / "policies"
    policies = {d.name: load_policy(d) for d in sorted(root.iterdir()) if (d / "policy.zip").is_file()}
    assert {"bc_footsteps", "ppo_linear"} <= set(policies)
    obs = np.asarray(policies["bc_footsteps"].meta["obs_mean"])
    for name, policy in policies.items():
        assert policy.controller == "linear" and policy.obs_dim == FOOTSTEP_OBS_DIM, name
        assert (root / name / "MODEL_CARD.md").is_file() and (root / name / "policy.zip").stat().st_size < 2e6
        action = policy(obs)
        assert action.shape == (8,) and np.abs(action).max() <= 1.0
    # ppo_linear corrects dagger_forward: the very network of that committed policy is inside its file.
    base = policies["ppo_linear"].base
    assert base is not None and base.meta == policies["dagger_forward"].meta
    for (w, b), (w0, b0) in zip(base.layers, policies["dagger_forward"].layers, strict=True):
        np.testing.assert_array_equal(w, w0)
        np.testing.assert_array_equal(b, b0)


# --- the file holds arrays and JSON only; a broken one is refused with a clear error ----------------
def _members(path) -> set[str]:
    import zipfile

    with zipfile.ZipFile(path) as archive:
        return set(archive.namelist())


def test_a_policy_file_is_arrays_and_json_and_a_warm_start_restores_actor_log_std_and_critic(tmp_path):
    import torch

    from agents.policy import read_warm_start, restore_warm_start

    data = _synthetic(200, 4)
    model = new_model(seed=4)
    mean, var = normalisation(data.obs)
    fit_actor(model, data, mean, var, epochs=2, seed=4)
    with torch.no_grad():
        model.policy.log_std.fill_(-0.7)  # not the initial value: the warm start must carry it
    path = tmp_path / "policy.zip"
    save_policy(model, str(path), _meta(mean, var))
    assert _members(path) == {"solo_gym_policy.json", "solo_gym_actor.npz", "solo_gym_warm_start.npz"}
    warm = read_warm_start(path)
    assert set(warm.extra) == {"log_std", *(k for k in model.policy.state_dict() if "value" in k)}
    for critic in (True, False):
        fresh = new_model(seed=5)
        before = {k: v.clone() for k, v in fresh.policy.state_dict().items()}
        restored = restore_warm_start(fresh, path, critic=critic)
        assert ("value_net.weight" in restored) is critic and "log_std" in restored
        for name, value in fresh.policy.state_dict().items():
            expected = model.policy.state_dict()[name] if name in restored else before[name]
            assert torch.equal(value, expected), name
    np.testing.assert_array_equal(warm.policy.meta["obs_mean"], mean)


def test_the_committed_policies_and_checkpoint_hold_no_pickle():
    from pathlib import Path

    from agents.policy import read_warm_start
    from agents.ppo import read_checkpoint

    root = Path(__file__).resolve().parents[1] / "agents" / "policies"
    for folder in sorted(d for d in root.iterdir() if (d / "policy.zip").is_file()):
        members = _members(folder / "policy.zip")
        assert {"solo_gym_policy.json", "solo_gym_actor.npz", "solo_gym_warm_start.npz"} <= members, folder.name
        assert all(m.startswith("solo_gym_") or m.startswith("base/solo_gym_") for m in members), members
        assert set(read_warm_start(folder).extra) >= {"log_std", "value_net.weight"}
    assert not list(root.rglob("*.pkl")) and not list(root.rglob("ppo_*_steps.zip"))
    checkpoint = read_checkpoint(str(root / "ppo_linear" / "checkpoints" / "checkpoint_400000_steps.zip"))
    assert checkpoint.num_timesteps == 400_000 and checkpoint.meta["config"]["base_policy"].endswith("dagger_forward")
    # ppo_linear is that checkpoint's policy, exported: the same actor.
    actor = load_policy(root / "ppo_linear").layers
    names = ["mlp_extractor.policy_net.0.", "mlp_extractor.policy_net.2.", "action_net."]
    for (w, b), name in zip(actor, names, strict=True):
        np.testing.assert_array_equal(w, checkpoint.policy[name + "weight"])
        np.testing.assert_array_equal(b, checkpoint.policy[name + "bias"])
    assert {"exp_avg/log_std", "exp_avg_sq/value_net.bias"} <= set(checkpoint.optimizer)


def _policy_bytes(tmp_path, **changes) -> bytes:
    """A valid policy file's bytes, with ``changes`` to its meta or (w0=...) actor arrays."""
    import io
    import json
    import zipfile

    path = tmp_path / "valid.zip"
    _zero_policy(path)
    with zipfile.ZipFile(path) as archive:
        meta = json.loads(archive.read("solo_gym_policy.json"))
        actor = dict(np.load(io.BytesIO(archive.read("solo_gym_actor.npz"))))
    for key, value in changes.items():
        (actor if key in actor else meta)[key] = value
    buffer, arrays = io.BytesIO(), io.BytesIO()
    np.savez(arrays, **actor)
    with zipfile.ZipFile(buffer, "w") as archive:
        archive.writestr("solo_gym_policy.json", json.dumps(meta))
        archive.writestr("solo_gym_actor.npz", arrays.getvalue())
    return buffer.getvalue()


def _no_member(tmp_path) -> bytes:
    import io
    import zipfile

    buffer = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(_policy_bytes(tmp_path))) as source, zipfile.ZipFile(buffer, "w") as archive:
        archive.writestr("solo_gym_policy.json", source.read("solo_gym_policy.json"))
    return buffer.getvalue()


def _bad_weights():
    w = np.zeros((64, FOOTSTEP_OBS_DIM))
    w[3, 4] = np.nan
    return w


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda tmp: b"this is a text file, not a policy", "is not a zip file"),
        (lambda tmp: _policy_bytes(tmp)[:400], "truncated or corrupt zip"),
        (lambda tmp: _policy_bytes(tmp, w0=_bad_weights()), "layer 0 weights holds NaN or infinite values"),
        (lambda tmp: _policy_bytes(tmp, obs_mean=[float("inf")] * FOOTSTEP_OBS_DIM), "obs_mean holds NaN"),
        (lambda tmp: _policy_bytes(tmp, obs_var=[-1.0] * FOOTSTEP_OBS_DIM), "obs_var must be >= 0"),
        (lambda tmp: _policy_bytes(tmp, obs_var=[1.0] * 3), "obs_var has shape (3,)"),
        (lambda tmp: _policy_bytes(tmp, clip_obs=float("nan")), "clip_obs must be a finite number"),
        (_no_member, "lacks solo_gym_actor.npz"),
    ],
)
def test_a_broken_policy_file_is_refused_naming_the_file_and_what_is_wrong(tmp_path, make, message):
    from agents.policy import read_meta

    path = tmp_path / "policy.zip"
    path.write_bytes(make(tmp_path))
    with pytest.raises(ValueError, match="policy.zip") as err:
        load_policy(path)
    assert message in str(err.value)
    if message in ("is not a zip file", "truncated or corrupt zip"):
        with pytest.raises(ValueError, match=message):
            read_meta(tmp_path)


def test_a_corrupt_member_is_named(tmp_path):
    import zipfile

    path = tmp_path / "policy.zip"
    _zero_policy(path)
    data = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as archive:
        info = archive.getinfo("solo_gym_actor.npz")
    middle = info.header_offset + 30 + len(info.filename) + info.compress_size // 2
    data[middle] ^= 0xFF  # one flipped byte inside the compressed actor
    path.write_bytes(bytes(data))
    with pytest.raises(ValueError, match=r"solo_gym_actor\.npz"):
        load_policy(path)
