"""Checkpoints: atomic, loadable with ``torch.load(path, weights_only=True)``, validated on load.

``checkpoint.pt`` is a dict of tensors, dicts, lists, str, int, float, bool and None only::

    {"format": "trustnav-checkpoint", "version": 1, "agent": "trust-nav" | "det-nav",
     "config": {...TrainConfig...}, "seed": int,
     "actor": state_dict, "critic": state_dict, "actor_optimizer": ..., "critic_optimizer": ...,
     "episodes_done": int, "env_steps": int, "updates": int, "wall_s": float, "finished": bool,
     "metrics": [ {column: value}, ... ]  # one row per finished episode (metrics.csv is rebuilt from it)
     "replay": {"file": "replay.npz", "added": int} | None}

Saving writes a temporary file in the same directory, flushes it to disk and ``os.replace``-s it
over the old one, so a kill at any moment leaves either the old or the new checkpoint, never a
torn one. The replay memory (up to 100,000 transitions, ~290 MB) lives beside it in ``replay.npz``,
saved the same way before the checkpoint that refers to it.

A **policy file** (:func:`save_policy`, ``policy.pt``) is what evaluation reads of a kept snapshot:
the same dict with ``"critic": None`` and nothing of the optimisers, metrics or replay. It is about
half a ``best.pt`` (the critic is as large as Det-Nav's actor) and is how committed studies store
every run's agent. An agent loaded from it has no critic (``agent.critic is None``).
"""

from __future__ import annotations

import os
import pathlib
import tempfile

import numpy as np
import torch

from trustnav_core.agents.presets import AGENTS, TrainConfig
from trustnav_core.registry import agent_class

__all__ = ["FORMAT", "VERSION", "CheckpointError", "atomic_save", "atomic_savez", "checkpoint_file", "load_checkpoint",
           "make_agent", "kept_validation", "load_agent", "agent_from_checkpoint", "save_policy", "POLICY_FILE"]

FORMAT = "trustnav-checkpoint"
VERSION = 1
REQUIRED = ("format", "version", "agent", "config", "actor", "critic")
POLICY_FILE = "policy.pt"  # a kept snapshot without its critic (save_policy)
# what a policy file keeps of a checkpoint (the rest is training state)
POLICY_KEYS = ("format", "version", "agent", "seed", "config", "actor", "env_steps", "validation")


class CheckpointError(ValueError):
    """A file that is not a readable trustnav checkpoint (corrupt, foreign, or incompatible)."""


