"""Retrain the committed runs the book reuses and compare them with the committed files, bit for bit.

``python tools/verify_committed_runs.py [STUDY ...] [--jobs N] [--stamp]``

Chapters 7b–10b reuse a committed run (``ensure_trained(..., committed=...)``) instead of training
it when its study's manifest records the code running now (``source_sha256``). That shortcut is
honest only while the manifest's hash means "this code trains exactly these files". This tool is
how the hash moves to new code: it retrains, in a temporary directory, every run of each STUDY
(default: the two the book reuses) that keeps a ``checkpoint.pt``, from the config and seed in that
run's files, and compares the training metrics (all columns but ``wall_s``), the validation rows
and the saved weights (``checkpoint.pt``, ``best.pt``) with the committed ones. Only on the study's
own platform can they be equal, so it refuses to run elsewhere. With ``--stamp``, and only if every
run is equal, it writes the current ``source_sha256`` into each manifest with a dated note.
Exit status: 0 all equal, 1 a difference, 2 not verifiable here.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import datetime
import json
import pathlib
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
DEFAULT_STUDIES = ("competence-teaching", "ch10b-agents")


def verify_run(run: str) -> tuple[str, list[str], float]:
    """Retrain ``run`` (a committed run directory) and list what differs (empty: bit for bit)."""
    import torch

    torch.set_num_threads(1)  # as the book's kernels and the studies' workers
    from trustnav_core.agents import TrainConfig, train
    from trustnav_core.agents.checkpoint import load_checkpoint
    from trustnav_core.agents.runfiles import run_differences

    ckpt = load_checkpoint(pathlib.Path(run) / "checkpoint.pt")
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        train(ckpt["agent"], TrainConfig.from_dict(ckpt["config"]), ckpt["seed"], tmp, progress=False)
        wall = time.perf_counter() - t0
        return run, run_differences(tmp, run), wall


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("studies", nargs="*", default=list(DEFAULT_STUDIES), help="folders under results/")
    parser.add_argument("--jobs", type=int, default=2, help="runs retrained side by side (one torch thread each)")
    parser.add_argument("--stamp", action="store_true", help="if all are equal, record this code's hash in the manifests")
    args = parser.parse_args(argv)

    from trustnav_core.experiments.manifest import git_commit, read_manifest, same_platform, source_hash

    runs, manifests = [], {}
    for study in args.studies:
        folder = ROOT / "results" / study
        manifests[study] = read_manifest(folder / "manifest.json")
        if not same_platform(manifests[study]):
            print(f"{study}: trained on another platform ({manifests[study]['platform'].get('cpu')}); "
                  "a retrain here cannot be expected to be bit for bit — nothing verified")
            return 2
        runs += [str(p.parent) for p in sorted((folder / "runs").glob("*/checkpoint.pt"))]
    if not runs:
        print("no committed run with a checkpoint.pt in", ", ".join(args.studies))
        return 2
    code = source_hash()
    print(f"retraining {len(runs)} runs with the code {code} ({args.jobs} at a time)")
    failed = []
    with concurrent.futures.ProcessPoolExecutor(args.jobs) as pool:
        for run, diffs, wall in pool.map(verify_run, runs):
            print(f"  {pathlib.Path(run).relative_to(ROOT)}: {'equal' if not diffs else 'DIFFERS in ' + ', '.join(diffs)} "
                  f"({wall:.0f} s)", flush=True)
            failed += [run] if diffs else []
    if failed:
        print(f"{len(failed)} of {len(runs)} runs differ: the committed runs are not what this code trains")
        return 1
    print(f"all {len(runs)} runs equal bit for bit")
    if args.stamp:
        commit = git_commit()
        today = datetime.date.today().isoformat()
        for study, manifest in manifests.items():
            if manifest.get("source_sha256") == code:
                continue
            note = (f"{today}: moved from {manifest.get('source_sha256')} to {code} by tools/verify_committed_runs.py "
                    f"at {str(commit['commit'])[:10]}{' (uncommitted changes)' if commit['dirty'] else ''}: "
                    "its runs with a checkpoint.pt retrained bit for bit")
            manifest["source_sha256"] = code
            manifest["source_sha256_note"] = "; ".join(filter(None, [manifest.get("source_sha256_note"), note]))
            (ROOT / "results" / study / "manifest.json").write_text(json.dumps(manifest, indent=2, sort_keys=True, default=str) + "\n")
            print(f"{study}: manifest stamped with {code}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
