"""Registers the gymnasium environment ids of :mod:`trustnav_core.world`.

Each id is listed in ``ENV_IDS`` as ``id -> (entry point, kwargs)``. Entry points are strings so
that ``import trustnav_core`` stays cheap; gymnasium imports the world only on ``gymnasium.make``.
"""

from __future__ import annotations

import gymnasium

# id -> (entry point, default kwargs). Keep ids stable: the agents and experiments use them.
_ENTRY = "trustnav_core.world.env:TurtleBotEnv"
ENV_IDS: dict[str, tuple[str, dict]] = {
    "trustnav/TurtleBot-v0": (_ENTRY, {"map": "circuit"}),  # the default map
    "trustnav/TurtleBotCircuit-v0": (_ENTRY, {"map": "circuit"}),
    "trustnav/TurtleBotMaze-v0": (_ENTRY, {"map": "maze"}),
    "trustnav/TurtleBotRoom-v0": (_ENTRY, {"map": "room"}),
}


def register_all() -> None:
    for env_id, (entry_point, kwargs) in ENV_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry_point, kwargs=dict(kwargs), max_episode_steps=1500)


register_all()
