"""Every chapter page of the built book offers its chapter as a notebook, in full and as the student
edition (``_ext/notebook_downloads.py``); {cite} and {term} resolve with the repository's config."""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys

import pytest
from book_fixtures import NOTEBOOK_FRONT_MATTER, book_skeleton, build_book

CHAPTER = NOTEBOOK_FRONT_MATTER + """
# A chapter

An {term}`FGSM` step {cite}`one-goodfellow2015fgsm`.

```{code-cell} ipython3
x = 2
```

```{code-cell} ipython3
:tags: [solution]
assert x == 2
```

## References

```{bibliography}
:filter: docname in docnames
:keyprefix: one-
```
"""

GLOSSARY = """# Glossary

```{glossary}
FGSM
  Fast gradient sign method {cite}`gl-goodfellow2015fgsm`.
```

## References

```{bibliography}
:filter: docname in docnames
:keyprefix: gl-
```
"""


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> pathlib.Path:
    src = book_skeleton(tmp_path_factory.mktemp("downloads_book"),
                        "format: jb-book\nroot: book/one\nchapters:\n  - file: book/glossary\n")
    (src / "book").mkdir()
    (src / "book" / "one.md").write_text(CHAPTER)
    (src / "book" / "glossary.md").write_text(GLOSSARY)
    return build_book(src)


@pytest.mark.slow
def test_a_chapter_page_links_its_notebook_and_its_student_edition(built):
    html = (built / "book" / "one.html").read_text()
    assert 'href="../_notebooks/book__one.ipynb" download' in html
    assert 'href="../_notebooks/book__one_student.ipynb" download' in html
    full = json.loads((built / "_notebooks" / "book__one.ipynb").read_text())
    student = json.loads((built / "_notebooks" / "book__one_student.ipynb").read_text())
    tags = [c.get("metadata", {}).get("tags", []) for c in full["cells"]]
    assert ["solution"] in tags
    assert all("solution" not in c.get("metadata", {}).get("tags", []) for c in student["cells"])
    assert len(student["cells"]) == len(full["cells"]) - 1


@pytest.mark.slow
def test_a_plain_page_gets_no_download_and_cite_and_term_resolve(built):
    assert not (built / "_notebooks" / "book__glossary.ipynb").exists()
    html = (built / "book" / "one.html").read_text()
    assert 'href="glossary.html#term-FGSM"' in html
    assert "Goodfellow" in html
