"""Motion and observation models of the EKF-SLAM, with their Jacobians.

Book chapter 6, "Motion model" and "Observation model". All angles in radians, lengths in metres.

**Motion (odometry form of the unicycle).** A unicycle driven at (v, ω) for one step of length
``dt`` moves along an arc; its pose increment in the robot frame is

    δ = (s cos(Δθ/2), s sin(Δθ/2), Δθ),   Δθ = ω dt,   s = 2 (v/ω) sin(Δθ/2)  (s = v dt as ω → 0),

the chord of the arc pointing along the mid-step heading. Wheel odometry reports the increment
δ it integrated (with its noise); the motion model composes it with the pose,

    f(x, δ) = (x + δ_x cos θ − δ_y sin θ,  y + δ_x sin θ + δ_y cos θ,  θ + δ_θ),

and the odometry noise is additive on δ with covariance ``M`` (3×3). Jacobians ``F = ∂f/∂x``
(3×3) and ``G = ∂f/∂δ`` (3×3) propagate the covariance as ``F P Fᵀ + G M Gᵀ``.

**Observation (range–bearing).** A landmark at ``m = (m_x, m_y)`` seen from pose ``x`` reads

    h(x, m) = (‖m − p‖,  wrap(atan2(m_y − y, m_x − x) − θ)),

with Jacobians ``H_x = ∂h/∂x`` (2×3) and ``H_m = ∂h/∂m`` (2×2); bearing residuals are wrapped to
(−π, π]. **Inverse observation** (landmark initialisation):
``g(x, z) = (x + r cos(θ + b), y + r sin(θ + b))`` with ``G_x = ∂g/∂x`` (2×3), ``G_z = ∂g/∂z`` (2×2).
"""

from __future__ import annotations

import functools
import math

import numpy as np

__all__ = [
    "wrap_angle", "unicycle_increment", "motion", "motion_jacobians",
    "observe", "observe_jacobians", "observe_stacked", "inverse_observe", "inverse_observe_jacobians",
]


