"""Running conditions over checkpoints: trained agents, where work units run, the robustness sweep
(§4.2, §4.3) and its per-frame traces (book chapters 7–10b).

**Trained agents** (:func:`ensure_trained`): loads a finished run, resumes an interrupted one (or
continues a finished one under a larger step budget), or trains it — so a chapter that needs the
teaching agents trains them once per checkout and reads them afterwards. Given a committed run of
a study (``results/<study>/runs/<agent>-seed<k>``), it reuses that run instead of training when
the study's manifest says the code running now trained it with the same config and seed — the
same key as a cache — and ``TRUSTNAV_LIVE=1`` trains anyway.

**Engines** (:data:`ENGINES`): an engine maps a picklable module-level function over a list of
picklable tasks and yields ``(task, result)`` pairs as they finish (in any order). The sweep, the
competence gate and ``reproduce`` only talk to this interface, so another backend is one class.

- ``"local"`` (default): a ``ProcessPoolExecutor`` of ``workers`` processes started with *spawn*
  (fork after torch has started threads can deadlock), each running torch single-threaded.
- ``"serial"``: in this process, one task after another (tests, ``workers=1``, debugging).
- ``"ray"``: one Ray task per work unit (``num_cpus=1`` each), on the cluster at ``address``
  (``trustnav robustness --engine ray --address HOST:PORT``; the package must be importable on
  every node — ``pip install -r requirements.txt`` there) or, without an address, on a local Ray
  instance started for the sweep with ``workers`` CPUs (default: one per core) and shut down after
  it. Ray is imported only when that engine runs (book chapter 10b, "Paper scale on Ray").

:func:`run_units` maps a unit over its tasks and appends each result's rows as it finishes (the
competence gate's and other resumable experiments' writer); :func:`resume_rows` is its resume.

**The sweep** (:func:`run_sweep`, chapter 9) evaluates every (agent, training seed, perturbation,
level) of a :class:`SweepConfig` on the same evaluation episodes — episode k starts from the same
pose under every condition (seed :data:`EVAL_SEED`), so conditions can be compared pair-wise (the
Wilcoxon test of Fig. 6) — and writes **one tidy file**, ``results.csv``, one row per episode
(:data:`RESULT_COLUMNS`). Work units — up to ``chunk`` (perturbation, level, episode) runs of one
agent and training seed, run in one lockstep by
:func:`~trustnav_core.experiments.evaluate.evaluate_lockstep` so that the network forwards stay
batched while episodes end — run on an engine (local processes by default) with a tqdm progress
bar.

*Resumable.* Each finished episode's row goes at once to its unit's journal (``journal/``), and a
finished unit's rows are appended to ``results.csv`` in one write and flushed to disk; a restarted
sweep folds the journals in, keeps every complete row, drops a torn last line, and runs only the
(agent, training seed, perturbation, level, episode) rows that are missing. Raising ``episodes``
or adding levels or seeds later only adds rows. ``sweep.json`` records what the rows depend on
(evaluation seed, episode length, perturbed part, Gaussian clipping, env, and the SHA-256 of every
checkpoint): a sweep over a retrained agent or with other settings is refused
(``on_mismatch="error"``) or its stale rows are discarded (``"restart"``).

*Traces.* For the conditions of ``trace_conditions`` (none by default) the sweep also keeps every
frame's readings (tr Σ_a, tr Σ_z, H(μ_a), the top-two gap) in ``frames/`` (not for git),
resumable like the journals. An episode whose row exists but whose frames do not (traces asked for
later, or a fresh checkout of a committed ``results.csv``) is re-run for its frames only; its row
is left as it is. The warning analysis (:mod:`~trustnav_core.experiments.uncertainty`; the claims
study's C5, ``results/canonical/PROTOCOL.md``) needs every frame's score and where the episode
ended; per (agent, training seed) the sweep keeps one file

    ``frames/<agent>-seed<seed>.npz``   (``np.savez_compressed``, no pickles)

with E episodes and N = Σ steps frames:

- ``perturbation [E]`` str, ``level [E]`` float64, ``episode [E]`` int64 — the row's key;
- ``steps [E]`` int64, ``collisions [E]`` int64 (1: the last step ended in a collision),
  ``reward [E]`` float64 — the episode's own outcome, from the run that made the frames;
- ``with_row [E]`` bool — False for an episode re-run for its frames only (its row was already in
  ``results.csv``; a sampled policy then drew other samples, so the row and the frames may be two
  trajectories);
- one float32 ``[N]`` array per name of :data:`~trustnav_core.experiments.evaluate.TRACE_SCORES`,
  episodes in the order above, frame t of an episode at ``offset[e] + t`` (:func:`offsets`).

A work unit writes each traced episode as it ends, atomically, to
``frames/partial/<agent>-seed<seed>/``; the sweep folds those into the run's file after the unit
and, for a killed unit, when it restarts (:func:`fold`). Size: 4 float32 a frame, 16 B raw;
measured on the book's seed-1 agents (1,500-step episodes, clean and σ = 0.1), 14.4 B a frame
compressed for Trust-Nav and 5.8 B for Det-Nav (its tr Σ_a ≡ 0 and tr Σ_z NaN compress away): C5's
8 conditions × 20 episodes × 1,500 steps = 240k frames are ≈ 3.4 MB and 1.4 MB per (arm, seed).
"""

from __future__ import annotations

import csv
import functools
import hashlib
import json
import math
import os
import pathlib
import shutil
import time
from dataclasses import asdict, dataclass, field
from typing import Callable, Iterable, Iterator

import numpy as np

from trustnav_core.agents.checkpoint import CheckpointError, load_agent, load_checkpoint
from trustnav_core.agents.runfiles import config_diff, is_extension, resolve_config
from trustnav_core.agents.training import train
from trustnav_core.records import RECORD, RecordError, folder_lock, read_record
from trustnav_core.registry import AGENT_NAMES as KNOWN_AGENTS, PAPER_AGENTS as AGENTS, REGISTRY

