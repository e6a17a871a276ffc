"""Execution engines for the sweep and the trainings: where work units run.

An engine maps a picklable module-level function over a list of picklable tasks and yields
``(task, result)`` pairs as they finish (in any order). The sweep and ``reproduce`` only talk to
this interface, so another backend is one class in :data:`ENGINES`.

- ``"local"`` (default): a ``ProcessPoolExecutor`` of ``workers`` processes started with *spawn*
  (fork after torch has started threads can deadlock), each running torch single-threaded.
- ``"serial"``: in this process, one task after another (tests, ``workers=1``, debugging).
- ``"ray"``: one Ray task per work unit (``num_cpus=1`` each), on the cluster at ``address``
  (``trustnav robustness --engine ray --address HOST:PORT``; the package must be importable on
  every node — ``pip install -r requirements.txt`` there) or, without an address, on a local Ray
  instance started for the sweep with ``workers`` CPUs (default: one per core) and shut down after
  it. Ray is imported only here, when the engine runs (book chapter 10b, "Paper scale on Ray").
"""

from __future__ import annotations

import os
from typing import Callable, Iterable, Iterator

__all__ = ["ENGINES", "Engine", "SerialEngine", "LocalEngine", "RayEngine", "get_engine", "default_workers", "read_rows",
           "resume_rows", "run_units"]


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
        import pathlib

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


def resume_rows(rows_path, episodes_path, key: tuple[str, ...]) -> list[dict]:
    """The rows already in ``rows_path``, for a writer resuming it (it holds the folder's lock): a
    torn last line of either file (a kill during an append) is cut off, and the episode rows of a
    unit killed between its two appends — their ``key`` columns match no row — are dropped, so that
    its re-run does not write them twice."""
    import pathlib

    from trustnav_core.records import append_rows, read_table, repair_tail

    rows_path, episodes_path = pathlib.Path(rows_path), pathlib.Path(episodes_path)
    for path in (rows_path, episodes_path):
        repair_tail(path)
    rows = read_rows(rows_path)
    header, episodes = read_table(episodes_path, missing_ok=True)
    have = {tuple(r[k] for k in key) for r in rows}
    kept = [e for e in episodes if tuple(e[k] for k in key) in have]
    if len(kept) < len(episodes):
        tmp = episodes_path.with_name(episodes_path.name + ".tmp")
        tmp.unlink(missing_ok=True)
        append_rows(tmp, header, kept)
        os.replace(tmp, episodes_path)
    return rows


def run_units(unit: Callable, tasks: list, engine: str | Engine, workers: int | None, *, rows: tuple, episodes: tuple,
              desc: str, postfix: Callable[[dict], str], progress: bool = True,
              on_row: Callable[[dict], None] | None = None) -> Iterator[dict]:
    """Map ``unit`` over ``tasks`` on an engine and append each result as it finishes: its
    ``"_episodes"`` rows to ``episodes = (path, columns)`` first, then the row to ``rows = (path,
    columns)`` — so a row on disk always has its episodes, and a re-run that skips the rows already
    there (a resumable experiment) never duplicates episodes, once the caller has dropped the episodes
    of a unit killed between its two appends (``competence.run_competence`` does). Each append is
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
