"""Benchmark ``env``: env steps per second with 360 beams and the EKF, against the bare cast.

``python -m trustnav_core.bench env [--steps N] [--repeats R] [--maps circuit maze room] [--no-vector]``

For each map, side by side in one process, ``R`` times (min / median / max printed):

- **step**: ``env.step`` through ``gymnasium.make`` (TimeLimit and order wrappers included) with
  the EKF running, resets included. The wall avoider with 10 % random actions drives each repeat
  once in closed loop; the timed pass replays its actions from the same seed (the same episodes,
  checked pose by pose), so that neither the policy nor the recorder runs inside the clock;
- **cast**: the bare 360-beam numpy cast (``Scene.cast``) at the poses those steps visited — the
  floor a step cannot go below — timed right after the steps, so both see the same machine load;
- **step / cast**: how many casts one step costs, per repeat (target ≤ 3 on the circuit);
- **breakdown** of a step (medians): the cast, the EKF (``EKFSLAM.step`` replayed on the inputs
  the env gave it, augmentations included), the physics (``Physics.step`` replayed on the same
  actions from the same start poses) and the rest (sensing, noise, observation, info, reward,
  wrappers) = step − cast − EKF − physics;
- once: the same cast with pymunk segment queries, and (unless ``--no-vector``) the total steps/s of
  two envs in a ``SyncVectorEnv`` and an ``AsyncVectorEnv`` (2 worker processes);
- the EKF update: one stacked column-restricted update of k landmarks against filterpy's generic update.

Times are CPU seconds of this process (``time.process_time``), except the vector envs' (wall
clock: their workers are other processes). Targets (book chapter 5), both on the circuit:
≥ 3,000 steps/s on one core; a step ≤ 3 casts. The maze's cast is cheaper (11 segments against the
circuit's 24), so the same step costs more of its casts there; it and the room are printed for
comparison.
"""

from __future__ import annotations

import argparse
import copy
import time

import numpy as np

# CPU time of this process, not wall time: the target is "on one core", and on a shared machine
# other processes' load then stretches the measurement far less (it still costs caches and clocks).
_clock = time.process_time
DEFAULT_STEPS = 2000
DEFAULT_REPEATS = 5
TARGET_STEP_OVER_CAST = "<= 3"  # issue 13: a step costs at most three of its own 360-beam casts
TARGET_STEPS_PER_S = ">= 3000"  # on one core, circuit map, EKF running
ENV_IDS = {"circuit": "trustnav/TurtleBotCircuit-v0", "maze": "trustnav/TurtleBotMaze-v0", "room": "trustnav/TurtleBotRoom-v0"}


def _policy(n_beams: int, seed: int):
    from trustnav_core.world.policies import WallAvoider

    avoid = WallAvoider(n_beams)
    rng = np.random.default_rng(seed)

    def act(obs):
        return int(rng.integers(3)) if rng.random() < 0.1 else avoid(obs)

    return act


class _Recorder:
    """What a replay of the EKF and the physics needs: per episode the filter after ``reset``, the
    start pose, and per step the action and the arguments of ``EKFSLAM.step``."""

    def __init__(self, env) -> None:
        self.u = env.unwrapped
        self.episodes: list[dict] = []

    def on_reset(self) -> None:
        u = self.u
        ep = {"slam": copy.deepcopy(u.slam), "pose": u.physics.pose.copy(), "actions": [], "ekf": []}
        self.episodes.append(ep)
        original = u.slam.step

        def step(delta, M, ids, z, **kwargs):
            ep["ekf"].append((np.array(delta), M, np.array(ids), np.array(z)))
            original(delta, M, ids, z, **kwargs)

        u.slam.step = step  # an instance attribute shadows the method, for this episode's filter only

    def on_action(self, a: int) -> None:
        self.episodes[-1]["actions"].append(a)


def _drive(env, act, n_steps: int, recorder: _Recorder | None = None, seed: int | None = None):
    """``n_steps`` env steps in closed loop (``act`` sees every observation), untimed; returns the
    actions taken and the true poses visited."""
    obs, _ = env.reset(seed=seed)
    if recorder:
        recorder.on_reset()
    actions, poses = [], np.empty((n_steps, 3))
    for i in range(n_steps):
        a = act(obs)
        actions.append(a)
        if recorder:
            recorder.on_action(a)
        obs, _, term, trunc, info = env.step(a)
        poses[i] = info["pose"]
        if term or trunc:
            obs, _ = env.reset()
            if recorder:
                recorder.on_reset()
    return actions, poses


