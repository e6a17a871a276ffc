"""The built book works offline and shows its tables as tables (``tools/book_html.py``).

Three layers:

- the checker itself, on hand-written pages: it must flag a CDN script, a Markdown table printed as
  a paragraph, and (in a browser) math left untypeset because MathJax could not load offline;
- a tiny book built here from the repository's own ``_config.yml`` (one page with inline and display
  math and a ``display(Markdown(...))`` table): the configuration must serve MathJax from the build
  and render the table — checked statically always, and in headless Chromium when installed;
- the real book in ``_build/html`` when it has been built (the README's book command), every page.

Chromium is Debian's (``apt-get install -y chromium``); without it the browser tests skip and say so.
"""

from __future__ import annotations

import importlib.util
import pathlib
import subprocess
import sys

import pytest
from book_fixtures import NOTEBOOK_FRONT_MATTER, book_skeleton, build_book

ROOT = pathlib.Path(__file__).resolve().parents[1]
BUILT = ROOT / "_build" / "html"
_spec = importlib.util.spec_from_file_location("book_html", ROOT / "tools" / "book_html.py")
book_html = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(book_html)

BROWSER = book_html.find_browser()
needs_browser = pytest.mark.skipif(BROWSER is None, reason="no Chromium on PATH (apt-get install -y chromium)")

TABLE = "| Noise level (std) | Trust-Nav max reward |\\n|---|---|\\n| 0.1 | 914.3 |\\n| 0.5 | 909.0 |"
DEMO_PAGE = NOTEBOOK_FRONT_MATTER + f"""
# Offline demo

Inline math $\\mathbf X\\in\\mathbb R^{{n\\times d}}$ and a display equation:

$$
\\operatorname{{Var}}(xw)=\\mu_x^2\\sigma_w^2+\\mu_w^2\\sigma_x^2+\\sigma_x^2\\sigma_w^2
$$

```{{code-cell}} ipython3
from IPython.display import Markdown, display
display(Markdown("{TABLE}"))
```
"""

CDN_PAGE = """<html><head>
<script defer src="https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-mml-chtml.js"></script>
</head><body><main><p>The product <span class="math notranslate nohighlight">\\(x^\\top w\\)</span>.</p>
<p>| Noise level (std) | Trust-Nav max reward | |---|---| | 0.1 | 914.3 |</p></main></body></html>"""


def test_static_check_flags_a_cdn_and_a_table_printed_as_text():
    problems = book_html.static_problems(CDN_PAGE)
    assert any("cdn.jsdelivr.net" in p for p in problems), problems
    assert any("starts with '|'" in p for p in problems), problems
    clean = CDN_PAGE.replace("https://cdn.jsdelivr.net/npm/mathjax@3/es5/", "_static/mathjax/").replace("<p>| ", "<p>")
    assert book_html.static_problems(clean) == []


def test_static_check_flags_a_glued_number_left_unformatted_in_prose_only():
    page = ("<html><body><p>The error is np.float64(0.7747935576924764) cm.</p>"
            "<div class='cell_output'><pre>{'z': np.float64(1.2)}</pre></div></body></html>")
    problems = book_html.static_problems(page)
    assert problems == ["a glued value printed unformatted: 'np.float64(0.7747935576924764)'"]


@needs_browser
def test_rendered_check_flags_math_that_could_not_load_offline(tmp_path):
    page = tmp_path / "cdn.html"
    page.write_text(CDN_PAGE)
    n_math, problems = book_html.rendered_problems(book_html.rendered_dom(page, BROWSER))
    assert n_math == 1
    assert any("math not typeset" in p for p in problems), problems
    assert any("raw TeX" in p for p in problems), problems


@pytest.fixture(scope="module")
def tiny_book(tmp_path_factory) -> pathlib.Path:
    """A one-page book built with the repository's _config.yml and _ext (about 10 s)."""
    src = book_skeleton(tmp_path_factory.mktemp("tiny_book"), "format: jb-book\nroot: demo\n")
    (src / "demo.md").write_text(DEMO_PAGE)
    return build_book(src)


@pytest.mark.slow
def test_config_serves_mathjax_from_the_build_and_renders_markdown_tables(tiny_book):
    html = (tiny_book / "demo.html").read_text()
    assert book_html.static_problems(html) == []
    assert 'src="_static/mathjax/tex-chtml.js"' in html
    assert (tiny_book / "_static" / "mathjax" / "tex-chtml.js").is_file()
    assert "<table" in html and "914.3" in html


@pytest.mark.slow
@needs_browser
def test_tiny_book_typesets_its_math_offline(tiny_book):
    n_math, problems = book_html.rendered_problems(book_html.rendered_dom(tiny_book / "demo.html", BROWSER))
    assert n_math == 2  # the inline and the display equation
    assert problems == []


built_pages = book_html.book_pages(BUILT) if BUILT.is_dir() else []


@needs_browser
@pytest.mark.skipif(not built_pages, reason="no built book in _build/html (run the README's book command)")
@pytest.mark.parametrize("page", built_pages, ids=lambda p: p.stem)
def test_built_page_renders_offline(page):
    result = book_html.check_page(page, BROWSER)
    assert result["problems"] == [], "\n".join(result["problems"])
