"""Policy and value networks of both agents, on :func:`trustnav_core.moments.build_policy` (§4.1).

Both agents use the *same* architecture (§4.1; the authors' code used a different one for the
baseline, we do not): the 360 LiDAR ranges go through nine 1D conv layers (32, 32, 32 filters of
kernel 5; 64 × 3 of kernel 3; 128 × 3 of kernel 1; ELU), are flattened (128 × 12 = 1536 features),
the pose estimate (x̂, ŷ, θ̂) is appended (ConcatExtra), and one fully connected layer gives the
output — 3 action probabilities through a softmax, or 1 value.

- Trust-Nav's policy: Gaussian weights, moment propagation (``mode="moments"``), softmax with a
  full 3×3 covariance; the trunk keeps variances only (``trunk_cov="diag"``, the authors' choice;
  ``"channel"`` is available, see ``python -m trustnav_core.bench moments`` for its cost).
- Det-Nav's policy: the same module with ``mode="mean"`` (point weights = the weight means).
- The value network of both: ``n_outputs=1, output="linear", mode="mean"`` (deterministic).

**Initialisation.** ``build_policy`` initialises weight means like ``torch.nn`` (uniform ±1/√fan-in),
which halves the signal at each of the nine ELU layers: at initialisation the logits then hardly
depend on the input (chapter 7 measures it). We re-initialise the weight means orthogonally with
gain √2 in the trunk (signal-preserving for ELU/ReLU), a small gain on the policy's output layer
(near-uniform initial policy) and gain 1 on the value's, biases zero — the CleanRL recipe.
"""

from __future__ import annotations

import math

import torch

from trustnav_core.moments import MomentSequential, build_policy
from trustnav_core.moments.architectures import N_ACTIONS, N_BEAMS, POSE_DIM  # the §4.1 shapes, defined once
from trustnav_core.moments.base import VariationalLayer
from trustnav_core.world.lidar import RANGE_MAX  # the sensor's range: the observation is range / RANGE_MAX [m]

__all__ = ["N_BEAMS", "POSE_DIM", "OBS_DIM", "N_ACTIONS", "SCAN_SHIFT", "SCAN_TRANSFORMS", "scan_features", "split_obs", "build_actor", "build_critic",
           "orthogonal_init", "signal_spread"]

OBS_DIM = N_BEAMS + POSE_DIM  # observation length
HIDDEN_GAIN = math.sqrt(2.0)  # orthogonal gain of conv layers (ELU ≈ ReLU for positive inputs)


SCAN_SHIFT = N_BEAMS // 2  # beams the scan is rotated by before the trunk: the heading lands at index 180
NEAR_RANGE = 0.12  # range that maps to 1 in the "inverse" scan transform [m] (≈ the collision distance)
SCAN_TRANSFORMS = ("linear", "inverse")


def scan_features(ranges: torch.Tensor, transform: str = "linear") -> torch.Tensor:
    """The LiDAR part of the observation (range / 3.5 m, in [0, 1]) as the conv trunk sees it.

    ``"linear"``: unchanged. ``"inverse"``: ``min(1, NEAR_RANGE / range)`` — proximity, still in
    [0, 1], 1 at the collision distance and 0.034 at the sensor's 3.5 m: the centimetres that
    decide a collision become large input differences (0.15 m → 0.8, 0.3 m → 0.4) instead of
    1 % of the input range. Differentiable (FGSM goes through it).
    """
    if transform == "linear":
        return ranges
    if transform == "inverse":
        near = NEAR_RANGE / RANGE_MAX
        return near / ranges.clamp_min(near)
    raise ValueError(f"scan transform must be one of {SCAN_TRANSFORMS}, got {transform!r}")


