"""EKF-SLAM with range–bearing landmarks, checked against filterpy's extended Kalman filter.

Book chapter 6, "EKF-SLAM". The state is the pose and two coordinates per mapped landmark,

    s = (x, y, θ, m_1x, m_1y, …, m_Lx, m_Ly),   Σ_s ∈ R^{d×d},  d = 3 + 2L,

and grows as landmarks are first seen. Each env step runs

1. **predict** with the odometry increment δ and its covariance M (``models.motion``): only the
   pose moves, so ``F`` is the identity outside its 3×3 pose block and ``Q = G M Gᵀ`` sits in that
   block. ``F P Fᵀ + Q`` then only changes the pose rows and columns, which we update in O(d)
   (``block_predict=False`` forms the dense O(d³) product with filterpy's ``kalman.predict``; a
   test checks both give the same P).
2. **update** with every re-observed landmark at once: the readings of the k visible, already
   mapped landmarks are stacked into one 2k-vector with a block-diagonal ``R``, one 2k×2k
   factorisation instead of k 2×2 updates. The Jacobian ``H`` is zero outside the pose columns
   and the k landmarks' columns ``c`` (3 + 2k of them), so every product with it runs on those
   columns only: ``P Hᵀ = P[:, c] H_cᵀ`` and ``S = H_c (P Hᵀ)[c] + R``. With the Cholesky factor
   ``S = L Lᵀ`` and ``W = L⁻¹ (P Hᵀ)ᵀ``, the gain is ``K = Wᵀ L⁻¹`` and

       x ← x + Wᵀ (L⁻¹ y),   P ← P − Wᵀ W  (= P − K S Kᵀ),   NIS = ‖L⁻¹ y‖²,

   the Cholesky form of Bailey's EKF-SLAM (``KF_cholesky_update``): ``Wᵀ W`` is one symmetric
   product, so P stays exactly symmetric, and no inverse is formed. In exact arithmetic it is
   the matrix filterpy's ``ExtendedKalmanFilter.update(z, HJacobian, Hx, R=…, residual=…)``
   forms with its dense Joseph form ``(I − KH) P (I − KH)ᵀ + K R Kᵀ`` (I − KH is d×d there);
   ``sparse_update=False`` runs filterpy's update itself, and a test holds the two together to
   round-off. Bearing residuals are wrapped to [−π, π).
3. **augment** with landmarks seen for the first time: ``m = g(x, z)`` and the new blocks
   ``Σ_mm = G_x Σ_xx G_xᵀ + G_z R G_zᵀ`` and ``Σ_m· = G_x Σ_x·`` (cross-covariance with the pose
   *and* with every mapped landmark, through the pose). The reading that initialises a landmark is
   not used again in an update (it would be counted twice).

**Compiled, not numpy.** Step 1 and step 2 run as two numba kernels of plain loops
(:func:`_block_predict`, :func:`_cholesky_update`, compiled once and cached on disk): on the few
dozen numbers of a step, numpy's cost per call (about a microsecond, some forty calls per step) was
most of the work. They compute the expressions above in another summation order than BLAS/LAPACK
did, so they agree with the matrix form to round-off, not to the last bit. Measured by
``python -m trustnav_core.bench env`` (one core, AMD EPYC Zen 5, quiet hour), one update of 6
landmarks in a 43-dim state takes 8–9 µs, against 23–24 µs for the same update in numpy/LAPACK
calls (the library's until this change) and 57–58 µs for filterpy's ``ExtendedKalmanFilter.update``
(dense Joseph form, ``scipy.linalg.inv``); the whole filter step of a circuit step, replayed, 7 µs
(28–32 µs before). filterpy stays the reference the tests hold this filter to, through its
documented interface (``block_predict=False``, ``sparse_update=False``); nothing here subclasses it
or writes its fields.

**Data association: known landmark ids.** The simulated landmark detector reports which landmark
it saw (the row of ``Map.landmarks``); the filter trusts the id. A real system would need
nearest-neighbour or joint-compatibility gating here; this book studies the filter and the
reward, not association.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from trustnav_core.slam.models import (
    inverse_observe,
    inverse_observe_jacobians,
    motion,
    motion_jacobians,
    observe_stacked,
)

__all__ = ["EKFSLAM"]


def _require_finite(name: str, a: np.ndarray) -> None:
    """A NaN or infinite reading or increment would turn the whole state NaN without a word."""
    if not np.isfinite(a).all():
        raise ValueError(f"EKF-SLAM: {name} must be finite, got {np.asarray(a).tolist()}")


def _residual(z: np.ndarray, hx: np.ndarray) -> np.ndarray:
    """Range–bearing residual ``[2k, 1]`` (or ``[2k]``) with bearings wrapped to [−π, π)."""
    y = z - hx
    b = y[1::2]  # a view: wrapped in place, (b + π) mod 2π − π as wrap_angle computes it
    b += np.pi
    b %= 2 * np.pi
    b -= np.pi
    return y


class EKFSLAM:
    """EKF-SLAM with range–bearing landmarks and known data association.

    Parameters
    ----------
    pose : initial pose estimate ``[3]`` (x [m], y [m], θ [rad]).
    pose_cov : its covariance ``[3, 3]``.
    obs_cov : covariance ``R`` ``[2, 2]`` of one range–bearing reading ([m²], [rad²]).
    block_predict : propagate the covariance in O(d) block form (default) or with filterpy's
        dense ``F P Fᵀ + Q`` (same result, O(d³); kept to check one against the other).
    sparse_update : the column-restricted Cholesky-form update (default) or filterpy's
        ``ExtendedKalmanFilter.update`` (same result to round-off, dense Joseph form; the reference).

    Attributes
    ----------
    x : state estimate ``[d, 1]`` (filterpy's column convention); ``P`` : its covariance ``[d, d]``;
    R : ``obs_cov``; dim_x : d.
    landmark_ids : ids of the mapped landmarks, in state order (landmark i occupies
        ``x[3 + 2i : 5 + 2i]``).
    nis, nis_dof : normalised innovation squared ``yᵀ S⁻¹ y`` of the last update and its degrees of
        freedom 2k (0 and 0 when the last step had no update: a χ²(0) variable is identically 0).
    """

    def __init__(
        self,
        pose: np.ndarray,
        pose_cov: np.ndarray,
        obs_cov: np.ndarray,
        block_predict: bool = True,
        sparse_update: bool = True,
    ) -> None:
        self.block_predict = bool(block_predict)
        self.sparse_update = bool(sparse_update)
        pose = np.asarray(pose, dtype=np.float64).reshape(3)
        pose_cov = np.asarray(pose_cov, dtype=np.float64)
        obs_cov = np.asarray(obs_cov, dtype=np.float64)
        if pose_cov.shape != (3, 3) or obs_cov.shape != (2, 2):
            raise ValueError(f"pose_cov must be [3, 3] and obs_cov [2, 2], got {pose_cov.shape}, {obs_cov.shape}")
        self.x = pose.reshape(3, 1).copy()
        self.P = pose_cov.copy()
        self.R = obs_cov.copy()
        self.landmark_ids: list[int] = []
        self._slot_of = np.full(0, -1, dtype=np.intp)  # landmark id -> state index of its x coordinate, or -1
        self.nis = 0.0
        self.nis_dof = 0

    # ------------------------------------------------------------------ state access
    @property
    def dim_x(self) -> int:
        """State dimension d = 3 + 2L."""
        return self.x.shape[0]

    @property
    def pose(self) -> np.ndarray:
        """Pose estimate ``[3]``; θ is continuous (wrap it for display)."""
        return self.x[:3, 0].copy()

    @property
    def n_landmarks(self) -> int:
        return len(self.landmark_ids)

    def slots(self, ids: np.ndarray) -> np.ndarray:
        """State index of each landmark's x coordinate ``[k]``, −1 for landmarks not mapped yet."""
        ids = np.asarray(ids, dtype=np.intp).reshape(-1)
        try:
            return self._slot_of[ids]
        except IndexError:  # an id beyond every id seen so far: widen the table, then look up
            if ids.size and ids.min() < 0:
                raise ValueError(f"landmark ids must be >= 0, got {ids.tolist()}") from None
            grown = np.full(int(ids.max()) + 1, -1, dtype=np.intp)
            grown[: len(self._slot_of)] = self._slot_of
            self._slot_of = grown
            return self._slot_of[ids]

    def landmark_estimates(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``ids [L]``, positions ``[L, 2]`` [m] and covariances ``[L, 2, 2]`` of the mapped landmarks."""
        n = self.n_landmarks
        pos = self.x[3:, 0].reshape(n, 2).copy()
        idx = 3 + 2 * np.arange(n)
        cov = np.empty((n, 2, 2))
        cov[:, 0, 0] = self.P[idx, idx]
        cov[:, 0, 1] = cov[:, 1, 0] = self.P[idx, idx + 1]
        cov[:, 1, 1] = self.P[idx + 1, idx + 1]
        return np.array(self.landmark_ids, dtype=np.int64), pos, cov

    def covariance(self, which: str = "pose") -> np.ndarray:
        """The covariance that feeds the reward: ``"pose"`` (3×3) or ``"full"`` (d×d)."""
        if which == "pose":
            return self.P[:3, :3]
        if which == "full":
            return self.P
        raise ValueError(f"covariance must be 'pose' or 'full', got {which!r}")

    # ------------------------------------------------------------------ filter steps
    def predict(self, delta: np.ndarray, M: np.ndarray) -> None:
        """Prediction with the odometry increment ``delta`` ``[3]`` (robot frame) and its covariance ``M`` ``[3, 3]``.

        ``F`` is the identity outside the pose block, so ``F P Fᵀ + Q`` only changes the pose rows
        and columns: with ``block_predict=True`` (default) they are updated in O(d) as
        ``P[:3, :] ← F_p P[:3, :]``, ``P[:, :3] ← P[:, :3] F_pᵀ``, ``P[:3, :3] += G M Gᵀ``; with
        ``block_predict=False`` filterpy's ``kalman.predict`` forms the dense O(d³) product. Both
        give the same matrix (a test checks it); the block form is what keeps a 50-dim state cheap.
        """
        delta, M = np.asarray(delta, dtype=np.float64), np.asarray(M, dtype=np.float64)
        _require_finite("the odometry increment delta", delta)
        _require_finite("the odometry covariance M", M)
        self._predict(delta, M)

    def _predict(self, delta: np.ndarray, M: np.ndarray) -> None:
        """:meth:`predict` on float64 arrays already checked."""
        if self.block_predict:
            _block_predict(self.x[:, 0], self.P, delta.reshape(3), M)
            return
        from filterpy.kalman import predict

        pose = self.x[:3, 0]
        Fp, G = motion_jacobians(pose, delta)
        d = self.dim_x
        F, Q = np.eye(d), np.zeros((d, d))
        F[:3, :3] = Fp
        Q[:3, :3] = G @ M @ G.T
        _, self.P = predict(self.x, self.P, F, Q)  # its linear x = F x is discarded: the motion is not linear
        self.x[:3, 0] = motion(pose, delta)

    def update_landmarks(self, ids: np.ndarray, z: np.ndarray) -> None:
        """One stacked EKF update with readings ``z`` ``[k, 2]`` (range [m], bearing [rad]) of
        already-mapped landmarks ``ids`` ``[k]`` (column-restricted Cholesky form, or filterpy's)."""
        slots = self.slots(ids)
        if np.any(slots < 0):
            raise ValueError(f"landmarks {np.asarray(ids).reshape(-1)[slots < 0].tolist()} are not mapped yet")
        z = np.asarray(z, dtype=np.float64).reshape(-1)
        _require_finite("the landmark readings z", z)
        self._update(slots, z)

    def _update(self, slots: np.ndarray, z: np.ndarray) -> None:
        """The update on state indices ``slots`` ``[k]`` with the stacked readings ``z`` ``[2k]``."""
        k = len(slots)
        if k == 0:
            self.nis, self.nis_dof = 0.0, 0
            return
        if self.sparse_update:
            nis = _cholesky_update(self.x[:, 0], self.P, slots, z, self.R)
            if nis < 0.0:
                raise np.linalg.LinAlgError("innovation covariance is not positive definite")
            self.nis = nis
        else:
            self._filterpy_update(slots, z)
        self.nis_dof = 2 * k

    def _filterpy_update(self, slots: np.ndarray, z: np.ndarray) -> None:
        """filterpy's ``ExtendedKalmanFilter.update`` with the stacked model as its callables and the
        block-diagonal ``R`` of the k readings ``[2k, 2k]``."""
        from filterpy.kalman import ExtendedKalmanFilter

        d, k = self.dim_x, len(slots)
        kf = ExtendedKalmanFilter(dim_x=d, dim_z=2 * k)
        kf.x, kf.P = self.x, self.P
        kf.update(
            z.reshape(2 * k, 1),
            HJacobian=lambda s: observe_stacked(s[:, 0], slots)[1],
            Hx=lambda s: observe_stacked(s[:, 0], slots)[0][:, None],
            R=np.kron(np.eye(k), self.R),
            residual=_residual,
        )
        self.x, self.P = kf.x, kf.P
        y = kf.y[:, 0]
        self.nis = float(y @ kf.SI @ y)

    def add_landmarks(self, ids: np.ndarray, z: np.ndarray) -> None:
        """State augmentation with first readings ``z`` ``[k, 2]`` of new landmarks ``ids`` ``[k]``."""
        ids = np.asarray(ids, dtype=np.intp).reshape(-1)
        k = len(ids)
        if k == 0:
            return
        z = np.asarray(z, dtype=np.float64).reshape(k, 2)
        _require_finite("the landmark readings z", z)
        known = self.slots(ids) >= 0
        if np.any(known) or len(np.unique(ids)) < k:
            raise ValueError(f"landmarks {ids[known].tolist() or ids.tolist()} are already in the state")
        pose = self.x[:3, 0]
        m = inverse_observe(pose, z)  # [k, 2]
        Gx, Gz = inverse_observe_jacobians(pose, z)
        Gx = Gx.reshape(2 * k, 3)
        n = self.dim_x
        P = np.empty((n + 2 * k, n + 2 * k))
        P[:n, :n] = self.P
        cross = Gx @ self.P[:3, :]  # [2k, n]: through the pose to every state entry
        P[n:, :n] = cross
        P[:n, n:] = cross.T
        new = Gx @ self.P[:3, :3] @ Gx.T
        GzRGz = Gz @ self.R @ np.transpose(Gz, (0, 2, 1))  # [k, 2, 2]
        for j in range(k):
            new[2 * j : 2 * j + 2, 2 * j : 2 * j + 2] += GzRGz[j]
        P[n:, n:] = new
        self.P = P
        self.x = np.vstack([self.x, m.reshape(2 * k, 1)])
        self._slot_of[ids] = n + 2 * np.arange(k)
        self.landmark_ids.extend(int(i) for i in ids)

    def step(self, delta: np.ndarray, M: np.ndarray, ids: np.ndarray, z: np.ndarray, validate: bool = True) -> None:
        """Predict with odometry, update with re-observed landmarks, augment with new ones.

        ``validate=False`` skips the finiteness checks of ``delta``, ``M`` and ``z`` (about 4 µs, half
        the filter step): for a caller whose inputs are finite by construction, the env's own step."""
        delta, M = np.asarray(delta, dtype=np.float64), np.asarray(M, dtype=np.float64)
        ids = np.asarray(ids, dtype=np.intp).reshape(-1)
        z = np.asarray(z, dtype=np.float64).reshape(-1, 2)
        if validate:
            _require_finite("the odometry increment delta", delta)
            _require_finite("the odometry covariance M", M)
            _require_finite("the landmark readings z", z)
        self._predict(delta, M)
        slots = self.slots(ids)
        # Most steps map nothing new. Python's min over the few slots decides that for a fraction of
        # the cost of numpy's comparison and reduction (about 1.5 µs on a handful of entries).
        if min(slots.tolist(), default=0) >= 0:
            self._update(slots, z.reshape(-1))
            return
        known = slots >= 0
        self._update(slots[known], z[known].reshape(-1))
        self.add_landmarks(ids[~known], z[~known])


# ---------------------------------------------------------------------- compiled kernels
# Steps 1 and 2 of the module docstring as loops ("Compiled, not numpy" there says why). The tests
# hold them to filterpy's dense filter to round-off.


@njit(cache=True)
def _block_predict(x, P, delta, M):
    """Step 1 in place on ``x`` ``[d]`` and ``P`` ``[d, d]``. ``F_p`` is the identity but for
    ``F[0, 2] = ∂x'/∂θ`` and ``F[1, 2] = ∂y'/∂θ`` (:func:`~trustnav_core.slam.models.motion_jacobians`),
    so ``F_p P[:3, :]`` adds multiples of row 2 to rows 0 and 1, and ``P[:, :3] F_pᵀ`` the same
    with columns; then ``P[:3, :3] += G M Gᵀ`` (G: the rotation by θ) and the pose moves by δ."""
    th = x[2]
    c, s = math.cos(th), math.sin(th)
    dx, dy = delta[0], delta[1]
    f02, f12 = -dx * s - dy * c, dx * c - dy * s
    d = P.shape[0]
    for j in range(d):
        P[0, j] += f02 * P[2, j]
        P[1, j] += f12 * P[2, j]
    for i in range(d):
        P[i, 0] += f02 * P[i, 2]
        P[i, 1] += f12 * P[i, 2]
    G = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    for i in range(3):
        for j in range(3):
            q = 0.0
            for a in range(3):
                for b in range(3):
                    q += G[i, a] * M[a, b] * G[j, b]
            P[i, j] += q
    x[0] = x[0] + dx * c - dy * s
    x[1] = x[1] + dx * s + dy * c
    x[2] = th + delta[2]


@njit(cache=True)
def _cholesky_update(x, P, slots, z, R):
    """Step 2 in place on ``x`` ``[d]`` and ``P`` ``[d, d]`` with the stacked readings ``z`` ``[2k]``
    of the landmarks at state indices ``slots`` ``[k]`` and one reading's ``R`` ``[2, 2]``; returns
    the NIS ``yᵀ S⁻¹ y``, or −1 (nothing changed) when ``S`` is not positive definite."""
    k = slots.shape[0]
    n = 2 * k
    d = P.shape[0]
    # H: row 2j (range) and 2j+1 (bearing) of landmark j have five entries, at the pose columns
    # (0, 1, 2) and the landmark's (m, m+1) (models.observe_jacobians; the range row's θ entry is 0).
    cols = np.empty((n, 5), np.intp)
    vals = np.empty((n, 5))
    hx = np.empty(n)
    px, py, th = x[0], x[1], x[2]
    for j in range(k):
        m = slots[j]
        dx, dy = x[m] - px, x[m + 1] - py
        q = dx * dx + dy * dy
        r = math.sqrt(q)
        hx[2 * j], hx[2 * j + 1] = r, math.atan2(dy, dx) - th
        cr, sr, cq, sq = dx / r, dy / r, dx / q, dy / q
        for t, col in enumerate((0, 1, 2, m, m + 1)):
            cols[2 * j, t] = col
            cols[2 * j + 1, t] = col
        vals[2 * j, 0], vals[2 * j, 1], vals[2 * j, 2], vals[2 * j, 3], vals[2 * j, 4] = -cr, -sr, 0.0, cr, sr
        vals[2 * j + 1, 0], vals[2 * j + 1, 1], vals[2 * j + 1, 2] = sq, -cq, -1.0
        vals[2 * j + 1, 3], vals[2 * j + 1, 4] = -sq, cq
    PHt = np.zeros((d, n))  # P Hᵀ
    for i in range(d):
        for a in range(n):
            acc = 0.0
            for t in range(5):
                acc += P[i, cols[a, t]] * vals[a, t]
            PHt[i, a] = acc
    L = np.zeros((n, n))  # S = H P Hᵀ + R = L Lᵀ, lower triangle only (S is symmetric)
    for a in range(n):
        for b in range(a + 1):
            acc = R[a % 2, b % 2] if a // 2 == b // 2 else 0.0
            for t in range(5):
                acc += vals[a, t] * PHt[cols[a, t], b]
            for e in range(b):
                acc -= L[a, e] * L[b, e]
            if a == b:
                if not acc > 0.0:
                    return -1.0
                L[a, a] = math.sqrt(acc)
            else:
                L[a, b] = acc / L[b, b]
    # W = L⁻¹ (P Hᵀ)ᵀ [2k, d] (the gain is K = Wᵀ L⁻¹), by forward substitution. Every loop below
    # runs over the d columns innermost: independent sums the compiler can vectorise, each still
    # accumulated in the order of the formula.
    W = np.empty((n, d))
    for a in range(n):
        for i in range(d):
            W[a, i] = PHt[i, a]
        for e in range(a):
            l_ae = L[a, e]
            for i in range(d):
                W[a, i] -= l_ae * W[e, i]
        for i in range(d):
            W[a, i] /= L[a, a]
    v = np.empty(n)  # L⁻¹ y, y the residual with bearings wrapped to [−π, π)
    nis = 0.0
    for a in range(n):
        y = z[a] - hx[a]
        if a % 2 == 1:
            y = (y + math.pi) % (2 * math.pi) - math.pi
        for e in range(a):
            y -= L[a, e] * v[e]
        v[a] = y / L[a, a]
        nis += v[a] * v[a]
    dx_state = np.zeros(d)  # x ← x + Wᵀ v
    for a in range(n):
        for i in range(d):
            dx_state[i] += W[a, i] * v[a]
    for i in range(d):
        x[i] += dx_state[i]
    WtW = np.zeros(d)  # P ← P − Wᵀ W, row by row on the lower triangle, mirrored: P stays symmetric
    for i in range(d):
        WtW[: i + 1] = 0.0
        for a in range(n):
            w_ai = W[a, i]
            for j in range(i + 1):
                WtW[j] += w_ai * W[a, j]
        for j in range(i + 1):
            P[i, j] -= WtW[j]
            P[j, i] = P[i, j]
    return nis
