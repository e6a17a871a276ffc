"""trustnav_core.manifest.source_hash: the fingerprint of the code a committed result came from.
Chapter 7b checks a committed study bit for bit only while it matches, so a reworded docstring or
comment must keep it, and any change to what runs must move it."""

from __future__ import annotations

import pathlib

from trustnav_core.manifest import source_hash

CODE = '''"""A module docstring."""

SCALE = 2.0  # a constant


class Thing:
    """A class docstring."""

    def twice(self, x):
        """A method docstring."""
        return SCALE * x
'''


def fingerprint(tmp_path: pathlib.Path, source: str) -> str:
    package = tmp_path / "trustnav_core"
    package.mkdir(exist_ok=True)
    (package / "thing.py").write_text(source)
    return source_hash(tmp_path)


def test_docstrings_comments_and_layout_do_not_move_the_hash(tmp_path):
    base = fingerprint(tmp_path, CODE)
    reworded = (CODE.replace("A module docstring.", "Reworded, and longer.\n\nWith a second paragraph.")
                .replace('"""A method docstring."""', '"""Other words."""')
                .replace("# a constant", "# [m], a comment that says why")
                .replace("        return SCALE * x", "\n        # blank line and comment above\n        return SCALE * x"))
    assert fingerprint(tmp_path, reworded) == base
    no_docstrings = CODE.replace('    """A class docstring."""\n\n', "").replace('        """A method docstring."""\n', "")
    assert fingerprint(tmp_path, no_docstrings) == base


def test_a_change_to_what_runs_moves_the_hash(tmp_path):
    base = fingerprint(tmp_path, CODE)
    for changed in (CODE.replace("SCALE = 2.0", "SCALE = 2.5"),          # a constant
                    CODE.replace("SCALE * x", "x * SCALE"),              # an expression
                    CODE.replace("def twice", "def double"),             # a name
                    CODE + "\nEXTRA = 1\n",                              # a statement
                    CODE.replace('"""A class docstring."""', "'''A class docstring.'''\n    LIMIT = 3")):
        assert fingerprint(tmp_path, changed) != base, changed
    (tmp_path / "trustnav_core" / "other.py").write_text("X = 1\n")  # a new file
    assert source_hash(tmp_path) != base


def test_a_manifest_records_paths_inside_the_checkout_relative_to_it(tmp_path):
    """Manifests read the same on every machine: a command naming the checkout's own folders by
    absolute path is written relative to the repository root; paths elsewhere are left as given."""
    from trustnav_core.manifest import ROOT, repository_relative, write_manifest

    cmd = f"trustnav competence --out {ROOT}/runs/x --results {ROOT}/results/x --cwd {ROOT}"
    assert repository_relative(cmd) == "trustnav competence --out runs/x --results results/x --cwd ."
    assert repository_relative("trustnav train --out /elsewhere/runs") == "trustnav train --out /elsewhere/runs"
    import json
    write_manifest(tmp_path / "manifest.json", command=f"trustnav train --out {ROOT}/runs/y", configs={}, wall_s=1.0)
    assert json.loads((tmp_path / "manifest.json").read_text())["command"] == "trustnav train --out runs/y"
