"""Figures for chapter 7c (active SLAM): the bonus along scripted episodes, the three arms' trajectories
with their EKF ellipses, and the per-arm measures with their intervals."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

__all__ = ["ARM_COLOR", "plot_bonus_distribution", "plot_arm_trajectories", "plot_arm_measures"]

ARM_COLOR = {"none": "tab:gray", "eq10": "tab:red", "info-gain": "tab:blue"}
ELLIPSE_SIGMAS = 3.0  # drawn ellipses are 3σ contours


def _ellipse(ax, centre, cov2, scale: float = 1.0, **kw):
    from matplotlib.patches import Ellipse

    lam, vec = np.linalg.eigh(np.asarray(cov2, dtype=np.float64))
    lam = np.clip(lam, 0.0, None)
    angle = np.degrees(np.arctan2(vec[1, 1], vec[0, 1]))
    w, h = 2 * ELLIPSE_SIGMAS * scale * np.sqrt(lam[::-1])
    ax.add_patch(Ellipse(centre, w, h, angle=angle, fill=False, **kw))


def plot_bonus_distribution(f_d: np.ndarray, zetas: dict, joins: np.ndarray | None = None, steps=None, episode=None):
    """Left: histogram of the full-state f_D over all steps (log axis) with the candidate ζ marked.
    Right: tanh(ζ/f_D) along one episode (``episode``: ``(f_d [T], n_landmarks [T])``) for each ζ.
    ``f_d [N]`` pooled steps; ``zetas`` ``{label: ζ}``."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.6))
    ax = axes[0]
    bins = np.logspace(np.log10(f_d.min()), np.log10(f_d.max()), 40)
    ax.hist(f_d, bins=bins, color="0.6")
    for (label, z), c in zip(zetas.items(), ("tab:orange", "tab:red", "tab:purple")):
        ax.axvline(z, color=c, ls="--", label=label)
    ax.set_xscale("log")
    ax.set_xlabel("full-state f_D (Eq. 1)")
    ax.set_ylabel("steps")
    ax.legend(fontsize=8)
    ax.set_title("f_D over scripted room episodes")
    ax = axes[1]
    if episode is not None:
        fd_ep, n_lm = episode
        t = np.arange(len(fd_ep))
        for (label, z), c in zip(zetas.items(), ("tab:orange", "tab:red", "tab:purple")):
            ax.plot(t, np.tanh(z / fd_ep), color=c, label=label)
        for k in np.flatnonzero(np.diff(n_lm) > 0):
            ax.axvline(k + 1, color="0.85", lw=0.8, zorder=0)
        ax.set_xlabel("step (grey: a landmark is mapped)")
        ax.set_ylabel("bonus tanh(ζ / f_D)")
        ax.set_ylim(0, 1.02)
        ax.set_title("the bonus along one episode")
    fig.tight_layout()
    return fig


def plot_arm_trajectories(trajectories: dict, labels: dict | None = None, every: int = 50, exaggerate: float = 10.0):
    """One panel per arm: walls and poles, the true path (solid) and the EKF estimate (dashed), the 3σ
    position ellipse every ``every`` steps magnified ``exaggerate``×, the true landmarks (×: never
    mapped, +: mapped) and the final landmark estimates with their 3σ ellipses (same magnification).
    ``trajectories`` ``{arm: dict}`` as written by the experiment (``pose``, ``estimate``, ``pose_cov``,
    ``landmarks``, ``landmark_ids``, ``landmark_estimates``, ``landmark_covs``, ``segments``, ``poles``)."""
    arms = list(trajectories)
    fig, axes = plt.subplots(1, len(arms), figsize=(4.2 * len(arms), 4.4), squeeze=False)
    for ax, arm in zip(axes[0], arms):
        t = trajectories[arm]
        color = ARM_COLOR.get(arm, "k")
        for s in np.asarray(t["segments"]):
            ax.plot(s[:, 0], s[:, 1], color="k", lw=1.5)
        for x, y, r in np.asarray(t["poles"]).reshape(-1, 3):
            ax.add_patch(plt.Circle((x, y), r, color="k"))
        pose, est, cov = np.asarray(t["pose"]), np.asarray(t["estimate"]), np.asarray(t["pose_cov"])
        ax.plot(pose[:, 0], pose[:, 1], color=color, lw=1.4, label="true path")
        ax.plot(est[:, 0], est[:, 1], color=color, lw=1.0, ls="--", label="EKF estimate")
        for k in range(0, len(pose), every):
            _ellipse(ax, est[k, :2], cov[k, :2, :2], exaggerate, color=color, lw=0.8)
        lm = np.asarray(t["landmarks"])
        ids = np.asarray(t.get("landmark_ids", []), dtype=int)
        mapped = np.zeros(len(lm), dtype=bool)
        mapped[ids] = True
        ax.scatter(lm[~mapped, 0], lm[~mapped, 1], marker="x", color="0.5", s=25, label="landmark, not mapped")
        ax.scatter(lm[mapped, 0], lm[mapped, 1], marker="+", color="k", s=30, label="landmark, mapped")
        for p, c in zip(np.asarray(t.get("landmark_estimates", [])), np.asarray(t.get("landmark_covs", []))):
            _ellipse(ax, p, c, exaggerate, color="tab:green", lw=0.7)
        ax.plot(pose[0, 0], pose[0, 1], "o", color=color, ms=5)
        x0, y0, x1, y1 = t.get("bounds", (0, 0, 6, 6))
        ax.set_xlim(x0 - 0.2, x1 + 0.2)
        ax.set_ylim(y0 - 0.2, y1 + 0.2)
        ax.set_aspect("equal")
        title = (labels or {}).get(arm, arm)
        ax.set_title(f"{title}\n{len(ids)} of {len(lm)} landmarks mapped, {len(pose) - 1} steps", fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    axes[0][0].legend(fontsize=7, loc="lower left")
    fig.suptitle(f"greedy test episode 0 of one seed per arm (ellipses: 3σ, ×{exaggerate:g})", fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.93))
    return fig


def plot_arm_measures(summary, measures: list, labels: dict, arm_labels: dict, seeds_df=None):
    """One small panel per measure: each arm's IQM across seeds with its 95 % bootstrap interval, and
    (``seeds_df``) the per-seed values as dots. ``summary``: rows ``measure, arm, iqm, lo, hi``."""
    fig, axes = plt.subplots(1, len(measures), figsize=(2.6 * len(measures), 3.2), squeeze=False)
    for ax, m in zip(axes[0], measures):
        rows = summary[summary["measure"] == m]
        for i, (_, r) in enumerate(rows.iterrows()):
            c = ARM_COLOR.get(r["arm"], "k")
            ax.errorbar([i], [r["iqm"]], yerr=[[r["iqm"] - r["lo"]], [r["hi"] - r["iqm"]]], fmt="o", color=c,
                        capsize=4, ms=6)
            if seeds_df is not None:
                v = seeds_df.loc[seeds_df["arm"] == r["arm"], m].to_numpy(dtype=float)
                jitter = np.linspace(-0.15, 0.15, len(v)) if len(v) > 1 else np.zeros(len(v))
                ax.scatter(i + 0.3 + jitter * 0.5, v, s=8, color=c, alpha=0.5)
        ax.set_xticks(range(len(rows)))
        ax.set_xticklabels([arm_labels.get(a, a) for a in rows["arm"]], rotation=30, ha="right", fontsize=8)
        ax.set_title(labels.get(m, m), fontsize=9)
        ax.set_xlim(-0.5, len(rows) - 0.2)
    fig.tight_layout()
    return fig
