"""The paper's formulas *as printed*, where derivation and Monte Carlo say they are wrong.

Never used by the layers. They exist so that the book and the tests can show, with a z-score,
that the printed form fails the same Monte Carlo check the corrected form passes (errata
appendix, ``book/appendix_errata.md``).
"""

from __future__ import annotations

import torch

from trustnav_core.moments.product import _check_inputs

__all__ = ["printed_eq7_cov", "printed_eq4_kl"]


def printed_eq7_cov(mean_x: torch.Tensor, cov_x: torch.Tensor, mean_w: torch.Tensor, var_w: torch.Tensor) -> torch.Tensor:
    """Σ_z of the printed Eq. 7, ``[..., n m, n m]`` in the Fig. 1 order (same arguments as
    :func:`trustnav_core.moments.product.product_moments`).

    Printed: ``p = q``: ``Tr(Σ_xi Σ_wj) + μ_xiᵀ Σ_wj μ_xi + μ_wjᵀ Σ_xi μ_wj`` (this part is right);
    ``p ≠ q``: ``Tr(Σ_xi Σ_wj) + μ_xiᵀ Σ_wj μ_xi' + μ_wjᵀ Σ_xi μ_wj'`` — for every pair, with
    ``Σ_xi = C_ii`` the row's own covariance and ``Σ_wj = σ_j I``.
    """
    n, d, m = _check_inputs(mean_x, cov_x, mean_w, var_w)
    c = cov_x.reshape(*cov_x.shape[:-2], n, d, n, d)
    sig_x = torch.diagonal(c, dim1=-4, dim2=-2).movedim(-1, -3)  # [..., n, d, d] = Σ_xi
    tr = torch.diagonal(sig_x, dim1=-2, dim2=-1).sum(-1)  # [..., n] tr Σ_xi
    gram = mean_x @ mean_x.transpose(-1, -2)  # [..., n, n] μ_xiᵀ μ_xi'
    quad = torch.einsum("...akl,kj,lJ->...ajJ", sig_x, mean_w, mean_w)  # [..., n, m, m] μ_wjᵀ Σ_xi μ_wj'
    # term(i, j, i', j') = σ_j tr Σ_xi + σ_j μ_xiᵀ μ_xi' + μ_wjᵀ Σ_xi μ_wj'
    t1 = torch.einsum("...a,j->...aj", tr, var_w)[..., :, :, None, None]  # σ_j tr Σ_xi
    t2 = torch.einsum("...ab,j->...ajb", gram, var_w)[..., :, :, :, None]  # σ_j μ_xiᵀ μ_xi'
    t3 = quad[..., :, :, None, :]  # μ_wjᵀ Σ_xi μ_wj'
    out = t1 + t2 + t3  # [..., n, m, n, m]
    return out.reshape(*out.shape[:-4], n * m, n * m)


def printed_eq4_kl(mean_sq_norm: torch.Tensor, var: torch.Tensor, fan_in: int, prior_var: float) -> torch.Tensor:
    """The printed Eq. 4 for one layer: ``½ Σ_i (‖μ_i‖² − H_{l−1}(1 − σ_i/c + log(σ_i/c)))``.

    ``mean_sq_norm [H_l]`` is ``‖μ_i‖²`` per output neuron, ``var [H_l]`` is σ_i, ``fan_in`` is
    H_{l−1}. Correct only for c = 1: the exact KL divides ``‖μ_i‖²`` by c.
    """
    ratio = var / prior_var
    return 0.5 * (mean_sq_norm - fan_in * (1.0 - ratio + torch.log(ratio))).sum()
