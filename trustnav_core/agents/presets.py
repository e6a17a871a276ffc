"""Training configurations: every hyperparameter named, three presets (book chapter 7, "Presets").

A :class:`TrainConfig` holds everything a run needs; ``config.json`` of a run is its
:meth:`TrainConfig.to_dict`. :func:`get_preset` returns the config of a preset for one agent:

- ``paper`` — Table 1 *exactly*: η = 2·10⁻⁴ (Trust-Nav) / 10⁻³ (Det-Nav) for both networks, batch
  16, γ = 0.95, replay memory 100,000, 1,500 steps per episode, 200 episodes, ε-decay 0.999. How
  a replay memory and batch 16 enter an actor-critic (Algorithm 1 updates once per step on the
  transition it just saw) is our reading, stated in chapter 7: after every step, one critic and one
  actor update on 16 transitions drawn uniformly from the memory, with δ recomputed by the current
  critic and ℓ by the current policy. That is *off-policy without importance weights*. Everything
  Table 1 does not fix (ζ, β, c, r, ε floor …) is our choice, documented field by field below.
- ``teaching`` — both agents learn to drive the circuit in minutes on two CPU cores. It departs
  from ``paper`` where the paper's setting does not learn in that budget (chapter 7 measures
  each departure): on-policy rollouts instead of replay, λ-returns (the "multi-step" extension
  §3.3 mentions), standardised advantages, gradient clipping, an entropy bonus, reward scaling.
- ``smoke`` — seconds, for the tests: a few short episodes exercising every code path.

Per-agent values (learning rates) are resolved by :func:`get_preset`; a config is for one agent.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field, fields

__all__ = ["TrainConfig", "PRESETS", "AGENTS", "BASELINE_OF", "MOMENT_RULES", "get_preset", "parse_overrides", "require_int"]

from trustnav_core.registry import AGENT_NAMES as AGENTS, BASELINE_OF, RECIPE_OF  # noqa: E402  (the one list of agents)
from trustnav_core.runtime.episodes import MIN_DISTANCE_M  # noqa: E402  (what a driving episode covers)
# The sampling baselines (book chapter 10b) take their per-agent preset values from the agent they
# are the sampled counterpart of: Bayes-by-backprop is Trust-Nav's model sampled instead of
# propagated, MC dropout is Det-Nav's network with dropout. The control arm of chapter 9
# (det-nav-gauss) takes Trust-Nav's: the registry's ``recipe``.
MOMENT_RULES = ("taylor", "unscented", "exact-relu")  # Trust-Nav's activation moment rule (chapter 10)
ACTIVATIONS = ("elu", "relu")  # the agents' hidden activations, names in moments.activations.ACTIVATIONS (not imported: it needs torch)
PRESET_NAMES = ("smoke", "teaching", "paper")
# the values each string field may take (TrainConfig's documentation says what they mean)
CHOICES = {
    "agent": AGENTS, "fd_cov": ("pose", "full"), "bonus": ("d_opt", "info_gain"),
    "epsilon_schedule": ("step", "episode"), "likelihood_target": ("executed", "sampled"),
    "action_rule": ("argmax", "categorical"), "critic_gradient": ("semi", "residual"), "trunk_cov": ("diag", "channel"),
    "init": ("orthogonal", "default"), "advantage_norm": ("none", "batch", "running"),
    "scan_transform": ("linear", "inverse"), "moment_rule": MOMENT_RULES, "activation": ACTIVATIONS,
    "select_on": ("reward", "driving"),  # the validation score that keeps best.pt
}


@dataclass(frozen=True)
class TrainConfig:
    """All hyperparameters of one training run (one agent).

    Units: rewards in Eq. 10 units (before ``reward_scale``), steps are env steps (0.2 s each).
    """

    agent: str = "trust-nav"  # "trust-nav" | "det-nav"
    preset: str = "custom"  # the preset this config came from (informational)
    # --- environment (§4.1, Eq. 10)
    env_id: str = "trustnav/TurtleBot-v0"
    zeta: float = 1e-6  # ζ of Eq. 10 [units of f_D]; 1e-6 keeps the bonus < 0.1 so spinning is never paid
    fd_cov: str = "pose"  # which EKF covariance feeds f_D ("pose" | "full")
    bonus: str = "d_opt"  # the exploration bonus: Eq. 10's tanh(ζ/f_D) ("d_opt") or ζ·IG_t ("info_gain", chapter 7c)
    # --- schedule (Algorithm 1 inputs K, T)
    episodes: int = 200  # K: training episodes (upper bound when total_steps is set)
    max_steps: int = 1500  # T: steps per episode (truncation, bootstrapped)
    total_steps: int = 0  # stop after the episode in which this many env steps were reached (0 = no limit)
    # --- TD / actor-critic (Eq. 9, 14, 15)
    gamma: float = 0.95  # γ, discount factor
    gae_lambda: float = 0.0  # λ of the λ-return; 0 = the one-step δ of Eq. 9 (§3.3 "can be expanded to multi-step")
    lr_actor: float = 2e-4  # η of the policy network
    lr_critic: float = 2e-4  # η of the value network (Table 1 gives one η per agent)
    adam_eps: float = 1e-8  # Adam's ε
    lr_anneal: bool = False  # decay both η linearly to 0 at total_steps (needs total_steps > 0)
    reward_scale: float = 1.0  # rewards are multiplied by this before δ is formed
    advantage_norm: str = "none"  # "none" | "batch" (standardise per batch) | "running" (centre per batch,
    #                               divide by a running RMS over updates, decay advantage_decay)
    advantage_decay: float = 0.99  # EMA decay of the running advantage variance (advantage_norm="running")
    grad_clip: float = 0.0  # max global gradient norm per network (0 = off)
    entropy_coef: float = 0.0  # bonus on the entropy of the mean action probabilities μ_a
    entropy_anneal: bool = False  # decay entropy_coef linearly to 0 at total_steps (a decisive final policy)
    critic_gradient: str = "semi"  # "semi": target r + γV(s') held fixed (TD(0)); "residual": Eq. 18 literally
    # --- how transitions reach the update (Table 1: batch, replay memory)
    batch_size: int = 16  # transitions per update (replay mode)
    replay_capacity: int = 0  # transitions kept; 0 = on-policy rollouts, no replay
    num_envs: int = 1  # env slots stepped in lockstep, one batched forward per step (a slot restarts as soon as its episode ends)
    rollout_steps: int = 128  # on-policy mode: update every this many time steps, on each env's steps since then
    minibatch_size: int = 0  # on-policy mode: split each rollout into shuffled minibatches, one update each (0 = off)
    learning_starts: int = 16  # replay mode: first update once the memory holds this many transitions
    actor_starts: int = 0  # env steps before the first actor update (the critic learns from the start)
    # --- exploration (Algorithm 1 step 7 + ε-greedy, Table 1 "exploration decay rate")
    epsilon_start: float = 1.0  # ε at the first step
    epsilon_decay: float = 0.999  # ε ← max(ε_min, ε · decay) after every step / episode
    epsilon_min: float = 0.01  # floor of ε
    epsilon_schedule: str = "step"  # decay per "step" or per "episode"
    actor_on_policy: bool = False  # drop ε-greedy steps from the actor loss (the critic still learns from them)
    # --- Trust-Nav's variational policy (Eq. 4, 14, 16)
    beta: float = 0.0  # β, KL weight in Eq. 14
    prior_var: float = 1.0  # c, prior N(0, c I) of every weight
    init_var: float = 0.0  # initial weight variance σ_j; 0 = the layer default 0.01 / fan-in
    likelihood_noise: float = 0.2  # r: p(a | s, W) = N(a; f_W(s), r² I) (chapter 4); Σ_a + r²I in ℓ_t and sampling
    action_rule: str = "argmax"  # step 7: "argmax" of a ~ N(μ_a, Σ_a + r²I), or k ~ "categorical"(a), a ~ N(μ_a, Σ_a)
    likelihood_target: str = "executed"  # a_t in ℓ_t: "executed" one-hot or the "sampled" vector of step 7
    trunk_cov: str = "diag"  # covariance kept through the conv trunk ("diag" | "channel")
    # --- networks
    scan_shift: int = 180  # beams the LiDAR scan is rotated by before the conv trunk (heading in the middle)
    scan_transform: str = "linear"  # LiDAR features for the trunk: "linear" (range/3.5) or "inverse" (proximity)
    init: str = "orthogonal"  # weight-mean initialisation ("orthogonal" gains √2 / head, or torch "default")
    policy_head_gain: float = 0.01  # orthogonal gain of the policy's output layer (near-uniform start)
    value_head_gain: float = 1.0  # orthogonal gain of the value's output layer
    # --- validation: greedy episodes on held-out start poses; the best snapshot is kept as best.pt
    eval_every: int = 0  # env steps between validations (0 = off; the trained agent is then the last one)
    eval_episodes: int = 3  # greedy validation episodes per validation
    eval_max_steps: int = 300  # their length [steps]
    select_on: str = "reward"  # which validation keeps best.pt: "reward" (highest mean reward) or "driving"
    #                            (highest fraction of episodes that drive, no collision and >= 30 m; then the
    #                            reward); ties go to the later snapshot (chapter 7b, "Which snapshot?")
    tiebreak_episodes: int = 0  # with select_on="driving": at the end of training the snapshots tied at the top
    #                             (most of the eval_episodes driven) drive this many more validation episodes
    #                             (the next ones of the same stream), and best.pt is the one that drives most of
    #                             all, then rewards most, then the later (chapter 7b, "A larger validation sample")
    # --- bookkeeping
    checkpoint_every: int = 1  # save the checkpoint every this many updates (on-policy) / finished episodes (replay), and at the end
    # --- beyond the paper (book chapter 10b): sampling baselines, moment rules
    mc_samples: int = 10  # k: forward passes (weight draws / dropout masks) per action of "bbb" and "mc-dropout"
    dropout: float = 0.1  # "mc-dropout": drop probability after every hidden activation, in training and test
    moment_rule: str = "taylor"  # "trust-nav": moment rule of the activations ("taylor" = Eq. 8, "unscented", "exact-relu")
    activation: str = "elu"  # hidden activation of the policy ("relu" is needed by moment_rule="exact-relu")
    notes: str = field(default="", compare=False)

    # ------------------------------------------------------------------ validation
    def __post_init__(self) -> None:
        for name, choices in CHOICES.items():
            v = getattr(self, name)
            _check(v in choices, f"{name} must be one of {choices}, got {v!r}")
        for name in ("episodes", "max_steps", "batch_size", "rollout_steps", "checkpoint_every", "num_envs",
                     "eval_episodes", "eval_max_steps"):
            require_int(getattr(self, name), name, low=1)
        for name in ("total_steps", "replay_capacity", "learning_starts", "actor_starts", "minibatch_size", "eval_every",
                     "tiebreak_episodes"):
            require_int(getattr(self, name), name)
        _check(0.0 <= self.gamma < 1.0, f"gamma must lie in [0, 1), got {self.gamma!r}")
        _check(0.0 <= self.gae_lambda <= 1.0, f"gae_lambda must lie in [0, 1], got {self.gae_lambda!r}")
        for name in ("lr_actor", "lr_critic", "adam_eps", "reward_scale", "prior_var", "epsilon_decay"):
            v = getattr(self, name)
            _check(_finite(v) and v > 0, f"{name} must be a positive number, got {v!r}")
        for name in ("zeta", "grad_clip", "entropy_coef", "beta", "init_var", "likelihood_noise", "epsilon_min"):
            v = getattr(self, name)
            _check(_finite(v) and v >= 0, f"{name} must be a non-negative number, got {v!r}")
        _check(0.0 <= self.epsilon_start <= 1.0 and self.epsilon_min <= 1.0 and self.epsilon_decay <= 1.0,
               "epsilon_start and epsilon_min must lie in [0, 1] and epsilon_decay in (0, 1]")
        _check(0.0 < self.advantage_decay < 1.0, "advantage_decay must lie in (0, 1)")
        _check(isinstance(self.scan_shift, int) and 0 <= self.scan_shift < 360, "scan_shift must be an int in [0, 360)")
        if self.replay_capacity:
            _check(self.replay_capacity >= self.batch_size, "replay_capacity must be >= batch_size")
            _check(self.gae_lambda == 0.0, "gae_lambda > 0 needs on-policy rollouts (replay_capacity = 0)")
            _check(self.num_envs == 1, "the replay memory of Table 1 is filled by one env (num_envs = 1)")
        if self.lr_anneal or self.entropy_anneal:
            _check(self.total_steps > 0, "lr_anneal and entropy_anneal need a step budget (total_steps > 0)")
        if self.likelihood_target == "sampled":
            _check(self.agent == "trust-nav", "likelihood_target='sampled' applies to trust-nav only")
        _check(isinstance(self.mc_samples, int) and not isinstance(self.mc_samples, bool) and self.mc_samples >= 2,
               f"mc_samples must be an int >= 2 (a covariance needs two samples), got {self.mc_samples!r}")
        _check(_finite(self.dropout) and 0.0 < self.dropout < 1.0, f"dropout must lie in (0, 1), got {self.dropout!r}")
        if self.select_on == "driving":  # a validation episode too short to cover MIN_DISTANCE_M cannot drive
            from trustnav_core.world.robot import ACTIONS, DT  # pymunk, imported only for this check

            step_m = float(ACTIONS[0][0]) * DT  # forward speed x step length [m]
            need = math.ceil(MIN_DISTANCE_M / step_m)
            _check(self.eval_max_steps >= need,
                   f"select_on='driving' needs validation episodes of >= {need} steps ({MIN_DISTANCE_M:g} m at "
                   f"{step_m:.2f} m a step), got eval_max_steps={self.eval_max_steps}")
        _check(not self.tiebreak_episodes or self.select_on == "driving",
               "tiebreak_episodes breaks ties of select_on='driving': set select_on='driving' or tiebreak_episodes=0")
        _check(self.moment_rule != "exact-relu" or self.activation == "relu",
               "moment_rule='exact-relu' has closed forms for ReLU only: set activation='relu'")

    # ------------------------------------------------------------------ conversions
    @property
    def uses_replay(self) -> bool:
        return self.replay_capacity > 0

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "TrainConfig":
        if not isinstance(d, dict):
            raise TypeError(f"a config must be a dict, got {type(d).__name__}")
        return cls(**_known_keys(d))

    def replace(self, **changes) -> "TrainConfig":
        return dataclasses.replace(self, **_known_keys(changes))


def _known_keys(d: dict) -> dict:
    """``d`` itself, or ``ValueError`` naming its keys that are no :class:`TrainConfig` field."""
    known = {f.name for f in fields(TrainConfig)}
    unknown = sorted(set(d) - known)
    if unknown:
        raise ValueError(f"unknown config keys {unknown}; valid keys: {sorted(known)}")
    return d


def require_int(v, name: str, low: int = 0) -> int:
    """``v`` if it is an int (not a bool) >= ``low`` (0 or 1), else a ``ValueError`` naming ``name``."""
    if not (isinstance(v, int) and not isinstance(v, bool) and v >= low):
        raise ValueError(f"{name} must be a {'positive' if low else 'non-negative'} int, got {v!r}")
    return v


def _finite(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _check(ok: bool, message: str) -> None:
    if not ok:
        raise ValueError(message)


# ---------------------------------------------------------------------------------- presets
# Each preset: shared values, then per-agent values. Table 1 values are marked "Table 1".
PRESETS: dict[str, dict] = {
    "paper": {
        "shared": dict(
            episodes=200,  # Table 1: total number of episodes
            max_steps=1500,  # Table 1: episode size
            gamma=0.95,  # Table 1: discount factor
            batch_size=16,  # Table 1: batch size
            replay_capacity=100_000,  # Table 1: replay memory
            epsilon_decay=0.999,  # Table 1: exploration decay rate (per step: see chapter 7)
            epsilon_start=1.0, epsilon_min=0.01, epsilon_schedule="step",
            learning_starts=16, gae_lambda=0.0, reward_scale=1.0, advantage_norm="none", grad_clip=0.0,
            entropy_coef=0.0, zeta=1e-5,  # ζ ~ f_D of the pose block (chapter 6): an informative bonus
            beta=1.0 / 300_000,  # β = 1 / (K T): the KL of one ELBO over all 300,000 transitions, per transition
            init="orthogonal",
        ),
        "trust-nav": dict(lr_actor=2e-4, lr_critic=2e-4),  # Table 1: η = 0.0002
        "det-nav": dict(lr_actor=1e-3, lr_critic=1e-3),  # Table 1: η = 0.001
    },
    "teaching": {
        "shared": dict(
            # 81,920 env steps: at the smaller actor step below, runs were still improving at 40,960
            # (chapter 7b, "Evidence for the choices": the twenty gate seeds at both budgets)
            episodes=100_000, max_steps=500, total_steps=81_920,
            # 16 env slots in lockstep, an update every 32 lockstep steps on the 512 transitions,
            # in 4 shuffled minibatches of 128 (as many gradient steps per env step as one env
            # with 128-step rollouts had, on decorrelated samples)
            num_envs=16, rollout_steps=32, minibatch_size=128,
            gamma=0.95, gae_lambda=0.95, replay_capacity=0,
            epsilon_start=1.0, epsilon_decay=0.999, epsilon_min=0.05, epsilon_schedule="step",
            reward_scale=0.1, advantage_norm="running", grad_clip=0.5, entropy_coef=0.03,
            # ζ = 1e-7: the bonus stays ≤ 0.01 where f_D ≥ 1e-5, so turning on the spot costs ~0.09 per
            # step (with 1e-6 it was nearly free, and a pilot seed settled on it); chapter 7b
            zeta=1e-7,
            # β = 1/40,960: the KL weight of one ELBO over the 40,960 transitions the preset was first
            # tuned at; kept when the budget doubled (the gate that adopted 81,920 steps ran with it)
            lr_critic=1e-3, beta=1.0 / 40_960, init="orthogonal", action_rule="categorical",
            # early stopping on held-out start poses: the policy kept is the best validated snapshot,
            # validated on episodes as long as the criterion's (500-step ones saturated for policies
            # that crash within 1,500 steps: chapter 7b)
            eval_every=4_096, eval_episodes=6, eval_max_steps=1_500,
            # the snapshot kept is the one whose validation episodes most often *drive* (what the
            # competence criterion counts), then the highest reward; on fresh seeds 40-54 this rule
            # changed one run's snapshot of 30 and that run became competent (chapter 7b, "Which snapshot?")
            select_on="driving",
            # and the snapshots tied at its top drive 10 more validation episodes: six episodes cannot tell
            # 0.75 from 0.95 of the test episodes; on fresh seeds 60-79 this kept a competent snapshot in
            # 2 more Det-Nav runs of 20 and lost none, for ~8 % more wall time (chapter 7b)
            tiebreak_episodes=10,
        ),
        # Trust-Nav's δ·ℓ gradient is ~8× Det-Nav's δ·log π at the same advantages (the 1/r² of the
        # Gaussian ℓ), so after clipping the same bonus pulls ~8× less: a larger bonus (chapter 7).
        # η_actor = 1e-4 for both (3e-4 before): one update can no longer tip a driving policy into
        # driving straight into the next wall (chapter 7b's collapse figure)
        "trust-nav": dict(lr_actor=1e-4, entropy_coef=0.1),
        "det-nav": dict(lr_actor=1e-4),
    },
    "smoke": {
        "shared": dict(
            episodes=3, max_steps=40, total_steps=0, gamma=0.95, gae_lambda=0.95, rollout_steps=16,
            replay_capacity=0, epsilon_start=1.0, epsilon_decay=0.99, epsilon_min=0.05, reward_scale=0.1,
            advantage_norm="batch", grad_clip=0.5, entropy_coef=0.01, zeta=1e-6, lr_critic=1e-3, beta=1e-4,
        ),
        "trust-nav": dict(lr_actor=3e-4),
        "det-nav": dict(lr_actor=3e-4),
    },
}


def get_preset(name: str, agent: str) -> TrainConfig:
    """The :class:`TrainConfig` of preset ``name`` ("smoke" | "teaching" | "paper") for ``agent``."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}")
    if agent not in AGENTS:
        raise ValueError(f"unknown agent {agent!r}; choose one of {AGENTS}")
    spec = PRESETS[name]
    values = {**spec["shared"], **spec.get(agent, spec.get(RECIPE_OF.get(agent, agent), {}))}
    return TrainConfig(agent=agent, preset=name, **values)


