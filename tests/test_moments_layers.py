"""Layer behaviour beyond the equations: dtypes, autograd, PSD outputs, noisy inputs, bad input."""

import pytest
import torch
from torch.func import functional_call

from trustnav_core.moments import (AvgPool1d, BlockGaussian, ConcatExtra, DiagGaussian, ELU, Flatten, Gaussian,
                                   MomentSequential, ReLU, Sigmoid, Softmax, Tanh, VariationalConv1d,
                                   VariationalLinear, build_policy, gaussian_log_likelihood)

F64 = torch.float64


def _spd(n, seed, batch=()):
    gen = torch.Generator().manual_seed(seed)
    a = torch.randn(*batch, n, n, generator=gen, dtype=F64)
    return a @ a.transpose(-1, -2) / n + 0.1 * torch.eye(n, dtype=F64)


# ----------------------------------------------------------------------------- dtypes
@pytest.mark.parametrize("dtype", [torch.float32, F64])
@pytest.mark.parametrize("trunk_cov", ["diag", "channel", "full"])
def test_dtype_is_preserved_through_the_policy(dtype, trunk_cov):
    n_beams = 360 if trunk_cov == "diag" else 40
    net = build_policy(n_beams=n_beams, trunk_cov=trunk_cov, dtype=dtype)
    out = net(torch.rand(2, 1, n_beams, dtype=dtype), extra=torch.rand(2, 3, dtype=dtype))
    assert isinstance(out, Gaussian) and out.mean.dtype == dtype and out.cov.dtype == dtype
    assert out.mean.shape == (2, 3) and out.cov.shape == (2, 3, 3)


# ----------------------------------------------------------------------------- autograd
def _gradcheck_module(module, make_input, n_inputs):
    """gradcheck w.r.t. the input tensors and the module's parameters (float64, small)."""
    names = [n for n, _ in module.named_parameters()]
    params = [p.detach().clone().requires_grad_(True) for _, p in module.named_parameters()]
    inputs = [t.detach().clone().requires_grad_(True) for t in n_inputs]

    def f(*args):
        ins, ps = args[: len(inputs)], args[len(inputs):]
        out = functional_call(module, dict(zip(names, ps)), (make_input(*ins),))
        return (out.mean, out.cov if hasattr(out, "cov") else out.var)

    assert torch.autograd.gradcheck(f, (*inputs, *params), eps=1e-6, atol=1e-5)


def _full(mean, factor):
    return Gaussian(mean, factor @ factor.transpose(-1, -2) + 0.05 * torch.eye(factor.shape[-1], dtype=F64))


@pytest.mark.parametrize("output_cov", ["full", "diag"])
def test_gradcheck_linear(output_cov):
    torch.manual_seed(0)
    layer = VariationalLinear(3, 2, output_cov=output_cov, dtype=F64)
    _gradcheck_module(layer, _full, [torch.randn(3, dtype=F64), torch.randn(3, 3, dtype=F64)])
    _gradcheck_module(layer, lambda m, v: DiagGaussian(m, v.pow(2)), [torch.randn(3, dtype=F64), torch.rand(3, dtype=F64)])


@pytest.mark.parametrize("cov", ["diag", "channel", "full"])
def test_gradcheck_conv(cov):
    torch.manual_seed(1)
    layer = VariationalConv1d(2, 2, 3, stride=2, padding=1, cov=cov, dtype=F64)
    if cov == "full":
        make, ins = _full, [torch.randn(10, dtype=F64), torch.randn(10, 10, dtype=F64)]
    elif cov == "channel":
        make = lambda m, f: BlockGaussian(m, f @ f.transpose(-1, -2))
        ins = [torch.randn(2, 5, dtype=F64), torch.randn(2, 5, 5, dtype=F64)]
    else:
        make, ins = lambda m, v: DiagGaussian(m, v.pow(2)), [torch.randn(2, 5, dtype=F64), torch.rand(2, 5, dtype=F64)]
    _gradcheck_module(layer, make, ins)


@pytest.mark.parametrize("act", [ELU, Tanh, Sigmoid, Softmax, ReLU], ids=lambda a: a.__name__)
def test_gradcheck_activations(act):
    mean = torch.tensor([0.4, -0.7, 1.1], dtype=F64)  # away from ReLU's kink
    _gradcheck_module(act(), _full, [mean, torch.randn(3, 3, dtype=F64)])


