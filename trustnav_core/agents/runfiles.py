"""The files of a training run (book chapter 7): what ``out_dir`` holds and how it is written.

- ``run.json`` — what the folder holds: agent, preset, seed, config hash, code hash
  (:mod:`trustnav_core.records`), written when the run starts and checked by every later writer
  (:func:`open_run_folder`); ``.lock`` — held by the one process writing the folder;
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
import pathlib
import shutil
import warnings
import zipfile

import numpy as np

from trustnav_core import reproducible
from trustnav_core.agents.buffers import ReplayMemory
from trustnav_core.agents.checkpoint import (FORMAT, VERSION, CheckpointError, _atomic_write, atomic_save, atomic_savez,
                                             load_checkpoint)
from trustnav_core.agents.presets import TrainConfig, get_preset
from trustnav_core.records import (RecordError, append_rows, code_hash, read_record, read_table, remove_temporaries,
                                   write_record)

__all__ = ["METRIC_COLUMNS", "REPRODUCIBLE_METRICS", "VALIDATION_COLUMNS", "run_differences", "write_csv", "append_csv", "read_metrics", "read_validation",
           "config_diff", "resolve_config", "open_run_folder", "record_run", "RUN_OUTPUTS", "save_best", "save_checkpoint", "load_replay", "tensorboard_writer",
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
    """``rows`` to ``path`` with a header, atomically (temp file + fsync + ``os.replace``)."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n", extrasaction="ignore")
    writer.writeheader()
    writer.writerows(rows)
    _atomic_write(path, lambda f: f.write(buf.getvalue().encode()))


def append_csv(path: pathlib.Path, columns, row: dict) -> None:
    """One row appended atomically (:func:`trustnav_core.records.append_rows`: one write, fsynced, checked)."""
    append_rows(path, columns, [row], header=False)


def _read(out_dir, name: str, required):
    import pandas as pd

    # empty_nan: pandas writes NaN as an empty field (a run's files rewritten with to_csv)
    header, rows = read_table(pathlib.Path(out_dir) / name, required=required, numeric=required, empty_nan=True)
    return pd.DataFrame(rows, columns=header)


def read_metrics(out_dir):
    """``metrics.csv`` of a run as a pandas DataFrame (one row per training episode). Read strictly
    (:func:`~trustnav_core.records.read_table`): a torn or malformed row is a
    :class:`~trustnav_core.records.RecordError` naming the line, never a NaN."""
    return _read(out_dir, "metrics.csv", METRIC_COLUMNS)


def read_validation(out_dir):
    """``validation.csv`` of a run as a pandas DataFrame (one row per validation), read strictly."""
    return _read(out_dir, "validation.csv", ("env_steps", "updates", "val_reward"))


# what a training run writes into its folder (besides .lock): a fresh run needs a folder without them
RUN_OUTPUTS = ("run.json", "config.json", "metrics.csv", "validation.csv", "checkpoint.pt", "best.pt", "replay.npz",
               "tiebreak.csv", "tied")


def record_run(out: pathlib.Path, cfg: TrainConfig, seed: int) -> dict:
    """Write ``out/run.json``: agent, preset, seed, config hash, code hash of the run ``out`` holds,
    and whether it trains in the reproducibility mode (:mod:`trustnav_core.reproducible`)."""
    from trustnav_core.manifest import config_hash

    return write_record(out, agent=cfg.agent, preset=cfg.preset, seed=seed, config_sha256=config_hash(cfg.to_dict()),
                        source_sha256=code_hash(), reproducible=reproducible.status()["on"])


