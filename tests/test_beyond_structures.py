"""Chapter 10: the low-rank plus diagonal trunk (LowRankGaussian, VariationalConv1d(cov="lowrank"))."""

import math

import pytest
import torch

from trustnav_core.checks.beyond import _lowrank_case, check_lowrank_conv, structure_errors
from trustnav_core.checks.moments import random_spd
from trustnav_core.moments import (ConcatExtra, DiagGaussian, Flatten, Gaussian, LowRankGaussian, MonteCarloRule,
                                   ReLU, VariationalConv1d, VariationalLinear, build_policy)

F64 = torch.float64


def test_lowrank_conv_is_exact_with_enough_rank():
    result = check_lowrank_conv("exact")
    assert result.passed, result.summary()


def test_lowrank_conv_keeps_exact_variances_when_it_truncates():
    result = check_lowrank_conv("variances")
    assert result.passed, result.summary()


def _as_diag_mode(layer, g):
    """The diagonal mode on the same weights: right variances, no covariances."""
    diag = VariationalConv1d(layer.in_channels, layer.out_channels, layer.kernel_size, layer.stride, layer.padding,
                             cov="diag", dtype=F64)
    diag.load_state_dict(layer.state_dict())
    return diag(g.to_diag())


def _without_weight_noise(layer, g):
    """Forgets the σ_j (G + 1) term: the input covariance through the mean filters only."""
    quiet = VariationalConv1d(layer.in_channels, layer.out_channels, layer.kernel_size, layer.stride, layer.padding,
                              cov="lowrank", rank=layer.rank, noise_rank=layer.noise_rank, dtype=F64)
    quiet.load_state_dict(layer.state_dict())
    with torch.no_grad():
        quiet.weight_rho.fill_(-200.0)  # σ_j ≈ 1e-12
    return quiet(g)


def _dropping_the_diagonal_input(layer, g):
    """Forgets the input's diagonal part d (uses U Uᵀ only): the variances come out too small."""
    return layer(LowRankGaussian(g.mean, g.factor, torch.zeros_like(g.diag)))


@pytest.mark.parametrize("case,wrong", [("exact", _as_diag_mode), ("exact", _without_weight_noise),
                                        ("variances", _without_weight_noise), ("variances", _dropping_the_diagonal_input)],
                         ids=["exact-diag-mode", "exact-no-noise", "variances-no-noise", "variances-no-d"])
def test_lowrank_conv_check_fails_with_a_wrong_formula(case, wrong):
    result = check_lowrank_conv(case, moments_fn=wrong)
    assert not result.passed, result.summary()


def test_lowrank_equals_the_full_mode_algebraically_with_enough_rank():
    torch.manual_seed(0)
    full = VariationalConv1d(1, 4, 5, stride=2, padding=2, cov="full", dtype=F64)
    low = VariationalConv1d(1, 4, 5, stride=2, padding=2, cov="lowrank", rank=4 * 6, noise_rank=6, dtype=F64)
    low.load_state_dict(full.state_dict())
    x = torch.rand(3, 1, 20, dtype=F64)  # point inputs: rank(G + 1) ≤ C_in k + 1 = 6
    a = full(Gaussian.deterministic(x.flatten(-2)))
    b = low(x if False else DiagGaussian.deterministic(x)).to_full()
    torch.testing.assert_close(b.mean, a.mean)
    torch.testing.assert_close(b.cov, a.cov, atol=1e-13, rtol=1e-10)


def test_lowrank_variances_match_the_full_mode_at_every_rank():
    layer, g = _lowrank_case("variances", 3)
    full = VariationalConv1d(2, 3, 3, padding=1, cov="full", dtype=F64)
    full.load_state_dict(layer.state_dict())
    ref = full(g.to_full())
    for rank in (0, 1, 3, 10):
        layer.rank = rank
        out = layer(g)
        assert out.rank == min(rank, 2 + 3 * 1)  # never more than r_in + C_out q columns
        torch.testing.assert_close(out.var.flatten(), ref.var)
        torch.testing.assert_close(out.mean.flatten(), ref.mean)


