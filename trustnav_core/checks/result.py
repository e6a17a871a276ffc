"""Result types for numerical checks, and standard errors of sampled moments."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


class CheckFailed(AssertionError):
    """A numerical check gave the wrong verdict: a chapter cell that calls ``require`` stops here."""


@dataclass(frozen=True)
class CheckResult:
    """An exact identity checked against a noisy estimate.

    ``analytic``, ``estimate`` and ``stderr`` are arrays of one shape (scalars allowed); the check
    passes when every entry lies within ``k`` standard errors: ``max |estimate - analytic| / stderr <= k``.
    With many entries the largest |z| grows like sqrt(2 log n); k = 5 keeps a true identity passing
    for n up to ~10^4 entries at a fixed seed while a wrong formula (an O(1)-relative error) fails.
    """

    name: str
    analytic: np.ndarray
    estimate: np.ndarray
    stderr: np.ndarray
    k: float = 5.0
    n_samples: int | None = None
    notes: str = ""

    def __post_init__(self) -> None:
        for attr in ("analytic", "estimate", "stderr"):
            object.__setattr__(self, attr, np.asarray(getattr(self, attr), dtype=np.float64))
        if self.analytic.shape != self.estimate.shape or self.analytic.shape != self.stderr.shape:
            raise ValueError(
                f"{self.name}: shapes differ: analytic {self.analytic.shape}, estimate {self.estimate.shape}, "
                f"stderr {self.stderr.shape}"
            )
        if np.any(~np.isfinite(self.stderr)) or np.any(self.stderr <= 0):
            raise ValueError(f"{self.name}: standard errors must be finite and positive (got min {self.stderr.min()})")

    @property
    def z(self) -> np.ndarray:
        """Per-entry z-scores ``(estimate - analytic) / stderr``."""
        return (self.estimate - self.analytic) / self.stderr

    @property
    def max_abs_z(self) -> float:
        return float(np.max(np.abs(self.z)))

    @property
    def passed(self) -> bool:
        return self.max_abs_z <= self.k

    def require(self, *, fails: bool = False) -> "CheckResult":
        """Raise :class:`CheckFailed` unless the verdict is the expected one; return ``self``.

        ``check.require()`` demands a pass (a derived formula); ``check.require(fails=True)``
        demands a failure (a wrong or printed formula the check must reject). Chapter check cells
        end with it, so a chapter whose check gives the wrong verdict does not build.
        """
        if self.passed == fails:
            expected = "FAIL (a wrong formula must be rejected)" if fails else "PASS"
            raise CheckFailed(f"expected {expected}, got: {self.summary()}")
        return self

    def summary(self) -> str:
        n = f", n={self.n_samples:,}" if self.n_samples else ""
        verdict = "PASS" if self.passed else "FAIL"
        return f"{verdict} {self.name}: max|z| = {self.max_abs_z:.2f} over {self.z.size} entries (k={self.k:g}{n})"

    def __repr__(self) -> str:
        return self.summary()

    def _repr_markdown_(self) -> str:
        return f"**{self.summary()}**" + (f" — {self.notes}" if self.notes else "")


@dataclass(frozen=True)
class ApproximationReport:
    """An approximation measured against a reference: reports its error, never a pass/fail.

    ``approx`` and ``reference`` share a shape; ``reference_stderr`` is the reference's own
    standard error, so a reader can tell approximation error from Monte Carlo noise
    (``error_to_noise`` > ~5 means the approximation's error is real, not sampling noise).
    """

    name: str
    approx: np.ndarray
    reference: np.ndarray
    reference_stderr: np.ndarray
    regime: str = ""
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        for attr in ("approx", "reference", "reference_stderr"):
            object.__setattr__(self, attr, np.asarray(getattr(self, attr), dtype=np.float64))

    @property
    def abs_error(self) -> float:
        return float(np.max(np.abs(self.approx - self.reference)))

    @property
    def rel_error(self) -> float:
        scale = float(np.max(np.abs(self.reference)))
        return self.abs_error / scale if scale > 0 else float("inf")

    @property
    def error_to_noise(self) -> float:
        return float(np.max(np.abs(self.approx - self.reference) / np.maximum(self.reference_stderr, 1e-300)))

    def summary(self) -> str:
        regime = f" [{self.regime}]" if self.regime else ""
        return (
            f"{self.name}{regime}: max abs error {self.abs_error:.3g}, relative {self.rel_error:.3g}, "
            f"error/MC-noise {self.error_to_noise:.1f}"
        )

    def __repr__(self) -> str:
        return self.summary()


def sample_moments(samples: np.ndarray) -> dict[str, np.ndarray]:
    """Mean and covariance of ``samples`` ``[N, n]`` with the standard errors of every entry.

    Returns ``mean [n]``, ``cov [n, n]`` (unbiased), ``mean_se [n]`` and ``cov_se [n, n]``, where
    ``cov_se[p, q]`` is the standard error of the sample covariance, estimated from the samples as
    ``std((x_p - m_p)(x_q - m_q)) / sqrt(N)`` (the delta-method error of the mean correction is
    O(1/N) and ignored). Float64 throughout.
    """
    x = np.asarray(samples, dtype=np.float64)
    if x.ndim != 2:
        raise ValueError(f"samples must be [N, n], got shape {x.shape}")
    n_samples = x.shape[0]
    if n_samples < 2:
        raise ValueError("need at least two samples")
    mean = x.mean(axis=0)
    centred = x - mean
    mean_se = centred.std(axis=0, ddof=1) / np.sqrt(n_samples)
    # Products of centred samples, processed in chunks so n in the hundreds stays in memory.
    n = x.shape[1]
    prod_sum = np.zeros((n, n))
    prod_sq_sum = np.zeros((n, n))
    chunk = max(1, int(2e7 // max(n * n, 1)))
    for start in range(0, n_samples, chunk):
        c = centred[start : start + chunk]
        prods = c[:, :, None] * c[:, None, :]
        prod_sum += prods.sum(axis=0)
        prod_sq_sum += (prods**2).sum(axis=0)
    cov = prod_sum / (n_samples - 1)
    prod_mean = prod_sum / n_samples
    prod_var = np.maximum(prod_sq_sum / n_samples - prod_mean**2, 0.0) * n_samples / (n_samples - 1)
    cov_se = np.sqrt(prod_var / n_samples)
    return {"mean": mean, "cov": cov, "mean_se": mean_se, "cov_se": cov_se}
