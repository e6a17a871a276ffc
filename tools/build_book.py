"""Build the executed book, executing its chapters side by side.

Jupyter Book 1 executes a book's notebooks one after another, and every chapter kernel here pins
torch to one thread (``torch.set_num_threads(1)``), so a build on two cores leaves one idle. This
tool fills the book's execution cache first — each chapter that the cache does not already hold
(changed, or never run) is executed in its own kernel, ``--jobs`` at a time, longest first — and
then runs ``jupyter-book build``, which finds every chapter in the cache. The cache is the one
``execute_notebooks: cache`` reads (``_build/.jupyter_cache``), filled the way myst-nb fills it:
the notebook read by myst-nb's own reader, executed by jupyter-cache, stored with its execution
time. A rebuild after editing one chapter therefore re-runs only that chapter, here or under a
plain ``jupyter-book build``.

A chapter whose cell raises fails the build: its traceback is printed and the tool exits 1 after
the other chapters finished (as ``--keep-going`` does), without calling ``jupyter-book``.

The HTML pages offer their chapters as notebooks: while ``jupyter-book build`` writes each page,
the ``notebook_downloads`` extension (``_ext/``) converts the chapter's source with jupytext into
``_build/html/_notebooks/<page>.ipynb`` and ``<page>_student.ipynb`` (solutions removed) and links
both at the top of the page.

Chapters that share trained agents (7b, 8, 9) may run at the same time:
:func:`trustnav_core.experiments.sweep.ensure_trained` locks a run directory while it trains, so the
second chapter waits for the agent and then loads it instead of training it twice.

Usage::

    python tools/build_book.py            # fill the cache with 2 kernels, then jupyter-book build . -W --keep-going
    python tools/build_book.py --jobs 1   # one kernel at a time (what a plain jupyter-book build does)
    python tools/build_book.py --execute-only
    python tools/build_book.py --record-times   # and update book/_execution_times.json (the fresh-clone order)
"""

from __future__ import annotations

import argparse
import concurrent.futures
import json
import os
import pathlib
import subprocess
import sys
import time

import yaml

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
# the reproducibility mode: importing the package sets its variables in this process's environment,
# which every kernel the build starts inherits, so a chapter's floats are the same on every CPU
import trustnav_core  # noqa: E402,F401
CACHE = ROOT / "_build" / ".jupyter_cache"  # Jupyter Book 1's default execution cache
# Each page's execution time [s] in the last full build (``--record-times``): the order of a build
# whose cache does not know the pages yet (a fresh clone), longest first, so that the two kernels
# finish together and the chapters that reuse chapter 7b's agents start after it.
TIMES = ROOT / "book" / "_execution_times.json"
TIMEOUT_S = 1800  # per chapter, as _config.yml's execute.timeout
KERNEL_START_TRIES = 3  # a kernel that fails to start (a port race between kernels) is started again
READ_FMT = {"type": "plugin", "name": "myst_nb_md"}  # how myst-nb records a MyST-markdown notebook


def toc_files(root: pathlib.Path = ROOT) -> list[pathlib.Path]:
    """The book's pages in ``_toc.yml`` order, as absolute paths of their ``.md`` sources."""
    toc = yaml.safe_load((root / "_toc.yml").read_text())
    names = [toc["root"]]

    def walk(node):
        for key in ("chapters", "sections", "parts"):
            for child in node.get(key, []) or []:
                if "file" in child:
                    names.append(child["file"])
                walk(child)

    walk(toc)
    return [(root / name).with_suffix(".md") for name in names]


def read_notebook(path: pathlib.Path):
    """The notebook of a page exactly as myst-nb reads it (None for a page that is not a notebook)."""
    from myst_nb.core.read import is_myst_markdown_notebook, read_myst_markdown_notebook
    from myst_parser.config.main import MdParserConfig

    text = path.read_text()
    if not is_myst_markdown_notebook(text):
        return None
    return read_myst_markdown_notebook(text, config=MdParserConfig(), add_source_map=True, path=str(path))


def kernel_did_not_start(err: BaseException) -> bool:
    """Whether ``err`` says the kernel never came up (not that a cell failed). Two kernels started at
    the same moment can be handed the same free TCP port by jupyter_client, and the loser exits at
    once ("Address already in use"); nbclient then reports this after its 60 s startup timeout."""
    return isinstance(err, RuntimeError) and str(err).startswith("Kernel didn't respond")


