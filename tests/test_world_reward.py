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

ZETA = 1e-5  # of the order of this robot's pose f_D, so that the bonus tanh(ζ/f_D) varies along an episode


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


def _episode(env, steps=60, seed=0, options=None, straight=False):
    """One logged episode: rewards, actions, collision flags, pose covariances, true poses, obstacles."""
    obs, info = env.reset(seed=seed, options=options)
    obstacles = (info["map"]["segments"], info["map"]["poles"])
    policy = WallAvoider()
    rows = []
    for t in range(steps):
        a = 0 if straight else policy(obs) if t % 9 else 2
        obs, r, term, trunc, info = env.step(a)
        rows.append((r, a, info["collision"], info["pose_cov"], info["pose"]))
        if term:
            break
    r, a, c, cov, pose = map(np.array, zip(*rows))
    return r, a, c, cov, pose, obstacles


def _text_version(collision, action, f_d, zeta):  # "turning receives a smaller positive reward"
    return -100.0 if collision else (1.0 if action == 0 else 0.1) + math.tanh(zeta / f_d)


def _uncertainty_bonus(collision, action, f_d, zeta):  # the bonus read as rewarding uncertainty
    return -100.0 if collision else (1.0 if action == 0 else -0.1) + math.tanh(f_d / zeta)


def test_eq10_env_rewards_match_the_equation_recomputed_from_the_log():
    env = TurtleBotEnv(zeta=ZETA)
    r, a, c, cov, pose, obstacles = _episode(env)
    assert {0, 2} <= set(a.tolist())
    assert 0.01 < np.std(np.tanh(ZETA / np.array([d_optimality(p) for p in cov]))) < 1  # an informative bonus
    check = eq10_check(r, a, c, cov, zeta=ZETA)
    assert check.passed and check.max_abs_z < 1.0, check.summary()
    with_poses = eq10_check(r, a, c, cov, zeta=ZETA, poses=pose, obstacles=obstacles)
    assert with_poses.passed and with_poses.z.size == 2 * len(r), with_poses.summary()


def test_eq10_check_recomputes_collisions_from_the_true_poses():
    env = TurtleBotEnv(zeta=ZETA)
    # Circuit corridor along y = 0, facing the outer wall: the episode ends in a collision.
    r, a, c, cov, pose, obstacles = _episode(env, steps=40, options={"pose": [2.0, 0.0, -np.pi / 2]}, straight=True)
    assert c[-1] and r[-1] == -100.0 and not c[:-1].any()
    assert eq10_check(r, a, c, cov, zeta=ZETA, poses=pose, obstacles=obstacles).passed
    lying = c.copy()
    lying[-1] = False  # a log that hides the collision (and keeps the −100) is caught from the poses
    assert not eq10_check(r, a, lying, cov, zeta=ZETA, poses=pose, obstacles=obstacles).passed
    with pytest.raises(ValueError, match="obstacles"):
        eq10_check(r, a, c, cov, zeta=ZETA, poses=pose)


def test_eq10_check_fails_for_wrong_readings_of_the_formula():
    env = TurtleBotEnv(zeta=ZETA)
    r, a, c, cov, pose, obstacles = _episode(env)
    for wrong in (_text_version, _uncertainty_bonus):
        check = eq10_check(r, a, c, cov, zeta=ZETA, reward_fn=wrong)
        assert not check.passed and check.max_abs_z > 1e9, check.summary()


def test_eq10_check_catches_a_bug_in_the_envs_reward(monkeypatch):
    """The check shares no code with the env's reward: plant the text's +0.1 in the env and it fails."""
    import trustnav_core.world.env as env_module

    monkeypatch.setattr(env_module, "reward", lambda c, a, f, zeta: _text_version(c, a, f, zeta))
    r, a, c, cov, pose, obstacles = _episode(TurtleBotEnv(zeta=ZETA))
    assert not eq10_check(r, a, c, cov, zeta=ZETA).passed


