"""Uncertainty signals (the claims study's C4 and C5): the logit moments, the warning AUROC and its
labels, the frames files, and the open-loop decomposition with its two identities (Σ_a = J Σ_z Jᵀ
and zero-mean against clipped noise)."""

from __future__ import annotations

import itertools
import math
import pathlib

import numpy as np
import pytest
import torch

from trustnav_core.experiments import sweep as fr
from trustnav_core.experiments import uncertainty as un

from attack_fixtures import frames  # noqa: F401,E402 (pytest fixture: real observations)

RESULTS = pathlib.Path(__file__).resolve().parents[1] / "results"
BOOK = RESULTS / "book-agents" / "runs"
BASELINES = RESULTS / "ch10b-agents" / "runs"


@pytest.fixture(scope="module")
def trust():
    from trustnav_core.agents.checkpoint import load_agent

    return load_agent(BOOK / "trust-nav-seed1")


@pytest.fixture(scope="module")
def det():
    from trustnav_core.agents.checkpoint import load_agent

    return load_agent(BOOK / "det-nav-seed1")


# ---------------------------------------------------------------------------------- AUROC and labels
def _pair_count(u, y) -> float:
    """AUROC by its definition: over every (positive, negative) pair, 1 if u₊ > u₋, ½ if equal."""
    pos, neg = u[y], u[~y]
    return float(sum((a > b) + 0.5 * (a == b) for a, b in itertools.product(pos, neg)) / (len(pos) * len(neg)))


def test_auroc_is_the_pair_count_with_ties_half(rng):
    for n, levels in ((40, 5), (61, 1000), (25, 2)):  # few distinct scores: many ties
        u = rng.integers(0, levels, n).astype(float)
        y = rng.random(n) < 0.3
        y[0], y[1] = True, False
        assert un.auroc(u, y) == pytest.approx(_pair_count(u, y), abs=1e-12)
        try:
            from sklearn.metrics import roc_auc_score
        except ImportError:
            continue
        assert un.auroc(u, y) == pytest.approx(roc_auc_score(y, u), abs=1e-12)
    assert un.auroc([1, 2, 3, 4], [False, False, True, True]) == 1.0
    assert un.auroc([4, 3, 2, 1], [False, False, True, True]) == 0.0
    assert un.auroc([0, 0, 0], [True, False, False]) == 0.5  # a constant score (Det-Nav's tr Σ_a ≡ 0)
    assert math.isnan(un.auroc([1, 2], [True, True]))
    with pytest.raises(ValueError, match="finite"):
        un.auroc([np.nan, 1.0], [True, False])


def test_collision_labels_mark_the_last_k_frames_of_a_collision():
    y = un.collision_labels(30, True, 10)
    assert y.shape == (30,) and y.sum() == 10 and y[-10:].all() and not y[:-10].any()
    # frame t = T − k is the first positive: its collision comes k steps later (T − t = k)
    assert y[20] and not y[19]
    assert un.collision_labels(4, True, 10).all()  # shorter than k
    assert not un.collision_labels(30, False, 10).any()  # truncated or still driving
    with pytest.raises(ValueError):
        un.collision_labels(5, True, 0)


def test_c5_trace_conditions_are_clean_and_gaussian_up_to_02():
    from trustnav_core.experiments.sweep import SweepConfig

    cfg = SweepConfig(gaussian_levels=(1e-4, 0.05, 0.2, 0.3), fgsm_levels=(0.01,))
    assert un.c5_trace_conditions(cfg) == (("none", 0.0), ("gaussian", 1e-4), ("gaussian", 0.05), ("gaussian", 0.2))
    assert cfg.replace(trace_conditions=un.c5_trace_conditions(cfg)).traced("gaussian", 0.2)