def test_lowrank_type_conversions_sampling_and_validation():
    gen = torch.Generator().manual_seed(1)
    mean = torch.randn(2, 3, 5, generator=gen, dtype=F64)  # batch 2, map [3, 5]
    g = LowRankGaussian(mean, 0.3 * torch.randn(2, 4, 3, 5, generator=gen, dtype=F64), torch.rand(2, 3, 5, generator=gen, dtype=F64))
    full = g.to_full()
    assert full.cov.shape == (2, 15, 15) and g.rank == 4 and g.n == 15
    torch.testing.assert_close(g.var.flatten(-2), full.var)
    block = g.convert("channel")
    torch.testing.assert_close(block.to_full().cov.reshape(2, 3, 5, 3, 5).diagonal(dim1=1, dim2=3).movedim(-1, 1),
                               full.cov.reshape(2, 3, 5, 3, 5).diagonal(dim1=1, dim2=3).movedim(-1, 1))
    torch.testing.assert_close(g.to_diag().var, g.var)
    s = g.sample(200_000, gen)
    assert s.shape == (200_000, 2, 3, 5)
    emp = torch.cov(s[:, 0].reshape(200_000, 15).T)
    assert (emp - full.cov[0]).abs().max() < 0.02  # sampling error ≈ 0.003 here
    back = LowRankGaussian.from_cov(full.mean.reshape(2, 3, 5), full.cov, rank=15)
    torch.testing.assert_close(back.to_full().cov, full.cov)
    cut = LowRankGaussian.from_cov(full.mean.reshape(2, 3, 5), full.cov, rank=2)
    torch.testing.assert_close(cut.var, g.var)  # the diagonal stays exact when the rank is cut
    flat = g.flatten()
    assert flat.event_ndim == 1 and flat.mean.shape == (2, 15)
    torch.testing.assert_close(flat.to_full().cov, full.cov)
    with pytest.raises(ValueError, match="factor"):
        LowRankGaussian(mean, torch.zeros(2, 4, 3, 6, dtype=F64), torch.ones(2, 3, 5, dtype=F64))
    with pytest.raises(TypeError, match="dtype"):
        LowRankGaussian(mean, torch.zeros(2, 4, 3, 5), torch.ones(2, 3, 5, dtype=F64))
    with pytest.raises(ValueError, match="event_ndim"):
        LowRankGaussian(mean, torch.zeros(2, 4, 3, 5, dtype=F64), torch.ones(2, 3, 5, dtype=F64), event_ndim=3)
    with pytest.raises(ValueError, match="rank"):
        VariationalConv1d(1, 2, 3, cov="lowrank", rank=-1)


def test_dense_layer_flatten_and_concat_take_lowrank_exactly():
    gen = torch.Generator().manual_seed(2)
    g = LowRankGaussian(torch.randn(3, 4, generator=gen, dtype=F64), 0.4 * torch.randn(5, 3, 4, generator=gen, dtype=F64),
                        torch.rand(3, 4, generator=gen, dtype=F64))
    flat = Flatten()(g)
    assert isinstance(flat, LowRankGaussian)
    pose = DiagGaussian(torch.rand(2, generator=gen, dtype=F64), torch.rand(2, generator=gen, dtype=F64))
    joined = ConcatExtra(2)(flat, pose)
    assert isinstance(joined, LowRankGaussian) and joined.n == 14
    ref = ConcatExtra(2)(flat.to_full(), pose)
    torch.testing.assert_close(joined.to_full().cov, ref.cov)
    for out_cov in ("full", "diag"):
        lin = VariationalLinear(14, 3, output_cov=out_cov, dtype=F64)
        a, b = lin(joined), lin(ref)
        torch.testing.assert_close(a.mean, b.mean)
        torch.testing.assert_close(a.var, b.var)
        if out_cov == "full":
            torch.testing.assert_close(a.cov, b.cov)
    mc = ReLU(rule=MonteCarloRule(20_000, generator=gen))(g)
    assert isinstance(mc, LowRankGaussian) and mc.rank == g.rank


def test_lowrank_policy_runs_in_both_dtypes_with_finite_gradients_for_tied_variances():
    for dtype in (torch.float32, F64):
        torch.manual_seed(0)
        net = build_policy(n_beams=60, trunk_cov="lowrank", dtype=dtype)  # every σ_j equal at init: tied eigenvalues
        out = net(torch.rand(2, 1, 60, dtype=dtype), extra=torch.rand(2, 3, dtype=dtype))
        assert out.cov.dtype == dtype
        assert torch.linalg.eigvalsh(out.cov.double()).min() > -1e-7
        (out.mean.sum() + out.cov.sum()).backward()
        assert all(torch.isfinite(p.grad).all() for p in net.parameters() if p.grad is not None)
    ranks = [m.rank for m in net.modules() if isinstance(m, VariationalConv1d)]
    assert ranks == [m.out_channels for m in net.modules() if isinstance(m, VariationalConv1d)]
    assert {m.rank for m in build_policy(n_beams=60, trunk_cov="lowrank", trunk_rank=8).modules()
            if isinstance(m, VariationalConv1d)} == {8}


def test_other_modes_accept_a_lowrank_input():
    layer, g = _lowrank_case("variances", 4)
    for mode in ("diag", "channel", "full"):
        other = VariationalConv1d(2, 3, 3, padding=1, cov=mode, dtype=F64)
        other.load_state_dict(layer.state_dict())
        ref = other(g.convert(mode))
        torch.testing.assert_close(other(g).var, ref.var)


def test_structure_errors_are_zero_for_full_and_ordered_for_the_others():
    errs = structure_errors(4, 12, ["full", "diag", "lowrank:1", "lowrank"])
    assert errs["full"].extra["cov_rel"] == 0.0 and errs["full"].extra["trunk_rel"] == 0.0
    assert errs["diag"].extra["trunk_rel"] > 0.5  # stride-1 weight noise correlates whole channels
    assert errs["lowrank"].extra["trunk_rel"] < 0.5 * errs["lowrank:1"].extra["trunk_rel"]
    assert errs["lowrank"].extra["bytes"] < errs["full"].extra["bytes"]
