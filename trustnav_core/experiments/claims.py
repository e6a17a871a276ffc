"""The paper's claims C1–C7 on the canonical agents: the pre-registered tests, as code and as data.

``results/canonical/PROTOCOL.md`` is the source of truth; this module encodes its §3 (:data:`CLAIMS`)
and turns a study folder into one verdict per claim (:func:`claims_table`, ``claims.csv``)::

    python -m trustnav_core.experiments.claims STUDY_DIR [--timing timing.json] [--reps 10000]

**Inputs** (a study folder as :func:`~trustnav_core.experiments.study.load_study` reads it):

- ``sweep/results.csv`` — one row per evaluation episode (``sweep.RESULT_COLUMNS``); returns
  [reward units, Eq. 10], ``mean_action_variance`` tr Σ_a [prob²] averaged over the episode's
  ``steps`` frames, ``mean_snr_db`` (Eq. 20, applied perturbation) [dB]; a column
  ``mean_logit_variance`` (tr Σ_z) is used where present;
- ``anchors.json``, ``competence.csv``, ``manifest.json`` (read, not needed by every claim);
- optional ``warning.csv`` — ``agent, train_seed, k, score, auroc, positives, frames``: one AUROC per
  (arm, seed, horizon k [steps], score name) of "a collision within the next k steps" (C5, C6b);
- optional ``decomposition.csv`` — ``agent, train_seed, level, quantity, clean, value, ratio``
  (C4's mechanism, descriptive: :func:`decomposition_summary`);
- optional timing numbers (C6c, C7) passed as a dict (:func:`c7_rows` says its layout).

**Verdicts** (PROTOCOL §3, shared conventions): ``"reproduced"`` (the decision rule holds),
``"refuted"`` (the interval excludes the paper's effect, or significantly reverses it), else
``"not resolvable at n seeds"`` with ``seeds_needed`` (80 % power, the protocol's formulas) and a
``reason``. A claim whose inputs are absent (a file, an arm, a level) is not resolvable and its
reason says what is missing; no number is made up for it.

**Conventions.** The replicate is the training seed: episodes are averaged within a seed first
(:func:`~trustnav_core.experiments.study.seed_scores`), every seed counts (no competence
filter). Intervals are percentile bootstraps over seeds, 10,000 resamples by default, seeds drawn
within each arm (:func:`~trustnav_core.experiments.statistics.resample_rows`); a seed's numbers at
two levels are drawn together. Each claim draws from its own random stream, derived from ``rng``
and its id, so a claim's numbers do not depend on which other claims could be computed.

**Sign of a drop.** The protocol defines Δ% = 100 (R̄_hi − R̄_lo) / R̄_lo, negative when the return
falls. "Drop" below is −Δ% (positive when it falls): C2a bounds the drop by 13, and C1b/C2b test
drop(Det-Nav) − drop(Trust-Nav) > 0, "points of drop" (positive: Trust-Nav drops less), which is
what their rules (CI above 0, the paper's gap 13.5 or 2.8 points) require.
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys
import zlib
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from scipy import stats as sps

from trustnav_core.experiments import statistics as st
from trustnav_core.experiments import study as sa
from trustnav_core.experiments.paper import PAPER_TABLES

__all__ = ["ARMS", "SAMPLING_ARMS", "PLANNED_SEEDS", "REPRODUCED", "REFUTED", "OPEN", "VERDICTS", "REPS", "TABLE2",
           "WARNING_SCORE", "COLUMNS", "Claim", "CLAIMS", "claim", "relative_drop", "drop_pairs", "c1_c2_rows",
           "c3_cells", "c3_row", "frame_means", "c4_rows", "c5_auroc", "c5_rows", "c6_rows", "c7_rows",
           "read_warning", "read_decomposition", "decomposition_summary", "claims_table", "write_claims_csv", "main"]

# ----------------------------------------------------------------------------------- constants
ARMS = ("trust-nav", "det-nav", "det-nav-gauss", "bbb", "mc-dropout")  # PROTOCOL §1
SAMPLING_ARMS = ("bbb", "mc-dropout")
PLANNED_SEEDS = {"trust-nav": 20, "det-nav": 20, "det-nav-gauss": 20, "bbb": 10, "mc-dropout": 10}
REPRODUCED, REFUTED, OPEN = "reproduced", "refuted", "not resolvable at n seeds"
VERDICTS = (REPRODUCED, REFUTED, OPEN)
REPS = 10_000  # bootstrap resamples and permutations (PROTOCOL §3)
ALPHA = 0.05  # every family but C4's
ALPHA_C4 = 0.01  # the paper's level for the Wilcoxon test (§5.2)
POWER = 0.8  # power at which seeds_needed resolves an open claim
MIN_SEEDS = 2  # per arm, for an interval to mean anything
# Table 2's levels (normalised units: Gaussian σ, FGSM ε), the levels of the paper's Tables 3 and 4
TABLE2 = {kind: tuple(sorted(PAPER_TABLES[kind])) for kind in ("gaussian", "fgsm")}
C1A_MARGIN = 5.0  # C1a: TOST margin [percentage points of Δ%], ten times the claimed 0.5 %
C2A_BOUND = 13.0  # C2a: non-inferiority bound on Trust-Nav's FGSM drop [%]: the claimed 8 % + 5 points
PAPER_GAP = {"gaussian": 13.5, "fgsm": 2.8}  # C1b/C2b: the smaller of the text's and the table's gaps [points]
SNR_LOW_DB = 20.0  # C4: "low SNR (e.g., SNR < 20 dB)" (§5.2)
WARNING_K = 10  # C5: horizon of "a collision within the next k steps" [steps] (2 s at 5 Hz)
MIN_POSITIVES = 5  # C5: a seed's AUROC counts only with at least 5 positive frames
AUROC_CHANCE = 0.5
# C5: the uncertainty score of each arm in warning.csv's ``score`` column (PROTOCOL §3, C5)
WARNING_SCORE = {"trust-nav": "action_variance", "det-nav": "entropy", "det-nav-gauss": "entropy",
                 "bbb": "sampled_variance", "mc-dropout": "sampled_variance"}
C7_RATIO = 1.10  # C7: "no overhead" holds within 1.10× the deterministic forward's median
COLUMNS = ("id", "claim", "where", "test", "estimate", "units", "ci_lo", "ci_hi", "ci_level", "p", "p_holm", "family",
           "alpha", "n_per_arm", "verdict", "seeds_needed", "reason")


# ----------------------------------------------------------------------------------- the claims
@dataclass(frozen=True)
class Claim:
    """One registered claim of PROTOCOL §3. ``quote``: the paper's words; ``where``: its section,
    figure or table; ``bound``: the margin, target or bound of the rule in ``units`` (NaN where the
    rule has none); ``family``: the Holm family (None: tested alone)."""

    id: str
    quote: str
    where: str
    test: str
    reproduced_if: str
    refuted_if: str
    bound: float = float("nan")
    units: str = ""
    alpha: float = ALPHA
    family: str | None = None
    arms: tuple = ()
    primary: bool = True
    notes: str = field(default="", compare=False)


_Q_C1 = "the average reward decreases by only (≈ 0.5 %) compared to (≈ 14 %) for Det-Nav"
_Q_C2 = "Trust-Nav experiences a larger drop (≈ 8 %) but still remains superior to Det-Nav's (≈ 18 %)"
_Q_C3 = "Trust-Nav consistently maintains higher maximum and average rewards across all noise conditions"
_Q_C4 = ("under low SNR (e.g., SNR < 20 dB), the action variance of Trust-Nav increases sharply … statistically "
         "significant according to a Wilcoxon signed-rank test (p < 0.01) when comparing action variance at high "
         "versus low SNR")
_Q_C5 = "validating variance as a meaningful uncertainty indicator; self-assessment"
_Q_C6 = ("sampling-based methods … computationally costly or unreliable (§2.1); Trust-Nav consistently outperforms "
         "baseline models (§6)")
_Q_C7 = "without requiring any additional sensing, data processing or computational overhead"


def _c4(kind: str, space: str) -> Claim:
    logit = space == "logit"
    what = "tr Σ_z (logit covariance)" if logit else "tr Σ_a (action covariance)"
    return Claim(
        f"C4-{kind}{'-logit' if logit else ''}", _Q_C4, "§5.2, Fig. 6",
        f"two-sided Wilcoxon signed-rank across Trust-Nav seeds of v_low − v_high, {what}; v_high: clean frames, "
        f"v_low: mean over the {kind} conditions with mean SNR < 20 dB of their frame-weighted means",
        "p_Holm < 0.01 and median difference > 0", "p_Holm < 0.01 and median difference < 0",
        units="prob²" if not logit else "logit²", alpha=ALPHA_C4, family="C4-logit" if logit else "C4",
        arms=("trust-nav",), primary=not logit,
        notes="secondary reading (logit space)" if logit else "a kind with no condition below 20 dB is untestable")


def _c6(endpoint: str, arm: str) -> Claim:
    units = {"E1": "score points", "E2": "score points", "clean": "score points", "auroc": "AUROC"}[endpoint]
    what = {"E1": "E1 (Gaussian) degradation, E_arm − E_Trust-Nav (positive: Trust-Nav degrades less)",
            "E2": "E2 (FGSM) degradation, E_arm − E_Trust-Nav (positive: Trust-Nav degrades less)",
            "clean": "clean normalised score, Trust-Nav − arm",
            "auroc": "C5's AUROC at k = 10, Trust-Nav − arm"}[endpoint]
    cid = f"C6b-{arm}" if endpoint == "auroc" else f"C6a-{endpoint}-{arm}"
    family = {"E1": "C6a", "E2": "C6a", "clean": "C6a-clean", "auroc": "C6b"}[endpoint]
    return Claim(cid, _Q_C6, "§2.1, §6 (implied)",
                 f"{what}: bootstrap CI (arms independent) and two-sided permutation test of the difference of means",
                 "Holm p < 0.05 and CI above 0 (Trust-Nav better)", "Holm p < 0.05 and CI below 0 (the arm better)",
                 units=units, family=family, arms=("trust-nav", arm), primary=endpoint in ("E1", "E2"))


CLAIMS: tuple[Claim, ...] = (
    Claim("C1a", _Q_C1, "§5.2; Table 3 (−0.5 %)",
          "Δ% of Trust-Nav, Gaussian σ 1e-4 → 0.5 (ratio of means over seeds), TOST with margin ±5 points",
          "the 90 % CI lies inside (−5, +5)", "the 95 % CI lies wholly outside (−5, +5)",
          bound=C1A_MARGIN, units="% (Δ%)", arms=("trust-nav",)),
    Claim("C1b", _Q_C1, "§5.2; Table 3 (−0.5 % vs −18.4 %)",
          "drop(Det-Nav) − drop(Trust-Nav), Gaussian σ 1e-4 → 0.5, two-sided permutation test of the difference "
          "(seeds permuted between arms)", "Holm p < 0.05 and the 95 % CI above 0",
          "the 95 % CI's upper end below the paper's smaller gap, 13.5 points",
          bound=PAPER_GAP["gaussian"], units="points of drop", family="C1b/C2b", arms=("trust-nav", "det-nav")),
    Claim("C2a", _Q_C2, "§5.2; Table 4 (−4.1 %)",
          "drop of Trust-Nav, FGSM ε 1e-4 → 0.1, non-inferiority with the bound 13 %",
          "the 95 % CI of the drop lies below 13", "the 95 % CI lies wholly above 13",
          bound=C2A_BOUND, units="% (drop)", arms=("trust-nav",)),
    Claim("C2b", _Q_C2, "§5.2; Table 4 (−4.1 % vs −6.9 %)",
          "drop(Det-Nav) − drop(Trust-Nav), FGSM ε 1e-4 → 0.1, two-sided permutation test of the difference",
          "Holm p < 0.05 and the 95 % CI above 0", "the 95 % CI's upper end below the paper's smaller gap, 2.8 points",
          bound=PAPER_GAP["fgsm"], units="points of drop", family="C1b/C2b", arms=("trust-nav", "det-nav")),
    Claim("C3", _Q_C3, "Fig. 6 caption, §5.2",
          "intersection–union over clean + every Table 2 level of both kinds × {mean return, mean peak running "
          "return}: Trust-Nav − Det-Nav difference of the arms' means over seeds, one-sided 95 % bootstrap lower bound",
          "every lower bound above 0",
          "some (level, statistic) with Det-Nav significantly higher: two-sided 95 % CI below 0 after Holm across cells",
          bound=0.0, units="reward", family="C3 cells", arms=("trust-nav", "det-nav")),
    _c4("gaussian", "action"), _c4("fgsm", "action"), _c4("gaussian", "logit"), _c4("fgsm", "logit"),
    Claim("C5a", _Q_C5, "§5.2, §5.3 (implied)",
          "Trust-Nav's tr Σ_a predicting a collision within k = 10 steps: mean over seeds (≥ 5 positives) of the "
          "per-seed AUROC, bootstrap CI", "the 95 % CI above 0.5", "the 95 % CI wholly at or below 0.5",
          bound=AUROC_CHANCE, units="AUROC", arms=("trust-nav",)),
    Claim("C5b", _Q_C5, "§5.2, §5.3 (implied)",
          "AUROC difference Trust-Nav (tr Σ_a) − Det-Nav (policy entropy), k = 10, bootstrap CI (arms independent)",
          "the 95 % CI above 0", "the 95 % CI below 0", bound=0.0, units="AUROC", arms=("trust-nav", "det-nav")),
    *(_c6(e, a) for e in ("E1", "E2") for a in SAMPLING_ARMS),
    *(_c6("clean", a) for a in SAMPLING_ARMS),
    *(_c6("auroc", a) for a in SAMPLING_ARMS),
    Claim("C6c", _Q_C6, "§2.1 (implied)",
          "cost per decision at batch 1 [µs]: moment pass against k = 10 sampled forwards (one run, repeats)",
          "moment pass median below the sampler's minimum", "moment pass minimum above the sampler's median",
          units="µs", arms=("trust-nav",), primary=False,
          notes="the refutation rule mirrors the reproduction rule: the protocol registers none for C6c"),
    Claim("C6", _Q_C6, "§2.1, §6, §7 (implied)",
          "C6a–C6c together", "Trust-Nav significantly better on a robustness endpoint (E1 or E2 against an arm) "
          "and no worse (not significantly worse) on every other C6 endpoint",
          "a sampling arm significantly better on a primary endpoint (E1 or E2)", arms=("trust-nav",) + SAMPLING_ARMS),
    Claim("C7a-b1", _Q_C7, "§5.2; also §2.1, §5.4",
          "moment pass against the deterministic forward of the same architecture, batch 1, repeats in one run",
          "moment pass median ≤ 1.10 × deterministic median", "moment pass minimum > 1.10 × deterministic median",
          bound=C7_RATIO, units="ratio", arms=("trust-nav",)),
    Claim("C7a-b32", _Q_C7, "§5.2; also §2.1, §5.4", "as C7a-b1 at batch 32",
          "moment pass median ≤ 1.10 × deterministic median", "moment pass minimum > 1.10 × deterministic median",
          bound=C7_RATIO, units="ratio", arms=("trust-nav",)),
    Claim("C7b", _Q_C7, "§5.2; also §2.1, §5.4",
          "moment pass against the sampling needed for equal accuracy of the variance, batch 1",
          "moment pass median below the sampler's minimum", "(none registered)", units="ratio", arms=("trust-nav",),
          notes="the protocol registers no refutation rule: the verdict is reproduced or not resolvable"),
)
_BY_ID = {c.id: c for c in CLAIMS}


def claim(cid: str) -> Claim:
    """The :class:`Claim` of ``cid`` (KeyError naming the ids otherwise)."""
    if cid not in _BY_ID:
        raise KeyError(f"no claim {cid!r}; the claims are {list(_BY_ID)}")
    return _BY_ID[cid]


# ----------------------------------------------------------------------------------- helpers
def _rng_for(seed: int, cid: str) -> np.random.Generator:
    """The claim's own stream: the same numbers whichever other claims were computed."""
    return np.random.default_rng([int(seed), zlib.crc32(cid.encode())])


