"""The files of a training run (book chapter 7): what ``out_dir`` holds and how it is written.

- ``config.json`` — the :class:`~trustnav_core.agents.presets.TrainConfig`;
- ``metrics.csv`` — one row per finished training episode (:data:`METRIC_COLUMNS`), appended as
  episodes end and rebuilt from the checkpoint on resume;
- ``validation.csv`` — one row per validation (:data:`VALIDATION_COLUMNS`);
- ``checkpoint.pt`` — everything a resumed run needs (networks, optimisers, counters, metrics, the
  episodes running in every env slot, the generators), written atomically;
  ``torch.load(weights_only=True)`` reads it;
- ``best.pt`` — the best validated snapshot (networks and config), what ``load_agent`` returns;
- ``replay.npz`` — the replay memory of Table 1, when the preset has one.
"""

from __future__ import annotations

import csv
import io
import os
import pathlib

import numpy as np

from trustnav_core.agents.buffers import ReplayMemory
from trustnav_core.agents.checkpoint import FORMAT, VERSION, CheckpointError, atomic_save, atomic_savez, load_checkpoint
from trustnav_core.agents.presets import TrainConfig, get_preset

__all__ = ["METRIC_COLUMNS", "REPRODUCIBLE_METRICS", "VALIDATION_COLUMNS", "run_differences", "write_csv", "append_csv", "read_metrics", "read_validation",
           "config_diff", "resolve_config", "save_best", "save_checkpoint", "load_replay", "tensorboard_writer",
           "require_tensorboard"]

METRIC_COLUMNS = (
    "episode",  # 0-based index of the training episode, in the order episodes started
    "env_steps",  # env steps of the whole run when it ended (all slots)
    "steps",  # steps of this episode
    "reward",  # Σ_t r_t (Eq. 10, unscaled)
    "max_step_reward",  # max_t r_t
    "collisions",  # 1 if the episode ended in a collision
    "truncated",  # 1 if it hit the step limit
    "forward_fraction",  # share of forward actions
    "mean_action_variance",  # mean over the episode's states of tr Σ_a [probability²] (0 for Det-Nav)
    "mean_f_d",  # mean f_D (Eq. 1) over the episode's steps
    "epsilon",  # ε when it ended
    "updates",  # updates of the run when it ended
    "actor_loss",  # mean −(Eq. 14 objective + entropy bonus) over the updates made while it ran
    "critic_loss",  # mean critic loss over those updates
    "kl",  # KL[q‖p] when it ended (Eq. 4) [nats]; 0 for point-weight agents
    "wall_s",  # wall-clock seconds since the run started (not reproducible; excluded from comparisons)
)
# every column a re-run of the same seed on the same platform reproduces bit for bit
REPRODUCIBLE_METRICS = tuple(c for c in METRIC_COLUMNS if c != "wall_s")
VALIDATION_COLUMNS = (
    "env_steps",  # env steps when the validation ran
    "updates",
    "val_reward",  # mean greedy reward over the validation episodes (validation start poses)
    "val_collision_free",  # share of them without a collision
    "val_driving",  # share of them that drive (no collision, >= 30 m; runtime.episodes.drives)
    "best_val_reward",  # best so far (the snapshot in best.pt)
)


