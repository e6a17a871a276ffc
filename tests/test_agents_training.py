"""Training from the CLI and the API on the lockstep runtime: files, checkpoints, resume, determinism,
bad input (smoke preset)."""

from __future__ import annotations

import csv
import json
import pathlib
import subprocess
import sys

import pytest
import torch

from trustnav_core import cli
from trustnav_core.agents import CheckpointError, load_agent, train
from trustnav_core.agents.runfiles import METRIC_COLUMNS, REPRODUCIBLE_METRICS, VALIDATION_COLUMNS, run_differences
from trustnav_core.records import folder_lock

# every column but the wall clock must agree between runs that are meant to be identical
REPRODUCIBLE = list(REPRODUCIBLE_METRICS)
# the smoke preset with a replay memory: exercises Table 1's update path
REPLAY = {"replay_capacity": 64, "batch_size": 8, "learning_starts": 8, "gae_lambda": 0.0, "episodes": 3}


def rows(path, name: str = "metrics.csv") -> list[dict]:
    with open(pathlib.Path(path) / name) as f:
        return list(csv.DictReader(f))


def strip(rs):
    return [{k: r[k] for k in REPRODUCIBLE} for r in rs]


@pytest.mark.parametrize("agent", ["trust-nav", "det-nav"])
def test_cli_smoke_writes_metrics_config_and_a_weights_only_checkpoint(tmp_path, agent, capsys):
    out = tmp_path / "run"
    assert cli.main(["train", "--agent", agent, "--preset", "smoke", "--seed", "3", "--out", str(out), "--quiet"]) == 0
    assert f"{agent} smoke seed 3" in capsys.readouterr().out
    table = rows(out)
    assert len(table) == 3 and list(table[0]) == list(METRIC_COLUMNS)
    assert all(int(r["steps"]) >= 1 for r in table)
    config = json.loads((out / "config.json").read_text())
    assert config["agent"] == agent and config["preset"] == "smoke" and config["seed"] == 3
    ckpt = torch.load(out / "checkpoint.pt", weights_only=True)  # only tensors and plain containers
    assert ckpt["format"] == "trustnav-checkpoint" and ckpt["finished"] is True and ckpt["episodes_done"] == 3
    assert len(ckpt["metrics"]) == 3
    loaded = load_agent(out)
    assert loaded.name == agent
    assert all(not p.requires_grad for p in loaded.actor.parameters())


def test_cli_module_is_cheap_to_import():
    code = "import sys, trustnav_core.cli, trustnav_core.agents.cli; assert 'torch' not in sys.modules, 'torch imported'"
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True).returncode == 0


VECTOR = {"num_envs": 3, "episodes": 7, "rollout_steps": 8}  # 3 env slots: a checkpoint lands mid-episode


@pytest.mark.parametrize("agent,overrides", [("trust-nav", None), ("det-nav", REPLAY), ("det-nav", VECTOR),
                                              ("trust-nav", {**VECTOR, "minibatch_size": 8}),
                                              ("bbb", VECTOR), ("mc-dropout", VECTOR)],
                         ids=["on-policy", "replay", "3-envs", "3-envs-minibatch", "bbb", "mc-dropout"])
def test_resume_after_a_kill_equals_the_uninterrupted_run(tmp_path, agent, overrides):
    """Killed right after its first checkpoint, with episodes still running in their env slots, a
    resumed run replays them and goes on number for number (metrics, networks, torch's generator:
    the sampled baselines draw weights or masks from it)."""
    full = train(agent, "smoke", 5, tmp_path / "full", progress=False, overrides=overrides)
    killed = train(agent, "smoke", 5, tmp_path / "killed", progress=False, overrides=overrides, stop_after=1)
    assert not killed.finished
    ckpt = torch.load(tmp_path / "killed" / "checkpoint.pt", weights_only=True)
    assert ckpt["runner"]["episodes"], "the kill must leave an episode running, or resume is not tested"
    assert len(rows(tmp_path / "killed")) < len(full.metrics)
    resumed = train(agent, "smoke", 5, tmp_path / "killed", progress=False, overrides=overrides, resume=True)
    assert resumed.finished
    assert strip(rows(tmp_path / "killed")) == strip(rows(tmp_path / "full"))
    a, b = load_agent(tmp_path / "full"), load_agent(tmp_path / "killed")
    for (name, p), q in zip(a.actor.state_dict().items(), b.actor.state_dict().values()):
        assert torch.equal(p, q), name
    if overrides and overrides.get("replay_capacity"):
        assert (tmp_path / "killed" / "replay.npz").is_file()
    assert sorted(int(r["episode"]) for r in rows(tmp_path / "full")) == list(range(len(full.metrics)))


