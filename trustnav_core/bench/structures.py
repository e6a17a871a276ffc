"""Benchmark: covariance structures of the conv trunk — time, memory and error against layer size.

``python -m trustnav_core.bench structures [--channels 8 16 32] [--lengths 32 64 128] [--ranks 8]
[--threads 1] [--ref-samples 20000] [--skip-policy] [--quick]``

Structures (``VariationalConv1d(cov=...)``, book chapters 3 and 10): ``diag`` (variances only),
``channel`` (per-channel L×L blocks), ``lowrank:r`` (r global directions plus exact variances;
plain ``lowrank``: r = each layer's output channels, the default),
``full`` (exact). Two tables:

1. a stack of three conv layers 1 → C → C → C (kernels 5, 3, 3, stride 1, ELU, Taylor rule) on a
   smooth deterministic scan of length L, for every C × L of the grid: forward time (float32,
   median of interleaved rounds, ``--threads`` threads), memory of the output moment object, and
   the error against the exact ``full`` mode on the same weights (float64) — of a 3-output read-out
   ``H Σ Hᵀ`` (what a dense head sees), of the marginal variances, and of the whole trunk
   covariance. The reference is the full mode, so only the structure differs.
2. the 360-beam §4.1 policy (ELU) with each trunk: forward time × the diagonal trunk and the
   action-covariance error against ``--ref-samples`` weight samples (Monte Carlo: the full trunk
   does not fit at 360 beams).
"""

from __future__ import annotations

import argparse
import math
import os
import time

def _modes(ranks) -> list[str]:
    return ["diag", "channel"] + [f"lowrank:{r}" for r in ranks] + ["lowrank", "full"]


def size_table(channels=(8, 16, 32), lengths=(32, 64, 128), ranks=(8,), rounds: int = 3, threads: int = 1,
               var_scale: float = 1.0) -> list[dict]:
    """Rows ``C, L, mode → time [ms], memory [MB], read-out / variance / trunk errors`` (module docstring)."""
    import torch

    from trustnav_core.bench.moments import interleaved_medians
    from trustnav_core.checks.beyond import conv_stack, moment_bytes, smooth_scan, structure_errors

    modes = _modes(ranks)
    rows = []
    for c in channels:
        for length in lengths:
            errs = structure_errors(c, length, modes, var_scale=var_scale)
            x = smooth_scan(length).to(torch.float32)
            nets = {}
            for mode in modes:
                cov, _, rank = mode.partition(":")
                nets[mode] = conv_stack(c, cov, rank=int(rank) if rank else None, var_scale=var_scale, dtype=torch.float32)
            torch.set_num_threads(threads)
            with torch.no_grad():
                times = interleaved_medians({m: (lambda n: lambda: n(x))(n) for m, n in nets.items()}, rounds,
                                           min_batch_s=0.01)
                mem = {m: moment_bytes(n(x)) for m, n in nets.items()}
            for mode in modes:
                e = errs[mode].extra
                rows.append({"C": c, "L": length, "n = C L": c * length, "mode": mode, "time [ms]": 1e3 * times[mode],
                             "× diag": times[mode] / times["diag"], "memory [MB]": mem[mode] / 1e6,
                             "read-out error": e["cov_rel"], "variance error": e["var_rel"], "trunk error": e["trunk_rel"]})
    return rows


def policy_table(trunks=("diag", "channel", "lowrank:32", "lowrank", "lowrank:128"), ref_samples: int = 20_000, threads: int = 1,
                 rounds: int = 3, states: int = 2, seed: int = 0, ref_threads: int | None = None,
                 reference_store=None) -> list[dict]:
    """The 360-beam policy (ELU, float32) per trunk: time [ms], × the first trunk, peak memory of the
    trunk's moments, action-covariance error vs MC (``ref_threads`` threads; default: current;
    ``reference_store``: a folder of stored references, :func:`~trustnav_core.bench.references.policy_reference`)."""
    import torch

    from trustnav_core.bench.moments import _cov_error, interleaved_medians, synthetic_scans
    from trustnav_core.bench.references import policy_reference, scaled_policy
    from trustnav_core.checks.beyond import moment_bytes
    from trustnav_core.moments import as_moments, build_policy
    from trustnav_core.moments.architectures import N_BEAMS

    f32 = torch.float32
    x, pose = (t.to(f32) for t in synthetic_scans(states, N_BEAMS, seed))
    base = scaled_policy("elu", None, seed)
    if ref_threads:
        torch.set_num_threads(ref_threads)
    ref = policy_reference(base, x, pose, ref_samples, seed + 1, reference_store)
    torch.set_num_threads(threads)
    nets = {}
    for t in trunks:
        cov, _, rank = t.partition(":")
        nets[t] = build_policy(trunk_cov=cov, trunk_rank=int(rank) if rank else None, dtype=f32)
        nets[t].load_state_dict(base.state_dict())
    with torch.no_grad():
        times = interleaved_medians({k: (lambda n: lambda: n(x, extra=pose))(n) for k, n in nets.items()}, rounds,
                                   min_batch_s=0.01)
        rows = []
        for t, net in nets.items():
            h, peak = as_moments(x), 0
            for layer in list(net)[:18]:  # the nine conv + activation pairs: largest state carried
                h = layer(h)
                peak = max(peak, moment_bytes(h))
            rows.append({"trunk": t, "time [ms]": 1e3 * times[t], "× diag": times[t] / times[trunks[0]],
                         "peak state [MB]": peak / 1e6,
                         "action-cov error": _cov_error(net(x, extra=pose).cov, ref)})
    return rows


