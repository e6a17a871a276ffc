"""The maps: wall segments, poles and point landmarks, in metres.

Three maps (book chapter 5, "Maps"):

- ``"circuit"`` — a closed corridor 1 m wide, a rectilinear loop with twelve corners in the spirit
  of gym-gazebo's *Circuit2* (the track the paper's experiments used); landmarks are the 24 wall
  corners. One lap is about 31 m, so a 1500-step episode at 0.2 m/s covers two laps.
- ``"maze"`` — a 5 m × 5 m maze of 1.25 m cells, drawn in ASCII below; landmarks are the wall posts
  that carry a wall end or a junction.
- ``"room"`` — a 6 m × 6 m room with random boxes and poles drawn from the env's ``np_random`` at
  every reset (so deterministic for a seed); landmarks are the room corners, the box corners and the
  pole centres.

Each builder takes a ``numpy.random.Generator`` (static maps ignore it) and returns a :class:`Map`.
Landmark ids are row indices of ``Map.landmarks``; the SLAM's data association uses them directly.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from trustnav_core.world.geometry import Scene

__all__ = ["Map", "MAPS", "make_map", "circuit", "maze", "room"]

CORRIDOR_WIDTH = 1.0  # circuit corridor width [m]
MAZE_CELL = 1.25  # maze cell size [m]
ROOM_SIZE = 6.0  # room side [m]
START_CLEARANCE = 0.3  # free space required around a start position [m]


@dataclass(frozen=True)
class Map:
    """A static map.

    Attributes
    ----------
    name : map name.
    segments : ``[S, 2, 2]`` wall segments (start, end) [m].
    poles : ``[C, 3]`` round obstacles (x, y, radius) [m].
    landmarks : ``[L, 2]`` point landmarks [m]; the row index is the landmark id.
    landmark_slack : ``[L]`` how far before a landmark a ray may stop and still count it visible [m]
        (≈ 1 cm for corners, pole radius + 1 cm for pole centres).
    bounds : (xmin, ymin, xmax, ymax) [m], used to normalise the pose in the observation.
    starts : ``[K, 2]`` candidate start positions [m] (the heading is drawn uniformly at reset).
    """

    name: str
    segments: np.ndarray
    poles: np.ndarray
    landmarks: np.ndarray
    landmark_slack: np.ndarray
    bounds: tuple[float, float, float, float]
    starts: np.ndarray

    def scene(self) -> Scene:
        return Scene(self.segments, self.poles)


def _polyline_segments(points: np.ndarray) -> np.ndarray:
    """Closed polygon ``[K, 2]`` -> its ``K`` edges ``[K, 2, 2]``."""
    return np.stack([points, np.roll(points, -1, axis=0)], axis=1)


def _offset_polygon(points: np.ndarray, d: float) -> np.ndarray:
    """Offsets a closed polygon by ``d`` to the left of its direction of travel (miter joins)."""
    nxt = np.roll(points, -1, axis=0)
    prv = np.roll(points, 1, axis=0)
    t_in = points - prv
    t_out = nxt - points
    t_in /= np.linalg.norm(t_in, axis=1, keepdims=True)
    t_out /= np.linalg.norm(t_out, axis=1, keepdims=True)
    n_in = np.stack([-t_in[:, 1], t_in[:, 0]], axis=1)
    n_out = np.stack([-t_out[:, 1], t_out[:, 0]], axis=1)
    miter = (n_in + n_out) / (1.0 + np.sum(n_in * n_out, axis=1, keepdims=True))
    return points + d * miter


# Circuit centre line, counter-clockwise [m]: a loop with two notches (12 corners).
_CIRCUIT_CENTRE = np.array(
    [
        [0.0, 0.0], [6.0, 0.0], [6.0, 2.0], [4.0, 2.0], [4.0, 3.5], [6.0, 3.5],
        [6.0, 5.5], [0.0, 5.5], [0.0, 3.5], [2.0, 3.5], [2.0, 2.0], [0.0, 2.0],
    ]
)


def circuit(rng: np.random.Generator | None = None) -> Map:
    """The circuit map (gym-gazebo Circuit2-like); ``rng`` is unused (static map)."""
    inner = _offset_polygon(_CIRCUIT_CENTRE, CORRIDOR_WIDTH / 2)
    outer = _offset_polygon(_CIRCUIT_CENTRE, -CORRIDOR_WIDTH / 2)
    segments = np.concatenate([_polyline_segments(outer), _polyline_segments(inner)])
    landmarks = np.concatenate([outer, inner])
    # Start positions: every 0.5 m along the centre line.
    starts = []
    for a, b in _polyline_segments(_CIRCUIT_CENTRE):
        n = int(np.floor(np.linalg.norm(b - a) / 0.5))
        for k in range(n):
            starts.append(a + (b - a) * k / n)
    return Map(
        name="circuit",
        segments=segments,
        poles=np.zeros((0, 3)),
        landmarks=landmarks,
        landmark_slack=np.full(len(landmarks), 0.01),
        bounds=_bounds(segments),
        starts=np.array(starts),
    )


# Maze in ASCII: '+' posts every MAZE_CELL, '---' a horizontal wall, '|' a vertical wall.
_MAZE_ASCII = """\
+---+---+---+---+
|       |       |
+   +   +   +---+
|   |       |   |
+   +---+---+   +
|   |           |
+   +   +---+   +
|       |       |
+---+---+---+---+"""


def _runs(walls: np.ndarray):
    """``(line, first, end)`` of every run of consecutive walls ``walls[line, first:end]`` (bool ``[lines, cells]``)."""
    for line, cells in enumerate(walls.tolist()):
        start = 0
        for wall, run in itertools.groupby(cells):
            end = start + len(list(run))
            if wall:
                yield line, start, end
            start = end


def _parse_ascii_maze(text: str, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """ASCII maze -> merged wall segments ``[S, 2, 2]`` and the posts that touch a wall ``[P, 2]``."""
    rows = text.splitlines()
    n_rows = (len(rows) - 1) // 2  # cells vertically
    n_cols = (len(rows[0]) - 1) // 4  # cells horizontally
    # horiz[r, c]: a wall above cell (r, c) (rows from the top); vert[r, c]: a wall left of it
    horiz = np.array([[rows[2 * r][4 * c + 1 : 4 * c + 4] == "---" for c in range(n_cols)] for r in range(n_rows + 1)])
    vert = np.array([[rows[2 * r + 1].ljust(4 * n_cols + 1)[4 * c] == "|" for c in range(n_cols + 1)]
                     for r in range(n_rows)])

    def post(r: int, c: int) -> tuple[float, float]:  # post at grid row r (from top), column c
        return (c * cell, (n_rows - r) * cell)

    segments, touched = [], set()
    for r, c0, c1 in _runs(horiz):  # merged runs of horizontal walls, row by row
        segments.append([post(r, c0), post(r, c1)])
        touched.update({(r, c0), (r, c1)})
    for c, r0, r1 in _runs(vert.T):  # merged runs of vertical walls, column by column
        segments.append([post(r0, c), post(r1, c)])
        touched.update({(r0, c), (r1, c)})
    # Landmarks: ends of merged walls and posts where walls meet at an angle or a T.
    for r in range(n_rows + 1):
        for c in range(n_cols + 1):
            h = (c > 0 and horiz[r, c - 1]) + (c < n_cols and horiz[r, c])
            v = (r > 0 and vert[r - 1, c]) + (r < n_rows and vert[r, c])
            if h and v:
                touched.add((r, c))
    posts = np.array(sorted(post(r, c) for r, c in touched))
    return np.array(segments, dtype=np.float64), posts


def maze(rng: np.random.Generator | None = None) -> Map:
    """The maze map; ``rng`` is unused (static map)."""
    segments, posts = _parse_ascii_maze(_MAZE_ASCII, MAZE_CELL)
    n = 4
    centres = (np.arange(n) + 0.5) * MAZE_CELL
    starts = np.array([[x, y] for x in centres for y in centres])
    return Map(
        name="maze",
        segments=segments,
        poles=np.zeros((0, 3)),
        landmarks=posts,
        landmark_slack=np.full(len(posts), 0.01),
        bounds=_bounds(segments),
        starts=starts,
    )


def room(
    rng: np.random.Generator,
    n_boxes: int = 4,
    n_poles: int = 5,
    size: float = ROOM_SIZE,
) -> Map:
    """A square room of side ``size`` [m] with ``n_boxes`` rotated boxes and ``n_poles`` poles
    placed at random from ``rng`` (rejection sampling keeps 0.6 m free between obstacles so the
    robot can pass everywhere). Always exactly ``4 + 4 n_boxes + n_poles`` landmarks, so that the
    env's per-landmark info arrays keep their shape from reset to reset; raises ``ValueError`` if
    the obstacles do not fit."""
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"room() needs a numpy Generator (the env's np_random), got {type(rng).__name__}")
    corners = np.array([[0.0, 0.0], [size, 0.0], [size, size], [0.0, size]])
    segments = list(_polyline_segments(corners))
    landmarks = [c for c in corners]
    slack = [0.01] * 4
    placed: list[tuple[np.ndarray, float]] = []  # (centre, bounding radius)
    gap = 0.6  # free corridor between obstacles and walls [m]

    def free(centre: np.ndarray, radius: float) -> bool:
        if np.any(centre - radius < gap) or np.any(centre + radius > size - gap):
            return False
        return all(np.linalg.norm(centre - c) > radius + r + gap for c, r in placed)

    attempts = 2000  # per obstacle; far more than a 6 m room with the defaults ever needs

    def place(propose):  # rejection sampling: the first proposal (centre, radius, ...) with room around it
        for _attempt in range(attempts):
            centre, radius, *shape = propose()
            if free(centre, radius):
                placed.append((centre, radius))
                return centre, radius, *shape
        raise ValueError(f"could not place {n_boxes} boxes and {n_poles} poles in a {size} m room")

    def box():  # a w × h box (its rotation is drawn once it is placed)
        w, h = rng.uniform(0.3, 0.9, size=2)
        return rng.uniform(0.0, size, size=2), 0.5 * float(np.hypot(w, h)), w, h

    def pole():
        radius = rng.uniform(0.04, 0.1)
        return rng.uniform(0.0, size, size=2), radius

    for _ in range(n_boxes):
        centre, _, w, h = place(box)
        angle = rng.uniform(0.0, np.pi)
        c, s = np.cos(angle), np.sin(angle)
        rot = np.array([[c, -s], [s, c]])
        local = np.array([[-w, -h], [w, -h], [w, h], [-w, h]]) / 2
        pts = centre + local @ rot.T
        segments.extend(_polyline_segments(pts))
        landmarks.extend(pts)
        slack.extend([0.01] * 4)
    poles = []
    for _ in range(n_poles):
        centre, radius = place(pole)
        poles.append([centre[0], centre[1], radius])
        landmarks.append(centre)
        slack.append(radius + 0.01)
    segments = np.array(segments, dtype=np.float64)
    poles_arr = np.array(poles, dtype=np.float64).reshape(-1, 3)
    # Start candidates: a grid of points at least START_CLEARANCE from everything.
    scene = Scene(segments, poles_arr)
    grid = np.arange(0.5, size, 0.5)
    starts = np.array(
        [[x, y] for x in grid for y in grid if scene.clearance(np.array([x, y])) > START_CLEARANCE + 0.105]
    )
    return Map(
        name="room",
        segments=segments,
        poles=poles_arr,
        landmarks=np.array(landmarks, dtype=np.float64),
        landmark_slack=np.array(slack),
        bounds=(0.0, 0.0, size, size),
        starts=starts,
    )


def _bounds(segments: np.ndarray) -> tuple[float, float, float, float]:
    pts = segments.reshape(-1, 2)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    return (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))


# name -> builder(rng) -> Map
MAPS = {"circuit": circuit, "maze": maze, "room": room}


def make_map(name: str, rng: np.random.Generator) -> Map:
    """Builds map ``name`` (one of :data:`MAPS`) with ``rng`` for any randomness."""
    if name not in MAPS:
        raise ValueError(f"unknown map {name!r}; choose one of {sorted(MAPS)}")
    return MAPS[name](rng)
