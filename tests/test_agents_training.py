"""Training from the CLI and the API: files, checkpoints, resume, determinism, bad input (smoke preset)."""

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
from trustnav_core.agents.training import METRIC_COLUMNS

# every column but the wall clock must agree between runs that are meant to be identical
REPRODUCIBLE = [c for c in METRIC_COLUMNS if c != "wall_s"]
# the smoke preset with a replay memory: exercises Table 1's update path
REPLAY = {"replay_capacity": 64, "batch_size": 8, "learning_starts": 8, "gae_lambda": 0.0, "episodes": 3}


def rows(path) -> list[dict]:
    with open(pathlib.Path(path) / "metrics.csv") as f:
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


VECTOR = {"num_envs": 3, "episodes": 7, "rollout_steps": 8}  # rounds of 3 episodes started together


@pytest.mark.parametrize("agent,overrides", [("trust-nav", None), ("det-nav", REPLAY), ("det-nav", VECTOR)],
                         ids=["on-policy", "replay", "3-envs"])
def test_resume_after_a_kill_equals_the_uninterrupted_run(tmp_path, agent, overrides):
    full = train(agent, "smoke", 5, tmp_path / "full", progress=False, overrides=overrides)
    killed = train(agent, "smoke", 5, tmp_path / "killed", progress=False, overrides=overrides, stop_after=1)
    n_first = (overrides or {}).get("num_envs", 1)  # a kill lands between rounds
    assert not killed.finished and len(rows(tmp_path / "killed")) == n_first
    pending = torch.load(tmp_path / "killed" / "checkpoint.pt", weights_only=True)["rollout"]
    if overrides is None:  # the on-policy rollout not yet used for an update travels in the checkpoint
        assert pending is not None and 0 < len(pending["reward"]) < 16
    resumed = train(agent, "smoke", 5, tmp_path / "killed", progress=False, overrides=overrides, resume=True)
    assert resumed.finished
    assert strip(rows(tmp_path / "killed")) == strip(rows(tmp_path / "full"))
    a, b = load_agent(tmp_path / "full"), load_agent(tmp_path / "killed")
    for (name, p), q in zip(a.actor.state_dict().items(), b.actor.state_dict().values()):
        assert torch.equal(p, q), name
    if overrides and overrides.get("replay_capacity"):
        assert (tmp_path / "killed" / "replay.npz").is_file()
    assert [int(r["episode"]) for r in rows(tmp_path / "full")] == list(range(len(full.metrics)))


def test_resume_with_sparse_checkpoints_redoes_unsaved_episodes(tmp_path):
    """checkpoint_every=2: a kill after episode 3 leaves a checkpoint at 2 and 3 rows in metrics.csv;
    resume truncates the CSV to the checkpoint and re-runs episode 3 identically."""
    ov = {"checkpoint_every": 2, "episodes": 4}
    full = train("det-nav", "smoke", 2, tmp_path / "full", progress=False, overrides=ov)
    train("det-nav", "smoke", 2, tmp_path / "k", progress=False, overrides=ov, stop_after=3)
    assert len(rows(tmp_path / "k")) == 3
    assert torch.load(tmp_path / "k" / "checkpoint.pt", weights_only=True)["episodes_done"] == 2
    train("det-nav", "smoke", 2, tmp_path / "k", progress=False, overrides=ov, resume=True)
    assert strip(rows(tmp_path / "k")) == strip(rows(tmp_path / "full")) and len(full.metrics) == 4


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
    from trustnav_core.agents import ensure_trained, training

    a = ensure_trained("det-nav", "smoke", 1, tmp_path / "r")
    calls = []
    monkeypatch.setattr(training, "train", lambda *args, **kw: calls.append(args))
    b = ensure_trained("det-nav", "smoke", 1, tmp_path / "r")
    assert calls == [] and b.name == "det-nav"
    for p, q in zip(a.actor.parameters(), b.actor.parameters()):
        assert torch.equal(p, q)
    with pytest.raises(CheckpointError, match="another run"):
        ensure_trained("det-nav", "smoke", 2, tmp_path / "r")


def test_validation_lockstep_equals_one_episode_at_a_time_with_act(tmp_path):
    """validate() runs its episodes in lockstep with one batched forward; the score must equal the
    same episodes driven one at a time by Agent.act (greedy argmax μ_a)."""
    from trustnav_core.agents import get_preset, make_agent
    from trustnav_core.agents.training import VALIDATION_SEED_OFFSET, episode_streams, make_env, validate

    cfg = get_preset("smoke", "trust-nav").replace(eval_every=10, eval_episodes=3, eval_max_steps=60)
    torch.manual_seed(0)
    agent = make_agent("trust-nav", cfg)
    total = 0.0
    env = make_env(cfg.replace(max_steps=cfg.eval_max_steps))
    for j in range(cfg.eval_episodes):
        obs, _ = env.reset(seed=episode_streams(4 + VALIDATION_SEED_OFFSET, j)[0])
        for _ in range(cfg.eval_max_steps):
            obs, r, term, trunc, _ = env.step(agent.act(obs))
            total += r
            if term or trunc:
                break
    assert validate(agent, cfg, 4) == pytest.approx(total / cfg.eval_episodes, rel=1e-12)


def test_validation_snapshots_survive_resume(tmp_path):
    ov = {"eval_every": 30, "eval_episodes": 2, "eval_max_steps": 20, "episodes": 4}
    train("det-nav", "smoke", 3, tmp_path / "full", progress=False, overrides=ov)
    train("det-nav", "smoke", 3, tmp_path / "k", progress=False, overrides=ov, stop_after=2)
    train("det-nav", "smoke", 3, tmp_path / "k", progress=False, overrides=ov, resume=True)
    full, resumed = rows(tmp_path / "full"), rows(tmp_path / "k")
    assert strip(resumed) == strip(full)
    assert any(r["val_reward"] != "" for r in full)  # a validation ran and was recorded
    assert (tmp_path / "full" / "best.pt").is_file() and (tmp_path / "k" / "best.pt").is_file()
    best = torch.load(tmp_path / "full" / "best.pt", weights_only=True)
    assert float(full[-1]["best_val_reward"]) == max(float(r["val_reward"]) for r in full if r["val_reward"] != "")
    assert best is not None
