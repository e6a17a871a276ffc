"""Rows keyed on everything that made them, loaders that refuse torn data (issue 40, items 2–3)."""

from __future__ import annotations

import csv
import json
import pathlib

import pytest

from trustnav_core.records import RecordError, append_rows, read_table, repair_tail

SMALL = {"episodes": 2, "max_steps": 6}
GATE = (1, 10)  # one greedy test episode of 10 steps


def competence(out, overrides=SMALL, agents=("det-nav",), preset="smoke"):
    from trustnav_core.experiments.study import run_competence

    return run_competence(agents, [0], out, preset, overrides, workers=1, engine="serial", progress=False, gate=GATE)


def test_competence_rows_carry_config_and_code_and_a_rerun_with_another_config_is_refused(tmp_path):
    """Issue 40, reproduction 3: a rerun with another --set into the same --out neither reuses the
    other config's rows nor retrains over its runs."""
    from trustnav_core.manifest import config_hash, source_hash
    from trustnav_core.agents.runfiles import resolve_config

    out = tmp_path / "gate"
    (row,) = competence(out)
    assert row["config_sha256"] == config_hash(resolve_config("det-nav", "smoke", SMALL).to_dict())
    assert row["source_sha256"] == source_hash()
    before = (out / "competence.csv").read_text()
    with pytest.raises(RecordError, match="config_sha256 .* another config"):
        competence(out, {**SMALL, "gamma": 0.5})
    assert (out / "competence.csv").read_text() == before
    assert competence(out)[0]["driving"] == row["driving"]  # the same config: its row, nothing re-run
    # rows another code made are refused too
    text = before.replace(row["source_sha256"], "0123456789abcdef")
    (out / "competence.csv").write_text(text)
    with pytest.raises(RecordError, match="another code"):
        competence(out)


def test_competence_refuses_a_run_folder_of_another_config_before_any_work(tmp_path):
    from trustnav_core.agents import train

    out = tmp_path / "gate"
    train("det-nav", "smoke", 0, out / "det-nav-seed0", progress=False, overrides={**SMALL, "gamma": 0.5})
    with pytest.raises(RecordError, match="records config"):
        competence(out)
    assert not (out / "competence.csv").exists()  # nothing measured, nothing written


def test_competence_manifest_is_built_from_the_rows_present(tmp_path):
    """With --results, the manifest's configs are those the rows' runs trained (not the preset named)."""
    from trustnav_core.experiments.study import export_results

    out, res = tmp_path / "gate", tmp_path / "res"
    rows = competence(out, {**SMALL, "gamma": 0.5})
    export_results(out, res, rows, ["--x"], 1.0, "teaching", None, keep_seeds=[], workers=1)
    manifest = json.loads((res / "manifest.json").read_text())
    assert manifest["configs"]["det-nav"]["preset"] == "smoke" and manifest["configs"]["det-nav"]["gamma"] == 0.5
    assert manifest["config_hashes"]["det-nav"] == rows[0]["config_sha256"]


def test_competence_cli_checks_its_arguments_before_any_file(tmp_path, capsys):
    from trustnav_core.cli import main as trustnav

    out = tmp_path / "never"
    for argv, message in ((["--seeds", "5-2"], "is empty"), (["--seeds", "a-b"], "is not a seed"),
                          (["--seeds", "1-2-3"], "is not a seed"), (["--seeds", "1,1"], "twice"),
                          (["--workers", "0"], "positive integer")):
        with pytest.raises(SystemExit):
            trustnav(["competence", "--out", str(out), *argv])
        assert message in capsys.readouterr().err
    (tmp_path / "file").write_text("")
    assert trustnav(["competence", "--out", str(tmp_path / "file" / "sub"), "--seeds", "0"]) == 2
    assert "--out" in capsys.readouterr().err
    assert trustnav(["competence", "--out", str(out), "--seeds", "0", "--preset", "smoke", "--set", "moment_rule=unscented",
                 "--agents", "det-nav"]) == 2
    assert "det-nav does not use it (only trust-nav)" in capsys.readouterr().err
    assert not out.exists()


