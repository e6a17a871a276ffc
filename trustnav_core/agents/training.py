"""The training loop of every agent — Algorithm 1 on the lockstep runtime, top to bottom (book chapter 7).

``train(agent, preset, seed, out_dir)`` runs episodes in ``num_envs`` env slots stepped in lockstep
(:mod:`trustnav_core.runtime`; the paper's loop is ``num_envs = 1``):

- **steps 6–8**: one batched policy forward over all slots (moments for Trust-Nav), action
  selection per slot (:mod:`~trustnav_core.agents.exploration`: step 7 and ε-greedy, randomness from
  each episode's own generator), one env step per slot; an episode that ends is replaced at once by
  the next training episode;
- **steps 9–13**: the update (:class:`~trustnav_core.agents.learner.Learner`). On-policy (teaching):
  every ``rollout_steps`` lockstep steps, on the :class:`~trustnav_core.agents.buffers.RolloutBuffer`
  of all slots, used once. With the replay memory of Table 1 (paper): after every step, on
  ``batch_size`` transitions drawn from it.
- **validation** (``eval_every`` env steps): greedy episodes from the validation start poses; the
  snapshot best by ``select_on`` (mean reward, or the share of episodes that drive) is kept as
  ``best.pt`` (early stopping) — :func:`validate`. With ``tiebreak_episodes``, the snapshots tied at
  the top of ``select_on="driving"`` (kept as ``tied/<env_steps>.pt``) drive that many more
  validation episodes at the end, and ``best.pt`` becomes the one that drives most of all
  (``tiebreak.csv``; chapter 7b, "A larger validation sample").

Run files: :mod:`~trustnav_core.agents.runfiles`.

**Determinism and resume.** torch runs single-threaded inside :func:`train`; the networks are
initialised after ``torch.manual_seed(seed)``; training episode k has its env seed and its generator
from (seed, "train", k) (:mod:`trustnav_core.runtime.seeding`). The checkpoint, written after an
update (on-policy) or after an episode (replay), holds the networks, optimisers, counters, metrics,
replay memory, torch's generator, and for every episode still running its seeds, generator state,
statistics and actions so far: a resumed run replays those actions to rebuild the envs and then
goes on number for number as the uninterrupted one.
"""

from __future__ import annotations

import itertools
import json
import math
import pathlib
import shutil
import time

import numpy as np
import torch

from trustnav_core import reproducible
from trustnav_core.agents.buffers import ReplayMemory, RolloutBuffer
from trustnav_core.agents.checkpoint import (CheckpointError, _atomic_write, agent_from_checkpoint, load_agent,
                                             load_checkpoint, make_agent)
from trustnav_core.agents.exploration import EpsilonSchedule
from trustnav_core.agents.learner import Batch, Learner
from trustnav_core.agents.networks import OBS_DIM
from trustnav_core.agents.presets import TrainConfig, require_int
from trustnav_core.agents.runfiles import (METRIC_COLUMNS, VALIDATION_COLUMNS, append_csv, config_diff, is_extension,
                                           load_replay, open_run_folder, record_run, require_tensorboard, resolve_config,
                                           save_best, save_checkpoint, tensorboard_writer, write_csv)
from trustnav_core.records import folder_lock, read_record, require_writable
from trustnav_core.registry import AGENT_NAMES
from trustnav_core.runtime import Decision, EpisodeRunner, LockstepEnvs, episode_specs, greedy_decider, run_episodes
from trustnav_core.runtime.episodes import drives
from trustnav_core.runtime.seeding import EpisodeSpec, episode_seed
from trustnav_core.runtime.vector import make_env

__all__ = ["TrainResult", "train", "validate", "training_env"]

TIED = "tied"  # the run's folder of snapshots tied at the top of select_on="driving" (tiebreak_episodes > 0)
# the columns of metrics.csv that are the runtime's episode statistics, as it reports them
EPISODE_METRICS = ("steps", "reward", "max_step_reward", "collisions", "truncated", "forward_fraction",
                   "mean_action_variance", "mean_f_d")
TIEBREAK_COLUMNS = ("env_steps", "val_driving", "val_reward", "tiebreak_driving", "tiebreak_reward",
                    "driven", "reward", "kept")


