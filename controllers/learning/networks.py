"""Networks of the learned PD adapter: fixed observation features, the scale policy, the critic.

Observation normalisation uses **fixed, documented scales** (no running statistics to fit or to
store separately): the raw observation of :class:`~exo_pin.sim.env.ExoLeaderFollowerEnv` spans
angles of ~1 rad, velocities of ~5 rad/s and accelerations of thousands of rad/s^2, which an MLP
cannot use as they are. :class:`ObservationFeatures` maps it to

| feature | size | formula |
|---|---|---|
| angle | 2 | ``q / 1 rad`` |
| velocity | 2 | ``v / 5 rad/s`` |
| acceleration | 2 | ``asinh(a / 100 rad/s^2)`` (compresses thousands to ~4) |
| preview angle error | 2P | ``(q_des[i] - q) / 0.05 rad`` for each preview sample ``i`` |
| preview velocity error | 2P | ``(v_des[i] - v) / 1 rad/s`` |
| PD torque | 2 | ``tau_PD / tau_max`` (eq. 7 with the adapter's gains, over the device limit) |
| base inputs | ``extra_inputs`` | the values after the observation, as they are |

The base inputs are the model-aware base's estimator state (``task.base="ctw_est"``), already
normalised; no other adapter has them.

The scales are buffers of the module, so they travel inside every checkpoint's state dict and a
checkpoint trained with other scales or another preview layout is rejected on load.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from torch import nn

from exo_pin.conventions import N_JOINTS, PAPER_KD, PAPER_KP, ObservationLayout
from exo_pin.device.policy import MlpScalePolicy
from exo_pin.exceptions import ParameterError
from exo_pin.model.parameters import DeviceParameters

#: Fixed feature scales (see the module docstring).
ANGLE_SCALE = 1.0
VELOCITY_SCALE = 5.0
ACCELERATION_SCALE = 100.0
ANGLE_ERROR_SCALE = 0.05
VELOCITY_ERROR_SCALE = 1.0


def feature_size(preview_points: int) -> int:
    """Number of features :class:`ObservationFeatures` produces (the observation + PD torque)."""
    return ObservationLayout.of(preview_points).size + N_JOINTS


class ObservationFeatures(nn.Module):
    """Fixed normalisation of the flat observation (module docstring); batches broadcast.

    The observation is read through :class:`~exo_pin.conventions.ObservationLayout`'s slices
    (attribute ``layout``).

    Args:
        preview_points: The env's ``preview_points``.
        kp: PD gains of the adapter (hip, knee) [N m/rad] (for the PD-torque feature).
        kd: PD gains (hip, knee) [N m s/rad].
        torque_limit: Device torque limits (hip, knee) [N m].
        extra_inputs: Values after the observation, passed through as the last features.
    """

    kp: torch.Tensor
    kd: torch.Tensor
    torque_limit: torch.Tensor
    scales: torch.Tensor

    def __init__(
        self,
        preview_points: int,
        kp: Sequence[float] = PAPER_KP,
        kd: Sequence[float] = PAPER_KD,
        torque_limit: Sequence[float] | None = None,
        extra_inputs: int = 0,
    ) -> None:
        super().__init__()
        if not isinstance(preview_points, int) or preview_points < 1:
            raise ParameterError(f"preview_points={preview_points!r} must be an integer >= 1")
        if isinstance(extra_inputs, bool) or not isinstance(extra_inputs, int) or extra_inputs < 0:
            raise ParameterError(f"extra_inputs={extra_inputs!r} must be an integer >= 0")
        self.extra_inputs = extra_inputs
        self.preview_points = preview_points
        self.layout = ObservationLayout.of(preview_points)
        limit = DeviceParameters().torque_limit if torque_limit is None else torque_limit
        self.register_buffer("kp", torch.tensor(list(kp), dtype=torch.float32))
        self.register_buffer("kd", torch.tensor(list(kd), dtype=torch.float32))
        self.register_buffer("torque_limit", torch.tensor(list(limit), dtype=torch.float32))
        scales = [ANGLE_SCALE, VELOCITY_SCALE, ACCELERATION_SCALE]
        scales += [ANGLE_ERROR_SCALE, VELOCITY_ERROR_SCALE]
        self.register_buffer("scales", torch.tensor(scales, dtype=torch.float32))
        self.out_features = feature_size(preview_points) + extra_inputs

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        p, sl = self.preview_points, self.layout.slices
        s = self.scales
        q, v, a = obs[..., sl["q"]], obs[..., sl["v"]], obs[..., sl["a"]]
        lead = obs.shape[:-1]
        q_des = obs[..., sl["q_des"]].reshape(*lead, p, N_JOINTS)
        v_des = obs[..., sl["v_des"]].reshape(*lead, p, N_JOINTS)
        angle_err = (q_des - q.unsqueeze(-2)) / s[3]
        vel_err = (v_des - v.unsqueeze(-2)) / s[4]
        tau_pd = self.kp * (q_des[..., 0, :] - q) + self.kd * (v_des[..., 0, :] - v)
        return torch.cat(
            [
                q / s[0],
                v / s[1],
                torch.asinh(a / s[2]),
                angle_err.flatten(-2),
                vel_err.flatten(-2),
                tau_pd / self.torque_limit,
                obs[..., self.layout.size : self.layout.size + self.extra_inputs],
            ],
            dim=-1,
        )


def mlp(in_features: int, hidden: Sequence[int], out_features: int) -> nn.Sequential:
    """A ReLU MLP ``in -> hidden... -> out`` (linear output)."""
    layers: list[nn.Module] = []
    width = in_features
    for h in hidden:
        layers += [nn.Linear(width, h), nn.ReLU()]
        width = h
    layers.append(nn.Linear(width, out_features))
    return nn.Sequential(*layers)


class ScalePolicy(nn.Module):
    """Deterministic adapter policy: observation -> per-joint PD scale ``a`` in ``[low, high]``.

    ``a = low + (high - low) (tanh(MLP(features(obs))) + 1) / 2``; the bounds are buffers, so a
    checkpoint records the bounds it was trained with.

    Args:
        preview_points: The env's ``preview_points``.
        bounds: ``(low, high)`` of the scale; the paper's TD3 bound is ``(-0.1, 2)``.
        hidden: Hidden layer widths.
        kp: PD gains the scale multiplies (for the PD-torque feature) [N m/rad].
        kd: PD gains [N m s/rad].
        torque_limit: Device torque limits [N m].
        extra_inputs: Values after the observation the policy reads too
            (:class:`ObservationFeatures`).
    """

    low: torch.Tensor
    high: torch.Tensor
    features: ObservationFeatures

    def __init__(
        self,
        preview_points: int,
        bounds: tuple[float, float],
        hidden: Sequence[int] = (64, 64),
        kp: Sequence[float] = PAPER_KP,
        kd: Sequence[float] = PAPER_KD,
        torque_limit: Sequence[float] | None = None,
        extra_inputs: int = 0,
    ) -> None:
        super().__init__()
        lo, hi = float(bounds[0]), float(bounds[1])
        if not lo < hi:
            raise ParameterError(f"bounds={bounds!r} must satisfy low < high")
        self.features = ObservationFeatures(preview_points, kp, kd, torque_limit, extra_inputs)
        self.net = mlp(self.features.out_features, hidden, 2)
        self.register_buffer("low", torch.full((2,), lo))
        self.register_buffer("high", torch.full((2,), hi))
        self._bounds = (lo, hi)

    @property
    def bounds(self) -> tuple[float, float]:
        """``(low, high)`` of the scale, as given (float64; the buffers are float32)."""
        return self._bounds

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.squash(self.net(self.features(obs)))

    def squash(self, hidden: torch.Tensor) -> torch.Tensor:
        """The scale of the MLP's output ``hidden``: ``tanh`` mapped into ``[low, high]``."""
        return self.low + (self.high - self.low) * (torch.tanh(hidden) + 1.0) * 0.5


