"""A fixed sample of real one-line mutants of the core, each of which named tests must kill.

The full mutation run (``tools/mutation.py``, ``results/mutation/report.md``) is too slow for the
suite; this sample keeps the suite's power from regressing silently. Each mutant replaces one exact
line of one function (the library's source is untouched: the function's code object is swapped for
the mutated one while the killer runs, then restored) and every listed test must then fail with an
assertion. A mutant whose line is no longer in the source fails here too: the sample must be
updated, not shrunk in silence.
"""

from __future__ import annotations

import __future__
import importlib
import inspect
import textwrap

import numpy as np
import pytest

from attack_fixtures import agents, frames  # noqa: F401 (pytest fixtures for the FGSM killers)

# (module, function, exact line fragment, its mutant, killers: (test module, test name, explicit args))
SAMPLE = [
    ("trustnav_core.world.reward", "motion_reward", "FORWARD_REWARD if action == 0", "FORWARD_REWARD if action == 1",
     [("test_world_reward", "test_eq10_cases", {})]),
    ("trustnav_core.world.reward", "exploration_bonus", "math.tanh(zeta / f_d)", "math.tanh(f_d / zeta)",
     [("test_world_reward", "test_eq10_bonus_limits_and_refusals", {})]),
    ("trustnav_core.agents.losses", "td_error", "gamma * not_done * next_value", "gamma * next_value",
     [("test_agents_learning_rule", "test_eq09_td_error_bootstraps_truncation_but_not_termination", {})]),
    ("trustnav_core.agents.losses", "lambda_advantages", "gamma * lam * not_done[t]", "gamma * not_done[t]",
     [("test_agents_learning_rule", "test_lambda_advantages_are_discounted_sums_of_deltas", {})]),
    ("trustnav_core.agents.losses", "critic_loss", "0.5 * delta.pow(2)", "1.0 * delta.pow(2)",
     [("test_agents_losses", "test_eq15_critic_loss_is_half_the_mean_squared_td_error", {})]),
    ("trustnav_core.moments.kl", "kl_isotropic", "mean_sq_norm / prior_var", "mean_sq_norm",
     [("test_moments_eq04", "test_eq04_kl_matches_monte_carlo_for_prior_variance_not_one", {"c": 2.0})]),
    ("trustnav_core.moments.product", "product_cov_blocks", 'torch.einsum("...akbk->...ab", c) + mean_x',
     'mean_x', [("test_moments_eq07", "test_eq07_product_moments_match_monte_carlo", {})]),
    ("trustnav_core.moments.likelihood", "gaussian_log_likelihood", "logdet = 2.0 *", "logdet = 1.0 *",
     [("test_moments_eq16", "test_eq16_full_rank_matches_torch_distributions", {})]),
    ("trustnav_core.moments.exact_relu", "rectified_moments", "m = mu * cdf + sigma * pdf", "m = mu * cdf",
     [("test_beyond_exact_relu", "test_exact_relu_moments_match_monte_carlo", {"structure": "diag"})]),
    ("trustnav_core.slam.optimality", "_small_cholesky_fd", "math.exp((2.0 / 3.0)", "math.exp((1.0 / 3.0)",
     [("test_slam_optimality", "test_eq01_small_scalar_path_matches_numpy_path", {})]),
    ("trustnav_core.slam.models", "observe", "np.arctan2(d[:, 1], d[:, 0]) - pose[2]",
     "np.arctan2(d[:, 1], d[:, 0]) + pose[2]",
     [("test_slam_ekf", "test_motion_observation_and_inverse_jacobians_match_finite_differences", {})]),
    ("trustnav_core.slam.models", "motion", "x + dx * c - dy * s", "x + dx * c + dy * s",
     [("test_slam_ekf", "test_motion_observation_and_inverse_jacobians_match_finite_differences", {})]),
    ("trustnav_core.attacks.snr", "snr_db_from_noise", "out = 10.0 *", "out = 20.0 *",
     [("test_attacks_eq20", "test_eq20_known_power", {})]),
    ("trustnav_core.attacks.noise", "gaussian_noise", "noise *= std", "noise *= std * std",
     [("test_attacks_eq20", "test_eq20_gaussian_noise_power", {})]),
    ("trustnav_core.attacks.fgsm", "fgsm_details", "1.0 if printed_sign else -1.0", "-1.0 if printed_sign else 1.0",
     [("test_attacks_eq19", "test_eq19_first_order_drop", {"name": "trust-nav", "eps": 1e-3})]),
    # issue 14's planted bug: the input-covariance term of the dense layer on a diagonal input halved
    ("trustnav_core.moments.linear", "VariationalLinear._diag_input_map", "torch.cat([mixed + noise,",
     "torch.cat([0.5 * mixed + noise,",
     [("test_moments_paths", "test_eq07_dense_layer_on_every_input_type_matches_monte_carlo",
       {"kind": "diag", "output_cov": "full"})]),
]


def _mutated_code(func, fragment: str, replacement: str):
    """The code object of ``func`` with the one line holding ``fragment`` rewritten."""
    source = textwrap.dedent(inspect.getsource(func))
    lines = [i for i, line in enumerate(source.splitlines()) if fragment in line]
    assert len(lines) == 1, f"{func.__qualname__}: {fragment!r} is on {len(lines)} lines (update the sample)"
    edited = source.splitlines()
    edited[lines[0]] = edited[lines[0]].replace(fragment, replacement, 1)
    namespace = dict(func.__globals__)
    flags = __future__.annotations.compiler_flag if func.__globals__.get("annotations") else 0
    exec(compile("\n".join(edited) + "\n", inspect.getsourcefile(func), "exec", flags=flags, dont_inherit=True),
         namespace)
    return namespace[func.__name__].__code__


def _call(request, test_module: str, test_name: str, explicit: dict) -> None:
    test = getattr(importlib.import_module(test_module), test_name)
    kwargs = {p: explicit[p] if p in explicit else request.getfixturevalue(p)
              for p in inspect.signature(test).parameters}
    if "rng" in kwargs:  # a fresh generator per call: the mutant sees the same draws as the clean run
        kwargs["rng"] = np.random.default_rng(20261212)
    test(**kwargs)


@pytest.mark.parametrize("module,function,fragment,replacement,killers", SAMPLE,
                         ids=[f"{m.rsplit('.', 1)[1]}.{f}" for m, f, *_ in SAMPLE])
def test_sampled_mutant_is_killed(request, module, function, fragment, replacement, killers):
    func = importlib.import_module(module)
    for name in function.split("."):  # a function or a class's method
        func = getattr(func, name)
    mutated = _mutated_code(func, fragment, replacement)
    original = func.__code__
    for killer in killers:
        _call(request, *killer)  # the clean code passes (so a failure below is the mutant's doing)
        func.__code__ = mutated
        try:
            with pytest.raises(AssertionError):
                _call(request, *killer)
        finally:
            func.__code__ = original
