"""Trust-Nav and Det-Nav: the variational actor-critic of Algorithm 1 and its deterministic twin.

Book chapter 7. Modules (one concept each):

- :mod:`.networks`     policy / value networks on ``build_policy`` (§4.1), initialisation
- :mod:`.losses`       Eq. 9 (δ), 14 (actor objective), 15 (critic loss), 16 (ℓ_t), λ-advantages
- :mod:`.exploration`  Algorithm 1 step 7 (Gaussian sample → argmax), ε-greedy with decay 0.999
- :mod:`.buffers`      the on-policy RolloutBuffer and the replay memory of Table 1
- :mod:`.learner`      the update, Algorithm 1 steps 9–13
- :mod:`.presets`      :class:`TrainConfig`, presets ``smoke`` / ``teaching`` / ``paper`` (Table 1)
- :mod:`.trust_nav`, :mod:`.det_nav`   the two agents (API in :mod:`.base`)
- :mod:`.bbb`, :mod:`.mc_dropout`, :mod:`.sampling`   the sampling baselines (chapter 10b)
- :mod:`.training`     the loop (Algorithm 1) on the lockstep runtime, :func:`train`, :func:`validate`
- :mod:`.runfiles`     what a run directory holds (metrics, validation, checkpoint, best snapshot)
- :mod:`.checkpoint`   atomic, ``weights_only``-loadable checkpoints, :func:`load_agent`
- :mod:`.sb3`          PPO and DQN from stable-baselines3 behind the evaluation API (context, chapter 10b)
- :mod:`.export`       :func:`export_torchscript` — TorchScript policy (mean, cov) for deployment
- :mod:`.cli`          ``trustnav train …`` and ``trustnav export …``

Names are imported lazily, so ``trustnav --help`` does not import torch.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "TrainConfig": "presets", "PRESETS": "presets", "AGENTS": "presets", "get_preset": "presets",
    "TrustNavAgent": "trust_nav", "DetNavAgent": "det_nav", "Agent": "base",
    "BBBAgent": "bbb", "MCDropoutAgent": "mc_dropout", "BASELINE_OF": "presets",
    "train": "training", "TrainResult": "training", "validate": "training",
    "read_metrics": "runfiles", "read_validation": "runfiles", "METRIC_COLUMNS": "runfiles",
    "Learner": "learner", "Batch": "learner", "RolloutBuffer": "buffers", "ReplayMemory": "buffers",
    "load_agent": "checkpoint", "make_agent": "checkpoint", "load_checkpoint": "checkpoint",
    "CheckpointError": "checkpoint",
    "RandomAgent": "random_agent",
    "SB3Agent": "sb3", "train_sb3": "sb3", "load_sb3": "sb3", "SB3_ALGOS": "sb3",
    "export_torchscript": "export", "load_exported": "export", "exported_metadata": "export", "ExportError": "export",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + __all__)
