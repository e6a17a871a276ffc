"""The robustness sweep's decider: greedy episodes under a perturbation, on the lockstep runtime.

Book chapter 9. :func:`evaluate_lockstep` runs the episodes of one condition (or of many: one
perturbation per episode) side by side on :func:`~trustnav_core.runtime.run_episodes`: at every
step one batched call perturbs the live observations (each episode with its own generator: its
noise draws do not depend on the episodes beside it), one batched forward picks the greedy actions
on what the agent saw. Episode k is episode k of stream ``"test"`` of ``seed`` (test start poses),
the same episode :func:`~trustnav_core.experiments.evaluate.evaluate_agent` runs.

Per episode it returns :data:`LOCKSTEP_KEYS`: the runtime's episode keys, ``perturbation``,
``level``, and the means over the episode's frames of the per-frame readings of :func:`policy_readings`
at what the agent saw — ``mean_action_variance`` (tr Σ_a [prob²]), ``mean_logit_variance`` (tr Σ_z
[logit²]; NaN where the policy propagates no logit moments), ``mean_entropy`` (H(μ_a) [nats]) —,
``mean_snr_db`` (Eq. 20 per frame with the perturbation actually applied; NaN unperturbed),
``mean_snr_db_nominal`` (the same with the unclipped σn or ε·sign ∇ℓ) and ``action_flip_fraction``
(attacks: share of frames where the attacked action differs from the clean greedy one; NaN
otherwise). With ``trace``, an episode's row also carries its per-frame readings (``frames``, for
the warning analysis of :mod:`~trustnav_core.experiments.uncertainty`). :func:`collect_states`
gathers clean states the greedy policy visits (chapter 8's checks).
"""

from __future__ import annotations

import numpy as np

from trustnav_core.attacks.transforms import Perturbation, apply_perturbations
from trustnav_core.experiments.evaluate import EPISODE_KEYS, default_env_kwargs, MAX_SLOTS
from trustnav_core.runtime import Decision, LockstepEnvs, episode_specs, greedy_decider, run_episodes
from trustnav_core.runtime.vector import make_env

__all__ = ["evaluate_lockstep", "collect_states", "policy_moments", "policy_readings", "perturbing_decider", "FRAME_COLUMNS",
           "LOCKSTEP_KEYS", "TRACE_SCORES"]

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
