"""The bivariate normal orthant probability Φ₂(a, b; ρ), vectorised and differentiable.

``Φ₂(a, b; ρ) = P(U < a, V < b)`` for standard normal ``U, V`` with correlation ``ρ``. The exact
ReLU cross-covariance (:mod:`trustnav_core.moments.exact_relu`, book chapter 10, "Exact ReLU
moments") needs it for every pair of units, in the form that does not cancel::

    D(a, b; ρ) = Φ₂(a, b; ρ) − Φ(a) Φ(b)        (zero at ρ = 0)

Algorithm: Genz (2004), "Numerical computation of rectangular bivariate and trivariate normal and
t probabilities", Statistics and Computing 14, 251–260 (the BVND routine behind most libraries),
with the 20-point Gauss–Legendre rule in every branch:

- ``|ρ| < 0.925``: Plackett's identity ``∂Φ₂/∂ρ = φ₂`` integrated from 0 to ρ after the
  substitution ``r = sin θ`` (a smooth integrand); this gives ``D`` directly;
- ``|ρ| ≥ 0.925``: the complementary integral from ρ to ±1 with its singular part subtracted
  analytically (Genz's expansion), then ``D`` from the ρ = ±1 limit written without cancellation
  (``Φ(min(a, b)) Φ(−max(a, b))`` for ρ > 0).

Accuracy: ≤ 1e-14 absolute against scipy's Owen's T (``tests/test_beyond_exact_relu.py``), for ρ up
to 1 − 1e-9. Always computed in float64. Cost: 20 exponentials per pair per branch used.

Gradients (custom autograd): ``∂D/∂a = φ(a) [Φ((b − ρa)/s) − Φ(b)]``, ``∂D/∂b`` alike,
``∂D/∂ρ = φ₂(a, b; ρ)`` with ``s = √(1 − ρ²)`` — closed forms, so no gradient flows through the
quadrature and none is NaN for |ρ| < 1.
"""

from __future__ import annotations

import math

import numpy as np
import torch

__all__ = ["bvn_excess", "bvn_cdf"]

_X20, _W20 = np.polynomial.legendre.leggauss(20)
_HALF = _X20 < 0  # Genz stores the negative half; both signs are used
_X = tuple(float(v) for v in _X20[_HALF])
_W = tuple(float(v) for v in _W20[_HALF])
LOW_RHO = 0.925  # Genz's switch between the two integrals
_TWO_PI = 2.0 * math.pi


def _phi(x: torch.Tensor) -> torch.Tensor:
    return torch.exp(-0.5 * x * x) / math.sqrt(_TWO_PI)


def _excess_low(a, b, r):
    """D for |r| < 0.925: (1/2π) ∫_0^{asin r} exp(−(a² + b² − 2ab sinθ) / (2 cos²θ)) dθ."""
    hk, hs = a * b, 0.5 * (a * a + b * b)
    asr = torch.asin(r)
    total = torch.zeros_like(a)
    for x, w in zip(_X, _W):
        for sgn in (1.0, -1.0):
            sn = torch.sin(asr * (sgn * x + 1.0) * 0.5)
            total = total + w * torch.exp((sn * hk - hs) / (1.0 - sn * sn))
    return total * asr / (4.0 * math.pi)


