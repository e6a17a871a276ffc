"""The Trust-Nav policy network of §4.1, adapted to 1D LiDAR.

§4.1: "three convolutional layers using 32 filters of size 5×5, followed by three layers with 64
filters of size 3×3 … three additional convolutional layers with 128 filters of size 1×1 … The
final layer is a fully connected layer". The paper's input is a depth image; its §4.1 state is
360 LiDAR ranges plus the pose estimate, both in [0, 1]. Our adaptation:

- input ``ranges [B, 1, 360]`` through nine 1D conv layers (kernels 5, 5, 5, 3, 3, 3, 1, 1, 1;
  filters 32, 32, 32, 64, 64, 64, 128, 128, 128), each followed by an activation (ELU, as in the
  authors' code; the paper does not name one);
- strides ``2, 2, 2, 2, 1, 2, 1, 1, 1`` with ``padding = (k − 1) // 2`` so the map shrinks
  360 → 180 → 90 → 45 → 23 → 23 → 12 → 12 → 12 → 12 (our choice, not the paper's: it keeps a
  CPU forward cheap; no pooling layers are needed);
- flatten (128 × 12 = 1536 features), append the pose estimate ``[B, 3]`` (deterministic), and
  one fully connected layer to the 3 actions with a softmax; full 3×3 action covariance.

The same builder gives the Det-Nav twin (``mode="mean"``: point weights, plain tensors), the value
network (``n_outputs=1, output="linear"``) and Monte Carlo baselines (``sample_forward``).
"""

from __future__ import annotations

import torch

from trustnav_core.moments.activations import ACTIVATIONS, MomentActivation, ReLU, Softmax
from trustnav_core.moments.container import MomentSequential
from trustnav_core.moments.exact_relu import ExactReLURule
from trustnav_core.moments.rules import resolve_rule
from trustnav_core.moments.conv import CONV_COVS, VariationalConv1d, conv_output_length
from trustnav_core.moments.linear import VariationalLinear
from trustnav_core.moments.reshape import ConcatExtra, Flatten

__all__ = ["build_policy", "TRUNK_LAYERS", "trunk_lengths", "N_BEAMS", "POSE_DIM", "N_ACTIONS"]

N_BEAMS = 360  # LiDAR beams, one per degree (§4.1)
POSE_DIM = 3  # pose estimate (x, y, θ), normalised to [0, 1]
N_ACTIONS = 3  # forward, turn left, turn right
# (filters, kernel, stride) per conv layer; padding is (kernel - 1) // 2.
TRUNK_LAYERS: tuple[tuple[int, int, int], ...] = (
    (32, 5, 2), (32, 5, 2), (32, 5, 2),
    (64, 3, 2), (64, 3, 1), (64, 3, 2),
    (128, 1, 1), (128, 1, 1), (128, 1, 1),
)


def trunk_lengths(n_beams: int = N_BEAMS, layers=TRUNK_LAYERS) -> list[int]:
    """Map length after each conv layer, starting with the input length."""
    if not isinstance(n_beams, int) or isinstance(n_beams, bool) or n_beams < 1:
        raise ValueError(f"n_beams must be a positive int, got {n_beams!r}")
    lengths = [n_beams]
    for _, k, s in layers:
        lengths.append(conv_output_length(lengths[-1], k, s, (k - 1) // 2))
        if lengths[-1] < 1:
            raise ValueError(f"n_beams = {n_beams} is too short for the trunk {layers}")
    return lengths


def build_policy(n_beams: int = N_BEAMS, n_extra: int = POSE_DIM, n_outputs: int = N_ACTIONS, *,
                 trunk_cov: str = "diag", head_cov: str = "full", activation: str = "elu", output: str = "softmax",
                 rule="taylor", prior_var: float = 1.0, init_var: float | None = None, layers=TRUNK_LAYERS,
                 mode: str = "moments", dtype: torch.dtype | None = None, trunk_rank: int | None = None) -> MomentSequential:
    """The §4.1 network as a :class:`MomentSequential`: ``net(ranges [B, 1, n_beams], extra=pose [B, n_extra])``.

    Parameters
    ----------
    trunk_cov : covariance structure of the conv trunk, ``"diag"`` (cheap, drops correlations —
        what the authors' code did), ``"channel"`` (per-channel spatial blocks, O(C k² L²) per
        layer), ``"full"`` (exact, tiny sizes only) or ``"lowrank"`` (``trunk_rank`` global directions
        plus exact variances; book chapter 10). See :mod:`trustnav_core.moments.conv`.
    head_cov : ``"full"`` (3×3 action covariance) or ``"diag"``.
    activation : a name in :data:`~trustnav_core.moments.activations.ACTIVATIONS` (``"elu"``, the
        authors' choice, ``"relu"``, ``"tanh"``, ``"sigmoid"``) or a :class:`MomentActivation` class.
    output : ``"softmax"`` (policy) or ``"linear"`` (e.g. a value head with ``n_outputs=1``).
    rule : moment rule of every activation, a name or a :class:`~trustnav_core.moments.MomentRule`:
        ``"taylor"`` (Eq. 8), ``"unscented"``, ``"unscented-joint"``, ``"exact-relu"`` (needs
        ``activation="relu"``; its softmax head falls back to Taylor), ``"exact-relu-linear"``,
        ``"mc"`` (book chapter 10 compares them).
    trunk_rank : columns kept by ``trunk_cov="lowrank"`` in every conv layer (default ``None``:
        each layer's ``out_channels``); ignored by the other structures.
    n_extra : length of the extra vector joined before the head (0 for none).
    mode : ``"moments"`` (Trust-Nav) or ``"mean"`` (Det-Nav: same module, point weights).

    Returns a moment Gaussian ``[B, n_outputs]`` (mode "moments") or a Tensor (mode "mean").
    """
    if trunk_cov not in CONV_COVS:
        raise ValueError(f"trunk_cov must be one of {CONV_COVS}, got {trunk_cov!r}")
    if output not in ("softmax", "linear"):
        raise ValueError(f"output must be 'softmax' or 'linear', got {output!r}")
    if isinstance(activation, str):
        if activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {sorted(ACTIVATIONS)}, got {activation!r}")
        act_cls = ACTIVATIONS[activation]
    elif isinstance(activation, type) and issubclass(activation, MomentActivation):
        act_cls = activation
    else:
        raise TypeError("activation must be a name or a MomentActivation subclass")
    if not isinstance(n_extra, int) or n_extra < 0:
        raise ValueError(f"n_extra must be a non-negative int, got {n_extra!r}")
    if isinstance(resolve_rule(rule), ExactReLURule) and not issubclass(act_cls, ReLU):
        raise ValueError(f"rule {rule!r} has closed forms for ReLU only: use activation='relu' (got {activation!r})")
    lengths = trunk_lengths(n_beams, layers)
    modules = []
    c_in = 1
    for c_out, k, s in layers:
        modules.append(VariationalConv1d(c_in, c_out, k, stride=s, padding=(k - 1) // 2, prior_var=prior_var,
                                         cov=trunk_cov, init_var=init_var, dtype=dtype, rank=trunk_rank))
        modules.append(act_cls(rule=rule))
        c_in = c_out
    modules.append(Flatten())
    features = c_in * lengths[-1]
    if n_extra:
        modules.append(ConcatExtra(n_extra))
    modules.append(VariationalLinear(features + n_extra, n_outputs, prior_var=prior_var, output_cov=head_cov,
                                     init_var=init_var, dtype=dtype))
    if output == "softmax":
        modules.append(Softmax(rule=rule))
    return MomentSequential(*modules, mode=mode)
