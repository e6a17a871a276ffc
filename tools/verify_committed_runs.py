"""Retrain the committed runs the book reuses and compare them with the committed files, bit for bit.

``python tools/verify_committed_runs.py [STUDY ...] [--jobs N] [--stamp] [--against REV] [--keep DIR] [--units RUN ...]``

Chapters 7b–10b reuse a committed run (``ensure_trained(..., committed=...)``) instead of training
it when its study's manifest records the code running now (``source_sha256``). That shortcut is
honest only while the manifest's hash means "this code trains exactly these files". This tool is
how the hash moves to new code: it retrains, in a temporary directory, every run of each STUDY
(default: the two the book reuses) that keeps a ``checkpoint.pt``, from the config and seed in that
run's files, and compares the training metrics (all columns but ``wall_s``), the validation rows
and the saved weights (``checkpoint.pt``, ``best.pt``) with the committed ones. Only on the study's
own platform can they be equal, so it refuses to run elsewhere. With ``--stamp``, and only if every
run is equal, it writes the current ``source_sha256`` into each manifest with a dated note.

**Off the study's platform**, ``--against REV`` runs the *differential* check instead: REV is a git
revision whose ``trustnav_core`` has the manifest's ``source_sha256`` (the code that trained the
committed files); every run is trained twice here, once by REV's code (a temporary worktree) and
once by the code running now, and the two are compared with each other, bit for bit. Equal runs
mean the change is arithmetic-neutral *on this machine*: it computes the same floats in the same
order here, which is what a refactor that leaves every numerical operation alone does on any CPU.
It is not a retrain on the committed files' platform, and the stamped note says which it was.
``--keep DIR`` keeps the retrained runs (``DIR/now/<run>``, ``DIR/before/<run>``) for further comparisons.
``--replace WHY`` retrains every run and puts the retrain in place of the committed files, with a
manifest of this code, platform and mode: how the runs move to a change that moves their floats.
In the reproducibility mode (:mod:`trustnav_core.reproducible`) a study's platform is any CPU with
its baseline, so the plain check then runs on any such CPU.
**Stored results.** A study may keep results computed from its runs that a chapter reads under a
key (``results/ch10b-agents/sb3``: PPO and DQN trained by this code; ``.../audit``: the attack audit
of its agents), each with a ``manifest.json`` whose ``key`` holds the code hash and the settings.
After the runs and the sweep, the tool recomputes them and compares them bit for bit (the models'
weight digests, the audit's every value); ``--stamp`` moves their keys to this code, ``--replace``
writes them afresh.
A study that keeps only policy files (``results/canonical``: ``policy.pt``, the kept snapshot
without its critic) is retrained from the config and seed in them, and the retrain's kept actor is
compared with the policy's; ``--units`` picks a sample of its runs (each is minutes of CPU).

**A committed sweep.** A study may also keep the robustness sweep of its runs (``sweep/``: the
sweep's ``config.json``, and ``results.csv``, ``sweep.json`` and ``manifest.json`` as written by
:func:`~trustnav_core.experiments.sweep.run_sweep`); chapter 10b reads its rows instead of
evaluating the agents again while ``sweep.json`` records the code running now (the sweep's own
rule for reusing rows). The sweep's rows are keyed on the code like the runs, so the tool checks
it with them: after the runs are equal it re-runs the sweep from ``config.json`` on the committed
checkpoints (``--jobs`` processes) and compares every row, every column but ``wall_s``, bit for
bit; ``--stamp`` then moves the sweep's hash too and ``--replace`` writes the re-run in its place.
``--sweeps-only`` does only this part, for runs whose manifest already records this code (with
``--replace WHY`` it writes a study's sweep afresh: how one is made).
Exit status: 0 all equal, 1 a difference, 2 not verifiable here.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import datetime
import json
import os
import pathlib
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
DEFAULT_STUDIES = ("book-agents", "ch10b-agents")


# Trains the run of a committed checkpoint.pt (argv[1]) into argv[2] with the trustnav_core under
# argv[3]: run as a subprocess, so that REV's code and this code never share a process.
_TRAIN = """
import pathlib, sys, torch
import trustnav_core
assert pathlib.Path(trustnav_core.__file__).is_relative_to(sys.argv[3]), f"imported {trustnav_core.__file__}, not {sys.argv[3]}"
torch.set_num_threads(1)  # as the book's kernels and the studies' workers
from trustnav_core.agents import TrainConfig, train
from trustnav_core.agents.checkpoint import checkpoint_file, load_checkpoint
c = load_checkpoint(checkpoint_file(sys.argv[1]))  # a run's checkpoint.pt, or a committed study's policy.pt
train(c["agent"], TrainConfig.from_dict(c["config"]), c["seed"], sys.argv[2], progress=False)
"""


def _train_with(code_root: pathlib.Path, run: str, out: str) -> None:
    """Retrain committed ``run`` into ``out`` with the ``trustnav_core`` under ``code_root``."""
    env = {**os.environ, "PYTHONPATH": str(code_root), "OMP_NUM_THREADS": "1"}
    subprocess.run([sys.executable, "-c", _TRAIN, str(pathlib.Path(run)), out, str(code_root)],
                   cwd=code_root, env=env, check=True)


def verify_run(run: str, against: str | None = None, keep: str | None = None) -> tuple[str, list[str], float]:
    """Retrain ``run`` (a committed run directory) and list what differs from it (empty: bit for
    bit); with ``against`` (a worktree of the code that trained it), retrain it with that code too
    and list what differs between the two retrains. ``keep``: a folder to keep the retrains in."""
    import shutil

    from trustnav_core.agents.runfiles import run_differences

    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        _train_with(ROOT, run, f"{tmp}/now")
        if against is None:
            diffs = run_differences(f"{tmp}/now", run)
        else:
            _train_with(pathlib.Path(against), run, f"{tmp}/before")
            diffs = run_differences(f"{tmp}/now", f"{tmp}/before")
        if keep is not None:
            for which in ("now", "before") if against else ("now",):
                shutil.copytree(f"{tmp}/{which}", pathlib.Path(keep) / which / pathlib.Path(run).name, dirs_exist_ok=True)
        return run, diffs, time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("studies", nargs="*", default=list(DEFAULT_STUDIES), help="folders under results/")
    parser.add_argument("--jobs", type=int, default=2, help="runs retrained side by side (one torch thread each)")
    parser.add_argument("--stamp", action="store_true", help="if all are equal, record this code's hash in the manifests")
    parser.add_argument("--against", metavar="REV", help="off the studies' platform: the git revision of the code that "
                        "trained them; each run is trained by it and by this code, and the two are compared")
    parser.add_argument("--keep", metavar="DIR", help="keep the retrained runs in DIR/now and DIR/before")
    parser.add_argument("--units", nargs="+", metavar="RUN", help="only these runs (e.g. trust-nav-seed0): a study of "
                        "80 units (results/canonical, policy files) is verified by a sample")
    parser.add_argument("--replace", metavar="WHY", help="retrain every run here and put the retrain in place of the "
                        "committed files (any platform), with a manifest of this code, platform and mode; WHY goes "
                        "into its 'retrained' note")
    parser.add_argument("--sweeps-only", action="store_true", help="only the studies' committed sweeps: re-run and "
                        "compare (--stamp: move their hash; --replace WHY: write them afresh); the runs must be this code's")
    args = parser.parse_args(argv)
    if args.stamp and args.units:
        parser.error("--stamp moves a manifest for all of its runs; it cannot follow from a sample (--units)")
    if args.sweeps_only:
        return sweeps_only(args.studies, args.jobs, stamp=args.stamp, replace_why=args.replace)
    if args.replace:
        status = replace(args.studies, args.jobs, args.replace)
        for study in args.studies if status == 0 else []:
            if sweep_config(ROOT / "results" / study) is not None:
                write_sweep(ROOT / "results" / study, args.jobs, args.replace)
            for sub in STORED_RESULTS:
                if (ROOT / "results" / study / sub / "manifest.json").is_file():
                    write_stored(ROOT / "results" / study / sub, args.replace)
        return status

    from trustnav_core.manifest import (git_commit, platform_fingerprint, read_manifest, same_platform,
                                                    source_hash)

    runs, manifests = [], {}
    for study in args.studies:
        folder = ROOT / "results" / study
        # a study committed in parts keeps its training provenance in manifest-training.json
        training = folder / "manifest-training.json"
        manifests[study] = read_manifest(training if training.is_file() else folder / "manifest.json")
        if not same_platform(manifests[study]) and not args.against:
            print(f"{study}: trained on another platform ({manifests[study]['platform'].get('cpu')}); "
                  "a retrain here cannot be expected to be bit for bit — nothing verified "
                  "(--against REV runs the differential check instead)")
            return 2
        runs += [str(p.parent) for p in sorted((folder / "runs").glob("*/checkpoint.pt"))]
        runs += [str(p.parent) for p in sorted((folder / "runs").glob("*/policy.pt")) if not (p.parent / "checkpoint.pt").is_file()]
    if args.units:
        runs = [r for r in runs if pathlib.Path(r).name in set(args.units)]
    if not runs:
        print("no committed run with a checkpoint.pt in", ", ".join(args.studies))
        return 2
    code = source_hash()
    with tempfile.TemporaryDirectory() as tmp:
        before = None
        if args.against:
            before = pathlib.Path(tmp) / "before"
            args.against = subprocess.run(["git", "rev-parse", "--verify", f"{args.against}^{{commit}}"], cwd=ROOT,
                                          check=True, capture_output=True, text=True).stdout.strip()
            subprocess.run(["git", "worktree", "add", "--detach", str(before), args.against], cwd=ROOT, check=True,
                           capture_output=True)
        try:
            if before is not None and {m.get("source_sha256") for m in manifests.values()} != {source_hash(before)}:
                print(f"{args.against} has the code {source_hash(before)}, the manifests record "
                      f"{sorted(str(m.get('source_sha256')) for m in manifests.values())}: not the code that trained them "
                      "— nothing verified")
                return 2
            status, failed = _verify(runs, code, args.jobs, before, args.keep)
        finally:
            if before is not None:
                subprocess.run(["git", "worktree", "remove", "--force", str(before)], cwd=ROOT)
    if status:
        return status
    sweeps = []
    for study in args.studies:  # the runs are what this code trains: is the sweep over them what it evaluates?
        folder = ROOT / "results" / study
        if sweep_config(folder) is None:
            continue
        if not same_platform(read_manifest(folder / SWEEP / "manifest.json")):
            print(f"  {study}/{SWEEP}: made on another platform, not re-run here; it is not stamped (the chapter "
                  "evaluates its agents itself until it is)")
            continue
        diffs, wall = verify_sweep(folder, args.jobs)
        print(f"  {study}/{SWEEP}: {'equal' if not diffs else 'DIFFERS: ' + '; '.join(diffs[:10])} ({wall:.0f} s)", flush=True)
        if diffs:
            print(f"{len(diffs)} differences: the committed sweep is not what this code evaluates — nothing stamped "
                  "(--replace WHY rewrites it)")
            return 1
        sweeps.append(folder)
    stored = []
    for study in args.studies:
        for sub in STORED_RESULTS:
            folder = ROOT / "results" / study / sub
            if not (folder / "manifest.json").is_file():
                continue
            if not same_platform(read_manifest(folder / "manifest.json")):
                print(f"  {study}/{sub}: made on another platform, not recomputed here; not stamped")
                continue
            t0 = time.perf_counter()
            diffs = stored_differences(folder)
            print(f"  {study}/{sub}: {'equal' if not diffs else 'DIFFERS: ' + '; '.join(diffs[:10])} "
                  f"({time.perf_counter() - t0:.0f} s)", flush=True)
            if diffs:
                print(f"the stored {sub} of {study} is not what this code computes — nothing stamped (--replace WHY rewrites it)")
                return 1
            stored.append(folder)
    if args.stamp:
        commit = git_commit()
        how = ("its runs with a checkpoint.pt retrained bit for bit" if before is None else
               f"differential check on {platform_fingerprint()['cpu']} (not this study's platform): each run with a "
               f"checkpoint.pt trained by the code at {args.against[:10]} and by this code, the two bit for bit equal")
        for study, manifest in manifests.items():
            if manifest.get("source_sha256") == code:
                continue
            note_move(manifest, "moved", manifest.get("source_sha256"), code, commit, how)
            manifest["source_sha256"] = code
            (ROOT / "results" / study / "manifest.json").write_text(json.dumps(manifest, indent=2, sort_keys=True, default=str) + "\n")
            print(f"{study}: manifest stamped with {code}")
        for folder in sweeps:
            stamp_sweep(folder, how)
        for folder in stored:
            stamp_stored(folder, how)
    return 0


RUN_FILES = ("run.json", "config.json", "metrics.csv", "validation.csv", "checkpoint.pt", "best.pt", "tiebreak.csv", "tied")


def replace(studies: list[str], jobs: int, why: str) -> int:
    """Retrain every run of ``studies`` that keeps a ``checkpoint.pt`` and put the retrain in its place;
    rewrite each manifest's commit, code hash, platform, mode and wall times (its configs, command
    and note stay: the same runs, trained again)."""
    import shutil

    from trustnav_core import reproducible
    from trustnav_core.manifest import git_commit, platform_fingerprint, read_manifest, source_hash

    if not reproducible.status()["on"]:
        print("not in the reproducibility mode: a replacement here would be reproducible on this CPU only — nothing done")
        return 2
    code, commit, today = source_hash(), git_commit(), datetime.date.today().isoformat()
    for study in studies:
        folder = ROOT / "results" / study
        manifest = read_manifest(folder / "manifest.json")
        runs = [str(p.parent) for p in sorted((folder / "runs").glob("*/checkpoint.pt"))]
        with tempfile.TemporaryDirectory() as tmp:
            walls = {}
            with concurrent.futures.ProcessPoolExecutor(jobs) as pool:
                for run, diffs, wall in pool.map(verify_run, runs, [None] * len(runs), [tmp] * len(runs)):
                    name = pathlib.Path(run).name
                    walls[name] = round(wall, 1)
                    print(f"  {study}/{name}: retrained ({wall:.0f} s), {'equal' if not diffs else 'differs in ' + ', '.join(diffs)}",
                          flush=True)
            for run in runs:
                new = pathlib.Path(tmp) / "now" / pathlib.Path(run).name
                for name in RUN_FILES:
                    old = pathlib.Path(run) / name
                    if old.is_dir():
                        shutil.rmtree(old)
                    elif old.exists():
                        old.unlink()
                    if (new / name).is_dir():
                        shutil.copytree(new / name, old)
                    elif (new / name).exists():
                        shutil.copy2(new / name, old)
        manifest.update({"commit": commit["commit"], "dirty": commit["dirty"], "source_sha256": code,
                         "platform": {**platform_fingerprint(), "torch_threads": 1}, "reproducible": reproducible.status(),
                         "wall_s_per_run": walls, "wall_s": round(sum(walls.values()), 1),
                         "retrained": f"{today}: every run retrained by tools/verify_committed_runs.py --replace at "
                                      f"{str(commit['commit'])[:10]} (code {code}): {why}"})
        manifest.pop("source_sha256_note", None)
        (folder / "manifest.json").write_text(json.dumps(manifest, indent=2, sort_keys=True, default=str) + "\n")
        print(f"{study}: {len(runs)} runs replaced, manifest rewritten")
    return 0


SWEEP = "sweep"  # a study's committed robustness sweep over its runs: results/<study>/sweep
SWEEP_FILES = ("results.csv", "sweep.json")  # what run_sweep writes (config.json is the input, manifest.json the record)


def sweep_config(folder: pathlib.Path):
    """The :class:`~trustnav_core.experiments.sweep.SweepConfig` of ``folder/sweep/config.json``, or None."""
    path = pathlib.Path(folder) / SWEEP / "config.json"
    if not path.is_file():
        return None
    from trustnav_core.experiments.sweep import SweepConfig

    return SweepConfig(**json.loads(path.read_text()))


def run_committed_sweep(folder: pathlib.Path, out: pathlib.Path, jobs: int):
    """The sweep of ``folder/sweep/config.json`` over the committed runs ``folder/runs``, run afresh
    into ``out`` (``jobs`` processes; the engine does not change a row): its rows as a DataFrame."""
    from trustnav_core.experiments.sweep import checkpoint_paths, run_sweep

    config = sweep_config(folder)
    checkpoints = checkpoint_paths(pathlib.Path(folder) / "runs", config.agents, config.seeds)
    return run_sweep(config, checkpoints, out, engine="local" if jobs > 1 else "serial", workers=max(1, jobs),
                     progress=False)


def sweep_differences(new, old) -> list[str]:
    """What differs between two sweeps' rows (DataFrames): missing or extra rows, and every
    (row, column) whose value is not the same — all columns but ``wall_s``, NaN equal to NaN."""
    import pandas as pd

    from trustnav_core.experiments.sweep import KEY_COLUMNS, RESULT_COLUMNS

    key = list(KEY_COLUMNS)
    a, b = new.set_index(key).sort_index(), old.set_index(key).sort_index()
    if not a.index.equals(b.index):
        return [f"rows: {len(a.index.difference(b.index))} new only, {len(b.index.difference(a.index))} committed only"]
    diffs = []
    for col in (c for c in RESULT_COLUMNS if c not in KEY_COLUMNS and c != "wall_s"):
        x, y = a[col].to_numpy(), b[col].to_numpy()
        same = (x == y) | (pd.isna(x) & pd.isna(y))
        diffs += [f"{' '.join(map(str, k))}: {col} {u!r} now, {v!r} committed"
                  for k, u, v, ok in zip(a.index, x, y, same) if not ok]
    return diffs


def verify_sweep(folder: pathlib.Path, jobs: int) -> tuple[list[str], float]:
    """Re-run ``folder``'s committed sweep here and list what differs from its rows (empty: bit for bit)."""
    import pandas as pd

    from trustnav_core.experiments.sweep import RESULT_COLUMNS, read_results

    t0 = time.perf_counter()
    old = pd.DataFrame(read_results(pathlib.Path(folder) / SWEEP / "results.csv"), columns=list(RESULT_COLUMNS))
    with tempfile.TemporaryDirectory() as tmp:
        new = run_committed_sweep(folder, pathlib.Path(tmp) / SWEEP, jobs)
    return sweep_differences(new, old), time.perf_counter() - t0


