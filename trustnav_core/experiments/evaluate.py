"""Greedy episodes of one agent on the lockstep runtime: clean, with an observation hook, under a
perturbation — and the attack audit on states (book chapters 7, 9 and 10b).

**Clean, or with a hook.** ``evaluate_agent(agent, episodes=N, seed=S)`` runs N greedy episodes
(``argmax μ_a``) side by side, one batched forward per step, and returns one dict per episode
(:data:`EPISODE_KEYS`). Episode k is episode k of stream ``"test"`` of seed S
(:mod:`trustnav_core.runtime.seeding`): its env seed, its start pose (from the test start
positions, never trained on or validated on) and the generator handed to ``obs_transform`` depend
on (S, k) only, so any episode can be replayed alone: ``evaluate_agent(agent, episodes=1, seed=S,
first_episode=k)``. ``obs_transform(obs, agent, rng) -> obs`` is applied to every observation
before the agent sees it (noise, attacks); the env itself is untouched.

**Under a perturbation** (the robustness sweep's decider). :func:`evaluate_lockstep` runs the
episodes of one condition (or of many: one perturbation per episode) side by side on
:func:`~trustnav_core.runtime.run_episodes`: at every step one batched call perturbs the live
observations (each episode with its own generator: its noise draws do not depend on the episodes
beside it), one batched forward picks the greedy actions on what the agent saw. Episode k is the
same episode :func:`evaluate_agent` runs. Per episode it returns :data:`LOCKSTEP_KEYS`: the
runtime's episode keys, ``perturbation``, ``level``, and the means over the episode's frames of the
per-frame readings of :func:`policy_readings` at what the agent saw — ``mean_action_variance``
(tr Σ_a [prob²]), ``mean_logit_variance`` (tr Σ_z [logit²]; NaN where the policy propagates no
logit moments), ``mean_entropy`` (H(μ_a) [nats]) —, ``mean_snr_db`` (Eq. 20 per frame with the
perturbation actually applied; NaN unperturbed), ``mean_snr_db_nominal`` (the same with the
unclipped σn or ε·sign ∇ℓ) and ``action_flip_fraction`` (attacks: share of frames where the
attacked action differs from the clean greedy one; NaN otherwise). With ``trace``, an episode's row
also carries its per-frame readings (``frames``, for the warning analysis of
:mod:`~trustnav_core.experiments.uncertainty`). :func:`collect_states` gathers clean states the
greedy policy visits (chapter 8's checks).

**The attack audit** (chapter 10b): :func:`attack_audit` attacks a batch of real states of one
agent with every attack at every ε — FGSM vs PGD (vs EOT for the sampled baselines) — and
measures, per (attack, ε), what the attack is *for*: how far the clean action's objective ℓ_t
drops (mean over frames) and how often the greedy action changes (flip rate). If a stronger
attack (more steps, averaged gradients) lowers ℓ_t or flips actions much more than FGSM, the FGSM
numbers of Tables 3–4 understated the attack — the robustness they show is partly gradient
masking. For a sampled policy (``agent.sampled_policy``) both measurements are random; the audit
evaluates ℓ_t as the mean over ``eval_samples`` forwards and the greedy action from one forward
with a fixed reseed per call, and reports the flip rate of the clean states against themselves
(two reseeded forwards) as ``flip_floor`` — the part of the flips that is sampling noise, not
attack.
"""

from __future__ import annotations

import pathlib

import numpy as np

from trustnav_core.attacks.transforms import Perturbation, apply_perturbations
from trustnav_core.runtime import Decision, EPISODE_KEYS as _RUNTIME_KEYS, LockstepEnvs, episode_specs, greedy_decider, run_episodes
from trustnav_core.runtime.vector import make_env

__all__ = ["evaluate_agent", "summarise", "EPISODE_KEYS", "default_env_kwargs", "MAX_SLOTS", "evaluate_lockstep",
           "collect_states", "policy_moments", "policy_readings", "perturbing_decider", "FRAME_COLUMNS",
           "LOCKSTEP_KEYS", "TRACE_SCORES", "ATTACK_NAMES", "attack_audit", "audit_agents", "audit_key", "store_audit", "stored_audit", "audit_summary"]


