"""A depth-camera-like sensor: a 1D depth strip over a forward field of view, and its 2D image.

Book chapter 5, "A depth camera". The paper's robot fed depth-camera frames to its networks (§3;
Fig. 5 shows them under noise 0–0.3). In a 2D world a pinhole depth camera sees, in every image
column, the wall straight ahead of that column at *perpendicular* depth ``z = range · cos(α)``
(α the column's angle off the optical axis). :class:`DepthStrip` returns those ``width`` depths
normalised by ``depth_max``; :func:`depth_image` paints the strip into an ``height × width`` frame
(walls of height ``WALL_HEIGHT`` in front of a camera at ``CAMERA_HEIGHT``, the floor below), which
is what chapter 8 perturbs to redraw Fig. 5.
"""

from __future__ import annotations

import numpy as np

from trustnav_core.world.geometry import Scene
from trustnav_core.world.lidar import Lidar

__all__ = ["DEPTH_FOV", "DEPTH_WIDTH", "DEPTH_MAX", "DepthStrip", "depth_image"]

DEPTH_FOV = np.deg2rad(87.0)  # horizontal field of view of an Intel RealSense D435 [rad]
DEPTH_WIDTH = 64  # columns in the strip
DEPTH_MIN = 0.1  # minimum depth [m]
DEPTH_MAX = 3.5  # depth normalisation and cut-off [m] (same as the LiDAR's range)
DEPTH_SIGMA = 0.01  # depth noise standard deviation [m]
CAMERA_HEIGHT = 0.15  # camera above the floor [m]
WALL_HEIGHT = 0.5  # height of walls and obstacles [m]


class DepthStrip:
    """Perpendicular depths ``[width]`` over ``fov``, columns ordered left to right in the image."""

    def __init__(self, width: int = DEPTH_WIDTH, fov: float = DEPTH_FOV, sigma: float = DEPTH_SIGMA) -> None:
        if not (0 < fov < np.pi):
            raise ValueError(f"depth fov must be in (0, π) rad, got {fov}")
        # Pinhole columns are evenly spaced on the image plane, not in angle.
        half = np.tan(fov / 2)
        self.width = int(width)
        self.fov = float(fov)
        self.sigma = float(sigma)
        cols = np.linspace(half, -half, self.width)  # left (positive angle) to right
        self.alpha = np.arctan(cols)  # [width] rad off the optical axis
        # Ranges up to DEPTH_MAX / cos(α) still have depth <= DEPTH_MAX at the image's edge.
        self._lidar = Lidar(self.width, fov, 0.0, DEPTH_MAX / np.cos(fov / 2), 0.0, angles=self.alpha)

    def depths(self, scene: Scene, pose: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
        """Depths ``[width]`` [m] in ``[DEPTH_MIN, DEPTH_MAX]`` (``DEPTH_MAX`` where nothing is seen)."""
        r = self._lidar.true_ranges(scene, pose)
        z = r * np.cos(self.alpha)
        z[~np.isfinite(z)] = DEPTH_MAX
        if rng is not None and self.sigma > 0:
            z = z + self.sigma * rng.standard_normal(self.width)
        return np.clip(z, DEPTH_MIN, DEPTH_MAX)


def depth_image(strip: np.ndarray, height: int = 32, fov: float = DEPTH_FOV) -> np.ndarray:
    """Paints normalised depths ``strip`` ``[..., W]`` in [0, 1] into images ``[..., height, W]`` in [0, 1].

    Each pixel row looks up or down at angle φ (square pixels: the vertical field of view is
    ``fov · height / W``). A pixel shows the wall if the wall at that column's depth spans its ray,
    the floor where the ray meets the floor first, and 1 (far) otherwise.
    """
    strip = np.asarray(strip, dtype=np.float64)
    width = strip.shape[-1]
    f = (width / 2) / np.tan(fov / 2)  # focal length [pixels]
    v = (np.arange(height) - (height - 1) / 2)[:, None]  # pixel rows from the centre, down positive
    tan_phi = -v / f  # elevation of each row's ray
    z_wall = strip[..., None, :] * DEPTH_MAX  # [..., 1, W]
    y_at_wall = CAMERA_HEIGHT + tan_phi * z_wall  # height where the row ray meets the wall plane
    on_wall = (y_at_wall >= 0) & (y_at_wall <= WALL_HEIGHT)
    with np.errstate(divide="ignore"):
        z_floor = np.where(tan_phi < 0, CAMERA_HEIGHT / -tan_phi, np.inf)  # [height, 1]
    img = np.where(on_wall, z_wall, np.broadcast_to(z_floor, z_wall.shape[:-2] + (height, width)))
    return np.clip(img / DEPTH_MAX, 0.0, 1.0)
