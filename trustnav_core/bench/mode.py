"""Benchmark ``mode``: what the reproducibility mode costs, on and off side by side.

``python -m trustnav_core.bench mode [--rounds R] [--steps N]``

The mode's variables are read when torch and numpy load, so each measurement runs in a fresh
process: every round starts one worker with the mode on and one with it off
(``TRUSTNAV_REPRODUCIBLE=0``), in alternating order, and each worker times, on one torch thread:

- ``update``: ms of learning per env step of Table 1's training loop (the paper preset: one update
  on 16 replayed transitions after every step), Trust-Nav and Det-Nav;
- ``teaching``: ms per env step of the teaching preset's lockstep loop (16 slots), whole loop;
- ``forward``: the Trust-Nav policy's moment forward and the deterministic forward, batch 1 and 32;
- ``env``: one env step with the 360-beam LiDAR and the EKF, driven by the wall avoider.

Printed per quantity: on / off (the mode's cost as a time ratio; > 1 is slower) as min / median / max
over rounds. Target: ≤ 1.2 everywhere (:mod:`trustnav_core.reproducible`).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

TARGET = "<= 1.2"  # the mode may cost at most 20 % anywhere


def _median_ms(fn, calls: int) -> float:
    fn()  # warm-up (caches, oneDNN primitives)
    times = []
    for _ in range(calls):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def _worker(steps: int) -> dict:
    import gymnasium
    import torch

    import trustnav_core
    from trustnav_core.bench.train import _rate
    from trustnav_core.moments import build_policy
    from trustnav_core.world.policies import WallAvoider

    torch.set_num_threads(1)
    out = {"mode_on": trustnav_core.reproducible.status()["on"]}
    for agent in ("trust-nav", "det-nav"):
        out[f"update {agent}"] = _rate(agent, "paper", {}, steps)[1]["learn"]
        rate, _ = _rate(agent, "teaching", {}, 4 * steps)
        out[f"teaching {agent}"] = 1e3 / rate
    torch.manual_seed(0)
    net = build_policy()
    for b in (1, 32):
        ranges, pose = torch.rand(b, 1, 360), torch.rand(b, 3)
        with torch.no_grad():
            out[f"moment forward B={b}"] = _median_ms(lambda: net.moment_forward(ranges, pose), 200)
            out[f"det forward B={b}"] = _median_ms(lambda: net.mean_forward(ranges, pose), 200)
    env, avoid = gymnasium.make("trustnav/TurtleBot-v0"), WallAvoider(360)
    obs, _ = env.reset(seed=0)

    def step():
        nonlocal obs
        obs, _, term, trunc, _ = env.step(avoid(obs))
        if term or trunc:
            obs, _ = env.reset()

    out["env step"] = _median_ms(step, 3000)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3, help="rounds of one on and one off worker each")
    parser.add_argument("--steps", type=int, default=256, help="env steps of each Table 1 training measurement")
    parser.add_argument("--json", metavar="FILE", help="also write the ratios and medians here")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.rounds < 1 or args.steps < 32:
        parser.error("--rounds must be >= 1 and --steps >= 32")
    if args.worker:
        json.dump(_worker(args.steps), sys.stdout)
        return 0
    from trustnav_core.bench import report
    from trustnav_core.experiments.manifest import platform_fingerprint

    ratios: dict[str, list[float]] = {}
    ms: dict[str, dict[str, list[float]]] = {"on": {}, "off": {}}
    for r in range(args.rounds):
        got = {}
        for mode in (("on", "off") if r % 2 == 0 else ("off", "on")):
            env = {**os.environ, "TRUSTNAV_REPRODUCIBLE": "1" if mode == "on" else "0", "OMP_NUM_THREADS": "1"}
            res = subprocess.run([sys.executable, "-m", "trustnav_core.bench.mode", "--worker", "--steps", str(args.steps)],
                                 env=env, check=True, capture_output=True, text=True)
            got[mode] = json.loads(res.stdout)
            if got[mode].pop("mode_on") != (mode == "on"):
                raise RuntimeError(f"the worker meant to run with the mode {mode} did not (a variable set by the user?)")
        for k in got["on"]:
            ratios.setdefault(k, []).append(got["on"][k] / got["off"][k])
            for mode in ms:
                ms[mode].setdefault(k, []).append(got[mode][k])
    p = platform_fingerprint()
    print(f"reproducibility mode on / off, {args.rounds} rounds, {p['cpu']} (flags {p['cpu_flags_sha256']})")
    print(f"{'quantity':<26} {'on ms':>9} {'off ms':>9}   on/off min / median / max")
    for k, v in ratios.items():
        med = statistics.median
        print(f"{k:<26} {med(ms['on'][k]):9.3f} {med(ms['off'][k]):9.3f}   {min(v):.3f} / {med(v):.3f} / {max(v):.3f}")
        report("mode", f"on / off time, {k}", v, TARGET)
    if args.json:
        import pathlib

        pathlib.Path(args.json).write_text(json.dumps(
            {"platform": p, "rounds": args.rounds, "steps": args.steps, "target": TARGET, "ratios": ratios,
             "ms_on": ms["on"], "ms_off": ms["off"]}, indent=1, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
