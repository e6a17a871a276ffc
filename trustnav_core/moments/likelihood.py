"""Gaussian log-likelihood of a target under propagated moments (Eq. 3 and Eq. 16).

``gaussian_log_likelihood(a, g)`` returns, batch-wise, ``log N(a; μ, Σ)`` with the full
normalising constant::

    log N(a; μ, Σ) = −½ ( k log 2π + log|Σ| + (a − μ)ᵀ Σ⁻¹ (a − μ) )

(the printed Eq. 3 drops the constant ``k log 2π``, which does not change gradients). Book
chapter 4 explains what this quantity is a stand-in for: with propagated moments it is *not* a
lower bound of the ELBO likelihood term (errata appendix).

**Singular covariances.** The first-order softmax covariance ``Σ = J Σ_z Jᵀ`` satisfies ``Σ 1 = 0``
(rank ≤ K − 1: the probabilities sum to one), so ``log N`` in R^K does not exist. When the target
and the mean both lie on the probability plane ``{a : Σ_k a_k = 1}`` and ``Σ 1 ≈ 0``, the
Gaussian lives on that plane, and we evaluate its density *on the plane*: with ``U ∈ R^{K×(K−1)}``
an orthonormal basis of the sum-zero subspace (:func:`simplex_basis`, Helmert),

    log N_{K−1}( Uᵀ(a − μ); 0, Uᵀ Σ U + ε I ),    k = K − 1,

the density with respect to (K−1)-dimensional Lebesgue measure on the plane; it does not depend
on which orthonormal basis is used. Otherwise the density is evaluated in R^K on ``Σ + ε I``.
``ε`` (``jitter``, default :data:`DEFAULT_JITTER`, in target units²) makes near-singular
covariances safe; if a Cholesky factorisation still fails (round-off), ``ε`` is multiplied by
10, up to :data:`MAX_JITTER_TRIES` = 3 times, per batch element; a covariance that needs more
than 1000 ε is refused as not positive semi-definite. The result and its gradient are finite for
singular and near-singular covariances (tests/test_moments_eq16.py).
"""

from __future__ import annotations

import math

import torch

from trustnav_core.moments.gaussian import DiagGaussian, Gaussian, broadcast_shapes

__all__ = ["gaussian_log_likelihood", "simplex_basis", "DEFAULT_JITTER", "SUBSPACES"]

DEFAULT_JITTER = 1e-6  # added to the covariance diagonal before factorising [target units²]
MAX_JITTER_TRIES = 3  # each failed Cholesky multiplies the jitter by 10 (so ε ≤ 1000 · jitter)
SUBSPACES = ("auto", "simplex", "full")


def simplex_basis(k: int, dtype=torch.float64, device=None) -> torch.Tensor:
    """``U [k, k−1]``: orthonormal columns orthogonal to ``1`` (Helmert contrasts)."""
    if not isinstance(k, int) or k < 2:
        raise ValueError(f"need k >= 2 categories, got {k!r}")
    u = torch.zeros(k, k - 1, dtype=dtype, device=device)
    for j in range(1, k):
        u[:j, j - 1] = 1.0
        u[j, j - 1] = -float(j)
        u[:, j - 1] /= math.sqrt(j * (j + 1))
    return u


def _on_simplex_plane(target, mean, cov) -> bool:
    """All rows of target and mean sum to 1 and Σ 1 ≈ 0 (relative to tr Σ), to √eps."""
    tol = math.sqrt(torch.finfo(mean.dtype).eps)
    if (target.sum(-1) - 1).abs().max() > tol or (mean.sum(-1) - 1).abs().max() > tol:
        return False
    null = (cov.sum(-1)).abs().amax(-1)
    scale = torch.diagonal(cov, dim1=-2, dim2=-1).sum(-1).abs()
    return bool((null <= tol * scale).all())


def _cholesky_with_jitter(s: torch.Tensor, jitter: float, precision: torch.dtype | None = None) -> torch.Tensor:
    """Cholesky factor of ``s + j I``, ``j`` grown from ``jitter`` where the factorisation fails;
    ``precision``: the dtype whose round-off sets the smallest nonzero jitter (default ``s``'s)."""
    eye = torch.eye(s.shape[-1], dtype=s.dtype, device=s.device)
    j = torch.full(s.shape[:-2], float(jitter), dtype=s.dtype, device=s.device)
    # floor for a zero jitter: round-off level of the matrix's own diagonal
    floor = torch.finfo(precision or s.dtype).eps * torch.diagonal(s, dim1=-2, dim2=-1).abs().mean(-1).detach()
    for attempt in range(MAX_JITTER_TRIES + 1):
        chol, info = torch.linalg.cholesky_ex(s + j[..., None, None] * eye)
        bad = info > 0
        if not bool(bad.any()):
            return chol
        if attempt < MAX_JITTER_TRIES:
            j = torch.where(bad, torch.maximum(10.0 * j, floor), j)
    raise ValueError(f"covariance is not positive semi-definite (Cholesky fails even with jitter {j.max().item():.3g})")


def gaussian_log_likelihood(target: torch.Tensor, g, *, subspace: str = "auto",
                            jitter: float = DEFAULT_JITTER) -> torch.Tensor:
    """``log N(target; g.mean, g.cov)`` batch-wise [nats] (Eq. 3 / Eq. 16, constant included).

    Parameters
    ----------
    target : ``[..., K]``, broadcast against ``g``'s batch.
    g : :class:`Gaussian` ``[..., K]`` (a :class:`DiagGaussian` is read as diagonal).
    subspace : ``"auto"`` (plane density when target and mean sum to one and ``Σ 1 ≈ 0``, the
        softmax case; full otherwise), ``"simplex"`` (force the plane density; k = K − 1) or
        ``"full"`` (density in R^K; k = K).
    jitter : ε ≥ 0 added to the diagonal of the covariance that is factorised [target units²].

    Returns ``[...]`` (the broadcast batch shape).
    """
    if isinstance(g, DiagGaussian):
        g = g.to_full()
    if not isinstance(g, Gaussian):
        raise TypeError(f"g must be a Gaussian or DiagGaussian, got {type(g).__name__}")
    if not isinstance(target, torch.Tensor) or not target.is_floating_point():
        raise TypeError("target must be a floating-point torch.Tensor")
    if target.shape[-1:] != g.mean.shape[-1:]:
        raise ValueError(f"target [..., {target.shape[-1] if target.ndim else '?'}] and g [..., {g.n}] disagree on K")
    if subspace not in SUBSPACES:
        raise ValueError(f"subspace must be one of {SUBSPACES}, got {subspace!r}")
    if not (isinstance(jitter, (int, float)) and jitter >= 0):
        raise ValueError(f"jitter must be a non-negative number, got {jitter!r}")
    target = target.to(g.dtype)
    diff = target - g.mean
    cov = 0.5 * (g.cov + g.cov.transpose(-1, -2))
    use_plane = subspace == "simplex" or (subspace == "auto" and g.n >= 2 and _on_simplex_plane(target, g.mean, cov))
    if use_plane:
        u = simplex_basis(g.n, dtype=g.dtype, device=g.device)
        diff = diff @ u
        cov = u.T @ cov @ u
    k = diff.shape[-1]
    batch = broadcast_shapes(diff.shape[:-1], cov.shape[:-2])
    diff = diff.expand(*batch, k)
    # the factorisation in float64: LAPACK's float32 Cholesky (MKL) rounds its square roots the CPU
    # vendor's way, its float64 one gave the same bits on every CPU tried (book chapter 7b)
    chol = _cholesky_with_jitter(cov.expand(*batch, k, k).to(torch.float64), jitter, precision=g.dtype)
    white = torch.linalg.solve_triangular(chol, diff.expand(*batch, k).to(torch.float64).unsqueeze(-1), upper=False).squeeze(-1)
    logdet = 2.0 * torch.log(torch.diagonal(chol, dim1=-2, dim2=-1)).sum(-1)
    return (-0.5 * (k * math.log(2.0 * math.pi) + logdet + white.pow(2).sum(-1))).to(g.dtype)