# ------------------------------------------------------------------------------- loaders
def test_load_study_refuses_a_cut_or_torn_results_file(tmp_path):
    """Issue 40, reproduction 4: half of sweep/results.csv used to move the endpoints without a word."""
    from trustnav_core.experiments import study as sa
    from trustnav_core.experiments.study import write_synthetic_study

    path = write_synthetic_study(tmp_path / "s", seeds=2, episodes=2)
    sa.load_study(path)  # whole: fine
    results = path / "sweep" / "results.csv"
    lines = results.read_text().splitlines(keepends=True)
    results.write_text("".join(lines[:len(lines) // 2]))
    with pytest.raises(RecordError, match=r"missing.*restore it from git"):
        sa.load_study(path)
    results.write_text("".join(lines) + lines[-1])  # a row twice
    with pytest.raises(RecordError, match="1 twice"):
        sa.load_study(path)
    results.write_text("".join(lines)[:-10])  # torn last line
    with pytest.raises(RecordError, match="torn"):
        sa.load_study(path)
    results.write_text("".join(lines[:3]) + lines[3].replace(",", ",,", 1) + "".join(lines[4:]))
    with pytest.raises(RecordError, match="line 4"):
        sa.load_study(path)
    results.write_text("".join(lines))
    (path / "manifest.json").write_text("{not json")
    with pytest.raises(RecordError, match="manifest.json is not readable JSON"):
        sa.load_study(path)


def test_load_study_refuses_malformed_competence_and_anchors(tmp_path):
    from trustnav_core.experiments import study as sa
    from trustnav_core.experiments.study import write_synthetic_study

    path = write_synthetic_study(tmp_path / "s", seeds=2, episodes=2)
    comp = (path / "competence.csv").read_text()
    (path / "competence.csv").write_text(comp.replace("\ntrust-nav,0,", "\ntrust-nav,zero,", 1))
    with pytest.raises(RecordError, match=r"field 'seed': expected a number, found 'zero'"):
        sa.load_study(path)
    (path / "competence.csv").write_text("agent,seed\n")
    with pytest.raises(RecordError, match="lacks \\['competent'\\]"):
        sa.load_study(path)
    (path / "competence.csv").write_text(comp)
    (path / "anchors.json").write_text('{"random_return": "low", "reference_return": 1}')
    with pytest.raises(RecordError, match="random_return"):
        sa.load_study(path)


def test_read_metrics_refuses_malformed_rows_instead_of_nan(tmp_path):
    from trustnav_core.agents import read_metrics, train

    train("det-nav", "smoke", 0, tmp_path / "r", progress=False, overrides=SMALL)
    path = tmp_path / "r" / "metrics.csv"
    good = path.read_text()
    assert read_metrics(tmp_path / "r").notna().any(axis=None)
    lines = good.splitlines(keepends=True)
    path.write_text(lines[0] + lines[1].rsplit(",", 3)[0] + "\n")  # a row short of fields
    with pytest.raises(RecordError, match="line 2: 13 fields, expected 16"):
        read_metrics(tmp_path / "r")
    path.write_text(lines[0] + lines[1].replace(lines[1].split(",")[3], "lots", 1))
    with pytest.raises(RecordError, match="field 'reward': expected a number, found 'lots'"):
        read_metrics(tmp_path / "r")


def test_appends_are_whole_lines_and_a_torn_tail_is_refused_until_repaired(tmp_path):
    path = tmp_path / "t.csv"
    append_rows(path, ("a", "b"), [{"a": 1, "b": 2.5}])
    append_rows(path, ("a", "b"), [{"a": 3, "b": float("nan")}])
    assert read_table(path)[1][1]["a"] == 3
    with open(path, "a") as f:
        f.write("4,")  # a kill during an append
    with pytest.raises(RecordError, match="torn"):
        append_rows(path, ("a", "b"), [{"a": 5, "b": 1.0}])
    with pytest.raises(RecordError, match="line 4: the last line is torn"):
        read_table(path)
    assert [r["a"] for r in read_table(path, torn_tail="drop")[1]] == [1, 3]
    assert repair_tail(path) and not repair_tail(path)
    append_rows(path, ("a", "b"), [{"a": 5, "b": 1.0}])
    assert [r["a"] for r in read_table(path)[1]] == [1, 3, 5]


def test_sweep_results_with_a_malformed_row_in_the_middle_are_refused(tmp_path):
    from trustnav_core.experiments import sweep as sw

    path = tmp_path / "results.csv"
    row = {c: 0 for c in sw.RESULT_COLUMNS} | {"agent": "det-nav", "perturbation": "none", "level": 0.0}
    sw._write_all(path, [row, {**row, "episode": 1}])
    text = path.read_text().splitlines(keepends=True)
    path.write_text(text[0] + text[1][:20] + "\n" + text[2])
    with pytest.raises(RecordError, match="line 2"):
        sw.read_results(path)
    with pytest.raises(RecordError, match="line 2"):  # not only the last line may be dropped on resume
        sw.read_results(path, torn_tail="drop")
