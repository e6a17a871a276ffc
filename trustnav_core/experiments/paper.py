"""The paper's robustness results reproduced: its printed numbers, our Tables 3–4, Figs. 3–6, and
the one call that makes them all (book chapters 8 and 9).

**The paper's numbers** (:data:`TABLE3`, :data:`TABLE4`, :data:`TEXT_DROPS`): values are
(mean, ±) pairs exactly as the tables print them; the paper does not say over what the ± is taken
(200 episodes per condition, §4.2).

**Our tables** take the DataFrame of ``results.csv``
(:data:`~trustnav_core.experiments.sweep.RESULT_COLUMNS`, one row per episode). Definitions (the
paper gives none; chapter 9 says why these):

- **Avg reward** of a condition: the mean episode return Σ_t r_t over its evaluation episodes
  (all training seeds pooled), ± the standard deviation over those episodes.
- **Max reward**: the mean over episodes of the episode's peak running return max_t Σ_{τ≤t} r_τ
  (the return reached before a terminal collision's −100), ± its std over episodes. Not the
  maximum over episodes: that grows with the number of episodes, and the paper's own Table 3 has
  max < avg in six rows, which no maximum over the same episodes can give.
- ``*_seed_std``: std over training seeds of the per-seed means (NaN with one seed).
- Action variance and SNR of a condition: averages over all its frames (episodes weighted by
  their length), as §4.3 says ("calculated for all the test frames at each noise level").
- **Relative change** from the lowest to the highest Table 2 level: 100·(R_hi − R_lo)/R_lo, for
  the paper (from its tables) and for us; our ± is a paired bootstrap over evaluation episodes
  (the same episode seeds at both levels) and, with several training seeds, the spread over seeds.
- **Wilcoxon**: per agent, perturbation and level, the per-episode mean action variance at that
  level minus the clean one, paired by (training seed, evaluation episode);
  ``scipy.stats.wilcoxon(..., alternative="greater")`` (one-sided: the variance *increases*),
  significance at p < 0.01 as in §5.2. The star of Fig. 6 marks the first (highest-SNR) level that
  is significant.

**Figures** (:func:`write_figures`): Figs. 3–6 written to files; the plotting is in
:mod:`trustnav_core.viz.robustness`.

**One call** (:func:`reproduce`; ``trustnav reproduce --preset teaching --out DIR``):

1. **train** Trust-Nav and Det-Nav for every training seed of the sweep preset with
   :func:`~trustnav_core.experiments.sweep.ensure_trained` into ``DIR/runs/<agent>-seed<k>/`` (a
   finished run is loaded, an interrupted one resumed), the trainings side by side on the engine;
2. **sweep** (:func:`~trustnav_core.experiments.sweep.run_sweep`) into ``DIR/sweep/results.csv``;
3. **tables** (:func:`write_tables`) into ``DIR/tables/``;
4. **figures** (:func:`write_figures`) into ``DIR/figures/``;
5. ``DIR/REPORT.md``: the sizes, the tables, the relative drops beside the paper's, the Wilcoxon
   results and the wall time of each stage (``DIR/timings.json``).

Every stage is resumable, so re-running the same command after a kill finishes the job and a
re-run of a finished job only rewrites the tables, figures and report.
"""

from __future__ import annotations

import json
import math
import pathlib
import time

import numpy as np

from trustnav_core.registry import PAPER_AGENTS, REGISTRY

__all__ = ["TABLE3", "TABLE4", "PAPER_TABLES", "TEXT_DROPS", "paper_table", "paper_drops", "ALPHA",
           "agent_comparison", "condition_summary", "reward_table", "reward_table_markdown", "comparison_markdown",
           "relative_drops", "wilcoxon_variance", "first_significant", "write_tables", "to_markdown",
           "load_results", "drops_markdown", "wilcoxon_markdown", "AGENT_LABEL", "TABLE_NAMES", "AUDIT_TABLES",
           "agents_table_markdown", "observation_examples", "write_figures", "FIG5_STDS", "reproduce", "train_task"]


