"""Figures for chapter 5 (the world): maps, scans, frame strips, depth images."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

__all__ = ["plot_map", "plot_scan", "frame_strip", "depth_figure"]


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