def write_sweep(folder: pathlib.Path, jobs: int, why: str) -> None:
    """Run ``folder``'s sweep afresh from its ``config.json`` and put its files in place, with a
    manifest of this code, platform and mode."""
    import shutil
    from dataclasses import asdict

    from trustnav_core.manifest import write_manifest

    folder = pathlib.Path(folder)
    config = sweep_config(folder)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        df = run_committed_sweep(folder, pathlib.Path(tmp) / SWEEP, jobs)
        for name in SWEEP_FILES:
            shutil.copy2(pathlib.Path(tmp) / SWEEP / name, folder / SWEEP / name)
    wall = time.perf_counter() - t0
    write_manifest(folder / SWEEP / "manifest.json", threads=1, wall_s=wall, configs={"sweep": asdict(config)},
                   command=f"python tools/verify_committed_runs.py {folder.name} --sweeps-only --replace WHY",
                   extra={"rows": len(df), "written": f"{datetime.date.today().isoformat()}: {why}"})
    print(f"{folder.name}/{SWEEP}: {len(df)} rows written ({wall:.0f} s)", flush=True)


def note_move(manifest: dict, what: str, old: str | None, code: str, commit: dict, how: str) -> None:
    """Append the dated note of a hash move (``what`` from ``old`` to ``code``, how it was verified)
    to ``manifest["source_sha256_note"]``: one wording for the runs, the sweeps and the stored results."""
    dirty = " (uncommitted changes)" if commit["dirty"] else ""
    note = (f"{datetime.date.today().isoformat()}: {what} from {old} to {code} by tools/verify_committed_runs.py "
            f"at {str(commit['commit'])[:10]}{dirty}: {how}")
    manifest["source_sha256_note"] = "; ".join(filter(None, [manifest.get("source_sha256_note"), note]))


