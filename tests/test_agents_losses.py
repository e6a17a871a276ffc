"""The loss pieces of book chapter 7 ("The losses") on small hand-computed cases: Eq. 15's value,
Det-Nav's log π, the entropy, the advantage standardisation, Eq. 14 without a mask, Eq. 16 at r = 0."""

from __future__ import annotations

import math

import pytest
import torch

from trustnav_core.agents import losses
from trustnav_core.moments import Gaussian, gaussian_log_likelihood
from trustnav_core.moments.likelihood import DEFAULT_JITTER

F64 = torch.float64


def test_eq15_critic_loss_is_half_the_mean_squared_td_error():
    delta = torch.tensor([1.0, -2.0, 3.0], dtype=F64)
    assert losses.critic_loss(delta).item() == pytest.approx(0.5 * (1 + 4 + 9) / 3)


def test_eq09_td_error_keeps_the_reward_and_discounts_by_gamma():
    r, v, nv = torch.tensor([2.0]), torch.tensor([0.5]), torch.tensor([4.0])
    assert losses.td_error(r, v, nv, torch.tensor([False]), 0.0).item() == pytest.approx(2.0 - 0.5)
    assert losses.td_error(r, v, nv, torch.tensor([False]), 0.5).item() == pytest.approx(2.0 + 2.0 - 0.5)
    for bad in (-0.1, 1.0, 1.5):
        with pytest.raises(ValueError, match="gamma"):
            losses.td_error(r, v, nv, torch.tensor([False]), bad)


def test_lambda_advantages_run_to_the_end_of_an_unfinished_rollout():
    delta = torch.tensor([1.0, 1.0, 1.0], dtype=F64)
    adv = losses.lambda_advantages(delta, torch.zeros(3, dtype=F64), 0.5, 1.0)
    assert adv.tolist() == pytest.approx([1.75, 1.5, 1.0])


def test_det_log_likelihood_is_log_pi_of_the_taken_action_with_a_floor():
    probs = torch.tensor([[0.5, 0.3, 0.2], [0.0, 1.0, 0.0]], dtype=F64)
    ell = losses.det_log_likelihood(probs, torch.tensor([2, 0]))
    assert ell[0].item() == pytest.approx(math.log(0.2))
    assert ell[1].item() == pytest.approx(math.log(1e-12))  # log 0 floored
    assert losses.det_log_likelihood(probs, torch.tensor([1, 1]), floor=1e-3)[1].item() == pytest.approx(0.0)


def test_mean_entropy_of_categoricals_in_nats():
    probs = torch.tensor([[1 / 3, 1 / 3, 1 / 3], [1.0, 0.0, 0.0]], dtype=F64)
    assert losses.mean_entropy(probs).item() == pytest.approx(0.5 * math.log(3.0))
    assert losses.mean_entropy(probs[1:]).item() == 0.0  # 0 log 0 = 0 through the floor


def test_standardise_gives_zero_mean_unit_std_and_leaves_one_value_alone():
    x = torch.tensor([1.0, 2.0, 6.0], dtype=F64)
    z = losses.standardise(x)
    assert z.mean().item() == pytest.approx(0.0, abs=1e-12)
    assert z.std().item() == pytest.approx(1.0, rel=1e-6)
    assert z.tolist() == pytest.approx(((x - 3.0) / (x.std() + 1e-8)).tolist())
    assert losses.standardise(x, eps=1.0).tolist() == pytest.approx(((x - 3.0) / (x.std() + 1.0)).tolist())
    one = torch.tensor([-4.0])
    assert losses.standardise(one).item() == -4.0


def test_eq14_actor_objective_without_a_mask_is_the_mean_minus_beta_kl():
    delta = torch.tensor([1.0, -1.0, 2.0])
    ell = torch.tensor([2.0, 3.0, -1.0])
    assert losses.actor_objective(delta, ell, 4.0, 0.25).item() == pytest.approx((2 - 3 - 2) / 3 - 1.0)
    masked = losses.actor_objective(delta, ell, 0.0, 0.0, mask=torch.tensor([0.0, 1.0, 1.0]))
    assert masked.item() == pytest.approx((-3 - 2) / 2)
    empty = losses.actor_objective(delta, ell, 0.0, 0.0, mask=torch.zeros(3))
    assert empty.item() == 0.0  # no transition kept: the mean's denominator is clamped to one


