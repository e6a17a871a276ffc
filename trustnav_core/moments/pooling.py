"""Average pooling of Gaussian feature maps: a fixed linear map, so its moments are exact.

``y = A x`` with ``A`` averaging ``k`` neighbours (stride ``s``, no padding): ``μ_y = A μ``,
``Σ_y = A Σ Aᵀ``. On a ``DiagGaussian`` that is ``var_y = avg(var) / k`` (exact for independent
entries); on a ``BlockGaussian`` it is a 2D average pool of each ``L×L`` block; on a full
``Gaussian`` (channel-major ``[..., C L]``) both sides of the covariance are pooled.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from trustnav_core.moments.gaussian import BlockGaussian, DiagGaussian, Gaussian

__all__ = ["AvgPool1d"]


class AvgPool1d(nn.Module):
    """Average pooling over the last axis of ``[..., C, L]`` maps; exact for every moment type.

    Parameters
    ----------
    kernel_size : k; stride : s (default k).
    channels : needed only for a full ``Gaussian`` input (to read ``n`` as ``C × L``).

    Cost per batch element: Tensor/Diag O(C L); Block O(C L²); full O((C L)²).
    """

    def __init__(self, kernel_size: int, stride: int | None = None, channels: int | None = None):
        super().__init__()
        stride = kernel_size if stride is None else stride
        for name, v in (("kernel_size", kernel_size), ("stride", stride)):
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ValueError(f"{name} must be a positive int, got {v!r}")
        if channels is not None and (not isinstance(channels, int) or channels < 1):
            raise ValueError(f"channels must be a positive int or None, got {channels!r}")
        self.kernel_size, self.stride, self.channels = kernel_size, stride, channels

    def extra_repr(self) -> str:
        return f"kernel_size={self.kernel_size}, stride={self.stride}, channels={self.channels}"

    def _pool(self, x: torch.Tensor) -> torch.Tensor:
        """Average-pool the last axis of any tensor."""
        if x.shape[-1] < self.kernel_size:
            raise ValueError(f"length {x.shape[-1]} is shorter than kernel_size {self.kernel_size}")
        y = F.avg_pool1d(x.reshape(-1, 1, x.shape[-1]), self.kernel_size, self.stride)
        return y.reshape(*x.shape[:-1], y.shape[-1])

    def forward(self, x):
        if isinstance(x, torch.Tensor):
            if x.ndim < 2:
                raise ValueError(f"AvgPool1d expects [..., C, L], got {tuple(x.shape)}")
            return self._pool(x)
        if isinstance(x, DiagGaussian):
            return DiagGaussian(self._pool(x.mean), self._pool(x.var) / self.kernel_size)
        if isinstance(x, BlockGaussian):
            cov = self._pool(self._pool(x.cov).transpose(-1, -2)).transpose(-1, -2)
            return BlockGaussian(self._pool(x.mean), cov)
        if isinstance(x, Gaussian):
            if self.channels is None:
                raise ValueError("AvgPool1d needs channels=C to pool a full Gaussian over a flattened [C, L] map")
            c = self.channels
            if x.n % c:
                raise ValueError(f"n = {x.n} is not a multiple of channels = {c}")
            length = x.n // c
            b = x.batch_shape
            mean = self._pool(x.mean.view(*b, c, length))
            l_out = mean.shape[-1]
            cov = self._pool(x.cov.reshape(*b, c * length, c, length)).reshape(*b, c * length, c * l_out)
            cov = self._pool(cov.transpose(-1, -2).reshape(*b, c * l_out, c, length)).reshape(*b, c * l_out, c * l_out)
            return Gaussian(mean.reshape(*b, c * l_out), cov)
        raise TypeError(f"AvgPool1d expects a Tensor or a Gaussian moment type, got {type(x).__name__}")

    def sampled(self, x: torch.Tensor, generator=None) -> torch.Tensor:
        return self._pool(x)
