"""The active-SLAM experiment (studies/active_slam.py, book chapter 7c) end to end at smoke size, and its measures."""

import json
import math

import numpy as np
import pandas as pd
import pytest

from book_fixtures import load_tool

asl = load_tool("active_slam")

SMOKE = asl.FULL.replace(preset="smoke", seeds=(0, 1), episodes=2, max_steps=30,
                         train_overrides={"total_steps": 0, "episodes": 2, "max_steps": 30, "eval_every": 0})


def test_arms_differ_only_in_their_bonus():
    from trustnav_core.agents.runfiles import resolve_config

    cfgs = {a: resolve_config("trust-nav", "teaching", asl.arm_config(a)).to_dict() for a in asl.ARMS}
    for a in asl.ARMS:
        assert cfgs[a]["env_id"] == "trustnav/TurtleBotRoom-v0" and cfgs[a]["fd_cov"] == "full"
        assert cfgs[a]["total_steps"] == asl.TRAIN_OVERRIDES["total_steps"]
    differ = {k for k in cfgs["none"] if len({json.dumps(cfgs[a][k]) for a in asl.ARMS}) > 1}
    assert differ == {"zeta", "bonus"}
    assert cfgs["none"]["zeta"] == 0.0 and cfgs["eq10"]["bonus"] == "d_opt" and cfgs["info-gain"]["bonus"] == "info_gain"
    with pytest.raises(ValueError, match="arm"):
        asl.arm_config("entropy")


def test_measures_of_an_episode_are_what_they_say():
    """On random-policy episodes: information gained equals the sum of the env's IG_t (telescoping),
    landmarks and area are counts, NEES is finite and positive, the motion return plus the bonus is
    the return."""
    from trustnav_core.agents.random_agent import RandomAgent

    kwargs = {"zeta": 0.7, "fd_cov": "full", "bonus": "info_gain"}
    rows = asl.evaluate_slam(RandomAgent(), kwargs, seed=3, episodes=3, max_steps=40, keep=(1,))
    assert [r["episode"] for r in rows] == [0, 1, 2]
    for r in rows:
        assert 0 <= r["new_landmarks"] <= r["landmarks"] <= 25
        assert r["area_m2"] >= asl.CELL_M ** 2 and r["area_m2"] / asl.CELL_M ** 2 == int(r["area_m2"] / asl.CELL_M ** 2)
        assert math.isfinite(r["nees"]) and r["nees"] > 0 and r["pose_rmse_m"] >= 0
        total_bonus = r["return"] - r["motion_return"]
        if not r["collision"]:  # a collision step pays no bonus, so the telescoping sum stops one step short
            assert total_bonus == pytest.approx(0.7 * r["info_gain"], rel=1e-9, abs=1e-9)
        assert r["mean_bonus"] * r["steps"] == pytest.approx(total_bonus, abs=1e-9)
    traj = rows[1]["_trajectory"]
    assert len(traj["pose"]) == rows[1]["steps"] + 1 == len(traj["pose_cov"])
    assert len(traj["landmark_ids"]) == rows[1]["landmarks"]
    assert "_trajectory" not in rows[0]
    # the same episode replayed alone is the same episode (its own seed, not its slot's)
    alone = asl.evaluate_slam(RandomAgent(), kwargs, seed=3, episodes=1, max_steps=40, first_episode=2)
    assert alone[0] == rows[2]


