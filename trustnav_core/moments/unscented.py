"""The unscented transform as a moment rule: ``"unscented"`` and ``"unscented-joint"`` (book chapter 10).

Sigma points (the scaled unscented transform; Julier & Uhlmann 1997, Julier 2002, Wan & van der
Merwe 2000) for a Gaussian of dimension ``d`` with mean ``μ`` and covariance ``Σ = S Sᵀ``::

    λ = α² (d + κ) − d,     c = √(d + λ)
    χ_0 = μ,   χ_{±i} = μ ± c S[:, i]   (i = 1..d: 2d + 1 points)
    W_0^m = λ / (d + λ),   W_0^c = W_0^m + 1 − α² + β,   W_i = 1 / (2 (d + λ))
    E[f] ≈ Σ W^m f(χ),     Cov[f] ≈ Σ W^c (f(χ) − E)(f(χ) − E)ᵀ

Defaults ``α = 1, β = 0, κ = max(3 − d, 0)``: for ``d ≤ 3`` this is Julier and Uhlmann's
``d + κ = 3``, which matches the Gaussian's fourth moment along every sigma axis; for ``d > 3``
``κ = 0`` keeps ``W_0 ≥ 0`` (with ``κ = 3 − d`` the centre weight turns negative and the covariance
estimate can be indefinite — measured in chapter 10). ``S`` is the symmetric square root
(eigendecomposition, negative round-off clipped): order-invariant, and it works for singular
covariances (a point input gives every point at μ, so the moments are exact).

In one dimension (``d = 1, κ = 2``) the points are ``μ, μ ± √3 σ`` with weights 2/3, 1/6, 1/6 —
the three-point Gauss–Hermite rule, exact for ``E[p(z)]`` with ``p`` a polynomial of degree ≤ 5:
so the mean is exact for ``f`` of degree ≤ 5 and the variance for degree ≤ 2.

Two rules (``cross=``):

- ``"unscented"`` (``cross="linear"``), for elementwise activations: the 1-D transform of each
  unit's own marginal gives its mean and variance (3 evaluations of ``f`` per unit), and the
  cross-covariances are statistically linearised with the transform's own slope, the secant
  ``a = (f(μ + √3σ) − f(μ − √3σ)) / (2√3 σ)`` (:mod:`~trustnav_core.moments.statlin`). Cost as
  Taylor's: O(n) diagonal, O(n²) full, O(C L²) blocks, O(n r) low rank.
- ``"unscented-joint"`` (``cross="joint"``): the textbook transform of the whole input
  distribution: one ``d``-dimensional sigma-point set for a full ``Gaussian`` (``d = n``, time
  O(n³): square root plus 2n + 1 evaluations and outer products; memory O(n²)), one per channel
  block for a ``BlockGaussian`` (``d = L``, O(C L³)); not defined for ``LowRankGaussian``.

On a ``DiagGaussian`` both rules are the 1-D transform of each entry: independent entries through
an elementwise map stay independent, so no joint points are needed. Vector maps (softmax) always
use the joint transform over their last dimension (``d = K``: 2K + 1 points, O(K³)).

Gradients: the joint rule differentiates through an eigendecomposition, which is unstable when
eigenvalues repeat (a point input); use it for analysis. ``"unscented"`` is safe to train with.
"""

from __future__ import annotations

import math
from functools import partial

import torch

from trustnav_core.moments.gaussian import BlockGaussian, DiagGaussian, Gaussian, LowRankGaussian
from trustnav_core.moments.rules import MomentRule, register_rule
from trustnav_core.moments.statlin import linearised_moments

__all__ = ["UnscentedRule", "sigma_weights", "symmetric_sqrt", "UT_CROSS_MODES"]

UT_CROSS_MODES = ("linear", "joint")


def sigma_weights(d: int, alpha: float = 1.0, beta: float = 0.0, kappa: float | None = None):
    """``(c, W0m, W0c, Wi)`` of the scaled unscented transform in dimension ``d`` (module docstring)."""
    if not isinstance(d, int) or d < 1:
        raise ValueError(f"dimension d must be a positive int, got {d!r}")
    k = max(3.0 - d, 0.0) if kappa is None else float(kappa)
    lam = alpha**2 * (d + k) - d
    if d + lam <= 0:
        raise ValueError(f"need d + λ > 0 (alpha={alpha}, kappa={k}, d={d})")
    w0m = lam / (d + lam)
    return math.sqrt(d + lam), w0m, w0m + 1.0 - alpha**2 + beta, 1.0 / (2.0 * (d + lam))


def symmetric_sqrt(cov: torch.Tensor) -> torch.Tensor:
    """``S = V Λ^½ Vᵀ`` with ``S S = cov`` for a PSD ``cov [..., d, d]`` (negative round-off clipped)."""
    evals, evecs = torch.linalg.eigh(0.5 * (cov + cov.transpose(-1, -2)))
    return (evecs * evals.clamp_min(0.0).sqrt().unsqueeze(-2)) @ evecs.transpose(-1, -2)


