"""Numerical checks of the moment-propagation core (Eq. 4, 5–7, 8, 13, 16).

Every exact identity is checked against Monte Carlo in float64 with a fixed seed and returns a
:class:`~trustnav_core.checks.result.CheckResult` (analytic, estimate, standard error, z). The
first-order rule of Eq. 8 is an approximation: :func:`report_eq08` measures its error as an
:class:`~trustnav_core.checks.result.ApproximationReport`; :func:`check_eq08_small_noise` checks
the one thing that *is* exact about it — agreement with Monte Carlo in the small-noise limit,
where its O(σ²) relative error falls below the sampling noise. Inequalities (Eq. 2, 13 and the
direction of Eq. 16) return a :class:`BoundResult`.

Each check takes an optional wrong formula (``cov_fn``, ``moments_fn``, ``kl_fn``,
``activation``, ``loglik_fn``) so that the tests can show it fails on the printed form.

Every moment path an agent's policy takes is checked the same way: :func:`check_linear_on` and
:func:`check_conv_on` run a layer on each moment type it accepts (point, diagonal, block, full,
low-rank inputs), and :func:`check_policy_action_moments` runs the whole §4.1 policy
(:func:`~trustnav_core.moments.build_policy`, full trunk) against ``sample_forward``;
:func:`report_policy_action_cov` measures the diagonal trunk's error on the same samples. The
wrong-formula twins :func:`halved_input_term` and :func:`halved_noise_term` halve one of the two
terms of Eq. 7 (``μ_jᵀ Σ_x μ_j'``, the input covariance seen through the mean weights; and the
weight noise ``σ_j (tr Σ_x + ‖μ_x‖² + 1)``) for any layer and input type.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import torch

from trustnav_core.checks.result import ApproximationReport, CheckResult, sample_moments
from trustnav_core.moments.activations import MomentActivation, Softmax, Tanh
from trustnav_core.moments.container import MomentSequential
from trustnav_core.moments.conv import VariationalConv1d
from trustnav_core.moments.architectures import build_policy
from trustnav_core.moments.gaussian import BlockGaussian, DiagGaussian, Gaussian, LowRankGaussian
from trustnav_core.moments.likelihood import gaussian_log_likelihood, simplex_basis
from trustnav_core.moments.linear import VariationalLinear
from trustnav_core.moments.printed import printed_eq7_cov
from trustnav_core.moments.product import product_moments
from trustnav_core.moments.rules import TaylorRule, resolve_rule

__all__ = [
    "BoundResult", "random_spd", "random_correlated_rows",
    "check_eq07_product", "check_linear_layer", "printed_linear_moments", "check_conv_layer",
    "check_eq04_kl", "kl_torch_reference",
    "check_eq08_small_noise", "report_eq08", "report_depth", "depth_reference",
    "check_eq16_plane_entropy", "small_policy", "ObservationModel", "likelihood_terms",
    "check_eq13_jensen", "check_eq16_direction", "check_eq02_evidence_bound",
    "taylor_error_vs_noise", "deep_net", "taylor_error_vs_depth", "eq07_z_by_class", "conv_via_product_moments",
    "INPUT_TYPES", "CONV_EXACT_INPUTS", "random_map_moments", "check_linear_on", "check_conv_on",
    "halved_input_term", "halved_noise_term", "POLICY_CHECK_LAYERS", "policy_case", "policy_samples",
    "check_policy_action_moments", "report_policy_action_cov",
]

F64 = torch.float64


@dataclass(frozen=True)
class BoundResult:
    """A claimed inequality ``lower ≤ upper`` between two (noisy) estimates.

    ``gap = upper − lower`` with standard error ``stderr``; ``z = gap / stderr``. Passes when there
    is no significant violation (``z ≥ −k``); ``strict`` says the gap is significantly positive
    (``z > k``), i.e. the data would reject the reversed claim.
    """

    name: str
    lower: float
    upper: float
    stderr: float
    k: float = 5.0
    notes: str = ""
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.stderr) and self.stderr > 0):
            raise ValueError(f"{self.name}: stderr must be finite and positive, got {self.stderr}")

    @property
    def gap(self) -> float:
        return float(self.upper - self.lower)

    @property
    def z(self) -> float:
        return self.gap / self.stderr

    @property
    def passed(self) -> bool:
        return self.z >= -self.k

    @property
    def strict(self) -> bool:
        return self.z > self.k

    def reversed(self) -> "BoundResult":
        """The opposite claim ``upper ≤ lower`` (fails when the bound is strict)."""
        return BoundResult(f"{self.name} (reversed)", self.upper, self.lower, self.stderr, self.k)

    def summary(self) -> str:
        verdict = "PASS" if self.passed else "FAIL"
        return (f"{verdict} {self.name}: lower {self.lower:.4f} ≤ upper {self.upper:.4f}; gap {self.gap:.4f} "
                f"± {self.stderr:.2g} (z = {self.z:.1f}, k={self.k:g})")

    def __repr__(self) -> str:
        return self.summary()


# --------------------------------------------------------------------------- random cases
def _gen(seed: int) -> torch.Generator:
    return torch.Generator().manual_seed(int(seed))


def random_spd(n: int, gen: torch.Generator, scale: float = 1.0, ridge: float = 0.1) -> torch.Tensor:
    """A random SPD ``[n, n]`` with strong correlations: ``scale (A Aᵀ / n + ridge I)``."""
    a = torch.randn(n, n, generator=gen, dtype=F64)
    return scale * (a @ a.T / n + ridge * torch.eye(n, dtype=F64))


def random_correlated_rows(n: int, d: int, gen: torch.Generator):
    """``M^(x) [n, d]`` and a joint covariance ``[n d, n d]`` with correlated rows (C_ii' ≠ 0)."""
    return torch.randn(n, d, generator=gen, dtype=F64), random_spd(n * d, gen, scale=0.5)


def _mvn_samples(mean: torch.Tensor, cov: torch.Tensor, n: int, gen: torch.Generator) -> torch.Tensor:
    chol = torch.linalg.cholesky(cov)
    return mean + torch.randn(n, mean.numel(), generator=gen, dtype=F64) @ chol.T


def _moment_check(name, mean, cov, samples: torch.Tensor, mask=None, k=5.0, notes="") -> CheckResult:
    """CheckResult over the mean and the covariance entries (optionally only where ``mask``)."""
    m = sample_moments(samples.detach().numpy())
    mean = mean.detach().numpy().ravel()
    cov = cov.detach().numpy()
    keep = np.ones_like(cov, dtype=bool) if mask is None else mask
    analytic = np.concatenate([mean, cov[keep]])
    estimate = np.concatenate([m["mean"], m["cov"][keep]])
    stderr = np.concatenate([m["mean_se"], m["cov_se"][keep]])
    # An entry that no sample varies (e.g. ReLU of a clearly negative input) has SE 0: it must
    # match exactly, which a tiny SE enforces (z = 0 if equal, astronomically large otherwise).
    stderr = np.where(stderr > 0, stderr, 1e-300)
    return CheckResult(name, analytic, estimate, stderr, k=k, n_samples=samples.shape[0], notes=notes)


# --------------------------------------------------------------------------- Eq. 5–7
def check_eq07_product(n: int = 3, d: int = 3, m: int = 3, n_samples: int = 200_000, seed: int = 0,
                       cov_fn: Callable | None = None, k: float = 5.0) -> CheckResult:
    """Eq. 6–7: mean and every covariance entry of ``vec(XW)`` (Fig. 1 order) against MC.

    Correlated input rows (``C_ii' ≠ 0``), several outputs, random σ_j. ``cov_fn(mean_x, cov_x,
    mean_w, var_w)`` replaces the covariance formula (e.g. ``printed_eq7_cov``).
    """
    gen = _gen(seed)
    mean_x, cov_x = random_correlated_rows(n, d, gen)
    mean_w = torch.randn(d, m, generator=gen, dtype=F64)
    var_w = 0.2 + 0.8 * torch.rand(m, generator=gen, dtype=F64)
    mean_z, cov_z = product_moments(mean_x, cov_x, mean_w, var_w)
    if cov_fn is not None:
        cov_z = cov_fn(mean_x, cov_x, mean_w, var_w)
    x = _mvn_samples(mean_x.reshape(-1), cov_x, n_samples, gen).reshape(n_samples, n, d)
    w = mean_w + var_w.sqrt() * torch.randn(n_samples, d, m, generator=gen, dtype=F64)
    z = (x @ w).reshape(n_samples, n * m)  # row-major vec: (i, j) -> i m + j
    label = "Eq. 7 (corrected)" if cov_fn is None else f"Eq. 7 via {getattr(cov_fn, '__name__', 'cov_fn')}"
    return _moment_check(f"{label}: moments of vec(XW), n={n}, d={d}, m={m}", mean_z, cov_z, z, k=k)


def printed_linear_moments(layer: VariationalLinear, g: Gaussian) -> Gaussian:
    """A dense layer's output moments if the printed Eq. 7 were used (bias as a constant input)."""
    d = layer.in_features
    mean_x = torch.cat([g.mean, torch.ones_like(g.mean[..., :1])], -1).unsqueeze(-2)  # [..., 1, d+1]
    cov_x = torch.nn.functional.pad(g.cov, (0, 1, 0, 1))
    mean_w = torch.cat([layer.weight_mean, layer.bias_mean[:, None]], 1).T  # [d+1, m]
    mean_z = (mean_x @ mean_w).squeeze(-2)
    # the paper's printed Eq. 7 as printed: its covariance need not be symmetric (what the check shows)
    return Gaussian(mean_z, printed_eq7_cov(mean_x, cov_x, mean_w, layer.weight_var), validate=False)


def check_linear_layer(in_features: int = 4, out_features: int = 3, n_samples: int = 200_000, seed: int = 1,
                       moments_fn: Callable | None = None, k: float = 5.0) -> CheckResult:
    """``VariationalLinear`` (full output) on a correlated Gaussian input, against sampling the
    input and the weights (the layer's own ``.sampled``). ``moments_fn(layer, g)`` replaces the
    layer's moment forward."""
    gen = _gen(seed)
    layer = VariationalLinear(in_features, out_features, output_cov="full", dtype=F64)
    with torch.no_grad():
        layer.weight_mean.normal_(0.0, 1.0, generator=gen)
        layer.bias_mean.normal_(0.0, 1.0, generator=gen)
        layer.weight_rho.copy_(torch.log(torch.expm1(0.1 + 0.4 * torch.rand(out_features, generator=gen, dtype=F64))))
    g = Gaussian(torch.randn(in_features, generator=gen, dtype=F64), random_spd(in_features, gen))
    with torch.no_grad():
        out = layer(g) if moments_fn is None else moments_fn(layer, g)
        xs = _mvn_samples(g.mean, g.cov, n_samples, gen)
        ys = layer.sampled(xs, gen)
    return _moment_check(f"VariationalLinear {in_features}→{out_features} (Eq. 7, n = 1)", out.mean, out.cov, ys, k=k)


def check_conv_layer(cov: str = "full", in_channels: int = 2, out_channels: int = 3, length: int = 8,
                     kernel_size: int = 3, stride: int = 2, padding: int = 1, n_samples: int = 200_000,
                     seed: int = 2, moments_fn: Callable | None = None, k: float = 5.0) -> CheckResult:
    """``VariationalConv1d`` against MC, for the entries its mode keeps.

    The input is drawn with the structure the mode assumes — a correlated full Gaussian over the
    whole map (``"full"``), independent channels with correlated positions (``"channel"``) or
    independent entries (``"diag"``) — so each mode is exact for what it keeps. ``moments_fn(layer,
    g)`` replaces the moment forward; its result is compared as a full ``Gaussian``.
    """
    gen = _gen(seed)
    layer = VariationalConv1d(in_channels, out_channels, kernel_size, stride=stride, padding=padding, cov=cov, dtype=F64)
    with torch.no_grad():
        layer.weight_mean.normal_(0.0, 1.0, generator=gen)
        layer.bias_mean.normal_(0.0, 1.0, generator=gen)
        layer.weight_rho.copy_(torch.log(torch.expm1(0.05 + 0.2 * torch.rand(out_channels, generator=gen, dtype=F64))))
    c, n_in = in_channels, in_channels * length
    mean = torch.randn(c, length, generator=gen, dtype=F64)
    if cov == "full":
        g = Gaussian(mean.reshape(n_in), random_spd(n_in, gen, scale=0.5))
    elif cov == "channel":
        g = BlockGaussian(mean, torch.stack([random_spd(length, gen, scale=0.5) for _ in range(c)]))
    elif cov == "diag":
        g = DiagGaussian(mean, 0.1 + 0.5 * torch.rand(c, length, generator=gen, dtype=F64))
    else:
        raise ValueError(f"cov must be 'full', 'channel' or 'diag', got {cov!r}")
    with torch.no_grad():
        out = layer(g) if moments_fn is None else moments_fn(layer, g)
        out_full = out.convert("full", out_channels) if not isinstance(out, Gaussian) else out
        xs = g.sample(n_samples, gen).reshape(n_samples, c, length)
        ys = layer.sampled(xs, gen).flatten(-2)
    l_out = layer.output_length(length)
    n_out = out_channels * l_out
    if cov == "full":
        mask = np.ones((n_out, n_out), dtype=bool)
    elif cov == "channel":
        ch = np.repeat(np.arange(out_channels), l_out)
        mask = ch[:, None] == ch[None, :]
    else:
        mask = np.eye(n_out, dtype=bool)
    return _moment_check(f"VariationalConv1d cov={cov!r} {in_channels}→{out_channels}, L={length}, k={kernel_size}, "
                         f"s={stride}", out_full.mean, out_full.cov, ys, mask=mask, k=k)


# --------------------------------------------------------------------------- Eq. 4
def kl_torch_reference(layer) -> torch.Tensor:
    """Σ KL of the layer's augmented weights by ``torch.distributions.kl_divergence``."""
    from torch.distributions import Normal, kl_divergence

    mean = layer.weight_mean.flatten(1)
    if layer.has_bias:
        mean = torch.cat([mean, layer.bias_mean[:, None]], 1)
    std = layer.weight_var.sqrt()[:, None].expand_as(mean)
    prior = Normal(torch.zeros_like(mean), torch.full_like(mean, math.sqrt(layer.prior_var)))
    return kl_divergence(Normal(mean, std), prior).sum()


def check_eq04_kl(prior_var: float = 2.0, in_features: int = 5, out_features: int = 3, n_samples: int = 200_000,
                  seed: int = 3, kl_fn: Callable | None = None, k: float = 5.0,
                  layer: VariationalLinear | None = None) -> CheckResult:
    """Eq. 4: the layer's closed-form KL against the MC estimate ``E_q[log q(w) − log p(w)]``.

    A random float64 ``VariationalLinear`` (means N(0, 1), σ_j ∈ [0.2, 1.2]) unless ``layer`` is
    given (then its own ``prior_var`` is used). ``kl_fn(layer)`` replaces the closed form (e.g.
    the printed Eq. 4, wrong for c ≠ 1).
    """
    gen = _gen(seed)
    if layer is None:
        layer = VariationalLinear(in_features, out_features, prior_var=prior_var, dtype=F64)
        with torch.no_grad():
            layer.weight_mean.normal_(0.0, 1.0, generator=gen)
            layer.bias_mean.normal_(0.0, 1.0, generator=gen)
            layer.weight_rho.copy_(torch.log(torch.expm1(0.2 + torch.rand(out_features, generator=gen, dtype=F64))))
    if not layer.has_bias or layer.weight_mean.dtype != F64:
        raise ValueError("check_eq04_kl needs a float64 VariationalLinear with a bias")
    prior_var, in_features, out_features = layer.prior_var, layer.in_features, layer.out_features
    with torch.no_grad():
        analytic = layer.kl() if kl_fn is None else kl_fn(layer)
        mean = torch.cat([layer.weight_mean, layer.bias_mean[:, None]], 1)  # [m, D]
        var = layer.weight_var[:, None].expand_as(mean)
        total = torch.empty(n_samples, dtype=F64)
        chunk = 20_000
        for start in range(0, n_samples, chunk):
            s = min(chunk, n_samples - start)
            eps = torch.randn(s, *mean.shape, generator=gen, dtype=F64)
            w = mean + var.sqrt() * eps
            log_q = (-0.5 * (eps.pow(2) + torch.log(2 * math.pi * var))).sum((1, 2))
            log_p = (-0.5 * (w.pow(2) / prior_var + math.log(2 * math.pi * prior_var))).sum((1, 2))
            total[start:start + s] = log_q - log_p
    est = total.mean().item()
    se = total.std().item() / math.sqrt(n_samples)
    label = "Eq. 4 (corrected)" if kl_fn is None else f"Eq. 4 via {getattr(kl_fn, '__name__', 'kl_fn')}"
    return CheckResult(f"{label}: KL[q‖N(0,{prior_var:g} I)], {in_features}→{out_features}", float(analytic), est, se,
                       k=k, n_samples=n_samples)


# --------------------------------------------------------------------------- Eq. 8
def _act_samples(act: MomentActivation, g: Gaussian, n_samples: int, gen) -> torch.Tensor:
    return act.f(_mvn_samples(g.mean, g.cov, n_samples, gen))


def check_eq08_small_noise(activation: MomentActivation | None = None, n: int = 4, noise: float = 1e-3,
                           n_samples: int = 200_000, seed: int = 4, k: float = 5.0, rule="taylor") -> CheckResult:
    """Eq. 8 in its exact limit: for σ = ``noise`` × (input scale 1) the first-order moments agree
    with MC to within sampling error (their error is O(σ²) relative; MC's is O(N^-½)).

    Input: means ``N(0, 1)`` pushed away from ReLU's kink (|μ| ≥ 0.3), correlated covariance
    ``noise² R``. A wrong Jacobian (``activation`` with a bad ``derivative``/``jacobian``) fails.
    ``rule`` (a name or a MomentRule) checks another rule's small-noise limit (chapter 10).
    """
    act = activation if activation is not None else Tanh()
    gen = _gen(seed)
    mean = torch.randn(n, generator=gen, dtype=F64)
    mean = torch.sign(mean) * (0.3 + mean.abs())
    g = Gaussian(mean, random_spd(n, gen, scale=noise**2))
    r = resolve_rule(rule)
    out = r.vector(act, g) if not act.elementwise else r.elementwise(act, g)
    ys = _act_samples(act, g, n_samples, gen)
    label = "Eq. 8" if isinstance(r, TaylorRule) else f"rule {r.name!r}"
    return _moment_check(f"{label} small-noise limit, {type(act).__name__}, σ≈{noise:g}", out.mean, out.cov, ys, k=k)


def report_eq08(activation: MomentActivation, mean: torch.Tensor, cov: torch.Tensor, n_samples: int = 100_000,
                seed: int = 5, what: str = "cov", regime: str = "", rule="taylor") -> ApproximationReport:
    """First-order (Eq. 8) output ``mean`` or ``cov`` against MC, with MC's own standard error.

    ``rule`` measures another rule the same way (chapter 10)."""
    gen = _gen(seed)
    g = Gaussian(mean.to(F64), cov.to(F64))
    r = resolve_rule(rule)
    out = r.elementwise(activation, g) if activation.elementwise else r.vector(activation, g)
    ys = _act_samples(activation, g, n_samples, gen)
    m = sample_moments(ys.numpy())
    label = "Eq. 8" if isinstance(r, TaylorRule) else f"rule {r.name!r}"
    if what == "cov":
        return ApproximationReport(f"{label} {type(activation).__name__} covariance", out.cov.detach().numpy(), m["cov"],
                                   m["cov_se"], regime=regime)
    if what == "mean":
        return ApproximationReport(f"{label} {type(activation).__name__} mean", out.mean.detach().numpy(), m["mean"],
                                   m["mean_se"], regime=regime)
    raise ValueError("what must be 'cov' or 'mean'")


def report_depth(net: MomentSequential, x: torch.Tensor, n_samples: int = 20_000, seed: int = 6,
                 regime: str = "", reference: tuple | None = None) -> ApproximationReport:
    """The whole network's first-order output covariance against weight-sampling MC.

    ``reference``: ``(cov, cov_se)`` that :func:`depth_reference` returned for a net with the same
    weights, ``n_samples`` and ``seed`` (the MC part does not depend on the activations' rule)."""
    with torch.no_grad():
        out = net.moment_forward(x).to_full()
    cov, cov_se = reference if reference is not None else depth_reference(net, x, n_samples, seed)
    return ApproximationReport(f"depth {len(net.variational_layers())} output covariance", out.cov.reshape(cov.shape).numpy(),
                               cov, cov_se, regime=regime)


def depth_reference(net: MomentSequential, x: torch.Tensor, n_samples: int = 20_000, seed: int = 6) -> tuple:
    """``(cov [n, n], cov_se [n, n])``: the sample covariance of ``n_samples`` weight draws of ``net``
    at ``x`` (generator seeded with ``seed``) and its standard errors — :func:`report_depth`'s reference."""
    with torch.no_grad():
        ys = net.sample_forward(x, n_samples, generator=_gen(seed))
    m = sample_moments(ys.reshape(n_samples, -1).numpy())
    return m["cov"], m["cov_se"]


# --------------------------------------------------------------------------- Eq. 16
def _softmax_gaussian(k: int, gen, scale: float = 0.5) -> Gaussian:
    z = Gaussian(torch.randn(k, generator=gen, dtype=F64), random_spd(k, gen, scale=scale))
    return Softmax()(z)


def check_eq16_plane_entropy(n_actions: int = 3, n_samples: int = 200_000, seed: int = 7, jitter: float = 1e-6,
                             loglik_fn: Callable | None = None, k: float = 5.0) -> CheckResult:
    """The softmax-covariance likelihood is a normalised density on the probability plane.

    For ``g`` = first-order softmax moments (rank K − 1) and ``a ~ g`` (on the plane),
    ``E[log N_plane(a)] = −½ (k log 2π + log|S_ε| + tr(S_ε⁻¹ S))`` with ``S = Uᵀ Σ U``,
    ``S_ε = S + ε I``, ``k = K − 1``. ``loglik_fn(a, g)`` replaces
    :func:`gaussian_log_likelihood` (e.g. one that counts K dimensions).
    """
    gen = _gen(seed)
    g = _softmax_gaussian(n_actions, gen)
    u = simplex_basis(n_actions)
    s = u.T @ g.cov @ u
    s_eps = s + jitter * torch.eye(n_actions - 1, dtype=F64)
    kdim = n_actions - 1
    analytic = -0.5 * (kdim * math.log(2 * math.pi) + torch.logdet(s_eps) + torch.trace(torch.linalg.solve(s_eps, s)))
    a = g.sample(n_samples, gen)
    fn = loglik_fn or (lambda t, gg: gaussian_log_likelihood(t, gg, jitter=jitter))
    ll = fn(a, g)
    return CheckResult(f"Eq. 16 likelihood on the simplex plane, K={n_actions}", analytic.item(), ll.mean().item(),
                       ll.std().item() / math.sqrt(n_samples), k=k, n_samples=n_samples)


# --------------------------------------------------------------------------- Eq. 2, 11, 13, 16 on a small network
def small_policy(seed: int = 8, n_inputs: int = 4, hidden: int = 8, n_actions: int = 3, weight_var: float = 0.1,
                 prior_var: float = 1.0) -> MomentSequential:
    """A small variational policy ``Linear → Tanh → Linear → Softmax`` with noticeable weight
    uncertainty (σ_j = ``weight_var``), float64 — the test bed of book chapter 4."""
    gen = _gen(seed)
    net = MomentSequential(VariationalLinear(n_inputs, hidden, prior_var=prior_var, dtype=F64), Tanh(),
                           VariationalLinear(hidden, n_actions, prior_var=prior_var, dtype=F64), Softmax())
    with torch.no_grad():
        for layer in net.variational_layers():
            layer.weight_mean.normal_(0.0, 1.0 / math.sqrt(layer.fan_in), generator=gen).mul_(2.0)
            layer.bias_mean.normal_(0.0, 0.3, generator=gen)
            layer.weight_rho.fill_(math.log(math.expm1(weight_var)))
    return net


@dataclass(frozen=True)
class ObservationModel:
    """``p(a | s, W) = N(a; f_W(s), r² I_K)``: makes the likelihood of Eq. 2/11/13 well defined.

    For fixed weights the network output ``f_W(s)`` (softmax probabilities) is deterministic, so
    ``p(a|s,W)`` needs an observation noise; ``r`` is its standard deviation [probability units].
    """

    r: float = 0.2

    def log_prob(self, a: torch.Tensor, f: torch.Tensor) -> torch.Tensor:
        k = f.shape[-1]
        return -0.5 * (k * math.log(2 * math.pi * self.r**2) + (a - f).pow(2).sum(-1) / self.r**2)


def likelihood_terms(net: MomentSequential, s: torch.Tensor, a: torch.Tensor, obs: ObservationModel,
                     n_samples: int = 200_000, seed: int = 9, samples: torch.Tensor | None = None) -> dict:
    """MC estimates (with SEs) and closed forms of the chapter-4 quantities for one (s, a).

    Returns a dict with ``elbo_term`` = E_q[log p(a|W)] (Eq. 13 right side), ``log_pi`` =
    log E_q[p(a|W)] (Eq. 11), ``gap_13`` = log_pi − elbo_term (Jensen gap), their SEs, and the
    moment forms ``eq16_obs`` = log N(a; μ_a, Σ_a + r² I) and ``eq16_printed`` = log N(a; μ_a, Σ_a)
    (plane density) from the first-order propagated moments. ``samples`` ``[N, K]`` reuses network
    outputs already drawn from q (e.g. across several ``obs``).
    """
    with torch.no_grad():
        f = net.sample_forward(s, n_samples, generator=_gen(seed)) if samples is None else samples  # [N, K]
        lp = obs.log_prob(a, f)
        n = lp.shape[0]
        elbo = lp.mean().item()
        elbo_se = lp.std().item() / math.sqrt(n)
        mx = lp.max()
        w = torch.exp(lp - mx)  # p / max p
        wbar = w.mean()
        log_pi = (mx + torch.log(wbar)).item()
        log_pi_se = (w.std() / wbar).item() / math.sqrt(n)
        infl = w / wbar - lp  # influence function of log(mean p) − mean(log p)
        gap_se = infl.std().item() / math.sqrt(n)
        g = net.moment_forward(s)
        k = g.n
        eq16_obs = gaussian_log_likelihood(a, Gaussian(g.mean, g.cov + obs.r**2 * torch.eye(k, dtype=g.dtype)),
                                           subspace="full").item()
        eq16_printed = gaussian_log_likelihood(a, g).item()
        # the same Gaussian forms with MC moments of f (what exact propagation would give)
        mc_mean = f.mean(0)
        mc_cov = torch.cov(f.T)
        eq16_obs_mc = gaussian_log_likelihood(a, Gaussian(mc_mean, mc_cov + obs.r**2 * torch.eye(k, dtype=f.dtype)),
                                              subspace="full").item()
    return {"elbo_term": elbo, "elbo_term_se": elbo_se, "log_pi": log_pi, "log_pi_se": log_pi_se,
            "gap_13": log_pi - elbo, "gap_13_se": gap_se, "eq16_obs": eq16_obs, "eq16_obs_mc_moments": eq16_obs_mc,
            "eq16_printed": eq16_printed, "n_samples": n}


def check_eq13_jensen(net: MomentSequential | None = None, s: torch.Tensor | None = None, a: torch.Tensor | None = None,
                      obs: ObservationModel = ObservationModel(), n_samples: int = 200_000, seed: int = 9,
                      k: float = 5.0) -> BoundResult:
    """Eq. 13: ``E_q[log p(a|s,W)] ≤ log π(a|s)`` (Jensen), both by MC from the same samples."""
    net, s, a = _defaults(net, s, a)
    t = likelihood_terms(net, s, a, obs, n_samples, seed)
    return BoundResult("Eq. 13: E_q[log p(a|W)] ≤ log π(a|s)", t["elbo_term"], t["log_pi"], t["gap_13_se"], k=k,
                       extra=t)


def check_eq16_direction(net: MomentSequential | None = None, s: torch.Tensor | None = None, a: torch.Tensor | None = None,
                         obs: ObservationModel = ObservationModel(), n_samples: int = 200_000, seed: int = 9,
                         k: float = 5.0) -> BoundResult:
    """The direction of Eq. 16 under the observation model: ``E_q[log p(a|W)] ≤ log N(a; μ_a, Σ_a + r² I)``.

    With exact moments this holds always (gap ``½ Σ (λ − log(1+λ))`` + a quadratic ≥ 0, book
    chapter 4); here ``μ_a, Σ_a`` are first-order propagated. So the moment likelihood is an
    *upper* estimate of the ELBO term, not a lower bound of ``log π``.
    """
    net, s, a = _defaults(net, s, a)
    t = likelihood_terms(net, s, a, obs, n_samples, seed)
    return BoundResult("Eq. 16 direction: E_q[log p(a|W)] ≤ log N(a; μ_a, Σ_a + r²I)", t["elbo_term"], t["eq16_obs"],
                       t["elbo_term_se"], k=k, extra=t)


def check_eq02_evidence_bound(net: MomentSequential | None = None, s: torch.Tensor | None = None,
                              a: torch.Tensor | None = None, obs: ObservationModel = ObservationModel(),
                              n_samples: int = 200_000, seed: int = 10, k: float = 5.0) -> BoundResult:
    """Eq. 2: ELBO = E_q[log p(a|W)] − KL[q‖p] ≤ log ∫ p(a|W) p(W) dW (evidence under the prior).

    The evidence is estimated by sampling weights from the prior N(0, c I) (same network shape).
    """
    net, s, a = _defaults(net, s, a)
    t = likelihood_terms(net, s, a, obs, n_samples, seed)
    elbo = t["elbo_term"] - net.kl().item()
    prior_net = _prior_copy(net)
    with torch.no_grad():
        f = prior_net.sample_forward(s, n_samples, generator=_gen(seed + 1))
        lp = obs.log_prob(a, f)
        mx = lp.max()
        w = torch.exp(lp - mx)
        log_ev = (mx + torch.log(w.mean())).item()
        se = math.hypot((w.std() / w.mean()).item() / math.sqrt(n_samples), t["elbo_term_se"])
    return BoundResult("Eq. 2: ELBO ≤ log evidence", elbo, log_ev, se, k=k, extra={**t, "kl": net.kl().item()})


def _prior_copy(net: MomentSequential) -> MomentSequential:
    import copy

    prior = copy.deepcopy(net)
    with torch.no_grad():
        for layer in prior.variational_layers():
            layer.weight_mean.zero_()
            if layer.has_bias:
                layer.bias_mean.zero_()
            layer.weight_rho.fill_(math.log(math.expm1(layer.prior_var)))
    return prior


def _defaults(net, s, a):
    net = small_policy() if net is None else net
    n_in = net.variational_layers()[0].fan_in
    s = torch.linspace(-1.0, 1.0, n_in, dtype=F64) if s is None else s
    a = torch.nn.functional.one_hot(torch.tensor(0), net.variational_layers()[-1].weight_mean.shape[0]).to(F64) if a is None else a
    return net, s, a


# --------------------------------------------------------------------------- sweeps for the book (chapter 2, 3)
def taylor_error_vs_noise(activation: MomentActivation, mu: float, ratios, n_samples: int = 100_000,
                          seed: int = 11, rule="taylor") -> dict:
    """Scalar input ``z ~ N(μ, (r |μ|)²)`` for each ratio ``r = σ/|μ|``: relative error of the
    first-order variance and mean against MC (common random numbers across ratios).

    Returns arrays ``ratio``, ``var_rel_err``, ``var_rel_se`` (MC's own relative SE of the
    variance), ``mean_abs_err``, ``mean_se``. ``rule`` measures another moment rule on the same
    samples (chapter 10); the default is Eq. 8.
    """
    gen = _gen(seed)
    eps = torch.randn(n_samples, generator=gen, dtype=F64)
    mu_t = torch.tensor([mu], dtype=F64)
    r_obj = resolve_rule(rule)
    out = {k: [] for k in ("ratio", "var_rel_err", "var_rel_se", "mean_abs_err", "mean_se")}
    for r in ratios:
        sigma = r * abs(mu)
        y = activation.f(mu + sigma * eps)
        m = sample_moments(y[:, None].numpy())
        var_mc, var_se = float(m["cov"][0, 0]), float(m["cov_se"][0, 0])
        moments = r_obj.elementwise(activation, DiagGaussian(mu_t, torch.tensor([sigma**2], dtype=F64)))
        y0, var_taylor = moments.mean, float(moments.var[0])
        out["ratio"].append(r)
        out["var_rel_err"].append(abs(var_taylor - var_mc) / var_mc if var_mc > 0 else float("nan"))
        out["var_rel_se"].append(var_se / var_mc if var_mc > 0 else float("nan"))
        out["mean_abs_err"].append(abs(float(y0) - float(m["mean"][0])))
        out["mean_se"].append(float(m["mean_se"][0]))
    return {k: np.asarray(v) for k, v in out.items()}


def deep_net(depth: int, width: int = 16, activation=Tanh, weight_var: float = 0.01, seed: int = 12,
             gain: float = 1.0, rule="taylor") -> MomentSequential:
    """``depth`` × (VariationalLinear(width, width) → activation), float64, means ~ N(0, gain²/width).

    ``rule``: the moment rule of every activation."""
    gen = _gen(seed)
    layers = []
    for _ in range(depth):
        lin = VariationalLinear(width, width, dtype=F64)
        with torch.no_grad():
            lin.weight_mean.normal_(0.0, gain / math.sqrt(width), generator=gen)
            lin.bias_mean.normal_(0.0, 0.1, generator=gen)
            lin.weight_rho.fill_(math.log(math.expm1(weight_var)))
        layers += [lin, activation(rule=rule)]
    return MomentSequential(*layers)


def taylor_error_vs_depth(depths, width: int = 16, activation=Tanh, weight_var: float = 0.01, n_samples: int = 20_000,
                          seed: int = 13, input_scale: float = 1.0, rule="taylor",
                          gain: float = 1.0, references: dict | None = None) -> list[ApproximationReport]:
    """First-order output covariance of nets of growing depth (same weights, truncated) vs MC.

    Each report's ``extra['rel_fro']`` is ``‖Σ_taylor − Σ_mc‖_F / ‖Σ_mc‖_F`` and ``extra['noise_fro']``
    the same norm of the MC standard errors relative to ``‖Σ_mc‖_F`` (the resolution).
    ``rule`` and ``gain`` (weight-mean scale) measure other rules and nets (chapter 10); the MC
    reference does not depend on the rule, so equal seeds compare rules on the same samples.
    ``references``: a dict shared by calls that differ only in ``rule`` (chapter 10 compares five):
    each depth's MC reference — nearly all of the cost — is then drawn once, not once per rule.
    """
    full = deep_net(max(depths), width, activation, weight_var, seed, gain=gain, rule=rule)
    x = input_scale * torch.linspace(-1.0, 1.0, width, dtype=F64)
    reports = []
    for d in depths:
        net = MomentSequential(*list(full)[: 2 * d])
        # everything the draws depend on (the weights follow from seed, gain, width, depth), not the rule
        key = (d, width, activation.__name__, weight_var, n_samples, seed, input_scale, gain)
        ref = references.get(key) if references is not None else None
        if ref is None:
            ref = depth_reference(net, x, n_samples, seed + d)
            if references is not None:
                references[key] = ref
        rep = report_depth(net, x, n_samples=n_samples, seed=seed + d, regime=f"depth {d}, σ_w = {weight_var:g}",
                           reference=ref)
        fro = np.linalg.norm(rep.reference)
        rep.extra.update(rel_fro=float(np.linalg.norm(rep.approx - rep.reference) / fro),
                         noise_fro=float(np.linalg.norm(rep.reference_stderr) / fro), depth=d)
        reports.append(rep)
    return reports


def eq07_z_by_class(result: CheckResult, n: int, m: int) -> dict[str, float]:
    """Largest |z| of an Eq. 7 check per class of covariance entry (Fig. 1 order, p = i m + j).

    Classes: the means, the variances (p = q), same column j = j' across rows i ≠ i', same row
    i = i' across columns j ≠ j', and i ≠ i', j ≠ j'.
    """
    z = np.abs(result.z)
    nm = n * m
    if z.size != nm + nm * nm:
        raise ValueError(f"result has {z.size} entries, expected {nm + nm * nm} for n={n}, m={m}")
    zc = z[nm:].reshape(n, m, n, m)
    i, j, i2, j2 = np.meshgrid(np.arange(n), np.arange(m), np.arange(n), np.arange(m), indexing="ij")
    classes = {
        "mean": z[:nm],
        "variances (i = i', j = j')": zc[(i == i2) & (j == j2)],
        "i ≠ i', j = j'": zc[(i != i2) & (j == j2)],
        "i = i', j ≠ j'": zc[(i == i2) & (j != j2)],
        "i ≠ i', j ≠ j'": zc[(i != i2) & (j != j2)],
    }
    return {name: float(v.max()) if v.size else float("nan") for name, v in classes.items()}


def conv_via_product_moments(layer: VariationalConv1d, g: Gaussian) -> Gaussian:
    """A conv layer's output moments computed as Eq. 7 on its im2col matrix (slow, for teaching).

    Row ``i`` of ``X`` is the zero-padded patch under output position ``i`` plus the constant 1 of
    the bias: ``vec(X) = S [x; 1]`` for a 0/1 selection matrix ``S``, so ``C_ii'`` are blocks of
    ``S Σ Sᵀ`` — correlated rows. Returns a ``Gaussian`` in the layer's channel-major order.
    """
    c, k, s, p = layer.in_channels, layer.kernel_size, layer.stride, layer.padding
    length = g.n // c
    l_out, c_out = layer.output_length(length), layer.out_channels
    d = c * k + 1
    sel = torch.zeros(l_out * d, c * length + 1, dtype=g.dtype)
    for i in range(l_out):
        for ch in range(c):
            for t in range(k):
                pos = s * i + t - p
                if 0 <= pos < length:
                    sel[i * d + ch * k + t, ch * length + pos] = 1.0
        sel[i * d + d - 1, -1] = 1.0
    x_mean = torch.cat([g.mean, torch.ones(1, dtype=g.dtype)])
    x_cov = torch.nn.functional.pad(g.cov, (0, 1, 0, 1))
    bias = layer.bias_mean if layer.has_bias else torch.zeros(c_out, dtype=g.dtype)
    mean_w = torch.cat([layer.weight_mean.reshape(c_out, -1), bias[:, None]], 1).T  # [d, m]
    if not layer.has_bias:
        sel = sel.reshape(l_out, d, -1)[:, :-1].reshape(l_out * (d - 1), -1)
        mean_w, d = mean_w[:-1], d - 1
    mz, cz = product_moments((sel @ x_mean).reshape(l_out, d), sel @ x_cov @ sel.T, mean_w, layer.weight_var)
    perm = torch.tensor([i * c_out + j for j in range(c_out) for i in range(l_out)])  # Fig. 1 order → ours
    return Gaussian(mz[perm], cz[perm][:, perm])


# --------------------------------------------------------------------------- every moment path an agent uses
INPUT_TYPES = ("point", "diag", "block", "full", "lowrank")
# Input types on which each conv mode is exact for the entries it keeps (it treats correlations its
# structure cannot hold as zero, so a richer input would make it an approximation, not a check).
CONV_EXACT_INPUTS = {"diag": ("point", "diag"), "channel": ("point", "diag", "block"),
                     "full": ("point", "diag", "block", "full"), "lowrank": ("point", "diag", "lowrank")}


def random_map_moments(kind: str, channels: int, length: int, gen: torch.Generator):
    """A random float64 moment object over a map ``[channels, length]`` of type ``kind``.

    ``"point"`` a zero-variance ``DiagGaussian.deterministic`` (what the first conv layer of a
    policy sees); ``"diag"`` variances in [0.1, 0.6]; ``"block"`` a random SPD block per channel;
    ``"full"`` one SPD covariance over the channel-major flattened map; ``"lowrank"`` two random
    directions plus a diagonal in [0, 0.2]. Means N(0, 1)."""
    mean = torch.randn(channels, length, generator=gen, dtype=F64)
    if kind == "point":
        return DiagGaussian.deterministic(mean)
    if kind == "diag":
        return DiagGaussian(mean, 0.1 + 0.5 * torch.rand(channels, length, generator=gen, dtype=F64))
    if kind == "block":
        return BlockGaussian(mean, torch.stack([random_spd(length, gen, scale=0.5) for _ in range(channels)]))
    if kind == "full":
        return Gaussian(mean.flatten(), random_spd(channels * length, gen, scale=0.5))
    if kind == "lowrank":
        return LowRankGaussian(mean, 0.5 * torch.randn(2, channels, length, generator=gen, dtype=F64),
                               0.2 * torch.rand(channels, length, generator=gen, dtype=F64))
    raise ValueError(f"kind must be one of {INPUT_TYPES}, got {kind!r}")


def _randomise(layer, gen: torch.Generator, var_lo: float, var_hi: float):
    """Means N(0, 1), σ_j uniform in [var_lo, var_hi]: every term of Eq. 7 of order one."""
    with torch.no_grad():
        layer.weight_mean.normal_(0.0, 1.0, generator=gen)
        layer.bias_mean.normal_(0.0, 1.0, generator=gen)
        n = layer.weight_rho.shape[0]
        layer.weight_rho.copy_(torch.log(torch.expm1(var_lo + (var_hi - var_lo) * torch.rand(n, generator=gen, dtype=F64))))
    return layer


def _as_full(out, channels: int | None = None) -> Gaussian:
    """Any layer output as a full Gaussian over its flattened entries (a map via ``convert``)."""
    if isinstance(out, Gaussian):
        return out
    if isinstance(out, DiagGaussian) and out.mean.ndim == 1:  # dense-layer variances [m]
        return out.to_full()
    return out.convert("full", channels)


def _quiet_copy(layer):
    """The same mean weights with every σ_j at its floor: the input term of Eq. 7 alone."""
    quiet = copy.deepcopy(layer)
    with torch.no_grad():
        quiet.weight_rho.fill_(-200.0)  # σ_j = softplus(−200) + VAR_FLOOR ≈ 1e-12
    return quiet


def _total_and_input_term(layer, g) -> tuple[Gaussian, Gaussian]:
    channels = getattr(layer, "out_channels", None)  # a conv output is a map
    return _as_full(layer(g), channels), _as_full(_quiet_copy(layer)(g), channels)


def halved_input_term(layer, g) -> Gaussian:
    """Wrong twin (the planted bug of issue 14): ``μ_jᵀ Σ_x μ_j'`` — for a conv ``K Σ_x Kᵀ`` — halved.

    The layer's own output minus half of what a copy without weight noise gives; any layer, any
    input type, returned as a full Gaussian (compare with the same mask as the layer's output)."""
    out, inp = _total_and_input_term(layer, g)
    return Gaussian(out.mean, out.cov - 0.5 * inp.cov)


def halved_noise_term(layer, g) -> Gaussian:
    """Wrong twin: the weight-noise term ``σ_j (tr Σ_x + ‖μ_x‖² + 1)`` — for a conv ``σ_j (G + 1)`` — halved."""
    out, inp = _total_and_input_term(layer, g)
    return Gaussian(out.mean, inp.cov + 0.5 * (out.cov - inp.cov))


def _label(what: str, moments_fn) -> str:
    return what if moments_fn is None else f"{what} via {getattr(moments_fn, '__name__', 'moments_fn')}"


def check_linear_on(input_type: str = "diag", output_cov: str = "full", channels: int = 2, length: int = 3,
                    out_features: int = 3, n_samples: int = 200_000, seed: int = 40,
                    moments_fn: Callable | None = None, k: float = 5.0) -> CheckResult:
    """``VariationalLinear`` (Eq. 7 with n = 1) on each input type it accepts, against Monte Carlo.

    The input is ``d = channels × length`` features: a ``DiagGaussian [d]`` (``"point"``, ``"diag"``:
    the Trust-Nav head after a diagonal trunk), a ``BlockGaussian [C, L]`` (``"block"``), a full
    ``Gaussian [d]`` (``"full"``: after a full or channel trunk) or a flattened ``LowRankGaussian``
    (``"lowrank"``: after the low-rank trunk). Input and weights are sampled (the layer's
    ``.sampled``); every entry is compared for ``output_cov="full"``, the means and variances for
    ``"diag"``. ``moments_fn(layer, g)`` replaces the moment forward (e.g. :func:`halved_input_term`).
    """
    gen = _gen(seed)
    layer = _randomise(VariationalLinear(channels * length, out_features, output_cov=output_cov, dtype=F64), gen, 0.1, 0.5)
    g = random_map_moments(input_type, channels, length, gen)
    if isinstance(g, DiagGaussian):
        g = DiagGaussian.deterministic(g.mean.flatten()) if g.is_point else DiagGaussian(g.mean.flatten(), g.var.flatten())
    elif isinstance(g, LowRankGaussian):
        g = g.flatten()
    with torch.no_grad():
        out = _as_full(layer(g) if moments_fn is None else moments_fn(layer, g))
        xs = g.sample(n_samples, gen).reshape(n_samples, channels * length)
        ys = layer.sampled(xs, gen)
    mask = None if output_cov == "full" else np.eye(out_features, dtype=bool)
    name = f"VariationalLinear on {type(g).__name__} ({input_type}), output_cov={output_cov!r}"
    return _moment_check(_label(name, moments_fn), out.mean, out.cov, ys, mask=mask, k=k)


def _conv_draws(layer: VariationalConv1d, xs: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
    """One filter draw per input draw ``xs [N, C_in, L]`` by im2col (independent of ``.sampled``):
    ``z_j(i) = Σ_{c,t} w_jct x_c(s i + t − p) + b_j``, returned flattened channel-major ``[N, C_out L']``."""
    w, b = layer.sample_weights(xs.shape[0], gen)  # [N, C_out, C_in, k], [N, C_out]
    p = layer.padding
    patches = torch.nn.functional.pad(xs, (p, p)).unfold(-1, layer.kernel_size, layer.stride)  # [N, C_in, L', k]
    z = torch.einsum("nclk,njck->njl", patches, w)
    return (z + b[:, :, None]).flatten(-2) if b is not None else z.flatten(-2)


def check_conv_on(input_type: str = "diag", cov: str = "diag", in_channels: int = 2, out_channels: int = 3,
                  length: int = 8, kernel_size: int = 3, stride: int = 2, padding: int = 1, n_samples: int = 200_000,
                  seed: int = 41, moments_fn: Callable | None = None, k: float = 5.0) -> CheckResult:
    """``VariationalConv1d(cov=cov)`` on an input of ``input_type`` against Monte Carlo (input and
    filters sampled), for the entries its output keeps: the variances (``"diag"``; ``"lowrank"``,
    whose means and variances are exact at any rank), the per-channel blocks (``"channel"``) or
    every entry (``"full"``). ``input_type`` must be one the mode is exact on
    (:data:`CONV_EXACT_INPUTS`); ``"point"`` takes the zero-variance fast path of the policy's
    first layer. The samples come from an im2col product, not the layer's own ``.sampled``.
    ``moments_fn(layer, g)`` replaces the moment forward.
    """
    if cov not in CONV_EXACT_INPUTS or input_type not in CONV_EXACT_INPUTS[cov]:
        raise ValueError(f"cov={cov!r} is exact on inputs {CONV_EXACT_INPUTS.get(cov)}, not {input_type!r}")
    gen = _gen(seed)
    layer = _randomise(VariationalConv1d(in_channels, out_channels, kernel_size, stride=stride, padding=padding,
                                         cov=cov, dtype=F64), gen, 0.05, 0.25)
    g = random_map_moments(input_type, in_channels, length, gen)
    with torch.no_grad():
        out = _as_full(layer(g) if moments_fn is None else moments_fn(layer, g), out_channels)
        xs = g.sample(n_samples, gen).reshape(n_samples, in_channels, length)
        ys = _conv_draws(layer, xs, gen)
    n_out = out.n
    if cov == "full":
        mask = None
    elif cov == "channel":
        ch = np.repeat(np.arange(out_channels), n_out // out_channels)
        mask = ch[:, None] == ch[None, :]
    else:
        mask = np.eye(n_out, dtype=bool)
    name = f"VariationalConv1d cov={cov!r} on {type(g).__name__} ({input_type})"
    return _moment_check(_label(name, moments_fn), out.mean, out.cov, ys, mask=mask, k=k)


# --------------------------------------------------------------------------- the whole §4.1 policy
# The §4.1 trunk's kernels and strides with fewer filters (4, 6, 8 instead of 32, 64, 128): the same
# modules and moment paths as the agents' policy, but 10^5 weight draws take seconds, not minutes.
POLICY_CHECK_LAYERS = ((4, 5, 2), (4, 5, 2), (4, 5, 2), (6, 3, 2), (6, 3, 1), (6, 3, 2), (8, 1, 1), (8, 1, 1), (8, 1, 1))


def policy_case(trunk_cov: str = "full", n_beams: int = 24, seed: int = 30, layers=POLICY_CHECK_LAYERS,
                var_scale: float = 1.0):
    """A float64 §4.1 policy (``build_policy``: conv trunk → Flatten → pose → dense head with full
    3×3 action covariance → softmax), its default initial weights (seeded, the global RNG left
    untouched) with every σ_j × ``var_scale``, and one state: ``(net, ranges [1, 1, n_beams], pose [1, 3])``.
    Equal ``seed`` gives equal weights for every ``trunk_cov``."""
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        net = build_policy(n_beams=n_beams, trunk_cov=trunk_cov, layers=layers, dtype=F64)
    gen = _gen(seed + 1)
    net.scale_weight_variance(var_scale)
    x = torch.rand(1, 1, n_beams, generator=gen, dtype=F64)
    pose = torch.rand(1, 3, generator=gen, dtype=F64)
    return net, x, pose


def policy_samples(n_samples: int = 100_000, seed: int = 30, **case) -> torch.Tensor:
    """Action probabilities ``[n_samples, 3]`` of :func:`policy_case` under weights drawn from q
    (``sample_forward``; the trunk structure does not matter to sampling)."""
    net, x, pose = policy_case(seed=seed, **case)
    with torch.no_grad():
        return net.sample_forward(x, n_samples, extra=pose, generator=_gen(seed + 2), chunk_size=5000)[:, 0]


def check_policy_action_moments(trunk_cov: str = "full", n_samples: int = 100_000, seed: int = 30, k: float = 5.0,
                                samples: torch.Tensor | None = None, **case) -> CheckResult:
    """The whole policy's action mean μ_a and covariance Σ_a (moment forward) against ``sample_forward``.

    With the full trunk every layer is exact and the only approximation is Eq. 8 through ELU and
    the softmax, whose error at the initial weight variances is below the sampling error of 10^5
    draws: a check. (The diagonal trunk is an approximation: :func:`report_policy_action_cov`.)
    ``samples`` reuses draws of :func:`policy_samples` with the same ``seed`` and ``case``.
    """
    net, x, pose = policy_case(trunk_cov, seed=seed, **case)
    ys = policy_samples(n_samples, seed, **case) if samples is None else samples
    with torch.no_grad():
        g = net(x, extra=pose)
    return _moment_check(f"§4.1 policy, {trunk_cov} trunk: μ_a and Σ_a vs sample_forward", g.mean[0], g.cov[0], ys, k=k)


def report_policy_action_cov(trunk_cov: str = "diag", n_samples: int = 100_000, seed: int = 30,
                             samples: torch.Tensor | None = None, **case) -> ApproximationReport:
    """Σ_a of the policy with ``trunk_cov`` (default the agents' diagonal trunk) against
    ``sample_forward``, with MC's own standard errors: its error, measured, not a verdict."""
    net, x, pose = policy_case(trunk_cov, seed=seed, **case)
    ys = policy_samples(n_samples, seed, **case) if samples is None else samples
    with torch.no_grad():
        g = net(x, extra=pose)
    m = sample_moments(ys.numpy())
    n_beams = x.shape[-1]
    return ApproximationReport(f"§4.1 policy Σ_a, {trunk_cov} trunk", g.cov[0].numpy(), m["cov"], m["cov_se"],
                               regime=f"{n_beams} beams, initial weight variances, {ys.shape[0]:,} weight draws")
