"""The lockstep runtime: many episodes side by side, one batched policy forward per step.

Book chapter 7. It sits between the world and everything that drives it — training rollouts,
validation, greedy evaluation, the robustness sweep, state collection, the benchmarks — so that
all of them run the same loop (and ``agents/`` and ``experiments/`` share it without importing
each other). One concept per module:

- :mod:`.seeding`   the one seeding scheme: episode ``k`` of a stream has its own env seed and its
                    own numpy generator, derived from (run seed, stream, k)
- :mod:`.vector`    :class:`LockstepEnvs`, N gymnasium envs stepped together (gymnasium's vector
                    conventions: batched arrays in and out, an episode ending is reset at once)
- :mod:`.episodes`  :func:`run_episodes`, the episode loop with its per-step hooks, and
                    :class:`EpisodeStats`, the one place episode statistics are totted up
"""

from trustnav_core.runtime.episodes import (EPISODE_KEYS, Decision, EpisodeRunner, EpisodeStats, Step, greedy_decider,
                                            run_episodes)
from trustnav_core.runtime.seeding import STREAMS, EpisodeSpec, episode_seed, episode_specs
from trustnav_core.runtime.vector import LockstepEnvs

__all__ = ["EPISODE_KEYS", "Decision", "EpisodeRunner", "EpisodeSpec", "EpisodeStats", "Step", "LockstepEnvs", "STREAMS", "episode_seed",
           "episode_specs", "greedy_decider", "run_episodes"]
