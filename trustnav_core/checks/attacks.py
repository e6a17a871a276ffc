"""Numerical checks of the attacks: FGSM (Eq. 19) and the SNR (Eq. 20); book chapter 8.

- :func:`check_eq19_linf` — before clipping, every entry of the FGSM step is 0 or ±ε and the
  largest is ε: ‖s_adv − s‖∞ = ε (and the smallest non-zero |step| is ε too).
- :func:`check_eq19_box` — the clipped adversarial state lies in [0, 1].
- :func:`check_eq19_first_order` — the clean action's log-likelihood changes by the first-order
  prediction ``−ε‖∇_s ℓ‖₁`` for small ε (the attack lowers it): the first-order part of the measured
  change, isolated by Richardson extrapolation from the steps ε and ε/2 (as the finite-difference
  checks of :mod:`trustnav_core.checks.agents` do), against the prediction, with the second-order
  term as error bar. The printed sign of Eq. 19 raises ℓ by the same amount and fails by orders of
  magnitude.
- :func:`check_eq20_known_power` — :func:`~trustnav_core.attacks.snr_db` returns k dB for a
  perturbation built with power ‖s‖²·10^(−k/10).
- :func:`check_eq20_fgsm_power` — the nominal FGSM SNR is 10 log10(‖s‖² / (ε² · #{∇ℓ ≠ 0})).
- :func:`check_gaussian_noise_power` — Monte Carlo: the drawn noise has E‖σn‖² = d σ² (σ is a
  standard deviation, as Table 2 says), z-score from the samples.

Each takes the formula under test as an argument (``attack=``, ``snr=``, ``noise=``), so the tests
feed it a wrong one and see it fail: :func:`fgm_unnormalised` (ε∇ℓ, no sign), :func:`fgsm_unclipped`,
:func:`fgsm_printed` (Eq. 19 as printed), :func:`snr_amplitude_db` (10 log10 of a norm ratio),
:func:`noise_variance_as_std`.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from trustnav_core.attacks.fgsm import FGSMResult, fgsm_details, objective_gradient
from trustnav_core.attacks.noise import gaussian_noise
from trustnav_core.attacks.snr import snr_db, snr_db_from_noise
from trustnav_core.checks.result import CheckResult

__all__ = ["check_eq19_linf", "check_eq19_box", "check_eq19_first_order", "first_order_table", "action_flip_table",
           "check_eq20_known_power", "check_eq20_fgsm_power", "check_gaussian_noise_power",
           "fgm_unnormalised", "fgsm_unclipped", "fgsm_printed", "snr_amplitude_db", "noise_variance_as_std",
           "F64_ROUNDOFF", "F32_ULP"]

F64_ROUNDOFF = 4 * np.finfo(np.float64).eps  # round-off of one float64 add/subtract near 1
F32_ULP = float(np.finfo(np.float32).eps)  # float32 unit round-off: the agents' forward runs in float32
ROUNDOFF_ULPS = 16  # ℓ's float32 round-off floor, in ulps of |ℓ| + 1


# ---------------------------------------------------------------------------------- wrong formulas
def fgsm_printed(agent, obs, eps, **kw) -> FGSMResult:
    """Eq. 19 exactly as printed: ``s + ε sign(∇_s ℓ)`` (raises the clean action's likelihood)."""
    kw.pop("printed_sign", None)
    return fgsm_details(agent, obs, eps, printed_sign=True, **kw)


def fgsm_unclipped(agent, obs, eps, **kw) -> FGSMResult:
    """FGSM without the [0, 1] clip (violates the box constraint of Eq. 19)."""
    kw["clip"] = False
    return fgsm_details(agent, obs, eps, **kw)


def fgm_unnormalised(agent, obs, eps, *, clip: bool = True, part: str = "all", action=None, printed_sign=False) -> FGSMResult:
    """A wrong attack: the raw gradient step ``s − ε ∇ℓ`` (no sign): its ℓ∞ size is not ε."""
    x = np.atleast_2d(np.asarray(obs))
    res = fgsm_details(agent, x, eps, clip=clip, part=part, action=action)
    step = -eps * res.gradient
    unclipped = x.astype(np.float64) + step
    adv = np.clip(unclipped, 0, 1) if clip else unclipped
    return FGSMResult(adv.astype(x.dtype), unclipped, step, res.gradient, res.action, res.objective, eps, False)


def snr_amplitude_db(clean, perturbed) -> np.ndarray:
    """A wrong SNR: ``10 log10(‖s‖ / ‖δ‖)`` (an amplitude ratio in power decibels; half the dB)."""
    s = np.asarray(clean, dtype=np.float64)
    d = np.asarray(perturbed, dtype=np.float64) - s
    return 10 * np.log10(np.linalg.norm(s, axis=-1) / np.linalg.norm(d, axis=-1))


def noise_variance_as_std(obs, std, rng, **kw):
    """A wrong noise: ``std`` used as a variance (σ = √std), i.e. N(0, std) instead of N(0, std²)."""
    return gaussian_noise(obs, float(np.sqrt(std)), rng, **kw)


# ---------------------------------------------------------------------------------- Eq. 19
def _frames(obs) -> np.ndarray:
    x = np.asarray(obs)
    return x[None] if x.ndim == 1 else x


def check_eq19_linf(agent, obs, eps: float, attack: Callable = fgsm_details, k: float = 5.0) -> CheckResult:
    """Before clipping: ``max_i |step_i| = ε`` and ``min_{i: step_i ≠ 0} |step_i| = ε`` per frame.

    ``obs [n]`` or ``[B, n]``; 2B entries. The error bar is float64 round-off (the step is
    computed as ``unclipped − s`` from the attack's own output).
    """
    x = _frames(obs)
    res = attack(agent, x, eps, clip=True)
    step = res.unclipped - x.astype(np.float64)
    a = np.abs(step)
    nz = np.where(a > 0, a, np.inf)
    estimate = np.concatenate([a.max(-1), nz.min(-1)])
    analytic = np.full_like(estimate, eps)
    stderr = np.full_like(estimate, F64_ROUNDOFF * (1.0 + eps))
    return CheckResult(f"Eq. 19 ℓ∞ distance before clipping = ε = {eps:g} ({len(x)} frames)", analytic, estimate,
                       stderr, k=k, notes="max and smallest non-zero |s_adv − s| per frame, float64 round-off")


def check_eq19_box(agent, obs, eps: float, attack: Callable = fgsm_details, k: float = 5.0) -> CheckResult:
    """The adversarial state lies in [0, 1]: per frame, the largest excursion outside is 0."""
    x = _frames(obs)
    res = attack(agent, x, eps, clip=True)
    adv = np.asarray(res.adversarial, dtype=np.float64)
    excursion = np.maximum(np.maximum(-adv, adv - 1.0), 0.0).max(-1)
    outside_before = int((np.asarray(res.unclipped) < 0).sum() + (np.asarray(res.unclipped) > 1).sum())
    return CheckResult(f"Eq. 19 clipped state in [0, 1] (ε = {eps:g}, {len(x)} frames)", np.zeros_like(excursion),
                       excursion, np.full_like(excursion, F64_ROUNDOFF), k=k,
                       notes=f"{outside_before} entries were outside [0, 1] before clipping")


def _loglik(agent, obs: np.ndarray, action: np.ndarray) -> np.ndarray:
    ell, _, _ = objective_gradient(agent, obs, action)
    return ell


def check_eq19_first_order(agent, obs, eps: float, attack: Callable = fgsm_details, k: float = 5.0,
                           part: str = "all") -> CheckResult:
    """The clean action's ℓ drops by ``ε‖∇_s ℓ‖₁`` to first order: ``ℓ(s_adv) − ℓ(s) = −ε‖∇ℓ‖₁ + O(ε²)``.

    ``attack(agent, obs, eps, clip=False, part=...)`` is the step under test (unclipped: the
    first-order statement is about ``s ∓ ε sign ∇ℓ``; clipping removes part of the step). With
    ``Δ(ε) = ℓ(s_adv(ε); a) − ℓ(s; a)`` for the clean greedy action a, Richardson extrapolation of
    the steps ε and ε/2 isolates the first-order part of the change, ``4Δ(ε/2) − Δ(ε)`` (its error is
    O(ε³)); it is compared with the prediction ``−ε‖∇ℓ‖₁`` per frame. The error bar is the size of
    the second-order term itself, ``|Δ(ε) − 2Δ(ε/2)|`` (a generous bound on the O(ε³) error), plus
    float32 round-off of ℓ (``ROUNDOFF_ULPS`` ulps of |ℓ| + 1, for each of the three evaluations).
    The printed sign leaves the first-order part at +ε‖∇ℓ‖₁ and fails by |z| ≈ 2ε‖∇ℓ‖₁ / second-order term.
    """
    x = _frames(obs)
    full = attack(agent, x, eps, clip=False, part=part)
    half = attack(agent, x, eps / 2, clip=False, part=part)
    a = full.action
    ell0 = _loglik(agent, x, a)
    d_full = _loglik(agent, full.adversarial, a) - ell0
    d_half = _loglik(agent, half.adversarial, a) - ell0
    g = full.gradient if part == "all" else full.gradient * (np.abs(full.step) > 0)
    predicted = -eps * np.abs(g).sum(-1)
    first_order = 4.0 * d_half - d_full
    second_order = np.abs(d_full - 2.0 * d_half)
    roundoff = 3 * 5 * ROUNDOFF_ULPS * F32_ULP * (np.abs(ell0) + 1.0)  # 3 evaluations, weights 4 and 1
    return CheckResult(f"Eq. 19 first-order drop of ℓ, ε = {eps:g} ({len(x)} frames)", predicted, first_order,
                       second_order + roundoff, k=k,
                       notes="Richardson first-order part 4Δ(ε/2) − Δ(ε) vs −ε‖∇ℓ‖₁; "
                             "error bar: the second-order term + float32 round-off")


def first_order_table(agent, obs, eps_values=(1e-4, 1e-3, 1e-2, 5e-2, 1e-1), part: str = "all") -> list[dict]:
    """For each ε: mean over frames of the predicted change −ε‖∇ℓ‖₁, of the measured Δℓ with the
    corrected sign and with the printed sign (both unclipped), of Δℓ with clipping, and the ratios
    of the mean changes to the mean prediction (1 and −1 to first order)."""
    x = _frames(obs)
    rows = []
    for eps in eps_values:
        cor = fgsm_details(agent, x, eps, clip=False, part=part)
        a = cor.action
        ell0 = _loglik(agent, x, a)
        pri = fgsm_details(agent, x, eps, clip=False, part=part, printed_sign=True, action=a)
        clp = fgsm_details(agent, x, eps, clip=True, part=part, action=a)
        pred = -eps * np.abs(cor.gradient * (np.abs(cor.step) > 0)).sum(-1)
        d_cor = _loglik(agent, cor.adversarial, a) - ell0
        d_pri = _loglik(agent, pri.adversarial, a) - ell0
        d_clp = _loglik(agent, clp.adversarial, a) - ell0
        rows.append({"eps": eps, "predicted −ε‖∇ℓ‖₁": pred.mean(), "Δℓ corrected": d_cor.mean(),
                     "Δℓ printed": d_pri.mean(), "Δℓ corrected, clipped": d_clp.mean(),
                     "corrected / predicted": float(d_cor.mean() / pred.mean()),
                     "printed / predicted": float(d_pri.mean() / pred.mean())})
    return rows


def action_flip_table(agent, obs, eps_values=(1e-4, 1e-3, 1e-2, 5e-2, 1e-1), part: str = "all") -> list[dict]:
    """For each ε: the share of frames whose greedy action changes under the corrected step and
    under the printed step (both clipped), and the mean clean-action probability μ_a[a] before and
    after each."""
    x = _frames(obs)
    rows = []
    for eps in eps_values:
        cor = fgsm_details(agent, x, eps, part=part)
        a = cor.action
        pri = fgsm_details(agent, x, eps, part=part, printed_sign=True, action=a)
        p0 = agent.action_distribution(x).mean.numpy()
        out = {"eps": eps, "μ_a[a] clean": float(p0[np.arange(len(a)), a].mean())}
        for name, res in (("corrected", cor), ("printed", pri)):
            p = agent.action_distribution(res.adversarial).mean.numpy()
            out[f"μ_a[a] {name}"] = float(p[np.arange(len(a)), a].mean())
            out[f"flipped {name}"] = float((p.argmax(-1) != a).mean())
        rows.append(out)
    return rows


# ---------------------------------------------------------------------------------- Eq. 20
def check_eq20_known_power(rng: np.random.Generator, snr: Callable = snr_db, targets=(-10.0, 0.0, 20.0, 40.0, 60.0),
                           n: int = 363, frames_per_target: int = 4, k: float = 5.0) -> CheckResult:
    """Random clean states in [0, 1]^n and random perturbations scaled to power ‖s‖²·10^(−k/10):
    ``snr(clean, clean + δ)`` must return k dB (float64; error bar: round-off of the dB value)."""
    analytic, estimate = [], []
    for target in targets:
        s = rng.uniform(0, 1, size=(frames_per_target, n))
        d = rng.standard_normal((frames_per_target, n))
        scale = np.sqrt(np.sum(s * s, -1) * 10 ** (-target / 10) / np.sum(d * d, -1))
        d *= scale[:, None]
        estimate.append(np.asarray(snr(s, s + d), dtype=np.float64))
        analytic.append(np.full(frames_per_target, target))
    analytic, estimate = np.concatenate(analytic), np.concatenate(estimate)
    stderr = 1e-9 * (1.0 + np.abs(analytic))  # ~1e6 ulps of slack: round-off of log10 and of ‖s + δ − s‖
    return CheckResult(f"Eq. 20 SNR of a known-power perturbation ({len(analytic)} frames)", analytic, estimate, stderr,
                       k=k, notes="targets " + ", ".join(f"{t:g}" for t in targets) + " dB")


def check_eq20_fgsm_power(agent, obs, eps: float, snr: Callable = snr_db, k: float = 5.0) -> CheckResult:
    """Nominal FGSM SNR: ``snr(s, s − ε sign ∇ℓ)`` (unclipped) must equal
    ``10 log10(‖s‖² / (ε² · #{i: ∂ℓ/∂s_i ≠ 0}))`` per frame (float64; error bar: round-off)."""
    x = _frames(obs)
    res = fgsm_details(agent, x, eps, clip=False)
    s = x.astype(np.float64)
    nnz = (res.gradient != 0).sum(-1)
    analytic = 10 * np.log10(np.sum(s * s, -1) / (eps**2 * nnz))
    estimate = np.asarray(snr(s, res.unclipped), dtype=np.float64)
    return CheckResult(f"Eq. 20 nominal FGSM SNR, ε = {eps:g} ({len(x)} frames)", analytic, estimate,
                       np.full_like(analytic, 1e-9 * (1 + np.abs(analytic).max())), k=k)


def check_gaussian_noise_power(obs, std: float, rng: np.random.Generator, n_draws: int = 4000,
                               noise: Callable = gaussian_noise, k: float = 5.0) -> CheckResult:
    """Monte Carlo, float64: the unclipped perturbation ``σn`` drawn by ``noise`` has per-entry mean 0
    and ``E‖σn‖²/(dσ²) = 1``; the nominal SNR is therefore 10 log10(‖s‖²/(dσ²)) on average
    in power. Two entries (mean, normalised power), standard errors from the samples."""
    s = np.asarray(obs, dtype=np.float64)
    if s.ndim != 1:
        raise ValueError(f"obs must be one frame [n], got {s.shape}")
    d = s.size
    batch = np.broadcast_to(s, (n_draws, d)).copy()
    perturbed = noise(batch, std, rng, clip=False)
    delta = np.asarray(perturbed, dtype=np.float64) - batch
    mean_entry = delta.mean(-1) / std  # per draw: mean over entries / σ, expectation 0, variance 1/d
    power = np.sum(delta * delta, -1) / (d * std**2)  # expectation 1, variance 2/d
    estimate = np.array([mean_entry.mean(), power.mean()])
    stderr = np.array([mean_entry.std(ddof=1), power.std(ddof=1)]) / np.sqrt(n_draws)
    return CheckResult(f"Gaussian noise σ = {std:g}: mean 0 and E‖δ‖²/(dσ²) = 1", np.array([0.0, 1.0]), estimate,
                       stderr, k=k, n_samples=n_draws)
