"""Eq. 5–7: moments of Z = XW, dense and conv layers — Monte Carlo checks and their failure twins."""

import numpy as np
import pytest
import torch

from trustnav_core.checks.moments import (check_conv_layer, check_eq07_product, check_linear_layer,
                                          printed_linear_moments, random_correlated_rows)
from trustnav_core.moments import Gaussian, VariationalConv1d, VariationalLinear
from trustnav_core.moments.printed import printed_eq7_cov
from trustnav_core.moments.product import product_moments

F64 = torch.float64


def test_eq07_product_moments_match_monte_carlo():
    result = check_eq07_product()
    assert result.passed, result.summary()


@pytest.mark.parametrize("shape", [(1, 4, 3), (4, 2, 2)])
def test_eq07_product_moments_other_shapes(shape):
    n, d, m = shape
    result = check_eq07_product(n=n, d=d, m=m, seed=11)
    assert result.passed, result.summary()


def test_eq07_printed_offdiagonals_fail_monte_carlo():
    result = check_eq07_product(cov_fn=printed_eq7_cov)
    assert not result.passed
    assert result.max_abs_z > 50, result.summary()


def test_eq07_printed_diagonal_agrees_with_derivation():
    # The printed Eq. 7 is right for p = q; its errors are all off the diagonal.
    gen = torch.Generator().manual_seed(0)
    mx, cx = random_correlated_rows(3, 4, gen)
    mw, vw = torch.randn(4, 2, generator=gen, dtype=F64), torch.rand(2, generator=gen, dtype=F64) + 0.1
    _, ours = product_moments(mx, cx, mw, vw)
    printed = printed_eq7_cov(mx, cx, mw, vw)
    torch.testing.assert_close(torch.diagonal(printed), torch.diagonal(ours))
    off = ~torch.eye(6, dtype=torch.bool)
    assert (printed - ours)[off].abs().max() > 0.1


def test_eq07_product_covariance_is_symmetric_psd():
    gen = torch.Generator().manual_seed(1)
    mx, cx = random_correlated_rows(3, 3, gen)
    _, cov = product_moments(mx, cx, torch.randn(3, 4, generator=gen, dtype=F64), torch.rand(4, dtype=F64))
    torch.testing.assert_close(cov, cov.T)
    assert torch.linalg.eigvalsh(cov).min() > -1e-10


def test_eq07_dense_layer_matches_monte_carlo():
    result = check_linear_layer()
    assert result.passed, result.summary()


def test_eq07_dense_layer_with_printed_formula_fails():
    result = check_linear_layer(moments_fn=printed_linear_moments)
    assert not result.passed, result.summary()


def test_eq07_dense_layer_is_the_product_with_one_row():
    # VariationalLinear == product_moments with n = 1 and the bias as a weight on a constant 1.
    gen = torch.Generator().manual_seed(2)
    layer = VariationalLinear(5, 3, dtype=F64)
    g = Gaussian(torch.randn(5, generator=gen, dtype=F64), torch.eye(5, dtype=F64) * 0.3 + 0.1)
    out = layer(g)
    mx = torch.cat([g.mean, torch.ones(1, dtype=F64)])[None]
    cx = torch.nn.functional.pad(g.cov, (0, 1, 0, 1))
    mw = torch.cat([layer.weight_mean, layer.bias_mean[:, None]], 1).T
    mz, cz = product_moments(mx, cx, mw, layer.weight_var)
    torch.testing.assert_close(out.mean, mz)
    torch.testing.assert_close(out.cov, cz)


@pytest.mark.parametrize("mode", ["full", "channel", "diag"])
def test_eq07_conv_modes_match_monte_carlo(mode):
    result = check_conv_layer(mode)
    assert result.passed, result.summary()


def test_eq07_conv_full_check_fails_when_cross_channel_covariances_are_dropped():
    def channel_only(layer, g):
        blocky = VariationalConv1d(layer.in_channels, layer.out_channels, layer.kernel_size, layer.stride,
                                   layer.padding, cov="channel", dtype=F64)
        blocky.load_state_dict(layer.state_dict())
        return blocky(g.convert("channel", layer.in_channels))

    result = check_conv_layer("full", moments_fn=channel_only)
    assert not result.passed, result.summary()


def test_eq07_conv_diag_check_fails_without_the_mean_times_weight_noise_term():
    # Dropping σ_j (‖μ_xi‖² + 1) — the weight noise seen through the input means — must fail.
    from trustnav_core.moments import DiagGaussian

    def no_mean_noise(layer, g):
        mean = torch.nn.functional.conv1d(g.mean, layer.weight_mean, layer.bias_mean, layer.stride, layer.padding)
        w2 = layer.weight_mean.pow(2) + layer.weight_var[:, None, None]
        var = torch.nn.functional.conv1d(g.var, w2, None, layer.stride, layer.padding)
        return DiagGaussian(mean, var)

    result = check_conv_layer("diag", moments_fn=no_mean_noise)
    assert not result.passed, result.summary()


