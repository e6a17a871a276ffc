"""Shared machinery of the variational layers: Gaussian weights, positive variances, KL.

Every variational layer holds, per output neuron / filter ``j``, a weight vector
``w_j ~ N(μ_j, σ_j I)`` (Σ_wj = σ_j I, Section 3.1 of the paper) and, if ``bias=True``, a bias
``b_j`` that we treat as one more weight on a constant input ``1``: ``[w_j; b_j] ~ N([μ_j; β_j],
σ_j I)``. So the bias is Gaussian, shares its neuron's variance σ_j, and is covered by the KL
(D = fan-in + 1). The alternative (a deterministic bias) would make the KL ignore a parameter
the likelihood depends on; this choice keeps "Σ_wj = σ_j I" literally true for the augmented
vector and costs one term (σ_j · 1) in the output variance.

σ_j is ``softplus(ρ_j) + VAR_FLOOR``: positive for every real ρ_j, with gradients that do not
vanish for small variances (softplus(ρ) ≈ e^ρ there).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from trustnav_core.moments.gaussian import portable_sqrt
from trustnav_core.moments.kl import kl_isotropic

__all__ = ["VariationalLayer", "VAR_FLOOR", "inverse_softplus", "weight_variance"]

VAR_FLOOR = 1e-12  # smallest weight variance [weight units²]; keeps log σ_j finite in the KL


def weight_variance(rho: torch.Tensor) -> torch.Tensor:
    """σ = softplus(ρ) + VAR_FLOOR, elementwise: the variance a parameter ρ stands for."""
    return F.softplus(rho) + VAR_FLOOR


def inverse_softplus(y: torch.Tensor) -> torch.Tensor:
    """ρ with softplus(ρ) = y for y > 0 (stable for tiny y)."""
    return y + torch.log(-torch.expm1(-y))


def _parameter(name: str) -> property:
    """A class attribute that reads parameter ``name`` straight from ``_parameters``.

    ``nn.Module`` finds parameters through its ``__getattr__`` fallback, about 1 µs a read; a layer's
    moment pass reads its weights some ten times, which is a tenth of a small layer's cost at batch 1.
    A missing entry raises ``AttributeError``, as ``nn.Module`` would, so ``register_parameter`` works."""

    def read(self):
        try:
            return self._parameters[name]
        except KeyError:
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}") from None

    return property(read)


class VariationalLayer(nn.Module):
    """Base class: Gaussian weights ``[out, *in_shape]`` with one variance per output.

    Attributes
    ----------
    weight_mean : Parameter ``[out, *in_shape]`` (``[out, in]`` dense, ``[out, C_in, k]`` conv).
    bias_mean : Parameter ``[out]`` or None.
    weight_rho : Parameter ``[out]``; ``weight_var = softplus(weight_rho) + VAR_FLOOR``.
    prior_var : float, c of the prior N(0, c I).
    """

    weight_mean = _parameter("weight_mean")
    bias_mean = _parameter("bias_mean")
    weight_rho = _parameter("weight_rho")

    def __init__(self, out_features: int, in_shape: tuple[int, ...], *, prior_var: float, bias: bool,
                 init_var: float | None, dtype: torch.dtype | None, device=None):
        super().__init__()
        if not (isinstance(prior_var, (int, float)) and math.isfinite(prior_var) and prior_var > 0):
            raise ValueError(f"prior_var must be a positive finite number, got {prior_var!r}")
        if not isinstance(bias, bool):
            raise TypeError(f"bias must be True or False, got {bias!r}")
        fan_in = math.prod(in_shape)
        if init_var is None:
            init_var = 0.01 / fan_in  # weight std ≈ 0.17 × the std of the uniform mean init
        if not (isinstance(init_var, (int, float)) and init_var > 0):
            raise ValueError(f"init_var must be a positive number, got {init_var!r}")
        factory = {"dtype": dtype or torch.get_default_dtype(), "device": device}
        self.prior_var = float(prior_var)
        self.fan_in = fan_in
        bound = 1.0 / math.sqrt(fan_in)  # the default init of torch.nn.Linear / Conv1d
        self.weight_mean = nn.Parameter(torch.empty(out_features, *in_shape, **factory).uniform_(-bound, bound))
        # registered even when None: the class property reads _parameters, and plain assignment of a
        # None would hit that property instead of nn.Module's bookkeeping
        self.register_parameter("bias_mean", nn.Parameter(torch.empty(out_features, **factory).uniform_(-bound, bound))
                                if bias else None)
        rho0 = inverse_softplus(torch.tensor(float(init_var), dtype=torch.float64)).item()
        self.weight_rho = nn.Parameter(torch.full((out_features,), rho0, **factory))

    def _check_dtype(self, dtype: torch.dtype) -> None:
        if dtype != self.weight_mean.dtype:
            raise TypeError(f"input dtype {dtype} differs from the layer's {self.weight_mean.dtype}")

    @property
    def has_bias(self) -> bool:
        return self.bias_mean is not None

    @property
    def weight_var(self) -> torch.Tensor:
        """σ_j, ``[out]``, positive: the variance of every entry of ``[w_j; b_j]``."""
        return weight_variance(self.weight_rho)

    @property
    def dim_per_output(self) -> int:
        """D: entries of one augmented weight vector (fan-in, plus 1 with a bias)."""
        return self.fan_in + int(self.has_bias)

    def derived(self, name: str, compute):
        """``compute()``, a function of this layer's weights, reused between calls while autograd
        is off (acting, evaluation) and no weight changed since.

        The key is each parameter's storage and in-place version counter, which every in-place
        torch op bumps: ``load_state_dict``, ``copy_``, and the optimizers' default steps. A *fused*
        optimizer kernel writes the parameters without bumping it; call
        ``torch.autograd.graph.increment_version(params)`` after such a step, as the agents' learner
        does. With gradients on, or while tracing, it is computed afresh so that gradients reach the
        parameters.
        """
        p = self._parameters  # read once: this runs about ten times per policy forward
        wm, rho, bias = p["weight_mean"], p["weight_rho"], p["bias_mean"]
        if (torch.is_grad_enabled() and (wm.requires_grad or rho.requires_grad)) or torch.jit.is_tracing():
            return compute()
        key = (wm.data_ptr(), wm._version, rho.data_ptr(), rho._version, wm.dtype, wm.device)
        if bias is not None:
            key += (bias.data_ptr(), bias._version)
        cache = self.__dict__.get("_derived_cache")
        if cache is None:
            cache = self.__dict__["_derived_cache"] = {}
        hit = cache.get(name)
        if hit is None or hit[0] != key:
            with torch.no_grad():
                hit = (key, compute())
            cache[name] = hit
        return hit[1]

    def weight_moments(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(μ_W² [out, *in_shape], σ [out], σ [out, 1])``: what every moment forward needs of the
        weights. The column view is what a conv layer's variance map ``[N, out, L']`` broadcasts
        against; it is made once per weight change instead of once per call."""
        def compute():
            sig = self.weight_var
            return self.weight_mean.square(), sig, sig[:, None]

        return self.derived("moments", compute)

    def mean_sq_norm(self) -> torch.Tensor:
        """‖μ_j‖² of the augmented weight vectors, ``[out]``."""
        sq = self.weight_mean.flatten(1).pow(2).sum(1)
        if self.has_bias:
            sq = sq + self.bias_mean.pow(2)
        return sq

    def kl(self) -> torch.Tensor:
        """Exact KL[q ‖ N(0, c I)] of this layer's weights and biases, summed (Eq. 4, corrected)."""
        return kl_isotropic(self.mean_sq_norm(), self.weight_var, self.dim_per_output, self.prior_var)

    def sample_weights(self, n_samples: int, generator: torch.Generator | None = None):
        """Draw ``n_samples`` weight sets from q: ``W [S, out, *in_shape]``, ``b [S, out]`` or None."""
        if torch.jit.is_tracing() and isinstance(n_samples, torch.Tensor):
            n_samples = int(n_samples)  # a traced shape: the export fixes the number of samples k
        if not isinstance(n_samples, int) or n_samples < 1:
            raise ValueError(f"n_samples must be a positive int, got {n_samples!r}")
        std = portable_sqrt(self.weight_var)
        shape = (n_samples, *self.weight_mean.shape)
        eps = torch.randn(shape, dtype=self.weight_mean.dtype, device=self.weight_mean.device, generator=generator)
        w = torch.addcmul(self.weight_mean, std.view(-1, *([1] * (self.weight_mean.ndim - 1))), eps)
        b = None
        if self.has_bias:
            eps_b = torch.randn(n_samples, self.weight_mean.shape[0], dtype=w.dtype, device=w.device, generator=generator)
            b = torch.addcmul(self.bias_mean, std, eps_b)
        return w, b
