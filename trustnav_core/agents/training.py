"""The training loop of both agents — Algorithm 1, readable top to bottom (book chapter 7).

``train(agent, preset, seed, out_dir)`` runs K episodes of at most T steps (Algorithm 1 lines 3–5):

- **step 6–8**: one policy forward at s_t (moments for Trust-Nav), action selection
  (:mod:`~trustnav_core.agents.exploration`), one env step;
- **step 9–13**: the update (:class:`Learner`): value forward, δ (Eq. 9), critic loss ½δ² (Eq. 15)
  and its descent step (step 12), then the actor objective δ·ℓ − βKL (Eq. 14) and its *ascent*
  step (step 13 prints a descent step: errata). When an update happens depends on the preset:
  on-policy (every ``rollout_steps`` steps, on the steps since the last update, which may span
  episodes; the pending ones travel in the checkpoint) or with the replay memory of Table 1 (every step, on ``batch_size`` transitions drawn
  from it; :mod:`~trustnav_core.agents.replay` says what that means for on-policy correctness).

Outputs in ``out_dir``: ``config.json``, ``metrics.csv`` (one row per episode, :data:`METRIC_COLUMNS`),
``checkpoint.pt`` (every ``checkpoint_every`` episodes, atomically; ``torch.load(weights_only=True)``
reads it) and, with a replay memory, ``replay.npz``.

**Determinism.** torch runs single-threaded inside :func:`train`; the networks are initialised
after ``torch.manual_seed(seed)``; episode k resets the env with a seed derived from (seed, k) and
draws every random number of that episode (ε coins, action samples, replay batches) from a
``numpy`` generator derived from (seed, k). So the state at an episode boundary is the networks,
the optimisers, the counters, the replay memory and the rollout not yet used for an update —
exactly what the checkpoint holds — and a resumed run reproduces the uninterrupted one number for
number.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import pathlib
import time
from dataclasses import dataclass

import numpy as np
import torch

from trustnav_core.agents import losses
from trustnav_core.agents.checkpoint import (CheckpointError, agent_from_checkpoint, atomic_save, atomic_savez,
                                             load_agent, load_checkpoint, make_agent, FORMAT, VERSION)
from trustnav_core.agents.exploration import EpsilonSchedule
from trustnav_core.agents.networks import OBS_DIM
from trustnav_core.agents.presets import AGENTS, TrainConfig, get_preset
from trustnav_core.agents.replay import ReplayMemory

__all__ = ["METRIC_COLUMNS", "Batch", "rollout_batch", "Learner", "TrainResult", "train", "ensure_trained", "read_metrics",
           "episode_streams", "make_env", "default_runs_dir", "run_dir"]

METRIC_COLUMNS = (
    "episode",  # 0-based episode index
    "env_steps",  # env steps so far, this episode included
    "steps",  # steps of this episode
    "reward",  # Σ_t r_t (Eq. 10, unscaled)
    "max_step_reward",  # max_t r_t
    "collisions",  # 1 if the episode ended in a collision
    "truncated",  # 1 if it hit the step limit
    "forward_fraction",  # share of forward actions
    "mean_action_variance",  # mean over the episode's states of tr Σ_a [probability²] (0 for Det-Nav)
    "mean_f_d",  # mean f_D (Eq. 1) over the episode's steps
    "epsilon",  # ε at the episode's last step
    "updates",  # updates so far
    "actor_loss",  # mean −(Eq. 14 objective + entropy bonus) over this episode's updates
    "critic_loss",  # mean Eq. 15 loss over this episode's updates
    "kl",  # KL[q‖p] after the episode (Eq. 4) [nats]; 0 for Det-Nav
    "val_reward",  # mean greedy validation reward if a validation ran after this episode, else empty
    "best_val_reward",  # best validation reward so far (the snapshot in best.pt)
    "wall_s",  # wall-clock seconds since the run started (not reproducible; excluded from comparisons)
)


def episode_streams(seed: int, episode: int) -> tuple[int, np.random.Generator]:
    """``(env reset seed, numpy generator)`` of episode ``episode`` of a run with ``seed``."""
    env_seed = int(np.random.SeedSequence([seed, episode, 0]).generate_state(1)[0])
    return env_seed, np.random.default_rng(np.random.SeedSequence([seed, episode, 1]))


def make_env(config: TrainConfig, **extra):
    import gymnasium

    import trustnav_core  # noqa: F401  (registers the env ids)

    return gymnasium.make(config.env_id, zeta=config.zeta, fd_cov=config.fd_cov,
                          max_episode_steps=config.max_steps, **extra)


# ---------------------------------------------------------------------------------- the update
@dataclass
class Batch:
    """Transitions for one update (tensors ``[B, ...]``).

    ``consecutive``: an on-policy rollout in time order (it may span episodes; ``episode_end`` marks
    the last step of each, terminated or truncated) — then λ-returns are defined and ``next_obs[t]``
    equals ``obs[t+1]`` except at episode ends. Otherwise (a replay batch) transitions are unrelated.
    """

    obs: torch.Tensor
    action: torch.Tensor
    target: torch.Tensor
    reward: torch.Tensor
    next_obs: torch.Tensor
    terminated: torch.Tensor
    from_policy: torch.Tensor
    episode_end: torch.Tensor
    consecutive: bool

    @classmethod
    def from_arrays(cls, d: dict, consecutive: bool) -> "Batch":
        t = {k: torch.as_tensor(np.asarray(v)) for k, v in d.items()}
        end = t.get("episode_end", t["terminated"])
        return cls(obs=t["obs"].float(), action=t["action"].long(), target=t["target"].float(),
                   reward=t["reward"].float(), next_obs=t["next_obs"].float(), terminated=t["terminated"].float(),
                   from_policy=t["from_policy"].float(), episode_end=end.float(), consecutive=consecutive)


ROLLOUT_FIELDS = ("obs", "action", "target", "reward", "next_obs", "terminated", "from_policy", "episode_end")


def rollout_arrays(rollout: list[tuple]) -> dict[str, np.ndarray]:
    """A list of transition tuples (:data:`ROLLOUT_FIELDS` order) → dict of stacked numpy arrays."""
    cols = list(zip(*rollout))
    dtypes = (np.float32, np.int64, np.float32, np.float32, np.float32, np.float32, np.float32, np.float32)
    return {name: np.asarray(np.stack(col) if name in ("obs", "target", "next_obs") else col, dtype=dt)
            for name, col, dt in zip(ROLLOUT_FIELDS, cols, dtypes)}


def rollout_batch(segments) -> Batch:
    """The on-policy batch of one rollout (a list of transitions in time order) or of several
    (a list of such lists, one per env): segments are concatenated and the last step of each is
    marked as a boundary (``episode_end``), where λ-returns stop and V(s_{t+1}) is evaluated."""
    if segments and isinstance(segments[0], tuple):
        segments = [segments]
    flat = []
    for seg in segments:
        if seg:
            flat.extend(seg[:-1])
            flat.append((*seg[-1][:7], True))
    return Batch.from_arrays(rollout_arrays(flat), consecutive=True)


class Learner:
    """Algorithm 1 steps 9–13 for one agent: two Adam optimisers and :meth:`update`."""

    def __init__(self, agent, config: TrainConfig):
        self.agent = agent
        self.config = config
        self.opt_critic = torch.optim.Adam(agent.critic.parameters(), lr=config.lr_critic, eps=config.adam_eps)
        self.opt_actor = torch.optim.Adam(agent.actor.parameters(), lr=config.lr_actor, eps=config.adam_eps)
        self.is_trust = getattr(agent, "variational", agent.name == "trust-nav")  # has a KL term (Trust-Nav, BBB)
        self.actor_active = config.actor_starts == 0
        self.entropy_coef = config.entropy_coef  # current bonus weight (entropy_anneal decays it)
        self.adv_var = torch.zeros((), dtype=torch.float64)  # running variance of advantages ("running")
        self.adv_count = 0  # updates that fed it (bias correction, like Adam's)

    def normalise(self, adv: torch.Tensor) -> torch.Tensor:
        """The advantage weights of the actor loss (``advantage_norm``): as they are, standardised per
        batch, or centred per batch and divided by the running RMS of past batches' advantages."""
        mode = self.config.advantage_norm
        if mode == "none":
            return adv
        if mode == "batch":
            return losses.standardise(adv)
        centred = adv - adv.mean() if adv.numel() > 1 else adv
        d = self.config.advantage_decay
        self.adv_var = d * self.adv_var + (1 - d) * centred.detach().double().pow(2).mean()
        self.adv_count += 1
        var = self.adv_var / (1 - d ** self.adv_count)
        return centred / (var.sqrt().to(adv.dtype) + 1e-8)

    def losses(self, b: Batch, actor_objective=losses.actor_objective) -> dict[str, torch.Tensor]:
        """Critic loss (Eq. 15 / λ-return), actor loss −(Eq. 14 + entropy bonus) and parts, with graphs.

        ``actor_objective`` is Eq. 14 (:func:`~trustnav_core.agents.losses.actor_objective`); the
        checks pass a wrong one to show that :func:`~trustnav_core.checks.agents.check_delta_detached` fails.
        """
        cfg, agent = self.config, self.agent
        n = b.obs.shape[0]
        # Step 9: value forward and δ (Eq. 9). For a rollout, V(s_{t+1}) = V(s_{t+1} as the next obs)
        # is already among the V(s_t) except at episode ends and after the last step: one extra small forward.
        if b.consecutive:
            v, v_next = self._rollout_values(b)
        else:
            v_all = agent.value(torch.cat([b.obs, b.next_obs]))
            v, v_next = v_all[:n], v_all[n:]
        if cfg.critic_gradient == "semi":
            v_next = v_next.detach()
        delta = losses.td_error(b.reward * cfg.reward_scale, v, v_next, b.terminated, cfg.gamma)
        # Step 10: critic loss. λ = 0: ½δ² (Eq. 15); λ > 0: ½(G^λ − V)² with G^λ = A^λ + V.
        adv = losses.lambda_advantages(delta, b.episode_end, cfg.gamma, cfg.gae_lambda)  # = δ for λ = 0
        if cfg.gae_lambda > 0:
            critic = 0.5 * (adv.detach() + v.detach() - v).pow(2).mean()
        else:
            critic = losses.critic_loss(delta)
        # Step 11: actor objective δ·ℓ − β KL (Eq. 14), plus the entropy bonus. δ still carries the critic's
        # graph here: actor_objective detaches it — the one place, checked by check_delta_detached.
        # Step 11: actor objective δ·ℓ − β KL (Eq. 14), plus the entropy bonus. δ still carries the critic's
        # graph here: actor_objective detaches it — the one place, checked by check_delta_detached.
        actor, ell, kl, entropy = self._actor_loss(self.normalise(adv), b, None, actor_objective)
        return {"critic": critic, "actor": actor, "delta": delta.detach(), "advantage": adv.detach(), "loglik": ell, "kl": kl,
                "entropy": entropy}

    def _rollout_values(self, b: Batch) -> tuple[torch.Tensor, torch.Tensor]:
        """V(s_t), V(s_{t+1}) ``[n]`` of a consecutive batch: V(s_{t+1}) is the next step's V(s_t) except
        at episode ends and after the last step, where one extra small forward evaluates ``next_obs``."""
        n = b.obs.shape[0]
        v = self.agent.value(b.obs)
        ends = torch.nonzero(b.episode_end[:-1] > 0).flatten().tolist() + [n - 1]
        v_ends = self.agent.value(b.next_obs[ends])
        return v, torch.cat([v[1:], v.new_zeros(1)]).index_put((torch.tensor(ends),), v_ends)

    def _actor_loss(self, weight: torch.Tensor, b: Batch, idx, actor_objective=None):
        """Step 11 on the transitions ``idx`` of ``b`` (None: all): −(δ·ℓ − β KL + entropy bonus)
        (Eq. 14) with advantage weights ``weight``. Returns ``(actor loss, ℓ_t, KL, entropy)``."""
        cfg, agent = self.config, self.agent
        pick = (lambda x: x) if idx is None else (lambda x: x[idx])
        g = agent.policy(pick(b.obs))
        ell = agent.loglik_from(g, pick(b.action), pick(b.target))
        kl = agent.kl() if self.is_trust and cfg.beta > 0 else torch.zeros(())
        # ε-greedy actions were drawn from the uniform distribution, not from π: an on-policy actor
        # gradient must skip them; with the sampled target they have no matching vector at all.
        on_policy_only = cfg.actor_on_policy or (self.is_trust and cfg.likelihood_target == "sampled")
        mask = pick(b.from_policy) if on_policy_only else None
        objective = (actor_objective or losses.actor_objective)(weight, ell, kl, cfg.beta, mask)
        entropy = losses.mean_entropy(g.mean) if self.entropy_coef > 0 else torch.zeros(())
        return -(objective + self.entropy_coef * entropy), ell, kl, entropy

    def set_progress(self, env_steps: int) -> None:
        """Before an update after ``env_steps`` steps: whether the actor learns yet (``actor_starts``),
        and the linear annealing of the entropy weight (``entropy_anneal``) and of the learning rates
        (``lr_anneal``): x_n = x (1 − n / total_steps)."""
        cfg = self.config
        self.actor_active = env_steps >= cfg.actor_starts
        frac = max(0.0, 1.0 - env_steps / cfg.total_steps) if cfg.total_steps else 1.0
        self.entropy_coef = cfg.entropy_coef * (frac if cfg.entropy_anneal else 1.0)
        if not cfg.lr_anneal:
            return
        for opt, lr in ((self.opt_actor, cfg.lr_actor), (self.opt_critic, cfg.lr_critic)):
            for group in opt.param_groups:
                group["lr"] = lr * frac

    def update(self, b: Batch, rng: np.random.Generator | None = None) -> dict[str, float]:
        """Steps 12–13: one descent step on the critic loss, one ascent step on Eq. 14.

        With ``minibatch_size`` set, a rollout is first scored whole (δ, λ-advantages and value
        targets from the current networks, no gradients), then cut into shuffled minibatches (order
        from ``rng``), and each minibatch gets one critic and one actor step — every transition is
        still used once, but consecutive gradient steps see decorrelated samples.
        """
        cfg = self.config
        if cfg.minibatch_size and b.consecutive and b.obs.shape[0] > cfg.minibatch_size:
            return self._minibatch_update(b, rng if rng is not None else np.random.default_rng(0))
        return self._step(self.losses(b))

    def _minibatch_update(self, b: Batch, rng: np.random.Generator) -> dict[str, float]:
        cfg, agent = self.config, self.agent
        n = b.obs.shape[0]
        with torch.no_grad():
            v, v_next = self._rollout_values(b)
            delta = losses.td_error(b.reward * cfg.reward_scale, v, v_next, b.terminated, cfg.gamma)
            adv = losses.lambda_advantages(delta, b.episode_end, cfg.gamma, cfg.gae_lambda)
            target = adv + v  # the λ-return (λ = 0: r + γV(s'), the bootstrapped target of Eq. 15)
        order = torch.from_numpy(rng.permutation(n))
        stats = []
        for idx in order.split(cfg.minibatch_size):
            critic = 0.5 * (target[idx] - agent.value(b.obs[idx])).pow(2).mean()
            actor, _, kl, _ = self._actor_loss(self.normalise(adv[idx]), b, idx)
            stats.append(self._step({"critic": critic, "actor": actor, "kl": kl}))
        return {k: float(np.mean([s[k] for s in stats])) for k in stats[0]}

    def _step(self, parts: dict) -> dict[str, float]:
        cfg = self.config
        self.opt_critic.zero_grad(set_to_none=True)
        self.opt_actor.zero_grad(set_to_none=True)
        parts["critic"].backward()
        if cfg.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(self.agent.critic.parameters(), cfg.grad_clip)
        self.opt_critic.step()
        if self.actor_active:
            parts["actor"].backward()
            if cfg.grad_clip > 0:
                torch.nn.utils.clip_grad_norm_(self.agent.actor.parameters(), cfg.grad_clip)
            self.opt_actor.step()
        return {k: float(parts[v].detach()) for k, v in (("actor_loss", "actor"), ("critic_loss", "critic"), ("kl", "kl"))}

    def state_dict(self) -> dict:
        return {"actor_optimizer": self.opt_actor.state_dict(), "critic_optimizer": self.opt_critic.state_dict(),
                "advantage_stats": {"var": self.adv_var.clone(), "count": self.adv_count}}

    def load_state_dict(self, d: dict) -> None:
        self.opt_actor.load_state_dict(d["actor_optimizer"])
        self.opt_critic.load_state_dict(d["critic_optimizer"])
        stats = d.get("advantage_stats") or {"var": torch.zeros((), dtype=torch.float64), "count": 0}
        self.adv_var, self.adv_count = stats["var"].clone().double(), int(stats["count"])