def _time_steps(env, actions: list[int], seed: int | None) -> tuple[float, np.ndarray]:
    """Seconds per ``env.step`` replaying ``actions`` from ``reset(seed=seed)`` — the same episode
    as the closed-loop drive that chose them (the env is a function of its seed and actions), with
    neither the policy nor the recorder inside the clock. Returns it and the true poses visited."""
    poses = np.empty((len(actions), 3))
    env.reset(seed=seed)
    step, reset = env.step, env.reset
    t0 = _clock()
    for i, a in enumerate(actions):
        _, _, term, trunc, info = step(a)
        poses[i] = info["pose"]
        if term or trunc:
            reset()
    return (_clock() - t0) / len(actions), poses


def _time_cast(env, poses: np.ndarray) -> float:
    """Seconds per bare 360-beam cast at ``poses``."""
    u = env.unwrapped
    scene, lidar = u.scene, u.lidar
    cast, directions, rmax = scene.cast, lidar.directions, lidar.range_max
    t0 = _clock()
    for p in poses:
        cast(p[:2], directions(p[2]), rmax)
    return (_clock() - t0) / len(poses)


def _time_pymunk_cast(env, poses: np.ndarray) -> float:
    from trustnav_core.world.geometry import cast_pymunk

    u = env.unwrapped
    t0 = _clock()
    for p in poses:
        cast_pymunk(u.physics.space, p[:2], u.lidar.directions(p[2]), u.lidar.range_max, u.physics.ray_filter)
    return (_clock() - t0) / len(poses)


def _replay(env, recorder: _Recorder) -> tuple[float, float]:
    """Seconds per step of the EKF and of the physics, replayed on the recorded episodes."""
    from trustnav_core.world.robot import ACTIONS, Physics

    u = env.unwrapped
    n = sum(len(ep["ekf"]) for ep in recorder.episodes)
    filters = [copy.deepcopy(ep["slam"]) for ep in recorder.episodes]
    t0 = _clock()
    for f, ep in zip(filters, recorder.episodes):
        step = type(f).step
        for args in ep["ekf"]:
            step(f, *args)
    ekf = (_clock() - t0) / n
    bodies = [Physics(u.map.segments, u.map.poles, ep["pose"]) for ep in recorder.episodes]
    t0 = _clock()
    for ph, ep in zip(bodies, recorder.episodes):
        for a in ep["actions"][: len(ep["ekf"])]:
            v, w = ACTIONS[a]
            ph.step(v, w)
    return ekf, (_clock() - t0) / n


def _time_vector(env_id: str, n_steps: int, asynchronous: bool, n_envs: int = 2) -> float:
    import gymnasium
    from gymnasium.vector import AsyncVectorEnv, SyncVectorEnv

    import trustnav_core  # noqa: F401  (registers the ids in the workers' parent)
    from trustnav_core.world.policies import WallAvoider

    cls = AsyncVectorEnv if asynchronous else SyncVectorEnv
    vec = cls([lambda: gymnasium.make(env_id) for _ in range(n_envs)])
    rng = np.random.default_rng(0)
    obs, _ = vec.reset(seed=list(range(n_envs)))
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
    """Seconds per stacked update of k landmarks: the filter's sparse update, and filterpy's
    generic ``ExtendedKalmanFilter.update`` (``sparse_update=False``) on the same state."""
    from trustnav_core.slam.ekf import EKFSLAM
    from trustnav_core.slam.models import observe

    rng = np.random.default_rng(0)
    lm = rng.uniform(-3, 3, size=(n_landmarks, 2))
    R = np.diag([0.02**2, 0.01**2])
    ids = np.arange(k)
    z = observe(np.zeros(3), lm[:k])
    out = []
    for sparse in (True, False):
        base = EKFSLAM(np.zeros(3), np.eye(3) * 1e-4, R, sparse_update=sparse)
        base.add_landmarks(np.arange(n_landmarks), observe(np.zeros(3), lm))
        f = copy.deepcopy(base)
        best = np.inf
        for _ in range(3):
            t0 = _clock()
            for _ in range(repeat):
                f.x, f.P = base.x.copy(), base.P.copy()
                f.update_landmarks(ids, z)
            best = min(best, (_clock() - t0) / repeat)
        out.append(best)
    return out[0], out[1]


