"""Signal-to-noise ratio of a perturbed state, Eq. 20 (§4.3), per frame.

Book chapter 8, "Signal-to-noise ratio".

.. math:: \\mathrm{SNR} = 10\\log_{10}\\frac{\\lVert s_t\\rVert_2^2}{\\lVert \\tilde s_t - s_t\\rVert_2^2}\\ \\text{dB}

The paper writes the noise as the FGSM step ε·sign(∇ℓ); we take the perturbation *actually
applied*, ``perturbed − clean`` after clipping to [0, 1] (:func:`snr_db`). The unclipped form is
:func:`snr_db_from_noise` with the drawn noise or ε·sign(∇ℓ) (reported beside it as "nominal").
"""

from __future__ import annotations

import numpy as np

__all__ = ["snr_db", "snr_db_from_noise"]


def snr_db_from_noise(clean, noise) -> np.ndarray:
    """Eq. 20: ``10 log10(‖s‖² / ‖δ‖²)`` [dB] over the last axis, ``clean, noise [..., n]`` → ``[...]``.

    Float64. ``+inf`` where the noise is exactly zero (an unperturbed frame), ``-inf`` where the
    clean state is zero and the noise is not.
    """
    s = np.asarray(clean, dtype=np.float64)
    d = np.asarray(noise, dtype=np.float64)
    if s.shape != d.shape:
        raise ValueError(f"clean and noise must have the same shape, got {s.shape} and {d.shape}")
    if s.ndim == 0:
        raise ValueError("clean and noise must be arrays [..., n], not scalars")
    signal = np.einsum("...i,...i->...", s, s)
    power = np.einsum("...i,...i->...", d, d)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = 10.0 * (np.log10(signal) - np.log10(power))
    out = np.where(power == 0, np.inf, out)
    return out


def snr_db(clean, perturbed) -> np.ndarray:
    """Eq. 20 per frame with the perturbation actually applied: ``snr_db_from_noise(s, s̃ − s)``.

    ``clean, perturbed [..., n]`` (observations, float32 or float64) → SNR [dB] ``[...]``, float64.
    """
    s = np.asarray(clean, dtype=np.float64)
    p = np.asarray(perturbed, dtype=np.float64)
    if s.shape != p.shape:
        raise ValueError(f"clean and perturbed must have the same shape, got {s.shape} and {p.shape}")
    return snr_db_from_noise(s, p - s)
