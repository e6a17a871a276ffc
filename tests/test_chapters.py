"""Executes every chapter listed in ``_toc.yml`` end to end (jupytext → nbclient).

A chapter fails when any cell raises; the failure message names the cell and shows its traceback.
Chapters run with the working directory of their own folder (as the book build does), with this
checkout first on ``PYTHONPATH`` and ``TRUSTNAV_QUICK=1`` in the environment: a chapter that runs
long experiments (training, sweeps) may shrink them under that flag and must say so in its text.
"""

from __future__ import annotations

import pathlib

import pytest
import yaml
from book_fixtures import execute_notebook

ROOT = pathlib.Path(__file__).resolve().parents[1]
CHAPTER_TIMEOUT_S = 1800


def toc_chapters(toc_path: pathlib.Path = ROOT / "_toc.yml") -> list[pathlib.Path]:
    """All files named in the table of contents, in reading order."""
    toc = yaml.safe_load(toc_path.read_text())
    files: list[str] = [toc["root"]]

    def walk(node):
        if isinstance(node, dict):
            if "file" in node:
                files.append(node["file"])
            for value in node.values():
                walk(value)
        elif isinstance(node, list):
            for item in node:
                walk(item)

    walk({k: v for k, v in toc.items() if k != "root"})
    paths = []
    for name in files:
        matches = [ROOT / f"{name}{ext}" for ext in (".md", ".ipynb", "") if (ROOT / f"{name}{ext}").is_file()]
        if not matches:
            raise FileNotFoundError(f"_toc.yml names {name!r} but no such chapter exists")
        paths.append(matches[0])
    return paths


def test_toc_lists_every_chapter():
    """Every chapter file in book/ is in the table of contents (otherwise the build skips it)."""
    listed = {p.resolve() for p in toc_chapters()}
    on_disk = {p.resolve() for p in (ROOT / "book").rglob("*.md")}
    assert on_disk - listed == set(), f"chapters missing from _toc.yml: {sorted(on_disk - listed)}"


@pytest.mark.chapter
@pytest.mark.parametrize("chapter", toc_chapters(), ids=lambda p: p.stem)
def test_chapter_executes(chapter: pathlib.Path, monkeypatch):
    import jupytext
    from nbclient.exceptions import CellExecutionError

    notebook = jupytext.read(chapter)
    if not any(cell.cell_type == "code" for cell in notebook.cells):
        pytest.skip(f"{chapter.name} has no code cells")
    kernel = notebook.metadata.get("kernelspec", {}).get("name")
    assert kernel == "python3", f"{chapter.name}: kernel must be python3, found {kernel!r}"
    try:
        execute_notebook(notebook, monkeypatch, chapter.parent, CHAPTER_TIMEOUT_S)
    except CellExecutionError as err:
        pytest.fail(f"{chapter.relative_to(ROOT)} failed:\n{err}", pytrace=False)
