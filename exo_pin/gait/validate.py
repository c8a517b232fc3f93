"""Plausibility checks of a recorded leader motion: units, glitches, size.

A leader recording (a CSV today; other formats may reuse these checks) holds a time column [s]
and joint angles [rad]. The checks refuse what no human hip or knee and no IMU produce, naming
the line and the likely cause, instead of letting a wrong unit or a glitch reach the reference:

* time in milliseconds (or sample numbers): a median sample interval above
  :data:`MAX_SAMPLE_INTERVAL`;
* a gap in the time column longer than :data:`MAX_SAMPLE_INTERVAL`;
* a recording longer than :data:`MAX_RECORDING_SPAN` or with more than :data:`MAX_RECORDING_ROWS`
  rows (the leader pipeline is linear in the length, but unbounded input is refused);
* angles in degrees: a column whose bulk lies beyond :data:`MAX_JOINT_ANGLE` or spans more than
  :data:`MAX_JOINT_SPAN`;
* one sample beyond :data:`MAX_JOINT_ANGLE` (an outlier), or a jump between two samples faster
  than :data:`MAX_JOINT_VELOCITY` (over at least :data:`MIN_JUMP_INTERVAL`; a spike): refused
  with the line number, never filtered.

Also :func:`parse_number`, a strict decimal parser (Python's ``float`` accepts ``'1_0'`` as 10 and
non-ASCII digits).
"""

from __future__ import annotations

import math

import numpy as np

from exo_pin.exceptions import LeaderReferenceError

#: Largest |angle| of a human hip or knee [rad] (160 deg, the knee in deepest passive flexion).
MAX_JOINT_ANGLE = 2.8
#: Largest range of one joint over a recording [rad] (172 deg; hip and knee cover < 150 deg).
MAX_JOINT_SPAN = 3.0
#: Fastest hip or knee motion between two samples [rad/s] (1720 deg/s: above the knee's
#: ~1400 deg/s in sprinting, and 3.8x the device's fastest joint, 7.86 rad/s).
MAX_JOINT_VELOCITY = 30.0
#: Longest interval between two samples [s] (an IMU samples at 50 Hz or faster).
MAX_SAMPLE_INTERVAL = 0.5
#: Longest recording [s] (2 hours).
MAX_RECORDING_SPAN = 7200.0
#: Most rows in a recording (2 hours at 500 Hz).
MAX_RECORDING_ROWS = 3_600_000
#: Shortest interval over which :data:`MAX_JOINT_VELOCITY` is applied [s]: a jump counts as a
#: spike if it exceeds ``MAX_JOINT_VELOCITY * max(interval, MIN_JUMP_INTERVAL)`` (0.3 rad), so
#: the rounding of densely sampled values (1e-4 rad at 1 MHz) is not mistaken for one.
MIN_JUMP_INTERVAL = 0.01

_NUMBER_CHARS = frozenset("0123456789+-.eE")


def parse_number(text: str) -> float | None:
    """A plain decimal number (``-1.5``, ``2e-3``, ``nan``, ``inf``), or ``None`` if it is not one.

    Python's ``float`` also accepts digit-group underscores (``'1_0'`` is 10.0) and non-ASCII
    digits; those are refused here. NaN and infinities are returned (the caller names them).
    """
    try:
        value = float(text)
    except ValueError:
        return None
    if _NUMBER_CHARS.issuperset(text) or not math.isfinite(value):
        return value
    return None


