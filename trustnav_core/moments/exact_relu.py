"""Exact Gaussian moments of ReLU: the ``"exact-relu"`` moment rule (book chapter 10, "Exact ReLU moments").

For ``z ~ N(μ, σ²)`` and ``a = μ/σ`` (the rectified Gaussian)::

    E[relu z]   = μ Φ(a) + σ φ(a)
    Var[relu z] = σ² [ (a² + 1) Φ(a) + a φ(a) − (a Φ(a) + φ(a))² ]

For a pair with correlation ρ, ``s = √(1 − ρ²)``, ``D = Φ₂(a, b; ρ) − Φ(a)Φ(b)``
(:func:`~trustnav_core.moments.bivariate.bvn_excess`), truncated-bivariate-normal moments
(Rosenbaum 1961; derived with Stein's identity in chapter 10) give::

    Cov(relu z_k, relu z_l) / (σ_k σ_l) = a b D + ρ (Φ(a)Φ(b) + D)
                                          + a φ(b) [Φ((a − ρb)/s) − Φ(a)] + b φ(a) [Φ((b − ρa)/s) − Φ(b)]
                                          + (s e^{−(a² − 2ρab + b²)/(2s²)} − e^{−(a² + b²)/2}) / 2π

written so that every bracket vanishes at ρ = 0 (no cancellation against ``E[y_k] E[y_l]``, which
matters when |μ| ≫ σ).

**What is exact.** For a Gaussian input every output mean, variance *and* covariance is exact:
a covariance entry depends only on the bivariate marginal of ``(z_k, z_l)``, which is Gaussian.
(``Φ₂`` is computed to ≤ 1e-14; ρ is clipped to ±(1 − 1e-10), which moves a covariance by at
most 1e-10 σ_k σ_l because ``∂Cov/∂ρ = σ_k σ_l Φ₂ ≤ σ_k σ_l``.) **What is approximated.** The
output of a ReLU is not Gaussian (it has an atom at 0); the next layer's moments are still exact
(a linear layer needs only two moments), but the next activation treats its input as Gaussian.
Through a network the rule is therefore Gaussian moment matching (assumed density filtering) —
exact one layer deep, approximate beyond.

Covariance treatments (``cross=``):

===============  ==========================================================  ===============
``cross``        off-diagonal ``Cov(y_k, y_l)``                               cost (full)
===============  ==========================================================  ===============
``"bivariate"``  exact, formula above (name ``"exact-relu"``)                 O(20 n²) exps
``"linear"``     ``Φ(a_k) Σ_kl Φ(a_l)``: exact to first order in Σ_kl         O(n²)
                 (:mod:`~trustnav_core.moments.statlin`; ``"exact-relu-linear"``)
===============  ==========================================================  ===============

Means and variances are exact in both. Structures: ``DiagGaussian`` (O(n), no cross terms),
``Gaussian`` and ``BlockGaussian`` (pairs within the kept blocks), ``LowRankGaussian`` only with
``cross="linear"`` (the bivariate correction is dense). Only :class:`ReLU` is supported; for
vector maps (the softmax head) the rule hands over to ``fallback`` (default ``"taylor"``).
"""

from __future__ import annotations

import math
from functools import partial

import torch

from trustnav_core.moments.activations import ReLU
from trustnav_core.moments.bivariate import bvn_excess
from trustnav_core.moments.gaussian import BlockGaussian, DiagGaussian, Gaussian, LowRankGaussian, broadcast_shapes
from trustnav_core.moments.rules import MomentRule, register_rule, resolve_rule
from trustnav_core.moments.statlin import linearised_moments

__all__ = ["ExactReLURule", "rectified_moments", "relu_cross_cov", "CROSS_MODES"]

CROSS_MODES = ("bivariate", "linear")
RHO_MAX = 1.0 - 1e-10  # |ρ| clip; moves a covariance by ≤ 1e-10 σ_k σ_l
_INV_SQRT_2PI = 1.0 / math.sqrt(2.0 * math.pi)


def _phi(x: torch.Tensor) -> torch.Tensor:
    return torch.exp(-0.5 * x * x) * _INV_SQRT_2PI


def _safe_sigma(var: torch.Tensor):
    """σ where var > 0 and 1 elsewhere (so no NaN gradient from √0), plus the mask."""
    active = var > 0
    return torch.sqrt(torch.where(active, var, torch.ones_like(var))), active


def rectified_moments(mean: torch.Tensor, var: torch.Tensor):
    """``(E[relu z], Var[relu z], Φ(μ/σ))`` for ``z ~ N(mean, var)`` elementwise (any shape).

    Exact; computed in float64 and returned in the input dtype. ``var = 0`` gives ``relu(μ)``, 0
    and the derivative ``1[μ > 0]``. The third output is the exact slope ``E[relu'(z)]``.
    """
    dtype = mean.dtype
    mu, v = mean.to(torch.float64), var.to(torch.float64)
    sigma, active = _safe_sigma(v)
    a = mu / sigma
    cdf, pdf = torch.special.ndtr(a), _phi(a)
    m = mu * cdf + sigma * pdf
    # normalised variance h(a); for a > 0 in terms of Q = Φ(−a) so that h ≈ 1 carries no cancellation
    q = torch.special.ndtr(-a)
    h_neg = (a * a + 1.0) * cdf + a * pdf - (a * cdf + pdf) ** 2
    h_pos = 1.0 + q * (a * a - 1.0) - (a * q) ** 2 - a * pdf + 2.0 * a * q * pdf - pdf * pdf
    h = torch.where(a > 0, h_pos, h_neg).clamp_min(0.0)
    out_mean = torch.where(active, m, torch.relu(mu))
    out_var = torch.where(active, v * h, torch.zeros_like(v))
    slope = torch.where(active, cdf, (mu > 0).to(mu.dtype))
    return out_mean.to(dtype), out_var.to(dtype), slope.to(dtype)


