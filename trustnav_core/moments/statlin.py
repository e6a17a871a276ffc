"""Statistical linearisation: the output form shared by the cheap rules of book chapter 10.

For an elementwise ``y_k = f(z_k)`` a rule supplies, per unit, an output mean ``m_k``, an output
variance ``v_k`` and a slope ``a_k``; the output covariance is then

    Σ_y[k, l] = a_k Σ_z[k, l] a_l   (k ≠ l),        Σ_y[k, k] = v_k.

- First-order Taylor (Eq. 8): ``a_k = f'(μ_k)``, ``v_k = a_k² Σ_kk``.
- Unscented, per unit: ``a_k`` the secant over the sigma points ``μ_k ± √3 σ_k`` (the UT's own
  regression slope ``Cov_UT(z, y) / σ²``), ``v_k`` the UT variance.
- Exact ReLU, ``cross="linear"``: ``a_k = E[f'(z_k)] = Φ(μ_k/σ_k)`` and ``v_k`` the exact
  rectified-Gaussian variance.

Why ``a_k a_l Σ_kl``: by Price's theorem ``∂ Cov(f(z_k), f(z_l)) / ∂Σ_kl = E[f'(z_k) f'(z_l)]``,
which is ``E[f'(z_k)] E[f'(z_l)]`` at ``Σ_kl = 0``: the form is exact to first order in the
correlation when ``a_k = E[f'(z_k)]`` (Stein: ``= Cov(z_k, f(z_k)) / σ_k²``). It is positive
semi-definite whenever ``v_k ≥ a_k² Σ_kk`` (``diag(a) Σ diag(a)`` plus a non-negative diagonal),
which holds for the exact moments (Cauchy–Schwarz) and for the unscented ones (the same inequality
on the three-point measure). Cost: that of the covariance itself — O(n) diagonal, O(n²) full,
O(C L²) blocks, O(n r) low rank.
"""

from __future__ import annotations

import torch

from trustnav_core.moments.gaussian import BlockGaussian, DiagGaussian, Gaussian, LowRankGaussian

__all__ = ["linearised_moments"]


def linearised_moments(g, mean: torch.Tensor, var: torch.Tensor, slope: torch.Tensor):
    """Output moments ``(m, v, a)`` of an elementwise map in ``g``'s own structure (module docstring).

    ``mean``, ``var``, ``slope``: tensors of ``g.mean``'s shape. Returns the type of ``g``.
    """
    if isinstance(g, DiagGaussian):
        return DiagGaussian._trusted(mean, var)
    if isinstance(g, (Gaussian, BlockGaussian)):
        cov = g.cov * (slope.unsqueeze(-1) * slope.unsqueeze(-2))
        cov = cov + torch.diag_embed(var - torch.diagonal(cov, dim1=-2, dim2=-1))
        return Gaussian._trusted(mean, cov) if isinstance(g, Gaussian) else BlockGaussian(mean, cov)
    if isinstance(g, LowRankGaussian):
        factor = g.factor * slope.unsqueeze(slope.ndim - g.event_ndim)
        rest = var - factor.square().sum(factor.ndim - g.event_ndim - 1)
        return LowRankGaussian._trusted(mean, factor, rest.clamp_min(0.0), g.event_ndim)
    raise TypeError(f"expected a Gaussian moment type, got {type(g).__name__}")
