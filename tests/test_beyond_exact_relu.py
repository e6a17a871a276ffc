"""Chapter 10: exact Gaussian moments of ReLU and the bivariate orthant probability behind them."""

import math

import numpy as np
import pytest
import torch
from scipy.special import ndtr, owens_t

from trustnav_core.checks.beyond import check_exact_relu, check_orthant_probability, correlated_relu_case
from trustnav_core.moments import (DiagGaussian, ELU, ExactReLURule, Gaussian, LowRankGaussian, ReLU, Softmax,
                                   TaylorRule, build_policy)
from trustnav_core.moments.bivariate import bvn_cdf, bvn_excess
from trustnav_core.moments.exact_relu import rectified_moments, relu_cross_cov

F64 = torch.float64


def owen_bvn(a: float, b: float, rho: float) -> float:
    """Φ₂(a, b; ρ) from Owen's T function (scipy), the reference for the quadrature."""
    s = math.sqrt(1.0 - rho * rho)

    def t(h, num):
        return owens_t(h, num / (h * s)) if h != 0 else 0.25 * np.sign(num)

    corr = 0.5 if (a * b < 0 or (a * b == 0 and a + b < 0)) else 0.0
    return 0.5 * ndtr(a) + 0.5 * ndtr(b) - t(a, b - rho * a) - t(b, a - rho * b) - corr


def test_bvn_matches_owens_t_in_both_branches_and_both_signs(rng):
    rhos = [-1 + 1e-9, -0.999, -0.95, -0.93, -0.92, -0.6, -0.1, 0.0, 0.2, 0.7, 0.92, 0.93, 0.97, 0.9999, 1 - 1e-9]
    worst = 0.0
    for rho in rhos:
        a = rng.normal(0, 2, 60)
        b = rng.normal(0, 2, 60)
        b[:20] = a[:20] + rng.normal(0, 0.01, 20)  # near-equal thresholds: the hard case at high ρ
        got = bvn_cdf(torch.tensor(a), torch.tensor(b), torch.full((60,), rho, dtype=F64)).numpy()
        ref = np.array([owen_bvn(x, y, rho) for x, y in zip(a, b)])
        worst = max(worst, float(np.abs(got - ref).max()))
    assert worst < 1e-13, worst


def test_bvn_excess_is_exactly_zero_at_rho_zero_and_validates_input():
    a = torch.linspace(-3, 3, 7, dtype=F64)
    assert torch.equal(bvn_excess(a, a.flip(0), torch.zeros(7, dtype=F64)), torch.zeros(7, dtype=F64))
    with pytest.raises(ValueError, match="rho"):
        bvn_excess(a, a, torch.full((7,), 1.5, dtype=F64))
    with pytest.raises(TypeError, match="floating-point"):
        bvn_excess(a, a, 0.3)


def test_bvn_gradients_are_the_closed_forms():
    a = torch.tensor([0.3, -1.2, 0.8, 0.5], dtype=F64, requires_grad=True)
    b = torch.tensor([-0.4, 0.7, 0.79, 2.0], dtype=F64, requires_grad=True)
    r = torch.tensor([0.5, -0.3, 0.97, -0.96], dtype=F64, requires_grad=True)  # both branches
    assert torch.autograd.gradcheck(bvn_excess, (a, b, r), eps=1e-6, atol=1e-8)


def test_orthant_probability_matches_monte_carlo():
    result = check_orthant_probability()
    assert result.passed, result.summary()


def test_orthant_probability_check_fails_for_the_independence_formula():
    result = check_orthant_probability(fn=lambda a, b, r: torch.special.ndtr(a) * torch.special.ndtr(b))
    assert not result.passed, result.summary()


@pytest.mark.parametrize("structure", ["full", "block", "diag"])
def test_exact_relu_moments_match_monte_carlo(structure):
    result = check_exact_relu(structure)
    assert result.passed, result.summary()


def _variance_without_cross_term(g):
    """A plausible slip in the rectified-Gaussian variance: drops the a φ(a) term of E[y²]."""
    out = ReLU(rule="exact-relu")(g)
    sigma = g.var.sqrt()
    a = g.mean / sigma
    phi = torch.exp(-0.5 * a * a) / math.sqrt(2 * math.pi)
    return DiagGaussian(out.mean, out.var - g.var * a * phi)


@pytest.mark.parametrize("structure,wrong", [
    ("full", lambda g: ReLU()(g)),                                   # Taylor (Eq. 8)
    ("full", lambda g: ReLU(rule="exact-relu-linear")(g)),           # first-order cross-covariances
    ("block", lambda g: ReLU(rule="exact-relu-linear")(g)),
    ("diag", lambda g: ReLU()(g)),
    ("diag", _variance_without_cross_term),
], ids=["full-taylor", "full-linear", "block-linear", "diag-taylor", "diag-wrong-variance"])
def test_exact_relu_check_fails_with_a_wrong_formula(structure, wrong):
    result = check_exact_relu(structure, moments_fn=wrong)
    assert not result.passed, result.summary()


