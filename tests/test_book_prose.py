"""The reader's text speaks of the subject, not of the making of the book.

No chapter's prose may talk about how the book was made ("session", "adopted", "an earlier code",
"this run"), quote a commit hash, or name a result folder (``results/...``). Provenance goes in one
collapsed note per chapter, in exactly this form, which is the only place these may appear::

    :::{admonition} Reproducibility
    :class: dropdown
    Which committed result the chapter reads, the command that regenerates it, how to check it.
    :::

Three views of the text are checked:

1. every chapter's Markdown source (code cells and the Reproducibility note left out), always;
2. the built HTML's text (``_build/html``, code-cell inputs and the note left out, printed outputs
   kept), when the book has been built;
3. the executed notebooks' printed outputs (``_build/jupyter_execute``), when they exist.

Each failure names the file and line. The first tests plant a phrase to show the checker can fail.
"""

from __future__ import annotations

import html.parser
import json
import pathlib
import re

import pytest

from test_chapters import toc_chapters

ROOT = pathlib.Path(__file__).resolve().parents[1]
BUILT = ROOT / "_build" / "html"
EXECUTED = ROOT / "_build" / "jupyter_execute"

PATTERNS = {
    "session": re.compile(r"\bsessions?\b", re.I),
    "adopted": re.compile(r"\badopted\b|\bwe adopt\b", re.I),
    "an earlier code": re.compile(r"\ban earlier code\b|\bthe previous code\b", re.I),
    "this run": re.compile(r"\bthis run\b", re.I),
    # seven or more hex digits with at least one letter and one digit: a commit or a hash
    "commit hash": re.compile(r"(?<![\w/.-])(?=[0-9a-f]*[a-f])(?=[0-9a-f]*[0-9])[0-9a-f]{7,40}(?![\w/-])"),
    "result folder": re.compile(r"\bresults/[\w.-]+"),
}
# Roles whose target is a name, not text: {glue:text}`key`, {ref}`label`, {cite}`key`, {term}`word` ...
ROLE_TARGET = re.compile(r"\{[\w:-]+\}`[^`]*`")
NOTE_OPEN = re.compile(r"^(:{3,}|`{3,})\{admonition\}\s+Reproducibility\s*$")
CODE_OPEN = re.compile(r"^(`{3,}|~{3,})\{code-cell\}")


def offending(text: str) -> list[str]:
    """The names of the patterns ``text`` matches."""
    text = ROLE_TARGET.sub(" ", text)
    return [name for name, pattern in PATTERNS.items() if pattern.search(text)]


def prose_lines(source: str) -> list[tuple[int, str]]:
    """(line number, line) of a MyST-markdown chapter's prose: no front matter, no code cells, no
    Reproducibility note. Fenced blocks that are not code cells (``text`` commands, directives) stay:
    they are what the reader reads."""
    lines = source.splitlines()
    out, i = [], 0
    if lines and lines[0].strip() == "---":  # the jupytext front matter
        i = next((j for j in range(1, len(lines)) if lines[j].strip() == "---"), len(lines) - 1) + 1
    while i < len(lines):
        line = lines[i]
        for opener in (CODE_OPEN, NOTE_OPEN):
            m = opener.match(line.strip())
            if m:  # skip to the closing fence of the same character and length
                fence = m.group(1)
                i += 1
                while i < len(lines) and lines[i].strip() != fence:
                    i += 1
                break
        else:
            out.append((i + 1, line))
        i += 1
    return out


def source_problems(path: pathlib.Path) -> list[str]:
    return [f"{path.relative_to(path.parents[1]) if len(path.parents) > 1 else path}:{n}: {', '.join(bad)}: {line.strip()[:120]}"
            for n, line in prose_lines(path.read_text()) if (bad := offending(line))]


class _PageText(html.parser.HTMLParser):
    """The text of a built page's article, without code-cell inputs, the Reproducibility note,
    scripts and styles, as lines."""

    SKIP_CLASSES = ("cell_input", "highlight-ipython3")

    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.lines, self._stack, self._skip_depth, self._in_main = [""], [], None, 0

    def handle_starttag(self, tag, attrs):
        if tag in ("br", "img", "meta", "link", "input", "hr", "wbr"):
            return
        classes = dict(attrs).get("class") or ""
        self._stack.append(tag)
        depth = len(self._stack)
        if tag == "main" or "bd-article" in classes:
            self._in_main += 1
        if self._skip_depth is None and (tag in ("script", "style")
                                         or any(c in classes.split() for c in self.SKIP_CLASSES)
                                         or ("dropdown" in classes.split() and "admonition" in classes.split()
                                             and "reproducibility" in classes.lower())):
            self._skip_depth = depth
        if tag in ("p", "div", "li", "tr", "pre", "h1", "h2", "h3", "h4", "section", "table"):
            self.lines.append("")

    def handle_endtag(self, tag):
        if tag not in self._stack:
            return
        while self._stack:
            depth = len(self._stack)
            top = self._stack.pop()
            if self._skip_depth is not None and depth <= self._skip_depth:
                self._skip_depth = None
            if top == tag:
                break

    def handle_data(self, data):
        if self._skip_depth is None:
            parts = data.split("\n")
            self.lines[-1] += parts[0]
            self.lines.extend(parts[1:])