class UnscentedRule(MomentRule):
    """Unscented-transform moments (module docstring).

    Parameters
    ----------
    cross : ``"linear"`` (per-unit transform, statistically linearised cross-covariances) or
        ``"joint"`` (one sigma-point set over the whole covariance).
    alpha, beta, kappa : scaled-UT parameters, applied in the dimension ``d`` of each sigma-point
        set (1 per unit, n joint); ``kappa=None`` means ``max(3 − d, 0)``.
    """

    name = "unscented"

    def __init__(self, cross: str = "linear", alpha: float = 1.0, beta: float = 0.0, kappa: float | None = None):
        if cross not in UT_CROSS_MODES:
            raise ValueError(f"cross must be one of {UT_CROSS_MODES}, got {cross!r}")
        for name, v in (("alpha", alpha), ("beta", beta)):
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"{name} must be a finite number, got {v!r}")
        if alpha <= 0:
            raise ValueError(f"alpha must be positive, got {alpha!r}")
        if kappa is not None and (not isinstance(kappa, (int, float)) or not math.isfinite(kappa)):
            raise ValueError(f"kappa must be a finite number or None, got {kappa!r}")
        self.cross, self.alpha, self.beta, self.kappa = cross, float(alpha), float(beta), kappa
        self.name = "unscented" if cross == "linear" else "unscented-joint"
        if cross == "linear" and sigma_weights(1, self.alpha, self.beta, kappa)[2] < 0:
            raise ValueError("these parameters give a negative centre covariance weight in one dimension; "
                             "the per-unit variance could be negative")

    # ------------------------------------------------------------------ per unit (d = 1)
    def _marginal(self, act, mean: torch.Tensor, var: torch.Tensor):
        """Mean, variance and secant slope of ``f(z)``, ``z ~ N(mean, var)``, per entry: 3 points."""
        c, w0m, w0c, wi = sigma_weights(1, self.alpha, self.beta, self.kappa)
        active = var > 0
        sigma = torch.sqrt(torch.where(active, var, torch.ones_like(var)))
        step = torch.where(active, c * sigma, torch.zeros_like(sigma))
        y0, yp, ym = act.f(mean), act.f(mean + step), act.f(mean - step)
        m = w0m * y0 + wi * (yp + ym)
        v = w0c * (y0 - m) ** 2 + wi * ((yp - m) ** 2 + (ym - m) ** 2)
        secant = (yp - ym) / (2.0 * c * sigma)  # Cov_UT(z, y) / σ² = W_i c (y⁺ − y⁻) / σ
        slope = torch.where(active, secant, act.derivative(mean))
        return m, v.clamp_min(0.0), slope

    # ------------------------------------------------------------------ joint (d = n)
    def _joint(self, act, mean: torch.Tensor, cov: torch.Tensor, sqrt: torch.Tensor | None = None):
        """Joint transform over the last dim: ``mean [..., d]``, ``cov [..., d, d]`` → (mean, cov)."""
        d = mean.shape[-1]
        c, w0m, w0c, wi = sigma_weights(d, self.alpha, self.beta, self.kappa)
        s = symmetric_sqrt(cov) if sqrt is None else sqrt
        offsets = c * s.transpose(-1, -2)  # [..., d (points), d]
        pts = torch.cat([mean.unsqueeze(-2), mean.unsqueeze(-2) + offsets, mean.unsqueeze(-2) - offsets], -2)
        y = act.f(pts)  # [..., 2d + 1, d] (softmax acts on the last dim, as it should)
        wm = torch.full((2 * d + 1,), wi, dtype=mean.dtype, device=mean.device)
        wc = wm.clone()
        wm[0], wc[0] = w0m, w0c
        m = torch.einsum("p,...pi->...i", wm, y)
        dev = y - m.unsqueeze(-2)
        out = torch.einsum("p,...pi,...pj->...ij", wc, dev, dev)
        return m, 0.5 * (out + out.transpose(-1, -2))

    def elementwise(self, act, g):
        if isinstance(g, DiagGaussian) or self.cross == "linear":
            return linearised_moments(g, *self._marginal(act, g.mean, g.var))
        if isinstance(g, LowRankGaussian):
            raise TypeError("the joint unscented transform needs a full or block covariance; "
                            "for a low-rank trunk use rule='unscented'")
        mean, cov = self._joint(act, g.mean, g.cov)
        return Gaussian._trusted(mean, cov) if isinstance(g, Gaussian) else BlockGaussian(mean, cov)

    def vector(self, act, g):
        if isinstance(g, DiagGaussian):
            sd = g.var.clamp_min(0.0).sqrt()
            mean, cov = self._joint(act, g.mean, None, sqrt=torch.diag_embed(sd))
        elif isinstance(g, Gaussian):
            mean, cov = self._joint(act, g.mean, g.cov)
        else:
            raise TypeError(f"{type(act).__name__} needs a Gaussian or DiagGaussian over the last dim, got {type(g).__name__}")
        return Gaussian(mean, cov)

    def __repr__(self) -> str:
        k = "max(3 - d, 0)" if self.kappa is None else f"{self.kappa:g}"
        return f"UnscentedRule(cross={self.cross!r}, alpha={self.alpha:g}, beta={self.beta:g}, kappa={k})"


register_rule("unscented", UnscentedRule)
register_rule("unscented-joint", partial(UnscentedRule, cross="joint"))
