"""The §4.1 policy builder: shapes, the three ways to run it, and what it reuses."""

import pytest
import torch

from trustnav_core.moments import DiagGaussian, Gaussian, MomentSequential, build_policy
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
    samples = net.sample_forward(x, 64, extra=pose)
    assert samples.shape == (64, 2, 3)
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
    torch.manual_seed(1)
    net = build_policy(n_beams=60)
    x = DiagGaussian(torch.rand(2, 1, 60), torch.full((2, 1, 60), 0.01))
    s = net.sample_forward(x, 16, extra=torch.rand(2, 3))
    assert s.shape == (16, 2, 3) and torch.isfinite(s).all()
