"""The TurtleBot3 Burger: its size and speed limits, the three discrete actions, and its pymunk body.

Book chapter 5, "The robot". The robot is a disc of radius 0.105 m (the Burger's footprint) that
drives like a unicycle. It is a *dynamic* pymunk body pulled by a *kinematic* control body through
a pivot joint (translation) and a gear joint (rotation), as in pymunk's tank example: we set the
control body's velocity, the joints drag the robot along with bounded force, and the contact
solver keeps it out of walls. Setting the robot's own velocity every step instead would let it
tunnel through thin walls, because nothing would then resist the prescribed motion.

Actions (paper §4.1: "move forward, turn left, and turn right, with fixed linear and angular
velocities"), in :data:`ACTIONS` as (v [m/s], ω [rad/s]):

==========  ======  ==========  ==================================================================
action      v       ω           why
==========  ======  ==========  ==================================================================
0 forward   0.20    0           91 % of the Burger's 0.22 m/s limit
1 left      0.05    +1.0        gym-gazebo keeps a slow forward creep (0.05 m/s) while turning;
2 right     0.05    −1.0        ω = 1 rad/s (35 % of the 2.84 rad/s limit) turns 90° in 8 steps
==========  ======  ==========  ==================================================================

gym-gazebo's TurtleBot envs use (0.3, 0), (0.05, ±0.3) for the heavier TurtleBot2; we keep its
shape (slow creep while turning) inside the Burger's limits. One env step lasts ``DT`` = 0.2 s, one
revolution of the LDS-01 LiDAR (5 Hz), integrated in ``SUBSTEPS`` physics substeps.
"""

from __future__ import annotations

import math

import numpy as np
import pymunk

__all__ = [
    "RADIUS", "MAX_LINEAR", "MAX_ANGULAR", "MASS", "DT", "SUBSTEPS", "ACTIONS", "ACTION_NAMES",
    "Physics",
]

RADIUS = 0.105  # TurtleBot3 Burger footprint radius [m]
MAX_LINEAR = 0.22  # Burger maximum linear speed [m/s]
MAX_ANGULAR = 2.84  # Burger maximum angular speed [rad/s]
MASS = 1.0  # Burger mass [kg]
DT = 0.2  # env step = one LDS-01 revolution at 5 Hz [s]
SUBSTEPS = 4  # physics substeps per env step (1 cm of travel each at full speed, a tenth of the radius)
PULL_FORCE = 20.0  # pivot joint force limit: enough to reach 0.2 m/s in one substep [N]
PULL_TORQUE = 1.0  # gear joint torque limit [N m]
COLLISION_SLOP = 0.001  # allowed shape overlap; pymunk's default 0.1 assumes pixels, not metres [m]

# action -> (linear velocity v [m/s], angular velocity ω [rad/s])
ACTIONS = np.array([[0.20, 0.0], [0.05, 1.0], [0.05, -1.0]])
ACTION_NAMES = ("forward", "left", "right")

# Category bits: rays and the collision test must not hit the robot's own shape.
ROBOT_CATEGORY = 0b01
WALL_CATEGORY = 0b10


class Physics:
    """A pymunk space with the map's walls and poles and the robot, stepped at ``DT``.

    ``pose`` is the robot's true (x [m], y [m], θ [rad]); θ is continuous (not wrapped).
    """

    def __init__(self, segments: np.ndarray, poles: np.ndarray, pose: np.ndarray) -> None:
        space = pymunk.Space()
        space.gravity = (0.0, 0.0)
        space.iterations = 10
        space.collision_slop = COLLISION_SLOP
        wall_filter = pymunk.ShapeFilter(categories=WALL_CATEGORY)
        static = space.static_body
        walls = [pymunk.Segment(static, (float(a[0]), float(a[1])), (float(b[0]), float(b[1])), 0.0) for a, b in segments]
        walls += [pymunk.Circle(static, float(r), (float(x), float(y))) for x, y, r in poles]
        for shape in walls:
            shape.friction = 0.0
            shape.filter = wall_filter
            space.add(shape)

        body = pymunk.Body(MASS, pymunk.moment_for_circle(MASS, 0.0, RADIUS))
        body.position = (float(pose[0]), float(pose[1]))
        body.angle = float(pose[2])
        shape = pymunk.Circle(body, RADIUS)
        shape.friction = 0.0
        shape.filter = pymunk.ShapeFilter(categories=ROBOT_CATEGORY)
        control = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        control.position = body.position
        control.angle = body.angle
        pivot = pymunk.PivotJoint(control, body, (0.0, 0.0), (0.0, 0.0))
        pivot.max_bias = 0.0  # match velocities only: no positional spring that could push through walls
        pivot.max_force = PULL_FORCE
        gear = pymunk.GearJoint(control, body, 0.0, 1.0)
        gear.max_bias = 0.0
        gear.max_force = PULL_TORQUE
        space.add(body, shape, control, pivot, gear)
        self.space = space
        self.body = body
        self.control = control
        self.ray_filter = pymunk.ShapeFilter(mask=pymunk.ShapeFilter.ALL_MASKS() ^ ROBOT_CATEGORY)

    @property
    def pose(self) -> np.ndarray:
        p = self.body.position
        return np.array([p.x, p.y, self.body.angle])

    def step(self, v: float, omega: float) -> None:
        """Drives the robot for ``DT`` with commanded (v [m/s], ω [rad/s]).

        pymunk integrates positions *before* it solves the joints, so the velocity the joints give
        the robot in one substep moves it in the next (a one-substep actuation lag, 50 ms). The
        control body therefore moves along the heading the robot will have in the middle of that
        next substep, θ + ω_now h + ω h / 2, at the arc's chord speed: in steady driving every
        substep ends on the commanded arc and the step's increment equals :func:`~trustnav_core.slam.models.unicycle_increment`
        (a test checks it). After an action change the first substep still carries the old command;
        the odometry measures whatever the robot really did, so the filter never sees the lag.
        """
        h = DT / SUBSTEPS
        body, control, space = self.body, self.control, self.space
        control.angular_velocity = omega
        half = 0.5 * omega * h
        # Chord speed: a substep's straight chord of the arc is shorter than the arc by sinc(ω h / 2).
        chord = v * (math.sin(half) / half if half != 0.0 else 1.0)
        for _ in range(SUBSTEPS):
            heading = body.angle + body.angular_velocity * h + half
            control.velocity = (chord * math.cos(heading), chord * math.sin(heading))
            space.step(h)
