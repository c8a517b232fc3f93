"""The leader's true motion: the gait cycle, the paper's eq. (8) or a user's CSV.

Each source is a smooth periodic function ``L(t)`` of time (angles [rad], joint order (hip, knee))
with analytic time derivatives; the leader has been walking forever, so ``L`` is defined for t < 0.
The bundled cycle and a CSV are a periodic cubic spline through the samples (the gap between the
last and first sample spread linearly over the cycle), then optionally a truncated Fourier series
(low-pass). See ``docs/reference.md``.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline

from exo_pin.exceptions import LeaderReferenceError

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


@dataclass(frozen=True)
class LeaderMotion:
    """The leader's true periodic motion ``L(t)`` (before the IMU).

    Attributes:
        period: Period of the motion [s] (one or more gait cycles).
        cycle_duration: One gait cycle [s].
        name: Where it came from.
    """

    period: float
    cycle_duration: float
    name: str
    _fn: Callable[[np.ndarray, int], np.ndarray] = field(repr=False)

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


def _lowpass(fn: Callable, period: float, n_harmonics: int) -> Callable:
    """Truncated Fourier series of the periodic ``fn``: harmonics 0 .. n_harmonics of 1/period."""
    n_samples = max(DENSE_SAMPLES, 16 * n_harmonics)
    spectrum = np.fft.rfft(fn(np.arange(n_samples) * (period / n_samples), 0), axis=0)
    coef = spectrum[: n_harmonics + 1] / n_samples
    coef[1:] *= 2.0
    omega = 2.0 * math.pi / period * np.arange(n_harmonics + 1)

    def series(t: np.ndarray, derivative: int) -> np.ndarray:
        phase = np.exp(1j * np.multiply.outer(t, omega)) * (1j * omega) ** derivative
        return np.real(phase @ coef)

    return series


def load_gait_cycle() -> np.ndarray:
    """The bundled cycle's (hip, knee) samples [rad], shape (247, 2), first row at heel strike."""
    with GAIT_CYCLE_CSV.open(newline="") as f:
        rows = list(csv.DictReader(f))
    return np.array([[float(r[c]) for c in GAIT_COLUMNS] for r in rows])


def read_leader_csv(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read and validate a leader CSV (``time_s,hip_rad,knee_rad``).

    Returns:
        ``(time [s], angles [rad] of shape (n, 2))``.

    Raises:
        LeaderReferenceError: missing column, non-numeric or NaN value, non-increasing time, too
            few rows.
    """
    path = Path(path)
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        header = [h.strip() for h in (reader.fieldnames or [])]
        for col in CSV_COLUMNS:
            if col not in header:
                raise LeaderReferenceError(
                    f"{path}: missing column {col!r}; found {header}, expected {list(CSV_COLUMNS)}"
                )
        reader.fieldnames = header
        rows = list(reader)
    if len(rows) < MIN_CSV_ROWS:
        raise LeaderReferenceError(
            f"{path}: {len(rows)} rows is too few samples; at least {MIN_CSV_ROWS} are needed"
        )
    data = np.empty((len(rows), 3))
    for i, row in enumerate(rows):
        for j, col in enumerate(CSV_COLUMNS):
            text = (row.get(col) or "").strip()
            try:
                data[i, j] = float(text)
            except ValueError:
                raise LeaderReferenceError(
                    f"{path}: line {i + 2}, column {col!r}: {text!r} is not a number"
                ) from None
            if not math.isfinite(data[i, j]):
                raise LeaderReferenceError(
                    f"{path}: line {i + 2}, column {col!r}: value {text!r} is NaN or infinite"
                )
    time = data[:, 0]
    bad = np.flatnonzero(np.diff(time) <= 0.0)
    if bad.size:
        i = int(bad[0])
        raise LeaderReferenceError(
            f"{path}: time_s is not strictly increasing: line {i + 3} has time_s="
            f"{float(time[i + 1])!r} after {float(time[i])!r} on line {i + 2}"
        )
    return time, data[:, 1:]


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
    # The last row closes the loop: it is the first sample of the next repetition.
    fn = _periodic_spline(time[:-1] - time[0], angles[:-1], span, closing=angles[-1])
    if harmonics is not None:
        fn = _lowpass(fn, span, harmonics * cycles)
    return LeaderMotion(span, span / cycles, str(source), lambda t, d: fn(t + time[0], d))
