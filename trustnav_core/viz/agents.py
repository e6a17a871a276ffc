"""Figures for chapter 7 (the agents): reward curves, action variance, greedy paths."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

__all__ = ["moving_average", "training_curves", "action_variance_curve", "greedy_paths", "episode_panels", "AGENT_STYLE"]

AGENT_STYLE = {"trust-nav": {"color": "tab:blue", "label": "Trust-Nav"},
               "det-nav": {"color": "tab:red", "label": "Det-Nav"}}


def moving_average(x, window: int) -> np.ndarray:
    """Trailing mean over ``window`` episodes (shorter at the start)."""
    x = np.asarray(x, dtype=np.float64)
    c = np.cumsum(np.r_[0.0, x])
    n = np.arange(1, len(x) + 1)
    lo = np.maximum(0, n - window)
    return (c[n] - c[lo]) / (n - lo)


def training_curves(runs: dict, window: int = 10, x: str = "env_steps"):
    """Fig. 3 style: cumulative and moving-average episode reward of each run.

    ``runs``: name → metrics DataFrame (``metrics.csv``); ``x``: "env_steps" or "episode".
    """
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.6))
    for name, df in runs.items():
        style = AGENT_STYLE.get(name, {"label": name})
        xs = df[x].to_numpy()
        axes[0].plot(xs, np.cumsum(df["reward"].to_numpy()), **style)
        axes[1].plot(xs, df["reward"].to_numpy(), color=style.get("color"), alpha=0.2, lw=0.8)
        axes[1].plot(xs, moving_average(df["reward"], window), **style)
    axes[0].set_title("cumulative reward", fontsize=10)
    axes[1].set_title(f"episode reward (faint) and its {window}-episode moving average", fontsize=10)
    for ax in axes:
        ax.set_xlabel("env steps" if x == "env_steps" else "episode")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_ylabel("Σ reward (Eq. 10)")
    fig.tight_layout()
    return fig


def action_variance_curve(df, window: int = 10, x: str = "env_steps", ax=None):
    """Mean tr Σ_a per training episode (Trust-Nav) with its moving average, log scale."""
    ax = ax or plt.subplots(figsize=(6, 3.2))[1]
    xs = df[x].to_numpy()
    v = df["mean_action_variance"].to_numpy()
    ax.semilogy(xs, v, ".", color="tab:blue", alpha=0.35, ms=3, label="per episode")
    ax.semilogy(xs, moving_average(v, window), color="tab:blue", label=f"{window}-episode average")
    ax.set_xlabel("env steps" if x == "env_steps" else "episode")
    ax.set_ylabel("mean tr Σ_a [prob²]")
    ax.set_title("Trust-Nav: action variance during training", fontsize=10)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    return ax


def episode_panels(runs: dict, panels: dict, x: str = "episode"):
    """One panel per training-log column, one line per run, against the episode (1-based) or, with
    ``x="env_steps"``, the env steps.

    ``runs``: name → metrics DataFrame (``metrics.csv``; a name without an agent style is its own
    label); ``panels``: column → ``(title, log scale?)``, e.g.
    ``{"steps": ("episode length [steps]", False), "kl": ("KL [nats]", True)}``.
    """
    fig, axes = plt.subplots(1, len(panels), figsize=(3.1 * len(panels), 3.0), squeeze=False)
    for ax, (column, (title, log)) in zip(axes[0], panels.items()):
        for name, df in runs.items():
            values = df[column].to_numpy(float)
            if log:
                values = np.where(values > 0, values, np.nan)  # Det-Nav's zero variance has no log
            xs = df["episode"].to_numpy() + 1 if x == "episode" else df[x].to_numpy()
            ax.plot(xs, values, lw=1.0, **AGENT_STYLE.get(name, {"label": name}))
        ax.set_yscale("log" if log else "linear")
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("episode" if x == "episode" else "env steps")
        ax.grid(alpha=0.3, which="both")
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    return fig


def greedy_paths(game_map, paths: dict, ax=None):
    """Greedy-evaluation paths (``name -> list of [T, 2] arrays``) on the map."""
    from trustnav_core.viz.world import plot_map

    ax = ax or plt.subplots(figsize=(5, 4.6))[1]
    plot_map(game_map, ax=ax, title="greedy episodes")
    for name, ps in paths.items():
        style = AGENT_STYLE.get(name, {"label": name})
        for i, p in enumerate(ps):
            ax.plot(p[:, 0], p[:, 1], color=style.get("color"), lw=0.8, alpha=0.8,
                    label=style["label"] if i == 0 else None)
            ax.plot(p[-1, 0], p[-1, 1], "o", color=style.get("color"), ms=4)
    ax.legend(fontsize=8, loc="upper right")
    return ax


def competence_strip(table, criterion: float, ax=None):
    """Per training seed, the fraction of driving test episodes of the best snapshot (filled) and of
    the last state (open), one column per agent, with the competence criterion as a line.
    ``table``: rows of ``competence.csv`` (a DataFrame)."""
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(6.5, 3.4))
    agents = list(dict.fromkeys(table["agent"]))
    rng = np.random.default_rng(0)
    for i, agent in enumerate(agents):
        g = table[table["agent"] == agent]
        style = AGENT_STYLE.get(agent, {"color": "tab:gray", "label": agent})
        jitter = rng.uniform(-0.12, 0.12, len(g))
        ax.scatter(i - 0.18 + jitter, g["driving"].astype(float), color=style["color"], s=22,
                   label=f"{style['label']}: best snapshot")
        ax.scatter(i + 0.18 + jitter, g["last_driving"].astype(float), facecolors="none", edgecolors=style["color"],
                   s=22, label=f"{style['label']}: last state")
    ax.axhline(criterion, color="k", lw=0.8, ls="--")
    ax.text(len(agents) - 0.5, criterion + 0.02, "criterion", ha="right", fontsize=8)
    ax.set_xticks(range(len(agents)), [AGENT_STYLE.get(a, {"label": a})["label"] for a in agents])
    ax.set_ylabel("driving episodes (of 20)")
    ax.set_ylim(-0.05, 1.05)
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.0, 0.5))
    ax.set_title("one point per training seed")
    return ax


def drive_animation(game_map, path, every: int = 15, trail: int = 60, dpi: int = 60) -> str:
    """An animation of one greedy episode: the robot's true path ``[T, 2]`` [m] on the map, one frame
    every ``every`` steps with the last ``trail`` steps drawn. Returns self-contained HTML (frames
    embedded as images, play controls in JavaScript): it plays offline, no video codec needed."""
    from matplotlib import animation

    from trustnav_core.viz.world import plot_map

    path = np.asarray(path, dtype=np.float64)
    fig, ax = plt.subplots(figsize=(4.2, 3.9), dpi=dpi)
    plot_map(game_map, ax=ax, title="one greedy episode")
    line, = ax.plot([], [], color="tab:blue", lw=1.2)
    dot, = ax.plot([], [], "o", color="tab:blue", ms=6)
    frames = list(range(0, len(path), every)) + [len(path) - 1]

    def draw(t):
        lo = max(0, t - trail)
        line.set_data(path[lo:t + 1, 0], path[lo:t + 1, 1])
        dot.set_data(path[t:t + 1, 0], path[t:t + 1, 1])
        ax.set_title(f"step {t} of {len(path) - 1}", fontsize=9)
        return line, dot

    anim = animation.FuncAnimation(fig, draw, frames=frames, interval=80, blit=False)
    html = anim.to_jshtml(default_mode="once")
    plt.close(fig)
    # matplotlib links its play-button icons from a CDN; the book's theme ships Font Awesome itself,
    # and a page must not load anything from the network
    import re

    return re.sub(r'<link[^>]+font-awesome[^>]+>', "", html)
