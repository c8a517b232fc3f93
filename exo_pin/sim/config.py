"""Configuration of the leader-follower environment and of subject randomisation."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from exo_pin.conventions import (
    EPISODE_DURATION,
    MAX_EPISODE_DURATION,
    PHYSICS_SUBSTEPS,
    PREVIEW_HORIZON,
    PREVIEW_POINTS,
    ROM_PENALTY,
    SPARSE_PERIOD,
    VELOCITY_PENALTY,
)
from exo_pin.exceptions import ParameterError
from exo_pin.gait.reference import ReferenceConfig
from exo_pin.model.limits import BODY_MASS_KG, HEIGHT_M
from exo_pin.model.parameters import DeviceParameters, LegParameters, subject_from_anthropometry
from exo_pin.sim.cuffs import CuffConfig
from exo_pin.sim.person import PersonConfig
from exo_pin.sim.wearer import DisturbanceConfig, HumanConfig

#: Reward modes.
REWARD_MODES = ("dense", "sparse")
#: Action modes: torque [N m], or the fraction of the device's maximum torque in [-1, 1].
ACTION_MODES = ("torque", "normalized")
#: Whose joints the tracking reward measures (:attr:`EnvConfig.tracking_joints`).
TRACKING_JOINTS = ("device", "person")


@dataclass(frozen=True)
class SubjectDistribution:
    """Subjects drawn per episode (domain randomisation).

    A subject is built from a body mass and height drawn uniformly (Winter's anthropometric table,
    plus the device's link masses), then each segment's mass, centre-of-mass distance and inertia
    is multiplied by an independent factor drawn uniformly in ``[1 - scatter, 1 + scatter]``
    (people differ from the table). Draws that are not physically valid are redrawn.

    Attributes:
        body_mass: Range of body mass [kg].
        height: Range of height [m].
        scatter: Relative spread of each segment parameter around the table's value [-].
    """

    body_mass: tuple[float, float] = (55.0, 95.0)
    height: tuple[float, float] = (1.55, 1.90)
    scatter: float = 0.1

    def __post_init__(self) -> None:
        for name in ("body_mass", "height"):
            lo, hi = getattr(self, name)
            if not (0 < lo <= hi and math.isfinite(hi)):
                raise ParameterError(f"{name}=({lo!r}, {hi!r}) must satisfy 0 < min <= max")
            low, high = BODY_MASS_KG if name == "body_mass" else HEIGHT_M
            if not low <= lo <= hi <= high:
                unit = "kg" if name == "body_mass" else "m"
                raise ParameterError(
                    f"{name}=({lo!r}, {hi!r}) {unit} must lie in the plausible range "
                    f"[{low:g}, {high:g}] {unit} (exo_pin.model.limits)"
                )
        if not 0 <= self.scatter < 0.5:
            raise ParameterError(f"scatter={self.scatter!r} must be in [0, 0.5)")

    def sample(self, rng: np.random.Generator, device: DeviceParameters) -> LegParameters:
        """Draw one subject with ``rng``."""
        for _ in range(100):
            mass = rng.uniform(*self.body_mass)
            height = rng.uniform(*self.height)
            base = subject_from_anthropometry(mass, height, device)
            factors = rng.uniform(1 - self.scatter, 1 + self.scatter, size=6)
            try:
                return base.replace(
                    m_t=base.m_t * factors[0],
                    m_s=base.m_s * factors[1],
                    l_ct=base.l_ct * factors[2],
                    l_cs=base.l_cs * factors[3],
                    I_t=base.I_t * factors[4],
                    I_s=base.I_s * factors[5],
                    name=f"random ({mass:.1f} kg, {height:.2f} m)",
                )
            except ParameterError:
                continue
        raise ParameterError(f"could not draw a valid subject from {self!r} in 100 tries")


@dataclass(frozen=True)
class EnvConfig:
    """Everything that defines an episode of :class:`~exo_pin.sim.env.ExoLeaderFollowerEnv`.

    Attributes:
        reference: The leader reference pipeline (source, cadence, IMU rate, noise, latency).
        human: The wearer's torque (residual voluntary fraction, passive stiffness and damping);
            default :meth:`HumanConfig.default_scenario`.
        disturbance: Disturbance torques (noise, pushes); default
            :meth:`DisturbanceConfig.default_scenario`.
        subject: Fixed subject: ``None`` (the committed default URDF), leg parameters, or a URDF
            path. Ignored when ``subjects`` is set.
        subjects: Draw a subject per episode from this distribution (domain randomisation).
        device: Device limits used for parameter subjects and drawn subjects (a URDF carries its
            own).
        episode_duration: Length of an episode [s], in (0, ``MAX_EPISODE_DURATION``] (600 s);
            ``max_episode_steps`` is this over ``control_dt``.
        physics_substeps: RK4 physics steps per control step (4 gives 2 kHz at 500 Hz control).
        action_mode: ``"torque"`` (the action is the torque command [N m]) or ``"normalized"``
            (the fraction of the device's maximum torque, in [-1, 1]).
        reward_mode: ``"dense"`` (every control step) or ``"sparse"`` (one reward every
            ``sparse_period`` steps, on the leader's IMU samples, scaled by the period).
        sparse_period: Control steps per sparse reward (10: the IMU period).
        reward_scale: Reward per radian of absolute tracking error (summed over the joints) [1/rad].
        velocity_penalty: Reward added for each joint whose velocity limit is hit in a step.
        rom_penalty: Reward added when the range of motion is left (the episode then ends).
        preview_horizon: Furthest look-ahead of the desired trajectory in the observation [s].
        preview_points: Number of desired samples in the observation, evenly spaced over
            ``[0, preview_horizon]``.
        encoder_resolution: Encoder counts per joint revolution (``None``: exact angles).
        angle_noise_std: Encoder angle noise [rad].
        velocity_noise_std: Velocity measurement noise [rad/s].
        acceleration_noise_std: Acceleration measurement noise [rad/s^2].
        initial_angle_noise: Std of the initial angle offset from the desired one [rad].
        person: The wearer as a person (own intent and timing, spasticity), added to ``human``;
            ``None`` (default): the oracle wearer alone. Named wearers:
            :mod:`exo_pin.sim.scenarios`.
        cuffs: ``None``: the rigid wearer (person and device one body per segment, today's
            model); a :class:`~exo_pin.sim.cuffs.CuffConfig`: the person's segments as their own
            links strapped to the device by spring-damper cuffs (``docs/cuffs.md``).
        cuff_sensor: With ``cuffs``, append the cuff load cells' reading (normal, axial force on
            each exo link [N], :func:`~exo_pin.sim.cuffs.sensor_reading`) after the observation
            (the :class:`~exo_pin.conventions.ObservationLayout` is unchanged before it).
        interaction_weight: Weight of the reward's ``interaction`` term per newton of cuff force
            (``-w (|F_thigh| + |F_shank|)``) [1/N], >= 0; 0 (the default) leaves today's reward.
        tracking_joints: Whose joints the reward's tracking term measures: ``"device"`` (the
            default: the exoskeleton's, as its encoders read them) or ``"person"`` (with
            ``cuffs``, the person's own hip and knee, the simulator's truth: what the metrics
            of a cuffed wearer report; a controller still observes only the device). Without
            cuffs the two are the same joints.
    """

    reference: ReferenceConfig = field(default_factory=ReferenceConfig)
    human: HumanConfig = field(default_factory=HumanConfig.default_scenario)
    disturbance: DisturbanceConfig = field(default_factory=DisturbanceConfig.default_scenario)
    subject: LegParameters | str | Path | None = None
    subjects: SubjectDistribution | None = None
    device: DeviceParameters = field(default_factory=DeviceParameters)
    episode_duration: float = EPISODE_DURATION
    physics_substeps: int = PHYSICS_SUBSTEPS
    action_mode: str = "torque"
    reward_mode: str = "dense"
    sparse_period: int = SPARSE_PERIOD
    reward_scale: float = 1.0
    velocity_penalty: float = VELOCITY_PENALTY
    rom_penalty: float = ROM_PENALTY
    preview_horizon: float = PREVIEW_HORIZON
    preview_points: int = PREVIEW_POINTS
    encoder_resolution: int | None = None
    angle_noise_std: float = 0.0
    velocity_noise_std: float = 0.0
    acceleration_noise_std: float = 0.0
    initial_angle_noise: float = 0.0
    person: PersonConfig | None = None
    cuffs: CuffConfig | None = None
    cuff_sensor: bool = False
    interaction_weight: float = 0.0
    tracking_joints: str = "device"

    def __post_init__(self) -> None:
        if self.tracking_joints not in TRACKING_JOINTS:
            raise ParameterError(
                f"tracking_joints={self.tracking_joints!r} must be one of {TRACKING_JOINTS}"
            )
        if self.action_mode not in ACTION_MODES:
            raise ParameterError(f"action_mode={self.action_mode!r} must be one of {ACTION_MODES}")
        if self.reward_mode not in REWARD_MODES:
            raise ParameterError(f"reward_mode={self.reward_mode!r} must be one of {REWARD_MODES}")
        duration = self.episode_duration
        if isinstance(duration, bool) or not isinstance(duration, int | float | np.number):
            raise ParameterError(f"episode_duration={duration!r} must be a number of seconds")
        if not 0 < duration <= MAX_EPISODE_DURATION:  # also refuses NaN and inf
            raise ParameterError(
                f"episode_duration={duration!r} s must be in (0, {MAX_EPISODE_DURATION:g}] s "
                f"(MAX_EPISODE_DURATION, {MAX_EPISODE_DURATION / 60:g} minutes); split a longer "
                "run into episodes"
            )
        for name in ("physics_substeps", "sparse_period", "preview_points"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ParameterError(f"{name}={value!r} must be an integer >= 1")
        if not self.preview_horizon >= 0:
            raise ParameterError(f"preview_horizon={self.preview_horizon!r} must be >= 0 [s]")
        if self.encoder_resolution is not None and (
            not isinstance(self.encoder_resolution, int) or self.encoder_resolution < 2
        ):
            raise ParameterError(
                f"encoder_resolution={self.encoder_resolution!r} must be None or an integer >= 2"
            )
        for name in (
            "angle_noise_std",
            "velocity_noise_std",
            "acceleration_noise_std",
            "initial_angle_noise",
        ):
            if not getattr(self, name) >= 0:
                raise ParameterError(f"{name}={getattr(self, name)!r} must be >= 0")
        if self.person is not None and not isinstance(self.person, PersonConfig):
            raise ParameterError(f"person={self.person!r} must be None or a PersonConfig")
        if self.cuffs is not None and not isinstance(self.cuffs, CuffConfig):
            raise ParameterError(f"cuffs={self.cuffs!r} must be None or a CuffConfig")
        if not isinstance(self.cuff_sensor, bool):
            raise ParameterError(f"cuff_sensor={self.cuff_sensor!r} must be True or False")
        if self.cuff_sensor and self.cuffs is None:
            raise ParameterError("cuff_sensor=True needs cuffs (a CuffConfig): no cuffs, no sensor")
        weight = self.interaction_weight
        if isinstance(weight, bool) or not (
            isinstance(weight, int | float) and math.isfinite(weight) and weight >= 0
        ):
            raise ParameterError(
                f"interaction_weight={weight!r} must be a finite number >= 0 [1/N]"
            )
        if self.subject is not None and not isinstance(self.subject, LegParameters | str | Path):
            raise ParameterError(
                f"subject={self.subject!r} must be None, LegParameters, or a URDF/parameters path"
            )

    @property
    def control_dt(self) -> float:
        """Control period [s]."""
        return 1.0 / self.reference.control_rate

    @property
    def physics_dt(self) -> float:
        """Physics step [s]."""
        return self.control_dt / self.physics_substeps

    @property
    def max_episode_steps(self) -> int:
        """Control steps per episode."""
        return int(round(self.episode_duration / self.control_dt))

    @property
    def preview_offsets(self) -> np.ndarray:
        """Control-step offsets of the desired samples in the observation."""
        horizon_steps = int(round(self.preview_horizon / self.control_dt))
        return np.round(np.linspace(0, horizon_steps, self.preview_points)).astype(np.int64)

    @classmethod
    def clean(cls, **changes: object) -> EnvConfig:
        """A configuration with no wearer torque, no disturbance and no sensor noise."""
        base = {
            "human": HumanConfig.clean(),
            "disturbance": DisturbanceConfig.clean(),
        }
        base.update(changes)
        return cls(**base)  # type: ignore[arg-type]