class TrainResult:
    """What :func:`train` returns: the agent, the metrics rows, the run directory, whether it finished."""

    def __init__(self, agent, metrics: list[dict], out_dir: pathlib.Path, finished: bool, config: TrainConfig,
                 validations: list[dict]):
        self.agent, self.metrics, self.out_dir, self.finished = agent, metrics, out_dir, finished
        self.config, self.validations = config, validations


def training_env(config: TrainConfig, max_steps: int | None = None):
    """An env with the run's settings (ζ, f_D covariance, bonus, episode length)."""
    return make_env(config.env_id, zeta=config.zeta, fd_cov=config.fd_cov, bonus=config.bonus,
                    max_episode_steps=max_steps or config.max_steps)


def train(agent: str = "trust-nav", preset: "str | TrainConfig" = "teaching", seed: int = 0, out_dir="runs/train", *,
          resume: bool = False, tensorboard: bool = False, progress: bool = True, overrides: dict | None = None,
          stop_after: int | None = None, threads: int = 1) -> TrainResult:
    """Train ``agent`` with ``preset`` (a name or a :class:`TrainConfig`) and ``seed`` into ``out_dir``.

    ``resume=True`` continues from ``out_dir/checkpoint.pt`` (the same agent, config and seed are
    required). ``stop_after=k`` returns right after the k-th checkpoint of the run (counting those
    before a resume), as if it had been killed there (tests). ``threads``: torch intra-op threads
    while the run trains (default 1: a seed reproduces bit for bit on one CPU, and runs sharing the
    cores do not oversubscribe them; the critic's update already has its own Python thread, see
    :class:`~trustnav_core.agents.learner.Learner`). More threads may change the floats, and on the
    §4.1 network's µs-sized ops they measured slower (``python -m trustnav_core.bench train``,
    contender ``paper 2 threads``). Returns a :class:`TrainResult`.
    """
    if agent not in AGENT_NAMES:
        raise ValueError(f"unknown agent {agent!r}; choose one of {AGENT_NAMES}")
    require_int(seed, "seed")
    require_int(threads, "threads", low=1)
    cfg = resolve_config(agent, preset, overrides)
    reproducible.warn_if_off("this training run")
    if tensorboard:
        require_tensorboard()
    out = pathlib.Path(out_dir)
    if out.exists() and not out.is_dir():
        raise NotADirectoryError(f"--out {out} exists and is not a directory")
    require_writable(out, "--out")
    with folder_lock(out):  # one writer per run folder: a second trainer fails here at once
        resume_from = open_run_folder(out, cfg, seed, resume)
        before = torch.get_num_threads()
        torch.set_num_threads(threads)  # default 1: determinism (and no oversubscription of two cores)
        try:
            return _Run(cfg, seed, out, tensorboard, progress).go(resume_from, stop_after)
        finally:
            torch.set_num_threads(before)