def test_eq07_conv_full_equals_im2col_product():
    """The conv layer is Eq. 7 on the im2col matrix (correlated patch rows), up to the order of vec."""
    gen = torch.Generator().manual_seed(3)
    c, length, c_out, k, s, p = 2, 7, 3, 3, 2, 1
    layer = VariationalConv1d(c, c_out, k, stride=s, padding=p, cov="full", dtype=F64)
    mu = torch.randn(c * length, generator=gen, dtype=F64)
    a = torch.randn(c * length, c * length, generator=gen, dtype=F64)
    g = Gaussian(mu, a @ a.T / (c * length))
    out = layer(g)
    l_out = layer.output_length(length)
    d = c * k + 1  # patch plus the constant input of the bias
    sel = torch.zeros(l_out * d, c * length + 1, dtype=F64)  # vec(X) = sel @ [x; 1]
    for i in range(l_out):
        for ch in range(c):
            for t in range(k):
                pos = s * i + t - p
                if 0 <= pos < length:
                    sel[i * d + ch * k + t, ch * length + pos] = 1.0
        sel[i * d + d - 1, -1] = 1.0
    x_aug_mean = torch.cat([mu, torch.ones(1, dtype=F64)])
    x_aug_cov = torch.nn.functional.pad(g.cov, (0, 1, 0, 1))
    mw = torch.cat([layer.weight_mean.reshape(c_out, -1), layer.bias_mean[:, None]], 1).T  # [d, m]
    mz, cz = product_moments((sel @ x_aug_mean).reshape(l_out, d), sel @ x_aug_cov @ sel.T, mw, layer.weight_var)
    perm = torch.tensor([i * c_out + j for j in range(c_out) for i in range(l_out)])  # paper order -> ours
    torch.testing.assert_close(out.mean, mz[perm])
    torch.testing.assert_close(out.cov, cz[perm][:, perm])


def test_eq07_conv_channel_mode_exact_for_deterministic_input():
    # For a point input every covariance comes from the weight noise, which is block-diagonal by
    # channel: the channel mode equals the full mode's blocks, and the full cross-channel blocks vanish.
    gen = torch.Generator().manual_seed(4)
    x = torch.rand(2, 10, generator=gen, dtype=F64)
    full = VariationalConv1d(2, 3, 3, padding=1, cov="full", dtype=F64)
    chan = VariationalConv1d(2, 3, 3, padding=1, cov="channel", dtype=F64)
    chan.load_state_dict(full.state_dict())
    out_full = full(Gaussian.deterministic(x.flatten()))
    out_chan = chan(Gaussian.deterministic(x.flatten()))
    torch.testing.assert_close(out_chan.to_full().cov, out_full.cov)


def test_eq07_conv_sampler_matches_torch_conv():
    gen = torch.Generator().manual_seed(5)
    layer = VariationalConv1d(3, 4, 5, stride=2, padding=2, dtype=F64)
    x = torch.randn(2, 6, 3, 20, generator=gen, dtype=F64)
    torch.manual_seed(0)
    y = layer.sampled(x)
    torch.manual_seed(0)
    w, b = layer.sample_weights(2)
    ref = torch.stack([torch.nn.functional.conv1d(x[i], w[i], b[i], stride=2, padding=2) for i in range(2)])
    torch.testing.assert_close(y, ref)
    # shared (expanded) input takes the one-GEMM path and must agree
    xe = x[0:1].expand(2, *x.shape[1:])
    torch.manual_seed(0)
    ye = layer.sampled(xe)
    ref_e = torch.stack([torch.nn.functional.conv1d(x[0], w[i], b[i], stride=2, padding=2) for i in range(2)])
    torch.testing.assert_close(ye, ref_e)


def test_eq07_point_input_fast_path_equals_the_general_diag_path():
    from trustnav_core.moments import DiagGaussian

    torch.manual_seed(6)
    layer = VariationalConv1d(2, 4, 5, stride=2, padding=2, cov="diag", dtype=F64)
    x = torch.rand(3, 2, 17, dtype=F64)
    fast = layer(DiagGaussian.deterministic(x))
    general = layer(DiagGaussian(x, torch.zeros_like(x)))
    assert DiagGaussian.deterministic(x).is_point and not DiagGaussian(x, torch.zeros_like(x)).is_point
    torch.testing.assert_close(fast.mean, general.mean)
    torch.testing.assert_close(fast.var, general.var)


@pytest.mark.parametrize("stride", [1, 2])
def test_eq07_pointwise_conv_sampler_matches_torch_conv(stride):
    gen = torch.Generator().manual_seed(7)
    layer = VariationalConv1d(3, 4, 1, stride=stride, dtype=F64)
    x = torch.randn(2, 5, 3, 9, generator=gen, dtype=F64)
    torch.manual_seed(1)
    y = layer.sampled(x)
    torch.manual_seed(1)
    w, b = layer.sample_weights(2)
    ref = torch.stack([torch.nn.functional.conv1d(x[i], w[i], b[i], stride=stride) for i in range(2)])
    torch.testing.assert_close(y, ref)
