"""Uncertainty signals: does the variance warn of a collision (C5), and why does it move (C4)?

The claims study (``results/canonical/PROTOCOL.md``), evaluation side.

- **C5, the warning.** :func:`warning_table` reads the sweep's per-frame traces (:func:`~.sweep.read_frames`,
  kept for ``SweepConfig.trace_conditions``, :func:`c5_trace_conditions`) and scores each per-step
  uncertainty score u_t as a predictor of "a collision within the next k steps" by its AUROC per
  (agent, training seed, k, score): ``warning.csv``.
- **C4, the mechanism.** :func:`variance_decomposition` perturbs clean states open loop and splits
  the movement of tr Σ_a into what the logit covariance Σ_z does (the weights' uncertainty) and
  what the softmax Jacobian does (the policy's confidence; Eq. 8: Σ_a = J Σ_z Jᵀ to first order,
  J = diag(p) − p pᵀ at p = softmax(μ_z)), with the clipped and the zero-mean noise side by side:
  ``decomposition.csv``.
"""

from __future__ import annotations

import math
import pathlib

import numpy as np

__all__ = ["WARNING_KS", "WARNING_SCORES", "WARNING_COLUMNS", "C5_MAX_SIGMA", "c5_trace_conditions", "collision_labels",
           "auroc", "warning_table", "write_warning", "DECOMPOSITION_COLUMNS", "DECOMPOSITION_QUANTITIES",
           "DECOMPOSITION_STATES", "DECOMPOSITION_EVERY", "softmax_jacobian", "variance_decomposition"]

WARNING_KS = (5, 10, 25)  # look-ahead horizons [steps]; 10 steps = 2 s at the env's 5 Hz (C5's primary)
WARNING_SCORES = ("action_variance", "logit_variance", "entropy")  # frame scores scored by warning_table
WARNING_COLUMNS = ("agent", "train_seed", "k", "score", "auroc", "positives", "frames")
C5_MAX_SIGMA = 0.2  # C5 pools the clean frames and the Gaussian levels up to this σ [normalised range]


def c5_trace_conditions(config) -> tuple:
    """The conditions of the :class:`~trustnav_core.experiments.sweep.SweepConfig` ``config`` whose
    frames C5 uses: the clean one and every Gaussian level σ ≤ :data:`C5_MAX_SIGMA` (Table 2's and
    the band's); pass it as ``config.replace(trace_conditions=...)``."""
    return tuple((k, x) for k, x in config.conditions() if k == "none" or (k == "gaussian" and x <= C5_MAX_SIGMA))


# ---------------------------------------------------------------------------------- C5: the warning
def collision_labels(steps: int, collided: bool, k: int) -> np.ndarray:
    """y ``[steps]`` (bool) of one episode: does a collision follow within k steps of frame t?

    Indexing: an episode has steps 1 … T (T = ``steps``); frame t = 0 … T − 1 is the observation
    the policy acted on at step t + 1 (the sweep's trace entry t). A collision ends step T. Then
    y_t = 1 iff the episode ended in a collision and T − t ≤ k, i.e. the collision happens at one of
    the k steps t + 1 … t + k after frame t: the last min(k, T) frames of a colliding episode.
    """
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
        raise ValueError(f"k must be a positive int, got {k!r}")
    t = np.arange(int(steps))
    return np.asarray(bool(collided) & (int(steps) - t <= k))


