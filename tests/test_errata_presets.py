"""The settings the errata appendix describes are the presets' settings.

``book/appendix_errata.md`` states in a dictionary ``ROW_SETTINGS`` what its rows 9, 22 and 26 say
about the ``paper`` and ``teaching`` presets (replay capacity, batch, ε schedule, ζ, β, …) and glues
those settings into the table. This test reads that dictionary from the chapter's source (no
execution) and compares every entry with ``get_preset(name, agent).to_dict()``, checks that each
one is shown in the table through its glue key, and that the table has no row describing the
``paper`` preset as free of replay or ε (the contradiction the rows once had).
"""

from __future__ import annotations

import ast
import math
import pathlib
import re

import pytest

from trustnav_core.agents import get_preset

ERRATA = pathlib.Path(__file__).resolve().parents[1] / "book" / "appendix_errata.md"


def row_settings(text: str) -> dict:
    """The literal ``ROW_SETTINGS = {...}`` of the chapter's code cells."""
    import jupytext

    notebook = jupytext.reads(text, fmt="md:myst")
    for cell in notebook.cells:
        if cell.cell_type != "code":
            continue
        for node in ast.walk(ast.parse(cell.source)):
            if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == "ROW_SETTINGS" for t in node.targets):
                return ast.literal_eval(_fold_division(node.value))
    raise AssertionError("the errata defines no ROW_SETTINGS")


def _fold_division(node: ast.expr) -> ast.expr:
    """``1 / 300_000`` → its value, so that ``literal_eval`` accepts the dictionary."""

    class Fold(ast.NodeTransformer):
        def visit_BinOp(self, op):
            self.generic_visit(op)
            if isinstance(op.op, ast.Div) and isinstance(op.left, ast.Constant) and isinstance(op.right, ast.Constant):
                return ast.copy_location(ast.Constant(op.left.value / op.right.value), op)
            return op

    return ast.fix_missing_locations(Fold().visit(node))


def table_rows(text: str) -> dict[int, str]:
    return {int(m.group(1)): m.group(0) for m in re.finditer(r"^\| (\d+) \|.*$", text, re.M)}


def mismatches(settings: dict) -> list[str]:
    out = []
    for (preset, agent), claimed in settings.items():
        actual = get_preset(preset, agent).to_dict()
        for key, value in claimed.items():
            if key not in actual:
                out.append(f"{preset}/{agent}: no setting {key!r}")
            elif not math.isclose(actual[key], value, rel_tol=1e-12):
                out.append(f"{preset}/{agent}: the errata says {key} = {value!r}, the preset has {actual[key]!r}")
    return out


def test_the_errata_settings_are_the_presets():
    assert mismatches(row_settings(ERRATA.read_text())) == []


def test_every_described_setting_is_glued_into_the_table():
    text = ERRATA.read_text()
    table = "\n".join(table_rows(text).values())
    missing = [f"p_{preset}_{key}" for (preset, _), claimed in row_settings(text).items() for key in claimed
               if f"`p_{preset}_{key}" not in table]
    assert missing == [], f"settings stated but not shown in the table: {missing}"


def test_no_row_calls_the_paper_preset_free_of_replay_or_epsilon():
    paper = get_preset("paper", "trust-nav").to_dict()
    assert paper["replay_capacity"] > 0 and paper["epsilon_min"] > 0
    bad = [n for n, row in table_rows(ERRATA.read_text()).items()
           if re.search(r"without (a )?replay|no replay memory|without replay or ε", row)]
    assert bad == [], f"rows {bad} describe the learner as free of replay/ε, but the paper preset replays"


@pytest.mark.parametrize("change", ["replay_capacity", "epsilon_min"])
def test_a_row_that_misstates_a_preset_is_caught(change):
    settings = row_settings(ERRATA.read_text())
    settings[("paper", "trust-nav")][change] = settings[("paper", "trust-nav")][change] * 2 + 1
    assert any(change in m for m in mismatches(settings))
