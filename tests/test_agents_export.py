"""TorchScript export (chapter 10b, "Deployment"): the reloaded module reproduces
action_distribution for every agent kind, checks its input, and the CLI writes it."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from trustnav_core.agents import ExportError, export_torchscript, exported_metadata, get_preset, load_exported, make_agent
from trustnav_core.agents.networks import OBS_DIM

KINDS = ("trust-nav", "det-nav")
pytestmark = pytest.mark.filterwarnings("ignore:`torch.jit:DeprecationWarning")


def _agent(name: str):
    torch.manual_seed(0)
    cfg = get_preset("smoke", name).replace(policy_head_gain=1.0, init_var=1e-3)
    return make_agent(name, cfg).parameters_frozen()


@pytest.mark.parametrize("name", KINDS)
def test_exported_module_matches_action_distribution(tmp_path, name):
    agent = _agent(name)
    path = export_torchscript(agent, tmp_path / "policy.pt")
    module = torch.jit.load(str(path))
    obs = torch.rand(9, OBS_DIM, generator=torch.Generator().manual_seed(5))
    mean, cov = module(obs)
    ref = agent.action_distribution(obs)
    assert mean.shape == (9, 3) and cov.shape == (9, 3, 3) and mean.dtype == torch.float32
    torch.testing.assert_close(mean, ref.mean, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(cov, ref.cov, rtol=1e-5, atol=1e-6)
    if name == "det-nav":
        assert torch.count_nonzero(cov) == 0
    else:
        assert (cov.diagonal(dim1=-2, dim2=-1) > 0).all()  # a real covariance, not a zero placeholder
    # a float64 input is cast; the greedy action and tr Σ_a follow from the outputs
    m64, _ = module(obs.double())
    torch.testing.assert_close(m64, mean)
    assert [agent.act(o) for o in obs.numpy()] == mean.argmax(-1).tolist()
    meta = exported_metadata(path)
    assert meta["agent"] == name and meta["config"]["agent"] == name


def test_export_verification_catches_a_wrong_module(tmp_path, monkeypatch):
    """The built-in verification is not vacuous: a forward that drops the covariance fails it."""
    from trustnav_core.agents import export as ex

    agent = _agent("trust-nav")
    monkeypatch.setattr(ex._PolicyForward, "forward", lambda self, obs: (self._agent[0].policy(obs).mean,
                                                                        torch.zeros(obs.shape[0], 3, 3)))
    with pytest.raises(ExportError, match="disagrees"):
        export_torchscript(agent, tmp_path / "bad.pt")


def test_exported_module_rejects_bad_shapes(tmp_path):
    module = load_exported(export_torchscript(_agent("det-nav"), tmp_path / "p.pt"))
    for bad in (torch.rand(OBS_DIM), torch.rand(2, 360)):
        with pytest.raises(Exception, match="363"):
            module(bad)


def test_export_bad_arguments(tmp_path):
    with pytest.raises(TypeError):
        export_torchscript(object(), tmp_path / "x.pt")
    with pytest.raises(IsADirectoryError):
        export_torchscript(_agent("det-nav"), tmp_path)
    with pytest.raises(FileNotFoundError):
        load_exported(tmp_path / "missing.pt")


def test_export_cli(tmp_path, capsys):
    from trustnav_core import cli
    from trustnav_core.agents import load_agent, train

    run = tmp_path / "run"
    train("trust-nav", "smoke", 0, run, progress=False, overrides={"episodes": 1, "max_steps": 10})
    out = tmp_path / "deploy" / "policy.pt"
    assert cli.main(["export", "--checkpoint", str(run), "--out", str(out)]) == 0
    assert "torch.jit.load" in capsys.readouterr().out
    agent = load_agent(run)
    obs = np.random.default_rng(0).uniform(size=(3, OBS_DIM)).astype(np.float32)
    mean, cov = torch.jit.load(str(out))(torch.from_numpy(obs))
    ref = agent.action_distribution(obs)
    torch.testing.assert_close(mean, ref.mean, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(cov, ref.cov, rtol=1e-5, atol=1e-6)
    assert cli.main(["export", "--checkpoint", str(tmp_path / "nothing"), "--out", str(out)]) == 2
    assert "no checkpoint" in capsys.readouterr().err


@pytest.mark.parametrize("name", ["trust-nav", "det-nav"])
def test_policy_file_acts_as_the_snapshot_and_has_no_critic(tmp_path, name):
    """``save_policy`` keeps the actor bit for bit: the loaded agent's moments equal the snapshot's
    exactly on any state, and the file is smaller (no critic, no training state)."""
    import pathlib

    from trustnav_core.agents.checkpoint import POLICY_FILE, load_agent, save_policy

    from results_fixtures import committed_book_run

    run = committed_book_run(name)
    out = save_policy(run, tmp_path)
    assert out.name == POLICY_FILE and out.stat().st_size < 0.6 * (run / "best.pt").stat().st_size
    snapshot, policy = load_agent(run), load_agent(tmp_path)
    obs = np.random.default_rng(0).uniform(0, 1, (16, OBS_DIM)).astype(np.float32)
    a, b = snapshot.action_distribution(obs), policy.action_distribution(obs)
    assert torch.equal(a.mean, b.mean) and torch.equal(a.cov, b.cov)
    assert policy.critic is None
    with pytest.raises(RuntimeError, match="policy file"):
        policy.value(torch.as_tensor(obs))


def test_run_differences_compares_a_policy_file_with_the_kept_snapshot(tmp_path):
    """A committed study's run folder keeps only ``policy.pt``: the verification compares a retrain's
    kept actor with it, and a changed weight is a difference."""
    import pathlib
    import shutil

    from trustnav_core.agents.checkpoint import POLICY_FILE, atomic_save, load_checkpoint, save_policy
    from trustnav_core.agents.runfiles import run_differences

    from results_fixtures import committed_book_run

    run = committed_book_run("trust-nav")
    ref = tmp_path / "committed"
    ref.mkdir()
    for name in ("config.json", "run.json", "metrics.csv", "validation.csv"):
        shutil.copy2(run / name, ref / name)
    save_policy(run, ref)
    assert run_differences(run, ref) == []
    policy = load_checkpoint(ref / POLICY_FILE)
    key = next(iter(policy["actor"]))
    policy["actor"][key] = policy["actor"][key].clone()
    policy["actor"][key].view(-1)[0] += 1e-6
    atomic_save(policy, ref / POLICY_FILE)
    assert run_differences(run, ref) == [POLICY_FILE]
