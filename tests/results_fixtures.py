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
