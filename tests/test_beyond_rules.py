"""Chapter 10: the unscented rules, the shared linearised form, and choosing a rule by name."""

import math

import numpy as np
import pytest
import torch

from trustnav_core.checks.beyond import check_unscented_polynomial
from trustnav_core.checks.moments import check_eq08_small_noise, random_spd, report_eq08, taylor_error_vs_noise
from trustnav_core.moments import (BlockGaussian, DiagGaussian, ELU, Gaussian, LowRankGaussian, ReLU, Softmax, Tanh,
                                   UnscentedRule, build_policy)
from trustnav_core.moments.rules import RULES, resolve_rule
from trustnav_core.moments.unscented import sigma_weights

F64 = torch.float64
NEW_RULES = ("unscented", "unscented-joint", "exact-relu", "exact-relu-linear")


def test_sigma_weights_one_dimension_is_three_point_gauss_hermite():
    c, w0m, w0c, wi = sigma_weights(1)
    assert c == pytest.approx(math.sqrt(3)) and w0m == pytest.approx(2 / 3) and w0c == pytest.approx(2 / 3)
    assert wi == pytest.approx(1 / 6)
    x, w = np.polynomial.hermite_e.hermegauss(3)  # probabilists' Gauss–Hermite nodes ±√3, 0
    assert np.allclose(sorted(x), [-c, 0, c]) and np.allclose(sorted(w / w.sum()), sorted([wi, wi, w0m]))
    for d in (2, 3, 8, 64):
        c, w0m, w0c, wi = sigma_weights(d)
        assert w0m + 2 * d * wi == pytest.approx(1.0)
        assert w0m >= 0  # κ = max(3 − d, 0): no negative centre weight
        assert c == pytest.approx(math.sqrt(max(d, 3)))
    with pytest.raises(ValueError):
        sigma_weights(0)


def test_unscented_is_exact_for_quadratics():
    result = check_unscented_polynomial()
    assert result.passed, result.summary()


@pytest.mark.parametrize("wrong", [UnscentedRule(kappa=0.5), UnscentedRule(alpha=0.5)], ids=["kappa0.5", "alpha0.5"])
def test_unscented_polynomial_check_fails_when_the_spread_misses_the_fourth_moment(wrong):
    result = check_unscented_polynomial(rule=wrong)
    assert not result.passed, result.summary()


@pytest.mark.parametrize("rule", ["unscented", "unscented-joint"])
@pytest.mark.parametrize("act", [ReLU, ELU, Tanh, Softmax], ids=lambda a: a.__name__)
def test_unscented_rules_agree_with_monte_carlo_in_the_small_noise_limit(rule, act):
    result = check_eq08_small_noise(act(), rule=rule)
    assert result.passed, result.summary()


class SteepSecant(UnscentedRule):
    """A wrong secant: twice the regression slope (cross-covariances four times too large)."""

    def _marginal(self, act, mean, var):
        m, v, slope = super()._marginal(act, mean, var)
        return m, v, 2.0 * slope


def test_small_noise_check_fails_for_a_wrong_slope():
    result = check_eq08_small_noise(Tanh(), rule=SteepSecant())
    assert not result.passed, result.summary()


def test_unscented_beats_taylor_at_large_noise_and_is_reported_not_verified():
    ratios = [0.2, 0.5]
    taylor = taylor_error_vs_noise(Tanh(), 1.0, ratios, n_samples=50_000)
    ut = taylor_error_vs_noise(Tanh(), 1.0, ratios, n_samples=50_000, rule="unscented")
    assert np.all(ut["var_rel_err"] < 0.5 * taylor["var_rel_err"])
    rep = report_eq08(Tanh(), torch.tensor([0.5, -0.8], dtype=F64), torch.tensor([[1.0, 0.5], [0.5, 1.0]], dtype=F64),
                      n_samples=50_000, rule="unscented")
    assert rep.name.startswith("rule 'unscented'") and rep.error_to_noise > 5  # a real, measured error


def test_taylor_sweep_is_unchanged_by_the_rule_argument():
    a = taylor_error_vs_noise(ELU(), 1.0, [0.1, 1.0], n_samples=20_000)
    b = taylor_error_vs_noise(ELU(), 1.0, [0.1, 1.0], n_samples=20_000, rule="taylor")
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])


def test_linear_rules_are_consistent_across_moment_types():
    gen = torch.Generator().manual_seed(5)
    mean = torch.randn(2, 4, generator=gen, dtype=F64)
    cov_blocks = torch.stack([random_spd(4, gen, scale=0.4) for _ in range(2)])
    block = BlockGaussian(mean, cov_blocks)
    full = block.to_full()
    low = LowRankGaussian.from_cov(mean, full.cov, rank=8)  # rank 8 = n: exact
    for rule in ("unscented", "exact-relu-linear", "taylor"):
        act = ReLU(rule=rule)
        b, f, lr, d = act(block), act(full), act(low), act(block.to_diag())
        torch.testing.assert_close(b.to_full().cov, f.cov)
        torch.testing.assert_close(lr.to_full().cov, f.cov)
        torch.testing.assert_close(d.var.flatten(), f.var)
        assert torch.linalg.eigvalsh(f.cov).min() > -1e-12  # v ≥ a² σ²: PSD


