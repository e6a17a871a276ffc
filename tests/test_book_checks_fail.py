"""A chapter whose check gives the wrong verdict does not build.

Chapter 1 is executed (as ``tests/test_chapters.py`` does: jupytext → nbclient, ``TRUSTNAV_QUICK=1``)
with one wrong formula planted in its source, in memory — nothing on disk or in this process is
patched (the environment variables of the kernel are set as for the chapters). Each planted bug must stop the chapter at the cell that checks that formula, with an
``AssertionError`` from an inline from-scratch check or a ``CheckFailed`` from
``CheckResult.require()``. The unmodified chapter is executed by ``tests/test_chapters.py``.

Every case stops early in the chapter, so each run takes a few seconds.
"""

from __future__ import annotations

import pathlib

import pytest
from book_fixtures import execute_notebook

ROOT = pathlib.Path(__file__).resolve().parents[1]
CHAPTER = ROOT / "book" / "01_gaussian_products.md"

# A cell inserted after the imports: the kernel's library now returns the printed Eq. 7 covariance
# from product_moments wherever the checks call it (the chapter's own from-scratch code is untouched).
WRONG_LIBRARY = """
import trustnav_core.checks.moments as _checks
from trustnav_core.moments.printed import printed_eq7_cov as _printed
_right = _checks.product_moments
_checks.product_moments = lambda mx, cx, mw, vw: (_right(mx, cx, mw, vw)[0], _printed(mx, cx, mw, vw))
"""

# name: (source line as written in the chapter, planted replacement, exception, text in the message)
PLANTED = {
    "scalar variance without the σx²σw² term": (
        "var_formula = mu_x**2 * sd_w**2 + mu_w**2 * sd_x**2 + sd_x**2 * sd_w**2",
        "var_formula = mu_x**2 * sd_w**2 + mu_w**2 * sd_x**2",
        "AssertionError", "disagrees with Monte Carlo"),
    "Eq. 7 from scratch without its trace term": (
        "return (input_noise + trace_term + mean_term).reshape(n * m, n * m)",
        "return (input_noise + mean_term).reshape(n * m, n * m)",
        "AssertionError", "Eq. 7 from scratch disagrees with Monte Carlo"),
    "library product_moments returning the printed Eq. 7": (
        None, WRONG_LIBRARY, "CheckFailed", "expected PASS"),
}


@pytest.mark.chapter
@pytest.mark.parametrize("case", list(PLANTED), ids=lambda c: c.replace(" ", "-"))
def test_planted_wrong_formula_stops_chapter_1(case, monkeypatch):
    import jupytext
    import nbformat
    from nbclient.exceptions import CellExecutionError

    original, planted, exception, message = PLANTED[case]
    notebook = jupytext.read(CHAPTER)
    code = [c for c in notebook.cells if c.cell_type == "code"]
    if original is None:  # a new cell right after the imports
        notebook.cells.insert(notebook.cells.index(code[0]) + 1, nbformat.v4.new_code_cell(planted))
    else:
        holders = [c for c in code if original in c.source]
        assert len(holders) == 1, f"chapter 1 no longer contains exactly one {original!r}; update this test"
        holders[0].source = holders[0].source.replace(original, planted)

    with pytest.raises(CellExecutionError) as failure:
        execute_notebook(notebook, monkeypatch, CHAPTER.parent, timeout=600)
    assert failure.value.ename == exception, f"{case}: stopped by {failure.value.ename}, expected {exception}"
    assert message in str(failure.value), f"{case}: the chapter stopped for another reason:\n{failure.value}"
    # the chapter stopped at that check: no cell after the failing one ran
    ran = [c for c in notebook.cells if c.cell_type == "code" and c.get("execution_count")]
    assert ran and ran[-1] is not code[-1], f"{case}: chapter 1 ran to its end"