# ------------------------------------------- the paper's numbers (Tables 3 and 4, §5.2)
# Table 3: Gaussian noise std -> {agent: {"max": (mean, ±), "avg": (mean, ±)}}
TABLE3 = {
    1e-4: {"trust-nav": {"max": (916.700, 1.31), "avg": (916.316, 1.23)}, "det-nav": {"max": (846.197, 4.56), "avg": (836.894, 4.98)}},
    1e-3: {"trust-nav": {"max": (915.423, 2.65), "avg": (915.313, 1.92)}, "det-nav": {"max": (838.760, 4.89), "avg": (832.734, 5.87)}},
    0.1: {"trust-nav": {"max": (914.288, 2.28), "avg": (913.596, 2.21)}, "det-nav": {"max": (832.301, 5.69), "avg": (825.627, 5.23)}},
    0.2: {"trust-nav": {"max": (913.864, 2.91), "avg": (913.379, 2.29)}, "det-nav": {"max": (808.853, 6.98), "avg": (812.423, 6.94)}},
    0.3: {"trust-nav": {"max": (912.926, 3.17), "avg": (913.127, 2.54)}, "det-nav": {"max": (771.164, 8.79), "avg": (774.136, 7.49)}},
    0.4: {"trust-nav": {"max": (909.846, 2.94), "avg": (912.864, 3.62)}, "det-nav": {"max": (730.738, 8.96), "avg": (734.537, 8.89)}},
    0.5: {"trust-nav": {"max": (909.011, 3.52), "avg": (911.365, 3.48)}, "det-nav": {"max": (683.200, 9.25), "avg": (682.930, 10.61)}},
}
# Table 4: FGSM ε -> same layout
TABLE4 = {
    1e-4: {"trust-nav": {"max": (921.269, 2.12), "avg": (918.213, 1.97)}, "det-nav": {"max": (883.674, 5.89), "avg": (878.989, 5.51)}},
    1e-3: {"trust-nav": {"max": (918.518, 2.11), "avg": (917.156, 2.36)}, "det-nav": {"max": (877.642, 5.88), "avg": (868.454, 6.54)}},
    0.01: {"trust-nav": {"max": (917.844, 1.98), "avg": (916.469, 2.58)}, "det-nav": {"max": (873.430, 6.97), "avg": (863.324, 6.94)}},
    0.05: {"trust-nav": {"max": (915.770, 2.56), "avg": (913.695, 2.49)}, "det-nav": {"max": (868.769, 6.82), "avg": (862.221, 6.99)}},
    0.1: {"trust-nav": {"max": (886.264, 2.96), "avg": (880.293, 3.12)}, "det-nav": {"max": (853.136, 9.83), "avg": (818.373, 8.85)}},
}
PAPER_TABLES = {"gaussian": TABLE3, "fgsm": TABLE4}

# §5.2: average-reward drops the text claims, in percent (negative = a drop).
TEXT_DROPS = {("gaussian", "trust-nav"): -0.5, ("gaussian", "det-nav"): -14.0,
              ("fgsm", "trust-nav"): -8.0, ("fgsm", "det-nav"): -18.0}


def paper_table(perturbation: str):
    """The paper's Table 3 (``"gaussian"``) or 4 (``"fgsm"``) as a tidy DataFrame: level, agent,
    max_reward_mean, max_reward_pm, avg_reward_mean, avg_reward_pm."""
    import pandas as pd

    if perturbation not in PAPER_TABLES:
        raise ValueError(f"perturbation must be 'gaussian' or 'fgsm', got {perturbation!r}")
    rows = []
    for level, agents in PAPER_TABLES[perturbation].items():
        for agent, v in agents.items():
            rows.append({"level": level, "agent": agent, "max_reward_mean": v["max"][0], "max_reward_pm": v["max"][1],
                         "avg_reward_mean": v["avg"][0], "avg_reward_pm": v["avg"][1]})
    return pd.DataFrame(rows)


def paper_drops():
    """Relative change of the paper's max and average reward from its lowest to its highest level
    (Table 3: std 1e-4 → 0.5; Table 4: ε 1e-4 → 0.1), in percent, beside the text's claims."""
    import pandas as pd

    rows = []
    for pert, table in PAPER_TABLES.items():
        lo, hi = min(table), max(table)
        for agent in ("trust-nav", "det-nav"):
            row = {"perturbation": pert, "agent": agent, "from_level": lo, "to_level": hi}
            for stat in ("max", "avg"):
                a, b = table[lo][agent][stat][0], table[hi][agent][stat][0]
                row[f"{stat}_reward_from"], row[f"{stat}_reward_to"] = a, b
                row[f"{stat}_reward_change_pct"] = 100.0 * (b - a) / a
            row["text_claim_pct"] = TEXT_DROPS[(pert, agent)]
            rows.append(row)
    return pd.DataFrame(rows)


# ------------------------------- our Tables 3 and 4, drops, the Wilcoxon test of Fig. 6
ALPHA = 0.01  # significance level of the Wilcoxon test (§5.2: p < 0.01)
AGENT_LABEL = {**{name: spec.label for name, spec in REGISTRY.items()}, "ppo": "PPO (SB3)", "dqn": "DQN (SB3)"}
TABLE_NAMES = {"gaussian": "table3", "fgsm": "table4"}
AUDIT_TABLES = {"pgd": "table4_pgd"}  # the PGD audit of chapter 10b (no paper counterpart); written when present
LEVEL_LABEL = {"gaussian": "std", "fgsm": "ε", "pgd": "ε"}