def _table(rows: list[dict], cols: list[str], fmts: dict) -> None:
    cells = [[fmts.get(c, "{}").format(r[c]) for c in cols] for r in rows]
    widths = [max(len(c), *(len(row[i]) for row in cells)) for i, c in enumerate(cols)]
    print("  ".join(f"{c:>{w}}" for c, w in zip(cols, widths)))
    for row in cells:
        print("  ".join(f"{v:>{w}}" for v, w in zip(row, widths)))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--channels", type=int, nargs="+", default=[8, 16, 32], help="C values (default 8 16 32)")
    parser.add_argument("--lengths", type=int, nargs="+", default=[32, 64, 128], help="L values (default 32 64 128)")
    parser.add_argument("--ranks", type=int, nargs="+", default=[8], help="fixed low-rank r values besides r = C (default 8)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads for the timed contenders (default 1)")
    parser.add_argument("--ref-samples", type=int, default=20_000, help="policy reference weight samples (default 2·10^4)")
    parser.add_argument("--skip-policy", action="store_true", help="skip table 2 (the 360-beam policy)")
    parser.add_argument("--quick", action="store_true", help="a small grid and reference (a smoke run)")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m trustnav_core.bench structures", description=__doc__.split("\n\n")[0])
    add_arguments(parser)
    args = parser.parse_args(argv)
    if min(args.channels) < 1 or min(args.lengths) < 4 or min(args.ranks) < 0 or args.threads < 1 or args.ref_samples < 1000:
        parser.error("need channels >= 1, lengths >= 4, ranks >= 0, --threads >= 1, --ref-samples >= 1000")
    if args.quick:
        args.channels, args.lengths, args.ref_samples = [4, 8], [16, 32], 5_000
    t0 = time.perf_counter()
    print("structures benchmark: conv-trunk covariance structures (diag, channel, lowrank:r, full)\n")
    print(f"1. three conv layers 1 → C → C → C (k = 5, 3, 3, stride 1, ELU, Taylor), deterministic scan of length L; "
          f"time float32 with {args.threads} thread(s); errors (float64) against the exact full mode: "
          "read-out = ‖HΣHᵀ − ref‖/‖ref‖ for 3 random unit read-outs, variance = max relative, trunk = ‖Σ − ref‖_F/‖ref‖_F")
    rows = size_table(args.channels, args.lengths, args.ranks, rounds=2 if args.quick else 3, threads=args.threads)
    _table(rows, ["C", "L", "mode", "time [ms]", "× diag", "memory [MB]", "read-out error", "variance error", "trunk error"],
           {"time [ms]": "{:.2f}", "× diag": "{:.1f}", "memory [MB]": "{:.3f}", "read-out error": "{:.2%}",
            "variance error": "{:.2%}", "trunk error": "{:.2%}"})
    if not args.skip_policy:
        print(f"\n2. §4.1 policy (ELU, 360 beams, 2 states, float32, {args.threads} thread(s)): action-cov error vs "
              f"{args.ref_samples:,} weight samples (reference noise ≈ {100 * math.sqrt(2 / args.ref_samples):.1f} %)")
        rows = policy_table(ref_samples=args.ref_samples, threads=args.threads, rounds=2 if args.quick else 3,
                            ref_threads=os.cpu_count() or 1)
        _table(rows, ["trunk", "time [ms]", "× diag", "peak state [MB]", "action-cov error"],
               {"time [ms]": "{:.1f}", "× diag": "{:.1f}", "peak state [MB]": "{:.2f}", "action-cov error": "{:.1%}"})
    print(f"\ntotal benchmark time {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
