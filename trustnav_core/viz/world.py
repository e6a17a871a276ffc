"""Figures for chapter 5 (the world): maps, scans, the robot with its beams and EKF ellipse, frame strips, depth images."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

__all__ = ["plot_map", "plot_scan", "frame_strip", "depth_figure", "robot_view"]


def plot_map(m, ax=None, title: str | None = None, starts: bool = False):
    """Walls, poles and landmarks (id labels) of a :class:`~trustnav_core.world.maps.Map`."""
    ax = ax or plt.gca()
    for a, b in m.segments:
        ax.plot([a[0], b[0]], [a[1], b[1]], color="0.15", lw=2)
    for x, y, r in m.poles:
        ax.add_patch(plt.Circle((x, y), r, color="0.15"))
    ax.plot(m.landmarks[:, 0], m.landmarks[:, 1], "x", color="tab:blue", ms=5, label="landmarks")
    if starts:
        ax.plot(m.starts[:, 0], m.starts[:, 1], ".", color="tab:green", ms=3, label="start positions")
    ax.set_aspect("equal")
    ax.set_title(title or f"{m.name}: {len(m.segments)} walls, {len(m.poles)} poles, {len(m.landmarks)} landmarks", fontsize=9)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    return ax


def plot_scan(ranges: np.ndarray, angles: np.ndarray, ax=None, label: str | None = None, **kw):
    """A scan in the robot frame (x forward, y left), one dot per beam."""
    ax = ax or plt.gca()
    ax.plot(ranges * np.cos(angles), ranges * np.sin(angles), ".", ms=2, label=label, **kw)
    ax.plot([0], [0], "^", color="tab:green", ms=8)
    ax.set_aspect("equal")
    ax.set_xlabel("forward [m]")
    ax.set_ylabel("left [m]")
    return ax


def frame_strip(frames: list[np.ndarray], titles: list[str] | None = None, width: float = 3.2):
    """A row of rendered frames."""
    fig, axes = plt.subplots(1, len(frames), figsize=(width * len(frames), width))
    for i, (ax, f) in enumerate(zip(np.atleast_1d(axes), frames)):
        ax.imshow(f)
        ax.set_axis_off()
        if titles:
            ax.set_title(titles[i], fontsize=9)
    fig.tight_layout()
    return fig


def depth_figure(images: list[np.ndarray], titles: list[str]):
    """Depth images side by side (near = dark), as in the paper's Fig. 5."""
    fig, axes = plt.subplots(1, len(images), figsize=(2.6 * len(images), 2.2))
    for ax, img, t in zip(np.atleast_1d(axes), images, titles):
        ax.imshow(img, cmap="gray", vmin=0, vmax=1, interpolation="nearest")
        ax.set_title(t, fontsize=9)
        ax.set_axis_off()
    fig.tight_layout()
    return fig


def _covariance_ellipse(ax, center, cov_xy: np.ndarray, n_sigma: float, **kw):
    """The ``n_sigma`` contour of a 2-D Gaussian with covariance ``cov_xy [2, 2]`` (metres²)."""
    from matplotlib.patches import Ellipse

    eigval, eigvec = np.linalg.eigh(cov_xy)
    angle = np.degrees(np.arctan2(eigvec[1, 1], eigvec[0, 1]))  # direction of the major axis
    width, height = 2 * n_sigma * np.sqrt(np.maximum(eigval[::-1], 0.0))
    ax.add_patch(Ellipse(center, width, height, angle=angle, fill=False, **kw))


def robot_view(m, pose: np.ndarray, ranges: np.ndarray, angles: np.ndarray, pose_estimate: np.ndarray,
               pose_cov: np.ndarray, radius: float, max_range: float = 3.5, every: int = 6, zoom: float = 0.25):
    """The robot in its map with its LiDAR beams, and a zoom on its EKF pose estimate.

    ``pose``, ``pose_estimate``: (x [m], y [m], θ [rad]); ``ranges [n_beams]`` in metres at
    ``angles [n_beams]`` (robot frame), ``max_range`` [m] the reading of a beam that hits nothing;
    ``pose_cov [3, 3]`` the EKF pose covariance; ``radius`` [m] the robot's. Left: the map,
    every ``every``-th beam from the robot to its return, the robot disc and its heading. Right:
    a ``zoom``-metre window around the robot with the true pose, the estimate and its 1σ, 2σ and 3σ
    position ellipses (the x–y block of ``pose_cov``).
    """
    fig, (ax, az) = plt.subplots(1, 2, figsize=(10, 4.4), gridspec_kw={"width_ratios": [1.6, 1]})
    plot_map(m, ax=ax)
    x, y, th = pose
    world = th + angles[::every]
    r = ranges[::every]
    hits = np.stack([x + r * np.cos(world), y + r * np.sin(world)], -1)
    returned = r < max_range  # a beam that sees nothing reads max_range: drawn, without a return
    for hx, hy in hits:
        ax.plot([x, hx], [y, hy], color="tab:red", lw=0.5, alpha=0.5)
    ax.plot(hits[returned, 0], hits[returned, 1], ".", color="tab:red", ms=3, label=f"LiDAR returns (every {every}th beam)")
    ax.add_patch(plt.Circle((x, y), radius, color="tab:green", alpha=0.5))
    az.add_patch(plt.Circle((x, y), radius, fill=False, color="tab:green", lw=1.5, label="robot (true pose)"))
    az.plot([x, x + radius * np.cos(th)], [y, y + radius * np.sin(th)], color="tab:green", lw=1.5)
    ax.legend(fontsize=7, loc="upper right")
    ax.set_title("the robot, its LiDAR beams and their returns", fontsize=9)
    ex, ey = pose_estimate[:2]
    for k, alpha in ((1, 1.0), (2, 0.6), (3, 0.35)):
        _covariance_ellipse(az, (ex, ey), pose_cov[:2, :2], k, color="tab:blue", alpha=alpha, lw=1.2,
                            label=f"{k}σ" if k in (1, 3) else None)
    az.plot([x], [y], "+", color="tab:green", ms=10, label="true position")
    az.plot([ex], [ey], "x", color="tab:blue", ms=7, label="EKF estimate")
    az.set_xlim(x - zoom / 2, x + zoom / 2)
    az.set_ylim(y - zoom / 2, y + zoom / 2)
    az.set_aspect("equal")
    sd = np.sqrt(np.diag(pose_cov))
    az.set_title(f"EKF pose: σ_x = {100 * sd[0]:.1f} cm, σ_y = {100 * sd[1]:.1f} cm, σ_θ = {np.degrees(sd[2]):.1f}°",
                 fontsize=9)
    az.set_xlabel("x [m]")
    az.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    return fig
