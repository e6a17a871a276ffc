"""Benchmark: activation moment rules side by side — error against σ/|μ| and depth, and cost.

``python -m trustnav_core.bench rules [--quick] [--ref-samples 20000] [--threads 1] [--skip-policy]``

Rules (book chapter 10): ``taylor`` (Eq. 8), ``unscented`` (per-unit sigma points, linearised
cross-covariances), ``unscented-joint`` (one sigma-point set over the whole covariance),
``exact-relu`` (exact Gaussian moments of ReLU, bivariate cross-covariances),
``exact-relu-linear`` (exact means and variances, first-order cross-covariances), against Monte
Carlo. Five tables, every contender on the same random numbers:

1. scalar input, relative error of the variance against σ/|μ| (μ = 1; 10^5 samples);
2. a correlated pair (ρ = 0.6), relative error of the cross-covariance against σ/|μ|;
3. nets of growing depth (width 16, ReLU with gain √2, tanh), relative Frobenius error of the
   output covariance against weight-sampling MC (its own resolution printed beside it);
4. cost of one activation call per input structure, as a multiple of Taylor's (median of
   interleaved rounds, ``--threads`` threads);
5. the 360-beam §4.1 policy with ReLU (channel and diagonal trunks): forward time as a multiple of
   the Taylor forward and the action-covariance error against ``--ref-samples`` weight samples.
"""

from __future__ import annotations

import argparse
import math
import os
import time

RULES_RELU = ("taylor", "unscented", "unscented-joint", "exact-relu", "exact-relu-linear")
RULES_SMOOTH = ("taylor", "unscented", "unscented-joint")
RATIOS = (0.05, 0.2, 0.5, 1.0, 2.0)
DEPTHS = (1, 2, 4, 8)


def rules_for(activation_cls) -> tuple[str, ...]:
    from trustnav_core.moments import ReLU

    return RULES_RELU if activation_cls is ReLU else RULES_SMOOTH


def noise_table(activations, ratios=RATIOS, n_samples: int = 100_000) -> list[dict]:
    """Rows ``activation, rule, ratio → variance relative error`` (scalar input, μ = 1), with MC's
    own relative SE; reuses :func:`~trustnav_core.checks.moments.taylor_error_vs_noise`."""
    from trustnav_core.checks.moments import taylor_error_vs_noise

    rows = []
    for act in activations:
        for rule in rules_for(act):
            if rule == "unscented-joint" or rule == "exact-relu-linear":
                continue  # identical to their partners for one independent unit
            c = taylor_error_vs_noise(act(), 1.0, ratios, n_samples=n_samples, rule=rule)
            rows += [{"activation": act.__name__, "rule": rule, "σ/|μ|": r, "var error": e, "MC rel. SE": se}
                     for r, e, se in zip(c["ratio"], c["var_rel_err"], c["var_rel_se"])]
    return rows


def cross_table(activations, ratios=RATIOS, n_samples: int = 200_000) -> list[dict]:
    """Rows ``activation, rule, ratio → cross-covariance relative error`` (pair with ρ = 0.6)."""
    from trustnav_core.checks.beyond import cross_error_vs_noise

    rows = []
    for act in activations:
        for rule, c in cross_error_vs_noise(act, rules_for(act), ratios, n_samples=n_samples).items():
            rows += [{"activation": act.__name__, "rule": rule, "σ/|μ|": r, "cov error": e, "MC rel. SE": se}
                     for r, e, se in zip(c["ratio"], c["cov_rel_err"], c["cov_rel_se"])]
    return rows


def depth_table(activations, depths=DEPTHS, weight_vars=(0.03,), n_samples: int = 10_000) -> list[dict]:
    """Rows ``activation, σ_w, rule, depth → relative Frobenius error`` against weight-sampling MC
    (reuses :func:`~trustnav_core.checks.moments.taylor_error_vs_depth`; ReLU nets use gain √2)."""
    from trustnav_core.checks.moments import taylor_error_vs_depth
    from trustnav_core.moments import ReLU

    rows = []
    for act in activations:
        gain = math.sqrt(2.0) if act is ReLU else 1.0
        for wv in weight_vars:
            for rule in rules_for(act):
                reps = taylor_error_vs_depth(list(depths), activation=act, weight_var=wv, n_samples=n_samples,
                                             rule=rule, gain=gain)
                rows += [{"activation": act.__name__, "σ_w": wv, "rule": rule, "depth": r.extra["depth"],
                          "cov error": r.extra["rel_fro"], "MC resolution": r.extra["noise_fro"]} for r in reps]
    return rows


