"""The decisive study's analysis: from its files to per-seed scores, endpoints, tests and verdicts.

Book chapter 9. The study folder (``results/study/`` by default, or ``$TRUSTNAV_STUDY_DIR``) holds

- ``competence.csv`` — one row per (agent, seed), the competence gate of chapter 7b
  (:mod:`trustnav_core.experiments.competence`);
- ``sweep/results.csv`` — one row per evaluation episode (:data:`~trustnav_core.experiments.sweep.RESULT_COLUMNS`);
- ``anchors.json`` — ``random_return`` and ``reference_return`` (the normalisation anchors), ``max_steps``;
- ``manifest.json`` — provenance (:mod:`trustnav_core.experiments.manifest`).

The **unit is the training seed** (Agarwal et al., NeurIPS 2021; :mod:`.statistics`): episodes are
averaged within a seed first, then normalised, s = (R̄ − R_random) / (R_reference − R_random)
(random policy 0, forward-at-every-step 1; Eq. 10 pays +1 per forward step). The pre-registered
endpoints (chapter 9, written before the results) are per-seed mean drops over a perturbation
kind's levels, E = mean_level (s_clean − s_level): E1 Gaussian noise, E2 FGSM on each agent's own
objective (Eq. 19); secondary S1 FGSM and S2 PGD on the objective common to every arm. Nothing here
knows the levels: they are read from the data.
"""

from __future__ import annotations

import json
import os
import pathlib
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import stats as sps

from trustnav_core.experiments import statistics as st

__all__ = ["ARMS", "ARM_LABEL", "COMPARISONS", "ENDPOINTS", "STUDY_DIR_ENV", "ALPHA", "Study", "default_study_dir",
           "load_study", "seed_scores", "endpoints", "compare_arms", "iqm_curves", "profiles", "profile_levels",
           "variance_test", "competence_counts", "tables_beside_paper", "paper_gap", "gap_in_score_points", "verdict", "headline", "attribution", "analyse"]

from trustnav_core.experiments.study import ARMS  # noqa: E402  (the study's arms, one list)
ARM_LABEL = {"trust-nav": "Trust-Nav", "det-nav": "Det-Nav", "det-nav-gauss": "control (Det-Nav, Gaussian ℓ)"}
# (better-hypothesised arm X, arm Y, what the contrast isolates)
COMPARISONS = (("trust-nav", "det-nav", "the paper's claim"),
               ("trust-nav", "det-nav-gauss", "the variational weights"),
               ("det-nav-gauss", "det-nav", "the training recipe"))
# endpoint -> (perturbation kind, tier); Holm runs within (comparison, tier)
ENDPOINTS = {"E1": ("gaussian", "primary"), "E2": ("fgsm", "primary"),
             "S1": ("fgsm-common", "secondary"), "S2": ("pgd-common", "secondary")}
STUDY_DIR_ENV = "TRUSTNAV_STUDY_DIR"
ALPHA = 0.05


@dataclass
class Study:
    """The files of one study folder, read. ``results``: the sweep's episode rows (DataFrame)."""

    path: pathlib.Path
    competence: pd.DataFrame
    results: pd.DataFrame
    anchors: dict
    manifest: dict

    @property
    def synthetic(self) -> bool:
        return bool(self.manifest.get("synthetic", False))


def default_study_dir(root: pathlib.Path | None = None) -> pathlib.Path:
    """``$TRUSTNAV_STUDY_DIR`` if set, else ``<repo>/results/study``."""
    if os.environ.get(STUDY_DIR_ENV):
        return pathlib.Path(os.environ[STUDY_DIR_ENV])
    root = root or pathlib.Path(__file__).resolve().parents[2]
    return root / "results" / "study"


def _json(path: pathlib.Path) -> dict:
    from trustnav_core.records import RecordError

    try:
        data = json.loads(path.read_text())
    except ValueError as err:
        raise RecordError(f"{path} is not readable JSON ({err}); restore it from git or re-export the study") from None
    if not isinstance(data, dict):
        raise RecordError(f"{path} holds a {type(data).__name__}, expected a JSON object")
    return data


