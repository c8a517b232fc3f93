"""Seeded walks: the bundled gait cycle time-warped along a speed profile, with stops and starts.

A walk is the leader's true motion over an episode when it does not repeat one cycle: its stride
time and the range of its hip and knee change with walking speed, and it may stop and start again.
It knows its own ground truth: the true phase [strides] and stride time at any time, and where it
stands. Profiles (:data:`PROFILES`), their parameters drawn from the seed:

* ``steady``: one stride time, uniform in [0.95, 1.25] s.
* ``accelerating`` / ``decelerating``: the stride time changes by 0.2 to 0.3 s (uniform) over 6 s,
  from [1.10, 1.25] s down (accelerating) or from [0.95, 1.05] s up, along a quintic smoothstep
  starting 2 to 4 s into the episode.
* ``stop_and_go``: walks at [1.0, 1.2] s, stops 3 to 5 s in (over one stride: the phase slows to
  rest while the leg blends into the standing pose), stands 1.5 to 3 s, starts again (the reverse,
  over one stride) at a new stride time in [1.0, 1.2] s.

Speed-kinematics relations (the walk is specified by stride time; speed follows from it):

* Stride time vs speed: stride length grows as the square root of speed (Grieve, "Gait patterns
  and the speed of walking", Biomed. Eng. 3:119-122, 1968; Grieve and Gear, Ergonomics 9:379-399,
  1966), so stride time ``T = T_ref (v / v_ref)^(-1/2)`` with ``T_ref`` = 1.1 s at ``v_ref`` =
  1.2 m/s.
* Range vs speed: peak hip and knee flexion grow about linearly with speed (Lelas, Merriman, Riley,
  Kerrigan, "Predicting peak kinematic and kinetic parameters from gait speed", Gait Posture
  17:106-112, 2003). Each joint's excursion about its cycle mean is scaled by
  ``1 + k (v - v_ref)`` with ``k`` = 0.30 (hip) and 0.10 (knee) per m/s: slopes chosen of that
  paper's magnitude (a few degrees per 0.1 m/s), not fitted to its tables.

Velocity limit: the walk's peak joint velocity must stay below ``velocity_margin`` (0.95) times
:attr:`DeviceParameters.velocity_limit`. With ``on_fast="slow"`` (default) every stride time is
lengthened by the same time (so the profile's changes of stride time are kept), the peak's excess
ratio times the shortest stride, repeated until it holds; the time added is kept in
:attr:`Walk.lengthened_by`; with ``on_fast="raise"`` the walk is refused.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from exo_pin.conventions import CYCLE_DURATION, JOINTS
from exo_pin.exceptions import LeaderReferenceError, ParameterError
from exo_pin.gait.leader import LeaderMotion, leader_motion
from exo_pin.model.parameters import DeviceParameters

#: Speed profiles.
PROFILES = ("steady", "accelerating", "decelerating", "stop_and_go")
#: Speed at the reference stride time [m/s].
REFERENCE_SPEED = 1.2
#: Range scaling with speed, (hip, knee) [1 / (m/s)].
RANGE_SLOPE = (0.30, 0.10)
#: The leader's standing pose (hip, knee) [rad].
STANDING_POSE = (0.0, math.radians(5.0))
#: Grid of a walk [s].
WALK_DT = 1e-3
#: How long the leader has walked before t = 0 [s].
HISTORY = 3.0


def stride_time(speed: np.ndarray | float, reference: float = CYCLE_DURATION) -> np.ndarray:
    """Stride time [s] at ``speed`` [m/s]: ``reference (speed / 1.2 m/s)^(-1/2)`` (Grieve 1968)."""
    return reference * np.sqrt(REFERENCE_SPEED / np.asarray(speed, dtype=np.float64))


def speed_of(period: np.ndarray | float, reference: float = CYCLE_DURATION) -> np.ndarray:
    """Walking speed [m/s] at stride time ``period`` [s] (inverse of :func:`stride_time`)."""
    return REFERENCE_SPEED * (reference / np.asarray(period, dtype=np.float64)) ** 2


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x**3 * (10.0 - 15.0 * x + 6.0 * x**2)


@dataclass(frozen=True, eq=False)
class Walk:
    """A walk on a 1 kHz grid from ``-HISTORY`` to ``duration`` (ground truth included).

    Attributes:
        profile: Name of the speed profile.
        seed: Seed it was drawn with.
        time: Grid (n,) [s].
        angles: Leader angles (n, 2) [rad].
        velocity: Leader velocities (n, 2) [rad/s].
        phase: True phase [strides] (n,), unwrapped; 0 at the template's first row.
        period: True stride time (n,) [s] (the stride time being walked at, before slowing to stop).
        standing: Weight of the standing pose (n,) in [0, 1] (1: standing still).
        starts: Times [s] at which a walking bout starts (the grid's start, each restart).
        stops: Times [s] at which the leader comes to rest.
        lengthened_by: Time added to every stride for the velocity limit [s] (0: none).
        name: ``walk:<profile>:<seed>`` or the recording's path.
        truth: Where the ground truth comes from (generated, or an offline estimate).
        gaps: A recording's gaps, ``(last time before, first time after)`` [s] in episode time:
            no sample was measured strictly inside (:mod:`exo_pin.gait.recording`).
    """

    profile: str
    seed: int
    time: np.ndarray
    angles: np.ndarray
    velocity: np.ndarray
    phase: np.ndarray
    period: np.ndarray
    standing: np.ndarray
    starts: tuple[float, ...]
    stops: tuple[float, ...]
    lengthened_by: float = 0.0
    name: str = field(default="")
    truth: str = "generated: the walk's own phase and stride time"
    gaps: tuple[tuple[float, float], ...] = ()

    def _interp(self, values: np.ndarray, t: np.ndarray | float) -> np.ndarray:
        t = np.asarray(t, dtype=np.float64)
        if np.any(t < self.time[0] - 1e-9) or np.any(t > self.time[-1] + 1e-9):
            raise LeaderReferenceError(
                f"time outside the walk [{self.time[0]:.4g}, {self.time[-1]:.4g}] s requested"
            )
        if values.ndim == 1:
            return np.interp(t, self.time, values)
        return np.stack([np.interp(t, self.time, values[:, j]) for j in range(2)], axis=-1)

    def angles_at(self, t: np.ndarray | float, derivative: int = 0) -> np.ndarray:
        """Leader angles [rad] (derivative 0) or velocities [rad/s] (1) at ``t``, shape (..., 2)."""
        if derivative not in (0, 1):
            raise ParameterError(f"derivative={derivative!r}; a walk gives 0 or 1")
        return self._interp(self.angles if derivative == 0 else self.velocity, t)

    def phase_at(self, t: np.ndarray | float) -> np.ndarray:
        """True phase [strides] at ``t``."""
        return self._interp(self.phase, t)

    def period_at(self, t: np.ndarray | float) -> np.ndarray:
        """True stride time [s] at ``t``."""
        return self._interp(self.period, t)

    def standing_at(self, t: np.ndarray | float) -> np.ndarray:
        """Standing weight at ``t`` (1: standing still, 0: walking)."""
        return self._interp(self.standing, t)

    def time_at_phase(self, phase: np.ndarray | float) -> np.ndarray:
        """The (first) time [s] at which the true phase reached ``phase``."""
        return np.interp(phase, self.phase, self.time)

    def motion(self) -> LeaderMotion:
        """The walk as a :class:`LeaderMotion` (not periodic: ``period`` is its span)."""
        span = float(self.time[-1] - self.time[0])
        return LeaderMotion(span, float(self.period[0]), self.name, self.angles_at)


def _profile(
    profile: str, rng: np.random.Generator, t: np.ndarray
) -> tuple[np.ndarray, np.ndarray, list[float], list[float]]:
    """Stride time (n,) [s], stop weight (n,) and start/stop times of a profile on grid ``t``."""
    stop_w = np.zeros_like(t)
    starts, stops = [float(t[0])], []
    if profile == "steady":
        period = np.full_like(t, rng.uniform(0.95, 1.25))
    elif profile in ("accelerating", "decelerating"):
        change = rng.uniform(0.2, 0.3)
        t0 = rng.uniform(2.0, 4.0)
        first = rng.uniform(1.10, 1.25) if profile == "accelerating" else rng.uniform(0.95, 1.05)
        sign = -1.0 if profile == "accelerating" else 1.0
        period = first + sign * change * _smoothstep((t - t0) / 6.0)
    elif profile == "stop_and_go":
        first, second = rng.uniform(1.0, 1.2), rng.uniform(1.0, 1.2)
        t_stop = rng.uniform(3.0, 5.0)
        stand = rng.uniform(1.5, 3.0)
        t_rest, t_go = t_stop + first, t_stop + first + stand
        stop_w = _smoothstep((t - t_stop) / first) - _smoothstep((t - t_go) / second)
        period = np.where(t < t_rest + 0.5 * stand, first, second)
        starts.append(t_go)
        stops.append(t_rest)
    else:
        raise ParameterError(f"profile={profile!r}; expected one of {list(PROFILES)}")
    return period, stop_w, starts, stops


def make_walk(
    profile: str,
    seed: int,
    duration: float,
    *,
    reference_period: float = CYCLE_DURATION,
    device: DeviceParameters | None = None,
    velocity_margin: float = 0.95,
    on_fast: str = "slow",
) -> Walk:
    """Draw a walk.

    Args:
        profile: One of :data:`PROFILES`.
        seed: Seed of the profile's parameters (same seed, same walk).
        duration: Span after t = 0 [s] (the grid also covers ``HISTORY`` s before, walked steadily).
        reference_period: Stride time at 1.2 m/s [s] (speed and range scaling refer to it).
        device: Velocity limit to respect (default: Table 1).
        velocity_margin: Fraction of the velocity limit the walk may reach.
        on_fast: ``"slow"`` (lengthen every stride by the same time until the walk is within the
            bound) or
            ``"raise"``.

    Raises:
        ParameterError: bad profile, seed, duration or option.
        LeaderReferenceError: the walk is too fast and ``on_fast="raise"``.
    """
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ParameterError(f"seed={seed!r} must be an integer >= 0")
    if not (isinstance(duration, int | float) and math.isfinite(duration) and duration > 0):
        raise ParameterError(f"duration={duration!r} must be a finite number > 0 [s]")
    if on_fast not in ("slow", "raise"):
        raise ParameterError(f"on_fast={on_fast!r}; expected 'slow' or 'raise'")
    if not 0.0 < velocity_margin <= 1.0:
        raise ParameterError(f"velocity_margin={velocity_margin!r} must be in (0, 1]")
    device = device or DeviceParameters()
    t = np.arange(-HISTORY, duration + 2.0 + WALK_DT / 2, WALK_DT)
    base_period, stop_w, starts, stops = _profile(profile, np.random.default_rng(seed), t)
    cycle = leader_motion("gait", 1.0, 6)  # phase -> angles, one stride per unit
    mean = cycle(np.arange(512) / 512.0).mean(axis=0)
    bound = velocity_margin * device.velocity_limit
    slowed = 0.0
    for _ in range(8):
        period = base_period + slowed
        rate = (1.0 - stop_w) / period
        phase = np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * WALK_DT)])
        phase -= np.interp(0.0, t, phase)  # phase 0 (heel strike) at t = 0
        scale = 1.0 + np.outer(speed_of(period, reference_period) - REFERENCE_SPEED, RANGE_SLOPE)
        walking = mean + scale * (cycle(phase) - mean)
        w = stop_w[:, None]
        angles = (1.0 - w) * walking + w * np.asarray(STANDING_POSE)
        velocity = np.gradient(angles, WALK_DT, axis=0)
        peak = np.abs(velocity).max(axis=0)
        ratio = float(np.max(peak / bound))
        if ratio <= 1.0:
            break
        if on_fast == "raise":
            j = int(np.argmax(peak / bound))
            raise LeaderReferenceError(
                f"walk {profile!r} seed {seed}: its {JOINTS[j]} reaches {peak[j]:.3f} "
                f"rad/s, above {velocity_margin!r} x the limit {float(device.velocity_limit[j])!r} "
                "rad/s (use on_fast='slow')"
            )
        slowed += float(base_period.min()) * (ratio - 1.0) * 1.01 + 1e-3
    else:
        raise LeaderReferenceError(f"walk {profile!r} seed {seed}: could not slow it to the limit")
    return Walk(
        profile=profile,
        seed=int(seed),
        time=t,
        angles=angles,
        velocity=velocity,
        phase=phase,
        period=period,
        standing=stop_w,
        starts=tuple(starts),
        stops=tuple(stops),
        lengthened_by=slowed,
        name=f"walk:{profile}:{seed}",
    )


def parse_walk(source: str) -> tuple[str, int | None] | None:
    """``"walk"``, ``"walk:<profile>"`` or ``"walk:<profile>:<seed>"`` -> (profile, seed) or None.

    Raises:
        ParameterError: a ``walk`` source with an unknown profile or a bad seed.
    """
    if source != "walk" and not source.startswith("walk:"):
        return None
    parts = source.split(":")
    profile = parts[1] if len(parts) > 1 and parts[1] else "stop_and_go"
    if profile not in PROFILES or len(parts) > 3:
        raise ParameterError(
            f"source={source!r}; expected 'walk[:profile[:seed]]' with profile in {list(PROFILES)}"
        )
    if len(parts) == 3:
        if not parts[2].isdigit():
            raise ParameterError(f"source={source!r}: seed {parts[2]!r} is not an integer >= 0")
        return profile, int(parts[2])
    return profile, None
