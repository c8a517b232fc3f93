"""The leader's true motion: the gait cycle, the paper's eq. (8) or a user's CSV.

Each source is a smooth periodic function ``L(t)`` of time (angles [rad], joint order (hip, knee))
with analytic time derivatives; the leader has been walking forever, so ``L`` is defined for t < 0.
The bundled cycle and a CSV are a periodic cubic spline through the samples (the gap between the
last and first sample spread linearly over the cycle), then optionally a truncated Fourier series
(low-pass). A CSV's time 0 is its first row; its values are checked for plausibility
(:mod:`exo_pin.gait.validate`), and a recording of many cycles costs time and memory linear in its
rows (the low-pass is evaluated on a grid). See ``docs/reference.md``.
"""

from __future__ import annotations

import codecs
import csv
import math
import os
from array import array
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.fft import next_fast_len
from scipy.interpolate import CubicSpline, PPoly

from exo_pin.exceptions import LeaderReferenceError
from exo_pin.gait.validate import MAX_RECORDING_ROWS, check_angles, check_time, parse_number

#: The bundled gait cycle (myosuite 3.0.0, Apache-2.0; see data/gait/README.md).
GAIT_CYCLE_CSV = Path(__file__).resolve().parents[1] / "data" / "gait" / "sample_gait_cycle.csv"
#: Columns of the bundled cycle used as (hip, knee): the intact left leg.
GAIT_COLUMNS = ("hip_flexion_l", "knee_angle_l")
#: Columns a user's CSV must have.
CSV_COLUMNS = ("time_s", "hip_rad", "knee_rad")
#: Fewest rows accepted in a user's CSV.
MIN_CSV_ROWS = 8
#: Feasibility maps (see :func:`feasible`).
#: Samples per period used to find eq. (8)'s min and max and each source's range.
DENSE_SAMPLES = 4096
#: Most harmonics a low-pass sums exactly at each time; more use a grid (see :func:`_lowpass`).
SERIES_HARMONICS = 64
#: Grid points per period of the highest harmonic of a gridded low-pass.
GRID_PER_HARMONIC = 32
#: Dense check points per sample interval of a recording of several cycles (range, velocity).
DENSE_PER_SAMPLE = 8


@dataclass(frozen=True)
class LeaderMotion:
    """The leader's true periodic motion ``L(t)`` (before the IMU).

    Attributes:
        period: Period of the motion [s] (one or more gait cycles).
        cycle_duration: One gait cycle [s].
        name: Where it came from.
        dense_samples: Points over the period at which the range and velocity are checked;
            ``None``: :data:`DENSE_SAMPLES` per cycle (see :attr:`n_dense`).
    """

    period: float
    cycle_duration: float
    name: str
    _fn: Callable[[np.ndarray, int], np.ndarray] = field(repr=False)
    dense_samples: int | None = None

    @property
    def n_dense(self) -> int:
        """Points over the period at which the range and velocity are checked."""
        if self.dense_samples is not None:
            return self.dense_samples
        return DENSE_SAMPLES * max(1, round(self.period / self.cycle_duration))

    def __call__(self, t: np.ndarray | float, derivative: int = 0) -> np.ndarray:
        """Leader angles [rad] (or their ``derivative``-th time derivative), shape (..., 2)."""
        return self._fn(np.asarray(t, dtype=np.float64), derivative)


def _periodic_spline(
    knots: np.ndarray, values: np.ndarray, period: float, closing: np.ndarray | None = None
) -> Callable:
    """Periodic cubic spline through ``values`` at ``knots`` in [0, period), closure removed.

    Measured cycles do not close exactly: the value at ``t = period`` (``closing``; if ``None``,
    extrapolated linearly from the last two samples) differs from the first sample. The gap is
    spread linearly over the cycle, so the periodic spline has no kink at the wrap.
    """
    if closing is None:
        step = period - knots[-1]
        closing = values[-1] + (values[-1] - values[-2]) * step / (knots[-1] - knots[-2])
    gap = closing - values[0]
    values = values - np.outer(knots / period, gap)
    spline = CubicSpline(
        np.append(knots, period), np.vstack([values, values[:1]]), bc_type="periodic"
    )

    def fn(t: np.ndarray, derivative: int) -> np.ndarray:
        return spline(np.mod(t, period), derivative)

    return fn


