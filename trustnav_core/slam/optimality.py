"""The D-optimality criterion of Eq. 1.

Book chapter 6, "D-optimality". For a covariance ``Σ ∈ R^{d×d}`` with eigenvalues ``λ_i``,

    f_D(Σ) = exp( (1/d) Σ_i log λ_i ) = det(Σ)^{1/d}          (Eq. 1)

— the geometric mean of the eigenvalues: the d-th root of the confidence ellipsoid's squared
volume. It carries the units of Σ's entries (for the pose block a mix of m² and rad²).

Never computed as ``det(Σ) ** (1/d)``: with d in the hundreds or small variances the determinant
under- or overflows (0.01·I of size 200 has det = 1e-400 → 0.0) while the mean of logs is exact.
The default path takes ``log det`` from a Cholesky factor (``2 Σ log L_ii``, also the cheapest
positive-definiteness test); ``method="eigh"`` evaluates Eq. 1 literally with ``eigvalsh``.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["d_optimality"]

SYMMETRY_RTOL = 1e-8  # allowed |Σ − Σᵀ| relative to max |Σ| (round-off, not a modelling error)
SMALL_D = 4  # up to this size the Cholesky factor is computed in scalar arithmetic (the env's 3×3)


def _small_cholesky_fd(rows: list[list[float]], d: int) -> float | None:
    """f_D of a small matrix from a scalar Cholesky factorisation, or ``None`` to defer.

    The same algorithm LAPACK runs, in Python floats: for the env's 3×3 pose block this avoids
    ~20 µs of numpy call overhead per step. Returns ``None`` (the caller then decides with numpy,
    and raises the right error) when an entry is non-finite, the matrix is not symmetric to
    ``SYMMETRY_RTOL``, or a pivot is not positive.
    """
    if d == 3:  # the pose block, every env step: the same factorisation, unrolled
        (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = rows
        scale = max(abs(a00), abs(a01), abs(a02), abs(a10), abs(a11), abs(a12), abs(a20), abs(a21), abs(a22))
        if not math.isfinite(scale) or max(abs(a01 - a10), abs(a02 - a20), abs(a12 - a21)) > SYMMETRY_RTOL * scale:
            return None
        if not a00 > 0.0:
            return None
        l00 = math.sqrt(a00)
        l10, l20 = 0.5 * (a01 + a10) / l00, 0.5 * (a02 + a20) / l00
        s11 = a11 - l10 * l10
        if not s11 > 0.0:
            return None
        l11 = math.sqrt(s11)
        l21 = (0.5 * (a12 + a21) - l20 * l10) / l11
        s22 = a22 - l20 * l20 - l21 * l21
        if not s22 > 0.0:
            return None
        return math.exp((2.0 / 3.0) * (math.log(l00) + math.log(l11) + 0.5 * math.log(s22)))
    scale = 0.0
    for i in range(d):
        for j in range(d):
            v = rows[i][j]
            if not math.isfinite(v):
                return None
            scale = max(scale, abs(v))
    for i in range(d):
        for j in range(i):
            if abs(rows[i][j] - rows[j][i]) > SYMMETRY_RTOL * scale:
                return None
    L = [[0.0] * d for _ in range(d)]
    log_det_half = 0.0
    for j in range(d):
        s = rows[j][j] - sum(L[j][k] * L[j][k] for k in range(j))
        if not s > 0.0:
            return None
        ljj = math.sqrt(s)
        L[j][j] = ljj
        log_det_half += math.log(ljj)
        for i in range(j + 1, d):
            # average the two triangles, as the numpy path symmetrises
            aij = 0.5 * (rows[i][j] + rows[j][i])
            L[i][j] = (aij - sum(L[i][k] * L[j][k] for k in range(j))) / ljj
    return math.exp(2.0 * log_det_half / d)


def d_optimality(cov, method: str = "cholesky") -> float | np.ndarray:
    """Eq. 1: ``f_D(Σ) = exp(mean(log(eig(Σ))))`` of a symmetric positive semi-definite matrix.

    Parameters
    ----------
    cov : ``[..., d, d]`` covariance (batch dims allowed), finite and symmetric.
    method : ``"cholesky"`` (default: ``log det`` from a Cholesky factor, falling back to the
        eigenvalues only when the factorisation fails) or ``"eigh"`` (the eigenvalues, as printed).

    Returns a float for one matrix, an array ``[...]`` for a batch. A singular positive
    semi-definite matrix (an eigenvalue that is zero to round-off) gives ``0.0`` (``log 0 = −∞``).

    Raises
    ------
    TypeError for non-numeric input; ValueError for a non-square, empty, non-finite or
    non-symmetric matrix, or an indefinite one (an eigenvalue below ``−d·eps·max|λ|``), naming
    the offending value. See book chapter 6 for its properties (scale, rotation invariance).
    """
    if np.iscomplexobj(cov):  # asarray(float64) would drop the imaginary part with only a warning
        raise TypeError("d_optimality needs a real [..., d, d] covariance, got a complex one")
    try:
        a = np.asarray(cov, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise TypeError(f"d_optimality needs a numeric [..., d, d] array, got {type(cov).__name__}") from err
    if a.ndim < 2 or a.shape[-1] != a.shape[-2] or a.shape[-1] == 0:
        raise ValueError(f"d_optimality needs square [..., d, d] matrices with d >= 1, got shape {a.shape}")
    if method not in ("cholesky", "eigh"):
        raise ValueError(f"method must be 'cholesky' or 'eigh', got {method!r}")
    d = a.shape[-1]
    if a.ndim == 2 and d <= SMALL_D and method == "cholesky":
        out = _small_cholesky_fd(a.tolist(), d)
        if out is not None:
            return out
    if not np.all(np.isfinite(a)):
        raise ValueError("d_optimality: the covariance has non-finite entries")
    if a.ndim == 2:  # plain reductions, no axis tuples
        scale = np.abs(a).max()
        asym = np.abs(a - a.T).max()
        if asym > SYMMETRY_RTOL * scale:
            raise ValueError(
                f"d_optimality needs a symmetric matrix: max |Σ − Σᵀ| / max |Σ| = {asym / scale:.3g} > {SYMMETRY_RTOL:g}"
            )
    else:
        scale = np.max(np.abs(a), axis=(-2, -1))
        asym = np.max(np.abs(a - np.swapaxes(a, -1, -2)), axis=(-2, -1))
        if np.any(asym > SYMMETRY_RTOL * scale):
            worst = float(np.max(asym / np.where(scale > 0, scale, 1.0)))
            raise ValueError(
                f"d_optimality needs a symmetric matrix: max |Σ − Σᵀ| / max |Σ| = {worst:.3g} > {SYMMETRY_RTOL:g}"
            )
    if np.any(asym > 0):
        a = 0.5 * (a + np.swapaxes(a, -1, -2))
    if method == "cholesky":
        try:
            chol = np.linalg.cholesky(a)
        except np.linalg.LinAlgError:
            pass  # not numerically positive definite: decide from the eigenvalues below
        else:
            diag = np.diagonal(chol, axis1=-2, axis2=-1)
            if np.all(diag > 0):
                out = np.exp(2.0 * np.mean(np.log(diag), axis=-1))
                return float(out) if out.ndim == 0 else out
    lam = np.linalg.eigvalsh(a)  # ascending, [..., d]
    tol = d * np.finfo(np.float64).eps * np.max(np.abs(lam), axis=-1)
    if np.any(lam[..., 0] < -tol):
        worst = float(np.min(lam[..., 0]))
        raise ValueError(
            f"d_optimality needs a positive semi-definite matrix: smallest eigenvalue {worst:.3g} "
            f"(tolerance {float(np.max(tol)):.3g}); an indefinite 'covariance' is a filter bug"
        )
    with np.errstate(divide="ignore"):
        out = np.exp(np.mean(np.log(np.clip(lam, 0.0, None)), axis=-1))
    return float(out) if out.ndim == 0 else out
