"""Run folders that know what they hold (issue 40): run.json, one lock per folder, load_agent's
check of best.pt, and the stray temporaries of a kill (smoke preset, a few episodes)."""

from __future__ import annotations

import csv
import fcntl
import json
import pathlib

import pytest
import torch

from trustnav_core import cli
from trustnav_core.agents import CheckpointError, load_agent, train
from trustnav_core.records import FolderBusyError, RecordError, folder_lock

TINY = {"episodes": 3, "max_steps": 8}


def rows(run: pathlib.Path) -> list[dict]:
    with open(run / "metrics.csv") as f:
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(f)]


def test_a_run_folder_records_agent_preset_seed_config_and_code(tmp_path):
    from trustnav_core.manifest import config_hash, source_hash

    result = train("det-nav", "smoke", 2, tmp_path / "r", progress=False, overrides=TINY)
    record = json.loads((tmp_path / "r" / "run.json").read_text())
    assert {k: record[k] for k in ("agent", "preset", "seed")} == {"agent": "det-nav", "preset": "smoke", "seed": 2}
    assert record["config_sha256"] == config_hash(result.config.to_dict())
    assert record["source_sha256"] == source_hash()


def test_resume_of_another_run_over_a_folder_without_checkpoint_is_refused(tmp_path, capsys):
    """Issue 40, reproduction 1: the old metrics are neither overwritten nor mixed."""
    out = str(tmp_path / "R")
    assert cli.main(["train", "--agent", "det-nav", "--preset", "smoke", "--seed", "1", "--out", out, "--quiet",
                     "--set", "episodes=4", "--set", "max_steps=8"]) == 0
    before = (tmp_path / "R" / "metrics.csv").read_text()
    (tmp_path / "R" / "checkpoint.pt").unlink()
    assert cli.main(["train", "--agent", "trust-nav", "--preset", "smoke", "--seed", "9", "--out", out, "--quiet",
                     "--set", "episodes=1", "--resume"]) == 2
    err = capsys.readouterr().err
    assert "records another run" in err and "agent: 'det-nav' there, 'trust-nav' now" in err and "another --out" in err
    assert (tmp_path / "R" / "metrics.csv").read_text() == before
    # and without --resume: refused as well (files of a run are there)
    assert cli.main(["train", "--agent", "trust-nav", "--preset", "smoke", "--seed", "9", "--out", out, "--quiet"]) == 2
    assert "already holds files of a run" in capsys.readouterr().err


def test_resume_of_the_same_run_without_checkpoint_restarts_it_and_says_so(tmp_path):
    full = train("det-nav", "smoke", 1, tmp_path / "full", progress=False, overrides=TINY)
    train("det-nav", "smoke", 1, tmp_path / "r", progress=False, overrides=TINY)
    (tmp_path / "r" / "checkpoint.pt").unlink()
    with pytest.warns(UserWarning, match="restarts from its first episode"):
        again = train("det-nav", "smoke", 1, tmp_path / "r", progress=False, overrides=TINY, resume=True)
    assert again.finished and rows(tmp_path / "r") == rows(tmp_path / "full") and len(full.metrics) == 3


def test_load_agent_refuses_a_best_pt_left_by_another_run(tmp_path):
    """Issue 40, reproduction 2: best.pt of a det-nav run in a folder that holds a trust-nav run."""
    validating = {**TINY, "eval_every": 8, "eval_episodes": 1, "eval_max_steps": 4}
    train("det-nav", "smoke", 1, tmp_path / "det", progress=False, overrides=validating)
    train("trust-nav", "smoke", 1, tmp_path / "R", progress=False, overrides=TINY)
    assert load_agent(tmp_path / "R").name == "trust-nav"
    (tmp_path / "R" / "best.pt").write_bytes((tmp_path / "det" / "best.pt").read_bytes())
    with pytest.raises(CheckpointError, match="is not a snapshot of the run"):
        load_agent(tmp_path / "R")
    assert load_agent(tmp_path / "det").name == "det-nav"  # its own best.pt is fine
    # the reproduction itself: training trust-nav over the det-nav folder without its checkpoint is refused
    (tmp_path / "det" / "checkpoint.pt").unlink()
    with pytest.raises(RecordError, match="records another run"):
        train("trust-nav", "smoke", 1, tmp_path / "det", progress=False, overrides=TINY, resume=True)


def test_a_second_writer_of_a_run_folder_fails_at_once(tmp_path, capsys):
    """Issue 40, reproduction 5: while another process holds the folder's lock, train refuses
    (no duplicate rows); ensure_trained waits instead (test_agents_training)."""
    out = tmp_path / "R"
    out.mkdir()
    with open(out / ".lock", "a") as other:  # another process's lock: a separate open file description
        fcntl.flock(other, fcntl.LOCK_EX)
        with pytest.raises(FolderBusyError, match="being written by another process"):
            train("det-nav", "smoke", 1, out, progress=False, overrides=TINY)
        assert cli.main(["train", "--agent", "det-nav", "--preset", "smoke", "--out", str(out), "--resume", "--quiet"]) == 2
        assert "another process" in capsys.readouterr().err
        fcntl.flock(other, fcntl.LOCK_UN)
    assert not (out / "metrics.csv").exists()
    with folder_lock(out):  # re-entrant in one process (ensure_trained holds it around train)
        assert train("det-nav", "smoke", 1, out, progress=False, overrides=TINY).finished


def test_resume_removes_the_temporaries_a_kill_left(tmp_path):
    train("det-nav", "smoke", 1, tmp_path / "r", progress=False, overrides=TINY, stop_after=1)
    stray = [tmp_path / "r" / "checkpoint.pt.k1l2.tmp", tmp_path / "r" / "metrics.csv.tmp"]
    for p in stray:
        p.write_bytes(b"torn")
    train("det-nav", "smoke", 1, tmp_path / "r", progress=False, overrides=TINY, resume=True)
    assert not any(p.exists() for p in stray)
    assert not list((tmp_path / "r").glob("*.tmp"))


def test_a_resume_with_other_code_is_refused(tmp_path):
    train("det-nav", "smoke", 1, tmp_path / "r", progress=False, overrides=TINY, stop_after=1)
    record = json.loads((tmp_path / "r" / "run.json").read_text())
    (tmp_path / "r" / "run.json").write_text(json.dumps({**record, "source_sha256": "0123456789abcdef"}))
    with pytest.raises(RecordError, match="the code changed since the run started"):
        train("det-nav", "smoke", 1, tmp_path / "r", progress=False, overrides=TINY, resume=True)
    assert torch.load(tmp_path / "r" / "checkpoint.pt", weights_only=True)["finished"] is False