# ---------------------------------------------------------------------------------- the frames and warning.csv
def _episode(rng, steps, collided, agent_has_logits=True):
    u = rng.random(steps).astype(np.float32)
    if collided:  # a score that rises before the collision
        u[-5:] += 1.0
    return {"action_variance": u, "logit_variance": u * 3 if agent_has_logits else np.full(steps, np.nan, np.float32),
            "entropy": -u, "top2_gap": 1 - u}


def test_warning_table_from_folded_frames(tmp_path, rng):
    rows = []
    episodes = [("none", 0.0, 0, 40, 1), ("none", 0.0, 1, 50, 0), ("gaussian", 0.1, 0, 8, 1), ("gaussian", 0.3, 0, 30, 1)]
    data = {}
    for agent, logits in (("trust-nav", True), ("det-nav", False)):
        for p, lv, k, steps, col in episodes:
            row = {"agent": agent, "train_seed": 2, "perturbation": p, "level": lv, "episode": k, "steps": steps,
                   "collisions": col, "reward": 1.0}
            rows.append(row)
            data[(agent, p, lv, k)] = _episode(rng, steps, col, logits)
            fr.write_episode(tmp_path / fr.FRAMES / fr.PARTIAL / f"{agent}-seed2", row, data[(agent, p, lv, k)])
    fr.fold_all(tmp_path)
    assert not any((tmp_path / fr.FRAMES / fr.PARTIAL).glob("*-seed*"))
    assert len(fr.frame_keys(tmp_path)) == 2 * len(episodes)
    conds = [("none", 0.0), ("gaussian", 0.1)]  # C5 leaves out σ = 0.3
    tab = un.warning_table(tmp_path, rows, conditions=conds)
    assert list(tab.columns) == list(un.WARNING_COLUMNS)
    # Det-Nav's tr Σ_z is NaN on every frame: no row; every other (score, k) has one per agent
    assert set(tab.loc[tab["agent"] == "det-nav", "score"]) == {"action_variance", "entropy"}
    assert len(tab) == (3 + 2) * len(un.WARNING_KS)
    r = tab[(tab["agent"] == "trust-nav") & (tab["k"] == 10) & (tab["score"] == "action_variance")].iloc[0]
    kept = [e for e in episodes if (e[0], e[1]) in conds]
    assert r["frames"] == sum(e[3] for e in kept)
    assert r["positives"] == sum(min(10, e[3]) for e in kept if e[4])
    u = np.concatenate([data[("trust-nav", p, lv, k)]["action_variance"] for p, lv, k, *_ in kept])
    y = np.concatenate([un.collision_labels(s, c, 10) for *_, s, c in kept])
    assert r["auroc"] == pytest.approx(un.auroc(u, y))
    ent = tab[(tab["agent"] == "trust-nav") & (tab["k"] == 10) & (tab["score"] == "entropy")].iloc[0]
    assert ent["auroc"] == pytest.approx(1 - r["auroc"])  # the same score negated
    # an episode whose row disagrees with its frames is refused
    from trustnav_core.records import RecordError

    bad = [dict(r, steps=41) if (r["agent"], r["episode"], r["perturbation"]) == ("trust-nav", 0, "none") else r for r in rows]
    with pytest.raises(RecordError, match="its row says"):
        un.warning_table(tmp_path, bad)
    path = un.write_warning(tmp_path, rows=rows, conditions=conds)
    assert path.name == "warning.csv" and path.read_text().splitlines()[0] == ",".join(un.WARNING_COLUMNS)


def test_frames_of_an_episode_must_match_its_length(tmp_path):
    row = {"perturbation": "none", "level": 0.0, "episode": 0, "steps": 3, "collisions": 0, "reward": 0.0}
    with pytest.raises(ValueError, match="3 entries"):
        fr.write_episode(tmp_path, row, {"entropy": np.zeros(4)})


