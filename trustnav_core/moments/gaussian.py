"""Gaussian moment types carried through a moment-propagating network.

Three structures, from richest to cheapest (book chapter 1, {ref}`ch1-types`):

===================  ==============================================  ==========================
type                 tensors                                         memory per batch element
===================  ==============================================  ==========================
``Gaussian``         ``mean [..., n]``, ``cov [..., n, n]``           O(n²)   full covariance
``BlockGaussian``    ``mean [..., C, L]``, ``cov [..., C, L, L]``     O(C L²) per-channel blocks
``LowRankGaussian``  ``mean``, ``diag [..., *E]``, ``factor [..., r, *E]``  O(n r) low rank + diagonal
``DiagGaussian``     ``mean [...]``, ``var [...]`` (same shape)       O(n)    variances only
===================  ==============================================  ==========================

``Gaussian`` is the public form (book chapter 1) that dense layers, activations and the likelihood
accept and return. ``BlockGaussian`` keeps the spatial correlations inside each channel of a 1D
feature map and drops those between channels; ``DiagGaussian`` keeps variances only (what the
authors' code did in its conv layers). ``LowRankGaussian`` keeps ``r`` global directions of
covariance (across channels and positions) plus the exact variances (book chapter 10,
"Structured covariance"). A feature map ``[C, L]`` flattened into a vector uses the
channel-major order of ``torch.flatten`` (index ``c * L + t``).

Every type has one conversion method, ``convert(structure, channels=None, rank=None)``, that
reads it as a feature map ``[C, L]`` and returns it in the structure a conv layer keeps
(``STRUCTURES``: ``"diag"`` → ``DiagGaussian [..., C, L]``, ``"channel"`` → ``BlockGaussian``,
``"full"`` → ``Gaussian [..., C L]``, ``"lowrank"`` → ``LowRankGaussian`` map), dropping what the
target cannot hold (``"lowrank"`` keeps the best ``rank`` directions and the exact variances).
``channels`` is needed to read a flat ``Gaussian`` as a map. ``to_full()`` and ``to_diag()`` are
the feature-vector shortcuts (the likelihood and the dense head work on ``[..., n]``).

A deterministic input is a Gaussian with zero (co)variance: :meth:`Gaussian.deterministic`,
:meth:`DiagGaussian.deterministic`. Batch dimensions broadcast: the constructor expands
``mean`` and ``cov`` to a common batch shape (views, no copies).
"""

from __future__ import annotations

import torch

__all__ = ["Gaussian", "DiagGaussian", "BlockGaussian", "LowRankGaussian", "GaussianLike", "STRUCTURES", "as_moments",
           "is_moments", "portable_sqrt"]

STRUCTURES = ("diag", "channel", "full", "lowrank")  # what convert() returns: variances, blocks, all, low rank


def _check_tensor(name: str, t) -> torch.Tensor:
    if not isinstance(t, torch.Tensor):
        raise TypeError(f"{name} must be a torch.Tensor, got {type(t).__name__}")
    if not t.is_floating_point():
        raise TypeError(f"{name} must be a floating-point tensor (float32 or float64), got {t.dtype}")
    return t


# how far from symmetric and PSD a covariance built by user code may be: round-off of its dtype,
# relative to its largest entry (float32: 1.2e-4, float64: 2.2e-13)
ROUNDOFF = 1000


def _check_values(mean: torch.Tensor, second: torch.Tensor, full: bool) -> None:
    """``ValueError`` for a non-finite mean, or a covariance (``full``) that is not finite,
    symmetric and PSD within :data:`ROUNDOFF` eps of its largest entry (a variance vector: finite and
    >= 0). What a Gaussian built from user code must be; the layers' outputs skip this (``_trusted``)."""
    with torch.no_grad():
        if not torch.isfinite(mean).all():
            raise ValueError("mean must be finite (it holds NaN or inf)")
        name = "cov" if full else "var"
        if not torch.isfinite(second).all():
            raise ValueError(f"{name} must be finite (it holds NaN or inf)")
        scale = float(second.abs().max()) if second.numel() else 0.0
        tol = ROUNDOFF * torch.finfo(second.dtype).eps * scale
        if not full:
            if second.numel() and float(second.min()) < -tol:
                raise ValueError(f"var must be >= 0, got a minimum of {float(second.min()):.3g}")
            return
        asym = float((second - second.transpose(-1, -2)).abs().max()) if second.numel() else 0.0
        if asym > tol:
            raise ValueError(f"cov must be symmetric, got |cov - covᵀ| up to {asym:.3g} (tolerance {tol:.3g})")
        low = float(torch.linalg.eigvalsh(second.double()).min()) if second.numel() else 0.0
        if low < -tol:
            raise ValueError(f"cov must be positive semi-definite, got an eigenvalue of {low:.3g} (tolerance -{tol:.3g})")


