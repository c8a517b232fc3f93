"""The wearer's torque and disturbances: the ``tau_human + tau_dist`` of the paper's eq. (3).

The wearer (hemiparetic side) contributes

    tau_human[k] = f * RNEA(q_d[k], v_d[k], a_d[k]) - K (q - q_rest) - D v

a weakened residual voluntary torque (a fraction ``f`` of what inverse dynamics says the desired
trajectory needs) and a passive, spasticity-like joint stiffness ``K`` about a rest angle and
damping ``D``. Disturbances are Gaussian noise held for a control step (or band-limited: a
first-order Gauss-Markov process) plus Poisson-timed half-sine pushes. Everything is seeded by the
caller's generator, and :meth:`HumanConfig.clean` / :meth:`DisturbanceConfig.clean` switch it off.
See ``docs/reference.md`` for the default scenario and its sources.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin
from scipy.signal import lfilter

from exo_pin.conventions import JOINTS
from exo_pin.exceptions import ParameterError, ShapeError
from exo_pin.model.parameters import _check_pair

if TYPE_CHECKING:
    from exo_pin.gait.reference import ReferenceTrajectory
    from exo_pin.model.leg import ExoLegModel


def _nonneg_pair(name: str, value: object) -> tuple[float, float]:
    pair = _check_pair(name, value, positive=False)
    for joint, v in zip(JOINTS, pair, strict=True):
        if v < 0.0:
            raise ParameterError(f"{name}[{joint}]={v!r} must be >= 0")
    return pair


def _scalar(name: str, value: object, low: float = 0.0, high: float = math.inf) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ParameterError(f"{name}={value!r} must be a real number")
    x = float(value)
    if not (math.isfinite(x) and low <= x <= high):
        raise ParameterError(f"{name}={value!r} must be finite and in [{low}, {high}]")
    return x


@dataclass(frozen=True)
class HumanConfig:
    """The wearer's torque on the exoskeleton leg.

    Attributes:
        residual_fraction: Weakened voluntary torque, as a fraction of the inverse-dynamics torque
            the desired reference needs, in [0, 1].
        stiffness: Passive joint stiffness ``K`` (hip, knee) [N m/rad], >= 0.
        rest_angle: Angle at which the passive stiffness is slack (hip, knee) [rad].
        damping: Passive joint damping ``D`` (hip, knee) [N m s/rad], >= 0.
    """

    residual_fraction: float = 0.3
    stiffness: tuple[float, float] = (0.0, 0.0)
    rest_angle: tuple[float, float] = (0.0, 0.0)
    damping: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "residual_fraction", _scalar("residual_fraction", self.residual_fraction, 0, 1)
        )
        object.__setattr__(self, "stiffness", _nonneg_pair("stiffness", self.stiffness))
        object.__setattr__(self, "rest_angle", _check_pair("rest_angle", self.rest_angle, False))
        object.__setattr__(self, "damping", _nonneg_pair("damping", self.damping))

    @classmethod
    def clean(cls) -> HumanConfig:
        """No wearer torque at all (a passive, limp leg with no residual effort)."""
        return cls(residual_fraction=0.0)

    @classmethod
    def default_scenario(cls) -> HumanConfig:
        """A weakened, mildly spastic leg (values and sources in ``docs/reference.md``)."""
        return cls(
            residual_fraction=0.3,
            stiffness=(3.0, 2.0),
            rest_angle=(math.radians(15.0), math.radians(20.0)),
            damping=(0.5, 0.3),
        )


@dataclass(frozen=True)
class DisturbanceConfig:
    """Disturbance torques on the exoskeleton leg.

    Attributes:
        noise_std: Standard deviation of the torque noise (hip, knee) [N m], >= 0.
        noise_correlation_time: 0: white noise, a fresh value each control step (held for the
            step); > 0: a stationary first-order Gauss-Markov process with this time constant [s]
            (band-limited to about ``1 / (2 pi tau)`` Hz) and the same standard deviation.
        push_rate: Mean number of pushes per second (Poisson process) [1/s], >= 0.
        push_magnitude: Peak torque of a push (hip, knee) [N m], >= 0; each push has a random
            sign, shared by both joints.
        push_duration: Duration of a push (half-sine pulse) [s], > 0.
    """

    noise_std: tuple[float, float] = (0.0, 0.0)
    noise_correlation_time: float = 0.0
    push_rate: float = 0.0
    push_magnitude: tuple[float, float] = (0.0, 0.0)
    push_duration: float = 0.1

    def __post_init__(self) -> None:
        object.__setattr__(self, "noise_std", _nonneg_pair("noise_std", self.noise_std))
        object.__setattr__(
            self,
            "noise_correlation_time",
            _scalar("noise_correlation_time", self.noise_correlation_time),
        )
        object.__setattr__(self, "push_rate", _scalar("push_rate", self.push_rate))
        object.__setattr__(
            self, "push_magnitude", _nonneg_pair("push_magnitude", self.push_magnitude)
        )
        duration = _scalar("push_duration", self.push_duration)
        if duration <= 0.0:
            raise ParameterError(f"push_duration={self.push_duration!r} s must be > 0")
        object.__setattr__(self, "push_duration", duration)

    @property
    def is_clean(self) -> bool:
        """Whether every disturbance is off."""
        return max(self.noise_std) == 0.0 and (
            self.push_rate == 0.0 or max(self.push_magnitude) == 0.0
        )

    @classmethod
    def clean(cls) -> DisturbanceConfig:
        """No disturbance."""
        return cls()

    @classmethod
    def default_scenario(cls) -> DisturbanceConfig:
        """Small band-limited torque noise and an occasional push (see ``docs/reference.md``)."""
        return cls(
            noise_std=(1.0, 0.5),
            noise_correlation_time=0.05,
            push_rate=0.2,
            push_magnitude=(10.0, 5.0),
            push_duration=0.1,
        )


class HumanTorque:
    """The wearer's torque at each control step, for the current joint state.

    Attributes:
        config: The configuration.
        residual: Residual voluntary torque on the control grid (N, 2) [N m] (read-only).
        stiffness: ``K`` (2,) [N m/rad].
        rest_angle: ``q_rest`` (2,) [rad].
        damping: ``D`` (2,) [N m s/rad].
    """

    def __init__(
        self, model: ExoLegModel, reference: ReferenceTrajectory, config: HumanConfig
    ) -> None:
        self.config = config
        n = len(reference.time)
        if config.residual_fraction == 0.0:
            residual = np.zeros((n, 2))
        else:
            data = model.model.createData()
            rnea = [
                pin.rnea(model.model, data, q, v, a)
                for q, v, a in zip(reference.q, reference.v, reference.a, strict=True)
            ]
            residual = config.residual_fraction * np.array(rnea)
        residual.setflags(write=False)
        self.residual: np.ndarray = residual
        self.stiffness = np.array(config.stiffness)
        self.rest_angle = np.array(config.rest_angle)
        self.damping = np.array(config.damping)

    def passive(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Passive torque ``-K (q - q_rest) - D v`` [N m]; broadcasts over leading axes."""
        return -self.stiffness * (q - self.rest_angle) - self.damping * v

    def torque(self, k: int, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The wearer's torque [N m] at control step ``k`` for angle ``q`` [rad], velocity ``v``
        [rad/s] (no validation: called every control step)."""
        return self.residual[k] - self.stiffness * (q - self.rest_angle) - self.damping * v


def push_onsets(
    config: DisturbanceConfig, n_steps: int, control_dt: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Draw the pushes of an episode: Poisson arrivals at ``push_rate``.

    Returns:
        ``(onset_steps, signs)``: the control step at which each push starts (sorted) and its
        sign (+1 or -1).
    """
    horizon = n_steps * control_dt
    if config.push_rate == 0.0:
        return np.zeros(0, np.int64), np.zeros(0)
    count = int(rng.poisson(config.push_rate * horizon))
    times = np.sort(rng.uniform(0.0, horizon, count))
    signs = rng.choice(np.array([-1.0, 1.0]), size=count)
    return np.minimum((times / control_dt).astype(np.int64), n_steps - 1), signs


def disturbance_torques(
    config: DisturbanceConfig, n_steps: int, control_dt: float, rng: np.random.Generator
) -> np.ndarray:
    """Disturbance torque per control step [N m], shape (n_steps, 2), drawn from ``rng``.

    Noise is drawn first (all steps), then the pushes (:func:`push_onsets`); a clean configuration
    returns exact zeros and draws nothing.
    """
    if isinstance(n_steps, bool) or not isinstance(n_steps, int | np.integer) or n_steps < 0:
        raise ShapeError(f"n_steps={n_steps!r} must be an integer >= 0")
    dt = _scalar("control_dt", control_dt)
    if dt <= 0.0:
        raise ParameterError(f"control_dt={control_dt!r} s must be > 0")
    out = np.zeros((int(n_steps), 2))
    std = np.array(config.noise_std)
    if n_steps and std.max() > 0.0:
        white = rng.standard_normal((n_steps, 2))
        if config.noise_correlation_time > 0.0:
            phi = math.exp(-dt / config.noise_correlation_time)
            gain = math.sqrt(1.0 - phi * phi)
            # x[0] ~ N(0, 1) (stationary start), x[k] = phi x[k-1] + sqrt(1 - phi^2) w[k].
            out[0] = white[0]
            if n_steps > 1:
                out[1:], _ = lfilter([gain], [1.0, -phi], white[1:], axis=0, zi=phi * white[:1])
        else:
            out[:] = white
        out *= std
    magnitude = np.array(config.push_magnitude)
    if n_steps and config.push_rate > 0.0 and magnitude.max() > 0.0:
        onsets, signs = push_onsets(config, n_steps, dt, rng)
        width = max(1, round(config.push_duration / dt))
        pulse = np.sin(math.pi * (np.arange(width) + 0.5) / width)
        for start, sign in zip(onsets, signs, strict=True):
            stop = min(n_steps, start + width)
            out[start:stop] += sign * np.outer(pulse[: stop - start], magnitude)
    return out