def test_active_slam_smoke_end_to_end(tmp_path):
    runs, res = tmp_path / "runs", tmp_path / "results"
    asl.run_active_slam(runs, res, SMOKE, workers=1, engine="serial", progress=False)
    asl.export_results(runs, res, SMOKE, ["--smoke"], 1.0, 1)
    seeds = pd.read_csv(res / "seeds.csv")
    assert sorted(zip(seeds.arm, seeds.seed)) == sorted((a, s) for a in asl.ARMS for s in (0, 1))
    episodes = pd.read_csv(res / "episodes.csv")
    assert len(episodes) == 6 * 2
    # a seed's row is the mean of its episodes
    g = episodes.groupby(["arm", "seed"])["landmarks"].mean()
    for _, r in seeds.iterrows():
        assert r["landmarks"] == pytest.approx(g[(r["arm"], r["seed"])])
    assert (seeds.loc[seeds.arm == "none", "mean_bonus"] == 0).all()
    assert (seeds.loc[seeds.arm != "none", "mean_bonus"] > 0).all()
    manifest = json.loads((res / "manifest.json").read_text())
    assert manifest["units"] == 6 and manifest["experiment"]["arms"] == list(asl.ARMS) and "platform" in manifest
    assert set(manifest["configs"]) == set(asl.ARMS) and manifest["configs"]["info-gain"]["bonus"] == "info_gain"
    for arm in asl.ARMS:  # the spot seed's trajectory and snapshot are kept for every arm
        assert (res / "trajectories" / f"{arm}-seed0.json").is_file()
        assert any((res / "runs" / f"{arm}-seed0" / f).is_file() for f in ("best.pt", "checkpoint.pt"))
        assert not any((res / "runs" / f"{arm}-seed1" / f).is_file() for f in ("best.pt", "checkpoint.pt"))
    data = asl.load_results(res)
    assert set(data["trajectories"]) == set(asl.ARMS)
    summary = asl.arm_summary(data["seeds"], measures=("landmarks", "collision"), reps=100)
    assert len(summary) == 6 and (summary["lo"] <= summary["iqm"]).all() and (summary["iqm"] <= summary["hi"]).all()
    diffs = asl.arm_differences(data["seeds"], measures=("landmarks",), reps=100)
    assert list(diffs["arm"]) == ["eq10", "info-gain"]
    import matplotlib

    matplotlib.use("Agg")
    from trustnav_core.viz import active_slam as viz

    fig = viz.plot_arm_trajectories(data["trajectories"], labels=asl.ARM_LABEL)
    assert len(fig.axes) == 3
    fig = viz.plot_arm_measures(summary, ["landmarks", "collision"], asl.MEASURE_LABEL, asl.ARM_LABEL, data["seeds"])
    assert len(fig.axes) == 2
    # the spot check re-runs a committed snapshot: identical here (same machine, same code)
    spot = asl.spot_check(res, "eq10", 0)
    assert spot["same_platform"] and float(spot["max_abs_diff"].max()) == 0.0
    # … and a whole unit re-trained live reproduces its committed row (deterministic training)
    again = asl.spot_retrain(res, "info-gain", 1, tmp_path / "spot")
    assert again["same_platform"] and float(again["max_abs_diff"].max()) == 0.0
    with pytest.raises(FileExistsError):
        asl.spot_retrain(res, "info-gain", 1, tmp_path / "spot")
    # resumable: a second call finds every unit done and changes nothing
    before = (res / "seeds.csv").read_text()
    asl.run_active_slam(runs, res, SMOKE, workers=1, engine="serial", progress=False)
    assert (res / "seeds.csv").read_text() == before
    asl.export_results(runs, res, SMOKE, ["--smoke"], 2.0, 1)
    again = json.loads((res / "manifest.json").read_text())
    assert again["wall_s"] == pytest.approx(3.0) and again["invocations"] == 2


def test_committed_pilot_or_results_are_readable():
    """The artifact chapter 7c reads exists, and a pilot says that it is one."""
    import pathlib

    root = pathlib.Path(asl.__file__).resolve().parents[1] / "results"
    full, pilot = root / "active-slam", root / "active-slam-pilot"
    where = full if (full / "seeds.csv").is_file() else pilot
    data = asl.load_results(where)
    assert len(data["seeds"]) >= 1 and data["manifest"]["command"].startswith("python -m trustnav_core.experiments.active_slam")
    if where == pilot:
        assert data["manifest"]["pilot"] is True
    else:
        assert data["manifest"]["pilot"] is False
        assert (data["seeds"].groupby("arm").size() >= 10).all()
    assert np.isfinite(data["seeds"]["landmarks"]).all()


def test_train_overrides_reproduce_the_committed_runs_configs():
    """The experiment's command must still describe its committed runs after the teaching preset
    moved on: preset + each arm's overrides equals every committed run's config.json, field by field."""
    from results_fixtures import committed_runs
    from trustnav_core.agents.runfiles import config_diff, resolve_config

    runs = committed_runs("active-slam")
    assert len(runs) == 30
    for arm, seed, _, config in runs:
        want = resolve_config(asl.AGENT, asl.PRESET, asl.arm_config(arm)).to_dict()
        assert config_diff(config, want) == [], (arm, seed)