# ---------------------------------------------------------------------------------- logit moments
def test_logit_moments_leave_the_policy_bit_for_bit(trust, det, frames):
    from trustnav_core.agents.checkpoint import load_agent

    g, z = trust.action_and_logit_moments(frames)
    ref = trust.action_distribution(frames)
    assert torch.equal(g.mean, ref.mean) and torch.equal(g.cov, ref.cov)
    assert z.mean.shape == (len(frames), 3) and z.cov.shape == (len(frames), 3, 3)
    # Eq. 8 (the Taylor rule of the head): Σ_a = J Σ_z Jᵀ at p = softmax(μ_z) = μ_a, to float32 round-off
    p = torch.softmax(z.mean.double(), -1).numpy()
    np.testing.assert_allclose(p, g.mean.double().numpy(), rtol=1e-5, atol=1e-7)
    jac = un.softmax_jacobian(p)
    sandwich = jac @ z.cov.double().numpy() @ np.swapaxes(jac, -1, -2)
    np.testing.assert_allclose(sandwich, g.cov.double().numpy(), rtol=1e-4, atol=1e-9)
    for agent in (det, load_agent(BASELINES / "bbb-seed0"), load_agent(BASELINES / "mc-dropout-seed0")):
        g, z = agent.action_and_logit_moments(frames)
        assert z is None and g.mean.shape == (len(frames), 3), agent.name


def test_sampled_cov_is_the_sample_covariance_of_the_k_probability_vectors(frames):
    """BBB / MC dropout: Σ_a is 1/(k−1) Σ (p_i − p̄)(p_i − p̄)ᵀ of their k sampled forwards."""
    from trustnav_core.agents.checkpoint import load_agent

    agent = load_agent(BASELINES / "mc-dropout-seed0")
    from trustnav_core.agents.mc_dropout import dropout_forward

    agent.reseed(5)
    g = agent.action_distribution(frames)
    agent.reseed(5)
    ranges, pose = agent.inputs(agent.obs_tensor(frames))
    with torch.no_grad():
        probs = dropout_forward(agent.actor, ranges, pose, agent.k, agent.config.dropout, agent.generator).double().numpy()
    for b in range(len(frames)):
        np.testing.assert_allclose(g.cov[b].double().numpy(), np.cov(probs[:, b, :], rowvar=False), rtol=1e-4, atol=1e-9)


def test_delta_method_is_first_order_in_the_logit_covariance(trust, frames):
    """Σ_a ≈ J Σ_z Jᵀ (Eq. 8) to first order: against Monte Carlo through the softmax with logits
    N(μ_z, c Σ_z), the gap in tr Σ_a relative to tr J c Σ_z Jᵀ is O(c) (it falls tenfold when c
    does), and at small c it is within 4 Monte Carlo standard errors (batch means)."""
    _, z = trust.action_and_logit_moments(frames)
    b = int(torch.diagonal(z.cov, dim1=-2, dim2=-1).sum(-1).argmax())
    mu, cov = z.mean[b].double().numpy(), z.cov[b].double().numpy()
    p = np.exp(mu - mu.max())
    p /= p.sum()
    jac = un.softmax_jacobian(p)
    lin = np.trace(jac @ cov @ jac.T)
    eps = np.random.default_rng(0).standard_normal((200_000, 3)) @ np.linalg.cholesky(cov + 1e-12 * np.eye(3)).T

    def gap(c):
        d = math.sqrt(c) * eps
        y = np.exp(mu + d - (mu + d).max(1, keepdims=True))
        y /= y.sum(1, keepdims=True)
        # common random numbers: the same draws through the linearisation J d, so the noise cancels
        per_batch = [(np.var(yb, 0, ddof=1).sum() - np.var(db @ jac.T, 0, ddof=1).sum(), np.var(yb, 0, ddof=1).sum())
                     for yb, db in zip(np.array_split(y, 20), np.array_split(d, 20))]
        diff, tr = np.array(per_batch).T
        return diff.mean() / (c * lin), diff.std(ddof=1) / math.sqrt(20) / (c * lin), tr.mean(), tr.std(ddof=1) / math.sqrt(20)

    g1, se1, *_ = gap(0.1)
    g2, se2, *_ = gap(0.01)
    assert abs(g1) > 10 * se1 and abs(g2) > 4 * se2, "the gap must be measurable to test its order"
    assert 0.07 < g2 / g1 < 0.13, f"first order: the relative gap should scale as c, got {g1:.3g} -> {g2:.3g}"
    _, _, tr, se = gap(1e-3)
    assert abs(tr - 1e-3 * lin) <= 4 * se


