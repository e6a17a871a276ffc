"""Per-frame traces of the sweep's episodes: compact files beside ``results.csv``, not for git.

Book chapter 9; the claims study's C5 (``results/canonical/PROTOCOL.md``). A sweep row holds an
episode's means over frames; the warning analysis (:mod:`~trustnav_core.experiments.uncertainty`)
needs every frame's score and where the episode ended. For the conditions of
``SweepConfig.trace_conditions`` the sweep keeps, per (agent, training seed), one file

    ``frames/<agent>-seed<seed>.npz``   (``np.savez_compressed``, no pickles)

with E episodes and N = Σ steps frames:

- ``perturbation [E]`` str, ``level [E]`` float64, ``episode [E]`` int64 — the row's key;
- ``steps [E]`` int64, ``collisions [E]`` int64 (1: the last step ended in a collision),
  ``reward [E]`` float64 — the episode's own outcome, from the run that made the frames;
- ``with_row [E]`` bool — False for an episode re-run for its frames only (its row was already in
  ``results.csv``; a sampled policy then drew other samples, so the row and the frames may be two
  trajectories);
- one float32 ``[N]`` array per name of :data:`~trustnav_core.experiments.evaluate.TRACE_SCORES`,
  episodes in the order above, frame t of an episode at ``offset[e] + t`` (``offsets``).

Resumable like the journals: a work unit writes each traced episode as it ends, atomically, to
``frames/partial/<agent>-seed<seed>/``; the sweep folds those into the run's file after the unit
and, for a killed unit, when it restarts (:func:`fold`). Size: 4 float32 a frame, 16 B raw; measured
on the book's seed-1 agents (1,500-step episodes, clean and σ = 0.1), 14.4 B a frame compressed for
Trust-Nav and 5.8 B for Det-Nav (its tr Σ_a ≡ 0 and tr Σ_z NaN compress away): C5's 8 conditions ×
20 episodes × 1,500 steps = 240k frames are ≈ 3.4 MB and 1.4 MB per (arm, seed).
"""

from __future__ import annotations

import os
import pathlib
import shutil

import numpy as np

__all__ = ["FRAMES", "PARTIAL", "INDEX", "run_name", "write_episode", "fold", "fold_all", "read_frames", "frame_keys",
           "offsets", "drop_runs"]

FRAMES = "frames"  # sub-folder of the sweep folder
PARTIAL = "partial"  # per-episode files of running or killed units, inside FRAMES
INDEX = ("perturbation", "level", "episode", "steps", "collisions", "reward", "with_row")  # per-episode arrays


def run_name(agent: str, seed: int) -> str:
    return f"{agent}-seed{int(seed)}"