# --------------------------------------------------- clean, or with an observation hook
EPISODE_KEYS = _RUNTIME_KEYS + ("mean_action_variance",)
MAX_SLOTS = 32  # env slots of an evaluation (episodes beyond wait for a free slot)


def default_env_kwargs(agent) -> dict:
    """The agent's training settings (ζ, f_D covariance, bonus), so rewards are in the units it was trained on."""
    cfg = getattr(agent, "config", None)
    return {} if cfg is None else {"zeta": cfg.zeta, "fd_cov": cfg.fd_cov, "bonus": getattr(cfg, "bonus", "d_opt")}


def evaluate_agent(agent, env_id: str = "trustnav/TurtleBot-v0", episodes: int = 10, seed: int = 0,
                   obs_transform=None, env_kwargs: dict | None = None, max_steps: int | None = None,
                   first_episode: int = 0, progress: bool = False, keep_path: bool = False,
                   stream: str = "test", slots: int | None = None, variance: bool = True) -> list[dict]:
    """Run ``episodes`` greedy episodes; one dict per episode (keys :data:`EPISODE_KEYS`), in episode order.

    Parameters
    ----------
    agent : anything with a batched ``action_distribution(obs [B, n])`` (or a ``lockstep_decide``).
    env_kwargs : keyword arguments of ``gymnasium.make``; default :func:`default_env_kwargs`.
    max_steps : episode length (default: the env's 1500).
    obs_transform : ``f(obs [n], agent, rng) -> obs`` applied before the agent sees each observation.
    keep_path : also return the true positions ``path [steps + 1, 2]`` [m] of each episode.
    stream : ``"test"`` (default), ``"validation"`` or ``"train"`` start poses and seeds.
    slots : env slots run side by side (default: ``min(episodes, MAX_SLOTS)``).
    variance : compute tr Σ_a (the moment forward); ``False`` acts through the point-weight forward,
        which gives the same greedy actions under Eq. 8 and is cheaper (``mean_action_variance`` NaN).

    Per episode: ``reward`` (Σ r_t, Eq. 10), ``max_step_reward``, ``max_reward`` (peak running
    return), ``steps``, ``collisions`` (0/1), ``truncated`` (0/1), ``forward_fraction``, ``distance``
    travelled [m] (true pose), ``mean_f_d``, ``mean_action_variance`` (tr Σ_a of what the agent saw).
    """
    if not isinstance(episodes, int) or isinstance(episodes, bool) or episodes < 1:
        raise ValueError(f"episodes must be a positive int, got {episodes!r}")
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise ValueError(f"seed must be a non-negative int, got {seed!r}")
    if obs_transform is not None and not callable(obs_transform):
        raise TypeError("obs_transform must be callable as f(obs, agent, rng) -> obs")
    kwargs = dict(env_kwargs) if env_kwargs is not None else default_env_kwargs(agent)
    if max_steps is not None:
        kwargs["max_episode_steps"] = int(max_steps)
    greedy = greedy_decider(agent, with_variance=variance)
    decide = greedy if obs_transform is None else (
        lambda obs, specs: greedy(np.stack([obs_transform(o, agent, s.rng) for o, s in zip(obs, specs)]), specs))
    paths: dict[int, list] = {}
    on_start = on_step = None
    if keep_path:
        def on_start(spec, info):
            paths[spec.k] = [np.asarray(info["pose"][:2])]

        def on_step(step):
            for spec, info in zip(step.specs, step.infos):
                paths[spec.k].append(np.asarray(info["pose"][:2]))

    specs = episode_specs(seed, stream, range(first_episode, first_episode + episodes))
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=episodes, desc=f"evaluate {getattr(agent, 'name', 'agent')}", leave=False)
    envs = LockstepEnvs(lambda: make_env(env_id, **kwargs), slots or min(episodes, MAX_SLOTS))
    try:
        rows = run_episodes(envs, decide, specs, columns=("mean_action_variance",), on_start=on_start, on_step=on_step,
                            on_episode=(lambda row, spec: bar.update()) if bar is not None else None)
    finally:
        envs.close()
        if bar is not None:
            bar.close()
    if keep_path:
        for row in rows:
            row["path"] = np.array(paths[row["episode"]])
    return rows