def stamp_sweep(folder: pathlib.Path, how: str) -> None:
    """Record this code's hash in ``folder``'s sweep (``sweep.json``, which the sweep reuses rows by,
    and its manifest), with a dated note of how it was verified."""
    from trustnav_core.manifest import git_commit, source_hash

    code, commit = source_hash(), git_commit()
    sweep_json, manifest_path = pathlib.Path(folder) / SWEEP / "sweep.json", pathlib.Path(folder) / SWEEP / "manifest.json"
    meta, manifest = json.loads(sweep_json.read_text()), json.loads(manifest_path.read_text())
    if meta.get("source_sha256") == code and manifest.get("source_sha256") == code:
        return
    note_move(manifest, "moved", meta.get("source_sha256"), code, commit, f"{how}; its rows re-run bit for bit")
    meta["source_sha256"] = manifest["source_sha256"] = code
    sweep_json.write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")
    manifest_path.write_text(json.dumps(manifest, indent=2, sort_keys=True, default=str) + "\n")
    print(f"{pathlib.Path(folder).name}/{SWEEP}: stamped with {code}")


STORED_RESULTS = ("sb3", "audit")  # results/<study>/<name>: computed from the runs, read by a chapter under a key


def _stored_agents(folder: pathlib.Path, key: dict) -> dict:
    """The study's committed agents an audit key names, loaded from ``<study>/runs/<agent>-seed0``."""
    from trustnav_core.agents import load_agent

    return {name: load_agent(folder.parent / "runs" / f"{name}-seed0") for name in key["order"]}


