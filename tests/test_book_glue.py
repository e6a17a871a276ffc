"""Computed prose: every ``{glue}`` key a chapter's text uses is glued by one of its own cells, and
chapters that have been converted quote no typed measurement.

The rules, checked statically (jupytext parse plus ``ast``; nothing executes):

1. **Every key exists.** Each ``{glue}``/``{glue:text}``/``{glue:md}``/``{glue:figure}`` key used in
   a chapter's Markdown (roles, and ``glue`` directives) must be glued by a code cell of the *same*
   chapter: a call ``glue("key", ...)`` — or a call of a helper defined in the chapter whose body
   calls ``glue`` — with the key as a string literal, or as an f-string whose literal parts match
   (``f"e2_z_{c:g}"`` glues ``e2_z_0.3``). A key that no cell glues renders as an error in the book.
2. **No typed measurements in converted chapters.** In the chapters of ``CONVERTED`` the prose
   (Markdown outside math, code and glue roles) may not contain a z-score written as a number
   (``z = 2.13``, ``|z| = 572``) nor a percentage (``36 %``, ``≈0.5%``), unless that exact
   text is listed in the chapter's ``STATED`` allowance: numbers that are inputs, not outputs
   (a noise model's "2 %"), or the paper's own quoted figures. Everything measured is glued.
"""

from __future__ import annotations

import ast
import pathlib
import re

import jupytext
import pytest

from test_chapters import toc_chapters

ROOT = pathlib.Path(__file__).resolve().parents[1]

GLUE_ROLE = re.compile(r"\{glue(?::(?:text|md|any|figure|math))?\}`([^`]+)`")
GLUE_DIRECTIVE = re.compile(r"^[`:]{3,}\{glue(?::(?:figure|math|md|any))?\}\s+(\S+)", re.M)
TYPED_Z = re.compile(r"(?:\|z\||\\\|z\\\||\bz)\s*[=≈]\s*[−+-]?\d")
TYPED_PERCENT = re.compile(r"[≈~]?[−+-]?\d+(?:[.,]\d+)?(?:\s?[–-]\s?\d+(?:[.,]\d+)?)?\s?%")
# Markdown spans that are not prose: inline/display math, code, glue roles and cross-references.
NOT_PROSE = re.compile(r"\$\$.*?\$\$|\$[^$\n]+\$|```.*?```|`[^`\n]*`", re.S)

# Chapters whose measured numbers are all glued (the others are being converted).
CONVERTED = ("05_world", "07c_active_slam", "10_beyond_the_paper", "appendix_errata")
# Typed percentages that are inputs or quotations, per chapter (exact text as matched).
STATED = {
    "05_world": {"2 %"},  # the odometry noise model: 2 % of the distance, 2 % of the angle
    "07c_active_slam": {"95 %"},  # the confidence level of the intervals (an input)
    "appendix_errata": {"≈8 %", "≈18 %", "−8 %", "−18 %", "≈0.5 %", "≈14 %", "−14 %"},  # the paper's text
}


def _key_pattern(node: ast.expr) -> re.Pattern | None:
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return re.compile(re.escape(node.value))
    if isinstance(node, ast.JoinedStr):
        parts = [re.escape(v.value) if isinstance(v, ast.Constant) else ".+" for v in node.values]
        return re.compile("".join(parts))
    return None


def _code(cell) -> str:
    # IPython magics and shell escapes are not Python
    return "\n".join("" if line.lstrip().startswith(("%", "!")) else line for line in cell.source.splitlines())


def glued_keys(notebook) -> list[re.Pattern]:
    """Patterns of the keys a notebook's code cells glue."""
    trees = [ast.parse(_code(c)) for c in notebook.cells if c.cell_type == "code"]

    def name(call: ast.Call) -> str | None:
        f = call.func
        return f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else None

    gluers = {"glue"}
    for tree in trees:
        for fn in ast.walk(tree):
            if isinstance(fn, ast.FunctionDef) and any(isinstance(n, ast.Call) and name(n) == "glue" for n in ast.walk(fn)):
                gluers.add(fn.name)
    patterns = []
    for tree in trees:
        for node in ast.walk(tree):
            if isinstance(node, ast.Call) and name(node) in gluers and node.args:
                pattern = _key_pattern(node.args[0])
                if pattern is not None:
                    patterns.append(pattern)
    return patterns


def used_keys(notebook) -> set[str]:
    text = "\n".join(c.source for c in notebook.cells if c.cell_type == "markdown")
    roles = {m.group(1).split(":")[0].strip() for m in GLUE_ROLE.finditer(text)}
    return roles | set(GLUE_DIRECTIVE.findall(text))


def typed_measurements(notebook, allowed: set[str]) -> list[str]:
    found = []
    for cell in notebook.cells:
        if cell.cell_type != "markdown":
            continue
        prose = NOT_PROSE.sub(" ", cell.source)
        found += [m.group(0) for m in TYPED_Z.finditer(prose)]
        found += [m.group(0).strip() for m in TYPED_PERCENT.finditer(prose) if m.group(0).strip() not in allowed]
    return found


CHAPTERS = toc_chapters()


@pytest.mark.parametrize("chapter", CHAPTERS, ids=lambda p: p.stem)
def test_every_glue_key_is_glued_by_the_chapter(chapter):
    notebook = jupytext.read(chapter)
    patterns = glued_keys(notebook)
    missing = sorted(k for k in used_keys(notebook) if not any(p.fullmatch(k) for p in patterns))
    assert missing == [], f"{chapter.name}: prose uses glue keys no cell glues: {missing}"


@pytest.mark.parametrize("stem", CONVERTED)
def test_converted_chapter_types_no_measured_number(stem):
    notebook = jupytext.read(ROOT / "book" / f"{stem}.md")
    typed = typed_measurements(notebook, STATED.get(stem, set()))
    assert typed == [], f"{stem}: typed measurements in the prose (glue them, or list an input in STATED): {typed}"


def test_rules_catch_a_missing_key_and_a_typed_number():
    notebook = jupytext.reads(
        "---\njupytext:\n  text_representation:\n    format_name: myst\nkernelspec:\n  display_name: Python 3\n  language: python\n  name: python3\n---\n\n"
        "The error is {glue:text}`err:.1f` % and {glue:text}`z_0.3:.2f`; the printed form has z = 572 and 36 %.\n\n"
        "```{code-cell} ipython3\nfrom myst_nb import glue\nc = 0.3\nglue(f'z_{c:g}', 1.0)\n```\n",
        fmt="myst",
    )
    patterns = glued_keys(notebook)
    assert [k for k in sorted(used_keys(notebook)) if not any(p.fullmatch(k) for p in patterns)] == ["err"]
    assert typed_measurements(notebook, set()) == ["z = 5", "36 %"]
