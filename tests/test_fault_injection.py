"""SIGKILL a tiny training run and a tiny study mid-write, resume, and compare with the uninterrupted
one (issue 40, item 5). The kill is injected in a child process: the N-th write of a checkpoint is
cut in half before the kill (a torn temporary file beside the intact old checkpoint), or the N-th
CSV append writes half of its bytes before the kill (a torn last line)."""

from __future__ import annotations

import csv
import os
import pathlib
import signal
import subprocess
import sys

import pytest

from trustnav_core.agents import train

TINY = {"episodes": 4, "max_steps": 8}

def killed(mode: str, target: str, nth: int, job: str, out: pathlib.Path) -> None:
    """Run ``job`` ("train" or "study", into ``out``) in a child process whose ``nth`` write of a
    file named ``target`` is torn by a SIGKILL (``mode``: "write", an atomic checkpoint write;
    "append", a CSV append)."""
    child = (f"import sys; sys.path.insert(0, {str(pathlib.Path(__file__).parent)!r}); import test_fault_injection as t; "
             f"t._tear({mode!r}, {target!r}, {nth}); t.JOBS[{job!r}](t.pathlib.Path({str(out)!r}))")
    proc = subprocess.run([sys.executable, "-c", child], capture_output=True, text=True, timeout=120)
    assert proc.returncode == -signal.SIGKILL, proc.stderr[-2000:]


