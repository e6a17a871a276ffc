"""Execution engines for the sweep and the trainings: where work units run.

An engine maps a picklable module-level function over a list of picklable tasks and yields
``(task, result)`` pairs as they finish (in any order). The sweep and ``reproduce`` only talk to
this interface, so another backend (a later ``--engine ray``) is one class in :data:`ENGINES`.

- ``"local"`` (default): a ``ProcessPoolExecutor`` of ``workers`` processes started with *spawn*
  (fork after torch has started threads can deadlock), each running torch single-threaded.
- ``"serial"``: in this process, one task after another (tests, ``workers=1``, debugging).
"""

from __future__ import annotations

import os
from typing import Callable, Iterable, Iterator

__all__ = ["ENGINES", "Engine", "SerialEngine", "LocalEngine", "get_engine", "default_workers"]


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


ENGINES: dict[str, type[Engine]] = {"local": LocalEngine, "serial": SerialEngine}


def get_engine(engine: str | Engine = "local", workers: int | None = None) -> Engine:
    """An engine instance from its name in :data:`ENGINES` (or an instance, returned as is)."""
    if isinstance(engine, Engine):
        return engine
    if engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r}; choose one of {sorted(ENGINES)}")
    return ENGINES[engine](workers)
