"""Moment-propagating activations (Eq. 8; book chapter 2).

Each activation maps a plain tensor to ``f(x)`` (deterministic-mean mode) and a moment type to
output moments through its ``rule`` (default ``"taylor"``, the first-order rule of Eq. 8; see
:mod:`trustnav_core.moments.rules`). Elementwise activations (ReLU, ELU, Tanh, Sigmoid) accept
and return every moment type unchanged in kind; :class:`Softmax` acts on the last dimension of a
``Gaussian`` or ``DiagGaussian`` and returns a full ``Gaussian`` whose covariance
``J Σ Jᵀ``, ``J = diag(p) − p pᵀ``, is singular: ``J 1 = 0``, so ``Σ_y 1 = 0`` and its rank is at
most K − 1 (the probabilities sum to one). We return it as is; the likelihood
(:func:`trustnav_core.moments.likelihood.gaussian_log_likelihood`) says how it handles it.
"""

from __future__ import annotations

import torch
from torch import nn

from trustnav_core.moments.gaussian import is_moments
from trustnav_core.moments.rules import resolve_rule

__all__ = ["MomentActivation", "ReLU", "ELU", "Tanh", "Sigmoid", "Softmax", "ACTIVATIONS"]

_aten = torch.ops.aten  # autograd's fused derivative kernels: ``g · f'(x)`` in one pass, differentiable


