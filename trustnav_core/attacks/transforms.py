"""Perturbations as plug-ins: batched for the sweep's decider, and as ``obs_transform`` hooks.

Book chapters 8 and 9.

- :class:`Perturbation` ``(kind, level, part)`` — ``apply(agent, obs [B, n], rngs)`` perturbs a batch
  of frames (one per lockstep episode, each with its own generator) and returns what the agent
  sees plus per-frame SNR (Eq. 20) of the applied and of the nominal (unclipped) perturbation.
- :func:`make_transform` — the same perturbation as an ``obs_transform(obs, agent, rng)`` callable
  for :func:`~trustnav_core.experiments.evaluate.evaluate_agent`; it keeps the per-frame SNR of the
  frames it perturbed in ``.snr_db`` / ``.snr_db_nominal`` (the tests compare it with the sweep).
"""

from __future__ import annotations

import numpy as np

from trustnav_core.attacks.fgsm import CommonObjective, fgsm_details
from trustnav_core.attacks.noise import PARTS, check_count, check_level, gaussian_noise
from trustnav_core.attacks.pgd import pgd_details
from trustnav_core.attacks.snr import snr_db, snr_db_from_noise

__all__ = ["PERTURBATIONS", "Perturbation", "PerturbedFrames", "apply_perturbations", "ObsTransform", "make_transform",
           "ATTACKS", "PGD_STEPS"]

PERTURBATIONS = ("none", "gaussian", "fgsm", "pgd", "fgsm-common", "pgd-common")
PGD_STEPS = 10  # default PGD iterations of the "pgd" perturbation (step size 2.5 ε / steps)
ATTACKS = ("fgsm", "pgd", "fgsm-common", "pgd-common")  # the gradient attacks (ε-levels in [0, 1], an attacked clean action)
# "-common": the same attack on one objective for every agent, log μ_a of the clean greedy action
# (:class:`~trustnav_core.attacks.fgsm.CommonObjective`; chapter 9), instead of the agent's own ℓ


class PerturbedFrames:
    """Output of :meth:`Perturbation.apply`: ``seen [B, n]`` (what the agent sees), ``snr_db [B]``
    (Eq. 20, applied perturbation; +inf for ``none``), ``snr_db_nominal [B]`` (unclipped σn or
    ε·sign(∇ℓ); for PGD the final iterate's displacement, which is inside the ball already),
    ``clean_action [B]`` (the attacked action of FGSM/PGD frames, −1 elsewhere; None if none)."""

    __slots__ = ("seen", "snr_db", "snr_db_nominal", "clean_action")

    def __init__(self, seen, snr, snr_nominal, clean_action=None):
        self.seen, self.snr_db, self.snr_db_nominal, self.clean_action = seen, snr, snr_nominal, clean_action


class Perturbation:
    """A test-time perturbation of the state: ``kind`` ∈ {"none", "gaussian", "fgsm", "pgd",
    "fgsm-common", "pgd-common"}, ``level`` (σ for Gaussian noise, ε for the attacks; Table 2),
    ``part`` ∈ {"all", "ranges"}. The ``-common`` attacks differentiate log μ_a instead of the
    agent's own objective (:class:`~trustnav_core.attacks.fgsm.CommonObjective`).

    ``clip`` (Gaussian only): ``True`` (default) clips s + σn to the observation box [0, 1];
    ``False`` is the zero-mean noise s̃ = s + σn of the paper's "additive Gaussian noise" (the
    claims study's primary perturbation). Clipping biases a short range long (E[s̃ − s] > 0 for
    s ≲ σ) and the 1.0 of a beam without a return short. The attacks keep their box clip whatever
    ``clip`` is (an attack is bounded by what the sensor can report), so ``clip=False`` is refused
    for them rather than silently ignored.

    ``"pgd"``: :func:`~trustnav_core.attacks.pgd_details` with ``steps`` iterations (default 10,
    step 2.5 ε / steps, no random start: deterministic) and ``samples`` forwards per gradient (EOT;
    1 = plain PGD; more for the sampled baselines)."""

    def __init__(self, kind: str = "none", level: float = 0.0, part: str = "all", *, steps: int = PGD_STEPS,
                 samples: int = 1, clip: bool = True):
        if kind not in PERTURBATIONS:
            raise ValueError(f"perturbation must be one of {PERTURBATIONS}, got {kind!r}")
        if part not in PARTS:
            raise ValueError(f"part must be one of {PARTS}, got {part!r}")
        level = check_level(level, "level")
        if kind == "none" and level != 0.0:
            raise ValueError(f"perturbation 'none' takes level 0, got {level}")
        if kind in ATTACKS and level > 1.0:
            raise ValueError(f"an {kind.upper()} eps must lie in [0, 1] (the observation box), got {level}")
        steps, samples = check_count(steps, "steps"), check_count(samples, "samples")
        if not isinstance(clip, (bool, np.bool_)):
            raise TypeError(f"clip must be True or False, got {clip!r}")
        if not clip and kind in ATTACKS:
            raise ValueError(f"clip=False is for Gaussian noise; {kind.upper()} always clips to the observation box [0, 1]")
        self.kind, self.level, self.part = kind, level, part
        self.steps, self.samples = steps, samples
        self.clip = bool(clip)

    def __repr__(self) -> str:
        extra = f", steps={self.steps}, samples={self.samples}" if self.kind.startswith("pgd") else ""
        extra += "" if self.clip else ", clip=False"
        return f"Perturbation({self.kind!r}, {self.level:g}, part={self.part!r}{extra})"

    def apply(self, agent, obs: np.ndarray, rngs) -> PerturbedFrames:
        """Perturb ``obs [B, n]`` (float32, one frame per episode); ``rngs``: B generators (Gaussian
        noise draws row i from ``rngs[i]``, exactly as the per-episode ``obs_transform`` would)."""
        return apply_perturbations(agent, obs, rngs, [self] * len(obs))


