"""The robustness sweep (§4.2, §4.3): both agents × every Table 2 level × N episodes, resumable.

Book chapter 9. :func:`run_sweep` evaluates every (agent, training seed, perturbation, level) of a
:class:`SweepConfig` on the same evaluation episodes — episode k starts from the same pose under
every condition (seed :data:`EVAL_SEED`), so conditions can be compared pair-wise (the Wilcoxon
test of Fig. 6) — and writes **one tidy file**, ``results.csv``, one row per episode
(:data:`RESULT_COLUMNS`). Work units — up to ``chunk`` (perturbation, level, episode) runs of one
agent and training seed, run in one lockstep by
:func:`~trustnav_core.experiments.evaluate.evaluate_lockstep` so that the network forwards stay
batched while episodes end — run on an :mod:`~trustnav_core.experiments.engine` (local processes
by default) with a tqdm progress bar.

**Resumable.** Each finished episode's row goes at once to its unit's journal (``journal/``), and
a finished unit's rows are appended to ``results.csv`` in one write and flushed to disk; a
restarted sweep folds the journals in, keeps every complete row, drops a torn last line, and runs
only the (agent, training seed, perturbation, level, episode) rows that are missing. Raising ``episodes``
or adding levels or seeds later only adds rows. ``sweep.json`` records what the rows depend on
(evaluation seed, episode length, perturbed part, Gaussian clipping, env, and the SHA-256 of every
checkpoint): a sweep over a retrained agent or with other settings is refused (``on_mismatch="error"``)
or its stale rows are discarded (``"restart"``).

**Traces.** For the conditions of ``trace_conditions`` (none by default) the sweep also keeps every
frame's readings (tr Σ_a, tr Σ_z, H(μ_a), the top-two gap) in ``frames/`` (:mod:`.frames`; not for
git), resumable like the journals. An episode whose row exists but whose frames do not (traces
asked for later, or a fresh checkout of a committed ``results.csv``) is re-run for its frames only;
its row is left as it is.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import os
import pathlib
import time
from dataclasses import asdict, dataclass, field

__all__ = ["GAUSSIAN_LEVELS", "FGSM_LEVELS", "EVAL_SEED", "AGENTS", "BASELINES", "KNOWN_AGENTS", "RESULT_COLUMNS", "KEY_COLUMNS", "SweepConfig",
           "SWEEP_PRESETS", "get_sweep_preset", "SweepMismatchError", "run_sweep", "run_unit", "read_results",
           "checkpoint_paths", "plan_units", "file_sha256"]

GAUSSIAN_LEVELS = (1e-4, 1e-3, 0.1, 0.2, 0.3, 0.4, 0.5)  # Table 2: random noise std [normalised units]
FGSM_LEVELS = (1e-4, 1e-3, 0.01, 0.05, 0.1)  # Table 2: adversarial ε [normalised units]
EVAL_SEED = 7919  # evaluation seed shared by every condition (episode k: same start everywhere)
from trustnav_core.registry import AGENT_NAMES as KNOWN_AGENTS, PAPER_AGENTS as AGENTS, REGISTRY  # noqa: E402

BASELINES = tuple(n for n in KNOWN_AGENTS if REGISTRY[n].samples)  # the sampling baselines of chapter 10b
FORMAT = "trustnav-sweep"
VERSION = 1

KEY_COLUMNS = ("agent", "train_seed", "perturbation", "level", "episode")
RESULT_COLUMNS = KEY_COLUMNS + (
    "eval_seed",  # the sweep's evaluation seed
    "env_seed",  # reset seed of this episode (runtime.episode_seed(eval_seed, "test", episode))
    "reward",  # episode return Σ_t r_t (Eq. 10)
    "max_reward",  # peak of the running return max_t Σ_{τ≤t} r_τ
    "max_step_reward",  # largest single-step reward
    "steps",  # episode length
    "collisions",  # 1 if the episode ended in a collision
    "truncated",  # 1 if it reached the step limit
    "forward_fraction",  # share of forward actions
    "distance",  # distance driven [m] (true pose)
    "mean_action_variance",  # mean over the episode's frames of tr Σ_a at the perturbed state [prob²]; BBB and
    # MC dropout: the trace of the unbiased sample covariance of their k probability vectors
    "mean_logit_variance",  # the same of tr Σ_z, the covariance of the logits before the softmax [logit²];
    # NaN where the policy propagates no logit moments (point weights, sampled policies)
    "mean_entropy",  # the same of H(μ_a) = −Σ μ_i ln μ_i, the entropy of the mean action probabilities [nats]
    "mean_snr_db",  # mean over frames of Eq. 20 with the applied (clipped) perturbation [dB]; NaN for none
    "mean_snr_db_nominal",  # the same with the unclipped σn / ε·sign ∇ℓ [dB] (= the applied one for clip=False noise)
    "action_flip_fraction",  # FGSM: share of frames whose action the attack changed; NaN otherwise
    "mean_f_d",  # mean f_D (Eq. 1)
    "wall_s",  # seconds of this episode's unit divided by its episodes (not reproducible)
)
INT_COLUMNS = ("train_seed", "episode", "eval_seed", "env_seed", "steps", "collisions", "truncated")
ADDED_COLUMNS = ("mean_logit_variance", "mean_entropy")  # added to version 1: NaN in files written before them
LEGACY_COLUMNS = (tuple(c for c in RESULT_COLUMNS if c not in ADDED_COLUMNS),)  # earlier headers read_results accepts
STR_COLUMNS = ("agent", "perturbation")


@dataclass(frozen=True)
class SweepConfig:
    """What to sweep. ``preset``: the agents' training preset; ``seeds``: training seeds;
    ``episodes``: evaluation episodes per condition and seed; ``max_steps``: episode length (None:
    the env's 1,500); ``chunk``: (perturbation, level, episode) runs per work unit (one lockstep).
    ``clip``: Gaussian noise clipped to [0, 1] (default, chapter 9) or zero-mean (``False``, the
    paper's additive noise; the attacks clip to the box either way), sweep-wide like ``part``.
    ``trace_conditions``: ``((perturbation, level), ...)``, conditions of this sweep whose every
    frame's readings are kept in ``frames/`` (the warning analysis, C5); none by default."""

    preset: str = "teaching"
    seeds: tuple = (0,)
    episodes: int = 20
    max_steps: int | None = None
    eval_seed: int = EVAL_SEED
    gaussian_levels: tuple = GAUSSIAN_LEVELS
    fgsm_levels: tuple = FGSM_LEVELS
    pgd_levels: tuple = ()  # ε of the PGD audit (chapter 10b; 10 steps of 2.5 ε / 10); none by default
    fgsm_common_levels: tuple = ()  # ε of FGSM on the objective common to every agent, log μ_a (chapter 9)
    pgd_common_levels: tuple = ()  # ε of PGD on that common objective (chapter 9)
    eot_samples: int = 1  # forwards averaged per PGD gradient (EOT) for the sampled baselines (others: 1)
    clean: bool = True  # also evaluate unperturbed (the baseline of Fig. 6)
    agents: tuple = AGENTS
    part: str = "all"  # perturbed entries: "all" (ranges + pose) or "ranges"
    clip: bool = True  # Gaussian noise clipped to the observation box [0, 1]; False: zero-mean s + σn
    trace_conditions: tuple = ()  # (perturbation, level) pairs whose per-frame readings go to frames/
    chunk: int = 128
    env_id: str = "trustnav/TurtleBot-v0"
    notes: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        from trustnav_core.attacks.noise import PARTS

        def positive_int(v, name):
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ValueError(f"{name} must be a positive int, got {v!r}")

        positive_int(self.episodes, "episodes")
        positive_int(self.chunk, "chunk")
        positive_int(self.eot_samples, "eot_samples")
        if self.max_steps is not None:
            positive_int(self.max_steps, "max_steps")
        if not isinstance(self.eval_seed, int) or self.eval_seed < 0:
            raise ValueError(f"eval_seed must be a non-negative int, got {self.eval_seed!r}")
        object.__setattr__(self, "seeds", tuple(int(s) for s in self.seeds))
        if not self.seeds or min(self.seeds) < 0 or len(set(self.seeds)) != len(self.seeds):
            raise ValueError(f"seeds must be distinct non-negative ints, got {self.seeds!r}")
        for name in ("gaussian_levels", "fgsm_levels", "pgd_levels", "fgsm_common_levels", "pgd_common_levels"):
            levels = tuple(float(x) for x in getattr(self, name))
            if any(not math.isfinite(x) or x <= 0 for x in levels) or len(set(levels)) != len(levels):
                raise ValueError(f"{name} must be distinct positive numbers, got {levels!r}")
            object.__setattr__(self, name, tuple(sorted(levels)))
        for name in ("fgsm_levels", "pgd_levels", "fgsm_common_levels", "pgd_common_levels"):
            if any(x > 1 for x in getattr(self, name)):
                raise ValueError(f"{name}: ε must lie in (0, 1], got {getattr(self, name)!r}")
        unknown = [a for a in self.agents if a not in KNOWN_AGENTS]
        if unknown or not self.agents or len(set(self.agents)) != len(self.agents):
            raise ValueError(f"agents must be distinct names among {KNOWN_AGENTS}, got {self.agents!r}")
        object.__setattr__(self, "agents", tuple(self.agents))
        if self.part not in PARTS:
            raise ValueError(f"part must be one of {PARTS}, got {self.part!r}")
        if not isinstance(self.clip, bool):
            raise ValueError(f"clip must be True or False, got {self.clip!r}")
        try:
            traced = tuple(sorted({(str(k), float(x)) for k, x in self.trace_conditions}, key=lambda c: (c[0] != "none", c)))
        except (TypeError, ValueError):
            raise ValueError(f"trace_conditions must be (perturbation, level) pairs, got {self.trace_conditions!r}") from None
        unknown = [c for c in traced if c not in self.conditions()]
        if unknown:
            raise ValueError(f"trace_conditions {unknown} are not conditions of this sweep ({self.conditions()})")
        object.__setattr__(self, "trace_conditions", traced)

    def conditions(self) -> list[tuple[str, float]]:
        """``[(perturbation, level), ...]``: clean (level 0), Gaussian stds, FGSM ε, PGD ε, and the
        common-objective FGSM and PGD ε."""
        out = [("none", 0.0)] if self.clean else []
        out += [("gaussian", x) for x in self.gaussian_levels]
        out += [("fgsm", x) for x in self.fgsm_levels]
        out += [("pgd", x) for x in self.pgd_levels]
        out += [("fgsm-common", x) for x in self.fgsm_common_levels]
        out += [("pgd-common", x) for x in self.pgd_common_levels]
        return out

    def traced(self, kind: str, level: float) -> bool:
        """Whether the condition's frames are kept (``trace_conditions``)."""
        return (kind, float(level)) in self.trace_conditions

    def replace(self, **changes) -> "SweepConfig":
        d = asdict(self)
        d.update(changes)
        return SweepConfig(**d)

    def n_rows(self) -> int:
        return len(self.agents) * len(self.seeds) * len(self.conditions()) * self.episodes


# Sizes: see the README ("Robustness study") and chapter 9 for how they were chosen and measured.
SWEEP_PRESETS: dict[str, SweepConfig] = {
    "smoke": SweepConfig(preset="smoke", seeds=(0,), episodes=2, max_steps=30, chunk=13),
    "teaching": SweepConfig(preset="teaching", seeds=(0, 1), episodes=20, chunk=130),
    "paper": SweepConfig(preset="paper", seeds=(0,), episodes=200, chunk=200),  # §4.2: 200 episodes per condition
}


def get_sweep_preset(name: str, **changes) -> SweepConfig:
    """The :class:`SweepConfig` of ``name`` ∈ {"smoke", "teaching", "paper"}, with ``changes``."""
    if name not in SWEEP_PRESETS:
        raise ValueError(f"unknown sweep preset {name!r}; choose one of {sorted(SWEEP_PRESETS)}")
    cfg = SWEEP_PRESETS[name]
    return cfg.replace(**changes) if changes else cfg


from trustnav_core.records import RecordError  # noqa: E402  (no torch: cheap)


class SweepMismatchError(RecordError):
    """The output directory holds rows that were made with other settings or other checkpoints."""


# ---------------------------------------------------------------------------------- files
def file_sha256(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def checkpoint_paths(runs_dir, agents=AGENTS, seeds=(0,)) -> dict[tuple[str, int], pathlib.Path]:
    """``{(agent, seed): the checkpoint the sweep evaluates}`` in the layout ``ensure_trained`` and
    chapter 7 use: ``runs_dir/<agent>-seed<seed>/best.pt`` (the best validated snapshot) where the
    run kept one, else its ``checkpoint.pt`` — the same choice as ``load_agent(run_dir)``, so the
    sweep evaluates the agent every chapter and ``trustnav evaluate`` see."""
    from trustnav_core.agents.checkpoint import checkpoint_file

    runs = pathlib.Path(runs_dir)
    return {(a, int(s)): checkpoint_file(runs / f"{a}-seed{s}") for a in agents for s in seeds}


def _key(row: dict) -> tuple:
    return (row["agent"], int(row["train_seed"]), row["perturbation"], float(row["level"]), int(row["episode"]))


def read_results(path, torn_tail: str = "error") -> list[dict]:
    """The rows of a results file (dicts, typed), read strictly: the header of this version, one
    field per column, numbers where numbers belong (:func:`trustnav_core.records.read_table`), else a
    :class:`~trustnav_core.records.RecordError` naming the file and the line. ``torn_tail="drop"``:
    the sweep resuming its own file drops a torn last line (a kill during an append). ``[]`` for a
    file that does not exist yet."""
    from trustnav_core.records import read_table

    path = pathlib.Path(path)
    columns = RESULT_COLUMNS
    if path.is_file():
        with open(path, newline="") as f:
            header = next(csv.reader(f), None)
        if header is not None and tuple(header) in LEGACY_COLUMNS:
            columns = tuple(header)  # a file from before ADDED_COLUMNS: those read as NaN
        elif header is not None and tuple(header) != RESULT_COLUMNS:
            raise SweepMismatchError(f"{path} is not a results file of this version (columns {header[:6]}…); "
                                     "choose another output directory")
    _, rows = read_table(path, columns=columns, numeric=columns[3:], integer=INT_COLUMNS,
                         torn_tail=torn_tail, missing_ok=True)
    for r in rows:
        for c in RESULT_COLUMNS[3:]:
            if c not in INT_COLUMNS:
                r[c] = float(r.get(c, math.nan))
    return [{c: r[c] for c in RESULT_COLUMNS} for r in rows]


def _format(row: dict) -> list[str]:
    out = []
    for c in RESULT_COLUMNS:
        v = row[c]
        out.append(repr(float(v)) if isinstance(v, float) else str(v))
    return out


def _write_all(path: pathlib.Path, rows: list[dict]) -> None:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(RESULT_COLUMNS)
    for r in rows:
        w.writerow(_format(r))
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", newline="") as f:
        f.write(buf.getvalue())
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _append(path: pathlib.Path, rows: list[dict], sync: bool = True) -> None:
    """Rows appended in one write, fsynced (``sync``) and checked (:func:`trustnav_core.records.append_rows`)."""
    from trustnav_core.records import append_rows

    append_rows(path, RESULT_COLUMNS, [dict(zip(RESULT_COLUMNS, _format(r))) for r in rows], header=False, sync=sync)


def _manifest(config: SweepConfig, hashes: dict[str, str]) -> dict:
    from trustnav_core.records import code_hash

    m = {"format": FORMAT, "version": VERSION, "eval_seed": config.eval_seed, "max_steps": config.max_steps,
         "part": config.part, "clip": config.clip, "env_id": config.env_id, "preset": config.preset, "checkpoints": hashes,
         "source_sha256": code_hash()}  # the rows are keyed on the code that made them too
    if config.eot_samples != 1:  # written only when used, so manifests of earlier sweeps still match
        m["eot_samples"] = config.eot_samples
    return m


FIXED_FIELDS = ("format", "version", "eval_seed", "max_steps", "part", "clip", "env_id", "preset", "eot_samples",
                "source_sha256")
FIXED_DEFAULTS = {"eot_samples": 1, "clip": True}  # the value a manifest without the key was made with
JOURNALS = "journal"  # sub-directory of the units' per-episode journals


def _reconcile(out: pathlib.Path, config: SweepConfig, hashes: dict[str, str], on_mismatch: str) -> list[dict]:
    """Rows already in ``out`` (results.csv plus the journals of killed units) that are valid for
    ``config`` and ``hashes``; stale ones are refused or dropped, with their frames. Rewrites
    results.csv cleanly and folds the frames of killed units."""
    from trustnav_core.experiments import frames
    from trustnav_core.records import remove_temporaries

    results, manifest_path = out / "results.csv", out / "sweep.json"
    remove_temporaries(out)  # a kill during an atomic rewrite
    remove_temporaries(out / frames.FRAMES)
    rows = read_results(results, torn_tail="drop")  # a kill during an append tears the last line only
    journals = sorted((out / JOURNALS).glob("*.csv")) if (out / JOURNALS).is_dir() else []
    for j in journals:
        rows += read_results(j, torn_tail="drop")
    try:
        old = json.loads(manifest_path.read_text()) if manifest_path.is_file() else None
    except ValueError as err:
        raise RecordError(f"{manifest_path} is not readable JSON ({err}); use another output directory") from None
    if rows and old is None:
        raise SweepMismatchError(f"{results} has rows but no sweep.json beside it; choose another output directory")
    problems, stale_runs = [], set()
    if old is not None:
        new = {**FIXED_DEFAULTS, **_manifest(config, {})}
        problems = [f"{k}: {old.get(k, FIXED_DEFAULTS.get(k))!r} there, {v!r} now" for k, v in new.items()
                    if k in FIXED_FIELDS and old.get(k, FIXED_DEFAULTS.get(k)) != v]
        for run, h in hashes.items():
            if run in old.get("checkpoints", {}) and old["checkpoints"][run] != h:
                stale_runs.add(run)
                problems.append(f"checkpoint of {run} changed since its rows were written")
    if problems:
        if on_mismatch == "error":
            raise SweepMismatchError(f"{out} holds a sweep made with other settings ({'; '.join(problems)}); "
                                     "use another output directory or on_mismatch='restart' (--restart-mismatched)")
        if any(not p.startswith("checkpoint") for p in problems):
            rows = []
            frames.drop_runs(out)
        else:
            rows = [r for r in rows if f"{r['agent']}-seed{r['train_seed']}" not in stale_runs]
            frames.drop_runs(out, stale_runs)
    elif not rows and old is None:
        frames.drop_runs(out)  # frames without the rows and manifest they belong to
    frames.fold_all(out)
    unique = {}
    for r in rows:
        unique.setdefault(_key(r), r)
    rows = list(unique.values())
    merged = dict((old or {}).get("checkpoints", {}))
    merged.update(hashes)
    _write_all(results, rows)  # also drops a torn last line
    for j in journals:
        j.unlink()
    tmp = manifest_path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(_manifest(config, merged), indent=2, sort_keys=True) + "\n")
    os.replace(tmp, manifest_path)
    return rows


# ---------------------------------------------------------------------------------- work units
_AGENT_CACHE: dict[str, object] = {}


def _load(path: str):
    if path not in _AGENT_CACHE:
        from trustnav_core.agents import load_agent

        _AGENT_CACHE.clear()  # one agent at a time per process keeps memory flat
        _AGENT_CACHE[path] = load_agent(path)
    return _AGENT_CACHE[path]


def run_unit(task: dict) -> list[dict]:
    """Evaluate one work unit (a module-level function: engines pickle it) and return its rows.

    ``task`` keys: agent, train_seed, checkpoint, part, eval_seed, max_steps, env_id, ``runs`` (a
    list of ``(perturbation, level, episode)``, all run in one lockstep, so the batch of forwards
    stays large while episodes end), optionally ``clip`` (Gaussian noise clipped to [0, 1]; default
    True), ``eot_samples`` (EOT forwards per PGD gradient for a sampled policy), ``journal`` (a file
    to which each finished episode's row is appended at once — a killed unit keeps its finished
    episodes; the sweep folds the journal into ``results.csv``), and for traces ``frames`` (the run's
    partial folder, :mod:`.frames`), ``trace`` (indices of ``runs`` whose frames are written there
    as each episode ends, before its journal row) and ``frames_only`` (indices of ``runs`` whose row
    exists already: run for their frames, no row returned).

    A sampled policy (the baselines of chapter 10b) is reseeded from the unit's content (evaluation
    seed and runs), so a unit gives the same rows on every engine and every rerun; a unit that is
    re-planned differently (a resumed sweep with other missing rows) draws other samples.
    """
    from trustnav_core.attacks import Perturbation
    from trustnav_core.experiments.evaluate import evaluate_lockstep

    agent = _load(task["checkpoint"])
    runs = task["runs"]
    sampled = getattr(agent, "sampled_policy", False)
    if sampled:
        import zlib

        agent.reseed(zlib.crc32(json.dumps([task["eval_seed"], task["agent"], task["train_seed"], runs]).encode()))
    journal = pathlib.Path(task["journal"]) if task.get("journal") else None
    t0 = time.perf_counter()
    count = [0]

    def row_of(r: dict) -> dict:
        return {"agent": task["agent"], "train_seed": task["train_seed"], "perturbation": r["perturbation"],
                "level": float(r["level"]), "episode": r["episode"], "eval_seed": task["eval_seed"],
                "env_seed": r["seed"], **{c: r[c] for c in RESULT_COLUMNS[7:-1]},
                "wall_s": (time.perf_counter() - t0) / max(count[0], 1)}

    def on_episode(r: dict) -> None:
        count[0] += 1
        if journal is not None:
            _append(journal, [row_of(r)], sync=False)

    if journal is not None:
        journal.parent.mkdir(parents=True, exist_ok=True)
        _write_all(journal, [])
    eot = int(task.get("eot_samples", 1)) if sampled else 1
    clip = bool(task.get("clip", True))
    perts = [Perturbation(kind, level, task["part"], samples=eot if kind.startswith("pgd") else 1,
                          clip=clip if kind == "gaussian" else True) for kind, level, _ in runs]
    traced = set(task.get("trace", ()))
    frames_only = set(task.get("frames_only", ()))
    if frames_only - traced:
        raise ValueError("a frames-only run must be traced")
    position = {(kind, float(level), int(k)): i for i, (kind, level, k) in enumerate(runs)}

    def finished(r: dict) -> None:
        i = position[(r["perturbation"], float(r["level"]), int(r["episode"]))]
        if i in traced:  # the frames first: a row in the journal always has its frames on disk
            from trustnav_core.experiments.frames import write_episode

            write_episode(task["frames"], r, r["frames"], with_row=i not in frames_only)
        if i not in frames_only:
            on_episode(r)

    res = evaluate_lockstep(agent, [k for _, _, k in runs], task["eval_seed"], perts, env_id=task["env_id"],
                            max_steps=task["max_steps"], on_episode=finished, trace=[i in traced for i in range(len(runs))])
    wall = (time.perf_counter() - t0) / len(res)
    return [{**row_of(r), "wall_s": wall} for i, r in enumerate(res) if i not in frames_only]


COST_OF_CLASS = {"moments": 2.0, "point": 1.0, "sampled": 6.0}  # relative cost per forward (registry cost class; k = 10)
AGENT_COST = {name: COST_OF_CLASS[spec.cost] for name, spec in REGISTRY.items()}
COST = {"pgd": 12.0, "pgd-common": 12.0, "fgsm": 2.0, "fgsm-common": 2.0, "gaussian": 1.2, "none": 1.0}  # relative cost per frame (bench robustness; longest units first)


def plan_units(config: SweepConfig, checkpoints: dict, done: set, journal_dir=None, framed: set | None = None,
               frames_dir=None) -> list[dict]:
    """Work units for the rows of ``config`` not in ``done`` (keys as :data:`KEY_COLUMNS`): per agent
    and training seed, the missing (perturbation, level, episode) runs, FGSM first, in chunks of
    ``config.chunk`` runs (one lockstep each); the most expensive units first. With
    ``trace_conditions``, a traced run whose key is not in ``framed`` (the episodes with frames)
    runs too, for its frames only if its row is ``done``; ``frames_dir``: the sweep's frames folder."""
    from trustnav_core.experiments.frames import PARTIAL, run_name

    units = []
    framed = framed or set()
    order = {"pgd": -1, "pgd-common": -1, "fgsm": 0, "fgsm-common": 0, "gaussian": 1, "none": 2}
    for agent in config.agents:
        for seed in config.seeds:
            def needs_frames(kind, level, k):
                return config.traced(kind, level) and (agent, seed, kind, float(level), k) not in framed

            runs = [(kind, float(level), k) for kind, level in config.conditions() for k in range(config.episodes)
                    if (agent, seed, kind, float(level), k) not in done or needs_frames(kind, level, k)]
            runs.sort(key=lambda r: (order[r[0]], r[1], r[2]))
            for i in range(0, len(runs), config.chunk):
                chunk = runs[i:i + config.chunk]
                unit = {"agent": agent, "train_seed": seed, "checkpoint": str(checkpoints[(agent, seed)]),
                        "part": config.part, "runs": chunk, "eval_seed": config.eval_seed,
                        "max_steps": config.max_steps, "env_id": config.env_id, "eot_samples": config.eot_samples,
                        "cost": sum(COST[r[0]] for r in chunk) * AGENT_COST.get(agent, 1.0)}
                if not config.clip:  # only when used: a default unit stays what it was
                    unit["clip"] = False
                trace = [j for j, r in enumerate(chunk) if config.traced(r[0], r[1])]
                if trace:
                    if frames_dir is None:
                        raise ValueError("a sweep with trace_conditions needs frames_dir")
                    unit["trace"] = trace
                    unit["frames_only"] = [j for j in trace if (agent, seed, *chunk[j]) in done]
                    unit["frames"] = str(pathlib.Path(frames_dir) / PARTIAL / run_name(agent, seed))
                if journal_dir is not None:
                    unit["journal"] = str(pathlib.Path(journal_dir) / f"{agent}-seed{seed}-{len(units):04d}.csv")
                units.append(unit)
    units.sort(key=lambda u: -u["cost"])
    return units


def run_sweep(config: SweepConfig, checkpoints: dict, out_dir, *, engine="local", workers: int | None = None,
              progress: bool = True, on_mismatch: str = "error"):
    """Run (or finish) the sweep of ``config`` into ``out_dir/results.csv``; returns its rows for
    ``config`` as a pandas DataFrame (:data:`RESULT_COLUMNS`), sorted by :data:`KEY_COLUMNS`.

    ``checkpoints``: ``{(agent, seed): checkpoint path}`` for every agent and seed of ``config``
    (:func:`checkpoint_paths` builds it from a runs directory). ``engine``: a name in
    :data:`~trustnav_core.experiments.engine.ENGINES` or an engine; ``workers``: its processes
    (default: one per core). ``on_mismatch``: ``"error"`` or ``"restart"`` (see the module docstring).
    """
    import pandas as pd

    from trustnav_core.experiments.engine import get_engine
    from trustnav_core.records import folder_lock

    if not isinstance(config, SweepConfig):
        raise TypeError(f"config must be a SweepConfig, got {type(config).__name__}")
    if on_mismatch not in ("error", "restart"):
        raise ValueError(f"on_mismatch must be 'error' or 'restart', got {on_mismatch!r}")
    missing = [f"{a}-seed{s}" for a in config.agents for s in config.seeds
               if (a, s) not in checkpoints or not pathlib.Path(checkpoints[(a, s)]).is_file()]
    if missing:
        raise FileNotFoundError(f"no checkpoint for {missing}; train them first (trustnav train / ensure_trained)")
    eng = get_engine(engine, workers)
    out = pathlib.Path(out_dir)
    hashes = {f"{a}-seed{s}": file_sha256(checkpoints[(a, s)]) for a in config.agents for s in config.seeds}
    with folder_lock(out):  # one sweep writes a folder at a time
        _sweep_into(out, config, checkpoints, hashes, eng, progress, on_mismatch)
    df = pd.DataFrame(read_results(out / "results.csv"), columns=list(RESULT_COLUMNS))
    wanted = {(a, s, k, float(x)) for a in config.agents for s in config.seeds for k, x in config.conditions()}
    keep = [(a, s, k, x) in wanted and e < config.episodes for a, s, k, x, e in
            zip(df["agent"], df["train_seed"], df["perturbation"], df["level"], df["episode"])]
    return df[keep].sort_values(list(KEY_COLUMNS)).reset_index(drop=True)


def _sweep_into(out: pathlib.Path, config: SweepConfig, checkpoints: dict, hashes: dict, eng, progress: bool,
                on_mismatch: str) -> None:
    """The missing rows of ``config`` run and appended to ``out/results.csv`` (the caller holds the lock)."""
    from tqdm import tqdm  # the text bar: tqdm.auto warns in kernels without ipywidgets

    from trustnav_core.experiments import frames

    rows = _reconcile(out, config, hashes, on_mismatch)
    done = {_key(r) for r in rows}
    framed = frames.frame_keys(out) if config.trace_conditions else set()
    units = plan_units(config, checkpoints, done, journal_dir=out / JOURNALS, framed=framed,
                       frames_dir=out / frames.FRAMES)
    todo = sum(len(u["runs"]) - len(u.get("frames_only", ())) for u in units)
    total = config.n_rows()
    bar = tqdm(total=total, initial=total - todo, unit="episode", desc="robustness sweep", disable=not progress,
               dynamic_ncols=True)
    try:
        for unit, new in eng.map(run_unit, units):
            if unit.get("trace"):  # the frames before the rows, as in the unit
                frames.fold(out, unit["agent"], unit["train_seed"])
            _append(out / "results.csv", new)
            pathlib.Path(unit["journal"]).unlink(missing_ok=True)
            bar.update(len(new))
            bar.set_postfix_str(f"{unit['agent']} seed {unit['train_seed']}", refresh=False)
    finally:
        bar.close()