def test_gradcheck_likelihood_and_kl():
    def ll(z_mean, z_logvar):
        g = Softmax()(DiagGaussian(z_mean, z_logvar.exp()))
        return gaussian_log_likelihood(torch.tensor([0.0, 1.0, 0.0], dtype=F64), g)

    assert torch.autograd.gradcheck(ll, (torch.randn(3, dtype=F64, requires_grad=True),
                                         torch.randn(3, dtype=F64, requires_grad=True)))
    from trustnav_core.moments import kl_isotropic

    def kl(wm, bm, rho):
        return kl_isotropic(wm.pow(2).sum(1) + bm.pow(2), torch.nn.functional.softplus(rho), 4, prior_var=2.0)

    args = (torch.randn(2, 3, dtype=F64, requires_grad=True), torch.randn(2, dtype=F64, requires_grad=True),
            torch.randn(2, dtype=F64, requires_grad=True))
    assert torch.autograd.gradcheck(kl, args)
    layer = VariationalLinear(3, 2, prior_var=2.0, dtype=F64)
    with torch.no_grad():
        layer.weight_mean.copy_(args[0])
        layer.bias_mean.copy_(args[1])
        layer.weight_rho.copy_(args[2])
    layer.kl().backward()
    expected = torch.autograd.grad(kl(*args), args)
    for p, g in zip((layer.weight_mean, layer.bias_mean, layer.weight_rho), expected):
        torch.testing.assert_close(p.grad, g)


def test_policy_gradients_reach_every_parameter():
    net = build_policy(n_beams=60, trunk_cov="diag", dtype=F64)
    out = net(torch.rand(2, 1, 60, dtype=F64), extra=torch.rand(2, 3, dtype=F64))
    loss = gaussian_log_likelihood(torch.eye(3, dtype=F64)[:2], out).sum() - 1e-3 * net.kl()
    loss.backward()
    for name, p in net.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
        assert p.grad.abs().sum() > 0, name


# ----------------------------------------------------------------------------- PSD and noisy inputs
@pytest.mark.parametrize("dtype", [torch.float32, F64])
@pytest.mark.parametrize("trunk_cov", ["diag", "channel", "full"])
def test_noisy_inputs_give_finite_psd_moments(dtype, trunk_cov):
    """Inputs in [0, 1] with Gaussian noise up to std 0.5: finite means, PSD covariances."""
    n_beams = {"diag": 360, "channel": 120, "full": 24}[trunk_cov]
    torch.manual_seed(2)
    net = build_policy(n_beams=n_beams, trunk_cov=trunk_cov, dtype=dtype)
    with torch.no_grad():
        for layer in net.variational_layers():
            layer.weight_rho.fill_(-2.0)  # large weight variances (σ ≈ 0.13) stress the propagation
    x = torch.rand(3, 1, n_beams, dtype=dtype)
    for std in (0.0, 0.1, 0.5):
        noisy = DiagGaussian(x, torch.full_like(x, std**2))
        out = net(noisy, extra=torch.rand(3, 3, dtype=dtype))
        assert torch.isfinite(out.mean).all() and torch.isfinite(out.cov).all()
        evals = torch.linalg.eigvalsh(out.cov.double())
        assert (evals >= -1e-6 * evals.abs().max()).all()
        ll = gaussian_log_likelihood(torch.eye(3, dtype=dtype), out)
        assert torch.isfinite(ll).all()
        sampled_input = x + std * torch.randn_like(x)
        assert torch.isfinite(net.mean_forward(sampled_input, torch.rand(3, 3, dtype=dtype))).all()


def test_trunk_covariances_are_psd_layer_by_layer():
    torch.manual_seed(3)
    for cov in ("channel", "full"):
        x = Gaussian(torch.rand(2 * 12, dtype=F64), _spd(24, 3)) if cov == "full" else \
            BlockGaussian(torch.rand(2, 12, dtype=F64), _spd(12, 3, batch=(2,)))
        h = x
        for layer in (VariationalConv1d(2, 3, 3, padding=1, cov=cov, dtype=F64), ELU(),
                      VariationalConv1d(3, 2, 5, stride=2, padding=2, cov=cov, dtype=F64), AvgPool1d(2, channels=2)):
            h = layer(h)
            assert torch.linalg.eigvalsh(h.cov).min() > -1e-10