# ---------------------------------------------------------------------------------- run files
@dataclass
class TrainResult:
    agent: object
    metrics: list[dict]
    out_dir: pathlib.Path
    finished: bool
    config: TrainConfig


def _write_metrics(path: pathlib.Path, rows: list[dict]) -> None:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=METRIC_COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    tmp = path.with_suffix(".csv.tmp")
    tmp.write_text(buf.getvalue())
    os.replace(tmp, path)


def _append_metrics(path: pathlib.Path, row: dict) -> None:
    with open(path, "a", newline="") as f:
        csv.DictWriter(f, fieldnames=METRIC_COLUMNS, lineterminator="\n").writerow(row)
        f.flush()


def read_metrics(out_dir):
    """``metrics.csv`` of a run as a pandas DataFrame."""
    import pandas as pd

    path = pathlib.Path(out_dir) / "metrics.csv"
    if not path.is_file():
        raise FileNotFoundError(f"no metrics.csv in {out_dir}")
    return pd.read_csv(path)


def _require_tensorboard() -> None:
    import importlib.util

    if importlib.util.find_spec("tensorboard") is None:
        raise RuntimeError("--tensorboard needs the 'tensorboard' package, which is not installed; "
                           "install it with `pip install tensorboard` (it is optional and not in requirements.txt)")


