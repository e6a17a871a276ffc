"""Eq. 3/16 likelihood with the singular softmax covariance, and the bounds of Eq. 2, 13, 16."""

import math

import pytest
import torch

from trustnav_core.checks.moments import (check_eq02_evidence_bound, check_eq13_jensen, check_eq16_direction,
                                          check_eq16_plane_entropy, random_spd)
from trustnav_core.moments import DiagGaussian, Gaussian, Softmax, gaussian_log_likelihood, simplex_basis

F64 = torch.float64


def test_eq16_full_rank_matches_torch_distributions():
    gen = torch.Generator().manual_seed(0)
    for dtype in (torch.float32, F64):
        cov = torch.stack([random_spd(3, gen) for _ in range(4)]).to(dtype)
        mean = torch.randn(4, 3, generator=gen, dtype=F64).to(dtype)
        a = torch.randn(4, 3, generator=gen, dtype=F64).to(dtype)
        ours = gaussian_log_likelihood(a, Gaussian(mean, cov), jitter=0.0)
        ref = torch.distributions.MultivariateNormal(mean, cov).log_prob(a)
        torch.testing.assert_close(ours, ref)


def test_eq16_plane_density_is_normalised():
    result = check_eq16_plane_entropy()
    assert result.passed, result.summary()


def test_eq16_plane_check_fails_when_k_dimensions_are_counted():
    def k_dims(a, g):  # wrong: the constant of a K-dim density on a (K−1)-dim plane
        return gaussian_log_likelihood(a, g) - 0.5 * math.log(2 * math.pi)

    result = check_eq16_plane_entropy(loglik_fn=k_dims)
    assert not result.passed, result.summary()


def _softmax_moments(gen, k=3, scale=0.5):
    return Softmax()(Gaussian(torch.randn(k, generator=gen, dtype=F64), random_spd(k, gen, scale=scale)))


def test_eq16_plane_density_is_basis_invariant_and_the_limit_of_a_thin_full_density():
    gen = torch.Generator().manual_seed(1)
    g = _softmax_moments(gen)
    a = g.sample(5, gen)
    ll = gaussian_log_likelihood(a, g, jitter=0.0 + 1e-12)
    # another orthonormal basis of the sum-zero plane gives the same density
    u = simplex_basis(3)
    q, _ = torch.linalg.qr(torch.randn(2, 2, generator=gen, dtype=F64))
    u2 = u @ q
    s2 = u2.T @ g.cov @ u2 + 1e-12 * torch.eye(2, dtype=F64)
    ll2 = torch.distributions.MultivariateNormal(torch.zeros(2, dtype=F64), s2).log_prob((a - g.mean) @ u2)
    torch.testing.assert_close(ll, ll2)
    # log N_K(a; μ, Σ + ε n nᵀ) + ½ log(2π ε) equals the plane density for a on the plane (any ε)
    n = torch.ones(3, dtype=F64) / math.sqrt(3)
    for eps in (1e-2, 1.0):
        thick = Gaussian(g.mean, g.cov + 1e-12 * (torch.eye(3, dtype=F64) - torch.outer(n, n)) + eps * torch.outer(n, n))
        full = gaussian_log_likelihood(a, thick, subspace="full", jitter=0.0)
        torch.testing.assert_close(full + 0.5 * math.log(2 * math.pi * eps), ll)


@pytest.mark.parametrize("dtype", [torch.float32, F64])
@pytest.mark.parametrize("case", ["singular", "near-singular", "zero", "one-hot"])
def test_eq16_value_and_gradient_are_finite(dtype, case):
    gen = torch.Generator().manual_seed(2)
    z_mean = torch.randn(4, 3, generator=gen, dtype=F64)
    z_var = torch.rand(4, 3, generator=gen, dtype=F64)
    if case == "zero":
        z_var = torch.zeros_like(z_var)
    if case == "one-hot":
        z_mean = torch.tensor([[12.0, -12.0, 0.0]], dtype=F64).expand(4, 3).clone()
    z_mean = z_mean.to(dtype).requires_grad_(True)
    z_var = z_var.to(dtype).requires_grad_(True)
    g = Softmax()(DiagGaussian(z_mean, z_var))
    if case == "near-singular":
        g = Gaussian(g.mean, g.cov + 1e-9 * torch.eye(3, dtype=dtype))
    a = torch.nn.functional.one_hot(torch.tensor([0, 1, 2, 0]), 3).to(dtype)
    ll = gaussian_log_likelihood(a, g)
    assert torch.isfinite(ll).all()
    ll.sum().backward()
    assert torch.isfinite(z_mean.grad).all() and torch.isfinite(z_var.grad).all()


def test_eq16_auto_uses_the_plane_only_for_simplex_targets_and_singular_direction():
    gen = torch.Generator().manual_seed(3)
    g = _softmax_moments(gen)
    on = torch.tensor([1.0, 0.0, 0.0], dtype=F64)
    torch.testing.assert_close(gaussian_log_likelihood(on, g), gaussian_log_likelihood(on, g, subspace="simplex"))
    off = torch.tensor([0.5, 0.0, 0.0], dtype=F64)
    torch.testing.assert_close(gaussian_log_likelihood(off, g), gaussian_log_likelihood(off, g, subspace="full"))
    thick = Gaussian(g.mean, g.cov + 0.01 * torch.eye(3, dtype=F64))  # full rank: density in R^3
    torch.testing.assert_close(gaussian_log_likelihood(on, thick), gaussian_log_likelihood(on, thick, subspace="full"))


def test_eq16_refuses_bad_input():
    g = Gaussian(torch.zeros(3), torch.eye(3))
    with pytest.raises(ValueError, match="disagree on K"):
        gaussian_log_likelihood(torch.zeros(4), g)
    with pytest.raises(ValueError, match="subspace"):
        gaussian_log_likelihood(torch.zeros(3), g, subspace="plane")
    with pytest.raises(ValueError, match="jitter"):
        gaussian_log_likelihood(torch.zeros(3), g, jitter=-1.0)
    with pytest.raises(TypeError, match="Gaussian"):
        gaussian_log_likelihood(torch.zeros(3), torch.zeros(3))
    with pytest.raises(ValueError, match="positive semi-definite"):
        gaussian_log_likelihood(torch.zeros(3), Gaussian(torch.zeros(3), -torch.eye(3)))


def test_eq13_jensen_bound_holds_strictly_on_a_small_network():
    result = check_eq13_jensen()
    assert result.passed and result.strict, result.summary()


def test_eq13_reversed_bound_fails():
    assert not check_eq13_jensen().reversed().passed


def test_eq16_moment_likelihood_lies_above_the_elbo_term():
    # the paper calls E_q[log p] ≈ log N(a; μ_a, Σ_a) a surrogate lower bound; it is an upper estimate
    result = check_eq16_direction()
    assert result.passed and result.strict, result.summary()
    assert not result.reversed().passed


def test_eq02_elbo_is_below_the_evidence():
    result = check_eq02_evidence_bound()
    assert result.passed and result.strict, result.summary()
    assert not result.reversed().passed