def auroc(scores, labels) -> float:
    """Area under the ROC curve of ``scores [N]`` for ``labels [N]`` (bool): P(u₊ > u₋) + ½ P(u₊ = u₋).

    Rank form (Mann–Whitney): U = R₊ − n₊(n₊ + 1)/2 with R₊ the sum of the positives' mid-ranks
    (tied scores share the mean of their ranks, so a tie counts one half), AUROC = U / (n₊ n₋).
    O(N log N). NaN where a class is empty; scores must be finite (filter NaN first).
    """
    u = np.asarray(scores, dtype=np.float64).ravel()
    y = np.asarray(labels, dtype=bool).ravel()
    if u.shape != y.shape:
        raise ValueError(f"scores and labels differ in length: {u.shape} vs {y.shape}")
    if not np.isfinite(u).all():
        raise ValueError("scores must be finite (drop the NaN frames first)")
    n_pos = int(y.sum())
    n_neg = len(y) - n_pos
    if n_pos == 0 or n_neg == 0:
        return math.nan
    order = np.argsort(u, kind="mergesort")
    sorted_u = u[order]
    # mid-ranks: a run of ties [i, j) in sorted order gets (i + 1 + j) / 2 (ranks 1-based)
    starts = np.flatnonzero(np.concatenate([[True], sorted_u[1:] != sorted_u[:-1]]))
    ends = np.concatenate([starts[1:], [len(u)]])
    mid = np.repeat((starts + 1 + ends) / 2.0, ends - starts)
    ranks = np.empty(len(u))
    ranks[order] = mid
    r_pos = ranks[y].sum()
    return float((r_pos - n_pos * (n_pos + 1) / 2.0) / (n_pos * n_neg))


def _check_against_rows(agent: str, seed: int, f: dict, rows) -> None:
    """The frames' own outcome equals the episode's row wherever one run wrote both (``with_row``)."""
    from trustnav_core.records import RecordError

    if rows is None:
        return
    stored = {(r["perturbation"], float(r["level"]), int(r["episode"])): r for r in rows
              if r["agent"] == agent and int(r["train_seed"]) == seed}
    for e in range(len(f["steps"])):
        key = (str(f["perturbation"][e]), float(f["level"][e]), int(f["episode"][e]))
        row = stored.get(key)
        if not f["with_row"][e] or row is None:
            continue
        if (int(row["steps"]), int(row["collisions"])) != (int(f["steps"][e]), int(f["collisions"][e])):
            raise RecordError(f"frames of {agent}-seed{seed} {key}: {int(f['steps'][e])} steps, collision "
                              f"{int(f['collisions'][e])}; its row says {row['steps']}, {row['collisions']}")


def warning_table(sweep_dir, rows=None, *, ks=WARNING_KS, scores=WARNING_SCORES, conditions=None):
    """C5's AUROC table from the traces in ``sweep_dir/frames``: a DataFrame of :data:`WARNING_COLUMNS`.

    Per (agent, training seed) every traced frame of the chosen ``conditions`` (``[(perturbation,
    level), ...]``; default all traced) is pooled over conditions and episodes; for each k of ``ks``
    the label is :func:`collision_labels` and for each score of ``scores`` (names of
    :data:`~trustnav_core.experiments.evaluate.TRACE_SCORES`) the row holds its :func:`auroc`,
    ``positives`` (frames with y = 1) and ``frames`` (frames with a finite score). A score that is
    NaN on every frame (tr Σ_z of a point-weight or sampled policy) has no row. ``rows``: the
    sweep's episode rows (default ``results.csv``), against which each episode's outcome is checked
    where the same run wrote both (``with_row``).
    """
    import pandas as pd

    from trustnav_core.experiments.sweep import FRAMES, offsets, read_frames, read_results

    sweep_dir = pathlib.Path(sweep_dir)
    if rows is None:
        rows = read_results(sweep_dir / "results.csv")
    wanted = None if conditions is None else {(str(k), float(x)) for k, x in conditions}
    out = []
    for path in sorted((sweep_dir / FRAMES).glob("*-seed*.npz")):
        agent, seed = path.stem.rsplit("-seed", 1)
        seed = int(seed)
        f = read_frames(sweep_dir, agent, seed)
        _check_against_rows(agent, seed, f, rows)
        off = offsets(f["steps"])
        keep = np.zeros(off[-1], dtype=bool)
        labels = {k: np.zeros(off[-1], dtype=bool) for k in ks}
        for e in range(len(f["steps"])):
            if wanted is not None and (str(f["perturbation"][e]), float(f["level"][e])) not in wanted:
                continue
            sl = slice(off[e], off[e + 1])
            keep[sl] = True
            for k in ks:
                labels[k][sl] = collision_labels(f["steps"][e], f["collisions"][e], k)
        for name in scores:
            u = f[name].astype(np.float64)
            ok = keep & np.isfinite(u)
            if not ok.any():
                continue
            for k in ks:
                y = labels[k][ok]
                out.append({"agent": agent, "train_seed": seed, "k": int(k), "score": name,
                            "auroc": auroc(u[ok], y), "positives": int(y.sum()), "frames": int(ok.sum())})
    return pd.DataFrame(out, columns=list(WARNING_COLUMNS))


