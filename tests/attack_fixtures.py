"""Shared fixtures of the attack tests (Eq. 19 FGSM, chapter 8; PGD/EOT audit, chapter 10b)."""

from __future__ import annotations

import numpy as np
import pytest
import torch


def small_attack_agent(name: str):
    """A decisive random policy (head gain 1) with non-negligible weight variance: a non-trivial ℓ_t."""
    from trustnav_core.agents import get_preset, make_agent

    torch.manual_seed(0)
    cfg = get_preset("smoke", name).replace(policy_head_gain=1.0, init_var=1e-3)
    return make_agent(name, cfg).parameters_frozen()


@pytest.fixture(scope="module")
def agents():
    return {name: small_attack_agent(name) for name in ("trust-nav", "det-nav")}


@pytest.fixture(scope="module")
def frames():
    """Real observations: 6 frames of a short episode on the default map."""
    import gymnasium

    import trustnav_core  # noqa: F401

    env = gymnasium.make("trustnav/TurtleBot-v0")
    obs, _ = env.reset(seed=1)
    out = [obs]
    for t in range(25):
        obs, _, term, _, _ = env.step(0 if t % 3 else 1)
        out.append(obs)
        if term:
            break
    env.close()
    return np.stack(out[::4])