def split_obs(obs: torch.Tensor, shift: int = SCAN_SHIFT, transform: str = "linear") -> tuple[torch.Tensor, torch.Tensor]:
    """``obs [B, 363]`` → ``(ranges [B, 1, 360], pose [B, 3])`` as the networks take them.

    The env lists beam i at i° counter-clockwise from the heading, so straight ahead is at both ends
    of the array (beams 355…359, 0…5), where the zero-padded convolutions cut it in two. The scan
    is rotated by ``shift`` = 180 beams (a fixed permutation, differentiable) so that the front
    cone — what a collision depends on — is contiguous in the middle of the trunk's input and the
    cut falls behind the robot. ``transform``: see :func:`scan_features`.
    """
    if not isinstance(obs, torch.Tensor):
        raise TypeError(f"obs must be a torch.Tensor, got {type(obs).__name__}")
    if obs.ndim != 2 or obs.shape[-1] != OBS_DIM:
        raise ValueError(f"obs must have shape [B, {OBS_DIM}], got {tuple(obs.shape)}")
    ranges = scan_features(obs[:, :N_BEAMS], transform)
    if shift:
        ranges = torch.roll(ranges, shifts=shift, dims=1)
    return ranges.unsqueeze(1), obs[:, N_BEAMS:]


def orthogonal_init(net: MomentSequential, head_gain: float, hidden_gain: float = HIDDEN_GAIN) -> MomentSequential:
    """Orthogonal weight means (gain ``hidden_gain``; ``head_gain`` for the last layer), zero biases.

    Weight variances (``weight_rho``) are left as the layers set them. Returns ``net``.
    """
    layers = [m for m in net.modules() if isinstance(m, VariationalLayer)]
    with torch.no_grad():
        for i, layer in enumerate(layers):
            w = layer.weight_mean
            torch.nn.init.orthogonal_(w.view(w.shape[0], -1), gain=head_gain if i == len(layers) - 1 else hidden_gain)
            if layer.bias_mean is not None:
                layer.bias_mean.zero_()
    return net


def build_actor(agent: str, *, init: str = "orthogonal", head_gain: float = 0.01, prior_var: float = 1.0,
                init_var: float | None = None, trunk_cov: str = "diag", rule: str = "taylor",
                activation: str = "elu") -> MomentSequential:
    """The policy network: ``net(ranges [B,1,360], extra=pose [B,3])``.

    ``agent="trust-nav"`` → moments (a :class:`~trustnav_core.moments.Gaussian` ``[B, 3]`` out);
    ``"det-nav"`` → the same module in mode ``"mean"`` (a probability tensor ``[B, 3]`` out).
    ``rule``: the activations' moment rule (``"taylor"`` = Eq. 8, ``"unscented"``, ``"exact-relu"``
    with ``activation="relu"``; book chapter 10); ``activation``: ``"elu"`` (§4.1) or ``"relu"``.
    """
    if agent not in ("trust-nav", "det-nav"):
        raise ValueError(f"agent must be 'trust-nav' or 'det-nav', got {agent!r}")
    mode = "moments" if agent == "trust-nav" else "mean"
    return _initialised(build_policy(trunk_cov=trunk_cov, head_cov="full", output="softmax", prior_var=prior_var,
                                     init_var=init_var or None, mode=mode, rule=rule, activation=activation),
                        init, head_gain)


def build_critic(*, init: str = "orthogonal", head_gain: float = 1.0) -> MomentSequential:
    """The value network V(s; U) of both agents: deterministic, ``[B, 1]`` out (§3.3)."""
    return _initialised(build_policy(n_outputs=1, output="linear", mode="mean"), init, head_gain)


def _initialised(net: MomentSequential, init: str, head_gain: float) -> MomentSequential:
    """``net`` with ``init="orthogonal"`` (:func:`orthogonal_init`) or as built (``"default"``)."""
    if init == "orthogonal":
        orthogonal_init(net, head_gain)
    elif init != "default":
        raise ValueError(f"init must be 'orthogonal' or 'default', got {init!r}")
    return net


@torch.no_grad()
def signal_spread(net: MomentSequential, obs: torch.Tensor, shift: int = SCAN_SHIFT) -> list[float]:
    """Std across a batch of states of each variational layer's output (mean forward), averaged
    over units: how much the layer's output still depends on the input. ``obs [B, 363]``."""
    ranges, pose = split_obs(obs, shift)
    from trustnav_core.moments.reshape import ConcatExtra

    h = ranges
    spread = []
    for layer in net:
        h = layer(h, pose) if isinstance(layer, ConcatExtra) else layer(h)
        if isinstance(layer, VariationalLayer):
            spread.append(float(h.std(0).mean()))
    return spread
