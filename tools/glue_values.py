"""Every glued value of a built book, as JSON: compare two builds number for number.

``python tools/glue_values.py _build [--out glue.json]`` reads the executed notebooks a Jupyter
Book build caches in ``_build/.jupyter_cache`` and writes ``{chapter: {name: text}}``: each value
myst-nb's ``glue`` stored (its ``text/plain`` form, what ``{glue:text}`` prints). With ``--compare
OTHER.json`` it prints the names whose value differs between the two builds and exits 1 if any
does. Timings differ from build to build; ``--ignore REGEX`` leaves matching names out (a
chapter's wall times, say).

A move of code that must not change results (a refactor, a new module layout) is checked this way:
build before, build after, compare.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import re
import sys


def _executed_notebooks(build: pathlib.Path):
    """``(chapter, notebook dict)`` of every executed notebook the build cached: Jupyter Book 1 keeps
    the outputs in ``.jupyter_cache`` (an SQLite index ``global.db`` of source → ``executed/<key>/``)."""
    import sqlite3

    cache = build / ".jupyter_cache"
    with sqlite3.connect(cache / "global.db") as db:
        for uri, key in db.execute("SELECT uri, hashkey FROM nbcache"):
            nb = cache / "executed" / key / "base.ipynb"
            if nb.is_file():
                yield pathlib.Path(uri).stem, json.loads(nb.read_text())


def glue_values(build: pathlib.Path) -> dict[str, dict[str, str]]:
    """``{chapter: {name: text/plain}}`` of every glued output of the book built in ``build``."""
    out: dict[str, dict[str, str]] = {}
    for chapter, nb in sorted(_executed_notebooks(build), key=lambda item: item[0]):
        values = {}
        for cell in nb.get("cells", []):
            for output in cell.get("outputs", []):
                record = output.get("metadata", {}).get("scrapbook", {})
                if "name" in record:
                    text = output.get("data", {}).get(record.get("mime_prefix", "") + "text/plain", "")
                    values[record["name"]] = "".join(text) if isinstance(text, list) else text
        if values:
            out[chapter] = values
    return out


def differences(a: dict, b: dict, ignore: str | None = None) -> list[str]:
    """One line per (chapter, name) present in either whose values differ (or that one lacks)."""
    skip = re.compile(ignore) if ignore else None
    lines = []
    for chapter in sorted(set(a) | set(b)):
        x, y = a.get(chapter, {}), b.get(chapter, {})
        for name in sorted(set(x) | set(y)):
            if skip and skip.search(name):
                continue
            if x.get(name) != y.get(name):
                lines.append(f"{chapter}: {name}: {x.get(name, '(absent)')} -> {y.get(name, '(absent)')}")
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python tools/glue_values.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("build", type=pathlib.Path, help="a Jupyter Book build folder (holds .jupyter_cache/)")
    parser.add_argument("--out", type=pathlib.Path, help="write the values here (default: stdout)")
    parser.add_argument("--compare", type=pathlib.Path, help="a JSON file of another build's values")
    parser.add_argument("--ignore", help="a regular expression of names to leave out of --compare")
    args = parser.parse_args(argv)
    if not (args.build / ".jupyter_cache" / "global.db").is_file():
        parser.error(f"{args.build} has no .jupyter_cache/global.db: build the book first")
    values = glue_values(args.build)
    text = json.dumps(values, indent=1, sort_keys=True, ensure_ascii=False) + "\n"
    if args.out:
        args.out.write_text(text)
    elif not args.compare:
        sys.stdout.write(text)
    if args.compare:
        diff = differences(json.loads(args.compare.read_text()), values, args.ignore)
        print("\n".join(diff) if diff else f"every glued value equal ({sum(map(len, values.values()))} values)")
        return 1 if diff else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
