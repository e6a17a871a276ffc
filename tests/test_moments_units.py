"""Small exact checks of moment-library pieces the Monte Carlo checks do not reach on their own: the
conversions between moment types, point masses, the samplers' arguments, batch dimensions, and the
rules' bookkeeping (book chapters 2, 3 and 10). Each asserts a value, not only a shape."""

from __future__ import annotations

import pytest
import torch

from trustnav_core.moments import (ELU, BlockGaussian, ConcatExtra, DiagGaussian, Gaussian, LowRankGaussian,
                                   MomentSequential, ReLU, Sigmoid, Tanh, VariationalLinear)
from trustnav_core.moments.activations import MomentActivation
from trustnav_core.moments.mc import sample_outputs
from trustnav_core.moments.printed import printed_eq7_cov
from trustnav_core.moments.rules import MonteCarloRule
from trustnav_core.moments.unscented import UnscentedRule

F64 = torch.float64


def _gen(seed):
    return torch.Generator().manual_seed(seed)


def _full(n, seed=0, batch=()):
    g = _gen(seed)
    a = torch.randn(*batch, n, n, generator=g, dtype=F64)
    return Gaussian(torch.randn(*batch, n, generator=g, dtype=F64), a @ a.transpose(-1, -2) / n + 0.1 * torch.eye(n, dtype=F64))


@pytest.mark.parametrize("act", [ReLU(), ELU(alpha=0.7), Tanh(), Sigmoid()], ids=lambda a: type(a).__name__)
def test_eq08_scaled_variance_is_var_times_the_squared_derivative(act):
    """The generic ``f_and_scaled_var`` (what a new activation inherits) and each fused override
    both give (f(x), v f'(x)²)."""
    x = torch.linspace(-3, 3, 25, dtype=F64)
    v = torch.rand(25, generator=_gen(1), dtype=F64)
    expected = (act.f(x), v * act.derivative(x) ** 2)
    for y, sv in (MomentActivation.f_and_scaled_var(act, x, v), act.f_and_scaled_var(x, v)):
        torch.testing.assert_close(y, expected[0], rtol=1e-14, atol=1e-15)
        torch.testing.assert_close(sv, expected[1], rtol=1e-14, atol=1e-15)


def test_one_weight_draw_is_allowed_and_zero_is_refused():
    layer = VariationalLinear(4, 3, bias=True).double()
    w, b = layer.sample_weights(1, generator=_gen(0))
    assert w.shape == (1, 3, 4) and b.shape == (1, 3)
    std = layer.weight_var.sqrt()
    eps = torch.randn(1, 3, 4, generator=_gen(0), dtype=F64)  # the same draw, by hand
    torch.testing.assert_close(w, layer.weight_mean + std[:, None] * eps, rtol=1e-14, atol=1e-15)  # addcmul rounds once
    with pytest.raises(ValueError, match="positive int"):
        layer.sample_weights(0)


def test_a_full_gaussian_converts_to_each_structure_of_a_map():
    c, length = 2, 3
    g = _full(c * length, batch=(2,))
    mean = g.mean.unflatten(-1, (c, length))
    d = g.convert("diag", channels=c)
    assert isinstance(d, DiagGaussian)
    torch.testing.assert_close(d.mean, mean, rtol=0, atol=0)
    torch.testing.assert_close(d.var, g.var.unflatten(-1, (c, length)), rtol=0, atol=0)
    blocks = g.convert("channel", channels=c)
    assert isinstance(blocks, BlockGaussian)
    torch.testing.assert_close(blocks.mean, mean, rtol=0, atol=0)
    for k in range(c):
        s = slice(k * length, (k + 1) * length)
        torch.testing.assert_close(blocks.cov[:, k], g.cov[:, s, s], rtol=0, atol=0)
    assert g.convert("full", channels=c) is g and g.convert("full") is g
    lowrank = g.convert("lowrank", channels=c, rank=c * length)  # full rank: the covariance itself
    torch.testing.assert_close(lowrank.to_full().cov, g.cov, rtol=1e-10, atol=1e-12)


def test_a_low_rank_point_mass_has_rank_zero_and_no_covariance():
    x = torch.randn(2, 3, 4, generator=_gen(0), dtype=F64)
    p = LowRankGaussian.deterministic(x)
    assert p.rank == 0 and p.factor.shape == (2, 0, 3, 4)
    torch.testing.assert_close(p.mean, x, rtol=0, atol=0)
    assert torch.count_nonzero(p.to_full().cov) == 0