class NumpyScalePolicy(MlpScalePolicy):
    """A NumPy snapshot of a :class:`ScalePolicy` for fast single-observation inference.

    The same arithmetic as ``ScalePolicy.forward`` in float64 (a few small matrix products:
    ~20 us a call, against ~80 us for torch's per-op overhead on a 30-vector), written once in
    :class:`exo_pin.device.policy.MlpScalePolicy` (what an exported policy runs). The weights
    are copied when the snapshot is made; later changes to the module are not seen.
    """

    def __init__(self, policy: ScalePolicy) -> None:
        super().__init__(policy.features.preview_points, *policy_arrays(policy))


def policy_arrays(
    policy: ScalePolicy,
) -> tuple[dict[str, np.ndarray], list[tuple[np.ndarray, np.ndarray]]]:
    """A policy's feature constants and bounds (:data:`exo_pin.device.policy.WEIGHT_NAMES`) and
    its linear layers' ``(weight, bias)``, as float64 copies."""
    feats = policy.features

    def arr(t: torch.Tensor) -> np.ndarray:
        return t.detach().double().numpy().copy()

    arrays = {
        "kp": arr(feats.kp),
        "kd": arr(feats.kd),
        "torque_limit": arr(feats.torque_limit),
        "scales": arr(feats.scales),
        "low": arr(policy.low),
        "high": arr(policy.high),
    }
    layers = [(arr(m.weight), arr(m.bias)) for m in policy.net if isinstance(m, nn.Linear)]
    return arrays, layers


class QNetwork(nn.Module):
    """Critic ``Q(obs, a)``: features of the observation and the scale, through an MLP.

    The scale is centred on the middle of its bounds before entering the MLP.

    Args:
        features: The observation's normalisation (as the policy's: same preview and gains).
        bounds: ``(low, high)`` of the scale.
        hidden: Hidden layer widths.
    """

    action_mid: torch.Tensor
    action_half: torch.Tensor
    features: ObservationFeatures

    def __init__(
        self,
        features: ObservationFeatures,
        bounds: tuple[float, float],
        hidden: Sequence[int] = (256, 256),
    ) -> None:
        super().__init__()
        self.features = features
        lo, hi = float(bounds[0]), float(bounds[1])
        self.register_buffer("action_mid", torch.full((2,), 0.5 * (lo + hi)))
        self.register_buffer("action_half", torch.full((2,), 0.5 * (hi - lo)))
        self.net = mlp(self.features.out_features + 2, hidden, 1)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        act = (action - self.action_mid) / self.action_half
        return self.net(torch.cat([self.features(obs), act], dim=-1))
