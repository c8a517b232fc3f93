"""The PPO adapter's networks and its controller (no torchrl needed to run a trained adapter).

The paper's PPO adapter (section 4) reads the last 50 frames of the state through a TCN and
draws the PD scale from a Beta distribution. Here:

* each frame is one flat observation of :class:`~exo_pin.sim.env.ExoLeaderFollowerEnv`, normalised
  by :class:`~controllers.learning.networks.ObservationFeatures` (the same fixed scales as the TD3
  adapter's);
* :class:`BetaActorNet`: frames ``(..., F, n)`` -> features ->
:class:`~controllers.learning.tcn.TCN`
  (16/32/64/128 channels, kernel 3, dilations 1/2/4/8: receptive field 61 frames) -> a linear
  layer -> the Beta concentrations ``alpha, beta = 1 + softplus(.)`` per joint; the action is
  :class:`~controllers.learning.beta.ScaledBeta` on ``[low, high]`` (the paper: ``[0, 2]``);
* :class:`CriticNet`: the same encoder (its own weights) -> a linear state value;
* :class:`StackedMeanPolicy`: the deterministic policy for evaluation, one observation per
  call, keeping its own 50-frame history (padded with the episode's first observation, like
  ``gymnasium.wrappers.FrameStackObservation(padding_type="reset")``), returning the Beta mean;
* :class:`PPOAdapter`: :class:`~controllers.adapter.PDAdapter` that clears that history on
  ``reset``; registered for :func:`controllers.evaluation.make_controller` as ``ppo`` (the
  shipped checkpoint) and ``ppo:PATH``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch
from torch import nn

from controllers.adapter import AdapterConfig, PDAdapter
from controllers.learning.beta import ScaledBeta, concentration_from_raw, raw_for_concentration
from controllers.learning.checkpoint import load_checkpoint
from controllers.learning.networks import ObservationFeatures
from controllers.learning.tcn import PAPER_CHANNELS, PAPER_DILATIONS, PAPER_KERNEL_SIZE, TCN
from controllers.registry import register_controller
from exo_pin.conventions import PAPER_KD, PAPER_KP
from exo_pin.exceptions import CheckpointError, ParameterError
from exo_pin.model.parameters import DeviceParameters

if TYPE_CHECKING:
    from exo_pin.sim.env import ExoLeaderFollowerEnv

#: The shipped PPO adapter (``exo study`` / ``exo train ppo`` output copied here).
SHIPPED_PPO = Path(__file__).resolve().parents[1] / "checkpoints" / "ppo.pt"
#: The shipped PPO safe adapter (``exo train ppo --safe``, ``docs/safe_adaptation.md``).
SHIPPED_PPO_SAFE = Path(__file__).resolve().parents[1] / "checkpoints" / "ppo_safe_sparse.pt"
#: The shipped PPO residual adapter (``exo train ppo --residual``).
SHIPPED_PPO_RESIDUAL = (
    Path(__file__).resolve().parents[1] / "checkpoints" / "ppo_residual_sparse.pt"
)
#: Frames the paper's PPO adapter reads.
PAPER_FRAMES = 50


def architecture(
    preview_points: int,
    frames: int = PAPER_FRAMES,
    channels: Sequence[int] = PAPER_CHANNELS,
    dilations: Sequence[int] = PAPER_DILATIONS,
    kernel_size: int = PAPER_KERNEL_SIZE,
    kp: Sequence[float] = PAPER_KP,
    kd: Sequence[float] = PAPER_KD,
    torque_limit: Sequence[float] | None = None,
    hold_steps: int = 1,
) -> dict[str, Any]:
    """The JSON record that rebuilds the networks (stored in every PPO checkpoint).

    ``torque_limit`` [N m] defaults to the device's (``DeviceParameters().torque_limit``);
    ``hold_steps``, the control steps per decision, is recorded only when above 1 (the paper's
    task decides every step; its records predate the entry).
    """
    limit = DeviceParameters().torque_limit if torque_limit is None else torque_limit
    if not isinstance(frames, int) or frames < 1:
        raise ParameterError(f"frames={frames!r} must be an integer >= 1")
    return {
        "kind": "tcn_beta",
        "preview_points": int(preview_points),
        "frames": int(frames),
        "channels": [int(c) for c in channels],
        "dilations": [int(d) for d in dilations],
        "kernel_size": int(kernel_size),
        "kp": [float(x) for x in kp],
        "kd": [float(x) for x in kd],
        "torque_limit": [float(x) for x in limit],
    } | ({"hold_steps": int(hold_steps)} if hold_steps != 1 else {})


class FrameEncoder(nn.Module):
    """Stacked observations ``(..., F, n)`` -> the newest frame's TCN features ``(..., C)``."""

    def __init__(self, arch: dict[str, Any]) -> None:
        super().__init__()
        self.features = ObservationFeatures(
            arch["preview_points"], arch["kp"], arch["kd"], arch["torque_limit"]
        )
        self.tcn = TCN(
            self.features.out_features, arch["channels"], arch["kernel_size"], arch["dilations"]
        )
        self.out_features = self.tcn.out_features

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        return self.tcn(self.features(frames))


