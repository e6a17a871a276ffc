"""Numerical checks shared by the book and the tests (book chapter 1 shows the first, on Eq. 7).

A check compares an analytic value with an estimate (Monte Carlo, finite differences) and carries
the estimate's own standard error, so that the verdict is a z-score, not a tolerance picked from
the air. Chapters display :class:`CheckResult`; tests assert ``result.passed``; a companion test
feeds each check a wrong formula and asserts that it fails.

Submodules hold the checks of one subsystem (``checks.moments``, ``checks.slam`` …).
"""

from __future__ import annotations

from trustnav_core.checks.result import ApproximationReport, CheckFailed, CheckResult, sample_moments

__all__ = ["CheckResult", "CheckFailed", "ApproximationReport", "sample_moments"]
