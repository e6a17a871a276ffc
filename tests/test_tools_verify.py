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
    from trustnav_core.experiments.runs import ensure_trained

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
