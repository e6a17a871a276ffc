"""Figures for book chapter 10 (better moment rules, structured covariance). Matplotlib only."""

from __future__ import annotations

import numpy as np

RULE_STYLE = {  # one colour and marker per rule across every figure of the chapter
    "taylor": ("C0", "o"), "unscented": ("C1", "s"), "unscented-joint": ("C2", "^"),
    "exact-relu": ("C3", "D"), "exact-relu-linear": ("C4", "v"),
}
MODE_STYLE = {"diag": ("C0", "o"), "channel": ("C1", "s"), "full": ("k", "x")}


def _plt():
    import matplotlib.pyplot as plt

    return plt


def _rule_style(name: str):
    return RULE_STYLE.get(name, ("C7", "."))


def rule_error_vs_noise(panels: dict, ylabel: str, key: str = "var_rel_err", se_key: str = "var_rel_se",
                        title: str = ""):
    """One panel per activation: error against σ/|μ| per rule; dotted grey: 2 × MC relative SE.

    ``panels``: ``{activation name: {rule: sweep dict with "ratio", key, se_key}}``.
    """
    plt = _plt()
    fig, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 3.8), constrained_layout=True, squeeze=False)
    for ax, (act, curves) in zip(axes[0], panels.items()):
        se = None
        for rule, c in curves.items():
            colour, marker = _rule_style(rule)
            ax.loglog(c["ratio"], np.maximum(c[key], 1e-5), marker=marker, color=colour, ms=4, label=rule)
            se = c[se_key]
        ax.loglog(c["ratio"], 2 * se, ":", color="grey", lw=1, label="2 × MC SE")
        ax.set_title(act)
        ax.set_xlabel("σ / |μ|")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    axes[0, 0].set_ylabel(ylabel)
    if title:
        fig.suptitle(title)
    return fig


def depth_error(panels: dict, title: str = ""):
    """One panel per (activation, σ_w): output-covariance error against depth per rule, MC resolution dotted.

    ``panels``: ``{panel title: {rule: [ApproximationReport with extra depth, rel_fro, noise_fro]}}``.
    """
    plt = _plt()
    fig, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 3.8), constrained_layout=True, squeeze=False)
    for ax, (name, series) in zip(axes[0], panels.items()):
        reps = None
        for rule, reps in series.items():
            colour, marker = _rule_style(rule)
            ax.semilogy([r.extra["depth"] for r in reps], [r.extra["rel_fro"] for r in reps], marker=marker,
                        color=colour, label=rule)
        ax.semilogy([r.extra["depth"] for r in reps], [r.extra["noise_fro"] for r in reps], ":", color="grey",
                    label="MC resolution")
        ax.set_title(name)
        ax.set_xlabel("depth (Linear + activation blocks)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    axes[0, 0].set_ylabel("‖Σ − Σ_mc‖_F / ‖Σ_mc‖_F")
    if title:
        fig.suptitle(title)
    return fig


def cost_bars(rows: list[dict], title: str = ""):
    """Grouped bars: time of one activation call as a multiple of Taylor's, per input and rule (log scale)."""
    plt = _plt()
    inputs = list(dict.fromkeys(r["input"] for r in rows))
    rules = list(dict.fromkeys(r["rule"] for r in rows))
    cell = {(r["input"], r["rule"]): r["× taylor"] for r in rows}
    fig, ax = plt.subplots(figsize=(8.5, 3.8), constrained_layout=True)
    width = 0.8 / len(rules)
    for i, rule in enumerate(rules):
        colour = _rule_style(rule)[0] if rule in RULE_STYLE else "C7"
        ax.bar(np.arange(len(inputs)) + i * width, [cell[(x, rule)] for x in inputs], width, color=colour, label=rule)
    ax.set_yscale("log")
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xticks(np.arange(len(inputs)) + 0.4 - width / 2, inputs)
    ax.set_ylabel("time × Taylor's")
    ax.legend(fontsize=8, ncol=3)
    ax.grid(True, axis="y", which="both", alpha=0.3)
    ax.set_title(title or "cost of one ReLU call")
    return fig


def structure_panels(rows: list[dict], title: str = ""):
    """Three panels against the layer size n = C L: read-out error, time, memory, one line per mode
    (``C`` as marker size)."""
    plt = _plt()
    modes = list(dict.fromkeys(r["mode"] for r in rows))
    fig, axes = plt.subplots(1, 3, figsize=(15, 4), constrained_layout=True)
    for j, mode in enumerate(modes):
        colour, marker = MODE_STYLE.get(mode, (f"C{2 + j}", "D"))
        sel = sorted((r for r in rows if r["mode"] == mode), key=lambda r: r["n = C L"])
        n = [r["n = C L"] for r in sel]
        for ax, key in zip(axes, ("read-out error", "time [ms]", "memory [MB]")):
            if key == "read-out error" and mode == "full":
                continue  # the reference itself
            ax.plot(n, [r[key] for r in sel], marker=marker, color=colour, ls="", ms=5, label=mode)
    for ax, label in zip(axes, ("read-out covariance error vs full", "forward time [ms] (float32)",
                                "memory of the output moments [MB]")):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("layer size n = C × L")
        ax.set_title(label, fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
    axes[1].legend(fontsize=8)
    if title:
        fig.suptitle(title)
    return fig
