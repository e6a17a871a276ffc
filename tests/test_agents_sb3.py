"""PPO and DQN from stable-baselines3 behind the evaluation API (chapter 10b, for context)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

pytest.importorskip("stable_baselines3")

from trustnav_core.agents.sb3 import SB3Agent, load_sb3, train_sb3  # noqa: E402


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    out = tmp_path_factory.mktemp("sb3")
    return {algo: train_sb3(algo, 256, 0, out, preset="smoke", max_steps=40) for algo in ("ppo", "dqn")}, out


@pytest.mark.parametrize("algo", ["ppo", "dqn"])
def test_sb3_agent_api_attacks_and_reload(trained, algo):
    from trustnav_core.attacks import Perturbation, fgsm, pgd
    from trustnav_core.experiments.evaluate import evaluate_lockstep

    agents, out = trained
    agent = agents[algo]
    obs = np.random.default_rng(0).uniform(size=(5, 363)).astype(np.float32)
    g = agent.action_distribution(obs)
    assert g.mean.shape == (5, 3) and torch.count_nonzero(g.cov) == 0
    torch.testing.assert_close(g.mean.sum(-1), torch.ones(5))
    assert [agent.act(o) for o in obs] == g.mean.argmax(-1).tolist()
    for adv in (fgsm(agent, obs, 0.05), pgd(agent, obs, 0.05, steps=3)):
        assert np.abs(adv - obs).max() <= 0.05 + 1e-6
    rows = evaluate_lockstep(agent, 2, 5, [Perturbation("none"), Perturbation("pgd", 0.05, steps=2)], max_steps=8)
    assert [r["perturbation"] for r in rows] == ["none", "pgd"] and all(r["steps"] >= 1 for r in rows)
    again = load_sb3(out / f"{algo}.zip", preset="smoke")
    torch.testing.assert_close(again.action_distribution(obs).mean, g.mean)


def test_sb3_bad_arguments(tmp_path):
    with pytest.raises(ValueError):
        train_sb3("a2c", 10)
    with pytest.raises(ValueError):
        train_sb3("ppo", 0)
    with pytest.raises(FileNotFoundError):
        load_sb3(tmp_path / "ppo.zip")
    with pytest.raises(ValueError):
        SB3Agent("sac", None, None)


def test_stored_sb3_only_under_its_own_key(tmp_path, monkeypatch):
    """The stored models are read back under exactly the key they were trained for, and equal the
    training bit for bit (weight digests); another budget, seed or code hash reads nothing."""
    from trustnav_core.agents import sb3
    from trustnav_core.manifest import read_manifest, state_digest

    manifest = sb3.store_sb3(tmp_path, ("ppo",), 128, 0, "smoke")
    assert manifest["key"] == sb3.sb3_key(("ppo",), 128, 0, "smoke") and read_manifest(tmp_path / "manifest.json") == manifest
    got = sb3.stored_sb3(tmp_path, ("ppo",), 128, 0, "smoke")
    assert state_digest(got["ppo"].model.policy) == manifest["state_digests"]["ppo"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["manifest.json", "ppo.pt"]  # weights only, no optimizer
    assert state_digest(sb3.train_sb3("ppo", 128, 0, preset="smoke").model.policy) == manifest["state_digests"]["ppo"]
    assert sb3.stored_sb3(tmp_path, ("ppo",), 256, 0, "smoke") is None
    assert sb3.stored_sb3(tmp_path, ("ppo",), 128, 1, "smoke") is None
    monkeypatch.setattr("trustnav_core.records.code_hash", lambda: "another-code")
    assert sb3.stored_sb3(tmp_path, ("ppo",), 128, 0, "smoke") is None
