"""The leader reference: what the follower (exoskeleton) leg is asked to track.

Pipeline (documented in ``docs/reference.md``):

1. The leader's true motion ``L(t)`` (:mod:`exo_pin.gait.leader`) is a smooth periodic function of
   time: the bundled gait cycle or a user's CSV (periodic cubic spline, low-passed to 6 harmonics by
   default), or the paper's eq. (8), with period the cycle duration ``T``. The leader has been
   walking before the episode starts, so ``L`` exists for t < 0.
2. The leader's IMU samples ``L`` at 50 Hz (optional Gaussian noise); sample ``j``, measured at
   ``t_j = j / imu_rate``, arrives at ``t_j + imu_latency``.
3. The samples are reconstructed at 500 Hz by a cubic B-spline quasi-interpolant
   (:mod:`exo_pin.gait.smoothing`; C2, exact on cubic polynomials, local: a value at time s uses
   samples up to ``s + 3 / imu_rate``).
4. The follower's desired motion is the reconstruction delayed by half a cycle (``T/2``, rounded to
   the control grid), so a preview of up to ``T/2 - latency - 3 / imu_rate`` is causal.
5. An affine rescale of each joint's cycle range (or a smooth soft saturation) maps it into the
   device's range of motion minus a margin; velocity and acceleration follow by the chain rule.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from exo_pin.conventions import (
    JOINTS,
    MAX_EPISODE_DURATION,
)
from exo_pin.exceptions import LeaderReferenceError, ParameterError
from exo_pin.gait.leader import LeaderMotion, leader_motion
from exo_pin.gait.recording import is_recording
from exo_pin.gait.walks import parse_walk
from exo_pin.model.parameters import DeviceParameters

if TYPE_CHECKING:
    pass

from exo_pin.gait.phase_reference import build_phase_reference
from exo_pin.gait.trajectory import (
    LOOKAHEAD_SAMPLES,
    ReferenceConfig,
    ReferenceTrajectory,
    _feasible,
    _finite,
    check_inside_rom,
    desired_from_samples,
)

#: Most check times evaluated at once (bounds the memory of a long recording's checks).
DENSE_CHUNK = 1 << 18


def _dense_times(leader: LeaderMotion) -> list[np.ndarray]:
    """The leader's check times over one period, in chunks of at most :data:`DENSE_CHUNK`."""
    t = np.linspace(0.0, leader.period, leader.n_dense, endpoint=False)
    return [t[k : k + DENSE_CHUNK] for k in range(0, len(t), DENSE_CHUNK)]


def _leader_range(leader: LeaderMotion) -> tuple[np.ndarray, np.ndarray]:
    """The leader's (min, max) angle over its period [rad], on the dense check times."""
    lows, highs = [], []
    for t in _dense_times(leader):
        q = leader(t)
        lows.append(q.min(axis=0))
        highs.append(q.max(axis=0))
    return np.min(lows, axis=0), np.max(highs, axis=0)


def _check_velocity(
    config: ReferenceConfig,
    leader: LeaderMotion,
    leader_range: tuple[np.ndarray, np.ndarray],
    device: DeviceParameters,
) -> None:
    for t in _dense_times(leader):
        _, v, _ = _feasible(config, leader(t), leader(t, 1), leader(t, 2), device, leader_range)
        fast = np.abs(v) > device.velocity_limit
        if np.any(fast):
            k, joint = (int(x[0]) for x in np.nonzero(fast))
            raise LeaderReferenceError(
                f"the desired {JOINTS[joint]} velocity {v[k, joint]:.3f} rad/s (at "
                f"t={t[k]:.4g} s of the leader's period) exceeds the device limit "
                f"{float(device.velocity_limit[joint])!r} rad/s: cycle_duration="
                f"{leader.cycle_duration!r} s is too fast (lengthen it, or set "
                "check_velocity=False)"
            )