def load_results(path):
    """``results.csv`` as a DataFrame (floats read back exactly: pandas 3's default parser rounds
    correctly, and its ``float_precision`` argument is deprecated)."""
    import pandas as pd

    return pd.read_csv(path)


def _std(x) -> float:
    x = np.asarray(x, dtype=np.float64)
    return float(x.std(ddof=1)) if len(x) > 1 else float("nan")


def _weighted(values, weights) -> float:
    v, w = np.asarray(values, dtype=np.float64), np.asarray(weights, dtype=np.float64)
    ok = np.isfinite(v)
    return float((v[ok] * w[ok]).sum() / w[ok].sum()) if ok.any() else float("nan")


def condition_summary(df):
    """One row per (agent, perturbation, level): episodes, seeds, avg/max reward mean, std over
    episodes and std over seeds, collision rate, mean steps, frame-averaged action variance, its
    change from the clean condition, frame-averaged SNR (applied and nominal), action-flip share."""
    import pandas as pd

    if len(df) == 0:
        raise ValueError("no results to summarise")
    rows = []
    for (agent, pert, level), g in df.groupby(["agent", "perturbation", "level"], sort=True):
        per_seed = g.groupby("train_seed")
        row = {"agent": agent, "perturbation": pert, "level": float(level), "episodes": len(g),
               "seeds": g["train_seed"].nunique()}
        for stat, col in (("avg_reward", "reward"), ("max_reward", "max_reward")):
            row[f"{stat}_mean"] = float(g[col].mean())
            row[f"{stat}_std"] = _std(g[col])
            row[f"{stat}_seed_std"] = _std(per_seed[col].mean()) if row["seeds"] > 1 else float("nan")
        row["collision_rate"] = float(g["collisions"].mean())
        row["steps_mean"] = float(g["steps"].mean())
        row["action_variance"] = _weighted(g["mean_action_variance"], g["steps"])
        row["snr_db"] = _weighted(g["mean_snr_db"], g["steps"])
        row["snr_db_nominal"] = _weighted(g["mean_snr_db_nominal"], g["steps"])
        row["action_flip_fraction"] = _weighted(g["action_flip_fraction"], g["steps"])
        rows.append(row)
    out = pd.DataFrame(rows)
    clean = out[out["perturbation"] == "none"].set_index("agent")["action_variance"]
    out["action_variance_minus_clean"] = [v - clean.get(a, float("nan")) for a, v in
                                          zip(out["agent"], out["action_variance"])]
    return out


def reward_table(df, perturbation: str, include_clean: bool = True):
    """Table 3 (``"gaussian"``) or Table 4 (``"fgsm"``) from our results, tidy: one row per level
    and agent (``include_clean`` adds the unperturbed condition as level 0)."""
    if perturbation not in TABLE_NAMES and perturbation not in AUDIT_TABLES:
        raise ValueError(f"perturbation must be one of {sorted(TABLE_NAMES) + sorted(AUDIT_TABLES)}, got {perturbation!r}")
    s = condition_summary(df)
    keep = (s["perturbation"] == perturbation) | ((s["perturbation"] == "none") & include_clean)
    cols = ["perturbation", "level", "agent", "episodes", "seeds", "max_reward_mean", "max_reward_std",
            "max_reward_seed_std", "avg_reward_mean", "avg_reward_std", "avg_reward_seed_std", "collision_rate",
            "steps_mean", "snr_db", "action_variance"]
    t = s.loc[keep, cols].copy()
    t["order"] = [0 if a == "trust-nav" else 1 for a in t["agent"]]
    return t.sort_values(["level", "order"]).drop(columns="order").reset_index(drop=True)


def _pm(mean: float, sd: float, digits: int = 1) -> str:
    if not math.isfinite(mean):
        return "—"
    return f"{mean:.{digits}f} ± {sd:.{digits}f}" if math.isfinite(sd) else f"{mean:.{digits}f}"


def _level_text(level: float, perturbation: str) -> str:
    return "0 (clean)" if level == 0 else f"{level:g}"