def _stats(values) -> str:
    v = np.asarray(values)
    return f"{v.min():.2f} / {np.median(v):.2f} / {v.max():.2f}"


def bench_map(name: str, n_steps: int, repeats: int) -> dict:
    """Step, cast and breakdown of one map, ``repeats`` times side by side."""
    import gymnasium

    env = gymnasium.make(ENV_IDS[name])
    act = _policy(360, 0)
    _time_steps(env, _drive(env, act, 200, seed=0)[0], seed=0)  # warm-up
    per_step, cast, ekf, phys = [], [], [], []
    for r in range(repeats):
        recorder = _Recorder(env)
        actions, poses = _drive(env, act, n_steps, recorder, seed=r)
        s, replayed = _time_steps(env, actions, seed=r)
        if not np.array_equal(replayed, poses):
            raise RuntimeError(f"{name}: replaying the actions of seed {r} did not retrace its episode")
        c = _time_cast(env, poses)
        e, p = _replay(env, recorder)
        per_step.append(s), cast.append(c), ekf.append(e), phys.append(p)
    pm = _time_pymunk_cast(env, poses[:20])
    env.close()
    s, c, e, p = (np.asarray(v) for v in (per_step, cast, ekf, phys))
    return {"step": s, "cast": c, "ekf": e, "physics": p, "rest": s - c - e - p, "ratio": s / c, "pymunk": pm}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m trustnav_core.bench env", description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=DEFAULT_STEPS, help="env steps per repeat")
    parser.add_argument("--repeats", type=int, default=DEFAULT_REPEATS, help="repeats (min/median/max over them)")
    parser.add_argument("--maps", nargs="+", default=["circuit", "maze", "room"], choices=list(ENV_IDS))
    parser.add_argument("--no-vector", action="store_true", help="skip the 2-env vector measurements")
    args = parser.parse_args(argv)
    import trustnav_core  # noqa: F401
    from trustnav_core.bench import report

    print(f"env steps with 360 beams and the EKF: {args.repeats} repeats of {args.steps} steps per map "
          "(wall avoider, 10% random actions); min / median / max over repeats")
    print(f"{'map':<8} {'steps/s':>22} {'step/cast':>20} | breakdown, median us: "
          f"{'step':>5} {'cast':>5} {'EKF':>5} {'phys':>5} {'rest':>5} | {'pymunk cast us':>14}", end="")
    print("" if args.no_vector else f" {'2 envs sync/s':>14} {'2 envs async/s':>15}")
    for name in args.maps:
        m = bench_map(name, args.steps, args.repeats)
        circuit = name == "circuit"
        report("env", f"{name}: step / 360-beam cast", m["ratio"], TARGET_STEP_OVER_CAST if circuit else None)
        report("env", f"{name}: steps/s (EKF on)", 1 / m["step"], TARGET_STEPS_PER_S if circuit else None)
        med = {k: float(np.median(m[k])) * 1e6 for k in ("step", "cast", "ekf", "physics", "rest")}
        line = (
            f"{name:<8} {_stats(1 / m['step']):>22} {_stats(m['ratio']):>20} | {'':>21}"
            f"{med['step']:>5.0f} {med['cast']:>5.0f} {med['ekf']:>5.0f} {med['physics']:>5.0f} {med['rest']:>5.0f}"
            f" | {m['pymunk'] * 1e6:>14.0f}"
        )
        if not args.no_vector:
            line += f" {_time_vector(ENV_IDS[name], args.steps, False):>14.0f} {_time_vector(ENV_IDS[name], args.steps, True):>15.0f}"
        print(line, flush=True)
    sparse, generic = _time_updates()
    report("env", "EKF update: filterpy's / ours (best of 3)", [generic / sparse])
    print(
        f"EKF update, 6 landmarks in a 43-dim state: column-restricted Cholesky form {sparse * 1e6:.0f} us, "
        f"filterpy's generic update {generic * 1e6:.0f} us ({generic / sparse:.1f}x)"
    )
    print(f"targets (circuit): {TARGET_STEPS_PER_S} steps/s on one core, step/cast {TARGET_STEP_OVER_CAST}")
    return 0