def _cost_inputs(dtype):
    import torch

    from trustnav_core.checks.moments import random_spd
    from trustnav_core.moments import BlockGaussian, DiagGaussian, Gaussian

    gen = torch.Generator().manual_seed(0)
    cases = {}
    for n in (16, 64, 256):
        cases[f"full n={n}"] = Gaussian(torch.randn(n, generator=gen, dtype=dtype),
                                        random_spd(n, gen, scale=0.3).to(dtype))
    mu = torch.randn(32, 90, generator=gen, dtype=dtype)
    a = torch.randn(32, 90, 90, generator=gen, dtype=dtype) / 10
    cases["block 32×(90×90)"] = BlockGaussian(mu, a @ a.transpose(-1, -2) + 0.01 * torch.eye(90, dtype=dtype))
    cases["diag 32×180"] = DiagGaussian(torch.randn(32, 180, generator=gen, dtype=dtype),
                                        torch.rand(32, 180, generator=gen, dtype=dtype))
    return cases


def cost_table(rounds: int = 3, dtype=None, mc_samples: int = 1000) -> list[dict]:
    """Rows ``input, rule → time [ms] and × Taylor`` for one ``ReLU`` call (interleaved medians)."""
    import torch

    from trustnav_core.bench.moments import interleaved_medians
    from trustnav_core.moments import MonteCarloRule, ReLU

    dtype = dtype or torch.float32
    rows = []
    for name, g in _cost_inputs(dtype).items():
        acts = {rule: ReLU(rule=rule) for rule in RULES_RELU}
        acts[f"mc N={mc_samples}"] = ReLU(rule=MonteCarloRule(mc_samples, generator=torch.Generator().manual_seed(1)))
        with torch.no_grad():
            times = interleaved_medians({k: (lambda a: lambda: a(g))(a) for k, a in acts.items()}, rounds, min_batch_s=0.02)
        for k, t in times.items():
            rows.append({"input": name, "rule": k, "time [ms]": 1e3 * t, "× taylor": t / times["taylor"]})
    return rows


POLICY_CONTENDERS = tuple([("diag", r) for r in ("taylor", "unscented", "exact-relu")]
                          + [("channel", r) for r in RULES_RELU])


def policy_table(var_scales=(1.0, 10.0), ref_samples: int = 20_000, threads: int = 1, rounds: int = 3,
                 states: int = 2, seed: int = 0, contenders=POLICY_CONTENDERS, ref_threads: int | None = None,
                 reference_store=None) -> list[dict]:
    """The 360-beam ReLU policy (float32): forward time × Taylor and action-covariance error vs MC,
    per ``(trunk, rule)`` in ``contenders`` (each trunk needs its ``"taylor"`` entry). The reference
    runs with ``ref_threads`` threads (default: the current setting), the timings with ``threads``
    (``rounds=0``: no timings, NaN); ``reference_store``: a folder of stored references (:func:`~trustnav_core.bench.references.policy_reference`)."""
    import torch

    from trustnav_core.bench.moments import _cov_error, interleaved_medians, synthetic_scans
    from trustnav_core.bench.references import policy_reference, scaled_policy
    from trustnav_core.moments import build_policy
    from trustnav_core.moments.architectures import N_BEAMS

    f32 = torch.float32
    x, pose = (t.to(f32) for t in synthetic_scans(states, N_BEAMS, seed))
    rows = []
    for vs in var_scales:
        base = scaled_policy("relu", vs, seed)
        if ref_threads:
            torch.set_num_threads(ref_threads)
        ref = policy_reference(base, x, pose, ref_samples, seed + 1, reference_store)
        torch.set_num_threads(threads)
        nets = {}
        for trunk, rule in contenders:
            nets[(trunk, rule)] = build_policy(activation="relu", trunk_cov=trunk, rule=rule, dtype=f32)
            nets[(trunk, rule)].load_state_dict(base.state_dict())
        with torch.no_grad():
            # rounds=0: errors only (a channel-trunk forward takes seconds, so timing it is not free)
            times = interleaved_medians({k: (lambda n: lambda: n(x, extra=pose))(n) for k, n in nets.items()}, rounds,
                                       min_batch_s=0.01) if rounds else dict.fromkeys(nets, float("nan"))
            for (trunk, rule), net in nets.items():
                rows.append({"weight var": f"×{vs:g}", "trunk": trunk, "rule": rule,
                             "time [ms]": 1e3 * times[(trunk, rule)],
                             "× taylor (same trunk)": times[(trunk, rule)] / times[(trunk, "taylor")],
                             "action-cov error": _cov_error(net(x, extra=pose).cov, ref)})
    return rows


