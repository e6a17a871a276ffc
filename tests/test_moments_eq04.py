"""Eq. 4: the closed-form KL for any prior variance c, against torch.distributions and Monte Carlo."""

import pytest
import torch

from trustnav_core.checks.moments import check_eq04_kl, kl_torch_reference
from trustnav_core.moments import MomentSequential, ReLU, VariationalConv1d, VariationalLinear, kl_isotropic
from trustnav_core.moments.printed import printed_eq4_kl

F64 = torch.float64


def printed_kl(layer):
    return printed_eq4_kl(layer.mean_sq_norm(), layer.weight_var, layer.dim_per_output, layer.prior_var)


@pytest.mark.parametrize("c", [0.3, 2.0])
def test_eq04_kl_matches_monte_carlo_for_prior_variance_not_one(c):
    result = check_eq04_kl(prior_var=c)
    assert result.passed, result.summary()


def test_eq04_printed_kl_fails_for_prior_variance_not_one():
    result = check_eq04_kl(prior_var=2.0, kl_fn=printed_kl)
    assert not result.passed and result.max_abs_z > 50, result.summary()


def test_eq04_printed_kl_is_right_at_c_equal_one():
    # The same check passes the printed form at c = 1: the error is exactly the missing 1/c.
    assert check_eq04_kl(prior_var=1.0, kl_fn=printed_kl).passed


@pytest.mark.parametrize("c", [0.5, 1.0, 3.0])
@pytest.mark.parametrize("kind", ["linear", "conv"])
def test_eq04_kl_equals_torch_distributions(c, kind):
    torch.manual_seed(0)
    layer = VariationalLinear(6, 4, prior_var=c, dtype=F64) if kind == "linear" else \
        VariationalConv1d(3, 5, 3, prior_var=c, dtype=F64)
    with torch.no_grad():
        layer.weight_rho.uniform_(-3, 1)
        layer.weight_mean.mul_(3)
    torch.testing.assert_close(layer.kl(), kl_torch_reference(layer))


def test_eq04_kl_without_bias_counts_fan_in_only():
    layer = VariationalLinear(4, 2, prior_var=2.0, bias=False, dtype=F64)
    assert layer.dim_per_output == 4
    torch.testing.assert_close(layer.kl(), kl_torch_reference(layer))


def test_eq04_kl_is_zero_at_the_prior_and_positive_elsewhere():
    layer = VariationalLinear(3, 2, prior_var=0.7, dtype=F64)
    with torch.no_grad():
        layer.weight_mean.zero_()
        layer.bias_mean.zero_()
        layer.weight_rho.fill_(torch.log(torch.expm1(torch.tensor(0.7, dtype=F64))).item())
    assert abs(layer.kl().item()) < 1e-10
    with torch.no_grad():
        layer.weight_mean.fill_(0.1)
    assert layer.kl().item() > 0


def test_eq04_container_kl_sums_layers_and_has_gradients():
    net = MomentSequential(VariationalLinear(3, 4, prior_var=2.0, dtype=F64), ReLU(),
                           VariationalLinear(4, 2, prior_var=2.0, dtype=F64))
    total = net.kl()
    torch.testing.assert_close(total, net[0].kl() + net[2].kl())
    total.backward()
    for p in net.parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all()


def test_eq04_kl_refuses_bad_arguments():
    with pytest.raises(ValueError, match="prior_var"):
        kl_isotropic(torch.ones(2), torch.ones(2), 3, prior_var=0.0)
    with pytest.raises(ValueError, match="dim"):
        kl_isotropic(torch.ones(2), torch.ones(2), 0, prior_var=1.0)
    with pytest.raises(ValueError, match="match"):
        kl_isotropic(torch.ones(2), torch.ones(3), 3, prior_var=1.0)
    with pytest.raises(ValueError, match="prior_var"):
        VariationalLinear(2, 2, prior_var=-1.0)
