"""The attack audit on states (book chapter 10b): FGSM vs PGD (vs EOT for the sampled baselines).

:func:`attack_audit` attacks a batch of real states of one agent with every attack at every ε and
measures, per (attack, ε), what the attack is *for*: how far the clean action's objective ℓ_t
drops (mean over frames) and how often the greedy action changes (flip rate). If a stronger
attack (more steps, averaged gradients) lowers ℓ_t or flips actions much more than FGSM, the FGSM
numbers of Tables 3–4 understated the attack — the robustness they show is partly gradient masking.

For a sampled policy (``agent.sampled_policy``) both measurements are random; the audit evaluates
ℓ_t as the mean over ``eval_samples`` forwards and the greedy action from one forward with a fixed
reseed per call, and reports the flip rate of the clean states against themselves (two reseeded
forwards) as ``flip_floor`` — the part of the flips that is sampling noise, not attack.
"""

from __future__ import annotations

import numpy as np

__all__ = ["ATTACK_NAMES", "attack_audit", "audit_summary"]

ATTACK_NAMES = ("fgsm", "pgd", "eot-fgsm", "eot-pgd")  # eot-*: only for sampled policies


def _greedy(agent, obs: np.ndarray, seed: int) -> np.ndarray:
    if getattr(agent, "sampled_policy", False):
        agent.reseed(seed)
    return agent.action_distribution(obs).mean.argmax(-1).numpy()


def attack_audit(agent, frames: np.ndarray, eps_values=(0.01, 0.05, 0.1), *, steps: int = 10, eot_samples: int = 8,
                 eval_samples: int = 32, seed: int = 0, part: str = "all"):
    """One row per (attack, ε): ``agent``, ``attack``, ``eps``, ``frames``, ``objective_clean`` and
    ``objective_after`` (mean ℓ_t over frames [nats]), ``drop`` (their difference), ``flip_rate``
    (share of frames whose greedy action changed), ``flip_floor`` (the clean-vs-clean rate; 0 for a
    deterministic policy), ``gradients`` (gradient evaluations per frame). ``frames [N, 363]``.

    Attacks: ``fgsm`` (Eq. 19, corrected sign), ``pgd`` (``steps`` iterations, step 2.5 ε/steps), and
    for a sampled policy ``eot-fgsm`` / ``eot-pgd`` (``eot_samples`` forwards averaged per gradient).
    A sampled agent's generator is reseeded from ``seed`` before each attack (reproducible rows).
    """
    import pandas as pd

    from trustnav_core.attacks.fgsm import fgsm_details
    from trustnav_core.attacks.pgd import attack_objective_values, expected_gradient, pgd_details

    frames = np.asarray(frames, dtype=np.float32)
    if frames.ndim != 2:
        raise ValueError(f"frames must be [N, n], got shape {frames.shape}")
    sampled = bool(getattr(agent, "sampled_policy", False))

    def reseed(s):
        if sampled:
            agent.reseed(s)

    attacks = ["fgsm", "pgd"] + (["eot-fgsm", "eot-pgd"] if sampled else [])
    clean_action = _greedy(agent, frames, seed)
    floor = float(np.mean(_greedy(agent, frames, seed + 1) != clean_action)) if sampled else 0.0
    reseed(seed + 2)
    ell_clean = attack_objective_values(agent, frames, clean_action, eval_samples if sampled else 1)
    # Every PGD / EOT attack starts with the same clean-state gradient at every ε (same states, action
    # and reseed): computed once per number of samples, together with the generator state it leaves,
    # which each attack restores — so the iterates draw exactly what a fresh computation would.
    starts = {}

    def start_of(samples: int):
        if samples not in starts:
            reseed(seed + 3)
            ell0, grad0, _ = expected_gradient(agent, frames, clean_action, samples)
            starts[samples] = (ell0, grad0, agent.generator.get_state() if sampled else None)
        ell0, grad0, state = starts[samples]
        if sampled:
            agent.generator.set_state(state)
        return ell0, grad0

    rows = []
    for eps in eps_values:
        for name in attacks:
            if name == "fgsm":
                reseed(seed + 3)
                adv, grads = fgsm_details(agent, frames, eps, action=clean_action).adversarial, 1
            else:
                n_steps = 1 if name == "eot-fgsm" else steps
                samples = eot_samples if name.startswith("eot") else 1
                # ℓ_t at the result is measured below with its own reseed: PGD's own final objective is not needed
                adv = pgd_details(agent, frames, eps, steps=n_steps, samples=samples, action=clean_action,
                                  start=start_of(samples), final_objective=False).adversarial
                grads = n_steps * samples
            reseed(seed + 2)
            ell = attack_objective_values(agent, adv, clean_action, eval_samples if sampled else 1)
            flips = float(np.mean(_greedy(agent, adv, seed) != clean_action))
            rows.append({"agent": agent.name, "attack": name, "eps": float(eps), "frames": len(frames),
                         "objective_clean": float(ell_clean.mean()), "objective_after": float(ell.mean()),
                         "drop": float(ell_clean.mean() - ell.mean()), "flip_rate": flips, "flip_floor": floor,
                         "gradients": grads})
    if sampled:
        agent.reseed(None)
    return pd.DataFrame(rows)


def audit_summary(audit):
    """One row per (agent, ε) from :func:`attack_audit` rows: FGSM's drop and flip rate, the
    strongest other attack's (``best_attack``: the largest drop among PGD / EOT-FGSM / EOT-PGD),
    their ratio ``best_over_fgsm`` (> 1: FGSM understated the attack) and the flip floor."""
    import pandas as pd

    rows = []
    for (agent, eps), g in audit.groupby(["agent", "eps"], sort=False):
        g = g.set_index("attack")
        others = g.drop(index="fgsm")
        best = others["drop"].idxmax()
        rows.append({"agent": agent, "eps": eps, "drop_fgsm": g.loc["fgsm", "drop"], "best_attack": best,
                     "drop_best": others.loc[best, "drop"], "best_over_fgsm": others.loc[best, "drop"] / g.loc["fgsm", "drop"],
                     "flips_fgsm": g.loc["fgsm", "flip_rate"], "flips_best": others.loc[best, "flip_rate"],
                     "flip_floor": g.loc["fgsm", "flip_floor"]})
    return pd.DataFrame(rows)
