"""Eq. 20 (SNR) identities and the Gaussian noise's power; each check also fails for a wrong formula."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from trustnav_core.attacks import snr_db, snr_db_from_noise
from trustnav_core.checks import attacks as checks


def test_eq20_known_power(rng):
    res = checks.check_eq20_known_power(rng)
    assert res.passed, res.summary()


def test_eq20_known_power_fails_for_amplitude_ratio(rng):
    res = checks.check_eq20_known_power(rng, snr=checks.snr_amplitude_db)
    assert not res.passed, res.summary()


@pytest.fixture(scope="module")
def agent_and_frames():
    import gymnasium

    import trustnav_core  # noqa: F401
    from trustnav_core.agents import get_preset, make_agent

    torch.manual_seed(0)
    agent = make_agent("trust-nav", get_preset("smoke", "trust-nav").replace(policy_head_gain=1.0)).parameters_frozen()
    env = gymnasium.make("trustnav/TurtleBot-v0")
    obs, _ = env.reset(seed=2)
    frames = [obs] + [env.step(0)[0] for _ in range(3)]
    env.close()
    return agent, np.stack(frames)


def test_eq20_fgsm_nominal_power(agent_and_frames):
    agent, frames = agent_and_frames
    assert checks.check_eq20_fgsm_power(agent, frames, 0.01).passed


def test_eq20_fgsm_nominal_power_fails_for_amplitude_ratio(agent_and_frames):
    agent, frames = agent_and_frames
    assert not checks.check_eq20_fgsm_power(agent, frames, 0.01, snr=checks.snr_amplitude_db).passed


def test_eq20_gaussian_noise_power(rng):
    obs = rng.uniform(0, 1, 363)
    for std in (1e-3, 0.1, 0.5):
        res = checks.check_gaussian_noise_power(obs, std, rng)
        assert res.passed, res.summary()


def test_eq20_gaussian_noise_power_fails_for_variance_as_std(rng):
    res = checks.check_gaussian_noise_power(rng.uniform(0, 1, 363), 0.1, rng, noise=checks.noise_variance_as_std)
    assert not res.passed, res.summary()


def test_snr_edge_cases_and_shapes(rng):
    s = rng.uniform(0, 1, (4, 363))
    assert np.all(np.isinf(snr_db(s, s)) & (snr_db(s, s) > 0)), "no perturbation: +inf dB"
    assert snr_db(s, s + 0.1).shape == (4,)
    # the applied perturbation after clipping is smaller than the drawn one: the SNR is higher
    noise = 0.5 * rng.standard_normal(s.shape)
    assert np.all(snr_db(s, np.clip(s + noise, 0, 1)) > snr_db_from_noise(s, noise))
    with pytest.raises(ValueError, match="same shape"):
        snr_db(s, s[:2])
    with pytest.raises(ValueError):
        snr_db_from_noise(1.0, 0.5)