__all__ = ["ENGINES", "Engine", "SerialEngine", "LocalEngine", "RayEngine", "get_engine", "default_workers",
           "read_rows", "resume_rows", "run_units", "default_runs_dir", "run_dir", "committed_run",
           "ensure_trained", "reused_from", "LIVE_ENV", "GAUSSIAN_LEVELS", "FGSM_LEVELS", "EVAL_SEED", "AGENTS",
           "BASELINES", "KNOWN_AGENTS", "RESULT_COLUMNS", "KEY_COLUMNS", "SweepConfig", "SWEEP_PRESETS",
           "get_sweep_preset", "SweepMismatchError", "run_sweep", "run_unit", "read_results", "checkpoint_paths",
           "plan_units", "file_sha256", "write_rows", "complete_runs", "PLAN_ORDER", "FRAMES", "PARTIAL", "INDEX",
           "run_name", "write_episode", "fold", "fold_all", "read_frames", "frame_keys", "offsets", "drop_runs"]


# ----------------------------------------------------------- engines: where work units run
def default_workers() -> int:
    """One worker per core this process may use (at least 1)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def _init_worker() -> None:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("MKL_NUM_THREADS", "1")
    import torch

    torch.set_num_threads(1)  # one process per core: no oversubscription


class Engine:
    """Interface: ``map(fn, tasks) -> iterator of (task, fn(task))`` in completion order."""

    name = "engine"
    workers = 1

    def map(self, fn: Callable, tasks: Iterable) -> Iterator:
        raise NotImplementedError


class SerialEngine(Engine):
    """Runs every task in this process, in order."""

    name = "serial"

    def __init__(self, workers: int | None = None):
        self.workers = 1

    def map(self, fn, tasks):
        import torch

        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            for task in tasks:
                yield task, fn(task)
        finally:
            torch.set_num_threads(threads)


class LocalEngine(Engine):
    """``workers`` local processes (spawned); results are yielded as the tasks finish. An exception
    in a task is re-raised here after the pool has been shut down (pending tasks are cancelled)."""

    name = "local"

    def __init__(self, workers: int | None = None):
        workers = default_workers() if workers is None else workers
        if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
            raise ValueError(f"workers must be a positive int, got {workers!r}")
        self.workers = workers

    def map(self, fn, tasks):
        tasks = list(tasks)
        if self.workers == 1 or len(tasks) <= 1:
            yield from SerialEngine().map(fn, tasks)
            return
        import multiprocessing
        from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=min(self.workers, len(tasks)), mp_context=ctx,
                                 initializer=_init_worker) as pool:
            futures = {pool.submit(fn, t): t for t in tasks}
            try:
                pending = set(futures)
                while pending:
                    done, pending = wait(pending, return_when=FIRST_COMPLETED)
                    for fut in done:
                        yield futures[fut], fut.result()
            except BaseException:
                for fut in futures:
                    fut.cancel()
                raise


def _ray_task(fn, task):
    """What a Ray worker runs: torch single-threaded (one task per CPU), then ``fn(task)``."""
    _init_worker()
    return fn(task)


class RayEngine(Engine):
    """Work units as Ray tasks (one CPU each); results are yielded as they finish (``ray.wait``).

    ``address``: a running cluster (``"HOST:PORT"``, ``"auto"``, ``"ray://HOST:10001"``); ``None``
    starts a local instance with ``workers`` CPUs (default one per core), without dashboard, whose
    workers find this checkout through ``PYTHONPATH``; it is shut down when the map ends. An
    exception in a task is re-raised here after the pending tasks are cancelled.
    """

    name = "ray"

    def __init__(self, workers: int | None = None, address: str | None = None):
        workers = default_workers() if workers is None else workers
        if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
            raise ValueError(f"workers must be a positive int, got {workers!r}")
        if address is not None and (not isinstance(address, str) or not address.strip()):
            raise ValueError(f"address must be a Ray address such as 'HOST:6379' or 'auto', got {address!r}")
        self.workers, self.address = workers, address

    @staticmethod
    def _import_ray():
        try:
            import ray
        except ImportError:  # pragma: no cover - ray is in requirements.txt
            raise ImportError("the ray engine needs Ray: pip install 'ray>=2.9' (pinned in requirements.txt)") from None
        return ray

    def _start(self, ray) -> bool:
        """Connect or start; True if this engine started (and so must stop) the instance."""
        if ray.is_initialized():
            return False
        quiet = dict(include_dashboard=False, log_to_driver=False, configure_logging=True, logging_level="ERROR")
        if self.address is not None:
            ray.init(address=self.address, **({} if self.address.startswith("ray://") else quiet))
            return True

        root = str(pathlib.Path(__file__).resolve().parents[2])  # the checkout holding trustnav_core
        paths = [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]
        if root not in paths:
            os.environ["PYTHONPATH"] = os.pathsep.join([root, *paths])  # local workers inherit it
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
        ray.init(num_cpus=self.workers, object_store_memory=200 * 1024 * 1024, **quiet)
        return True

    def map(self, fn, tasks):
        tasks = list(tasks)
        if not tasks:
            return
        ray = self._import_ray()
        started = self._start(ray)
        try:
            remote = ray.remote(num_cpus=1, max_retries=0)(_ray_task)
            refs = {remote.remote(fn, t): t for t in tasks}
            pending = list(refs)
            try:
                while pending:
                    done, pending = ray.wait(pending, num_returns=1)
                    for ref in done:
                        yield refs[ref], ray.get(ref)
            except BaseException:
                for ref in pending:
                    ray.cancel(ref, force=True)
                raise
        finally:
            if started:
                ray.shutdown()


ENGINES: dict[str, type[Engine]] = {"local": LocalEngine, "serial": SerialEngine, "ray": RayEngine}


def get_engine(engine: str | Engine = "local", workers: int | None = None, address: str | None = None) -> Engine:
    """An engine instance from its name in :data:`ENGINES` (or an instance, returned as is).
    ``address`` is the Ray cluster of the ``"ray"`` engine (other engines refuse one)."""
    if isinstance(engine, Engine):
        return engine
    if engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r}; choose one of {sorted(ENGINES)}")
    if engine == "ray":
        return RayEngine(workers, address)
    if address is not None:
        raise ValueError(f"--address is for the ray engine, not {engine!r}")
    return ENGINES[engine](workers)


def read_rows(path, torn_tail: str = "error") -> list[dict]:
    """The rows of a results CSV (typed: int, float or str per column), or ``[]`` when it does not
    exist yet; read strictly (:func:`trustnav_core.records.read_table`: a torn or malformed row is
    a :class:`~trustnav_core.records.RecordError` naming the file and the line)."""
    from trustnav_core.records import read_table

    return read_table(path, missing_ok=True, torn_tail=torn_tail)[1]


def write_rows(path, columns, rows) -> None:
    """Replace the CSV ``path`` by a header of ``columns`` and ``rows`` (dicts) atomically: written to
    ``<name>.tmp`` by :func:`trustnav_core.records.append_rows` (one write, fsynced, checked), then
    renamed over ``path`` — a kill leaves the old file or the new one."""
    from trustnav_core.records import append_rows

    path = pathlib.Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.unlink(missing_ok=True)
    append_rows(tmp, columns, rows)
    os.replace(tmp, path)


def resume_rows(rows_path, episodes_path, key: tuple[str, ...]) -> list[dict]:
    """The rows already in ``rows_path``, for a writer resuming it (it holds the folder's lock): a
    torn last line of either file (a kill during an append) is cut off, and the episode rows of a
    unit killed between its two appends — their ``key`` columns match no row — are dropped, so that
    its re-run does not write them twice."""
    from trustnav_core.records import read_table, repair_tail

    rows_path, episodes_path = pathlib.Path(rows_path), pathlib.Path(episodes_path)
    for path in (rows_path, episodes_path):
        repair_tail(path)
    rows = read_rows(rows_path)
    header, episodes = read_table(episodes_path, missing_ok=True)
    have = {tuple(r[k] for k in key) for r in rows}
    kept = [e for e in episodes if tuple(e[k] for k in key) in have]
    if len(kept) < len(episodes):
        write_rows(episodes_path, header, kept)
    return rows


def run_units(unit: Callable, tasks: list, engine: str | Engine, workers: int | None, *, rows: tuple, episodes: tuple,
              desc: str, postfix: Callable[[dict], str], progress: bool = True,
              on_row: Callable[[dict], None] | None = None) -> Iterator[dict]:
    """Map ``unit`` over ``tasks`` on an engine and append each result as it finishes: its
    ``"_episodes"`` rows to ``episodes = (path, columns)`` first, then the row to ``rows = (path,
    columns)`` — so a row on disk always has its episodes, and a re-run that skips the rows already
    there (a resumable experiment) never duplicates episodes, once the caller has dropped the episodes
    of a unit killed between its two appends (:func:`~trustnav_core.experiments.study.run_competence` does). Each append is
    atomic (:func:`trustnav_core.records.append_rows`). Headers are written when a file is new;
    ``on_row(row)`` sees each row before it is written (e.g. to move a large field elsewhere); a tqdm
    bar ``desc`` shows ``postfix(row)``. Yields the rows in finishing order."""
    from trustnav_core.records import append_rows

    for path, cols in (rows, episodes):
        append_rows(path, cols, [])  # the header of a new file
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(tasks), desc=desc, dynamic_ncols=True)
    try:
        for _, row in get_engine(engine, workers).map(unit, tasks):
            if on_row is not None:
                on_row(row)
            append_rows(episodes[0], episodes[1], row.pop("_episodes"))
            append_rows(rows[0], rows[1], [row])
            if bar is not None:
                bar.update()
                bar.set_postfix(last=postfix(row))
            yield row
    finally:
        if bar is not None:
            bar.close()


# --------------------------------- trained agents: train if missing, reuse a committed run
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
    from trustnav_core.manifest import source_hash

    return source_hash()


def _reuse(committed: pathlib.Path, out: pathlib.Path, agent: str, cfg, seed: int) -> bool:
    """Copy ``committed`` into ``out`` if it is what training here would produce (see ensure_trained)."""
    from trustnav_core.manifest import read_manifest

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


# ----------------------------------------------------------------- the sweep: what it runs
GAUSSIAN_LEVELS = (1e-4, 1e-3, 0.1, 0.2, 0.3, 0.4, 0.5)  # Table 2: random noise std [normalised units]
FGSM_LEVELS = (1e-4, 1e-3, 0.01, 0.05, 0.1)  # Table 2: adversarial ε [normalised units]
EVAL_SEED = 7919  # evaluation seed shared by every condition (episode k: same start everywhere)

BASELINES = tuple(n for n in KNOWN_AGENTS if REGISTRY[n].samples)  # the sampling baselines of chapter 10b
FORMAT = "trustnav-sweep"
VERSION = 1

KEY_COLUMNS = ("agent", "train_seed", "perturbation", "level", "episode")
RESULT_COLUMNS = KEY_COLUMNS + (
    "eval_seed",  # the sweep's evaluation seed
    "env_seed",  # reset seed of this episode (runtime.episode_seed(eval_seed, "test", episode))
    "reward",  # episode return Σ_t r_t (Eq. 10)
    "max_reward",  # peak of the running return max_t Σ_{τ≤t} r_τ
    "max_step_reward",  # largest single-step reward
    "steps",  # episode length
    "collisions",  # 1 if the episode ended in a collision
    "truncated",  # 1 if it reached the step limit
    "forward_fraction",  # share of forward actions
    "distance",  # distance driven [m] (true pose)
    "mean_action_variance",  # mean over the episode's frames of tr Σ_a at the perturbed state [prob²]; BBB and
    # MC dropout: the trace of the unbiased sample covariance of their k probability vectors
    "mean_logit_variance",  # the same of tr Σ_z, the covariance of the logits before the softmax [logit²];
    # NaN where the policy propagates no logit moments (point weights, sampled policies)
    "mean_entropy",  # the same of H(μ_a) = −Σ μ_i ln μ_i, the entropy of the mean action probabilities [nats]
    "mean_snr_db",  # mean over frames of Eq. 20 with the applied (clipped) perturbation [dB]; NaN for none
    "mean_snr_db_nominal",  # the same with the unclipped σn / ε·sign ∇ℓ [dB] (= the applied one for clip=False noise)
    "action_flip_fraction",  # FGSM: share of frames whose action the attack changed; NaN otherwise
    "mean_f_d",  # mean f_D (Eq. 1)
    "wall_s",  # seconds of this episode's unit divided by its episodes (not reproducible)
)
INT_COLUMNS = ("train_seed", "episode", "eval_seed", "env_seed", "steps", "collisions", "truncated")
ADDED_COLUMNS = ("mean_logit_variance", "mean_entropy")  # added to version 1: NaN in files written before them
LEGACY_COLUMNS = (tuple(c for c in RESULT_COLUMNS if c not in ADDED_COLUMNS),)  # earlier headers read_results accepts
STR_COLUMNS = ("agent", "perturbation")


@dataclass(frozen=True)
class SweepConfig:
    """What to sweep. ``preset``: the agents' training preset; ``seeds``: training seeds;
    ``episodes``: evaluation episodes per condition and seed; ``max_steps``: episode length (None:
    the env's 1,500); ``chunk``: (perturbation, level, episode) runs per work unit (one lockstep).
    ``clip``: Gaussian noise clipped to [0, 1] (default, chapter 9) or zero-mean (``False``, the
    paper's additive noise; the attacks clip to the box either way), sweep-wide like ``part``.
    ``trace_conditions``: ``((perturbation, level), ...)``, conditions of this sweep whose every
    frame's readings are kept in ``frames/`` (the warning analysis, C5); none by default."""

    preset: str = "teaching"
    seeds: tuple = (0,)
    episodes: int = 20
    max_steps: int | None = None
    eval_seed: int = EVAL_SEED
    gaussian_levels: tuple = GAUSSIAN_LEVELS
    fgsm_levels: tuple = FGSM_LEVELS
    pgd_levels: tuple = ()  # ε of the PGD audit (chapter 10b; 10 steps of 2.5 ε / 10); none by default
    fgsm_common_levels: tuple = ()  # ε of FGSM on the objective common to every agent, log μ_a (chapter 9)
    pgd_common_levels: tuple = ()  # ε of PGD on that common objective (chapter 9)
    eot_samples: int = 1  # forwards averaged per PGD gradient (EOT) for the sampled baselines (others: 1)
    clean: bool = True  # also evaluate unperturbed (the baseline of Fig. 6)
    agents: tuple = AGENTS
    part: str = "all"  # perturbed entries: "all" (ranges + pose) or "ranges"
    clip: bool = True  # Gaussian noise clipped to the observation box [0, 1]; False: zero-mean s + σn
    trace_conditions: tuple = ()  # (perturbation, level) pairs whose per-frame readings go to frames/
    chunk: int = 128
    env_id: str = "trustnav/TurtleBot-v0"
    notes: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        from trustnav_core.attacks.noise import PARTS

        def positive_int(v, name):
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ValueError(f"{name} must be a positive int, got {v!r}")

        positive_int(self.episodes, "episodes")
        positive_int(self.chunk, "chunk")
        positive_int(self.eot_samples, "eot_samples")
        if self.max_steps is not None:
            positive_int(self.max_steps, "max_steps")
        if not isinstance(self.eval_seed, int) or self.eval_seed < 0:
            raise ValueError(f"eval_seed must be a non-negative int, got {self.eval_seed!r}")
        object.__setattr__(self, "seeds", tuple(int(s) for s in self.seeds))
        if not self.seeds or min(self.seeds) < 0 or len(set(self.seeds)) != len(self.seeds):
            raise ValueError(f"seeds must be distinct non-negative ints, got {self.seeds!r}")
        for name in ("gaussian_levels", "fgsm_levels", "pgd_levels", "fgsm_common_levels", "pgd_common_levels"):
            levels = tuple(float(x) for x in getattr(self, name))
            if any(not math.isfinite(x) or x <= 0 for x in levels) or len(set(levels)) != len(levels):
                raise ValueError(f"{name} must be distinct positive numbers, got {levels!r}")
            object.__setattr__(self, name, tuple(sorted(levels)))
        for name in ("fgsm_levels", "pgd_levels", "fgsm_common_levels", "pgd_common_levels"):
            if any(x > 1 for x in getattr(self, name)):
                raise ValueError(f"{name}: ε must lie in (0, 1], got {getattr(self, name)!r}")
        unknown = [a for a in self.agents if a not in KNOWN_AGENTS]
        if unknown or not self.agents or len(set(self.agents)) != len(self.agents):
            raise ValueError(f"agents must be distinct names among {KNOWN_AGENTS}, got {self.agents!r}")
        object.__setattr__(self, "agents", tuple(self.agents))
        if self.part not in PARTS:
            raise ValueError(f"part must be one of {PARTS}, got {self.part!r}")
        if not isinstance(self.clip, bool):
            raise ValueError(f"clip must be True or False, got {self.clip!r}")
        try:
            traced = tuple(sorted({(str(k), float(x)) for k, x in self.trace_conditions}, key=lambda c: (c[0] != "none", c)))
        except (TypeError, ValueError):
            raise ValueError(f"trace_conditions must be (perturbation, level) pairs, got {self.trace_conditions!r}") from None
        unknown = [c for c in traced if c not in self.conditions()]
        if unknown:
            raise ValueError(f"trace_conditions {unknown} are not conditions of this sweep ({self.conditions()})")
        object.__setattr__(self, "trace_conditions", traced)

    def conditions(self) -> list[tuple[str, float]]:
        """``[(perturbation, level), ...]``: clean (level 0), Gaussian stds, FGSM ε, PGD ε, and the
        common-objective FGSM and PGD ε."""
        out = [("none", 0.0)] if self.clean else []
        out += [("gaussian", x) for x in self.gaussian_levels]
        out += [("fgsm", x) for x in self.fgsm_levels]
        out += [("pgd", x) for x in self.pgd_levels]
        out += [("fgsm-common", x) for x in self.fgsm_common_levels]
        out += [("pgd-common", x) for x in self.pgd_common_levels]
        return out

    def traced(self, kind: str, level: float) -> bool:
        """Whether the condition's frames are kept (``trace_conditions``)."""
        return (kind, float(level)) in self.trace_conditions

    def replace(self, **changes) -> "SweepConfig":
        d = asdict(self)
        d.update(changes)
        return SweepConfig(**d)

    def n_rows(self) -> int:
        return len(self.agents) * len(self.seeds) * len(self.conditions()) * self.episodes


# Sizes: see the README ("Robustness study") and chapter 9 for how they were chosen and measured.
SWEEP_PRESETS: dict[str, SweepConfig] = {
    "smoke": SweepConfig(preset="smoke", seeds=(0,), episodes=2, max_steps=30, chunk=13),
    "teaching": SweepConfig(preset="teaching", seeds=(0, 1), episodes=20, chunk=130),
    "paper": SweepConfig(preset="paper", seeds=(0,), episodes=200, chunk=200),  # §4.2: 200 episodes per condition
}


def get_sweep_preset(name: str, **changes) -> SweepConfig:
    """The :class:`SweepConfig` of ``name`` ∈ {"smoke", "teaching", "paper"}, with ``changes``."""
    if name not in SWEEP_PRESETS:
        raise ValueError(f"unknown sweep preset {name!r}; choose one of {sorted(SWEEP_PRESETS)}")
    cfg = SWEEP_PRESETS[name]
    return cfg.replace(**changes) if changes else cfg


class SweepMismatchError(RecordError):
    """The output directory holds rows that were made with other settings or other checkpoints."""


# -------------------------------------------------------------------- the sweep: its files
def file_sha256(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def checkpoint_paths(runs_dir, agents=AGENTS, seeds=(0,)) -> dict[tuple[str, int], pathlib.Path]:
    """``{(agent, seed): the checkpoint the sweep evaluates}`` in the layout ``ensure_trained`` and
    chapter 7 use: ``runs_dir/<agent>-seed<seed>/best.pt`` (the best validated snapshot) where the
    run kept one, else its ``checkpoint.pt`` — the same choice as ``load_agent(run_dir)``, so the
    sweep evaluates the agent every chapter and ``trustnav evaluate`` see."""
    from trustnav_core.agents.checkpoint import checkpoint_file

    runs = pathlib.Path(runs_dir)
    return {(a, int(s)): checkpoint_file(runs / f"{a}-seed{s}") for a in agents for s in seeds}


def _key(row: dict) -> tuple:
    return (row["agent"], int(row["train_seed"]), row["perturbation"], float(row["level"]), int(row["episode"]))


def read_results(path, torn_tail: str = "error") -> list[dict]:
    """The rows of a results file (dicts, typed), read strictly: the header of this version, one
    field per column, numbers where numbers belong (:func:`trustnav_core.records.read_table`), else a
    :class:`~trustnav_core.records.RecordError` naming the file and the line. ``torn_tail="drop"``:
    the sweep resuming its own file drops a torn last line (a kill during an append). ``[]`` for a
    file that does not exist yet."""
    from trustnav_core.records import read_table

    path = pathlib.Path(path)
    columns = RESULT_COLUMNS
    if path.is_file():
        with open(path, newline="") as f:
            header = next(csv.reader(f), None)
        if header is not None and tuple(header) in LEGACY_COLUMNS:
            columns = tuple(header)  # a file from before ADDED_COLUMNS: those read as NaN
        elif header is not None and tuple(header) != RESULT_COLUMNS:
            raise SweepMismatchError(f"{path} is not a results file of this version (columns {header[:6]}…); "
                                     "choose another output directory")
    _, rows = read_table(path, columns=columns, numeric=columns[3:], integer=INT_COLUMNS,
                         torn_tail=torn_tail, missing_ok=True)
    for r in rows:
        for c in RESULT_COLUMNS[3:]:
            if c not in INT_COLUMNS:
                r[c] = float(r.get(c, math.nan))
    return [{c: r[c] for c in RESULT_COLUMNS} for r in rows]


def complete_runs(rows, conditions, episodes: int) -> list[str]:
    """The runs (``<agent>-seed<k>``) among ``rows`` (dicts with the :data:`KEY_COLUMNS`) that hold
    every one of ``conditions`` (``(perturbation, level)`` pairs) × episodes ``0 … episodes − 1``,
    sorted: a sweep part is exported, or a study folder read, only with whole runs. Rows of other
    conditions or later episodes do not count, and a row twice counts once."""
    want = {(str(k), float(x)) for k, x in conditions}
    cells: dict[str, set] = {}
    for r in rows:
        if (r["perturbation"], float(r["level"])) in want and r["episode"] < episodes:
            cells.setdefault(f"{r['agent']}-seed{r['train_seed']}", set()).add((r["perturbation"], float(r["level"]), r["episode"]))
    return sorted(run for run, c in cells.items() if len(c) == len(want) * episodes)


def _format(row: dict) -> list[str]:
    out = []
    for c in RESULT_COLUMNS:
        v = row[c]
        out.append(repr(float(v)) if isinstance(v, float) else str(v))
    return out


def _write_all(path: pathlib.Path, rows: list[dict]) -> None:
    """A results file of ``rows`` (floats as their ``repr``: read back exactly), replaced atomically."""
    write_rows(path, RESULT_COLUMNS, [dict(zip(RESULT_COLUMNS, _format(r))) for r in rows])


def _append(path: pathlib.Path, rows: list[dict], sync: bool = True) -> None:
    """Rows appended in one write, fsynced (``sync``) and checked (:func:`trustnav_core.records.append_rows`)."""
    from trustnav_core.records import append_rows

    append_rows(path, RESULT_COLUMNS, [dict(zip(RESULT_COLUMNS, _format(r))) for r in rows], header=False, sync=sync)


def _manifest(config: SweepConfig, hashes: dict[str, str]) -> dict:
    from trustnav_core.records import code_hash

    m = {"format": FORMAT, "version": VERSION, "eval_seed": config.eval_seed, "max_steps": config.max_steps,
         "part": config.part, "clip": config.clip, "env_id": config.env_id, "preset": config.preset, "checkpoints": hashes,
         "source_sha256": code_hash()}  # the rows are keyed on the code that made them too
    if config.eot_samples != 1:  # written only when used, so manifests of earlier sweeps still match
        m["eot_samples"] = config.eot_samples
    return m


FIXED_FIELDS = ("format", "version", "eval_seed", "max_steps", "part", "clip", "env_id", "preset", "eot_samples",
                "source_sha256")
FIXED_DEFAULTS = {"eot_samples": 1, "clip": True}  # the value a manifest without the key was made with
JOURNALS = "journal"  # sub-directory of the units' per-episode journals


def _reconcile(out: pathlib.Path, config: SweepConfig, hashes: dict[str, str], on_mismatch: str) -> list[dict]:
    """Rows already in ``out`` (results.csv plus the journals of killed units) that are valid for
    ``config`` and ``hashes``; stale ones are refused or dropped, with their frames. Rewrites
    results.csv cleanly and folds the frames of killed units."""
    from trustnav_core.records import remove_temporaries

    results, manifest_path = out / "results.csv", out / "sweep.json"
    remove_temporaries(out)  # a kill during an atomic rewrite
    remove_temporaries(out / FRAMES)
    rows = read_results(results, torn_tail="drop")  # a kill during an append tears the last line only
    journals = sorted((out / JOURNALS).glob("*.csv")) if (out / JOURNALS).is_dir() else []
    for j in journals:
        rows += read_results(j, torn_tail="drop")
    try:
        old = json.loads(manifest_path.read_text()) if manifest_path.is_file() else None
    except ValueError as err:
        raise RecordError(f"{manifest_path} is not readable JSON ({err}); use another output directory") from None
    if rows and old is None:
        raise SweepMismatchError(f"{results} has rows but no sweep.json beside it; choose another output directory")
    problems, stale_runs = [], set()
    if old is not None:
        new = {**FIXED_DEFAULTS, **_manifest(config, {})}
        problems = [f"{k}: {old.get(k, FIXED_DEFAULTS.get(k))!r} there, {v!r} now" for k, v in new.items()
                    if k in FIXED_FIELDS and old.get(k, FIXED_DEFAULTS.get(k)) != v]
        for run, h in hashes.items():
            if run in old.get("checkpoints", {}) and old["checkpoints"][run] != h:
                stale_runs.add(run)
                problems.append(f"checkpoint of {run} changed since its rows were written")
    if problems:
        if on_mismatch == "error":
            raise SweepMismatchError(f"{out} holds a sweep made with other settings ({'; '.join(problems)}); "
                                     "use another output directory or on_mismatch='restart' (--restart-mismatched)")
        if any(not p.startswith("checkpoint") for p in problems):
            rows = []
            drop_runs(out)
        else:
            rows = [r for r in rows if f"{r['agent']}-seed{r['train_seed']}" not in stale_runs]
            drop_runs(out, stale_runs)
    elif not rows and old is None:
        drop_runs(out)  # frames without the rows and manifest they belong to
    fold_all(out)
    unique = {}
    for r in rows:
        unique.setdefault(_key(r), r)
    rows = list(unique.values())
    merged = dict((old or {}).get("checkpoints", {}))
    merged.update(hashes)
    _write_all(results, rows)  # also drops a torn last line
    for j in journals:
        j.unlink()
    tmp = manifest_path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(_manifest(config, merged), indent=2, sort_keys=True) + "\n")
    os.replace(tmp, manifest_path)
    return rows


# ------------------------------------------------------------------- the sweep: work units
_AGENT_CACHE: dict[str, object] = {}


def _load(path: str):
    if path not in _AGENT_CACHE:
        from trustnav_core.agents import load_agent

        _AGENT_CACHE.clear()  # one agent at a time per process keeps memory flat
        _AGENT_CACHE[path] = load_agent(path)
    return _AGENT_CACHE[path]


def run_unit(task: dict) -> list[dict]:
    """Evaluate one work unit (a module-level function: engines pickle it) and return its rows.

    ``task`` keys: agent, train_seed, checkpoint, part, eval_seed, max_steps, env_id, ``runs`` (a
    list of ``(perturbation, level, episode)``, all run in one lockstep, so the batch of forwards
    stays large while episodes end), optionally ``clip`` (Gaussian noise clipped to [0, 1]; default
    True), ``eot_samples`` (EOT forwards per PGD gradient for a sampled policy), ``journal`` (a file
    to which each finished episode's row is appended at once — a killed unit keeps its finished
    episodes; the sweep folds the journal into ``results.csv``), and for traces ``frames`` (the run's
    partial folder, see the per-frame traces below), ``trace`` (indices of ``runs`` whose frames are written there
    as each episode ends, before its journal row) and ``frames_only`` (indices of ``runs`` whose row
    exists already: run for their frames, no row returned).

    A sampled policy (the baselines of chapter 10b) is reseeded from the unit's content (evaluation
    seed and runs), so a unit gives the same rows on every engine and every rerun; a unit that is
    re-planned differently (a resumed sweep with other missing rows) draws other samples.
    """
    from trustnav_core.attacks import Perturbation
    from trustnav_core.experiments.evaluate import evaluate_lockstep

    agent = _load(task["checkpoint"])
    runs = task["runs"]
    sampled = getattr(agent, "sampled_policy", False)
    if sampled:
        import zlib

        agent.reseed(zlib.crc32(json.dumps([task["eval_seed"], task["agent"], task["train_seed"], runs]).encode()))
    journal = pathlib.Path(task["journal"]) if task.get("journal") else None
    t0 = time.perf_counter()
    count = [0]

    def row_of(r: dict) -> dict:
        return {"agent": task["agent"], "train_seed": task["train_seed"], "perturbation": r["perturbation"],
                "level": float(r["level"]), "episode": r["episode"], "eval_seed": task["eval_seed"],
                "env_seed": r["seed"], **{c: r[c] for c in RESULT_COLUMNS[7:-1]},
                "wall_s": (time.perf_counter() - t0) / max(count[0], 1)}

    def on_episode(r: dict) -> None:
        count[0] += 1
        if journal is not None:
            _append(journal, [row_of(r)], sync=False)

    if journal is not None:
        journal.parent.mkdir(parents=True, exist_ok=True)
        _write_all(journal, [])
    eot = int(task.get("eot_samples", 1)) if sampled else 1
    clip = bool(task.get("clip", True))
    perts = [Perturbation(kind, level, task["part"], samples=eot if kind.startswith("pgd") else 1,
                          clip=clip if kind == "gaussian" else True) for kind, level, _ in runs]
    traced = set(task.get("trace", ()))
    frames_only = set(task.get("frames_only", ()))
    if frames_only - traced:
        raise ValueError("a frames-only run must be traced")
    position = {(kind, float(level), int(k)): i for i, (kind, level, k) in enumerate(runs)}

    def finished(r: dict) -> None:
        i = position[(r["perturbation"], float(r["level"]), int(r["episode"]))]
        if i in traced:  # the frames first: a row in the journal always has its frames on disk

            write_episode(task["frames"], r, r["frames"], with_row=i not in frames_only)
        if i not in frames_only:
            on_episode(r)

    res = evaluate_lockstep(agent, [k for _, _, k in runs], task["eval_seed"], perts, env_id=task["env_id"],
                            max_steps=task["max_steps"], on_episode=finished, trace=[i in traced for i in range(len(runs))])
    wall = (time.perf_counter() - t0) / len(res)
    return [{**row_of(r), "wall_s": wall} for i, r in enumerate(res) if i not in frames_only]


PLAN_ORDER = {"pgd": -1, "pgd-common": -1, "fgsm": 0, "fgsm-common": 0, "gaussian": 1, "none": 2}  # a unit's runs: PGD first, clean last
COST_OF_CLASS = {"moments": 2.0, "point": 1.0, "sampled": 6.0}  # relative cost per forward (registry cost class; k = 10)
AGENT_COST = {name: COST_OF_CLASS[spec.cost] for name, spec in REGISTRY.items()}
COST = {"pgd": 12.0, "pgd-common": 12.0, "fgsm": 2.0, "fgsm-common": 2.0, "gaussian": 1.2, "none": 1.0}  # relative cost per frame (bench robustness; longest units first)


def plan_units(config: SweepConfig, checkpoints: dict, done: set, journal_dir=None, framed: set | None = None,
               frames_dir=None) -> list[dict]:
    """Work units for the rows of ``config`` not in ``done`` (keys as :data:`KEY_COLUMNS`): per agent
    and training seed, the missing (perturbation, level, episode) runs, FGSM first, in chunks of
    ``config.chunk`` runs (one lockstep each); the most expensive units first. With
    ``trace_conditions``, a traced run whose key is not in ``framed`` (the episodes with frames)
    runs too, for its frames only if its row is ``done``; ``frames_dir``: the sweep's frames folder."""

    units = []
    framed = framed or set()
    for agent in config.agents:
        for seed in config.seeds:
            def needs_frames(kind, level, k):
                return config.traced(kind, level) and (agent, seed, kind, float(level), k) not in framed

            runs = [(kind, float(level), k) for kind, level in config.conditions() for k in range(config.episodes)
                    if (agent, seed, kind, float(level), k) not in done or needs_frames(kind, level, k)]
            runs.sort(key=lambda r: (PLAN_ORDER[r[0]], r[1], r[2]))
            for i in range(0, len(runs), config.chunk):
                chunk = runs[i:i + config.chunk]
                unit = {"agent": agent, "train_seed": seed, "checkpoint": str(checkpoints[(agent, seed)]),
                        "part": config.part, "runs": chunk, "eval_seed": config.eval_seed,
                        "max_steps": config.max_steps, "env_id": config.env_id, "eot_samples": config.eot_samples,
                        "cost": sum(COST[r[0]] for r in chunk) * AGENT_COST.get(agent, 1.0)}
                if not config.clip:  # only when used: a default unit stays what it was
                    unit["clip"] = False
                trace = [j for j, r in enumerate(chunk) if config.traced(r[0], r[1])]
                if trace:
                    if frames_dir is None:
                        raise ValueError("a sweep with trace_conditions needs frames_dir")
                    unit["trace"] = trace
                    unit["frames_only"] = [j for j in trace if (agent, seed, *chunk[j]) in done]
                    unit["frames"] = str(pathlib.Path(frames_dir) / PARTIAL / run_name(agent, seed))
                if journal_dir is not None:
                    unit["journal"] = str(pathlib.Path(journal_dir) / f"{agent}-seed{seed}-{len(units):04d}.csv")
                units.append(unit)
    units.sort(key=lambda u: -u["cost"])
    return units


def run_sweep(config: SweepConfig, checkpoints: dict, out_dir, *, engine="local", workers: int | None = None,
              progress: bool = True, on_mismatch: str = "error"):
    """Run (or finish) the sweep of ``config`` into ``out_dir/results.csv``; returns its rows for
    ``config`` as a pandas DataFrame (:data:`RESULT_COLUMNS`), sorted by :data:`KEY_COLUMNS`.

    ``checkpoints``: ``{(agent, seed): checkpoint path}`` for every agent and seed of ``config``
    (:func:`checkpoint_paths` builds it from a runs directory). ``engine``: a name in
    :data:`ENGINES` or an engine; ``workers``: its processes
    (default: one per core). ``on_mismatch``: ``"error"`` or ``"restart"`` (see the module docstring).
    """
    import pandas as pd

    from trustnav_core.records import folder_lock

    if not isinstance(config, SweepConfig):
        raise TypeError(f"config must be a SweepConfig, got {type(config).__name__}")
    if on_mismatch not in ("error", "restart"):
        raise ValueError(f"on_mismatch must be 'error' or 'restart', got {on_mismatch!r}")
    missing = [f"{a}-seed{s}" for a in config.agents for s in config.seeds
               if (a, s) not in checkpoints or not pathlib.Path(checkpoints[(a, s)]).is_file()]
    if missing:
        raise FileNotFoundError(f"no checkpoint for {missing}; train them first (trustnav train / ensure_trained)")
    eng = get_engine(engine, workers)
    out = pathlib.Path(out_dir)
    hashes = {f"{a}-seed{s}": file_sha256(checkpoints[(a, s)]) for a in config.agents for s in config.seeds}
    with folder_lock(out):  # one sweep writes a folder at a time
        _sweep_into(out, config, checkpoints, hashes, eng, progress, on_mismatch)
    df = pd.DataFrame(read_results(out / "results.csv"), columns=list(RESULT_COLUMNS))
    wanted = {(a, s, k, float(x)) for a in config.agents for s in config.seeds for k, x in config.conditions()}
    keep = [(a, s, k, x) in wanted and e < config.episodes for a, s, k, x, e in
            zip(df["agent"], df["train_seed"], df["perturbation"], df["level"], df["episode"])]
    return df[keep].sort_values(list(KEY_COLUMNS)).reset_index(drop=True)


def _sweep_into(out: pathlib.Path, config: SweepConfig, checkpoints: dict, hashes: dict, eng, progress: bool,
                on_mismatch: str) -> None:
    """The missing rows of ``config`` run and appended to ``out/results.csv`` (the caller holds the lock)."""
    from tqdm import tqdm  # the text bar: tqdm.auto warns in kernels without ipywidgets

    rows = _reconcile(out, config, hashes, on_mismatch)
    done = {_key(r) for r in rows}
    framed = frame_keys(out) if config.trace_conditions else set()
    units = plan_units(config, checkpoints, done, journal_dir=out / JOURNALS, framed=framed,
                       frames_dir=out / FRAMES)
    todo = sum(len(u["runs"]) - len(u.get("frames_only", ())) for u in units)
    total = config.n_rows()
    bar = tqdm(total=total, initial=total - todo, unit="episode", desc="robustness sweep", disable=not progress,
               dynamic_ncols=True)
    try:
        for unit, new in eng.map(run_unit, units):
            if unit.get("trace"):  # the frames before the rows, as in the unit
                fold(out, unit["agent"], unit["train_seed"])
            _append(out / "results.csv", new)
            pathlib.Path(unit["journal"]).unlink(missing_ok=True)
            bar.update(len(new))
            bar.set_postfix_str(f"{unit['agent']} seed {unit['train_seed']}", refresh=False)
    finally:
        bar.close()


# -------------------------------------------------------------- per-frame traces (frames/)
FRAMES = "frames"  # sub-folder of the sweep folder
PARTIAL = "partial"  # per-episode files of running or killed units, inside FRAMES
INDEX = ("perturbation", "level", "episode", "steps", "collisions", "reward", "with_row")  # per-episode arrays


def run_name(agent: str, seed: int) -> str:
    return f"{agent}-seed{int(seed)}"


def _save(path: pathlib.Path, arrays: dict) -> None:
    """``np.savez_compressed`` through a temporary file and a rename: a kill leaves the old file or the new."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        np.savez_compressed(f, **arrays)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def write_episode(folder, row: dict, frames: dict, with_row: bool = True) -> pathlib.Path:
    """One traced episode to ``folder`` (a run's partial folder): its key and outcome from ``row``
    (keys ``perturbation``, ``level``, ``episode``, ``steps``, ``collisions``, ``reward``) and its
    per-frame ``frames`` ``{name: [steps]}`` (cast to float32)."""
    steps = int(row["steps"])
    bad = [n for n, v in frames.items() if np.shape(v) != (steps,)]
    if bad:
        raise ValueError(f"frames {bad} do not have the episode's {steps} entries")
    name = f"{row['perturbation']}-{float(row['level'])!r}-{int(row['episode'])}.npz"
    path = pathlib.Path(folder) / name
    _save(path, {"perturbation": np.array([row["perturbation"]]), "level": np.array([float(row["level"])]),
                 "episode": np.array([int(row["episode"])]), "steps": np.array([steps]),
                 "collisions": np.array([int(row["collisions"])]), "reward": np.array([float(row["reward"])]),
                 "with_row": np.array([bool(with_row)]),
                 **{n: np.asarray(v, dtype=np.float32) for n, v in frames.items()}})
    return path


def _arrays(path) -> dict:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def offsets(steps) -> np.ndarray:
    """``[E + 1]`` start of each episode's frames in the concatenated arrays (and the total last)."""
    return np.concatenate([[0], np.cumsum(np.asarray(steps, dtype=np.int64))])


def _episodes(d: dict) -> list[tuple[tuple, dict, dict]]:
    """Split a file's arrays into ``[(key, index values, {score: [steps]}), ...]``."""
    scores = [k for k in d if k not in INDEX]
    off = offsets(d["steps"])
    out = []
    for e in range(len(d["steps"])):
        idx = {k: d[k][e] for k in INDEX}
        key = (str(idx["perturbation"]), float(idx["level"]), int(idx["episode"]))
        out.append((key, idx, {s: d[s][off[e]:off[e + 1]] for s in scores}))
    return out


def fold(out_dir, agent: str, seed: int) -> pathlib.Path | None:
    """Fold the run's partial episode files into ``frames/<run>.npz`` (an episode already there is
    replaced by its newer partial), then delete them. Returns the run's file (None if it has none)."""
    frames = pathlib.Path(out_dir) / FRAMES
    target = frames / f"{run_name(agent, seed)}.npz"
    part = frames / PARTIAL / run_name(agent, seed)
    partials = sorted(part.glob("*.npz")) if part.is_dir() else []
    if not partials:
        return target if target.is_file() else None
    merged = {key: (idx, sc) for key, idx, sc in (_episodes(_arrays(target)) if target.is_file() else [])}
    for p in partials:
        for key, idx, sc in _episodes(_arrays(p)):
            merged[key] = (idx, sc)
    keys = sorted(merged, key=lambda k: (k[0] != "none", k))
    names = sorted({s for _, sc in merged.values() for s in sc})
    arrays = {"perturbation": np.array([k[0] for k in keys]), "level": np.array([k[1] for k in keys], dtype=np.float64),
              "episode": np.array([k[2] for k in keys], dtype=np.int64)}
    for col, dtype in (("steps", np.int64), ("collisions", np.int64), ("reward", np.float64), ("with_row", bool)):
        arrays[col] = np.array([merged[k][0][col] for k in keys], dtype=dtype)
    for s in names:
        arrays[s] = np.concatenate([merged[k][1][s] for k in keys]).astype(np.float32)
    _save(target, arrays)
    shutil.rmtree(part)
    return target


def read_frames(out_dir, agent: str, seed: int) -> dict:
    """The arrays of ``frames/<run>.npz`` (see the module docstring), ``{}`` if the run has none.
    Partial files of an unfinished unit are not read: :func:`fold` (the sweep) folds them first."""
    path = pathlib.Path(out_dir) / FRAMES / f"{run_name(agent, seed)}.npz"
    return _arrays(path) if path.is_file() else {}


def frame_keys(out_dir) -> set[tuple]:
    """``{(agent, seed, perturbation, level, episode)}`` of every episode with frames in ``out_dir``."""
    frames = pathlib.Path(out_dir) / FRAMES
    keys = set()
    for path in sorted(frames.glob("*-seed*.npz")) if frames.is_dir() else []:
        agent, seed = path.stem.rsplit("-seed", 1)
        with np.load(path, allow_pickle=False) as z:
            for p, lv, k in zip(z["perturbation"], z["level"], z["episode"]):
                keys.add((agent, int(seed), str(p), float(lv), int(k)))
    return keys


def drop_runs(out_dir, runs=None) -> None:
    """Delete the frames of ``runs`` (names ``<agent>-seed<seed>``; None: every run): their rows went stale."""
    frames = pathlib.Path(out_dir) / FRAMES
    if not frames.is_dir():
        return
    if runs is None:
        shutil.rmtree(frames)
        return
    for run in runs:
        (frames / f"{run}.npz").unlink(missing_ok=True)
        shutil.rmtree(frames / PARTIAL / run, ignore_errors=True)


def fold_all(out_dir) -> None:
    """:func:`fold` every run that has partial files (a restarted sweep: units killed mid-way)."""
    part = pathlib.Path(out_dir) / FRAMES / PARTIAL
    for d in sorted(part.iterdir()) if part.is_dir() else []:
        if d.is_dir() and "-seed" in d.name:
            agent, seed = d.name.rsplit("-seed", 1)
            fold(out_dir, agent, int(seed))
