"""The robustness study's plumbing: lockstep = sequential evaluation, the sweep's tidy file and its
resumability, the table/figure writers, the statistics on known inputs, and the CLI's errors."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pandas as pd
import pytest

from trustnav_core.attacks import Perturbation, make_transform
from trustnav_core.experiments import paper as tables
from trustnav_core.experiments import sweep as sw
from trustnav_core.experiments.sweep import Engine, SerialEngine


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Both agents trained at the smoke preset (seconds), seed 0, in the layout ensure_trained uses."""
    from trustnav_core.experiments.sweep import ensure_trained

    d = tmp_path_factory.mktemp("runs")
    for agent in sw.AGENTS:
        ensure_trained(agent, "smoke", 0, d / f"{agent}-seed0")
    return d


TINY = dict(seeds=(0,), episodes=2, max_steps=12, gaussian_levels=(1e-3, 0.3), fgsm_levels=(1e-3, 0.05), chunk=5)


def _tiny(**changes):
    return sw.get_sweep_preset("smoke", **{**TINY, **changes})


class CountingEngine(Engine):
    """A serial engine that records which (perturbation, level, episode) runs it was given."""

    name = "counting"

    def __init__(self):
        self.runs = []

    def map(self, fn, tasks):
        tasks = list(tasks)
        for task in tasks:
            self.runs += [(task["agent"], *r) for r in task["runs"]]
        yield from SerialEngine().map(fn, tasks)


# ---------------------------------------------------------------------------------- lockstep
@pytest.mark.parametrize("kind, level", [("none", 0.0), ("gaussian", 0.2), ("fgsm", 0.02)])
def test_lockstep_equals_sequential_evaluation(runs, kind, level):
    """The sweep's batched decider on 3 env slots gives the episodes evaluate_agent gives one at a
    time (one slot) with the matching obs_transform: an episode does not depend on its neighbours."""
    from trustnav_core.agents import load_agent
    from trustnav_core.experiments.evaluate import evaluate_agent, evaluate_lockstep

    agent = load_agent(runs / "trust-nav-seed0")
    transform = make_transform(kind, level)
    seq = evaluate_agent(agent, episodes=3, seed=5, obs_transform=transform, max_steps=25, slots=1)
    lock = evaluate_lockstep(agent, 3, 5, Perturbation(kind, level), max_steps=25)
    for a, b in zip(seq, lock):
        assert (a["episode"], a["seed"], a["steps"], a["collisions"]) == (b["episode"], b["seed"], b["steps"], b["collisions"])
        assert a["reward"] == pytest.approx(b["reward"], abs=1e-9)
        assert a["mean_action_variance"] == pytest.approx(b["mean_action_variance"], rel=1e-5, abs=1e-12)
        assert b["max_reward"] >= b["reward"] - 1e-12
    if transform is not None:  # the hook's per-frame SNR is the lockstep's, frame for frame
        assert np.mean(transform.snr_db[: seq[0]["steps"]]) == pytest.approx(lock[0]["mean_snr_db"], rel=1e-9)
    else:
        assert math.isnan(lock[0]["mean_snr_db"])


def test_lockstep_mixed_conditions_equal_separate_runs(runs):
    from trustnav_core.agents import load_agent
    from trustnav_core.experiments.evaluate import evaluate_lockstep

    agent = load_agent(runs / "det-nav-seed0")
    perts = [Perturbation("gaussian", 0.3), Perturbation("fgsm", 0.05), Perturbation()]
    mixed = evaluate_lockstep(agent, [1, 1, 1], 9, perts, max_steps=15)
    for p, m in zip(perts, mixed):
        alone = evaluate_lockstep(agent, [1], 9, p, max_steps=15)[0]
        assert (m["perturbation"], m["level"]) == (p.kind, p.level)
        assert m["reward"] == pytest.approx(alone["reward"], abs=1e-9) and m["steps"] == alone["steps"]
    with pytest.raises(ValueError, match="twice"):
        evaluate_lockstep(agent, [1, 1], 9, [perts[0], perts[0]], max_steps=5)