# ---------------------------------------------------------------------------------- zero-mean against clipped noise
def test_zero_mean_noise_is_unbiased_and_clipped_noise_is_not(det, frames):
    from trustnav_core.attacks.transforms import Perturbation, apply_perturbations
    from trustnav_core.attacks.noise import N_RANGES

    sigma, draws = 0.2, 40
    s = np.repeat(frames, draws, axis=0)
    shifts = {}
    for clip in (False, True):
        gens = [np.random.default_rng(i) for i in range(len(s))]
        pf = apply_perturbations(det, s, gens, [Perturbation("gaussian", sigma, "ranges", clip=clip)] * len(s))
        assert np.array_equal(pf.seen[:, N_RANGES:], s[:, N_RANGES:]), "the pose stays clean"
        shifts[clip] = (pf.seen.astype(np.float64) - s)[:, :N_RANGES]
        if not clip:  # unclipped, the applied SNR is the nominal one (up to the float32 of what the agent sees)
            np.testing.assert_allclose(pf.snr_db, pf.snr_db_nominal, atol=1e-3)
            assert (pf.seen[:, :N_RANGES] < 0).any() and (pf.seen[:, :N_RANGES] > 1).any()
    ranges = s[:, :N_RANGES]
    n = shifts[False].size
    assert abs(shifts[False].mean()) <= 4 * sigma / math.sqrt(n)  # σ/√n: the mean of n draws of N(0, σ²)
    short = ranges < sigma  # a short range is pushed long: clip(s + σn) − s ≥ −s
    d = shifts[True][short]
    assert short.sum() > 100 and d.mean() > 4 * d.std(ddof=1) / math.sqrt(d.size)


def test_variance_decomposition_rows(trust, det, frames):
    rows = un.variance_decomposition(trust, frames, (0.05, 0.2), draws=2, rng=3, train_seed=1)
    assert [r["quantity"] for r in rows] == list(un.DECOMPOSITION_QUANTITIES) * 2
    assert all(set(r) == set(un.DECOMPOSITION_COLUMNS) for r in rows)
    by = {(r["level"], r["quantity"]): r for r in rows}
    for level in (0.05, 0.2):
        for q in ("action_variance_clipped", "action_variance", "logit_variance", "jacobian_sq_norm", "top2_gap"):
            r = by[(level, q)]
            assert r["clean"] > 0 and r["ratio"] == pytest.approx(r["value"] / r["clean"]), q
        assert by[(level, "action_variance_clipped")]["clean"] == by[(level, "action_variance")]["clean"]
        assert math.isnan(by[(level, "noise_mean")]["ratio"]) and by[(level, "noise_mean")]["clean"] == 0
    assert by[(0.05, "action_variance")]["train_seed"] == 1 and by[(0.05, "action_variance")]["agent"] == "trust-nav"
    # the same draws at every level and for both noises: repeatable from the seed
    again = un.variance_decomposition(trust, frames, (0.05, 0.2), draws=2, rng=3, train_seed=1)
    assert [r["value"] for r in again] == [r["value"] for r in rows]
    d = {r["quantity"]: r for r in un.variance_decomposition(det, frames, (0.1,), draws=1, rng=0)}
    assert math.isnan(d["logit_variance"]["value"]) and d["action_variance"]["value"] == 0.0
    assert math.isnan(d["action_variance"]["ratio"]) and d["jacobian_sq_norm"]["value"] > 0