def to_markdown(header: list[str], rows: list[list[str]]) -> str:
    """A GitHub/MyST pipe table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def reward_table_markdown(table, perturbation: str) -> str:
    """The paper's layout: one row per level; Trust-Nav and Det-Nav max and avg reward, mean ± std
    over episodes (and the number of episodes per cell)."""
    header = [f"Noise level ({LEVEL_LABEL[perturbation]})", "Trust-Nav max reward", "Trust-Nav avg reward",
              "Det-Nav max reward", "Det-Nav avg reward", "episodes"]
    rows = []
    for level, g in table.groupby("level", sort=True):
        cells = [_level_text(level, perturbation)]
        n = []
        for agent in PAPER_AGENTS:
            r = g[g["agent"] == agent]
            if len(r):
                r = r.iloc[0]
                cells += [_pm(r["max_reward_mean"], r["max_reward_std"]), _pm(r["avg_reward_mean"], r["avg_reward_std"])]
                n.append(str(int(r["episodes"])))
            else:
                cells += ["—", "—"]
        rows.append(cells + ["/".join(n)])
    return to_markdown(header, rows)


def agents_table_markdown(df, perturbation: str, agents=None, value: str = "avg_reward") -> str:
    """Any set of agents side by side (the baselines of chapter 10b): one row per level of
    ``perturbation`` (clean first), per agent ``value`` mean ± std over episodes and the collision
    rate. ``value``: ``"avg_reward"`` (the episode return) or ``"max_reward"``."""
    if value not in ("avg_reward", "max_reward"):
        raise ValueError(f"value must be 'avg_reward' or 'max_reward', got {value!r}")
    s = condition_summary(df)
    present = list(dict.fromkeys(s["agent"]))
    agents = [a for a in (agents or AGENT_LABEL) if a in present]
    s = s[(s["perturbation"] == perturbation) | (s["perturbation"] == "none")]
    header = [f"{perturbation} level ({LEVEL_LABEL.get(perturbation, 'level')})"]
    for a in agents:
        header += [f"{AGENT_LABEL.get(a, a)} {value.split('_')[0]} reward", "collisions"]
    rows = []
    for level, g in s.groupby("level", sort=True):
        cells = [_level_text(level, perturbation)]
        for a in agents:
            r = g[g["agent"] == a]
            if len(r):
                r = r.iloc[0]
                cells += [_pm(r[f"{value}_mean"], r[f"{value}_std"]), f"{r['collision_rate']:.2f}"]
            else:
                cells += ["—", "—"]
        rows.append(cells)
    return to_markdown(header, rows)


def comparison_markdown(table, perturbation: str) -> str:
    """The paper's average reward beside ours, per level (ours ± std over episodes)."""

    paper = PAPER_TABLES[perturbation]
    header = [f"level ({LEVEL_LABEL[perturbation]})", "paper Trust-Nav avg", "ours Trust-Nav avg", "paper Det-Nav avg",
              "ours Det-Nav avg"]
    rows = []
    for level, g in table.groupby("level", sort=True):
        cells = [_level_text(level, perturbation)]
        for agent in PAPER_AGENTS:
            p = paper.get(float(level), {}).get(agent)
            cells.append(_pm(*p["avg"]) if p else "—")
            r = g[g["agent"] == agent]
            cells.append(_pm(r["avg_reward_mean"].iloc[0], r["avg_reward_std"].iloc[0]) if len(r) else "—")
        rows.append(cells)
    return to_markdown(header, rows)


def _paired(df, agent, pert, lo, hi, col):
    a = df[(df["agent"] == agent) & (df["perturbation"] == pert) & (df["level"] == lo)]
    b = df[(df["agent"] == agent) & (df["perturbation"] == pert) & (df["level"] == hi)]
    m = a.merge(b, on=["train_seed", "episode"], suffixes=("_lo", "_hi"))
    return m["train_seed"].to_numpy(), m[f"{col}_lo"].to_numpy(float), m[f"{col}_hi"].to_numpy(float)


def _change(lo: np.ndarray, hi: np.ndarray) -> float:
    """100 (mean hi − mean lo) / mean lo, or NaN when the base is not clearly positive (mean lo ≤ 2
    standard errors): a percentage of a reward indistinguishable from 0 means nothing."""
    base = lo.mean()
    se = _std(lo) / math.sqrt(len(lo)) if len(lo) > 1 else 0.0
    return 100.0 * (hi.mean() - base) / base if base > 0 and not base <= 2 * se else float("nan")


