"""EKF-SLAM on filterpy's :class:`~filterpy.kalman.ExtendedKalmanFilter`.

Book chapter 6, "EKF-SLAM". The state is the pose and two coordinates per mapped landmark,

    s = (x, y, θ, m_1x, m_1y, …, m_Lx, m_Ly),   Σ_s ∈ R^{d×d},  d = 3 + 2L,

and grows as landmarks are first seen. Each env step runs

1. **predict** with the odometry increment δ and its covariance M (``models.motion``): only the
   pose moves, so ``F`` is the identity outside its 3×3 pose block and ``Q = G M Gᵀ`` sits in that
   block. ``F P Fᵀ + Q`` then only changes the pose rows and columns, which we update in O(d)
   (filterpy's dense O(d³) ``predict`` is kept behind ``block_predict=False`` and gives the same P).
2. **update** with every re-observed landmark at once: the readings of the k visible, already
   mapped landmarks are stacked into one 2k-vector with a block-diagonal ``R`` and one filterpy
   ``update`` call (one 2k×2k inverse instead of k 2×2 updates — fewer numpy calls, measured
   faster in ``bench env``). filterpy's update uses the Joseph form
   ``P = (I − KH) P (I − KH)ᵀ + K R Kᵀ`` (see ``filterpy/kalman/EKF.py``), which stays symmetric
   and positive definite under round-off. Bearing residuals are wrapped to [−π, π).
3. **augment** with landmarks seen for the first time: ``m = g(x, z)`` and the new blocks
   ``Σ_mm = G_x Σ_xx G_xᵀ + G_z R G_zᵀ`` and ``Σ_m· = G_x Σ_x·`` (cross-covariance with the pose
   *and* with every mapped landmark, through the pose). The reading that initialises a landmark is
   not used again in an update (it would be counted twice).

**Data association: known landmark ids.** The simulated landmark detector reports which landmark
it saw (the row of ``Map.landmarks``); the filter trusts the id. A real system would need
nearest-neighbour or joint-compatibility gating here; this book studies the filter and the
reward, not association.

filterpy's filter has a fixed ``dim_x``; :meth:`EKFSLAM._grow` resizes ``x``, ``P`` and the
internal matrices (``_I``, ``F``, ``Q``, ``K``, the prior/posterior copies) consistently.
"""

from __future__ import annotations

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from trustnav_core.slam.models import (
    inverse_observe,
    inverse_observe_jacobians,
    motion,
    motion_jacobians,
    observe_stacked,
    wrap_angle,
)

__all__ = ["EKFSLAM"]


def _residual(z: np.ndarray, hx: np.ndarray) -> np.ndarray:
    """Range–bearing residual ``[2k, 1]`` with bearings wrapped to [−π, π)."""
    y = z - hx
    y[1::2] = wrap_angle(y[1::2])
    return y


