"""Figures of the decisive study (book chapter 9), in the style of Agarwal et al. (NeurIPS 2021):
IQM curves with CI bands, performance profiles with bootstrap bands, a P(improvement) forest plot.

Inputs are the DataFrames of :mod:`trustnav_core.experiments.study` (``iqm_curves``,
``profiles``, ``compare_arms``). Colours: Trust-Nav blue, Det-Nav red (as chapters 7–9), the
control arm purple.
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from trustnav_core.viz.agents import AGENT_STYLE

__all__ = ["ARM_COLOUR", "KIND_LABEL", "iqm_curves_figure", "profiles_figure", "poi_forest"]

ARM_COLOUR = {"trust-nav": AGENT_STYLE["trust-nav"]["color"], "det-nav": AGENT_STYLE["det-nav"]["color"],
              "det-nav-gauss": "tab:purple"}
ARM_SHORT = {"trust-nav": "Trust-Nav", "det-nav": "Det-Nav", "det-nav-gauss": "control"}
KIND_LABEL = {"gaussian": "Gaussian noise σ (×3.5 m)", "fgsm": "FGSM, own objective ε (Eq. 19)",
              "fgsm-common": "FGSM, common objective ε", "pgd-common": "PGD-10, common objective ε"}


def iqm_curves_figure(curves):
    """One panel per perturbation kind: IQM of the per-seed normalised score against the level
    (clean first; levels evenly spaced, labelled), one line per arm with its 95 % bootstrap band."""
    kinds = [k for k in KIND_LABEL if k in set(curves["perturbation"])] + \
        sorted(set(curves["perturbation"]) - set(KIND_LABEL))
    fig, axes = plt.subplots(1, len(kinds), figsize=(3.6 * len(kinds), 3.4), sharey=True, squeeze=False)
    for ax, kind in zip(axes[0], kinds):
        sub = curves[curves["perturbation"] == kind]
        levels = sorted(sub["level"].unique())
        pos = {lv: i for i, lv in enumerate(levels)}
        for agent, g in sub.groupby("agent", sort=False):
            g = g.sort_values("level")
            x = [pos[lv] for lv in g["level"]]
            _band(ax, x, g["iqm"], g, agent, g["n"].max(), "o-")
        ax.set_xticks(range(len(levels)), ["clean" if lv == 0 else f"{lv:g}" for lv in levels], rotation=45, fontsize=8)
        ax.set_title(KIND_LABEL.get(kind, kind), fontsize=9)
        ax.axhline(0, color="0.5", lw=0.8, ls=":")
    return _finish(fig, axes, "IQM of normalised score\n(random 0, reference 1)")


def _band(ax, x, y, g, agent, n, style="-"):
    """One arm's line with its bootstrap band (columns ``lo``, ``hi`` of ``g``)."""
    c = ARM_COLOUR.get(agent)
    ax.plot(x, y, style, color=c, lw=1.5, ms=3.5, label=f"{ARM_SHORT.get(agent, agent)} (n={n})")
    ax.fill_between(x, g["lo"], g["hi"], color=c, alpha=0.18, lw=0)


def _finish(fig, axes, ylabel):
    for ax in axes[0]:
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel(ylabel)
    axes[0][0].legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    return fig


def profiles_figure(profiles):
    """One panel per condition: fraction of seeds with normalised score > τ against τ, per arm, with
    its 95 % stratified-bootstrap band (Agarwal et al.'s performance profiles)."""
    conds = list(dict.fromkeys(profiles["condition"]))
    fig, axes = plt.subplots(1, len(conds), figsize=(3.2 * len(conds), 3.2), sharey=True, squeeze=False)
    for ax, cond in zip(axes[0], conds):
        for agent, g in profiles[profiles["condition"] == cond].groupby("agent", sort=False):
            _band(ax, g["tau"], g["fraction"], g, agent, g["n"].iloc[0])
        ax.set_title(cond, fontsize=9)
        ax.set_xlabel("normalised score τ")
    return _finish(fig, axes, "fraction of seeds with score > τ")


def poi_forest(comparisons):
    """Forest plot: P(X degrades less than Y) with its 95 % CI, one row per (comparison, endpoint);
    0.5 (no difference) dashed. Rows without an estimate (too few seeds) are left out."""
    c = comparisons.dropna(subset=["poi"]).reset_index(drop=True)
    fig, ax = plt.subplots(figsize=(7.5, 0.32 * max(len(c), 1) + 1.2))
    y = np.arange(len(c))[::-1]
    for yi, (_, r) in zip(y, c.iterrows()):
        colour = ARM_COLOUR.get(r["x"], "k")
        ax.errorbar(r["poi"], yi, xerr=[[r["poi"] - r["poi_lo"]], [r["poi_hi"] - r["poi"]]], fmt="o", color=colour,
                    ms=4, capsize=2, mfc=colour if r["tier"] == "primary" else "white")
    ax.set_yticks(y, [f"{ARM_SHORT.get(r['x'], r['x'])} vs {ARM_SHORT.get(r['y'], r['y'])} · {r['endpoint']} ({r['perturbation']})"
                      for _, r in c.iterrows()], fontsize=8)
    ax.axvline(0.5, color="0.4", ls="--", lw=1)
    ax.set_xlim(0, 1)
    ax.set_xlabel("P(first arm degrades less than second), 95 % bootstrap CI  (filled: primary endpoints)")
    ax.grid(alpha=0.3, axis="x")
    fig.tight_layout()
    return fig