def _recompute(folder: pathlib.Path, out: pathlib.Path, why: str = "") -> dict:
    """Recompute the stored result ``folder`` from its manifest's key into ``out``; its new manifest."""
    from trustnav_core.agents.sb3 import store_sb3
    from trustnav_core.experiments.evaluate import store_audit
    from trustnav_core.manifest import read_manifest

    key = read_manifest(folder / "manifest.json")["key"]
    command = f"python tools/verify_committed_runs.py {folder.parent.name} --replace WHY"
    if key["computation"] == "train_sb3":
        return store_sb3(out, key["algos"], key["total_steps"], key["seed"], key["preset"], command=command)
    if key["computation"] == "audit_agents":
        return store_audit(out, _stored_agents(folder, key), command=command, **key["config"])
    raise ValueError(f"{folder}: unknown stored computation {key['computation']!r}")


def stored_differences(folder: pathlib.Path) -> list[str]:
    """Recompute a stored result here and list what differs from it (empty: bit for bit): the
    models' weight digests, or every value of the audit's rows."""
    import pandas as pd

    from trustnav_core.experiments.evaluate import AUDIT_FLOATS
    from trustnav_core.manifest import read_manifest

    old = read_manifest(folder / "manifest.json")
    with tempfile.TemporaryDirectory() as tmp:
        new = _recompute(folder, pathlib.Path(tmp))
        if old["key"]["computation"] == "train_sb3":
            return [f"{algo}: weights {new['state_digests'][algo]} now, {digest} stored"
                    for algo, digest in old["state_digests"].items() if new["state_digests"][algo] != digest]
        a = pd.read_csv(pathlib.Path(tmp) / "audit.csv", dtype=AUDIT_FLOATS)
        b = pd.read_csv(folder / "audit.csv", dtype=AUDIT_FLOATS)
    if a.shape != b.shape or list(a.columns) != list(b.columns):
        return [f"audit.csv: shape {a.shape} now, {b.shape} stored"]
    return [f"audit row {i}: {c} {a.at[i, c]!r} now, {b.at[i, c]!r} stored"
            for c in a.columns for i in a.index if a.at[i, c] != b.at[i, c]]


