"""The follower's desired trajectory as data: its configuration, the trajectory, and the step
from IMU samples to the desired motion on the control grid (reconstruction and feasibility map).

Both pipelines build on this module: the paper's fixed half-cycle delay
(:mod:`exo_pin.gait.reference`) and the estimated-phase delay (:mod:`exo_pin.gait.phase_reference`).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pinocchio as pin

from exo_pin.conventions import (
    CONTROL_RATE,
    CYCLE_DURATION,
    CYCLE_DURATION_RANGE,
    IMU_RATE,
)
from exo_pin.exceptions import LeaderReferenceError, ParameterError
from exo_pin.gait.phase import ESTIMATORS
from exo_pin.gait.smoothing import affine_rescale, quasi_interpolate, soft_saturate
from exo_pin.gait.walks import parse_walk
from exo_pin.model.parameters import DeviceParameters

if TYPE_CHECKING:
    from exo_pin.model.leg import ExoLegModel

#: Most low-pass harmonics per cycle accepted: 50 harmonics of a 1.1 s stride reach 45 Hz, past
#: the 25 Hz a 50 Hz IMU can carry (gait kinematics hold almost nothing above ~10 Hz).
MAX_HARMONICS = 50
#: Feasibility maps (see :func:`build_reference`).
FEASIBILITY_MODES = ("soft", "affine", "fit", "none")
#: Delay modes (see :class:`ReferenceConfig`).
DELAY_MODES = ("fixed", "phase")
#: Look-ahead of the quasi-interpolant, in IMU periods.
LOOKAHEAD_SAMPLES = 3


def _finite(name: str, value: object, *, positive: bool = False, nonneg: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ParameterError(f"{name}={value!r} must be a real number")
    x = float(value)
    if not math.isfinite(x) or (positive and x <= 0.0) or (nonneg and x < 0.0):
        need = "> 0" if positive else ">= 0" if nonneg else "finite"
        raise ParameterError(f"{name}={value!r} must be finite and {need}")
    return x


@dataclass(frozen=True)
class ReferenceConfig:
    """How the leader reference is built.

    Attributes:
        source: ``"gait"`` (bundled cycle), ``"eq8"`` (the paper's eq. 8) or a CSV path with
            columns ``time_s,hip_rad,knee_rad``.
        cycle_duration: Gait cycle (stride) duration ``T`` [s], within ``CYCLE_DURATION_RANGE``
            (0.5 to 7 s: walking, and the paper's eq. 8 as printed); the period of ``"gait"`` and
            ``"eq8"``. A CSV keeps its own time and must span a whole number of cycles of about
            this length (within 5 %); its exact cycle length is then used.
        imu_rate: Leader IMU sampling rate [Hz].
        control_rate: Control rate [Hz]; an integer multiple of ``imu_rate``.
        imu_noise_std: Standard deviation of Gaussian IMU noise [rad].
        imu_latency: Delay between an IMU sample's measurement and its arrival [s].
        harmonics: Low-pass of the leader's motion: harmonics of the cycle frequency kept, 1 to
            ``MAX_HARMONICS`` (50) (6: about 5.5 Hz at 1.1 s, the customary ~6 Hz filter of gait
            kinematics); ``None``
            keeps the periodic cubic spline through the samples unfiltered. Ignored for ``"eq8"``.
        feasibility: ``"affine"`` (rescale the cycle's range into the band, then a soft guard
            into the ROM against noise), ``"fit"`` (rescale the cycle's whole range onto the whole
            band, the only map that makes the paper's eq. 8 feasible: its hip lies entirely above
            the range of motion), ``"soft"`` (smooth saturation into the band) or
            ``"none"`` (raise if the reference leaves the range of motion).
        rom_margin: Distance kept from each end of the range of motion [rad].
        soft_width: Width of the soft saturation's knee [rad] (larger: smoother, less exact).
        check_velocity: Raise if the desired velocity exceeds the device's limit.
        delay: ``"fixed"`` (the paper's: half the nominal cycle) or ``"phase"`` (the leader's
            motion at its estimated phase minus one half, :mod:`exo_pin.gait.phase_reference`).
        estimator: Phase estimator of ``delay="phase"``: ``"events"`` or ``"oscillators"``.
        max_delay_rate: Fastest decrease of the phase-mode delay [s/s] (the replay then runs
            at most this fraction faster than the leader).
        max_range_rate: Fastest change of the phase-mode running range [rad/s].
        hold_ramp: Time to blend into (or out of) the held posture while standing [s].
        columns: (hip, knee) columns of an OpenSim ``.mot`` / ``.sto`` source.
        knee_sign: ``1`` if that file's knee angle is positive in flexion, ``-1`` if negative
            (OpenSim gait2392).
        side: ``"L"`` or ``"R"``: the Plug-in Gait angles read from a ``.c3d`` source.

    ``source`` may also be ``"walk[:profile[:seed]]"`` (:mod:`exo_pin.gait.walks`) or an OpenSim
    ``.mot`` / ``.sto`` or ``.c3d`` recording (:mod:`exo_pin.gait.recording`, replayed once).
    """

    source: str = "gait"
    cycle_duration: float = CYCLE_DURATION
    imu_rate: float = IMU_RATE
    control_rate: float = CONTROL_RATE
    imu_noise_std: float = 0.0
    imu_latency: float = 0.0
    harmonics: int | None = 6
    feasibility: str = "affine"
    rom_margin: float = math.radians(3.0)
    soft_width: float = math.radians(4.0)
    check_velocity: bool = True
    delay: str = "fixed"
    estimator: str = "events"
    max_delay_rate: float = 0.08
    max_range_rate: float = 0.2
    hold_ramp: float = 0.8
    columns: tuple[str, str] = ("hip_flexion_r", "knee_angle_r")
    knee_sign: float = 1.0
    side: str = "L"

    def __post_init__(self) -> None:
        if not isinstance(self.source, str | os.PathLike):
            raise ParameterError(f"source={self.source!r} must be 'gait', 'eq8' or a CSV path")
        source = os.fspath(self.source)
        if (
            source not in ("gait", "eq8")
            and parse_walk(source) is None
            and not Path(source).is_file()
        ):
            raise LeaderReferenceError(
                f"source={source!r} is neither 'gait', 'eq8' nor an existing CSV file"
            )
        object.__setattr__(self, "source", source)
        cycle = _finite("cycle_duration", self.cycle_duration, positive=True)
        lo, hi = CYCLE_DURATION_RANGE
        if not lo <= cycle <= hi:
            raise ParameterError(
                f"cycle_duration={self.cycle_duration!r} s is not a walking stride: expected "
                f"{lo:g} to {hi:g} s (CYCLE_DURATION_RANGE; a stride lasts about 0.8 s brisk to "
                "3 s slow, 6.28 s is the paper's eq. 8 as printed)"
            )
        _finite("imu_rate", self.imu_rate, positive=True)
        _finite("control_rate", self.control_rate, positive=True)
        _finite("imu_noise_std", self.imu_noise_std, nonneg=True)
        _finite("imu_latency", self.imu_latency, nonneg=True)
        _finite("rom_margin", self.rom_margin, nonneg=True)
        _finite("soft_width", self.soft_width, positive=True)
        ratio = self.control_rate / self.imu_rate
        if ratio < 1.0 or abs(ratio - round(ratio)) > 1e-9 * ratio:
            raise ParameterError(
                f"control_rate={self.control_rate!r} Hz must be an integer multiple of "
                f"imu_rate={self.imu_rate!r} Hz (ratio {ratio:.6g})"
            )
        if self.harmonics is not None and (
            isinstance(self.harmonics, bool)
            or not isinstance(self.harmonics, int | np.integer)
            or not 1 <= self.harmonics <= MAX_HARMONICS
        ):
            raise ParameterError(
                f"harmonics={self.harmonics!r} must be None or an integer in [1, {MAX_HARMONICS}] "
                f"(MAX_HARMONICS: {MAX_HARMONICS} harmonics of a 1.1 s stride reach 45 Hz, past "
                "what a 50 Hz IMU carries)"
            )
        if self.delay not in DELAY_MODES:
            raise ParameterError(f"delay={self.delay!r}; expected one of {list(DELAY_MODES)}")
        if self.estimator not in ESTIMATORS:
            raise ParameterError(
                f"estimator={self.estimator!r}; expected one of {sorted(ESTIMATORS)}"
            )
        _finite("max_delay_rate", self.max_delay_rate, positive=True)
        _finite("max_range_rate", self.max_range_rate, positive=True)
        _finite("hold_ramp", self.hold_ramp, positive=True)
        if self.side not in ("L", "R"):
            raise ParameterError(f"side={self.side!r}; expected 'L' or 'R'")
        if self.knee_sign not in (1, -1):
            raise ParameterError(f"knee_sign={self.knee_sign!r} must be 1 or -1")
        if len(self.columns) != 2 or not all(isinstance(c, str) and c for c in self.columns):
            raise ParameterError(f"columns={self.columns!r} must be two column names (hip, knee)")
        object.__setattr__(self, "columns", tuple(self.columns))
        if self.feasibility not in FEASIBILITY_MODES:
            raise ParameterError(
                f"feasibility={self.feasibility!r}; expected one of {list(FEASIBILITY_MODES)}"
            )

    @property
    def steps_per_sample(self) -> int:
        """Control steps per IMU period (10 for 500 Hz / 50 Hz)."""
        return round(self.control_rate / self.imu_rate)


# --- the trajectory ------------------------------------------------------------------------------
def _frozen(x: object, dtype: type = np.float64) -> np.ndarray:
    arr: np.ndarray = np.array(x, dtype=dtype)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class ReferenceTrajectory:
    """The follower's desired trajectory on the control grid, and the IMU samples it came from.

    Attributes:
        control_dt: Control period [s].
        time: Control grid (N,) [s], from 0, covering at least ``duration + preview``.
        q: Desired angles (N, 2) [rad], inside ``[lower, upper]``.
        v: Desired velocities (N, 2) [rad/s].
        a: Desired accelerations (N, 2) [rad/s^2].
        imu_time: Measurement time of each IMU sample (M,) [s] (negative: recorded before t = 0).
        imu_q: IMU samples as measured (noise included) (M, 2) [rad].
        imu_steps: Control step at which each sample arrives (``imu_time + latency``) (M,).
        cycle_duration: Gait cycle ``T`` [s].
        delay: Delay of the desired behind the leader [s] (``T/2`` rounded to the control grid).
        delay_steps: ``delay`` in control steps.
        imu_target_steps: Control step at which the desired trajectory passes (up to the
            quasi-interpolant's O(h^4) error and the feasibility map) through each sample (M,).
        lookahead: How far past a time the reconstruction reads samples [s] (3 IMU periods).
        max_preview_steps: Longest causal preview [control steps].
        preview_steps: The preview this trajectory was built for [control steps].
        lower: Lower end of the feasible band (ROM + margin) [rad].
        upper: Upper end of the feasible band (ROM - margin) [rad].
        leader_min: The leader's smallest angle over a cycle, before the map [rad].
        leader_max: The leader's largest angle over a cycle, before the map [rad].
        source: Name of the leader source.
        walk: The :class:`~exo_pin.gait.walks.Walk` (ground truth) when the source is a walk.
        phase_log: ``delay="phase"``: per IMU sample, the knot time ``tau``, ``delay``, ``hold``
            weight, estimated ``phase`` and ``period``, ``walking`` flag and ``imu_time``.
        imu_held: Per IMU sample (M,), True where no sample was measured (a recording's gap) and
            the driver repeated the last one (empty: no sample held, every source but recordings).
    """

    control_dt: float
    time: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    imu_time: np.ndarray
    imu_q: np.ndarray
    imu_steps: np.ndarray
    cycle_duration: float
    delay: float
    delay_steps: int = 0
    imu_target_steps: np.ndarray = field(default_factory=lambda: _frozen([], np.int64))
    lookahead: float = 0.0
    max_preview_steps: int = 0
    preview_steps: int = 0
    lower: np.ndarray = field(default_factory=lambda: _frozen([-np.inf, -np.inf]))
    upper: np.ndarray = field(default_factory=lambda: _frozen([np.inf, np.inf]))
    leader_min: np.ndarray = field(default_factory=lambda: _frozen([np.nan, np.nan]))
    leader_max: np.ndarray = field(default_factory=lambda: _frozen([np.nan, np.nan]))
    source: str = ""
    walk: Any = None
    phase_log: dict[str, np.ndarray] | None = None
    imu_held: np.ndarray = field(default_factory=lambda: _frozen([], bool))

    @property
    def samples_held(self) -> int:
        """IMU samples held (repeated over a gap) [-]."""
        return int(np.count_nonzero(self.imu_held))

    def __post_init__(self) -> None:
        arrays = ("time", "q", "v", "a", "imu_time", "imu_q", "lower", "upper")
        for name in (*arrays, "leader_min", "leader_max"):
            object.__setattr__(self, name, _frozen(getattr(self, name)))
        for name in ("imu_steps", "imu_target_steps"):
            object.__setattr__(self, name, _frozen(getattr(self, name), np.int64))
        object.__setattr__(self, "imu_held", _frozen(self.imu_held, bool))

    @property
    def n_steps(self) -> int:
        """Number of control-grid points N."""
        return len(self.time)

    @property
    def cycle_steps(self) -> int:
        """One gait cycle in control steps (rounded)."""
        return round(self.cycle_duration / self.control_dt)

    def inverse_dynamics(self, model: ExoLegModel) -> np.ndarray:
        """Torque ``M a + C v + G`` [N m] (RNEA) the desired trajectory needs, shape (N, 2)."""
        data = model.model.createData()
        return np.array(
            [
                pin.rnea(model.model, data, q, v, a)
                for q, v, a in zip(self.q, self.v, self.a, strict=True)
            ]
        )

    def peak_torque(self, model: ExoLegModel) -> np.ndarray:
        """Peak ``|RNEA|`` per joint [N m] over the first gait cycle of the desired trajectory."""
        n = self.cycle_steps
        if self.n_steps < n:
            raise LeaderReferenceError(
                f"the trajectory has {self.n_steps} steps, less than one cycle ({n} steps)"
            )
        head = ReferenceTrajectory(
            self.control_dt, self.time[:n], self.q[:n], self.v[:n], self.a[:n],
            self.imu_time, self.imu_q, self.imu_steps, self.cycle_duration, self.delay,
        )  # fmt: skip
        return np.abs(head.inverse_dynamics(model)).max(axis=0)


def check_inside_rom(q: np.ndarray, t: np.ndarray, device: DeviceParameters, context: str) -> None:
    """Refuse a desired trajectory that leaves the device's range of motion.

    Args:
        q: Desired angles (N, 2) [rad].
        t: Their times (N,) [s].
        device: The range of motion.
        context: What built it, for the message (e.g. ``"feasibility='affine'"``).

    Raises:
        LeaderReferenceError: naming the first angle outside, its time and the range.
    """
    outside = np.any((q < device.lower) | (q > device.upper), axis=1)
    if np.any(outside):
        k = int(np.flatnonzero(outside)[0])
        raise LeaderReferenceError(
            f"the desired angle {q[k].tolist()} rad at t={t[k]:.4g} s leaves the range of motion "
            f"[{device.lower.tolist()}, {device.upper.tolist()}] rad ({context})"
        )


def desired_from_samples(
    config: ReferenceConfig,
    imu_q: np.ndarray,
    first_index: int,
    n_steps: int,
    delay_steps: int,
    *,
    device: DeviceParameters,
    leader_range: tuple[np.ndarray, np.ndarray],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The desired (q, v, a) on the control grid from IMU samples (steps 3 to 5 of the pipeline).

    Args:
        config: Rates and feasibility map.
        imu_q: IMU samples (M, 2) [rad], sample ``first_index + m`` measured at
            ``(first_index + m) / imu_rate``.
        first_index: Index of ``imu_q[0]``.
        n_steps: Points of the control grid ``k / control_rate``, k = 0 .. n_steps - 1.
        delay_steps: Delay of the desired behind the leader [control steps].
        device: Range of motion.
        leader_range: The leader's (min, max) angle over a cycle [rad] (for the affine map).

    Returns:
        Desired angle [rad], velocity [rad/s] and acceleration [rad/s^2], each (n_steps, 2).
    """
    dt, h = 1.0 / config.control_rate, 1.0 / config.imu_rate
    s = (np.arange(n_steps) - delay_steps) * dt
    q, v, a = quasi_interpolate(imu_q, first_index, h, s)
    return _feasible(config, q, v, a, device, leader_range)


def _feasible(
    config: ReferenceConfig,
    q: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
    device: DeviceParameters,
    leader_range: tuple[np.ndarray, np.ndarray],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    lower = device.lower + config.rom_margin
    upper = device.upper - config.rom_margin
    if np.any(upper <= lower):
        raise ParameterError(
            f"rom_margin={config.rom_margin!r} rad leaves no room in the range of motion "
            f"[{device.lower.tolist()}, {device.upper.tolist()}] rad"
        )
    if config.feasibility == "soft":
        q, v, a = soft_saturate(q, v, a, lower, upper, config.soft_width)
    elif config.feasibility in ("affine", "fit"):
        fit = config.feasibility == "fit"
        q, v, a = affine_rescale(
            q, v, a, leader_range[0], leader_range[1], lower, upper, fit_outside=fit
        )
        if config.rom_margin > 0.0:  # guard against IMU noise: identity to 1e-4 rad in the band
            q, v, a = soft_saturate(q, v, a, device.lower, device.upper, config.rom_margin / 4.0)
    return q, v, a
