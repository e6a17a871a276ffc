"""The LiDAR, modelled on the LDS-01 of the TurtleBot3: 360 beams over 360°, 0.12–3.5 m, σ = 1 cm.

Book chapter 5, "The LiDAR". A scan is the first-hit distance of each beam against the scene
(:meth:`trustnav_core.world.geometry.Scene.cast`, which never sees the robot's own body because
the robot is not part of the static scene), plus Gaussian range noise drawn from the env's
``np_random``, clipped to the sensor's range. A beam that hits nothing within ``RANGE_MAX`` reads
``RANGE_MAX`` (as gym-gazebo does with the LDS's ``inf``). The observation uses ``range / RANGE_MAX``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from trustnav_core.world.geometry import Scene

__all__ = ["RANGE_MIN", "RANGE_MAX", "RANGE_SIGMA", "N_BEAMS", "Lidar"]

RANGE_MIN = 0.12  # LDS-01 minimum range [m]
RANGE_MAX = 3.5  # LDS-01 maximum range [m]
RANGE_SIGMA = 0.01  # range noise standard deviation [m]
N_BEAMS = 360  # beams per revolution (1° apart)


class Lidar:
    """A 2D scanning range finder.

    Parameters
    ----------
    n_beams : beams per scan, evenly spaced over ``fov`` (beam 0 points straight ahead, angles grow
        counter-clockwise).
    fov : angular field of view [rad]; 2π for the LDS-01.
    range_min, range_max : valid range [m]. sigma : range noise [m].
    angles : explicit beam angles ``[n_beams]`` [rad] in the robot frame (overrides the even spacing).
    """

    def __init__(
        self,
        n_beams: int = N_BEAMS,
        fov: float = 2 * np.pi,
        range_min: float = RANGE_MIN,
        range_max: float = RANGE_MAX,
        sigma: float = RANGE_SIGMA,
        angles: np.ndarray | None = None,
    ) -> None:
        if int(n_beams) != n_beams or n_beams < 1:
            raise ValueError(f"n_beams must be a positive integer, got {n_beams!r}")
        if not (0 < fov <= 2 * np.pi):
            raise ValueError(f"fov must be in (0, 2π] rad, got {fov}")
        if not (0 <= range_min < range_max):
            raise ValueError(f"need 0 <= range_min < range_max, got {range_min}, {range_max}")
        if sigma < 0:
            raise ValueError(f"sigma must be >= 0, got {sigma}")
        self.n_beams = int(n_beams)
        self.fov = float(fov)
        self.range_min = float(range_min)
        self.range_max = float(range_max)
        self.sigma = float(sigma)
        if angles is not None:
            self.angles = np.asarray(angles, dtype=np.float64).reshape(self.n_beams)
        elif np.isclose(fov, 2 * np.pi):
            self.angles = np.arange(self.n_beams) * (2 * np.pi / self.n_beams)  # [n_beams] rad, robot frame
        else:
            self.angles = np.linspace(-fov / 2, fov / 2, self.n_beams)
        self._cos = np.cos(self.angles)
        self._sin = np.sin(self.angles)
        self._dirs = np.empty((2, self.n_beams))  # row-major [2, N]; handed out as its [N, 2] view
        self._tmp = np.empty(self.n_beams)  # scratch of directions() and add_noise(): no per-scan allocation

    def directions(self, theta: float, out: np.ndarray | None = None) -> np.ndarray:
        """World-frame unit beam directions ``[n_beams, 2]`` for heading ``theta`` [rad]: the
        transpose view of ``out`` ``[2, n_beams]`` (rows x and y; default an internal buffer: copy
        the result if you keep it)."""
        c, s = math.cos(theta), math.sin(theta)
        d = self._dirs if out is None else out
        tmp = self._tmp
        np.multiply(self._cos, c, out=d[0])
        d[0] -= np.multiply(self._sin, s, out=tmp)
        np.multiply(self._sin, c, out=d[1])
        d[1] += np.multiply(self._cos, s, out=tmp)
        return d.T

    def add_noise(self, r: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
        """Turns true first-hit distances ``r`` ``[n_beams]`` (``inf`` = no return; modified in
        place) into a reading: Gaussian noise from ``rng``, then clipped to the sensor's range, so
        that no return and hits beyond ``range_max`` read exactly ``range_max``."""
        if rng is not None and self.sigma > 0:
            noise = rng.standard_normal(out=self._tmp)  # the same draws as standard_normal(n_beams)
            _noisy_reading(r, noise, self.sigma, self.range_min, self.range_max)
        else:
            np.minimum(r, self.range_max, out=r)
            np.maximum(r, self.range_min, out=r)
        return r

    def true_ranges(self, scene: Scene, pose: np.ndarray) -> np.ndarray:
        """Noise-free first-hit distances ``[n_beams]`` [m], ``inf`` beyond ``range_max``."""
        return scene.cast(pose[:2], self.directions(pose[2]), self.range_max)

    def scan(self, scene: Scene, pose: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
        """A noisy scan ``[n_beams]`` [m] in ``[range_min, range_max]``; no-hit beams read ``range_max``.

        Noise is drawn from ``rng`` (the env's ``np_random``); ``rng=None`` gives the noise-free scan.
        """
        return self.add_noise(self.true_ranges(scene, pose), rng)


@njit(cache=True)
def _noisy_reading(r, noise, sigma, range_min, range_max):
    """In place: ``r ← max(min(r + σ·noise, range_max), range_min)``, and ``range_max`` where
    ``r > range_max`` (no return, or a hit out of range: no noise can bring it back in). One
    compiled pass instead of five numpy calls, with the same roundings (σ·noise, then the sum)."""
    for i in range(r.shape[0]):
        v = r[i]
        if v > range_max:
            r[i] = range_max
        else:
            v = v + noise[i] * sigma
            r[i] = max(min(v, range_max), range_min)
