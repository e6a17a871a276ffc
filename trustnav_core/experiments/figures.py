"""Writes the robustness study's figures (Figs. 3–6) to files; the plotting is in
:mod:`trustnav_core.viz.robustness`. Book chapters 8 and 9."""

from __future__ import annotations

import pathlib

import numpy as np

__all__ = ["observation_examples", "write_figures", "FIG5_STDS"]

FIG5_STDS = (0.0, 0.1, 0.2, 0.3)  # the noise stds of the paper's Fig. 5


def observation_examples(stds=FIG5_STDS, seed: int = 3, depth_width: int = 128, depth_height: int = 64,
                         steps: int = 0) -> dict:
    """LiDAR observations and depth-camera views of one pose under Gaussian noise of each std.

    The LiDAR part of the agents' observation (360 ranges / 3.5 m) gets :func:`gaussian_noise`
    (clipped); the depth view is :func:`~trustnav_core.world.depth.depth_image` of the depth strip
    seen from the same pose, with per-pixel Gaussian noise (the paper perturbed depth images). The
    same standard normals are scaled by every std (one generator seed). ``steps`` forward steps
    after the reset move the robot off its start.
    """
    import gymnasium

    import trustnav_core  # noqa: F401
    from trustnav_core.attacks import gaussian_noise
    from trustnav_core.world.depth import depth_image

    lidar_env = gymnasium.make("trustnav/TurtleBot-v0")
    depth_env = gymnasium.make("trustnav/TurtleBot-v0", observation="depth", depth_width=depth_width)
    try:
        obs, _ = lidar_env.reset(seed=seed)
        dobs, _ = depth_env.reset(seed=seed)
        for _ in range(steps):
            obs, *_ = lidar_env.step(0)
            dobs, *_ = depth_env.step(0)
    finally:
        lidar_env.close()
        depth_env.close()
    n = lidar_env.unwrapped.lidar.n_beams
    ranges = obs[:n]
    image = depth_image(dobs[:depth_width], height=depth_height)
    lidar, depth = [], []
    for std in stds:
        lidar.append(gaussian_noise(ranges, std, np.random.default_rng(seed)))
        depth.append(gaussian_noise(image, std, np.random.default_rng(seed + 1)))
    return {"stds": tuple(stds), "lidar": lidar, "depth": depth, "angles": np.arange(n) * 2 * np.pi / n,
            "range_max": float(lidar_env.unwrapped.lidar.range_max)}


def write_figures(df, out_dir, metrics: dict | None = None, dpi: int = 120) -> dict[str, pathlib.Path]:
    """Saves Fig. 3 (if training ``metrics`` ``{(agent, seed): DataFrame}`` are given), Fig. 4, 5 and
    6 as PNG files in ``out_dir``; returns name → path."""
    import matplotlib.pyplot as plt

    from trustnav_core.experiments.tables import condition_summary, first_significant, wilcoxon_variance
    from trustnav_core.viz import robustness as viz

    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    figs = {}
    if metrics:
        figs["fig3_training"] = viz.training_curves(metrics)
    figs["fig4_rewards"] = viz.reward_panels(df)
    figs["fig5_observations"] = viz.observation_panels(observation_examples())
    figs["fig6_snr"] = viz.snr_panels(condition_summary(df), first_significant(wilcoxon_variance(df)))
    paths = {}
    for name, fig in figs.items():
        paths[name] = out / f"{name}.png"
        fig.savefig(paths[name], dpi=dpi)
        plt.close(fig)
    return paths
