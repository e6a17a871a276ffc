"""Reading the committed runs of a results folder (the tests that hold them to today's code)."""

from __future__ import annotations

import json
import pathlib

RESULTS = pathlib.Path(__file__).resolve().parents[1] / "results"


def committed_runs(study: str) -> list[tuple[str, int, int, dict]]:
    """``(arm, seed in the folder name, seed in config.json, the rest of config.json)`` of every run
    in ``results/<study>/runs/<arm>-seed<k>/``, sorted by folder name."""
    out = []
    for run in sorted((RESULTS / study / "runs").glob("*-seed*")):
        arm, seed = run.name.rsplit("-seed", 1)
        config = json.loads((run / "config.json").read_text())
        out.append((arm, int(seed), config.pop("seed"), config))
    return out


def committed_book_run(arm: str):
    """``results/book-agents/runs/<arm>-seed1``, the book's committed seed-1 run; the test is
    skipped where the checkout lacks it."""
    import pathlib

    import pytest

    run = pathlib.Path(__file__).resolve().parents[1] / "results" / "book-agents" / "runs" / f"{arm}-seed1"
    if not (run / "best.pt").is_file():
        pytest.skip("committed book agents not present")
    return run
