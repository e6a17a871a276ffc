"""Eq. 7 on every moment path an agent's policy takes, each check fed a wrong twin it must reject.

A layer on each input type it accepts (point, diagonal, block, full, low-rank), against Monte Carlo
over the input and the weights; the whole §4.1 policy's μ_a and Σ_a against ``sample_forward``;
and the planted bug of issue 14 — the input-covariance term of ``VariationalLinear`` halved, which
160 tests once let through — patched into the library and rejected.
"""

import pytest
import torch

from trustnav_core.checks.moments import (CONV_EXACT_INPUTS, INPUT_TYPES, check_conv_on, check_linear_on,
                                          check_policy_action_moments, halved_input_term, halved_noise_term,
                                          policy_case, policy_samples, report_policy_action_cov)
from trustnav_core.moments import BlockGaussian, DiagGaussian, Gaussian, LowRankGaussian, VariationalLinear

CONV_CASES = [(cov, kind) for cov, kinds in CONV_EXACT_INPUTS.items() for kind in kinds]
NOISY_INPUTS = [kind for kind in INPUT_TYPES if kind != "point"]  # a point input has no input term to halve
CONV_NOISY = [(cov, kind) for cov, kind in CONV_CASES if kind != "point"]
CONV_SAMPLES = 100_000  # keeps the conv cases fast; SE √2 larger than at 2·10^5, the twins still fail by z > 30


def _halve_linear_input_term(monkeypatch):
    """The planted bug, in the library itself: every dense path halves μ_jᵀ Σ_x μ_j' — before
    assembling, or (a diagonal input) in the v-columns of its feature map, μ_ji μ_j'i + δ σ_j."""
    assemble = VariationalLinear._assemble
    monkeypatch.setattr(VariationalLinear, "_assemble", lambda self, mean, mixed, noise: assemble(self, mean, 0.5 * mixed, noise))
    diag_input_map = VariationalLinear._diag_input_map

    def halved(self):
        feature_map, const, full_index = diag_input_map(self)
        d = self.in_features
        noise = feature_map[:, d:d + 1]  # the μ² columns hold δ σ_j alone
        return torch.cat([0.5 * (feature_map[:, :d] - noise) + noise, feature_map[:, d:]], 1), const, full_index

    monkeypatch.setattr(VariationalLinear, "_diag_input_map", halved)


# ----------------------------------------------------------------------------- dense layer
@pytest.mark.parametrize("output_cov", ["full", "diag"])
@pytest.mark.parametrize("kind", INPUT_TYPES)
def test_eq07_dense_layer_on_every_input_type_matches_monte_carlo(kind, output_cov):
    result = check_linear_on(kind, output_cov)
    assert result.passed, result.summary()


@pytest.mark.parametrize("kind", NOISY_INPUTS)
def test_eq07_dense_check_rejects_a_halved_input_term(kind):
    result = check_linear_on(kind, moments_fn=halved_input_term)
    assert not result.passed and result.max_abs_z > 20, result.summary()


@pytest.mark.parametrize("kind", INPUT_TYPES)
def test_eq07_dense_check_rejects_a_halved_weight_noise_term(kind):
    result = check_linear_on(kind, moments_fn=halved_noise_term)
    assert not result.passed and result.max_abs_z > 20, result.summary()


@pytest.mark.parametrize("output_cov", ["full", "diag"])
@pytest.mark.parametrize("kind", NOISY_INPUTS)
def test_eq07_dense_check_catches_the_planted_bug_in_the_library(monkeypatch, kind, output_cov):
    _halve_linear_input_term(monkeypatch)
    result = check_linear_on(kind, output_cov)
    assert not result.passed and result.max_abs_z > 20, result.summary()


