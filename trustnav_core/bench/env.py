"""Benchmark ``env``: env steps per second with 360 beams and the EKF, against the bare cast.

``python -m trustnav_core.bench env [--steps N] [--maps circuit maze room] [--no-async]``

For each map, side by side in one run:

- **cast**: the bare 360-beam numpy cast (``Scene.cast``) at poses the robot visits — the floor
  a step cannot go below — and the same cast with pymunk segment queries (one per beam);
- **step**: ``env.step`` through ``gymnasium.make`` (TimeLimit and order wrappers included) with
  the EKF running, driven by the wall avoider with 10 % random actions, resets included;
- **step / cast**: how many casts one step costs (target ≤ 3);
- **2 envs sync / async**: total steps/s of ``SyncVectorEnv`` (one process) and
  ``AsyncVectorEnv`` with 2 worker processes (one per core);
- **split**: where a step's time goes — the EKF step (predict + stacked update) and the physics,
  timed on the env's final state, next to the cast.

Then the EKF update: one stacked update of k landmarks against k sequential filterpy updates.
Targets (issue 3): ≥ 2,000 steps/s on one core; a step ≤ 3 casts. Default run: well under 2 minutes.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

DEFAULT_STEPS = 3000


def _policy(n_beams: int, seed: int):
    from trustnav_core.world.policies import WallAvoider

    avoid = WallAvoider(n_beams)
    rng = np.random.default_rng(seed)

    def act(obs):
        return int(rng.integers(3)) if rng.random() < 0.1 else avoid(obs)

    return act


def _time_steps(env_id: str, n_steps: int, seed: int = 0) -> tuple[float, list[np.ndarray], object]:
    import gymnasium

    env = gymnasium.make(env_id)
    act = _policy(360, seed)
    obs, _ = env.reset(seed=seed)
    for _ in range(50):  # warm-up
        obs, _, term, trunc, _ = env.step(act(obs))
        if term or trunc:
            obs, _ = env.reset()
    poses = []
    t0 = time.perf_counter()
    for i in range(n_steps):
        obs, _, term, trunc, _ = env.step(act(obs))
        if i % 10 == 0:
            poses.append(env.unwrapped.physics.pose)
        if term or trunc:
            obs, _ = env.reset()
    elapsed = time.perf_counter() - t0
    return elapsed / n_steps, poses, env


def _time_cast(env, poses: list[np.ndarray], repeat: int = 5) -> tuple[float, float]:
    from trustnav_core.world.geometry import cast_pymunk

    u = env.unwrapped
    scene, lidar = u.scene, u.lidar
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        for p in poses:
            scene.cast(p[:2], lidar.directions(p[2]), lidar.range_max)
        best = min(best, (time.perf_counter() - t0) / len(poses))
    sub = poses[:20]
    t0 = time.perf_counter()
    for p in sub:
        cast_pymunk(u.physics.space, p[:2], lidar.directions(p[2]), lidar.range_max, u.physics.ray_filter)
    pm = (time.perf_counter() - t0) / len(sub)
    return best, pm


def _time_split(env, repeat: int = 200) -> tuple[float, float]:
    """Seconds per EKF step (predict + update + augment) and per physics step at the env's state."""
    import copy

    u = env.unwrapped
    pose = u.physics.pose
    ids, z = u.detector.read(u.scene, pose, None)
    slam = copy.deepcopy(u.slam)
    x0, P0 = slam.x.copy(), slam.P.copy()
    M = u._odom_cov[0]
    known = np.array([int(i) in slam._slot for i in ids], dtype=bool)
    ids, z = ids[known], z[known]  # re-observations only: the state does not grow while timing
    t0 = time.perf_counter()
    for _ in range(repeat):
        slam.x, slam.P = x0.copy(), P0.copy()
        slam.step(np.zeros(3), M, ids, z)
    ekf = (time.perf_counter() - t0) / repeat
    from trustnav_core.world.robot import Physics

    ph = Physics(u.map.segments, u.map.poles, pose)
    t0 = time.perf_counter()
    for _ in range(repeat):
        ph.step(0.0, 1.0)
    return ekf, (time.perf_counter() - t0) / repeat


