"""tools/glue_values.py: reads the glued values of a built book and tells two builds apart."""

import json

from book_fixtures import load_tool


def _build(tmp_path, name, values):
    """A build folder as Jupyter Book 1 leaves it: the executed notebook in .jupyter_cache, indexed."""
    import sqlite3

    cache = tmp_path / name / ".jupyter_cache"
    (cache / "executed" / "k1").mkdir(parents=True)
    prefix = "application/papermill.record/"
    outputs = [{"output_type": "display_data", "data": {prefix + "text/plain": repr(v)},
                "metadata": {"scrapbook": {"name": k, "mime_prefix": prefix}}} for k, v in values.items()]
    cell = {"cell_type": "code", "source": "", "metadata": {}, "outputs": outputs + [{"output_type": "stream", "text": "x"}]}
    (cache / "executed" / "k1" / "base.ipynb").write_text(json.dumps({"cells": [cell], "metadata": {}, "nbformat": 4,
                                                                       "nbformat_minor": 5}))
    with sqlite3.connect(cache / "global.db") as db:
        db.execute("CREATE TABLE nbcache (pk INTEGER, hashkey TEXT, uri TEXT)")
        db.execute("INSERT INTO nbcache VALUES (1, 'k1', '/somewhere/book/09_robustness.md')")
    return tmp_path / name


def test_equal_builds_compare_equal_and_a_changed_value_is_named(tmp_path, capsys):
    tool = load_tool("glue_values")
    before = _build(tmp_path, "before", {"c1_drop": 0.5, "wall_s": 12.0})
    assert tool.glue_values(before) == {"09_robustness": {"c1_drop": "0.5", "wall_s": "12.0"}}
    tool.main([str(before), "--out", str(tmp_path / "before.json")])
    assert tool.main([str(before), "--compare", str(tmp_path / "before.json")]) == 0
    after = _build(tmp_path, "after", {"c1_drop": 0.6, "wall_s": 13.0})
    assert tool.main([str(after), "--compare", str(tmp_path / "before.json"), "--ignore", "wall"]) == 1
    out = capsys.readouterr().out
    assert "09_robustness: c1_drop: 0.5 -> 0.6" in out and "wall_s" not in out