def summarise(results: list[dict], keys=("reward", "steps", "collisions", "forward_fraction", "distance",
                                         "mean_action_variance")) -> dict:
    """Mean and std (ddof 1 when n > 1) of ``keys`` over episodes, plus the collision-free fraction."""
    if not results:
        raise ValueError("no episodes to summarise")
    out = {"episodes": len(results)}
    for key in keys:
        v = np.array([r[key] for r in results], dtype=np.float64)
        out[f"{key}_mean"] = float(v.mean())
        out[f"{key}_std"] = float(v.std(ddof=1)) if len(v) > 1 else 0.0
    out["collision_free_fraction"] = float(np.mean([1 - r["collisions"] for r in results]))
    return out


# -------------------------------------------- under a perturbation: the sweep's decider
FRAME_COLUMNS = ("mean_action_variance", "mean_logit_variance", "mean_entropy", "mean_snr_db", "mean_snr_db_nominal",
                 "action_flip_fraction")
LOCKSTEP_KEYS = EPISODE_KEYS + ("perturbation", "level") + FRAME_COLUMNS[1:]
# per-frame readings an episode's trace keeps, ``{trace name: decision frame key}`` (float32 each)
TRACE_SCORES = {"action_variance": "mean_action_variance", "logit_variance": "mean_logit_variance",
                "entropy": "mean_entropy", "top2_gap": "top2_gap"}


def policy_moments(agent, seen: np.ndarray):
    """``(action moments [B, 3], logit moments [B, 3] or None)`` at ``seen [B, n]``, one forward:
    ``agent.action_and_logit_moments`` where the agent has it, else its ``action_distribution``
    and None (SB3 policies, the random agent)."""
    own = getattr(agent, "action_and_logit_moments", None)
    return own(seen) if own is not None else (agent.action_distribution(seen), None)


def policy_readings(agent, seen: np.ndarray) -> tuple[np.ndarray, dict]:
    """Greedy actions ``[B]`` and the per-frame readings at the observations ``seen [B, n]``, from one
    batched forward (:func:`policy_moments`). Readings, each ``[B]`` (float64; tr Σ_a float32):

    - ``mean_action_variance``: tr Σ_a [probability²]. Trust-Nav: the moment pass (Eq. 5–8);
      BBB / MC dropout: the trace of the unbiased sample covariance of their k probability vectors
      (:func:`~trustnav_core.agents.sampling.sample_moments_torch`); point weights: 0.
    - ``mean_logit_variance``: tr Σ_z [logit²], Σ_z the covariance of the softmax's input; NaN
      where the policy propagates no logit moments (point weights, sampled policies).
    - ``mean_entropy``: H(μ_a) = −Σ_i μ_i ln μ_i [nats] of the mean action probabilities, every agent
      (for a point-weight policy the entropy of π itself; at most ln 3 ≈ 1.10).
    - ``top2_gap``: μ_(1) − μ_(2), the largest mean probability minus the second [probability].

    The names carry the sweep's ``mean_`` prefix because :class:`~trustnav_core.runtime.EpisodeStats`
    averages them over an episode's frames into its row.
    """
    g, z = policy_moments(agent, seen)
    actions = g.mean.argmax(-1).cpu().numpy().astype(np.int64)
    # tr Σ_a summed in the network's float32, as the sweep always did (its rows stay bit for bit)
    var_a = np.diagonal(g.cov.cpu().numpy(), axis1=-2, axis2=-1).sum(-1)
    mean = g.mean.cpu().double().numpy()
    var_z = z.var.cpu().double().numpy().sum(-1) if z is not None else np.full(len(mean), np.nan)
    with np.errstate(divide="ignore", invalid="ignore"):  # 0 ln 0 = 0 (a one-hot policy has H = 0)
        entropy = -np.where(mean > 0, mean * np.log(mean), 0.0).sum(-1)
    top = np.sort(mean, axis=-1)
    return actions, {"mean_action_variance": var_a, "mean_logit_variance": var_z, "mean_entropy": entropy,
                     "top2_gap": top[:, -1] - top[:, -2]}