def test_resume_discards_rows_written_after_the_last_checkpoint(tmp_path):
    """A kill between checkpoints leaves metrics.csv ahead of checkpoint.pt; resume rebuilds it from the
    checkpoint and re-runs those episodes identically."""
    ov = {**VECTOR, "checkpoint_every": 2}
    train("det-nav", "smoke", 2, tmp_path / "full", progress=False, overrides=ov)
    train("det-nav", "smoke", 2, tmp_path / "k", progress=False, overrides=ov, stop_after=1)
    saved = torch.load(tmp_path / "k" / "checkpoint.pt", weights_only=True)
    assert saved["updates"] == 2
    with open(tmp_path / "k" / "metrics.csv", "a") as f:  # an episode that ended after the checkpoint
        f.write(",".join("99" for _ in METRIC_COLUMNS) + "\n")
    train("det-nav", "smoke", 2, tmp_path / "k", progress=False, overrides=ov, resume=True)
    assert strip(rows(tmp_path / "k")) == strip(rows(tmp_path / "full"))


def test_same_seed_same_metrics_other_seed_other_metrics(tmp_path):
    a = train("trust-nav", "smoke", 7, tmp_path / "a", progress=False)
    b = train("trust-nav", "smoke", 7, tmp_path / "b", progress=False)
    c = train("trust-nav", "smoke", 8, tmp_path / "c", progress=False)
    assert strip(rows(tmp_path / "a")) == strip(rows(tmp_path / "b"))
    assert strip(rows(tmp_path / "a")) != strip(rows(tmp_path / "c"))
    assert len(a.metrics) == len(b.metrics) == len(c.metrics) == 3


def test_torch_threads_restored_after_training(tmp_path):
    before = torch.get_num_threads()
    train("det-nav", "smoke", 0, tmp_path / "r", progress=False, overrides={"episodes": 1})
    assert torch.get_num_threads() == before


@pytest.mark.parametrize("argv,message", [
    (["--agent", "ppo"], "invalid choice"),
    (["--preset", "huge"], "invalid choice"),
    (["--seed", "-1"], "non-negative"),
    (["--seed", "x"], "non-negative"),
])
def test_bad_options_are_rejected_by_the_parser(tmp_path, argv, message, capsys):
    base = {"--agent": "det-nav", "--preset": "smoke", "--seed": "0", "--out": str(tmp_path / "r")}
    for key, value in zip(argv[::2], argv[1::2]):
        base[key] = value
    with pytest.raises(SystemExit) as exc:
        cli.main(["train", *[x for kv in base.items() for x in kv]])
    assert exc.value.code == 2 and message in capsys.readouterr().err


@pytest.mark.parametrize("extra,message", [
    (["--set", "nonsense=1"], "unknown config key 'nonsense'"),
    (["--set", "gamma=abc"], "cannot read 'abc' as float"),
    (["--set", "gamma=1.5"], "gamma must lie in [0, 1)"),
    (["--set", "episodes"], "KEY=VALUE"),
    (["--tensorboard"], "pip install tensorboard"),
])
def test_bad_values_give_a_clear_error(tmp_path, extra, message, capsys, monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "tensorboard" else real(name, *a))
    code = cli.main(["train", "--agent", "det-nav", "--preset", "smoke", "--out", str(tmp_path / "r"), "--quiet", *extra])
    assert code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "r" / "checkpoint.pt").exists()


def test_existing_run_needs_resume_and_the_same_options(tmp_path, capsys):
    out = str(tmp_path / "r")
    base = ["train", "--agent", "det-nav", "--preset", "smoke", "--out", out, "--quiet"]
    assert cli.main(base) == 0
    assert cli.main(base) == 2 and "pass --resume" in capsys.readouterr().err
    assert cli.main(base + ["--resume", "--seed", "4"]) == 2 and "--seed 0, not 4" in capsys.readouterr().err
    assert cli.main(base + ["--resume", "--set", "gamma=0.9"]) == 2 and "another config" in capsys.readouterr().err
    assert cli.main(["train", "--agent", "trust-nav", "--preset", "smoke", "--out", out, "--resume", "--quiet"]) == 2
    assert "holds a det-nav run" in capsys.readouterr().err
    assert cli.main(base + ["--resume"]) == 0  # finished: nothing to do, exits cleanly


