"""Inputs checked at the public API (issue 40, item 4): env kwargs and reset options, Gaussians
built by user code, D-optimality of a complex matrix, NaN readings in the EKF, --set of an option
the agent never reads."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from trustnav_core.moments.gaussian import DiagGaussian, Gaussian


@pytest.mark.parametrize("kwargs,name", [({"zeta": math.nan}, "zeta"), ({"zeta": math.inf}, "zeta"),
                                         ({"lidar_sigma": math.nan}, "lidar_sigma"),
                                         ({"collision_margin": math.inf}, "collision_margin"),
                                         ({"landmark_sigma": (-0.1, 0.01)}, "landmark_sigma"),
                                         ({"filter_noise_scale": (1.0, math.nan)}, "filter_noise_scale"),
                                         ({"room_obstacles": (-1, 2)}, "room_obstacles"),
                                         ({"room_obstacles": (1.5, 2)}, "room_obstacles")])
def test_env_kwargs_must_be_finite_and_in_range(kwargs, name):
    from trustnav_core.world.env import TurtleBotEnv

    with pytest.raises(ValueError, match=name):
        TurtleBotEnv(**kwargs)


def test_env_reset_refuses_unknown_options():
    from trustnav_core.world.env import TurtleBotEnv

    env = TurtleBotEnv()
    with pytest.raises(ValueError, match=r"unknown option\(s\) \['start_pose'\]"):
        env.reset(seed=0, options={"start_pose": (1.0, 1.0, 0.0)})
    env.reset(seed=0, options={"start_split": "test"})  # a known one still works


@pytest.mark.parametrize("cov,message", [(torch.tensor([[1.0, 0.0], [0.0, -1e-2]]), "positive semi-definite"),
                                         (torch.tensor([[1.0, 0.5], [0.0, 1.0]]), "symmetric"),
                                         (torch.tensor([[1.0, math.nan], [math.nan, 1.0]]), "finite"),
                                         (torch.tensor([[1.0, 2.0], [2.0, 1.0]]), "positive semi-definite")])
def test_a_gaussian_from_user_code_must_be_finite_symmetric_psd(cov, message):
    with pytest.raises(ValueError, match=message):
        Gaussian(torch.zeros(2), cov)
    Gaussian(torch.zeros(2), cov, validate=False)  # the library's own path trusts its outputs


def test_gaussian_tolerates_round_off_and_diag_refuses_negative_or_nan():
    a = torch.randn(4, 4, generator=torch.Generator().manual_seed(0))
    Gaussian(torch.zeros(4), a @ a.T)  # symmetric to round-off: fine
    Gaussian(torch.zeros(2), torch.zeros(2, 2))  # a point mass is PSD
    with pytest.raises(ValueError, match="mean must be finite"):
        Gaussian(torch.tensor([math.nan, 0.0]), torch.eye(2))
    with pytest.raises(ValueError, match="var must be >= 0"):
        DiagGaussian(torch.zeros(3), torch.tensor([1.0, -0.5, 1.0]))
    with pytest.raises(ValueError, match="var must be finite"):
        DiagGaussian(torch.zeros(3), torch.tensor([1.0, math.nan, 1.0]))
    with pytest.raises(ValueError, match="x must be finite"):
        Gaussian.deterministic(torch.tensor([math.inf]))


def test_d_optimality_refuses_a_complex_matrix():
    from trustnav_core.slam.optimality import d_optimality

    with pytest.raises(TypeError, match="complex"):
        d_optimality(np.eye(2) * (1 + 1j))
    assert d_optimality(np.eye(2) * 4.0) == pytest.approx(4.0)


def test_ekf_refuses_nan_readings_and_increments():
    from trustnav_core.slam.ekf import EKFSLAM

    ekf = EKFSLAM(np.zeros(3), np.eye(3) * 1e-3, np.diag([1e-2, 1e-3]))
    with pytest.raises(ValueError, match="landmark readings z must be finite"):
        ekf.step(np.zeros(3), np.eye(3) * 1e-4, np.array([0]), np.array([[math.nan, 0.1]]))
    with pytest.raises(ValueError, match="odometry increment delta must be finite"):
        ekf.predict(np.array([math.nan, 0.0, 0.0]), np.eye(3) * 1e-4)
    assert np.isfinite(ekf.pose).all()
    ekf.step(np.zeros(3), np.eye(3) * 1e-4, np.array([0]), np.array([[1.0, 0.1]]))
    with pytest.raises(ValueError, match="must be finite"):
        ekf.update_landmarks(np.array([0]), np.array([[1.0, math.inf]]))


@pytest.mark.parametrize("agent,option", [("det-nav", "moment_rule=unscented"), ("trust-nav", "dropout=0.2"),
                                          ("det-nav", "beta=0.1"), ("trust-nav", "mc_samples=4")])
def test_train_refuses_an_option_the_agent_never_reads(tmp_path, capsys, agent, option):
    from trustnav_core import cli

    out = tmp_path / "r"
    assert cli.main(["train", "--agent", agent, "--preset", "smoke", "--out", str(out), "--set", option, "--quiet"]) == 2
    assert f"{agent} does not use it" in capsys.readouterr().err and not out.exists()


def test_activations_keep_their_bounds_and_nan_stays_nan():
    from trustnav_core.moments.activations import ReLU, Sigmoid, Tanh

    x = torch.tensor([-1.0, 0.5, 0.0])
    g = ReLU()(DiagGaussian._trusted(x, torch.tensor([math.nan, math.nan, 1.0])))  # as a layer passes it on
    assert torch.isnan(g.var[:2]).all() and float(g.var[2]) == 0.0, "a NaN variance must not become 0 where x <= 0"
    wide = DiagGaussian(torch.zeros(2), torch.tensor([1e30, 0.01]))
    assert float(Sigmoid()(wide).var.max()) == 0.25 and float(Tanh()(wide).var.max()) == 1.0
    assert float(Sigmoid()(wide).var[1]) == pytest.approx(0.01 / 16)  # inside the bound: Eq. 8 unchanged


def test_a_truncated_replay_memory_is_a_clear_error(tmp_path):
    from trustnav_core.agents import CheckpointError, train

    replay = {"replay_capacity": 64, "batch_size": 8, "learning_starts": 8, "gae_lambda": 0.0, "episodes": 3,
              "max_steps": 8}
    train("det-nav", "smoke", 0, tmp_path / "r", progress=False, overrides=replay, stop_after=1)
    data = (tmp_path / "r" / "replay.npz").read_bytes()
    (tmp_path / "r" / "replay.npz").write_bytes(data[:len(data) // 2])
    with pytest.raises(CheckpointError, match="replay.npz is not a readable replay memory"):
        train("det-nav", "smoke", 0, tmp_path / "r", progress=False, overrides=replay, resume=True)


def test_an_unreadable_committed_manifest_is_named(tmp_path):
    from trustnav_core.experiments import sweep as runs
    from trustnav_core.records import RecordError

    committed = tmp_path / "study" / "runs" / "det-nav-seed0"
    committed.mkdir(parents=True)
    (committed / "checkpoint.pt").write_bytes(b"x")
    (tmp_path / "study" / "manifest.json").write_text("{torn")
    with pytest.raises(RecordError, match="manifest.json is not a readable manifest"):
        runs.ensure_trained("det-nav", "smoke", 0, tmp_path / "out", committed=committed)


def test_train_refuses_an_out_it_cannot_write_before_any_work(tmp_path, capsys):
    from trustnav_core import cli

    (tmp_path / "file").write_text("")
    out = tmp_path / "file" / "run"
    assert cli.main(["train", "--agent", "det-nav", "--preset", "smoke", "--out", str(out), "--quiet"]) == 2
    assert "is not a folder; choose another --out" in capsys.readouterr().err