def test_eq10_check_with_the_full_state_covariance():
    env = TurtleBotEnv(zeta=3e-6, fd_cov="full", map="room")
    env.reset(seed=2)
    rewards, actions, flags, covs = [], [], [], []
    for t in range(30):
        _, rew, term, _, info = env.step(t % 3)
        rewards.append(rew), actions.append(t % 3), flags.append(info["collision"]), covs.append(env.slam.P.copy())
        if term:
            break
    assert len({p.shape for p in covs}) > 1  # the map grew during the episode
    assert eq10_check(rewards, actions, flags, covs, zeta=3e-6).passed
    pose_only = [p[:3, :3] for p in covs]
    assert not eq10_check(rewards, actions, flags, pose_only, zeta=3e-6).passed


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


def test_eq10_zero_zeta_switches_the_bonus_off_even_for_a_singular_covariance():
    assert exploration_bonus(0.0, zeta=0.0) == 0.0  # the limit tanh(ζ/f_D) → 1 needs ζ > 0
    assert reward(False, 0, 0.0, zeta=0.0) == 1.0 and reward(False, 2, 0.0, zeta=0.0) == pytest.approx(-0.1)
    assert reward(False, 0, 0.0, zeta=1e-9) == 2.0
    with pytest.raises(ValueError, match="zeta"):
        exploration_bonus(1.0, zeta=-1.0)


# ------------------------------------------------------------------ the information-gain bonus (chapter 7c)
def _belief_cov(P: np.ndarray, n_landmarks: int, n_mapped: int, prior_var: np.ndarray) -> np.ndarray:
    """Σ̃: the EKF covariance, then the prior blocks of the landmarks not mapped yet (fixed size 3 + 2L)."""
    d = 3 + 2 * n_landmarks
    out = np.zeros((d, d))
    out[: P.shape[0], : P.shape[0]] = P
    for i in range(n_mapped, n_landmarks):
        out[3 + 2 * i, 3 + 2 * i], out[4 + 2 * i, 4 + 2 * i] = prior_var
    return out


def _gaussian_entropy(cov: np.ndarray) -> float:
    from scipy.stats import multivariate_normal

    return float(multivariate_normal(mean=np.zeros(len(cov)), cov=cov).entropy())


def test_information_gain_is_the_entropy_drop_of_the_belief():
    """IG_t of the env equals H(Σ̃_{t−1}) − H(Σ̃_t) computed by scipy on the fixed-dimension belief, on
    steps that map landmarks and on steps that do not; the negated formula and one that forgets the
    prior of new landmarks both fail by far more than round-off."""
    env = TurtleBotEnv(map="room", fd_cov="full", bonus="info_gain", zeta=0.5)
    obs, info = env.reset(seed=4)
    L = len(info["map"]["landmarks"])
    xmin, ymin, xmax, ymax = info["map"]["bounds"]
    prior_var = np.array([(xmax - xmin) ** 2 / 12, (ymax - ymin) ** 2 / 12])
    policy = WallAvoider()
    prev = _belief_cov(env.slam.P, L, env.slam.n_landmarks, prior_var)
    prev_n = env.slam.n_landmarks
    joins = errors = wrong_sign = no_prior = 0
    for t in range(120):
        a = policy(obs)
        obs, r, term, trunc, info = env.step(a)
        now = _belief_cov(env.slam.P, L, env.slam.n_landmarks, prior_var)
        expected = _gaussian_entropy(prev) - _gaussian_entropy(now)
        k = env.slam.n_landmarks - prev_n
        joins += k > 0
        scale = max(1.0, abs(expected))
        errors = max(errors, abs(info["info_gain"] - expected) / scale)
        wrong_sign = max(wrong_sign, abs(-info["info_gain"] - expected) / scale)
        if k:  # forgetting the prior of the new landmarks: ½ (log det before − log det after) alone
            logdet = lambda m: np.linalg.slogdet(m)[1]  # noqa: E731
            P_before = prev[: 3 + 2 * prev_n, : 3 + 2 * prev_n]
            no_prior = max(no_prior, abs(0.5 * (logdet(P_before) - logdet(env.slam.P)) - expected))  # [nats]
        if not info["collision"]:
            assert r == pytest.approx((1.0 if a == 0 else -0.1) + 0.5 * info["info_gain"], abs=1e-12)
            assert info["bonus"] == pytest.approx(0.5 * info["info_gain"], abs=1e-12)
        prev, prev_n = now, env.slam.n_landmarks
        if term:
            break
    assert joins >= 2, "the episode must map landmarks to test the prior term"
    assert errors < 1e-9, errors
    # the prior term is ½ log(3 m² · 3 m²) ≈ 1.1 nats per new landmark
    assert wrong_sign > 1e-3 and no_prior > 1.0, (wrong_sign, no_prior)


