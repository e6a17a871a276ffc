"""Shape-only layers: flatten a feature map, append an extra feature vector. Exact moments.

:class:`Flatten` turns ``[..., C, L]`` into ``[..., C L]`` (channel-major, as ``torch.flatten``).
:class:`ConcatExtra` appends a vector ``e [..., E]`` after the features — in the Trust-Nav
policy the robot's pose estimate joins the LiDAR features before the dense head (§4.1). The
extra vector is a plain tensor (deterministic) or a Gaussian moment type assumed independent of
the features (zero cross-covariance).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from trustnav_core.moments.gaussian import BlockGaussian, DiagGaussian, Gaussian, LowRankGaussian, is_moments

__all__ = ["Flatten", "ConcatExtra"]


class Flatten(nn.Module):
    """``[..., C, L] → [..., C L]``. Tensor → Tensor; ``DiagGaussian`` → ``DiagGaussian``;
    ``BlockGaussian`` → full ``Gaussian`` (block-diagonal, O((C L)²) memory); a full ``Gaussian``
    is already flat and passes through; a ``LowRankGaussian`` map stays low rank over ``[..., C L]``."""

    def forward(self, x):
        if isinstance(x, torch.Tensor):
            if x.ndim < 2:
                raise ValueError(f"Flatten expects [..., C, L], got {tuple(x.shape)}")
            return x.flatten(-2)
        if isinstance(x, DiagGaussian):
            if x.mean.ndim < 2:
                raise ValueError(f"Flatten expects [..., C, L], got {tuple(x.shape)}")
            return DiagGaussian._trusted(x.mean.flatten(-2), x.var.flatten(-2))
        if isinstance(x, BlockGaussian):
            return x.to_full()
        if isinstance(x, Gaussian):
            return x
        if isinstance(x, LowRankGaussian):
            return x.flatten() if x.event_ndim == 2 else x
        raise TypeError(f"Flatten expects a Tensor or a Gaussian moment type, got {type(x).__name__}")

    def sampled(self, x: torch.Tensor, generator=None) -> torch.Tensor:
        return x.flatten(-2)


class ConcatExtra(nn.Module):
    """Append ``extra [..., E]`` to the last dimension of the features ``[..., d]``.

    Called by :class:`~trustnav_core.moments.container.MomentSequential` with the ``extra``
    argument of its forward. Features: Tensor, ``DiagGaussian`` or ``Gaussian`` (flatten a map
    first); the output has the features' type. ``extra`` must be a Tensor or, for moment inputs,
    may be a ``DiagGaussian``/``Gaussian`` independent of the features.
    """

    def __init__(self, extra_features: int):
        super().__init__()
        if not isinstance(extra_features, int) or extra_features < 1:
            raise ValueError(f"extra_features must be a positive int, got {extra_features!r}")
        self.extra_features = extra_features

    def extra_repr(self) -> str:
        return f"extra_features={self.extra_features}"

    def _check_extra(self, extra, batch):
        if extra is None:
            raise ValueError(f"ConcatExtra needs an extra vector [..., {self.extra_features}]; pass extra=...")
        mean = extra.mean if is_moments(extra) else extra
        if not isinstance(mean, torch.Tensor):
            raise TypeError(f"extra must be a Tensor or a Gaussian moment type, got {type(extra).__name__}")
        if mean.shape[-1] != self.extra_features:
            raise ValueError(f"extra must be [..., {self.extra_features}], got {tuple(mean.shape)}")
        try:
            return torch.broadcast_to(mean, (*batch, self.extra_features))
        except RuntimeError as err:
            raise ValueError(f"extra {tuple(mean.shape)} does not broadcast to the features' batch {tuple(batch)}") from err

    def forward(self, x, extra=None):
        if isinstance(x, torch.Tensor):
            e = self._check_extra(extra, x.shape[:-1])
            if is_moments(extra):
                raise TypeError("in deterministic mode extra must be a plain Tensor")
            return torch.cat([x, e.to(x.dtype)], dim=-1)
        if isinstance(x, BlockGaussian) or (isinstance(x, LowRankGaussian) and x.event_ndim != 1):
            raise TypeError("ConcatExtra needs flat features: put a Flatten before it")
        if isinstance(x, (LowRankGaussian, DiagGaussian)):
            e = self._check_extra(extra, x.batch_shape)
            if isinstance(extra, Gaussian):
                x = x.to_full()  # a full extra covariance fits neither the low-rank nor the diagonal form
            elif isinstance(x, LowRankGaussian):
                ev = extra.var.expand_as(e) if isinstance(extra, DiagGaussian) else torch.zeros_like(e)
                return LowRankGaussian(torch.cat([x.mean, e], -1), F.pad(x.factor, (0, self.extra_features)),
                                       torch.cat([x.diag, ev], -1), event_ndim=1)
            else:
                mean = torch.cat([x.mean, e.to(x.dtype)], -1)
                if isinstance(extra, DiagGaussian):
                    return DiagGaussian._trusted(mean, torch.cat([x.var, extra.var.expand_as(e)], -1))
                return DiagGaussian._trusted(mean, F.pad(x.var, (0, self.extra_features)))  # a point extra
        if isinstance(x, Gaussian):
            e = self._check_extra(extra, x.batch_shape)
            if isinstance(extra, Gaussian):
                ecov = extra.cov.expand(*e.shape, self.extra_features)
            elif isinstance(extra, DiagGaussian):
                ecov = torch.diag_embed(extra.var.expand_as(e))
            else:
                ecov = e.new_zeros(*e.shape, self.extra_features)
            d, k = x.n, self.extra_features
            cov = torch.cat([F.pad(x.cov, (0, k)), F.pad(ecov, (d, 0))], dim=-2)
            return Gaussian(torch.cat([x.mean, e], -1), cov)
        raise TypeError(f"ConcatExtra expects a Tensor or a Gaussian moment type, got {type(x).__name__}")

    def sampled(self, x: torch.Tensor, extra=None, generator=None) -> torch.Tensor:
        """``x [S, ..., d]``; ``extra`` a Tensor ``[..., E]`` or already-sampled ``[S, ..., E]``."""
        if extra is None:
            raise ValueError(f"ConcatExtra needs an extra vector [..., {self.extra_features}]")
        if extra.shape[-1] != self.extra_features:
            raise ValueError(f"extra must be [..., {self.extra_features}], got {tuple(extra.shape)}")
        e = extra.expand(*x.shape[:-1], self.extra_features)
        return torch.cat([x, e.to(x.dtype)], dim=-1)