def perturbing_decider(agent):
    """Decider: perturb each live observation with its episode's :class:`Perturbation` (the spec's
    ``tag``) and generator, then act greedily on the batch of perturbed observations; the frame
    holds :func:`policy_readings` at what the agent saw and the perturbation's SNR (Eq. 20)."""
    def decide(obs: np.ndarray, specs) -> Decision:
        pf = apply_perturbations(agent, obs, [s.rng for s in specs], [s.tag for s in specs])
        actions, readings = policy_readings(agent, pf.seen)
        flips = np.full(len(specs), np.nan)
        if pf.clean_action is not None:
            attacked = pf.clean_action >= 0
            flips[attacked] = (pf.clean_action[attacked] != actions[attacked]).astype(float)
        return Decision(actions, {**readings, "mean_snr_db": pf.snr_db, "mean_snr_db_nominal": pf.snr_db_nominal,
                                  "action_flip_fraction": flips})
    return decide


def evaluate_lockstep(agent, episodes=10, seed: int = 0, perturbation: Perturbation | None = None, *,
                      env_id: str = "trustnav/TurtleBot-v0", env_kwargs: dict | None = None,
                      max_steps: int | None = None, first_episode: int = 0, on_episode=None,
                      slots: int | None = None, trace=False) -> list[dict]:
    """Greedy episodes in lockstep under ``perturbation``; one dict per episode, in the order given.

    Parameters
    ----------
    agent : anything with a batched ``action_distribution`` and, for attacks, ``attack_objective``.
    episodes : a count (episodes ``first_episode … first_episode + count − 1``) or a list of indices
        (an index may repeat with different perturbations: the same start, another condition).
    seed : evaluation seed (stream ``"test"``).
    perturbation : a :class:`~trustnav_core.attacks.Perturbation` (default: none), or a list of
        them, one per episode (the sweep runs all levels of an agent in one lockstep, so the batch
        stays large while episodes end).
    env_kwargs, max_steps : as in ``evaluate_agent``. on_episode : called with each finished
        episode's dict (progress bars). slots : env slots side by side (default all, at most 32).
    trace : ``True`` (every episode), ``False`` (none) or one bool per episode: the traced episodes'
        dicts also hold ``frames``, ``{name: float32 [steps]}`` for each name of :data:`TRACE_SCORES`,
        entry t the reading at the observation the agent acted on at its (t+1)-th step (t = 0 …
        steps − 1); the episode's ``collisions`` says whether its last step ended in a collision.
    """
    if isinstance(episodes, (int, np.integer)) and not isinstance(episodes, bool):
        if episodes < 1:
            raise ValueError(f"episodes must be a positive int or a list of episode indices, got {episodes!r}")
        ids = list(range(first_episode, first_episode + int(episodes)))
    else:
        ids = [int(k) for k in episodes]
        if not ids or min(ids) < 0:
            raise ValueError(f"episode indices must be non-negative ints, got {episodes!r}")
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
        raise ValueError(f"seed must be a non-negative int, got {seed!r}")
    perturbation = perturbation if perturbation is not None else Perturbation()
    perts = [perturbation] * len(ids) if isinstance(perturbation, Perturbation) else list(perturbation)
    if len(perts) != len(ids) or not all(isinstance(p, Perturbation) for p in perts):
        raise TypeError("perturbation must be a Perturbation or a list of Perturbations, one per episode")
    runs = [(k, p.kind, p.level, p.part, p.clip) for k, p in zip(ids, perts)]
    if len(set(runs)) != len(runs):
        raise ValueError("an episode index appears twice with the same perturbation")
    traced = [bool(trace)] * len(ids) if isinstance(trace, (bool, np.bool_)) else [bool(t) for t in trace]
    if len(traced) != len(ids):
        raise ValueError(f"trace must be a bool or one bool per episode: {len(ids)} episodes, {len(traced)} flags")
    kwargs = dict(env_kwargs) if env_kwargs is not None else default_env_kwargs(agent)
    if max_steps is not None:
        kwargs["max_episode_steps"] = int(max_steps)
    specs = episode_specs(int(seed), "test", ids, tags=perts)
    buffers = {id(spec): {name: [] for name in TRACE_SCORES} for spec, t in zip(specs, traced) if t}

    def record(step) -> None:  # the traced episodes' readings, one frame per lockstep step
        frame = step.decision.frame
        for j, spec in enumerate(step.specs):
            buf = buffers.get(id(spec))
            if buf is not None:
                for name, key in TRACE_SCORES.items():
                    buf[name].append(frame[key][j])

    def finished(row: dict, spec) -> None:  # runs before run_episodes returns the row: attach its trace
        buf = buffers.pop(id(spec), None)
        if buf is not None:
            row["frames"] = {name: np.asarray(v, dtype=np.float32) for name, v in buf.items()}
        if on_episode is not None:
            on_episode(_labelled(row))

    envs = LockstepEnvs(lambda: make_env(env_id, **kwargs), slots or min(len(specs), MAX_SLOTS))
    try:
        rows = run_episodes(envs, perturbing_decider(agent), specs, columns=FRAME_COLUMNS,
                            on_step=record if buffers else None, on_episode=finished)
    finally:
        envs.close()
    return [_labelled(r) for r in rows]