class MomentActivation(nn.Module):
    """Base class. Subclasses define ``f(x)`` and, if elementwise, ``derivative(x) = f'(x)``;
    vector maps define ``jacobian(x) [..., K, K]`` and set ``elementwise = False``.

    The Taylor rule calls the fused forms :meth:`f_and_derivative`, :meth:`f_and_scaled_var` and
    (vector maps) :meth:`f_and_sandwich`; their defaults are built from ``f``, ``derivative`` and
    ``jacobian``. A subclass that overrides them (the shipped activations do, for speed) must keep
    them equal to ``f`` and ``derivative``; the tests check each against autograd and finite
    differences. A subclass of a shipped activation that redefines only ``f``, ``derivative`` or
    ``jacobian`` falls back to the unfused forms (:meth:`__init_subclass__`)."""

    elementwise = True
    _DEFINITIONS = ("f", "derivative", "jacobian")
    _FUSED = ("f_and_derivative", "f_and_scaled_var", "f_and_jacobian", "f_and_sandwich")

    def __init_subclass__(cls, **kwargs):
        """A subclass that redefines ``f``, ``derivative`` or ``jacobian`` but inherits a fused form
        gets this base class's unfused one instead, so that its own definition reaches the rule
        (``class MySoftmax(Softmax): def jacobian ...`` must not run Softmax's fused sandwich)."""
        super().__init_subclass__(**kwargs)
        if any(name in cls.__dict__ for name in cls._DEFINITIONS):
            for fused in cls._FUSED:
                if fused not in cls.__dict__:
                    setattr(cls, fused, getattr(MomentActivation, fused))

    def __init__(self, rule="taylor"):
        super().__init__()
        self.rule = resolve_rule(rule)

    def f(self, x: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def derivative(self, x: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def f_and_derivative(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(f(x), f'(x))``; subclasses share work between the two (one pass fewer)."""
        return self.f(x), self.derivative(x)

    def f_and_jacobian(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(f(x), J(x) [..., K, K])`` of a vector map (what the Taylor rule calls)."""
        return self.f(x), self.jacobian(x)

    def f_and_scaled_var(self, x: torch.Tensor, var: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(f(x), var · f'(x)²)``: Eq. 8 on independent entries (a ``DiagGaussian``)."""
        y, d = self.f_and_derivative(x)
        return y, var * d.square()

    def f_and_sandwich(self, x: torch.Tensor, cov: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(f(x), J cov Jᵀ)``, J the Jacobian at x: Eq. 8 for a vector map (the rule symmetrises it)."""
        y, jac = self.f_and_jacobian(x)
        return y, jac @ cov @ jac.transpose(-1, -2)

    def forward(self, x):
        """Tensor → ``f(x)``; a moment type → moments by ``self.rule`` (Eq. 8 by default)."""
        if isinstance(x, torch.Tensor):
            return self.f(x)
        if not is_moments(x):
            raise TypeError(f"{type(self).__name__} expects a Tensor or a Gaussian moment type, got {type(x).__name__}")
        return self.rule.elementwise(self, x) if self.elementwise else self.rule.vector(self, x)

    def sampled(self, x: torch.Tensor, generator=None) -> torch.Tensor:
        """Samples ``[S, ...]`` → ``f`` applied (used by weight-sampling forwards)."""
        return self.f(x)

    def extra_repr(self) -> str:
        return f"rule={self.rule!r}"


class ReLU(MomentActivation):
    """``max(0, x)``; ``f'(x) = 1[x > 0]`` (0 at x = 0). Taylor: zero variance wherever μ ≤ 0."""

    def f(self, x):
        return torch.relu(x)

    def derivative(self, x):
        return (x > 0).to(x.dtype)

    def f_and_derivative(self, x):
        d = (x > 0).to(x.dtype)
        return x * d, d

    def f_and_scaled_var(self, x, var):
        # var where x > 0, else var · 0: 0 for a variance, NaN for a NaN one (NaN stays NaN)
        return torch.relu(x), torch.where(x > 0, var, var * 0.0)


class ELU(MomentActivation):
    """``x`` for x > 0, ``α (eˣ − 1)`` otherwise (the authors' code used ELU); ``f' = 1`` or ``α eˣ``."""

    def __init__(self, alpha: float = 1.0, rule="taylor"):
        super().__init__(rule)
        if not (isinstance(alpha, (int, float)) and alpha > 0):
            raise ValueError(f"alpha must be a positive number, got {alpha!r}")
        self.alpha = float(alpha)

    def f(self, x):
        return torch.nn.functional.elu(x, alpha=self.alpha)

    def derivative(self, x):
        # exp of min(x, 0) so the unused branch cannot overflow for large positive x.
        return torch.where(x > 0, torch.ones_like(x), self.alpha * torch.exp(torch.clamp(x, max=0.0)))

    def f_and_derivative(self, x):
        y = torch.nn.functional.elu(x, alpha=self.alpha)
        if self.alpha == 1.0:  # f' = min(f + 1, 1): eˣ ≤ 1 for x ≤ 0, x + 1 > 1 for x > 0
            return y, (y + 1.0).clamp(max=1.0)
        return y, torch.where(x > 0, 1.0, y + self.alpha)  # α eˣ = f(x) + α for x ≤ 0

    def f_and_scaled_var(self, x, var):
        # f'(x)² = α² e^{2x} (x ≤ 0) is the derivative of an ELU with input scale 2 and α²/2, so
        # elu_backward(var, α²/2, scale 1, input scale 2, x) is var · f'(x)² in one pass
        return (torch.nn.functional.elu(x, alpha=self.alpha),
                _aten.elu_backward.default(var, 0.5 * self.alpha ** 2, 1.0, 2.0, False, x))

    def extra_repr(self) -> str:
        return f"alpha={self.alpha:g}, rule={self.rule!r}"


class Tanh(MomentActivation):
    """``tanh x``; ``f' = 1 − tanh² x``."""

    def f(self, x):
        return torch.tanh(x)

    def derivative(self, x):
        return 1.0 - torch.tanh(x).pow(2)

    def f_and_derivative(self, x):
        t = torch.tanh(x)
        return t, 1.0 - t.square()

    def f_and_scaled_var(self, x, var):
        t = torch.tanh(x)
        # var (1 − t²)², at most 1: no variable in [−1, 1] has more (Eq. 8 overshoots for a wide input)
        return t, _aten.tanh_backward(_aten.tanh_backward(var, t), t).clamp(max=1.0)


class Sigmoid(MomentActivation):
    """``1 / (1 + e⁻ˣ)``; ``f' = s (1 − s)``."""

    def f(self, x):
        return torch.sigmoid(x)

    def derivative(self, x):
        s = torch.sigmoid(x)
        return s * (1.0 - s)

    def f_and_derivative(self, x):
        s = torch.sigmoid(x)
        return s, s * (1.0 - s)

    def f_and_scaled_var(self, x, var):
        s = torch.sigmoid(x)
        # var (s (1 − s))², at most 1/4: no variable in [0, 1] has more (Eq. 8 overshoots for a wide input)
        return s, _aten.sigmoid_backward(_aten.sigmoid_backward(var, s), s).clamp(max=0.25)


class Softmax(MomentActivation):
    """Softmax over the last dimension; Jacobian ``diag(p) − p pᵀ`` (symmetric, ``J 1 = 0``).

    Moments: ``Gaussian``/``DiagGaussian`` ``[..., K]`` in, full ``Gaussian [..., K]`` out with a
    rank ≤ K − 1 covariance (Taylor). Cost O(K³) per batch element.
    """

    elementwise = False

    def f(self, x):
        return torch.softmax(x, dim=-1)

    def jacobian(self, x):
        p = torch.softmax(x, dim=-1)
        return torch.diag_embed(p).sub_(p.unsqueeze(-1) * p.unsqueeze(-2))

    def f_and_sandwich(self, x, cov):
        p = torch.softmax(x, dim=-1)
        rows = p.unsqueeze(-2).expand_as(cov)
        # softmax's fused backward maps each row g to (J g)ᵀ = p ∘ (g − g·p) (J is symmetric):
        # once gives Σ J, once more on its transpose J Σ J, without forming J
        half = _aten._softmax_backward_data(cov, rows, -1, cov.dtype)
        return p, _aten._softmax_backward_data(half.transpose(-1, -2), rows, -1, cov.dtype)


ACTIVATIONS: dict[str, type[MomentActivation]] = {"elu": ELU, "relu": ReLU, "tanh": Tanh, "sigmoid": Sigmoid}
"""The elementwise activations by name (``build_policy(activation=...)``, the agents' configs)."""
