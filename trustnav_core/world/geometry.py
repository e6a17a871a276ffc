"""2D ray casting and distances against a static scene of wall segments and round poles.

One concept: the geometry every sensor and the collision test share. A :class:`Scene` holds
``S`` wall segments (zero thickness) and ``C`` poles (circles) and answers

- :meth:`Scene.cast` (vectorised in numpy): the first hit distance along ``N`` rays from one
  origin (the LiDAR, the depth strip, landmark line-of-sight tests);
- :meth:`Scene.clearance` (one compiled loop, :func:`_nearest`): the distance from a point to the
  nearest obstacle surface (collision).

:func:`cast_pymunk` does the same cast with pymunk's segment queries, so the two can be checked
against each other; the numpy cast is the one the env uses because it is ~30–60× faster for 360
beams (``python -m trustnav_core.bench env`` prints both). See book chapter 5, "The LiDAR".
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["Scene", "cast_pymunk"]


class Scene:
    """Static obstacles: wall segments ``[S, 2, 2]`` and poles ``[C, 3]`` = (x, y, radius), metres.

    Per-segment quantities are precomputed once, so that a cast is one ``[2S, 2] @ [2, N]`` matrix
    product and a handful of elementwise passes over ``[S, N]`` arrays (segment-major, so the final
    minimum runs over the leading axis, which numpy reduces several times faster than a short
    trailing one).
    """

    def __init__(self, segments: np.ndarray, poles: np.ndarray | None = None) -> None:
        seg = np.asarray(segments, dtype=np.float64).reshape(-1, 2, 2)
        pol = np.zeros((0, 3)) if poles is None else np.asarray(poles, dtype=np.float64).reshape(-1, 3)
        if not (np.all(np.isfinite(seg)) and np.all(np.isfinite(pol))):
            raise ValueError("scene coordinates must be finite")
        if np.any(pol[:, 2] <= 0):
            raise ValueError("pole radii must be positive")
        self.segments = seg
        self.poles = pol
        a = np.ascontiguousarray(seg[:, 0, :])  # segment starts [S, 2]
        e = seg[:, 1, :] - seg[:, 0, :]  # segment directions [S, 2]
        S = len(a)
        self._S = S
        self._ax, self._ay = a[:, 0].copy(), a[:, 1].copy()
        self._ex, self._ey = e[:, 0].copy(), e[:, 1].copy()
        self._a_cross_e = self._ax * self._ey - self._ay * self._ex  # a × e [S]
        self._elen2 = np.maximum(self._ex**2 + self._ey**2, 1e-300)
        # Rows 0..S-1: (e_y, -e_x), so that row · d = d × e.  Rows S..2S-1: filled per cast with
        # (p_y - a_y, a_x - p_x), so that row · d = w × d with w = a - p.
        self._B = np.empty((2 * S, 2))
        self._B[:S, 0] = self._ey
        self._B[:S, 1] = -self._ex
        self._cx, self._cy = pol[:, 0].copy(), pol[:, 1].copy()
        self._r2 = pol[:, 2] ** 2  # squared radii [C]
        self._cr = pol[:, 2].copy()
        self._C = len(pol)

    def cast(self, origin: np.ndarray, directions: np.ndarray, max_range: float = np.inf) -> np.ndarray:
        """First-hit distance along each ray.

        Parameters
        ----------
        origin : ``[2]`` ray origin [m].
        directions : ``[N, 2]`` unit direction vectors. Passing the transpose view ``D.T`` of a
            ``D`` ``[2, N]`` whose rows are contiguous (a C-contiguous array, or the first N columns
            of a wider one) avoids a copy (the LiDAR and the env do).
        max_range : hits farther than this are reported as ``inf`` [m].

        Returns ``[N]`` distances [m]; ``inf`` where a ray hits nothing within ``max_range``.
        A ray starting inside a pole does not see that pole (a sensor is never inside an obstacle).
        """
        d = np.asarray(directions, dtype=np.float64)
        dT = d.T  # [2, N]
        if dT.strides[1] != dT.itemsize:  # rows not contiguous: the matrix product wants them so
            dT = np.ascontiguousarray(dT)
        px, py = float(origin[0]), float(origin[1])
        S = self._S
        with np.errstate(divide="ignore", invalid="ignore"):
            if S:
                B = self._B
                B[S:, 0] = py - self._ay
                B[S:, 1] = self._ax - px
                M = B @ dT  # [2S, N]: rows d × e, then w × d
                # p + t d = a + u e  =>  t = (w × e)/(d × e),  u = (w × d)/(d × e),  w = a - p.
                t_num = (self._a_cross_e - (px * self._ey - py * self._ex))[:, None]  # w × e  [S, 1]
                inv = 1.0 / M[:S]
                t = t_num * inv
                u = M[S:] * inv
                ok = (u >= 0.0) & (u <= 1.0) & (t > 0.0)  # False for NaN (rays parallel to a wall)
                best = np.where(ok, t, np.inf).min(axis=0)
            else:
                best = np.full(dT.shape[1], np.inf)
            if self._C:
                # |p + t d - c|^2 = r^2  <=>  t^2 + 2 b t + cc = 0,  b = d·(p - c),  cc = |p - c|^2 - r^2.
                f = np.stack([px - self._cx, py - self._cy], axis=1)  # [C, 2]
                cc = np.einsum("ij,ij->i", f, f) - self._r2
                outside = cc > 0.0  # a sensor inside a pole does not see it
                if not np.all(outside):
                    f, cc = f[outside], cc[outside]
                if len(cc):
                    b = f @ dT  # [C, N]
                    # Outside the pole both roots share the sign of -b; no real root gives NaN, and
                    # NaN > 0 is False, so t > 0 alone selects the rays that hit.
                    t = -b - np.sqrt(b * b - cc[:, None])
                    np.minimum(best, np.where(t > 0.0, t, np.inf).min(axis=0), out=best)
        if max_range < np.inf:
            np.putmask(best, best > max_range, np.inf)
        return best

    def clearance(self, point: np.ndarray) -> float:
        """Distance [m] from ``point`` ``[2]`` to the nearest obstacle surface (negative inside a pole)."""
        seg2, pole = _nearest(float(point[0]), float(point[1]), self._ax, self._ay, self._ex, self._ey,
                              self._elen2, self._cx, self._cy, self._cr)
        # The square root stays Python's ``** 0.5`` (C's pow), as the segment distance always took
        # it: a compiled one may become sqrt, which need not round the same. No walls: inf ** 0.5 = inf.
        return min(seg2**0.5, pole)


def cast_pymunk(space, origin: np.ndarray, directions: np.ndarray, max_range: float, shape_filter) -> np.ndarray:
    """The same cast as :meth:`Scene.cast` with pymunk's ``segment_query_first``, one query per ray.

    ``shape_filter`` must exclude the robot's own shape (rays start at its centre). Returns ``[N]``
    distances [m], ``inf`` for no hit within ``max_range``. Kept for the agreement test and the
    benchmark; the env uses the numpy cast.
    """
    px, py = float(origin[0]), float(origin[1])
    out = np.full(len(directions), np.inf)
    query = space.segment_query_first
    for i, (dx, dy) in enumerate(directions):
        hit = query((px, py), (px + max_range * dx, py + max_range * dy), 0.0, shape_filter)
        if hit is not None:
            out[i] = hit.alpha * max_range
    return out


# The collision test asks for the clearance whenever the robot may be near a wall; in numpy it is
# a dozen calls on [S] arrays (some 15 µs), compiled a single pass over the segments and poles.


@njit(cache=True)
def _nearest(px, py, ax, ay, ex, ey, elen2, cx, cy, cr):
    """The squared distance [m²] from ``(px, py)`` to the nearest of the segments ``a + s e``,
    ``s ∈ [0, 1]`` (``ax, ay, ex, ey, elen2 = |e|²`` ``[S]``), and the distance [m] to the nearest
    pole surface (centres ``cx, cy``, radii ``cr`` ``[C]``; negative inside); ``inf`` for none.

    Per segment, the closest point is at ``s = clip((w · e) / |e|², 0, 1)``, ``w = p − a``, and the
    squared distance is ``|w − s e|²``; per pole, ``√((c_x − p_x)² + (c_y − p_y)²) − r``: the
    operations, in the order, of the numpy expressions this replaces (a minimum is exact in any
    order), so the clearance is the same to the last bit."""
    seg2 = np.inf
    for i in range(ax.shape[0]):
        wx, wy = px - ax[i], py - ay[i]
        s = (wx * ex[i] + wy * ey[i]) / elen2[i]
        if s < 0.0:
            s = 0.0
        elif s > 1.0:
            s = 1.0
        qx, qy = wx - s * ex[i], wy - s * ey[i]
        q = qx * qx + qy * qy
        if q < seg2:
            seg2 = q
    pole = np.inf
    for j in range(cx.shape[0]):
        dx, dy = cx[j] - px, cy[j] - py
        dc = math.sqrt(dx * dx + dy * dy) - cr[j]
        if dc < pole:
            pole = dc
    return seg2, pole
