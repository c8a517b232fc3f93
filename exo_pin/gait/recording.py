"""Lab recordings as what they are: OpenSim motion files and C3D, any length, stride time, pauses.

:func:`read_c3d_angles` reads a C3D file's joint angles stored as model outputs (Plug-in Gait's
``LHipAngles`` / ``LKneeAngles`` points, or ``R...``: choose the side), through ``ezc3d``.

:func:`read_opensim_motion` reads an OpenSim ``.mot`` / ``.sto`` file (inverse-kinematics output):
a header ended by ``endheader`` (``inDegrees=yes|no`` honoured; absent means degrees, OpenSim's
default for ``.mot``), a tab- or space-separated row of column names starting with ``time``,
then numeric rows. The hip and knee columns are chosen by name (default ``hip_flexion_r`` and
``knee_angle_r``). Knee sign: this project's knee angle is positive in flexion (the bundled
cycle's, the URDF's); OpenSim's gait2392 model has ``knee_angle`` negative in flexion (pass
``knee_sign=-1``), Rajagopal 2015's positive (the default ``knee_sign=1``).

:func:`recording_walk` turns a recording into a :class:`~exo_pin.gait.walks.Walk` whose ground
truth is the *offline, non-causal* estimate (said so in :attr:`Walk.truth`): standing where the hip
moves less than 5 deg over a centred window of 0.6 strides, and the phase advancing linearly in
the time spent moving between the hip-flexion peaks found over the whole recording (frozen while
standing). Episode time 0 is the recording's start plus
:data:`RECORDING_LEAD` (the estimator's history). The recording is not repeated: an episode must
end before the recording does.

Gaps (dropped samples) are handled as a real IMU stream would: a *gap* is an interval between
consecutive rows (frames) longer than :data:`GAP_FACTOR` times the recording's median interval
(a C3D frame with a missing (NaN) hip or knee value is a dropped frame: it opens a gap). Gaps up
to :data:`MAX_GAP` are kept in :attr:`Walk.gaps`; the reference pipeline then *holds* every 50 Hz
IMU sample measured inside one (the last delivered sample repeated, as an IMU driver does),
*flags* it (:attr:`~exo_pin.gait.trajectory.ReferenceTrajectory.imu_held`), *counts* it (``exo
evaluate``'s ``leader_samples_held``) and tells the phase estimator, which coasts over it (no
peak, no stop is read from a held run). A longer gap is refused (:func:`recording_gaps`), never
bridged; so is one the follower's replay would read before the sample after it has arrived
(:func:`exo_pin.gait.phase_reference.build_phase_reference`). The offline ground truth inside a
gap: the angles are the spline through it (no data there), and a hip peak found within 0.3
strides of it (the spline may have flattened the true one) is put midway between its neighbours.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline

from exo_pin.exceptions import LeaderReferenceError
from exo_pin.gait.phase import _default_template, template_phases
from exo_pin.gait.walks import WALK_DT, Walk

#: File suffixes read as OpenSim motion files.
OPENSIM_SUFFIXES = (".mot", ".sto")
#: File suffix read as a C3D file (``ezc3d``).
C3D_SUFFIX = ".c3d"
#: Default (hip, knee) columns.
OPENSIM_COLUMNS = ("hip_flexion_r", "knee_angle_r")
#: Recording time before episode time 0 [s].
RECORDING_LEAD = 3.0
#: Fewest rows accepted.
MIN_ROWS = 8
#: An interval between rows longer than this times the median interval is a gap.
GAP_FACTOR = 1.5
#: Longest gap held [s]; a longer one is refused.
MAX_GAP = 1.0


def recording_gaps(
    time: np.ndarray, name: str, max_gap: float = MAX_GAP
) -> tuple[tuple[float, float], ...]:
    """The gaps of a recording: ``(last time before, first time after)`` of each [s].

    Raises:
        LeaderReferenceError: a gap longer than ``max_gap`` (its times and length named).
    """
    step = np.diff(time)
    nominal = float(np.median(step))
    out = []
    for k in np.flatnonzero(step > GAP_FACTOR * nominal):
        a, b = float(time[k]), float(time[k + 1])
        if b - a > max_gap:
            raise LeaderReferenceError(
                f"{name}: no samples from t={a:.6g} s to t={b:.6g} s: a gap of {b - a:.4g} s; "
                f"gaps up to {max_gap:g} s are held as an IMU driver holds dropped samples, "
                "longer ones are refused (cut the recording there)"
            )
        out.append((a, b))
    return tuple(out)


def held_mask(gaps: tuple[tuple[float, float], ...], t: np.ndarray) -> np.ndarray:
    """True for each time of ``t`` strictly inside one of ``gaps`` (no sample measured there)."""
    t = np.asarray(t, dtype=float)
    held = np.zeros(t.shape, dtype=bool)
    for a, b in gaps:
        held |= (t > a + 1e-9) & (t < b - 1e-9)
    return held


def is_recording(source: str) -> bool:
    """True when ``source`` names an OpenSim motion file or a C3D file."""
    return Path(source).suffix.lower() in (*OPENSIM_SUFFIXES, C3D_SUFFIX)


def read_recording(
    path: str | os.PathLike,
    columns: tuple[str, str] = OPENSIM_COLUMNS,
    knee_sign: float = 1.0,
    side: str = "L",
) -> tuple[np.ndarray, np.ndarray]:
    """Read an OpenSim motion file or a C3D file (by suffix); see the two readers."""
    if Path(path).suffix.lower() == C3D_SUFFIX:
        return read_c3d_angles(path, side=side, knee_sign=knee_sign)
    return read_opensim_motion(path, columns, knee_sign)


def read_c3d_angles(
    path: str | os.PathLike, side: str = "L", knee_sign: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """Hip and knee flexion from a C3D file's model outputs (Plug-in Gait ``<side>HipAngles``,
    ``<side>KneeAngles``; the sagittal component X, in degrees, flexion positive), via ``ezc3d``.

    Labels may carry a subject prefix (``Subject:LHipAngles``). Frames are timed from the
    header's first frame at ``POINT:RATE``.

    Raises:
        LeaderReferenceError: unreadable file, missing channel (the labels found are listed), a
            missing (NaN) value at the first or last frame (channel and frame), fewer than 8
            frames, a bad side or sign. Frames missing (NaN) in between are left out: they are
            dropped samples, a gap (:func:`recording_gaps`).
    """
    import ezc3d

    path = Path(path)
    if side not in ("L", "R"):
        raise LeaderReferenceError(f"side={side!r}; expected 'L' or 'R'")
    if knee_sign not in (1, -1, 1.0, -1.0):
        raise LeaderReferenceError(f"knee_sign={knee_sign!r} must be 1 or -1")
    try:
        c3d = ezc3d.c3d(str(path))
    except (RuntimeError, OSError, ValueError) as exc:
        raise LeaderReferenceError(f"{path}: not a readable C3D file ({exc})") from None
    labels = [str(x) for x in c3d["parameters"]["POINT"]["LABELS"]["value"]]
    points = np.asarray(c3d["data"]["points"])
    rate = float(np.asarray(c3d["parameters"]["POINT"]["RATE"]["value"]).ravel()[0])
    first = int(c3d["header"]["points"]["first_frame"])
    picked = []
    for channel in (f"{side}HipAngles", f"{side}KneeAngles"):
        found = [i for i, lab in enumerate(labels) if lab.split(":")[-1].strip() == channel]
        if not found:
            raise LeaderReferenceError(f"{path}: no point {channel!r}; labels found: {labels}")
        picked.append(points[0, found[0], :])
    if points.shape[2] < MIN_ROWS:
        raise LeaderReferenceError(f"{path}: {points.shape[2]} frames; at least {MIN_ROWS}")
    time = (first + np.arange(points.shape[2])) / rate
    angles = np.radians(np.stack(picked, axis=1))
    angles[:, 1] *= knee_sign
    present = np.all(np.isfinite(angles), axis=1)
    for end in (0, -1):  # a recording starts and ends on a measured frame
        if not present[end]:
            channel = f"{side}{('HipAngles', 'KneeAngles')[int(np.isfinite(angles[end, 0]))]}"
            raise LeaderReferenceError(
                f"{path}: channel {channel!r}, frame {first + (end % len(time))}: value missing "
                "(NaN) at the recording's first or last frame"
            )
    return time[present], angles[present]  # missing frames are dropped samples: gaps


def read_opensim_motion(
    path: str | os.PathLike,
    columns: tuple[str, str] = OPENSIM_COLUMNS,
    knee_sign: float = 1.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Read an OpenSim ``.mot`` / ``.sto`` file.

    Args:
        path: The file.
        columns: Names of the (hip, knee) columns.
        knee_sign: ``1`` if the file's knee angle is positive in flexion, ``-1`` if negative.

    Returns:
        ``(time [s] (n,), angles [rad] (n, 2))``, knee positive in flexion.

    Raises:
        LeaderReferenceError: no ``endheader``, a missing column (the columns found are listed),
            a non-numeric or non-finite value (line, column, value), time not strictly
            increasing, fewer than 8 rows, or a bad ``inDegrees`` / ``knee_sign``.
    """
    path = Path(path)
    if knee_sign not in (1, -1, 1.0, -1.0):
        raise LeaderReferenceError(f"knee_sign={knee_sign!r} must be 1 or -1")
    lines = path.read_text().splitlines()
    in_degrees = True
    end = None
    for i, line in enumerate(lines):
        text = line.strip()
        if text.lower() == "endheader":
            end = i
            break
        if text.lower().startswith("indegrees="):
            value = text.split("=", 1)[1].strip().lower()
            if value not in ("yes", "no"):
                raise LeaderReferenceError(
                    f"{path}: line {i + 1}: inDegrees={value!r}; expected 'yes' or 'no'"
                )
            in_degrees = value == "yes"
    if end is None or end + 1 >= len(lines):
        raise LeaderReferenceError(f"{path}: no 'endheader' line followed by column names")
    names = lines[end + 1].split()
    for name in ("time", *columns):
        if name not in names:
            raise LeaderReferenceError(
                f"{path}: missing column {name!r}; found {names} (choose columns=(hip, knee))"
            )
    picks = [names.index(c) for c in ("time", *columns)]
    rows = [(k, line.split()) for k, line in enumerate(lines[end + 2 :], start=end + 3)]
    rows = [(k, r) for k, r in rows if r]
    if len(rows) < MIN_ROWS:
        raise LeaderReferenceError(f"{path}: {len(rows)} rows; at least {MIN_ROWS} are needed")
    data = np.empty((len(rows), 3))
    for i, (k, row) in enumerate(rows):
        for j, col in enumerate(picks):
            text = row[col] if col < len(row) else ""
            try:
                data[i, j] = float(text)
            except ValueError:
                raise LeaderReferenceError(
                    f"{path}: line {k}, column {names[col]!r}: {text!r} is not a number"
                ) from None
            if not math.isfinite(data[i, j]):
                raise LeaderReferenceError(
                    f"{path}: line {k}, column {names[col]!r}: {text!r} is NaN or infinite"
                )
    bad = np.flatnonzero(np.diff(data[:, 0]) <= 0)
    if bad.size:
        k = rows[int(bad[0]) + 1][0]
        raise LeaderReferenceError(
            f"{path}: line {k}: time {data[bad[0] + 1, 0]!r} is not after {data[bad[0], 0]!r}"
        )
    angles = data[:, 1:] * (math.pi / 180.0 if in_degrees else 1.0)
    angles[:, 1] *= knee_sign
    return data[:, 0], angles


