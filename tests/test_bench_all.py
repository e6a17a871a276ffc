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


def test_bench_train_splits_a_real_run_by_phase_and_restores_the_loop(tmp_path):
    """The phase clock times the training loop's own methods, which it puts back afterwards; the run
    it times is the same run (its metrics equal an untimed run's)."""
    from trustnav_core.agents import read_metrics
    from trustnav_core.agents.training import _Run, train
    from trustnav_core.bench import train as bench_train
    from trustnav_core.runtime import LockstepEnvs

    before = (LockstepEnvs.step, _Run._decide, _Run._update)
    with bench_train._phase_clock() as spent:
        train("det-nav", "smoke", 0, tmp_path / "timed", progress=False)
    assert (LockstepEnvs.step, _Run._decide, _Run._update) == before
    assert set(spent) == set(bench_train.PHASES) and all(s > 0 for s in spent.values())
    train("det-nav", "smoke", 0, tmp_path / "plain", progress=False)
    timed, plain = (read_metrics(tmp_path / d).drop(columns="wall_s") for d in ("timed", "plain"))
    assert timed.equals(plain)


def test_train_runs_on_the_threads_it_is_given_and_restores_the_callers(tmp_path, monkeypatch):
    """``train(threads=k)`` (what the ``paper 2 threads`` contender measures) sets torch's intra-op
    threads for the run only; a non-positive or non-int count is refused before anything is written."""
    import pytest
    import torch

    from trustnav_core.agents import training

    seen = []
    go = training._Run.go
    monkeypatch.setattr(training._Run, "go", lambda self, *a: (seen.append(torch.get_num_threads()), go(self, *a))[1])
    before = torch.get_num_threads()
    training.train("det-nav", "smoke", 0, tmp_path / "two", progress=False, threads=2)
    training.train("det-nav", "smoke", 0, tmp_path / "one", progress=False)
    assert seen == [2, 1] and torch.get_num_threads() == before
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="threads must be a positive int"):
            training.train("det-nav", "smoke", 0, tmp_path / "bad", progress=False, threads=bad)
    assert not (tmp_path / "bad").exists()


def test_interleaved_rounds_time_every_contender_in_every_round_both_ways():
    """``call_by_call`` alternates the contenders call by call, and both modes return one time per
    round and contender that is the cost of one call (a contender that sleeps 2 ms reads ≥ 2 ms)."""
    import time

    from trustnav_core.bench.moments import _interleaved_times

    calls = []
    fns = {"a": lambda: calls.append("a"), "slow": lambda: (calls.append("slow"), time.sleep(0.002))}
    for call_by_call in (False, True):
        calls.clear()
        times = _interleaved_times(fns, 3, min_batch_s=0.01, call_by_call=call_by_call)
        assert set(times) == {"a", "slow"} and all(len(v) == 3 for v in times.values())
        assert min(times["slow"]) >= 0.002 > max(times["a"])
        timed = calls[4:]  # after two warm-up calls each
        if call_by_call:  # a, slow, slow, a, a, slow, …: neither always first
            assert timed[:4] == ["a", "slow", "slow", "a"]
        else:  # every cheap call of a round, then the slow one's
            assert timed[:2] == ["a", "a"] and timed.count("slow") >= 3
