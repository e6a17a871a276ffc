"""Shared pytest set-up: headless matplotlib, the repository on the path, float64 helpers."""

from __future__ import annotations

import os
import pathlib
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
os.environ.setdefault("MPLBACKEND", "Agg")
# Tests import the checkout they live in, even where another copy is installed.
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


@pytest.fixture
def rng():
    import numpy as np

    return np.random.default_rng(20261212)
