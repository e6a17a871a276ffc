"""``rgb_array`` frames of :class:`~trustnav_core.world.env.TurtleBotEnv`, drawn with PIL (no matplotlib per frame).

A frame shows the map (walls, poles, true landmarks as grey crosses), the LiDAR rays (every
``RAY_STRIDE``-th beam, red), the robot (true pose, green disc with a heading tick), the true
(green) and estimated (blue) trajectories, the EKF pose estimate with its 3σ position ellipse, and
the mapped landmarks (blue dots) with their 3σ covariance ellipses. Landmarks seen this step are
ringed in orange.
"""

from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw

__all__ = ["render_frame", "FRAME_SIZE"]

FRAME_SIZE = 480  # frame side [pixels]
RAY_STRIDE = 4  # draw every 4th beam
ELLIPSE_SIGMA = 3.0  # ellipses at 3 standard deviations
ELLIPSE_POINTS = 24  # polygon vertices per ellipse

_WALL = (40, 40, 40)
_RAY = (235, 120, 120)
_TRUE = (30, 150, 60)
_EST = (40, 90, 220)
_LANDMARK = (150, 150, 150)
_SEEN = (255, 150, 0)
_CIRCLE = np.stack([np.cos(np.linspace(0, 2 * np.pi, ELLIPSE_POINTS)), np.sin(np.linspace(0, 2 * np.pi, ELLIPSE_POINTS))])


def _ellipse(mean: np.ndarray, cov: np.ndarray, to_px) -> list[tuple[float, float]]:
    vals, vecs = np.linalg.eigh(0.5 * (cov + cov.T))
    pts = mean[:, None] + vecs @ (ELLIPSE_SIGMA * np.sqrt(np.maximum(vals, 0.0))[:, None] * _CIRCLE)
    return [to_px(p) for p in pts.T]


def render_frame(env, size: int = FRAME_SIZE) -> np.ndarray:
    """The current state of ``env`` (a reset ``TurtleBotEnv``) as an ``[size, size, 3]`` uint8 image."""
    m = env.map
    if m is None:
        raise RuntimeError("reset() the env before rendering")
    xmin, ymin, xmax, ymax = m.bounds
    span = max(xmax - xmin, ymax - ymin) * 1.08
    cx, cy = (xmin + xmax) / 2, (ymin + ymax) / 2
    scale = size / span

    def to_px(p) -> tuple[float, float]:
        return ((p[0] - cx) * scale + size / 2, size / 2 - (p[1] - cy) * scale)

    img = Image.new("RGB", (size, size), (255, 255, 255))
    draw = ImageDraw.Draw(img)
    pose = env.physics.pose
    # LiDAR rays from the true pose (what the sensor saw).
    if env.depth is None and env._last_ranges is not None:
        dirs = env.lidar.directions(pose[2])
        ranges = env._last_ranges
        for i in range(0, env.lidar.n_beams, RAY_STRIDE):
            end = pose[:2] + ranges[i] * dirs[i]
            draw.line([to_px(pose), to_px(end)], fill=_RAY, width=1)
    for a, b in m.segments:
        draw.line([to_px(a), to_px(b)], fill=_WALL, width=3)
    for x, y, r in m.poles:
        (u0, v0), (u1, v1) = to_px((x - r, y + r)), to_px((x + r, y - r))
        draw.ellipse([u0, v0, u1, v1], fill=_WALL)
    for x, y in m.landmarks:
        u, v = to_px((x, y))
        draw.line([(u - 3, v - 3), (u + 3, v + 3)], fill=_LANDMARK, width=1)
        draw.line([(u - 3, v + 3), (u + 3, v - 3)], fill=_LANDMARK, width=1)
    for idx in env._visible:
        u, v = to_px(m.landmarks[idx])
        draw.ellipse([u - 5, v - 5, u + 5, v + 5], outline=_SEEN, width=1)
    # Trajectories.
    if len(env._trajectory) > 1:
        draw.line([to_px(p) for p in env._trajectory], fill=_TRUE, width=2)
        draw.line([to_px(p) for p in env._estimates], fill=_EST, width=1)
    # Mapped landmarks with their covariance ellipses.
    ids, pos, cov = env.slam.landmark_estimates()
    for p, c in zip(pos, cov):
        draw.polygon(_ellipse(p, c, to_px), outline=_EST)
        u, v = to_px(p)
        draw.ellipse([u - 2, v - 2, u + 2, v + 2], fill=_EST)
    # Robot: true footprint and heading, estimated pose with its position ellipse.
    from trustnav_core.world.robot import RADIUS

    u, v = to_px(pose)
    r = RADIUS * scale
    draw.ellipse([u - r, v - r, u + r, v + r], outline=_TRUE, width=2)
    tip = to_px(pose[:2] + RADIUS * np.array([np.cos(pose[2]), np.sin(pose[2])]))
    draw.line([(u, v), tip], fill=_TRUE, width=2)
    est = env.slam.pose
    draw.polygon(_ellipse(est[:2], env.slam.P[:2, :2], to_px), outline=_EST)
    tip = to_px(est[:2] + RADIUS * np.array([np.cos(est[2]), np.sin(est[2])]))
    draw.line([to_px(est), tip], fill=_EST, width=1)
    return np.asarray(img, dtype=np.uint8)
