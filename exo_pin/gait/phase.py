"""Online gait phase and stride period from the leader's 50 Hz samples (causal).

Two estimators share one small interface, usable unchanged by a device runtime: samples go in one
at a time (:meth:`PhaseEstimator.update`), a :class:`PhaseEstimate` comes out; the estimator also
answers, from what it has seen so far only, the phase it predicts at a near-future time
(:meth:`PhaseEstimator.predict`) and the past time at which it believes the leader was at a given
phase (:meth:`PhaseEstimator.time_at_phase`).

* :class:`EventPhaseEstimator` (the default): hip-flexion peaks, located to a fraction of a sample
  by a parabola through the three samples around the peak, mark strides; the duration of the
  current stride is predicted from the last two (period and its trend), and the phase runs linearly
  between peaks. Past strides are known exactly once their closing peak has been seen.
* :class:`OscillatorPhaseEstimator`: a pool of adaptive frequency oscillators with a learned
  Fourier series of the hip angle (Ronsse, Vitiello, Lenzi, van den Kieboom, Carrozza, Ijspeert,
  "Human-robot synchrony: flexible assistance using adaptive oscillators", IEEE Trans. Biomed. Eng.
  58(4):1001-1012, 2011; and Ronsse, Lenzi, Vitiello, Koopman, van Asseldonk, De Rossi, van den
  Kieboom, van der Kooij, Carrozza, Ijspeert, "Oscillator-based assistance of cyclical movements:
  model-based and model-free approaches", Med. Biol. Eng. Comput. 49:1173-1185, 2011).

Phase is counted in strides and unwrapped (it increases by 1 per stride); 0 is the template cycle's
first row (heel strike of the bundled cycle). Standing (state ``"standing"``): the hip has moved
less than ``standing_amplitude`` over the last ``standing_window`` nominal strides, or no stride
has been seen for ``standing_strides`` nominal strides. Walking resumes (``"walking"``) at the first
hip-flexion peak after the motion has come back; in between the state is ``"starting"``.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from exo_pin.conventions import CYCLE_DURATION, IMU_RATE
from exo_pin.exceptions import ParameterError

#: Samples each side of a hip-flexion maximum in the least-squares parabola (and the wait after
#: it). 1: the parabola through three samples; 2 and 3 were tried: biased on the asymmetric peak
#: (mean phase error -0.5 % and -1.2 %) and no better with IMU noise.
FIT_HALF_WIDTH = 1
#: Estimator states.
STATES = ("starting", "walking", "standing")


@dataclass(frozen=True)
class PhaseEstimate:
    """What the estimator knows after a sample.

    Attributes:
        t: Time of the sample [s].
        phase: Gait phase [strides], unwrapped (NaN before the first stride is seen).
        period: Predicted duration of the current stride [s].
        period_rate: Trend of the stride duration [s per stride].
        state: ``"starting"``, ``"walking"`` or ``"standing"``.
        amplitude: Hip range over the last ``standing_window`` nominal strides [rad].
        strides: Hip-flexion peaks (events) seen so far.
    """

    t: float
    phase: float
    period: float
    period_rate: float
    state: str
    amplitude: float
    strides: int

    @property
    def phase_wrapped(self) -> float:
        """Phase within the stride, in [0, 1)."""
        return float(self.phase % 1.0)


def parabola_fit(x: list[float], y: list[float]) -> tuple[float, float]:
    """``(a, b)`` of the least-squares parabola ``a x^2 + b x + c`` through the points (at least
    three, not all at two abscissae): the normal equations solved by Cramer's rule in plain
    floats, without ``numpy.polyfit``'s SVD (the runtime's phase estimator fits one at each
    stride, inside a 500 Hz control cycle, where the SVD cost 0.4-1.9 ms). The normal equations
    square the problem's condition number: on evenly spaced abscissae (the estimator's samples,
    condition number about 3) it is ``numpy.polyfit(x, y, 2)[:2]`` to rounding (tested)."""
    s0 = float(len(x))
    s1 = s2 = s3 = s4 = t0 = t1 = t2 = 0.0
    for xi, yi in zip(x, y, strict=True):
        x2 = xi * xi
        s1, s2, s3, s4 = s1 + xi, s2 + x2, s3 + x2 * xi, s4 + x2 * x2
        t0, t1, t2 = t0 + yi, t1 + xi * yi, t2 + x2 * yi
    # | s4 s3 s2 | |a|   |t2|
    # | s3 s2 s1 | |b| = |t1|
    # | s2 s1 s0 | |c|   |t0|
    m11, m12, m13 = s2 * s0 - s1 * s1, s3 * s0 - s1 * s2, s3 * s1 - s2 * s2
    det = s4 * m11 - s3 * m12 + s2 * m13
    if det == 0.0:
        raise ParameterError(f"a parabola needs three distinct abscissae; got {x!r}")
    a = (t2 * m11 - s3 * (t1 * s0 - s1 * t0) + s2 * (t1 * s1 - s2 * t0)) / det
    b = (s4 * (t1 * s0 - s1 * t0) - t2 * m12 + s2 * (s3 * t0 - t1 * s2)) / det
    return a, b


def template_phases(template: np.ndarray) -> tuple[float, float]:
    """Phase [strides] of the hip-flexion peak and of the hip's fundamental in a template cycle.

    Args:
        template: One cycle of (hip, knee) [rad], evenly spaced, shape (n, 2) (row 0: phase 0).

    Returns:
        ``(peak_phase, fundamental_phase)``: the phase of the hip-flexion peak the event detector
        finds (parabolic refinement) and
        ``psi / (2 pi)`` with the hip's first harmonic written ``a sin(2 pi phase + psi)``.
    """
    hip = np.asarray(template, dtype=np.float64)[:, 0]
    n = len(hip)
    # The peak the event detector sees: the first local maximum above mid + span / 4 after the
    # hip was below its midline (a template may have a higher maximum later in the same swing).
    mid, span = 0.5 * (hip.max() + hip.min()), hip.max() - hip.min()
    start = int(np.flatnonzero(hip < mid)[0])
    k = start
    for m in range(start, start + n):
        y0, y1, y2 = hip[(m - 1) % n], hip[m % n], hip[(m + 1) % n]
        if y0 < y1 >= y2 and y1 > mid + 0.25 * span:
            k = m
            break
    y0, y1, y2 = hip[(k - 1) % n], hip[k % n], hip[(k + 1) % n]
    curv = y0 - 2.0 * y1 + y2
    shift = 0.5 * (y0 - y2) / curv if curv < 0 else 0.0
    c1 = np.fft.rfft(hip)[1]  # sum hip e^{-i 2 pi m / n}: a sin(x + psi) has c1 ~ e^{i(psi - pi/2)}
    psi = float(np.angle(c1)) + math.pi / 2.0
    return ((k + shift) / n) % 1.0, (psi / (2.0 * math.pi)) % 1.0


def _default_template() -> np.ndarray:
    from exo_pin.gait.leader import leader_motion

    motion = leader_motion("gait", 1.0, 6)
    return motion(np.arange(512) / 512.0)


class PhaseEstimator:
    """Common part: input checks, the motion (standing) detector and the phase history.

    Args:
        initial_period: Initial guess of the stride duration (``--cycle``) [s].
        sample_rate: Rate of the samples [Hz].
        template: One cycle of (hip, knee) [rad] defining phase 0 and the peak's phase (default:
            the bundled gait cycle).
        standing_amplitude: Hip range below which the leader is standing [rad].
        standing_window: Window of the hip range, in nominal strides.
        standing_strides: No stride for this many nominal strides means standing.
    """

    def __init__(
        self,
        initial_period: float = CYCLE_DURATION,
        sample_rate: float = IMU_RATE,
        template: np.ndarray | None = None,
        standing_amplitude: float = math.radians(5.0),
        standing_window: float = 0.6,
        standing_strides: float = 1.5,
    ) -> None:
        for name, value in (
            ("initial_period", initial_period),
            ("sample_rate", sample_rate),
            ("standing_amplitude", standing_amplitude),
            ("standing_window", standing_window),
            ("standing_strides", standing_strides),
        ):
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ParameterError(f"{name}={value!r} must be a finite number > 0")
        self.initial_period = float(initial_period)
        self.dt = 1.0 / float(sample_rate)
        tpl = _default_template() if template is None else np.asarray(template, dtype=np.float64)
        if tpl.ndim != 2 or tpl.shape[1] != 2 or tpl.shape[0] < 8:
            raise ParameterError(f"template of shape {tpl.shape} must be (n >= 8, 2) [rad]")
        self.template = tpl
        self.peak_phase, self.fundamental_phase = template_phases(tpl)
        self.standing_amplitude = float(standing_amplitude)
        self.standing_window = float(standing_window)
        self.standing_strides = float(standing_strides)
        self.reset()

    def reset(self) -> None:
        """Forget every sample."""
        self._t_last = -math.inf
        self._moving_since = -math.inf
        self._window: deque[tuple[float, float]] = deque()
        self.state = "starting"
        self.period = self.initial_period
        self.period_rate = 0.0
        self.strides = 0
        self._history_t: deque[float] = deque(maxlen=512)
        self._history_phase: deque[float] = deque(maxlen=512)
        self._reset_model()

    def _reset_model(self) -> None:
        raise NotImplementedError

    def _step(self, t: float, hip: float, knee: float) -> float:
        """Advance the model by one sample; return the online phase (NaN if unknown)."""
        raise NotImplementedError

    def update(self, t: float, hip: float, knee: float, held: bool = False) -> PhaseEstimate:
        """Take one sample (time [s], hip and knee angles [rad]) and return the estimate.

        ``held=True`` says the sample is a repeat of the last one (the IMU driver held it over
        a dropped sample): the estimator coasts, its state and model untouched (a held run is
        neither a stop nor a peak), and the phase is the prediction at ``t``.

        Raises:
            ParameterError: a non-finite value, or a time not after the previous sample's.
        """
        t, hip, knee = float(t), float(hip), float(knee)
        if not (math.isfinite(t) and math.isfinite(hip) and math.isfinite(knee)):
            raise ParameterError(f"sample (t={t!r}, hip={hip!r}, knee={knee!r}) is not finite")
        if t <= self._t_last:
            raise ParameterError(f"t={t!r} s is not after the previous sample's {self._t_last!r}")
        self._t_last = t
        if held:
            hips = [y for _, y in self._window] or [hip]
            return PhaseEstimate(
                t, self._coast(t), self.period, self.period_rate, self.state,
                max(hips) - min(hips), self.strides,
            )  # fmt: skip
        self._window.append((t, hip))
        horizon = self.standing_window * self.initial_period
        while self._window and self._window[0][0] < t - horizon:
            self._window.popleft()
        hips = [y for _, y in self._window]
        amplitude = max(hips) - min(hips)
        moving = amplitude >= self.standing_amplitude
        phase = self._step(t, hip, knee)
        if not moving or (self.state == "walking" and self._overdue(t)):
            self.state = "standing"
        elif self.state == "standing":
            self.state = "starting"
            self._moving_since = t
        if self.state == "walking" and math.isfinite(phase):
            if self._history_phase and phase < self._history_phase[-1]:
                phase = self._history_phase[-1]  # the history is kept monotone
            self._history_t.append(t)
            self._history_phase.append(phase)
        return PhaseEstimate(
            t, phase, self.period, self.period_rate, self.state, amplitude, self.strides
        )

    def _overdue(self, t: float) -> bool:
        return False

    def _coast(self, t: float) -> float:
        """Phase at ``t`` over a held sample (the model runs on without a measurement)."""
        return self.predict(t)

    def predict(self, t: float) -> float:
        """Phase [strides] predicted at time ``t`` (>= the last sample's) from the samples seen."""
        if not self._history_t:
            return math.nan
        t0, p0 = self._history_t[-1], self._history_phase[-1]
        return p0 + (t - t0) / self.period

    def time_at_phase(self, phase: float) -> float:
        """The past time [s] at which the estimator believes the leader was at ``phase``."""
        if not self._history_t:
            return math.nan
        ts, ps = np.fromiter(self._history_t, float), np.fromiter(self._history_phase, float)
        if phase >= ps[-1]:
            return float(ts[-1] + (phase - ps[-1]) * self.period)
        if phase <= ps[0]:
            return float(ts[0] - (ps[0] - phase) * self.period)
        return float(np.interp(phase, ps, ts))


class EventPhaseEstimator(PhaseEstimator):
    """Hip-flexion peaks mark strides; period and trend predict the current stride's duration.

    A peak is the highest sample of an excursion above the hip's running midline plus a quarter
    of its running range, once :data:`FIT_HALF_WIDTH` samples have followed without exceeding it,
    the hip having gone below the midline since the last peak (hysteresis), at least ``0.5``
    predicted strides after the last one. Its time is the vertex of the least-squares parabola
    through it and :data:`FIT_HALF_WIDTH` samples either side (the parabola through three samples:
    known one sample after the peak). The current stride is predicted to last
    ``d_n + trend_gain (d_n - d_{n-1})`` (``d`` the measured strides), bounded to 20 % of
    ``d_n``; the phase runs linearly from the last peak at that rate. Once a stride closes, the
    phase history over it is the exact linear interpolation between its two peaks. The first stride
    of a bout (from its first peak to the next, distorted by gait initiation) is used for the period
    only when no stride has been measured since the reset; otherwise the previous bout's period is
    kept until two strides of the new bout have closed. The trend needs three strides of a bout.

    Args:
        trend_gain: Weight of the last change of stride duration in the prediction (0: none).
        **kwargs: See :class:`PhaseEstimator`.
    """

    def __init__(self, *args: object, trend_gain: float = 1.0, **kwargs: object) -> None:
        if not (isinstance(trend_gain, int | float) and 0.0 <= trend_gain <= 2.0):
            raise ParameterError(f"trend_gain={trend_gain!r} must be in [0, 2]")
        self.trend_gain = float(trend_gain)
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]

    def _reset_model(self) -> None:
        self._recent: deque[tuple[float, float]] = deque(maxlen=2 * FIT_HALF_WIDTH + 2)
        self._armed = False
        self._best = -math.inf  # highest hip of the current excursion above the threshold
        self._since_best = -1  # samples since it (-1: no excursion)
        self._events: deque[float] = deque(maxlen=8)  # peak times of the current bout
        self._index = -1  # stride index of the last peak
        self._measured = False  # a stride has been measured since the reset
        self._held_run = False  # the last sample was held

    def _overdue(self, t: float) -> bool:
        return bool(self._events) and t - self._events[-1] > self.standing_strides * self.period

    def _coast(self, t: float) -> float:
        """Over a held run the stride goes on as predicted: a peak predicted inside it is taken
        at its predicted time (the true one was not measured), the period left as it was."""
        self._held_run = True
        if self.state == "walking" and self._events and self._events[-1] + self.period <= t:
            self._add_event(self._events[-1] + self.period)
        return self.predict(t)

    def _step(self, t: float, hip: float, knee: float) -> float:
        if self.state == "standing" and self._events:
            self._events.clear()  # a new bout: durations across the stop are meaningless
        if self._held_run:  # no peak fit across a gap; no second peak in a coasted excursion
            self._held_run = False
            self._recent.clear()
            self._since_best = -1
        self._recent.append((t, hip))
        hips = [y for _, y in self._window]
        mid, span = 0.5 * (max(hips) + min(hips)), max(hips) - min(hips)
        if hip < mid:
            self._armed = True
            self._since_best = -1
        high = hip > mid + 0.25 * span and span >= self.standing_amplitude
        if self._armed and high:
            if self._since_best < 0 or hip > self._best:
                self._best, self._since_best = hip, 0
            else:
                self._since_best += 1
        if self._since_best >= FIT_HALF_WIDTH and len(self._recent) > 2 * FIT_HALF_WIDTH:
            t_peak = self._fit_peak()
            self._since_best = -1
            if not self._events or t_peak - self._events[-1] > 0.5 * self.period:
                self._peak(t_peak)
        if not self._events:
            return math.nan
        return self.peak_phase + self._index + (t - self._events[-1]) / self.period

    def _fit_peak(self) -> float:
        """Vertex of the least-squares parabola through the maximum and its neighbours."""
        samples = list(self._recent)[-(2 * FIT_HALF_WIDTH + 1) :]
        t_best = samples[FIT_HALF_WIDTH][0]
        a, b = parabola_fit([(ti - t_best) / self.dt for ti, _ in samples], [y for _, y in samples])
        vertex = -b / (2.0 * a) if a < 0 else 0.0
        return t_best + min(max(vertex, -1.5), 1.5) * self.dt

    def _add_event(self, t_peak: float) -> None:
        """Record a peak (measured or coasted) and rewrite the closed strides' history."""
        self._armed = False
        self._since_best = -1
        self._events.append(t_peak)
        self._index += 1
        self.strides += 1
        ev = list(self._events)
        self._history_t.clear()
        self._history_phase.clear()
        first = self._index - len(ev) + 1
        for i, te in enumerate(ev):  # linear between consecutive peaks
            self._history_t.append(te)
            self._history_phase.append(self.peak_phase + first + i)

    def _peak(self, t_peak: float) -> None:
        self._add_event(t_peak)
        self.state = "walking"
        ev = list(self._events)
        if len(ev) >= 3 or (len(ev) == 2 and not self._measured):
            # a bout's first stride (gait initiation) is used only if nothing better is known
            self._measured = True
            d_n = ev[-1] - ev[-2]
            rate = d_n - (ev[-2] - ev[-3]) if len(ev) >= 4 else 0.0
            self.period_rate = rate
            self.period = min(max(d_n + self.trend_gain * rate, 0.8 * d_n), 1.2 * d_n)

    def predict(self, t: float) -> float:
        """Phase [strides] predicted at ``t``: linear from the last peak at the predicted rate."""
        if not self._events:
            return math.nan
        return self.peak_phase + self._index + (t - self._events[-1]) / self.period

    def time_at_phase(self, phase: float) -> float:
        """Past time [s] of ``phase``: exact between seen peaks, extrapolated outside them."""
        if not self._events:
            return math.nan
        ev = np.array(self._events)
        idx = self.peak_phase + self._index - len(ev) + 1 + np.arange(len(ev))
        if phase >= idx[-1]:
            return float(ev[-1] + (phase - idx[-1]) * self.period)
        if phase <= idx[0]:
            first = ev[1] - ev[0] if len(ev) >= 2 else self.period
            return float(ev[0] - (idx[0] - phase) * first)
        return float(np.interp(phase, idx, ev))


