"""Additive Gaussian noise on the state, clipped to the observation box [0, 1] or not (§4.2, Table 2).

Book chapter 8, "Gaussian noise".
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["PARTS", "N_RANGES", "part_mask", "gaussian_noise", "check_level", "check_count"]

N_RANGES = 360  # LiDAR ranges at the front of the agents' observation (then 3 pose entries)
PARTS = ("all", "ranges")  # which entries of the state a perturbation touches


def part_mask(n: int, part: str = "all") -> np.ndarray:
    """Boolean mask ``[n]`` of the perturbed entries: every entry (``"all"``) or the first 360
    (``"ranges"``, the LiDAR part of the agents' ``[363]`` observation)."""
    if part not in PARTS:
        raise ValueError(f"part must be one of {PARTS}, got {part!r}")
    mask = np.ones(n, dtype=bool)
    if part == "ranges":
        if n <= N_RANGES:
            raise ValueError(f"part='ranges' needs observations longer than {N_RANGES} entries, got {n}")
        mask[N_RANGES:] = False
    return mask


def check_level(level, name: str = "level") -> float:
    """A finite, non-negative float (a noise std or an ε), else ValueError/TypeError."""
    if isinstance(level, bool) or not isinstance(level, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name} must be a number, got {type(level).__name__}")
    level = float(level)
    if not math.isfinite(level) or level < 0:
        raise ValueError(f"{name} must be a finite number >= 0, got {level}")
    return level


def check_count(v, name: str) -> int:
    """A positive int (PGD steps, EOT samples), else ValueError."""
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
        raise ValueError(f"{name} must be a positive int, got {v!r}")
    return int(v)


def gaussian_noise(obs, std: float, rng: np.random.Generator, *, part: str = "all", clip: bool = True,
                   return_noise: bool = False):
    """``clip(s + σ n, 0, 1)`` with ``n ~ N(0, I)`` drawn from ``rng`` (float64, then cast back).

    Parameters
    ----------
    obs : array ``[..., n]`` in [0, 1] (an observation ``[363]``, a batch ``[B, 363]``, or any
        normalised array such as a depth image ``[H, W]`` with ``part="all"``).
    std : σ, the noise standard deviation in observation units (normalised range; Table 2: 1e-4 … 0.5).
    rng : ``numpy.random.Generator``; exactly ``obs.size`` standard normals are drawn per call, in
        C order, whatever ``part`` is (so a level sweep shares its random numbers across levels).
    part : ``"all"`` (the whole state, default) or ``"ranges"`` (the first 360 entries).
    clip : clip to [0, 1] (default; the observation box). ``clip=False``: the zero-mean noise
        s + σn (the claims study's primary perturbation, ``Perturbation(..., clip=False)``).
    return_noise : also return the drawn (unclipped) perturbation ``σ n`` (masked by ``part``).

    Returns the perturbed observation with ``obs``'s dtype (float32 for env observations), and
    with ``return_noise`` the pair ``(perturbed, noise)``.
    """
    std = check_level(std, "std")
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    x = np.asarray(obs)
    if not np.issubdtype(x.dtype, np.floating):
        raise TypeError(f"obs must be a floating-point array, got {x.dtype}")
    dtype = x.dtype
    noise = rng.standard_normal(x.shape)
    noise *= std
    if part != "all":
        noise *= part_mask(x.shape[-1], part)
    out = x.astype(np.float64) + noise
    if clip:
        np.clip(out, 0.0, 1.0, out=out)
    out = out.astype(dtype, copy=False)
    return (out, noise) if return_noise else out