class _Run:
    """One training run's state and its loop; :meth:`go` is Algorithm 1."""

    def __init__(self, cfg: TrainConfig, seed: int, out: pathlib.Path, tensorboard: bool, progress: bool):
        self.cfg, self.seed, self.out, self.progress, self.tensorboard = cfg, seed, out, progress, tensorboard
        torch.manual_seed(seed)
        self.agent = make_agent(cfg.agent, cfg)
        self.learner = Learner(self.agent, cfg)
        self.memory = ReplayMemory(cfg.replay_capacity, OBS_DIM) if cfg.uses_replay else None
        self.rollout = RolloutBuffer(cfg.num_envs)
        self.schedule = EpsilonSchedule(cfg.epsilon_start, cfg.epsilon_decay, cfg.epsilon_min, cfg.epsilon_schedule)
        self.metrics: list[dict] = []
        self.validations: list[dict] = []
        self.env_steps = self.updates = self.started = self.checkpoints = 0
        self.best = {"reward": -math.inf, "env_steps": -1, "next": cfg.eval_every}
        self.losses: dict[int, list] = {}  # running episode k -> [Σ actor loss, Σ critic loss, n] over its updates
        self.wall_before = 0.0
        self.epsilon = cfg.epsilon_start
        self.extending = False  # resuming a run under a larger step budget (runfiles.is_extension)

    # ------------------------------------------------------------------ Algorithm 1
    def go(self, resume_from, stop_after: int | None) -> TrainResult:
        cfg, out = self.cfg, self.out
        ckpt = self._resume(resume_from) if resume_from is not None else None
        if ckpt is None or self.extending or read_record(out) is None:  # (a folder from before run records: adopted)
            record_run(out, cfg, self.seed)
        if ckpt is None or self.extending:  # an extended run is the run of the larger budget: its config says so
            (out / "config.json").write_text(json.dumps({"seed": self.seed, **cfg.to_dict()}, indent=2, sort_keys=True) + "\n")
        if ckpt is None:
            write_csv(out / "metrics.csv", METRIC_COLUMNS, [])
            write_csv(out / "validation.csv", VALIDATION_COLUMNS, [])
        elif ckpt.get("finished") and not self.extending:
            return TrainResult(self.agent.parameters_frozen(), self.metrics, out, True, cfg, self.validations)
        envs = LockstepEnvs(lambda: training_env(cfg), cfg.num_envs)
        runner = EpisodeRunner(envs, self._episode_queue(), columns=("mean_action_variance",))
        val_envs = LockstepEnvs(lambda: training_env(cfg, cfg.eval_max_steps), cfg.eval_episodes) if cfg.eval_every else None
        writer = tensorboard_writer(out) if self.tensorboard else None
        bar = self._progress_bar()
        self.t_start = time.perf_counter()
        finished = False
        try:
            if ckpt is not None:
                runner.restore(ckpt["runner"])
                self.started = int(ckpt["started"])
            runner.fill()
            while not finished:
                steps_before = self.env_steps
                ended = runner.step(self._decide, self._on_step, self._on_episode)  # lines 5–8 (+ replay updates)
                due = False
                if self.memory is None and runner.lockstep_steps % cfg.rollout_steps == 0:  # lines 9–13, on-policy
                    self._update(self.rollout.arrays(), consecutive=True, rng=self._update_rng())
                    self.rollout.clear()
                    due = self.updates % cfg.checkpoint_every == 0
                elif self.memory is not None and ended:
                    due = len(self.metrics) % cfg.checkpoint_every == 0
                finished = self._done(runner)
                if (due or finished) and cfg.eval_every and self.env_steps >= self.best["next"]:
                    self._validate(val_envs)
                if finished and cfg.eval_every and cfg.tiebreak_episodes:
                    self._break_tie()
                if due or finished:
                    self._checkpoint(runner, finished)
                    if stop_after is not None and self.checkpoints >= stop_after and not finished:
                        break
                for row in ended:
                    if writer is not None:
                        for key in ("reward", "steps", "mean_action_variance", "mean_f_d", "actor_loss", "kl"):
                            writer.add_scalar(f"episode/{key}", row[key], row["episode"])
                bar.update(self.env_steps - steps_before)
                if ended:
                    bar.set_postfix(episodes=len(self.metrics), reward=f"{ended[-1]['reward']:.1f}",
                                    eps=f"{self.epsilon:.3f}", refresh=False)
        finally:
            bar.close()
            envs.close()
            if val_envs is not None:
                val_envs.close()
            if writer is not None:
                writer.close()
        agent = self.agent.parameters_frozen() if finished else self.agent
        return TrainResult(agent, self.metrics, out, finished, cfg, self.validations)

    def _episode_queue(self):
        """Training episodes in start order, from the next one not yet started (finite: K episodes)."""
        for k in itertools.count(self.started):
            if k >= self.cfg.episodes:
                return
            self.started = k + 1
            yield EpisodeSpec(k, "train", *episode_seed(self.seed, "train", k))

    def _done(self, runner: EpisodeRunner) -> bool:
        cfg = self.cfg
        if cfg.total_steps and self.env_steps >= cfg.total_steps:
            return self.memory is not None or runner.lockstep_steps % cfg.rollout_steps == 0  # after an update
        return not runner.running

    def _decide(self, obs: np.ndarray, specs: list[EpisodeSpec]) -> Decision:
        """Lines 6–7 for every live slot: one batched forward, step 7 + ε-greedy per slot."""
        self.epsilon = self.schedule.value(self.env_steps, len(self.metrics))
        steps = self.agent.explore_batch(obs, self.epsilon, [s.rng for s in specs])
        return Decision(np.array([s.action for s in steps]), {"mean_action_variance": [s.variance for s in steps]},
                        steps)

    def _on_step(self, step) -> None:
        """After line 8: count the steps, store the transitions (and, with replay, update every step)."""
        explore = step.decision.extra
        self.env_steps += len(step.slots)
        for spec in step.specs:
            self.losses.setdefault(spec.k, [0.0, 0.0, 0])
        ends = step.terminated | step.truncated
        targets = np.stack([s.target for s in explore])
        from_policy = np.array([s.from_policy for s in explore], dtype=np.float32)
        if self.memory is None:
            self.rollout.add(step.slots, step.obs, step.decision.actions, targets, step.reward, step.next_obs,
                             step.terminated, from_policy, ends)
            return
        for j, spec in enumerate(step.specs):  # Table 1: every step, a batch from the replay memory (off-policy)
            self.memory.add(step.obs[j], int(step.decision.actions[j]), targets[j], float(step.reward[j]),
                            step.next_obs[j], bool(step.terminated[j]), bool(from_policy[j]))
            if len(self.memory) >= max(self.cfg.learning_starts, 1):
                self._update(self.memory.sample(self.cfg.batch_size, spec.rng), consecutive=False)

    def _update_rng(self) -> np.random.Generator:
        # minibatch order of an on-policy update: its own stream, so it never shifts an episode's draws
        return np.random.default_rng(np.random.SeedSequence([self.seed, 7, self.updates]))

    def _update(self, arrays: dict, consecutive: bool, rng=None) -> None:
        self.learner.set_progress(self.env_steps)
        stats = self.learner.update(Batch.from_arrays(arrays, consecutive=consecutive), rng)
        self.updates += 1
        for acc in self.losses.values():
            acc[0] += stats["actor_loss"]
            acc[1] += stats["critic_loss"]
            acc[2] += 1

    def _on_episode(self, row: dict, spec: EpisodeSpec) -> None:
        acc = self.losses.pop(spec.k, [0.0, 0.0, 0])
        wall = self.wall_before + time.perf_counter() - self.t_start
        metric = {"episode": spec.k, "env_steps": self.env_steps, **{k: row[k] for k in EPISODE_METRICS},
                  "epsilon": self.epsilon, "updates": self.updates,
                  "actor_loss": acc[0] / acc[2] if acc[2] else float("nan"),
                  "critic_loss": acc[1] / acc[2] if acc[2] else float("nan"),
                  "kl": float(self.agent.kl().detach()) if self.agent.variational else 0.0,
                  "wall_s": round(float(wall), 3)}
        self.metrics.append(metric)
        append_csv(self.out / "metrics.csv", METRIC_COLUMNS, metric)  # atomic: one write, fsynced

    # ------------------------------------------------------------------ validation (early stopping)
    def _validate(self, val_envs: LockstepEnvs) -> None:
        rows = validate(self.agent, self.cfg, self.seed, val_envs, results=True)
        score = float(np.mean([r["reward"] for r in rows]))
        driving = float(np.mean([drives(r) for r in rows]))
        while self.best["next"] <= self.env_steps:
            self.best["next"] += self.cfg.eval_every
        if keeps_snapshot(self.cfg.select_on, self.best, driving, score):
            self.best.update(reward=score, driving=driving, env_steps=self.env_steps)
            save_best(self.out, self.agent, self.cfg, self.seed, self.best)
        if self.cfg.tiebreak_episodes:
            self._note_tie(driving, score)
        row = {"env_steps": self.env_steps, "updates": self.updates, "val_reward": score,
               "val_collision_free": float(np.mean([1 - r["collisions"] for r in rows])),
               "val_driving": driving, "best_val_reward": self.best["reward"]}
        self.validations.append(row)
        append_csv(self.out / "validation.csv", VALIDATION_COLUMNS, row)

    def _note_tie(self, driving: float, reward: float) -> None:
        """Keep this snapshot in ``tied/`` if it drove as many validation episodes as the best so far
        (emptied when one drives more): the candidates of :meth:`_break_tie`."""
        tied = self.best.setdefault("tied", [])
        if tied and driving < tied[0]["driving"]:
            return
        if tied and driving > tied[0]["driving"]:
            shutil.rmtree(self.out / TIED, ignore_errors=True)
            tied.clear()
        (self.out / TIED).mkdir(exist_ok=True)
        entry = {"env_steps": self.env_steps, "driving": driving, "reward": reward}
        tied.append(entry)
        save_best(self.out, self.agent, self.cfg, self.seed, entry, name=f"{TIED}/{self.env_steps}.pt")

    def _break_tie(self) -> None:
        """End of training, ``tiebreak_episodes`` = m > 0: every snapshot tied at the top drives
        validation episodes n … n + m − 1 of the run's ``"validation"`` stream (n = ``eval_episodes``,
        one lockstep batch of m), and ``best.pt`` becomes the one that drives most of all n + m, then
        has the highest mean reward over them, then the later. ``tiebreak.csv`` has a row per snapshot.
        The running rule (``self.best``) is left as it was, so that a run extended to a larger budget
        goes on as the run of that budget would; torch's generator is left as it was too (loading a
        snapshot builds networks)."""
        cfg, tied = self.cfg, self.best.get("tied", [])
        if len(tied) < 2:
            return  # one snapshot at the top: best.pt is it already
        n, m = cfg.eval_episodes, cfg.tiebreak_episodes
        missing = [e["env_steps"] for e in tied if not (self.out / TIED / f"{e['env_steps']}.pt").is_file()]
        if missing:
            raise CheckpointError(f"{self.out / TIED} lacks the tied snapshots of env steps {missing} "
                                  "(a run copied without its tied/ folder cannot break its tie): retrain it")
        envs = LockstepEnvs(lambda: training_env(cfg, cfg.eval_max_steps), m)
        rows = []
        try:
            with torch.random.fork_rng(devices=[]):
                for e in tied:
                    agent = load_agent(self.out / TIED / f"{e['env_steps']}.pt")
                    extra = validate(agent, cfg, self.seed, envs, results=True, episodes=range(n, n + m))
                    driven_extra = sum(drives(r) for r in extra)
                    reward_extra = sum(r["reward"] for r in extra)
                    rows.append({"env_steps": e["env_steps"], "val_driving": e["driving"], "val_reward": e["reward"],
                                 "tiebreak_driving": driven_extra / m, "tiebreak_reward": reward_extra / m,
                                 "driven": round(e["driving"] * n) + driven_extra,
                                 "reward": (e["reward"] * n + reward_extra) / (n + m), "kept": 0})
        finally:
            envs.close()
        kept = max(range(len(rows)), key=lambda i: (rows[i]["driven"], rows[i]["reward"], rows[i]["env_steps"]))
        rows[kept]["kept"] = 1
        source = self.out / TIED / f"{rows[kept]['env_steps']}.pt"
        _atomic_write(self.out / "best.pt", lambda f: f.write(source.read_bytes()))
        self.best["tiebreak"] = {"env_steps": rows[kept]["env_steps"], "driven": rows[kept]["driven"],
                                 "episodes": n + m, "reward": rows[kept]["reward"]}
        write_csv(self.out / "tiebreak.csv", TIEBREAK_COLUMNS, rows)

    # ------------------------------------------------------------------ checkpoint and resume
    def _checkpoint(self, runner: EpisodeRunner, finished: bool) -> None:
        self.checkpoints += 1
        wall = self.wall_before + time.perf_counter() - self.t_start
        save_checkpoint(self.out, {
            "agent": self.agent.name, "config": self.cfg.to_dict(), "seed": self.seed,
            "actor": self.agent.actor.state_dict(), "critic": self.agent.critic.state_dict(),
            **self.learner.state_dict(), "env_steps": self.env_steps, "updates": self.updates,
            "episodes_done": len(self.metrics), "started": self.started, "checkpoints": self.checkpoints,
            "wall_s": float(wall), "finished": finished, "metrics": self.metrics, "validations": self.validations,
            "validation": dict(self.best), "losses": {str(k): v for k, v in self.losses.items()},
            "rollout": _tensors(self.rollout.state()), "runner": runner.state(), "torch_rng": torch.get_rng_state()},
            self.memory)

    def _resume(self, path: pathlib.Path) -> dict:
        cfg = self.cfg
        ckpt = load_checkpoint(path)
        if ckpt["agent"] != cfg.agent:
            raise CheckpointError(f"{path} holds a {ckpt['agent']} run, not {cfg.agent}")
        if ckpt.get("seed") != self.seed:
            raise CheckpointError(f"{path} was trained with --seed {ckpt.get('seed')}, not {self.seed}")
        diff = config_diff(ckpt["config"], cfg.to_dict())
        self.extending = bool(diff) and is_extension(ckpt["config"], cfg, int(ckpt["env_steps"]))
        if diff and not self.extending:
            raise CheckpointError(f"{path} was trained with another config ({'; '.join(diff[:6])}); "
                                  "resume with the same --preset/--set or choose another --out")
        if "runner" not in ckpt:
            raise CheckpointError(f"{path} was written by an older training loop (no lockstep state); retrain it")
        self.agent = agent_from_checkpoint(ckpt, str(path))
        self.learner = Learner(self.agent, cfg)
        self.learner.load_state_dict(ckpt)
        self.metrics, self.validations = list(ckpt["metrics"]), list(ckpt["validations"])
        self.env_steps, self.updates = int(ckpt["env_steps"]), int(ckpt["updates"])
        self.checkpoints, self.wall_before = int(ckpt["checkpoints"]), float(ckpt["wall_s"])
        self.best = dict(ckpt["validation"])
        self.losses = {int(k): list(v) for k, v in ckpt["losses"].items()}
        pending = ckpt.get("rollout")
        self.rollout = RolloutBuffer.from_state({k: v.numpy() for k, v in pending.items()} if pending else None,
                                                cfg.num_envs)
        if self.memory is not None:
            self.memory = load_replay(self.out, ckpt)
        torch.set_rng_state(ckpt["torch_rng"])
        # the files a kill may have left ahead of the checkpoint are rebuilt from it
        write_csv(self.out / "metrics.csv", METRIC_COLUMNS, self.metrics)
        write_csv(self.out / "validation.csv", VALIDATION_COLUMNS, self.validations)
        return ckpt

    def _progress_bar(self):
        from tqdm import tqdm  # the text bar: tqdm.auto warns on stderr in kernels without ipywidgets

        cfg = self.cfg
        total = cfg.total_steps or cfg.episodes * cfg.max_steps
        return tqdm(total=total, initial=self.env_steps, unit="step", desc=f"{cfg.agent} {cfg.preset} seed {self.seed}",
                    disable=not self.progress, dynamic_ncols=True, leave=False)


