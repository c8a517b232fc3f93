"""The follower's reference from the estimated gait phase (``ReferenceConfig(delay="phase")``).

The follower's desired angle at time t is the leader's motion at its estimated phase minus one
half: the leader's 50 Hz samples, reconstructed at 500 Hz (:func:`quasi_interpolate`), read at
``s(t) = t - D(t)``, where the delay ``D`` is what the phase estimator (:mod:`exo_pin.gait.phase`)
knew when the sample before ``t - preview`` arrived. After each sample ``j`` (arriving at
``a_j``) the estimator predicts the phase ``p`` at ``tau_j = a_j + preview + 2 h`` and gives back
the past time ``s_j`` at which it believes the leader was at ``p - 1/2``; ``D_j = tau_j - s_j``,
bounded below by ``preview + 3 h + latency`` (so every sample read has arrived), shrinking by at
most ``max_delay_rate`` per second (the replay runs at ``1 - dD/dt`` of the leader's speed, so
this bounds how much faster than the leader the follower is asked to move), growing by at
most :data:`MAX_DELAY_GROWTH` per second, and with ``|d2D/dt2| <= MAX_DELAY_ACCEL`` (the desired
acceleration then gains at most that times the leader's velocity). ``D(t)`` is the uniform
cubic B-spline with control points ``D_j`` at ``tau_j`` (C2; at time t it reads only ticks that
arrived before ``t - preview``).

The feasibility map is the affine map of the running range of the samples (last 1.5 estimated
strides, frozen while not walking), smoothed the same way, then the soft guard into the range of
motion. While the estimator is not ``walking`` (standing, or starting again and not yet locked)
the desired blends (weight ramped over ``hold_ramp`` s, same B-spline) into the neutral posture
:data:`HOLD_POSE`; the delay is held meanwhile, so the replay stays continuous. When the estimator
locks again while the posture is fully held, the delay jumps to its new value (invisible: the
replay's weight is zero) and the hold is released five samples later (the B-splines of the
delay and of the weight each span four samples).

With a walk (:mod:`exo_pin.gait.walks`) and ``delay="fixed"``, the paper's setting on a walk:
the delay is half the nominal cycle and the map uses the walk's whole range (known in advance).

A recording's gaps (:mod:`exo_pin.gait.recording`): each IMU sample measured inside one is held
(the last delivered sample repeated, noise included), flagged in
:attr:`ReferenceTrajectory.imu_held` and given to the estimator as held (it coasts); the desired
replays what the device received, held samples included, with either delay.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from scipy.special import expit

from exo_pin.conventions import JOINTS
from exo_pin.exceptions import LeaderReferenceError, ParameterError
from exo_pin.gait.leader import leader_motion, read_leader_csv
from exo_pin.gait.phase import make_estimator
from exo_pin.gait.recording import (
    RECORDING_LEAD,
    held_mask,
    is_recording,
    read_recording,
    recording_walk,
)
from exo_pin.gait.smoothing import bspline_segment, quasi_interpolate, soft_saturate
from exo_pin.gait.trajectory import (
    LOOKAHEAD_SAMPLES,
    ReferenceConfig,
    ReferenceTrajectory,
    check_inside_rom,
    desired_from_samples,
)
from exo_pin.gait.walks import make_walk, parse_walk
from exo_pin.model.parameters import DeviceParameters

#: Neutral standing posture held while the leader stands (hip, knee) [rad].
HOLD_POSE = (0.0, math.radians(8.0))
#: Fastest growth of the delay [s/s] (slows the replay down by at most this fraction).
MAX_DELAY_GROWTH = 0.25
#: Largest second derivative of the delay [s/s^2].
MAX_DELAY_ACCEL = 1.0
#: Width of the smooth max / min of the running range and the band [rad].
RANGE_KNEE = math.radians(0.5)
#: Time the estimator sees before t = 0 [s].
WARM_UP = 2.9


def _bspline(
    points: np.ndarray, first_time: float, h: float, t: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Uniform cubic B-spline with control points ``points[m]`` at ``first_time + m h``."""
    u = (t - first_time) / h
    seg = np.floor(u).astype(np.int64)
    f = (u - seg)[:, None]
    if seg.min() - 1 < 0 or seg.max() + 2 >= len(points):
        raise LeaderReferenceError("internal: evaluation times outside the delay's knots")
    p0, p1, p2, p3 = (points[seg - 1 + m] for m in range(4))
    return bspline_segment(p0, p1, p2, p3, f, h)


