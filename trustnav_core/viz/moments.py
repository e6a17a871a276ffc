"""Figures for the moment-propagation chapters (book chapters 1–4). Matplotlib only."""

from __future__ import annotations

import numpy as np


def _plt():
    import matplotlib.pyplot as plt

    return plt


def cov_panels(mats: dict, title: str = "", symmetric: bool = True, ticks: list[str] | None = None):
    """Side-by-side heat maps of covariance matrices on one colour scale."""
    plt = _plt()
    vmax = max(float(np.abs(np.asarray(m)).max()) for m in mats.values())
    fig, axes = plt.subplots(1, len(mats), figsize=(3.3 * len(mats), 3.2), constrained_layout=True)
    axes = np.atleast_1d(axes)
    for ax, (name, m) in zip(axes, mats.items()):
        im = ax.imshow(np.asarray(m), cmap="RdBu_r" if symmetric else "viridis",
                       vmin=-vmax if symmetric else None, vmax=vmax)
        ax.set_title(name, fontsize=10)
        if ticks is not None:
            ax.set_xticks(range(len(ticks)), ticks, fontsize=6, rotation=90)
            ax.set_yticks(range(len(ticks)), ticks, fontsize=6)
        else:
            ax.set_xticks([])
            ax.set_yticks([])
    fig.colorbar(im, ax=axes.tolist(), shrink=0.8)
    if title:
        fig.suptitle(title)
    return fig


def z_panels(z_maps: dict, k: float = 5.0, title: str = ""):
    """Heat maps of |z| per covariance entry, saturated at 10 k, with the k threshold marked."""
    plt = _plt()
    fig, axes = plt.subplots(1, len(z_maps), figsize=(3.3 * len(z_maps), 3.2), constrained_layout=True)
    axes = np.atleast_1d(axes)
    for ax, (name, z) in zip(axes, z_maps.items()):
        im = ax.imshow(np.minimum(np.abs(np.asarray(z)), 10 * k), cmap="magma", vmin=0, vmax=10 * k)
        ax.set_title(f"{name}\nmax |z| = {np.abs(z).max():.1f}", fontsize=10)
        ax.set_xticks([])
        ax.set_yticks([])
    cb = fig.colorbar(im, ax=axes.tolist(), shrink=0.8)
    cb.ax.axhline(k, color="c", lw=2)
    cb.set_label(f"|z| (cyan: k = {k:g})")
    if title:
        fig.suptitle(title)
    return fig


def taylor_error_vs_noise(curves: dict, title: str = ""):
    """Relative error of the first-order variance vs σ/|μ| per activation, with MC resolution."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 4))
    for name, c in curves.items():
        (line,) = ax.loglog(c["ratio"], c["var_rel_err"], "o-", ms=3, label=name)
        ax.loglog(c["ratio"], 2 * c["var_rel_se"], ":", color=line.get_color(), lw=1)
    ax.set_xlabel("σ / |μ|  (input noise relative to the mean)")
    ax.set_ylabel("relative error of Var f(z)")
    ax.set_title(title or "First-order (Eq. 8) variance error; dotted: 2 × MC standard error")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    return fig


def depth_error(series: dict, title: str = ""):
    """Relative Frobenius error of the output covariance vs depth, with the MC noise floor."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 4))
    for name, reports in series.items():
        d = [r.extra["depth"] for r in reports]
        (line,) = ax.semilogy(d, [r.extra["rel_fro"] for r in reports], "o-", label=name)
        ax.semilogy(d, [r.extra["noise_fro"] for r in reports], ":", color=line.get_color(), lw=1)
    ax.set_xlabel("depth (Linear + activation blocks)")
    ax.set_ylabel("‖Σ_taylor − Σ_mc‖_F / ‖Σ_mc‖_F")
    ax.set_title(title or "First-order covariance error grows with depth; dotted: MC resolution")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    return fig


def kl_vs_prior(c_values, exact, printed, mc_points=None):
    """Exact (corrected Eq. 4) vs printed KL as a function of the prior variance c.

    ``mc_points = (c, estimate, stderr)`` adds Monte Carlo estimates with ±5 SE bars.
    """
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(c_values, exact, "-", label="exact (corrected Eq. 4)")
    ax.plot(c_values, printed, "--", label="printed Eq. 4")
    if mc_points is not None:
        c, est, se = (np.asarray(v) for v in mc_points)
        ax.errorbar(c, est, yerr=5 * se, fmt="k.", ms=8, label="Monte Carlo (±5 SE)")
    ax.axvline(1.0, color="grey", lw=0.8)
    ax.set_xscale("log")
    ax.set_xlabel("prior variance c")
    ax.set_ylabel("KL[q ‖ N(0, c I)]  [nats]")
    ax.legend()
    ax.grid(True, alpha=0.3)
    return fig


def likelihood_vs_noise(r_values, terms: list[dict]):
    """The chapter-4 quantities against the observation noise r."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    get = lambda key: np.array([t[key] for t in terms])
    ax.plot(r_values, get("log_pi"), "k-", lw=2, label="log π(a|s)  (Eq. 11, MC)")
    ax.plot(r_values, get("elbo_term"), "C0-", label="E_q[log p(a|s,W)]  (Eq. 13 right side, MC)")
    ax.plot(r_values, get("eq16_obs"), "C1--", label="log N(a; μ_a, Σ_a + r²I)  (Eq. 16, Taylor moments)")
    ax.plot(r_values, get("eq16_obs_mc_moments"), "C2:", label="log N(a; μ, Σ + r²I)  (MC moments)")
    ax.axhline(terms[0]["eq16_printed"], color="C3", lw=1, label="log N(a; μ_a, Σ_a)  (printed Eq. 16, plane)")
    ax.set_xscale("log")
    ax.set_xlabel("observation noise r  [probability units]")
    ax.set_ylabel("nats")
    ax.legend(fontsize=8)
    ax.grid(True, alpha=0.3)
    return fig


def mode_errors(names, errors, times=None, title: str = ""):
    """Bar chart of the action-covariance error (and optionally time) per trunk mode."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5.5, 3.5))
    ax.bar(names, 100 * np.asarray(errors), color=["C0", "C1", "C2", "C3"][: len(names)])
    ax.set_ylabel("action-cov error vs MC [%]")
    if times is not None:
        for i, t in enumerate(times):
            ax.text(i, 100 * errors[i], f"{1e3 * t:.1f} ms", ha="center", va="bottom", fontsize=8)
    ax.set_title(title)
    ax.grid(True, axis="y", alpha=0.3)
    return fig
