"""The online phase estimators: lock, causality, standing, input checks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from exo_pin.exceptions import ParameterError
from exo_pin.gait.leader import leader_motion
from exo_pin.gait.phase import (
    EventPhaseEstimator,
    OscillatorPhaseEstimator,
    make_estimator,
    parabola_fit,
    template_phases,
)

H = 0.02  # 50 Hz


def _wrap(x: np.ndarray) -> np.ndarray:
    return (x + 0.5) % 1.0 - 0.5


def _run(est, t, y):
    return [est.update(ti, yi[0], yi[1]) for ti, yi in zip(t, y, strict=True)]


@pytest.mark.parametrize("period", [0.95, 1.1, 1.25])
@pytest.mark.parametrize(
    ("cls", "after", "phase_tol", "period_tol"),
    [(EventPhaseEstimator, 5.0, 0.01, 0.006), (OscillatorPhaseEstimator, 15.0, 0.02, 0.015)],
)
def test_locks_onto_the_gait_cycle(cls, after, phase_tol, period_tol, period):
    """Gait cycle of known period, phase 0 at t = 0; the guess is 1.1 s."""
    motion = leader_motion("gait", period, 6)
    t = np.arange(0, 20.0, H)
    out = _run(cls(initial_period=1.1), t, motion(t))
    late = t >= after
    phase = np.array([o.phase for o in out])[late]
    assert np.abs(_wrap(phase - t[late] / period)).max() < phase_tol
    est_period = np.array([o.period for o in out])[late]
    assert np.abs(est_period / period - 1.0).max() < period_tol
    assert all(o.state == "walking" for o in np.array(out)[late])


@pytest.mark.parametrize("cls", [EventPhaseEstimator, OscillatorPhaseEstimator])
def test_sinusoid_with_its_own_template(cls):
    """A template that is one period of the signal itself defines phase 0 at its first row."""
    n, period = 256, 1.3
    grid = np.arange(n) / n
    template = np.stack([0.4 * np.sin(2 * np.pi * grid), 0.3 * np.cos(2 * np.pi * grid)], axis=1)
    t = np.arange(0, 25.0, H)
    y = np.stack([0.4 * np.sin(2 * np.pi * t / period), 0.3 * np.cos(2 * np.pi * t / period)], 1)
    out = _run(cls(initial_period=1.1, template=template), t, y)
    late = t >= 15.0
    phase = np.array([o.phase for o in out])[late]
    assert np.abs(_wrap(phase - t[late] / period)).max() < 0.015


def test_template_phases_of_a_sine():
    grid = np.arange(400) / 400
    peak, fundamental = template_phases(np.stack([np.sin(2 * np.pi * grid)] * 2, axis=1))
    assert peak == pytest.approx(0.25, abs=1e-3)
    assert fundamental == pytest.approx(0.0, abs=1e-6) or fundamental == pytest.approx(1.0)


@pytest.mark.parametrize("name", ["events", "oscillators"])
def test_causal_future_samples_do_not_change_past_outputs(name):
    motion = leader_motion("gait", 1.1, 6)
    t = np.arange(0, 8.0, H)
    y = motion(t)
    base = _run(make_estimator(name), t, y)
    for m in (150, 260, 333):
        perturbed = y.copy()
        perturbed[m:] += np.random.default_rng(m).normal(0.0, 0.2, perturbed[m:].shape)
        est = make_estimator(name)
        out = _run(est, t, perturbed)
        assert out[:m] == base[:m]
        assert out[m:] != base[m:]


def test_reset_forgets_everything():
    motion = leader_motion("gait", 1.0, 6)
    t = np.arange(0, 6.0, H)
    est = EventPhaseEstimator()
    first = _run(est, t, motion(t))
    est.reset()
    assert _run(est, t, motion(t)) == first


def _walk_then_stand(t: np.ndarray, t_stop: float, t_go: float, period: float) -> np.ndarray:
    motion = leader_motion("gait", period, 6)
    y = motion(t)
    hold = motion(np.array([t_stop]))[0]
    standing = (t >= t_stop) & (t < t_go)
    y[standing] = hold
    after = t >= t_go
    y[after] = motion(t[after] - t_go + t_stop)
    return y


@pytest.mark.parametrize("name", ["events", "oscillators"])
def test_standing_detected_within_a_stride_and_walking_resumes(name):
    period, t_stop, t_go = 1.1, 6.0, 9.0
    t = np.arange(0, 14.0, H)
    out = _run(make_estimator(name), t, _walk_then_stand(t, t_stop, t_go, period))
    state = np.array([o.state for o in out])
    detected = t[(t >= t_stop) & (state == "standing")][0]
    assert detected - t_stop <= period
    assert np.all(state[(t > t_stop + period) & (t < t_go)] == "standing")
    resumed = t[(t >= t_go) & (state == "walking")][0]
    assert resumed - t_go <= 1.5 * period
    assert state[-1] == "walking"


def test_time_at_phase_inverts_predict_in_steady_walking():
    period = 1.2
    motion = leader_motion("gait", period, 6)
    t = np.arange(0, 8.0, H)
    est = EventPhaseEstimator()
    _run(est, t, motion(t))
    now = float(t[-1])
    half_back = est.time_at_phase(est.predict(now) - 0.5)
    assert now - half_back == pytest.approx(period / 2, abs=2e-3)


def test_bad_samples_and_parameters_are_refused():
    est = EventPhaseEstimator()
    est.update(0.0, 0.1, 0.2)
    with pytest.raises(ParameterError, match=r"t=0.0 s is not after the previous sample's 0.0"):
        est.update(0.0, 0.1, 0.2)
    with pytest.raises(ParameterError, match="is not finite"):
        est.update(0.02, math.nan, 0.2)
    with pytest.raises(ParameterError, match="initial_period=-1.0"):
        EventPhaseEstimator(initial_period=-1.0)
    with pytest.raises(ParameterError, match="estimator='kalman'"):
        make_estimator("kalman")
    with pytest.raises(ParameterError, match=r"template of shape \(3, 2\)"):
        EventPhaseEstimator(template=np.zeros((3, 2)))


def _held_run(est, t, y, held):
    """Feed samples with the driver's hold: a held sample repeats the last delivered one."""
    out, last = [], y[0]
    for ti, yi, hi in zip(t, y, held, strict=True):
        last = last if hi else yi
        out.append(est.update(ti, last[0], last[1], held=bool(hi)))
    return out