def _n_text(n: dict) -> str:
    return ", ".join(f"{a} {k}" for a, k in n.items())


def _partial(n: dict) -> str:
    """'partial study: …' for arms with fewer seeds than planned, else ''."""
    short = [f"{a} {k} of {PLANNED_SEEDS[a]} seeds" for a, k in n.items() if a in PLANNED_SEEDS and k < PLANNED_SEEDS[a]]
    return f"partial study: {', '.join(short)}" if short else ""


def _row(c: Claim, **kw) -> dict:
    row = {k: np.nan for k in COLUMNS}
    row.update(id=c.id, claim=c.quote, where=c.where, test=c.test, units=c.units, family=c.family or "", alpha=c.alpha,
               verdict=OPEN, reason="", n_per_arm="")
    row.update(kw)
    return row


def _open(c: Claim, reason: str, **kw) -> dict:
    """A claim whose inputs are absent or too few: not resolvable, no estimate."""
    return _row(c, verdict=OPEN, reason=reason, **kw)


def _join(*parts: str) -> str:
    return "; ".join(dict.fromkeys(p for p in parts if p))  # each part once, in order


def _levels_missing(scores: pd.DataFrame, agent: str, conds) -> list[str]:
    have = set(zip(scores.loc[scores["agent"] == agent, "perturbation"], scores.loc[scores["agent"] == agent, "level"]))
    return [f"{k} {lv:g}" if k != "none" else "clean" for k, lv in conds
            if not any(k == hk and np.isclose(lv, hl) for hk, hl in have)]