def apply_perturbations(agent, obs: np.ndarray, rngs, perturbations) -> PerturbedFrames:
    """Perturb frame i of ``obs [B, n]`` with ``perturbations[i]`` (each frame its own level and kind,
    generator ``rngs[i]``). FGSM frames are attacked in one batched gradient (per-frame ε)."""
    obs = np.asarray(obs)
    b = obs.shape[0]
    if len(perturbations) != b or len(rngs) != b:
        raise ValueError(f"need one perturbation and one generator per frame: {b} frames, "
                         f"{len(perturbations)} perturbations, {len(rngs)} generators")
    seen = obs.copy()
    snr = np.full(b, np.inf)
    nominal = np.full(b, np.inf)
    clean_action = np.full(b, -1, dtype=np.int64)
    groups: dict[tuple, list[int]] = {}
    for i, p in enumerate(perturbations):
        if p.kind != "none":
            key = (p.kind, p.part) + ((p.steps, p.samples) if p.kind.startswith("pgd") else
                                      (p.clip,) if p.kind == "gaussian" else ())
            groups.setdefault(key, []).append(i)
    for (kind, part, *args), idx in groups.items():
        if kind == "gaussian":
            (clip,) = args
            for i in idx:
                seen[i], noise = gaussian_noise(obs[i], perturbations[i].level, rngs[i], part=part, clip=clip,
                                                return_noise=True)
                # unclipped, the applied perturbation is the nominal one (up to the float32 rounding
                # of what the agent sees), so both SNR columns agree
                nominal[i] = snr_db_from_noise(obs[i], noise)
        else:  # a gradient attack, all its frames in one batch (per-frame ε)
            target = CommonObjective(agent) if kind.endswith("-common") else agent
            eps = np.array([perturbations[i].level for i in idx])
            if kind.startswith("fgsm"):
                res = fgsm_details(target, obs[idx], eps, part=part)
                step = res.step
            else:
                steps, samples = args
                res = pgd_details(target, obs[idx], eps, steps=steps, samples=samples, part=part)
                step = res.adversarial.astype(np.float64) - obs[idx]
            seen[idx] = res.adversarial
            nominal[idx] = snr_db_from_noise(obs[idx], step)
            clean_action[idx] = res.action
        snr[idx] = snr_db(obs[idx], seen[idx])
    has_attack = any(key[0] in ATTACKS for key in groups)
    return PerturbedFrames(seen, snr, nominal, clean_action if has_attack else None)


class ObsTransform:
    """``obs_transform(obs, agent, rng) -> obs`` for :func:`evaluate_agent`, recording per-frame SNR."""

    def __init__(self, perturbation: Perturbation):
        self.perturbation = perturbation
        self.snr_db: list[float] = []
        self.snr_db_nominal: list[float] = []

    def __call__(self, obs, agent, rng):
        out = self.perturbation.apply(agent, np.asarray(obs)[None], [rng])
        self.snr_db.append(float(out.snr_db[0]))
        self.snr_db_nominal.append(float(out.snr_db_nominal[0]))
        return out.seen[0]

    def reset(self) -> None:
        self.snr_db.clear()
        self.snr_db_nominal.clear()


def make_transform(kind: str, level: float, part: str = "all", clip: bool = True) -> ObsTransform | None:
    """The ``obs_transform`` of ``kind`` ∈ {"none", "gaussian", "fgsm", "pgd"} (None for "none");
    ``clip``: see :class:`Perturbation` (Gaussian only)."""
    p = Perturbation(kind, level, part, clip=clip)
    return None if kind == "none" else ObsTransform(p)
