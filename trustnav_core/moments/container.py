"""A container that chains moment layers, with three ways to run the same weights.

- **moments** (``mode="moments"``, default): a Tensor input is lifted to a zero-variance
  Gaussian and every layer propagates mean and covariance (Eq. 5–8). This is Trust-Nav's forward.
- **mean** (``mode="mean"``): point weights = the weight means, plain tensors through
  ``F.conv1d``/``F.linear`` — the deterministic twin (Det-Nav baseline, ablations).
- **sampling** (:meth:`MomentSequential.sample_forward`): draw weight sets from q and run each —
  the Monte Carlo reference for the moment forward, and the MC baselines.
"""

from __future__ import annotations

import torch
from torch import nn

from trustnav_core.moments.base import VariationalLayer, weight_variance
from trustnav_core.moments.gaussian import as_moments, is_moments
from trustnav_core.moments.kl import kl_isotropic
from trustnav_core.moments.reshape import ConcatExtra

__all__ = ["MomentSequential", "MODES"]

MODES = ("moments", "mean")


class MomentSequential(nn.Sequential):
    """``nn.Sequential`` of moment layers; ``forward(x, extra=None)``.

    ``extra`` is handed to every :class:`~trustnav_core.moments.reshape.ConcatExtra` in the chain
    (e.g. the pose vector ``[B, 3]`` that joins before the dense head). :meth:`kl` sums the exact
    KL of every variational layer inside (Eq. 4, corrected).
    """

    def __init__(self, *layers: nn.Module, mode: str = "moments"):
        super().__init__(*layers)
        for layer in layers:
            if not callable(getattr(layer, "sampled", None)):
                raise TypeError(f"{type(layer).__name__} is not a moment layer (it has no .sampled method)")
        self.mode = mode

    @property
    def mode(self) -> str:
        return self._mode

    @mode.setter
    def mode(self, value: str) -> None:
        if value not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {value!r}")
        self._mode = value

    def forward(self, x, extra=None, mode: str | None = None):
        """Moments (a Gaussian type out) or, in mode ``"mean"``, a plain tensor out."""
        mode = self.mode if mode is None else mode
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        return self.mean_forward(x, extra) if mode == "mean" else self.moment_forward(x, extra)

    def moment_forward(self, x, extra=None):
        """Propagate moments; a plain tensor ``x`` is a point input (zero variance)."""
        h = as_moments(x)
        for layer in self:
            if isinstance(layer, ConcatExtra):
                h = layer(h, extra)
            else:
                h = layer.moment_forward(h) if isinstance(layer, MomentSequential) else layer(h)
        return h

    def mean_forward(self, x: torch.Tensor, extra: torch.Tensor | None = None) -> torch.Tensor:
        """Deterministic forward with point weights = weight means (Det-Nav)."""
        if is_moments(x) or is_moments(extra):
            raise TypeError("mean_forward takes plain tensors; use moment_forward for Gaussian inputs")
        h = x
        for layer in self:
            if isinstance(layer, ConcatExtra):
                h = layer(h, extra)
            else:
                h = layer.mean_forward(h) if isinstance(layer, MomentSequential) else layer(h)
        return h

    def sample_forward(self, x, n_samples: int, extra=None, generator: torch.Generator | None = None,
                       chunk_size: int | None = None) -> torch.Tensor:
        """Run ``n_samples`` weight sets drawn from q: returns ``[n_samples, *batch, out]``.

        A Gaussian-type ``x`` (or ``extra``) is sampled too, one input draw per weight draw, so
        the samples follow the joint model the moment forward describes. ``chunk_size`` bounds
        memory (weight sets per pass; default all at once up to 256).
        """
        if not isinstance(n_samples, int) or n_samples < 1:
            raise ValueError(f"n_samples must be a positive int, got {n_samples!r}")
        chunk = min(n_samples, chunk_size or 256)
        outs = []
        done = 0
        while done < n_samples:
            s = min(chunk, n_samples - done)
            h = x.sample(s, generator) if is_moments(x) else x.unsqueeze(0).expand(s, *x.shape)
            e = extra.sample(s, generator) if is_moments(extra) else extra
            for layer in self:
                h = layer.sampled(h, e, generator) if isinstance(layer, ConcatExtra) else layer.sampled(h, generator)
            outs.append(h)
            done += s
        return torch.cat(outs, 0)

    def variational_layers(self) -> list[VariationalLayer]:
        return [m for m in self.modules() if isinstance(m, VariationalLayer)]

    @torch.no_grad()
    def scale_weight_variance(self, factor: float) -> "MomentSequential":
        """Multiply every variational layer's weight variance σ² by ``factor``, in place (ρ ← log(expm1(σ²·
        factor)), softplus inverted; at factor 1 ρ moves by rounding only). Returns ``self``. The
        checks and benchmarks that study the moments at larger weight variances use it."""
        for layer in self.variational_layers():
            layer.weight_rho.copy_(torch.log(torch.expm1(layer.weight_var * factor)))
        return self

    def kl(self) -> torch.Tensor:
        """Σ over variational layers of the exact KL[q ‖ N(0, c I)] (Eq. 4, corrected) [nats].

        Equal to ``Σ layer.kl()`` (to float rounding), evaluated as one :func:`kl_isotropic` over
        the neurons of all layers at once: every weight and bias mean in one vector, squared and
        summed into its neuron's ‖μ_i‖² by one ``index_add``. That is a few kernels for the whole
        network instead of a dozen per layer, forward and backward; Table 1's preset evaluates it
        at every update."""
        layers = self.variational_layers()
        if not layers:
            raise ValueError("this container has no variational layers")
        neuron_of_entry, dim, prior_var = self._kl_layout(layers)
        means = torch.cat([t.reshape(-1) for layer in layers
                           for t in (layer.weight_mean, layer.bias_mean) if t is not None])
        mean_sq_norm = means.new_zeros(dim.shape).index_add(0, neuron_of_entry, means.square())
        var = weight_variance(torch.cat([layer.weight_rho for layer in layers]))
        return kl_isotropic(mean_sq_norm, var, dim, prior_var)

    def _kl_layout(self, layers: list[VariationalLayer]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(neuron of each mean entry [E] long, D per neuron [H], c per neuron [H])`` for :meth:`kl`,
        in the order the layers' ``weight_mean`` (one row per neuron) and ``bias_mean`` are
        concatenated there. Kept while the layers' shapes, biases, priors, dtype and device stay."""
        ref = layers[0].weight_mean
        key = (ref.dtype, ref.device, *((tuple(l.weight_mean.shape), l.has_bias, l.prior_var) for l in layers))
        cached = self.__dict__.get("_kl_layout_cache")
        if cached is not None and cached[0] == key:
            return cached[1]
        owners, dims, priors, first = [], [], [], 0
        for layer in layers:
            n_out = layer.weight_mean.shape[0]
            neurons = torch.arange(first, first + n_out, device=ref.device)
            owners.append(neurons.repeat_interleave(layer.weight_mean[0].numel()))
            if layer.has_bias:
                owners.append(neurons)
            dims.append(torch.full((n_out,), float(layer.dim_per_output), dtype=ref.dtype, device=ref.device))
            priors.append(torch.full((n_out,), float(layer.prior_var), dtype=ref.dtype, device=ref.device))
            first += n_out
        layout = (torch.cat(owners), torch.cat(dims), torch.cat(priors))
        self.__dict__["_kl_layout_cache"] = (key, layout)
        return layout

    def sampled(self, x, generator=None):
        """Nesting support: run the chain on samples ``[S, ...]`` (no ConcatExtra inside)."""
        for layer in self:
            if isinstance(layer, ConcatExtra):
                raise TypeError("a nested MomentSequential cannot contain ConcatExtra")
            x = layer.sampled(x, generator)
        return x