def _check_complete(path: pathlib.Path, results: pd.DataFrame, manifest: dict) -> None:
    """Refuse a sweep whose rows are not exactly runs × conditions × episodes of its manifest (a torn
    or cut file would otherwise move the endpoints without a word): no row missing, none twice,
    none extra. The manifest's ``sweep`` says what there should be (``checkpoints``: the runs,
    ``conditions``, ``episodes``)."""
    from trustnav_core.experiments.sweep import KEY_COLUMNS
    from trustnav_core.records import RecordError

    sweep = manifest.get("sweep")
    if not isinstance(sweep, dict) or not {"checkpoints", "conditions", "episodes"} <= set(sweep):
        raise RecordError(f"{path / 'manifest.json'} does not say what the sweep holds (its 'sweep' needs checkpoints, "
                          "conditions and episodes), so sweep/results.csv cannot be checked complete; re-export the study")
    runs = sorted(sweep["checkpoints"])
    expected = {(run.rsplit("-seed", 1)[0], int(run.rsplit("-seed", 1)[1]), kind, float(level), k)
                for run in runs for kind, level in sweep["conditions"] for k in range(int(sweep["episodes"]))}
    keys = list(zip(*(results[c] for c in KEY_COLUMNS)))
    have = {(a, int(s), p, float(x), int(e)) for a, s, p, x, e in keys}
    twice = len(keys) - len(have)
    missing, extra = expected - have, have - expected
    if missing or extra or twice:
        example = sorted(missing or extra)[:2]
        raise RecordError(f"{path / 'sweep/results.csv'} holds {len(keys)} rows, its manifest expects {len(expected)} "
                          f"({len(runs)} runs × {len(sweep['conditions'])} conditions × {sweep['episodes']} episodes): "
                          f"{len(missing)} missing, {len(extra)} not in the manifest, {twice} twice (e.g. {example}); "
                          "a cut or mixed file: restore it from git, or finish the sweep (trustnav study --phases sweep export)")


def load_study(path) -> Study:
    """Read a study folder (see the module docstring); raises ``FileNotFoundError`` naming what is
    missing, and :class:`~trustnav_core.records.RecordError` naming the file (and line) of a torn,
    malformed or incomplete one — every row the manifest expects, each once."""
    from trustnav_core.experiments.sweep import read_results, RESULT_COLUMNS
    from trustnav_core.records import RecordError, read_table

    path = pathlib.Path(path)
    files = {k: path / f for k, f in (("competence", "competence.csv"), ("results", "sweep/results.csv"),
                                       ("anchors", "anchors.json"), ("manifest", "manifest.json"))}
    missing = [str(p) for p in files.values() if not p.is_file()]
    if missing:
        raise FileNotFoundError(f"study folder incomplete, missing: {missing}")
    manifest = _json(files["manifest"])
    results = pd.DataFrame(read_results(files["results"]), columns=list(RESULT_COLUMNS))
    _check_complete(path, results, manifest)
    header, rows = read_table(files["competence"], required=("agent", "seed", "competent"), integer=("seed", "competent"))
    comp = pd.DataFrame(rows, columns=header)
    if not comp["competent"].isin([0, 1]).all():
        raise RecordError(f"{files['competence']}: 'competent' must be 0 or 1, found {sorted(set(comp['competent']))}")
    anchors = _json(files["anchors"])
    for key in ("random_return", "reference_return"):
        if not isinstance(anchors.get(key), (int, float)) or isinstance(anchors.get(key), bool):
            raise RecordError(f"{files['anchors']} lacks a number {key!r} (found {anchors.get(key)!r})")
    if not anchors["reference_return"] > anchors["random_return"]:
        raise ValueError(f"{files['anchors']}: reference_return must exceed random_return, got {anchors}")
    return Study(path, comp, results, anchors, manifest)


