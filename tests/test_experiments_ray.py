"""The Ray engine (chapter 10b, "Paper scale on Ray"): a smoke sweep on a local Ray instance gives
the same results.csv rows as the local process engine (one test: starting Ray takes seconds)."""

from __future__ import annotations

import os

import pandas as pd
import pytest

from trustnav_core.experiments import sweep as sw
from trustnav_core.experiments.sweep import ENGINES, RayEngine, get_engine

ray = pytest.importorskip("ray")  # in requirements.txt; skipped only where someone installed without it


def _rows(df):
    return df.drop(columns=["wall_s"])  # wall-clock time is the one column that is not reproducible


@pytest.mark.slow
def test_ray_engine_gives_the_local_engines_rows(tmp_path, monkeypatch):
    from trustnav_core.experiments.sweep import ensure_trained

    monkeypatch.chdir(tmp_path)  # relative paths, as a user would type them: Ray workers must resolve them too
    for agent in sw.AGENTS:
        ensure_trained(agent, "smoke", 0, f"runs/{agent}-seed0")
    cfg = sw.get_sweep_preset("smoke", episodes=2, max_steps=10, gaussian_levels=(0.3,), fgsm_levels=(0.05,),
                              pgd_levels=(0.05,), chunk=3)
    ckpts = sw.checkpoint_paths("runs", cfg.agents, cfg.seeds)
    local = sw.run_sweep(cfg, ckpts, "local", engine="local", workers=2, progress=False)
    assert not ray.is_initialized()
    remote = sw.run_sweep(cfg, ckpts, "ray", engine=RayEngine(workers=2), progress=False)
    assert not ray.is_initialized(), "the engine shuts down the Ray instance it started"
    assert len(local) == cfg.n_rows() == len(remote) and set(local["perturbation"]) == {"none", "gaussian", "fgsm", "pgd"}
    pd.testing.assert_frame_equal(_rows(local), _rows(remote), check_exact=True)  # NaN = NaN (no flips for noise)
    assert not any(os.scandir("ray/journal")), "every unit's journal is folded in and removed"


def test_ray_engine_registered_and_validated():
    assert ENGINES["ray"] is RayEngine
    eng = get_engine("ray", 2, "auto")
    assert (eng.name, eng.workers, eng.address) == ("ray", 2, "auto")
    with pytest.raises(ValueError, match="address"):
        get_engine("local", 2, "auto")
    with pytest.raises(ValueError):
        RayEngine(workers=0)
    with pytest.raises(ValueError):
        RayEngine(address="  ")


def test_cli_address_needs_the_ray_engine(tmp_path, capsys):
    from trustnav_core import cli

    rc = cli.main(["robustness", "--preset", "smoke", "--out", str(tmp_path), "--engine", "local", "--address", "auto",
                   "--quiet"])
    assert rc == 2 and "--address is for the ray engine" in capsys.readouterr().err
