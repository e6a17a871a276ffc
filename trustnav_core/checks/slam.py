"""Numerical checks of the SLAM and the reward (book chapter 6).

- :func:`jacobian_check` — an analytic Jacobian against central finite differences, with the
  differences' own error estimate (Richardson: two step sizes) as the standard error.
- :func:`ellipsoid_volume_check` — Eq. 1's meaning: the confidence ellipsoid {x : xᵀΣ⁻¹x ≤ 1}
  has volume V_d · f_D(Σ)^{d/2}; Monte Carlo hit-or-miss in its bounding box measures it.
- :func:`eq10_check` — the env's rewards against Eq. 10 recomputed from the logged actions,
  collision flags (or true poses) and EKF covariances, by its own lines of the formula.
- :func:`run_consistency` + :func:`nees_check` / :func:`nis_check` — filter honesty: over many
  seeded episodes, the pose NEES averages to 3 and the NIS to its degrees of freedom at every time
  step (Bar-Shalom, Li & Kirubarajan 2001, §5.4), with :func:`chi2_band` for the classic
  chi-square acceptance band.

Each returns a :class:`~trustnav_core.checks.result.CheckResult` and each can fail: the tests feed
them a wrong Jacobian, the A-optimality formula, the text's "+0.1" turning reward and a filter that
assumes half the true odometry noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy import special, stats

from trustnav_core.checks.result import CheckResult

__all__ = [
    "jacobian_check", "ellipsoid_volume_check", "eq10_check",
    "ConsistencyRuns", "run_consistency", "nees_check", "nis_check", "chi2_band",
]


# ---------------------------------------------------------------------------------- Jacobians
def _central_difference(f: Callable[[np.ndarray], np.ndarray], x: np.ndarray, h: float) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    f0 = np.asarray(f(x), dtype=np.float64).reshape(-1)
    J = np.empty((f0.size, x.size))
    for j in range(x.size):
        step = np.zeros_like(x)
        step[j] = h
        J[:, j] = (np.asarray(f(x + step)).reshape(-1) - np.asarray(f(x - step)).reshape(-1)) / (2 * h)
    return J


def jacobian_check(
    name: str,
    f: Callable[[np.ndarray], np.ndarray],
    x: np.ndarray,
    jacobian: np.ndarray,
    h: float = 1e-4,
    k: float = 5.0,
) -> CheckResult:
    """Analytic ``jacobian`` ``[m, n]`` of ``f: R^n -> R^m`` at ``x`` against central differences.

    The estimate is the central difference D(h/2); its error is dominated by the truncation term
    c·h²/4, which ``|D(h) − D(h/2)| / 3`` estimates (Richardson), plus a round-off floor
    ``8 eps (1 + |f|) / h``. That error estimate is the ``stderr``: a correct Jacobian gives
    |z| ≈ 1, a wrong entry gives |z| of order (error / h²).
    """
    x = np.asarray(x, dtype=np.float64)
    J = np.asarray(jacobian, dtype=np.float64)
    d_h = _central_difference(f, x, h)
    d_h2 = _central_difference(f, x, h / 2)
    f_scale = float(np.max(np.abs(np.asarray(f(x))))) + 1.0
    floor = 8 * np.finfo(np.float64).eps * f_scale / (h / 2)
    err = np.abs(d_h - d_h2) / 3 + floor
    return CheckResult(name, J.reshape(d_h2.shape), d_h2, err, k=k, notes=f"central differences, h = {h:g}")


# ---------------------------------------------------------------------------------- Eq. 1
def ellipsoid_volume_check(
    cov: np.ndarray,
    rng: np.random.Generator,
    n_samples: int = 200_000,
    f_d: Callable[[np.ndarray], float] | None = None,
    k: float = 5.0,
) -> CheckResult:
    """Eq. 1 as geometry: vol{x : xᵀΣ⁻¹x ≤ 1} = V_d · f_D(Σ)^{d/2}, V_d = π^{d/2}/Γ(d/2 + 1).

    The analytic side uses ``f_d`` (default :func:`trustnav_core.slam.d_optimality`); the estimate
    draws ``n_samples`` points uniformly in the ellipsoid's bounding box (half-widths √Σ_ii) and
    counts those inside — a test that needs only Σ⁻¹, not any determinant — with the binomial
    standard error. Pass another criterion as ``f_d`` (e.g. A-optimality, trace/d) to see it fail.
    """
    if f_d is None:
        from trustnav_core.slam.optimality import d_optimality as f_d
    cov = np.asarray(cov, dtype=np.float64)
    d = cov.shape[0]
    half = np.sqrt(np.diag(cov))
    pts = rng.uniform(-1.0, 1.0, size=(n_samples, d)) * half
    inside = np.einsum("ij,ij->i", pts @ np.linalg.inv(cov), pts) <= 1.0
    p = inside.mean()
    box = float(np.prod(2 * half))
    unit_ball = math.pi ** (d / 2) / special.gamma(d / 2 + 1)
    analytic = unit_ball * f_d(cov) ** (d / 2)
    stderr = box * math.sqrt(max(p * (1 - p), 1.0 / n_samples) / n_samples)
    return CheckResult(
        f"ellipsoid volume = V_d f_D^(d/2) (d={d})", analytic, box * p, stderr, k=k, n_samples=n_samples
    )


# ---------------------------------------------------------------------------------- Eq. 10
EQ10_COLLISION, EQ10_STRAIGHT, EQ10_TURN = -100.0, 1.0, -0.1  # Eq. 10 as printed, restated here on purpose


def _clearance(point: np.ndarray, segments: np.ndarray, poles: np.ndarray) -> float:
    """Distance [m] from ``point`` ``[2]`` to the nearest wall segment ``[S, 2, 2]`` or pole surface ``[C, 3]``."""
    a, e = segments[:, 0], segments[:, 1] - segments[:, 0]
    u = np.clip(np.einsum("ij,ij->i", point - a, e) / np.maximum(np.einsum("ij,ij->i", e, e), 1e-300), 0.0, 1.0)
    walls = np.hypot(*(a + u[:, None] * e - point).T)
    rings = np.hypot(*(poles[:, :2] - point).T) - poles[:, 2]
    return float(np.min(np.concatenate([walls, rings, [np.inf]])))


def eq10_check(
    rewards: np.ndarray,
    actions: np.ndarray,
    collisions: np.ndarray,
    covariances,
    zeta: float,
    reward_fn: Callable[[bool, int, float, float], float] | None = None,
    poses: np.ndarray | None = None,
    obstacles: tuple[np.ndarray, np.ndarray] | None = None,
    collision_distance: float | None = None,
    k: float = 5.0,
) -> CheckResult:
    """The env's ``rewards`` ``[T]`` against Eq. 10 recomputed from what the episode logged, along a
    code path of its own (not :mod:`trustnav_core.world.reward`, not :func:`~trustnav_core.slam.d_optimality`):

        f_D = det(Σ_s)^{1/d}  (from ``slogdet``),   r = −100 if collision,
        else (1 if a = 0 else −0.1) + tanh(ζ / f_D),

    with ``actions`` ``[T]``, ``collisions`` ``[T]`` and ``covariances`` the EKF covariance of each
    step (``info["pose_cov"]`` ``[T, 3, 3]``, or a list of the full ``P`` for ``fd_cov="full"``).
    With ``poses`` ``[T, ≥2]`` (``info["pose"]``) and ``obstacles`` = (segments ``[S, 2, 2]``,
    poles ``[C, 3]``), the collision flags are recomputed too, from the distance of each true pose
    to the nearest obstacle surface (a collision is a distance below ``collision_distance``,
    default the robot's radius plus the env's margin): Eq. 10 then uses the recomputed flags and
    the check carries one more entry per step, logged flag against recomputed flag.

    ``reward_fn(collision, action, f_d, zeta)`` replaces the formula (a wrong reading, to see the
    check fail). Both sides evaluate one formula in float64 along different paths, so the standard
    error is round-off, ``1e-12 (1 + |r|)``: a right env gives |z| ≈ 0, a wrong term |z| ≈ 1e11.
    """
    actions = np.asarray(actions).reshape(-1)
    flags = np.asarray(collisions, dtype=bool).reshape(-1)
    got = np.asarray(rewards, dtype=np.float64).reshape(-1)
    if not (len(actions) == len(flags) == len(got) == len(covariances)):
        raise ValueError("rewards, actions, collisions and covariances must have one entry per step")
    f_d = np.empty(len(got))
    for t, cov in enumerate(covariances):
        cov = np.asarray(cov, dtype=np.float64)
        sign, logdet = np.linalg.slogdet(cov)
        if sign <= 0:
            raise ValueError(f"step {t}: the covariance is not positive definite")
        f_d[t] = math.exp(logdet / cov.shape[0])
    collided = flags
    if poses is not None:
        if obstacles is None:
            raise ValueError("recomputing the collision flags from poses needs obstacles=(segments, poles)")
        if collision_distance is None:
            from trustnav_core.world.env import COLLISION_MARGIN
            from trustnav_core.world.robot import RADIUS

            collision_distance = RADIUS + COLLISION_MARGIN
        segments = np.asarray(obstacles[0], dtype=np.float64).reshape(-1, 2, 2)
        poles = np.asarray(obstacles[1], dtype=np.float64).reshape(-1, 3)
        points = np.asarray(poses, dtype=np.float64)[:, :2]
        collided = np.array([_clearance(p, segments, poles) < collision_distance for p in points])
    if reward_fn is None:
        expected = np.where(collided, EQ10_COLLISION, np.where(actions == 0, EQ10_STRAIGHT, EQ10_TURN) + np.tanh(zeta / f_d))
    else:
        expected = np.array([reward_fn(bool(c), int(a), float(f), zeta) for a, c, f in zip(actions, collided, f_d)])
    analytic, estimate = expected, got
    if poses is not None:
        analytic = np.concatenate([expected, collided.astype(np.float64)])
        estimate = np.concatenate([got, flags.astype(np.float64)])
    notes = "collision flags recomputed from the true poses" if poses is not None else "logged collision flags"
    return CheckResult("Eq. 10 reward", analytic, estimate, 1e-12 * (1 + np.abs(analytic)), k=k, n_samples=len(got), notes=notes)


# ---------------------------------------------------------------------------------- NEES / NIS
@dataclass(frozen=True)
class ConsistencyRuns:
    """Per-step filter statistics of ``N`` seeded episodes of ``T`` steps.

    ``nees [N, T]`` pose NEES (nan after an early termination), ``nis [N, T]`` and ``dof [N, T]``
    the update's NIS and its degrees of freedom (0 where no landmark was re-observed), ``alive
    [N, T]`` whether the episode was still running.
    """

    nees: np.ndarray
    nis: np.ndarray
    dof: np.ndarray
    alive: np.ndarray
    env_kwargs: dict


def run_consistency(
    n_runs: int = 100,
    n_steps: int = 100,
    seed: int = 0,
    policy: Callable[[np.ndarray], int] | None = None,
    **env_kwargs,
) -> ConsistencyRuns:
    """Runs ``n_runs`` episodes (seeds ``seed, seed+1, …``) of :class:`~trustnav_core.world.env.TurtleBotEnv`
    with ``env_kwargs`` under ``policy`` (default: the wall avoider) and records NEES and NIS.

    NEES_t = eᵀ P⁻¹ e with e = (x̂ − x, ŷ − y, wrap(θ̂ − θ)) and P the 3×3 posterior pose
    covariance; for a consistent filter E[NEES_t] = 3 at every t. NIS_t = yᵀ S⁻¹ y of the stacked
    update, E[NIS_t] = its dof 2k.
    """
    from trustnav_core.world.env import TurtleBotEnv
    from trustnav_core.world.policies import WallAvoider

    env = TurtleBotEnv(**env_kwargs)
    if policy is None:
        policy = WallAvoider(env.n_ranges if env.observation == "lidar" else None)
    nees = np.full((n_runs, n_steps), np.nan)
    nis = np.zeros((n_runs, n_steps))
    dof = np.zeros((n_runs, n_steps), dtype=np.int64)
    alive = np.zeros((n_runs, n_steps), dtype=bool)
    for r in range(n_runs):
        obs, _ = env.reset(seed=seed + r)
        for t in range(n_steps):
            obs, _, terminated, _, info = env.step(policy(obs))
            e = info["pose_estimate"] - info["pose"]
            e[2] = (e[2] + math.pi) % (2 * math.pi) - math.pi
            nees[r, t] = e @ np.linalg.solve(info["pose_cov"], e)
            nis[r, t] = info["nis"]
            dof[r, t] = info["nis_dof"]
            alive[r, t] = True
            if terminated:
                break
    return ConsistencyRuns(nees, nis, dof, alive, dict(env_kwargs))


def nees_check(runs: ConsistencyRuns, k: float = 5.0) -> CheckResult:
    """E[NEES_t] = 3 at every step t: the average over runs against 3, with the sample standard
    error of that average (one entry per time step; steps with fewer than 10 live runs dropped)."""
    ok = runs.alive.sum(axis=0) >= 10
    nees = runs.nees[:, ok]
    n = np.sum(~np.isnan(nees), axis=0)
    mean = np.nanmean(nees, axis=0)
    se = np.nanstd(nees, axis=0, ddof=1) / np.sqrt(n)
    return CheckResult("pose NEES = 3", np.full(mean.shape, 3.0), mean, se, k=k, n_samples=int(n.max()),
                       notes=f"{runs.nees.shape[0]} seeded runs, {int(ok.sum())} time steps")


def nis_check(runs: ConsistencyRuns, k: float = 5.0) -> CheckResult:
    """E[NIS_t] = dof_t: per time step the ratio Σ_runs NIS / Σ_runs dof against 1, with the
    delta-method standard error of a ratio estimator (steps with fewer than 10 updates dropped)."""
    has = (runs.dof > 0) & runs.alive
    ok = has.sum(axis=0) >= 10
    nis, dof = runs.nis[:, ok], runs.dof[:, ok].astype(np.float64)
    m = has[:, ok]
    tot_dof = np.sum(dof * m, axis=0)
    ratio = np.sum(nis * m, axis=0) / tot_dof
    n = m.sum(axis=0)
    resid = (nis - ratio * dof) * m
    se = np.sqrt(np.sum(resid**2, axis=0) * n / (n - 1)) / tot_dof
    return CheckResult("NIS / dof = 1", np.ones(ratio.shape), ratio, se, k=k, n_samples=int(n.max()),
                       notes=f"{runs.nis.shape[0]} seeded runs, {int(ok.sum())} time steps")


def chi2_band(runs: ConsistencyRuns, which: str = "nees", level: float = 0.95) -> dict[str, np.ndarray | float]:
    """The chi-square acceptance band of the run-averaged statistic at each step.

    For NEES: N·NEES̄_t ~ χ²(3N) for a consistent filter, so NEES̄_t lies in
    [χ²_{α/2}(3N)/N, χ²_{1−α/2}(3N)/N] with probability ``level``. For NIS: Σ NIS_t ~ χ²(Σ dof_t).
    Returns ``mean``, ``lower``, ``upper`` (per step) and ``coverage``, the fraction of steps
    inside the band (≈ ``level`` for a consistent filter).
    """
    alpha = 1 - level
    if which == "nees":
        n = np.sum(runs.alive, axis=0)
        ok = n >= 10
        mean = np.nanmean(runs.nees[:, ok], axis=0)
        dof_tot = 3 * n[ok]
        lower = stats.chi2.ppf(alpha / 2, dof_tot) / n[ok]
        upper = stats.chi2.ppf(1 - alpha / 2, dof_tot) / n[ok]
    elif which == "nis":
        m = (runs.dof > 0) & runs.alive
        ok = m.sum(axis=0) >= 10
        tot = np.sum(runs.dof * m, axis=0)[ok]
        mean = np.sum(runs.nis * m, axis=0)[ok] / tot
        lower = stats.chi2.ppf(alpha / 2, tot) / tot
        upper = stats.chi2.ppf(1 - alpha / 2, tot) / tot
    else:
        raise ValueError(f"which must be 'nees' or 'nis', got {which!r}")
    inside = (mean >= lower) & (mean <= upper)
    return {"step": np.flatnonzero(ok), "mean": mean, "lower": lower, "upper": upper, "coverage": float(inside.mean())}
