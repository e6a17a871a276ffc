"""Benchmark ``all``: every benchmark in turn, and one Markdown table of their ratios and targets.

``python -m trustnav_core.bench all [--quick] [--only env moments ...] [--skip sb3 ...] [--out results/bench/all.md]``

Each benchmark runs in this process with its own arguments (``--quick``: the short settings of
:data:`QUICK`, minutes instead of an hour) and hands its ratios to
:func:`trustnav_core.bench.report`. The Markdown file holds one table — benchmark, quantity,
target, min / median / max over the benchmark's rounds, met or not — followed by each benchmark's
full printed output. Every ratio is measured side by side inside one benchmark run; absolute
times from different machines or loads are not comparable (machines here are shared).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import pathlib
import sys
import time

# Short settings per benchmark (--quick); the default run uses each benchmark's own defaults.
QUICK: dict[str, list[str]] = {
    "env": ["--steps", "500", "--repeats", "5", "--no-vector"],
    "moments": ["--ref-samples", "10000", "--repeats", "7"],
    # 64 paper steps are mostly start-up and steps before the first update: they projected Det-Nav's
    # Table 1 run at 72 min where 512 steps measure 104 (a false "met"), so keep the default's 512
    "train": ["--steps", "2048", "--paper-steps", "512", "--rounds", "1"],
    "robustness": ["--episodes", "4", "--steps", "50", "--rounds", "1"],
    "rules": ["--quick", "--skip-policy"],
    "baselines": ["--rounds", "5"],
    "mode": ["--rounds", "2", "--steps", "128"],
    "sb3": ["--steps", "1000", "--episodes", "1", "--max-steps", "100"],
    "structures": ["--quick", "--skip-policy"],
}
DEFAULT_OUT = "results/bench/all.md"


class _Tee(io.TextIOBase):
    """Writes to the terminal and keeps a copy (each benchmark's output goes into the report)."""

    def __init__(self, stream) -> None:
        self.stream, self.buffer = stream, io.StringIO()

    def write(self, s: str) -> int:
        self.stream.write(s)
        return self.buffer.write(s)

    def flush(self) -> None:
        self.stream.flush()


def _met(values: list[float], target: str | None) -> str:
    """``"yes"`` when every round meets the target (``"<= x"`` or ``">= x"``), ``"no"`` otherwise."""
    if target is None:
        return "—"
    op, bound = target.split()
    ok = all(v <= float(bound) for v in values) if op == "<=" else all(v >= float(bound) for v in values)
    return "yes" if ok else "no"


def _fmt(v: float) -> str:
    return f"{v:,.0f}" if abs(v) >= 100 else f"{v:.2f}"


def markdown(reports: list[dict], outputs: dict[str, str], header: str) -> str:
    lines = [header, "", "| benchmark | quantity | target | min | median | max | met in every round |",
             "|---|---|---|---:|---:|---:|---|"]
    for r in reports:
        v = sorted(r["values"])
        med = v[len(v) // 2]
        lines.append(f"| {r['benchmark']} | {r['quantity']} | {r['target'] or '—'} | {_fmt(v[0])} | {_fmt(med)} | "
                     f"{_fmt(v[-1])} | {_met(v, r['target'])} |")
    for name, text in outputs.items():
        lines += ["", f"<details><summary><code>bench {name}</code> output</summary>", "", "```text", text.rstrip(), "```",
                  "", "</details>"]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    from trustnav_core.bench import BENCHMARKS, REPORTS

    names = [n for n in BENCHMARKS if n != "all"]
    parser = argparse.ArgumentParser(prog="python -m trustnav_core.bench all", description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="short settings per benchmark (QUICK)")
    parser.add_argument("--only", nargs="+", choices=names, default=names, help="run these benchmarks only")
    parser.add_argument("--skip", nargs="+", choices=names, default=[], help="leave these out")
    parser.add_argument("--out", default=DEFAULT_OUT, help=f"Markdown file to write (default {DEFAULT_OUT})")
    args = parser.parse_args(argv)

    import importlib
    import platform

    import torch

    REPORTS.clear()
    outputs, took = {}, {}
    for name in (n for n in args.only if n not in args.skip):
        bench_args = QUICK[name] if args.quick else []
        print(f"\n=== bench {name} {' '.join(bench_args)}", flush=True)
        tee = _Tee(sys.stdout)
        t0 = time.perf_counter()
        with contextlib.redirect_stdout(tee):
            importlib.import_module(BENCHMARKS[name][0]).main(list(bench_args))
        took[name] = time.perf_counter() - t0
        outputs[f"{name} {' '.join(bench_args)}".strip()] = tee.buffer.getvalue() + f"\n({took[name]:.0f} s)"
    header = (f"# Benchmarks: measured ratios against their targets\n\n"
              f"`python -m trustnav_core.bench all {' '.join(argv if argv is not None else sys.argv[2:])}` on {platform.machine()} "
              f"({platform.processor() or platform.system()}), Python {platform.python_version()}, torch {torch.__version__}; "
              f"{sum(took.values()) / 60:.0f} min in all. Min / median / max are over each benchmark's own rounds, "
              "measured side by side within its run; a target is met when every round meets it.")
    out = pathlib.Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(markdown(REPORTS, outputs, header))
    print(f"\nwrote {out} ({len(REPORTS)} ratios from {len(outputs)} benchmarks)")
    return 0
