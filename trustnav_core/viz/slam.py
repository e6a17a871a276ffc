"""Figures for chapter 6 (EKF-SLAM and D-optimality): consistency bands, f_D along an episode."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

__all__ = ["plot_consistency", "plot_episode_uncertainty"]


def plot_consistency(bands: dict[str, dict], title: str, axes=None):
    """Run-averaged NEES and NIS/dof per step against their 95 % chi-square bands.

    ``bands`` maps a label (e.g. ``"honest filter"``) to ``{"nees": chi2_band(...), "nis": chi2_band(...)}``.
    """
    if axes is None:
        _, axes = plt.subplots(1, 2, figsize=(10, 3.2))
    for label, b in bands.items():
        for ax, key, target in ((axes[0], "nees", 3.0), (axes[1], "nis", 1.0)):
            band = b[key]
            line, = ax.plot(band["step"], band["mean"], lw=1.2, label=f"{label} ({band['coverage']:.0%} inside)")
            ax.fill_between(band["step"], band["lower"], band["upper"], color="0.85", zorder=0)
            ax.axhline(target, color="0.4", lw=0.8, ls="--")
    axes[0].set_ylabel("mean pose NEES (dof 3)")
    axes[1].set_ylabel("Σ NIS / Σ dof")
    for ax in axes:
        ax.set_xlabel("step")
        ax.legend(fontsize=8)
    axes[0].set_title(title, fontsize=9, loc="left")
    plt.tight_layout()
    return axes


def plot_episode_uncertainty(steps, f_pose, f_full, n_landmarks, bonus: dict[str, np.ndarray]):
    """f_D of the pose block and of the full state along an episode, the number of mapped
    landmarks, and the bonus tanh(ζ / f_D) for several ζ."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.4))
    ax = axes[0]
    ax.semilogy(steps, f_pose, label="f_D(pose block, 3×3)")
    ax.semilogy(steps, f_full, label="f_D(full state, d = 3 + 2L)")
    ax.set_xlabel("step")
    ax.set_ylabel("f_D")
    ax2 = ax.twinx()
    ax2.step(steps, n_landmarks, color="0.5", lw=0.8, where="post")
    ax2.set_ylabel("mapped landmarks L", color="0.4")
    ax.legend(fontsize=8, loc="lower right")
    ax = axes[1]
    for label, b in bonus.items():
        ax.plot(steps, b, lw=1, label=label)
    ax.set_xlabel("step")
    ax.set_ylabel("bonus tanh(ζ / f_D)")
    ax.set_ylim(-0.02, 1.05)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig
