"""Every chapter of ``_toc.yml`` follows the book's template; a chapter missing a part fails.

The parts, and exactly what counts as each (parsed from the MyST source with jupytext; nothing is
executed):

- **learn** — a line that starts ``**What you will learn`` or a heading ``What you will learn``;
- **needs** — a line that starts ``**What you need`` or a heading ``What you need``: what the
  chapter takes from the earlier chapters;
- **checks raise** — a *check cell* is a code cell that calls a check: a function whose name starts
  with ``check_``, or any function of a ``checks``/``check_*`` module (``checks.step13_effect()``).
  It must also contain a *raising statement*: an ``assert``, a ``raise``, a call of a function whose
  name starts with ``require`` (``result.require()``, ``require(...)``, ``require_bound(...)``) or
  ``assert`` (``np.testing.assert_allclose``, ``torch.testing.assert_close``), or
  a call of a helper defined in the chapter whose body contains one of these, or a call of a library
  function documented to raise on failure (``check_installation``, gymnasium's ``check_env``). A helper the chapter
  defines with a name starting ``require`` must itself contain an ``assert`` or ``raise`` (a
  ``require`` that only prints is a check that cannot fail);
- **solutions assert** — every code cell tagged ``solution`` contains a raising statement (as above);
- **summary**, **exercises**, **references** — headings ``Summary``, ``Exercises`` and
  ``References`` (level 2 or 3); the References section holds a ``{bibliography}`` directive;
- **reproducibility note** — at most one ``Reproducibility`` admonition, in the collapsed form
  ``:::{admonition} Reproducibility`` followed by ``:class: dropdown``.

Exemptions (parts that do not apply): the first chapter needs nothing from earlier ones; the root
page (``intro``) and the course plan (``course``) are front matter — no learning goals, needs,
summary, exercises or references of their own; the errata appendix has no exercises (its rows are
checks); the glossary is a list of definitions — only its references apply. The teaching-preset
appendix has every part, exercises included, so it has no exemption.

A chapter restructured in a parallel change may be listed in ``PARALLEL`` (marked ``xfail``) until it
is on the template; none is now.
"""

from __future__ import annotations

import ast
import pathlib
import re

import pytest

from book_fixtures import NOTEBOOK_FRONT_MATTER
from test_chapters import toc_chapters

ROOT = pathlib.Path(__file__).resolve().parents[1]
ALL_PARTS = ("learn", "needs", "checks raise", "solutions assert", "summary", "exercises", "references",
             "reproducibility note")
FRONT_MATTER = {"learn", "needs", "summary", "exercises", "references"}
EXEMPT: dict[str, set[str]] = {
    "intro": FRONT_MATTER,
    "course": FRONT_MATTER,
    "01_gaussian_products": {"needs"},
    "appendix_errata": {"exercises"},
    "glossary": {"learn", "needs", "summary", "exercises"},
}
# chapters another change is restructuring, marked xfail until they are on the template (none now)
PARALLEL: set[str] = set()

LEARN = re.compile(r"^\s*(?:#{1,6}\s+|\*\*)What you will learn", re.M | re.I)
NEEDS = re.compile(r"^\s*(?:#{1,6}\s+|\*\*)What you need", re.M | re.I)
HEADING = {part: re.compile(rf"^#{{2,3}}\s+{word}\b", re.M) for part, word in
           (("summary", "Summary"), ("exercises", "Exercises"), ("references", "References"))}
BIBLIOGRAPHY = re.compile(r"^(?:```|:::)\{bibliography\}", re.M)
REPRO = re.compile(r"^(?:```|:::)\{admonition\}\s*Reproducibility\s*$", re.M)
REPRO_FORM = re.compile(r"^:::\{admonition\} Reproducibility\n:class: dropdown\n", re.M)
CHECK_MODULE = re.compile(r"^checks?(?:_\w+)?$")
# library functions documented to raise on failure (trustnav_core.check_installation: ImportError)
# and gymnasium's env checker (check_env: raises on a broken env)
RAISING_CALLS = {"check_installation", "check_env"}


