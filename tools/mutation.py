"""Mutation testing of the library's core with mutmut (pinned: ``mutmut==3.8.1``).

Each group below is one module of the core with the fast unit tests that cover it. A group runs in
its own scratch copy (``.mutation/<group>/``: the package, the tests and a generated
``[tool.mutmut]`` configuration), so a group re-runs alone and mutmut's cache there makes a re-run
cost only the functions that changed. The report (``results/mutation/``) counts, per group and per
file: mutants, killed, timeouts, equivalents (listed with a reason in ``equivalents.md``),
survivors, and the score killed+timeout over the non-equivalent mutants.

    python tools/mutation.py                      # every group, 2 workers
    python tools/mutation.py --groups slam moments
    python tools/mutation.py --rerun-survivors    # after adding tests: re-test the survivors only
    python tools/mutation.py --report-only        # rebuild the report from the scratch copies
    python tools/mutation.py --sample 80 --jobs 1 # a fixed random sample of 80 mutants per group
    python tools/mutation.py --sample 60 --seed 2 --workdir .mutation/holdout --results results/mutation/holdout
                                                  # a second, independent sample: a held-out estimate

``--sample N`` tests a seeded random sample of N of each group's candidate mutants (all of them when
a group has fewer): the candidates are generated and named by mutmut, sorted, and drawn with
``random.Random(f"{seed}:{group}")``; the draw (seed, candidate count, names) is written to
``results/mutation/sample.json`` and reused by later runs while the candidate list is unchanged, so
``--rerun-survivors`` re-tests the sample's survivors only. A sampled score estimates the group's
kill rate; the report gives it with a Wilson 95 % interval and says how many candidates it was
drawn from. Tests written to kill a sample's survivors make that sample's final score optimistic;
a second draw with another seed, run after those tests, estimates the suite's kill rate without
that bias (``--results`` keeps its report apart).

Scope: mutmut mutates function bodies; lines that only build an error message (``raise X(...)``)
are left unmutated (the message text is not a value the paper or the book defines; the condition
that raises it is mutated).
"""

from __future__ import annotations

import argparse
import csv
import datetime as dt
import json
import os
import pathlib
import math
import platform
import random
import re
import resource
import shutil
import subprocess
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results" / "mutation"  # --results DIR replaces it (a held-out sample's report)
EQUIVALENTS = ROOT / "results" / "mutation" / "equivalents.md"  # one list, whatever the report folder
TOOL = "mutmut==3.8.1"

# group -> (files mutated, test files that cover them, slow tests left out: each kept test's cost is
# paid by every mutant it covers, and the slow ones have fast twins in the same file).
GROUPS: dict[str, tuple[list[str], list[str], list[str]]] = {
    "reward": (["trustnav_core/world/reward.py"], ["tests/test_world_reward.py"], []),
    "losses": (["trustnav_core/agents/losses.py"],
               ["tests/test_agents_losses.py", "tests/test_agents_learning_rule.py"], []),
    "attacks": (["trustnav_core/attacks/*"],
                ["tests/test_attacks_eq19.py", "tests/test_attacks_eq20.py", "tests/test_attacks_pgd.py",
                 "tests/test_attacks_units.py"],
                ["tests/test_attacks_pgd.py::test_pgd_stays_in_eps_ball_and_unit_box",
                 "tests/test_attacks_pgd.py::test_attack_audit_rows"]),
    "slam": (["trustnav_core/slam/*"],
             ["tests/test_slam_ekf.py", "tests/test_slam_optimality.py", "tests/test_slam_units.py"],
             ["tests/test_slam_ekf.py::test_pose_nees_and_nis_are_consistent",
              "tests/test_slam_ekf.py::test_nees_fails_for_a_filter_that_assumes_half_the_odometry_noise"]),
    "moments": (["trustnav_core/moments/*"],
                ["tests/test_moments_layers.py", "tests/test_moments_eq04.py", "tests/test_moments_eq08.py",
                 "tests/test_moments_eq16.py", "tests/test_moments_eq07.py", "tests/test_moments_paths.py",
                 "tests/test_moments_architecture.py", "tests/test_moments_units.py",
                 "tests/test_beyond_rules.py", "tests/test_beyond_exact_relu.py", "tests/test_beyond_structures.py"],
                ["tests/test_moments_architecture.py::test_policy_moments_mean_and_sampling_agree_in_the_mean",
                 "tests/test_moments_paths.py::test_eq07_policy_action_moments_match_sample_forward",
                 "tests/test_moments_eq07.py::test_eq07_conv_modes_match_monte_carlo",
                 "tests/test_moments_eq07.py::test_eq07_conv_full_check_fails_when_cross_channel_covariances_are_dropped",
                 "tests/test_moments_eq07.py::test_eq07_conv_diag_check_fails_without_the_mean_times_weight_noise_term",
                 "tests/test_moments_eq16.py::test_eq02_elbo_is_below_the_evidence"]),
}
# mutmut's exit codes (mutmut.__main__.status_by_exit_code) folded into the report's columns
# (a crash of the test process, -11, is a kill; SIGKILL after the CPU limit, -9, a timeout)
STATUS = {1: "killed", 3: "killed", 37: "killed", -11: "killed", 0: "survived", 5: "no_tests", 33: "no_tests",
          -24: "timeout", 24: "timeout", 152: "timeout", 255: "timeout", 36: "timeout", -9: "timeout",
          34: "skipped", 35: "suspicious", 2: "suspicious", None: "not_checked"}
