"""The control arm of chapter 9 (det-nav-gauss) and the common-objective attacks."""

import numpy as np
import pytest
import torch

from trustnav_core.agents import make_agent
from trustnav_core.agents.presets import get_preset
from trustnav_core.attacks.fgsm import CommonObjective, fgsm_details
from trustnav_core.attacks.transforms import Perturbation
from trustnav_core.experiments.sweep import SweepConfig
from trustnav_core.moments.likelihood import DEFAULT_JITTER

ARMS = ("trust-nav", "det-nav", "det-nav-gauss")


@pytest.mark.parametrize("preset", ["smoke", "teaching", "paper"])
def test_control_trains_with_trust_navs_recipe(preset):
    trust = get_preset(preset, "trust-nav").to_dict()
    control = get_preset(preset, "det-nav-gauss").to_dict()
    assert {k for k in trust if trust[k] != control[k]} == {"agent"}


def _obs(n=6, seed=0):
    return np.random.default_rng(seed).random((n, 363)).astype(np.float32)


def test_control_likelihood_is_eq16_with_zero_action_covariance():
    torch.manual_seed(0)
    agent = make_agent("det-nav-gauss", get_preset("teaching", "det-nav-gauss"))
    obs = torch.as_tensor(_obs())
    action = torch.tensor([0, 1, 2, 0, 1, 2])
    ell = agent.attack_objective(obs, action).double()
    p = agent.probs(obs).double()
    r2 = agent.noise_std ** 2 + DEFAULT_JITTER
    target = torch.nn.functional.one_hot(action, 3).double()
    ref = torch.distributions.MultivariateNormal(p, r2 * torch.eye(3, dtype=torch.float64)).log_prob(target)
    assert torch.allclose(ell, ref, atol=1e-4), (ell, ref)  # float32 forward
    # and it is not Det-Nav's log π (a wrong-likelihood twin would pass a shape check)
    assert not torch.allclose(ell, torch.log(p.gather(-1, action[:, None]).squeeze(-1)), atol=0.1)
    # training-time actions: Σ_a = 0, so the categorical rule samples k ~ π
    rng = np.random.default_rng(1)
    probs = np.array([0.7, 0.2, 0.1])
    ks = [agent.select(probs, np.zeros((3, 3)), 0.0, rng).action for _ in range(4000)]
    freq = np.bincount(ks, minlength=3) / len(ks)
    se = np.sqrt(probs * (1 - probs) / len(ks))
    assert np.all(np.abs(freq - probs) < 4 * se), (freq, probs)


@pytest.mark.parametrize("name", ARMS)
def test_common_objective_is_log_mean_probability_of_the_greedy_action(name):
    torch.manual_seed(3)
    agent = make_agent(name, get_preset("teaching", name))
    obs = _obs()
    res = fgsm_details(CommonObjective(agent), obs, 0.05)
    mu = agent.action_distribution(obs).mean.double().numpy()
    np.testing.assert_array_equal(res.action, mu.argmax(-1))
    np.testing.assert_allclose(res.objective, np.log(mu.max(-1)), rtol=1e-5)
    # the step lowers the objective to first order: ∇ℓ · step < 0 wherever the gradient is non-zero
    assert np.all((res.gradient * res.step).sum(-1) < 0)


def test_common_attack_equals_det_navs_own_attack():
    torch.manual_seed(4)
    agent = make_agent("det-nav", get_preset("teaching", "det-nav"))
    obs = _obs()
    own = fgsm_details(agent, obs, 0.03).adversarial
    common = Perturbation("fgsm-common", 0.03).apply(agent, obs, [None] * len(obs)).seen
    np.testing.assert_array_equal(own, common)
    trust = make_agent("trust-nav", get_preset("teaching", "trust-nav"))
    own_t = fgsm_details(trust, obs, 0.03).adversarial
    common_t = Perturbation("fgsm-common", 0.03).apply(trust, obs, [None] * len(obs)).seen
    assert not np.array_equal(own_t, common_t)  # Trust-Nav's own objective is Eq. 16, not log μ_a


def test_sweep_conditions_include_the_common_attacks():
    cfg = SweepConfig(gaussian_levels=(0.1,), fgsm_levels=(0.01,), fgsm_common_levels=(0.03, 0.01),
                      pgd_common_levels=(0.02,), agents=ARMS)
    assert cfg.conditions() == [("none", 0.0), ("gaussian", 0.1), ("fgsm", 0.01), ("fgsm-common", 0.01),
                                ("fgsm-common", 0.03), ("pgd-common", 0.02)]
    with pytest.raises(ValueError):
        SweepConfig(fgsm_common_levels=(1.5,))