def _tensorboard_writer(out_dir: pathlib.Path):
    _require_tensorboard()
    from torch.utils.tensorboard import SummaryWriter

    return SummaryWriter(log_dir=str(out_dir / "tensorboard"))


def _config_diff(a: dict, b: dict) -> list[str]:
    # a field a checkpoint predates is at its default value (TrainConfig.from_dict fills it in):
    # a config field added later does not make every saved run look different
    a, b = TrainConfig.from_dict(a).to_dict(), TrainConfig.from_dict(b).to_dict()
    keys = sorted((set(a) | set(b)) - {"notes"})
    return [f"{k}: {a.get(k)!r} vs {b.get(k)!r}" for k in keys if a.get(k) != b.get(k)]


def resolve_config(agent: str, preset: str | TrainConfig, overrides: dict | None) -> TrainConfig:
    if isinstance(preset, TrainConfig):
        cfg = preset
        if cfg.agent != agent:
            raise ValueError(f"config is for {cfg.agent!r}, not {agent!r}")
    else:
        cfg = get_preset(preset, agent)
    return cfg.replace(**overrides) if overrides else cfg


# ---------------------------------------------------------------------------------- the loop
def train(agent: str = "trust-nav", preset: str | TrainConfig = "teaching", seed: int = 0, out_dir="runs/train", *,
          resume: bool = False, tensorboard: bool = False, progress: bool = True, overrides: dict | None = None,
          stop_after: int | None = None) -> TrainResult:
    """Train ``agent`` with ``preset`` (a name or a :class:`TrainConfig`) and ``seed`` into ``out_dir``.

    ``resume=True`` continues from ``out_dir/checkpoint.pt`` (the same agent, config and seed are
    required). ``stop_after=k`` returns after k finished episodes in total, as if the run had been
    killed there (tests). Returns a :class:`TrainResult`.
    """
    if agent not in AGENTS:
        raise ValueError(f"unknown agent {agent!r}; choose one of {AGENTS}")
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise ValueError(f"seed must be a non-negative int, got {seed!r}")
    cfg = resolve_config(agent, preset, overrides)
    if tensorboard:
        _require_tensorboard()
    out = pathlib.Path(out_dir)
    ckpt_path = out / "checkpoint.pt"
    if ckpt_path.exists() and not resume:
        raise FileExistsError(f"{out} already holds a run (checkpoint.pt); pass --resume to continue it "
                              "or choose another --out")
    if out.exists() and not out.is_dir():
        raise NotADirectoryError(f"--out {out} exists and is not a directory")
    out.mkdir(parents=True, exist_ok=True)

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # determinism (and no oversubscription of two cores)
    try:
        return _train(cfg, seed, out, ckpt_path if (resume and ckpt_path.exists()) else None,
                      tensorboard, progress, stop_after)
    finally:
        torch.set_num_threads(threads)


