"""``bench all``: the ratios every benchmark reports end up in one Markdown table (no timing here)."""

import importlib

from trustnav_core import bench
from trustnav_core.bench import all as bench_all


def test_every_benchmark_has_quick_settings():
    assert set(bench_all.QUICK) == set(bench.BENCHMARKS) - {"all"}


def test_the_table_puts_each_target_beside_min_median_max(monkeypatch, tmp_path):
    def fake_main(argv):
        print("fake output", argv)
        bench.report("fake", "step / cast", [2.5, 3.5, 2.0], "<= 3")
        bench.report("fake", "steps/s", [3100, 3300, 3200], ">= 3000")
        bench.report("fake", "context", [1.5])
        return 0

    monkeypatch.setitem(bench.BENCHMARKS, "env", ("tests.fake", "fake"))
    monkeypatch.setattr(importlib, "import_module", lambda name: type("M", (), {"main": staticmethod(fake_main)}))
    out = tmp_path / "all.md"
    assert bench_all.main(["--quick", "--only", "env", "--out", str(out)]) == 0
    text = out.read_text()
    assert "| fake | step / cast | <= 3 | 2.00 | 2.50 | 3.50 | no |" in text
    assert "| fake | steps/s | >= 3000 | 3,100 | 3,200 | 3,300 | yes |" in text
    assert "| fake | context | — | 1.50 | 1.50 | 1.50 | — |" in text
    assert "fake output ['--steps', '500'" in text
