"""Figures of the robustness study (chapters 8–9): the paper's Figs. 3, 4, 5 and 6.

Colours follow the paper: Trust-Nav blue, Det-Nav red; in Fig. 6 solid lines are adversarial
(FGSM), dashed Gaussian noise; in Fig. 4 one colour per noise level, the same in every panel.
"""

from __future__ import annotations

import math

import matplotlib.pyplot as plt
import numpy as np

from trustnav_core.viz.agents import AGENT_STYLE, moving_average

__all__ = ["training_curves", "reward_panels", "observation_panels", "snr_panels", "level_colours", "linf_ball_corner"]

LABEL = {"trust-nav": "Trust-Nav", "det-nav": "Det-Nav"}
COLOUR = {"trust-nav": AGENT_STYLE["trust-nav"]["color"], "det-nav": AGENT_STYLE["det-nav"]["color"]}
PERT_LABEL = {"gaussian": "Gaussian noise (std)", "fgsm": "FGSM (ε)"}


def level_colours(levels) -> dict[float, tuple]:
    """One colour per level (viridis, low → high noise), shared by every panel."""
    levels = sorted(levels)
    cmap = plt.get_cmap("viridis")
    return {lv: cmap(i / max(len(levels) - 1, 1)) for i, lv in enumerate(levels)}