def relu_cross_cov(mean: torch.Tensor, cov: torch.Tensor) -> torch.Tensor:
    """Exact ``Cov(relu z)`` for ``z ~ N(mean [..., n], cov [..., n, n])``: ``[..., n, n]``.

    Every entry is exact (module docstring); the diagonal is the rectified-Gaussian variance.
    Pairs with ``cov[k, l] = 0`` or a zero-variance unit are exactly uncorrelated and skipped.
    Time O(20 n²/2) (the Φ₂ quadrature on the non-zero pairs k < l), memory O(n²). Float64 inside.
    """
    dtype = cov.dtype
    mu, c = mean.to(torch.float64), cov.to(torch.float64)
    var = torch.diagonal(c, dim1=-2, dim2=-1)
    sigma, active = _safe_sigma(var)
    a = mu / sigma
    _, out_var, _ = rectified_moments(mu, var)
    n = mu.shape[-1]
    shape = broadcast_shapes(c.shape, mu.shape[:-1] + (n, n))
    c = c.expand(shape)
    ai = a.unsqueeze(-1).expand(shape)
    bj = a.unsqueeze(-2).expand(shape)
    ss = (sigma.unsqueeze(-1) * sigma.unsqueeze(-2)).expand(shape)
    upper = torch.ones(n, n, dtype=torch.bool, device=c.device).triu(1)  # each pair once, mirrored below
    pair = (c != 0) & active.unsqueeze(-1) & active.unsqueeze(-2) & upper
    out = torch.zeros(shape, dtype=torch.float64, device=c.device)
    if bool(pair.any()):
        a_, b_, s_ = ai[pair], bj[pair], ss[pair]
        rho = (c[pair] / s_).clamp(-RHO_MAX, RHO_MAX)
        d = bvn_excess(a_, b_, rho)
        s = torch.sqrt((1.0 - rho) * (1.0 + rho))
        nd = torch.special.ndtr
        cdf_a, cdf_b, pdf_a, pdf_b = nd(a_), nd(b_), _phi(a_), _phi(b_)
        val = (a_ * b_ * d + rho * (cdf_a * cdf_b + d)
               + a_ * pdf_b * (nd((a_ - rho * b_) / s) - cdf_a)
               + b_ * pdf_a * (nd((b_ - rho * a_) / s) - cdf_b)
               + (s * torch.exp(-(a_ * a_ - 2.0 * rho * a_ * b_ + b_ * b_) / (2.0 * s * s))
                  - torch.exp(-0.5 * (a_ * a_ + b_ * b_))) / (2.0 * math.pi))
        out = out.index_put(torch.nonzero(pair, as_tuple=True), val * s_)
    out = out + out.transpose(-1, -2) + torch.diag_embed(out_var)
    return out.to(dtype)


class ExactReLURule(MomentRule):
    """Exact Gaussian moments of ReLU (module docstring): ``ReLU(rule="exact-relu")``.

    Parameters
    ----------
    cross : ``"bivariate"`` (exact cross-covariances, default) or ``"linear"`` (``Φ(a_k) Σ_kl Φ(a_l)``).
    fallback : rule (or name) for vector maps such as the softmax head (default ``"taylor"``).
    """

    name = "exact-relu"

    def __init__(self, cross: str = "bivariate", fallback="taylor"):
        if cross not in CROSS_MODES:
            raise ValueError(f"cross must be one of {CROSS_MODES}, got {cross!r}")
        self.cross = cross
        self.name = "exact-relu" if cross == "bivariate" else "exact-relu-linear"
        self.fallback = resolve_rule(fallback)
        if isinstance(self.fallback, ExactReLURule):
            raise ValueError("the fallback of exact-relu must be another rule (e.g. 'taylor' or 'unscented')")

    def elementwise(self, act, g):
        if not isinstance(act, ReLU) or type(act).f is not ReLU.f:
            raise TypeError(f"the exact-relu rule has closed forms for ReLU only, got {type(act).__name__}; "
                            "use activation='relu' or another rule ('taylor', 'unscented')")
        mean, var, slope = rectified_moments(g.mean, g.var)
        if isinstance(g, DiagGaussian) or self.cross == "linear":
            return linearised_moments(g, mean, var, slope)
        if isinstance(g, LowRankGaussian):
            raise TypeError("exact-relu with cross='bivariate' needs the pairs of a full or block covariance; "
                            "for a low-rank trunk use rule='exact-relu-linear'")
        cov = relu_cross_cov(g.mean, g.cov)
        return Gaussian._trusted(mean, cov) if isinstance(g, Gaussian) else BlockGaussian(mean, cov)

    def vector(self, act, g):
        return self.fallback.vector(act, g)

    def __repr__(self) -> str:
        return f"ExactReLURule(cross={self.cross!r}, fallback={self.fallback!r})"


register_rule("exact-relu", ExactReLURule)
register_rule("exact-relu-linear", partial(ExactReLURule, cross="linear"))
