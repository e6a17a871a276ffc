"""Shared pytest set-up: headless matplotlib, the repository on the path, float64 helpers."""

from __future__ import annotations

import os
import pathlib
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
os.environ.setdefault("MPLBACKEND", "Agg")
# Under pytest-xdist every worker (and every chapter kernel it starts, which inherits the
# environment) would otherwise run torch with one thread per core: with -n 2 on 2 cores that
# oversubscribes the CPU, and torch's spinning thread pool then runs 5-50x slower. One thread each.
if "PYTEST_XDIST_WORKER" in os.environ:
    for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(_var, "1")
# Tests import the checkout they live in, even where another copy is installed.
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
# The reproducibility mode before any test module imports torch or numpy: importing the package sets
# its variables, which every chapter kernel the tests start inherits.
import trustnav_core  # noqa: E402,F401


@pytest.fixture
def rng():
    import numpy as np

    return np.random.default_rng(20261212)