def _values(scores: pd.DataFrame, agent: str, kind: str, level: float, column: str) -> pd.Series:
    """Per-seed ``column`` of one condition, indexed by train_seed."""
    g = scores[(scores["agent"] == agent) & (scores["perturbation"] == kind) & np.isclose(scores["level"], level)]
    return g.set_index("train_seed")[column].sort_index()


def _sd_from_boot(boot: np.ndarray, n: int) -> float:
    """Between-seed SD implied by a bootstrap: SE · √n (the delta method's SD for a ratio of means)."""
    return float(np.std(boot, ddof=1) * math.sqrt(n))


# ----------------------------------------------------------------------------------- C1, C2
def relative_drop(pairs: np.ndarray) -> np.ndarray:
    """Δ% = 100 (R̄_hi − R̄_lo) / R̄_lo of seeds ``pairs [..., n, 2]`` (columns: a seed's mean return
    at the lowest and at the highest level) → ``[...]``: a ratio of the means over seeds (PROTOCOL §3,
    "Relative drop"), not a mean of per-seed ratios (those explode for a seed whose return is near 0)."""
    m = np.asarray(pairs, dtype=np.float64).mean(axis=-2)
    return 100.0 * (m[..., 1] - m[..., 0]) / m[..., 0]


def drop_pairs(scores: pd.DataFrame, agent: str, kind: str) -> tuple[np.ndarray, list[str]]:
    """``([n, 2] per-seed mean return at the lowest and highest Table 2 level of ``kind``, missing)``:
    the seeds that have both levels; ``missing`` names the levels absent for ``agent``."""
    lo, hi = TABLE2[kind][0], TABLE2[kind][-1]
    missing = _levels_missing(scores, agent, [(kind, lo), (kind, hi)])
    if missing:
        return np.empty((0, 2)), missing
    a, b = _values(scores, agent, kind, lo, "reward"), _values(scores, agent, kind, hi, "reward")
    seeds = a.index.intersection(b.index)
    return np.column_stack([a[seeds].to_numpy(), b[seeds].to_numpy()]), []


