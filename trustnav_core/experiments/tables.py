"""Tables 3 and 4, relative drops, and the Wilcoxon test of Fig. 6, from the sweep's tidy file.

Book chapter 9. All functions take the DataFrame of ``results.csv``
(:data:`~trustnav_core.experiments.sweep.RESULT_COLUMNS`, one row per episode).

Definitions (the paper gives none; chapter 9 says why these):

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
"""

from __future__ import annotations

import math
import pathlib

import numpy as np

from trustnav_core.registry import PAPER_AGENTS, REGISTRY

__all__ = ["ALPHA", "agent_comparison", "condition_summary", "reward_table", "reward_table_markdown", "comparison_markdown",
           "relative_drops", "wilcoxon_variance", "first_significant", "write_tables", "to_markdown",
           "load_results", "drops_markdown", "wilcoxon_markdown", "AGENT_LABEL", "TABLE_NAMES", "AUDIT_TABLES",
           "agents_table_markdown"]

ALPHA = 0.01  # significance level of the Wilcoxon test (§5.2: p < 0.01)
AGENT_LABEL = {**{name: spec.label for name, spec in REGISTRY.items()}, "ppo": "PPO (SB3)", "dqn": "DQN (SB3)"}
TABLE_NAMES = {"gaussian": "table3", "fgsm": "table4"}
AUDIT_TABLES = {"pgd": "table4_pgd"}  # the PGD audit of chapter 10b (no paper counterpart); written when present
LEVEL_LABEL = {"gaussian": "std", "fgsm": "ε", "pgd": "ε"}


def load_results(path):
    """``results.csv`` as a DataFrame (floats read back exactly)."""
    import pandas as pd

    return pd.read_csv(path, float_precision="round_trip")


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
    from trustnav_core.experiments.paper import PAPER_TABLES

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
    from trustnav_core.experiments.paper import paper_drops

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
