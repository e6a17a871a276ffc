"""tools/build_book.py: chapters executed side by side into the cache that `jupyter-book build`
reads — the build must then find every page cached (nothing executed twice), and a failing cell
must fail the build."""

from __future__ import annotations

import pathlib
import subprocess
import sys

import pytest
from book_fixtures import NOTEBOOK_FRONT_MATTER, book_skeleton, load_tool

ROOT = pathlib.Path(__file__).resolve().parents[1]
build_book = load_tool("build_book")

def page(title: str, code: str) -> str:
    return NOTEBOOK_FRONT_MATTER + f"\n# {title}\n\nProse.\n\n```{{code-cell}} ipython3\n:tags: [hide-input]\n{code}\n```\n"


@pytest.fixture
def tiny_book(tmp_path) -> pathlib.Path:
    """Two notebook pages and the repository's _config.yml and _ext."""
    book_skeleton(tmp_path, "format: jb-book\nroot: intro\nchapters:\n  - file: book/one\n")
    (tmp_path / "intro.md").write_text(page("Intro", "print('marker-intro', 1 + 1)"))
    (tmp_path / "book").mkdir()
    (tmp_path / "book" / "one.md").write_text(page("One", "import os\nprint('marker-one', os.path.basename(os.getcwd()))"))
    return tmp_path


def test_toc_files_lists_the_books_pages_in_order():
    files = build_book.toc_files()
    assert files[0] == ROOT / "book" / "intro.md" and all(f.exists() for f in files)
    assert [f.stem for f in files].index("07_variational_actor_critic") < [f.stem for f in files].index("10b_baselines_attacks_deployment")


@pytest.mark.slow
def test_pages_executed_side_by_side_are_what_jupyter_book_finds_cached(tiny_book):
    cache = tiny_book / "_build" / ".jupyter_cache"
    files = build_book.toc_files(tiny_book)
    assert build_book.fill_cache(files, cache, jobs=2) == []
    jupyter_book = pathlib.Path(sys.executable).with_name("jupyter-book")
    out = subprocess.run([str(jupyter_book), "build", str(tiny_book), "-W", "--keep-going", "-v"],
                         capture_output=True, text=True, timeout=600)
    log = out.stdout + out.stderr
    assert out.returncode == 0, log[-3000:]
    assert log.count("Using cached notebook") == 2 and "Executing notebook" not in log, log[-3000:]
    html = (tiny_book / "_build" / "html" / "book" / "one.html").read_text()
    assert "marker-one book" in html  # the cached output, run with the page's folder as cwd
    # a second fill finds both pages cached and executes nothing; their recorded times order a fresh build
    assert build_book.fill_cache(files, cache, jobs=2) == []
    times = build_book.recorded_times(files, cache)
    assert set(times) == {"intro", "one"} and all(t > 0 for t in times.values())
    (tiny_book / "book" / "one.md").write_text(page("One", "raise RuntimeError('check failed')"))
    assert build_book.fill_cache(files, cache, jobs=2) == [tiny_book / "book" / "one.md"]



def test_a_kernel_that_did_not_start_is_started_again_and_a_failing_cell_is_not(tiny_book, monkeypatch):
    """Two kernels started at once can race for a port and one never comes up: that page is run
    again (and the build goes on); a page whose cell raises is reported once, never retried."""
    import jupyter_cache.executors.utils as executors

    real, calls = executors.single_nb_execution, []

    def flaky(nb, **kw):  # the first kernel does not come up, the second does
        calls.append(1)
        if len(calls) == 1:
            raise RuntimeError("Kernel didn't respond in 60 seconds")
        return real(nb, **kw)

    def never_starts(nb, **kw):
        calls.append(1)
        raise RuntimeError("Kernel didn't respond in 60 seconds")

    def counted(nb, **kw):
        calls.append(1)
        return real(nb, **kw)

    monkeypatch.setattr(executors, "single_nb_execution", flaky)
    nb, seconds, error = build_book.execute_page(str(tiny_book / "book" / "one.md"))
    assert error is None and len(calls) == 2 and "marker-one" in str(nb.cells)
    calls.clear()
    monkeypatch.setattr(executors, "single_nb_execution", never_starts)
    nb, seconds, error = build_book.execute_page(str(tiny_book / "book" / "one.md"))
    assert len(calls) == build_book.KERNEL_START_TRIES and "Kernel didn't respond" in error  # reported, not raised
    (tiny_book / "book" / "bad.md").write_text(page("Bad", "raise ValueError('marker-bad')"))
    calls.clear()
    monkeypatch.setattr(executors, "single_nb_execution", counted)
    nb, seconds, error = build_book.execute_page(str(tiny_book / "book" / "bad.md"))
    assert len(calls) == 1 and "marker-bad" in error