def _lowpass(fn: Callable, period: float, n_harmonics: int, *, min_samples: int = 0) -> Callable:
    """Truncated Fourier series of the periodic ``fn``: harmonics 0 .. n_harmonics of 1/period.

    The coefficients come from an FFT of ``fn`` sampled uniformly (at least ``min_samples`` and
    16 per period of the highest harmonic). Up to :data:`SERIES_HARMONICS` harmonics the series
    is summed exactly at each time; beyond (a recording of many cycles) summing it would cost
    ``O(times x harmonics)``, so it is evaluated by :func:`_gridded_series` instead (linear).
    """
    n_samples = max(DENSE_SAMPLES, 16 * n_harmonics, min_samples)
    spectrum = np.fft.rfft(fn(np.arange(n_samples) * (period / n_samples), 0), axis=0)
    coef = spectrum[: n_harmonics + 1] / n_samples
    coef[1:] *= 2.0
    omega = 2.0 * math.pi / period * np.arange(n_harmonics + 1)
    if n_harmonics > SERIES_HARMONICS:
        return _gridded_series(coef, period)

    def series(t: np.ndarray, derivative: int) -> np.ndarray:
        phase = np.exp(1j * np.multiply.outer(t, omega)) * (1j * omega) ** derivative
        return np.real(phase @ coef)

    return series


