"""The agents this project knows — the one list (importable without torch).

Every place that needs agent names (CLI choices, presets, checkpoints, the sweep, tables,
benchmarks) reads :data:`REGISTRY`; adding an agent means adding one :class:`AgentSpec` here and
its class. Book chapters 7 (Trust-Nav, Det-Nav) and 10b (the sampling baselines).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass

__all__ = ["AgentSpec", "REGISTRY", "AGENT_NAMES", "PAPER_AGENTS", "BASELINE_OF", "RECIPE_OF", "agent_spec", "agent_class",
           "label"]


@dataclass(frozen=True)
class AgentSpec:
    """One agent kind.

    ``samples``: the agent whose model a sampling baseline samples (it takes that agent's preset
    values); ``cost``: how a decision is computed — ``"moments"`` (one moment-propagating forward),
    ``"point"`` (one deterministic forward) or ``"sampled"`` (``mc_samples`` forwards);
    ``sampled``: the policy's forward is random (attacks need EOT); ``variational``: Gaussian
    weights with a KL term (Eq. 4) in the objective; ``paper``: one of the paper's two agents;
    ``recipe``: the agent whose preset values (learning rates, entropy bonus) it trains with, when
    they are not its own (the sampling baselines take their model's, the control arm Trust-Nav's).
    """

    name: str
    label: str
    module: str
    cls: str
    cost: str
    sampled: bool = False
    variational: bool = False
    samples: str | None = None
    paper: bool = False
    recipe: str | None = None


REGISTRY: dict[str, AgentSpec] = {s.name: s for s in (
    AgentSpec("trust-nav", "Trust-Nav", "trustnav_core.agents.trust_nav", "TrustNavAgent", "moments",
              variational=True, paper=True),
    AgentSpec("det-nav", "Det-Nav", "trustnav_core.agents.det_nav", "DetNavAgent", "point", paper=True),
    AgentSpec("bbb", "BBB", "trustnav_core.agents.bbb", "BBBAgent", "sampled", sampled=True,
              variational=True, samples="trust-nav", recipe="trust-nav"),
    AgentSpec("mc-dropout", "MC dropout", "trustnav_core.agents.mc_dropout", "MCDropoutAgent", "sampled",
              sampled=True, samples="det-nav", recipe="det-nav"),
    # the control arm of chapter 9: point weights, everything else Trust-Nav's
    AgentSpec("det-nav-gauss", "Det-Nav, Gaussian ℓ (control)", "trustnav_core.agents.det_nav",
              "GaussianLikelihoodDetNav", "point", recipe="trust-nav"),
)}

AGENT_NAMES: tuple[str, ...] = tuple(REGISTRY)
PAPER_AGENTS: tuple[str, ...] = tuple(n for n, s in REGISTRY.items() if s.paper)
BASELINE_OF: dict[str, str] = {n: s.samples for n, s in REGISTRY.items() if s.samples}
RECIPE_OF: dict[str, str] = {n: s.recipe for n, s in REGISTRY.items() if s.recipe}


def agent_spec(name: str) -> AgentSpec:
    """The :class:`AgentSpec` of ``name``; a clear error for an unknown one."""
    try:
        return REGISTRY[name]
    except KeyError:
        raise ValueError(f"unknown agent {name!r}; choose one of {AGENT_NAMES}") from None


def agent_class(name: str) -> type:
    """The agent class of ``name`` (imports torch)."""
    spec = agent_spec(name)
    return getattr(importlib.import_module(spec.module), spec.cls)


def label(name: str) -> str:
    """The display name of ``name`` ("Trust-Nav", …); unknown names are returned as they are."""
    return REGISTRY[name].label if name in REGISTRY else name
