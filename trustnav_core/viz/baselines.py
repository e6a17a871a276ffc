"""Figures of chapter 10b: the attack audit (FGSM vs PGD vs EOT) and the four agents' rewards."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

__all__ = ["AGENT_COLOUR", "AGENT_NAME", "audit_panels", "reward_bars"]

AGENT_NAME = {"trust-nav": "Trust-Nav", "det-nav": "Det-Nav", "bbb": "BBB", "mc-dropout": "MC dropout"}
AGENT_COLOUR = {"trust-nav": "tab:blue", "det-nav": "tab:red", "bbb": "tab:green", "mc-dropout": "tab:purple"}
ATTACK_STYLE = {"fgsm": dict(ls="-", marker="o"), "pgd": dict(ls="--", marker="s"),
                "eot-fgsm": dict(ls=":", marker="^"), "eot-pgd": dict(ls="-.", marker="v")}


def audit_panels(audit):
    """Two panels from :func:`~trustnav_core.experiments.evaluate.attack_audit` rows of several agents:
    the drop of the clean action's ℓ_t and the action-flip rate against ε, one colour per agent,
    one line style per attack (dotted grey: a sampled policy's clean-vs-clean flip floor)."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
    for (agent, attack), g in audit.groupby(["agent", "attack"], sort=False):
        g = g.sort_values("eps")
        kw = dict(color=AGENT_COLOUR.get(agent, "k"), label=f"{AGENT_NAME.get(agent, agent)} {attack}",
                  **ATTACK_STYLE.get(attack, {}))
        axes[0].plot(g["eps"], g["drop"], **kw)
        axes[1].plot(g["eps"], g["flip_rate"], **kw)
    for agent, g in audit.groupby("agent", sort=False):
        if (g["flip_floor"] > 0).any():
            axes[1].axhline(g["flip_floor"].iloc[0], color=AGENT_COLOUR.get(agent, "k"), ls=":", lw=0.8)
    axes[0].set(xscale="log", yscale="log", xlabel="ε", ylabel="drop of ℓ_t(s; a_clean) [nats]",
                title="how far the attack lowers the clean action's objective")
    axes[1].set(xscale="log", xlabel="ε", ylabel="share of frames whose action flips", ylim=(-0.02, 1.02),
                title="how often the greedy action changes")
    axes[1].legend(fontsize=7, ncol=2, loc="upper left")
    fig.tight_layout()
    return fig


def reward_bars(summary, conditions):
    """Mean episode return ± std over episodes per agent for each ``(perturbation, level)`` of
    ``conditions``, from :func:`~trustnav_core.experiments.paper.condition_summary` rows."""
    agents = [a for a in AGENT_NAME if a in set(summary["agent"])]
    fig, ax = plt.subplots(figsize=(11, 3.6))
    width = 0.8 / max(len(agents), 1)
    x = np.arange(len(conditions))
    for i, a in enumerate(agents):
        means, sds = [], []
        for pert, level in conditions:
            r = summary[(summary["agent"] == a) & (summary["perturbation"] == pert) & (summary["level"] == level)]
            means.append(r["avg_reward_mean"].iloc[0] if len(r) else np.nan)
            sds.append(r["avg_reward_std"].iloc[0] if len(r) else np.nan)
        ax.bar(x + (i - (len(agents) - 1) / 2) * width, means, width, yerr=sds, capsize=2,
               color=AGENT_COLOUR[a], label=AGENT_NAME[a])
    ax.set_xticks(x, ["clean" if p == "none" else f"{p} {lv:g}" for p, lv in conditions], rotation=20)
    ax.set(ylabel="episode return (Eq. 10)", title="mean ± std over evaluation episodes")
    ax.axhline(0, color="k", lw=0.5)
    ax.legend(fontsize=8, ncol=4)
    fig.tight_layout()
    return fig