def _drop_stat(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """drop(b) − drop(a) = Δ%(a) − Δ%(b) for arms a = Trust-Nav, b = Det-Nav, vectorised ``[B, n, 2]``."""
    return relative_drop(a) - relative_drop(b)


def c1_c2_rows(scores: pd.DataFrame, reps: int = REPS, seed: int = 0) -> list[dict]:
    """C1a, C1b, C2a, C2b (before Holm and the verdicts of C1b/C2b, which :func:`_decide_drop_difference`
    applies). Units: Δ% and drops in percent of the lowest level's mean return."""
    rows = []
    for kind, absolute, relative in (("gaussian", "C1a", "C1b"), ("fgsm", "C2a", "C2b")):
        lo, hi = TABLE2[kind][0], TABLE2[kind][-1]
        tn, miss_tn = drop_pairs(scores, "trust-nav", kind)
        dn, miss_dn = drop_pairs(scores, "det-nav", kind)
        # ---- the absolute claim on Trust-Nav
        c = claim(absolute)
        n = {"trust-nav": len(tn)}
        if miss_tn or len(tn) < MIN_SEEDS:
            why = f"trust-nav lacks {', '.join(miss_tn)}" if miss_tn else f"trust-nav has {len(tn)} seed(s) at {kind} {lo:g} and {hi:g}"
            rows.append(_open(c, why, n_per_arm=_n_text(n)))
        elif tn[:, 0].mean() <= 0:
            rows.append(_open(c, f"mean return at {kind} {lo:g} is {tn[:, 0].mean():.1f} ≤ 0: the relative drop is undefined",
                              n_per_arm=_n_text(n)))
        else:
            rows.append(_absolute_drop(c, tn, reps, _rng_for(seed, c.id), n))
        # ---- the relative claim, Trust-Nav against Det-Nav
        c = claim(relative)
        n = {"trust-nav": len(tn), "det-nav": len(dn)}
        lack = [f"{a} lacks {', '.join(m)}" for a, m in (("trust-nav", miss_tn), ("det-nav", miss_dn)) if m]
        if lack or min(n.values()) < MIN_SEEDS:
            rows.append(_open(c, _join(*lack, "" if lack else f"too few seeds ({_n_text(n)})", _partial(n)),
                              n_per_arm=_n_text(n)))
        elif min(tn[:, 0].mean(), dn[:, 0].mean()) <= 0:
            rows.append(_open(c, f"an arm's mean return at {kind} {lo:g} is ≤ 0: the relative drop is undefined",
                              n_per_arm=_n_text(n)))
        else:
            rng = _rng_for(seed, c.id)
            est = float(_drop_stat(tn[None], dn[None])[0])
            bt, bd = st.resample_rows(tn, reps, rng), st.resample_rows(dn, reps, rng)
            boot = relative_drop(bt) - relative_drop(bd)
            ci = st.percentile_interval(boot, 0.95)
            perm = st.permutation_test(tn, dn, _drop_stat, n_perm=reps, rng=rng)
            sd = math.sqrt((_sd_from_boot(relative_drop(bt), len(tn)) ** 2 + _sd_from_boot(relative_drop(bd), len(dn)) ** 2) / 2)
            rows.append(_row(c, estimate=est, ci_lo=ci[0], ci_hi=ci[1], ci_level=0.95, p=perm["p"],
                             n_per_arm=_n_text(n), _sd=sd, _partial=_partial(n),
                             _detail=f"Δ% Trust-Nav {relative_drop(tn):+.2f}, Det-Nav {relative_drop(dn):+.2f}"))
    return rows


def _absolute_drop(c: Claim, pairs: np.ndarray, reps: int, rng, n: dict) -> dict:
    """C1a (TOST of Δ% within ±5) or C2a (the drop −Δ% below 13), decided here (no family)."""
    boot = relative_drop(st.resample_rows(pairs, reps, rng))
    delta = float(relative_drop(pairs))
    sd = _sd_from_boot(boot, len(pairs))
    z = sps.norm.ppf
    part = _partial(n)
    if c.id == "C1a":
        t = st.tost(boot, C1A_MARGIN, alpha=ALPHA)
        lo95, hi95 = st.percentile_interval(boot, 0.95)
        nums = f"Δ% {delta:+.2f}, 90 % CI {t['lo']:+.2f} to {t['hi']:+.2f}, 95 % CI {lo95:+.2f} to {hi95:+.2f}"
        if t["equivalent"]:
            verdict, why, need = REPRODUCED, f"{nums}: the 90 % CI lies inside ±{C1A_MARGIN:g}", np.nan
        elif lo95 >= C1A_MARGIN or hi95 <= -C1A_MARGIN:
            verdict, why, need = REFUTED, f"{nums}: the 95 % CI lies wholly outside ±{C1A_MARGIN:g}", np.nan
        else:
            verdict = OPEN
            if abs(delta) < C1A_MARGIN:  # equivalence is reachable: the registered TOST formula
                need = st.seeds_for_tost(sd, delta, C1A_MARGIN, ALPHA)
                how = "TOST n = (z_{1−α} + z_{0.9})² σ² / (δ − |μ|)²"
            else:  # |Δ%| ≥ margin: only the refutation (95 % CI outside) can resolve it
                need = math.ceil(((z(1 - ALPHA / 2) + z(POWER)) * sd / (abs(delta) - C1A_MARGIN)) ** 2) \
                    if abs(delta) > C1A_MARGIN else float("inf")
                how = "refutation n = (z_{1−α/2} + z_{0.8})² σ² / (|μ| − δ)²"
            why = f"{nums}: neither rule holds; seeds from {how}, σ = {sd:.2f} (bootstrap SE · √n)"
        return _row(c, estimate=delta, ci_lo=t["lo"], ci_hi=t["hi"], ci_level=0.90, p=t["p"], n_per_arm=_n_text(n),
                    verdict=verdict, seeds_needed=need, reason=_join(why, part))
    # C2a: the drop is −Δ%
    drop, bdrop = -delta, -boot
    lo, hi = st.percentile_interval(bdrop, 0.95)
    p = ((bdrop >= C2A_BOUND).sum() + 1) / (len(bdrop) + 1)  # one-sided p of H0: drop ≥ 13
    nums = f"drop {drop:.2f} %, 95 % CI {lo:.2f} to {hi:.2f}"
    if hi < C2A_BOUND:
        verdict, why, need = REPRODUCED, f"{nums}: below the bound {C2A_BOUND:g}", np.nan
    elif lo > C2A_BOUND:
        verdict, why, need = REFUTED, f"{nums}: wholly above the bound {C2A_BOUND:g}", np.nan
    else:
        verdict = OPEN
        gap = abs(C2A_BOUND - drop)  # the protocol gives no formula here: one sample, two-sided 95 % CI
        need = math.ceil(((z(1 - ALPHA / 2) + z(POWER)) * sd / gap) ** 2) if gap > 0 else float("inf")
        why = (f"{nums}: the CI holds {C2A_BOUND:g}; seeds from n = (z_{{1−α/2}} + z_{{0.8}})² σ² / (13 − drop)², "
               f"σ = {sd:.2f}")
    return _row(c, estimate=drop, ci_lo=lo, ci_hi=hi, ci_level=0.95, p=p, n_per_arm=_n_text(n), verdict=verdict,
                seeds_needed=need, reason=_join(why, part))


def _decide_drop_difference(row: dict) -> dict:
    """C1b / C2b after Holm: reproduced if p_Holm < α and the CI is above 0; refuted if the CI's
    upper end is below the paper's smaller gap. Both can hold (an effect significant but smaller than
    the paper's): the reproduction rule is read first, as chapter 9's ``study.verdict`` does,
    and the reason says the paper's size is excluded."""
    c = claim(row["id"])
    nums = (f"{row['_detail']}; difference {row['estimate']:+.2f} points (95 % CI {row['ci_lo']:+.2f} to "
            f"{row['ci_hi']:+.2f}), permutation p {row['p']:.3g}, Holm {row['p_holm']:.3g}")
    sig = row["p_holm"] < c.alpha and row["ci_lo"] > 0
    small = row["ci_hi"] < c.bound
    if sig:
        row["verdict"] = REPRODUCED
        row["reason"] = nums + (f"; but the CI excludes the paper's gap {c.bound:g} (its refutation rule holds too)"
                                if small else "")
    elif small:
        row["verdict"] = REFUTED
        row["reason"] = nums + f"; the CI's upper end lies below the paper's gap {c.bound:g}"
    else:
        row["verdict"] = OPEN
        row["seeds_needed"] = st.seeds_for_difference(row["_sd"], c.bound, c.alpha, POWER)
        row["reason"] = nums + (f"; seeds for the paper's gap Δ = {c.bound:g} at 80 % power, "
                                f"n = 2 (z_{{1−α/2}} + z_{{0.8}})² σ² / Δ², σ = {row['_sd']:.2f}")
    row["reason"] = _join(row["reason"], row.get("_partial", ""))
    return row


# ----------------------------------------------------------------------------------- C3
def c3_cells(scores: pd.DataFrame, reps: int = REPS, seed: int = 0) -> pd.DataFrame:
    """C3's cells: clean + every Table 2 level of both kinds × statistic (``reward`` = mean return,
    ``max_reward`` = mean peak running return) [reward units]. Per cell: ``diff`` = mean over
    Trust-Nav seeds − mean over Det-Nav seeds, ``lower`` its one-sided 95 % bootstrap lower bound,
    ``p_one`` the one-sided bootstrap p of diff ≤ 0, ``lo``/``hi`` the two-sided 95 % CI, ``p`` its dual
    two-sided p, ``p_holm`` Holm across the cells present, ``sd`` the pooled between-seed SD, ``n_x``/
    ``n_y``. Cells absent for an arm have ``present`` False and NaN numbers."""
    rng = _rng_for(seed, "C3")
    conds = [("none", 0.0)] + [(k, lv) for k in ("gaussian", "fgsm") for lv in TABLE2[k]]
    rows = []
    for kind, level in conds:
        for stat in ("reward", "max_reward"):
            x = _values(scores, "trust-nav", kind, level, stat).to_numpy()
            y = _values(scores, "det-nav", kind, level, stat).to_numpy()
            row = {"perturbation": kind, "level": level, "statistic": stat, "n_x": len(x), "n_y": len(y),
                   "present": len(x) >= MIN_SEEDS and len(y) >= MIN_SEEDS}
            if row["present"]:
                bx = st.resample_rows(x, reps, rng).mean(axis=1)
                by = st.resample_rows(y, reps, rng).mean(axis=1)
                d = bx - by
                lo, hi = st.percentile_interval(d, 0.95)
                row.update(diff=float(x.mean() - y.mean()), lower=float(np.percentile(d, 5)), lo=lo, hi=hi,
                           p_one=float(((d <= 0).sum() + 1) / (reps + 1)), p=st.bootstrap_p(d),
                           sd=math.sqrt((np.var(x, ddof=1) + np.var(y, ddof=1)) / 2))
            rows.append(row)
    out = pd.DataFrame(rows)
    for col in ("diff", "lower", "lo", "hi", "p_one", "p", "sd"):
        if col not in out:
            out[col] = np.nan
    out["p_holm"] = st.holm(out["p"].to_numpy())
    return out


def c3_row(cells: pd.DataFrame) -> dict:
    """C3's verdict from :func:`c3_cells`: reproduced if every cell is present and its lower bound is
    above 0; refuted if some cell has p_Holm < 0.05 with Det-Nav higher (its two-sided 95 % CI below 0,
    by the percentile duality); otherwise not resolvable. The row's estimate is the smallest cell
    difference, ci_lo the smallest one-sided lower bound, p the IUT's p (the largest one-sided p)."""
    c = claim("C3")
    present = cells[cells["present"]]
    n = {"trust-nav": int(cells["n_x"].max()) if len(cells) else 0, "det-nav": int(cells["n_y"].max()) if len(cells) else 0}
    def name(r) -> str:
        return f"{'clean' if r['perturbation'] == 'none' else f'{r.perturbation} {r.level:g}'} {r['statistic']}"

    absent = [name(r) for _, r in cells[~cells["present"]].iterrows()]
    if present.empty:
        return _open(c, _join("no (level, statistic) cell has both arms with ≥ 2 seeds", _partial(n)), n_per_arm=_n_text(n))
    worst = present.loc[present["lower"].idxmin()]
    rev = present[(present["p_holm"] < c.alpha) & (present["diff"] < 0)]
    base = dict(estimate=float(present["diff"].min()), ci_lo=float(present["lower"].min()), ci_hi=np.inf,
                ci_level=0.95, p=float(present["p_one"].max()), p_holm=float(present["p_holm"].min()), n_per_arm=_n_text(n))
    nums = (f"{len(present)} of {len(cells)} cells; smallest lower bound {worst['lower']:+.1f} at {name(worst)} "
            f"(difference {worst['diff']:+.1f})")
    if len(rev):
        r = rev.loc[rev["p_holm"].idxmin()]
        return _row(c, **base, verdict=REFUTED, reason=_join(
            f"{nums}; Det-Nav significantly higher in {len(rev)} of {len(present)} cells, e.g. at {name(r)}: "
            f"difference {r['diff']:+.1f} (CI {r['lo']:+.1f} to {r['hi']:+.1f}), Holm p {r['p_holm']:.3g}", _partial(n)))
    if not absent and (present["lower"] > 0).all():
        return _row(c, **base, verdict=REPRODUCED, reason=_join(f"{nums}: every lower bound above 0", _partial(n)))
    # seeds: reproduction needs every cell; a cell observed reversed resolves as a refutation (Holm: α/m)
    z = sps.norm.ppf
    neg = present[present["diff"] < 0]
    if len(neg):
        q = z(1 - c.alpha / (2 * len(present))) + z(POWER)
        need = float(min(math.ceil(2 * (q * r.sd / r["diff"]) ** 2) for _, r in neg.iterrows()))
        how = "the reversed cell's refutation at α/m"
    else:
        q = z(1 - c.alpha) + z(POWER)
        need = float(max(math.ceil(2 * (q * r.sd / r["diff"]) ** 2) if r["diff"] > 0 else math.inf for _, r in present.iterrows()))
        how = "every cell's one-sided lower bound above 0, Δ the observed difference"
    return _row(c, **base, verdict=OPEN, seeds_needed=need, reason=_join(
        nums, f"absent: {', '.join(absent)}" if absent else "", f"seeds for {how}", _partial(n)))


# ----------------------------------------------------------------------------------- C4
def frame_means(results: pd.DataFrame, column: str) -> pd.DataFrame:
    """Frame-weighted mean of a per-episode ``column`` (itself a mean over the episode's frames) per
    (agent, train_seed, perturbation, level): Σ steps · value / Σ steps over the episodes whose value
    is finite. Columns ``agent, train_seed, perturbation, level, value, frames``."""
    r = results[["agent", "train_seed", "perturbation", "level", "steps", column]].copy()
    ok = np.isfinite(r[column].to_numpy(dtype=float))
    r["w"] = np.where(ok, r["steps"].to_numpy(dtype=float), 0.0)
    r["wv"] = np.where(ok, r[column].to_numpy(dtype=float), 0.0) * r["w"]
    g = r.groupby(["agent", "train_seed", "perturbation", "level"], sort=True)[["wv", "w"]].sum().reset_index()
    g["value"] = np.where(g["w"] > 0, g["wv"] / g["w"].where(g["w"] > 0, 1.0), np.nan)
    return g.rename(columns={"w": "frames"})[["agent", "train_seed", "perturbation", "level", "value", "frames"]]


def c4_differences(results: pd.DataFrame, kind: str, column: str = "mean_action_variance") -> dict:
    """C4's per-seed differences for one perturbation kind: ``low_levels`` (the kind's levels whose mean
    SNR, frame-weighted over every Trust-Nav seed's frames, is below 20 dB), ``snr`` {level: dB},
    ``d`` [n] = v_low − v_high per Trust-Nav seed (v_high: clean frames; v_low: the mean over the low
    conditions of each one's frame-weighted mean), ``seeds``."""
    tn = results[results["agent"] == "trust-nav"]
    snr = frame_means(tn[tn["perturbation"] == kind], "mean_snr_db")
    snr_by_level = {}
    for level, g in snr.groupby("level"):
        w = g["frames"].to_numpy(dtype=float)
        snr_by_level[float(level)] = float(np.sum(g["value"].fillna(0) * w) / w.sum()) if w.sum() > 0 else np.nan
    low = sorted(lv for lv, s in snr_by_level.items() if s < SNR_LOW_DB)
    v = frame_means(tn[(tn["perturbation"] == kind) | (tn["perturbation"] == "none")], column)
    piv = v.pivot_table(index="train_seed", columns=["perturbation", "level"], values="value")
    d, seeds = np.array([]), []
    if low and ("none", 0.0) in piv.columns:
        cols = [("none", 0.0)] + [(kind, lv) for lv in low]
        piv = piv[cols].dropna()
        d = (piv[[(kind, lv) for lv in low]].mean(axis=1) - piv[("none", 0.0)]).to_numpy()
        seeds = list(piv.index)
    return {"low_levels": low, "snr": snr_by_level, "d": d, "seeds": seeds}


def c4_rows(study, reps: int = REPS, seed: int = 0) -> list[dict]:
    """C4 per kind (Gaussian, FGSM) in action space (tr Σ_a, ``mean_action_variance``) and, where the
    sweep has a ``mean_logit_variance`` column, logit space (tr Σ_z); p before Holm (family per space,
    α = 0.01); the verdicts are applied after Holm by :func:`_decide_c4`. Estimate: the median of
    v_low − v_high across seeds [prob² or logit²] with a 99 % bootstrap CI of the median."""
    results = study.results
    rows = []
    for space, column in (("action", "mean_action_variance"), ("logit", "mean_logit_variance")):
        for kind in ("gaussian", "fgsm"):
            c = claim(f"C4-{kind}{'-logit' if space == 'logit' else ''}")
            n_tn = int(results.loc[results["agent"] == "trust-nav", "train_seed"].nunique())
            n = {"trust-nav": n_tn}
            # a sweep made before the logit readings loads with the column all NaN: no readings either
            if column not in results.columns or results.loc[results["agent"] == "trust-nav", column].isna().all():
                rows.append(_open(c, f"the sweep has no readings in column {column!r} (tr Σ_z per frame)", n_per_arm=_n_text(n)))
                continue
            if n_tn == 0:
                rows.append(_open(c, "no trust-nav rows in the sweep", n_per_arm=_n_text(n)))
                continue
            have = results[(results["agent"] == "trust-nav")]
            if not (have["perturbation"] == kind).any() or not (have["perturbation"] == "none").any():
                rows.append(_open(c, f"trust-nav lacks the {'clean' if (have['perturbation'] == kind).any() else kind} "
                                     "condition", n_per_arm=_n_text(n)))
                continue
            info = c4_differences(results, kind, column)
            snr_text = ", ".join(f"{lv:g}: {s:.1f} dB" for lv, s in sorted(info["snr"].items()))
            if not info["low_levels"]:
                rows.append(_open(c, f"untestable for {kind}: no condition with mean SNR below {SNR_LOW_DB:g} dB ({snr_text})",
                                  n_per_arm=_n_text(n)))
                continue
            d = info["d"]
            n = {"trust-nav": len(d)}
            p = st.wilcoxon_p(d)
            est = float(np.median(d)) if len(d) else np.nan
            ci = (np.nan, np.nan)
            if len(d) >= MIN_SEEDS:
                ci = st.percentile_interval(np.median(st.resample_rows(d, reps, _rng_for(seed, c.id)), axis=1), 0.99)
            sd, mean = (float(np.std(d, ddof=1)), float(np.mean(d))) if len(d) >= 2 else (np.nan, np.nan)
            detail = (f"low-SNR {kind} levels {', '.join(f'{lv:g}' for lv in info['low_levels'])} (SNR {snr_text}); "
                      f"{int((d > 0).sum())} of {len(d)} seeds rise")
            rows.append(_row(c, estimate=est, ci_lo=ci[0], ci_hi=ci[1], ci_level=0.99, p=p, n_per_arm=_n_text(n),
                             _sd=sd, _mean=mean, _detail=detail, _partial=_partial(n)))
    return rows


def _decide_c4(row: dict) -> dict:
    c = claim(row["id"])
    if not np.isfinite(row.get("p", np.nan)):
        row["verdict"] = OPEN
        row["reason"] = _join(row["_detail"], "the Wilcoxon test is undefined (fewer than 2 seeds or every difference 0)",
                              row["_partial"])
        return row
    nums = f"{row['_detail']}; median v_low − v_high {row['estimate']:.3g}, Wilcoxon p {row['p']:.3g}, Holm {row['p_holm']:.3g}"
    if row["p_holm"] < c.alpha and row["estimate"] > 0:
        row["verdict"], row["reason"] = REPRODUCED, nums
    elif row["p_holm"] < c.alpha and row["estimate"] < 0:
        row["verdict"], row["reason"] = REFUTED, nums + ": the variance falls (reversed)"
    else:
        row["verdict"] = OPEN
        row["seeds_needed"] = st.seeds_for_paired(row["_sd"], row["_mean"], c.alpha, POWER) if np.isfinite(row["_sd"]) else np.nan
        row["reason"] = nums + (f"; seeds: paired t approximation at α = {c.alpha:g}, Δ = the observed mean "
                                f"difference {row['_mean']:.3g} (the paper gives no size), σ = {row['_sd']:.3g}")
    row["reason"] = _join(row["reason"], row["_partial"])
    return row


# ----------------------------------------------------------------------------------- C5
WARNING_COLUMNS = ("agent", "train_seed", "k", "score", "auroc", "positives", "frames")
DECOMPOSITION_COLUMNS = ("agent", "train_seed", "level", "quantity", "clean", "value", "ratio")


def _read_optional(path: pathlib.Path, columns) -> pd.DataFrame | None:
    from trustnav_core.records import RecordError

    if not path.is_file():
        return None
    df = pd.read_csv(path)
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise RecordError(f"{path} lacks the columns {missing} (has {list(df.columns)})")
    return df


def read_warning(study_dir) -> pd.DataFrame | None:
    """``warning.csv`` of a study folder (:data:`WARNING_COLUMNS`), or None where there is none.
    One row per (arm, seed, k, score) is required: a duplicate is refused."""
    from trustnav_core.records import RecordError

    path = pathlib.Path(study_dir) / "warning.csv"
    df = _read_optional(path, WARNING_COLUMNS)
    if df is not None and df.duplicated(["agent", "train_seed", "k", "score"]).any():
        raise RecordError(f"{path}: more than one row for some (agent, train_seed, k, score)")
    return df


def read_decomposition(study_dir) -> pd.DataFrame | None:
    """``decomposition.csv`` of a study folder (:data:`DECOMPOSITION_COLUMNS`), or None."""
    return _read_optional(pathlib.Path(study_dir) / "decomposition.csv", DECOMPOSITION_COLUMNS)


def decomposition_summary(decomp: pd.DataFrame) -> pd.DataFrame:
    """C4's mechanism (descriptive): per (quantity, level), the median over Trust-Nav seeds of the
    ratio to clean, with its min, max and number of seeds."""
    g = decomp[decomp["agent"] == "trust-nav"].groupby(["quantity", "level"])["ratio"]
    return g.agg(median="median", min="min", max="max", seeds="count").reset_index()


def c5_auroc(warning: pd.DataFrame | None, agent: str, k: int = WARNING_K, score: str | None = None) -> tuple[np.ndarray, str]:
    """``(per-seed AUROCs [n] of the seeds with ≥ 5 positives, why)`` of ``agent``'s uncertainty
    score (:data:`WARNING_SCORE`) at horizon ``k``; ``why`` says what is missing when n is 0."""
    score = score or WARNING_SCORE[agent]
    if warning is None:
        return np.array([]), "no warning.csv in the study folder"
    g = warning[warning["agent"] == agent]
    if g.empty:
        return np.array([]), f"warning.csv has no {agent} rows"
    g = g[(g["k"] == k) & (g["score"] == score)]
    if g.empty:
        names = sorted(warning.loc[warning["agent"] == agent, "score"].unique())
        return np.array([]), f"warning.csv has no {agent} rows for score {score!r} at k = {k} (scores: {names})"
    ok = g[(g["positives"] >= MIN_POSITIVES) & np.isfinite(g["auroc"])]
    why = "" if len(ok) else f"no {agent} seed has ≥ {MIN_POSITIVES} positive frames"
    if 0 < len(ok) < len(g):
        why = f"{agent}: {len(g) - len(ok)} of {len(g)} seeds dropped (< {MIN_POSITIVES} positives)"
    return ok.sort_values("train_seed")["auroc"].to_numpy(dtype=float), why


def _mean_diff(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a.mean(axis=-1) - b.mean(axis=-1)


def _difference(x: np.ndarray, y: np.ndarray, reps: int, rng) -> dict:
    """Difference of means x − y of two independent arms: 95 % bootstrap CI (each arm resampled
    on its own), two-sided permutation p, pooled between-seed SD."""
    d = st.resample_rows(x, reps, rng).mean(axis=1) - st.resample_rows(y, reps, rng).mean(axis=1)
    lo, hi = st.percentile_interval(d, 0.95)
    perm = st.permutation_test(x, y, _mean_diff, n_perm=reps, rng=rng)
    return {"estimate": float(x.mean() - y.mean()), "lo": lo, "hi": hi, "p": perm["p"],
            "sd": math.sqrt((np.var(x, ddof=1) + np.var(y, ddof=1)) / 2)}


def c5_rows(warning: pd.DataFrame | None, reps: int = REPS, seed: int = 0) -> list[dict]:
    """C5a (Trust-Nav's AUROC above chance) and C5b (Trust-Nav − Det-Nav), decided on their CIs."""
    rows = []
    tn, why_tn = c5_auroc(warning, "trust-nav")
    dn, why_dn = c5_auroc(warning, "det-nav")
    z = sps.norm.ppf
    c = claim("C5a")
    n = {"trust-nav": len(tn)}
    if len(tn) < MIN_SEEDS:
        rows.append(_open(c, why_tn or f"only {len(tn)} trust-nav seed(s) with AUROCs", n_per_arm=_n_text(n)))
    else:
        boot = st.resample_rows(tn, reps, _rng_for(seed, c.id)).mean(axis=1)
        lo, hi = st.percentile_interval(boot, 0.95)
        est, sd = float(tn.mean()), float(np.std(tn, ddof=1))
        nums = f"mean AUROC {est:.3f} (95 % CI {lo:.3f} to {hi:.3f})"
        kw = dict(estimate=est, ci_lo=lo, ci_hi=hi, ci_level=0.95, p=st.bootstrap_p(boot, AUROC_CHANCE), n_per_arm=_n_text(n))
        if lo > AUROC_CHANCE:
            rows.append(_row(c, **kw, verdict=REPRODUCED, reason=_join(nums + ": above 0.5", why_tn, _partial(n))))
        elif hi <= AUROC_CHANCE:
            rows.append(_row(c, **kw, verdict=REFUTED, reason=_join(nums + ": at or below 0.5", why_tn, _partial(n))))
        else:
            delta = est - AUROC_CHANCE
            need = math.ceil(((z(1 - ALPHA / 2) + z(POWER)) * sd / delta) ** 2) if delta != 0 else float("inf")
            rows.append(_row(c, **kw, verdict=OPEN, seeds_needed=need, reason=_join(
                nums, f"seeds: n = (z_{{1−α/2}} + z_{{0.8}})² σ² / Δ², Δ = observed AUROC − 0.5 = {delta:+.3f}, "
                      f"σ = {sd:.3f}", why_tn, _partial(n))))
    c = claim("C5b")
    n = {"trust-nav": len(tn), "det-nav": len(dn)}
    if min(n.values()) < MIN_SEEDS:
        rows.append(_open(c, _join(why_tn, why_dn, f"too few seeds with AUROCs ({_n_text(n)})"), n_per_arm=_n_text(n)))
    else:
        r = _difference(tn, dn, reps, _rng_for(seed, c.id))
        nums = f"AUROC difference {r['estimate']:+.3f} (95 % CI {r['lo']:+.3f} to {r['hi']:+.3f}), permutation p {r['p']:.3g}"
        kw = dict(estimate=r["estimate"], ci_lo=r["lo"], ci_hi=r["hi"], ci_level=0.95, p=r["p"], n_per_arm=_n_text(n))
        if r["lo"] > 0:
            rows.append(_row(c, **kw, verdict=REPRODUCED, reason=_join(nums, why_tn, why_dn, _partial(n))))
        elif r["hi"] < 0:
            rows.append(_row(c, **kw, verdict=REFUTED, reason=_join(nums, why_tn, why_dn, _partial(n))))
        else:
            need = st.seeds_for_difference(r["sd"], r["estimate"], ALPHA, POWER)
            rows.append(_row(c, **kw, verdict=OPEN, seeds_needed=need, reason=_join(
                nums, f"seeds: n = 2 (z_{{1−α/2}} + z_{{0.8}})² σ² / Δ², Δ = the observed difference, σ = {r['sd']:.3f}",
                why_tn, why_dn, _partial(n))))
    return rows


# ----------------------------------------------------------------------------------- C6
def c6_rows(scores: pd.DataFrame, warning: pd.DataFrame | None, reps: int = REPS, seed: int = 0) -> list[dict]:
    """C6a (E1, E2 degradation and the clean score) and C6b (AUROC), Trust-Nav against each sampling
    arm: the difference oriented so that positive means Trust-Nav is better, a bootstrap CI and a
    two-sided permutation p; Holm and the verdicts follow (:func:`_decide_superiority`). E1/E2 are the
    per-seed means over every level of the kind (Table 2 and band) of s_clean − s_level in normalised
    score points (:func:`~trustnav_core.experiments.study.endpoints`)."""
    ep = sa.endpoints(scores, "all")
    rows = []
    for endpoint in ("E1", "E2", "clean", "auroc"):
        for arm in SAMPLING_ARMS:
            c = claim(f"C6b-{arm}" if endpoint == "auroc" else f"C6a-{endpoint}-{arm}")
            why = []
            if endpoint == "auroc":
                x, wx = c5_auroc(warning, "trust-nav")
                y, wy = c5_auroc(warning, arm)
                why = [wx, wy]
            else:
                col = "s_clean" if endpoint == "clean" else endpoint
                get = lambda a: ep.loc[ep["agent"] == a, col].dropna().to_numpy(dtype=float)  # noqa: E731
                x, y = get("trust-nav"), get(arm)
                if endpoint != "clean":  # a smaller degradation is better: arm − Trust-Nav
                    x, y = -x, -y
                for a, v in (("trust-nav", x), (arm, y)):
                    if not len(v):
                        why.append(f"{a} has no {'clean' if endpoint == 'clean' else ENDPOINT_KIND[endpoint]} rows")
            n = {"trust-nav": len(x), arm: len(y)}
            if min(n.values()) < MIN_SEEDS:
                rows.append(_open(c, _join(*why, f"too few seeds ({_n_text(n)})"), n_per_arm=_n_text(n)))
                continue
            r = _difference(x, y, reps, _rng_for(seed, c.id))
            rows.append(_row(c, estimate=r["estimate"], ci_lo=r["lo"], ci_hi=r["hi"], ci_level=0.95, p=r["p"],
                             n_per_arm=_n_text(n), _sd=r["sd"], _partial=_join(*why, _partial(n))))
    return rows


ENDPOINT_KIND = {"E1": "gaussian", "E2": "fgsm"}


def _decide_superiority(row: dict) -> dict:
    """A C6a/C6b component: reproduced (Trust-Nav better) if p_Holm < 0.05 and the CI is above 0,
    refuted (the sampling arm better) if p_Holm < 0.05 and the CI is below 0, else open."""
    c = claim(row["id"])
    nums = (f"difference {row['estimate']:+.3g} (95 % CI {row['ci_lo']:+.3g} to {row['ci_hi']:+.3g}), "
            f"permutation p {row['p']:.3g}, Holm {row['p_holm']:.3g}")
    if row["p_holm"] < c.alpha and row["ci_lo"] > 0:
        row["verdict"], row["reason"] = REPRODUCED, nums + ": Trust-Nav better"
    elif row["p_holm"] < c.alpha and row["ci_hi"] < 0:
        row["verdict"], row["reason"] = REFUTED, nums + ": the sampling arm better"
    else:
        row["verdict"] = OPEN
        row["seeds_needed"] = st.seeds_for_difference(row["_sd"], row["estimate"], c.alpha, POWER)
        row["reason"] = nums + f"; seeds: Δ = the observed difference (the paper gives no size), σ = {row['_sd']:.3g}"
    row["reason"] = _join(row["reason"], row["_partial"])
    return row


def _c6_overall(rows: list[dict]) -> dict:
    """C6 from its components: refuted if a sampling arm is significantly better on E1 or E2;
    reproduced if Trust-Nav is significantly better on E1 or E2 against some arm and no component
    (C6a, C6b, C6c) has the arm significantly better or is missing; else open, with the fewest seeds
    at which one robustness component would resolve."""
    c = claim("C6")
    comp = {r["id"]: r for r in rows if r["id"].startswith(("C6a", "C6b")) or r["id"] == "C6c"}
    robust = [r for i, r in comp.items() if i.startswith(("C6a-E1", "C6a-E2"))]
    worse = [i for i, r in comp.items() if r["verdict"] == REFUTED]
    better = [r["id"] for r in robust if r["verdict"] == REPRODUCED]
    missing = [i for i, r in comp.items() if not np.isfinite(r.get("estimate", np.nan))]  # C6c's cost too
    n = {}
    for r in robust:  # "trust-nav 10, bbb 6" of every component, each arm once
        for part in filter(None, r["n_per_arm"].split(", ")):
            arm, k = part.rsplit(" ", 1)
            n[arm] = max(n.get(arm, 0), int(k))
    n = _n_text(n)
    primary_worse = [i for i in worse if i.startswith(("C6a-E1", "C6a-E2"))]
    if primary_worse:
        return _row(c, verdict=REFUTED, n_per_arm=n, reason=f"a sampling arm significantly better on {', '.join(primary_worse)}")
    if better and not worse and not missing:
        return _row(c, verdict=REPRODUCED, n_per_arm=n,
                    reason=f"Trust-Nav significantly better on {', '.join(better)}, no worse elsewhere")
    need = [r["seeds_needed"] for r in robust if np.isfinite(r.get("seeds_needed", np.nan))]
    why = [f"Trust-Nav better on {', '.join(better)}" if better else "no robustness endpoint significantly better",
           f"worse on {', '.join(worse)}" if worse else "", f"not computable: {', '.join(missing)}" if missing else ""]
    return _row(c, verdict=OPEN, n_per_arm=n, seeds_needed=float(min(need)) if need else np.nan,
                reason=_join(*why, "seeds: the fewest at which one robustness component resolves" if need else ""))


# ----------------------------------------------------------------------------------- C7
def _times(timing: dict, name: str, batch: int) -> np.ndarray:
    per = (timing or {}).get(name) or {}
    v = per.get(batch, per.get(str(batch)))
    return np.asarray(v if v is not None else [], dtype=float)


def c7_rows(timing: dict | None) -> list[dict]:
    """C6c and C7 from timing numbers of one benchmark run (``python -m trustnav_core.bench moments``),
    per-repeat times per decision [µs]::

        {"moment": {1: [...], 32: [...]},            # moment pass (Trust-Nav)
         "deterministic": {1: [...], 32: [...]},     # the deterministic forward, same architecture
         "sampled_k10": {1: [...]},                  # k = 10 sampled forwards (C6c)
         "sampled_equal_accuracy": {1: [...]}}       # the samples for equal variance accuracy (C7b)

    (batch keys may be strings, as JSON writes them). The rules compare medians and minima over the
    repeats: C7a no overhead is refuted if min(moment) > 1.10 · median(det) and reproduced if
    median(moment) ≤ 1.10 · median(det); C7b is reproduced if median(moment) < min(sampler)."""
    rows = []
    absent = "no timing numbers given (pass timing=…, or --timing FILE.json)"
    for cid, batch in (("C7a-b1", 1), ("C7a-b32", 32)):
        c = claim(cid)
        m, d = _times(timing, "moment", batch), _times(timing, "deterministic", batch)
        if not len(m) or not len(d):
            rows.append(_open(c, absent if not timing else f"no moment and deterministic times at batch {batch}"))
            continue
        ratio_med, ratio_min = np.median(m) / np.median(d), np.min(m) / np.median(d)
        nums = (f"moment pass median {np.median(m):.1f} µs (min {np.min(m):.1f}) against deterministic median "
                f"{np.median(d):.1f} µs, {len(m)} and {len(d)} repeats")
        kw = dict(estimate=float(ratio_med), ci_lo=float(ratio_min), ci_hi=float(np.max(m) / np.median(d)),
                  n_per_arm=f"repeats {len(m)}, {len(d)}")
        if ratio_min > C7_RATIO:
            rows.append(_row(c, **kw, verdict=REFUTED, reason=f"{nums}: the minimum is {ratio_min:.2f}× > {C7_RATIO:g}×"))
        elif ratio_med <= C7_RATIO:
            rows.append(_row(c, **kw, verdict=REPRODUCED, reason=f"{nums}: the median is {ratio_med:.2f}× ≤ {C7_RATIO:g}×"))
        else:
            rows.append(_row(c, **kw, verdict=OPEN, reason=f"{nums}: min ≤ {C7_RATIO:g}× < median; more repeats, not seeds"))
    for cid, name in (("C7b", "sampled_equal_accuracy"), ("C6c", "sampled_k10")):
        c = claim(cid)
        m, s = _times(timing, "moment", 1), _times(timing, name, 1)
        if not len(m) or not len(s):
            rows.append(_open(c, absent if not timing else f"no moment and {name} times at batch 1"))
            continue
        nums = f"moment pass median {np.median(m):.1f} µs (min {np.min(m):.1f}); {name} min {np.min(s):.1f}, median {np.median(s):.1f} µs"
        kw = dict(estimate=float(np.median(m) / np.median(s)), ci_lo=float(np.min(m) / np.median(s)),
                  ci_hi=float(np.max(m) / np.median(s)), n_per_arm=f"repeats {len(m)}, {len(s)}")
        if np.median(m) < np.min(s):
            rows.append(_row(c, **kw, verdict=REPRODUCED, reason=nums + ": the median is below the sampler's minimum"))
        elif cid == "C6c" and np.min(m) > np.median(s):
            rows.append(_row(c, **kw, verdict=REFUTED, reason=nums + ": the minimum is above the sampler's median"))
        else:
            rows.append(_row(c, **kw, verdict=OPEN, reason=nums + ("; no refutation rule is registered" if cid == "C7b" else "")))
    return rows


# ----------------------------------------------------------------------------------- the table
def _holm_families(rows: list[dict]) -> None:
    fam: dict[str, list[dict]] = {}
    for r in rows:
        if r.get("family") and np.isfinite(r.get("p", np.nan)):
            fam.setdefault(r["family"], []).append(r)
    for members in fam.values():
        for r, q in zip(members, st.holm([r["p"] for r in members])):
            r["p_holm"] = float(q)


def claims_table(study, warning: pd.DataFrame | None = None, decomposition: pd.DataFrame | None = None,
                 timing: dict | None = None, reps: int = REPS, rng=0) -> pd.DataFrame:
    """One row per claim of :data:`CLAIMS` (:data:`COLUMNS`): estimate with its CI, p and Holm p
    (within the claim's family), seeds per arm, verdict, ``seeds_needed`` (80 % power) for an open
    claim and a ``reason`` that quotes the numbers or says what is missing. ``study``: a
    :class:`~trustnav_core.experiments.study.Study` (or a folder to load); ``warning`` /
    ``decomposition``: DataFrames, read from the folder when None; ``timing``: :func:`c7_rows`'s dict;
    ``rng``: an int seed (or a Generator, from which one is drawn)."""
    if not isinstance(study, sa.Study):
        study = sa.load_study(study)
    seed = int(rng.integers(2**31)) if isinstance(rng, np.random.Generator) else int(rng or 0)
    warning = warning if warning is not None else read_warning(study.path)
    decomposition = decomposition if decomposition is not None else read_decomposition(study.path)
    scores = sa.seed_scores(study)
    rows = c1_c2_rows(scores, reps, seed)
    rows.append(c3_row(c3_cells(scores, reps, seed)))
    rows += c4_rows(study, reps, seed)
    rows += c5_rows(warning, reps, seed)
    rows += c6_rows(scores, warning, reps, seed)
    rows += c7_rows(timing)
    _holm_families(rows)
    for r in rows:
        if "_sd" in r or "_detail" in r:  # computed, waiting for its family's Holm
            decide = {"C1b": _decide_drop_difference, "C2b": _decide_drop_difference}.get(r["id"])
            decide = decide or (_decide_c4 if r["id"].startswith("C4") else _decide_superiority)
            decide(r)
    rows.append(_c6_overall(rows))
    if decomposition is not None and not decomposition.empty:
        for r in rows:
            if r["id"] in ("C4-gaussian", "C4-fgsm"):
                r["reason"] = _join(r["reason"], "decomposition.csv present (descriptive: decomposition_summary)")
    order = {c.id: i for i, c in enumerate(CLAIMS)}
    out = pd.DataFrame(sorted(rows, key=lambda r: order[r["id"]]))[list(COLUMNS)]
    out["seeds_needed"] = pd.array([int(x) if np.isfinite(x) else pd.NA for x in out["seeds_needed"].astype(float)],
                                   dtype="Int64")
    bad = set(out["verdict"]) - set(VERDICTS)
    assert not bad, f"verdicts outside {VERDICTS}: {bad}"
    return out


def write_claims_csv(study_dir, out=None, timing: dict | None = None, reps: int = REPS, rng=0) -> pathlib.Path:
    """Write :func:`claims_table` of ``study_dir`` to ``out`` (default ``study_dir/claims.csv``); returns the path."""
    study_dir = pathlib.Path(study_dir)
    table = claims_table(sa.load_study(study_dir), timing=timing, reps=reps, rng=rng)
    out = pathlib.Path(out) if out is not None else study_dir / "claims.csv"
    table.to_csv(out, index=False, lineterminator="\n")
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m trustnav_core.experiments.claims",
                                     description="Verdicts on the paper's claims C1–C7 (results/canonical/PROTOCOL.md).")
    parser.add_argument("study_dir", type=pathlib.Path)
    parser.add_argument("--timing", type=pathlib.Path, help="JSON of per-repeat µs (see claims.c7_rows)")
    parser.add_argument("--out", type=pathlib.Path, help="default: STUDY_DIR/claims.csv")
    parser.add_argument("--reps", type=int, default=REPS, help="bootstrap resamples and permutations")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    timing = json.loads(args.timing.read_text()) if args.timing else None
    path = write_claims_csv(args.study_dir, args.out, timing=timing, reps=args.reps, rng=args.seed)
    table = pd.read_csv(path)
    with pd.option_context("display.max_rows", None, "display.width", 200, "display.max_colwidth", 60):
        print(table[["id", "estimate", "ci_lo", "ci_hi", "p_holm", "n_per_arm", "verdict", "seeds_needed"]].to_string(index=False))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