def write_stored(folder: pathlib.Path, why: str) -> None:
    """Recompute a stored result and put it in place, its manifest noting ``why``."""
    import shutil

    with tempfile.TemporaryDirectory() as tmp:
        manifest = _recompute(folder, pathlib.Path(tmp))
        manifest["written"] = f"{datetime.date.today().isoformat()}: {why}"
        (pathlib.Path(tmp) / "manifest.json").write_text(json.dumps(manifest, indent=2, sort_keys=True, default=str) + "\n")
        for path in pathlib.Path(tmp).iterdir():
            shutil.copy2(path, folder / path.name)
    print(f"{folder.parent.name}/{folder.name}: written afresh", flush=True)


def stamp_stored(folder: pathlib.Path, how: str) -> None:
    """Move a stored result's key to this code (its recomputation was equal), with a dated note."""
    from trustnav_core.manifest import git_commit, read_manifest, source_hash

    code, commit = source_hash(), git_commit()
    manifest = read_manifest(folder / "manifest.json")
    if manifest["key"].get("source_sha256") == code:
        return
    note_move(manifest, "key moved", manifest["key"].get("source_sha256"), code, commit, f"{how}; recomputed bit for bit")
    manifest["key"]["source_sha256"] = manifest["source_sha256"] = code
    (folder / "manifest.json").write_text(json.dumps(manifest, indent=2, sort_keys=True, default=str) + "\n")
    print(f"{folder.parent.name}/{folder.name}: stamped with {code}")