def build_reference(
    config: ReferenceConfig,
    duration: float,
    preview: float,
    rng: np.random.Generator | None,
    device: DeviceParameters | None = None,
    walk_seed: int | None = None,
) -> ReferenceTrajectory:
    """Build the follower's desired trajectory for one episode.

    Args:
        config: Source, rates, IMU noise and latency, feasibility map.
        duration: Episode length [s], at most ``MAX_EPISODE_DURATION`` (600 s).
        preview: Longest preview of the desired future the controller will read [s]; must be
            causal: at most ``T/2 - imu_latency - 3 / imu_rate`` (on the control grid).
        rng: Generator for the IMU noise; may be ``None`` only when ``imu_noise_std == 0``.
        device: Range of motion to stay inside (default: Table 1).
        walk_seed: Seed of a ``"walk:<profile>"`` source that names none (default 0).

    Returns:
        The trajectory on the control grid ``0, dt, ..`` covering ``duration + preview``.

    Raises:
        ParameterError: bad duration, preview or missing rng.
        LeaderReferenceError: bad source, or a preview that would need future IMU samples.
    """
    duration = _finite("duration", duration, positive=True)
    if duration > MAX_EPISODE_DURATION:
        raise ParameterError(
            f"duration={duration!r} s is longer than MAX_EPISODE_DURATION="
            f"{MAX_EPISODE_DURATION:g} s; split a longer run into episodes"
        )
    preview = _finite("preview", preview, nonneg=True)
    if config.imu_noise_std > 0.0 and rng is None:
        raise ParameterError(
            f"imu_noise_std={config.imu_noise_std!r} rad > 0 needs a seeded rng, got rng=None"
        )
    device = device or DeviceParameters()
    if (
        config.delay == "phase"
        or parse_walk(config.source) is not None
        or is_recording(config.source)
    ):
        return build_phase_reference(config, duration, preview, rng, device, walk_seed)
    leader = leader_motion(config.source, config.cycle_duration, config.harmonics)
    T = leader.cycle_duration
    dt = 1.0 / config.control_rate
    h = 1.0 / config.imu_rate
    ratio = config.steps_per_sample
    delay_steps = round(T / 2.0 / dt)
    latency_steps = math.ceil(config.imu_latency / dt - 1e-9)
    max_preview_steps = delay_steps - LOOKAHEAD_SAMPLES * ratio - latency_steps
    preview_steps = math.ceil(preview / dt - 1e-9)
    if preview_steps > max_preview_steps:
        raise LeaderReferenceError(
            f"preview={preview!r} s ({preview_steps} steps) is not causal: with the half-cycle "
            f"delay {delay_steps * dt:.4g} s, imu_latency={config.imu_latency!r} s and the "
            f"interpolator's look-ahead {LOOKAHEAD_SAMPLES * h:.4g} s, at most "
            f"{max(max_preview_steps, 0) * dt:.4g} s ({max(max_preview_steps, 0)} steps) is known"
        )
    n = math.ceil((duration + preview) / dt - 1e-9) + 1
    steps = np.arange(n)
    # The IMU samples the reconstruction of leader times (k - delay_steps) dt reads.
    j0 = (-delay_steps) // ratio - 2
    j1 = (n - 1 - delay_steps) // ratio + LOOKAHEAD_SAMPLES
    j = np.arange(j0, j1 + 1)
    imu_time = j * h
    imu_q = leader(imu_time)
    if config.imu_noise_std > 0.0:
        if rng is None:  # checked above; repeated so the type checker sees it
            raise ParameterError("imu_noise_std > 0 needs a seeded rng, got rng=None")
        imu_q = imu_q + rng.normal(0.0, config.imu_noise_std, imu_q.shape)
    leader_range = _leader_range(leader)
    if config.check_velocity:  # on the noise-free leader: a property of source and cadence
        _check_velocity(config, leader, leader_range, device)
    q, v, a = desired_from_samples(
        config, imu_q, j0, n, delay_steps, device=device, leader_range=leader_range
    )
    context = f"feasibility={config.feasibility!r}, imu_noise_std={config.imu_noise_std!r}"
    check_inside_rom(q, np.arange(len(q)) * dt, device, context)
    return ReferenceTrajectory(
        control_dt=dt,
        time=steps * dt,
        q=q,
        v=v,
        a=a,
        imu_time=imu_time,
        imu_q=imu_q,
        imu_steps=j * ratio + latency_steps,
        cycle_duration=T,
        delay=delay_steps * dt,
        delay_steps=delay_steps,
        imu_target_steps=j * ratio + delay_steps,
        lookahead=LOOKAHEAD_SAMPLES * h,
        max_preview_steps=max_preview_steps,
        preview_steps=preview_steps,
        lower=device.lower + config.rom_margin,
        upper=device.upper - config.rom_margin,
        leader_min=leader_range[0],
        leader_max=leader_range[1],
        source=leader.name,
    )
