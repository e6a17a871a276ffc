"""The gymnasium contract of trustnav/TurtleBot-v0 (book chapter 5, "The world"; issue 3)."""

from __future__ import annotations

import subprocess
import sys
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import trustnav_core  # noqa: F401  (registers the ids)
from trustnav_core._registration import ENV_IDS
from trustnav_core.world.env import TurtleBotEnv
from trustnav_core.world.lidar import RANGE_MAX
from trustnav_core.world.robot import RADIUS

IDS = sorted(ENV_IDS)


def test_registered_ids_and_cheap_import():
    assert {"trustnav/TurtleBot-v0", "trustnav/TurtleBotCircuit-v0", "trustnav/TurtleBotMaze-v0",
            "trustnav/TurtleBotRoom-v0"} <= set(IDS)
    for env_id in IDS:
        assert gymnasium.spec(env_id).max_episode_steps == 1500
    code = "import sys, trustnav_core; print('pymunk' in sys.modules, 'filterpy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"], "import trustnav_core must not import the world"


@pytest.mark.parametrize("env_id", IDS)
def test_check_env_passes_without_warnings(env_id):
    env = gymnasium.make(env_id, render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
    env.close()


def test_check_env_depth_observation_and_spaces():
    env = gymnasium.make("trustnav/TurtleBot-v0", observation="depth", depth_width=32)
    assert env.observation_space.shape == (35,)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
    default = gymnasium.make("trustnav/TurtleBot-v0")
    assert default.action_space == gymnasium.spaces.Discrete(3)
    assert default.observation_space.shape == (363,)
    assert default.observation_space.dtype == np.float32
    assert np.all(default.observation_space.low == 0) and np.all(default.observation_space.high == 1)


@pytest.mark.parametrize("vector_cls", [gymnasium.vector.SyncVectorEnv, gymnasium.vector.AsyncVectorEnv])
def test_vector_envs_step_and_match_single_envs(vector_cls):
    vec = vector_cls([lambda: gymnasium.make("trustnav/TurtleBot-v0") for _ in range(2)])
    obs, info = vec.reset(seed=[3, 4])
    singles = [gymnasium.make("trustnav/TurtleBot-v0") for _ in range(2)]
    single_obs = [e.reset(seed=s)[0] for e, s in zip(singles, [3, 4])]
    np.testing.assert_array_equal(obs, np.stack(single_obs))
    for t in range(5):
        actions = np.array([t % 3, (t + 1) % 3])
        obs, rew, term, trunc, info = vec.step(actions)
        for i, e in enumerate(singles):
            o, r, *_ = e.step(int(actions[i]))
            np.testing.assert_array_equal(obs[i], o)
            assert rew[i] == r
    assert obs.shape == (2, 363) and info["pose_cov"].shape == (2, 3, 3) and info["visible"].ndim == 2
    vec.close()


def _rollout(env, seed, n=40):
    obs, info = env.reset(seed=seed)
    out = [obs.copy()]
    poses = [info["pose"]]
    for t in range(n):
        obs, r, term, trunc, info = env.step((t // 7) % 3)
        out.append(obs.copy())
        poses.append(info["pose"])
        if term:
            break
    return np.array(out), np.array(poses)


@pytest.mark.parametrize("env_id", ["trustnav/TurtleBot-v0", "trustnav/TurtleBotRoom-v0"])
def test_same_seed_same_trajectory_different_seed_differs(env_id):
    env = gymnasium.make(env_id)
    obs_a, pose_a = _rollout(env, 11)
    obs_b, pose_b = _rollout(gymnasium.make(env_id), 11)
    np.testing.assert_array_equal(obs_a, obs_b)
    np.testing.assert_array_equal(pose_a, pose_b)
    obs_c, _ = _rollout(env, 12)
    assert obs_c.shape != obs_a.shape or not np.array_equal(obs_a, obs_c)


def test_room_obstacles_come_from_the_seed():
    env = TurtleBotEnv(map="room")
    seg = [env.reset(seed=s)[1]["map"]["segments"] for s in (1, 1, 2)]
    np.testing.assert_array_equal(seg[0], seg[1])
    assert not np.array_equal(seg[0], seg[2])
    assert seg[0].shape == seg[2].shape  # fixed landmark/segment counts keep vector infos stackable


def test_collision_gives_minus_100_terminates_and_never_penetrates():
    env = gymnasium.make("trustnav/TurtleBot-v0")
    # Circuit corridor along y = 0 between walls at y = ±0.5: face the outer wall (y = -0.5).
    obs, info = env.reset(seed=0, options={"pose": [2.0, 0.0, -np.pi / 2]})
    for t in range(100):
        obs, r, term, trunc, info = env.step(0)
        clearance = env.unwrapped.scene.clearance(info["pose"][:2])
        assert clearance > RADIUS - 2e-3, "the robot pushed into the wall"
        if term:
            break
    assert term and not trunc
    assert r == -100.0 and info["collision"] is True
    assert t == pytest.approx((0.5 - RADIUS - 0.02) / 0.04, abs=2)  # 0.04 m per forward step


def test_truncation_at_1500_steps():
    env = gymnasium.make("trustnav/TurtleBot-v0")
    env.reset(seed=0, options={"pose": [3.0, 0.0, 0.0]})
    for t in range(1500):
        _, _, term, trunc, _ = env.step(1)  # spinning on a 5 cm circle never collides
        assert not term
        if trunc:
            break
    assert trunc and t == 1499


def test_step_before_reset_raises_a_clear_error():
    env = TurtleBotEnv()
    with pytest.raises(RuntimeError, match=r"before reset\(\)"):
        env.step(0)
    with pytest.raises(RuntimeError, match="reset"):  # checked before the action is
        env.step(7)
    env.reset(seed=0)
    env.step(0)
    wrapped = gymnasium.make("trustnav/TurtleBot-v0")
    with pytest.raises(gymnasium.error.ResetNeeded):  # gymnasium's order wrapper says it first
        wrapped.step(0)


# Fingerprints of fixed-seed, fixed-action episodes recorded at commit 5dc3c58, before the step was
# rewritten for speed (book chapter 5, "Throughput"). The sensing, physics and noise order
# did not change and reproduce bit for bit (tolerance 1e-12 only for another CPU's libm); the EKF now
# multiplies in another order (column-restricted update, scalar Jacobian assembly, Cholesky instead
# of an inverse), which moves its outputs by ~1e-15 relative: those keys get 1e-9.
FINGERPRINTS = {
    "circuit": ({"map": "circuit", "zeta": 1e-5}, {
        "steps": 101, "ranges": 10855.981629852206, "pose_obs": 157.56030245125294, "rewards": -12.939213906383387,
        "reward_sq": 10099.80655969687, "pose": [1.9675841687881495, 3.892619233149102, 0.9463316420405761],
        "estimate": [1.968147051349713, 3.888926320982458, 0.9462403629442431],
        "cov_diag": [1.0716455940592158e-05, 1.3748042254352216e-05, 2.1589834889582395e-05],
        "f_d": 1.301019900307503e-05, "nis": 1151.375260607393, "landmarks": 25.979388220616237, "n_landmarks": 6}),
    "room_full": ({"map": "room", "fd_cov": "full", "zeta": 3e-6}, {
        "steps": 200, "ranges": 43880.76064866781, "pose_obs": 299.6109939329326, "rewards": 105.15868735911735,
        "reward_sq": 105.08613590098378, "pose": [4.40433650431055, 1.668044872754244, 2.236670483107755],
        "estimate": [4.398652887789047, 1.6633820755063653, 2.2356337341506567],
        "cov_diag": [1.6420830333219772e-05, 8.791154605845483e-06, 1.4240110928440178e-05],
        "f_d": 4.164785425636642e-06, "nis": 4730.343104351753, "landmarks": 78.56456649496732, "n_landmarks": 14}),
    "maze": ({"map": "maze", "zeta": 1e-5}, {
        "steps": 78, "ranges": 10308.336696196347, "pose_obs": 125.73532526195049, "rewards": -31.02522695239439,
        "reward_sq": 10080.809436513366, "pose": [4.880914874043091, 0.6649459354824094, 0.6963316420405761],
        "estimate": [4.8789972349984385, 0.662488330522109, 0.6947249654932603],
        "cov_diag": [9.66854334083517e-06, 1.4358074924384873e-05, 2.0069172365967457e-05],
        "f_d": 1.326778939119586e-05, "nis": 1136.7216574846275, "landmarks": 38.76131249052218, "n_landmarks": 7}),
}
SENSING_KEYS = ("ranges", "pose_obs", "pose")  # the true world, the LiDAR and the float32 pose observation


def _fingerprint(kwargs, seed=3, n_steps=200):
    env = TurtleBotEnv(**kwargs)
    obs, info = env.reset(seed=seed)
    n = env.n_ranges
    obs_all, rewards, nis = [obs], [], []
    for t in range(n_steps):
        obs, r, term, trunc, info = env.step(0 if t % 4 == 0 else 1 + (t // 30) % 2)
        obs_all.append(obs), rewards.append(r), nis.append(info["nis"])
        if term:
            break
    o = np.array(obs_all, dtype=np.float64)
    return {
        "steps": t + 1, "ranges": o[:, :n].sum(), "pose_obs": o[:, n:].sum(), "rewards": np.sum(rewards),
        "reward_sq": np.sum(np.square(rewards)), "pose": info["pose"], "estimate": info["pose_estimate"],
        "cov_diag": np.diag(info["pose_cov"]), "f_d": info["f_d"], "nis": np.sum(nis),
        "landmarks": info["landmark_estimates"].sum(), "n_landmarks": info["n_landmarks"],
    }


@pytest.mark.parametrize("case", sorted(FINGERPRINTS))
def test_episodes_reproduce_the_recorded_fingerprints(case):
    kwargs, expected = FINGERPRINTS[case]
    got = _fingerprint(kwargs)
    assert got["steps"] == expected["steps"] and got["n_landmarks"] == expected["n_landmarks"]
    for key in SENSING_KEYS:
        np.testing.assert_allclose(got[key], expected[key], rtol=1e-12, atol=0, err_msg=key)
    for key in ("rewards", "reward_sq", "estimate", "cov_diag", "f_d", "nis", "landmarks"):
        np.testing.assert_allclose(got[key], expected[key], rtol=1e-9, atol=0, err_msg=key)


@pytest.mark.parametrize(
    "action, error",
    [(3, ValueError), (-1, ValueError), (1.0, TypeError), ("0", TypeError), (True, TypeError),
     (np.array([0, 1]), TypeError), (np.array(0.5), TypeError), (None, TypeError)],
)
def test_invalid_actions_raise_clear_errors(action, error):
    env = TurtleBotEnv()
    env.reset(seed=0)
    with pytest.raises(error, match="action"):
        env.step(action)


def test_numpy_integer_actions_are_accepted():
    env = TurtleBotEnv()
    env.reset(seed=0)
    for a in (np.int64(1), np.array(2), np.int8(0)):
        env.step(a)


def test_bad_constructor_arguments():
    for kwargs, pattern in [({"map": "moon"}, "unknown map"), ({"observation": "x"}, "observation"),
                            ({"fd_cov": "trace"}, "fd_cov"), ({"render_mode": "human"}, "render_mode"),
                            ({"n_beams": 0}, "n_beams")]:
        with pytest.raises(ValueError, match=pattern):
            TurtleBotEnv(**kwargs)
    env = TurtleBotEnv()
    with pytest.raises(ValueError, match="inside or touching"):
        env.reset(seed=0, options={"pose": [2.0, -0.45, 0.0]})


def test_observation_layout_and_info():
    env = TurtleBotEnv(lidar_sigma=0.0)
    obs, info = env.reset(seed=5)
    obs, r, term, trunc, info = env.step(0)
    u = env
    true = u.lidar.true_ranges(u.scene, u.physics.pose)
    np.testing.assert_allclose(obs[:360], np.minimum(true, RANGE_MAX) / RANGE_MAX, rtol=1e-6)
    xmin, ymin, xmax, ymax = u.map.bounds
    x, y, th = info["pose_estimate"]
    np.testing.assert_allclose(obs[360:], [(x - xmin) / (xmax - xmin), (y - ymin) / (ymax - ymin), (th + np.pi) / (2 * np.pi)], atol=1e-6)
    assert obs.dtype == np.float32 and obs.min() >= 0 and obs.max() <= 1
    for key in ("collision", "pose", "pose_estimate", "pose_cov", "f_d", "n_landmarks", "nis", "nis_dof",
                "visible", "mapped", "landmark_estimates"):
        assert key in info
    assert info["pose_cov"].shape == (3, 3)
    assert info["mapped"].sum() == info["n_landmarks"]
    assert 0 < info["f_d"] < 1e-3
    narrow = TurtleBotEnv(n_beams=90)
    assert narrow.reset(seed=0)[0].shape == (93,)


def test_render_rgb_array_frames():
    env = gymnasium.make("trustnav/TurtleBotRoom-v0", render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(10):
        env.step(0)
    frame = env.render()
    assert frame.shape == (480, 480, 3) and frame.dtype == np.uint8
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 5  # walls, rays, robot, estimates
