"""The §4.1 policy builder: shapes, the three ways to run it, and what it reuses."""

import numpy as np
import pytest
import torch

from trustnav_core.checks import CheckResult, sample_moments
from trustnav_core.moments import (ConcatExtra, DiagGaussian, Flatten, Gaussian, MomentSequential, VariationalLinear,
                                   build_policy)
from trustnav_core.moments.architectures import TRUNK_LAYERS, trunk_lengths


def test_trunk_lengths_and_layer_count():
    assert trunk_lengths() == [360, 180, 90, 45, 23, 23, 12, 12, 12, 12]
    net = build_policy()
    assert len(net.variational_layers()) == 10  # nine conv layers and the dense head (§4.1)
    filters = [layer.out_channels for layer in net.variational_layers()[:-1]]
    kernels = [layer.kernel_size for layer in net.variational_layers()[:-1]]
    assert filters == [32] * 3 + [64] * 3 + [128] * 3 and kernels == [5] * 3 + [3] * 3 + [1] * 3
    assert net.variational_layers()[-1].in_features == 128 * 12 + 3


def test_policy_moments_mean_and_sampling_agree_in_the_mean():
    torch.manual_seed(0)
    net = build_policy(dtype=torch.float64)
    x, pose = torch.rand(2, 1, 360, dtype=torch.float64), torch.rand(2, 3, dtype=torch.float64)
    g = net(x, extra=pose)
    det = net.mean_forward(x, pose)
    assert isinstance(g, Gaussian) and g.cov.shape == (2, 3, 3)
    torch.testing.assert_close(g.mean, det)  # a point input: the Taylor mean is f(μ) all the way
    torch.testing.assert_close(g.mean.sum(-1), torch.ones(2, dtype=torch.float64))
    # the sampled mean E_q[π] agrees with the moment mean within its own standard error (k = 5)
    n = 2000
    samples = net.sample_forward(x, n, extra=pose, generator=torch.Generator().manual_seed(1)).detach()
    assert samples.shape == (n, 2, 3)
    se = samples.std(0) / n**0.5
    result = CheckResult("policy mean: moments vs sample_forward", g.mean.detach().numpy(), samples.mean(0).numpy(),
                         se.numpy(), n_samples=n)
    assert result.passed, result.summary()
    wrong = CheckResult("a mean 1 % off", 1.01 * g.mean.detach().numpy(), samples.mean(0).numpy(), se.numpy())
    assert not wrong.passed, wrong.summary()  # the standard errors resolve a 1 % error
    det_twin = build_policy(mode="mean")
    assert isinstance(det_twin(torch.rand(1, 1, 360), extra=torch.rand(1, 3)), torch.Tensor)


def test_value_head_and_options():
    value = build_policy(n_outputs=1, output="linear", mode="mean")
    assert value(torch.rand(4, 1, 360), extra=torch.rand(4, 3)).shape == (4, 1)
    no_pose = build_policy(n_extra=0, head_cov="diag")
    out = no_pose(torch.rand(2, 1, 360))
    assert isinstance(out, Gaussian)  # softmax returns a full Gaussian even after a diag head
    with pytest.raises(ValueError, match="trunk_cov"):
        build_policy(trunk_cov="kron")
    with pytest.raises(ValueError, match="activation"):
        build_policy(activation="gelu")
    with pytest.raises(ValueError, match="n_beams"):
        build_policy(n_beams=0)


def test_noisy_input_is_sampled_jointly_with_the_weights():
    """One input draw per weight draw: on a chain whose moments are exact (flatten, pose, dense
    layer), the sampled mean and covariance of a noisy input match the moment forward's, which
    carries the input variance; samples of the input mean alone (the weights only) do not."""
    torch.manual_seed(1)
    f64 = torch.float64
    net = MomentSequential(Flatten(), ConcatExtra(3), VariationalLinear(2 * 6 + 3, 3, dtype=f64))
    gen = torch.Generator().manual_seed(2)
    x = DiagGaussian(torch.rand(2, 6, generator=gen, dtype=f64), 0.5 * torch.rand(2, 6, generator=gen, dtype=f64))
    pose = torch.rand(3, generator=gen, dtype=f64)
    with torch.no_grad():
        exact = net(x, extra=pose)
        joint = net.sample_forward(x, 200_000, extra=pose, generator=gen, chunk_size=50_000)
        weights_only = net.sample_forward(x.mean, 200_000, extra=pose, generator=gen, chunk_size=50_000)
    for samples, should_pass in ((joint, True), (weights_only, False)):
        m = sample_moments(samples.numpy())
        result = CheckResult("joint sampling", np.concatenate([exact.mean.numpy(), exact.cov.numpy().ravel()]),
                             np.concatenate([m["mean"], m["cov"].ravel()]), np.concatenate([m["mean_se"], m["cov_se"].ravel()]))
        assert result.passed == should_pass, result.summary()
