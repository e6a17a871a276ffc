"""results/README.md indexes every committed result folder: each folder is a row (with the chapter or
test that reads it and the command that regenerates it), and each row names a folder that exists."""

import pathlib
import re

RESULTS = pathlib.Path(__file__).resolve().parents[1] / "results"


def test_every_result_folder_is_indexed_and_every_indexed_folder_exists():
    rows = re.findall(r"^\| `([^`/]+)/` \| ([^|]+) \| ([^|]+) \| ([^|]+) \|$", (RESULTS / "README.md").read_text(), re.M)
    listed = [name for name, *_ in rows]
    assert len(listed) == len(set(listed)), "a folder is listed twice"
    on_disk = sorted(p.name for p in RESULTS.iterdir() if p.is_dir())
    assert sorted(listed) == on_disk
    for name, readers, command, size in rows:
        assert readers.strip() and command.strip() and re.fullmatch(r"\s*[\d.]+ [KM]B\s*", size), name