# ---------------------------------------------------------------------------------- the sweep
def test_sweep_schema_and_resume(runs, tmp_path):
    cfg = _tiny()
    cps = sw.checkpoint_paths(runs, cfg.agents, cfg.seeds)
    eng = CountingEngine()
    df = sw.run_sweep(cfg, cps, tmp_path, engine=eng, progress=False)
    assert list(df.columns) == list(sw.RESULT_COLUMNS)
    assert len(df) == cfg.n_rows() == 2 * 5 * 2 and len(eng.runs) == cfg.n_rows()
    assert not df.duplicated(list(sw.KEY_COLUMNS)).any()
    # same start under every condition: the env seed depends on the episode only
    assert df.groupby("episode")["env_seed"].nunique().eq(1).all()
    assert df.loc[df["perturbation"] == "none", "mean_snr_db"].isna().all()
    assert df.loc[df["perturbation"] != "none", "mean_snr_db"].notna().all()
    # a finished sweep is not redone
    eng2 = CountingEngine()
    sw.run_sweep(cfg, cps, tmp_path, engine=eng2, progress=False)
    assert eng2.runs == []
    # a "kill": drop three rows, leave a torn line, and put one of the dropped rows in a journal
    path = tmp_path / "results.csv"
    lines = path.read_text().splitlines(keepends=True)
    journal = tmp_path / sw.JOURNALS
    journal.mkdir(exist_ok=True)
    (journal / "killed-unit.csv").write_text(lines[0] + lines[1])
    path.write_text("".join([lines[0]] + lines[4:]) + lines[4][: len(lines[4]) // 2])
    eng3 = CountingEngine()
    df3 = sw.run_sweep(cfg, cps, tmp_path, engine=eng3, progress=False)
    assert len(eng3.runs) == 2, "only the two rows neither in the file nor in a journal run again"
    assert len(df3) == cfg.n_rows() and not list(journal.glob("*.csv"))
    pd.testing.assert_frame_equal(df3.drop(columns="wall_s"), df.drop(columns="wall_s"))
    # more episodes later: only the new ones run
    eng4 = CountingEngine()
    df4 = sw.run_sweep(cfg.replace(episodes=3), cps, tmp_path, engine=eng4, progress=False)
    assert len(eng4.runs) == 2 * 5 and len(df4) == 2 * 5 * 3


def test_sweep_refuses_other_settings(runs, tmp_path):
    cfg = _tiny(gaussian_levels=(0.3,), fgsm_levels=(0.05,), episodes=1)
    cps = sw.checkpoint_paths(runs, cfg.agents, cfg.seeds)
    sw.run_sweep(cfg, cps, tmp_path, engine="serial", progress=False)
    with pytest.raises(sw.SweepMismatchError, match="max_steps"):
        sw.run_sweep(cfg.replace(max_steps=13), cps, tmp_path, engine="serial", progress=False)
    df = sw.run_sweep(cfg.replace(max_steps=13), cps, tmp_path, engine="serial", progress=False, on_mismatch="restart")
    assert (df["steps"] <= 13).all() and len(df) == cfg.n_rows()
    assert json.loads((tmp_path / "sweep.json").read_text())["max_steps"] == 13


def test_sweep_config_validation(tmp_path):
    for bad in (dict(episodes=0), dict(seeds=()), dict(fgsm_levels=(2.0,)), dict(gaussian_levels=(-1.0,)),
                dict(part="pose"), dict(agents=("dqn",))):
        with pytest.raises(ValueError):
            sw.get_sweep_preset("smoke", **bad)
    with pytest.raises(ValueError, match="unknown sweep preset"):
        sw.get_sweep_preset("huge")
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        sw.run_sweep(_tiny(), sw.checkpoint_paths(tmp_path), tmp_path / "out", engine="serial", progress=False)
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "results.csv").write_text("a,b\n1,2\n")
    with pytest.raises(sw.SweepMismatchError):
        sw.read_results(tmp_path / "x" / "results.csv")


def test_local_engine_runs_tasks_in_processes():
    from trustnav_core.experiments.sweep import LocalEngine, get_engine

    out = dict(LocalEngine(2).map(abs, [-1, -2, -3]))
    assert out == {-1: 1, -2: 2, -3: 3}
    with pytest.raises(ValueError):
        get_engine("ray-not-installed")
    with pytest.raises(ValueError):
        LocalEngine(0)


# ---------------------------------------------------------------------------------- statistics
def _synthetic(shift: float, n: int = 30, seed: int = 0) -> pd.DataFrame:
    """Rows of a fake sweep: trust-nav variance rises by ``shift`` at the highest level; rewards known."""
    rng = np.random.default_rng(seed)
    rows = []
    for agent in ("trust-nav", "det-nav"):
        for kind, levels in (("none", (0.0,)), ("gaussian", (0.1, 0.5)), ("fgsm", (0.01, 0.1))):
            for li, level in enumerate(levels):
                for k in range(n):
                    var = 0.0 if agent == "det-nav" else 1e-3 + 1e-5 * rng.standard_normal() + (shift if li == 1 else 0.0)
                    reward = 1000.0 - (200.0 if (li == 1 and agent == "det-nav") else 0.0) + k
                    rows.append({"agent": agent, "train_seed": k % 2, "perturbation": kind, "level": level,
                                 "episode": k, "reward": reward, "max_reward": reward + 5, "steps": 100 + k,
                                 "collisions": 0, "mean_action_variance": var, "mean_snr_db": 10.0 / (level + 0.1),
                                 "mean_snr_db_nominal": 9.0 / (level + 0.1), "action_flip_fraction": 0.1})
    return pd.DataFrame(rows)


def test_wilcoxon_finds_a_shift_and_not_noise():
    wx = tables.wilcoxon_variance(_synthetic(shift=1e-4))
    trust = wx[wx["agent"] == "trust-nav"].set_index(["perturbation", "level"])
    assert trust.loc[("gaussian", 0.5), "significant"] and trust.loc[("fgsm", 0.1), "significant"]
    assert not trust.loc[("gaussian", 0.1), "significant"]
    assert tables.first_significant(wx)[("trust-nav", "gaussian")] == 0.5
    det = wx[wx["agent"] == "det-nav"]
    assert not det["significant"].any() and det["note"].str.contains("≡ 0").all()
    assert not tables.wilcoxon_variance(_synthetic(shift=0.0))["significant"].any()


def test_relative_drops_arithmetic():
    drops = tables.relative_drops(_synthetic(0.0), n_boot=200).set_index(["perturbation", "agent"])
    base = 1000.0 + np.arange(30).mean()
    assert drops.loc[("gaussian", "det-nav"), "avg_reward_change_pct"] == pytest.approx(-100 * 200 / base)
    assert drops.loc[("gaussian", "trust-nav"), "avg_reward_change_pct"] == pytest.approx(0.0)
    assert drops.loc[("fgsm", "det-nav"), "avg_reward_change_pct_boot_std"] > 0
    assert drops.loc[("fgsm", "det-nav"), "avg_reward_change_pct_seed_std"] >= 0


def test_paper_drops_match_its_tables():
    from trustnav_core.experiments.paper import paper_drops

    d = paper_drops().set_index(["perturbation", "agent"])["avg_reward_change_pct"]
    assert d[("gaussian", "trust-nav")] == pytest.approx(100 * (911.365 - 916.316) / 916.316)
    assert [round(d[k], 1) for k in [("gaussian", "trust-nav"), ("gaussian", "det-nav"), ("fgsm", "trust-nav"),
                                      ("fgsm", "det-nav")]] == [-0.5, -18.4, -4.1, -6.9]


def test_condition_summary_and_tables(tmp_path):
    df = _synthetic(1e-4)
    s = tables.condition_summary(df)
    row = s[(s["agent"] == "det-nav") & (s["perturbation"] == "gaussian") & (s["level"] == 0.5)].iloc[0]
    assert row["avg_reward_mean"] == pytest.approx(800 + 14.5) and row["seeds"] == 2
    assert row["avg_reward_std"] == pytest.approx(np.std(np.arange(30), ddof=1))
    t = s[(s["agent"] == "trust-nav") & (s["level"] == 0.5)].iloc[0]
    assert t["action_variance_minus_clean"] == pytest.approx(1e-4, rel=0.05)
    paths = tables.write_tables(df, tmp_path)
    for key in ("table3", "table4", "drops", "wilcoxon"):
        assert paths[key].is_file()
    t3 = pd.read_csv(paths["table3"])
    assert set(t3["level"]) == {0.0, 0.1, 0.5} and set(t3["agent"]) == {"trust-nav", "det-nav"}
    md = paths["table3_md"].read_text().splitlines()
    assert md[0].startswith("| Noise level (std)") and len(md) == 2 + 3
    vs = paths["table4_vs_paper"].read_text().splitlines()
    # the paper's Table 4 avg rewards beside ours (synthetic: Det-Nav loses 200 at the second level, ε = 0.1)
    assert vs[3] == "| 0.01 | 916.5 ± 2.6 | 1014.5 ± 8.8 | 863.3 ± 6.9 | 1014.5 ± 8.8 |"
    assert vs[4] == "| 0.1 | 880.3 ± 3.1 | 1014.5 ± 8.8 | 818.4 ± 8.8 | 814.5 ± 8.8 |"
    assert vs[2].startswith("| 0 (clean) | — |")  # the paper has no clean row
    with pytest.raises(ValueError):
        tables.reward_table(df, "salt")


def test_figures_written(tmp_path):
    from trustnav_core.experiments.paper import write_figures

    df = _synthetic(1e-4)
    metrics = {("trust-nav", 0): pd.DataFrame({"episode": range(5), "reward": np.arange(5.0)}),
               ("det-nav", 0): pd.DataFrame({"episode": range(5), "reward": -np.arange(5.0)})}
    paths = write_figures(df, tmp_path, metrics, dpi=40)
    assert set(paths) == {"fig3_training", "fig4_rewards", "fig5_observations", "fig6_snr"}
    import matplotlib.image as mpimg

    for name, path in paths.items():  # real images with something drawn, not empty canvases
        img = mpimg.imread(path)
        assert img.ndim == 3 and img.shape[0] > 50 and img.shape[1] > 50, name
        assert img[..., :3].std() > 0.05, f"{name} looks blank"


# ---------------------------------------------------------------------------------- CLI
def _cli(*argv) -> int:
    from trustnav_core.cli import main

    try:
        return main(list(argv))
    except SystemExit as e:  # argparse errors
        return int(e.code)


def test_cli_evaluate(runs, tmp_path, capsys):
    out = tmp_path / "ev.csv"
    rc = _cli("evaluate", "--checkpoint", str(runs / "trust-nav-seed0"), "--perturbation", "fgsm", "--level", "0.05",
              "--episodes", "2", "--seed", "3", "--out", str(out), "--max-steps", "10", "--quiet")
    assert rc == 0
    rows = list(csv.DictReader(out.open()))
    assert len(rows) == 2 and rows[0]["perturbation"] == "fgsm" and float(rows[0]["mean_snr_db"]) > 0
    assert "trust-nav fgsm 0.05" in capsys.readouterr().out


@pytest.mark.parametrize("args, message", [
    (["--perturbation", "gaussian", "--level", "-1"], "level"),
    (["--perturbation", "none", "--level", "0.1"], "level 0"),
    (["--perturbation", "gaussian", "--level", "0"], "needs --level > 0"),
    (["--perturbation", "fgsm", "--level", "3"], "[0, 1]"),
    (["--perturbation", "salt", "--level", "0.1"], "invalid choice"),
    (["--episodes", "0"], "positive"),
    (["--seed", "-2"], "non-negative"),
])
def test_cli_evaluate_bad_options(runs, tmp_path, capsys, args, message):
    rc = _cli("evaluate", "--checkpoint", str(runs / "det-nav-seed0"), "--out", str(tmp_path / "x.csv"), *args)
    assert rc == 2
    assert message in capsys.readouterr().err


def test_cli_evaluate_missing_checkpoint(tmp_path, capsys):
    assert _cli("evaluate", "--checkpoint", str(tmp_path / "nope"), "--out", str(tmp_path / "x.csv")) == 2
    assert "no checkpoint" in capsys.readouterr().err


def test_cli_robustness_without_runs(tmp_path, capsys):
    assert _cli("robustness", "--preset", "smoke", "--out", str(tmp_path), "--quiet") == 2
    assert "trustnav train" in capsys.readouterr().err
    assert _cli("robustness", "--preset", "smoke", "--out", str(tmp_path), "--engine", "cluster") == 2
    assert _cli("reproduce", "--preset", "big", "--out", str(tmp_path)) == 2


def test_cli_robustness_and_reproduce_smoke(runs, tmp_path, capsys):
    """reproduce end to end at the smoke preset (trained runs reused), one episode per condition."""
    import shutil

    shutil.copytree(runs, tmp_path / "runs")
    rc = _cli("robustness", "--preset", "smoke", "--out", str(tmp_path / "sw"), "--runs", str(tmp_path / "runs"),
              "--episodes", "1", "--max-steps", "8", "--engine", "serial", "--quiet")
    assert rc == 0 and "Trust-Nav max reward" in capsys.readouterr().out
    rc = _cli("reproduce", "--preset", "smoke", "--out", str(tmp_path), "--episodes", "1", "--max-steps", "8",
              "--engine", "serial", "--quiet")
    assert rc == 0
    for name in ("sweep/results.csv", "tables/table3.md", "tables/table4.csv", "tables/wilcoxon.md",
                 "figures/fig3_training.png", "figures/fig6_snr.png", "REPORT.md", "timings.json"):
        assert (tmp_path / name).is_file(), name
    assert "Table 3" in (tmp_path / "REPORT.md").read_text()


def test_checkpoint_paths_pick_the_validated_snapshot_like_load_agent(tmp_path):
    """The sweep must evaluate the agent load_agent(run_dir) returns: best.pt where the run kept one."""
    for name in ("trust-nav-seed0", "det-nav-seed0"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "checkpoint.pt").write_bytes(b"x")
    (tmp_path / "trust-nav-seed0" / "best.pt").write_bytes(b"y")
    cps = sw.checkpoint_paths(tmp_path, ("trust-nav", "det-nav"), (0,))
    assert cps[("trust-nav", 0)].name == "best.pt"
    assert cps[("det-nav", 0)].name == "checkpoint.pt"


# ---------------------------------------------------------------------------------- the per-frame readings, old files
def test_sweep_new_readings_per_agent(runs, tmp_path):
    cfg = _tiny(gaussian_levels=(0.3,), fgsm_levels=(), episodes=1)
    df = sw.run_sweep(cfg, sw.checkpoint_paths(runs, cfg.agents, cfg.seeds), tmp_path, engine="serial", progress=False)
    trust, det = df[df["agent"] == "trust-nav"], df[df["agent"] == "det-nav"]
    assert (trust["mean_logit_variance"] > 0).all() and det["mean_logit_variance"].isna().all()
    assert df["mean_entropy"].between(0, math.log(3) + 1e-9).all()


def test_results_of_the_version_without_the_new_readings_still_load(tmp_path):
    """results/study/sweep/results.csv (read by chapter 9) predates mean_logit_variance and mean_entropy."""
    legacy = sw.LEGACY_COLUMNS[0]
    assert set(sw.RESULT_COLUMNS) - set(legacy) == set(sw.ADDED_COLUMNS)
    row = {c: 0 for c in legacy} | {"agent": "det-nav", "perturbation": "none", "level": 0.0}
    path = tmp_path / "results.csv"
    path.write_text(",".join(legacy) + "\n" + ",".join(str(row[c]) for c in legacy) + "\n")
    (r,) = sw.read_results(path)
    assert list(r) == list(sw.RESULT_COLUMNS) and math.isnan(r["mean_entropy"]) and math.isnan(r["mean_logit_variance"])
    committed = sw.read_results(sw.pathlib.Path(__file__).resolve().parents[1] / "results" / "study" / "sweep" / "results.csv")
    assert committed and all(math.isnan(r["mean_entropy"]) for r in committed[:50])


def test_sweep_zero_mean_noise_is_recorded_and_a_clipped_folder_refused(runs, tmp_path):
    cfg = _tiny(gaussian_levels=(0.3,), fgsm_levels=(0.05,), episodes=1, part="ranges", clip=False)
    cps = sw.checkpoint_paths(runs, cfg.agents, cfg.seeds)
    df = sw.run_sweep(cfg, cps, tmp_path, engine="serial", progress=False)
    assert json.loads((tmp_path / "sweep.json").read_text())["clip"] is False
    g = df[df["perturbation"] == "gaussian"]
    # unclipped, the applied perturbation is the nominal one: both SNR columns agree
    np.testing.assert_allclose(g["mean_snr_db"], g["mean_snr_db_nominal"], atol=1e-3)
    with pytest.raises(sw.SweepMismatchError, match="clip"):
        sw.run_sweep(cfg.replace(clip=True), cps, tmp_path, engine="serial", progress=False)
    clipped = sw.run_sweep(cfg.replace(clip=True), cps, tmp_path, engine="serial", progress=False, on_mismatch="restart")
    c = clipped[clipped["perturbation"] == "gaussian"]
    assert (c["mean_snr_db"] > c["mean_snr_db_nominal"] + 0.01).all(), "clipping shrinks the applied noise at σ = 0.3"
    # FGSM clips to the box either way: its rows are the same under both settings
    cols = ["reward", "steps", "mean_snr_db"]
    pd.testing.assert_frame_equal(df[df["perturbation"] == "fgsm"][cols].reset_index(drop=True),
                                  clipped[clipped["perturbation"] == "fgsm"][cols].reset_index(drop=True))


def test_sweep_traces_frames_and_their_resume(runs, tmp_path):
    from trustnav_core.experiments import sweep as fr

    cfg = _tiny(trace_conditions=(("none", 0.0), ("gaussian", 1e-3)))
    cps = sw.checkpoint_paths(runs, cfg.agents, cfg.seeds)
    df = sw.run_sweep(cfg, cps, tmp_path, engine=CountingEngine(), progress=False)
    traced = df[[cfg.traced(p, x) for p, x in zip(df["perturbation"], df["level"])]]
    assert fr.frame_keys(tmp_path) == {tuple(k) for k in traced[list(sw.KEY_COLUMNS)].itertuples(index=False)}
    assert not (tmp_path / fr.FRAMES / fr.PARTIAL).exists() or not any((tmp_path / fr.FRAMES / fr.PARTIAL).iterdir())
    for agent in cfg.agents:
        f = fr.read_frames(tmp_path, agent, 0)
        off = fr.offsets(f["steps"])
        assert f["action_variance"].dtype == np.float32 and len(f["entropy"]) == off[-1] and f["with_row"].all()
        rows = traced[traced["agent"] == agent].set_index(["perturbation", "level", "episode"])
        for e, key in enumerate(zip(f["perturbation"], f["level"], f["episode"])):
            row = rows.loc[(str(key[0]), float(key[1]), int(key[2]))]
            assert (f["steps"][e], f["collisions"][e]) == (row["steps"], row["collisions"])
            for name, col in (("action_variance", "mean_action_variance"), ("entropy", "mean_entropy")):
                assert f[name][off[e]:off[e + 1]].astype(np.float64).mean() == pytest.approx(row[col], rel=1e-5, abs=1e-9)
    before = (tmp_path / "results.csv").read_bytes()
    # frames lost (a fresh checkout: frames/ is not committed): their episodes re-run for frames only
    (tmp_path / fr.FRAMES / "det-nav-seed0.npz").unlink()
    eng = CountingEngine()
    sw.run_sweep(cfg, cps, tmp_path, engine=eng, progress=False)
    assert sorted(eng.runs) == sorted(("det-nav", p, x, k) for p, x in cfg.trace_conditions for k in range(cfg.episodes))
    assert (tmp_path / "results.csv").read_bytes() == before, "a frames-only re-run leaves the rows as they were"
    assert not fr.read_frames(tmp_path, "det-nav", 0)["with_row"].any()
    # a killed unit's partial episode is folded in when the sweep restarts, and nothing re-runs
    f = fr.read_frames(tmp_path, "trust-nav", 0)
    row = {c: f[c][0] for c in ("perturbation", "level", "episode", "steps", "collisions", "reward")}
    fr.write_episode(tmp_path / fr.FRAMES / fr.PARTIAL / "trust-nav-seed0", row,
                     {n: np.zeros(f["steps"][0], np.float32) for n in ("action_variance", "logit_variance", "entropy", "top2_gap")})
    eng = CountingEngine()
    sw.run_sweep(cfg, cps, tmp_path, engine=eng, progress=False)
    assert eng.runs == [] and fr.read_frames(tmp_path, "trust-nav", 0)["entropy"][: f["steps"][0]].max() == 0
    # other settings on restart: the rows and their frames go together
    sw.run_sweep(cfg.replace(max_steps=11, trace_conditions=()), cps, tmp_path, engine="serial", progress=False,
                 on_mismatch="restart")
    assert fr.frame_keys(tmp_path) == set()
    with pytest.raises(ValueError, match="not conditions"):
        _tiny(trace_conditions=(("gaussian", 0.2),))