def _save(path: pathlib.Path, arrays: dict) -> None:
    """``np.savez_compressed`` through a temporary file and a rename: a kill leaves the old file or the new."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        np.savez_compressed(f, **arrays)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def write_episode(folder, row: dict, frames: dict, with_row: bool = True) -> pathlib.Path:
    """One traced episode to ``folder`` (a run's partial folder): its key and outcome from ``row``
    (keys ``perturbation``, ``level``, ``episode``, ``steps``, ``collisions``, ``reward``) and its
    per-frame ``frames`` ``{name: [steps]}`` (cast to float32)."""
    steps = int(row["steps"])
    bad = [n for n, v in frames.items() if np.shape(v) != (steps,)]
    if bad:
        raise ValueError(f"frames {bad} do not have the episode's {steps} entries")
    name = f"{row['perturbation']}-{float(row['level'])!r}-{int(row['episode'])}.npz"
    path = pathlib.Path(folder) / name
    _save(path, {"perturbation": np.array([row["perturbation"]]), "level": np.array([float(row["level"])]),
                 "episode": np.array([int(row["episode"])]), "steps": np.array([steps]),
                 "collisions": np.array([int(row["collisions"])]), "reward": np.array([float(row["reward"])]),
                 "with_row": np.array([bool(with_row)]),
                 **{n: np.asarray(v, dtype=np.float32) for n, v in frames.items()}})
    return path


def _load(path) -> dict:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def offsets(steps) -> np.ndarray:
    """``[E + 1]`` start of each episode's frames in the concatenated arrays (and the total last)."""
    return np.concatenate([[0], np.cumsum(np.asarray(steps, dtype=np.int64))])


def _episodes(d: dict) -> list[tuple[tuple, dict, dict]]:
    """Split a file's arrays into ``[(key, index values, {score: [steps]}), ...]``."""
    scores = [k for k in d if k not in INDEX]
    off = offsets(d["steps"])
    out = []
    for e in range(len(d["steps"])):
        idx = {k: d[k][e] for k in INDEX}
        key = (str(idx["perturbation"]), float(idx["level"]), int(idx["episode"]))
        out.append((key, idx, {s: d[s][off[e]:off[e + 1]] for s in scores}))
    return out


def fold(out_dir, agent: str, seed: int) -> pathlib.Path | None:
    """Fold the run's partial episode files into ``frames/<run>.npz`` (an episode already there is
    replaced by its newer partial), then delete them. Returns the run's file (None if it has none)."""
    frames = pathlib.Path(out_dir) / FRAMES
    target = frames / f"{run_name(agent, seed)}.npz"
    part = frames / PARTIAL / run_name(agent, seed)
    partials = sorted(part.glob("*.npz")) if part.is_dir() else []
    if not partials:
        return target if target.is_file() else None
    merged = {key: (idx, sc) for key, idx, sc in (_episodes(_load(target)) if target.is_file() else [])}
    for p in partials:
        for key, idx, sc in _episodes(_load(p)):
            merged[key] = (idx, sc)
    keys = sorted(merged, key=lambda k: (k[0] != "none", k))
    names = sorted({s for _, sc in merged.values() for s in sc})
    arrays = {"perturbation": np.array([k[0] for k in keys]), "level": np.array([k[1] for k in keys], dtype=np.float64),
              "episode": np.array([k[2] for k in keys], dtype=np.int64)}
    for col, dtype in (("steps", np.int64), ("collisions", np.int64), ("reward", np.float64), ("with_row", bool)):
        arrays[col] = np.array([merged[k][0][col] for k in keys], dtype=dtype)
    for s in names:
        arrays[s] = np.concatenate([merged[k][1][s] for k in keys]).astype(np.float32)
    _save(target, arrays)
    shutil.rmtree(part)
    return target


def read_frames(out_dir, agent: str, seed: int) -> dict:
    """The arrays of ``frames/<run>.npz`` (see the module docstring), ``{}`` if the run has none.
    Partial files of an unfinished unit are not read: :func:`fold` (the sweep) folds them first."""
    path = pathlib.Path(out_dir) / FRAMES / f"{run_name(agent, seed)}.npz"
    return _load(path) if path.is_file() else {}


def frame_keys(out_dir) -> set[tuple]:
    """``{(agent, seed, perturbation, level, episode)}`` of every episode with frames in ``out_dir``."""
    frames = pathlib.Path(out_dir) / FRAMES
    keys = set()
    for path in sorted(frames.glob("*-seed*.npz")) if frames.is_dir() else []:
        agent, seed = path.stem.rsplit("-seed", 1)
        with np.load(path, allow_pickle=False) as z:
            for p, lv, k in zip(z["perturbation"], z["level"], z["episode"]):
                keys.add((agent, int(seed), str(p), float(lv), int(k)))
    return keys


def drop_runs(out_dir, runs=None) -> None:
    """Delete the frames of ``runs`` (names ``<agent>-seed<seed>``; None: every run): their rows went stale."""
    frames = pathlib.Path(out_dir) / FRAMES
    if not frames.is_dir():
        return
    if runs is None:
        shutil.rmtree(frames)
        return
    for run in runs:
        (frames / f"{run}.npz").unlink(missing_ok=True)
        shutil.rmtree(frames / PARTIAL / run, ignore_errors=True)


def fold_all(out_dir) -> None:
    """:func:`fold` every run that has partial files (a restarted sweep: units killed mid-way)."""
    part = pathlib.Path(out_dir) / FRAMES / PARTIAL
    for d in sorted(part.iterdir()) if part.is_dir() else []:
        if d.is_dir() and "-seed" in d.name:
            agent, seed = d.name.rsplit("-seed", 1)
            fold(out_dir, agent, int(seed))