def relative_drops(df, n_boot: int = 2000, seed: int = 0):
    """Per agent and perturbation: max and avg reward at the lowest and the highest Table 2 level,
    the absolute and the relative change [%] (NaN where the base reward is not clearly positive:
    mean ≤ 2 standard errors), its paired-bootstrap std over evaluation episodes and, with several
    training seeds, the per-seed changes and their std."""
    import pandas as pd

    rng = np.random.default_rng(seed)
    rows = []
    for pert in ("gaussian", "fgsm"):
        for agent in PAPER_AGENTS:
            levels = sorted(df.loc[(df["perturbation"] == pert) & (df["agent"] == agent), "level"].unique())
            if len(levels) < 2:
                continue
            lo, hi = levels[0], levels[-1]
            row = {"perturbation": pert, "agent": agent, "from_level": lo, "to_level": hi}
            for stat, col in (("max", "max_reward"), ("avg", "reward")):
                seeds, a, b = _paired(df, agent, pert, lo, hi, col)
                row["pairs"] = len(a)
                row[f"{stat}_reward_from"], row[f"{stat}_reward_to"] = float(a.mean()), float(b.mean())
                row[f"{stat}_reward_change"] = float(b.mean() - a.mean())
                row[f"{stat}_reward_change_pct"] = _change(a, b)
                idx = rng.integers(0, len(a), size=(n_boot, len(a)))
                boots = np.array([_change(a[i], b[i]) for i in idx])
                row[f"{stat}_reward_change_pct_boot_std"] = _std(boots[np.isfinite(boots)]) if np.isfinite(boots).sum() > 1 else float("nan")
                per_seed = [_change(a[seeds == s], b[seeds == s]) for s in np.unique(seeds)]
                row[f"{stat}_reward_change_pct_seeds"] = ", ".join(f"{x:+.1f}" for x in per_seed)
                row[f"{stat}_reward_change_pct_seed_std"] = _std(per_seed) if len(per_seed) > 1 else float("nan")
            rows.append(row)
    return pd.DataFrame(rows)


def wilcoxon_variance(df, alpha: float = ALPHA):
    """Wilcoxon signed-rank test of the per-episode action variance at each level against the clean
    condition, paired by (training seed, evaluation episode); one-sided (greater). Columns: agent,
    perturbation, level, pairs, median_difference, statistic, p_value, significant, note."""
    import pandas as pd
    from scipy.stats import wilcoxon

    rows = []
    for agent in PAPER_AGENTS:
        clean = df[(df["agent"] == agent) & (df["perturbation"] == "none")][["train_seed", "episode", "mean_action_variance"]]
        for pert in ("gaussian", "fgsm"):
            sub = df[(df["agent"] == agent) & (df["perturbation"] == pert)]
            for level in sorted(sub["level"].unique()):
                m = sub[sub["level"] == level].merge(clean, on=["train_seed", "episode"], suffixes=("", "_clean"))
                d = (m["mean_action_variance"] - m["mean_action_variance_clean"]).to_numpy(float)
                row = {"agent": agent, "perturbation": pert, "level": float(level), "pairs": len(d),
                       "median_difference": float(np.median(d)) if len(d) else float("nan"),
                       "statistic": float("nan"), "p_value": float("nan"), "significant": False, "note": ""}
                if len(d) == 0:
                    row["note"] = "no clean episodes to pair with"
                elif np.all(d == 0):
                    row["note"] = "tr Σ_a ≡ 0 (point weights): no test"
                else:
                    res = wilcoxon(d, alternative="greater")
                    row["statistic"], row["p_value"] = float(res.statistic), float(res.pvalue)
                    row["significant"] = bool(res.pvalue < alpha)
                rows.append(row)
    return pd.DataFrame(rows)


def first_significant(wx) -> dict:
    """``{(agent, perturbation): level}`` of the first (lowest) level with p < α, or None."""
    out = {}
    for (agent, pert), g in wx.groupby(["agent", "perturbation"]):
        sig = g[g["significant"]].sort_values("level")
        out[(agent, pert)] = float(sig["level"].iloc[0]) if len(sig) else None
    return out


def _pct(value: float, sd: float, absolute: float) -> str:
    if not math.isfinite(value):
        return f"n/a (base reward not clearly > 0; change {absolute:+.1f})"
    return f"{value:+.1f} ± {sd:.1f} %" if math.isfinite(sd) else f"{value:+.1f} %"