def broadcast_shapes(*shapes) -> torch.Size:
    """``torch.broadcast_shapes(*shapes)``, with the common case — all shapes equal — decided
    without it: torch's version costs about 0.14 ms a call (torch 2.13, CPU), a tenth of a whole
    moment forward at batch 1, and every moment type's constructor calls it."""
    first = shapes[0]
    if all(s == first for s in shapes[1:]):
        return torch.Size(first)
    return torch.broadcast_shapes(*shapes)


def _check_structure(structure: str) -> None:
    if structure not in STRUCTURES:
        raise ValueError(f"structure must be one of {STRUCTURES}, got {structure!r}")


def portable_sqrt(x: torch.Tensor) -> torch.Tensor:
    """√x, elementwise, with the same bits on every CPU: ``1 / rsqrt(x)``, from the IEEE square root and
    division instructions (within 1.5 ulp of √x; √0 = 0).

    ``torch.sqrt`` of this torch build runs through MKL's vector maths, whose code uses the CPU's
    *approximate* reciprocal square root; its low bits are the vendor's own, so ``torch.sqrt`` gave
    other bits on an emulated Intel CPU than on an AMD one (about 15 % of float32 elements), even on
    MKL's COMPATIBLE branch (:mod:`trustnav_core.reproducible`; the book's appendix "The same numbers on every CPU").
    """
    return torch.reciprocal(torch.rsqrt(x))


def _sqrt_psd(cov: torch.Tensor) -> torch.Tensor:
    """A factor ``A`` with ``A Aᵀ = cov`` for a PSD (possibly singular) ``cov [..., n, n]``.

    Eigen-decomposition with negative round-off eigenvalues clipped to zero, so singular
    covariances (softmax outputs, deterministic inputs) can be sampled. Computed in float64.
    """
    c64 = 0.5 * (cov + cov.transpose(-1, -2)).to(torch.float64)
    evals, evecs = torch.linalg.eigh(c64)
    return (evecs * portable_sqrt(evals.clamp_min(0.0)).unsqueeze(-2)).to(cov.dtype)


class _MomentsBase:
    """Shared helpers; not public. ``_FIELDS`` names the constructor's arguments in order, and
    ``event_ndim`` the trailing dims of ``mean`` that are one event (the rest are batch dims)."""

    mean: torch.Tensor
    _FIELDS: tuple[str, ...]
    event_ndim = 1

    @property
    def dtype(self) -> torch.dtype:
        return self.mean.dtype

    @property
    def device(self) -> torch.device:
        return self.mean.device

    @property
    def shape(self) -> torch.Size:
        return self.mean.shape

    @property
    def batch_shape(self) -> torch.Size:
        return self.mean.shape[: self.mean.ndim - self.event_ndim]

    def _rebuilt(self, fn) -> "_MomentsBase":
        """The same type, built (and checked) anew from ``fn`` of each of its tensors."""
        return type(self)(*(fn(v) if isinstance(v, torch.Tensor) else v
                            for v in (getattr(self, name) for name in self._FIELDS)))

    def to(self, dtype: torch.dtype):
        return self._rebuilt(lambda t: t.to(dtype))

    def detach(self):
        return self._rebuilt(torch.Tensor.detach)


