"""Trained agents the book and the experiments share: where they live, and train-if-missing.

:func:`ensure_trained` loads a finished run, resumes an interrupted one (or continues a finished one
under a larger step budget), or trains it — so a
chapter that needs the teaching agents trains them once per checkout and reads them afterwards
(book chapters 7–10b). Given a committed run of a study (``results/<study>/runs/<agent>-seed<k>``),
it reuses that run instead of training when the study's manifest says the code running now trained
it with the same config and seed — the same key as a cache — and ``TRUSTNAV_LIVE=1`` trains anyway.
"""

from __future__ import annotations

import functools
import json
import os
import pathlib
import shutil

from trustnav_core.agents.checkpoint import CheckpointError, load_agent, load_checkpoint
from trustnav_core.agents.runfiles import config_diff, is_extension, resolve_config
from trustnav_core.agents.training import train
from trustnav_core.records import RECORD, RecordError, folder_lock, read_record

__all__ = ["default_runs_dir", "run_dir", "committed_run", "ensure_trained", "reused_from", "LIVE_ENV"]

REUSED = "reused.json"  # written into a run directory filled from a committed run: where from, which code
RUN_FILES = ("checkpoint.pt", "metrics.csv", "validation.csv", "config.json", "replay.npz", "best.pt", "tiebreak.csv",
             RECORD, REUSED)
LIVE_ENV = "TRUSTNAV_LIVE"  # "1": train even where a committed run could be reused (and retrain a reused one)


def default_runs_dir(preset: str) -> pathlib.Path:
    """Where the book keeps its trained agents: ``<checkout>/_build/trustnav_runs/<preset>``
    (``$TRUSTNAV_RUNS/<preset>`` if that variable is set)."""
    root = os.environ.get("TRUSTNAV_RUNS")
    base = pathlib.Path(root) if root else pathlib.Path(__file__).resolve().parents[2] / "_build" / "trustnav_runs"
    return base / preset


def run_dir(agent: str, preset: str, seed: int) -> pathlib.Path:
    """``default_runs_dir(preset) / f"{agent}-seed{seed}"`` — the run directory of one trained agent."""
    return default_runs_dir(preset) / f"{agent}-seed{seed}"


def committed_run(study: str, agent: str, seed: int) -> pathlib.Path:
    """``<checkout>/results/<study>/runs/<agent>-seed<seed>``: a run a committed study kept, for
    ``ensure_trained(..., committed=...)`` (it may not exist: then nothing is reused)."""
    return pathlib.Path(__file__).resolve().parents[2] / "results" / study / "runs" / f"{agent}-seed{seed}"


def ensure_trained(agent: str, preset, seed: int, out_dir, *, overrides: dict | None = None,
                   progress: bool = False, on_mismatch: str = "error", committed=None):
    """The agent trained with (agent, preset, seed) in ``out_dir``: loaded if finished, resumed if
    interrupted, trained otherwise. Never downloads anything.

    ``on_mismatch``: what to do when ``out_dir`` holds a run with another config (or one an older
    training loop wrote) — ``"error"`` (default) or ``"retrain"`` (delete that run's files and train
    afresh; the book's build cache). ``committed``: a committed run directory
    (``results/<study>/runs/<agent>-seed<k>``, its study's ``manifest.json`` two levels up) to copy
    into an empty ``out_dir`` instead of training, if it is a finished run of this agent, seed and
    config and the manifest's ``source_sha256`` is the code running now (:func:`reused_from` then
    says so); otherwise, or with ``TRUSTNAV_LIVE=1``, it trains. Returns the frozen agent (its best
    validated snapshot).
    """
    if on_mismatch not in ("error", "retrain"):
        raise ValueError(f"on_mismatch must be 'error' or 'retrain', got {on_mismatch!r}")
    out = pathlib.Path(out_dir)
    cfg = resolve_config(agent, preset, overrides)
    with folder_lock(out, wait=True):  # two chapters executed side by side may ask for the same agent: one waits
        live = os.environ.get(LIVE_ENV) == "1"
        reused = reused_from(out)
        if reused is not None and (live or reused["source_sha256"] != _code()):  # a live run is asked for, or the code changed
            for name in RUN_FILES:
                (out / name).unlink(missing_ok=True)
        if committed is not None and not live and (not (out / "checkpoint.pt").exists()
                                                   or (on_mismatch == "retrain" and not _finished_run_of(out, agent, cfg, seed))):
            # nothing here, or (the book's cache) a run of an older config or an unfinished one: a
            # committed run of this config replaces it rather than a retrain
            _reuse(pathlib.Path(committed), out, agent, cfg, seed)
        return _load_or_train(agent, cfg, seed, out, progress, on_mismatch)


