"""TorchScript export of a policy for deployment: ``forward(obs [B, 363]) -> (mean [B, 3], cov [B, 3, 3])``.

Book chapter 10b, "Deployment". The exported file runs without this library (``torch.jit.load``
in Python, or ``torch::jit::load`` in C++ on the robot) and gives what the agent's
:meth:`~trustnav_core.agents.Agent.action_distribution` gives: the mean action probabilities μ_a
and their covariance Σ_a — the propagated moments (Eq. 5–8) for Trust-Nav, zeros for Det-Nav, the
k-sample estimate for the sampling baselines (their weight/dropout draws are in the graph and use
torch's global generator: seed it with ``torch.manual_seed`` for repeatable outputs). The greedy
action is ``mean.argmax(-1)`` and the paper's self-assessment signal ``tr Σ_a`` is
``cov.diagonal(dim1=-2, dim2=-1).sum(-1)``.

How: the agent's policy forward (observation split, scan rotation and transform, the moment
network) is *traced* on a probe batch — its only data-dependent Python branches are input checks,
which hold for every valid input, and the batch size stays symbolic — and wrapped in a small
*scripted* module that checks the input shape and casts to float32. After saving, the file is
loaded back and compared with the agent on probe batches of two sizes; a mismatch raises.
The agent's name, preset and config travel in the file as ``trustnav.json`` (an extra file).
"""

from __future__ import annotations

import json
import pathlib
import warnings
from typing import Tuple

import torch

from trustnav_core.agents.base import Agent
from trustnav_core.agents.networks import N_ACTIONS, OBS_DIM

__all__ = ["export_torchscript", "load_exported", "exported_metadata", "ExportError", "EXTRA_FILE"]

EXTRA_FILE = "trustnav.json"  # metadata inside the TorchScript archive
PROBE_SEED = 1234  # seed of the probe batches used to trace and to verify
RTOL, ATOL = 1e-5, 1e-6  # float32 agreement demanded of the exported module (same ops, same order)


class ExportError(RuntimeError):
    """The exported module does not reproduce the agent's action distribution."""


class _PolicyForward(torch.nn.Module):
    """The agent's policy forward as a module of tensors (traced)."""

    def __init__(self, agent):
        super().__init__()
        self.actor = agent.actor  # registered, so its parameters become the module's constants
        self._agent = [agent]  # not a submodule (the critic is not exported)

    def forward(self, obs: torch.Tensor):
        g = self._agent[0].policy(obs)
        return g.mean, g.cov


class _CheckedPolicy(torch.nn.Module):
    """Scripted shell: validates ``obs [B, OBS_DIM]``, casts to float32, calls the traced forward."""

    def __init__(self, inner):
        super().__init__()
        self.inner = inner
        self.obs_dim = OBS_DIM  # an int attribute: TorchScript keeps it in the module

    def forward(self, obs: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor]:
        if obs.dim() != 2 or obs.size(1) != self.obs_dim:
            raise ValueError("obs must have shape [B, {}] (the normalised LiDAR ranges, then the normalised pose)"
                             .format(self.obs_dim))
        return self.inner(obs.to(torch.float32))


def _probe(batch: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(PROBE_SEED + batch)
    return torch.rand(batch, OBS_DIM, generator=g)


def _sampled(agent) -> bool:
    return bool(getattr(agent, "sampled_policy", False))


def _seeded(forward, obs: torch.Tensor, agent, seed: int):
    """``forward(obs)`` without gradients, torch's generator seeded with ``seed`` first for a sampled policy."""
    if _sampled(agent):
        torch.manual_seed(seed)
    with torch.no_grad():
        return forward(obs)


def export_torchscript(agent, path, *, verify: bool = True) -> pathlib.Path:
    """Write ``agent``'s policy as TorchScript to ``path``; returns the path.

    The module's ``forward(obs [B, 363] float) -> (mean [B, 3], cov [B, 3, 3])`` (float32,
    probabilities and probability²) equals ``agent.action_distribution(obs)`` to float32 rounding
    (``verify=True`` checks it on reloaded probe batches of 1 and 5 states, and raises
    :class:`ExportError` otherwise). Works for every agent of
    :data:`~trustnav_core.agents.AGENTS`; the agent is put in eval mode, parameters frozen.
    """
    if not isinstance(agent, Agent):
        raise TypeError(f"agent must be a trustnav Agent (from make_agent / load_agent), got {type(agent).__name__}")
    path = pathlib.Path(path)
    if path.is_dir():
        raise IsADirectoryError(f"{path} is a directory; give a file name such as policy.pt")
    path.parent.mkdir(parents=True, exist_ok=True)
    agent.parameters_frozen()
    if _sampled(agent) and getattr(agent, "generator", None) is not None:
        agent.reseed(None)  # the exported graph draws from torch's global generator, not a baked-in one
    inner = _PolicyForward(agent).eval()
    with warnings.catch_warnings():
        # TracerWarning: the shape checks inside the layers (true for every valid input);
        # FutureWarning/DeprecationWarning: torch.jit.trace is deprecated in favour of torch.export,
        # but TorchScript is what C++ deployment (torch::jit::load) reads today.
        warnings.simplefilter("ignore")
        if _sampled(agent):
            torch.manual_seed(PROBE_SEED)
        traced = torch.jit.trace(inner, _probe(4), check_trace=False)
        module = torch.jit.script(_CheckedPolicy(traced))
    meta = {"format": "trustnav-policy", "agent": agent.name, "obs_dim": OBS_DIM, "n_actions": N_ACTIONS,
            "outputs": ["mean [B, 3] action probabilities", "cov [B, 3, 3] their covariance"],
            "sampled": _sampled(agent), "config": agent.config.to_dict()}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.jit.save(module, str(path), _extra_files={EXTRA_FILE: json.dumps(meta, sort_keys=True)})
    if verify:
        loaded = load_exported(path)
        for batch in (1, 5):
            obs = _probe(batch)
            mean, cov = _seeded(loaded, obs, agent, PROBE_SEED + batch)
            ref = _seeded(agent.action_distribution, obs, agent, PROBE_SEED + batch)
            ref_mean, ref_cov = ref.mean, ref.cov
            if mean.shape != (batch, N_ACTIONS) or cov.shape != (batch, N_ACTIONS, N_ACTIONS):
                raise ExportError(f"exported module returned shapes {tuple(mean.shape)}, {tuple(cov.shape)}")
            if not (torch.allclose(mean, ref_mean, rtol=RTOL, atol=ATOL) and torch.allclose(cov, ref_cov, rtol=RTOL, atol=ATOL)):
                raise ExportError(f"exported module disagrees with {agent.name}.action_distribution: max |Δmean| = "
                                  f"{(mean - ref_mean).abs().max():.3g}, max |Δcov| = {(cov - ref_cov).abs().max():.3g}")
    return path


def load_exported(path) -> torch.jit.ScriptModule:
    """``torch.jit.load(path)`` (CPU); the module's forward is described in :func:`export_torchscript`."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no exported policy at {path}")
    return _jit_load(path)


def _jit_load(path, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # TorchScript is deprecated in Python, not in C++
        return torch.jit.load(str(path), map_location="cpu", **kwargs)


def exported_metadata(path) -> dict:
    """The ``trustnav.json`` metadata of an exported policy (agent, config, output description)."""
    files = {EXTRA_FILE: ""}
    _jit_load(path, _extra_files=files)
    if not files[EXTRA_FILE]:
        raise ValueError(f"{path} has no {EXTRA_FILE}: not exported by trustnav")
    return json.loads(files[EXTRA_FILE])