COLUMNS = ["mutants", "killed", "timeout", "equivalent", "survived", "no_tests", "suspicious", "skipped",
           "not_checked"]


def _config(group: str) -> str:
    files, tests, slow = GROUPS[group]
    tests = [t for t in tests if (ROOT / t).exists()]
    args = ["-p", "no:cacheprovider", "-p", "no:xdist"] + [f"--deselect={t}" for t in slow]
    return (
        "[tool.mutmut]\n"
        'source_paths = ["trustnav_core"]\n'
        f"only_mutate = {json.dumps(files)}\n"
        f"pytest_add_cli_args_test_selection = {json.dumps(tests)}\n"
        f"pytest_add_cli_args = {json.dumps(args)}\n"
        'do_not_mutate_patterns = ["^\\\\s*raise \\\\w+\\\\("]\n'
        'process_isolation = "fork"\n'
        "use_git_change_detection = false\n"
        "\n[tool.pytest.ini_options]\n"
        'filterwarnings = ["error::RuntimeWarning:trustnav_core.*"]\n'
    )


def _scratch(workdir: pathlib.Path, group: str, fresh: bool) -> pathlib.Path:
    """The group's copy of the package and tests; its ``mutants/`` cache survives unless ``fresh``."""
    d = workdir / group
    if fresh and d.exists():
        shutil.rmtree(d)
    d.mkdir(parents=True, exist_ok=True)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    for sub in ("trustnav_core", "tests"):
        if (d / sub).exists():
            shutil.rmtree(d / sub)
        shutil.copytree(ROOT / sub, d / sub, ignore=ignore)
    (d / "pyproject.toml").write_text(_config(group))
    return d


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env.update(OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", MPLBACKEND="Agg", TRUSTNAV_QUICK="1")
    return env


def _mutmut(d: pathlib.Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mutmut", *args], cwd=d, env=_env(), text=True,
                          capture_output=True)


def _exit_codes(d: pathlib.Path) -> dict[str, int | None]:
    codes: dict[str, int | None] = {}
    for meta in sorted((d / "mutants").rglob("*.py.meta")):
        codes.update(json.loads(meta.read_text())["exit_code_by_key"])
    return codes


# mutmut's own first step of ``mutmut run`` (copy the sources, write every mutant), without running tests
_GENERATE = """
import os
from mutmut.__main__ import create_mutants
from mutmut.mutation.trampoline import set_mutant_under_test
from mutmut.utils.file_utils import copy_also_copy_files, copy_src_dir, setup_source_paths
set_mutant_under_test("mutant_generation")
os.makedirs("mutants", exist_ok=True)
copy_src_dir(); copy_also_copy_files(); setup_source_paths(); create_mutants(1)
"""
DEFAULT_SEED = 20261217


def candidates(d: pathlib.Path) -> list[str]:
    """Every mutant mutmut writes for the scratch copy ``d``, by name, sorted."""
    p = subprocess.run([sys.executable, "-c", _GENERATE], cwd=d, env=_env(), text=True, capture_output=True)
    if p.returncode != 0:
        sys.exit(f"mutant generation failed in {d}:\n{p.stderr[-4000:]}")
    return sorted(_exit_codes(d))


def _sample_file() -> pathlib.Path:
    return RESULTS / "sample.json"


def _samples() -> dict:
    return json.loads(_sample_file().read_text()) if _sample_file().exists() else {}


def draw_sample(group: str, names: list[str], n: int, seed: int) -> list[str]:
    """A fixed random sample of ``n`` of ``names`` (all of them when ``n >= len(names)``), sorted."""
    if n >= len(names):
        return sorted(names)
    return sorted(random.Random(f"{seed}:{group}").sample(sorted(names), n))


def sample_for(group: str, d: pathlib.Path, n: int, seed: int) -> list[str]:
    """The group's recorded sample when it was drawn from the same candidates with the same n and
    seed; otherwise a new draw, recorded in ``sample.json``."""
    names = candidates(d)
    samples = _samples()
    old = samples.get(group)
    if old and old["seed"] == seed and old["requested"] == n and old["candidates"] == len(names) \
            and set(old["names"]) <= set(names):
        return old["names"]
    chosen = draw_sample(group, names, n, seed)
    samples[group] = {"seed": seed, "requested": n, "candidates": len(names), "sampled": len(chosen),
                      "draw": f"sorted(random.Random('{seed}:{group}').sample(sorted(candidates), {n}))",
                      "names": chosen}
    RESULTS.mkdir(parents=True, exist_ok=True)
    _sample_file().write_text(json.dumps(samples, indent=1) + "\n")
    return chosen


def run_group(group: str, workdir: pathlib.Path, jobs: int, fresh: bool, rerun_survivors: bool,
              sample: int | None = None, seed: int = DEFAULT_SEED) -> dict:
    d = _scratch(workdir, group, fresh)
    cpu0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    if sample:
        names = sample_for(group, d, sample, seed)
    elif rerun_survivors:
        names = _samples().get(group, {}).get("names", [])  # a sampled group re-tests its sample's survivors
    else:  # a full run: the group is no longer sampled
        names, samples = [], _samples()
        if samples.pop(group, None) is not None:
            _sample_file().write_text(json.dumps(samples, indent=1) + "\n")
    if rerun_survivors:
        codes = _exit_codes(d)
        pool = names or list(codes)
        names = [k for k in pool if STATUS.get(codes.get(k), "suspicious") in ("survived", "no_tests", "suspicious", "not_checked")]
        if not names:
            return {"wall_s": 0.0, "cpu_s": 0.0, "jobs": jobs, "rerun_survivors": True, "note": "no survivors"}
    p = _mutmut(d, "run", "--max-children", str(jobs), *names)
    wall = time.perf_counter() - t0
    cpu1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    (d / "mutmut-run.log").write_text(p.stdout[-20000:] + "\n--- stderr ---\n" + p.stderr[-20000:])
    if p.returncode != 0:
        sys.exit(f"mutmut failed for {group} (exit {p.returncode}); see {d / 'mutmut-run.log'}")
    cpu = (cpu1.ru_utime + cpu1.ru_stime) - (cpu0.ru_utime + cpu0.ru_stime)
    timing = {"wall_s": round(wall, 1), "cpu_s": round(cpu, 1), "jobs": jobs, "rerun_survivors": rerun_survivors,
              "mutants_run": len(names) if names else None,
              "date": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")}
    runs = json.loads((d / "timing.json").read_text()) if (d / "timing.json").exists() else []
    runs = runs if isinstance(runs, list) else [runs]
    (d / "timing.json").write_text(json.dumps(([] if fresh else runs) + [timing]))
    return timing


def _equivalents() -> dict[str, tuple[str, str]]:
    """``equivalents.md`` rows ``| `name` | `mutated line` | reason |`` → name: (line, reason)."""
    path = EQUIVALENTS
    rows = {}
    if path.exists():
        for line in path.read_text().splitlines():
            m = re.match(r"\|\s*`([^`]+__mutmut_\d+)`\s*\|\s*`(.*)`\s*\|\s*(.+?)\s*\|\s*$", line)
            if m:
                rows[m.group(1)] = (m.group(2), m.group(3))
    return rows


def _mutated_line(d: pathlib.Path, name: str) -> str:
    diff = _mutmut(d, "show", name).stdout
    added = [ln[1:].strip() for ln in diff.splitlines() if ln.startswith("+") and not ln.startswith("+++")]
    return " ".join(added)


def _file_of(name: str) -> str:
    module = name.split(".x_")[0].split(".xǁ")[0]
    return module.replace(".", "/") + ".py"


def tally(group: str, workdir: pathlib.Path, sampled: bool = False) -> tuple[dict, list[dict]]:
    d = workdir / group
    codes = _exit_codes(d)
    candidates_n = len(codes)
    if sampled:
        codes = {k: codes.get(k) for k in _samples()[group]["names"]}
    equivalents = _equivalents()
    per_file: dict[str, dict[str, int]] = {}
    survivors, stale = [], []
    for name, code in sorted(codes.items()):
        status = STATUS.get(code, "suspicious")
        if status in ("survived", "no_tests") and name in equivalents:
            line = _mutated_line(d, name)
            if " ".join(equivalents[name][0].split()) == " ".join(line.split()):
                status = "equivalent"
            else:
                stale.append(name)
        if status in ("survived", "no_tests", "suspicious", "not_checked"):
            survivors.append({"group": group, "mutant": name, "status": status, "line": _mutated_line(d, name)})
        row = per_file.setdefault(_file_of(name), dict.fromkeys(COLUMNS, 0))
        row["mutants"] += 1
        row[status] += 1
    runs = json.loads((d / "timing.json").read_text()) if (d / "timing.json").exists() else []
    runs = runs if isinstance(runs, list) else [runs]
    timing = {"wall_s": round(sum(r["wall_s"] for r in runs), 1), "cpu_s": round(sum(r["cpu_s"] for r in runs), 1),
              "jobs": max((r["jobs"] for r in runs), default=""), "runs": runs,
              "date": runs[-1]["date"] if runs else ""}
    total = {c: sum(r[c] for r in per_file.values()) for c in COLUMNS}
    return {"group": group, "files": per_file, "total": total, "timing": timing, "stale_equivalents": stale,
            "candidates": candidates_n, "sampled": sampled}, survivors


def score(row: dict[str, int]) -> float | None:
    live = row["mutants"] - row["equivalent"] - row["skipped"]
    return None if live == 0 else (row["killed"] + row["timeout"]) / live


def wilson(row: dict[str, int], z: float = 1.959964) -> tuple[float, float] | None:
    """Wilson score interval (95 %) of the kill rate from ``row``'s killed + timeout of its live mutants."""
    n = row["mutants"] - row["equivalent"] - row["skipped"]
    if n == 0:
        return None
    p = (row["killed"] + row["timeout"]) / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def _pct(x: float | None) -> str:
    return "—" if x is None else f"{100 * x:.1f} %"


def _interval(row: dict[str, int]) -> str:
    ci = wilson(row)
    return "—" if ci is None else f"{100 * ci[0]:.1f}–{100 * ci[1]:.1f} %"


def _commit() -> str:
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    dirty = subprocess.run(["git", "status", "--porcelain", "trustnav_core", "tests"], cwd=ROOT,
                           capture_output=True, text=True).stdout.strip()
    return head + ("+dirty" if dirty else "")


def write_report(groups: list[str], workdir: pathlib.Path, command: str) -> None:
    RESULTS.mkdir(parents=True, exist_ok=True)
    tallies, survivors = [], []
    samples = _samples()
    for g in groups:
        if (workdir / g / "mutants").exists():
            t, s = tally(g, workdir, sampled=g in samples)
            tallies.append(t)
            survivors += s
    with open(RESULTS / "scores.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["group", "file", "candidates", *COLUMNS, "score", "wilson95_low", "wilson95_high", "wall_s", "cpu_s"])
        for t in tallies:
            for file, row in sorted(t["files"].items()):
                s, ci = score(row), wilson(row)
                w.writerow([t["group"], file, "", *(row[c] for c in COLUMNS), "" if s is None else f"{s:.4f}",
                            *(("", "") if ci is None else (f"{ci[0]:.4f}", f"{ci[1]:.4f}")), "", ""])
            s, ci = score(t["total"]), wilson(t["total"])
            w.writerow([t["group"], "(all)", t["candidates"], *(t["total"][c] for c in COLUMNS),
                        "" if s is None else f"{s:.4f}", *(("", "") if ci is None else (f"{ci[0]:.4f}", f"{ci[1]:.4f}")),
                        t["timing"].get("wall_s", ""), t["timing"].get("cpu_s", "")])
    manifest = {"tool": TOOL, "commit": _commit(), "command": command, "python": platform.python_version(),
                "platform": platform.platform(), "cpus": os.cpu_count(),
                "groups": {t["group"]: {"timing": t["timing"], "total": t["total"], "score": score(t["total"]),
                                        "wilson95": wilson(t["total"]), "candidates": t["candidates"],
                                        "sampled": t["sampled"],
                                        "sample_seed": samples[t["group"]]["seed"] if t["sampled"] else None,
                                        "stale_equivalents": t["stale_equivalents"],
                                        "tests": GROUPS[t["group"]][1], "deselected": GROUPS[t["group"]][2]}
                           for t in tallies}}
    (RESULTS / "manifest.json").write_text(json.dumps(manifest, indent=1) + "\n")
    (RESULTS / "survivors.json").write_text(json.dumps(survivors, indent=1, ensure_ascii=False) + "\n")
    lines = ["# Mutation testing of the core", "",
             f"Tool `{TOOL}`, commit `{manifest['commit']}`, {manifest['platform']}, {manifest['cpus']} CPUs. "
             f"Command: `{command}`. Equivalent mutants and their reasons: `results/mutation/equivalents.md`; survivors: "
             "`survivors.json`; machine-readable counts: `scores.csv`, `manifest.json`.", "",
             "Score = (killed + timeout) / (mutants − equivalent − skipped), with its Wilson 95 % interval. "
             "Where a group was sampled (`sample.json`: seed, candidate count and the names drawn), *mutants* "
             "counts the sampled mutants only and the score estimates the kill rate of all the group's "
             "candidates; the candidates that were not drawn were not run.", "",
             "| group | candidates | sampled | killed | timeout | equivalent | survived | other | score | Wilson 95 % |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
    other = ("no_tests", "suspicious", "skipped", "not_checked")
    for t in tallies:
        r = t["total"]
        n = str(r["mutants"]) if t["sampled"] else f"{r['mutants']} (all)"
        lines.append(f"| **{t['group']}** | {t['candidates']} | {n} | "
                     f"{r['killed']} | {r['timeout']} | {r['equivalent']} | {r['survived']} | {sum(r[c] for c in other)} | "
                     f"**{_pct(score(r))}** | {_interval(r)} |")
    lines += ["", "Per file (the sampled mutants of each file):", "",
              "| group | file | " + " | ".join(COLUMNS) + " | score |",
              "|---|---|" + "---:|" * (len(COLUMNS) + 1)]
    for t in tallies:
        for file, row in sorted(t["files"].items()):
            lines.append(f"| {t['group']} | `{file}` | " + " | ".join(str(row[c]) for c in COLUMNS)
                         + f" | {_pct(score(row))} |")
    lines += ["", "| group | wall [s] | CPU [s] | workers | runs (mutants run each: all = every candidate) |",
              "|---|---:|---:|---:|---|"]
    for t in tallies:
        tm = t["timing"]
        runs = "; ".join(f"{r['date']}: {r.get('mutants_run') or 'all'}{' survivors re-run' if r.get('rerun_survivors') else ''}"
                         for r in tm.get("runs", []))
        lines.append(f"| {t['group']} | {tm.get('wall_s', '')} | {tm.get('cpu_s', '')} | {tm.get('jobs', '')} | {runs} |")
    stale = [n for t in tallies for n in t["stale_equivalents"]]
    if stale:
        lines += ["", "Equivalents whose mutated line no longer matches (counted as survivors): "
                  + ", ".join(f"`{n}`" for n in stale)]
    (RESULTS / "report.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--groups", nargs="+", choices=list(GROUPS), default=list(GROUPS))
    ap.add_argument("--jobs", type=int, default=2, help="mutants tested in parallel (default 2)")
    ap.add_argument("--workdir", type=pathlib.Path, default=ROOT / ".mutation")
    ap.add_argument("--fresh", action="store_true", help="drop the scratch copies' cache first")
    ap.add_argument("--rerun-survivors", action="store_true", help="re-test only the survivors (new tests)")
    ap.add_argument("--report-only", action="store_true")
    ap.add_argument("--sample", type=int, default=None, metavar="N",
                    help="test a fixed random sample of N mutants per group (recorded in results/mutation/sample.json)")
    ap.add_argument("--seed", type=int, default=DEFAULT_SEED, help=f"seed of the sample (default {DEFAULT_SEED})")
    ap.add_argument("--results", type=pathlib.Path, default=RESULTS,
                    help="report folder (default results/mutation; equivalents.md is always read from there)")
    a = ap.parse_args(argv)
    globals()["RESULTS"] = a.results.resolve()
    if not a.report_only:
        import mutmut  # noqa: F401  (fail early when the tool is missing)

        for g in a.groups:
            print(f"== {g}", flush=True)
            print(run_group(g, a.workdir, a.jobs, a.fresh, a.rerun_survivors, a.sample, a.seed), flush=True)
    write_report(list(GROUPS), a.workdir, "python tools/mutation.py" + "".join(f" {x}" for x in (argv or sys.argv[1:])))


if __name__ == "__main__":
    main()