# ----------------------------------------------------------------------------- deterministic mode and sampling
def test_mean_mode_equals_plain_torch_layers():
    torch.manual_seed(4)
    conv = VariationalConv1d(2, 4, 3, stride=2, padding=1)
    lin = VariationalLinear(8, 3)
    ref_conv = torch.nn.Conv1d(2, 4, 3, stride=2, padding=1)
    ref_lin = torch.nn.Linear(8, 3)
    with torch.no_grad():
        ref_conv.weight.copy_(conv.weight_mean)
        ref_conv.bias.copy_(conv.bias_mean)
        ref_lin.weight.copy_(lin.weight_mean)
        ref_lin.bias.copy_(lin.bias_mean)
    x = torch.randn(5, 2, 4)
    net = MomentSequential(conv, ReLU(), Flatten(), lin, mode="mean")
    ref = ref_lin(torch.relu(ref_conv(x)).flatten(1))
    torch.testing.assert_close(net(x), ref)
    net.mode = "moments"
    torch.testing.assert_close(net(x).mean, ref)  # a point input through moments: same mean at the head


def test_sample_forward_mean_and_covariance_match_exact_moments_of_a_linear_net():
    torch.manual_seed(5)
    net = MomentSequential(VariationalLinear(4, 3, dtype=F64), VariationalLinear(3, 2, dtype=F64))
    x = torch.randn(4, dtype=F64)
    exact = net(x)  # linear layers: propagation is exact
    samples = net.sample_forward(x, 200_000, generator=torch.Generator().manual_seed(0), chunk_size=50_000)
    from trustnav_core.checks import CheckResult, sample_moments
    m = sample_moments(samples.detach().numpy())
    assert CheckResult("cov", exact.cov.detach().numpy(), m["cov"], m["cov_se"]).passed
    assert CheckResult("mean", exact.mean.detach().numpy(), m["mean"], m["mean_se"]).passed


def test_batch_dims_broadcast():
    layer = VariationalLinear(3, 2, dtype=F64)
    g = Gaussian(torch.randn(4, 5, 3, dtype=F64), torch.eye(3, dtype=F64))  # cov broadcasts over [4, 5]
    out = layer(g)
    assert out.mean.shape == (4, 5, 2) and out.cov.shape == (4, 5, 2, 2)
    single = layer(Gaussian(g.mean[1, 2], torch.eye(3, dtype=F64)))
    torch.testing.assert_close(out.cov[1, 2], single.cov)


@pytest.mark.parametrize("shapes", [((4, 5), (4, 5)), ((), ()), ((4, 5), (5,)), ((1,), (3,)), ((4, 1), (1, 6), (6,)),
                                    ((2, 3), (2, 3), (2, 3))])
def test_the_moment_types_broadcast_shapes_as_torch_does(shapes):
    from trustnav_core.moments.gaussian import broadcast_shapes
    got = broadcast_shapes(*(torch.Size(s) for s in shapes))
    assert isinstance(got, torch.Size) and got == torch.broadcast_shapes(*shapes)


def test_the_moment_types_refuse_shapes_that_do_not_broadcast_as_torch_does():
    from trustnav_core.moments.gaussian import broadcast_shapes
    with pytest.raises(RuntimeError):
        broadcast_shapes(torch.Size((3,)), torch.Size((4,)))
    with pytest.raises(ValueError, match="do not broadcast"):
        Gaussian(torch.zeros(3, 2), torch.zeros(4, 2, 2))


def test_pooling_is_exact_and_consistent_across_types():
    gen = torch.Generator().manual_seed(6)
    mean = torch.randn(2, 8, generator=gen, dtype=F64)
    full = Gaussian(mean.flatten(), _spd(16, 6))
    pool = AvgPool1d(2, channels=2)
    out = pool(full)
    a = torch.zeros(8, 16, dtype=F64)
    for c in range(2):
        for i in range(4):
            a[c * 4 + i, c * 8 + 2 * i: c * 8 + 2 * i + 2] = 0.5
    torch.testing.assert_close(out.mean, a @ full.mean)
    torch.testing.assert_close(out.cov, a @ full.cov @ a.T)
    torch.testing.assert_close(pool(full.convert("channel", 2)).to_full().cov, out.convert("channel", 2).to_full().cov)
    diag = DiagGaussian(mean, full.var.view(2, 8))
    torch.testing.assert_close(pool(diag).var, pool(diag.convert("channel")).var)