def _tree(code: str) -> ast.Module | None:
    """The cell's code parsed, IPython magics and shell lines blanked; None if it does not parse."""
    lines = ["" if line.lstrip().startswith(("%", "!")) else line for line in code.splitlines()]
    try:
        return ast.parse("\n".join(lines))
    except SyntaxError:
        return None


def _name(call: ast.Call) -> str:
    func = call.func
    return func.id if isinstance(func, ast.Name) else func.attr if isinstance(func, ast.Attribute) else ""


def _is_check_call(call: ast.Call) -> bool:
    func = call.func
    if _name(call).startswith("check_"):
        return True
    return isinstance(func, ast.Attribute) and isinstance(func.value, ast.Name) and bool(CHECK_MODULE.match(func.value.id))


def _walk_outside_defs(node: ast.AST):
    """``ast.walk`` that does not enter the bodies of functions defined inside ``node``."""
    todo = [node]
    while todo:
        current = todo.pop()
        yield current
        todo.extend(child for child in ast.iter_child_nodes(current)
                    if not isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda, ast.ClassDef)))


def _raises(node: ast.AST, helpers: set[str]) -> bool:
    """Whether ``node`` contains an assert, a raise, a require* call or a call of a raising helper
    (in a cell: outside the functions the cell only defines)."""
    walk = ast.walk if isinstance(node, ast.FunctionDef) else _walk_outside_defs
    for sub in walk(node):
        if isinstance(sub, (ast.Assert, ast.Raise)):
            return True
        if isinstance(sub, ast.Call) and (_name(sub).startswith(("require", "assert")) or _name(sub) in helpers | RAISING_CALLS):
            return True
    return False


def chapter_cells(path: pathlib.Path) -> tuple[str, list]:
    """The chapter's markdown (all markdown cells joined) and its code cells."""
    import jupytext

    text = path.read_text(encoding="utf-8")
    if not text.startswith("---"):
        return text, []
    notebook = jupytext.read(path)
    markdown = "\n".join(c.source for c in notebook.cells if c.cell_type == "markdown")
    return markdown, [c for c in notebook.cells if c.cell_type == "code"]


def template_failures(path: pathlib.Path, exempt: set[str] = frozenset()) -> list[str]:
    """What ``path`` lacks of the template, one line per failure (empty: on the template)."""
    markdown, cells = chapter_cells(path)
    failures: list[str] = []
    want = [p for p in ALL_PARTS if p not in exempt]
    if "learn" in want and not LEARN.search(markdown):
        failures.append('no "What you will learn"')
    if "needs" in want and not NEEDS.search(markdown):
        failures.append('no "What you need" (from the earlier chapters)')
    for part in ("summary", "exercises", "references"):
        if part in want and not HEADING[part].search(markdown):
            failures.append(f'no "{part.capitalize()}" section')
    if "references" in want and HEADING["references"].search(markdown):
        after = markdown[HEADING["references"].search(markdown).start():]
        if not BIBLIOGRAPHY.search(after):
            failures.append("References section without a {bibliography} directive")
    if "reproducibility note" in want:
        notes = REPRO.findall(markdown)
        if len(notes) > 1:
            failures.append(f"{len(notes)} Reproducibility notes (one per chapter)")
        if notes and not REPRO_FORM.search(markdown):
            failures.append('Reproducibility note not in the form ":::{admonition} Reproducibility" + ":class: dropdown"')

    trees = [(i, cell, _tree(cell.source)) for i, cell in enumerate(cells)]
    defs = [d for _, _, t in trees if t is not None for d in ast.walk(t) if isinstance(d, ast.FunctionDef)]
    helpers: set[str] = set()
    for _ in range(3):  # helpers that call raising helpers
        helpers |= {d.name for d in defs if _raises(d, helpers)}
    if "checks raise" in want:
        for d in defs:
            if d.name.startswith("require") and not any(isinstance(s, (ast.Assert, ast.Raise)) for s in ast.walk(d)):
                failures.append(f"helper {d.name}() never raises (a check that cannot fail)")
    for i, cell, tree in trees:
        first = cell.source.strip().splitlines()[0][:70] if cell.source.strip() else ""
        if tree is None:
            continue
        solution = "solution" in cell.metadata.get("tags", [])
        if "solutions assert" in want and solution and not _raises(tree, helpers):
            failures.append(f"solution cell {i} without an assert: {first!r}")
        checks = [c for c in _walk_outside_defs(tree) if isinstance(c, ast.Call) and _is_check_call(c)]
        if "checks raise" in want and checks and not _raises(tree, helpers):
            failures.append(f"check cell {i} ({_name(checks[0])}) without a raising check: {first!r}")
    return failures