def wrap_angle(a):
    """Wraps angles [rad] to [−π, π)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def unicycle_increment(v: float, omega: float, dt: float) -> np.ndarray:
    """Robot-frame pose increment ``[3]`` of a unicycle at (v [m/s], ω [rad/s]) for ``dt`` [s] (the arc's chord)."""
    dth = omega * dt
    half = 0.5 * dth
    s = v * dt * (np.sinc(half / np.pi))  # 2 (v/ω) sin(Δθ/2) = v dt · sin(h)/h,  h = Δθ/2
    return np.array([s * np.cos(half), s * np.sin(half), dth])


def motion(pose: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """f(x, δ): composes pose ``[3]`` with the robot-frame increment ``delta`` ``[3]``; θ is not wrapped."""
    x, y, th = pose.tolist() if isinstance(pose, np.ndarray) else pose
    dx, dy, dth = delta.tolist() if isinstance(delta, np.ndarray) else delta
    c, s = math.cos(th), math.sin(th)  # scalar math: one pose per call, so no numpy call overhead
    return np.array([x + dx * c - dy * s, y + dx * s + dy * c, th + dth])


def motion_jacobians(pose: np.ndarray, delta: np.ndarray, out: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``F = ∂f/∂x`` ``[3, 3]`` and ``G = ∂f/∂δ`` ``[3, 3]`` at (pose, delta).

    ``out``: two ``[3, 3]`` arrays that already hold the constant entries (identity outside the
    pose-dependent ones, e.g. from an earlier call); only the six that change are written. (The
    filter's own predict step computes these entries inside its compiled kernel.)"""
    th = float(pose[2])
    dx, dy = float(delta[0]), float(delta[1])
    c, s = math.cos(th), math.sin(th)
    if out is None:
        F = np.array([[1.0, 0.0, -dx * s - dy * c], [0.0, 1.0, dx * c - dy * s], [0.0, 0.0, 1.0]])
        G = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return F, G
    F, G = out
    F[0, 2], F[1, 2] = -dx * s - dy * c, dx * c - dy * s
    G[0, 0], G[0, 1], G[1, 0], G[1, 1] = c, -s, s, c
    return F, G


def observe(pose: np.ndarray, landmarks: np.ndarray) -> np.ndarray:
    """h(x, m): range [m] and bearing [rad] of landmarks ``[k, 2]`` from ``pose`` ``[3]`` -> ``[k, 2]``."""
    d = np.asarray(landmarks, dtype=np.float64).reshape(-1, 2) - pose[:2]
    r = np.sqrt(np.sum(d * d, axis=1))
    b = wrap_angle(np.arctan2(d[:, 1], d[:, 0]) - pose[2])
    return np.stack([r, b], axis=1)


def observe_jacobians(pose: np.ndarray, landmarks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``H_x`` ``[k, 2, 3]`` and ``H_m`` ``[k, 2, 2]`` of :func:`observe`; ``H_m = −H_x[:, :, :2]``."""
    d = np.asarray(landmarks, dtype=np.float64).reshape(-1, 2) - pose[:2]
    q = np.sum(d * d, axis=1)
    r = np.sqrt(q)
    dx, dy = d[:, 0], d[:, 1]
    k = len(q)
    Hm = np.empty((k, 2, 2))
    Hm[:, 0, 0] = dx / r
    Hm[:, 0, 1] = dy / r
    Hm[:, 1, 0] = -dy / q
    Hm[:, 1, 1] = dx / q
    Hx = np.empty((k, 2, 3))
    Hx[:, :, :2] = -Hm
    Hx[:, 0, 2] = 0.0
    Hx[:, 1, 2] = -1.0
    return Hx, Hm


def inverse_observe(pose: np.ndarray, z: np.ndarray) -> np.ndarray:
    """g(x, z): landmark positions ``[k, 2]`` from range–bearing readings ``z`` ``[k, 2]``."""
    z = np.asarray(z, dtype=np.float64).reshape(-1, 2)
    a = pose[2] + z[:, 1]
    return np.stack([pose[0] + z[:, 0] * np.cos(a), pose[1] + z[:, 0] * np.sin(a)], axis=1)


def inverse_observe_jacobians(pose: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``G_x = ∂g/∂x`` ``[k, 2, 3]`` and ``G_z = ∂g/∂z`` ``[k, 2, 2]`` of :func:`inverse_observe`."""
    z = np.asarray(z, dtype=np.float64).reshape(-1, 2)
    a = pose[2] + z[:, 1]
    c, s = np.cos(a), np.sin(a)
    r = z[:, 0]
    k = len(r)
    Gx = np.zeros((k, 2, 3))
    Gx[:, 0, 0] = 1.0
    Gx[:, 1, 1] = 1.0
    Gx[:, 0, 2] = -r * s
    Gx[:, 1, 2] = r * c
    Gz = np.empty((k, 2, 2))
    Gz[:, 0, 0] = c
    Gz[:, 0, 1] = -r * s
    Gz[:, 1, 0] = s
    Gz[:, 1, 1] = r * c
    return Gx, Gz


def observe_stacked(state: np.ndarray, slots: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Stacked readings and Jacobian of k mapped landmarks, for one EKF update.

    ``state`` is the SLAM state ``[n]``; ``slots [k]`` the indices of the landmarks' x coordinates.
    Returns ``hx [2k]`` (range, bearing, range, bearing, …; bearings *not* wrapped — the filter's
    residual wraps them) and ``H = ∂hx/∂state`` ``[2k, n]``, zero except the pose columns and each
    landmark's two columns: the rows of :func:`observe` and :func:`observe_jacobians`. The loop is
    scalar on purpose: with the handful of landmarks a step sees (k ≈ 5), 9 scalars per landmark
    and one scatter into ``H`` cost less than the ~20 numpy calls of a vectorised assembly
    (7 µs against 17 µs at k = 5, 11 µs against 17 µs at k = 8).
    """
    n = state.shape[0]
    s = state.tolist()
    px, py, th = s[0], s[1], s[2]
    slots = tuple(slots.tolist() if isinstance(slots, np.ndarray) else slots)
    hx: list[float] = []
    value: list[float] = []
    for m in slots:
        dx, dy = s[m] - px, s[m + 1] - py
        q = dx * dx + dy * dy
        r = math.sqrt(q)
        hx += (r, math.atan2(dy, dx) - th)
        cr, sr, cq, sq = dx / r, dy / r, dx / q, dy / q
        value += (-cr, -sr, cr, sr, sq, -cq, -1.0, -sq, cq)
    H = np.zeros(len(hx) * n)
    H[_jacobian_index(n, slots)] = value
    return np.array(hx), H.reshape(len(hx), n)


@functools.lru_cache(maxsize=64)
def _jacobian_index(n: int, slots: tuple[int, ...]) -> np.ndarray:
    """Flat indices in ``H`` ``[2k, n]`` of the nine non-zeros per landmark, in the order
    :func:`observe_stacked` lists their values; the filter's compact states repeat a few (n, slots)."""
    index: list[int] = []
    for j, m in enumerate(slots):
        row = 2 * j * n  # flat index of (range row, column 0); the bearing row starts n later
        index += (row, row + 1, row + m, row + m + 1, row + n, row + n + 1, row + n + 2, row + n + m, row + n + m + 1)
    return np.array(index, dtype=np.intp)