def _time_vector(env_id: str, n_steps: int, asynchronous: bool, n_envs: int = 2) -> float:
    import gymnasium
    from gymnasium.vector import AsyncVectorEnv, SyncVectorEnv

    import trustnav_core  # noqa: F401  (registers the ids in the workers' parent)

    cls = AsyncVectorEnv if asynchronous else SyncVectorEnv
    vec = cls([lambda: gymnasium.make(env_id) for _ in range(n_envs)])
    rng = np.random.default_rng(0)
    obs, _ = vec.reset(seed=list(range(n_envs)))
    from trustnav_core.world.policies import WallAvoider

    avoid = WallAvoider(360)
    steps = n_steps // n_envs
    for _ in range(20):
        obs, *_ = vec.step(np.array([avoid(o) for o in obs]))
    t0 = time.perf_counter()
    for _ in range(steps):
        actions = np.array([int(rng.integers(3)) if rng.random() < 0.1 else avoid(o) for o in obs])
        obs, *_ = vec.step(actions)
    elapsed = time.perf_counter() - t0
    vec.close()
    return steps * n_envs / elapsed


def _time_updates(k: int = 6, n_landmarks: int = 20, repeat: int = 300) -> tuple[float, float]:
    """Seconds per stacked update of k landmarks vs k sequential single-landmark updates."""
    from trustnav_core.slam.ekf import EKFSLAM

    rng = np.random.default_rng(0)
    lm = rng.uniform(-3, 3, size=(n_landmarks, 2))
    from trustnav_core.slam.models import observe

    R = np.diag([0.02**2, 0.01**2])
    base = EKFSLAM(np.zeros(3), np.eye(3) * 1e-4, R)
    base.add_landmarks(np.arange(n_landmarks), observe(np.zeros(3), lm))
    ids = np.arange(k)
    z = observe(np.zeros(3), lm[:k])
    import copy

    f = copy.deepcopy(base)
    t0 = time.perf_counter()
    for _ in range(repeat):
        f.x, f.P = base.x.copy(), base.P.copy()
        f.update_landmarks(ids, z)
    stacked = (time.perf_counter() - t0) / repeat
    t0 = time.perf_counter()
    for _ in range(repeat):
        f.x, f.P = base.x.copy(), base.P.copy()
        for j in range(k):
            f.update_landmarks(ids[j : j + 1], z[j : j + 1])
    sequential = (time.perf_counter() - t0) / repeat
    return stacked, sequential


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m trustnav_core.bench env", description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=DEFAULT_STEPS, help="env steps per measurement")
    parser.add_argument("--maps", nargs="+", default=["circuit", "maze", "room"], choices=["circuit", "maze", "room"])
    parser.add_argument("--no-vector", action="store_true", help="skip the 2-env vector measurements")
    args = parser.parse_args(argv)
    import trustnav_core  # noqa: F401

    ids = {"circuit": "trustnav/TurtleBotCircuit-v0", "maze": "trustnav/TurtleBotMaze-v0", "room": "trustnav/TurtleBotRoom-v0"}
    print(f"env steps with 360 beams and the EKF, {args.steps} steps per map (wall avoider, 10% random actions)")
    header = (
        f"{'map':<8} {'steps/s':>8} {'us/step':>8} {'cast us':>8} {'step/cast':>9} {'pymunk cast us':>15} "
        f"{'numpy/pymunk':>13} {'EKF us':>7} {'physics us':>10}"
    )
    if not args.no_vector:
        header += f" {'2 envs sync/s':>14} {'2 envs async/s':>15}"
    print(header)
    for name in args.maps:
        per_step, poses, env = _time_steps(ids[name], args.steps)
        cast, pm = _time_cast(env, poses)
        ekf, phys = _time_split(env)
        line = (
            f"{name:<8} {1 / per_step:>8.0f} {per_step * 1e6:>8.0f} {cast * 1e6:>8.1f} {per_step / cast:>9.2f} "
            f"{pm * 1e6:>15.0f} {cast / pm:>13.3f} {ekf * 1e6:>7.0f} {phys * 1e6:>10.0f}"
        )
        if not args.no_vector:
            line += f" {_time_vector(ids[name], args.steps, False):>14.0f} {_time_vector(ids[name], args.steps, True):>15.0f}"
        print(line, flush=True)
        env.close()
    stacked, sequential = _time_updates()
    print(
        f"EKF update, 6 landmarks in a 43-dim state: stacked {stacked * 1e6:.0f} us, "
        f"6 sequential {sequential * 1e6:.0f} us ({sequential / stacked:.1f}x)"
    )
    print("targets: >= 2000 steps/s on one core, step/cast <= 3")
    return 0