def test_information_gain_pays_for_mapping_and_telescopes():
    from trustnav_core.world.reward import information_gain, reward_information_gain

    # one landmark mapped with a 3 cm σ against a 1 m² prior per axis: log(1 / 0.03²) ≈ 7.0 nats
    assert information_gain(-20.0, -20.0 + 2 * math.log(0.03**2), 1, 0.0) == pytest.approx(-2 * math.log(0.03))
    assert information_gain(-20.0, -19.9, 0, 0.0) < 0  # uncertainty grew: a negative gain
    assert reward_information_gain(True, 0, 50.0, 1.0) == -100.0
    assert reward_information_gain(False, 1, 2.0, 0.5) == pytest.approx(-0.1 + 1.0)
    with pytest.raises(ValueError, match="new_landmarks"):
        information_gain(0.0, 0.0, -1, 0.0)
    with pytest.raises(ValueError, match="finite"):
        information_gain(-math.inf, 0.0, 0, 0.0)
    # over an episode the bonus telescopes to ζ (H_0 − H_T)
    env = TurtleBotEnv(map="room", fd_cov="full", bonus="info_gain", zeta=1.0)
    obs, info = env.reset(seed=1)
    L = len(info["map"]["landmarks"])
    prior_var = np.array([36 / 12, 36 / 12])
    h0 = _gaussian_entropy(_belief_cov(env.slam.P, L, env.slam.n_landmarks, prior_var))
    e0 = env.belief_entropy()
    total, policy = 0.0, WallAvoider()
    for _ in range(80):
        obs, r, term, _, info = env.step(policy(obs))
        total += info["bonus"]
        if term:
            break
    hT = _gaussian_entropy(_belief_cov(env.slam.P, L, env.slam.n_landmarks, prior_var))
    assert total == pytest.approx(h0 - hT, rel=1e-9)
    assert e0 - env.belief_entropy() == pytest.approx(h0 - hT, rel=1e-9)  # the env's own H, up to its constant
    with pytest.raises(ValueError, match="bonus"):
        TurtleBotEnv(bonus="entropy")


def test_information_gain_refusals_name_the_argument_and_zero_zeta_is_allowed():
    """Each non-finite log-determinant is refused by its own name (a message that names the wrong
    argument misleads), and ζ = 0 is a valid weight that switches the bonus off (not an error)."""
    from trustnav_core.world.reward import information_gain, reward_information_gain

    for bad, name in (((math.nan, 0.0, 0.0), "logdet_before"), ((0.0, math.inf, 0.0), "logdet_after"),
                      ((0.0, 0.0, -math.inf), "prior_logdet")):
        with pytest.raises(ValueError, match=rf"^{name} must be finite"):
            information_gain(bad[0], bad[1], 0, bad[2])
    assert reward_information_gain(False, 0, 5.0, 0.0) == 1.0
    assert reward_information_gain(False, 2, 5.0, 0.0) == pytest.approx(-0.1)
    with pytest.raises(ValueError, match="zeta"):
        reward_information_gain(False, 0, 5.0, -1e-9)