def sweeps_only(studies: list[str], jobs: int, stamp: bool = False, replace_why: str | None = None) -> int:
    """``--sweeps-only``: each study's committed sweep re-run and compared (``stamp``: its hash moved
    if equal) or, with ``replace_why``, written afresh. The study's runs must be this code's."""
    from trustnav_core.manifest import read_manifest, same_platform, source_hash

    code = source_hash()
    folders = [ROOT / "results" / s for s in studies if sweep_config(ROOT / "results" / s) is not None]
    if not folders:
        print("no committed sweep (sweep/config.json) in", ", ".join(studies))
        return 2
    for folder in folders:
        manifest = read_manifest(folder / "manifest.json")
        if manifest.get("source_sha256") != code:
            print(f"{folder.name}: its runs are recorded for the code {manifest.get('source_sha256')}, not {code}: "
                  "verify (and stamp) the runs first")
            return 2
        if replace_why:
            write_sweep(folder, jobs, replace_why)
            continue
        if (folder / SWEEP / "manifest.json").is_file() and not same_platform(read_manifest(folder / SWEEP / "manifest.json")):
            print(f"{folder.name}/{SWEEP}: made on another platform: a re-run here cannot be expected to be bit for bit")
            return 2
        diffs, wall = verify_sweep(folder, jobs)
        print(f"  {folder.relative_to(ROOT)}/{SWEEP}: {'equal' if not diffs else 'DIFFERS: ' + '; '.join(diffs[:10])} ({wall:.0f} s)",
              flush=True)
        if diffs:
            return 1
        if stamp:
            stamp_sweep(folder, "its runs already this code's")
    return 0