def _train(cfg: TrainConfig, seed: int, out: pathlib.Path, resume_from, tensorboard: bool, progress: bool,
           stop_after: int | None) -> TrainResult:
    torch.manual_seed(seed)
    agent = make_agent(cfg.agent, cfg)
    learner = Learner(agent, cfg)
    memory = ReplayMemory(cfg.replay_capacity, OBS_DIM) if cfg.uses_replay else None
    metrics: list[dict] = []
    rollout: list[list[tuple]] = [[] for _ in range(cfg.num_envs)]  # per env: steps since the last update
    since = 0  # time steps since the last on-policy update
    best = {"reward": -math.inf, "env_steps": -1, "next": cfg.eval_every}  # validation bookkeeping
    episodes_done = env_steps = updates = 0
    wall_before = 0.0
    if resume_from is not None:
        ckpt = load_checkpoint(resume_from)
        if ckpt["agent"] != cfg.agent:
            raise CheckpointError(f"{resume_from} holds a {ckpt['agent']} run, not {cfg.agent}")
        if ckpt.get("seed") != seed:
            raise CheckpointError(f"{resume_from} was trained with --seed {ckpt.get('seed')}, not {seed}")
        diff = _config_diff(ckpt["config"], cfg.to_dict())
        if diff:
            raise CheckpointError(f"{resume_from} was trained with another config ({'; '.join(diff[:6])}); "
                                  "resume with the same --preset/--set or choose another --out")
        agent = agent_from_checkpoint(ckpt, str(resume_from))
        learner = Learner(agent, cfg)
        learner.load_state_dict(ckpt)
        metrics = list(ckpt["metrics"])
        episodes_done, env_steps, updates = int(ckpt["episodes_done"]), int(ckpt["env_steps"]), int(ckpt["updates"])
        wall_before = float(ckpt["wall_s"])
        if memory is not None:
            memory = _load_replay(out, ckpt)
        rollout, since = _rollout_from_state(ckpt.get("rollout"), cfg.num_envs)
        best = dict(ckpt.get("validation") or best)
        if ckpt.get("finished"):
            _write_metrics(out / "metrics.csv", metrics)
            return TrainResult(agent.parameters_frozen(), metrics, out, True, cfg)
    else:
        (out / "config.json").write_text(json.dumps({"seed": seed, **cfg.to_dict()}, indent=2, sort_keys=True) + "\n")
    _write_metrics(out / "metrics.csv", metrics)  # consistent with the checkpoint (or empty)

    writer = _tensorboard_writer(out) if tensorboard else None
    schedule = EpsilonSchedule(cfg.epsilon_start, cfg.epsilon_decay, cfg.epsilon_min, cfg.epsilon_schedule)
    n_envs = cfg.num_envs
    envs = [make_env(cfg) for _ in range(n_envs)]
    val_envs = ([make_env(cfg.replace(max_steps=cfg.eval_max_steps)) for _ in range(cfg.eval_episodes)]
                if cfg.eval_every else [])
    bar = _progress_bar(cfg, seed, episodes_done, env_steps, progress)
    t_start = time.perf_counter()
    finished = False
    try:
        episode = episodes_done
        while True:
            if episode >= cfg.episodes or (cfg.total_steps and env_steps >= cfg.total_steps):
                finished = True
                break
            if stop_after is not None and episode >= stop_after:
                break
            # ---- Algorithm 1, line 4: a round of num_envs episodes started together (one, in the paper);
            # every random number of episode k comes from (seed, k), so a round is reproducible on its own.
            n_round = min(n_envs, cfg.episodes - episode)
            streams = [episode_streams(seed, episode + i) for i in range(n_round)]
            rngs = [rng for _, rng in streams]
            obs = [envs[i].reset(seed=streams[i][0])[0] for i in range(n_round)]
            eps_stats = [_new_episode_stats() for _ in range(n_round)]
            active = list(range(n_round))
            t = 0
            while active:  # line 5, for every env still running
                eps = schedule.value(env_steps, episode)
                steps = agent.explore_batch([obs[i] for i in active], eps, [rngs[i] for i in active])  # lines 6–7
                for i, step in zip(list(active), steps):
                    next_obs, reward, terminated, truncated, info = envs[i].step(step.action)  # line 8
                    truncated = bool(truncated or t == cfg.max_steps - 1)
                    env_steps += 1
                    _record(eps_stats[i], step, reward, info)
                    transition = (obs[i], step.action, step.target, reward, next_obs, terminated, step.from_policy)
                    if memory is not None:  # Table 1: every step, a batch from the replay memory (off-policy)
                        memory.add(*transition)
                        if len(memory) >= max(cfg.learning_starts, 1):
                            learner.set_progress(env_steps)
                            batch = Batch.from_arrays(memory.sample(cfg.batch_size, rngs[i]), consecutive=False)
                            eps_stats[i]["stats"].append(learner.update(batch))
                            updates += 1
                    else:
                        rollout[i].append((*transition, terminated or truncated))
                    obs[i] = next_obs
                    if terminated or truncated:
                        eps_stats[i]["collision"] = bool(info.get("collision", terminated))
                        eps_stats[i]["truncated"] = truncated and not terminated
                        eps_stats[i]["epsilon"] = eps
                        active.remove(i)
                t += 1
                # ---- lines 9–13 on-policy: every rollout_steps time steps, on every env's steps since the
                # last update (each env's segment in time order), used once
                if memory is None:
                    since += 1
                    if since == cfg.rollout_steps:
                        learner.set_progress(env_steps)
                        stats = learner.update(rollout_batch(rollout), rngs[0])
                        for i in range(n_round):
                            eps_stats[i]["stats"].append(stats)
                        updates += 1
                        rollout = [[] for _ in range(n_envs)]
                        since = 0
            # ---- bookkeeping: metrics rows (episode order), a checkpoint, the CSV lines, the progress bar
            wall = wall_before + time.perf_counter() - t_start
            rows = [_episode_row(episode + i, env_steps, eps_stats[i], updates, agent, wall) for i in range(n_round)]
            # ---- validation (greedy, held-out start poses) when the step counter has passed the next mark
            if cfg.eval_every and env_steps >= best["next"]:
                score = validate(agent, cfg, seed, val_envs)
                while best["next"] <= env_steps:
                    best["next"] += cfg.eval_every
                rows[-1]["val_reward"] = score
                if score >= best["reward"]:
                    best.update(reward=score, env_steps=env_steps)
                    _save_best(out, agent, cfg, seed, best)
            for row in rows:
                row["best_val_reward"] = best["reward"] if best["env_steps"] >= 0 else ""
            metrics.extend(rows)
            episode += n_round
            last = episode >= cfg.episodes or (cfg.total_steps and env_steps >= cfg.total_steps)
            if (episode // n_envs) % cfg.checkpoint_every == 0 or last:
                _save(out, agent, learner, memory, rollout, since, cfg, seed, metrics, episode, env_steps, updates,
                      wall, finished=bool(last), validation=best)
            for row in rows:
                _append_metrics(out / "metrics.csv", row)
                if writer is not None:
                    for key in ("reward", "steps", "mean_action_variance", "mean_f_d", "epsilon", "actor_loss",
                                "critic_loss", "kl"):
                        writer.add_scalar(f"episode/{key}", row[key], row["episode"])
            bar.update(sum(r["steps"] for r in rows) if cfg.total_steps else n_round)
            bar.set_postfix(episode=episode, reward=f"{rows[-1]['reward']:.1f}", eps=f"{eps:.3f}", refresh=False)
    finally:
        bar.close()
        for env in envs + val_envs:
            env.close()
        if writer is not None:
            writer.close()
    return TrainResult(agent.parameters_frozen() if finished else agent, metrics, out, finished, cfg)


VALIDATION_SEED_OFFSET = 1_000_003  # validation start poses: never a training episode's (seed, k)


def validate(agent, cfg: TrainConfig, seed: int, envs=None) -> float:
    """Mean Eq. 10 reward of ``cfg.eval_episodes`` greedy episodes of at most ``cfg.eval_max_steps``
    steps, from start poses drawn from ``seed`` alone (the same at every validation of a run).

    The episodes run in lockstep, one batched policy forward per step for all that are still
    driving (``envs``: one env per episode, or None to make them); greedy = ``argmax μ_a``, as
    :meth:`Agent.act`.
    """
    own = envs is None
    envs = envs or [make_env(cfg.replace(max_steps=cfg.eval_max_steps)) for _ in range(cfg.eval_episodes)]
    total = 0.0
    try:
        obs = {}
        for j, env in enumerate(envs):
            env_seed, _ = episode_streams(seed + VALIDATION_SEED_OFFSET, j)
            obs[j] = env.reset(seed=env_seed)[0]
        for _ in range(cfg.eval_max_steps):
            if not obs:
                break
            live = sorted(obs)
            with torch.no_grad():
                actions = agent.greedy_actions(agent.obs_tensor(np.stack([obs[j] for j in live]))).tolist()
            for j, a in zip(live, actions):
                o, reward, terminated, truncated, _ = envs[j].step(int(a))
                total += reward
                if terminated or truncated:
                    del obs[j]
                else:
                    obs[j] = o
    finally:
        if own:
            for env in envs:
                env.close()
    return total / len(envs)


def _new_episode_stats() -> dict:
    return {"reward": 0.0, "max_r": -math.inf, "forward": 0, "var": 0.0, "f_d": 0.0, "steps": 0,
            "collision": False, "truncated": False, "epsilon": 0.0, "stats": []}


def _record(ep: dict, step, reward: float, info: dict) -> None:
    ep["reward"] += reward
    ep["max_r"] = max(ep["max_r"], reward)
    ep["forward"] += step.action == 0
    ep["var"] += step.variance
    ep["f_d"] += info["f_d"]
    ep["steps"] += 1


def _rollout_to_state(rollout: list[list[tuple]], since: int):
    """Pending on-policy transitions (per env) → a dict of tensors for the checkpoint (or None)."""
    flat = [tr for seg in rollout for tr in seg]
    if not flat:
        return None
    state = {k: torch.from_numpy(v) for k, v in rollout_arrays(flat).items()}
    state["slot"] = torch.tensor([i for i, seg in enumerate(rollout) for _ in seg], dtype=torch.int64)
    state["since"] = torch.tensor(since, dtype=torch.int64)
    return state


def _rollout_from_state(state, n_envs: int) -> tuple[list[list[tuple]], int]:
    """The checkpoint's pending rollout → (per-env lists of transitions, time steps since the update)."""
    rollout: list[list[tuple]] = [[] for _ in range(n_envs)]
    if not state:
        return rollout, 0
    cols = [state[name].numpy() for name in ROLLOUT_FIELDS]
    for j, slot in enumerate(state["slot"].tolist()):
        obs, action, target, reward, next_obs, terminated, from_policy, end = (c[j] for c in cols)
        rollout[slot].append((obs, int(action), target, float(reward), next_obs, bool(terminated),
                              bool(from_policy), bool(end)))
    return rollout, int(state["since"])


def _episode_row(episode, env_steps, ep, updates, agent, wall_s) -> dict:
    n = max(ep["steps"], 1)
    stats = ep["stats"]
    return {
        "episode": episode, "env_steps": env_steps, "steps": ep["steps"], "reward": float(ep["reward"]),
        "max_step_reward": float(ep["max_r"]), "collisions": int(ep["collision"]), "truncated": int(ep["truncated"]),
        "forward_fraction": ep["forward"] / n, "mean_action_variance": ep["var"] / n, "mean_f_d": ep["f_d"] / n,
        "epsilon": float(ep["epsilon"]), "updates": updates,
        "actor_loss": float(np.mean([s["actor_loss"] for s in stats])) if stats else float("nan"),
        "critic_loss": float(np.mean([s["critic_loss"] for s in stats])) if stats else float("nan"),
        "kl": float(agent.kl().detach()) if getattr(agent, "variational", agent.name == "trust-nav") else 0.0,
        "val_reward": "", "best_val_reward": "",
        "wall_s": round(float(wall_s), 3),
    }


def _save_best(out, agent, cfg, seed, best):
    """The best validated snapshot: networks and config only (``load_agent`` reads it like a checkpoint)."""
    atomic_save({"format": FORMAT, "version": VERSION, "agent": agent.name, "config": cfg.to_dict(), "seed": seed,
                 "actor": agent.actor.state_dict(), "critic": agent.critic.state_dict(),
                 "validation": {"reward": float(best["reward"]), "env_steps": int(best["env_steps"])}},
                out / "best.pt")


def _save(out, agent, learner, memory, rollout, since, cfg, seed, metrics, episodes_done, env_steps, updates, wall_s,
          finished, validation):
    replay = None
    if memory is not None:
        atomic_savez(memory.state(), out / "replay.npz")
        replay = {"file": "replay.npz", "added": memory.added}
    ckpt = {"format": FORMAT, "version": VERSION, "agent": agent.name, "config": cfg.to_dict(), "seed": seed,
            "actor": agent.actor.state_dict(), "critic": agent.critic.state_dict(), **learner.state_dict(),
            "episodes_done": episodes_done, "env_steps": env_steps, "updates": updates, "wall_s": float(wall_s),
            "finished": finished, "metrics": metrics, "replay": replay,
            "rollout": _rollout_to_state(rollout, since), "validation": dict(validation)}
    atomic_save(ckpt, out / "checkpoint.pt")


def _load_replay(out: pathlib.Path, ckpt: dict) -> ReplayMemory:
    info = ckpt.get("replay")
    path = out / (info or {}).get("file", "replay.npz")
    if not info or not path.is_file():
        raise CheckpointError(f"the checkpoint in {out} needs its replay memory {path.name}, which is missing")
    try:
        with np.load(path, allow_pickle=False) as data:
            memory = ReplayMemory.from_state(data)
    except (OSError, ValueError, KeyError) as err:
        raise CheckpointError(f"{path} is not a readable replay memory: {err}") from None
    if memory.added != info["added"]:
        raise CheckpointError(f"{path} holds {memory.added} transitions, the checkpoint expects {info['added']}")
    return memory


def _progress_bar(cfg: TrainConfig, seed: int, episodes_done: int, env_steps: int, enabled: bool):
    from tqdm import tqdm  # the text bar: tqdm.auto warns on stderr in kernels without ipywidgets

    by_steps = bool(cfg.total_steps)
    return tqdm(total=cfg.total_steps if by_steps else cfg.episodes, initial=env_steps if by_steps else episodes_done,
                unit="step" if by_steps else "episode", desc=f"{cfg.agent} {cfg.preset} seed {seed}",
                disable=not enabled, dynamic_ncols=True, leave=False)


# ---------------------------------------------------------------------------------- for the book
def default_runs_dir(preset: str) -> pathlib.Path:
    """Where the book keeps its trained agents: ``<checkout>/_build/trustnav_runs/<preset>``
    (``$TRUSTNAV_RUNS/<preset>`` if that variable is set). Chapters 7 and 9 share it."""
    root = os.environ.get("TRUSTNAV_RUNS")
    base = pathlib.Path(root) if root else pathlib.Path(__file__).resolve().parents[2] / "_build" / "trustnav_runs"
    return base / preset


def run_dir(agent: str, preset: str, seed: int) -> pathlib.Path:
    """``default_runs_dir(preset) / f"{agent}-seed{seed}"`` — the run directory of one trained agent."""
    return default_runs_dir(preset) / f"{agent}-seed{seed}"


def ensure_trained(agent: str, preset: str | TrainConfig, seed: int, out_dir, *, overrides: dict | None = None,
                   progress: bool = False, on_mismatch: str = "error"):
    """The agent trained with (agent, preset, seed) in ``out_dir``: loaded if finished, resumed if
    interrupted, trained otherwise. Never downloads anything.

    ``on_mismatch``: what to do when ``out_dir`` holds a run with another config — ``"error"``
    (default) or ``"retrain"`` (delete that run's files and train afresh; the book's build cache).
    Returns the frozen agent.
    """
    if on_mismatch not in ("error", "retrain"):
        raise ValueError(f"on_mismatch must be 'error' or 'retrain', got {on_mismatch!r}")
    out = pathlib.Path(out_dir)
    cfg = resolve_config(agent, preset, overrides)
    ckpt_path = out / "checkpoint.pt"
    if ckpt_path.exists():
        try:
            ckpt = load_checkpoint(ckpt_path)
            same = ckpt["agent"] == agent and ckpt.get("seed") == seed and not _config_diff(ckpt["config"], cfg.to_dict())
        except CheckpointError:
            if on_mismatch == "error":
                raise
            same, ckpt = False, None
        if not same:
            if on_mismatch == "error":
                raise CheckpointError(f"{out} holds another run than ({agent}, {cfg.preset}, seed {seed}); "
                                      "delete it or pass on_mismatch='retrain'")
            for name in ("checkpoint.pt", "metrics.csv", "config.json", "replay.npz", "best.pt"):
                (out / name).unlink(missing_ok=True)
        elif ckpt.get("finished"):
            return load_agent(out)
    train(agent, cfg, seed, out, resume=True, progress=progress)
    return load_agent(out)
