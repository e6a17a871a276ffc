"""Explanatory figures for the from-scratch sections of book chapters 1–4. Matplotlib only.

- :func:`vec_order_figure` — Fig. 1 of the paper: ``Z = XW`` and the row-stacking ``vec(Z)``,
  with which row of ``X`` and which column of ``W`` every entry of ``vec(Z)`` comes from (ch. 1);
- :func:`im2col_figure` — a 1D convolution's input and its im2col matrix, each patch entry
  coloured by the input entry it copies (ch. 3);
- :func:`mean_correction_figure` — the first-order rule's mean error against σ with the
  second-order prediction ``f''(μ) σ² / 2`` (ch. 2);
- :func:`bound_chain_figure` — the chain of bounds of chapter 4 on number lines, measured values
  with their Monte Carlo error bars.

Every function returns the matplotlib figure it made; nothing here is used by the library.
"""

from __future__ import annotations

import numpy as np

__all__ = ["vec_order_figure", "im2col_figure", "mean_correction_figure", "bound_chain_figure"]


def _plt():
    import matplotlib.pyplot as plt

    return plt


def _grid(ax, x0, y0, labels, face, edge=None, lw=1.0, title=""):
    """Draw a table of cells (row 0 at the top) with lower-left corner (x0, y0); labels [r][c]."""
    from matplotlib.patches import Rectangle

    rows, cols = len(labels), len(labels[0])
    for r in range(rows):
        for c in range(cols):
            y = y0 + rows - 1 - r
            ec = "k" if edge is None else edge[r][c]
            ax.add_patch(Rectangle((x0 + c, y), 1, 1, facecolor=face[r][c], edgecolor=ec, lw=lw if edge is None else 2.4))
            ax.text(x0 + c + 0.5, y + 0.5, labels[r][c], ha="center", va="center", fontsize=9)
    if title:
        ax.text(x0 + cols / 2, y0 + rows + 0.35, title, ha="center", va="bottom", fontsize=10)