class _CovBase(_MomentsBase):
    """``Gaussian`` and ``BlockGaussian``: a ``cov`` over the last dim of ``mean``."""

    cov: torch.Tensor

    @property
    def var(self) -> torch.Tensor:
        """Marginal variances, shape of ``mean`` (the diagonal of ``cov``)."""
        return torch.diagonal(self.cov, dim1=-2, dim2=-1)

    def sample(self, n_samples: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """Draw ``[n_samples, *mean.shape]`` samples (works for singular covariances)."""
        a = _sqrt_psd(self.cov)
        eps = torch.randn(n_samples, *self.mean.shape, dtype=self.dtype, device=self.device, generator=generator)
        return self.mean + torch.einsum("...ij,s...j->s...i", a, eps)


class Gaussian(_CovBase):
    """A Gaussian with full covariance: ``mean [..., n]``, ``cov [..., n, n]``.

    Parameters
    ----------
    mean : Tensor ``[..., n]``, finite
    cov : Tensor ``[..., n, n]``, finite, symmetric PSD; batch dims broadcast against ``mean``'s.
    validate : check the values too (default): finite, symmetric and PSD within
        :data:`ROUNDOFF` eps of ``max|cov|`` (an eigendecomposition). The library's own forward
        passes build their outputs with ``validate=False`` (the hot loop).
    """

    __slots__ = ("mean", "cov")
    _FIELDS = ("mean", "cov")

    def __init__(self, mean: torch.Tensor, cov: torch.Tensor, validate: bool = True):
        _check_tensor("mean", mean)
        _check_tensor("cov", cov)
        if mean.ndim < 1:
            raise ValueError(f"mean must have shape [..., n], got a scalar")
        if cov.ndim < 2 or cov.shape[-1] != cov.shape[-2]:
            raise ValueError(f"cov must have shape [..., n, n], got {tuple(cov.shape)}")
        if cov.shape[-1] != mean.shape[-1]:
            raise ValueError(f"mean [..., {mean.shape[-1]}] and cov [..., {cov.shape[-2]}, {cov.shape[-1]}] disagree on n")
        if mean.dtype != cov.dtype:
            raise TypeError(f"mean ({mean.dtype}) and cov ({cov.dtype}) must share a dtype")
        try:
            batch = broadcast_shapes(mean.shape[:-1], cov.shape[:-2])
        except RuntimeError as err:
            raise ValueError(f"batch shapes of mean {tuple(mean.shape[:-1])} and cov {tuple(cov.shape[:-2])} do not broadcast") from err
        if validate:
            _check_values(mean, cov, full=True)
        n = mean.shape[-1]
        self.mean = mean.expand(*batch, n)
        self.cov = cov.expand(*batch, n, n)

    @classmethod
    def _trusted(cls, mean: torch.Tensor, cov: torch.Tensor) -> "Gaussian":
        """Internal: skip validation (layers build outputs whose shapes they guarantee)."""
        g = object.__new__(cls)
        g.mean, g.cov = mean, cov
        return g

    @classmethod
    def deterministic(cls, x: torch.Tensor) -> "Gaussian":
        """A point mass at ``x [..., n]``: zero covariance ``[..., n, n]``."""
        _check_tensor("x", x)
        if x.ndim < 1:
            raise ValueError("x must have shape [..., n]")
        if not torch.isfinite(x).all():
            raise ValueError("x must be finite (it holds NaN or inf)")
        return cls(x, x.new_zeros(*x.shape, x.shape[-1]), validate=False)

    @property
    def n(self) -> int:
        return self.mean.shape[-1]

    def to_full(self) -> "Gaussian":
        return self

    def to_diag(self) -> "DiagGaussian":
        """Drop the off-diagonal covariances."""
        return DiagGaussian(self.mean, self.var)

    def convert(self, structure: str, channels: int | None = None, rank: int | None = None):
        """Read ``n = C L`` as a channel-major map ``[C, L]`` (``C = channels``) in ``structure``
        (module docstring): ``"full"`` is this Gaussian; ``"channel"`` keeps the per-channel blocks;
        ``"diag"`` the variances; ``"lowrank"`` the best ``rank`` directions plus the exact variances."""
        _check_structure(structure)
        if channels is None:
            if structure == "full":
                return self
            raise ValueError(f"convert({structure!r}) of a full Gaussian needs channels= to read it as a map")
        if not isinstance(channels, int) or channels < 1 or self.n % channels:
            raise ValueError(f"a full Gaussian must hold a flattened map of {channels} channels; n = {self.n}")
        if structure == "full":
            return self
        length = self.n // channels
        mean = self.mean.unflatten(-1, (channels, length))
        if structure == "diag":
            return DiagGaussian._trusted(mean, self.var.unflatten(-1, (channels, length)))
        if structure == "lowrank":
            return LowRankGaussian.from_cov(mean, self.cov, channels if rank is None else rank)
        c5 = self.cov.reshape(*self.batch_shape, channels, length, channels, length)
        blocks = torch.diagonal(c5, dim1=-4, dim2=-2).movedim(-1, -3)  # [..., C, L, L]
        return BlockGaussian(mean, blocks)

    def _scale(self, new_mean: torch.Tensor, d: torch.Tensor) -> "Gaussian":
        """Elementwise first-order map: mean → new_mean, cov → diag(d) cov diag(d)."""
        return Gaussian._trusted(new_mean, self.cov * (d.unsqueeze(-1) * d.unsqueeze(-2)))

    def __repr__(self) -> str:
        return f"Gaussian(batch={tuple(self.batch_shape)}, n={self.n}, dtype={self.dtype})"


class DiagGaussian(_MomentsBase):
    """Independent Gaussian entries: ``mean`` and ``var`` of one shape ``[...]``.

    Layers read the last dimension as features (dense layers, softmax) or the last two as
    ``[C, L]`` (conv layers). Memory O(n); the cheapest structure, exact only for independent
    entries.
    """

    __slots__ = ("mean", "var", "is_point")
    _FIELDS = ("mean", "var")

    def __init__(self, mean: torch.Tensor, var: torch.Tensor, validate: bool = True):
        """``mean`` and ``var`` broadcast to one shape ``[..., n]`` (or a map ``[..., C, L]``);
        ``validate``: also check that both are finite and ``var >= 0`` (see :class:`Gaussian`)."""
        _check_tensor("mean", mean)
        _check_tensor("var", var)
        if mean.dtype != var.dtype:
            raise TypeError(f"mean ({mean.dtype}) and var ({var.dtype}) must share a dtype")
        try:
            shape = broadcast_shapes(mean.shape, var.shape)
        except RuntimeError as err:
            raise ValueError(f"mean {tuple(mean.shape)} and var {tuple(var.shape)} do not broadcast") from err
        if len(shape) < 1:
            raise ValueError("DiagGaussian needs at least one dimension")
        if validate:
            _check_values(mean, var, full=False)
        self.mean = mean.expand(shape)
        self.var = var.expand(shape)
        self.is_point = False  # True only when built by deterministic(): var is known to be 0

    @classmethod
    def _trusted(cls, mean: torch.Tensor, var: torch.Tensor) -> "DiagGaussian":
        """Internal: skip validation (layers build outputs whose shapes they guarantee)."""
        g = object.__new__(cls)
        g.mean, g.var, g.is_point = mean, var, False
        return g

    @classmethod
    def deterministic(cls, x: torch.Tensor) -> "DiagGaussian":
        """A point mass at ``x``: zero variance, same shape (layers may skip work for it)."""
        g = cls._trusted(_check_tensor("x", x), torch.zeros_like(x))  # a zeros_like needs no shape checks
        g.is_point = True
        return g

    @property
    def n(self) -> int:
        return self.mean.shape[-1]

    def to_full(self) -> "Gaussian":
        """Full Gaussian over the last dimension (``[..., n, n]`` diagonal covariance)."""
        return Gaussian(self.mean, torch.diag_embed(self.var))

    def to_diag(self) -> "DiagGaussian":
        return self

    def convert(self, structure: str, channels: int | None = None, rank: int | None = None):
        """Read the last two dims as a map ``[C, L]`` in ``structure`` (module docstring); exact
        for every structure (independent entries fit all of them). ``rank`` is unused."""
        _check_structure(structure)
        if structure == "diag":
            return self
        if self.mean.ndim < 2 or (channels is not None and self.mean.shape[-2] != channels):
            raise ValueError(f"convert({structure!r}) needs a map [..., {channels or 'C'}, L], got {tuple(self.shape)}")
        if structure == "channel":
            return BlockGaussian(self.mean, torch.diag_embed(self.var))
        if structure == "full":
            return Gaussian(self.mean.flatten(-2), torch.diag_embed(self.var.flatten(-2)))
        batch = self.mean.shape[:-2]
        return LowRankGaussian._trusted(self.mean, self.mean.new_zeros(*batch, 0, *self.mean.shape[-2:]), self.var, 2)

    def sample(self, n_samples: int, generator: torch.Generator | None = None) -> torch.Tensor:
        eps = torch.randn(n_samples, *self.mean.shape, dtype=self.dtype, device=self.device, generator=generator)
        return self.mean + portable_sqrt(self.var.clamp_min(0.0)) * eps

    def __repr__(self) -> str:
        return f"DiagGaussian(shape={tuple(self.shape)}, dtype={self.dtype})"


class BlockGaussian(_CovBase):
    """A 1D feature map with per-channel spatial covariance blocks.

    ``mean [..., C, L]``, ``cov [..., C, L, L]``: positions within a channel are correlated,
    different channels are treated as uncorrelated. Memory O(C L²).
    """

    __slots__ = ("mean", "cov")
    _FIELDS = ("mean", "cov")
    event_ndim = 2

    def __init__(self, mean: torch.Tensor, cov: torch.Tensor):
        _check_tensor("mean", mean)
        _check_tensor("cov", cov)
        if mean.ndim < 2:
            raise ValueError(f"mean must have shape [..., C, L], got {tuple(mean.shape)}")
        if cov.ndim < 3 or cov.shape[-1] != cov.shape[-2] or cov.shape[-3:-1] != mean.shape[-2:]:
            raise ValueError(f"cov must have shape [..., C, L, L] matching mean {tuple(mean.shape)}, got {tuple(cov.shape)}")
        if mean.dtype != cov.dtype:
            raise TypeError(f"mean ({mean.dtype}) and cov ({cov.dtype}) must share a dtype")
        try:
            batch = broadcast_shapes(mean.shape[:-2], cov.shape[:-3])
        except RuntimeError as err:
            raise ValueError("batch shapes of mean and cov do not broadcast") from err
        c, length = mean.shape[-2:]
        self.mean = mean.expand(*batch, c, length)
        self.cov = cov.expand(*batch, c, length, length)

    @classmethod
    def deterministic(cls, x: torch.Tensor) -> "BlockGaussian":
        _check_tensor("x", x)
        return cls(x, x.new_zeros(*x.shape, x.shape[-1]))

    def to_full(self) -> "Gaussian":
        """Flatten channel-major to ``[..., C L]`` with a block-diagonal ``[..., C L, C L]`` cov."""
        c, length = self.mean.shape[-2:]
        eye = torch.eye(c, dtype=self.dtype, device=self.device)
        full = torch.einsum("...cij,cd->...cidj", self.cov, eye).reshape(*self.batch_shape, c * length, c * length)
        return Gaussian(self.mean.reshape(*self.batch_shape, c * length), full)

    def to_diag(self) -> "DiagGaussian":
        return DiagGaussian(self.mean, self.var)

    def convert(self, structure: str, channels: int | None = None, rank: int | None = None):
        """This map in ``structure`` (module docstring); ``"lowrank"`` keeps the best ``rank``
        (default ``C``) directions of the block-diagonal covariance plus the exact variances."""
        _check_structure(structure)
        if channels is not None and self.mean.shape[-2] != channels:
            raise ValueError(f"expected a map [..., {channels}, L], got {tuple(self.shape)}")
        if structure == "channel":
            return self
        if structure == "diag":
            return self.to_diag()
        full = self.to_full()
        if structure == "full":
            return full
        return LowRankGaussian.from_cov(self.mean, full.cov, self.mean.shape[-2] if rank is None else rank)

    def _scale(self, new_mean: torch.Tensor, d: torch.Tensor) -> "BlockGaussian":
        return BlockGaussian(new_mean, self.cov * d.unsqueeze(-1) * d.unsqueeze(-2))

    def __repr__(self) -> str:
        return f"BlockGaussian(shape={tuple(self.shape)}, dtype={self.dtype})"


class LowRankGaussian(_MomentsBase):
    """Low rank plus diagonal: ``cov = Σ_m u_m u_mᵀ + diag(d)`` over the flattened event.

    Tensors: ``mean [..., *E]``, ``factor [..., r, *E]`` (column ``u_m = factor[..., m, ...]``),
    ``diag [..., *E]`` (``d ≥ 0``). The event ``E`` is a map ``(C, L)`` (``event_ndim=2``, the conv
    trunk) or a feature vector ``(n,)`` (``event_ndim=1``, after :class:`Flatten`); the flattened
    order is channel-major as everywhere else. ``r = 0`` is allowed (then it is a diagonal
    Gaussian). Marginal variances are ``Σ_m u_m² + d``; layers keep them exact and spend the
    rank on the largest covariance directions (:mod:`trustnav_core.moments.conv`, ``cov="lowrank"``).
    Memory O(n (r + 2)) per batch element.
    """

    __slots__ = ("mean", "factor", "diag", "event_ndim")
    _FIELDS = __slots__

    def __init__(self, mean: torch.Tensor, factor: torch.Tensor, diag: torch.Tensor, event_ndim: int = 2):
        for name, t in (("mean", mean), ("factor", factor), ("diag", diag)):
            _check_tensor(name, t)
        if event_ndim not in (1, 2):
            raise ValueError(f"event_ndim must be 1 (features [..., n]) or 2 (a map [..., C, L]), got {event_ndim!r}")
        if mean.ndim < event_ndim:
            raise ValueError(f"mean must have at least {event_ndim} dims, got {tuple(mean.shape)}")
        if not (mean.dtype == factor.dtype == diag.dtype):
            raise TypeError(f"mean ({mean.dtype}), factor ({factor.dtype}) and diag ({diag.dtype}) must share a dtype")
        event = mean.shape[mean.ndim - event_ndim:]
        if factor.ndim < event_ndim + 1 or factor.shape[factor.ndim - event_ndim:] != event:
            raise ValueError(f"factor must have shape [..., r, *{tuple(event)}], got {tuple(factor.shape)}")
        rank = factor.shape[factor.ndim - event_ndim - 1]
        try:
            batch = broadcast_shapes(mean.shape[: mean.ndim - event_ndim],
                                     factor.shape[: factor.ndim - event_ndim - 1],
                                     diag.shape[: max(diag.ndim - event_ndim, 0)])
        except RuntimeError as err:
            raise ValueError("batch shapes of mean, factor and diag do not broadcast") from err
        self.mean = mean.expand(*batch, *event)
        self.factor = factor.expand(*batch, rank, *event)
        self.diag = diag.expand(*batch, *event)
        self.event_ndim = event_ndim

    @classmethod
    def _trusted(cls, mean, factor, diag, event_ndim: int = 2) -> "LowRankGaussian":
        """Internal: skip validation (layers build outputs whose shapes they guarantee)."""
        g = object.__new__(cls)
        g.mean, g.factor, g.diag, g.event_ndim = mean, factor, diag, event_ndim
        return g

    @classmethod
    def deterministic(cls, x: torch.Tensor, event_ndim: int = 2) -> "LowRankGaussian":
        """A point mass at ``x``: rank 0, zero diagonal."""
        _check_tensor("x", x)
        batch = x.shape[: x.ndim - event_ndim]
        return cls(x, x.new_zeros(*batch, 0, *x.shape[x.ndim - event_ndim:]), torch.zeros_like(x), event_ndim)

    @classmethod
    def from_cov(cls, mean: torch.Tensor, cov: torch.Tensor, rank: int, event_ndim: int = 2) -> "LowRankGaussian":
        """Best rank-``rank`` part of ``cov [..., n, n]`` (top eigenvectors) plus the exact diagonal
        remainder; ``mean [..., *E]`` with ``prod(E) = n``. O(n³) (an eigendecomposition).

        Gradients flow through ``cov`` with the eigenvectors held fixed (``u = Σ v / √λ``)."""
        if not isinstance(rank, int) or isinstance(rank, bool) or rank < 0:
            raise ValueError(f"rank must be a non-negative int, got {rank!r}")
        event = mean.shape[mean.ndim - event_ndim:]
        n = cov.shape[-1]
        batch = cov.shape[:-2]
        k = min(rank, n)
        with torch.no_grad():
            evals, evecs = torch.linalg.eigh(0.5 * (cov + cov.transpose(-1, -2)))
            v = evecs[..., n - k:]  # largest k
            keep = evals[..., n - k:] > 0
        sv = cov @ v  # Σ v = λ v, differentiable in Σ
        lam = (v * sv).sum(-2).clamp_min(0.0)
        keep = keep & (lam > 0)
        scale = torch.where(keep, torch.where(keep, lam, torch.ones_like(lam)).rsqrt(), torch.zeros_like(lam))
        u = (sv * scale.unsqueeze(-2)).transpose(-1, -2)  # [..., k, n]
        d = (torch.diagonal(cov, dim1=-2, dim2=-1) - u.square().sum(-2)).clamp_min(0.0)
        return cls(mean, u.reshape(*batch, k, *event), d.reshape(*batch, *event), event_ndim)

    @property
    def rank(self) -> int:
        return self.factor.shape[self.factor.ndim - self.event_ndim - 1]

    @property
    def event_shape(self) -> torch.Size:
        return self.mean.shape[self.mean.ndim - self.event_ndim:]

    @property
    def n(self) -> int:
        return int(torch.Size(self.event_shape).numel())

    @property
    def var(self) -> torch.Tensor:
        """Marginal variances ``Σ_m u_m² + d``, shape of ``mean``."""
        return self.factor.square().sum(self.factor.ndim - self.event_ndim - 1) + self.diag

    def _flat_factor(self) -> torch.Tensor:
        return self.factor.reshape(*self.batch_shape, self.rank, self.n)

    def to_full(self) -> "Gaussian":
        """Full Gaussian over the flattened event: ``[..., n]``, ``[..., n, n]``. O(n² r)."""
        u = self._flat_factor()
        cov = torch.einsum("...ri,...rj->...ij", u, u) + torch.diag_embed(self.diag.reshape(*self.batch_shape, self.n))
        return Gaussian(self.mean.reshape(*self.batch_shape, self.n), cov)

    def to_diag(self) -> "DiagGaussian":
        return DiagGaussian(self.mean, self.var)

    def convert(self, structure: str, channels: int | None = None, rank: int | None = None):
        """This map (``event_ndim=2``) in ``structure`` (module docstring): ``"channel"`` keeps the
        blocks ``Σ_m u_mc u_mcᵀ + diag(d_c)`` (drops cross-channel terms). ``rank`` is unused: the
        low-rank conv layer cuts its own output."""
        _check_structure(structure)
        if self.event_ndim != 2 or (channels is not None and self.mean.shape[-2] != channels):
            raise ValueError(f"convert({structure!r}) needs a map [..., {channels or 'C'}, L] (event_ndim=2), "
                             f"got {tuple(self.shape)} with event_ndim={self.event_ndim}")
        if structure == "lowrank":
            return self
        if structure == "diag":
            return self.to_diag()
        if structure == "full":
            return self.to_full()
        blocks = torch.einsum("...rcl,...rck->...clk", self.factor, self.factor) + torch.diag_embed(self.diag)
        return BlockGaussian(self.mean, blocks)

    def flatten(self) -> "LowRankGaussian":
        """The same Gaussian over the flattened event ``[..., n]`` (``event_ndim=1``)."""
        b = self.batch_shape
        return LowRankGaussian._trusted(self.mean.reshape(*b, self.n), self._flat_factor(),
                                        self.diag.reshape(*b, self.n), 1)

    def sample(self, n_samples: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """``[n_samples, ..., *E]``: ``mean + Σ_m ε_m u_m + √d ε``."""
        e_r = torch.randn(n_samples, *self.batch_shape, self.rank, dtype=self.dtype, device=self.device, generator=generator)
        e_d = torch.randn(n_samples, *self.mean.shape, dtype=self.dtype, device=self.device, generator=generator)
        low = torch.einsum("s...r,...ri->s...i", e_r, self._flat_factor()).reshape(n_samples, *self.mean.shape)
        return self.mean + low + portable_sqrt(self.diag.clamp_min(0.0)) * e_d

    def _scale(self, new_mean: torch.Tensor, d: torch.Tensor) -> "LowRankGaussian":
        """Elementwise first-order map: ``u_m → d ⊙ u_m``, ``diag → d² diag`` (exact for this map)."""
        dd = d.unsqueeze(d.ndim - self.event_ndim)
        return LowRankGaussian._trusted(new_mean, self.factor * dd, self.diag * d.square(), self.event_ndim)

    def __repr__(self) -> str:
        return f"LowRankGaussian(shape={tuple(self.shape)}, rank={self.rank}, event_ndim={self.event_ndim}, dtype={self.dtype})"


GaussianLike = (Gaussian, DiagGaussian, BlockGaussian, LowRankGaussian)


def is_moments(x) -> bool:
    """True for any of the Gaussian moment types."""
    return isinstance(x, GaussianLike)


def as_moments(x) -> "Gaussian | DiagGaussian | BlockGaussian | LowRankGaussian":
    """A moment type unchanged, or a plain tensor as a zero-variance :class:`DiagGaussian`.

    Zero variance is exact for every layer (a point mass has no correlations to drop).
    """
    if is_moments(x):
        return x
    if isinstance(x, torch.Tensor):
        return DiagGaussian.deterministic(x)
    raise TypeError(f"expected a Tensor or a Gaussian moment type, got {type(x).__name__}")
