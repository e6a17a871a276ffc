"""The paper's robustness numbers, as printed (Tables 3 and 4, and the claims of §5), for comparison.

Book chapter 9. Values are (mean, ±) pairs exactly as the tables print them; the paper does not say
over what the ± is taken (200 episodes per condition, §4.2).
"""

from __future__ import annotations

__all__ = ["TABLE3", "TABLE4", "PAPER_TABLES", "TEXT_DROPS", "paper_table", "paper_drops"]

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
