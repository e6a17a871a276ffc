"""Variational 1D convolution: Eq. 7 through an im2col view, with selectable covariance structure.

A conv layer is ``Z = X W`` (Eq. 5–7) where row ``i`` of ``X`` is the input patch under output
position ``i`` (im2col: ``x_i = vec(x[:, s i − p : s i − p + k]) ∈ R^{C_in k}``) and column ``j``
of ``W`` is filter ``j``. Overlapping patches make the rows correlated, so the cross-covariance
blocks ``C_{ii'}`` of the corrected Eq. 7 matter (book chapter 3, "A conv layer is a matmul")::

    Cov(z_ij, z_i'j') = μ_jᵀ C_{ii'} μ_j'  +  δ_jj' σ_j ( tr C_{i'i} + μ_{x_i}ᵀ μ_{x_i'} + 1 )

The first term is the input covariance seen through the mean filters (``K Σ Kᵀ`` with ``K`` the
conv operator); the second, the weight noise, lives entirely inside each output channel ``j``
(filter ``j`` is shared by every position) and couples *all* positions of that channel.

Modes (``cov=``), with time and memory per batch element (``C = max(C_in, C_out)``, ``L`` the
input length, ``L'`` the output length, ``k`` the kernel):

===========  ===================  ===========================  ==========================  ============
``cov``      returns              keeps                         time                        memory
===========  ===================  ===========================  ==========================  ============
``"diag"``   ``DiagGaussian``     variances only                O(C_in C_out k L')          O(C L)
``"channel"`` ``BlockGaussian``   per-channel L'×L' blocks      O(C_in C_out k² L'²)        O(C L²)
``"full"``   ``Gaussian``         every covariance (exact)      O(C_in C_out k L L'(C_in+C_out)) O(C² L²)
``"lowrank"`` ``LowRankGaussian`` r global directions + exact   O(r C_in C_out k L' + C L² r    O(C L r + L²)
                                  variances                     + L'³ + n' R² + R³)
===========  ===================  ===========================  ==========================  ============

Each mode is exact *given the structure of its input* (it treats correlations the input does not
carry as zero) and then drops what its output type cannot hold: ``"diag"`` drops every
covariance (what the authors' code did in its conv trunk), ``"channel"`` drops only
cross-channel ones — and for a deterministic input it is exact, because the weight noise is
block-diagonal by channel. ``"full"`` is for small sizes (checks, chapter 3 comparisons).
A plain tensor input gives the deterministic-mean forward ``F.conv1d(x, μ_W, β)``.

``"lowrank"`` (book chapter 10, "Structured covariance"): the input ``cov = U Uᵀ + diag(d)`` is
propagated as follows, with ``rank`` = r columns kept and ``noise_rank`` = q:

- the factor columns go through the mean filters, ``K U`` (r convolutions) — exact;
- ``K diag(d) Kᵀ`` keeps its diagonal (``conv(d, μ_W²)``) and drops its off-diagonal band;
- the weight noise ``σ_j (G + 1)`` of channel j (module formula above; ``G`` is the L'×L' patch
  Gram) enters through the top-q eigenvectors of ``G + 1``: q columns per output channel;
- the ``R = r + C_out q`` columns are cut back to the best r (eigendecomposition of their R×R
  Gram), and every variance left out goes into ``d``.

So means and marginal variances are exact (given the input moments) at any rank; the output
covariance is exact when ``d = 0``, ``q ≥ rank(G + 1)`` and ``r ≥ r_in + C_out q``. Gradients
treat the eigenvectors of both cuts as fixed (eigenvalues are Rayleigh quotients): exact when no
cut happens, a straight-through estimate otherwise, and never NaN for repeated eigenvalues.
(Here ``n' = C_out L'``.)
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from trustnav_core.moments.base import VariationalLayer
from trustnav_core.moments.gaussian import STRUCTURES, BlockGaussian, DiagGaussian, Gaussian, LowRankGaussian, is_moments

__all__ = ["VariationalConv1d", "CONV_COVS", "conv_output_length", "DEFAULT_NOISE_RANK"]

CONV_COVS = STRUCTURES  # one output structure per mode (moments.gaussian)
DEFAULT_NOISE_RANK = 1  # eigen-directions of the weight noise per output channel (cov="lowrank")


def conv_output_length(length: int, kernel_size: int, stride: int, padding: int) -> int:
    """``floor((L + 2p − k) / s) + 1``."""
    return (length + 2 * padding - kernel_size) // stride + 1


def _flat_batch(t: torch.Tensor, event_dims: int):
    batch = t.shape[: t.ndim - event_dims]
    return t.reshape(-1, *t.shape[t.ndim - event_dims:]), batch


class VariationalConv1d(VariationalLayer):
    """1D conv layer with Gaussian filters, one learnable variance per filter (Eq. 5–7 via im2col).

    Parameters
    ----------
    in_channels, out_channels, kernel_size, stride : as ``torch.nn.Conv1d``.
    padding : int ≥ 0 (zeros) or ``"same"`` (stride 1, odd kernel).
    prior_var : c of the prior N(0, c I) for :meth:`kl`.
    bias : a Gaussian bias sharing σ_j (see :mod:`trustnav_core.moments.base`).
    cov : ``"diag"`` | ``"channel"`` | ``"full"`` | ``"lowrank"`` — output covariance structure
        (module docstring).
    init_var : initial σ_j (default 0.01 / (in_channels · kernel_size)).
    rank, noise_rank : r and q of ``cov="lowrank"`` (module docstring; ignored by other modes);
        ``rank=None`` means ``out_channels``: room for the leading direction of every filter's
        weight noise (on the §4.1 policy that reaches the Monte Carlo noise floor; chapter 10).

    Shapes: ``DiagGaussian``/``BlockGaussian`` maps are ``[..., C, L]``; a full ``Gaussian`` holds
    the channel-major flattened map ``[..., C L]`` (L is inferred as n / in_channels).
    Attributes ``weight_mean [out, in, k]``, ``weight_var [out]``.
    """

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, stride: int = 1,
                 padding: int | str = 0, prior_var: float = 1.0, bias: bool = True, cov: str = "diag", *,
                 init_var: float | None = None, dtype: torch.dtype | None = None, device=None,
                 rank: int | None = None, noise_rank: int = DEFAULT_NOISE_RANK):
        for name, v in (("in_channels", in_channels), ("out_channels", out_channels),
                        ("kernel_size", kernel_size), ("stride", stride), ("noise_rank", noise_rank)):
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ValueError(f"{name} must be a positive int, got {v!r}")
        if padding == "same":
            if stride != 1 or kernel_size % 2 == 0:
                raise ValueError("padding='same' needs stride 1 and an odd kernel_size")
            padding = (kernel_size - 1) // 2
        if not isinstance(padding, int) or isinstance(padding, bool) or padding < 0:
            raise ValueError(f"padding must be a non-negative int or 'same', got {padding!r}")
        if cov not in CONV_COVS:
            raise ValueError(f"cov must be one of {CONV_COVS}, got {cov!r}")
        if rank is None:
            rank = out_channels  # one direction per filter's weight noise (chapter 10 measures why)
        if not isinstance(rank, int) or isinstance(rank, bool) or rank < 0:
            raise ValueError(f"rank must be a non-negative int or None, got {rank!r}")
        super().__init__(out_channels, (in_channels, kernel_size), prior_var=prior_var, bias=bias,
                         init_var=init_var, dtype=dtype, device=device)
        self.in_channels = in_channels
        self.out_channels = out_channels
        self.kernel_size = kernel_size
        self.stride = stride
        self.padding = padding
        self.cov = cov
        self.rank = rank
        self.noise_rank = noise_rank

    def extra_repr(self) -> str:
        low = f", rank={self.rank}, noise_rank={self.noise_rank}" if self.cov == "lowrank" else ""
        return (f"{self.in_channels}, {self.out_channels}, kernel_size={self.kernel_size}, stride={self.stride}, "
                f"padding={self.padding}, bias={self.has_bias}, prior_var={self.prior_var:g}, cov={self.cov!r}{low}")

    def output_length(self, length: int) -> int:
        out = conv_output_length(length, self.kernel_size, self.stride, self.padding)
        if out < 1:
            raise ValueError(f"input length {length} is too short for kernel {self.kernel_size} with padding {self.padding}")
        return out

    # ------------------------------------------------------------------ helpers
    def _conv(self, x: torch.Tensor, weight: torch.Tensor, bias=None) -> torch.Tensor:
        return F.conv1d(x, weight, bias, stride=self.stride, padding=self.padding)

    def _check_map(self, mean: torch.Tensor):
        self._check_dtype(mean.dtype)
        if mean.ndim < 2 or mean.shape[-2] != self.in_channels:
            raise ValueError(f"VariationalConv1d expects a map [..., {self.in_channels}, L], got {tuple(mean.shape)}")
        self.output_length(mean.shape[-1])

    def _noise_second_moment(self, sbar: torch.Tensor) -> torch.Tensor:
        """G_ii' + 1: the patch Gram ``Σ_{c,t} E[x_c(si+t) x_c(si'+t)]`` (+1 for the bias).

        ``sbar [N, L, L]`` is ``Σ_c E[x_c xᵀ_c]``; the patch sum along both axes at once is a 2D
        convolution with the identity kernel ``I_k`` (stride s, padding p).
        """
        eye = torch.eye(self.kernel_size, dtype=sbar.dtype, device=sbar.device)[None, None]
        g = F.conv2d(sbar.unsqueeze(1), eye, stride=self.stride, padding=self.padding).squeeze(1)
        return g + (1.0 if self.has_bias else 0.0)

    # ------------------------------------------------------------------ forward
    def forward(self, x):
        """Tensor ``[..., C_in, L]`` → Tensor (mean weights); moment types → moments per ``cov``."""
        if isinstance(x, torch.Tensor):
            self._check_map(x)
            flat, batch = _flat_batch(x, 2)
            y = self._conv(flat, self.weight_mean, self.bias_mean)
            return y.reshape(*batch, *y.shape[-2:])
        if not is_moments(x):
            raise TypeError(f"VariationalConv1d expects a Tensor or a Gaussian moment type, got {type(x).__name__}")
        self._check_dtype(x.dtype)
        x = x.convert(self.cov, channels=self.in_channels, rank=self.rank)  # what this mode keeps of the input
        if self.cov == "diag":
            return self._forward_diag(x)
        if self.cov == "channel":
            return self._forward_channel(x)
        if self.cov == "lowrank":
            return self._forward_lowrank(x)
        return self._forward_full(x)

    def _forward_diag(self, x: DiagGaussian) -> DiagGaussian:
        """Variances only: ``var_j(i) = Σ μ_j² * v + σ_j (Σ_{c,t} (v + μ²) + 1)``. O(C_in C_out k L')."""
        mu, v = x.mean, x.var
        self._check_map(mu)
        batch = mu.shape[:-2]
        if mu.ndim != 3:
            mu, v = mu.reshape(-1, *mu.shape[-2:]), v.reshape(-1, *v.shape[-2:])
        w_sq, sig, sig_col = self.weight_moments()  # sig_col: σ_j as [C_out, 1]
        mean = self._conv(mu, self.weight_mean, self.bias_mean)
        # Σ μ_j² v, plus the bias's own variance σ_j (as the conv's bias term: no extra pass)
        # + σ_j Σ_{c,t} E[x²] over the patch: channel-summed second moment, windowed
        if x.is_point:  # zero input variance: no input-variance conv, E[x²] = μ²
            second = mu.square().sum(1, keepdim=True)
            var = sig_col if self.has_bias else torch.zeros_like(sig_col)
            var = torch.addcmul(var, sig_col, self._window_mean(second), value=self.kernel_size)
        else:
            var = self._conv(v, w_sq, sig if self.has_bias else None)
            second = torch.addcmul(v, mu, mu).sum(1, keepdim=True)  # [N, 1, L]
            var.addcmul_(sig_col, self._window_mean(second), value=self.kernel_size)  # var is ours: in place
        if len(batch) != 1:
            mean, var = mean.reshape(*batch, *mean.shape[-2:]), var.reshape(*batch, *var.shape[-2:])
        return DiagGaussian._trusted(mean, var)

    def _window_mean(self, x: torch.Tensor) -> torch.Tensor:
        """Mean over each zero-padded conv window of a one-channel ``[N, 1, L]`` signal.

        (A 1-in/1-out ``conv1d`` takes a slow non-oneDNN path on CPU; average pooling does not.)
        """
        k, p = self.kernel_size, self.padding
        if k == 1 and p == 0 and self.stride == 1:  # 1×1 conv: the window is the entry itself
            return x
        if p > k // 2:  # avg_pool1d limits its own padding to k/2
            x, p = F.pad(x, (p, p)), 0
        return F.avg_pool1d(x, k, self.stride, padding=p, count_include_pad=True)

    def _forward_channel(self, x: BlockGaussian) -> BlockGaussian:
        """Per-channel blocks: ``Σ_c K_jc Σ_c K_jcᵀ + σ_j (G + 1)``; ``K Σ Kᵀ`` is a 2D conv with
        the kernel ``μ_jc ⊗ μ_jc``. O(C_in C_out k² L'²) time, O(C L²) memory."""
        self._check_map(x.mean)
        mu, batch = _flat_batch(x.mean, 2)
        cov, _ = _flat_batch(x.cov, 3)
        m_w = self.weight_mean
        mean = self._conv(mu, m_w, self.bias_mean)
        kernel2 = m_w.unsqueeze(-1) * m_w.unsqueeze(-2)  # [C_out, C_in, k, k]
        mixed = F.conv2d(cov, kernel2, stride=self.stride, padding=self.padding)
        sbar = cov.sum(1) + torch.einsum("ncl,nck->nlk", mu, mu)  # Σ_c E[x_c x_cᵀ]
        noise = self._noise_second_moment(sbar)  # [N, L', L']
        out = mixed + self.weight_var[:, None, None] * noise.unsqueeze(1)
        out = 0.5 * (out + out.transpose(-1, -2))
        return BlockGaussian(mean.reshape(*batch, *mean.shape[-2:]), out.reshape(*batch, *out.shape[-3:]))

    def _forward_full(self, x: Gaussian) -> Gaussian:
        """Every covariance: ``K Σ Kᵀ + diag(σ) ⊗ (G + 1)``. O(C_in C_out k L L' (C_in + C_out)) time,
        O((C L)²) memory."""
        c_in = self.in_channels
        length = x.n // c_in
        l_out = self.output_length(length)
        mu, batch = _flat_batch(x.mean, 1)
        cov, _ = _flat_batch(x.cov, 2)
        nb, n_in = mu.shape
        m_w = self.weight_mean
        mean = self._conv(mu.view(nb, c_in, length), m_w, self.bias_mean)  # [N, C_out, L']
        n_out = self.out_channels * l_out
        # K Σ Kᵀ: convolve the columns, then the rows.
        half = self._conv(cov.reshape(nb * n_in, c_in, length), m_w).reshape(nb, n_in, n_out)
        mixed = self._conv(half.transpose(1, 2).reshape(nb * n_out, c_in, length), m_w).reshape(nb, n_out, n_out)
        blocks = torch.diagonal(cov.view(nb, c_in, length, c_in, length), dim1=1, dim2=3).sum(-1)  # Σ_c Σ_cc
        sbar = blocks + torch.einsum("ncl,nck->nlk", mu.view(nb, c_in, length), mu.view(nb, c_in, length))
        noise = self._noise_second_moment(sbar)  # [N, L', L']
        eye = torch.eye(self.out_channels, dtype=mu.dtype, device=mu.device)
        noise_full = torch.einsum("j,jJ,nab->njaJb", self.weight_var, eye, noise).reshape(nb, n_out, n_out)
        out = mixed + noise_full
        out = 0.5 * (out + out.transpose(-1, -2))
        return Gaussian(mean.reshape(*batch, n_out), out.reshape(*batch, n_out, n_out))

    def _forward_lowrank(self, x: LowRankGaussian) -> LowRankGaussian:
        """Low rank plus diagonal (module docstring). Shapes: ``mean, diag [..., C, L]``,
        ``factor [..., r, C, L]`` in; the same with ``C_out, L'`` and ``min(rank, R)`` columns out."""
        self._check_map(x.mean)
        c_in, length = self.in_channels, x.mean.shape[-1]
        mu, batch = _flat_batch(x.mean, 2)  # [N, C, L]
        d, _ = _flat_batch(x.diag, 2)
        r = x.rank
        nb = mu.shape[0]
        u = x.factor.reshape(nb, r, c_in, length)  # [N, r, C, L]
        m_w, sig = self.weight_mean, self.weight_var
        mean = self._conv(mu, m_w, self.bias_mean)  # [N, C', L']
        c_out, l_out = mean.shape[-2:]
        var = self._conv(d, m_w.square())  # exact diagonal of K diag(d) Kᵀ
        if r:
            ku = self._conv(u.reshape(nb * r, c_in, length), m_w).reshape(nb, r, c_out, l_out)  # exact K U
            var = var + ku.square().sum(1)
        else:
            ku = mean.new_zeros(nb, 0, c_out, l_out)
        # weight noise σ_j (G + 1): G from Σ_c E[x_c x_cᵀ] = Σ_c μ_c μ_cᵀ + Σ_{m,c} u_mc u_mcᵀ + diag(Σ_c d_c)
        sbar = torch.einsum("ncl,nck->nlk", mu, mu) + torch.diag_embed(d.sum(1))
        if r:
            sbar = sbar + torch.einsum("nrcl,nrck->nlk", u, u)
        g1 = self._noise_second_moment(sbar)  # [N, L', L'], + 1 for the bias
        var = var + sig[:, None] * torch.diagonal(g1, dim1=-2, dim2=-1).unsqueeze(1)  # exact noise variances
        q = min(self.noise_rank, l_out)
        with torch.no_grad():
            v = torch.linalg.eigh(0.5 * (g1 + g1.transpose(-1, -2)))[1][..., l_out - q:]  # [N, L', q] largest
        lam = torch.einsum("nlq,nlk,nkq->nq", v, g1, v).clamp_min(0.0)  # Rayleigh quotients
        # drop directions with no variance (q > rank(G + 1)); the masked √ keeps gradients finite
        ok = lam > torch.finfo(mean.dtype).eps * l_out * lam.amax(-1, keepdim=True)
        lam_ok = torch.where(ok, lam, torch.ones_like(lam))
        amp = torch.where(ok[:, None, :], torch.sqrt(sig[None, :, None] * lam_ok[:, None, :]), torch.zeros_like(lam_ok)[:, None, :])
        # Gram of the R = r + C' q columns [K U, √(σ_j λ_i) e_j ⊗ v_i] (noise columns live in one channel each)
        proj = torch.einsum("nrjl,nlq->nrjq", ku, v) * amp[:, None]  # ⟨K u_m, noise column (j, i)⟩
        n_noise = c_out * q
        gram = torch.cat([torch.cat([torch.einsum("nrjl,nsjl->nrs", ku, ku), proj.reshape(nb, r, n_noise)], 2),
                          torch.cat([proj.reshape(nb, r, n_noise).transpose(1, 2),
                                     torch.diag_embed(amp.square().reshape(nb, n_noise))], 2)], 1)
        big_r = r + n_noise
        k = min(self.rank, big_r)
        with torch.no_grad():
            basis = torch.linalg.eigh(0.5 * (gram + gram.transpose(1, 2)))[1][..., big_r - k:]  # [N, R, k]
        b_ku, b_noise = basis[:, :r], basis[:, r:].reshape(nb, c_out, q, k)
        factor = torch.einsum("nrjl,nrk->nkjl", ku, b_ku) + torch.einsum("njq,njqk,nlq->nkjl", amp, b_noise, v)
        diag = (var - factor.square().sum(1)).clamp_min(0.0)  # every variance left out of the factor
        return LowRankGaussian._trusted(mean.reshape(*batch, c_out, l_out), factor.reshape(*batch, k, c_out, l_out),
                                        diag.reshape(*batch, c_out, l_out), 2)

    # ------------------------------------------------------------------ sampling
    def sampled(self, x: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """Run ``S`` filter sets drawn from q on ``x [S, ..., C_in, L]``, one set per leading index.

        The fastest CPU form depends on the case: a shared input (expanded over S, e.g. a
        deterministic state) is one conv with S·C_out filters; ``k = 1`` is a batched matmul;
        otherwise a grouped conv with S groups.
        """
        self._check_map(x)
        s = x.shape[0]
        w, b = self.sample_weights(s, generator)  # [S, C_out, C_in, k], [S, C_out]
        c_in, c_out, k = self.in_channels, self.out_channels, self.kernel_size
        batch, length = x.shape[1:-2], x.shape[-1]
        if x.stride(0) == 0:  # the same input for every weight set
            x0 = x[0].reshape(-1, c_in, length)
            y = self._conv(x0, w.reshape(s * c_out, c_in, k))  # [N, S C_out, L']
            y = y.unflatten(1, (s, c_out)).movedim(1, 0)  # [S, N, C_out, L']
        elif k == 1 and self.padding == 0:
            xs = x.reshape(s, -1, c_in, length)[..., :: self.stride]  # [S, N, C_in, L']
            n, l_out = xs.shape[1], xs.shape[-1]
            y = w[..., 0] @ xs.transpose(1, 2).reshape(s, c_in, n * l_out)  # one GEMM per weight set
            y = y.reshape(s, c_out, n, l_out).transpose(1, 2)  # [S, N, C_out, L']
        else:
            n = x[0].numel() // (c_in * length)
            xg = x.reshape(s, n, c_in, length).transpose(0, 1).reshape(n, s * c_in, length)
            y = F.conv1d(xg, w.reshape(s * c_out, c_in, k), None, self.stride, self.padding, 1, s)
            y = y.reshape(n, s, c_out, -1).transpose(0, 1)  # [S, N, C_out, L']
        if b is not None:
            y = y + b[:, None, :, None]
        return y.reshape(s, *batch, c_out, y.shape[-1])