def _atomic_write(path, write) -> None:
    """``write(f)`` into a temp file beside ``path``, fsync, then ``os.replace`` onto ``path``: a
    reader sees the old file or the new one, never a partial one; the temp file never survives."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    try:  # make the rename durable (directory entry), where the platform allows it
        fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
    except OSError:
        pass


def atomic_save(obj: dict, path) -> None:
    """``torch.save(obj)`` to ``path`` atomically (temp file + fsync + ``os.replace``)."""
    _atomic_write(path, lambda f: torch.save(obj, f))


def atomic_savez(arrays: dict[str, np.ndarray], path) -> None:
    """``np.savez`` (uncompressed) to ``path`` atomically."""
    _atomic_write(path, lambda f: np.savez(f, **arrays))


def load_checkpoint(path) -> dict:
    """Read and validate a checkpoint; raises :class:`CheckpointError` with what is wrong."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path}")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises UnpicklingError, RuntimeError, EOFError … for bad files
        raise CheckpointError(f"{path} is not a readable trustnav checkpoint (corrupt or truncated?): "
                              f"{type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        found = sorted(ckpt)[:8] if isinstance(ckpt, dict) else type(ckpt).__name__
        raise CheckpointError(f"{path} is not a trustnav checkpoint (expected a dict with format={FORMAT!r}; found {found})")
    missing = [k for k in REQUIRED if k not in ckpt]
    if missing:
        raise CheckpointError(f"{path}: checkpoint lacks {missing}")
    if ckpt["version"] != VERSION:
        raise CheckpointError(f"{path}: checkpoint version {ckpt['version']!r}, this code reads version {VERSION}")
    if ckpt["agent"] not in AGENTS:
        raise CheckpointError(f"{path}: unknown agent {ckpt['agent']!r} (expected one of {AGENTS})")
    try:
        TrainConfig.from_dict(ckpt["config"])
    except (TypeError, ValueError) as err:
        raise CheckpointError(f"{path}: its config is not valid for this code: {err}") from None
    return ckpt


def make_agent(agent: str, config: TrainConfig):
    """A fresh agent (``"trust-nav"`` | ``"det-nav"`` | ``"bbb"`` | ``"mc-dropout"``) built from
    ``config`` (draws from torch's RNG)."""
    cls = agent_class(agent)  # ValueError for an unknown name
    if config.agent != agent:
        config = config.replace(agent=agent)
    return cls(config)


def agent_from_checkpoint(ckpt: dict, source: str = "checkpoint"):
    """Build the agent a validated checkpoint dict describes and load its weights."""
    config = TrainConfig.from_dict(ckpt["config"])
    agent = make_agent(ckpt["agent"], config)
    try:
        agent.actor.load_state_dict(ckpt["actor"])
        if ckpt["critic"] is None:  # a policy file (save_policy): evaluation needs no value network
            agent.critic = None
        else:
            agent.critic.load_state_dict(ckpt["critic"])
    except (RuntimeError, KeyError, TypeError) as err:
        raise CheckpointError(f"{source}: weights do not fit the {ckpt['agent']} networks: "
                              f"{str(err).splitlines()[0]}") from None
    return agent


def checkpoint_file(path, which: str = "best") -> pathlib.Path:
    """The file :func:`load_agent` reads for ``path``: a file as given; for a run directory its
    ``best.pt`` (the best validated snapshot) if ``which="best"`` and the run kept one, else its
    ``checkpoint.pt`` (the last state)."""
    if which not in ("best", "last"):
        raise ValueError(f"which must be 'best' or 'last', got {which!r}")
    path = pathlib.Path(path)
    if path.is_dir():
        best = path / "best.pt"
        if which == "best" and not best.is_file() and not (path / "checkpoint.pt").is_file() and (path / POLICY_FILE).is_file():
            return path / POLICY_FILE  # a committed study's run: only its kept policy
        return best if (which == "best" and best.is_file()) else path / "checkpoint.pt"
    return path


def kept_validation(run) -> dict:
    """``{"reward", "driving", "env_steps"}`` of the snapshot run directory ``run`` keeps (``best.pt``: its
    own validation, which training's tie-break may have chosen over the rule's best), or the
    checkpoint's where the run validated nothing."""
    run = pathlib.Path(run)
    return load_checkpoint(run / "best.pt" if (run / "best.pt").is_file() else run / "checkpoint.pt")["validation"]


def _check_belongs(best: pathlib.Path, ckpt: dict) -> None:
    """Refuse a run directory's ``best.pt`` that is not a snapshot of the run the directory holds
    (its ``run.json`` and ``checkpoint.pt``): e.g. one left by an earlier run in the same folder.
    A run extended to a larger budget keeps a best.pt of the smaller one: ``total_steps`` may differ."""
    from trustnav_core.records import read_record

    run = best.parent
    record = read_record(run) or {}
    want = {k: record[k] for k in ("agent", "seed") if k in record}
    last = run / "checkpoint.pt"
    last_ckpt = load_checkpoint(last) if last.is_file() else None
    if last_ckpt is not None:
        want.update(agent=last_ckpt["agent"], seed=last_ckpt.get("seed"))
    diff = [f"{k}: {ckpt.get(k)!r} in best.pt, {v!r} in the run" for k, v in want.items() if ckpt.get(k) != v]
    if last_ckpt is not None:
        a, b = (TrainConfig.from_dict(c["config"]).to_dict() for c in (ckpt, last_ckpt))
        diff += [f"config {k}: {a[k]!r} in best.pt, {b[k]!r} in checkpoint.pt" for k in sorted(a)
                 if k not in ("total_steps", "notes") and a[k] != b.get(k)]
    if diff:
        raise CheckpointError(f"{best} is not a snapshot of the run in {run} ({'; '.join(diff[:4])}): a file left by "
                              "another run? Delete it, or retrain the run into an empty folder")


def load_agent(path, which: str = "best"):
    """The agent saved in ``path``, parameters frozen.

    ``path`` is a file (``checkpoint.pt``, ``best.pt``) or a run directory; for a directory,
    ``which="best"`` (default) loads the best validated snapshot ``best.pt`` when the run kept one
    (``eval_every > 0``) and the last state ``checkpoint.pt`` otherwise; ``which="last"`` always
    loads ``checkpoint.pt``. Returns a :class:`~trustnav_core.agents.TrustNavAgent` or
    :class:`~trustnav_core.agents.DetNavAgent` with ``act``, ``action_distribution``,
    ``action_variance``, ``attack_objective``, ``name``.
    """
    is_run = pathlib.Path(path).is_dir()
    path = checkpoint_file(path, which)
    ckpt = load_checkpoint(path)
    if is_run and path.name == "best.pt":
        _check_belongs(path, ckpt)
    return agent_from_checkpoint(ckpt, str(path)).parameters_frozen()


def save_policy(source, dest) -> pathlib.Path:
    """Write the policy file of ``source`` (a run directory, whose kept snapshot
    :func:`checkpoint_file` picks, or a checkpoint file) to ``dest`` (a file, or a directory that
    gets ``policy.pt``), atomically. The actor's tensors are kept bit for bit, so the agent
    :func:`load_agent` builds from it acts exactly as the snapshot does. Returns the path written."""
    ckpt = load_checkpoint(checkpoint_file(source))
    dest = pathlib.Path(dest)
    if dest.is_dir() or dest.suffix == "":
        dest = dest / POLICY_FILE
    policy = {k: ckpt[k] for k in POLICY_KEYS if k in ckpt}
    policy["critic"] = None
    atomic_save(policy, dest)
    return dest