@pytest.mark.parametrize("cls", [EventPhaseEstimator, OscillatorPhaseEstimator])
def test_a_held_run_is_coasted_not_taken_as_a_stop_or_a_peak(cls):
    """15 samples (0.3 s) held from 0.25 s before a hip-flexion peak: the flagged estimator
    coasts (the peak taken at its predicted time); unflagged, the plateau misleads it."""
    motion = leader_motion("gait", 1.1, 6)
    t = np.arange(0, 20.0, H)
    y = motion(t)
    peak = t[np.argmax(np.where((t > 10.0) & (t < 11.1), y[:, 0], -np.inf))]
    held = (t > peak - 0.25 - 1e-9) & (t < peak + 0.05 - 1e-9)
    assert held.sum() == 15
    clean = _run(cls(initial_period=1.1), t, y)
    flagged = _held_run(cls(initial_period=1.1), t, y, held)
    assert all(e.state == "walking" for e in flagged[int(np.argmax(held)) :])
    after = t > peak + 0.5
    err = np.array([f.phase - c.phase for f, c in zip(flagged, clean, strict=True)])[after]
    tol = 0.002 if cls is EventPhaseEstimator else 0.02
    assert np.max(np.abs(err)) < tol
    assert flagged[-1].strides == clean[-1].strides
    if cls is EventPhaseEstimator:  # unflagged, the plateau's start is taken as the peak
        repeated = y.copy()
        for k in np.flatnonzero(held):
            repeated[k] = repeated[k - 1]
        plateau = [e.phase for e in _run(cls(initial_period=1.1), t, repeated)]
        wrong = np.abs(np.array(plateau) - np.array([c.phase for c in clean]))[after]
        assert np.max(wrong) > 5 * tol
    # a held sample leaves the estimator as it was: the same answer as the prediction
    est = cls(initial_period=1.1)
    _run(est, t[:500], y[:500])
    if cls is EventPhaseEstimator:
        assert est.update(t[500], 9.0, 9.0, held=True).phase == pytest.approx(est.predict(t[500]))


def test_the_peak_parabola_is_numpys_least_squares_fit() -> None:
    """The estimator's parabola (Cramer's rule on the normal equations, no SVD) equals
    ``numpy.polyfit`` on evenly spaced samples, 3 to 7 of them, and refuses a degenerate set."""
    rng = np.random.default_rng(0)
    for n in (3, 5, 7):
        for _ in range(200):
            x = np.arange(n) - n // 2 + rng.normal(scale=1e-6, size=n)
            y = rng.normal(size=n)
            a, b = parabola_fit(list(x), list(y))
            expected_a, expected_b, _ = np.polyfit(x, y, 2)
            assert a == pytest.approx(expected_a, rel=1e-12, abs=1e-12)
            assert b == pytest.approx(expected_b, rel=1e-12, abs=1e-12)
    with pytest.raises(ParameterError, match="three distinct abscissae"):
        parabola_fit([0.0, 1.0, 1.0], [0.0, 1.0, 2.0])