def test_concat_extra_joins_a_deterministic_vector():
    g = Gaussian(torch.randn(2, 4, dtype=F64), _spd(4, 7, batch=(2,)))
    cat = ConcatExtra(3)
    pose = torch.rand(2, 3, dtype=F64)
    out = cat(g, pose)
    torch.testing.assert_close(out.mean[:, 4:], pose)
    torch.testing.assert_close(out.cov[:, :4, :4], g.cov)
    assert (out.cov[:, 4:, :] == 0).all() and (out.cov[:, :, 4:] == 0).all()
    d = cat(g.to_diag(), pose)
    assert isinstance(d, DiagGaussian) and (d.var[:, 4:] == 0).all()


# ----------------------------------------------------------------------------- errors
def test_clear_errors_for_bad_shapes_and_arguments():
    with pytest.raises(ValueError, match=r"\[\.\.\., n, n\]"):
        Gaussian(torch.zeros(3), torch.zeros(3, 2))
    with pytest.raises(ValueError, match="disagree on n"):
        Gaussian(torch.zeros(3), torch.zeros(2, 2))
    with pytest.raises(TypeError, match="torch.Tensor"):
        Gaussian([0.0], torch.zeros(1, 1))
    with pytest.raises(TypeError, match="floating-point"):
        Gaussian(torch.zeros(2, dtype=torch.long), torch.zeros(2, 2, dtype=torch.long))
    with pytest.raises(TypeError, match="share a dtype"):
        Gaussian(torch.zeros(2), torch.zeros(2, 2, dtype=F64))
    with pytest.raises(ValueError, match="broadcast"):
        DiagGaussian(torch.zeros(3), torch.zeros(4))
    with pytest.raises(ValueError, match="input features"):
        VariationalLinear(3, 2)(Gaussian(torch.zeros(4), torch.eye(4)))
    with pytest.raises(ValueError, match="positive int"):
        VariationalLinear(0, 2)
    with pytest.raises(ValueError, match="output_cov"):
        VariationalLinear(2, 2, output_cov="block")
    with pytest.raises(ValueError, match="cov must be one of"):
        VariationalConv1d(1, 2, 3, cov="dense")
    with pytest.raises(ValueError, match=r"\[\.\.\., 2, L\]"):
        VariationalConv1d(2, 2, 3)(torch.zeros(1, 3, 10))
    with pytest.raises(ValueError, match="too short"):
        VariationalConv1d(1, 1, 5)(torch.zeros(1, 1, 3))
    with pytest.raises(ValueError, match="same"):
        VariationalConv1d(1, 1, 4, padding="same")
    with pytest.raises(ValueError, match="flattened map of 2 channels"):
        VariationalConv1d(2, 2, 3, cov="full")(Gaussian(torch.zeros(5), torch.eye(5)))
    with pytest.raises(TypeError, match="expects a Tensor"):
        VariationalLinear(2, 2)("x")
    with pytest.raises(ValueError, match="channels"):
        AvgPool1d(2)(Gaussian(torch.zeros(4), torch.eye(4)))
    with pytest.raises(ValueError, match="extra"):
        MomentSequential(Flatten(), ConcatExtra(3))(torch.zeros(2, 1, 4))
    with pytest.raises(ValueError, match="mode"):
        MomentSequential(ReLU(), mode="sampling")
    with pytest.raises(TypeError, match="moment layer"):
        MomentSequential(torch.nn.ReLU())
    with pytest.raises(TypeError, match="plain tensors"):
        MomentSequential(ReLU(), mode="mean")(DiagGaussian(torch.zeros(2), torch.ones(2)))
    with pytest.raises(TypeError, match="dtype"):
        VariationalLinear(3, 2, dtype=torch.float32)(Gaussian.deterministic(torch.zeros(3, dtype=F64)))
    with pytest.raises(TypeError, match="dtype"):
        VariationalConv1d(1, 2, 3, dtype=torch.float32)(torch.zeros(1, 1, 8, dtype=F64))
    with pytest.raises(ValueError, match="n_samples"):
        VariationalLinear(2, 2).sample_weights(0)
