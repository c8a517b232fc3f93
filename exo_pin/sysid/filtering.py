"""States of a device log for identification: zero-phase filtering and differentiation.

Velocities and accelerations come from the encoder angles only: a zero-phase Butterworth
low-pass (``scipy.signal.filtfilt``), then Savitzky-Golay differentiation. The torques and the
regressor's columns go through the same low-pass (parallel filtering, so the Coulomb term's sharp
reversals are filtered on both sides alike), and the filters' edges are trimmed.
:func:`check_excitation` refuses a log in which a joint does not move enough to be identified.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.signal import butter, filtfilt, savgol_filter

from exo_pin.conventions import JOINTS
from exo_pin.exceptions import IdentificationError, ParameterError
from exo_pin.sysid.checks import check_sample_rate
from exo_pin.sysid.device_log import DeviceLog

#: Fewest samples left for the fit after trimming the filter's edges.
MIN_FIT_SAMPLES = 250
#: Each joint must move at least this much over the log: angle span [rad], velocity RMS [rad/s].
MIN_ANGLE_SPAN = 0.1
MIN_VELOCITY_RMS = 0.1


@dataclass(frozen=True)
class FilterSettings:
    """How states are estimated from encoder angles.

    Attributes:
        cutoff: Butterworth cut-off [Hz] (same filter on angles, torques and regressor); keep it
            at least 3 times the trajectory's highest harmonic (1 Hz for the default design).
        order: Butterworth order (``filtfilt`` doubles it and cancels the phase).
        window: Savitzky-Golay window [s] (rounded to an odd number of samples).
        polyorder: Savitzky-Golay polynomial order (>= 3 for accelerations; 5 keeps the pass band
            flat, a cubic over 0.05 s biases the inertias by ~0.3 %).
        trim: Time dropped at each end, where the filters have edge effects [s].
        torque_hold: The logged torque of sample ``k`` is the command the drive held from
            ``t_k`` to ``t_k+1`` (zero-order hold), so it is centred half a sample late; it is
            re-centred on ``t_k`` by averaging samples ``k-1`` and ``k``. Set False for a torque
            measured at ``t_k``.
    """

    cutoff: float = 3.0
    order: int = 4
    window: float = 0.05
    polyorder: int = 5
    trim: float = 0.5
    torque_hold: bool = True

    def __post_init__(self) -> None:
        for name in ("cutoff", "window"):
            value = getattr(self, name)
            if not isinstance(value, int | float) or not 0.0 < value < math.inf:
                raise ParameterError(f"{name}={value!r} must be a finite number > 0")
        if not isinstance(self.trim, int | float) or not 0.0 <= self.trim < math.inf:
            raise ParameterError(f"trim={self.trim!r} must be a finite number >= 0 [s]")
        if not isinstance(self.order, int) or not 1 <= self.order <= 8:
            raise ParameterError(f"order={self.order!r} must be an integer in [1, 8]")
        if not isinstance(self.polyorder, int) or not 3 <= self.polyorder <= 7:
            raise ParameterError(f"polyorder={self.polyorder!r} must be an integer in [3, 7]")


@dataclass(frozen=True)
class States:
    """Filtered states of a log (trimmed): time (N,), angles, velocities, accelerations, torques."""

    time: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    tau: np.ndarray


def check_length(log: DeviceLog, s: FilterSettings) -> tuple[float, int]:
    """Return the log's rate [Hz] and samples trimmed per end; raise if too short."""
    n = len(log)
    rate = log.sample_rate if n >= 2 else math.nan
    trim = int(round(s.trim * rate)) if n >= 2 else 0
    need = 2 * trim + MIN_FIT_SAMPLES
    if n < need:
        raise IdentificationError(
            f"too few samples: {log.source} has N={n} samples; identification needs at least "
            f"{need} ({MIN_FIT_SAMPLES} to fit plus {trim} trimmed at each end for the filters)"
        )
    check_sample_rate(log, rate)
    if not 0.0 < s.cutoff < 0.5 * rate:
        raise IdentificationError(f"cutoff={s.cutoff!r} Hz must be in (0, {0.5 * rate:g}) Hz")
    return rate, trim


def lowpass(x: np.ndarray, rate: float, settings: FilterSettings | None = None) -> np.ndarray:
    """Zero-phase Butterworth low-pass of ``x`` along axis 0 (``settings.cutoff``, ``order``)."""
    s = settings or FilterSettings()
    b, a = butter(s.order, s.cutoff, fs=rate)
    return filtfilt(b, a, x, axis=0)


def estimate_states(
    log: DeviceLog, settings: FilterSettings | None = None, *, trim: bool = True
) -> States:
    """Velocities and accelerations from the encoder angles only (see the module docstring).

    Args:
        log: The device log.
        settings: Filtering and differentiation.
        trim: Drop ``settings.trim`` seconds at each end (the filters' edge effects).

    Raises:
        IdentificationError: too few samples for the filters and the fit, or a cut-off at or above
            the Nyquist frequency.
    """
    s = settings or FilterSettings()
    rate, n_trim = check_length(log, s)
    tau = log.tau
    if s.torque_hold:
        tau = np.vstack([tau[:1], 0.5 * (tau[1:] + tau[:-1])])
    q = lowpass(log.q, rate, s)
    tau = lowpass(tau, rate, s)
    window = max(s.polyorder + 2, int(round(s.window * rate)) | 1)
    v = savgol_filter(q, window, s.polyorder, deriv=1, delta=1.0 / rate, axis=0)
    acc = savgol_filter(q, window, s.polyorder, deriv=2, delta=1.0 / rate, axis=0)
    keep = slice(n_trim, len(log) - n_trim) if trim else slice(None)
    return States(log.time[keep], q[keep], v[keep], acc[keep], tau[keep])


def check_excitation(states: States) -> None:
    """Raise :class:`IdentificationError` if a joint does not move enough to be identified."""
    for j, joint in enumerate(JOINTS):
        span = float(np.ptp(states.q[:, j]))
        vrms = float(np.sqrt(np.mean(states.v[:, j] ** 2)))
        if span < MIN_ANGLE_SPAN or vrms < MIN_VELOCITY_RMS:
            raise IdentificationError(
                f"the {joint} is not excited: its angle spans {span:.4f} rad and its velocity RMS "
                f"is {vrms:.4f} rad/s; identification needs at least {MIN_ANGLE_SPAN} rad and "
                f"{MIN_VELOCITY_RMS} rad/s on every joint (use an exciting trajectory from "
                "exo_pin.design_excitation)"
            )
