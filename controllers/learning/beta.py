"""A Beta distribution scaled to the adapter's bounds (the paper's PPO action distribution).

The PD scale ``a`` of the PPO adapter lies in ``[low, high]`` (the paper: ``[0, 2]``). A Beta
distribution on ``[0, 1]`` (Chou, Maturana and Scherer, 2017) stretched to the bounds has exactly
that support, with no probability mass wasted beyond the bounds (a Gaussian would need clipping,
which biases the policy gradient):

    a = low + (high - low) x,   x ~ Beta(alpha, beta),
    log p(a) = log Beta(x; alpha, beta) - log(high - low).

Float32 sampling can round ``x`` to exactly 0 or 1 for concentrated distributions, where the log
density is infinite; samples and the points where the density is evaluated are therefore kept
``EDGE`` (relative, 1e-6) inside the interval. The action is a vector (one scale per joint):
``log_prob`` and ``entropy`` sum over the last dimension (``event_shape == (n,)``), as torchrl's
losses expect of a multivariate action.
"""

from __future__ import annotations

import math

import torch
from torch import distributions
from torch.distributions import constraints

from exo_pin.exceptions import ParameterError

#: The empty sample shape (one draw).
SCALAR = torch.Size()
#: Relative margin kept between samples and the bounds (float32 rounding; see module docstring).
EDGE = 1e-6


class ScaledBeta(distributions.Distribution):
    """Independent Beta distributions on ``[low, high]``, one per action dimension.

    Args:
        concentration1: ``alpha`` (> 0), shape ``(..., n)``.
        concentration0: ``beta`` (> 0), same shape.
        low: Lower bound of the action (a float or a tensor broadcastable to the shape).
        high: Upper bound (> low).
        validate_args: As in :class:`torch.distributions.Distribution`.
    """

    arg_constraints = {
        "concentration1": constraints.positive,
        "concentration0": constraints.positive,
    }
    has_rsample = True

    def __init__(
        self,
        concentration1: torch.Tensor,
        concentration0: torch.Tensor,
        low: float | torch.Tensor = 0.0,
        high: float | torch.Tensor = 1.0,
        validate_args: bool | None = None,
    ) -> None:
        low_t = torch.as_tensor(low, dtype=concentration1.dtype, device=concentration1.device)
        high_t = torch.as_tensor(high, dtype=concentration1.dtype, device=concentration1.device)
        if not bool(torch.all(torch.isfinite(low_t) & torch.isfinite(high_t) & (high_t > low_t))):
            raise ParameterError(
                f"bounds low={low!r}, high={high!r} must be finite with low < high"
            )
        if concentration1.dim() < 1:
            raise ParameterError("concentration1 must have at least one (action) dimension")
        self.base = distributions.Beta(concentration1, concentration0, validate_args=validate_args)
        self.low, self.high = low_t, high_t
        self.width = high_t - low_t
        shape = self.base.batch_shape
        super().__init__(shape[:-1], shape[-1:], validate_args=validate_args)

    @property
    def concentration1(self) -> torch.Tensor:
        """``alpha`` of each dimension."""
        return self.base.concentration1

    @property
    def concentration0(self) -> torch.Tensor:
        """``beta`` of each dimension."""
        return self.base.concentration0

    @constraints.dependent_property(is_discrete=False, event_dim=1)
    def support(self) -> constraints.Constraint:
        return constraints.independent(constraints.interval(self.low, self.high), 1)

    def _to_unit(self, value: torch.Tensor) -> torch.Tensor:
        return ((value - self.low) / self.width).clamp(EDGE, 1.0 - EDGE)

    def rsample(
        self, sample_shape: torch.Size | list[int] | tuple[int, ...] = SCALAR
    ) -> torch.Tensor:
        x = self.base.rsample(torch.Size(sample_shape)).clamp(EDGE, 1.0 - EDGE)
        return self.low + self.width * x

    def sample(
        self, sample_shape: torch.Size | list[int] | tuple[int, ...] = SCALAR
    ) -> torch.Tensor:
        with torch.no_grad():
            return self.rsample(sample_shape)

    def log_prob(self, value: torch.Tensor) -> torch.Tensor:
        """Log density [1/unit of the action], summed over the action dimensions."""
        dens = self.base.log_prob(self._to_unit(value)) - torch.log(self.width)
        return dens.sum(-1)

    def entropy(self) -> torch.Tensor:
        """Differential entropy, summed over the action dimensions."""
        return (self.base.entropy() + torch.log(self.width)).sum(-1)

    @property
    def mean(self) -> torch.Tensor:
        return self.low + self.width * self.base.mean

    @property
    def mode(self) -> torch.Tensor:
        """The most likely action (defined for ``alpha, beta >= 1``; else the mean)."""
        a, b = self.concentration1, self.concentration0
        unimodal = (a >= 1) & (b >= 1) & (a + b > 2)
        x = torch.where(unimodal, (a - 1) / (a + b - 2).clamp_min(1e-12), self.base.mean)
        return self.low + self.width * x

    @property
    def variance(self) -> torch.Tensor:
        return self.width**2 * self.base.variance

    @property
    def deterministic_sample(self) -> torch.Tensor:
        """The action a deterministic policy takes: the mean (used by torchrl's DETERMINISTIC)."""
        return self.mean


def concentration_from_raw(raw: torch.Tensor) -> torch.Tensor:
    """``1 + softplus(raw)``: concentrations >= 1, so every Beta is unimodal (no U shape)."""
    return 1.0 + torch.nn.functional.softplus(raw)


def raw_for_concentration(value: float) -> float:
    """The raw output that :func:`concentration_from_raw` maps to ``value`` (> 1)."""
    if not value > 1.0:
        raise ParameterError(f"concentration {value!r} must be > 1")
    return math.log(math.expm1(value - 1.0))