def seed_scores(study: Study) -> pd.DataFrame:
    """One row per (agent, train_seed, perturbation, level): ``episodes``, ``reward`` (mean return),
    ``max_reward`` (mean peak running return), ``score`` (normalised, from the mean return),
    ``variance`` (mean tr Σ_a), ``collision_rate``, ``competent`` (0/1 from competence.csv; 0 where
    the seed has no competence row)."""
    r = study.results
    g = r.groupby(["agent", "train_seed", "perturbation", "level"], sort=True)
    out = g.agg(episodes=("reward", "size"), reward=("reward", "mean"), max_reward=("max_reward", "mean"),
                variance=("mean_action_variance", "mean"), collision_rate=("collisions", "mean")).reset_index()
    lo, hi = study.anchors["random_return"], study.anchors["reference_return"]
    out["score"] = (out["reward"] - lo) / (hi - lo)
    flag = {(a, int(s)): int(c) for a, s, c in zip(study.competence["agent"], study.competence["seed"],
                                                  study.competence["competent"])}
    out["competent"] = [flag.get((a, int(s)), 0) for a, s in zip(out["agent"], out["train_seed"])]
    return out


def _subset(scores: pd.DataFrame, subset: str) -> pd.DataFrame:
    if subset == "all":
        return scores
    if subset == "competent":
        return scores[scores["competent"] == 1]
    raise ValueError(f"subset must be 'all' or 'competent', got {subset!r}")


def endpoints(scores: pd.DataFrame, subset: str = "all") -> pd.DataFrame:
    """Per (agent, train_seed): ``s_clean`` and each endpoint of :data:`ENDPOINTS`, the mean over the
    kind's levels of s_clean − s_level (positive: the score fell). NaN where a kind is absent for
    the seed (a partial study) or the seed has no clean row."""
    sc = _subset(scores, subset)
    rows = []
    for (agent, seed), g in sc.groupby(["agent", "train_seed"], sort=True):
        clean = g.loc[g["perturbation"] == "none", "score"]
        row = {"agent": agent, "train_seed": int(seed), "competent": int(g["competent"].iloc[0]),
               "s_clean": float(clean.iloc[0]) if len(clean) else np.nan}
        for name, (kind, _) in ENDPOINTS.items():
            lv = g.loc[g["perturbation"] == kind, "score"]
            row[name] = float(np.mean(row["s_clean"] - lv)) if len(lv) and len(clean) else np.nan
            row[f"{name}_levels"] = len(lv)
        rows.append(row)
    return pd.DataFrame(rows)


def compare_arms(ep: pd.DataFrame, reps: int = 2000, rng=0) -> pd.DataFrame:
    """Every comparison of :data:`COMPARISONS` × endpoint present: ``n_x``, ``n_y``, ``iqm_x``,
    ``iqm_y`` (IQM of the per-seed drops), ``diff`` = iqm_y − iqm_x (positive: X degrades less) with a
    bootstrap CI ``diff_lo``/``diff_hi`` (seeds resampled within each arm), ``poi`` = P(X degrades
    less than Y) with CI, ``p`` (two-sided Mann–Whitney) and ``p_holm`` (Holm within the comparison's
    tier: E1/E2 together, S1/S2 together)."""
    rng = np.random.default_rng(rng)
    rows = []
    for x_arm, y_arm, isolates in COMPARISONS:
        for name, (kind, tier) in ENDPOINTS.items():
            x = ep.loc[ep["agent"] == x_arm, name].dropna().to_numpy()
            y = ep.loc[ep["agent"] == y_arm, name].dropna().to_numpy()
            row = {"x": x_arm, "y": y_arm, "isolates": isolates, "endpoint": name, "perturbation": kind, "tier": tier,
                   "n_x": len(x), "n_y": len(y)}
            if len(x) >= 2 and len(y) >= 2:
                d = st.difference_ci(y, x, reps=reps, rng=rng)  # drop of Y minus drop of X
                poi = st.probability_of_improvement(-x, -y, reps=reps, rng=rng)  # smaller drop is better
                row.update(iqm_x=float(st.iqm(x)), iqm_y=float(st.iqm(y)), diff=d["estimate"], diff_lo=d["lo"],
                           diff_hi=d["hi"], poi=poi["estimate"], poi_lo=poi["lo"], poi_hi=poi["hi"],
                           p=st.mann_whitney_p(x, y))
            rows.append(row)
    out = pd.DataFrame(rows)
    for col in ("iqm_x", "iqm_y", "diff", "diff_lo", "diff_hi", "poi", "poi_lo", "poi_hi", "p"):
        if col not in out:
            out[col] = np.nan
    out["p_holm"] = np.nan
    for _, idx in out.groupby(["x", "y", "tier"]).groups.items():
        out.loc[idx, "p_holm"] = st.holm(out.loc[idx, "p"].to_numpy())
    return out