def execute_page(path: str, tries: int = KERNEL_START_TRIES):
    """Execute one chapter in a fresh kernel (its own process), cwd its folder; (notebook, seconds,
    error text). A kernel that did not start is started again, up to ``tries`` times in all; a failing
    cell is never retried."""
    import traceback

    from jupyter_cache.executors.utils import single_nb_execution

    for attempt in range(1, tries + 1):
        nb = read_notebook(pathlib.Path(path))
        try:
            result = single_nb_execution(nb, cwd=str(pathlib.Path(path).parent), timeout=TIMEOUT_S, allow_errors=False,
                                         meta_override=True)
            return nb, result.time, result.exc_string
        except Exception as err:  # noqa: BLE001 — reported as this page's failure, so the other pages finish
            if kernel_did_not_start(err) and attempt < tries:
                print(f"book: {path}: the kernel did not start ({err}); starting another ({attempt + 1} of {tries})", flush=True)
                continue
            return nb, 0.0, "".join(traceback.format_exception(err))


def fill_cache(files: list[pathlib.Path], cache_path: pathlib.Path = CACHE, jobs: int = 2,
               times: dict | None = None) -> list[pathlib.Path]:
    """Execute every notebook in ``files`` that the cache at ``cache_path`` does not hold, ``jobs``
    kernels at a time, longest first by ``times`` (page name → seconds; the cache's own records
    where it has them), and cache the executed notebooks. Returns the pages that failed."""
    from jupyter_cache import get_cache
    from jupyter_cache.base import CacheBundleIn

    cache = get_cache(str(cache_path))
    # what each page took the last time it ran: the longest start first, so two kernels finish together
    last_s = {str(path): (times or {}).get(path.stem) for path in files}
    for record in cache.list_cache_records():
        last_s[record.uri] = record.data.get("execution_seconds", 0.0)
    todo = [path for path, record in _cached_pages(cache, files) if record is None]
    todo.sort(key=lambda p: -(last_s.get(str(p)) or 0.0))  # stable: pages of unknown time keep the toc order, last
    print(f"book: {len(todo)} of {len(files)} pages to execute ({jobs} at a time), the rest are cached", flush=True)
    failed = []
    t0 = time.perf_counter()
    with concurrent.futures.ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        futures = {pool.submit(execute_page, str(path)): path for path in todo}
        for future in concurrent.futures.as_completed(futures):
            path = futures[future]
            nb, seconds, error = future.result()
            name = path.relative_to(ROOT) if path.is_relative_to(ROOT) else path
            if error is not None:
                failed.append(path)
                print(f"book: {name} FAILED after {seconds:.0f} s\n{error}", flush=True)
                continue
            record = cache.add_nb_to_project(str(path), read_data=READ_FMT)
            cache.cache_notebook_bundle(CacheBundleIn(nb, record.uri, data={"execution_seconds": seconds}),
                                        check_validity=False, overwrite=True)
            print(f"book: {name} executed in {seconds:.0f} s ({time.perf_counter() - t0:.0f} s so far)", flush=True)
    return failed


def recorded_times(files: list[pathlib.Path], cache_path: pathlib.Path = CACHE) -> dict[str, float]:
    """Page name → execution seconds of its cached notebook (pages the cache holds)."""
    from jupyter_cache import get_cache

    return {path.stem: round(float(record.data.get("execution_seconds", 0.0)), 1)
            for path, record in _cached_pages(get_cache(str(cache_path)), files) if record is not None}


def _cached_pages(cache, files: list[pathlib.Path]):
    """``(path, the cache's record of it or None)`` for every notebook page in ``files``."""
    for path in files:
        nb = read_notebook(path)
        if nb is None:
            continue
        try:
            yield path, cache.match_cache_notebook(nb)
        except KeyError:
            yield path, None


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    default_jobs = min(2, len(os.sched_getaffinity(0)))
    parser.add_argument("--jobs", type=int, default=default_jobs,
                        help=f"chapter kernels at a time (default {default_jobs}: each kernel uses one core)")
    parser.add_argument("--execute-only", action="store_true", help="fill the cache, do not build the HTML")
    parser.add_argument("--record-times", action="store_true",
                        help=f"write each page's execution time from the cache to {TIMES.relative_to(ROOT)}")
    args = parser.parse_args(argv)
    if args.jobs < 1:
        parser.error("--jobs must be at least 1")
    t0 = time.perf_counter()
    files = toc_files()
    times = json.loads(TIMES.read_text()) if TIMES.is_file() else {}
    failed = fill_cache(files, jobs=args.jobs, times=times)
    if failed:
        print(f"book: {len(failed)} page(s) failed: {', '.join(p.name for p in failed)}", file=sys.stderr)
        return 1
    print(f"book: every page executed or cached in {time.perf_counter() - t0:.0f} s", flush=True)
    if args.record_times:
        TIMES.write_text(json.dumps(recorded_times(files), indent=1, sort_keys=True) + "\n")
    if args.execute_only:
        return 0
    jupyter_book = pathlib.Path(sys.executable).with_name("jupyter-book")
    return subprocess.call([str(jupyter_book), "build", str(ROOT), "-W", "--keep-going"], cwd=ROOT)


if __name__ == "__main__":
    sys.exit(main())
