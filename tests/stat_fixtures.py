"""Helpers of the statistics cross-checks: the Monte Carlo error of a bootstrap's quantiles."""

from __future__ import annotations

import math

import numpy as np


def quantile_se(samples, q: float) -> float:
    """Monte Carlo standard error of the q-quantile of ``samples [B]`` (B independent draws from a
    sampling distribution), from its own order statistics: the number of draws below the true
    quantile is Binomial(B, q), so the order statistics at ranks B q ± √(B q (1 − q)) bracket it by
    one standard error either side; half their distance is the SE. Distribution-free, no density
    estimate."""
    s = np.sort(np.asarray(samples, dtype=np.float64))
    b = len(s)
    half = math.sqrt(b * q * (1 - q))
    lo, hi = int(math.floor(b * q - half)), int(math.ceil(b * q + half))
    return float((s[min(hi, b - 1)] - s[max(lo, 0)]) / 2)