def html_problems(path: pathlib.Path) -> list[str]:
    page = path.read_text(errors="replace")
    # sphinx-design / jupyter-book dropdown admonitions: mark the Reproducibility one by its title
    page = re.sub(r'(<div class="[^"]*\bdropdown\b[^"]*)("[^>]*>\s*<p class="admonition-title">\s*Reproducibility)',
                  r"\1 reproducibility\2", page)
    parser = _PageText()
    parser.feed(page)
    return [f"{path}:{n}: {', '.join(bad)}: {line.strip()[:120]}"
            for n, line in enumerate(parser.lines, 1) if (bad := offending(line))]


def notebook_problems(path: pathlib.Path) -> list[str]:
    """Printed outputs of an executed notebook: streams and text/plain or text/html results."""
    nb = json.loads(path.read_text())
    problems = []
    for c, cell in enumerate(nb.get("cells", [])):
        if cell.get("cell_type") != "code":
            continue
        for output in cell.get("outputs", []):
            texts = []
            if output.get("output_type") == "stream":
                texts.append(output.get("text", ""))
            data = output.get("data", {})
            for mime in ("text/plain", "text/html", "text/markdown"):
                if mime in data and not (mime == "text/plain" and "text/html" in data):
                    texts.append(data[mime])
            for text in texts:
                text = "".join(text) if isinstance(text, list) else text
                text = re.sub(r"<[^>]+>", " ", text) if "<" in text else text
                for n, line in enumerate(text.splitlines(), 1):
                    if bad := offending(line):
                        problems.append(f"{path}: cell {c}, output line {n}: {', '.join(bad)}: {line.strip()[:120]}")
    return problems


CHAPTERS = toc_chapters()


# --- the checker can fail -------------------------------------------------------------------------

PLANTED = """---
jupytext:
  text_representation:
    extension: .md
    format_name: myst
---
# A chapter

Good prose about the subject, with a {glue:text}`this_run_key` and a {ref}`sec-session`.

```{code-cell} ipython3
RESULTS = "results/study"  # code may name the folder; this run of code is not prose
```

:::{admonition} Reproducibility
:class: dropdown
The chapter reads `results/study` (commit 031d195); `python -m x` regenerates it.
:::

In this run the robot drove well.
"""


def test_the_checker_flags_a_planted_phrase_and_names_its_line(tmp_path):
    page = tmp_path / "book" / "planted.md"
    page.parent.mkdir()
    page.write_text(PLANTED)
    problems = source_problems(page)
    assert len(problems) == 1, problems
    assert problems[0].startswith("book/planted.md:20: this run"), problems
    for phrase, name in (("a later session showed", "session"), ("the rule we adopted", "adopted"),
                         ("trained by an earlier code", "an earlier code"), ("exported at commit 031d195a", "commit hash"),
                         ("see results/competence-tiebreak", "result folder")):
        page.write_text(PLANTED.replace("Good prose about the subject", phrase))
        assert any(f":9: {name}" in p for p in source_problems(page)), (phrase, source_problems(page))


def test_words_that_are_not_process_language_pass():
    for text in ("a result of 1500 steps", "decade", "the robot's run of 20 episodes", "a run's kept snapshot",
                 "seed 1e-4", "added 0xff", "{glue:text}`results_adopted`", "committed results", "cafe 12"):
        assert offending(text) == [], text


def test_the_html_and_notebook_checkers_flag_planted_text(tmp_path):
    page = tmp_path / "planted.html"
    page.write_text('<html><body><main><p>Fine text.</p><div class="cell_input"><pre>results/study</pre></div>'
                    '<div class="cell_output"><pre>exported at commit 031d195a</pre></div>'
                    '<div class="admonition dropdown"><p class="admonition-title">Reproducibility</p>'
                    "<p>reads results/study</p></div><p>an earlier code did it</p></main></body></html>")
    problems = html_problems(page)
    assert [p.split(": ")[1] for p in problems] == ["commit hash", "an earlier code"], problems
    nb = tmp_path / "planted.ipynb"
    nb.write_text(json.dumps({"cells": [{"cell_type": "code", "source": "print(x)", "outputs": [
        {"output_type": "stream", "name": "stdout", "text": ["ok\n", "reused: results/book-agents/runs\n"]}]}]}))
    assert [p.split(": ")[2] for p in notebook_problems(nb)] == ["result folder"], notebook_problems(nb)


# --- the book ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("chapter", CHAPTERS, ids=[c.stem for c in CHAPTERS])
def test_chapter_prose_has_no_process_language(chapter):
    problems = source_problems(chapter)
    assert not problems, "process language in the reader's text (move provenance to the Reproducibility note):\n" + "\n".join(problems)


@pytest.mark.parametrize("chapter", CHAPTERS, ids=[c.stem for c in CHAPTERS])
def test_built_page_has_no_process_language(chapter):
    page = BUILT / chapter.relative_to(ROOT).with_suffix(".html")
    if not page.is_file():
        pytest.skip(f"{page.relative_to(ROOT)} not built (jupyter-book build .)")
    problems = html_problems(page)
    assert not problems, "\n".join(problems)


@pytest.mark.parametrize("chapter", CHAPTERS, ids=[c.stem for c in CHAPTERS])
def test_executed_outputs_have_no_process_language(chapter):
    notebook = EXECUTED / chapter.relative_to(ROOT).with_suffix(".ipynb")
    if not notebook.is_file():
        pytest.skip(f"{notebook.relative_to(ROOT)} not executed (jupyter-book build .)")
    problems = notebook_problems(notebook)
    assert not problems, "\n".join(problems)