def parse_overrides(items: list[str] | None) -> dict:
    """``["key=value", ...]`` (the CLI's ``--set``) → typed dict, validated against :class:`TrainConfig`."""
    out: dict = {}
    types = {f.name: f.type for f in fields(TrainConfig)}
    defaults = {f.name: f.default for f in fields(TrainConfig)}
    for item in items or []:
        if "=" not in item:
            raise ValueError(f"--set expects KEY=VALUE, got {item!r}")
        key, raw = item.split("=", 1)
        key = key.strip()
        if key not in types:
            raise ValueError(f"unknown config key {key!r} in --set; valid keys: {sorted(types)}")
        if key in ("agent", "preset"):
            raise ValueError(f"{key!r} is chosen by --agent/--preset, not --set")
        kind = type(defaults[key])
        try:
            if kind is bool:
                low = raw.strip().lower()
                if low not in ("true", "false", "1", "0", "yes", "no"):
                    raise ValueError
                value = low in ("true", "1", "yes")
            elif kind is int:
                value = int(float(raw)) if float(raw).is_integer() else int(raw)
            elif kind is float:
                value = float(raw)
            else:
                value = raw
        except ValueError:
            raise ValueError(f"--set {key}: cannot read {raw!r} as {kind.__name__}") from None
        out[key] = value
    return out