def test_sample_outputs_of_a_single_layer_samples_the_input_with_the_weights():
    layer = VariationalLinear(3, 2).double()
    x = DiagGaussian(torch.tensor([[0.5, -1.0, 2.0]], dtype=F64), torch.tensor([[0.2, 0.1, 0.3]], dtype=F64))
    out = sample_outputs(layer, x, 5, generator=_gen(4))
    g = _gen(4)
    by_hand = layer.sampled(x.sample(5, g), g)  # input draw, then weight draw, from one generator
    torch.testing.assert_close(out, by_hand, rtol=0, atol=0)
    point = sample_outputs(layer, x.mean, 5, generator=_gen(4))
    torch.testing.assert_close(point, layer.sampled(x.mean.expand(5, 1, 3), _gen(4)), rtol=0, atol=0)


def test_sample_outputs_of_a_sequence_passes_its_chunk_size_on():
    net = MomentSequential(VariationalLinear(3, 4), ELU(), VariationalLinear(4, 2)).double()
    x = torch.randn(2, 3, generator=_gen(0), dtype=F64)
    chunked = sample_outputs(net, x, 7, generator=_gen(1), chunk_size=3)
    torch.testing.assert_close(chunked, net.sample_forward(x, 7, generator=_gen(1), chunk_size=3), rtol=0, atol=0)
    whole = net.sample_forward(x, 7, generator=_gen(1))
    assert not torch.equal(chunked, whole)  # chunks draw in another order: the argument is observable


def test_printed_eq7_covariance_of_a_batch_is_the_covariance_of_each_item():
    from trustnav_core.checks.moments import random_correlated_rows

    g = _gen(0)
    rows = [random_correlated_rows(3, 4, g) for _ in range(2)]
    mw, vw = torch.randn(4, 2, generator=g, dtype=F64), torch.rand(2, generator=g, dtype=F64) + 0.1
    batched = printed_eq7_cov(torch.stack([m for m, _ in rows]), torch.stack([c for _, c in rows]), mw, vw)
    for b, (m, c) in enumerate(rows):
        torch.testing.assert_close(batched[b], printed_eq7_cov(m, c, mw, vw), rtol=1e-12, atol=1e-14)  # round-off of the batched einsum


def test_concat_extra_of_two_full_gaussians_is_block_diagonal():
    x, e = _full(3, seed=1, batch=(2,)), _full(2, seed=2, batch=(2,))
    out = ConcatExtra(2)(x, extra=e)
    torch.testing.assert_close(out.mean, torch.cat([x.mean, e.mean], -1), rtol=0, atol=0)
    expected = torch.stack([torch.block_diag(x.cov[i], e.cov[i]) for i in range(2)])
    torch.testing.assert_close(out.cov, expected, rtol=0, atol=0)


def test_monte_carlo_rule_draws_from_its_generator():
    g = DiagGaussian(torch.tensor([0.3, -0.2], dtype=F64), torch.tensor([0.5, 0.1], dtype=F64))
    a, b, c = (ELU(rule=MonteCarloRule(200, generator=_gen(s)))(g) for s in (7, 7, 8))
    torch.testing.assert_close(a.var, b.var, rtol=0, atol=0)
    torch.testing.assert_close(a.mean, b.mean, rtol=0, atol=0)
    assert not torch.equal(a.mean, c.mean)


def test_unscented_rule_on_entries_without_variance():
    """A zero-variance entry is a point: its output is f(μ) with zero variance and zero covariance,
    and the statistical-linearisation slope there is f'(μ) — no 0/0 reaches the cross terms."""
    cov = torch.tensor([[0.4, 0.0, 0.1], [0.0, 0.0, 0.0], [0.1, 0.0, 0.3]], dtype=F64)
    g = Gaussian(torch.tensor([0.2, -0.5, 1.0], dtype=F64), cov)
    rule = UnscentedRule()
    act = ELU(rule=rule)
    out = act(g)
    assert torch.isfinite(out.cov).all()
    torch.testing.assert_close(out.mean[1], act.f(torch.tensor(-0.5, dtype=F64)), rtol=1e-15, atol=0)
    assert torch.count_nonzero(out.cov[1]) == 0 and torch.count_nonzero(out.cov[:, 1]) == 0
    _, _, slope = rule._marginal(act, g.mean, g.var)
    assert slope[1] == act.derivative(torch.tensor(-0.5, dtype=F64))


