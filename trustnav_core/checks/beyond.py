"""Checks and sweeps of book chapter 10: the unscented and exact-ReLU rules, the low-rank trunk.

Exact claims get a :class:`~trustnav_core.checks.result.CheckResult` against Monte Carlo
(float64, fixed seed, k = 5 standard errors computed from the samples); each check takes a
replacement formula (``moments_fn``, ``fn``, ``rule``) so that a test can show a wrong one fails.
Approximations are measured with :class:`~trustnav_core.checks.result.ApproximationReport`.

=====================================  =====================================================
claim                                  check
=====================================  =====================================================
rectified-Gaussian mean and variance,  :func:`check_exact_relu` (``structure="diag"``)
exact ReLU covariances (full, blocks)  :func:`check_exact_relu` (``"full"``, ``"block"``)
orthant probability Φ₂(a, b; ρ)        :func:`check_orthant_probability`
unscented = Gauss–Hermite (deg ≤ 5)    :func:`check_unscented_polynomial`
low-rank conv: exact at enough rank    :func:`check_lowrank_conv` (``case="exact"``)
low-rank conv: exact variances always  :func:`check_lowrank_conv` (``case="variances"``)
=====================================  =====================================================

The sweeps of chapter 2 (:func:`~trustnav_core.checks.moments.taylor_error_vs_noise`,
:func:`~trustnav_core.checks.moments.taylor_error_vs_depth`) take a ``rule`` and are reused as
they are; :func:`cross_error_vs_noise` adds the off-diagonal entries they do not cover, and
:func:`structure_errors` compares trunk structures against the exact full mode.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np
import torch

from trustnav_core.checks.moments import _gen, _moment_check, random_spd
from trustnav_core.checks.result import ApproximationReport, CheckResult, sample_moments
from trustnav_core.moments.activations import ELU, MomentActivation, ReLU
from trustnav_core.moments.bivariate import bvn_cdf
from trustnav_core.moments.container import MomentSequential
from trustnav_core.moments.conv import VariationalConv1d
from trustnav_core.moments.gaussian import BlockGaussian, DiagGaussian, Gaussian, LowRankGaussian
from trustnav_core.moments.linear import VariationalLinear
from trustnav_core.moments.rules import resolve_rule

__all__ = [
    "PolynomialActivation", "correlated_relu_case", "check_exact_relu", "check_orthant_probability",
    "check_unscented_polynomial", "check_lowrank_conv", "cross_error_vs_noise", "conv_stack",
    "structure_errors", "moment_bytes",
]

F64 = torch.float64


# --------------------------------------------------------------------------- test activations and inputs
class PolynomialActivation(MomentActivation):
    """``f(x) = Σ_i c_i xⁱ`` (a test bed: the unscented rule is exact for low degrees)."""

    def __init__(self, coeffs=(0.0, 1.0, 0.4), rule="unscented"):
        super().__init__(rule)
        if len(coeffs) < 1:
            raise ValueError("need at least one coefficient")
        self.coeffs = tuple(float(c) for c in coeffs)

    def f(self, x):
        return sum(c * x**i for i, c in enumerate(self.coeffs))

    def derivative(self, x):
        return sum(i * c * x ** (i - 1) for i, c in enumerate(self.coeffs) if i > 0) + 0.0 * x


def correlated_relu_case(seed: int = 20, n: int = 6) -> Gaussian:
    """A Gaussian ``[n]`` that exercises every regime of the ReLU formulas.

    Means ``μ_k = a_k σ_k`` with ``a`` from −1.8 to 2.4 (mostly off … mostly on), σ from 0.3 to
    1.2, correlations from a random factor with one near-duplicate pair (ρ ≈ 0.97) and one
    near-opposite pair (ρ ≈ −0.95): both branches of the Φ₂ algorithm (|ρ| above and below 0.925).
    """
    if n < 4:
        raise ValueError("n must be at least 4")
    gen = _gen(seed)
    a = torch.randn(n, n, generator=gen, dtype=F64)
    a[n - 2] = a[1] + 0.25 * torch.randn(n, generator=gen, dtype=F64)
    a[n - 1] = -a[0] + 0.3 * torch.randn(n, generator=gen, dtype=F64)
    a = a / a.norm(dim=1, keepdim=True)
    corr = a @ a.T
    sigma = torch.linspace(0.3, 1.2, n, dtype=F64)
    ratio = torch.linspace(-1.8, 2.4, n, dtype=F64)
    return Gaussian(ratio * sigma, corr * sigma[:, None] * sigma[None, :])


# --------------------------------------------------------------------------- exact ReLU
def check_exact_relu(structure: str = "full", n_samples: int = 200_000, seed: int = 20,
                     moments_fn: Callable | None = None, k: float = 5.0) -> CheckResult:
    """The ``"exact-relu"`` rule against MC of ``relu(z)`` for a Gaussian ``z``.

    ``structure``: ``"full"`` (6 correlated units, every mean and covariance entry; both Φ₂
    branches), ``"block"`` (2 channels × 4 positions, entries inside the blocks) or ``"diag"``
    (12 independent units with μ/σ from −2.5 to 2.5: rectified-Gaussian means and variances).
    ``moments_fn(g)`` replaces ``ReLU(rule="exact-relu")(g)`` (a wrong formula must fail).
    """
    gen = _gen(seed)
    if structure == "full":
        g = correlated_relu_case(seed)
        mask = None
    elif structure == "block":
        blocks = [correlated_relu_case(seed + i, 4) for i in range(2)]
        g = BlockGaussian(torch.stack([b.mean for b in blocks]), torch.stack([b.cov for b in blocks]))
        mask = np.kron(np.eye(2), np.ones((4, 4))).astype(bool)
    elif structure == "diag":
        sigma = torch.linspace(0.2, 1.5, 12, dtype=F64)
        g = DiagGaussian(torch.linspace(-2.5, 2.5, 12, dtype=F64) * sigma, sigma**2)
        mask = np.eye(12, dtype=bool)
    else:
        raise ValueError(f"structure must be 'full', 'block' or 'diag', got {structure!r}")
    with torch.no_grad():
        out = ReLU(rule="exact-relu")(g) if moments_fn is None else moments_fn(g)
        xs = g.sample(n_samples, gen)
        ys = torch.relu(xs).reshape(n_samples, -1)
    full = out.to_full() if not isinstance(out, DiagGaussian) else Gaussian(out.mean.flatten(), torch.diag_embed(out.var.flatten()))
    label = "exact ReLU moments" if moments_fn is None else f"ReLU moments via {getattr(moments_fn, '__name__', 'moments_fn')}"
    return _moment_check(f"{label} ({structure})", full.mean.flatten(), full.cov, ys, mask=mask, k=k)


ORTHANT_CASES = (  # (a, b, ρ): both Φ₂ branches, both signs of ρ, on/off units
    (0.3, -0.5, 0.3), (1.2, 0.8, -0.5), (-0.7, 0.2, 0.8), (0.5, 0.45, 0.97),
    (-0.2, 1.5, -0.95), (1.0, -0.9, -0.99), (0.0, 0.0, 0.93), (-1.1, -1.3, 0.999),
)


def check_orthant_probability(cases=ORTHANT_CASES, n_samples: int = 400_000, seed: int = 21,
                              fn: Callable | None = None, k: float = 5.0) -> CheckResult:
    """``Φ₂(a, b; ρ) = P(U < a, V < b)`` (:func:`~trustnav_core.moments.bivariate.bvn_cdf`) against
    the MC frequency, SE ``√(p (1 − p) / N)`` from the samples. ``fn(a, b, rho)`` replaces it."""
    gen = _gen(seed)
    cdf = fn or bvn_cdf
    analytic, estimate, stderr = [], [], []
    for a, b, rho in cases:
        u = torch.randn(n_samples, generator=gen, dtype=F64)
        v = rho * u + math.sqrt(1.0 - rho * rho) * torch.randn(n_samples, generator=gen, dtype=F64)
        hit = ((u < a) & (v < b)).to(F64)
        p = hit.mean().item()
        analytic.append(float(cdf(torch.tensor(a, dtype=F64), torch.tensor(b, dtype=F64), torch.tensor(rho, dtype=F64))))
        estimate.append(p)
        stderr.append(hit.std().item() / math.sqrt(n_samples))
    name = "orthant probability Φ₂(a, b; ρ)" + ("" if fn is None else f" via {getattr(fn, '__name__', 'fn')}")
    return CheckResult(name, np.array(analytic), np.array(estimate), np.array(stderr), k=k, n_samples=n_samples)


# --------------------------------------------------------------------------- unscented
def check_unscented_polynomial(coeffs=(0.2, 1.0, 0.4), n_samples: int = 400_000, seed: int = 22, rule="unscented",
                               k: float = 5.0) -> CheckResult:
    """The per-unit unscented transform (3 points, κ = 2) is the 3-point Gauss–Hermite rule: exact
    for ``E[p(z)]`` with ``deg p ≤ 5``, so for a quadratic ``f`` the mean and the variance
    (``f²`` has degree 4) are exact. Six independent units, μ ∈ [−1, 1], σ ∈ [0.2, 1.2].

    ``rule`` may be any rule (e.g. ``UnscentedRule(kappa=0.5)``, whose spread √1.5 misses the
    fourth moment, must fail on the variances).
    """
    gen = _gen(seed)
    act = PolynomialActivation(coeffs, rule=rule)
    mean = torch.linspace(-1.0, 1.0, 6, dtype=F64)
    sigma = torch.linspace(0.2, 1.2, 6, dtype=F64)
    g = DiagGaussian(mean, sigma**2)
    with torch.no_grad():
        out = act(g)
        ys = act.f(g.sample(n_samples, gen))
    full = Gaussian(out.mean, torch.diag_embed(out.var))
    return _moment_check(f"rule {act.rule.name!r} on f = polynomial {coeffs}: means and variances", full.mean,
                         full.cov, ys, mask=np.eye(6, dtype=bool), k=k)


def cross_error_vs_noise(activation_cls, rules, ratios, mu=(1.0, 0.6), rho: float = 0.6, n_samples: int = 200_000,
                         seed: int = 24) -> dict:
    """Off-diagonal error against σ/|μ|: ``z ~ N(μ, Σ)`` with ``σ_k = r |μ_k|``, correlation ρ.

    For each rule: arrays ``ratio``, ``cov_rel_err`` = |Cov_rule(y₁, y₂) − Cov_MC| / |Cov_MC| and
    ``cov_rel_se`` (MC's own relative SE), on common random numbers across ratios and rules.
    """
    gen = _gen(seed)
    eps = torch.randn(n_samples, 2, generator=gen, dtype=F64)
    chol = torch.linalg.cholesky(torch.tensor([[1.0, rho], [rho, 1.0]], dtype=F64))
    mu_t = torch.tensor(mu, dtype=F64)
    out = {}
    for rule in rules:
        act = activation_cls(rule=rule)
        rows = {"ratio": [], "cov_rel_err": [], "cov_rel_se": []}
        for r in ratios:
            sigma = r * mu_t.abs()
            cov = chol @ chol.T * sigma[:, None] * sigma[None, :]
            ys = act.f(mu_t + (eps @ chol.T) * sigma)
            m = sample_moments(ys.numpy())
            with torch.no_grad():
                c = act(Gaussian(mu_t, cov)).cov[0, 1].item()
            ref, se = m["cov"][0, 1], m["cov_se"][0, 1]
            rows["ratio"].append(r)
            rows["cov_rel_err"].append(abs(c - ref) / abs(ref))
            rows["cov_rel_se"].append(se / abs(ref))
        out[rule if isinstance(rule, str) else resolve_rule(rule).name] = {key: np.asarray(v) for key, v in rows.items()}
    return out


# --------------------------------------------------------------------------- low-rank conv
def _lowrank_case(case: str, seed: int):
    gen = _gen(seed)
    c_in, c_out, length = 2, 3, 8
    if case == "exact":
        rank, noise_rank, diag_scale = 64, length, 0.0  # q ≥ rank(G + 1) (≤ L'), r ≥ r_in + C_out q
    elif case == "variances":
        rank, noise_rank, diag_scale = 3, 1, 0.2
    else:
        raise ValueError(f"case must be 'exact' or 'variances', got {case!r}")
    layer = VariationalConv1d(c_in, c_out, 3, stride=1, padding=1, cov="lowrank", rank=rank, noise_rank=noise_rank,
                              dtype=F64)
    with torch.no_grad():
        layer.weight_mean.normal_(0.0, 1.0, generator=gen)
        layer.bias_mean.normal_(0.0, 1.0, generator=gen)
        layer.weight_rho.copy_(torch.log(torch.expm1(0.05 + 0.2 * torch.rand(c_out, generator=gen, dtype=F64))))
    g = LowRankGaussian(torch.randn(c_in, length, generator=gen, dtype=F64),
                        0.5 * torch.randn(2, c_in, length, generator=gen, dtype=F64),
                        diag_scale * torch.rand(c_in, length, generator=gen, dtype=F64))
    return layer, g


def check_lowrank_conv(case: str = "exact", n_samples: int = 200_000, seed: int = 23,
                       moments_fn: Callable | None = None, k: float = 5.0) -> CheckResult:
    """``VariationalConv1d(cov="lowrank")`` against MC (input and weights sampled), 2 → 3 channels, L = 8.

    ``case="exact"``: input rank 2 with ``d = 0``, layer ``noise_rank = 8 ≥ rank(G + 1)`` and
    ``rank = 64 ≥ r_in + C_out q``: every mean and covariance entry is exact. ``case="variances"``:
    input with ``d > 0``, layer cut to rank 3 and one noise direction per channel: the means and
    marginal variances are still exact (only they are compared). ``moments_fn(layer, g)``
    replaces the layer's moment forward (any moment type; compared as a full Gaussian).
    """
    layer, g = _lowrank_case(case, seed)
    gen = _gen(seed + 1)
    with torch.no_grad():
        out = layer(g) if moments_fn is None else moments_fn(layer, g)
        full = out.to_full() if not isinstance(out, DiagGaussian) else Gaussian(out.mean.flatten(-2), torch.diag_embed(out.var.flatten(-2)))
        xs = g.sample(n_samples, gen)
        ys = layer.sampled(xs, gen).flatten(-2)
    n_out = full.n
    mask = None if case == "exact" else np.eye(n_out, dtype=bool)
    label = "low-rank conv" if moments_fn is None else f"conv via {getattr(moments_fn, '__name__', 'moments_fn')}"
    what = "all entries" if case == "exact" else "means and variances"
    return _moment_check(f"{label}, case {case!r} ({what}), rank {getattr(layer, 'rank', '-')}", full.mean, full.cov, ys,
                         mask=mask, k=k)


# --------------------------------------------------------------------------- structures against layer size
def conv_stack(channels: int, cov: str, rank: int | None = None, noise_rank: int = 1, depth: int = 3, seed: int = 0,
               var_scale: float = 1.0, dtype=F64, rule="taylor") -> MomentSequential:
    """``depth`` conv layers 1 → C → … → C (kernel 5 then 3, stride 1, "same" padding), each followed
    by ELU: the map keeps its length, so the layer size is ``C × L``. Same weights for every
    ``cov`` at equal ``seed``; weight variances ``var_scale`` × the default init."""
    torch.manual_seed(seed)
    layers, c_in = [], 1
    for i in range(depth):
        ks = 5 if i == 0 else 3
        layers += [VariationalConv1d(c_in, channels, ks, padding=(ks - 1) // 2, cov=cov, rank=rank,
                                     noise_rank=noise_rank, dtype=dtype), ELU(rule=rule)]
        c_in = channels
    net = MomentSequential(*layers)
    if var_scale != 1.0:
        net.scale_weight_variance(var_scale)
    return net


def smooth_scan(length: int, seed: int = 0, dtype=F64) -> torch.Tensor:
    """A LiDAR-like range profile ``[1, 1, L]`` in [0, 1] (three sinusoids)."""
    gen = _gen(seed)
    ang = torch.linspace(0.0, 2.0 * math.pi, length + 1, dtype=dtype)[:-1]
    amp = 0.05 + 0.2 * torch.rand(3, 1, generator=gen, dtype=dtype)
    phase = 2.0 * math.pi * torch.rand(3, 1, generator=gen, dtype=dtype)
    freq = torch.tensor([1.0, 2.0, 4.0], dtype=dtype)[:, None]
    return (0.5 + (amp * torch.sin(freq * ang + phase)).sum(0)).clamp(0.0, 1.0).view(1, 1, length)


def moment_bytes(g) -> int:
    """Bytes held by a moment object (mean plus its covariance structure)."""
    names = {"Gaussian": ("mean", "cov"), "BlockGaussian": ("mean", "cov"), "DiagGaussian": ("mean", "var"),
             "LowRankGaussian": ("mean", "factor", "diag")}[type(g).__name__]
    return sum(getattr(g, n).numel() * getattr(g, n).element_size() for n in names)


def _head(n: int, seed: int) -> torch.Tensor:
    """A fixed random dense read-out ``[3, n]`` (the policy head's role), rows of norm 1."""
    w = torch.randn(3, n, generator=_gen(seed), dtype=F64)
    return w / w.norm(dim=1, keepdim=True)


def structure_errors(channels: int, length: int, modes, depth: int = 3, seed: int = 0, var_scale: float = 1.0,
                     input_noise: float = 0.0, reference: Gaussian | None = None) -> dict:
    """Each trunk structure against the exact ``"full"`` mode (same weights, same Taylor rule), so
    that only the structure differs. ``modes``: names like ``"diag"``, ``"channel"``,
    ``"lowrank"`` (rank = C) or ``"lowrank:16"`` (rank 16). Returns, per mode, an :class:`ApproximationReport` of the read-out
    covariance ``H Σ Hᵀ`` (3 random unit-norm read-outs, what a policy head sees) with
    ``extra`` = ``cov_rel`` (that error, relative Frobenius), ``var_rel`` (largest relative
    variance error), ``trunk_rel`` (relative Frobenius error of the whole trunk covariance) and
    ``bytes`` (the output moment object). The full-mode output can be passed as ``reference``.
    The reference is exact (no sampling), so the reports' ``reference_stderr`` is zero.
    """
    x = smooth_scan(length, seed)
    inp = DiagGaussian(x, torch.full_like(x, input_noise**2)) if input_noise > 0 else x
    with torch.no_grad():
        if reference is None:
            reference = conv_stack(channels, "full", depth=depth, seed=seed, var_scale=var_scale)(inp).to_full()
        h = _head(reference.n, seed + 1)
        ref_head = h @ reference.cov[0] @ h.T
        ref_fro = reference.cov[0].norm()
        out = {}
        for mode in modes:
            cov, _, rank = mode.partition(":")
            net = conv_stack(channels, cov, rank=int(rank) if rank else None, depth=depth, seed=seed, var_scale=var_scale)
            g = net(inp)
            full = g.to_full() if not isinstance(g, DiagGaussian) else Gaussian(g.mean.flatten(-2), torch.diag_embed(g.var.flatten(-2)))
            c = full.cov[0]
            head = h @ c @ h.T
            rep = ApproximationReport(f"{mode} trunk, {channels}×{length}", head.numpy(), ref_head.numpy(),
                                      np.zeros_like(ref_head.numpy()), regime=f"depth {depth}, weight var ×{var_scale:g}")
            rel_var = ((torch.diagonal(c) - torch.diagonal(reference.cov[0])).abs() / torch.diagonal(reference.cov[0])).max()
            rep.extra.update(cov_rel=float((head - ref_head).norm() / ref_head.norm()), var_rel=float(rel_var),
                             trunk_rel=float((c - reference.cov[0]).norm() / ref_fro), bytes=moment_bytes(g))
            out[mode] = rep
    return out
