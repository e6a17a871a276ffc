"""Eq. 10, the reward: its cases, the bonus, and the env's rewards against it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from trustnav_core.checks.slam import eq10_check
from trustnav_core.slam import d_optimality
from trustnav_core.world.env import TurtleBotEnv
from trustnav_core.world.policies import WallAvoider
from trustnav_core.world.reward import exploration_bonus, reward


def test_eq10_cases():
    f = 2e-3
    assert reward(True, 0, f) == -100.0 and reward(True, 2, f, zeta=5.0) == -100.0
    assert reward(False, 0, f) == pytest.approx(1.0 + math.tanh(0.01 / f))
    for turn in (1, 2):
        assert reward(False, turn, f, zeta=0.003) == pytest.approx(-0.1 + math.tanh(0.003 / f))
    assert reward(False, 0, f, zeta=0.0) == 1.0 and reward(False, 1, f, zeta=0.0) == pytest.approx(-0.1)


def test_eq10_bonus_limits_and_refusals():
    assert exploration_bonus(0.0) == 1.0  # singular covariance: tanh(inf)
    assert exploration_bonus(1e-12) == pytest.approx(1.0)
    assert exploration_bonus(1e6) == pytest.approx(1e-8, rel=1e-6)
    assert exploration_bonus(0.01, 0.01) == pytest.approx(math.tanh(1.0))
    with pytest.raises(ValueError, match="f_D"):
        exploration_bonus(-1.0)
    with pytest.raises(ValueError, match="action"):
        reward(False, 3, 1.0)


def _episode(env, steps=60, seed=0):
    obs, info = env.reset(seed=seed)
    policy = WallAvoider()
    rows = []
    for t in range(steps):
        a = policy(obs) if t % 9 else 2
        obs, r, term, trunc, info = env.step(a)
        rows.append((r, a, info["collision"], info["f_d"]))
        if term:
            break
    r, a, c, f = map(np.array, zip(*rows))
    return r, a, c, f


def test_eq10_env_rewards_match_the_equation():
    env = TurtleBotEnv(zeta=1e-4)
    r, a, c, f = _episode(env)
    assert {0, 2} <= set(a.tolist())
    assert eq10_check(r, a, c, f, zeta=1e-4).passed


def test_eq10_check_fails_for_the_texts_positive_turning_reward():
    env = TurtleBotEnv(zeta=1e-4)
    r, a, c, f = _episode(env)

    def text_version(collision, action, f_d, zeta):  # "turning receives a smaller positive reward"
        return -100.0 if collision else (1.0 if action == 0 else 0.1) + exploration_bonus(f_d, zeta)

    assert not eq10_check(r, a, c, f, zeta=1e-4, reward_fn=text_version).passed


def test_eq10_collision_reward_in_the_env():
    env = TurtleBotEnv()
    env.reset(seed=0, options={"pose": [2.0, 0.0, -np.pi / 2]})
    for _ in range(20):
        _, r, term, _, info = env.step(0)
        if term:
            break
    assert term and r == -100.0 and info["collision"]


def test_fd_cov_pose_versus_full_state():
    pose_env, full_env = TurtleBotEnv(fd_cov="pose"), TurtleBotEnv(fd_cov="full")
    _, info_p = pose_env.reset(seed=3)
    _, info_f = full_env.reset(seed=3)
    assert info_p["f_d"] == pytest.approx(d_optimality(pose_env.slam.P[:3, :3]))
    assert info_f["f_d"] == pytest.approx(d_optimality(full_env.slam.P))
    assert full_env.slam.P.shape[0] == 3 + 2 * info_f["n_landmarks"] > 3
    assert info_f["f_d"] > info_p["f_d"]  # new landmarks are less certain than the known start pose
