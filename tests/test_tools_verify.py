"""tools/verify_committed_runs.py: the check that moves a reused study's code hash. A retrain by the
same code is equal to the run; the differential check (``--against``) trains with another copy of
the code in its own process and catches a change that moves training's numbers."""

from __future__ import annotations

import pathlib
import shutil

from book_fixtures import load_tool

ROOT = pathlib.Path(__file__).resolve().parents[1]
RUN = {"episodes": 2, "max_steps": 20}
LEARNER = "trustnav_core/agents/learner.py"
TD_LINE = "b.reward * cfg.reward_scale, v, v_next"  # the first δ of the on-policy update


def _code_copy(dest: pathlib.Path, reward_factor: str | None = None) -> pathlib.Path:
    """A copy of this checkout's ``trustnav_core`` under ``dest``, optionally with every reward
    scaled by ``reward_factor`` in the learner's TD error."""
    shutil.copytree(ROOT / "trustnav_core", dest / "trustnav_core", ignore=shutil.ignore_patterns("__pycache__"))
    if reward_factor is not None:
        learner = dest / LEARNER
        source = learner.read_text()
        assert TD_LINE in source, "the learner's TD line moved: update this test"
        learner.write_text(source.replace(TD_LINE, f"b.reward * cfg.reward_scale * {reward_factor}, v, v_next"))
    return dest


def test_retrain_and_differential_check(tmp_path):
    from trustnav_core.experiments.sweep import ensure_trained

    tool = load_tool("verify_committed_runs")
    run = tmp_path / "results" / "study" / "runs" / "det-nav-seed0"
    ensure_trained("det-nav", "smoke", 0, run, overrides=RUN)

    _, diffs, _ = tool.verify_run(str(run))  # this code, another process: the committed files again
    assert diffs == []
    same = _code_copy(tmp_path / "same")
    _, diffs, _ = tool.verify_run(str(run), str(same), str(tmp_path / "kept"))
    assert diffs == []  # the code that "trained it" and this code agree
    assert (tmp_path / "kept" / "before" / run.name / "metrics.csv").is_file()
    moved = _code_copy(tmp_path / "moved", reward_factor="1.001")
    _, diffs, _ = tool.verify_run(str(run), str(moved))
    assert "metrics.csv" in diffs and "checkpoint.pt" in diffs  # a 0.1 % reward change is not arithmetic-neutral


def test_committed_sweep_written_verified_and_a_changed_row_caught(tmp_path):
    """A study's committed sweep (``sweep/config.json`` over its runs): written by the tool, re-run
    equal row for row, a changed value found and named, and the stamp moving its code hash."""
    import dataclasses
    import json

    from trustnav_core.manifest import source_hash
    from trustnav_core.experiments.sweep import ensure_trained, get_sweep_preset

    tool = load_tool("verify_committed_runs")
    folder = tmp_path / "study"
    ensure_trained("det-nav", "smoke", 0, folder / "runs" / "det-nav-seed0", overrides=RUN)
    config = get_sweep_preset("smoke", agents=("det-nav",), episodes=2, max_steps=15, gaussian_levels=(0.1,),
                              fgsm_levels=(0.05,), pgd_levels=(0.05,), chunk=3)
    (folder / "sweep").mkdir()
    (folder / "sweep" / "config.json").write_text(json.dumps(dataclasses.asdict(config)))
    assert tool.sweep_config(folder) == config

    tool.write_sweep(folder, 1, "test")
    assert {p.name for p in (folder / "sweep").iterdir()} >= {"config.json", "results.csv", "sweep.json", "manifest.json"}
    diffs, _ = tool.verify_sweep(folder, 1)
    assert diffs == []  # another process-free re-run, the same rows

    results = folder / "sweep" / "results.csv"
    lines = results.read_text().splitlines()
    header, first = lines[0].split(","), lines[1].split(",")
    first[header.index("reward")] = repr(float(first[header.index("reward")]) + 1e-9)
    results.write_text("\n".join([lines[0], ",".join(first)] + lines[2:]) + "\n")
    diffs, _ = tool.verify_sweep(folder, 1)
    assert len(diffs) == 1 and "reward" in diffs[0]

    meta = json.loads((folder / "sweep" / "sweep.json").read_text())
    (folder / "sweep" / "sweep.json").write_text(json.dumps({**meta, "source_sha256": "0" * 16}))
    tool.stamp_sweep(folder, "test")
    assert json.loads((folder / "sweep" / "sweep.json").read_text())["source_sha256"] == source_hash()
    assert "moved from 0000000000000000" in json.loads((folder / "sweep" / "manifest.json").read_text())["source_sha256_note"]
