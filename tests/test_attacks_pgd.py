"""The attack audit (chapter 10b): PGD and EOT next to FGSM — the constraints, PGD(1 step) = FGSM,
and PGD lowering the clean action's objective at least as much as FGSM (measured on fixed seeds)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from trustnav_core.attacks import Perturbation, eot_fgsm, eot_pgd, fgsm, fgsm_details, pgd, pgd_details
from trustnav_core.attacks.pgd import attack_objective_values, expected_gradient

from attack_fixtures import agents, frames, small_attack_agent  # noqa: F401 (pytest fixtures)

_agent = small_attack_agent


def linf_violation(clean: np.ndarray, adv: np.ndarray, eps: float) -> float:
    """Largest amount [normalised units] by which ``adv`` leaves the ε-ball around ``clean`` or [0, 1]
    (computed in float64; float32 storage of the iterate may add one ulp, ~6e-8)."""
    d = np.abs(adv.astype(np.float64) - clean.astype(np.float64)).max()
    out_box = max(0.0, -adv.min(), adv.max() - 1.0)
    return max(0.0, d - eps, out_box)


ULP = 1e-6  # float32 storage of an iterate in [0, 1] [normalised units]


@pytest.mark.parametrize("name", ["trust-nav", "det-nav"])
@pytest.mark.parametrize("eps", [1e-3, 0.05, 0.1])
def test_pgd_one_step_without_random_start_is_fgsm(agents, frames, name, eps):
    a = pgd(agents[name], frames, eps, steps=1)
    b = fgsm(agents[name], frames, eps)
    assert a.dtype == b.dtype and np.array_equal(a, b)


@pytest.mark.parametrize("name", ["trust-nav", "det-nav"])
@pytest.mark.parametrize("eps", [0.01, 0.05])
def test_pgd_lowers_clean_action_objective_at_least_as_much_as_fgsm(agents, frames, name, eps):
    agent = agents[name]
    f = fgsm_details(agent, frames, eps)
    after_fgsm = attack_objective_values(agent, f.adversarial, f.action)
    res = pgd_details(agent, frames, eps, steps=10)
    np.testing.assert_array_equal(res.action, f.action)
    np.testing.assert_allclose(res.objective, f.objective, rtol=1e-6, atol=1e-9)
    # the last row of the trajectory is ℓ at the returned state: recompute it independently
    np.testing.assert_allclose(res.trajectory[-1], attack_objective_values(agent, res.adversarial, res.action),
                               rtol=1e-6, atol=1e-9)
    assert (after_fgsm < f.objective).all(), "FGSM must lower the clean action's objective on these frames"
    # measured, frame by frame (values on this seed: see chapter 10b): PGD never does worse than FGSM ...
    assert (res.trajectory[-1] <= after_fgsm + 1e-6).all(), (res.trajectory[-1], after_fgsm)
    # ... and on average strictly better
    assert res.trajectory[-1].mean() < after_fgsm.mean()


@pytest.mark.parametrize("name", ["trust-nav", "det-nav"])
def test_pgd_stays_in_eps_ball_and_unit_box(agents, frames, name):
    rng = np.random.default_rng(3)
    for eps in (1e-3, 0.05, 0.3):
        for kw in ({}, {"rng": rng}, {"step_size": 0.5 * eps}, {"steps": 3, "step_size": 10.0}):
            adv = pgd(agents[name], frames, eps, **kw)
            assert adv.shape == frames.shape and adv.dtype == frames.dtype
            assert linf_violation(frames, adv, eps) <= ULP, (eps, kw)
    # clipping bites at ε = 0.3 (ranges near 1 and 0): the box is active, not vacuous
    adv = pgd(agents[name], frames, 0.3)
    assert ((frames + 0.3 > 1) & (adv == 1)).any() or ((frames - 0.3 < 0) & (adv == 0)).any()


def test_linf_violation_detects_an_unprojected_step(agents, frames):
    """The constraint measure is not vacuous: a gradient-sign walk of 10 steps of ε without
    projection leaves the ball."""
    agent, eps = agents["trust-nav"], 0.02
    x = frames.astype(np.float64)
    a = None
    for _ in range(10):
        _, g, a = expected_gradient(agent, x, a)
        x = np.clip(x - eps * np.sign(g), 0, 1)
    assert linf_violation(frames, x, eps) > 5 * eps


def test_pgd_random_start_is_seeded_and_differs(agents, frames):
    agent = agents["det-nav"]
    a = pgd(agent, frames, 0.05, rng=np.random.default_rng(1))
    b = pgd(agent, frames, 0.05, rng=np.random.default_rng(1))
    c = pgd(agent, frames, 0.05)
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_pgd_part_ranges_leaves_pose_alone(agents, frames):
    adv = pgd(agents["trust-nav"], frames, 0.05, part="ranges", rng=np.random.default_rng(0))
    np.testing.assert_array_equal(adv[:, 360:], frames[:, 360:])
    assert (adv[:, :360] != frames[:, :360]).any()


def test_eot_on_a_deterministic_agent_equals_plain_attacks(agents, frames):
    agent = agents["trust-nav"]
    np.testing.assert_array_equal(eot_fgsm(agent, frames, 0.05, samples=3), fgsm(agent, frames, 0.05))
    np.testing.assert_array_equal(eot_pgd(agent, frames, 0.05, samples=2, steps=4), pgd(agent, frames, 0.05, steps=4))


def test_single_frame_and_torch_input(agents, frames):
    one = pgd(agents["det-nav"], frames[0], 0.05, steps=3)
    assert one.shape == frames[0].shape
    np.testing.assert_array_equal(one, pgd(agents["det-nav"], torch.from_numpy(frames[:1]), 0.05, steps=3)[0])


@pytest.mark.parametrize("kw, err", [({"steps": 0}, ValueError), ({"steps": 2.5}, ValueError),
                                     ({"step_size": -0.1}, ValueError), ({"random_start": True}, ValueError),
                                     ({"samples": 0}, ValueError)])
def test_pgd_bad_arguments(agents, frames, kw, err):
    with pytest.raises(err):
        pgd_details(agents["det-nav"], frames, 0.05, **kw)


def test_pgd_bad_eps(agents, frames):
    with pytest.raises(ValueError):
        pgd(agents["det-nav"], frames, 1.5)
    with pytest.raises(ValueError):
        Perturbation("pgd", 2.0)
    with pytest.raises(ValueError):
        Perturbation("pgd", 0.1, steps=0)


def test_pgd_perturbation_in_lockstep(agents):
    """``Perturbation("pgd")`` runs in the batched evaluation and records flips and SNR."""
    from trustnav_core.experiments.evaluate import evaluate_lockstep

    res = evaluate_lockstep(agents["det-nav"], 2, 5, [Perturbation("pgd", 0.05, steps=3), Perturbation("fgsm", 0.05)],
                            max_steps=6)
    assert [r["perturbation"] for r in res] == ["pgd", "fgsm"]
    for r in res:
        assert np.isfinite(r["mean_snr_db"]) and 0.0 <= r["action_flip_fraction"] <= 1.0


def test_sweep_config_pgd_levels():
    from trustnav_core.experiments.sweep import SweepConfig

    cfg = SweepConfig(preset="smoke", episodes=1, pgd_levels=(0.05, 0.01))
    assert cfg.pgd_levels == (0.01, 0.05) and ("pgd", 0.05) in cfg.conditions()
    assert ("pgd", 0.05) not in SweepConfig(preset="smoke").conditions()  # off by default: old sweeps unchanged
    with pytest.raises(ValueError):
        SweepConfig(pgd_levels=(1.5,))


def test_attack_audit_rows(agents, frames):
    from trustnav_core.experiments.evaluate import attack_audit

    df = attack_audit(agents["trust-nav"], frames, (0.01, 0.05))
    assert list(df["attack"]) == ["fgsm", "pgd"] * 2 and (df["flip_floor"] == 0).all()
    for eps, g in df.groupby("eps"):
        fg, pg = g.set_index("attack").loc["fgsm"], g.set_index("attack").loc["pgd"]
        assert fg["drop"] > 0 and pg["drop"] >= fg["drop"] - 1e-9 and pg["gradients"] == 10
    torch.manual_seed(0)
    from trustnav_core.agents import get_preset, make_agent

    bbb = make_agent("bbb", get_preset("smoke", "bbb").replace(policy_head_gain=1.0, init_var=1e-3)).parameters_frozen()
    a = attack_audit(bbb, frames, (0.05,), steps=2, eot_samples=2, eval_samples=4)
    b = attack_audit(bbb, frames, (0.05,), steps=2, eot_samples=2, eval_samples=4)
    assert list(a["attack"]) == ["fgsm", "pgd", "eot-fgsm", "eot-pgd"] and 0 <= a["flip_floor"].iloc[0] <= 1
    pd_testing = __import__("pandas").testing
    pd_testing.assert_frame_equal(a, b)  # reseeded: reproducible
    from trustnav_core.experiments.evaluate import audit_summary

    s = audit_summary(pd_concat([df, a]))
    assert len(s) == 3 and set(s["best_attack"]) <= {"pgd", "eot-fgsm", "eot-pgd"}
    assert (s["best_over_fgsm"] > 0).all() and (s.loc[s["agent"] == "trust-nav", "best_attack"] == "pgd").all()


def test_stored_audit_round_trips_under_its_key_only(agents, tmp_path, monkeypatch):
    """store_audit's rows read back bit for bit (float64 through CSV), only for the same settings,
    weights and code; a changed weight or setting computes afresh."""
    import pandas as pd

    from trustnav_core.experiments.evaluate import audit_agents, store_audit, stored_audit

    two = {"trust-nav": agents["trust-nav"], "det-nav": agents["det-nav"]}
    config = dict(frames=2, eps_values=(0.05,), steps=2, every=3)
    store_audit(tmp_path, two, **config)
    got = stored_audit(tmp_path, two, **config)
    pd.testing.assert_frame_equal(got, audit_agents(two, **config), check_exact=True)
    assert stored_audit(tmp_path, two, **{**config, "steps": 3}) is None
    assert stored_audit(tmp_path, {"trust-nav": two["trust-nav"]}, **config) is None
    with torch.no_grad():
        p = next(two["det-nav"].actor.parameters())
        kept = p.clone()
        p.add_(1.0)
        try:
            assert stored_audit(tmp_path, two, **config) is None
        finally:
            p.copy_(kept)  # the fixture's agent back, bit for bit
    monkeypatch.setattr("trustnav_core.records.code_hash", lambda: "another-code")
    assert stored_audit(tmp_path, two, **config) is None


def pd_concat(frames):
    import pandas as pd

    return pd.concat(frames, ignore_index=True)


def test_pgd_shared_start_and_no_final_objective_change_nothing(frames):
    """A clean-state gradient computed once (``start``, with the generator state it left restored) and
    ``final_objective=False`` give the iterates of a fresh call, bit for bit, also for a sampled policy
    (the attack audit shares one start across its ε)."""
    from trustnav_core.agents import get_preset, make_agent

    torch.manual_seed(0)
    bbb = make_agent("bbb", get_preset("smoke", "bbb").replace(policy_head_gain=1.0, init_var=1e-3)).parameters_frozen()
    action = bbb.action_distribution(frames).mean.argmax(-1).numpy()
    bbb.reseed(3)
    ell0, grad0, _ = expected_gradient(bbb, frames, action, 2)
    state = bbb.generator.get_state()
    for eps in (0.01, 0.05):
        bbb.reseed(3)
        fresh = pgd_details(bbb, frames, eps, steps=3, samples=2, action=action)
        bbb.generator.set_state(state)
        shared = pgd_details(bbb, frames, eps, steps=3, samples=2, action=action, start=(ell0, grad0),
                             final_objective=False)
        np.testing.assert_array_equal(shared.adversarial, fresh.adversarial)
        np.testing.assert_array_equal(shared.trajectory[:-1], fresh.trajectory[:-1])
        assert np.isnan(shared.trajectory[-1]).all()
    with pytest.raises(ValueError):
        pgd_details(bbb, frames, 0.05, start=(ell0, grad0))  # a start needs the action it was computed for
