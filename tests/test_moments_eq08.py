"""Eq. 8: the first-order (Taylor) rule through activations, its limit, its error, softmax rank."""

import numpy as np
import pytest
import torch

from trustnav_core.checks.moments import check_eq08_small_noise, random_spd, report_eq08
from trustnav_core.moments import (BlockGaussian, DiagGaussian, ELU, Gaussian, MomentActivation, MomentRule, MonteCarloRule, ReLU,
                                   Sigmoid, Softmax, Tanh, register_rule)
from trustnav_core.moments.rules import RULES

F64 = torch.float64
ACTIVATIONS = [ReLU, ELU, Tanh, Sigmoid, Softmax]


@pytest.mark.parametrize("act", ACTIVATIONS, ids=lambda a: a.__name__)
def test_eq08_taylor_matches_monte_carlo_in_the_small_noise_limit(act):
    result = check_eq08_small_noise(act())
    assert result.passed, result.summary()


# A subclass that redefines only ``derivative`` or ``jacobian`` runs the base class's unfused forms
# (MomentActivation.__init_subclass__), so its wrong definition reaches the rule.
class TanhWithoutSquare(Tanh):
    def derivative(self, x):  # wrong: 1 − tanh instead of 1 − tanh²
        return 1.0 - torch.tanh(x)


class SigmoidWithoutComplement(Sigmoid):
    def derivative(self, x):  # wrong: s instead of s (1 − s)
        return torch.sigmoid(x)


class SoftmaxDiagonalJacobian(Softmax):
    def jacobian(self, x):  # wrong: drops −p pᵀ
        return torch.diag_embed(torch.softmax(x, -1))


class SoftmaxHalfSandwich(Softmax):
    def f_and_sandwich(self, x, cov):  # wrong: Σ J instead of J Σ J (the fused backward applied once)
        p = torch.softmax(x, -1)
        half = torch.ops.aten._softmax_backward_data(cov, p.unsqueeze(-2).expand_as(cov), -1, cov.dtype)
        return p, 0.5 * (half + half.transpose(-1, -2))


@pytest.mark.parametrize("wrong", [TanhWithoutSquare, SigmoidWithoutComplement, SoftmaxDiagonalJacobian, SoftmaxHalfSandwich],
                         ids=lambda a: a.__name__)
def test_eq08_small_noise_check_fails_with_a_wrong_jacobian(wrong):
    result = check_eq08_small_noise(wrong())
    assert not result.passed, result.summary()


def test_eq08_taylor_error_is_real_at_large_noise_and_small_at_small_noise():
    gen = torch.Generator().manual_seed(0)
    mean = torch.tensor([0.5, -0.8, 1.2], dtype=F64)
    corr = random_spd(3, gen)
    corr = corr / torch.sqrt(torch.diagonal(corr)[:, None] * torch.diagonal(corr)[None, :])
    small = report_eq08(Tanh(), mean, 0.01**2 * corr, regime="σ = 0.01")
    large = report_eq08(Tanh(), mean, 1.0**2 * corr, regime="σ = 1")
    assert large.error_to_noise > 10, large.summary()  # the first-order error is not sampling noise
    assert large.rel_error > 0.1
    assert small.rel_error < 0.02, small.summary()


def test_eq08_softmax_covariance_is_singular_with_rank_at_most_k_minus_1():
    gen = torch.Generator().manual_seed(1)
    for k in (2, 3, 5):
        g = Gaussian(torch.randn(k, generator=gen, dtype=F64), random_spd(k, gen))
        out = Softmax()(g)
        torch.testing.assert_close(out.cov @ torch.ones(k, dtype=F64), torch.zeros(k, dtype=F64), atol=1e-14, rtol=0)
        evals = torch.linalg.eigvalsh(out.cov)
        assert evals[0].abs() < 1e-14 * evals[-1].abs().clamp_min(1e-300) + 1e-16
        assert torch.linalg.matrix_rank(out.cov, rtol=1e-10) == k - 1


def test_eq08_elementwise_rule_is_consistent_across_moment_types():
    gen = torch.Generator().manual_seed(2)
    mean = torch.randn(2, 3, 4, generator=gen, dtype=F64)
    var = torch.rand(2, 3, 4, generator=gen, dtype=F64)
    for act in (ReLU(), ELU(), Tanh(), Sigmoid()):
        d = act(DiagGaussian(mean, var))
        b = act(DiagGaussian(mean, var).convert("channel"))
        f = act(DiagGaussian(mean.flatten(-2), var.flatten(-2)).to_full())
        torch.testing.assert_close(b.var, d.var)
        torch.testing.assert_close(f.var, d.var.flatten(-2))
        torch.testing.assert_close(d.mean, act.f(mean))
        torch.testing.assert_close(d.var, var * act.derivative(mean) ** 2)


def test_eq08_derivatives_match_autograd():
    x = torch.linspace(-3, 3, 61, dtype=F64).add(1e-3).requires_grad_(True)  # avoid ReLU's kink at 0
    for act in (ReLU(), ELU(alpha=0.7), Tanh(), Sigmoid()):
        (grad,) = torch.autograd.grad(act.f(x).sum(), x)
        torch.testing.assert_close(act.derivative(x.detach()), grad)
    z = torch.randn(4, dtype=F64)
    jac = torch.autograd.functional.jacobian(lambda t: torch.softmax(t, -1), z)
    torch.testing.assert_close(Softmax().jacobian(z), jac)