def reused_from(out_dir) -> dict | None:
    """``{"committed": path, "source_sha256": hash}`` if ``out_dir`` was filled from a committed run
    by :func:`ensure_trained`, else ``None`` (trained here, or no run)."""
    path = pathlib.Path(out_dir) / REUSED
    return json.loads(path.read_text()) if path.is_file() else None


@functools.lru_cache(maxsize=1)
def _code() -> str:
    """This checkout's code hash, once per process (hashing every module's syntax tree takes ≈ 0.4 s)."""
    from trustnav_core.experiments.manifest import source_hash

    return source_hash()


def _reuse(committed: pathlib.Path, out: pathlib.Path, agent: str, cfg, seed: int) -> bool:
    """Copy ``committed`` into ``out`` if it is what training here would produce (see ensure_trained)."""
    from trustnav_core.experiments.manifest import read_manifest

    manifest = committed.parent.parent / "manifest.json"
    if not (committed / "checkpoint.pt").is_file() or not manifest.is_file():
        return False
    try:
        code = read_manifest(manifest).get("source_sha256")
    except (ValueError, AttributeError) as err:  # not JSON, or not an object
        raise RecordError(f"{manifest} is not a readable manifest ({type(err).__name__}: {err}); "
                          "restore it from git") from None
    if code != _code():
        return False
    try:
        ckpt = load_checkpoint(committed / "checkpoint.pt")
    except CheckpointError:
        return False
    if not _is_finished(ckpt, agent, cfg, seed):
        return False
    out.mkdir(parents=True, exist_ok=True)
    for name in RUN_FILES:
        (out / name).unlink(missing_ok=True)  # what a local run left must not mix with the copy
        if (committed / name).is_file():
            shutil.copyfile(committed / name, out / name)
    (out / REUSED).write_text(json.dumps({"committed": str(committed), "source_sha256": code}) + "\n")
    return True


def _is_finished(ckpt: dict, agent: str, cfg, seed: int) -> bool:
    """Whether checkpoint ``ckpt`` ends a finished run of ``agent`` with config ``cfg`` and ``seed``."""
    return (ckpt["agent"] == agent and ckpt.get("seed") == seed and bool(ckpt.get("finished"))
            and not config_diff(ckpt["config"], cfg.to_dict()))


def _finished_run_of(out: pathlib.Path, agent: str, cfg, seed: int) -> bool:
    try:
        return _is_finished(load_checkpoint(out / "checkpoint.pt"), agent, cfg, seed)
    except CheckpointError:
        return False


def _load_or_train(agent, cfg, seed, out, progress, on_mismatch):
    ckpt_path = out / "checkpoint.pt"
    if ckpt_path.exists():
        try:
            ckpt = load_checkpoint(ckpt_path)
            record = read_record(out)  # None for a run from before run records (or a committed one)
            ours = ckpt["agent"] == agent and ckpt.get("seed") == seed and "runner" in ckpt
            identical = ours and not config_diff(ckpt["config"], cfg.to_dict())
            # code that may go on with it: a resumed or extended run must not mix two codes' episodes
            continuable = record is None or record.get("source_sha256") == _code()
            # the same finished run, or one to go on with: the same config, or a larger step budget
            same = (identical and bool(ckpt.get("finished"))) or (continuable and (identical or (
                ours and is_extension(ckpt["config"], cfg, int(ckpt["env_steps"])))))
        except (CheckpointError, RecordError):
            if on_mismatch == "error":
                raise
            same = identical = False
        if not same:
            if on_mismatch == "error":
                raise CheckpointError(f"{out} holds another run than ({agent}, {cfg.preset}, seed {seed}), or one "
                                      "started by other code; delete it or pass on_mismatch='retrain'")
            _clear(out)
        elif identical and ckpt.get("finished"):
            return load_agent(out)
    try:
        train(agent, cfg, seed, out, resume=True, progress=progress)
    except RecordError:  # leftovers of another run without a checkpoint (run.json says whose)
        if on_mismatch == "error":
            raise
        _clear(out)
        train(agent, cfg, seed, out, resume=True, progress=progress)
    return load_agent(out)


def _clear(out: pathlib.Path) -> None:
    """Delete a run's files from ``out`` (the book's cache retraining another config there)."""
    for name in RUN_FILES:
        (out / name).unlink(missing_ok=True)
    shutil.rmtree(out / "tied", ignore_errors=True)
