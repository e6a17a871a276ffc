"""Figures for chapter 6 (EKF-SLAM and D-optimality): the pose ellipse along a trajectory,
consistency bands, f_D along an episode."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

__all__ = ["plot_trajectory_ellipses", "plot_consistency", "plot_episode_uncertainty"]

ELLIPSE_SIGMAS = 3.0  # the drawn ellipse is the 3σ contour of the position covariance


def plot_trajectory_ellipses(true_xy, est_xy, pos_covs, n_visible, landmarks, segments=None,
                             every: int = 25, exaggerate: float = 10.0):
    """The EKF's position uncertainty along one episode.

    Left: the true path and the estimate in the map [m], with the 3σ ellipse of the 2×2 position
    covariance every ``every`` steps, magnified ``exaggerate`` times (they are millimetres wide).
    Right: the ellipse's semi-axes √λ_max, √λ_min [mm] per step against the number of landmarks in view.
    ``true_xy, est_xy [T, 2]``, ``pos_covs [T, 2, 2]`` [m²], ``n_visible [T]``, ``landmarks [L, 2]``,
    ``segments [S, 2, 2]`` (walls, optional).
    """
    from matplotlib.patches import Ellipse

    true_xy, est_xy, pos_covs = np.asarray(true_xy), np.asarray(est_xy), np.asarray(pos_covs)
    lam, vec = np.linalg.eigh(pos_covs)  # ascending eigenvalues [T, 2], eigenvectors [T, 2, 2]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), gridspec_kw={"width_ratios": [1.1, 1]})
    ax = axes[0]
    if segments is not None:
        for (x0, y0), (x1, y1) in np.asarray(segments):
            ax.plot([x0, x1], [y0, y1], color="0.3", lw=1)
    ax.plot(*np.asarray(landmarks).T, "x", color="0.55", ms=4, label="landmarks")
    ax.plot(*true_xy.T, color="k", lw=0.8, label="true path")
    ax.plot(*est_xy.T, color="C0", lw=0.8, ls="--", label="EKF estimate")
    for t in range(0, len(est_xy), every):
        angle = np.degrees(np.arctan2(vec[t, 1, 1], vec[t, 0, 1]))
        w, h = 2 * ELLIPSE_SIGMAS * exaggerate * np.sqrt(lam[t, ::-1])
        ax.add_patch(Ellipse(est_xy[t], w, h, angle=angle, fill=False, color="C3", lw=1))
    ax.set_aspect("equal")
    ax.set_title(f"{ELLIPSE_SIGMAS:g}σ position ellipse every {every} steps, ×{exaggerate:g}", fontsize=9, loc="left")
    ax.legend(fontsize=7, loc="upper right")
    ax = axes[1]
    steps = np.arange(len(lam))
    ax.plot(steps, 1e3 * np.sqrt(lam[:, 1]), color="C3", label="major semi-axis √λ_max")
    ax.plot(steps, 1e3 * np.sqrt(lam[:, 0]), color="C3", ls=":", label="minor semi-axis √λ_min")
    ax.set_xlabel("step")
    ax.set_ylabel("position σ [mm]")
    ax.legend(fontsize=8, loc="upper left")
    ax2 = ax.twinx()
    ax2.step(steps, n_visible, color="0.6", lw=0.8, where="post")
    ax2.set_ylabel("landmarks in view", color="0.45")
    fig.tight_layout()
    return fig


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
