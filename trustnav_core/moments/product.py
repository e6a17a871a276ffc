"""Moments of the product Z = X W of a random matrix and independent random weights (Eq. 5–7).

Book chapter 1 (``book/01_gaussian_products.md``) derives the result; this module is the
reference implementation in the paper's own vectorisation order (Fig. 1): ``z = vec(Z)`` stacks
the *rows* of ``Z``, so entry ``(i, j)`` sits at position ``p = i m + j`` (0-based).

Set-up. ``X ∈ R^{n×d}`` has random rows ``x_i`` with means ``μ_{x_i}`` (the rows of ``M^(x)``,
Eq. 5) and cross-covariance blocks ``C_{ii'} = Cov(x_i, x_{i'}) ∈ R^{d×d}`` (``C_ii = Σ_{x_i}``).
``W ∈ R^{d×m}`` has independent columns ``w_j ~ N(μ_{w_j}, σ_j I)``, independent of ``X``.
Then (derived in chapter 1, checked by Monte Carlo in :mod:`trustnav_core.checks.moments`)::

    E[z_ij]                 = μ_{x_i}ᵀ μ_{w_j}                                             (Eq. 6)
    Cov(z_ij, z_i'j')       = μ_{w_j}ᵀ C_{ii'} μ_{w_j'}
                              + δ_{jj'} σ_j ( tr C_{i'i} + μ_{x_i}ᵀ μ_{x_i'} )              (Eq. 7, corrected)

The printed Eq. 7 (kept in :mod:`trustnav_core.moments.printed` for the errata) is right on the
diagonal but keeps the weight-variance terms for ``j ≠ j'`` and uses ``Σ_{x_i}`` where the
cross-covariance ``C_{ii'}`` belongs.
"""

from __future__ import annotations

import torch

__all__ = ["product_moments", "product_cov_blocks"]


def _check_inputs(mean_x, cov_x, mean_w, var_w):
    for name, t in (("mean_x", mean_x), ("cov_x", cov_x), ("mean_w", mean_w), ("var_w", var_w)):
        if not isinstance(t, torch.Tensor) or not t.is_floating_point():
            raise TypeError(f"{name} must be a floating-point torch.Tensor")
    if mean_x.ndim < 2:
        raise ValueError(f"mean_x must be [..., n, d], got {tuple(mean_x.shape)}")
    n, d = mean_x.shape[-2:]
    if cov_x.shape[-2:] != (n * d, n * d):
        raise ValueError(f"cov_x must be [..., n*d, n*d] = [..., {n * d}, {n * d}] (row-major vec(X)), got {tuple(cov_x.shape)}")
    if mean_w.ndim != 2 or mean_w.shape[0] != d:
        raise ValueError(f"mean_w must be [d, m] with d = {d}, got {tuple(mean_w.shape)}")
    m = mean_w.shape[1]
    if var_w.shape != (m,):
        raise ValueError(f"var_w must be [m] = [{m}] (σ_j of Σ_wj = σ_j I), got {tuple(var_w.shape)}")
    return n, d, m


def product_cov_blocks(mean_x: torch.Tensor, cov_x: torch.Tensor, mean_w: torch.Tensor, var_w: torch.Tensor) -> torch.Tensor:
    """``Cov(z_ij, z_i'j')`` as a tensor ``[..., n, m, n, m]`` (indices ``i, j, i', j'``). Eq. 7.

    Parameters are as in :func:`product_moments`. Time O(n² d² m + n² d m²), memory O(n² (d² + m²)).
    """
    n, d, m = _check_inputs(mean_x, cov_x, mean_w, var_w)
    c = cov_x.reshape(*cov_x.shape[:-2], n, d, n, d)  # C[i, k, i', l] = Cov(x_ik, x_i'l)
    # μ_wjᵀ C_ii' μ_wj' : the input covariance carried by the mean weights.
    mean_part = torch.einsum("...akbl,kj,lJ->...ajbJ", c, mean_w, mean_w)
    # σ_j δ_jj' (tr C_{i'i} + μ_xiᵀ μ_xi') : the weight noise, shared by every row of column j.
    second = torch.einsum("...akbk->...ab", c) + mean_x @ mean_x.transpose(-1, -2)  # [..., n, n]
    noise_part = torch.einsum("...ab,j,jJ->...ajbJ", second, var_w, torch.eye(m, dtype=var_w.dtype, device=var_w.device))
    return mean_part + noise_part


def product_moments(
    mean_x: torch.Tensor, cov_x: torch.Tensor, mean_w: torch.Tensor, var_w: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean and covariance of ``z = vec(XW)`` in the paper's Fig. 1 order (Eq. 6 and Eq. 7).

    Parameters
    ----------
    mean_x : ``[..., n, d]`` — ``M^(x)``, the row means ``μ_{x_i}ᵀ`` (Eq. 5).
    cov_x : ``[..., n d, n d]`` — joint covariance of the rows, ``vec(X)`` row-major (index
        ``i d + k``); block ``(i, i')`` is ``C_{ii'}``. Rows may be correlated.
    mean_w : ``[d, m]`` — ``M^(w)``, the weight means as columns.
    var_w : ``[m]`` — ``σ_j`` of ``Σ_{w_j} = σ_j I``; columns independent of each other and of X.

    Returns
    -------
    mean_z : ``[..., n m]``, ``cov_z : [..., n m, n m]`` with ``(i, j) ↦ p = i m + j``.

    Exact (no approximation) for any input distribution with these first two moments.
    See book chapter 1, section "The covariance of Z = XW".
    """
    n, d, m = _check_inputs(mean_x, cov_x, mean_w, var_w)
    mean_z = (mean_x @ mean_w).reshape(*mean_x.shape[:-2], n * m)
    cov_z = product_cov_blocks(mean_x, cov_x, mean_w, var_w)
    return mean_z, cov_z.reshape(*cov_z.shape[:-4], n * m, n * m)