def agent_comparison(df):
    """Per perturbation and level: Trust-Nav's minus Det-Nav's average reward, paired by (training
    seed, evaluation episode) — the same start for both — with the standard error of the mean
    difference and its z; ``leader`` names the agent ahead (``"tie"`` when |z| < 2)."""
    import pandas as pd

    rows = []
    for (pert, level), g in df.groupby(["perturbation", "level"], sort=True):
        t = g[g["agent"] == "trust-nav"][["train_seed", "episode", "reward"]]
        d = g[g["agent"] == "det-nav"][["train_seed", "episode", "reward"]]
        m = t.merge(d, on=["train_seed", "episode"], suffixes=("_trust", "_det"))
        if not len(m):
            continue
        diff = (m["reward_trust"] - m["reward_det"]).to_numpy(float)
        se = _std(diff) / math.sqrt(len(diff)) if len(diff) > 1 else float("nan")
        z = diff.mean() / se if se and math.isfinite(se) and se > 0 else float("nan")
        leader = "tie" if not math.isfinite(z) or abs(z) < 2 else ("trust-nav" if z > 0 else "det-nav")
        rows.append({"perturbation": pert, "level": float(level), "pairs": len(diff),
                     "trust_avg": float(m["reward_trust"].mean()), "det_avg": float(m["reward_det"].mean()),
                     "difference": float(diff.mean()), "se": se, "z": z, "leader": leader})
    return pd.DataFrame(rows)


def drops_markdown(ours, paper) -> str:
    """Our relative changes (± paired bootstrap; per-seed values with several seeds) beside the
    paper's, from its tables and from its text."""
    header = ["perturbation", "agent", "paper: avg reward change (tables)", "paper: text claims",
              "ours: avg reward change", "ours: max reward change"]
    rows = []
    for _, r in ours.iterrows():
        p = paper[(paper["perturbation"] == r["perturbation"]) & (paper["agent"] == r["agent"])]
        seeds = f"; seeds {r['avg_reward_change_pct_seeds']}" if isinstance(r["avg_reward_change_pct_seeds"], str) and "," in r["avg_reward_change_pct_seeds"] else ""
        rows.append([r["perturbation"], AGENT_LABEL[r["agent"]],
                     f"{p['avg_reward_change_pct'].iloc[0]:+.1f} %" if len(p) else "—",
                     f"{p['text_claim_pct'].iloc[0]:+.1f} %" if len(p) else "—",
                     _pct(r["avg_reward_change_pct"], r["avg_reward_change_pct_boot_std"], r["avg_reward_change"]) + seeds,
                     _pct(r["max_reward_change_pct"], r["max_reward_change_pct_boot_std"], r["max_reward_change"])])
    return to_markdown(header, rows)


def wilcoxon_markdown(wx) -> str:
    """The Wilcoxon table as Markdown."""
    header = ["agent", "perturbation", "level", "pairs", "median Δ tr Σ_a", "p (one-sided)", f"p < {ALPHA:g}"]
    rows = [[AGENT_LABEL[r["agent"]], r["perturbation"], f"{r['level']:g}", r["pairs"], f"{r['median_difference']:.2e}",
             f"{r['p_value']:.2g}" if math.isfinite(r["p_value"]) else (r["note"] or "—"),
             "yes" if r["significant"] else "no"] for _, r in wx.iterrows()]
    return to_markdown(header, rows)


def write_tables(df, out_dir) -> dict[str, pathlib.Path]:
    """Writes Table 3 and 4 (CSV + Markdown, ours; and ours beside the paper's), the relative
    drops (ours and the paper's) and the Wilcoxon table into ``out_dir``; returns name → path."""

    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {}
    for pert, name in TABLE_NAMES.items():
        t = reward_table(df, pert)
        t.to_csv(out / f"{name}.csv", index=False)
        (out / f"{name}.md").write_text(reward_table_markdown(t, pert))
        (out / f"{name}_vs_paper.md").write_text(comparison_markdown(t, pert))
        paths[name] = out / f"{name}.csv"
        paths[f"{name}_md"] = out / f"{name}.md"
        paths[f"{name}_vs_paper"] = out / f"{name}_vs_paper.md"
    for pert, name in AUDIT_TABLES.items():
        if (df["perturbation"] == pert).any():
            t = reward_table(df, pert)
            t.to_csv(out / f"{name}.csv", index=False)
            (out / f"{name}.md").write_text(reward_table_markdown(t, pert))
            paths[name], paths[f"{name}_md"] = out / f"{name}.csv", out / f"{name}.md"
    drops, pdrops = relative_drops(df), paper_drops()
    drops.to_csv(out / "drops.csv", index=False)
    pdrops.to_csv(out / "drops_paper.csv", index=False)
    (out / "drops.md").write_text(drops_markdown(drops, pdrops))
    wx = wilcoxon_variance(df)
    wx.to_csv(out / "wilcoxon.csv", index=False)
    (out / "wilcoxon.md").write_text(wilcoxon_markdown(wx))
    condition_summary(df).to_csv(out / "conditions.csv", index=False)
    agent_comparison(df).to_csv(out / "comparison.csv", index=False)
    paths["comparison"] = out / "comparison.csv"
    paths.update(drops=out / "drops.csv", drops_paper=out / "drops_paper.csv", drops_md=out / "drops.md",
                 wilcoxon=out / "wilcoxon.csv", wilcoxon_md=out / "wilcoxon.md", conditions=out / "conditions.csv")
    return paths


