"""Is the env bit-identical to a reference checkout? Fingerprints full trajectories in both trees.

``python tools/env_identity.py REFERENCE_TREE [--steps N]``

Runs the same episodes twice, each tree in its own subprocess (``PYTHONPATH=<tree>``): for every
configuration below, ``reset(seed=…)`` then ``N`` steps of a fixed action sequence (a stretch of
uniformly random actions, which collides often and so resets often, then the wall avoider with 10 %
random actions, which drives long enough to be truncated at 1500 steps), resetting whenever an
episode ends. Every step's observation, reward, terminated, truncated and info (and every reset's
observation and info) is serialised exactly — array dtype, shape and bytes, floats as
``float.hex``, the Python type of every value — and hashed. Prints, per configuration, equal or the
first step that differs; exits 1 on any difference. A speed-up of the env must leave every hash
unchanged: committed agents and results were trained on these exact trajectories.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys

# name -> (env id, make kwargs, reset options)
CONFIGS = {
    "circuit": ("trustnav/TurtleBotCircuit-v0", {}, None),
    "maze": ("trustnav/TurtleBotMaze-v0", {}, None),
    "room": ("trustnav/TurtleBotRoom-v0", {}, None),
    "circuit-info_gain-full": ("trustnav/TurtleBotCircuit-v0", {"bonus": "info_gain", "fd_cov": "full"}, None),
    "maze-info_gain": ("trustnav/TurtleBotMaze-v0", {"bonus": "info_gain"}, None),
    "room-fd_full-train_split": ("trustnav/TurtleBotRoom-v0", {"fd_cov": "full"}, {"start_split": "train"}),
    "maze-depth": ("trustnav/TurtleBotMaze-v0", {"observation": "depth"}, None),
    "circuit-misspecified": ("trustnav/TurtleBotCircuit-v0", {"filter_noise_scale": (2.0, 0.5), "odometry_scale": 1.5}, None),
}


def _feed(h, value) -> None:
    """Exact, typed serialisation of an observation / info value into the hash ``h``."""
    import numpy as np

    h.update(type(value).__name__.encode())
    if isinstance(value, np.ndarray):
        h.update(f"{value.dtype.str}{value.shape}".encode())
        h.update(np.ascontiguousarray(value).tobytes())
    elif isinstance(value, dict):
        for k in sorted(value):
            h.update(repr(k).encode())
            _feed(h, value[k])
    elif isinstance(value, (float, np.floating)):
        h.update(float(value).hex().encode())
    elif isinstance(value, (bool, int, str, np.bool_, np.integer)):
        h.update(repr(value).encode())
    elif isinstance(value, (tuple, list)):
        for v in value:
            _feed(h, v)
    else:
        raise TypeError(f"cannot fingerprint {type(value)}")


def _worker(n_steps: int) -> dict:
    import gymnasium
    import numpy as np

    import trustnav_core  # noqa: F401  (registers the env ids)
    from trustnav_core.world.policies import WallAvoider

    out = {"tree": os.path.dirname(os.path.dirname(trustnav_core.__file__))}
    for name, (env_id, kwargs, options) in CONFIGS.items():
        env = gymnasium.make(env_id, **kwargs)
        rng = np.random.default_rng(7)
        avoid = WallAvoider(360) if kwargs.get("observation", "lidar") == "lidar" else None
        n_random = n_steps // 4
        digests = []
        obs, info = env.reset(seed=1234, options=options)
        h = hashlib.sha256(b"reset")
        _feed(h, obs), _feed(h, info)
        digests.append(h.hexdigest())
        for i in range(n_steps):
            if i < n_random or avoid is None or rng.random() < 0.1:
                a = int(rng.integers(3))
            else:
                a = avoid(obs)
            if i % 7 == 3:
                a = np.int64(a)  # the non-int action path too
            obs, r, term, trunc, info = env.step(a)
            h = hashlib.sha256(b"step")
            for v in (obs, r, term, trunc, info):
                _feed(h, v)
            if term or trunc:
                obs, info = env.reset(options=options)
                h.update(b"reset")
                _feed(h, obs), _feed(h, info)
            digests.append(h.hexdigest())
        env.close()
        out[name] = digests
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("reference", nargs="?", help="the checkout to compare this tree with")
    parser.add_argument("--steps", type=int, default=4000, help="steps per configuration")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        json.dump(_worker(args.steps), sys.stdout)
        return 0
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    runs = []
    for tree in (os.path.abspath(args.reference), here):
        env = dict(os.environ, PYTHONPATH=tree, OMP_NUM_THREADS="1")
        cmd = [sys.executable, os.path.abspath(__file__), "--worker", "--steps", str(args.steps)]
        runs.append(json.loads(subprocess.run(cmd, env=env, cwd=tree, check=True, capture_output=True, text=True).stdout))
    ref, new = runs
    print(f"reference {ref['tree']}  vs  this tree {new['tree']}, {args.steps} steps per configuration")
    bad = 0
    for name in CONFIGS:
        a, b = ref[name], new[name]
        first = next((i for i, (x, y) in enumerate(zip(a, b)) if x != y), None)
        total = hashlib.sha256("".join(a).encode()).hexdigest()[:16]
        if first is None and len(a) == len(b):
            print(f"  {name:<26} equal   ({len(a)} records, trajectory hash {total})")
        else:
            bad += 1
            print(f"  {name:<26} DIFFERS from record {first} (0 = the first reset)")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