def write_warning(sweep_dir, path=None, **kwargs) -> pathlib.Path:
    """:func:`warning_table` written to ``path`` (default ``sweep_dir/warning.csv``); returns the path."""
    path = pathlib.Path(path) if path is not None else pathlib.Path(sweep_dir) / "warning.csv"
    warning_table(sweep_dir, **kwargs).to_csv(path, index=False, float_format="%.10g")
    return path


# ---------------------------------------------------------------------------------- C4: the mechanism
DECOMPOSITION_COLUMNS = ("agent", "train_seed", "level", "quantity", "clean", "value", "ratio")
DECOMPOSITION_QUANTITIES = (
    "action_variance_clipped",  # tr Σ_a [prob²] with s̃ = clip(s + σn, 0, 1) (chapter 9's perturbation)
    "action_variance",  # tr Σ_a [prob²] with zero-mean s̃ = s + σn (the primary perturbation)
    "logit_variance",  # tr Σ_z [logit²] with zero-mean noise (NaN: no propagated logits)
    "jacobian_sq_norm",  # ‖J‖²_F, J = diag(p) − p pᵀ at p = softmax(μ_z) (μ_a without logits), zero-mean noise
    "top2_gap",  # μ_(1) − μ_(2) [prob], zero-mean noise
    "noise_mean_clipped",  # mean of s̃ − s over the ranges [normalised range], clipped (clean 0: ratio NaN)
    "noise_mean",  # the same, zero-mean noise (≈ 0 within its standard error)
)
DECOMPOSITION_STATES = 200  # clean states per seed (C4's mechanism)
DECOMPOSITION_EVERY = 10  # every 10th frame of the clean greedy episodes (collect_states' every)


def softmax_jacobian(p) -> np.ndarray:
    """J = diag(p) − p pᵀ ``[..., K, K]`` of the softmax at probabilities ``p [..., K]`` (Eq. 8's J)."""
    p = np.asarray(p, dtype=np.float64)
    return np.einsum("...i,ij->...ij", p, np.eye(p.shape[-1])) - p[..., :, None] * p[..., None, :]


def _readings(agent, seen: np.ndarray) -> dict:
    """Per-state tr Σ_a, tr Σ_z, ‖J‖²_F and the top-two gap ``[B]`` (float64) at ``seen [B, n]``."""
    import torch

    from trustnav_core.experiments.evaluate import policy_moments

    g, z = policy_moments(agent, seen)
    mean = g.mean.double().cpu().numpy()
    p = torch.softmax(z.mean.double(), -1).cpu().numpy() if z is not None else mean
    top = np.sort(mean, axis=-1)
    return {"action_variance": np.diagonal(g.cov.double().cpu().numpy(), axis1=-2, axis2=-1).sum(-1),
            "logit_variance": z.var.double().cpu().numpy().sum(-1) if z is not None else np.full(len(mean), np.nan),
            "jacobian_sq_norm": np.square(softmax_jacobian(p)).sum((-2, -1)),
            "top2_gap": top[:, -1] - top[:, -2]}