def _param(path: pathlib.Path):
    marks = [pytest.mark.xfail(reason="restructured in a parallel change", strict=False)] if path.stem in PARALLEL else []
    return pytest.param(path, id=path.stem, marks=marks)


@pytest.mark.parametrize("chapter", [_param(p) for p in toc_chapters()])
def test_chapter_is_on_the_template(chapter: pathlib.Path):
    failures = template_failures(chapter, EXEMPT.get(chapter.stem, set()))
    assert not failures, f"{chapter.stem} misses parts of the template:\n  " + "\n  ".join(failures)


GOOD = NOTEBOOK_FRONT_MATTER + """
# A chapter

**What you will learn.** Something.

**What you need.** Chapter 1.

```{code-cell} ipython3
def require(ok):
    if not ok:
        raise AssertionError("failed")
r = check_thing()
require(r.passed)
```

## Summary

Done.

## Exercises

```{code-cell} ipython3
:tags: [solution]
assert 1 + 1 == 2
```

## References

```{bibliography}
:filter: docname in docnames
```

:::{admonition} Reproducibility
:class: dropdown
Nothing to reproduce.
:::
"""

BROKEN = {
    'no "What you will learn"': ("**What you will learn.** Something.", "Something."),
    'no "What you need"': ("**What you need.** Chapter 1.", "Chapter 1."),
    'no "Summary" section': ("## Summary", "Done"),
    'no "Exercises" section': ("## Exercises", "Then"),
    'no "References" section': ("## References", "Last"),
    "References section without a {bibliography}": ("```{bibliography}\n:filter: docname in docnames\n```", ""),
    "helper require() never raises": ('        raise AssertionError("failed")', '        print("failed")'),
    "check cell 0 (check_thing) without a raising check": ("require(r.passed)", "print(r.passed)"),
    "solution cell 1 without an assert": ("assert 1 + 1 == 2", "print(1 + 1)"),
    "Reproducibility note not in the form": (":class: dropdown\nNothing", "Nothing"),
}


def test_a_chapter_on_the_template_passes(tmp_path):
    path = tmp_path / "good.md"
    path.write_text(GOOD)
    assert template_failures(path) == []


@pytest.mark.parametrize("expected", list(BROKEN))
def test_a_chapter_missing_a_part_fails(tmp_path, expected):
    old, new = BROKEN[expected]
    assert old in GOOD, old
    path = tmp_path / "broken.md"
    path.write_text(GOOD.replace(old, new))
    failures = template_failures(path)
    assert any(f.startswith(expected) for f in failures), failures


def test_the_course_plan_covers_every_chapter():
    """``course.md``'s syllabus names every page of the table of contents (a lecture, a half-week or
    the background of one), except the front matter and the glossary it refers to throughout."""
    syllabus = (ROOT / "book" / "course.md").read_text().split("## Syllabus", 1)[1].split("\n## ", 1)[0]
    named = set(re.findall(r"\{doc\}`([^`]+)`", syllabus))
    pages = {pathlib.Path(f).stem for f in toc_chapters()} - {"intro", "course", "glossary"}
    assert pages - named == set(), f"chapters without a week in course.md: {sorted(pages - named)}"