def _labelled(row: dict) -> dict:
    pert = row.get("tag")
    if isinstance(pert, Perturbation):
        row.pop("tag")
        row["perturbation"], row["level"] = pert.kind, pert.level
    return row


def collect_states(agent, n_frames: int = 32, seed: int = 0, every: int = 10, *, env_id: str = "trustnav/TurtleBot-v0",
                   env_kwargs: dict | None = None, max_tries: int = 50) -> np.ndarray:
    """Clean states ``[n_frames, n]`` visited by the agent's greedy policy, every ``every``-th frame of
    test episodes 0, 1, … of ``seed`` (one at a time, so the frames come in a fixed order). For the
    checks of chapter 8: real observations, not uniform noise."""
    if n_frames < 1 or every < 1:
        raise ValueError("n_frames and every must be positive")
    kwargs = dict(env_kwargs) if env_kwargs is not None else default_env_kwargs(agent)
    frames: list[np.ndarray] = []
    t = {"step": 0}

    def on_start(spec, info):
        t["step"] = 0

    def decide(obs, specs):
        if t["step"] % every == 0 and len(frames) < n_frames:
            frames.append(obs[0].copy())
        t["step"] += 1
        return greedy(obs, specs)

    greedy = greedy_decider(agent, with_variance=False)
    envs = LockstepEnvs(lambda: make_env(env_id, **kwargs), 1)
    try:
        run_episodes(envs, decide, episode_specs(seed, "test", max_tries), on_start=on_start,
                     should_stop=lambda: len(frames) >= n_frames)
    finally:
        envs.close()
    if len(frames) < n_frames:
        raise RuntimeError(f"collected {len(frames)} of {n_frames} frames in {max_tries} episodes")
    return np.stack(frames)


# --------------------------------------------- the attack audit on states (chapter 10b)
ATTACK_NAMES = ("fgsm", "pgd", "eot-fgsm", "eot-pgd")  # eot-*: only for sampled policies


def _greedy(agent, obs: np.ndarray, seed: int) -> np.ndarray:
    if getattr(agent, "sampled_policy", False):
        agent.reseed(seed)
    return agent.action_distribution(obs).mean.argmax(-1).numpy()