# ---------------------------------------------------------------------------- Figs. 3–6
FIG5_STDS = (0.0, 0.1, 0.2, 0.3)  # the noise stds of the paper's Fig. 5


def observation_examples(stds=FIG5_STDS, seed: int = 3, depth_width: int = 128, depth_height: int = 64,
                         steps: int = 0) -> dict:
    """LiDAR observations and depth-camera views of one pose under Gaussian noise of each std.

    The LiDAR part of the agents' observation (360 ranges / 3.5 m) gets :func:`gaussian_noise`
    (clipped); the depth view is :func:`~trustnav_core.world.depth.depth_image` of the depth strip
    seen from the same pose, with per-pixel Gaussian noise (the paper perturbed depth images). The
    same standard normals are scaled by every std (one generator seed). ``steps`` forward steps
    after the reset move the robot off its start.
    """
    import gymnasium

    import trustnav_core  # noqa: F401
    from trustnav_core.attacks import gaussian_noise
    from trustnav_core.world.depth import depth_image

    lidar_env = gymnasium.make("trustnav/TurtleBot-v0")
    depth_env = gymnasium.make("trustnav/TurtleBot-v0", observation="depth", depth_width=depth_width)
    try:
        obs, _ = lidar_env.reset(seed=seed)
        dobs, _ = depth_env.reset(seed=seed)
        for _ in range(steps):
            obs, *_ = lidar_env.step(0)
            dobs, *_ = depth_env.step(0)
    finally:
        lidar_env.close()
        depth_env.close()
    n = lidar_env.unwrapped.lidar.n_beams
    ranges = obs[:n]
    image = depth_image(dobs[:depth_width], height=depth_height)
    lidar, depth = [], []
    for std in stds:
        lidar.append(gaussian_noise(ranges, std, np.random.default_rng(seed)))
        depth.append(gaussian_noise(image, std, np.random.default_rng(seed + 1)))
    return {"stds": tuple(stds), "lidar": lidar, "depth": depth, "angles": np.arange(n) * 2 * np.pi / n,
            "range_max": float(lidar_env.unwrapped.lidar.range_max)}


def write_figures(df, out_dir, metrics: dict | None = None, dpi: int = 120) -> dict[str, pathlib.Path]:
    """Saves Fig. 3 (if training ``metrics`` ``{(agent, seed): DataFrame}`` are given), Fig. 4, 5 and
    6 as PNG files in ``out_dir``; returns name → path."""
    import matplotlib.pyplot as plt

    from trustnav_core.viz import robustness as viz

    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    figs = {}
    if metrics:
        figs["fig3_training"] = viz.training_curves(metrics)
    figs["fig4_rewards"] = viz.reward_panels(df)
    figs["fig5_observations"] = viz.observation_panels(observation_examples())
    figs["fig6_snr"] = viz.snr_panels(condition_summary(df), first_significant(wilcoxon_variance(df)))
    paths = {}
    for name, fig in figs.items():
        paths[name] = out / f"{name}.png"
        fig.savefig(paths[name], dpi=dpi)
        plt.close(fig)
    return paths


# ----------------------------------------------- train, sweep, tabulate, plot: one call
def train_task(task: dict) -> str:
    """Engine task: ``ensure_trained(agent, preset, seed, out_dir)``; returns the checkpoint path."""
    from trustnav_core.experiments.sweep import ensure_trained

    ensure_trained(task["agent"], task["preset"], task["seed"], task["out_dir"], progress=False,
                   on_mismatch=task.get("on_mismatch", "error"))
    return str(pathlib.Path(task["out_dir"]) / "checkpoint.pt")


def _finished(run: pathlib.Path) -> bool:
    from trustnav_core.agents import CheckpointError, load_checkpoint

    try:
        return bool(load_checkpoint(run / "checkpoint.pt").get("finished"))
    except (FileNotFoundError, CheckpointError):
        return False


