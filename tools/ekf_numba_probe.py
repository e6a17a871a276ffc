"""Would compiled kernels get the env step near its LiDAR cast? The EKF's update in numba, measured.

``pip install numba==0.68.1 && python tools/ekf_numba_probe.py`` (numba is not a dependency of the
project: this probe measures a route, it is not one the library takes)

The env step costs about 4.3 of its own 360-beam casts (``python -m trustnav_core.bench env``), and
its second-largest part is the EKF-SLAM of book chapter 6. Its update is already the column-restricted
Cholesky form on direct BLAS/LAPACK calls (``EKFSLAM._sparse_update``); what is left is the cost of
calling numpy and LAPACK a dozen times per update. This probe writes the same update (the compact
Jacobian, ``P Hᵀ`` on the observed columns, ``S``, its Cholesky factor, the two triangular solves, the
state and the symmetric covariance update) as one numba function of plain loops, replays every
update of 3,000 circuit steps (wall avoider, 10 % random actions, seed 0) through both, and prints
the µs per update and how far the numba version's state and covariance are from the library's. Loops
sum in another order than LAPACK's blocked kernels, so the numbers are not bit for bit the same: the
route would move every committed run.
"""
from __future__ import annotations

import copy
import math
import time

import gymnasium
import numpy as np
from numba import njit

import trustnav_core  # noqa: F401  (registers the env ids)
from trustnav_core.bench.env import ENV_IDS, _policy, _run
from trustnav_core.slam.ekf import EKFSLAM


@njit(cache=True)
def sparse_update(x, P, slots, z, R):
    k = slots.shape[0]; d = P.shape[0]; nc = 3 + 2 * k
    c = np.empty(nc, np.intp); c[0], c[1], c[2] = 0, 1, 2
    for j in range(k):
        c[3 + 2 * j] = slots[j]; c[4 + 2 * j] = slots[j] + 1
    px, py, th = x[0], x[1], x[2]
    hx = np.empty(2 * k); Hc = np.zeros((2 * k, nc))
    for j in range(k):
        m = slots[j]
        dx, dy = x[m] - px, x[m + 1] - py
        q = dx * dx + dy * dy; r = math.sqrt(q)
        hx[2 * j] = r; hx[2 * j + 1] = math.atan2(dy, dx) - th
        cr, sr, cq, sq = dx / r, dy / r, dx / q, dy / q
        a, b = 3 + 2 * j, 4 + 2 * j
        Hc[2 * j, 0] = -cr; Hc[2 * j, 1] = -sr; Hc[2 * j, a] = cr; Hc[2 * j, b] = sr
        Hc[2 * j + 1, 0] = sq; Hc[2 * j + 1, 1] = -cq; Hc[2 * j + 1, 2] = -1.0; Hc[2 * j + 1, a] = -sq; Hc[2 * j + 1, b] = cq
    n2 = 2 * k
    PHt = np.zeros((d, n2))  # P[:, c] Hcᵀ
    for i in range(d):
        for jj in range(nc):
            p = P[i, c[jj]]
            for r_ in range(n2):
                PHt[i, r_] += p * Hc[r_, jj]
    S = R.copy()
    for r_ in range(n2):
        for s_ in range(n2):
            acc = 0.0
            for jj in range(nc):
                acc += Hc[r_, jj] * PHt[c[jj], s_]
            S[r_, s_] += acc
    L = np.linalg.cholesky(S)
    W = np.empty((n2, d))  # L⁻¹ PHtᵀ
    for col in range(d):
        for i in range(n2):
            acc = PHt[col, i]
            for j in range(i):
                acc -= L[i, j] * W[j, col]
            W[i, col] = acc / L[i, i]
    y = z - hx
    for j in range(k):
        b_ = y[2 * j + 1] + math.pi
        b_ = b_ % (2 * math.pi)
        y[2 * j + 1] = b_ - math.pi
    v = np.empty(n2)
    for i in range(n2):
        acc = y[i]
        for j in range(i):
            acc -= L[i, j] * v[j]
        v[i] = acc / L[i, i]
    for i in range(d):
        acc = 0.0
        for r_ in range(n2):
            acc += W[r_, i] * v[r_]
        x[i] += acc
    nis = 0.0
    for r_ in range(n2):
        nis += v[r_] * v[r_]
    for i in range(d):
        for j in range(i, d):
            acc = 0.0
            for r_ in range(n2):
                acc += W[r_, i] * W[r_, j]
            P[i, j] -= acc
            if j != i:
                P[j, i] = P[i, j]
    return nis

def record_updates(n_steps: int = 3000) -> list:
    """(filter before the update, slots, stacked z) of every update with k > 0 that the env's own
    filter makes in ``n_steps`` circuit steps: ``EKFSLAM._update`` is wrapped while they run."""
    cases, original = [], EKFSLAM._update

    def recording(self, slots, z):
        if len(slots):
            cases.append((copy.deepcopy(self), slots.copy(), z.copy()))
        original(self, slots, z)

    EKFSLAM._update = recording
    try:
        _run(gymnasium.make(ENV_IDS["circuit"]), _policy(360, 0), n_steps, seed=0)
    finally:
        EKFSLAM._update = original
    return cases


cases = record_updates()
print(len(cases), "updates, k =", sorted({len(s) for _, s, _ in cases}), "d up to", max(f.P.shape[0] for f, _, _ in cases))
drift_x, drift_p, t_np, t_nb = 0.0, 0.0, 0.0, 0.0
for i, (f, slots, z) in enumerate(cases):
    a, b = copy.deepcopy(f), copy.deepcopy(f)
    t = time.perf_counter()
    a._update(slots, z)
    t_np += time.perf_counter() - t
    R = a._stacked_R[len(slots)]  # the block-diagonal R the library's update built
    xb, Pb = b.x[:, 0].copy(), b.P.copy()
    if i == 0:
        sparse_update(xb.copy(), Pb.copy(), slots, z, R)  # compile (or load the cache) outside the clock
    t = time.perf_counter()
    sparse_update(xb, Pb, slots, z, R)
    t_nb += time.perf_counter() - t
    drift_x = max(drift_x, float(np.max(np.abs(xb - a.x[:, 0]))))
    drift_p = max(drift_p, float(np.max(np.abs(Pb - a.P) / np.maximum(np.abs(a.P), 1e-300))))
n = len(cases)
print(f"numpy/LAPACK update {t_np / n * 1e6:.1f} us, numba {t_nb / n * 1e6:.1f} us ({t_np / t_nb:.1f}x); "
      f"max |dx| {drift_x:.2e} m, max relative |dP| {drift_p:.2e}; bit for bit: {drift_x == 0 and drift_p == 0}")
