"""Sphinx extension: every chapter page offers its chapter as a Jupyter notebook.

When a page whose source is a MyST-markdown notebook (jupytext front matter with a kernelspec) is
written, jupytext converts that source into two ``.ipynb`` files under ``_notebooks/`` of the HTML
output — the chapter as it is, and the student edition (every cell tagged ``solution`` removed, as
``tools/student_edition.py`` does for the whole book) — and a box with a download link to each is
put at the top of the page. The notebooks carry no outputs: they are for running, in a checkout of
the repository with its requirements installed (README, "Working with the book").
"""

from __future__ import annotations

import html
import pathlib

DOWNLOAD_DIR = "_notebooks"
SOLUTION_TAG = "solution"  # the tag tools/student_edition.py strips
CSS = """
.tn-downloads { float: right; margin: 0 0 0.8em 1em; padding: 0.35em 0.7em; font-size: 0.85em;
  border: 1px solid #c8ccd0; border-radius: 4px; background: #f6f8fa; }
.tn-downloads a { margin-left: 0.4em; }
"""


def notebook_names(pagename: str) -> tuple[str, str]:
    """File names of the full and the student notebook of ``pagename`` (unique per page)."""
    stem = pagename.replace("/", "__")
    return f"{stem}.ipynb", f"{stem}_student.ipynb"


def student_notebook(notebook):
    """A copy of ``notebook`` without the cells tagged ``solution``."""
    import copy

    stripped = copy.deepcopy(notebook)
    stripped.cells = [c for c in notebook.cells if SOLUTION_TAG not in c.metadata.get("tags", [])]
    return stripped


def _is_notebook(source: pathlib.Path):
    """The jupytext notebook of a MyST-markdown page, or None for a plain page."""
    import jupytext

    if source.suffix != ".md" or not source.read_text(encoding="utf-8").startswith("---"):
        return None
    notebook = jupytext.read(source)
    return notebook if "kernelspec" in notebook.metadata else None


def _add_links(app, pagename, templatename, context, doctree):
    if doctree is None or app.builder.format != "html" or "body" not in context:
        return
    notebook = _is_notebook(pathlib.Path(app.env.doc2path(pagename)))
    if notebook is None:
        return
    import jupytext

    out = pathlib.Path(app.outdir) / DOWNLOAD_DIR
    out.mkdir(parents=True, exist_ok=True)
    full, student = notebook_names(pagename)
    jupytext.write(notebook, out / full, fmt="ipynb")
    jupytext.write(student_notebook(notebook), out / student, fmt="ipynb")
    up = "../" * pagename.count("/")
    links = (f'<a class="tn-download-notebook" href="{up}{DOWNLOAD_DIR}/{html.escape(full)}" download>chapter (.ipynb)</a>'
             f'<a class="tn-download-student" href="{up}{DOWNLOAD_DIR}/{html.escape(student)}" download>'
             f'student edition (.ipynb)</a>')
    context["body"] = f'<div class="tn-downloads">Run this page in Jupyter: {links}</div>\n' + context["body"]


def _write_css(app, exception):
    if exception is None and app.builder.format == "html":
        static = pathlib.Path(app.outdir) / "_static"
        static.mkdir(parents=True, exist_ok=True)
        (static / "notebook_downloads.css").write_text(CSS)


def setup(app):
    app.connect("html-page-context", _add_links)
    app.connect("build-finished", _write_css)
    app.add_css_file("notebook_downloads.css")
    return {"version": "1.0", "parallel_read_safe": True, "parallel_write_safe": True}
