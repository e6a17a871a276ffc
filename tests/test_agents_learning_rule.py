"""Eq. 9, 14–18 and the pieces of Algorithm 1: gradient checks (each shown able to fail), losses,
exploration, replay."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from trustnav_core.agents import losses
from trustnav_core.agents.exploration import (EpsilonSchedule, epsilon_greedy, sample_categorical, sample_gaussian_argmax,
                                              sample_gaussian_categorical)
from trustnav_core.agents.buffers import ReplayMemory
from trustnav_core.checks import agents as checks
from trustnav_core.checks.result import CheckResult, sample_moments


# ---------------------------------------------------------------------------------- Eq. 9
def test_eq09_td_error_of_a_rollout_spanning_episodes():
    res = checks.check_eq09_td_error()
    assert res.passed and "1 collision(s), 1 truncation(s)" in res.name, res.summary()


@pytest.mark.parametrize("wrong", [checks.td_through_terminals, checks.td_truncation_as_terminal])
def test_eq09_check_fails_on_wrong_bootstrapping(wrong):
    assert not checks.check_eq09_td_error(wrong).passed


# ---------------------------------------------------------------------------------- Eq. 17
@pytest.mark.parametrize("agent", ["trust-nav", "det-nav"])
def test_eq17_actor_gradient_matches_finite_differences(agent):
    res = checks.check_eq17_actor_gradient(agent)
    assert res.passed, res.summary()


@pytest.mark.parametrize("wrong", [checks.eq17_unweighted, checks.eq17_printed_sign], ids=["unweighted", "descent-sign"])
def test_eq17_check_fails_on_a_wrong_gradient(wrong):
    res = checks.check_eq17_actor_gradient("trust-nav", gradient_fn=wrong)
    assert not res.passed and res.max_abs_z > 100, res.summary()


# ---------------------------------------------------------------------------------- Eq. 18
@pytest.mark.parametrize("mode", ["semi", "residual"])
def test_eq18_critic_gradient_matches_finite_differences(mode):
    res = checks.check_eq18_critic_gradient(mode)
    assert res.passed, res.summary()


@pytest.mark.parametrize("mode,wrong", [("semi", "residual"), ("residual", "semi")])
def test_eq18_check_fails_on_the_other_reading(mode, wrong):
    res = checks.check_eq18_critic_gradient(mode, gradient_fn=lambda p, a, b, g: checks.eq18_gradient(p, a, b, g, wrong))
    assert not res.passed, res.summary()


# ---------------------------------------------------------------------------------- δ detached
@pytest.mark.parametrize("agent", ["trust-nav", "det-nav"])
def test_no_actor_gradient_reaches_the_critic(agent):
    res = checks.check_delta_detached(agent)
    assert res.passed and res.max_abs_z == 0.0, res.summary()


def test_delta_detached_check_fails_when_delta_is_not_detached():
    res = checks.check_delta_detached("trust-nav", objective_fn=checks.undetached_objective)
    assert not res.passed, res.summary()


def test_algorithm1_step13_printed_sign_lowers_the_likelihood_of_a_good_action():
    eff = checks.step13_effect()
    assert eff["corrected"] > 0 > eff["printed"]
    # first order: ±η‖∇ℓ‖², within the step's curvature
    assert eff["corrected"] == pytest.approx(eff["predicted_gain"], rel=0.3)
    assert -eff["printed"] == pytest.approx(eff["predicted_gain"], rel=0.3)


# ---------------------------------------------------------------------------------- losses
def test_eq09_td_error_bootstraps_truncation_but_not_termination():
    d = losses.td_error(torch.tensor([1.0, 1.0]), torch.tensor([2.0, 2.0]), torch.tensor([3.0, 3.0]),
                        torch.tensor([0.0, 1.0]), 0.9)
    assert torch.allclose(d, torch.tensor([1.0 + 0.9 * 3.0 - 2.0, 1.0 - 2.0]))
    with pytest.raises(ValueError, match="gamma"):
        losses.td_error(torch.zeros(1), torch.zeros(1), torch.zeros(1), torch.zeros(1), 1.0)


def test_lambda_advantages_are_discounted_sums_of_deltas():
    delta = torch.tensor([1.0, -2.0, 0.5, 3.0], dtype=torch.float64)
    term = torch.tensor([0.0, 1.0, 0.0, 0.0], dtype=torch.float64)
    g, lam = 0.9, 0.8
    adv = losses.lambda_advantages(delta, term, g, lam)
    c = g * lam
    expected = [1.0 + c * -2.0, -2.0, 0.5 + c * 3.0, 3.0]  # the sum stops after the terminal step
    assert torch.allclose(adv, torch.tensor(expected, dtype=torch.float64))
    assert torch.equal(losses.lambda_advantages(delta, term, g, 0.0), delta)


def test_actor_objective_detaches_delta_and_masks():
    delta = torch.tensor([1.0, -1.0], requires_grad=True)
    ell = torch.tensor([2.0, 3.0], requires_grad=True)
    obj = losses.actor_objective(delta, ell, torch.tensor(5.0), 0.1, mask=torch.tensor([1.0, 0.0]))
    assert obj.item() == pytest.approx(2.0 - 0.5)
    obj.backward()
    assert delta.grad is None and torch.allclose(ell.grad, torch.tensor([1.0, 0.0]))


def test_trust_log_likelihood_is_the_gaussian_with_observation_noise():
    from trustnav_core.moments import Gaussian

    mean = torch.tensor([[0.5, 0.3, 0.2]], dtype=torch.float64)
    cov = torch.tensor([[[0.02, -0.01, -0.01], [-0.01, 0.015, -0.005], [-0.01, -0.005, 0.015]]], dtype=torch.float64)
    target = torch.tensor([[1.0, 0.0, 0.0]], dtype=torch.float64)
    ref = torch.distributions.MultivariateNormal(mean, cov + 0.04 * torch.eye(3, dtype=torch.float64)).log_prob(target)
    assert torch.allclose(losses.trust_log_likelihood(Gaussian(mean, cov), target, 0.2), ref)


# ---------------------------------------------------------------------------------- exploration
def test_epsilon_schedule_per_step_and_per_episode():
    s = EpsilonSchedule(1.0, 0.999, 0.01, "step")
    assert s.value(0, 0) == 1.0 and s.value(3000, 0) == pytest.approx(0.999**3000) and s.value(10**6, 0) == 0.01
    e = EpsilonSchedule(1.0, 0.999, 0.01, "episode")
    assert e.value(10**6, 200) == pytest.approx(0.999**200)  # ≈ 0.82: why the paper preset decays per step
    with pytest.raises(ValueError):
        EpsilonSchedule(per="minute")


def test_gaussian_step7_samples_have_the_moments_of_sigma_plus_r2():
    """Step 7: a ~ N(μ, Σ + r²I) with a singular softmax-like Σ; MC check of every mean and
    covariance entry (5 standard errors)."""
    rng = np.random.default_rng(0)
    mean = np.array([0.6, 0.3, 0.1])
    u = np.array([[1, -1, 0], [1, 1, -2]], dtype=float).T / np.array([np.sqrt(2), np.sqrt(6)])
    cov = u @ np.diag([0.02, 0.005]) @ u.T  # rows sum to zero
    draws = np.array([sample_gaussian_argmax(mean, cov, 0.1, rng)[1] for _ in range(40_000)])
    m = sample_moments(draws)
    target_cov = cov + 0.01 * np.eye(3)
    res = CheckResult("step 7 sample moments", np.r_[mean, target_cov.ravel()], np.r_[m["mean"], m["cov"].ravel()],
                      np.r_[m["mean_se"], m["cov_se"].ravel()])
    assert res.passed, res.summary()
    wrong = CheckResult("without r²I", np.r_[mean, cov.ravel()], np.r_[m["mean"], m["cov"].ravel()],
                        np.r_[m["mean_se"], m["cov_se"].ravel()])
    assert not wrong.passed
    k, a = sample_gaussian_argmax(mean, cov, 0.0, rng)  # r = 0: the printed step 7, singular Σ
    assert k == int(np.argmax(a)) and abs(a.sum() - 1.0) < 1e-9


def test_step7_categorical_rule_executes_with_the_mean_probabilities():
    """action_rule="categorical": a ~ N(μ, Σ) on the simplex, k ~ Cat(a) ⇒ P(k) = μ_k when the
    samples stay positive (binomial standard errors); the argmax rule is measurably sharper."""
    rng = np.random.default_rng(3)
    mean = np.array([0.6, 0.25, 0.15])
    u = np.array([[1, -1, 0], [1, 1, -2]], dtype=float).T / np.array([np.sqrt(2), np.sqrt(6)])
    cov = u @ np.diag([4e-4, 1e-4]) @ u.T  # softmax-like: rows sum to zero, samples stay > 0
    n = 30_000
    freq = np.bincount([sample_gaussian_categorical(mean, cov, rng)[0] for _ in range(n)], minlength=3) / n
    se = np.sqrt(mean * (1 - mean) / n)
    assert CheckResult("categorical step 7", mean, freq, se).passed
    argmax = np.bincount([sample_gaussian_argmax(mean, cov, 0.2, rng)[0] for _ in range(n)], minlength=3) / n
    assert not CheckResult("argmax step 7 at μ", mean, argmax, se).passed  # ≈ [0.86, 0.10, 0.05]
    # every sampled probability ≤ 0 (and the mean too): the fallback is uniform over the three actions
    draws = np.array([sample_gaussian_categorical(np.array([-0.1, -0.2, -0.3]), np.zeros((3, 3)), rng)[0]
                      for _ in range(3000)])
    uniform = np.full(3, 1 / 3)
    fallback = CheckResult("uniform fallback", uniform, np.bincount(draws, minlength=3) / 3000,
                           np.sqrt(uniform * (1 - uniform) / 3000))
    assert fallback.passed, fallback.summary()


def test_categorical_and_epsilon_greedy_frequencies():
    rng = np.random.default_rng(1)
    p = np.array([0.7, 0.2, 0.1])
    n = 30_000
    counts = np.bincount([sample_categorical(p, rng) for _ in range(n)], minlength=3) / n
    res = CheckResult("categorical", p, counts, np.sqrt(p * (1 - p) / n))
    assert res.passed, res.summary()
    picks = [epsilon_greedy(0, 0.3, 3, rng) for _ in range(n)]
    explored = np.mean([not fp for _, fp in picks])
    freq = np.bincount([a for a, _ in picks], minlength=3) / n
    expect = np.array([0.7 + 0.1, 0.1, 0.1])
    assert CheckResult("ε-greedy", np.r_[0.3, expect], np.r_[explored, freq],
                       np.sqrt(np.r_[0.3 * 0.7, expect * (1 - expect)] / n)).passed


# ---------------------------------------------------------------------------------- replay
def test_replay_memory_ring_and_state_round_trip():
    mem = ReplayMemory(5, 4)
    for i in range(7):
        mem.add(np.full(4, i), i % 3, np.eye(3)[i % 3], float(i), np.full(4, i + 1), i == 6, True)
    assert len(mem) == 5 and mem.pos == 2 and mem.added == 7
    assert sorted(mem.reward.tolist()) == [2.0, 3.0, 4.0, 5.0, 6.0]
    back = ReplayMemory.from_state(mem.state())
    for name in ("obs", "next_obs", "action", "target", "reward", "terminated"):
        assert np.array_equal(getattr(back, name), getattr(mem, name))
    batch = back.sample(8, np.random.default_rng(0))
    assert batch["obs"].shape == (8, 4) and set(batch["reward"]) <= {2.0, 3.0, 4.0, 5.0, 6.0}
    with pytest.raises(ValueError, match="empty"):
        ReplayMemory(3, 4).sample(1, np.random.default_rng(0))


@pytest.mark.parametrize("agent", ["trust-nav", "det-nav"])
def test_learner_update_leaves_no_stale_weight_cache(agent):
    """After an update (fused Adam), the acting forward — no gradients, cached weight-derived maps —
    equals the forward with gradients on, bit for bit: the learner bumps the parameters' versions
    that the fused kernel leaves as they were."""
    from trustnav_core.agents import get_preset
    from trustnav_core.agents.checkpoint import make_agent
    from trustnav_core.agents.learner import Batch, Learner

    torch.manual_seed(0)
    cfg = get_preset("paper", agent)
    a = make_agent(agent, cfg)
    learner = Learner(a, cfg)
    rng = np.random.default_rng(0)
    n = 4
    batch = Batch.from_arrays(dict(obs=rng.random((n, 363), dtype=np.float32), action=rng.integers(0, 3, n),
                                   target=np.eye(3, dtype=np.float32)[rng.integers(0, 3, n)],
                                   reward=rng.standard_normal(n).astype(np.float32),
                                   next_obs=rng.random((n, 363), dtype=np.float32), terminated=np.zeros(n, np.float32),
                                   from_policy=np.ones(n, np.float32)), consecutive=False)
    obs = torch.as_tensor(rng.random((3, 363), dtype=np.float32))
    for _ in range(2):
        with torch.no_grad():
            before = a.policy(obs)  # fills the caches
        learner.update(batch)
        with torch.no_grad():
            cached = a.policy(obs)
        fresh = a.policy(obs)
        assert not torch.equal(before.mean, cached.mean)  # the update moved the policy
        assert torch.equal(cached.mean, fresh.mean.detach())
        assert (cached.cov is None and fresh.cov is None) or torch.equal(cached.cov, fresh.cov.detach())