def reproduce(preset: str = "teaching", out_dir="reproduce", *, seeds=None, episodes: int | None = None,
              max_steps: int | None = None, engine="local", workers: int | None = None, runs_dir=None,
              progress: bool = True, on_mismatch: str = "error", log=print) -> dict:
    """Train, sweep, tabulate, plot (see the module docstring). Returns a dict of output paths and
    ``timings`` (seconds per stage). ``seeds``/``episodes``/``max_steps`` override the sweep preset."""
    from tqdm import tqdm  # the text bar: tqdm.auto warns in kernels without ipywidgets

    from trustnav_core.agents import read_metrics
    from trustnav_core.experiments.sweep import checkpoint_paths, get_engine, get_sweep_preset, run_sweep

    changes = {k: v for k, v in (("seeds", tuple(seeds) if seeds is not None else None), ("episodes", episodes),
                                 ("max_steps", max_steps)) if v is not None}
    config = get_sweep_preset(preset, **changes)
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    runs = pathlib.Path(runs_dir) if runs_dir is not None else out / "runs"
    eng = get_engine(engine, workers)
    timings = {}
    log(f"reproduce --preset {preset}: {len(config.agents)} agents × {len(config.seeds)} training seeds "
        f"{list(config.seeds)}, {len(config.conditions())} conditions × {config.episodes} episodes "
        f"(max {config.max_steps or 1500} steps), engine {eng.name} with {eng.workers} worker(s) → {out}")

    # 1. train (the longer Trust-Nav runs first)
    t0 = time.perf_counter()
    tasks = [{"agent": a, "preset": config.preset, "seed": s, "out_dir": str(runs / f"{a}-seed{s}"),
              "on_mismatch": on_mismatch} for a in config.agents for s in config.seeds]
    todo = [t for t in tasks if not _finished(pathlib.Path(t["out_dir"]))]
    with tqdm(total=len(tasks), initial=len(tasks) - len(todo), desc="training", unit="run", disable=not progress) as bar:
        for task, _ in eng.map(train_task, todo):
            bar.update(1)
            bar.set_postfix_str(f"{task['agent']} seed {task['seed']}")
    timings["train_s"] = time.perf_counter() - t0

    # 2. sweep
    t0 = time.perf_counter()
    df = run_sweep(config, checkpoint_paths(runs, config.agents, config.seeds), out / "sweep", engine=eng,
                   progress=progress, on_mismatch=on_mismatch)
    timings["sweep_s"] = time.perf_counter() - t0

    # 3–4. tables and figures
    t0 = time.perf_counter()
    tables = write_tables(df, out / "tables")
    metrics = {(a, s): read_metrics(runs / f"{a}-seed{s}") for a in config.agents for s in config.seeds}
    figures = write_figures(df, out / "figures", metrics)
    timings["tables_figures_s"] = time.perf_counter() - t0
    wx = wilcoxon_variance(df)
    report = out / "REPORT.md"
    report.write_text(_report(preset, config, tables, figures, first_significant(wx), timings, out))
    (out / "timings.json").write_text(json.dumps(timings, indent=2) + "\n")
    log(f"done in {sum(timings.values()):.0f} s (train {timings['train_s']:.0f} s, sweep {timings['sweep_s']:.0f} s, "
        f"tables and figures {timings['tables_figures_s']:.0f} s); report: {report}")
    return {"results": out / "sweep" / "results.csv", "tables": tables, "figures": figures, "report": report,
            "timings": timings, "runs": runs}


def _report(preset, config, tables, figures, first_sig, timings, out) -> str:
    rel = lambda p: pathlib.Path(p).relative_to(out).as_posix()  # noqa: E731
    lines = [f"# Robustness study, preset `{preset}`", "",
             f"Agents: {', '.join(config.agents)}; training preset `{config.preset}`, seeds {list(config.seeds)}; "
             f"{config.episodes} evaluation episodes per condition and seed (evaluation seed {config.eval_seed}, "
             f"episodes of at most {config.max_steps or 1500} steps); perturbed part of the state: `{config.part}`.", "",
             "Wall time [s]: " + ", ".join(f"{k[:-2]} {v:.0f}" for k, v in timings.items()), "",
             "## Table 3 (Gaussian noise; mean ± std over episodes)", "", pathlib.Path(tables["table3_md"]).read_text(),
             "## Table 4 (FGSM; mean ± std over episodes)", "", pathlib.Path(tables["table4_md"]).read_text(),
             "## Relative change of the reward from the lowest to the highest level", "",
             pathlib.Path(tables["drops_md"]).read_text(),
             "## Wilcoxon signed-rank test of the action variance against the clean condition", ""]
    for (agent, pert), level in sorted(first_sig.items()):
        lines.append(f"- {agent}, {pert}: first significant level (p < 0.01): {level if level is not None else 'none'}")
    lines += ["", pathlib.Path(tables["wilcoxon_md"]).read_text(), "## Figures", ""]
    lines += [f"- ![{name}]({rel(p)})" for name, p in figures.items()]
    return "\n".join(lines) + "\n"