def attack_audit(agent, frames: np.ndarray, eps_values=(0.01, 0.05, 0.1), *, steps: int = 10, eot_samples: int = 8,
                 eval_samples: int = 32, seed: int = 0, part: str = "all"):
    """One row per (attack, ε): ``agent``, ``attack``, ``eps``, ``frames``, ``objective_clean`` and
    ``objective_after`` (mean ℓ_t over frames [nats]), ``drop`` (their difference), ``flip_rate``
    (share of frames whose greedy action changed), ``flip_floor`` (the clean-vs-clean rate; 0 for a
    deterministic policy), ``gradients`` (gradient evaluations per frame). ``frames [N, 363]``.

    Attacks: ``fgsm`` (Eq. 19, corrected sign), ``pgd`` (``steps`` iterations, step 2.5 ε/steps), and
    for a sampled policy ``eot-fgsm`` / ``eot-pgd`` (``eot_samples`` forwards averaged per gradient).
    A sampled agent's generator is reseeded from ``seed`` before each attack (reproducible rows).
    """
    import pandas as pd

    from trustnav_core.attacks.fgsm import fgsm_details
    from trustnav_core.attacks.pgd import attack_objective_values, expected_gradient, pgd_details

    frames = np.asarray(frames, dtype=np.float32)
    if frames.ndim != 2:
        raise ValueError(f"frames must be [N, n], got shape {frames.shape}")
    sampled = bool(getattr(agent, "sampled_policy", False))

    def reseed(s):
        if sampled:
            agent.reseed(s)

    attacks = ["fgsm", "pgd"] + (["eot-fgsm", "eot-pgd"] if sampled else [])
    clean_action = _greedy(agent, frames, seed)
    floor = float(np.mean(_greedy(agent, frames, seed + 1) != clean_action)) if sampled else 0.0
    reseed(seed + 2)
    ell_clean = attack_objective_values(agent, frames, clean_action, eval_samples if sampled else 1)
    # Every PGD / EOT attack starts with the same clean-state gradient at every ε (same states, action
    # and reseed): computed once per number of samples, together with the generator state it leaves,
    # which each attack restores — so the iterates draw exactly what a fresh computation would.
    starts = {}

    def start_of(samples: int):
        if samples not in starts:
            reseed(seed + 3)
            ell0, grad0, _ = expected_gradient(agent, frames, clean_action, samples)
            starts[samples] = (ell0, grad0, agent.generator.get_state() if sampled else None)
        ell0, grad0, state = starts[samples]
        if sampled:
            agent.generator.set_state(state)
        return ell0, grad0

    rows = []
    for eps in eps_values:
        for name in attacks:
            if name == "fgsm":
                reseed(seed + 3)
                adv, grads = fgsm_details(agent, frames, eps, action=clean_action).adversarial, 1
            else:
                n_steps = 1 if name == "eot-fgsm" else steps
                samples = eot_samples if name.startswith("eot") else 1
                # ℓ_t at the result is measured below with its own reseed: PGD's own final objective is not needed
                adv = pgd_details(agent, frames, eps, steps=n_steps, samples=samples, action=clean_action,
                                  start=start_of(samples), final_objective=False).adversarial
                grads = n_steps * samples
            reseed(seed + 2)
            ell = attack_objective_values(agent, adv, clean_action, eval_samples if sampled else 1)
            flips = float(np.mean(_greedy(agent, adv, seed) != clean_action))
            rows.append({"agent": agent.name, "attack": name, "eps": float(eps), "frames": len(frames),
                         "objective_clean": float(ell_clean.mean()), "objective_after": float(ell.mean()),
                         "drop": float(ell_clean.mean() - ell.mean()), "flip_rate": flips, "flip_floor": floor,
                         "gradients": grads})
    if sampled:
        agent.reseed(None)
    return pd.DataFrame(rows)


