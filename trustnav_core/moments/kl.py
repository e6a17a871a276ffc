"""Closed-form KL divergence between the variational posterior and the prior (Eq. 4).

For one weight vector ``w_i ∈ R^D`` with ``q = N(μ_i, σ_i I)`` and prior ``p = N(0, c I)``::

    KL[q ‖ p] = ½ ( ‖μ_i‖² / c  −  D (1 − σ_i/c + log(σ_i/c)) )

(book chapter 3, section "The KL term"). The printed Eq. 4 has ``‖μ_i‖²`` without the ``1/c``;
the two agree only for ``c = 1`` (errata appendix). ``D`` is the fan-in H_{l−1} of a dense
layer (plus one for a bias, which our layers treat as a weight on a constant input) or
``C_in · k`` (+1) for a conv filter.
"""

from __future__ import annotations

import torch

__all__ = ["kl_isotropic"]


def kl_isotropic(mean_sq_norm: torch.Tensor, var: torch.Tensor, dim, prior_var) -> torch.Tensor:
    """Σ_i KL[N(μ_i, σ_i I_D) ‖ N(0, c I_D)] — Eq. 4 (corrected), summed over neurons ``i``.

    Parameters
    ----------
    mean_sq_norm : ``[H]`` — ``‖μ_i‖²`` per output neuron / filter.
    var : ``[H]`` — σ_i > 0.
    dim : D, entries per weight vector: an int, or a tensor ``[H]`` of one D per neuron (neurons of
        several layers at once, :meth:`MomentSequential.kl`).
    prior_var : c > 0: a number, or a tensor ``[H]`` of one c per neuron.

    Returns a scalar tensor [nats].
    """
    if isinstance(prior_var, torch.Tensor):
        if prior_var.shape != var.shape or not bool((prior_var > 0).all()):
            raise ValueError(f"prior_var must be positive, one per neuron {tuple(var.shape)}, got {tuple(prior_var.shape)}")
    elif not (isinstance(prior_var, (int, float)) and prior_var > 0):
        raise ValueError(f"prior_var must be a positive number, got {prior_var!r}")
    if isinstance(dim, torch.Tensor):
        if dim.shape != var.shape or not bool((dim >= 1).all()):
            raise ValueError(f"dim must be positive integers, one per neuron {tuple(var.shape)}, got {tuple(dim.shape)}")
    elif int(dim) != dim or dim < 1:
        raise ValueError(f"dim must be a positive integer, got {dim!r}")
    if mean_sq_norm.shape != var.shape:
        raise ValueError(f"mean_sq_norm {tuple(mean_sq_norm.shape)} and var {tuple(var.shape)} must match")
    ratio = var / prior_var
    return 0.5 * (mean_sq_norm / prior_var - dim * (1.0 - ratio + torch.log(ratio))).sum()