def _print(rows: list[dict], index: list[str], column: str, value: str, fmt: str = "{:.3f}") -> None:
    """A small pivot table on stdout (no pandas dependency at import); columns sized to their cells."""
    keys, cols = [], []
    for r in rows:
        k = tuple(r[i] for i in index)
        if k not in keys:
            keys.append(k)
        if r[column] not in cols:
            cols.append(r[column])
    cell = {(tuple(r[i] for i in index), r[column]): fmt.format(r[value]) for r in rows}
    body = [[str(v) for v in k] + [cell.get((k, c), "—") for c in cols] for k in keys]
    head = [str(i) for i in index] + [str(c) for c in cols]
    widths = [max(len(head[j]), *(len(b[j]) for b in body)) for j in range(len(head))]
    n_idx = len(index)
    line = lambda cells: "  ".join(f"{v:<{w}}" if j < n_idx else f"{v:>{w}}" for j, (v, w) in enumerate(zip(cells, widths)))
    print(line(head))
    for b in body:
        print(line(b))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--quick", action="store_true", help="fewer samples and sizes (a smoke run)")
    parser.add_argument("--ref-samples", type=int, default=20_000, help="policy reference weight samples (default 2·10^4)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads for the timed contenders (default 1)")
    parser.add_argument("--skip-policy", action="store_true", help="skip table 5 (the 360-beam policy)")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m trustnav_core.bench rules", description=__doc__.split("\n\n")[0])
    add_arguments(parser)
    args = parser.parse_args(argv)
    if args.ref_samples < 1000 or args.threads < 1:
        parser.error("need --ref-samples >= 1000 and --threads >= 1")

    import torch

    from trustnav_core.moments import ReLU, Tanh

    t0 = time.perf_counter()
    torch.set_num_threads(args.threads)
    scale = 5 if args.quick else 1
    print("rules benchmark: taylor (Eq. 8), unscented, unscented-joint, exact-relu, exact-relu-linear vs Monte Carlo\n")
    print(f"1. variance relative error, scalar z ~ N(1, σ²)  ({100_000 // scale:,} samples)")
    rows = noise_table((ReLU, Tanh), n_samples=100_000 // scale)
    _print(rows, ["activation", "rule"], "σ/|μ|", "var error")
    print(f"   (MC relative SE of the reference ≤ {max(r['MC rel. SE'] for r in rows):.3f})")
    print(f"\n2. cross-covariance relative error, pair with ρ = 0.6, μ = (1, 0.6), σ_k = r |μ_k|  ({200_000 // scale:,} samples)")
    rows = cross_table((ReLU, Tanh), n_samples=200_000 // scale)
    _print(rows, ["activation", "rule"], "σ/|μ|", "cov error")
    se = max(r["MC rel. SE"] for r in rows)
    print(f"   (MC relative SE of the reference ≤ {se:.3f})")
    print(f"\n3. output-covariance relative error (Frobenius) vs depth, width 16, σ_w = 0.03, "
          f"{10_000 // scale:,} weight samples; last column: MC resolution at depth {DEPTHS[-1]}")
    rows = depth_table((ReLU, Tanh), n_samples=10_000 // scale)
    res = {(r["activation"], r["rule"]): r["MC resolution"] for r in rows if r["depth"] == DEPTHS[-1]}
    _print(rows, ["activation", "rule"], "depth", "cov error")
    print("   MC resolution: " + ", ".join(f"{a} {v:.3f}" for (a, rule), v in res.items() if rule == "taylor"))
    print(f"\n4. cost of one ReLU call, float32, {args.threads} thread(s): time [ms] (× taylor)")
    rows = cost_table(rounds=2 if args.quick else 3)
    for r in rows:
        r["cell"] = f"{r['time [ms]']:.2f} ({r['× taylor']:.1f}×)"
    _print(rows, ["input"], "rule", "cell", fmt="{}")
    if not args.skip_policy:
        ref = args.ref_samples // scale
        print(f"\n5. §4.1 policy with ReLU, 360 beams, 2 states, float32: forward time × taylor (same trunk) and "
              f"action-cov error vs {ref:,} weight samples (reference noise ≈ {100 * math.sqrt(2 / ref):.1f} %)")
        rows = policy_table(var_scales=(1.0,) if args.quick else (1.0, 10.0), ref_samples=ref, threads=args.threads,
                            rounds=2 if args.quick else 3, ref_threads=os.cpu_count() or 1)
        for r in rows:
            r["cell"] = f"{100 * r['action-cov error']:.1f} % ({r['× taylor (same trunk)']:.1f}×)"
        _print(rows, ["weight var", "trunk"], "rule", "cell", fmt="{}")
    print(f"\ntotal benchmark time {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