class EKFSLAM(ExtendedKalmanFilter):
    """EKF-SLAM with range–bearing landmarks and known data association.

    Parameters
    ----------
    pose : initial pose estimate ``[3]`` (x [m], y [m], θ [rad]).
    pose_cov : its covariance ``[3, 3]``.
    obs_cov : covariance ``R`` ``[2, 2]`` of one range–bearing reading ([m²], [rad²]).
    block_predict : propagate the covariance in O(d) block form (default) or with filterpy's
        dense ``F P Fᵀ + Q`` (same result, O(d³); kept to check one against the other).

    Attributes (beyond filterpy's)
    ----------
    landmark_ids : ids of the mapped landmarks, in state order (landmark i occupies
        ``x[3 + 2i : 5 + 2i]``).
    nis, nis_dof : normalised innovation squared ``yᵀ S⁻¹ y`` of the last update and its degrees of
        freedom 2k (0 and 0 when the last step had no update: a χ²(0) variable is identically 0).
    """

    def __init__(
        self, pose: np.ndarray, pose_cov: np.ndarray, obs_cov: np.ndarray, block_predict: bool = True
    ) -> None:
        super().__init__(dim_x=3, dim_z=2)
        self.block_predict = bool(block_predict)
        self._stacked_R: dict[int, np.ndarray] = {}
        pose = np.asarray(pose, dtype=np.float64).reshape(3)
        pose_cov = np.asarray(pose_cov, dtype=np.float64)
        obs_cov = np.asarray(obs_cov, dtype=np.float64)
        if pose_cov.shape != (3, 3) or obs_cov.shape != (2, 2):
            raise ValueError(f"pose_cov must be [3, 3] and obs_cov [2, 2], got {pose_cov.shape}, {obs_cov.shape}")
        self.x = pose.reshape(3, 1).copy()
        self.P = pose_cov.copy()
        self.R = obs_cov.copy()
        self.Q = np.zeros((3, 3))
        self.landmark_ids: list[int] = []
        self._slot: dict[int, int] = {}  # landmark id -> state index of its x coordinate
        self.nis = 0.0
        self.nis_dof = 0
        self._delta = np.zeros(3)
        self.x_prior, self.P_prior = self.x.copy(), self.P.copy()
        self.x_post, self.P_post = self.x.copy(), self.P.copy()

    # ------------------------------------------------------------------ state access
    @property
    def pose(self) -> np.ndarray:
        """Pose estimate ``[3]``; θ is continuous (wrap it for display)."""
        return self.x[:3, 0].copy()

    @property
    def pose_cov(self) -> np.ndarray:
        """Pose covariance ``[3, 3]``."""
        return self.P[:3, :3].copy()

    @property
    def n_landmarks(self) -> int:
        return len(self.landmark_ids)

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
    def _grow(self, n_new: int) -> None:
        """Resizes filterpy's fixed-size internals after ``x`` and ``P`` grew to ``n_new``."""
        self.dim_x = n_new
        self._I = np.eye(n_new)
        self.F = np.eye(n_new)
        self.Q = np.zeros((n_new, n_new))
        self.K = np.zeros((n_new, self.dim_z))
        self.x_prior, self.P_prior = self.x.copy(), self.P.copy()
        self.x_post, self.P_post = self.x.copy(), self.P.copy()

    def predict(self, delta: np.ndarray, M: np.ndarray) -> None:  # type: ignore[override]
        """Prediction with the odometry increment ``delta`` ``[3]`` (robot frame) and its covariance ``M`` ``[3, 3]``.

        ``F`` is the identity outside the pose block, so ``F P Fᵀ + Q`` only changes the pose rows
        and columns: with ``block_predict=True`` (default) they are updated in O(d) as
        ``P[:3, :] ← F_p P[:3, :]``, ``P[:, :3] ← P[:, :3] F_pᵀ``, ``P[:3, :3] += G M Gᵀ``; with
        ``block_predict=False`` filterpy's own ``predict`` forms the dense O(d³) product. Both give
        the same matrix (a test checks it); the block form is what keeps a 50-dim state cheap.
        """
        delta = np.asarray(delta, dtype=np.float64)
        Fp, G = motion_jacobians(self.x[:3, 0], delta)
        Qp = G @ M @ G.T
        self._delta = delta
        if not self.block_predict:
            F = self._I.copy()
            F[:3, :3] = Fp
            self.F = F
            self.Q[:3, :3] = Qp  # Q is zero outside the pose block
            super().predict()
            return
        P = self.P
        P[:3, :] = Fp @ P[:3, :]
        P[:, :3] = P[:, :3] @ Fp.T
        P[:3, :3] += Qp
        self.predict_x()
        self.x_prior = self.x.copy()
        self.P_prior = P.copy()

    def predict_x(self, u=0) -> None:
        """Nonlinear state prediction (called by filterpy's ``predict``): only the pose moves."""
        self.x[:3, 0] = motion(self.x[:3, 0], self._delta)

    def update_landmarks(self, ids: np.ndarray, z: np.ndarray) -> None:
        """One stacked EKF update with readings ``z`` ``[k, 2]`` (range [m], bearing [rad]) of
        already-mapped landmarks ``ids`` ``[k]`` (filterpy's ``update``, Joseph form)."""
        ids = np.asarray(ids).reshape(-1)
        k = len(ids)
        if k == 0:
            self.nis, self.nis_dof = 0.0, 0
            return
        slots = np.array([self._slot[int(i)] for i in ids], dtype=np.intp)
        hx, H = observe_stacked(self.x[:, 0], slots)
        R = self._stacked_R.get(k)
        if R is None:
            R = self._stacked_R[k] = np.kron(np.eye(k), self.R)
        super().update(
            np.asarray(z, dtype=np.float64).reshape(2 * k, 1),
            lambda _x: H,
            lambda _x: hx[:, None],
            R=R,
            residual=_residual,
        )
        y = self.y[:, 0]
        self.nis = float(y @ self.SI @ y)
        self.nis_dof = 2 * k

    def add_landmarks(self, ids: np.ndarray, z: np.ndarray) -> None:
        """State augmentation with first readings ``z`` ``[k, 2]`` of new landmarks ``ids`` ``[k]``."""
        ids = np.asarray(ids).reshape(-1)
        k = len(ids)
        if k == 0:
            return
        for i in ids:
            if int(i) in self._slot:
                raise ValueError(f"landmark {int(i)} is already in the state")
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
        for j, i in enumerate(ids):
            self._slot[int(i)] = n + 2 * j
            self.landmark_ids.append(int(i))
        self._grow(n + 2 * k)

    def step(self, delta: np.ndarray, M: np.ndarray, ids: np.ndarray, z: np.ndarray) -> None:
        """Predict with odometry, update with re-observed landmarks, augment with new ones."""
        self.predict(delta, M)
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        z = np.asarray(z, dtype=np.float64).reshape(-1, 2)
        known = np.array([int(i) in self._slot for i in ids], dtype=bool)
        self.update_landmarks(ids[known], z[known])
        self.add_landmarks(ids[~known], z[~known])
