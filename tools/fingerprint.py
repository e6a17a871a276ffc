"""Does this CPU compute what the reference CPU computed, bit for bit? A platform fingerprint.

``python tools/fingerprint.py [--compare REF] [--json FILE] [--only PART ...] [--record [--cpu-label TEXT]] [--knobs off|on]``

Runs a few seconds of every numerical path a result of the book goes through, and hashes what comes
out exactly (tensors as dtype, shape and bytes; floats as ``float.hex``):

- ``moments``: the §4.1 Trust-Nav policy's moment forward (mean and full 3×3 covariance of the
  action) and its deterministic forward, at batch 1 and 32, on fixed random states;
- ``train-*``: a short training run of every update path — on-policy lockstep rollouts with
  shuffled minibatches, validation and the tie-break (the teaching preset, shortened), and the
  replay update of Table 1 (the paper preset, shortened) — for Trust-Nav, Det-Nav and the control
  arm: every metric row, every validation row, the weights and both optimisers' states;
- ``eval-*``: greedy evaluation of the shortened teaching runs under one Gaussian level and one
  FGSM level: every episode's metrics, tr Σ_a included;
- ``env``: :mod:`tools.env_identity`'s trajectories of eight env configurations (pymunk, LiDAR,
  EKF-SLAM, D-optimality).

With ``--compare REF`` it prints, per part, ``equal`` or ``DIFFERS`` and exits 1 on any difference;
``--record`` compares with the committed reference and adds this CPU's row to the committed table
of CPUs (``--cpu-label`` names a CPU that ``/proc/cpuinfo`` does not, e.g. one emulated by
``qemu-x86_64 -cpu Haswell-v4``). ``--knobs off|on`` is the experiment that chose the mode's
variables: the fingerprint once per candidate knob, each in a fresh process, against a baseline
with the mode off (native dispatch) or on. The reference and the table live in
``results/fingerprint/``; the test ``tests/test_fingerprint.py`` runs it. The reproducibility mode (:mod:`trustnav_core.reproducible`)
must be on for results to be comparable across CPUs; the JSON records whether it was.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import pathlib
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import trustnav_core  # noqa: E402  (first: the reproducibility mode is set before torch and numpy load)

REFERENCE = ROOT / "results" / "fingerprint" / "reference.json"
CPU_TABLE = ROOT / "results" / "fingerprint" / "cpus.csv"
CPU_COLUMNS = ("date", "cpu", "cpu_flags_sha256", "how", "aten", "mkl", "mode", "commit", "parts", "result", "differs",
               "suspect")
PARTS = ("moments", "train-onpolicy", "train-replay", "eval", "env")
AGENTS = ("trust-nav", "det-nav", "det-nav-gauss")  # the paper's two agents and the control arm
SEED = 3
# a few hundred steps of the teaching preset: lockstep slots, GAE, running advantage norm, minibatches,
# categorical action rule, validation with select_on="driving" (its 750-step episodes: 30 m) and the tie-break
ONPOLICY = dict(total_steps=192, max_steps=48, num_envs=4, rollout_steps=16, minibatch_size=32, eval_every=96,
                eval_episodes=2, eval_max_steps=750, tiebreak_episodes=1)
# Table 1's replay update (one 16-transition batch per step), on two short episodes
REPLAY = dict(episodes=2, max_steps=40, learning_starts=16, replay_capacity=1_000)
EVAL = (("gaussian", 0.1), ("fgsm", 0.05))  # (perturbation, level) of the greedy evaluations
EVAL_EPISODES, EVAL_STEPS = 4, 120
ENV_STEPS = 600  # per env configuration
SKIP_KEYS = {"wall_s", "tensorboard"}  # wall times are not results


def feed(h, value) -> None:
    """Exact, typed serialisation of ``value`` (tensors, arrays, numbers, containers) into hash ``h``."""
    import numpy as np
    import torch

    if isinstance(value, torch.Tensor):
        value = value.detach().cpu()
        h.update(f"T{value.dtype}{tuple(value.shape)}".encode())
        h.update(value.contiguous().reshape(-1).view(torch.uint8).numpy().tobytes() if value.numel() else b"")
    elif isinstance(value, np.ndarray):
        h.update(f"A{value.dtype.str}{value.shape}".encode())
        h.update(np.ascontiguousarray(value).tobytes())
    elif isinstance(value, dict):
        for k in sorted(value, key=str):
            if k in SKIP_KEYS:
                continue
            h.update(repr(k).encode())
            feed(h, value[k])
    elif isinstance(value, (float, np.floating)):
        h.update(b"f" + float(value).hex().encode())
    elif isinstance(value, (bool, int, str, np.bool_, np.integer)) or value is None:
        h.update(repr(value).encode())
    elif isinstance(value, (tuple, list)):
        h.update(f"L{len(value)}".encode())
        for v in value:
            feed(h, v)
    else:
        raise TypeError(f"cannot fingerprint {type(value)}")


def digest(value) -> str:
    h = hashlib.sha256()
    feed(h, value)
    return h.hexdigest()[:16]


def _moments() -> dict:
    import torch

    from trustnav_core.moments import build_policy

    torch.manual_seed(SEED)
    net = build_policy()
    out = {}
    for batch in (1, 32):
        ranges, pose = torch.rand(batch, 1, 360), torch.rand(batch, 3)
        with torch.no_grad():
            g = net.moment_forward(ranges, pose)
            det = net.mean_forward(ranges, pose)
        out[f"batch{batch}"] = digest([g.mean, g.cov, det])
    return out


def _train(kind: str, tmp: pathlib.Path) -> dict:
    from trustnav_core.agents import train
    from trustnav_core.agents.checkpoint import load_checkpoint

    preset, overrides = ("teaching", ONPOLICY) if kind == "onpolicy" else ("paper", REPLAY)
    out = {}
    for agent in AGENTS:
        run = tmp / f"{kind}-{agent}"
        train(agent, preset, SEED, run, overrides=overrides, progress=False)
        ckpt = load_checkpoint(run / "checkpoint.pt")
        parts = {k: ckpt[k] for k in ("metrics", "validations", "actor", "critic", "actor_optimizer", "critic_optimizer",
                                      "env_steps", "updates") if k in ckpt}
        if (run / "best.pt").is_file():
            best = load_checkpoint(run / "best.pt")
            parts["best"] = {k: best[k] for k in ("actor", "critic")}
        out[agent] = digest(parts)
    return out


def _states(n: int):
    """``n`` observations ``[n, 363]`` of the circuit from a wall-avoiding drive (fixed seed)."""
    import gymnasium
    import numpy as np

    from trustnav_core.world.policies import WallAvoider

    env, avoid, out = gymnasium.make("trustnav/TurtleBot-v0"), WallAvoider(360), []
    obs, _ = env.reset(seed=SEED)
    while len(out) < n:
        for _ in range(7):  # every 7th step: states along the loop, not only near the start
            obs, _, term, trunc, _ = env.step(avoid(obs))
            if term or trunc:
                obs, _ = env.reset()
        out.append(obs)
    return np.stack(out)


def _eval(tmp: pathlib.Path) -> dict:
    """The perturbed frames and the action moments on them for a batch of states, then greedy episodes."""
    import numpy as np

    from trustnav_core.agents import load_agent, train
    from trustnav_core.attacks.transforms import Perturbation, make_transform
    from trustnav_core.experiments.evaluate import evaluate_agent

    states, out = _states(32), {}
    for agent in AGENTS[:2]:
        run = tmp / f"onpolicy-{agent}"
        if not run.is_dir():
            train(agent, "teaching", SEED, run, overrides=ONPOLICY, progress=False)
        policy = load_agent(run)
        for kind, level in EVAL:
            rngs = [np.random.default_rng([SEED, i]) for i in range(len(states))]
            frames = Perturbation(kind, level).apply(policy, states, rngs)
            g = policy.action_distribution(frames.seen)
            rows = evaluate_agent(policy, episodes=EVAL_EPISODES, seed=SEED, max_steps=EVAL_STEPS,
                                  obs_transform=make_transform(kind, level))
            out[f"{agent} {kind} {level:g}"] = digest([frames.seen, frames.snr_db, frames.snr_db_nominal,
                                                       frames.clean_action, g.mean, g.cov, rows])
    return out


def _env() -> dict:
    sys.path.insert(0, str(ROOT / "tools"))
    import env_identity

    traces = env_identity._worker(ENV_STEPS)
    return {name: hashlib.sha256("".join(traces[name]).encode()).hexdigest()[:16] for name in env_identity.CONFIGS}


def fingerprint(parts=PARTS) -> dict:
    """``{part: {item: digest}}`` for the requested parts, with the platform and the mode."""
    import torch

    from trustnav_core import reproducible
    from trustnav_core.manifest import platform_fingerprint

    torch.set_num_threads(int(os.environ.get("FINGERPRINT_THREADS", "1")))
    if os.environ.get("FINGERPRINT_MKLDNN") == "0":
        torch.backends.mkldnn.enabled = False
    result, timings = {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = pathlib.Path(tmp)
        for part in parts:
            t0 = time.perf_counter()
            if part == "moments":
                result[part] = _moments()
            elif part.startswith("train-"):
                result[part] = _train(part.split("-", 1)[1], tmp)
            elif part == "eval":
                result[part] = _eval(tmp)
            elif part == "env":
                result[part] = _env()
            else:
                raise ValueError(f"unknown part {part!r}; choose from {PARTS}")
            timings[part] = round(time.perf_counter() - t0, 1)
    return {"digests": result, "wall_s": timings, "platform": platform_fingerprint(),
            "reproducible": reproducible.status()}


def compare(now: dict, reference: dict) -> list[str]:
    """The ``part/item`` names whose digests differ (or are missing) between ``now`` and ``reference``."""
    bad = []
    for part, items in now["digests"].items():
        ref = reference["digests"].get(part, {})
        bad += [f"{part}/{k}" for k, v in items.items() if ref.get(k) != v]
    return bad


# The candidate knobs of issue "one seed, one result on every CPU": each imitates, on one machine, a CPU
# that dispatches differently (an AVX2-only one, another vendor's BLAS path, a thread count). name -> env.
KNOBS: dict[str, dict[str, str]] = {
    "ATen avx2": {"ATEN_CPU_CAPABILITY": "avx2"},
    "ATen default": {"ATEN_CPU_CAPABILITY": "default"},
    "oneDNN max AVX2": {"ONEDNN_MAX_CPU_ISA": "AVX2"},
    "oneDNN off": {"FINGERPRINT_MKLDNN": "0"},
    "MKL instructions AVX2": {"MKL_ENABLE_INSTRUCTIONS": "AVX2"},
    "MKL_CBWR AVX2": {"MKL_CBWR": "AVX2"},
    "MKL_CBWR AVX2,STRICT": {"MKL_CBWR": "AVX2,STRICT"},
    "MKL_CBWR COMPATIBLE": {"MKL_CBWR": "COMPATIBLE"},
    "numpy without AVX-512": {"NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL"},
    "numpy without AVX2": {"NPY_DISABLE_CPU_FEATURES": "X86_V3 X86_V4 AVX512_ICL"},
    "OpenBLAS SkylakeX": {"OPENBLAS_CORETYPE": "SkylakeX"},
    "OpenBLAS Zen": {"OPENBLAS_CORETYPE": "Zen"},
    "numba haswell": {"NUMBA_CPU_NAME": "haswell"},
    "numba generic": {"NUMBA_CPU_NAME": "generic"},
    "torch 2 threads": {"FINGERPRINT_THREADS": "2"},
}


def knob_table(base_env: dict[str, str], parts=PARTS, knobs=KNOBS) -> list[tuple[str, list[str], float]]:
    """Run the fingerprint once as ``base_env`` says and once per knob on top of it, each in a fresh
    process (the variables are read when the libraries load); ``(knob, parts that differ, wall s)``."""
    import subprocess

    from trustnav_core import reproducible

    def run(extra):
        # without the variables this process's own import of the package set: the baseline is the machine's
        env = {**reproducible.environment_without(), **base_env, **extra}
        out = subprocess.run([sys.executable, __file__, "--json", "-", "--only", *parts], env=env, check=True,
                             capture_output=True, text=True, cwd=ROOT)
        return json.loads(out.stdout)

    t0 = time.perf_counter()
    base = run({})
    rows = [("(baseline)", [], time.perf_counter() - t0)]
    for name, extra in knobs.items():
        t0 = time.perf_counter()
        rows.append((name, compare(run(extra), base), time.perf_counter() - t0))
        print(f"  {name:<24} {', '.join(rows[-1][1]) or 'no change'}", file=sys.stderr, flush=True)
    return rows


def record(now: dict, bad: list[str], cpu_label: str | None, how: str) -> None:
    """Append this CPU's row to :data:`CPU_TABLE` (the CPUs the reference was tried on)."""
    import csv
    import datetime

    from trustnav_core.manifest import git_commit

    p, mode = now["platform"], now["reproducible"]
    row = {"date": datetime.date.today().isoformat(), "cpu": cpu_label or p["cpu"], "cpu_flags_sha256": p["cpu_flags_sha256"],
           "how": how, "aten": mode["aten_capability"], "mkl": mode["mkl_branch"], "mode": "on" if mode["on"] else "off",
           "commit": (git_commit()["commit"] or "")[:10], "parts": " ".join(now["digests"]),
           "result": "differs" if bad else "equal",
           "differs": " ".join(bad), "suspect": ""}
    new = not CPU_TABLE.exists()
    with CPU_TABLE.open("a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=CPU_COLUMNS)
        if new:
            w.writeheader()
        w.writerow(row)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--compare", metavar="REF", help="a reference JSON written by --json")
    parser.add_argument("--json", metavar="FILE", help="write the fingerprint here ('-' for stdout)")
    parser.add_argument("--only", nargs="+", choices=PARTS, default=list(PARTS), help="the parts to run")
    parser.add_argument("--record", action="store_true", help=f"compare with {REFERENCE.relative_to(ROOT)} and add "
                        f"this CPU's row to {CPU_TABLE.relative_to(ROOT)}")
    parser.add_argument("--cpu-label", help="with --record: the CPU's name where /proc/cpuinfo does not give it")
    parser.add_argument("--how", default="native", help="with --record: how it ran (native, or the emulator's command)")
    parser.add_argument("--knobs", choices=("off", "on"), help="run every knob of KNOBS against a baseline with the "
                        "reproducibility mode off (native dispatch) or on, and print which parts each changes")
    args = parser.parse_args(argv)
    if args.knobs:
        rows = knob_table({"TRUSTNAV_REPRODUCIBLE": "0" if args.knobs == "off" else "1"}, args.only)
        if args.json:
            from trustnav_core.manifest import platform_fingerprint
            table = {"baseline": f"reproducibility mode {args.knobs}", "platform": platform_fingerprint(),
                     "knobs": {name: {"env": KNOBS.get(name, {}), "differs": bad, "wall_s": round(w, 1)}
                               for name, bad, w in rows}}
            pathlib.Path(args.json).write_text(json.dumps(table, indent=1, sort_keys=True) + "\n")
        return 0
    now = fingerprint(args.only)
    if args.json == "-":
        json.dump(now, sys.stdout, indent=1, sort_keys=True)
    elif args.json:
        pathlib.Path(args.json).write_text(json.dumps(now, indent=1, sort_keys=True) + "\n")
    p, mode = now["platform"], now["reproducible"]
    print(f"{p['cpu']} (flags {p['cpu_flags_sha256']}), reproducible mode {'on' if mode['on'] else 'OFF'}, "
          f"ATen {mode['aten_capability']}, {sum(now['wall_s'].values()):.0f} s", file=sys.stderr)
    if args.record:
        args.compare = str(REFERENCE)
    if not args.compare:
        return 0
    reference = json.loads(pathlib.Path(args.compare).read_text())
    bad = compare(now, reference)
    if args.record:
        record(now, bad, args.cpu_label, args.how)
    for part, items in now["digests"].items():
        for item in items:
            print(f"  {part + '/' + item:<40} {'DIFFERS' if f'{part}/{item}' in bad else 'equal'}", file=sys.stderr)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
