"""Rules that push Gaussian moments through a nonlinearity ``y = f(z)``: pluggable strategies.

An activation (:mod:`trustnav_core.moments.activations`) supplies ``f`` and its derivative or
Jacobian; a rule turns the input moments into output moments. Two rules ship here:

- :class:`TaylorRule` — the paper's first-order rule, Eq. 8: ``μ_y = f(μ_z)``,
  ``Σ_y = J Σ_z Jᵀ`` with ``J`` the Jacobian at ``μ_z``. Exact for affine ``f``; for a smooth
  ``f`` its error is O(σ²) relative as σ → 0 (book chapter 2 measures it).
- :class:`MonteCarloRule` — the reference: ``n_samples`` reparameterised samples of the input,
  ``f`` applied, sample moments returned in the input's structure (differentiable).

Later rules subclass :class:`MomentRule` and are registered with :func:`register_rule` so that
``ReLU(rule="unscented")`` finds them: ``"unscented"``, ``"unscented-joint"``
(:mod:`trustnav_core.moments.unscented`), ``"exact-relu"``, ``"exact-relu-linear"``
(:mod:`trustnav_core.moments.exact_relu`); book chapter 10 compares them.
"""

from __future__ import annotations

from typing import Callable

import torch

from trustnav_core.moments.gaussian import BlockGaussian, DiagGaussian, Gaussian, LowRankGaussian

__all__ = ["MomentRule", "TaylorRule", "MonteCarloRule", "RULES", "register_rule", "resolve_rule"]


class MomentRule:
    """Strategy interface. ``elementwise(act, g)`` for ``f`` applied entrywise (any moment type in,
    the same type out); ``vector(act, g)`` for vector maps such as softmax (``Gaussian`` out)."""

    name = "abstract"

    def elementwise(self, act, g):
        raise NotImplementedError

    def vector(self, act, g):
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


class TaylorRule(MomentRule):
    """First-order Taylor rule (Eq. 8). Elementwise ``f``: ``var · f'(μ)²`` on a DiagGaussian and
    ``diag(f'(μ)) Σ diag(f'(μ))`` on a full or block covariance; O(size of the covariance)."""

    name = "taylor"

    def elementwise(self, act, g):
        if isinstance(g, DiagGaussian):
            return DiagGaussian._trusted(*act.f_and_scaled_var(g.mean, g.var))
        return g._scale(*act.f_and_derivative(g.mean))

    def vector(self, act, g):
        if not isinstance(g, (DiagGaussian, Gaussian)):
            raise TypeError(f"{type(act).__name__} needs a Gaussian or DiagGaussian over the last dim, got {type(g).__name__}")
        mean, cov = act.f_and_sandwich(g.mean, torch.diag_embed(g.var) if isinstance(g, DiagGaussian) else g.cov)
        return Gaussian._trusted(mean, torch.add(cov, cov.transpose(-1, -2)).mul_(0.5))  # J Σ Jᵀ, symmetric to the last bit


def _sample_cov(x: torch.Tensor, mean: torch.Tensor) -> torch.Tensor:
    c = x - mean
    return torch.einsum("s...i,s...j->...ij", c, c) / (x.shape[0] - 1)


class MonteCarloRule(MomentRule):
    """Monte Carlo reference rule: sample the input ``n_samples`` times, apply ``f``, return the
    sample mean and (unbiased) covariance in the input's structure. Cost O(n_samples × size).

    ``generator`` (a ``torch.Generator``) makes it reproducible. Standard errors are not returned
    here; the checks compute them with :func:`trustnav_core.checks.sample_moments`.
    """

    name = "mc"

    def __init__(self, n_samples: int = 10_000, generator: torch.Generator | None = None):
        if not isinstance(n_samples, int) or n_samples < 2:
            raise ValueError(f"n_samples must be an int >= 2, got {n_samples!r}")
        self.n_samples = n_samples
        self.generator = generator

    def _draw(self, g):
        return g.sample(self.n_samples, self.generator)

    def elementwise(self, act, g):
        y = act.f(self._draw(g))
        mean = y.mean(0)
        if isinstance(g, DiagGaussian):
            return DiagGaussian(mean, y.var(0))
        if isinstance(g, BlockGaussian):
            return BlockGaussian(mean, _sample_cov(y, mean))
        if isinstance(g, LowRankGaussian):  # sample covariance over the flat event, cut to g's rank
            flat = y.reshape(y.shape[0], *g.batch_shape, g.n)
            return LowRankGaussian.from_cov(mean, _sample_cov(flat, flat.mean(0)), g.rank, g.event_ndim)
        return Gaussian(mean, _sample_cov(y, mean))

    def vector(self, act, g):
        if isinstance(g, BlockGaussian):
            raise TypeError(f"{type(act).__name__} needs a Gaussian or DiagGaussian over the last dim")
        y = act.f(self._draw(g))
        mean = y.mean(0)
        return Gaussian(mean, _sample_cov(y, mean))

    def __repr__(self) -> str:
        return f"MonteCarloRule(n_samples={self.n_samples})"


RULES: dict[str, Callable[[], MomentRule]] = {"taylor": TaylorRule, "mc": MonteCarloRule}


def register_rule(name: str, factory: Callable[[], MomentRule]) -> None:
    """Make ``rule=name`` available to every activation (e.g. a later ``"unscented"``)."""
    if not isinstance(name, str) or not name:
        raise ValueError("rule name must be a non-empty string")
    RULES[name] = factory


def resolve_rule(rule) -> MomentRule:
    """A rule instance unchanged, or a registered name turned into a fresh instance."""
    if isinstance(rule, MomentRule):
        return rule
    if isinstance(rule, str):
        if rule not in RULES:
            raise ValueError(f"unknown moment rule {rule!r}; registered: {sorted(RULES)}")
        return RULES[rule]()
    raise TypeError(f"rule must be a MomentRule or one of {sorted(RULES)}, got {type(rule).__name__}")
