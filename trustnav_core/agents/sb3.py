"""PPO and DQN from stable-baselines3 on our env, for context (book chapter 10b, issue 6).

These are *not* the paper's architecture: SB3's default ``MlpPolicy`` (two hidden layers of 64,
tanh for PPO / ReLU for DQN) on the raw 363-entry observation, SB3's default hyperparameters
except where named below, trained for a given number of env steps with the teaching preset's
env settings (ζ, f_D covariance, 500-step episodes). They answer one question: how do two
standard, well-tuned deep-RL algorithms do on this env in the same step budget?

:class:`SB3Agent` wraps a trained model in the evaluation API of the library's agents
(``act``, ``action_distribution`` with zero covariance, ``action_variance`` = 0,
``attack_objective``), so the lockstep evaluation, the sweep's perturbations and the attacks run
on it unchanged:

- PPO: ``action_distribution`` gives π(·|s) of its categorical policy; ``attack_objective`` is
  log π(a|s) (as Det-Nav's).
- DQN: it has no policy distribution; ``action_distribution`` gives the one-hot greedy action and
  ``attack_objective`` is ``log softmax(Q(s, ·))[a]`` — a surrogate whose gradient lowers the
  attacked action's Q-value relative to the others (what flips an argmax).

stable-baselines3 is imported only when these functions run (pinned in requirements.txt).
"""

from __future__ import annotations

import pathlib

import numpy as np
import torch

from trustnav_core.agents.base import Agent
from trustnav_core.agents.presets import get_preset, require_int
from trustnav_core.moments import Gaussian

__all__ = ["SB3_ALGOS", "SB3Agent", "train_sb3", "load_sb3", "sb3_key", "store_sb3", "stored_sb3"]

SB3_ALGOS = ("ppo", "dqn")
# Departures from SB3's defaults, each for the step budgets used here (thousands, not millions):
PPO_KWARGS = dict(n_steps=512, batch_size=64, gamma=0.95, ent_coef=0.01)  # γ as the teaching preset
DQN_KWARGS = dict(learning_starts=500, buffer_size=50_000, target_update_interval=500, exploration_fraction=0.3,
                  gamma=0.95, train_freq=4)


def _import_sb3():
    try:
        import stable_baselines3
    except ImportError:  # pragma: no cover - pinned in requirements.txt
        raise ImportError("PPO/DQN need stable-baselines3: pip install 'stable-baselines3>=2.3' "
                          "(pinned in requirements.txt)") from None
    return stable_baselines3


def _env(preset: str, seed: int, max_steps: int | None):
    import gymnasium

    import trustnav_core  # noqa: F401

    cfg = get_preset(preset, "det-nav")
    env = gymnasium.make(cfg.env_id, zeta=cfg.zeta, fd_cov=cfg.fd_cov, bonus=cfg.bonus, max_episode_steps=max_steps or cfg.max_steps)
    env.reset(seed=seed)
    return env, cfg