def iqm_curves(scores: pd.DataFrame, subset: str = "all", reps: int = 2000, rng=0) -> pd.DataFrame:
    """Per (agent, perturbation, level): IQM of the per-seed normalised scores with a 95 %
    bootstrap CI over seeds and ``n``. The clean row is repeated as level 0 of every kind."""
    rng = np.random.default_rng(rng)
    sc = _subset(scores, subset)
    kinds = [k for k in sc["perturbation"].unique() if k != "none"]
    rows = []
    for (agent, kind, level), g in sc.groupby(["agent", "perturbation", "level"], sort=True):
        s = g["score"].to_numpy()
        ci = st.bootstrap_ci(s, reps=reps, rng=rng) if len(s) >= 2 else {"estimate": float(s.mean()), "lo": np.nan, "hi": np.nan}
        for k in (kinds if kind == "none" else [kind]):
            rows.append({"agent": agent, "perturbation": k, "level": float(level), "clean": kind == "none",
                         "n": len(s), "iqm": ci["estimate"], "lo": ci["lo"], "hi": ci["hi"]})
    return pd.DataFrame(rows).sort_values(["agent", "perturbation", "level"]).reset_index(drop=True)


def profile_levels(scores: pd.DataFrame) -> dict[str, float]:
    """The pre-registered mid-strength level of each perturbation kind: the upper median of the
    kind's levels present in the data (index ``len // 2`` of the sorted levels)."""
    out = {}
    for kind, g in scores[scores["perturbation"] != "none"].groupby("perturbation"):
        lv = sorted(g["level"].unique())
        out[kind] = float(lv[len(lv) // 2])
    return out


def profiles(scores: pd.DataFrame, subset: str = "all", taus=None, reps: int = 2000, rng=0) -> pd.DataFrame:
    """Performance profiles (fraction of seeds with s > τ, bootstrap band) per agent, at the clean
    condition and at each kind's :func:`profile_levels` level. Long format: agent, condition, tau,
    fraction, lo, hi, n."""
    rng = np.random.default_rng(rng)
    sc = _subset(scores, subset)
    taus = np.linspace(-0.25, 1.0, 51) if taus is None else np.asarray(taus, float)
    conds = [("none", 0.0)] + sorted(profile_levels(scores).items())
    rows = []
    for agent in sc["agent"].unique():
        for kind, level in conds:
            s = sc[(sc["agent"] == agent) & (sc["perturbation"] == kind) & np.isclose(sc["level"], level)]["score"].to_numpy()
            if len(s) == 0:
                continue
            pp = st.performance_profile(s, taus, reps=reps, rng=rng)
            label = "clean" if kind == "none" else f"{kind} {level:g}"
            for i, tau in enumerate(taus):
                rows.append({"agent": agent, "condition": label, "tau": tau, "fraction": pp["fraction"][i],
                             "lo": pp["lo"][i], "hi": pp["hi"][i], "n": len(s)})
    return pd.DataFrame(rows)


def variance_test(scores: pd.DataFrame, subset: str = "all") -> pd.DataFrame:
    """Does tr Σ_a rise with the level? Per seed, Spearman ρ of its per-condition mean tr Σ_a
    against the level (clean = level 0), within each perturbation kind; then a two-sided Wilcoxon
    signed-rank test of the seeds' ρ against 0 (exact without ties, else the normal approximation
    with scipy's tie and zero corrections), Holm over Gaussian and FGSM for each agent. Agents whose
    variance is identically 0 (point weights) are reported as not testable (p NaN)."""
    sc = _subset(scores, subset)
    rows = []
    for agent, ga in sc.groupby("agent", sort=True):
        for kind in sorted(k for k in ga["perturbation"].unique() if k != "none"):
            rhos = []
            for _, g in ga.groupby("train_seed"):
                g = g[(g["perturbation"] == kind) | (g["perturbation"] == "none")]
                v = g["variance"].to_numpy()
                if len(g) >= 3 and np.all(np.isfinite(v)) and np.ptp(v) > 0:
                    rhos.append(float(sps.spearmanr(g["level"], v).statistic))
            rhos = np.array(rhos)
            row = {"agent": agent, "perturbation": kind, "n_seeds": len(rhos),
                   "median_rho": float(np.median(rhos)) if len(rhos) else np.nan,
                   "positive": int((rhos > 0).sum()), "p": np.nan}
            if len(rhos) >= 2 and np.any(rhos != 0):
                # exact null distribution where it is valid (no ties, no zeros, n ≤ 50), else the normal one
                exact = len(rhos) <= 50 and len(np.unique(np.abs(rhos))) == len(rhos) and np.all(rhos != 0)
                row["p"] = float(sps.wilcoxon(rhos, alternative="two-sided", method="exact" if exact else "asymptotic").pvalue)
            rows.append(row)
    out = pd.DataFrame(rows)
    out["p_holm"] = np.nan
    for kinds in (("gaussian", "fgsm"),):  # the pre-registered family; other kinds are descriptive
        for agent, idx in out[out["perturbation"].isin(kinds)].groupby("agent").groups.items():
            out.loc[idx, "p_holm"] = st.holm(out.loc[idx, "p"].to_numpy())
    return out


def competence_counts(study: Study) -> pd.DataFrame:
    """Per arm: competent seeds k of n (competence.csv), the rate with its Wilson 95 % interval,
    and the seeds the sweep has for that arm."""
    from trustnav_core.experiments.competence import wilson_interval

    rows = []
    in_sweep = study.results.groupby("agent")["train_seed"].nunique().to_dict()
    for agent, g in study.competence.groupby("agent", sort=False):
        k, n = int(g["competent"].sum()), len(g)
        lo, hi = wilson_interval(k, n)
        rows.append({"agent": agent, "competent": k, "n": n, "rate": k / n if n else np.nan, "wilson_lo": lo,
                     "wilson_hi": hi, "seeds_in_sweep": int(in_sweep.get(agent, 0))})
    return pd.DataFrame(rows).set_index("agent")


def tables_beside_paper(scores: pd.DataFrame, kind: str, subset: str = "all", reps: int = 2000, rng=0) -> pd.DataFrame:
    """Our Table 3 (``kind="gaussian"``) or 4 (``"fgsm"``) with CIs across seeds, beside the paper's:
    per level (clean included) and agent, the mean over seeds of the per-seed mean return (``avg``)
    and of the mean peak running return (``max``), each with a 95 % bootstrap CI across seeds, and
    the paper's (mean, ±) at the same level where it has one."""
    from trustnav_core.experiments.paper import PAPER_TABLES

    rng = np.random.default_rng(rng)
    sc = _subset(scores, subset)
    sc = sc[(sc["perturbation"] == kind) | (sc["perturbation"] == "none")]
    paper = PAPER_TABLES.get(kind, {})
    rows = []
    for (level, agent), g in sc.groupby(["level", "agent"], sort=True):
        row = {"level": float(level), "agent": agent, "n": len(g)}
        for stat, col in (("avg", "reward"), ("max", "max_reward")):
            v = g[col].to_numpy()
            ci = st.bootstrap_ci(v, statistic=np.mean, reps=reps, rng=rng) if len(v) >= 2 else {"lo": np.nan, "hi": np.nan}
            row.update({f"{stat}_mean": float(v.mean()), f"{stat}_lo": ci["lo"], f"{stat}_hi": ci["hi"]})
        p = next((paper[lv].get(agent) for lv in paper if np.isclose(lv, level)), None)
        row["paper_avg"], row["paper_avg_pm"] = (p["avg"] if p else (np.nan, np.nan))
        row["paper_max"], row["paper_max_pm"] = (p["max"] if p else (np.nan, np.nan))
        rows.append(row)
    return pd.DataFrame(rows)


def paper_gap(kind: str) -> float:
    """The paper's own Det-Nav − Trust-Nav gap of the endpoint, from its Table 3 (``gaussian``) or
    4 (``fgsm``): each agent's mean over the levels above the lowest of its relative drop from the
    lowest (practically clean) level, in units of that clean reward. NaN for kinds the paper lacks."""
    from trustnav_core.experiments.paper import PAPER_TABLES

    if kind not in PAPER_TABLES:
        return float("nan")
    t = PAPER_TABLES[kind]
    lo, rest = min(t), sorted(t)[1:]
    drop = {a: np.mean([(t[lo][a]["avg"][0] - t[lv][a]["avg"][0]) / t[lo][a]["avg"][0] for lv in rest])
            for a in ("trust-nav", "det-nav")}
    return float(drop["det-nav"] - drop["trust-nav"])


def gap_in_score_points(relative_gap: float, clean_return: float, anchors: dict) -> float:
    """A relative drop (or a gap of relative drops, :func:`paper_gap`) converted into normalised
    score points: a drop d of the clean reward R̄_clean is d · R̄_clean in reward, and a reward
    difference ΔR is ΔR / (R_reference − R_random) score points, so the factor is
    R̄_clean / (R_reference − R_random). It is not s_clean = (R̄_clean − R_random) /
    (R_reference − R_random), which leaves out R_random (at results/study's anchors s_clean is
    1.34× the right factor). ``anchors``: ``random_return`` and ``reference_return``."""
    span = anchors["reference_return"] - anchors["random_return"]
    return float(relative_gap * clean_return / span)


def verdict(row, target: float = float("nan"), alpha: float = ALPHA) -> tuple[str, str]:
    """The pre-registered reading of one comparison row of :func:`compare_arms` (X vs Y):

    - ``"reproduced"``: Holm-adjusted p < α **and** the CI of diff lies above 0 (X degrades less);
    - ``"refuted"``: the CI's upper end lies below ``target`` (the paper's effect, when it has one;
      0 otherwise — then it is "X degrades more", significant as above);
    - ``"not resolvable at this scale"``: anything else (the CI contains both 0 and the target).

    Returns ``(label, sentence)``; the sentence quotes the numbers."""
    name = f"{ARM_LABEL.get(row['x'], row['x'])} vs {ARM_LABEL.get(row['y'], row['y'])}"
    if not np.isfinite(row.get("diff", np.nan)):
        return "not resolvable at this scale", f"{name}, {row['endpoint']}: too few seeds (n = {row['n_x']}, {row['n_y']})."
    nums = (f"drop difference {row['diff']:+.3f} (95 % CI {row['diff_lo']:+.3f} to {row['diff_hi']:+.3f}), "
            f"P({ARM_LABEL.get(row['x'], row['x'])} degrades less) = {row['poi']:.2f} "
            f"[{row['poi_lo']:.2f}, {row['poi_hi']:.2f}], Holm-adjusted p = {row['p_holm']:.3g}, "
            f"n = {row['n_x']} and {row['n_y']} seeds")
    significant = row["p_holm"] < alpha
    bar = target if np.isfinite(target) else 0.0
    if significant and row["diff_lo"] > 0:
        size = ""
        if np.isfinite(target) and row["diff_hi"] < target:
            size = f", but smaller than the paper's effect ({target:.3f})"
        return "reproduced", f"{name}, {row['endpoint']}: reproduced{size} — {nums}."
    if row["diff_hi"] < bar and (np.isfinite(target) or significant):
        how = "reversed (X degrades more)" if significant and row["diff_hi"] < 0 else f"the paper's effect ({target:.3f}) lies above the CI"
        return "refuted", f"{name}, {row['endpoint']}: refuted, {how} — {nums}."
    return "not resolvable at this scale", f"{name}, {row['endpoint']}: not resolvable at this scale — {nums}."


def headline(comparisons: pd.DataFrame) -> str:
    """One sentence on the paper's claim from the primary endpoints (Trust-Nav vs Det-Nav, E1 and
    E2, Holm over the two): which verdict each got, computed by :func:`verdict`."""
    prim = comparisons[(comparisons["x"] == "trust-nav") & (comparisons["y"] == "det-nav") & (comparisons["tier"] == "primary")]
    labels = dict(zip(prim["endpoint"], prim["verdict"]))
    kinds = {"E1": "Gaussian noise", "E2": "FGSM on each agent's own objective"}
    if len(set(labels.values())) == 1 and labels:
        v = next(iter(labels.values()))
        return f"The paper's claim that Trust-Nav degrades less than Det-Nav is {v} for both primary endpoints ({' and '.join(kinds[e] for e in labels)})."
    parts = [f"{v} under {kinds.get(e, e)} ({e})" for e, v in labels.items()]
    return "The paper's claim that Trust-Nav degrades less than Det-Nav is " + "; ".join(parts) + "."


def attribution(comparisons: pd.DataFrame, endpoint: str) -> str:
    """What the control arm says about ``endpoint``: whether Trust-Nav − control (the variational
    weights) and control − Det-Nav (the training recipe) differ significantly (Holm-adjusted p < α
    with the CI excluding 0, either sign)."""
    c = comparisons.set_index(["x", "y", "endpoint"])

    def reading(x, y):
        if (x, y, endpoint) not in c.index or not np.isfinite(c.loc[(x, y, endpoint), "diff"]):
            return None, "too few seeds"
        r = c.loc[(x, y, endpoint)]
        sig = r["p_holm"] < ALPHA and (r["diff_lo"] > 0 or r["diff_hi"] < 0)
        side = "less" if r["diff"] > 0 else "more"
        return sig, (f"{ARM_LABEL[x]} degrades {side} than {ARM_LABEL[y]} by {abs(r['diff']):.3f} "
                     f"(CI {r['diff_lo']:+.3f} to {r['diff_hi']:+.3f}, Holm-adjusted p = {r['p_holm']:.3g})")

    w_sig, w = reading("trust-nav", "det-nav-gauss")
    r_sig, rr = reading("det-nav-gauss", "det-nav")
    if w_sig is None or r_sig is None:
        return f"{endpoint}: the control arm cannot attribute the difference yet ({w}; {rr})."
    who = {(True, True): "both the variational weights and the training recipe contribute",
           (True, False): "the difference is the variational weights, not the recipe",
           (False, True): "the difference is the training recipe, not the variational weights",
           (False, False): "neither contrast is resolvable at this scale"}[(bool(w_sig), bool(r_sig))]
    return f"{endpoint}: {who} — weights: {w}; recipe: {rr}."


def analyse(study: Study, subsets=("all", "competent"), reps: int = 2000, rng=0) -> dict:
    """Everything chapter 9 shows, per subset: ``scores``, ``endpoints``, ``comparisons`` (with
    ``verdict`` and ``sentence`` columns), ``curves``, ``profiles``, ``variance``; plus
    ``competence`` and ``levels`` (per kind, from the data)."""
    scores = seed_scores(study)
    out = {"scores": scores, "competence": competence_counts(study),
           "levels": {k: sorted(g["level"].unique().tolist()) for k, g in scores[scores["perturbation"] != "none"].groupby("perturbation")}}
    # the paper's effect in score points: its relative gap times our clean reward (IQM over every
    # arm's seeds) over the normalising span (gap_in_score_points)
    clean = scores[scores["perturbation"] == "none"]["reward"]
    r_clean = float(st.iqm(clean)) if len(clean) else np.nan
    for subset in subsets:
        ep = endpoints(scores, subset)
        cmp_ = compare_arms(ep, reps=reps, rng=rng)
        targets = [gap_in_score_points(paper_gap(ENDPOINTS[e][0]), r_clean, study.anchors)
                   if (x, y) == ("trust-nav", "det-nav") else np.nan
                   for x, y, e in zip(cmp_["x"], cmp_["y"], cmp_["endpoint"])]
        cmp_["target"] = targets
        v = [verdict(r, t) for (_, r), t in zip(cmp_.iterrows(), targets)]
        cmp_["verdict"], cmp_["sentence"] = [a for a, _ in v], [b for _, b in v]
        out[subset] = {"endpoints": ep, "comparisons": cmp_, "curves": iqm_curves(scores, subset, reps, rng),
                       "profiles": profiles(scores, subset, reps=reps, rng=rng), "variance": variance_test(scores, subset)}
    return out