def test_linear_cross_covariance_is_the_first_order_term_in_the_correlation():
    """Price: Cov(relu z1, relu z2) = Φ(a1) Φ(a2) Σ12 + O(Σ12²), so the gap shrinks like ρ²."""
    gaps = []
    for rho in (0.02, 0.01):
        cov = torch.tensor([[1.0, rho * 0.8], [rho * 0.8, 0.64]], dtype=F64)
        g = Gaussian(torch.tensor([0.3, -0.5], dtype=F64), cov)
        exact = ReLU(rule="exact-relu")(g).cov[0, 1]
        linear = ReLU(rule="exact-relu-linear")(g).cov[0, 1]
        gaps.append(abs(float(exact - linear)))
    assert gaps[0] > 0
    assert 3.5 < gaps[0] / gaps[1] < 4.5, gaps  # halving ρ quarters the gap
    torch.testing.assert_close(ReLU(rule="exact-relu")(g).var, ReLU(rule="exact-relu-linear")(g).var)


def test_no_cancellation_for_units_far_from_the_kink():
    """|μ| ≫ σ: Var → σ², Cov → ρ σ σ (on) or 0 (off), in float32 too — no E[yy] − E[y]E[y] cancellation."""
    for dtype in (torch.float32, F64):
        mu = torch.tensor([3e3, 2e3, -4e3], dtype=dtype)
        cov = torch.tensor([[1.0, 0.6, 0.3], [0.6, 1.0, 0.2], [0.3, 0.2, 1.0]], dtype=dtype)
        out = ReLU(rule="exact-relu")(Gaussian(mu, cov))
        expect = torch.tensor([[1.0, 0.6, 0.0], [0.6, 1.0, 0.0], [0.0, 0.0, 0.0]], dtype=dtype)
        torch.testing.assert_close(out.cov, expect, atol=1e-6, rtol=1e-6)
        torch.testing.assert_close(out.mean, torch.relu(mu))
    m, v, slope = rectified_moments(torch.tensor([50.0, -50.0, 0.0]), torch.tensor([0.01, 0.01, 1.0]))
    torch.testing.assert_close(v, torch.tensor([0.01, 0.0, 0.5 - 1 / (2 * math.pi)]))
    torch.testing.assert_close(slope, torch.tensor([1.0, 0.0, 0.5]))


def test_zero_variance_units_are_deterministic_and_gradients_stay_finite():
    mu = torch.tensor([0.4, -0.2, 0.7], dtype=F64, requires_grad=True)
    cov = torch.tensor([[0.3, 0.0, 0.1], [0.0, 0.0, 0.0], [0.1, 0.0, 0.2]], dtype=F64, requires_grad=True)
    out = ReLU(rule="exact-relu")(Gaussian(mu, cov))
    assert out.mean[1] == 0.0 and torch.all(out.cov[1] == 0) and torch.all(out.cov[:, 1] == 0)
    (out.mean.sum() + out.cov.sum()).backward()
    assert torch.isfinite(mu.grad).all() and torch.isfinite(cov.grad).all()
    torch.manual_seed(0)
    net = build_policy(n_beams=40, activation="relu", trunk_cov="channel", rule="exact-relu", dtype=F64)
    out = net(torch.rand(2, 1, 40, dtype=F64), extra=torch.rand(2, 3, dtype=F64))
    (out.cov.sum() + out.mean.sum()).backward()
    assert all(torch.isfinite(p.grad).all() for p in net.parameters() if p.grad is not None)


def test_cross_cov_is_psd_and_exact_for_a_gaussian_input_of_any_structure():
    g = correlated_relu_case()
    cov = relu_cross_cov(g.mean, g.cov)
    assert torch.linalg.eigvalsh(cov).min() > -1e-12
    block = ReLU(rule="exact-relu")(g.convert("channel", 2))  # 2 channels of 3: the same pairs inside each block
    torch.testing.assert_close(block.cov[0], cov[:3, :3])
    torch.testing.assert_close(block.cov[1], cov[3:, 3:])


def test_exact_relu_is_for_relu_only_and_hands_softmax_to_its_fallback():
    g = Gaussian(torch.tensor([0.2, -0.1, 0.4], dtype=F64), 0.1 * torch.eye(3, dtype=F64))
    with pytest.raises(TypeError, match="ReLU only"):
        ELU(rule="exact-relu")(g)
    with pytest.raises(ValueError, match="activation='relu'"):
        build_policy(n_beams=40, rule="exact-relu")  # the default activation is ELU
    soft = Softmax(rule="exact-relu")(g)
    ref = TaylorRule().vector(Softmax(), g)
    torch.testing.assert_close(soft.cov, ref.cov)
    assert ExactReLURule(fallback="unscented").fallback.name == "unscented"
    with pytest.raises(ValueError, match="cross"):
        ExactReLURule(cross="owen")
    low = LowRankGaussian(torch.zeros(2, 4, dtype=F64), torch.ones(1, 2, 4, dtype=F64), torch.ones(2, 4, dtype=F64))
    with pytest.raises(TypeError, match="exact-relu-linear"):
        ReLU(rule="exact-relu")(low)
    assert isinstance(ReLU(rule="exact-relu-linear")(low), LowRankGaussian)