class SB3Agent:
    """A trained SB3 model behind the library's evaluation API (see the module docstring).

    ``name``: ``"ppo"`` | ``"dqn"``; ``config``: the preset config whose env settings it trained with
    (the evaluation uses the same ζ and f_D covariance)."""

    sampled_policy = False
    variational = False

    def __init__(self, algo: str, model, config):
        if algo not in SB3_ALGOS:
            raise ValueError(f"algo must be one of {SB3_ALGOS}, got {algo!r}")
        self.name, self.model, self.config = algo, model, config
        self.model.policy.set_training_mode(False)
        for p in self.model.policy.parameters():
            p.requires_grad_(False)

    def _scores(self, obs: torch.Tensor) -> torch.Tensor:
        """PPO: log π(·|s) ``[B, 3]``; DQN: log softmax Q(s, ·) ``[B, 3]`` (differentiable)."""
        pol = self.model.policy
        if self.name == "ppo":
            return pol.get_distribution(obs).distribution.logits.log_softmax(-1)
        return pol.q_net(obs).log_softmax(-1)

    @torch.no_grad()
    def action_distribution(self, obs) -> Gaussian:
        """π(·|s) (PPO) or the one-hot greedy action (DQN) ``[3]`` / ``[B, 3]``, zero covariance."""
        single = np.ndim(obs) == 1
        s = self._scores(Agent.obs_tensor(obs))  # the one observation check: [363] or [B, 363], float32
        p = s.exp() if self.name == "ppo" else torch.nn.functional.one_hot(s.argmax(-1), 3).to(s.dtype)
        g = Gaussian(p, p.new_zeros(*p.shape, 3), validate=False)
        return Gaussian(g.mean[0], g.cov[0], validate=False) if single else g

    @torch.no_grad()
    def act(self, obs) -> int:
        """Greedy action for one observation ``[363]``."""
        return int(self._scores(Agent.one_obs_tensor(obs, "act"))[0].argmax())

    def action_variance(self, obs) -> float:
        return 0.0

    def attack_objective(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """log π(a|s) (PPO) or log softmax Q(s, ·)[a] (DQN) ``[B]``, differentiable w.r.t. ``obs [B, 363]``."""
        if not isinstance(obs, torch.Tensor) or not obs.is_floating_point():
            raise TypeError("obs must be a floating-point torch tensor [B, 363]")
        with torch.enable_grad():
            return self._scores(obs.to(torch.float32)).gather(-1, action.long().unsqueeze(-1)).squeeze(-1)

    def __repr__(self) -> str:
        return f"SB3Agent({self.name!r})"


def train_sb3(algo: str, total_steps: int, seed: int = 0, out_dir=None, *, preset: str = "teaching",
              max_steps: int | None = None) -> SB3Agent:
    """Train PPO or DQN (SB3 ``MlpPolicy``) for ``total_steps`` env steps on ``trustnav/TurtleBot-v0``
    with ``preset``'s env settings; saves ``out_dir/<algo>.zip`` if ``out_dir`` is given. torch runs
    single-threaded (determinism given ``seed``, as our training loop)."""
    if algo not in SB3_ALGOS:
        raise ValueError(f"algo must be one of {SB3_ALGOS}, got {algo!r}")
    require_int(total_steps, "total_steps", low=1)
    sb3 = _import_sb3()
    env, cfg = _env(preset, seed, max_steps)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        model = _model(sb3, algo, env, seed, total_steps)
        # SB3's default logger makes an empty /tmp/SB3-<date> folder per run; this one writes nowhere
        model.set_logger(sb3.common.logger.Logger(folder=None, output_formats=[]))
        model.learn(total_timesteps=total_steps, progress_bar=False)
    finally:
        torch.set_num_threads(threads)
        env.close()
    if out_dir is not None:
        out = pathlib.Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        model.save(out / f"{algo}.zip")
    return SB3Agent(algo, model, cfg)


def _model(sb3, algo: str, env, seed: int, total_steps: int):
    """An untrained SB3 model of ``algo`` (``MlpPolicy``, this module's settings) on ``env``."""
    if algo == "ppo":
        return sb3.PPO("MlpPolicy", env, seed=seed, device="cpu", **PPO_KWARGS)
    return sb3.DQN("MlpPolicy", env, seed=seed, device="cpu",
                   **{**DQN_KWARGS, "learning_starts": min(DQN_KWARGS["learning_starts"], total_steps)})


def load_sb3(path, algo: str | None = None, *, preset: str = "teaching") -> SB3Agent:
    """An :class:`SB3Agent` from a saved ``ppo.zip`` / ``dqn.zip`` (``algo`` from the file name if None)."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no saved SB3 model at {path}")
    algo = algo or path.stem
    if algo not in SB3_ALGOS:
        raise ValueError(f"cannot tell the algorithm of {path}; pass algo='ppo' or 'dqn'")
    sb3 = _import_sb3()
    model = (sb3.PPO if algo == "ppo" else sb3.DQN).load(path, device="cpu")
    return SB3Agent(algo, model, get_preset(preset, "det-nav"))


def sb3_key(algos, total_steps: int, seed: int = 0, preset: str = "teaching") -> dict:
    """What trained models stored by :func:`store_sb3` depend on: this code, stable-baselines3's
    version, the algorithms, the step budget, the seed and the preset (its env settings)."""
    from trustnav_core.records import code_hash

    return {"computation": "train_sb3", "algos": list(algos), "total_steps": int(total_steps), "seed": int(seed),
            "preset": preset, "stable_baselines3": _import_sb3().__version__, "source_sha256": code_hash()}


def store_sb3(folder, algos=SB3_ALGOS, total_steps: int = 10_000, seed: int = 0, preset: str = "teaching",
              command: str = "") -> dict:
    """Train every algorithm of ``algos`` and store its policy's weights, ``folder/<algo>.pt`` (the
    state dict alone, float32: what evaluating needs, without the optimizer's state), with a
    manifest under :func:`sb3_key` and each policy's :func:`~trustnav_core.manifest.state_digest`;
    returns the manifest."""
    import time

    from trustnav_core.manifest import state_digest, write_manifest

    folder = pathlib.Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    t0, digests = time.perf_counter(), {}
    for algo in algos:
        policy = train_sb3(algo, total_steps, seed, preset=preset).model.policy
        torch.save(policy.state_dict(), folder / f"{algo}.pt")
        digests[algo] = state_digest(policy)
    key = sb3_key(algos, total_steps, seed, preset)
    return write_manifest(folder / "manifest.json", command=command, configs={"sb3": key},
                          wall_s=time.perf_counter() - t0, threads=1, extra={"key": key, "state_digests": digests})


def stored_sb3(folder, algos, total_steps: int, seed: int = 0, preset: str = "teaching") -> dict | None:
    """``{algo: SB3Agent}`` from ``folder`` when :func:`store_sb3` stored them under exactly this
    code and these settings (what training here would reproduce), else None."""
    from trustnav_core.manifest import stored_matches

    if not stored_matches(folder, sb3_key(algos, total_steps, seed, preset)):
        return None
    sb3, agents = _import_sb3(), {}
    for algo in algos:
        env, cfg = _env(preset, seed, None)
        model = _model(sb3, algo, env, seed, total_steps)
        env.close()
        model.policy.load_state_dict(torch.load(pathlib.Path(folder) / f"{algo}.pt", weights_only=True))
        agents[algo] = SB3Agent(algo, model, cfg)
    return agents
