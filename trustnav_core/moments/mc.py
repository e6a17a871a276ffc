"""Monte Carlo references: sample weights (and noisy inputs) from q and run the network.

The moment forward is checked against these (book chapters 1–4, ``trustnav_core.checks``), and
the MC baselines of later chapters use them. Everything is reparameterised, so gradients flow.
"""

from __future__ import annotations

import torch
from torch import nn

from trustnav_core.moments.container import MomentSequential
from trustnav_core.moments.gaussian import Gaussian, is_moments

__all__ = ["sample_outputs", "streaming_moments"]


def sample_outputs(module: nn.Module, x, n_samples: int, extra=None, generator: torch.Generator | None = None,
                   chunk_size: int | None = None) -> torch.Tensor:
    """Outputs ``[n_samples, *batch, ...]`` of ``module`` under weights drawn from q.

    ``module`` is a :class:`MomentSequential` or any single moment layer (it has ``.sampled``).
    A Gaussian-type ``x`` is sampled jointly, one input draw per weight draw.
    """
    if isinstance(module, MomentSequential):
        return module.sample_forward(x, n_samples, extra=extra, generator=generator, chunk_size=chunk_size)
    if not callable(getattr(module, "sampled", None)):
        raise TypeError(f"{type(module).__name__} cannot be sampled (no .sampled method)")
    if extra is not None:
        raise ValueError("extra is only used by a MomentSequential containing ConcatExtra")
    chunk = min(n_samples, chunk_size or n_samples)
    outs, done = [], 0
    while done < n_samples:
        s = min(chunk, n_samples - done)
        h = x.sample(s, generator) if is_moments(x) else x.unsqueeze(0).expand(s, *x.shape)
        outs.append(module.sampled(h, generator))
        done += s
    return torch.cat(outs, 0)


@torch.no_grad()
def streaming_moments(module: nn.Module, x, n_samples: int, extra=None, generator: torch.Generator | None = None,
                      chunk_size: int = 1000) -> Gaussian:
    """Sample mean and (unbiased) covariance over the last dim, accumulated in float64 chunk by
    chunk so that 10^5+ samples fit in memory. Returns a float64 :class:`Gaussian` ``[*batch, K]``."""
    total = None
    outer = None
    done = 0
    while done < n_samples:
        s = min(chunk_size, n_samples - done)
        y = sample_outputs(module, x, s, extra=extra, generator=generator, chunk_size=s).to(torch.float64)
        if total is None:
            shift = y[0].clone()  # shifted sums keep the covariance accurate
            total = torch.zeros_like(shift)
            outer = torch.zeros(*shift.shape, shift.shape[-1], dtype=torch.float64, device=shift.device)
        c = y - shift
        total += c.sum(0)
        outer += torch.einsum("s...i,s...j->...ij", c, c)
        done += s
    mean_c = total / n_samples
    cov = (outer - n_samples * mean_c.unsqueeze(-1) * mean_c.unsqueeze(-2)) / (n_samples - 1)
    return Gaussian(mean_c + shift, 0.5 * (cov + cov.transpose(-1, -2)))