def _tear(mode: str, target: str, nth: int) -> None:
    import trustnav_core.agents.checkpoint as ck
    import trustnav_core.agents.runfiles as rf
    import trustnav_core.records as rec

    calls = [0]

    def due(path) -> bool:
        if pathlib.Path(path).name != target:
            return False
        calls[0] += 1
        return calls[0] == nth

    real_write, real_append = ck._atomic_write, rec.append_rows

    def torn_write(path, write):  # the checkpoint's temporary file half written, then the kill
        if not due(path):
            return real_write(path, write)

        def half(f):
            write(f)
            f.flush()
            f.truncate(f.tell() // 2)
            os.fsync(f.fileno())
            os.kill(os.getpid(), signal.SIGKILL)
        return real_write(path, half)

    def torn_append(path, columns, rows, **kw):  # half of the append's bytes reach the file, then the kill
        if not rows or not due(path):
            return real_append(path, columns, rows, **kw)
        probe = pathlib.Path(f"{path}.probe")
        real_append(probe, columns, rows, **{**kw, "header": False})
        data = probe.read_bytes()
        probe.unlink()
        with open(path, "ab") as f:
            f.write(data[:len(data) // 2])
            f.flush()
            os.fsync(f.fileno())
        os.kill(os.getpid(), signal.SIGKILL)

    if mode == "write":
        ck._atomic_write = torn_write
    else:
        rec.append_rows = rf.append_rows = torn_append


def table(path: pathlib.Path, drop=("wall_s", "eval_s", "train_wall_s")) -> list[dict]:
    with open(path) as f:
        return [{k: v for k, v in r.items() if k not in drop} for r in csv.DictReader(f)]


def consistent_run(run: pathlib.Path) -> None:
    import torch

    assert not list(run.glob("*.tmp")) and not list(run.glob("*.probe"))
    ckpt = torch.load(run / "checkpoint.pt", weights_only=True)
    assert ckpt["finished"] and len(table(run / "metrics.csv")) == ckpt["episodes_done"]


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    """The uninterrupted training run and study, once for every kill below."""
    root = tmp_path_factory.mktemp("uninterrupted")
    train("det-nav", "smoke", 3, root / "run", progress=False, overrides=TINY)
    study(root / "study")
    return root


def study(folder: pathlib.Path) -> None:
    """A tiny study: one arm, one seed, two conditions, two 10-step episodes each."""
    from trustnav_core.experiments.study import STUDY_SWEEP, run_study

    config = STUDY_SWEEP.replace(preset="smoke", episodes=2, max_steps=10, seeds=(1,), gaussian_levels=(0.2,),
                                 fgsm_levels=(), fgsm_common_levels=(), pgd_common_levels=(), chunk=2)
    run_study(folder / "runs", folder / "res", arms=("det-nav",), workers=1, engine="serial", progress=False,
              config=config, gate=(1, 10), train_overrides={"episodes": 3, "max_steps": 8})


JOBS = {"train": lambda out: train("det-nav", "smoke", 3, out, progress=False, overrides=TINY), "study": study}


# each SIGKILL costs a fresh process (~9 s on two shared cores): one per writer here, and the
# on-disk state of the other kill points is built directly below (a kill only leaves files behind)
@pytest.mark.parametrize("mode,target,nth", [("write", "checkpoint.pt", 2)], ids=["during-a-checkpoint-write"])
def test_a_training_run_killed_mid_write_resumes_to_the_uninterrupted_run(tmp_path, uninterrupted, mode, target, nth):
    from trustnav_core.agents.runfiles import run_differences

    run, full = tmp_path / "killed", uninterrupted / "run"
    killed(mode, target, nth, "train", run)
    if mode == "write":
        assert list(run.glob("*.tmp")), "the kill must leave the torn temporary checkpoint behind"
    else:
        assert not (run / "metrics.csv").read_bytes().endswith(b"\n"), "the kill must tear the last line"
    resumed = train("det-nav", "smoke", 3, run, progress=False, overrides=TINY, resume=True)
    assert resumed.finished
    assert table(run / "metrics.csv") == table(full / "metrics.csv")
    assert run_differences(run, full) == []
    consistent_run(run)


@pytest.mark.parametrize("target,nth", [("results.csv", 2)], ids=["during-a-sweep-append"])
def test_a_study_killed_mid_write_resumes_to_the_uninterrupted_study(tmp_path, uninterrupted, target, nth):
    killed("append", target, nth, "study", tmp_path)
    study(tmp_path)  # resume
    for name in ("runs/competence.csv", "runs/episodes.csv", "res/sweep/results.csv"):
        assert table(tmp_path / name) == table(uninterrupted / "study" / name), name
    consistent_run(tmp_path / "runs" / "det-nav-seed1")
    assert not list((tmp_path / "res" / "sweep").rglob("*.tmp"))
    assert not list((tmp_path / "res" / "sweep" / "journal").glob("*.csv"))


def test_a_training_run_torn_during_a_metrics_append_resumes_to_the_uninterrupted_run(tmp_path, uninterrupted):
    """What a kill during a metrics.csv append leaves: a torn last line after the last checkpoint."""
    run = tmp_path / "killed"
    train("det-nav", "smoke", 3, run, progress=False, overrides=TINY, stop_after=1)
    with open(run / "metrics.csv", "a") as f:
        f.write("3,40,8,-1.5,0.")
    train("det-nav", "smoke", 3, run, progress=False, overrides=TINY, resume=True)
    assert table(run / "metrics.csv") == table(uninterrupted / "run" / "metrics.csv")
    consistent_run(run)


def test_a_study_torn_between_and_during_competence_appends_resumes_to_the_uninterrupted_study(tmp_path, uninterrupted):
    """What a kill in the competence phase leaves: the unit's episode rows written, its row torn."""
    import shutil

    full = uninterrupted / "study"
    (tmp_path / "runs").mkdir()
    shutil.copytree(full / "runs" / "det-nav-seed1", tmp_path / "runs" / "det-nav-seed1")
    shutil.copy(full / "runs" / "episodes.csv", tmp_path / "runs" / "episodes.csv")
    text = (full / "runs" / "competence.csv").read_text()
    (tmp_path / "runs" / "competence.csv").write_text(text[:len(text) - 40])
    study(tmp_path)
    for name in ("runs/competence.csv", "runs/episodes.csv", "res/sweep/results.csv"):
        assert table(tmp_path / name) == table(full / name), name