@pytest.mark.parametrize("alpha", [0.3, 1.0, 2.5])
def test_eq08_fused_elu_derivative_matches_finite_differences(alpha):
    """The fused forms the Taylor rule calls — ``f_and_derivative`` (α ≠ 1 has its own branch) and
    ``f_and_scaled_var`` — against central differences of ``f``, on both sides of the kink."""
    act = ELU(alpha=alpha)
    x = torch.cat([torch.linspace(-6, -0.05, 40, dtype=F64), torch.linspace(0.05, 4, 20, dtype=F64)])
    h = 1e-6
    fd = (act.f(x + h) - act.f(x - h)) / (2 * h)  # truncation error O(h²) ≈ 1e-12, round-off ≈ 1e-10
    y, d = act.f_and_derivative(x)
    torch.testing.assert_close(y, act.f(x), rtol=0, atol=1e-15)
    torch.testing.assert_close(d, fd, rtol=0, atol=1e-8)
    var = torch.rand(x.shape, generator=torch.Generator().manual_seed(5), dtype=F64)
    y2, scaled = act.f_and_scaled_var(x, var)
    torch.testing.assert_close(y2, act.f(x), rtol=0, atol=1e-15)
    torch.testing.assert_close(scaled, var * fd**2, rtol=0, atol=1e-8)
    wrong = ELU(alpha=1.0).f_and_derivative(x)[1]  # α dropped from the derivative
    assert alpha == 1.0 or (wrong - fd).abs().max() > 1e-3


def test_eq08_fused_softmax_sandwich_is_j_sigma_j_and_symmetric_to_the_last_bit():
    """Softmax's ``f_and_sandwich`` (its fused backward, twice) against ``J Σ Jᵀ`` from the
    autograd-checked Jacobian, batched, in both precisions; the Taylor rule's output is symmetric."""
    gen = torch.Generator().manual_seed(7)
    for dtype, tol in ((F64, 1e-15), (torch.float32, 1e-6)):
        z = torch.randn(5, 4, generator=gen, dtype=F64).to(dtype)
        cov = torch.stack([random_spd(4, gen) for _ in range(5)]).to(dtype)
        p, out = Softmax().f_and_sandwich(z, cov)
        jac = Softmax().jacobian(z)
        torch.testing.assert_close(p, torch.softmax(z, -1), rtol=0, atol=0)
        torch.testing.assert_close(out, jac @ cov @ jac.transpose(-1, -2), rtol=0, atol=tol * cov.abs().max().item())
        g = Softmax()(Gaussian(z, cov))
        assert torch.equal(g.cov, g.cov.transpose(-1, -2))
        d = Softmax()(DiagGaussian(z, torch.diagonal(cov, dim1=-2, dim2=-1)))  # a diagonal input, through diag_embed
        torch.testing.assert_close(d.cov, (jac * torch.diagonal(cov, dim1=-2, dim2=-1).unsqueeze(-2)) @ jac.transpose(-1, -2),
                                   rtol=0, atol=tol * cov.abs().max().item())


@pytest.mark.parametrize("act", [ReLU(), Tanh(), Sigmoid()], ids=lambda a: type(a).__name__)
def test_eq08_fused_scaled_variance_matches_the_derivative(act):
    x = torch.linspace(-3, 3, 61, dtype=F64).add(1e-3)  # off ReLU's kink
    var = torch.rand(61, generator=torch.Generator().manual_seed(6), dtype=F64)
    y, scaled = act.f_and_scaled_var(x, var)
    torch.testing.assert_close(y, act.f(x))
    torch.testing.assert_close(scaled, var * act.derivative(x) ** 2)


def test_eq08_monte_carlo_rule_is_the_reference():
    gen = torch.Generator().manual_seed(3)
    g = Gaussian(torch.tensor([0.3, -0.4], dtype=F64), torch.tensor([[0.5, 0.2], [0.2, 0.4]], dtype=F64))
    mc = Tanh(rule=MonteCarloRule(200_000, generator=gen))(g)
    samples = torch.tanh(g.sample(200_000, torch.Generator().manual_seed(4)))
    ref_cov = torch.cov(samples.T)
    # two independent MC estimates of the same quantity agree to their sampling error (~0.3 %)
    assert (mc.cov - ref_cov).abs().max() < 6 * np.sqrt(2.0 / 200_000) * ref_cov.abs().max()
    assert isinstance(Softmax(rule=MonteCarloRule(1000))(DiagGaussian(g.mean, g.var)), Gaussian)
    assert isinstance(ReLU(rule="mc")(DiagGaussian(g.mean, g.var)), DiagGaussian)
    assert isinstance(ReLU(rule="mc")(BlockGaussian(g.mean[None], g.cov[None])), BlockGaussian)


def test_eq08_rules_are_pluggable_and_named():
    class Doubling(MomentRule):
        name = "doubling"

        def elementwise(self, act, g):
            return DiagGaussian(act.f(g.mean), 2 * g.var)

    register_rule("doubling", Doubling)
    try:
        out = ReLU(rule="doubling")(DiagGaussian(torch.ones(2), torch.ones(2)))
        assert torch.equal(out.var, 2 * torch.ones(2))
    finally:
        RULES.pop("doubling")
    with pytest.raises(ValueError, match="unknown moment rule"):
        Tanh(rule="unscented-not-yet")
    with pytest.raises(TypeError, match="rule must be"):
        Tanh(rule=3)
    with pytest.raises(TypeError, match="Gaussian or DiagGaussian"):
        Softmax()(BlockGaussian(torch.zeros(2, 3), torch.zeros(2, 3, 3)))
    with pytest.raises(TypeError, match="expects a Tensor"):
        ReLU()([1.0, 2.0])