def variance_decomposition(agent, states, levels, draws: int = 8, rng=0, *, train_seed: int | None = None,
                           part: str = "ranges") -> list[dict]:
    """C4's open-loop decomposition: rows of :data:`DECOMPOSITION_COLUMNS`, one per (level, quantity).

    Parameters
    ----------
    agent : an agent with ``action_and_logit_moments`` (Trust-Nav: every quantity; others: tr Σ_z NaN).
    states : clean observations ``[S, 363]`` (C4: :data:`DECOMPOSITION_STATES` states, every
        :data:`DECOMPOSITION_EVERY`-th frame, :func:`~trustnav_core.experiments.evaluate.collect_states`).
    levels : Gaussian σ [normalised range], each > 0 (Table 2's and the band's).
    draws : noise draws per state and level. rng : a seed or ``numpy.random.Generator``.
    train_seed : the ``train_seed`` column (an agent does not know its seed; None leaves it empty).
    part : the perturbed entries (C4: ``"ranges"``).

    Each ``value`` is the mean over the S × draws perturbed states of :data:`DECOMPOSITION_QUANTITIES`;
    ``clean`` the mean over the S states unperturbed; ``ratio`` = value / clean. The clipped and the
    zero-mean noise share their draws n (common random numbers: s̃ = clip(s + σn) against s + σn),
    and every level the same n (so a ratio's change with σ is not a change of draws). The noise is
    applied by :func:`~trustnav_core.attacks.apply_perturbations`, as in the sweep.
    """
    from trustnav_core.attacks.noise import part_mask
    from trustnav_core.attacks.transforms import Perturbation, apply_perturbations

    states = np.asarray(states, dtype=np.float32)
    if states.ndim != 2 or len(states) < 1:
        raise ValueError(f"states must be [S, n] with S >= 1, got {states.shape}")
    if isinstance(draws, bool) or not isinstance(draws, (int, np.integer)) or draws < 1:
        raise ValueError(f"draws must be a positive int, got {draws!r}")
    levels = [float(x) for x in levels]
    if not levels or any(not math.isfinite(x) or x <= 0 for x in levels):
        raise ValueError(f"levels must be positive numbers, got {levels!r}")
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    seeds = gen.integers(0, 2 ** 63, size=(draws, len(states)))  # one noise stream per (draw, state)
    mask = part_mask(states.shape[1], part)
    seed_col = int(train_seed) if train_seed is not None else None
    clean = _readings(agent, states)
    clean_mean = {q: float(np.mean(v)) for q, v in clean.items()}
    clean_mean["action_variance_clipped"] = clean_mean["action_variance"]
    out = []
    for level in levels:
        sums = {q: [] for q in DECOMPOSITION_QUANTITIES}
        for d in range(draws):
            for clip in (True, False):
                gens = [np.random.default_rng(int(s)) for s in seeds[d]]
                pf = apply_perturbations(agent, states, gens, [Perturbation("gaussian", level, part, clip=clip)] * len(states))
                shift = (pf.seen.astype(np.float64) - states)[:, mask].mean(-1)
                r = _readings(agent, pf.seen)
                if clip:
                    sums["action_variance_clipped"].append(r["action_variance"])
                    sums["noise_mean_clipped"].append(shift)
                else:
                    for q in ("action_variance", "logit_variance", "jacobian_sq_norm", "top2_gap"):
                        sums[q].append(r[q])
                    sums["noise_mean"].append(shift)
        for q in DECOMPOSITION_QUANTITIES:
            value = float(np.mean(np.concatenate(sums[q])))
            c = clean_mean.get(q, 0.0)  # the noise means are 0 at clean
            ratio = value / c if c != 0 and math.isfinite(c) else math.nan
            out.append({"agent": agent.name, "train_seed": seed_col, "level": level, "quantity": q, "clean": c,
                        "value": value, "ratio": ratio})
    return out