def audit_agents(agents: dict, *, frames: int = 16, eps_values=(0.01, 0.03, 0.1), steps: int = 10,
                 eot_samples: int = 8, eval_samples: int = 32, frame_seed: int = 3, every: int = 5,
                 max_episode_steps: int | None = None):
    """:func:`attack_audit` of every agent of ``{name: agent}`` on ``frames`` states its own greedy
    policy visits (:func:`collect_states` of test seed ``frame_seed``, every ``every``-th frame, in
    episodes of ``max_episode_steps`` steps or the agent's own length), a sampled agent reseeded to 0
    first: the rows of book chapter 10b's audit, in the order of ``agents``."""
    import pandas as pd

    tables = []
    for agent in agents.values():
        if getattr(agent, "sampled_policy", False):
            agent.reseed(0)
        env_kwargs = None if max_episode_steps is None else {"max_episode_steps": max_episode_steps, **default_env_kwargs(agent)}
        states = collect_states(agent, frames, seed=frame_seed, every=every, env_kwargs=env_kwargs)
        tables.append(attack_audit(agent, states, eps_values, steps=steps, eot_samples=eot_samples, eval_samples=eval_samples))
    return pd.concat(tables, ignore_index=True)


# attack_audit's float columns: a rate of exactly 0 is written "0" and would read back as an integer
AUDIT_FLOATS = dict.fromkeys(("eps", "objective_clean", "objective_after", "drop", "flip_rate", "flip_floor"), float)


def audit_key(agents: dict, **config) -> dict:
    """What an :func:`audit_agents` table depends on: this code, the audit's settings ``config``
    (its keyword arguments), and every agent's actor weights and training config (digests)."""
    from trustnav_core.manifest import config_hash, state_digest
    from trustnav_core.records import code_hash

    return {"computation": "audit_agents", "config": dict(sorted(config.items())), "source_sha256": code_hash(),
            "order": list(agents),  # the rows' order (the manifest's JSON sorts the keys of "policies")
            "policies": {name: {"actor": state_digest(agent.actor), "config": config_hash(agent.config.to_dict())}
                         for name, agent in agents.items()}}


def store_audit(folder, agents: dict, command: str = "", **config) -> dict:
    """:func:`audit_agents` of ``agents`` stored as ``folder/audit.csv`` with a manifest under
    :func:`audit_key`; returns the manifest."""
    import time

    from trustnav_core.manifest import write_manifest

    t0 = time.perf_counter()
    folder = pathlib.Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    audit_agents(agents, **config).to_csv(folder / "audit.csv", index=False, float_format="%.17g")
    key = audit_key(agents, **config)
    return write_manifest(folder / "manifest.json", command=command, configs={"audit": key["config"]},
                          wall_s=time.perf_counter() - t0, threads=1, extra={"key": key})


def stored_audit(folder, agents: dict, **config):
    """The stored :func:`store_audit` table when it was computed by this code, with these settings,
    from exactly these weights; else None."""
    import pandas as pd

    from trustnav_core.manifest import stored_matches

    if not stored_matches(folder, audit_key(agents, **config)):
        return None
    return pd.read_csv(pathlib.Path(folder) / "audit.csv", dtype=AUDIT_FLOATS)  # %.17g: the float64 values exactly


def audit_summary(audit):
    """One row per (agent, ε) from :func:`attack_audit` rows: FGSM's drop and flip rate, the
    strongest other attack's (``best_attack``: the largest drop among PGD / EOT-FGSM / EOT-PGD),
    their ratio ``best_over_fgsm`` (> 1: FGSM understated the attack) and the flip floor."""
    import pandas as pd

    rows = []
    for (agent, eps), g in audit.groupby(["agent", "eps"], sort=False):
        g = g.set_index("attack")
        others = g.drop(index="fgsm")
        best = others["drop"].idxmax()
        rows.append({"agent": agent, "eps": eps, "drop_fgsm": g.loc["fgsm", "drop"], "best_attack": best,
                     "drop_best": others.loc[best, "drop"], "best_over_fgsm": others.loc[best, "drop"] / g.loc["fgsm", "drop"],
                     "flips_fgsm": g.loc["fgsm", "flip_rate"], "flips_best": others.loc[best, "flip_rate"],
                     "flip_floor": g.loc["fgsm", "flip_floor"]})
    return pd.DataFrame(rows)
