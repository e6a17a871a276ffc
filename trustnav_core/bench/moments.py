"""Benchmark: moment propagation vs the deterministic forward vs Monte Carlo weight sampling.

``python -m trustnav_core.bench moments [--states 4] [--ref-samples 100000] [--var-scale 1] ...``

Times, side by side in one run, on the §4.1 policy (:func:`trustnav_core.moments.build_policy`,
360 beams, nine conv layers + the dense head, 3 actions, float32):

- the deterministic forward (point weights = weight means; Det-Nav's cost);
- the moment forward with the full 3×3 action covariance, with a ``diag`` trunk (the agents'),
  chapter 10's ``lowrank`` trunk and a ``channel`` trunk (``--with-full-trunk`` adds the exact
  ``full`` trunk: seconds, GBs);
- Monte Carlo weight sampling with N ∈ {10, 100, 1000} (sample covariance of the action probabilities);

and prints each one's action-covariance error against a reference of ``--ref-samples`` weight
samples (default 10^5): the relative Frobenius error ``‖Σ − Σ_ref‖_F / ‖Σ_ref‖_F``, averaged over
the states. MC's error falls like N^-½, so the N at which MC matches the moment pass's error is
extrapolated from N = 1000 as ``N* = 1000 (e_1000 / e_moment)²`` and its time as linear in N.

Targets: the moment forward (diag trunk, full 3×3 action covariance) ≤ 2.5× the deterministic
forward at batch 1 and at batch 32 (``--batches``), robustly: the ratio is measured in each of
``--repeats`` rounds that alternate the two call by call (so a load change hits both alike; every
other contender is timed in rounds of its own beside the deterministic forward, a second or so
of each at a time) and printed as min/median/max; MC needs ≥ 20× the moment pass's time to reach the same covariance
error. Torch runs ``--threads`` threads (default 1) for the timed contenders; the reference is
computed with all cores. The errors are measured on the ``--states`` states.

States are synthetic LiDAR scans (smooth walls at ranges in [0, 1], three sinusoids plus a
random offset) and random poses in [0, 1]: the cost does not depend on the content, and the
errors are measured on inputs of the right scale.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import pathlib
import time

TARGET_MOMENT_OVER_DET = 2.5  # moment forward (diag trunk, full action cov) ≤ 2.5× deterministic
TARGET_MC_OVER_MOMENT = 20.0  # issue 2: MC at equal covariance error ≥ 20× moment pass
MC_SIZES = (10, 100, 1000)


def synthetic_scans(n_states: int, n_beams: int, seed: int):
    """``[n, 1, n_beams]`` smooth range profiles in [0, 1] and poses ``[n, 3]`` in [0, 1]."""
    import torch

    gen = torch.Generator().manual_seed(seed)
    ang = torch.linspace(0, 2 * math.pi, n_beams + 1)[:-1]
    amp = 0.05 + 0.2 * torch.rand(n_states, 3, 1, generator=gen)
    phase = 2 * math.pi * torch.rand(n_states, 3, 1, generator=gen)
    freq = torch.tensor([1.0, 2.0, 4.0]).view(1, 3, 1)
    ranges = 0.5 + (amp * torch.sin(freq * ang + phase)).sum(1)
    ranges = ranges.clamp(0.0, 1.0).unsqueeze(1)
    return ranges, torch.rand(n_states, 3, generator=gen)


def _interleaved_times(fns: dict, rounds: int, min_batch_s: float = 0.05, call_by_call: bool = False) -> dict:
    """Time per call of each function in every one of ``rounds`` rounds: ``{name: [s, ...]}``.

    Each round times every contender, so a load change on a shared machine hits all of them;
    ratios are taken round by round. By default a round runs each contender in turn, repeating a
    cheap call until ``min_batch_s`` has passed. ``call_by_call=True`` (for contenders of similar
    cost) alternates them call by call instead, ``inner`` passes of one call each with the order
    reversed on every other pass, so that even a load change of a few milliseconds hits them
    alike; ``inner`` makes the slowest one run about ``min_batch_s`` per round. (Beside a
    contender a thousand times slower, a cheap call would always start with cold caches.)
    """
    one = {}
    for name, fn in fns.items():
        fn()  # warm-up (oneDNN primitive creation, cached weight moments)
        t = time.perf_counter()
        fn()
        one[name] = max(time.perf_counter() - t, 1e-6)
    items = list(fns.items())
    clock = time.perf_counter
    samples = {name: [] for name in fns}
    if call_by_call:
        inner = max(1, int(min_batch_s / max(one.values())))
        for _ in range(rounds):
            spent = dict.fromkeys(fns, 0.0)
            for i in range(inner):
                for name, fn in items if i % 2 == 0 else reversed(items):
                    t = clock()
                    fn()
                    spent[name] += clock() - t
            for name in fns:
                samples[name].append(spent[name] / inner)
        return samples
    inner = {name: max(1, int(min_batch_s / one[name])) for name in fns}
    for _ in range(rounds):
        for name, fn in items:
            t = clock()
            for _ in range(inner[name]):
                fn()
            samples[name].append((clock() - t) / inner[name])
    return samples


def _median(v):
    return sorted(v)[len(v) // 2]


def interleaved_medians(fns: dict, rounds: int, min_batch_s: float = 0.05) -> dict:
    """:func:`_interleaved_times` reduced to the median time per call of each contender ``{name: s}``."""
    return {name: _median(v) for name, v in _interleaved_times(fns, rounds, min_batch_s).items()}


def _spread(v) -> str:
    v = sorted(v)
    return f"{v[0]:.2f} / {_median(v):.2f} / {v[-1]:.2f}"


def _cov_error(cov, ref) -> float:
    import torch

    diff = (cov.double() - ref).flatten(1).norm(dim=1) / ref.flatten(1).norm(dim=1)
    return float(diff.mean())


def _sample_cov(samples):
    import torch

    c = samples.double() - samples.double().mean(0)
    return torch.einsum("sbi,sbj->bij", c, c) / (samples.shape[0] - 1)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--states", type=int, default=4, help="batch of states (default 4)")
    parser.add_argument("--ref-samples", type=int, default=100_000, help="reference weight samples (default 10^5)")
    parser.add_argument("--var-scale", type=float, default=1.0,
                        help="multiply every initial weight variance (default 1: σ_j = 0.01 / fan-in)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads for the timed contenders (default 1)")
    parser.add_argument("--repeats", type=int, default=9, help="interleaved timing rounds (min/median/max)")
    parser.add_argument("--json", metavar="PATH", help="also write every round's time per call [µs] of the moment pass "
                        "(diag trunk), the deterministic forward, k = 10 samples and the samples at the moment pass's "
                        "accuracy (the claims study's C6c/C7 input)")
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 32], help="batch sizes timed side by side (default 1 32)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--with-full-trunk", action="store_true", help="also time the exact full-covariance trunk (slow)")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m trustnav_core.bench moments", description=__doc__.split("\n\n")[0])
    add_arguments(parser)
    args = parser.parse_args(argv)
    if args.states < 1 or args.ref_samples < 1000 or args.var_scale <= 0 or args.threads < 1:
        parser.error("need --states >= 1, --ref-samples >= 1000, --var-scale > 0, --threads >= 1")

    import torch

    from trustnav_core.bench import report
    from trustnav_core.bench.references import policy_reference, scaled_policy
    from trustnav_core.moments import build_policy
    from trustnav_core.moments.architectures import N_BEAMS

    net = scaled_policy("elu", args.var_scale, args.seed)
    trunks = ["diag", "lowrank", "channel"] + (["full"] if args.with_full_trunk else [])
    nets = {}
    for trunk in trunks:
        nets[trunk] = build_policy(trunk_cov=trunk)
        nets[trunk].load_state_dict(net.state_dict())
    x, pose = synthetic_scans(args.states, N_BEAMS, args.seed)

    print(f"moments benchmark: §4.1 policy (1×{N_BEAMS} LiDAR + 3 pose → 9 conv + dense → softmax over 3 actions), "
          f"float32, {args.threads} thread(s), weight variance ×{args.var_scale:g} of init")
    t0 = time.perf_counter()
    torch.set_num_threads(os.cpu_count() or 1)
    ref = policy_reference(net, x, pose, args.ref_samples, args.seed + 1)
    ref_noise = math.sqrt(2.0 / args.ref_samples)
    print(f"reference: {args.ref_samples:,} weight samples on {args.states} states in {time.perf_counter() - t0:.1f} s "
          f"(its own relative noise per entry ≈ {100 * ref_noise:.2f} %)")
    torch.set_num_threads(args.threads)

    with torch.no_grad():
        moment_err = {t: _cov_error(nets[t](x, extra=pose).cov, ref) for t in trunks}
        mc_err = {}
        for n in MC_SIZES:
            gen_mc = torch.Generator().manual_seed(args.seed + 100 + n)
            mc_err[n] = _cov_error(_sample_cov(net.sample_forward(x, n, extra=pose, generator=gen_mc, chunk_size=500)), ref)
        # time at each batch size: every contender in rounds of its own beside the deterministic
        # forward, so that a slow contender's memory traffic cannot change the others' ratios; the
        # target's pair (diag trunk), of similar cost, alternates call by call
        times, det_times = {}, {}
        for b in args.batches:
            xb, pb = synthetic_scans(b, N_BEAMS, args.seed + b)
            fns = {trunk: (lambda t, xb=xb, pb=pb: lambda: nets[t](xb, extra=pb))(trunk)
                   for trunk in (trunks if b == args.batches[0] else ("diag", "lowrank"))}  # the others cost seconds at B=32
            if b == args.batches[0]:
                for n in MC_SIZES:
                    fns[n] = (lambda k, xb=xb, pb=pb: lambda: net.sample_forward(xb, k, extra=pb, chunk_size=500))(n)
            times[b], det_times[b] = {}, {}
            for key, fn in fns.items():
                pair = _interleaved_times({"det": lambda xb=xb, pb=pb: net.mean_forward(xb, pb), key: fn}, args.repeats,
                                          call_by_call=key == "diag")
                times[b][key], det_times[b][key] = pair[key], pair["det"]
            times[b]["det"] = det_times[b]["det"] = det_times[b]["diag"]

    b0 = args.batches[0]
    cols = "".join(f" {'× det, B=' + str(b) + ' (min/med/max)':>30}" for b in args.batches)
    print(f"\n{'contender':<40} {'ms, B=' + str(b0):>10}{cols} {'cov error':>10}")
    rows = [("deterministic (mean weights)", "det", None)]
    rows += [(f"moments, {t} trunk, full action cov", t, moment_err[t]) for t in trunks]
    rows += [(f"Monte Carlo, N = {n}", n, mc_err[n]) for n in MC_SIZES]
    ratio = {}
    for label, key, err in rows:
        cells = ""
        for b in args.batches:
            if key in times[b]:
                ratio[b, key] = [t / d for t, d in zip(times[b][key], det_times[b][key])]
                cells += f" {_spread(ratio[b, key]):>30}"
            else:
                cells += f" {'—':>30}"
        e = "—" if err is None else f"{100 * err:.1f} %"
        print(f"{label:<40} {1e3 * _median(times[b0][key]):>10.2f}{cells} {e:>10}")

    print()
    for b in args.batches:
        report("moments", f"moment forward (diag trunk, full action cov) / deterministic, B={b}", ratio[b, "diag"],
               f"<= {TARGET_MOMENT_OVER_DET:g}")
        worst = max(ratio[b, "diag"])
        ok = worst <= TARGET_MOMENT_OVER_DET
        print(f"target 1, batch {b}: moment forward (diag trunk, full 3×3 action cov) / deterministic = "
              f"{_spread(ratio[b, 'diag'])}× min/median/max over {args.repeats} rounds "
              f"(target ≤ {TARGET_MOMENT_OVER_DET:g}× in every round): {'MET' if ok else 'MISSED'}")
    t_big, e_big = _median(times[b0][MC_SIZES[-1]]), mc_err[MC_SIZES[-1]]
    for trunk in trunks:
        e_m = moment_err[trunk]
        n_star = MC_SIZES[-1] * (e_big / e_m) ** 2
        t_star = t_big * n_star / MC_SIZES[-1]
        # each contender against the deterministic forward of its own rounds: a slower hour during
        # one contender's rounds cannot tilt the comparison
        r = _median(ratio[b0, MC_SIZES[-1]]) * n_star / MC_SIZES[-1] / _median(ratio[b0, trunk])
        ok = r >= TARGET_MC_OVER_MOMENT
        report("moments", f"MC at the {trunk} trunk's error ({100 * e_m:.1f} %) / moment forward, B={b0}", [r],
               f">= {TARGET_MC_OVER_MOMENT:g}")
        floor = " (moment error near the reference's own noise: N* is a lower bound)" if e_m < 3 * ref_noise else ""
        print(f"target 2 ({trunk} trunk): MC matches its {100 * e_m:.1f} % error at N* ≈ {n_star:,.0f} samples "
              f"≈ {1e3 * t_star:,.0f} ms = {r:,.0f}× the moment pass (target ≥ {TARGET_MC_OVER_MOMENT:g}×): "
              f"{'MET' if ok else 'MISSED'}{floor}")
    # where the structures sit on the time-vs-error curve (median ratios at the first batch size)
    curve = sorted(trunks, key=lambda t: _median(ratio[b0, t]))
    print(f"time vs error (B={b0}): " + " → ".join(f"{t} {_median(ratio[b0, t]):.1f}× det, {100 * moment_err[t]:.1f} %"
                                               for t in curve))
    if {"diag", "lowrank", "channel"} <= set(trunks):
        lo, mid, hi = (moment_err[t] for t in ("diag", "lowrank", "channel"))
        tl, tm_, th = (_median(ratio[b0, t]) for t in ("diag", "lowrank", "channel"))
        between = "between" if min(lo, hi) <= mid <= max(lo, hi) else "outside"
        dominated = " and is dominated by the diag trunk (slower and no more accurate)" if mid >= lo and tm_ >= tl else ""
        print(f"the low-rank trunk sits {between} the diag and channel trunks in error ({100 * mid:.1f} % vs "
              f"{100 * lo:.1f} % and {100 * hi:.1f} %) at {tm_:.1f}× det (diag {tl:.1f}×, channel {th:.0f}×){dominated}")
    if args.json:
        n_star = MC_SIZES[-1] * (e_big / moment_err["diag"]) ** 2
        us = lambda v, scale=1.0: [1e6 * scale * t for t in v]  # noqa: E731  s per call -> µs per call
        timing = {"moment": {b: us(times[b]["diag"]) for b in args.batches},
                  "deterministic": {b: us(det_times[b]["diag"]) for b in args.batches},
                  "sampled_k10": {b0: us(times[b0][10])} if 10 in times[b0] else {},
                  # Monte Carlo at the diag trunk's error: N* samples, timed as N = max at N*/max per round
                  "sampled_equal_accuracy": {b0: us(times[b0][MC_SIZES[-1]], n_star / MC_SIZES[-1])},
                  "samples_equal_accuracy": n_star, "moment_cov_error": moment_err["diag"], "repeats": args.repeats}
        pathlib.Path(args.json).write_text(json.dumps(timing, indent=2) + "\n")
    print(f"total benchmark time {time.perf_counter() - t0:.0f} s")
    return 0  # a benchmark reports; it does not fail (MET/MISSED is printed above)


if __name__ == "__main__":
    raise SystemExit(main())