class BetaActorNet(nn.Module):
    """Frames -> Beta concentrations ``(alpha, beta)``, each ``(..., 2)`` and >= 1.

    Args:
        arch: :func:`architecture` record.
        bounds: ``(low, high)`` of the PD scale (buffers ``low`` / ``high``, checked on load).
        initial_concentration: ``alpha = beta`` at initialisation (> 1): the initial policy's
            mean is the middle of the bounds (scale 1 = the PD controller for ``[0, 2]``) with
            spread ``(high - low) / (2 sqrt(2 c + 1))``.
    """

    low: torch.Tensor
    high: torch.Tensor

    def __init__(
        self,
        arch: dict[str, Any],
        bounds: tuple[float, float],
        initial_concentration: float = 3.0,
    ) -> None:
        super().__init__()
        lo, hi = float(bounds[0]), float(bounds[1])
        if not lo < hi:
            raise ParameterError(f"bounds={bounds!r} must satisfy low < high")
        self.arch = dict(arch)
        self.encoder = FrameEncoder(arch)
        self.head = nn.Linear(self.encoder.out_features, 4)
        with torch.no_grad():
            self.head.weight.mul_(0.01)
            self.head.bias.fill_(raw_for_concentration(initial_concentration))
        self.register_buffer("low", torch.full((2,), lo))
        self.register_buffer("high", torch.full((2,), hi))

    @property
    def bounds(self) -> tuple[float, float]:
        """``(low, high)`` of the scale."""
        return float(self.low[0]), float(self.high[0])

    @property
    def features(self) -> ObservationFeatures:
        """The per-frame normalisation (its ``preview_points`` is checked by ``PDAdapter``)."""
        return self.encoder.features

    def forward(self, frames: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        raw = self.head(self.encoder(frames))
        conc = concentration_from_raw(raw)
        return conc[..., :2], conc[..., 2:]

    def distribution(self, frames: torch.Tensor) -> ScaledBeta:
        """The action distribution for stacked frames."""
        alpha, beta = self(frames)
        return ScaledBeta(alpha, beta, self.low, self.high)

    def mean_scale(self, frames: torch.Tensor) -> torch.Tensor:
        """The deterministic action: the Beta mean ``low + (high - low) alpha / (alpha + beta)``."""
        alpha, beta = self(frames)
        return self.low + (self.high - self.low) * alpha / (alpha + beta)


class CriticNet(nn.Module):
    """Frames -> state value ``(..., 1)`` (its own encoder)."""

    def __init__(self, arch: dict[str, Any]) -> None:
        super().__init__()
        self.encoder = FrameEncoder(arch)
        self.head = nn.Linear(self.encoder.out_features, 1)

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        return self.head(self.encoder(frames))


class StackedMeanPolicy(nn.Module):
    """One observation per call -> the mean scale, over the last ``frames`` observations.

    The first call after :meth:`reset_history` fills the history with that observation
    (``FrameStackObservation``'s ``padding_type="reset"``); later calls drop the oldest frame.
    """

    def __init__(self, actor: BetaActorNet, frames: int) -> None:
        super().__init__()
        if not isinstance(frames, int) or frames < 1:
            raise ParameterError(f"frames={frames!r} must be an integer >= 1")
        self.actor = actor
        self.frames = frames
        self._history: torch.Tensor | None = None

    @property
    def bounds(self) -> tuple[float, float]:
        return self.actor.bounds

    @property
    def features(self) -> ObservationFeatures:
        return self.actor.features

    def reset_history(self) -> None:
        """Forget the frames of the previous episode."""
        self._history = None

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        obs = obs.to(torch.float32)
        if self._history is None or self._history.shape[-1] != obs.shape[-1]:
            self._history = obs.unsqueeze(0).expand(self.frames, -1).clone()
        else:
            self._history = torch.cat([self._history[1:], obs.unsqueeze(0)])
        return self.actor.mean_scale(self._history)


class PPOAdapter(PDAdapter):
    """The PD adapter driven by a PPO policy: clears the frame history at every ``reset``.

    ``hold_steps`` and ``config`` as :class:`~controllers.adapter.PDAdapter`'s (a safe-task
    checkpoint: a decision every 10 steps, :meth:`~controllers.adapter.AdapterConfig.safe`); the
    history holds one frame per decision, as the policy was trained.
    """

    policy: StackedMeanPolicy

    def __init__(
        self,
        policy: StackedMeanPolicy,
        name: str = "ppo",
        hold_steps: int = 1,
        config: AdapterConfig | None = None,
    ) -> None:
        arch = policy.actor.arch
        super().__init__(
            policy,
            policy.bounds,
            tuple(arch["kp"]),
            tuple(arch["kd"]),
            name=name,
            hold_steps=hold_steps,
            config=config,
        )

    def reset(self, env: ExoLeaderFollowerEnv) -> None:
        self.policy.reset_history()
        super().reset(env)


def ppo_policy_from_checkpoint(path: str | Path) -> tuple[StackedMeanPolicy, dict[str, Any]]:
    """Rebuild the deterministic PPO policy from ``path`` (written by ``train_ppo``).

    Returns:
        The policy (eval mode) and ``{"config": ..., "metrics": ...}`` of the checkpoint.

    Raises:
        CheckpointError: missing file, not a PPO checkpoint, or tensors / bounds that do not
            match the recorded architecture.
    """
    path = Path(path)
    record = load_checkpoint(path)
    arch, bounds = record.config.get("policy"), record.config.get("bounds")
    if not isinstance(arch, dict) or arch.get("kind") != "tcn_beta" or bounds is None:
        raise CheckpointError(
            f"checkpoint {str(path)!r} is not a PPO (TCN + Beta) adapter: its configuration has "
            f"policy={arch!r}, bounds={bounds!r}"
        )
    try:
        actor = BetaActorNet(arch, (float(bounds[0]), float(bounds[1])))
        frames = int(arch["frames"])
    except (KeyError, TypeError, ValueError, ParameterError) as exc:
        raise CheckpointError(
            f"checkpoint {str(path)!r}: bad 'policy' entry {arch!r}: {exc}"
        ) from exc
    ckpt = load_checkpoint(path, expected=actor.state_dict(), bounds=actor.bounds)
    actor.load_state_dict(ckpt.state_dict)
    policy = StackedMeanPolicy(actor, frames)
    policy.eval()
    return policy, {"config": ckpt.config, "metrics": ckpt.metrics}


def load_ppo_adapter(path: str | Path, name: str = "ppo") -> PPOAdapter:
    """The :class:`PPOAdapter` of a checkpoint, run as it was trained: its decision period
    and, for a safe-task checkpoint, :meth:`~controllers.adapter.AdapterConfig.safe`."""
    policy, meta = ppo_policy_from_checkpoint(path)
    cfg = meta["config"]
    safety = cfg.get("safety", "none")
    config = AdapterConfig.for_task(safety, cfg.get("base", "pd"), cfg.get("strap_lead"))
    hold = int(policy.actor.arch.get("hold_steps", 1))
    return PPOAdapter(policy, name=name, hold_steps=hold, config=config)


def _ppo(arg: str | None) -> PPOAdapter:
    if arg is None:
        if not SHIPPED_PPO.is_file():
            raise CheckpointError(
                f"no shipped PPO adapter at {str(SHIPPED_PPO)!r}; train one with "
                "'exo train ppo --out DIR' and pass ppo:DIR/ppo.pt"
            )
        return load_ppo_adapter(SHIPPED_PPO, name="ppo")
    path = Path(arg)
    return load_ppo_adapter(path, name=f"ppo:{path.stem}")


def _shipped(kind: str, path: Path) -> Callable[[str | None], PPOAdapter]:
    """The factory of the shipped ``ppo_<kind>`` adapter (``exo train ppo --<kind>``)."""

    def factory(arg: str | None) -> PPOAdapter:
        name = f"ppo_{kind}"
        if arg is not None:
            raise ParameterError(
                f"'{name}:{arg}': expected {name} (the shipped PPO {kind} adapter); another PPO "
                "checkpoint runs as ppo:PATH"
            )
        if not path.is_file():
            raise CheckpointError(
                f"no shipped PPO {kind} adapter at {str(path)!r}; train one with "
                f"'exo train ppo --{kind} --out DIR' and pass ppo:DIR/{path.name}"
            )
        return load_ppo_adapter(path, name=name)

    return factory


register_controller("ppo", _ppo)
register_controller("ppo_safe", _shipped("safe", SHIPPED_PPO_SAFE))
register_controller("ppo_residual", _shipped("residual", SHIPPED_PPO_RESIDUAL))