def vec_order_figure(n: int = 3, d: int = 3, m: int = 2):
    """``X [n×d] · W [d×m] = Z [n×m] → vec(Z)``, stacking the rows of ``Z`` (the paper's Fig. 1).

    Rows ``x_i`` of ``X`` are shaded by ``i``; columns ``w_j`` of ``W`` are outlined by ``j``; each
    ``z_ij`` carries both: the shading of its input row and the outline of its weight column, and
    keeps them in ``vec(Z)``, where it sits at position ``(i−1)m + j`` (1-based). So row ``x_i``
    feeds the ``m`` consecutive positions ``(i−1)m+1 … im``, and column ``w_j`` every ``m``-th
    position ``j, m+j, 2m+j, …`` — the entries its weight noise correlates.
    """
    plt = _plt()
    row_col = [plt.cm.Pastel1(i % 9) for i in range(n)]
    col_col = [plt.cm.Dark2(j % 8) for j in range(m)]
    fig, ax = plt.subplots(figsize=(1.0 + 0.62 * (d + m + m + 1 + 6), 0.62 * (n * m + 2.2)))
    top = n * m - n  # align the three matrices with the top of vec(Z)
    _grid(ax, 0, top, [[f"$x_{{{i + 1},{k + 1}}}$" for k in range(d)] for i in range(n)],
          [[row_col[i]] * d for i in range(n)], title=r"$\mathbf{X}$ (rows $\mathbf{x}_i^\top$)")
    ax.text(d + 0.5, top + n / 2, "×", ha="center", va="center", fontsize=16)
    wx = d + 1
    _grid(ax, wx, top + n - d, [[f"$w_{{{k + 1},{j + 1}}}$" for j in range(m)] for k in range(d)],
          [["white"] * m for _ in range(d)], edge=[[col_col[j] for j in range(m)] for _ in range(d)],
          title=r"$\mathbf{W}$ (columns $\mathbf{w}_j$)")
    ax.text(wx + m + 0.5, top + n / 2, "=", ha="center", va="center", fontsize=16)
    zx = wx + m + 1
    _grid(ax, zx, top, [[f"$z_{{{i + 1},{j + 1}}}$" for j in range(m)] for i in range(n)],
          [[row_col[i]] * m for i in range(n)], edge=[[col_col[j] for j in range(m)] for _ in range(n)],
          title=r"$\mathbf{Z}=\mathbf{XW}$")
    ax.annotate("", xy=(zx + m + 1.6, top + n / 2), xytext=(zx + m + 0.3, top + n / 2),
                arrowprops=dict(arrowstyle="->", lw=1.5))
    ax.text(zx + m + 0.95, top + n / 2 + 0.25, "vec", ha="center", va="bottom", fontsize=9)
    vx = zx + m + 2
    labels = [[f"$z_{{{p // m + 1},{p % m + 1}}}$"] for p in range(n * m)]
    _grid(ax, vx, 0, labels, [[row_col[p // m]] for p in range(n * m)], edge=[[col_col[p % m]] for p in range(n * m)],
          title=r"$\mathbf{z}=\mathrm{vec}(\mathbf{Z})$")
    for p in range(n * m):
        y = n * m - 1 - p + 0.5
        ax.text(vx + 1.2, y, f"p = {p + 1} = ({p // m + 1}−1)·{m}+{p % m + 1}", va="center", fontsize=8)
    feeds = "; ".join(f"$\\mathbf{{w}}_{j + 1}$ → p ∈ {{{', '.join(str(i * m + j + 1) for i in range(n))}}}"
                      for j in range(m))
    ax.text(0, -0.9, f"shading: input row $i$; outline: weight column $j$.   {feeds}", fontsize=8.5, va="top")
    ax.set_xlim(-0.3, vx + 6.2)
    ax.set_ylim(-1.6, n * m + 1.2)
    ax.set_aspect("equal")
    ax.axis("off")
    return fig


def im2col_figure(patch_index: np.ndarray, in_channels: int, length: int, padding: int, stride: int,
                  bias_column: bool = True):
    """The input map (zero-padded) above its im2col matrix, cells coloured by input entry.

    ``patch_index [L', C_in k (+1)]`` holds, for every entry of every patch (row), the flat index
    ``c · length + t`` of the input entry it copies, ``−1`` for zero padding and ``−2`` for the
    constant 1 of the bias (last column when ``bias_column``). An input entry that appears in
    several rows — overlapping patches — is what correlates the rows of ``X``.
    """
    plt = _plt()
    patch_index = np.asarray(patch_index)
    l_out, width = patch_index.shape
    k = (width - (1 if bias_column else 0)) // in_channels
    n_in = in_channels * length
    cmap = plt.cm.tab20
    colour = lambda idx: (0.92, 0.92, 0.92, 1.0) if idx == -1 else ((1, 1, 1, 1) if idx == -2 else cmap(idx % 20))
    name = lambda idx: "0" if idx == -1 else ("1" if idx == -2 else f"{idx // length},{idx % length}")
    padded = length + 2 * padding
    fig, ax = plt.subplots(figsize=(max(padded, width) * 0.62 + 2.5, 0.55 * (in_channels + l_out) + 2.2))
    y_in = l_out + 1.5
    for c in range(in_channels):
        row = [-1] * padding + [c * length + t for t in range(length)] + [-1] * padding
        _grid(ax, 0, y_in + in_channels - 1 - c, [[name(i) for i in row]], [[colour(i) for i in row]],
              title="input x[c, t] (zero-padded), entries c,t" if c == 0 else "")
        ax.text(-0.3, y_in + in_channels - 1 - c + 0.5, f"c={c}", ha="right", va="center", fontsize=8)
    _grid(ax, 0, 0, [[name(i) for i in r] for r in patch_index], [[colour(i) for i in r] for r in patch_index])
    for i in range(l_out):
        ax.text(-0.3, l_out - 1 - i + 0.5, f"row {i}: t = {stride * i - padding}…{stride * i - padding + k - 1}",
                ha="right", va="center", fontsize=8)
    for c in range(in_channels):
        ax.text(c * k + k / 2, -0.35, f"channel {c}", ha="center", va="top", fontsize=8)
    if bias_column:
        ax.text(width - 0.5, -0.35, "bias", ha="center", va="top", fontsize=8)
    counts = np.bincount(patch_index[patch_index >= 0].ravel(), minlength=n_in)
    ax.text(0, l_out + 0.45, f"im2col matrix X [{l_out} × {width}]: each input entry appears in "
            f"{counts.min()}–{counts.max()} rows", fontsize=9, va="bottom")
    ax.set_xlim(-4.2, max(padded, width) + 0.3)
    ax.set_ylim(-1.0, y_in + in_channels + 1.0)
    ax.set_aspect("equal")
    ax.axis("off")
    return fig


def mean_correction_figure(sigmas, mc_error, mc_se, predicted, title: str = ""):
    """|E f(z) − f(μ)| by Monte Carlo (±2 SE) against the second-order prediction |f''(μ)| σ² / 2."""
    plt = _plt()
    sigmas, mc_error, mc_se, predicted = (np.asarray(v, dtype=float) for v in (sigmas, mc_error, mc_se, predicted))
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.errorbar(sigmas, np.abs(mc_error), yerr=2 * mc_se, fmt="o", ms=4, label="Monte Carlo  E f(z) − f(μ)  (±2 SE)")
    ax.loglog(sigmas, np.abs(predicted), "-", label="second order  f''(μ) σ² / 2")
    ax.set_xlabel("input standard deviation σ")
    ax.set_ylabel("mean error of the first-order rule")
    ax.set_title(title or "The first-order rule's mean error is f''σ²/2 to leading order")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    return fig


def bound_chain_figure(rows: list[dict], k_se: float = 2.0):
    """One number line per row; each row is ``{"title": str, "points": [(label, value, se), ...]}``.

    Points are drawn with ±``k_se`` standard-error bars (``se = 0`` for a closed form), labelled
    above the line; below it, each pair of neighbours (in value) is joined by the gap between them,
    printed in nats.
    """
    plt = _plt()
    fig, axes = plt.subplots(len(rows), 1, figsize=(8, 1.7 * len(rows) + 0.4), squeeze=False)
    for ax, row in zip(axes[:, 0], rows):
        pts = row["points"]
        vals = np.array([p[1] for p in pts], dtype=float)
        lo, hi = vals.min(), vals.max()
        pad = 0.12 * (hi - lo if hi > lo else 1.0)
        ax.axhline(0, color="0.3", lw=1)
        for n, (label, value, se) in enumerate(sorted(pts, key=lambda p: p[1])):
            ax.errorbar([value], [0], xerr=[[k_se * se]] if se else None, fmt="o", color=f"C{n}", ms=7, capsize=4)
            ax.annotate(f"{label}\n{value:.3f}", (value, 0), xytext=(0, 10 if n % 2 == 0 else 36),
                        textcoords="offset points", ha="center", va="bottom", fontsize=8, color=f"C{n}")
        ordered = sorted(pts, key=lambda p: p[1])
        for (_, v1, _), (_, v2, _) in zip(ordered, ordered[1:]):
            ax.annotate("", xy=(v2, -0.45), xytext=(v1, -0.45), arrowprops=dict(arrowstyle="<->", color="0.5", lw=1))
            ax.text((v1 + v2) / 2, -0.55, f"gap {v2 - v1:.3f}", ha="center", va="top", fontsize=7, color="0.35")
        ax.set_xlim(lo - pad, hi + pad)
        ax.set_ylim(-1.1, 1.6)
        ax.set_yticks([])
        for side in ("left", "right", "top"):
            ax.spines[side].set_visible(False)
        ax.set_title(row["title"], fontsize=9, loc="left")
        ax.set_xlabel("nats", fontsize=8)
    fig.tight_layout()
    return fig
