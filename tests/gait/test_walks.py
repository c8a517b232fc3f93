"""Seeded walks: reproducible, within the velocity limit, with their ground truth."""

from __future__ import annotations

import numpy as np
import pytest

from exo_pin.exceptions import LeaderReferenceError, ParameterError
from exo_pin.gait.phase import _default_template, template_phases
from exo_pin.gait.walks import PROFILES, make_walk, parse_walk, speed_of, stride_time
from exo_pin.model.parameters import DeviceParameters


@pytest.mark.parametrize("profile", PROFILES)
def test_seeded_and_reproducible(profile):
    a, b = make_walk(profile, 3, 12.0), make_walk(profile, 3, 12.0)
    np.testing.assert_array_equal(a.angles, b.angles)
    np.testing.assert_array_equal(a.phase, b.phase)
    c = make_walk(profile, 4, 12.0)
    assert not np.array_equal(a.angles, c.angles)


@pytest.mark.parametrize("profile", PROFILES)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_within_the_velocity_limit(profile, seed):
    walk = make_walk(profile, seed, 20.0)
    limit = DeviceParameters().velocity_limit
    assert np.all(np.abs(walk.velocity).max(axis=0) <= 0.95 * limit)
    # the velocity is the derivative of the angles
    mid = np.abs(np.gradient(walk.angles, walk.time, axis=0) - walk.velocity)
    assert mid.max() < 1e-9


def test_too_fast_is_refused_or_slowed():
    with pytest.raises(LeaderReferenceError, match=r"knee reaches .* rad/s, above 0.95 x"):
        make_walk("accelerating", 0, 20.0, on_fast="raise")
    walk = make_walk("accelerating", 0, 20.0)
    assert walk.lengthened_by > 0
    fast = make_walk("accelerating", 0, 20.0, device=DeviceParameters(max_velocity=(50.0, 50.0)))
    assert fast.lengthened_by == 0.0
    # every stride is lengthened by the same time: the profile's change of stride time is kept
    np.testing.assert_allclose(walk.period - fast.period, walk.lengthened_by, atol=1e-12)


def test_stride_time_and_speed_relation():
    assert float(stride_time(1.2)) == pytest.approx(1.1)
    assert float(stride_time(speed_of(0.93))) == pytest.approx(0.93)
    assert float(stride_time(4.8)) == pytest.approx(0.55)  # four times the speed: half the time


def test_steady_phase_is_time_over_stride_time():
    walk = make_walk("steady", 5, 10.0)
    period = float(walk.period[0])
    t = np.linspace(-2.0, 9.0, 50)
    np.testing.assert_allclose(walk.phase_at(t), t / period, atol=1e-9)
    np.testing.assert_allclose(walk.time_at_phase(walk.phase_at(t)), t, atol=1e-6)


def test_hip_peaks_at_the_template_peak_phase():
    walk = make_walk("decelerating", 1, 15.0)
    peak_phase, _ = template_phases(_default_template())
    hip = walk.angles[:, 0]
    k = np.flatnonzero((hip[1:-1] > hip[:-2]) & (hip[1:-1] >= hip[2:])) + 1
    k = k[hip[k] > np.percentile(hip, 80)]
    wrapped = walk.phase[k] % 1.0
    first = wrapped[np.abs(wrapped - peak_phase) < 0.1]
    assert first.size >= 8
    assert np.abs(first - peak_phase).max() < 0.01


def test_stop_and_go_stands_still():
    walk = make_walk("stop_and_go", 0, 20.0)
    (t_rest,), t_go = walk.stops, walk.starts[1]
    assert t_go > t_rest
    still = (walk.time > t_rest + 0.01) & (walk.time < t_go - 0.01)
    assert np.all(walk.standing[still] == 1.0)
    assert np.ptp(walk.phase[still]) == 0.0
    np.testing.assert_allclose(
        walk.angles[still], np.broadcast_to([0.0, np.radians(5.0)], walk.angles[still].shape)
    )


def test_bad_walks_are_refused():
    with pytest.raises(ParameterError, match="profile='jog'"):
        make_walk("jog", 0, 5.0)
    with pytest.raises(ParameterError, match="seed=-1"):
        make_walk("steady", -1, 5.0)
    with pytest.raises(ParameterError, match="source='walk:jog'"):
        parse_walk("walk:jog")
    with pytest.raises(ParameterError, match="seed 'x'"):
        parse_walk("walk:steady:x")
    assert parse_walk("gait") is None
    assert parse_walk("walk") == ("stop_and_go", None)
    assert parse_walk("walk:steady:7") == ("steady", 7)
