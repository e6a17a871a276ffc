"""Registers the gymnasium environment ids of :mod:`trustnav_core.world`.

Each id is listed in ``ENV_IDS`` as ``id -> (entry point, kwargs)``. Entry points are strings so
that ``import trustnav_core`` stays cheap; gymnasium imports the world only on ``gymnasium.make``.
"""

from __future__ import annotations

import gymnasium

# id -> (entry point, default kwargs). Filled in by the world issue; keep ids stable.
ENV_IDS: dict[str, tuple[str, dict]] = {}


def register_all() -> None:
    for env_id, (entry_point, kwargs) in ENV_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry_point, kwargs=dict(kwargs), max_episode_steps=1500)


register_all()
