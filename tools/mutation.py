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
import platform
import re
import resource
import shutil
import subprocess
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results" / "mutation"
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


def run_group(group: str, workdir: pathlib.Path, jobs: int, fresh: bool, rerun_survivors: bool) -> dict:
    d = _scratch(workdir, group, fresh)
    cpu0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    names: list[str] = []
    if rerun_survivors:
        names = [k for k, v in _exit_codes(d).items() if STATUS.get(v, "suspicious") in ("survived", "no_tests", "suspicious", "not_checked")]
    p = _mutmut(d, "run", "--max-children", str(jobs), *names)
    wall = time.perf_counter() - t0
    cpu1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    (d / "mutmut-run.log").write_text(p.stdout[-20000:] + "\n--- stderr ---\n" + p.stderr[-20000:])
    if p.returncode != 0:
        sys.exit(f"mutmut failed for {group} (exit {p.returncode}); see {d / 'mutmut-run.log'}")
    cpu = (cpu1.ru_utime + cpu1.ru_stime) - (cpu0.ru_utime + cpu0.ru_stime)
    timing = {"wall_s": round(wall, 1), "cpu_s": round(cpu, 1), "jobs": jobs, "rerun_survivors": rerun_survivors,
              "date": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")}
    (d / "timing.json").write_text(json.dumps(timing))
    return timing


def _equivalents() -> dict[str, tuple[str, str]]:
    """``equivalents.md`` rows ``| `name` | `mutated line` | reason |`` → name: (line, reason)."""
    path = RESULTS / "equivalents.md"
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


def tally(group: str, workdir: pathlib.Path) -> tuple[dict, list[dict]]:
    d = workdir / group
    codes = _exit_codes(d)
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
    timing = json.loads((d / "timing.json").read_text()) if (d / "timing.json").exists() else {}
    total = {c: sum(r[c] for r in per_file.values()) for c in COLUMNS}
    return {"group": group, "files": per_file, "total": total, "timing": timing, "stale_equivalents": stale}, survivors


def score(row: dict[str, int]) -> float | None:
    live = row["mutants"] - row["equivalent"] - row["skipped"]
    return None if live == 0 else (row["killed"] + row["timeout"]) / live


def _commit() -> str:
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    dirty = subprocess.run(["git", "status", "--porcelain", "trustnav_core", "tests"], cwd=ROOT,
                           capture_output=True, text=True).stdout.strip()
    return head + ("+dirty" if dirty else "")


def write_report(groups: list[str], workdir: pathlib.Path, command: str) -> None:
    RESULTS.mkdir(parents=True, exist_ok=True)
    tallies, survivors = [], []
    for g in groups:
        if (workdir / g / "mutants").exists():
            t, s = tally(g, workdir)
            tallies.append(t)
            survivors += s
    with open(RESULTS / "scores.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["group", "file", *COLUMNS, "score", "wall_s", "cpu_s"])
        for t in tallies:
            for file, row in sorted(t["files"].items()):
                s = score(row)
                w.writerow([t["group"], file, *(row[c] for c in COLUMNS), "" if s is None else f"{s:.4f}", "", ""])
            s = score(t["total"])
            w.writerow([t["group"], "(all)", *(t["total"][c] for c in COLUMNS), "" if s is None else f"{s:.4f}",
                        t["timing"].get("wall_s", ""), t["timing"].get("cpu_s", "")])
    manifest = {"tool": TOOL, "commit": _commit(), "command": command, "python": platform.python_version(),
                "platform": platform.platform(), "cpus": os.cpu_count(),
                "groups": {t["group"]: {"timing": t["timing"], "total": t["total"], "score": score(t["total"]),
                                        "stale_equivalents": t["stale_equivalents"],
                                        "tests": GROUPS[t["group"]][1], "deselected": GROUPS[t["group"]][2]}
                           for t in tallies}}
    (RESULTS / "manifest.json").write_text(json.dumps(manifest, indent=1) + "\n")
    (RESULTS / "survivors.json").write_text(json.dumps(survivors, indent=1, ensure_ascii=False) + "\n")
    lines = ["# Mutation testing of the core", "",
             f"Tool `{TOOL}`, commit `{manifest['commit']}`, {manifest['platform']}, {manifest['cpus']} CPUs. "
             f"Command: `{command}`. Equivalent mutants and their reasons: `equivalents.md`; survivors: "
             "`survivors.json`; machine-readable counts: `scores.csv`, `manifest.json`.", "",
             "Score = (killed + timeout) / (mutants − equivalent − skipped).", "",
             "| group | file | " + " | ".join(COLUMNS) + " | score |",
             "|---|---|" + "---:|" * (len(COLUMNS) + 1)]
    for t in tallies:
        for file, row in sorted(t["files"].items()):
            s = score(row)
            lines.append(f"| {t['group']} | `{file}` | " + " | ".join(str(row[c]) for c in COLUMNS)
                         + f" | {'—' if s is None else f'{100 * s:.1f} %'} |")
        s = score(t["total"])
        lines.append(f"| **{t['group']}** | all | " + " | ".join(f"**{t['total'][c]}**" for c in COLUMNS)
                     + f" | **{'—' if s is None else f'{100 * s:.1f} %'}** |")
    lines += ["", "| group | wall [s] | CPU [s] | workers | last run |", "|---|---:|---:|---:|---|"]
    for t in tallies:
        tm = t["timing"]
        lines.append(f"| {t['group']} | {tm.get('wall_s', '')} | {tm.get('cpu_s', '')} | {tm.get('jobs', '')} | "
                     f"{tm.get('date', '')}{' (survivors re-run)' if tm.get('rerun_survivors') else ''} |")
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
    a = ap.parse_args(argv)
    if not a.report_only:
        import mutmut  # noqa: F401  (fail early when the tool is missing)

        for g in a.groups:
            print(f"== {g}", flush=True)
            print(run_group(g, a.workdir, a.jobs, a.fresh, a.rerun_survivors), flush=True)
    write_report(list(GROUPS), a.workdir, "python tools/mutation.py" + "".join(f" {x}" for x in (argv or sys.argv[1:])))


if __name__ == "__main__":
    main()
