"""Odometry and the landmark detector: the two noisy inputs of the EKF-SLAM.

Book chapter 5, "Odometry and landmarks". Both draw their noise from the generator they are given
(the env's ``np_random``), so an episode is a deterministic function of its seed.

**Odometry.** The wheel odometry reports the robot-frame pose increment of the step (true increment
from the physics plus Gaussian noise). Its standard deviations grow with the commanded motion
(s = v·DT metres travelled, Δθ = ω·DT radians turned), like encoder slip does:

    σ_x = ODOM_TRANS_FRAC·|s| + ODOM_TRANS_FLOOR,   σ_y = ODOM_LATERAL,
    σ_θ = ODOM_ROT_FRAC·|Δθ| + ODOM_ROT_PER_M·|s| + ODOM_ROT_FLOOR.

**Landmark detector.** Every landmark within the LiDAR's range (0.12–3.5 m) and in line of sight is
reported with its id (known data association) and a range–bearing reading with noise
(σ_r, σ_b) = (LANDMARK_SIGMA_RANGE, LANDMARK_SIGMA_BEARING).
"""

from __future__ import annotations

import math

import numpy as np

from trustnav_core.world.geometry import Scene
from trustnav_core.world.lidar import RANGE_MAX, RANGE_MIN

__all__ = [
    "odometry_cov", "true_increment", "LandmarkDetector",
    "LANDMARK_SIGMA_RANGE", "LANDMARK_SIGMA_BEARING",
]

ODOM_TRANS_FRAC = 0.02  # forward increment σ per metre travelled [m/m]
ODOM_TRANS_FLOOR = 0.0005  # forward increment σ floor [m]
ODOM_LATERAL = 0.0005  # lateral slip σ per step [m]
ODOM_ROT_FRAC = 0.02  # heading increment σ per radian turned [rad/rad]
ODOM_ROT_PER_M = 0.05  # heading increment σ per metre travelled [rad/m]
ODOM_ROT_FLOOR = 0.001  # heading increment σ floor [rad]
LANDMARK_SIGMA_RANGE = 0.02  # landmark range noise σ [m]
LANDMARK_SIGMA_BEARING = 0.01  # landmark bearing noise σ [rad] (≈ 0.6°)


def odometry_cov(v: float, omega: float, dt: float, scale: float = 1.0) -> np.ndarray:
    """Covariance ``[3, 3]`` of the odometry increment (δx [m], δy [m], δθ [rad]) for a step at
    commanded (v [m/s], ω [rad/s]) of ``dt`` [s]; ``scale`` multiplies every σ."""
    s, dth = abs(v * dt), abs(omega * dt)
    sx = ODOM_TRANS_FRAC * s + ODOM_TRANS_FLOOR
    sth = ODOM_ROT_FRAC * dth + ODOM_ROT_PER_M * s + ODOM_ROT_FLOOR
    return np.diag(np.array([sx, ODOM_LATERAL, sth]) ** 2) * scale**2


def true_increment(pose0: np.ndarray, pose1: np.ndarray) -> np.ndarray:
    """Robot-frame increment ``[3]`` from ``pose0`` to ``pose1`` (θ continuous, not wrapped)."""
    x0, y0, th0 = np.asarray(pose0, dtype=np.float64).tolist()
    x1, y1, th1 = np.asarray(pose1, dtype=np.float64).tolist()
    c, s = math.cos(th0), math.sin(th0)  # one pose: scalar math, no numpy call overhead
    dx, dy = x1 - x0, y1 - y0
    return np.array([c * dx + s * dy, -s * dx + c * dy, th1 - th0])


class LandmarkDetector:
    """Range–bearing readings of the landmarks visible from a pose, with their ids."""

    def __init__(
        self,
        landmarks: np.ndarray,
        slack: np.ndarray,
        sigma_range: float = LANDMARK_SIGMA_RANGE,
        sigma_bearing: float = LANDMARK_SIGMA_BEARING,
        range_min: float = RANGE_MIN,
        range_max: float = RANGE_MAX,
    ) -> None:
        self.landmarks = np.asarray(landmarks, dtype=np.float64).reshape(-1, 2)
        self._lx, self._ly = self.landmarks[:, 0].copy(), self.landmarks[:, 1].copy()  # contiguous columns
        self.slack = np.asarray(slack, dtype=np.float64).reshape(-1)
        self.sigma = np.array([sigma_range, sigma_bearing])
        self.range_min, self.range_max = float(range_min), float(range_max)

    @property
    def cov(self) -> np.ndarray:
        """Reading covariance ``R`` ``[2, 2]`` ([m²], [rad²])."""
        return np.diag(self.sigma**2)

    def candidates(self, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Landmarks within ``[range_min, range_max]`` of ``pose``: ids ``[k]``, offsets ``dx, dy``
        ``[k]`` [m] and distances ``[k]`` [m]. Their line of sight is tested by a cast along
        ``(dx, dy) / dist`` (:meth:`select`), which the env folds into the LiDAR's cast."""
        dx = self._lx - pose[0]
        dy = self._ly - pose[1]
        dist = np.sqrt(dx * dx + dy * dy)
        cand = ((dist >= self.range_min) & (dist <= self.range_max)).nonzero()[0]
        return cand, dx[cand], dy[cand], dist[cand]

    def select(self, cand, dx, dy, dist, hit, pose, rng):
        """Keeps the candidates whose ray ``hit`` ``[k]`` (first-hit distance towards them) does not
        stop more than the landmark's slack before them, and reads them: ``(ids [k'], z [k', 2])``."""
        seen = hit >= dist - self.slack[cand]
        if not seen.all():  # usually every candidate is in sight: then nothing needs selecting
            cand, dx, dy, dist = cand[seen], dx[seen], dy[seen], dist[seen]
        ids = cand
        z = np.empty((len(ids), 2))
        z[:, 0] = dist
        b = np.arctan2(dy, dx)  # the bearing, wrapped to [−π, π) in place
        b -= pose[2]
        b += np.pi
        b %= 2 * np.pi
        b -= np.pi
        z[:, 1] = b
        if rng is not None and len(ids):
            z += self.sigma * rng.standard_normal((len(ids), 2))
        return ids, z

    def visible(self, scene: Scene, pose: np.ndarray) -> np.ndarray:
        """Ids ``[k]`` of the landmarks within ``[range_min, range_max]`` and in line of sight from ``pose``."""
        return self.read(scene, pose, None)[0]

    def read(self, scene: Scene, pose: np.ndarray, rng: np.random.Generator | None) -> tuple[np.ndarray, np.ndarray]:
        """``(ids [k], z [k, 2])``: visible landmarks and their noisy (range [m], bearing [rad]);
        noise-free when ``rng`` is None. Bearings are wrapped to [−π, π) before the noise is added.
        Equal to :func:`trustnav_core.slam.models.observe` on the visible landmarks plus noise."""
        cand, dx, dy, dist = self.candidates(pose)
        if len(cand):
            dirs = np.stack([dx / dist, dy / dist])  # [2, k]
            hit = scene.cast(pose[:2], dirs.T)
        else:
            hit = dist
        return self.select(cand, dx, dy, dist, hit, pose, rng)