def write_csv(path: pathlib.Path, columns, rows: list[dict]) -> None:
    """``rows`` to ``path`` with a header, atomically (temp file + ``os.replace``)."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n", extrasaction="ignore")
    writer.writeheader()
    writer.writerows(rows)
    tmp = path.with_suffix(".csv.tmp")
    tmp.write_text(buf.getvalue())
    os.replace(tmp, path)


def append_csv(path: pathlib.Path, columns, row: dict) -> None:
    with open(path, "a", newline="") as f:
        csv.DictWriter(f, fieldnames=columns, lineterminator="\n", extrasaction="ignore").writerow(row)


def _read(out_dir, name: str):
    import pandas as pd

    path = pathlib.Path(out_dir) / name
    if not path.is_file():
        raise FileNotFoundError(f"no {name} in {out_dir}")
    return pd.read_csv(path)


def read_metrics(out_dir):
    """``metrics.csv`` of a run as a pandas DataFrame (one row per training episode)."""
    return _read(out_dir, "metrics.csv")


def read_validation(out_dir):
    """``validation.csv`` of a run as a pandas DataFrame (one row per validation)."""
    return _read(out_dir, "validation.csv")


# how a run validates: fields that two runs which both validate nothing (eval_every = 0) never read
VALIDATION_FIELDS = ("eval_episodes", "eval_max_steps", "select_on", "tiebreak_episodes")


def config_diff(a: dict, b: dict) -> list[str]:
    """``"key: a vs b"`` for every field two configs disagree on (``notes`` ignored, and
    :data:`VALIDATION_FIELDS` where neither run validates). A field a checkpoint predates is at its
    default value, so a field added later does not make every saved run look different."""
    a, b = TrainConfig.from_dict(a).to_dict(), TrainConfig.from_dict(b).to_dict()
    ignored = {"notes", *(VALIDATION_FIELDS if a["eval_every"] == b["eval_every"] == 0 else ())}
    keys = sorted((set(a) | set(b)) - ignored)
    return [f"{k}: {a.get(k)!r} vs {b.get(k)!r}" for k in keys if a.get(k) != b.get(k)]


def is_extension(saved: dict, cfg: TrainConfig, env_steps: int) -> bool:
    """Whether a run saved with config ``saved`` after ``env_steps`` steps can be *continued* under
    ``cfg`` as if ``cfg`` had been its config from the start: the configs differ in ``total_steps``
    alone, the new budget is larger than the steps already taken, and no schedule reads the budget
    (``lr_anneal``, ``entropy_anneal``). Then ``train(..., resume=True)`` goes on from the saved
    state — a finished 40,960-step run extended to 81,920 equals an 81,920-step run."""
    diff = config_diff(saved, cfg.to_dict())
    return (len(diff) == 1 and diff[0].startswith("total_steps:") and cfg.total_steps > env_steps
            and TrainConfig.from_dict(saved).total_steps > 0 and not (cfg.lr_anneal or cfg.entropy_anneal))


def resolve_config(agent: str, preset: "str | TrainConfig", overrides: dict | None) -> TrainConfig:
    """The config of (agent, preset name or config, ``--set`` overrides)."""
    if isinstance(preset, TrainConfig):
        cfg = preset
        if cfg.agent != agent:
            raise ValueError(f"config is for {cfg.agent!r}, not {agent!r}")
    else:
        cfg = get_preset(preset, agent)
    return cfg.replace(**overrides) if overrides else cfg


def save_best(out: pathlib.Path, agent, cfg: TrainConfig, seed: int, best: dict, name: str = "best.pt") -> None:
    """The best validated snapshot ``out/name``: networks and config only (``load_agent`` reads it like a
    checkpoint); also a snapshot tied for it (``name="tied/<env_steps>.pt"``, training's tie-break)."""
    atomic_save({"format": FORMAT, "version": VERSION, "agent": agent.name, "config": cfg.to_dict(), "seed": seed,
                 "actor": agent.actor.state_dict(), "critic": agent.critic.state_dict(),
                 "validation": {"reward": float(best["reward"]), "driving": float(best["driving"]),
                                "env_steps": int(best["env_steps"])}},
                out / name)


def save_checkpoint(out: pathlib.Path, state: dict, memory: ReplayMemory | None) -> None:
    """``checkpoint.pt`` (and ``replay.npz`` first, which it refers to) from a run's ``state`` dict."""
    replay = None
    if memory is not None:
        atomic_savez(memory.state(), out / "replay.npz")
        replay = {"file": "replay.npz", "added": memory.added}
    atomic_save({"format": FORMAT, "version": VERSION, **state, "replay": replay}, out / "checkpoint.pt")


def load_replay(out: pathlib.Path, ckpt: dict) -> ReplayMemory:
    """The replay memory a checkpoint refers to; :class:`CheckpointError` if it is missing or does not match."""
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


def require_tensorboard() -> None:
    import importlib.util

    if importlib.util.find_spec("tensorboard") is None:
        raise RuntimeError("--tensorboard needs the 'tensorboard' package, which is not installed; "
                           "install it with `pip install tensorboard` (it is optional and not in requirements.txt)")


def tensorboard_writer(out_dir: pathlib.Path):
    require_tensorboard()
    from torch.utils.tensorboard import SummaryWriter

    return SummaryWriter(log_dir=str(out_dir / "tensorboard"))


def run_differences(run, reference) -> list[str]:
    """The files in which training run ``run`` differs from run ``reference`` (both run directories):
    ``metrics.csv`` (:data:`REPRODUCIBLE_METRICS`), ``validation.csv`` (the columns ``reference``
    has: a column added later is not a difference, as a config field added later is not), and the
    network weights of ``checkpoint.pt`` and ``best.pt`` where ``reference`` has them. Empty: the same
    run, bit for bit."""
    import torch

    run, reference = pathlib.Path(run), pathlib.Path(reference)
    diffs = []
    a, b = read_metrics(run), read_metrics(reference)
    if a.shape != b.shape or not (a[list(REPRODUCIBLE_METRICS)].fillna(-1) == b[list(REPRODUCIBLE_METRICS)].fillna(-1)).all().all():
        diffs.append("metrics.csv")
    va, vb = read_validation(run), read_validation(reference)
    if not set(vb.columns) <= set(va.columns) or not va[list(vb.columns)].equals(vb):  # equals: shape and values
        diffs.append("validation.csv")
    for name in ("checkpoint.pt", "best.pt"):
        if not (reference / name).is_file():
            continue
        if not (run / name).is_file():
            diffs.append(name)
            continue
        x, y = load_checkpoint(run / name), load_checkpoint(reference / name)
        if not all(x[net].keys() == y[net].keys() and all(torch.equal(x[net][k], y[net][k]) for k in y[net])
                   for net in ("actor", "critic")):
            diffs.append(name)
    return diffs