def _gridded_series(coef: np.ndarray, period: float) -> Callable:
    """The series ``Re sum_k coef_k exp(i k w t)`` as a periodic C2 quintic Hermite spline.

    The series and its first two derivatives are computed exactly on a uniform grid of
    :data:`GRID_PER_HARMONIC` points per period of the highest harmonic by inverse FFTs (linear
    in the number of harmonics, up to a log); between grid points a quintic matches value,
    velocity and acceleration at both ends (error ``O(h^6)``, below 1e-9 rad for a gait).
    """
    n_harmonics = len(coef) - 1
    n_grid = next_fast_len(GRID_PER_HARMONIC * n_harmonics, real=True)
    h = period / n_grid
    omega = 2.0 * math.pi / period * np.arange(n_harmonics + 1)
    half = np.zeros((n_grid // 2 + 1, coef.shape[1]), dtype=np.complex128)
    nodes = []
    for derivative in range(3):
        half[: n_harmonics + 1] = coef * ((1j * omega) ** derivative)[:, None]
        half[1:] *= 0.5
        values = np.fft.irfft(half, n=n_grid, axis=0) * n_grid
        nodes.append(np.vstack([values, values[:1]]))  # closed: the value at t = period
    p, v, a = nodes
    dp = p[1:] - p[:-1]
    v0, v1 = v[:-1] * h, v[1:] * h
    a0, a1 = a[:-1] * h**2, a[1:] * h**2
    # p(u) = p0 + v0 u + a0 u^2 / 2 + c3 u^3 + c4 u^4 + c5 u^5 on u = (t - t_m) / h in [0, 1].
    c3 = 10.0 * dp - 6.0 * v0 - 4.0 * v1 - (3.0 * a0 - a1) / 2.0
    c4 = -15.0 * dp + 8.0 * v0 + 7.0 * v1 + (3.0 * a0 - 2.0 * a1) / 2.0
    c5 = 6.0 * dp - 3.0 * v0 - 3.0 * v1 - (a0 - a1) / 2.0
    scale = h ** -np.arange(5, -1, -1.0)  # PPoly: highest power first, in t - t_m
    c = np.stack([c5, c4, c3, a0 / 2.0, v0, p[:-1]]) * scale[:, None, None]
    poly = PPoly(c, np.arange(n_grid + 1) * h)

    def fn(t: np.ndarray, derivative: int) -> np.ndarray:
        return poly(np.mod(t, period), derivative)

    return fn


def load_gait_cycle() -> np.ndarray:
    """The bundled cycle's (hip, knee) samples [rad], shape (247, 2), first row at heel strike."""
    with GAIT_CYCLE_CSV.open(newline="") as f:
        rows = list(csv.DictReader(f))
    return np.array([[float(r[c]) for c in GAIT_COLUMNS] for r in rows])


def _first_non_utf8(path: Path) -> tuple[int, int]:
    """Line number and value of the first byte of ``path`` that is not UTF-8."""
    decoder = codecs.getincrementaldecoder("utf-8")()
    line = 1
    with path.open("rb") as f:
        while chunk := f.read(1 << 16):
            try:
                decoder.decode(chunk)
            except UnicodeDecodeError as exc:
                start = max(exc.start - (len(exc.object) - len(chunk)), 0)
                return line + chunk.count(b"\n", 0, start), chunk[start]
            line += chunk.count(b"\n")
    return line, 0


def read_leader_csv(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read and validate a leader CSV (``time_s,hip_rad,knee_rad``; UTF-8, a BOM is accepted).

    Besides the format, the values are checked for plausibility (:mod:`exo_pin.gait.validate`):
    time in seconds (not milliseconds), without gaps, at most 2 h and
    :data:`~exo_pin.gait.validate.MAX_RECORDING_ROWS` rows; angles in radians (not degrees),
    without outliers or spikes. Nothing is filtered: a bad row is refused with its line number.

    Returns:
        ``(time [s], angles [rad] of shape (n, 2))``.

    Raises:
        LeaderReferenceError: unreadable or non-UTF-8 file, missing column, non-numeric or NaN
            value, non-increasing time, too few or too many rows, implausible units or samples.
    """
    path = Path(path)
    columns: tuple[array, ...] = (array("d"), array("d"), array("d"))
    lines = array("q")
    reader = None
    try:
        with path.open(newline="", encoding="utf-8-sig") as f:
            reader = csv.reader(f)
            header = [h.strip() for h in next(reader, [])]
            for col in CSV_COLUMNS:
                if col not in header:
                    raise LeaderReferenceError(
                        f"{path}: missing column {col!r}; found {header}, expected "
                        f"{list(CSV_COLUMNS)}"
                    )
            index = [header.index(col) for col in CSV_COLUMNS]
            for row in reader:
                if not row:
                    continue
                if len(lines) >= MAX_RECORDING_ROWS:
                    raise LeaderReferenceError(
                        f"{path}: more than {MAX_RECORDING_ROWS} rows (line {reader.line_num}); "
                        "a leader recording may have at most that many (2 h at 500 Hz)"
                    )
                for col, j, out in zip(CSV_COLUMNS, index, columns, strict=True):
                    text = row[j].strip() if j < len(row) else ""
                    value = parse_number(text)
                    if value is None:
                        raise LeaderReferenceError(
                            f"{path}: line {reader.line_num}, column {col!r}: {text!r} is not a "
                            "number (digits, '.', a sign and an exponent; no '_' or other "
                            "characters)"
                        )
                    if not math.isfinite(value):
                        raise LeaderReferenceError(
                            f"{path}: line {reader.line_num}, column {col!r}: value {text!r} is "
                            "NaN or infinite"
                        )
                    out.append(value)
                lines.append(reader.line_num)
    except UnicodeDecodeError:
        line, byte = _first_non_utf8(path)
        raise LeaderReferenceError(
            f"{path}: not UTF-8 text: line {line} holds byte 0x{byte:02x}, which is not UTF-8; "
            "a leader CSV must be UTF-8 text (save it as 'CSV UTF-8')"
        ) from None
    except csv.Error as exc:
        raise LeaderReferenceError(
            f"{path}: line {reader.line_num if reader else 1}: not a readable CSV ({exc})"
        ) from None
    except OSError as exc:
        raise LeaderReferenceError(f"{path}: cannot read the file ({exc.strerror})") from None
    if len(lines) < MIN_CSV_ROWS:
        raise LeaderReferenceError(
            f"{path}: {len(lines)} rows is too few samples; at least {MIN_CSV_ROWS} are needed"
        )
    time = np.frombuffer(columns[0], dtype=np.float64)
    angles = np.stack([np.frombuffer(c, dtype=np.float64) for c in columns[1:]], axis=-1)
    line_numbers = np.frombuffer(lines, dtype=np.int64)
    check_time(str(path), time, line_numbers)
    check_angles(str(path), CSV_COLUMNS[1:], time, angles, line_numbers)
    return time.copy(), angles


def _eq8(cycle_duration: float) -> Callable:
    """The paper's eq. (8), one period per cycle: phase ``phi = 2 pi t / T`` replaces ``t``."""
    w = 2.0 * math.pi / cycle_duration
    # (cos, sin) amplitudes and harmonics of the raw curves; scale and offset after Norm_min-max.
    terms = (((0.5, 1.0), (0.2, 3.0)), ((0.3, 3.0), (-0.5, 2.0)))
    scale, offset = np.array([2.3, 1.6]), np.array([2.6, 0.0])

    def raw(phi: np.ndarray, joint: int, derivative: int) -> np.ndarray:
        (ca, cn), (sa, sn) = terms[joint]
        # d^n/dphi^n cos(k phi) = k^n cos(k phi + n pi/2); likewise sin.
        shift = derivative * math.pi / 2.0
        return ca * cn**derivative * np.cos(cn * phi + shift) + sa * sn**derivative * np.sin(
            sn * phi + shift
        )

    dense = np.linspace(0.0, 2.0 * math.pi, 64 * DENSE_SAMPLES, endpoint=False)
    lo = np.array([raw(dense, j, 0).min() for j in (0, 1)])
    hi = np.array([raw(dense, j, 0).max() for j in (0, 1)])

    def fn(t: np.ndarray, derivative: int) -> np.ndarray:
        phi = w * t
        out = np.stack([raw(phi, j, derivative) for j in (0, 1)], axis=-1)
        out = out * (scale / (hi - lo)) * w**derivative
        return out + (offset - lo * scale / (hi - lo)) if derivative == 0 else out

    return fn


def leader_motion(source: str, cycle_duration: float, harmonics: int | None) -> LeaderMotion:
    """The leader's true motion.

    Args:
        source: ``"gait"``, ``"eq8"`` or a CSV path (see :func:`read_leader_csv`).
        cycle_duration: Gait cycle ``T`` [s]: the period of ``"gait"`` and ``"eq8"``; a CSV keeps
            its own time and must span a whole number of cycles of about this length (5 %).
        harmonics: Harmonics of the cycle frequency kept (low-pass), or ``None`` for the spline.
    """
    T = cycle_duration
    if source == "gait":
        samples = load_gait_cycle()
        knots = np.arange(len(samples)) * (T / len(samples))
        fn = _periodic_spline(knots, samples, T)
        if harmonics is not None:
            fn = _lowpass(fn, T, harmonics)
        return LeaderMotion(T, T, "gait", fn)
    if source == "eq8":
        return LeaderMotion(T, T, "eq8", _eq8(T))
    time, angles = read_leader_csv(source)
    span = float(time[-1] - time[0])
    cycles = max(1, round(span / T))
    if abs(span / cycles - T) > 0.05 * T:
        raise LeaderReferenceError(
            f"{source}: the CSV spans {span:.4g} s, not a whole number of cycles of "
            f"cycle_duration={T!r} s (within 5 %); set cycle_duration to the file's cycle length"
        )
    # The last row closes the loop: it is the first sample of the next repetition. The spline's
    # time 0 is the first row: the leader at t = 0 is the first row.
    fn = _periodic_spline(time[:-1] - time[0], angles[:-1], span, closing=angles[-1])
    # One cycle: as it always was. Several: FFT and check sizes follow the recording's rows.
    rows = len(time) - 1
    if harmonics is not None:
        fn = _lowpass(fn, span, harmonics * cycles, min_samples=2 * rows if cycles > 1 else 0)
    dense = None if cycles == 1 else max(DENSE_SAMPLES, DENSE_PER_SAMPLE * rows)
    return LeaderMotion(span, span / cycles, str(source), fn, dense)
