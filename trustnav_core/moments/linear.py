"""Variational dense layer: the moments of ``z = Wᵀ x + b`` for a Gaussian input (Eq. 5–7).

A dense layer is Eq. 7 with a single input row (n = 1): for ``x`` with mean ``μ`` and covariance
``Σ_x`` independent of the weights, and ``[w_j; b_j] ~ N([μ_j; β_j], σ_j I)`` independent across
``j`` (book chapter 1, "A dense layer is the case n = 1"; chapter 3 for the layer)::

    E[z_j]         = μ_jᵀ μ + β_j
    Cov(z_j, z_j') = μ_jᵀ Σ_x μ_j'  +  δ_jj' σ_j (tr Σ_x + ‖μ‖² + 1)

(the ``+ 1`` is the bias's own variance; it disappears with ``bias=False``). Exact, not an
approximation, for any input distribution with these moments.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from trustnav_core.moments.base import VariationalLayer
from trustnav_core.moments.gaussian import BlockGaussian, DiagGaussian, Gaussian, LowRankGaussian

__all__ = ["VariationalLinear"]

OUTPUT_COVS = ("full", "diag")


class VariationalLinear(VariationalLayer):
    """Dense layer with Gaussian weights, one learnable variance per output neuron (Eq. 5–7).

    Parameters
    ----------
    in_features, out_features : d and m.
    prior_var : c of the prior N(0, c I) used by :meth:`kl` (Eq. 4).
    bias : a Gaussian bias sharing σ_j (see :mod:`trustnav_core.moments.base`).
    output_cov : ``"full"`` → returns :class:`Gaussian` with the exact ``[..., m, m]`` covariance;
        ``"diag"`` → returns :class:`DiagGaussian` (the exact variances, off-diagonals dropped).
    init_var : initial σ_j (default 0.01 / in_features).

    Input → output and cost per batch element (d = in, m = out):

    =====================  =============================  ======================  ==============
    input                  ``output_cov="full"``           ``"diag"``              memory (full)
    =====================  =============================  ======================  ==============
    Tensor ``[..., d]``    Tensor (point weights = means)  Tensor                  O(m)
    ``DiagGaussian``       O(d m²)                         O(d m)                  O(m²)
    ``BlockGaussian``      O(C L² m + d m²)  (d = C L)     O(C L² m)               O(m²)
    ``Gaussian``           O(d² m + d m²)                  O(d² m)                 O(m²)
    ``LowRankGaussian``    O(d m r + d m²)  (rank r)       O(d m r)                O(m²)
    =====================  =============================  ======================  ==============

    A plain tensor input gives the deterministic-mean forward ``F.linear(x, μ_W, β)`` (Det-Nav and
    ablations); lift it with :meth:`Gaussian.deterministic` to get the moments of a point input.
    """

    def __init__(self, in_features: int, out_features: int, prior_var: float = 1.0, bias: bool = True,
                 output_cov: str = "full", *, init_var: float | None = None, dtype: torch.dtype | None = None,
                 device=None):
        for name, v in (("in_features", in_features), ("out_features", out_features)):
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ValueError(f"{name} must be a positive int, got {v!r}")
        if output_cov not in OUTPUT_COVS:
            raise ValueError(f"output_cov must be one of {OUTPUT_COVS}, got {output_cov!r}")
        super().__init__(out_features, (in_features,), prior_var=prior_var, bias=bias, init_var=init_var,
                         dtype=dtype, device=device)
        self.in_features = in_features
        self.out_features = out_features
        self.output_cov = output_cov

    def extra_repr(self) -> str:
        return (f"in_features={self.in_features}, out_features={self.out_features}, bias={self.has_bias}, "
                f"prior_var={self.prior_var:g}, output_cov={self.output_cov!r}")

    # ------------------------------------------------------------------ moments
    def forward(self, x):
        """Tensor ``[..., d]`` → Tensor ``[..., m]`` (mean weights); moment types → moments (Eq. 6–7)."""
        if isinstance(x, torch.Tensor):
            self._check_features(x.shape[-1] if x.ndim else None)
            self._check_dtype(x.dtype)
            return F.linear(x, self.weight_mean, self.bias_mean)
        if hasattr(x, "mean") and isinstance(x.mean, torch.Tensor):
            self._check_dtype(x.mean.dtype)
        if isinstance(x, BlockGaussian):
            return self._forward_block(x)
        if isinstance(x, DiagGaussian):
            return self._forward_diag(x)
        if isinstance(x, Gaussian):
            return self._forward_full(x)
        if isinstance(x, LowRankGaussian):
            return self._forward_lowrank(x)
        raise TypeError(f"VariationalLinear expects a Tensor or a Gaussian moment type, got {type(x).__name__}")

    def _check_features(self, d):
        if d != self.in_features:
            raise ValueError(f"VariationalLinear expects {self.in_features} input features in the last dim, got {d}")

    def _noise_scale(self, second_moment_sum: torch.Tensor) -> torch.Tensor:
        """σ_j (E‖x‖² + 1): the weight-noise variance of output j, ``[..., m]``."""
        s = second_moment_sum + (1.0 if self.has_bias else 0.0)
        return s.unsqueeze(-1) * self.weight_moments()[1]

    def _assemble(self, mean, mixed, noise):
        """mixed: ``[..., m, m]`` (full) or ``[..., m]`` (diag) part from the input covariance."""
        if self.output_cov == "full":
            cov = torch.add(mixed, mixed.transpose(-1, -2)).mul_(0.5)  # symmetric to the last bit
            cov.diagonal(dim1=-2, dim2=-1).add_(noise)
            return Gaussian._trusted(mean, cov)
        return DiagGaussian._trusted(mean, mixed + noise)

    def _diag_input_map(self):
        """``(M [P, 2d], c [P], full_index [m m] or None)``: a diagonal input's output moments as one
        affine map of its features ``[v, μ²]`` (Eq. 7 with ``Σ_x = diag(v)``)::

            Cov(z_j, z_j') = Σ_i v_i (μ_ji μ_j'i + δ_jj' σ_j)  +  δ_jj' σ_j (Σ_i μ_i² + 1)

        so ``F.linear([v, μ²], M, c)`` holds them all in one matrix product (M is stored as a
        ``Linear`` weight, one row per pair: MKL's product is 1.6× faster that way round than
        ``[v, μ²] @ Mᵀ`` at batch 32). Its P rows are the pairs ``j ≤ j'`` (``output_cov="full"``;
        ``full_index`` reads the m×m matrix from them, so it is symmetric by construction) or
        ``j = j'`` (``"diag"``). ``c`` is the bias's own variance σ_j
        on the ``(j, j)`` pairs (zero without a bias)."""
        def compute():
            m_w, m = self.weight_mean, self.out_features
            if self.output_cov == "full":
                first, second = torch.triu_indices(m, m, device=m_w.device)
            else:
                first = second = torch.arange(m, device=m_w.device)
            noise = torch.where(first == second, self.weight_var[first], 0.0)[:, None]  # δ_jj' σ_j, [P, 1]
            mixed = m_w[first] * m_w[second]  # μ_ji μ_j'i, [P, d]
            feature_map = torch.cat([mixed + noise, noise.expand_as(mixed)], 1)  # columns for v, then for μ²
            const = noise[:, 0] if self.has_bias else torch.zeros_like(noise[:, 0])
            full_index = None
            if self.output_cov == "full":
                pair = torch.empty(m, m, dtype=torch.long, device=m_w.device)
                pair[first, second] = pair[second, first] = torch.arange(first.numel(), device=m_w.device)
                full_index = pair.flatten()
            return feature_map, const, full_index

        return self.derived("diag-input", compute)

    def _forward_diag(self, x: DiagGaussian):
        self._check_features(x.n)
        mean = F.linear(x.mean, self.weight_mean, self.bias_mean)
        feature_map, const, full_index = self._diag_input_map()
        features = torch.cat([x.var, x.mean.square()], -1)  # [..., 2d]
        pairs = F.linear(features, feature_map, const)  # [..., P]
        if full_index is None:
            return DiagGaussian._trusted(mean, pairs)
        m = self.out_features
        return Gaussian._trusted(mean, pairs.index_select(-1, full_index).unflatten(-1, (m, m)))

    def _forward_full(self, x: Gaussian):
        self._check_features(x.n)
        m_w = self.weight_mean
        mean = F.linear(x.mean, m_w, self.bias_mean)
        noise = self._noise_scale(x.var.sum(-1) + x.mean.pow(2).sum(-1))
        a = m_w @ x.cov  # [..., m, d]
        mixed = a @ m_w.T if self.output_cov == "full" else (a * m_w).sum(-1)
        return self._assemble(mean, mixed, noise)

    def _forward_block(self, x: BlockGaussian):
        c, length = x.mean.shape[-2:]
        self._check_features(c * length)
        m_w = self.weight_mean
        mean = F.linear(x.mean.flatten(-2), m_w, self.bias_mean)
        noise = self._noise_scale(x.var.sum((-1, -2)) + x.mean.pow(2).sum((-1, -2)))
        m_r = m_w.view(self.out_features, c, length)
        a = torch.einsum("mcl,...clk->...mck", m_r, x.cov)
        if self.output_cov == "full":
            mixed = torch.einsum("...mck,nck->...mn", a, m_r)
        else:
            mixed = (a * m_r).sum((-1, -2))
        return self._assemble(mean, mixed, noise)

    def _forward_lowrank(self, x: LowRankGaussian):
        """``cov = Uᵀ U + diag(d)``: ``μ_jᵀ Σ μ_j' = (U μ_j)ᵀ (U μ_j') + Σ_i μ_ji d_i μ_j'i`` (exact)."""
        if x.event_ndim != 1:
            raise ValueError("VariationalLinear needs flat features: put a Flatten before it")
        self._check_features(x.n)
        m_w = self.weight_mean
        mean = F.linear(x.mean, m_w, self.bias_mean)
        noise = self._noise_scale(x.var.sum(-1) + x.mean.pow(2).sum(-1))
        a = x.factor @ m_w.T  # [..., r, m]
        if self.output_cov == "full":
            mixed = a.transpose(-1, -2) @ a + (m_w * x.diag.unsqueeze(-2)) @ m_w.T
        else:
            mixed = a.square().sum(-2) + x.diag @ m_w.pow(2).T
        return self._assemble(mean, mixed, noise)

    # ------------------------------------------------------------------ sampling
    def sampled(self, x: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """Run ``S`` weight sets drawn from q on ``x [S, ..., d]`` (one set per leading index)."""
        self._check_features(x.shape[-1])
        s = x.shape[0]
        w, b = self.sample_weights(s, generator)
        flat = x.reshape(s, -1, self.in_features)
        y = flat @ w.transpose(1, 2)
        if b is not None:
            y = y + b.unsqueeze(1)
        return y.reshape(*x.shape[:-1], self.out_features)
