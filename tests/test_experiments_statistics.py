"""Statistics of the decisive study (trustnav_core.experiments.statistics, .study, book
chapter 9): known values, a coverage simulation, the MDE by hand, and the whole analysis on a
synthetic study folder written to tmp_path (never the real results)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from trustnav_core.experiments import statistics as st


# ------------------------------------------------------------------------------- known values
def test_iqm_of_known_arrays():
    assert st.iqm(np.arange(1, 9)) == pytest.approx(4.5)  # 25 % of 8 cut from each end: mean(3, 4, 5, 6)
    x = np.array([[0.0, 100.0], [1.0, 2.0], [3.0, -50.0], [4.0, 5.0]])  # runs × tasks: pooled, 2 cut each end
    assert st.iqm(x) == pytest.approx(np.mean([1.0, 2.0, 3.0, 4.0]))
    assert st.iqm([7.0]) == 7.0


def test_holm_on_known_p_values():
    adj = st.holm([0.01, 0.04, 0.03, 0.005])
    # sorted 0.005·4 = 0.02, 0.01·3 = 0.03, 0.03·2 = 0.06, 0.04·1 = 0.04 → monotone 0.06
    np.testing.assert_allclose(adj, [0.03, 0.06, 0.06, 0.02])
    np.testing.assert_allclose(st.holm([0.5, 0.9]), [1.0, 1.0])  # 0.5·2 = 1, then monotone
    out = st.holm([0.02, np.nan, 0.04])
    assert np.isnan(out[1]) and np.allclose(out[[0, 2]], [0.04, 0.04])


def test_probability_of_improvement_extremes():
    rng = np.random.default_rng(1)
    y = rng.normal(0, 1, 12)
    p = st.probability_of_improvement(y + 10, y, reps=200, rng=0)
    assert p["estimate"] == 1.0 and p["lo"] == 1.0 and p["hi"] == 1.0
    same = st.probability_of_improvement(y, y, reps=200, rng=0)
    assert same["estimate"] == pytest.approx(0.5) and same["lo"] < 0.5 < same["hi"]
    assert st.probability_of_improvement(y, y + 10, reps=50, rng=0)["estimate"] == 0.0
    # ties count ½: the Mann–Whitney U of scipy over n_x n_y
    from scipy.stats import mannwhitneyu

    a, b = np.array([1.0, 2.0, 2.0, 5.0]), np.array([2.0, 3.0, 0.0])
    u = mannwhitneyu(a, b, alternative="greater").statistic
    assert st.probability_of_improvement(a, b, reps=10)["estimate"] == pytest.approx(u / 12)


def test_performance_profile_counts_scores_above_tau():
    pp = st.performance_profile([0.1, 0.4, 0.6, 0.9], [0.0, 0.5, 0.9, 1.0], reps=100, rng=0)
    np.testing.assert_allclose(pp["fraction"], [1.0, 0.5, 0.0, 0.0])  # strictly greater than τ
    assert np.all(pp["lo"] <= pp["fraction"]) and np.all(pp["fraction"] <= pp["hi"])


def test_difference_ci_sign_and_mann_whitney():
    rng = np.random.default_rng(2)
    x, y = rng.normal(1.0, 0.2, 15), rng.normal(0.0, 0.2, 10)
    d = st.difference_ci(x, y, reps=500, rng=0)
    assert d["lo"] > 0 and d["lo"] <= d["estimate"] <= d["hi"] and (d["n_x"], d["n_y"]) == (15, 10)
    assert st.mann_whitney_p(x, y) < 1e-4
    assert st.mann_whitney_p(x, y) == pytest.approx(st.mann_whitney_p(y, x))


def test_scores_must_be_finite():
    with pytest.raises(ValueError):
        st.bootstrap_ci([1.0, np.nan, 2.0])


def test_bootstrap_ci_covers_the_truth_at_its_nominal_rate():
    """IQM of n = 20 normal scores (IQM = mean for a symmetric law): the 95 % interval must cover
    the true centre in 95 % of simulated studies, within 3 binomial standard errors (plus 0.02 for
    the percentile bootstrap's known small-sample undercoverage)."""
    rng = np.random.default_rng(3)
    sims, n = 300, 20
    hits = 0
    for _ in range(sims):
        ci = st.bootstrap_ci(rng.normal(0.3, 1.0, n), reps=600, rng=rng)
        hits += ci["lo"] <= 0.3 <= ci["hi"]
    rate, se = hits / sims, math.sqrt(0.95 * 0.05 / sims)
    assert abs(rate - 0.95) <= 3 * se + 0.02, f"coverage {rate:.3f}"


def test_min_detectable_effect_by_hand():
    # normal: (z_.975 + z_.8) · sd · √(2/n) with z_.975 = 1.959964, z_.8 = 0.841621
    assert st.min_detectable_effect(1.0, 20, method="normal") == pytest.approx((1.959964 + 0.841621) * math.sqrt(0.1), rel=1e-6)
    # t with 38 degrees of freedom: t_.975 = 2.024394, t_.8 = 0.851183
    assert st.min_detectable_effect(2.0, 20) == pytest.approx((2.024394 + 0.851183) * 2.0 * math.sqrt(0.1), rel=1e-5)
    assert st.min_detectable_effect(1.0, 80) == pytest.approx(st.min_detectable_effect(1.0, 20) / 2, rel=0.02)
    with pytest.raises(ValueError):
        st.min_detectable_effect(1.0, 1)


def test_functions_agree_with_rliable():
    """Cross-check against the reference implementation, where it is installed (not a dependency)."""
    pytest.importorskip("rliable")
    from rliable import metrics

    rng = np.random.default_rng(4)
    x, y = rng.normal(0.5, 0.3, (10, 3)), rng.normal(0.4, 0.3, (8, 3))
    assert st.iqm(x) == pytest.approx(metrics.aggregate_iqm(x))
    assert st.probability_of_improvement(x, y, reps=10)["estimate"] == pytest.approx(metrics.probability_of_improvement(x, y))


# ------------------------------------------------------------------------------- the analysis
@pytest.fixture
def synthetic_study(tmp_path):
    from trustnav_core.experiments.study import write_synthetic_study

    def make(**kw):
        return write_synthetic_study(tmp_path / f"study{len(list(tmp_path.iterdir()))}", **kw)
    return make


def test_analysis_end_to_end_on_a_synthetic_study(synthetic_study):
    from trustnav_core.experiments import study as sa

    levels = {"gaussian": (0.02, 0.2), "fgsm": (0.01, 0.05, 0.1), "fgsm-common": (0.03,), "pgd-common": (0.03,)}
    path = synthetic_study(seeds={"trust-nav": 8, "det-nav": 8, "det-nav-gauss": 5}, levels=levels,
                           sensitivity={"trust-nav": 0.05, "det-nav": 0.8, "det-nav-gauss": 0.05}, episodes=3)
    study = sa.load_study(path)
    assert study.synthetic
    out = sa.analyse(study, reps=300)
    assert out["levels"] == {k: list(v) for k, v in sorted(levels.items())}  # read from the data
    sc = out["scores"]
    assert (sc["episodes"] == 3).all()
    # episodes averaged within a seed first, then normalised with the anchors
    r = study.results
    one = r[(r.agent == "det-nav") & (r.train_seed == 2) & (r.perturbation == "fgsm") & (r.level == 0.05)]
    want = (one["reward"].mean() - study.anchors["random_return"]) / (study.anchors["reference_return"] - study.anchors["random_return"])
    got = sc[(sc.agent == "det-nav") & (sc.train_seed == 2) & (sc.perturbation == "fgsm") & (sc.level == 0.05)]["score"]
    assert got.item() == pytest.approx(want)
    ep = out["all"]["endpoints"]
    e2 = ep[(ep.agent == "det-nav") & (ep.train_seed == 2)]["E2"].item()
    s = sc[(sc.agent == "det-nav") & (sc.train_seed == 2)].set_index(["perturbation", "level"])["score"]
    assert e2 == pytest.approx(np.mean([s[("none", 0.0)] - s[("fgsm", lv)] for lv in levels["fgsm"]]))
    cmp_ = out["all"]["comparisons"].set_index(["x", "y", "endpoint"])
    prim = cmp_.loc[("trust-nav", "det-nav", "E1")]
    assert (prim["n_x"], prim["n_y"]) == (8, 8)
    assert cmp_.loc[("trust-nav", "det-nav-gauss", "E1")]["n_y"] == 5  # partial arm: n from the data
    assert prim["verdict"] == "reproduced" and prim["diff_lo"] > 0 and prim["poi"] > 0.9
    # Holm within the primary family of the comparison
    fam = out["all"]["comparisons"].query("x == 'trust-nav' and y == 'det-nav' and tier == 'primary'")
    np.testing.assert_allclose(fam["p_holm"], st.holm(fam["p"]))
    # competent-only analysis uses only competent seeds
    comp = study.competence
    k = int(comp[comp.agent == "trust-nav"]["competent"].sum())
    assert out["competent"]["comparisons"].set_index(["x", "y", "endpoint"]).loc[("trust-nav", "det-nav", "E1")]["n_x"] == k
    counts = out["competence"]
    assert counts.loc["trust-nav", "competent"] == k and counts.loc["det-nav-gauss", "n"] == 5
    assert 0 <= counts.loc["trust-nav", "wilson_lo"] <= counts.loc["trust-nav", "rate"] <= counts.loc["trust-nav", "wilson_hi"]
    # variance test: only Trust-Nav has tr Σ_a > 0
    var = out["all"]["variance"].set_index(["agent", "perturbation"])
    assert var.loc[("trust-nav", "gaussian"), "n_seeds"] == 8 and np.isnan(var.loc[("det-nav", "gaussian"), "p"])
    assert var.loc[("trust-nav", "fgsm"), "median_rho"] > 0
    # curves and profiles per arm; tables beside the paper's
    cur = out["all"]["curves"]
    assert set(cur["agent"]) == set(sa.ARMS) and cur[(cur.agent == "det-nav-gauss")]["n"].max() == 5
    prof = out["all"]["profiles"]
    assert set(prof["condition"]) == {"clean", "gaussian 0.2", "fgsm 0.05", "fgsm-common 0.03", "pgd-common 0.03"}
    t3 = sa.tables_beside_paper(sc, "gaussian", reps=100)
    paper_row = t3[(t3.level == 0.2) & (t3.agent == "det-nav")]
    assert paper_row["paper_avg"].item() == pytest.approx(812.423)
    assert (t3["avg_lo"] <= t3["avg_mean"]).all()


def test_paper_gap_converts_into_score_points_by_the_clean_reward(synthetic_study):
    """A relative drop d is d · R̄_clean in reward, d · R̄_clean / (R_reference − R_random) in score
    points (results/canonical/PROTOCOL.md, "Degradation curve"); the targets of analyse() once used
    d · s_clean, which leaves out R_random."""
    from trustnav_core.experiments import study as sa

    anchors = {"random_return": -100.0, "reference_return": 300.0}
    assert sa.gap_in_score_points(0.1, 200.0, anchors) == pytest.approx(0.05)  # 20 reward over a 400 span
    # (s_clean = 0.75 here: the old formula gave 0.075)
    study = sa.load_study(synthetic_study(seeds=4, episodes=2))
    out = sa.analyse(study, subsets=("all",), reps=50)
    clean = out["scores"].query("perturbation == 'none'")
    span = study.anchors["reference_return"] - study.anchors["random_return"]
    cmp_ = out["all"]["comparisons"].set_index(["x", "y", "endpoint"])
    for endpoint in ("E1", "E2"):
        gap = sa.paper_gap(sa.ENDPOINTS[endpoint][0])
        want = gap * st.iqm(clean["reward"]) / span
        target = cmp_.loc[("trust-nav", "det-nav", endpoint), "target"]
        assert target == pytest.approx(want, rel=1e-12)
        assert abs(gap * st.iqm(clean["score"]) - want) > 0.1 * abs(want)  # the old formula is excluded
    assert np.isnan(cmp_.loc[("trust-nav", "det-nav-gauss", "E1"), "target"])  # no paper effect for the control


def test_a_null_effect_is_not_resolvable(synthetic_study):
    from trustnav_core.experiments import study as sa

    path = synthetic_study(seeds=5, sensitivity={a: 0.3 for a in sa.ARMS}, episodes=2, rng=5)
    cmp_ = sa.analyse(sa.load_study(path), subsets=("all",), reps=300)["all"]["comparisons"]
    assert (cmp_["verdict"] != "reproduced").all()


def test_verdict_rules():
    from trustnav_core.experiments.study import verdict

    base = {"x": "trust-nav", "y": "det-nav", "endpoint": "E1", "n_x": 20, "n_y": 20, "poi": 0.7, "poi_lo": 0.55, "poi_hi": 0.85}
    assert verdict({**base, "diff": 0.1, "diff_lo": 0.05, "diff_hi": 0.15, "p_holm": 0.001}, 0.07)[0] == "reproduced"
    assert "smaller than the paper" in verdict({**base, "diff": 0.02, "diff_lo": 0.01, "diff_hi": 0.03, "p_holm": 0.01}, 0.07)[1]
    assert verdict({**base, "diff": 0.0, "diff_lo": -0.02, "diff_hi": 0.02, "p_holm": 0.9}, 0.07)[0] == "refuted"
    assert verdict({**base, "diff": 0.0, "diff_lo": -0.05, "diff_hi": 0.1, "p_holm": 0.9}, 0.07)[0] == "not resolvable at this scale"
    rev = verdict({**base, "diff": -0.1, "diff_lo": -0.15, "diff_hi": -0.05, "p_holm": 0.001})
    assert rev[0] == "refuted" and "reversed" in rev[1]
    # no target (secondary endpoints, other contrasts): no evidence of a difference is not a refutation
    assert verdict({**base, "diff": 0.0, "diff_lo": -0.02, "diff_hi": 0.01, "p_holm": 0.9})[0] == "not resolvable at this scale"
    assert verdict({**base, "diff": np.nan, "n_x": 1})[0] == "not resolvable at this scale"


def test_missing_files_are_named(tmp_path):
    from trustnav_core.experiments import study as sa

    with pytest.raises(FileNotFoundError, match="anchors.json"):
        sa.load_study(tmp_path)


def test_evaluate_competence_runs_the_criterions_own_episodes():
    """Without ``rows`` it gates the test episodes 0 … episodes − 1 of the stream, as run_competence and
    the committed studies do (it once passed max_steps where test_episodes takes first_episode)."""
    from trustnav_core.agents import RandomAgent
    from trustnav_core.experiments import study as competence

    own = competence.evaluate_competence(RandomAgent(3), 5, episodes=3, max_steps=40)
    rows = competence.test_episodes(RandomAgent(3), 5, 3, max_steps=40)
    assert [r["steps"] <= 40 for r in rows] == [True] * 3
    assert own == competence.evaluate_competence(None, 5, rows=rows)
