"""Footstep policies: the file format, deterministic loading, fitting a known map, clear errors."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

from agents import load_policy  # noqa: E402
from agents.imitation import Dataset, fit_actor, new_model, normalisation, r_squared  # noqa: E402
from agents.policy import save_policy  # noqa: E402
from solo_gym.episodes import EpisodeSpec, Push, run_episode  # noqa: E402
from solo_gym.footstep_obs import FOOTSTEP_OBS_DIM  # noqa: E402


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