def test_corrupt_truncated_and_foreign_checkpoints_are_refused(tmp_path):
    train("det-nav", "smoke", 0, tmp_path / "r", progress=False, overrides={"episodes": 1})
    good = (tmp_path / "r" / "checkpoint.pt").read_bytes()
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"this is not a checkpoint")
    with pytest.raises(CheckpointError, match="not a readable trustnav checkpoint"):
        load_agent(bad)
    bad.write_bytes(good[: len(good) // 2])
    with pytest.raises(CheckpointError, match="corrupt or truncated"):
        load_agent(bad)
    torch.save({"state_dict": {"w": torch.zeros(2)}}, bad)
    with pytest.raises(CheckpointError, match="not a trustnav checkpoint"):
        load_agent(bad)
    ckpt = torch.load(tmp_path / "r" / "checkpoint.pt", weights_only=True)
    ckpt["actor"] = {"0.weight_mean": torch.zeros(1)}
    torch.save(ckpt, bad)
    with pytest.raises(CheckpointError, match="do not fit"):
        load_agent(bad)
    ckpt = torch.load(tmp_path / "r" / "checkpoint.pt", weights_only=True)
    ckpt["config"]["gamma"] = 7.0
    torch.save(ckpt, bad)
    with pytest.raises(CheckpointError, match="config is not valid"):
        load_agent(bad)
    with pytest.raises(FileNotFoundError):
        load_agent(tmp_path / "nowhere.pt")
    # resuming from a corrupt checkpoint fails clearly too, and leaves the file alone
    (tmp_path / "r" / "checkpoint.pt").write_bytes(good[:100])
    with pytest.raises(CheckpointError):
        train("det-nav", "smoke", 0, tmp_path / "r", progress=False, overrides={"episodes": 1}, resume=True)
    assert (tmp_path / "r" / "checkpoint.pt").read_bytes() == good[:100]


def test_missing_replay_memory_is_a_clear_error(tmp_path):
    train("det-nav", "smoke", 0, tmp_path / "r", progress=False, overrides=REPLAY, stop_after=1)
    (tmp_path / "r" / "replay.npz").unlink()
    with pytest.raises(CheckpointError, match="replay memory"):
        train("det-nav", "smoke", 0, tmp_path / "r", progress=False, overrides=REPLAY, resume=True)


def test_ensure_trained_trains_once_then_loads(tmp_path, monkeypatch):
    from trustnav_core.experiments import sweep as runs

    a = runs.ensure_trained("det-nav", "smoke", 1, tmp_path / "r")
    calls = []
    monkeypatch.setattr(runs, "train", lambda *args, **kw: calls.append(args))
    b = runs.ensure_trained("det-nav", "smoke", 1, tmp_path / "r")
    assert calls == [] and b.name == "det-nav"
    for p, q in zip(a.actor.parameters(), b.actor.parameters()):
        assert torch.equal(p, q)
    with pytest.raises(CheckpointError, match="another run"):
        runs.ensure_trained("det-nav", "smoke", 2, tmp_path / "r")


def test_ensure_trained_waits_for_a_run_another_caller_is_training(tmp_path, monkeypatch):
    """Two chapters executed side by side (tools/build_book.py) may ask for the same agent: the
    second waits on the run directory's lock and loads what the first trained, instead of training
    the same run into the same files at the same time."""
    import threading

    from trustnav_core.agents.runfiles import resolve_config
    from trustnav_core.experiments import sweep as runs

    trained = []
    real_train = runs.train
    monkeypatch.setattr(runs, "train", lambda agent, *a, **kw: (trained.append(agent), real_train(agent, *a, **kw)))
    out, loaded = tmp_path / "r", []
    waiter = threading.Thread(target=lambda: loaded.append(runs.ensure_trained("det-nav", "smoke", 3, out)))
    with folder_lock(out, wait=True):  # the first caller, mid-training
        waiter.start()
        waiter.join(1.0)
        assert waiter.is_alive() and not (out / "checkpoint.pt").exists()  # blocked, not training
        runs._load_or_train("det-nav", resolve_config("det-nav", "smoke", None), 3, out, False, "error")
    waiter.join(120)
    assert not waiter.is_alive() and trained == ["det-nav"]  # trained once; the waiter loaded it
    assert loaded[0].name == "det-nav"


def test_validation_lockstep_equals_one_episode_at_a_time_with_act(tmp_path):
    """validate() runs its episodes in lockstep with one batched forward; the score must equal the
    same episodes (stream "validation": its seeds and its start split) driven one at a time by Agent.act."""
    from trustnav_core.agents import get_preset, make_agent
    from trustnav_core.agents.training import training_env, validate
    from trustnav_core.runtime import episode_seed

    cfg = get_preset("smoke", "trust-nav").replace(eval_every=10, eval_episodes=3, eval_max_steps=60)
    torch.manual_seed(0)
    agent = make_agent("trust-nav", cfg)
    total = 0.0
    env = training_env(cfg, cfg.eval_max_steps)
    for j in range(cfg.eval_episodes):
        obs, _ = env.reset(seed=episode_seed(4, "validation", j)[0], options={"start_split": "validation"})
        for _ in range(cfg.eval_max_steps):
            obs, r, term, trunc, _ = env.step(agent.act(obs))
            total += r
            if term or trunc:
                break
    assert validate(agent, cfg, 4) == pytest.approx(total / cfg.eval_episodes, rel=1e-12)


def test_validation_snapshots_survive_resume(tmp_path):
    ov = {**VECTOR, "eval_every": 30, "eval_episodes": 2, "eval_max_steps": 20}
    train("det-nav", "smoke", 3, tmp_path / "full", progress=False, overrides=ov)
    train("det-nav", "smoke", 3, tmp_path / "k", progress=False, overrides=ov, stop_after=2)
    train("det-nav", "smoke", 3, tmp_path / "k", progress=False, overrides=ov, resume=True)
    assert strip(rows(tmp_path / "k")) == strip(rows(tmp_path / "full"))
    full_val, resumed_val = rows(tmp_path / "full", "validation.csv"), rows(tmp_path / "k", "validation.csv")
    assert len(full_val) >= 2 and resumed_val == full_val and list(full_val[0]) == list(VALIDATION_COLUMNS)
    scores = [float(r["val_reward"]) for r in full_val]
    assert float(full_val[-1]["best_val_reward"]) == max(scores)
    best = torch.load(tmp_path / "full" / "best.pt", weights_only=True)["validation"]
    last_best = len(scores) - 1 - scores[::-1].index(max(scores))  # a tie replaces the snapshot (score >= best)
    assert best["reward"] == max(scores) and best["env_steps"] == int(full_val[last_best]["env_steps"])


def test_a_finished_run_extended_to_a_larger_budget_equals_the_longer_run(tmp_path):
    """runfiles.is_extension: a finished run resumed with only total_steps raised goes on from its
    saved state, and ends number for number where a run given the larger budget from the start
    ends (metrics, validations, networks); ensure_trained continues it instead of retraining."""
    from trustnav_core.agents import get_preset, read_validation
    from trustnav_core.agents.runfiles import is_extension
    from trustnav_core.experiments.sweep import ensure_trained

    ov = {**VECTOR, "episodes": 1000, "max_steps": 10, "eval_every": 24, "eval_episodes": 2, "eval_max_steps": 20}
    short, long = {**ov, "total_steps": 48}, {**ov, "total_steps": 96}
    train("det-nav", "smoke", 4, tmp_path / "long", progress=False, overrides=long)
    first = train("det-nav", "smoke", 4, tmp_path / "ext", progress=False, overrides=short)
    assert first.finished and len(rows(tmp_path / "ext")) < len(rows(tmp_path / "long"))
    ckpt = torch.load(tmp_path / "ext" / "checkpoint.pt", weights_only=True)
    cfg_long = get_preset("smoke", "det-nav").replace(**long)
    assert is_extension(ckpt["config"], cfg_long, int(ckpt["env_steps"]))
    assert not is_extension(ckpt["config"], cfg_long.replace(lr_actor=1e-2), int(ckpt["env_steps"]))  # not only the budget
    assert not is_extension(ckpt["config"], cfg_long.replace(total_steps=24), int(ckpt["env_steps"]))  # not larger
    ensure_trained("det-nav", "smoke", 4, tmp_path / "ext", overrides=long, on_mismatch="error")
    assert strip(rows(tmp_path / "ext")) == strip(rows(tmp_path / "long"))
    # the continued run's config.json is the larger budget's, as the longer run's is
    assert (tmp_path / "ext" / "config.json").read_text() == (tmp_path / "long" / "config.json").read_text()
    assert read_validation(tmp_path / "ext").equals(read_validation(tmp_path / "long"))
    a, b = load_agent(tmp_path / "long", which="last"), load_agent(tmp_path / "ext", which="last")
    for (name, p), q in zip(a.actor.state_dict().items(), b.actor.state_dict().values()):
        assert torch.equal(p, q), name


def _committed_study(tmp_path, code: str):
    """A one-run "study" in tmp_path/results/study: a finished smoke run and a manifest naming ``code``."""
    import json

    from trustnav_core.experiments import sweep as runs

    run = tmp_path / "results" / "study" / "runs" / "det-nav-seed0"
    runs.ensure_trained("det-nav", "smoke", 0, run, overrides={"episodes": 1, "max_steps": 5})
    (run.parent.parent / "manifest.json").write_text(json.dumps({"source_sha256": code}))
    return run


def test_ensure_trained_reuses_a_committed_run_of_this_code_and_config(tmp_path, monkeypatch):
    from trustnav_core.experiments import sweep as runs
    from trustnav_core.manifest import source_hash

    committed = _committed_study(tmp_path, source_hash())
    monkeypatch.setattr(runs, "train", lambda *a, **kw: pytest.fail("a reusable committed run was retrained"))
    monkeypatch.delenv(runs.LIVE_ENV, raising=False)
    out = tmp_path / "book" / "det-nav-seed0"
    agent = runs.ensure_trained("det-nav", "smoke", 0, out, overrides={"episodes": 1, "max_steps": 5}, committed=committed)
    assert runs.reused_from(out)["committed"] == str(committed)
    assert (out / "metrics.csv").read_bytes() == (committed / "metrics.csv").read_bytes()
    for p, q in zip(agent.actor.parameters(), runs.load_agent(committed).actor.parameters()):
        assert torch.equal(p, q)


def test_ensure_trained_replaces_a_local_run_of_an_older_config_by_the_committed_run(tmp_path, monkeypatch):
    """The book's cache after a preset change: the local run is of the old config, the committed
    study of the new one. The committed run replaces the stale one instead of a retrain."""
    from trustnav_core.experiments import sweep as runs
    from trustnav_core.manifest import source_hash

    committed = _committed_study(tmp_path, source_hash())
    out = tmp_path / "book" / "det-nav-seed0"
    runs.ensure_trained("det-nav", "smoke", 0, out, overrides={"episodes": 1, "max_steps": 4})  # the "old" config
    assert runs.reused_from(out) is None
    monkeypatch.setattr(runs, "train", lambda *a, **kw: pytest.fail("a reusable committed run was retrained"))
    monkeypatch.delenv(runs.LIVE_ENV, raising=False)
    with pytest.raises(runs.CheckpointError):  # on_mismatch="error" keeps the local files and says so
        runs.ensure_trained("det-nav", "smoke", 0, out, overrides={"episodes": 1, "max_steps": 5}, committed=committed)
    runs.ensure_trained("det-nav", "smoke", 0, out, overrides={"episodes": 1, "max_steps": 5}, committed=committed,
                        on_mismatch="retrain")
    assert runs.reused_from(out)["committed"] == str(committed)
    assert (out / "metrics.csv").read_bytes() == (committed / "metrics.csv").read_bytes()


@pytest.mark.parametrize("why", ["other code", "other config", "other seed", "live", "code changed since"])
def test_ensure_trained_trains_when_the_committed_run_is_not_what_it_would_train(tmp_path, monkeypatch, why):
    from trustnav_core.experiments import sweep as runs
    from trustnav_core.manifest import source_hash

    committed = _committed_study(tmp_path, "0123456789abcdef" if why == "other code" else source_hash())
    trained = []
    real_train = runs.train
    monkeypatch.setattr(runs, "train", lambda *a, **kw: (trained.append(a[0]), real_train(*a, **kw)))
    monkeypatch.delenv(runs.LIVE_ENV, raising=False)
    out = tmp_path / "book" / "det-nav-seed0"
    overrides = {"episodes": 1, "max_steps": 6 if why == "other config" else 5}
    if why in ("live", "code changed since"):  # reused first; then TRUSTNAV_LIVE=1, or an edit to the code
        runs.ensure_trained("det-nav", "smoke", 0, out, overrides=overrides, committed=committed)
        assert runs.reused_from(out) is not None and trained == []
        if why == "live":
            monkeypatch.setenv(runs.LIVE_ENV, "1")
        else:
            monkeypatch.setattr(runs, "_code", lambda: "fedcba9876543210")
    runs.ensure_trained("det-nav", "smoke", 1 if why == "other seed" else 0, out, overrides=overrides,
                        committed=committed, on_mismatch="retrain")
    assert trained == ["det-nav"] and runs.reused_from(out) is None


def test_run_differences_names_what_a_rerun_changed(tmp_path):
    """The same seed twice: no difference; another seed: metrics and weights differ; a missing
    snapshot, or a wall time alone, are told apart correctly."""
    import pandas as pd

    small = {"episodes": 2, "max_steps": 8}
    for name, seed in (("a", 0), ("b", 0), ("c", 1)):
        train("det-nav", "smoke", seed, tmp_path / name, progress=False, overrides=small)
    assert REPRODUCIBLE == [c for c in METRIC_COLUMNS if c != "wall_s"]
    assert run_differences(tmp_path / "a", tmp_path / "b") == []
    diffs = run_differences(tmp_path / "c", tmp_path / "a")
    assert "metrics.csv" in diffs and "checkpoint.pt" in diffs
    m = pd.read_csv(tmp_path / "b" / "metrics.csv")
    m["wall_s"] += 100.0  # not reproducible, not compared
    m.to_csv(tmp_path / "b" / "metrics.csv", index=False)
    assert run_differences(tmp_path / "b", tmp_path / "a") == []
    (tmp_path / "b" / "checkpoint.pt").unlink()
    assert run_differences(tmp_path / "b", tmp_path / "a") == ["checkpoint.pt"]


def test_keeps_snapshot_by_each_rule_ties_to_the_later():
    """The selection rule of best.pt (TrainConfig.select_on): "reward" alone, or "driving" first."""
    import math

    from trustnav_core.agents.training import keeps_snapshot

    best = {"reward": 100.0, "driving": 0.5}
    assert keeps_snapshot("reward", best, 0.0, 100.0)  # a tie goes to the later snapshot
    assert not keeps_snapshot("reward", best, 1.0, 99.0)  # driving more does not count under "reward"
    assert keeps_snapshot("driving", best, 1.0, -50.0)  # drives more: kept despite a lower reward
    assert not keeps_snapshot("driving", best, 0.0, 500.0)  # drives less: not kept despite a higher one
    assert keeps_snapshot("driving", best, 0.5, 100.0) and not keeps_snapshot("driving", best, 0.5, 99.9)
    # the first validation, and a run resumed from a checkpoint that predates the "driving" key
    assert keeps_snapshot("driving", {"reward": -math.inf, "env_steps": -1}, 0.0, -1e9)


def test_select_on_driving_keeps_the_snapshot_that_drives(tmp_path, monkeypatch):
    """Scripted validations through the real loop: best.pt and validation.csv follow select_on, and
    val_driving counts the episodes without a collision that covered >= 30 m."""
    from trustnav_core.agents import training
    from trustnav_core.agents.checkpoint import load_checkpoint

    # per validation: (reward, [(collisions, distance [m]) of each episode])
    script = [(50.0, [(0, 10.0), (0, 5.0)]), (20.0, [(0, 31.0), (1, 40.0)]), (10.0, [(0, 30.0), (0, 45.0)]),
              (90.0, [(0, 2.0), (0, 1.0)]), (10.0, [(0, 35.0), (0, 60.0)])]
    calls = iter(script)

    def scripted(agent, cfg, seed, envs=None, *, results=False):
        reward, episodes = next(calls, (-1e9, [(1, 0.0), (1, 0.0)]))  # after the script: never kept
        return [{"reward": reward, "collisions": c, "distance": d} for c, d in episodes]

    monkeypatch.setattr(training, "validate", scripted)
    ov = {**VECTOR, "episodes": 1000, "max_steps": 10, "total_steps": 150, "eval_every": 16, "eval_episodes": 2,
          "eval_max_steps": 750}
    kept = {}
    for rule in ("reward", "driving"):
        calls = iter(script)
        train("det-nav", "smoke", 3, tmp_path / rule, progress=False, overrides={**ov, "select_on": rule})
        val = list(csv.DictReader((tmp_path / rule / "validation.csv").open()))
        assert len(val) >= len(script) and [float(r["val_driving"]) for r in val] == [0.0, 0.5, 1.0, 0.0, 1.0] + [0.0] * (len(val) - 5)
        kept[rule] = load_checkpoint(tmp_path / rule / "best.pt")["validation"]
    steps = [int(r["env_steps"]) for r in val]
    assert kept["reward"]["env_steps"] == steps[3] and kept["reward"]["reward"] == 90.0
    assert kept["driving"]["env_steps"] == steps[4] and kept["driving"]["driving"] == 1.0  # the later of a tie


def test_tiebreak_keeps_the_tied_snapshot_that_drives_most_of_all_episodes(tmp_path, monkeypatch):
    """tiebreak_episodes, scripted through the real loop: the snapshots tied at the top of
    select_on="driving" (and only they) drive the next validation episodes at the end, and best.pt
    becomes the one that drives most of all, then has the highest mean reward over all; the rule's
    choice, the validation rows, the training and torch's generator are those of the run without it."""
    from trustnav_core.agents import training
    from trustnav_core.agents.checkpoint import load_checkpoint

    # per validation: (reward, episodes driven of 2); v2, v4, v5 tie at the top (2 of 2), and the
    # rule keeps v4 by its reward. Their tie-break episodes (2 more each, in the order they tied):
    own = [(50.0, 0), (20.0, 1), (10.0, 2), (90.0, 0), (30.0, 2), (5.0, 2)]
    extra = [(40.0, 2), (100.0, 1), (10.0, 2)]
    # over all 4 episodes: v2 drives 4, mean reward (2·10 + 80)/4 = 25; v4 drives 3 (mean 65);
    # v5 drives 4 (mean 7.5). Kept: v2. By reward first it would be v4, by "later" first v5.
    calls = {"own": iter(own), "extra": iter(extra)}

    def scripted(agent, cfg, seed, envs=None, *, results=False, episodes=None):
        stream, default = ("own", (-1e9, 0)) if episodes is None else ("extra", None)
        reward, driven = next(calls[stream], default)
        n = len(range(cfg.eval_episodes) if episodes is None else episodes)
        return [{"reward": reward, "collisions": 0, "distance": 31.0 if k < driven else 1.0} for k in range(n)]

    monkeypatch.setattr(training, "validate", scripted)
    ov = {**VECTOR, "episodes": 1000, "max_steps": 10, "total_steps": 150, "eval_every": 16, "eval_episodes": 2,
          "eval_max_steps": 750, "select_on": "driving"}
    for m in (0, 2):
        calls = {"own": iter(own), "extra": iter(extra)}
        train("det-nav", "smoke", 3, tmp_path / f"m{m}", progress=False, overrides={**ov, "tiebreak_episodes": m})
        left = list(calls["extra"])  # m = 2: every tied snapshot, and no other, drove the extra episodes
        assert left == ([] if m else extra)
    steps = [int(r["env_steps"]) for r in rows(tmp_path / "m2", "validation.csv")]
    tie = list(csv.DictReader((tmp_path / "m2" / "tiebreak.csv").open()))
    assert [int(r["env_steps"]) for r in tie] == [steps[2], steps[4], steps[5]]
    assert [int(r["driven"]) for r in tie] == [4, 3, 4] and [float(r["reward"]) for r in tie] == [25.0, 65.0, 7.5]
    assert [int(r["kept"]) for r in tie] == [1, 0, 0]
    kept = load_checkpoint(tmp_path / "m2" / "best.pt")
    assert kept["validation"]["env_steps"] == steps[2]
    snapshot = load_checkpoint(tmp_path / "m2" / "tied" / f"{steps[2]}.pt")
    assert all(torch.equal(kept["actor"][k], v) for k, v in snapshot["actor"].items())
    # without the tie-break: the rule's v4; with it, everything but best.pt is the same run
    assert load_checkpoint(tmp_path / "m0" / "best.pt")["validation"]["env_steps"] == steps[4]
    assert not (tmp_path / "m0" / "tiebreak.csv").exists() and not (tmp_path / "m0" / "tied").exists()
    assert run_differences(tmp_path / "m2", tmp_path / "m0") == ["best.pt"]
    a, b = (load_checkpoint(tmp_path / f"m{m}" / "checkpoint.pt") for m in (2, 0))
    assert torch.equal(a["torch_rng"], b["torch_rng"]) and a["validation"]["env_steps"] == b["validation"]["env_steps"]


def test_tiebreak_survives_a_kill_and_a_resume(tmp_path):
    """Real validations (a smoke policy drives nothing, so every snapshot ties at the top): a run
    killed after its second checkpoint and resumed keeps the tied snapshots, breaks the tie at the
    end as the uninterrupted run does, and keeps the same best.pt."""
    ov = {**VECTOR, "eval_every": 30, "eval_episodes": 2, "eval_max_steps": 750, "select_on": "driving",
          "tiebreak_episodes": 2}
    train("det-nav", "smoke", 3, tmp_path / "full", progress=False, overrides=ov)
    train("det-nav", "smoke", 3, tmp_path / "k", progress=False, overrides=ov, stop_after=2)
    train("det-nav", "smoke", 3, tmp_path / "k", progress=False, overrides=ov, resume=True)
    full_tie = (tmp_path / "full" / "tiebreak.csv").read_text()
    assert len(full_tie.splitlines()) >= 3 and (tmp_path / "k" / "tiebreak.csv").read_text() == full_tie
    assert run_differences(tmp_path / "k", tmp_path / "full") == []


def test_how_a_run_validates_is_no_difference_between_runs_that_validate_nothing():
    """config_diff: two runs with eval_every = 0 read none of VALIDATION_FIELDS (chapter 10b's agents
    stay reusable when the teaching preset's validation changes); one that validates differs."""
    from trustnav_core.agents import get_preset
    from trustnav_core.agents.runfiles import config_diff

    teaching = get_preset("teaching", "det-nav")
    old = teaching.replace(eval_every=0, tiebreak_episodes=0, select_on="reward", eval_episodes=3).to_dict()
    assert config_diff(old, teaching.replace(eval_every=0).to_dict()) == []
    assert config_diff(old, teaching.replace(eval_every=0, lr_actor=1e-3).to_dict()) == ["lr_actor: 0.0001 vs 0.001"]
    differ = [d.split(":")[0] for d in config_diff(old, teaching.to_dict())]  # eval_every, and what it brings into play
    assert differ == ["eval_episodes", "eval_every", "select_on", "tiebreak_episodes"]


def test_tiebreak_is_checked():
    from trustnav_core.agents import get_preset

    cfg = get_preset("smoke", "det-nav")
    with pytest.raises(ValueError, match="tiebreak_episodes breaks ties of select_on='driving'"):
        cfg.replace(tiebreak_episodes=10)
    with pytest.raises(ValueError, match="tiebreak_episodes must be a non-negative int"):
        cfg.replace(select_on="driving", eval_max_steps=750, tiebreak_episodes=-1)
    assert get_preset("teaching", "det-nav").tiebreak_episodes == 10


def test_select_on_is_checked():
    from trustnav_core.agents import get_preset

    cfg = get_preset("smoke", "det-nav")
    with pytest.raises(ValueError, match="select_on must be one of"):
        cfg.replace(select_on="best")
    with pytest.raises(ValueError, match="needs validation episodes of >= 750 steps"):
        cfg.replace(select_on="driving", eval_max_steps=500)
    assert get_preset("teaching", "trust-nav").select_on == "driving"


def test_a_competence_export_is_a_committed_study_the_book_can_reuse(tmp_path, monkeypatch):
    """experiments.study.export_results keeps, for the kept seeds, the final checkpoint.pt next
    to best.pt, and a manifest of this code: ensure_trained(..., committed=...) then reuses the run."""
    from trustnav_core.experiments import study as competence, sweep as runs

    overrides = {"episodes": 2, "max_steps": 5, "eval_every": 5, "eval_episodes": 1, "eval_max_steps": 5}  # validated: best.pt
    out = tmp_path / "work"
    for seed in (0, 1):
        runs.ensure_trained("det-nav", "smoke", seed, out / f"det-nav-seed{seed}", overrides=overrides)
    (out / "competence.csv").write_text("agent,seed\n")
    (out / "episodes.csv").write_text("agent,seed\n")
    rows = [{"agent": "det-nav", "seed": 0}, {"agent": "det-nav", "seed": 1}]
    res = tmp_path / "results" / "study"
    competence.export_results(out, res, rows, ["--smoke"], 1.0, "smoke", overrides, keep_seeds=[1], workers=1)
    assert (out / "det-nav-seed1" / "best.pt").is_file()
    assert {f.name for f in (res / "runs" / "det-nav-seed1").glob("*.pt")} == {"best.pt", "checkpoint.pt"}
    assert not (res / "runs" / "det-nav-seed0" / "checkpoint.pt").exists()  # only the kept seeds' snapshots
    monkeypatch.setattr(runs, "train", lambda *a, **kw: pytest.fail("the exported run was retrained"))
    monkeypatch.delenv(runs.LIVE_ENV, raising=False)
    book = tmp_path / "book" / "det-nav-seed1"
    runs.ensure_trained("det-nav", "smoke", 1, book, overrides=overrides, committed=res / "runs" / "det-nav-seed1")
    assert runs.reused_from(book)["committed"] == str(res / "runs" / "det-nav-seed1")