def test_eq16_trust_log_likelihood_at_zero_noise_is_the_printed_plane_density():
    mean = torch.tensor([[0.5, 0.3, 0.2]], dtype=F64)
    cov = torch.tensor([[[0.02, -0.01, -0.01], [-0.01, 0.015, -0.005], [-0.01, -0.005, 0.015]]], dtype=F64)
    target = torch.tensor([[1.0, 0.0, 0.0]], dtype=F64)
    g = Gaussian(mean, cov)
    assert torch.equal(losses.trust_log_likelihood(g, target, 0.0), gaussian_log_likelihood(target, g))
    with pytest.raises(ValueError, match="noise_std"):
        losses.trust_log_likelihood(g, target, -0.1)


def test_eq09_td_error_is_in_the_value_dtype_for_any_reward_and_flag_dtype():
    r64 = torch.tensor([1.0 / 3.0], dtype=F64)  # not a float32 number
    v, nv = torch.tensor([0.5]), torch.tensor([2.0])
    for term in (torch.tensor([False]), torch.tensor([0.0]), torch.tensor([0], dtype=torch.int64)):
        delta = losses.td_error(r64, v, nv, term, 0.5)
        assert delta.dtype == torch.float32
        assert delta.item() == pytest.approx(float(torch.tensor(1.0 / 3.0)) + 1.0 - 0.5, abs=1e-7)


def test_lambda_advantages_take_bool_episode_ends():
    delta = torch.tensor([1.0, 2.0, 4.0], dtype=F64)
    ends = torch.tensor([False, True, False])
    adv = losses.lambda_advantages(delta, ends, 0.5, 1.0)
    assert adv.tolist() == pytest.approx([1.0 + 0.5 * 2.0, 2.0, 4.0])  # the sum stops at the episode's end
    assert torch.equal(adv, losses.lambda_advantages(delta, ends.to(F64), 0.5, 1.0))


def test_standardise_a_pair():
    z = losses.standardise(torch.tensor([0.0, 2.0], dtype=F64), eps=0.0)  # two values: std √2 (unbiased)
    assert z.tolist() == pytest.approx([-1 / math.sqrt(2), 1 / math.sqrt(2)], rel=1e-12)


@pytest.mark.parametrize("r", [0.2, 1e-6])
def test_eq16_trust_log_likelihood_with_noise_is_the_density_in_r3(r):
    """r > 0: log N(a; μ_a, Σ_a + r² I) in R³ — in float64 to round-off, and for a tiny r too (where
    Σ_a + r² I is nearly singular along 1 and the plane density would be a different number)."""
    mean = torch.tensor([[0.5, 0.3, 0.2]], dtype=F64)
    cov = torch.tensor([[[0.02, -0.01, -0.01], [-0.01, 0.015, -0.005], [-0.01, -0.005, 0.015]]], dtype=F64)
    target = torch.tensor([[1.0, 0.0, 0.0]], dtype=F64)
    ell = losses.trust_log_likelihood(Gaussian(mean, cov), target, r)
    s = cov + (r**2 + DEFAULT_JITTER) * torch.eye(3, dtype=F64)  # the library's jitter on the factorised matrix
    d = (target - mean)[0]
    # by hand: −½ (dᵀ S⁻¹ d + log det S + 3 log 2π)
    ref = -0.5 * (d @ torch.linalg.solve(s[0], d) + torch.logdet(s[0]) + 3 * math.log(2 * math.pi))
    assert ell.dtype == F64
    assert ell.item() == pytest.approx(ref.item(), rel=1e-12)


def test_eq14_actor_objective_keeps_the_loglik_dtype_for_any_mask_dtype():
    delta = torch.tensor([1.0, -1.0, 2.0])
    ell = torch.tensor([2.0, 3.0, -1.0])
    for mask in (torch.tensor([False, True, True]), torch.tensor([0.0, 1.0, 1.0], dtype=F64),
                 torch.tensor([0, 1, 1])):
        out = losses.actor_objective(delta, ell, 0.0, 0.0, mask=mask)
        assert out.dtype == torch.float32 and out.item() == pytest.approx((-3 - 2) / 2)


def test_log_pi_and_entropy_over_any_batch_shape():
    """[T, B, 3] (e.g. time × env slots): each entry's own log π and entropy, not another axis's."""
    probs = torch.tensor([[[0.5, 0.3, 0.2], [0.1, 0.1, 0.8]], [[0.25, 0.25, 0.5], [0.6, 0.2, 0.2]]], dtype=F64)
    action = torch.tensor([[0, 2], [1, 0]])
    ell = losses.det_log_likelihood(probs, action)
    assert ell.shape == (2, 2)
    assert ell.flatten().tolist() == pytest.approx([math.log(p) for p in (0.5, 0.8, 0.25, 0.6)])
    h = [-sum(p * math.log(p) for p in row) for row in probs.reshape(4, 3).tolist()]
    assert losses.mean_entropy(probs).item() == pytest.approx(sum(h) / 4)
