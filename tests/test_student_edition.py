"""The student edition (``tools/student_edition.py``) drops exactly the cells tagged ``solution``."""

from __future__ import annotations

import importlib.util
import pathlib

import jupytext

ROOT = pathlib.Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("student_edition", ROOT / "tools" / "student_edition.py")
student_edition = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(student_edition)


def _tags(nb):
    return [c.metadata.get("tags", []) for c in nb.cells]


def test_strip_removes_solution_cells_only():
    nb = jupytext.read(ROOT / "book" / "05_world.md")
    stripped, removed = student_edition.strip_solutions(nb)
    n_solutions = sum("solution" in t for t in _tags(nb))
    assert n_solutions >= 3 and removed == n_solutions
    assert not any("solution" in t for t in _tags(stripped))
    assert [c.source for c in stripped.cells] == [c.source for c in nb.cells if "solution" not in c.metadata.get("tags", [])]
    assert len(nb.cells) == len(stripped.cells) + removed  # the original is left alone


def test_prepared_sources_keep_every_chapter_and_lose_the_solutions(tmp_path):
    removed = student_edition.prepare(tmp_path / "student")
    chapters = sorted((ROOT / "book").glob("*.md"))
    assert sorted(removed) == sorted(p.stem for p in chapters)
    for chapter in chapters:
        nb = jupytext.read(tmp_path / "student" / "book" / chapter.name)
        assert not any("solution" in t for t in _tags(nb)), chapter.name
        original = jupytext.read(chapter)
        assert len(original.cells) - len(nb.cells) == removed[chapter.stem]
    assert removed["05_world"] >= 3 and removed["10_beyond_the_paper"] >= 3
