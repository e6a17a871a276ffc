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
    x, y, th = pose
    c, s = np.cos(th), np.sin(th)
    return np.array([x + delta[0] * c - delta[1] * s, y + delta[0] * s + delta[1] * c, th + delta[2]])


def motion_jacobians(pose: np.ndarray, delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``F = ∂f/∂x`` ``[3, 3]`` and ``G = ∂f/∂δ`` ``[3, 3]`` at (pose, delta)."""
    th = pose[2]
    c, s = np.cos(th), np.sin(th)
    F = np.array(
        [
            [1.0, 0.0, -delta[0] * s - delta[1] * c],
            [0.0, 1.0, delta[0] * c - delta[1] * s],
            [0.0, 0.0, 1.0],
        ]
    )
    G = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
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
    landmark's two columns. The same numbers as :func:`observe` and :func:`observe_jacobians`,
    assembled without per-landmark Python work.
    """
    n = state.shape[0]
    k = len(slots)
    dx = state[slots] - state[0]
    dy = state[slots + 1] - state[1]
    q = dx * dx + dy * dy
    r = np.sqrt(q)
    hx = np.empty(2 * k)
    hx[0::2] = r
    hx[1::2] = np.arctan2(dy, dx) - state[2]
    H = np.zeros((2 * k, n))
    cr, sr = dx / r, dy / r
    cq, sq = dx / q, dy / q
    H[0::2, 0] = -cr
    H[0::2, 1] = -sr
    H[1::2, 0] = sq
    H[1::2, 1] = -cq
    H[1::2, 2] = -1.0
    # Landmark columns: four entries per landmark, written through the flat view in one go.
    base = 2 * n * np.arange(k) + slots  # flat index of (row 2j, column slot_j)
    flat = H.reshape(-1)
    flat[np.concatenate([base, base + 1, base + n, base + n + 1])] = np.concatenate([cr, sr, -sq, cq])
    return hx, H