def _track(
    d: float, rate: float, target: float, max_shrink: float, h: float
) -> tuple[float, float]:
    """One step of a rate- and acceleration-limited tracker of ``target`` (no overshoot).

    The rate [s/s] lies in ``[-max_shrink, MAX_DELAY_GROWTH]``, changes by at most
    ``MAX_DELAY_ACCEL h`` per step, and is at most ``sqrt(2 MAX_DELAY_ACCEL |error|)`` (so it can
    stop at the target).
    """
    error = target - d
    brake = math.sqrt(2.0 * MAX_DELAY_ACCEL * abs(error))
    wanted = float(np.clip(math.copysign(brake, error), -max_shrink, MAX_DELAY_GROWTH))
    rate = float(np.clip(wanted, rate - MAX_DELAY_ACCEL * h, rate + MAX_DELAY_ACCEL * h))
    if abs(error) <= abs(rate) * h and abs(rate) <= MAX_DELAY_ACCEL * h:
        return target, 0.0
    return d + rate * h, rate


def _toward(previous: np.ndarray, target: np.ndarray, step: float) -> np.ndarray:
    return previous + np.clip(target - previous, -step, step)


def estimate_schedule(
    config: ReferenceConfig,
    imu_time: np.ndarray,
    imu_q: np.ndarray,
    preview: float,
    initial_range: tuple[np.ndarray, np.ndarray],
    held: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """Run the estimator over the samples in arrival order; per tick: delay, hold weight, range.

    ``held`` (M,) flags samples the IMU driver repeated over a gap (the estimator coasts there).

    Returns:
        Arrays per sample ``j``: ``tau`` (knot time) [s], ``delay`` [s], ``hold`` [-], ``lo`` and
        ``hi`` (n, 2) [rad], and the estimate ``phase`` [strides], ``period`` [s], ``walking``.
    """
    h = 1.0 / config.imu_rate
    latency = math.ceil(config.imu_latency * config.control_rate - 1e-9) / config.control_rate
    est = make_estimator(
        config.estimator, initial_period=config.cycle_duration, sample_rate=config.imu_rate
    )
    d_min = preview + 3 * h + latency
    d = max(round(config.cycle_duration / 2 * config.control_rate) / config.control_rate, d_min)
    hold, locked, release, rate = 1.0, False, 0, 0.0
    lo, hi = initial_range[0].copy(), initial_range[1].copy()
    m = len(imu_time)
    held = np.zeros(m, dtype=bool) if held is None else np.asarray(held, dtype=bool)
    out = {k: np.empty(m) for k in ("tau", "delay", "hold", "phase", "period")}
    out["lo"], out["hi"] = np.empty((m, 2)), np.empty((m, 2))
    out["walking"] = np.zeros(m, dtype=bool)
    range_step = config.max_range_rate * h
    for j in range(m):
        e = est.update(imu_time[j], imu_q[j, 0], imu_q[j, 1], held=bool(held[j]))
        tau = imu_time[j] + latency + preview + 2 * h
        walking = e.state == "walking" and math.isfinite(e.phase)
        target = d  # not walking: the delay comes to rest where it is
        if walking:
            s = est.time_at_phase(est.predict(tau) - 0.5)
            target = max(tau - s, d_min)
            if hold >= 1.0 and not locked:  # fully held: the delay may jump; hold 5 more ticks
                d, rate, locked, release = target, 0.0, True, j + 5
        d, rate = _track(d, rate, target, config.max_delay_rate, h)
        d = max(d, d_min)
        if walking:
            window = imu_time > imu_time[j] - 1.5 * e.period
            window[j + 1 :] = False
            recent = imu_q[window]
            lo = _toward(lo, recent.min(axis=0), range_step)
            hi = _toward(hi, recent.max(axis=0), range_step)
        else:
            locked = False
        release_now = walking and j >= release
        hold = float(np.clip(hold + (-h if release_now else h) / config.hold_ramp, 0.0, 1.0))
        out["tau"][j], out["delay"][j], out["hold"][j] = tau, d, hold
        out["lo"][j], out["hi"][j] = lo, hi
        out["phase"][j], out["period"][j], out["walking"][j] = e.phase, e.period, walking
    return out


def _smooth_max(
    x: tuple[np.ndarray, np.ndarray, np.ndarray], bound: np.ndarray, width: float
) -> list[np.ndarray]:
    """``bound + width softplus((x - bound) / width)`` and its first two time derivatives."""
    z = (x[0] - bound) / width
    sig = expit(z)
    return [
        bound + width * np.logaddexp(0.0, z),
        sig * x[1],
        sig * (1.0 - sig) / width * x[1] ** 2 + sig * x[2],
    ]


def _affine_timevarying(
    q: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
    lo: tuple[np.ndarray, np.ndarray, np.ndarray],
    hi: tuple[np.ndarray, np.ndarray, np.ndarray],
    lower: np.ndarray,
    upper: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``y = A(t) + G(t) q`` mapping the running range [lo, hi] onto its part inside the band.

    The part inside the band is ``[max(lo, lower), min(hi, upper)]`` with a smooth max and min
    (softplus of width :data:`RANGE_KNEE`), so the map stays C2 when the range crosses the band.
    ``lo`` and ``hi`` carry their first two time derivatives; those of ``A`` and ``G`` follow
    analytically (no finite differences, which would read the next grid point).
    """
    low = _smooth_max(lo, lower, RANGE_KNEE)
    high = [-x for x in _smooth_max(tuple(-x for x in hi), -upper, RANGE_KNEE)]  # type: ignore[arg-type]
    num = [hk - lk for hk, lk in zip(high, low, strict=True)]
    den = [hk - lk for hk, lk in zip(hi, lo, strict=True)]
    den[0] = np.maximum(den[0], 1e-3)
    g0 = num[0] / den[0]
    g1 = (num[1] - g0 * den[1]) / den[0]
    g2 = (num[2] - g0 * den[2] - 2.0 * g1 * den[1]) / den[0]
    o0 = low[0] - lo[0] * g0
    o1 = low[1] - lo[1] * g0 - lo[0] * g1
    o2 = low[2] - lo[2] * g0 - 2.0 * lo[1] * g1 - lo[0] * g2
    return o0 + g0 * q, o1 + g1 * q + g0 * v, o2 + g2 * q + 2.0 * g1 * v + g0 * a


def desired_from_phase(
    config: ReferenceConfig,
    imu_time: np.ndarray,
    imu_q: np.ndarray,
    first_index: int,
    n_steps: int,
    preview: float,
    *,
    device: DeviceParameters,
    initial_range: tuple[np.ndarray, np.ndarray],
    held: np.ndarray | None = None,
    replay_q: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
    """The phase-mode desired (q, v, a) on the control grid from the IMU samples.

    Args:
        config: Rates, latency, estimator, rate limits, feasibility margin.
        imu_time: Measurement times (M,) [s] of the samples, ``first_index + m`` over the rate.
        imu_q: Samples (M, 2) [rad].
        first_index: Index of ``imu_q[0]``.
        n_steps: Points of the control grid ``k / control_rate``.
        preview: The longest preview the controller reads [s] (the schedule is that far ahead).
        device: Range of motion.
        initial_range: The initial guess of the leader's (min, max) [rad] (the template's).
        held: (M,) True for samples the driver repeated over a gap (see :func:`estimate_schedule`).
        replay_q: The samples the replay reads (default ``imu_q``; a held run bridged).

    Returns:
        Desired angle, velocity, acceleration (each (n_steps, 2)), the replay times ``s(t)``
        (n_steps,) [s] and the estimator log (see :attr:`ReferenceTrajectory.phase_log`).
    """
    dt, h = 1.0 / config.control_rate, 1.0 / config.imu_rate
    t_grid = np.arange(n_steps) * dt
    sched = estimate_schedule(config, imu_time, imu_q, preview, initial_range, held)
    tau0 = float(sched["tau"][0])
    delay, d1, d2 = (x[:, 0] for x in _bspline(sched["delay"][:, None], tau0, h, t_grid))
    s = t_grid - delay
    y, y1, y2 = quasi_interpolate(imu_q if replay_q is None else replay_q, first_index, h, s)
    speed = (1.0 - d1)[:, None]
    q, v, a = y, y1 * speed, y2 * speed**2 - y1 * d2[:, None]
    lo = _bspline(sched["lo"], tau0, h, t_grid)
    hi = _bspline(sched["hi"], tau0, h, t_grid)
    lower, upper = device.lower + config.rom_margin, device.upper - config.rom_margin
    q, v, a = _affine_timevarying(q, v, a, lo, hi, lower, upper)
    if config.rom_margin > 0.0:
        q, v, a = soft_saturate(q, v, a, device.lower, device.upper, config.rom_margin / 4.0)
    w, w1, w2 = (x[:, 0][:, None] for x in _bspline(sched["hold"][:, None], tau0, h, t_grid))
    gap = np.asarray(HOLD_POSE) - q
    q, v, a = q + w * gap, v + w1 * gap - w * v, a + w2 * gap - 2.0 * w1 * v - w * a
    info = {k: sched[k] for k in ("tau", "delay", "hold", "phase", "period", "walking")}
    info["imu_time"] = np.asarray(imu_time)
    info["held"] = np.zeros(len(imu_time), dtype=bool) if held is None else np.asarray(held)
    return q, v, a, s, info


def _long_csv(config: ReferenceConfig, episode: float) -> bool:
    """Whether the source is a leader CSV that covers the episode (plus the estimator's lead).

    Such a CSV is a recording of real walking (stride times that change, pauses) and is replayed
    as one, like an OpenSim or C3D file; a shorter CSV (a single cycle, as the bundled one) is
    repeated as a periodic cycle, as in the paper's fixed-delay pipeline.
    """
    if Path(config.source).suffix.lower() != ".csv" or not Path(config.source).is_file():
        return False
    time, _ = read_leader_csv(config.source)
    return float(time[-1] - time[0]) >= episode + RECORDING_LEAD + 1.0


def build_phase_reference(
    config: ReferenceConfig,
    duration: float,
    preview: float,
    rng: np.random.Generator | None,
    device: DeviceParameters,
    walk_seed: int | None = None,
) -> ReferenceTrajectory:
    """The desired trajectory for ``delay="phase"`` (any source) or a walk source (either delay).

    Args: as :func:`exo_pin.gait.reference.build_reference`; ``walk_seed`` overrides the walk's
    seed (drawn per episode by the env when the source names none).
    """
    if config.delay == "phase" and config.feasibility != "affine":
        raise ParameterError(
            f"feasibility={config.feasibility!r} with delay='phase': the phase mode maps the "
            "running range affinely (feasibility='affine')"
        )
    dt, h = 1.0 / config.control_rate, 1.0 / config.imu_rate
    ratio = config.steps_per_sample
    preview_steps = math.ceil(preview / dt - 1e-9)
    preview = preview_steps * dt
    latency_steps = math.ceil(config.imu_latency / dt - 1e-9)
    n = math.ceil((duration + preview) / dt - 1e-9) + 1
    walk_spec = parse_walk(config.source)
    walk = None
    if walk_spec is not None:
        profile, seed = walk_spec
        seed = walk_seed if walk_seed is not None else (seed if seed is not None else 0)
        walk = make_walk(profile, seed, n * dt + 1.0, reference_period=config.cycle_duration,
                         device=device)  # fmt: skip
        leader_fn = walk.angles_at
        name, t_first = walk.name, float(walk.time[0])
    elif is_recording(config.source) or _long_csv(config, n * dt):
        if is_recording(config.source):
            time, angles = read_recording(
                config.source, config.columns, config.knee_sign, config.side
            )
        else:  # a leader CSV long enough to be replayed as a recording, not one periodic cycle
            time, angles = read_leader_csv(config.source)
        walk = recording_walk(time, angles, config.source, config.cycle_duration)
        needed = n * dt + (LOOKAHEAD_SAMPLES + 2) * h
        if walk.time[-1] < needed:
            raise LeaderReferenceError(
                f"{config.source}: the recording covers {walk.time[-1]:.4g} s after its first "
                f"{RECORDING_LEAD} s; the episode needs {needed:.4g} s (shorten the episode)"
            )
        leader_fn = walk.angles_at
        name, t_first = walk.name, float(walk.time[0])
    else:
        motion = leader_motion(config.source, config.cycle_duration, config.harmonics)
        leader_fn, name, t_first = motion, motion.name, -WARM_UP - 1.0
    j0 = math.ceil((t_first + 1e-9) / h)
    j1 = (n - 1) // ratio + LOOKAHEAD_SAMPLES + 1
    j = np.arange(j0, j1 + 1)
    imu_time = j * h
    imu_q = np.array(leader_fn(imu_time), dtype=float)
    if config.imu_noise_std > 0.0:
        if rng is None:
            raise LeaderReferenceError("imu_noise_std > 0 needs a seeded rng, got rng=None")
        imu_q = imu_q + rng.normal(0.0, config.imu_noise_std, imu_q.shape)
    held = held_mask(walk.gaps, imu_time) if walk is not None else np.zeros(len(j), dtype=bool)
    held[0] = False  # the first sample is measured (a recording starts on a row)
    replay = imu_q.copy()
    for k in np.flatnonzero(held):  # the driver repeats the last delivered sample
        imu_q[k] = imu_q[k - 1]
    runs = _held_runs(held)
    for first, last in runs:  # what the replay reads: the run bridged (checked causal below)
        w = (imu_time[first : last + 1] - imu_time[first - 1]) / (
            imu_time[last + 1] - imu_time[first - 1]
        )
        replay[first : last + 1] = (1 - w)[:, None] * imu_q[first - 1] + w[:, None] * replay[
            last + 1
        ]
    template = leader_motion("gait", config.cycle_duration, 6)(
        np.linspace(0, config.cycle_duration, 512)
    )
    t_grid = np.arange(n) * dt
    info: dict[str, Any] = {}
    if config.delay == "fixed":  # a walk with the paper's fixed half-cycle delay
        delay_steps = round(config.cycle_duration / 2.0 / dt)
        dense = walk.angles if walk is not None else leader_fn(t_grid)  # known in advance
        rng_ = (dense.min(axis=0), dense.max(axis=0))
        q, v, a = desired_from_samples(config, replay, j0, n, delay_steps, device=device,
                                       leader_range=rng_)  # fmt: skip
        s = t_grid - delay_steps * dt
        delay0 = delay_steps * dt
    else:
        initial = (template.min(axis=0), template.max(axis=0))
        q, v, a, s, info = desired_from_phase(
            config, imu_time, imu_q, j0, n, preview, device=device, initial_range=initial,
            held=held, replay_q=replay,
        )  # fmt: skip
        delay0 = float(t_grid[0] - s[0])
    arrival = j * ratio + latency_steps
    _check_bridges(config, runs, j0, s, preview_steps, arrival, imu_time)
    _check(config, q, v, t_grid, device)
    targets = np.searchsorted(s, imu_time)
    return ReferenceTrajectory(
        control_dt=dt, time=t_grid, q=q, v=v, a=a, imu_time=imu_time, imu_q=imu_q,
        imu_steps=j * ratio + latency_steps, cycle_duration=config.cycle_duration,
        delay=delay0, delay_steps=round(delay0 / dt), imu_target_steps=targets,
        lookahead=LOOKAHEAD_SAMPLES * h, max_preview_steps=preview_steps,
        preview_steps=preview_steps, lower=device.lower + config.rom_margin,
        upper=device.upper - config.rom_margin, leader_min=imu_q.min(axis=0),
        leader_max=imu_q.max(axis=0), source=name, walk=walk, phase_log=info or None,
        imu_held=held,
    )  # fmt: skip


def _held_runs(held: np.ndarray) -> list[tuple[int, int]]:
    """``(first, last)`` indices of each run of held samples (a measured sample on each side)."""
    edges = np.diff(np.concatenate([[0], held.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    if len(ends) and ends[-1] >= len(held) - 1:
        raise LeaderReferenceError("internal: the last IMU sample is held")
    return [(int(a), int(b)) for a, b in zip(starts, ends, strict=True)]


def _check_bridges(
    config: ReferenceConfig,
    runs: list[tuple[int, int]],
    first_index: int,
    s: np.ndarray,
    preview_steps: int,
    arrival: np.ndarray,
    imu_time: np.ndarray,
) -> None:
    """Refuse a held run the replay would read before the sample after it has arrived.

    The desired at ``t + preview`` (known at control step ``t``) reads the samples up to
    ``floor(s / h) + 3``; a run is bridged (linearly, from the last measured sample to the
    next) only if that next sample arrived before the first step reading the run.
    """
    h = 1.0 / config.imu_rate
    reads = np.floor(s / h + 1e-9).astype(np.int64) + LOOKAHEAD_SAMPLES - first_index
    known = np.maximum.accumulate(reads)  # highest sample index the desired up to each step reads
    for first, last in runs:
        k_desired = int(np.searchsorted(known, first))  # first desired entry reading the run
        step = k_desired - preview_steps  # the control step at which it is known
        if step < int(arrival[last + 1]):
            span = imu_time[last + 1] - imu_time[first - 1]
            raise LeaderReferenceError(
                f"{config.source}: a gap of {span:.4g} s (IMU samples at t={imu_time[first]:.4g}"
                f" to {imu_time[last]:.4g} s held) is read by the follower's replay at step "
                f"{step}, before the next sample arrives (step {int(arrival[last + 1])}): longer "
                f"than the delay can bridge (delay={config.delay!r}); cut the recording there"
            )


def _check(
    config: ReferenceConfig, q: np.ndarray, v: np.ndarray, t: np.ndarray, device: DeviceParameters
) -> None:
    check_inside_rom(q, t, device, f"delay={config.delay!r}")
    fast = np.abs(v) > device.velocity_limit
    if config.check_velocity and np.any(fast):
        k, joint = (int(x[0]) for x in np.nonzero(fast))
        raise LeaderReferenceError(
            f"the desired {JOINTS[joint]} velocity {v[k, joint]:.3f} rad/s at "
            f"t={t[k]:.4g} s exceeds the device limit {float(device.velocity_limit[joint])!r} "
            f"rad/s (source {config.source!r}, delay={config.delay!r})"
        )
