"""Benchmark ``mode``: what the reproducibility mode costs, on and off side by side.

``python -m trustnav_core.bench mode [--rounds R] [--steps N]``

The mode's variables are read when torch and numpy load, so the two contenders are two worker
processes, one with the mode on and one with it off (``TRUSTNAV_REPRODUCIBLE=0``), started once and
asked for one measurement at a time, alternately (the order flips every round), so that both see
the machine in the same minute. Each worker times, on one torch thread:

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
    times = []
    for _ in range(calls):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def _blocks(steps: int) -> dict:
    """Quantity -> a function that measures it once [ms]; built in the worker, after the mode loaded."""
    import gymnasium
    import torch

    from trustnav_core.bench.train import _rate
    from trustnav_core.moments import build_policy
    from trustnav_core.world.policies import WallAvoider

    torch.set_num_threads(1)
    torch.manual_seed(0)
    net = build_policy()
    blocks = {}
    for agent in ("trust-nav", "det-nav"):
        blocks[f"update {agent}"] = lambda a=agent: _rate(a, "paper", {}, steps)[1]["learn"]
        blocks[f"teaching {agent}"] = lambda a=agent: 1e3 / _rate(a, "teaching", {}, 4 * steps)[0]
    for b in (1, 32):
        ranges, pose = torch.rand(b, 1, 360), torch.rand(b, 3)

        def forward(fn, ranges=ranges, pose=pose, calls=200 if b == 1 else 40):
            with torch.no_grad():
                fn(ranges, pose)  # warm-up (oneDNN primitives, caches)
                return _median_ms(lambda: fn(ranges, pose), calls)

        blocks[f"moment forward B={b}"] = lambda f=forward: f(net.moment_forward)
        blocks[f"det forward B={b}"] = lambda f=forward: f(net.mean_forward)
    env, avoid = gymnasium.make("trustnav/TurtleBot-v0"), WallAvoider(360)
    state = {"obs": env.reset(seed=0)[0]}

    def step():
        obs, _, term, trunc, _ = env.step(avoid(state["obs"]))
        state["obs"] = env.reset()[0] if term or trunc else obs

    blocks["env step"] = lambda: _median_ms(step, 1000)
    return blocks


def _serve(steps: int) -> None:
    """Worker loop: read a quantity's name per line, answer its measurement [ms] as one JSON line."""
    import warnings

    import trustnav_core

    warnings.filterwarnings("ignore", message=".*outside the reproducibility mode")  # the off worker, by design
    blocks = _blocks(steps)
    print(json.dumps({"mode_on": trustnav_core.reproducible.status()["on"], "quantities": list(blocks)}), flush=True)
    for line in sys.stdin:
        print(json.dumps(blocks[line.strip()]()), flush=True)


class _Worker:
    """A worker process with the mode on or off, asked for one measurement at a time."""

    def __init__(self, mode: str, steps: int):
        from trustnav_core import reproducible

        # the off worker gets the machine's environment, without the variables this process's import set
        env = {**(os.environ if mode == "on" else reproducible.environment_without()),
               "TRUSTNAV_REPRODUCIBLE": "1" if mode == "on" else "0"}
        self.proc = subprocess.Popen([sys.executable, "-m", "trustnav_core.bench.mode", "--worker", "--steps", str(steps)],
                                     env=env, stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, text=True)
        hello = json.loads(self.proc.stdout.readline())
        if hello["mode_on"] != (mode == "on"):
            raise RuntimeError(f"the worker meant to run with the mode {mode} did not (a variable set by the user?)")
        self.quantities = hello["quantities"]

    def measure(self, quantity: str) -> float:
        self.proc.stdin.write(quantity + "\n")
        self.proc.stdin.flush()
        return float(json.loads(self.proc.stdout.readline()))

    def close(self) -> None:
        self.proc.stdin.close()
        self.proc.wait()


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
        _serve(args.steps)
        return 0
    from trustnav_core.bench import report
    from trustnav_core.manifest import platform_fingerprint

    workers = {mode: _Worker(mode, args.steps) for mode in ("on", "off")}
    ratios: dict[str, list[float]] = {}
    ms: dict[str, dict[str, list[float]]] = {"on": {}, "off": {}}
    try:
        for r in range(args.rounds):
            for q in workers["on"].quantities:
                got = {mode: workers[mode].measure(q) for mode in (("on", "off") if r % 2 == 0 else ("off", "on"))}
                ratios.setdefault(q, []).append(got["on"] / got["off"])
                for mode in ms:
                    ms[mode].setdefault(q, []).append(got[mode])
    finally:
        for w in workers.values():
            w.close()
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