def test_joint_unscented_on_independent_entries_and_point_inputs():
    g = DiagGaussian(torch.tensor([0.3, -1.0, 2.0], dtype=F64), torch.tensor([0.2, 0.5, 0.1], dtype=F64))
    for act in (ReLU(), Tanh()):
        a = UnscentedRule(cross="joint").elementwise(act, g)
        b = UnscentedRule().elementwise(act, g)
        torch.testing.assert_close(a.var, b.var)
    point = Gaussian.deterministic(torch.tensor([0.3, -1.0, 2.0], dtype=F64))
    out = Tanh(rule="unscented-joint")(point)
    torch.testing.assert_close(out.mean, torch.tanh(point.mean))
    assert out.cov.abs().max() < 1e-15


def test_joint_unscented_with_kappa_three_minus_d_can_be_indefinite():
    """Why the default is κ = max(3 − d, 0): Julier's d + κ = 3 makes W₀ < 0 for d > 3."""
    gen = torch.Generator().manual_seed(1)
    g = Gaussian(torch.randn(16, generator=gen, dtype=F64), random_spd(16, gen, scale=1.0))
    bad = UnscentedRule(cross="joint", kappa=3 - 16).elementwise(ReLU(), g)
    good = UnscentedRule(cross="joint").elementwise(ReLU(), g)
    assert torch.linalg.eigvalsh(bad.cov).min() < -1e-3
    assert torch.linalg.eigvalsh(good.cov).min() > -1e-12


def test_unscented_rejects_bad_parameters_and_structures():
    with pytest.raises(ValueError, match="cross"):
        UnscentedRule(cross="pairwise")
    with pytest.raises(ValueError, match="alpha"):
        UnscentedRule(alpha=0.0)
    with pytest.raises(ValueError, match="negative centre"):
        UnscentedRule(alpha=2.0, kappa=2.0)
    low = LowRankGaussian(torch.zeros(2, 4, dtype=F64), torch.ones(1, 2, 4, dtype=F64), torch.ones(2, 4, dtype=F64))
    with pytest.raises(TypeError, match="rule='unscented'"):
        ReLU(rule="unscented-joint")(low)
    with pytest.raises(TypeError, match="Gaussian or DiagGaussian"):
        Softmax(rule="unscented")(BlockGaussian(torch.zeros(2, 3, dtype=F64), torch.zeros(2, 3, 3, dtype=F64)))


def test_every_new_rule_is_registered_and_chosen_by_name_in_build_policy():
    for name in NEW_RULES:
        assert name in RULES and resolve_rule(name).name == name
    torch.manual_seed(0)
    x, pose = torch.rand(2, 1, 40), torch.rand(2, 3)
    for name in NEW_RULES:
        for trunk in ("diag", "channel"):
            net = build_policy(n_beams=40, activation="relu", trunk_cov=trunk, rule=name)
            out = net(x, extra=pose)
            assert out.mean.shape == (2, 3) and torch.isfinite(out.cov).all()
            if name != "unscented-joint":  # the analysis-only rule; the others train
                (out.mean.sum() + out.cov.sum()).backward()
                assert all(torch.isfinite(p.grad).all() for p in net.parameters() if p.grad is not None), (name, trunk)
    net = build_policy(n_beams=40, rule="unscented")  # the default ELU activation works with the unscented rule
    assert torch.isfinite(net(x, extra=pose).cov).all()


def test_depth_references_shared_across_rules_change_nothing():
    """``taylor_error_vs_depth(..., references=d)`` (chapter 10 shares one MC draw per depth across its
    rules) gives the reports of separate calls, bit for bit, and draws each depth's reference once."""
    from trustnav_core.checks.moments import taylor_error_vs_depth
    from trustnav_core.moments import ReLU

    kw = dict(activation=ReLU, weight_var=0.03, n_samples=500, gain=math.sqrt(2))
    refs = {}
    for rule in ("taylor", "unscented"):
        shared = taylor_error_vs_depth([1, 3], rule=rule, references=refs, **kw)
        alone = taylor_error_vs_depth([1, 3], rule=rule, **kw)
        for a, b in zip(shared, alone):
            np.testing.assert_array_equal(a.reference, b.reference)
            np.testing.assert_array_equal(a.approx, b.approx)
            assert a.extra == b.extra
    assert len(refs) == 2  # one per depth, not per (rule, depth)
    other = taylor_error_vs_depth([1], rule="taylor", references=refs, **{**kw, "n_samples": 600})
    assert len(refs) == 3 and other[0].reference is not refs[next(iter(refs))][0]  # other settings: another draw
