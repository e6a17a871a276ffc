"""The sampling baselines (chapter 10b): Bayes-by-backprop and MC dropout — their moment estimates
(checked by Monte Carlo, each check also fed a wrong formula), the agent API, training at smoke
scale, checkpoints, attacks with EOT, export and the sweep."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from trustnav_core.agents import get_preset, load_agent, make_agent, train
from trustnav_core.agents.networks import OBS_DIM, split_obs
from trustnav_core.checks import baselines as checks

BASELINES = ("bbb", "mc-dropout")


def _agent(name: str, **changes):
    torch.manual_seed(0)
    cfg = get_preset("smoke", name).replace(policy_head_gain=1.0, init_var=1e-3, **changes)
    return make_agent(name, cfg).parameters_frozen()


def _obs(b: int = 6) -> torch.Tensor:
    return torch.rand(b, OBS_DIM, generator=torch.Generator().manual_seed(11))


# ---------------------------------------------------------------------------------- checks
def test_inverted_dropout_mean_and_variance():
    h = np.random.default_rng(0).normal(size=24)
    for p in (0.1, 0.5):
        res = checks.check_inverted_dropout(h, p)
        assert res.passed, res.summary()


def test_inverted_dropout_check_fails_without_rescaling():
    h = np.random.default_rng(0).normal(size=24)
    assert not checks.check_inverted_dropout(h, 0.1, dropout=checks.dropout_unscaled).passed


@pytest.mark.parametrize("k", [2, 3, 10])
def test_sample_moments_unbiased(k):
    res = checks.check_sample_moments_unbiased(k_samples=k)
    assert res.passed, res.summary()


def test_sample_moments_check_fails_for_biased_covariance():
    assert not checks.check_sample_moments_unbiased(k_samples=3, estimator=checks.sample_cov_biased).passed


def test_sample_moments_match_numpy():
    from trustnav_core.agents.sampling import sample_moments_torch

    x = torch.randn(7, 4, 3, generator=torch.Generator().manual_seed(2), dtype=torch.float64)
    g = sample_moments_torch(x)
    for b in range(4):
        np.testing.assert_allclose(g.cov[b].numpy(), np.cov(x[:, b].numpy(), rowvar=False), rtol=1e-12)
    with pytest.raises(ValueError):
        sample_moments_torch(x[:1])


# ---------------------------------------------------------------------------------- agents
@pytest.mark.parametrize("name", BASELINES)
def test_baseline_api_and_reseeding(name):
    agent = _agent(name)
    assert agent.name == name and agent.sampled_policy and agent.k == 10
    obs = _obs()
    g = agent.action_distribution(obs)
    assert g.mean.shape == (6, 3) and g.cov.shape == (6, 3, 3)
    torch.testing.assert_close(g.mean.sum(-1), torch.ones(6))  # a mean of probability vectors
    torch.testing.assert_close(g.cov, g.cov.transpose(-1, -2))
    assert (torch.linalg.eigvalsh(g.cov.double()) > -1e-7).all() and (g.cov.diagonal(dim1=-2, dim2=-1) > 0).all()
    assert not torch.equal(g.mean, agent.action_distribution(obs).mean), "a sampled policy is random per call"
    agent.reseed(5)
    a = agent.action_distribution(obs)
    agent.reseed(5)
    torch.testing.assert_close(a.mean, agent.action_distribution(obs).mean, rtol=0, atol=0)
    agent.reseed(None)
    assert isinstance(agent.act(obs[0].numpy()), int) and agent.action_variance(obs[0].numpy()) > 0
    with pytest.raises(ValueError):
        agent.reseed(-1)


def test_bbb_is_trust_navs_model_sampled():
    """Same weights: BBB's k-sample moments converge to the network's MC moments — the average of
    many k = 2 estimates (unbiased mean and covariance) matches 1.2·10^4 weight draws of the shared
    actor within their joint standard errors — and with the weight variance at its floor BBB's
    mean is Trust-Nav's mean (the moment forward's mean)."""
    from trustnav_core.agents import BBBAgent, TrustNavAgent
    from trustnav_core.checks import CheckResult
    from trustnav_core.moments.base import VariationalLayer

    bbb = _agent("bbb", mc_samples=2)
    tn = TrustNavAgent(bbb.config.replace(agent="trust-nav"), actor=bbb.actor, critic=bbb.critic)
    assert bbb.actor is tn.actor and isinstance(bbb, BBBAgent)
    obs = _obs(3)
    bbb.reseed(7)
    with torch.no_grad():
        est = [bbb.action_distribution(obs) for _ in range(600)]
        ranges, pose = split_obs(obs, bbb.config.scan_shift, bbb.config.scan_transform)
        # 12,000 reference draws: the 600 k = 2 estimates (1,200 draws) dominate the standard error, so
        # 40,000 made it only 3 % narrower, for 3x the test's time
        ref = bbb.actor.sample_forward(ranges, 12_000, extra=pose, generator=torch.Generator().manual_seed(8),
                                       chunk_size=2000).double()  # [N, 3, 3 actions]
    flat = lambda mean, cov: torch.cat([mean, cov.flatten(-2)], -1)  # noqa: E731 — [.., 3 + 9]
    runs = torch.stack([flat(g.mean.double(), g.cov.double()) for g in est])  # [R, B, 12]
    c = ref - ref.mean(0)
    ref_terms = torch.cat([ref, (c.unsqueeze(-1) * c.unsqueeze(-2)).flatten(-2)], -1)  # per-draw terms of mean, cov
    se = (runs.var(0) / runs.shape[0] + ref_terms.var(0) / ref.shape[0]).sqrt()
    result = CheckResult("BBB k=2 moments, averaged, vs MC of the actor", ref_terms.mean(0).numpy(), runs.mean(0).numpy(),
                         se.numpy(), n_samples=runs.shape[0])
    assert result.passed, result.summary()
    biased = CheckResult("a biased 1/k covariance", ref_terms.mean(0).numpy(),
                         torch.cat([runs[..., :3].mean(0), 0.5 * runs[..., 3:].mean(0)], -1).numpy(), se.numpy())
    assert not biased.passed, biased.summary()  # the test resolves a factor (k − 1)/k = 1/2
    with torch.no_grad():
        for layer in bbb.actor.modules():
            if isinstance(layer, VariationalLayer):
                layer.weight_rho.fill_(-40.0)  # softplus(-40) ≈ 4e-18: point weights, up to VAR_FLOOR
    torch.testing.assert_close(bbb.action_distribution(obs).mean, tn.action_distribution(obs).mean, rtol=1e-4, atol=1e-5)


def test_mc_dropout_without_dropout_is_det_nav():
    from trustnav_core.agents.mc_dropout import dropout_forward

    agent = _agent("mc-dropout")
    ranges, pose = split_obs(_obs(), agent.config.scan_shift, agent.config.scan_transform)
    out = dropout_forward(agent.actor, ranges, pose, 3, 0.0)
    for i in range(3):
        torch.testing.assert_close(out[i], agent.actor(ranges, extra=pose))
    with pytest.raises(ValueError):
        dropout_forward(agent.actor, ranges, pose, 3, 1.0)


def test_config_validation():
    with pytest.raises(ValueError, match="mc_samples"):
        get_preset("smoke", "bbb").replace(mc_samples=1)
    with pytest.raises(ValueError, match="dropout"):
        get_preset("smoke", "mc-dropout").replace(dropout=0.0)
    # the baselines take the per-agent values of the agent they are the sampled counterpart of
    assert get_preset("paper", "bbb").lr_actor == get_preset("paper", "trust-nav").lr_actor
    assert get_preset("paper", "mc-dropout").lr_actor == get_preset("paper", "det-nav").lr_actor


# ---------------------------------------------------------------------------------- training
@pytest.mark.parametrize("name", BASELINES)
def test_baseline_trains_at_smoke_scale_and_loads(tmp_path, name):
    torch.manual_seed(0)  # the initial networks, exactly as train() builds them
    initial = make_agent(name, get_preset("smoke", name))
    res = train(name, "smoke", 0, tmp_path / name, progress=False)
    assert res.finished and len(res.metrics) == 3
    kl = res.metrics[-1]["kl"]
    assert (kl > 0) if name == "bbb" else (kl == 0.0)
    assert all(r["mean_action_variance"] > 0 for r in res.metrics)  # tr Σ̂_a of the k samples
    changed = [n for (n, p0), p1 in zip(initial.actor.named_parameters(), res.agent.actor.parameters())
               if not torch.equal(p0, p1)]
    assert changed, "the actor learned nothing"
    if name == "bbb":  # the reparameterisation carries the learning rule's gradient to the variances
        assert any(n.endswith("weight_rho") for n in changed)
    agent = load_agent(tmp_path / name)
    assert type(agent) is type(res.agent) and agent.name == name


def test_cli_train_baseline(tmp_path, capsys):
    from trustnav_core import cli

    out = tmp_path / "r"
    assert cli.main(["train", "--agent", "mc-dropout", "--preset", "smoke", "--out", str(out), "--quiet",
                     "--set", "episodes=1", "--set", "dropout=0.2"]) == 0
    assert load_agent(out).config.dropout == 0.2


# ---------------------------------------------------------------------------------- attacks, export, sweep
@pytest.mark.filterwarnings("ignore:`torch.jit:DeprecationWarning")
@pytest.mark.parametrize("name", BASELINES)
def test_baseline_export(tmp_path, name):
    from trustnav_core.agents import export_torchscript

    agent = _agent(name)
    module = torch.jit.load(str(export_torchscript(agent, tmp_path / "p.pt")))  # verified inside (seeded)
    obs = _obs(4)
    torch.manual_seed(3)
    mean, cov = module(obs)
    torch.manual_seed(3)
    ref = agent.action_distribution(obs)
    torch.testing.assert_close(mean, ref.mean, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(cov, ref.cov, rtol=1e-5, atol=1e-6)


def _grad_correlation(agent, obs, samples: int, seed: int) -> float:
    from trustnav_core.attacks.pgd import expected_gradient

    a = agent.action_distribution(obs).mean.argmax(-1).numpy()
    agent.reseed(seed)
    _, g1, _ = expected_gradient(agent, obs.numpy(), a, samples)
    agent.reseed(seed + 1000)
    _, g2, _ = expected_gradient(agent, obs.numpy(), a, samples)
    return float(np.mean([np.corrcoef(g1[i], g2[i])[0, 1] for i in range(len(g1))]))


@pytest.mark.parametrize("name", BASELINES)
def test_eot_gradient_is_less_noisy(name):
    """Two independent gradient estimates agree better when each averages 16 forwards (EOT) than
    when each is one sampled forward (measured on fixed seeds)."""
    agent = _agent(name, mc_samples=2)
    obs = _obs(4)
    one, eot = _grad_correlation(agent, obs, 1, 0), _grad_correlation(agent, obs, 16, 0)
    # measured (seed 0): bbb 0.02 -> 0.45; if the single-sample correlation is ρ = S/(S+N), averaging
    # 16 gives 16S/(16S+N): a clear rise, not a fixed level
    assert eot > one + 0.2, (one, eot)


@pytest.mark.parametrize("name", BASELINES)
def test_attacks_run_on_baselines(name):
    from trustnav_core.attacks import eot_pgd, fgsm

    agent = _agent(name)
    obs = _obs(3).numpy()
    for adv in (fgsm(agent, obs, 0.05), eot_pgd(agent, obs, 0.05, samples=2, steps=2)):
        assert adv.shape == obs.shape and np.abs(adv - obs).max() <= 0.05 + 1e-6 and adv.min() >= 0 and adv.max() <= 1


def test_sweep_with_baselines_is_reproducible(tmp_path):
    from trustnav_core.experiments.sweep import ensure_trained
    from trustnav_core.experiments import sweep as sw

    for a in BASELINES:
        ensure_trained(a, "smoke", 0, tmp_path / "runs" / f"{a}-seed0", overrides={"episodes": 1, "max_steps": 10})
    cfg = sw.get_sweep_preset("smoke", agents=BASELINES, episodes=1, max_steps=6, gaussian_levels=(0.2,),
                              fgsm_levels=(0.05,), pgd_levels=(0.05,), eot_samples=2, chunk=4)
    ck = sw.checkpoint_paths(tmp_path / "runs", cfg.agents, cfg.seeds)
    full = sw.run_sweep(cfg, ck, tmp_path / "a", engine="serial", progress=False)
    a = full.drop(columns="wall_s")
    b = sw.run_sweep(cfg, ck, tmp_path / "b", engine="serial", progress=False).drop(columns="wall_s")
    from trustnav_core.experiments.paper import agents_table_markdown

    md = agents_table_markdown(full, "pgd")
    assert "BBB" in md and "MC dropout" in md and "0 (clean)" in md and "0.05" in md
    assert len(a) == cfg.n_rows() and set(a["agent"]) == set(BASELINES)
    import pandas as pd

    pd.testing.assert_frame_equal(a, b, check_exact=True)
    assert (a["mean_action_variance"] > 0).all()
    with pytest.raises(ValueError):
        sw.get_sweep_preset("smoke", agents=("ppo",))


# ---------------------------------------------------------------------------------- moment rules
@pytest.mark.parametrize("rule, activation", [("unscented", "elu"), ("exact-relu", "relu")])
def test_trust_nav_trains_with_each_moment_rule(tmp_path, rule, activation):
    """config.moment_rule reaches every activation of the policy, and the agent trains and reloads."""
    from trustnav_core.moments.activations import MomentActivation

    res = train("trust-nav", "smoke", 0, tmp_path / rule, progress=False,
                overrides={"moment_rule": rule, "activation": activation, "episodes": 2})
    acts = [m for m in res.agent.actor.modules() if isinstance(m, MomentActivation)]
    names = {type(m.rule).__name__.lower() for m in acts[:-1]}  # the softmax head may fall back to Taylor
    assert any(rule.split("-")[0] in n for n in names), names
    agent = load_agent(tmp_path / rule)
    obs = _obs(2)
    torch.testing.assert_close(agent.action_distribution(obs).cov, res.agent.action_distribution(obs).cov)


def test_exact_relu_rule_needs_relu():
    with pytest.raises(ValueError, match="relu"):
        get_preset("smoke", "trust-nav").replace(moment_rule="exact-relu")


@pytest.mark.filterwarnings("ignore:`torch.jit:DeprecationWarning")
def test_bench_baselines_runs(capsys):
    """The benchmark prints every contender with its ratio (it measures; it asserts nothing on speed)."""
    from trustnav_core.bench.baselines import main

    assert main(["--batch", "2", "--rounds", "1", "--samples", "2"]) == 0
    out = capsys.readouterr().out
    for name in ("det-nav", "trust-nav", "mc-dropout", "bbb", "TorchScript"):
        assert name in out


def test_saved_run_predating_new_config_fields_still_matches(tmp_path):
    """A checkpoint whose config lacks fields added later (here mc_samples …) is the same run:
    ensure_trained loads it instead of retraining."""
    from trustnav_core.experiments.sweep import ensure_trained
    from trustnav_core.agents.checkpoint import atomic_save, load_checkpoint

    out = tmp_path / "old"
    ensure_trained("det-nav", "smoke", 0, out, overrides={"episodes": 1, "max_steps": 5})
    ckpt = load_checkpoint(out / "checkpoint.pt")
    for key in ("mc_samples", "dropout", "moment_rule", "activation"):
        ckpt["config"].pop(key)
    atomic_save(ckpt, out / "checkpoint.pt")
    before = (out / "metrics.csv").read_text()
    ensure_trained("det-nav", "smoke", 0, out, overrides={"episodes": 1, "max_steps": 5})
    assert (out / "metrics.csv").read_text() == before  # loaded, not retrained


def test_cli_robustness_agents_pgd_and_evaluate_pgd(tmp_path, capsys):
    """The commands the README lists for chapter 10b: a sweep over a baseline with PGD and EOT,
    and one PGD evaluation."""
    import csv

    from trustnav_core import cli
    from trustnav_core.experiments.sweep import ensure_trained

    runs = tmp_path / "runs"
    for a in ("det-nav", "mc-dropout"):
        ensure_trained(a, "smoke", 0, runs / f"{a}-seed0", overrides={"episodes": 1, "max_steps": 6})
    rc = cli.main(["robustness", "--preset", "smoke", "--out", str(tmp_path / "sw"), "--runs", str(runs), "--agents",
                   "det-nav", "mc-dropout", "--pgd-levels", "0.05", "--eot-samples", "2", "--episodes", "1",
                   "--max-steps", "4", "--engine", "serial", "--quiet"])
    out = capsys.readouterr().out
    assert rc == 0 and "MC dropout avg reward" in out and "pgd level" in out
    rc = cli.main(["evaluate", "--checkpoint", str(runs / "det-nav-seed0"), "--perturbation", "pgd", "--level", "0.05",
                   "--episodes", "1", "--max-steps", "4", "--out", str(tmp_path / "pgd.csv"), "--quiet"])
    assert rc == 0 and list(csv.DictReader((tmp_path / "pgd.csv").open()))[0]["perturbation"] == "pgd"
