"""Sampling-free Gaussian moment propagation through variational networks (Eq. 2–8, 16).

Public names (the book's chapters 1–4 import these)::

    from trustnav_core.moments import Gaussian, VariationalLinear, VariationalConv1d
    from trustnav_core.moments import ReLU, Tanh, Sigmoid, Softmax, ELU
    from trustnav_core.moments import gaussian_log_likelihood

Map to the book: product moments Eq. 5–7 (:mod:`.product`, chapter 1); activations Eq. 8
(:mod:`.activations`, :mod:`.rules`, chapter 2); layers and KL Eq. 4 (:mod:`.linear`,
:mod:`.conv`, :mod:`.kl`, chapter 3); likelihood Eq. 3/16 (:mod:`.likelihood`, chapter 4);
beyond the paper (chapter 10): the unscented and exact-ReLU rules (:mod:`.unscented`,
:mod:`.exact_relu`) and the low-rank trunk (``LowRankGaussian``, ``VariationalConv1d(cov="lowrank")``).
"""

from trustnav_core.moments.gaussian import BlockGaussian, DiagGaussian, Gaussian, LowRankGaussian, as_moments, is_moments
from trustnav_core.moments.product import product_moments
from trustnav_core.moments.kl import kl_isotropic
from trustnav_core.moments.base import VariationalLayer
from trustnav_core.moments.linear import VariationalLinear
from trustnav_core.moments.conv import VariationalConv1d
from trustnav_core.moments.rules import MomentRule, MonteCarloRule, TaylorRule, register_rule
from trustnav_core.moments.activations import ELU, MomentActivation, ReLU, Sigmoid, Softmax, Tanh
from trustnav_core.moments.unscented import UnscentedRule  # registers "unscented", "unscented-joint"
from trustnav_core.moments.exact_relu import ExactReLURule  # registers "exact-relu", "exact-relu-linear"
from trustnav_core.moments.pooling import AvgPool1d
from trustnav_core.moments.reshape import ConcatExtra, Flatten
from trustnav_core.moments.container import MomentSequential
from trustnav_core.moments.likelihood import gaussian_log_likelihood, simplex_basis
from trustnav_core.moments.mc import sample_outputs, streaming_moments
from trustnav_core.moments.architectures import build_policy

__all__ = [
    "Gaussian", "DiagGaussian", "BlockGaussian", "LowRankGaussian", "as_moments", "is_moments",
    "product_moments", "kl_isotropic",
    "VariationalLayer", "VariationalLinear", "VariationalConv1d",
    "MomentRule", "TaylorRule", "MonteCarloRule", "UnscentedRule", "ExactReLURule", "register_rule",
    "MomentActivation", "ReLU", "ELU", "Tanh", "Sigmoid", "Softmax",
    "AvgPool1d", "Flatten", "ConcatExtra", "MomentSequential",
    "gaussian_log_likelihood", "simplex_basis",
    "sample_outputs", "streaming_moments", "build_policy",
]
