"""Shared set-up of the tests that build small books (tests/test_book_html.py, tests/test_build_book.py)."""

from __future__ import annotations

import pathlib
import shutil
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]

# The front matter that makes a MyST-markdown page a notebook for jupytext and myst-nb.
NOTEBOOK_FRONT_MATTER = """---
jupytext:
  text_representation:
    extension: .md
    format_name: myst
kernelspec:
  display_name: Python 3
  language: python
  name: python3
---
"""


def book_skeleton(dst: pathlib.Path, toc: str) -> pathlib.Path:
    """``dst`` with the repository's ``_config.yml``, ``references.bib`` (the config names it) and
    ``_ext/`` and the table of contents ``toc``."""
    shutil.copy(ROOT / "_config.yml", dst / "_config.yml")
    shutil.copy(ROOT / "references.bib", dst / "references.bib")
    shutil.copytree(ROOT / "_ext", dst / "_ext")
    (dst / "_toc.yml").write_text(toc)
    return dst


def load_tool(name: str):
    """The module ``tools/<name>.py`` or, for a research script, ``studies/<name>.py`` (neither folder
    is a package), registered in ``sys.modules`` as it runs (a dataclass of the script needs that)."""
    import importlib.util

    root = pathlib.Path(__file__).resolve().parents[1]
    path = root / "tools" / f"{name}.py"
    path = path if path.is_file() else root / "studies" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def execute_notebook(notebook, monkeypatch, cwd: pathlib.Path, timeout: int) -> None:
    """Execute ``notebook`` in place as the tests run chapters: a ``python3`` kernel in ``cwd`` with
    this checkout on ``PYTHONPATH``, ``TRUSTNAV_QUICK=1`` and the Agg backend. A kernel that never
    came up is started again (as tools/build_book.py does); a failing cell raises nbclient's
    ``CellExecutionError``."""
    import os

    from nbclient import NotebookClient

    build_book = load_tool("build_book")
    root = pathlib.Path(__file__).resolve().parents[1]
    monkeypatch.setenv("PYTHONPATH", str(root) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    monkeypatch.setenv("TRUSTNAV_QUICK", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    for attempt in range(1, build_book.KERNEL_START_TRIES + 1):
        try:
            NotebookClient(notebook, timeout=timeout, kernel_name="python3",
                           resources={"metadata": {"path": str(cwd)}}).execute()
            return
        except RuntimeError as err:  # the kernel never came up (a port race between kernels): start another
            if not build_book.kernel_did_not_start(err) or attempt == build_book.KERNEL_START_TRIES:
                raise


def build_book(src: pathlib.Path) -> pathlib.Path:
    """``jupyter-book build src -W --keep-going`` (fails the test on any warning); the HTML folder."""
    jupyter_book = pathlib.Path(sys.executable).with_name("jupyter-book")
    out = subprocess.run([str(jupyter_book), "build", str(src), "-W", "--keep-going"], capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-2000:]
    return src / "_build" / "html"
