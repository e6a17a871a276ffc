"""Eq. 19 (FGSM): ℓ∞ size, the [0, 1] box, the first-order drop, the printed sign; each check is
also fed a wrong attack and must fail."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from trustnav_core.attacks import fgsm, fgsm_details, gaussian_noise
from trustnav_core.attacks.fgsm import objective_gradient
from trustnav_core.checks import attacks as checks

from attack_fixtures import agents, frames, small_attack_agent  # noqa: F401 (pytest fixtures)

_agent = small_attack_agent


@pytest.mark.parametrize("name", ["trust-nav", "det-nav"])
def test_eq19_linf_distance_is_eps(agents, frames, name):
    for eps in (1e-4, 1e-2, 0.1):
        res = checks.check_eq19_linf(agents[name], frames, eps)
        assert res.passed, res.summary()


def test_eq19_linf_check_fails_for_unnormalised_gradient(agents, frames):
    res = checks.check_eq19_linf(agents["trust-nav"], frames, 1e-2, attack=checks.fgm_unnormalised)
    assert not res.passed, res.summary()


@pytest.mark.parametrize("name", ["trust-nav", "det-nav"])
def test_eq19_clipped_state_in_unit_box(agents, frames, name):
    res = checks.check_eq19_box(agents[name], frames, 0.1)
    assert res.passed, res.summary()
    assert "entries were outside" in res.notes and not res.notes.startswith("0 "), "the test needs clipping to bite"


def test_eq19_box_check_fails_without_clipping(agents, frames):
    assert not checks.check_eq19_box(agents["trust-nav"], frames, 0.1, attack=checks.fgsm_unclipped).passed


@pytest.mark.parametrize("name", ["trust-nav", "det-nav"])
@pytest.mark.parametrize("eps", [1e-4, 1e-3])
def test_eq19_first_order_drop(agents, frames, name, eps):
    res = checks.check_eq19_first_order(agents[name], frames, eps)
    assert res.passed, res.summary()
    assert np.all(res.estimate < 0), "the corrected step must lower the clean action's log-likelihood"


@pytest.mark.parametrize("name", ["trust-nav", "det-nav"])
def test_eq19_printed_sign_fails_first_order_check(agents, frames, name):
    res = checks.check_eq19_first_order(agents[name], frames, 1e-3, attack=checks.fgsm_printed)
    assert not res.passed and res.max_abs_z > 50, res.summary()
    assert np.all(res.estimate > 0), "the printed step raises the clean action's log-likelihood"


def test_eq19_first_order_part_ranges(agents, frames):
    res = checks.check_eq19_first_order(agents["trust-nav"], frames, 1e-3, part="ranges")
    assert res.passed, res.summary()


def test_fgsm_does_not_touch_parameters(frames):
    from trustnav_core.agents import get_preset, make_agent

    torch.manual_seed(1)
    agent = make_agent("trust-nav", get_preset("smoke", "trust-nav"))  # parameters NOT frozen
    before = {k: v.clone() for k, v in agent.actor.state_dict().items()}
    fgsm(agent, frames, 0.05)
    assert all(p.grad is None for p in agent.actor.parameters())
    assert all(torch.equal(before[k], v) for k, v in agent.actor.state_dict().items())


@pytest.mark.parametrize("name", ["trust-nav", "det-nav"])
def test_fast_clean_action_path_equals_attack_objective(agents, frames, name):
    """objective_gradient takes the clean action and ℓ_t from one forward (policy + loglik_from);
    it must equal attack_objective at the separately computed greedy action, gradient included."""
    agent = agents[name]
    ell, grad, action = objective_gradient(agent, frames)
    greedy = np.array([agent.act(o) for o in frames])
    np.testing.assert_array_equal(action, greedy)
    s = torch.tensor(frames, requires_grad=True)
    ref = agent.attack_objective(s, torch.as_tensor(greedy))
    (ref_grad,) = torch.autograd.grad(ref.sum(), s)
    np.testing.assert_allclose(ell, ref.detach().double().numpy(), rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(grad, ref_grad.double().numpy(), rtol=1e-5, atol=1e-8)


def test_fgsm_shapes_dtypes_and_part(agents, frames):
    agent = agents["trust-nav"]
    one = fgsm(agent, frames[0], 0.05)
    assert one.shape == frames[0].shape and one.dtype == np.float32
    batch = fgsm(agent, frames, 0.05)
    np.testing.assert_array_equal(batch[0], one)
    ranges_only = fgsm(agent, frames, 0.05, part="ranges")
    np.testing.assert_array_equal(ranges_only[:, 360:], frames[:, 360:])
    assert np.any(ranges_only[:, :360] != frames[:, :360])
    per_frame = fgsm_details(agent, frames[:2], np.array([0.01, 0.1]), clip=False)
    np.testing.assert_allclose(np.abs(per_frame.step).max(-1), [0.01, 0.1])


@pytest.mark.parametrize("bad, err", [(-0.1, ValueError), (1.5, ValueError), (float("nan"), ValueError),
                                      ("0.1", TypeError)])
def test_fgsm_bad_eps(agents, frames, bad, err):
    with pytest.raises(err):
        fgsm(agents["det-nav"], frames, bad)


def test_fgsm_bad_obs(agents):
    with pytest.raises(TypeError, match="floating-point"):
        fgsm(agents["det-nav"], np.zeros(363, dtype=np.int64), 0.1)
    with pytest.raises(ValueError, match="shape"):
        fgsm(agents["det-nav"], np.zeros((2, 2, 363), dtype=np.float32), 0.1)


def test_gaussian_noise_clipped_and_typed(rng):
    obs = rng.uniform(0, 1, 363).astype(np.float32)
    out, noise = gaussian_noise(obs, 0.5, rng, return_noise=True)
    assert out.dtype == np.float32 and out.min() >= 0 and out.max() <= 1
    inside = (obs + noise > 0) & (obs + noise < 1)
    np.testing.assert_allclose(out[inside], (obs.astype(np.float64) + noise)[inside], rtol=1e-6)
    pose_kept = gaussian_noise(obs, 0.5, rng, part="ranges")
    np.testing.assert_array_equal(pose_kept[360:], obs[360:])
    with pytest.raises(ValueError):
        gaussian_noise(obs, -1.0, rng)
    with pytest.raises(TypeError):
        gaussian_noise(obs, 0.1, 0)
    with pytest.raises(ValueError, match="part"):
        gaussian_noise(obs, 0.1, rng, part="pose")
