"""trustnav_core: the library behind the Trust-Nav executable textbook.

Subpackages (one concept each; each chapter of the book ends with the map paper → code → checks):

- :mod:`trustnav_core.moments`     Gaussian moment propagation through variational layers (Eq. 2–8, 16).
- :mod:`trustnav_core.world`       pymunk TurtleBot3 world behind the gymnasium API (§4.1).
- :mod:`trustnav_core.slam`        EKF-SLAM on filterpy and the D-optimality criterion (Eq. 1, 10).
- :mod:`trustnav_core.agents`      Trust-Nav and Det-Nav actor-critic agents (Eq. 9, 14–18, Alg. 1).
- :mod:`trustnav_core.attacks`     Gaussian noise, FGSM and SNR (Eq. 19–20).
- :mod:`trustnav_core.experiments` the robustness study (Tables 3–4, Figs. 3–6).
- :mod:`trustnav_core.checks`      Monte Carlo / finite-difference check results shared by book and tests.

Importing the package registers the gymnasium environment ids (``trustnav/TurtleBot-v0`` …);
registration is by entry-point string, so it does not import pymunk or torch. It also raises
glibc's malloc thresholds so that freed tensors stay in the process (:mod:`trustnav_core._malloc`
says why and what it measured).
"""

# first: the reproducibility mode's variables must be set before torch, numpy and numba load
from trustnav_core import reproducible as _reproducible

_reproducible.apply()

from trustnav_core._install import check_installation  # noqa: E402

__version__ = "0.1.0"

from trustnav_core import _registration  # noqa: E402,F401  (side effect: gymnasium ids)
from trustnav_core._malloc import keep_freed_memory  # noqa: E402

keep_freed_memory()

__all__ = ["check_installation", "__version__"]
