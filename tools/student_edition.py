"""Build the student edition of the book: the same sources without the exercise solutions.

    python tools/student_edition.py                 # sources in _build/student, then its HTML
    python tools/student_edition.py --no-build      # only the stripped sources

Copies ``_config.yml``, ``_toc.yml``, ``references.bib``, ``_ext/`` and ``book/`` into the output folder, drops every
cell tagged ``solution`` from each chapter (jupytext, MyST format kept), and runs
``jupyter-book build`` there (``-W --keep-going``, as the README's book command). The executed
chapters' cache of a previous full build (``_build/.jupyter_cache``) is copied along, so a chapter
without solutions is not executed again; chapters that lost cells are.
"""

from __future__ import annotations

import argparse
import copy
import pathlib
import shutil
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import trustnav_core  # noqa: E402,F401  (first: the reproducibility mode's variables, inherited by the build's kernels)

import jupytext  # noqa: E402
SOLUTION_TAG = "solution"


def strip_solutions(notebook):
    """The notebook without the cells tagged ``solution`` (a copy; the count removed in metadata)."""
    stripped = copy.deepcopy(notebook)
    stripped.cells = [c for c in notebook.cells if SOLUTION_TAG not in c.metadata.get("tags", [])]
    return stripped, len(notebook.cells) - len(stripped.cells)


def prepare(out: pathlib.Path) -> dict[str, int]:
    """Write the stripped book into ``out``; return the number of solution cells removed per chapter."""
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    for name in ("_config.yml", "_toc.yml", "references.bib"):
        shutil.copy(ROOT / name, out / name)
    shutil.copytree(ROOT / "_ext", out / "_ext")
    shutil.copytree(ROOT / "book", out / "book")
    cache = ROOT / "_build" / ".jupyter_cache"
    if cache.is_dir():
        shutil.copytree(cache, out / "_build" / ".jupyter_cache")
    removed = {}
    for chapter in sorted((out / "book").glob("*.md")):
        notebook = jupytext.read(chapter)
        stripped, n = strip_solutions(notebook)
        if n:
            jupytext.write(stripped, chapter, fmt="md:myst")
        removed[chapter.stem] = n
    return removed


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=pathlib.Path, default=ROOT / "_build" / "student", help="output folder")
    parser.add_argument("--no-build", action="store_true", help="prepare the sources only")
    args = parser.parse_args(argv)
    removed = prepare(args.out)
    print(f"student sources in {args.out}: removed {sum(removed.values())} solution cells "
          f"({', '.join(f'{k}: {v}' for k, v in removed.items() if v) or 'none'})")
    if args.no_build:
        return 0
    jupyter_book = pathlib.Path(sys.executable).with_name("jupyter-book")
    done = subprocess.run([str(jupyter_book), "build", str(args.out), "-W", "--keep-going"])
    if done.returncode == 0:
        print(f"student edition: {args.out / '_build' / 'html' / 'index.html'}")
    return done.returncode


if __name__ == "__main__":
    sys.exit(main())