def _excess_high(a, b, r):
    """D for |r| ≥ 0.925 (Genz's BVND high-correlation branch, h = −a, k = −b)."""
    nd = torch.special.ndtr
    h = -a
    k = torch.where(r < 0, b, -b)  # Genz negates k for negative r
    hk = h * k
    ra = r.abs().clamp(max=1.0)
    as_ = (1.0 - ra) * (1.0 + ra)
    sa = torch.sqrt(as_)
    bs = (h - k) ** 2
    c = (4.0 - hk) / 8.0
    d = (12.0 - hk) / 16.0
    pos = sa > 0
    sa_safe = torch.where(pos, sa, torch.ones_like(sa))
    t = sa * torch.exp(-(bs / sa_safe**2 + hk) / 2.0) * (1.0 - c * (bs - as_) * (1.0 - d * bs / 5.0) / 3.0
                                                      + c * d * as_ * as_ / 5.0)
    bb = torch.sqrt(bs)
    corr = torch.exp(-hk / 2.0) * math.sqrt(_TWO_PI) * nd(-bb / sa_safe) * bb * (1.0 - c * bs * (1.0 - d * bs / 5.0) / 3.0)
    t = t - torch.where((hk > -160.0) & pos, corr, torch.zeros_like(corr))
    half = sa / 2.0
    for x, w in zip(_X, _W):
        for sgn in (1.0, -1.0):
            xs = (half * (sgn * x + 1.0)) ** 2
            ok = xs > 0
            xs_safe = torch.where(ok, xs, torch.ones_like(xs))
            rs = torch.sqrt(1.0 - xs)
            e = -(bs / xs_safe + hk) / 2.0
            term = half * w * torch.exp(e) * (torch.exp(-hk * xs / (2.0 * (1.0 + rs) ** 2)) / rs
                                              - (1.0 + c * xs * (1.0 + d * xs)))
            t = t + torch.where(ok & (e > -100.0), term, torch.zeros_like(term))
    t = -t / _TWO_PI
    # ρ > 0: Φ₂ = t + Φ(min(a, b)), so D = t + Φ(min) Φ(−max)           (no cancellation)
    d_pos = t + nd(torch.minimum(a, b)) * nd(-torch.maximum(a, b))
    # ρ < 0: Φ₂ = −t + max(0, Φ(a) + Φ(b) − 1), so D = −t − Φ(−a)Φ(−b) if a + b > 0 else −t − Φ(a)Φ(b)
    d_neg = -t - torch.where(a + b > 0, nd(-a) * nd(-b), nd(a) * nd(b))
    return torch.where(r > 0, d_pos, d_neg)


def _excess_forward(a: torch.Tensor, b: torch.Tensor, r: torch.Tensor) -> torch.Tensor:
    out = torch.empty_like(a)
    low = r.abs() < LOW_RHO
    if bool(low.all()):
        return _excess_low(a, b, r)
    if bool(low.any()):
        out[low] = _excess_low(a[low], b[low], r[low])
        high = ~low
        out[high] = _excess_high(a[high], b[high], r[high])
        return out
    return _excess_high(a, b, r)


class _BvnExcess(torch.autograd.Function):
    @staticmethod
    def forward(ctx, a, b, r):
        ctx.save_for_backward(a, b, r)
        return _excess_forward(a, b, r)

    @staticmethod
    def backward(ctx, grad):
        a, b, r = ctx.saved_tensors
        nd = torch.special.ndtr
        s2 = ((1.0 - r) * (1.0 + r)).clamp_min(1e-300)
        s = s2.sqrt()
        ga = _phi(a) * (nd((b - r * a) / s) - nd(b))
        gb = _phi(b) * (nd((a - r * b) / s) - nd(a))
        gr = torch.exp(-(a * a - 2.0 * r * a * b + b * b) / (2.0 * s2)) / (_TWO_PI * s)
        return grad * ga, grad * gb, grad * gr


def bvn_excess(a: torch.Tensor, b: torch.Tensor, rho: torch.Tensor) -> torch.Tensor:
    """``D = Φ₂(a, b; ρ) − Φ(a)Φ(b)`` elementwise (broadcast), float64, differentiable.

    Parameters: ``a``, ``b`` standardised thresholds (any real, ±inf not allowed), ``rho`` in
    [−1, 1]. Returns a float64 tensor of the broadcast shape.
    """
    for name, t in (("a", a), ("b", b), ("rho", rho)):
        if not isinstance(t, torch.Tensor) or not t.is_floating_point():
            raise TypeError(f"{name} must be a floating-point torch.Tensor")
    a, b, rho = (t.to(torch.float64) for t in torch.broadcast_tensors(a, b, rho))
    if bool((rho.detach().abs() > 1.0).any()):
        raise ValueError("rho must lie in [-1, 1]")
    if a.numel() == 0:
        return a.clone()
    return _BvnExcess.apply(a.contiguous(), b.contiguous(), rho.contiguous())


def bvn_cdf(a: torch.Tensor, b: torch.Tensor, rho: torch.Tensor) -> torch.Tensor:
    """``Φ₂(a, b; ρ) = P(U < a, V < b)``, standard bivariate normal with correlation ρ (float64)."""
    d = bvn_excess(a, b, rho)
    a64, b64 = torch.broadcast_tensors(a.to(torch.float64), b.to(torch.float64))
    return torch.special.ndtr(a64) * torch.special.ndtr(b64) + d