def training_curves(metrics: dict, window: int = 10):
    """Fig. 3: cumulative reward and its ``window``-episode moving average against the training
    episode, both agents (``metrics``: ``{(agent, seed): metrics DataFrame}``; one line per seed)."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.6))
    seen = set()
    for (agent, seed), m in sorted(metrics.items()):
        r = m["reward"].to_numpy(float)
        ep = m["episode"].to_numpy() + 1
        label = LABEL.get(agent, agent) if agent not in seen else None
        seen.add(agent)
        axes[0].plot(ep, np.cumsum(r), color=COLOUR.get(agent), lw=1.2, alpha=0.85, label=label)
        axes[1].plot(ep, moving_average(r, window), color=COLOUR.get(agent), lw=1.2, alpha=0.85, label=label)
    axes[0].set_title("cumulative reward", fontsize=10)
    axes[1].set_title(f"moving average of the episode reward ({window} episodes)", fontsize=10)
    for ax in axes:
        ax.set_xlabel("training episode")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_ylabel("Σ reward (Eq. 10)")
    n_seeds = len({s for _, s in metrics})
    fig.suptitle(f"Fig. 3 (ours): training, one line per training seed ({n_seeds} seed{'s' * (n_seeds > 1)})", fontsize=10)
    fig.tight_layout()
    return fig


def _running_mean_by_episode(g) -> tuple[np.ndarray, np.ndarray]:
    per_ep = g.groupby("episode")["reward"].mean().sort_index()
    x = per_ep.index.to_numpy() + 1
    return x, np.cumsum(per_ep.to_numpy(float)) / np.arange(1, len(per_ep) + 1)


def reward_panels(df):
    """Fig. 4 a–f: the running average of the episode reward over the evaluation episodes, one curve
    per level. (a) both agents under Gaussian noise (Trust-Nav solid, Det-Nav dashed), (b) Trust-Nav,
    (c) Det-Nav; (d)–(f) the same under FGSM. Training seeds are averaged per evaluation episode."""
    fig, axes = plt.subplots(2, 3, figsize=(14, 7), sharex=True)
    for row, pert in enumerate(("gaussian", "fgsm")):
        sub = df[df["perturbation"] == pert]
        colours = level_colours(sub["level"].unique())
        for col, agents in enumerate((("trust-nav", "det-nav"), ("trust-nav",), ("det-nav",))):
            ax = axes[row, col]
            for agent in agents:
                for level, g in sub[sub["agent"] == agent].groupby("level"):
                    x, y = _running_mean_by_episode(g)
                    ls = "--" if (agent == "det-nav" and len(agents) == 2) else "-"
                    ax.plot(x, y, ls, color=colours[level], lw=1.3,
                            label=f"{level:g}" if agent == agents[0] else None)
            letter = "abcdef"[row * 3 + col]
            who = "both (Trust-Nav solid, Det-Nav dashed)" if len(agents) == 2 else LABEL[agents[0]]
            ax.set_title(f"({letter}) {who}: {PERT_LABEL[pert]}", fontsize=9)
            ax.grid(alpha=0.3)
            if col == 0:
                ax.set_ylabel("average reward so far")
            if row == 1:
                ax.set_xlabel("evaluation episode")
            ax.legend(fontsize=7, title=PERT_LABEL[pert].split()[-1], title_fontsize=7, ncol=2)
    fig.suptitle("Fig. 4 (ours): average reward over the evaluation episodes per noise level", fontsize=10)
    fig.tight_layout()
    return fig


def observation_panels(examples: dict):
    """Fig. 5: LiDAR scans (top) and depth-camera views (bottom) at the noise stds of ``examples``
    (from :func:`trustnav_core.experiments.paper.observation_examples`)."""
    stds = examples["stds"]
    fig = plt.figure(figsize=(3.2 * len(stds), 6.2))
    angles = examples["angles"]
    for i, std in enumerate(stds):
        ax = fig.add_subplot(2, len(stds), i + 1, projection="polar")
        r = examples["lidar"][i] * examples["range_max"]
        ax.scatter(angles, r, s=2, color="tab:blue")
        ax.set_ylim(0, examples["range_max"])
        ax.set_theta_zero_location("N")
        ax.set_title(f"LiDAR, std {std:g}", fontsize=9)
        ax.tick_params(labelsize=6)
        ax2 = fig.add_subplot(2, len(stds), len(stds) + i + 1)
        ax2.imshow(examples["depth"][i], cmap="gray_r", vmin=0, vmax=1, aspect="auto")
        ax2.set_title(f"depth view, std {std:g}", fontsize=9)
        ax2.set_xticks([])
        ax2.set_yticks([])
    fig.suptitle("Fig. 5 (ours): observations under Gaussian noise (normalised units; forward is up / "
                 "the image centre; depth: bright = near)", fontsize=10)
    fig.tight_layout()
    return fig


def snr_panels(summary, first_significant: dict | None = None):
    """Fig. 6: against the SNR of each level (Eq. 20, frame average), (a) the average action
    variance minus the clean baseline, (b) max reward, (c) avg reward (± standard error over
    episodes). Blue Trust-Nav, red Det-Nav; solid FGSM, dashed Gaussian noise. A star marks the
    first level where the Wilcoxon test finds the variance increased (p < 0.01)."""
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    first_significant = first_significant or {}
    for agent in ("trust-nav", "det-nav"):
        for pert, ls in (("fgsm", "-"), ("gaussian", "--")):
            g = summary[(summary["agent"] == agent) & (summary["perturbation"] == pert)].sort_values("snr_db")
            if not len(g):
                continue
            x = g["snr_db"].to_numpy(float)
            kw = dict(color=COLOUR[agent], ls=ls, marker="o", ms=3.5, lw=1.3,
                      label=f"{LABEL[agent]}, {'adversarial' if pert == 'fgsm' else 'Gaussian'}")
            axes[0].plot(x, g["action_variance_minus_clean"], **kw)
            for ax, stat in ((axes[1], "max_reward"), (axes[2], "avg_reward")):
                se = g[f"{stat}_std"].to_numpy(float) / np.sqrt(g["episodes"].to_numpy(float))
                ax.errorbar(x, g[f"{stat}_mean"], yerr=np.where(np.isfinite(se), se, 0), capsize=2, **kw)
            star = first_significant.get((agent, pert))
            if star is not None:
                s = g[g["level"] == star]
                axes[0].plot(s["snr_db"], s["action_variance_minus_clean"], "*", color=COLOUR[agent], ms=16,
                             mec="k", mew=0.6, zorder=5)
    titles = ("(a) average action variance − clean [prob²]", "(b) max reward", "(c) average reward")
    for ax, t in zip(axes, titles):
        ax.set_xlabel("SNR [dB] (noise grows to the left)")
        ax.set_title(t, fontsize=10)
        ax.grid(alpha=0.3)
    axes[0].axhline(0, color="k", lw=0.6)
    axes[0].legend(fontsize=7)
    fig.suptitle("Fig. 6 (ours): uncertainty and reward against SNR; ★ = first level with a significant "
                 "variance increase (Wilcoxon, one-sided, p < 0.01)", fontsize=10)
    fig.tight_layout()
    return fig


def linf_ball_corner(grad=(1.0, 0.4), eps: float = 1.0, ax=None):
    """Eq. 19 in two dimensions: why FGSM's step lands on a corner of the ℓ∞ ball.

    Draws the ε-box ‖δ‖∞ ≤ ε, the level lines of the linearised change ∇ℓ·δ, the gradient
    ``grad [2]``, the sign step −ε sign(∇ℓ) (a corner: ∇ℓ·δ = −ε‖∇ℓ‖₁) and the steepest-descent
    step of the inscribed ℓ2 ball, −ε ∇ℓ/‖∇ℓ‖₂ (∇ℓ·δ = −ε‖∇ℓ‖₂, smaller in magnitude).
    """
    g = np.asarray(grad, dtype=np.float64)
    if ax is None:
        _, ax = plt.subplots(figsize=(5.2, 4.6))
    lim = 1.6 * eps
    u = np.linspace(-lim, lim, 201)
    U, V = np.meshgrid(u, u)
    levels = ax.contourf(U, V, g[0] * U + g[1] * V, levels=15, cmap="RdBu_r", alpha=0.35)
    ax.figure.colorbar(levels, ax=ax, shrink=0.8, label="∇ℓ·δ (first-order change of ℓ)")
    ax.add_patch(plt.Rectangle((-eps, -eps), 2 * eps, 2 * eps, fill=False, lw=1.6, color="k"))
    t = np.linspace(0, 2 * np.pi, 200)
    ax.plot(eps * np.cos(t), eps * np.sin(t), color="0.35", lw=1, ls=":")
    sign_step = -eps * np.sign(g)
    l2_step = -eps * g / np.linalg.norm(g)
    arrow = {"length_includes_head": True, "head_width": 0.06 * eps, "lw": 1.5}
    ax.arrow(0, 0, *(0.8 * eps * g / np.linalg.norm(g)), color="C2", **arrow)
    ax.arrow(0, 0, *sign_step, color="C3", **arrow)
    ax.arrow(0, 0, *l2_step, color="C0", **arrow)
    ax.annotate("∇ℓ", 0.85 * eps * g / np.linalg.norm(g), color="C2")
    ax.annotate(f"−ε sign(∇ℓ): ∇ℓ·δ = −ε‖∇ℓ‖₁ = {g @ sign_step:.2f}", sign_step, xytext=(-lim * 0.98, -lim * 0.9),
                color="C3", fontsize=8)
    ax.annotate(f"−ε ∇ℓ/‖∇ℓ‖₂: ∇ℓ·δ = −ε‖∇ℓ‖₂ = {g @ l2_step:.2f}", l2_step, xytext=(-lim * 0.98, lim * 0.85),
                color="C0", fontsize=8)
    ax.plot(*sign_step, "o", color="C3")
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_aspect("equal")
    ax.set_xlabel("δ₁")
    ax.set_ylabel("δ₂")
    ax.set_title(f"ℓ∞ ball ‖δ‖∞ ≤ ε = {eps:g} (square) and ℓ2 ball (dotted)", fontsize=9, loc="left")
    return ax

