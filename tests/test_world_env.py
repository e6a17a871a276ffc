"""The gymnasium contract of trustnav/TurtleBot-v0 (GUIDE §3, issue 3)."""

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
