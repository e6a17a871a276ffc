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
from numba import njit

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


def true_increment(pose0: np.ndarray, pose1: np.ndarray, noise=None) -> np.ndarray:
    """Robot-frame increment ``[3]`` from ``pose0`` to ``pose1`` (θ continuous, not wrapped), plus
    ``noise`` (a sequence of 3 floats: the odometry's error in the robot frame) when given."""
    x0, y0, th0 = np.asarray(pose0, dtype=np.float64).tolist()
    x1, y1, th1 = np.asarray(pose1, dtype=np.float64).tolist()
    c, s = math.cos(th0), math.sin(th0)  # one pose: scalar math, no numpy call overhead
    dx, dy = x1 - x0, y1 - y0
    if noise is None:
        return np.array([c * dx + s * dy, -s * dx + c * dy, th1 - th0])
    e0, e1, e2 = noise
    return np.array([c * dx + s * dy + e0, -s * dx + c * dy + e1, th1 - th0 + e2])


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

    def candidates(self, pose: np.ndarray, directions: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Landmarks within ``[range_min, range_max]`` of ``pose``: ids ``[k]``, offsets ``dx, dy``
        ``[k]`` [m] and distances ``[k]`` [m]. Their line of sight is tested by a cast along
        ``(dx, dy) / dist`` (:meth:`select`), which the env folds into the LiDAR's cast:
        ``directions`` (a ``[2, ≥ L]`` array, L landmarks), when given, receives those unit vectors
        in its first k columns."""
        if directions is None:
            directions = np.empty((2, len(self.landmarks)))
        return _candidates(self._lx, self._ly, float(pose[0]), float(pose[1]), self.range_min, self.range_max, directions)

    def select(self, cand, dx, dy, dist, hit, pose, rng):
        """Keeps the candidates whose ray ``hit`` ``[k]`` (first-hit distance towards them) does not
        stop more than the landmark's slack before them, and reads them: ``(ids [k'], z [k', 2])``."""
        bearing = np.arctan2(dy, dx)  # numpy's own arctan2 (SIMD on some CPUs: not libm's last bit)
        ids, z = _read(cand, dist, hit, self.slack, bearing, float(pose[2]))
        if rng is not None and len(ids):
            z += self.sigma * rng.standard_normal((len(ids), 2))
        return ids, z

    def read(self, scene: Scene, pose: np.ndarray, rng: np.random.Generator | None) -> tuple[np.ndarray, np.ndarray]:
        """``(ids [k], z [k, 2])``: visible landmarks and their noisy (range [m], bearing [rad]);
        noise-free when ``rng`` is None. Bearings are wrapped to [−π, π) before the noise is added.
        Equal to :func:`trustnav_core.slam.models.observe` on the visible landmarks plus noise."""
        dirs = np.empty((2, len(self.landmarks)))
        cand, dx, dy, dist = self.candidates(pose, dirs)
        hit = scene.cast(pose[:2], dirs[:, : len(cand)].T) if len(cand) else dist
        return self.select(cand, dx, dy, dist, hit, pose, rng)


# The two kernels below run every env step on a handful of landmarks, where numpy's cost per call
# (about a microsecond, a dozen calls) was most of the work; numba compiles them once (cached on
# disk). They do the same IEEE operations in the same order as the array expressions in their
# docstrings, so the readings are the same to the last bit as those expressions'. The bearing's
# arctan2 stays numpy's: on CPUs with AVX-512 numpy takes a SIMD arctan2 that differs from libm's
# (which a kernel would call) in the last bit of some 8 % of angles.


@njit(cache=True)
def _candidates(lx, ly, px, py, range_min, range_max, directions):
    """``dx = lx − px``, ``dy = ly − py``, ``dist = √(dx² + dy²)`` and the ids with
    ``range_min ≤ dist ≤ range_max``; returns ``(ids, dx, dy, dist)`` of those, each ``[k]``, and
    writes ``(dx, dy) / dist`` into the first k columns of ``directions`` ``[2, ≥ n]``."""
    n = lx.shape[0]
    ids = np.empty(n, np.intp)
    dxs, dys, dists = np.empty(n), np.empty(n), np.empty(n)
    k = 0
    for i in range(n):
        dx, dy = lx[i] - px, ly[i] - py
        dist = math.sqrt(dx * dx + dy * dy)
        if dist >= range_min and dist <= range_max:
            ids[k], dxs[k], dys[k], dists[k] = i, dx, dy, dist
            directions[0, k], directions[1, k] = dx / dist, dy / dist
            k += 1
    return ids[:k], dxs[:k], dys[:k], dists[:k]


@njit(cache=True)
def _read(cand, dist, hit, slack, bearing, theta):
    """The candidates in sight (``hit ≥ dist − slack[cand]``) and their noise-free readings
    ``z = (dist, wrap(bearing − θ))``, bearings wrapped to [−π, π) as ``(b + π) mod 2π − π``."""
    k = cand.shape[0]
    ids = np.empty(k, np.intp)
    z = np.empty((k, 2))
    m = 0
    for i in range(k):
        if hit[i] >= dist[i] - slack[cand[i]]:
            ids[m] = cand[i]
            z[m, 0] = dist[i]
            b = bearing[i] - theta
            b += math.pi
            b %= 2 * math.pi
            z[m, 1] = b - math.pi
            m += 1
    return ids[:m], z[:m].copy()
