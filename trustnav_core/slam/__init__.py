"""EKF-SLAM and the D-optimality criterion (paper Eq. 1 and the Σ_s of Eq. 10).

- :func:`d_optimality` — Eq. 1, ``exp(mean(log eig Σ))``, stable for large d and tiny scales.
- :class:`EKFSLAM` — pose + 2 coordinates per landmark, range–bearing updates, known data
  association, state augmentation with cross-covariances; a Cholesky-form update restricted to the
  columns the readings touch, held equal to filterpy's ``ExtendedKalmanFilter.update`` by the tests.
- :mod:`trustnav_core.slam.models` — motion / observation models and their Jacobians.

Book chapter 6 derives and checks all of it.
"""

from trustnav_core.slam.optimality import d_optimality
from trustnav_core.slam.ekf import EKFSLAM

__all__ = ["d_optimality", "EKFSLAM"]
