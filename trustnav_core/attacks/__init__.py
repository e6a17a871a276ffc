"""Test-time perturbations of the state: Gaussian noise, FGSM (Eq. 19) and their SNR (Eq. 20).

Book chapter 8. Modules (one concept each):

- :mod:`.noise`       :func:`gaussian_noise` — additive N(0, σ²) noise, clipped to [0, 1] (Table 2 stds)
- :mod:`.fgsm`        :func:`fgsm` — the fast gradient sign attack of Eq. 19 *with the corrected sign*
- :mod:`.pgd`         :func:`pgd`, :func:`eot_fgsm`, :func:`eot_pgd` — the attack audit (chapter 10b):
  multi-step projected gradient and expectation over transformation, same objective and sign as FGSM
- :mod:`.snr`         :func:`snr_db` — Eq. 20 per frame, signal = the clean state, noise = the
  perturbation actually applied
- :mod:`.transforms`  a batched :class:`Perturbation` for the sweep's decider, and
  :func:`make_transform`, the same as an ``obs_transform`` hook of :func:`~trustnav_core.experiments.evaluate.evaluate_agent`

Which part of the observation is perturbed: by default the whole state s_t (the 360 normalised
LiDAR ranges *and* the normalised EKF pose), because that is the paper's s_t (§4.1: "LiDAR scan
data and robot pose estimates, all normalised to [0, 1]"), the variable Eq. 19 differentiates and
the signal of Eq. 20. ``part="ranges"`` perturbs the ranges only (sensor noise alone).
"""

from __future__ import annotations

from trustnav_core.attacks.fgsm import FGSMResult, fgsm, fgsm_details
from trustnav_core.attacks.noise import PARTS, gaussian_noise, part_mask
from trustnav_core.attacks.pgd import PGDResult, eot_fgsm, eot_pgd, pgd, pgd_details
from trustnav_core.attacks.snr import snr_db, snr_db_from_noise
from trustnav_core.attacks.transforms import ATTACKS, PERTURBATIONS, Perturbation, make_transform

__all__ = ["gaussian_noise", "fgsm", "fgsm_details", "FGSMResult", "snr_db", "snr_db_from_noise", "part_mask",
           "PARTS", "PERTURBATIONS", "Perturbation", "make_transform", "pgd", "pgd_details", "PGDResult",
           "eot_fgsm", "eot_pgd", "ATTACKS"]
