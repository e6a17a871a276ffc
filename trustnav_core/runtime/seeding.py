"""One seeding scheme for every episode the project runs (book chapter 7, "Seeds").

Episode ``k`` of stream ``s`` under run seed ``S`` gets

- an **env seed** for ``env.reset(seed=...)`` (start pose, initial EKF error, sensor noise), and
- its own **numpy generator** for everything the caller draws during it (ε coins and action
  samples in training, Gaussian noise in the robustness study),

both from ``numpy.random.SeedSequence([S, s, k, ·])``. Nothing depends on which env slot the
episode ran in or on which other episodes ran beside it, so any episode can be replayed alone —
up to the float32 round-off of a batched policy forward, which depends on the batch size (and can,
rarely, flip a near-tie greedy action): the same episodes in the same batches reproduce bit for bit.
The stream also picks the episode's **start-pose split** (``reset(options={"start_split": ...})``,
disjoint sets of start positions): training episodes start from training positions, validation
(model selection) and test (competence, robustness) episodes from positions never trained on.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["STREAMS", "EpisodeSpec", "episode_seed", "episode_specs"]

# stream name -> (SeedSequence key, start-pose split of the env)
STREAMS = {"train": (0, "train"), "validation": (1, "validation"), "test": (2, "test")}


def episode_seed(seed: int, stream: str, k: int) -> tuple[int, np.random.Generator]:
    """``(env reset seed, numpy generator)`` of episode ``k`` of ``stream`` under run seed ``seed``."""
    if stream not in STREAMS:
        raise ValueError(f"stream must be one of {sorted(STREAMS)}, got {stream!r}")
    for name, v in (("seed", seed), ("k", k)):
        if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 0:
            raise ValueError(f"{name} must be a non-negative int, got {v!r}")
    key = STREAMS[stream][0]
    env_seed = int(np.random.SeedSequence([int(seed), key, int(k), 0]).generate_state(1)[0])
    return env_seed, np.random.default_rng(np.random.SeedSequence([int(seed), key, int(k), 1]))


@dataclass
class EpisodeSpec:
    """What one episode needs before it starts: its identity, its seeds, and a caller's tag.

    ``tag`` travels to the episode's result untouched (the robustness sweep puts the perturbation
    there); ``options`` are extra ``reset`` options.
    """

    k: int
    stream: str
    env_seed: int
    rng: np.random.Generator
    tag: object = None
    options: dict = field(default_factory=dict)

    @property
    def reset_options(self) -> dict:
        return {"start_split": STREAMS[self.stream][1], **self.options}


def episode_specs(seed: int, stream: str, ks, tags=None) -> list[EpisodeSpec]:
    """:class:`EpisodeSpec` of the episodes ``ks`` (an int n: episodes 0…n−1) of ``stream``."""
    ks = list(range(int(ks))) if isinstance(ks, (int, np.integer)) else [int(k) for k in ks]
    tags = [None] * len(ks) if tags is None else list(tags)
    if len(tags) != len(ks):
        raise ValueError(f"{len(tags)} tags for {len(ks)} episodes")
    return [EpisodeSpec(k, stream, *episode_seed(seed, stream, k), tag=t) for k, t in zip(ks, tags)]