def check_time(source: str, time: np.ndarray, lines: np.ndarray) -> None:
    """Refuse a time column [s] that is not increasing, is not in seconds, has gaps, or is too long.

    Args:
        source: The file's name, for the messages.
        time: Sample times [s], shape (n,), n >= 2.
        lines: The line number of each sample in the file, shape (n,).

    Raises:
        LeaderReferenceError: naming the line(s) and the likely cause.
    """
    step = np.diff(time)
    bad = np.flatnonzero(~(step > 0.0))
    if bad.size:
        i = int(bad[0])
        raise LeaderReferenceError(
            f"{source}: time_s is not strictly increasing: line {lines[i + 1]} has time_s="
            f"{float(time[i + 1])!r} after {float(time[i])!r} on line {lines[i]}"
        )
    median = float(np.median(step))
    if median > MAX_SAMPLE_INTERVAL:
        raise LeaderReferenceError(
            f"{source}: time_s has a median sample interval of {median:.4g} s ({1.0 / median:.3g}"
            f" Hz), but a leader IMU samples every {MAX_SAMPLE_INTERVAL} s or faster: is time_s "
            "in milliseconds (or sample numbers)? time_s must be in seconds"
        )
    gaps = np.flatnonzero(step > MAX_SAMPLE_INTERVAL)
    if gaps.size:
        i = int(gaps[0])
        raise LeaderReferenceError(
            f"{source}: time_s jumps by {float(step[i]):.4g} s from {float(time[i])!r} (line "
            f"{lines[i]}) to {float(time[i + 1])!r} (line {lines[i + 1]}): a gap longer than "
            f"{MAX_SAMPLE_INTERVAL} s in the recording, or a wrong time value"
        )
    span = float(time[-1] - time[0])
    if span > MAX_RECORDING_SPAN:
        raise LeaderReferenceError(
            f"{source}: time_s spans {span:.6g} s (lines {lines[0]} to {lines[-1]}), longer than "
            f"the {MAX_RECORDING_SPAN:.0f} s (2 h) a leader recording may last; cut it into "
            "shorter recordings"
        )


def check_angles(
    source: str, names: tuple[str, ...], time: np.ndarray, angles: np.ndarray, lines: np.ndarray
) -> None:
    """Refuse joint angles [rad] that look like degrees, or hold an outlier or a spike.

    Args:
        source: The file's name, for the messages.
        names: Column name of each joint, e.g. ``("hip_rad", "knee_rad")``.
        time: Sample times [s], strictly increasing, shape (n,).
        angles: Joint angles [rad], shape (n, len(names)).
        lines: The line number of each sample in the file, shape (n,).

    Raises:
        LeaderReferenceError: naming the column, the value or line, and the likely cause.
    """
    step = np.diff(time)
    for j, name in enumerate(names):
        x = angles[:, j]
        p5, p50, p95 = np.percentile(x, [5.0, 50.0, 95.0])
        bulk = float(np.median(np.abs(x)))
        if bulk > MAX_JOINT_ANGLE or p95 - p5 > MAX_JOINT_SPAN:
            hint = (
                f"the values look like degrees: {name} must be in radians (multiply degrees by "
                "pi/180)"
                if p95 - p5 > MAX_JOINT_SPAN
                else f"{name} must be the joint angle in radians (is it in degrees, or offset?)"
            )
            raise LeaderReferenceError(
                f"{source}: {name} ranges over [{float(x.min()):.4g}, {float(x.max()):.4g}] "
                f"(median {float(p50):.4g}, 5-95 % range {float(p95 - p5):.4g}): no hip or knee "
                f"angle in radians goes beyond {MAX_JOINT_ANGLE} rad or spans more than "
                f"{MAX_JOINT_SPAN} rad; {hint}"
            )
        out = np.flatnonzero(np.abs(x) > MAX_JOINT_ANGLE)
        if out.size:
            i = int(out[0])
            raise LeaderReferenceError(
                f"{source}: line {lines[i]}, column {name!r}: {float(x[i])!r} rad is beyond any "
                f"hip or knee angle (|angle| <= {MAX_JOINT_ANGLE} rad) while the rest of the "
                f"column is plausible: an outlier or glitch in the recording ({out.size} such "
                "sample(s)); it is not filtered: fix or remove the row"
            )
        jump = np.abs(np.diff(x))
        speed = jump / step
        fast = np.flatnonzero(jump > MAX_JOINT_VELOCITY * np.maximum(step, MIN_JUMP_INTERVAL))
        if fast.size:
            i = int(fast[0])
            raise LeaderReferenceError(
                f"{source}: line {lines[i + 1]}, column {name!r}: {name} jumps from "
                f"{float(x[i]):.4g} (line {lines[i]}) to {float(x[i + 1]):.4g} rad in "
                f"{float(step[i]):.4g} s ({float(speed[i]):.4g} rad/s; no hip or knee moves "
                f"faster than {MAX_JOINT_VELOCITY} rad/s): a spike or glitch in the recording; "
                "it is not filtered: fix or remove the row"
            )