class OscillatorPhaseEstimator(PhaseEstimator):
    """A pool of adaptive frequency oscillators on the hip angle (Ronsse et al. 2011).

    ``hip_hat = a_0 + sum_i a_i sin(phi_i)``, ``e = hip - hip_hat`` and, for i = 1 .. n:
    ``dphi_i/dt = i omega + nu_phi e / S cos(phi_i)``, ``domega/dt = nu_omega e / S cos(phi_1)``,
    ``da_i/dt = eta e sin(phi_i)``, ``da_0/dt = eta e`` with ``S = sum_i |a_i|``. The gait phase is
    ``(phi_1 / 2 pi) - fundamental_phase``. Integrated by forward Euler with ``substeps`` steps per
    sample, the hip linearly interpolated between the previous and the current sample (causal).

    Args:
        oscillators: Number of oscillators (harmonics) ``n``.
        nu_phi: Phase coupling gain [1/s].
        nu_omega: Frequency coupling gain [1/s^2].
        eta: Learning rate of the Fourier coefficients [1/s].
        substeps: Euler steps per sample.
        lock_strides: Strides of motion after a start before the phase is trusted (``walking``).
        **kwargs: See :class:`PhaseEstimator`.
    """

    def __init__(
        self,
        *args: object,
        oscillators: int = 3,
        nu_phi: float = 2.0,
        nu_omega: float = 2.0,
        eta: float = 2.0,
        substeps: int = 10,
        lock_strides: float = 1.0,
        **kwargs: object,
    ) -> None:
        if not isinstance(oscillators, int) or oscillators < 1:
            raise ParameterError(f"oscillators={oscillators!r} must be an integer >= 1")
        if not isinstance(substeps, int) or substeps < 1:
            raise ParameterError(f"substeps={substeps!r} must be an integer >= 1")
        for name, value in (("nu_phi", nu_phi), ("nu_omega", nu_omega), ("eta", eta)):
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ParameterError(f"{name}={value!r} must be a finite number > 0")
        self.n_osc, self.substeps = oscillators, substeps
        self.nu_phi, self.nu_omega, self.eta = float(nu_phi), float(nu_omega), float(eta)
        self.lock_strides = float(lock_strides)
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]

    def _reset_model(self) -> None:
        n = self.n_osc
        self.omega = 2.0 * math.pi / self.initial_period
        hip = self.template[:, 0]
        spectrum = np.fft.rfft(hip) / len(hip)
        self.amp = 2.0 * np.abs(spectrum[1 : n + 1])  # the template's harmonic amplitudes
        self.offset = math.nan
        self.phi = np.zeros(n)
        self._prev: float | None = None
        self._cycles = 0.0  # unwrapped phase of oscillator 1 [strides]

    def _coast(self, t: float) -> float:
        if self._prev is None:
            return math.nan
        step = np.arange(1, self.n_osc + 1) * self.omega * self.dt
        self.phi = np.mod(self.phi + step, 2.0 * math.pi)  # free run at the learnt frequency
        self._cycles += float(step[0]) / (2.0 * math.pi)
        return self._cycles - self.fundamental_phase

    def _step(self, t: float, hip: float, knee: float) -> float:
        if self._prev is None:
            self._prev = hip
            self.offset = hip
            return math.nan
        harmonics = np.arange(1, self.n_osc + 1)
        h = self.dt / self.substeps
        for m in range(1, self.substeps + 1):
            y = self._prev + (hip - self._prev) * m / self.substeps
            e = y - (self.offset + float(self.amp @ np.sin(self.phi)))
            scale = e / max(float(np.abs(self.amp).sum()), 1e-3)
            cos = np.cos(self.phi)
            dphi = harmonics * self.omega + self.nu_phi * scale * cos
            self.omega += h * self.nu_omega * scale * cos[0]
            self.amp = self.amp + h * self.eta * e * np.sin(self.phi)
            self.offset += h * self.eta * e
            self.phi = self.phi + h * dphi
            self._cycles += h * dphi[0] / (2.0 * math.pi)
        self.phi = np.mod(self.phi, 2.0 * math.pi)
        self._prev = hip
        self.omega = float(np.clip(self.omega, math.pi / 2.0, 4.0 * math.pi))
        self.period = 2.0 * math.pi / self.omega
        if self._moving_since == -math.inf:
            self._moving_since = t
        if self.state == "starting" and t - self._moving_since >= self.lock_strides * self.period:
            self.state = "walking"
        return self._cycles - self.fundamental_phase


ESTIMATORS = {"events": EventPhaseEstimator, "oscillators": OscillatorPhaseEstimator}


def make_estimator(name: str, **kwargs: object) -> PhaseEstimator:
    """The estimator called ``name`` (``"events"`` or ``"oscillators"``)."""
    if name not in ESTIMATORS:
        raise ParameterError(f"estimator={name!r}; expected one of {sorted(ESTIMATORS)}")
    return ESTIMATORS[name](**kwargs)