def _tensors(arrays: dict | None) -> dict | None:
    # numpy arrays as tensors: torch.load(weights_only=True) reads tensors, not pickled numpy objects
    return None if arrays is None else {k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in arrays.items()}


def keeps_snapshot(select_on: str, best: dict, driving: float, reward: float) -> bool:
    """Whether a validation with ``driving`` (share of episodes that drive) and mean ``reward`` replaces
    the kept snapshot ``best`` (``{"reward", "driving"}`` of the last kept one): by ``select_on``,
    "reward" alone or "driving" then reward; ``>=``, so a tie goes to the later snapshot."""
    if select_on == "driving":
        return (driving, reward) >= (best.get("driving", -math.inf), best["reward"])
    return reward >= best["reward"]


def validate(agent, cfg: TrainConfig, seed: int, envs: LockstepEnvs | None = None, *, results: bool = False,
             episodes: range | None = None):
    """Mean Eq. 10 reward of ``cfg.eval_episodes`` greedy episodes of at most ``cfg.eval_max_steps``
    steps from the *validation* start poses, the same episodes at every validation of a run
    (stream ``"validation"`` of ``seed``; ``episodes``: other ones of it, the tie-break's). Greedy =
    ``argmax μ_a`` through the point-weight forward where that is exact (:meth:`Agent.greedy_actions`).
    ``results=True`` returns the episode rows.
    """
    episodes = range(cfg.eval_episodes) if episodes is None else episodes
    own = envs is None
    envs = envs or LockstepEnvs(lambda: training_env(cfg, cfg.eval_max_steps), len(episodes))
    try:
        with torch.no_grad():
            rows = run_episodes(envs, greedy_decider(agent, with_variance=False), episode_specs(seed, "validation", episodes))
    finally:
        if own:
            envs.close()
    return rows if results else float(np.mean([r["reward"] for r in rows]))