def open_run_folder(out: pathlib.Path, cfg: TrainConfig, seed: int, resume: bool) -> "pathlib.Path | None":
    """Check that training (agent, ``cfg``, ``seed``) may write into ``out`` (the caller holds its
    lock) and return the checkpoint to resume from, or ``None`` to start afresh. Raises
    ``FileExistsError`` (a run is there and ``resume`` is off) or :class:`RecordError` (the folder
    holds another run: its ``run.json`` names another agent, seed, config or code). A folder whose
    checkpoint is gone while its record matches restarts from the beginning, with a warning (the run
    is deterministic: the restart reproduces the episodes it drops). Removes the temporary files
    a kill during an atomic write left behind."""
    from trustnav_core.manifest import config_hash

    ckpt = out / "checkpoint.pt"
    present = [n for n in RUN_OUTPUTS if (out / n).exists()]
    record = read_record(out)
    if not resume:
        if present:
            what = "a run (checkpoint.pt)" if ckpt.exists() else f"files of a run ({', '.join(present)})"
            raise FileExistsError(f"{out} already holds {what}; pass --resume to continue it, "
                                  "or use another --out or delete the folder")
        return None
    # with a checkpoint, agent, seed and config are checked against it (a larger budget may extend it)
    ours = {"source_sha256": code_hash()} if ckpt.exists() else {
        "agent": cfg.agent, "seed": seed, "config_sha256": config_hash(cfg.to_dict()), "source_sha256": code_hash()}
    ours["reproducible"] = reproducible.status()["on"]  # a run resumed in the other mode would mix two kernels' floats
    diff = [f"{k}: {record.get(k)!r} there, {v!r} now" for k, v in ours.items() if record and record.get(k, v) != v]
    if diff:
        hint = (" (the code changed since the run started: a resumed run would mix two codes' episodes; finish it "
                "with the code that started it, or retrain)") if any(d.startswith("source") for d in diff) else ""
        raise RecordError(f"{out / 'run.json'} records another run than this one ({'; '.join(diff)}){hint}; "
                          "use another --out or delete the folder")
    if not ckpt.exists() and present:
        if record is None:
            raise RecordError(f"{out} holds files of a run ({', '.join(present)}) but neither checkpoint.pt nor run.json, "
                              "so nothing says which run they belong to; use another --out or delete the folder")
        episodes = max(len((out / "metrics.csv").read_bytes().splitlines()) - 1, 0) if (out / "metrics.csv").is_file() else 0
        warnings.warn(f"{out} has no checkpoint.pt (killed before the first one, or deleted): the run restarts from "
                      f"its first episode, and the {episodes} episode rows of metrics.csv are rewritten as it goes",
                      stacklevel=3)
        for name in present:
            path = out / name
            shutil.rmtree(path) if path.is_dir() else path.unlink()
    for d in (out, out / "tied"):
        remove_temporaries(d)
    return ckpt if ckpt.exists() else None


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


# hyperparameters that only some agents read -> which (registry fields): a --set of one to an agent
# that never reads it would do nothing, so it is refused rather than recorded as if it mattered
APPLIES_TO = {"dropout": lambda spec: spec.name == "mc-dropout",
              "mc_samples": lambda spec: spec.cost == "sampled",
              "moment_rule": lambda spec: spec.cost == "moments", "trunk_cov": lambda spec: spec.cost == "moments",
              "beta": lambda spec: spec.variational, "prior_var": lambda spec: spec.variational,
              "init_var": lambda spec: spec.variational}


def resolve_config(agent: str, preset: "str | TrainConfig", overrides: dict | None) -> TrainConfig:
    """The config of (agent, preset name or config, ``--set`` overrides). ``ValueError`` for an
    override this agent never reads (:data:`APPLIES_TO`: ``dropout`` on Trust-Nav, ``moment_rule``
    on Det-Nav …)."""
    from trustnav_core.registry import REGISTRY

    spec = REGISTRY.get(agent)
    idle = sorted(k for k in (overrides or {}) if spec is not None and k in APPLIES_TO and not APPLIES_TO[k](spec))
    if idle:
        users = sorted(n for n, sp in REGISTRY.items() if all(APPLIES_TO[k](sp) for k in idle))
        raise ValueError(f"--set {', '.join(idle)}: {agent} does not use {'it' if len(idle) == 1 else 'them'} "
                         f"(only {', '.join(users) or 'no agent'}); drop the option or train another --agent")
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
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as err:  # a truncated .npz: BadZipFile
        raise CheckpointError(f"{path} is not a readable replay memory (truncated by a kill or a copy?): "
                              f"{type(err).__name__}: {err}; retrain the run or restore the file") from None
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
    network weights of ``checkpoint.pt`` and ``best.pt`` where ``reference`` has them (of a policy
    file, ``policy.pt``: its actor against ``run``'s kept snapshot's). Empty: the same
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
    from trustnav_core.agents.checkpoint import POLICY_FILE, checkpoint_file

    def same(x: dict, y: dict, nets) -> bool:  # the networks' tensors, bit for bit
        return all(x[n].keys() == y[n].keys() and all(torch.equal(x[n][k], y[n][k]) for k in y[n]) for n in nets)

    if (reference / POLICY_FILE).is_file():  # a committed study's policy file: the kept snapshot's actor
        if not same(load_checkpoint(checkpoint_file(run)), load_checkpoint(reference / POLICY_FILE), ["actor"]):
            diffs.append(POLICY_FILE)
    for name in ("checkpoint.pt", "best.pt"):
        if not (reference / name).is_file():
            continue
        if not (run / name).is_file() or not same(load_checkpoint(run / name), load_checkpoint(reference / name),
                                                  ["actor", "critic"]):
            diffs.append(name)
    return diffs