# ----------------------------------------------------------------------------- conv layer
@pytest.mark.parametrize("cov, kind", CONV_CASES, ids=[f"{c}-on-{k}" for c, k in CONV_CASES])
def test_eq07_conv_mode_on_every_exact_input_type_matches_monte_carlo(cov, kind):
    result = check_conv_on(kind, cov, n_samples=CONV_SAMPLES)
    assert result.passed, result.summary()


@pytest.mark.parametrize("cov, kind", CONV_NOISY, ids=[f"{c}-on-{k}" for c, k in CONV_NOISY])
def test_eq07_conv_check_rejects_a_halved_input_term(cov, kind):
    result = check_conv_on(kind, cov, n_samples=CONV_SAMPLES, moments_fn=halved_input_term)
    assert not result.passed and result.max_abs_z > 20, result.summary()


@pytest.mark.parametrize("cov", list(CONV_EXACT_INPUTS))
def test_eq07_conv_check_rejects_a_halved_weight_noise_term(cov):
    result = check_conv_on("point", cov, n_samples=CONV_SAMPLES, moments_fn=halved_noise_term)
    assert not result.passed and result.max_abs_z > 20, result.summary()


def test_eq07_conv_check_refuses_inputs_its_mode_approximates():
    with pytest.raises(ValueError, match="exact on inputs"):
        check_conv_on("block", "diag")


# ----------------------------------------------------------------------------- the whole policy
@pytest.fixture(scope="module")
def policy_draws():
    """10^5 weight draws of the small-width §4.1 policy (shared: sampling does not depend on the trunk)."""
    return policy_samples()


@pytest.mark.parametrize("trunk_cov, head_input", [("diag", DiagGaussian), ("channel", Gaussian), ("full", Gaussian),
                                                   ("lowrank", LowRankGaussian)])
def test_eq07_policy_head_receives_a_type_the_dense_checks_cover(trunk_cov, head_input):
    """The dense checks above are the agents' paths: the head sees exactly these moment types."""
    net, x, pose = policy_case(trunk_cov)
    head = net.variational_layers()[-1]
    seen = []
    head.register_forward_pre_hook(lambda module, args: seen.append(type(args[0])))
    with torch.no_grad():
        net(x, extra=pose)
    assert seen == [head_input]
    assert head_input is not BlockGaussian  # Flatten turns blocks into a full Gaussian


def test_eq07_policy_action_moments_match_sample_forward(policy_draws):
    result = check_policy_action_moments("full", samples=policy_draws)
    assert result.passed, result.summary()


def test_eq07_policy_check_catches_the_planted_bug_in_the_head(monkeypatch, policy_draws):
    _halve_linear_input_term(monkeypatch)
    result = check_policy_action_moments("full", samples=policy_draws)
    assert not result.passed and result.max_abs_z > 10, result.summary()


def test_eq07_policy_check_rejects_a_trunk_without_weight_noise(monkeypatch, policy_draws):
    """Kin of the planted bug in the trunk: the conv layers' σ_j (G + 1) term dropped."""
    from trustnav_core.moments import VariationalConv1d

    noise = VariationalConv1d._noise_second_moment
    monkeypatch.setattr(VariationalConv1d, "_noise_second_moment", lambda self, sbar: 0.0 * noise(self, sbar))
    result = check_policy_action_moments("full", samples=policy_draws)
    assert not result.passed, result.summary()


def test_eq07_policy_diag_trunk_error_is_measured_not_hidden(policy_draws):
    """The agents' diagonal trunk drops the covariances between positions and channels: an
    approximation whose error on Σ_a is real (well above MC noise), reported, never a pass."""
    report = report_policy_action_cov("diag", samples=policy_draws)
    full = report_policy_action_cov("full", samples=policy_draws)
    print(report.summary(), full.summary(), sep="\n")
    # measured (24 beams, 10^5 draws): diag 2.2 % relative, 4.9 MC standard errors; full 0.9 %, 1.9
    assert report.rel_error > 2 * full.rel_error and report.error_to_noise > 2 * full.error_to_noise, (
        report.summary(), full.summary())
