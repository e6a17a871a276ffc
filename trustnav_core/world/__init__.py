"""The TurtleBot3 world: pymunk physics, LiDAR, odometry, maps, and the gymnasium env (paper §4.1).

One concept per module (book chapter 5):

- :mod:`~trustnav_core.world.robot`     TurtleBot3 Burger constants, actions, pymunk body and drive
- :mod:`~trustnav_core.world.geometry`  vectorised ray casts and clearances (and the pymunk cast)
- :mod:`~trustnav_core.world.lidar`     the LDS-01-like LiDAR
- :mod:`~trustnav_core.world.depth`     the depth-camera strip and its image (for Fig. 5)
- :mod:`~trustnav_core.world.sensors`   odometry noise and the landmark detector
- :mod:`~trustnav_core.world.maps`      circuit, maze and random room
- :mod:`~trustnav_core.world.reward`    Eq. 10
- :mod:`~trustnav_core.world.env`       :class:`TurtleBotEnv` (``trustnav/TurtleBot-v0`` …)
- :mod:`~trustnav_core.world.render`    ``rgb_array`` frames

The env ids are registered by ``import trustnav_core``; this package is imported only by
``gymnasium.make`` or by you.
"""

from trustnav_core.world.env import TurtleBotEnv
from trustnav_core.world.maps import MAPS, Map, make_map
from trustnav_core.world.reward import exploration_bonus, reward

__all__ = ["TurtleBotEnv", "MAPS", "Map", "make_map", "reward", "exploration_bonus"]