def _verify(runs: list[str], code: str, jobs: int, before: pathlib.Path | None, keep: str | None) -> tuple[int, list[str]]:
    """Retrain ``runs`` (``jobs`` at a time); 0 if every one is equal (to its committed files, or
    with ``before`` to its retrain by that code), else 1."""
    from trustnav_core.manifest import source_hash

    what = "with the code" if before is None else f"with the code {source_hash(before)} and with"
    print(f"retraining {len(runs)} runs {what} {code} ({jobs} at a time)", flush=True)
    failed = []
    with concurrent.futures.ProcessPoolExecutor(jobs) as pool:
        for run, diffs, wall in pool.map(verify_run, runs, [None if before is None else str(before)] * len(runs),
                                           [keep] * len(runs)):
            print(f"  {pathlib.Path(run).relative_to(ROOT)}: {'equal' if not diffs else 'DIFFERS in ' + ', '.join(diffs)} "
                  f"({wall:.0f} s)", flush=True)
            failed += [run] if diffs else []
    if failed:
        print(f"{len(failed)} of {len(runs)} runs differ: "
              + ("the committed runs are not what this code trains" if before is None else "this code does not train what that code did"))
        return 1, failed
    print(f"all {len(runs)} runs equal bit for bit")
    return 0, failed


if __name__ == "__main__":
    sys.exit(main())