def _hip_peaks(time: np.ndarray, hip: np.ndarray, window: float) -> np.ndarray:
    """Hip-flexion peaks over a whole recording (running midline over ``window`` s, centred)."""
    n = max(3, int(round(window / (time[1] - time[0]))))
    pad = np.pad(hip, n // 2, mode="edge")
    view = np.lib.stride_tricks.sliding_window_view(pad, n)[: len(hip)]
    hi, lo = view.max(axis=1), view.min(axis=1)
    mid, span = 0.5 * (hi + lo), hi - lo
    peaks: list[float] = []
    armed = False
    for k in range(1, len(hip) - 1):
        if hip[k] < mid[k]:
            armed = True
        local_max = hip[k - 1] < hip[k] >= hip[k + 1]
        high = span[k] > math.radians(5.0) and hip[k] > mid[k] + 0.25 * span[k]
        if armed and local_max and high and (not peaks or time[k] - peaks[-1] > 0.4):
            peaks.append(float(time[k]))
            armed = False
    return np.array(peaks)


def recording_walk(
    time: np.ndarray,
    angles: np.ndarray,
    name: str,
    initial_period: float,
    max_gap: float = MAX_GAP,
) -> Walk:
    """A recording as a :class:`Walk` with offline (non-causal) ground truth and its gaps.

    Raises:
        LeaderReferenceError: fewer than two hip-flexion peaks (no stride to measure), or a
            gap longer than ``max_gap`` s (:func:`recording_gaps`).
    """
    shift = time[0] + RECORDING_LEAD
    gaps = tuple(
        (float(a - shift), float(b - shift)) for a, b in recording_gaps(time, name, max_gap)
    )
    t = time - shift
    grid = np.arange(t[0], t[-1] + WALK_DT / 2, WALK_DT)
    spline = CubicSpline(t, angles, axis=0)
    q, v = spline(grid), spline(grid, 1)
    peak_phase, _ = template_phases(_default_template())
    window = 1.5 * initial_period
    peaks = _hip_peaks(grid, q[:, 0], window)
    for k in range(1, len(peaks) - 1):  # a peak near a gap is not measured: put it midway
        reach = 0.15 * (peaks[k + 1] - peaks[k - 1])  # 0.3 strides
        if any(a - reach <= peaks[k] <= b + reach for a, b in gaps):
            peaks[k] = 0.5 * (peaks[k - 1] + peaks[k + 1])
    if len(peaks) < 2:
        raise LeaderReferenceError(
            f"{name}: {len(peaks)} hip-flexion peak(s) found; at least two strides are needed"
        )
    n = max(3, int(round(0.6 * initial_period / WALK_DT)))
    pad = np.pad(q[:, 0], n // 2, mode="edge")
    view = np.lib.stride_tricks.sliding_window_view(pad, n)[: len(grid)]
    standing = ((view.max(axis=1) - view.min(axis=1)) < math.radians(5.0)).astype(float)
    # The phase advances with the time spent moving: frozen while standing, linear in between.
    moving = np.concatenate([[0.0], np.cumsum(1.0 - standing[1:]) * WALK_DT])
    at_peaks = np.interp(peaks, grid, moving)
    index = peak_phase + np.arange(len(peaks), dtype=float)
    durations = np.diff(at_peaks)
    phase = np.interp(moving, at_peaks, index)
    before, after = grid < peaks[0], grid > peaks[-1]
    phase[before] = index[0] - (at_peaks[0] - moving[before]) / durations[0]
    phase[after] = index[-1] + (moving[after] - at_peaks[-1]) / durations[-1]
    period = np.interp(grid, peaks[1:], durations)
    edges = np.flatnonzero(np.diff(standing) != 0) + 1
    starts = [float(grid[0])] + [float(grid[k]) for k in edges if standing[k] == 0.0]
    stops = [float(grid[k]) for k in edges if standing[k] == 1.0]
    return Walk(
        profile="recording",
        seed=0,
        time=grid,
        angles=q,
        velocity=v,
        phase=phase,
        period=period,
        standing=standing,
        starts=tuple(starts),
        stops=tuple(stops),
        name=name,
        truth="offline (non-causal) estimate: phase linear in moving time between hip peaks",
        gaps=gaps,
    )
