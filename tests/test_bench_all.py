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


def test_the_stored_monte_carlo_references_are_the_ones_this_code_looks_up(tmp_path):
    """Chapter 10 reads results/mc-references by key: each of its three references must be stored
    under the key today's policy, states and seeds give (else the chapter silently samples it, a
    minute each), and a store is only ever read for its own key."""
    import json
    import pathlib

    import torch

    from trustnav_core.bench.references import CHAPTER_SAMPLES, chapter_references, policy_reference, reference_key

    store = pathlib.Path(__file__).resolve().parents[1] / "results" / "mc-references"
    listed = json.loads((store / "manifest.json").read_text())["configs"]["references"]
    keys = [reference_key(net, x, pose, CHAPTER_SAMPLES, 1) for _, _, net, x, pose in chapter_references()]
    assert sorted(f"{k}.pt" for k in keys) == sorted(listed) == sorted(p.name for p in store.glob("*.pt"))
    for key in keys:
        cov = torch.load(store / f"{key}.pt", weights_only=True)
        assert cov.shape == (2, 3, 3) and cov.dtype == torch.float64
        assert torch.equal(cov, cov.transpose(-1, -2)) and bool((torch.linalg.eigvalsh(cov) > -1e-12).all())
    # a file under another key is never read: a fake store of zeros is used only under its own key
    _, _, net, x, pose = chapter_references()[0]
    torch.save(torch.zeros(2, 3, 3, dtype=torch.float64), tmp_path / f"{reference_key(net, x, pose, 1000, 1)}.pt")
    assert not policy_reference(net, x, pose, 1000, 1, tmp_path).any()
    assert policy_reference(net, x, pose, 1000, 2, tmp_path).abs().sum() > 0