def test_argument_errors_name_the_offending_argument():
    from trustnav_core.moments.product import product_moments

    mx, cx = torch.zeros(2, 3, dtype=F64), torch.eye(6, dtype=F64)
    mw, vw = torch.zeros(3, 2, dtype=F64), torch.ones(2, dtype=F64)
    for k, name in enumerate(("mean_x", "cov_x", "mean_w", "var_w")):
        args = [mx, cx, mw, vw]
        args[k] = args[k].long()
        with pytest.raises(TypeError, match=f"^{name} must be a floating-point"):
            product_moments(*args)
    for kwargs, name in (({"alpha": float("nan")}, "alpha"), ({"beta": float("inf")}, "beta")):
        with pytest.raises(ValueError, match=f"^{name} must be a finite number"):
            UnscentedRule(**kwargs)


def test_sample_forward_draws_a_moment_input_from_the_generator_too():
    """A Gaussian-type input is sampled from the same generator as the weights: equal seeds give
    equal samples, whatever torch's global generator has done in between."""
    net = MomentSequential(VariationalLinear(3, 4), ELU(), VariationalLinear(4, 2)).double()
    x = DiagGaussian(torch.tensor([[0.5, -1.0, 2.0]], dtype=F64), torch.tensor([[0.2, 0.1, 0.3]], dtype=F64))
    a = net.sample_forward(x, 6, generator=_gen(3))
    torch.randn(100)  # moves the global generator
    b = net.sample_forward(x, 6, generator=_gen(3))
    torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert not torch.equal(a, net.sample_forward(x, 6, generator=_gen(4)))


def test_conv_padding_same_keeps_the_length_and_needs_stride_one_and_an_odd_kernel():
    from trustnav_core.moments import VariationalConv1d

    for k in (1, 3, 5):
        conv = VariationalConv1d(2, 3, k, padding="same")
        assert conv.padding == (k - 1) // 2 and conv.output_length(11) == 11
        assert conv(torch.zeros(1, 2, 11)).shape == (1, 3, 11)
    for kwargs in ({"kernel_size": 3, "stride": 2}, {"kernel_size": 4}):
        with pytest.raises(ValueError, match="padding='same' needs stride 1 and an odd kernel_size"):
            VariationalConv1d(2, 3, padding="same", **kwargs)


def test_weight_derived_maps_are_recomputed_after_every_kind_of_weight_change():
    """The no-grad forward reuses maps derived from the weights (``VariationalLayer.derived``) until a
    weight changes: after an in-place edit, ``load_state_dict``, a default optimizer step and a
    fused one followed by ``increment_version``, it equals the forward with gradients on (which
    never reads the cache) bit for bit; a fused step alone leaves the version counter unchanged,
    which is why the agents' learner bumps it."""
    from trustnav_core.agents.networks import build_actor

    torch.manual_seed(3)
    net = build_actor("trust-nav")
    x, pose = torch.rand(2, 1, 360), torch.rand(2, 3)

    def agrees() -> bool:
        with torch.no_grad():
            cached = net(x, extra=pose)
        fresh = net(x, extra=pose)  # gradients on: computed afresh
        return torch.equal(cached.mean, fresh.mean.detach()) and torch.equal(cached.cov, fresh.cov.detach())

    assert agrees()
    head = net.variational_layers()[-1]
    with torch.no_grad():
        head.weight_mean.mul_(1.5)
    assert agrees()
    state = {k: v + 0.01 for k, v in net.state_dict().items()}
    net.load_state_dict(state)
    assert agrees()
    params = list(net.parameters())
    for fused in (False, True):
        for p in params:
            p.grad = torch.full_like(p, 0.3)
        versions = [p._version for p in params]
        torch.optim.Adam(params, lr=0.05, fused=fused).step()
        assert ([p._version for p in params] == versions) == fused  # a fused step does not bump them
        if fused:
            assert not agrees()  # so the cache is stale ...
            torch.autograd.graph.increment_version(params)
        assert agrees()  # ... until they are bumped
