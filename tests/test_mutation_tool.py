"""tools/mutation.py's own arithmetic: the seeded sample of mutants and the Wilson interval of a
sampled kill rate (the mutation run itself needs mutmut and CPU hours; its report is committed)."""

from __future__ import annotations

import importlib.util
import json
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def tool():
    spec = importlib.util.spec_from_file_location("mutation_tool", ROOT / "tools" / "mutation.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _row(killed, mutants, equivalent=0, timeout=0):
    return {"mutants": mutants, "killed": killed, "timeout": timeout, "equivalent": equivalent, "skipped": 0}


def test_the_sample_is_fixed_by_seed_and_group_and_takes_all_of_a_small_group(tool):
    names = [f"m.x_f__mutmut_{i}" for i in range(1, 301)]
    a = tool.draw_sample("slam", names, 80, 1)
    assert a == tool.draw_sample("slam", list(reversed(names)), 80, 1)  # the candidates' order does not matter
    assert len(a) == len(set(a)) == 80 and set(a) <= set(names) and a == sorted(a)
    assert a != tool.draw_sample("slam", names, 80, 2) and a != tool.draw_sample("moments", names, 80, 1)
    assert tool.draw_sample("reward", names[:30], 80, 1) == sorted(names[:30])


def test_wilson_interval_of_a_kill_rate(tool):
    # closed forms: k = n gives [n / (n + z²), 1]; k = 0 gives [0, z² / (n + z²)]
    z2 = 1.959964**2
    lo, hi = tool.wilson(_row(30, 30))
    assert lo == pytest.approx(30 / (30 + z2)) and hi == 1.0
    lo, hi = tool.wilson(_row(0, 10))
    assert lo == 0.0 and hi == pytest.approx(z2 / (10 + z2))
    lo, hi = tool.wilson(_row(68, 80))  # 85 %, by hand: centre 0.8340, half-width 0.0781
    assert (round(lo, 3), round(hi, 3)) == (0.756, 0.912)
    lo, hi = tool.wilson(_row(70, 82, equivalent=2))  # equivalents leave the denominator
    assert tool.score(_row(70, 82, equivalent=2)) == pytest.approx(70 / 80) and lo < 70 / 80 < hi
    assert tool.wilson(_row(0, 3, equivalent=3)) is None


def test_the_committed_sample_is_a_sample_of_its_recorded_candidates():
    samples = json.loads((ROOT / "results" / "mutation" / "sample.json").read_text())
    assert set(samples) == {"reward", "losses", "attacks", "slam", "moments"}
    for group, s in samples.items():
        assert s["sampled"] == len(s["names"]) == min(s["requested"], s["candidates"]), group
        assert s["names"] == sorted(set(s["names"])), group
